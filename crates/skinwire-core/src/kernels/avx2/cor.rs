//! Centers of rotation (`cor`), per vertex and grouped by joint set.
//!
//! Both compute `v' = R(v − p) + M p` and `n' = R n`, where `M = Σ w S` is
//! LBS's blended matrix and `R` the rotation of the normalised blend of the
//! joints' rotations (the dual quaternions' real parts). `M` is blended as
//! LBS blends it (whole columns per vertex, or broadcast entries per group),
//! so `cor` costs LBS plus a quaternion blend and a rotation: blending the
//! matrix once and applying it to `p`, instead of applying each joint's
//! matrix to `p` and blending the points, halved the per-vertex kernel's
//! loads. A vertex without a center takes its own position as the center,
//! which makes `R(v − v) + M v` LBS's position exactly; its normal is
//! LBS's (the cofactor of `M`), written after its batch (per vertex) or
//! blended in where a block has such lanes (grouped).

use std::arch::x86_64::*;

use super::grouped::{BLOCKS_AHEAD, blend_block, cofactor_normals, store_lanes};
use super::simd::{
    Rows8, SIGNS_DOT, SIGNS_NONE, SIGNS_TABLE, aligned_weight, load_batch, normalize_soa,
    prefetch_lines, prefetch_rows, quat_len2, quat_rotate_scaled_soa, signs_of, store_batch,
    transpose8,
};
use super::vertex::blend_k;
use crate::cache::JointCache;
use crate::kernels::{Out, Rows, portable};
use crate::lanes::{LANES, NormalBlock};
use crate::lbs_groups::Lanes;

/// `cor` over `start..end` with rows of `K` influences: without the
/// hemisphere test where the frame needs none (`JointCache::dq_sign_free`:
/// no vertex's first influence is antipodal to another of its own, the
/// same test with the same first joint), with it otherwise.
///
/// # Safety
/// The module's CPU and range contracts hold (module doc, "Safety"). The
/// cache holds the dual quaternions (`prepare_dqs`), and `rows.centers`
/// one row per vertex.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn cor_k<const K: usize>(
    cache: &JointCache,
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    // SAFETY: forwarded contract.
    unsafe {
        match signs_of(cache, K) {
            SIGNS_NONE => cor_signed::<K, SIGNS_NONE>(cache, rows, start, end, out),
            SIGNS_TABLE => cor_signed::<K, SIGNS_TABLE>(cache, rows, start, end, out),
            _ => cor_signed::<K, SIGNS_DOT>(cache, rows, start, end, out),
        }
    }
}

/// Vertex `v`'s blended rotation `Σ w q`, each `q` in the hemisphere of
/// the first influence's by the rule `SIGNS` (`simd::SIGNS_NONE`),
/// unnormalised.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `jrow` and `wrow` point at vertex `v`'s `K`
/// joints and weights, each joint one of the cache's `n` 8-float dual
/// quaternions at `dqs`; with `SIGNS_TABLE`, `table` is the cache's
/// `n × n` hemisphere table.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn blend_rotation<const K: usize, const SIGNS: u8>(
    dqs: *const f32,
    table: *const f32,
    n: usize,
    jrow: *const u16,
    wrow: *const f32,
    v: usize,
) -> __m128 {
    // SAFETY: the caller's.
    unsafe {
        let j0 = *jrow.add(v * K) as usize;
        let q0 = _mm_loadu_ps(dqs.add(j0 * 8));
        let row = table.wrapping_add(j0 * n);
        let mut acc = _mm_mul_ps(_mm_broadcast_ss(&*wrow.add(v * K)), q0);
        for k in 1..K {
            let j = *jrow.add(v * K + k) as usize;
            let q = _mm_loadu_ps(dqs.add(j * 8));
            // The weight, signed, lands in lane 0; broadcast it.
            let w = aligned_weight::<SIGNS>(wrow.add(v * K + k), q0, q, row, j);
            acc = _mm_fmadd_ps(_mm_shuffle_ps::<0>(w, w), q, acc);
        }
        acc
    }
}

