//! Keyframe sampling against hand-computed values, and the paper's matrix
//! SLERP against quaternion slerp (issue 2, test 7).

use glam::{Mat3, Quat, Vec3, Vec4};
use proptest::prelude::*;
use skinwire::skin::clip::{Channel, Clip, Interpolation, Property, WeightChannel, Wrap};
use skinwire::skin::rotation::{axis_angle_from_mat3, matrix_slerp};
use skinwire::skin::skeleton::{JointDesc, Transform};
use skinwire::skin::{JointIndex, Pose, Skeleton, SkinError};

fn j0() -> (Skeleton, JointIndex) {
    let s = Skeleton::new(vec![JointDesc {
        name: "root".into(),
        parent: None,
        rest: Transform::IDENTITY,
        inverse_bind: None,
    }])
    .unwrap();
    let j = s.index(0).unwrap();
    (s, j)
}

fn close(a: Vec4, b: Vec4, tol: f32) -> bool {
    (a - b).abs().max_element() <= tol
}

#[test]
fn linear_translation_interpolates_and_clamps() {
    let (_, j) = j0();
    let ch = Channel::new(
        j,
        Property::Translation,
        Interpolation::Linear,
        vec![0.0, 2.0],
        vec![0.0, 0.0, 0.0, 2.0, 4.0, 6.0],
    )
    .unwrap();
    assert!(close(ch.sample(0.5), Vec4::new(0.5, 1.0, 1.5, 0.0), 1e-6));
    assert!(close(ch.sample(-1.0), Vec4::ZERO, 0.0));
    assert!(close(ch.sample(5.0), Vec4::new(2.0, 4.0, 6.0, 0.0), 0.0));
}

#[test]
fn linear_rotation_is_shortest_path_slerp() {
    let (_, j) = j0();
    let s45 = (std::f32::consts::PI / 8.0).sin();
    let c45 = (std::f32::consts::PI / 8.0).cos();
    let h = std::f32::consts::FRAC_1_SQRT_2;
    // Second key is the 90°-about-Z rotation written with negated sign, so the
    // long way round would give 135° about −Z at the midpoint.
    let ch = Channel::new(
        j,
        Property::Rotation,
        Interpolation::Linear,
        vec![0.0, 1.0],
        vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -h, -h],
    )
    .unwrap();
    let q = Quat::from_vec4(ch.sample(0.5));
    let want = Quat::from_xyzw(0.0, 0.0, s45, c45);
    assert!(q.dot(want).abs() > 1.0 - 1e-6, "got {q:?}");
}

#[test]
fn step_holds_previous_key() {
    let (_, j) = j0();
    let ch = Channel::new(
        j,
        Property::Scale,
        Interpolation::Step,
        vec![0.0, 1.0, 2.0],
        vec![1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0],
    )
    .unwrap();
    assert_eq!(ch.sample(0.999).x, 1.0);
    assert_eq!(ch.sample(1.0).x, 2.0);
    assert_eq!(ch.sample(1.5).x, 2.0);
    assert_eq!(ch.sample(7.0).x, 3.0);
}

#[test]
fn cubic_spline_is_gltf_hermite_with_tangents_scaled_by_interval() {
    let (_, j) = j0();
    // Key 0: value 0, out-tangent 2. Key 1: value 1, in-tangent 0. Interval 2 s.
    // At u = 1/2: h00 = 1/2, h10 = 1/8, h01 = 1/2, h11 = −1/8, so
    // p = 1/8 · (2 · 2) + 1/2 · 1 = 1.
    let values = vec![
        0.0, 0.0, 0.0, /* in */ 0.0, 0.0, 0.0, /* value */ 2.0, 0.0, 0.0, /* out */
        0.0, 0.0, 0.0, /* in */ 1.0, 0.0, 0.0, /* value */ 0.0, 0.0, 0.0, /* out */
    ];
    let ch = Channel::new(
        j,
        Property::Translation,
        Interpolation::CubicSpline,
        vec![0.0, 2.0],
        values,
    )
    .unwrap();
    assert!((ch.sample(1.0).x - 1.0).abs() < 1e-6);
    // At u = 1/4: h00 = 27/32, h10 = 9/64, h01 = 5/32: p = 9/64 · 4 + 5/32 = 0.71875.
    assert!((ch.sample(0.5).x - 0.71875).abs() < 1e-6);
    assert_eq!(ch.sample(2.0).x, 1.0);
}

