//! `skinwire subdivide`, `skinwire analyze` and `skinwire report`: the
//! paper's subdivision, its metrics and its experiments on the command line.
//! They parse flags and call the library ([`skinwire::refine`],
//! [`skinwire::analyze`], [`skinwire::report`]), as the API does.

use std::path::{Path, PathBuf};

use skinwire::pipeline::{PoseSource, fill_pose};
use skinwire::refine::{self, Adaptive, has_configuration};
use skinwire::rig::{self, ImportLimits};
use skinwire::skin::bones_blending::BonesBlendingBinding;
use skinwire::skin::clip::Wrap;
use skinwire::skin::subdivision::Scheme;
use skinwire::skin::{MethodKind, Pose};
use skinwire::wire::bones_blending::BonesBlendingJson;
use skinwire::wire::pose::PoseJson;

use super::rig::{load_rig, read};

fn config(path: Option<&Path>) -> Result<BonesBlendingJson, String> {
    match path {
        Some(p) => {
            BonesBlendingJson::from_slice(&read(p)?).map_err(|e| format!("{}: {e}", p.display()))
        }
        None => Ok(BonesBlendingJson::default()),
    }
}

fn parse_method(s: &str) -> Result<MethodKind, String> {
    MethodKind::parse(&s.replace('-', "_"))
        .ok_or_else(|| format!("unknown method {s:?} (lbs, bones_blending, dqs, rigid, cor)"))
}

/// A pose from `--pose FILE` or `--animation A --time T`.
fn pose_of(
    rig: &rig::Rig,
    pose: Option<&Path>,
    animation: Option<&str>,
    time: Option<f32>,
) -> Result<Pose, String> {
    let json;
    let source = match (pose, animation) {
        (Some(p), None) => {
            json = PoseJson::from_slice(&read(p)?).map_err(|e| format!("{}: {e}", p.display()))?;
            PoseSource::Pose(&json)
        }
        (None, Some(a)) => PoseSource::Clip {
            clip: skinwire::rig::ClipSel::NameOrIndex(a),
            time: time.unwrap_or(0.0),
            wrap: Wrap::Clamp,
        },
        _ => return Err("give --pose FILE or --animation NAME --time SECONDS".into()),
    };
    let mut out = Pose::for_skeleton(rig.mesh.skeleton());
    fill_pose(rig, source, &mut out).map_err(|e| e.to_string())?;
    Ok(out)
}

/// `skinwire subdivide`.
#[derive(clap::Args)]
pub struct SubdivideArgs {
    /// A GLB or self-contained glTF file.
    #[arg(long)]
    rig: PathBuf,
    /// Joints to subdivide near, by name or index, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    joints: Vec<String>,
    /// `1:4` (midpoints, with T-vertex repair) or `1:3` (centroids).
    #[arg(long, default_value = "1:4")]
    scheme: String,
    /// Levels, 1 to 4 (not with --adaptive).
    #[arg(long, conflicts_with = "adaptive")]
    levels: Option<usize>,
    /// Adaptive: refine until the curvature the pose adds is at most DEG degrees.
    #[arg(long, value_name = "DEG", requires = "test_pose")]
    adaptive: Option<f32>,
    /// The adaptive mode's test pose.
    #[arg(long, group = "test_pose")]
    pose: Option<PathBuf>,
    /// Or a clip of the rig for the test pose, with --time.
    #[arg(long, group = "test_pose", requires = "time")]
    animation: Option<String>,
    /// Seconds into the clip.
    #[arg(long)]
    time: Option<f32>,
    /// The method the adaptive mode deforms the test pose with.
    #[arg(long, default_value = "bones_blending")]
    method: String,
    /// Most triangles the result may have.
    #[arg(long, default_value_t = 2_000_000)]
    max_triangles: usize,
    /// Bones-blending configuration; its binding decides which vertices are
    /// bound to a joint (without one, each vertex's dominant joint).
    #[arg(long)]
    bones_blending: Option<PathBuf>,
    /// Output skinned GLB.
    #[arg(long)]
    out: PathBuf,
}

