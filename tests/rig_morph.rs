//! Morph targets through import, poses, clips and the REST API, on the
//! Khronos samples SimpleMorph (one triangle, two targets, default weights
//! 0.5 / 0.5, a LINEAR `weights` clip) and AnimatedMorphCube (normal
//! deltas). Expectations are computed here from the files' own arrays,
//! read with the gltf crate: `POSITION + Σ wᵢ·Δᵢ` moved by the node's rest
//! world transform, normals `normalize(N·(n + Σ wᵢ·Δnᵢ))`.

use crate::common;

use common::service::{TempDir, call, fixture, post_json, state_in, upload};
use glam::{Mat3, Mat4, Vec3};
use serde_json::json;
use skinwire::pipeline::{self, PoseSource, Settings, Workspace};
use skinwire::rig::{ImportLimits, Rig, import};
use skinwire::service::{ServiceConfig, app};
use skinwire::skin::MethodKind;
use skinwire::skin::bones_blending::BonesBlendingBinding;
use skinwire::skin::clip::Wrap;
use skinwire::wire::frame;
use skinwire::wire::pose::PoseJson;

/// A file's first mesh node: its rest world transform, and its first
/// primitive's positions, normals and per-target deltas, as the file has them.
struct Source {
    world: Mat4,
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    targets: Vec<(Vec<Vec3>, Vec<Vec3>)>,
    /// The first animation's weights channel: key times and per-key weights.
    keys: Vec<(f32, Vec<f32>)>,
}

/// The file's buffers: the GLB's BIN chunk, or base64 `data:` URIs (both
/// fixtures are self-contained; `gltf::import*` is banned, `clippy.toml`).
fn buffers(doc: &gltf::Gltf) -> Vec<Vec<u8>> {
    use base64::Engine;
    doc.buffers()
        .map(|b| match b.source() {
            gltf::buffer::Source::Bin => doc.blob.clone().unwrap(),
            gltf::buffer::Source::Uri(uri) => {
                let data = uri.split_once(";base64,").unwrap().1;
                base64::engine::general_purpose::STANDARD
                    .decode(data)
                    .unwrap()
            }
        })
        .collect()
}

fn source(name: &str) -> Source {
    let doc = gltf::Gltf::from_slice(&fixture(name)).unwrap();
    let buffers = buffers(&doc);
    let node = doc.nodes().find(|n| n.mesh().is_some()).unwrap();
    let prim = node.mesh().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let v3 = |a: [f32; 3]| Vec3::from_array(a);
    let positions: Vec<Vec3> = reader.read_positions().unwrap().map(v3).collect();
    let normals = reader
        .read_normals()
        .map_or_else(Vec::new, |n| n.map(v3).collect());
    let targets = reader
        .read_morph_targets()
        .map(|(p, n, _)| {
            (
                p.map_or_else(Vec::new, |p| p.map(v3).collect()),
                n.map_or_else(Vec::new, |n| n.map(v3).collect()),
            )
        })
        .collect::<Vec<_>>();
    let count = targets.len();
    let anim = doc.animations().next().unwrap();
    let ch = anim.channels().next().unwrap();
    let r = ch.reader(|b| Some(&buffers[b.index()]));
    let times: Vec<f32> = r.read_inputs().unwrap().collect();
    let values: Vec<f32> = match r.read_outputs().unwrap() {
        gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => w.into_f32().collect(),
        _ => panic!("not a weights channel"),
    };
    let keys = times
        .iter()
        .enumerate()
        .map(|(k, &t)| (t, values[k * count..(k + 1) * count].to_vec()))
        .collect();
    // The node has no parent in either file.
    let world = Mat4::from_cols_array_2d(&node.transform().matrix());
    Source {
        world,
        positions,
        normals,
        targets,
        keys,
    }
}

