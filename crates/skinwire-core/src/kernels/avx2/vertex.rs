//! The per-vertex kernels: LBS and rigid on whole matrices, one vertex
//! at a time (normals in batches of eight), and DQS.
//!
//! Every function's contract is the `avx2` module's (its doc, "Safety").

use std::arch::x86_64::*;

use super::simd::{
    PREFETCH_AHEAD, Rows8, SIGN, SIGNS_DOT, SIGNS_NONE, SIGNS_TABLE, aligned_weight, load_batch,
    normalize_soa, normalize_soa_signed, prefetch_lines, prefetch_rows, quat_len2,
    quat_rotate_scaled_soa, signs_of, store_batch, store3, transpose4_in_halves, transpose8,
};
use crate::cache::{JointCache, LineMat4};
use crate::kernels::{Out, Rows};
use crate::lanes::LANES;

/// Blended columns `[c0|c1]`, `[c2|c3]` applied to vertex `v`'s position,
/// stored with a 16-byte store that spills into vertex `v + 1` when
/// `spill` is true (see `store3`): only when that vertex is written later.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety"). `v <
/// end`, and with `spill`, `v + 1 < end`.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn apply_columns(
    a01: __m256,
    a23: __m256,
    rows: &Rows,
    v: usize,
    spill: bool,
    out: &Out,
) {
    // SAFETY: `v < end <= vertex count`; the output records from `v` to
    // `end` belong to this task.
    unsafe {
        let pp = rows.positions.as_ptr().add(v) as *const f32;
        let xy =
            _mm256_blend_ps::<0xF0>(_mm256_broadcast_ss(&*pp), _mm256_broadcast_ss(&*pp.add(1)));
        let z1 = _mm256_blend_ps::<0xF0>(_mm256_broadcast_ss(&*pp.add(2)), _mm256_set1_ps(1.0));
        let r = _mm256_fmadd_ps(a23, z1, _mm256_mul_ps(a01, xy));
        let pos = _mm_add_ps(_mm256_castps256_ps128(r), _mm256_extractf128_ps::<1>(r));
        store3(out.pos_ptr().add(v), pos, spill);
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
    if K == 1 {
        // SAFETY: forwarded contract; with one influence the rows hold one
        // joint per vertex.
        unsafe { rigid_positions(skin, rows, rows.joints, start, end, out) };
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
            apply_columns(a01, a23, rows, v, v + 1 < end, out);
        }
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
pub(super) unsafe fn blend_k<const K: usize>(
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

/// LBS with normals, eight vertices at a time, positions and normals
/// structure-of-arrays (positions one vertex at a time as in [`lbs_k`],
/// beside the lanes, ran at 0.81 of this: random 1M, K = 2, 189 against
/// 232 Mvert/s on Zen 3). Vertices `i` and `i + 4`
/// of a batch share a register: their blended columns are paired by
/// 128-bit lane swaps, and one 4×4 in-lane transpose per column brings
/// them into lanes (a round trip through a stack buffer stalled on its
/// reloads; twelve gathers per batch were slower still). The batch is
/// written out as four pairs with constant indices: as a loop over eight
/// lanes LLVM kept the pairs on the stack, and that cost a fifth of the
/// speed (random 1M, K = 2: 143 → 187 Mvert/s with the normalisation of
/// [`normalize_soa`]). The bind normals
/// come in and go out as three 256-bit moves ([`load_soa8`],
/// [`store_soa8`]); the cofactors, the determinant's sign and the
/// normalisation are 8-wide arithmetic. Each lane does the same operations
/// as every other, so a vertex's bits do not depend on where a task starts.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety").
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn lbs_normals_k<const K: usize>(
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
            // Vertices `i` and `i + 4`, blended, their columns paired: four
            // calls with constant indices, so the pairs stay in registers
            // (a loop over eight lanes with a branch on `i < 4` kept them
            // on the stack).
            macro_rules! pair {
                ($i:expr) => {{
                    let (ua, ub) = ((v + $i).min(last), (v + $i + 4).min(last));
                    let (a01, a23) = blend_k::<K>(mats, jrow, wrow, ua, skin.len());
                    let (b01, b23) = blend_k::<K>(mats, jrow, wrow, ub, skin.len());
                    [
                        _mm256_permute2f128_ps::<0x20>(a01, b01),
                        _mm256_permute2f128_ps::<0x31>(a01, b01),
                        _mm256_permute2f128_ps::<0x20>(a23, b23),
                        _mm256_permute2f128_ps::<0x31>(a23, b23),
                    ]
                }};
            }
            let q = [pair!(0), pair!(1), pair!(2), pair!(3)];
            let [c3x, c3y, c3z] = pairs_to_lanes([q[0][3], q[1][3], q[2][3], q[3][3]]);
            let [c0x, c0y, c0z] = pairs_to_lanes([q[0][0], q[1][0], q[2][0], q[3][0]]);
            let [c1x, c1y, c1z] = pairs_to_lanes([q[0][1], q[1][1], q[2][1], q[3][1]]);
            let [c2x, c2y, c2z] = pairs_to_lanes([q[0][2], q[1][2], q[2][2], q[3][2]]);
            // Positions as lanes too: nine FMAs and the records' shuffles
            // for eight vertices, where one vertex at a time took two
            // blends, a multiply, an FMA, an extract and an add each.
            let [px, py, pz] = load_batch(rows.positions, v, count, &mut scratch);
            let p = [
                _mm256_fmadd_ps(
                    c0x,
                    px,
                    _mm256_fmadd_ps(c1x, py, _mm256_fmadd_ps(c2x, pz, c3x)),
                ),
                _mm256_fmadd_ps(
                    c0y,
                    px,
                    _mm256_fmadd_ps(c1y, py, _mm256_fmadd_ps(c2y, pz, c3y)),
                ),
                _mm256_fmadd_ps(
                    c0z,
                    px,
                    _mm256_fmadd_ps(c1z, py, _mm256_fmadd_ps(c2z, pz, c3z)),
                ),
            ];
            store_batch(out.pos_ptr(), v, count, p, &mut scratch);
            let [nx, ny, nz] = load_batch(ns, v, count, &mut scratch);
            // The cofactor matrix [c1 × c2 | c2 × c0 | c0 × c1] times n,
            // regrouped as c2 × (n.y c0 − n.x c1) + n.z (c0 × c1): 24
            // operations where the three columns and their combination
            // took 33. The determinant c2 · (c0 × c1) reuses the last cross.
            let (zx, zy, zz) = (
                cross_term(c0y, c0z, c1y, c1z),
                cross_term(c0z, c0x, c1z, c1x),
                cross_term(c0x, c0y, c1x, c1y),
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
                    _mm256_fmadd_ps(nz, zx, cross_term(c2y, c2z, uy, uz)),
                    _mm256_fmadd_ps(nz, zy, cross_term(c2z, c2x, uz, ux)),
                    _mm256_fmadd_ps(nz, zz, cross_term(c2x, c2y, ux, uy)),
                ],
                flip,
            );
            store_batch(out.nrm_ptr(), v, count, n, &mut scratch);
        }
        v += LANES;
    }
}

