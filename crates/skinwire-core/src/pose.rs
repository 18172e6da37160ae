//! Poses: per-joint overrides of the rest transform.
//!
//! For each joint a pose may give, each optionally:
//! - `rotation`, a local rotation that replaces the rest rotation (glTF
//!   animation semantics);
//! - `delta_rotation`, the paper's `T(j)`, composed after the rest local
//!   transform: the local rotation becomes `rot(j)·T(j)`. With a uniform rest
//!   scale this is exactly the paper's `R(j)·T(j)`; with a non-uniform one the
//!   delta acts in the joint's unscaled frame, so the local transform stays a
//!   translation-rotation-scale;
//! - `translation` and `scale`, which replace the rest values.
//!
//! Joints that are not named keep their rest transform. Quaternions are
//! `[x, y, z, w]`; a non-unit one is normalised, and a non-finite one or one
//! with norm below [`MIN_QUAT_NORM`] is refused with an error naming the joint.

use glam::{Quat, Vec3};

use super::error::{QuatError, SkinError};
use super::skeleton::{JointIndex, Skeleton, Transform};

/// Quaternions shorter than this carry no usable direction (their
/// normalisation would amplify rounding noise by more than 10^6).
pub const MIN_QUAT_NORM: f32 = 1e-6;

/// A unit quaternion, normalised from user input. Cannot hold NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnitQuat(Quat);

impl UnitQuat {
    /// Normalises `[x, y, z, w]`; refuses non-finite and near-zero input.
    pub fn new(xyzw: [f32; 4]) -> Result<Self, QuatError> {
        let q = Quat::from_array(xyzw);
        if !q.is_finite() {
            return Err(QuatError::NonFinite);
        }
        // Compute the norm in f64 so that huge but finite components do not
        // overflow to infinity and tiny ones do not underflow to zero.
        let norm = xyzw
            .iter()
            .map(|&c| (c as f64) * (c as f64))
            .sum::<f64>()
            .sqrt();
        if norm < MIN_QUAT_NORM as f64 {
            return Err(QuatError::TooSmall { norm: norm as f32 });
        }
        let inv = 1.0 / norm;
        Ok(Self(Quat::from_xyzw(
            (xyzw[0] as f64 * inv) as f32,
            (xyzw[1] as f64 * inv) as f32,
            (xyzw[2] as f64 * inv) as f32,
            (xyzw[3] as f64 * inv) as f32,
        )))
    }

    /// Wraps a quaternion that is already unit length (from the core's own math).
    pub(crate) fn from_unit(q: Quat) -> Self {
        Self(q)
    }

    /// Wraps a quaternion that is unit to f32 rounding (squared length
    /// within 1e-5 of 1) as it is, bit for bit, and `None` otherwise: for
    /// quaternions the core normalised itself and that come back (a
    /// stream's recipe), where normalising again could move a bit.
    pub fn from_normalised(q: Quat) -> Option<Self> {
        (q.is_finite() && (q.length_squared() - 1.0).abs() < 1e-5).then_some(Self(q))
    }

    /// The quaternion.
    #[inline]
    pub fn get(self) -> Quat {
        self.0
    }
}

/// The overrides for one joint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointPose {
    /// Replaces the rest rotation.
    pub rotation: Option<UnitQuat>,
    /// The paper's `T(j)`, applied after the (possibly replaced) rotation.
    pub delta_rotation: Option<UnitQuat>,
    /// Replaces the rest translation.
    pub translation: Option<Vec3>,
    /// Replaces the rest scale.
    pub scale: Option<Vec3>,
}

impl JointPose {
    /// The local transform this override gives on top of `rest`.
    #[inline]
    pub fn apply(&self, rest: &Transform) -> Transform {
        let base = self.rotation.map_or(rest.rotation, UnitQuat::get);
        let rotation = match self.delta_rotation {
            Some(d) => (base * d.get()).normalize(),
            None => base,
        };
        Transform {
            translation: self.translation.unwrap_or(rest.translation),
            rotation,
            scale: self.scale.unwrap_or(rest.scale),
        }
    }
}

