//! Clip layers: several clips sampled at their own times and blended into
//! one pose, with weights, joint masks and additive layers.
//!
//! The rule, per joint (ozz-animation's `BlendingJob` with a threshold of
//! one, and Unreal's additive layers):
//! - **Override layers** that cover the joint are averaged by weight. When
//!   their weights sum to less than one, the rest pose fills the remainder,
//!   so a single layer at 0.3 is 30% of the way from rest to its clip.
//!   Rotations: the weighted mean on the sphere of rotations (the Karcher
//!   mean, `mean_rotation`), which for two contributors (rest included)
//!   is exactly `slerp(a, b, w_b / (w_a + w_b))`, and for more, where the
//!   mean is unique (contributors within about 90°), is independent of
//!   their order and continuous in the weights: a layer fading in,
//!   or the weights passing through a sum of one, never makes the pose
//!   jump (a normalised weighted sum for three or more would: it differs
//!   from the slerp of two by degrees at wide angles). Translations and
//!   scales: the weighted mean.
//! - **Additive layers** then add, in order, the clip's difference from a
//!   reference sample (by default the clip's first key): the rotation
//!   `q · slerp(1, q_ref⁻¹ q_clip, w)` (the difference in the joint's local
//!   frame), the translation `t + w (t_clip − t_ref)`, the scale
//!   `s ⊙ (1 + w (s_clip ⊘ s_ref − 1))` (a reference component under
//!   1e-6 adds nothing).
//! - **Masks** limit a layer to some joints and their descendants.
//! - **Morph weights** blend the same way (override: weighted mean with the
//!   mesh's defaults filling; additive: `m + w (m_clip − m_ref)`); masks
//!   name joints and do not limit them.
//!
//! Blending writes a full local transform for every joint some layer
//! touches; the others stay at rest. It allocates nothing once a
//! [`LayerScratch`] has blended one pose of the skeleton.

use glam::{Quat, Vec3};

use super::clip::{Clip, Wrap};
use super::error::SkinError;
use super::morph::MAX_WEIGHT;
use super::pose::{JointPose, Pose, UnitQuat};
use super::skeleton::{JointIndex, Skeleton, Transform};

/// The most layers one pose blends (a request limit the API shares).
pub const MAX_LAYERS: usize = 16;

/// An additive layer's reference scale components smaller than this add
/// no scale (their ratio would overflow f32).
const MIN_SCALE: f32 = 1e-6;

/// The joints a layer covers: the named joints and their descendants.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JointMask {
    covered: Vec<bool>,
}

impl JointMask {
    /// The mask of `roots` and every joint below them in `skeleton`
    /// (joints come parent before child, so one pass suffices).
    pub fn new(skeleton: &Skeleton, roots: &[JointIndex]) -> Self {
        let mut covered = vec![false; skeleton.len()];
        for r in roots {
            covered[r.get()] = true;
        }
        for j in skeleton.joints() {
            if let Some(p) = skeleton.parent(j)
                && covered[p.get()]
            {
                covered[j.get()] = true;
            }
        }
        Self { covered }
    }

    /// Whether joint `j` is covered.
    #[inline]
    pub fn covers(&self, j: JointIndex) -> bool {
        self.covered.get(j.get()).copied().unwrap_or(false)
    }

    /// How many joints are covered.
    pub fn count(&self) -> usize {
        self.covered.iter().filter(|c| **c).count()
    }
}

/// A clip at a time.
#[derive(Debug, Clone, Copy)]
pub struct ClipSample<'a> {
    /// The clip.
    pub clip: &'a Clip,
    /// Seconds.
    pub time: f32,
    /// Loop or clamp outside the clip's keys.
    pub wrap: Wrap,
}

impl<'a> ClipSample<'a> {
    /// The clip's first key: an additive layer's default reference.
    pub fn first_key(clip: &'a Clip) -> Self {
        Self {
            clip,
            time: clip.start(),
            wrap: Wrap::Clamp,
        }
    }
}

