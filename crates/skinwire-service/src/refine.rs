//! One subdivide request, the same for the REST API and the CLI: resolve
//! the joints and the binding rule, run the core's subdivision on the rig,
//! and describe what was derived (the new rig's `derived_from`).

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::rig::Rig;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::subdivision::{Mode, Plan, Scheme, SubdivisionError};
use crate::skin::{Frame, JointCache, JointIndex, MethodKind, Pose, SkinError};
use crate::wire::WireError;
use crate::wire::bones_blending::BonesBlendingJson;

/// The adaptive mode's inputs.
#[derive(Debug, Clone)]
pub struct Adaptive {
    /// Threshold on the curvature the pose adds, degrees.
    pub max_curvature_deg: f32,
    /// The test pose.
    pub pose: Pose,
    /// The method the test pose is deformed with.
    pub method: MethodKind,
}

/// A subdivide request with its joints still as names or indices.
#[derive(Debug, Clone)]
pub struct Request {
    /// Joint names or decimal indices.
    pub joints: Vec<String>,
    /// 1:3 or 1:4.
    pub scheme: Scheme,
    /// Fixed levels (ignored when `adaptive` is set).
    pub levels: usize,
    /// The adaptive mode, if asked for.
    pub adaptive: Option<Adaptive>,
    /// Most triangles the result may have.
    pub max_triangles: usize,
    /// Most vertices the result may have.
    pub max_vertices: usize,
    /// Most morph-target deltas the result may hold, as import counts
    /// them (`ImportLimits::morph_deltas`).
    pub max_morph_deltas: usize,
    /// Stops the refinement between and within levels.
    pub cancel: crate::skin::Cancel,
}

/// Why a subdivide request failed.
#[derive(Debug, Error)]
pub enum RefineError {
    /// A joint name or the configuration did not resolve.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// Subdivision refused the plan.
    #[error(transparent)]
    Subdivision(#[from] SubdivisionError),
    /// The core refused.
    #[error(transparent)]
    Skin(#[from] SkinError),
}

/// One level, as `derived_from.per_level` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelJson {
    /// Triangles refined by the scheme.
    pub selected: usize,
    /// Neighbours divided to repair T-vertices.
    pub repaired: usize,
    /// Triangles after the level.
    pub triangles: usize,
    /// Vertices after the level.
    pub vertices: usize,
    /// Adaptive: the largest curvature the pose added before the level, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_curvature_deg: Option<f32>,
}

/// How a rig was derived from another: the new summary's `derived_from`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Derivation {
    /// The source rig (its id in the service, its file in the CLI).
    pub rig: String,
    /// The joints, by name.
    pub joints: Vec<String>,
    /// `"1:3"` or `"1:4"`.
    pub scheme: String,
    /// `"levels"` or `"adaptive"`.
    pub mode: String,
    /// Levels done.
    pub levels: usize,
    /// Why it stopped: `levels`, `converged`, `budget`, `max_levels`.
    pub stop: String,
    /// `"bones_blending"` (the rig's binding) or `"dominant"`.
    pub connected_by: String,
    /// Triangles of the source.
    pub triangles_before: usize,
    /// Triangles of the result.
    pub triangles_after: usize,
    /// Vertices of the source.
    pub vertices_before: usize,
    /// Vertices of the result.
    pub vertices_after: usize,
    /// Adaptive: the threshold, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_curvature_deg: Option<f32>,
    /// Adaptive: the largest curvature the pose adds on the result, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_curvature_deg: Option<f32>,
    /// Per level.
    pub per_level: Vec<LevelJson>,
}

/// Joint names or decimal indices resolved against `skel`, each at most
/// once (subdivide and analyze, over the API and the CLI).
pub fn resolve_joints(
    skel: &crate::skin::Skeleton,
    keys: &[String],
) -> Result<Vec<JointIndex>, WireError> {
    let mut joints: Vec<JointIndex> = Vec::with_capacity(keys.len());
    for key in keys {
        let j = skel.resolve(key)?;
        if joints.contains(&j) {
            return Err(WireError::Invalid(format!("joint {key:?} is listed twice")));
        }
        joints.push(j);
    }
    Ok(joints)
}

