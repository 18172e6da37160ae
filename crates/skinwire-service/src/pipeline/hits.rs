//! Questions about a deformed frame's surface (raycasts, nearest points,
//! per-joint boxes), answered by the core's `hits` on the frame the
//! pipeline made, and located on the rig: each triangle as its glTF node,
//! mesh, primitive and index, each hit's joint by the rig's joint order.

use crate::rig::Rig;
use crate::skin::hits::{self, Aabb, Bvh, HitError, HitMode, QueryPoint, Ray, RayHit};
use crate::skin::{Cancel, Frame};
use crate::wire::frame;
use crate::wire::hits::{RayAnswer, SurfaceHit, TriangleRef};

/// A rig's triangles and their tree, built once from the rest pose.
#[derive(Debug)]
pub struct HitSurface {
    bvh: Bvh,
    /// Per primitive, its first triangle in the tree's triangle order.
    starts: Vec<usize>,
}

impl HitSurface {
    /// The triangles of every primitive of `rig`, in the rig's vertex
    /// order, and their tree at rest.
    pub fn of(rig: &Rig) -> Result<HitSurface, HitError> {
        let starts = rig
            .primitives
            .iter()
            .scan(0, |first, p| {
                let here = *first;
                *first += p.indices.len() / 3;
                Some(here)
            })
            .collect();
        let triangles = crate::rig::centers::triangles(&rig.primitives, rig.mesh.vertex_count())?;
        Ok(HitSurface {
            bvh: Bvh::build(triangles, rig.mesh.positions())?,
            starts,
        })
    }

    /// The tree.
    pub fn bvh(&self) -> &Bvh {
        &self.bvh
    }

    /// Triangles over all primitives.
    pub fn triangle_count(&self) -> usize {
        self.bvh.triangles().len()
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.bvh.heap_bytes() + self.starts.capacity() * 8
    }

    /// The most a surface of `triangles` triangles holds, besides 8 bytes
    /// per primitive: its corners twice (12 bytes each), the leaf order
    /// (4), and its nodes (8 bytes each; at most one per triangle, since
    /// leaves hold two to four and nodes are fewer than twice the leaves,
    /// with room for the vector's growth): 44 bytes a triangle, checked
    /// against `heap_bytes` by `tests/api_hits.rs`.
    pub fn bytes_for(triangles: usize) -> usize {
        triangles.saturating_mul(12 + 12 + 4 + 16)
    }

    /// Where triangle `t` sits in `rig`'s glTF.
    fn locate(&self, rig: &Rig, t: u32) -> TriangleRef {
        let t = t as usize;
        let k = self.starts.partition_point(|&s| s <= t).saturating_sub(1);
        let p = &rig.primitives[k];
        TriangleRef {
            node: p.node,
            mesh: p.mesh,
            primitive: p.index,
            index: t - self.starts[k],
            vertices: self.bvh.triangles().corners(t),
        }
    }

    /// A core hit, located and completed at the frame.
    fn surface_hit(
        &self,
        rig: &Rig,
        frame: &Frame,
        t: u32,
        distance: f64,
        point: [f64; 3],
        bary: [f64; 3],
    ) -> SurfaceHit {
        let tris = self.bvh.triangles();
        SurfaceHit {
            distance,
            point,
            normal: hits::surface_normal(tris, frame.positions(), frame.normals(), t, bary),
            triangle: self.locate(rig, t),
            barycentric: bary,
            joint: hits::dominant_joint(rig.mesh.influences(), tris, t, bary),
        }
    }
}

/// The frame's tree boxes: the tree refitted to `frame`.
fn boxes(surface: &HitSurface, frame: &Frame) -> Result<Vec<Aabb>, HitError> {
    let mut boxes = Vec::new();
    surface.bvh.refit(frame.positions(), &mut boxes)?;
    Ok(boxes)
}

/// Every ray's hits on `frame` of `rig`, `cancel` looked at before each
/// ray (one ray tests at most every triangle).
pub fn raycast(
    rig: &Rig,
    surface: &HitSurface,
    frame: &Frame,
    rays: &[Ray],
    mode: HitMode,
    cancel: &Cancel,
) -> Result<Vec<RayAnswer>, HitError> {
    let boxes = boxes(surface, frame)?;
    let mut found: Vec<RayHit> = Vec::new();
    rays.iter()
        .map(|ray| {
            cancel.check()?;
            let n = hits::raycast(
                &surface.bvh,
                &boxes,
                frame.positions(),
                ray,
                mode,
                &mut found,
            )?;
            let hits = found
                .iter()
                .map(|h| {
                    let point = ray.at(h.distance);
                    surface.surface_hit(rig, frame, h.triangle, h.distance, point, h.barycentric)
                })
                .collect();
            Ok(RayAnswer { hits, found: n })
        })
        .collect()
}

/// Each point's nearest point of `frame`'s surface, within `max_distance`,
/// `cancel` looked at before each point.
pub fn nearest(
    rig: &Rig,
    surface: &HitSurface,
    frame: &Frame,
    points: &[QueryPoint],
    max_distance: f64,
    cancel: &Cancel,
) -> Result<Vec<Option<SurfaceHit>>, HitError> {
    let boxes = boxes(surface, frame)?;
    points
        .iter()
        .map(|q| {
            cancel.check()?;
            let hit = hits::nearest(&surface.bvh, &boxes, frame.positions(), q, max_distance)?;
            Ok(hit.map(|h| {
                surface.surface_hit(rig, frame, h.triangle, h.distance, h.point, h.barycentric)
            }))
        })
        .collect()
}

/// The frame's box and each joint's (the box of the vertices it
/// dominates; empty where it dominates none), in `joints` (reused).
pub fn joint_bounds(rig: &Rig, frame: &Frame, joints: &mut Vec<Aabb>) -> Aabb {
    positions_joint_bounds(rig, frame.positions().iter().copied(), joints)
}

/// [`joint_bounds`] of a frame as sent (`f32` or `q16`), read in place:
/// the boxes of the positions a client decodes. `None` if `bytes` is not
/// a frame of `rig`.
pub fn sent_joint_bounds(rig: &Rig, bytes: &[u8], joints: &mut Vec<Aabb>) -> Option<Aabb> {
    let positions = frame::positions(bytes)?;
    if positions.len() != rig.mesh.vertex_count() {
        return None;
    }
    Some(positions_joint_bounds(rig, positions, joints))
}

fn positions_joint_bounds(
    rig: &Rig,
    positions: impl IntoIterator<Item = [f32; 3]>,
    joints: &mut Vec<Aabb>,
) -> Aabb {
    let mesh = &rig.mesh;
    hits::joint_bounds(mesh.influences(), positions, mesh.skeleton().len(), joints)
}
