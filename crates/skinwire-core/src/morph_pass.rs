//! The morph pass: after a frame's own path has skinned every vertex, the
//! vertices that targets of non-zero weight move are skinned again from
//! their morphed bind vertices and written over the frame (see [`morph`]
//! for why that equals morphing first). Apart from `morph`, which holds
//! the data, because the pass needs the kernels, and the kernels' modules
//! are below the mesh that holds the targets.
//!
//! [`morph`]: crate::morph

use glam::Vec3A;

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
    &'a dyn Fn(&Influences, &Rows<'_>, &mut dyn Iterator<Item = usize>, &Out);

/// What the second skinning of the moved vertices reads: its prepared
/// cache, the per-vertex kernel for the moved vertices' row width, the
/// wide vertices' fix (none for rigid skinning, which reads only the
/// dominant joint) and the bones-blending binding.
pub(crate) struct Pass<'a> {
    pub fix_wide: Option<FixWide<'a>>,
    pub cache: &'a JointCache,
    pub kernel: RangeKernel,
    /// The backend's accumulations (`KernelSet::axpy`, `axpy_i16`).
    pub axpy: Axpy,
    pub binding: Option<&'a dyn BoundLanes>,
    pub normals: bool,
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

    /// The morphed bind vertices of the spans: bind, then each active
    /// target's runs added with the backend's `axpy`.
    ///
    /// # Safety
    /// `axpy` comes from the `KernelSet` of this CPU.
    unsafe fn accumulate(&mut self, normals: bool, axpy: Axpy) {
        let (m, s) = (self.targets, &mut *self.scratch);
        let k = m.moved.len();
        s.positions.resize(k, [0.0; 3]);
        s.out_positions.resize(k, [0.0; 3]);
        let normals = normals && !m.bind_normals.is_empty();
        if normals {
            s.normals.resize(k, [0.0; 3]);
            s.out_normals.resize(k, [0.0; 3]);
        }
        for &(a, b) in &s.spans {
            let (a, b) = (a as usize, b as usize);
            s.positions[a..b].copy_from_slice(&m.bind_positions[a..b]);
            if normals {
                s.normals[a..b].copy_from_slice(&m.bind_normals[a..b]);
            }
        }
        let normals = normals && m.has_normals();
        for (t, &w) in self.weights.iter().enumerate().filter(|(_, w)| **w != 0.0) {
            let (a, b) = m.target_runs[t];
            for r in &m.runs[a as usize..b as usize] {
                let (at, d, len) = (r.start as usize, r.delta as usize, r.len as usize);
                let run = d..d + len;
                // SAFETY: the function's contract.
                unsafe {
                    add_run(
                        w,
                        (&m.delta_positions, &m.compact_positions),
                        run.clone(),
                        &mut s.positions[at..at + len],
                        axpy,
                    );
                    if normals {
                        add_run(
                            w,
                            (&m.delta_normals, &m.compact_normals),
                            run,
                            &mut s.normals[at..at + len],
                            axpy,
                        );
                    }
                }
            }
        }
    }

    /// Skins the touched vertices again from their morphed bind vertices
    /// and writes them over the frame in `out`.
    ///
    /// # Safety
    /// Runs after the frame's parallel passes, on the calling thread only;
    /// `pass.kernel` comes from the `KernelSet` of this CPU and the cache
    /// was prepared as its `prep` says.
    pub(crate) unsafe fn skin_touched(&mut self, pass: &Pass<'_>, out: &Out) {
        if !self.mark() {
            return;
        }
        // SAFETY: this function's contract (the table is this CPU's).
        unsafe { self.accumulate(pass.normals, pass.axpy) };

        let (m, s) = (self.targets, &mut *self.scratch);
        let (joints, weights) = m.influences.rows();
        let normals = pass.normals && !m.bind_normals.is_empty();
        let rows = Rows {
            positions: &s.positions,
            normals: normals.then_some(&s.normals[..]),
            stride: m.influences.stride(),
            joints,
            weights,
            dominant: m.influences.dominant_slice(),
        };
        let mut none: [[f32; 3]; 0] = [];
        let moved_out = Out::new(
            &mut s.out_positions,
            if normals {
                &mut s.out_normals
            } else {
                &mut none
            },
        );
        for &(a, b) in &s.spans {
            // SAFETY: this function's contract; one thread writes the
            // scratch arrays, each span once.
            unsafe { (pass.kernel.run)(pass.cache, &rows, a as usize, b as usize, &moved_out) };
        }
        let touched = |c: usize| s.touched[c / 64] >> (c % 64) & 1 == 1;
        if let Some(fix) = pass.fix_wide {
            let wide = m.influences.wide_vertices();
            let mut which = (0..wide.len()).filter(|&i| touched(wide[i] as usize));
            fix(&m.influences, &rows, &mut which, &moved_out);
        }
        if let Some(binding) = pass.binding {
            blend_touched(m, binding, pass.cache, &rows, &touched, &moved_out);
        }
        // The moved vertices are ascending, so a piece where each is one past
        // the last is a run of the frame, copied whole.
        for &(a, b) in &s.spans {
            let (mut c, b) = (a as usize, b as usize);
            while c < b {
                let first = m.moved[c] as usize;
                let mut e = c + 1;
                while e < b && m.moved[e] as usize == first + (e - c) {
                    e += 1;
                }
                // SAFETY: this function's contract (one thread, after the
                // parallel passes); `moved` holds vertices of this mesh.
                unsafe {
                    out.write_run(
                        first,
                        &s.out_positions[c..e],
                        normals.then(|| &s.out_normals[c..e]),
                    )
                };
                c = e;
            }
        }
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
