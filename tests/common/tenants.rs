//! The cross-tenant check: another tenant's request on every route of
//! `skinwire::service::ROUTES` sees nothing of a rig and changes nothing.
//! A route without a case here fails the check, so a new route cannot
//! ship without one. Plain HTTP/1.1 over `std::net`, so that the same
//! check runs against an in-process server and against replicas.

use std::io::{Read, Write};
use std::time::Duration;

/// One answer: the status, the head (lowercased) and the body.
pub struct Answer {
    pub status: u16,
    pub head: String,
    pub body: Vec<u8>,
}

impl Answer {
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.text()))
    }
}

/// A request with `token` as bearer, on a fresh connection. `upgrade`
/// sends a WebSocket handshake (the token then as the subprotocol, as a
/// browser does) and reads only the answer's head.
pub fn request(
    addr: &str,
    method: &str,
    path: &str,
    token: &str,
    content_type: Option<&str>,
    body: &[u8],
    upgrade: bool,
) -> Answer {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut head = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\n");
    if upgrade {
        head.push_str(
            "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n",
        );
        head.push_str(&format!(
            "Sec-WebSocket-Protocol: skinwire.v1, bearer.{token}\r\n"
        ));
    } else {
        head.push_str(&format!(
            "Authorization: Bearer {token}\r\nConnection: close\r\n"
        ));
    }
    if let Some(ct) = content_type {
        head.push_str(&format!("Content-Type: {ct}\r\n"));
    }
    head.push_str(&format!("Content-Length: {}\r\n\r\n", body.len()));
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    let mut raw = Vec::new();
    let mut buf = [0u8; 64 * 1024];
    loop {
        let n = match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        raw.extend_from_slice(&buf[..n]);
        // A handshake's answer (101 or a refusal with a body) ends the
        // exchange for this check.
        if upgrade && raw.windows(4).any(|w| w == b"\r\n\r\n") {
            let end = raw.windows(4).position(|w| w == b"\r\n\r\n").unwrap() + 4;
            let head = String::from_utf8_lossy(&raw[..end]).to_ascii_lowercase();
            let len = head
                .lines()
                .find_map(|l| l.strip_prefix("content-length:"))
                .and_then(|v| v.trim().parse::<usize>().ok());
            if head.starts_with("http/1.1 101") || len.is_some_and(|l| raw.len() >= end + l) {
                break;
            }
        }
    }
    let end = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .map_or(raw.len(), |p| p + 4);
    let head = String::from_utf8_lossy(&raw[..end]).to_ascii_lowercase();
    let status = head
        .get(9..12)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no status line from {method} {path}: {head:?}"));
    let mut body = raw[end.min(raw.len())..].to_vec();
    if head.contains("transfer-encoding: chunked") {
        body = dechunk(&body);
    }
    Answer { status, head, body }
}

/// A GET as `token`.
pub fn get(addr: &str, path: &str, token: &str) -> Answer {
    request(addr, "GET", path, token, None, b"", false)
}

