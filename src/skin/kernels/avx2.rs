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
//!
//! ## Safety
//! Every function here is `unsafe` for these contracts, which its
//! `# Safety` section names (and adds to):
//! - **CPU:** the CPU runs AVX2 and FMA. Callers get the kernels from
//!   `KernelSet::of`, which hands out this set only then.
//! - **Range:** `start..end` are vertices of `rows` (its arrays hold at
//!   least `end` of them, their joints below the cache's joint count, as
//!   `Influences` guarantees) and of `out`, and no other thread writes
//!   `out`'s records `start..end` while the kernel runs (`deform_into`
//!   gives each task its own range).
//! - **Block:** every lane index of the blocks is `u32::MAX` (padding, never
//!   written) or a vertex of `out`, and no other thread writes those
//!   vertices while the kernel runs (a vertex is in one block of one task).

use std::arch::x86_64::*;

use crate::skin::cache::LineMat4;

use super::{Out, Rows};
use crate::skin::cache::{BlendJoint, JointCache};
use crate::skin::lanes::{Block, LANES, NormalBlock};
use crate::skin::lbs_groups::Lanes;

/// The sign bit of an f32 lane.
const SIGN: f32 = -0.0;

/// Stores lanes 0..3 of `v` at `p`. When `spill` is true the fourth lane is
/// written too, into the next record, which the caller overwrites later.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `p` is valid for writing 12 bytes, and with
/// `spill` the 4 after them.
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

/// Blended columns `[c0|c1]`, `[c2|c3]` applied to vertex `v`'s position.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety"). `v < end`.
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
        store3(out.pos_ptr().add(v), pos, v + 1 < end);
    }
}

/// LBS over `start..end` with rows of `K` influences: positions one
/// vertex at a time on whole matrices, normals in batches
/// ([`lbs_normals_k`]).
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety").
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn lbs_k<const K: usize>(
    skin: &[LineMat4],
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    assert!(rows.stride == K && end <= rows.positions.len() && rows.joints.len() >= end * K);
    if rows.normals.is_some() {
        // SAFETY: forwarded contract.
        unsafe { lbs_normals_k::<K>(skin, rows, start, end, out) };
        return;
    }
    let mats = skin.as_ptr() as *const f32;
    let jrow = rows.joints.as_ptr();
    let wrow = rows.weights.as_ptr();
    for v in start..end {
        // SAFETY: rows have `K` entries per vertex and `v < end`; every joint
        // index was checked against the skeleton when the influences were
        // built, and `skin` has one matrix per joint.
        unsafe {
            if (v - start).is_multiple_of(16) {
                prefetch_rows::<K>(rows, v + PREFETCH_AHEAD);
            }
            let (a01, a23) = blend_k::<K>(mats, jrow, wrow, v, skin.len());
            apply_columns(a01, a23, rows, v, end, out);
        }
    }
}

/// How many vertices ahead the per-vertex kernels prefetch their inputs.
pub(crate) const PREFETCH_AHEAD: usize = 256;

/// Prefetches `lines` cache lines from `p`. A prefetch never faults, so
/// `p` may point past the end of its array.
#[inline(always)]
fn prefetch_lines<T>(p: *const T, lines: usize) {
    let p = p as *const i8;
    for l in 0..lines {
        // SAFETY: a prefetch is a hint; it never faults, wherever it points.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(64 * l)) };
    }
}

/// Prefetches the influence rows and bind position (and normal) of the 16
/// vertices from `v`: the per-vertex kernels stream three to five arrays,
/// and without this the four-influence rows stall on memory at 1M vertices
/// (0.38 of memcpy against 0.56 with it; docs/benchmarks.md).
#[inline(always)]
pub(crate) fn prefetch_rows<const K: usize>(rows: &Rows, v: usize) {
    prefetch_lines(rows.weights.as_ptr().wrapping_add(v * K), K);
    prefetch_lines(rows.joints.as_ptr().wrapping_add(v * K), K.div_ceil(2));
    prefetch_lines(rows.positions.as_ptr().wrapping_add(v), 3);
    if let Some(ns) = rows.normals {
        prefetch_lines(ns.as_ptr().wrapping_add(v), 3);
    }
}

/// The blended matrix of vertex `v` as columns `[c0|c1]`, `[c2|c3]`.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `jrow` and `wrow` point at vertex `v`'s `K`
/// joints and weights, each joint below `joints`, and `mats` at `joints`
/// skinning matrices of 16 floats.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn blend_k<const K: usize>(
    mats: *const f32,
    jrow: *const u16,
    wrow: *const f32,
    v: usize,
    joints: usize,
) -> (__m256, __m256) {
    // SAFETY: the caller's: `K` rows per vertex, joint indices below
    // `joints`, one 16-float matrix per joint at `mats`.
    unsafe {
        let mut a01 = _mm256_setzero_ps();
        let mut a23 = _mm256_setzero_ps();
        for k in 0..K {
            let j = *jrow.add(v * K + k) as usize;
            debug_assert!(j < joints);
            let w = _mm256_broadcast_ss(&*wrow.add(v * K + k));
            let m = mats.add(j * 16);
            a01 = _mm256_fmadd_ps(w, _mm256_loadu_ps(m), a01);
            a23 = _mm256_fmadd_ps(w, _mm256_loadu_ps(m.add(8)), a23);
        }
        (a01, a23)
    }
}

