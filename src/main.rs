//! The `skinwire` command line: `inspect`, `deform`, `bench`. Errors go to
//! stderr as one line, with a non-zero exit code.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use skinwire::request::{self, PoseSource};
use skinwire::rig::{self, ImportLimits};
use skinwire::skin::bones_blending::BonesBlendingBinding;
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Frame, JointCache, MethodKind, Pose};
use skinwire::wire::bones_blending::BonesBlendingJson;
use skinwire::wire::frame::{self, JsonFrame};
use skinwire::wire::pose::PoseJson;

#[derive(Parser)]
#[command(
    name = "skinwire",
    version,
    about = "Real-time skinned-mesh deformation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    Lbs,
    BonesBlending,
    Dqs,
    Rigid,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    /// The `SKW1` binary frame.
    Frame,
    /// `{"positions": [...], "normals": [...]}`.
    Json,
    /// The posed mesh as a static GLB.
    Glb,
}

#[derive(Subcommand)]
enum Command {
    /// Print a rig's summary (vertices, triangles, joints, clips, warnings) as JSON.
    Inspect {
        /// A GLB or self-contained glTF file.
        file: PathBuf,
    },
    /// Write a rig as skinwire stores it: a skinned GLB with joints, weights,
    /// inverse bind matrices, clips, materials and textures.
    Export {
        /// A GLB or self-contained glTF file.
        file: PathBuf,
        /// Output GLB.
        #[arg(long)]
        out: PathBuf,
    },
    /// Deform a rig offline, through the same core as the service.
    Deform {
        /// A GLB or self-contained glTF file.
        #[arg(long)]
        rig: PathBuf,
        /// A pose: {"joints": {"<name or index>": {"rotation": [x,y,z,w], ...}}}.
        #[arg(long, conflicts_with = "animation")]
        pose: Option<PathBuf>,
        /// A clip of the rig, by name or index.
        #[arg(long, requires = "time")]
        animation: Option<String>,
        /// Seconds into the clip (clamped to its keys).
        #[arg(long)]
        time: Option<f32>,
        /// Skinning method.
        #[arg(long, value_enum, default_value = "lbs")]
        method: MethodArg,
        /// Bones-blending configuration: {"binding": "geometric"|"weights", "joints": [...]}.
        #[arg(long)]
        bones_blending: Option<PathBuf>,
        /// Compute normals too.
        #[arg(long)]
        normals: bool,
        /// Output format.
        #[arg(long, value_enum, default_value = "frame")]
        format: FormatArg,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Time every skinning method on synthetic meshes (one run, ratios within it).
    Bench {
        /// Mesh size; default runs 10k, 100k and 1M.
        #[arg(long)]
        vertices: Option<usize>,
        /// Threads; default runs 1 and all.
        #[arg(long)]
        threads: Option<usize>,
        /// Print a JSON array, one object per row.
        #[arg(long)]
        json: bool,
        /// Minimum milliseconds per row.
        #[arg(long, default_value_t = 300)]
        min_ms: u64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect { file } => inspect(&file),
        Command::Export { file, out } => load_rig(&file).and_then(|rig| {
            std::fs::write(&out, rig::export::rig_glb(&rig))
                .map_err(|e| format!("{}: {e}", out.display()))
        }),
        Command::Deform {
            rig,
            pose,
            animation,
            time,
            method,
            bones_blending,
            normals,
            format,
            out,
        } => deform(DeformArgs {
            rig,
            pose,
            animation,
            time,
            method,
            bones_blending,
            normals,
            format,
            out,
        }),
        Command::Bench {
            vertices,
            threads,
            json,
            min_ms,
        } => bench(vertices, threads, json, min_ms),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skinwire: {e}");
            ExitCode::FAILURE
        }
    }
}

fn bench(
    vertices: Option<usize>,
    threads: Option<usize>,
    json: bool,
    min_ms: u64,
) -> Result<(), String> {
    let mut config = skinwire::bench::BenchConfig::standard(threads);
    if let Some(n) = vertices {
        config.sizes = vec![n];
    }
    config.min_time = std::time::Duration::from_millis(min_ms);
    let report = skinwire::bench::run(&config, |msg| eprintln!("bench: {msg}"))?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report.rows).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

fn read(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

fn load_rig(path: &Path) -> Result<rig::Rig, String> {
    let bytes = read(path)?;
    rig::import(&bytes, &ImportLimits::default()).map_err(|e| format!("{}: {e}", path.display()))
}

fn inspect(file: &Path) -> Result<(), String> {
    let rig = load_rig(file)?;
    let summary = serde_json::to_string_pretty(&rig.summary()).map_err(|e| e.to_string())?;
    println!("{summary}");
    Ok(())
}

struct DeformArgs {
    rig: PathBuf,
    pose: Option<PathBuf>,
    animation: Option<String>,
    time: Option<f32>,
    method: MethodArg,
    bones_blending: Option<PathBuf>,
    normals: bool,
    format: FormatArg,
    out: PathBuf,
}

fn deform(a: DeformArgs) -> Result<(), String> {
    let rig = load_rig(&a.rig)?;
    let skel = rig.mesh.skeleton();
    let config = match &a.bones_blending {
        Some(path) => BonesBlendingJson::from_slice(&read(path)?)
            .map_err(|e| format!("{}: {e}", path.display()))?,
        None => BonesBlendingJson::default(),
    };
    let resolved = config
        .resolve(skel)
        .map_err(|e| format!("bones blending: {e}"))?;
    let binding = BonesBlendingBinding::build(&rig.mesh, &resolved).map_err(|e| e.to_string())?;
    let pose_json;
    let source = match (&a.pose, &a.animation) {
        (Some(path), _) => {
            pose_json = PoseJson::from_slice(&read(path)?)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            PoseSource::Pose(&pose_json)
        }
        (None, Some(clip)) => PoseSource::Clip {
            clip,
            time: a.time.unwrap_or(0.0),
            wrap: Wrap::Clamp,
        },
        (None, None) => return Err("give --pose FILE or --animation NAME --time SECONDS".into()),
    };
    let kind = match a.method {
        MethodArg::Lbs => MethodKind::Lbs,
        MethodArg::BonesBlending => MethodKind::BonesBlending,
        MethodArg::Dqs => MethodKind::Dqs,
        MethodArg::Rigid => MethodKind::Rigid,
    };
    let mut pose = Pose::for_skeleton(skel);
    let mut cache = JointCache::new(skel);
    let mut frame = Frame::new(rig.mesh.vertex_count(), a.normals);
    request::run(
        &rig, &binding, source, kind, a.normals, &mut pose, &mut cache, &mut frame,
    )
    .map_err(|e| e.to_string())?;
    let bytes = match a.format {
        FormatArg::Frame => {
            let mut out = Vec::new();
            frame::encode(0, &frame, &mut out);
            out
        }
        FormatArg::Json => serde_json::to_vec(&JsonFrame::of(&frame)).map_err(|e| e.to_string())?,
        FormatArg::Glb => rig::export::posed_glb(&rig, &frame),
    };
    std::fs::write(&a.out, bytes).map_err(|e| format!("{}: {e}", a.out.display()))
}
