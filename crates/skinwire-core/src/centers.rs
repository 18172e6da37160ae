//! Centers of rotation (Le & Hodgins, *Real-time Skeletal Skinning with
//! Optimized Centers of Rotation*, SIGGRAPH 2016): a per-vertex point,
//! computed once from the rig's own weights and bind pose, about which a
//! vertex rotates by its blended quaternion while the point itself moves
//! by LBS. It removes LBS's collapse at twists and DQS's bulge at bends.
//!
//! - [`similarity`]: `s(a, b) = Σ_{j<k} a_j a_k b_j b_k · exp(−(a_j b_k −
//!   a_k b_j)² / σ²)`, zero unless `a` and `b` share two joints.
//! - [`Centers::compute`]: `p_i = Σ_t s(w_i, w_t) A_t c_t / Σ_t s(w_i,
//!   w_t) A_t` over the triangles `t` (area `A_t`, centroid `c_t`, `w_t`
//!   the mean of its corners' weights). Only triangles that share a pair of
//!   joints with a vertex add to its sums, so the sum is taken pair by
//!   pair over an index of the triangles by joint pair, once per distinct
//!   weight vector; [`centers_brute`] is the sum over every triangle, its
//!   reference. Exact: no bucketing of weights.
//! - [`deform_vertex`]: the deformation, the scalar reference the kernels
//!   are to be compared with.

use std::collections::HashMap;

use glam::{Mat3, Mat4, Quat, Vec3};

use crate::bindings::Influences;
use crate::cancel::{CHECK_EVERY, Cancel, Cancelled};
use crate::hits::Triangles;
use crate::rotation::polar;

/// The similarity kernel's width, the paper's σ.
pub const SIGMA: f64 = 0.1;

/// A sparse weight vector: joints ascending, each weight above zero.
type Weights = Vec<(u32, f64)>;

/// Vertex `v`'s weights, sparse and by joint.
fn weights_of(influences: &Influences, v: usize) -> Weights {
    let mut w: Weights = influences
        .vertex(v)
        .filter(|&(_, w)| w > 0.0)
        .map(|(j, w)| (j as u32, f64::from(w)))
        .collect();
    w.sort_by_key(|&(j, _)| j);
    w
}

/// The mean of three sparse weight vectors.
fn mean3(parts: [&Weights; 3]) -> Weights {
    let mut all: Weights = parts.iter().flat_map(|p| p.iter().copied()).collect();
    all.sort_by_key(|&(j, _)| j);
    let mut out: Weights = Vec::with_capacity(all.len());
    for (j, w) in all {
        match out.last_mut() {
            Some((k, s)) if *k == j => *s += w,
            _ => out.push((j, w)),
        }
    }
    out.iter_mut().for_each(|(_, w)| *w /= 3.0);
    out
}

/// One pair `j < k`'s term of the similarity.
#[inline]
fn pair_term(aj: f64, ak: f64, bj: f64, bk: f64, sigma: f64) -> f64 {
    let d = aj * bk - ak * bj;
    aj * ak * bj * bk * (-(d * d) / (sigma * sigma)).exp()
}

/// `s(a, b)` of two weight vectors given as `(joint, weight)` in any
/// order, with kernel width `sigma`.
pub fn similarity(a: &[(u32, f64)], b: &[(u32, f64)], sigma: f64) -> f64 {
    // A pair adds only where both vectors weigh both joints.
    let shared: Vec<(f64, f64)> = a
        .iter()
        .filter_map(|&(j, aj)| {
            let bj: f64 = b.iter().filter(|&&(k, _)| k == j).map(|&(_, w)| w).sum();
            (aj > 0.0 && bj > 0.0).then_some((aj, bj))
        })
        .collect();
    let mut s = 0.0;
    for x in 0..shared.len() {
        for y in x + 1..shared.len() {
            let ((aj, bj), (ak, bk)) = (shared[x], shared[y]);
            s += pair_term(aj, ak, bj, bk, sigma);
        }
    }
    s
}

