//! Replicas on NATS (issue 14), with real servers: a `nats-server -js`
//! (Debian's, 2.9.10) on a free port and a temporary store folder, and
//! three `skinwire serve` processes with `--store nats://… --fanout
//! nats://…`. Nothing is mocked.

use crate::common;

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::process::{Process, http, listed, serve_command, start};
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::Message;

type WsClient =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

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

/// Replicas a, b and c on `url`, started off the async threads.
async fn three_replicas(dir: &Path, url: String) -> (Process, Process, Process) {
    let d = dir.to_path_buf();
    tokio::task::spawn_blocking(move || {
        (
            replica(&d, "a", &url),
            replica(&d, "b", &url),
            replica(&d, "c", &url),
        )
    })
    .await
    .unwrap()
}

fn upload(addr: &str, fixture: &str) -> String {
    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(fixture),
    )
    .unwrap();
    let ct = if fixture.ends_with(".gltf") {
        "model/gltf+json"
    } else {
        "model/gltf-binary"
    };
    let (status, body) = http(addr, "POST", "/v1/rigs", ct, &bytes).unwrap();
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

/// A poster on A, viewers on B and C: every frame reaches both, the last
/// within a second, while a viewer on C that reads nothing is skipped
/// (latest wins) and slows no one. NATS here takes messages of at most
/// 16 KiB, so each 39 KB frame travels in three parts, put together on B
/// and C.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_poster_on_one_replica_reaches_viewers_on_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start_with(&dir.path().join("js"), free_port(), "max_payload: 16384\n");
    let url = nats.url();
    let (a, b, c) = three_replicas(dir.path(), url).await;
    let id = tokio::task::spawn_blocking({
        let addr = a.addr.clone();
        move || upload(&addr, "CesiumMan.gltf")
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
    let on_b = ws(&b.addr, format!("/v1/rigs/{id}/watch?channel=demo")).await;
    // C's first viewer never reads: it must slow neither B nor C's other.
    let stuck = ws(&c.addr, format!("/v1/rigs/{id}/watch?channel=demo")).await;
    let on_c = ws(&c.addr, format!("/v1/rigs/{id}/watch?channel=demo")).await;
    // Each reading viewer counts its frames and keeps the last, until the
    // poster's last frame (sent on `done`) arrives or 5 s pass after it.
    let (done_tx, done) = tokio::sync::watch::channel(None::<Vec<u8>>);
    let reader = |name: &'static str, mut v: WsClient| {
        let mut done = done.clone();
        tokio::spawn(async move {
            let mut got = 0u32;
            let mut last = Vec::new();
            let mut deadline = None;
            loop {
                let limit = deadline.unwrap_or(Instant::now() + Duration::from_secs(60));
                tokio::select! {
                    m = tokio::time::timeout_at(limit.into(), v.next()) => match m {
                        Ok(Some(Ok(Message::Binary(b)))) => {
                            got += 1;
                            last = b.to_vec();
                        }
                        Ok(Some(Ok(_))) => {}
                        _ => panic!("{name}: the poster's last frame did not arrive ({got} frames)"),
                    },
                    _ = done.changed(), if deadline.is_none() => {
                        deadline = Some(Instant::now() + Duration::from_secs(5));
                    }
                }
                if let Some(want) = done.borrow().as_ref()
                    && *want == last
                {
                    return (got, Instant::now());
                }
            }
        })
    };
    let (b_task, c_task) = (reader("B", on_b), reader("C", on_c));
    let mut poster = ws(&a.addr, format!("/v1/rigs/{id}/stream?channel=demo")).await;
    let _hello = poster.next().await;
    let mut last = Vec::new();
    // 300 frames of 39 KB at 100 frames/s: 12 MB, past what the stuck
    // viewer's socket buffers hold, so that it is stuck for most of the
    // run, at a rate the reading viewers keep up with.
    let frames = 300u32;
    let t = Instant::now();
    let mut pace = tokio::time::interval(Duration::from_millis(10));
    for seq in 1..=frames {
        pace.tick().await;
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
    let posted = Instant::now();
    println!(
        "{frames} frames of {} bytes posted on A in {:?}",
        last.len(),
        t.elapsed()
    );
    done_tx.send_replace(Some(last));
    // Each watcher's last frame is the poster's last, soon after it was
    // posted, and each saw many frames: a stuck viewer next to them would
    // otherwise have held them at the few frames its buffers took.
    for (name, task) in [("B", b_task), ("C", c_task)] {
        let (got, at) = task.await.unwrap();
        let lag = at.saturating_duration_since(posted);
        println!(
            "{name}: {got} of {frames} frames, the last equal to the poster's, {lag:?} after it was posted"
        );
        assert!(lag < Duration::from_secs(1), "{name} lagged {lag:?}");
        // A third: a reader that falls behind skips frames by design
        // (latest wins), and with the whole `it` binary on two cores one
        // saw under 270 of 300 once; held by the stuck viewer it would see
        // about what that viewer's buffers took (12).
        assert!(
            got >= frames / 3,
            "{name} saw only {got} of {frames} frames"
        );
    }
    // The stuck viewer, read at last: it skipped frames (latest wins)
    // rather than having them queued, and ends on the poster's last.
    let want = done.borrow().clone().unwrap();
    let mut stuck = stuck;
    let mut got = 0u32;
    loop {
        match tokio::time::timeout(Duration::from_secs(5), stuck.next()).await {
            Ok(Some(Ok(Message::Binary(b)))) => {
                got += 1;
                if b[..] == want[..] {
                    break;
                }
            }
            Ok(Some(Ok(_))) => {}
            other => panic!("the stuck viewer never got the last frame ({got} frames): {other:?}"),
        }
    }
    println!("the stuck viewer, read at the end: {got} of {frames} frames, the last one last");
    assert!(
        got < frames,
        "the stuck viewer's frames were skipped, not queued"
    );
    drop((a, b, c));
}

/// NATS stops for 5 s under load: uploads answer 503 with the reason,
/// `/readyz` fails, the REST deforms that keep coming (a rig already in
/// memory) all answer 200 with the frame of before, and a channel on the
/// replica keeps streaming; when NATS is back, uploads work again without
/// restarting skinwire.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_nats_outage_under_load_refuses_uploads_and_keeps_serving_what_is_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let Solo {
        js,
        port,
        mut nats,
        a,
        id,
        frame,
    } = tokio::task::spawn_blocking({
        let d = dir.path().to_path_buf();
        move || solo(&d)
    })
    .await
    .unwrap();
    // Load: a client deforming the rig without pause, checking each answer.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hammer = std::thread::spawn({
        let (addr, id, frame, stop) = (a.addr.clone(), id.clone(), frame.clone(), stop.clone());
        move || {
            let (mut ok, mut bad) = (0u32, 0u32);
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if deform(&addr, &id, "lbs") == frame {
                    ok += 1;
                } else {
                    bad += 1;
                }
            }
            (ok, bad)
        }
    });
    // A poster and a viewer on one channel of this replica.
    let ws = |path: String| {
        let url = format!("ws://{}{path}", a.addr);
        async move { connect_async(url).await.expect("upgrade").0 }
    };
    let mut viewer = ws(format!("/v1/rigs/{id}/watch?channel=local")).await;
    let mut poster = ws(format!("/v1/rigs/{id}/stream?channel=local&echo=false")).await;
    let posting = tokio::spawn(async move {
        let mut pace = tokio::time::interval(Duration::from_millis(20));
        for seq in 0u32.. {
            pace.tick().await;
            let pose = serde_json::json!({"seq": seq, "clip": {"index": 0, "time": (seq % 50) as f32 / 50.0}});
            if poster.send(Message::text(pose.to_string())).await.is_err() {
                return;
            }
        }
    });
    let frames = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let counting = tokio::spawn({
        let frames = frames.clone();
        async move {
            while let Some(Ok(m)) = viewer.next().await {
                if m.is_binary() {
                    frames.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            }
        }
    });
    tokio::time::sleep(Duration::from_millis(500)).await;
    let seen = || frames.load(std::sync::atomic::Ordering::Relaxed);
    assert!(seen() > 5, "the channel streams before the outage");

    nats.stop();
    let outage = Instant::now();
    let before = seen();
    let addr = a.addr.clone();
    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/RiggedSimple.glb"),
    )
    .unwrap();
    let (status, body, took) = tokio::task::spawn_blocking({
        let (addr, bytes) = (addr.clone(), bytes.clone());
        move || {
            let t = Instant::now();
            let (s, b) = http(&addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes).unwrap();
            (s, b, t.elapsed())
        }
    })
    .await
    .unwrap();
    println!("upload with NATS down: {status} after {took:?}");
    assert_eq!(status, 503, "{body}");
    assert!(body.contains("store-unavailable"), "{body}");
    // At once, or as soon as the client sees the connection go (an upload
    // in flight then fails instead of waiting out the 5 s timeout).
    assert!(took < Duration::from_secs(2), "503 after {took:?}");
    let failing = tokio::task::spawn_blocking({
        let addr = addr.clone();
        move || {
            wait_until("readyz fails", Duration::from_secs(5), || {
                http(&addr, "GET", "/readyz", "application/json", b"")
                    .unwrap()
                    .0
                    == 503
            })
        }
    })
    .await
    .unwrap();
    println!("readyz failing {failing:?} after the upload's answer");
    tokio::time::sleep(Duration::from_secs(5).saturating_sub(outage.elapsed())).await;
    let during = seen() - before;
    println!("the channel delivered {during} frames during the 5 s outage");
    assert!(
        during >= 150,
        "the channel kept streaming: {during} frames in 5 s at 50/s"
    );

    let _nats = Nats::start(&js, port);
    let back = tokio::task::spawn_blocking({
        let (addr, bytes) = (addr.clone(), bytes.clone());
        move || {
            wait_until("uploads work again", Duration::from_secs(15), || {
                http(&addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes)
                    .unwrap()
                    .0
                    == 201
            })
        }
    })
    .await
    .unwrap();
    println!("uploads accepted again {back:?} after NATS restarted");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (ok, bad) = hammer.join().unwrap();
    println!("deforms during the run: {ok} with the right frame, {bad} otherwise");
    assert_eq!(bad, 0, "every deform answered with the frame of before");
    assert!(ok > 100, "the load ran: {ok} deforms");
    posting.abort();
    counting.abort();
    tokio::task::spawn_blocking(move || {
        assert_eq!(
            http(&addr, "GET", "/readyz", "application/json", b"")
                .unwrap()
                .0,
            200
        );
        assert_eq!(
            listed(&addr).len(),
            2,
            "the first rig and the one stored after the outage"
        );
    })
    .await
    .unwrap();
    drop(a);
}

