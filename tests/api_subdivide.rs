//! `POST /v1/rigs/{id}/subdivide` and `POST /v1/rigs/{id}/analyze`
//! (issue 9), in process through `app(state)`: a derived rig is a new rig
//! whose GLB imports again and deforms as the core says, it survives a
//! restart, the original is unchanged, and bad input is problem+json.

use crate::common;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::service::*;
use serde_json::json;
use skinwire::procedural::{paper_arm, paper_arm_spec};
use skinwire::rig::{ImportLimits, export, import};
use skinwire::service::{ServiceConfig, app};
use skinwire::skin::{Frame, JointCache, Method, deform};
use skinwire::wire::frame;
use skinwire::wire::pose::PoseJson;

fn arm_glb() -> Vec<u8> {
    export::rig_glb(&paper_arm(paper_arm_spec()).unwrap())
}

async fn get(app: &axum::Router, uri: &str) -> Reply {
    call(app, Request::get(uri).body(Body::empty()).unwrap()).await
}

async fn put_config(app: &axum::Router, id: &str, config: serde_json::Value) {
    let mut put = post_json(&format!("/v1/rigs/{id}/bones-blending"), config);
    *put.method_mut() = axum::http::Method::PUT;
    let r = call(app, put).await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
}

#[tokio::test]
async fn subdivide_makes_a_new_rig_that_deforms_and_survives_a_restart() {
    let dir = TempDir::new("subdivide");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload_bytes(&app, arm_glb(), "model/gltf-binary").await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/subdivide"),
            json!({"joints": ["elbow"], "scheme": "1:4", "levels": 1}),
        ),
    )
    .await;
    assert_eq!(
        r.status,
        StatusCode::CREATED,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    let s = r.json();
    let new = s["id"].as_str().unwrap().to_owned();
    assert_eq!(r.headers["location"], format!("/v1/rigs/{new}"));
    assert_ne!(new, id);
    let d = &s["derived_from"];
    assert_eq!(d["rig"], id);
    assert_eq!(d["joints"], json!(["elbow"]));
    assert_eq!(d["scheme"], "1:4");
    assert_eq!(d["levels"], 1);
    assert_eq!(d["connected_by"], "dominant");
    // Without a configuration, the elbow dominates rings 5–8 (x > 4) and
    // the far cap: 3 bands × 24 + 12 = 84 connected triangles. 1:4 adds 3
    // per triangle, and 12 triangles of the band 4–5 with an edge on ring 5
    // are split in two: 216 + 252 + 12.
    assert_eq!(d["triangles_before"], 216);
    assert_eq!(d["triangles_after"], 216 + 84 * 3 + 12);
    assert_eq!(s["triangle_count"], d["triangles_after"]);
    // The original is kept as it was.
    let orig = get(&app, &format!("/v1/rigs/{id}")).await.json();
    assert_eq!(orig["triangle_count"], 216);
    assert!(orig.get("derived_from").is_none());
    // The derived GLB imports again, and the service deforms it as the core does.
    let glb = get(&app, &format!("/v1/rigs/{new}/gltf")).await;
    assert_eq!(glb.content_type(), "model/gltf-binary");
    let rig = import(&glb.body, &ImportLimits::default()).unwrap();
    assert_eq!(rig.triangle_count(), 480);
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let pose = json!({"joints": {"elbow": {"delta_rotation": [h, 0.0, 0.0, h]}}});
    let r = call(
        &app,
        post_json(&format!("/v1/rigs/{new}/deform"), json!({"pose": pose})),
    )
    .await;
    let got = frame::decode(&r.body).unwrap();
    let p: PoseJson = serde_json::from_value(pose).unwrap();
    let pose = p.to_pose(rig.mesh.skeleton()).unwrap();
    let mut want = Frame::new(rig.mesh.vertex_count(), false);
    deform(
        &rig.mesh,
        &pose,
        Method::Lbs,
        &mut JointCache::new(rig.mesh.skeleton()),
        &mut want,
    )
    .unwrap();
    assert_eq!(got.positions, want.positions());
    // A restart reads the derived rig back, with its derivation.
    drop(app);
    let again = skinwire::service::app(state_in(&dir, ServiceConfig::default()).await);
    let s2 = get(&again, &format!("/v1/rigs/{new}")).await.json();
    assert_eq!(s2["derived_from"], s["derived_from"]);
    assert_eq!(s2["triangle_count"], 480);
    let list = get(&again, "/v1/rigs").await.json();
    assert_eq!(list["rigs"].as_array().unwrap().len(), 2);
}

