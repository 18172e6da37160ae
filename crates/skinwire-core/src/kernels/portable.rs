//! Portable fast kernels: the same data flow as the SIMD kernels (cached
//! per-joint constants, fixed-width rows, SoA blocks), written with glam's
//! SSE2-backed vectors. They run where AVX2 is missing, and serve as the
//! second implementation the SIMD kernels are tested against.

use glam::{Mat3A, Vec3A, Vec4};

use super::{Out, Rows};
use crate::cache::{BlendJoint, JointCache, LineMat4, normal_matrix, rotate_half};
use crate::dual_quat::DualQuat;
use crate::lanes::{Block, LANES, NormalBlock};

#[inline]
fn load(p: &[f32; 3]) -> Vec3A {
    Vec3A::from_array(*p)
}

#[inline]
fn normalize(v: Vec3A) -> Vec3A {
    v.normalize_or_zero()
}

/// The blended matrix `Σ wᵢ S(jᵢ)` as four columns.
#[inline]
fn blend_matrix(skin: &[LineMat4], joints: &[u16], weights: &[f32]) -> [Vec4; 4] {
    let mut c = [Vec4::ZERO; 4];
    for (&j, &w) in joints.iter().zip(weights) {
        let m = &skin[j as usize].0;
        c[0] += m.x_axis * w;
        c[1] += m.y_axis * w;
        c[2] += m.z_axis * w;
        c[3] += m.w_axis * w;
    }
    c
}

/// Applies blended columns to a point.
#[inline]
fn apply(c: &[Vec4; 4], p: Vec3A) -> Vec3A {
    Vec3A::from_vec4(c[0] * p.x + c[1] * p.y + c[2] * p.z + c[3])
}

/// LBS of one vertex with any number of influences.
#[inline]
pub(crate) fn lbs_vertex(
    skin: &[LineMat4],
    joints: &[u16],
    weights: &[f32],
    p: &[f32; 3],
    n: Option<&[f32; 3]>,
) -> (Vec3A, Vec3A) {
    let c = blend_matrix(skin, joints, weights);
    let pos = apply(&c, load(p));
    let nrm = match n {
        Some(n) => {
            let m = Mat3A::from_cols(
                Vec3A::from_vec4(c[0]),
                Vec3A::from_vec4(c[1]),
                Vec3A::from_vec4(c[2]),
            );
            normalize(normal_matrix(m) * load(n))
        }
        None => Vec3A::ZERO,
    };
    (pos, nrm)
}

/// LBS over vertices `start..end`.
///
/// # Safety
/// No other task writes a vertex of `start..end` while this runs (the
/// callers split a frame into disjoint ranges). Indices past `out`'s
/// length panic; they never write out of bounds.
pub(crate) unsafe fn lbs(skin: &[LineMat4], rows: &Rows, start: usize, end: usize, out: &Out) {
    let s = rows.stride;
    for v in start..end {
        let (pos, nrm) = lbs_vertex(
            skin,
            &rows.joints[v * s..(v + 1) * s],
            &rows.weights[v * s..(v + 1) * s],
            &rows.positions[v],
            rows.normals.map(|n| &n[v]),
        );
        // SAFETY: `v` is in this task's range, which no other task writes
        // (this function's contract).
        unsafe { out.write(v, pos, rows.normals.is_some().then_some(nrm)) };
    }
}

/// Rigid skinning over `start..end`: each vertex follows its dominant joint.
///
/// # Safety
/// No other task writes a vertex of `start..end` while this runs (the
/// callers split a frame into disjoint ranges). Indices past `out`'s
/// length panic; they never write out of bounds.
pub(crate) unsafe fn rigid(cache: &JointCache, rows: &Rows, start: usize, end: usize, out: &Out) {
    for v in start..end {
        let j = rows.dominant[v] as usize;
        let pos = cache.skin[j].0.transform_point3a(load(&rows.positions[v]));
        let nrm = rows
            .normals
            .map(|n| normalize(cache.normal[j] * load(&n[v])));
        // SAFETY: as in `lbs`.
        unsafe { out.write(v, pos, nrm) };
    }
}

