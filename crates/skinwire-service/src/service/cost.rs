//! What a request costs, stated in terms of its input, and the budget it
//! must fit before any work starts.
//!
//! Every route's work is bounded by construction: its input is parsed and
//! range-checked at the edge, and the sizes that drive its work (vertices,
//! influences, triangles, levels, poses, methods, configured joints) are
//! known before the first loop runs. [`Work`] names those sizes, one
//! variant per kind of CPU job; [`Work::units`] is its cost formula, in
//! *units* of about one vertex-influence of a deformation (a few
//! nanoseconds); [`check`] refuses a job whose units exceed
//! `--max-job-cost` with 422 `cost-exceeded` before it starts. A job that
//! fits still runs under the request's deadline and stops when it passes
//! (see [`crate::skin::cancel`]): the budget keeps a request from being
//! started that could only end in a 408, the deadline bounds what the
//! estimate cannot see (a slow machine, a busy one).
//!
//! The table of every route's cost, and the test that holds each bound,
//! is in `ARCHITECTURE.md` ("Cost model") and `docs/reliability.md`.

use super::problem::Problem;
use super::registry::LoadedRig;
use crate::rig::Rig;

/// The default `--max-job-cost`: 2³⁰ units. An analysis of a 530k-vertex,
/// 1M-triangle rig measured 12 ns a unit (3.1 s for 265M units), so the
/// budget is about 13 s of one core, inside the default 30 s deadline.
/// The largest rig the import limits allow (4M vertices, 16 influences)
/// deforms with normals in 2²⁷ units; its analysis (3·10⁹) is refused.
pub const DEFAULT_MAX_JOB_COST: u64 = 1 << 30;

/// The sizes that drive one CPU job, known before it starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Work {
    /// One frame (`deform`, a stream frame): every vertex's influences,
    /// twice with normals, plus its morph targets at most.
    Frame {
        /// Vertices of the rig.
        vertices: usize,
        /// Most influences a vertex has.
        influences: usize,
        /// Whether normals are skinned too.
        normals: bool,
        /// The most morphing adds ([`morph_units`]).
        morph: u64,
        /// What blending clip layers adds ([`layer_units`]).
        layers: u64,
    },
    /// `deform/batch`: `poses` frames.
    Batch {
        /// Poses in the batch.
        poses: usize,
        /// Vertices of the rig.
        vertices: usize,
        /// Most influences a vertex has.
        influences: usize,
        /// Whether normals are skinned too.
        normals: bool,
        /// The most morphing adds to each frame ([`morph_units`]).
        morph: u64,
    },
    /// A bones-blending binding (`PUT bones-blending`): the geometric
    /// binding visits every vertex once per configured joint, the weights
    /// binding every influence once.
    Binding {
        /// Vertices of the rig.
        vertices: usize,
        /// Most influences a vertex has.
        influences: usize,
        /// Joints in the configuration (at least 1).
        joints: usize,
    },
    /// `analyze`: per method a frame of the mesh and the curvature of its
    /// triangles (edges sorted: `T log T`), plus the rest frame's.
    Analysis {
        /// Vertices of the rig.
        vertices: usize,
        /// Most influences a vertex has.
        influences: usize,
        /// Triangles of the rig.
        triangles: usize,
        /// Methods compared.
        methods: usize,
    },
    /// A surface query (`raycast`, `nearest`, `bounds`): one frame, the
    /// rig's tree built (`3 T log T`, unless an earlier query built it) and
    /// refitted (`3 T`), and per query at most every triangle, each test
    /// [`TEST_UNITS`]: a ray through a stack of identical triangles meets
    /// them all, so `T` is the honest bound, though a typical ray visits
    /// about `log T` nodes.
    Query {
        /// The frame's own units ([`Work::Frame`]).
        frame: u64,
        /// Triangles the tree holds (0 for `bounds`, which needs none).
        triangles: usize,
        /// Whether the tree is still to be built.
        build: bool,
        /// Rays or points.
        queries: usize,
    },
    /// `subdivide`: every level makes at most the triangle budget's worth
    /// of triangles (the core stops at the budget before a level's
    /// output exists), sorts their edges, and the result is written and
    /// imported once. Adaptive levels each also measure curvature.
    Subdivision {
        /// Triangles of the rig now.
        triangles: usize,
        /// Levels asked for (the most an adaptive run may take).
        levels: usize,
        /// The triangle budget of the result.
        max_triangles: usize,
        /// Whether each level measures curvature (adaptive).
        adaptive: bool,
        /// Morph-target deltas the rig stores (each level carries them
        /// over to the new vertices: `skin::morph_refine`).
        morph_deltas: usize,
        /// Morph targets of the rig.
        morph_targets: usize,
    },
}

