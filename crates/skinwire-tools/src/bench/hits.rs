//! Surface-query rows (issue 28): on the paper's two-bone cylinder refined
//! to 100k vertices (1,563 rings of 64, 200k triangles: a real surface;
//! the chain meshes of the other rows have no triangles), bent at the
//! elbow, the tree's refit against the LBS frame of the same mesh (two
//! influences a vertex where the rings blend), and 1,000 rays and 1,000
//! nearest-point queries once the frame is deformed and refitted, one
//! thread. Every tenth ray and point is checked against testing every
//! triangle first.

use std::time::Duration;

use serde::Serialize;

use super::measure::{ROUNDS, median, time_burst};
use crate::procedural::{ArmSpec, SplitMix, cylinder_arm, cylinder_arm_triangles};
use crate::skin::hits::{
    Aabb, Bvh, HitMode, QueryPoint, Ray, Triangles, nearest, nearest_brute, raycast, raycast_brute,
};
use crate::skin::{
    DeformOptions, Frame, JointCache, Method, Pose, SkinnedMesh, Threads, deform_with,
};

/// Vertices of the rows' mesh.
pub const VERTICES: usize = 100_000;
/// Rays and points a query row times.
pub const QUERIES: usize = 1000;

/// One surface-query row.
#[derive(Debug, Clone, Serialize)]
pub struct HitsRow {
    /// `lbs_frame`, `refit`, `raycast_1000` or `nearest_1000`.
    pub what: &'static str,
    /// Triangles of the mesh.
    pub triangles: usize,
    /// Median time of one call, microseconds.
    pub micros: f64,
    /// This row's time over the LBS frame's (the refit goal: ≤ 0.3).
    pub vs_lbs: f64,
}

/// The arm of the rows: 64 segments a ring, rings enough for [`VERTICES`].
fn arm() -> ArmSpec {
    ArmSpec {
        rings: VERTICES / 64,
        segments: 64,
        ..ArmSpec::default()
    }
}

/// Rays from around the frame's box through its vertices, and points
/// near them.
fn queries(frame: &[[f32; 3]]) -> (Vec<Ray>, Vec<QueryPoint>) {
    let mut b = Aabb::EMPTY;
    frame.iter().for_each(|p| b.grow(*p));
    let mut rng = SplitMix(28);
    let size = (0..3).map(|k| b.max[k] - b.min[k]).fold(0.0, f32::max);
    let rays = (0..QUERIES)
        .map(|_| {
            let target = frame[rng.next_u64() as usize % frame.len()];
            let o: [f32; 3] =
                std::array::from_fn(|k| (b.min[k] + b.max[k]) / 2.0 + size * rng.signed());
            let d = std::array::from_fn(|k| target[k] - o[k]);
            Ray::new(o, d, None)
                .unwrap_or_else(|_| Ray::new(o, [1.0, 0.0, 0.0], None).expect("a unit direction"))
        })
        .collect();
    let points = (0..QUERIES)
        .filter_map(|_| {
            let v = frame[rng.next_u64() as usize % frame.len()];
            QueryPoint::new(std::array::from_fn(|k| v[k] + 0.05 * size * rng.signed())).ok()
        })
        .collect();
    (rays, points)
}

/// The rows, `min_time` each.
pub fn run(pose_of: fn(&SkinnedMesh) -> Pose, min_time: Duration) -> Result<Vec<HitsRow>, String> {
    let mesh = cylinder_arm(arm()).map_err(|e| e.to_string())?;
    let n = mesh.vertex_count();
    let pose = pose_of(&mesh);
    let tris = Triangles::new(cylinder_arm_triangles(arm()), n).map_err(|e| e.to_string())?;
    let t = tris.len();
    let bvh = Bvh::build(tris.clone(), mesh.positions()).map_err(|e| e.to_string())?;
    let opts = DeformOptions {
        threads: Threads::Single,
        ..DeformOptions::default()
    };
    let mut cache = JointCache::new(mesh.skeleton());
    let mut frame = Frame::new(n, false);
    let mut deform = || {
        deform_with(&mesh, &pose, Method::Lbs, &mut cache, &mut frame, opts)
            .map_err(|e| e.to_string())
    };
    deform()?;
    let posed = frame.positions().to_vec();
    let mut boxes = Vec::new();
    bvh.refit(&posed, &mut boxes).map_err(|e| e.to_string())?;
    let (rays, points) = queries(&posed);
    check(&bvh, &boxes, &tris, &posed, &rays, &points)?;
    let burst = min_time / ROUNDS;
    let mut samples: [Vec<f64>; 4] = Default::default();
    let mut out = Vec::new();
    let err = |e: crate::skin::hits::HitError| e.to_string();
    for _ in 0..ROUNDS {
        time_burst(burst, &mut samples[0], || {
            deform_with(&mesh, &pose, Method::Lbs, &mut cache, &mut frame, opts)
                .map_err(|e| e.to_string())
        })?;
        time_burst(burst, &mut samples[1], || {
            bvh.refit(&posed, &mut boxes).map_err(err)
        })?;
        time_burst(burst, &mut samples[2], || {
            for r in &rays {
                raycast(&bvh, &boxes, &posed, r, HitMode::Closest, &mut out).map_err(err)?;
            }
            Ok::<(), String>(())
        })?;
        time_burst(burst, &mut samples[3], || {
            for q in &points {
                nearest(&bvh, &boxes, &posed, q, f64::INFINITY).map_err(err)?;
            }
            Ok::<(), String>(())
        })?;
    }
    let base = median(&mut samples[0].clone());
    Ok(["lbs_frame", "refit", "raycast_1000", "nearest_1000"]
        .into_iter()
        .zip(samples.iter_mut())
        .map(|(what, s)| {
            let m = median(s);
            HitsRow {
                what,
                triangles: t,
                micros: m * 1e6,
                vs_lbs: m / base,
            }
        })
        .collect())
}

/// The tree's answers against every triangle's, on every tenth ray and
/// point (every triangle is slow: 200k tests a query).
fn check(
    bvh: &Bvh,
    boxes: &[Aabb],
    tris: &Triangles,
    posed: &[[f32; 3]],
    rays: &[Ray],
    points: &[QueryPoint],
) -> Result<(), String> {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for r in rays.iter().step_by(10) {
        raycast(bvh, boxes, posed, r, HitMode::Closest, &mut a).map_err(|e| e.to_string())?;
        raycast_brute(tris, posed, r, HitMode::Closest, &mut b).map_err(|e| e.to_string())?;
        if a != b {
            return Err(format!(
                "hits bench: the tree and every triangle differ on {r:?}"
            ));
        }
    }
    for q in points.iter().step_by(10) {
        let x = nearest(bvh, boxes, posed, q, f64::INFINITY).map_err(|e| e.to_string())?;
        let y = nearest_brute(tris, posed, q, f64::INFINITY).map_err(|e| e.to_string())?;
        if x != y {
            return Err(format!(
                "hits bench: the tree and every triangle differ on {q:?}"
            ));
        }
    }
    Ok(())
}

/// The rows as a table.
pub fn table(rows: &[HitsRow]) -> String {
    let mut s = format!(
        "\nSurface queries on a {VERTICES}-vertex arm, one thread (goals: refit ≤ 0.3× LBS; 1,000 rays ≤ 1 ms)\n{:<14} {:>10} {:>12} {:>8}\n",
        "what", "triangles", "µs", "vs LBS"
    );
    for r in rows {
        s += &format!(
            "{:<14} {:>10} {:>12.1} {:>8.3}\n",
            r.what, r.triangles, r.micros, r.vs_lbs
        );
    }
    s
}
