//! The bench's mesh-kind rows: LBS, DQS and `cor` on the three kinds of input
//! (`procedural::MeshKind`: chain, random, realistic), through each LBS
//! path and the portable kernels, against memcpy of the same bytes, in
//! interleaved bursts. Each row names its mesh, its joint-set count and
//! mean run, and the path it took; the row of the mesh's own choice is
//! marked, so a wrong choice shows as a faster unmarked row beside it.

use std::time::Duration;

use serde::Serialize;

use super::measure::{ROUNDS, copy_bytes, time_burst};
use crate::procedural::MeshKind;
use crate::skin::{
    Backend, DeformOptions, Frame, JointCache, LbsPath, Method, MethodKind, Pose, SkinnedMesh,
    Threads, deform_with, reference,
};

/// One row.
#[derive(Debug, Clone, Serialize)]
pub struct MeshRow {
    /// `chain`, `random` or `realistic`.
    pub mesh: String,
    /// Distinct joint sets.
    pub sets: usize,
    /// Mean run of consecutive vertices with the same set.
    pub mean_run: f32,
    /// `lbs`, `dqs` or `cor`.
    pub method: String,
    /// Influences per vertex.
    pub influences: usize,
    /// Vertices.
    pub vertices: usize,
    /// Threads.
    pub threads: usize,
    /// Whether normals were computed.
    pub normals: bool,
    /// `grouped`, `per_vertex`, or `portable` (the portable kernels, per vertex).
    pub path: String,
    /// Whether this is the path the mesh chooses itself.
    pub chosen: bool,
    /// Millions of vertices per second (median frame).
    pub mvert_per_s: f64,
    /// Over memcpy of 24 bytes per vertex, same size and threads.
    pub vs_memcpy: f64,
    /// Largest distance from the scalar reference, over the bbox diagonal.
    pub max_rel_error: f64,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct MeshBench {
    /// Vertex counts.
    pub sizes: Vec<usize>,
    /// Thread counts.
    pub threads: Vec<usize>,
    /// Kinds of mesh.
    pub kinds: Vec<MeshKind>,
    /// Time per row, over all bursts.
    pub min_time: Duration,
}

struct Row<'m> {
    method: MethodKind,
    influences: usize,
    normals: bool,
    mesh: &'m SkinnedMesh,
    /// `None`: the portable kernels.
    path: Option<LbsPath>,
    cache: JointCache,
    frame: Frame,
    samples: Vec<f64>,
}

fn median(s: &mut [f64]) -> f64 {
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// A reference result: `(influences, method, normals)`, then the positions
/// and (when asked) normals.
type Reference = (
    (usize, MethodKind, bool),
    (Vec<[f32; 3]>, Option<Vec<[f32; 3]>>),
);

/// Runs the rows. Fails if a row disagrees with the reference by more
/// than `agreement` of the bbox diagonal.
pub fn run(
    cfg: &MeshBench,
    pose_for: impl Fn(&SkinnedMesh) -> Pose,
    agreement: f64,
    mut progress: impl FnMut(&str),
) -> Result<Vec<MeshRow>, String> {
    let backend = Backend::detect();
    let mut out = Vec::new();
    for &n in &cfg.sizes {
        for &kind in &cfg.kinds {
            let meshes = kind_meshes(kind, n)?;
            // One pose per kind (same skeleton for every K).
            let pose = pose_for(&meshes[0].1);
            let refs = references(&meshes, &pose)?;
            for &threads in &cfg.threads {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| e.to_string())?;
                let mut rows = timed_rows(&meshes, n);
                progress(&format!(
                    "{} n={n} threads={threads}: {} rows, interleaved",
                    kind.as_str(),
                    rows.len() + 1
                ));
                let src = vec![1u8; n * 24];
                let mut dst = vec![0u8; n * 24];
                let burst = cfg.min_time / ROUNDS;
                let timing = Timing {
                    threads,
                    backend,
                    burst,
                };
                let mut memcpy_samples =
                    pool.install(|| time_interleaved(&timing, &pose, &src, &mut dst, &mut rows))?;
                let memcpy = n as f64 / median(&mut memcpy_samples) / 1e6;
                for r in rows.iter_mut() {
                    out.push(mesh_row(kind, r, &refs, n, threads, memcpy, agreement)?);
                }
            }
        }
    }
    Ok(out)
}

