//! Bones blending (paper §3): each bound vertex follows one joint `j` and
//! receives only part `t` of its motion relative to the parent `p`:
//! `v' = S(p) · pow(S(p)^-1 S(j), t) · v`.
//!
//! This module turns a configuration into a [`BonesBlendingBinding`]: which
//! vertices are bound to which joint with which `t`, laid out for the
//! kernels. The per-frame part (the axis and angle of `S(p)^-1 S(j)`, the
//! paper's §4 cache) lives in [`super::cache`].
//!
//! ## Bindings
//! - **Geometric** (paper §3, "Parameter tuning"). For joint `j` with child
//!   `k`, `n̂` is the unit bind-space direction from `j` to `k` and
//!   `t' = ⟨v − pos_j, n̂⟩`, `t = clamp((t' − t_min)/(t_max − t_min), 0, 1)`.
//!   A vertex whose dominant joint is `j` or `p(j)` and whose `t' ≥ t_min` is
//!   bound to `j`; one that qualifies for several joints goes to the deepest.
//! - **Weights.** A vertex whose two largest weights are on a parent `p` and
//!   its child `j` is bound to `j` with `t = w_j / (w_p + w_j)`.
//! - **Explicit** per-vertex `(joint, t)` lists, for editors and tests.
//!
//! Every vertex that is not bound keeps vertex blending: bones blending runs
//! only at the enabled joints, LBS everywhere else (the paper's fencing
//! application, with bones blending on the right arm only).
//!
//! ## Defaults for `t_min` and `t_max` (geometric)
//! When the configuration leaves them out:
//! 1. **From the weight region:** over the vertices whose two largest weights
//!    are on `p(j)` and `j` (the region the rig's author blended), `t_min` and
//!    `t_max` are the smallest and largest `t'`. This reproduces the author's
//!    intended blend width.
//! 2. **From bone lengths**, when no such vertex exists (or the region is
//!    flat): with `L = min(|pos_k − pos_j|, |pos_j − pos_p|)` (the parent term
//!    is dropped at a root), `t_min = −L/4` and `t_max = +L/4`: a blend half a
//!    short bone wide, centred on the joint, which never reaches the next
//!    joint on either side.
//!
//! ## Non-linear `t` (paper §5, future work)
//! Per joint, `t_curve` is `linear` (the paper) or `smoothstep`
//! (`3t² − 2t³`). A linear `t` has a kink at `t_min` and `t_max`, where the
//! blend starts and stops abruptly, and the skin creases there; smoothstep
//! has zero slope at both ends, so the bend starts and ends smoothly.

use glam::Vec3;

use super::cancel::Cancel;
use super::error::SkinError;
use super::lanes::{Block, LANES, NormalBlock, VERTICES_PER_TASK, tasks_of};
use super::mesh::SkinnedMesh;
use super::skeleton::{JointIndex, Skeleton};

/// How `t` is shaped after clamping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TCurve {
    /// `t` as is: the paper.
    #[default]
    Linear,
    /// `3t² − 2t³`: zero slope at both ends of the blend region.
    Smoothstep,
}

impl TCurve {
    /// Applies the curve to a `t` in `[0, 1]`.
    #[inline]
    pub fn apply(self, t: f32) -> f32 {
        match self {
            TCurve::Linear => t,
            TCurve::Smoothstep => t * t * (3.0 - 2.0 * t),
        }
    }

    /// The name used in configurations.
    pub fn as_str(self) -> &'static str {
        match self {
            TCurve::Linear => "linear",
            TCurve::Smoothstep => "smoothstep",
        }
    }
}

/// Which rule binds vertices to bones-blending joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BindingMode {
    /// Distance along the bone (paper §3).
    Geometric,
    /// The ratio of the parent's and the child's LBS weights.
    #[default]
    Weights,
}

impl BindingMode {
    /// The name used in configurations.
    pub fn as_str(self) -> &'static str {
        match self {
            BindingMode::Geometric => "geometric",
            BindingMode::Weights => "weights",
        }
    }
}

/// One joint's entry in a configuration, resolved against a skeleton.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointConfig {
    /// The bones-blending joint `j`.
    pub joint: JointIndex,
    /// `t'` below which only the parent's motion applies (geometric only).
    pub t_min: Option<f32>,
    /// `t'` above which all of `j`'s motion applies (geometric only).
    pub t_max: Option<f32>,
    /// The child `k` that gives the bone direction (geometric only).
    pub child: Option<JointIndex>,
    /// How `t` is shaped.
    pub curve: TCurve,
}

