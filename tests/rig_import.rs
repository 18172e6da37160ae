//! Import of the real fixtures and of small files built here (issue 3):
//! counts from the fixtures' MANIFEST, the glTF scene-graph rules, and the
//! edge cases (rigid attachments, morph targets, zero weights, non-triangles).

use crate::common;

use base64::Engine;
use common::max_dist;
use glam::{Mat4, Quat, Vec3};
use serde_json::{Value, json};
use skinwire::rig::{ImportLimits, Rig, import};
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{Frame, JointCache, Method, Pose, deform};

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn load(bytes: &[u8]) -> Rig {
    import(bytes, &ImportLimits::default()).unwrap()
}

fn rest(rig: &Rig) -> Vec<[f32; 3]> {
    let mut f = Frame::new(rig.mesh.vertex_count(), false);
    let skel = rig.mesh.skeleton();
    deform(
        &rig.mesh,
        &Pose::for_skeleton(skel),
        Method::Lbs,
        &mut JointCache::new(skel),
        &mut f,
    )
    .unwrap();
    f.positions().to_vec()
}

/// The figures in tests/fixtures/MANIFEST.md.
#[test]
fn every_fixture_imports_with_the_manifest_figures() {
    // (file, vertices, triangles, skin joints, max influences, renormalised)
    let table = [
        ("SimpleSkin.gltf", 10, 8, 2, 2, 0),
        ("RiggedSimple.gltf", 96, 188, 2, 2, 0),
        ("RiggedSimple.glb", 96, 188, 2, 2, 0),
        ("RiggedFigure.gltf", 370, 256, 19, 4, 31),
        ("CesiumMan.gltf", 3273, 4672, 19, 4, 210),
    ];
    for (name, v, t, skin_joints, infl, renorm) in table {
        let rig = load(&fixture(name));
        let s = rig.summary();
        assert_eq!((s.vertex_count, s.triangle_count), (v, t), "{name}");
        assert_eq!(s.max_influences, infl, "{name}");
        assert_eq!(rig.mesh.influences().renormalised(), renorm, "{name}");
        // The skeleton holds the skin joints plus their non-joint ancestors.
        assert!(s.joints.len() >= skin_joints, "{name}");
        assert_eq!(s.clips.len(), 1, "{name}");
        assert_eq!(
            s.clips[0].name, "animation_0",
            "{name}: unnamed animations get an index name"
        );
        if renorm > 0 {
            assert!(
                s.warnings
                    .iter()
                    .any(|w| w.starts_with(&format!("{renorm} vertices had weights"))),
                "{name}"
            );
        }
    }
}

/// The GLB and the embedded glTF of RiggedSimple deform identically.
#[test]
fn glb_and_gltf_deform_identically() {
    let a = load(&fixture("RiggedSimple.gltf"));
    let b = load(&fixture("RiggedSimple.glb"));
    let mut pose = Pose::for_skeleton(a.mesh.skeleton());
    a.clips[0].sample_into(1.0417, skinwire::skin::clip::Wrap::Clamp, &mut pose);
    let mut fa = Frame::new(96, true);
    let mut fb = Frame::new(96, true);
    deform(
        &a.mesh,
        &pose,
        Method::Dqs,
        &mut JointCache::new(a.mesh.skeleton()),
        &mut fa,
    )
    .unwrap();
    deform(
        &b.mesh,
        &pose,
        Method::Dqs,
        &mut JointCache::new(b.mesh.skeleton()),
        &mut fb,
    )
    .unwrap();
    assert_eq!(fa, fb);
}

/// The mesh node's own transform is ignored, every ancestor of the joints
/// counts: in rest pose the Cesium files skin to the bind mesh under their
/// root's Z-up→Y-up rotation (y' = z, z' = −y), to f32 precision.
#[test]
fn rest_pose_is_bind_mesh_under_the_root_rotation() {
    for name in ["RiggedSimple.gltf", "RiggedFigure.gltf", "CesiumMan.gltf"] {
        let rig = load(&fixture(name));
        let want: Vec<[f32; 3]> = rig
            .mesh
            .positions()
            .iter()
            .map(|p| [p[0], p[2], -p[1]])
            .collect();
        let e = max_dist(&rest(&rig), &want);
        assert!(e < 2e-5, "{name}: {e:e}");
    }
    // SimpleSkin's product is the identity.
    let rig = load(&fixture("SimpleSkin.gltf"));
    assert!(max_dist(&rest(&rig), rig.mesh.positions()) < 1e-6);
}

