//! Clip layers (`skin::layer`) against results computed by hand: two
//! override layers give the slerp of their rotations, one layer under
//! weight one is that share of the way from rest, three give the
//! weighted mean rotation (whatever their order, and continuous in the
//! weights), an additive layer of no motion changes nothing and one of known motion adds exactly it, a mask leaves the
//! joints outside it at rest, and morph weights blend by the same rule.

use glam::{Quat, Vec3};
use skinwire::skin::clip::{Channel, Clip, Interpolation, Property, WeightChannel, Wrap};
use skinwire::skin::layer::blend_layers;
use skinwire::skin::layer::{Blend, ClipSample, JointMask, Layer, LayerScratch, MAX_LAYERS};
use skinwire::skin::skeleton::{JointDesc, Transform};
use skinwire::skin::{JointIndex, Pose, Skeleton, SkinError};

/// A chain root → mid → tip, each one unit above its parent.
fn chain() -> Skeleton {
    let joint = |name: &str, parent: Option<usize>| JointDesc {
        name: name.into(),
        parent,
        rest: Transform {
            translation: if parent.is_some() {
                Vec3::Y
            } else {
                Vec3::ZERO
            },
            rotation: Quat::IDENTITY,
            scale: Vec3::ONE,
        },
        inverse_bind: None,
    };
    Skeleton::new(vec![
        joint("root", None),
        joint("mid", Some(0)),
        joint("tip", Some(1)),
    ])
    .unwrap()
}

fn j(s: &Skeleton, i: usize) -> JointIndex {
    s.index(i).unwrap()
}

/// Rotation channels holding `keys` (time, quaternion) on `joint`.
fn rot_channel(joint: JointIndex, keys: &[(f32, Quat)]) -> Channel {
    Channel::new(
        joint,
        Property::Rotation,
        Interpolation::Linear,
        keys.iter().map(|k| k.0).collect(),
        keys.iter().flat_map(|k| k.1.to_array()).collect(),
    )
    .unwrap()
}

/// A clip that holds `q` on every joint of the chain.
fn hold(s: &Skeleton, q: Quat) -> Clip {
    Clip::new(
        "hold",
        s.joints().map(|jt| rot_channel(jt, &[(0.0, q)])).collect(),
    )
}

fn over<'a>(clip: &'a Clip, weight: f32) -> Layer<'a> {
    Layer {
        sample: ClipSample {
            clip,
            time: 0.0,
            wrap: Wrap::Clamp,
        },
        weight,
        blend: Blend::Override,
        mask: None,
    }
}

