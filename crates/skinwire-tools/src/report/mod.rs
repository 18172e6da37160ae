//! `skinwire report`: the paper's experiments (Kavan & Žára 2003, §4–5),
//! reproduced on a rig and measured with the product's own metrics.
//!
//! [`experiments`] computes every figure as data (tests assert on it);
//! [`write`] turns it into `report.md`, one CSV and one SVG plot per figure,
//! and the posed GLBs of Fig. 8 and Fig. 11. Without a rig it uses the
//! built-in arm ([`crate::procedural::paper_arm`]).
//!
//! Every method is measured on the same triangles: those connected to the
//! joint under the weights binding at that joint (the paper's rule), built
//! on each mesh (original, or 1:4 near the joint).

pub mod plot;

use std::fmt::Write as _;
use std::path::Path;
use std::time::{Duration, Instant};

use glam::{Quat, Vec3};
use thiserror::Error;

use crate::analyze::{Analysis, analyze};
use crate::rig::{Rig, export};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::quality::{JointFrame, axis_ratio_of};
use crate::skin::subdivision::{Mode, Plan, Scheme, SubdivisionError};
use crate::skin::{
    BindingMode, BonesBlendingConfig, Frame, JointCache, JointConfig, JointIndex, MethodKind, Pose,
    SkinError, TCurve, deform,
};
use plot::Series;

/// Why a report could not be made.
#[derive(Debug, Error)]
pub enum ReportError {
    /// The joint is missing or cannot be studied.
    #[error("{0}")]
    Joint(String),
    /// The core refused.
    #[error(transparent)]
    Skin(#[from] SkinError),
    /// Subdivision refused.
    #[error(transparent)]
    Subdivision(#[from] SubdivisionError),
    /// Writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
}

/// One skinning variant of the study: a method on a mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Vertex blending on the original mesh.
    Lbs,
    /// Bones blending (linear `t`) on the original mesh.
    BonesBlending,
    /// Bones blending (linear `t`) on the 1:4 mesh.
    BonesBlending1x4,
    /// Dual quaternion skinning on the original mesh.
    Dqs,
    /// Centers of rotation (Le & Hodgins 2016) on the original mesh.
    Cor,
    /// Bones blending with smoothstep `t` on the original mesh.
    Smoothstep,
    /// Bones blending with smoothstep `t` on the 1:4 mesh.
    Smoothstep1x4,
}

impl Variant {
    /// Every variant, in the plots' order.
    pub const ALL: [Variant; 7] = [
        Variant::Lbs,
        Variant::BonesBlending,
        Variant::BonesBlending1x4,
        Variant::Dqs,
        Variant::Cor,
        Variant::Smoothstep,
        Variant::Smoothstep1x4,
    ];

    /// Its label in tables, CSVs and legends.
    pub fn label(self) -> &'static str {
        match self {
            Variant::Lbs => "LBS",
            Variant::BonesBlending => "bones blending",
            Variant::BonesBlending1x4 => "bones blending, 1:4",
            Variant::Dqs => "DQS",
            Variant::Cor => "centers of rotation",
            Variant::Smoothstep => "bones blending, smoothstep t",
            Variant::Smoothstep1x4 => "bones blending, smoothstep t, 1:4",
        }
    }

    /// A file-name-safe key.
    pub fn key(self) -> &'static str {
        match self {
            Variant::Lbs => "lbs",
            Variant::BonesBlending => "bones_blending",
            Variant::BonesBlending1x4 => "bones_blending_1x4",
            Variant::Dqs => "dqs",
            Variant::Cor => "cor",
            Variant::Smoothstep => "smoothstep",
            Variant::Smoothstep1x4 => "smoothstep_1x4",
        }
    }

    fn on_subdivided(self) -> bool {
        matches!(self, Variant::BonesBlending1x4 | Variant::Smoothstep1x4)
    }

    fn method(self) -> MethodKind {
        match self {
            Variant::Lbs => MethodKind::Lbs,
            Variant::Dqs => MethodKind::Dqs,
            Variant::Cor => MethodKind::Cor,
            _ => MethodKind::BonesBlending,
        }
    }

    fn smooth(self) -> bool {
        matches!(self, Variant::Smoothstep | Variant::Smoothstep1x4)
    }
}

