//! Issue 24: the hostile-client review's findings, one named test each,
//! against a real `skinwire serve` process (finding 11, a race inside the
//! registry, runs in process; 9 is in `nats_replicas`, 12 in
//! `viewer_browser`, 13 is `.ci/run`'s advisories step).
//!
//! `SKINWIRE_TEST_BIN=/path/to/skinwire` runs the process tests against
//! another build: the build before the fix fails every one of them
//! (docs/reliability.md, "Issue 24", has the run).

use crate::common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use common::hostile::*;
use common::process::{Process, serve_command, start};
use serde_json::json;

/// `skinwire serve` on a fresh data folder with extra flags.
fn serve(dir: &std::path::Path, flags: &[&str]) -> Process {
    let mut cmd = serve_command(&dir.join("data"));
    cmd.args(flags);
    start(cmd)
}

/// Finding 1: a 1.1 KB glTF whose positions are all one point (a
/// view-less accessor) put every triangle on one welded edge; `analyze`
/// and adaptive `subdivide` cost T³ in time (2,000 triangles: 4.6 s of
/// CPU). Collapsed edges now join nothing, edges are paired by sorting,
/// and a real edge on more triangles than the limit is refused.
#[test]
fn finding_01_a_mesh_on_one_edge_costs_linear_time() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path(), &[]);
    let one_point = skinned(6000, &[], None, 1);
    println!("one-point rig: {} bytes, 2,000 triangles", one_point.len());
    assert!(one_point.len() < 4096);
    let a = upload(&p.addr, &one_point, &[]);
    assert_eq!(a.status, 201, "{}", a.text());
    let id = a.json()["id"].as_str().unwrap().to_owned();
    let before = cpu(&p);
    let t = Instant::now();
    let a = request(
        &p.addr,
        "POST",
        &format!("/v1/rigs/{id}/analyze"),
        &[JSON],
        json!({"joints": ["root"], "pose": {"joints": {"tip": {"delta_rotation": [0, 0, 0.38, 0.92]}}}})
            .to_string()
            .as_bytes(),
    );
    let (wall, spent) = (t.elapsed(), cpu(&p) - before);
    println!("analyze: {} in {wall:?}, {spent:?} of CPU", a.status);
    assert_eq!(a.status, 200, "{}", a.text());
    assert!(
        spent < Duration::from_millis(300),
        "analyze took {spent:?} of CPU"
    );
    let before = cpu(&p);
    let a = request(
        &p.addr,
        "POST",
        &format!("/v1/rigs/{id}/subdivide"),
        &[JSON],
        json!({"joints": ["root"], "adaptive": {"max_curvature_deg": 10, "pose": {"joints": {}}, "max_triangles": 20000}})
            .to_string()
            .as_bytes(),
    );
    let spent = cpu(&p) - before;
    println!("adaptive subdivide: {} in {spent:?} of CPU", a.status);
    assert!(a.status < 500, "{}", a.text());
    assert!(
        spent < Duration::from_millis(500),
        "subdivide took {spent:?} of CPU"
    );
    // The class: 300 triangles on one real edge are refused by name.
    let fan: Vec<u8> = (0..300).flat_map(|_| [0u8, 1, 2]).collect();
    let fan_rig = skinned(
        3,
        &[(1, [1.0, 0.0, 0.0]), (2, [0.0, 1.0, 0.0])],
        Some(&fan),
        1,
    );
    let a = upload(&p.addr, &fan_rig, &[]);
    assert_eq!(a.status, 201, "{}", a.text());
    let id = a.json()["id"].as_str().unwrap().to_owned();
    let a = request(
        &p.addr,
        "POST",
        &format!("/v1/rigs/{id}/analyze"),
        &[JSON],
        br#"{"joints": ["root"], "pose": {"joints": {}}}"#,
    );
    assert_eq!(a.status, 422, "{}", a.text());
    assert_eq!(a.slug(), "/problems/degenerate-mesh");
    assert!(a.text().contains("edge triangles"), "{}", a.text());
}

/// A rig big enough that adaptive subdivision runs for seconds.
fn big_rig() -> Vec<u8> {
    humanoid_glb(60_000)
}

