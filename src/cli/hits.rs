//! `skinwire raycast`: rays against a posed rig's surface, offline,
//! through the same pipeline and queries as `POST …/raycast`, answered as
//! the same JSON.

use std::path::PathBuf;

use clap::ValueEnum;
use skinwire::pipeline::{self, HitSurface};
use skinwire::wire::hits::{HitsWanted, RayJson, mode_of, raycast_json, rays_of};

use super::rig::{SourceArgs, posed, read};

#[derive(Clone, Copy, ValueEnum)]
/// Which hits a ray reports.
pub enum HitsArg {
    /// The nearest.
    Closest,
    /// Every hit, nearest first, up to --max-hits.
    All,
}

/// `skinwire raycast`.
#[derive(clap::Args)]
pub struct RaycastArgs {
    /// The rig, the pose and the method.
    #[command(flatten)]
    pub source: SourceArgs,
    /// The rays: [{"origin": [x,y,z], "direction": [x,y,z], "max_distance"?: d}], at most 1,024.
    #[arg(long)]
    pub rays: PathBuf,
    /// The nearest hit of each ray, or all of them.
    #[arg(long, value_enum, default_value = "closest")]
    pub hits: HitsArg,
    /// With --hits all: hits per ray (1 to 256; default 16).
    #[arg(long)]
    pub max_hits: Option<usize>,
    /// Output file (standard output if absent).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `skinwire raycast`: the rays checked before the rig is posed, then
/// their hits as JSON.
pub fn raycast(a: RaycastArgs) -> Result<(), String> {
    let at = |e: &dyn std::fmt::Display| format!("{}: {e}", a.rays.display());
    let sent: Vec<RayJson> = serde_json::from_slice(&read(&a.rays)?).map_err(|e| at(&e))?;
    let rays = rays_of(&sent).map_err(|e| at(&e))?;
    let wanted = match a.hits {
        HitsArg::Closest => HitsWanted::Closest,
        HitsArg::All => HitsWanted::All,
    };
    let mode = mode_of(wanted, a.max_hits, rays.len()).map_err(|e| e.to_string())?;
    // The hits' normals interpolate the frame's where the rig has them.
    let (rig, ws) = posed(&a.source, None)?;
    let surface = HitSurface::of(&rig).map_err(|e| e.to_string())?;
    let never = skinwire::skin::Cancel::never();
    let answers = pipeline::hits::raycast(&rig, &surface, &ws.frame, &rays, mode, &never)
        .map_err(|e| e.to_string())?;
    let text = raycast_json(&answers, rig.mesh.skeleton()).to_string();
    match &a.out {
        Some(out) => std::fs::write(out, text).map_err(|e| format!("{}: {e}", out.display())),
        None => {
            println!("{text}");
            Ok(())
        }
    }
}
