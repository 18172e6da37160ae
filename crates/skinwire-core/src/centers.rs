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

/// A triangle that weighs a joint pair `(j, k)`: its index, and its
/// weights of `j` and `k`.
type PairEntry = (u32, f64, f64);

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
#[derive(Debug, Clone, PartialEq)]
pub struct Centers {
    centers: Vec<Option<[f32; 3]>>,
}

impl Centers {
    /// The centers of the mesh with bind `positions`, `influences` and
    /// `triangles`, with kernel width `sigma` ([`SIGMA`]); `cancel` is
    /// looked at every [`CHECK_EVERY`] triangles or terms.
    pub fn compute(
        positions: &[[f32; 3]],
        influences: &Influences,
        triangles: &Triangles,
        sigma: f64,
        cancel: &Cancel,
    ) -> Result<Centers, Cancelled> {
        let n = positions.len().min(influences.vertex_count());
        let weights: Vec<Weights> = (0..n).map(|v| weights_of(influences, v)).collect();
        // The triangles by joint pair, each entry with that pair's weights.
        let mut by_pair: HashMap<(u32, u32), Vec<PairEntry>> = HashMap::new();
        let mut terms = Vec::with_capacity(triangles.len());
        for t in 0..triangles.len() {
            if t.is_multiple_of(CHECK_EVERY) {
                cancel.check()?;
            }
            let c = triangles.corners(t);
            let tt = triangle_terms(positions, c, c.map(|v| &weights[v as usize]));
            for (x, &(j, wj)) in tt.weights.iter().enumerate() {
                for &(k, wk) in &tt.weights[x + 1..] {
                    by_pair.entry((j, k)).or_default().push((t as u32, wj, wk));
                }
            }
            terms.push(tt);
        }
        // Vertices with equal weights share a center.
        let mut found: HashMap<Vec<(u32, u64)>, Option<[f32; 3]>> = HashMap::new();
        let mut centers = Vec::with_capacity(n);
        let mut work = 0usize;
        for w in &weights {
            let key: Vec<(u32, u64)> = w.iter().map(|&(j, x)| (j, x.to_bits())).collect();
            if let Some(c) = found.get(&key) {
                centers.push(*c);
                continue;
            }
            let (mut num, mut den) = ([0.0f64; 3], 0.0f64);
            for (x, &(j, aj)) in w.iter().enumerate() {
                for &(k, ak) in &w[x + 1..] {
                    for &(t, bj, bk) in by_pair.get(&(j, k)).map_or(&[][..], Vec::as_slice) {
                        work += 1;
                        if work.is_multiple_of(CHECK_EVERY) {
                            cancel.check()?;
                        }
                        let tt = &terms[t as usize];
                        let f = pair_term(aj, ak, bj, bk, sigma) * tt.area;
                        den += f;
                        (0..3).for_each(|a| num[a] += f * tt.centroid[a]);
                    }
                }
            }
            let c = (den > 0.0).then(|| num.map(|x| (x / den) as f32));
            found.insert(key, c);
            centers.push(c);
        }
        Ok(Centers { centers })
    }

    /// Vertex `v`'s center, if it has one.
    pub fn of(&self, v: usize) -> Option<[f32; 3]> {
        self.centers.get(v).copied().flatten()
    }

    /// Vertices.
    pub fn len(&self) -> usize {
        self.centers.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.centers.is_empty()
    }

    /// Vertices that have a center.
    pub fn with_center(&self) -> usize {
        self.centers.iter().filter(|c| c.is_some()).count()
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.centers.capacity() * std::mem::size_of::<Option<[f32; 3]>>()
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