fn dechunk(mut raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(p) = raw.windows(2).position(|w| w == b"\r\n") {
        let size = usize::from_str_radix(
            String::from_utf8_lossy(&raw[..p])
                .split(';')
                .next()
                .unwrap()
                .trim(),
            16,
        )
        .unwrap_or(0);
        if size == 0 {
            break;
        }
        out.extend_from_slice(&raw[p + 2..p + 2 + size]);
        raw = &raw[p + 2 + size + 2..];
    }
    out
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// Uploads RiggedSimple as `token`'s tenant; its id.
pub fn upload(addr: &str, token: &str) -> String {
    let a = request(
        addr,
        "POST",
        "/v1/rigs",
        token,
        Some("model/gltf-binary"),
        &fixture("RiggedSimple.glb"),
        false,
    );
    assert_eq!(a.status, 201, "{}", a.text());
    a.json()["id"].as_str().unwrap().to_owned()
}

/// What a request on route `path` with `method` sends for rig `id`: the
/// path, a JSON body if any, and whether it is a WebSocket handshake.
fn case(path: &str, method: &str, id: &str) -> Option<(String, Option<String>, bool)> {
    let p = path.replace("{id}", id);
    let json = |v: serde_json::Value| Some(v.to_string());
    Some(match (path, method) {
        ("/v1/rigs/{id}", "GET" | "DELETE") => (p, None, false),
        ("/v1/rigs/{id}/gltf", "GET") => (p, None, false),
        ("/v1/rigs/{id}/bones-blending", "GET") => (p, None, false),
        ("/v1/rigs/{id}/bones-blending", "PUT") => (
            p,
            json(serde_json::json!({"binding": "weights", "joints": []})),
            false,
        ),
        ("/v1/rigs/{id}/deform", "POST") => {
            (p, json(serde_json::json!({"pose": {"joints": {}}})), false)
        }
        ("/v1/rigs/{id}/deform/batch", "POST") => (
            p,
            json(serde_json::json!({"poses": [{"joints": {}}]})),
            false,
        ),
        ("/v1/rigs/{id}/subdivide", "POST") => {
            (p, json(serde_json::json!({"joints": ["node_2"]})), false)
        }
        ("/v1/rigs/{id}/analyze", "POST") => (
            p,
            json(serde_json::json!({"joints": ["node_3"], "pose": {"joints": {}}})),
            false,
        ),
        ("/v1/rigs/{id}/raycast", "POST") => (
            p,
            json(serde_json::json!({"pose": {"joints": {}},
                "rays": [{"origin": [0, 0, 5], "direction": [0, 0, -1]}]})),
            false,
        ),
        ("/v1/rigs/{id}/nearest", "POST") => (
            p,
            json(serde_json::json!({"pose": {"joints": {}}, "points": [[0, 0, 0]]})),
            false,
        ),
        ("/v1/rigs/{id}/bounds", "POST") => {
            (p, json(serde_json::json!({"pose": {"joints": {}}})), false)
        }
        ("/v1/rigs/{id}/stream", "GET") => (p, None, true),
        ("/v1/rigs/{id}/watch", "GET") => (format!("{p}?channel=probe"), None, true),
        _ => return None,
    })
}

/// Routes that name no rig, and what another tenant must not find there.
const UNSCOPED: &[(&str, &str)] = &[
    ("/openapi.yaml", "GET"),
    ("/healthz", "GET"),
    ("/readyz", "GET"),
    ("/", "GET"),
    ("/viewer", "GET"),
    ("/viewer/{file}", "GET"),
];

/// `bob` on every route, against `alice`'s rig `rig` (stored through
/// `home`), asked of the server at `probe` (`home` itself, or another
/// replica). Returns how many route cases ran.
pub fn assert_apart(home: &str, probe: &str, alice: &str, bob: &str, rig: &str) -> usize {
    let glb_before = get(home, &format!("/v1/rigs/{rig}/gltf"), alice);
    assert_eq!(glb_before.status, 200);
    let missing = "0123456789abcdef0123456789abcdef";
    let mut ran = 0;
    for (path, methods) in skinwire::service::ROUTES {
        for method in *methods {
            ran += 1;
            if let Some((p, body, upgrade)) = case(path, method, rig) {
                let ct = body.as_ref().map(|_| "application/json");
                let b = body.as_deref().unwrap_or("").as_bytes();
                let theirs = request(probe, method, &p, bob, ct, b, upgrade);
                assert_eq!(
                    theirs.status,
                    404,
                    "{method} {path}: another tenant's rig answered {} {}",
                    theirs.status,
                    theirs.text()
                );
                // Word for word what a rig that does not exist answers.
                let (q, _, _) = case(path, method, missing).unwrap();
                let none = request(probe, method, &q, bob, ct, b, upgrade);
                assert_eq!(none.status, 404, "{method} {path} of no rig");
                let detail = |a: &Answer| a.json()["detail"].as_str().unwrap().to_owned();
                assert_eq!(
                    detail(&theirs).replace(rig, "ID"),
                    detail(&none).replace(missing, "ID"),
                    "{method} {path}: the refusal differs from a missing rig's"
                );
                continue;
            }
            match (*path, *method) {
                ("/v1/rigs", "GET") => {
                    let a = get(probe, "/v1/rigs", bob);
                    assert_eq!(a.status, 200);
                    assert!(!a.text().contains(rig), "bob's listing shows alice's rig");
                }
                ("/v1/rigs", "POST") => {
                    let own = upload(probe, bob);
                    let a = get(home, "/v1/rigs", alice);
                    assert!(!a.text().contains(&own), "alice's listing shows bob's rig");
                    let a = get(probe, &format!("/v1/rigs/{own}"), bob);
                    assert_eq!(a.status, 200, "bob reaches his own rig");
                }
                ("/metrics", "GET") => {
                    let a = get(probe, "/metrics", bob);
                    assert_eq!(a.status, 200);
                    assert!(!a.text().contains(rig), "bob's /metrics names alice's rig");
                    assert!(
                        !a.text().contains("tenant=\"alice\""),
                        "bob's /metrics shows alice's counts"
                    );
                    let mine = get(home, "/metrics", alice);
                    assert!(
                        mine.text().contains("tenant=\"alice\""),
                        "alice's /metrics shows her own counts"
                    );
                }
                (p, "GET") if UNSCOPED.contains(&(p, "GET")) => {
                    let path = p.replace("{file}", "app.js");
                    let a = get(probe, &path, bob);
                    assert!(a.status < 500, "{p}: {}", a.status);
                    assert!(!a.text().contains(rig), "{p} names alice's rig");
                }
                other => panic!(
                    "route {other:?} has no cross-tenant case in tests/common/tenants.rs; \
                     add one the day the route is written"
                ),
            }
        }
    }
    // Alice's rig is as it was: nothing bob sent changed or removed it.
    let after = get(home, &format!("/v1/rigs/{rig}/gltf"), alice);
    assert_eq!(after.status, 200, "alice's rig is still there");
    assert_eq!(after.body, glb_before.body, "alice's rig is unchanged");
    let cfg = get(home, &format!("/v1/rigs/{rig}/bones-blending"), alice);
    assert_eq!(cfg.status, 200);
    // And alice herself reaches it on every route (so the 404s above were
    // about the tenant, not a broken request).
    for (path, methods) in skinwire::service::ROUTES {
        for method in *methods {
            if *method == "DELETE" {
                continue;
            }
            if let Some((p, body, upgrade)) = case(path, method, rig) {
                let ct = body.as_ref().map(|_| "application/json");
                let b = body.as_deref().unwrap_or("").as_bytes();
                let mine = request(probe, method, &p, alice, ct, b, upgrade);
                assert!(
                    matches!(mine.status, 200 | 201 | 101),
                    "{method} {path} as alice: {} {}",
                    mine.status,
                    mine.text()
                );
            }
        }
    }
    let gone = request(
        probe,
        "DELETE",
        &format!("/v1/rigs/{rig}"),
        alice,
        None,
        b"",
        false,
    );
    assert_eq!(gone.status, 204, "alice deletes her rig");
    ran
}