impl Source {
    /// The rest-pose frame at `weights`.
    fn expected(&self, weights: &[f32]) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let na = Mat3::from_mat4(self.world).inverse().transpose();
        let mut pos = Vec::new();
        let mut nrm = Vec::new();
        for v in 0..self.positions.len() {
            let mut p = self.positions[v];
            let mut n = self.normals.get(v).copied().unwrap_or(Vec3::ZERO);
            for ((dp, dn), w) in self.targets.iter().zip(weights) {
                p += *w * dp[v];
                if let Some(d) = dn.get(v) {
                    n += *w * *d;
                }
            }
            pos.push(self.world.transform_point3(p).to_array());
            nrm.push((na * n).normalize_or_zero().to_array());
        }
        (pos, nrm)
    }

    /// The weights channel at `t` (LINEAR, clamped), by hand.
    fn weights_at(&self, t: f32) -> Vec<f32> {
        let k = self.keys.iter().rposition(|(kt, _)| *kt <= t).unwrap_or(0);
        if k + 1 >= self.keys.len() {
            return self.keys[k].1.clone();
        }
        let ((t0, a), (t1, b)) = (&self.keys[k], &self.keys[k + 1]);
        let u = (t - t0) / (t1 - t0);
        a.iter().zip(b).map(|(a, b)| a + (b - a) * u).collect()
    }
}

fn load(name: &str) -> Rig {
    import(&fixture(name), &ImportLimits::default()).unwrap()
}

/// Deforms `rig` from `source` at rest with LBS and normals.
fn deform(rig: &Rig, source: PoseSource<'_>) -> Result<common::Output2, String> {
    let config = skinwire::skin::BonesBlendingConfig::default();
    let binding = BonesBlendingBinding::build(&rig.mesh, &config).map_err(|e| e.to_string())?;
    let mut ws = Workspace::new(rig.mesh.skeleton(), rig.mesh.vertex_count());
    let settings = Settings::new(MethodKind::Lbs, true);
    pipeline::deform(rig, &binding, source, settings, &mut ws).map_err(|e| e.to_string())?;
    Ok((
        ws.frame.positions().to_vec(),
        ws.frame.normals().unwrap().to_vec(),
    ))
}

fn close(a: &[[f32; 3]], b: &[[f32; 3]], tol: f32, what: &str) {
    let d = common::max_dist(a, b);
    assert!(
        d <= tol,
        "{what}: off by {d} (tolerance {tol})\n{a:?}\n{b:?}"
    );
}

fn pose(v: serde_json::Value) -> PoseJson {
    serde_json::from_value(v).unwrap()
}

#[test]
fn simple_morph_imports_its_targets_defaults_and_clip() {
    let rig = load("SimpleMorph.gltf");
    let src = source("SimpleMorph.gltf");
    assert!(
        !rig.warnings.iter().any(|w| w.contains("morph")),
        "{:?}",
        rig.warnings
    );
    let summary = rig.summary();
    assert_eq!(summary.morph.len(), 1);
    let m = &summary.morph[0];
    assert_eq!((m.mesh, m.node, m.target_count), (0, 0, 2));
    assert_eq!(m.keys, vec!["0".to_string()]);
    assert_eq!(m.weights, vec![0.5, 0.5]);
    assert_eq!(rig.mesh.morph_targets().unwrap().target_count(), 2);

    // No weights given: the mesh's defaults, 0.5 and 0.5.
    let (p, _) = deform(&rig, PoseSource::Pose(&pose(json!({})))).unwrap();
    close(&p, &src.expected(&[0.5, 0.5]).0, 1e-6, "defaults");
    // By list, then by index: the other target keeps its default.
    for (given, weights) in [
        (json!({"morph": {"0": [1.0, 0.0]}}), [1.0, 0.0]),
        (json!({"morph": {"0": [0.0, 1.0]}}), [0.0, 1.0]),
        (json!({"morph": {"0": {"1": 0.25}}}), [0.5, 0.25]),
        (json!({"morph": {"0": [-0.5, 2.0]}}), [-0.5, 2.0]),
    ] {
        let (p, _) = deform(&rig, PoseSource::Pose(&pose(given.clone()))).unwrap();
        close(&p, &src.expected(&weights).0, 1e-6, &given.to_string());
    }
    // The clip's weights, LINEAR between keys.
    let (_, clip) = rig.clip("0").unwrap();
    assert_eq!(clip.weight_channels().len(), 1);
    for t in [0.0, 0.4, 1.5, 2.75, 4.0, 9.0] {
        let source = PoseSource::Clip {
            clip: skinwire::rig::ClipSel::Index(0),
            time: t,
            wrap: Wrap::Clamp,
        };
        let (p, _) = deform(&rig, source).unwrap();
        close(
            &p,
            &src.expected(&src.weights_at(t)).0,
            1e-6,
            &format!("clip at {t}"),
        );
    }
}

