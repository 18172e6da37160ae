//! Morph targets (blend shapes): bind-space deltas of positions and
//! normals, added before skinning as glTF specifies,
//! `p = p₀ + Σₜ wₜ·Δpₜ` and `n = n₀ + Σₜ wₜ·Δnₜ`, then skinned (the normal
//! renormalised) by any method.
//!
//! **Sparse.** A face target moves a few percent of a body, so a target
//! is kept as runs over the vertices that any target moves (`moved`, in
//! ascending order), its deltas dense inside a run. A frame pays only for
//! the targets with a non-zero weight, and only over the vertices they
//! move; with every weight zero it pays nothing.
//!
//! **Skinned again, not skinned twice.** The frame is first skinned as if
//! unmorphed, by whatever path the mesh takes (grouped blocks,
//! bones-blending blocks, per vertex). Then the vertices the active
//! targets move are skinned again from their morphed bind positions with
//! the per-vertex kernel (the blocks kernel's lane function for vertices
//! bound by bones blending) and written over. That equals morphing first
//! because every method's transform of a vertex depends on the vertex's
//! weights and binding, not on its position: bones blending's `t` is the
//! binding's, fixed at bind time, as the weights are. It leaves every fast
//! path as it is. The pass itself is `morph_pass`.

use super::bindings::{Influences, InfluencesBuilder};
use super::error::SkinError;
use super::morph_compact::{CompactDeltas, DELTA_TOLERANCE, diagonal};

/// The mesh data the targets are laid out against (`SkinnedMesh`'s, which
/// builds them: this module does not know the mesh).
pub(crate) struct Base<'a> {
    pub positions: &'a [[f32; 3]],
    pub normals: Option<&'a [[f32; 3]]>,
    pub influences: &'a Influences,
    pub joint_count: usize,
}

/// One morph target as given: the vertices it moves and their deltas.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SparseTarget {
    /// The mesh vertices it moves, strictly ascending.
    pub vertices: Vec<u32>,
    /// Their position deltas, one per vertex.
    pub positions: Vec<[f32; 3]>,
    /// Their normal deltas, one per vertex, if the target has them.
    pub normals: Option<Vec<[f32; 3]>>,
}

impl SparseTarget {
    /// The target of dense per-vertex deltas (one per mesh vertex): the
    /// vertices whose position or normal delta is not zero.
    pub fn from_dense(positions: &[[f32; 3]], normals: Option<&[[f32; 3]]>) -> Self {
        let moves = |v: usize| {
            positions[v] != [0.0; 3] || normals.is_some_and(|n| n.get(v) != Some(&[0.0; 3]))
        };
        let vertices: Vec<u32> = (0..positions.len())
            .filter(|&v| moves(v))
            .map(|v| v as u32)
            .collect();
        Self {
            positions: vertices.iter().map(|&v| positions[v as usize]).collect(),
            normals: normals.map(|n| {
                vertices
                    .iter()
                    .map(|&v| n.get(v as usize).copied().unwrap_or([0.0; 3]))
                    .collect()
            }),
            vertices,
        }
    }
}

/// One vertex's deltas in one target ([`MorphTargets::deltas`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetDelta {
    /// The mesh vertex.
    pub vertex: u32,
    /// Its position delta.
    pub position: [f32; 3],
    /// Its normal delta, where the targets have normals.
    pub normal: Option<[f32; 3]>,
}

/// A target's deltas for `len` consecutive moved vertices from `start`
/// (indices into [`MorphTargets`]' `moved`), at `delta` in the delta arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Run {
    pub(crate) start: u32,
    pub(crate) len: u32,
    pub(crate) delta: u32,
}

/// Consecutive moved vertices closer than this share one run (the gap's
/// deltas are zero): fewer, longer runs for the accumulation loop.
const RUN_GAP: u32 = 8;

