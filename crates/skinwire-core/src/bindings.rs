//! Vertex bindings for vertex blending (LBS), rigid skinning and DQS.
//!
//! ## Layout
//! The fast kernels read one fixed-width row per vertex: `stride` joint
//! indices (`u16`) and `stride` weights (`f32`), where `stride` is the mesh's
//! largest influence count capped at [`FAST_INFLUENCES`]. Rows with fewer
//! influences are padded with weight 0 on their first joint, which adds
//! nothing. A fixed stride keeps the kernel branch-free and lets it be
//! specialised per stride (1, 2, 3, 4), so a 1-influence mesh does not pay
//! for four.
//!
//! Vertices with more than [`FAST_INFLUENCES`] influences (rare in practice:
//! real-time rigs cap at 4) keep their full list in a side table and are
//! recomputed after the fast pass, so any number of influences is exact.
//!
//! Influences of each vertex are sorted by weight, heaviest first (ties by
//! joint index), so the dominant joint of rigid skinning is the first one.

use super::cancel::{Cancel, Cancelled};
use super::error::SkinError;

/// Influences per vertex that the fast kernels take in their fixed-width row:
/// four is what glTF's `JOINTS_0`/`WEIGHTS_0` carry and what GPUs skin with.
pub const FAST_INFLUENCES: usize = 4;

/// Per-vertex joint weights, normalised to sum to 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Influences {
    vertex_count: usize,
    stride: usize,
    joints: Vec<u16>,
    weights: Vec<f32>,
    dominant: Vec<u16>,
    /// Vertices with more than `FAST_INFLUENCES` influences, ascending.
    wide_vertices: Vec<u32>,
    /// CSR offsets into `wide_joints`/`wide_weights`, one more than `wide_vertices`.
    wide_offsets: Vec<u32>,
    wide_joints: Vec<u16>,
    wide_weights: Vec<f32>,
    /// Every `(first, other)` joint pair that shares a vertex in the fixed rows.
    pairs: Vec<(u16, u16)>,
    renormalised: usize,
}

/// The tolerance within which a weight sum counts as 1 when counting
/// renormalised vertices (the glTF validator's own threshold is of this order).
pub const WEIGHT_SUM_TOLERANCE: f32 = 2e-3;

/// Collects per-vertex influence lists and turns them into [`Influences`].
#[derive(Debug)]
pub struct InfluencesBuilder {
    joint_count: usize,
    lists: Vec<Vec<(u16, f32)>>,
    renormalised: usize,
    scratch: Vec<(u16, f32)>,
}

impl InfluencesBuilder {
    /// A builder for a skeleton of `joint_count` joints.
    pub fn new(joint_count: usize) -> Self {
        Self {
            joint_count,
            lists: Vec::new(),
            renormalised: 0,
            scratch: Vec::new(),
        }
    }

    /// Adds the next vertex. Zero weights are dropped, repeated joints are
    /// summed, and the weights are divided by their sum.
    pub fn push(&mut self, influences: &[(usize, f32)]) -> Result<(), SkinError> {
        let vertex = self.lists.len();
        self.scratch.clear();
        for &(joint, weight) in influences {
            if !weight.is_finite() || weight < 0.0 {
                return Err(SkinError::BadWeight { vertex, weight });
            }
            if weight == 0.0 {
                continue;
            }
            if joint >= self.joint_count {
                return Err(SkinError::InfluenceJointOutOfRange {
                    vertex,
                    joint,
                    count: self.joint_count,
                });
            }
            match self.scratch.iter_mut().find(|(j, _)| *j as usize == joint) {
                Some(entry) => entry.1 += weight,
                None => self.scratch.push((joint as u16, weight)),
            }
        }
        let sum: f32 = self.scratch.iter().map(|&(_, w)| w).sum();
        if sum <= 0.0 || !sum.is_finite() {
            return Err(SkinError::ZeroWeightSum { vertex, sum });
        }
        if (sum - 1.0).abs() > WEIGHT_SUM_TOLERANCE {
            self.renormalised += 1;
        }
        let mut list: Vec<(u16, f32)> = self.scratch.iter().map(|&(j, w)| (j, w / sum)).collect();
        list.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        self.lists.push(list);
        Ok(())
    }

    /// Lays the lists out in the fixed-width form the kernels read.
    pub fn finish(self) -> Influences {
        self.finish_with(&Cancel::never())
            .expect("a token that is never cancelled")
    }

