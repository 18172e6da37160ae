//! The grouped kernels: LBS and DQS over blocks of eight vertices that
//! share one joint set, its matrices (or dual quaternions) broadcast
//! (`lbs_groups`), written through a `LaneSink`.
//!
//! Every function's contract is the `avx2` module's (its doc, "Safety").

use std::arch::x86_64::*;

use super::simd::{Rows8, SIGN, cross_soa, normalize_soa, prefetch_lines, store_soa8};
use super::vertex::dq_apply_soa;
use crate::cache::{JointCache, LineMat4};
use crate::kernels::Out;
use crate::lanes::{LANES, NormalBlock};
use crate::lbs_groups::Lanes;

/// The first vertex of a block whose eight lanes are eight consecutive
/// vertices below `len` (then one wide store serves them), else `None`.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn consecutive_run(index: &[u32; LANES], len: usize) -> Option<usize> {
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
/// shuffles, others lane by lane ([`scatter_lanes`]); padding lanes are
/// skipped. The scatter is a function of its own so that this one is
/// inlined into the kernels (called, the lanes went through the stack).
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety"). (for
/// `index`: each lane is `u32::MAX` or a vertex of `out`).
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn store_lanes(
    index: &[u32; LANES],
    pos: [__m256; 3],
    nrm: Option<[__m256; 3]>,
    out: &Out,
) {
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
        scatter_lanes(index, pos, nrm, out);
    }
}

/// [`store_lanes`] for lanes that are not eight consecutive vertices.
///
/// # Safety
/// As [`store_lanes`].
#[target_feature(enable = "avx2,fma")]
unsafe fn scatter_lanes(
    index: &[u32; LANES],
    pos: [__m256; 3],
    nrm: Option<[__m256; 3]>,
    out: &Out,
) {
    let mut lanes = Rows8([[0.0; 8]; 8]);
    // SAFETY: aligned stores to the 32-byte aligned local rows; every index
    // below `u32::MAX` is a vertex of the mesh owned by this block only
    // (checked against `out.len`).
    unsafe {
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
pub(super) unsafe fn blend_block<const K: usize, const N: usize>(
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
pub(super) unsafe fn lbs_group_k<const K: usize>(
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
pub(super) trait LaneSink {
    /// Writes the lanes of `index` (padding lanes are `u32::MAX`).
    ///
    /// # Safety
    /// The module's CPU and block contracts hold (module doc, "Safety"):
    /// every real index of `index` is a distinct vertex owned by the caller.
    unsafe fn put(&mut self, index: &[u32; LANES], pos: [__m256; 3], nrm: Option<[__m256; 3]>);

    /// Hints that vertex `index`'s records will be written soon.
    fn prefetch(&self, index: u32);
}

/// Floats into the frame's arrays.
pub(super) struct OutSink<'a, 'f>(&'a Out<'f>);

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
pub(super) const BLOCKS_AHEAD: usize = 16;

/// The LBS loop over one group's blocks, into any sink.
///
/// # Safety
/// The module's CPU and block contracts hold (module doc, "Safety").
/// `joints[..K]` are joints of `skin`; the sink's own contract holds.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn lbs_blocks<const K: usize>(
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
                (true, Some(nb)) => Some(cofactor_normals(&acc, &nb[i])),
                _ => None,
            };
            let index: &[u32; LANES] = bytemuck::cast_ref(&block[3 + K].0);
            sink.put(index, pos, nrm);
        }
    }
}

/// The normals of eight lanes under their blended matrices (entries
/// `0..9` of `acc`, columns without the bottom row): the cofactor matrix
/// applied to the bind normals, its sign the determinant's, normalised.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[inline]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn cofactor_normals(acc: &[__m256], nb: &NormalBlock) -> [__m256; 3] {
    let c0 = [acc[0], acc[1], acc[2]];
    let c1 = [acc[3], acc[4], acc[5]];
    let c2 = [acc[6], acc[7], acc[8]];
    // SAFETY: the same CPU contract; normal blocks are 32-byte aligned.
    unsafe {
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
        normalize_soa(n)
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
pub(super) unsafe fn dqs_group_k<const K: usize>(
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
