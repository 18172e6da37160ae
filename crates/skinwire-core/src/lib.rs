//! The skinning core: pure code, no I/O, no HTTP, no JSON, no files.
//!
//! It works on validated data: a [`Skeleton`], a [`Pose`], per-vertex
//! [`Influences`] and bind-space vertices ([`SkinnedMesh`]), and writes a
//! [`Frame`]. skinwire's service reaches it through one frame pipeline
//! (`skinwire_service::pipeline`); a game loop calls [`deform`] directly.
//!
//! ## Semantics
//! - **Forward kinematics.** `F(j) = F(p(j))·L(j)` in one pass in joint
//!   order; skinning matrices `S(j) = F(j)·IBM(j)` ([`JointCache::pose`]).
//! - **Rigid** (paper §2): `v' = S(d) v`, `d` the vertex's dominant joint.
//! - **Vertex blending / LBS** (paper §2): `v' = Σ wᵢ S(jᵢ) v`, any number of
//!   influences, with a fixed-width fast path for up to four.
//! - **Bones blending** (paper §3): a vertex bound to `j` with parameter `t`
//!   gets `S(p) · pow(S(p)^-1 S(j), t) · v`, `p = p(j)` (`S(p) = I` at a root).
//!   `pow(M, t)` rotates by `t·φ` about the axis of `M` through `j`'s bind
//!   position; a translation of `M` that rotation does not explain is
//!   interpolated as a screw (screw-linear interpolation). For consistent
//!   rigs this equals the paper's `F(p(j)) R(j) T(j)^t A(j)^-1`. A
//!   non-rigid `M` is split by polar decomposition and its stretch is
//!   interpolated linearly about the pivot ([`cache::BlendJoint`]).
//!   Unbound vertices keep LBS (a hybrid, as in the paper's application).
//! - **Dual quaternion skinning** (Kavan et al. 2007): see [`dual_quat`].
//! - **Normals.** LBS and rigid use the normal matrix (inverse transpose, up
//!   to a positive factor) of the (blended) matrix; bones blending and DQS
//!   rotate by the vertex's own rotation. All are renormalised.
//!
//! ## Speed
//! [`deform`] allocates nothing once the [`JointCache`] and [`Frame`] exist
//! and the cache has seen one frame of the method. Meshes of
//! [`PARALLEL_THRESHOLD`] vertices or more are split across rayon's threads;
//! every vertex is computed by the same instructions whatever the split, so
//! single- and multi-threaded results are bit-identical.
//! A plain scalar implementation of every method lives in [`reference`];
//! tests compare the fast kernels against it.

pub mod bindings;
pub mod bones_blending;
pub mod cache;
pub mod cancel;
pub mod centers;
pub mod clip;
pub mod curvature;
pub mod dual_quat;
pub mod error;
pub mod hits;
pub mod kernels;
pub mod lanes;
pub mod layer;
pub mod lbs_groups;
pub mod mesh;
pub mod method;
pub mod morph;
mod morph_compact;
mod morph_pass;
mod morph_refine;
pub mod path;
pub mod pose;
pub mod quality;
pub mod reference;
pub mod rotation;
pub mod skeleton;
pub mod subdivision;

use glam::Vec3;
use rayon::prelude::*;

pub use bindings::Influences;
pub use bones_blending::{
    BindingMode, BonesBlendingBinding, BonesBlendingConfig, JointConfig, TCurve,
};
pub use cache::JointCache;
pub use cancel::{Cancel, Cancelled};
pub use error::{QuatError, SkinError};
pub use kernels::Backend;
pub use mesh::SkinnedMesh;
pub use method::{Method, MethodKind};
pub use morph::{MorphTargets, SparseTarget};
pub use morph_compact::DELTA_TOLERANCE;
pub use path::{LbsPath, SetLayout};
pub use pose::{Pose, UnitQuat};
pub use skeleton::{JointIndex, Skeleton, Transform};

