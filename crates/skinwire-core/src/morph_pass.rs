//! The morph pass: after a frame's own path has skinned every vertex, the
//! vertices that targets of non-zero weight move are skinned again from
//! their morphed bind vertices and written over the frame (see [`morph`]
//! for why that equals morphing first). Apart from `morph`, which holds
//! the data, because the pass needs the kernels, and the kernels' modules
//! are below the mesh that holds the targets.
//!
//! [`morph`]: crate::morph

use glam::Vec3A;
use rayon::prelude::*;

use super::bindings::Influences;
use super::cache::JointCache;
use super::kernels::table::{AxpyFn, AxpyI16Fn, RangeKernel};
use super::kernels::{Out, Rows, portable};
use super::lanes::{Block, LANES};
use super::morph::{MorphScratch, MorphTargets, NONE};
use super::morph_compact::{BlockKind, CompactDeltas};

/// What the morph pass needs of a bones-blending binding: its joint groups
/// and each group's blocks (`BonesBlendingBinding` implements it).
pub(crate) trait BoundLanes {
    /// The number of joint groups (the cache's `blend` entries).
    fn group_count(&self) -> usize;
    /// Group `g`'s blocks.
    fn group_blocks(&self, g: usize) -> &[Block];
}

/// One frame's morph: the mesh's targets, the pose's weight per target
/// (checked by [`MorphTargets::check_weights`]), and the cache's scratch.
#[derive(Debug)]
pub(crate) struct Morph<'a> {
    pub targets: &'a MorphTargets,
    pub weights: &'a [f32],
    pub scratch: &'a mut MorphScratch,
}

/// Recomputes the moved vertices past the fixed row's width that an
/// iterator names (their index in the moved influences' wide table), by
/// the frame's method: `fix_wide`, bound to the method by the caller.
pub(crate) type FixWide<'a> =
    &'a (dyn Fn(&Influences, &Rows<'_>, &mut dyn Iterator<Item = usize>, &Out) + Sync);

/// What the second skinning of the moved vertices reads: its prepared
/// cache, the per-vertex kernel for the moved vertices' row width, the
/// wide vertices' fix (none for rigid skinning, which reads only the
/// dominant joint), the bones-blending binding and the centers of rotation.
pub(crate) struct Pass<'a> {
    pub fix_wide: Option<FixWide<'a>>,
    pub cache: &'a JointCache,
    pub kernel: RangeKernel,
    /// The backend's accumulations (`KernelSet::axpy`, `axpy_i16`).
    pub axpy: Axpy,
    pub binding: Option<&'a (dyn BoundLanes + Sync)>,
    /// The moved vertices' centers of rotation, in their order (`cor`).
    pub centers: &'a [[f32; 4]],
    pub normals: bool,
    /// Whether the frame runs on rayon's threads (the pass may too).
    pub parallel: bool,
}

impl MorphTargets {
    /// The row width of the moved vertices' influences (their kernel's).
    pub(crate) fn stride(&self) -> usize {
        self.influences.stride()
    }
}