/// LBS with normals, eight vertices at a time: positions per vertex as in
/// [`lbs_k`], and the normals structure-of-arrays. Vertices `i` and `i + 4`
/// of a batch share a register: their blended columns are paired by
/// 128-bit lane swaps, and one 4×4 in-lane transpose per column brings
/// them into lanes (a round trip through a stack buffer stalled on its
/// reloads; twelve gathers per batch were slower still). The bind normals
/// come in and go out as three 256-bit moves ([`load_soa8`],
/// [`store_soa8`]); the cofactors, the determinant's sign and the
/// normalisation are 8-wide arithmetic. Each lane does the same operations
/// as every other, so a vertex's bits do not depend on where a task starts.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety").
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn lbs_normals_k<const K: usize>(
    skin: &[LineMat4],
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    let Some(ns) = rows.normals else { return };
    assert!(ns.len() >= end);
    let mats = skin.as_ptr() as *const f32;
    let jrow = rows.joints.as_ptr();
    let wrow = rows.weights.as_ptr();
    // Lanes past the end of a partial batch repeat the last vertex's
    // (finite) columns with a zero normal; they are computed and dropped.
    let mut scratch = Rows8([[0.0; 8]; 8]);
    let mut v = start;
    while v < end {
        let count = (end - v).min(LANES);
        // SAFETY: every vertex read is `min(v + i, end - 1) < end`; rows,
        // joints and matrices as in `lbs_k`; `scratch` is this call's own;
        // the output records `v..v + count` belong to this task.
        unsafe {
            if (v - start).is_multiple_of(16) {
                prefetch_rows::<K>(rows, v + PREFETCH_AHEAD);
            }
            let last = end - 1;
            let mut lo = [(_mm256_setzero_ps(), _mm256_setzero_ps()); 4];
            let mut q = [[_mm256_setzero_ps(); 3]; 4];
            for i in 0..LANES {
                let u = (v + i).min(last);
                let (a01, a23) = blend_k::<K>(mats, jrow, wrow, u, skin.len());
                if v + i <= last {
                    apply_columns(a01, a23, rows, u, end, out);
                }
                if i < 4 {
                    lo[i] = (a01, a23);
                } else {
                    let (b01, b23) = lo[i - 4];
                    q[i - 4] = [
                        _mm256_permute2f128_ps::<0x20>(b01, a01),
                        _mm256_permute2f128_ps::<0x31>(b01, a01),
                        _mm256_permute2f128_ps::<0x20>(b23, a23),
                    ];
                }
            }
            let lanes = |c: usize| {
                let t0 = _mm256_unpacklo_ps(q[0][c], q[1][c]);
                let t1 = _mm256_unpackhi_ps(q[0][c], q[1][c]);
                let t2 = _mm256_unpacklo_ps(q[2][c], q[3][c]);
                let t3 = _mm256_unpackhi_ps(q[2][c], q[3][c]);
                [
                    _mm256_shuffle_ps::<0x44>(t0, t2),
                    _mm256_shuffle_ps::<0xEE>(t0, t2),
                    _mm256_shuffle_ps::<0x44>(t1, t3),
                ]
            };
            let [c0x, c0y, c0z] = lanes(0);
            let [c1x, c1y, c1z] = lanes(1);
            let [c2x, c2y, c2z] = lanes(2);
            let [nx, ny, nz] = load_batch(ns, v, count, &mut scratch);
            let crs = |ay, az, by, bz| _mm256_fmsub_ps(ay, bz, _mm256_mul_ps(az, by));
            // The cofactor matrix [c1 × c2 | c2 × c0 | c0 × c1] times n,
            // regrouped as c2 × (n.y c0 − n.x c1) + n.z (c0 × c1): 24
            // operations where the three columns and their combination
            // took 33. The determinant c2 · (c0 × c1) reuses the last cross.
            let (zx, zy, zz) = (
                crs(c0y, c0z, c1y, c1z),
                crs(c0z, c0x, c1z, c1x),
                crs(c0x, c0y, c1x, c1y),
            );
            let det = _mm256_fmadd_ps(c2x, zx, _mm256_fmadd_ps(c2y, zy, _mm256_mul_ps(c2z, zz)));
            let flip = _mm256_and_ps(det, _mm256_set1_ps(SIGN));
            let (ux, uy, uz) = (
                _mm256_fmsub_ps(ny, c0x, _mm256_mul_ps(nx, c1x)),
                _mm256_fmsub_ps(ny, c0y, _mm256_mul_ps(nx, c1y)),
                _mm256_fmsub_ps(ny, c0z, _mm256_mul_ps(nx, c1z)),
            );
            let n = normalize_soa_signed(
                [
                    _mm256_fmadd_ps(nz, zx, crs(c2y, c2z, uy, uz)),
                    _mm256_fmadd_ps(nz, zy, crs(c2z, c2x, uz, ux)),
                    _mm256_fmadd_ps(nz, zz, crs(c2x, c2y, ux, uy)),
                ],
                flip,
            );
            store_batch(out.nrm_ptr(), v, count, n, &mut scratch);
        }
        v += LANES;
    }
}

/// Records `v..v + count` of `src` as lanes (zero past `count`): a full
/// batch with three 256-bit loads, a partial one through `scratch` rows
/// 0–2. The lanes are the same either way.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `v + count <= src.len()` and `count <= 8`.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn load_batch(src: &[[f32; 3]], v: usize, count: usize, scratch: &mut Rows8) -> [__m256; 3] {
    if count == LANES {
        assert!(v + LANES <= src.len());
        // SAFETY: eight records from `v` are in `src` (asserted).
        return unsafe { load_soa8(src.as_ptr().add(v)) };
    }
    for i in 0..LANES {
        let n = if i < count { src[v + i] } else { [0.0; 3] };
        (scratch.0[0][i], scratch.0[1][i], scratch.0[2][i]) = (n[0], n[1], n[2]);
    }
    // SAFETY: aligned loads of the 32-byte aligned scratch rows.
    std::array::from_fn(|c| unsafe { _mm256_load_ps(scratch.0[c].as_ptr()) })
}

/// Writes lanes `0..count` of `n` to records `v..` at `dst`: a full batch
/// with three 256-bit stores, a partial one through `scratch`.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `dst` is valid for writing records `v..v +
/// count`, which no other thread writes, and `count <= 8`.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn store_batch(
    dst: *mut [f32; 3],
    v: usize,
    count: usize,
    n: [__m256; 3],
    scratch: &mut Rows8,
) {
    // SAFETY: the caller's contract; scratch rows are aligned.
    unsafe {
        if count == LANES {
            store_soa8(dst.add(v), n);
            return;
        }
        for (c, &nc) in n.iter().enumerate() {
            _mm256_store_ps(scratch.0[c].as_mut_ptr(), nc);
        }
        for i in 0..count {
            *dst.add(v + i) = [scratch.0[0][i], scratch.0[1][i], scratch.0[2][i]];
        }
    }
}

/// Rigid skinning over `start..end`; with normals, [`rigid_normals`].
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety").
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn rigid(cache: &JointCache, rows: &Rows, start: usize, end: usize, out: &Out) {
    if rows.normals.is_some() {
        // SAFETY: forwarded contract.
        unsafe { rigid_normals(cache, rows, rows.dominant, start, end, out) };
        return;
    }
    assert!(end <= rows.positions.len() && end <= rows.dominant.len());
    for v in start..end {
        // SAFETY: as in `lbs_k`: `v < end`, joint indices validated.
        unsafe {
            let j = *rows.dominant.as_ptr().add(v) as usize;
            debug_assert!(j < cache.skin.len());
            let pos = rigid_position(cache, rows, j, v);
            store3(out.pos_ptr().add(v), pos, v + 1 < end);
        }
    }
}