/// What the sums need of one triangle.
struct TriangleTerms {
    area: f64,
    centroid: [f64; 3],
    weights: Weights,
}

fn triangle_terms(positions: &[[f32; 3]], corners: [u32; 3], w: [&Weights; 3]) -> TriangleTerms {
    let p = corners.map(|v| Vec3::from_array(positions[v as usize]).as_dvec3());
    TriangleTerms {
        area: 0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length(),
        centroid: ((p[0] + p[1] + p[2]) / 3.0).to_array(),
        weights: mean3(w),
    }
}

/// Every vertex's center of rotation, in bind space (`None`: no triangle
/// shares two joints with it, and it is skinned by LBS).
///
/// Laid out for the kernels: `[x, y, z, 1]` for a vertex with a center,
/// `[0, 0, 0, 0]` for one without, 16 bytes a vertex.
#[derive(Debug, Clone, PartialEq)]
pub struct Centers {
    points: Vec<[f32; 4]>,
}

/// A kernel row for `c`.
fn row(c: Option<[f32; 3]>) -> [f32; 4] {
    c.map_or([0.0; 4], |[x, y, z]| [x, y, z, 1.0])
}

/// Why centers were not computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CentersError {
    /// The caller's [`Cancel`] was set.
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    /// The sums would take more terms than allowed.
    #[error(
        "centers of rotation would take {terms} similarity terms (vertex weight vectors × triangles sharing a joint pair), over the limit of {limit}"
    )]
    TooCostly {
        /// Terms the sums would take.
        terms: u64,
        /// The limit.
        limit: u64,
    },
}

/// A triangle that weighs a joint pair: that pair's two weights, its
/// area, and its area times its centroid.
type PairEntry = (f64, f64, f64, [f64; 3]);

/// Terms one entry of the sums' indexes counts as against a budget: an
/// entry (a joint pair of one triangle's mean weights, or of one vertex's
/// weights) holds about 100 bytes while the sums run, so a budget of 2³⁰
/// terms lets the indexes hold at most 4M entries (about 400 MB).
pub const ENTRY_TERMS: u64 = 256;

/// The entries the sums' indexes will hold, counted in one pass over the
/// triangles before any is built.
fn index_entries(
    weights: &[Weights],
    triangles: &Triangles,
    cancel: &Cancel,
) -> Result<u64, Cancelled> {
    let pairs = |m: usize| (m * m.saturating_sub(1) / 2) as u64;
    let mut entries: u64 = weights.iter().map(|w| pairs(w.len())).sum();
    let mut joints: Vec<u32> = Vec::new();
    for t in 0..triangles.len() {
        if t.is_multiple_of(CHECK_EVERY) {
            cancel.check()?;
        }
        joints.clear();
        for v in triangles.corners(t) {
            joints.extend(weights[v as usize].iter().map(|&(j, _)| j));
        }
        joints.sort_unstable();
        joints.dedup();
        entries += pairs(joints.len());
    }
    Ok(entries)
}

/// Refuses sums whose indexes would hold more than `max_terms /
/// ENTRY_TERMS` entries, before they are built; returns what the entries
/// count as.
fn entries_within(
    weights: &[Weights],
    triangles: &Triangles,
    max_terms: u64,
    cancel: &Cancel,
) -> Result<u64, CentersError> {
    let cost = index_entries(weights, triangles, cancel)?.saturating_mul(ENTRY_TERMS);
    if cost > max_terms {
        return Err(CentersError::TooCostly {
            terms: cost,
            limit: max_terms,
        });
    }
    Ok(cost)
}

