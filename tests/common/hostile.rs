//! Raw HTTP against a server process, its CPU and memory from /proc, and
//! the hostile glTF files of issue 24's findings: shared by the findings'
//! regression tests and the cost-fuzz test, which seeds its generators
//! with them.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use serde_json::json;

use super::process::Process;

/// One answer: status, lowercased head, body.
pub struct Answer {
    /// The status code (0 if the answer was not HTTP).
    pub status: u16,
    /// The head, lowercased.
    pub head: String,
    /// The body.
    pub body: Vec<u8>,
}

impl Answer {
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or(serde_json::Value::Null)
    }
    pub fn slug(&self) -> String {
        self.json()["type"].as_str().unwrap_or("").to_owned()
    }
}

/// A request with `headers` (the Host is the server's unless given).
pub fn request(
    addr: &str,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> Answer {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut head = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\n");
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        head.push_str(&format!("Host: {addr}\r\n"));
    }
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str(&format!("Content-Length: {}\r\n\r\n", body.len()));
    s.write_all(head.as_bytes()).unwrap();
    let _ = s.write_all(body);
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    let end = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .map_or(raw.len(), |p| p + 4);
    let head = String::from_utf8_lossy(&raw[..end]).to_ascii_lowercase();
    let status = head.get(9..12).and_then(|s| s.parse().ok()).unwrap_or(0);
    Answer {
        status,
        head,
        body: raw[end..].to_vec(),
    }
}

pub const JSON: (&str, &str) = ("Content-Type", "application/json");

pub fn upload(addr: &str, bytes: &[u8], headers: &[(&str, &str)]) -> Answer {
    let mut h = vec![("Content-Type", "model/gltf+json")];
    h.extend_from_slice(headers);
    request(addr, "POST", "/v1/rigs", &h, bytes)
}

pub fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

pub fn upload_fixture(addr: &str, name: &str) -> String {
    let ct = if name.ends_with(".glb") {
        "model/gltf-binary"
    } else {
        "model/gltf+json"
    };
    let a = request(
        addr,
        "POST",
        "/v1/rigs",
        &[("Content-Type", ct)],
        &fixture(name),
    );
    assert_eq!(a.status, 201, "{}", a.text());
    a.json()["id"].as_str().unwrap().to_owned()
}

/// The server's CPU time so far (user + system), from /proc.
pub fn cpu(p: &Process) -> Duration {
    let stat = std::fs::read_to_string(format!("/proc/{}/stat", p.child.id())).unwrap();
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: u64 = f[11].parse::<u64>().unwrap() + f[12].parse::<u64>().unwrap();
    Duration::from_millis(ticks * 10)
}

/// The server's resident bytes now, and its peak since [`reset_peak`].
pub fn rss(p: &Process) -> (u64, u64) {
    let status = std::fs::read_to_string(format!("/proc/{}/status", p.child.id())).unwrap();
    let kb = |key: &str| -> u64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
            * 1024
    };
    (kb("VmRSS:"), kb("VmHWM:"))
}

/// Resets the peak RSS the kernel keeps for the process (Linux ≥ 4.0).
pub fn reset_peak(p: &Process) {
    let _ = std::fs::write(format!("/proc/{}/clear_refs", p.child.id()), "5");
}

