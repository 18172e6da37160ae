//! The skinning benchmark behind `skinwire bench` and `cargo bench`.
//!
//! One run times every method on synthetic meshes (a 64-joint chain) next to
//! two baselines measured in the same run: the scalar reference
//! implementation, and a memcpy that moves as many bytes per vertex as LBS
//! with 4 influences (36 read + 12 written = 48): it copies 24 bytes per
//! vertex, 24 read and 24 written. Figures are ratios within the run, because
//! the machines are shared and noisy.
//!
//! Before printing, every fast result is checked against the reference on
//! the same mesh and pose (within 1e-5 of the mesh's bounding-box diagonal).
//!
//! The paper's rows (`paper`): 1:4 subdivision near the elbow of the
//! built-in arm and of a 100k-vertex arm (input triangles per second), and
//! LBS against bones blending on each original and 1:4 mesh, one thread,
//! with bones blending's time over LBS's (the paper's Tables 1–2 ratio).
//!
//! One thread also times the `q16` wire encoding of an LBS frame
//! (`encode_q16`: bounds, then quantise; `encode_q16_stream`: one pass over
//! the last frame's box) and LBS straight into q16 positions
//! (`lbs_into_q16`, as a stream does), against the same memcpy.

pub mod centers;
pub mod codec;
pub mod hits;
pub mod measure;
pub mod meshes;
pub mod morph;

pub use measure::NORMAL_AGREEMENT;
use measure::{ROUNDS, copy_bytes, max_normal_error, max_rel_error, median, pool_of, time_burst};

use std::time::{Duration, Instant};

use glam::{Quat, Vec3};
use serde::Serialize;

use crate::procedural::{SplitMix, bench_mesh};
use crate::skin::pose::RawJointPose;
use crate::skin::{
    Backend, BonesBlendingBinding, DeformOptions, Frame, JointCache, Method, MethodKind, Pose,
    SkinnedMesh, Threads, deform_with, reference,
};
use crate::wire::frame::{Encoding, Q16Hint, encode_q16, encode_q16_hinted};

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Mesh sizes in vertices.
    pub sizes: Vec<usize>,
    /// Thread counts to run each row with.
    pub threads: Vec<usize>,
    /// Joints in the synthetic chain.
    pub joints: usize,
    /// Minimum time spent on each row.
    pub min_time: Duration,
    /// Also time the scalar reference (slow at 1M vertices).
    pub reference: bool,
    /// Also run the paper's rows: subdivision and the Tables 1–2 arms.
    pub paper: bool,
    /// Mesh kinds for the path rows (`meshes`); empty skips them.
    pub mesh_kinds: Vec<crate::procedural::MeshKind>,
    /// Also run the stream codec rows (`codec`).
    pub codec: bool,
    /// Also run the morph-target rows (`morph`).
    pub morph: bool,
    /// Also run the surface-query rows (`hits`).
    pub hits: bool,
    /// Also run the centers-of-rotation precompute rows (`centers`).
    pub centers: bool,
}

impl BenchConfig {
    /// The default: 10k, 100k and 1M vertices, one thread and all.
    pub fn standard(threads: Option<usize>) -> Self {
        let all = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self {
            sizes: vec![10_000, 100_000, 1_000_000],
            threads: match threads {
                Some(t) => vec![t.max(1)],
                None if all > 1 => vec![1, all],
                None => vec![1],
            },
            joints: 64,
            min_time: Duration::from_millis(300),
            reference: true,
            paper: true,
            mesh_kinds: crate::procedural::MeshKind::ALL.to_vec(),
            codec: true,
            morph: true,
            hits: true,
            centers: true,
        }
    }
}

/// One line of the table.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// `rigid`, `lbs`, `bones_blending`, `dqs`, `scalar_reference_<method>`, `memcpy`,
    /// `encode_q16`, `encode_q16_stream` or `lbs_into_q16`.
    pub method: String,
    /// Influences per vertex of the mesh.
    pub influences: usize,
    /// Vertices.
    pub vertices: usize,
    /// Threads.
    pub threads: usize,
    /// Whether normals were computed.
    pub normals: bool,
    /// Millions of vertices per second, from the median frame time.
    pub mvert_per_s: f64,
    /// This row over the memcpy row of the same size and threads.
    pub vs_memcpy: Option<f64>,
    /// This row over the scalar reference of the same method, size and normals.
    pub vs_reference: Option<f64>,
    /// Largest distance from the reference result, over the bbox diagonal.
    pub max_rel_error: Option<f64>,
    /// Subdivision rows: millions of input triangles per second.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mtri_per_s: Option<f64>,
    /// Paper rows: this row's frame time over LBS's on the same mesh (the
    /// ratio of the paper's Tables 1–2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vs_lbs: Option<f64>,
}

