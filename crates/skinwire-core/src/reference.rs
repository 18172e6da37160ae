//! The plain, obviously correct implementation of every method.
//!
//! Straight from the formulas, one vertex at a time, with no cache, no
//! fixed-width rows and no SIMD: forward kinematics is redone here, each
//! vertex reads its full influence list, bones blending decomposes
//! `S(p)^-1 S(j)` per vertex, and normals use the cofactor matrix written
//! out entry by entry. It allocates freely. Tests and the bench compare the
//! fast kernels against it.

use glam::{Mat3, Mat4, Quat, Vec3};

use super::bones_blending::BonesBlendingBinding;
use super::centers::deform_vertex;
use super::dual_quat::DualQuat;
use super::error::SkinError;
use super::mesh::SkinnedMesh;
use super::pose::Pose;
use super::rotation::{Screw, polar};
use super::{Method, MethodKind};

/// Deformed positions, and normals if asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct Deformed {
    /// Positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit normals, when asked for.
    pub normals: Option<Vec<[f32; 3]>>,
}

/// The skinning matrices `S(j) = F(j)·IBM(j)`, by a recursive walk up the tree.
pub fn skinning_matrices(mesh: &SkinnedMesh, pose: &Pose) -> Result<Vec<Mat4>, SkinError> {
    let skel = mesh.skeleton();
    if pose.len() != skel.len() {
        return Err(SkinError::Mismatch {
            what: "pose",
            got: pose.len(),
            expected: skel.len(),
            unit: "joints",
        });
    }
    fn world(skel: &super::Skeleton, pose: &Pose, j: super::JointIndex) -> Mat4 {
        let local = pose.joint(j).apply(skel.rest(j)).to_mat4();
        match skel.parent(j) {
            Some(p) => world(skel, pose, p) * local,
            None => local,
        }
    }
    Ok(skel
        .joints()
        .map(|j| world(skel, pose, j) * *skel.inverse_bind(j))
        .collect())
}

/// The cofactor matrix, entry by entry: `C[r][c] = (−1)^(r+c) · minor(r, c)`.
/// Equal to `det(M)·M^-T`.
pub fn cofactor(m: Mat3) -> Mat3 {
    let a = m.to_cols_array_2d(); // a[col][row]
    let e = |r: usize, c: usize| a[c][r];
    let minor = |r: usize, c: usize| {
        let rs: Vec<usize> = (0..3).filter(|&x| x != r).collect();
        let cs: Vec<usize> = (0..3).filter(|&x| x != c).collect();
        e(rs[0], cs[0]) * e(rs[1], cs[1]) - e(rs[0], cs[1]) * e(rs[1], cs[0])
    };
    let mut out = [[0f32; 3]; 3];
    for (c, col) in out.iter_mut().enumerate() {
        for (r, x) in col.iter_mut().enumerate() {
            let sign = if (r + c) % 2 == 0 { 1.0 } else { -1.0 };
            *x = sign * minor(r, c);
        }
    }
    Mat3::from_cols_array_2d(&out)
}

/// Transforms a normal by the inverse transpose of `m`, up to a positive
/// factor, and renormalises.
pub fn transform_normal(m: Mat3, n: Vec3) -> Vec3 {
    let s = m.determinant().signum();
    (cofactor(m) * n * s).normalize_or_zero()
}

/// `S(p) · pow(S(p)^-1 S(j), t)` as a matrix pair (position map, linear part),
/// decomposed from scratch.
pub fn blend_matrix(sp: Mat4, sj: Mat4, pivot: Vec3, t: f32) -> Result<Mat4, &'static str> {
    let m = sp.inverse() * sj;
    let (r, p) = polar(Mat3::from_mat4(m)).ok_or("not a rotation")?;
    let stretch = Mat3::IDENTITY + (p - Mat3::IDENTITY) * t;
    let k =
        Mat4::from_translation(pivot) * Mat4::from_mat3(stretch) * Mat4::from_translation(-pivot);
    // The rigid part M·K⁻¹ (at t = 1, K = P about the pivot).
    let k1 = Mat4::from_translation(pivot) * Mat4::from_mat3(p) * Mat4::from_translation(-pivot);
    let rigid = m * k1.inverse();
    let q = Quat::from_mat3(&r).normalize();
    let screw = Screw::from_rigid(q, rigid.w_axis.truncate(), pivot);
    Ok(sp * screw.pow(t) * k)
}

