//! skinwire: real-time skinned-mesh deformation, served over HTTP and
//! WebSocket. This crate is the `skinwire` command line; its library
//! gathers the workspace's crates under one name:
//!
//! - [`skin`] is [`skinwire_core`], the pure skinning core (Kavan & Žára
//!   2003 and beyond): no I/O, no async, no JSON. Depend on it alone to skin
//!   in a game loop.
//! - [`rig`], [`wire`], [`store`], [`streams`], [`service`] and the rest are
//!   [`skinwire_service`].
//! - `bench`, `loadtest`, `soak`, `report`, `procedural` and `fixtures` are
//!   `skinwire_tools` (the `tools` feature, on by default).
//!
//! See `ARCHITECTURE.md` for the map.

pub use skinwire_core as skin;
pub use skinwire_service::{
    analyze, deployment, nats, pipeline, refine, rig, service, store, streams, wire,
};
#[cfg(feature = "tools")]
pub use skinwire_tools::{bench, fixtures, loadtest, procedural, report, soak};