#[test]
fn animated_morph_cube_morphs_normals() {
    let rig = load("AnimatedMorphCube.glb");
    let src = source("AnimatedMorphCube.glb");
    assert!(rig.mesh.morph_targets().unwrap().has_normals());
    let diag = skinwire::skin::reference::bbox_diagonal(&src.expected(&[0.0, 0.0]).0);
    for weights in [[0.0, 0.0], [1.0, 0.0], [0.3, 0.8]] {
        let (p, n) = deform(
            &rig,
            PoseSource::Pose(&pose(json!({"morph": {"0": weights}}))),
        )
        .unwrap();
        let (ep, en) = src.expected(&weights);
        close(&p, &ep, 1e-5 * diag, &format!("positions at {weights:?}"));
        close(&n, &en, 1e-5, &format!("normals at {weights:?}"));
    }
}

#[test]
fn bad_morph_weights_are_refused_with_the_reason() {
    let rig = load("SimpleMorph.gltf");
    for (given, why) in [
        (
            json!({"morph": {"face": [1.0, 0.0]}}),
            "no morphable mesh is named \"face\"",
        ),
        (
            json!({"morph": {"0": [1.0]}}),
            "morph \"0\": 1 weights for 2 targets",
        ),
        (
            json!({"morph": {"0": [1.0, 0.0, 0.0]}}),
            "morph \"0\": 3 weights for 2 targets",
        ),
        (
            json!({"morph": {"0": {"jawOpen": 0.4}}}),
            "morph \"0\": no target \"jawOpen\" (its targets: unnamed, by index 0 to 1)",
        ),
        (json!({"morph": {"0": {"2": 0.4}}}), "no target \"2\""),
        (
            json!({"morph": {"0": [1e39, 0.0]}}),
            "morph \"0\": the weight of target 0 is not a finite number",
        ),
        (
            json!({"morph": {"0": [0.0, -1e5]}}),
            "morph \"0\": the weight of target 1 is not a finite number within ±10000",
        ),
    ] {
        let err = deform(&rig, PoseSource::Pose(&pose(given.clone()))).unwrap_err();
        assert!(err.contains(why), "{given}: {err}");
    }
    let skinned = load("SimpleSkin.gltf");
    let err = deform(
        &skinned,
        PoseSource::Pose(&pose(json!({"morph": {"0": [1.0]}}))),
    )
    .unwrap_err();
    assert!(err.contains("the rig has no morph targets"), "{err}");
}

#[tokio::test]
async fn rest_deform_takes_morph_weights_and_refuses_bad_ones() {
    let dir = TempDir::new("morph");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, "SimpleMorph.gltf").await;
    let src = source("SimpleMorph.gltf");
    let summary = call(
        &app,
        axum::http::Request::get(format!("/v1/rigs/{id}"))
            .body(axum::body::Body::empty())
            .unwrap(),
    )
    .await
    .json();
    assert_eq!(
        summary["morph"][0]["weights"],
        json!([0.5, 0.5]),
        "{summary}"
    );
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/deform"),
            json!({"method": "lbs", "pose": {"morph": {"0": [0.2, 0.9]}}}),
        ),
    )
    .await;
    assert_eq!(
        r.status.as_u16(),
        200,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    let f = frame::decode(&r.body).unwrap();
    close(
        &f.positions,
        &src.expected(&[0.2, 0.9]).0,
        1e-6,
        "REST frame",
    );
    let bad = call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/deform"),
            json!({"method": "lbs", "pose": {"morph": {"0": {"smile": 1.0}}}}),
        ),
    )
    .await;
    let p = bad.assert_problem(422, "invalid-morph");
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("no target \"smile\""),
        "{p}"
    );
}

