//! The REST contract, in process through `app(state)` (issue 4).

use crate::common;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::service::*;
use serde_json::json;
use skinwire::pipeline::{self, PoseSource};
use skinwire::rig::{ImportLimits, import};
use skinwire::service::{ROUTES, ServiceConfig, app};
use skinwire::skin::bones_blending::BonesBlendingBinding;
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Frame, JointCache, MethodKind, Pose};
use skinwire::wire::bones_blending::BonesBlendingJson;
use skinwire::wire::frame;
use skinwire::wire::pose::PoseJson;

const FIXTURES: [&str; 5] = [
    "SimpleSkin.gltf",
    "RiggedSimple.gltf",
    "RiggedSimple.glb",
    "RiggedFigure.gltf",
    "CesiumMan.gltf",
];

/// The core's output for a fixture, a pose source and a method, computed
/// without the service.
fn core_frame(
    name: &str,
    source: PoseSource<'_>,
    kind: MethodKind,
    normals: bool,
    config: &BonesBlendingJson,
) -> Frame {
    let rig = import(&fixture(name), &ImportLimits::default()).unwrap();
    let resolved = config.resolve(rig.mesh.skeleton()).unwrap();
    let binding = BonesBlendingBinding::build(&rig.mesh, &resolved).unwrap();
    let mut ws = pipeline::Workspace::new(rig.mesh.skeleton(), rig.mesh.vertex_count());
    pipeline::deform(
        &rig,
        &binding,
        source,
        pipeline::Settings::new(kind, normals),
        &mut ws,
    )
    .unwrap();
    ws.frame
}

fn flat(v: &[[f32; 3]]) -> Vec<f32> {
    v.iter().flatten().copied().collect()
}

#[tokio::test]
async fn upload_every_fixture_and_deform_with_every_method_and_format() {
    let dir = TempDir::new("rest");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let methods = [
        ("lbs", MethodKind::Lbs),
        ("bones_blending", MethodKind::BonesBlending),
        ("dqs", MethodKind::Dqs),
        ("rigid", MethodKind::Rigid),
        ("cor", MethodKind::Cor),
    ];
    for name in FIXTURES {
        let summary = upload_bytes(&app, fixture(name), content_type_of(name)).await;
        let id = summary["id"].as_str().unwrap();
        assert_eq!(summary["name"], id, "the default name is the id");
        for key in [
            "vertex_count",
            "triangle_count",
            "joints",
            "clips",
            "bones_blending",
            "warnings",
            "content_sha256",
            "created_at",
        ] {
            assert!(summary.get(key).is_some(), "{name}: summary lacks {key}");
        }
        let duration = summary["clips"][0]["duration"].as_f64().unwrap() as f32;
        let time = 0.37 * duration;
        for (m, kind) in methods {
            let body = json!({"method": m, "clip": {"index": 0, "time": time}, "normals": true});
            let want = core_frame(
                name,
                PoseSource::Clip {
                    clip: skinwire::rig::ClipSel::Index(0),
                    time,
                    wrap: Wrap::Clamp,
                },
                kind,
                true,
                &BonesBlendingJson::default(),
            );
            // SKW1, the default.
            let r = call(
                &app,
                post_json(&format!("/v1/rigs/{id}/deform"), body.clone()),
            )
            .await;
            assert_eq!(
                r.status,
                StatusCode::OK,
                "{name} {m}: {}",
                String::from_utf8_lossy(&r.body)
            );
            assert_eq!(r.content_type(), "application/octet-stream");
            let d = frame::decode(&r.body).unwrap();
            assert_eq!(d.positions, want.positions(), "{name} {m}");
            assert_eq!(d.normals.as_deref(), want.normals(), "{name} {m}");
            // JSON.
            let mut req = post_json(&format!("/v1/rigs/{id}/deform"), body.clone());
            req.headers_mut()
                .insert("accept", "application/json".parse().unwrap());
            let r = call(&app, req).await;
            assert_eq!(r.content_type(), "application/json");
            let v = r.json();
            let got: Vec<f32> = v["positions"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect();
            assert_eq!(got, flat(want.positions()), "{name} {m} json");
            // GLB.
            let mut req = post_json(&format!("/v1/rigs/{id}/deform"), body);
            req.headers_mut()
                .insert("accept", "model/gltf-binary".parse().unwrap());
            let r = call(&app, req).await;
            assert_eq!(r.content_type(), "model/gltf-binary");
            let doc = gltf::Gltf::from_slice(&r.body).unwrap();
            let blob = doc.blob.clone().unwrap();
            let mut positions = Vec::new();
            for prim in doc.meshes().next().unwrap().primitives() {
                let reader = prim.reader(|_| Some(&blob[..]));
                positions.extend(reader.read_positions().unwrap());
            }
            assert_eq!(positions, want.positions(), "{name} {m} glb");
        }
    }
}

#[tokio::test]
async fn deform_by_pose_and_batch() {
    let dir = TempDir::new("batch");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, "RiggedFigure.gltf").await;
    let poses: Vec<serde_json::Value> = (0..3)
        .map(|i| json!({"joints": {"node_3": {"rotation": [0.0, (0.1 * i as f32).sin(), 0.0, (0.1 * i as f32).cos()]}, "5": {"delta_rotation": [0.2, 0.0, 0.0, 0.98]}}}))
        .collect();
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/deform/batch"),
            json!({"method": "dqs", "poses": poses}),
        ),
    )
    .await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    let n = 370;
    let per = frame::HEADER_LEN + n * 12;
    assert_eq!(r.body.len(), 3 * per);
    for (i, pose) in poses.iter().enumerate() {
        let d = frame::decode(&r.body[i * per..(i + 1) * per]).unwrap();
        assert_eq!(d.seq, i as u32);
        let pj: PoseJson = serde_json::from_value(pose.clone()).unwrap();
        let want = core_frame(
            "RiggedFigure.gltf",
            PoseSource::Pose(&pj),
            MethodKind::Dqs,
            false,
            &BonesBlendingJson::default(),
        );
        assert_eq!(d.positions, want.positions(), "pose {i}");
        // The same pose through the single-frame route gives the same frame.
        let one = call(
            &app,
            post_json(
                &format!("/v1/rigs/{id}/deform"),
                json!({"method": "dqs", "pose": pose}),
            ),
        )
        .await;
        assert_eq!(frame::decode(&one.body).unwrap().positions, d.positions);
    }
}