/// Units of one triangle test of a surface query (an f64 ray-triangle or
/// nearest-point test and its box tests): about four vertex-influences of
/// a frame, by their operation counts (not measured apart).
pub const TEST_UNITS: u64 = 4;

/// ⌈log₂ n⌉, at least 1: the sorting factor of `n` elements.
fn log2(n: usize) -> u64 {
    u64::from(usize::BITS - n.max(2).saturating_sub(1).leading_zeros())
}

/// Units of one frame: vertices × influences, twice with normals.
fn frame_units(vertices: usize, influences: usize, normals: bool) -> u64 {
    (vertices as u64)
        .saturating_mul(influences.max(1) as u64)
        .saturating_mul(if normals { 2 } else { 1 })
}

/// What morph targets add to one frame of `rig` with every target active:
/// each weight checked and each stored delta added once (twice with
/// normals), and the moved vertices skinned again. Zero for a rig without
/// targets.
pub fn morph_units(rig: &Rig, normals: bool) -> u64 {
    rig.mesh.morph_targets().map_or(0, |t| {
        let k = rig.mesh.influences().max_influences();
        let twice = if normals { 2 } else { 1 };
        (t.delta_count() as u64)
            .saturating_mul(twice)
            .saturating_add(t.target_count() as u64)
            .saturating_add(frame_units(t.moved_vertices(), k, normals))
    })
}

/// The cost of blending `layers` clip layers into a pose of `rig`: per
/// layer two samples (the clip and an additive layer's reference) of the
/// costliest clip, each channel its key search (`log₂ keys`) and its
/// values (a weight channel's width, three times for a cubic spline);
/// every joint's and weight's sum; and per joint the mean rotation's
/// refinements over the layers (`MEAN_STEPS` = 16 each).
pub fn layer_units(rig: &Rig, layers: usize) -> u64 {
    use crate::skin::clip::Interpolation;
    if layers == 0 {
        return 0;
    }
    let joints = rig.mesh.skeleton().len() as u64;
    let weights = rig.morph.target_count() as u64;
    let spline = |i: Interpolation| {
        if i == Interpolation::CubicSpline {
            3
        } else {
            1
        }
    };
    let sample = |c: &crate::skin::clip::Clip| {
        let joint_channels = c
            .channels()
            .iter()
            .map(|ch| log2(ch.times().len()) + 4 * spline(ch.interpolation()));
        let weight_channels = c
            .weight_channels()
            .iter()
            .map(|ch| log2(ch.times().len()) + ch.targets().1 as u64 * spline(ch.interpolation()));
        joint_channels
            .chain(weight_channels)
            .map(|u| u + 8)
            .fold(0u64, u64::saturating_add)
    };
    let per_sample = rig
        .clips
        .iter()
        .map(sample)
        .max()
        .unwrap_or(0)
        .saturating_add(joints.saturating_mul(4))
        .saturating_add(weights);
    let layers = layers.min(crate::skin::layer::MAX_LAYERS) as u64;
    let steps = crate::skin::layer::MEAN_STEPS as u64;
    per_sample
        .saturating_mul(2 * layers)
        .saturating_add(joints.saturating_mul(steps * (layers + 1)))
}

impl Work {
    /// One frame of `rig`.
    pub fn frame(rig: &Rig, normals: bool) -> Self {
        Self::layered_frame(rig, normals, 0)
    }

    /// One frame of `rig` posed from `layers` clip layers.
    pub fn layered_frame(rig: &Rig, normals: bool, layers: usize) -> Self {
        Work::Frame {
            vertices: rig.mesh.vertex_count(),
            influences: rig.mesh.influences().max_influences(),
            normals,
            morph: morph_units(rig, normals),
            layers: layer_units(rig, layers),
        }
    }

    /// A surface query of `loaded`: `queries` rays or points on a frame
    /// (with normals where the rig has them) posed from `layers` clip
    /// layers (`tree`: whether it needs the triangles' tree; `bounds` does
    /// not).
    pub fn query(loaded: &LoadedRig, layers: usize, queries: usize, tree: bool) -> Self {
        let rig = &loaded.rig;
        Work::Query {
            frame: Self::layered_frame(rig, rig.mesh.normals().is_some(), layers).units(),
            triangles: if tree { rig.triangle_count() } else { 0 },
            build: tree && loaded.surface.get().is_none(),
            queries,
        }
    }

