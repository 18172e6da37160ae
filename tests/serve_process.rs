//! `skinwire serve` as a process: it logs where it listens and where the data
//! lives, serves, and on SIGTERM closes streams with 1001 and exits 0.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

fn http(addr: &str, request: &[u8]) -> String {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.write_all(request).unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_closes_streams_with_1001_and_exits_0() {
    let scratch = tempfile::tempdir().unwrap();
    let data = scratch.path().to_path_buf();
    let mut child = Command::new(env!("CARGO_BIN_EXE_skinwire"))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--log-format",
            "text",
            "--shutdown-grace",
            "3s",
            "--data",
        ])
        .arg(&data)
        .env_remove("NO_COLOR")
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let line = lines.next().unwrap().unwrap();
    assert!(
        line.contains("listening on http://") && line.contains(&data.display().to_string()),
        "{line}"
    );
    // Its stdout is a pipe, not a terminal: plain text, no colour codes.
    assert!(!line.contains('\x1b'), "escape codes in {line:?}");
    let addr = line
        .split("http://")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .to_owned();
    // Drain the rest of the log in the background.
    std::thread::spawn(move || for _ in lines {});

    let body = std::fs::read(format!(
        "{}/tests/fixtures/RiggedSimple.glb",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut req = format!(
        "POST /v1/rigs HTTP/1.1\r\nHost: {addr}\r\nContent-Type: model/gltf-binary\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    req.extend_from_slice(&body);
    let res = http(&addr, &req);
    assert!(res.starts_with("HTTP/1.1 201"), "{res}");
    let id = res
        .split("\"id\":\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .to_owned();

    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/v1/rigs/{id}/stream"))
        .await
        .unwrap();
    assert!(matches!(ws.next().await, Some(Ok(Message::Text(_)))));
    let start = Instant::now();
    assert!(
        Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    match tokio::time::timeout(Duration::from_secs(5), ws.next()).await {
        Ok(Some(Ok(Message::Close(Some(f))))) => assert_eq!(f.code, CloseCode::Away),
        other => panic!("expected close 1001, got {other:?}"),
    }
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(start.elapsed() < Duration::from_secs(8), "did not exit");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "exit status {status:?}");
    assert!(
        data.join("rigs").join(&id).join("meta.json").exists(),
        "the upload survives the shutdown"
    );
}