/// A whole configuration: a mode and the joints it enables.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BonesBlendingConfig {
    /// The binding rule.
    pub mode: BindingMode,
    /// The enabled joints. Empty with [`BindingMode::Weights`] means every
    /// parent–child pair found in the weights.
    pub joints: Vec<JointConfig>,
}

/// What a configuration entry became: the values actually used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolvedJoint {
    /// The bones-blending joint.
    pub joint: JointIndex,
    /// Its parent, `None` at a root (then `S(p)` is the identity).
    pub parent: Option<JointIndex>,
    /// The child giving the bone direction (geometric mode).
    pub child: Option<JointIndex>,
    /// Effective `t_min` (geometric mode).
    pub t_min: Option<f32>,
    /// Effective `t_max` (geometric mode).
    pub t_max: Option<f32>,
    /// The curve.
    pub curve: TCurve,
    /// How many vertices this joint binds.
    pub vertices: usize,
}

/// The vertices bound to one joint: a contiguous run of blocks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Group {
    /// The joint `j`.
    pub joint: JointIndex,
    /// Its parent `p`.
    pub parent: Option<JointIndex>,
    /// First block.
    pub start: u32,
    /// One past the last block.
    pub end: u32,
}

/// A bones-blending binding for one mesh: bound vertices grouped by joint
/// in SIMD blocks, plus the ranges of unbound vertices that keep LBS.
#[derive(Debug, Clone, PartialEq)]
pub struct BonesBlendingBinding {
    mode: BindingMode,
    vertex_count: usize,
    joint_count: usize,
    joints: Vec<ResolvedJoint>,
    groups: Vec<Group>,
    blocks: Vec<Block>,
    normal_blocks: Vec<NormalBlock>,
    /// `(group, first block, end block)` work items of at most `BLOCKS_PER_TASK`.
    tasks: Vec<(u32, u32, u32)>,
    /// Ranges of unbound vertices, split to at most `VERTICES_PER_TASK`.
    lbs_runs: Vec<(u32, u32)>,
    /// Positions in the influences' wide table of unbound wide vertices.
    lbs_wide: Vec<u32>,
    bound: usize,
}

impl BonesBlendingBinding {
    /// Binds vertices by the configuration's rule.
    pub fn build(mesh: &SkinnedMesh, config: &BonesBlendingConfig) -> Result<Self, SkinError> {
        Self::build_with(mesh, config, &Cancel::never())
    }

    /// [`BonesBlendingBinding::build`] that stops when `cancel` is set: a
    /// geometric binding visits every vertex once per configured joint.
    pub fn build_with(
        mesh: &SkinnedMesh,
        config: &BonesBlendingConfig,
        cancel: &Cancel,
    ) -> Result<Self, SkinError> {
        match config.mode {
            BindingMode::Geometric => geometric(mesh, config, cancel),
            BindingMode::Weights => from_weights(mesh, config, cancel),
        }
    }

    /// Binds explicitly: `(vertex, joint, t)` per bound vertex, `t` in
    /// `[0, 1]` (curves are not applied). A vertex may appear once.
    pub fn from_assignments(
        mesh: &SkinnedMesh,
        assignments: &[(usize, JointIndex, f32)],
    ) -> Result<Self, SkinError> {
        let skel = mesh.skeleton();
        let mut per_vertex = vec![None; mesh.vertex_count()];
        for &(v, j, t) in assignments {
            let label = || skel.label(j);
            if v >= mesh.vertex_count() {
                return Err(SkinError::BonesBlending {
                    joint: label(),
                    reason: format!("vertex {v} is out of range"),
                });
            }
            skel.index(j.get())?;
            if !(0.0..=1.0).contains(&t) {
                return Err(SkinError::BonesBlending {
                    joint: label(),
                    reason: format!("t = {t} for vertex {v} is outside [0, 1]"),
                });
            }
            if per_vertex[v].replace((j, t)).is_some() {
                return Err(SkinError::BonesBlending {
                    joint: label(),
                    reason: format!("vertex {v} is assigned twice"),
                });
            }
        }
        let mut joints: Vec<ResolvedJoint> = Vec::new();
        for (j, _) in per_vertex.iter().flatten() {
            if !joints.iter().any(|r| r.joint == *j) {
                joints.push(ResolvedJoint {
                    joint: *j,
                    parent: skel.parent(*j),
                    child: None,
                    t_min: None,
                    t_max: None,
                    curve: TCurve::Linear,
                    vertices: 0,
                });
            }
        }
        Ok(Self::assemble(
            mesh,
            BindingMode::Weights,
            joints,
            &per_vertex,
        ))
    }