fn blend(s: &Skeleton, layers: &[Layer<'_>], defaults: &[f32]) -> Pose {
    let mut out = Pose::for_skeleton(s);
    blend_layers(s, layers, defaults, &mut LayerScratch::default(), &mut out).unwrap();
    out
}

fn rotation(p: &Pose, jt: JointIndex) -> Quat {
    p.joint(jt).rotation.expect("a blended joint").get()
}

/// The angle between two rotations, radians.
fn angle(a: Quat, b: Quat) -> f32 {
    2.0 * a.dot(b).abs().min(1.0).acos()
}

#[test]
fn two_override_layers_give_the_slerp_of_their_rotations() {
    let s = chain();
    // Different axes, so the slerp is not a mere sum of angles: the
    // expected value is the closed form sin((1−u)Ω)/sin Ω · a + sin(uΩ)/sin Ω · b.
    let a = Quat::from_axis_angle(Vec3::X, 0.9);
    let b = Quat::from_axis_angle(Vec3::new(0.0, 0.6, 0.8), 1.7);
    let (ca, cb) = (hold(&s, a), hold(&s, b));
    let p = blend(&s, &[over(&ca, 0.3), over(&cb, 0.7)], &[]);
    let omega = a.dot(b).acos();
    let u = 0.7;
    let want = a * ((1.0 - u) * omega).sin() / omega.sin() + b * (u * omega).sin() / omega.sin();
    for jt in s.joints() {
        assert!(angle(rotation(&p, jt), want) < 1e-5, "{jt:?}");
    }
}

#[test]
fn one_layer_under_weight_one_is_that_share_of_the_way_from_rest() {
    let s = chain();
    let c = hold(&s, Quat::from_axis_angle(Vec3::Z, 1.2));
    let p = blend(&s, &[over(&c, 0.25)], &[]);
    let want = Quat::from_axis_angle(Vec3::Z, 0.3);
    assert!(angle(rotation(&p, j(&s, 1)), want) < 1e-6);
    // Translations blend too: the clip does not animate them, so rest.
    assert_eq!(p.joint(j(&s, 1)).translation, Some(Vec3::Y));
}

/// The log map of a unit quaternion in f64, in its positive hemisphere:
/// the rotation vector (axis times angle).
fn log64(q: [f64; 4]) -> [f64; 3] {
    let q = if q[3] < 0.0 { q.map(|c| -c) } else { q };
    let s = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    if s < 1e-15 {
        return [0.0; 3];
    }
    let angle = 2.0 * s.atan2(q[3]);
    [q[0] / s * angle, q[1] / s * angle, q[2] / s * angle]
}

/// `a⁻¹ b` in f64.
fn between64(a: Quat, b: Quat) -> [f64; 4] {
    let [ax, ay, az, aw] = a.to_array().map(f64::from);
    let [bx, by, bz, bw] = b.to_array().map(f64::from);
    let (ax, ay, az) = (-ax, -ay, -az);
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

#[test]
fn three_layers_give_the_weighted_mean_rotation_in_any_order() {
    let s = chain();
    let qs = [
        Quat::from_axis_angle(Vec3::X, 0.4),
        // Written in the other hemisphere: the same rotation.
        -Quat::from_axis_angle(Vec3::Y, 0.8),
        Quat::from_axis_angle(Vec3::Z, 1.1),
    ];
    let ws = [0.2f32, 0.5, 0.3];
    let clips: Vec<Clip> = qs.iter().map(|q| hold(&s, *q)).collect();
    let run = |order: [usize; 3]| {
        let layers: Vec<Layer> = order.iter().map(|&i| over(&clips[i], ws[i])).collect();
        rotation(&blend(&s, &layers, &[]), j(&s, 2))
    };
    let q = run([0, 1, 2]);
    // The defining property, computed in f64 here: the weighted log maps
    // of the rotations seen from the mean sum to zero.
    let mut sum = [0f64; 3];
    for (r, w) in qs.iter().zip(ws) {
        let v = log64(between64(q, *r));
        for c in 0..3 {
            sum[c] += f64::from(w) * v[c];
        }
    }
    let residual = sum.iter().map(|c| c * c).sum::<f64>().sqrt();
    assert!(residual < 1e-6, "Σ w log(q⁻¹ qᵢ) = {sum:?}");
    for order in [[2, 1, 0], [1, 0, 2], [0, 2, 1]] {
        assert!(angle(run(order), q) < 1e-5, "order {order:?}");
    }
    // It is not the normalised weighted sum (nlerp), which differs here.
    let first = qs[0];
    let nl = qs.iter().zip(ws).fold(glam::Vec4::ZERO, |acc, (r, w)| {
        let r = if r.dot(first) < 0.0 { -*r } else { *r };
        acc + glam::Vec4::from(r) * w
    });
    assert!(angle(Quat::from_vec4(nl).normalize(), q) > 1e-4);
}

#[test]
fn the_blend_is_continuous_as_weights_cross_one_and_a_layer_fades_in() {
    let s = chain();
    let (a, b, c) = (
        hold(&s, Quat::IDENTITY),
        hold(&s, Quat::from_axis_angle(Vec3::Z, 170f32.to_radians())),
        hold(&s, Quat::from_axis_angle(Vec3::X, 1.2)),
    );
    let at = |layers: &[Layer]| rotation(&blend(&s, layers, &[]), j(&s, 1));
    // Just under a sum of one the rest pose is a third contributor.
    let under = at(&[over(&a, 0.25), over(&b, 0.749_99)]);
    let exact = at(&[over(&a, 0.25), over(&b, 0.75)]);
    assert!(
        angle(under, exact) < 1e-3,
        "{}°",
        angle(under, exact).to_degrees()
    );
    let want = Quat::from_axis_angle(Vec3::Z, 0.75 * 170f32.to_radians());
    assert!(angle(exact, want) < 1e-5);
    // A third layer fading in from nothing.
    let faint = at(&[over(&a, 0.25), over(&b, 0.75), over(&c, 1e-5)]);
    assert!(
        angle(faint, exact) < 1e-4,
        "{}°",
        angle(faint, exact).to_degrees()
    );
}

#[test]
fn override_weights_over_one_are_normalised() {
    let s = chain();
    let a = Quat::from_axis_angle(Vec3::Z, 0.2);
    let b = Quat::from_axis_angle(Vec3::Z, 1.0);
    let (ca, cb) = (hold(&s, a), hold(&s, b));
    // 1 and 1: half way, the rest pose gets no share.
    let p = blend(&s, &[over(&ca, 1.0), over(&cb, 1.0)], &[]);
    assert!(angle(rotation(&p, j(&s, 0)), Quat::from_axis_angle(Vec3::Z, 0.6)) < 1e-6);
}

/// A clip that moves `mid` from identity at 0 to `q` at 1, and translates
/// it by `dt` over the same second.
fn moving(s: &Skeleton, q: Quat, dt: Vec3) -> Clip {
    let mid = j(s, 1);
    let t0 = Vec3::Y;
    Clip::new(
        "moving",
        vec![
            rot_channel(mid, &[(0.0, Quat::IDENTITY), (1.0, q)]),
            Channel::new(
                mid,
                Property::Translation,
                Interpolation::Linear,
                vec![0.0, 1.0],
                [t0, t0 + dt].iter().flat_map(|v| v.to_array()).collect(),
            )
            .unwrap(),
        ],
    )
}

fn additive<'a>(clip: &'a Clip, time: f32, weight: f32) -> Layer<'a> {
    Layer {
        sample: ClipSample {
            clip,
            time,
            wrap: Wrap::Clamp,
        },
        weight,
        blend: Blend::Additive {
            reference: ClipSample::first_key(clip),
        },
        mask: None,
    }
}

