//! One table of kernels per backend, indexed by method, influence count
//! and whether normals are written, looked up once per deform call.
//!
//! The idea is ozz-animation's `SkinningJob`: the choice of code is data,
//! made in one place. `skin::deform_into` asks [`KernelSet::range`] for
//! the per-vertex kernel, [`KernelSet::group`] for the grouped one (where
//! the mesh's layout chose it, see `skin::path`), and
//! [`KernelSet::blocks`] for bones blending; `skin::deform_lbs_quantised`
//! asks [`KernelSet::quantised`]. Nothing else in the crate branches on
//! the backend (the wire encoder asks [`Backend::detect`] whether the
//! wide lanes are there, so `SKINWIRE_KERNELS` governs it too).
//!
//! **Safety of the table.** Every entry is an `unsafe fn` whose only
//! preconditions beyond the arguments' own (ranges inside the mesh and
//! owned by one task, joint indices validated, the cache prepared as the
//! entry's [`Prep`] says) is that the CPU runs the backend's
//! instructions. [`KernelSet::of`] hands out a SIMD table only after
//! `Backend::is_supported`, so holding a `&KernelSet` is the proof.

use super::{Backend, Out, Rows, portable};
use crate::cache::{BlendJoint, JointCache};
use crate::lanes::{Block, NormalBlock};
use crate::lbs_groups::{Lanes, LbsGroups};
use crate::method::MethodKind;

// Calling any kernel of these types is unsafe for the contracts the `avx2`
// module doc states ("Safety"): the set it came from runs on this CPU (so
// take it from `KernelSet::of`), and its range or blocks are its task's
// alone; the portable kernels need the second.

/// A per-vertex kernel over `start..end`.
pub(crate) type RangeFn = unsafe fn(&JointCache, &Rows, usize, usize, &Out);
/// A grouped kernel over one task `(group, first block, end block)`, with
/// normals if the flag is set; `cor` reads its centers' lane rows (four
/// per block of the groups, `LbsGroups::center_lanes`), the others none.
pub(crate) type GroupFn = unsafe fn(&JointCache, &LbsGroups, &[Lanes], (u32, u32, u32), bool, &Out);
/// A bones-blending kernel over one joint's blocks.
pub(crate) type BlocksFn = unsafe fn(&BlendJoint, &[Block], Option<&[NormalBlock]>, &Out);
/// The morph pass's accumulation, `y += w·x` over flat floats.
pub(crate) type AxpyFn = unsafe fn(f32, &[f32], &mut [f32]);
/// The same over compact 16-bit deltas, `y += step·x`.
pub(crate) type AxpyI16Fn = unsafe fn(f32, &[i16], &mut [f32]);
/// The grouped LBS kernel writing 16-bit positions (and normals).
#[cfg(target_arch = "x86_64")]
pub(crate) type QuantisedFn =
    unsafe fn(&JointCache, &LbsGroups, (u32, u32, u32), bool, &super::avx2::QuantOut);

/// What a kernel needs of the [`JointCache`] beyond the skinning matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Prep {
    /// The skinning matrices only.
    Skin,
    /// Also every joint's normal matrix (`JointCache::prepare_normals`).
    NormalMatrices,
}

/// One per-vertex kernel and its name (printed by the bench).
#[derive(Clone, Copy)]
pub(crate) struct RangeKernel {
    /// The kernel.
    pub run: RangeFn,
    /// What it reads from the cache.
    pub prep: Prep,
    /// A short name: `backend/kernel`.
    pub name: &'static str,
}

/// The kernels of one backend.
pub(crate) struct KernelSet {
    /// `[method][K − 1][normals]`, method in [`method_slot`] order.
    range: [[[RangeKernel; 2]; 4]; 4],
    /// Grouped LBS, DQS and `cor`, where the backend has them.
    group: [Option<GroupFn>; 3],
    /// The grouped kernels' names.
    group_names: [&'static str; 3],
    /// Bones blending.
    pub blocks: BlocksFn,
    /// The morph pass's accumulation.
    pub axpy: AxpyFn,
    /// The morph pass's accumulation of compact deltas.
    pub axpy_i16: AxpyI16Fn,
    /// Grouped LBS into 16-bit positions, where the backend has it.
    #[cfg(target_arch = "x86_64")]
    pub quantised: Option<QuantisedFn>,
}

/// Rows of the range table: bones blending's unbound vertices take LBS.
fn method_slot(kind: MethodKind) -> usize {
    match kind {
        MethodKind::Rigid => 0,
        MethodKind::Lbs | MethodKind::BonesBlending => 1,
        MethodKind::Dqs => 2,
        MethodKind::Cor => 3,
    }
}

impl KernelSet {
    /// The table of `backend`, or the portable one if this CPU cannot run it.
    pub(crate) fn of(backend: Backend) -> &'static KernelSet {
        if !backend.is_supported() {
            return &PORTABLE;
        }
        match backend {
            Backend::Portable => &PORTABLE,
            #[cfg(target_arch = "x86_64")]
            Backend::Avx2 => &x86::AVX2,
            #[cfg(target_arch = "x86_64")]
            Backend::Avx512 => &x86::AVX512,
            #[cfg(not(target_arch = "x86_64"))]
            _ => &PORTABLE,
        }
    }