use kernels::table::{BlocksFn, GroupFn, KernelSet, Prep, RangeKernel};
use kernels::{Out, Rows, portable};
use lanes::{LANES, VERTICES_PER_TASK};
use lbs_groups::{Lanes, LbsGroups};

/// Meshes with at least this many vertices are deformed on all threads.
/// Below it, one task of ~30 µs beats the cost of waking other threads, and
/// the service gains more from running requests side by side.
pub const PARALLEL_THRESHOLD: usize = 32 * 1024;

/// Deformed vertices: positions, and normals when asked for, in the mesh's
/// vertex order. Allocated once per rig and reused.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    with_normals: bool,
}

impl Frame {
    /// A frame for `vertex_count` vertices, with room for normals if `normals`.
    pub fn new(vertex_count: usize, normals: bool) -> Self {
        Self {
            positions: vec![[0.0; 3]; vertex_count],
            normals: if normals {
                vec![[0.0; 3]; vertex_count]
            } else {
                Vec::new()
            },
            with_normals: normals,
        }
    }

    /// A frame holding these vertices (for encoders and their tests).
    pub fn from_vertices(positions: Vec<[f32; 3]>, normals: Option<Vec<[f32; 3]>>) -> Self {
        let with_normals = normals.is_some();
        let normals = normals.unwrap_or_default();
        assert!(
            !with_normals || normals.len() == positions.len(),
            "one normal per position"
        );
        Self {
            positions,
            normals,
            with_normals,
        }
    }

    /// Deformed positions.
    pub fn positions(&self) -> &[[f32; 3]] {
        &self.positions
    }

    /// Deformed unit normals, if the frame carries them.
    pub fn normals(&self) -> Option<&[[f32; 3]]> {
        self.with_normals.then_some(&self.normals[..])
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Resizes for another vertex count or normal choice, reusing memory.
    pub fn reshape(&mut self, vertex_count: usize, normals: bool) {
        self.positions.resize(vertex_count, [0.0; 3]);
        self.normals
            .resize(if normals { vertex_count } else { 0 }, [0.0; 3]);
        self.with_normals = normals;
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        (self.positions.capacity() + self.normals.capacity()) * 12
    }
}

/// Whether to split the work across threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Threads {
    /// All of rayon's threads at or above [`PARALLEL_THRESHOLD`] vertices.
    #[default]
    Auto,
    /// The calling thread only.
    Single,
}

/// How [`deform_with`] runs: threads, kernel set and LBS path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeformOptions {
    /// Threading.
    pub threads: Threads,
    /// Kernel set; must be supported by the CPU.
    pub backend: Backend,
    /// The LBS path; `None` takes the mesh's own choice
    /// ([`SkinnedMesh::lbs_path_for`]). For tests and measurements.
    pub path: Option<LbsPath>,
}

impl Default for DeformOptions {
    fn default() -> Self {
        Self {
            threads: Threads::Auto,
            backend: Backend::detect(),
            path: None,
        }
    }
}

/// Deforms `mesh` into `frame` by `method` at `pose`, with the default options.
pub fn deform(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    cache: &mut JointCache,
    frame: &mut Frame,
) -> Result<(), SkinError> {
    deform_with(mesh, pose, method, cache, frame, DeformOptions::default())
}

/// [`deform`] with explicit threading and kernel choice.
pub fn deform_with(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    cache: &mut JointCache,
    frame: &mut Frame,
    options: DeformOptions,
) -> Result<(), SkinError> {
    let normals = if frame.with_normals {
        Some(&mut frame.normals[..])
    } else {
        None
    };
    deform_into(
        mesh,
        pose,
        method,
        cache,
        &mut frame.positions,
        normals,
        options,
    )
}

/// The kernel [`deform_with`] runs for `kind` on `mesh` with or without
/// normals, as `backend/kernel` (for the bench and `skinwire inspect`).
/// DQS and `cor` run grouped only on frames whose dual quaternions need
/// no sign test; this names the kernel of such a frame.
pub fn kernel_name(
    mesh: &SkinnedMesh,
    kind: MethodKind,
    normals: bool,
    options: DeformOptions,
) -> &'static str {
    let grouped = options.path.unwrap_or(mesh.lbs_path_for(normals)) == LbsPath::Grouped;
    KernelSet::of(options.backend).name(kind, mesh.influences().stride(), normals, grouped)
}

