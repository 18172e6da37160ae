//! The skinning core against analytic expectations (issue 2, tests 1–4, 6, 8).

use crate::common;

use common::{all_impls, max_dist};
use glam::{Mat4, Quat, Vec3};
use skinwire::procedural::{ArmSpec, arm, bench_mesh, cylinder_arm};
use skinwire::skin::bones_blending::{BonesBlendingBinding, BonesBlendingConfig, JointConfig};
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::skeleton::{JointDesc, Transform};
use skinwire::skin::{
    BindingMode, Frame, Influences, JointCache, Method, Pose, QuatError, Skeleton, SkinError,
    SkinnedMesh, TCurve, deform, reference,
};

fn weights_binding(mesh: &SkinnedMesh) -> BonesBlendingBinding {
    BonesBlendingBinding::build(mesh, &BonesBlendingConfig::default()).expect("weights binding")
}

fn geometric_binding(mesh: &SkinnedMesh, joint: usize) -> BonesBlendingBinding {
    let cfg = BonesBlendingConfig {
        mode: BindingMode::Geometric,
        joints: vec![JointConfig {
            joint: mesh.skeleton().index(joint).unwrap(),
            t_min: None,
            t_max: None,
            child: None,
            curve: TCurve::Linear,
        }],
    };
    BonesBlendingBinding::build(mesh, &cfg).expect("geometric binding")
}

fn meshes() -> Vec<(&'static str, SkinnedMesh)> {
    vec![
        ("arm", cylinder_arm(ArmSpec::default()).unwrap()),
        ("chain-4", bench_mesh(3000, 8, 4).unwrap()),
        ("chain-2", bench_mesh(1000, 5, 2).unwrap()),
    ]
}

/// Issue 2, test 1: the identity pose returns the bind positions for every
/// method (within 1e-6 per unit of distance from the origin: f32 rounding of
/// `F·A^-1` is relative).
#[test]
fn identity_pose_returns_bind_positions() {
    for (name, mesh) in meshes() {
        let pose = Pose::for_skeleton(mesh.skeleton());
        let wb = weights_binding(&mesh);
        let gb = geometric_binding(&mesh, 1);
        let methods = [
            Method::Rigid,
            Method::Lbs,
            Method::Dqs,
            Method::BonesBlending(&wb),
            Method::BonesBlending(&gb),
        ];
        for m in methods {
            for (label, pos, nrm) in all_impls(&mesh, &pose, m, true) {
                for (v, (p, q)) in pos.iter().zip(mesh.positions()).enumerate() {
                    let err = Vec3::from_array(*p).distance(Vec3::from_array(*q));
                    let tol = 1e-6 * Vec3::from_array(*q).length().max(1.0);
                    assert!(err <= tol, "{name} {label}: vertex {v} moved by {err:e}");
                }
                let nrm = nrm.unwrap();
                let nerr = max_dist(&nrm, mesh.normals().unwrap());
                assert!(nerr < 1e-5, "{name} {label}: normals moved by {nerr:e}");
            }
        }
    }
}

/// Issue 2, test 2: a rotation plus translation of the root moves the whole
/// mesh rigidly, for every method.
#[test]
fn root_motion_moves_mesh_rigidly() {
    let q = Quat::from_axis_angle(Vec3::new(1.0, 2.0, -0.5).normalize(), 1.1);
    let t = Vec3::new(3.0, -2.0, 0.5);
    for (name, mesh) in meshes() {
        let skel = mesh.skeleton();
        let mut pose = Pose::for_skeleton(skel);
        let root_rest = *skel.rest(skel.index(0).unwrap());
        pose.set_raw(
            skel,
            "0",
            &RawJointPose {
                rotation: Some((q * root_rest.rotation).to_array()),
                translation: Some((t + q * root_rest.translation).to_array()),
                ..Default::default()
            },
        )
        .unwrap();
        // The root's rest transform is (T0, R0); the posed one is
        // (t + q·T0, q·R0), which is exactly `x ↦ q·x + t` applied after the rest.
        let wb = weights_binding(&mesh);
        for m in [
            Method::Rigid,
            Method::Lbs,
            Method::Dqs,
            Method::BonesBlending(&wb),
        ] {
            for (label, pos, nrm) in all_impls(&mesh, &pose, m, true) {
                for (v, p) in pos.iter().enumerate() {
                    let bind = Vec3::from_array(mesh.positions()[v]);
                    let want = q * bind + t;
                    let err = Vec3::from_array(*p).distance(want);
                    assert!(
                        err < 2e-5 * want.length().max(1.0),
                        "{name} {label}: vertex {v} off by {err:e}"
                    );
                    let n = Vec3::from_array(nrm.as_ref().unwrap()[v]);
                    let wn = q * Vec3::from_array(mesh.normals().unwrap()[v]);
                    assert!(n.distance(wn) < 1e-5, "{name} {label}: normal {v} off");
                }
            }
        }
    }
}