/// A mesh of the study with its bindings.
struct Subject {
    rig: Rig,
    /// Linear `t`: selects the connected triangles for every method (when
    /// `by_binding`; otherwise each vertex's dominant joint does).
    linear: BonesBlendingBinding,
    by_binding: bool,
    smooth: BonesBlendingBinding,
}

impl Subject {
    fn new(rig: Rig, j: JointIndex) -> Result<Self, ReportError> {
        let linear = BonesBlendingBinding::build(&rig.mesh, &config(j, TCurve::Linear))?;
        let smooth = BonesBlendingBinding::build(&rig.mesh, &config(j, TCurve::Smoothstep))?;
        Ok(Self {
            rig,
            linear,
            smooth,
            by_binding: true,
        })
    }

    fn binding(&self, v: Variant) -> &BonesBlendingBinding {
        if v.smooth() {
            &self.smooth
        } else {
            &self.linear
        }
    }
}

fn config(j: JointIndex, curve: TCurve) -> BonesBlendingConfig {
    BonesBlendingConfig {
        mode: BindingMode::Weights,
        joints: vec![JointConfig {
            joint: j,
            t_min: None,
            t_max: None,
            child: None,
            curve,
        }],
    }
}

/// One variant's figures at one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measure {
    /// The variant.
    pub variant: Variant,
    /// Smallest posed-over-rest distance to the bone axis of the joint's vertices.
    pub axis_min: f32,
    /// Posed over rest volume, if the mesh is closed.
    pub volume_ratio: Option<f64>,
    /// The paper's curvature relative to the joint, degrees.
    pub curvature_deg: f32,
    /// The largest relative change of distance to the joint.
    pub distance_change_max: f32,
}

/// A timing row of Tables 1 and 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingRow {
    /// `"original"` or `"1:4"`.
    pub mesh: &'static str,
    /// Vertices.
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Microseconds per frame, vertex blending (minimum over batches).
    pub lbs_us: f64,
    /// Microseconds per frame, bones blending at the joint.
    pub bb_us: f64,
}

/// Everything the report shows.
#[derive(Debug, Clone)]
pub struct Experiments {
    /// The joint studied.
    pub joint: String,
    /// Whether "connected" came from the weights binding at the joint
    /// (`false`: from each vertex's dominant joint).
    pub connected_by_binding: bool,
    /// Vertices and triangles of the original and the 1:4 mesh.
    pub sizes: [(usize, usize); 2],
    /// Fig. 8: the joint twisted 180°.
    pub fig8: Vec<Measure>,
    /// Fig. 8 profile: per variant, `(distance along the bone, axis ratio)`.
    pub fig8_profile: Vec<(Variant, Vec<(f32, f32)>)>,
    /// Fig. 9: per variant, `(bend degrees, curvature degrees)`.
    pub fig9: Vec<(Variant, Vec<(f32, f32)>)>,
    /// Tables 1–2.
    pub tables: Vec<TimingRow>,
    /// Fig. 11: a 90° twist with a 60° bend.
    pub fig11: Vec<Measure>,
    /// Posed GLBs: `(file name, bytes)`.
    pub glbs: Vec<(String, Vec<u8>)>,
}

/// The bend angles of Fig. 9, degrees.
pub const FIG9_ANGLES: std::ops::RangeInclusive<u32> = 0..=27;
/// Degrees between Fig. 9 samples.
pub const FIG9_STEP: f32 = 5.0;