/// Whether a frame of `kind` may take the grouped kernel, known once the
/// cache holds the frame: LBS always; DQS only sign-free and without
/// stretch (its stretch is a per-vertex matrix); `cor` sign-free (a
/// group's joints are in ascending order, not heaviest first, the same
/// blend only when no pair flips; its matrices carry any stretch).
fn grouped_applies(kind: MethodKind, cache: &JointCache) -> bool {
    match kind {
        MethodKind::Lbs => true,
        MethodKind::Dqs => !cache.any_stretch && cache.dq_sign_free,
        MethodKind::Cor => cache.dq_sign_free,
        MethodKind::Rigid | MethodKind::BonesBlending => false,
    }
}

/// Deforms into caller-provided arrays: `positions`, and `normals` when
/// given, one entry per vertex. This lets an encoder hand out the arrays of
/// its own output buffer (the service writes frames straight into the
/// bytes it sends). Every entry is written.
///
/// In three steps, as ozz-animation's skinning job: validate the arrays
/// against the mesh, prepare the joint cache for the kernel chosen once
/// from the table, then run the frame's path (bones blending, grouped by
/// joint set, or per vertex), in parallel where it pays.
pub fn deform_into(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    cache: &mut JointCache,
    positions: &mut [[f32; 3]],
    out_normals: Option<&mut [[f32; 3]]>,
    options: DeformOptions,
) -> Result<(), SkinError> {
    let normals = check_outputs(mesh, positions, out_normals.as_deref())?;
    // Morph targets at the pose's weights (none given: none applied).
    let morph_targets = mesh
        .morph_targets()
        .filter(|_| !pose.morph_weights().is_empty());
    if let Some(t) = morph_targets {
        t.check_weights(pose.morph_weights())?;
    }
    let want_normals = normals.is_some();
    let skel = mesh.skeleton();
    cache.pose(skel, pose)?;
    let infl = mesh.influences();
    let (joints, weights) = infl.rows();
    let rows = Rows {
        positions: mesh.positions(),
        normals,
        stride: infl.stride(),
        joints,
        weights,
        dominant: infl.dominant_slice(),
        centers: match method {
            Method::Cor => mesh.centers().ok_or(SkinError::NoCenters)?.rows(),
            _ => &[],
        },
    };
    let table = KernelSet::of(options.backend);
    let kind = method.kind();
    let per_vertex = table.range(kind, infl.stride(), want_normals);
    prepare(cache, mesh, method, per_vertex.prep)?;
    let morph_kernel = morph_targets.map(|t| table.range(kind, t.stride(), want_normals));
    if morph_kernel.is_some_and(|k| k.prep == Prep::NormalMatrices) {
        cache.prepare_normals();
    }
    // Out of the cache for the frame, so that the cache can be read while
    // the scratch is written (moving a `Vec` does not allocate).
    let mut morph_scratch = std::mem::take(&mut cache.morph);
    let cache_mut = cache;
    let cache = &*cache_mut;
    // The grouped path where the mesh's layout chose it (`path`) and the
    // backend has it; DQS only on sign-free frames (known now that the
    // cache has the frame's dual quaternions).
    let grouped = (options.path.unwrap_or(mesh.lbs_path_for(want_normals)) == LbsPath::Grouped)
        .then(|| table.group(kind))
        .flatten()
        .filter(|_| grouped_applies(kind, cache));
    let mut no_normals: [[f32; 3]; 0] = [];
    let out = Out::new(positions, out_normals.unwrap_or(&mut no_normals));
    let job = Job {
        cache,
        rows,
        infl,
        out: &out,
        kind,
        per_vertex,
        parallel: options.threads == Threads::Auto
            && mesh.vertex_count() >= PARALLEL_THRESHOLD
            && rayon::current_num_threads() > 1,
    };
    match (method, grouped) {
        (Method::BonesBlending(binding), _) => job.bones_blending(binding, table.blocks),
        (_, Some(group)) => job.grouped(
            mesh.lbs_groups(),
            // `cor` frames reach here only with centers (`rows` above).
            (kind == MethodKind::Cor)
                .then(|| mesh.center_lanes())
                .flatten()
                .unwrap_or(&[]),
            group,
        ),
        (_, None) => job.per_vertex(),
    }
    if let (Some(targets), Some(kernel)) = (morph_targets, morph_kernel) {
        let mut m = morph_pass::Morph {
            targets,
            weights: pose.morph_weights(),
            scratch: &mut morph_scratch,
        };
        let fix = |infl: &Influences,
                   rows: &Rows<'_>,
                   which: &mut dyn Iterator<Item = usize>,
                   o: &Out| { fix_wide(kind, cache, infl, rows, which, o) };
        let pass = morph_pass::Pass {
            axpy: morph_pass::Axpy {
                exact: table.axpy,
                compact: table.axpy_i16,
            },
            fix_wide: (kind != MethodKind::Rigid).then_some(&fix as morph_pass::FixWide<'_>),
            cache,
            kernel,
            binding: match method {
                Method::BonesBlending(b) => Some(b as &(dyn morph_pass::BoundLanes + Sync)),
                _ => None,
            },
            centers: mesh.moved_centers(),
            normals: want_normals,
            parallel: job.parallel,
        };
        // SAFETY: after the frame's parallel passes; the kernels are from
        // this CPU's table and the cache was prepared for them.
        unsafe { m.skin_touched(&pass, &out) };
    }
    cache_mut.morph = morph_scratch;
    Ok(())
}

/// Checks the output arrays against the mesh; the bind normals when
/// normals are wanted.
fn check_outputs<'m>(
    mesh: &'m SkinnedMesh,
    positions: &[[f32; 3]],
    out_normals: Option<&[[f32; 3]]>,
) -> Result<Option<&'m [[f32; 3]]>, SkinError> {
    let n = mesh.vertex_count();
    frame_fits(positions.len(), n)?;
    let Some(o) = out_normals else {
        return Ok(None);
    };
    frame_fits(o.len(), n)?;
    mesh.normals().map(Some).ok_or(SkinError::NoNormals)
}

