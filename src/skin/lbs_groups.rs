//! Vertex blending laid out for SIMD: vertices grouped by their joint set.
//!
//! LBS per vertex blends up to four skinning matrices chosen by the vertex,
//! which a SIMD kernel can only fetch one vertex at a time. But vertices
//! that share a joint set (the same joints, in canonical order) share the
//! matrices: grouped that way, eight vertices of a group blend in one set of
//! registers, with the group's matrix entries broadcast once and only the
//! weights varying by lane. Real meshes are made of such runs (a forearm's
//! vertices all blend elbow and wrist), so the groups are long.
//!
//! The layout mirrors bones blending's: 8-lane structure-of-arrays blocks
//! per group, lanes past a group's end marked `u32::MAX` and never stored.
//! A block is `4 + stride` lane rows: x, y, z, one weight row per joint of
//! the set, and the vertex indices, so a 1-influence mesh streams 20 bytes
//! per vertex and a 4-influence one 32, no more than the fixed rows. The
//! rows stay authoritative; this is a derived copy for the LBS kernel.

use std::collections::HashMap;

use super::bindings::Influences;
use super::lanes::{LANES, NormalBlock, push_tasks};

/// One row of eight lanes, aligned for a 256-bit load.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes(pub [f32; LANES]);

/// The vertices sharing one joint set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LbsGroup {
    /// The joints, ascending; unused slots repeat the first with weight 0.
    pub joints: [u16; 4],
    /// First block.
    pub start: u32,
    /// One past the last block.
    pub end: u32,
    /// Bounds of the group's rest positions, `(min, max)`: moved by each of
    /// the group's joints, their union holds every LBS result of the group
    /// (a convex combination of those moves, for weights summing to one).
    pub rest_bounds: ([f32; 3], [f32; 3]),
}

/// All vertices of a mesh grouped by joint set, in blocks of eight.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LbsGroups {
    stride: usize,
    groups: Vec<LbsGroup>,
    /// Blocks of `4 + stride` rows: x, y, z, weights, indices (as bits).
    rows: Vec<Lanes>,
    normal_blocks: Vec<NormalBlock>,
    /// `(group, first block, end block)` work items.
    tasks: Vec<(u32, u32, u32)>,
    /// Vertices extreme in rest pose within their group, ascending.
    witnesses: Vec<u32>,
}

/// The directions along which each group's extreme rest vertices are kept
/// as witnesses: the 26 of a cube's faces, edges and corners. Every
/// direction is within 28° of one of them, so however a body is turned,
/// its witnesses span most of its posed extent (`skin::deform_lbs_quantised`
/// reads them for its precision rule instead of bounding every vertex).
const WITNESS_DIRECTIONS: usize = 26;

fn witness_directions() -> [[f32; 3]; WITNESS_DIRECTIONS] {
    let mut out = [[0.0; 3]; WITNESS_DIRECTIONS];
    let mut k = 0;
    for x in [-1.0f32, 0.0, 1.0] {
        for y in [-1.0f32, 0.0, 1.0] {
            for z in [-1.0f32, 0.0, 1.0] {
                if (x, y, z) != (0.0, 0.0, 0.0) {
                    out[k] = [x, y, z];
                    k += 1;
                }
            }
        }
    }
    out
}

