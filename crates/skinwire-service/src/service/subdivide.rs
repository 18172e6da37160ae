//! `POST /v1/rigs/{id}/subdivide` and `POST /v1/rigs/{id}/analyze`: the
//! paper's subdivision near joints and its skin-quality metrics. The
//! handlers parse and range-check, then call [`crate::refine`] and
//! [`crate::analyze`] on the compute gate; no math happens here.

use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::{Request, State};
use axum::http::StatusCode;
use axum::response::Response;
use sha2::{Digest, Sha256};

use super::cost::Work;
use super::new_rig::{NewRig, quota_room, store_new_rig};
use super::problem::Problem;
use super::request::{ClipRef, GLB, MethodName, json_body, json_response, source_of};
use super::state::AppState;
use super::tenant::RigRef;
use crate::pipeline::fill_pose;
use crate::refine::{self, Adaptive, RefineError, has_configuration};
use crate::rig::{export, import_with};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::subdivision::{
    MAX_ADAPTIVE_LEVELS, MAX_LEVELS, MIN_LEVELS, Scheme, SubdivisionError,
};
use crate::skin::{MethodKind, Pose, SkinError};
use crate::wire::WireError;
use crate::wire::body::{AnalyzeBody, SubdivideBody};
use crate::wire::bones_blending::JointRef;

/// Most joints one request names.
pub const MAX_JOINTS: usize = 64;

fn joint_keys(joints: &[JointRef]) -> Result<Vec<String>, Problem> {
    if joints.is_empty() || joints.len() > MAX_JOINTS {
        return Err(Problem::unprocessable(
            "invalid-joints",
            "Invalid joints",
            format!("name 1 to {MAX_JOINTS} joints, not {}", joints.len()),
        ));
    }
    Ok(joints
        .iter()
        .map(|j| match j {
            JointRef::Index(i) => i.to_string(),
            JointRef::Name(n) => n.clone(),
        })
        .collect())
}

/// A joint the rig lacks is `unknown-joint`; other core errors as usual.
fn joint_problem(e: SkinError) -> Problem {
    match e {
        SkinError::UnknownJoint { .. } | SkinError::JointIndexOutOfRange { .. } => {
            Problem::unprocessable("unknown-joint", "Unknown joint", e.to_string())
        }
        other => other.into(),
    }
}

/// A refinement error: its joints, budget or subdivision is 422.
impl From<RefineError> for Problem {
    fn from(e: RefineError) -> Self {
        match e {
            RefineError::Wire(WireError::Skin(s)) | RefineError::Skin(s) => joint_problem(s),
            RefineError::Wire(w) => {
                Problem::unprocessable("invalid-joints", "Invalid joints", w.to_string())
            }
            RefineError::Subdivision(
                s @ (SubdivisionError::BudgetExceeded { .. }
                | SubdivisionError::BudgetBelowMesh { .. }),
            ) => {
                Problem::unprocessable("budget-exceeded", "Triangle budget exceeded", s.to_string())
            }
            RefineError::Subdivision(s @ SubdivisionError::MorphDeltas { .. }) => {
                Problem::unprocessable(
                    "rig-limit",
                    "Rig limit",
                    format!("{s} (--max-morph-deltas)"),
                )
            }
            RefineError::Subdivision(SubdivisionError::Skin(s)) => s.into(),
            RefineError::Subdivision(s) => {
                Problem::unprocessable("invalid-subdivision", "Invalid subdivision", s.to_string())
            }
        }
    }
}

/// A subdivide request's numbers, range-checked before any rig is loaded.
struct Checked {
    joints: Vec<String>,
    scheme: Scheme,
    levels: usize,
    /// The triangle budget asked for, within the server's.
    budget: usize,
    clip_key: Option<crate::wire::select::ClipKey>,
}

