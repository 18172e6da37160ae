//! `mq16` (issue 12): key and predicted frames decode to the `q16` frame
//! byte for byte, over clips on every fixture and a procedural mesh in
//! motion, with and without normals; viewers that skip frames or join late
//! decode every frame they are sent; corrupt or truncated frames are
//! errors, never a crash or a wrong mesh.

use crate::common;

use common::{busiest_joint, load_fixture, rotation_clip};
use skinwire::procedural::MeshKind;
use skinwire::skin::clip::{Clip, Wrap};
use skinwire::skin::{Frame, JointCache, Method, Pose, SkinnedMesh, deform};
use skinwire::wire::frame::{Encoding, Q16Hint, encode_q16_hinted};
use skinwire::wire::mq16::{Mq16Decoder, Mq16Encoder, Mq16Error, Prediction};

const FPS: f32 = 30.0;

/// Which frames a viewer reads, by index.
type Reads = fn(usize) -> bool;

/// `frames` q16 frames of `clip` on `mesh`, as an `mq16` stream encodes
/// them (a sticky box carried from frame to frame), sequence numbers from 0.
fn q16_stream(mesh: &SkinnedMesh, clip: &Clip, frames: usize, normals: bool) -> Vec<Vec<u8>> {
    let n = mesh.vertex_count();
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let mut cache = JointCache::new(mesh.skeleton());
    let mut frame = Frame::new(n, normals);
    let mut hint = Q16Hint::sticky();
    (0..frames)
        .map(|i| {
            clip.sample_into(i as f32 / FPS, Wrap::Loop, &mut pose);
            deform(mesh, &pose, Method::Lbs, &mut cache, &mut frame).unwrap();
            let mut out = vec![0u8; Encoding::Q16.frame_len(n, normals)];
            encode_q16_hinted(i as u32, &frame, &mut out, &mut hint).unwrap();
            out
        })
        .collect()
}

/// Every fixture with its own first clip (or, lacking one, a turn of its
/// busiest joint), the procedural humanoid turning a joint, and the
/// humanoid holding still.
fn streams(normals: bool) -> Vec<(String, Vec<Vec<u8>>)> {
    let mut out = Vec::new();
    for name in [
        "CesiumMan.gltf",
        "RiggedFigure.gltf",
        "RiggedSimple.gltf",
        "SimpleSkin.gltf",
    ] {
        let rig = load_fixture(name);
        if normals && rig.mesh.normals().is_none() {
            continue;
        }
        let clip = rig.clips.first().cloned().unwrap_or_else(|| {
            rotation_clip(
                "turn",
                busiest_joint(&rig),
                glam::Quat::from_rotation_z(1.2),
            )
        });
        out.push((name.to_string(), q16_stream(&rig.mesh, &clip, 40, normals)));
    }
    let mesh = MeshKind::Realistic.build(20_003, 64, 4).unwrap();
    let joint = mesh.skeleton().index(5).unwrap();
    let clip = rotation_clip("turn", joint, glam::Quat::from_rotation_x(0.9));
    out.push(("realistic".into(), q16_stream(&mesh, &clip, 40, normals)));
    // A still pose: every predicted residual is zero, the codec's streams
    // are little more than control bytes (2 per 256 vertices).
    let still = rotation_clip("still", joint, glam::Quat::IDENTITY);
    out.push(("still".into(), q16_stream(&mesh, &still, 40, normals)));
    out
}