/// Finding 2: `--request-timeout` did not bound compute: the job ran in
/// `block_in_place` inside the future the timeout wrapped, so a 4.6 s
/// analyze answered 200 after 4.6 s under a 1 s deadline. Long jobs now
/// run off that thread and stop when the deadline drops their wait.
#[test]
fn finding_02_the_deadline_stops_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path(), &["--request-timeout", "1s"]);
    let glb = big_rig();
    let a = request(
        &p.addr,
        "POST",
        "/v1/rigs",
        &[("Content-Type", "model/gltf-binary")],
        &glb,
    );
    assert_eq!(a.status, 201, "{}", a.text());
    let id = a.json()["id"].as_str().unwrap().to_owned();
    let joints: Vec<String> = a.json()["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["name"].as_str().unwrap().to_owned())
        .collect();
    // Four levels of 1:4 near 16 joints: seconds of work.
    let body = json!({"joints": joints.iter().take(16).collect::<Vec<_>>(), "scheme": "1:4",
        "levels": 4, "max_triangles": 2_000_000});
    let before = cpu(&p);
    let t = Instant::now();
    let a = request(
        &p.addr,
        "POST",
        &format!("/v1/rigs/{id}/subdivide"),
        &[JSON],
        body.to_string().as_bytes(),
    );
    let wall = t.elapsed();
    println!(
        "subdivide under a 1 s deadline: {} after {wall:?}",
        a.status
    );
    assert_eq!(a.status, 408, "{}", a.text());
    assert!(
        wall < Duration::from_millis(1400),
        "answered after {wall:?}"
    );
    // The job stops within 100 ms of the answer: no job runs, and the
    // server spends no more CPU.
    std::thread::sleep(Duration::from_millis(100));
    let metrics = request(&p.addr, "GET", "/metrics", &[], b"").text();
    let running = metrics
        .lines()
        .find(|l| l.starts_with("skinwire_jobs_running "))
        .map(|l| l.split_whitespace().last().unwrap().to_owned());
    assert_eq!(running.as_deref(), Some("0"), "a job still runs");
    let spent = cpu(&p) - before;
    std::thread::sleep(Duration::from_millis(500));
    let after = cpu(&p) - before;
    println!("CPU: {spent:?} by the answer + 100 ms, {after:?} half a second later");
    assert!(
        after - spent < Duration::from_millis(100),
        "the server kept computing"
    );
}

/// Finding 3: a 1,267-byte glTF decoded to a 4,194,297-vertex rig (3.9 s
/// of CPU, 1.04 GB of RSS, 218 MB on disk): view-less accessors cost
/// nothing to send, and a mesh instanced by many nodes decoded each time.
/// What a file decodes is now bounded by its size plus 1 MiB.
#[test]
fn finding_03_a_tiny_upload_cannot_become_a_huge_rig() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path(), &[]);
    let bomb = skinned(65_536, &[], None, 64);
    println!("{} bytes declaring 64 × 65,536 vertices", bomb.len());
    assert!(bomb.len() < 4096);
    std::thread::sleep(Duration::from_millis(200));
    reset_peak(&p);
    let (rss0, _) = rss(&p);
    let before = cpu(&p);
    let a = upload(&p.addr, &bomb, &[]);
    let spent = cpu(&p) - before;
    let (_, peak) = rss(&p);
    println!(
        "{} in {spent:?} of CPU, peak RSS +{} MB: {}",
        a.status,
        (peak.saturating_sub(rss0)) >> 20,
        a.text()
    );
    assert_eq!(a.status, 422, "{}", a.text());
    assert_eq!(a.slug(), "/problems/rig-limit");
    assert!(a.text().contains("decoded accessor bytes"), "{}", a.text());
    assert!(spent < Duration::from_millis(200), "{spent:?}");
    assert!(
        peak.saturating_sub(rss0) < 32 << 20,
        "peak RSS grew by {}",
        peak - rss0
    );
    // One instance of one view-less primitive of 19,998 vertices (880 KB
    // decoded) is within the allowance.
    let one = skinned(19_998, &[], None, 1);
    let a = upload(&p.addr, &one, &[]);
    assert_eq!(a.status, 201, "{}", a.text());
}