/// A replica started before its NATS: it says so, listens, fails
/// `/readyz` and refuses uploads with 503; once NATS answers it becomes
/// ready and stores rigs, without a restart.
#[test]
fn a_replica_started_before_nats_is_not_ready_until_nats_answers() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let url = format!("nats://127.0.0.1:{port}");
    let a = replica(dir.path(), "a", &url);
    let said = a
        .early_log
        .iter()
        .any(|l| l.contains("NATS does not answer"));
    assert!(said, "the server says NATS is down: {:?}", a.early_log);
    let (status, body) = http(&a.addr, "GET", "/readyz", "application/json", b"").unwrap();
    assert_eq!(status, 503, "{body}");
    println!("readyz with no NATS: {status} {body}");
    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/RiggedSimple.glb"),
    )
    .unwrap();
    let (status, body) = http(&a.addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes).unwrap();
    assert_eq!(status, 503, "{body}");
    assert!(body.contains("store-unavailable"), "{body}");

    let _nats = Nats::start(&dir.path().join("js"), port);
    let took = wait_until("readyz passes", Duration::from_secs(15), || {
        http(&a.addr, "GET", "/readyz", "application/json", b"")
            .unwrap()
            .0
            == 200
    });
    println!("ready {took:?} after NATS started");
    let id = upload(&a.addr, "RiggedSimple.glb");
    assert_eq!(listed(&a.addr), vec![id.clone()]);
    assert_eq!(deform(&a.addr, &id, "lbs").0, 200);
}