#[test]
fn key_and_predicted_frames_decode_to_the_q16_frame_byte_for_byte() {
    for normals in [false, true] {
        for (name, frames) in streams(normals) {
            let mut enc = Mq16Encoder::new();
            // One viewer per prediction, each sent that form whenever the
            // encoder can make it (a key frame until then).
            let mut decoders: Vec<Mq16Decoder> = (0..3).map(|_| Mq16Decoder::new()).collect();
            let mut sizes = [0usize; 3];
            let mut buf = Vec::new();
            let mut got = Vec::new();
            for (i, q16) in frames.iter().enumerate() {
                for (d, p) in [Prediction::Key, Prediction::Previous, Prediction::Linear]
                    .into_iter()
                    .enumerate()
                {
                    let p = if enc.can_predict(p) {
                        p
                    } else {
                        Prediction::Key
                    };
                    enc.encode(q16, p, &mut buf).unwrap();
                    if i >= 2 {
                        sizes[d] += buf.len();
                    }
                    decoders[d].decode(&buf, &mut got).unwrap_or_else(|e| {
                        panic!("{name} normals={normals} frame {i} {p:?}: {e}")
                    });
                    assert!(
                        got == *q16,
                        "{name} normals={normals} frame {i} {p:?}: not the q16 frame"
                    );
                }
                enc.push(q16).unwrap();
            }
            let q16_bytes: usize = frames[2..].iter().map(Vec::len).sum();
            println!(
                "{name} normals={normals}: key {:.3}, previous {:.3}, linear {:.3} of q16",
                sizes[0] as f64 / q16_bytes as f64,
                sizes[1] as f64 / q16_bytes as f64,
                sizes[2] as f64 / q16_bytes as f64
            );
            // Prediction must pay for itself on a moving mesh.
            assert!(sizes[2] < sizes[0], "{name}: linear not smaller than key");
            assert!(sizes[1] < sizes[0], "{name}: previous not smaller than key");
        }
    }
}

/// The form a channel sends a viewer whose newest frames are `last`:
/// linear if it holds the two before this one, previous if it holds the
/// one before, else a key frame.
fn form_for(seq: u32, last: &[u32]) -> Prediction {
    let has = |s: u32| last.contains(&s);
    match (
        seq.checked_sub(1).is_some_and(has),
        seq.checked_sub(2).is_some_and(has),
    ) {
        (true, true) => Prediction::Linear,
        (true, false) => Prediction::Previous,
        _ => Prediction::Key,
    }
}

#[test]
fn viewers_that_skip_frames_or_join_late_decode_every_frame_they_are_sent() {
    let (name, frames) = streams(true).remove(0);
    let mut enc = Mq16Encoder::new();
    // Which frames a viewer reads (every one, every fifth, from the 17th
    // on, all but one in seven), its decoder, the sequence numbers it holds.
    let reads: [Reads; 4] = [|_| true, |i| i % 5 == 0, |i| i >= 17, |i| i % 7 != 3];
    let mut viewers: Vec<(Reads, Mq16Decoder, Vec<u32>)> = reads
        .into_iter()
        .map(|r| (r, Mq16Decoder::new(), Vec::new()))
        .collect();
    let (mut buf, mut got) = (Vec::new(), Vec::new());
    let mut forms = [0usize; 3];
    for (i, q16) in frames.iter().enumerate() {
        let seq = i as u32;
        for (reads, dec, held) in &mut viewers {
            if !reads(i) {
                continue;
            }
            let p = form_for(seq, held);
            forms[p.history()] += 1;
            enc.encode(q16, p, &mut buf).unwrap();
            dec.decode(&buf, &mut got)
                .unwrap_or_else(|e| panic!("{name} frame {i} {p:?}: {e}"));
            assert!(got == *q16, "{name} frame {i} {p:?}: not the q16 frame");
            held.push(seq);
            if held.len() > 2 {
                held.remove(0);
            }
        }
        enc.push(q16).unwrap();
    }
    // Each form was exercised; the every-fifth viewer only ever took keys.
    assert!(forms.iter().all(|&f| f > 0), "{forms:?}");
    // A predicted frame sent to a viewer lacking its reference is refused.
    let mut late = Mq16Decoder::new();
    let mut enc = Mq16Encoder::new();
    enc.push(&frames[10]).unwrap();
    enc.encode(&frames[11], Prediction::Previous, &mut buf)
        .unwrap();
    let err = late.decode(&buf, &mut got).unwrap_err();
    assert!(
        matches!(
            err,
            Mq16Error::MissingReference {
                seq: 11,
                reference: 10,
                ..
            }
        ),
        "{err}"
    );
    // Given the reference, it decodes.
    let predicted = buf.clone();
    let mut fresh = Mq16Encoder::new();
    fresh
        .encode(&frames[10], Prediction::Key, &mut buf)
        .unwrap();
    late.decode(&buf, &mut got).unwrap();
    late.decode(&predicted, &mut got).unwrap();
    assert!(got == frames[11]);
}

