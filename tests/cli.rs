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

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("skinwire-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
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

    let f = tmp("figure.skw");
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

    let j = tmp("figure.json");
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

    let g = tmp("figure.glb");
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
fn deform_by_pose_with_bones_blending_config() {
    let pose = tmp("pose.json");
    std::fs::write(
        &pose,
        r#"{"joints": {"node_3": {"delta_rotation": [0, 0.7071068, 0, 0.7071068]}}}"#,
    )
    .unwrap();
    let cfg = tmp("bb.json");
    std::fs::write(
        &cfg,
        r#"{"binding": "geometric", "joints": [{"joint": "node_2", "t_min": -0.5, "t_max": 0.5}]}"#,
    )
    .unwrap();
    let out = tmp("bb.skw");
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
                tmp("x").display().to_string(),
            ],
            "no clip \"walk\"",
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