/// The largest weight magnitude a pose or clip may give: far past any
/// shape's use (they live in 0..1, a few overshoot), and small enough that
/// no interpolation or sum of weighted deltas overflows f32.
pub const MAX_WEIGHT: f32 = 1e4;

/// Not a moved vertex (in `slot`).
pub(crate) const NONE: u32 = u32::MAX;

/// A mesh's morph targets, validated and laid out for the frame path.
#[derive(Debug, Clone, PartialEq)]
pub struct MorphTargets {
    pub(crate) vertex_count: usize,
    /// The vertices any target moves, ascending.
    pub(crate) moved: Vec<u32>,
    /// Per mesh vertex, its index in `moved`, or `NONE`.
    pub(crate) slot: Vec<u32>,
    /// The moved vertices' bind positions, normals (empty if the mesh has
    /// none) and influences, gathered so that their second skinning reads
    /// memory in order.
    pub(crate) bind_positions: Vec<[f32; 3]>,
    pub(crate) bind_normals: Vec<[f32; 3]>,
    pub(crate) influences: Influences,
    /// Per target, its range of `runs`.
    pub(crate) target_runs: Vec<(u32, u32)>,
    pub(crate) runs: Vec<Run>,
    pub(crate) delta_positions: Vec<[f32; 3]>,
    /// Empty when no target has normal deltas.
    pub(crate) delta_normals: Vec<[f32; 3]>,
    /// The deltas as the frame reads them (`morph_compact`), index for
    /// index with the f32 arrays, which stay the targets' own.
    pub(crate) compact_positions: CompactDeltas,
    pub(crate) compact_normals: CompactDeltas,
}

impl MorphTargets {
    /// Checks the targets against the mesh (vertices in range and strictly
    /// ascending, one delta per vertex, every delta finite) and lays them
    /// out; `SkinnedMesh::with_morph_targets` calls it.
    pub(crate) fn new(mesh: &Base<'_>, targets: &[SparseTarget]) -> Result<Self, SkinError> {
        let n = mesh.positions.len();
        let mut slot = vec![NONE; n];
        for (t, target) in targets.iter().enumerate() {
            check_target(t, target, n)?;
            for &v in &target.vertices {
                slot[v as usize] = 0;
            }
        }
        let moved: Vec<u32> = (0..n as u32).filter(|&v| slot[v as usize] == 0).collect();
        for (c, &v) in moved.iter().enumerate() {
            slot[v as usize] = c as u32;
        }
        let mut out = Self {
            vertex_count: n,
            bind_positions: moved.iter().map(|&v| mesh.positions[v as usize]).collect(),
            bind_normals: mesh.normals.map_or_else(Vec::new, |ns| {
                moved.iter().map(|&v| ns[v as usize]).collect()
            }),
            influences: gather_influences(mesh, &moved)?,
            moved,
            slot,
            target_runs: Vec::with_capacity(targets.len()),
            runs: Vec::new(),
            delta_positions: Vec::new(),
            delta_normals: Vec::new(),
            compact_positions: CompactDeltas::default(),
            compact_normals: CompactDeltas::default(),
        };
        let with_normals = targets.iter().any(|t| t.normals.is_some());
        for target in targets {
            out.push_runs(target, with_normals);
        }
        let tolerance = DELTA_TOLERANCE * diagonal(mesh.positions);
        out.compact_positions = CompactDeltas::new(&out.delta_positions, tolerance);
        out.compact_normals = CompactDeltas::new(&out.delta_normals, DELTA_TOLERANCE);
        Ok(out)
    }