fn joint_of(rig: &Rig, name: &str) -> Result<(JointIndex, Vec3), ReportError> {
    let skel = rig.mesh.skeleton();
    let j = skel
        .resolve(name)
        .map_err(|e| ReportError::Joint(format!("{e}; name the joint to study with --joint")))?;
    if skel.parent(j).is_none() {
        return Err(ReportError::Joint(format!(
            "joint {name:?} is a root; the study needs a joint with a parent to blend with"
        )));
    }
    let [k] = skel.children(j) else {
        return Err(ReportError::Joint(format!(
            "joint {name:?} has {} children; the study needs one, whose bone is the twist axis",
            skel.children(j).len()
        )));
    };
    let axis = skel
        .rest(*k)
        .translation
        .try_normalize()
        .ok_or_else(|| ReportError::Joint(format!("joint {name:?}'s bone has zero length")))?;
    Ok((j, axis))
}

/// A bend axis perpendicular to the bone.
fn bend_axis(axis: Vec3) -> Vec3 {
    let other = if axis.dot(Vec3::Y).abs() < 0.9 {
        Vec3::Y
    } else {
        Vec3::Z
    };
    axis.cross(other).normalize()
}

fn pose_with(rig: &Rig, j: JointIndex, delta: Quat) -> Result<Pose, ReportError> {
    let skel = rig.mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    pose.set_raw(
        skel,
        &j.get().to_string(),
        &crate::skin::pose::RawJointPose {
            delta_rotation: Some(delta.normalize().to_array()),
            ..Default::default()
        },
    )?;
    Ok(pose)
}

fn measure(s: &Subject, v: Variant, j: JointIndex, pose: &Pose) -> Result<Measure, ReportError> {
    let a: Analysis = analyze(
        &s.rig,
        s.binding(v),
        s.by_binding.then_some(&s.linear),
        pose,
        &[v.method()],
        &[j],
        &crate::skin::Cancel::never(),
    )?;
    let m = &a.methods[0];
    let q = &m.joints[0];
    Ok(Measure {
        variant: v,
        axis_min: q.axis_ratio.map_or(f32::NAN, |r| r.min),
        volume_ratio: m.volume.map(|v| v.ratio),
        curvature_deg: q.curvature_deg.map_or(0.0, |c| c.max),
        distance_change_max: q.distance_change.map_or(0.0, |d| d.max),
    })
}

fn posed(s: &Subject, v: Variant, pose: &Pose) -> Result<(Frame, JointCache), ReportError> {
    let mesh = &s.rig.mesh;
    let mut frame = Frame::new(mesh.vertex_count(), true);
    let mut cache = JointCache::new(mesh.skeleton());
    let settings = crate::pipeline::Settings::new(v.method(), true);
    crate::pipeline::deform_pose(mesh, s.binding(v), settings, pose, &mut cache, &mut frame)?;
    Ok((frame, cache))
}

/// The axis-distance profile along the bone: per distance along it (rest),
/// the smallest posed-over-rest ratio of the vertices there.
fn profile(
    s: &Subject,
    v: Variant,
    j: JointIndex,
    pose: &Pose,
) -> Result<Vec<(f32, f32)>, ReportError> {
    let (frame, cache) = posed(s, v, pose)?;
    let mesh = &s.rig.mesh;
    let skel = mesh.skeleton();
    let rest_joints: Vec<Vec3> = skel.joints().map(|k| skel.bind_position(k)).collect();
    let posed_joints: Vec<Vec3> = skel
        .joints()
        .map(|k| {
            cache
                .skinning_matrix(k.get())
                .transform_point3(rest_joints[k.get()])
        })
        .collect();
    let rf = JointFrame::of(skel, j, None, &rest_joints);
    let pf = JointFrame::of(skel, j, None, &posed_joints);
    let dir = (rf.child.unwrap_or(rf.joint) - rf.joint).normalize_or_zero();
    let mut pts: Vec<(f32, f32)> = Vec::new();
    for (r, p) in mesh.positions().iter().zip(frame.positions()) {
        let (r, p) = (Vec3::from_array(*r), Vec3::from_array(*p));
        if let Some(ratio) = axis_ratio_of(r, p, &rf, &pf) {
            let along = ((r - rf.joint).dot(dir) * 1e3).round() / 1e3;
            match pts.iter_mut().find(|q| q.0 == along) {
                Some(q) => q.1 = q.1.min(ratio),
                None => pts.push((along, ratio)),
            }
        }
    }
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(pts)
}

