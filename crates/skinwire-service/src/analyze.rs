//! One analyze request, the same for the REST API and the CLI: deform a rig
//! at one pose with several methods and measure each with the core's
//! quality metrics ([`crate::skin::quality`]) at the joints asked for.
//!
//! The triangles "connected to" a joint, and the vertices bound to it, are
//! the same for every method (so methods are compared on the same skin):
//! the rig's bones-blending binding when it has a configuration, else each
//! vertex's dominant joint, as for subdivision.

use glam::Vec3;
use serde::Serialize;

use crate::rig::Rig;
use crate::rig::subdivide::surface;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::quality::{self, JointFrame, Stats};
use crate::skin::subdivision::{
    bound_joints, connected_joints, weld_by_position, welded_triangles,
};
use crate::skin::{
    Cancel, Frame, JointCache, JointIndex, MethodKind, Pose, SkinError, subdivision::Surface,
};

/// Maximum, mean and 95th percentile, in degrees or as a ratio.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StatsJson {
    /// The largest value.
    pub max: f32,
    /// The mean.
    pub mean: f32,
    /// The 95th percentile.
    pub p95: f32,
}

impl StatsJson {
    fn of(s: Stats, scale: f32) -> Self {
        Self {
            max: s.max * scale,
            mean: s.mean * scale,
            p95: s.p95 * scale,
        }
    }
}

/// Posed-over-rest distance to the bone axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AxisJson {
    /// The most collapsed vertex (0: on the axis; 1: kept).
    pub min: f32,
    /// The mean over the bound vertices.
    pub mean: f32,
}

/// One joint's metrics under one method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointAnalysis {
    /// Its name.
    pub joint: String,
    /// Its index.
    pub index: usize,
    /// Vertices bound to it.
    pub vertices: usize,
    /// Triangles connected to it.
    pub triangles: usize,
    /// The paper's curvature over the connected triangles, degrees, posed.
    pub curvature_deg: Option<StatsJson>,
    /// The same at rest: what the mesh has before any pose.
    pub rest_curvature_deg: Option<StatsJson>,
    /// Relative change of the bound vertices' distance to the joint.
    pub distance_change: Option<StatsJson>,
    /// Distance to the bone axis, posed over rest.
    pub axis_ratio: Option<AxisJson>,
}

/// The signed volume of a closed mesh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VolumeJson {
    /// At rest (bind pose).
    pub rest: f64,
    /// Posed.
    pub posed: f64,
    /// Posed over rest.
    pub ratio: f64,
}

/// One method's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodAnalysis {
    /// The method's wire name.
    pub method: &'static str,
    /// Volume, when the mesh is closed (every welded edge in two triangles).
    pub volume: Option<VolumeJson>,
    /// Per joint, in the order asked.
    pub joints: Vec<JointAnalysis>,
}

/// The whole answer.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    /// Vertices of the rig.
    pub vertex_count: usize,
    /// Triangles of the rig.
    pub triangle_count: usize,
    /// Whether the welded mesh is closed (so volume is defined).
    pub closed: bool,
    /// How "connected" was decided: `"bones_blending"` or `"dominant"`.
    pub connected_by: &'static str,
    /// Per method, in the order asked.
    pub methods: Vec<MethodAnalysis>,
}

/// Radians to degrees, for the curvature figures.
const DEGREES: f32 = 180.0 / std::f32::consts::PI;

/// What the rig looks like to the metrics, computed once per analysis.
struct Prepared {
    welded: Vec<[u32; 3]>,
    closed: bool,
    rest_volume: f64,
    /// Per joint asked: its bound vertices and connected triangles.
    members: Vec<(Vec<u32>, Vec<usize>)>,
    /// Per joint asked: the rest curvature of its triangles, degrees (the
    /// same for every method).
    rest_curvature: Vec<Option<StatsJson>>,
    rest_joints: Vec<Vec3>,
}