#[derive(serde::Deserialize)]
struct Golden {
    fixture: String,
    three: String,
    samples: Vec<GoldenSample>,
}

#[derive(serde::Deserialize)]
struct GoldenSample {
    clip: i64,
    time: Option<f32>,
    /// The pose's `morph`, by mesh index, or none (the defaults).
    morph: Option<serde_json::Value>,
    positions: Vec<f32>,
}

/// The morphing fixtures against three.js's CPU morphing and skinning
/// (`Mesh.getVertexPosition`), golden files made by
/// `tools/peer/make-morph-golden.mjs`: the rest pose at the default
/// weights and at given ones, and each clip at seven times, within 1e-5
/// of the bounding-box diagonal. MorphArm (`tools/fixtures/make_morph_arm.py`)
/// is skinned and morphing, with a rigid morphing part under a bone.
#[test]
fn morphing_matches_three_js() {
    for (model, golden) in [
        ("SimpleMorph.gltf", "SimpleMorph.json"),
        ("AnimatedMorphCube.glb", "AnimatedMorphCube.glb.json"),
        ("MorphArm.gltf", "MorphArm.json"),
    ] {
        let g: Golden =
            serde_json::from_slice(&fixture(&format!("golden/morph/{golden}"))).unwrap();
        assert_eq!(g.fixture, model);
        let rig = load(model);
        let mut worst = 0f32;
        let mut kinds = std::collections::BTreeSet::new();
        for s in &g.samples {
            let want: Vec<[f32; 3]> = s.positions.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            let body = match &s.morph {
                Some(m) => json!({ "morph": m }),
                None => json!({}),
            };
            let pj = pose(body);
            let source = match (s.clip, s.time) {
                (c, Some(time)) if c >= 0 => PoseSource::Clip {
                    clip: skinwire::rig::ClipSel::Index(c as usize),
                    time,
                    wrap: Wrap::Clamp,
                },
                _ => PoseSource::Pose(&pj),
            };
            kinds.insert((s.clip, s.morph.is_some()));
            let (got, _) = deform(&rig, source).unwrap();
            let tol = 1e-5 * skinwire::skin::reference::bbox_diagonal(&want);
            let d = common::max_dist(&got, &want);
            assert!(
                d <= tol,
                "{model} clip {} time {:?} morph {:?}: off three.js {} by {d} (tolerance {tol})",
                s.clip,
                s.time,
                s.morph,
                g.three
            );
            worst = worst.max(d / tol);
        }
        assert!(
            kinds.contains(&(-1, false))
                && kinds.contains(&(-1, true))
                && kinds.contains(&(0, false)),
            "{kinds:?}"
        );
        println!(
            "{model}: {} samples, worst {worst:.3} of the tolerance (three r{})",
            g.samples.len(),
            g.three
        );
    }
}

/// MorphArm, the procedural skinned and morphing rig: the Khronos
/// validator finds no error in it, and it imports as two morphable meshes
/// (the skinned arm, and the visor rigid to its own joint under the lower
/// bone, whose node weights override its mesh's), with the clip's two
/// weight channels and the sparse target read.
#[test]
fn morph_arm_is_valid_and_imports_both_meshes() {
    common::ensure_peer_tools();
    let path = format!(
        "{}/tests/fixtures/MorphArm.gltf",
        env!("CARGO_MANIFEST_DIR")
    );
    let out = common::run_peer("validate.mjs", &[std::ffi::OsStr::new(&path)]);
    let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(report["errors"], 0, "{report}");
    assert_eq!(report["warnings"], 0, "{report}");
    let rig = load("MorphArm.gltf");
    let summary = rig.summary();
    let keys: Vec<Vec<String>> = summary.morph.iter().map(|m| m.keys.clone()).collect();
    assert_eq!(
        keys,
        vec![
            vec!["Arm".to_string(), "arm".into(), "0".into()],
            vec!["Visor".into(), "visor".into(), "1".into()]
        ]
    );
    assert_eq!(summary.morph[0].targets, vec!["bulge", "twist"]);
    assert_eq!(
        summary.morph[1].weights,
        vec![0.25],
        "node weights override the mesh's"
    );
    assert!(
        summary.joints.iter().any(|j| j.name == "visor"),
        "the rigid part is a joint"
    );
    let (_, clip) = rig.clip("wave").unwrap();
    assert_eq!(clip.weight_channels().len(), 2);
    // Twist moves every arm vertex above the root ring (8 rings of 8; the
    // sparse bulge's two rings among them), "open" two of the visor's four.
    let moved = rig.mesh.morph_targets().unwrap().moved_vertices();
    assert_eq!(moved, 64 + 2);
}

