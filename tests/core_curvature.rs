//! The paper's curvature metric on the bent cylinder arm: where the linear
//! `t` creases the skin (the edges of the blend region) and how much the
//! smoothstep curve removes (issue 2, "non-linear t").

use glam::Quat;
use skinwire::procedural::{ArmSpec, arm, cylinder_arm, cylinder_arm_triangles};
use skinwire::skin::curvature::{mesh_curvature, triangle_curvatures};
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{
    BindingMode, BonesBlendingBinding, BonesBlendingConfig, JointConfig, Method, Pose, TCurve,
    reference,
};

/// A flat strip folded along a line: the two triangles on either side have
/// normals at the fold angle, which is their curvature.
#[test]
fn curvature_of_a_fold_is_the_fold_angle() {
    let a = 0.6f32;
    let positions = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [-a.cos(), 0.0, a.sin()],
    ];
    // Triangle 0 in the z = 0 plane; triangle 1 shares edge 0–2, tilted by a.
    let tris = [[0, 1, 2], [0, 2, 3]];
    let c = triangle_curvatures(&positions, &tris, &skinwire::skin::Cancel::never()).unwrap();
    assert!((c[0] - a).abs() < 1e-5 && (c[1] - a).abs() < 1e-5, "{c:?}");
    assert_eq!(
        mesh_curvature(&positions, &tris, |t| t[2] == 2 && t[1] == 1).unwrap(),
        c[0]
    );
}

#[test]
fn smoothstep_removes_the_crease_at_the_blend_edges() {
    let spec = ArmSpec {
        rings: 161,
        segments: 32,
        ..ArmSpec::default()
    };
    let mesh = cylinder_arm(spec).unwrap();
    let tris = cylinder_arm_triangles(spec);
    let skel = mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    pose.set_raw(
        skel,
        "elbow",
        &RawJointPose {
            delta_rotation: Some(Quat::from_rotation_z(std::f32::consts::FRAC_PI_2).to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    let (t_min, t_max) = (-1.2, 1.2);
    let l = spec.bone_length;
    // One ring spacing: "near" an x means within a ring and a half of it.
    let ring_dx = 2.0 * l / (spec.rings - 1) as f32;
    let x_of = |v: u32| mesh.positions()[v as usize][0];
    let near = |t: &[u32; 3], x: f32| t.iter().all(|&v| (x_of(v) - x).abs() <= 1.5 * ring_dx);
    let elbow = |t: &[u32; 3]| t.iter().all(|&v| (x_of(v) - l).abs() <= 1.3);
    let mut results = Vec::new();
    for curve in [TCurve::Linear, TCurve::Smoothstep] {
        let cfg = BonesBlendingConfig {
            mode: BindingMode::Geometric,
            joints: vec![JointConfig {
                joint: skel.index(arm::ELBOW).unwrap(),
                t_min: Some(t_min),
                t_max: Some(t_max),
                child: None,
                curve,
            }],
        };
        let binding = BonesBlendingBinding::build(&mesh, &cfg).unwrap();
        let out = reference::deform(&mesh, &pose, Method::BonesBlending(&binding), false).unwrap();
        let edge = mesh_curvature(&out.positions, &tris, |t| {
            near(t, l + t_min) || near(t, l + t_max)
        })
        .unwrap();
        let overall = mesh_curvature(&out.positions, &tris, elbow).unwrap();
        println!(
            "{curve:?}: curvature at the blend-region edges {:.2}°, over the elbow region {:.2}°",
            edge.to_degrees(),
            overall.to_degrees()
        );
        results.push((edge, overall));
    }
    let lbs = reference::deform(&mesh, &pose, Method::Lbs, false).unwrap();
    println!(
        "LBS: curvature over the elbow region {:.2}°",
        mesh_curvature(&lbs.positions, &tris, elbow)
            .unwrap()
            .to_degrees()
    );
    let (lin, smooth) = (results[0], results[1]);
    // The cylinder's own facets meet at 360°/segments around each ring: the
    // floor of any curvature on this mesh.
    let facet = std::f32::consts::TAU / spec.segments as f32;
    // Linear t starts rotating the ring at t_min at full rate, about the
    // elbow |t_min| away: the skin's slope jumps there by
    // atan(|t_min| · φ / (t_max − t_min)), a crease no finer mesh removes.
    let jump = (t_min.abs() * std::f32::consts::FRAC_PI_2 / (t_max - t_min)).atan();
    assert!(
        lin.0 >= jump,
        "linear edge crease {:.2}° below the slope jump {:.2}°",
        lin.0.to_degrees(),
        jump.to_degrees()
    );
    // Smoothstep starts and stops at zero rate: at the edges only the
    // facets' own angle is left.
    assert!(
        smooth.0 < facet + 0.5f32.to_radians(),
        "smoothstep edge {:.2}° vs facet {:.2}°",
        smooth.0.to_degrees(),
        facet.to_degrees()
    );
    assert!(smooth.1 < lin.1);
}
