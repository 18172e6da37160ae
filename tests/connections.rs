//! Issue 10, finding 4: what a connection may cost before it sends a
//! request. A half-sent request head and an idle keep-alive connection are
//! closed after the header timeout; connections past the cap get 503 and
//! are closed; WebSocket sessions past theirs are refused before the
//! upgrade. Each runs the product's accept loop on a real socket.

use crate::common;

use std::time::{Duration, Instant};

use common::service::{TempDir, spawn_server, state_in};
use skinwire::service::ServiceConfig;
use skinwire::service::listener::ConnLimits;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

fn config(max_connections: usize, header_timeout: Duration) -> ServiceConfig {
    ServiceConfig {
        connections: ConnLimits {
            max_connections,
            header_timeout,
            ..ConnLimits::default()
        },
        ..ServiceConfig::default()
    }
}

/// Reads until the peer closes (or `limit` passes); what it sent, and when
/// it closed.
async fn read_until_closed(s: &mut TcpStream, limit: Duration) -> (String, Option<Duration>) {
    let start = Instant::now();
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout_at((start + limit).into(), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => {
                return (String::from_utf8_lossy(&out).into(), Some(start.elapsed()));
            }
            Ok(Ok(n)) => out.extend_from_slice(&buf[..n]),
            Err(_) => return (String::from_utf8_lossy(&out).into(), None),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn header_slow_loris_is_closed_after_the_header_timeout() {
    let dir = TempDir::new("conn-loris");
    let server = spawn_server(state_in(&dir, config(64, Duration::from_millis(500))).await).await;
    // Half a request head, then silence.
    let mut loris = TcpStream::connect(server.addr).await.unwrap();
    loris
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
        .await
        .unwrap();
    let (_, closed) = read_until_closed(&mut loris, Duration::from_secs(5)).await;
    let closed = closed.expect("the half-sent head was still open after 5 s");
    println!("half a head: closed after {closed:?} (timeout 500 ms)");
    assert!(
        closed >= Duration::from_millis(450) && closed < Duration::from_secs(2),
        "{closed:?}"
    );

    // An idle keep-alive connection after a complete request is closed too.
    let mut idle = TcpStream::connect(server.addr).await.unwrap();
    idle.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let (answer, closed) = read_until_closed(&mut idle, Duration::from_secs(5)).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    let closed = closed.expect("the idle keep-alive connection was still open after 5 s");
    println!("idle keep-alive: closed after {closed:?}");
    assert!(closed < Duration::from_secs(2), "{closed:?}");

    // A request that arrives in pieces within the timeout is served.
    let mut slow = TcpStream::connect(server.addr).await.unwrap();
    for part in [
        &b"GET /healthz HT"[..],
        b"TP/1.1\r\nHost: x\r\n",
        b"Connection: close\r\n\r\n",
    ] {
        slow.write_all(part).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (answer, _) = read_until_closed(&mut slow, Duration::from_secs(5)).await;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_past_the_cap_get_503_and_are_closed() {
    let dir = TempDir::new("conn-cap");
    let server = spawn_server(state_in(&dir, config(4, Duration::from_secs(30))).await).await;
    let mut held = Vec::new();
    for _ in 0..4 {
        let mut c = TcpStream::connect(server.addr).await.unwrap();
        // A complete request first, so the connection is surely accepted
        // and counted before the next one.
        c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .unwrap();
        let mut buf = [0u8; 512];
        let n = c.read(&mut buf).await.unwrap();
        assert!(buf[..n].starts_with(b"HTTP/1.1 200"));
        held.push(c);
    }
    let mut fifth = TcpStream::connect(server.addr).await.unwrap();
    let _ = fifth
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await;
    let (answer, closed) = read_until_closed(&mut fifth, Duration::from_secs(5)).await;
    println!("fifth connection: {}", answer.lines().next().unwrap_or(""));
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(
        answer.to_ascii_lowercase().contains("retry-after: 1"),
        "{answer}"
    );
    assert!(answer.contains("application/problem+json"), "{answer}");
    let body = answer.split("\r\n\r\n").nth(1).unwrap();
    let problem: serde_json::Value = serde_json::from_str(body).unwrap();
    assert_eq!(problem["status"], 503);
    assert!(closed.is_some(), "the refused connection was left open");
    let refused =
        common::service::metrics_text(&skinwire::service::app(server.state.clone())).await;
    assert!(
        refused.contains("skinwire_connections_refused_total 1"),
        "{refused}"
    );
    assert!(refused.contains("skinwire_connections_open 4"), "{refused}");

    // One closes: a new connection is served again.
    drop(held.pop());
    let start = Instant::now();
    loop {
        let mut c = TcpStream::connect(server.addr).await.unwrap();
        c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            .await
            .unwrap();
        let (answer, _) = read_until_closed(&mut c, Duration::from_secs(5)).await;
        if answer.starts_with("HTTP/1.1 200") {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(3),
            "no slot came back: {answer}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websockets_past_the_cap_are_refused_before_the_upgrade() {
    let dir = TempDir::new("conn-ws");
    let state = state_in(
        &dir,
        ServiceConfig {
            max_websockets: 2,
            ..ServiceConfig::default()
        },
    )
    .await;
    let server = spawn_server(state).await;
    let router = skinwire::service::app(server.state.clone());
    let id = common::service::upload(&router, "RiggedSimple.glb").await;
    let url = |path: &str| format!("ws://{}/v1/rigs/{id}/{path}", server.addr);
    let (a, _) = tokio_tungstenite::connect_async(url("stream"))
        .await
        .unwrap();
    let (b, _) = tokio_tungstenite::connect_async(url("watch?channel=c"))
        .await
        .unwrap();
    for path in ["stream", "watch?channel=c"] {
        match tokio_tungstenite::connect_async(url(path)).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(res)) => {
                assert_eq!(res.status(), 503, "{path}");
                assert_eq!(res.headers()["retry-after"], "1");
            }
            other => panic!("{path}: a third WebSocket was not refused: {other:?}"),
        }
    }
    // A session that ends gives its place back.
    drop(a);
    let start = Instant::now();
    loop {
        match tokio_tungstenite::connect_async(url("stream")).await {
            Ok(_) => break,
            Err(e) => {
                assert!(
                    start.elapsed() < Duration::from_secs(3),
                    "no place came back: {e}"
                );
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    }
    drop(b);
}