/// A stream frame of a morphed pose, as `pipeline::render` makes it for a
/// stream or a replica's relay: `f32` (deformed into the outgoing buffer)
/// equals the REST pipeline's frame bit for bit, and `q16` (which cannot
/// take the fused kernel for a morphed frame, so it quantises floats)
/// within one quantisation step, both carrying the morph.
#[test]
fn stream_frames_carry_the_morph_in_both_encodings() {
    use skinwire::pipeline::{FrameSpec, render};
    use skinwire::wire::frame::{Encoding, Q16Hint};
    let rig = load("MorphArm.gltf");
    let config = skinwire::skin::BonesBlendingConfig::default();
    let binding = BonesBlendingBinding::build(&rig.mesh, &config).unwrap();
    let given = pose(
        json!({"joints": {"lower": {"rotation": [0.3826834, 0.0, 0.0, 0.9238795]}}, "morph": {"Arm": {"bulge": 1.0, "twist": 0.5}, "visor": [0.7]}}),
    );
    let (want, _) = deform(&rig, PoseSource::Pose(&given)).unwrap();
    let (unmorphed, _) = deform(&rig, PoseSource::Pose(&pose(json!({"joints": {"lower": {"rotation": [0.3826834, 0.0, 0.0, 0.9238795]}}, "morph": {"Arm": [0.0, 0.0], "visor": [0.0]}})))).unwrap();
    assert!(
        common::max_dist(&want, &unmorphed) > 0.05,
        "the weights move the mesh"
    );
    let mut ws = Workspace::new(rig.mesh.skeleton(), rig.mesh.vertex_count());
    pipeline::fill_pose(&rig, PoseSource::Pose(&given), &mut ws.pose).unwrap();
    for encoding in [Encoding::F32, Encoding::Q16] {
        let spec = FrameSpec {
            seq: 3,
            method: MethodKind::Lbs,
            normals: true,
            encoding,
            bounds: false,
            options: Default::default(),
        };
        let mut hint = Q16Hint::default();
        let (bytes, fused) = render(
            &rig,
            &binding,
            &mut ws,
            &spec,
            &mut hint,
            bytes::BytesMut::new(),
        )
        .unwrap();
        let f = frame::decode(&bytes).unwrap();
        let (lo, hi) = common::bbox(&want);
        let step = (0..3)
            .map(|a| (hi[a] - lo[a]) / 65535.0)
            .fold(0f32, f32::max);
        match encoding {
            Encoding::F32 => assert_eq!(f.positions, want, "f32 is the pipeline's frame"),
            _ => {
                assert_eq!(fused, Some(false), "a morphed frame is not fused");
                close(&f.positions, &want, 2.0 * step, "q16");
            }
        }
    }
}