pub fn base64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// A skinned glTF of one mesh of `count` view-less positions (all at the
/// origin but for `sparse`), non-indexed or with `indices`, bound to a
/// two-joint skin by view-less weights (zero but for vertex 0: the skin's
/// root). glTF allows an accessor without a buffer view when it is sparse.
pub fn skinned(
    count: usize,
    sparse: &[(u8, [f32; 3])],
    indices: Option<&[u8]>,
    nodes: usize,
) -> Vec<u8> {
    let mut buf: Vec<u8> = Vec::new();
    let mut views: Vec<serde_json::Value> = Vec::new();
    // A view of `bytes`, 4-aligned; its index.
    let mut view = |buf: &mut Vec<u8>, bytes: &[u8]| {
        while !buf.len().is_multiple_of(4) {
            buf.push(0);
        }
        views.push(json!({"buffer": 0, "byteOffset": buf.len(), "byteLength": bytes.len()}));
        buf.extend_from_slice(bytes);
        views.len() - 1
    };
    let sparse: Vec<(u8, [f32; 3])> = if sparse.is_empty() {
        vec![(0, [0.0; 3])]
    } else {
        sparse.to_vec()
    };
    let idx: Vec<u8> = sparse.iter().map(|(i, _)| *i).collect();
    let vals: Vec<u8> = sparse
        .iter()
        .flat_map(|(_, p)| p.iter().flat_map(|c| c.to_le_bytes()))
        .collect();
    let (pi, pv) = (view(&mut buf, &idx), view(&mut buf, &vals));
    let zero = view(&mut buf, &[0]);
    let joint0 = view(&mut buf, &[0, 0, 0, 0]);
    let weight1 = view(
        &mut buf,
        &[1f32, 0., 0., 0.]
            .iter()
            .flat_map(|c| c.to_le_bytes())
            .collect::<Vec<_>>(),
    );
    let mut accessors = vec![
        json!({"type": "VEC3", "componentType": 5126, "count": count,
            "min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 1.0],
            "sparse": {"count": sparse.len(), "indices": {"bufferView": pi, "componentType": 5121},
                "values": {"bufferView": pv}}}),
        json!({"type": "VEC4", "componentType": 5121, "count": count,
            "sparse": {"count": 1, "indices": {"bufferView": zero, "componentType": 5121},
                "values": {"bufferView": joint0}}}),
        json!({"type": "VEC4", "componentType": 5126, "count": count,
            "sparse": {"count": 1, "indices": {"bufferView": zero, "componentType": 5121},
                "values": {"bufferView": weight1}}}),
    ];
    let mut prim = json!({"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}});
    if let Some(ix) = indices {
        let v = view(&mut buf, ix);
        accessors.push(
            json!({"type": "SCALAR", "componentType": 5121, "count": ix.len(), "bufferView": v}),
        );
        prim["indices"] = json!(accessors.len() - 1);
    }
    while !buf.len().is_multiple_of(4) {
        buf.push(0);
    }
    let mut node_list = vec![
        json!({"name": "root", "children": [1]}),
        json!({"name": "tip", "translation": [0, 1, 0]}),
    ];
    let mut scene_nodes = vec![0];
    for k in 0..nodes {
        node_list.push(json!({"mesh": 0, "skin": 0}));
        scene_nodes.push(2 + k);
    }
    let doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": scene_nodes}],
        "nodes": node_list,
        "skins": [{"joints": [0, 1]}],
        "meshes": [{"primitives": [prim]}],
        "buffers": [{"byteLength": buf.len(),
            "uri": format!("data:application/octet-stream;base64,{}", base64(&buf))}],
        "bufferViews": views,
        "accessors": accessors,
    });
    serde_json::to_vec(&doc).unwrap()
}

/// A glTF of one triangle and a skin of `joints` joints, each named with
/// `name_len` bytes.
pub fn long_names(joints: usize, name_len: usize) -> Vec<u8> {
    let name = |k: usize| format!("{k:06}{}", "j".repeat(name_len - 6));
    // A root and its children, so that depth stays 2.
    let mut nodes: Vec<serde_json::Value> = (0..joints).map(|k| json!({"name": name(k)})).collect();
    nodes[0]["children"] = json!((1..joints).collect::<Vec<_>>());
    nodes.push(json!({"mesh": 0, "skin": 0}));
    // Positions, then joints (u8 × 4, all 0) and weights (1, 0, 0, 0).
    let mut pos: Vec<u8> = [0f32, 0., 0., 1., 0., 0., 0., 1., 0.]
        .iter()
        .flat_map(|f| f.to_le_bytes())
        .collect();
    pos.extend_from_slice(&[0u8; 12]);
    for _ in 0..3 {
        pos.extend([1f32, 0., 0., 0.].iter().flat_map(|f| f.to_le_bytes()));
    }
    let doc = json!({
        "asset": {"version": "2.0"}, "scene": 0,
        "scenes": [{"nodes": [0, joints]}],
        "nodes": nodes,
        "skins": [{"joints": (0..joints).collect::<Vec<_>>()}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}],
        "buffers": [{"byteLength": pos.len(), "uri": format!("data:application/octet-stream;base64,{}", base64(&pos))}],
        "bufferViews": [
            {"buffer": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 12},
            {"buffer": 0, "byteOffset": 48, "byteLength": 48}
        ],
        "accessors": [
            {"bufferView": 0, "type": "VEC3", "componentType": 5126, "count": 3, "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "type": "VEC4", "componentType": 5121, "count": 3},
            {"bufferView": 2, "type": "VEC4", "componentType": 5126, "count": 3}
        ],
    });
    serde_json::to_vec(&doc).unwrap()
}

/// A procedural humanoid of `vertices` vertices as the GLB skinwire exports.
pub fn humanoid_glb(vertices: usize) -> Vec<u8> {
    skinwire::rig::export::rig_glb(&skinwire::procedural::humanoid_rig(vertices).unwrap())
}
