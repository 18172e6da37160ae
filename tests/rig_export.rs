//! Posed and rig GLB export: the Khronos glTF-Validator finds no errors, a
//! rig survives export and re-import unchanged, and a posed GLB carries the
//! deformed vertices with the source's UVs, materials and textures (issue 3).

use crate::common;

use std::path::PathBuf;
use std::process::Command;

use common::{bbox_diagonal, max_dist};
use skinwire::rig::{ImportLimits, Rig, export, import};
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Frame, JointCache, Method, Pose, deform};

const FIXTURES: [&str; 5] = [
    "SimpleSkin.gltf",
    "RiggedSimple.gltf",
    "RiggedSimple.glb",
    "RiggedFigure.gltf",
    "CesiumMan.gltf",
];

/// Rigs with morph targets: the Khronos samples (no skin) and the
/// procedural arm with a skinned and a rigid morphing part.
const MORPHING: [&str; 3] = ["SimpleMorph.gltf", "AnimatedMorphCube.glb", "MorphArm.gltf"];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn load(name: &str) -> Rig {
    let bytes = std::fs::read(root().join("tests/fixtures").join(name)).unwrap();
    import(&bytes, &ImportLimits::default()).unwrap()
}

fn posed(rig: &Rig, normals: bool) -> Frame {
    let skel = rig.mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    pose.set_morph_weights(&rig.morph.defaults);
    let clip = &rig.clips[0];
    clip.sample_into(clip.start() + 0.4 * clip.duration(), Wrap::Clamp, &mut pose);
    let mut frame = Frame::new(rig.mesh.vertex_count(), normals);
    deform(
        &rig.mesh,
        &pose,
        Method::Lbs,
        &mut JointCache::new(skel),
        &mut frame,
    )
    .unwrap();
    frame
}