/// DQS of one vertex with any number of influences.
#[inline]
pub(crate) fn dqs_vertex(
    cache: &JointCache,
    joints: &[u16],
    weights: &[f32],
    p: &[f32; 3],
    n: Option<&[f32; 3]>,
) -> (Vec3A, Vec3A) {
    let first = &cache.dq[joints[0] as usize];
    let mut acc = DualQuat {
        real: first.real * weights[0],
        dual: first.dual * weights[0],
    };
    for (&j, &w) in joints.iter().zip(weights).skip(1) {
        let dq = &cache.dq[j as usize];
        let w = if first.real.dot(dq.real) < 0.0 { -w } else { w };
        acc = acc.add_scaled(dq, w);
    }
    let len = acc.real.length();
    let (r, d) = (acc.real / len, acc.dual / len);
    let mut pos = load(p);
    let mut nrm = n.map(load);
    if cache.any_stretch {
        let mut stretch = Mat3A::ZERO;
        for (&j, &w) in joints.iter().zip(weights) {
            stretch += Mat3A::from(cache.stretch[j as usize]) * w;
        }
        pos = stretch * pos;
        nrm = nrm.map(|n| normal_matrix(stretch) * n);
    }
    // p' = p + 2 r×(r×p + w p) + 2 (w d − d_w r + r × d), r and d the vector parts.
    let rv = Vec3A::from_vec4(r);
    let dv = Vec3A::from_vec4(d);
    let rotate = |x: Vec3A| x + 2.0 * rv.cross(rv.cross(x) + r.w * x);
    let t = 2.0 * (r.w * dv - d.w * rv + rv.cross(dv));
    let pos = rotate(pos) + t;
    let nrm = nrm.map_or(Vec3A::ZERO, |n| normalize(rotate(n)));
    (pos, nrm)
}

/// DQS over `start..end`.
///
/// # Safety
/// No other task writes a vertex of `start..end` while this runs (the
/// callers split a frame into disjoint ranges). Indices past `out`'s
/// length panic; they never write out of bounds.
pub(crate) unsafe fn dqs(cache: &JointCache, rows: &Rows, start: usize, end: usize, out: &Out) {
    let s = rows.stride;
    for v in start..end {
        let (pos, nrm) = dqs_vertex(
            cache,
            &rows.joints[v * s..(v + 1) * s],
            &rows.weights[v * s..(v + 1) * s],
            &rows.positions[v],
            rows.normals.map(|n| &n[v]),
        );
        // SAFETY: as in `lbs`.
        unsafe { out.write(v, pos, rows.normals.is_some().then_some(nrm)) };
    }
}

/// One vertex with its center of rotation `center` (`[x, y, z, 1]`; `w =
/// 0`: no center, LBS): `q = normalise(Σ wᵢ qᵢ)`, each joint's rotation
/// (`JointCache::dq`'s real parts) in the hemisphere of the heaviest
/// influence's (the row's first), `v' = R(v − p) + (Σ wᵢ S(jᵢ)) p`, `n' = R n`.
#[inline]
pub(crate) fn cor_vertex(
    cache: &JointCache,
    joints: &[u16],
    weights: &[f32],
    p: &[f32; 3],
    n: Option<&[f32; 3]>,
    center: &[f32; 4],
) -> (Vec3A, Vec3A) {
    if center[3] == 0.0 {
        return lbs_vertex(&cache.skin, joints, weights, p, n);
    }
    let c = blend_matrix(&cache.skin, joints, weights);
    let heaviest = cache.dq[joints[0] as usize].real;
    let mut q = Vec4::ZERO;
    for (&j, &w) in joints.iter().zip(weights) {
        let qj = cache.dq[j as usize].real;
        q += qj * if qj.dot(heaviest) < 0.0 { -w } else { w };
    }
    let r = Mat3A::from_quat(glam::Quat::from_vec4(q.normalize()));
    let pc = Vec3A::new(center[0], center[1], center[2]);
    let pos = r * (load(p) - pc) + apply(&c, pc);
    let nrm = n.map_or(Vec3A::ZERO, |n| normalize(r * load(n)));
    (pos, nrm)
}

