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
use super::cancel::{Cancel, Cancelled};
use super::lanes::{LANES, NormalBlock, REGION_VERTICES, tasks_of};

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
    /// `(group, first block, end block)` work items, ordered by the region
    /// of the mesh ([`REGION_VERTICES`]) their first vertices fall in.
    tasks: Vec<(u32, u32, u32)>,
    /// Where each region's tasks start in `tasks`, and `tasks.len()` last.
    regions: Vec<u32>,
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
        Self::build_with(influences, positions, normals, &Cancel::never())
            .expect("a token that is never cancelled")
    }

    /// [`LbsGroups::build`], stopped by `cancel` (300 ms for 1M vertices).
    pub fn build_with(
        influences: &Influences,
        positions: &[[f32; 3]],
        normals: Option<&[[f32; 3]]>,
        cancel: &Cancel,
    ) -> Result<Self, Cancelled> {
        let stride = influences.stride();
        let (joints, weights) = influences.rows();
        // Canonical joint set per vertex (`path::joint_set`, the key the
        // path choice counts by).
        let mut order: HashMap<[u16; 4], u32> = HashMap::new();
        let mut keys: Vec<[u16; 4]> = Vec::new();
        let mut members: Vec<Vec<(u32, [f32; 4])>> = Vec::new();
        for v in 0..positions.len() {
            cancel.every(v)?;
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
        let mut region_tasks: Vec<(u32, (u32, u32, u32))> = Vec::new();
        let mut witnesses = Vec::new();
        let directions = witness_directions();
        for (g, (key, list)) in keys.iter().zip(&members).enumerate() {
            let start = (rows.len() / per) as u32;
            for (c, chunk) in list.chunks(LANES).enumerate() {
                cancel.every(c * LANES)?;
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
            // A group's blocks ascend in vertex order; cut them where their
            // first vertex enters the next region.
            let region_of = |b: u32| {
                let first = rows[b as usize * per + 3 + stride].0[0].to_bits();
                first / REGION_VERTICES as u32
            };
            let mut s = start;
            while s < end {
                let r = region_of(s);
                let mut e = s + 1;
                while e < end && region_of(e) == r {
                    e += 1;
                }
                region_tasks.extend(tasks_of(g as u32, s, e).map(|t| (r, t)));
                s = e;
            }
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
        // Stable: within a region, groups keep their order.
        region_tasks.sort_by_key(|&(r, _)| r);
        let mut regions = Vec::new();
        for (i, &(r, _)) in region_tasks.iter().enumerate() {
            if i == 0 || region_tasks[i - 1].0 != r {
                regions.push(i as u32);
            }
        }
        regions.push(region_tasks.len() as u32);
        let tasks = region_tasks.into_iter().map(|(_, t)| t).collect();
        Ok(Self {
            stride,
            groups,
            rows,
            normal_blocks,
            tasks,
            regions,
            witnesses,
        })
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

    /// Work items, `(group, first block, end block)`, region by region.
    pub(crate) fn tasks(&self) -> &[(u32, u32, u32)] {
        &self.tasks
    }

    /// How many regions of [`REGION_VERTICES`] vertices the tasks cover:
    /// the parallel unit. One thread runs a region's tasks, so two threads
    /// rarely write the same cache line of the frame (a set's blocks are
    /// spread through the mesh, and by set the threads' stores interleaved:
    /// realistic 100k, LBS-2, two threads ran at 1.44–1.7× one).
    pub(crate) fn region_count(&self) -> usize {
        self.regions.len().saturating_sub(1)
    }

    /// The tasks of region `r` (below [`Self::region_count`]).
    pub(crate) fn region(&self, r: usize) -> &[(u32, u32, u32)] {
        &self.tasks[self.regions[r] as usize..self.regions[r + 1] as usize]
    }

    /// Each group's extreme rest vertices along 26 directions, ascending:
    /// posed, their bounds are inside the frame's and span most of it.
    pub fn witnesses(&self) -> &[u32] {
        &self.witnesses
    }

    /// The `cor` kernel's center lanes, four rows per block in block order:
    /// x, y, z of each lane's center of rotation and 1, or, where the
    /// vertex has none (`centers` row's fourth entry 0), its `positions`
    /// entry and 0, so that the kernel's `R(v − c) + M c` is LBS there.
    /// Padding lanes hold the origin and 1.
    pub fn center_lanes(&self, centers: &[[f32; 4]], positions: &[[f32; 3]]) -> Vec<Lanes> {
        let per = 4 + self.stride;
        let mut out = Vec::with_capacity(self.rows.len() / per * 4);
        for block in self.rows.chunks_exact(per) {
            let mut rows = [
                Lanes([0.0; LANES]),
                Lanes([0.0; LANES]),
                Lanes([0.0; LANES]),
                Lanes([1.0; LANES]),
            ];
            for (lane, &bits) in block[3 + self.stride].0.iter().enumerate() {
                let v = bits.to_bits();
                if v == u32::MAX {
                    continue;
                }
                let c = centers[v as usize];
                let (p, has) = if c[3] != 0.0 {
                    ([c[0], c[1], c[2]], 1.0)
                } else {
                    (positions[v as usize], 0.0)
                };
                for a in 0..3 {
                    rows[a].0[lane] = p[a];
                }
                rows[3].0[lane] = has;
            }
            out.extend(rows);
        }
        out
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.rows.capacity() * std::mem::size_of::<Lanes>()
            + self.normal_blocks.capacity() * std::mem::size_of::<NormalBlock>()
            + self.groups.capacity() * std::mem::size_of::<LbsGroup>()
            + self.tasks.capacity() * 12
            + self.regions.capacity() * 4
            + self.witnesses.capacity() * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The regions partition the tasks, the tasks cover every block once,
    /// and each task's blocks start in its region.
    #[test]
    fn regions_cover_every_block_once_each_in_its_region() {
        // 13 two-joint sets in runs of 3, repeating through the mesh, so
        // every set's blocks span every region.
        let n = 50_000;
        let mut b = crate::bindings::InfluencesBuilder::new(16);
        for v in 0..n {
            let j = (v / 3) % 13;
            b.push(&[(j, 0.75), (j + 1, 0.25)]).unwrap();
        }
        let positions: Vec<[f32; 3]> = (0..n).map(|v| [v as f32, 0.0, 0.0]).collect();
        let groups = LbsGroups::build(&b.finish(), &positions, None);
        assert_eq!(groups.groups().len(), 13);
        let per = 4 + groups.stride();
        let blocks = groups.rows.len() / per;
        let mut seen = vec![0u32; blocks];
        let mut tasks = 0;
        assert_eq!(groups.region_count(), n.div_ceil(REGION_VERTICES));
        let mut previous: Option<usize> = None;
        for r in 0..groups.region_count() {
            let mut id = None;
            for &(g, s, e) in groups.region(r) {
                tasks += 1;
                let group = groups.groups()[g as usize];
                assert!(group.start <= s && s < e && e <= group.end);
                for b in s..e {
                    seen[b as usize] += 1;
                    let first = groups.rows[b as usize * per + 3 + groups.stride()].0[0].to_bits();
                    let region = first as usize / REGION_VERTICES;
                    assert_eq!(
                        *id.get_or_insert(region),
                        region,
                        "region {r} holds one region"
                    );
                }
            }
            let id = id.expect("a region has blocks");
            assert!(previous.is_none_or(|p| id > p), "regions ascend");
            previous = Some(id);
        }
        assert_eq!(tasks, groups.tasks().len());
        assert!(
            seen.iter().all(|&n| n == 1),
            "every block in exactly one task"
        );
    }
}
