//! A stream's playback mode: a stored clip or clip layers on the stream's
//! clock, and the crossfade (`fade_ms`) from the playback before it.
//!
//! A crossfade samples both playbacks at the tick and interpolates the two
//! poses (`Pose::interpolate_into`: slerp for rotations, linear for
//! translations, scales and morph weights) by the fraction of the fade
//! gone. The playback faded from keeps its own clock, so a walk fading
//! into a run keeps walking while it fades. A new `play` during a fade
//! fades from the pose on screen then, held still, so nothing jumps.

use std::sync::Arc;
use std::time::Duration;

use tokio::time::Instant;

use crate::pipeline::{self, LayerPlan, PoseSource, RequestError};
use crate::rig::Rig;
use crate::skin::Pose;
use crate::skin::clip::Wrap;
use crate::skin::layer::LayerScratch;

/// What a playback plays, resolved against the rig.
#[derive(Debug, Clone)]
pub(super) enum Played {
    /// A clip by index (checked), from its first key.
    Clip(usize),
    /// Clip layers, each from its own time.
    Layers(Arc<LayerPlan>),
}

/// One playback: what, how fast, and since when.
#[derive(Debug, Clone)]
pub(super) struct Playback {
    /// The clip or layers.
    pub played: Played,
    /// Seconds of clip per second.
    pub speed: f32,
    /// Loop or clamp at the end.
    pub wrap: Wrap,
    /// When it started.
    pub started: Instant,
}

impl Playback {
    /// Seconds of clip played at `at` (from the clip's first key, or added
    /// to every layer's time).
    pub fn advance(&self, at: Instant) -> f32 {
        self.speed * at.saturating_duration_since(self.started).as_secs_f32()
    }

    /// The playback time at `at`: the clip's time, or the layers' advance.
    pub fn time(&self, rig: &Rig, at: Instant) -> f32 {
        match &self.played {
            Played::Clip(index) => {
                pipeline::playback_time(rig.clips[*index].start(), 1.0, self.advance(at))
            }
            Played::Layers(_) => self.advance(at),
        }
    }

    /// Where the pose comes from at `at`.
    pub fn source<'a>(&'a self, rig: &Rig, at: Instant) -> PoseSource<'a> {
        let advance = self.advance(at);
        match &self.played {
            Played::Clip(index) => PoseSource::ClipIndex {
                index: *index,
                time: self.time(rig, at),
                wrap: self.wrap,
            },
            Played::Layers(plan) => PoseSource::Layers {
                plan,
                advance,
                wrap: self.wrap,
                pose: None,
            },
        }
    }
}

/// What a crossfade fades from.
#[derive(Debug, Clone)]
pub(super) enum FadeFrom {
    /// A playback, on its own clock.
    Playing(Playback),
    /// The pose of a fade that a new `play` cut short, held still.
    Still(Pose),
}

/// A crossfade from one playback (or a held pose) into the one now playing.
#[derive(Debug, Clone)]
pub(super) struct Fade {
    /// What it fades from.
    pub from: FadeFrom,
    /// When the fade started.
    pub started: Instant,
    /// How long it lasts (more than zero).
    pub length: Duration,
}

impl Fade {
    /// The fraction of the fade gone at `at`, or `None` once it is over.
    pub fn progress(&self, at: Instant) -> Option<f32> {
        let gone = at.saturating_duration_since(self.started).as_secs_f64();
        let u = gone / self.length.as_secs_f64();
        (u < 1.0).then_some(u as f32)
    }
}

/// The poses a crossfade samples, reused tick after tick.
#[derive(Debug, Default)]
pub(super) struct FadeScratch {
    from: Option<Pose>,
    to: Option<Pose>,
    layers: LayerScratch,
}

impl FadeScratch {
    /// Writes into `out` the pose `u` of the way from `fade.from` to
    /// `now`, both sampled at `at`.
    pub fn blend(
        &mut self,
        rig: &Rig,
        fade: &Fade,
        now: &Playback,
        u: f32,
        at: Instant,
        out: &mut Pose,
    ) -> Result<(), RequestError> {
        let skeleton = rig.mesh.skeleton();
        let from = match &fade.from {
            FadeFrom::Still(pose) => pose,
            FadeFrom::Playing(p) => {
                let from = self
                    .from
                    .get_or_insert_with(|| Pose::for_skeleton(skeleton));
                pipeline::fill_pose_with(rig, p.source(rig, at), from, &mut self.layers)?;
                &*from
            }
        };
        let to = self.to.get_or_insert_with(|| Pose::for_skeleton(skeleton));
        pipeline::fill_pose_with(rig, now.source(rig, at), to, &mut self.layers)?;
        from.interpolate_into(to, u, skeleton, out);
        Ok(())
    }
}