    /// The per-vertex kernel for `kind` with rows of `stride` influences.
    pub(crate) fn range(&self, kind: MethodKind, stride: usize, normals: bool) -> RangeKernel {
        self.range[method_slot(kind)][stride.clamp(1, 4) - 1][usize::from(normals)]
    }

    /// The name of the kernel a call runs: the grouped one if `grouped`
    /// and the backend has it, else the per-vertex one.
    pub(crate) fn name(
        &self,
        kind: MethodKind,
        stride: usize,
        normals: bool,
        grouped: bool,
    ) -> &'static str {
        match (grouped, kind) {
            (true, MethodKind::Lbs) if self.group[0].is_some() => self.group_names[0],
            (true, MethodKind::Dqs) if self.group[1].is_some() => self.group_names[1],
            (true, MethodKind::Cor) if self.group[2].is_some() => self.group_names[2],
            _ => self.range(kind, stride, normals).name,
        }
    }

    /// The grouped kernel for `kind`, if the backend has one.
    pub(crate) fn group(&self, kind: MethodKind) -> Option<GroupFn> {
        match kind {
            MethodKind::Lbs => self.group[0],
            MethodKind::Dqs => self.group[1],
            MethodKind::Cor => self.group[2],
            _ => None,
        }
    }
}

/// A table entry that needs the skinning matrices only.
const fn skin(run: RangeFn, name: &'static str) -> RangeKernel {
    RangeKernel {
        run,
        prep: Prep::Skin,
        name,
    }
}

/// A table entry that also reads the joints' normal matrices.
const fn with_normal_matrices(run: RangeFn, name: &'static str) -> RangeKernel {
    RangeKernel {
        run,
        prep: Prep::NormalMatrices,
        name,
    }
}

/// # Safety
/// `portable::lbs`'s contract.
unsafe fn portable_lbs(c: &JointCache, r: &Rows, s: usize, e: usize, o: &Out) {
    // SAFETY: forwarded contract.
    unsafe { portable::lbs(&c.skin, r, s, e, o) }
}

/// The same kernel for every K and both attribute sets.
const fn every_k(k: RangeKernel) -> [[RangeKernel; 2]; 4] {
    [[k, k]; 4]
}

