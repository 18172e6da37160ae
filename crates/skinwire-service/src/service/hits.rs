//! The surface-query handlers: `raycast`, `nearest` and `bounds`. Each
//! parses its body into the core's checked types at the edge, prices the
//! job (`Work::Query`) before any work, poses the rig through the
//! pipeline like `deform` does, and answers JSON from `pipeline::hits`.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;

use super::cost::Work;
use super::problem::Problem;
use super::registry::LoadedRig;
use super::request::{ClipRef, Format, json_body, json_response, layered_source_of, negotiate};
use super::state::AppState;
use super::tenant::{RigRef, Tenant};
use crate::pipeline::{self, Workspace};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::hits::{HitError, HitMode, Ray};
use crate::skin::{Cancel, DeformOptions, Frame, MethodKind, Pose};
use crate::wire::frame;
use crate::wire::hits::{
    BoundsBody, NearestBody, RaycastBody, bounds_json, check_answer, nearest_json, raycast_json,
    reported_hits,
};
use crate::wire::layer::LayerJson;
use crate::wire::pose::PoseJson;
use crate::wire::select::MethodName;

/// What every query body names: its method and pose source.
trait PosedBody: Send + 'static {
    /// The method, pose, clip and layers.
    fn source(
        &self,
    ) -> (
        MethodName,
        &Option<PoseJson>,
        &Option<ClipRef>,
        Option<&[LayerJson]>,
    );
}

macro_rules! posed_body {
    ($($t:ty),*) => {$(
        impl PosedBody for $t {
            fn source(&self) -> (MethodName, &Option<PoseJson>, &Option<ClipRef>, Option<&[LayerJson]>) {
                (self.method, &self.pose, &self.clip, self.layers.as_deref())
            }
        }
    )*};
}
posed_body!(RaycastBody, NearestBody, BoundsBody);

/// Units past which a query runs as a long job (`compute_long`): on the
/// blocking pool under the tenant's long-job places, stopped at its
/// deadline between rays. Below it a query is about one frame's work and
/// runs as frames do.
pub(crate) const LONG_QUERY: u64 = 1 << 22;

/// A query's job: the frame posed from `req`'s source, then `answer` on
/// it (given the job's `Cancel`), on the compute gate; `work` prices it
/// from the rig and the layer count before anything runs.
async fn posed_query<B, F>(
    s: &AppState,
    rig: &RigRef,
    req: B,
    work: impl FnOnce(&LoadedRig, usize) -> Result<Work, Problem>,
    answer: F,
) -> Result<Response, Problem>
where
    B: PosedBody,
    F: FnOnce(&LoadedRig, &Frame, &Cancel) -> Result<serde_json::Value, Problem> + Send + 'static,
{
    let (_, pose, clip, layers) = req.source();
    let key = clip.as_ref().map(ClipRef::key).transpose()?;
    layered_source_of(pose, clip, &key, layers, None)?;
    let n_layers = layers.map_or(0, <[_]>::len);
    let (_, loaded) = s.loaded(rig).await?;
    let work = work(&loaded, n_layers)?;
    s.afford(work)?;
    let plan = layers
        .map(|l| pipeline::LayerPlan::resolve(&loaded.rig, l))
        .transpose()
        .map_err(pipeline::RequestError::from)?;
    let l = Arc::clone(&loaded);
    let options = s.deform_options();
    let job = move |ws: &mut Workspace, cancel: &Cancel| -> Result<serde_json::Value, Problem> {
        let (method, pose, clip, layers) = req.source();
        let source = layered_source_of(pose, clip, &key, layers, plan.as_ref())?
            .expect("a layered source once the plan is made");
        posed_frame(&l, &l.binding(), ws, source, method.kind(), options)?;
        answer(&l, &ws.frame, cancel)
    };
    let out = run_query(s, &rig.tenant, &loaded, work, job).await?;
    Ok(json_response(StatusCode::OK, &out))
}

/// Deforms `source` with `kind` into `ws.frame`, with normals where the
/// rig has them (a hit's normal interpolates them), and refuses a frame
/// that is not finite: a pose that overflows has no surface to ask about.
fn posed_frame(
    l: &LoadedRig,
    binding: &BonesBlendingBinding,
    ws: &mut Workspace,
    source: pipeline::PoseSource<'_>,
    kind: MethodKind,
    options: DeformOptions,
) -> Result<(), Problem> {
    let settings = pipeline::Settings {
        kind,
        normals: l.rig.mesh.normals().is_some(),
        options,
    };
    pipeline::deform(&l.rig, binding, source, settings, ws)?;
    if !frame::all_finite(&ws.frame) {
        return Err(
            pipeline::EncodeError::NotFinite("; a surface query needs finite coordinates").into(),
        );
    }
    Ok(())
}