/// Rigid skinning with normals, and LBS with one influence (the same
/// motion: a lone weight is exactly 1, and a normal's direction does not
/// depend on the scale of its matrix), one vertex at a time: the position,
/// and the normal `N(j)·n` from the joint's normal matrix
/// (`JointCache::prepare_normals`, once per frame) instead of the blended
/// matrix's cofactors, renormalised. With the prefetch this ran at 0.47–0.76
/// of memcpy at 1M against 0.31–0.36 for the same work in batches of eight
/// lanes and 0.18–0.27 through the cofactors (docs/benchmarks.md).
///
/// `joint_of` holds one joint per vertex: the dominant joints for rigid,
/// the influence row for LBS with one influence.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety"). `joint_of`
/// has an entry, below the cache's joint count, for each vertex of the range.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn rigid_normals(
    cache: &JointCache,
    rows: &Rows,
    joint_of: &[u16],
    start: usize,
    end: usize,
    out: &Out,
) {
    let Some(ns) = rows.normals else { return };
    assert!(end <= rows.positions.len() && end <= joint_of.len() && end <= ns.len());
    assert!(out.has_normals() && cache.normal.len() == cache.skin.len());
    let nmats = cache.normal.as_ptr() as *const f32;
    for v in start..end {
        // SAFETY: `v < end`, inside every array (asserted); joint indices
        // were validated against the skeleton, and `skin` and `normal` hold
        // one matrix per joint (Mat4 and Mat3A: 16 and 12 floats); the
        // output records from `v` to `end` belong to this task.
        unsafe {
            if (v - start).is_multiple_of(16) {
                let ahead = v + PREFETCH_AHEAD;
                prefetch_lines(joint_of.as_ptr().wrapping_add(ahead), 1);
                prefetch_lines(rows.positions.as_ptr().wrapping_add(ahead), 3);
                prefetch_lines(ns.as_ptr().wrapping_add(ahead), 3);
            }
            let j = *joint_of.as_ptr().add(v) as usize;
            debug_assert!(j < cache.skin.len());
            let pos = rigid_position(cache, rows, j, v);
            let spill = v + 1 < end;
            store3(out.pos_ptr().add(v), pos, spill);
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

/// `v / |v|`, or zero for a zero vector (lane 3 of `v` must be 0).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn normalize3(v: __m128) -> __m128 {
    let l2 = _mm_dp_ps::<0x7F>(v, v);
    let nz = _mm_cmpgt_ps(l2, _mm_setzero_ps());
    _mm_and_ps(_mm_div_ps(v, _mm_sqrt_ps(l2)), nz)
}

/// `S(j)·p` for vertex `v`'s bind position (lane 3 is 1).
///
/// # Safety
/// `j` is a joint of the cache and `v` a vertex of `rows`.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `j` is a joint of `cache` and `v` a vertex of
/// `rows`.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn rigid_position(cache: &JointCache, rows: &Rows, j: usize, v: usize) -> __m128 {
    // SAFETY: the caller's contract; a matrix is 16 floats.
    unsafe {
        let m = (cache.skin.as_ptr() as *const f32).add(j * 16);
        let pp = rows.positions.as_ptr().add(v) as *const f32;
        _mm_fmadd_ps(
            _mm_loadu_ps(m),
            _mm_broadcast_ss(&*pp),
            _mm_fmadd_ps(
                _mm_loadu_ps(m.add(4)),
                _mm_broadcast_ss(&*pp.add(1)),
                _mm_fmadd_ps(
                    _mm_loadu_ps(m.add(8)),
                    _mm_broadcast_ss(&*pp.add(2)),
                    _mm_loadu_ps(m.add(12)),
                ),
            ),
        )
    }
}

/// DQS over `start..end` with rows of `K` influences. Rigs with stretch
/// (non-rigid skinning matrices) take the portable two-phase path; a frame
/// whose dual quaternions need no sign test (`JointCache::dq_sign_free`)
/// skips it.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety").
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn dqs_k_for<const K: usize>(
    cache: &JointCache,
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    if cache.any_stretch {
        // SAFETY: forwarded range contract.
        unsafe { super::portable::dqs(cache, rows, start, end, out) };
        return;
    }
    // SAFETY: forwarded contract.
    unsafe {
        if K == 1 || cache.dq_sign_free {
            dqs_k::<K, false>(cache, rows, start, end, out)
        } else {
            dqs_k::<K, true>(cache, rows, start, end, out)
        }
    }
}

/// Transposes eight rows of eight floats into eight columns.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(s0, s4),
        _mm256_permute2f128_ps::<0x20>(s1, s5),
        _mm256_permute2f128_ps::<0x20>(s2, s6),
        _mm256_permute2f128_ps::<0x20>(s3, s7),
        _mm256_permute2f128_ps::<0x31>(s0, s4),
        _mm256_permute2f128_ps::<0x31>(s1, s5),
        _mm256_permute2f128_ps::<0x31>(s2, s6),
        _mm256_permute2f128_ps::<0x31>(s3, s7),
    ]
}

/// Loads eight consecutive `[f32; 3]` records as `[x…], [y…], [z…]`.
///
/// # Safety
/// `p` must point to eight readable records.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `p` is valid for reading eight `[f32; 3]`
/// records.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn load_soa8(p: *const [f32; 3]) -> [__m256; 3] {
    let f = p as *const f32;
    // SAFETY: 24 floats are readable from `f` (caller's contract).
    unsafe {
        let m03 = _mm256_insertf128_ps::<1>(
            _mm256_castps128_ps256(_mm_loadu_ps(f)),
            _mm_loadu_ps(f.add(12)),
        );
        let m14 = _mm256_insertf128_ps::<1>(
            _mm256_castps128_ps256(_mm_loadu_ps(f.add(4))),
            _mm_loadu_ps(f.add(16)),
        );
        let m25 = _mm256_insertf128_ps::<1>(
            _mm256_castps128_ps256(_mm_loadu_ps(f.add(8))),
            _mm_loadu_ps(f.add(20)),
        );
        let xy = _mm256_shuffle_ps::<0b10_01_11_10>(m14, m25);
        let yz = _mm256_shuffle_ps::<0b01_00_10_01>(m03, m14);
        [
            _mm256_shuffle_ps::<0b10_00_11_00>(m03, xy),
            _mm256_shuffle_ps::<0b11_01_10_00>(yz, xy),
            _mm256_shuffle_ps::<0b11_00_11_01>(yz, m25),
        ]
    }
}