/// SimpleSkin by hand: node 2, the second joint, sits at (0, 1, 0) with an
/// identity rest rotation and an IBM that is a translation by (0, −1, 0), so
/// rotating it 90° about Z maps a vertex (x, y, 0) it owns fully to
/// (−(y − 1), x + 1, 0). The first joint stays at rest (S = I). LBS mixes the
/// two by the vertex's weights.
#[test]
fn simple_skin_by_hand() {
    let rig = load(&fixture("SimpleSkin.gltf"));
    let skel = rig.mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    let q = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
    pose.set_raw(
        skel,
        "node_2",
        &RawJointPose {
            rotation: Some(q.to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    let mut f = Frame::new(10, false);
    deform(
        &rig.mesh,
        &pose,
        Method::Lbs,
        &mut JointCache::new(skel),
        &mut f,
    )
    .unwrap();
    for v in 0..10 {
        let p = rig.mesh.positions()[v];
        let w1: f32 = rig
            .mesh
            .influences()
            .vertex(v)
            .filter(|(j, _)| *j == 1)
            .map(|(_, w)| w)
            .sum();
        let moved = [-(p[1] - 1.0), p[0] + 1.0, 0.0];
        let want = [0, 1, 2].map(|c| (1.0 - w1) * p[c] + w1 * moved[c]);
        let got = f.positions()[v];
        for c in 0..3 {
            assert!(
                (got[c] - want[c]).abs() < 1e-6,
                "vertex {v}: {got:?} vs {want:?}"
            );
        }
    }
}

fn simple_skin_json() -> Value {
    serde_json::from_slice(&fixture("SimpleSkin.gltf")).unwrap()
}

fn b64(bytes: &[u8]) -> String {
    format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Appends a buffer, a view and an accessor; returns the accessor index.
fn add_accessor(
    doc: &mut Value,
    data: &[u8],
    component: u32,
    count: usize,
    ty: &str,
    extra: Value,
) -> usize {
    let buffers = doc["buffers"].as_array_mut().unwrap();
    buffers.push(json!({"byteLength": data.len(), "uri": b64(data)}));
    let b = buffers.len() - 1;
    let views = doc["bufferViews"].as_array_mut().unwrap();
    views.push(json!({"buffer": b, "byteLength": data.len()}));
    let view = views.len() - 1;
    let mut acc =
        json!({"bufferView": view, "componentType": component, "count": count, "type": ty});
    if let Value::Object(m) = extra {
        acc.as_object_mut().unwrap().extend(m);
    }
    let accs = doc["accessors"].as_array_mut().unwrap();
    accs.push(acc);
    accs.len() - 1
}

/// A mesh without a skin under a joint moves rigidly with its node (a sword
/// in a hand), and its vertices come after the skinned ones (node order).
#[test]
fn unskinned_mesh_under_a_joint_moves_rigidly() {
    let mut doc = simple_skin_json();
    let tri = [0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.5, 0.0];
    let pos = add_accessor(
        &mut doc,
        &f32s(&tri),
        5126,
        3,
        "VEC3",
        json!({"min": [0, 0, 0], "max": [0.5, 0.5, 0]}),
    );
    doc["meshes"]
        .as_array_mut()
        .unwrap()
        .push(json!({"primitives": [{"attributes": {"POSITION": pos}}]}));
    doc["nodes"]
        .as_array_mut()
        .unwrap()
        .push(json!({"name": "sword", "mesh": 1, "translation": [0.0, 0.5, 0.0]}));
    doc["nodes"][2]["children"] = json!([3]);
    let rig = load(&serde_json::to_vec(&doc).unwrap());
    assert_eq!(rig.mesh.vertex_count(), 13);
    let skel = rig.mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    let q = Quat::from_rotation_z(0.7);
    pose.set_raw(
        skel,
        "node_2",
        &RawJointPose {
            rotation: Some(q.to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    let mut f = Frame::new(13, false);
    deform(
        &rig.mesh,
        &pose,
        Method::Lbs,
        &mut JointCache::new(skel),
        &mut f,
    )
    .unwrap();
    // World of the sword node: T(0,1,0) · R(0.7 about Z) · T(0,0.5,0).
    let world = Mat4::from_translation(Vec3::Y)
        * Mat4::from_quat(q)
        * Mat4::from_translation(Vec3::new(0.0, 0.5, 0.0));
    for k in 0..3 {
        let want = world.transform_point3(Vec3::from_slice(&tri[3 * k..3 * k + 3]));
        let got = Vec3::from_array(f.positions()[10 + k]);
        assert!(
            got.distance(want) < 1e-6,
            "sword vertex {k}: {got} vs {want}"
        );
    }
}

/// Morph targets are kept as targets, not baked: the bind vertices are the
/// file's, the target and its default weight are the rig's, and the mesh
/// morphed at that weight is the file's POSITION plus half the delta.
#[test]
fn morph_targets_are_kept_with_their_default_weights() {
    let mut doc = simple_skin_json();
    let delta: Vec<f32> = (0..10).flat_map(|_| [0.0, 0.0, 1.0]).collect();
    let t = add_accessor(
        &mut doc,
        &f32s(&delta),
        5126,
        10,
        "VEC3",
        json!({"min": [0, 0, 1], "max": [0, 0, 1]}),
    );
    doc["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": t}]);
    doc["meshes"][0]["weights"] = json!([0.5]);
    let rig = load(&serde_json::to_vec(&doc).unwrap());
    let base = load(&fixture("SimpleSkin.gltf"));
    assert_eq!(rig.mesh.positions(), base.mesh.positions());
    assert_eq!(rig.morph.defaults, vec![0.5]);
    let targets = rig.mesh.morph_targets().unwrap();
    assert_eq!((targets.target_count(), targets.moved_vertices()), (1, 10));
    let (morphed, _) = targets.morphed_bind(rig.mesh.positions(), None, &rig.morph.defaults);
    for (a, b) in morphed.iter().zip(base.mesh.positions()) {
        assert_eq!([a[0], a[1], a[2] - 0.5], *b);
    }
    assert!(
        !rig.warnings.iter().any(|w| w.contains("morph")),
        "{:?}",
        rig.warnings
    );
}

/// A vertex whose weights are all zero follows the skin's root rigidly.
#[test]
fn all_zero_weights_bind_to_the_skin_root() {
    let mut doc = simple_skin_json();
    let mut weights = vec![0f32; 40];
    for v in 1..10 {
        weights[v * 4] = 1.0;
    }
    let joints: Vec<u8> = (0..10)
        .flat_map(|_| [0u16, 1, 0, 0])
        .flat_map(|j| j.to_le_bytes())
        .collect();
    let ja = add_accessor(&mut doc, &joints, 5123, 10, "VEC4", json!({}));
    let wa = add_accessor(&mut doc, &f32s(&weights), 5126, 10, "VEC4", json!({}));
    doc["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"] = json!(ja);
    doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"] = json!(wa);
    let rig = load(&serde_json::to_vec(&doc).unwrap());
    assert_eq!(
        rig.mesh.influences().vertex(0).collect::<Vec<_>>(),
        vec![(0, 1.0)]
    );
    assert!(
        rig.warnings
            .iter()
            .any(|w| w.starts_with("1 vertices had all-zero weights")),
        "{:?}",
        rig.warnings
    );
}

/// Non-triangle primitives are skipped with a warning; static meshes that no
/// joint moves are left out with a warning.
#[test]
fn non_triangles_and_static_meshes_are_skipped_with_warnings() {
    let mut doc = simple_skin_json();
    let mut prim = doc["meshes"][0]["primitives"][0].clone();
    prim["mode"] = json!(1);
    doc["meshes"][0]["primitives"]
        .as_array_mut()
        .unwrap()
        .push(prim);
    doc["meshes"]
        .as_array_mut()
        .unwrap()
        .push(json!({"primitives": [{"attributes": {"POSITION": 1}}]}));
    doc["nodes"]
        .as_array_mut()
        .unwrap()
        .push(json!({"mesh": 1}));
    doc["scenes"][0]["nodes"]
        .as_array_mut()
        .unwrap()
        .push(json!(3));
    let rig = load(&serde_json::to_vec(&doc).unwrap());
    assert_eq!(rig.mesh.vertex_count(), 10);
    assert!(
        rig.warnings
            .iter()
            .any(|w| w.contains("not triangles; skipped")),
        "{:?}",
        rig.warnings
    );
    assert!(
        rig.warnings
            .iter()
            .any(|w| w.contains("mesh node 3 has no skin")),
        "{:?}",
        rig.warnings
    );
}

/// Animation channels on a non-joint ancestor move the joints below it.
#[test]
fn channels_on_non_joint_ancestors_count() {
    let mut doc = simple_skin_json();
    // Put the skeleton under a plain node 3 and animate its translation.
    doc["nodes"]
        .as_array_mut()
        .unwrap()
        .push(json!({"name": "mover", "children": [1]}));
    doc["scenes"][0]["nodes"] = json!([0, 3]);
    let times = add_accessor(
        &mut doc,
        &f32s(&[0.0, 1.0]),
        5126,
        2,
        "SCALAR",
        json!({"min": [0.0], "max": [1.0]}),
    );
    let values = add_accessor(
        &mut doc,
        &f32s(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0]),
        5126,
        2,
        "VEC3",
        json!({}),
    );
    doc["animations"].as_array_mut().unwrap().push(json!({
        "name": "slide",
        "samplers": [{"input": times, "output": values}],
        "channels": [{"sampler": 0, "target": {"node": 3, "path": "translation"}}]
    }));
    let rig = load(&serde_json::to_vec(&doc).unwrap());
    let (index, clip) = rig.clip("slide").unwrap();
    assert_eq!(index, 1);
    let mut pose = Pose::for_skeleton(rig.mesh.skeleton());
    clip.sample_into(0.5, skinwire::skin::clip::Wrap::Clamp, &mut pose);
    let mut f = Frame::new(10, false);
    deform(
        &rig.mesh,
        &pose,
        Method::Lbs,
        &mut JointCache::new(rig.mesh.skeleton()),
        &mut f,
    )
    .unwrap();
    for (a, b) in f.positions().iter().zip(rig.mesh.positions()) {
        assert!((a[0] - (b[0] + 1.0)).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6);
    }
}
