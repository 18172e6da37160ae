//! A stream's keyframe buffer: timestamped poses, kept sorted, sampled at a
//! playback time. Pure (no sockets, no clock), so it is tested apart from
//! the stream; the interpolation itself is the core's
//! (`Pose::interpolate_into`, slerp for rotations).

use std::collections::BTreeMap;

use crate::skin::{Pose, Skeleton};

/// Keyframe times as a total order (finite f64 seconds).
#[derive(Debug, Clone, Copy)]
struct TimeKey(f64);

impl PartialEq for TimeKey {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o).is_eq()
    }
}
impl Eq for TimeKey {}
impl PartialOrd for TimeKey {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for TimeKey {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}

/// Timestamped poses, at most `limit` of them.
#[derive(Debug, Clone)]
pub struct KeyframeBuffer {
    frames: BTreeMap<TimeKey, Pose>,
    limit: usize,
}

impl KeyframeBuffer {
    /// An empty buffer keeping at most `limit` keyframes (at least one).
    pub fn new(limit: usize) -> Self {
        Self {
            frames: BTreeMap::new(),
            limit: limit.max(1),
        }
    }

    /// Keyframes held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Adds a keyframe at `time` (seconds, finite: the caller range-checks
    /// it), in order whenever it arrives; one at an existing time replaces
    /// it; past the limit the oldest is dropped.
    pub fn insert(&mut self, time: f64, pose: Pose) {
        self.frames.insert(TimeKey(time), pose);
        while self.frames.len() > self.limit {
            self.frames.pop_first();
        }
    }

    /// Writes the pose at playback time `tau` into `out`: the interpolation
    /// of the keyframes around it, the first before the first, the last
    /// after the last, the rest pose (joints; weights as `out` holds them)
    /// if there is none. Then forgets the
    /// keyframes before the newest one at or before `tau`, which no later
    /// time needs (a late keyframe is still used: it sorts in after).
    pub fn sample_into(&mut self, tau: f64, skeleton: &Skeleton, out: &mut Pose) {
        let before = self
            .frames
            .range(..=TimeKey(tau))
            .next_back()
            .map(|(k, p)| (k.0, p));
        let after = self
            .frames
            .range(TimeKey(tau)..)
            .find(|(k, _)| k.0 > tau)
            .map(|(k, p)| (k.0, p));
        match (before, after) {
            (Some((ta, a)), Some((tb, b))) => {
                let u = ((tau - ta) / (tb - ta)) as f32;
                a.interpolate_into(b, u, skeleton, out);
            }
            (Some((_, p)), None) | (None, Some((_, p))) => out.copy_from(p),
            (None, None) => out.reset(),
        }
        if let Some((k, _)) = before {
            while self.frames.first_key_value().is_some_and(|(f, _)| f.0 < k) {
                self.frames.pop_first();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skin::pose::UnitQuat;
    use glam::Quat;

    fn posed(skel: &Skeleton, angle: f32) -> Pose {
        let mut p = Pose::for_skeleton(skel);
        let j = skel.index(1).unwrap();
        p.joint_mut(j).rotation =
            Some(UnitQuat::new(Quat::from_rotation_z(angle).to_array()).unwrap());
        p
    }

    fn angle(skel: &Skeleton, p: &Pose) -> f32 {
        let j = skel.index(1).unwrap();
        let q = p.joint(j).rotation.map_or(Quat::IDENTITY, UnitQuat::get);
        2.0 * q.z.atan2(q.w)
    }

    /// Out-of-order keyframes are sorted in; a time between two gives
    /// their slerp (for a rotation about one axis, the angle in
    /// proportion); before the first and after the last, those; the
    /// oldest are dropped past the limit and once played.
    #[test]
    fn keyframes_sort_interpolate_hold_and_forget() {
        use crate::skin::skeleton::{JointDesc, Transform};
        let joint = |name: &str, parent| JointDesc {
            name: name.into(),
            parent,
            rest: Transform::IDENTITY,
            inverse_bind: None,
        };
        let skel = &Skeleton::new(vec![joint("root", None), joint("arm", Some(0))]).unwrap();
        let mut buf = KeyframeBuffer::new(8);
        let mut out = Pose::for_skeleton(skel);
        buf.sample_into(0.5, skel, &mut out);
        assert_eq!(out, Pose::for_skeleton(skel), "empty: the rest pose");
        buf.insert(2.0, posed(skel, 0.8));
        buf.insert(1.0, posed(skel, 0.4));
        buf.insert(0.0, posed(skel, 0.0));
        buf.sample_into(1.25, skel, &mut out);
        assert!(
            (angle(skel, &out) - 0.5).abs() < 1e-5,
            "{}",
            angle(skel, &out)
        );
        assert_eq!(buf.len(), 2, "the keyframe at 0 is done once 1.25 plays");
        buf.sample_into(5.0, skel, &mut out);
        assert!(
            (angle(skel, &out) - 0.8).abs() < 1e-6,
            "after the last: the last"
        );
        // A keyframe at an existing time replaces it.
        buf.insert(2.0, posed(skel, 0.6));
        buf.sample_into(2.0, skel, &mut out);
        assert!((angle(skel, &out) - 0.6).abs() < 1e-6);
        // Before the first: the first.
        let mut early = KeyframeBuffer::new(8);
        early.insert(3.0, posed(skel, 0.3));
        early.sample_into(1.0, skel, &mut out);
        assert!((angle(skel, &out) - 0.3).abs() < 1e-6);
        // The limit drops the oldest.
        let mut small = KeyframeBuffer::new(3);
        for i in 0..5 {
            small.insert(i as f64, posed(skel, i as f32 * 0.1));
        }
        assert_eq!(small.len(), 3);
        small.sample_into(0.0, skel, &mut out);
        assert!(
            (angle(skel, &out) - 0.2).abs() < 1e-6,
            "keyframes 0 and 1 were dropped"
        );
    }
}