/// [`cor_k`] with the hemisphere rule `SIGNS`: per vertex the blended
/// columns (LBS's `blend_k`) applied to the center and the blended rotation
/// make one register `[q | M p]`; eight are transposed into lanes and
/// rotated there.
///
/// # Safety
/// As [`cor_k`].
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn cor_signed<const K: usize, const SIGNS: u8>(
    cache: &JointCache,
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    assert!(
        rows.stride == K
            && end <= rows.positions.len()
            && rows.joints.len() >= end * K
            && rows.weights.len() >= end * K
            && rows.centers.len() >= end
            && cache.dq.len() == cache.skin.len()
            && (SIGNS != SIGNS_TABLE || cache.hemispheres.len() == cache.dq.len().pow(2))
    );
    let (table, n) = (cache.hemispheres.as_ptr(), cache.dq.len());
    let dqs = cache.dq.as_ptr() as *const f32;
    let mats = cache.skin.as_ptr() as *const f32;
    let (jrow, wrow) = (rows.joints.as_ptr(), rows.weights.as_ptr());
    let mut blended = Rows8([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]; 8]);
    let mut center = Rows8([[0.0; 8]; 8]);
    let mut scratch = Rows8([[0.0; 8]; 8]);
    let mut v0 = start;
    while v0 < end {
        let count = (end - v0).min(LANES);
        let mut lbs = 0u32;
        for i in 0..count {
            let v = v0 + i;
            let row = rows.centers[v];
            let c = if row[3] != 0.0 {
                [row[0], row[1], row[2]]
            } else {
                lbs |= 1 << i;
                rows.positions[v]
            };
            (center.0[0][i], center.0[1][i], center.0[2][i]) = (c[0], c[1], c[2]);
            // SAFETY: rows have `K` entries per vertex and `v < end`; joint
            // indices were checked when the influences were built; `skin`
            // has one 16-float matrix and `dq` one 8-float entry per joint
            // (asserted equal above).
            unsafe {
                if (v - start).is_multiple_of(16) {
                    prefetch_rows::<K>(rows, v + super::simd::PREFETCH_AHEAD);
                    prefetch_lines(rows.centers.as_ptr().wrapping_add(v + 256), 4);
                }
                let (a01, a23) = blend_k::<K>(mats, jrow, wrow, v, cache.skin.len());
                let xy = _mm256_blend_ps::<0xF0>(_mm256_set1_ps(c[0]), _mm256_set1_ps(c[1]));
                let z1 = _mm256_blend_ps::<0xF0>(_mm256_set1_ps(c[2]), _mm256_set1_ps(1.0));
                let r = _mm256_fmadd_ps(a23, z1, _mm256_mul_ps(a01, xy));
                let moved = _mm_add_ps(_mm256_castps256_ps128(r), _mm256_extractf128_ps::<1>(r));
                let q = blend_rotation::<K, SIGNS>(dqs, table, n, jrow, wrow, v);
                _mm_store_ps(blended.0[i].as_mut_ptr(), q);
                _mm_store_ps(blended.0[i].as_mut_ptr().add(4), moved);
            }
        }
        // SAFETY: aligned loads of the 32-byte aligned local rows; the
        // output records `v0..v0 + count` belong to this task.
        unsafe {
            let [qx, qy, qz, qw, mx, my, mz, _] = transpose8(std::array::from_fn(|i| {
                _mm256_load_ps(blended.0[i].as_ptr())
            }));
            let c: [__m256; 3] = std::array::from_fn(|a| _mm256_load_ps(center.0[a].as_ptr()));
            let p_in = load_batch(rows.positions, v0, count, &mut scratch);
            let n_in = rows
                .normals
                .map(|ns| load_batch(ns, v0, count, &mut scratch));
            let (p, n) = rotate_about(
                [qx, qy, qz, qw],
                std::array::from_fn(|a| _mm256_sub_ps(p_in[a], c[a])),
                n_in,
            );
            let p = [
                _mm256_add_ps(p[0], mx),
                _mm256_add_ps(p[1], my),
                _mm256_add_ps(p[2], mz),
            ];
            store_batch(out.pos_ptr(), v0, count, p, &mut scratch);
            if let Some(n) = n {
                store_batch(out.nrm_ptr(), v0, count, n, &mut scratch);
            }
        }
        if rows.normals.is_some() {
            // SAFETY: the batch's vertices are this task's (range contract).
            unsafe { lbs_normals(cache, rows, v0, lbs, out) };
        }
        v0 += count;
    }
}

/// Rewrites the vertices of batch `v0` whose bits are set in `lanes` (they
/// have no center) with LBS, for LBS's normal.
///
/// # Safety
/// The module's range contract holds for those vertices: they are the
/// calling kernel's, and no other task writes them.
unsafe fn lbs_normals(cache: &JointCache, rows: &Rows, v0: usize, mut lanes: u32, out: &Out) {
    let k = rows.stride;
    while lanes != 0 {
        let v = v0 + lanes.trailing_zeros() as usize;
        lanes &= lanes - 1;
        let (pos, nrm) = portable::lbs_vertex(
            &cache.skin,
            &rows.joints[v * k..(v + 1) * k],
            &rows.weights[v * k..(v + 1) * k],
            &rows.positions[v],
            rows.normals.map(|n| &n[v]),
        );
        // SAFETY: `v` is one of the caller's vertices (the function's contract).
        unsafe { out.write(v, pos, Some(nrm)) };
    }
}

/// Rotates eight offsets and, if given, normals (renormalised) by the
/// rotations of eight unnormalised quaternions (SoA xyzw): their length
/// enters squared, one division and no square root or normalisation
/// (`quat_rotate_scaled_soa`).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn rotate_about(
    q: [__m256; 4],
    d: [__m256; 3],
    n_in: Option<[__m256; 3]>,
) -> ([__m256; 3], Option<[__m256; 3]>) {
    // SAFETY: the same CPU contract.
    let two = _mm256_div_ps(_mm256_set1_ps(2.0), unsafe { quat_len2(q) });
    // SAFETY: AVX2+FMA are enabled in this function, hence in the closure's caller.
    let rotate = |x: [__m256; 3]| unsafe { quat_rotate_scaled_soa(q, x, two) };
    // SAFETY: AVX2+FMA are enabled in this function, hence in the closure's caller.
    (rotate(d), n_in.map(|n| unsafe { normalize_soa(rotate(n)) }))
}