fn check_subdivide(s: &AppState, req: &SubdivideBody) -> Result<Checked, Problem> {
    let joints = joint_keys(&req.joints)?;
    let scheme = match req.scheme.as_deref() {
        None => Scheme::Midpoint,
        Some(x) => Scheme::parse(x).ok_or_else(|| {
            Problem::unprocessable(
                "invalid-subdivision",
                "Invalid subdivision",
                format!("scheme must be \"1:3\" or \"1:4\", not {x:?}"),
            )
        })?,
    };
    if req.levels.is_some() && req.adaptive.is_some() {
        return Err(Problem::bad_request(
            "give \"levels\" or \"adaptive\", not both",
        ));
    }
    let levels = req.levels.unwrap_or(1);
    if !(MIN_LEVELS..=MAX_LEVELS).contains(&levels) {
        return Err(Problem::unprocessable(
            "invalid-subdivision",
            "Invalid subdivision",
            format!("levels must be {MIN_LEVELS} to {MAX_LEVELS}, not {levels}"),
        ));
    }
    let limit = s.config.max_subdivide_triangles;
    let asked = req
        .adaptive
        .as_ref()
        .and_then(|a| a.max_triangles)
        .or(req.max_triangles);
    if let Some(m) = asked
        && (m == 0 || m > limit)
    {
        return Err(Problem::unprocessable(
            "budget-exceeded",
            "Triangle budget exceeded",
            format!("max_triangles must be 1 to this server's limit of {limit}, not {m}"),
        ));
    }
    if let Some(a) = &req.adaptive
        && !(a.max_curvature_deg.is_finite()
            && a.max_curvature_deg > 0.0
            && a.max_curvature_deg <= 180.0)
    {
        return Err(Problem::unprocessable(
            "invalid-subdivision",
            "Invalid subdivision",
            format!(
                "max_curvature_deg must be above 0 and at most 180, not {}",
                a.max_curvature_deg
            ),
        ));
    }
    // The adaptive mode deforms each level's refined mesh, which has no
    // centers of rotation until it is stored.
    if req
        .adaptive
        .as_ref()
        .is_some_and(|a| a.method == Some(MethodName::Cor))
    {
        return Err(Problem::unprocessable(
            "invalid-subdivision",
            "Invalid subdivision",
            "the adaptive mode's test method cannot be \"cor\": the intermediate meshes have no \
             centers of rotation; use bones_blending, dqs, lbs or rigid",
        ));
    }
    if let Some(name) = &req.name
        && (name.is_empty() || name.chars().count() > 200 || name.chars().any(char::is_control))
    {
        return Err(Problem::bad_request(
            "name must be 1 to 200 characters with no control characters",
        ));
    }
    let clip_key = req
        .adaptive
        .as_ref()
        .and_then(|a| a.clip.as_ref())
        .map(ClipRef::key)
        .transpose()?;
    if let Some(a) = &req.adaptive {
        source_of(&a.pose, &a.clip, &clip_key)?;
    }
    Ok(Checked {
        joints,
        scheme,
        levels,
        budget: asked.unwrap_or(limit),
        clip_key,
    })
}

/// `POST /v1/rigs/{id}/subdivide`: a new rig, refined near joints.
pub async fn subdivide(
    State(s): State<AppState>,
    rig: RigRef,
    request: Request,
) -> Result<Response, Problem> {
    let req: SubdivideBody = json_body(&s, request).await?;
    let Checked {
        joints,
        scheme,
        levels,
        budget,
        clip_key,
    } = check_subdivide(&s, &req)?;
    let (entry, loaded) = s.loaded(&rig).await?;
    // A tenant at its rig quota is told before the work is done.
    quota_room(&s, &rig.tenant, 0)?;
    let meta = entry.meta();
    let config = meta.bones_blending_config.clone();
    let cfg = config.clone();
    let limits = s.config.import_limits;
    let source_id = rig.id.clone();
    let l = Arc::clone(&loaded);
    s.afford(Work::Subdivision {
        triangles: loaded.rig.triangle_count(),
        levels: if req.adaptive.is_some() {
            MAX_ADAPTIVE_LEVELS
        } else {
            levels
        },
        max_triangles: budget,
        adaptive: req.adaptive.is_some(),
        morph_deltas: loaded
            .rig
            .mesh
            .morph_targets()
            .map_or(0, |t| t.delta_count()),
        morph_targets: loaded.rig.morph.target_count(),
    })?;
    let (refined_rig, binding, glb, centers, derivation) = s
        .compute_long(&rig.tenant, move |cancel| -> Result<_, Problem> {
            let adaptive = match &req.adaptive {
                None => None,
                Some(a) => {
                    let mut pose = Pose::for_skeleton(l.rig.mesh.skeleton());
                    let src = source_of(&a.pose, &a.clip, &clip_key)?;
                    fill_pose(&l.rig, src, &mut pose)?;
                    // The test pose measures the curvature skinning adds;
                    // morph weights would count a shape's change as the
                    // pose's.
                    pose.set_morph_weights(&[]);
                    Some(Adaptive {
                        max_curvature_deg: a.max_curvature_deg,
                        pose,
                        method: a.method.unwrap_or(MethodName::BonesBlending).kind(),
                    })
                }
            };
            let r = refine::Request {
                joints,
                scheme,
                levels,
                adaptive,
                max_triangles: budget,
                max_vertices: limits.vertices,
                max_morph_deltas: limits.morph_deltas,
                cancel: cancel.clone(),
            };
            let (refined, derivation) = refine::refine(&l.rig, &source_id, &cfg, &r)?;
            // Store what a restart will read back: the refined rig's GLB,
            // re-imported, so the rig served now is the one served later.
            let glb = export::rig_glb(&refined);
            let rig = import_with(&glb, &limits, cancel)?;
            let resolved = cfg.resolve(rig.mesh.skeleton())?;
            let binding = BonesBlendingBinding::build_with(&rig.mesh, &resolved, cancel)?;
            let centers = crate::rig::centers::blob(&rig);
            Ok((rig, binding, glb, centers, derivation))
        })
        .await??;
    let derived = serde_json::to_value(&derivation)
        .map_err(|e| Problem::internal("encoding a derivation", e))?;
    let name = req.name.unwrap_or_else(|| {
        format!(
            "{} ({} at {}, {} level{})",
            meta.name,
            derivation.scheme,
            derivation.joints.join(", "),
            derivation.levels,
            if derivation.levels == 1 { "" } else { "s" }
        )
    });
    let new = NewRig {
        tenant: rig.tenant,
        name: Some(name.chars().take(200).collect()),
        content_sha256: hex::encode(Sha256::digest(&glb)),
        content_type: GLB.to_owned(),
        source: Bytes::from(glb.clone()),
        glb,
        centers,
        derived_from: Some(derived),
    };
    store_new_rig(&s, new, refined_rig, binding, config).await
}

