//! The lane helpers the AVX2 kernels share: loads and stores of `[f32; 3]`
//! records in batches and as SoA lanes, transposes, prefetches and lane
//! normalisation. Every function keeps the contracts of [`super`]'s
//! "Safety" section.

use std::arch::x86_64::*;

use crate::kernels::Rows;
use crate::lanes::LANES;

/// The sign bit of an f32 lane.
pub(super) const SIGN: f32 = -0.0;

/// Stores lanes 0..3 of `v` at `p`. When `spill` is true the fourth lane is
/// written too, into the next record, which the caller overwrites later.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `p` is valid for writing 12 bytes, and with
/// `spill` the 4 after them.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn store3(p: *mut [f32; 3], v: __m128, spill: bool) {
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

/// How many vertices ahead the per-vertex kernels prefetch their inputs.
pub(crate) const PREFETCH_AHEAD: usize = 256;

/// Prefetches `lines` cache lines from `p`. A prefetch never faults, so
/// `p` may point past the end of its array.
#[inline(always)]
pub(super) fn prefetch_lines<T>(p: *const T, lines: usize) {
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

/// Records `v..v + count` of `src` as lanes (zero past `count`): a full
/// batch with three 256-bit loads, a partial one through `scratch` rows
/// 0–2 ([`load_partial`]). The lanes are the same either way. The partial
/// case is a function of its own so that this one stays small enough to
/// be inlined: returned from a call, the lanes went through the stack.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `v + count <= src.len()` and `count <= 8`.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn load_batch(
    src: &[[f32; 3]],
    v: usize,
    count: usize,
    scratch: &mut Rows8,
) -> [__m256; 3] {
    if count == LANES {
        assert!(v + LANES <= src.len());
        // SAFETY: eight records from `v` are in `src` (asserted).
        return unsafe { load_soa8(src.as_ptr().add(v)) };
    }
    // SAFETY: the same contract.
    unsafe { load_partial(src, v, count, scratch) }
}

/// The partial batch of [`load_batch`].
///
/// # Safety
/// The CPU runs AVX2 and FMA; `v + count <= src.len()` and `count <= 8`.
#[cold]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn load_partial(
    src: &[[f32; 3]],
    v: usize,
    count: usize,
    scratch: &mut Rows8,
) -> [__m256; 3] {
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
pub(super) unsafe fn store_batch(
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

/// Transposes the 4×4 blocks in each 128-bit half of four rows: lane `k`
/// of output `c` (in each half) is lane `c` of row `k`.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn transpose4_in_halves(r: [__m256; 4]) -> [__m256; 4] {
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    [
        _mm256_shuffle_ps::<0x44>(t0, t2),
        _mm256_shuffle_ps::<0xEE>(t0, t2),
        _mm256_shuffle_ps::<0x44>(t1, t3),
        _mm256_shuffle_ps::<0xEE>(t1, t3),
    ]
}

/// Transposes eight rows of eight floats into eight columns: the 4×4
/// blocks of rows 0–3 and 4–7 in their halves, then the halves swapped.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    // SAFETY: the same CPU contract.
    let [s0, s1, s2, s3] = unsafe { transpose4_in_halves([r[0], r[1], r[2], r[3]]) };
    // SAFETY: the same CPU contract.
    let [s4, s5, s6, s7] = unsafe { transpose4_in_halves([r[4], r[5], r[6], r[7]]) };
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
/// The CPU runs AVX2 and FMA; `p` is valid for reading eight `[f32; 3]`
/// records.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn load_soa8(p: *const [f32; 3]) -> [__m256; 3] {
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
/// The CPU runs AVX2 and FMA; `p` is valid for writing eight `[f32; 3]`
/// records, which no other thread writes.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn store_soa8(p: *mut [f32; 3], v: [__m256; 3]) {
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

/// Normalises SoA vectors; zero vectors stay zero. The scale is the CPU's
/// reciprocal square root estimate refined by one Newton step, so the
/// results are unit to within 4e-7 (`tests/core_paths.rs` holds 1e-6)
/// where a square root and a division give 1e-7: both are far below what
/// a 16-bit stream keeps (1.5e-5). On a Zen 3 machine the estimate made
/// the normal kernels 5–11% faster (the square root then the division
/// were one serial chain on the divider per eight lanes); on the AVX-512
/// machine of the earlier sessions it was as fast (docs/benchmarks.md).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn normalize_soa(n: [__m256; 3]) -> [__m256; 3] {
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
pub(super) unsafe fn normalize_soa_signed(n: [__m256; 3], flip: __m256) -> [__m256; 3] {
    let l2 = _mm256_fmadd_ps(
        n[0],
        n[0],
        _mm256_fmadd_ps(n[1], n[1], _mm256_mul_ps(n[2], n[2])),
    );
    // Below the smallest normal f32 the estimate is infinite and the step
    // NaN: such vectors (shorter than 1e-19) become zero, as zero ones do.
    let nz = _mm256_cmp_ps::<_CMP_GE_OQ>(l2, _mm256_set1_ps(f32::MIN_POSITIVE));
    // y' = y (3 − l2 y²) / 2 = y + y (1/2 − (l2 y)(y/2)).
    let y = _mm256_rsqrt_ps(l2);
    let half = _mm256_set1_ps(0.5);
    let e = _mm256_fnmadd_ps(_mm256_mul_ps(l2, y), _mm256_mul_ps(half, y), half);
    let inv = _mm256_and_ps(_mm256_fmadd_ps(y, e, y), nz);
    let inv = _mm256_xor_ps(inv, flip);
    n.map(|c| _mm256_mul_ps(c, inv))
}

/// Eight-float rows in 32-byte alignment, for transposing.
#[repr(C, align(32))]
pub(super) struct Rows8(pub(super) [[f32; 8]; 8]);

/// SoA cross product.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn cross_soa(a: [__m256; 3], b: [__m256; 3]) -> [__m256; 3] {
    [
        _mm256_fmsub_ps(a[1], b[2], _mm256_mul_ps(a[2], b[1])),
        _mm256_fmsub_ps(a[2], b[0], _mm256_mul_ps(a[0], b[2])),
        _mm256_fmsub_ps(a[0], b[1], _mm256_mul_ps(a[1], b[0])),
    ]
}