/// The sequence number of an `SKW1` frame (bytes 4..8, little-endian).
fn seq_of(frame: &[u8]) -> u32 {
    assert_eq!(&frame[..4], b"SKW1", "a frame");
    u32::from_le_bytes(frame[4..8].try_into().unwrap())
}

/// Eight clients upload to A; A is killed with SIGKILL mid-way. Every
/// upload A answered 201 is readable and deformable on B, and after
/// nats-server restarts (JetStream on disk) still is. A viewer of a
/// channel on A reconnects to C and goes on seeing the poster's frames.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_replica_loses_no_acknowledged_upload_and_its_viewers_move_on() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let js = dir.path().join("js");
    let mut nats = Nats::start(&js, port);
    let url = nats.url();
    let (mut a, b, c) = three_replicas(dir.path(), url).await;
    let rig = tokio::task::spawn_blocking({
        let addr = b.addr.clone();
        move || upload(&addr, "RiggedSimple.glb")
    })
    .await
    .unwrap();
    for addr in [a.addr.clone(), c.addr.clone()] {
        let rig = rig.clone();
        tokio::task::spawn_blocking(move || {
            wait_until("every replica has the rig", Duration::from_secs(2), || {
                listed(&addr).contains(&rig)
            })
        })
        .await
        .unwrap();
    }

    // A poster on B drives channel "live"; a viewer watches it on A.
    let ws = |addr: &str, path: String| {
        let url = format!("ws://{addr}{path}");
        async move { connect_async(url).await.expect("upgrade").0 }
    };
    let mut viewer = ws(&a.addr, format!("/v1/rigs/{rig}/watch?channel=live")).await;
    let mut poster = ws(&b.addr, format!("/v1/rigs/{rig}/stream?channel=live")).await;
    let _hello = poster.next().await;
    let posting = tokio::spawn(async move {
        let mut seq = 0u32;
        let mut pace = tokio::time::interval(Duration::from_millis(20));
        loop {
            pace.tick().await;
            seq += 1;
            let pose =
                serde_json::json!({"seq": seq, "clip": {"index": 0, "time": seq as f32 / 50.0}});
            if poster.send(Message::text(pose.to_string())).await.is_err() {
                return;
            }
            while let Some(Ok(m)) = poster.next().await {
                if m.is_binary() {
                    break;
                }
            }
        }
    });
    let seen_on_a = loop {
        match tokio::time::timeout(Duration::from_secs(3), viewer.next()).await {
            Ok(Some(Ok(Message::Binary(f)))) => break seq_of(&f),
            Ok(Some(Ok(_))) => continue,
            other => panic!("A's viewer saw no frame: {other:?}"),
        }
    };

    // Eight uploaders on A, each recording the ids A acknowledged.
    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/RiggedSimple.glb"),
    )
    .unwrap();
    let addr = a.addr.clone();
    let uploaders: Vec<_> = (0..8)
        .map(|_| {
            let (addr, bytes) = (addr.clone(), bytes.clone());
            std::thread::spawn(move || {
                let mut acked = Vec::new();
                let mut refused = 0;
                loop {
                    match http(&addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes) {
                        Ok((201, body)) => {
                            // A body cut short by the kill names no id.
                            let v = serde_json::from_str::<serde_json::Value>(&body);
                            match v.ok().and_then(|v| v["id"].as_str().map(str::to_owned)) {
                                Some(id) => acked.push(id),
                                None => return (acked, refused),
                            }
                        }
                        Ok(_) => refused += 1,
                        Err(_) => return (acked, refused),
                    }
                }
            })
        })
        .collect();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    a.child.kill().unwrap(); // SIGKILL
    a.child.wait().unwrap();
    let mut acked = Vec::new();
    for u in uploaders {
        let (ids, refused) = u.join().unwrap();
        assert_eq!(refused, 0, "no upload refused before the kill");
        acked.extend(ids);
    }
    println!("A acknowledged {} uploads before SIGKILL", acked.len());
    assert!(acked.len() >= 8, "the uploads ran: {}", acked.len());

    // A's viewer goes to C and continues past what it had seen.
    let mut viewer = ws(&c.addr, format!("/v1/rigs/{rig}/watch?channel=live")).await;
    let newer = loop {
        match tokio::time::timeout(Duration::from_secs(3), viewer.next()).await {
            Ok(Some(Ok(Message::Binary(f)))) if seq_of(&f) > seen_on_a + 1 => break seq_of(&f),
            Ok(Some(Ok(_))) => continue,
            other => panic!("C's viewer saw no newer frame: {other:?}"),
        }
    };
    println!("the viewer saw frame {seen_on_a} on A, then {newer} on C");
    posting.abort();

    // Each one deforms on B at once (a rig B has not seen through the
    // watch yet is looked up in the store); the listing catches up after.
    let check = |addr: String, acked: Vec<String>| {
        tokio::task::spawn_blocking(move || {
            // A replica started on a store of ~900 rigs is ready once it
            // has listed them.
            wait_until("ready", Duration::from_secs(60), || {
                http(&addr, "GET", "/readyz", "application/json", b"")
                    .unwrap()
                    .0
                    == 200
            });
            for id in &acked {
                assert_eq!(deform(&addr, id, "lbs").0, 200, "rig {id} deforms");
            }
            wait_until(
                "every acknowledged upload is listed",
                Duration::from_secs(20),
                || {
                    let on = listed(&addr);
                    acked.iter().all(|id| on.contains(id))
                },
            )
        })
    };
    let took = check(b.addr.clone(), acked.clone()).await.unwrap();
    println!(
        "all {} deformed on B, and listed after {took:?}",
        acked.len()
    );

    drop((b, c));
    nats.stop();
    let _nats = Nats::start(&js, port);
    let url = format!("nats://127.0.0.1:{port}");
    let d = tokio::task::spawn_blocking({
        let d = dir.path().to_path_buf();
        move || replica(&d, "d", &url)
    })
    .await
    .unwrap();
    check(d.addr.clone(), acked.clone()).await.unwrap();
    println!("and after a nats-server restart on a new replica");
}