    /// Appends one target's runs and deltas.
    fn push_runs(&mut self, target: &SparseTarget, with_normals: bool) {
        let first = self.runs.len() as u32;
        let mut i = 0;
        while i < target.vertices.len() {
            let start = self.slot[target.vertices[i] as usize];
            let mut end = start + 1;
            let mut j = i + 1;
            while j < target.vertices.len() {
                let c = self.slot[target.vertices[j] as usize];
                // Slots ascend with the vertices (`check_target`), so `c >= end`.
                if c.saturating_sub(end) >= RUN_GAP {
                    break;
                }
                end = c + 1;
                j += 1;
            }
            let delta = self.delta_positions.len();
            let len = (end - start) as usize;
            self.delta_positions.resize(delta + len, [0.0; 3]);
            if with_normals {
                self.delta_normals.resize(delta + len, [0.0; 3]);
            }
            for k in i..j {
                let at = delta + (self.slot[target.vertices[k] as usize] - start) as usize;
                self.delta_positions[at] = target.positions[k];
                if let Some(ns) = &target.normals {
                    self.delta_normals[at] = ns[k];
                }
            }
            self.runs.push(Run {
                start,
                len: end - start,
                delta: delta as u32,
            });
            i = j;
        }
        self.target_runs.push((first, self.runs.len() as u32));
    }

    /// The number of targets.
    pub fn target_count(&self) -> usize {
        self.target_runs.len()
    }

    /// The number of mesh vertices the targets were built for.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// The vertices any target moves.
    pub fn moved_vertices(&self) -> usize {
        self.moved.len()
    }

    /// Position deltas stored over all targets (a frame with every target
    /// active adds each once).
    pub fn delta_count(&self) -> usize {
        self.delta_positions.len()
    }

    /// Whether any target has normal deltas.
    pub fn has_normals(&self) -> bool {
        !self.delta_normals.is_empty()
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        (self.moved.capacity() + self.slot.capacity()) * 4
            + (self.bind_positions.capacity()
                + self.bind_normals.capacity()
                + self.delta_positions.capacity()
                + self.delta_normals.capacity())
                * 12
            + self.runs.capacity() * std::mem::size_of::<Run>()
            + self.target_runs.capacity() * 8
            + self.influences.heap_bytes()
            + self.compact_positions.heap_bytes()
            + self.compact_normals.heap_bytes()
    }

    /// One target's deltas in vertex order: each vertex of its runs (the
    /// zero deltas a run spans included), its position delta and, where
    /// any target has them, its normal delta.
    pub fn deltas(&self, t: usize) -> impl Iterator<Item = TargetDelta> + '_ {
        let (first, end) = self.target_runs.get(t).copied().unwrap_or((0, 0));
        self.runs[first as usize..end as usize]
            .iter()
            .flat_map(move |r| {
                (0..r.len as usize).map(move |k| {
                    let d = r.delta as usize + k;
                    TargetDelta {
                        vertex: self.moved[r.start as usize + k],
                        position: self.delta_positions[d],
                        normal: self.delta_normals.get(d).copied(),
                    }
                })
            })
    }

    /// Checks one frame's weights: one per target, each finite and within
    /// ±[`MAX_WEIGHT`].
    pub fn check_weights(&self, weights: &[f32]) -> Result<(), SkinError> {
        if weights.len() != self.target_count() {
            return Err(SkinError::MorphWeightCount {
                got: weights.len(),
                expected: self.target_count(),
            });
        }
        match weights.iter().position(|w| !within(*w, MAX_WEIGHT)) {
            Some(t) => Err(SkinError::BadMorphWeight {
                target: t,
                weight: weights[t],
            }),
            None => Ok(()),
        }
    }

    /// The morphed bind positions and normals of every vertex of the mesh
    /// whose bind `positions` and `normals` these are, the plain way: for
    /// tests and measurements.
    pub fn morphed_bind(
        &self,
        positions: &[[f32; 3]],
        normals: Option<&[[f32; 3]]>,
        weights: &[f32],
    ) -> (Vec<[f32; 3]>, Option<Vec<[f32; 3]>>) {
        let mut pos = positions.to_vec();
        let mut nrm = normals.map(<[_]>::to_vec);
        let weights = &weights[..weights.len().min(self.target_count())];
        for (t, &w) in weights.iter().enumerate().filter(|(_, w)| **w != 0.0) {
            let (a, b) = self.target_runs[t];
            for r in &self.runs[a as usize..b as usize] {
                for k in 0..r.len as usize {
                    let v = self.moved[r.start as usize + k] as usize;
                    let d = self.delta_positions[r.delta as usize + k];
                    (0..3).for_each(|c| pos[v][c] += w * d[c]);
                    if let (Some(ns), true) = (nrm.as_mut(), self.has_normals()) {
                        let d = self.delta_normals[r.delta as usize + k];
                        (0..3).for_each(|c| ns[v][c] += w * d[c]);
                    }
                }
            }
        }
        (pos, nrm)
    }
}