/// How a layer combines with the layers before it.
#[derive(Debug, Clone, Copy)]
pub enum Blend<'a> {
    /// Weighted average with the other override layers (and rest).
    Override,
    /// Adds the clip's difference from `reference`.
    Additive {
        /// The pose the difference is taken from.
        reference: ClipSample<'a>,
    },
}

/// One layer.
#[derive(Debug, Clone, Copy)]
pub struct Layer<'a> {
    /// The clip and time sampled.
    pub sample: ClipSample<'a>,
    /// In `[0, 1]`.
    pub weight: f32,
    /// Override or additive.
    pub blend: Blend<'a>,
    /// The joints it touches; every joint when `None`.
    pub mask: Option<&'a JointMask>,
}

impl Layer<'_> {
    fn covers(&self, j: JointIndex) -> bool {
        self.mask.is_none_or(|m| m.covers(j))
    }
}

/// One joint's running blend (its rotations are kept apart, in
/// [`LayerScratch`], for the mean).
#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    /// Total override weight that covers the joint (first pass).
    cover: f32,
    weight: f32,
    translation: Vec3,
    scale: Vec3,
    touched: bool,
}

impl Accumulator {
    fn add(&mut self, t: &Transform, w: f32) {
        if w <= 0.0 {
            return;
        }
        self.translation += t.translation * w;
        self.scale += t.scale * w;
        self.weight += w;
    }

    fn result(&self, rest: &Transform, rotation: Quat) -> Transform {
        if self.weight <= 0.0 {
            return *rest;
        }
        Transform {
            translation: self.translation / self.weight,
            rotation,
            scale: self.scale / self.weight,
        }
    }
}

/// Most refinements of the weighted mean of rotations (each a step of
/// the mean of the log maps; clips' rotations converge in a few).
pub const MEAN_STEPS: usize = 16;

/// The weighted mean of unit quaternions, on the sphere of rotations:
/// the rotation `q` where the weighted log maps `log(q⁻¹ qᵢ)` (each `qᵢ`
/// in `q`'s hemisphere) sum to zero (the Karcher mean). For two it is
/// their slerp, exactly; for any number it is independent of their order
/// and continuous in the weights, so a layer fading in or the weights
/// passing through a sum of one never make the pose jump. All of that
/// holds where the mean is unique: contributors within about 90° of each
/// other, as a joint's clips are; for rotations spread around a circle
/// (0°, ±120° at equal weights) every one is a mean and the start decides.
/// `None` when no weight is positive.
fn mean_rotation(rotations: &[(Quat, f32)]) -> Option<Quat> {
    let mut q: Option<Quat> = None;
    let (mut total, mut count) = (0.0f32, 0usize);
    // The iterated slerp: the answer for two, the start for more.
    for &(r, w) in rotations.iter().filter(|r| r.1 > 0.0) {
        q = Some(match q {
            None => r,
            Some(q) => q.slerp(r, w / (total + w)),
        });
        total += w;
        count += 1;
    }
    let mut q = q?.normalize();
    if count <= 2 {
        return Some(q);
    }
    for _ in 0..MEAN_STEPS {
        let mut step = Vec3::ZERO;
        for &(r, w) in rotations.iter().filter(|r| r.1 > 0.0) {
            let d = q.conjugate() * r;
            let d = if d.w < 0.0 { -d } else { d };
            step += d.to_scaled_axis() * w;
        }
        step /= total;
        q = (q * Quat::from_scaled_axis(step)).normalize();
        // Steps under 1e-6 rad are f32's rounding in the log maps.
        if step.length_squared() < 1e-12 {
            break;
        }
    }
    Some(q)
}

/// What blending needs between calls: two sampled poses and the running
/// sums, reused pose after pose.
#[derive(Debug, Clone, Default)]
pub struct LayerScratch {
    sample: Option<Pose>,
    reference: Option<Pose>,
    joints: Vec<Accumulator>,
    /// Per joint, the rest rotation and each override layer's, with its
    /// weight there (zero where its mask leaves the joint).
    rotations: Vec<(Quat, f32)>,
    blended: Vec<Transform>,
    morph_sum: Vec<f32>,
}