/// Columns paired as `[vertex i | vertex i + 4]` for `i` = 0..3 (x, y, z,
/// w in each half) into lanes x, y and z of the eight vertices: one 4×4
/// in-lane transpose, w dropped.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn pairs_to_lanes(q: [__m256; 4]) -> [__m256; 3] {
    // SAFETY: the same CPU contract.
    let [x, y, z, _] = unsafe { transpose4_in_halves(q) };
    [x, y, z]
}

/// One component of a cross product: `ay·bz − az·by`.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn cross_term(ay: __m256, az: __m256, by: __m256, bz: __m256) -> __m256 {
    _mm256_fmsub_ps(ay, bz, _mm256_mul_ps(az, by))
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
    // SAFETY: forwarded contract; `dominant` has one joint per vertex.
    unsafe { rigid_positions(&cache.skin, rows, rows.dominant, start, end, out) };
}

/// Positions by one joint per vertex, `S(j)·p`: rigid skinning, and LBS
/// with one influence (its weight is exactly 1), where the blend's weight
/// load, two multiplies and the lane shuffles of [`apply_columns`] do
/// nothing (random 1M, Zen 3: docs/benchmarks.md).
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety").
/// `joint_of` has an entry, below `skin.len()`, for each vertex of the range.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn rigid_positions(
    skin: &[LineMat4],
    rows: &Rows,
    joint_of: &[u16],
    start: usize,
    end: usize,
    out: &Out,
) {
    assert!(end <= rows.positions.len() && end <= joint_of.len());
    for v in start..end {
        // SAFETY: as in `lbs_k`: `v < end`, inside both arrays (asserted),
        // joint indices validated against the skeleton.
        unsafe {
            if (v - start).is_multiple_of(16) {
                let ahead = v + PREFETCH_AHEAD;
                prefetch_lines(joint_of.as_ptr().wrapping_add(ahead), 1);
                prefetch_lines(rows.positions.as_ptr().wrapping_add(ahead), 3);
            }
            let j = *joint_of.as_ptr().add(v) as usize;
            debug_assert!(j < skin.len());
            let pos = rigid_position(skin, rows, j, v);
            store3(out.pos_ptr().add(v), pos, v + 1 < end);
        }
    }
}

