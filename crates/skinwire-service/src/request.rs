//! One deformation request against a rig, the same for the REST API, the
//! WebSocket streams and the CLI: choose the pose (JSON or a clip at a
//! time), choose the method and binding, run the core.

use thiserror::Error;

use crate::rig::{ClipSel, Rig};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::clip::Wrap;
use crate::skin::{
    DeformOptions, Frame, JointCache, Method, MethodKind, Pose, SkinError, deform_with,
};
use crate::wire::WireError;
use crate::wire::pose::PoseJson;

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
}

/// Why a request failed.
#[derive(Debug, Error)]
pub enum RequestError {
    /// The pose JSON is wrong.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// The core refused.
    #[error(transparent)]
    Skin(#[from] SkinError),
    /// No such clip.
    #[error("the rig has no clip {0} (clips are listed in the rig summary)")]
    UnknownClip(String),
    /// A time that is not a finite number.
    #[error("time {0} is not a finite number of seconds")]
    BadTime(f32),
    /// The frame cannot be quantised for the `q16` encoding.
    #[error(transparent)]
    NotFinite(#[from] crate::wire::frame::NotFinite),
    /// The `mq16` encoder refused a `q16` frame of ours (a bug).
    #[error(transparent)]
    Mq16(#[from] crate::wire::mq16::Mq16Error),
}

/// The rig's selector for a clip a request names (`wire` and `rig` do not
/// know each other; this module joins them).
pub fn clip_sel(key: &crate::wire::select::ClipKey) -> ClipSel<'_> {
    match key {
        crate::wire::select::ClipKey::Name(n) => ClipSel::Name(n),
        crate::wire::select::ClipKey::Index(i) => ClipSel::Index(*i),
    }
}

/// Fills `pose` from `source`.
pub fn fill_pose(rig: &Rig, source: PoseSource<'_>, pose: &mut Pose) -> Result<(), RequestError> {
    match source {
        PoseSource::Pose(p) => p.apply(rig.mesh.skeleton(), pose)?,
        PoseSource::Clip { clip, time, wrap } => {
            if !time.is_finite() {
                return Err(RequestError::BadTime(time));
            }
            let (_, c) = rig
                .select_clip(clip)
                .ok_or_else(|| RequestError::UnknownClip(clip.to_string()))?;
            if pose.len() != rig.mesh.skeleton().len() {
                *pose = Pose::for_skeleton(rig.mesh.skeleton());
            }
            c.sample_into(time, wrap, pose);
        }
    }
    Ok(())
}

/// The core method for `kind`, with `binding` for bones blending.
pub fn method(kind: MethodKind, binding: &BonesBlendingBinding) -> Method<'_> {
    match kind {
        MethodKind::Rigid => Method::Rigid,
        MethodKind::Lbs => Method::Lbs,
        MethodKind::BonesBlending => Method::BonesBlending(binding),
        MethodKind::Dqs => Method::Dqs,
    }
}

/// How to deform: method, normals, threading.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// The method.
    pub kind: MethodKind,
    /// Compute normals too.
    pub normals: bool,
    /// Threads and kernel set.
    pub options: DeformOptions,
}

impl Settings {
    /// `kind`, with or without normals, on the default options.
    pub fn new(kind: MethodKind, normals: bool) -> Self {
        Self {
            kind,
            normals,
            options: DeformOptions::default(),
        }
    }
}

/// Poses and deforms `rig` into `frame`, reshaping it for the normals choice.
pub fn run(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    source: PoseSource<'_>,
    settings: Settings,
    pose: &mut Pose,
    cache: &mut JointCache,
    frame: &mut Frame,
) -> Result<(), RequestError> {
    fill_pose(rig, source, pose)?;
    frame.reshape(rig.mesh.vertex_count(), settings.normals);
    deform_with(
        &rig.mesh,
        pose,
        method(settings.kind, binding),
        cache,
        frame,
        settings.options,
    )?;
    Ok(())
}
