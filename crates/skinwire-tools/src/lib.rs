//! skinwire's measuring tools, apart from the service so that a server
//! builds without their WebSocket client and plotting library: `bench`
//! (the core's kernels), `loadtest` and `soak` (a running server), the
//! paper's `report`, procedural rigs and the embedded CesiumMan fixture.

// Every unsafe block says why it is sound (`// SAFETY: …`).
#![warn(clippy::undocumented_unsafe_blocks)]

// The service's modules under the names the tools' code uses
// (`crate::rig::…`), as if they were siblings.
use skinwire_service::{analyze, nats, pipeline, rig, skin, streams, wire};

pub mod bench;
pub mod fixtures;
pub mod loadtest;
pub mod procedural;
pub mod report;
pub mod soak;