/// `skinwire loadtest --replicas … --nats …` on two replicas: each figure
/// it reports is checked against what it must be: CesiumMan's frame is
/// 16 + 12 × 3,273 bytes; what NATS carries per frame is one recipe with a
/// 64-byte header block (`NATS/1.0`, the 32-hex replica id); the frames
/// prototype carries the frame in one message; the poses design's B
/// frames are A's, bit for bit; at 30 poses/s every frame reaches B.
#[test]
fn the_replicas_loadtest_reports_what_travels() {
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start(&dir.path().join("js"), free_port());
    let (a, b) = (
        replica(dir.path(), "a", &nats.url()),
        replica(dir.path(), "b", &nats.url()),
    );
    let id = upload(&a.addr, "CesiumMan.gltf");
    let out = Command::new(env!("CARGO_BIN_EXE_skinwire"))
        .args(["loadtest", "--url", &format!("http://{}", a.addr)])
        .args(["--replicas", &format!("http://{}", b.addr)])
        .args(["--nats", &nats.url(), "--rig", &id])
        .args([
            "--duration",
            "1500ms",
            "--clients",
            "4",
            "--link-fps",
            "30",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v[0];
    println!("{}", serde_json::to_string_pretty(r).unwrap());
    let frame = (16 + 12 * 3273) as f64;
    assert_eq!(r["vertices"], 3273);
    assert_eq!(r["frame_bytes"].as_f64(), Some(frame));
    let scale = r["scale"].as_array().unwrap();
    assert_eq!(scale.len(), 2, "one and two replicas");
    for row in scale {
        assert_eq!(row["rest"]["errors"], 0, "{row}");
        assert!(row["rest"]["requests"].as_u64().unwrap() > 100, "{row}");
    }
    for l in r["latency"].as_array().unwrap() {
        let (posted, got) = (
            l["posted"].as_u64().unwrap(),
            l["received"].as_u64().unwrap(),
        );
        assert!(posted >= 30 && got * 10 >= posted * 9, "{l}");
        assert!(l["p50_ms"].as_f64().unwrap() > 0.0, "{l}");
    }
    assert_eq!(r["nats_messages_per_frame"].as_f64(), Some(1.0));
    let d = &r["designs"];
    assert_eq!(d["frame_bytes"].as_f64(), Some(frame));
    let recipe = d["pose_bytes"].as_f64().unwrap();
    assert!(recipe < frame / 20.0, "a recipe of {recipe} bytes");
    assert_eq!(r["nats_bytes_per_frame"].as_f64(), Some(recipe + 64.0));
    let rows = d["rows"].as_array().unwrap();
    let (poses, frames) = (&rows[0], &rows[1]);
    assert_eq!(poses["design"], "poses");
    assert_eq!(poses["nats_bytes_per_frame"].as_f64(), Some(recipe + 64.0));
    assert_eq!(frames["design"], "frames");
    let f_headers = frames["nats_bytes_per_frame"].as_f64().unwrap() - frame;
    assert!((25.0..45.0).contains(&f_headers), "{frames}");
    assert_eq!(poses["mismatches"], 0, "B deforms A's poses to A's frames");
    for row in rows {
        let (posted, got) = (
            row["posted"].as_u64().unwrap(),
            row["received"].as_u64().unwrap(),
        );
        assert!(posted >= 30 && got == posted, "{row}");
    }
}

/// A nats-server, replicas A and B on it, and `fixture` uploaded to A.
struct Pair {
    dir: tempfile::TempDir,
    nats: Nats,
    a: Process,
    b: Process,
    id: String,
}

async fn pair(fixture: &'static str) -> Pair {
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start(&dir.path().join("js"), free_port());
    let url = nats.url();
    let d = dir.path().to_path_buf();
    let (a, b, id) = tokio::task::spawn_blocking(move || {
        let (a, b) = (replica(&d, "a", &url), replica(&d, "b", &url));
        let id = upload(&a.addr, fixture);
        (a, b, id)
    })
    .await
    .unwrap();
    Pair {
        dir,
        nats,
        a,
        b,
        id,
    }
}

/// A socket opened and past its hello.
type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A viewer of `channel` on B and a poster on A streaming `id` into it in
/// `encoding`, each past its hello.
async fn viewer_and_poster(
    a: &Process,
    b: &Process,
    id: &str,
    channel: &str,
    encoding: &str,
) -> (Socket, Socket) {
    let open = |addr: &str, path: String| {
        let url = format!("ws://{addr}{path}");
        async move {
            let mut s = connect_async(url).await.expect("upgrade").0;
            let _hello = s.next().await;
            s
        }
    };
    let viewer = open(&b.addr, format!("/v1/rigs/{id}/watch?channel={channel}")).await;
    let poster = open(
        &a.addr,
        format!("/v1/rigs/{id}/stream?channel={channel}&encoding={encoding}"),
    )
    .await;
    (viewer, poster)
}

/// Every method, with and without normals, in `f32` and in `q16` (whose
/// box depends on the frames before): each frame a viewer on B gets is
/// the frame the poster on A got for the same `seq`, bit for bit, though
/// B made it itself from A's recipe.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replicas_make_the_posters_frames_bit_for_bit_in_every_method_and_encoding() {
    let Pair {
        dir: _dir,
        nats: _nats,
        a,
        b,
        id,
    } = pair("RiggedFigure.gltf").await;
    for encoding in ["f32", "q16"] {
        let (mut viewer, mut poster) =
            viewer_and_poster(&a, &b, &id, &format!("all-{encoding}"), encoding).await;
        let mut posted = std::collections::HashMap::new();
        let mut seq = 0u32;
        for method in ["rigid", "lbs", "dqs", "bones_blending"] {
            for normals in [false, true] {
                for k in 0..6 {
                    seq += 1;
                    let pose = serde_json::json!({"seq": seq, "method": method, "normals": normals,
                        "clip": {"index": 0, "time": k as f32 * 0.1}});
                    poster.send(Message::text(pose.to_string())).await.unwrap();
                    let f = loop {
                        match poster.next().await.unwrap().unwrap() {
                            Message::Binary(f) => break f.to_vec(),
                            _ => continue,
                        }
                    };
                    posted.insert(seq_of(&f), f);
                    tokio::time::sleep(Duration::from_millis(15)).await;
                }
            }
        }
        let (mut same, mut seen) = (0, 0);
        loop {
            let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(2), viewer.next()).await
            else {
                break;
            };
            if let Message::Binary(f) = m {
                seen += 1;
                let s = seq_of(&f);
                assert_eq!(posted.get(&s), Some(&f.to_vec()), "{encoding} frame {s}");
                same += 1;
                if s == seq {
                    break;
                }
            }
        }
        println!("{encoding}: {same} of {seq} frames seen on B, each equal to A's");
        assert_eq!(same, seen);
        assert!(
            same * 10 >= seq * 9,
            "{encoding}: only {same} of {seq} frames reached B"
        );
    }
}