/// Minimum time of one deformation over batches of at least 20 ms each,
/// for about `budget` in all.
fn time_frame(s: &Subject, v: Variant, pose: &Pose, budget: Duration) -> Result<f64, ReportError> {
    let mesh = &s.rig.mesh;
    let mut frame = Frame::new(mesh.vertex_count(), false);
    let mut cache = JointCache::new(mesh.skeleton());
    let method = crate::pipeline::method(v.method(), s.binding(v));
    deform(mesh, pose, method, &mut cache, &mut frame)?;
    let start = Instant::now();
    let mut best = f64::INFINITY;
    while start.elapsed() < budget {
        let t0 = Instant::now();
        let mut n = 0u32;
        while t0.elapsed() < Duration::from_millis(20) {
            deform(mesh, pose, method, &mut cache, &mut frame)?;
            n += 1;
        }
        best = best.min(t0.elapsed().as_secs_f64() * 1e6 / f64::from(n));
    }
    Ok(best)
}

/// Runs every experiment on `rig` at `joint`. `timing` bounds the time of
/// each timed cell of Tables 1–2.
pub fn experiments(rig: &Rig, joint: &str, timing: Duration) -> Result<Experiments, ReportError> {
    let (j, axis) = joint_of(rig, joint)?;
    let joints = [j];
    let linear = config(j, TCurve::Linear);
    // The paper's "connected to j" under the weights binding at j; a rig
    // whose weights blend j with its parent on no whole triangle (sharp
    // weights) is studied by each vertex's dominant joint instead.
    let by_binding = {
        let b = BonesBlendingBinding::build(&rig.mesh, &linear)?;
        let bound = crate::skin::subdivision::bound_joints(&rig.mesh, Some(&b));
        crate::skin::subdivision::connected_joints(
            &crate::rig::subdivide::surface(rig),
            &bound,
            &joints,
        )
        .iter()
        .any(Option::is_some)
    };
    let never = crate::skin::Cancel::never();
    let plan = Plan {
        joints: &joints,
        scheme: Scheme::Midpoint,
        mode: Mode::Levels(1),
        binding: by_binding.then_some(&linear),
        max_triangles: 4_000_000,
        max_vertices: 4_000_000,
        max_morph_deltas: crate::rig::ImportLimits::default().morph_deltas,
        cancel: &never,
    };
    let (fine, _) = crate::rig::subdivide::subdivide(rig, &plan)?;
    let mut original = Subject::new(rig.clone(), j)?;
    let mut fine = Subject::new(fine, j)?;
    original.by_binding = by_binding;
    fine.by_binding = by_binding;
    let subject = |v: Variant| if v.on_subdivided() { &fine } else { &original };
    let name = rig.mesh.skeleton().name(j).to_owned();
    let mut glbs = Vec::new();

    // Fig. 8: a 180° twist about the bone.
    let twist = pose_with(rig, j, Quat::from_axis_angle(axis, std::f32::consts::PI))?;
    let fig8_variants = [
        Variant::Lbs,
        Variant::BonesBlending,
        Variant::BonesBlending1x4,
        Variant::Dqs,
        Variant::Cor,
    ];
    let mut fig8 = Vec::new();
    let mut fig8_profile = Vec::new();
    for v in fig8_variants {
        fig8.push(measure(subject(v), v, j, &twist)?);
        fig8_profile.push((v, profile(subject(v), v, j, &twist)?));
        let (frame, _) = posed(subject(v), v, &twist)?;
        glbs.push((
            format!("fig8-{}.glb", v.key()),
            export::posed_glb(&subject(v).rig, &frame),
        ));
    }

    // Fig. 9: the bend from 0° to 135°.
    let bend = bend_axis(axis);
    let mut fig9: Vec<(Variant, Vec<(f32, f32)>)> =
        Variant::ALL.iter().map(|&v| (v, Vec::new())).collect();
    for step in FIG9_ANGLES {
        let deg = step as f32 * FIG9_STEP;
        let pose = pose_with(rig, j, Quat::from_axis_angle(bend, deg.to_radians()))?;
        for (v, pts) in &mut fig9 {
            pts.push((deg, measure(subject(*v), *v, j, &pose)?.curvature_deg));
        }
    }

    // Tables 1 and 2: a mid-bend frame, vertex blending against bones blending.
    let mid = pose_with(rig, j, Quat::from_axis_angle(bend, 1.2))?;
    let mut tables = Vec::new();
    for (label, s, bb) in [
        ("original", &original, Variant::BonesBlending),
        ("1:4", &fine, Variant::BonesBlending1x4),
    ] {
        let lbs_us = time_frame(s, Variant::Lbs, &mid, timing)?;
        let bb_us = time_frame(s, bb, &mid, timing)?;
        tables.push(TimingRow {
            mesh: label,
            vertices: s.rig.mesh.vertex_count(),
            triangles: s.rig.triangle_count(),
            lbs_us,
            bb_us,
        });
    }

    // Fig. 11: the fencing posture, a 90° twist with a bend.
    let fence = Quat::from_axis_angle(bend, 60f32.to_radians())
        * Quat::from_axis_angle(axis, std::f32::consts::FRAC_PI_2);
    let fence = pose_with(rig, j, fence)?;
    let mut fig11 = Vec::new();
    for v in [
        Variant::Lbs,
        Variant::BonesBlending,
        Variant::BonesBlending1x4,
        Variant::Cor,
    ] {
        fig11.push(measure(subject(v), v, j, &fence)?);
        let (frame, _) = posed(subject(v), v, &fence)?;
        glbs.push((
            format!("fig11-{}.glb", v.key()),
            export::posed_glb(&subject(v).rig, &frame),
        ));
    }
    Ok(Experiments {
        joint: name,
        connected_by_binding: by_binding,
        sizes: [
            (
                original.rig.mesh.vertex_count(),
                original.rig.triangle_count(),
            ),
            (fine.rig.mesh.vertex_count(), fine.rig.triangle_count()),
        ],
        fig8,
        fig8_profile,
        fig9,
        tables,
        fig11,
        glbs,
    })
}

