//! skinwire: real-time skinned-mesh deformation, served over HTTP and WebSocket.
//!
//! - [`skin`] is the skinning core (Kavan & Žára 2003 and beyond): pure code,
//!   no I/O. Everything else calls it.
//!
//! See `ARCHITECTURE.md` for the map of the crate.

// Every unsafe block says why it is sound (`// SAFETY: …`).
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod analyze;
#[cfg(feature = "tools")]
pub mod bench;
pub mod fixtures;
#[cfg(feature = "tools")]
pub mod loadtest;
pub mod nats;
pub mod procedural;
pub mod refine;
#[cfg(feature = "tools")]
pub mod report;
pub mod request;
pub mod rig;
pub mod service;
pub mod skin;
#[cfg(feature = "tools")]
pub mod soak;
pub mod store;
pub mod streams;
pub mod wire;
