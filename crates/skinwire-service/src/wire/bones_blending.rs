//! The bones-blending configuration: `{"binding": "geometric"|"weights",
//! "joints": [{"joint", "t_min", "t_max", "child", "t_curve"}]}`.

use serde::{Deserialize, Serialize};

use super::WireError;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::{BindingMode, BonesBlendingConfig, JointConfig, Skeleton, TCurve};

/// How vertices are bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BindingJson {
    /// Distance along the bone (paper §3).
    Geometric,
    /// The ratio of the parent's and child's LBS weights.
    #[default]
    Weights,
}

/// The shape of `t` after clamping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TCurveJson {
    /// The paper's linear `t`.
    #[default]
    Linear,
    /// `3t² − 2t³`.
    Smoothstep,
}

/// A joint reference: a name or an index.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum JointRef {
    /// By index.
    Index(usize),
    /// By name (or a decimal index as a string).
    Name(String),
}

impl JointRef {
    /// The key `Skeleton::resolve` takes: the name, or the index in decimal.
    pub fn key(&self) -> String {
        match self {
            JointRef::Index(i) => i.to_string(),
            JointRef::Name(s) => s.clone(),
        }
    }
}

/// One enabled joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointConfigJson {
    /// The bones-blending joint.
    pub joint: JointRef,
    /// `t'` where only the parent's motion applies (geometric).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_min: Option<f32>,
    /// `t'` where all of the joint's motion applies (geometric).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_max: Option<f32>,
    /// The child giving the bone direction, when the joint has several.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub child: Option<JointRef>,
    /// The curve applied to `t`.
    #[serde(default)]
    pub t_curve: TCurveJson,
}

/// A whole configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BonesBlendingJson {
    /// The binding rule.
    #[serde(default)]
    pub binding: BindingJson,
    /// The enabled joints; may be omitted with `"weights"` (then every
    /// parent–child pair found in the weights is used).
    #[serde(default)]
    pub joints: Vec<JointConfigJson>,
}

impl BonesBlendingJson {
    /// Parses JSON bytes.
    pub fn from_slice(bytes: &[u8]) -> Result<Self, WireError> {
        Ok(serde_json::from_slice(bytes)?)
    }

    /// Resolves joint names against `skeleton`.
    pub fn resolve(&self, skeleton: &Skeleton) -> Result<BonesBlendingConfig, WireError> {
        let joints = self
            .joints
            .iter()
            .map(|j| {
                for (what, v) in [("t_min", j.t_min), ("t_max", j.t_max)] {
                    if let Some(x) = v
                        && !x.is_finite()
                    {
                        return Err(WireError::Invalid(format!(
                            "joint {:?}: {what} is not finite",
                            j.joint.key()
                        )));
                    }
                }
                Ok(JointConfig {
                    joint: skeleton.resolve(&j.joint.key())?,
                    t_min: j.t_min,
                    t_max: j.t_max,
                    child: j
                        .child
                        .as_ref()
                        .map(|c| skeleton.resolve(&c.key()))
                        .transpose()?,
                    curve: match j.t_curve {
                        TCurveJson::Linear => TCurve::Linear,
                        TCurveJson::Smoothstep => TCurve::Smoothstep,
                    },
                })
            })
            .collect::<Result<_, WireError>>()?;
        Ok(BonesBlendingConfig {
            mode: match self.binding {
                BindingJson::Geometric => BindingMode::Geometric,
                BindingJson::Weights => BindingMode::Weights,
            },
            joints,
        })
    }

    /// The configuration as it was resolved, with the values the binding
    /// actually used (defaults filled in) and how many vertices each binds.
    pub fn describe(binding: &BonesBlendingBinding, skeleton: &Skeleton) -> serde_json::Value {
        let joints: Vec<serde_json::Value> = binding
            .joints()
            .iter()
            .map(|r| {
                serde_json::json!({
                    "joint": skeleton.name(r.joint),
                    "index": r.joint.get(),
                    "parent": r.parent.map(|p| p.get()),
                    "child": r.child.map(|c| skeleton.name(c).to_owned()),
                    "t_min": r.t_min,
                    "t_max": r.t_max,
                    "t_curve": r.curve.as_str(),
                    "vertices": r.vertices,
                })
            })
            .collect();
        serde_json::json!({
            "binding": binding.mode().as_str(),
            "joints": joints,
            "bound_vertices": binding.bound_vertices(),
        })
    }
}