/// Finding 4: JSON bodies were accepted with any `Content-Type` and any
/// `Origin`: a page on another site could send a "simple" `text/plain`
/// POST that stored an 86 MB subdivided rig each time.
#[test]
fn finding_04_a_page_on_another_site_cannot_post() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path(), &[]);
    let id = upload_fixture(&p.addr, "RiggedSimple.glb");
    let body = br#"{"joints": ["node_2"], "scheme": "1:4", "levels": 4}"#;
    let path = format!("/v1/rigs/{id}/subdivide");
    let a = request(
        &p.addr,
        "POST",
        &path,
        &[
            ("Content-Type", "text/plain"),
            ("Origin", "http://evil.example"),
        ],
        body,
    );
    assert_eq!(a.status, 403, "{}", a.text());
    assert_eq!(a.slug(), "/problems/origin-not-allowed");
    let a = request(
        &p.addr,
        "POST",
        &path,
        &[("Content-Type", "text/plain")],
        body,
    );
    assert_eq!(a.status, 415, "{}", a.text());
    assert_eq!(a.slug(), "/problems/unsupported-media-type");
    let a = request(
        &p.addr,
        "POST",
        &path,
        &[JSON, ("Origin", "http://evil.example")],
        body,
    );
    assert_eq!(a.status, 403, "{}", a.text());
    let list = request(&p.addr, "GET", "/v1/rigs", &[], b"").json();
    assert_eq!(
        list["rigs"].as_array().unwrap().len(),
        1,
        "nothing was stored"
    );
    // The server's own pages (Origin = its own address) are served.
    let own = format!("http://{}", p.addr);
    let a = request(
        &p.addr,
        "POST",
        &path,
        &[JSON, ("Origin", &own)],
        br#"{"joints": ["node_2"]}"#,
    );
    assert_eq!(a.status, 201, "{}", a.text());
}

/// Finding 5: four idle connections announcing 256 MiB each and sending
/// nothing held the whole upload budget, and every real upload got 503.
/// The budget now counts bytes received, and a body that sends nothing
/// is cut after `--body-idle-timeout`.
#[test]
fn finding_05_announced_uploads_hold_no_budget() {
    let dir = tempfile::tempdir().unwrap();
    let idle_uploads = |addr: &str| -> Vec<TcpStream> {
        (0..4)
            .map(|_| {
                let mut s = TcpStream::connect(addr).unwrap();
                write!(
                    s,
                    "POST /v1/rigs HTTP/1.1\r\nHost: {addr}\r\nContent-Type: model/gltf-binary\r\nContent-Length: 268435456\r\n\r\n"
                )
                .unwrap();
                s
            })
            .collect()
    };
    // The defaults: four announced 256 MiB uploads are the whole budget.
    let p = serve(dir.path(), &[]);
    let held = idle_uploads(&p.addr);
    std::thread::sleep(Duration::from_millis(300));
    let a = request(
        &p.addr,
        "POST",
        "/v1/rigs",
        &[("Content-Type", "model/gltf-binary")],
        &fixture("RiggedSimple.glb"),
    );
    assert_eq!(
        a.status,
        201,
        "a real upload beside four idle ones: {}",
        a.text()
    );
    drop(held);
    // The idle ones are cut with 408 once they have sent nothing for the
    // body idle time.
    let p = serve(
        dir.path().join("q").as_path(),
        &["--body-idle-timeout", "2s"],
    );
    let idle = idle_uploads(&p.addr);
    let t = Instant::now();
    for mut s in idle {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut raw = Vec::new();
        let _ = s.read_to_end(&mut raw);
        let text = String::from_utf8_lossy(&raw);
        assert!(text.starts_with("HTTP/1.1 408"), "{text}");
        assert!(text.contains("body-timeout"), "{text}");
    }
    println!("idle bodies cut after {:?}", t.elapsed());
    assert!(t.elapsed() < Duration::from_secs(4));
}

