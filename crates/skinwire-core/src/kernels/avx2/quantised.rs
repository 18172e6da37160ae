//! Grouped LBS written straight as `q16`: positions quantised to the
//! frame's box and normals to 16-bit signed units, interleaved into the
//! frame's bytes (a `LaneSink` of its own).
//!
//! Every function's contract is the `avx2` module's (its doc, "Safety").

use std::arch::x86_64::*;

use super::grouped::{LaneSink, consecutive_run, lbs_blocks};
use super::simd::{SIGN, prefetch_lines};
use crate::cache::LineMat4;
use crate::lanes::{LANES, NormalBlock};
use crate::lbs_groups::Lanes;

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
pub(super) struct QuantSink<'a> {
    out: &'a QuantOut,
    origin: [__m256; 3],
    scale: [__m256; 3],
}

/// `pshufb` masks that interleave three vectors of eight u16 (x, y, z) into
/// three vectors of 24 u16 in vertex order: `[output][component]`.
pub(super) const INTERLEAVE_U16: [[[i8; 16]; 3]; 3] = {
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
pub(super) unsafe fn quant_put(s: &mut QuantSink<'_>, index: &[u32; LANES], pos: [__m256; 3]) {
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
pub(super) unsafe fn quant_put_normals(
    s: &mut QuantSink<'_>,
    index: &[u32; LANES],
    n: [__m256; 3],
) {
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
pub(super) unsafe fn store_u16x3<const NORMALS: bool>(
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
