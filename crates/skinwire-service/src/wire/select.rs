//! What a request selects: a skinning method by name, a stored clip by
//! name or index at a time. Shared by REST bodies and stream messages.

use serde::Deserialize;

use super::WireError;
use crate::skin::MethodKind;
use crate::skin::clip::Wrap;

/// The method names of the API.
#[derive(Debug, Clone, Copy, Deserialize, Default, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum MethodName {
    /// Linear blend skinning.
    #[default]
    Lbs,
    /// Bones blending (paper §3).
    BonesBlending,
    /// Dual quaternion skinning.
    Dqs,
    /// Rigid skinning.
    Rigid,
    /// Centers of rotation (Le & Hodgins 2016).
    Cor,
}

impl MethodName {
    /// The core's method kind.
    pub fn kind(self) -> MethodKind {
        match self {
            MethodName::Lbs => MethodKind::Lbs,
            MethodName::BonesBlending => MethodKind::BonesBlending,
            MethodName::Dqs => MethodKind::Dqs,
            MethodName::Rigid => MethodKind::Rigid,
            MethodName::Cor => MethodKind::Cor,
        }
    }
}

/// A clip reference: by name or index, at a time.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipRef {
    /// Clip name.
    pub name: Option<String>,
    /// Clip index.
    pub index: Option<usize>,
    /// Seconds.
    pub time: f32,
    /// Wrap around instead of clamping.
    #[serde(default, rename = "loop")]
    pub looping: bool,
}

/// A clip named by a request: a name or an index, never one for the other.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(untagged)]
pub enum ClipKey {
    /// By index (a JSON number).
    Index(usize),
    /// By name (a JSON string).
    Name(String),
}

impl ClipRef {
    /// Which clip: exactly one of `name` or `index`.
    pub fn key(&self) -> Result<ClipKey, WireError> {
        match (&self.name, self.index) {
            (Some(n), None) => Ok(ClipKey::Name(n.clone())),
            (None, Some(i)) => Ok(ClipKey::Index(i)),
            _ => Err(WireError::Shape(
                "a clip is given by exactly one of \"name\" or \"index\"".into(),
            )),
        }
    }

    /// The wrap mode.
    pub fn wrap(&self) -> Wrap {
        if self.looping {
            Wrap::Loop
        } else {
            Wrap::Clamp
        }
    }
}
