//! Why a file was refused: [`ImportError`], which every stage returns,
//! and the helper that builds its most common case, a layout error.

use thiserror::Error;

use crate::rig::glb::GlbError;
use crate::skin::SkinError;

/// Why a file was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ImportError {
    /// The GLB container is broken.
    #[error(transparent)]
    Container(#[from] GlbError),
    /// The JSON does not parse, or is not glTF.
    #[error("invalid glTF JSON: {0}")]
    Json(String),
    /// glTF schema validation failed (indices out of range and the like).
    #[error("invalid glTF: {0}")]
    Invalid(String),
    /// A buffer or image refers to something outside the upload.
    #[error(
        "{what} {index} refers to {kind} \"{uri}\"; upload a GLB or embed the {what}s as data: URIs"
    )]
    ExternalUri {
        /// `"buffer"` or `"image"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// `"external file"`, `"a file:// URI"`, `"a path outside the upload"`, ...
        kind: &'static str,
        /// The URI as given.
        uri: String,
    },
    /// A `data:` URI cannot be decoded.
    #[error("{what} {index}: bad data URI: {reason}")]
    DataUri {
        /// `"buffer"` or `"image"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// A buffer view or accessor does not fit its data, or has the wrong type.
    #[error("{what} {index}: {reason}")]
    Layout {
        /// `"accessor"`, `"buffer view"`, `"buffer"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// The node hierarchy is not a forest.
    #[error("node hierarchy: {0}")]
    Hierarchy(String),
    /// A skin, mesh or animation is inconsistent.
    #[error("{0}")]
    Content(String),
    /// A configured limit was exceeded.
    #[error("the rig has {value} {limit}, over the limit of {max} (limit \"{limit}\")")]
    Limit {
        /// The limit's name: `vertices`, `joints`, `influences`, `nodes`,
        /// `depth`, `accessor elements`, `decoded accessor bytes`,
        /// `decoded animation bytes`, `image bytes`.
        limit: &'static str,
        /// The value found.
        value: usize,
        /// The limit.
        max: usize,
    },
    /// An extension the file requires is not supported.
    #[error("the file requires extension {0}, which skinwire does not support")]
    UnsupportedExtension(String),
    /// The core refused the skeleton, weights or clips.
    #[error(transparent)]
    Skin(#[from] SkinError),
    /// The caller stopped the import (its request's deadline passed).
    #[error(transparent)]
    Cancelled(#[from] crate::skin::Cancelled),
    /// The parser failed in a way the checks above did not foresee.
    #[error("the glTF parser failed on this file: {0}")]
    Internal(String),
}

/// An [`ImportError::Layout`]: `what` `index` does not fit its data.
pub(super) fn layout(what: &'static str, index: usize, reason: impl Into<String>) -> ImportError {
    ImportError::Layout {
        what,
        index,
        reason: reason.into(),
    }
}
