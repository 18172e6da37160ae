//! Frame recipes: what travels between replicas for a channel frame
//! (`--fanout nats://`), so that each replica deforms for its own viewers
//! the frame the poster's replica made, bit for bit.
//!
//! A recipe is the fully resolved input of one frame, not the client's
//! message: the pose after clip sampling or keyframe interpolation, the
//! method, the encoding, and for `q16` the quantisation hint the poster's
//! stream had before the frame (the box depends on the frames before it).
//!
//! Layout, little-endian:
//! `b"SKR1"`, `seq: u32`, `method: u8`, `flags: u8` (1 normals, 2 q16,
//! 4 bounds trailer), `hint` ([`Q16Hint::to_bytes`], `q16` only),
//! `joints: u16`, then per joint a byte of which overrides follow
//! (1 rotation, 2 delta rotation, 4 translation, 8 scale) and their `f32`
//! components, bit for bit; then, with flag 8, the pose's morph weights:
//! `count: u32` and `count` `f32`s. (A replica from before morph targets
//! refuses a recipe with weights, as it refuses any it cannot read.)

use glam::{Quat, Vec3};

use super::frame::{Encoding, Q16Hint};
use crate::skin::pose::{JointPose, UnitQuat};
use crate::skin::{MethodKind, Pose};

const MAGIC: &[u8; 4] = b"SKR1";
const NORMALS: u8 = 1;
const Q16: u8 = 2;
const BOUNDS: u8 = 4;
const MORPH: u8 = 8;
const HAS_ROTATION: u8 = 1;
const HAS_DELTA: u8 = 2;
const HAS_TRANSLATION: u8 = 4;
const HAS_SCALE: u8 = 8;

/// How a frame is made, besides its pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecipeHead {
    /// The frame's sequence number.
    pub seq: u32,
    /// The method.
    pub method: MethodKind,
    /// Normals too.
    pub normals: bool,
    /// `f32` or `q16`.
    pub encoding: Encoding,
    /// `f32` frames with the bounds trailer.
    pub bounds: bool,
    /// The stream's `q16` hint before this frame (`q16` only).
    pub hint: Q16Hint,
}

fn method_code(m: MethodKind) -> u8 {
    match m {
        MethodKind::Rigid => 0,
        MethodKind::Lbs => 1,
        MethodKind::BonesBlending => 2,
        MethodKind::Dqs => 3,
        MethodKind::Cor => 4,
    }
}

fn method_of(code: u8) -> Option<MethodKind> {
    Some(match code {
        0 => MethodKind::Rigid,
        1 => MethodKind::Lbs,
        2 => MethodKind::BonesBlending,
        3 => MethodKind::Dqs,
        4 => MethodKind::Cor,
        _ => return None,
    })
}

/// Writes the recipe of `head` and `pose` into `out` (cleared first; no
/// allocation once `out` has grown to a recipe's size).
pub fn encode(head: &RecipeHead, pose: &Pose, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&head.seq.to_le_bytes());
    out.push(method_code(head.method));
    let q16 = head.encoding == Encoding::Q16;
    let bit = |on: bool, flag: u8| if on { flag } else { 0 };
    let weights = pose.morph_weights();
    out.push(
        bit(head.normals, NORMALS)
            | bit(q16, Q16)
            | bit(head.bounds, BOUNDS)
            | bit(!weights.is_empty(), MORPH),
    );
    if q16 {
        out.extend_from_slice(&head.hint.to_bytes());
    }
    out.extend_from_slice(&(pose.len() as u16).to_le_bytes());
    let put = |xs: &[f32], out: &mut Vec<u8>| {
        for x in xs {
            out.extend_from_slice(&x.to_le_bytes());
        }
    };
    for j in pose.as_slice() {
        out.push(
            bit(j.rotation.is_some(), HAS_ROTATION)
                | bit(j.delta_rotation.is_some(), HAS_DELTA)
                | bit(j.translation.is_some(), HAS_TRANSLATION)
                | bit(j.scale.is_some(), HAS_SCALE),
        );
        if let Some(q) = j.rotation {
            put(&q.get().to_array(), out);
        }
        if let Some(q) = j.delta_rotation {
            put(&q.get().to_array(), out);
        }
        if let Some(v) = j.translation {
            put(&v.to_array(), out);
        }
        if let Some(v) = j.scale {
            put(&v.to_array(), out);
        }
    }
    if !weights.is_empty() {
        out.extend_from_slice(&(weights.len() as u32).to_le_bytes());
        put(weights, out);
    }
}

