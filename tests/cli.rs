//! The `skinwire` CLI: inspect, deform in every format, export, and its
//! error contract (one line on stderr, non-zero exit).

use std::process::Command;

use skinwire::rig::{ImportLimits, import};
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Frame, JointCache, Method, Pose, deform};
use skinwire::wire::frame;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skinwire"))
}

/// The JSON a successful run printed; a failed run fails with its stderr.
fn json_of(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A scratch folder for one test, removed when it ends.
fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn inspect_prints_the_summary_as_json() {
    let out = bin()
        .args(["inspect", &fixture("CesiumMan.gltf")])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["vertex_count"], 3273);
    assert_eq!(v["triangle_count"], 4672);
    assert_eq!(v["clips"][0]["duration"], 2.0);
    // The LBS path and why (issue 11). CesiumMan's 54 sets fill the
    // grouped blocks (3,273 vertices in blocks of 8) and come in runs of
    // about 3, so it takes the grouped path.
    let p = &v["lbs_path"];
    println!("{p}");
    assert_eq!(p["joint_sets"], 54, "{p}");
    assert!(p["mean_run"].as_f64().unwrap() > 2.0, "{p}");
    assert_eq!(p["path"], "grouped", "{p}");
    assert!(p["why"].as_str().unwrap().contains("54 joint sets"), "{p}");
    assert!(
        v["joints"]
            .as_array()
            .unwrap()
            .iter()
            .all(|j| j["node"].is_u64())
    );
}

#[test]
fn deform_by_clip_writes_the_core_result_in_every_format() {
    let tmp = scratch();
    let rig = import(
        &std::fs::read(fixture("RiggedFigure.gltf")).unwrap(),
        &ImportLimits::default(),
    )
    .unwrap();
    let mut pose = Pose::for_skeleton(rig.mesh.skeleton());
    rig.clips[0].sample_into(0.6, Wrap::Clamp, &mut pose);
    let mut want = Frame::new(rig.mesh.vertex_count(), true);
    deform(
        &rig.mesh,
        &pose,
        Method::Dqs,
        &mut JointCache::new(rig.mesh.skeleton()),
        &mut want,
    )
    .unwrap();

    let f = tmp.path().join("figure.skw");
    let status = bin()
        .args([
            "deform",
            "--rig",
            &fixture("RiggedFigure.gltf"),
            "--animation",
            "0",
            "--time",
            "0.6",
        ])
        .args(["--method", "dqs", "--normals", "--format", "frame", "--out"])
        .arg(&f)
        .status()
        .unwrap();
    assert!(status.success());
    let d = frame::decode(&std::fs::read(&f).unwrap()).unwrap();
    assert_eq!(d.seq, 0);
    assert_eq!(d.positions, want.positions());
    assert_eq!(d.normals.as_deref(), want.normals());

    let j = tmp.path().join("figure.json");
    let status = bin()
        .args([
            "deform",
            "--rig",
            &fixture("RiggedFigure.gltf"),
            "--animation",
            "animation_0",
            "--time",
            "0.6",
        ])
        .args(["--method", "dqs", "--format", "json", "--out"])
        .arg(&j)
        .status()
        .unwrap();
    assert!(status.success());
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&j).unwrap()).unwrap();
    let flat: Vec<f32> = v["positions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    assert_eq!(
        flat,
        want.positions()
            .iter()
            .flatten()
            .copied()
            .collect::<Vec<_>>()
    );
    assert!(v.get("normals").is_none());

    let g = tmp.path().join("figure.glb");
    let status = bin()
        .args([
            "deform",
            "--rig",
            &fixture("RiggedFigure.gltf"),
            "--animation",
            "0",
            "--time",
            "0.6",
            "--format",
            "glb",
            "--out",
        ])
        .arg(&g)
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(&std::fs::read(&g).unwrap()[..4], b"glTF");
}