/// Fills what the frame's kernels read beyond the skinning matrices: dual
/// quaternions, the bones-blending joints (after checking the binding is
/// this mesh's), normal matrices.
fn prepare(
    cache: &mut JointCache,
    mesh: &SkinnedMesh,
    method: Method<'_>,
    prep: Prep,
) -> Result<(), SkinError> {
    let skel = mesh.skeleton();
    match method {
        // `cor` reads each joint's rotation, the dual quaternions' real part.
        Method::Dqs => {
            cache.prepare_dqs(skel, mesh.influences().pairs(), "dual quaternion skinning")?
        }
        Method::Cor => cache.prepare_dqs(skel, mesh.influences().pairs(), "centers of rotation")?,
        Method::BonesBlending(b) => {
            let mismatch = |got, expected, unit| SkinError::Mismatch {
                what: "bones-blending binding",
                got,
                expected,
                unit,
            };
            let n = mesh.vertex_count();
            if b.vertex_count() != n {
                return Err(mismatch(b.vertex_count(), n, "vertices"));
            }
            if b.joint_count() != skel.len() {
                return Err(mismatch(b.joint_count(), skel.len(), "joints"));
            }
            cache.prepare_blend(skel, b)?;
        }
        _ => {}
    }
    if prep == Prep::NormalMatrices {
        cache.prepare_normals();
    }
    Ok(())
}