/// A subdivided morphing rig keeps its targets through the service: the
/// derived rig lists the same morph meshes, its stored GLB (served by
/// `/gltf`, re-read after a restart) carries them, and at given weights
/// every old vertex lands where the source rig's does.
#[tokio::test]
async fn a_subdivided_rig_keeps_its_morph_targets_across_a_restart() {
    let dir = TempDir::new("morph-subdivide");
    let get = |uri: String| {
        axum::http::Request::get(uri)
            .body(axum::body::Body::empty())
            .unwrap()
    };
    let (id, new, before) = {
        let app = app(state_in(&dir, ServiceConfig::default()).await);
        let id = upload(&app, "MorphArm.gltf").await;
        let r = call(
            &app,
            post_json(
                &format!("/v1/rigs/{id}/subdivide"),
                json!({"joints": ["lower"], "levels": 1}),
            ),
        )
        .await;
        assert_eq!(
            r.status.as_u16(),
            201,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
        let new = r.json()["id"].as_str().unwrap().to_owned();
        let before = call(&app, get(format!("/v1/rigs/{id}"))).await.json();
        (id, new, before)
    };
    // A new server on the same data folder: the derived rig is re-read.
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let after = call(&app, get(format!("/v1/rigs/{new}"))).await.json();
    // The same meshes, keys, targets and defaults; glTF node numbers
    // follow the stored GLB's own numbering.
    let without_nodes = |v: &serde_json::Value| {
        let mut v = v["morph"].clone();
        for m in v.as_array_mut().unwrap() {
            m.as_object_mut().unwrap().remove("node");
        }
        v
    };
    assert_eq!(without_nodes(&after), without_nodes(&before), "{after}");
    assert!(after["vertex_count"].as_u64() > before["vertex_count"].as_u64());
    let glb = call(&app, get(format!("/v1/rigs/{new}/gltf"))).await.body;
    let refined = import(&glb, &ImportLimits::default()).unwrap();
    let source = load("MorphArm.gltf");
    let t = refined
        .mesh
        .morph_targets()
        .expect("the stored GLB has targets");
    assert_eq!(t.target_count(), 3);
    let body = json!({"pose": {"joints": {"lower": {"rotation": [0.0, 0.0, 0.3826834, 0.9238795]}},
                               "morph": {"arm": [1.0, 0.5], "visor": [0.8]}}});
    let frame_of = |id: String| {
        let app = app.clone();
        let body = body.clone();
        async move {
            let r = call(&app, post_json(&format!("/v1/rigs/{id}/deform"), body)).await;
            assert_eq!(
                r.status.as_u16(),
                200,
                "{}",
                String::from_utf8_lossy(&r.body)
            );
            frame::decode(&r.body).unwrap().positions
        }
    };
    let (a, b) = (frame_of(id).await, frame_of(new.clone()).await);
    // Each part keeps its old vertices first, in order.
    for (p, q) in source.primitives.iter().zip(&refined.primitives) {
        let old = &a[p.first_vertex..p.first_vertex + p.vertex_count];
        let kept = &b[q.first_vertex..q.first_vertex + p.vertex_count];
        close(kept, old, 1e-5, "old vertices of the refined rig");
    }
    let unmorphed =
        json!({"pose": {"joints": {"lower": {"rotation": [0.0, 0.0, 0.3826834, 0.9238795]}}}});
    let r = call(
        &app,
        post_json(&format!("/v1/rigs/{new}/deform"), unmorphed),
    )
    .await;
    let c = frame::decode(&r.body).unwrap().positions;
    assert!(
        common::max_dist(&b, &c) > 1e-3,
        "the weights move the refined rig"
    );
}

/// Subdivision refuses, naming the limit, a refinement whose carried-over
/// targets would pass `--max-morph-deltas` (the stored rig is imported
/// again, and import counts targets × vertices).
#[tokio::test]
async fn subdividing_past_the_morph_delta_limit_is_refused_with_the_limit() {
    let dir = TempDir::new("morph-limit");
    let mut config = ServiceConfig::default();
    // MorphArm holds 2 × 72 + 1 × 4 = 148 deltas as import counts them.
    config.import_limits.morph_deltas = 200;
    let app = app(state_in(&dir, config).await);
    let id = upload(&app, "MorphArm.gltf").await;
    let r = call(
        &app,
        post_json(
            &format!("/v1/rigs/{id}/subdivide"),
            json!({"joints": ["lower"], "levels": 1}),
        ),
    )
    .await;
    let p = r.assert_problem(422, "rig-limit");
    let detail = p["detail"].as_str().unwrap();
    assert!(
        detail.contains("past the limit of 200") && detail.contains("--max-morph-deltas"),
        "{detail}"
    );
}
