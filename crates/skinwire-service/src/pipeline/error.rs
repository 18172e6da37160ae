//! Why a frame was not made: its pose or deformation ([`RequestError`]),
//! its encoding ([`EncodeError`]), or either ([`FrameError`]).

use thiserror::Error;

use crate::skin::SkinError;
use crate::wire::WireError;
use crate::wire::frame::NotFinite;

/// Why a pose could not be made or deformed.
#[derive(Debug, Error)]
pub enum RequestError {
    /// The pose JSON is wrong.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// The core refused.
    #[error(transparent)]
    Skin(#[from] SkinError),
    /// No such clip.
    #[error("the rig has no clip {0} (clips are listed in the rig summary)")]
    UnknownClip(String),
    /// A time that is not a finite number.
    #[error("time {0} is not a finite number of seconds")]
    BadTime(f32),
    /// The pose's morph weights were refused.
    #[error(transparent)]
    Morph(#[from] super::morph::MorphError),
    /// The request's clip layers were refused.
    #[error(transparent)]
    Layer(#[from] super::layers::LayerError),
}

/// Why a deformed frame could not be encoded.
#[derive(Debug, Error)]
pub enum EncodeError {
    /// The frame has values beyond f32 range, which `q16`, JSON and glTF
    /// cannot carry (SKW1 `f32` carries IEEE floats as they are).
    #[error("the pose deforms vertices beyond f32 range (a scale or translation is too large){0}")]
    NotFinite(&'static str),
    /// The `mq16` encoder refused a `q16` frame of ours (a bug).
    #[error(transparent)]
    Mq16(#[from] crate::wire::mq16::Mq16Error),
    /// A JSON frame could not be written (a bug: its floats are finite).
    #[error("writing a JSON frame: {0}")]
    Json(#[from] serde_json::Error),
}

impl From<NotFinite> for EncodeError {
    fn from(_: NotFinite) -> Self {
        EncodeError::NotFinite("; the q16 encoding needs finite values")
    }
}

/// Why a frame was not made: its pose and deformation, or its encoding.
#[derive(Debug, Error)]
pub enum FrameError {
    /// The pose or the deformation failed.
    #[error(transparent)]
    Request(#[from] RequestError),
    /// The encoding failed.
    #[error(transparent)]
    Encode(#[from] EncodeError),
}

impl From<SkinError> for FrameError {
    fn from(e: SkinError) -> Self {
        FrameError::Request(e.into())
    }
}

impl From<NotFinite> for FrameError {
    fn from(e: NotFinite) -> Self {
        FrameError::Encode(e.into())
    }
}