impl Morph<'_> {
    /// Marks the moved vertices the active targets touch and collects them
    /// as spans; false when no weight is non-zero.
    fn mark(&mut self) -> bool {
        let (m, s) = (self.targets, &mut *self.scratch);
        s.touched.clear();
        s.touched.resize(m.moved.len().div_ceil(64), 0);
        s.spans.clear();
        // Spans are at most the runs, so this is the one allocation, on the
        // first morphed frame, whatever weights come later.
        s.spans.reserve(m.runs.len() + 1);
        let mut any = false;
        for (t, _) in self.weights.iter().enumerate().filter(|(_, w)| **w != 0.0) {
            any = true;
            let (a, b) = m.target_runs[t];
            for r in &m.runs[a as usize..b as usize] {
                set_bits(&mut s.touched, r.start as usize, (r.start + r.len) as usize);
            }
        }
        if any {
            spans_of(&s.touched, &mut s.spans);
        }
        any
    }

    /// Cuts `0..moved` into chunks of about equal touched vertices, one
    /// per thread where the frame runs in parallel and the touched vertices
    /// are many enough, else one chunk.
    fn split(&mut self, parallel: bool) {
        let (k, s) = (self.targets.moved.len(), &mut *self.scratch);
        let touched: usize = s.spans.iter().map(|&(a, b)| (b - a) as usize).sum();
        let threads = if parallel {
            rayon::current_num_threads().min(touched / PARALLEL_CHUNK)
        } else {
            1
        };
        s.chunks.clear();
        // At most one chunk per thread: allocated on the first frame only.
        s.chunks.reserve(rayon::current_num_threads().max(1));
        let per = touched.div_ceil(threads.max(1)).max(1);
        let (mut lo, mut count) = (0usize, 0usize);
        for &(a, b) in &s.spans {
            let (mut a, b) = (a as usize, b as usize);
            while count + (b - a) >= per && s.chunks.len() + 1 < threads {
                let cut = a + (per - count);
                s.chunks.push((lo as u32, cut as u32));
                (lo, a, count) = (cut, cut, 0);
            }
            count += b - a;
        }
        s.chunks.push((lo as u32, k as u32));
    }

    /// Skins the touched vertices again from their morphed bind vertices
    /// and writes them over the frame in `out`, chunk by chunk
    /// ([`split`](Self::split)), the chunks on rayon's threads where there
    /// are several. Each phase gives every vertex the same instructions
    /// whatever its chunk, so the frame has the same bits on any threads.
    ///
    /// # Safety
    /// Runs after the frame's parallel passes; `pass.kernel` and
    /// `pass.axpy` come from the `KernelSet` of this CPU and the cache was
    /// prepared as the kernel's `prep` says.
    pub(crate) unsafe fn skin_touched(&mut self, pass: &Pass<'_>, out: &Out) {
        if !self.mark() {
            return;
        }
        self.split(pass.parallel);
        let (m, weights) = (self.targets, self.weights);
        let MorphScratch {
            positions,
            normals,
            out_positions,
            out_normals,
            touched,
            spans,
            chunks,
        } = &mut *self.scratch;
        let k = m.moved.len();
        let with_normals = pass.normals && !m.bind_normals.is_empty();
        positions.resize(k, [0.0; 3]);
        out_positions.resize(k, [0.0; 3]);
        if with_normals {
            normals.resize(k, [0.0; 3]);
            out_normals.resize(k, [0.0; 3]);
        }
        let mut none: [[f32; 3]; 0] = [];
        let nrm: &mut [[f32; 3]] = if with_normals { normals } else { &mut none };
        let add = |lo: usize, hi: usize, pos: &mut [[f32; 3]], nrm: &mut [[f32; 3]]| {
            let chunk = Chunk::of(lo as u32, hi as u32, spans);
            // SAFETY: this function's contract (the table is this CPU's).
            unsafe { chunk.accumulate(m, weights, pos, nrm, pass.axpy) };
        };
        for_chunks(chunks, 0, positions, nrm, &add);
        let rows = Rows {
            positions,
            normals: with_normals.then_some(&normals[..]),
            stride: m.influences.stride(),
            joints: m.influences.rows().0,
            weights: m.influences.rows().1,
            dominant: m.influences.dominant_slice(),
            centers: pass.centers,
        };
        let mut none: [[f32; 3]; 0] = [];
        let moved_out = Out::new(
            out_positions,
            if with_normals { out_normals } else { &mut none },
        );
        let is_touched = |c: usize| touched[c / 64] >> (c % 64) & 1 == 1;
        let skin = |&(lo, hi): &(u32, u32)| {
            let chunk = Chunk::of(lo, hi, spans);
            // SAFETY: this function's contract; each chunk writes its own
            // moved vertices of the scratch.
            unsafe { chunk.skin(m, pass, &rows, &is_touched, &moved_out) };
        };
        on_chunks(chunks, &skin);
        if let Some(binding) = pass.binding {
            blend_touched(m, binding, pass.cache, &rows, &is_touched, &moved_out);
        }
        let write = |&(lo, hi): &(u32, u32)| {
            let chunk = Chunk::of(lo, hi, spans);
            let nrm = with_normals.then_some(&out_normals[..]);
            // SAFETY: this function's contract; each chunk writes its own
            // moved vertices of the frame.
            unsafe { chunk.write(m, out_positions, nrm, out) };
        };
        on_chunks(chunks, &write);
    }
}

