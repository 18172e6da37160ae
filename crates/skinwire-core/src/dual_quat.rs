//! Unit dual quaternions for dual quaternion skinning (Kavan et al. 2007),
//! beyond the paper.
//!
//! ## Policy for non-rigid skinning matrices
//! A dual quaternion holds only a rotation and a translation. A skinning
//! matrix with scale or shear is split by polar decomposition,
//! `S = [R·P | m]`, into its rigid part `(R, m)`, which is blended as a dual
//! quaternion, and its stretch `P`, which is blended linearly and applied
//! first, in bind space: `v' = DQ(Σ wᵢ qᵢ)(Σ wᵢ Pᵢ v)`. This is the two-phase
//! scheme of Kavan et al. (2008, §4); for rigid rigs `P = I` and it reduces to
//! plain DQS. Mirrored or singular matrices cannot be split and are an error.

use glam::{Quat, Vec3, Vec4};

/// A dual quaternion `real + ε·dual`, stored as two `[x, y, z, w]` quaternions.
/// `#[repr(C)]` with 8 consecutive floats, so a SIMD kernel loads it whole.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C, align(32))]
pub struct DualQuat {
    /// The rotation part.
    pub real: Vec4,
    /// Half the translation times the rotation.
    pub dual: Vec4,
}

impl DualQuat {
    /// The rigid motion "rotate by `r`, then translate by `t`".
    pub fn from_rotation_translation(r: Quat, t: Vec3) -> Self {
        let d = Quat::from_xyzw(t.x, t.y, t.z, 0.0) * r * 0.5;
        Self {
            real: Vec4::from(r),
            dual: Vec4::from(d),
        }
    }

    /// `self + w·other`.
    #[inline]
    pub fn add_scaled(self, other: &DualQuat, w: f32) -> Self {
        Self {
            real: self.real + other.real * w,
            dual: self.dual + other.dual * w,
        }
    }

    /// Blends `(dq, w)` pairs: signs are flipped against the first one where
    /// the real parts are antipodal (so the blend takes the short way), then
    /// the sum is normalised. Returns `None` when the blend has no direction.
    pub fn blend<'a>(items: impl IntoIterator<Item = (&'a DualQuat, f32)>) -> Option<Self> {
        let mut it = items.into_iter();
        let (first, w0) = it.next()?;
        let mut acc = DualQuat {
            real: first.real * w0,
            dual: first.dual * w0,
        };
        for (dq, w) in it {
            let w = if first.real.dot(dq.real) < 0.0 { -w } else { w };
            acc = acc.add_scaled(dq, w);
        }
        acc.normalized()
    }

    /// Divides both parts by the norm of the real part.
    pub fn normalized(self) -> Option<Self> {
        let n = self.real.length();
        if n < 1e-12 || !n.is_finite() {
            return None;
        }
        Some(Self {
            real: self.real / n,
            dual: self.dual / n,
        })
    }

    /// The rotation part as a quaternion (assumes a unit dual quaternion).
    pub fn rotation(&self) -> Quat {
        Quat::from_vec4(self.real)
    }

    /// The translation `2·dual·conj(real)` (assumes a unit dual quaternion).
    pub fn translation(&self) -> Vec3 {
        let r = Quat::from_vec4(self.real);
        let d = Quat::from_vec4(self.dual);
        let t = d * r.conjugate() * 2.0;
        Vec3::new(t.x, t.y, t.z)
    }

    /// Applies the (unit) motion to a point.
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.rotation() * p + self.translation()
    }
}
