//! The paper's curvature metric (§4, "Implementation").
//!
//! The curvature of a triangle `T` with edge-neighbours `T₁…T₃` is the
//! largest angle between the normal of `T` and a neighbour's normal. The
//! curvature of a mesh relative to joint `j` is the largest curvature of the
//! triangles connected to `j` (all three vertices attached to it). Lower is
//! smoother; a smooth surface sampled ever finer tends to zero.

use glam::Vec3;

use super::cancel::Cancel;
use super::error::SkinError;

/// Unit normal of each triangle (zero for a degenerate one).
pub fn triangle_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| Vec3::from_array(positions[i as usize]));
            (b - a).cross(c - a).normalize_or_zero()
        })
        .collect()
}

/// Most triangles one edge may be shared by. A manifold edge has two, a
/// welded seam or a non-manifold edge a few more; hundreds of triangles on
/// one edge (a file whose positions are all one point) is degenerate
/// geometry on which the metric would be quadratic, and is refused.
pub const MAX_EDGE_TRIANGLES: usize = 16;

/// For each triangle, the triangles that share an edge with it, found by
/// sorting the edges: O(T log T). An edge whose two ends are one vertex
/// (a triangle collapsed by welding) joins nothing.
pub fn edge_neighbours(
    triangles: &[[u32; 3]],
    cancel: &Cancel,
) -> Result<Vec<Vec<u32>>, SkinError> {
    let mut edges: Vec<(u32, u32, u32)> = Vec::with_capacity(3 * triangles.len());
    for (i, t) in triangles.iter().enumerate() {
        cancel.every(i)?;
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                edges.push((a.min(b), a.max(b), i as u32));
            }
        }
    }
    edges.sort_unstable();
    let mut out = vec![Vec::new(); triangles.len()];
    for (g, group) in edges.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)).enumerate() {
        cancel.every(g)?;
        if group.len() > MAX_EDGE_TRIANGLES {
            return Err(SkinError::EdgeFan {
                a: group[0].0,
                b: group[0].1,
                triangles: group.len(),
                max: MAX_EDGE_TRIANGLES,
            });
        }
        for &(_, _, a) in group {
            for &(_, _, b) in group {
                // At most 3 × (MAX_EDGE_TRIANGLES − 1) entries: bounded.
                if a != b && !out[a as usize].contains(&b) {
                    out[a as usize].push(b);
                }
            }
        }
    }
    Ok(out)
}

/// The curvature (radians) of every triangle.
pub fn triangle_curvatures(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    cancel: &Cancel,
) -> Result<Vec<f32>, SkinError> {
    let normals = triangle_normals(positions, triangles);
    Ok(edge_neighbours(triangles, cancel)?
        .iter()
        .enumerate()
        .map(|(i, ns)| {
            ns.iter()
                .map(|&k| normals[i].dot(normals[k as usize]).clamp(-1.0, 1.0).acos())
                .fold(0.0, f32::max)
        })
        .collect())
}

/// The curvature of the mesh over the triangles `connected` selects (the
/// paper's "relative to joint j" when it selects the triangles whose three
/// vertices are attached to `j`).
pub fn mesh_curvature(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    connected: impl Fn(&[u32; 3]) -> bool,
) -> Result<f32, SkinError> {
    Ok(triangle_curvatures(positions, triangles, &Cancel::never())?
        .into_iter()
        .zip(triangles)
        .filter(|(_, t)| connected(t))
        .map(|(c, _)| c)
        .fold(0.0, f32::max))
}