/// A scratch folder, removed when the test ends.
fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn exported_glbs_pass_the_khronos_validator() {
    let scratch = scratch();
    let dir = scratch.path();
    let mut files = Vec::new();
    for name in FIXTURES.iter().chain(&MORPHING) {
        let rig = load(name);
        let p = dir.join(format!("posed-{name}.glb"));
        std::fs::write(&p, export::posed_glb(&rig, &posed(&rig, true))).unwrap();
        let r = dir.join(format!("rig-{name}.glb"));
        std::fs::write(&r, export::rig_glb(&rig)).unwrap();
        files.push(p);
        files.push(r);
    }
    let script = root().join("tools/peer/validate.mjs");
    common::ensure_peer_tools();
    let out = Command::new("node")
        .arg(&script)
        .args(&files)
        .output()
        .expect("node must be installed to run the glTF-Validator");
    assert!(
        out.status.success(),
        "validator failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), files.len());
    for report in &lines {
        println!(
            "{}: {} errors, {} warnings, {} infos",
            report["file"].as_str().unwrap().rsplit('/').next().unwrap(),
            report["errors"],
            report["warnings"],
            report["infos"]
        );
        assert_eq!(
            report["errors"], 0,
            "validator errors: {}",
            report["messages"]
        );
    }
}

#[test]
fn rig_glb_round_trips_to_the_same_deformation() {
    for name in FIXTURES {
        let rig = load(name);
        let again = import(&export::rig_glb(&rig), &ImportLimits::default()).unwrap();
        assert_eq!(again.mesh.vertex_count(), rig.mesh.vertex_count(), "{name}");
        assert_eq!(again.triangle_count(), rig.triangle_count(), "{name}");
        assert_eq!(
            again.mesh.skeleton().len(),
            rig.mesh.skeleton().len(),
            "{name}"
        );
        assert_eq!(again.clips.len(), rig.clips.len(), "{name}");
        let names = |r: &Rig| {
            r.summary()
                .joints
                .into_iter()
                .map(|j| (j.name, j.parent))
                .collect::<Vec<_>>()
        };
        assert_eq!(names(&again), names(&rig), "{name}: joints");
        assert!(again.warnings.is_empty(), "{name}: {:?}", again.warnings);
        for t in [0.0, 0.37, 0.81, 1.0] {
            let mut a = Pose::for_skeleton(rig.mesh.skeleton());
            let mut b = a.clone();
            let clip = &rig.clips[0];
            let time = clip.start() + t * clip.duration();
            clip.sample_into(time, Wrap::Clamp, &mut a);
            again.clips[0].sample_into(time, Wrap::Clamp, &mut b);
            let mut fa = Frame::new(rig.mesh.vertex_count(), true);
            let mut fb = fa.clone();
            deform(
                &rig.mesh,
                &a,
                Method::Lbs,
                &mut JointCache::new(rig.mesh.skeleton()),
                &mut fa,
            )
            .unwrap();
            deform(
                &again.mesh,
                &b,
                Method::Lbs,
                &mut JointCache::new(again.mesh.skeleton()),
                &mut fb,
            )
            .unwrap();
            let e = max_dist(fa.positions(), fb.positions()) / bbox_diagonal(fa.positions());
            assert!(e < 1e-6, "{name} at {time}: {e:e}");
        }
    }
}

/// A morphing rig's GLB keeps its targets: the same morph list (keys by
/// name, target names, default weights), and the same frames at poses
/// with weights and along its clip's `weights` channels, under every
/// method that morphs.
#[test]
fn rig_glb_keeps_morph_targets_their_names_defaults_and_weight_channels() {
    for name in MORPHING {
        let rig = load(name);
        let again = import(&export::rig_glb(&rig), &ImportLimits::default()).unwrap();
        assert!(again.warnings.is_empty(), "{name}: {:?}", again.warnings);
        let list = |r: &Rig| {
            let s = r.summary();
            s.morph
                .iter()
                .map(|m| {
                    (
                        m.targets.clone(),
                        m.weights.clone(),
                        m.keys
                            .iter()
                            .filter(|k| k.parse::<usize>().is_err())
                            .cloned()
                            .collect::<Vec<_>>(),
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(list(&again), list(&rig), "{name}: morph list");
        assert_eq!(again.morph.defaults, rig.morph.defaults, "{name}");
        let t = rig.mesh.morph_targets().unwrap();
        let ta = again.mesh.morph_targets().unwrap();
        assert_eq!(ta.target_count(), t.target_count(), "{name}");
        assert_eq!(ta.has_normals(), t.has_normals(), "{name}");
        assert_eq!(
            again.clips[0].weight_channels().len(),
            rig.clips[0].weight_channels().len(),
            "{name}: weight channels"
        );
        let clip = &rig.clips[0];
        for (i, u) in [0.0, 0.3, 0.55, 1.0].into_iter().enumerate() {
            let time = clip.start() + u * clip.duration();
            let mut a = Pose::for_skeleton(rig.mesh.skeleton());
            a.set_morph_weights(&rig.morph.defaults);
            let mut b = a.clone();
            clip.sample_into(time, Wrap::Clamp, &mut a);
            again.clips[0].sample_into(time, Wrap::Clamp, &mut b);
            assert_eq!(a.morph_weights(), b.morph_weights(), "{name} at {time}");
            // Every other pose also sets weights of its own.
            if i % 2 == 1 {
                let w: Vec<f32> = (0..t.target_count())
                    .map(|k| 0.2 + 0.3 * k as f32)
                    .collect();
                a.set_morph_weights(&w);
                b.set_morph_weights(&w);
            }
            for method in [Method::Lbs, Method::Dqs, Method::Rigid] {
                let frame = |r: &Rig, p: &Pose| {
                    let mut f = Frame::new(r.mesh.vertex_count(), true);
                    deform(
                        &r.mesh,
                        p,
                        method,
                        &mut JointCache::new(r.mesh.skeleton()),
                        &mut f,
                    )
                    .unwrap();
                    f
                };
                let (fa, fb) = (frame(&rig, &a), frame(&again, &b));
                let e = max_dist(fa.positions(), fb.positions()) / bbox_diagonal(fa.positions());
                assert!(e < 1e-6, "{name} at {time}: {e:e}");
                let en = max_dist(fa.normals().unwrap(), fb.normals().unwrap());
                assert!(en < 1e-5, "{name} normals at {time}: {en:e}");
            }
        }
    }
}

#[test]
fn posed_glb_carries_deformed_vertices_uvs_materials_and_textures() {
    let rig = load("CesiumMan.gltf");
    let frame = posed(&rig, true);
    let glb = export::posed_glb(&rig, &frame);
    let doc = gltf::Gltf::from_slice(&glb).unwrap();
    let blob = doc.blob.clone().unwrap();
    assert_eq!(doc.materials().count(), rig.materials.materials.len());
    assert_eq!(doc.textures().count(), 1);
    let image = doc.images().next().unwrap();
    let gltf::image::Source::View { view, mime_type } = image.source() else {
        panic!("image should be embedded in a buffer view")
    };
    assert_eq!(mime_type, "image/jpeg");
    assert_eq!(
        &blob[view.offset()..view.offset() + view.length()],
        &rig.materials.images[0].bytes[..]
    );
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|_| Some(&blob[..]));
    let pos: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    assert_eq!(pos, frame.positions());
    let uv: Vec<[f32; 2]> = reader.read_tex_coords(0).unwrap().into_f32().collect();
    assert_eq!(&uv, rig.primitives[0].texcoords.as_ref().unwrap());
    let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    assert_eq!(idx, rig.primitives[0].indices);
    // A posed export is static: no skin, no JOINTS/WEIGHTS.
    assert!(prim.get(&gltf::Semantic::Joints(0)).is_none());
    assert!(prim.get(&gltf::Semantic::Weights(0)).is_none());
    assert_eq!(doc.skins().count(), 0);
}
