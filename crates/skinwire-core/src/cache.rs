//! The per-frame workspace: everything one frame needs per joint.
//!
//! A [`JointCache`] is sized for one skeleton and refilled every frame, so
//! that deforming allocates nothing after the first frame. It holds forward
//! kinematics `F(j)`, skinning matrices `S(j) = F(j)·IBM(j)`, their normal
//! matrices, dual quaternions for DQS, and for bones blending the axis and
//! angle of `S(p)^-1 S(j)` per joint: the paper's §4 cache, which leaves only
//! `t·φ` and the axis-angle-to-rotation step to each vertex.

use glam::{Mat3, Mat3A, Mat4, Quat, Vec3, Vec3A};

use super::bones_blending::BonesBlendingBinding;
use super::dual_quat::DualQuat;
use super::error::SkinError;
use super::pose::Pose;
use super::rotation::{Screw, polar};
use super::skeleton::Skeleton;

/// The normal matrix of a linear map: its cofactor matrix, which is
/// `det(M)·M^-T`, times the sign of `det(M)`. It is the inverse transpose up
/// to a positive factor (normals are renormalised anyway) and stays finite for
/// singular `M`, where the inverse does not exist.
#[inline]
pub fn normal_matrix(m: Mat3A) -> Mat3A {
    let (c0, c1, c2) = (m.x_axis, m.y_axis, m.z_axis);
    let x = c1.cross(c2);
    let det = c0.dot(x);
    let s = if det < 0.0 { -1.0 } else { 1.0 };
    Mat3A::from_cols(x * s, c2.cross(c0) * s, c0.cross(c1) * s)
}

/// Per-frame constants of one bones-blending joint `j` with parent `p`.
///
/// For a vertex `x` with parameter `t`, the kernel computes
/// `S(p)·(point + t·shift + Rot(axis, t·angle)(K_t(x) − point))`, where
/// `K_t` is the identity for a rigid `S(p)^-1 S(j)`, and otherwise the
/// stretch `x ↦ pivot + (I + t(P − I))(x − pivot)` from the polar
/// decomposition. The kernel form folds `S(p)` into `base` and `shift_out`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlendJoint {
    /// The screw of the rigid part of `S(p)^-1 S(j)`.
    pub screw: Screw,
    /// `S(p)`, or the identity at a root.
    pub parent_skin: Mat4,
    /// Normal matrix of `S(p)`.
    pub parent_normal: Mat3A,
    /// `S(p)·point`.
    pub base: Vec3,
    /// The linear part of `S(p)` applied to `shift`.
    pub shift_out: Vec3,
    /// The stretch `P` when `S(p)^-1 S(j)` is not rigid.
    pub stretch: Option<Mat3>,
    /// Bind position of `j`, the centre of the stretch.
    pub pivot: Vec3,
}

/// A skinning matrix on its own 64-byte cache line, so that the kernels'
/// whole-matrix loads never straddle two lines.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct LineMat4(pub Mat4);

/// Skeletons up to this many joints keep a table of which joints' rotations
/// are antipodal (`JointCache::hemispheres`, 64 KiB at this size).
pub const SIGN_TABLE_JOINTS: usize = 128;

/// Per-rig, per-frame workspace. Create once per skeleton, reuse every frame.
#[derive(Debug, Clone)]
pub struct JointCache {
    pub(crate) world: Vec<Mat4>,
    pub(crate) skin: Vec<LineMat4>,
    pub(crate) normal: Vec<Mat3A>,
    pub(crate) dq: Vec<DualQuat>,
    pub(crate) stretch: Vec<Mat3>,
    pub(crate) any_stretch: bool,
    /// No vertex of the current mesh pairs two antipodal dual quaternions
    /// this frame, so the DQS sign test would flip nothing and is skipped.
    pub(crate) dq_sign_free: bool,
    /// On frames that are not sign-free, for skeletons of at most
    /// [`SIGN_TABLE_JOINTS`] joints: `hemispheres[a · n + b]` is `-0.0` where
    /// joints `a` and `b`'s rotations are antipodal, `0.0` where not, for
    /// every pair the mesh blends in either order (`Influences::pairs`;
    /// other entries are stale and never read; on sign-free frames none
    /// is). Empty above that size. The per-vertex kernels fold
    /// it into the weight with one XOR instead of a dot product per
    /// influence.
    pub(crate) hemispheres: Vec<f32>,
    pub(crate) blend: Vec<BlendJoint>,
    /// The morph pass's arrays (`morph`), sized on the first morphed frame.
    pub(crate) morph: crate::morph::MorphScratch,
}