/// The next binary message of a socket.
async fn next_binary<S, E>(socket: &mut S) -> Vec<u8>
where
    S: futures_util::Stream<Item = Result<Message, E>> + Unpin,
    E: std::fmt::Debug,
{
    loop {
        if let Message::Binary(f) = socket.next().await.unwrap().unwrap() {
            return f.to_vec();
        }
    }
}

/// Morph weights and clip layers cross replicas in the recipe: on the
/// morphing arm, direct messages with layers (an additive one among them)
/// and a pose's weights over them, then a layered playback crossfading
/// from a clip: every frame a viewer on B gets is the poster's on A for
/// that `seq`, bit for bit, in `f32` and in `q16`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn layered_and_morphed_frames_cross_replicas_bit_for_bit() {
    let Pair {
        dir: _dir,
        nats: _nats,
        a,
        b,
        id,
    } = pair("MorphArm.gltf").await;
    for encoding in ["f32", "q16"] {
        let (mut viewer, mut poster) =
            viewer_and_poster(&a, &b, &id, &format!("layers-{encoding}"), encoding).await;
        // Direct frames and the playback's both count `seq` from their
        // start: a seq may name two frames.
        let mut posted: std::collections::HashMap<u32, Vec<Vec<u8>>> = Default::default();
        for k in 0..10u32 {
            let t = k as f32 * 0.15;
            let msg = serde_json::json!({"seq": k + 1, "normals": k % 2 == 0, "layers": [
                {"clip": "wave", "time": t, "weight": 0.6},
                {"clip": "wave", "time": t + 0.5, "additive": true, "weight": 0.5, "mask": ["lower"]}
            ], "pose": {"morph": {"visor": [0.9 - 0.05 * k as f32]}}});
            poster.send(Message::text(msg.to_string())).await.unwrap();
            let f = next_binary(&mut poster).await;
            posted.entry(seq_of(&f)).or_default().push(f);
            tokio::time::sleep(Duration::from_millis(15)).await;
        }
        let play = |v: serde_json::Value| Message::text(serde_json::json!({"play": v}).to_string());
        poster
            .send(play(serde_json::json!({"clip": "wave", "fps": 30})))
            .await
            .unwrap();
        poster
            .send(play(serde_json::json!({"fps": 30, "fade_ms": 300,
                "layers": [{"clip": "wave", "time": 1.0, "weight": 0.7}]})))
            .await
            .unwrap();
        for _ in 0..20 {
            let f = next_binary(&mut poster).await;
            posted.entry(seq_of(&f)).or_default().push(f);
        }
        poster.send(Message::text(r#"{"stop": {}}"#)).await.unwrap();
        // The frames made before the stop arrived.
        while let Ok(f) =
            tokio::time::timeout(Duration::from_millis(500), next_binary(&mut poster)).await
        {
            posted.entry(seq_of(&f)).or_default().push(f);
        }
        let (mut same, mut seen) = (0, 0);
        while let Ok(Some(Ok(m))) =
            tokio::time::timeout(Duration::from_secs(2), viewer.next()).await
        {
            if let Message::Binary(f) = m {
                seen += 1;
                let s = seq_of(&f);
                if posted.get(&s).is_some_and(|fs| fs.contains(&f.to_vec())) {
                    same += 1;
                }
            }
        }
        println!(
            "{encoding}: {same} of {seen} frames seen on B equal A's ({} posted)",
            posted.values().map(Vec::len).sum::<usize>()
        );
        assert!(seen >= 20, "{encoding}: only {seen} frames reached B");
        assert_eq!(same, seen, "{encoding}: a frame on B differs from A's");
    }
}

/// A message on a channel's subject that is not a recipe for the rig (a
/// foreign publisher, a garbled one, another skeleton's) makes no frame:
/// the viewer gets nothing from it and stays connected, the replica counts
/// it in `skinwire_relay_skipped_total{reason="bad-recipe"}`, and the next
/// good frame still arrives.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_message_that_is_not_a_recipe_makes_no_frame_and_is_counted() {
    let Pair {
        dir: _dir,
        nats,
        a,
        b,
        id,
    } = pair("RiggedSimple.glb").await;
    let (mut viewer, _) = connect_async(format!("ws://{}/v1/rigs/{id}/watch?channel=x", b.addr))
        .await
        .unwrap();
    let _hello = viewer.next().await;
    let client = async_nats::connect(nats.url()).await.unwrap();
    let subject = format!(
        "skinwire.ch.{id}.{}",
        "x".bytes().map(|c| format!("{c:02x}")).collect::<String>()
    );
    // Give B's subscription a moment to reach the server.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut headers = async_nats::HeaderMap::new();
    headers.insert("Skinwire-Replica", "someone-else");
    let mut recipe_of_three = b"SKR1\x07\x00\x00\x00\x01\x00\x03\x00".to_vec();
    recipe_of_three.extend_from_slice(&[0, 0, 0]);
    // Apart, so that latest-wins does not fold them into one.
    for junk in [b"not a recipe".to_vec(), Vec::new(), recipe_of_three] {
        client
            .publish_with_headers(subject.clone(), headers.clone(), junk.into())
            .await
            .unwrap();
        client.flush().await.unwrap();
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    let nothing = tokio::time::timeout(Duration::from_millis(500), viewer.next()).await;
    assert!(nothing.is_err(), "no frame from junk: {nothing:?}");
    let metrics = tokio::task::spawn_blocking({
        let addr = b.addr.clone();
        move || http(&addr, "GET", "/metrics", "text/plain", b"").unwrap().1
    })
    .await
    .unwrap();
    let skipped: f64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("skinwire_relay_skipped_total{reason=\"bad-recipe\"} "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0.0);
    assert_eq!(skipped, 3.0, "each junk message counted once");
    // A real poster on A still reaches the viewer on B.
    let (mut poster, _) = connect_async(format!("ws://{}/v1/rigs/{id}/stream?channel=x", a.addr))
        .await
        .unwrap();
    let _hello = poster.next().await;
    poster
        .send(Message::text(r#"{"seq": 5, "pose": {"joints": {}}}"#))
        .await
        .unwrap();
    let f = loop {
        match tokio::time::timeout(Duration::from_secs(3), viewer.next()).await {
            Ok(Some(Ok(Message::Binary(f)))) => break f,
            Ok(Some(Ok(_))) => continue,
            other => panic!("the good frame did not arrive: {other:?}"),
        }
    };
    assert_eq!(seq_of(&f), 5);
}

/// The store the replicas on `url` use, opened from this process as a
/// replica would (prefix `skinwire`, bucket `rigs`).
fn store_on(url: &str) -> skinwire::store::NatsStore {
    let (opts, bucket) = skinwire::nats::NatsOptions::parse(url, "skinwire", "rigs").unwrap();
    let link = skinwire::nats::NatsLink::connect(opts).unwrap();
    let store = skinwire::store::NatsStore::open(link, &bucket);
    // The buckets open from a background task when NATS is up.
    let t = Instant::now();
    while !skinwire::store::RigStore::available(&store) {
        assert!(t.elapsed() < Duration::from_secs(5), "the buckets open");
        std::thread::sleep(Duration::from_millis(20));
    }
    store
}

/// Replicas that start while another uploads remove none of its uploads:
/// blobs without metadata are another replica's upload in flight until
/// they are older than any upload takes. (Before this was known, a
/// starting replica took them for an abandoned upload and removed them,
/// and the upload it was part of was answered 201 with no blobs left.)
#[test]
fn replicas_starting_during_uploads_elsewhere_lose_none_of_them() {
    use skinwire::store::RigStore;
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start(&dir.path().join("js"), free_port());
    let a = replica(dir.path(), "a", &nats.url());

    // An upload in flight on some replica: its blobs, not yet its metadata.
    let store = store_on(&nats.url());
    let inflight = "0123456789abcdef0123456789abcdef";
    store
        .put(inflight, "source", b"the upload's bytes")
        .unwrap();

    let bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/RiggedSimple.glb"),
    )
    .unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let uploaders: Vec<_> = (0..2)
        .map(|_| {
            let (addr, bytes, stop) = (a.addr.clone(), bytes.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut acked = Vec::new();
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let (status, body) =
                        http(&addr, "POST", "/v1/rigs", "model/gltf-binary", &bytes).unwrap();
                    assert_eq!(status, 201, "{body}");
                    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
                    acked.push(v["id"].as_str().unwrap().to_owned());
                }
                acked
            })
        })
        .collect();
    // Each replica starts, lists the store and sweeps it during the
    // uploads (the listing comes right after it listens).
    let mut started = Vec::new();
    for tag in ["b", "c", "d", "e"] {
        std::thread::sleep(Duration::from_millis(300));
        started.push(replica(dir.path(), tag, &nats.url()));
    }
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for r in &started {
        wait_until("ready", Duration::from_secs(60), || {
            http(&r.addr, "GET", "/readyz", "application/json", b"")
                .unwrap()
                .0
                == 200
        });
    }
    let acked: Vec<String> = uploaders
        .into_iter()
        .flat_map(|u| u.join().unwrap())
        .collect();
    println!(
        "{} uploads on A while {} replicas started",
        acked.len(),
        started.len()
    );
    assert!(acked.len() >= 20, "the uploads ran: {}", acked.len());
    // Every acknowledged upload is whole: it deforms on A and on the
    // replica started last, each read from the store.
    let last = started.last().unwrap();
    for id in &acked {
        assert!(
            store.get(id, "source").unwrap().is_some(),
            "rig {id}'s source is stored"
        );
        assert!(
            store.get(id, "rig.glb").unwrap().is_some(),
            "rig {id}'s GLB is stored"
        );
        for addr in [&a.addr, &last.addr] {
            let (status, body) = deform(addr, id, "lbs");
            assert_eq!(status, 200, "rig {id} deforms on {addr}: {body}");
        }
    }
    // The blobs in flight are still there, and are not listed as a rig.
    assert_eq!(
        store.get(inflight, "source").unwrap().as_deref(),
        Some(&b"the upload's bytes"[..])
    );
    assert!(!listed(&last.addr).contains(&inflight.to_owned()));
    // Past the age they are abandoned (a store that takes any age as old
    // enough says so at once), and not before.
    assert!(
        !store.abandoned(inflight).unwrap(),
        "fresh blobs are not abandoned"
    );
    let eager = store_on(&nats.url()).abandoned_after(Duration::ZERO);
    std::thread::sleep(Duration::from_millis(1100));
    assert!(
        eager.abandoned(inflight).unwrap(),
        "blobs older than the age are"
    );
}

