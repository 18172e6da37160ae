//! What one frame needs, reused frame after frame.

use crate::skin::layer::LayerScratch;
use crate::skin::{Frame, JointCache, Pose, Skeleton};

/// Everything one frame needs, reused frame after frame (a service pools
/// them per rig; the CLI makes one).
#[derive(Debug)]
pub struct Workspace {
    /// Forward kinematics and per-joint method data.
    pub cache: JointCache,
    /// The pose being deformed.
    pub pose: Pose,
    /// The deformed vertices.
    pub frame: Frame,
    /// Clip layers' sampled poses and sums.
    pub layers: LayerScratch,
}

impl Workspace {
    /// A workspace for a skeleton and a vertex count.
    pub fn new(skeleton: &Skeleton, vertices: usize) -> Self {
        Self {
            cache: JointCache::new(skeleton),
            pose: Pose::for_skeleton(skeleton),
            // With room for normals, so a frame that asks for them does not
            // grow it later.
            frame: Frame::new(vertices, true),
            layers: LayerScratch::default(),
        }
    }
}
