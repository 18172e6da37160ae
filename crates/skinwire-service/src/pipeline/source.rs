//! Where a frame's pose comes from: a JSON pose, a stored clip at a time
//! (by name or by an index already checked), clip layers (with a JSON
//! pose over them), or a pose already in the workspace (a keyframe
//! stream's sample, a relayed recipe, a copy).

use crate::rig::{ClipSel, Rig};
use crate::skin::Pose;
use crate::skin::clip::Wrap;
use crate::wire::pose::PoseJson;

use super::error::RequestError;
use super::layers::LayerPlan;
use super::morph::{apply_morph, default_morph, fill_morph};
use crate::skin::layer::LayerScratch;

/// Where the pose comes from.
#[derive(Debug, Clone, Copy)]
pub enum PoseSource<'a> {
    /// Explicit joint overrides.
    Pose(&'a PoseJson),
    /// A stored clip, by name or index, sampled at `time` seconds.
    Clip {
        /// The clip, by name or index.
        clip: ClipSel<'a>,
        /// Seconds.
        time: f32,
        /// Clamp or loop outside the clip.
        wrap: Wrap,
    },
    /// A clip of the rig by an index checked against it (a stream's
    /// playback), sampled at `time` seconds.
    ClipIndex {
        /// Index into the rig's clips.
        index: usize,
        /// Seconds.
        time: f32,
        /// Clamp or loop outside the clip.
        wrap: Wrap,
    },
    /// Clip layers blended (`pipeline::layers`), then a pose's joints and
    /// morph weights written over the blend.
    Layers {
        /// The layers, resolved against the rig.
        plan: &'a LayerPlan,
        /// Seconds added to every layer's time (a playback's clock).
        advance: f32,
        /// The wrap of layers that do not give their own `loop`.
        wrap: Wrap,
        /// Applied last: the components it gives replace the blend's.
        pose: Option<&'a PoseJson>,
    },
    /// The workspace's pose as it is: sampled from keyframes, decoded
    /// from a recipe or copied in by the caller.
    Posed,
}

/// Fills `pose` from `source` (sized for the rig's skeleton); layers get
/// a scratch of their own (the frame pipeline's `Workspace` keeps one:
/// [`fill_pose_with`]).
pub fn fill_pose(rig: &Rig, source: PoseSource<'_>, pose: &mut Pose) -> Result<(), RequestError> {
    fill_pose_with(rig, source, pose, &mut LayerScratch::default())
}

/// Fills `pose` from `source`, blending layers in `scratch`.
pub fn fill_pose_with(
    rig: &Rig,
    source: PoseSource<'_>,
    pose: &mut Pose,
    scratch: &mut LayerScratch,
) -> Result<(), RequestError> {
    let finite = |time: f32| {
        if time.is_finite() {
            Ok(time)
        } else {
            Err(RequestError::BadTime(time))
        }
    };
    match source {
        PoseSource::Pose(p) => {
            p.apply(rig.mesh.skeleton(), pose)?;
            fill_morph(rig, &p.morph, pose)?;
        }
        PoseSource::Clip { clip, time, wrap } => {
            let time = finite(time)?;
            let (_, c) = rig
                .select_clip(clip)
                .ok_or_else(|| RequestError::UnknownClip(clip.to_string()))?;
            resize(rig, pose);
            default_morph(rig, pose);
            c.sample_into(time, wrap, pose);
        }
        PoseSource::ClipIndex { index, time, wrap } => {
            let time = finite(time)?;
            let c = rig
                .clips
                .get(index)
                .ok_or_else(|| RequestError::UnknownClip(index.to_string()))?;
            resize(rig, pose);
            default_morph(rig, pose);
            c.sample_into(time, wrap, pose);
        }
        PoseSource::Layers {
            plan,
            advance,
            wrap,
            pose: over,
        } => {
            resize(rig, pose);
            plan.blend_into(rig, finite(advance)?, wrap, scratch, pose)?;
            if let Some(p) = over {
                p.apply_over(rig.mesh.skeleton(), pose)?;
                apply_morph(rig, &p.morph, pose)?;
            }
        }
        PoseSource::Posed => {}
    }
    Ok(())
}

/// A pose for the rig's skeleton: a clip writes every joint it animates.
fn resize(rig: &Rig, pose: &mut Pose) {
    if pose.len() != rig.mesh.skeleton().len() {
        *pose = Pose::for_skeleton(rig.mesh.skeleton());
    }
}

/// The time of a clip played from its start at `speed` for `elapsed`
/// seconds (a stream's playback clock).
pub fn playback_time(clip_start: f32, speed: f32, elapsed: f32) -> f32 {
    clip_start + speed * elapsed
}
