//! Keyframe clips: per-joint channels of `(times, values)` for rotation,
//! translation and scale, and channels of morph-target weights, sampled
//! into a [`Pose`].
//!
//! Interpolation follows glTF 2.0: `LINEAR` (shortest-path slerp for
//! rotations), `STEP`, and `CUBICSPLINE` (Hermite, with per-key in- and
//! out-tangents scaled by the key interval; rotations are normalised
//! afterwards). Sampling before the first key gives the first value, after
//! the last the last value ([`Wrap::Clamp`]), or the clip repeats over
//! `[start, end)` ([`Wrap::Loop`]).

use glam::{Quat, Vec4};

use super::error::SkinError;
use super::morph::within;
use super::pose::{Pose, UnitQuat};
use super::skeleton::JointIndex;

/// How values between keys are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Linear, with spherical linear interpolation for rotations.
    Linear,
    /// The previous key's value.
    Step,
    /// Cubic Hermite spline with explicit tangents (glTF `CUBICSPLINE`).
    CubicSpline,
}

/// Which local property a channel drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Property {
    /// Translation, 3 components.
    Translation,
    /// Rotation quaternion `[x, y, z, w]`, 4 components.
    Rotation,
    /// Scale, 3 components.
    Scale,
}

impl Property {
    fn components(self) -> usize {
        match self {
            Property::Rotation => 4,
            _ => 3,
        }
    }
}

/// What happens outside the clip's time range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wrap {
    /// Hold the first value before the first key and the last after the last.
    #[default]
    Clamp,
    /// Repeat the clip over `[start, end)`.
    Loop,
}

/// A channel's keys: at least one, finite and non-decreasing times, and
/// `per_key` values a key (`× 3` for cubic splines, which store in-tangent,
/// value and out-tangent), each finite and within `±max`.
fn check_keys(
    times: &[f32],
    values: &[f32],
    per_key: usize,
    interpolation: Interpolation,
    max: f32,
) -> Result<(), String> {
    if times.is_empty() {
        return Err("no keyframes".into());
    }
    if times.iter().any(|t| !t.is_finite()) {
        return Err("a key time is not finite".into());
    }
    if let Some(w) = times.windows(2).position(|w| w[1] < w[0]) {
        return Err(format!("key times decrease at key {}", w + 1));
    }
    let per_key = per_key
        * match interpolation {
            Interpolation::CubicSpline => 3,
            _ => 1,
        };
    if values.len() != times.len() * per_key {
        return Err(format!(
            "{} values for {} keys, expected {}",
            values.len(),
            times.len(),
            times.len() * per_key
        ));
    }
    if values.iter().any(|v| !within(*v, max)) {
        return Err(if max == f32::MAX {
            "a key value is not finite".into()
        } else {
            format!("a key value is not a finite number within ±{max}")
        });
    }
    Ok(())
}

/// One animated property of one joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    joint: JointIndex,
    property: Property,
    interpolation: Interpolation,
    times: Vec<f32>,
    values: Vec<f32>,
}

impl Channel {
    /// Validates keys: at least one, finite and non-decreasing times, and
    /// `times × components` values (`× 3` for cubic splines, which store
    /// in-tangent, value, out-tangent per key).
    pub fn new(
        joint: JointIndex,
        property: Property,
        interpolation: Interpolation,
        times: Vec<f32>,
        values: Vec<f32>,
    ) -> Result<Self, SkinError> {
        check_keys(
            &times,
            &values,
            property.components(),
            interpolation,
            f32::MAX,
        )
        .map_err(|reason| SkinError::BadChannel {
            joint: joint.get(),
            reason,
        })?;
        Ok(Self {
            joint,
            property,
            interpolation,
            times,
            values,
        })
    }

    /// The joint it drives.
    pub fn joint(&self) -> JointIndex {
        self.joint
    }

    /// The property it drives.
    pub fn property(&self) -> Property {
        self.property
    }

    /// The interpolation.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// Key times.
    pub fn times(&self) -> &[f32] {
        &self.times
    }

    /// Key values, flat.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// The value of key `k` (for cubic splines, the value, not a tangent).
    fn key(&self, k: usize) -> Vec4 {
        let c = self.property.components();
        let base = match self.interpolation {
            Interpolation::CubicSpline => (3 * k + 1) * c,
            _ => k * c,
        };
        let v = &self.values[base..base + c];
        Vec4::new(v[0], v[1], v[2], if c == 4 { v[3] } else { 0.0 })
    }