#[test]
fn cubic_spline_rotation_is_normalised() {
    let (skel, j) = j0();
    let q1 = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
    let mut values = vec![0.0; 24];
    values[4..8].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
    values[16..20].copy_from_slice(&q1.to_array());
    let ch = Channel::new(
        j,
        Property::Rotation,
        Interpolation::CubicSpline,
        vec![0.0, 1.0],
        values,
    )
    .unwrap();
    let clip = Clip::new("spin", vec![ch]);
    let mut pose = Pose::for_skeleton(&skel);
    clip.sample_into(0.5, Wrap::Clamp, &mut pose);
    let q = pose.joint(j).rotation.unwrap().get();
    // Zero tangents: the midpoint is (q0 + q1)/2, normalised, which is the 45° rotation.
    assert!((q.length() - 1.0).abs() < 1e-6);
    assert!(q.dot(Quat::from_rotation_z(std::f32::consts::FRAC_PI_4)) > 1.0 - 1e-6);
}

#[test]
fn loop_wraps_over_start_end() {
    let (_, j) = j0();
    let ch = Channel::new(
        j,
        Property::Translation,
        Interpolation::Linear,
        vec![1.0, 3.0],
        vec![0.0, 0.0, 0.0, 2.0, 0.0, 0.0],
    )
    .unwrap();
    let clip = Clip::new("c", vec![ch]);
    assert_eq!(clip.duration(), 2.0);
    assert!((clip.wrap_time(4.5, Wrap::Loop) - 2.5).abs() < 1e-6);
    assert!((clip.wrap_time(0.5, Wrap::Loop) - 2.5).abs() < 1e-6);
    assert_eq!(clip.wrap_time(4.5, Wrap::Clamp), 4.5);
}

#[test]
fn malformed_channels_are_typed_errors() {
    let (_, j) = j0();
    assert!(matches!(
        Channel::new(
            j,
            Property::Translation,
            Interpolation::Linear,
            vec![1.0, 0.0],
            vec![0.0; 6]
        ),
        Err(SkinError::BadChannel { .. })
    ));
    assert!(matches!(
        Channel::new(
            j,
            Property::Rotation,
            Interpolation::Linear,
            vec![0.0],
            vec![0.0; 3]
        ),
        Err(SkinError::BadChannel { .. })
    ));
    assert!(matches!(
        Channel::new(
            j,
            Property::Scale,
            Interpolation::Linear,
            vec![f32::NAN],
            vec![0.0; 3]
        ),
        Err(SkinError::BadChannel { .. })
    ));
    assert!(matches!(
        Channel::new(j, Property::Scale, Interpolation::Linear, vec![], vec![]),
        Err(SkinError::BadChannel { .. })
    ));
}

fn unit_quat() -> impl Strategy<Value = Quat> {
    (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0)
        .prop_filter("non-degenerate", |(x, y, z, w)| {
            x * x + y * y + z * z + w * w > 0.05
        })
        .prop_map(|(x, y, z, w)| Quat::from_xyzw(x, y, z, w).normalize())
}

proptest! {
    // Regressions beside this file (`core_clips.proptest-regressions`):
    // proptest's default looks for a lib.rs above tests/ and warns.
    #![proptest_config(ProptestConfig {
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::WithSource("proptest-regressions"),
        )),
        .. ProptestConfig::default()
    })]
    /// The paper's `K(K^-1 L)^t` through axis-angle equals quaternion slerp.
    #[test]
    fn matrix_slerp_equals_quaternion_slerp(a in unit_quat(), b in unit_quat(), t in 0.0f32..=1.0) {
        let (k, l) = (Mat3::from_quat(a), Mat3::from_quat(b));
        let (_, angle) = axis_angle_from_mat3(k.transpose() * l);
        // At π both ways round are shortest, and just below it f32 axis
        // extraction is ill-conditioned in both formulas; keep clear of it.
        prop_assume!(angle < std::f32::consts::PI - 5e-2);
        let m = matrix_slerp(k, l, t);
        let q = Mat3::from_quat(a.slerp(b, t));
        let err = (m - q).to_cols_array().iter().fold(0f32, |e, x| e.max(x.abs()));
        prop_assert!(err < 1e-5, "max entry difference {}", err);
    }

    /// Axis-angle extraction round-trips, including near π.
    #[test]
    fn axis_angle_round_trips(axis in (-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0), angle in 0.01f32..std::f32::consts::PI) {
        let axis = Vec3::new(axis.0, axis.1, axis.2);
        prop_assume!(axis.length() > 0.1);
        let axis = axis.normalize();
        let m = Mat3::from_axis_angle(axis, angle);
        let (a2, ang2) = axis_angle_from_mat3(m);
        let back = Mat3::from_axis_angle(a2, ang2);
        let err = (m - back).to_cols_array().iter().fold(0f32, |e, x| e.max(x.abs()));
        prop_assert!(err < 2e-5, "angle {} err {}", angle, err);
    }
}