    /// `poses` frames of `rig`.
    pub fn batch(rig: &Rig, poses: usize, normals: bool) -> Self {
        Work::Batch {
            poses,
            vertices: rig.mesh.vertex_count(),
            influences: rig.mesh.influences().max_influences(),
            normals,
            morph: morph_units(rig, normals),
        }
    }

    /// A binding of `joints` configured joints on `rig`.
    pub fn binding(rig: &Rig, joints: usize) -> Self {
        Work::Binding {
            vertices: rig.mesh.vertex_count(),
            influences: rig.mesh.influences().max_influences(),
            joints,
        }
    }

    /// `analyze` of `rig` with `methods` methods.
    pub fn analysis(rig: &Rig, methods: usize) -> Self {
        Work::Analysis {
            vertices: rig.mesh.vertex_count(),
            influences: rig.mesh.influences().max_influences(),
            triangles: rig.triangle_count(),
            methods,
        }
    }

    /// The job's cost in units (saturating: an absurd input is simply
    /// over any budget).
    pub fn units(&self) -> u64 {
        match *self {
            Work::Frame {
                vertices,
                influences,
                normals,
                morph,
                layers,
            } => frame_units(vertices, influences, normals)
                .saturating_add(morph)
                .saturating_add(layers),
            Work::Batch {
                poses,
                vertices,
                influences,
                normals,
                morph,
            } => frame_units(vertices, influences, normals)
                .saturating_add(morph)
                .saturating_mul(poses as u64),
            Work::Query {
                frame,
                triangles,
                build,
                queries,
            } => {
                let t = triangles as u64;
                let tree = t.saturating_mul(if build { 3 * log2(triangles) + 3 } else { 3 });
                let tests = t.saturating_mul(queries as u64).saturating_mul(TEST_UNITS);
                frame.saturating_add(tree).saturating_add(tests)
            }
            Work::Binding {
                vertices,
                influences,
                joints,
            } => (vertices as u64).saturating_mul((joints.max(1) + influences.max(1)) as u64),
            Work::Analysis {
                vertices,
                influences,
                triangles,
                methods,
            } => {
                let frame = frame_units(vertices, influences, true);
                let curvature = (triangles as u64).saturating_mul(3 * log2(triangles));
                frame
                    .saturating_add(curvature)
                    .saturating_mul(methods as u64 + 1)
            }
            Work::Subdivision {
                triangles,
                levels,
                max_triangles,
                adaptive,
                morph_deltas,
                morph_targets,
            } => {
                // Each level's output is at most four times its input and
                // never past the budget; the re-import is linear in it.
                // A level's deltas: a vertex of high valence gives one to
                // each new neighbour, so no multiple of the deltas before
                // bounds them; every target over every vertex (about half
                // the triangles) does. Each costs a few links. (Memory is
                // bounded apart: the refinement's own bound is checked
                // against --max-morph-deltas before anything is built.)
                let mut total: u64 = 0;
                let mut t = triangles as u64;
                let mut d = morph_deltas as u64;
                for _ in 0..levels {
                    t = t.saturating_mul(4).min(max_triangles as u64);
                    let per = if adaptive {
                        3 * log2(t as usize) + 8
                    } else {
                        8
                    };
                    total = total.saturating_add(t.saturating_mul(per));
                    d = if d == 0 {
                        0
                    } else {
                        t.saturating_mul(morph_targets as u64)
                    };
                    total = total.saturating_add(d.saturating_mul(8));
                }
                total.saturating_add(t.saturating_mul(16))
            }
        }
    }

    /// The route label and a sentence naming the sizes, for the problem.
    fn describe(&self) -> (&'static str, String) {
        match *self {
            Work::Frame {
                vertices,
                influences,
                normals,
                ..
            } => (
                "deform",
                format!(
                    "a frame of {vertices} vertices with {influences} influences{}",
                    if normals { " and normals" } else { "" }
                ),
            ),
            Work::Batch {
                poses, vertices, ..
            } => ("batch", format!("{poses} frames of {vertices} vertices")),
            Work::Query {
                triangles, queries, ..
            } => (
                "query",
                format!(
                    "{queries} queries on a frame of {triangles} triangles (each may meet every one)"
                ),
            ),
            Work::Binding {
                vertices, joints, ..
            } => (
                "bones-blending",
                format!("a binding of {joints} joints over {vertices} vertices"),
            ),
            Work::Analysis {
                vertices,
                triangles,
                methods,
                ..
            } => (
                "analyze",
                format!("{methods} methods over {vertices} vertices and {triangles} triangles"),
            ),
            Work::Subdivision {
                triangles,
                levels,
                max_triangles,
                ..
            } => (
                "subdivide",
                format!("{levels} levels from {triangles} triangles, up to {max_triangles}"),
            ),
        }
    }
}