/// Stores `[x…], [y…], [z…]` as eight consecutive `[f32; 3]` records.
///
/// # Safety
/// `p` must point to eight writable records.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `p` is valid for writing eight `[f32; 3]`
/// records, which no other thread writes.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn store_soa8(p: *mut [f32; 3], v: [__m256; 3]) {
    let [x, y, z] = v;
    let rxy = _mm256_shuffle_ps::<0b10_00_10_00>(x, y);
    let ryz = _mm256_shuffle_ps::<0b11_01_11_01>(y, z);
    let rzx = _mm256_shuffle_ps::<0b11_01_10_00>(z, x);
    let r03 = _mm256_shuffle_ps::<0b10_00_10_00>(rxy, rzx);
    let r14 = _mm256_shuffle_ps::<0b11_01_10_00>(ryz, rxy);
    let r25 = _mm256_shuffle_ps::<0b11_01_11_01>(rzx, ryz);
    let f = p as *mut f32;
    // SAFETY: 24 floats are writable at `f` (caller's contract).
    unsafe {
        _mm256_storeu_ps(f, _mm256_permute2f128_ps::<0x20>(r03, r14));
        _mm256_storeu_ps(f.add(8), _mm256_permute2f128_ps::<0x30>(r25, r03));
        _mm256_storeu_ps(f.add(16), _mm256_permute2f128_ps::<0x31>(r14, r25));
    }
}

/// Normalises SoA vectors; zero vectors stay zero. One square root and
/// one division per eight lanes, then three multiplies: the divider is the
/// slowest unit the normal kernels use (three divisions cost 0.28 of
/// memcpy against 0.33 for LBS-1 normals at 1M; docs/benchmarks.md).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn normalize_soa(n: [__m256; 3]) -> [__m256; 3] {
    // SAFETY: the same CPU contract.
    unsafe { normalize_soa_signed(n, _mm256_setzero_ps()) }
}

/// [`normalize_soa`] with each lane's sign flipped where `flip` has its
/// sign bit set: one XOR on the scale instead of three on the vector.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn normalize_soa_signed(n: [__m256; 3], flip: __m256) -> [__m256; 3] {
    let l2 = _mm256_fmadd_ps(
        n[0],
        n[0],
        _mm256_fmadd_ps(n[1], n[1], _mm256_mul_ps(n[2], n[2])),
    );
    let nz = _mm256_cmp_ps::<_CMP_GT_OQ>(l2, _mm256_setzero_ps());
    let inv = _mm256_and_ps(_mm256_div_ps(_mm256_set1_ps(1.0), _mm256_sqrt_ps(l2)), nz);
    let inv = _mm256_xor_ps(inv, flip);
    n.map(|c| _mm256_mul_ps(c, inv))
}

/// Eight-float rows in 32-byte alignment, for transposing.
#[repr(C, align(32))]
struct Rows8([[f32; 8]; 8]);

/// DQS in two phases per batch of eight vertices: blend each vertex's dual
/// quaternions in one register (with the antipodality sign test unless
/// `SIGNED` is false, see `JointCache::prepare_dqs`), then normalise and
/// transform all eight structure-of-arrays.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety"). The cache
/// holds the dual quaternions (`prepare_dqs`).
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn dqs_k<const K: usize, const SIGNED: bool>(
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
    let identity = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    let mut blended = Rows8([identity; 8]);
    let mut scratch = Rows8([[0.0; 8]; 8]);
    let mut v0 = start;
    while v0 < end {
        let count = (end - v0).min(LANES);
        for i in 0..count {
            let v = v0 + i;
            // SAFETY: rows have `K` entries per vertex and `v < end`; every
            // joint index was checked when the influences were built, and
            // `dq` has one 32-byte entry per joint.
            unsafe {
                let j0 = *jrow.add(v * K) as usize;
                debug_assert!(j0 < cache.dq.len());
                let q0 = _mm256_loadu_ps(dqs.add(j0 * 8));
                let mut acc = _mm256_mul_ps(_mm256_broadcast_ss(&*wrow.add(v * K)), q0);
                for k in 1..K {
                    let j = *jrow.add(v * K + k) as usize;
                    debug_assert!(j < cache.dq.len());
                    let q = _mm256_loadu_ps(dqs.add(j * 8));
                    let w = if SIGNED {
                        let d = _mm_dp_ps::<0xFF>(
                            _mm256_castps256_ps128(q0),
                            _mm256_castps256_ps128(q),
                        );
                        let w = _mm_xor_ps(
                            _mm_broadcast_ss(&*wrow.add(v * K + k)),
                            _mm_and_ps(d, sign),
                        );
                        _mm256_broadcastss_ps(w)
                    } else {
                        _mm256_broadcast_ss(&*wrow.add(v * K + k))
                    };
                    acc = _mm256_fmadd_ps(w, q, acc);
                }
                _mm256_store_ps(blended.0[i].as_mut_ptr(), acc);
            }
        }
        // Lanes past `count` keep the identity from the previous fill or
        // the initial one; they are computed and dropped.
        // SAFETY: aligned loads of the 32-byte aligned local rows; the
        // output records `v0..v0 + count` belong to this task.
        unsafe {
            let c = transpose8(std::array::from_fn(|i| {
                _mm256_load_ps(blended.0[i].as_ptr())
            }));
            // A full batch moves its eight records with shuffles; a partial
            // one goes through the scratch rows. The lane arithmetic is the same.
            let p_in = load_batch(rows.positions, v0, count, &mut scratch);
            let n_in = rows
                .normals
                .map(|ns| load_batch(ns, v0, count, &mut scratch));
            let (p, n) = dq_apply_soa(c, p_in, n_in);
            store_batch(out.pos_ptr(), v0, count, p, &mut scratch);
            if let Some(n) = n {
                store_batch(out.nrm_ptr(), v0, count, n, &mut scratch);
            }
        }
        v0 += count;
    }
}

