//! Raycasts, nearest points and per-joint boxes through the REST API
//! (issue 28), on CesiumMan at clip times: each answer against the core's
//! every-triangle reference run here on the frame `deform` answers for the
//! same pose, and each hit's fields against each other (the point on the
//! ray, on its triangle by its barycentrics, the joint named). Bad queries
//! get their problem, and a job past the budget is refused.

use crate::common;

use common::service::{TempDir, call, post_json, state_in, upload};
use serde_json::{Value, json};
use skinwire::rig::Rig;
use skinwire::service::{ServiceConfig, app};
use skinwire::skin::hits::{HitMode, QueryPoint, Ray, Triangles, nearest_brute, raycast_brute};
use skinwire::wire::frame;

struct Api {
    _dir: TempDir,
    app: axum::Router,
    id: String,
    rig: Rig,
}

async fn api(config: ServiceConfig) -> Api {
    let dir = TempDir::new("hits");
    let app = app(state_in(&dir, config).await);
    let id = upload(&app, "CesiumMan.gltf").await;
    Api {
        _dir: dir,
        app,
        id,
        rig: common::load_fixture("CesiumMan.gltf"),
    }
}

impl Api {
    async fn post(&self, route: &str, body: Value) -> common::service::Reply {
        call(
            &self.app,
            post_json(&format!("/v1/rigs/{}/{route}", self.id), body),
        )
        .await
    }

    async fn ok(&self, route: &str, body: Value) -> Value {
        let r = self.post(route, body).await;
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        assert_eq!(r.content_type(), "application/json");
        r.json()
    }

    /// The frame `deform` answers for `source` (a pose source's fields).
    async fn frame(&self, source: &Value) -> Vec<[f32; 3]> {
        let r = self.post("deform", source.clone()).await;
        assert_eq!(r.status, 200);
        frame::decode(&r.body).unwrap().positions
    }

    /// The rig's triangles in its vertex order, and each one's primitive.
    fn triangles(&self) -> (Triangles, Vec<(usize, usize)>) {
        let (mut corners, mut at) = (Vec::new(), Vec::new());
        for (k, p) in self.rig.primitives.iter().enumerate() {
            for (i, t) in p.indices.chunks_exact(3).enumerate() {
                let b = p.first_vertex as u32;
                corners.push([b + t[0], b + t[1], b + t[2]]);
                at.push((k, i));
            }
        }
        let n = self.rig.mesh.vertex_count();
        (Triangles::new(corners, n).unwrap(), at)
    }
}

fn v3(v: &Value) -> [f64; 3] {
    std::array::from_fn(|k| v[k].as_f64().unwrap())
}

/// Rays from a box around the frame through points near its vertices.
pub(crate) fn rays_at(positions: &[[f32; 3]], n: usize) -> Vec<([f32; 3], [f32; 3])> {
    let (lo, hi) = common::bbox(positions);
    let centre: [f32; 3] = std::array::from_fn(|k| (lo[k] + hi[k]) / 2.0);
    let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f32::max);
    (0..n)
        .map(|i| {
            let target = positions[(i * 7919) % positions.len()];
            let a = i as f32 * 2.399;
            let origin = [
                centre[0] + size * a.cos(),
                centre[1] + size * (0.3 * a).sin(),
                centre[2] + size * a.sin(),
            ];
            let d = std::array::from_fn(|k| target[k] + 1e-3 * (i % 3) as f32 - origin[k]);
            (origin, d)
        })
        .collect()
}