/// One frame's work, validated and prepared: what every path reads.
///
/// SAFETY (every kernel call through it): the kernels came from
/// `KernelSet::of`, so the CPU runs their instructions; the cache was
/// prepared as the kernel's `prep` says (`prepare`); each task's range or
/// blocks are vertices of this mesh written by that task alone; joints
/// were validated when the influences were built.
struct Job<'a, 'f> {
    cache: &'a JointCache,
    rows: Rows<'a>,
    infl: &'a Influences,
    out: &'a Out<'f>,
    kind: MethodKind,
    per_vertex: RangeKernel,
    parallel: bool,
}

impl Job<'_, '_> {
    /// The per-vertex kernel over `start..end`, one task's range.
    fn range(&self, start: usize, end: usize) {
        // SAFETY: the type's contract; `start..end` is one task's range.
        unsafe { (self.per_vertex.run)(self.cache, &self.rows, start, end, self.out) }
    }

    /// Vertices past four influences, with every influence, after the
    /// parallel passes (on the calling thread).
    fn fix_wide(&self, which: impl Iterator<Item = usize>) {
        fix_wide(
            self.kind, self.cache, self.infl, &self.rows, which, self.out,
        );
    }

    /// Every vertex with the per-vertex kernel.
    fn per_vertex(&self) {
        let n = self.rows.positions.len();
        if self.parallel {
            (0..n.div_ceil(VERTICES_PER_TASK))
                .into_par_iter()
                .for_each(|t| {
                    self.range(t * VERTICES_PER_TASK, ((t + 1) * VERTICES_PER_TASK).min(n))
                });
        } else {
            self.range(0, n);
        }
        if self.kind != MethodKind::Rigid {
            self.fix_wide(0..self.infl.wide_vertices().len());
        }
    }

    /// Grouped by joint set: eight vertices per step with the group's
    /// matrices (or dual quaternions) broadcast (see `lbs_groups`).
    fn grouped(&self, groups: &LbsGroups, centers: &[Lanes], group: GroupFn) {
        let normals = self.rows.normals.is_some();
        // SAFETY: the type's contract; a task's blocks are distinct vertices.
        let task = |&t: &(u32, u32, u32)| unsafe {
            group(self.cache, groups, centers, t, normals, self.out)
        };
        if self.parallel {
            (0..groups.region_count())
                .into_par_iter()
                .for_each(|r| groups.region(r).iter().for_each(task));
        } else {
            groups.tasks().iter().for_each(task);
        }
        self.fix_wide(0..self.infl.wide_vertices().len());
    }

    /// Bones blending: the LBS runs of vertices outside any blend zone with
    /// the per-vertex kernel, each joint's blocks with the blocks kernel.
    fn bones_blending(&self, binding: &BonesBlendingBinding, blocks_kernel: BlocksFn) {
        let block_task = |&(g, s, e): &(u32, u32, u32)| {
            let bj = &self.cache.blend[g as usize];
            let blocks = &binding.blocks()[s as usize..e as usize];
            let nblocks = self
                .rows
                .normals
                .map(|_| &binding.normal_blocks()[s as usize..e as usize]);
            // SAFETY: the type's contract; a joint's blocks are distinct vertices.
            unsafe { blocks_kernel(bj, blocks, nblocks, self.out) };
        };
        if self.parallel {
            binding
                .lbs_runs()
                .par_iter()
                .for_each(|&(s, e)| self.range(s as usize, e as usize));
            binding.tasks().par_iter().for_each(block_task);
        } else {
            binding
                .lbs_runs()
                .iter()
                .for_each(|&(s, e)| self.range(s as usize, e as usize));
            binding.tasks().iter().for_each(block_task);
        }
        self.fix_wide(binding.lbs_wide().iter().map(|&i| i as usize));
    }
}

/// An output array of `got` vertices for a mesh of `n`.
fn frame_fits(got: usize, n: usize) -> Result<(), SkinError> {
    if got == n {
        return Ok(());
    }
    Err(SkinError::Mismatch {
        what: "frame",
        got,
        expected: n,
        unit: "vertices",
    })
}

/// Per-axis bounds of a frame: `(min, max)`.
pub type Bounds = ([f32; 3], [f32; 3]);

