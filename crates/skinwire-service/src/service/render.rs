//! One frame from a posed workspace: the deform-and-encode step that the
//! poster's stream and the relay (a replica rendering another's recipe,
//! [`super::relay`]) share, so that both make the same bytes from the same
//! pose.

use bytes::{Bytes, BytesMut};

use super::pool::Workspace;
use super::state::LoadedRig;
use crate::request::{self, RequestError};
use crate::skin::{DeformOptions, MethodKind};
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
    rig: &LoadedRig,
    ws: &mut Workspace,
    spec: &FrameSpec,
    hint: &mut Q16Hint,
    mut buf: BytesMut,
) -> Result<(Bytes, Option<bool>), RequestError> {
    let binding = rig.binding();
    let n = rig.rig.mesh.vertex_count();
    let method = request::method(spec.method, &binding);
    let (seq, normals, options) = (spec.seq, spec.normals, spec.options);
    let fused = match spec.encoding {
        // LBS goes straight from the kernel into 16-bit integers (over the
        // joints' moved rest boxes) when it can. Otherwise the core writes
        // floats into the workspace, not the wire, since quantising reads
        // the whole frame for its bounds first.
        Encoding::Q16 => {
            let out = frame::sized(&mut buf, Encoding::Q16.frame_len(n, normals));
            let fused = matches!(method, crate::skin::Method::Lbs)
                && frame::encode_q16_fused(seq, n, normals, out, hint, |q, qn| {
                    crate::skin::deform_lbs_quantised(
                        &rig.rig.mesh,
                        &ws.pose,
                        &mut ws.cache,
                        options.backend,
                        q,
                        qn,
                    )
                    .map_err(RequestError::from)
                })?;
            if !fused {
                ws.frame.reshape(n, normals);
                crate::skin::deform_with(
                    &rig.rig.mesh,
                    &ws.pose,
                    method,
                    &mut ws.cache,
                    &mut ws.frame,
                    options,
                )?;
                frame::encode_q16_hinted(seq, &ws.frame, out, hint)?;
            }
            Some(fused)
        }
        Encoding::F32 => {
            frame::encode_with(seq, n, normals, &mut buf, |pos, nrm| {
                crate::skin::deform_into(
                    &rig.rig.mesh,
                    &ws.pose,
                    method,
                    &mut ws.cache,
                    pos,
                    nrm,
                    options,
                )
            })?;
            if spec.bounds {
                frame::append_bounds(&mut buf)?;
            }
            None
        }
    };
    Ok((buf.freeze(), fused))
}
