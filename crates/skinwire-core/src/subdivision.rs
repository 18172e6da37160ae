//! Triangle subdivision near joints (paper §3, "Triangle subdivision").
//!
//! Bones blending bends the skin smoothly, but a coarse mesh can only show
//! that bend at its vertices. The paper refines the triangles *connected
//! to* a joint `j` (all three vertices bound to `j`):
//!
//! - **1:3** ([`Scheme::Centroid`]): a new vertex at the triangle's
//!   centroid, three triangles. No edge is split, so neighbours are
//!   untouched.
//! - **1:4** ([`Scheme::Midpoint`]): a new vertex at each edge midpoint,
//!   four triangles. A neighbour that shares a split edge would then hold a
//!   T-vertex, so it is divided too (T-vertex repair): into 2, 3 or 4
//!   triangles by how many of its edges are split. The repair adds no split
//!   edge of its own, so it never propagates.
//!
//! ## Which vertices are "bound to `j`"
//! With a bones-blending configuration, the binding it builds on the
//! current mesh; without one, each vertex's dominant (heaviest) joint. Each
//! level rebuilds the binding on the refined mesh, so new vertices get the
//! `t` their bind position (geometric binding) or blended weights (weights
//! binding) gives them; `t` is never interpolated.
//!
//! ## New vertices
//! Every attribute is interpolated: position, normal (renormalised), every
//! [`Attribute`] (texture coordinates, colours) and the LBS weights
//! (averaged, the heaviest `max(K, 1)` kept where `K` is the mesh's largest
//! influence count, divided by their sum).
//!
//! ## Seams stay welded
//! Vertices with bitwise-equal bind positions are one *welded* vertex
//! ([`weld_by_position`]): a UV or normal seam, or two primitives meeting.
//! Edges are split by their welded ends, so both sides of a seam split
//! together, and a new vertex on a seam takes its position and weights from
//! the welded representatives of its parents. Both sides' new vertices are
//! then bit-identical in position and weights and deform identically at
//! every pose: no crack opens. Attributes that differ across the seam (UVs,
//! normals) are interpolated per side.
//!
//! ## Guarantees (tested in `tests/subdivision.rs`)
//! No T-vertex; no new edge in more than two triangles; a closed mesh stays
//! closed; every triangle keeps its parent's orientation; the bind-pose
//! area is unchanged (to rounding).

use std::collections::{HashMap, HashSet};

use glam::Vec3;
use thiserror::Error;

use super::bindings::{Influences, InfluencesBuilder};
use super::bones_blending::{BonesBlendingBinding, BonesBlendingConfig};
use super::cancel::Cancel;
use super::error::SkinError;
use super::mesh::SkinnedMesh;
use super::morph_refine::Refining;
use super::skeleton::JointIndex;

/// The paper's two refinement rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// 1:3, a vertex at the centroid.
    Centroid,
    /// 1:4, a vertex at each edge midpoint, with T-vertex repair.
    Midpoint,
}

impl Scheme {
    /// The API's name: `"1:3"` or `"1:4"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Scheme::Centroid => "1:3",
            Scheme::Midpoint => "1:4",
        }
    }

    /// Parses `"1:3"` or `"1:4"`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "1:3" => Some(Scheme::Centroid),
            "1:4" => Some(Scheme::Midpoint),
            _ => None,
        }
    }
}

/// A per-vertex attribute carried through subdivision: `components` floats
/// per vertex, interpolated linearly (texture coordinates, colours).
#[derive(Debug, Clone, PartialEq)]
pub struct Attribute {
    /// A label the caller uses to put it back (e.g. `"TEXCOORD_0"`).
    pub name: String,
    /// Floats per vertex (1 to 4).
    pub components: usize,
    /// `components × vertex_count` values.
    pub data: Vec<f32>,
}

/// One group of vertices and its triangles (a glTF primitive): its
/// vertices are `first_vertex..first_vertex + vertex_count` and its
/// triangles use only those (as global indices).
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// First vertex.
    pub first_vertex: u32,
    /// Number of vertices.
    pub vertex_count: u32,
    /// Triangles, as global vertex indices inside the part's range.
    pub triangles: Vec<[u32; 3]>,
}

