//! Morph-target rows: LBS with four influences on a 100k-vertex chain
//! mesh carrying 52 targets (ARKit's face count), each moving 5% of the
//! vertices, with 0, 8 and 52 of them active, against LBS-4 on the same
//! mesh without targets, interleaved in rounds.
//!
//! Two layouts of the targets, because what a frame pays depends on the
//! vertices the active targets move together: `face`, each target a run of
//! 5% of the vertices inside one region of 10% (a head, where face shapes
//! overlap), and `scattered`, each target every twentieth vertex from its
//! own offset (a body-wide shape: together they move most of the mesh).
//! Every timed frame is checked against the reference skinning of the
//! densely morphed mesh first.

use std::time::Duration;

use serde::Serialize;

use super::measure::{ROUNDS, max_rel_error, median, pool_of, time_burst};
use crate::procedural::{SplitMix, bench_mesh};
use crate::skin::{
    DeformOptions, Frame, JointCache, Method, Pose, SkinnedMesh, SparseTarget, deform_with,
    reference,
};

/// Vertices of the morph rows' mesh.
pub const VERTICES: usize = 100_000;
/// Targets on it.
pub const TARGETS: usize = 52;
/// Active target counts timed.
pub const ACTIVE: [usize; 3] = [0, 8, 52];

/// One morph row.
#[derive(Debug, Clone, Serialize)]
pub struct MorphRow {
    /// `face` or `scattered`.
    pub layout: &'static str,
    /// Targets with a non-zero weight.
    pub active: usize,
    /// Vertices the active targets move together.
    pub moved: usize,
    /// Threads.
    pub threads: usize,
    /// Millions of vertices per second, from the median frame time.
    pub mvert_per_s: f64,
    /// What morphing adds, over LBS-4 alone on the same mesh:
    /// `(t − t_lbs) / t_lbs` (the goal: at most 0.5 with 52 face targets).
    pub cost_vs_lbs: f64,
    /// Largest distance from the reference, over the bbox diagonal.
    pub max_rel_error: f64,
}

/// The targets of a layout, with deterministic deltas.
fn targets(layout: &str, n: usize) -> Vec<SparseTarget> {
    let mut rng = SplitMix(0x000F_4CE5);
    let (region, each) = (n / 10, n / 20);
    (0..TARGETS)
        .map(|t| {
            let vertices: Vec<u32> = match layout {
                "face" => {
                    let start = n - region + (rng.next_u64() as usize % (region - each));
                    (start as u32..(start + each) as u32).collect()
                }
                _ => (t as u32 % 20..n as u32).step_by(20).collect(),
            };
            let mut delta = || {
                [
                    rng.signed() * 0.05,
                    rng.signed() * 0.05,
                    rng.signed() * 0.05,
                ]
            };
            SparseTarget {
                positions: vertices.iter().map(|_| delta()).collect(),
                normals: Some(vertices.iter().map(|_| delta()).collect()),
                vertices,
            }
        })
        .collect()
}

/// One timed configuration.
struct Case {
    layout: &'static str,
    active: usize,
    mesh: SkinnedMesh,
    pose: Pose,
    cache: JointCache,
    frame: Frame,
    samples: Vec<f64>,
}

impl Case {
    fn once(&mut self, opts: DeformOptions) -> Result<(), String> {
        let (mesh, pose) = (&self.mesh, &self.pose);
        deform_with(
            mesh,
            pose,
            Method::Lbs,
            &mut self.cache,
            &mut self.frame,
            opts,
        )
        .map_err(|e| e.to_string())
    }
}

/// The rows, on `threads` threads each, `min_time` a row.
pub fn run(
    pose_of: fn(&SkinnedMesh) -> Pose,
    threads: &[usize],
    min_time: Duration,
) -> Result<Vec<MorphRow>, String> {
    let plain = bench_mesh(VERTICES, 64, 4).map_err(|e| e.to_string())?;
    let pose = pose_of(&plain);
    let mut cases = vec![case("lbs", 0, plain.clone(), &pose, &[])?];
    for layout in ["face", "scattered"] {
        let list = targets(layout, VERTICES);
        let mesh = plain
            .clone()
            .with_morph_targets(&list)
            .map_err(|e| e.to_string())?;
        for active in ACTIVE {
            let weights: Vec<f32> = (0..TARGETS)
                .map(|t| {
                    if t < active {
                        0.2 + 0.6 * t as f32 / TARGETS as f32
                    } else {
                        0.0
                    }
                })
                .collect();
            cases.push(case(layout, active, mesh.clone(), &pose, &weights)?);
        }
    }
    let mut rows = Vec::new();
    for &t in threads {
        rows.extend(time_threads(&mut cases, t, min_time)?);
    }
    Ok(rows)
}