fn curve(e: &Experiments, v: Variant) -> &[(f32, f32)] {
    e.fig9
        .iter()
        .find(|(w, _)| *w == v)
        .map_or(&[][..], |(_, p)| p)
}

/// Mean curvature over the Fig. 9 bend, degrees.
pub fn mean_curvature(e: &Experiments, v: Variant) -> f32 {
    let c = curve(e, v);
    c.iter().map(|p| p.1).sum::<f32>() / c.len().max(1) as f32
}

/// The variants of Fig. 9 sorted by their mean curvature over the bend,
/// smoothest first.
pub fn fig9_ordering(e: &Experiments) -> Vec<Variant> {
    let mut v: Vec<Variant> = e.fig9.iter().map(|(v, _)| *v).collect();
    v.sort_by(|a, b| mean_curvature(e, *a).total_cmp(&mean_curvature(e, *b)));
    v
}

fn measure_table(out: &mut String, rows: &[Measure]) {
    let _ = writeln!(
        out,
        "| method | smallest axis distance / rest | volume / rest | curvature (°) | largest distance change |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|");
    for m in rows {
        let _ = writeln!(
            out,
            "| {} | {:.3} | {} | {:.1} | {:.3} |",
            m.variant.label(),
            m.axis_min,
            m.volume_ratio
                .map_or("open mesh".to_owned(), |r| format!("{r:.3}")),
            m.curvature_deg,
            m.distance_change_max
        );
    }
}

