//! Typed errors of the skinning core.
//!
//! Every variant names the joint, vertex or figure at fault so that the
//! edges (HTTP, CLI) can pass the message on unchanged.

use thiserror::Error;

/// Why a quaternion given for a joint was refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum QuatError {
    /// A component is NaN or infinite.
    #[error("quaternion has a non-finite component")]
    NonFinite,
    /// The norm is below [`crate::pose::MIN_QUAT_NORM`], so no direction can be recovered.
    #[error("quaternion norm {norm:e} is below 1e-6")]
    TooSmall {
        /// The norm that was found.
        norm: f32,
    },
}

/// Everything the skinning core can refuse.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SkinError {
    /// The caller stopped the computation ([`crate::cancel::Cancel`]).
    #[error(transparent)]
    Cancelled(#[from] super::cancel::Cancelled),
    /// An edge is shared by more triangles than the metrics take
    /// ([`crate::curvature::MAX_EDGE_TRIANGLES`]).
    #[error(
        "an edge (welded vertices {a} and {b}) is shared by {triangles} triangles, more than the limit of {max} (limit \"edge triangles\"); the mesh is degenerate there"
    )]
    EdgeFan {
        /// One end (welded vertex index).
        a: u32,
        /// The other end.
        b: u32,
        /// Triangles on it.
        triangles: usize,
        /// The limit.
        max: usize,
    },
    /// A skeleton was built with a joint whose parent does not come before it.
    #[error("joint {joint} (\"{name}\") has parent {parent}, which does not come before it")]
    ParentNotBefore {
        /// The offending joint.
        joint: usize,
        /// Its name.
        name: String,
        /// The parent index it gave.
        parent: usize,
    },
    /// A skeleton has more joints than the core's `u16` joint indices can address.
    #[error("skeleton has {count} joints; at most {max} are supported")]
    TooManyJoints {
        /// Joints given.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A rest transform or inverse bind matrix holds NaN or infinity.
    #[error("joint {joint} (\"{name}\") has a non-finite {what}")]
    NonFiniteJoint {
        /// The joint.
        joint: usize,
        /// Its name.
        name: String,
        /// `"inverse bind matrix"`, `"rest translation"`, ...
        what: &'static str,
    },
    /// A pose or binding names a joint that the skeleton does not have.
    #[error("unknown joint \"{name}\"")]
    UnknownJoint {
        /// The name as given.
        name: String,
    },
    /// A joint index is past the end of the skeleton.
    #[error("joint index {index} is out of range (the skeleton has {count} joints)")]
    JointIndexOutOfRange {
        /// The index as given.
        index: usize,
        /// Number of joints.
        count: usize,
    },
    /// A vertex influence refers to a joint that does not exist.
    #[error(
        "vertex {vertex}: influence joint {joint} is out of range (the skeleton has {count} joints)"
    )]
    InfluenceJointOutOfRange {
        /// The vertex.
        vertex: usize,
        /// The joint index it named.
        joint: usize,
        /// Number of joints.
        count: usize,
    },
    /// A vertex's weights are all zero (or negative), so it follows no joint.
    #[error("vertex {vertex}: weights sum to {sum}, so it follows no joint")]
    ZeroWeightSum {
        /// The vertex.
        vertex: usize,
        /// The sum that was found.
        sum: f32,
    },
    /// A weight is NaN, infinite or negative.
    #[error("vertex {vertex}: weight {weight} is not a finite, non-negative number")]
    BadWeight {
        /// The vertex.
        vertex: usize,
        /// The weight.
        weight: f32,
    },
    /// A vertex position or normal is NaN or infinite.
    #[error("vertex {vertex}: {what} is not finite")]
    NonFiniteVertex {
        /// The vertex.
        vertex: usize,
        /// `"position"` or `"normal"`.
        what: &'static str,
    },
    /// Arrays that must have one entry per vertex disagree in length.
    #[error("{what} has {got} entries, expected {expected} (one per vertex)")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The vertex count.
        expected: usize,
    },
    /// A quaternion in a pose or clip was refused.
    #[error("joint \"{joint}\": {source}")]
    BadQuaternion {
        /// The joint it was given for.
        joint: String,
        /// Why.
        source: QuatError,
    },
    /// A translation or scale in a pose is not finite.
    #[error("joint \"{joint}\": {what} has a non-finite component")]
    NonFinitePose {
        /// The joint.
        joint: String,
        /// `"translation"` or `"scale"`.
        what: &'static str,
    },
    /// A pose, cache or binding was built for a different skeleton or mesh.
    #[error("{what} was built for {got} {unit}, but the mesh has {expected}")]
    Mismatch {
        /// The object.
        what: &'static str,
        /// Its size.
        got: usize,
        /// The mesh's size.
        expected: usize,
        /// `"joints"` or `"vertices"`.
        unit: &'static str,
    },
    /// The mesh has no normals but normals were asked for.
    #[error("normals were requested but the mesh has none")]
    NoNormals,
    /// The `cor` method was asked of a mesh without centers of rotation.
    #[error("the mesh has no centers of rotation (SkinnedMesh::with_centers)")]
    NoCenters,
    /// A bones-blending configuration is inconsistent.
    #[error("bones blending, joint \"{joint}\": {reason}")]
    BonesBlending {
        /// The joint the entry is for.
        joint: String,
        /// What is wrong.
        reason: String,
    },
    /// A skinning matrix is singular or mirrored where the method needs a rotation.
    #[error(
        "joint \"{joint}\": {method} needs a skinning matrix with positive determinant, found {det:e}"
    )]
    NotARotation {
        /// The joint.
        joint: String,
        /// The method that needs it.
        method: &'static str,
        /// The determinant found.
        det: f32,
    },
    /// A clip channel is malformed.
    #[error("clip channel for joint {joint}: {reason}")]
    BadChannel {
        /// The joint index the channel drives.
        joint: usize,
        /// What is wrong.
        reason: String,
    },
    /// A morph-weight channel is malformed.
    #[error("morph-weight channel of targets from {first}: {reason}")]
    BadWeightChannel {
        /// The first target it drives.
        first: usize,
        /// What is wrong.
        reason: String,
    },
    /// A clip layer is malformed (given to [`crate::layer::blend_layers`]).
    #[error("layer {layer}: {reason}")]
    BadLayer {
        /// The layer's index.
        layer: usize,
        /// What is wrong.
        reason: String,
    },
    /// A morph target is malformed (given to [`crate::SkinnedMesh::with_morph_targets`]).
    #[error("morph target {target}: {reason}")]
    BadMorphTarget {
        /// The target's index.
        target: usize,
        /// What is wrong.
        reason: String,
    },
    /// A frame's morph weights are not one per target.
    #[error("{got} morph weights for {expected} morph targets")]
    MorphWeightCount {
        /// Weights given.
        got: usize,
        /// Targets the mesh has.
        expected: usize,
    },
    /// A morph weight is NaN, infinite, or past ±[`crate::morph::MAX_WEIGHT`].
    #[error("morph target {target}: weight {weight} is not a finite number within ±10000")]
    BadMorphWeight {
        /// The target's index.
        target: usize,
        /// The weight.
        weight: f32,
    },
}
