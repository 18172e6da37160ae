//! Bones blending: eight vertices of one joint per step,
//! structure-of-arrays, the joint's axis, angle and matrices broadcast.
//!
//! Every function's contract is the `avx2` module's (its doc, "Safety").

use std::arch::x86_64::*;

use super::grouped::store_lanes;
use super::simd::normalize_soa;
use crate::cache::BlendJoint;
use crate::kernels::Out;
use crate::lanes::{Block, NormalBlock};

/// Eight lanes of `sin(h)` and `cos(h)` for `h ∈ [0, π/2]`: Taylor series in
/// `h²` by Horner's rule, truncation error below 6e-8 on the interval.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn sin_cos_quarter(h: __m256) -> (__m256, __m256) {
    let h2 = _mm256_mul_ps(h, h);
    let c = |x: f32| _mm256_set1_ps(x);
    let mut s = c(-1.0 / 39_916_800.0);
    s = _mm256_fmadd_ps(s, h2, c(1.0 / 362_880.0));
    s = _mm256_fmadd_ps(s, h2, c(-1.0 / 5040.0));
    s = _mm256_fmadd_ps(s, h2, c(1.0 / 120.0));
    s = _mm256_fmadd_ps(s, h2, c(-1.0 / 6.0));
    s = _mm256_fmadd_ps(s, h2, c(1.0));
    let s = _mm256_mul_ps(s, h);
    let mut k = c(1.0 / 479_001_600.0);
    k = _mm256_fmadd_ps(k, h2, c(-1.0 / 3_628_800.0));
    k = _mm256_fmadd_ps(k, h2, c(1.0 / 40_320.0));
    k = _mm256_fmadd_ps(k, h2, c(-1.0 / 720.0));
    k = _mm256_fmadd_ps(k, h2, c(1.0 / 24.0));
    k = _mm256_fmadd_ps(k, h2, c(-0.5));
    k = _mm256_fmadd_ps(k, h2, c(1.0));
    (s, k)
}

/// Broadcast constants of one group.
pub(super) struct GroupConsts {
    ax: __m256,
    ay: __m256,
    az: __m256,
    half_angle: __m256,
    px: __m256,
    py: __m256,
    pz: __m256,
    base: [__m256; 3],
    shift: [__m256; 3],
    /// Linear part of `S(p)`, column-major.
    m: [__m256; 9],
    /// Normal matrix of `S(p)`, column-major.
    n: [__m256; 9],
}

/// Rodrigues' rotation of SoA vectors with half-angle sine `s` and cosine `c`:
/// `v + 2sc (a×v) + 2s² (a(a·v) − v)`.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn rotate(
    g: &GroupConsts,
    k1: __m256,
    k2: __m256,
    v: [__m256; 3],
) -> [__m256; 3] {
    let [vx, vy, vz] = v;
    let cx = _mm256_fmsub_ps(g.ay, vz, _mm256_mul_ps(g.az, vy));
    let cy = _mm256_fmsub_ps(g.az, vx, _mm256_mul_ps(g.ax, vz));
    let cz = _mm256_fmsub_ps(g.ax, vy, _mm256_mul_ps(g.ay, vx));
    let d = _mm256_fmadd_ps(g.ax, vx, _mm256_fmadd_ps(g.ay, vy, _mm256_mul_ps(g.az, vz)));
    let ex = _mm256_fmsub_ps(g.ax, d, vx);
    let ey = _mm256_fmsub_ps(g.ay, d, vy);
    let ez = _mm256_fmsub_ps(g.az, d, vz);
    [
        _mm256_fmadd_ps(k2, ex, _mm256_fmadd_ps(k1, cx, vx)),
        _mm256_fmadd_ps(k2, ey, _mm256_fmadd_ps(k1, cy, vy)),
        _mm256_fmadd_ps(k2, ez, _mm256_fmadd_ps(k1, cz, vz)),
    ]
}