/// `cor` over blocks of one joint-set group (`lbs_groups`): the group's
/// matrix entries and rotations are broadcast once, each block blends
/// them with its lanes' weights. `centers` holds four lane rows per block
/// (`LbsGroups::center_lanes`: x, y, z, and 1 where the vertex has a
/// center, 0 where the rows hold its position instead). Only for sign-free
/// frames (`JointCache::dq_sign_free`): a group's joints are in ascending
/// order, not heaviest first, which is the same blend only when no pair
/// flips.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). The
/// cache holds the dual quaternions (`prepare_dqs`); `joints` (the first
/// `stride`) are joints of it.
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn cor_group(
    cache: &JointCache,
    stride: usize,
    joints: &[u16; 4],
    blocks: &[Lanes],
    centers: &[Lanes],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    // SAFETY: forwarded contract.
    unsafe {
        by_stride!(
            stride,
            cor_group_k(cache, joints, blocks, centers, normals, out)
        )
    }
}

/// Lane rows of the centers per block.
pub(crate) const CENTER_ROWS: usize = 4;

/// # Safety
/// As [`cor_group`], with `stride == K`.
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn cor_group_k<const K: usize>(
    cache: &JointCache,
    joints: &[u16; 4],
    blocks: &[Lanes],
    centers: &[Lanes],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    debug_assert!(cache.dq_sign_free);
    let per = 4 + K;
    assert_eq!(blocks.len() / per * CENTER_ROWS, centers.len());
    // Entries 0..12: each matrix column-major without the bottom row, as
    // `lbs_blocks`; 12..16: the rotation.
    let mut bc = [[_mm256_setzero_ps(); 16]; K];
    for (k, b) in bc.iter_mut().enumerate() {
        let j = joints[k] as usize;
        let m = cache.skin[j].0.to_cols_array();
        for c in 0..4 {
            for r in 0..3 {
                b[c * 3 + r] = _mm256_set1_ps(m[c * 4 + r]);
            }
        }
        let q = cache.dq[j].real.to_array();
        for c in 0..4 {
            b[12 + c] = _mm256_set1_ps(q[c]);
        }
    }
    let with_normals = out.has_normals() && normals.is_some();
    for (i, (block, c)) in blocks
        .chunks_exact(per)
        .zip(centers.chunks_exact(CENTER_ROWS))
        .enumerate()
    {
        if let Some(next) = blocks.get((i + BLOCKS_AHEAD) * per..(i + BLOCKS_AHEAD + 1) * per) {
            prefetch_lines(next.as_ptr(), (per * 32).div_ceil(64));
            prefetch_lines(
                centers
                    .as_ptr()
                    .wrapping_add((i + BLOCKS_AHEAD) * CENTER_ROWS),
                2,
            );
        }
        // SAFETY: lane rows are 32-byte aligned; stores go through `store_lanes`.
        unsafe {
            let acc = blend_block(block, &bc);
            let p: [__m256; 3] = std::array::from_fn(|a| _mm256_load_ps(block[a].0.as_ptr()));
            let cp: [__m256; 3] = std::array::from_fn(|a| _mm256_load_ps(c[a].0.as_ptr()));
            let moved = [0, 1, 2].map(|r| {
                _mm256_fmadd_ps(
                    acc[r],
                    cp[0],
                    _mm256_fmadd_ps(
                        acc[3 + r],
                        cp[1],
                        _mm256_fmadd_ps(acc[6 + r], cp[2], acc[9 + r]),
                    ),
                )
            });
            let n_in = match (with_normals, normals) {
                (true, Some(nb)) => Some(&nb[i]),
                _ => None,
            };
            let (d, n) = rotate_about(
                [acc[12], acc[13], acc[14], acc[15]],
                std::array::from_fn(|a| _mm256_sub_ps(p[a], cp[a])),
                n_in.map(|nb| [&nb.x, &nb.y, &nb.z].map(|row| _mm256_load_ps(row.as_ptr()))),
            );
            let pos = std::array::from_fn(|a| _mm256_add_ps(d[a], moved[a]));
            let nrm = match (n, n_in) {
                (Some(n), Some(nb)) => {
                    let none = _mm256_cmp_ps::<_CMP_EQ_OQ>(
                        _mm256_load_ps(c[3].0.as_ptr()),
                        _mm256_setzero_ps(),
                    );
                    if _mm256_movemask_ps(none) == 0 {
                        Some(n)
                    } else {
                        let lbs = cofactor_normals(&acc, nb);
                        Some(std::array::from_fn(|a| {
                            _mm256_blendv_ps(n[a], lbs[a], none)
                        }))
                    }
                }
                _ => None,
            };
            let index: &[u32; LANES] = bytemuck::cast_ref(&block[3 + K].0);
            store_lanes(index, pos, nrm, out);
        }
    }
}