#[test]
fn an_additive_layer_of_no_motion_changes_nothing() {
    let s = chain();
    let base = hold(&s, Quat::from_axis_angle(Vec3::X, 0.7));
    let still = hold(&s, Quat::from_axis_angle(Vec3::Y, 2.0));
    let alone = blend(&s, &[over(&base, 1.0)], &[]);
    let with = blend(&s, &[over(&base, 1.0), additive(&still, 0.5, 1.0)], &[]);
    for jt in s.joints() {
        assert!(angle(rotation(&alone, jt), rotation(&with, jt)) < 1e-6);
        assert_eq!(alone.joint(jt).translation, with.joint(jt).translation);
    }
}

#[test]
fn an_additive_layer_adds_its_difference_in_the_local_frame() {
    let s = chain();
    let phi = Quat::from_axis_angle(Vec3::X, 0.6);
    let base = hold(&s, phi);
    let theta = 1.4;
    let dt = Vec3::new(0.5, 0.0, -1.0);
    let add = moving(&s, Quat::from_axis_angle(Vec3::Z, theta), dt);
    // At t = 0.5 the clip is half way (slerp about one axis: theta / 2);
    // under weight 0.5 a quarter of theta and of dt is added.
    let p = blend(&s, &[over(&base, 1.0), additive(&add, 0.5, 0.5)], &[]);
    let want = phi * Quat::from_axis_angle(Vec3::Z, theta / 4.0);
    let mid = j(&s, 1);
    assert!(angle(rotation(&p, mid), want) < 1e-6);
    let t = p.joint(mid).translation.unwrap();
    assert!((t - (Vec3::Y + dt / 4.0)).abs().max_element() < 1e-6, "{t}");
    // The joints the additive clip does not animate keep the base.
    assert!(angle(rotation(&p, j(&s, 2)), phi) < 1e-6);
}

#[test]
fn a_mask_leaves_the_joints_outside_it_at_rest() {
    let s = chain();
    let q = Quat::from_axis_angle(Vec3::Z, 0.8);
    let c = hold(&s, q);
    let mask = JointMask::new(&s, &[j(&s, 1)]);
    assert_eq!(mask.count(), 2, "mid and its descendant tip");
    let layer = Layer {
        mask: Some(&mask),
        ..over(&c, 1.0)
    };
    let p = blend(&s, &[layer], &[]);
    assert_eq!(p.joint(j(&s, 0)), &Default::default(), "root untouched");
    assert!(angle(rotation(&p, j(&s, 1)), q) < 1e-6);
    assert!(angle(rotation(&p, j(&s, 2)), q) < 1e-6);
}

#[test]
fn masked_layers_share_a_joint_only_where_both_cover_it() {
    let s = chain();
    let (a, b) = (
        Quat::from_axis_angle(Vec3::Z, 0.4),
        Quat::from_axis_angle(Vec3::Z, 1.2),
    );
    let (ca, cb) = (hold(&s, a), hold(&s, b));
    let tip = JointMask::new(&s, &[j(&s, 2)]);
    let layers = [
        over(&ca, 1.0),
        Layer {
            mask: Some(&tip),
            ..over(&cb, 1.0)
        },
    ];
    let p = blend(&s, &layers, &[]);
    assert!(
        angle(rotation(&p, j(&s, 1)), a) < 1e-6,
        "only the first covers mid"
    );
    let half = Quat::from_axis_angle(Vec3::Z, 0.8);
    assert!(angle(rotation(&p, j(&s, 2)), half) < 1e-6, "both cover tip");
}