#[tokio::test]
async fn raycasts_at_clip_times_are_the_every_triangle_answer_on_the_deformed_frame() {
    let a = api(ServiceConfig::default()).await;
    let (tris, at) = a.triangles();
    let skel = a.rig.mesh.skeleton();
    let mut hits = 0;
    for (time, method) in [(0.3, "lbs"), (1.1, "dqs"), (1.7, "rigid")] {
        let source = json!({"method": method, "clip": {"index": 0, "time": time}});
        let positions = a.frame(&source).await;
        let rays = rays_at(&positions, 40);
        let mut body = source.clone();
        body["rays"] = rays
            .iter()
            .map(|(o, d)| json!({"origin": o, "direction": d}))
            .collect();
        let answer = a.ok("raycast", body).await;
        let answers = answer["rays"].as_array().unwrap();
        assert_eq!(answers.len(), rays.len());
        for ((o, d), got) in rays.iter().zip(answers) {
            let ray = Ray::new(*o, *d, None).unwrap();
            let mut want = Vec::new();
            raycast_brute(&tris, &positions, &ray, HitMode::Closest, &mut want).unwrap();
            assert_eq!(got["hit"], !want.is_empty(), "{got}");
            let Some(w) = want.first() else { continue };
            hits += 1;
            let h = &got["hits"][0];
            let (k, i) = at[w.triangle as usize];
            let p = &a.rig.primitives[k];
            assert_eq!(
                h["triangle"],
                json!({"node": p.node, "mesh": p.mesh, "primitive": p.index, "index": i,
                    "vertices": tris.corners(w.triangle as usize)})
            );
            assert!(
                (h["distance"].as_f64().unwrap() - w.distance).abs() <= 1e-9 * w.distance.max(1.0)
            );
            // The point is on the ray at that distance, and on its triangle
            // by its barycentrics.
            let point = v3(&h["point"]);
            let on_ray = ray.at(h["distance"].as_f64().unwrap());
            let bary = v3(&h["barycentric"]);
            let corners = tris.corners(w.triangle as usize);
            for k in 0..3 {
                assert!((point[k] - on_ray[k]).abs() < 1e-9);
                let by_bary: f64 = (0..3)
                    .map(|c| bary[c] * positions[corners[c] as usize][k] as f64)
                    .sum();
                assert!(
                    (point[k] - by_bary).abs() < 1e-5,
                    "{point:?} against {by_bary}"
                );
            }
            assert!((bary.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            let n = v3(&h["normal"]);
            assert!((n.iter().map(|c| c * c).sum::<f64>() - 1.0).abs() < 1e-5);
            // The joint named is one of the corners' joints, by its name.
            let j = h["joint"]["index"].as_u64().unwrap() as usize;
            let corner_joints: Vec<usize> = corners
                .iter()
                .flat_map(|&v| a.rig.mesh.influences().vertex(v as usize).map(|(j, _)| j))
                .collect();
            assert!(corner_joints.contains(&j), "joint {j} not at the corners");
            assert_eq!(h["joint"]["name"], skel.name(skel.index(j).unwrap()));
        }
    }
    assert!(hits > 60, "most rays aimed at vertices hit: {hits} of 120");
}

#[tokio::test]
async fn all_hits_come_nearest_first_and_the_limit_counts_what_it_cut() {
    let a = api(ServiceConfig::default()).await;
    let (tris, _) = a.triangles();
    let source = json!({"clip": {"index": 0, "time": 0.9}});
    let positions = a.frame(&source).await;
    let (lo, hi) = common::bbox(&positions);
    // Straight through the body's middle, along its longest horizontal
    // axis: in and out at least once.
    let mid: [f32; 3] = std::array::from_fn(|k| (lo[k] + hi[k]) / 2.0);
    let origin = [lo[0] - 1.0, mid[1], mid[2]];
    let mut body = source.clone();
    body["rays"] = json!([{"origin": origin, "direction": [1.0, 0.0, 0.0]}]);
    body["hits"] = json!("all");
    let got = a.ok("raycast", body.clone()).await;
    let ray = Ray::new(origin, [1.0, 0.0, 0.0], None).unwrap();
    let mut want = Vec::new();
    let found = raycast_brute(&tris, &positions, &ray, HitMode::All(16), &mut want).unwrap();
    let r = &got["rays"][0];
    assert!(found >= 2, "the ray goes in and out: {found}");
    assert_eq!(r["found"], found);
    let distances: Vec<f64> = r["hits"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["distance"].as_f64().unwrap())
        .collect();
    assert_eq!(
        distances,
        want.iter().map(|w| w.distance).collect::<Vec<_>>()
    );
    body["max_hits"] = json!(1);
    let cut = a.ok("raycast", body).await;
    assert_eq!(cut["rays"][0]["found"], found);
    assert_eq!(cut["rays"][0]["hits"].as_array().unwrap().len(), 1);
    assert_eq!(
        cut["rays"][0]["hits"][0]["distance"].as_f64().unwrap(),
        distances[0]
    );
}

#[tokio::test]
async fn nearest_points_and_joint_boxes_match_the_frame() {
    let a = api(ServiceConfig::default()).await;
    let (tris, _) = a.triangles();
    let source = json!({"method": "dqs", "clip": {"index": 0, "time": 0.5}});
    let positions = a.frame(&source).await;
    // Vertices themselves (distance 0), and points pushed off the body.
    let (lo, hi) = common::bbox(&positions);
    let points: Vec<[f32; 3]> = (0..30)
        .map(|i| {
            let v = positions[(i * 104_729) % positions.len()];
            if i % 2 == 0 {
                v
            } else {
                std::array::from_fn(|k| v[k] + (hi[k] - lo[k]) * 0.05 * (k as f32 - 1.0))
            }
        })
        .collect();
    let mut body = source.clone();
    body["points"] = json!(points);
    let got = a.ok("nearest", body).await;
    for (i, (p, h)) in points
        .iter()
        .zip(got["points"].as_array().unwrap())
        .enumerate()
    {
        let want = nearest_brute(
            &tris,
            &positions,
            &QueryPoint::new(*p).unwrap(),
            f64::INFINITY,
        )
        .unwrap()
        .unwrap();
        let d = h["distance"].as_f64().unwrap();
        assert!(
            (d - want.distance).abs() <= 1e-9,
            "point {i}: {d} against {}",
            want.distance
        );
        if i % 2 == 0 {
            assert!(d < 1e-6, "a vertex is on the surface: {d}");
        }
    }
    let mut body = source.clone();
    body["points"] = json!([[hi[0] + 10.0, hi[1], hi[2]]]);
    body["max_distance"] = json!(1.0);
    assert_eq!(a.ok("nearest", body).await["points"], json!([null]));
    // Boxes: the frame's is the vertices', and the joints' cover it.
    let b = a.ok("bounds", source.clone()).await;
    assert_eq!(b["joint_rule"], "dominant");
    let f32s = |v: &Value| -> [f32; 3] { std::array::from_fn(|k| v[k].as_f64().unwrap() as f32) };
    assert_eq!(f32s(&b["bounds"]["min"]), lo);
    assert_eq!(f32s(&b["bounds"]["max"]), hi);
    let joints = b["joints"].as_array().unwrap();
    assert!(joints.len() > 5);
    let mut union = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for j in joints {
        let (mn, mx) = (f32s(&j["min"]), f32s(&j["max"]));
        for k in 0..3 {
            union.0[k] = union.0[k].min(mn[k]);
            union.1[k] = union.1[k].max(mx[k]);
        }
    }
    assert_eq!(union, (lo, hi));
}

#[tokio::test]
async fn bad_queries_are_problems_before_any_work() {
    let a = api(ServiceConfig::default()).await;
    let ray = |o: Value, d: Value| json!({"pose": {"joints": {}}, "rays": [{"origin": o, "direction": d}]});
    let cases: Vec<(&str, Value, u16, &str)> = vec![
        (
            "raycast",
            ray(json!([0, 0, 0]), json!([0, 0, 0])),
            422,
            "invalid-query",
        ),
        (
            "raycast",
            ray(json!([1e39, 0, 0]), json!([0, 1, 0])),
            422,
            "invalid-query",
        ),
        (
            "raycast",
            ray(json!([0, 0, 0]), json!([0, 1e39, 0])),
            422,
            "invalid-query",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": [{"origin": [0, 0, 0], "direction": [0, 1, 0], "max_distance": -1}]}),
            422,
            "invalid-query",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": vec![json!({"origin": [0, 0, 0], "direction": [0, 1, 0]}); 1025]}),
            422,
            "invalid-query",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": [], "hits": "all", "max_hits": 300}),
            422,
            "invalid-query",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": vec![json!({"origin": [0, 0, 0], "direction": [0, 1, 0]}); 100], "hits": "all", "max_hits": 200}),
            422,
            "invalid-query",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": [], "max_hits": 3}),
            400,
            "bad-request",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": [], "method": "nope"}),
            400,
            "bad-request",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": [], "colour": 1}),
            400,
            "bad-request",
        ),
        (
            "raycast",
            json!({"pose": {"joints": {}}, "rays": [{"origin": [0, 0], "direction": [0, 1, 0]}]}),
            400,
            "bad-request",
        ),
        (
            "raycast",
            json!({"rays": [], "clip": {"name": "nope", "time": 0}}),
            422,
            "unknown-clip",
        ),
        ("raycast", json!({"rays": []}), 400, "bad-request"),
        (
            "nearest",
            json!({"pose": {"joints": {}}, "points": [[0, 0, 1e39]]}),
            422,
            "invalid-query",
        ),
        (
            "nearest",
            json!({"pose": {"joints": {}}, "points": [], "max_distance": -0.5}),
            422,
            "invalid-query",
        ),
        (
            "nearest",
            json!({"pose": {"joints": {}}, "points": vec![json!([0, 0, 0]); 1025]}),
            422,
            "invalid-query",
        ),
        (
            "bounds",
            json!({"pose": {"joints": {"nobody": {"rotation": [0, 0, 0, 1]}}}}),
            422,
            "invalid-pose",
        ),
    ];
    for (route, body, status, slug) in cases {
        let r = a.post(route, body.clone()).await;
        let p = r.assert_problem(status, slug);
        assert!(!p["detail"].as_str().unwrap().is_empty(), "{route} {body}");
    }
    let r = call(
        &a.app,
        post_json(
            "/v1/rigs/nope/raycast",
            json!({"pose": {"joints": {}}, "rays": []}),
        ),
    )
    .await;
    r.assert_problem(404, "not-found");
    // An empty list is a valid question with an empty answer.
    assert_eq!(
        a.ok("raycast", json!({"pose": {"joints": {}}, "rays": []}))
            .await,
        json!({"rays": []})
    );
}

#[test]
fn the_surface_holds_no_more_than_the_registry_counts() {
    for name in [
        "CesiumMan.gltf",
        "RiggedFigure.gltf",
        "SimpleSkin.gltf",
        "AnimatedMorphCube.glb",
    ] {
        let rig = common::load_fixture(name);
        let s = skinwire::pipeline::HitSurface::of(&rig).unwrap();
        assert_eq!(s.triangle_count(), rig.triangle_count());
        let bound = skinwire::pipeline::HitSurface::bytes_for(rig.triangle_count())
            + 8 * rig.primitives.len();
        assert!(
            s.heap_bytes() <= bound,
            "{name}: {} > {bound}",
            s.heap_bytes()
        );
    }
}

#[tokio::test]
async fn a_posed_frame_past_f32_has_no_surface_to_ask_about() {
    let a = api(ServiceConfig::default()).await;
    let skel = a.rig.mesh.skeleton();
    let mut joints = serde_json::Map::new();
    for j in skel.joints().take(3) {
        joints.insert(
            skel.name(j).to_owned(),
            json!({"scale": [1e30, 1e30, 1e30]}),
        );
    }
    let pose = json!({"joints": joints});
    for (route, body) in [
        ("bounds", json!({"pose": pose})),
        ("nearest", json!({"pose": pose, "points": [[0, 0, 0]]})),
        (
            "raycast",
            json!({"pose": pose, "rays": [{"origin": [0, 0, 5], "direction": [0, 0, -1]}]}),
        ),
    ] {
        a.post(route, body)
            .await
            .assert_problem(422, "invalid-pose");
    }
}

#[tokio::test]
async fn a_query_past_the_budget_is_refused_by_the_cost_model() {
    // CesiumMan: 4,273 triangles. 512 rays may each meet every one, at 4
    // units a test: about 8.8M units, over a budget of 1M; 8 rays (137k,
    // and the tree's first build, 180k) are not.
    let config = ServiceConfig {
        max_job_cost: 1_000_000,
        ..ServiceConfig::default()
    };
    let a = api(config).await;
    let rays = |n: usize| json!({"pose": {"joints": {}}, "rays": vec![json!({"origin": [0, 0, 5], "direction": [0, 0, -1]}); n]});
    a.post("raycast", rays(512))
        .await
        .assert_problem(422, "cost-exceeded");
    a.ok("raycast", rays(8)).await;
}

#[tokio::test]
async fn the_cli_answers_what_rest_answers_and_refuses_in_one_line() {
    let a = api(ServiceConfig::default()).await;
    let source = json!({"method": "dqs", "clip": {"index": 0, "time": 1.25}});
    let positions = a.frame(&source).await;
    let rays: Vec<Value> = rays_at(&positions, 12)
        .iter()
        .map(|(o, d)| json!({"origin": o, "direction": d}))
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("rays.json");
    std::fs::write(&file, Value::from(rays.clone()).to_string()).unwrap();
    let fixture = format!(
        "{}/tests/fixtures/CesiumMan.gltf",
        env!("CARGO_MANIFEST_DIR")
    );
    let run = |rays: &std::path::Path, extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_skinwire"))
            .args([
                "raycast",
                "--rig",
                &fixture,
                "--animation",
                "0",
                "--time",
                "1.25",
            ])
            .args(["--method", "dqs", "--rays"])
            .arg(rays)
            .args(extra)
            .output()
            .unwrap()
    };
    for (extra, hits) in [
        (&[][..], json!("closest")),
        (&["--hits", "all", "--max-hits", "3"][..], json!("all")),
    ] {
        let out = run(&file, extra);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let cli: Value = serde_json::from_slice(&out.stdout).unwrap();
        let mut body = source.clone();
        body["rays"] = Value::from(rays.clone());
        body["hits"] = hits;
        if extra.len() > 2 {
            body["max_hits"] = json!(3);
        }
        assert_eq!(cli, a.ok("raycast", body).await, "{extra:?}");
    }
    std::fs::write(&file, r#"[{"origin": [0, 0, 0], "direction": [0, 0, 0]}]"#).unwrap();
    let out = run(&file, &[]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("rays[0]: direction"), "{err}");
}