/// A target's own rules, against a mesh of `n` vertices.
fn check_target(t: usize, target: &SparseTarget, n: usize) -> Result<(), SkinError> {
    let bad = |reason: String| SkinError::BadMorphTarget { target: t, reason };
    let count = target.vertices.len();
    if target.positions.len() != count {
        return Err(bad(format!(
            "{} position deltas for {count} vertices",
            target.positions.len()
        )));
    }
    if let Some(ns) = &target.normals
        && ns.len() != count
    {
        return Err(bad(format!(
            "{} normal deltas for {count} vertices",
            ns.len()
        )));
    }
    if let Some(w) = target.vertices.windows(2).find(|w| w[0] >= w[1]) {
        return Err(bad(format!(
            "vertices are not strictly ascending ({} then {})",
            w[0], w[1]
        )));
    }
    if let Some(&v) = target.vertices.last().filter(|&&v| v as usize >= n) {
        return Err(bad(format!("vertex {v} is past the mesh's {n} vertices")));
    }
    let finite = |d: &[[f32; 3]]| d.iter().position(|x| !x.iter().all(|c| c.is_finite()));
    if let Some(k) = finite(&target.positions) {
        return Err(bad(format!(
            "vertex {}: position delta is not finite",
            target.vertices[k]
        )));
    }
    if let Some(k) = target.normals.as_deref().and_then(finite) {
        return Err(bad(format!(
            "vertex {}: normal delta is not finite",
            target.vertices[k]
        )));
    }
    Ok(())
}

/// The influences of the moved vertices, in their order, as the mesh has them.
fn gather_influences(mesh: &Base<'_>, moved: &[u32]) -> Result<Influences, SkinError> {
    let infl = mesh.influences;
    let mut b = InfluencesBuilder::new(mesh.joint_count);
    let mut list: Vec<(usize, f32)> = Vec::new();
    for &v in moved {
        list.clear();
        list.extend(infl.vertex(v as usize));
        b.push(&list)?;
    }
    Ok(b.finish())
}

/// What a frame's morph pass keeps between frames so that it allocates
/// nothing after the first: morphed bind vertices, their skinned results,
/// which moved vertices the active targets touch, and their spans.
#[derive(Debug, Clone, Default)]
pub(crate) struct MorphScratch {
    pub(crate) positions: Vec<[f32; 3]>,
    pub(crate) normals: Vec<[f32; 3]>,
    pub(crate) out_positions: Vec<[f32; 3]>,
    pub(crate) out_normals: Vec<[f32; 3]>,
    pub(crate) touched: Vec<u64>,
    pub(crate) spans: Vec<(u32, u32)>,
    /// The pass's chunks of moved vertices, one per thread at most.
    pub(crate) chunks: Vec<(u32, u32)>,
}

impl MorphScratch {
    /// Bytes held, for memory accounting.
    pub(crate) fn heap_bytes(&self) -> usize {
        (self.positions.capacity()
            + self.normals.capacity()
            + self.out_positions.capacity()
            + self.out_normals.capacity())
            * 12
            + self.touched.capacity() * 8
            + (self.spans.capacity() + self.chunks.capacity()) * 8
    }
}

/// Whether `x` is a finite number within `±max` (NaN is not).
pub(crate) fn within(x: f32, max: f32) -> bool {
    x.is_finite() && x.abs() <= max
}