    /// Cubic spline tangent of key `k`: `which` 0 is in, 2 is out.
    fn tangent(&self, k: usize, which: usize) -> Vec4 {
        let c = self.property.components();
        let v = &self.values[(3 * k + which) * c..(3 * k + which + 1) * c];
        Vec4::new(v[0], v[1], v[2], if c == 4 { v[3] } else { 0.0 })
    }

    /// The value at `time` (clamped to the key range), as 4 components.
    pub fn sample(&self, time: f32) -> Vec4 {
        let times = &self.times;
        let i = times.partition_point(|&k| k <= time);
        if i == 0 {
            return self.key(0);
        }
        if i == times.len() {
            return self.key(times.len() - 1);
        }
        let (k0, k1) = (i - 1, i);
        let dt = times[k1] - times[k0];
        let u = if dt > 0.0 {
            (time - times[k0]) / dt
        } else {
            0.0
        };
        match self.interpolation {
            Interpolation::Step => self.key(k0),
            Interpolation::Linear => {
                let (a, b) = (self.key(k0), self.key(k1));
                if self.property == Property::Rotation {
                    let qa = Quat::from_vec4(a).normalize();
                    let qb = Quat::from_vec4(b).normalize();
                    Vec4::from(qa.slerp(qb, u))
                } else {
                    a.lerp(b, u)
                }
            }
            Interpolation::CubicSpline => {
                let (u2, u3) = (u * u, u * u * u);
                let p0 = self.key(k0);
                let m0 = self.tangent(k0, 2) * dt;
                let p1 = self.key(k1);
                let m1 = self.tangent(k1, 0) * dt;
                p0 * (2.0 * u3 - 3.0 * u2 + 1.0)
                    + m0 * (u3 - 2.0 * u2 + u)
                    + p1 * (-2.0 * u3 + 3.0 * u2)
                    + m1 * (u3 - u2)
            }
        }
    }
}

/// The morph-target weights of one mesh instance over time: targets
/// `first..first + count` of the pose's weights (glTF's `weights` path).
#[derive(Debug, Clone, PartialEq)]
pub struct WeightChannel {
    first: usize,
    count: usize,
    interpolation: Interpolation,
    times: Vec<f32>,
    values: Vec<f32>,
}

impl WeightChannel {
    /// Validates keys as [`Channel::new`] does, with `count` values per
    /// key (`× 3` for cubic splines).
    pub fn new(
        first: usize,
        count: usize,
        interpolation: Interpolation,
        times: Vec<f32>,
        values: Vec<f32>,
    ) -> Result<Self, SkinError> {
        let bad = |reason: String| SkinError::BadWeightChannel { first, reason };
        if count == 0 {
            return Err(bad("no targets".into()));
        }
        check_keys(
            &times,
            &values,
            count,
            interpolation,
            crate::morph::MAX_WEIGHT,
        )
        .map_err(bad)?;
        Ok(Self {
            first,
            count,
            interpolation,
            times,
            values,
        })
    }

    /// The first target it drives, and how many.
    pub fn targets(&self) -> (usize, usize) {
        (self.first, self.count)
    }

    /// The interpolation.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// Key times.
    pub fn times(&self) -> &[f32] {
        &self.times
    }

    /// Key values, flat (`count` per key, `3 × count` for cubic splines:
    /// in-tangents, values, out-tangents).
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// Weight `w` of key `k`: `which` 1 is the value of a cubic spline's
    /// key, 0 its in-tangent, 2 its out-tangent.
    fn at(&self, k: usize, which: usize, w: usize) -> f32 {
        match self.interpolation {
            Interpolation::CubicSpline => self.values[(3 * k + which) * self.count + w],
            _ => self.values[k * self.count + w],
        }
    }