fn measure_csv(rows: &[Measure]) -> String {
    let mut s =
        String::from("method,axis_min_ratio,volume_ratio,curvature_deg,distance_change_max\n");
    for m in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{}",
            m.variant.key(),
            m.axis_min,
            m.volume_ratio.map_or(String::new(), |r| r.to_string()),
            m.curvature_deg,
            m.distance_change_max
        );
    }
    s
}

/// One plotted curve per variant.
fn curves(per_variant: &[(Variant, Vec<(f32, f32)>)]) -> Vec<Series> {
    per_variant
        .iter()
        .map(|(v, pts)| Series {
            name: v.label().into(),
            points: pts.clone(),
        })
        .collect()
}

fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), ReportError> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Writes `report.md`, the CSVs, the SVG plots and the GLBs into `dir`.
/// `source` names the rig in the text.
pub fn write(e: &Experiments, source: &str, dir: &Path) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let mut md = String::new();
    write_intro(&mut md, e, source);
    write_fig8(&mut md, e, dir)?;
    write_fig9(&mut md, e, dir)?;
    write_tables(&mut md, e, dir)?;
    write_fig11(&mut md, e, dir)?;
    for (name, bytes) in &e.glbs {
        write_file(dir, name, bytes)?;
    }
    write_file(dir, "report.md", md.as_bytes())
}

/// The report's title, what it measured on which rig, and the mesh sizes.
fn write_intro(md: &mut String, e: &Experiments, source: &str) {
    let _ = writeln!(md, "# The paper's experiments, reproduced\n");
    let _ = writeln!(
        md,
        "Kavan & Žára, *Real Time Skin Deformation with Bones Blending* (WSCG 2003), §4–5, \
         measured by `skinwire report` on {source}, at joint `{}`. Bones blending uses the \
         weights binding at that joint (its `t` from the rig's LBS weights); the 1:4 mesh is \
         one level of 1:4 subdivision of the triangles connected to it, with T-vertex repair. \
         Every method is measured on the triangles connected to the joint on its mesh{}. \
         Regenerate with `cargo run --release -- report --out DIR`.\n",
        e.joint,
        if e.connected_by_binding {
            " (all three vertices bound to it by that binding)"
        } else {
            " (the weights binding binds no whole triangle on this rig, so \
             each vertex's dominant joint decides which are connected)"
        }
    );
    let _ = writeln!(
        md,
        "Mesh sizes: original {} vertices and {} triangles; 1:4 {} vertices and {} triangles.\n",
        e.sizes[0].0, e.sizes[0].1, e.sizes[1].0, e.sizes[1].1
    );
}

/// Fig. 8's section of `report.md`, and `fig8.csv`, `fig8_profile.csv` and
/// `fig8.svg` in `dir`.
fn write_fig8(md: &mut String, e: &Experiments, dir: &Path) -> Result<(), ReportError> {
    let _ = writeln!(md, "## Fig. 8: the joint twisted 180°\n");
    measure_table(md, &e.fig8);
    let lbs = e.fig8.iter().find(|m| m.variant == Variant::Lbs);
    let bb = e.fig8.iter().find(|m| m.variant == Variant::BonesBlending);
    if let (Some(l), Some(b)) = (lbs, bb) {
        let what = if l.axis_min < 0.5 {
            "the candy-wrapper collapse of the paper's Fig. 8a"
        } else {
            "no collapse: this rig's weights hardly blend across the twisted joint"
        };
        let _ = writeln!(
            md,
            "\nLBS leaves the most twisted vertices at {:.1}% of their distance from the bone \
             ({what}); bones blending keeps them at {:.1}%. Plot: `fig8.svg` (axis distance \
             along the bone); posed meshes: `fig8-*.glb`.\n",
            100.0 * l.axis_min,
            100.0 * b.axis_min
        );
    }
    write_file(dir, "fig8.csv", measure_csv(&e.fig8).as_bytes())?;
    let mut prof = String::from("method,along_bone,axis_ratio\n");
    for (v, pts) in &e.fig8_profile {
        for (x, r) in pts {
            let _ = writeln!(prof, "{},{x},{r}", v.key());
        }
    }
    write_file(dir, "fig8_profile.csv", prof.as_bytes())?;
    let series = curves(&e.fig8_profile);
    write_file(
        dir,
        "fig8.svg",
        plot::line_chart(
            "Fig. 8: 180° twist, distance to the bone axis / rest",
            "distance along the bone from the joint (rest)",
            "smallest axis distance / rest",
            &series,
        )
        .as_bytes(),
    )
}

