//! `skinwire report` on the built-in arm (issue 9): the paper's Fig. 8
//! claim (bones blending keeps the radius under a 180° twist, LBS
//! collapses it), the Fig. 9 ordering as measured, so that a change in it
//! shows, and the files the CLI writes.

use std::process::Command;
use std::time::Duration;

use skinwire::procedural::{paper_arm, paper_arm_spec};
use skinwire::report::{Variant, experiments, fig9_ordering, mean_curvature};

#[test]
fn the_arms_experiments_show_what_the_report_says() {
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let e = experiments(&rig, "elbow", Duration::from_millis(20)).unwrap();
    let get = |v: Variant| *e.fig8.iter().find(|m| m.variant == v).unwrap();
    // Fig. 8: LBS pulls the elbow ring onto the axis; bones blending and
    // DQS keep every vertex at the radius, on either mesh.
    assert!(get(Variant::Lbs).axis_min < 1e-4);
    for v in [
        Variant::BonesBlending,
        Variant::BonesBlending1x4,
        Variant::Dqs,
        Variant::Cor,
    ] {
        assert!(
            (get(v).axis_min - 1.0).abs() < 1e-4,
            "{v:?}: {}",
            get(v).axis_min
        );
        assert!(get(v).distance_change_max < 1e-4);
    }
    assert!(get(Variant::Lbs).volume_ratio.unwrap() < 0.7);
    assert!(get(Variant::BonesBlending).volume_ratio.unwrap() > 0.95);
    // Centers of rotation keep the closed arm's volume within 2% (issue
    // 29's goal) where LBS loses a third.
    let cor_volume = get(Variant::Cor).volume_ratio.unwrap();
    assert!(
        (cor_volume - 1.0).abs() <= 0.02,
        "cor keeps {cor_volume} of the volume"
    );
    // 1:4 shows the smooth twist bones blending computes: lower curvature.
    assert!(
        get(Variant::BonesBlending1x4).curvature_deg < get(Variant::BonesBlending).curvature_deg
    );

    // Fig. 9: every curve starts at the 12-gon's 30° at rest.
    for (v, pts) in &e.fig9 {
        assert_eq!(pts.len(), 28, "{v:?}");
        assert!((pts[0].1 - 30.0).abs() < 1e-3, "{v:?} at 0°: {}", pts[0].1);
    }
    // The ordering measured on this arm (mean curvature over 0–135°),
    // smoothest first. On the coarse mesh smoothstep concentrates the bend
    // in the middle of the blend region and is worse than linear; on the
    // 1:4 mesh both improve, linear most. Centers of rotation bend this
    // 12-gon with more crease than DQS (its points follow LBS's
    // translation at the center), less than LBS.
    let order = fig9_ordering(&e);
    for v in &order {
        println!("{:>36}: {:.2}°", v.label(), mean_curvature(&e, *v));
    }
    assert_eq!(
        order,
        vec![
            Variant::BonesBlending1x4,
            Variant::Smoothstep1x4,
            Variant::BonesBlending,
            Variant::Dqs,
            Variant::Cor,
            Variant::Smoothstep,
            Variant::Lbs,
        ]
    );
    // At 135° LBS is the worst by far.
    let at = |v: Variant| e.fig9.iter().find(|(w, _)| *w == v).unwrap().1[27].1;
    assert!(at(Variant::Lbs) > 1.5 * at(Variant::BonesBlending));

    // Tables 1–2: the 1:4 mesh is larger, and both methods were timed.
    assert_eq!(e.sizes[0], (110, 216));
    assert!(e.sizes[1].0 > e.sizes[0].0 && e.sizes[1].1 > e.sizes[0].1);
    for r in &e.tables {
        assert!(r.lbs_us > 0.0 && r.bb_us > 0.0, "{r:?}");
    }
    // Fig. 11: bones blending keeps distances to the joint; LBS does not.
    let f = |v: Variant| *e.fig11.iter().find(|m| m.variant == v).unwrap();
    assert!(f(Variant::BonesBlending).distance_change_max < 1e-4);
    assert!(f(Variant::Lbs).distance_change_max > 0.1);
}

#[test]
fn the_cli_writes_the_report_its_csvs_plots_and_glbs() {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    let out = Command::new(env!("CARGO_BIN_EXE_skinwire"))
        .args(["report", "--timing", "20ms", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "report.md",
        "fig8.csv",
        "fig8.svg",
        "fig9.csv",
        "fig9.svg",
        "tables.csv",
        "tables.svg",
        "fig11.csv",
        "fig11.svg",
        "fig8-lbs.glb",
        "fig8-bones_blending_1x4.glb",
        "fig11-bones_blending.glb",
    ] {
        let bytes = std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(!bytes.is_empty(), "{f} is empty");
        if f.ends_with(".svg") {
            let s = String::from_utf8(bytes.clone()).unwrap();
            assert!(
                s.starts_with("<svg") && s.trim_end().ends_with("</svg>"),
                "{f}"
            );
            assert!(
                s.contains("<polyline") || s.contains("<rect"),
                "{f} draws nothing"
            );
        }
        if f.ends_with(".glb") {
            assert_eq!(&bytes[..4], b"glTF", "{f}");
        }
    }
    let csv = std::fs::read_to_string(dir.join("fig9.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap().split(',').count(), 8);
    assert_eq!(lines.count(), 28);
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for heading in ["## Fig. 8", "## Fig. 9", "## Tables 1 and 2", "## Fig. 11"] {
        assert!(md.contains(heading), "{heading}");
    }
    // A joint the rig lacks is an error with its name.
    let bad = Command::new(env!("CARGO_BIN_EXE_skinwire"))
        .args(["report", "--joint", "knee", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("knee"));
}

/// A real rig whose weights blend no whole triangle at the joint is studied
/// by the dominant-joint rule instead of failing, and the report says so.
#[test]
fn a_fixture_with_sharp_weights_is_studied_by_dominant_joint() {
    let path = format!(
        "{}/tests/fixtures/RiggedSimple.glb",
        env!("CARGO_MANIFEST_DIR")
    );
    let rig = skinwire::rig::import(
        &std::fs::read(path).unwrap(),
        &skinwire::rig::ImportLimits::default(),
    )
    .unwrap();
    let e = experiments(&rig, "node_2", Duration::from_millis(5)).unwrap();
    assert!(!e.connected_by_binding);
    assert!(
        e.sizes[1].1 > e.sizes[0].1,
        "the 1:4 mesh is finer: {:?}",
        e.sizes
    );
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    skinwire::report::write(&e, "RiggedSimple", dir).unwrap();
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("dominant joint decides"), "{md}");
    // A joint without one child cannot be studied: a clear error.
    let e = experiments(&rig, "node_3", Duration::from_millis(5)).unwrap_err();
    assert!(e.to_string().contains("children"), "{e}");
}
