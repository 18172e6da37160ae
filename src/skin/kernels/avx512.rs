//! AVX-512 kernels, where they beat AVX2.
//!
//! Only LBS gains: a whole skinning matrix (16 floats) fits one 512-bit
//! register, so each influence is one FMA instead of two, and a 4-influence
//! vertex issues half the blend instructions. Applying the blend, normals,
//! and every other method reuse the AVX2 code, whose work does not shrink
//! with wider registers.

use std::arch::x86_64::*;

use crate::skin::cache::LineMat4;

use super::avx2::apply_columns;
use super::{Out, Rows};

/// LBS over `start..end`, specialised on the row width.
#[target_feature(enable = "avx512f,avx2,fma")]
pub(crate) unsafe fn lbs(skin: &[LineMat4], rows: &Rows, start: usize, end: usize, out: &Out) {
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
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn lbs_k<const K: usize>(
    skin: &[LineMat4],
    rows: &Rows,
    start: usize,
    end: usize,
    out: &Out,
) {
    assert!(rows.stride == K && end <= rows.positions.len() && rows.joints.len() >= end * K);
    let mats = skin.as_ptr() as *const f32;
    let jrow = rows.joints.as_ptr();
    let wrow = rows.weights.as_ptr();
    for v in start..end {
        // SAFETY: as in the AVX2 kernel: rows have `K` entries per vertex,
        // joint indices were validated against the skeleton, `skin` has one
        // matrix per joint.
        unsafe {
            let mut acc = _mm512_setzero_ps();
            for k in 0..K {
                let j = *jrow.add(v * K + k) as usize;
                debug_assert!(j < skin.len());
                let w = _mm512_set1_ps(*wrow.add(v * K + k));
                acc = _mm512_fmadd_ps(w, _mm512_loadu_ps(mats.add(j * 16)), acc);
            }
            let a01 = _mm512_castps512_ps256(acc);
            let a23 = _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(acc)));
            apply_columns(a01, a23, rows, v, end, out);
        }
    }
}
