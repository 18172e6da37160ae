//! The structure-of-arrays blocks the grouped kernels (bones blending and
//! grouped LBS) load, and how their work is split into tasks. Shared by
//! `bones_blending` and `lbs_groups`, which know nothing of each other.

/// SIMD width of the grouped kernels: 8 f32 lanes fill an AVX2 register.
pub const LANES: usize = 8;

/// Eight vertices of one group (a bones-blending joint, an LBS joint set), structure-of-arrays, as the kernel
/// loads them: one aligned 256-bit load per field. Lanes past the group's
/// end have `index == u32::MAX` and are computed but never stored.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(32))]
pub struct Block {
    /// Bind-space x of each lane.
    pub x: [f32; LANES],
    /// Bind-space y.
    pub y: [f32; LANES],
    /// Bind-space z.
    pub z: [f32; LANES],
    /// Blend parameter, curve already applied.
    pub t: [f32; LANES],
    /// Vertex index the lane writes to.
    pub index: [u32; LANES],
}

/// Bind-space normals of a [`Block`], kept apart so positions-only frames
/// do not stream them through the cache.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(32))]
pub struct NormalBlock {
    /// Normal x of each lane.
    pub x: [f32; LANES],
    /// Normal y.
    pub y: [f32; LANES],
    /// Normal z.
    pub z: [f32; LANES],
}

/// Blocks handed to one task of a parallel grouped kernel.
pub(crate) const BLOCKS_PER_TASK: usize = 1024;
/// Vertices handed to one task of the parallel LBS kernel (same size in vertices).
pub(crate) const VERTICES_PER_TASK: usize = BLOCKS_PER_TASK * LANES;

/// Vertices per region of a mesh whose grouped blocks one thread runs
/// (`LbsGroups::regions`): the frame's 96 KiB of positions fit a core's L2
/// beside the blocks being read.
pub(crate) const REGION_VERTICES: usize = VERTICES_PER_TASK;

/// The tasks of blocks `start..end` of group `group`: runs of at most
/// [`BLOCKS_PER_TASK`] blocks.
pub(crate) fn tasks_of(group: u32, start: u32, end: u32) -> impl Iterator<Item = (u32, u32, u32)> {
    (start..end)
        .step_by(BLOCKS_PER_TASK)
        .map(move |s| (group, s, (s + BLOCKS_PER_TASK as u32).min(end)))
}