/// Morph-weight channels: two targets from target 1 of a pose of four
/// weights, keys at 0, 1 and 3 s, in all three interpolations, against the
/// formulas written out here (glTF's Hermite for CUBICSPLINE, tangents
/// scaled by the key interval). The weights it does not drive keep theirs.
#[test]
fn weight_channels_sample_in_all_three_interpolations() {
    let (skel, _) = j0();
    let times = vec![0.0, 1.0, 3.0];
    // Per key: target 1, target 2.
    let keys = [[0.0f32, 1.0], [1.0, 0.5], [0.25, 0.0]];
    // Cubic: per key in-tangents, values, out-tangents.
    let ins = [[0.0f32, 0.0], [0.5, -1.0], [1.0, 0.0]];
    let outs = [[2.0f32, 0.0], [-0.5, 1.0], [0.0, 0.0]];
    let flat = |k: &[[f32; 2]]| k.iter().flatten().copied().collect::<Vec<f32>>();
    let mut cubic = Vec::new();
    for k in 0..3 {
        cubic.extend(ins[k]);
        cubic.extend(keys[k]);
        cubic.extend(outs[k]);
    }
    for (interp, values) in [
        (Interpolation::Linear, flat(&keys)),
        (Interpolation::Step, flat(&keys)),
        (Interpolation::CubicSpline, cubic),
    ] {
        let ch = WeightChannel::new(1, 2, interp, times.clone(), values).unwrap();
        let clip = Clip::with_weights("w", Vec::new(), vec![ch]);
        assert_eq!((clip.start(), clip.end()), (0.0, 3.0));
        for t in [-1.0f32, 0.0, 0.25, 1.0, 2.2, 3.0, 7.0] {
            let mut pose = Pose::for_skeleton(&skel);
            pose.set_morph_weights(&[9.0, 9.0, 9.0, 9.0]);
            clip.sample_into(t, Wrap::Clamp, &mut pose);
            let (k0, k1, u) = match t {
                t if t <= 0.0 => (0, 0, 0.0),
                t if t < 1.0 => (0, 1, t),
                t if t < 3.0 => (1, 2, (t - 1.0) / 2.0),
                _ => (2, 2, 0.0),
            };
            let dt = times[k1] - times[k0];
            let want: Vec<f32> = (0..2)
                .map(|w| {
                    let (a, b) = (keys[k0][w], keys[k1][w]);
                    match interp {
                        Interpolation::Step => a,
                        Interpolation::Linear => a + (b - a) * u,
                        Interpolation::CubicSpline => {
                            let h00 = 2.0 * u.powi(3) - 3.0 * u * u + 1.0;
                            let h10 = u.powi(3) - 2.0 * u * u + u;
                            let h01 = -2.0 * u.powi(3) + 3.0 * u * u;
                            let h11 = u.powi(3) - u * u;
                            h00 * a + h10 * dt * outs[k0][w] + h01 * b + h11 * dt * ins[k1][w]
                        }
                    }
                })
                .collect();
            let got = pose.morph_weights();
            assert_eq!(
                (got[0], got[3]),
                (9.0, 9.0),
                "{interp:?} at {t}: undriven weights"
            );
            for w in 0..2 {
                assert!(
                    (got[1 + w] - want[w]).abs() < 1e-6,
                    "{interp:?} at {t}: weight {w} is {}, expected {}",
                    got[1 + w],
                    want[w]
                );
            }
        }
    }
    // A channel's own rules.
    let bad = WeightChannel::new(0, 2, Interpolation::Linear, vec![0.0, 1.0], vec![0.0; 3]);
    assert!(
        matches!(bad, Err(SkinError::BadWeightChannel { first: 0, .. })),
        "{bad:?}"
    );
    let nan = WeightChannel::new(0, 1, Interpolation::Step, vec![0.0], vec![f32::NAN]);
    assert!(nan.is_err());
}