/// A whole run.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Kernel set that ran.
    pub backend: String,
    /// CPU model, from /proc/cpuinfo where available.
    pub cpu: String,
    /// The rows.
    pub rows: Vec<BenchRow>,
    /// LBS and DQS on each mesh kind through each path.
    pub meshes: Vec<meshes::MeshRow>,
    /// Stream codecs over clips in motion.
    pub codec: Vec<codec::CodecRow>,
    /// LBS-4 with morph targets active.
    pub morph: Vec<morph::MorphRow>,
    /// Surface queries: refit, raycasts, nearest points.
    pub hits: Vec<hits::HitsRow>,
    /// The `cor` method's precompute.
    pub centers: Vec<centers::CentersRow>,
}

struct Case {
    kind: MethodKind,
    influences: usize,
}

const CASES: [Case; 6] = [
    Case {
        kind: MethodKind::Rigid,
        influences: 4,
    },
    Case {
        kind: MethodKind::Lbs,
        influences: 1,
    },
    Case {
        kind: MethodKind::Lbs,
        influences: 2,
    },
    Case {
        kind: MethodKind::Lbs,
        influences: 4,
    },
    Case {
        kind: MethodKind::BonesBlending,
        influences: 4,
    },
    Case {
        kind: MethodKind::Dqs,
        influences: 4,
    },
];

/// Agreement bound between fast and reference, relative to the bbox diagonal.
pub const AGREEMENT: f64 = 1e-5;
/// The bound on the mesh-kind rows' positions (they include DQS on random
/// weights, whose blends are far from rigid).
pub const AGREEMENT_MESH_KINDS: f64 = 1e-4;

fn bench_pose(mesh: &SkinnedMesh) -> Pose {
    let skel = mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    let mut rng = SplitMix(7);
    for j in skel.joints() {
        let axis = Vec3::new(rng.signed(), rng.signed(), rng.signed()).normalize_or(Vec3::Z);
        let q = Quat::from_axis_angle(axis, 0.3 + 0.6 * rng.unit());
        let raw = RawJointPose {
            delta_rotation: Some(q.to_array()),
            ..Default::default()
        };
        // Joint labels come from the skeleton itself, so this cannot fail.
        let _ = pose.set_raw(skel, &j.get().to_string(), &raw);
    }
    pose
}

/// The worst case for bones blending: every vertex bound, `0 < t < 1`.
fn worst_case_binding(mesh: &SkinnedMesh) -> Result<BonesBlendingBinding, String> {
    let skel = mesh.skeleton();
    let mut rng = SplitMix(11);
    let assignments: Vec<_> = (0..mesh.vertex_count())
        .map(|v| {
            let j = mesh.influences().dominant(v).max(1);
            Ok((
                v,
                skel.index(j).map_err(|e| e.to_string())?,
                0.05 + 0.9 * rng.unit(),
            ))
        })
        .collect::<Result<_, String>>()?;
    BonesBlendingBinding::from_assignments(mesh, &assignments).map_err(|e| e.to_string())
}

/// A reference result: method, influences, normals, positions, seconds.
type RefResult = (MethodKind, usize, bool, Reference, f64);

/// A reference deform's positions and (when asked) normals.
type Reference = (Vec<[f32; 3]>, Option<Vec<[f32; 3]>>);

/// One timed row: a method on a mesh with its own workspace.
struct Run<'m> {
    kind: MethodKind,
    influences: usize,
    normals: bool,
    mesh: &'m SkinnedMesh,
    cache: JointCache,
    frame: Frame,
    samples: Vec<f64>,
}

impl Run<'_> {
    fn frame_once(
        &mut self,
        pose: &Pose,
        binding: &BonesBlendingBinding,
        opts: DeformOptions,
    ) -> Result<(), String> {
        let method = self.kind.with(binding);
        deform_with(
            self.mesh,
            pose,
            method,
            &mut self.cache,
            &mut self.frame,
            opts,
        )
        .map_err(|e| e.to_string())
    }
}

