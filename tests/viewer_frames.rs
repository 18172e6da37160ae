//! The viewer's frame decoder (`viewer/frames.js`) on frames this test
//! writes with the server's own encoders: CesiumMan's clip as f32 (with
//! normals, and with the bounds trailer), q16 and an mq16 stream (a key
//! frame, then predictions), each with the positions the Rust decoder
//! reads from it; and frames it must refuse. Run by `node --test
//! viewer/test/frames.test.mjs`.

use crate::common;

use bytes::BytesMut;
use common::load_fixture;
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Frame, JointCache, Method, Pose, deform};
use skinwire::wire::frame::{self, Encoding, Q16Hint, append_bounds, encode_q16_hinted};
use skinwire::wire::mq16::{Mq16Encoder, Prediction};

fn floats(v: &[[f32; 3]]) -> Vec<u8> {
    v.iter().flatten().flat_map(|f| f.to_le_bytes()).collect()
}

#[test]
fn the_viewer_decodes_what_the_server_encodes() {
    let dir = tempfile::tempdir().unwrap();
    let rig = load_fixture("CesiumMan.gltf");
    let mesh = &rig.mesh;
    let clip = &rig.clips[0];
    let n = mesh.vertex_count();
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let mut cache = JointCache::new(mesh.skeleton());
    let mut f = Frame::new(n, true);
    let mut hint = Q16Hint::sticky();
    let mut enc = Mq16Encoder::new();
    let mut entries = Vec::new();
    let write = |name: String, bytes: &[u8]| {
        std::fs::write(dir.path().join(&name), bytes).unwrap();
        name
    };
    for i in 0..12u32 {
        clip.sample_into(i as f32 / 30.0, Wrap::Loop, &mut pose);
        deform(mesh, &pose, Method::Lbs, &mut cache, &mut f).unwrap();
        let mut f32_bytes = Vec::new();
        frame::encode(i, &f, &mut f32_bytes);
        let mut bounded = BytesMut::from(&f32_bytes[..]);
        append_bounds(&mut bounded).unwrap();
        let mut q16 = vec![0u8; Encoding::Q16.frame_len(n, true)];
        encode_q16_hinted(i, &f, &mut q16, &mut hint).unwrap();
        let p = match i {
            0 => Prediction::Key,
            1 => Prediction::Previous,
            _ => Prediction::Linear,
        };
        let mut mq16 = Vec::new();
        enc.encode(&q16, p, &mut mq16).unwrap();
        assert!(enc.commit());
        let q = frame::decode(&q16).unwrap();
        let b = frame::decode(&bounded).unwrap().bounds.unwrap();
        entries.push(serde_json::json!({
            "seq": i,
            "f32": write(format!("{i}.f32"), &f32_bytes),
            "bounded": write(format!("{i}.bounded"), &bounded),
            "q16": write(format!("{i}.q16"), &q16),
            "mq16": write(format!("{i}.mq16"), &mq16),
            "positions": write(format!("{i}.pos"), &floats(f.positions())),
            "normals": write(format!("{i}.nrm"), &floats(f.normals().unwrap())),
            "q16_positions": write(format!("{i}.qpos"), &floats(&q.positions)),
            "q16_normals": write(format!("{i}.qnrm"), &floats(q.normals.as_ref().unwrap())),
            "bounds": [b.0, b.1],
        }));
    }
    let first = std::fs::read(dir.path().join("0.f32")).unwrap();
    let mut bad_magic = first.clone();
    bad_magic[0] = b'X';
    let refused = [
        (
            "truncated",
            write("truncated".into(), &first[..first.len() - 4]),
            "length",
        ),
        ("bad-magic", write("bad-magic".into(), &bad_magic), "layout"),
        ("short", write("short".into(), &first[..10]), "truncated"),
    ];
    let manifest = serde_json::json!({
        "vertices": n,
        "frames": entries,
        "refused": refused.iter().map(|(name, file, code)| serde_json::json!({"name": name, "file": file, "code": code})).collect::<Vec<_>>(),
    });
    std::fs::write(dir.path().join("manifest.json"), manifest.to_string()).unwrap();
    let text = common::node_test("viewer/test/frames.test.mjs", "VIEWER_FRAMES", dir.path());
    assert!(text.contains("# pass 4"), "{text}");
}
