//! AVX2 + FMA kernels.
//!
//! - **LBS and rigid** work one vertex at a time on whole matrices: a
//!   skinning matrix is 16 floats, two 256-bit registers holding columns
//!   `[c0|c1]` and `[c2|c3]`, so blending an influence is two FMAs and
//!   applying the blend to `(x, y, z, 1)` is one multiply and one FMA on
//!   `[x…|y…]` and `[z…|1…]`, then one 128-bit add of the halves.
//! - **DQS** blends a vertex's dual quaternions (8 floats: one register)
//!   with the sign of the real-part dot product against the first influence,
//!   then normalises and transforms.
//! - **Bones blending** runs eight vertices of one joint per step,
//!   structure-of-arrays, with the joint's axis, angle and matrices
//!   broadcast once per group; `sin`/`cos` of the half angle `t·φ/2 ∈ [0, π/2]`
//!   are Taylor polynomials to degree 11 and 12, accurate to 6e-8 on that
//!   interval with no range reduction.
//!
//! Every kernel computes each vertex with the same instructions wherever it
//! falls in a range, so any split across threads gives the same bits.

#![allow(clippy::missing_safety_doc)]

use std::arch::x86_64::*;

use glam::Mat4;

use super::{Out, Rows};
use crate::skin::bones_blending::{Block, LANES, NormalBlock};
use crate::skin::cache::{BlendJoint, JointCache};

/// The sign bit of an f32 lane.
const SIGN: f32 = -0.0;

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn cross(a: __m128, b: __m128) -> __m128 {
    // (a × b) = (a · b.yzx − a.yzx · b).yzx; lane 3 stays a.w·b.w − a.w·b.w = 0.
    let a_yzx = _mm_shuffle_ps::<0b11_00_10_01>(a, a);
    let b_yzx = _mm_shuffle_ps::<0b11_00_10_01>(b, b);
    let c = _mm_fmsub_ps(a, b_yzx, _mm_mul_ps(a_yzx, b));
    _mm_shuffle_ps::<0b11_00_10_01>(c, c)
}

/// Loads `[x, y, z, 0]` without reading past the 12-byte record.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn load3(p: *const [f32; 3]) -> __m128 {
    let f = p as *const f32;
    // SAFETY: `p` points to a valid [f32; 3] (caller's contract).
    unsafe {
        let xy = _mm_castpd_ps(_mm_load_sd(f as *const f64));
        let z = _mm_load_ss(f.add(2));
        _mm_movelh_ps(xy, z)
    }
}

/// Stores lanes 0..3 of `v` at `p`. When `spill` is true the fourth lane is
/// written too, into the next record, which the caller overwrites later.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn store3(p: *mut [f32; 3], v: __m128, spill: bool) {
    let f = p as *mut f32;
    // SAFETY: `p` (and with `spill`, the 4 bytes after it) are writable and
    // owned by this task (caller's contract).
    unsafe {
        if spill {
            _mm_storeu_ps(f, v);
        } else {
            _mm_store_sd(f as *mut f64, _mm_castps_pd(v));
            _mm_store_ss(f.add(2), _mm_movehl_ps(v, v));
        }
    }
}

/// `v / |v|`, or zero for a zero vector (lane 3 of `v` must be 0).
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn normalize3(v: __m128) -> __m128 {
    let l2 = _mm_dp_ps::<0x7F>(v, v);
    let nz = _mm_cmpgt_ps(l2, _mm_setzero_ps());
    _mm_and_ps(_mm_div_ps(v, _mm_sqrt_ps(l2)), nz)
}