/// The triangles by joint pair `(j, k)`, `j < k`, each with its weights of
/// `j` and `k`.
fn pair_index(
    positions: &[[f32; 3]],
    weights: &[Weights],
    triangles: &Triangles,
    cancel: &Cancel,
) -> Result<HashMap<(u32, u32), Vec<PairEntry>>, Cancelled> {
    let mut by_pair: HashMap<(u32, u32), Vec<PairEntry>> = HashMap::new();
    for t in 0..triangles.len() {
        if t.is_multiple_of(CHECK_EVERY) {
            cancel.check()?;
        }
        let c = triangles.corners(t);
        let tt = triangle_terms(positions, c, c.map(|v| &weights[v as usize]));
        let moment = tt.centroid.map(|x| x * tt.area);
        for (x, &(j, wj)) in tt.weights.iter().enumerate() {
            for &(k, wk) in &tt.weights[x + 1..] {
                by_pair
                    .entry((j, k))
                    .or_default()
                    .push((wj, wk, tt.area, moment));
            }
        }
    }
    Ok(by_pair)
}

impl Centers {
    /// The centers of the mesh with bind `positions`, `influences` and
    /// `triangles`, with kernel width `sigma` ([`SIGMA`]), however many
    /// terms that takes; `cancel` is looked at every [`CHECK_EVERY`]
    /// triangles or terms.
    pub fn compute(
        positions: &[[f32; 3]],
        influences: &Influences,
        triangles: &Triangles,
        sigma: f64,
        cancel: &Cancel,
    ) -> Result<Centers, Cancelled> {
        match Self::compute_within(positions, influences, triangles, sigma, u64::MAX, cancel) {
            Ok(c) => Ok(c),
            Err(CentersError::Cancelled(c)) => Err(c),
            Err(CentersError::TooCostly { .. }) => unreachable!("no limit"),
        }
    }

    /// [`Centers::compute`], refused before the sums if they would take
    /// more than `max_terms` terms (one per vertex weight vector, joint
    /// pair of it, and triangle weighing that pair). The distinct weight
    /// vectors are summed on rayon's threads; each sum runs in one order
    /// whatever the threads, so the centers have the same bits on any.
    pub fn compute_within(
        positions: &[[f32; 3]],
        influences: &Influences,
        triangles: &Triangles,
        sigma: f64,
        max_terms: u64,
        cancel: &Cancel,
    ) -> Result<Centers, CentersError> {
        use rayon::prelude::*;
        let n = positions.len().min(influences.vertex_count());
        let weights: Vec<Weights> = (0..n).map(|v| weights_of(influences, v)).collect();
        let entries = entries_within(&weights, triangles, max_terms, cancel)?;
        let by_pair = pair_index(positions, &weights, triangles, cancel)?;
        // Vertices with equal weights share a center.
        let mut slot_of: HashMap<Vec<(u32, u64)>, u32> = HashMap::new();
        let mut distinct: Vec<&Weights> = Vec::new();
        let slots: Vec<u32> = weights
            .iter()
            .map(|w| {
                let key: Vec<(u32, u64)> = w.iter().map(|&(j, x)| (j, x.to_bits())).collect();
                *slot_of.entry(key).or_insert_with(|| {
                    distinct.push(w);
                    (distinct.len() - 1) as u32
                })
            })
            .collect();
        let entries_of = |j: u32, k: u32| by_pair.get(&(j, k)).map_or(&[][..], Vec::as_slice);
        fn pairs_of(w: &Weights) -> impl Iterator<Item = ((u32, f64), (u32, f64))> + '_ {
            (0..w.len()).flat_map(move |x| (x + 1..w.len()).map(move |y| (w[x], w[y])))
        }
        let terms: u64 = distinct
            .iter()
            .flat_map(|w| pairs_of(w))
            .map(|((j, _), (k, _))| entries_of(j, k).len() as u64)
            .sum::<u64>()
            .saturating_add(entries);
        if terms > max_terms {
            return Err(CentersError::TooCostly {
                terms,
                limit: max_terms,
            });
        }
        let one = |w: &&Weights| -> Result<[f32; 4], Cancelled> {
            cancel.check()?;
            let (mut num, mut den) = ([0.0f64; 3], 0.0f64);
            for ((j, aj), (k, ak)) in pairs_of(w) {
                let list = entries_of(j, k);
                for (i, &(bj, bk, area, moment)) in list.iter().enumerate() {
                    if i % CHECK_EVERY == CHECK_EVERY - 1 {
                        cancel.check()?;
                    }
                    let f = pair_term(aj, ak, bj, bk, sigma);
                    den += f * area;
                    (0..3).for_each(|a| num[a] += f * moment[a]);
                }
            }
            Ok(row((den > 0.0).then(|| num.map(|x| (x / den) as f32))))
        };
        let found: Vec<[f32; 4]> = distinct
            .par_iter()
            .map(one)
            .collect::<Result<_, Cancelled>>()?;
        Ok(Centers {
            points: slots.iter().map(|&s| found[s as usize]).collect(),
        })
    }

    /// Centers as stored (one per vertex, `None` for LBS): what
    /// [`Centers::compute`] gave, read back from a store. Refuses a
    /// coordinate that is not finite.
    pub fn from_points(points: impl IntoIterator<Item = Option<[f32; 3]>>) -> Option<Centers> {
        let points: Vec<[f32; 4]> = points.into_iter().map(row).collect();
        points
            .iter()
            .all(|p| p.iter().all(|x| x.is_finite()))
            .then_some(Centers { points })
    }

    /// Vertex `v`'s center, if it has one.
    pub fn of(&self, v: usize) -> Option<[f32; 3]> {
        self.points
            .get(v)
            .filter(|p| p[3] != 0.0)
            .map(|p| [p[0], p[1], p[2]])
    }

    /// The kernels' rows, one per vertex (see the type).
    pub(crate) fn rows(&self) -> &[[f32; 4]] {
        &self.points
    }

    /// Vertices.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Vertices that have a center.
    pub fn with_center(&self) -> usize {
        self.points.iter().filter(|p| p[3] != 0.0).count()
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.points.capacity() * 16
    }
}

