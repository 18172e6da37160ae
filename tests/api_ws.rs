//! WebSocket streams, viewer channels, restart and shutdown, against a real
//! server on port 0 (issue 4).

mod common;

use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::Request;
use common::service::*;
use common::ws::*;
use common::{bbox, q16_range};
use futures_util::{SinkExt, StreamExt};
use glam::Quat;
use serde_json::json;
use skinwire::rig::{ImportLimits, Rig, import};
use skinwire::service::{ServiceConfig, app};
use skinwire::skin::{Frame, JointCache, Method, Pose, deform};
use skinwire::wire::frame;
use tokio::net::TcpStream;
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::Frame as WsFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::{CloseCode, Data, OpCode};

async fn server_with(dir: &TempDir, config: ServiceConfig) -> Server {
    spawn_server(state_in(dir, config).await).await
}

async fn upload_to(server: &Server, name: &str) -> String {
    upload(&app(server.state.clone()), name).await
}

fn rig(name: &str) -> Rig {
    import(&fixture(name), &ImportLimits::default()).unwrap()
}

fn core(rig: &Rig, pose: &Pose) -> Frame {
    core_with(rig, pose, Method::Lbs, false)
}

fn core_with(rig: &Rig, pose: &Pose, method: Method, normals: bool) -> Frame {
    let mut f = Frame::new(rig.mesh.vertex_count(), normals);
    deform(
        &rig.mesh,
        pose,
        method,
        &mut JointCache::new(rig.mesh.skeleton()),
        &mut f,
    )
    .unwrap();
    f
}