/// Normalises eight blended dual quaternions (SoA: real xyzw, dual xyzw)
/// and applies them to eight points and, if given, normals.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn dq_apply_soa(
    c: [__m256; 8],
    p_in: [__m256; 3],
    n_in: Option<[__m256; 3]>,
) -> ([__m256; 3], Option<[__m256; 3]>) {
    let [rx, ry, rz, rw, dx, dy, dz, dw] = c;
    let n2 = _mm256_fmadd_ps(
        rx,
        rx,
        _mm256_fmadd_ps(ry, ry, _mm256_fmadd_ps(rz, rz, _mm256_mul_ps(rw, rw))),
    );
    let inv = _mm256_div_ps(_mm256_set1_ps(1.0), _mm256_sqrt_ps(n2));
    let (rx, ry, rz, rw) = (
        _mm256_mul_ps(rx, inv),
        _mm256_mul_ps(ry, inv),
        _mm256_mul_ps(rz, inv),
        _mm256_mul_ps(rw, inv),
    );
    let (dx, dy, dz, dw) = (
        _mm256_mul_ps(dx, inv),
        _mm256_mul_ps(dy, inv),
        _mm256_mul_ps(dz, inv),
        _mm256_mul_ps(dw, inv),
    );
    let two = _mm256_set1_ps(2.0);
    // t = 2 (w·d − d_w·r + r × d)
    let t = [
        _mm256_mul_ps(
            two,
            _mm256_add_ps(
                _mm256_fmsub_ps(rw, dx, _mm256_mul_ps(dw, rx)),
                _mm256_fmsub_ps(ry, dz, _mm256_mul_ps(rz, dy)),
            ),
        ),
        _mm256_mul_ps(
            two,
            _mm256_add_ps(
                _mm256_fmsub_ps(rw, dy, _mm256_mul_ps(dw, ry)),
                _mm256_fmsub_ps(rz, dx, _mm256_mul_ps(rx, dz)),
            ),
        ),
        _mm256_mul_ps(
            two,
            _mm256_add_ps(
                _mm256_fmsub_ps(rw, dz, _mm256_mul_ps(dw, rz)),
                _mm256_fmsub_ps(rx, dy, _mm256_mul_ps(ry, dx)),
            ),
        ),
    ];
    // x' = x + 2 r × (r × x + w x)
    let rotate = |x: [__m256; 3]| {
        let ux = _mm256_fmadd_ps(rw, x[0], _mm256_fmsub_ps(ry, x[2], _mm256_mul_ps(rz, x[1])));
        let uy = _mm256_fmadd_ps(rw, x[1], _mm256_fmsub_ps(rz, x[0], _mm256_mul_ps(rx, x[2])));
        let uz = _mm256_fmadd_ps(rw, x[2], _mm256_fmsub_ps(rx, x[1], _mm256_mul_ps(ry, x[0])));
        [
            _mm256_fmadd_ps(two, _mm256_fmsub_ps(ry, uz, _mm256_mul_ps(rz, uy)), x[0]),
            _mm256_fmadd_ps(two, _mm256_fmsub_ps(rz, ux, _mm256_mul_ps(rx, uz)), x[1]),
            _mm256_fmadd_ps(two, _mm256_fmsub_ps(rx, uy, _mm256_mul_ps(ry, ux)), x[2]),
        ]
    };
    let p = rotate(p_in);
    let p = [
        _mm256_add_ps(p[0], t[0]),
        _mm256_add_ps(p[1], t[1]),
        _mm256_add_ps(p[2], t[2]),
    ];
    // SAFETY: AVX2+FMA are enabled in this function, hence in the closure's caller.
    (p, n_in.map(|n| unsafe { normalize_soa(rotate(n)) }))
}

/// Eight lanes of `sin(h)` and `cos(h)` for `h ∈ [0, π/2]`: Taylor series in
/// `h²` by Horner's rule, truncation error below 6e-8 on the interval.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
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
///
/// # Safety
/// The CPU runs AVX2 and FMA.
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
///
/// # Safety
/// The CPU runs AVX2 and FMA.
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

/// SoA cross product.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn cross_soa(a: [__m256; 3], b: [__m256; 3]) -> [__m256; 3] {
    [
        _mm256_fmsub_ps(a[1], b[2], _mm256_mul_ps(a[2], b[1])),
        _mm256_fmsub_ps(a[2], b[0], _mm256_mul_ps(a[0], b[2])),
        _mm256_fmsub_ps(a[0], b[1], _mm256_mul_ps(a[1], b[0])),
    ]
}

/// The first vertex of a block whose eight lanes are eight consecutive
/// vertices below `len` (then one wide store serves them), else `None`.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn consecutive_run(index: &[u32; LANES], len: usize) -> Option<usize> {
    // SAFETY: the index row is 32 readable bytes.
    let idx = unsafe { _mm256_loadu_si256(index.as_ptr() as *const __m256i) };
    let first = index[0];
    let want = _mm256_add_epi32(
        _mm256_set1_epi32(first as i32),
        _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
    );
    let consecutive =
        _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(idx, want))) == 0xFF;
    (consecutive && first != u32::MAX && (first as usize) + LANES <= len).then_some(first as usize)
}

/// Writes eight SoA results to their vertices: consecutive ones with
/// shuffles, others lane by lane; padding lanes are skipped.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). (for
/// `index`: each lane is `u32::MAX` or a vertex of `out`).
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn store_lanes(index: &[u32; LANES], pos: [__m256; 3], nrm: Option<[__m256; 3]>, out: &Out) {
    // SAFETY: every index below `u32::MAX` is a vertex of the mesh owned by
    // this block only (checked against `out.len`).
    unsafe {
        if let Some(first) = consecutive_run(index, out.len) {
            store_soa8(out.pos_ptr().add(first), pos);
            if let Some(n) = nrm {
                store_soa8(out.nrm_ptr().add(first), n);
            }
            return;
        }
        let mut lanes = Rows8([[0.0; 8]; 8]);
        for c in 0..3 {
            _mm256_store_ps(lanes.0[c].as_mut_ptr(), pos[c]);
            if let Some(n) = nrm {
                _mm256_store_ps(lanes.0[3 + c].as_mut_ptr(), n[c]);
            }
        }
        for (lane, &v) in index.iter().enumerate() {
            if v == u32::MAX {
                continue;
            }
            let v = v as usize;
            assert!(v < out.len, "vertex {v} out of range");
            *out.pos_ptr().add(v) = [lanes.0[0][lane], lanes.0[1][lane], lanes.0[2][lane]];
            if nrm.is_some() {
                *out.nrm_ptr().add(v) = [lanes.0[3][lane], lanes.0[4][lane], lanes.0[5][lane]];
            }
        }
    }
}