    fn assemble(
        mesh: &SkinnedMesh,
        mode: BindingMode,
        mut joints: Vec<ResolvedJoint>,
        per_vertex: &[Option<(JointIndex, f32)>],
    ) -> Self {
        let skel = mesh.skeleton();
        let n = mesh.vertex_count();
        let mut by_joint: Vec<Vec<(u32, f32)>> = vec![Vec::new(); skel.len()];
        for (v, a) in per_vertex.iter().enumerate() {
            if let Some((j, t)) = a {
                by_joint[j.get()].push((v as u32, *t));
            }
        }
        let positions = mesh.positions();
        let normals = mesh.normals();
        let mut groups = Vec::new();
        let mut blocks = Vec::new();
        let mut normal_blocks = Vec::new();
        let mut tasks = Vec::new();
        for (j, members) in by_joint.iter().enumerate() {
            if members.is_empty() {
                continue;
            }
            let joint = JointIndex::from_raw(j);
            let start = blocks.len() as u32;
            for chunk in members.chunks(LANES) {
                let mut b = Block {
                    x: [0.0; LANES],
                    y: [0.0; LANES],
                    z: [0.0; LANES],
                    t: [0.0; LANES],
                    index: [u32::MAX; LANES],
                };
                let mut nb = NormalBlock {
                    x: [0.0; LANES],
                    y: [0.0; LANES],
                    z: [1.0; LANES],
                };
                for (lane, &(v, t)) in chunk.iter().enumerate() {
                    let p = positions[v as usize];
                    (b.x[lane], b.y[lane], b.z[lane]) = (p[0], p[1], p[2]);
                    b.t[lane] = t;
                    b.index[lane] = v;
                    if let Some(ns) = normals {
                        let q = ns[v as usize];
                        (nb.x[lane], nb.y[lane], nb.z[lane]) = (q[0], q[1], q[2]);
                    }
                }
                blocks.push(b);
                if normals.is_some() {
                    normal_blocks.push(nb);
                }
            }
            let end = blocks.len() as u32;
            let g = groups.len() as u32;
            tasks.extend(tasks_of(g, start, end));
            groups.push(Group {
                joint,
                parent: skel.parent(joint),
                start,
                end,
            });
            if let Some(r) = joints.iter_mut().find(|r| r.joint == joint) {
                r.vertices = members.len();
            }
        }
        let mut lbs_runs = Vec::new();
        let mut v = 0;
        while v < n {
            if per_vertex[v].is_some() {
                v += 1;
                continue;
            }
            let s = v;
            while v < n && per_vertex[v].is_none() && v - s < VERTICES_PER_TASK {
                v += 1;
            }
            lbs_runs.push((s as u32, v as u32));
        }
        let lbs_wide = mesh
            .influences()
            .wide_vertices()
            .iter()
            .enumerate()
            .filter(|(_, v)| per_vertex[**v as usize].is_none())
            .map(|(i, _)| i as u32)
            .collect();
        let bound = per_vertex.iter().filter(|a| a.is_some()).count();
        Self {
            mode,
            vertex_count: n,
            joint_count: skel.len(),
            joints,
            groups,
            blocks,
            normal_blocks,
            tasks,
            lbs_runs,
            lbs_wide,
            bound,
        }
    }

    /// The rule that made this binding.
    pub fn mode(&self) -> BindingMode {
        self.mode
    }

    /// The joints and the values actually used for them.
    pub fn joints(&self) -> &[ResolvedJoint] {
        &self.joints
    }

    /// How many vertices are bound (the rest keep LBS).
    pub fn bound_vertices(&self) -> usize {
        self.bound
    }

    /// Vertex count of the mesh it was built for.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// Joint count of the mesh it was built for.
    pub fn joint_count(&self) -> usize {
        self.joint_count
    }

    /// The per-joint groups.
    pub fn groups(&self) -> &[Group] {
        &self.groups
    }