#[test]
fn corrupt_or_truncated_frames_are_errors_never_a_wrong_mesh() {
    let (_, frames) = streams(true).remove(0);
    let mut enc = Mq16Encoder::new();
    enc.push(&frames[0]).unwrap();
    enc.push(&frames[1]).unwrap();
    let mut key = Vec::new();
    let mut linear = Vec::new();
    enc.encode(&frames[2], Prediction::Key, &mut key).unwrap();
    enc.encode(&frames[2], Prediction::Linear, &mut linear)
        .unwrap();
    let primed = || {
        let mut d = Mq16Decoder::new();
        let mut scratch = Vec::new();
        let mut e = Mq16Encoder::new();
        for f in &frames[..2] {
            let mut b = Vec::new();
            e.encode(f, Prediction::Key, &mut b).unwrap();
            d.decode(&b, &mut scratch).unwrap();
            e.push(f).unwrap();
        }
        d
    };
    let mut got = Vec::new();
    for bytes in [&key, &linear] {
        // Every truncation.
        for len in 0..bytes.len() {
            let mut d = primed();
            assert!(
                d.decode(&bytes[..len], &mut got).is_err(),
                "truncated to {len} decoded"
            );
        }
        // Flipped bits across the whole frame: an error, or (where the bit
        // does not matter) exactly the q16 frame; never anything else.
        let step = (bytes.len() / 997).max(1);
        let (mut refused, mut same) = (0, 0);
        for at in (0..bytes.len()).step_by(step) {
            for bit in [0, 3, 7] {
                let mut bad = bytes.clone();
                bad[at] ^= 1 << bit;
                let mut d = primed();
                match d.decode(&bad, &mut got) {
                    Err(_) => refused += 1,
                    Ok(()) => {
                        assert!(
                            got == frames[2],
                            "byte {at} bit {bit}: a wrong mesh decoded"
                        );
                        same += 1;
                    }
                }
            }
        }
        println!("flips: {refused} refused, {same} harmless");
        assert!(refused > 0);
        // Garbage of every small length, and a header claiming a huge mesh.
        let mut d = primed();
        for len in 0..128 {
            assert!(d.decode(&vec![0xA5; len], &mut got).is_err());
        }
        let mut huge = bytes.clone();
        huge[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(d.decode(&huge, &mut got).is_err());
    }
    // The intact frames still decode after all that.
    let mut d = primed();
    d.decode(&linear, &mut got).unwrap();
    assert!(got == frames[2]);
}

/// `Q16Hint::sticky`: consecutive frames share one box while they fit in
/// it and span 3/4 of it; every frame lies in its box, within half a step
/// of its floats, and its box is at most 4/3 of its bounds per axis.
#[test]
fn a_sticky_hint_keeps_the_box_while_frames_fit_and_keeps_the_precision() {
    let rig = load_fixture("CesiumMan.gltf");
    let clip = rig.clips[0].clone();
    let n = rig.mesh.vertex_count();
    let mut pose = Pose::for_skeleton(rig.mesh.skeleton());
    let mut cache = JointCache::new(rig.mesh.skeleton());
    let mut frame = Frame::new(n, false);
    let mut hint = Q16Hint::sticky();
    let mut boxes = std::collections::HashSet::new();
    let frames = 60;
    for i in 0..frames {
        clip.sample_into(i as f32 / FPS, Wrap::Loop, &mut pose);
        deform(&rig.mesh, &pose, Method::Lbs, &mut cache, &mut frame).unwrap();
        let mut out = vec![0u8; Encoding::Q16.frame_len(n, false)];
        encode_q16_hinted(i, &frame, &mut out, &mut hint).unwrap();
        boxes.insert(out[16..40].to_vec());
        let (origin, step) = common::q16_range(&out);
        let (lo, hi) = common::bbox(frame.positions());
        for a in 0..3 {
            let span = hi[a] - lo[a];
            assert!(
                step[a] * 65535.0 <= span * 4.0 / 3.0 * 1.0001,
                "frame {i} axis {a}: loose box"
            );
            assert!(
                origin[a] <= lo[a] && origin[a] + 65535.0 * step[a] >= hi[a],
                "frame {i}: outside"
            );
        }
        let decoded = skinwire::wire::frame::decode(&out).unwrap();
        let worst = common::max_dist(&decoded.positions, frame.positions());
        let half_step = step.iter().fold(0f32, |m, s| m.max(*s)) * 0.5 * 3f32.sqrt();
        assert!(
            worst <= half_step * 1.01,
            "frame {i}: {worst} over half a step {half_step}"
        );
    }
    println!("{} boxes over {frames} frames", boxes.len());
    assert!(
        boxes.len() < frames as usize / 2,
        "{} boxes over {frames} frames",
        boxes.len()
    );
}

/// The JavaScript decoder (`clients/js/mq16.js`, on three.js's bundled
/// meshopt decoder) and the Python one (`clients/python/mq16.py`, on PyPI's
/// meshopt) decode the frames these encoders write, for viewers
/// that read every frame, every fifth, or join late, to the q16 frames
/// byte for byte, and refuses corrupt, truncated and unreferenced frames
/// (`node --test clients/js/mq16.test.mjs`).
#[test]
fn the_javascript_decoder_decodes_what_the_encoder_writes() {
    common::ensure_peer_tools();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let mut viewers = Vec::new();
    let (mut decoded, mut refused) = (0usize, 0usize);
    for normals in [false, true] {
        let streams = streams(normals);
        for (mesh, frames) in streams.iter().filter(|(m, _)| m != "SimpleSkin.gltf") {
            let reads: [(&str, Reads); 3] = [
                ("every", |_| true),
                ("fifth", |i| i % 5 == 0),
                ("late", |i| i >= 17),
            ];
            for (who, reads) in reads {
                let mut enc = Mq16Encoder::new();
                let mut held: Vec<u32> = Vec::new();
                let mut list = Vec::new();
                for (i, q16) in frames.iter().enumerate() {
                    if reads(i) {
                        let p = form_for(i as u32, &held);
                        let mut buf = Vec::new();
                        enc.encode(q16, p, &mut buf).unwrap();
                        let stem = format!("{mesh}-{normals}-{who}-{i:03}");
                        std::fs::write(dir.path().join(format!("{stem}.mq16")), &buf).unwrap();
                        std::fs::write(dir.path().join(format!("{stem}.q16")), q16).unwrap();
                        list.push(serde_json::json!({"mq16": format!("{stem}.mq16"), "q16": format!("{stem}.q16")}));
                        decoded += 1;
                        held.push(i as u32);
                        if held.len() > 2 {
                            held.remove(0);
                        }
                    }
                    enc.push(q16).unwrap();
                }
                viewers.push(serde_json::json!({"name": format!("{mesh} normals={normals} {who}"), "frames": list}));
            }
        }
    }
    // Refusals, each for a fresh decoder: a predicted frame without its
    // reference, a truncated frame, a flipped codec byte, a flipped box.
    let (_, frames) = streams(true).remove(0);
    let mut enc = Mq16Encoder::new();
    enc.push(&frames[0]).unwrap();
    let mut predicted = Vec::new();
    enc.encode(&frames[1], Prediction::Previous, &mut predicted)
        .unwrap();
    let mut key = Vec::new();
    enc.encode(&frames[1], Prediction::Key, &mut key).unwrap();
    let mut flipped_stream = key.clone();
    let mid = 60 + (key.len() - 60) / 2;
    flipped_stream[mid] ^= 0x10;
    let mut flipped_box = key.clone();
    flipped_box[20] ^= 0x01;
    let bad: [(&str, &[u8], Option<&str>); 4] = [
        ("unreferenced", &predicted, Some("missing-reference")),
        ("truncated", &key[..key.len() - 7], Some("truncated")),
        ("flipped-stream", &flipped_stream, None),
        ("flipped-box", &flipped_box, Some("checksum")),
    ];
    for (name, bytes, code) in bad {
        // The Rust decoder refuses each too.
        assert!(
            Mq16Decoder::new().decode(bytes, &mut Vec::new()).is_err(),
            "{name}"
        );
        std::fs::write(dir.path().join(format!("{name}.mq16")), bytes).unwrap();
        viewers.push(serde_json::json!({"name": name, "frames": [{"mq16": format!("{name}.mq16"), "error": code}]}));
        refused += 1;
    }
    let manifest = serde_json::json!({"viewers": viewers, "decoded": decoded, "refused": refused});
    std::fs::write(dir.path().join("manifest.json"), manifest.to_string()).unwrap();
    common::node_test("clients/js/mq16.test.mjs", "MQ16_FRAMES", dir.path());
    println!("JavaScript decoder: {decoded} frames decoded, {refused} refused");

    // The README's Python decoder (PyPI meshopt and numpy), on the same frames.
    ensure_python_meshopt();
    let out = std::process::Command::new("python3")
        .arg(root.join("clients/python/mq16.py"))
        .arg(dir.path())
        .output()
        .expect("python3 must be installed");
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}");
    assert!(
        out.status.success(),
        "the Python decoder failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains(&format!("{decoded} frames decoded, {refused} refused")),
        "{text}"
    );
}