/// A frame quantised by [`deform_lbs_quantised`]: the box it was written
/// over, and the quantised range of its witness vertices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantisedFrame {
    /// The box's low corner.
    pub origin: [f32; 3],
    /// The box's size / 65535 per axis.
    pub step: [f32; 3],
    /// Per axis, the lowest and highest 16-bit value of the mesh's witness
    /// vertices (`LbsGroups::witnesses`): the frame's positions span at
    /// least `(hi − lo − 1)` steps.
    pub witness_range: ([u16; 3], [u16; 3]),
}

/// The box that holds every LBS result this frame: each group's rest box
/// moved by each of its joints (centre by the matrix, half-size by its
/// absolute values), united, and padded by a few ulps of its size for the
/// kernel's rounding. It holds them because a vertex's LBS result is a
/// convex combination of its joints' moves of it (`Influences` weights are
/// non-negative and sum to one). `None` if a skinning matrix or the box is
/// not finite.
fn lbs_box(mesh: &SkinnedMesh, cache: &JointCache) -> Option<Bounds> {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for g in mesh.lbs_groups().groups() {
        let (rmin, rmax) = g.rest_bounds;
        if rmin[0] > rmax[0] {
            continue;
        }
        let c = Vec3::from(rmin).lerp(Vec3::from(rmax), 0.5);
        let e = (Vec3::from(rmax) - Vec3::from(rmin)) * 0.5;
        for &j in &g.joints {
            let m = cache.skin[j as usize].0;
            // `min`/`max` below would skip a NaN: refuse it here.
            if !m.is_finite() {
                return None;
            }
            let centre = m.transform_point3(c);
            let half = glam::Mat3::from_mat4(m).abs() * e;
            for a in 0..3 {
                lo[a] = lo[a].min(centre[a] - half[a]);
                hi[a] = hi[a].max(centre[a] + half[a]);
            }
        }
    }
    let pad = 1e-5 * (0..3).fold(0f32, |m, a| m.max(lo[a].abs()).max(hi[a].abs()));
    let out = (lo.map(|x| x - pad), hi.map(|x| x + pad));
    out.0
        .iter()
        .chain(&out.1)
        .all(|v| v.is_finite())
        .then_some(out)
}

