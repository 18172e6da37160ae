//! A stream frame from a posed workspace, deformed straight into the
//! buffer that goes on the wire: the step that the poster's stream and the
//! relay (a replica rendering another's recipe) share, so that both make
//! the same bytes from the same pose.

use bytes::{Bytes, BytesMut};

use super::deform::{Settings, deform_posed, method};
use super::error::FrameError;
use super::workspace::Workspace;
use crate::rig::Rig;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::{DeformOptions, Method, MethodKind, deform_into, deform_lbs_quantised};
use crate::wire::frame::{self, Encoding, Q16Hint};

/// How one frame is made from a posed workspace.
#[derive(Debug, Clone, Copy)]
pub struct FrameSpec {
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
    /// Threads and kernel set.
    pub options: DeformOptions,
}

/// Deforms `ws.pose` with `spec` into `buf` (reused): the frame and, for
/// `q16`, whether the fused LBS kernel wrote it (`Some(true)`) or the
/// floats were quantised after (`Some(false)`). `hint` is the stream's
/// `q16` state: it learns this frame's bounds.
pub fn render(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    ws: &mut Workspace,
    spec: &FrameSpec,
    hint: &mut Q16Hint,
    mut buf: BytesMut,
) -> Result<(Bytes, Option<bool>), FrameError> {
    let fused = match spec.encoding {
        Encoding::Q16 => Some(q16(rig, binding, ws, spec, hint, &mut buf)?),
        Encoding::F32 => {
            f32(rig, binding, ws, spec, &mut buf)?;
            if spec.bounds {
                frame::append_bounds(&mut buf)?;
            }
            None
        }
    };
    Ok((buf.freeze(), fused))
}

/// A `q16` frame: LBS goes straight from the kernel into 16-bit integers
/// (over the joints' moved rest boxes) when it can. Otherwise the core
/// writes floats into the workspace, not the wire, since quantising reads
/// the whole frame for its bounds first. `true` if the kernel wrote it.
fn q16(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    ws: &mut Workspace,
    spec: &FrameSpec,
    hint: &mut Q16Hint,
    buf: &mut BytesMut,
) -> Result<bool, FrameError> {
    let (mesh, n, normals) = (&rig.mesh, rig.mesh.vertex_count(), spec.normals);
    let out = frame::sized(buf, Encoding::Q16.frame_len(n, normals));
    let method = method(spec.method, binding);
    if matches!(method, Method::Lbs)
        && let Some((q, qn)) = frame::q16_arrays(n, normals, out)
        && let Some(f) =
            deform_lbs_quantised(mesh, &ws.pose, &mut ws.cache, spec.options.backend, q, qn)?
        && frame::finish_q16_fused(spec.seq, n, normals, out, hint, &f)
    {
        return Ok(true);
    }
    into_workspace(rig, binding, ws, spec)?;
    frame::encode_q16_hinted(spec.seq, &ws.frame, out, hint)?;
    Ok(false)
}

/// An `f32` frame, deformed into the outgoing buffer's own arrays.
fn f32(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    ws: &mut Workspace,
    spec: &FrameSpec,
    buf: &mut BytesMut,
) -> Result<(), FrameError> {
    let (mesh, n, normals) = (&rig.mesh, rig.mesh.vertex_count(), spec.normals);
    let method = method(spec.method, binding);
    match frame::f32_arrays(spec.seq, n, normals, buf) {
        Some((pos, nrm)) => {
            deform_into(
                mesh,
                &ws.pose,
                method,
                &mut ws.cache,
                pos,
                nrm,
                spec.options,
            )?;
        }
        None => {
            into_workspace(rig, binding, ws, spec)?;
            buf.clear();
            frame::encode(spec.seq, &ws.frame, buf);
        }
    }
    Ok(())
}

/// The fallback of both encodings: the pose deformed into the workspace's
/// frame, through the pipeline's own last step.
fn into_workspace(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    ws: &mut Workspace,
    spec: &FrameSpec,
) -> Result<(), FrameError> {
    let settings = Settings {
        kind: spec.method,
        normals: spec.normals,
        options: spec.options,
    };
    deform_posed(rig, binding, settings, ws)?;
    Ok(())
}