    /// Writes the weights at `time` (clamped to the key range) into `out`,
    /// `count` of them.
    pub fn sample_into(&self, time: f32, out: &mut [f32]) {
        let times = &self.times;
        let i = times.partition_point(|&k| k <= time);
        let last = times.len() - 1;
        let (k0, k1, u) = match i {
            0 => (0, 0, 0.0),
            i if i == times.len() => (last, last, 0.0),
            i => {
                let dt = times[i] - times[i - 1];
                (
                    i - 1,
                    i,
                    if dt > 0.0 {
                        (time - times[i - 1]) / dt
                    } else {
                        0.0
                    },
                )
            }
        };
        let dt = times[k1] - times[k0];
        for (w, o) in out.iter_mut().enumerate().take(self.count) {
            let (a, b) = (self.at(k0, 1, w), self.at(k1, 1, w));
            *o = match self.interpolation {
                Interpolation::Step => a,
                Interpolation::Linear => a + (b - a) * u,
                Interpolation::CubicSpline => {
                    let (u2, u3) = (u * u, u * u * u);
                    let m0 = self.at(k0, 2, w) * dt;
                    let m1 = self.at(k1, 0, w) * dt;
                    a * (2.0 * u3 - 3.0 * u2 + 1.0)
                        + m0 * (u3 - 2.0 * u2 + u)
                        + b * (-2.0 * u3 + 3.0 * u2)
                        + m1 * (u3 - u2)
                }
            };
        }
    }
}

/// A named set of channels.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    name: String,
    channels: Vec<Channel>,
    weights: Vec<WeightChannel>,
    start: f32,
    end: f32,
}

impl Clip {
    /// A clip over the union of its channels' key ranges.
    pub fn new(name: impl Into<String>, channels: Vec<Channel>) -> Self {
        Self::with_weights(name, channels, Vec::new())
    }

    /// A clip of joint channels and morph-weight channels, over the union
    /// of their key ranges.
    pub fn with_weights(
        name: impl Into<String>,
        channels: Vec<Channel>,
        weights: Vec<WeightChannel>,
    ) -> Self {
        let times = channels
            .iter()
            .map(|c| &c.times)
            .chain(weights.iter().map(|w| &w.times));
        let (start, end) = times.fold((f32::INFINITY, f32::NEG_INFINITY), |(s, e), t| {
            (s.min(t[0]), e.max(*t.last().unwrap_or(&0.0)))
        });
        let (start, end) = if start > end {
            (0.0, 0.0)
        } else {
            (start, end)
        };
        Self {
            name: name.into(),
            channels,
            weights,
            start,
            end,
        }
    }

    /// Its morph-weight channels.
    pub fn weight_channels(&self) -> &[WeightChannel] {
        &self.weights
    }

    /// The clip's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its channels.
    pub fn channels(&self) -> &[Channel] {
        &self.channels
    }

    /// Time of the first key.
    pub fn start(&self) -> f32 {
        self.start
    }

    /// Time of the last key.
    pub fn end(&self) -> f32 {
        self.end
    }

    /// `end − start`.
    pub fn duration(&self) -> f32 {
        self.end - self.start
    }

    /// Maps a playback time into the clip's range according to `wrap`.
    pub fn wrap_time(&self, time: f32, wrap: Wrap) -> f32 {
        let d = self.duration();
        match wrap {
            Wrap::Loop if d > 0.0 => self.start + (time - self.start).rem_euclid(d),
            _ => time,
        }
    }

    /// Resets `pose`'s joints to rest and writes every channel's value at
    /// `time`; the weights its weight channels drive are written over the
    /// pose's (those past the pose's weights are skipped). Allocates nothing.
    pub fn sample_into(&self, time: f32, wrap: Wrap, pose: &mut Pose) {
        let t = self.wrap_time(time, wrap);
        pose.reset();
        let weights = pose.morph_weights_mut();
        for ch in &self.weights {
            if let Some(out) = weights.get_mut(ch.first..ch.first + ch.count) {
                ch.sample_into(t, out);
            }
        }
        for ch in &self.channels {
            if ch.joint.get() >= pose.len() {
                continue;
            }
            let v = ch.sample(t);
            let jp = pose.joint_mut(ch.joint);
            match ch.property {
                Property::Translation => jp.translation = Some(v.truncate()),
                Property::Scale => jp.scale = Some(v.truncate()),
                Property::Rotation => {
                    let q = Quat::from_vec4(v);
                    let len = q.length();
                    // A spline may pass through zero between antipodal keys;
                    // then there is no rotation to report, so the rest stays.
                    if len > 1e-6 {
                        jp.rotation = Some(UnitQuat::from_unit(q / len));
                    }
                }
            }
        }
    }
}
