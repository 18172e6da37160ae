//! AVX-512 kernels, where they beat AVX2.
//!
//! The morph pass's accumulation of compact deltas gains too: sixteen
//! values a step halve the loop's instructions (about 10% measured; the
//! loop is bound by streaming its deltas).
//!
//! Only LBS positions gain (with normals the AVX2 kernel runs: splitting
//! the 512-bit blend for the normal code cost more than it saved): a whole
//! skinning matrix (16 floats) fits one 512-bit
//! register, so each influence is one FMA instead of two, and applying the
//! blend to `(x, y, z, 1)` is one multiply of the four columns by the
//! spread point plus a sum of quarters, with masked loads and stores that
//! need no tail handling. Normals and every other method reuse the AVX2
//! code, whose work does not shrink with wider registers.

use std::arch::x86_64::*;

use crate::cache::LineMat4;

use super::{Out, Rows};

/// `y += step·x` over 16-bit values, sixteen a step (`portable::axpy_i16`
/// is its reference).
///
/// # Safety
/// The CPU runs AVX-512F (and AVX2 and FMA).
#[target_feature(enable = "avx512f,avx2,fma")]
pub(crate) unsafe fn axpy_i16(step: f32, x: &[i16], y: &mut [f32]) {
    let n = x.len().min(y.len());
    let sv = _mm512_set1_ps(step);
    let mut i = 0;
    while i + 16 <= n {
        // SAFETY: `i + 16 <= n`, which neither slice is shorter than: 32
        // readable bytes of `x`, 64 of `y`.
        unsafe {
            let q = _mm256_loadu_si256(x.as_ptr().add(i) as *const __m256i);
            let xv = _mm512_cvtepi32_ps(_mm512_cvtepi16_epi32(q));
            let yv = _mm512_loadu_ps(y.as_ptr().add(i));
            _mm512_storeu_ps(y.as_mut_ptr().add(i), _mm512_fmadd_ps(sv, xv, yv));
        }
        i += 16;
    }
    for k in i..n {
        y[k] = step.mul_add(x[k] as f32, y[k]);
    }
}

/// LBS positions over `start..end` with rows of `K` influences (with
/// normals the AVX2 kernel runs; see the module docs).
///
/// # Safety
/// The CPU runs AVX-512F (and AVX2 and FMA); the range contract of the `avx2`
/// module doc holds.
#[inline]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
pub(crate) unsafe fn lbs_k<const K: usize>(
    skin: &[LineMat4],
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    assert!(rows.stride == K && end <= rows.positions.len() && rows.joints.len() >= end * K);
    assert!(
        rows.normals.is_none(),
        "the AVX-512 kernel writes positions only"
    );
    let mats = skin.as_ptr() as *const f32;
    let jrow = rows.joints.as_ptr();
    let wrow = rows.weights.as_ptr();
    for v in start..end {
        // SAFETY: as in the AVX2 kernel: rows have `K` entries per vertex,
        // joint indices were validated against the skeleton, `skin` has one
        // matrix per joint.
        unsafe {
            if (v - start).is_multiple_of(16) {
                super::avx2::prefetch_rows::<K>(rows, v + super::avx2::PREFETCH_AHEAD);
            }
            let mut acc = _mm512_setzero_ps();
            for k in 0..K {
                let j = *jrow.add(v * K + k) as usize;
                debug_assert!(j < skin.len());
                let w = _mm512_set1_ps(*wrow.add(v * K + k));
                acc = _mm512_fmadd_ps(w, _mm512_loadu_ps(mats.add(j * 16)), acc);
            }
            {
                // [c0|c1|c2|c3] · [x…|y…|z…|1…] in one multiply, then the
                // four 128-bit quarters summed; masked load and store keep
                // to the vertex's own 12 bytes.
                let pp = rows.positions.as_ptr().add(v) as *const f32;
                let p = _mm_mask_loadu_ps(_mm_set_ps(1.0, 0.0, 0.0, 0.0), 0b0111, pp);
                let spread = _mm512_permutexvar_ps(
                    _mm512_set_epi32(3, 3, 3, 3, 2, 2, 2, 2, 1, 1, 1, 1, 0, 0, 0, 0),
                    _mm512_castps128_ps512(p),
                );
                let r = _mm512_mul_ps(acc, spread);
                let lo = _mm512_castps512_ps256(r);
                let hi = _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(r)));
                let h = _mm256_add_ps(lo, hi);
                let pos = _mm_add_ps(_mm256_castps256_ps128(h), _mm256_extractf128_ps::<1>(h));
                _mm_mask_storeu_ps(out.pos_ptr().add(v) as *mut f32, 0b0111, pos);
            }
        }
    }
}
