//! Per-joint boxes at a frame: for each joint, the box of the vertices it
//! dominates (its largest weight; ties to the lower joint), so the boxes
//! partition the mesh and their union is the frame's box.

use super::shapes::Aabb;
use crate::bindings::Influences;

/// One box per joint of `joint_count` (empty where a joint dominates no
/// vertex), from the frame `positions` of the mesh `influences` bind, in
/// vertex order (a slice, or a frame read in place); returns their union,
/// the frame's box.
pub fn joint_bounds(
    influences: &Influences,
    positions: impl IntoIterator<Item = [f32; 3]>,
    joint_count: usize,
    out: &mut Vec<Aabb>,
) -> Aabb {
    out.clear();
    out.resize(joint_count, Aabb::EMPTY);
    for (v, p) in positions
        .into_iter()
        .enumerate()
        .take(influences.vertex_count())
    {
        if let Some(b) = out.get_mut(influences.dominant(v)) {
            b.grow(p);
        }
    }
    out.iter().fold(Aabb::EMPTY, |all, b| Aabb::union(&all, b))
}
