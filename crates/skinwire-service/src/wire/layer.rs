//! `LAYER`: one clip layer of a pose, as clients send it:
//! `{"clip": name | index, "time"?: s, "weight"?: w, "additive"?: bool,
//! "mask"?: [joint, …], "loop"?: bool, "reference"?: {"clip"?: name | index, "time"?: s}}`.
//! The pipeline resolves the clips and joints against the rig
//! (`pipeline::layers`); the blend is the core's (`skin::layer`).

use serde::{Deserialize, Serialize};

use super::WireError;
use super::bones_blending::JointRef;
use super::select::ClipKey;
use crate::skin::layer::MAX_LAYERS;

/// The most joints the masks of one request's layers may name together
/// (the import limit on a rig's joints): each name is one scan of the
/// skeleton, so this bounds the masks' cost to about a millisecond.
pub const MAX_MASK: usize = 1024;

/// One layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerJson {
    /// The clip, by name or index.
    pub clip: ClipKey,
    /// Seconds into the clip; its first key when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f32>,
    /// In `[0, 1]`; 1 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight: Option<f32>,
    /// Adds the clip's difference from `reference` instead of blending.
    #[serde(default)]
    pub additive: bool,
    /// The joints (and their descendants) the layer touches; all when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<Vec<JointRef>>,
    /// Wrap around the clip instead of clamping (a playback's `loop` when
    /// absent there, else clamp).
    #[serde(default, rename = "loop", skip_serializing_if = "Option::is_none")]
    pub looping: Option<bool>,
    /// An additive layer's reference pose: the clip's first key when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceJson>,
}

/// The pose an additive layer's difference is taken from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceJson {
    /// A clip, by name or index; the layer's own when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<ClipKey>,
    /// Seconds into it; its first key when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f32>,
}

/// The layers of one request, checked for shape: at most
/// [`MAX_LAYERS`], at least one, and a reference only on an additive layer.
pub fn check_layers(layers: &[LayerJson]) -> Result<(), WireError> {
    if layers.is_empty() {
        return Err(WireError::Shape(
            "\"layers\" is empty: give at least one layer, or leave it out".into(),
        ));
    }
    if layers.len() > MAX_LAYERS {
        return Err(WireError::Shape(format!(
            "{} layers, over the limit of {MAX_LAYERS}",
            layers.len()
        )));
    }
    let named: usize = layers
        .iter()
        .filter_map(|l| l.mask.as_ref())
        .map(Vec::len)
        .sum();
    if named > MAX_MASK {
        return Err(WireError::Shape(format!(
            "the layers' masks name {named} joints, over the limit of {MAX_MASK} together"
        )));
    }
    if let Some(i) = layers
        .iter()
        .position(|l| !l.additive && l.reference.is_some())
    {
        return Err(WireError::Shape(format!(
            "layer {i}: \"reference\" is for additive layers (\"additive\": true)"
        )));
    }
    Ok(())
}