/// A case, its first frame checked against the reference of the densely
/// morphed mesh.
fn case(
    layout: &'static str,
    active: usize,
    mesh: SkinnedMesh,
    pose: &Pose,
    weights: &[f32],
) -> Result<(Case, f64), String> {
    let mut pose = pose.clone();
    pose.set_morph_weights(weights);
    let mut c = Case {
        layout,
        active,
        cache: JointCache::new(mesh.skeleton()),
        frame: Frame::new(mesh.vertex_count(), false),
        mesh,
        pose,
        samples: Vec::new(),
    };
    c.once(DeformOptions::default())?;
    let bind = match c.mesh.morph_targets() {
        Some(t) => t.morphed_bind(c.mesh.positions(), None, weights).0,
        None => c.mesh.positions().to_vec(),
    };
    let morphed = SkinnedMesh::new(
        c.mesh.skeleton().clone(),
        bind,
        None,
        c.mesh.influences().clone(),
    )
    .map_err(|e| e.to_string())?;
    let want =
        reference::deform(&morphed, &c.pose, Method::Lbs, false).map_err(|e| e.to_string())?;
    let err = max_rel_error(c.frame.positions(), &want.positions);
    if err > 1e-5 {
        return Err(format!(
            "morph bench {layout} {active}: off the reference by {err:.1e}"
        ));
    }
    Ok((c, err))
}

/// Every case on `threads` threads, in rounds; rows against the first case.
fn time_threads(
    cases: &mut [(Case, f64)],
    threads: usize,
    min_time: Duration,
) -> Result<Vec<MorphRow>, String> {
    let (pool, mode) = pool_of(threads)?;
    let opts = DeformOptions {
        threads: mode,
        ..DeformOptions::default()
    };
    let burst = min_time / ROUNDS;
    pool.install(|| {
        for (c, _) in cases.iter_mut() {
            c.samples.clear();
        }
        for _ in 0..ROUNDS {
            for (c, _) in cases.iter_mut() {
                let mut samples = std::mem::take(&mut c.samples);
                time_burst(burst, &mut samples, || c.once(opts))?;
                c.samples = samples;
            }
        }
        Ok::<(), String>(())
    })?;
    let median = |s: &[f64]| median(&mut s.to_vec());
    let base = median(&cases[0].0.samples);
    Ok(cases
        .iter()
        .skip(1)
        .map(|(c, err)| {
            let t = median(&c.samples);
            MorphRow {
                layout: c.layout,
                active: c.active,
                moved: moved_by(&c.mesh, &c.pose),
                threads,
                mvert_per_s: VERTICES as f64 / t / 1e6,
                cost_vs_lbs: (t - base) / base,
                max_rel_error: *err,
            }
        })
        .collect())
}

/// Vertices the pose's active targets move.
fn moved_by(mesh: &SkinnedMesh, pose: &Pose) -> usize {
    let Some(t) = mesh.morph_targets() else {
        return 0;
    };
    let (moved, _) = t.morphed_bind(mesh.positions(), None, pose.morph_weights());
    moved
        .iter()
        .zip(mesh.positions())
        .filter(|(a, b)| a != b)
        .count()
}

/// The rows as a table.
pub fn table(rows: &[MorphRow]) -> String {
    let mut s = format!(
        "\nMorph targets: LBS-4, {VERTICES} vertices, {TARGETS} targets of 5% each\n{:<10} {:>6} {:>8} {:>7} {:>10} {:>12} {:>9}\n",
        "layout", "active", "moved", "threads", "Mvert/s", "cost/LBS-4", "rel.err"
    );
    for r in rows {
        s += &format!(
            "{:<10} {:>6} {:>8} {:>7} {:>10.1} {:>12.3} {:>9.1e}\n",
            r.layout, r.active, r.moved, r.threads, r.mvert_per_s, r.cost_vs_lbs, r.max_rel_error
        );
    }
    s
}