impl JointCache {
    /// A workspace sized for `skeleton`.
    pub fn new(skeleton: &Skeleton) -> Self {
        let n = skeleton.len();
        Self {
            world: vec![Mat4::IDENTITY; n],
            skin: vec![LineMat4(Mat4::IDENTITY); n],
            normal: vec![Mat3A::IDENTITY; n],
            dq: vec![DualQuat::default(); n],
            stretch: vec![Mat3::IDENTITY; n],
            // Sized with the cache, not on the first frame that needs it:
            // that frame can come at any time, and a frame allocates nothing.
            hemispheres: if n <= SIGN_TABLE_JOINTS {
                vec![0.0; n * n]
            } else {
                Vec::new()
            },
            any_stretch: false,
            dq_sign_free: false,
            blend: Vec::new(),
            morph: Default::default(),
        }
    }

    /// Number of joints it is sized for.
    pub fn joint_count(&self) -> usize {
        self.skin.len()
    }

    /// The world transforms `F(j)` of the last frame.
    pub fn world(&self) -> &[Mat4] {
        &self.world
    }

    /// The skinning matrix `S(j)` of joint `j` in the last frame.
    pub fn skinning_matrix(&self, j: usize) -> Mat4 {
        self.skin[j].0
    }

    /// Whether the last DQS or `cor` frame needed no hemisphere test (no
    /// pair of joints the mesh blends is antipodal): only such frames take
    /// the grouped `cor` kernel, and the grouped DQS one if no joint
    /// stretches.
    pub fn sign_free(&self) -> bool {
        self.dq_sign_free
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        let n = self.skin.len();
        n * (2 * 64 + 48 + 32 + 36)
            + self.hemispheres.capacity() * 4
            + self.blend.capacity() * std::mem::size_of::<BlendJoint>()
            + self.morph.heap_bytes()
    }

    /// Forward kinematics in one pass in joint order: `F(j) = F(p(j))·L(j)`,
    /// then `S(j) = F(j)·IBM(j)`.
    pub fn pose(&mut self, skeleton: &Skeleton, pose: &Pose) -> Result<(), SkinError> {
        let n = skeleton.len();
        if pose.len() != n {
            return Err(SkinError::Mismatch {
                what: "pose",
                got: pose.len(),
                expected: n,
                unit: "joints",
            });
        }
        if self.skin.len() != n {
            return Err(SkinError::Mismatch {
                what: "joint cache",
                got: self.skin.len(),
                expected: n,
                unit: "joints",
            });
        }
        let parents = skeleton.parent_slice();
        let rest = skeleton.rest_slice();
        let ibm = skeleton.inverse_bind_slice();
        let overrides = pose.as_slice();
        for j in 0..n {
            let local = overrides[j].apply(&rest[j]).to_mat4();
            let world = match parents[j] {
                Some(p) => self.world[p.get()] * local,
                None => local,
            };
            self.world[j] = world;
            self.skin[j] = LineMat4(world * ibm[j]);
        }
        Ok(())
    }

    /// Normal matrices of every `S(j)`, for rigid skinning with normals.
    pub(crate) fn prepare_normals(&mut self) {
        for (n, s) in self.normal.iter_mut().zip(&self.skin) {
            *n = normal_matrix(Mat3A::from_mat4(s.0));
        }
    }