/// Rigid skinning with normals, and LBS with one influence (the same
/// motion: a lone weight is exactly 1, and a normal's direction does not
/// depend on the scale of its matrix): the position one vertex at a time,
/// and the normal `N(j)·n` from the joint's normal matrix
/// (`JointCache::prepare_normals`, once per frame) instead of the blended
/// matrix's cofactors. The normals of eight vertices are paired into lanes
/// as in [`lbs_normals_k`] and normalised together: one reciprocal square
/// root per eight lanes instead of a square root and a division per vertex
/// (random 1M, Zen 3: 243 → 275 Mvert/s; docs/benchmarks.md).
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
    let mut scratch = Rows8([[0.0; 8]; 8]);
    let last = end.saturating_sub(1);
    let mut v = start;
    while v < end {
        let count = (end - v).min(LANES);
        // SAFETY: every vertex read is `min(v + i, end - 1) < end`, inside
        // every array (asserted); joint indices were validated against the
        // skeleton, and `skin` and `normal` hold one matrix per joint (Mat4
        // and Mat3A: 16 and 12 floats); the output records `v..v + count`
        // belong to this task; `scratch` is this call's own.
        unsafe {
            if (v - start).is_multiple_of(16) {
                let ahead = v + PREFETCH_AHEAD;
                prefetch_lines(joint_of.as_ptr().wrapping_add(ahead), 1);
                prefetch_lines(rows.positions.as_ptr().wrapping_add(ahead), 3);
                prefetch_lines(ns.as_ptr().wrapping_add(ahead), 3);
            }
            // Vertex `u`'s position written (if `write`), its normal
            // `N(j)·n` returned unnormalised.
            macro_rules! vertex {
                ($u:expr, $write:expr, $spill:expr) => {{
                    let u = $u;
                    let j = *joint_of.as_ptr().add(u) as usize;
                    debug_assert!(j < cache.skin.len());
                    if $write {
                        let pos = rigid_position(&cache.skin, rows, j, u);
                        store3(out.pos_ptr().add(u), pos, $spill && u + 1 < end);
                    }
                    let nm = nmats.add(j * 12);
                    let np = ns.as_ptr().add(u) as *const f32;
                    _mm_fmadd_ps(
                        _mm_loadu_ps(nm),
                        _mm_broadcast_ss(&*np),
                        _mm_fmadd_ps(
                            _mm_loadu_ps(nm.add(4)),
                            _mm_broadcast_ss(&*np.add(1)),
                            _mm_mul_ps(_mm_loadu_ps(nm.add(8)), _mm_broadcast_ss(&*np.add(2))),
                        ),
                    )
                }};
            }
            // Vertices `i` and `i + 4` in one register, as in `lbs_normals_k`.
            macro_rules! pair {
                ($i:expr) => {{
                    // Vertex 3's spill would land on vertex 4, written first.
                    let a = vertex!((v + $i).min(last), v + $i < end, $i < 3);
                    let b = vertex!((v + $i + 4).min(last), v + $i + 4 < end, true);
                    _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(a), b)
                }};
            }
            let lanes = pairs_to_lanes([pair!(0), pair!(1), pair!(2), pair!(3)]);
            store_batch(out.nrm_ptr(), v, count, normalize_soa(lanes), &mut scratch);
        }
        v += LANES;
    }
}