/// The weighted sum of a group's broadcast entries for a block's eight
/// lanes: `Σₖ wₖ · entries[k][e]` for each entry `e`, the weights in rows
/// `3..3+K` of the block.
///
/// # Safety
/// The CPU runs AVX2 and FMA; each lane's weight rows in `block` are at least
/// `K` long.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn blend_block<const K: usize, const N: usize>(
    block: &[Lanes],
    entries: &[[__m256; N]; K],
) -> [__m256; N] {
    let mut acc = [_mm256_setzero_ps(); N];
    for (k, b) in entries.iter().enumerate() {
        // SAFETY: lane rows are 32-byte aligned.
        let w = unsafe { _mm256_load_ps(block[3 + k].0.as_ptr()) };
        for e in 0..N {
            acc[e] = _mm256_fmadd_ps(w, b[e], acc[e]);
        }
    }
    acc
}

/// LBS over blocks of one joint-set group (see `skin::lbs_groups`): the
/// group's matrix entries are broadcast once, each block blends them with
/// its eight lanes' weights, structure-of-arrays.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). `joints`
/// (the first `stride`) are joints of `skin`.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn lbs_group(
    skin: &[LineMat4],
    stride: usize,
    joints: &[u16; 4],
    blocks: &[Lanes],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    // SAFETY: forwarded contract.
    unsafe { by_stride!(stride, lbs_group_k(skin, joints, blocks, normals, out)) }
}

/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety").
/// `joints[..K]` are joints of `skin`.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn lbs_group_k<const K: usize>(
    skin: &[LineMat4],
    joints: &[u16; 4],
    blocks: &[Lanes],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    // SAFETY: forwarded contract.
    unsafe {
        lbs_blocks::<K>(
            skin,
            joints,
            blocks,
            normals.filter(|_| out.has_normals()),
            &mut OutSink(out),
        )
    }
}

/// Where a kernel's eight SoA results go.
trait LaneSink {
    /// Writes the lanes of `index` (padding lanes are `u32::MAX`).
    ///
    /// # Safety
    /// Called from AVX2+FMA code only; every real index is a distinct
    /// vertex owned by the caller.
    ///
    /// # Safety
    /// The module's CPU and block contracts hold (module doc, "Safety"). (for
    /// `index`).
    unsafe fn put(&mut self, index: &[u32; LANES], pos: [__m256; 3], nrm: Option<[__m256; 3]>);

    /// Hints that vertex `index`'s records will be written soon.
    fn prefetch(&self, index: u32);
}

/// Floats into the frame's arrays.
struct OutSink<'a, 'f>(&'a Out<'f>);

impl LaneSink for OutSink<'_, '_> {
    /// # Safety
    /// The module's CPU and block contracts hold (module doc, "Safety"). (for
    /// `index`).
    #[inline(always)]
    unsafe fn put(&mut self, index: &[u32; LANES], pos: [__m256; 3], nrm: Option<[__m256; 3]>) {
        // SAFETY: forwarded contract.
        unsafe { store_lanes(index, pos, nrm, self.0) }
    }

    #[inline(always)]
    fn prefetch(&self, index: u32) {
        let v = index as usize;
        prefetch_lines(self.0.pos_ptr().wrapping_add(v), 1);
        if self.0.has_normals() {
            prefetch_lines(self.0.nrm_ptr().wrapping_add(v), 1);
        }
    }
}

/// How many blocks ahead the grouped kernels prefetch.
const BLOCKS_AHEAD: usize = 16;

/// The LBS loop over one group's blocks, into any sink.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety").
/// `joints[..K]` are joints of `skin`; the sink's own contract holds.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn lbs_blocks<const K: usize>(
    skin: &[LineMat4],
    joints: &[u16; 4],
    blocks: &[Lanes],
    normals: Option<&[NormalBlock]>,
    sink: &mut impl LaneSink,
) {
    // Entries 0..12 of each matrix, column-major without the bottom row.
    let mut bc = [[_mm256_setzero_ps(); 12]; K];
    for (k, b) in bc.iter_mut().enumerate() {
        let m = skin[joints[k] as usize].0.to_cols_array();
        for c in 0..4 {
            for r in 0..3 {
                b[c * 3 + r] = _mm256_set1_ps(m[c * 4 + r]);
            }
        }
    }
    let with_normals = normals.is_some();
    let per = 4 + K;
    for (i, block) in blocks.chunks_exact(per).enumerate() {
        // Blocks stream from memory, and their outputs scatter as far as
        // the group's vertices do: ask for both a few blocks ahead.
        // A block of eight consecutive vertices stores sequentially, which
        // the hardware prefetcher follows by itself.
        if let Some(next) = blocks.get((i + BLOCKS_AHEAD) * per..(i + BLOCKS_AHEAD + 1) * per) {
            prefetch_lines(next.as_ptr(), (per * 32).div_ceil(64));
            if let Some(nb) = normals {
                prefetch_lines(nb.as_ptr().wrapping_add(i + BLOCKS_AHEAD), 2);
            }
            let index: &[u32; LANES] = bytemuck::cast_ref(&next[3 + K].0);
            if index[LANES - 1] != index[0].wrapping_add(LANES as u32 - 1) {
                sink.prefetch(index[0]);
                if index[LANES - 1] != u32::MAX {
                    sink.prefetch(index[LANES - 1]);
                }
            }
        }
        // SAFETY: lane rows are 32-byte aligned; stores go through `store_lanes`.
        unsafe {
            let acc = blend_block(block, &bc);
            let x = _mm256_load_ps(block[0].0.as_ptr());
            let y = _mm256_load_ps(block[1].0.as_ptr());
            let z = _mm256_load_ps(block[2].0.as_ptr());
            let pos = [0, 1, 2].map(|r| {
                _mm256_fmadd_ps(
                    acc[r],
                    x,
                    _mm256_fmadd_ps(acc[3 + r], y, _mm256_fmadd_ps(acc[6 + r], z, acc[9 + r])),
                )
            });
            let nrm = match (with_normals, normals) {
                (true, Some(nb)) => {
                    let nb = &nb[i];
                    let c0 = [acc[0], acc[1], acc[2]];
                    let c1 = [acc[3], acc[4], acc[5]];
                    let c2 = [acc[6], acc[7], acc[8]];
                    let x12 = cross_soa(c1, c2);
                    let x20 = cross_soa(c2, c0);
                    let x01 = cross_soa(c0, c1);
                    let det = _mm256_fmadd_ps(
                        c0[0],
                        x12[0],
                        _mm256_fmadd_ps(c0[1], x12[1], _mm256_mul_ps(c0[2], x12[2])),
                    );
                    let sign = _mm256_and_ps(det, _mm256_set1_ps(SIGN));
                    let (nx, ny, nz) = (
                        _mm256_load_ps(nb.x.as_ptr()),
                        _mm256_load_ps(nb.y.as_ptr()),
                        _mm256_load_ps(nb.z.as_ptr()),
                    );
                    let n = [0, 1, 2].map(|c| {
                        let v = _mm256_fmadd_ps(
                            nx,
                            x12[c],
                            _mm256_fmadd_ps(ny, x20[c], _mm256_mul_ps(nz, x01[c])),
                        );
                        _mm256_xor_ps(v, sign)
                    });
                    Some(normalize_soa(n))
                }
                _ => None,
            };
            let index: &[u32; LANES] = bytemuck::cast_ref(&block[3 + K].0);
            sink.put(index, pos, nrm);
        }
    }
}