/// LBS straight into 16-bit positions, without writing the frame as
/// floats: over the box of `lbs_box`, per axis `q = trunc(clamp((p −
/// origin)/step + 0.5, 0, 65535))`, the arrays of the `q16` wire layout,
/// bit for bit what quantising [`deform_into`]'s floats over that box gives.
/// With `normals`, the normals too, as the wire's snorm16 (`round(n·32767)`
/// half away from zero, the i16's bits), bit for bit likewise. One thread.
///
/// Every position is inside the box by construction, so no vertex is
/// bounded one by one; the caller judges the box's precision from
/// [`QuantisedFrame::witness_range`] (a loose box on an odd pose: quantise
/// floats over their own bounds instead).
///
/// Returns `Ok(None)` where this path does not apply: no AVX2, vertices
/// with more influences than the fixed rows hold, a box that is not
/// finite, or (with normals) skinning matrices so large that the normals'
/// cofactors could overflow. The caller then deforms into floats.
pub fn deform_lbs_quantised(
    mesh: &SkinnedMesh,
    pose: &Pose,
    cache: &mut JointCache,
    backend: Backend,
    out: &mut [[u16; 3]],
    mut normals: Option<&mut [[u16; 3]]>,
) -> Result<Option<QuantisedFrame>, SkinError> {
    let n = mesh.vertex_count();
    frame_fits(out.len(), n)?;
    if let Some(o) = &normals {
        frame_fits(o.len(), n)?;
        if mesh.normals().is_none() {
            return Err(SkinError::NoNormals);
        }
    }
    // It is the grouped path's kernel: a mesh that takes the per-vertex
    // path deforms into floats and is quantised from those instead, as
    // does a morphed frame (its vertices leave the joints' rest boxes).
    let morphed = mesh.morph_targets().is_some() && pose.morph_weights().iter().any(|w| *w != 0.0);
    #[cfg(target_arch = "x86_64")]
    if let Some(kernel) = KernelSet::of(backend).quantised
        && !morphed
        && mesh.lbs_path_for(normals.is_some()) == LbsPath::Grouped
        && mesh.influences().wide_vertices().is_empty()
        && n > 0
    {
        cache.pose(mesh.skeleton(), pose)?;
        let Some((origin, top)) = lbs_box(mesh, cache) else {
            return Ok(None);
        };
        let step: [f32; 3] = std::array::from_fn(|a| (top[a] - origin[a]) / 65535.0);
        if !step.iter().all(|v| v.is_finite()) {
            return Ok(None);
        }
        // A normal's square length is a sum of squared 2×2 cofactors: with
        // matrix entries under 1e9 it stays below f32's range, so none is
        // infinite or NaN (zero ones stay zero).
        if normals.is_some()
            && cache
                .skin
                .iter()
                .any(|m| m.0.to_cols_array().iter().any(|v| v.abs() >= 1e9))
        {
            return Ok(None);
        }
        let groups = mesh.lbs_groups();
        let q = kernels::avx2::QuantOut {
            ptr: out.as_mut_ptr(),
            nrm: normals
                .as_deref_mut()
                .map_or(std::ptr::null_mut(), |o| o.as_mut_ptr()),
            len: n,
            origin,
            scale: step.map(|s| if s > 0.0 { 1.0 / s } else { 0.0 }),
        };
        let with_normals = normals.is_some();
        for &task in groups.tasks() {
            // SAFETY: the table came from `KernelSet::of`, so the CPU runs
            // it; every block index is a distinct vertex of this mesh (below
            // `n`); joints were validated; `q.nrm` has `n` records when
            // normals were asked for.
            unsafe { kernel(cache, groups, task, with_normals, &q) };
        }
        let mut range = ([u16::MAX; 3], [0u16; 3]);
        for &w in groups.witnesses() {
            let v = out[w as usize];
            range.0 = std::array::from_fn(|a| range.0[a].min(v[a]));
            range.1 = std::array::from_fn(|a| range.1[a].max(v[a]));
        }
        return Ok(Some(QuantisedFrame {
            origin,
            step,
            witness_range: range,
        }));
    }
    let _ = (pose, cache, backend, normals, morphed);
    Ok(None)
}

/// The morph pass skins a bound vertex again with its lane's joint and `t`
/// (here, at the root, because `morph` may not know `bones_blending`).
impl morph_pass::BoundLanes for BonesBlendingBinding {
    fn group_count(&self) -> usize {
        self.groups().len()
    }

    fn group_blocks(&self, g: usize) -> &[lanes::Block] {
        let group = &self.groups()[g];
        &self.blocks()[group.start as usize..group.end as usize]
    }
}

/// Recomputes the vertices with more influences than the fixed row holds.
pub(crate) fn fix_wide(
    kind: MethodKind,
    cache: &JointCache,
    infl: &Influences,
    rows: &Rows,
    which: impl Iterator<Item = usize>,
    out: &Out,
) {
    for i in which {
        let v = infl.wide_vertices()[i] as usize;
        let (j, w) = infl.wide(i);
        let p = &rows.positions[v];
        let n = rows.normals.map(|ns| &ns[v]);
        let (pos, nrm) = match kind {
            MethodKind::Dqs => portable::dqs_vertex(cache, j, w, p, n),
            MethodKind::Cor => portable::cor_vertex(cache, j, w, p, n, &rows.centers[v]),
            _ => portable::lbs_vertex(&cache.skin, j, w, p, n),
        };
        // SAFETY: runs after the parallel passes, by one task per index:
        // the frame's own fix on the calling thread, or a morph-pass chunk
        // over its own moved vertices (`which` holds each index once).
        unsafe { out.write(v, pos, n.map(|_| nrm)) };
    }
}

const _: () = assert!(VERTICES_PER_TASK.is_multiple_of(LANES));