    /// All blocks, grouped by joint.
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }

    /// Normal blocks, parallel to [`Self::blocks`] (empty without normals).
    pub fn normal_blocks(&self) -> &[NormalBlock] {
        &self.normal_blocks
    }

    /// Every bound vertex as `(vertex, joint, t)`, in group order.
    pub fn assignments(&self) -> impl Iterator<Item = (usize, JointIndex, f32)> + '_ {
        self.groups.iter().flat_map(move |g| {
            self.blocks[g.start as usize..g.end as usize]
                .iter()
                .flat_map(move |b| {
                    (0..LANES)
                        .filter(move |&l| b.index[l] != u32::MAX)
                        .map(move |l| (b.index[l] as usize, g.joint, b.t[l]))
                })
        })
    }

    pub(crate) fn tasks(&self) -> &[(u32, u32, u32)] {
        &self.tasks
    }

    pub(crate) fn lbs_runs(&self) -> &[(u32, u32)] {
        &self.lbs_runs
    }

    pub(crate) fn lbs_wide(&self) -> &[u32] {
        &self.lbs_wide
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.blocks.capacity() * std::mem::size_of::<Block>()
            + self.normal_blocks.capacity() * std::mem::size_of::<NormalBlock>()
            + self.tasks.capacity() * 12
            + self.lbs_runs.capacity() * 8
            + self.lbs_wide.capacity() * 4
            + self.groups.capacity() * std::mem::size_of::<Group>()
            + self.joints.capacity() * std::mem::size_of::<ResolvedJoint>()
    }
}

fn bb_error(skel: &Skeleton, j: JointIndex, reason: impl Into<String>) -> SkinError {
    SkinError::BonesBlending {
        joint: skel.label(j),
        reason: reason.into(),
    }
}

/// The bone direction `n̂` of joint `j` and the child it points to.
fn bone_direction(
    skel: &Skeleton,
    j: JointIndex,
    child: Option<JointIndex>,
) -> Result<(JointIndex, Vec3), SkinError> {
    let k = match child {
        Some(k) => {
            if skel.parent(k) != Some(j) {
                return Err(bb_error(
                    skel,
                    j,
                    format!("\"{}\" is not a child of this joint", skel.label(k)),
                ));
            }
            k
        }
        None => match skel.children(j) {
            [k] => *k,
            [] => {
                return Err(bb_error(
                    skel,
                    j,
                    "the joint has no child, so the bone has no direction",
                ));
            }
            many => {
                return Err(bb_error(
                    skel,
                    j,
                    format!(
                        "the joint has {} children; name one as \"child\"",
                        many.len()
                    ),
                ));
            }
        },
    };
    let d = skel.bind_position(k) - skel.bind_position(j);
    if d.length() < 1e-9 {
        return Err(bb_error(skel, j, "the bone to its child has zero length"));
    }
    Ok((k, d.normalize()))
}

/// The two heaviest influences of vertex `v` as `(parent, child, w_parent, w_child)`
/// when they are a parent and its child.
fn parent_child_pair(mesh: &SkinnedMesh, v: usize) -> Option<(usize, usize, f32, f32)> {
    let mut it = mesh.influences().vertex(v);
    let (a, wa) = it.next()?;
    let (b, wb) = it.next()?;
    let skel = mesh.skeleton();
    let pa = skel.parent(JointIndex::from_raw(a)).map(JointIndex::get);
    let pb = skel.parent(JointIndex::from_raw(b)).map(JointIndex::get);
    if pb == Some(a) {
        Some((a, b, wa, wb))
    } else if pa == Some(b) {
        Some((b, a, wb, wa))
    } else {
        None
    }
}