/// Finding 6: no Host allow-list, and the WebSocket Origin check took
/// `Origin == Host`: a DNS-rebinding page on `evil.example` could read and
/// delete every rig of a loopback server.
#[test]
fn finding_06_dns_rebinding_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path(), &[]);
    let id = upload_fixture(&p.addr, "RiggedSimple.glb");
    let port = p.addr.rsplit(':').next().unwrap();
    let evil = format!("evil.example:{port}");
    let a = request(&p.addr, "GET", "/v1/rigs", &[("Host", &evil)], b"");
    assert_eq!(a.status, 421, "{}", a.text());
    assert_eq!(a.slug(), "/problems/host-not-allowed");
    let a = request(
        &p.addr,
        "DELETE",
        &format!("/v1/rigs/{id}"),
        &[("Host", &evil)],
        b"",
    );
    assert_eq!(a.status, 421);
    let origin = format!("http://{evil}");
    let a = request(
        &p.addr,
        "GET",
        &format!("/v1/rigs/{id}/stream"),
        &[
            ("Host", &evil),
            ("Origin", &origin),
            ("Upgrade", "websocket"),
            ("Connection", "Upgrade"),
            ("Sec-WebSocket-Version", "13"),
            ("Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="),
        ],
        b"",
    );
    assert_eq!(a.status, 421, "{}", a.head);
    // Loopback names are the server's own.
    for host in [
        format!("localhost:{port}"),
        format!("127.0.0.1:{port}"),
        format!("[::1]:{port}"),
    ] {
        assert_eq!(
            request(&p.addr, "GET", "/v1/rigs", &[("Host", &host)], b"").status,
            200,
            "{host}"
        );
    }
    // An allow-list names the others.
    let q = serve(
        dir.path().join("q").as_path(),
        &["--allowed-hosts", "rigs.example"],
    );
    let a = request(&q.addr, "GET", "/v1/rigs", &[("Host", "rigs.example")], b"");
    assert_eq!(a.status, 200);
    let a = request(&q.addr, "GET", "/v1/rigs", &[("Host", "localhost")], b"");
    assert_eq!(a.status, 421);
}

/// Finding 7: with `--token alice,bob`, bob listed alice's rig,
/// downloaded its GLB and deleted it. Tokens now speak for tenants.
#[test]
fn finding_07_one_tenant_cannot_reach_anothers_rig() {
    let dir = tempfile::tempdir().unwrap();
    let (p, alice, bob) = two_tenants(dir.path(), &[]);
    let a = request(
        &p.addr,
        "POST",
        "/v1/rigs",
        &[("Content-Type", "model/gltf-binary"), alice],
        &fixture("RiggedSimple.glb"),
    );
    assert_eq!(a.status, 201, "{}", a.text());
    let id = a.json()["id"].as_str().unwrap().to_owned();
    let list = request(&p.addr, "GET", "/v1/rigs", &[bob], b"");
    assert_eq!(list.status, 200);
    assert!(!list.text().contains(&id), "bob lists alice's rig");
    for (method, path) in [
        ("GET", format!("/v1/rigs/{id}/gltf")),
        ("DELETE", format!("/v1/rigs/{id}")),
    ] {
        let a = request(&p.addr, method, &path, &[bob], b"");
        assert_eq!(a.status, 404, "{method} {path}: {}", a.text());
    }
    let a = request(
        &p.addr,
        "GET",
        &format!("/v1/rigs/{id}/gltf"),
        &[alice],
        b"",
    );
    assert_eq!(a.status, 200, "alice's rig is still there");
    assert_eq!(a.body, {
        let r = request(
            &p.addr,
            "GET",
            &format!("/v1/rigs/{id}/gltf"),
            &[alice],
            b"",
        );
        r.body
    });
}

