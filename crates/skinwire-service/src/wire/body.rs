//! The JSON bodies of the REST requests, as clients send them
//! (`deny_unknown_fields`: a misspelt field is a 400, not ignored). The
//! handlers range-check them into core types; `openapi.yaml` documents
//! each field.

use serde::Deserialize;

use super::bones_blending::JointRef;
use super::layer::LayerJson;
use super::pose::PoseJson;
use super::select::{ClipRef, MethodName};

/// Body of `POST /v1/rigs/{id}/deform`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeformBody {
    /// The skinning method (LBS when absent).
    #[serde(default)]
    pub method: MethodName,
    /// A pose (over the layers, when both are given), or
    pub pose: Option<PoseJson>,
    /// a clip and time, or
    pub clip: Option<ClipRef>,
    /// clip layers blended.
    pub layers: Option<Vec<LayerJson>>,
    /// Whether the frame carries normals.
    #[serde(default)]
    pub normals: bool,
}

/// Body of `POST /v1/rigs/{id}/deform/batch`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchBody {
    /// The skinning method (LBS when absent).
    #[serde(default)]
    pub method: MethodName,
    /// The poses, one frame each, in order.
    pub poses: Vec<PoseJson>,
    /// Whether the frames carry normals.
    #[serde(default)]
    pub normals: bool,
}

/// The adaptive part of a subdivide body.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveBody {
    /// Refine until no selected triangle bends more than this.
    pub max_curvature_deg: f32,
    /// The pose the curvature is measured in, or
    pub pose: Option<PoseJson>,
    /// a clip and time (exactly one of the two).
    pub clip: Option<ClipRef>,
    /// The method the pose is deformed with (bones blending when the rig
    /// has a configuration, else LBS).
    #[serde(default)]
    pub method: Option<MethodName>,
    /// A triangle budget for the adaptive run only.
    pub max_triangles: Option<usize>,
}

/// Body of `POST /v1/rigs/{id}/subdivide`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubdivideBody {
    /// The joints whose neighbourhoods are refined.
    pub joints: Vec<JointRef>,
    /// `"1:3"` or `"1:4"` (the default).
    #[serde(default)]
    pub scheme: Option<String>,
    /// A fixed number of levels, or
    pub levels: Option<usize>,
    /// refinement until a curvature is reached (not both).
    pub adaptive: Option<AdaptiveBody>,
    /// The most triangles the result may have.
    pub max_triangles: Option<usize>,
    /// The new rig's name.
    pub name: Option<String>,
}

/// Body of `POST /v1/rigs/{id}/analyze`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalyzeBody {
    /// The pose measured, or
    pub pose: Option<PoseJson>,
    /// a clip and time (exactly one of the two).
    pub clip: Option<ClipRef>,
    /// The methods compared (LBS, bones blending and DQS when absent).
    #[serde(default)]
    pub methods: Option<Vec<MethodName>>,
    /// The joints measured.
    pub joints: Vec<JointRef>,
}
