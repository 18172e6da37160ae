//! Skin-quality metrics: numbers a user can choose a method with.
//!
//! - **Curvature** (paper §4): per triangle the largest angle between its
//!   normal and an edge neighbour's ([`super::curvature`]); per joint the
//!   maximum, mean and 95th percentile over its connected triangles.
//! - **Distance preservation** (paper §5): for the vertices bound to `j`,
//!   the relative change of their distance to `j`'s position, posed against
//!   rest. A rigid motion keeps it at 0.
//! - **Axis distance** (the collapsed-elbow measure): for the vertices
//!   bound to `j`, the distance to the axis of their bone (the parent bone
//!   `p → j` behind the joint, the child bone `j → k` past it), posed over
//!   rest. LBS under a 180° twist drives it to 0; 1 is kept shape.
//! - **Volume**: the signed volume of a closed mesh (every welded edge in
//!   exactly two triangles), posed over rest.
//!
//! Triangles are given with welded vertex indices
//! ([`super::subdivision::weld_by_position`]), so that neighbours and
//! closedness are found across UV seams.

use std::collections::HashMap;

use glam::{DVec3, Vec3};

use super::skeleton::{JointIndex, Skeleton};

/// Maximum, mean and 95th percentile of a set of values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// The largest value.
    pub max: f32,
    /// The mean.
    pub mean: f32,
    /// The 95th percentile (nearest rank).
    pub p95: f32,
}

impl Stats {
    /// The statistics of `values`, `None` when empty.
    pub fn of(values: impl IntoIterator<Item = f32>) -> Option<Self> {
        let mut v: Vec<f32> = values.into_iter().collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f32::total_cmp);
        let mean = (v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64) as f32;
        // Nearest rank: the smallest value with at least 95% at or below it.
        let rank = ((0.95 * v.len() as f64).ceil() as usize).clamp(1, v.len());
        Some(Self {
            max: v[v.len() - 1],
            mean,
            p95: v[rank - 1],
        })
    }
}

/// The metrics of one joint at one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct JointQuality {
    /// The joint.
    pub joint: JointIndex,
    /// Vertices bound to it.
    pub vertices: usize,
    /// Triangles connected to it.
    pub triangles: usize,
    /// Curvature (radians) over the connected triangles.
    pub curvature: Option<Stats>,
    /// `| |v' − j'| / |v − j| − 1 |` over the bound vertices (those not at the joint).
    pub distance_change: Option<Stats>,
    /// Smallest and mean posed-over-rest distance to the bone axis.
    pub axis_ratio: Option<AxisRatio>,
}

/// Distance to the bone axis, posed over rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisRatio {
    /// The smallest ratio (the most collapsed vertex).
    pub min: f32,
    /// The mean ratio.
    pub mean: f32,
}

/// Rest and posed joint positions and bone axes, for the distance metrics.
#[derive(Debug, Clone, Copy)]
pub struct JointFrame {
    /// Position of the joint.
    pub joint: Vec3,
    /// Position of its parent, if it has one.
    pub parent: Option<Vec3>,
    /// Position of the child whose bone the joint starts, if one is known.
    pub child: Option<Vec3>,
}

impl JointFrame {
    /// The joint's frame from world positions of every joint (`positions[j]`),
    /// with `child` the bone's child (the only child when not given).
    pub fn of(
        skel: &Skeleton,
        j: JointIndex,
        child: Option<JointIndex>,
        positions: &[Vec3],
    ) -> Self {
        let child = child.or(match skel.children(j) {
            [k] => Some(*k),
            _ => None,
        });
        Self {
            joint: positions[j.get()],
            parent: skel.parent(j).map(|p| positions[p.get()]),
            child: child.map(|k| positions[k.get()]),
        }
    }
}

/// Whether a rest position lies past the joint (along `joint → child`),
/// where its bone is the child bone; behind it, the parent bone.
fn past_joint(v: Vec3, f: &JointFrame) -> bool {
    f.child
        .and_then(|k| (k - f.joint).try_normalize())
        .is_some_and(|d| (v - f.joint).dot(d) >= 0.0)
}

