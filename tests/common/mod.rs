//! Helpers shared by the integration tests.
#![allow(dead_code)]

use glam::Vec3;
use skinwire::skin::{
    Backend, DeformOptions, Frame, JointCache, Method, Pose, SkinError, SkinnedMesh, Threads,
    deform_with, reference,
};

/// Every kernel set this CPU runs.
pub fn backends() -> Vec<Backend> {
    [Backend::Portable, Backend::Avx2]
        .into_iter()
        .filter(|b| b.is_supported())
        .collect()
}

/// Runs the fast path once and returns (positions, normals).
pub fn fast(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    normals: bool,
    backend: Backend,
    threads: Threads,
) -> Result<(Vec<[f32; 3]>, Option<Vec<[f32; 3]>>), SkinError> {
    let mut cache = JointCache::new(mesh.skeleton());
    let mut frame = Frame::new(mesh.vertex_count(), normals);
    deform_with(
        mesh,
        pose,
        method,
        &mut cache,
        &mut frame,
        DeformOptions { threads, backend },
    )?;
    Ok((
        frame.positions().to_vec(),
        frame.normals().map(|n| n.to_vec()),
    ))
}

/// Fast results of every backend plus the reference, labelled.
pub fn all_impls(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    normals: bool,
) -> Vec<(String, Vec<[f32; 3]>, Option<Vec<[f32; 3]>>)> {
    let mut out = Vec::new();
    for b in backends() {
        let (p, n) = fast(mesh, pose, method, normals, b, Threads::Auto).expect("fast deform");
        out.push((format!("{}/{}", method.kind().as_str(), b.as_str()), p, n));
    }
    let r = reference::deform(mesh, pose, method, normals).expect("reference deform");
    out.push((
        format!("{}/reference", method.kind().as_str()),
        r.positions,
        r.normals,
    ));
    out
}

/// Largest distance between corresponding points.
pub fn max_dist(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| Vec3::from_array(*p).distance(Vec3::from_array(*q)))
        .fold(0.0, f32::max)
}

/// Diagonal of the bounding box of the points.
pub fn bbox_diagonal(points: &[[f32; 3]]) -> f32 {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for p in points {
        lo = lo.min(Vec3::from_array(*p));
        hi = hi.max(Vec3::from_array(*p));
    }
    (hi - lo).length()
}