/// Installs PyPI's meshopt (and numpy) for the Python decoder if missing.
fn ensure_python_meshopt() {
    let has = std::process::Command::new("python3")
        .args(["-c", "import meshopt, numpy"])
        .status()
        .is_ok_and(|s| s.success());
    if has {
        return;
    }
    let status = std::process::Command::new("python3")
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "meshopt==0.1.0",
        ])
        .status()
        .expect("python3 with pip must be installed");
    assert!(status.success(), "pip install meshopt==0.1.0 failed");
}

/// The service's per-channel encoder (`service::channel_codec`): viewers
/// that read every frame, every third, from the tenth, or read a frame
/// older than one already encoded for another viewer, are each sent frames
/// they decode to the channel's q16 frame; forms are encoded once per
/// frame and shared.
#[test]
fn a_channel_codec_serves_every_viewer_a_frame_it_can_decode() {
    use bytes::Bytes;
    use skinwire::service::channel_codec::ChannelCodec;
    let (_, frames) = streams(true).remove(0);
    let frames: Vec<Bytes> = frames.into_iter().map(Bytes::from).collect();
    let mut codec = ChannelCodec::default();
    let reads: [Reads; 3] = [|_| true, |i| i % 3 == 0, |i| i >= 10];
    let mut viewers: Vec<(Reads, Mq16Decoder, Vec<u32>)> = reads
        .into_iter()
        .map(|r| (r, Mq16Decoder::new(), Vec::new()))
        .collect();
    let mut got = Vec::new();
    let mut forms = [0usize; 3];
    let mut shared = 0;
    for (i, f) in frames.iter().enumerate() {
        let mut sent_this_frame: Vec<Bytes> = Vec::new();
        for (reads, dec, held) in &mut viewers {
            if !reads(i) {
                continue;
            }
            let sent = codec.encode_for(f, held).unwrap();
            assert!(!sent.stray);
            forms[sent.form.history()] += 1;
            if sent_this_frame
                .iter()
                .any(|b| b.as_ptr() == sent.bytes.as_ptr())
            {
                shared += 1;
            }
            sent_this_frame.push(sent.bytes.clone());
            dec.decode(&sent.bytes, &mut got)
                .unwrap_or_else(|e| panic!("frame {i} {:?}: {e}", sent.form));
            assert!(got == f[..], "frame {i} {:?}", sent.form);
            held.push(i as u32);
            if held.len() > 2 {
                held.remove(0);
            }
        }
        // A viewer that reads frame i − 1 now, after frame i was encoded:
        // a key frame of its own, which it decodes, and must not count.
        if i == 20 {
            let mut stray = Mq16Decoder::new();
            let sent = codec.encode_for(&frames[19], &[17, 18]).unwrap();
            assert!(sent.stray && sent.form == Prediction::Key);
            stray.decode(&sent.bytes, &mut got).unwrap();
            assert!(got == frames[19][..]);
        }
    }
    println!("forms key/previous/linear {forms:?}, {shared} shared");
    assert!(forms.iter().all(|&n| n > 0), "{forms:?}");
    assert!(shared > 0, "no form was shared between viewers");
}