/// Touched vertices per thread below which the pass stays on one thread.
const PARALLEL_CHUNK: usize = 2048;

/// One chunk of the moved vertices, `lo..hi`, and the frame's touched spans.
struct Chunk<'a> {
    lo: usize,
    hi: usize,
    spans: &'a [(u32, u32)],
}

impl<'a> Chunk<'a> {
    /// The chunk `lo..hi` of the frame whose touched spans are `spans`.
    fn of(lo: u32, hi: u32, spans: &'a [(u32, u32)]) -> Self {
        Self {
            lo: lo as usize,
            hi: hi as usize,
            spans,
        }
    }

    /// The touched spans cut to the chunk.
    fn spans(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let first = self.spans.partition_point(|&(_, b)| b as usize <= self.lo);
        self.spans[first..]
            .iter()
            .map(|&(a, b)| ((a as usize).max(self.lo), (b as usize).min(self.hi)))
            .take_while(|&(a, _)| a < self.hi)
            .filter(|&(a, b)| a < b)
    }

    /// The chunk's morphed bind vertices, into `pos` and `nrm` (the chunk's
    /// own, from `lo`; `nrm` empty without normals): bind, then each active
    /// target's runs, cut to the chunk, in target order.
    ///
    /// # Safety
    /// `axpy` comes from the `KernelSet` of this CPU.
    unsafe fn accumulate(
        &self,
        m: &MorphTargets,
        weights: &[f32],
        pos: &mut [[f32; 3]],
        nrm: &mut [[f32; 3]],
        axpy: Axpy,
    ) {
        let lo = self.lo;
        for (a, b) in self.spans() {
            pos[a - lo..b - lo].copy_from_slice(&m.bind_positions[a..b]);
            if !nrm.is_empty() {
                nrm[a - lo..b - lo].copy_from_slice(&m.bind_normals[a..b]);
            }
        }
        let normals = !nrm.is_empty() && m.has_normals();
        for (t, &w) in weights.iter().enumerate().filter(|(_, w)| **w != 0.0) {
            let (first, end) = m.target_runs[t];
            let runs = &m.runs[first as usize..end as usize];
            let from = runs.partition_point(|r| (r.start + r.len) as usize <= lo);
            for r in runs[from..]
                .iter()
                .take_while(|r| (r.start as usize) < self.hi)
            {
                let start = r.start as usize;
                let (a, b) = (start.max(lo), (start + r.len as usize).min(self.hi));
                let d = r.delta as usize + (a - start);
                let run = d..d + (b - a);
                // SAFETY: the function's contract.
                unsafe {
                    add_run(
                        w,
                        (&m.delta_positions, &m.compact_positions),
                        run.clone(),
                        &mut pos[a - lo..b - lo],
                        axpy,
                    );
                    if normals {
                        add_run(
                            w,
                            (&m.delta_normals, &m.compact_normals),
                            run,
                            &mut nrm[a - lo..b - lo],
                            axpy,
                        );
                    }
                }
            }
        }
    }

