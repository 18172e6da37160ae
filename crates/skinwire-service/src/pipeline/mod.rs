//! The frame pipeline: pose source → deform → encode, the one place a
//! frame is made. REST (`deform`, `deform/batch`), both stream modes
//! (direct poses, playback, keyframes), the replica relay, the CLI's
//! `deform`, and `analyze`, `refine` and `report` where they pose a rig
//! all go through it, so a new kind of pose input (morph weights, clip
//! layers) is added here once.
//!
//! - [`source`]: where the pose comes from ([`PoseSource`]); [`keyframes`]
//!   holds a stream's timestamped poses.
//! - [`deform`] poses and deforms a rig into a [`Workspace`];
//!   [`deform_pose`] is its last step, for callers that hold a pose.
//! - [`render`] makes a stream frame straight into its outgoing buffer;
//!   [`encode_document`] a whole REST or CLI answer from a deformed frame.
//!
//! The encoders (`wire::frame`) take deformed arrays, or hand the pipeline
//! the output buffer's arrays to deform into; they never call the core.

pub mod keyframes;
pub mod render;
pub mod source;

use thiserror::Error;

use crate::rig::Rig;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::{
    DeformOptions, Frame, JointCache, Method, MethodKind, Pose, Skeleton, SkinError, SkinnedMesh,
    deform_with,
};
use crate::wire::WireError;
use crate::wire::frame::{self, JsonFrame, NotFinite};

pub use render::{FrameSpec, render};
pub use source::{PoseSource, clip_sel, fill_pose, playback_time};

/// Why a pose could not be made or deformed.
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
}

/// Why a deformed frame could not be encoded.
#[derive(Debug, Error)]
pub enum EncodeError {
    /// The frame has values beyond f32 range, which `q16`, JSON and glTF
    /// cannot carry (SKW1 `f32` carries IEEE floats as they are).
    #[error("the pose deforms vertices beyond f32 range (a scale or translation is too large){0}")]
    NotFinite(&'static str),
    /// The `mq16` encoder refused a `q16` frame of ours (a bug).
    #[error(transparent)]
    Mq16(#[from] crate::wire::mq16::Mq16Error),
}

impl From<NotFinite> for EncodeError {
    fn from(_: NotFinite) -> Self {
        EncodeError::NotFinite("; the q16 encoding needs finite values")
    }
}

/// Why a frame was not made: its pose and deformation, or its encoding.
#[derive(Debug, Error)]
pub enum FrameError {
    /// The pose or the deformation failed.
    #[error(transparent)]
    Request(#[from] RequestError),
    /// The encoding failed.
    #[error(transparent)]
    Encode(#[from] EncodeError),
}

impl From<SkinError> for FrameError {
    fn from(e: SkinError) -> Self {
        FrameError::Request(e.into())
    }
}

impl From<NotFinite> for FrameError {
    fn from(e: NotFinite) -> Self {
        FrameError::Encode(e.into())
    }
}

/// Everything one frame needs, reused frame after frame (a service pools
/// them per rig; the CLI makes one).
#[derive(Debug)]
pub struct Workspace {
    /// Forward kinematics and per-joint method data.
    pub cache: JointCache,
    /// The pose being deformed.
    pub pose: Pose,
    /// The deformed vertices.
    pub frame: Frame,
}

impl Workspace {
    /// A workspace for a skeleton and a vertex count.
    pub fn new(skeleton: &Skeleton, vertices: usize) -> Self {
        Self {
            cache: JointCache::new(skeleton),
            pose: Pose::for_skeleton(skeleton),
            // With room for normals, so a frame that asks for them does not
            // grow it later.
            frame: Frame::new(vertices, true),
        }
    }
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

/// Poses and deforms `rig` into `ws.frame`, reshaping it for the normals
/// choice.
pub fn deform(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    source: PoseSource<'_>,
    settings: Settings,
    ws: &mut Workspace,
) -> Result<(), RequestError> {
    fill_pose(rig, source, &mut ws.pose)?;
    deform_pose(
        &rig.mesh,
        binding,
        settings,
        &ws.pose,
        &mut ws.cache,
        &mut ws.frame,
    )?;
    Ok(())
}

/// Deforms `mesh` at `pose` into `frame` (reshaped for the normals
/// choice): the step every pipeline path ends in, for callers that hold
/// their own pose, cache and frame (`analyze`, `refine`, `report`).
pub fn deform_pose(
    mesh: &SkinnedMesh,
    binding: &BonesBlendingBinding,
    settings: Settings,
    pose: &Pose,
    cache: &mut JointCache,
    frame: &mut Frame,
) -> Result<(), SkinError> {
    frame.reshape(mesh.vertex_count(), settings.normals);
    deform_with(
        mesh,
        pose,
        method(settings.kind, binding),
        cache,
        frame,
        settings.options,
    )
}

/// A whole answer made of one deformed frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Document {
    /// The `SKW1` binary frame (`f32`, sequence 0).
    Frame,
    /// `{"positions": [...], "normals": [...]}`.
    Json,
    /// The posed mesh as a static GLB.
    Glb,
}

/// `frame` (deformed from `rig`) as a [`Document`].
pub fn encode_document(
    rig: &Rig,
    frame: &Frame,
    document: Document,
) -> Result<Vec<u8>, EncodeError> {
    // JSON has no infinities and glTF requires finite bounds: a pose whose
    // values overflow f32 (huge but finite scales or translations) is
    // refused for those formats. SKW1 carries IEEE floats as they are.
    if document != Document::Frame && !frame::all_finite(frame) {
        return Err(EncodeError::NotFinite(
            "; the SKW1 frame carries them as IEEE floats",
        ));
    }
    Ok(match document {
        Document::Frame => {
            // Straight into the answer: one copy of the vertices.
            let mut out = Vec::with_capacity(frame::encoded_len(frame));
            frame::encode(0, frame, &mut out);
            out
        }
        Document::Json => serde_json::to_vec(&JsonFrame::of(frame)).unwrap_or_default(),
        Document::Glb => crate::rig::export::posed_glb(rig, frame),
    })
}