#[test]
fn deform_by_layers_is_the_slerp_from_rest_at_the_layer_weight() {
    let tmp = scratch();
    let rig = import(
        &std::fs::read(fixture("RiggedFigure.gltf")).unwrap(),
        &ImportLimits::default(),
    )
    .unwrap();
    let skel = rig.mesh.skeleton();
    let mut sampled = Pose::for_skeleton(skel);
    rig.clips[0].sample_into(0.6, Wrap::Clamp, &mut sampled);
    // A third of the way from rest, every component written out.
    let mut pose = Pose::for_skeleton(skel);
    for j in skel.joints() {
        let (rest, to) = (skel.rest(j), sampled.joint(j).apply(skel.rest(j)));
        let q = rest.rotation.slerp(to.rotation, 1.0 / 3.0);
        *pose.joint_mut(j) = skinwire::skin::pose::JointPose {
            rotation: Some(skinwire::skin::UnitQuat::new(q.to_array()).unwrap()),
            delta_rotation: None,
            translation: Some(rest.translation.lerp(to.translation, 1.0 / 3.0)),
            scale: Some(rest.scale.lerp(to.scale, 1.0 / 3.0)),
        };
    }
    let mut want = Frame::new(rig.mesh.vertex_count(), false);
    deform(
        &rig.mesh,
        &pose,
        Method::Lbs,
        &mut JointCache::new(skel),
        &mut want,
    )
    .unwrap();
    let layers = tmp.path().join("layers.json");
    std::fs::write(
        &layers,
        r#"[{"clip": 0, "time": 0.6, "weight": 0.3333333}]"#,
    )
    .unwrap();
    let f = tmp.path().join("layered.skw");
    let status = bin()
        .args(["deform", "--rig", &fixture("RiggedFigure.gltf"), "--layers"])
        .arg(&layers)
        .arg("--out")
        .arg(&f)
        .status()
        .unwrap();
    assert!(status.success());
    let d = frame::decode(&std::fs::read(&f).unwrap()).unwrap();
    let v3 = |p: &[f32; 3]| glam::Vec3::from(*p);
    let (lo, hi) = want.positions().iter().fold(
        (glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY),
        |(lo, hi), p| (lo.min(v3(p)), hi.max(v3(p))),
    );
    let err = d
        .positions
        .iter()
        .zip(want.positions())
        .map(|(a, b)| v3(a).distance(v3(b)))
        .fold(0.0, f32::max)
        / lo.distance(hi);
    assert!(err < 1e-5, "{err:e} of the diagonal");
}