fn prepare(
    rig: &Rig,
    surface: &Surface,
    selection: Option<&BonesBlendingBinding>,
    joints: &[JointIndex],
    cancel: &Cancel,
) -> Result<Prepared, SkinError> {
    let mesh = &rig.mesh;
    // Each step is one linear pass (tens of milliseconds on a million
    // triangles): the flag is looked at between them.
    let weld = weld_by_position(mesh.positions());
    cancel.check()?;
    let welded = welded_triangles(&weld, surface);
    cancel.check()?;
    let bound = bound_joints(mesh, selection);
    cancel.check()?;
    let owner = connected_joints(surface, &bound, joints);
    cancel.check()?;
    // One pass over the vertices and one over the triangles, whatever the
    // number of joints asked (it was a pass per joint).
    let mut slot = vec![None; mesh.skeleton().len()];
    for (k, j) in joints.iter().enumerate() {
        slot[j.get()] = Some(k);
    }
    let mut members: Vec<(Vec<u32>, Vec<usize>)> = vec![Default::default(); joints.len()];
    for (v, b) in bound.iter().enumerate() {
        cancel.every(v)?;
        if let Some(k) = b.and_then(|j| slot[j.get()]) {
            members[k].0.push(v as u32);
        }
    }
    for (t, o) in owner.iter().enumerate() {
        cancel.every(t)?;
        if let Some(k) = o.and_then(|j| slot[j.get()]) {
            members[k].1.push(t);
        }
    }
    let rest = crate::skin::curvature::triangle_curvatures(mesh.positions(), &welded, cancel)?;
    let rest_curvature = members
        .iter()
        .map(|(_, tris)| {
            Stats::of(tris.iter().map(|&t| rest[t])).map(|s| StatsJson::of(s, DEGREES))
        })
        .collect();
    let skel = mesh.skeleton();
    Ok(Prepared {
        closed: quality::is_closed(&welded),
        rest_volume: quality::signed_volume(mesh.positions(), &welded),
        welded,
        members,
        rest_curvature,
        rest_joints: skel.joints().map(|j| skel.bind_position(j)).collect(),
    })
}

/// Measures `methods` at `pose` on `joints`. `binding` is the rig's
/// bones-blending binding (used by that method); `selection` is it again
/// when the rig has a configuration, `None` for the dominant-joint rule.
/// Costs O(methods × (V + T log T)); `cancel` is looked at throughout.
pub fn analyze(
    rig: &Rig,
    binding: &BonesBlendingBinding,
    selection: Option<&BonesBlendingBinding>,
    pose: &Pose,
    methods: &[MethodKind],
    joints: &[JointIndex],
    cancel: &Cancel,
) -> Result<Analysis, SkinError> {
    let surface = surface(rig);
    let prep = prepare(rig, &surface, selection, joints, cancel)?;
    let mesh = &rig.mesh;
    let skel = mesh.skeleton();
    let mut cache = JointCache::new(skel);
    let mut frame = Frame::new(mesh.vertex_count(), false);
    let child_of = |j: JointIndex| {
        binding
            .joints()
            .iter()
            .find(|r| r.joint == j)
            .and_then(|r| r.child)
    };
    let mut out = Vec::with_capacity(methods.len());
    for &kind in methods {
        cancel.check()?;
        let settings = crate::pipeline::Settings::new(kind, false);
        crate::pipeline::deform_pose(mesh, binding, settings, pose, &mut cache, &mut frame)?;
        cancel.check()?;
        let posed = frame.positions();
        let posed_joints: Vec<Vec3> = skel
            .joints()
            .map(|j| {
                cache
                    .skinning_matrix(j.get())
                    .transform_point3(prep.rest_joints[j.get()])
            })
            .collect();
        let curv = crate::skin::curvature::triangle_curvatures(posed, &prep.welded, cancel)?;
        let volume = prep.closed.then(|| {
            let v = quality::signed_volume(posed, &prep.welded);
            VolumeJson {
                rest: prep.rest_volume,
                posed: v,
                ratio: v / prep.rest_volume,
            }
        });
        let per_joint = joints
            .iter()
            .zip(&prep.members)
            .zip(&prep.rest_curvature)
            .map(|((&j, (verts, tris)), rest_curvature)| {
                let rest_frame = JointFrame::of(skel, j, child_of(j), &prep.rest_joints);
                let posed_frame = JointFrame::of(skel, j, child_of(j), &posed_joints);
                let q = quality::joint_quality(
                    j,
                    verts,
                    tris,
                    &curv,
                    (mesh.positions(), &rest_frame),
                    (posed, &posed_frame),
                );
                JointAnalysis {
                    joint: skel.name(j).to_owned(),
                    index: j.get(),
                    vertices: q.vertices,
                    triangles: q.triangles,
                    curvature_deg: q.curvature.map(|s| StatsJson::of(s, DEGREES)),
                    rest_curvature_deg: *rest_curvature,
                    distance_change: q.distance_change.map(|s| StatsJson::of(s, 1.0)),
                    axis_ratio: q.axis_ratio.map(|a| AxisJson {
                        min: a.min,
                        mean: a.mean,
                    }),
                }
            })
            .collect();
        out.push(MethodAnalysis {
            method: kind.as_str(),
            volume,
            joints: per_joint,
        });
    }
    Ok(Analysis {
        vertex_count: mesh.vertex_count(),
        triangle_count: rig.triangle_count(),
        closed: prep.closed,
        connected_by: if selection.is_some() {
            "bones_blending"
        } else {
            "dominant"
        },
        methods: out,
    })
}