/// A dense pose: one (possibly empty) override per joint of one skeleton.
///
/// It is allocated once per skeleton and refilled in place, so streams and
/// clip playback reuse it frame after frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    joints: Vec<JointPose>,
    /// Morph-target weights, one per target of the mesh (`MorphTargets`),
    /// or none: a pose without weights leaves every target at zero.
    morph: Vec<f32>,
}

impl Pose {
    /// The rest pose of a skeleton with `joint_count` joints.
    pub fn rest(joint_count: usize) -> Self {
        Self {
            joints: vec![JointPose::default(); joint_count],
            morph: Vec::new(),
        }
    }

    /// The rest pose sized for `skeleton`.
    pub fn for_skeleton(skeleton: &Skeleton) -> Self {
        Self::rest(skeleton.len())
    }

    /// Number of joints this pose is sized for.
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    /// Whether it is sized for an empty skeleton.
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    /// Clears every joint override, back to the rest pose, without
    /// freeing. Morph weights are left as they are: a clip writes the
    /// weights it animates over the mesh's defaults (glTF's rule), so the
    /// caller sets those.
    pub fn reset(&mut self) {
        self.joints.fill(JointPose::default());
    }

    /// The morph-target weights (empty: none given).
    pub fn morph_weights(&self) -> &[f32] {
        &self.morph
    }

    /// The morph-target weights to write.
    pub fn morph_weights_mut(&mut self) -> &mut [f32] {
        &mut self.morph
    }

    /// Sizes the morph-target weights to `n` (new ones zero), reusing the
    /// memory held.
    pub fn resize_morph_weights(&mut self, n: usize) {
        self.morph.resize(n, 0.0);
    }

    /// Sets the morph-target weights, reusing the memory held.
    pub fn set_morph_weights(&mut self, weights: &[f32]) {
        self.morph.clear();
        self.morph.extend_from_slice(weights);
    }

    /// The override for joint `j`.
    #[inline]
    pub fn joint(&self, j: JointIndex) -> &JointPose {
        &self.joints[j.get()]
    }

    /// Mutable override for joint `j`.
    #[inline]
    pub fn joint_mut(&mut self, j: JointIndex) -> &mut JointPose {
        &mut self.joints[j.get()]
    }

    /// All overrides, indexed by joint.
    pub fn as_slice(&self) -> &[JointPose] {
        &self.joints
    }

    /// The joints' poses, in joint order, to write (the length is the
    /// skeleton's and stays so).
    pub fn as_mut_slice(&mut self) -> &mut [JointPose] {
        &mut self.joints
    }

    /// Copies another pose of the same size into this one, without allocating.
    pub fn copy_from(&mut self, other: &Pose) {
        self.joints.copy_from_slice(&other.joints);
        self.set_morph_weights(&other.morph);
    }

    /// Writes into `out` the pose a fraction `u` of the way from `self` to
    /// `other`: rotations (replacing and delta) by shortest-path slerp,
    /// translations and scales linearly. A component one side leaves out is
    /// taken from the rest transform (the identity for a delta rotation).
    /// Morph weights are interpolated linearly (a side without weights
    /// counts as zeros). Allocates nothing when `out` is already sized for
    /// `skeleton` and its weights.
    pub fn interpolate_into(&self, other: &Pose, u: f32, skeleton: &Skeleton, out: &mut Pose) {
        if out.len() != skeleton.len() {
            *out = Pose::for_skeleton(skeleton);
        }
        for j in skeleton.joints() {
            let (a, b) = (self.joints.get(j.get()), other.joints.get(j.get()));
            let (a, b) = (
                a.copied().unwrap_or_default(),
                b.copied().unwrap_or_default(),
            );
            let rest = skeleton.rest(j);
            let rot = |x: Option<UnitQuat>, y: Option<UnitQuat>, default: Quat| match (x, y) {
                (None, None) => None,
                (x, y) => {
                    let qa = x.map_or(default, UnitQuat::get);
                    let qb = y.map_or(default, UnitQuat::get);
                    Some(UnitQuat::from_unit(qa.slerp(qb, u).normalize()))
                }
            };
            let vec = |x: Option<Vec3>, y: Option<Vec3>, default: Vec3| match (x, y) {
                (None, None) => None,
                (x, y) => Some(x.unwrap_or(default).lerp(y.unwrap_or(default), u)),
            };
            out.joints[j.get()] = JointPose {
                rotation: rot(a.rotation, b.rotation, rest.rotation),
                delta_rotation: rot(a.delta_rotation, b.delta_rotation, Quat::IDENTITY),
                translation: vec(a.translation, b.translation, rest.translation),
                scale: vec(a.scale, b.scale, rest.scale),
            };
        }
        let n = self.morph.len().max(other.morph.len());
        out.morph.resize(n, 0.0);
        for (t, w) in out.morph.iter_mut().enumerate() {
            let (a, b) = (self.morph.get(t), other.morph.get(t));
            let (a, b) = (a.copied().unwrap_or(0.0), b.copied().unwrap_or(0.0));
            *w = a + (b - a) * u;
        }
    }

