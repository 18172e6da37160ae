//! The skeleton: joints in a tree, parents before children (paper §2).
//!
//! Each joint carries its rest local transform `R(j)` as translation,
//! rotation and scale, and an inverse bind matrix `IBM(j)`. Skinning always
//! uses `IBM(j)`; when a source gives none, [`Skeleton::new`] derives it as
//! `A(j)^-1` with `A(j) = R(0)…R(p(j))R(j)`.

use glam::{Mat4, Quat, Vec3};

use super::error::SkinError;

/// The most joints a skeleton may have: joint indices are stored as `u16`
/// in the per-vertex binding arrays, which halves their memory traffic
/// against `u32`; 65,535 joints is far above any real rig.
pub const MAX_JOINTS: usize = u16::MAX as usize;

/// A joint's position in its skeleton. Validated against the skeleton it came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct JointIndex(u16);

impl JointIndex {
    /// The index as a `usize`, for slicing per-joint arrays.
    #[inline]
    pub fn get(self) -> usize {
        self.0 as usize
    }

    /// Wraps an index the caller has already checked against its skeleton.
    #[inline]
    pub(crate) fn from_raw(i: usize) -> Self {
        debug_assert!(i < MAX_JOINTS);
        Self(i as u16)
    }
}

/// A local transform as translation, rotation and scale (glTF's TRS).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Translation relative to the parent.
    pub translation: Vec3,
    /// Rotation, a unit quaternion.
    pub rotation: Quat,
    /// Scale, per axis.
    pub scale: Vec3,
}

impl Transform {
    /// The identity transform.
    pub const IDENTITY: Transform = Transform {
        translation: Vec3::ZERO,
        rotation: Quat::IDENTITY,
        scale: Vec3::ONE,
    };

    /// The transform as a matrix `T·R·S`.
    #[inline]
    pub fn to_mat4(&self) -> Mat4 {
        Mat4::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }

    fn is_finite(&self) -> bool {
        self.translation.is_finite() && self.rotation.is_finite() && self.scale.is_finite()
    }
}

impl Default for Transform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// One joint as given to [`Skeleton::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct JointDesc {
    /// Name, used by poses and configurations. May be empty.
    pub name: String,
    /// Parent index; it must be smaller than this joint's own index.
    pub parent: Option<usize>,
    /// The rest local transform `R(j)`.
    pub rest: Transform,
    /// The inverse bind matrix; `None` derives `A(j)^-1` from the rest pose.
    pub inverse_bind: Option<Mat4>,
}

/// A validated skeleton: joints in parent-before-child order with finite
/// transforms and an inverse bind matrix each.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    names: Vec<String>,
    parents: Vec<Option<JointIndex>>,
    rest: Vec<Transform>,
    inverse_bind: Vec<Mat4>,
    bind_position: Vec<Vec3>,
    depth: Vec<u16>,
    children: Vec<Vec<JointIndex>>,
}

impl Skeleton {
    /// Validates joints and derives what skinning needs (depths, children, bind positions).
    pub fn new(joints: Vec<JointDesc>) -> Result<Self, SkinError> {
        if joints.len() > MAX_JOINTS {
            return Err(SkinError::TooManyJoints {
                count: joints.len(),
                max: MAX_JOINTS,
            });
        }
        let n = joints.len();
        let mut names = Vec::with_capacity(n);
        let mut parents = Vec::with_capacity(n);
        let mut rest = Vec::with_capacity(n);
        let mut inverse_bind = Vec::with_capacity(n);
        let mut bind_world: Vec<Mat4> = Vec::with_capacity(n);
        let mut depth = Vec::with_capacity(n);
        let mut children = vec![Vec::new(); n];
        for (i, joint) in joints.into_iter().enumerate() {
            if let Some(p) = joint.parent
                && p >= i
            {
                return Err(SkinError::ParentNotBefore {
                    joint: i,
                    name: joint.name,
                    parent: p,
                });
            }
            let non_finite = |what| SkinError::NonFiniteJoint {
                joint: i,
                name: joint.name.clone(),
                what,
            };
            if !joint.rest.is_finite() {
                return Err(non_finite("rest transform"));
            }
            let local = joint.rest.to_mat4();
            let world = match joint.parent {
                Some(p) => bind_world[p] * local,
                None => local,
            };
            let ibm = match joint.inverse_bind {
                Some(m) => m,
                None => world.inverse(),
            };
            if !ibm.is_finite() {
                return Err(non_finite("inverse bind matrix"));
            }
            let parent = joint.parent.map(|p| JointIndex(p as u16));
            if let Some(p) = parent {
                children[p.get()].push(JointIndex(i as u16));
            }
            depth.push(joint.parent.map_or(0, |p: usize| depth[p] + 1));
            bind_world.push(world);
            names.push(joint.name);
            parents.push(parent);
            rest.push(Transform {
                rotation: joint.rest.rotation.normalize(),
                ..joint.rest
            });
            inverse_bind.push(ibm);
        }
        let bind_position = inverse_bind
            .iter()
            .map(|m| m.inverse().w_axis.truncate())
            .collect();
        Ok(Self {
            names,
            parents,
            rest,
            inverse_bind,
            bind_position,
            depth,
            children,
        })
    }