/// Whether a stored configuration counts as "none": the default, which
/// binds every weighted parent–child pair but was never chosen.
pub fn has_configuration(config: &BonesBlendingJson) -> bool {
    *config != BonesBlendingJson::default()
}

/// Refines `rig` (named `source` in the description) by `req`, with
/// `config` the rig's bones-blending configuration.
pub fn refine(
    rig: &Rig,
    source: &str,
    config: &BonesBlendingJson,
    req: &Request,
) -> Result<(Rig, Derivation), RefineError> {
    let skel = rig.mesh.skeleton();
    let joints = resolve_joints(skel, &req.joints)?;
    let resolved = config.resolve(skel)?;
    let selection = has_configuration(config).then_some(&resolved);
    let deform_at = |m: &crate::skin::SkinnedMesh,
                     b: &BonesBlendingBinding|
     -> Result<Vec<[f32; 3]>, SkinError> {
        let a = req
            .adaptive
            .as_ref()
            .expect("only the adaptive mode deforms");
        let mut f = Frame::new(m.vertex_count(), false);
        let mut cache = JointCache::new(m.skeleton());
        let settings = crate::pipeline::Settings::new(a.method, false);
        crate::pipeline::deform_pose(m, b, settings, &a.pose, &mut cache, &mut f)?;
        Ok(f.positions().to_vec())
    };
    let mode = match &req.adaptive {
        Some(a) => Mode::Adaptive {
            max_curvature: a.max_curvature_deg.to_radians(),
            frame: &deform_at,
        },
        None => Mode::Levels(req.levels),
    };
    let plan = Plan {
        joints: &joints,
        scheme: req.scheme,
        mode,
        binding: selection,
        max_triangles: req.max_triangles,
        max_vertices: req.max_vertices,
        max_morph_deltas: req.max_morph_deltas,
        cancel: &req.cancel,
    };
    let (out, done) = crate::rig::subdivide::subdivide(rig, &plan)?;
    // Import counts a rig's morph deltas densely (targets × the vertices
    // of their meshes), and the refined rig is imported again to be
    // stored: refuse here, naming the limit, rather than there.
    let dense = out
        .primitives
        .iter()
        .filter_map(|p| {
            let set = out
                .morph
                .sets
                .iter()
                .find(|s| s.node == p.node && s.mesh == p.mesh)?;
            Some(set.count.saturating_mul(p.vertex_count))
        })
        .fold(0usize, usize::saturating_add);
    if dense > req.max_morph_deltas {
        return Err(SubdivisionError::MorphDeltas {
            level: done.levels.len(),
            deltas: dense,
            max: req.max_morph_deltas,
        }
        .into());
    }
    let deg = |r: f32| r.to_degrees();
    let derivation = Derivation {
        rig: source.to_owned(),
        joints: joints.iter().map(|&j| skel.name(j).to_owned()).collect(),
        scheme: req.scheme.as_str().to_owned(),
        mode: if req.adaptive.is_some() {
            "adaptive"
        } else {
            "levels"
        }
        .to_owned(),
        levels: done.levels.len(),
        stop: done.stop.as_str().to_owned(),
        connected_by: if selection.is_some() {
            "bones_blending"
        } else {
            "dominant"
        }
        .to_owned(),
        triangles_before: rig.triangle_count(),
        triangles_after: out.triangle_count(),
        vertices_before: rig.mesh.vertex_count(),
        vertices_after: out.mesh.vertex_count(),
        max_curvature_deg: req.adaptive.as_ref().map(|a| a.max_curvature_deg),
        final_curvature_deg: done.final_curvature.map(deg),
        per_level: done
            .levels
            .iter()
            .map(|l| LevelJson {
                selected: l.selected,
                repaired: l.repaired,
                triangles: l.triangles,
                vertices: l.vertices,
                max_curvature_deg: l.max_curvature.map(deg),
            })
            .collect(),
    };
    Ok((out, derivation))
}