/// Runs the benchmark. Fails if any fast path disagrees with the reference.
pub fn run(config: &BenchConfig, mut progress: impl FnMut(&str)) -> Result<BenchReport, String> {
    let backend = Backend::detect();
    let mut rows = Vec::new();
    for &n in &config.sizes {
        chain_rows(config, backend, n, &mut rows, &mut progress)?;
    }
    if config.paper {
        progress("paper: subdivision and the Tables 1-2 arms");
        rows.extend(paper_rows(config.min_time)?);
    }
    let meshes = if config.mesh_kinds.is_empty() {
        Vec::new()
    } else {
        meshes::run(
            &meshes::MeshBench {
                sizes: config.sizes.clone(),
                threads: config.threads.clone(),
                kinds: config.mesh_kinds.clone(),
                min_time: config.min_time,
            },
            bench_pose,
            AGREEMENT_MESH_KINDS,
            &mut progress,
        )?
    };
    let codec = if config.codec {
        progress("codec: q16 and mq16 over clips in motion");
        codec::run(config.min_time)?
    } else {
        Vec::new()
    };
    let morph = if config.morph {
        progress("morph: LBS-4 with 0, 8 and 52 of 52 sparse targets active");
        morph::run(bench_pose, &config.threads, config.min_time)?
    } else {
        Vec::new()
    };
    let hits = if config.hits {
        progress("hits: refit, 1,000 rays and 1,000 nearest points on 100k vertices");
        hits::run(bench_pose, config.min_time)?
    } else {
        Vec::new()
    };
    let centers = if config.centers {
        progress("centers: the cor method's precompute on 100k vertices");
        centers::run(config.min_time)?
    } else {
        Vec::new()
    };
    Ok(BenchReport {
        centers,
        backend: backend.as_str().into(),
        cpu: cpu_model(),
        rows,
        meshes,
        codec,
        morph,
        hits,
    })
}

/// The chain meshes of one size (1, 2 and 4 influences per vertex), with
/// the pose and the bones blending binding every row on them shares.
struct Chain {
    n: usize,
    meshes: Vec<(usize, SkinnedMesh)>,
    binding: BonesBlendingBinding,
    pose: Pose,
}

impl Chain {
    /// Builds the chain meshes of `n` vertices over `joints` joints.
    fn build(n: usize, joints: usize) -> Result<Self, String> {
        let meshes: Vec<(usize, SkinnedMesh)> = [1, 2, 4]
            .into_iter()
            .map(|k| {
                bench_mesh(n, joints, k)
                    .map(|m| (k, m))
                    .map_err(|e| e.to_string())
            })
            .collect::<Result<_, _>>()?;
        let binding = worst_case_binding(mesh_with(&meshes, 4))?;
        let pose = bench_pose(mesh_with(&meshes, 4));
        Ok(Self {
            n,
            meshes,
            binding,
            pose,
        })
    }

    /// The mesh with `k` influences per vertex.
    fn mesh(&self, k: usize) -> &SkinnedMesh {
        mesh_with(&self.meshes, k)
    }
}

/// The mesh of `meshes` with `k` influences per vertex.
fn mesh_with(meshes: &[(usize, SkinnedMesh)], k: usize) -> &SkinnedMesh {
    &meshes
        .iter()
        .find(|(kk, _)| *kk == k)
        .expect("built above")
        .1
}

/// Appends the rows of one size: the chain's on each thread count, then
/// (with `config.reference`) the scalar reference's.
fn chain_rows(
    config: &BenchConfig,
    backend: Backend,
    n: usize,
    rows: &mut Vec<BenchRow>,
    progress: &mut impl FnMut(&str),
) -> Result<(), String> {
    let chain = Chain::build(n, config.joints)?;
    let refs = reference_results(&chain, progress)?;
    for &threads in &config.threads {
        thread_rows(config, backend, &chain, &refs, threads, rows, progress)?;
    }
    if config.reference {
        scalar_reference_rows(n, &refs, rows);
    }
    Ok(())
}

