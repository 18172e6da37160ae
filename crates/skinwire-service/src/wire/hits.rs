//! The bodies and answers of the surface queries (`raycast`, `nearest`,
//! `bounds`): rays and points parsed into the core's checked types, at
//! most [`MAX_QUERIES`] a request; answers as JSON.

use serde::{Deserialize, Serialize};

use super::WireError;
use super::layer::LayerJson;
use super::pose::PoseJson;
use super::select::{ClipRef, MethodName};
use crate::skin::Skeleton;
use crate::skin::hits::{Aabb, HitMode, QueryPoint, Ray};

/// Most rays or points one request may ask about.
pub const MAX_QUERIES: usize = 1024;
/// Hits reported per ray with `"hits": "all"` unless `max_hits` says less.
pub const DEFAULT_MAX_HITS: usize = 16;
/// The most `max_hits` may ask for.
pub const MOST_HITS: usize = 256;
/// The most hits one answer may report (rays × `max_hits`).
pub const MOST_REPORTED_HITS: usize = 16_384;
/// The most bytes an answer's hits may take ([`check_answer`]).
pub const MOST_ANSWER_BYTES: usize = 16 << 20;
/// Bytes of one hit in an answer besides its joint's name: every number
/// at its longest, the keys and the triangle.
const HIT_BYTES: usize = 640;

/// Refuses a query whose answer could pass [`MOST_ANSWER_BYTES`]: `hits`
/// hits (rays, or rays × `max_hits`, or points), each naming a joint of
/// `skeleton`, at its longest name escaped (6 bytes a byte at worst). A
/// rig's names are bounded only by its metadata budget, so without this a
/// small request on a rig with a long joint name could ask for gigabytes.
pub fn check_answer(hits: usize, skeleton: &Skeleton) -> Result<(), WireError> {
    let longest = skeleton
        .joints()
        .map(|j| skeleton.name(j).len())
        .max()
        .unwrap_or(0);
    let bytes = hits.saturating_mul(HIT_BYTES.saturating_add(longest.saturating_mul(6)));
    if bytes > MOST_ANSWER_BYTES {
        return Err(WireError::Query(format!(
            "{hits} hits naming joints of up to {longest} bytes could answer {bytes} bytes, over the limit of {MOST_ANSWER_BYTES}; ask about fewer rays or points, or a smaller max_hits"
        )));
    }
    Ok(())
}

/// The most hits `queries` rays report in `mode`.
pub fn reported_hits(mode: HitMode, queries: usize) -> usize {
    match mode {
        HitMode::Closest => queries,
        HitMode::All(m) => queries.saturating_mul(m),
    }
}

/// Which hits a raycast reports.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum HitsWanted {
    /// The nearest hit of each ray.
    #[default]
    Closest,
    /// Every hit, nearest first, up to `max_hits`.
    All,
}

/// One ray as sent.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RayJson {
    /// Where it starts.
    pub origin: [f32; 3],
    /// Where it points (any non-zero length).
    pub direction: [f32; 3],
    /// The farthest hit that counts (none: any).
    pub max_distance: Option<f32>,
}

/// Body of `POST /v1/rigs/{id}/raycast`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RaycastBody {
    /// The skinning method (LBS when absent).
    #[serde(default)]
    pub method: MethodName,
    /// A pose (over the layers, when both are given), or
    pub pose: Option<PoseJson>,
    /// a clip and time, or
    pub clip: Option<ClipRef>,
    /// clip layers blended.
    pub layers: Option<Vec<LayerJson>>,
    /// The rays, at most [`MAX_QUERIES`].
    pub rays: Vec<RayJson>,
    /// `closest` (the default) or `all`.
    #[serde(default)]
    pub hits: HitsWanted,
    /// With `all`: hits reported per ray, 1 to [`MOST_HITS`].
    pub max_hits: Option<usize>,
}

/// Body of `POST /v1/rigs/{id}/nearest`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NearestBody {
    /// The skinning method (LBS when absent).
    #[serde(default)]
    pub method: MethodName,
    /// A pose (over the layers, when both are given), or
    pub pose: Option<PoseJson>,
    /// a clip and time, or
    pub clip: Option<ClipRef>,
    /// clip layers blended.
    pub layers: Option<Vec<LayerJson>>,
    /// The query points, at most [`MAX_QUERIES`].
    pub points: Vec<[f32; 3]>,
    /// The farthest answer that counts (none: any).
    pub max_distance: Option<f32>,
}

/// Body of `POST /v1/rigs/{id}/bounds`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundsBody {
    /// The skinning method (LBS when absent).
    #[serde(default)]
    pub method: MethodName,
    /// A pose (over the layers, when both are given), or
    pub pose: Option<PoseJson>,
    /// a clip and time, or
    pub clip: Option<ClipRef>,
    /// clip layers blended.
    pub layers: Option<Vec<LayerJson>>,
}

