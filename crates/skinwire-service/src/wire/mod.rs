//! The protocol: the JSON shapes clients send (poses, bones-blending
//! configurations) and the frames they receive (`SKW1` binary, JSON). Shared
//! by the REST API, the WebSocket streams and the CLI, so all three accept
//! and produce exactly the same bytes.
//!
//! Parsing happens here, at the edge: JSON becomes the core's validated
//! types ([`crate::skin::Pose`], [`crate::skin::BonesBlendingConfig`]) or a
//! [`WireError`] that says which field is wrong.

pub mod body;
pub mod bones_blending;
pub mod frame;
pub mod hits;
pub mod layer;
pub mod mq16;
pub mod pose;
pub mod recipe;
pub mod select;
pub mod stream;

use thiserror::Error;

use crate::skin::SkinError;

/// A request body or file that could not be turned into core types.
#[derive(Debug, Error)]
pub enum WireError {
    /// Not JSON, or not the documented shape.
    #[error("invalid JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The JSON is well formed but names something the rig lacks, or holds
    /// a value the core refuses.
    #[error(transparent)]
    Skin(#[from] SkinError),
    /// A field holds a value outside its documented range.
    #[error("{0}")]
    Invalid(String),
    /// A surface query (a ray, a point, a count) outside its documented
    /// range.
    #[error("{0}")]
    Query(String),
    /// Valid JSON in a combination the protocol does not allow (two of
    /// a one-of, a missing companion field, a number out of range).
    #[error("{0}")]
    Shape(String),
}
