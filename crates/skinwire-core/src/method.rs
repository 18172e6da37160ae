//! The skinning methods: the paper's rigid skinning, vertex blending (LBS)
//! and bones blending, and dual quaternion skinning beside them.

use super::bones_blending::BonesBlendingBinding;

/// A skinning method.
#[derive(Debug, Clone, Copy)]
pub enum Method<'a> {
    /// Every vertex follows its dominant joint (paper §2).
    Rigid,
    /// Vertex blending (linear blend skinning, paper §2).
    Lbs,
    /// Bones blending (paper §3) with this binding; unbound vertices use LBS.
    BonesBlending(&'a BonesBlendingBinding),
    /// Dual quaternion skinning.
    Dqs,
}

/// The method names of the API, without a binding attached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum MethodKind {
    /// See [`Method::Rigid`].
    Rigid,
    /// See [`Method::Lbs`].
    #[default]
    Lbs,
    /// See [`Method::BonesBlending`].
    BonesBlending,
    /// See [`Method::Dqs`].
    Dqs,
}

impl MethodKind {
    /// Every method, in documentation order.
    pub const ALL: [MethodKind; 4] = [
        MethodKind::Rigid,
        MethodKind::Lbs,
        MethodKind::BonesBlending,
        MethodKind::Dqs,
    ];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            MethodKind::Rigid => "rigid",
            MethodKind::Lbs => "lbs",
            MethodKind::BonesBlending => "bones_blending",
            MethodKind::Dqs => "dqs",
        }
    }

    /// Parses a wire name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.as_str() == s)
    }
}

impl Method<'_> {
    /// The method's name without its binding.
    pub fn kind(&self) -> MethodKind {
        match self {
            Method::Rigid => MethodKind::Rigid,
            Method::Lbs => MethodKind::Lbs,
            Method::BonesBlending(_) => MethodKind::BonesBlending,
            Method::Dqs => MethodKind::Dqs,
        }
    }
}