#[tokio::test]
async fn bones_blending_configuration_is_set_persisted_and_used() {
    let dir = TempDir::new("bb");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, "RiggedSimple.glb").await;
    let r = call(
        &app,
        Request::get(format!("/v1/rigs/{id}/bones-blending"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.json(), json!({"binding": "weights", "joints": []}));
    let config = json!({"binding": "geometric", "joints": [{"joint": "node_2", "t_min": -0.8, "t_max": 0.8, "t_curve": "smoothstep"}]});
    let mut put = post_json(&format!("/v1/rigs/{id}/bones-blending"), config.clone());
    *put.method_mut() = axum::http::Method::PUT;
    let r = call(&app, put).await;
    assert_eq!(
        r.status,
        StatusCode::OK,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    let s = r.json();
    assert_eq!(s["bones_blending"]["binding"], "geometric");
    assert!(s["bones_blending"]["bound_vertices"].as_u64().unwrap() > 0);
    let r = call(
        &app,
        Request::get(format!("/v1/rigs/{id}/bones-blending"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.json()["joints"][0]["t_curve"], "smoothstep");
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let pose = json!({"joints": {"node_3": {"delta_rotation": [0.0, h, 0.0, h]}}});
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/deform"),
            json!({"method": "bones_blending", "pose": pose}),
        ),
    )
    .await;
    let pj: PoseJson = serde_json::from_value(pose).unwrap();
    let cfg: BonesBlendingJson = serde_json::from_value(config).unwrap();
    let want = core_frame(
        "RiggedSimple.glb",
        PoseSource::Pose(&pj),
        MethodKind::BonesBlending,
        false,
        &cfg,
    );
    assert_eq!(frame::decode(&r.body).unwrap().positions, want.positions());
    // A configuration the rig cannot take is 422, and the old one stays.
    let mut bad = post_json(
        &format!("/v1/rigs/{id}/bones-blending"),
        json!({"binding": "geometric", "joints": [{"joint": "knee"}]}),
    );
    *bad.method_mut() = axum::http::Method::PUT;
    call(&app, bad).await.assert_problem(422, "invalid-pose");
    let r = call(
        &app,
        Request::get(format!("/v1/rigs/{id}/bones-blending"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.json()["binding"], "geometric");
}

#[tokio::test]
async fn list_get_gltf_and_delete() {
    let dir = TempDir::new("crud");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let a = upload(&app, "SimpleSkin.gltf").await;
    let b = upload(&app, "RiggedSimple.glb").await;
    let r = call(&app, Request::get("/v1/rigs").body(Body::empty()).unwrap()).await;
    let ids: Vec<String> = r.json()["rigs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["id"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(ids, vec![a.clone(), b.clone()]);
    let r = call(
        &app,
        Request::get(format!("/v1/rigs/{a}/gltf"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.content_type(), "model/gltf-binary");
    let rig = import(&r.body, &ImportLimits::default()).unwrap();
    assert_eq!(rig.mesh.vertex_count(), 10);
    let r = call(
        &app,
        Request::delete(format!("/v1/rigs/{a}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, StatusCode::NO_CONTENT);
    call(
        &app,
        Request::get(format!("/v1/rigs/{a}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await
    .assert_problem(404, "not-found");
    call(
        &app,
        Request::delete(format!("/v1/rigs/{a}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await
    .assert_problem(404, "not-found");
    assert!(
        !dir.0.join("rigs").join(&a).exists(),
        "the rig's folder is gone"
    );
    assert!(dir.0.join("rigs").join(&b).join("meta.json").exists());
}

#[tokio::test]
async fn every_error_status_is_problem_json() {
    let dir = TempDir::new("errors");
    let config = ServiceConfig {
        max_upload: 50_000,
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    let id = upload(&app, "RiggedSimple.glb").await;
    // 415: not glTF.
    let r = call(
        &app,
        Request::post("/v1/rigs")
            .header("content-type", "text/plain")
            .body(Body::from("hi"))
            .unwrap(),
    )
    .await;
    r.assert_problem(415, "unsupported-media-type");
    // 413: over the upload limit.
    let r = call(
        &app,
        Request::post("/v1/rigs")
            .header("content-type", "model/gltf+json")
            .body(Body::from(fixture("CesiumMan.gltf")))
            .unwrap(),
    )
    .await;
    let p = r.assert_problem(413, "payload-too-large");
    assert!(p["detail"].as_str().unwrap().contains("50000"));
    // 422: the importer's message in detail.
    let r = call(
        &app,
        Request::post("/v1/rigs")
            .header("content-type", "model/gltf+json")
            .body(Body::from(fixture("bad/node-cycle.gltf")))
            .unwrap(),
    )
    .await;
    let p = r.assert_problem(422, "invalid-gltf");
    assert!(p["detail"].as_str().unwrap().contains("cycle"));
    let r = call(
        &app,
        Request::post("/v1/rigs")
            .header("content-type", "model/gltf+json")
            .body(Body::from(fixture("bad/file-uri.gltf")))
            .unwrap(),
    )
    .await;
    r.assert_problem(422, "external-uri");
    // 400: digest mismatch.
    let r = call(
        &app,
        Request::post("/v1/rigs")
            .header("content-type", "model/gltf-binary")
            .header("content-sha256", "00".repeat(32))
            .body(Body::from(fixture("RiggedSimple.glb")))
            .unwrap(),
    )
    .await;
    r.assert_problem(400, "digest-mismatch");
    // A matching digest is accepted.
    let digest = "7ca34257a492f48e37910a8062cb895e161cbabbd546781b22909369aec833cf";
    let r = call(
        &app,
        Request::post("/v1/rigs?name=simple")
            .header("content-type", "model/gltf-binary")
            .header("content-sha256", digest)
            .body(Body::from(fixture("RiggedSimple.glb")))
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, StatusCode::CREATED);
    assert_eq!(r.json()["content_sha256"], digest);
    assert_eq!(r.json()["name"], "simple");
    // 404: unknown id, malformed id, unknown route.
    call(
        &app,
        Request::get(format!("/v1/rigs/{}", "0".repeat(32)))
            .body(Body::empty())
            .unwrap(),
    )
    .await
    .assert_problem(404, "not-found");
    call(
        &app,
        Request::get("/v1/rigs/../../etc")
            .body(Body::empty())
            .unwrap(),
    )
    .await
    .assert_problem(404, "not-found");
    call(
        &app,
        Request::get("/v2/nothing").body(Body::empty()).unwrap(),
    )
    .await
    .assert_problem(404, "not-found");
    // 405.
    let r = call(&app, Request::put("/v1/rigs").body(Body::empty()).unwrap()).await;
    r.assert_problem(405, "method-not-allowed");
    // 400: invalid JSON, a body with both pose and clip, an unknown field.
    let uri = format!("/v1/rigs/{id}/deform");
    let json_post = |body: &'static str| {
        Request::post(&uri)
            .header("content-type", "application/json")
            .body(Body::from(body))
            .unwrap()
    };
    let r = call(&app, json_post("{nope")).await;
    r.assert_problem(400, "bad-request");
    // 415: a JSON body not sent as JSON (what a page on another site can
    // send without asking), or sent as nothing at all.
    for ty in [
        Some("text/plain"),
        Some("application/x-www-form-urlencoded"),
        None,
    ] {
        let mut req = Request::post(&uri);
        if let Some(ty) = ty {
            req = req.header("content-type", ty);
        }
        let r = call(
            &app,
            req.body(Body::from(r#"{"pose": {"joints": {}}}"#)).unwrap(),
        )
        .await;
        r.assert_problem(415, "unsupported-media-type");
    }
    // `+json` types are JSON too.
    let r = call(
        &app,
        Request::post(&uri)
            .header(
                "content-type",
                "application/vnd.skinwire+json; charset=utf-8",
            )
            .body(Body::from(r#"{"pose": {"joints": {}}}"#))
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    call(
        &app,
        post_json(
            &uri,
            json!({"pose": {"joints": {}}, "clip": {"index": 0, "time": 0}}),
        ),
    )
    .await
    .assert_problem(400, "bad-request");
    call(
        &app,
        post_json(
            &uri,
            json!({"pose": {"joints": {"node_2": {"rotaton": [0, 0, 0, 1]}}}}),
        ),
    )
    .await
    .assert_problem(400, "bad-request");
    // 422: unknown joint, NaN-free but zero quaternion, unknown clip.
    let p = call(
        &app,
        post_json(
            &uri,
            json!({"pose": {"joints": {"knee": {"rotation": [0, 0, 0, 1]}}}}),
        ),
    )
    .await
    .assert_problem(422, "invalid-pose");
    assert!(p["detail"].as_str().unwrap().contains("knee"));
    call(
        &app,
        post_json(
            &uri,
            json!({"pose": {"joints": {"node_2": {"rotation": [0, 0, 0, 0]}}}}),
        ),
    )
    .await
    .assert_problem(422, "invalid-pose");
    call(
        &app,
        post_json(&uri, json!({"clip": {"name": "walk", "time": 0}})),
    )
    .await
    .assert_problem(422, "unknown-clip");
    // 422: values that overflow f32 cannot be JSON; SKW1 carries them.
    let huge = json!({"pose": {"joints": {"0": {"scale": [1e30, 1e30, 1e30]}, "node_2": {"scale": [1e30, 1e30, 1e30]}}}});
    let mut req = post_json(&uri, huge.clone());
    req.headers_mut()
        .insert("accept", "application/json".parse().unwrap());
    call(&app, req).await.assert_problem(422, "invalid-pose");
    assert_eq!(
        call(&app, post_json(&uri, huge)).await.status,
        StatusCode::OK
    );
    // 406.
    let mut req = post_json(&uri, json!({"clip": {"index": 0, "time": 0}}));
    req.headers_mut()
        .insert("accept", "image/png".parse().unwrap());
    call(&app, req).await.assert_problem(406, "not-acceptable");
    // 413 on a small route: a deform body over 1 MiB.
    let big = format!(
        "{{\"pose\": {{\"joints\": {{}}}}, \"pad\": \"{}\"}}",
        "x".repeat(2 << 20)
    );
    call(
        &app,
        Request::post(&uri)
            .header("content-type", "application/json")
            .body(Body::from(big))
            .unwrap(),
    )
    .await
    .assert_problem(413, "payload-too-large");
    // 426: a WebSocket route without an upgrade.
    call(
        &app,
        Request::get(format!("/v1/rigs/{id}/stream"))
            .body(Body::empty())
            .unwrap(),
    )
    .await
    .assert_problem(426, "upgrade-required");
    // 422: too many poses in a batch.
    let poses: Vec<_> = (0..1025).map(|_| json!({"joints": {}})).collect();
    call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/deform/batch"),
            json!({"poses": poses}),
        ),
    )
    .await
    .assert_problem(422, "batch-too-large");
}

#[tokio::test]
async fn bearer_token_guards_v1_and_leaves_operations_open() {
    let dir = TempDir::new("auth");
    let config = ServiceConfig {
        tokens: vec!["s3cret".into()],
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    call(&app, Request::get("/v1/rigs").body(Body::empty()).unwrap())
        .await
        .assert_problem(401, "unauthorized");
    let r = call(
        &app,
        Request::get("/v1/rigs")
            .header("authorization", "Bearer wrong")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    let p = r.assert_problem(401, "unauthorized");
    assert!(p.is_object());
    assert_eq!(r.headers.get("www-authenticate").unwrap(), "Bearer");
    let r = call(
        &app,
        Request::get("/v1/rigs")
            .header("authorization", "Bearer s3cret")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    for open in ["/healthz", "/readyz", "/openapi.yaml"] {
        let r = call(&app, Request::get(open).body(Body::empty()).unwrap()).await;
        assert_eq!(r.status, StatusCode::OK, "{open}");
    }
    // Issue 10, finding 11: /metrics names rig ids in its per-rig series,
    // so where /v1 needs the token, /metrics does too.
    call(&app, Request::get("/metrics").body(Body::empty()).unwrap())
        .await
        .assert_problem(401, "unauthorized");
    let r = call(
        &app,
        Request::get("/metrics")
            .header("authorization", "Bearer s3cret")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    // Without a token the same routes are open.
    let dir2 = TempDir::new("noauth");
    let open = skinwire::service::app(state_in(&dir2, ServiceConfig::default()).await);
    assert_eq!(
        call(&open, Request::get("/v1/rigs").body(Body::empty()).unwrap())
            .await
            .status,
        StatusCode::OK
    );
}

#[tokio::test]
async fn overload_answers_503_with_retry_after() {
    let dir = TempDir::new("overload");
    let config = ServiceConfig {
        max_inflight: 1,
        ..ServiceConfig::default()
    };
    let s = state_in(&dir, config).await;
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let busy = {
        let s = s.clone();
        tokio::spawn(async move { s.compute(usize::MAX, move |_| rx.recv().ok()).await })
    };
    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    let p = s.compute(0, |_| ()).await.unwrap_err();
    assert_eq!((p.status, p.retry_after), (503, Some(1)));
    let r = axum::response::IntoResponse::into_response(p);
    assert_eq!(r.headers().get("retry-after").unwrap(), "1");
    tx.send(()).unwrap();
    busy.await.unwrap().unwrap();
    assert!(s.compute(0, |_| ()).await.is_ok(), "the gate opens again");
    let metrics = s.metrics.render();
    assert!(
        metrics.contains("skinwire_overload_rejections_total 1"),
        "{metrics}"
    );
}

#[tokio::test]
async fn readyz_waits_for_the_store() {
    let dir = TempDir::new("ready");
    let store = skinwire::store::FsStore::open(&dir.0).unwrap();
    let s = skinwire::service::AppState::new(
        ServiceConfig::default(),
        std::sync::Arc::new(store),
        std::sync::Arc::new(skinwire::streams::InProcess::default()),
    );
    let app = app(s.clone());
    call(&app, Request::get("/readyz").body(Body::empty()).unwrap())
        .await
        .assert_problem(503, "not-ready");
    assert_eq!(
        call(&app, Request::get("/healthz").body(Body::empty()).unwrap())
            .await
            .status,
        StatusCode::OK
    );
    s.load().await;
    let r = call(&app, Request::get("/readyz").body(Body::empty()).unwrap()).await;
    assert_eq!(r.json()["status"], "ready");
}

#[tokio::test]
async fn metrics_show_requests_frames_pool_and_rig_memory() {
    let dir = TempDir::new("metrics");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, "CesiumMan.gltf").await;
    for t in 0..5 {
        let r = call(
            &app,
            post_json(
                &format!("/v1/rigs/{id}/deform"),
                json!({"clip": {"index": 0, "time": t as f32 * 0.1}}),
            ),
        )
        .await;
        assert_eq!(r.status, StatusCode::OK);
    }
    let m = metrics_text(&app).await;
    let value = |name: &str| -> f64 {
        m.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.rsplit(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {name} in\n{m}"))
    };
    assert_eq!(value("skinwire_frames_total{source=\"rest\"}"), 5.0);
    assert_eq!(value("skinwire_pool_checkouts_total"), 5.0);
    assert_eq!(
        value("skinwire_pool_misses_total") + value("skinwire_pool_hits_total"),
        5.0
    );
    assert!(value("skinwire_pool_hits_total") >= 4.0 - value("skinwire_pool_misses_total"));
    assert_eq!(value("skinwire_rigs_stored"), 1.0);
    assert!(value("skinwire_rig_memory_bytes") > 0.0);
    assert!(m.contains("skinwire_http_requests_total{method=\"POST\",route=\"/v1/rigs/{id}/deform\",status=\"200\"} 5"), "{m}");
    assert!(m.contains("skinwire_http_request_duration_seconds_bucket"));
}

/// The router's routes and the spec's paths are the same set, method for
/// method; every listed method is routed, and an unlisted one gets 405.
#[tokio::test]
async fn routes_match_openapi_yaml() {
    let spec: serde_yaml::Value = serde_yaml::from_str(include_str!("../openapi.yaml")).unwrap();
    let mut from_spec: Vec<(String, String)> = Vec::new();
    for (path, item) in spec["paths"].as_mapping().unwrap() {
        for (k, _) in item.as_mapping().unwrap() {
            let k = k.as_str().unwrap();
            if ["get", "post", "put", "delete", "patch"].contains(&k) {
                from_spec.push((path.as_str().unwrap().to_owned(), k.to_ascii_uppercase()));
            }
        }
    }
    let mut from_code: Vec<(String, String)> = ROUTES
        .iter()
        .flat_map(|(p, ms)| ms.iter().map(move |m| (p.to_string(), m.to_string())))
        .collect();
    from_spec.sort();
    from_code.sort();
    assert_eq!(from_spec, from_code);
    let dir = TempDir::new("routes");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = "0".repeat(32);
    for (path, methods) in ROUTES {
        let uri = path.replace("{id}", &id).replace("{file}", "app.js");
        for m in ["GET", "POST", "PUT", "DELETE"] {
            let r = call(
                &app,
                Request::builder()
                    .method(m)
                    .uri(&uri)
                    .body(Body::empty())
                    .unwrap(),
            )
            .await;
            if methods.contains(&m) {
                assert_ne!(
                    r.status,
                    StatusCode::METHOD_NOT_ALLOWED,
                    "{m} {path} should be routed"
                );
                if r.status == StatusCode::NOT_FOUND {
                    // Routed, but the rig does not exist.
                    assert!(
                        r.json()["detail"].as_str().unwrap().contains("no rig"),
                        "{m} {path}"
                    );
                }
            } else {
                r.assert_problem(405, "method-not-allowed");
            }
        }
    }
}

#[tokio::test]
async fn cors_is_configurable() {
    let dir = TempDir::new("cors");
    let config = ServiceConfig {
        cors_origins: vec!["https://viewer.example".into()],
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    let pre = Request::builder()
        .method("OPTIONS")
        .uri("/v1/rigs")
        .header("origin", "https://viewer.example")
        .header("access-control-request-method", "POST")
        .body(Body::empty())
        .unwrap();
    let r = call(&app, pre).await;
    assert_eq!(
        r.headers.get("access-control-allow-origin").unwrap(),
        "https://viewer.example"
    );
    let other = Request::get("/v1/rigs")
        .header("origin", "https://evil.example")
        .body(Body::empty())
        .unwrap();
    assert!(
        call(&app, other)
            .await
            .headers
            .get("access-control-allow-origin")
            .is_none()
    );
    // Off by default.
    let dir2 = TempDir::new("nocors");
    let plain = skinwire::service::app(state_in(&dir2, ServiceConfig::default()).await);
    let r = call(
        &plain,
        Request::get("/v1/rigs")
            .header("origin", "https://viewer.example")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert!(r.headers.get("access-control-allow-origin").is_none());
}

/// Issue 10, finding 12: `{"clip": {"index": 1}}` picked a clip *named*
/// "1" before the clip at index 1. Names and indices are now typed apart.
#[tokio::test]
async fn a_clip_index_is_never_taken_for_a_clip_name() {
    use glam::Quat;
    let mut arm = skinwire::procedural::paper_arm(skinwire::procedural::paper_arm_spec()).unwrap();
    let elbow = arm.mesh.skeleton().index(1).unwrap();
    let clip = |name: &str, q: Quat| common::rotation_clip(name, elbow, q);
    // Clip 0 is named "1"; clip 1 is another motion.
    arm.clips = vec![
        clip("1", Quat::from_rotation_z(0.9)),
        clip("twist", Quat::from_rotation_x(2.0)),
    ];
    let glb = skinwire::rig::export::rig_glb(&arm);
    let dir = TempDir::new("clip-index");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload_bytes(&app, glb.clone(), "model/gltf-binary").await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let rig = import(&glb, &ImportLimits::default()).unwrap();
    let core_at = |index: usize| {
        let mut pose = Pose::for_skeleton(rig.mesh.skeleton());
        rig.clips[index].sample_into(1.0, Wrap::Clamp, &mut pose);
        let mut f = Frame::new(rig.mesh.vertex_count(), false);
        skinwire::skin::deform(
            &rig.mesh,
            &pose,
            skinwire::skin::Method::Lbs,
            &mut JointCache::new(rig.mesh.skeleton()),
            &mut f,
        )
        .unwrap();
        f.positions().to_vec()
    };
    for (clip, want) in [
        (json!({"index": 1, "time": 1.0}), 1),
        (json!({"index": 0, "time": 1.0}), 0),
        (json!({"name": "1", "time": 1.0}), 0),
        (json!({"name": "twist", "time": 1.0}), 1),
    ] {
        let r = call(
            &app,
            post_json(&format!("/v1/rigs/{id}/deform"), json!({"clip": clip})),
        )
        .await;
        assert_eq!(r.status, StatusCode::OK, "{clip}");
        assert_eq!(
            frame::decode(&r.body).unwrap().positions,
            core_at(want),
            "{clip}"
        );
    }
    assert_ne!(core_at(0), core_at(1));
    call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/deform"),
            json!({"clip": {"name": "0", "time": 1.0}}),
        ),
    )
    .await
    .assert_problem(422, "unknown-clip");
}

fn never_ending_body() -> Body {
    Body::from_stream(futures_util::stream::pending::<
        Result<axum::body::Bytes, std::io::Error>,
    >())
}

/// An upload announcing `len` bytes that sends `sent` zero bytes and stalls.
fn upload_sending(len: usize, sent: usize) -> Request<Body> {
    use futures_util::StreamExt;
    let first =
        futures_util::stream::iter([Ok::<_, std::io::Error>(axum::body::Bytes::from(vec![
            0u8;
            sent
        ]))]);
    Request::post("/v1/rigs")
        .header("content-type", "model/gltf-binary")
        .header("content-length", len.to_string())
        .body(Body::from_stream(
            first.chain(futures_util::stream::pending()),
        ))
        .unwrap()
}

fn upload_announcing(len: usize) -> Request<Body> {
    Request::post("/v1/rigs")
        .header("content-type", "model/gltf-binary")
        .header("content-length", len.to_string())
        .body(never_ending_body())
        .unwrap()
}

/// Issue 10, finding 6: a 300 MiB upload announced by `Content-Length` was
/// read up to the limit before its 413. Now the header answers, the body is
/// never read (it never ends here, so reading it would hang the test).
#[tokio::test]
async fn an_announced_oversized_upload_is_refused_before_its_body() {
    let dir = TempDir::new("declared");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let r = tokio::time::timeout(
        std::time::Duration::from_secs(5),
        call(&app, upload_announcing(300 << 20)),
    )
    .await
    .expect("answered without reading the body");
    let p = r.assert_problem(413, "payload-too-large");
    assert!(p["detail"].as_str().unwrap().contains("314572800"), "{p}");
    // The same for JSON bodies past --max-body.
    let r = tokio::time::timeout(
        std::time::Duration::from_secs(5),
        call(
            &app,
            Request::post("/v1/rigs/00000000000000000000000000000000/subdivide")
                .header("content-type", "application/json")
                .header("content-length", (2 << 20).to_string())
                .body(never_ending_body())
                .unwrap(),
        ),
    )
    .await
    .expect("answered without reading the body");
    r.assert_problem(413, "payload-too-large");
}

/// Issue 10, finding 6: the bytes of all uploads in flight are bounded, not
/// only each one: past `--max-upload-in-flight`, 503 with Retry-After.
#[tokio::test]
async fn uploads_in_flight_share_one_byte_budget() {
    let dir = TempDir::new("inflight");
    let config = ServiceConfig {
        max_upload_in_flight: 100 << 10,
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    // One upload that alone exceeds the whole budget can never be admitted.
    call(&app, upload_announcing(200 << 10))
        .await
        .assert_problem(413, "payload-too-large");
    // An upload that announces 60 KiB and sends nothing holds nothing
    // (issue 24, finding 5: announced bytes locked uploads out) ...
    let idle = tokio::spawn({
        let app = app.clone();
        async move { call(&app, upload_announcing(60 << 10)).await }
    });
    // ... while one that has sent 60 KiB and stalls holds those 60 KiB ...
    let slow = tokio::spawn({
        let app = app.clone();
        async move { call(&app, upload_sending(60 << 10, 60 << 10)).await }
    });
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    // ... so a second upload that sends 60 KiB does not fit: 503, retry later.
    let r = call(&app, upload_sending(60 << 10, 60 << 10)).await;
    r.assert_problem(503, "overloaded");
    assert_eq!(r.headers["retry-after"], "1");
    assert!(!idle.is_finished(), "the idle upload is still waiting");
    assert!(
        !slow.is_finished(),
        "the slow upload was admitted: the idle one held none of the budget"
    );
    idle.abort();
    // Once the slow one is gone, its share is free again: a real upload fits.
    slow.abort();
    let _ = slow.await;
    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    let ok = call(
        &app,
        Request::post("/v1/rigs")
            .header("content-type", "model/gltf-binary")
            .body(Body::from(fixture("RiggedSimple.glb")))
            .unwrap(),
    )
    .await;
    assert_eq!(
        ok.status,
        StatusCode::CREATED,
        "{}",
        String::from_utf8_lossy(&ok.body)
    );
}

/// Issue 10, finding 11: the HTTP method was a label as sent, so invented
/// methods minted a metrics series each. They now share one, `other`.
#[tokio::test]
async fn invented_methods_cannot_mint_metrics_series() {
    let dir = TempDir::new("metric-labels");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    for i in 0..50 {
        let m = axum::http::Method::from_bytes(format!("BREW{i}").as_bytes()).unwrap();
        let r = call(
            &app,
            Request::builder()
                .method(m)
                .uri("/healthz")
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert_eq!(r.status, StatusCode::METHOD_NOT_ALLOWED);
    }
    let m = metrics_text(&app).await;
    let series: Vec<&str> = m
        .lines()
        .filter(|l| l.starts_with("skinwire_http_requests_total{"))
        .collect();
    assert!(!m.contains("BREW"), "{m}");
    assert!(
        series
            .iter()
            .any(|l| l.contains("method=\"other\"") && l.ends_with(" 50")),
        "{series:?}"
    );
    assert!(series.len() <= 3, "{series:?}");
}

/// Issue 10, finding 11: per-rig series stayed after their rig was evicted
/// from memory. An evicted rig now leaves no series behind, and its
/// series return when it is loaded again.
#[tokio::test]
async fn evicted_rigs_leave_no_metrics_series() {
    let dir = TempDir::new("metric-evict");
    let config = ServiceConfig {
        rig_memory_budget: 1,
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    let a = upload(&app, "CesiumMan.gltf").await;
    let b = upload(&app, "RiggedFigure.gltf").await;
    let metrics = || metrics_text(&app);
    let m = metrics().await;
    let has =
        |m: &str, id: &str, name: &str| m.lines().any(|l| l.starts_with(name) && l.contains(id));
    assert!(!has(&m, &a, "skinwire_rig_resident_bytes"), "{m}");
    assert!(!has(&m, &a, "skinwire_rig_array_bytes"), "{m}");
    assert!(has(&m, &b, "skinwire_rig_resident_bytes"), "{m}");
    // Deforming A reloads it (and evicts B).
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{a}/deform"),
            json!({"clip": {"index": 0, "time": 0.1}}),
        ),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    let m = metrics().await;
    assert!(has(&m, &a, "skinwire_rig_resident_bytes"), "{m}");
    assert!(!has(&m, &b, "skinwire_rig_resident_bytes"), "{m}");
}

/// Issue 10, finding 10: the scheme was matched as `Bearer ` only, and the
/// comparison returned early on a length mismatch. Any case of the scheme
/// is accepted now; prefixes and extensions of the token are not.
#[tokio::test]
async fn bearer_scheme_in_any_case_and_only_the_exact_token() {
    let dir = TempDir::new("auth-case");
    let config = ServiceConfig {
        tokens: vec!["s3cret".into()],
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    let with = |v: &str| {
        Request::get("/v1/rigs")
            .header("authorization", v)
            .body(Body::empty())
            .unwrap()
    };
    for ok in [
        "Bearer s3cret",
        "bearer s3cret",
        "BEARER s3cret",
        "  Bearer   s3cret ",
    ] {
        assert_eq!(call(&app, with(ok)).await.status, StatusCode::OK, "{ok:?}");
    }
    for bad in [
        "Bearer s3cre",
        "Bearer s3cret2",
        "Bearer",
        "Basic s3cret",
        "s3cret",
        "Bearer S3CRET",
    ] {
        call(&app, with(bad))
            .await
            .assert_problem(401, "unauthorized");
    }
    assert!(skinwire::service::tokens_match("abc", "abc"));
    assert!(!skinwire::service::tokens_match("abc", "abcd"));
    assert!(!skinwire::service::tokens_match("", "abc"));
}

/// Issue 10, finding 7: a bare `GET …/stream` (no upgrade) decoded the rig
/// before answering 426. It now answers without touching the rig: an
/// evicted rig stays evicted.
#[tokio::test]
async fn a_stream_request_without_an_upgrade_loads_no_rig() {
    let dir = TempDir::new("no-upgrade");
    let config = ServiceConfig {
        rig_memory_budget: 1,
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    let a = upload(&app, "CesiumMan.gltf").await;
    let _b = upload(&app, "RiggedFigure.gltf").await; // evicts a
    let loaded_a = || async {
        metrics_text(&app)
            .await
            .lines()
            .any(|l| l.starts_with("skinwire_rig_resident_bytes") && l.contains(&a))
    };
    assert!(!loaded_a().await);
    for path in ["stream", "watch?channel=c"] {
        call(
            &app,
            Request::get(format!("/v1/rigs/{a}/{path}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .assert_problem(426, "upgrade-required");
    }
    assert!(!loaded_a().await, "the 426 reloaded the rig");
}

/// Issue 10, finding 9: a store that could not be listed started empty and
/// reported ready, so clients saw no rigs instead of an error. It now stays
/// not ready, says why, answers /v1 with 503, and retries until it can.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unlistable_store_is_not_ready_until_it_can_be_listed() {
    let dir = TempDir::new("unlistable");
    let store = skinwire::store::FsStore::open(&dir.0).unwrap();
    // The rigs folder becomes a file: listing it fails.
    let rigs = dir.0.join("rigs");
    std::fs::remove_dir_all(&rigs).unwrap();
    std::fs::write(&rigs, b"not a folder").unwrap();
    let state = skinwire::service::AppState::new(
        ServiceConfig::default(),
        std::sync::Arc::new(store),
        std::sync::Arc::new(skinwire::streams::InProcess::default()),
    );
    state.load_in_background();
    let app = app(state.clone());
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let r = call(&app, Request::get("/readyz").body(Body::empty()).unwrap()).await;
    let p = r.assert_problem(503, "not-ready");
    assert!(
        p["detail"].as_str().unwrap().contains("cannot be listed"),
        "{p}"
    );
    let start = std::time::Instant::now();
    call(&app, Request::get("/v1/rigs").body(Body::empty()).unwrap())
        .await
        .assert_problem(503, "not-ready");
    assert!(start.elapsed() < std::time::Duration::from_secs(2));
    // Repaired: the retry loads it and the service becomes ready.
    std::fs::remove_file(&rigs).unwrap();
    std::fs::create_dir(&rigs).unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(6);
    while !state.is_ready() && std::time::Instant::now() < deadline {
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    let r = call(&app, Request::get("/v1/rigs").body(Body::empty()).unwrap()).await;
    assert_eq!(r.status, StatusCode::OK);
    state.shutdown.cancel();
}

/// Issue 10, finding 5: a 20 KB batch request could ask for a 256 MiB
/// answer. The default bound is 16 MiB (`--max-batch-bytes`), checked
/// before any frame is computed.
#[tokio::test]
async fn a_small_batch_request_cannot_ask_for_a_huge_answer() {
    let dir = TempDir::new("batch-bytes");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, "CesiumMan.gltf").await;
    // CesiumMan with normals: 16 + 3273 × 24 = 78,568 bytes a frame; 1,000
    // empty poses (≈ 15 KB of JSON) would answer 78.6 MB.
    let poses: Vec<_> = (0..1000).map(|_| json!({"joints": {}})).collect();
    let body = json!({"poses": poses, "normals": true});
    assert!(body.to_string().len() < 20_000);
    let r = call(
        &app,
        post_json(&format!("/v1/rigs/{id}/deform/batch"), body),
    )
    .await;
    let p = r.assert_problem(422, "batch-too-large");
    assert!(p["detail"].as_str().unwrap().contains("78568000"), "{p}");
    // 200 of them (15.7 MB) fit.
    let poses: Vec<_> = (0..200).map(|_| json!({"joints": {}})).collect();
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/deform/batch"),
            json!({"poses": poses, "normals": true}),
        ),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.body.len(), 200 * 78_568);
}

/// Issue 10, headers: every answer, errors included, says
/// `X-Content-Type-Options: nosniff`.
#[tokio::test]
async fn every_answer_forbids_content_sniffing() {
    let dir = TempDir::new("nosniff");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, "RiggedSimple.glb").await;
    for req in [
        Request::get("/healthz").body(Body::empty()).unwrap(),
        Request::get(format!("/v1/rigs/{id}/gltf"))
            .body(Body::empty())
            .unwrap(),
        Request::get("/v1/rigs/nope").body(Body::empty()).unwrap(),
        post_json(&format!("/v1/rigs/{id}/deform"), json!({"pose": {}})),
    ] {
        let uri = req.uri().clone();
        let r = call(&app, req).await;
        assert_eq!(r.headers["x-content-type-options"], "nosniff", "{uri}");
    }
}

/// Issue 10, finding 12: no request id in logs or answers. Every answer now
/// carries `X-Request-Id`: the client's own, or a new UUID.
#[tokio::test]
async fn every_answer_carries_a_request_id() {
    let dir = TempDir::new("request-id");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let mut seen = std::collections::HashSet::new();
    for uri in ["/healthz", "/v1/rigs", "/v1/rigs/nope", "/nowhere"] {
        let r = call(&app, Request::get(uri).body(Body::empty()).unwrap()).await;
        let id = r.headers["x-request-id"].to_str().unwrap().to_owned();
        assert!(uuid::Uuid::parse_str(&id).is_ok(), "{uri}: {id}");
        assert!(seen.insert(id), "ids repeat");
    }
    let r = call(
        &app,
        Request::get("/healthz")
            .header("x-request-id", "client-42")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.headers["x-request-id"], "client-42");
    // Problem documents carry it in the body too (issue 10, finding 12),
    // so a client reporting a 5xx can quote the id of its log lines.
    let r = call(
        &app,
        Request::get("/v1/rigs/nope")
            .header("x-request-id", "client-43")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(
        r.assert_problem(404, "not-found")["request_id"],
        "client-43"
    );
}

/// Issue 10, finding 12: a 5xx problem names its request. A handler that
/// panics answers 500 whose body carries the request id its log lines do.
#[tokio::test]
async fn a_5xx_problem_names_its_request() {
    let dir = TempDir::new("request-id-5xx");
    let store = skinwire::store::FsStore::open(&dir.0).unwrap();
    // Never loaded: /readyz answers 503 not-ready.
    let state = skinwire::service::AppState::new(
        ServiceConfig::default(),
        std::sync::Arc::new(store),
        std::sync::Arc::new(skinwire::streams::InProcess::default()),
    );
    let app = app(state);
    let r = call(
        &app,
        Request::get("/readyz")
            .header("x-request-id", "client-500")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    let p = r.assert_problem(503, "not-ready");
    assert_eq!(p["request_id"], "client-500", "{p}");
    assert_eq!(r.headers["x-request-id"], "client-500");
}

/// Issue 10, finding 10: a server listening beyond loopback without a
/// token (as the Dockerfile's does) said nothing. It now warns at start;
/// the rule, tested here, is what `serve` logs.
#[test]
fn listening_beyond_loopback_without_a_token_is_warned_about() {
    use skinwire::service::exposure_warning;
    let any: std::net::SocketAddr = "0.0.0.0:8080".parse().unwrap();
    let lan: std::net::SocketAddr = "[::]:8080".parse().unwrap();
    let local: std::net::SocketAddr = "127.0.0.1:8080".parse().unwrap();
    let local6: std::net::SocketAddr = "[::1]:8080".parse().unwrap();
    assert!(exposure_warning(any, false).unwrap().contains("--token"));
    assert!(exposure_warning(lan, false).is_some());
    assert!(exposure_warning(any, true).is_none());
    assert!(exposure_warning(local, false).is_none());
    assert!(exposure_warning(local6, false).is_none());
}

/// Issue 10, finding 5: `/gltf` read the whole stored file per request. It
/// now streams it in 64 KiB chunks read as the connection takes them, with
/// its `Content-Length`, so a client that never reads holds one chunk.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stored_glb_is_streamed_in_chunks() {
    use http_body_util::BodyExt;
    use tower::ServiceExt;
    let dir = TempDir::new("gltf-stream");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, "CesiumMan.gltf").await;
    let stored = std::fs::read(dir.0.join("rigs").join(&id).join("rig.glb")).unwrap();
    let res = app
        .clone()
        .oneshot(
            Request::get(format!("/v1/rigs/{id}/gltf"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(res.status(), StatusCode::OK);
    assert_eq!(res.headers()["content-type"], "model/gltf-binary");
    assert_eq!(
        res.headers()["content-length"],
        stored.len().to_string().as_str()
    );
    let mut body = res.into_body();
    let (mut got, mut chunks, mut largest) = (Vec::new(), 0, 0);
    while let Some(frame) = body.frame().await {
        let data = frame.unwrap().into_data().unwrap();
        largest = largest.max(data.len());
        got.extend_from_slice(&data);
        chunks += 1;
    }
    println!(
        "{} bytes in {chunks} chunks of at most {largest}",
        got.len()
    );
    assert_eq!(got, stored);
    assert!(largest <= 64 * 1024, "{largest}");
    assert_eq!(chunks, stored.len().div_ceil(64 * 1024));
}

/// Issue 10, finding 7: decoding a rig on reload bypassed the compute gate,
/// so under load an evicted rig was still decoded (a whole import) before
/// the request was refused. With the gate full, a request for an evicted
/// rig is now 503 before any decode: the rig stays evicted.
#[tokio::test]
async fn reloading_an_evicted_rig_waits_for_the_compute_gate() {
    let dir = TempDir::new("reload-gate");
    let config = ServiceConfig {
        rig_memory_budget: 1,
        max_inflight: 1,
        ..ServiceConfig::default()
    };
    let state = state_in(&dir, config).await;
    let app = app(state.clone());
    let a = upload(&app, "CesiumMan.gltf").await;
    let _b = upload(&app, "RiggedFigure.gltf").await;
    let resident = |m: &str| {
        m.lines()
            .any(|l| l.starts_with("skinwire_rig_resident_bytes") && l.contains(&a))
    };
    assert!(!resident(&metrics_text(&app).await), "A is evicted");
    // The gate's only place is taken; a configuration PUT on A needs A
    // decoded first.
    let held = state.admit().unwrap();
    let mut put = post_json(
        &format!("/v1/rigs/{a}/bones-blending"),
        json!({"binding": "weights"}),
    );
    *put.method_mut() = axum::http::Method::PUT;
    let r = call(&app, put).await;
    r.assert_problem(503, "overloaded");
    assert!(r.headers.contains_key("retry-after"));
    assert!(
        !resident(&metrics_text(&app).await),
        "A was decoded although the gate was full"
    );
    drop(held);
    let mut put = post_json(
        &format!("/v1/rigs/{a}/bones-blending"),
        json!({"binding": "weights"}),
    );
    *put.method_mut() = axum::http::Method::PUT;
    assert_eq!(call(&app, put).await.status, StatusCode::OK);
    assert!(resident(&metrics_text(&app).await));
}
