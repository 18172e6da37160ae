//! Replicas on NATS (issue 14), with real servers: a `nats-server -js`
//! (Debian's, 2.9.10) on a free port and a temporary store folder, and
//! three `skinwire serve` processes with `--store nats://… --fanout
//! nats://…`. Nothing is mocked.

mod common;

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::process::{Process, http, listed, serve_command, start};
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::Message;

/// Debian's nats-server (in /usr/sbin), installed with apt once when
/// missing (as `.ci/run` does), else a failure that says what to install.
fn nats_binary() -> PathBuf {
    static INSTALL: std::sync::Once = std::sync::Once::new();
    let path = PathBuf::from("/usr/sbin/nats-server");
    INSTALL.call_once(|| {
        if !path.exists() {
            let _ = Command::new("sh")
                .args([
                    "-c",
                    "apt-get update -qq && apt-get install -y -qq nats-server > /dev/null",
                ])
                .status();
        }
    });
    assert!(
        path.exists(),
        "these tests need Debian's nats-server (apt-get install nats-server)"
    );
    path
}

/// A nats-server with JetStream on `port`, storing in `dir`.
struct Nats {
    child: Child,
    port: u16,
}

impl Nats {
    fn start(dir: &Path, port: u16) -> Self {
        Self::start_with(dir, port, "")
    }

