//! The paper's curvature metric (§4, "Implementation").
//!
//! The curvature of a triangle `T` with edge-neighbours `T₁…T₃` is the
//! largest angle between the normal of `T` and a neighbour's normal. The
//! curvature of a mesh relative to joint `j` is the largest curvature of the
//! triangles connected to `j` (all three vertices attached to it). Lower is
//! smoother; a smooth surface sampled ever finer tends to zero.

use std::collections::HashMap;

use glam::Vec3;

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

/// For each triangle, the triangles that share an edge with it.
pub fn edge_neighbours(triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let mut by_edge: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for (i, t) in triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            by_edge
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push(i as u32);
        }
    }
    let mut out = vec![Vec::new(); triangles.len()];
    for tris in by_edge.values() {
        for &a in tris {
            for &b in tris {
                if a != b && !out[a as usize].contains(&b) {
                    out[a as usize].push(b);
                }
            }
        }
    }
    out
}

/// The curvature (radians) of every triangle.
pub fn triangle_curvatures(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<f32> {
    let normals = triangle_normals(positions, triangles);
    edge_neighbours(triangles)
        .iter()
        .enumerate()
        .map(|(i, ns)| {
            ns.iter()
                .map(|&k| normals[i].dot(normals[k as usize]).clamp(-1.0, 1.0).acos())
                .fold(0.0, f32::max)
        })
        .collect()
}

/// The curvature of the mesh over the triangles `connected` selects (the
/// paper's "relative to joint j" when it selects the triangles whose three
/// vertices are attached to `j`).
pub fn mesh_curvature(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    connected: impl Fn(&[u32; 3]) -> bool,
) -> f32 {
    triangle_curvatures(positions, triangles)
        .into_iter()
        .zip(triangles)
        .filter(|(_, t)| connected(t))
        .map(|(c, _)| c)
        .fold(0.0, f32::max)
}