/// The distance from `v` to the line through `a` and `b`.
fn line_distance(v: Vec3, a: Vec3, b: Vec3) -> Option<f32> {
    let d = (b - a).try_normalize()?;
    let r = v - a;
    Some((r - d * r.dot(d)).length())
}

/// The distance to the axis of the bone chosen by `past`.
fn bone_distance(v: Vec3, f: &JointFrame, past: bool) -> Option<f32> {
    match (past, f.parent) {
        (false, Some(p)) => line_distance(v, p, f.joint),
        _ => line_distance(v, f.joint, f.child?),
    }
}

/// One vertex's distance to its bone's axis, posed over rest. Which bone a
/// vertex lies along (parent or child) is decided at rest and kept; `None`
/// when that bone is missing or the vertex is on its axis at rest.
pub fn axis_ratio_of(rest: Vec3, posed: Vec3, rf: &JointFrame, pf: &JointFrame) -> Option<f32> {
    let past = past_joint(rest, rf);
    let r = bone_distance(rest, rf, past)?;
    let p = bone_distance(posed, pf, past)?;
    (r > 1e-6).then_some(p / r)
}

/// The metrics of joint `j`: `bound` lists its vertices, `connected` its
/// triangles' indices into `curvatures`.
pub fn joint_quality(
    j: JointIndex,
    bound: &[u32],
    connected: &[usize],
    curvatures: &[f32],
    rest: (&[[f32; 3]], &JointFrame),
    posed: (&[[f32; 3]], &JointFrame),
) -> JointQuality {
    let (rp, rf) = rest;
    let (pp, pf) = posed;
    let at = |xs: &[[f32; 3]], v: u32| Vec3::from_array(xs[v as usize]);
    let scale = bound
        .iter()
        .map(|&v| (at(rp, v) - rf.joint).length())
        .fold(0.0f32, f32::max);
    let distance_change = Stats::of(bound.iter().filter_map(|&v| {
        let r = (at(rp, v) - rf.joint).length();
        // A vertex at the joint has no distance to keep.
        (r > 1e-4 * scale).then(|| ((at(pp, v) - pf.joint).length() / r - 1.0).abs())
    }));
    let ratios: Vec<f32> = bound
        .iter()
        .filter_map(|&v| axis_ratio_of(at(rp, v), at(pp, v), rf, pf))
        .collect();
    let axis_ratio = (!ratios.is_empty()).then(|| AxisRatio {
        min: ratios.iter().copied().fold(f32::INFINITY, f32::min),
        mean: (ratios.iter().map(|&x| f64::from(x)).sum::<f64>() / ratios.len() as f64) as f32,
    });
    JointQuality {
        joint: j,
        vertices: bound.len(),
        triangles: connected.len(),
        curvature: Stats::of(connected.iter().map(|&t| curvatures[t])),
        distance_change,
        axis_ratio,
    }
}

/// Whether every edge of `triangles` (welded indices) is in exactly two triangles.
pub fn is_closed(triangles: &[[u32; 3]]) -> bool {
    let mut count: HashMap<(u32, u32), u32> = HashMap::with_capacity(triangles.len() * 3 / 2);
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    !triangles.is_empty() && count.values().all(|&c| c == 2)
}

/// Vertex `v` in f64, so that sums over many triangles keep their digits.
fn f64_at(positions: &[[f32; 3]], v: u32) -> DVec3 {
    let [x, y, z] = positions[v as usize];
    DVec3::new(f64::from(x), f64::from(y), f64::from(z))
}

/// The signed volume enclosed by `triangles` (positive when they wind
/// counter-clockwise seen from outside), in f64: `Σ a·(b×c) / 6`.
pub fn signed_volume(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> f64 {
    let p = |v: u32| f64_at(positions, v);
    triangles
        .iter()
        .map(|t| p(t[0]).dot(p(t[1]).cross(p(t[2]))))
        .sum::<f64>()
        / 6.0
}

/// The total area of `triangles`, in f64.
pub fn area(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> f64 {
    let p = |v: u32| f64_at(positions, v);
    triangles
        .iter()
        .map(|t| 0.5 * (p(t[1]) - p(t[0])).cross(p(t[2]) - p(t[0])).length())
        .sum()
}
