//! `skinwire inspect`, `export` and `deform`: one rig file in, its
//! summary, its stored form or a posed frame out; `posed`, the pose
//! source `deform` and `raycast` share.

use std::path::{Path, PathBuf};

use clap::ValueEnum;
use skinwire::pipeline::{self, Document, EncodeError, LayerPlan, PoseSource, Workspace};
use skinwire::rig::{self, ImportLimits};
use skinwire::skin::MethodKind;
use skinwire::skin::bones_blending::BonesBlendingBinding;
use skinwire::skin::clip::Wrap;
use skinwire::wire::bones_blending::BonesBlendingJson;
use skinwire::wire::layer::{LayerJson, check_layers};
use skinwire::wire::pose::PoseJson;

#[derive(Clone, Copy, ValueEnum)]
/// A skinning method, as the CLI spells it.
pub enum MethodArg {
    /// Linear blend skinning (vertex blending).
    Lbs,
    /// Also spelled `bones_blending`, as in the API.
    #[value(alias = "bones_blending")]
    BonesBlending,
    /// Dual quaternion skinning.
    Dqs,
    /// One joint per vertex.
    Rigid,
    /// Centers of rotation (Le & Hodgins 2016), computed at import.
    Cor,
}

#[derive(Clone, Copy, ValueEnum)]
/// What `deform` writes.
pub enum FormatArg {
    /// The `SKW1` binary frame.
    Frame,
    /// `{"positions": [...], "normals": [...]}`.
    Json,
    /// The posed mesh as a static GLB.
    Glb,
}

/// A file's bytes, or an error naming it.
pub fn read(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// A rig file imported under the default limits.
pub fn load_rig(path: &Path) -> Result<rig::Rig, String> {
    let bytes = read(path)?;
    rig::import(&bytes, &ImportLimits::default()).map_err(|e| format!("{}: {e}", path.display()))
}

/// `skinwire export`: the rig as skinwire stores it.
pub fn export(file: &Path, out: &Path) -> Result<(), String> {
    let rig = load_rig(file)?;
    std::fs::write(out, rig::export::rig_glb(&rig)).map_err(|e| format!("{}: {e}", out.display()))
}

/// `skinwire inspect`: the rig's summary and its LBS path, as JSON.
pub fn inspect(file: &Path) -> Result<(), String> {
    let rig = load_rig(file)?;
    let mut summary = serde_json::to_value(rig.summary()).map_err(|e| e.to_string())?;
    // Which LBS path the mesh takes, and why (issue 11): the service makes
    // the same choice when it loads the rig.
    let layout = rig.mesh.set_layout();
    let (path, why) = layout.choose();
    let (positions_path, positions_why) = layout.choose_for(false);
    summary["lbs_path"] = serde_json::json!({
        "path": path.as_str(),
        "why": why,
        "positions_only": { "path": positions_path.as_str(), "why": positions_why },
        "joint_sets": layout.sets,
        "mean_run": layout.mean_run,
        "fill": layout.fill,
    });
    let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    println!("{text}");
    Ok(())
}

/// Where a posed frame's pose comes from, and its method: the arguments
/// `deform` and `raycast` share.
#[derive(clap::Args)]
pub struct SourceArgs {
    /// A GLB or self-contained glTF file.
    #[arg(long)]
    pub rig: PathBuf,
    /// A pose: {"joints": {"<name or index>": {"rotation": [x,y,z,w], ...}}, "morph": {"<mesh>": [w, ...]}}.
    #[arg(long, conflicts_with = "animation")]
    pub pose: Option<PathBuf>,
    /// A clip of the rig, by name or index.
    #[arg(long, requires = "time")]
    pub animation: Option<String>,
    /// Clip layers: [{"clip": name|index, "time"?, "weight"?, "additive"?, "mask"?: [joint, ...]}];
    /// a --pose is applied over them.
    #[arg(long, conflicts_with_all = ["animation", "time"])]
    pub layers: Option<PathBuf>,
    /// Seconds into the clip (clamped to its keys).
    #[arg(long)]
    pub time: Option<f32>,
    /// Skinning method.
    #[arg(long, value_enum, default_value = "lbs")]
    pub method: MethodArg,
    /// Bones-blending configuration: {"binding": "geometric"|"weights", "joints": [...]}.
    #[arg(long)]
    pub bones_blending: Option<PathBuf>,
}

/// `skinwire deform`.
#[derive(clap::Args)]
pub struct DeformArgs {
    /// The rig, the pose and the method.
    #[command(flatten)]
    pub source: SourceArgs,
    /// Compute normals too.
    #[arg(long)]
    pub normals: bool,
    /// Output format.
    #[arg(long, value_enum, default_value = "frame")]
    pub format: FormatArg,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

/// The rig of `a`, posed and deformed through the pipeline into a
/// workspace, with normals if asked (`None`: where the rig has them).
pub fn posed(a: &SourceArgs, normals: Option<bool>) -> Result<(rig::Rig, Workspace), String> {
    let rig = load_rig(&a.rig)?;
    let normals = normals.unwrap_or(rig.mesh.normals().is_some());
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
    let pose_json = a
        .pose
        .as_ref()
        .map(|p| PoseJson::from_slice(&read(p)?).map_err(|e| format!("{}: {e}", p.display())))
        .transpose()?;
    let plan;
    let source = match (&pose_json, &a.animation, &a.layers) {
        (pose, _, Some(path)) => {
            let at = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
            let layers: Vec<LayerJson> =
                serde_json::from_slice(&read(path)?).map_err(|e| at(&e))?;
            check_layers(&layers).map_err(|e| at(&e))?;
            plan = LayerPlan::resolve(&rig, &layers).map_err(|e| at(&e))?;
            PoseSource::Layers {
                plan: &plan,
                advance: 0.0,
                wrap: Wrap::Clamp,
                pose: pose.as_ref(),
            }
        }
        (Some(pose), _, None) => PoseSource::Pose(pose),
        (None, Some(clip), None) => PoseSource::Clip {
            clip: rig::ClipSel::NameOrIndex(clip),
            time: a.time.unwrap_or(0.0),
            wrap: Wrap::Clamp,
        },
        (None, None, None) => {
            return Err(
                "give --pose FILE, --animation NAME --time SECONDS, or --layers FILE".into(),
            );
        }
    };
    let kind = match a.method {
        MethodArg::Lbs => MethodKind::Lbs,
        MethodArg::BonesBlending => MethodKind::BonesBlending,
        MethodArg::Dqs => MethodKind::Dqs,
        MethodArg::Rigid => MethodKind::Rigid,
        MethodArg::Cor => MethodKind::Cor,
    };
    let mut ws = Workspace::new(skel, rig.mesh.vertex_count());
    let settings = pipeline::Settings::new(kind, normals);
    pipeline::deform(&rig, &binding, source, settings, &mut ws).map_err(|e| e.to_string())?;
    Ok((rig, ws))
}

/// `skinwire deform`: one frame through the pipeline, written as asked.
pub fn deform(a: DeformArgs) -> Result<(), String> {
    let (rig, ws) = posed(&a.source, Some(a.normals))?;
    let document = match a.format {
        FormatArg::Frame => Document::Frame,
        FormatArg::Json => Document::Json,
        FormatArg::Glb => Document::Glb,
    };
    let bytes = pipeline::encode_document(&rig, &ws.frame, document).map_err(|e| match e {
        EncodeError::NotFinite(_) => format!("{e}; --format frame carries them as IEEE floats"),
        e => e.to_string(),
    })?;
    std::fs::write(&a.out, bytes).map_err(|e| format!("{}: {e}", a.out.display()))
}