/// Deforms with the plain implementation of `method`.
pub fn deform(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    normals: bool,
) -> Result<Deformed, SkinError> {
    let skel = mesh.skeleton();
    let s = skinning_matrices(mesh, pose)?;
    let in_normals = match (normals, mesh.normals()) {
        (true, None) => return Err(SkinError::NoNormals),
        (true, Some(n)) => Some(n),
        (false, _) => None,
    };
    let infl = mesh.influences();
    let mut bound: Vec<Option<(usize, f32)>> = vec![None; mesh.vertex_count()];
    if let Method::BonesBlending(b) = method {
        check_binding(mesh, b)?;
        for (v, j, t) in b.assignments() {
            bound[v] = Some((j.get(), t));
        }
    }
    let mut positions = Vec::with_capacity(mesh.vertex_count());
    let mut out_normals = Vec::new();
    for v in 0..mesh.vertex_count() {
        let p = Vec3::from_array(mesh.positions()[v]);
        let n = in_normals.map(|ns| Vec3::from_array(ns[v]));
        let (pos, nrm) = match (method.kind(), bound[v]) {
            (MethodKind::BonesBlending, Some((j, t))) => {
                let joint = skel.index(j)?;
                let sp = skel.parent(joint).map_or(Mat4::IDENTITY, |p| s[p.get()]);
                let m = blend_matrix(sp, s[j], skel.bind_position(joint), t).map_err(|_| {
                    SkinError::NotARotation {
                        joint: skel.label(joint),
                        method: "bones blending",
                        det: Mat3::from_mat4(sp.inverse() * s[j]).determinant(),
                    }
                })?;
                (
                    m.transform_point3(p),
                    n.map(|n| transform_normal(Mat3::from_mat4(m), n)),
                )
            }
            (MethodKind::Rigid, _) => {
                let m = s[infl.dominant(v)];
                (
                    m.transform_point3(p),
                    n.map(|n| transform_normal(Mat3::from_mat4(m), n)),
                )
            }
            (MethodKind::Dqs, _) => dqs_vertex(mesh, &s, v, p, n)?,
            (MethodKind::Cor, _) => {
                let centers = mesh.centers().ok_or(SkinError::NoCenters)?;
                let w: Vec<(usize, f32)> = infl.vertex(v).collect();
                let center = centers.of(v).map(Vec3::from_array);
                let (pos, nrm) = deform_vertex(&s, &w, p, n.unwrap_or(Vec3::ZERO), center);
                (pos, n.map(|_| nrm.normalize_or_zero()))
            }
            _ => {
                let mut m = Mat4::ZERO;
                for (j, w) in infl.vertex(v) {
                    m += s[j] * w;
                }
                (
                    m.transform_point3(p),
                    n.map(|n| transform_normal(Mat3::from_mat4(m), n)),
                )
            }
        };
        positions.push(pos.to_array());
        if let Some(n) = nrm {
            out_normals.push(n.to_array());
        }
    }
    Ok(Deformed {
        positions,
        normals: normals.then_some(out_normals),
    })
}

fn check_binding(mesh: &SkinnedMesh, b: &BonesBlendingBinding) -> Result<(), SkinError> {
    if b.vertex_count() != mesh.vertex_count() {
        return Err(SkinError::Mismatch {
            what: "bones-blending binding",
            got: b.vertex_count(),
            expected: mesh.vertex_count(),
            unit: "vertices",
        });
    }
    Ok(())
}

fn dqs_vertex(
    mesh: &SkinnedMesh,
    s: &[Mat4],
    v: usize,
    p: Vec3,
    n: Option<Vec3>,
) -> Result<(Vec3, Option<Vec3>), SkinError> {
    let skel = mesh.skeleton();
    let mut dqs = Vec::new();
    let mut stretch = Mat3::ZERO;
    for (j, w) in mesh.influences().vertex(v) {
        let m3 = Mat3::from_mat4(s[j]);
        let (r, pm) = polar(m3).ok_or_else(|| SkinError::NotARotation {
            joint: skel.label(skel.index(j).expect("influence joints are validated")),
            method: "dual quaternion skinning",
            det: m3.determinant(),
        })?;
        let q = Quat::from_mat3(&r).normalize();
        dqs.push((
            DualQuat::from_rotation_translation(q, s[j].w_axis.truncate()),
            w,
        ));
        stretch += pm * w;
    }
    let dq = DualQuat::blend(dqs.iter().map(|(d, w)| (d, *w))).ok_or(SkinError::ZeroWeightSum {
        vertex: v,
        sum: 0.0,
    })?;
    let pos = dq.transform_point(stretch * p);
    let nrm = n.map(|n| (dq.rotation() * transform_normal(stretch, n)).normalize_or_zero());
    Ok((pos, nrm))
}

/// Diagonal of the axis-aligned bounding box of `points` (0 when empty).
pub fn bbox_diagonal(points: &[[f32; 3]]) -> f32 {
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for p in points {
        lo = lo.min(Vec3::from_array(*p));
        hi = hi.max(Vec3::from_array(*p));
    }
    if points.is_empty() {
        0.0
    } else {
        (hi - lo).length()
    }
}
