//! The precompute rows of the `cor` method (issue 29): the centers of
//! rotation as import sums them (`Centers::compute_binned`, on rayon's
//! threads), on the paper's arm refined to 100k vertices (a real surface:
//! 200k triangles over two joints) and on the realistic 100k-vertex
//! humanoid with four influences (64 joints; its triangles are consecutive
//! vertex triples, as `procedural::humanoid_rig`'s are, so its joint pairs
//! meet many triangles: a harder case than a real body). The goal
//! is ≤ 1 s for a 100k-vertex rig with four influences on two threads.

use std::time::{Duration, Instant};

use serde::Serialize;

use super::measure::median;
use crate::procedural::{ArmSpec, cylinder_arm, cylinder_arm_triangles, realistic_mesh};
use crate::skin::centers::{BIN_STEP, Centers, SIGMA};
use crate::skin::hits::Triangles;
use crate::skin::{Cancel, SkinnedMesh};

/// One precompute row.
#[derive(Debug, Clone, Serialize)]
pub struct CentersRow {
    /// `arm_100k` or `humanoid_100k`.
    pub mesh: &'static str,
    /// Vertices.
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Vertices with a center.
    pub with_center: usize,
    /// Threads (rayon's pool).
    pub threads: usize,
    /// Median wall time of one precompute, milliseconds.
    pub millis: f64,
}

fn row(
    mesh: &'static str,
    m: &SkinnedMesh,
    tris: &Triangles,
    min_time: Duration,
) -> Result<CentersRow, String> {
    let mut samples = Vec::new();
    let mut with_center = 0;
    let start = Instant::now();
    // At least three runs, and as many as fit in `min_time`.
    while samples.len() < 3 || start.elapsed() < min_time {
        let t = Instant::now();
        let c = Centers::compute_binned(
            m.positions(),
            m.influences(),
            tris,
            SIGMA,
            BIN_STEP,
            u64::MAX,
            &Cancel::never(),
        )
        .map_err(|e| e.to_string())?;
        samples.push(t.elapsed().as_secs_f64());
        with_center = c.with_center();
    }
    Ok(CentersRow {
        mesh,
        vertices: m.vertex_count(),
        triangles: tris.len(),
        with_center,
        threads: rayon::current_num_threads(),
        millis: median(&mut samples) * 1e3,
    })
}

/// The rows.
pub fn run(min_time: Duration) -> Result<Vec<CentersRow>, String> {
    let spec = ArmSpec {
        rings: 100_000 / 64,
        segments: 64,
        ..ArmSpec::default()
    };
    let arm = cylinder_arm(spec).map_err(|e| e.to_string())?;
    let arm_tris = Triangles::new(cylinder_arm_triangles(spec), arm.vertex_count())
        .map_err(|e| e.to_string())?;
    let body = realistic_mesh(100_000, 4).map_err(|e| e.to_string())?;
    let n = body.vertex_count() as u32;
    let body_tris = Triangles::new(
        (0..n / 3).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect(),
        n as usize,
    )
    .map_err(|e| e.to_string())?;
    Ok(vec![
        row("arm_100k", &arm, &arm_tris, min_time)?,
        row("humanoid_100k", &body, &body_tris, min_time)?,
    ])
}

/// The rows as a table.
pub fn table(rows: &[CentersRow]) -> String {
    let mut s = String::from(
        "\ncor: centers of rotation summed at import (goal: ≤ 1,000 ms at 100k, K=4, 2 threads)\n",
    );
    s += &format!(
        "{:<14} {:>8} {:>9} {:>11} {:>4} {:>10}\n",
        "mesh", "vertices", "triangles", "with center", "thr", "ms"
    );
    for r in rows {
        s += &format!(
            "{:<14} {:>8} {:>9} {:>11} {:>4} {:>10.1}\n",
            r.mesh, r.vertices, r.triangles, r.with_center, r.threads, r.millis
        );
    }
    s
}