#[tokio::test]
async fn adaptive_subdivision_follows_the_configuration_and_converges() {
    let dir = TempDir::new("adaptive");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload_bytes(&app, arm_glb(), "model/gltf-binary").await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    put_config(
        &app,
        &id,
        json!({"binding": "weights", "joints": [{"joint": "elbow", "t_curve": "smoothstep"}]}),
    )
    .await;
    let (s, c) = (0.8f32.sin(), 0.8f32.cos());
    let body = json!({"joints": ["elbow"], "adaptive": {
        "max_curvature_deg": 12,
        "pose": {"joints": {"elbow": {"delta_rotation": [0.0, 0.0, s, c]}}},
    }});
    let r = call(&app, post_json(&format!("/v1/rigs/{id}/subdivide"), body)).await;
    assert_eq!(
        r.status,
        StatusCode::CREATED,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    let d = &r.json()["derived_from"];
    println!("{d}");
    assert_eq!(d["mode"], "adaptive");
    assert_eq!(d["stop"], "converged");
    assert_eq!(d["connected_by"], "bones_blending");
    assert!(d["levels"].as_u64().unwrap() >= 1);
    assert!(d["final_curvature_deg"].as_f64().unwrap() <= 12.0);
    assert!(d["per_level"][0]["max_curvature_deg"].as_f64().unwrap() > 12.0);
    // The derived rig keeps the source's configuration.
    let new = r.json()["id"].as_str().unwrap().to_owned();
    let cfg = get(&app, &format!("/v1/rigs/{new}/bones-blending"))
        .await
        .json();
    assert_eq!(cfg["joints"][0]["t_curve"], "smoothstep");
}

#[tokio::test]
async fn bad_subdivisions_are_problems_and_change_nothing() {
    let dir = TempDir::new("subdivide-bad");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload_bytes(&app, arm_glb(), "model/gltf-binary").await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let uri = format!("/v1/rigs/{id}/subdivide");
    let cases = [
        (json!({"joints": ["knee"]}), 422, "unknown-joint"),
        (json!({"joints": [7]}), 422, "unknown-joint"),
        (
            json!({"joints": ["elbow"], "levels": 0}),
            422,
            "invalid-subdivision",
        ),
        (
            json!({"joints": ["elbow"], "levels": 5}),
            422,
            "invalid-subdivision",
        ),
        (
            json!({"joints": ["elbow"], "scheme": "1:5"}),
            422,
            "invalid-subdivision",
        ),
        (json!({"joints": []}), 422, "invalid-joints"),
        (json!({"joints": ["elbow", "elbow"]}), 422, "invalid-joints"),
        (
            json!({"joints": ["elbow"], "max_triangles": 220}),
            422,
            "budget-exceeded",
        ),
        (
            json!({"joints": ["elbow"], "max_triangles": 100}),
            422,
            "budget-exceeded",
        ),
        (
            json!({"joints": ["elbow"], "max_triangles": 1u64 << 40}),
            422,
            "budget-exceeded",
        ),
        (
            json!({"joints": ["elbow"], "levels": 1, "adaptive": {"max_curvature_deg": 5, "pose": {}}}),
            400,
            "bad-request",
        ),
        (
            json!({"joints": ["elbow"], "adaptive": {"max_curvature_deg": 0, "pose": {}}}),
            422,
            "invalid-subdivision",
        ),
        (
            json!({"joints": ["elbow"], "adaptive": {"max_curvature_deg": 5}}),
            400,
            "bad-request",
        ),
        (
            json!({"joints": ["elbow"], "adaptive": {"max_curvature_deg": 5, "pose": {"joints": {"elbow": {"rotation": [0, 0, 0, 0]}}}}}),
            422,
            "invalid-pose",
        ),
        (
            json!({"joints": ["elbow"], "colour": "red"}),
            400,
            "bad-request",
        ),
        (json!({"joints": ["wrist"]}), 422, "invalid-subdivision"),
        // The intermediate meshes have no centers of rotation.
        (
            json!({"joints": ["elbow"], "adaptive": {"max_curvature_deg": 5, "pose": {}, "method": "cor"}}),
            422,
            "invalid-subdivision",
        ),
    ];
    for (body, status, slug) in cases {
        let r = call(&app, post_json(&uri, body.clone())).await;
        println!("{body} → {} {}", r.status, String::from_utf8_lossy(&r.body));
        r.assert_problem(status, slug);
    }
    // NaN is not JSON, and a rotation past f32's range is no quaternion.
    for raw in [
        r#"{"joints": ["elbow"], "adaptive": {"max_curvature_deg": 5, "pose": {"joints": {"elbow": {"rotation": [NaN, 0, 0, 1]}}}}}"#,
    ] {
        let r = call(
            &app,
            Request::post(&uri)
                .header("content-type", "application/json")
                .body(Body::from(raw))
                .unwrap(),
        )
        .await;
        r.assert_problem(400, "bad-request");
    }
    let r = call(
        &app,
        post_json(
            &uri,
            json!({"joints": ["elbow"], "adaptive": {"max_curvature_deg": 5, "pose": {"joints": {"elbow": {"rotation": [1e39, 0, 0, 1]}}}}}),
        ),
    )
    .await;
    assert!(r.status.is_client_error(), "{}", r.status);
    // Nothing was created and the original is as uploaded.
    let list = get(&app, "/v1/rigs").await.json();
    assert_eq!(list["rigs"].as_array().unwrap().len(), 1);
    assert_eq!(list["rigs"][0]["triangle_count"], 216);
    get(&app, "/v1/rigs/00000000000000000000000000000000/subdivide")
        .await
        .assert_problem(405, "method-not-allowed");
    call(
        &app,
        post_json(
            "/v1/rigs/00000000000000000000000000000000/subdivide",
            json!({"joints": ["elbow"]}),
        ),
    )
    .await
    .assert_problem(404, "not-found");
}

#[tokio::test]
async fn analyze_answers_the_metrics_per_method_and_joint() {
    let dir = TempDir::new("analyze");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload_bytes(&app, arm_glb(), "model/gltf-binary").await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    put_config(
        &app,
        &id,
        json!({"binding": "weights", "joints": [{"joint": "elbow"}]}),
    )
    .await;
    let uri = format!("/v1/rigs/{id}/analyze");
    // The paper's 180° elbow twist.
    let body = json!({"pose": {"joints": {"elbow": {"delta_rotation": [1.0, 0.0, 0.0, 0.0]}}},
                      "joints": ["elbow"]});
    let r = call(&app, post_json(&uri, body)).await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    let a = r.json();
    assert_eq!(a["closed"], true);
    assert_eq!(a["connected_by"], "bones_blending");
    let methods: Vec<&str> = a["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    // `cor` is in the default: the arm has centers of rotation.
    assert_eq!(methods, ["lbs", "bones_blending", "dqs", "cor"]);
    let joint = |m: usize| &a["methods"][m]["joints"][0];
    assert_eq!(joint(0)["joint"], "elbow");
    assert_eq!(joint(0)["vertices"], 36);
    assert_eq!(joint(0)["triangles"], 48);
    assert!(joint(0)["axis_ratio"]["min"].as_f64().unwrap() < 1e-4);
    assert!((joint(1)["axis_ratio"]["min"].as_f64().unwrap() - 1.0).abs() < 1e-4);
    assert!(a["methods"][0]["volume"]["ratio"].as_f64().unwrap() < 0.8);
    // Centers of rotation keep the twisted elbow round (≥ 0.9 of the
    // radius). At a pure twist each ring turns about the axis as with DQS,
    // so the volume is DQS's: this coarse arm's twisted prisms lose 8%.
    let cor_axis = joint(3)["axis_ratio"]["min"].as_f64().unwrap();
    let volume = |m: usize| a["methods"][m]["volume"]["ratio"].as_f64().unwrap();
    println!(
        "cor at the 180° twist: axis ratio {cor_axis:.4}, volume ratio {:.4}",
        volume(3)
    );
    assert!(cor_axis >= 0.9, "cor keeps {cor_axis} of the radius");
    assert!(
        (volume(3) - volume(2)).abs() < 1e-4,
        "cor {} against dqs {}",
        volume(3),
        volume(2)
    );
    assert!((joint(1)["rest_curvature_deg"]["max"].as_f64().unwrap() - 30.0).abs() < 1e-3);
    // A clip time works too, on a fixture without a configuration.
    let cesium = upload(&app, "CesiumMan.gltf").await;
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{cesium}/analyze"),
            json!({"clip": {"index": 0, "time": 0.5}, "methods": ["lbs", "rigid"], "joints": [3, 4]}),
        ),
    )
    .await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    let a = r.json();
    assert_eq!(a["connected_by"], "dominant");
    assert_eq!(a["methods"][1]["joints"][1]["index"], 4);
    // Bad input.
    for (body, status, slug) in [
        (
            json!({"pose": {}, "joints": ["knee"]}),
            422,
            "unknown-joint",
        ),
        (json!({"pose": {}, "joints": []}), 422, "invalid-joints"),
        (
            json!({"pose": {}, "joints": ["elbow"], "methods": []}),
            422,
            "invalid-methods",
        ),
        (
            json!({"pose": {}, "joints": ["elbow"], "methods": ["lbs", "lbs"]}),
            422,
            "invalid-methods",
        ),
        (
            json!({"pose": {}, "joints": ["elbow"], "methods": ["magic"]}),
            400,
            "bad-request",
        ),
        (json!({"joints": ["elbow"]}), 400, "bad-request"),
        (
            json!({"pose": {}, "clip": {"index": 0, "time": 0}, "joints": ["elbow"]}),
            400,
            "bad-request",
        ),
        (
            json!({"clip": {"index": 3, "time": 0}, "joints": ["elbow"]}),
            422,
            "unknown-clip",
        ),
    ] {
        let r = call(&app, post_json(&uri, body.clone())).await;
        println!("{body} → {} {}", r.status, String::from_utf8_lossy(&r.body));
        r.assert_problem(status, slug);
    }
}