/// 16-bit positions over a box, the `q16` wire layout's arrays:
/// `q = trunc(clamp((p − origin)·scale + 0.5, 0, 65535))`, the same
/// operations in the same order as `wire::frame`'s quantiser, so that the
/// integers are identical.
pub(crate) struct QuantOut {
    /// `len` writable records.
    pub(crate) ptr: *mut [u16; 3],
    /// `len` writable normal records (snorm16, `round(n·32767)` as the
    /// i16's bits, as `wire::frame` writes them), or null for none.
    pub(crate) nrm: *mut [u16; 3],
    /// Vertices.
    pub(crate) len: usize,
    /// The box's low corner.
    pub(crate) origin: [f32; 3],
    /// 1 / step per axis (0 for a flat axis).
    pub(crate) scale: [f32; 3],
}

/// Quantises lanes in registers.
struct QuantSink<'a> {
    out: &'a QuantOut,
    origin: [__m256; 3],
    scale: [__m256; 3],
}

/// `pshufb` masks that interleave three vectors of eight u16 (x, y, z) into
/// three vectors of 24 u16 in vertex order: `[output][component]`.
const INTERLEAVE_U16: [[[i8; 16]; 3]; 3] = {
    let mut m = [[[-128i8; 16]; 3]; 3];
    let mut k = 0;
    while k < 3 {
        let mut slot = 0;
        while slot < 8 {
            let g = 8 * k + slot;
            let (v, c) = (g / 3, g % 3);
            m[k][c][2 * slot] = (2 * v) as i8;
            m[k][c][2 * slot + 1] = (2 * v + 1) as i8;
            slot += 1;
        }
        k += 1;
    }
    m
};

impl LaneSink for QuantSink<'_> {
    /// # Safety
    /// The module's CPU and block contracts hold (module doc, "Safety"). (for
    /// `index`).
    #[inline(always)]
    unsafe fn put(&mut self, index: &[u32; LANES], pos: [__m256; 3], nrm: Option<[__m256; 3]>) {
        // SAFETY: AVX2 context (trait contract); indices are checked in
        // `store_u16x3`; `nrm` is only Some when the output has normal
        // records (`lbs_group_quantised`).
        unsafe {
            quant_put(self, index, pos);
            if let Some(n) = nrm {
                quant_put_normals(self, index, n);
            }
        }
    }

    #[inline(always)]
    fn prefetch(&self, index: u32) {
        let v = index as usize;
        prefetch_lines(self.out.ptr.wrapping_add(v), 1);
        if !self.out.nrm.is_null() {
            prefetch_lines(self.out.nrm.wrapping_add(v), 1);
        }
    }
}

/// Quantises and stores one block's lanes. Out of line on purpose: inlined
/// into the kernel's loop, an earlier version with more state ran at 0.6×
/// the speed (register pressure); this one measured the same or slower
/// inlined (positions 1.13–1.42× the float kernel's time against 1.08×,
/// with normals no faster).
///
/// The clamp of the definition costs nothing here: `cvttps` then the
/// unsigned-saturating pack give `trunc(clamp(y, 0, 65535))` for every
/// `y < 2³¹`, and the core only quantises positions inside the box (`y`
/// within rounding of `0..=65535.5`). No running bounds either: the box
/// holds every position by construction (see `skin::deform_lbs_quantised`),
/// and the precision rule reads a few witness vertices afterwards.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). (for
/// `index`, into the sink's 16-bit arrays).
#[inline(never)]
#[target_feature(enable = "avx2,fma")]
unsafe fn quant_put(s: &mut QuantSink<'_>, index: &[u32; LANES], pos: [__m256; 3]) {
    // SAFETY: stores are bounds-checked in `store_u16x3`.
    unsafe {
        let half = _mm256_set1_ps(0.5);
        let q = [0, 1, 2].map(|c| {
            let y = _mm256_add_ps(
                _mm256_mul_ps(_mm256_sub_ps(pos[c], s.origin[c]), s.scale[c]),
                half,
            );
            _mm256_cvttps_epi32(y)
        });
        // Eight u16 per component, saturated to 0..=65535.
        let u = q
            .map(|v| _mm_packus_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v)));
        store_u16x3::<false>(index, u, s.out.ptr, s.out.len);
    }
}

/// Quantises and stores one block's normals as snorm16. Unit normals:
/// `n·32767` is within rounding of ±32767, so rounding half away from zero,
/// truncating and the signed saturating pack give the wire quantiser's
/// clamped integers.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). (for
/// `index`, into the sink's 16-bit arrays).
#[inline(never)]
#[target_feature(enable = "avx2,fma")]
unsafe fn quant_put_normals(s: &mut QuantSink<'_>, index: &[u32; LANES], n: [__m256; 3]) {
    // SAFETY: `s.out.nrm` has `len` records (caller); stores are
    // bounds-checked in `store_u16x3`.
    unsafe {
        let (half, scale, sign) = (
            _mm256_set1_ps(0.5),
            _mm256_set1_ps(32767.0),
            _mm256_set1_ps(SIGN),
        );
        let q = n.map(|c| {
            let y = _mm256_mul_ps(c, scale);
            let r = _mm256_add_ps(y, _mm256_or_ps(half, _mm256_and_ps(y, sign)));
            _mm256_cvttps_epi32(r)
        });
        let u =
            q.map(|v| _mm_packs_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v)));
        store_u16x3::<true>(index, u, s.out.nrm, s.out.len);
    }
}

