//! The skin-quality metrics on analytic shapes (issue 9): a flat strip has
//! curvature 0, a regular prism its known dihedral angle, a closed prism its
//! known volume; percentiles by rank; distance and axis measures on the
//! arm's 180° twist (LBS collapses, bones blending keeps the radius).

use glam::Quat;
use skinwire::analyze::analyze;
use skinwire::procedural::{arm, paper_arm, paper_arm_spec};
use skinwire::skin::MethodKind;
use skinwire::skin::curvature::triangle_curvatures;
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::quality::{Stats, area, is_closed, signed_volume};
use skinwire::skin::{BindingMode, BonesBlendingBinding, BonesBlendingConfig, Pose};

/// A flat strip of `n` quads in the z = 0 plane.
fn strip(n: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let mut p = Vec::new();
    for i in 0..=n {
        p.push([i as f32, 0.0, 0.0]);
        p.push([i as f32, 1.0, 0.0]);
    }
    let mut t = Vec::new();
    for i in 0..n {
        let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
        t.push([a, c, d]);
        t.push([a, d, b]);
    }
    (p, t)
}

/// A closed regular `n`-gon prism of radius `r` and length `h` along X,
/// capped by fans, wound outwards.
fn prism(n: u32, r: f32, h: f32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let mut p = Vec::new();
    for end in [0.0, h] {
        for k in 0..n {
            let a = std::f32::consts::TAU * k as f32 / n as f32;
            p.push([end, r * a.cos(), r * a.sin()]);
        }
    }
    p.push([0.0, 0.0, 0.0]);
    p.push([h, 0.0, 0.0]);
    let (c0, c1) = (2 * n, 2 * n + 1);
    let mut t = Vec::new();
    for k in 0..n {
        let k1 = (k + 1) % n;
        t.push([k, k1, n + k1]);
        t.push([k, n + k1, n + k]);
        t.push([c0, k1, k]);
        t.push([c1, n + k, n + k1]);
    }
    (p, t)
}

#[test]
fn a_flat_strip_has_no_curvature_and_is_open() {
    let (p, t) = strip(6);
    let c = triangle_curvatures(&p, &t, &skinwire::skin::Cancel::never()).unwrap();
    assert!(c.iter().all(|&x| x.abs() < 1e-6), "{c:?}");
    assert!(!is_closed(&t));
    assert!((area(&p, &t) - 6.0).abs() < 1e-9);
}

#[test]
fn a_regular_prism_has_its_dihedral_angle_and_volume() {
    for n in [6u32, 12, 16] {
        let (r, h) = (0.5f32, 8.0f32);
        let (p, t) = prism(n, r, h);
        assert!(is_closed(&t), "the prism is closed");
        // Side faces meet at 2π/n between their normals; a side face and a
        // cap meet at 90°. The largest angle of a side face is the cap's.
        let c = triangle_curvatures(&p, &t, &skinwire::skin::Cancel::never()).unwrap();
        let side_quad = 2.0 * std::f32::consts::PI / n as f32;
        // Triangle 0 is a side triangle touching the first cap: 90°.
        assert!(
            (c[0] - std::f32::consts::FRAC_PI_2).abs() < 1e-5,
            "{}",
            c[0]
        );
        // A cap triangle's neighbours: two cap triangles (0°) and a side (90°).
        assert!((c[2] - std::f32::consts::FRAC_PI_2).abs() < 1e-5);
        // Without caps, every side triangle's largest angle is 2π/n.
        let sides: Vec<[u32; 3]> = t
            .iter()
            .copied()
            .filter(|tri| tri.iter().all(|&v| v < 2 * n))
            .collect();
        let cs = triangle_curvatures(&p, &sides, &skinwire::skin::Cancel::never()).unwrap();
        for x in &cs {
            assert!((x - side_quad).abs() < 1e-5, "n={n}: {x} vs {side_quad}");
        }
        // Volume: the n-gon's area ½ n r² sin(2π/n) times the length.
        let expected = 0.5
            * f64::from(n)
            * f64::from(r * r)
            * (2.0 * std::f64::consts::PI / f64::from(n)).sin()
            * f64::from(h);
        let v = signed_volume(&p, &t);
        assert!(
            (v - expected).abs() < 1e-5 * expected,
            "n={n}: {v} vs {expected}"
        );
        // Reversed winding gives the negative volume.
        let flipped: Vec<[u32; 3]> = t.iter().map(|x| [x[0], x[2], x[1]]).collect();
        assert!((signed_volume(&p, &flipped) + expected).abs() < 1e-5 * expected);
    }
}

