//! A subdivided rig round-trips (issue 9): exported as a skinned GLB it
//! passes the Khronos glTF-Validator with 0 errors, skinwire imports it
//! again and deforms it the same, and three.js (r187, `tools/peer`)
//! imports it and skins it to the same positions.

use crate::common;

use std::ffi::OsStr;

use common::{bbox_diagonal, max_dist};
use glam::Quat;
use skinwire::procedural::{arm, paper_arm, paper_arm_spec};
use skinwire::rig::subdivide::subdivide;
use skinwire::rig::{ImportLimits, Rig, export, import};
use skinwire::skin::clip::Wrap;
use skinwire::skin::subdivision::{Mode, Plan, Scheme};
use skinwire::skin::{Frame, JointCache, JointIndex, Method, Pose, deform};

fn refined(rig: &Rig, j: JointIndex, scheme: Scheme, levels: usize) -> Rig {
    let joints = [j];
    let plan = Plan {
        joints: &joints,
        scheme,
        mode: Mode::Levels(levels),
        binding: None,
        max_triangles: 4_000_000,
        max_vertices: 4_000_000,
        max_morph_deltas: 16 << 20,
        cancel: &skinwire::skin::Cancel::never(),
    };
    subdivide(rig, &plan).unwrap().0
}

/// The arm with a clip that twists and bends the elbow, so that three.js
/// has something to play.
fn animated_arm() -> Rig {
    let mut rig = paper_arm(paper_arm_spec()).unwrap();
    let elbow = rig.mesh.skeleton().index(arm::ELBOW).unwrap();
    let q = Quat::from_rotation_x(2.0) * Quat::from_rotation_z(0.9);
    rig.clips = vec![common::rotation_clip("twist", elbow, q)];
    rig
}

/// `rig` with a second UV set and an RGBA colour per vertex.
fn coloured(mut rig: Rig) -> Rig {
    let pos = rig.mesh.positions().to_vec();
    rig.primitives[0].texcoords = Some(pos.iter().map(|p| [p[0] / 8.0, p[2] + 0.5]).collect());
    rig.primitives[0].attributes = vec![
        skinwire::rig::VertexAttribute {
            semantic: skinwire::rig::AttributeSemantic::TexCoord(1),
            data: pos.iter().flat_map(|p| [p[0] / 8.0, p[1] + 0.5]).collect(),
        },
        skinwire::rig::VertexAttribute {
            semantic: skinwire::rig::AttributeSemantic::Color(0),
            data: pos
                .iter()
                .flat_map(|p| [p[0] / 8.0, p[1] + 0.5, p[2] + 0.5, 1.0])
                .collect(),
        },
    ];
    rig
}

fn lbs_at(rig: &Rig, time: f32) -> Vec<[f32; 3]> {
    let skel = rig.mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    let clip = &rig.clips[0];
    clip.sample_into(time, Wrap::Clamp, &mut pose);
    let mut frame = Frame::new(rig.mesh.vertex_count(), false);
    deform(
        &rig.mesh,
        &pose,
        Method::Lbs,
        &mut JointCache::new(skel),
        &mut frame,
    )
    .unwrap();
    frame.positions().to_vec()
}

/// A scratch folder, removed when the test ends.
fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn subdivided_rigs_validate_reimport_and_agree_with_three_js() {
    let scratch = scratch();
    let dir = scratch.path();
    let arm = animated_arm();
    let elbow = arm.mesh.skeleton().index(arm::ELBOW).unwrap();
    let cesium = common::load_fixture("CesiumMan.gltf");
    let figure = common::load_fixture("RiggedFigure.gltf");
    let cases = [
        ("arm-1x4x2", refined(&arm, elbow, Scheme::Midpoint, 2)),
        ("arm-1x3", refined(&arm, elbow, Scheme::Centroid, 1)),
        (
            "arm-colours-1x4",
            refined(&coloured(arm.clone()), elbow, Scheme::Midpoint, 1),
        ),
        (
            "cesium-1x4",
            refined(&cesium, common::busiest_joint(&cesium), Scheme::Midpoint, 1),
        ),
        (
            "figure-1x4",
            refined(&figure, common::busiest_joint(&figure), Scheme::Midpoint, 2),
        ),
    ];
    let mut files = Vec::new();
    for (name, rig) in &cases {
        let glb = export::rig_glb(rig);
        let path = dir.join(format!("{name}.glb"));
        std::fs::write(&path, &glb).unwrap();
        files.push(path.clone());
        // skinwire imports it again and deforms it the same.
        let again = import(&glb, &ImportLimits::default()).unwrap();
        assert_eq!(again.mesh.vertex_count(), rig.mesh.vertex_count(), "{name}");
        assert_eq!(again.triangle_count(), rig.triangle_count(), "{name}");
        let clip = &rig.clips[0];
        let t = clip.start() + 0.6 * clip.duration();
        let (a, b) = (lbs_at(rig, t), lbs_at(&again, t));
        let diag = bbox_diagonal(&a);
        let d = max_dist(&a, &b);
        println!(
            "{name}: re-import differs by {d:e} ({:e} of the diagonal)",
            d / diag
        );
        assert!(d <= 1e-6 * diag, "{name}: re-import moved a vertex by {d}");
        // three.js imports it and skins it the same.
        let out = common::run_peer(
            "three-skin.mjs",
            &[
                path.as_os_str(),
                OsStr::new("0"),
                OsStr::new(&t.to_string()),
            ],
        );
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        let flat: Vec<f32> = v["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        let three: Vec<[f32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        assert_eq!(three.len(), a.len(), "{name}: three.js vertex count");
        let d = max_dist(&a, &three);
        println!("{name}: three.js differs by {:e} of the diagonal", d / diag);
        assert!(d <= 2e-5 * diag, "{name}: three.js disagrees by {d}");
    }
    let report = common::run_peer(
        "validate.mjs",
        &files.iter().map(|p| p.as_os_str()).collect::<Vec<_>>(),
    );
    let lines: Vec<serde_json::Value> = report
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), files.len());
    for r in &lines {
        println!(
            "{}: {} errors, {} warnings",
            r["file"].as_str().unwrap().rsplit('/').next().unwrap(),
            r["errors"],
            r["warnings"]
        );
        assert_eq!(r["errors"], 0, "validator errors: {}", r["messages"]);
    }
}