    /// Number of joints.
    #[inline]
    pub fn len(&self) -> usize {
        self.parents.len()
    }

    /// Whether the skeleton has no joints.
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }

    /// Checks a raw index against this skeleton.
    pub fn index(&self, index: usize) -> Result<JointIndex, SkinError> {
        if index < self.len() {
            Ok(JointIndex(index as u16))
        } else {
            Err(SkinError::JointIndexOutOfRange {
                index,
                count: self.len(),
            })
        }
    }

    /// Finds a joint by exact name.
    pub fn find(&self, name: &str) -> Result<JointIndex, SkinError> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| JointIndex(i as u16))
            .ok_or_else(|| SkinError::UnknownJoint {
                name: name.to_owned(),
            })
    }

    /// Resolves a reference given by name, or by index written as a decimal
    /// string (for JSON maps, whose keys are always strings). A name wins
    /// over the same text read as an index.
    pub fn resolve(&self, key: &str) -> Result<JointIndex, SkinError> {
        match self.find(key) {
            Ok(j) => Ok(j),
            Err(e) => match key.parse::<usize>() {
                Ok(i) => self.index(i),
                Err(_) => Err(e),
            },
        }
    }

    /// All joint indices, in order (parents first).
    pub fn joints(&self) -> impl ExactSizeIterator<Item = JointIndex> + '_ {
        (0..self.len()).map(|i| JointIndex(i as u16))
    }

    /// The joint's name (may be empty).
    pub fn name(&self, j: JointIndex) -> &str {
        &self.names[j.get()]
    }

    /// A printable label: the name, or `#index` when it has none.
    pub fn label(&self, j: JointIndex) -> String {
        let name = self.name(j);
        if name.is_empty() {
            format!("#{}", j.get())
        } else {
            name.to_owned()
        }
    }

    /// The parent, `None` for a root.
    #[inline]
    pub fn parent(&self, j: JointIndex) -> Option<JointIndex> {
        self.parents[j.get()]
    }

    /// The children, in index order.
    pub fn children(&self, j: JointIndex) -> &[JointIndex] {
        &self.children[j.get()]
    }

    /// Distance from the root (a root has depth 0).
    pub fn depth(&self, j: JointIndex) -> usize {
        self.depth[j.get()] as usize
    }

    /// The rest local transform `R(j)`.
    #[inline]
    pub fn rest(&self, j: JointIndex) -> &Transform {
        &self.rest[j.get()]
    }

    /// The inverse bind matrix `IBM(j)`.
    #[inline]
    pub fn inverse_bind(&self, j: JointIndex) -> &Mat4 {
        &self.inverse_bind[j.get()]
    }

    /// The bind position of the joint: the translation of `IBM(j)^-1`, the
    /// pivot of bones blending.
    #[inline]
    pub fn bind_position(&self, j: JointIndex) -> Vec3 {
        self.bind_position[j.get()]
    }

    /// Parent indices as raw `Option<usize>`, for forward kinematics loops.
    pub(crate) fn parent_slice(&self) -> &[Option<JointIndex>] {
        &self.parents
    }

    /// Rest transforms, indexed by joint.
    pub(crate) fn rest_slice(&self) -> &[Transform] {
        &self.rest
    }

    /// Inverse bind matrices, indexed by joint.
    pub(crate) fn inverse_bind_slice(&self) -> &[Mat4] {
        &self.inverse_bind
    }
}