/// The scalar reference's result and time for every case, without and
/// with normals.
fn reference_results(
    chain: &Chain,
    progress: &mut impl FnMut(&str),
) -> Result<Vec<RefResult>, String> {
    let n = chain.n;
    // Reference results (and timings) once per method and normals choice.
    let mut refs: Vec<RefResult> = Vec::new();
    for case in &CASES {
        for normals in [false, true] {
            let mesh = chain.mesh(case.influences);
            let method = case.kind.with(&chain.binding);
            progress(&format!(
                "reference {} k={} n={n} normals={normals}",
                case.kind.as_str(),
                case.influences
            ));
            let t0 = Instant::now();
            let r =
                reference::deform(mesh, &chain.pose, method, normals).map_err(|e| e.to_string())?;
            let secs = t0.elapsed().as_secs_f64();
            refs.push((
                case.kind,
                case.influences,
                normals,
                (r.positions, r.normals),
                secs,
            ));
        }
    }
    Ok(refs)
}

/// Appends the chain's rows on `threads` threads: memcpy, the q16 codec
/// rows (one thread only), then every case, each checked against the
/// reference.
fn thread_rows(
    config: &BenchConfig,
    backend: Backend,
    chain: &Chain,
    refs: &[RefResult],
    threads: usize,
    rows: &mut Vec<BenchRow>,
    progress: &mut impl FnMut(&str),
) -> Result<(), String> {
    let n = chain.n;
    let (pool, mode) = pool_of(threads)?;
    let opts = DeformOptions {
        threads: mode,
        backend,
        // The chain's own choice (grouped): these rows are the
        // chain's; `meshes` compares the paths.
        path: None,
    };
    let mut baselines = Baselines::new(chain, threads, opts, backend)?;
    let mut runs = chain_runs(chain);
    progress(&format!(
        "n={n} threads={threads}: {} rows, interleaved",
        runs.len() + 1
    ));
    let burst = config.min_time / ROUNDS;
    let (mut memcpy_samples, mut codec_samples) =
        pool.install(|| time_interleaved(chain, opts, burst, &mut baselines, &mut runs))?;
    let memcpy = n as f64 / median(&mut memcpy_samples) / 1e6;
    rows.push(baseline_row("memcpy", n, threads, memcpy, 1.0));
    for (name, samples) in CODEC_ROWS.iter().zip(codec_samples.iter_mut()) {
        if samples.is_empty() {
            continue;
        }
        let mvps = n as f64 / median(samples) / 1e6;
        rows.push(baseline_row(name, n, threads, mvps, mvps / memcpy));
    }
    for r in runs.iter_mut() {
        rows.push(case_row(r, refs, n, threads, memcpy)?);
    }
    Ok(())
}

/// The codec rows' names, in the order `Baselines::codec_once` numbers them.
const CODEC_ROWS: [&str; 3] = ["encode_q16", "encode_q16_stream", "lbs_into_q16"];

/// What the chain's rows are measured against: memcpy of 24 bytes per
/// vertex, and the q16 wire encoding of one LBS frame.
struct Baselines<'c> {
    threads: usize,
    backend: Backend,
    mesh: &'c SkinnedMesh,
    pose: &'c Pose,
    src: Vec<u8>,
    dst: Vec<u8>,
    wire_frame: Frame,
    q16_out: Vec<u8>,
    hint: Q16Hint,
    fused_q: Vec<[u16; 3]>,
    fused_cache: JointCache,
}

impl<'c> Baselines<'c> {
    /// The buffers of the baselines, and the LBS frame the codec rows encode.
    fn new(
        chain: &'c Chain,
        threads: usize,
        opts: DeformOptions,
        backend: Backend,
    ) -> Result<Self, String> {
        let n = chain.n;
        let mesh = chain.mesh(4);
        // memcpy baseline: 24 bytes per vertex copied.
        let src = vec![1u8; n * 24];
        let dst = vec![0u8; n * 24];
        // The wire encoding of one LBS frame, timed on one thread only.
        let wire_frame = {
            let mut f = Frame::new(n, false);
            deform_with(
                mesh,
                &chain.pose,
                Method::Lbs,
                &mut JointCache::new(mesh.skeleton()),
                &mut f,
                opts,
            )
            .map_err(|e| e.to_string())?;
            f
        };
        Ok(Self {
            threads,
            backend,
            mesh,
            pose: &chain.pose,
            src,
            dst,
            wire_frame,
            q16_out: vec![0u8; Encoding::Q16.frame_len(n, false)],
            hint: Q16Hint::default(),
            fused_q: vec![[0u16; 3]; n],
            fused_cache: JointCache::new(mesh.skeleton()),
        })
    }