/// Blended columns `[c0|c1]`, `[c2|c3]` applied to vertex `v` and its normal.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn apply_columns(a01: __m256, a23: __m256, rows: &Rows, v: usize, end: usize, out: &Out) {
    // SAFETY: `v < end <= vertex count`; the output records from `v` to
    // `end` belong to this task.
    unsafe {
        let pp = rows.positions.as_ptr().add(v) as *const f32;
        let xy =
            _mm256_blend_ps::<0xF0>(_mm256_broadcast_ss(&*pp), _mm256_broadcast_ss(&*pp.add(1)));
        let z1 = _mm256_blend_ps::<0xF0>(_mm256_broadcast_ss(&*pp.add(2)), _mm256_set1_ps(1.0));
        let r = _mm256_fmadd_ps(a23, z1, _mm256_mul_ps(a01, xy));
        let pos = _mm_add_ps(_mm256_castps256_ps128(r), _mm256_extractf128_ps::<1>(r));
        let spill = v + 1 < end;
        store3(out.pos_ptr().add(v), pos, spill);
        if let Some(ns) = rows.normals {
            let c0 = _mm256_castps256_ps128(a01);
            let c1 = _mm256_extractf128_ps::<1>(a01);
            let c2 = _mm256_castps256_ps128(a23);
            let x = cross(c1, c2);
            let y = cross(c2, c0);
            let z = cross(c0, c1);
            let det = _mm_dp_ps::<0x7F>(c0, x);
            let np = ns.as_ptr().add(v) as *const f32;
            let n = _mm_fmadd_ps(
                x,
                _mm_broadcast_ss(&*np),
                _mm_fmadd_ps(
                    y,
                    _mm_broadcast_ss(&*np.add(1)),
                    _mm_mul_ps(z, _mm_broadcast_ss(&*np.add(2))),
                ),
            );
            let n = _mm_xor_ps(n, _mm_and_ps(det, _mm_set1_ps(SIGN)));
            store3(out.nrm_ptr().add(v), normalize3(n), spill);
        }
    }
}

/// LBS over `start..end`, specialised on the row width.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn lbs(skin: &[Mat4], rows: &Rows, start: usize, end: usize, out: &Out) {
    // SAFETY: forwarded contract.
    unsafe {
        match rows.stride {
            1 => lbs_k::<1>(skin, rows, start, end, out),
            2 => lbs_k::<2>(skin, rows, start, end, out),
            3 => lbs_k::<3>(skin, rows, start, end, out),
            _ => lbs_k::<4>(skin, rows, start, end, out),
        }
    }
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn lbs_k<const K: usize>(skin: &[Mat4], rows: &Rows, start: usize, end: usize, out: &Out) {
    assert!(rows.stride == K && end <= rows.positions.len() && rows.joints.len() >= end * K);
    let mats = skin.as_ptr() as *const f32;
    let jrow = rows.joints.as_ptr();
    let wrow = rows.weights.as_ptr();
    for v in start..end {
        // SAFETY: rows have `K` entries per vertex and `v < end`; every joint
        // index was checked against the skeleton when the influences were
        // built, and `skin` has one matrix per joint.
        unsafe {
            let mut a01 = _mm256_setzero_ps();
            let mut a23 = _mm256_setzero_ps();
            for k in 0..K {
                let j = *jrow.add(v * K + k) as usize;
                debug_assert!(j < skin.len());
                let w = _mm256_broadcast_ss(&*wrow.add(v * K + k));
                let m = mats.add(j * 16);
                a01 = _mm256_fmadd_ps(w, _mm256_loadu_ps(m), a01);
                a23 = _mm256_fmadd_ps(w, _mm256_loadu_ps(m.add(8)), a23);
            }
            apply_columns(a01, a23, rows, v, end, out);
        }
    }
}

/// Rigid skinning over `start..end`.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn rigid(cache: &JointCache, rows: &Rows, start: usize, end: usize, out: &Out) {
    assert!(end <= rows.positions.len() && end <= rows.dominant.len());
    let mats = cache.skin.as_ptr() as *const f32;
    let nmats = cache.normal.as_ptr() as *const f32;
    for v in start..end {
        // SAFETY: as in `lbs_k`; `normal` is sized like `skin`.
        unsafe {
            let j = *rows.dominant.as_ptr().add(v) as usize;
            debug_assert!(j < cache.skin.len());
            let m = mats.add(j * 16);
            let pp = rows.positions.as_ptr().add(v) as *const f32;
            let c0 = _mm_loadu_ps(m);
            let c1 = _mm_loadu_ps(m.add(4));
            let c2 = _mm_loadu_ps(m.add(8));
            let c3 = _mm_loadu_ps(m.add(12));
            let pos = _mm_fmadd_ps(
                c0,
                _mm_broadcast_ss(&*pp),
                _mm_fmadd_ps(
                    c1,
                    _mm_broadcast_ss(&*pp.add(1)),
                    _mm_fmadd_ps(c2, _mm_broadcast_ss(&*pp.add(2)), c3),
                ),
            );
            let spill = v + 1 < end;
            store3(out.pos_ptr().add(v), pos, spill);
            if let Some(ns) = rows.normals {
                // Mat3A: three 16-byte columns, lane 3 zero.
                let nm = nmats.add(j * 12);
                let np = ns.as_ptr().add(v) as *const f32;
                let n = _mm_fmadd_ps(
                    _mm_loadu_ps(nm),
                    _mm_broadcast_ss(&*np),
                    _mm_fmadd_ps(
                        _mm_loadu_ps(nm.add(4)),
                        _mm_broadcast_ss(&*np.add(1)),
                        _mm_mul_ps(_mm_loadu_ps(nm.add(8)), _mm_broadcast_ss(&*np.add(2))),
                    ),
                );
                store3(out.nrm_ptr().add(v), normalize3(n), spill);
            }
        }
    }
}

