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
use super::tenant::RigRef;
use crate::pipeline;
use crate::skin::Frame;
use crate::wire::hits::{
    BoundsBody, NearestBody, RaycastBody, bounds_json, nearest_json, raycast_json,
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

/// A query's job: the frame posed from `req`'s source, then `answer` on
/// it, on the compute gate; `work` prices it from the rig and the layer
/// count before anything runs.
async fn posed_query<B, F>(
    s: &AppState,
    rig: &RigRef,
    req: B,
    work: impl FnOnce(&LoadedRig, usize) -> Work,
    answer: F,
) -> Result<Response, Problem>
where
    B: PosedBody,
    F: FnOnce(&LoadedRig, &Frame, &B) -> Result<serde_json::Value, Problem> + Send + 'static,
{
    let (_, pose, clip, layers) = req.source();
    let key = clip.as_ref().map(ClipRef::key).transpose()?;
    layered_source_of(pose, clip, &key, layers, None)?;
    let n_layers = layers.map_or(0, <[_]>::len);
    let (_, loaded) = s.loaded(rig).await?;
    let work = work(&loaded, n_layers);
    s.afford(work)?;
    let plan = layers
        .map(|l| pipeline::LayerPlan::resolve(&loaded.rig, l))
        .transpose()
        .map_err(pipeline::RequestError::from)?;
    let permit = s.admit()?;
    let mut ws = loaded.pool.checkout().await;
    let l = Arc::clone(&loaded);
    let options = s.deform_options();
    // Past this many units the job leaves the async thread, so that it
    // can be cancelled at its deadline.
    let size = usize::try_from(work.units()).unwrap_or(usize::MAX);
    let out = s
        .compute_admitted(
            permit,
            size,
            move |_| -> Result<serde_json::Value, Problem> {
                let (method, pose, clip, layers) = req.source();
                let source = layered_source_of(pose, clip, &key, layers, plan.as_ref())?
                    .expect("a layered source once the plan is made");
                let ws = &mut *ws;
                let settings = pipeline::Settings {
                    kind: method.kind(),
                    normals: l.rig.mesh.normals().is_some(),
                    options,
                };
                pipeline::deform(&l.rig, &l.binding(), source, settings, ws)?;
                answer(&l, &ws.frame, &req)
            },
        )
        .await??;
    Ok(json_response(StatusCode::OK, &out))
}

/// The problem for a core query error (the rig's own triangles: ours).
fn internal(e: crate::skin::hits::HitError) -> Problem {
    Problem::internal("surface query", e)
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
    let work = move |l: &LoadedRig, layers| Work::query(&l.rig, true, layers, n, true);
    posed_query(&s, &rig, req, work, move |l, frame, _| {
        let surface = l.surface().map_err(internal)?;
        let answers =
            pipeline::hits::raycast(&l.rig, &surface, frame, &rays, mode).map_err(internal)?;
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
    let work = move |l: &LoadedRig, layers| Work::query(&l.rig, true, layers, n, true);
    posed_query(&s, &rig, req, work, move |l, frame, _| {
        let surface = l.surface().map_err(internal)?;
        let answers =
            pipeline::hits::nearest(&l.rig, &surface, frame, &points, max).map_err(internal)?;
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
    let work = |l: &LoadedRig, layers| Work::query(&l.rig, true, layers, 0, false);
    posed_query(&s, &rig, req, work, |l, frame, _| {
        let (all, joints) = pipeline::hits::joint_bounds(&l.rig, frame);
        Ok(bounds_json(&all, &joints, l.rig.mesh.skeleton()))
    })
    .await
}