/// Centers of rotation over `start..end`.
///
/// # Safety
/// No other task writes a vertex of `start..end` while this runs (the
/// callers split a frame into disjoint ranges). Indices past `out`'s
/// length panic; they never write out of bounds.
pub(crate) unsafe fn cor(cache: &JointCache, rows: &Rows, start: usize, end: usize, out: &Out) {
    let s = rows.stride;
    for v in start..end {
        let (pos, nrm) = cor_vertex(
            cache,
            &rows.joints[v * s..(v + 1) * s],
            &rows.weights[v * s..(v + 1) * s],
            &rows.positions[v],
            rows.normals.map(|n| &n[v]),
            &rows.centers[v],
        );
        // SAFETY: as in `lbs`.
        unsafe { out.write(v, pos, rows.normals.is_some().then_some(nrm)) };
    }
}

/// Bones blending of one lane, rigid `S(p)^-1 S(j)` or not.
#[inline]
pub(crate) fn blend_lane(bj: &BlendJoint, x: Vec3A, t: f32, n: Option<Vec3A>) -> (Vec3A, Vec3A) {
    let half = 0.5 * t * bj.screw.angle;
    let (s, c) = half.sin_cos();
    let axis = Vec3A::from(bj.screw.axis);
    let sp3 = Mat3A::from_mat4(bj.parent_skin);
    match bj.stretch {
        None => {
            let v = rotate_half(axis, s, c, x - Vec3A::from(bj.screw.point));
            let pos = Vec3A::from(bj.base) + t * Vec3A::from(bj.shift_out) + sp3 * v;
            let nrm = n.map_or(Vec3A::ZERO, |n| {
                normalize(bj.parent_normal * rotate_half(axis, s, c, n))
            });
            (pos, nrm)
        }
        Some(p) => {
            let pt = Mat3A::IDENTITY + (Mat3A::from(p) - Mat3A::IDENTITY) * t;
            let pivot = Vec3A::from(bj.pivot);
            let xk = pivot + pt * (x - pivot);
            let v = rotate_half(axis, s, c, xk - Vec3A::from(bj.screw.point));
            let pos = Vec3A::from(bj.base) + t * Vec3A::from(bj.shift_out) + sp3 * v;
            let nrm = n.map_or(Vec3A::ZERO, |n| {
                let rot = Mat3A::from_quat(glam::Quat::from_axis_angle(bj.screw.axis, 2.0 * half));
                normalize(normal_matrix(sp3 * rot * pt) * n)
            });
            (pos, nrm)
        }
    }
}

/// Bones blending over a run of blocks of one joint.
///
/// # Safety
/// No other task writes a vertex these blocks name while this runs (each
/// vertex is in one lane of one block of one joint). Indices past `out`'s
/// length panic.
pub(crate) unsafe fn blend(
    bj: &BlendJoint,
    blocks: &[Block],
    normals: Option<&[NormalBlock]>,
    out: &Out,
) {
    for (b, block) in blocks.iter().enumerate() {
        for lane in 0..LANES {
            let v = block.index[lane];
            if v == u32::MAX {
                continue;
            }
            let x = Vec3A::new(block.x[lane], block.y[lane], block.z[lane]);
            let n = normals.map(|nb| Vec3A::new(nb[b].x[lane], nb[b].y[lane], nb[b].z[lane]));
            let (pos, nrm) = blend_lane(bj, x, block.t[lane], n);
            // SAFETY: no other task writes `v` (this function's contract).
            unsafe { out.write(v as usize, pos, n.map(|_| nrm)) };
        }
    }
}

/// `y += w·x` element by element, over the shorter of the two: the morph
/// pass's accumulation (the AVX2 one's reference).
///
/// # Safety
/// None beyond the arguments' (it is `unsafe` only to share the table's type).
pub(crate) unsafe fn axpy(w: f32, x: &[f32], y: &mut [f32]) {
    // A multiply and an add, not `mul_add`: without FMA in the baseline
    // target that would be a call to the C library's `fmaf`.
    for (y, x) in y.iter_mut().zip(x) {
        *y += w * x;
    }
}

/// `y += step·x` over 16-bit values, element by element, over the shorter
/// of the two: the morph pass's accumulation of compact deltas (the AVX2
/// one's reference), `step` the block's step times the target's weight.
///
/// # Safety
/// None beyond the arguments' (it is `unsafe` only to share the table's type).
pub(crate) unsafe fn axpy_i16(step: f32, x: &[i16], y: &mut [f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y += step * x as f32;
    }
}
