//! Surface queries on a pose stream (issue 28): a `{"raycast": …}` message
//! is cast at the stream's latest frame and answers what `POST …/raycast`
//! answers for that frame's pose and method (which `api_hits` checks
//! against every triangle), and `?joint_bounds=true` sends each frame's
//! joint boxes before it: the boxes of the positions the frame carries,
//! computed here from the decoded frame and the rig's weights.

use crate::api_hits::rays_at;
use crate::common;

use common::service::*;
use common::ws::*;
use serde_json::{Value, json};
use skinwire::rig::Rig;
use skinwire::service::{ServiceConfig, app};

async fn rest(server: &Server, id: &str, route: &str, body: Value) -> Value {
    let r = call(
        &app(server.state.clone()),
        post_json(&format!("/v1/rigs/{id}/{route}"), body),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    r.json()
}

fn rays_json(positions: &[[f32; 3]], n: usize) -> Value {
    rays_at(positions, n)
        .iter()
        .map(|(o, d)| json!({"origin": o, "direction": d}))
        .collect()
}

/// An error message's problem, checked to be one.
async fn problem(ws: &mut Ws) -> Value {
    let m = next_json(ws).await;
    assert_eq!(m["type"], "error", "{m}");
    m["problem"].clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_raycast_message_meets_the_latest_frame_as_rest_does_for_its_pose() {
    let dir = TempDir::new("ws-raycast");
    let server = spawn_server(state_in(&dir, ServiceConfig::default()).await).await;
    let id = upload(&app(server.state.clone()), "CesiumMan.gltf").await;
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;

    // Before any frame there is nothing to cast at.
    let rest_pos = common::load_fixture("CesiumMan.gltf");
    let rays = rays_json(rest_pos.mesh.positions(), 24);
    send(&mut ws, json!({"raycast": {"rays": rays}})).await;
    let p = problem(&mut ws).await;
    assert_eq!(
        (p["status"].clone(), p["type"].clone()),
        (json!(409), json!("/problems/no-frame"))
    );

    let mut hits = 0;
    for (seq, time, method) in [(7, 0.4, "dqs"), (8, 1.3, "lbs")] {
        let clip = json!({"index": 0, "time": time});
        send(&mut ws, json!({"seq": seq, "method": method, "clip": clip})).await;
        let f = next_frame(&mut ws).await;
        assert_eq!(f.seq, seq);
        let rays = rays_json(&f.positions, 24);
        let ask = json!({"id": 40 + seq, "rays": rays, "hits": "all", "max_hits": 3});
        send(&mut ws, json!({ "raycast": ask })).await;
        let got = next_json(&mut ws).await;
        assert_eq!(got["type"], "raycast", "{got}");
        assert_eq!(
            (got["id"].clone(), got["seq"].clone()),
            (json!(40 + seq), json!(seq))
        );
        assert_eq!(got["method"], method);
        let body =
            json!({"method": method, "clip": clip, "rays": rays, "hits": "all", "max_hits": 3});
        let want = rest(&server, &id, "raycast", body).await;
        assert_eq!(got["rays"], want["rays"], "at {time} s by {method}");
        hits += want["rays"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["hit"] == true)
            .count();
    }
    // The rays aim at the frame's own vertices: most hit.
    assert!(hits >= 30, "{hits} of 48 rays hit");

    // Bad rays and a stray seq are errors; the stream stays open.
    let zero = json!([{"origin": [0, 0, 0], "direction": [0, 0, 0]}]);
    send(&mut ws, json!({"raycast": {"rays": zero}})).await;
    let p = problem(&mut ws).await;
    assert_eq!(p["status"], 422, "{p}");
    assert!(p["detail"].as_str().unwrap().contains("rays[0]"), "{p}");
    let one = json!([{"origin": [0, 0, 5], "direction": [0, 0, -1]}]);
    send(&mut ws, json!({"seq": 3, "raycast": {"rays": one}})).await;
    assert_eq!(problem(&mut ws).await["status"], 400);
    let many: Vec<Value> = (0..1025).map(|_| one[0].clone()).collect();
    send(&mut ws, json!({"raycast": {"rays": many}})).await;
    assert_eq!(problem(&mut ws).await["status"], 422);
    send(&mut ws, json!({"raycast": {"rays": one, "id": 9}})).await;
    let got = next_json(&mut ws).await;
    assert_eq!(
        (got["type"].clone(), got["id"].clone(), got["seq"].clone()),
        (json!("raycast"), json!(9), json!(8))
    );
}

/// Each vertex's box by the joint with its largest weight (the lower
/// joint on a tie), from the weights themselves.
fn boxes_by_weight(rig: &Rig, positions: &[[f32; 3]]) -> Vec<Option<([f32; 3], [f32; 3])>> {
    let inf = rig.mesh.influences();
    let mut boxes: Vec<Option<([f32; 3], [f32; 3])>> = vec![None; rig.mesh.skeleton().len()];
    for (v, p) in positions.iter().enumerate() {
        let mut best = (0usize, f32::NEG_INFINITY);
        for (j, w) in inf.vertex(v) {
            if w > best.1 || (w == best.1 && j < best.0) {
                best = (j, w);
            }
        }
        let b = boxes[best.0].get_or_insert((*p, *p));
        for (k, c) in p.iter().enumerate() {
            b.0[k] = b.0[k].min(*c);
            b.1[k] = b.1[k].max(*c);
        }
    }
    boxes
}

/// A box as answered, as the f32s it was written from.
fn box_of(b: &Value) -> ([f32; 3], [f32; 3]) {
    let v3 = |v: &Value| std::array::from_fn(|k| v[k].as_f64().unwrap() as f32);
    (v3(&b["min"]), v3(&b["max"]))
}

fn joints_of(message: &Value) -> Vec<(usize, [f32; 3], [f32; 3])> {
    let v3 = |v: &Value| std::array::from_fn(|k| v[k].as_f64().unwrap() as f32);
    message["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| {
            (
                j["index"].as_u64().unwrap() as usize,
                v3(&j["min"]),
                v3(&j["max"]),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn joint_bounds_go_before_each_frame_and_bound_what_it_carries() {
    let dir = TempDir::new("ws-joint-bounds");
    let server = spawn_server(state_in(&dir, ServiceConfig::default()).await).await;
    let id = upload(&app(server.state.clone()), "CesiumMan.gltf").await;
    let rig = common::load_fixture("CesiumMan.gltf");
    let skel = rig.mesh.skeleton();
    for encoding in ["f32", "q16"] {
        let path = format!("/v1/rigs/{id}/stream?joint_bounds=true&encoding={encoding}");
        let mut ws = connect(&server, &path).await;
        next_json(&mut ws).await;
        let clip = json!({"index": 0, "time": 0.9});
        send(&mut ws, json!({"seq": 11, "clip": clip})).await;
        let boxes = next_json(&mut ws).await;
        assert_eq!(
            (boxes["type"].clone(), boxes["seq"].clone()),
            (json!("joint_bounds"), json!(11))
        );
        let f = next_frame(&mut ws).await;
        assert_eq!(f.seq, 11);
        let want = boxes_by_weight(&rig, &f.positions);
        let got = joints_of(&boxes);
        let named: Vec<usize> = want
            .iter()
            .enumerate()
            .filter(|(_, b)| b.is_some())
            .map(|(j, _)| j)
            .collect();
        assert_eq!(
            got.iter().map(|g| g.0).collect::<Vec<_>>(),
            named,
            "{encoding}"
        );
        for (j, lo, hi) in &got {
            assert_eq!(Some((*lo, *hi)), want[*j], "{encoding}: joint {j}");
            let name = boxes["joints"]
                .as_array()
                .unwrap()
                .iter()
                .find(|b| b["index"] == *j)
                .unwrap();
            assert_eq!(name["name"], skel.name(skel.index(*j).unwrap()));
        }
        let (lo, hi) = common::bbox(&f.positions);
        assert_eq!(box_of(&boxes["bounds"]), (lo, hi), "{encoding}");
        // The f32 frame's boxes are the bounds answer's for the same pose;
        // q16's are within one quantisation step of them.
        let exact = rest(&server, &id, "bounds", json!({"clip": clip})).await;
        let step = (0..3)
            .map(|k| (hi[k] - lo[k]) / 65535.0)
            .fold(0.0, f32::max);
        let tolerance = if encoding == "f32" { 0.0 } else { step };
        assert_eq!(got.len(), joints_of(&exact).len(), "{encoding}");
        for ((j, lo, hi), (k, elo, ehi)) in got.iter().zip(joints_of(&exact)) {
            assert_eq!(*j, k);
            for a in 0..3 {
                assert!(
                    (lo[a] - elo[a]).abs() <= tolerance && (hi[a] - ehi[a]).abs() <= tolerance,
                    "{encoding}: joint {j}"
                );
            }
        }
        // A playback's frames come with theirs too, in order.
        send(&mut ws, json!({"play": {"clip": 0, "fps": 30}})).await;
        for _ in 0..3 {
            let b = next_json(&mut ws).await;
            assert_eq!(b["type"], "joint_bounds");
            let f = next_frame(&mut ws).await;
            assert_eq!(b["seq"], f.seq);
            let (lo, hi) = common::bbox(&f.positions);
            assert_eq!(box_of(&b["bounds"]), (lo, hi));
        }
    }
    // Without it, a frame comes alone.
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    send(
        &mut ws,
        json!({"seq": 1, "clip": {"index": 0, "time": 0.2}}),
    )
    .await;
    assert_eq!(next_frame(&mut ws).await.seq, 1);
    refused_with_400(&server, &format!("/v1/rigs/{id}/stream?joint_bounds=yes")).await;
}

/// An answer's size is bounded before any work: on a rig whose joints are
/// named with 60 KB each, one ray is answered (its hit names the joint in
/// full), and 1,024 rays, which could answer 370 MB, are 422 through REST
/// and on a stream, where the error carries the raycast's id.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn answers_that_could_pass_16_mib_are_refused_before_any_work() {
    let dir = TempDir::new("ws-raycast-size");
    let server = spawn_server(state_in(&dir, ServiceConfig::default()).await).await;
    let mut gltf: Value = serde_json::from_slice(&fixture("RiggedSimple.gltf")).unwrap();
    let long = "j".repeat(60_000);
    // Every skin joint named so.
    for j in gltf["skins"][0]["joints"].as_array().unwrap().clone() {
        let k = j.as_u64().unwrap() as usize;
        gltf["nodes"][k]["name"] = json!(format!("{long}{k}"));
    }
    let bytes = serde_json::to_vec(&gltf).unwrap();
    let up = upload_bytes(&app(server.state.clone()), bytes, "model/gltf+json").await;
    let id = up["id"].as_str().unwrap().to_owned();
    let rig =
        skinwire::rig::import(&serde_json::to_vec(&gltf).unwrap(), &Default::default()).unwrap();
    let (lo, hi) = common::bbox(rig.mesh.positions());
    let c: Vec<f32> = (0..3).map(|k| (lo[k] + hi[k]) / 2.0).collect();
    let ray = json!({"origin": [c[0], c[1], hi[2] + 10.0], "direction": [0, 0, -1]});
    let one = rest(
        &server,
        &id,
        "raycast",
        json!({"pose": {"joints": {}}, "rays": [ray]}),
    )
    .await;
    let named = one["rays"][0]["hits"][0]["joint"]["name"]
        .as_str()
        .unwrap_or("")
        .len();
    let joint_names: Vec<usize> = rig
        .mesh
        .skeleton()
        .joints()
        .map(|j| rig.mesh.skeleton().name(j).len())
        .collect();
    assert!(joint_names.iter().any(|&n| n >= 60_000), "{joint_names:?}");
    assert_eq!(one["rays"][0]["hit"], true, "{}", one["rays"][0]);
    assert!(joint_names.contains(&named), "{named}");
    let many: Vec<Value> = (0..1024).map(|_| ray.clone()).collect();
    let r = call(
        &app(server.state.clone()),
        post_json(
            &format!("/v1/rigs/{id}/raycast"),
            json!({"pose": {"joints": {}}, "rays": many}),
        ),
    )
    .await;
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    let p = r.json();
    assert_eq!(p["type"], "/problems/invalid-query");
    assert!(p["detail"].as_str().unwrap().contains("16777216"), "{p}");
    let mut ws = connect(&server, &format!("/v1/rigs/{id}/stream")).await;
    next_json(&mut ws).await;
    send(&mut ws, json!({"seq": 1, "pose": {"joints": {}}})).await;
    next_frame(&mut ws).await;
    send(&mut ws, json!({"raycast": {"id": 77, "rays": many}})).await;
    let m = next_json(&mut ws).await;
    assert_eq!(
        (m["type"].clone(), m["id"].clone()),
        (json!("error"), json!(77)),
        "{m}"
    );
    assert_eq!(m["problem"]["status"], 422);
    send(&mut ws, json!({"raycast": {"id": 78, "rays": [ray]}})).await;
    let m = next_json(&mut ws).await;
    assert_eq!(
        (m["type"].clone(), m["id"].clone()),
        (json!("raycast"), json!(78)),
        "{m}"
    );
}