/// Refuses more than [`MAX_QUERIES`] of `what`.
fn count(what: &str, n: usize) -> Result<(), WireError> {
    if n > MAX_QUERIES {
        return Err(WireError::Query(format!(
            "{n} {what}, over the limit of {MAX_QUERIES} a request"
        )));
    }
    Ok(())
}

impl RaycastBody {
    /// The rays as the core's, each checked (`rays[i]: …` on error).
    pub fn rays(&self) -> Result<Vec<Ray>, WireError> {
        rays_of(&self.rays)
    }

    /// Which hits to report.
    pub fn mode(&self) -> Result<HitMode, WireError> {
        mode_of(self.hits, self.max_hits, self.rays.len())
    }
}

/// Rays as sent, as the core's, each checked (`rays[i]: …` on error), at
/// most [`MAX_QUERIES`]: for the REST body and the CLI's rays file.
pub fn rays_of(rays: &[RayJson]) -> Result<Vec<Ray>, WireError> {
    count("rays", rays.len())?;
    rays.iter()
        .enumerate()
        .map(|(i, r)| {
            Ray::new(r.origin, r.direction, r.max_distance)
                .map_err(|e| WireError::Query(format!("rays[{i}]: {e}")))
        })
        .collect()
}

/// Which hits `rays` rays report: `closest`, or `all` up to `max_hits`
/// (default [`DEFAULT_MAX_HITS`]) with at most [`MOST_REPORTED_HITS`] in
/// the answer.
pub fn mode_of(
    hits: HitsWanted,
    max_hits: Option<usize>,
    rays: usize,
) -> Result<HitMode, WireError> {
    let mode = match (hits, max_hits) {
        (HitsWanted::Closest, None) => HitMode::Closest,
        (HitsWanted::Closest, Some(_)) => {
            return Err(WireError::Shape(
                "\"max_hits\" goes with \"hits\": \"all\"".into(),
            ));
        }
        (HitsWanted::All, None) => HitMode::All(DEFAULT_MAX_HITS),
        (HitsWanted::All, Some(m)) if (1..=MOST_HITS).contains(&m) => HitMode::All(m),
        (HitsWanted::All, Some(m)) => {
            return Err(WireError::Query(format!(
                "max_hits {m} is outside 1 to {MOST_HITS}"
            )));
        }
    };
    if let HitMode::All(m) = mode
        && m.saturating_mul(rays) > MOST_REPORTED_HITS
    {
        return Err(WireError::Query(format!(
            "{rays} rays × max_hits {m} could report more than {MOST_REPORTED_HITS} hits; send fewer rays or a smaller max_hits"
        )));
    }
    Ok(mode)
}

impl NearestBody {
    /// The points as the core's, each checked (`points[i]: …` on error).
    pub fn points(&self) -> Result<Vec<QueryPoint>, WireError> {
        count("points", self.points.len())?;
        self.points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                QueryPoint::new(*p).map_err(|e| WireError::Query(format!("points[{i}]: {e}")))
            })
            .collect()
    }

    /// The farthest answer that counts.
    pub fn max_distance(&self) -> Result<f64, WireError> {
        match self.max_distance {
            None => Ok(f64::INFINITY),
            Some(m) if m >= 0.0 => Ok(m as f64),
            Some(m) => Err(WireError::Query(format!(
                "max_distance {m} is not a number ≥ 0"
            ))),
        }
    }
}

/// Where a triangle sits in the source glTF (as answered).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct TriangleRef {
    /// The node that instances the mesh.
    pub node: usize,
    /// The glTF mesh.
    pub mesh: usize,
    /// The primitive's index within the mesh.
    pub primitive: usize,
    /// The triangle's index within the primitive.
    pub index: usize,
    /// Its corners as indices into the frame's vertices (the rig's vertex
    /// order), so a client can draw it from the frame it holds.
    pub vertices: [u32; 3],
}

/// One point of the surface a query found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceHit {
    /// Along the ray, or from the query point.
    pub distance: f64,
    /// The point, in the frame's space.
    pub point: [f64; 3],
    /// The surface normal there (interpolated and renormalised where the
    /// frame has normals, else the triangle's own).
    pub normal: [f32; 3],
    /// The triangle.
    pub triangle: TriangleRef,
    /// Barycentric coordinates on it.
    pub barycentric: [f64; 3],
    /// The joint with the largest interpolated weight at the point.
    pub joint: usize,
}

/// One ray's answer: its hits nearest first, and how many there were
/// before a limit cut them.
#[derive(Debug, Clone, PartialEq)]
pub struct RayAnswer {
    /// The hits reported.
    pub hits: Vec<SurfaceHit>,
    /// Hits found (more than reported when the limit cut them).
    pub found: usize,
}

/// A joint in an answer.
#[derive(Debug, Serialize)]
pub struct JointJson<'a> {
    /// Its index in the rig's joint order.
    pub index: usize,
    /// Its name.
    pub name: &'a str,
}