    /// [`InfluencesBuilder::finish`], stopped by `cancel` (a pass over
    /// every vertex, and one over the rows).
    pub fn finish_with(self, cancel: &Cancel) -> Result<Influences, Cancelled> {
        let n = self.lists.len();
        let max = self.lists.iter().map(Vec::len).max().unwrap_or(1);
        let stride = max.clamp(1, FAST_INFLUENCES);
        let mut joints = Vec::with_capacity(n * stride);
        let mut weights = Vec::with_capacity(n * stride);
        let mut dominant = Vec::with_capacity(n);
        let mut wide_vertices = Vec::new();
        let mut wide_offsets = vec![0u32];
        let mut wide_joints = Vec::new();
        let mut wide_weights = Vec::new();
        for (v, list) in self.lists.iter().enumerate() {
            cancel.every(v)?;
            let first = list[0].0;
            dominant.push(first);
            for k in 0..stride {
                let (j, w) = list.get(k).copied().unwrap_or((first, 0.0));
                joints.push(j);
                weights.push(w);
            }
            if list.len() > stride {
                wide_vertices.push(v as u32);
                for &(j, w) in list {
                    wide_joints.push(j);
                    wide_weights.push(w);
                }
                wide_offsets.push(wide_joints.len() as u32);
            }
        }
        let mut pairs: Vec<(u16, u16)> = Vec::new();
        {
            let mut seen = std::collections::HashSet::new();
            for (v, row) in joints.chunks(stride).enumerate() {
                cancel.every(v)?;
                for &other in &row[1..] {
                    if other != row[0] && seen.insert((row[0], other)) {
                        pairs.push((row[0], other));
                    }
                }
            }
        }
        Ok(Influences {
            vertex_count: n,
            stride,
            joints,
            weights,
            dominant,
            wide_vertices,
            wide_offsets,
            wide_joints,
            wide_weights,
            pairs,
            renormalised: self.renormalised,
        })
    }
}

impl Influences {
    /// Builds from one list of `(joint, weight)` per vertex.
    pub fn from_lists<L: AsRef<[(usize, f32)]>>(
        joint_count: usize,
        lists: &[L],
    ) -> Result<Self, SkinError> {
        let mut b = InfluencesBuilder::new(joint_count);
        for l in lists {
            b.push(l.as_ref())?;
        }
        Ok(b.finish())
    }

    /// Every vertex follows one joint with weight 1.
    pub fn rigid(joint_count: usize, joints: &[usize]) -> Result<Self, SkinError> {
        let lists: Vec<[(usize, f32); 1]> = joints.iter().map(|&j| [(j, 1.0)]).collect();
        Self::from_lists(joint_count, &lists)
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// Width of the fixed rows (1 to [`FAST_INFLUENCES`]).
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The largest number of influences on one vertex.
    pub fn max_influences(&self) -> usize {
        (0..self.wide_vertices.len())
            .map(|i| (self.wide_offsets[i + 1] - self.wide_offsets[i]) as usize)
            .max()
            .unwrap_or(0)
            .max(self.stride)
    }

    /// How many vertices had weights that did not sum to 1 and were rescaled.
    pub fn renormalised(&self) -> usize {
        self.renormalised
    }

    /// The joint with the largest weight on vertex `v`.
    #[inline]
    pub fn dominant(&self, v: usize) -> usize {
        self.dominant[v] as usize
    }

    /// Dominant joint per vertex, for the rigid kernel.
    pub(crate) fn dominant_slice(&self) -> &[u16] {
        &self.dominant
    }

    /// Fixed-width rows: `(joints, weights)`, `stride` entries per vertex.
    pub(crate) fn rows(&self) -> (&[u16], &[f32]) {
        (&self.joints, &self.weights)
    }

    /// The first vertex with a joint at or past `count`, and that joint:
    /// `SkinnedMesh` refuses influences built for a larger skeleton than
    /// its own, so that the kernels' unchecked joint reads stay in range.
    pub(crate) fn joint_past(&self, count: usize) -> Option<(usize, usize)> {
        let fixed = self
            .joints
            .iter()
            .position(|&j| j as usize >= count)
            .map(|i| (i / self.stride.max(1), self.joints[i] as usize));
        let wide = || {
            self.wide_vertices.iter().enumerate().find_map(|(i, &v)| {
                self.wide(i)
                    .0
                    .iter()
                    .find(|&&j| j as usize >= count)
                    .map(|&j| (v as usize, j as usize))
            })
        };
        fixed.or_else(wide)
    }

    /// Distinct `(first joint, other joint)` pairs of the fixed rows: the only
    /// pairs whose dual quaternions DQS ever compares.
    pub(crate) fn pairs(&self) -> &[(u16, u16)] {
        &self.pairs
    }

    /// Vertices whose full list is longer than the fixed row.
    pub(crate) fn wide_vertices(&self) -> &[u32] {
        &self.wide_vertices
    }

    /// The full list of the `i`-th wide vertex.
    pub(crate) fn wide(&self, i: usize) -> (&[u16], &[f32]) {
        let (a, b) = (
            self.wide_offsets[i] as usize,
            self.wide_offsets[i + 1] as usize,
        );
        (&self.wide_joints[a..b], &self.wide_weights[a..b])
    }

    /// Every influence of vertex `v` with non-zero weight, heaviest first.
    pub fn vertex(&self, v: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let (joints, weights) = match self.wide_vertices.binary_search(&(v as u32)) {
            Ok(i) => self.wide(i),
            Err(_) => {
                let r = v * self.stride..(v + 1) * self.stride;
                (&self.joints[r.clone()], &self.weights[r])
            }
        };
        joints
            .iter()
            .zip(weights)
            .filter(|(_, w)| **w > 0.0)
            .map(|(&j, &w)| (j as usize, w))
    }

    /// Bytes held by the arrays, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.joints.capacity() * 2
            + self.weights.capacity() * 4
            + self.dominant.capacity() * 2
            + self.wide_vertices.capacity() * 4
            + self.wide_offsets.capacity() * 4
            + self.wide_joints.capacity() * 2
            + self.wide_weights.capacity() * 4
            + self.pairs.capacity() * 4
    }
}