/// Fig. 9's section of `report.md` (every third bend of its table, and
/// the last), and `fig9.csv` (every bend) and `fig9.svg` in `dir`.
fn write_fig9(md: &mut String, e: &Experiments, dir: &Path) -> Result<(), ReportError> {
    let _ = writeln!(md, "## Fig. 9: curvature against bend angle\n");
    let _ = writeln!(md, "![Fig. 9](fig9.svg)\n");
    let mut csv = String::from("bend_deg");
    for (v, _) in &e.fig9 {
        let _ = write!(csv, ",{}", v.key());
    }
    csv.push('\n');
    let n = e.fig9.first().map_or(0, |(_, p)| p.len());
    let _ = write!(md, "| bend (°) |");
    for (v, _) in &e.fig9 {
        let _ = write!(md, " {} |", v.label());
    }
    let _ = writeln!(md);
    let _ = writeln!(md, "|---|{}", "---|".repeat(e.fig9.len()));
    for i in 0..n {
        let deg = e.fig9[0].1[i].0;
        let _ = write!(csv, "{deg}");
        let show = i % 3 == 0 || i + 1 == n;
        if show {
            let _ = write!(md, "| {deg:.0} |");
        }
        for (_, p) in &e.fig9 {
            let _ = write!(csv, ",{}", p[i].1);
            if show {
                let _ = write!(md, " {:.1} |", p[i].1);
            }
        }
        csv.push('\n');
        if show {
            let _ = writeln!(md);
        }
    }
    write_file(dir, "fig9.csv", csv.as_bytes())?;
    let order = fig9_ordering(e);
    let _ = writeln!(
        md,
        "\n**What the curves show** (ordered by mean curvature over the bend, smoothest first): {}.",
        order
            .iter()
            .map(|v| format!("{} {:.1}°", v.label(), mean_curvature(e, *v)))
            .collect::<Vec<_>>()
            .join("; ")
    );
    let at0 = curve(e, Variant::Lbs).first().map_or(0.0, |p| p.1);
    let _ = writeln!(
        md,
        "At 0° every curve starts from the mesh's own facet angles ({at0:.1}° on the original mesh): \
         linear subdivision puts new vertices on the old flat facets, so it cannot lower that floor. \
         What differs is how much each method adds as the joint bends. With a linear `t`, bones \
         blending has a crease where the blend region starts and ends (`t`'s slope jumps there); \
         on the finer mesh the crease is sampled more sharply, so 1:4 alone does not guarantee a \
         smoother skin. The smoothstep `t` has no such jump. The ordering above is the measured \
         one; `tests/report.rs` asserts it, so a change in it is a regression to explain.\n"
    );
    let series = curves(&e.fig9);
    write_file(
        dir,
        "fig9.svg",
        plot::line_chart(
            "Fig. 9: curvature relative to the joint",
            "bend angle (degrees)",
            "curvature (degrees)",
            &series,
        )
        .as_bytes(),
    )
}

