//! `skinwire serve` as a child process, and a plain HTTP/1.1 client for it.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// A running server process; killed when dropped.
pub struct Process {
    pub child: Child,
    pub addr: String,
    /// What it logged before it listened.
    pub early_log: Vec<String>,
}

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Spawns `cmd` (which must end by exec'ing `skinwire serve --addr
/// 127.0.0.1:0 --log-format text`) and waits for its "listening" line.
pub fn start(mut cmd: Command) -> Process {
    let mut child = cmd
        .env("NO_COLOR", "1")
        .env(
            "RUST_LOG",
            std::env::var("SKINWIRE_TEST_RUST_LOG").unwrap_or_else(|_| "info".into()),
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn the server");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    // Log lines may come first (a NATS connection, say); the address is on
    // the "listening" line.
    let mut early_log = Vec::new();
    let line = loop {
        let line = lines
            .next()
            .expect("the server exited before it listened")
            .unwrap();
        if line.contains("listening on http://") {
            break line;
        }
        early_log.push(line);
    };
    let addr = line
        .split("http://")
        .nth(1)
        .unwrap_or_else(|| panic!("not a listening line: {line}"))
        .split_whitespace()
        .next()
        .unwrap()
        .to_owned();
    // SKINWIRE_TEST_LOG=1 shows every server's log, tagged with its
    // address, in the output of the test that started it (to debug a
    // test of several replicas; SKINWIRE_TEST_RUST_LOG sets the filter).
    let echo = std::env::var_os("SKINWIRE_TEST_LOG").is_some();
    let tag = addr.clone();
    if echo {
        for l in &early_log {
            eprintln!("[{tag}] {l}");
        }
    }
    std::thread::spawn(move || {
        for l in lines.map_while(Result::ok) {
            if echo {
                eprintln!("[{tag}] {l}");
            }
        }
    });
    Process {
        child,
        addr,
        early_log,
    }
}

/// The server binary under test: this build's, or `SKINWIRE_TEST_BIN` (an
/// older build, to check that a regression test fails on it).
pub fn binary() -> String {
    std::env::var("SKINWIRE_TEST_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_skinwire").into())
}

/// The server binary serving `data` on a free port.
pub fn serve_command(data: &std::path::Path) -> Command {
    let mut cmd = Command::new(binary());
    cmd.args([
        "serve",
        "--addr",
        "127.0.0.1:0",
        "--log-format",
        "text",
        "--data",
    ])
    .arg(data);
    cmd
}

/// One request on a fresh connection: the status and the body (lossy
/// UTF-8), or the I/O error (a server that died mid-request).
pub fn http(
    addr: &str,
    method: &str,
    path: &str,
    content_type: &str,
    body: &[u8],
) -> std::io::Result<(u16, String)> {
    let mut s = std::net::TcpStream::connect(addr)?;
    s.set_read_timeout(Some(Duration::from_secs(10)))?;
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes())?;
    s.write_all(body)?;
    let mut raw = Vec::new();
    s.read_to_end(&mut raw)?;
    let out = String::from_utf8_lossy(&raw).into_owned();
    let status = out
        .get(9..12)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| std::io::Error::other(format!("no status line in {out:?}")))?;
    let body = out.split("\r\n\r\n").nth(1).unwrap_or("").to_owned();
    Ok((status, body))
}

/// The ids `GET /v1/rigs` lists, page after page, sorted.
pub fn listed(addr: &str) -> Vec<String> {
    let mut ids: Vec<String> = Vec::new();
    let mut cursor: Option<String> = None;
    loop {
        let path = match &cursor {
            None => "/v1/rigs?limit=1000".to_owned(),
            Some(c) => format!("/v1/rigs?limit=1000&cursor={c}"),
        };
        let (status, body) = http(addr, "GET", &path, "application/json", b"").unwrap();
        assert_eq!(status, 200, "{body}");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        ids.extend(
            v["rigs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r["id"].as_str().unwrap().to_owned()),
        );
        match v["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_owned()),
            None => break,
        }
    }
    ids.sort();
    ids
}

/// Rig folders in `data/rigs`, and anything half-written in them
/// (temporaries, folders without `meta.json`).
pub fn rigs_on_disk(data: &std::path::Path) -> (Vec<String>, Vec<String>) {
    let mut ids = Vec::new();
    let mut debris = Vec::new();
    for rig in std::fs::read_dir(data.join("rigs")).unwrap().flatten() {
        let id = rig.file_name().to_string_lossy().into_owned();
        let mut has_meta = false;
        for f in std::fs::read_dir(rig.path()).unwrap().flatten() {
            let name = f.file_name().to_string_lossy().into_owned();
            has_meta |= name == "meta.json";
            if name.starts_with(".tmp-") {
                debris.push(format!("{id}/{name}"));
            }
        }
        if !has_meta {
            debris.push(format!("{id}/ without meta.json"));
        }
        ids.push(id);
    }
    ids.sort();
    (ids, debris)
}
