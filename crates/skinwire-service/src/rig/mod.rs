//! Rigs: what users upload. A [`Rig`] is a validated skinned mesh (the
//! core's `SkinnedMesh`), its clips, and what export needs to write it
//! back (primitives, UVs, materials, textures).
//!
//! - [`model`] holds the `Rig` and its parts.
//! - [`import`] turns glTF 2.0 bytes into a `Rig` (see its module docs for
//!   every rule: scene graph, vertex order, weights, animations).
//! - [`export`] writes a posed mesh, or the rig itself, as GLB.
//! - [`glb`] is the binary container.
//! - [`centers`] computes a rig's centers of rotation and keeps them as a
//!   stored blob.
//! - [`subdivide`] turns a rig's primitives into the core's surface and back.

pub mod centers;
pub mod export;
pub mod glb;
pub mod import;
pub mod model;
pub mod morph;
pub mod subdivide;

pub use import::{ImportError, ImportLimits, import, import_stored, import_with};
pub use model::{
    AttributeSemantic, ClipSel, ClipSummary, Image, JointSummary, MAX_EXTRA_ATTRIBUTES,
    MaterialSet, Primitive, Rig, RigSummary, VertexAttribute,
};
pub use morph::{MorphKeyError, MorphSet, MorphSets, MorphSummary};