    /// Copies the memcpy baseline's bytes once.
    fn memcpy(&mut self) {
        copy_bytes(self.threads, &self.src, &mut self.dst);
    }

    /// Encodes the LBS frame as q16 once: in one pass over the last frame's
    /// box when `stream`, else bounds then quantise.
    fn encode(&mut self, stream: bool) -> Result<(), String> {
        let r = if stream {
            encode_q16_hinted(0, &self.wire_frame, &mut self.q16_out, &mut self.hint)
        } else {
            encode_q16(0, &self.wire_frame, &mut self.q16_out)
        };
        std::hint::black_box(&mut self.q16_out);
        r.map_err(|e| e.to_string())
    }

    /// Deforms with LBS straight into q16 positions once, as a stream does.
    fn fused(&mut self) -> Result<(), String> {
        crate::skin::deform_lbs_quantised(
            self.mesh,
            self.pose,
            &mut self.fused_cache,
            self.backend,
            &mut self.fused_q,
            None,
        )
        .map_err(|e| e.to_string())?;
        std::hint::black_box(&mut self.fused_q);
        Ok(())
    }

    /// Runs the codec row numbered `row` of `CODEC_ROWS` once.
    fn codec_once(&mut self, row: usize) -> Result<(), String> {
        if row == 2 {
            self.fused()
        } else {
            self.encode(row == 1)
        }
    }
}

/// One run with its own workspace per case, without and with normals.
fn chain_runs(chain: &Chain) -> Vec<Run<'_>> {
    let mut runs: Vec<Run> = Vec::new();
    for case in &CASES {
        for normals in [false, true] {
            let mesh = chain.mesh(case.influences);
            runs.push(Run {
                kind: case.kind,
                influences: case.influences,
                normals,
                mesh,
                cache: JointCache::new(mesh.skeleton()),
                frame: Frame::new(chain.n, normals),
                samples: Vec::new(),
            });
        }
    }
    runs
}

