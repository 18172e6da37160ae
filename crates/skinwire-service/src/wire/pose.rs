//! `POSE`: `{"joints": {"<name or index>": {"rotation"|"delta_rotation": [x,y,z,w],
//! "translation": [x,y,z], "scale": [x,y,z]}}, "morph": {"<mesh key>": [w0, w1, …]
//! or {"<target name>": w}}}`. The morph keys and names are resolved
//! against the rig by the pipeline (`pipeline::morph`), which knows both.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::WireError;
use crate::skin::pose::RawJointPose;
use crate::skin::{Pose, Skeleton};

/// One joint's entry. Unknown fields are refused, so a typo is an error
/// rather than a silently ignored override.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointPoseJson {
    /// Replaces the rest rotation, `[x, y, z, w]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<[f32; 4]>,
    /// The paper's `T(j)`, applied after the rest rotation, `[x, y, z, w]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_rotation: Option<[f32; 4]>,
    /// Replaces the rest translation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation: Option<[f32; 3]>,
    /// Replaces the rest scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<[f32; 3]>,
}

impl JointPoseJson {
    fn raw(&self) -> RawJointPose {
        RawJointPose {
            rotation: self.rotation,
            delta_rotation: self.delta_rotation,
            translation: self.translation,
            scale: self.scale,
        }
    }
}

/// A pose as JSON: overrides keyed by joint name or decimal index, and
/// morph-target weights keyed by mesh.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseJson {
    /// The overrides. Joints not named keep their rest transform.
    #[serde(default)]
    pub joints: BTreeMap<String, JointPoseJson>,
    /// Morph weights by mesh key (the mesh's name, the name of a node that
    /// instances it, or its index in decimal). Meshes not named keep their
    /// default weights.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub morph: BTreeMap<String, MorphWeightsJson>,
}

/// One mesh's morph weights: one per target in order, or by target name
/// (or decimal index), the others keeping their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MorphWeightsJson {
    /// `[w0, w1, …]`, exactly one per target.
    List(Vec<f32>),
    /// `{"jawOpen": 0.4}`.
    Named(BTreeMap<String, f32>),
}

impl PoseJson {
    /// Parses JSON bytes.
    pub fn from_slice(bytes: &[u8]) -> Result<Self, WireError> {
        Ok(serde_json::from_slice(bytes)?)
    }

    /// Writes the overrides into `pose` (reset first), validating each.
    /// Allocates nothing when `pose` is already sized for `skeleton`.
    pub fn apply(&self, skeleton: &Skeleton, pose: &mut Pose) -> Result<(), WireError> {
        if pose.len() != skeleton.len() {
            *pose = Pose::for_skeleton(skeleton);
        } else {
            pose.reset();
        }
        for (key, j) in &self.joints {
            pose.set_raw(skeleton, key, &j.raw())?;
        }
        Ok(())
    }

    /// Writes the components the overrides give over `pose` as it is (a
    /// blend of clip layers), keeping the others. `pose` is sized for
    /// `skeleton`.
    pub fn apply_over(&self, skeleton: &Skeleton, pose: &mut Pose) -> Result<(), WireError> {
        for (key, j) in &self.joints {
            pose.merge_raw(skeleton, key, &j.raw())?;
        }
        Ok(())
    }

    /// A fresh pose for `skeleton`.
    pub fn to_pose(&self, skeleton: &Skeleton) -> Result<Pose, WireError> {
        let mut pose = Pose::for_skeleton(skeleton);
        self.apply(skeleton, &mut pose)?;
        Ok(pose)
    }
}