/// Issue 24, finding 9: with the NATS store, `/gltf` read the whole GLB
/// into memory for each request (`NatsStore` did not override `open`): 8
/// clients that never read a 15.6 MB GLB added 142 MB of RSS. It now
/// streams in 64 KiB pieces, two ahead of the socket.
#[test]
fn finding_09_gltf_downloads_stream_from_the_nats_store() {
    use common::hostile::{request, rss};
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start(&dir.path().join("js"), free_port());
    let a = replica(dir.path(), "a", &nats.url());
    let glb = common::hostile::humanoid_glb(300_000);
    let up = request(
        &a.addr,
        "POST",
        "/v1/rigs",
        &[("Content-Type", "model/gltf-binary")],
        &glb,
    );
    assert_eq!(up.status, 201, "{}", up.text());
    let id = up.json()["id"].as_str().unwrap().to_owned();
    let stored = request(&a.addr, "GET", &format!("/v1/rigs/{id}/gltf"), &[], b"");
    assert_eq!(stored.status, 200);
    let size = stored.body.len();
    println!("stored GLB: {:.1} MB", size as f64 / 1e6);
    assert!(size > 8 << 20, "a GLB worth streaming: {size} bytes");
    std::thread::sleep(Duration::from_millis(500));
    let (before, _) = rss(&a);
    // Eight clients ask for it and read nothing.
    let clients: Vec<std::net::TcpStream> = (0..8)
        .map(|_| {
            let mut s = std::net::TcpStream::connect(&a.addr).unwrap();
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            write!(
                s,
                "GET /v1/rigs/{id}/gltf HTTP/1.1\r\nHost: {}\r\n\r\n",
                a.addr
            )
            .unwrap();
            s
        })
        .collect();
    std::thread::sleep(Duration::from_secs(2));
    let (after, _) = rss(&a);
    let grown = after.saturating_sub(before);
    println!(
        "8 stalled downloads: RSS {} → {} MB (+{:.1} MB)",
        before >> 20,
        after >> 20,
        grown as f64 / 1e6
    );
    assert!(
        grown < 40 << 20,
        "8 stalled downloads of a {size}-byte GLB added {grown} bytes of RSS"
    );
    drop(clients);
}