/// `S(j)·p` for vertex `v`'s bind position (lane 3 is 1).
///
/// # Safety
/// The CPU runs AVX2 and FMA; `j < skin.len()` and `v` is a vertex of
/// `rows`.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn rigid_position(skin: &[LineMat4], rows: &Rows, j: usize, v: usize) -> __m128 {
    // SAFETY: the caller's contract; a matrix is 16 floats.
    unsafe {
        let m = (skin.as_ptr() as *const f32).add(j * 16);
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
        unsafe { crate::kernels::portable::dqs(cache, rows, start, end, out) };
        return;
    }
    // SAFETY: forwarded contract.
    unsafe {
        match signs_of(cache, K) {
            SIGNS_NONE => dqs_k::<K, SIGNS_NONE>(cache, rows, start, end, out),
            SIGNS_TABLE => dqs_k::<K, SIGNS_TABLE>(cache, rows, start, end, out),
            _ => dqs_k::<K, SIGNS_DOT>(cache, rows, start, end, out),
        }
    }
}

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
pub(super) unsafe fn dqs_k<const K: usize, const SIGNS: u8>(
    cache: &JointCache,
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    assert!(rows.stride == K && end <= rows.positions.len() && rows.joints.len() >= end * K);
    let n = cache.dq.len();
    assert!(SIGNS != SIGNS_TABLE || cache.hemispheres.len() == n * n);
    let dqs = cache.dq.as_ptr() as *const f32;
    let jrow = rows.joints.as_ptr();
    let wrow = rows.weights.as_ptr();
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
                let row = cache.hemispheres.as_ptr().wrapping_add(j0 * n);
                for k in 1..K {
                    let j = *jrow.add(v * K + k) as usize;
                    debug_assert!(j < cache.dq.len());
                    let q = _mm256_loadu_ps(dqs.add(j * 8));
                    let w = _mm256_broadcastss_ps(aligned_weight::<SIGNS>(
                        wrow.add(v * K + k),
                        _mm256_castps256_ps128(q0),
                        _mm256_castps256_ps128(q),
                        row,
                        j,
                    ));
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

/// Applies eight blended dual quaternions (SoA: real xyzw, dual xyzw) to
/// eight points and, if given, normals, as their normalised selves would
/// be applied: both halves carry the real part's length `s`, so the
/// translation `2(w d − d_w r + r × d)` and the rotation's cross term carry
/// `s²`, and one division by `|r|²` serves both. Normalising first took a
/// square root, a division and eight products more (the square root alone
/// held the `cor` kernels, which share the rotation, to half their speed).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn dq_apply_soa(
    c: [__m256; 8],
    p_in: [__m256; 3],
    n_in: Option<[__m256; 3]>,
) -> ([__m256; 3], Option<[__m256; 3]>) {
    let [rx, ry, rz, rw, dx, dy, dz, dw] = c;
    // SAFETY: the same CPU contract.
    let two = _mm256_div_ps(_mm256_set1_ps(2.0), unsafe { quat_len2([rx, ry, rz, rw]) });
    // t = 2 (w·d − d_w·r + r × d) / |r|²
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
    // SAFETY: AVX2+FMA are enabled in this function, hence in the closure's caller.
    let rotate = |x: [__m256; 3]| unsafe { quat_rotate_scaled_soa([rx, ry, rz, rw], x, two) };
    let p = rotate(p_in);
    let p = [
        _mm256_add_ps(p[0], t[0]),
        _mm256_add_ps(p[1], t[1]),
        _mm256_add_ps(p[2], t[2]),
    ];
    // SAFETY: AVX2+FMA are enabled in this function, hence in the closure's caller.
    (p, n_in.map(|n| unsafe { normalize_soa(rotate(n)) }))
}