/// Runs a priced query `job` on a pooled workspace of `loaded`: past
/// [`LONG_QUERY`] units as a long job of `tenant`'s, stopped at its
/// deadline; below it through the compute gate as a frame is, so a hot
/// rig answers 503 rather than queueing to the deadline.
async fn run_query<T: Send + 'static>(
    s: &AppState,
    tenant: &Tenant,
    loaded: &LoadedRig,
    work: Work,
    job: impl FnOnce(&mut Workspace, &Cancel) -> Result<T, Problem> + Send + 'static,
) -> Result<T, Problem> {
    if work.units() > LONG_QUERY {
        let mut ws = loaded.pool.checkout().await;
        s.compute_long(tenant, move |cancel| job(&mut ws, cancel))
            .await?
    } else {
        let permit = s.admit()?;
        let mut ws = loaded.pool.checkout().await;
        let size = loaded.rig.mesh.vertex_count();
        s.compute_admitted(permit, size, move |cancel| job(&mut ws, cancel))
            .await?
    }
}

/// What a stream's frame was made from: its pose, method and bones-blending
/// binding (the one in force then, which a `PUT …/bones-blending` since may
/// have replaced).
pub(crate) struct FrameMade {
    /// The pose as deformed.
    pub pose: Pose,
    /// The method.
    pub kind: MethodKind,
    /// The binding.
    pub binding: Arc<BonesBlendingBinding>,
}

/// Rays cast at a frame made as `made` says (a stream's latest), on
/// `loaded` of `tenant`: the answer `raycast` gives for the same pose.
/// The caller has priced it with [`Work::query`] and `rays.len()`.
pub(crate) async fn raycast_pose(
    s: &AppState,
    tenant: &Tenant,
    loaded: &Arc<LoadedRig>,
    made: FrameMade,
    rays: Vec<Ray>,
    mode: HitMode,
) -> Result<serde_json::Value, Problem> {
    let work = Work::query(loaded, 0, rays.len(), true);
    let l = Arc::clone(loaded);
    let options = s.deform_options();
    let job = move |ws: &mut Workspace, cancel: &Cancel| {
        ws.pose.copy_from(&made.pose);
        let source = pipeline::PoseSource::Posed;
        posed_frame(&l, &made.binding, ws, source, made.kind, options)?;
        let surface = l.surface().map_err(query_problem)?;
        let answers = pipeline::hits::raycast(&l.rig, &surface, &ws.frame, &rays, mode, cancel)
            .map_err(query_problem)?;
        Ok(raycast_json(&answers, l.rig.mesh.skeleton()))
    };
    run_query(s, tenant, loaded, work, job).await
}

/// The problem for a core query error: a deadline's cancellation is 408;
/// anything else is the rig's own triangles, ours.
fn query_problem(e: HitError) -> Problem {
    match e {
        HitError::Cancelled(_) => super::problem::deadline_problem(),
        e => Problem::internal("surface query", e),
    }
}

/// `POST /v1/rigs/{id}/raycast`: each ray's hits on the posed surface.
pub async fn raycast(
    State(s): State<AppState>,
    rig: RigRef,
    headers: HeaderMap,
    request: Request,
) -> Result<Response, Problem> {
    negotiate(&headers, &[Format::Json])?;
    let req: RaycastBody = json_body(&s, request).await?;
    let rays = req.rays()?;
    let mode = req.mode()?;
    let n = rays.len();
    let work = move |l: &LoadedRig, layers| {
        check_answer(reported_hits(mode, n), l.rig.mesh.skeleton())?;
        Ok(Work::query(l, layers, n, true))
    };
    posed_query(&s, &rig, req, work, move |l, frame, cancel| {
        let surface = l.surface().map_err(query_problem)?;
        let answers = pipeline::hits::raycast(&l.rig, &surface, frame, &rays, mode, cancel)
            .map_err(query_problem)?;
        Ok(raycast_json(&answers, l.rig.mesh.skeleton()))
    })
    .await
}

/// `POST /v1/rigs/{id}/nearest`: each point's nearest point of the posed
/// surface.
pub async fn nearest(
    State(s): State<AppState>,
    rig: RigRef,
    headers: HeaderMap,
    request: Request,
) -> Result<Response, Problem> {
    negotiate(&headers, &[Format::Json])?;
    let req: NearestBody = json_body(&s, request).await?;
    let points = req.points()?;
    let max = req.max_distance()?;
    let n = points.len();
    let work = move |l: &LoadedRig, layers| {
        check_answer(n, l.rig.mesh.skeleton())?;
        Ok(Work::query(l, layers, n, true))
    };
    posed_query(&s, &rig, req, work, move |l, frame, cancel| {
        let surface = l.surface().map_err(query_problem)?;
        let answers = pipeline::hits::nearest(&l.rig, &surface, frame, &points, max, cancel)
            .map_err(query_problem)?;
        Ok(nearest_json(&answers, l.rig.mesh.skeleton()))
    })
    .await
}

/// `POST /v1/rigs/{id}/bounds`: the posed frame's box and each joint's.
pub async fn bounds(
    State(s): State<AppState>,
    rig: RigRef,
    headers: HeaderMap,
    request: Request,
) -> Result<Response, Problem> {
    negotiate(&headers, &[Format::Json])?;
    let req: BoundsBody = json_body(&s, request).await?;
    let work = |l: &LoadedRig, layers| Ok(Work::query(l, layers, 0, false));
    posed_query(&s, &rig, req, work, |l, frame, _cancel| {
        let mut joints = Vec::new();
        let all = pipeline::hits::joint_bounds(&l.rig, frame, &mut joints);
        Ok(bounds_json(&all, &joints, l.rig.mesh.skeleton()))
    })
    .await
}