    /// Skins the chunk's touched vertices from `rows` into `out` (indexed
    /// by moved vertex), the wide ones fixed by the method.
    ///
    /// # Safety
    /// The kernel's contract (`Pass`); no other thread writes the chunk's
    /// vertices of `out`.
    unsafe fn skin(
        &self,
        m: &MorphTargets,
        pass: &Pass<'_>,
        rows: &Rows<'_>,
        touched: &(dyn Fn(usize) -> bool + Sync),
        out: &Out,
    ) {
        for (a, b) in self.spans() {
            // SAFETY: the function's contract.
            unsafe { (pass.kernel.run)(pass.cache, rows, a, b, out) };
        }
        if let Some(fix) = pass.fix_wide {
            let wide = m.influences.wide_vertices();
            let mine = |i: &usize| {
                let c = wide[*i] as usize;
                (self.lo..self.hi).contains(&c) && touched(c)
            };
            let mut which = (0..wide.len()).filter(mine);
            fix(&m.influences, rows, &mut which, out);
        }
    }

    /// Writes the chunk's touched vertices over the frame: the moved
    /// vertices ascend, so a piece where each is one past the last is a
    /// run of the frame, copied whole.
    ///
    /// # Safety
    /// No other thread writes the chunk's vertices of `out`; `moved` holds
    /// vertices of `out`'s mesh.
    unsafe fn write(
        &self,
        m: &MorphTargets,
        pos: &[[f32; 3]],
        nrm: Option<&[[f32; 3]]>,
        out: &Out,
    ) {
        for (mut c, b) in self.spans() {
            while c < b {
                let first = m.moved[c] as usize;
                let mut e = c + 1;
                while e < b && m.moved[e] as usize == first + (e - c) {
                    e += 1;
                }
                // SAFETY: the function's contract.
                unsafe { out.write_run(first, &pos[c..e], nrm.map(|n| &n[c..e])) };
                c = e;
            }
        }
    }
}

/// Runs `f` on each chunk's own part of `pos` and `nrm` (which cover
/// `base..` up to the last chunk's end; `nrm` may be empty), splitting the
/// arrays in halves down to one chunk, the halves on rayon's threads.
fn for_chunks<F>(
    chunks: &[(u32, u32)],
    base: usize,
    pos: &mut [[f32; 3]],
    nrm: &mut [[f32; 3]],
    f: &F,
) where
    F: Fn(usize, usize, &mut [[f32; 3]], &mut [[f32; 3]]) + Sync,
{
    match chunks {
        [] => {}
        [(lo, hi)] => f(*lo as usize, *hi as usize, pos, nrm),
        _ => {
            let mid = chunks.len() / 2;
            let cut = chunks[mid].0 as usize - base;
            let (pl, pr) = pos.split_at_mut(cut);
            let (nl, nr) = if nrm.is_empty() {
                (&mut [][..], &mut [][..])
            } else {
                nrm.split_at_mut(cut)
            };
            rayon::join(
                || for_chunks(&chunks[..mid], base, pl, nl, f),
                || for_chunks(&chunks[mid..], base + cut, pr, nr, f),
            );
        }
    }
}

/// Runs `f` on every chunk, on rayon's threads where there are several.
fn on_chunks(chunks: &[(u32, u32)], f: &(dyn Fn(&(u32, u32)) + Sync)) {
    if chunks.len() > 1 {
        chunks.par_iter().for_each(f);
    } else {
        chunks.iter().for_each(f);
    }
}

/// The backend's two accumulations: over f32 deltas and over compact ones.
#[derive(Clone, Copy)]
pub(crate) struct Axpy {
    pub exact: AxpyFn,
    pub compact: AxpyI16Fn,
}

