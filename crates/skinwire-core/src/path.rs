//! Which LBS path a mesh takes, chosen once from its layout.
//!
//! The grouped path (`lbs_groups`) blends eight vertices of one joint set
//! at a time with the set's matrices broadcast: on a mesh whose vertices
//! come in long runs of few sets (a chain, a mesh sorted by bone) it is the
//! fastest there is. On a mesh where sets are many and small it pads every
//! block with empty lanes and scatters its stores: uniform random weights
//! make nearly every vertex its own set, a 1-in-8 fill, several times
//! slower than blending each vertex with its own gathered matrices in
//! vertex order (the per-vertex kernels of `kernels`), which is what ozz
//! and the GPU do. The choice is made from the fill of the grouped blocks,
//! which is what that path's cost follows; `skinwire inspect` and the
//! bench print it, and [`super::DeformOptions::path`] forces either path
//! for tests and measurements.

use super::bindings::Influences;
use super::lanes::LANES;

/// The two LBS (and sign-free DQS) paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LbsPath {
    /// Blocks of eight vertices sharing a joint set (`lbs_groups`).
    Grouped,
    /// Each vertex with its own joints, in vertex order.
    PerVertex,
}

impl LbsPath {
    /// The name printed by `inspect` and the bench.
    pub fn as_str(self) -> &'static str {
        match self {
            LbsPath::Grouped => "grouped",
            LbsPath::PerVertex => "per_vertex",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Option<Self> {
        [LbsPath::Grouped, LbsPath::PerVertex]
            .into_iter()
            .find(|p| p.as_str() == s)
    }
}

/// The grouped blocks must be at least this full for the grouped path:
/// padding lanes cost as much as vertices (uniform random K=4 weights at
/// 100k vertices fill 13%, and the grouped path runs at a tenth of the
/// per-vertex one).
pub const GROUPED_MIN_FILL: f32 = 0.75;
/// And a set's vertices must come in runs at least this long on average:
/// the grouped path stores each block's eight vertices where they belong,
/// so runs of one scatter every store (uniform random K=1 weights fill the
/// blocks to 99% with a mean run of 1.0, and the grouped path ran at 0.45×
/// the per-vertex one). Measured on the bench's meshes (docs/benchmarks.md):
/// the realistic humanoid's runs of 4.3 (K=4) to 17.7 (K=1) take the
/// grouped path faster, by 1.4× to 3.4× with normals.
pub const GROUPED_MIN_RUN: f32 = 2.0;
/// Positions only, a frame larger than this (12 bytes a vertex) takes the
/// grouped path only if its runs are at least [`LARGE_FRAME_MIN_RUN`]: the
/// grouped kernel writes a cache line in as many passes as there are sets
/// among its vertices, and once the frame no longer stays in cache between
/// passes each pass fetches the line again. Measured on the realistic
/// humanoid, one thread (docs/benchmarks.md): K=4 (runs of 4.3) grouped ran
/// at 0.83, 0.63, 0.58 and 0.38 of memcpy at 300k, 500k, 700k and 1M
/// vertices against a flat 0.53–0.55 per vertex; with normals the grouped
/// path stays ahead at 1M (its SoA normals cost less than the per-vertex
/// kernels' cofactors), so normals keep the grouped choice.
pub const LARGE_FRAME_BYTES: usize = 10 << 20;
/// See [`LARGE_FRAME_BYTES`]: runs long enough that nearly every cache
/// line (5⅓ vertices) holds one set, so is written once. It was 8: the
/// humanoid's K=1 runs of 18.6 were faster grouped at 1M on the AVX-512
/// machine (1.31 against 1.2 of memcpy), but on a Zen 3 machine, in the
/// bench's interleaved rows (each row starts with cold caches, as a
/// service with many rigs does), per vertex won two runs of three (546
/// against 456 Mvert/s; docs/benchmarks.md): a 5% loss where grouped
/// wins against 20% where it loses.
pub const LARGE_FRAME_MIN_RUN: f32 = 32.0;

/// How a mesh's vertices fall into joint sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetLayout {
    /// Vertices.
    pub vertices: usize,
    /// Distinct joint sets (of the fixed rows' non-zero joints).
    pub sets: usize,
    /// Mean length of a run of consecutive vertices with the same set.
    pub mean_run: f32,
    /// Vertices over the lanes of the grouped blocks (1: no padding).
    pub fill: f32,
}

