//! The morph pass's accumulation, `y += w·x` over a run's flat deltas,
//! eight floats a step with FMA, from f32 deltas or from compact 16-bit
//! ones (`portable::axpy` and `portable::axpy_i16` are their references).

use std::arch::x86_64::{
    __m128i, _mm_loadu_si128, _mm256_cvtepi16_epi32, _mm256_cvtepi32_ps, _mm256_fmadd_ps,
    _mm256_loadu_ps, _mm256_set1_ps, _mm256_storeu_ps,
};

/// `y += w·x` element by element, over the shorter of the two.
///
/// # Safety
/// The CPU runs AVX2 and FMA (the module's CPU contract).
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn axpy(w: f32, x: &[f32], y: &mut [f32]) {
    let n = x.len().min(y.len());
    let wv = _mm256_set1_ps(w);
    let mut i = 0;
    while i + 8 <= n {
        // SAFETY: `i + 8 <= n`, which neither slice is shorter than.
        unsafe {
            let xv = _mm256_loadu_ps(x.as_ptr().add(i));
            let yv = _mm256_loadu_ps(y.as_ptr().add(i));
            _mm256_storeu_ps(y.as_mut_ptr().add(i), _mm256_fmadd_ps(wv, xv, yv));
        }
        i += 8;
    }
    for k in i..n {
        y[k] = w.mul_add(x[k], y[k]);
    }
}

/// `y += step·x` over 16-bit values, element by element, over the shorter
/// of the two.
///
/// # Safety
/// The CPU runs AVX2 and FMA (the module's CPU contract).
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn axpy_i16(step: f32, x: &[i16], y: &mut [f32]) {
    let n = x.len().min(y.len());
    let sv = _mm256_set1_ps(step);
    let mut i = 0;
    while i + 8 <= n {
        // SAFETY: `i + 8 <= n`, which neither slice is shorter than: 16
        // readable bytes of `x`, 32 of `y`.
        unsafe {
            let q = _mm_loadu_si128(x.as_ptr().add(i) as *const __m128i);
            let xv = _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(q));
            let yv = _mm256_loadu_ps(y.as_ptr().add(i));
            _mm256_storeu_ps(y.as_mut_ptr().add(i), _mm256_fmadd_ps(sv, xv, yv));
        }
        i += 8;
    }
    for k in i..n {
        y[k] = step.mul_add(x[k] as f32, y[k]);
    }
}
