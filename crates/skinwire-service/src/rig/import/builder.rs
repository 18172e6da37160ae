//! The [`Builder`]: the state the rig-building steps share (the checked
//! document, its buffers and hierarchy, the limits, the warnings so far).
//! Each step is a method in the file named for it.

use super::hierarchy::Graph;
use super::limits::ImportLimits;
use crate::skin::Cancel;

/// The rig being built from a checked document: what the steps of
/// `skins`, `geometry`, `weights` and `clips` read, and the warnings they add.
pub(super) struct Builder<'a> {
    /// The validated document.
    pub(super) doc: &'a gltf::Document,
    /// Its buffers' bytes, by buffer index.
    pub(super) buffers: &'a [Vec<u8>],
    /// Its node hierarchy.
    pub(super) graph: &'a Graph,
    /// The limits the rig must keep.
    pub(super) limits: &'a ImportLimits,
    /// What import changed or left out, so far.
    pub(super) warnings: Vec<String>,
    /// [`decoded_budget`](super::limits::decoded_budget) of the upload.
    pub(super) decoded_budget: u64,
    /// Looked at between primitives, vertices and channels.
    pub(super) cancel: &'a Cancel,
    /// A stored `centers.bin` to read the centers of rotation from.
    pub(super) stored_centers: Option<&'a [u8]>,
}

impl<'a> Builder<'a> {
    /// The buffers, as the gltf crate's readers take them.
    pub(super) fn data(&self) -> impl Clone + Fn(gltf::Buffer<'_>) -> Option<&'a [u8]> + 'a {
        let buffers = self.buffers;
        move |b: gltf::Buffer<'_>| buffers.get(b.index()).map(Vec::as_slice)
    }
}