/// Times memcpy, the codec rows (one thread only) and every run in
/// `ROUNDS` turns of `burst` each; returns the memcpy and codec samples
/// (each run keeps its own).
fn time_interleaved(
    chain: &Chain,
    opts: DeformOptions,
    burst: Duration,
    baselines: &mut Baselines,
    runs: &mut [Run],
) -> Result<(Vec<f64>, [Vec<f64>; 3]), String> {
    // Rows take turns in bursts: each burst starts with one untimed
    // frame (so the row's data is as warm as in steady use), and the
    // rounds spread a slow spell of the shared machine over every row.
    let mut memcpy_samples = Vec::new();
    let mut codec_samples = [Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..ROUNDS {
        time_burst(burst, &mut memcpy_samples, || {
            baselines.memcpy();
            Ok::<(), String>(())
        })?;
        for (row, samples) in codec_samples.iter_mut().enumerate() {
            if baselines.threads != 1 {
                break;
            }
            time_burst(burst, samples, || baselines.codec_once(row))?;
        }
        for r in runs.iter_mut() {
            let mut samples = std::mem::take(&mut r.samples);
            time_burst(burst, &mut samples, || {
                r.frame_once(&chain.pose, &chain.binding, opts)
            })?;
            r.samples = samples;
        }
    }
    Ok((memcpy_samples, codec_samples))
}

/// A memcpy or codec row: no influences, normals or reference.
fn baseline_row(method: &str, n: usize, threads: usize, mvps: f64, vs_memcpy: f64) -> BenchRow {
    BenchRow {
        method: method.into(),
        influences: 0,
        vertices: n,
        threads,
        normals: false,
        mvert_per_s: mvps,
        vs_memcpy: Some(vs_memcpy),
        vs_reference: None,
        max_rel_error: None,
        mtri_per_s: None,
        vs_lbs: None,
    }
}

/// The row of one timed case, once its last frame agrees with the reference.
fn case_row(
    r: &mut Run,
    refs: &[RefResult],
    n: usize,
    threads: usize,
    memcpy: f64,
) -> Result<BenchRow, String> {
    let (_, _, _, want, _) = refs
        .iter()
        .find(|x| x.0 == r.kind && x.1 == r.influences && x.2 == r.normals)
        .expect("reference computed above");
    let err = max_rel_error(r.frame.positions(), &want.0);
    let nerr = max_normal_error(r.frame.normals(), want.1.as_deref());
    if err > AGREEMENT || nerr > NORMAL_AGREEMENT {
        return Err(format!(
            "{} ({} influences, {n} vertices) disagrees with the reference: positions {err:e} of the bbox diagonal, normals {nerr:e}",
            r.kind.as_str(),
            r.influences
        ));
    }
    let mvps = n as f64 / median(&mut r.samples) / 1e6;
    Ok(BenchRow {
        method: r.kind.as_str().into(),
        influences: if r.kind == MethodKind::Rigid {
            1
        } else {
            r.influences
        },
        vertices: n,
        threads,
        normals: r.normals,
        mvert_per_s: mvps,
        vs_memcpy: Some(mvps / memcpy),
        vs_reference: None,
        max_rel_error: Some(err),
        mtri_per_s: None,
        vs_lbs: None,
    })
}

/// Appends the scalar reference's rows of size `n`, and fills the
/// `/scalar` column of the fast rows of the same method, size and normals.
fn scalar_reference_rows(n: usize, refs: &[RefResult], rows: &mut Vec<BenchRow>) {
    for (kind, k, normals, _, secs) in refs {
        let mvps = n as f64 / secs / 1e6;
        for row in rows.iter_mut().filter(|r| {
            r.vertices == n
                && r.method == kind.as_str()
                && r.normals == *normals
                && (r.influences == *k || *kind == MethodKind::Rigid)
        }) {
            row.vs_reference = Some(row.mvert_per_s / mvps);
        }
        rows.push(BenchRow {
            method: format!("scalar_reference_{}", kind.as_str()),
            influences: if *kind == MethodKind::Rigid { 1 } else { *k },
            vertices: n,
            threads: 1,
            normals: *normals,
            mvert_per_s: mvps,
            vs_memcpy: None,
            vs_reference: Some(1.0),
            max_rel_error: Some(0.0),
            mtri_per_s: None,
            vs_lbs: None,
        });
    }
}

/// The median of `f` over bursts filling `min_time` (at least three runs).
fn median_secs(
    min_time: Duration,
    mut f: impl FnMut() -> Result<(), String>,
) -> Result<f64, String> {
    f()?;
    let start = Instant::now();
    let mut samples = Vec::new();
    while samples.len() < 3 || start.elapsed() < min_time {
        let t = Instant::now();
        f()?;
        samples.push(t.elapsed().as_secs_f64());
    }
    Ok(median(&mut samples))
}

/// The paper's figures of speed (issue 9): 1:4 subdivision near the elbow
/// of a 100k-vertex arm (input triangles per second), and LBS against bones
/// blending on the original and the 1:4 mesh of the built-in arm and of
/// the 100k arm, one thread (the ratio of the paper's Tables 1–2).
fn paper_rows(min_time: Duration) -> Result<Vec<BenchRow>, String> {
    use crate::procedural::{ArmSpec, paper_arm, paper_arm_spec};
    use crate::skin::subdivision::{Mode, Plan, Scheme};
    let big = ArmSpec {
        rings: 1001,
        segments: 100,
        ..paper_arm_spec()
    };
    let mut rows = Vec::new();
    for (label, spec) in [("paper_arm", paper_arm_spec()), ("arm_100k", big)] {
        let rig = paper_arm(spec).map_err(|e| e.to_string())?;
        let elbow = rig
            .mesh
            .skeleton()
            .index(crate::procedural::arm::ELBOW)
            .map_err(|e| e.to_string())?;
        let config = crate::skin::BonesBlendingConfig {
            mode: crate::skin::BindingMode::Weights,
            joints: vec![crate::skin::JointConfig {
                joint: elbow,
                t_min: None,
                t_max: None,
                child: None,
                curve: crate::skin::TCurve::Linear,
            }],
        };
        let joints = [elbow];
        let never = crate::skin::Cancel::never();
        let plan = Plan {
            joints: &joints,
            scheme: Scheme::Midpoint,
            mode: Mode::Levels(1),
            binding: Some(&config),
            max_triangles: usize::MAX,
            max_vertices: usize::MAX,
            max_morph_deltas: usize::MAX,
            cancel: &never,
        };
        let mut fine = None;
        let secs = median_secs(min_time, || {
            fine = Some(
                crate::rig::subdivide::subdivide(&rig, &plan)
                    .map_err(|e| e.to_string())?
                    .0,
            );
            Ok(())
        })?;
        let fine = fine.expect("subdivided at least once");
        let tris = rig.triangle_count();
        rows.push(BenchRow {
            method: format!("subdivide_1x4_{label}"),
            influences: rig.mesh.influences().max_influences(),
            vertices: rig.mesh.vertex_count(),
            threads: 1,
            normals: true,
            mvert_per_s: rig.mesh.vertex_count() as f64 / secs / 1e6,
            vs_memcpy: None,
            vs_reference: None,
            max_rel_error: None,
            mtri_per_s: Some(tris as f64 / secs / 1e6),
            vs_lbs: None,
        });
        for (mesh_label, r) in [("", &rig), ("_1x4", &fine)] {
            let mesh = &r.mesh;
            let binding = BonesBlendingBinding::build(mesh, &config).map_err(|e| e.to_string())?;
            let skel = mesh.skeleton();
            let mut pose = Pose::for_skeleton(skel);
            pose.set_raw(
                skel,
                "elbow",
                &RawJointPose {
                    delta_rotation: Some(Quat::from_rotation_z(1.2).to_array()),
                    ..Default::default()
                },
            )
            .map_err(|e| e.to_string())?;
            let mut cache = JointCache::new(skel);
            let mut frame = Frame::new(mesh.vertex_count(), false);
            let opts = DeformOptions {
                threads: Threads::Single,
                ..Default::default()
            };
            let mut lbs_secs = 0.0;
            for kind in [MethodKind::Lbs, MethodKind::BonesBlending] {
                let secs = median_secs(min_time, || {
                    deform_with(
                        mesh,
                        &pose,
                        kind.with(&binding),
                        &mut cache,
                        &mut frame,
                        opts,
                    )
                    .map_err(|e| e.to_string())
                })?;
                if kind == MethodKind::Lbs {
                    lbs_secs = secs;
                }
                rows.push(BenchRow {
                    method: format!("{label}{mesh_label}_{}", kind.as_str()),
                    influences: mesh.influences().max_influences(),
                    vertices: mesh.vertex_count(),
                    threads: 1,
                    normals: false,
                    mvert_per_s: mesh.vertex_count() as f64 / secs / 1e6,
                    vs_memcpy: None,
                    vs_reference: None,
                    max_rel_error: None,
                    mtri_per_s: None,
                    vs_lbs: Some(secs / lbs_secs),
                });
            }
        }
    }
    Ok(rows)
}

/// The CPU model name, for the record.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned())
}