/// Adaptive delivery (issue 12): a viewer that skips frames, as one on a
/// link a quarter as fast as the stream does, is sent frames predicted
/// from the last frame it got, not key frames, while a viewer that reads
/// every frame gets linear ones; both decode every frame to the channel's
/// q16 frame, and the skipper's frames are smaller than key frames of the
/// same frames. A frame predicted from a frame the decoder holds but not
/// as its newest is refused.
#[test]
fn a_skipping_viewer_gets_frames_predicted_from_the_last_one_it_got() {
    use bytes::Bytes;
    use skinwire::service::channel_codec::ChannelCodec;
    for (name, frames) in streams(true) {
        let frames: Vec<Bytes> = frames.into_iter().map(Bytes::from).collect();
        let mut codec = ChannelCodec::default();
        let reads: [Reads; 2] = [|_| true, |i| i % 4 == 0];
        let mut viewers: Vec<(Reads, Mq16Decoder, Vec<u32>, Vec<Prediction>)> = reads
            .into_iter()
            .map(|r| (r, Mq16Decoder::new(), Vec::new(), Vec::new()))
            .collect();
        let (mut got, mut key) = (Vec::new(), Vec::new());
        let (mut skipper_bytes, mut key_bytes) = (0usize, 0usize);
        for (i, f) in frames.iter().enumerate() {
            for (v, (reads, dec, held, forms)) in viewers.iter_mut().enumerate() {
                if !reads(i) {
                    continue;
                }
                let sent = codec.encode_for(f, held).unwrap();
                dec.decode(&sent.bytes, &mut got)
                    .unwrap_or_else(|e| panic!("{name} viewer {v} frame {i}: {e}"));
                assert!(got == f[..], "{name} viewer {v} frame {i}");
                forms.push(sent.form);
                if v == 1 && i > 0 {
                    skipper_bytes += sent.bytes.len();
                    Mq16Encoder::new()
                        .encode(f, Prediction::Key, &mut key)
                        .unwrap();
                    key_bytes += key.len();
                }
                held.push(i as u32);
                if held.len() > 2 {
                    held.remove(0);
                }
            }
        }
        let (every, skipper) = (&viewers[0].3, &viewers[1].3);
        assert!(
            every[2..].iter().all(|p| *p == Prediction::Linear),
            "{name}: {every:?}"
        );
        assert_eq!(skipper[0], Prediction::Key, "{name}");
        assert!(
            skipper[1..].iter().all(|p| *p == Prediction::Previous),
            "{name}: {skipper:?}"
        );
        println!(
            "{name}: the skipping viewer's frames are {:.3} of key frames",
            skipper_bytes as f64 / key_bytes as f64
        );
        // (SimpleSkin's 10 vertices are mostly header either way.)
        let vertices = u32::from_le_bytes(frames[0][8..12].try_into().unwrap());
        assert!(
            vertices < 100 || skipper_bytes * 10 < key_bytes * 9,
            "{name}: {skipper_bytes} bytes predicted against {key_bytes} as keys"
        );
    }
    // A decoder whose newest frame is 11 refuses frame 15 predicted from 10.
    let (_, frames) = streams(false).remove(0);
    let (mut buf, mut got) = (Vec::new(), Vec::new());
    let mut dec = Mq16Decoder::new();
    let mut enc = Mq16Encoder::new();
    enc.encode(&frames[10], Prediction::Key, &mut buf).unwrap();
    dec.decode(&buf, &mut got).unwrap();
    let mut from_ten = Mq16Encoder::new();
    from_ten.push(&frames[10]).unwrap();
    from_ten
        .encode(&frames[15], Prediction::Previous, &mut buf)
        .unwrap();
    let from_ten_bytes = buf.clone();
    enc.commit();
    enc.encode(&frames[11], Prediction::Previous, &mut buf)
        .unwrap();
    dec.decode(&buf, &mut got).unwrap();
    let err = dec.decode(&from_ten_bytes, &mut got).unwrap_err();
    assert!(
        matches!(
            err,
            Mq16Error::MissingReference {
                seq: 15,
                reference: 10,
                ..
            }
        ),
        "{err}"
    );
    // A linear prediction must extrapolate one step.
    let mut enc = Mq16Encoder::new();
    enc.push(&frames[10]).unwrap();
    enc.push(&frames[11]).unwrap();
    assert!(
        enc.encode(&frames[14], Prediction::Linear, &mut buf)
            .is_err()
    );
}