/// DQS over `start..end`. Rigs with stretch (non-rigid skinning matrices)
/// take the portable two-phase path.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn dqs(cache: &JointCache, rows: &Rows, start: usize, end: usize, out: &Out) {
    if cache.any_stretch {
        super::portable::dqs(cache, rows, start, end, out);
        return;
    }
    // SAFETY: forwarded contract.
    unsafe {
        match rows.stride {
            1 => dqs_k::<1>(cache, rows, start, end, out),
            2 => dqs_k::<2>(cache, rows, start, end, out),
            3 => dqs_k::<3>(cache, rows, start, end, out),
            _ => dqs_k::<4>(cache, rows, start, end, out),
        }
    }
}

#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn dqs_k<const K: usize>(
    cache: &JointCache,
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    assert!(rows.stride == K && end <= rows.positions.len() && rows.joints.len() >= end * K);
    let dqs = cache.dq.as_ptr() as *const f32;
    let jrow = rows.joints.as_ptr();
    let wrow = rows.weights.as_ptr();
    let sign = _mm_set1_ps(SIGN);
    let two = _mm_set1_ps(2.0);
    for v in start..end {
        // SAFETY: as in `lbs_k`; `dq` has one 32-byte entry per joint.
        unsafe {
            let j0 = *jrow.add(v * K) as usize;
            debug_assert!(j0 < cache.dq.len());
            let q0 = _mm256_loadu_ps(dqs.add(j0 * 8));
            let r0 = _mm256_castps256_ps128(q0);
            let mut acc = _mm256_mul_ps(_mm256_broadcast_ss(&*wrow.add(v * K)), q0);
            for k in 1..K {
                let j = *jrow.add(v * K + k) as usize;
                debug_assert!(j < cache.dq.len());
                let q = _mm256_loadu_ps(dqs.add(j * 8));
                let d = _mm_dp_ps::<0xFF>(r0, _mm256_castps256_ps128(q));
                let w = _mm_xor_ps(_mm_broadcast_ss(&*wrow.add(v * K + k)), _mm_and_ps(d, sign));
                acc = _mm256_fmadd_ps(_mm256_broadcastss_ps(w), q, acc);
            }
            let r = _mm256_castps256_ps128(acc);
            let d = _mm256_extractf128_ps::<1>(acc);
            let inv = _mm_div_ps(_mm_set1_ps(1.0), _mm_sqrt_ps(_mm_dp_ps::<0xFF>(r, r)));
            let r = _mm_mul_ps(r, inv);
            let d = _mm_mul_ps(d, inv);
            let rw = _mm_shuffle_ps::<0xFF>(r, r);
            let dw = _mm_shuffle_ps::<0xFF>(d, d);
            // Vector parts with lane 3 cleared, so crosses and sums stay 3-D.
            let mask = _mm_castsi128_ps(_mm_set_epi32(0, -1, -1, -1));
            let rv = _mm_and_ps(r, mask);
            let dv = _mm_and_ps(d, mask);
            // t = 2 (w·d − d_w·r + r × d)
            let t = _mm_mul_ps(
                two,
                _mm_add_ps(_mm_fmsub_ps(rw, dv, _mm_mul_ps(dw, rv)), cross(rv, dv)),
            );
            let p = load3(rows.positions.as_ptr().add(v));
            // p' = p + 2 r × (r × p + w p) + t
            let inner = _mm_fmadd_ps(rw, p, cross(rv, p));
            let pos = _mm_add_ps(_mm_fmadd_ps(two, cross(rv, inner), p), t);
            let spill = v + 1 < end;
            store3(out.pos_ptr().add(v), pos, spill);
            if let Some(ns) = rows.normals {
                let n = load3(ns.as_ptr().add(v));
                let inner = _mm_fmadd_ps(rw, n, cross(rv, n));
                let n = _mm_fmadd_ps(two, cross(rv, inner), n);
                store3(out.nrm_ptr().add(v), normalize3(n), spill);
            }
        }
    }
}