/// Blends `layers` into `out`: every joint some layer touches gets its full
/// local transform, the others rest; the morph weights start from
/// `defaults` (one per target, or empty). Refuses more than
/// [`MAX_LAYERS`] layers and weights outside `[0, 1]`.
pub fn blend_layers(
    skeleton: &Skeleton,
    layers: &[Layer<'_>],
    defaults: &[f32],
    scratch: &mut LayerScratch,
    out: &mut Pose,
) -> Result<(), SkinError> {
    check(layers)?;
    let n = skeleton.len();
    scratch.joints.clear();
    scratch.joints.resize(n, Accumulator::default());
    let slots = 1 + layers
        .iter()
        .filter(|l| matches!(l.blend, Blend::Override))
        .count();
    scratch.rotations.clear();
    // Room for the most layers once, so a later pose with more override
    // layers does not grow it.
    scratch.rotations.reserve(n * (MAX_LAYERS + 1));
    scratch.rotations.resize(n * slots, (Quat::IDENTITY, 0.0));
    let sample = pose_of(&mut scratch.sample, skeleton);
    let mut morph_cover = 0.0f32;
    // First pass: how much override weight covers each joint, so the rest
    // pose's share is known before anything is added.
    for l in layers.iter().filter(|l| matches!(l.blend, Blend::Override)) {
        morph_cover += l.weight;
        for j in skeleton.joints() {
            if l.covers(j) {
                scratch.joints[j.get()].cover += l.weight;
            }
        }
    }
    for j in skeleton.joints() {
        let acc = &mut scratch.joints[j.get()];
        acc.touched = acc.cover > 0.0;
        if acc.touched {
            let (rest, w) = (skeleton.rest(j), (1.0 - acc.cover).max(0.0));
            acc.add(rest, w);
            scratch.rotations[j.get() * slots] = (rest.rotation, w);
        }
    }
    let morph_rest = (1.0 - morph_cover).max(0.0);
    scratch.morph_sum.clear();
    scratch
        .morph_sum
        .extend(defaults.iter().map(|d| d * morph_rest));
    let overrides = layers.iter().filter(|l| matches!(l.blend, Blend::Override));
    for (slot, l) in (1..).zip(overrides) {
        sample_at(l.sample, defaults, sample);
        for j in skeleton.joints() {
            if l.covers(j) {
                let local = sample.joint(j).apply(skeleton.rest(j));
                scratch.joints[j.get()].add(&local, l.weight);
                scratch.rotations[j.get() * slots + slot] = (local.rotation, l.weight);
            }
        }
        for (s, m) in scratch.morph_sum.iter_mut().zip(sample.morph_weights()) {
            *s += l.weight * m;
        }
    }
    let morph_total = morph_rest + morph_cover;
    for s in &mut scratch.morph_sum {
        *s /= morph_total;
    }
    scratch.blended.clear();
    scratch.blended.extend(skeleton.joints().map(|j| {
        let rest = skeleton.rest(j);
        let rotations = &scratch.rotations[j.get() * slots..(j.get() + 1) * slots];
        let rotation = mean_rotation(rotations).unwrap_or(rest.rotation);
        scratch.joints[j.get()].result(rest, rotation)
    }));
    add_layers(skeleton, layers, defaults, scratch);
    write_pose(skeleton, scratch, out);
    Ok(())
}

fn check(layers: &[Layer<'_>]) -> Result<(), SkinError> {
    if layers.len() > MAX_LAYERS {
        return Err(SkinError::BadLayer {
            layer: MAX_LAYERS,
            reason: format!("{} layers, over the limit of {MAX_LAYERS}", layers.len()),
        });
    }
    for (i, l) in layers.iter().enumerate() {
        if !(0.0..=1.0).contains(&l.weight) {
            return Err(SkinError::BadLayer {
                layer: i,
                reason: format!("weight {} is not within [0, 1]", l.weight),
            });
        }
        let times = [Some(l.sample.time), reference_time(l)];
        if times.into_iter().flatten().any(|t| !t.is_finite()) {
            return Err(SkinError::BadLayer {
                layer: i,
                reason: "a time is not a finite number of seconds".into(),
            });
        }
    }
    Ok(())
}

fn reference_time(l: &Layer<'_>) -> Option<f32> {
    match l.blend {
        Blend::Override => None,
        Blend::Additive { reference } => Some(reference.time),
    }
}

/// The additive layers, in order, over the blended override result.
fn add_layers(
    skeleton: &Skeleton,
    layers: &[Layer<'_>],
    defaults: &[f32],
    scratch: &mut LayerScratch,
) {
    for l in layers {
        let Blend::Additive { reference } = l.blend else {
            continue;
        };
        if l.weight == 0.0 {
            continue;
        }
        let sample = pose_of(&mut scratch.sample, skeleton);
        sample_at(l.sample, defaults, sample);
        let refp = pose_of(&mut scratch.reference, skeleton);
        sample_at(reference, defaults, refp);
        let w = l.weight;
        for j in skeleton.joints() {
            if !l.covers(j) {
                continue;
            }
            let rest = skeleton.rest(j);
            let (c, r) = (sample.joint(j).apply(rest), refp.joint(j).apply(rest));
            let b = &mut scratch.blended[j.get()];
            let delta = (r.rotation.inverse() * c.rotation).normalize();
            b.rotation = (b.rotation * Quat::IDENTITY.slerp(delta, w)).normalize();
            b.translation += (c.translation - r.translation) * w;
            // A reference scale near zero has no ratio to speak of (and
            // would overflow one): that component adds nothing.
            let tiny = r.scale.abs().cmplt(Vec3::splat(MIN_SCALE));
            let ratio = Vec3::select(tiny, Vec3::ONE, c.scale / r.scale);
            b.scale *= Vec3::ONE + (ratio - Vec3::ONE) * w;
            scratch.joints[j.get()].touched = true;
        }
        let pairs = sample.morph_weights().iter().zip(refp.morph_weights());
        for (s, (m, mr)) in scratch.morph_sum.iter_mut().zip(pairs) {
            *s += w * (m - mr);
        }
    }
}

/// The scratch pose, sized for the skeleton.
fn pose_of<'p>(slot: &'p mut Option<Pose>, skeleton: &Skeleton) -> &'p mut Pose {
    let pose = slot.get_or_insert_with(|| Pose::for_skeleton(skeleton));
    if pose.len() != skeleton.len() {
        *pose = Pose::for_skeleton(skeleton);
    }
    pose
}

fn sample_at(s: ClipSample<'_>, defaults: &[f32], pose: &mut Pose) {
    pose.set_morph_weights(defaults);
    s.clip.sample_into(s.time, s.wrap, pose);
}

fn write_pose(skeleton: &Skeleton, scratch: &LayerScratch, out: &mut Pose) {
    if out.len() != skeleton.len() {
        *out = Pose::for_skeleton(skeleton);
    }
    for j in skeleton.joints() {
        let b = &scratch.blended[j.get()];
        let rest = skeleton.rest(j);
        // Additive layers of huge but finite clip values can overflow a
        // translation or a scale: that component stays at rest rather
        // than making a frame of NaN.
        let finite = |v: Vec3, rest: Vec3| if v.is_finite() { v } else { rest };
        *out.joint_mut(j) = if scratch.joints[j.get()].touched {
            JointPose {
                rotation: Some(UnitQuat::from_unit(b.rotation)),
                delta_rotation: None,
                translation: Some(finite(b.translation, rest.translation)),
                scale: Some(finite(b.scale, rest.scale)),
            }
        } else {
            JointPose::default()
        };
    }
    out.set_morph_weights(&scratch.morph_sum);
    for w in out.morph_weights_mut() {
        // Additive layers can push a weight past the rule the pose keeps.
        *w = if w.is_finite() {
            w.clamp(-MAX_WEIGHT, MAX_WEIGHT)
        } else {
            0.0
        };
    }
}