    /// Sets one joint's override from raw components, validating each and
    /// naming the joint on error. `joint` is a name or a decimal index.
    pub fn set_raw(
        &mut self,
        skeleton: &Skeleton,
        joint: &str,
        raw: &RawJointPose,
    ) -> Result<(), SkinError> {
        let (j, entry) = self.parse_raw(skeleton, joint, raw)?;
        self.joints[j.get()] = entry;
        Ok(())
    }

    /// Replaces only the components `raw` gives of one joint's override,
    /// keeping the others (a request's joints over its clip layers).
    pub fn merge_raw(
        &mut self,
        skeleton: &Skeleton,
        joint: &str,
        raw: &RawJointPose,
    ) -> Result<(), SkinError> {
        let (j, entry) = self.parse_raw(skeleton, joint, raw)?;
        let old = &mut self.joints[j.get()];
        old.rotation = entry.rotation.or(old.rotation);
        old.delta_rotation = entry.delta_rotation.or(old.delta_rotation);
        old.translation = entry.translation.or(old.translation);
        old.scale = entry.scale.or(old.scale);
        Ok(())
    }

    fn parse_raw(
        &self,
        skeleton: &Skeleton,
        joint: &str,
        raw: &RawJointPose,
    ) -> Result<(JointIndex, JointPose), SkinError> {
        let j = skeleton.resolve(joint)?;
        if self.joints.len() != skeleton.len() {
            return Err(SkinError::Mismatch {
                what: "pose",
                got: self.joints.len(),
                expected: skeleton.len(),
                unit: "joints",
            });
        }
        let label = || skeleton.label(j);
        let quat = |q: [f32; 4]| {
            UnitQuat::new(q).map_err(|source| SkinError::BadQuaternion {
                joint: label(),
                source,
            })
        };
        let vec = |v: [f32; 3], what| {
            let v = Vec3::from_array(v);
            if v.is_finite() {
                Ok(v)
            } else {
                Err(SkinError::NonFinitePose {
                    joint: label(),
                    what,
                })
            }
        };
        let entry = JointPose {
            rotation: raw.rotation.map(quat).transpose()?,
            delta_rotation: raw.delta_rotation.map(quat).transpose()?,
            translation: raw.translation.map(|v| vec(v, "translation")).transpose()?,
            scale: raw.scale.map(|v| vec(v, "scale")).transpose()?,
        };
        Ok((j, entry))
    }
}

/// Unvalidated per-joint input, as it arrives from JSON or a caller.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RawJointPose {
    /// `[x, y, z, w]`, replaces the rest rotation.
    pub rotation: Option<[f32; 4]>,
    /// `[x, y, z, w]`, the paper's `T(j)`.
    pub delta_rotation: Option<[f32; 4]>,
    /// Replaces the rest translation.
    pub translation: Option<[f32; 3]>,
    /// Replaces the rest scale.
    pub scale: Option<[f32; 3]>,
}