impl LbsGroups {
    /// Groups the fixed rows of `influences` (heaviest `stride` per vertex).
    pub fn build(
        influences: &Influences,
        positions: &[[f32; 3]],
        normals: Option<&[[f32; 3]]>,
    ) -> Self {
        let stride = influences.stride();
        let (joints, weights) = influences.rows();
        // Canonical joint set per vertex (`path::joint_set`, the key the
        // path choice counts by).
        let mut order: HashMap<[u16; 4], u32> = HashMap::new();
        let mut keys: Vec<[u16; 4]> = Vec::new();
        let mut members: Vec<Vec<(u32, [f32; 4])>> = Vec::new();
        for v in 0..positions.len() {
            let (key, w) = super::path::joint_set(
                &joints[v * stride..(v + 1) * stride],
                &weights[v * stride..(v + 1) * stride],
            );
            let g = *order.entry(key).or_insert_with(|| {
                keys.push(key);
                members.push(Vec::new());
                (keys.len() - 1) as u32
            });
            members[g as usize].push((v as u32, w));
        }
        let per = 4 + stride;
        let mut groups = Vec::with_capacity(keys.len());
        let mut rows: Vec<Lanes> = Vec::new();
        let mut normal_blocks = Vec::new();
        let mut tasks = Vec::new();
        let mut witnesses = Vec::new();
        let directions = witness_directions();
        for (g, (key, list)) in keys.iter().zip(&members).enumerate() {
            let start = (rows.len() / per) as u32;
            for chunk in list.chunks(LANES) {
                let base = rows.len();
                rows.resize(base + per, Lanes([0.0; LANES]));
                rows[base + 3 + stride] = Lanes([f32::from_bits(u32::MAX); LANES]);
                let mut nb = NormalBlock {
                    x: [0.0; LANES],
                    y: [0.0; LANES],
                    z: [1.0; LANES],
                };
                for (lane, &(v, w)) in chunk.iter().enumerate() {
                    let p = positions[v as usize];
                    for c in 0..3 {
                        rows[base + c].0[lane] = p[c];
                    }
                    for k in 0..stride {
                        rows[base + 3 + k].0[lane] = w[k];
                    }
                    rows[base + 3 + stride].0[lane] = f32::from_bits(v);
                    if let Some(ns) = normals {
                        let n = ns[v as usize];
                        (nb.x[lane], nb.y[lane], nb.z[lane]) = (n[0], n[1], n[2]);
                    }
                }
                if normals.is_some() {
                    normal_blocks.push(nb);
                }
            }
            let end = (rows.len() / per) as u32;
            push_tasks(&mut tasks, g as u32, start, end);
            for d in &directions {
                let along = |v: u32| {
                    let p = positions[v as usize];
                    d[0] * p[0] + d[1] * p[1] + d[2] * p[2]
                };
                let far = list
                    .iter()
                    .map(|&(v, _)| v)
                    .max_by(|&a, &b| along(a).total_cmp(&along(b)));
                witnesses.extend(far);
            }
            let mut rest_bounds = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for &(v, _) in list {
                for (c, &x) in positions[v as usize].iter().enumerate() {
                    rest_bounds.0[c] = rest_bounds.0[c].min(x);
                    rest_bounds.1[c] = rest_bounds.1[c].max(x);
                }
            }
            groups.push(LbsGroup {
                joints: *key,
                start,
                end,
                rest_bounds,
            });
        }
        witnesses.sort_unstable();
        witnesses.dedup();
        witnesses.shrink_to_fit();
        Self {
            stride,
            groups,
            rows,
            normal_blocks,
            tasks,
            witnesses,
        }
    }

    /// Joints per vertex the blocks carry (the rows' stride).
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The groups.
    pub fn groups(&self) -> &[LbsGroup] {
        &self.groups
    }

    /// Lane rows of blocks `start..end`: `4 + stride` rows per block.
    pub fn block_rows(&self, start: usize, end: usize) -> &[Lanes] {
        let per = 4 + self.stride;
        &self.rows[start * per..end * per]
    }

    /// Normal blocks parallel to the blocks (empty without normals).
    pub fn normal_blocks(&self) -> &[NormalBlock] {
        &self.normal_blocks
    }

    /// Parallel work items: `(group, first block, end block)`.
    pub(crate) fn tasks(&self) -> &[(u32, u32, u32)] {
        &self.tasks
    }

    /// Each group's extreme rest vertices along 26 directions, ascending:
    /// posed, their bounds are inside the frame's and span most of it.
    pub fn witnesses(&self) -> &[u32] {
        &self.witnesses
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.rows.capacity() * std::mem::size_of::<Lanes>()
            + self.normal_blocks.capacity() * std::mem::size_of::<NormalBlock>()
            + self.groups.capacity() * std::mem::size_of::<LbsGroup>()
            + self.tasks.capacity() * 12
            + self.witnesses.capacity() * 4
    }
}