/// Issue 24: tenants stay apart on the NATS store, across replicas: bob,
/// on replica B, finds alice's rig (stored through A) on no route, with
/// the words a missing rig gets, and neither lists the other's rigs.
#[test]
fn tenants_stay_apart_across_replicas() {
    use common::tenants::{assert_apart, get, upload};
    const ALICE: &str = "alice-token_0123456789";
    const BOB: &str = "bob-token_9876543210";
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start(&dir.path().join("js"), free_port());
    let file = dir.path().join("tokens");
    std::fs::write(&file, format!("{ALICE} alice\n{BOB} bob\n")).unwrap();
    let with_tokens = |tag: &str| {
        let mut cmd = serve_command(&dir.path().join(tag));
        cmd.args(["--store", &nats.url(), "--fanout", &nats.url()]);
        cmd.arg("--token-file").arg(&file);
        start(cmd)
    };
    let (a, b) = (with_tokens("a"), with_tokens("b"));
    let rig = upload(&a.addr, ALICE);
    wait_until("B serves alice's rig", Duration::from_secs(5), || {
        get(&b.addr, &format!("/v1/rigs/{rig}"), ALICE).status == 200
    });
    let ran = assert_apart(&a.addr, &b.addr, ALICE, BOB, &rig);
    assert_eq!(
        ran,
        skinwire::service::ROUTES
            .iter()
            .map(|(_, m)| m.len())
            .sum::<usize>()
    );
    // assert_apart ends with alice deleting her rig on B: A hears of it.
    wait_until(
        "A drops the rig alice deleted on B",
        Duration::from_secs(5),
        || get(&a.addr, &format!("/v1/rigs/{rig}"), ALICE).status == 404,
    );
}