/// `POST /v1/rigs/{id}/analyze`: the quality metrics per method and joint.
pub async fn analyze(
    State(s): State<AppState>,
    rig: RigRef,
    request: Request,
) -> Result<Response, Problem> {
    let req: AnalyzeBody = json_body(&s, request).await?;
    let keys = joint_keys(&req.joints)?;
    let methods: Vec<MethodKind> = match &req.methods {
        None => vec![
            MethodKind::Lbs,
            MethodKind::BonesBlending,
            MethodKind::Dqs,
            MethodKind::Cor,
        ],
        Some(m) => {
            let mut kinds: Vec<MethodKind> = Vec::new();
            for k in m.iter().map(|m| m.kind()) {
                if kinds.contains(&k) {
                    return Err(Problem::unprocessable(
                        "invalid-methods",
                        "Invalid methods",
                        format!("method {:?} is listed twice", k.as_str()),
                    ));
                }
                kinds.push(k);
            }
            if kinds.is_empty() {
                return Err(Problem::unprocessable(
                    "invalid-methods",
                    "Invalid methods",
                    "name at least one method",
                ));
            }
            kinds
        }
    };
    let clip_key = req.clip.as_ref().map(ClipRef::key).transpose()?;
    source_of(&req.pose, &req.clip, &clip_key)?;
    let (entry, loaded) = s.loaded(&rig).await?;
    let mut methods = methods;
    if req.methods.is_none() && loaded.rig.mesh.centers().is_none() {
        // Unasked, `cor` is left out on a rig without centers; asked for,
        // it is 422 `method-unavailable`.
        methods.retain(|&m| m != MethodKind::Cor);
    }
    let configured = has_configuration(&entry.meta().bones_blending_config);
    s.afford(Work::analysis(&loaded.rig, methods.len()))?;
    let l = Arc::clone(&loaded);
    let analysis = s
        .compute_long(&rig.tenant, move |cancel| -> Result<_, Problem> {
            let skel = l.rig.mesh.skeleton();
            let joints = refine::resolve_joints(skel, &keys).map_err(RefineError::from)?;
            let mut pose = Pose::for_skeleton(skel);
            let src = source_of(&req.pose, &req.clip, &clip_key)?;
            fill_pose(&l.rig, src, &mut pose)?;
            // Skinning is measured against the rest mesh: a morphed pose
            // would score the shape's change as the method's error.
            pose.set_morph_weights(&[]);
            let binding = l.binding();
            crate::analyze::analyze(
                &l.rig,
                &binding,
                configured.then_some(&*binding),
                &pose,
                &methods,
                &joints,
                cancel,
            )
            .map_err(Problem::from)
        })
        .await??;
    let value = serde_json::to_value(&analysis)
        .map_err(|e| Problem::internal("encoding an analysis", e))?;
    Ok(json_response(StatusCode::OK, &value))
}
