//! Rig storage behind a small trait, so that an object-store backend can
//! replace the default data folder without touching the service.
//!
//! A rig is a set of named blobs under its id. The service writes
//! `source` (the upload), `rig.glb` (the canonical skinned GLB),
//! `centers.bin` (its centers of rotation, where it has them) and, last,
//! `meta.json`: a rig whose `meta.json` is missing was never completed and
//! is skipped at start.

mod contract;
mod fs;
mod nats;
mod snapshot;

pub use contract::{Blob, RigStore, StoreError, StoreFault, valid_key};
pub use fs::FsStore;
pub use nats::NatsStore;