static PORTABLE: KernelSet = KernelSet {
    range: [
        [[
            skin(portable::rigid, "portable/rigid"),
            with_normal_matrices(portable::rigid, "portable/rigid"),
        ]; 4],
        every_k(skin(portable_lbs, "portable/lbs")),
        every_k(skin(portable::dqs, "portable/dqs")),
        every_k(skin(portable::cor, "portable/cor")),
    ],
    group: [None, None, None],
    group_names: ["-", "-", "-"],
    blocks: portable::blend,
    axpy: portable::axpy,
    axpy_i16: portable::axpy_i16,
    #[cfg(target_arch = "x86_64")]
    quantised: None,
};

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The AVX2 and AVX-512 tables. AVX-512 differs only where it pays:
    //! LBS positions (a whole matrix per register); with normals, splitting
    //! the 512-bit blend for the normal code cost more than it saved
    //! (random K=1, 100k: 100 against 178 Mvert/s; docs/benchmarks.md).

    use super::{KernelSet, RangeKernel, skin, with_normal_matrices};
    use crate::cache::{BlendJoint, JointCache};
    use crate::kernels::{Out, Rows, portable};
    use crate::lanes::{Block, NormalBlock};
    use crate::lbs_groups::LbsGroups;

    use crate::kernels::{avx2, avx512};
    use crate::lbs_groups::Lanes;

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn rigid_n(c: &JointCache, r: &Rows, s: usize, e: usize, o: &Out) {
        // SAFETY: forwarded contract; `dominant` has one joint per vertex.
        unsafe { avx2::rigid_normals(c, r, r.dominant, s, e, o) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn lbs1_n(c: &JointCache, r: &Rows, s: usize, e: usize, o: &Out) {
        // SAFETY: forwarded contract; with one influence the rows hold one
        // joint per vertex, and its weight is exactly 1.
        unsafe { avx2::rigid_normals(c, r, r.joints, s, e, o) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn lbs<const K: usize>(c: &JointCache, r: &Rows, s: usize, e: usize, o: &Out) {
        // SAFETY: forwarded contract.
        unsafe { avx2::lbs_k::<K>(&c.skin, r, s, e, o) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn lbs512<const K: usize>(c: &JointCache, r: &Rows, s: usize, e: usize, o: &Out) {
        // SAFETY: forwarded contract.
        unsafe { avx512::lbs_k::<K>(&c.skin, r, s, e, o) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn dqs<const K: usize>(c: &JointCache, r: &Rows, s: usize, e: usize, o: &Out) {
        // SAFETY: forwarded contract.
        unsafe { avx2::dqs_k_for::<K>(c, r, s, e, o) }
    }

    /// A grouped task's joints, blocks and (if `normals`) normal blocks.
    fn task_parts(
        g: &LbsGroups,
        t: (u32, u32, u32),
        normals: bool,
    ) -> (&[u16; 4], &[Lanes], Option<&[NormalBlock]>) {
        let (group, s, e) = (t.0 as usize, t.1 as usize, t.2 as usize);
        (
            &g.groups()[group].joints,
            g.block_rows(s, e),
            normals.then(|| &g.normal_blocks()[s..e]),
        )
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn lbs_group(
        c: &JointCache,
        g: &LbsGroups,
        _: &[Lanes],
        t: (u32, u32, u32),
        n: bool,
        o: &Out,
    ) {
        let (joints, blocks, nblocks) = task_parts(g, t, n);
        // SAFETY: forwarded contract; a task's blocks are distinct vertices.
        unsafe { avx2::lbs_group(&c.skin, g.stride(), joints, blocks, nblocks, o) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn dqs_group(
        c: &JointCache,
        g: &LbsGroups,
        _: &[Lanes],
        t: (u32, u32, u32),
        n: bool,
        o: &Out,
    ) {
        let (joints, blocks, nblocks) = task_parts(g, t, n);
        // SAFETY: forwarded contract; a task's blocks are distinct vertices.
        unsafe { avx2::dqs_group(c, g.stride(), joints, blocks, nblocks, o) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety"); `centers` are the groups' center lanes.
    unsafe fn cor_group(
        c: &JointCache,
        g: &LbsGroups,
        centers: &[Lanes],
        t: (u32, u32, u32),
        n: bool,
        o: &Out,
    ) {
        let (joints, blocks, nblocks) = task_parts(g, t, n);
        let rows = avx2::CENTER_ROWS;
        let centers = &centers[t.1 as usize * rows..t.2 as usize * rows];
        // SAFETY: forwarded contract; a task's blocks are distinct vertices.
        unsafe { avx2::cor_group(c, g.stride(), joints, blocks, centers, nblocks, o) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn quantised(
        c: &JointCache,
        g: &LbsGroups,
        t: (u32, u32, u32),
        n: bool,
        q: &avx2::QuantOut,
    ) {
        let (joints, blocks, nblocks) = task_parts(g, t, n);
        // SAFETY: forwarded contract.
        unsafe { avx2::lbs_group_quantised(&c.skin, g.stride(), joints, blocks, nblocks, q) }
    }

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn blocks(bj: &BlendJoint, b: &[Block], n: Option<&[NormalBlock]>, o: &Out) {
        // A stretched joint takes the portable two-phase code.
        if bj.stretch.is_some() {
            // SAFETY: forwarded contract.
            return unsafe { portable::blend(bj, b, n, o) };
        }
        // SAFETY: forwarded contract; block indices are distinct.
        unsafe { avx2::blend(bj, b, n, o) }
    }

    macro_rules! lbs_rows {
        ($pos:ident, $pos_name:literal) => {
            [
                [
                    skin($pos::<1>, $pos_name),
                    with_normal_matrices(lbs1_n, "avx2/lbs1_normals"),
                ],
                [
                    skin($pos::<2>, $pos_name),
                    skin(lbs::<2>, "avx2/lbs_normals_soa"),
                ],
                [
                    skin($pos::<3>, $pos_name),
                    skin(lbs::<3>, "avx2/lbs_normals_soa"),
                ],
                [
                    skin($pos::<4>, $pos_name),
                    skin(lbs::<4>, "avx2/lbs_normals_soa"),
                ],
            ]
        };
    }

    const RIGID: [[RangeKernel; 2]; 4] = [[
        skin(avx2::rigid, "avx2/rigid"),
        with_normal_matrices(rigid_n, "avx2/rigid_normals"),
    ]; 4];

    const DQS: [[RangeKernel; 2]; 4] = [
        [skin(dqs::<1>, "avx2/dqs"), skin(dqs::<1>, "avx2/dqs")],
        [skin(dqs::<2>, "avx2/dqs"), skin(dqs::<2>, "avx2/dqs")],
        [skin(dqs::<3>, "avx2/dqs"), skin(dqs::<3>, "avx2/dqs")],
        [skin(dqs::<4>, "avx2/dqs"), skin(dqs::<4>, "avx2/dqs")],
    ];

    /// # Safety
    /// The contract of the kernel it forwards to (the `avx2` module doc,
    /// "Safety").
    unsafe fn cor<const K: usize>(c: &JointCache, r: &Rows, s: usize, e: usize, o: &Out) {
        // SAFETY: forwarded contract; `deform_into` fills `centers` for `cor`.
        unsafe { avx2::cor_k::<K>(c, r, s, e, o) }
    }

    const COR: [[RangeKernel; 2]; 4] = [
        [skin(cor::<1>, "avx2/cor"), skin(cor::<1>, "avx2/cor")],
        [skin(cor::<2>, "avx2/cor"), skin(cor::<2>, "avx2/cor")],
        [skin(cor::<3>, "avx2/cor"), skin(cor::<3>, "avx2/cor")],
        [skin(cor::<4>, "avx2/cor"), skin(cor::<4>, "avx2/cor")],
    ];

    pub(super) static AVX2: KernelSet = KernelSet {
        range: [RIGID, lbs_rows!(lbs, "avx2/lbs"), DQS, COR],
        group: [Some(lbs_group), Some(dqs_group), Some(cor_group)],
        group_names: ["avx2/lbs_group", "avx2/dqs_group", "avx2/cor_group"],
        blocks,
        axpy: avx2::axpy,
        axpy_i16: avx2::axpy_i16,
        quantised: Some(quantised),
    };

    pub(super) static AVX512: KernelSet = KernelSet {
        range: [RIGID, lbs_rows!(lbs512, "avx512/lbs"), DQS, COR],
        group: [Some(lbs_group), Some(dqs_group), Some(cor_group)],
        group_names: ["avx2/lbs_group", "avx2/dqs_group", "avx2/cor_group"],
        blocks,
        axpy: avx2::axpy,
        axpy_i16: avx512::axpy_i16,
        quantised: Some(quantised),
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every backend's accumulations agree with the portable references
    /// (to FMA's rounding), at lengths with and without a tail.
    #[test]
    fn accumulations_match_their_references() {
        for backend in Backend::ALL.into_iter().filter(|b| b.is_supported()) {
            let set = KernelSet::of(backend);
            for n in [0, 1, 7, 8, 15, 16, 17, 33, 1536, 1541] {
                let x: Vec<f32> = (0..n)
                    .map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.01)
                    .collect();
                let q: Vec<i16> = (0..n).map(|i| ((i * 7919) % 65535) as i16).collect();
                let y0: Vec<f32> = (0..n).map(|i| (i as f32).sin()).collect();
                let (mut a, mut b) = (y0.clone(), y0.clone());
                let (mut c, mut d) = (y0.clone(), y0.clone());
                // SAFETY: the set is this CPU's (filtered above).
                unsafe {
                    (set.axpy)(0.37, &x, &mut a);
                    portable::axpy(0.37, &x, &mut b);
                    (set.axpy_i16)(3e-6, &q, &mut c);
                    portable::axpy_i16(3e-6, &q, &mut d);
                }
                for i in 0..n {
                    // The sums written out in f64, then each kernel and its
                    // reference against them.
                    let sin = (i as f32).sin() as f64;
                    let want_a = sin + 0.37f32 as f64 * x[i] as f64;
                    let want_c = sin + 3e-6f32 as f64 * q[i] as f64;
                    for (got, want, what) in
                        [(a[i], want_a, "axpy"), (b[i], want_a, "portable axpy")]
                            .into_iter()
                            .chain([
                                (c[i], want_c, "axpy_i16"),
                                (d[i], want_c, "portable axpy_i16"),
                            ])
                    {
                        let err = (got as f64 - want).abs();
                        assert!(err <= 2e-7, "{backend:?} {what} n={n} [{i}]: off by {err}");
                    }
                }
            }
        }
    }
}