/// How a per-vertex kernel aligns each influence's rotation to the first
/// influence's hemisphere: not at all (a sign-free frame), by the frame's
/// table (`JointCache::hemispheres`), or by a dot product.
pub(super) const SIGNS_NONE: u8 = 0;
/// See [`SIGNS_NONE`].
pub(super) const SIGNS_TABLE: u8 = 1;
/// See [`SIGNS_NONE`].
pub(super) const SIGNS_DOT: u8 = 2;

/// The rule for this frame's cache (see [`SIGNS_NONE`]).
pub(super) fn signs_of(cache: &crate::cache::JointCache, k: usize) -> u8 {
    if k == 1 || cache.dq_sign_free {
        SIGNS_NONE
    } else if !cache.hemispheres.is_empty() {
        SIGNS_TABLE
    } else {
        SIGNS_DOT
    }
}

/// Influence `k`'s weight at `w` with its hemisphere sign folded in, in
/// lane 0 (see [`SIGNS_NONE`]): `q0` and `q` the first influence's and
/// this one's rotations, `row` the table's row of the first joint, `j`
/// this joint.
///
/// # Safety
/// The CPU runs AVX2 and FMA; `w` is readable; with [`SIGNS_TABLE`], `row`
/// points at the first joint's row of `JointCache::hemispheres` and `j` is
/// below its length.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn aligned_weight<const SIGNS: u8>(
    w: *const f32,
    q0: __m128,
    q: __m128,
    row: *const f32,
    j: usize,
) -> __m128 {
    // SAFETY: the caller's.
    unsafe {
        let w = _mm_load_ss(w);
        match SIGNS {
            SIGNS_TABLE => _mm_xor_ps(w, _mm_load_ss(row.add(j))),
            SIGNS_DOT => signed_weight(q0, q, w),
            _ => w,
        }
    }
}

/// `w` with the sign of `a · b` folded in, in lane 0: `−w` where the two
/// quaternions are in opposite hemispheres (the DQS and `cor` blends'
/// test), `w` otherwise; the other lanes are not meaningful. A product and
/// two adds: `dpps` is several micro-ops on the CPUs measured (it held
/// the per-vertex DQS kernel on random weights to half its sign-free
/// speed).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn signed_weight(a: __m128, b: __m128, w: __m128) -> __m128 {
    let p = _mm_mul_ps(a, b);
    let s = _mm_add_ps(p, _mm_movehl_ps(p, p));
    let d = _mm_add_ss(s, _mm_shuffle_ps::<0b01>(s, s));
    _mm_xor_ps(w, _mm_and_ps(d, _mm_set1_ps(SIGN)))
}

/// `|q|²` of eight quaternions (SoA xyzw).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn quat_len2(q: [__m256; 4]) -> __m256 {
    let [rx, ry, rz, rw] = q;
    _mm256_fmadd_ps(
        rx,
        rx,
        _mm256_fmadd_ps(ry, ry, _mm256_fmadd_ps(rz, rz, _mm256_mul_ps(rw, rw))),
    )
}

/// Eight vectors rotated by eight quaternions of any length (SoA xyzw):
/// `x' = x + two · r × (r × x + w x)` with `two = 2 / |q|²`, the rotation
/// of `q / |q|` without its square root (`q`'s length enters squared).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn quat_rotate_scaled_soa(
    q: [__m256; 4],
    x: [__m256; 3],
    two: __m256,
) -> [__m256; 3] {
    let [rx, ry, rz, rw] = q;
    let ux = _mm256_fmadd_ps(rw, x[0], _mm256_fmsub_ps(ry, x[2], _mm256_mul_ps(rz, x[1])));
    let uy = _mm256_fmadd_ps(rw, x[1], _mm256_fmsub_ps(rz, x[0], _mm256_mul_ps(rx, x[2])));
    let uz = _mm256_fmadd_ps(rw, x[2], _mm256_fmsub_ps(rx, x[1], _mm256_mul_ps(ry, x[0])));
    [
        _mm256_fmadd_ps(two, _mm256_fmsub_ps(ry, uz, _mm256_mul_ps(rz, uy)), x[0]),
        _mm256_fmadd_ps(two, _mm256_fmsub_ps(rz, ux, _mm256_mul_ps(rx, uz)), x[1]),
        _mm256_fmadd_ps(two, _mm256_fmsub_ps(rx, uy, _mm256_mul_ps(ry, ux)), x[2]),
    ]
}
