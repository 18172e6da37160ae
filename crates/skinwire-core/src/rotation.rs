//! Rotation helpers the paper relies on: axis-angle, the matrix SLERP
//! `K(K^-1 L)^t`, polar decomposition and the screw form of a rigid motion.
//!
//! These run once per joint per frame (or once per vertex in the reference
//! implementation), never in the fast per-vertex loops.

use glam::{Mat3, Mat4, Quat, Vec3};

/// Angles below this are treated as no rotation: the screw axis is then
/// undefined and the motion is a pure translation. At 1e-6 rad the rotation
/// moves a point 1 km from the axis by 1 mm, below f32 resolution there.
pub const MIN_ANGLE: f32 = 1e-6;

/// Axis and angle of a rotation matrix, after Eberly: the angle from the trace
/// and the skew part, the axis from the skew part, or from the symmetric part near π.
/// The angle is in `[0, π]`; for (near) identity the axis is +X.
pub fn axis_angle_from_mat3(m: Mat3) -> (Vec3, f32) {
    let trace = m.x_axis.x + m.y_axis.y + m.z_axis.z;
    let cos = ((trace - 1.0) * 0.5).clamp(-1.0, 1.0);
    // Skew part: (m − mᵀ)/2 = sin(angle)·[axis]×.
    let skew = Vec3::new(
        m.y_axis.z - m.z_axis.y,
        m.z_axis.x - m.x_axis.z,
        m.x_axis.y - m.y_axis.x,
    );
    // atan2 of both parts keeps full precision at every angle; acos of the
    // trace alone loses half the digits near 0.
    let angle = (0.5 * skew.length()).atan2(cos);
    if angle < MIN_ANGLE {
        return (Vec3::X, 0.0);
    }
    // Up to π/2 the skew part is well conditioned; beyond, 1 − cos ≥ 1 makes
    // the symmetric part the better source (the skew part vanishes at π).
    if angle <= std::f32::consts::FRAC_PI_2 {
        return (skew.normalize(), angle);
    }
    // The symmetric part is
    // cos·I + (1 − cos)·a·aᵀ, so a column of it, less cos on the diagonal,
    // is a multiple of a; take the column with the largest diagonal entry.
    let sym = (m + m.transpose()) * 0.5;
    let diag = [sym.x_axis.x - cos, sym.y_axis.y - cos, sym.z_axis.z - cos];
    let k = (0..3)
        .max_by(|&a, &b| diag[a].total_cmp(&diag[b]))
        .unwrap_or(0);
    let mut axis = sym.col(k) - Vec3::AXES[k] * cos;
    // The column gives the axis up to sign; the skew part, however small, fixes it.
    if axis.dot(skew) < 0.0 {
        axis = -axis;
    }
    (axis.normalize(), angle)
}

/// The rotation matrix about unit `axis` by `angle` (Rodrigues).
pub fn mat3_from_axis_angle(axis: Vec3, angle: f32) -> Mat3 {
    Mat3::from_axis_angle(axis, angle)
}

/// The paper's matrix SLERP `K(K^-1 L)^t`, with the power taken through
/// axis-angle exactly as §2 describes. `K` and `L` must be rotations.
pub fn matrix_slerp(k: Mat3, l: Mat3, t: f32) -> Mat3 {
    let m = k.transpose() * l;
    let (axis, angle) = axis_angle_from_mat3(m);
    k * mat3_from_axis_angle(axis, t * angle)
}

/// The polar decomposition `M = R·P` of a 3×3 matrix with positive
/// determinant: `R` a rotation and `P` symmetric positive definite. Returns
/// `None` for singular or mirrored input. Uses Higham's iteration
/// `R ← (R + R^-T)/2`, which converges quadratically; a rotation input is
/// detected up front and returned as is.
pub fn polar(m: Mat3) -> Option<(Mat3, Mat3)> {
    let det = m.determinant();
    if det <= 1e-12 || !det.is_finite() {
        return None;
    }
    if is_rotation(m) {
        return Some((m, Mat3::IDENTITY));
    }
    let mut r = m;
    for _ in 0..32 {
        let next = (r + r.inverse().transpose()) * 0.5;
        let diff = (next - r)
            .to_cols_array()
            .iter()
            .fold(0f32, |a, &x| a.max(x.abs()));
        r = next;
        if diff < 1e-7 {
            break;
        }
    }
    let p = r.transpose() * m;
    Some((r, p))
}

/// Whether `m` is orthonormal with determinant +1, within 1e-5.
pub fn is_rotation(m: Mat3) -> bool {
    let mtm = m.transpose() * m;
    let err = (mtm - Mat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0f32, |a, &x| a.max(x.abs()));
    err < 1e-5 && m.determinant() > 0.0
}

/// A rigid motion `x ↦ p + Rot(axis, angle)(x − p) + shift`, written as a
/// screw: a rotation about an axis through `point` plus a translation
/// `shift` along it. `pow(t)` of this motion rotates by `t·angle` and shifts
/// by `t·shift`: the screw-linear interpolation of the motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Screw {
    /// Unit rotation axis.
    pub axis: Vec3,
    /// Rotation angle in `[0, π]`.
    pub angle: f32,
    /// A point on the axis.
    pub point: Vec3,
    /// Translation along the axis, or the whole translation when `angle` is 0.
    pub shift: Vec3,
}

impl Screw {
    /// The screw of `x ↦ R x + m`, with the axis placed through `pivot`
    /// whenever `R` already explains the motion about it (the consistent-rig
    /// case: then `point == pivot` exactly and `shift == 0` up to rounding).
    pub fn from_rigid(rotation: Quat, m: Vec3, pivot: Vec3) -> Self {
        let q = if rotation.w < 0.0 {
            -rotation
        } else {
            rotation
        };
        let (axis, angle) = q.to_axis_angle();
        let r = m - (pivot - q * pivot);
        if angle < MIN_ANGLE {
            return Self {
                axis: Vec3::X,
                angle: 0.0,
                point: pivot,
                shift: r,
            };
        }
        let along = axis * r.dot(axis);
        let perp = r - along;
        // Solve (I − R) q = perp for q ⊥ axis: q = (perp + cot(φ/2) axis × perp)/2.
        let cot = 1.0 / (0.5 * angle).tan();
        let offset = 0.5 * (perp + cot * axis.cross(perp));
        Self {
            axis,
            angle,
            point: pivot + offset,
            shift: along,
        }
    }

    /// The motion taken to the power `t` (`t = 1` is the whole motion).
    pub fn pow(&self, t: f32) -> Mat4 {
        let rot = Mat4::from_axis_angle(self.axis, t * self.angle);
        Mat4::from_translation(self.point + t * self.shift)
            * rot
            * Mat4::from_translation(-self.point)
    }
}