/// One point found on the surface.
#[derive(Debug, Serialize)]
pub struct HitJson<'a> {
    /// Along the ray, or from the query point.
    pub distance: f64,
    /// The point.
    pub point: [f64; 3],
    /// The unit surface normal there.
    pub normal: [f32; 3],
    /// The triangle.
    pub triangle: TriangleRef,
    /// Barycentric coordinates on the triangle, for its three corners.
    pub barycentric: [f64; 3],
    /// The joint with the largest interpolated weight there.
    pub joint: JointJson<'a>,
}

impl<'a> HitJson<'a> {
    /// The answer form of `h`, its joint named from `skeleton`.
    pub fn of(h: &SurfaceHit, skeleton: &'a Skeleton) -> Self {
        HitJson {
            distance: h.distance,
            point: h.point,
            normal: h.normal,
            triangle: h.triangle,
            barycentric: h.barycentric,
            joint: JointJson {
                index: h.joint,
                name: joint_name(skeleton, h.joint),
            },
        }
    }
}

/// One ray's answer.
#[derive(Debug, Serialize)]
pub struct RayAnswerJson<'a> {
    /// Whether it hit anything.
    pub hit: bool,
    /// Hits found (more than `hits` holds when `max_hits` cut them).
    pub found: usize,
    /// The hits, nearest first.
    pub hits: Vec<HitJson<'a>>,
}

/// The answer of `raycast`, ray by ray.
pub fn raycast_json(answers: &[RayAnswer], skeleton: &Skeleton) -> serde_json::Value {
    let rays: Vec<RayAnswerJson<'_>> = answers
        .iter()
        .map(|a| RayAnswerJson {
            hit: !a.hits.is_empty(),
            found: a.found,
            hits: a.hits.iter().map(|h| HitJson::of(h, skeleton)).collect(),
        })
        .collect();
    serde_json::json!({ "rays": rays })
}

/// The answer of `nearest`, point by point (`null` where nothing is
/// within `max_distance`).
pub fn nearest_json(answers: &[Option<SurfaceHit>], skeleton: &Skeleton) -> serde_json::Value {
    let points: Vec<Option<HitJson<'_>>> = answers
        .iter()
        .map(|a| a.as_ref().map(|h| HitJson::of(h, skeleton)))
        .collect();
    serde_json::json!({ "points": points })
}

/// A box in an answer.
#[derive(Debug, Serialize)]
pub struct BoxJson {
    /// The low corner.
    pub min: [f32; 3],
    /// The high corner.
    pub max: [f32; 3],
}

/// One joint's box in an answer.
#[derive(Debug, Serialize)]
pub struct JointBoxJson<'a> {
    /// Its index in the rig's joint order.
    pub index: usize,
    /// Its name.
    pub name: &'a str,
    /// The low corner.
    pub min: [f32; 3],
    /// The high corner.
    pub max: [f32; 3],
}

/// The answer of `bounds`, or on a stream the `joint_bounds` message of
/// frame `seq` (typed, so a stream serialises each frame's boxes straight
/// to its text, without a JSON tree per frame).
#[derive(Debug, Serialize)]
pub struct BoundsAnswer<'a> {
    /// `joint_bounds` on a stream.
    #[serde(rename = "type", skip_serializing_if = "Option::is_none")]
    pub kind: Option<&'static str>,
    /// The frame's sequence number, on a stream.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seq: Option<u32>,
    /// The frame's box (none for a frame of no vertices).
    pub bounds: Option<BoxJson>,
    /// How a vertex is given to a joint: `dominant`.
    pub joint_rule: &'static str,
    /// Each joint's box that dominates any vertex.
    pub joints: Vec<JointBoxJson<'a>>,
}

impl<'a> BoundsAnswer<'a> {
    /// The frame's box `all` and each joint's, named from `skeleton`.
    pub fn of(all: &Aabb, joints: &[Aabb], skeleton: &'a Skeleton) -> Self {
        let joints = joints
            .iter()
            .enumerate()
            .filter(|(_, b)| !b.is_empty())
            .map(|(j, b)| JointBoxJson {
                index: j,
                name: joint_name(skeleton, j),
                min: b.min,
                max: b.max,
            })
            .collect();
        let bounds = (!all.is_empty()).then_some(BoxJson {
            min: all.min,
            max: all.max,
        });
        BoundsAnswer {
            kind: None,
            seq: None,
            bounds,
            joint_rule: "dominant",
            joints,
        }
    }
}

/// The answer of `bounds`: the frame's box, and each joint's that
/// dominates any vertex.
pub fn bounds_json(all: &Aabb, joints: &[Aabb], skeleton: &Skeleton) -> serde_json::Value {
    // Numbers, strings and lists only: serialising them cannot fail.
    serde_json::to_value(BoundsAnswer::of(all, joints, skeleton)).unwrap_or_default()
}

/// Joint `j`'s name (empty past the skeleton, which the core never gives).
fn joint_name(skeleton: &Skeleton, j: usize) -> &str {
    skeleton.index(j).map_or("", |j| skeleton.name(j))
}
