//! Property tests of the skinning core on random skeletons, poses and
//! vertices (issue 2, test 5, and fast-versus-reference).

use crate::common;

use common::{all_impls, bbox_diagonal};
use glam::{Mat4, Quat, Vec3};
use proptest::prelude::*;
use skinwire::skin::bindings::InfluencesBuilder;
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::skeleton::{JointDesc, Transform};
use skinwire::skin::{BonesBlendingBinding, Method, Pose, Skeleton, SkinnedMesh};

fn unit_quat() -> impl Strategy<Value = Quat> {
    (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)
        .prop_filter("non-degenerate", |(x, y, z, w)| {
            x * x + y * y + z * z + w * w > 0.05
        })
        .prop_map(|(x, y, z, w)| Quat::from_xyzw(x, y, z, w).normalize())
}

fn vec3(r: f32) -> impl Strategy<Value = Vec3> {
    (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

/// A random tree: each joint's parent is a random earlier joint.
fn skeleton(max_joints: usize) -> impl Strategy<Value = Vec<(Option<usize>, Vec3, Quat)>> {
    (2..=max_joints).prop_flat_map(|n| {
        proptest::collection::vec((any::<prop::sample::Index>(), vec3(2.0), unit_quat()), n)
            .prop_map(|js| {
                js.into_iter()
                    .enumerate()
                    .map(|(i, (p, t, q))| ((i > 0).then(|| p.index(i)), t, q))
                    .collect()
            })
    })
}

fn build_skeleton(joints: &[(Option<usize>, Vec3, Quat)]) -> Skeleton {
    Skeleton::new(
        joints
            .iter()
            .enumerate()
            .map(|(i, &(parent, t, q))| JointDesc {
                name: format!("j{i}"),
                parent,
                rest: Transform {
                    translation: t,
                    rotation: q,
                    scale: Vec3::ONE,
                },
                inverse_bind: None,
            })
            .collect(),
    )
    .unwrap()
}

proptest! {
    // Regressions beside this file (`core_properties.proptest-regressions`):
    // proptest's default looks for a lib.rs above tests/ and warns.
    #![proptest_config(ProptestConfig {
        cases: 96,
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::WithSource("proptest-regressions"),
        )),
        .. ProptestConfig::default()
    })]

    /// Issue 2, test 5: the skinning-matrix form of bones blending equals the
    /// paper's `F(p(j)) R(j) T(j)^t A(j)^-1 v`, built here from matrices with
    /// `T^t` by quaternion slerp; and bones blending keeps each vertex's
    /// distance to its joint (paper §5).
    #[test]
    fn bones_blending_equals_paper_formula_and_keeps_joint_distance(
        joints in skeleton(7),
        deltas in proptest::collection::vec(unit_quat(), 7),
        verts in proptest::collection::vec((vec3(4.0), any::<prop::sample::Index>(), 0.0f32..=1.0), 1..40),
    ) {
        let skel = build_skeleton(&joints);
        let n = skel.len();
        let positions: Vec<[f32; 3]> = verts.iter().map(|(p, _, _)| p.to_array()).collect();
        let mut b = InfluencesBuilder::new(n);
        for _ in &verts { b.push(&[(0, 1.0)]).unwrap(); }
        let mesh = SkinnedMesh::new(skel.clone(), positions, None, b.finish()).unwrap();
        let mut pose = Pose::for_skeleton(&skel);
        for (j, d) in deltas.iter().enumerate().take(n) {
            pose.set_raw(&skel, &j.to_string(), &RawJointPose {
                delta_rotation: Some(d.to_array()), ..Default::default()
            }).unwrap();
        }
        // The paper's matrices: R(j) rest, T(j) delta, A(j) = R(0)…R(j), F(j) = F(p) R(j) T(j).
        let r: Vec<Mat4> = joints.iter().map(|&(_, t, q)| Mat4::from_rotation_translation(q, t)).collect();
        let mut a = vec![Mat4::IDENTITY; n];
        let mut f = vec![Mat4::IDENTITY; n];
        for j in 0..n {
            let parent = joints[j].0;
            a[j] = parent.map_or(Mat4::IDENTITY, |p| a[p]) * r[j];
            f[j] = parent.map_or(Mat4::IDENTITY, |p| f[p]) * r[j] * Mat4::from_quat(deltas[j]);
        }
        let assignments: Vec<_> = verts.iter().enumerate()
            .map(|(v, (_, j, t))| (v, skel.index(j.index(n)).unwrap(), *t))
            .collect();
        let binding = BonesBlendingBinding::from_assignments(&mesh, &assignments).unwrap();
        let want: Vec<Vec3> = assignments.iter().map(|&(v, j, t)| {
            let j = j.get();
            let fp = joints[j].0.map_or(Mat4::IDENTITY, |p| f[p]);
            let tt = Mat4::from_quat(Quat::IDENTITY.slerp(deltas[j], t));
            (fp * r[j] * tt * a[j].inverse()).transform_point3(verts[v].0)
        }).collect();
        for (label, pos, _) in all_impls(&mesh, &pose, Method::BonesBlending(&binding), false) {
            for (v, p) in pos.iter().enumerate() {
                let p = Vec3::from_array(*p);
                let tol = 1e-5 * want[v].length().max(1.0);
                prop_assert!(p.distance(want[v]) < tol, "{} vertex {}: {} vs {}", label, v, p, want[v]);
                let j = assignments[v].1.get();
                let d_bind = verts[v].0.distance(a[j].w_axis.truncate());
                let d_posed = p.distance(f[j].w_axis.truncate());
                prop_assert!((d_bind - d_posed).abs() < 1e-5 * d_bind.max(1.0),
                    "{} vertex {}: distance to joint {} -> {}", label, v, d_bind, d_posed);
            }
        }
    }

    /// Every fast kernel (each kernel set, with normals) agrees with the plain
    /// reference on random rigs with up to 6 influences per vertex and
    /// arbitrary rotation, translation and non-uniform scale in the pose.
    #[test]
    fn fast_kernels_match_reference(
        joints in skeleton(9),
        pose_spec in proptest::collection::vec((unit_quat(), vec3(1.0), (0.6f32..1.6, 0.6f32..1.6, 0.6f32..1.6), 0u8..4), 9),
        verts in proptest::collection::vec(
            (vec3(5.0), vec3(1.0), proptest::collection::vec((any::<prop::sample::Index>(), 0.05f32..1.0), 1..7), 0.0f32..=1.0),
            1..300),
    ) {
        let skel = build_skeleton(&joints);
        let n = skel.len();
        let mut b = InfluencesBuilder::new(n);
        for (_, _, infl, _) in &verts {
            let l: Vec<(usize, f32)> = infl.iter().map(|(j, w)| (j.index(n), *w)).collect();
            b.push(&l).unwrap();
        }
        let positions = verts.iter().map(|v| v.0.to_array()).collect();
        let normals = verts.iter().map(|v| v.1.normalize_or(Vec3::Z).to_array()).collect();
        let mesh = SkinnedMesh::new(skel.clone(), positions, Some(normals), b.finish()).unwrap();
        let mut pose = Pose::for_skeleton(&skel);
        for (j, &(q, t, s, mode)) in pose_spec.iter().enumerate().take(n) {
            let raw = match mode {
                0 => RawJointPose { rotation: Some(q.to_array()), ..Default::default() },
                1 => RawJointPose { delta_rotation: Some(q.to_array()), translation: Some(t.to_array()), ..Default::default() },
                2 => RawJointPose { rotation: Some(q.to_array()), scale: Some([s.0, s.1, s.2]), ..Default::default() },
                _ => RawJointPose::default(),
            };
            pose.set_raw(&skel, &j.to_string(), &raw).unwrap();
        }
        // Every vertex bound to its dominant joint's child or itself, t random.
        let assignments: Vec<_> = verts.iter().enumerate().map(|(v, vert)| {
            let j = mesh.influences().dominant(v);
            (v, skel.index(j).unwrap(), vert.3)
        }).filter(|(v, _, _)| v % 3 != 0).collect();
        let binding = BonesBlendingBinding::from_assignments(&mesh, &assignments).unwrap();
        for method in [Method::Rigid, Method::Lbs, Method::Dqs, Method::BonesBlending(&binding)] {
            let results = all_impls(&mesh, &pose, method, true);
            let (_, ref_pos, ref_nrm) = results.last().unwrap().clone();
            let scale = bbox_diagonal(&ref_pos).max(1.0);
            for (label, pos, nrm) in &results[..results.len() - 1] {
                for v in 0..pos.len() {
                    let e = Vec3::from_array(pos[v]).distance(Vec3::from_array(ref_pos[v]));
                    prop_assert!(e <= 1e-5 * scale, "{} vertex {}: {:e} (scale {})", label, v, e, scale);
                    let (a, b) = (Vec3::from_array(nrm.as_ref().unwrap()[v]), Vec3::from_array(ref_nrm.as_ref().unwrap()[v]));
                    prop_assert!(a.distance(b) < 1e-3, "{} normal {}: {} vs {}", label, v, a, b);
                }
            }
        }
    }
}