/// The section of Tables 1 and 2 in `report.md`, beside the paper's
/// figures, and `tables.csv` and `tables.svg` in `dir`.
fn write_tables(md: &mut String, e: &Experiments, dir: &Path) -> Result<(), ReportError> {
    let _ = writeln!(md, "## Tables 1 and 2: time per frame and mesh size\n");
    let _ = writeln!(
        md,
        "| mesh | vertices | triangles | LBS (µs/frame) | bones blending (µs/frame) | BB / LBS | paper: vertices | paper: BB / no BB |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    let paper = [(1507, 19.04 / 16.57), (2065, 32.7 / 23.31)];
    let mut csv =
        String::from("mesh,vertices,triangles,lbs_us,bb_us,ratio,paper_vertices,paper_ratio\n");
    for (r, (pv, pr)) in e.tables.iter().zip(paper) {
        let ratio = r.bb_us / r.lbs_us;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {pv} | {pr:.2} |",
            r.mesh, r.vertices, r.triangles, r.lbs_us, r.bb_us, ratio
        );
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{ratio},{pv},{pr}",
            r.mesh, r.vertices, r.triangles, r.lbs_us, r.bb_us
        );
    }
    let _ = writeln!(
        md,
        "\nThe paper's times (16.57/19.04 ms original, 23.31/32.7 ms 1:4) are of 2003 hardware \
         with rendering included; the ratio that carries over is bones blending over vertex \
         blending on the same mesh. skinwire's times are the skinning alone (one thread, minimum \
         over batches of one run); its bones blending uses the paper's §4 per-joint axis/angle \
         cache, so a bound vertex costs a `t·φ` rotation, not a matrix SLERP.\n"
    );
    write_file(dir, "tables.csv", csv.as_bytes())?;
    let bars: Vec<(String, f32)> = e
        .tables
        .iter()
        .flat_map(|r| {
            [
                (format!("{} LBS", r.mesh), r.lbs_us as f32),
                (format!("{} BB", r.mesh), r.bb_us as f32),
            ]
        })
        .collect();
    write_file(
        dir,
        "tables.svg",
        plot::bar_chart("Tables 1–2: time per frame", "µs per frame", &bars).as_bytes(),
    )
}

/// Fig. 11's section of `report.md`, and `fig11.csv` and `fig11.svg` in
/// `dir`.
fn write_fig11(md: &mut String, e: &Experiments, dir: &Path) -> Result<(), ReportError> {
    let _ = writeln!(
        md,
        "## Fig. 11: the fencing posture (90° twist with a 60° bend)\n"
    );
    measure_table(md, &e.fig11);
    let _ = writeln!(
        md,
        "\nThe paper's posture twists the shoulder against the torso; the built-in arm has no \
         torso, so the twist and the bend are applied at the studied joint, which is where \
         the skin must blend them. Under a bend the axis distance of a vertex half-way through \
         the blend is measured against one of the two bones, so it falls for every method; \
         the distance to the joint (last column) is what bones blending keeps exactly and LBS \
         does not. Posed meshes: `fig11-*.glb`.\n"
    );
    write_file(dir, "fig11.csv", measure_csv(&e.fig11).as_bytes())?;
    // Volume is what the posture costs LBS most visibly; an open mesh has
    // none, and then the largest change of distance to the joint is shown.
    let closed = e.fig11.iter().all(|m| m.volume_ratio.is_some());
    let bars: Vec<(String, f32)> = e
        .fig11
        .iter()
        .map(|m| {
            let y = if closed {
                m.volume_ratio.unwrap_or(0.0) as f32
            } else {
                m.distance_change_max
            };
            (m.variant.label().to_owned(), y)
        })
        .collect();
    let (title, axis) = if closed {
        ("Fig. 11: fencing posture, volume / rest", "volume / rest")
    } else {
        (
            "Fig. 11: fencing posture, largest change of distance to the joint",
            "relative change",
        )
    };
    write_file(
        dir,
        "fig11.svg",
        plot::bar_chart(title, axis, &bars).as_bytes(),
    )
}