/// `m · v` for a column-major 3×3 of broadcasts and SoA `v`.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn mat3_mul(m: &[__m256; 9], v: [__m256; 3]) -> [__m256; 3] {
    let [x, y, z] = v;
    [
        _mm256_fmadd_ps(m[6], z, _mm256_fmadd_ps(m[3], y, _mm256_mul_ps(m[0], x))),
        _mm256_fmadd_ps(m[7], z, _mm256_fmadd_ps(m[4], y, _mm256_mul_ps(m[1], x))),
        _mm256_fmadd_ps(m[8], z, _mm256_fmadd_ps(m[5], y, _mm256_mul_ps(m[2], x))),
    ]
}

/// Bones blending over a run of blocks of one joint whose `S(p)^-1 S(j)` is
/// rigid (the stretch case is portable).
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). `bj` was
/// prepared for this joint (`prepare_blend`).
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn blend(
    bj: &BlendJoint,
    blocks: &[Block],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    let s = |x: f32| _mm256_set1_ps(x);
    let sp = bj.parent_skin.to_cols_array();
    let np = bj.parent_normal.to_cols_array();
    let g = GroupConsts {
        ax: s(bj.screw.axis.x),
        ay: s(bj.screw.axis.y),
        az: s(bj.screw.axis.z),
        half_angle: s(0.5 * bj.screw.angle),
        px: s(bj.screw.point.x),
        py: s(bj.screw.point.y),
        pz: s(bj.screw.point.z),
        base: [s(bj.base.x), s(bj.base.y), s(bj.base.z)],
        shift: [s(bj.shift_out.x), s(bj.shift_out.y), s(bj.shift_out.z)],
        m: [
            sp[0], sp[1], sp[2], sp[4], sp[5], sp[6], sp[8], sp[9], sp[10],
        ]
        .map(s),
        n: np.map(s),
    };
    let two = s(2.0);
    for (b, block) in blocks.iter().enumerate() {
        // SAFETY: blocks are 32-byte aligned, so the aligned loads are valid;
        // every stored index is a vertex of the mesh owned by this block only.
        unsafe {
            let t = _mm256_load_ps(block.t.as_ptr());
            let (sn, cs) = sin_cos_quarter(_mm256_mul_ps(t, g.half_angle));
            let k1 = _mm256_mul_ps(two, _mm256_mul_ps(sn, cs));
            let k2 = _mm256_mul_ps(two, _mm256_mul_ps(sn, sn));
            let v = [
                _mm256_sub_ps(_mm256_load_ps(block.x.as_ptr()), g.px),
                _mm256_sub_ps(_mm256_load_ps(block.y.as_ptr()), g.py),
                _mm256_sub_ps(_mm256_load_ps(block.z.as_ptr()), g.pz),
            ];
            let r = mat3_mul(&g.m, rotate(&g, k1, k2, v));
            let pos = [
                _mm256_add_ps(_mm256_fmadd_ps(t, g.shift[0], g.base[0]), r[0]),
                _mm256_add_ps(_mm256_fmadd_ps(t, g.shift[1], g.base[1]), r[1]),
                _mm256_add_ps(_mm256_fmadd_ps(t, g.shift[2], g.base[2]), r[2]),
            ];
            let nrm = match (out.has_normals(), normals) {
                (true, Some(nb)) => {
                    let nb = &nb[b];
                    let n = [
                        _mm256_load_ps(nb.x.as_ptr()),
                        _mm256_load_ps(nb.y.as_ptr()),
                        _mm256_load_ps(nb.z.as_ptr()),
                    ];
                    Some(normalize_soa(mat3_mul(&g.n, rotate(&g, k1, k2, n))))
                }
                _ => None,
            };
            // Real meshes store a body part's vertices together, so a block
            // usually covers eight consecutive vertices: `store_lanes` writes
            // those with shuffles and scatters the others.
            store_lanes(&block.index, pos, nrm, out);
        }
    }
}