impl BenchReport {
    /// A fixed-width table.
    pub fn table(&self) -> String {
        let mut s = format!("backend: {}   cpu: {}\n", self.backend, self.cpu);
        s += &format!(
            "{:<30} {:>4} {:>9} {:>7} {:>7} {:>12} {:>9} {:>9} {:>9} {:>8} {:>6}\n",
            "method",
            "infl",
            "vertices",
            "threads",
            "normals",
            "Mvert/s",
            "/memcpy",
            "/scalar",
            "rel.err",
            "Mtri/s",
            "/lbs"
        );
        for r in &self.rows {
            let opt =
                |x: Option<f64>, prec: usize| x.map_or("-".to_string(), |v| format!("{v:.prec$}"));
            s += &format!(
                "{:<30} {:>4} {:>9} {:>7} {:>7} {:>12.1} {:>9} {:>9} {:>9} {:>8} {:>6}\n",
                r.method,
                r.influences,
                r.vertices,
                r.threads,
                r.normals,
                r.mvert_per_s,
                opt(r.vs_memcpy, 2),
                opt(r.vs_reference, 1),
                r.max_rel_error.map_or("-".into(), |e| format!("{e:.1e}")),
                opt(r.mtri_per_s, 2),
                opt(r.vs_lbs, 2),
            );
        }
        if !self.meshes.is_empty() {
            s += "\nLBS paths by mesh kind (* the mesh's own choice)\n";
            s += &meshes::table(&self.meshes);
        }
        if !self.codec.is_empty() {
            s += &codec::table(&self.codec);
        }
        if !self.morph.is_empty() {
            s += &morph::table(&self.morph);
        }
        if !self.hits.is_empty() {
            s += &hits::table(&self.hits);
        }
        if !self.centers.is_empty() {
            s += &centers::table(&self.centers);
        }
        s
    }
}