/// A clip driving two morph weights from (0, 0) at 0 to `to` at 1.
fn weights_clip(s: &Skeleton, to: [f32; 2]) -> Clip {
    let w = WeightChannel::new(
        0,
        2,
        Interpolation::Linear,
        vec![0.0, 1.0],
        vec![0.0, 0.0, to[0], to[1]],
    )
    .unwrap();
    Clip::with_weights(
        "w",
        vec![rot_channel(j(s, 0), &[(0.0, Quat::IDENTITY)])],
        vec![w],
    )
}

fn near(got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-6, "{got:?} against {want:?}");
    }
}

#[test]
fn morph_weights_blend_through_override_and_additive_layers() {
    let s = chain();
    let defaults = [0.2, 0.6];
    let a = weights_clip(&s, [1.0, 0.0]);
    let b = weights_clip(&s, [0.0, 1.0]);
    let at = |clip, time, weight| Layer {
        sample: ClipSample {
            clip,
            time,
            wrap: Wrap::Clamp,
        },
        ..over(clip, weight)
    };
    // One layer at 0.5, at t = 1: half way from the defaults to (1, 0).
    let p = blend(&s, &[at(&a, 1.0, 0.5)], &defaults);
    near(p.morph_weights(), &[0.6, 0.3]);
    // Two at 0.5 each: the defaults get nothing.
    let p = blend(&s, &[at(&a, 1.0, 0.5), at(&b, 1.0, 0.5)], &defaults);
    near(p.morph_weights(), &[0.5, 0.5]);
    // An additive layer at 0.5 whose clip goes (0,0) → (0,1) in a second,
    // sampled at 1: adds 0.5 to the second weight.
    let p = blend(&s, &[at(&a, 1.0, 1.0), additive(&b, 1.0, 0.5)], &defaults);
    near(p.morph_weights(), &[1.0, 0.5]);
}

#[test]
fn no_layer_or_zero_weight_leaves_the_rest_pose_and_the_defaults() {
    let s = chain();
    let c = hold(&s, Quat::from_axis_angle(Vec3::Z, 0.8));
    for layers in [vec![], vec![over(&c, 0.0)], vec![additive(&c, 0.0, 0.0)]] {
        let p = blend(&s, &layers, &[0.25]);
        assert!(p.as_slice().iter().all(|jp| *jp == Default::default()));
        assert_eq!(p.morph_weights(), &[0.25]);
    }
}

#[test]
fn bad_layers_are_refused_with_their_index() {
    let s = chain();
    let c = hold(&s, Quat::IDENTITY);
    let mut scratch = LayerScratch::default();
    let mut out = Pose::for_skeleton(&s);
    let mut run = |layers: &[Layer]| blend_layers(&s, layers, &[], &mut scratch, &mut out);
    for (layers, index, says) in [
        (vec![over(&c, 1.0), over(&c, 1.5)], 1, "weight 1.5"),
        (vec![over(&c, -0.1)], 0, "weight -0.1"),
        (vec![over(&c, f32::NAN)], 0, "weight NaN"),
        (
            vec![Layer {
                sample: ClipSample {
                    clip: &c,
                    time: f32::INFINITY,
                    wrap: Wrap::Loop,
                },
                ..over(&c, 1.0)
            }],
            0,
            "finite",
        ),
        (
            vec![over(&c, 1.0); MAX_LAYERS + 1],
            MAX_LAYERS,
            "over the limit",
        ),
    ] {
        match run(&layers) {
            Err(SkinError::BadLayer { layer, reason }) => {
                assert_eq!(layer, index);
                assert!(reason.contains(says), "{reason}");
            }
            other => panic!("{says}: {other:?}"),
        }
    }
    assert!(run(&vec![over(&c, 1.0); MAX_LAYERS]).is_ok());
}

#[test]
fn additive_layers_of_huge_values_leave_the_pose_finite() {
    let s = chain();
    let mid = j(&s, 1);
    // A scale from 1 to 1e30 over a second, and 16 such layers: their
    // product overflows f32; the component stays at rest instead.
    let huge = Clip::new(
        "huge",
        vec![
            Channel::new(
                mid,
                Property::Scale,
                Interpolation::Linear,
                vec![0.0, 1.0],
                vec![1.0, 1.0, 1.0, 1e30, 1e30, 1e30],
            )
            .unwrap(),
        ],
    );
    let layers = vec![additive(&huge, 1.0, 1.0); MAX_LAYERS];
    let p = blend(&s, &layers, &[]);
    let jp = p.joint(mid);
    assert!(jp.scale.unwrap().is_finite() && jp.translation.unwrap().is_finite());
    assert_eq!(jp.scale, Some(Vec3::ONE), "the rest scale");
}