    /// With `conf` as its configuration file's text.
    fn start_with(dir: &Path, port: u16, conf: &str) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let conf_path = dir.join("nats.conf");
        std::fs::write(&conf_path, conf).unwrap();
        let child = Command::new(nats_binary())
            .arg("-c")
            .arg(&conf_path)
            .args(["-js", "-a", "127.0.0.1", "-p", &port.to_string(), "-sd"])
            .arg(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start nats-server");
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(
                Instant::now() < deadline,
                "nats-server did not listen on {port}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        Self { child, port }
    }

    fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    fn stop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Nats {
    fn drop(&mut self) {
        self.stop();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn replica(dir: &Path, tag: &str, nats: &str) -> Process {
    let mut cmd = serve_command(&dir.join(tag));
    cmd.args(["--store", nats, "--fanout", nats]);
    start(cmd)
}

fn upload(addr: &str, fixture: &str) -> String {
    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(fixture),
    )
    .unwrap();
    let (status, body) = http(addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes).unwrap();
    assert_eq!(status, 201, "{body}");
    serde_json::from_str::<serde_json::Value>(&body).unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// The frame of `pose` with `method`, as JSON positions.
fn deform(addr: &str, id: &str, method: &str) -> (u16, String) {
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let body = serde_json::json!({
        "method": method,
        "normals": true,
        "pose": {"joints": {"node_3": {"delta_rotation": [0.0, 0.0, h, h]}}}
    });
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    use std::io::{Read, Write};
    let b = body.to_string();
    write!(
        s,
        "POST /v1/rigs/{id}/deform HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nAccept: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{b}",
        b.len()
    )
    .unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).unwrap();
    let status = raw[9..12].parse().unwrap();
    (
        status,
        raw.split("\r\n\r\n").nth(1).unwrap_or("").to_owned(),
    )
}

fn wait_until(what: &str, limit: Duration, mut f: impl FnMut() -> bool) -> Duration {
    let t = Instant::now();
    while !f() {
        assert!(t.elapsed() < limit, "{what} within {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
    t.elapsed()
}

#[test]
fn rigs_and_configurations_are_shared_and_deletes_reach_every_replica() {
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start(&dir.path().join("js"), free_port());
    let (a, b, c) = (
        replica(dir.path(), "a", &nats.url()),
        replica(dir.path(), "b", &nats.url()),
        replica(dir.path(), "c", &nats.url()),
    );
    let id = upload(&a.addr, "RiggedSimple.glb");
    // Listed and deformed on B, byte for byte as on A.
    let seen = wait_until("B lists the rig", Duration::from_secs(2), || {
        listed(&b.addr).contains(&id)
    });
    println!("a rig uploaded on A is listed on B after {seen:?}");
    let on_a = deform(&a.addr, &id, "lbs");
    let on_b = deform(&b.addr, &id, "lbs");
    assert_eq!(on_a.0, 200, "{}", on_a.1);
    assert_eq!(on_a, on_b, "B's frame is A's");

    // A bones-blending configuration PUT on B changes A's frames.
    let before = deform(&a.addr, &id, "bones_blending");
    let config = serde_json::json!({"binding": "weights", "joints": [{"joint": "node_3", "t_curve": "smoothstep"}]});
    let (status, body) = http(
        &b.addr,
        "PUT",
        &format!("/v1/rigs/{id}/bones-blending"),
        "application/json",
        config.to_string().as_bytes(),
    )
    .unwrap();
    assert_eq!(status, 200, "{body}");
    let after_b = deform(&b.addr, &id, "bones_blending");
    assert_ne!(after_b, before, "the configuration changes B's frames");
    let took = wait_until(
        "A follows B's configuration",
        Duration::from_secs(1),
        || deform(&a.addr, &id, "bones_blending") == after_b,
    );
    println!("B's bones-blending configuration reached A after {took:?}");

    // DELETE on C: 404 on A within a second.
    let (status, _) = http(
        &c.addr,
        "DELETE",
        &format!("/v1/rigs/{id}"),
        "application/json",
        b"",
    )
    .unwrap();
    assert_eq!(status, 204);
    let took = wait_until("A answers 404", Duration::from_secs(1), || {
        http(
            &a.addr,
            "GET",
            &format!("/v1/rigs/{id}"),
            "application/json",
            b"",
        )
        .unwrap()
        .0 == 404
    });
    println!("C's DELETE reached A after {took:?}");
    assert_eq!(deform(&b.addr, &id, "lbs").0, 404);
}

/// One NATS (its store folder and port), one replica on it with
/// RiggedSimple uploaded, and that rig's LBS frame.
struct Solo {
    js: PathBuf,
    port: u16,
    nats: Nats,
    a: Process,
    id: String,
    frame: (u16, String),
}

fn solo(dir: &Path) -> Solo {
    let port = free_port();
    let js = dir.join("js");
    let nats = Nats::start(&js, port);
    let a = replica(dir, "a", &nats.url());
    let id = upload(&a.addr, "RiggedSimple.glb");
    let frame = deform(&a.addr, &id, "lbs");
    Solo {
        js,
        port,
        nats,
        a,
        id,
        frame,
    }
}

#[test]
fn rigs_survive_a_nats_restart() {
    let dir = tempfile::tempdir().unwrap();
    let Solo {
        js,
        port,
        mut nats,
        a,
        id,
        frame,
    } = solo(dir.path());
    drop(a);
    nats.stop();
    let nats = Nats::start(&js, port);
    let b = replica(dir.path(), "b", &nats.url());
    wait_until(
        "the restarted store lists the rig",
        Duration::from_secs(3),
        || listed(&b.addr) == vec![id.clone()],
    );
    assert_eq!(
        deform(&b.addr, &id, "lbs"),
        frame,
        "the same rig, the same frame"
    );
}

/// NATS here takes messages of at most 16 KiB, so each 39 KB frame
/// travels in three parts and is put together on B and C.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_poster_on_one_replica_reaches_viewers_on_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start_with(&dir.path().join("js"), free_port(), "max_payload: 16384\n");
    let url = nats.url();
    let (a, b, c) = tokio::task::spawn_blocking({
        let d = dir.path().to_path_buf();
        move || {
            (
                replica(&d, "a", &url),
                replica(&d, "b", &url),
                replica(&d, "c", &url),
            )
        }
    })
    .await
    .unwrap();
    let id = tokio::task::spawn_blocking({
        let addr = a.addr.clone();
        let bytes = std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/CesiumMan.gltf"),
        )
        .unwrap();
        move || {
            let (s, body) = http(&addr, "POST", "/v1/rigs", "model/gltf+json", &bytes).unwrap();
            assert_eq!(s, 201, "{body}");
            serde_json::from_str::<serde_json::Value>(&body).unwrap()["id"]
                .as_str()
                .unwrap()
                .to_owned()
        }
    })
    .await
    .unwrap();
    for addr in [&b.addr, &c.addr] {
        let addr = addr.clone();
        let id = id.clone();
        tokio::task::spawn_blocking(move || {
            wait_until(
                "the rig reaches every replica",
                Duration::from_secs(2),
                || listed(&addr).contains(&id),
            )
        })
        .await
        .unwrap();
    }
    let ws = |addr: &str, path: String| {
        let url = format!("ws://{addr}{path}");
        async move { connect_async(url).await.expect("upgrade").0 }
    };
    let mut on_b = ws(&b.addr, format!("/v1/rigs/{id}/watch?channel=demo")).await;
    // C's viewer never reads: it must not slow B.
    let _stuck = ws(&c.addr, format!("/v1/rigs/{id}/watch?channel=demo")).await;
    let mut on_c = ws(&c.addr, format!("/v1/rigs/{id}/watch?channel=demo")).await;
    let mut poster = ws(&a.addr, format!("/v1/rigs/{id}/stream?channel=demo")).await;
    let _hello = poster.next().await;
    let mut last = Vec::new();
    let frames = 60u32;
    let t = Instant::now();
    for seq in 1..=frames {
        poster
            .send(Message::text(
                serde_json::json!({"seq": seq, "clip": {"index": 0, "time": seq as f32 / 30.0}})
                    .to_string(),
            ))
            .await
            .unwrap();
        loop {
            match poster.next().await.unwrap().unwrap() {
                Message::Binary(b) => {
                    last = b.to_vec();
                    break;
                }
                _ => continue,
            }
        }
    }
    println!(
        "{frames} frames of {} bytes posted on A in {:?}",
        last.len(),
        t.elapsed()
    );
    // Each watcher's last frame is the poster's last.
    for (name, viewer) in [("B", &mut on_b), ("C", &mut on_c)] {
        let deadline = Instant::now() + Duration::from_secs(3);
        let mut got = 0;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let msg = tokio::time::timeout(left, viewer.next()).await;
            let Ok(Some(Ok(m))) = msg else {
                panic!("{name}: the poster's last frame did not arrive ({got} frames)")
            };
            if let Message::Binary(b) = m {
                got += 1;
                if b[..] == last[..] {
                    break;
                }
            }
        }
        println!("{name}: {got} frames, the last one equal to the poster's");
    }
}

/// NATS stops for a few seconds under a replica: uploads answer 503 with
/// the reason, `/readyz` fails, a rig already in memory keeps deforming;
/// when NATS is back, uploads work again without restarting skinwire.
#[test]
fn a_nats_outage_refuses_uploads_and_keeps_serving_what_is_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let Solo {
        js,
        port,
        mut nats,
        a,
        id,
        frame,
    } = solo(dir.path());
    nats.stop();
    let t = Instant::now();
    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/RiggedSimple.glb"),
    )
    .unwrap();
    let (status, body) = http(&a.addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes).unwrap();
    println!("upload with NATS down: {status} after {:?}", t.elapsed());
    assert_eq!(status, 503, "{body}");
    assert!(body.contains("store-unavailable"), "{body}");
    wait_until("readyz fails", Duration::from_secs(5), || {
        http(&a.addr, "GET", "/readyz", "application/json", b"")
            .unwrap()
            .0
            == 503
    });
    assert_eq!(
        deform(&a.addr, &id, "lbs"),
        frame,
        "a rig in memory keeps deforming"
    );
    let _nats = Nats::start(&js, port);
    let back = wait_until("uploads work again", Duration::from_secs(15), || {
        http(&a.addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes)
            .unwrap()
            .0
            == 201
    });
    println!("uploads accepted again {back:?} after NATS restarted");
    assert_eq!(
        http(&a.addr, "GET", "/readyz", "application/json", b"")
            .unwrap()
            .0,
        200
    );
    assert_eq!(
        listed(&a.addr).len(),
        2,
        "the first rig and the one stored after the outage"
    );
}