#[test]
fn deform_by_pose_with_bones_blending_config() {
    let tmp = scratch();
    let pose = tmp.path().join("pose.json");
    std::fs::write(
        &pose,
        r#"{"joints": {"node_3": {"delta_rotation": [0, 0.7071068, 0, 0.7071068]}}}"#,
    )
    .unwrap();
    let cfg = tmp.path().join("bb.json");
    std::fs::write(
        &cfg,
        r#"{"binding": "geometric", "joints": [{"joint": "node_2", "t_min": -0.5, "t_max": 0.5}]}"#,
    )
    .unwrap();
    let out = tmp.path().join("bb.skw");
    let o = bin()
        .args(["deform", "--rig", &fixture("RiggedSimple.glb"), "--pose"])
        .arg(&pose)
        .args(["--method", "bones_blending", "--bones-blending"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        frame::decode(&std::fs::read(&out).unwrap())
            .unwrap()
            .positions
            .len(),
        96
    );
}

#[test]
fn errors_are_one_line_on_stderr_with_a_failure_code() {
    let tmp = scratch();
    let bad_morph = tmp.path().join("bad-morph.json");
    std::fs::write(&bad_morph, r#"{"morph": {"0": {"smile": 1.0}}}"#).unwrap();
    let bad_layers = tmp.path().join("bad-layers.json");
    std::fs::write(&bad_layers, r#"[{"clip": 0, "mask": ["elbow"]}]"#).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["inspect".into(), fixture("bad/external-uri.gltf")],
            "refers to external file",
        ),
        (
            vec!["inspect".into(), "/no/such/file.glb".into()],
            "No such file",
        ),
        (
            vec![
                "deform".into(),
                "--rig".into(),
                fixture("SimpleSkin.gltf"),
                "--animation".into(),
                "walk".into(),
                "--time".into(),
                "1".into(),
                "--out".into(),
                tmp.path().join("x").display().to_string(),
            ],
            "no clip \"walk\"",
        ),
        (
            vec![
                "deform".into(),
                "--rig".into(),
                fixture("SimpleMorph.gltf"),
                "--pose".into(),
                bad_morph.display().to_string(),
                "--out".into(),
                tmp.path().join("y").display().to_string(),
            ],
            "morph \"0\": no target \"smile\"",
        ),
        (
            vec![
                "deform".into(),
                "--rig".into(),
                fixture("RiggedSimple.glb"),
                "--layers".into(),
                bad_layers.display().to_string(),
                "--out".into(),
                tmp.path().join("z").display().to_string(),
            ],
            "layer 0: mask: ",
        ),
    ];
    for (args, needle) in cases {
        let o = bin().args(&args).output().unwrap();
        assert!(!o.status.success(), "{args:?}");
        let err = String::from_utf8(o.stderr).unwrap();
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(
            err.starts_with("skinwire: ") && err.contains(needle),
            "{err}"
        );
    }
}

/// The arm as a GLB file, for the subdivide and analyze commands.
fn arm_file(dir: &std::path::Path) -> std::path::PathBuf {
    let p = dir.join("arm.glb");
    let rig = skinwire::procedural::paper_arm(skinwire::procedural::paper_arm_spec()).unwrap();
    std::fs::write(&p, skinwire::rig::export::rig_glb(&rig)).unwrap();
    p
}

#[test]
fn subdivide_writes_a_rig_that_imports_with_the_counts_it_prints() {
    let tmp = scratch();
    let arm = arm_file(tmp.path());
    let out_glb = tmp.path().join("arm-1x4.glb");
    let out = bin()
        .args(["subdivide", "--rig"])
        .arg(&arm)
        .args([
            "--joints", "elbow", "--scheme", "1:4", "--levels", "2", "--out",
        ])
        .arg(&out_glb)
        .output()
        .unwrap();
    let d = json_of(&out);
    assert_eq!(d["levels"], 2);
    assert_eq!(d["triangles_before"], 216);
    let rig = import(&std::fs::read(&out_glb).unwrap(), &ImportLimits::default()).unwrap();
    assert_eq!(d["triangles_after"], rig.triangle_count());
    assert_eq!(d["vertices_after"], rig.mesh.vertex_count());
    // Adaptive, with a pose file, and joints by index.
    let pose = tmp.path().join("bend.json");
    let (s, c) = (0.8f32.sin(), 0.8f32.cos());
    std::fs::write(
        &pose,
        format!(r#"{{"joints": {{"1": {{"delta_rotation": [0, 0, {s}, {c}]}}}}}}"#),
    )
    .unwrap();
    let out = bin()
        .args(["subdivide", "--rig"])
        .arg(&arm)
        .args([
            "--joints",
            "1",
            "--adaptive",
            "20",
            "--method",
            "lbs",
            "--pose",
        ])
        .arg(&pose)
        .arg("--out")
        .arg(&out_glb)
        .output()
        .unwrap();
    let d = json_of(&out);
    assert_eq!(d["mode"], "adaptive");
    // Errors: one line, non-zero exit.
    for args in [
        vec!["--joints", "knee", "--levels", "1"],
        vec!["--joints", "elbow", "--levels", "5"],
        vec!["--joints", "elbow", "--scheme", "2:7"],
    ] {
        let out = bin()
            .args(["subdivide", "--rig"])
            .arg(&arm)
            .args(&args)
            .arg("--out")
            .arg(tmp.path().join("never.glb"))
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    }
}

#[test]
fn analyze_prints_the_metrics_the_api_answers() {
    let tmp = scratch();
    let arm = arm_file(tmp.path());
    let pose = tmp.path().join("twist.json");
    std::fs::write(
        &pose,
        r#"{"joints": {"elbow": {"delta_rotation": [1, 0, 0, 0]}}}"#,
    )
    .unwrap();
    let out = bin()
        .args(["analyze", "--rig"])
        .arg(&arm)
        .arg("--pose")
        .arg(&pose)
        .args(["--methods", "lbs,bones-blending", "--joints", "elbow"])
        .output()
        .unwrap();
    let a = json_of(&out);
    assert_eq!(a["connected_by"], "dominant");
    assert_eq!(a["methods"][0]["method"], "lbs");
    assert_eq!(a["methods"][1]["method"], "bones_blending");
    // Without a configuration the elbow's vertices are those it dominates,
    // x > 4; the nearest ring (x = 5) has weights ¼, ¾, so a 180° twist puts
    // it at |¼ − ¾| = ½ of its radius under LBS. Bones blending keeps it.
    let axis = |m: usize| {
        a["methods"][m]["joints"][0]["axis_ratio"]["min"]
            .as_f64()
            .unwrap()
    };
    assert!((axis(0) - 0.5).abs() < 1e-5, "{}", axis(0));
    assert!((axis(1) - 1.0).abs() < 1e-5, "{}", axis(1));
    let bb = a["methods"][1]["joints"][0]["distance_change"]["max"]
        .as_f64()
        .unwrap();
    assert!(bb < 1e-4, "{bb}");
    let out = bin()
        .args(["analyze", "--rig"])
        .arg(&arm)
        .args(["--joints", "elbow"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--pose"));
}

/// Issue 11: the bench reports, per mesh, the path it takes: per-vertex on
/// uniform random weights with four influences, grouped on the chain;
/// every row agrees with the reference (the bench fails otherwise). How
/// fast each is, is the bench's to say (docs/benchmarks.md), not a test's.
#[test]
fn bench_reports_the_path_each_mesh_takes() {
    let out = bin()
        .args([
            "bench",
            "--vertices",
            "20000",
            "--threads",
            "1",
            "--min-ms",
            "30",
            "--meshes",
            "random,chain",
            "--json",
        ])
        .output()
        .unwrap();
    let v = json_of(&out);
    let rows = v["meshes"].as_array().unwrap();
    let find = |mesh: &str, path: &str| {
        rows.iter()
            .find(|r| {
                r["mesh"] == mesh
                    && r["method"] == "lbs"
                    && r["influences"] == 4
                    && r["normals"] == false
                    && r["path"] == path
            })
            .unwrap_or_else(|| panic!("no {mesh} {path} row"))
    };
    let (grouped, per_vertex) = (find("random", "grouped"), find("random", "per_vertex"));
    println!("random K=4: grouped {grouped}\nper-vertex {per_vertex}");
    assert_eq!(per_vertex["chosen"], true);
    assert_eq!(grouped["chosen"], false);
    assert_eq!(find("chain", "grouped")["chosen"], true);
    assert!(
        rows.iter()
            .all(|r| r["max_rel_error"].as_f64().unwrap() < 1e-4)
    );
    // `cor` rows on both kinds, with and without normals, each checked
    // against the scalar formula like the others (the bench fails if not).
    for mesh in ["random", "chain"] {
        for normals in [false, true] {
            assert!(
                rows.iter().any(|r| r["mesh"] == mesh
                    && r["method"] == "cor"
                    && r["influences"] == 4
                    && r["normals"] == normals),
                "no {mesh} cor row (normals {normals})"
            );
        }
    }
    // The precompute rows: both 100k meshes, most vertices with a center.
    let centers = v["centers"].as_array().unwrap();
    assert_eq!(centers.len(), 2, "{centers:?}");
    for c in centers {
        let (with, n) = (
            c["with_center"].as_u64().unwrap(),
            c["vertices"].as_u64().unwrap(),
        );
        println!("precompute {c}");
        assert!(with > 0 && with <= n, "{c}");
    }
}