impl SetLayout {
    /// The layout of `influences`' fixed rows.
    pub fn of(influences: &Influences) -> Self {
        let stride = influences.stride();
        let (joints, weights) = influences.rows();
        let n = influences.vertex_count();
        let mut counts: std::collections::HashMap<[u16; 4], usize> = Default::default();
        let mut runs = 0usize;
        let mut last = None;
        for v in 0..n {
            let (key, _) = joint_set(
                &joints[v * stride..(v + 1) * stride],
                &weights[v * stride..(v + 1) * stride],
            );
            *counts.entry(key).or_default() += 1;
            if last != Some(key) {
                runs += 1;
            }
            last = Some(key);
        }
        let lanes: usize = counts.values().map(|c| c.div_ceil(LANES) * LANES).sum();
        Self {
            vertices: n,
            sets: counts.len(),
            mean_run: n as f32 / runs.max(1) as f32,
            fill: if lanes == 0 {
                1.0
            } else {
                n as f32 / lanes as f32
            },
        }
    }

    /// The path this layout takes for frames with normals, and why, in a
    /// sentence: the grouped layout is built if this is grouped.
    pub fn choose(&self) -> (LbsPath, String) {
        self.choose_for(true)
    }

    /// The path this layout takes for frames with or without normals, and
    /// why, in a sentence.
    pub fn choose_for(&self, normals: bool) -> (LbsPath, String) {
        let full = self.fill >= GROUPED_MIN_FILL;
        let runs = self.mean_run >= GROUPED_MIN_RUN;
        let large = !normals && self.vertices.saturating_mul(12) > LARGE_FRAME_BYTES;
        let cached = !large || self.mean_run >= LARGE_FRAME_MIN_RUN;
        let path = if full && runs && cached {
            LbsPath::Grouped
        } else {
            LbsPath::PerVertex
        };
        let mut why = format!(
            "{} joint sets over {} vertices fill the grouped blocks to {:.0}% (grouped needs {:.0}%) \
             in runs of {:.1} on average (grouped needs {GROUPED_MIN_RUN})",
            self.sets,
            self.vertices,
            self.fill * 100.0,
            GROUPED_MIN_FILL * 100.0,
            self.mean_run
        );
        if large {
            why += &format!(
                "; positions only, a frame over {} MiB needs runs of {LARGE_FRAME_MIN_RUN}",
                LARGE_FRAME_BYTES >> 20
            );
        }
        (path, why)
    }
}

/// A vertex's joint set and its weights in that order: its joints with
/// non-zero weight, ascending, the unused slots repeating the first at
/// weight 0. `SetLayout` counts sets by it and `lbs_groups` groups by it,
/// so the path choice measures exactly the blocks the grouped path builds.
pub(crate) fn joint_set(joints: &[u16], weights: &[f32]) -> ([u16; 4], [f32; 4]) {
    let mut pairs = [(u16::MAX, 0f32); 4];
    let mut n = 0;
    for (&j, &w) in joints.iter().zip(weights) {
        if w > 0.0 && n < 4 {
            pairs[n] = (j, w);
            n += 1;
        }
    }
    pairs[..n].sort_by_key(|p| p.0);
    let first = if n > 0 {
        pairs[0].0
    } else {
        joints.first().copied().unwrap_or(0)
    };
    let mut key = [first; 4];
    let mut w = [0f32; 4];
    for (k, &(j, wt)) in pairs[..n].iter().enumerate() {
        key[k] = j;
        w[k] = wt;
    }
    (key, w)
}