fn twist(angle: f32) -> serde_json::Value {
    let q = Quat::from_rotation_y(angle);
    json!({"joints": {"node_3": {"rotation": q.to_array()}}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn direct_mode_answers_200_poses_with_200_frames_in_order() {
    let dir = TempDir::new("ws-direct");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    let hello = next_json(&mut ws).await;
    assert_eq!(hello["type"], "hello");
    assert_eq!(hello["rig"]["id"], id);
    for seq in 0..200u32 {
        send(
            &mut ws,
            json!({"seq": seq * 3 + 7, "pose": twist(seq as f32 * 0.01)}),
        )
        .await;
    }
    let r = rig("RiggedSimple.glb");
    for seq in 0..200u32 {
        let f = next_frame(&mut ws).await;
        assert_eq!(f.seq, seq * 3 + 7, "frames arrive in order with seq echoed");
        if seq % 50 == 0 {
            let pj: skinwire::wire::pose::PoseJson =
                serde_json::from_value(twist(seq as f32 * 0.01)).unwrap();
            let want = core(&r, &pj.to_pose(r.mesh.skeleton()).unwrap());
            assert_eq!(f.positions, want.positions());
        }
    }
    // A clip in direct mode.
    send(
        &mut ws,
        json!({"seq": 1, "clip": {"index": 0, "time": 1.0}, "normals": true}),
    )
    .await;
    let f = next_frame(&mut ws).await;
    assert!(f.normals.is_some());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn q16_streams_send_half_the_bytes_within_half_a_step_of_the_core() {
    let dir = TempDir::new("ws-q16");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "CesiumMan.gltf").await;
    let mut viewer = connect(&server, &format!("/v1/rigs/{id}/watch?channel=q")).await;
    next_json(&mut viewer).await;
    let mut ws = connect(
        &server,
        &format!("/v1/rigs/{id}/stream?channel=q&encoding=q16"),
    )
    .await;
    next_json(&mut ws).await;
    // With normals: LBS (straight from the kernel), then DQS (floats, then
    // the quantiser), each within half a step of the core.
    let r = rig("CesiumMan.gltf");
    let n = r.mesh.vertex_count();
    let mut pose = Pose::for_skeleton(r.mesh.skeleton());
    r.clips[0].sample_into(0.5, skinwire::skin::clip::Wrap::Clamp, &mut pose);
    let mut bytes = Vec::new();
    let mut worst = 0f32;
    for (seq, method, m) in [(4u32, "lbs", Method::Lbs), (3, "dqs", Method::Dqs)] {
        send(
            &mut ws,
            json!({"seq": seq, "method": method, "clip": {"index": 0, "time": 0.5}, "normals": true}),
        )
        .await;
        bytes = match next(&mut ws).await {
            Message::Binary(b) => b.to_vec(),
            other => panic!("expected a frame, got {other:?}"),
        };
        assert_eq!(
            bytes.len(),
            16 + 24 + n * 12,
            "6 bytes a vertex for each array"
        );
        let flags = u32::from_le_bytes(bytes[12..16].try_into().unwrap());
        assert_eq!(flags, 1 | 2 | 4, "positions, normals, quantised");
        let got = frame::decode(&bytes).unwrap();
        assert_eq!(got.seq, seq);
        let want = core_with(&r, &pose, m, true);
        let (origin, step) = q16_range(&bytes);
        let (lo, hi) = bbox(want.positions());
        for a in 0..3 {
            assert!(step[a] <= (hi[a] - lo[a]) / 65535.0 * 2.0 * (1.0 + 1e-5));
        }
        for (p, q) in want.positions().iter().zip(&got.positions) {
            for a in 0..3 {
                assert!(origin[a] <= p[a] && p[a] <= origin[a] + 65535.0 * step[a]);
                let err = (p[a] - q[a]).abs();
                worst = worst.max(err / step[a]);
                assert!(err <= 0.5 * step[a] + 2.0 * f32::EPSILON * p[a].abs().max(1.0));
            }
        }
        let normals = got.normals.as_ref().unwrap();
        for (p, q) in want.normals().unwrap().iter().zip(normals) {
            for a in 0..3 {
                assert!(
                    (p[a] - q[a]).abs() <= 0.5 / 32767.0 + 1e-6,
                    "{method}: {p:?} {q:?}"
                );
            }
        }
    }
    println!(
        "q16 CesiumMan: {} bytes against {} in f32; worst position error {worst:.3} steps",
        bytes.len(),
        16 + n * 24
    );
    // The channel's viewer gets the poster's bytes (the latest frame).
    let mut seen = Vec::new();
    while seen != bytes {
        match next(&mut viewer).await {
            Message::Binary(b) => seen = b.to_vec(),
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    // Later frames of the stream, positions only: quantised over a box
    // around the frame (straight from the LBS kernel, over the joints'
    // moved rest boxes, where it can), still within half a step, the step
    // at most twice the tight one.
    for (seq, time) in [(5u32, 0.51f32), (6, 0.52), (7, 1.5)] {
        send(
            &mut ws,
            json!({"seq": seq, "clip": {"index": 0, "time": time}}),
        )
        .await;
        let bytes = match next(&mut ws).await {
            Message::Binary(b) => b,
            other => panic!("expected a frame, got {other:?}"),
        };
        assert_eq!(bytes.len(), 16 + 24 + n * 6);
        let got = frame::decode(&bytes).unwrap();
        r.clips[0].sample_into(time, skinwire::skin::clip::Wrap::Clamp, &mut pose);
        let want = core(&r, &pose);
        let (origin, step) = q16_range(&bytes);
        let (lo, hi) = bbox(want.positions());
        for a in 0..3 {
            assert!(origin[a] <= lo[a], "seq {seq}: the box holds the frame");
            assert!(origin[a] + 65535.0 * step[a] >= hi[a] * (1.0 - 1e-6));
            assert!(step[a] <= (hi[a] - lo[a]) / 65535.0 * 2.0 * (1.0 + 1e-5));
        }
        for (p, q) in want.positions().iter().zip(&got.positions) {
            for a in 0..3 {
                let err = (p[a] - q[a]).abs();
                assert!(
                    err <= 0.5 * step[a] + 2.0 * f32::EPSILON * p[a].abs().max(1.0),
                    "seq {seq}"
                );
            }
        }
        println!("q16 frame {seq}: origin {origin:?}, tight min {lo:?}");
    }
    // The DQS frame went through floats; the LBS ones, on these gentle
    // poses, straight from the kernel.
    let m = server.state.metrics.render();
    for (path, want) in [("floats", 1), ("kernel", 4)] {
        let line = format!("skinwire_q16_frames_total{{path=\"{path}\"}} {want}");
        assert!(m.lines().any(|l| l == line), "{line} in\n{m}");
    }

    // Unknown encodings, and an encoding asked of a viewer, are 400 before
    // the upgrade.
    for path in [
        format!("/v1/rigs/{id}/stream?encoding=f16"),
        format!("/v1/rigs/{id}/watch?channel=q&encoding=q16"),
        format!("/v1/rigs/{id}/watch?channel=q&encoding=f32"),
    ] {
        refused_with_400(&server, &path).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_messages_get_errors_and_violations_close_the_stream() {
    let dir = TempDir::new("ws-bad");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    for bad in [
        "not json".to_owned(),
        json!({"seq": 1, "pose": {"joints": {"knee": {"rotation": [0, 0, 0, 1]}}}}).to_string(),
        json!({"pose": {"joints": {}}}).to_string(),
        json!({"play": {"clip": "walk"}}).to_string(),
        json!({"configure": {"fps": 0}}).to_string(),
    ] {
        ws.send(Message::Text(bad.clone().into())).await.unwrap();
        let e = next_json(&mut ws).await;
        assert_eq!(e["type"], "error", "{bad}");
        assert!(e["problem"]["status"].as_u64().is_some(), "{e}");
    }
    // Still open: a good pose gets its frame.
    send(&mut ws, json!({"seq": 9, "pose": twist(0.3)})).await;
    assert_eq!(next_frame(&mut ws).await.seq, 9);
    // A binary message is not part of the protocol: 1003.
    ws.send(Message::Binary(vec![1, 2, 3].into()))
        .await
        .unwrap();
    assert_eq!(close_code(&mut ws).await, CloseCode::Unsupported);
    // An oversized message: 1009.
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    let huge = format!("{{\"seq\": 1, \"pad\": \"{}\"}}", "x".repeat(2 << 20));
    let _ = ws.send(Message::Text(huge.into())).await;
    assert_eq!(close_code(&mut ws).await, CloseCode::Size);
}

/// A raw client frame: `fin` false for a fragment.
fn raw(payload: &[u8], opcode: Data, fin: bool) -> Message {
    Message::Frame(WsFrame::message(
        payload.to_vec(),
        OpCode::Data(opcode),
        fin,
    ))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fragments_pings_and_malformed_frames_follow_rfc_6455() {
    let dir = TempDir::new("ws-rfc");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let path = format!("/v1/rigs/{id}/stream");

    // A pose in three fragments is one message; a ping is answered in
    // between with the same payload.
    let mut ws = connect(&server, &path).await;
    next_json(&mut ws).await;
    let text = json!({"seq": 41, "pose": twist(0.2)}).to_string();
    let (a, rest) = text.as_bytes().split_at(5);
    let (b, c) = rest.split_at(7);
    ws.send(raw(a, Data::Text, false)).await.unwrap();
    ws.send(Message::Ping(b"are you there".to_vec().into()))
        .await
        .unwrap();
    ws.send(raw(b, Data::Continue, false)).await.unwrap();
    ws.send(raw(c, Data::Continue, true)).await.unwrap();
    let mut pong = None;
    let frame = loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .unwrap()
        {
            Some(Ok(Message::Pong(p))) => pong = Some(p.to_vec()),
            Some(Ok(Message::Binary(b))) => break frame::decode(&b).unwrap(),
            other => panic!("unexpected {other:?}"),
        }
    };
    assert_eq!(frame.seq, 41);
    assert_eq!(pong.as_deref(), Some(&b"are you there"[..]));

    // Fragments each under the 1 MiB limit, over it together: 1009.
    let mut ws = connect(&server, &path).await;
    next_json(&mut ws).await;
    let half = vec![b' '; 600 << 10];
    ws.send(raw(b"{", Data::Text, false)).await.unwrap();
    ws.send(raw(&half, Data::Continue, false)).await.unwrap();
    let _ = ws.send(raw(&half, Data::Continue, true)).await;
    assert_eq!(close_code(&mut ws).await, CloseCode::Size);

    // A text message that is not UTF-8: 1007.
    let mut ws = connect(&server, &path).await;
    next_json(&mut ws).await;
    ws.send(raw(&[b'{', 0xff, 0xfe, b'}'], Data::Text, true))
        .await
        .unwrap();
    assert_eq!(close_code(&mut ws).await, CloseCode::Invalid);

    // A continuation with nothing to continue: 1002.
    let mut ws = connect(&server, &path).await;
    next_json(&mut ws).await;
    ws.send(raw(b"{}", Data::Continue, true)).await.unwrap();
    assert_eq!(close_code(&mut ws).await, CloseCode::Protocol);

    // A client frame without a mask (RFC 6455 §5.1): 1002. Written by hand,
    // since client libraries always mask.
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut tcp = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    let request = format!(
        "GET {path} HTTP/1.1\r\nHost: {}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
        server.addr
    );
    tcp.write_all(request.as_bytes()).await.unwrap();
    let mut head = Vec::new();
    while !head.ends_with(b"\r\n\r\n") {
        head.push(tcp.read_u8().await.unwrap());
    }
    assert!(
        head.starts_with(b"HTTP/1.1 101"),
        "{}",
        String::from_utf8_lossy(&head)
    );
    // A server frame: (opcode, payload); lengths up to 64 KiB here.
    async fn server_frame(tcp: &mut tokio::net::TcpStream) -> (u8, Vec<u8>) {
        let (b0, b1) = (tcp.read_u8().await.unwrap(), tcp.read_u8().await.unwrap());
        assert_eq!(b1 & 0x80, 0, "server frames are not masked");
        let len = match b1 & 0x7f {
            126 => tcp.read_u16().await.unwrap() as usize,
            n => n as usize,
        };
        let mut payload = vec![0; len];
        tcp.read_exact(&mut payload).await.unwrap();
        (b0 & 0x0f, payload)
    }
    let (op, _) = server_frame(&mut tcp).await;
    assert_eq!(op, 1, "the hello is text");
    let body = br#"{"seq": 1, "pose": {}}"#;
    let mut unmasked = vec![0x81, body.len() as u8];
    unmasked.extend_from_slice(body);
    tcp.write_all(&unmasked).await.unwrap();
    let (op, payload) = server_frame(&mut tcp).await;
    assert_eq!(op, 8, "a close frame");
    assert_eq!(u16::from_be_bytes([payload[0], payload[1]]), 1002);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keyframe_mode_streams_timestamped_core_frames_over_the_socket() {
    // The keyframe clock itself (every tick, the slerp at its time) is
    // tested exactly on a paused clock in `service::ws`'s unit tests; this
    // is the same mode end to end, over a real socket and the wall clock.
    let dir = TempDir::new("ws-key");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    // One pose held from 0 s to 2 s: every frame is the core at that pose,
    // whatever its time.
    let a = Quat::from_rotation_y(1.4) * Quat::from_rotation_x(0.5);
    let kf = |t: f64| json!({"keyframe": {"time": t, "pose": {"joints": {"node_3": {"rotation": a.to_array()}}}}});
    send(&mut ws, kf(0.0)).await;
    send(&mut ws, kf(2.0)).await;
    send(
        &mut ws,
        json!({"configure": {"fps": 30, "delay_ms": 0, "timestamps": true}}),
    )
    .await;
    let r = rig("RiggedSimple.glb");
    let skel = r.mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    pose.joint_mut(skel.find("node_3").unwrap()).rotation =
        Some(skinwire::skin::UnitQuat::new(a.to_array()).unwrap());
    let want = core(&r, &pose);
    let mut last_time = f64::NEG_INFINITY;
    for _ in 0..15 {
        let stamp = next_json(&mut ws).await;
        assert_eq!(stamp["type"], "frame");
        let time = stamp["time"].as_f64().unwrap();
        assert!(time > last_time, "times ascend: {time} after {last_time}");
        last_time = time;
        let f = next_frame(&mut ws).await;
        assert_eq!(f.seq, stamp["seq"].as_u64().unwrap() as u32);
        let err = common::max_dist(&f.positions, want.positions());
        assert!(err < 1e-5, "frame at {time}: {err:e}");
    }
    send(&mut ws, json!({"stop": {}})).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn playback_arrives_at_the_requested_rate() {
    let dir = TempDir::new("ws-play");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "CesiumMan.gltf").await;
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    send(
        &mut ws,
        json!({"play": {"clip": 0, "speed": 1.0, "loop": true, "fps": 30}}),
    )
    .await;
    let first = next_frame(&mut ws).await.seq;
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < Duration::from_secs(2) {
        next_frame(&mut ws).await;
        n += 1;
    }
    let rate = n as f64 / start.elapsed().as_secs_f64();
    println!(
        "playback: {n} frames in {:.2} s = {rate:.1} fps (asked 30), first seq {first}",
        start.elapsed().as_secs_f64()
    );
    assert!((24.0..=36.0).contains(&rate), "rate {rate}");
    send(&mut ws, json!({"stop": {}})).await;
}

/// Three viewers get the poster's frames; a viewer that never reads blocks
/// no one, and the server's memory stays bounded while it is stuck. The
/// server is a process of its own, its peak resident size read from
/// /proc: this binary's other tests run beside this one, and measured in
/// this process their allocations (and the test's own clients') counted
/// as the server's (CI saw 101 and 145 MB under load; alone it grows 7).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn channels_fan_out_and_a_stuck_viewer_blocks_no_one() {
    let data = tempfile::tempdir().unwrap();
    let server = common::process::start(common::process::serve_command(data.path()));
    let addr = server.addr.clone();
    // A 100k-vertex rig: 1.2 MB per frame, so an unbounded buffer would show.
    let synthetic = skinwire::procedural::synthetic_rig(100_000, 32, 4).unwrap();
    let glb = skinwire::rig::export::rig_glb(&synthetic);
    let uploaded = {
        let addr = addr.clone();
        tokio::task::spawn_blocking(move || {
            common::hostile::upload(&addr, &glb, &[("Content-Type", "model/gltf-binary")])
        })
        .await
        .unwrap()
    };
    assert_eq!(uploaded.status, 201, "{}", uploaded.text());
    let id = uploaded.json()["id"].as_str().unwrap().to_owned();
    let open = |path: String| {
        let url = format!("ws://{addr}{path}");
        async move { connect_async(url).await.unwrap().0 }
    };

    // The stuck viewer: a WebSocket handshake, then never a read.
    let stuck = open(format!("/v1/rigs/{id}/watch?channel=c")).await;
    let mut viewers = Vec::new();
    for _ in 0..3 {
        let mut v = open(format!("/v1/rigs/{id}/watch?channel=c")).await;
        assert_eq!(next_json(&mut v).await["channel"], "c");
        viewers.push(v);
    }
    let mut poster = open(format!("/v1/rigs/{id}/stream?channel=c")).await;
    next_json(&mut poster).await;
    let metrics = {
        let addr = addr.clone();
        tokio::task::spawn_blocking(move || {
            common::hostile::request(&addr, "GET", "/metrics", &[], b"")
        })
        .await
        .unwrap()
        .text()
    };
    assert!(
        metrics.contains("skinwire_viewers 4") && metrics.contains("skinwire_streams_open 1"),
        "{metrics}"
    );
    common::hostile::reset_peak(&server);
    let (rss_before, peak_before) = common::hostile::rss(&server);
    // The upload's import peaked higher; a peak that did not reset would
    // count it here.
    assert!(
        peak_before < rss_before + (8 << 20),
        "the peak did not reset (/proc/PID/clear_refs): {peak_before} against {rss_before} resident"
    );
    let frames = 150u32;
    // The viewers read concurrently with the poster.
    let readers: Vec<_> = viewers
        .into_iter()
        .map(|mut v| {
            tokio::spawn(async move {
                let mut seqs = Vec::new();
                loop {
                    let f = next_frame(&mut v).await;
                    seqs.push(f.seq);
                    if f.seq == frames - 1 {
                        return seqs;
                    }
                }
            })
        })
        .collect();
    let start = Instant::now();
    for seq in 0..frames {
        send(&mut poster, json!({"seq": seq, "pose": {"joints": {"3": {"delta_rotation": Quat::from_rotation_z(seq as f32 * 0.01).to_array()}}}})).await;
        let f = next_frame(&mut poster).await;
        assert_eq!(f.seq, seq);
    }
    let posting = start.elapsed();
    let (_, rss_peak) = common::hostile::rss(&server);
    for r in readers {
        let seqs = tokio::time::timeout(Duration::from_secs(20), r)
            .await
            .unwrap()
            .unwrap();
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "increasing seqs");
        assert_eq!(
            *seqs.last().unwrap(),
            frames - 1,
            "every viewer sees the newest frame"
        );
    }
    let grew = rss_peak.saturating_sub(rss_before);
    println!(
        "posted {frames} frames of 1.2 MB in {:.2} s with a stuck viewer; the server's peak RSS grew {:.1} MB ({:.1} MB would be every frame)",
        posting.as_secs_f64(),
        grew as f64 / 1e6,
        frames as f64 * 1.2
    );
    assert!(
        grew < 64 << 20,
        "the server's memory grew by {grew} bytes while a viewer was stuck"
    );
    drop(stuck);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_joining_mid_stream_gets_the_current_frame_at_once() {
    let dir = TempDir::new("ws-join");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let mut poster = connect(&server, &format!("/v1/rigs/{id}/stream?channel=live")).await;
    next_json(&mut poster).await;
    send(&mut poster, json!({"seq": 41, "pose": twist(0.5)})).await;
    next_frame(&mut poster).await;
    let mut late = connect(&server, &format!("/v1/rigs/{id}/watch?channel=live")).await;
    next_json(&mut late).await;
    assert_eq!(next_frame(&mut late).await.seq, 41);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_keeps_rigs_byte_identical_and_deforming_identically() {
    let dir = TempDir::new("ws-restart");
    let (id, glb, frame_before) = {
        let server = server_with(&dir, ServiceConfig::default()).await;
        let a = app(server.state.clone());
        let id = upload(&a, "CesiumMan.gltf").await;
        let glb = call(
            &a,
            Request::get(format!("/v1/rigs/{id}/gltf"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .body;
        let f = call(
            &a,
            post_json(
                &format!("/v1/rigs/{id}/deform"),
                json!({"clip": {"index": 0, "time": 0.77}}),
            ),
        )
        .await
        .body;
        server.state.shutdown.cancel();
        server.task.await.unwrap();
        (id, glb, f)
    };
    let server = server_with(&dir, ServiceConfig::default()).await;
    let a = app(server.state.clone());
    let r = call(
        &a,
        Request::get(format!("/v1/rigs/{id}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.json()["vertex_count"], 3273);
    let glb2 = call(
        &a,
        Request::get(format!("/v1/rigs/{id}/gltf"))
            .body(Body::empty())
            .unwrap(),
    )
    .await
    .body;
    assert_eq!(glb, glb2, "GET …/gltf is byte-identical after a restart");
    let f2 = call(
        &a,
        post_json(
            &format!("/v1/rigs/{id}/deform"),
            json!({"clip": {"index": 0, "time": 0.77}}),
        ),
    )
    .await
    .body;
    assert_eq!(frame_before, f2);
    // Over WebSocket too.
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    send(
        &mut ws,
        json!({"seq": 0, "clip": {"index": 0, "time": 0.77}}),
    )
    .await;
    assert_eq!(
        next_frame(&mut ws).await.positions,
        frame::decode(&frame_before).unwrap().positions
    );
}

/// A partial entry (blobs, no metadata: an abandoned upload on a store no
/// one else writes) is never listed. An entry whose metadata is sound but
/// whose source is garbage is registered (start-up reads metadata only, so
/// that it does not grow with the rigs' sizes), answers its first use with
/// 500 `rig-unreadable` while the good rig works, and is never deleted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn partial_entries_are_skipped_and_corrupt_ones_refused() {
    let dir = TempDir::new("ws-corrupt");
    let good = {
        let s = state_in(&dir, ServiceConfig::default()).await;
        upload(&app(s), "SimpleSkin.gltf").await
    };
    // A partial entry (no meta.json) and a corrupt one (garbage source).
    let rigs = dir.0.join("rigs");
    std::fs::create_dir_all(rigs.join("aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa")).unwrap();
    std::fs::write(
        rigs.join("aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa/source"),
        b"glTF",
    )
    .unwrap();
    let bad = rigs.join("bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb");
    std::fs::create_dir_all(&bad).unwrap();
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(rigs.join(&good).join("meta.json")).unwrap())
            .unwrap();
    meta["id"] = json!("bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb");
    std::fs::write(bad.join("meta.json"), meta.to_string()).unwrap();
    std::fs::write(bad.join("source"), b"{\"asset\": 12}").unwrap();
    std::fs::write(bad.join("rig.glb"), b"x").unwrap();
    let s = state_in(&dir, ServiceConfig::default()).await;
    let a = app(s);
    let r = call(&a, Request::get("/v1/rigs").body(Body::empty()).unwrap()).await;
    let mut ids: Vec<_> = r.json()["rigs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["id"].as_str().unwrap().to_owned())
        .collect();
    ids.sort();
    let mut want = vec![good.clone(), "bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb".to_owned()];
    want.sort();
    assert_eq!(
        ids, want,
        "the partial entry is not listed, the corrupt one is"
    );
    let deform = |id: &str| {
        post_json(
            &format!("/v1/rigs/{id}/deform"),
            json!({"pose": {"joints": {}}}),
        )
    };
    let r = call(&a, deform("bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb")).await;
    let p = r.assert_problem(500, "rig-unreadable");
    assert!(
        !p.to_string().contains("asset"),
        "the cause stays in the log: {p}"
    );
    assert_eq!(call(&a, deform(&good)).await.status, 200);
    assert!(
        bad.join("source").exists(),
        "a corrupt entry is never deleted"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_closes_streams_with_1001() {
    let dir = TempDir::new("ws-shutdown");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let mut poster = connect(&server, &format!("/v1/rigs/{id}/stream?channel=x")).await;
    next_json(&mut poster).await;
    let mut viewer = connect(&server, &format!("/v1/rigs/{id}/watch?channel=x")).await;
    next_json(&mut viewer).await;
    let start = Instant::now();
    server.state.shutdown.cancel();
    assert_eq!(close_code(&mut poster).await, CloseCode::Away);
    assert_eq!(close_code(&mut viewer).await, CloseCode::Away);
    tokio::time::timeout(Duration::from_secs(5), server.task)
        .await
        .unwrap()
        .unwrap();
    assert!(start.elapsed() < Duration::from_secs(5));
}

/// A client that sends an upload's headers and then trickles its body gets
/// 408 once the whole-request deadline passes: slow uploads cannot hold a
/// connection and a body buffer forever.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_upload_hits_the_request_deadline() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let dir = TempDir::new("ws-slow");
    let config = ServiceConfig {
        request_timeout: Duration::from_millis(300),
        ..ServiceConfig::default()
    };
    let server = server_with(&dir, config).await;
    let mut s = TcpStream::connect(server.addr).await.unwrap();
    s.write_all(b"POST /v1/rigs HTTP/1.1\r\nHost: localhost\r\nContent-Type: model/gltf-binary\r\nContent-Length: 100000\r\n\r\nglTF")
        .await
        .unwrap();
    let start = Instant::now();
    let mut buf = vec![0u8; 4096];
    let n = tokio::time::timeout(Duration::from_secs(5), s.read(&mut buf))
        .await
        .unwrap()
        .unwrap();
    let text = String::from_utf8_lossy(&buf[..n]);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(
        text.contains("application/problem+json") && text.contains("/problems/request-timeout"),
        "{text}"
    );
    assert!(start.elapsed() < Duration::from_secs(2));
}

/// Issue 10, finding 2: client numbers that overflowed `Duration` and
/// `Instant` arithmetic (a keyframe at 1e20 s, 1e-20 frames/s) panicked the
/// stream task: no close frame, and the open-streams gauge stayed high.
/// Each is now an error message on a stream that stays open.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_numbers_out_of_range_are_errors_on_an_open_stream() {
    let dir = TempDir::new("ws-numbers");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    assert_eq!(server.state.metrics.streams_open.get(), 1);
    for bad in [
        json!({"keyframe": {"time": 1e20, "pose": {}}}),
        json!({"keyframe": {"time": -1e20, "pose": {}}}),
        json!({"keyframe": {"time": 86_401.0, "pose": {}}}),
        json!({"configure": {"fps": 1e-20}}),
        json!({"configure": {"fps": 0.05}}),
        json!({"play": {"clip": 0, "fps": 1e-30}}),
        json!({"configure": {"fps": 30, "delay_ms": 1e300}}),
    ] {
        send(&mut ws, bad.clone()).await;
        let e = next_json(&mut ws).await;
        assert_eq!(e["type"], "error", "{bad}: {e}");
        assert_eq!(e["problem"]["status"], 400, "{bad}: {e}");
        println!("{bad} → {}", e["problem"]["detail"]);
    }
    // The edges of the ranges are accepted, and the stream still answers.
    send(&mut ws, json!({"keyframe": {"time": 86_400.0, "pose": {}}})).await;
    send(&mut ws, json!({"seq": 5, "pose": twist(0.2)})).await;
    assert_eq!(next_frame(&mut ws).await.seq, 5);
    ws.close(None).await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    while server.state.metrics.streams_open.get() != 0 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(server.state.metrics.streams_open.get(), 0);
}

/// Issue 10, finding 3: every distinct `?channel=` lived, with its last
/// frame, until its rig was deleted. A channel is now freed when its last
/// poster and viewer leave, and channels per rig and in all are capped.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn channels_are_freed_when_empty_and_capped() {
    let dir = TempDir::new("ws-channels");
    let store = skinwire::store::FsStore::open(&dir.0).unwrap();
    let state = skinwire::service::AppState::new(
        ServiceConfig::default(),
        std::sync::Arc::new(store),
        std::sync::Arc::new(skinwire::streams::InProcess::with_limits(
            skinwire::streams::ChannelLimits {
                per_rig: 3,
                total: 5,
            },
        )),
    );
    state.load().await;
    let server = spawn_server(state).await;
    let fanout = server.state.fanout.clone();
    let id = upload_to(&server, "RiggedSimple.glb").await;
    let settle = |want: usize| {
        let fanout = fanout.clone();
        async move {
            let deadline = Instant::now() + Duration::from_secs(5);
            while fanout.channel_count() != want && Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            fanout.channel_count()
        }
    };
    // 20 channels posted to one after another: each is gone once its poster is.
    for i in 0..20 {
        let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream?channel=c{i}")).await;
        next_json(&mut ws).await;
        send(&mut ws, json!({"seq": 1, "pose": twist(0.1)})).await;
        next_frame(&mut ws).await;
        assert_eq!(fanout.channel_count(), 1);
        ws.close(None).await.unwrap();
        assert_eq!(settle(0).await, 0, "channel c{i} outlived its poster");
    }
    // A viewer does not open a channel: after its poster left the channel
    // is closed, and the viewer waits for the next poster, whose frames it
    // gets.
    let mut poster = connect(&server, &format!("/v1/rigs/{id}/stream?channel=kept")).await;
    next_json(&mut poster).await;
    let mut viewer = connect(&server, &format!("/v1/rigs/{id}/watch?channel=kept")).await;
    next_json(&mut viewer).await;
    poster.close(None).await.unwrap();
    assert_eq!(settle(0).await, 0, "a viewer alone keeps no channel open");
    let mut poster = connect(&server, &format!("/v1/rigs/{id}/stream?channel=kept")).await;
    next_json(&mut poster).await;
    send(&mut poster, json!({"seq": 5, "pose": twist(0.2)})).await;
    next_frame(&mut poster).await;
    let seen = next_frame(&mut viewer).await;
    assert_eq!(
        seen.seq, 5,
        "the waiting viewer gets the new poster's frame"
    );
    poster.close(None).await.unwrap();
    viewer.close(None).await.unwrap();
    assert_eq!(settle(0).await, 0);
    // Viewers on made-up names open nothing (issue 24, finding 10), so
    // they cannot take a poster's place: three posted channels on one rig
    // are its limit, and a fourth poster is refused with 503.
    let mut open = Vec::new();
    for name in ["v1", "v2", "v3", "v4"] {
        let mut ws = connect(&server, &format!("/v1/rigs/{id}/watch?channel={name}")).await;
        next_json(&mut ws).await;
        open.push(ws);
    }
    for name in ["a", "b", "c"] {
        let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream?channel={name}")).await;
        next_json(&mut ws).await;
        open.push(ws);
    }
    let refused = connect_async(format!(
        "ws://{}/v1/rigs/{id}/stream?channel=d",
        server.addr
    ))
    .await;
    match refused {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
            assert_eq!(r.status(), 503);
            assert_eq!(r.headers()["retry-after"], "1");
        }
        other => panic!("expected 503, got {other:?}"),
    }
    // A stream without a channel needs none, joining an open one is fine,
    // and so is watching one.
    let mut plain = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut plain).await;
    let mut again = connect(&server, &format!("/v1/rigs/{id}/stream?channel=a")).await;
    next_json(&mut again).await;
    let mut watcher = connect(&server, &format!("/v1/rigs/{id}/watch?channel=d")).await;
    next_json(&mut watcher).await;
    // The server-wide limit (5) counts every rig's channels.
    let other = upload_to(&server, "SimpleSkin.gltf").await;
    for name in ["x", "y"] {
        let mut ws = connect(&server, &format!("/v1/rigs/{other}/stream?channel={name}")).await;
        next_json(&mut ws).await;
        open.push(ws);
    }
    let refused = connect_async(format!(
        "ws://{}/v1/rigs/{other}/stream?channel=z",
        server.addr
    ))
    .await;
    assert!(
        matches!(&refused, Err(tokio_tungstenite::tungstenite::Error::Http(r)) if r.status() == 503),
        "{refused:?}"
    );
    assert_eq!(fanout.channel_count(), 5);
}

/// Issue 10, finding 12: the stream writer had no send timeout, and a
/// stream whose poster stopped reading blocked on its full queue where
/// shutdown could not reach it, so one stuck poster held shutdown past
/// its grace. Now every stream session ends within a second or two of
/// shutdown, stuck poster or not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_poster_that_never_reads_does_not_hold_up_shutdown() {
    let dir = TempDir::new("ws-stuck");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "CesiumMan.gltf").await;
    let mut stuck = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut stuck).await;
    // 39 KB frames, asked for and never read: far more than the queue and
    // both sockets' buffers hold.
    let asked = tokio::time::timeout(Duration::from_secs(5), async {
        for seq in 0..4000u32 {
            let m = json!({"seq": seq, "clip": {"index": 0, "time": 0.5}});
            if stuck
                .send(Message::Text(m.to_string().into()))
                .await
                .is_err()
            {
                break;
            }
        }
    })
    .await;
    println!(
        "sending stopped: {}",
        if asked.is_err() {
            "server stopped reading"
        } else {
            "all sent"
        }
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    let start = Instant::now();
    server.state.shutdown.cancel();
    server.state.sessions.close();
    tokio::time::timeout(Duration::from_secs(4), server.state.sessions.wait())
        .await
        .expect("the stuck stream's session ended after shutdown");
    println!("sessions ended {:?} after shutdown", start.elapsed());
    assert!(start.elapsed() < Duration::from_secs(3));
}

/// One raw HTTP/1.1 request over TCP; the status code and the headers.
async fn raw_http(
    addr: std::net::SocketAddr,
    method: &str,
    path: &str,
    body: &str,
) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut c = TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    c.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    c.read_to_end(&mut buf).await.unwrap();
    let text = String::from_utf8_lossy(&buf);
    let head = text.split("\r\n\r\n").next().unwrap_or("").to_owned();
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    (status, head)
}

/// Issue 10, finding 7: requests for a hot rig waited for one of its
/// workspaces before the compute gate, so overload queued to the request
/// deadline (408) instead of answering 503. Over real HTTP, at many times
/// what the gate admits, every answer is now 200 or a 503 with
/// Retry-After, and the server answers normally once the load stops.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn overload_over_http_answers_503_not_a_queue() {
    let dir = TempDir::new("ws-overload");
    let config = ServiceConfig {
        max_inflight: 2,
        pool_size: 1,
        ..ServiceConfig::default()
    };
    let server = server_with(&dir, config).await;
    let rig = skinwire::procedural::synthetic_rig(400_000, 64, 4).unwrap();
    let id = upload_bytes(
        &app(server.state.clone()),
        skinwire::rig::export::rig_glb(&rig),
        "model/gltf-binary",
    )
    .await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let path = format!("/v1/rigs/{id}/deform");
    let body = json!({"clip": {"index": 0, "time": 0.5}}).to_string();
    let start = Instant::now();
    let tasks: Vec<_> = (0..64)
        .map(|_| {
            let (path, body, addr) = (path.clone(), body.clone(), server.addr);
            tokio::spawn(async move { raw_http(addr, "POST", &path, &body).await })
        })
        .collect();
    let mut counts = std::collections::BTreeMap::new();
    for t in tasks {
        let (status, head) = t.await.unwrap();
        if status == 503 {
            assert!(
                head.to_ascii_lowercase().contains("retry-after: 1"),
                "{head}"
            );
        }
        *counts.entry(status).or_insert(0) += 1;
    }
    println!(
        "64 concurrent deforms of a 400k-vertex rig in {:?}: {counts:?}",
        start.elapsed()
    );
    assert!(counts.keys().all(|s| *s == 200 || *s == 503), "{counts:?}");
    assert!(
        counts.get(&503).copied().unwrap_or(0) > 0,
        "no request was refused: {counts:?}"
    );
    assert!(counts.get(&200).copied().unwrap_or(0) > 0, "{counts:?}");
    // The load is gone: the next request is served.
    let (status, _) = raw_http(server.addr, "POST", &path, &body).await;
    assert_eq!(status, 200);
}

/// `watch?encoding=mq16` (issue 12): a viewer gets the channel's frames
/// compressed, and each decodes to the `q16` frame a plain viewer of the
/// same channel gets, byte for byte; after its first frame the channel's
/// shared encoder sends it predicted frames; a viewer joining late starts
/// with a key frame. f32 posters' frames are quantised for it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mq16_viewers_decode_the_channels_q16_frames_byte_for_byte() {
    use skinwire::wire::mq16::Mq16Decoder;
    let dir = TempDir::new("ws-mq16");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "CesiumMan.gltf").await;
    let mut plain = connect(&server, &format!("/v1/rigs/{id}/watch?channel=m")).await;
    next_json(&mut plain).await;
    let mut packed = connect(
        &server,
        &format!("/v1/rigs/{id}/watch?channel=m&encoding=mq16"),
    )
    .await;
    next_json(&mut packed).await;
    let mut poster = connect(
        &server,
        &format!("/v1/rigs/{id}/stream?channel=m&encoding=q16"),
    )
    .await;
    next_json(&mut poster).await;
    let mut dec = Mq16Decoder::new();
    let mut late: Option<(Ws, Mq16Decoder)> = None;
    let (mut packed_bytes, mut q16_bytes) = (0usize, 0usize);
    let mut got = Vec::new();
    for seq in 0..24u32 {
        // One frame at a time, so that no viewer skips: each frame's
        // q16 and mq16 forms are compared.
        send(
            &mut poster,
            json!({"seq": seq, "clip": {"index": 0, "time": seq as f32 / 30.0}, "normals": true}),
        )
        .await;
        let q16 = next_bytes(&mut poster).await;
        assert_eq!(
            next_bytes(&mut plain).await,
            q16,
            "frame {seq}: the plain viewer"
        );
        let m = next_bytes(&mut packed).await;
        dec.decode(&m, &mut got)
            .unwrap_or_else(|e| panic!("frame {seq}: {e}"));
        assert!(
            got == q16,
            "frame {seq}: mq16 does not decode to the q16 frame"
        );
        if seq >= 2 {
            packed_bytes += m.len();
            q16_bytes += q16.len();
        }
        if let Some((ws, d)) = &mut late {
            let m = next_bytes(ws).await;
            d.decode(&m, &mut got)
                .unwrap_or_else(|e| panic!("late viewer, frame {seq}: {e}"));
            assert!(got == q16, "late viewer, frame {seq}");
        }
        if seq == 11 {
            let mut ws = connect(
                &server,
                &format!("/v1/rigs/{id}/watch?channel=m&encoding=mq16"),
            )
            .await;
            next_json(&mut ws).await;
            // It gets the current frame (11) at once, as a key frame.
            let m = next_bytes(&mut ws).await;
            let mut d = Mq16Decoder::new();
            d.decode(&m, &mut got).unwrap();
            assert!(got == q16, "late viewer's first frame");
            assert_eq!(m[40], 0, "the late viewer's first frame is a key frame");
            late = Some((ws, d));
        }
    }
    println!(
        "mq16 over the socket: {:.3} of the q16 bytes",
        packed_bytes as f64 / q16_bytes as f64
    );
    assert!(
        packed_bytes * 10 < q16_bytes * 8,
        "predicted frames are not smaller"
    );
    let m = server.state.metrics.render();
    let count = |form: &str| {
        m.lines()
            .find_map(|l| {
                l.strip_prefix(&format!("skinwire_mq16_frames_total{{form=\"{form}\"}} "))
            })
            .map_or(0, |v| v.parse::<u64>().unwrap())
    };
    assert_eq!(count("key"), 2, "one key frame per viewer\n{m}");
    assert!(count("linear") >= 30, "{m}");

    // A poster that streams mq16 itself: its frames decode to the q16
    // frames its channel carries, predicted after the first two.
    let mut plain = connect(&server, &format!("/v1/rigs/{id}/watch?channel=p")).await;
    next_json(&mut plain).await;
    let mut poster = connect(
        &server,
        &format!("/v1/rigs/{id}/stream?channel=p&encoding=mq16"),
    )
    .await;
    next_json(&mut poster).await;
    let mut dec = Mq16Decoder::new();
    for seq in 0..8u32 {
        send(
            &mut poster,
            json!({"seq": seq, "clip": {"index": 0, "time": seq as f32 / 30.0}}),
        )
        .await;
        let m = next_bytes(&mut poster).await;
        dec.decode(&m, &mut got)
            .unwrap_or_else(|e| panic!("poster frame {seq}: {e}"));
        assert_eq!(got, next_bytes(&mut plain).await, "poster frame {seq}");
        assert_eq!(
            m[40],
            seq.min(2) as u8,
            "poster frame {seq}: its prediction"
        );
    }

    // An f32 poster's channel: the mq16 viewer's frames decode to q16
    // frames within half a step of the f32 frames.
    let mut packed = connect(
        &server,
        &format!("/v1/rigs/{id}/watch?channel=f&encoding=mq16"),
    )
    .await;
    next_json(&mut packed).await;
    let mut poster = connect(&server, &format!("/v1/rigs/{id}/stream?channel=f")).await;
    next_json(&mut poster).await;
    let mut dec = Mq16Decoder::new();
    for seq in 0..6u32 {
        send(
            &mut poster,
            json!({"seq": seq, "clip": {"index": 0, "time": seq as f32 / 30.0}}),
        )
        .await;
        let f = frame::decode(&next_bytes(&mut poster).await).unwrap();
        dec.decode(&next_bytes(&mut packed).await, &mut got)
            .unwrap();
        let q = frame::decode(&got).unwrap();
        assert_eq!(q.seq, seq);
        let (_, step) = q16_range(&got);
        let tol = step.iter().fold(0f32, |a, s| a.max(*s)) * 0.5 * 3f32.sqrt() * 1.01;
        let worst = common::max_dist(&q.positions, &f.positions);
        assert!(worst <= tol, "frame {seq}: {worst} over half a step");
    }
}

/// `?bounds=true` (issue 12): f32 frames carry their positions' bounds in
/// a 24-byte trailer with flag bit 4, equal to the bounding box of the
/// frame's positions; without it the frame is exactly today's layout; a
/// q16 stream (whose box is its bounds) or a bad value is 400.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn f32_frames_carry_bounds_when_asked_and_only_then() {
    let dir = TempDir::new("ws-bounds");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "CesiumMan.gltf").await;
    let n = rig("CesiumMan.gltf").mesh.vertex_count();
    for (query, trailer) in [
        ("", false),
        ("?bounds=true", true),
        ("?bounds=false", false),
    ] {
        let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream{query}")).await;
        next_json(&mut ws).await;
        for normals in [false, true] {
            send(
                &mut ws,
                json!({"seq": 1, "clip": {"index": 0, "time": 0.4}, "normals": normals}),
            )
            .await;
            let bytes = next_bytes(&mut ws).await;
            let arrays = n * 12 * if normals { 2 } else { 1 };
            let flags = u32::from_le_bytes(bytes[12..16].try_into().unwrap());
            assert_eq!(
                bytes.len(),
                16 + arrays + if trailer { 24 } else { 0 },
                "{query}"
            );
            assert_eq!(flags & frame::FLAG_BOUNDS != 0, trailer, "{query}");
            let d = frame::decode(&bytes).unwrap();
            match d.bounds {
                Some(b) => assert_eq!(b, bbox(&d.positions), "{query}: the trailer is the bbox"),
                None => assert!(!trailer),
            }
        }
    }
    for path in [
        format!("/v1/rigs/{id}/stream?encoding=q16&bounds=true"),
        format!("/v1/rigs/{id}/stream?bounds=yes"),
    ] {
        refused_with_400(&server, &path).await;
    }
}

/// `?echo=false`: a poster's frames reach its channel's viewer and not its
/// own socket, which still gets text (an error for a bad message); without
/// a channel, or with another value, it is 400.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_poster_without_echo_publishes_to_its_channel_only() {
    let dir = TempDir::new("ws-echo");
    let server = server_with(&dir, ServiceConfig::default()).await;
    let id = upload_to(&server, "CesiumMan.gltf").await;
    let mut viewer = connect(&server, &format!("/v1/rigs/{id}/watch?channel=e")).await;
    next_json(&mut viewer).await;
    let mut poster = connect(
        &server,
        &format!("/v1/rigs/{id}/stream?channel=e&echo=false&encoding=q16"),
    )
    .await;
    next_json(&mut poster).await;
    for seq in 0..5u32 {
        send(
            &mut poster,
            json!({"seq": seq, "clip": {"index": 0, "time": seq as f32 / 30.0}}),
        )
        .await;
        let f = next_bytes(&mut viewer).await;
        assert_eq!(frame::decode(&f).unwrap().seq, seq, "the viewer's frame");
    }
    // A second later, one more frame closes the viewer's first delivery
    // window: its bytes/s over its frames/s is the q16 frame's length.
    tokio::time::sleep(Duration::from_millis(1100)).await;
    send(
        &mut poster,
        json!({"seq": 5, "clip": {"index": 0, "time": 0.2}}),
    )
    .await;
    let len = next_bytes(&mut viewer).await.len();
    let m = server.state.metrics.render();
    let sample = |name: &str| {
        m.lines()
            .find_map(|l| l.strip_prefix(&format!("skinwire_{name}{{encoding=\"q16\"}} ")))
            .map_or(0.0, |v| v.parse::<f64>().unwrap())
    };
    assert!(sample("viewer_frames_per_second_count") >= 1.0, "{m}");
    let fps = sample("viewer_frames_per_second_sum");
    let bps = sample("viewer_bytes_per_second_sum");
    assert!(
        fps > 0.0 && fps <= 6.0,
        "{fps} frames/s over a window of at least 1 s"
    );
    assert!(
        (bps / fps - len as f64).abs() < 1e-6 * len as f64,
        "bytes/s {bps} over frames/s {fps} is not the frame's {len} bytes"
    );
    // The next message the poster gets is the error for this one: none of
    // the frames came before it.
    send(
        &mut poster,
        json!({"seq": 9, "clip": {"index": 7, "time": 0}}),
    )
    .await;
    match next(&mut poster).await {
        Message::Text(t) => assert!(t.contains("\"error\""), "{t}"),
        other => panic!("expected the error text, got {other:?}"),
    }
    for path in [
        format!("/v1/rigs/{id}/stream?echo=false"),
        format!("/v1/rigs/{id}/stream?channel=e&echo=no"),
    ] {
        refused_with_400(&server, &path).await;
    }
}