/// Adds `w` times one target run's deltas (`run`, in one delta array's f32
/// and compact forms) to `y`, block by block: compact blocks from their
/// 16-bit values, exact ones from the f32 deltas, zero blocks not at all.
///
/// # Safety
/// `axpy` comes from the `KernelSet` of this CPU; `y` is `run`'s length.
unsafe fn add_run(
    w: f32,
    (exact, compact): (&[[f32; 3]], &CompactDeltas),
    run: std::ops::Range<usize>,
    y: &mut [[f32; 3]],
    axpy: Axpy,
) {
    let d = run.start;
    for (kind, a, b) in compact.parts(run.start, run.end) {
        let y = y[a - d..b - d].as_flattened_mut();
        // SAFETY: the function's contract.
        unsafe {
            match kind {
                BlockKind::Zero => {}
                BlockKind::Compact(step) => {
                    (axpy.compact)(w * step, compact.values[a..b].as_flattened(), y)
                }
                BlockKind::Exact => (axpy.exact)(w, exact[a..b].as_flattened(), y),
            }
        }
    }
}

/// Bones blending of the touched vertices that the binding binds: each
/// lane's joint and `t`, at the morphed bind vertex.
fn blend_touched(
    m: &MorphTargets,
    binding: &dyn BoundLanes,
    cache: &JointCache,
    rows: &Rows<'_>,
    touched: &dyn Fn(usize) -> bool,
    out: &Out,
) {
    for g in 0..binding.group_count() {
        let bj = &cache.blend[g];
        for block in binding.group_blocks(g) {
            for lane in 0..LANES {
                let v = block.index[lane];
                let c = match m.slot.get(v as usize) {
                    Some(&c) if c != NONE && touched(c as usize) => c as usize,
                    _ => continue,
                };
                let x = Vec3A::from_array(rows.positions[c]);
                let n = rows.normals.map(|ns| Vec3A::from_array(ns[c]));
                let (pos, nrm) = portable::blend_lane(bj, x, block.t[lane], n);
                // SAFETY: one thread writes the scratch (the caller's
                // contract); `c` is below its length.
                unsafe { out.write(c, pos, n.map(|_| nrm)) };
            }
        }
    }
}

/// Sets bits `a..b`: the partial words at its ends bit by bit, the whole
/// words between at once.
fn set_bits(bits: &mut [u64], a: usize, b: usize) {
    if a >= b {
        return;
    }
    let mask = |lo: usize, hi: usize| (!0u64 >> (64 - (hi - lo))) << lo;
    let (wa, wb) = (a / 64, (b - 1) / 64);
    if wa == wb {
        bits[wa] |= mask(a % 64, (b - 1) % 64 + 1);
        return;
    }
    bits[wa] |= mask(a % 64, 64);
    bits[wa + 1..wb].fill(!0);
    bits[wb] |= mask(0, (b - 1) % 64 + 1);
}

/// The maximal runs of set bits, as `(start, end)`.
fn spans_of(bits: &[u64], out: &mut Vec<(u32, u32)>) {
    let mut open: Option<usize> = None;
    for (wi, &w) in bits.iter().enumerate() {
        let base = wi * 64;
        if (w == 0 && open.is_none()) || (w == !0 && open.is_some()) {
            continue;
        }
        for bit in 0..64 {
            let on = w >> bit & 1 == 1;
            match (on, open) {
                (true, None) => open = Some(base + bit),
                (false, Some(a)) => {
                    out.push((a as u32, (base + bit) as u32));
                    open = None;
                }
                _ => {}
            }
        }
    }
    if let Some(a) = open {
        out.push((a as u32, (bits.len() * 64) as u32));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_are_the_runs_of_set_bits() {
        let mut bits = vec![0u64; 4];
        set_bits(&mut bits, 3, 9);
        set_bits(&mut bits, 60, 130);
        set_bits(&mut bits, 200, 256);
        let mut spans = Vec::new();
        spans_of(&bits, &mut spans);
        assert_eq!(spans, vec![(3, 9), (60, 130), (200, 256)]);
        let expected: Vec<usize> = (3..9).chain(60..130).chain(200..256).collect();
        let set: Vec<usize> = (0..256)
            .filter(|&i| bits[i / 64] >> (i % 64) & 1 == 1)
            .collect();
        assert_eq!(set, expected);
    }
}