/// Refines a rig near joints, writes it as a skinned GLB and prints how.
pub fn subdivide(a: SubdivideArgs) -> Result<(), String> {
    let rig = load_rig(&a.rig)?;
    let cfg = config(a.bones_blending.as_deref())?;
    let scheme = Scheme::parse(&a.scheme)
        .ok_or_else(|| format!("--scheme must be 1:3 or 1:4, not {:?}", a.scheme))?;
    let adaptive = match a.adaptive {
        None => None,
        Some(deg) => Some(Adaptive {
            max_curvature_deg: deg,
            pose: pose_of(&rig, a.pose.as_deref(), a.animation.as_deref(), a.time)?,
            method: parse_method(&a.method)?,
        }),
    };
    let req = refine::Request {
        joints: a.joints,
        scheme,
        levels: a.levels.unwrap_or(1),
        adaptive,
        max_triangles: a.max_triangles,
        max_vertices: ImportLimits::default().vertices,
        max_morph_deltas: ImportLimits::default().morph_deltas,
        cancel: skinwire::skin::Cancel::never(),
    };
    let source = a.rig.display().to_string();
    let (out, derivation) = refine::refine(&rig, &source, &cfg, &req).map_err(|e| e.to_string())?;
    std::fs::write(&a.out, rig::export::rig_glb(&out))
        .map_err(|e| format!("{}: {e}", a.out.display()))?;
    println!(
        "{}",
        serde_json::to_string_pretty(&derivation).map_err(|e| e.to_string())?
    );
    Ok(())
}

/// `skinwire analyze`.
#[derive(clap::Args)]
pub struct AnalyzeArgs {
    /// A GLB or self-contained glTF file.
    #[arg(long)]
    rig: PathBuf,
    /// A pose file.
    #[arg(long, conflicts_with = "animation")]
    pose: Option<PathBuf>,
    /// A clip of the rig, by name or index, with --time.
    #[arg(long, requires = "time")]
    animation: Option<String>,
    /// Seconds into the clip.
    #[arg(long)]
    time: Option<f32>,
    /// Methods, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "lbs,bones_blending,dqs,cor"
    )]
    methods: Vec<String>,
    /// Joints to measure, by name or index, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    joints: Vec<String>,
    /// Bones-blending configuration (the method's binding, and which
    /// vertices count as bound; without one, the dominant joint).
    #[arg(long)]
    bones_blending: Option<PathBuf>,
}

/// Prints the quality metrics per method and joint as JSON.
pub fn analyze(a: AnalyzeArgs) -> Result<(), String> {
    let rig = load_rig(&a.rig)?;
    let cfg = config(a.bones_blending.as_deref())?;
    let skel = rig.mesh.skeleton();
    let resolved = cfg
        .resolve(skel)
        .map_err(|e| format!("bones blending: {e}"))?;
    let binding = BonesBlendingBinding::build(&rig.mesh, &resolved).map_err(|e| e.to_string())?;
    let pose = pose_of(&rig, a.pose.as_deref(), a.animation.as_deref(), a.time)?;
    let mut methods = Vec::new();
    for m in &a.methods {
        let k = parse_method(m)?;
        if methods.contains(&k) {
            return Err(format!("method {m:?} is listed twice"));
        }
        methods.push(k);
    }
    let joints = refine::resolve_joints(skel, &a.joints).map_err(|e| e.to_string())?;
    let analysis = skinwire::analyze::analyze(
        &rig,
        &binding,
        has_configuration(&cfg).then_some(&binding),
        &pose,
        &methods,
        &joints,
        &skinwire::skin::Cancel::never(),
    )
    .map_err(|e| e.to_string())?;
    println!(
        "{}",
        serde_json::to_string_pretty(&analysis).map_err(|e| e.to_string())?
    );
    Ok(())
}

/// `skinwire report`.
#[derive(clap::Args)]
#[cfg(feature = "tools")]
pub struct ReportArgs {
    /// A rig; default the built-in two-bone arm.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// The joint to study (needs a parent and one child).
    #[arg(long, default_value = "elbow")]
    joint: String,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Time per timed cell of Tables 1–2.
    #[arg(long, default_value = "400ms", value_parser = humantime::parse_duration)]
    timing: std::time::Duration,
}

/// Runs the paper's experiments and writes the report.
#[cfg(feature = "tools")]
pub fn report(a: ReportArgs) -> Result<(), String> {
    let (rig, source) = match &a.rig {
        Some(p) => (load_rig(p)?, format!("`{}`", p.display())),
        None => (
            skinwire::procedural::paper_arm(skinwire::procedural::paper_arm_spec())
                .map_err(|e| e.to_string())?,
            "the built-in arm (a two-bone cylinder, 9 rings of 12 vertices, one ring at the elbow, capped)".to_owned(),
        ),
    };
    let e = skinwire::report::experiments(&rig, &a.joint, a.timing).map_err(|e| e.to_string())?;
    skinwire::report::write(&e, &source, &a.out).map_err(|e| e.to_string())?;
    eprintln!("report: wrote {}", a.out.join("report.md").display());
    Ok(())
}
