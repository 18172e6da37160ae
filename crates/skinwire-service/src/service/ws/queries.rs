//! What a stream answers about its own frames: a `{"raycast": …}` message
//! is cast at the stream's latest frame and answered as a text message,
//! and with `?joint_bounds=true` every frame is preceded by its per-joint
//! boxes. The maths is the pipeline's (`pipeline::hits`); this module keeps
//! what a stream must remember for it and shapes the messages.

use std::sync::Arc;

use super::session::error_reply;
use crate::pipeline;
use crate::rig::Rig;
use crate::service::cost::Work;
use crate::service::hits::{FrameMade, LONG_QUERY, raycast_pose};
use crate::service::problem::Problem;
use crate::service::registry::LoadedRig;
use crate::service::socket::Out;
use crate::service::state::AppState;
use crate::service::tenant::Tenant;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::hits::{Aabb, HitMode, Ray};
use crate::skin::{MethodKind, Pose};
use crate::wire::hits::{BoundsAnswer, check_answer, reported_hits};

/// The stream's latest frame, as a raycast needs it: its pose as deformed,
/// bit for bit, and its method, so the rays meet the surface the client
/// was sent (in `f32`, whatever the stream's encoding).
#[derive(Debug)]
pub(super) struct LatestFrame {
    seq: u32,
    method: MethodKind,
    pose: Pose,
    /// The bones-blending binding it was made with.
    binding: Arc<BonesBlendingBinding>,
}

/// Remembers `pose` as the latest frame `seq`, made by `method` with
/// `binding`, reusing the pose held (no allocation once the first frame
/// is kept).
pub(super) fn remember(
    latest: &mut Option<LatestFrame>,
    pose: &Pose,
    seq: u32,
    method: MethodKind,
    binding: &Arc<BonesBlendingBinding>,
) {
    match latest {
        Some(l) => {
            l.pose.copy_from(pose);
            l.seq = seq;
            l.method = method;
            l.binding = Arc::clone(binding);
        }
        None => {
            *latest = Some(LatestFrame {
                seq,
                method,
                pose: pose.clone(),
                binding: Arc::clone(binding),
            })
        }
    }
}

/// The problem of a raycast sent before the stream has made a frame.
fn no_frame() -> Problem {
    Problem::new(
        axum::http::StatusCode::CONFLICT,
        "no-frame",
        "No frame yet",
        "a raycast is cast at the stream's latest frame: send a pose, a clip or layers, or start output first",
    )
}

/// What a raycast message asks.
pub(super) struct Ask {
    /// Echoed on the answer, and on an error.
    pub id: Option<u32>,
    /// The rays, checked.
    pub rays: Vec<Ray>,
    /// Which hits to report.
    pub mode: HitMode,
}

/// Answers a `raycast` message: the answer `{"type": "raycast", "id",
/// "seq", "method", "rays"}` with `seq` the frame the rays met, or an
/// error message carrying the `id`.
pub(super) async fn raycast(
    s: &AppState,
    tenant: &Tenant,
    loaded: &Arc<LoadedRig>,
    latest: Option<&LatestFrame>,
    ask: Ask,
) -> Out {
    let id = ask.id;
    match cast(s, tenant, loaded, latest, ask).await {
        Ok(out) => out,
        Err(p) => error_reply(&p, id),
    }
}

/// A raycast message's answer: priced like `POST …/raycast` of the same
/// rays and refused past one frame's worth of work (a stream's job has no
/// request deadline to stop it, so a longer one goes through REST, which
/// runs it as a long job under one), then run on the compute gate.
async fn cast(
    s: &AppState,
    tenant: &Tenant,
    loaded: &Arc<LoadedRig>,
    latest: Option<&LatestFrame>,
    Ask { id, rays, mode }: Ask,
) -> Result<Out, Problem> {
    let latest = latest.ok_or_else(no_frame)?;
    check_answer(reported_hits(mode, rays.len()), loaded.rig.mesh.skeleton())
        .map_err(Problem::from)?;
    let work = Work::query(loaded, 0, rays.len(), true);
    s.afford(work)?;
    if work.units() > LONG_QUERY {
        return Err(Problem::unprocessable(
            "invalid-query",
            "Invalid surface query",
            format!(
                "{} rays on this rig are {} units of work, over a stream's {LONG_QUERY}; cast them with POST /v1/rigs/{{id}}/raycast, which runs long queries under a deadline",
                rays.len(),
                work.units()
            ),
        ));
    }
    let (seq, method) = (latest.seq, latest.method);
    let made = FrameMade {
        pose: latest.pose.clone(),
        kind: method,
        binding: Arc::clone(&latest.binding),
    };
    let mut answer = raycast_pose(s, tenant, loaded, made, rays, mode).await?;
    let rays = answer["rays"].take();
    let message = serde_json::json!({
        "type": "raycast",
        "id": id,
        "seq": seq,
        "method": method.as_str(),
        "rays": rays,
    });
    Ok(Out::Text(message.to_string()))
}

/// The text message of frame `seq`'s joint boxes, `{"type":
/// "joint_bounds", "seq", "bounds", "joint_rule", "joints"}` (the answer
/// of `POST …/bounds`), from the frame as sent (`bytes`, `f32` or `q16`:
/// the boxes of the positions the client decodes), `boxes` reused. `None`
/// if `bytes` is not a frame of `rig`, which the pipeline never makes.
pub(super) fn joint_bounds_text(
    rig: &Rig,
    bytes: &[u8],
    seq: u32,
    boxes: &mut Vec<Aabb>,
) -> Option<String> {
    let all = pipeline::hits::sent_joint_bounds(rig, bytes, boxes)?;
    let message = BoundsAnswer {
        kind: Some("joint_bounds"),
        seq: Some(seq),
        ..BoundsAnswer::of(&all, boxes, rig.mesh.skeleton())
    };
    serde_json::to_string(&message).ok()
}
