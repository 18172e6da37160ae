//! Centers of rotation (`cor`), eight vertices a batch, as the DQS kernel:
//! per vertex one 256-bit register blends `[q | S p]`, each influence's
//! rotation `q_j` (the dual quaternions' real part, in the hemisphere of
//! the first, heaviest, influence's) and its skinning matrix applied to the
//! vertex's center `p`; then the eight are transposed into lanes, `q`
//! normalised, and `v' = R(v − p) + Σ w S p`, `n' = R n` computed there.
//! A vertex without a center is LBS (`portable::lbs_vertex`), written after
//! its batch.

use std::arch::x86_64::*;

use super::simd::{
    Rows8, SIGN, load_batch, normalize_soa, quat_inv_len, quat_rotate_soa, store_batch, transpose8,
};
use crate::cache::JointCache;
use crate::kernels::{Out, Rows, portable};
use crate::lanes::LANES;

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
        if K == 1 || cache.dq_sign_free {
            cor_signed::<K, false>(cache, rows, start, end, out)
        } else {
            cor_signed::<K, true>(cache, rows, start, end, out)
        }
    }
}

/// [`cor_k`] with the hemisphere test if `SIGNED`.
///
/// # Safety
/// As [`cor_k`].
#[inline]
#[target_feature(enable = "avx2,fma")]
unsafe fn cor_signed<const K: usize, const SIGNED: bool>(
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
    );
    let dqs = cache.dq.as_ptr() as *const f32;
    let skin = cache.skin.as_ptr() as *const f32;
    let (jrow, wrow) = (rows.joints.as_ptr(), rows.weights.as_ptr());
    let sign = _mm_set1_ps(SIGN);
    let mut blended = Rows8([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]; 8]);
    let mut center = Rows8([[0.0; 8]; 8]);
    let mut scratch = Rows8([[0.0; 8]; 8]);
    let mut v0 = start;
    while v0 < end {
        let count = (end - v0).min(LANES);
        let mut lbs = 0u32;
        for i in 0..count {
            let v = v0 + i;
            let c = rows.centers[v];
            if c[3] == 0.0 {
                lbs |= 1 << i;
                continue;
            }
            (center.0[0][i], center.0[1][i], center.0[2][i]) = (c[0], c[1], c[2]);
            let (cx, cy, cz) = (_mm_set1_ps(c[0]), _mm_set1_ps(c[1]), _mm_set1_ps(c[2]));
            // SAFETY: rows have `K` entries per vertex and `v < end`; joint
            // indices were checked when the influences were built; `dq` has
            // one 32-byte entry and `skin` one 64-byte matrix per joint.
            unsafe {
                let j0 = *jrow.add(v * K) as usize;
                debug_assert!(j0 < cache.dq.len());
                let q0 = _mm_loadu_ps(dqs.add(j0 * 8));
                let (mut acc_q, mut acc_p) = (_mm_setzero_ps(), _mm_setzero_ps());
                for k in 0..K {
                    let j = *jrow.add(v * K + k) as usize;
                    debug_assert!(j < cache.skin.len());
                    let w = _mm_broadcast_ss(&*wrow.add(v * K + k));
                    let q = _mm_loadu_ps(dqs.add(j * 8));
                    let m = skin.add(j * 16);
                    let sp = _mm_fmadd_ps(
                        _mm_load_ps(m),
                        cx,
                        _mm_fmadd_ps(
                            _mm_load_ps(m.add(4)),
                            cy,
                            _mm_fmadd_ps(_mm_load_ps(m.add(8)), cz, _mm_load_ps(m.add(12))),
                        ),
                    );
                    let wq = if !SIGNED {
                        w
                    } else {
                        _mm_xor_ps(w, _mm_and_ps(_mm_dp_ps::<0xFF>(q0, q), sign))
                    };
                    acc_q = _mm_fmadd_ps(wq, q, acc_q);
                    acc_p = _mm_fmadd_ps(w, sp, acc_p);
                }
                _mm_store_ps(blended.0[i].as_mut_ptr(), acc_q);
                _mm_store_ps(blended.0[i].as_mut_ptr().add(4), acc_p);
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
        while lbs != 0 {
            let i = lbs.trailing_zeros() as usize;
            lbs &= lbs - 1;
            let v = v0 + i;
            let (pos, nrm) = portable::lbs_vertex(
                &cache.skin,
                &rows.joints[v * K..(v + 1) * K],
                &rows.weights[v * K..(v + 1) * K],
                &rows.positions[v],
                rows.normals.map(|n| &n[v]),
            );
            // SAFETY: `v` is in this task's range (the range contract).
            unsafe { out.write(v, pos, rows.normals.is_some().then_some(nrm)) };
        }
        v0 += count;
    }
}

/// Normalises eight quaternions (SoA xyzw) and rotates eight offsets and,
/// if given, normals by them (normals renormalised).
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
    let inv = unsafe { quat_inv_len(q) };
    let q = q.map(|c| _mm256_mul_ps(c, inv));
    // SAFETY: AVX2+FMA are enabled in this function, hence in the closure's caller.
    let rotate = |x: [__m256; 3]| unsafe { quat_rotate_soa(q, x) };
    // SAFETY: AVX2+FMA are enabled in this function, hence in the closure's caller.
    (rotate(d), n_in.map(|n| unsafe { normalize_soa(rotate(n)) }))
}
