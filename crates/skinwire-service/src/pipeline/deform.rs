//! Posing and deforming a rig, and a whole answer made of one frame.

use super::error::{EncodeError, RequestError};
use super::source::{PoseSource, fill_pose_with};
use super::workspace::Workspace;
use crate::rig::Rig;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::{
    DeformOptions, Frame, JointCache, Method, MethodKind, Pose, SkinError, SkinnedMesh, deform_with,
};
use crate::wire::frame::{self, JsonFrame};

/// The core method for `kind`, with `binding` for bones blending.
pub fn method(kind: MethodKind, binding: &BonesBlendingBinding) -> Method<'_> {
    kind.with(binding)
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
    fill_pose_with(rig, source, &mut ws.pose, &mut ws.layers)?;
    deform_posed(rig, binding, settings, ws)?;
    Ok(())
}

/// Deforms the workspace's pose into its frame (reshaped for the normals
/// choice): [`deform`] after the pose is made, and a stream frame's
/// fallback (`render`).
pub fn deform_posed(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    settings: Settings,
    ws: &mut Workspace,
) -> Result<(), SkinError> {
    deform_pose(
        &rig.mesh,
        binding,
        settings,
        &ws.pose,
        &mut ws.cache,
        &mut ws.frame,
    )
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
        return Err(EncodeError::NotFinite(""));
    }
    Ok(match document {
        Document::Frame => {
            // Straight into the answer: one copy of the vertices.
            let mut out = Vec::with_capacity(frame::encoded_len(frame));
            frame::encode(0, frame, &mut out);
            out
        }
        Document::Json => serde_json::to_vec(&JsonFrame::of(frame))?,
        Document::Glb => crate::rig::export::posed_glb(rig, frame),
    })
}