/// A cursor over a recipe.
struct Cursor<'a>(&'a [u8]);

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let (head, rest) = self.0.split_at_checked(N)?;
        self.0 = rest;
        head.try_into().ok()
    }

    fn floats<const N: usize>(&mut self) -> Option<[f32; N]> {
        let mut v = [0.0; N];
        for x in &mut v {
            *x = f32::from_le_bytes(self.take()?);
            if !x.is_finite() {
                return None;
            }
        }
        Some(v)
    }

    /// A quaternion that must be unit length already (a recipe carries
    /// the core's own, normalised ones; re-normalising could move a bit).
    fn unit(&mut self) -> Option<UnitQuat> {
        let q = Quat::from_array(self.floats()?);
        UnitQuat::from_normalised(q)
    }
}

/// Reads a recipe into `pose` (sized for the rig's skeleton): its head, or
/// `None` if it is not a recipe for a skeleton of `pose.len()` joints (short,
/// long, an unknown method, a non-finite or non-unit number). `pose` is
/// only written when the whole recipe is sound.
pub fn decode(bytes: &[u8], pose: &mut Pose) -> Option<RecipeHead> {
    let mut c = Cursor(bytes);
    if &c.take::<4>()? != MAGIC {
        return None;
    }
    let seq = u32::from_le_bytes(c.take()?);
    let method = method_of(c.take::<1>()?[0])?;
    let [flags] = c.take()?;
    let q16 = flags & Q16 != 0;
    let hint = if q16 {
        Q16Hint::from_bytes(&c.take::<{ Q16Hint::BYTES }>()?)?
    } else {
        Q16Hint::default()
    };
    if usize::from(u16::from_le_bytes(c.take()?)) != pose.len() {
        return None;
    }
    // Checked whole before the pose is touched: two passes, no allocation.
    let body = c.0;
    for write in [false, true] {
        let mut c = Cursor(body);
        for i in 0..pose.len() {
            let [mask] = c.take()?;
            let mut j = JointPose::default();
            if mask & !(HAS_ROTATION | HAS_DELTA | HAS_TRANSLATION | HAS_SCALE) != 0 {
                return None;
            }
            if mask & HAS_ROTATION != 0 {
                j.rotation = Some(c.unit()?);
            }
            if mask & HAS_DELTA != 0 {
                j.delta_rotation = Some(c.unit()?);
            }
            if mask & HAS_TRANSLATION != 0 {
                j.translation = Some(Vec3::from_array(c.floats()?));
            }
            if mask & HAS_SCALE != 0 {
                j.scale = Some(Vec3::from_array(c.floats()?));
            }
            if write {
                pose.as_mut_slice()[i] = j;
            }
        }
        let count = if flags & MORPH != 0 {
            u32::from_le_bytes(c.take()?) as usize
        } else {
            0
        };
        // Four bytes a weight must follow before anything is sized by `count`.
        if c.0.len() != count.checked_mul(4)? {
            return None;
        }
        if write {
            pose.resize_morph_weights(count);
        }
        for k in 0..count {
            let [w] = c.floats::<1>()?;
            if write {
                pose.morph_weights_mut()[k] = w;
            }
        }
    }
    Some(RecipeHead {
        seq,
        method,
        normals: flags & NORMALS != 0,
        encoding: if q16 { Encoding::Q16 } else { Encoding::F32 },
        bounds: flags & BOUNDS != 0,
        hint,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn head() -> RecipeHead {
        RecipeHead {
            seq: 7,
            method: MethodKind::Dqs,
            normals: true,
            encoding: Encoding::F32,
            bounds: true,
            hint: Q16Hint::default(),
        }
    }

    #[test]
    fn a_pose_round_trips_bit_for_bit() {
        // Every kind of override, on some joints, with rotations the core
        // would make (unit, not exactly representable).
        let mut a = Pose::rest(5);
        let q = |angle: f32, axis: Vec3| {
            UnitQuat::from_normalised(Quat::from_axis_angle(axis.normalize(), angle)).unwrap()
        };
        a.as_mut_slice()[0].rotation = Some(q(0.3, Vec3::new(1.0, 2.0, 3.0)));
        a.as_mut_slice()[1].delta_rotation = Some(q(1.1, Vec3::Y));
        a.as_mut_slice()[1].translation = Some(Vec3::new(0.1, -2.5, 1e-7));
        a.as_mut_slice()[3].scale = Some(Vec3::new(1.0, 0.5, 3.0));
        a.as_mut_slice()[4].rotation = Some(q(-2.0, Vec3::X));
        let mut morphed = a.clone();
        morphed.set_morph_weights(&[0.25, -1.5, 1e-9]);
        let q16 = RecipeHead {
            encoding: Encoding::Q16,
            hint: Q16Hint::sticky(),
            ..head()
        };
        for (head, a) in [(head(), &morphed), (head(), &a), (q16, &a), (q16, &morphed)] {
            let mut msg = Vec::new();
            encode(&head, a, &mut msg);
            // A pose that held other weights takes the recipe's, or none.
            let mut b = Pose::rest(5);
            b.set_morph_weights(&[9.0; 7]);
            assert_eq!(decode(&msg, &mut b), Some(head));
            assert_eq!(*a, b);
        }
    }

    #[test]
    fn damaged_recipes_are_refused_and_leave_the_pose_alone() {
        let mut a = Pose::rest(3);
        a.as_mut_slice()[0].rotation = Some(UnitQuat::from_normalised(Quat::IDENTITY).unwrap());
        a.as_mut_slice()[2].translation = Some(Vec3::new(1.0, 2.0, 3.0));
        let mut msg = Vec::new();
        encode(&head(), &a, &mut msg);
        let untouched = Pose::rest(3);
        let mut b = untouched.clone();
        let joints_at = 4 + 4 + 2;
        let mut bad = Vec::new();
        bad.push(msg[..msg.len() - 1].to_vec());
        bad.push([&msg[..], &[0]].concat());
        let mut nan = msg.clone();
        nan[joints_at + 3..joints_at + 7].copy_from_slice(&f32::NAN.to_le_bytes());
        bad.push(nan);
        let mut long_quat = msg.clone();
        long_quat[joints_at + 3..joints_at + 7].copy_from_slice(&2.0f32.to_le_bytes());
        bad.push(long_quat);
        let mut method = msg.clone();
        method[8] = 9;
        bad.push(method);
        let mut magic = msg.clone();
        magic[0] = b'X';
        bad.push(magic);
        // Weights: a count past the bytes that follow, or a NaN weight.
        let mut weighted = a.clone();
        weighted.set_morph_weights(&[0.5, 0.5]);
        let mut wmsg = Vec::new();
        encode(&head(), &weighted, &mut wmsg);
        let count_at = wmsg.len() - 12;
        let mut huge = wmsg.clone();
        huge[count_at..count_at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        bad.push(huge);
        let mut nan_weight = wmsg.clone();
        let last = nan_weight.len() - 4;
        nan_weight[last..].copy_from_slice(&f32::NAN.to_le_bytes());
        bad.push(nan_weight);
        bad.push(wmsg[..wmsg.len() - 4].to_vec());
        for m in &bad {
            assert_eq!(decode(m, &mut b), None);
            assert_eq!(b, untouched);
        }
        // Another skeleton's recipe.
        let mut four = Pose::rest(4);
        assert_eq!(decode(&msg, &mut four), None);
    }
}