#[test]
fn stats_take_the_nearest_rank_percentile() {
    let s = Stats::of((1..=100).map(|x| x as f32)).unwrap();
    assert_eq!((s.max, s.p95), (100.0, 95.0));
    assert!((s.mean - 50.5).abs() < 1e-6);
    let s = Stats::of([3.0, 1.0, 2.0]).unwrap();
    assert_eq!(s.p95, 3.0);
    assert!(Stats::of(std::iter::empty()).is_none());
}

#[test]
fn the_arms_twist_collapses_lbs_and_keeps_bones_blending() {
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let skel = rig.mesh.skeleton();
    let cfg = BonesBlendingConfig {
        mode: BindingMode::Weights,
        joints: Vec::new(),
    };
    let binding = BonesBlendingBinding::build(&rig.mesh, &cfg).unwrap();
    let mut pose = Pose::for_skeleton(skel);
    pose.set_raw(
        skel,
        "elbow",
        &RawJointPose {
            delta_rotation: Some(Quat::from_rotation_x(std::f32::consts::PI).to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    let elbow = skel.index(arm::ELBOW).unwrap();
    let a = analyze(
        &rig,
        &binding,
        Some(&binding),
        &pose,
        &[
            MethodKind::Lbs,
            MethodKind::BonesBlending,
            MethodKind::Rigid,
        ],
        &[elbow],
        &skinwire::skin::Cancel::never(),
    )
    .unwrap();
    assert!(a.closed);
    assert_eq!(a.connected_by, "bones_blending");
    let [lbs, bb, rigid] = [&a.methods[0], &a.methods[1], &a.methods[2]];
    // Rings 3, 4, 5 are bound: 36 vertices, 48 triangles between them.
    assert_eq!(lbs.joints[0].vertices, 36);
    assert_eq!(lbs.joints[0].triangles, 48);
    // LBS: the elbow ring (weights ½, ½) lands on the axis; its distance to
    // the joint goes from r to 0, a relative change of 1.
    let l = &lbs.joints[0];
    assert!(l.axis_ratio.unwrap().min < 1e-5, "{:?}", l.axis_ratio);
    assert!((l.distance_change.unwrap().max - 1.0).abs() < 1e-5);
    // Bones blending rotates each bound vertex about the bone: radius kept.
    let b = &bb.joints[0];
    assert!(
        (b.axis_ratio.unwrap().min - 1.0).abs() < 1e-5,
        "{:?}",
        b.axis_ratio
    );
    assert!(b.distance_change.unwrap().max < 1e-5);
    // Rigid skinning also keeps distances: each vertex follows one joint.
    assert!(rigid.joints[0].distance_change.unwrap().max < 1e-5);
    // Volume: LBS loses it (the collapsed waist), bones blending keeps most.
    let (lv, bv) = (lbs.volume.unwrap().ratio, bb.volume.unwrap().ratio);
    println!("volume ratio under the 180° twist: LBS {lv:.3}, bones blending {bv:.3}");
    assert!(lv < 0.8 && bv > 0.95, "{lv} {bv}");
    // At rest the volume is the capped 12-gon prism's.
    let expected = 0.5 * 12.0 * 0.25 * (std::f64::consts::TAU / 12.0).sin() * 8.0;
    assert!((lbs.volume.unwrap().rest - expected).abs() < 1e-5 * expected);
    // The rest curvature of the bound band is the 12-gon's 30°.
    let rest = l.rest_curvature_deg.unwrap();
    assert!((rest.max - 30.0).abs() < 1e-3, "{rest:?}");
}