/// The topology and extra attributes that go with a [`SkinnedMesh`].
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    /// Parts in vertex order; together they cover every vertex.
    pub parts: Vec<Part>,
    /// Extra attributes, each with one entry per vertex.
    pub attributes: Vec<Attribute>,
}

impl Surface {
    /// Every triangle of every part.
    pub fn triangles(&self) -> impl Iterator<Item = &[u32; 3]> + '_ {
        self.parts.iter().flat_map(|p| p.triangles.iter())
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.parts.iter().map(|p| p.triangles.len()).sum()
    }
}

/// The test-pose deformation the adaptive mode measures: the refined mesh
/// and its binding in, posed positions out.
pub type PoseFn<'a> =
    &'a dyn Fn(&SkinnedMesh, &BonesBlendingBinding) -> Result<Vec<[f32; 3]>, SkinError>;

/// What refinement was asked for.
#[derive(Clone, Copy)]
pub enum Mode<'a> {
    /// A fixed number of levels, [`MIN_LEVELS`] to [`MAX_LEVELS`].
    Levels(usize),
    /// Level after level, the connected triangles of each joint whose
    /// curvature (the paper's "relative to joint j": the maximum over its
    /// connected triangles, radians) at `frame`'s pose exceeds its value at
    /// rest by more than `max_curvature`, until no joint does,
    /// [`MAX_ADAPTIVE_LEVELS`] are done, or the budget would be passed.
    ///
    /// A joint's triangles are refined together, not one by one: refining
    /// single triangles leaves a front of coarse triangles between fine
    /// ones, and on the posed skin that front is itself a crease (measured:
    /// the worst angle grew from 42° to 161° over eight levels).
    ///
    /// The rest curvature is subtracted because refinement cannot lower
    /// it: new vertices lie on the old flat facets, so a 12-sided cylinder
    /// keeps its 30° between facets however fine it gets. What refinement
    /// does lower is the crease the pose adds.
    Adaptive {
        /// Threshold in radians.
        max_curvature: f32,
        /// Deforms a refined mesh at the test pose.
        frame: PoseFn<'a>,
    },
}

/// Fewest levels of [`Mode::Levels`].
pub const MIN_LEVELS: usize = 1;
/// Most levels of [`Mode::Levels`] (the paper's experiments go to 4).
pub const MAX_LEVELS: usize = 4;
/// Most levels the adaptive mode runs: each 1:4 level multiplies the
/// refined region by four, so eight is 65,536 triangles per original one.
pub const MAX_ADAPTIVE_LEVELS: usize = 8;

/// A subdivision request, validated by [`subdivide`].
#[derive(Clone, Copy)]
pub struct Plan<'a> {
    /// The joints whose connected triangles are refined.
    pub joints: &'a [JointIndex],
    /// 1:3 or 1:4.
    pub scheme: Scheme,
    /// Fixed levels or adaptive.
    pub mode: Mode<'a>,
    /// The binding rule; `None` binds each vertex to its dominant joint.
    pub binding: Option<&'a BonesBlendingConfig>,
    /// Most triangles the result may have.
    pub max_triangles: usize,
    /// Most vertices the result may have.
    pub max_vertices: usize,
    /// Most morph-target deltas the result may hold (its targets carried
    /// over, `morph_refine`): checked before they are built.
    pub max_morph_deltas: usize,
    /// Looked at between levels and within each level's passes.
    pub cancel: &'a Cancel,
}

/// Why subdivision stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The requested levels were done.
    Levels,
    /// Adaptive: no connected triangle exceeds the threshold.
    Converged,
    /// Adaptive: the next level would pass `max_triangles` or `max_vertices`.
    Budget,
    /// Adaptive: [`MAX_ADAPTIVE_LEVELS`] were done.
    MaxLevels,
}

impl Stop {
    /// The API's name.
    pub fn as_str(self) -> &'static str {
        match self {
            Stop::Levels => "levels",
            Stop::Converged => "converged",
            Stop::Budget => "budget",
            Stop::MaxLevels => "max_levels",
        }
    }
}

/// One level's figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelReport {
    /// Triangles refined by the scheme (connected and, in adaptive mode, over the threshold).
    pub selected: usize,
    /// Neighbours divided to repair T-vertices (1:4 only).
    pub repaired: usize,
    /// Triangles after the level.
    pub triangles: usize,
    /// Vertices after the level.
    pub vertices: usize,
    /// Adaptive: the largest curvature the pose adds (radians, posed minus
    /// rest) over the connected triangles, before the level.
    pub max_curvature: Option<f32>,
}