/// Writes eight records of three 16-bit lanes (`u[component]`) to the
/// vertices of `index` in `dst` (`len` records): consecutive ones as 48
/// interleaved bytes, others lane by lane; padding lanes are skipped.
/// `NORMALS` only makes one copy per caller, so that each is inlined (one
/// shared copy was not, and the positions-only path ran 10% slower).
///
/// # Safety
/// The CPU runs AVX2 and FMA; `dst` is valid for writing `len` records, each
/// lane of `index` is `u32::MAX` or below `len`, and no other thread writes
/// those records.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn store_u16x3<const NORMALS: bool>(
    index: &[u32; LANES],
    u: [__m128i; 3],
    dst: *mut [u16; 3],
    len: usize,
) {
    // SAFETY: every index below `u32::MAX` is a vertex owned by this block
    // only, checked against `len`.
    unsafe {
        if let Some(first) = consecutive_run(index, len) {
            let dst = dst.add(first) as *mut __m128i;
            for (k, masks) in INTERLEAVE_U16.iter().enumerate() {
                let mut acc = _mm_setzero_si128();
                for c in 0..3 {
                    let m = _mm_loadu_si128(masks[c].as_ptr() as *const __m128i);
                    acc = _mm_or_si128(acc, _mm_shuffle_epi8(u[c], m));
                }
                _mm_storeu_si128(dst.add(k), acc);
            }
            return;
        }
        let mut lanes = [[0u16; 8]; 3];
        for c in 0..3 {
            _mm_storeu_si128(lanes[c].as_mut_ptr() as *mut __m128i, u[c]);
        }
        for (lane, &v) in index.iter().enumerate() {
            if v == u32::MAX {
                continue;
            }
            let v = v as usize;
            assert!(v < len, "vertex {v} out of range");
            *dst.add(v) = [lanes[0][lane], lanes[1][lane], lanes[2][lane]];
        }
    }
}

/// LBS over one group's blocks straight into 16-bit positions, and normals
/// when `normals` is given and `out` has room for them (see [`QuantOut`]).
///
/// # Safety
/// AVX2+FMA; every block index is a distinct vertex below `out.len`.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). `joints`
/// (the first `stride`) are joints of `skin`, and `out`'s arrays hold every
/// vertex the blocks name.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn lbs_group_quantised(
    skin: &[LineMat4],
    stride: usize,
    joints: &[u16; 4],
    blocks: &[Lanes],
    normals: Option<&[NormalBlock]>,
    out: &QuantOut,
) {
    let normals = normals.filter(|_| !out.nrm.is_null());
    let mut sink = QuantSink {
        out,
        origin: out.origin.map(|v| _mm256_set1_ps(v)),
        scale: out.scale.map(|v| _mm256_set1_ps(v)),
    };
    // SAFETY: forwarded contract. The positions-only call passes `None`
    // itself, so that its loop is compiled without the normals branch.
    unsafe {
        match normals {
            None => by_stride!(stride, lbs_blocks(skin, joints, blocks, None, &mut sink)),
            Some(nb) => by_stride!(
                stride,
                lbs_blocks(skin, joints, blocks, Some(nb), &mut sink)
            ),
        }
    }
}

/// DQS over blocks of one joint-set group: the group's dual quaternions are
/// broadcast once; each block blends them with its lanes' weights and
/// normalises and transforms structure-of-arrays. Only for sign-free frames
/// (`JointCache::dq_sign_free`): then no pair the mesh blends is antipodal,
/// the per-vertex sign test against the first influence flips nothing, and
/// a whole group shares one blend rule.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). The cache
/// holds the dual quaternions (`prepare_dqs`); `joints` (the first `stride`)
/// are joints of it.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn dqs_group(
    cache: &JointCache,
    stride: usize,
    joints: &[u16; 4],
    blocks: &[Lanes],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    // SAFETY: forwarded contract.
    unsafe { by_stride!(stride, dqs_group_k(cache, joints, blocks, normals, out)) }
}

/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). The cache
/// holds the dual quaternions; `joints[..K]` are joints of it.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn dqs_group_k<const K: usize>(
    cache: &JointCache,
    joints: &[u16; 4],
    blocks: &[Lanes],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    debug_assert!(cache.dq_sign_free);
    let mut bc = [[_mm256_setzero_ps(); 8]; K];
    for (k, b) in bc.iter_mut().enumerate() {
        let dq = cache.dq[joints[k] as usize];
        let (r, d) = (dq.real.to_array(), dq.dual.to_array());
        for c in 0..4 {
            b[c] = _mm256_set1_ps(r[c]);
            b[4 + c] = _mm256_set1_ps(d[c]);
        }
    }
    let with_normals = out.has_normals() && normals.is_some();
    for (i, block) in blocks.chunks_exact(4 + K).enumerate() {
        // SAFETY: lane rows are 32-byte aligned; stores go through `store_lanes`.
        unsafe {
            let acc = blend_block(block, &bc);
            let p = [0, 1, 2].map(|r| _mm256_load_ps(block[r].0.as_ptr()));
            let n = match (with_normals, normals) {
                (true, Some(nb)) => Some([
                    _mm256_load_ps(nb[i].x.as_ptr()),
                    _mm256_load_ps(nb[i].y.as_ptr()),
                    _mm256_load_ps(nb[i].z.as_ptr()),
                ]),
                _ => None,
            };
            let (pos, nrm) = dq_apply_soa(acc, p, n);
            let index: &[u32; LANES] = bytemuck::cast_ref(&block[3 + K].0);
            store_lanes(index, pos, nrm, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aos_soa_round_trip() {
        if !(std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            return;
        }
        let recs: Vec<[f32; 3]> = (0..8)
            .map(|i| [i as f32, 10.0 + i as f32, 20.0 + i as f32])
            .collect();
        let mut back = vec![[0.0f32; 3]; 8];
        // SAFETY: AVX2 and FMA were detected; both buffers hold 8 records.
        unsafe {
            let soa = load_soa8(recs.as_ptr());
            let mut lanes = [[0.0f32; 8]; 3];
            for c in 0..3 {
                _mm256_storeu_ps(lanes[c].as_mut_ptr(), soa[c]);
            }
            for i in 0..8 {
                assert_eq!([lanes[0][i], lanes[1][i], lanes[2][i]], recs[i], "lane {i}");
            }
            store_soa8(back.as_mut_ptr(), soa);
        }
        assert_eq!(back, recs);
    }
}