fn twist_pose(mesh: &SkinnedMesh, angle: f32) -> Pose {
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    pose.set_raw(
        mesh.skeleton(),
        "elbow",
        &RawJointPose {
            delta_rotation: Some(Quat::from_rotation_x(angle).to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    pose
}

fn axis_distance(p: [f32; 3]) -> f32 {
    Vec3::new(0.0, p[1], p[2]).length()
}

/// Issue 2, test 3: the paper's twisting-elbow problem (Figs. 4 and 8). A
/// 180° twist of the elbow about the arm's own axis. Every vertex starts at
/// distance `r` from the axis; any twist about the axis keeps it there, so
/// the reference distance is `r` for every vertex.
#[test]
fn elbow_twist_180_lbs_collapses_bones_blending_and_dqs_keep_radius() {
    let spec = ArmSpec::default();
    let mesh = cylinder_arm(spec).unwrap();
    let r = spec.radius;
    let pose = twist_pose(&mesh, std::f32::consts::PI);
    let binding = weights_binding(&mesh);
    assert!(binding.bound_vertices() > 0);

    let min_lbs = all_impls(&mesh, &pose, Method::Lbs, false)
        .into_iter()
        .map(|(label, pos, _)| {
            let m = pos
                .iter()
                .map(|p| axis_distance(*p))
                .fold(f32::INFINITY, f32::min);
            println!(
                "LBS {label}: min distance to the bone axis = {m:.3e} (r = {r}, {:.4}·r)",
                m / r
            );
            m
        })
        .fold(0.0, f32::max);
    assert!(
        min_lbs < 0.05 * r,
        "LBS should collapse the elbow ring, min distance {min_lbs}"
    );

    for (method, tol) in [(Method::BonesBlending(&binding), 1e-5), (Method::Dqs, 1e-4)] {
        for (label, pos, _) in all_impls(&mesh, &pose, method, false) {
            let worst = pos
                .iter()
                .map(|p| (axis_distance(*p) - r).abs() / r)
                .fold(0.0, f32::max);
            println!("{label}: max relative error of the distance to the axis = {worst:.3e}");
            assert!(
                worst < tol,
                "{label}: relative radius error {worst:e} >= {tol:e}"
            );
        }
    }
}

/// Issue 2, test 4: bones blending where every `t` is 0 or 1 equals rigid
/// skinning where each vertex follows the parent (t = 0) or the joint (t = 1).
#[test]
fn bones_blending_with_t_0_or_1_is_rigid() {
    let mesh = cylinder_arm(ArmSpec::default()).unwrap();
    let skel = mesh.skeleton();
    let elbow = skel.index(arm::ELBOW).unwrap();
    let mut assignments = Vec::new();
    let mut rigid_joint = Vec::new();
    for v in 0..mesh.vertex_count() {
        let t = if (v * 7919) % 3 == 0 { 0.0 } else { 1.0 };
        assignments.push((v, elbow, t));
        rigid_joint.push(if t == 0.0 { arm::SHOULDER } else { arm::ELBOW });
    }
    let binding = BonesBlendingBinding::from_assignments(&mesh, &assignments).unwrap();
    let rigid_mesh = SkinnedMesh::new(
        skel.clone(),
        mesh.positions().to_vec(),
        mesh.normals().map(<[_]>::to_vec),
        Influences::rigid(skel.len(), &rigid_joint).unwrap(),
    )
    .unwrap();
    let mut pose = twist_pose(&mesh, 2.0);
    pose.set_raw(
        skel,
        "shoulder",
        &RawJointPose {
            rotation: Some(Quat::from_rotation_y(0.7).to_array()),
            translation: Some([1.0, 2.0, 3.0]),
            ..Default::default()
        },
    )
    .unwrap();
    let want = reference::deform(&rigid_mesh, &pose, Method::Rigid, true).unwrap();
    for (label, pos, nrm) in all_impls(&mesh, &pose, Method::BonesBlending(&binding), true) {
        let e = max_dist(&pos, &want.positions);
        assert!(e < 1e-5, "{label}: {e:e} from rigid");
        let en = max_dist(nrm.as_ref().unwrap(), want.normals.as_ref().unwrap());
        assert!(en < 1e-5, "{label}: normals {en:e} from rigid");
    }
}

/// Issue 2, test 6: DQS with a single influence, and LBS with a single weight
/// of 1, equal rigid skinning; rigid is checked against `S(j)·v` built here.
#[test]
fn single_influence_dqs_and_lbs_equal_rigid() {
    let mesh = bench_mesh(2000, 6, 1).unwrap();
    let skel = mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    for j in 0..skel.len() {
        let q = Quat::from_euler(glam::EulerRot::XYZ, 0.3 * j as f32, -0.2, 0.5);
        pose.set_raw(
            skel,
            &j.to_string(),
            &RawJointPose {
                delta_rotation: Some(q.to_array()),
                ..Default::default()
            },
        )
        .unwrap();
    }
    // S(j) from first principles: F by explicit products, IBM = A^-1.
    let mut world = Vec::<Mat4>::new();
    let mut bind = Vec::<Mat4>::new();
    for j in skel.joints() {
        let rest = skel.rest(j).to_mat4();
        let local = rest * Mat4::from_quat(pose.joint(j).delta_rotation.unwrap().get());
        let (w, a) = match skel.parent(j) {
            Some(p) => (world[p.get()] * local, bind[p.get()] * rest),
            None => (local, rest),
        };
        world.push(w);
        bind.push(a);
    }
    let want: Vec<[f32; 3]> = (0..mesh.vertex_count())
        .map(|v| {
            let j = mesh.influences().dominant(v);
            (world[j] * bind[j].inverse())
                .transform_point3(Vec3::from_array(mesh.positions()[v]))
                .to_array()
        })
        .collect();
    for m in [Method::Rigid, Method::Lbs, Method::Dqs] {
        for (label, pos, _) in all_impls(&mesh, &pose, m, false) {
            let e = max_dist(&pos, &want);
            assert!(e < 1e-4, "{label}: {e:e} from S(j)·v");
        }
    }
}

/// Issue 2, test 8: every error path is a typed error, never a panic.
#[test]
fn error_paths_are_typed() {
    let mesh = cylinder_arm(ArmSpec::default()).unwrap();
    let skel = mesh.skeleton();
    // Influences built for a larger skeleton than the mesh's: the kernels
    // read joints unchecked, so the mesh refuses them (in the fixed rows,
    // and past them in a vertex of six influences).
    let twelve = bench_mesh(4, 12, 1).unwrap().skeleton().clone();
    let past = twelve.len() + 2;
    for lists in [
        vec![vec![(0, 0.5), (past, 0.5)]],
        vec![vec![
            (0, 0.3),
            (1, 0.25),
            (2, 0.2),
            (3, 0.15),
            (4, 0.06),
            (past, 0.04),
        ]],
    ] {
        let wide = Influences::from_lists(past + 1, &lists).unwrap();
        match SkinnedMesh::new(twelve.clone(), vec![[0.0; 3]], None, wide) {
            Err(SkinError::InfluenceJointOutOfRange {
                vertex: 0,
                joint,
                count,
            }) => {
                assert_eq!((joint, count), (past, twelve.len()));
            }
            other => panic!("a joint past the skeleton gave {:?}", other.map(|_| ())),
        }
    }
    let mut pose = Pose::for_skeleton(skel);
    let nan = RawJointPose {
        rotation: Some([f32::NAN, 0.0, 0.0, 1.0]),
        ..Default::default()
    };
    match pose.set_raw(skel, "elbow", &nan) {
        Err(SkinError::BadQuaternion { joint, source }) => {
            assert_eq!(joint, "elbow");
            assert_eq!(source, QuatError::NonFinite);
        }
        other => panic!("NaN quaternion gave {other:?}"),
    }
    let zero = RawJointPose {
        delta_rotation: Some([0.0, 0.0, 0.0, 1e-7]),
        ..Default::default()
    };
    match pose.set_raw(skel, "wrist", &zero) {
        Err(SkinError::BadQuaternion { joint, source }) => {
            assert_eq!(joint, "wrist");
            assert!(matches!(source, QuatError::TooSmall { .. }));
        }
        other => panic!("zero quaternion gave {other:?}"),
    }
    let inf = RawJointPose {
        translation: Some([f32::INFINITY, 0.0, 0.0]),
        ..Default::default()
    };
    assert!(matches!(
        pose.set_raw(skel, "elbow", &inf),
        Err(SkinError::NonFinitePose {
            what: "translation",
            ..
        })
    ));
    assert_eq!(
        pose.set_raw(skel, "knee", &RawJointPose::default()),
        Err(SkinError::UnknownJoint {
            name: "knee".into()
        })
    );
    assert_eq!(
        pose.set_raw(skel, "7", &RawJointPose::default()),
        Err(SkinError::JointIndexOutOfRange { index: 7, count: 3 })
    );
    // Bindings: out-of-range joint, zero and negative weights.
    assert_eq!(
        Influences::from_lists(3, &[vec![(0usize, 0.5f32), (5, 0.5)]]),
        Err(SkinError::InfluenceJointOutOfRange {
            vertex: 0,
            joint: 5,
            count: 3
        })
    );
    assert!(matches!(
        Influences::from_lists(3, &[vec![(0usize, 1.0f32)], vec![(1, 0.0), (2, 0.0)]]),
        Err(SkinError::ZeroWeightSum { vertex: 1, .. })
    ));
    assert!(matches!(
        Influences::from_lists(3, &[vec![(0usize, -1.0f32)]]),
        Err(SkinError::BadWeight { vertex: 0, .. })
    ));
    // A pose or frame sized for another rig.
    let mut cache = JointCache::new(skel);
    let mut frame = Frame::new(mesh.vertex_count(), false);
    assert!(matches!(
        deform(&mesh, &Pose::rest(2), Method::Lbs, &mut cache, &mut frame),
        Err(SkinError::Mismatch { what: "pose", .. })
    ));
    let mut small = Frame::new(3, false);
    assert!(matches!(
        deform(&mesh, &pose, Method::Lbs, &mut cache, &mut small),
        Err(SkinError::Mismatch { what: "frame", .. })
    ));
    // Skeletons: a parent after its child; NaN in an inverse bind matrix.
    let j = |parent, ibm| JointDesc {
        name: "j".into(),
        parent,
        rest: Transform::IDENTITY,
        inverse_bind: ibm,
    };
    assert!(matches!(
        Skeleton::new(vec![j(Some(1), None), j(None, None)]),
        Err(SkinError::ParentNotBefore { joint: 0, .. })
    ));
    let mut bad = Mat4::IDENTITY;
    bad.x_axis.x = f32::NAN;
    assert!(matches!(
        Skeleton::new(vec![j(None, Some(bad))]),
        Err(SkinError::NonFiniteJoint {
            what: "inverse bind matrix",
            ..
        })
    ));
    // Bones blending: a leaf joint has no bone direction.
    let cfg = BonesBlendingConfig {
        mode: BindingMode::Geometric,
        joints: vec![JointConfig {
            joint: skel.index(arm::WRIST).unwrap(),
            t_min: None,
            t_max: None,
            child: None,
            curve: TCurve::Linear,
        }],
    };
    assert!(matches!(
        BonesBlendingBinding::build(&mesh, &cfg),
        Err(SkinError::BonesBlending { .. })
    ));
    // Normals asked of a mesh without them.
    let bare = SkinnedMesh::new(
        skel.clone(),
        mesh.positions().to_vec(),
        None,
        mesh.influences().clone(),
    )
    .unwrap();
    let mut with_n = Frame::new(bare.vertex_count(), true);
    assert_eq!(
        deform(&bare, &pose, Method::Lbs, &mut cache, &mut with_n),
        Err(SkinError::NoNormals)
    );
}

/// Non-unit quaternions are normalised, not refused.
#[test]
fn non_unit_quaternion_is_normalised() {
    let mesh = cylinder_arm(ArmSpec::default()).unwrap();
    let mut a = Pose::for_skeleton(mesh.skeleton());
    let mut b = a.clone();
    let q = Quat::from_rotation_z(0.8);
    a.set_raw(
        mesh.skeleton(),
        "elbow",
        &RawJointPose {
            rotation: Some(q.to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    let scaled = (q * 37.5).to_array();
    b.set_raw(
        mesh.skeleton(),
        "elbow",
        &RawJointPose {
            rotation: Some(scaled),
            ..Default::default()
        },
    )
    .unwrap();
    let ra = reference::deform(&mesh, &a, Method::Lbs, false).unwrap();
    let rb = reference::deform(&mesh, &b, Method::Lbs, false).unwrap();
    assert!(max_dist(&ra.positions, &rb.positions) < 1e-6);
}

/// A bones-blending binding made for another mesh is refused with the
/// figure that differs: the vertex count, or the joint count for a mesh of
/// as many vertices on another skeleton (issue 15: this was reported as a
/// vertex count).
#[test]
fn a_binding_for_another_mesh_names_what_differs() {
    let weights = BonesBlendingConfig {
        mode: skinwire::skin::BindingMode::Weights,
        joints: Vec::new(),
    };
    let mesh = bench_mesh(1000, 16, 2).unwrap();
    let binding = BonesBlendingBinding::build(&mesh, &weights).unwrap();
    for (other, got, expected, unit) in [
        (bench_mesh(1200, 16, 2).unwrap(), 1000, 1200, "vertices"),
        (bench_mesh(1000, 24, 2).unwrap(), 16, 24, "joints"),
    ] {
        let mut cache = JointCache::new(other.skeleton());
        let mut frame = Frame::new(other.vertex_count(), false);
        let pose = Pose::for_skeleton(other.skeleton());
        let r = deform(
            &other,
            &pose,
            Method::BonesBlending(&binding),
            &mut cache,
            &mut frame,
        );
        assert_eq!(
            r,
            Err(SkinError::Mismatch {
                what: "bones-blending binding",
                got,
                expected,
                unit
            }),
            "{unit}"
        );
    }
}