/// The grid step of [`Centers::compute_binned`] in each weight, `2⁻⁹`.
pub const BIN_STEP: f64 = 1.0 / 512.0;

/// The largest error of one similarity term's Gaussian factor in
/// [`Centers::compute_binned`], as a fraction of its largest value (1):
/// the exponent's argument `a_j b_k − a_k b_j` moves by at most `h` when
/// each weight moves by at most `h` within its cell (the pair's weights sum
/// to at most 1 on each side), and `exp(−d²/σ²)` changes by at most
/// `√(2/e)/σ` per unit of `d`.
pub fn bin_error_bound(sigma: f64, step: f64) -> f64 {
    (2.0 / std::f64::consts::E).sqrt() / sigma * step
}

/// One cell of a joint pair's triangles: `Σ W` (with `W = A·b_j·b_k`),
/// `Σ W·b_j`, `Σ W·b_k`, and `Σ W·c`.
#[derive(Clone, Copy, Default)]
struct Bin {
    w: f64,
    wb: [f64; 2],
    wc: [f64; 3],
}

/// Each joint pair's cells: representative weights `(b_j, b_k)` and sums.
type PairBins = HashMap<(u32, u32), Vec<([f64; 2], Bin)>>;

/// A cell's index on the grid of step `h`.
#[inline]
fn cell(x: f64, h: f64) -> u32 {
    (x / h) as u32
}