/// The refined mesh and what was done.
#[derive(Debug, Clone)]
pub struct Subdivided {
    /// The refined mesh (same skeleton).
    pub mesh: SkinnedMesh,
    /// Its parts and attributes.
    pub surface: Surface,
    /// One entry per level done.
    pub levels: Vec<LevelReport>,
    /// Why it stopped.
    pub stop: Stop,
    /// Adaptive: the largest curvature the pose adds (radians) over the
    /// result's connected triangles.
    pub final_curvature: Option<f32>,
}

/// What subdivision refuses.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SubdivisionError {
    /// Levels outside `MIN_LEVELS..=MAX_LEVELS`.
    #[error("levels must be {MIN_LEVELS} to {MAX_LEVELS}, not {0}")]
    Levels(usize),
    /// No joint was named.
    #[error("name at least one joint to subdivide near")]
    NoJoints,
    /// A threshold that is not a positive finite angle.
    #[error(
        "max_curvature must be a finite angle above 0 and at most 180 degrees, not {0} radians"
    )]
    Threshold(f32),
    /// The mesh already has more triangles than the budget.
    #[error("the mesh has {have} triangles, more than max_triangles ({max})")]
    BudgetBelowMesh {
        /// Triangles now.
        have: usize,
        /// The budget.
        max: usize,
    },
    /// A fixed level would pass the budget.
    #[error(
        "level {level} would make {triangles} triangles and {vertices} vertices, past the limit of {max_triangles} triangles and {max_vertices} vertices"
    )]
    BudgetExceeded {
        /// The level (1-based).
        level: usize,
        /// Triangles it would make.
        triangles: usize,
        /// Vertices it would make.
        vertices: usize,
        /// The triangle budget.
        max_triangles: usize,
        /// The vertex budget.
        max_vertices: usize,
    },
    /// The named joints have no connected triangle to refine.
    #[error(
        "no triangle has all three vertices bound to {joints}; with a bones-blending configuration only its bound vertices count, without one each vertex's dominant joint"
    )]
    NothingConnected {
        /// The joints, labelled.
        joints: String,
    },
    /// The morph targets carried over would hold too many deltas.
    #[error(
        "level {level} would give the morph targets up to {deltas} deltas, past the limit of {max}"
    )]
    MorphDeltas {
        /// The level (1-based).
        level: usize,
        /// The deltas it could make (a bound: each stored delta and its
        /// vertex's new children).
        deltas: usize,
        /// The limit.
        max: usize,
    },
    /// The surface does not match the mesh.
    #[error("the surface does not match the mesh: {0}")]
    Surface(String),
    /// The core refused (binding, deformation).
    #[error(transparent)]
    Skin(#[from] SkinError),
}

/// For each vertex, the first vertex with a bitwise-equal position (`-0`
/// counted as `+0`): the welded vertex it belongs to.
pub fn weld_by_position(positions: &[[f32; 3]]) -> Vec<u32> {
    let mut first: HashMap<[u32; 3], u32> = HashMap::with_capacity(positions.len());
    positions
        .iter()
        .enumerate()
        .map(|(v, p)| {
            *first
                .entry(p.map(|c| (c + 0.0).to_bits()))
                .or_insert(v as u32)
        })
        .collect()
}

/// The joint each vertex is bound to, for "connected" (see the module doc).
pub fn bound_joints(
    mesh: &SkinnedMesh,
    binding: Option<&BonesBlendingBinding>,
) -> Vec<Option<JointIndex>> {
    match binding {
        Some(b) => {
            let mut out = vec![None; mesh.vertex_count()];
            for (v, j, _) in b.assignments() {
                out[v] = Some(j);
            }
            out
        }
        None => (0..mesh.vertex_count())
            .map(|v| Some(JointIndex::from_raw(mesh.influences().dominant(v))))
            .collect(),
    }
}

/// The joint of `joints` each triangle is connected to (all three vertices
/// bound to it), in surface order.
pub fn connected_joints(
    surface: &Surface,
    bound: &[Option<JointIndex>],
    joints: &[JointIndex],
) -> Vec<Option<JointIndex>> {
    surface
        .triangles()
        .map(|t| {
            let j = bound[t[0] as usize]?;
            (joints.contains(&j)
                && bound[t[1] as usize] == Some(j)
                && bound[t[2] as usize] == Some(j))
            .then_some(j)
        })
        .collect()
}