/// The meshes of `kind` with `n` vertices and 1, 2 and 4 influences, each
/// with a center of rotation on every vertex of two influences or more (as
/// a rig's blended vertices have), for the `cor` rows.
fn kind_meshes(kind: MeshKind, n: usize) -> Result<Vec<(usize, SkinnedMesh)>, String> {
    [1usize, 2, 4]
        .into_iter()
        .map(|k| {
            let mesh = kind.build(n, 64, k).map_err(|e| e.to_string())?;
            Ok((k, with_centers(mesh)?))
        })
        .collect::<Result<_, _>>()
}

/// `mesh` with centers: the kernel's cost does not depend on where they
/// are, only on which vertices have one. These meshes have no triangles;
/// each blended vertex's center is its bind position moved a little.
fn with_centers(mesh: SkinnedMesh) -> Result<SkinnedMesh, String> {
    let infl = mesh.influences();
    let points = (0..mesh.vertex_count()).map(|v| {
        let p = mesh.positions()[v];
        (infl.vertex(v).filter(|&(_, w)| w > 0.0).count() > 1).then_some([p[0] + 0.05, p[1], p[2]])
    });
    let centers = crate::skin::centers::Centers::from_points(points.collect::<Vec<_>>())
        .ok_or("a bench mesh's center is not finite")?;
    mesh.with_centers(centers).map_err(|e| e.to_string())
}

/// The methods of these rows.
const METHODS: [MethodKind; 3] = [MethodKind::Lbs, MethodKind::Dqs, MethodKind::Cor];

/// The core method of a row (none of them takes a binding).
fn method_of(method: MethodKind) -> Method<'static> {
    match method {
        MethodKind::Dqs => Method::Dqs,
        MethodKind::Cor => Method::Cor,
        _ => Method::Lbs,
    }
}

/// The scalar reference of LBS and DQS on every mesh, without and with
/// normals.
fn references(meshes: &[(usize, SkinnedMesh)], pose: &Pose) -> Result<Vec<Reference>, String> {
    let mut refs = Vec::new();
    for (k, mesh) in meshes {
        for method in METHODS {
            for normals in [false, true] {
                let r = reference::deform(mesh, pose, method_of(method), normals)
                    .map_err(|e| e.to_string())?;
                refs.push(((*k, method, normals), (r.positions, r.normals)));
            }
        }
    }
    Ok(refs)
}

/// One row with its own workspace per mesh, method, normals choice and
/// path (grouped, per vertex, the portable kernels).
fn timed_rows(meshes: &[(usize, SkinnedMesh)], n: usize) -> Vec<Row<'_>> {
    let mut rows: Vec<Row> = Vec::new();
    for (k, mesh) in meshes {
        for method in METHODS {
            for normals in [false, true] {
                for path in [Some(LbsPath::Grouped), Some(LbsPath::PerVertex), None] {
                    rows.push(Row {
                        method,
                        influences: *k,
                        normals,
                        mesh,
                        path,
                        cache: JointCache::new(mesh.skeleton()),
                        frame: Frame::new(n, normals),
                        samples: Vec::new(),
                    });
                }
            }
        }
    }
    rows
}

/// How the rows are timed: threads, the detected kernels, time per burst.
struct Timing {
    threads: usize,
    backend: Backend,
    burst: Duration,
}

impl Timing {
    /// The options of a row on `path` (`None`: the portable kernels, per
    /// vertex).
    fn options(&self, path: Option<LbsPath>) -> DeformOptions {
        DeformOptions {
            threads: if self.threads == 1 {
                Threads::Single
            } else {
                Threads::Auto
            },
            backend: if path.is_some() {
                self.backend
            } else {
                Backend::Portable
            },
            path: path.or(Some(LbsPath::PerVertex)),
        }
    }
}