/// Finding 8: the listing had no pages, metadata no total size (16 MB of
/// joint names made each listing 16 MB), and a client that never read an
/// answer was never timed out. Metadata now has a limit, the listing is
/// paged, and a connection whose writes stall is dropped.
#[test]
fn finding_08_metadata_listings_and_stalled_readers_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path(), &[]);
    let names = long_names(1000, 16 * 1024);
    println!("{} MB of joint names", names.len() >> 20);
    let a = upload(&p.addr, &names, &[]);
    assert_eq!(a.status, 422, "{}", &a.text()[..a.text().len().min(300)]);
    assert!(a.text().contains("metadata bytes"), "{}", a.text());
    // Listing: pages of at most `limit`, each after the one before.
    for _ in 0..5 {
        upload_fixture(&p.addr, "SimpleSkin.gltf");
    }
    let mut seen = Vec::new();
    let mut cursor = String::new();
    loop {
        let path = if cursor.is_empty() {
            "/v1/rigs?limit=2".to_owned()
        } else {
            format!("/v1/rigs?limit=2&cursor={cursor}")
        };
        let page = request(&p.addr, "GET", &path, &[], b"").json();
        let rigs = page["rigs"].as_array().unwrap();
        assert!(rigs.len() <= 2);
        seen.extend(rigs.iter().map(|r| r["id"].as_str().unwrap().to_owned()));
        match page["next_cursor"].as_str() {
            Some(c) => cursor = c.to_owned(),
            None => break,
        }
    }
    let mut unique = seen.clone();
    unique.sort();
    unique.dedup();
    assert_eq!((seen.len(), unique.len()), (5, 5), "every rig once");
    assert_eq!(
        request(&p.addr, "GET", "/v1/rigs?limit=1001", &[], b"").status,
        400
    );
    assert_eq!(
        request(&p.addr, "GET", "/v1/rigs?cursor=nope", &[], b"").status,
        400
    );
    // A client that asks for 16 MB and reads nothing is dropped.
    let p = serve(dir.path().join("q").as_path(), &["--write-timeout", "1s"]);
    let id = upload_fixture(&p.addr, "CesiumMan.gltf");
    let poses: Vec<serde_json::Value> = (0..400).map(|_| json!({"joints": {}})).collect();
    let body = json!({"poses": poses}).to_string();
    let sock = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    sock.connect(&p.addr.parse::<std::net::SocketAddr>().unwrap().into())
        .unwrap();
    let mut s: TcpStream = sock.into();
    write!(
        s,
        "POST /v1/rigs/{id}/deform/batch HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        p.addr,
        body.len()
    )
    .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut got = Vec::new();
    let _ = s.read_to_end(&mut got);
    println!(
        "a reader stalled for 4 s got {} of 16 MB before the server closed",
        got.len()
    );
    assert!(
        got.starts_with(b"HTTP/1.1 200"),
        "{:?}",
        String::from_utf8_lossy(&got[..got.len().min(100)])
    );
    assert!(got.len() < 8 << 20, "the stalled answer was kept going");
}

/// Finding 10: WebSockets had no idle timeout, and viewers on made-up
/// channel names took every channel of a rig (the next poster got 503).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn finding_10_idle_websockets_close_and_viewers_open_no_channel() {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::Message;
    let dir = tempfile::tempdir().unwrap();
    let rig_on = |addr: &str| {
        let a = addr.to_owned();
        tokio::task::spawn_blocking(move || upload_fixture(&a, "RiggedSimple.glb"))
    };
    let viewers = |addr: String, id: String, n: usize| async move {
        let mut out = Vec::new();
        for k in 0..n {
            let url = format!("ws://{addr}/v1/rigs/{id}/watch?channel=made-up-{k}");
            out.push(tokio_tungstenite::connect_async(url).await.unwrap().0);
        }
        out
    };
    // The defaults: 64 channels a rig, and 64 viewers on made-up names.
    let p = serve(dir.path(), &[]);
    let id = rig_on(&p.addr).await.unwrap();
    let squatters = viewers(p.addr.clone(), id.clone(), 64).await;
    let poster = tokio_tungstenite::connect_async(format!(
        "ws://{}/v1/rigs/{id}/stream?channel=real",
        p.addr
    ))
    .await;
    assert!(
        poster.is_ok(),
        "64 viewers on made-up names lock a poster out: {:?}",
        poster.err()
    );
    drop((squatters, poster));
    let p = serve(dir.path().join("q").as_path(), &["--ws-idle-timeout", "1s"]);
    let addr = p.addr.clone();
    let id = rig_on(&addr).await.unwrap();
    let squatters = viewers(addr.clone(), id.clone(), 4).await;
    let poster =
        tokio_tungstenite::connect_async(format!("ws://{addr}/v1/rigs/{id}/stream?channel=real"))
            .await;
    // Idle sessions are closed with 4008: the squatters (no poster) and
    // the poster (no message), each within the idle time and a little.
    let t = Instant::now();
    let mut codes = Vec::new();
    for mut ws in squatters.into_iter().chain([poster.unwrap().0]) {
        let code = loop {
            match tokio::time::timeout(Duration::from_secs(5), ws.next()).await {
                Ok(Some(Ok(Message::Close(Some(f))))) => break u16::from(f.code),
                Ok(Some(Ok(_))) => continue,
                other => panic!("expected a close frame, got {other:?}"),
            }
        };
        codes.push(code);
    }
    println!("idle sessions closed after {:?}", t.elapsed());
    assert!(codes.iter().all(|&c| c == 4008), "{codes:?}");
    assert!(t.elapsed() < Duration::from_secs(3));
}