fn geometric(
    mesh: &SkinnedMesh,
    config: &BonesBlendingConfig,
    cancel: &Cancel,
) -> Result<BonesBlendingBinding, SkinError> {
    let skel = mesh.skeleton();
    if config.joints.is_empty() {
        return Err(SkinError::BonesBlending {
            joint: String::new(),
            reason: "the geometric binding needs at least one joint".into(),
        });
    }
    let positions = mesh.positions();
    let mut resolved = Vec::with_capacity(config.joints.len());
    // (joint, pivot, n̂, t_min, t_max, curve)
    let mut params = Vec::with_capacity(config.joints.len());
    for jc in &config.joints {
        let j = jc.joint;
        if resolved.iter().any(|r: &ResolvedJoint| r.joint == j) {
            return Err(bb_error(skel, j, "the joint is listed twice"));
        }
        let (k, dir) = bone_direction(skel, j, jc.child)?;
        let pivot = skel.bind_position(j);
        let parent = skel.parent(j);
        let t_prime = |v: usize| (Vec3::from_array(positions[v]) - pivot).dot(dir);
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        if let Some(p) = parent {
            for v in 0..mesh.vertex_count() {
                cancel.every(v)?;
                if let Some((pp, cc, _, _)) = parent_child_pair(mesh, v)
                    && pp == p.get()
                    && cc == j.get()
                {
                    let t = t_prime(v);
                    lo = lo.min(t);
                    hi = hi.max(t);
                }
            }
        }
        let child_len = (skel.bind_position(k) - pivot).length();
        let bone = match parent {
            Some(p) => child_len.min((pivot - skel.bind_position(p)).length()),
            None => child_len,
        };
        let (dmin, dmax) = if hi - lo > 1e-6 * child_len {
            (lo, hi)
        } else {
            (-0.25 * bone, 0.25 * bone)
        };
        let t_min = jc.t_min.unwrap_or(dmin);
        let t_max = jc.t_max.unwrap_or(dmax);
        if !(t_min.is_finite() && t_max.is_finite() && t_min < t_max) {
            return Err(bb_error(
                skel,
                j,
                format!("t_min ({t_min}) must be below t_max ({t_max})"),
            ));
        }
        resolved.push(ResolvedJoint {
            joint: j,
            parent,
            child: Some(k),
            t_min: Some(t_min),
            t_max: Some(t_max),
            curve: jc.curve,
            vertices: 0,
        });
        params.push((j, parent, pivot, dir, t_min, t_max, jc.curve));
    }
    let infl = mesh.influences();
    let mut per_vertex: Vec<Option<(JointIndex, f32)>> = vec![None; mesh.vertex_count()];
    for (v, slot) in per_vertex.iter_mut().enumerate() {
        cancel.every(v)?;
        let dominant = infl.dominant(v);
        let mut best: Option<(usize, JointIndex, f32)> = None;
        for &(j, parent, pivot, dir, t_min, t_max, curve) in &params {
            let owns = dominant == j.get() || parent.is_some_and(|p| p.get() == dominant);
            if !owns {
                continue;
            }
            let tp = (Vec3::from_array(positions[v]) - pivot).dot(dir);
            if tp < t_min {
                continue;
            }
            let depth = skel.depth(j);
            if best.is_none_or(|(d, bj, _)| depth > d || (depth == d && j > bj)) {
                let t = ((tp - t_min) / (t_max - t_min)).clamp(0.0, 1.0);
                best = Some((depth, j, curve.apply(t)));
            }
        }
        *slot = best.map(|(_, j, t)| (j, t));
    }
    Ok(BonesBlendingBinding::assemble(
        mesh,
        BindingMode::Geometric,
        resolved,
        &per_vertex,
    ))
}

fn from_weights(
    mesh: &SkinnedMesh,
    config: &BonesBlendingConfig,
    cancel: &Cancel,
) -> Result<BonesBlendingBinding, SkinError> {
    let skel = mesh.skeleton();
    let mut curves: Vec<Option<TCurve>> = vec![None; skel.len()];
    for jc in &config.joints {
        if curves[jc.joint.get()].replace(jc.curve).is_some() {
            return Err(bb_error(skel, jc.joint, "the joint is listed twice"));
        }
        if skel.parent(jc.joint).is_none() {
            return Err(bb_error(
                skel,
                jc.joint,
                "a root joint has no parent to blend with in the weights binding",
            ));
        }
    }
    let all = config.joints.is_empty();
    let mut per_vertex: Vec<Option<(JointIndex, f32)>> = vec![None; mesh.vertex_count()];
    let mut used: Vec<bool> = vec![false; skel.len()];
    for (v, slot) in per_vertex.iter_mut().enumerate() {
        cancel.every(v)?;
        let Some((_, c, wp, wc)) = parent_child_pair(mesh, v) else {
            continue;
        };
        let curve = match curves[c] {
            Some(curve) => curve,
            None if all => TCurve::Linear,
            None => continue,
        };
        let t = (wc / (wp + wc)).clamp(0.0, 1.0);
        *slot = Some((JointIndex::from_raw(c), curve.apply(t)));
        used[c] = true;
    }
    let joints = skel
        .joints()
        .filter(|j| used[j.get()] || (!all && curves[j.get()].is_some()))
        .map(|j| ResolvedJoint {
            joint: j,
            parent: skel.parent(j),
            child: None,
            t_min: None,
            t_max: None,
            curve: curves[j.get()].unwrap_or_default(),
            vertices: 0,
        })
        .collect();
    Ok(BonesBlendingBinding::assemble(
        mesh,
        BindingMode::Weights,
        joints,
        &per_vertex,
    ))
}