impl Centers {
    /// The centers with the sums over cells instead of triangles: per joint
    /// pair, the triangles whose weights of the pair fall in one cell of a
    /// grid of step `step` ([`BIN_STEP`]) are summed once into it, and
    /// vertices whose weights of the pair fall in one cell share that
    /// pair's sums. Only the Gaussian factor is approximated, each term's
    /// by at most [`bin_error_bound`] (≈ 0.017 at `2⁻⁹`): the areas,
    /// centroids and the weight products `a_j a_k b_j b_k` stay exact. It
    /// takes (pair, vertex cell) × (pair, triangle cell) terms, refused
    /// past `max_terms`; the cells are summed on rayon's threads, each in
    /// one order, so the centers have the same bits on any.
    pub fn compute_binned(
        positions: &[[f32; 3]],
        influences: &Influences,
        triangles: &Triangles,
        sigma: f64,
        step: f64,
        max_terms: u64,
        cancel: &Cancel,
    ) -> Result<Centers, CentersError> {
        use rayon::prelude::*;
        use std::collections::BTreeMap;
        let n = positions.len().min(influences.vertex_count());
        let weights: Vec<Weights> = (0..n).map(|v| weights_of(influences, v)).collect();
        let entries = entries_within(&weights, triangles, max_terms, cancel)?;
        // Triangle cells by pair, in key order (so sums run in one order).
        let mut tri_cells: HashMap<(u32, u32), BTreeMap<(u32, u32), Bin>> = HashMap::new();
        for t in 0..triangles.len() {
            if t.is_multiple_of(CHECK_EVERY) {
                cancel.check()?;
            }
            let c = triangles.corners(t);
            let tt = triangle_terms(positions, c, c.map(|v| &weights[v as usize]));
            for (x, &(j, bj)) in tt.weights.iter().enumerate() {
                for &(k, bk) in &tt.weights[x + 1..] {
                    let w = tt.area * bj * bk;
                    let bin = tri_cells
                        .entry((j, k))
                        .or_default()
                        .entry((cell(bj, step), cell(bk, step)))
                        .or_default();
                    bin.w += w;
                    bin.wb[0] += w * bj;
                    bin.wb[1] += w * bk;
                    (0..3).for_each(|a| bin.wc[a] += w * tt.centroid[a]);
                }
            }
        }
        // Each cell's representative weights: its triangles' mean.
        let pair_bins: PairBins = tri_cells
            .into_iter()
            .map(|(pair, cells)| {
                let bins = cells
                    .into_values()
                    .filter(|b| b.w > 0.0)
                    .map(|b| ([b.wb[0] / b.w, b.wb[1] / b.w], b))
                    .collect();
                (pair, bins)
            })
            .collect();
        // Vertex cells by pair: each vertex's pairs, and every distinct one.
        let mut keys: BTreeMap<(u32, u32, u32, u32), u32> = BTreeMap::new();
        for (v, w) in weights.iter().enumerate() {
            if v.is_multiple_of(CHECK_EVERY) {
                cancel.check()?;
            }
            for (x, &(j, aj)) in w.iter().enumerate() {
                for &(k, ak) in &w[x + 1..] {
                    keys.insert((j, k, cell(aj, step), cell(ak, step)), 0);
                }
            }
        }
        let bins_of = |j: u32, k: u32| pair_bins.get(&(j, k)).map_or(&[][..], Vec::as_slice);
        let terms: u64 = keys
            .keys()
            .map(|&(j, k, _, _)| bins_of(j, k).len() as u64)
            .sum::<u64>()
            .saturating_add(entries);
        if terms > max_terms {
            return Err(CentersError::TooCostly {
                terms,
                limit: max_terms,
            });
        }
        let key_list: Vec<(u32, u32, u32, u32)> = keys.keys().copied().collect();
        for (slot, v) in keys.values_mut().enumerate() {
            *v = slot as u32;
        }
        // One pair's sums `Σ g·W·c` and `Σ g·W` at a vertex cell's centre.
        let sums = |&(j, k, qj, qk): &(u32, u32, u32, u32)| -> Result<[f64; 4], Cancelled> {
            cancel.check()?;
            let (aj, ak) = ((qj as f64 + 0.5) * step, (qk as f64 + 0.5) * step);
            let mut out = [0.0f64; 4];
            for (i, (b, bin)) in bins_of(j, k).iter().enumerate() {
                if i % CHECK_EVERY == CHECK_EVERY - 1 {
                    cancel.check()?;
                }
                let d = aj * b[1] - ak * b[0];
                let g = (-(d * d) / (sigma * sigma)).exp();
                (0..3).for_each(|a| out[a] += g * bin.wc[a]);
                out[3] += g * bin.w;
            }
            Ok(out)
        };
        let cell_sums: Vec<[f64; 4]> = key_list
            .par_iter()
            .map(sums)
            .collect::<Result<_, Cancelled>>()?;
        cancel.check()?;
        let points = weights
            .iter()
            .map(|w| {
                let (mut num, mut den) = ([0.0f64; 3], 0.0f64);
                for (x, &(j, aj)) in w.iter().enumerate() {
                    for &(k, ak) in &w[x + 1..] {
                        let slot = keys[&(j, k, cell(aj, step), cell(ak, step))];
                        let s = &cell_sums[slot as usize];
                        let f = aj * ak;
                        (0..3).for_each(|a| num[a] += f * s[a]);
                        den += f * s[3];
                    }
                }
                row((den > 0.0).then(|| num.map(|x| (x / den) as f32)))
            })
            .collect();
        Ok(Centers { points })
    }
}

