//! skinwire's service: rigs in and out of glTF ([`rig`]), the frame
//! pipeline that makes every frame ([`pipeline`]), the wire encodings
//! ([`wire`]), where rigs are kept ([`store`]), the channels streams post
//! on ([`streams`]), the NATS link ([`nats`]), the paper's subdivision and
//! metrics on rigs ([`refine`], [`analyze`]), the HTTP/WebSocket API
//! ([`service`]) and its composition ([`deployment`]).
//!
//! The skinning itself is [`skinwire_core`], re-exported as [`skin`]; this
//! crate does no skinning math of its own. `ARCHITECTURE.md` is the map.

// Every unsafe block says why it is sound (`// SAFETY: …`).
#![warn(clippy::undocumented_unsafe_blocks)]

pub use skinwire_core as skin;

pub mod analyze;
pub mod deployment;
pub mod nats;
pub mod pipeline;
pub mod refine;
pub mod rig;
pub mod service;
pub mod store;
pub mod streams;
pub mod wire;