/// Tenants alice and bob, the server's flags; (server, alice, bob).
fn two_tenants(
    dir: &std::path::Path,
    flags: &[&str],
) -> (
    Process,
    (&'static str, &'static str),
    (&'static str, &'static str),
) {
    let tokens = dir.join("tokens");
    std::fs::write(&tokens, "alice-secret-1 alice\nbob-secret-2 bob\n").unwrap();
    let mut all = vec!["--token-file", tokens.to_str().unwrap()];
    all.extend_from_slice(flags);
    let p = serve(dir, &all);
    (
        p,
        ("Authorization", "Bearer alice-secret-1"),
        ("Authorization", "Bearer bob-secret-2"),
    )
}

/// Review of issue 24 (a stranger's attack on this change), 1 and 2: one
/// tenant's long jobs took every place of the compute gate (34 analyzes:
/// another tenant's deform got 503), and cancelled jobs piled up on the
/// cores. Long jobs now wait, holding no place, for one of the tenant's
/// share of `--max-long-jobs`, held until the job has stopped.
#[test]
fn review_one_tenants_long_jobs_neither_starve_another_nor_pile_up() {
    let dir = tempfile::tempdir().unwrap();
    let (p, alice, bob) = two_tenants(dir.path(), &["--max-inflight", "4", "--max-long-jobs", "2"]);
    let a = request(
        &p.addr,
        "POST",
        "/v1/rigs",
        &[("Content-Type", "model/gltf-binary"), alice],
        &fixture("RiggedSimple.glb"),
    );
    assert_eq!(a.status, 201, "{}", a.text());
    let rig = a.json()["id"].as_str().unwrap().to_owned();
    // Bob sends 8 uploads of a 15 MB rig at once: each import is a long job.
    let big = std::sync::Arc::new(humanoid_glb(300_000));
    let addr = p.addr.clone();
    let uploads: Vec<_> = (0..8)
        .map(|_| {
            let (big, addr) = (std::sync::Arc::clone(&big), addr.clone());
            std::thread::spawn(move || {
                request(
                    &addr,
                    "POST",
                    "/v1/rigs",
                    &[
                        ("Content-Type", "model/gltf-binary"),
                        ("Authorization", "Bearer bob-secret-2"),
                    ],
                    &big,
                )
                .status
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    // Meanwhile alice deforms: her frames are not behind bob's queue.
    let mut alice_statuses = Vec::new();
    for _ in 0..5 {
        let a = request(
            &p.addr,
            "POST",
            &format!("/v1/rigs/{rig}/deform"),
            &[JSON, alice],
            br#"{"pose": {"joints": {}}}"#,
        );
        alice_statuses.push(a.status);
        std::thread::sleep(Duration::from_millis(50));
    }
    let metrics = request(
        &p.addr,
        "GET",
        "/metrics",
        &[("Authorization", "Bearer bob-secret-2")],
        b"",
    );
    let bob_statuses: Vec<u16> = uploads.into_iter().map(|t| t.join().unwrap()).collect();
    println!("alice's deforms: {alice_statuses:?}; bob's uploads: {bob_statuses:?}");
    assert!(
        alice_statuses.iter().all(|&s| s == 200),
        "alice: {alice_statuses:?}"
    );
    // Bob's uploads waited their turn: every one stored, none refused.
    assert!(
        bob_statuses.iter().all(|&s| s == 201),
        "bob: {bob_statuses:?}"
    );
    assert_eq!(metrics.status, 200);
    let _ = bob;
}

/// Review of issue 24, 3: a configuration PUT stored its joint names as
/// sent (a joint `"000…0001"` of a megabyte resolves to joint 1), past
/// `--max-metadata` and outside every quota. The PUT now checks the
/// metadata it would store.
#[test]
fn review_a_configuration_cannot_grow_metadata_past_its_limit() {
    let dir = tempfile::tempdir().unwrap();
    let p = serve(dir.path(), &["--max-metadata", "64KiB"]);
    let id = upload_fixture(&p.addr, "RiggedSimple.glb");
    let padded = format!("{}1", "0".repeat(200_000));
    let body = json!({"binding": "weights", "joints": [{"joint": padded}]}).to_string();
    let a = request(
        &p.addr,
        "PUT",
        &format!("/v1/rigs/{id}/bones-blending"),
        &[JSON],
        body.as_bytes(),
    );
    assert_eq!(a.status, 422, "{}", a.text());
    assert!(a.text().contains("metadata bytes"), "{}", a.text());
    let meta = std::fs::metadata(dir.path().join("data/rigs").join(&id).join("meta.json")).unwrap();
    assert!(meta.len() < 64 << 10, "meta.json is {} bytes", meta.len());
    // A configuration of a sensible size is still stored.
    let a = request(
        &p.addr,
        "PUT",
        &format!("/v1/rigs/{id}/bones-blending"),
        &[JSON],
        br#"{"binding": "weights", "joints": [{"joint": "node_2"}]}"#,
    );
    assert_eq!(a.status, 200, "{}", a.text());
}

/// Review of issue 24, 5: with tenants, `/metrics` still showed every
/// tenant the server-wide series (rigs stored, memory, requests by
/// route) and `/readyz` the rig count: how much the others store and
/// when. A tenant now sees the series that name it or its rigs; the
/// `--operator-tenant` sees all.
#[test]
fn review_tenants_see_no_server_wide_series() {
    let dir = tempfile::tempdir().unwrap();
    let tokens = dir.path().join("tokens");
    std::fs::write(
        &tokens,
        "alice-secret-1 alice\nbob-secret-2 bob\nops-secret-3 ops\n",
    )
    .unwrap();
    let p = serve(
        dir.path(),
        &[
            "--token-file",
            tokens.to_str().unwrap(),
            "--operator-tenant",
            "ops",
        ],
    );
    let auth = |t: &'static str| ("Authorization", t);
    let a = request(
        &p.addr,
        "POST",
        "/v1/rigs",
        &[
            ("Content-Type", "model/gltf-binary"),
            auth("Bearer alice-secret-1"),
        ],
        &fixture("RiggedSimple.glb"),
    );
    assert_eq!(a.status, 201);
    let rig = a.json()["id"].as_str().unwrap().to_owned();
    let bob = request(
        &p.addr,
        "GET",
        "/metrics",
        &[auth("Bearer bob-secret-2")],
        b"",
    )
    .text();
    for global in [
        "skinwire_rigs_stored",
        "skinwire_rig_memory_bytes",
        "skinwire_http_requests_total",
    ] {
        assert!(!bob.contains(global), "bob sees {global}");
    }
    assert!(bob.contains("tenant=\"bob\""), "bob sees his own series");
    assert!(!bob.contains(&rig), "bob sees alice's rig");
    let ops = request(
        &p.addr,
        "GET",
        "/metrics",
        &[auth("Bearer ops-secret-3")],
        b"",
    )
    .text();
    assert!(
        ops.contains("skinwire_rigs_stored 1"),
        "the operator sees the server"
    );
    assert!(ops.contains(&rig), "and every tenant's rigs");
    let ready = request(&p.addr, "GET", "/readyz", &[], b"").json();
    assert_eq!(ready, json!({"status": "ready"}));
}

mod race {
    //! Finding 11, in process: a DELETE that won the race with the reload
    //! of an evicted rig left the reload's bytes in `rig_memory_bytes` and
    //! a `pool_workspace_bytes` series for a rig no longer there, and each
    //! reload added a pool's worth more.

    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    use axum::body::Body;
    use axum::http::Request;
    use skinwire::service::{AppState, ServiceConfig, app};
    use skinwire::store::{FsStore, RigStore, StoreError};
    use skinwire::streams::InProcess;

    use super::common::service::{TempDir, call, metrics_text, post_json, upload};

    /// `FsStore` whose reads of `rig.glb` (the last blob a reload reads)
    /// wait, once read, while `hold` is
    /// set: the DELETE then comes between the reload's read and its
    /// registering the decoded rig.
    struct HeldReads {
        inner: FsStore,
        hold: Arc<AtomicBool>,
    }

    impl RigStore for HeldReads {
        fn put(&self, rig: &str, key: &str, bytes: &[u8]) -> Result<(), StoreError> {
            self.inner.put(rig, key, bytes)
        }
        fn get(&self, rig: &str, key: &str) -> Result<Option<Vec<u8>>, StoreError> {
            let read = self.inner.get(rig, key);
            while key == "rig.glb" && self.hold.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(5));
            }
            read
        }
        fn list(&self) -> Result<Vec<String>, StoreError> {
            self.inner.list()
        }
        fn delete(&self, rig: &str) -> Result<(), StoreError> {
            self.inner.delete(rig)
        }
        fn describe(&self) -> String {
            self.inner.describe()
        }
    }

    fn gauge(text: &str, name: &str) -> Vec<String> {
        text.lines()
            .filter(|l| l.starts_with(name))
            .map(str::to_owned)
            .collect()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn finding_11_a_delete_racing_a_reload_leaves_no_memory() {
        let dir = TempDir::new("race");
        let hold = Arc::new(AtomicBool::new(false));
        let store = HeldReads {
            inner: FsStore::open(&dir.0).unwrap(),
            hold: Arc::clone(&hold),
        };
        // Room for one decoded rig: the second upload evicts the first.
        let config = ServiceConfig {
            rig_memory_budget: 400_000,
            ..ServiceConfig::default()
        };
        let s = AppState::new(config, Arc::new(store), Arc::new(InProcess::default()));
        s.load().await;
        let router = app(s.clone());
        let first = upload(&router, "CesiumMan.gltf").await;
        let deform = post_json(
            &format!("/v1/rigs/{first}/deform"),
            serde_json::json!({"pose": {"joints": {}}}),
        );
        assert_eq!(call(&router, deform).await.status, 200);
        let _second = upload(&router, "CesiumMan.gltf").await;
        let text = metrics_text(&router).await;
        assert!(
            !gauge(&text, "skinwire_rig_resident_bytes")
                .iter()
                .any(|l| l.contains(&first)),
            "the first rig was evicted"
        );
        // A deform reloads the first rig; its read of `rig.glb` is held
        // until the DELETE has gone through.
        hold.store(true, Ordering::SeqCst);
        let reload = tokio::spawn({
            let router = router.clone();
            let path = format!("/v1/rigs/{first}/deform");
            async move {
                call(
                    &router,
                    post_json(&path, serde_json::json!({"pose": {"joints": {}}})),
                )
                .await
                .status
            }
        });
        tokio::time::sleep(Duration::from_millis(200)).await;
        let del = call(
            &router,
            Request::delete(format!("/v1/rigs/{first}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert_eq!(del.status, 204);
        hold.store(false, Ordering::SeqCst);
        let status = reload.await.unwrap();
        println!("the reload racing the DELETE answered {status}");
        let text = metrics_text(&router).await;
        for series in [
            "skinwire_rig_resident_bytes",
            "skinwire_rig_array_bytes",
            "skinwire_pool_workspace_bytes",
        ] {
            assert!(
                !gauge(&text, series).iter().any(|l| l.contains(&first)),
                "a series of the deleted rig is left: {:?}",
                gauge(&text, series)
            );
        }
        // What memory reports is exactly the one rig still loaded.
        let resident: i64 = gauge(&text, "skinwire_rig_resident_bytes{")
            .iter()
            .map(|l| l.rsplit(' ').next().unwrap().parse::<i64>().unwrap())
            .sum();
        let memory: i64 = gauge(&text, "skinwire_rig_memory_bytes ")[0]
            .rsplit(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(memory, resident, "rig memory counts only rigs in memory");
    }
}