/// A replica registers the store's rigs from their metadata and decodes
/// each at its first use, so that its start does not grow with what the
/// rigs hold: with 1,000 rigs in the store (written here, as another
/// replica would have) it is ready with every rig listed and none decoded,
/// and a rig decodes when it is first deformed. A delete removes the
/// rig's metadata and blobs by name. The start-up time is printed (the
/// issue's measurement; 11 ms a rig before this, decoding every one).
#[test]
fn a_replica_registers_stored_rigs_without_decoding_them() {
    use skinwire::store::RigStore;
    let dir = tempfile::tempdir().unwrap();
    let nats = Nats::start(&dir.path().join("js"), free_port());
    let a = replica(dir.path(), "a", &nats.url());
    let first = upload(&a.addr, "RiggedSimple.glb");
    let store = store_on(&nats.url());
    let blob = |key: &str| store.get(&first, key).unwrap().unwrap();
    let (source, glb) = (blob("source"), blob("rig.glb"));
    let meta: serde_json::Value = serde_json::from_slice(&blob("meta.json")).unwrap();
    const RIGS: usize = 1_000;
    let ids: Vec<String> = (1..RIGS).map(|i| format!("{i:032x}")).collect();
    let t = Instant::now();
    for id in &ids {
        let mut m = meta.clone();
        m["id"] = serde_json::json!(id);
        store.put(id, "source", &source).unwrap();
        store.put(id, "rig.glb", &glb).unwrap();
        store
            .put(id, "meta.json", m.to_string().as_bytes())
            .unwrap();
    }
    println!("wrote {} rigs in {:?}", ids.len(), t.elapsed());
    let start = Instant::now();
    let b = replica(dir.path(), "b", &nats.url());
    let ready = wait_until("ready", Duration::from_secs(60), || {
        http(&b.addr, "GET", "/readyz", "application/json", b"")
            .unwrap()
            .0
            == 200
    });
    println!(
        "replica ready {:?} after its start, {:?} after it listened, with {RIGS} rigs",
        start.elapsed(),
        ready
    );
    let gauge = |name: &str| -> i64 {
        let (_, text) = http(&b.addr, "GET", "/metrics", "text/plain", b"").unwrap();
        let line = text
            .lines()
            .find(|l| l.starts_with(name) && l[name.len()..].starts_with(' '))
            .unwrap_or_else(|| panic!("no {name} in /metrics"));
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    assert_eq!(gauge("skinwire_rigs_stored"), RIGS as i64);
    assert_eq!(
        gauge("skinwire_rigs_loaded"),
        0,
        "no rig is decoded at start"
    );
    let (status, body) = deform(&b.addr, &ids[RIGS / 2], "lbs");
    assert_eq!(status, 200, "{body}");
    assert_eq!(
        gauge("skinwire_rigs_loaded"),
        1,
        "the deformed rig is decoded"
    );
    let (status, body) = http(
        &b.addr,
        "GET",
        "/v1/rigs?limit=1000",
        "application/json",
        b"",
    )
    .unwrap();
    assert_eq!(status, 200, "{body}");
    let listed: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        listed["rigs"].as_array().unwrap().len(),
        RIGS,
        "every rig is listed"
    );
    let gone = &ids[7];
    let (status, body) = http(
        &b.addr,
        "DELETE",
        &format!("/v1/rigs/{gone}"),
        "application/json",
        b"",
    )
    .unwrap();
    assert_eq!(status, 204, "{body}");
    for key in ["meta.json", "source", "rig.glb"] {
        assert!(
            store.get(gone, key).unwrap().is_none(),
            "{key} of a deleted rig"
        );
    }
    assert!(
        store.put(gone, "extra", b"x").is_err(),
        "the store takes only the blobs delete knows by name"
    );
}