/// [`Centers::compute`] by its definition: every triangle for every
/// vertex, `O(V·T)`; the reference for tests.
pub fn centers_brute(
    positions: &[[f32; 3]],
    influences: &Influences,
    triangles: &Triangles,
    sigma: f64,
) -> Vec<Option<[f64; 3]>> {
    let n = positions.len().min(influences.vertex_count());
    let weights: Vec<Weights> = (0..n).map(|v| weights_of(influences, v)).collect();
    let terms: Vec<TriangleTerms> = (0..triangles.len())
        .map(|t| {
            let c = triangles.corners(t);
            triangle_terms(positions, c, c.map(|v| &weights[v as usize]))
        })
        .collect();
    weights
        .iter()
        .map(|w| {
            let (mut num, mut den) = ([0.0f64; 3], 0.0f64);
            for tt in &terms {
                let f = similarity(w, &tt.weights, sigma) * tt.area;
                den += f;
                (0..3).for_each(|a| num[a] += f * tt.centroid[a]);
            }
            (den > 0.0).then(|| num.map(|x| x / den))
        })
        .collect()
}

/// The rotation part of a skinning matrix (its polar factor; the
/// identity for a singular one).
fn rotation_of(m: &Mat4) -> Quat {
    let r = polar(Mat3::from_mat4(*m)).map_or(Mat3::IDENTITY, |(r, _)| r);
    Quat::from_mat3(&r).normalize()
}

/// One vertex deformed with its center of rotation: `q = normalise(Σ_j
/// w_j q_j)`, each joint's rotation aligned to the hemisphere of the
/// heaviest influence's; `t = (Σ_j w_j M_j) p − R p`, LBS applied to the
/// center; `v' = R v + t`, `n' = R n`. Without a center, LBS. `matrices`
/// are the skinning matrices LBS uses; `weights` the vertex's.
pub fn deform_vertex(
    matrices: &[Mat4],
    weights: &[(usize, f32)],
    v: Vec3,
    n: Vec3,
    center: Option<Vec3>,
) -> (Vec3, Vec3) {
    let blend: Mat4 = weights
        .iter()
        .fold(Mat4::ZERO, |m, &(j, w)| m + matrices[j] * w);
    let Some(p) = center else {
        let nm = Mat3::from_mat4(blend).inverse().transpose();
        return (blend.transform_point3(v), (nm * n).normalize_or_zero());
    };
    let heaviest = weights
        .iter()
        .copied()
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
        .map_or(0, |(j, _)| j);
    let qh = rotation_of(&matrices[heaviest]);
    let mut q = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
    for &(j, w) in weights {
        let qj = rotation_of(&matrices[j]);
        let qj = if qj.dot(qh) < 0.0 { -qj } else { qj };
        q += qj * w;
    }
    let q = q.normalize();
    let t = blend.transform_point3(p) - q * p;
    (q * v + t, q * n)
}