/// Times memcpy of `src` into `dst` and every row in `ROUNDS` turns of a
/// burst each; returns the memcpy samples (each row keeps its own).
fn time_interleaved(
    timing: &Timing,
    pose: &Pose,
    src: &[u8],
    dst: &mut [u8],
    rows: &mut [Row],
) -> Result<Vec<f64>, String> {
    let burst = timing.burst;
    let mut memcpy_samples = Vec::new();
    for _ in 0..ROUNDS {
        time_burst(burst, &mut memcpy_samples, || {
            copy_bytes(timing.threads, src, dst);
            Ok::<(), String>(())
        })?;
        for r in rows.iter_mut() {
            let m = method_of(r.method);
            let opts = timing.options(r.path);
            let mut samples = std::mem::take(&mut r.samples);
            time_burst(burst, &mut samples, || {
                deform_with(r.mesh, pose, m, &mut r.cache, &mut r.frame, opts)
                    .map_err(|e| e.to_string())
            })?;
            r.samples = samples;
        }
    }
    Ok(memcpy_samples)
}

/// The table row of one timed row of `kind`, once its last frame agrees
/// with the reference within `agreement`.
fn mesh_row(
    kind: MeshKind,
    r: &mut Row,
    refs: &[Reference],
    n: usize,
    threads: usize,
    memcpy: f64,
    agreement: f64,
) -> Result<MeshRow, String> {
    let want = &refs
        .iter()
        .find(|(key, _)| *key == (r.influences, r.method, r.normals))
        .expect("computed above")
        .1;
    let err = super::measure::max_rel_error(r.frame.positions(), &want.0);
    let nerr = super::measure::max_normal_error(r.frame.normals(), want.1.as_deref());
    if err > agreement || nerr > super::measure::NORMAL_AGREEMENT {
        return Err(format!(
            "{} {} k={} n={n} normals={} path={:?}: positions {err:e} of the bbox diagonal, normals {nerr:e}, from the reference",
            kind.as_str(),
            r.method.as_str(),
            r.influences,
            r.normals,
            r.path
        ));
    }
    let layout = r.mesh.set_layout();
    let mvps = n as f64 / median(&mut r.samples) / 1e6;
    Ok(MeshRow {
        mesh: kind.as_str().into(),
        sets: layout.sets,
        mean_run: layout.mean_run,
        method: r.method.as_str().into(),
        influences: r.influences,
        vertices: n,
        threads,
        normals: r.normals,
        path: r.path.map_or("portable", LbsPath::as_str).into(),
        chosen: r.path == Some(r.mesh.lbs_path_for(r.normals)),
        mvert_per_s: mvps,
        vs_memcpy: mvps / memcpy,
        max_rel_error: err,
    })
}

/// The rows as a table.
pub fn table(rows: &[MeshRow]) -> String {
    let mut s = format!(
        "{:<10} {:>7} {:>6} {:<4} {:>4} {:>8} {:>3} {:>7} {:<11} {:>10} {:>8} {:>8}\n",
        "mesh",
        "sets",
        "run",
        "meth",
        "infl",
        "vertices",
        "thr",
        "normals",
        "path",
        "Mvert/s",
        "/memcpy",
        "rel.err"
    );
    for r in rows {
        s += &format!(
            "{:<10} {:>7} {:>6.1} {:<4} {:>4} {:>8} {:>3} {:>7} {:<11} {:>10.1} {:>8.2} {:>8.1e}\n",
            r.mesh,
            r.sets,
            r.mean_run,
            r.method,
            r.influences,
            r.vertices,
            r.threads,
            r.normals,
            format!("{}{}", r.path, if r.chosen { "*" } else { "" }),
            r.mvert_per_s,
            r.vs_memcpy,
            r.max_rel_error
        );
    }
    s
}