/// Runs `plan` on `mesh` and `surface`.
pub fn subdivide(
    mesh: &SkinnedMesh,
    surface: &Surface,
    plan: &Plan<'_>,
) -> Result<Subdivided, SubdivisionError> {
    check_surface(mesh, surface)?;
    if plan.joints.is_empty() {
        return Err(SubdivisionError::NoJoints);
    }
    let (levels, threshold) = match plan.mode {
        Mode::Levels(n) => {
            if !(MIN_LEVELS..=MAX_LEVELS).contains(&n) {
                return Err(SubdivisionError::Levels(n));
            }
            (n, None)
        }
        Mode::Adaptive { max_curvature, .. } => {
            if !(max_curvature.is_finite()
                && max_curvature > 0.0
                && max_curvature <= std::f32::consts::PI)
            {
                return Err(SubdivisionError::Threshold(max_curvature));
            }
            (MAX_ADAPTIVE_LEVELS, Some(max_curvature))
        }
    };
    if surface.triangle_count() > plan.max_triangles {
        return Err(SubdivisionError::BudgetBelowMesh {
            have: surface.triangle_count(),
            max: plan.max_triangles,
        });
    }
    let mut cur_mesh = mesh.clone();
    let mut cur_surface = surface.clone();
    let mut reports = Vec::new();
    let mut final_curvature = None;
    let mut level = 0;
    let stop = loop {
        plan.cancel.check().map_err(SkinError::from)?;
        level += 1;
        if threshold.is_none() && level > levels {
            break Stop::Levels;
        }
        let binding = plan
            .binding
            .map(|c| BonesBlendingBinding::build(&cur_mesh, c))
            .transpose()?;
        let bound = bound_joints(&cur_mesh, binding.as_ref());
        let weld = weld_by_position(cur_mesh.positions());
        let owner = connected_joints(&cur_surface, &bound, plan.joints);
        let mut selected: Vec<bool> = owner.iter().map(Option::is_some).collect();
        if level == 1 && !selected.iter().any(|&s| s) {
            let skel = cur_mesh.skeleton();
            return Err(SubdivisionError::NothingConnected {
                joints: plan
                    .joints
                    .iter()
                    .map(|&j| skel.label(j))
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        let mut max_curvature = None;
        if let (Some(limit), Mode::Adaptive { frame, .. }) = (threshold, plan.mode) {
            let binding = match binding {
                Some(b) => b,
                None => BonesBlendingBinding::build(&cur_mesh, &BonesBlendingConfig::default())?,
            };
            let posed = frame(&cur_mesh, &binding)?;
            let tris = welded_triangles(&weld, &cur_surface);
            let rest =
                super::curvature::triangle_curvatures(cur_mesh.positions(), &tris, plan.cancel)?;
            let curv = super::curvature::triangle_curvatures(&posed, &tris, plan.cancel)?;
            // The paper's curvature relative to each joint, less its rest value.
            let mut worst = vec![0.0f32; cur_mesh.skeleton().len()];
            for ((o, p), r) in owner.iter().zip(&curv).zip(&rest) {
                if let Some(j) = o {
                    worst[j.get()] = worst[j.get()].max((p - r).max(0.0));
                }
            }
            let top = worst.iter().copied().fold(0.0f32, f32::max);
            max_curvature = Some(top);
            final_curvature = Some(top);
            for (s, o) in selected.iter_mut().zip(&owner) {
                *s = o.is_some_and(|j| worst[j.get()] > limit);
            }
            if !selected.iter().any(|&s| s) {
                break Stop::Converged;
            }
            if level > levels {
                break Stop::MaxLevels;
            }
        }
        let step = Step::plan(
            &cur_mesh,
            &cur_surface,
            weld,
            &selected,
            plan.scheme,
            plan.cancel,
        )?;
        if step.triangles > plan.max_triangles || step.vertices > plan.max_vertices {
            if threshold.is_some() {
                break Stop::Budget;
            }
            return Err(SubdivisionError::BudgetExceeded {
                level,
                triangles: step.triangles,
                vertices: step.vertices,
                max_triangles: plan.max_triangles,
                max_vertices: plan.max_vertices,
            });
        }
        let (m, s) = step.apply(&cur_mesh, &cur_surface, plan, level)?;
        reports.push(LevelReport {
            selected: step.selected,
            repaired: step.repaired,
            triangles: s.triangle_count(),
            vertices: m.vertex_count(),
            max_curvature,
        });
        cur_mesh = m;
        cur_surface = s;
    };
    Ok(Subdivided {
        mesh: cur_mesh,
        surface: cur_surface,
        levels: reports,
        stop,
        final_curvature,
    })
}

/// Every triangle of `surface` with welded vertex indices (`weld` from
/// [`weld_by_position`]), so that neighbours, closedness and curvature are
/// found across seams.
pub fn welded_triangles(weld: &[u32], surface: &Surface) -> Vec<[u32; 3]> {
    surface
        .triangles()
        .map(|t| t.map(|v| weld[v as usize]))
        .collect()
}

fn check_surface(mesh: &SkinnedMesh, surface: &Surface) -> Result<(), SubdivisionError> {
    let n = mesh.vertex_count();
    let mut next = 0u32;
    for (i, p) in surface.parts.iter().enumerate() {
        if p.first_vertex != next {
            return Err(SubdivisionError::Surface(format!(
                "part {i} starts at vertex {}, not {next}",
                p.first_vertex
            )));
        }
        next = p.first_vertex.saturating_add(p.vertex_count);
        let range = p.first_vertex..next;
        if let Some(t) = p
            .triangles
            .iter()
            .find(|t| t.iter().any(|v| !range.contains(v)))
        {
            return Err(SubdivisionError::Surface(format!(
                "part {i} has triangle {t:?} outside its vertices {range:?}"
            )));
        }
    }
    if next as usize != n {
        return Err(SubdivisionError::Surface(format!(
            "the parts cover {next} vertices, the mesh has {n}"
        )));
    }
    for a in &surface.attributes {
        if a.components == 0 || a.components > 4 || a.data.len() != a.components * n {
            return Err(SubdivisionError::Surface(format!(
                "attribute {} has {} values of {} components for {n} vertices",
                a.name,
                a.data.len(),
                a.components
            )));
        }
    }
    Ok(())
}

/// A parent vertex and its share in a new vertex.
type Share = (u32, f32);

/// A new vertex: the vertices it interpolates (2 for a midpoint, 3 for a centroid).
#[derive(Debug, Clone, Copy)]
enum Parents {
    Edge(u32, u32),
    Face(u32, u32, u32),
}

/// One level, planned: which edges split, which new vertices each part
/// gets, and the counts, before anything is built.
struct Step {
    scheme: Scheme,
    /// Welded edges that split (1:4).
    split: HashSet<(u32, u32)>,
    /// Selected triangles, in surface order (1:3 refines these).
    selected_flags: Vec<bool>,
    weld: Vec<u32>,
    selected: usize,
    repaired: usize,
    triangles: usize,
    vertices: usize,
}

fn key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

impl Step {
    fn plan(
        mesh: &SkinnedMesh,
        surface: &Surface,
        weld: Vec<u32>,
        selected: &[bool],
        scheme: Scheme,
        cancel: &Cancel,
    ) -> Result<Self, SkinError> {
        let mut split = HashSet::new();
        let n_sel = selected.iter().filter(|&&s| s).count();
        let (mut triangles, mut new_vertices, mut repaired) = (0usize, 0usize, 0usize);
        match scheme {
            Scheme::Centroid => {
                triangles = surface.triangle_count() + 2 * n_sel;
                new_vertices = n_sel;
            }
            Scheme::Midpoint => {
                for (i, (t, _)) in surface
                    .triangles()
                    .zip(selected)
                    .filter(|(_, s)| **s)
                    .enumerate()
                {
                    cancel.every(i)?;
                    for k in 0..3 {
                        split.insert(key(weld[t[k] as usize], weld[t[(k + 1) % 3] as usize]));
                    }
                }
                let mut made: HashSet<(u32, u32)> = HashSet::new();
                for (i, (t, &sel)) in surface.triangles().zip(selected).enumerate() {
                    cancel.every(i)?;
                    let mut count = 0;
                    for k in 0..3 {
                        let (a, b) = (t[k], t[(k + 1) % 3]);
                        if split.contains(&key(weld[a as usize], weld[b as usize])) {
                            count += 1;
                            if made.insert(key(a, b)) {
                                new_vertices += 1;
                            }
                        }
                    }
                    triangles += 1 + count;
                    if count > 0 && !sel {
                        repaired += 1;
                    }
                }
            }
        }
        Ok(Step {
            scheme,
            split,
            selected_flags: selected.to_vec(),
            weld,
            selected: n_sel,
            repaired,
            triangles,
            vertices: mesh.vertex_count() + new_vertices,
        })
    }

    fn is_split(&self, a: u32, b: u32) -> bool {
        self.split
            .contains(&key(self.weld[a as usize], self.weld[b as usize]))
    }

    fn apply(
        &self,
        mesh: &SkinnedMesh,
        surface: &Surface,
        plan: &Plan<'_>,
        level: usize,
    ) -> Result<(SkinnedMesh, Surface), SubdivisionError> {
        let cancel = plan.cancel;
        // New vertices per part, in creation order, and the local triangles
        // that refer to them as `old | NEW_BIT`-free placeholders.
        let mut out_parts = Vec::with_capacity(surface.parts.len());
        let mut new_parents: Vec<Vec<Parents>> = Vec::with_capacity(surface.parts.len());
        let mut tri_index = 0usize;
        // Triangles with vertex ids: old vertex v, or new vertex i of the part as `Pending::New(i)`.
        let mut pending_parts: Vec<Vec<[Slot; 3]>> = Vec::with_capacity(surface.parts.len());
        for part in &surface.parts {
            let mut parents = Vec::new();
            let mut by_edge: HashMap<(u32, u32), u32> = HashMap::new();
            let mut tris = Vec::with_capacity(part.triangles.len());
            for t in &part.triangles {
                cancel.every(tri_index).map_err(SkinError::from)?;
                let sel = self.selected_flags[tri_index];
                tri_index += 1;
                match self.scheme {
                    Scheme::Centroid => {
                        if sel {
                            let g = Slot::New(parents.len() as u32);
                            parents.push(Parents::Face(t[0], t[1], t[2]));
                            let [a, b, c] = t.map(Slot::Old);
                            tris.push([a, b, g]);
                            tris.push([b, c, g]);
                            tris.push([c, a, g]);
                        } else {
                            tris.push(t.map(Slot::Old));
                        }
                    }
                    Scheme::Midpoint => {
                        let mut mid = [None; 3];
                        for k in 0..3 {
                            let (a, b) = (t[k], t[(k + 1) % 3]);
                            if self.is_split(a, b) {
                                let id = *by_edge.entry(key(a, b)).or_insert_with(|| {
                                    parents.push(Parents::Edge(a.min(b), a.max(b)));
                                    parents.len() as u32 - 1
                                });
                                mid[k] = Some(Slot::New(id));
                            }
                        }
                        split_triangle(mesh.positions(), *t, mid, &parents, &mut tris);
                    }
                }
            }
            new_parents.push(parents);
            pending_parts.push(tris);
        }
        // Lay the vertices out: each part's old vertices, then its new ones.
        let n_old = mesh.vertex_count();
        let total: usize = n_old + new_parents.iter().map(Vec::len).sum::<usize>();
        let mut old_to_new = vec![0u32; n_old];
        let mut positions = Vec::with_capacity(total);
        let mut normals = mesh.normals().map(|_| Vec::with_capacity(total));
        let mut attributes = empty_attributes(surface, total);
        let infl = mesh.influences();
        let keep = infl.max_influences().max(1);
        let mut builder = InfluencesBuilder::new(mesh.skeleton().len());
        let mut lists: Vec<(usize, f32)> = Vec::new();
        let mut refining = Refining::new(mesh.morph_targets().is_some());
        for (pi, part) in surface.parts.iter().enumerate() {
            let first = positions.len() as u32;
            for v in part.first_vertex..part.first_vertex + part.vertex_count {
                cancel.every(v as usize).map_err(SkinError::from)?;
                old_to_new[v as usize] = positions.len() as u32;
                push_vertex(
                    mesh,
                    surface,
                    &[(v, 1.0)],
                    &[(v, 1.0)],
                    &mut positions,
                    &mut normals,
                    &mut attributes,
                );
                lists.clear();
                lists.extend(infl.vertex(v as usize));
                builder.push(&lists)?;
            }
            let base = positions.len() as u32;
            for (k, p) in new_parents[pi].iter().enumerate() {
                cancel.every(k).map_err(SkinError::from)?;
                let (own, welded): (Vec<Share>, Vec<Share>) = match *p {
                    Parents::Edge(a, b) => {
                        let (wa, wb) = (self.weld[a as usize], self.weld[b as usize]);
                        let (wa, wb) = (wa.min(wb), wa.max(wb));
                        (vec![(a, 0.5), (b, 0.5)], vec![(wa, 0.5), (wb, 0.5)])
                    }
                    Parents::Face(a, b, c) => {
                        let third = 1.0 / 3.0;
                        let w = [a, b, c].map(|v| (v, third)).to_vec();
                        (w.clone(), w)
                    }
                };
                refining.push(positions.len() as u32, &own);
                push_vertex(
                    mesh,
                    surface,
                    &own,
                    &welded,
                    &mut positions,
                    &mut normals,
                    &mut attributes,
                );
                blend_weights(infl, &welded, keep, &mut lists);
                builder.push(&lists)?;
            }
            let count = positions.len() as u32 - first;
            let map = |s: Slot| match s {
                Slot::Old(v) => old_to_new[v as usize],
                Slot::New(i) => base + i,
            };
            out_parts.push(Part {
                first_vertex: first,
                vertex_count: count,
                triangles: pending_parts[pi].iter().map(|t| t.map(map)).collect(),
            });
        }
        let refined = SkinnedMesh::new_with(
            mesh.skeleton().clone(),
            positions,
            normals,
            builder.finish_with(cancel).map_err(SkinError::from)?,
            cancel,
        )?;
        let refined = carry_morph(mesh, refined, refining, &old_to_new, plan, level)?;
        Ok((
            refined,
            Surface {
                parts: out_parts,
                attributes,
            },
        ))
    }
}

/// `refined` with `mesh`'s morph targets carried over (`morph_refine`),
/// once their bound is within the plan's limit.
fn carry_morph(
    mesh: &SkinnedMesh,
    refined: SkinnedMesh,
    refining: Refining,
    old_to_new: &[u32],
    plan: &Plan<'_>,
    level: usize,
) -> Result<SkinnedMesh, SubdivisionError> {
    let Some(t) = mesh.morph_targets() else {
        return Ok(refined);
    };
    let deltas = refining.bound(t);
    if deltas > plan.max_morph_deltas {
        return Err(SubdivisionError::MorphDeltas {
            level,
            deltas,
            max: plan.max_morph_deltas,
        });
    }
    let n = refined.vertex_count();
    let targets = refining.targets(t, old_to_new, n, plan.cancel)?;
    Ok(refined.with_morph_targets(&targets)?)
}

/// `surface`'s attributes without values, with room for `vertices`.
fn empty_attributes(surface: &Surface, vertices: usize) -> Vec<Attribute> {
    surface
        .attributes
        .iter()
        .map(|a| Attribute {
            name: a.name.clone(),
            components: a.components,
            data: Vec::with_capacity(vertices * a.components),
        })
        .collect()
}

/// A vertex of a triangle being built: an existing one, or the part's
/// `i`-th new one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Old(u32),
    New(u32),
}

/// Divides triangle `t` by its split edges (`mid[k]` is the midpoint of
/// edge `t[k]–t[k+1]`), keeping its orientation.
fn split_triangle(
    positions: &[[f32; 3]],
    t: [u32; 3],
    mid: [Option<Slot>; 3],
    parents: &[Parents],
    out: &mut Vec<[Slot; 3]>,
) {
    let v = t.map(Slot::Old);
    match mid.iter().filter(|m| m.is_some()).count() {
        0 => out.push(v),
        1 => {
            let k = mid
                .iter()
                .position(Option::is_some)
                .expect("one split edge");
            let (a, b, c) = (v[k], v[(k + 1) % 3], v[(k + 2) % 3]);
            let m = mid[k].expect("split");
            out.push([a, m, c]);
            out.push([m, b, c]);
        }
        2 => {
            // Rotate so that the unsplit edge is c–a.
            let u = mid
                .iter()
                .position(Option::is_none)
                .expect("one unsplit edge");
            let (a, b, c) = (v[(u + 1) % 3], v[(u + 2) % 3], v[u]);
            let (mab, mbc) = (
                mid[(u + 1) % 3].expect("split"),
                mid[(u + 2) % 3].expect("split"),
            );
            out.push([mab, b, mbc]);
            // The quad a, mab, mbc, c: cut along its shorter diagonal.
            let pos = |s: Slot| -> Vec3 {
                match s {
                    Slot::Old(i) => Vec3::from_array(positions[i as usize]),
                    Slot::New(i) => match parents[i as usize] {
                        Parents::Edge(p, q) => {
                            (Vec3::from_array(positions[p as usize])
                                + Vec3::from_array(positions[q as usize]))
                                * 0.5
                        }
                        Parents::Face(..) => unreachable!("1:4 makes only edge midpoints"),
                    },
                }
            };
            if pos(a).distance_squared(pos(mbc)) <= pos(mab).distance_squared(pos(c)) {
                out.push([a, mab, mbc]);
                out.push([a, mbc, c]);
            } else {
                out.push([a, mab, c]);
                out.push([mab, mbc, c]);
            }
        }
        _ => {
            let [m0, m1, m2] = mid.map(|m| m.expect("split"));
            out.push([v[0], m0, m2]);
            out.push([m0, v[1], m1]);
            out.push([m2, m1, v[2]]);
            out.push([m0, m1, m2]);
        }
    }
}

/// Appends the vertex interpolating `own` (attributes and normal, per side
/// of a seam) at the position of `welded` (the welded representatives).
fn push_vertex(
    mesh: &SkinnedMesh,
    surface: &Surface,
    own: &[(u32, f32)],
    welded: &[(u32, f32)],
    positions: &mut Vec<[f32; 3]>,
    normals: &mut Option<Vec<[f32; 3]>>,
    attributes: &mut [Attribute],
) {
    if let [(v, _)] = own {
        let v = *v as usize;
        positions.push(mesh.positions()[v]);
        if let (Some(out), Some(ns)) = (normals.as_mut(), mesh.normals()) {
            out.push(ns[v]);
        }
        for (out, a) in attributes.iter_mut().zip(&surface.attributes) {
            out.data
                .extend_from_slice(&a.data[v * a.components..(v + 1) * a.components]);
        }
        return;
    }
    let lerp = |xs: &[[f32; 3]], of: &[(u32, f32)]| -> Vec3 {
        // A midpoint is (a + b) · ½ in one rounding order whichever side
        // asks, so welded sides agree bit for bit.
        of.iter()
            .map(|&(v, w)| Vec3::from_array(xs[v as usize]) * w)
            .fold(Vec3::ZERO, |s, x| s + x)
    };
    positions.push(if welded.len() == 2 {
        ((Vec3::from_array(mesh.positions()[welded[0].0 as usize])
            + Vec3::from_array(mesh.positions()[welded[1].0 as usize]))
            * 0.5)
            .to_array()
    } else {
        lerp(mesh.positions(), welded).to_array()
    });
    if let (Some(out), Some(ns)) = (normals.as_mut(), mesh.normals()) {
        let n = lerp(ns, own);
        // Opposite normals average to zero: keep the first parent's.
        let n = n
            .try_normalize()
            .unwrap_or(Vec3::from_array(ns[own[0].0 as usize]));
        out.push(n.to_array());
    }
    for (out, a) in attributes.iter_mut().zip(&surface.attributes) {
        for c in 0..a.components {
            let x: f32 = own
                .iter()
                .map(|&(v, w)| a.data[v as usize * a.components + c] * w)
                .sum();
            out.data.push(x);
        }
    }
}

/// The weights of a new vertex: the parents' weights averaged, the `keep`
/// heaviest kept (ties by joint), divided by their sum by the builder.
fn blend_weights(
    infl: &Influences,
    parents: &[(u32, f32)],
    keep: usize,
    out: &mut Vec<(usize, f32)>,
) {
    out.clear();
    for &(v, w) in parents {
        for (j, wj) in infl.vertex(v as usize) {
            match out.iter_mut().find(|(k, _)| *k == j) {
                Some(e) => e.1 += w * wj,
                None => out.push((j, w * wj)),
            }
        }
    }
    out.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    out.truncate(keep);
}