/// Eight lanes of `sin(h)` and `cos(h)` for `h ∈ [0, π/2]`: Taylor series in
/// `h²` by Horner's rule, truncation error below 6e-8 on the interval.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn sin_cos_quarter(h: __m256) -> (__m256, __m256) {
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
struct GroupConsts {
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
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn rotate(g: &GroupConsts, k1: __m256, k2: __m256, v: [__m256; 3]) -> [__m256; 3] {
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
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn mat3_mul(m: &[__m256; 9], v: [__m256; 3]) -> [__m256; 3] {
    let [x, y, z] = v;
    [
        _mm256_fmadd_ps(m[6], z, _mm256_fmadd_ps(m[3], y, _mm256_mul_ps(m[0], x))),
        _mm256_fmadd_ps(m[7], z, _mm256_fmadd_ps(m[4], y, _mm256_mul_ps(m[1], x))),
        _mm256_fmadd_ps(m[8], z, _mm256_fmadd_ps(m[5], y, _mm256_mul_ps(m[2], x))),
    ]
}

/// Bones blending over a run of blocks of one joint whose `S(p)^-1 S(j)` is
/// rigid (the stretch case is portable).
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
            let mut px = [0f32; LANES];
            let mut py = [0f32; LANES];
            let mut pz = [0f32; LANES];
            _mm256_storeu_ps(
                px.as_mut_ptr(),
                _mm256_add_ps(_mm256_fmadd_ps(t, g.shift[0], g.base[0]), r[0]),
            );
            _mm256_storeu_ps(
                py.as_mut_ptr(),
                _mm256_add_ps(_mm256_fmadd_ps(t, g.shift[1], g.base[1]), r[1]),
            );
            _mm256_storeu_ps(
                pz.as_mut_ptr(),
                _mm256_add_ps(_mm256_fmadd_ps(t, g.shift[2], g.base[2]), r[2]),
            );
            let mut nx = [0f32; LANES];
            let mut ny = [0f32; LANES];
            let mut nz = [0f32; LANES];
            let with_normals = out.has_normals() && normals.is_some();
            if let (true, Some(nb)) = (with_normals, normals) {
                let nb = &nb[b];
                let n = [
                    _mm256_load_ps(nb.x.as_ptr()),
                    _mm256_load_ps(nb.y.as_ptr()),
                    _mm256_load_ps(nb.z.as_ptr()),
                ];
                let n = mat3_mul(&g.n, rotate(&g, k1, k2, n));
                let l2 = _mm256_fmadd_ps(
                    n[0],
                    n[0],
                    _mm256_fmadd_ps(n[1], n[1], _mm256_mul_ps(n[2], n[2])),
                );
                let nzm = _mm256_cmp_ps::<_CMP_GT_OQ>(l2, _mm256_setzero_ps());
                let len = _mm256_sqrt_ps(l2);
                _mm256_storeu_ps(
                    nx.as_mut_ptr(),
                    _mm256_and_ps(_mm256_div_ps(n[0], len), nzm),
                );
                _mm256_storeu_ps(
                    ny.as_mut_ptr(),
                    _mm256_and_ps(_mm256_div_ps(n[1], len), nzm),
                );
                _mm256_storeu_ps(
                    nz.as_mut_ptr(),
                    _mm256_and_ps(_mm256_div_ps(n[2], len), nzm),
                );
            }
            for lane in 0..LANES {
                let v = block.index[lane];
                if v == u32::MAX {
                    continue;
                }
                let v = v as usize;
                assert!(v < out.len, "vertex {v} out of range");
                *out.pos_ptr().add(v) = [px[lane], py[lane], pz[lane]];
                if with_normals {
                    *out.nrm_ptr().add(v) = [nx[lane], ny[lane], nz[lane]];
                }
            }
        }
    }
}