    /// Dual quaternions of the rigid parts of every `S(j)`, and their
    /// stretches (see [`super::dual_quat`] for the policy).
    ///
    /// Each joint's dual quaternion is then put in its parent's hemisphere
    /// (negating a dual quaternion does not change the motion it stands for,
    /// nor any blend: the first influence's sign sets the others'). Neighbours
    /// in the tree are what share vertices, so usually no `pair` of the mesh
    /// is then antipodal, and `dq_sign_free` lets the kernel skip the
    /// per-influence sign test, with identical results.
    pub(crate) fn prepare_dqs(
        &mut self,
        skeleton: &Skeleton,
        pairs: &[(u16, u16)],
        method: &'static str,
    ) -> Result<(), SkinError> {
        self.any_stretch = false;
        for j in 0..self.skin.len() {
            let s = self.skin[j].0;
            let m3 = Mat3::from_mat4(s);
            let Some((r, p)) = polar(m3) else {
                return Err(SkinError::NotARotation {
                    joint: skeleton.label(skeleton.index(j)?),
                    method,
                    det: m3.determinant(),
                });
            };
            let q = Quat::from_mat3(&r).normalize();
            self.dq[j] = DualQuat::from_rotation_translation(q, s.w_axis.truncate());
            if p != Mat3::IDENTITY {
                self.any_stretch = true;
            }
            self.stretch[j] = p;
            if let Some(parent) = skeleton.parent_slice()[j]
                && self.dq[j].real.dot(self.dq[parent.get()].real) < 0.0
            {
                let dq = &mut self.dq[j];
                dq.real = -dq.real;
                dq.dual = -dq.dual;
            }
        }
        let antipodal =
            |dq: &[DualQuat], a: u16, b: u16| dq[a as usize].real.dot(dq[b as usize].real) < 0.0;
        // `>= 0` rather than "not antipodal", so that a NaN is not sign-free.
        self.dq_sign_free = pairs
            .iter()
            .all(|&(a, b)| self.dq[a as usize].real.dot(self.dq[b as usize].real) >= 0.0);
        let n = self.dq.len();
        if !self.dq_sign_free && self.hemispheres.len() == n * n {
            // Both orders of a pair, so that a row whose first joint
            // differs from the mesh's (the morph pass's gathered rows)
            // reads this frame's sign too.
            for &(a, b) in pairs {
                let sign = if antipodal(&self.dq, a, b) { -0.0 } else { 0.0 };
                let (a, b) = (a as usize, b as usize);
                self.hemispheres[a * n + b] = sign;
                self.hemispheres[b * n + a] = sign;
            }
        }
        Ok(())
    }

    /// The per-joint axis, angle and constants of a bones-blending binding.
    pub(crate) fn prepare_blend(
        &mut self,
        skeleton: &Skeleton,
        binding: &BonesBlendingBinding,
    ) -> Result<(), SkinError> {
        self.blend.clear();
        for g in binding.groups() {
            let sj = self.skin[g.joint.get()].0;
            let sp = g.parent.map_or(Mat4::IDENTITY, |p| self.skin[p.get()].0);
            let pivot = skeleton.bind_position(g.joint);
            let label = || skeleton.label(g.joint);
            let sp3 = Mat3::from_mat4(sp);
            if sp3.determinant().abs() <= 1e-12 || !sp3.determinant().is_finite() {
                return Err(SkinError::NotARotation {
                    joint: label(),
                    method: "bones blending (parent matrix)",
                    det: sp3.determinant(),
                });
            }
            let m = sp.inverse() * sj;
            let m3 = Mat3::from_mat4(m);
            let Some((r, p)) = polar(m3) else {
                return Err(SkinError::NotARotation {
                    joint: label(),
                    method: "bones blending",
                    det: m3.determinant(),
                });
            };
            let mut translation = m.w_axis.truncate();
            let stretch = if p == Mat3::IDENTITY {
                None
            } else {
                // M = M_r ∘ K with K x = pivot + P(x − pivot), so the rigid
                // part carries M's translation plus R(P·pivot − pivot).
                translation += r * (p * pivot - pivot);
                Some(p)
            };
            let q = Quat::from_mat3(&r).normalize();
            let screw = Screw::from_rigid(q, translation, pivot);
            self.blend.push(BlendJoint {
                screw,
                parent_skin: sp,
                parent_normal: normal_matrix(Mat3A::from_mat4(sp)),
                base: sp.transform_point3(screw.point),
                shift_out: sp.transform_vector3(screw.shift),
                stretch,
                pivot,
            });
        }
        Ok(())
    }
}

/// Rotates `v` about unit `axis` by the angle whose half-angle sine and
/// cosine are `s` and `c`: `v + 2sc (a×v) + 2s² (a(a·v) − v)` (Rodrigues,
/// written with half angles so one sin/cos pair on `[0, π/2]` serves).
#[inline]
pub(crate) fn rotate_half(axis: Vec3A, s: f32, c: f32, v: Vec3A) -> Vec3A {
    let axv = axis.cross(v);
    let aav = axis * axis.dot(v) - v;
    v + axv * (2.0 * s * c) + aav * (2.0 * s * s)
}