/// A job whose estimate is past its budget.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{what} is estimated at {units} units of work, past this server's budget of {budget} \
     (--max-job-cost); ask for less (fewer poses, levels, joints or methods)"
)]
pub struct CostExceeded {
    /// The route's label in `skinwire_cost_refused_total`.
    pub route: &'static str,
    /// The job's sizes, in words.
    pub what: String,
    /// Its estimate.
    pub units: u64,
    /// The budget.
    pub budget: u64,
}

impl From<CostExceeded> for Problem {
    fn from(e: CostExceeded) -> Self {
        Problem::unprocessable("cost-exceeded", "Cost exceeded", e.to_string())
    }
}

/// `Ok` when `work` fits `budget`, else what it would cost.
/// [`AppState::afford`] is the service's way in.
///
/// [`AppState::afford`]: super::state::AppState::afford
pub fn check(work: Work, budget: u64) -> Result<(), Box<CostExceeded>> {
    let units = work.units();
    if units <= budget {
        return Ok(());
    }
    let (route, what) = work.describe();
    Err(Box::new(CostExceeded {
        route,
        what,
        units,
        budget,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log2_rounds_up_and_is_at_least_one() {
        assert_eq!(
            [0, 1, 2, 3, 4, 5, 1024, 1025].map(log2),
            [1, 1, 1, 2, 2, 3, 10, 11]
        );
    }

    #[test]
    fn a_frame_costs_its_influences_and_normals_double_it() {
        let f = |normals| Work::Frame {
            vertices: 1000,
            influences: 4,
            normals,
            morph: 0,
            layers: 0,
        };
        assert_eq!(f(false).units(), 4000);
        assert_eq!(f(true).units(), 8000);
        let b = Work::Batch {
            poses: 3,
            vertices: 1000,
            influences: 4,
            normals: true,
            morph: 500,
        };
        assert_eq!(b.units(), 3 * 8500);
    }

    #[test]
    fn the_largest_importable_rig_deforms_within_the_default_but_is_not_analysed() {
        let (v, k) = (4 << 20, 16);
        let frame = Work::Frame {
            vertices: v,
            influences: k,
            normals: true,
            morph: 0,
            layers: 0,
        };
        assert_eq!(frame.units(), 1 << 27);
        assert!(frame.units() <= DEFAULT_MAX_JOB_COST);
        let analysis = |v: usize| Work::Analysis {
            vertices: v,
            influences: k,
            triangles: 2 * v,
            methods: 3,
        };
        // Per method and the rest frame: a frame with normals (32 v) and
        // 3 log2(2v) units per triangle for the curvature.
        let by_hand = |v: u64, log: u64| (32 * v + 2 * v * 3 * log) * 4;
        assert_eq!(analysis(v).units(), by_hand(v as u64, 23));
        // About 3e9 units, a minute of one core at the 12 ns a unit
        // measured: it could only end in a 408, so it is not started.
        assert!(analysis(v).units() > DEFAULT_MAX_JOB_COST);
        // A million-vertex rig is analysed.
        assert_eq!(analysis(1 << 20).units(), by_hand(1 << 20, 21));
        assert!(analysis(1 << 20).units() <= DEFAULT_MAX_JOB_COST);
    }

    #[test]
    fn subdivision_levels_grow_fourfold_up_to_the_budget() {
        let w = Work::Subdivision {
            triangles: 100,
            levels: 3,
            max_triangles: 2000,
            adaptive: false,
            morph_deltas: 0,
            morph_targets: 0,
        };
        // Levels make 400, 1600, then 2000 (the budget): 8 units each,
        // and the re-import 16 per final triangle.
        assert_eq!(w.units(), (400 + 1600 + 2000) * 8 + 2000 * 16);
        // With 50 deltas of 2 targets: every target over every vertex of
        // each level, 2 · 400, 2 · 1600, then 2 · 2000, 8 units each.
        let m = Work::Subdivision {
            triangles: 100,
            levels: 3,
            max_triangles: 2000,
            adaptive: false,
            morph_deltas: 50,
            morph_targets: 2,
        };
        assert_eq!(m.units(), w.units() + (800 + 3200 + 4000) * 8);
        let huge = Work::Batch {
            poses: usize::MAX,
            vertices: usize::MAX,
            influences: usize::MAX,
            normals: true,
            morph: u64::MAX,
        };
        assert_eq!(huge.units(), u64::MAX, "saturates, never wraps");
    }
}
