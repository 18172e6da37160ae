//! The skinning methods: the paper's rigid skinning, vertex blending (LBS)
//! and bones blending, and dual quaternion skinning and skinning with
//! optimized centers of rotation beside them.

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
    /// Skinning with optimized centers of rotation (Le & Hodgins 2016),
    /// with the mesh's own centers ([`crate::SkinnedMesh::with_centers`]).
    Cor,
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
    /// See [`Method::Cor`].
    Cor,
}

impl MethodKind {
    /// Every method, in documentation order.
    pub const ALL: [MethodKind; 5] = [
        MethodKind::Rigid,
        MethodKind::Lbs,
        MethodKind::BonesBlending,
        MethodKind::Dqs,
        MethodKind::Cor,
    ];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            MethodKind::Rigid => "rigid",
            MethodKind::Lbs => "lbs",
            MethodKind::BonesBlending => "bones_blending",
            MethodKind::Dqs => "dqs",
            MethodKind::Cor => "cor",
        }
    }

    /// The method of this name, with `binding` for bones blending (the
    /// others take none; `cor` reads the mesh's own centers).
    pub fn with(self, binding: &BonesBlendingBinding) -> Method<'_> {
        match self {
            MethodKind::Rigid => Method::Rigid,
            MethodKind::Lbs => Method::Lbs,
            MethodKind::BonesBlending => Method::BonesBlending(binding),
            MethodKind::Dqs => Method::Dqs,
            MethodKind::Cor => Method::Cor,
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
            Method::Cor => MethodKind::Cor,
        }
    }
}
