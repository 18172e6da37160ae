//! Where a deformed mesh is: raycasts, nearest points and per-joint boxes
//! on a frame's vertices, for every method alike (they read the frame, not
//! the method).
//!
//! A [`Bvh`] is built once per rig over its triangles at rest and refitted
//! to each frame in `O(n)` ([`Bvh::refit`]); its topology stays the rest
//! pose's, so a posed tree's boxes overlap more but bound the same
//! triangles. The queries ([`raycast`], [`nearest`]) test triangles in f64
//! and break ties by triangle index, so they give exactly what testing
//! every triangle gives ([`raycast_brute`], [`nearest_brute`], their
//! references). Inputs are parsed into types that cannot be wrong:
//! [`Ray::new`] and [`Triangles::new`] refuse what a query could not
//! answer.

mod bvh;
mod joint_bounds;
mod query;
mod shapes;

pub use bvh::{Bvh, LEAF, Node};
pub use joint_bounds::joint_bounds;
pub use query::{
    HitMode, NearestHit, RayHit, dominant_joint, nearest, nearest_brute, raycast, raycast_brute,
    surface_normal,
};
pub use shapes::{Aabb, HitError, QueryPoint, Ray, Triangles};