/// The paper's §5 claim from the other side: vertex blending does not keep
/// the distance of a blended vertex to its joint. A 0.5/0.5 vertex of a
/// bent elbow moves towards the joint by a known amount.
#[test]
fn lbs_does_not_keep_joint_distance() {
    use skinwire::procedural::{ArmSpec, cylinder_arm};
    let spec = ArmSpec::default();
    let mesh = cylinder_arm(spec).unwrap();
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let angle = std::f32::consts::FRAC_PI_2;
    pose.set_raw(
        mesh.skeleton(),
        "elbow",
        &RawJointPose {
            delta_rotation: Some(Quat::from_rotation_z(angle).to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    let lbs = skinwire::skin::reference::deform(&mesh, &pose, Method::Lbs, false).unwrap();
    let elbow = Vec3::new(spec.bone_length, 0.0, 0.0);
    // The middle ring (x = L) has weights 0.5/0.5; its vertex at (L, r, 0) is
    // at distance r from the elbow. LBS averages it with its copy rotated by
    // 90° about Z through the elbow: ((L, r) + (L − r, 0)) / 2, at distance
    // r·√2/2 from the elbow.
    let mid = (0..mesh.vertex_count())
        .find(|&v| {
            let p = mesh.positions()[v];
            (p[0] - spec.bone_length).abs() < 1e-6 && (p[1] - spec.radius).abs() < 1e-6
        })
        .expect("middle ring vertex");
    let d = Vec3::from_array(lbs.positions[mid]).distance(elbow);
    let want = spec.radius * std::f32::consts::SQRT_2 / 2.0;
    assert!((d - want).abs() < 1e-5, "LBS distance {d}, expected {want}");
    assert!(spec.radius - d > 0.1, "LBS kept the distance");
}
