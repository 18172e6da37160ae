//! The node hierarchy: one parent per node, no cycles, a bounded depth;
//! which nodes the scene reaches, and their rest world matrices.

use glam::Mat4;

use super::error::ImportError;
use super::limits::ImportLimits;

/// The node forest, checked: one parent each, no cycles, bounded depth.
pub(super) struct Graph {
    /// The parent of every node.
    pub(super) parent: Vec<Option<usize>>,
    /// The scene's root nodes, in the scene's order.
    pub(super) roots: Vec<usize>,
    /// Whether each node is reached from the scene.
    pub(super) in_scene: Vec<bool>,
    /// Rest world matrix of every node in the scene.
    pub(super) world: Vec<Mat4>,
}

impl Graph {
    /// The forest of `doc`'s nodes, checked, and the rest world
    /// matrices of the default scene (else scene 0, else every root).
    pub(super) fn build(doc: &gltf::Document, limits: &ImportLimits) -> Result<Self, ImportError> {
        let n = doc.nodes().len();
        let mut parent: Vec<Option<usize>> = vec![None; n];
        for node in doc.nodes() {
            for child in node.children() {
                let c = child.index();
                if c == node.index() {
                    return Err(ImportError::Hierarchy(format!(
                        "node {c} is its own child (a cycle)"
                    )));
                }
                if let Some(p) = parent[c] {
                    return Err(ImportError::Hierarchy(format!(
                        "node {c} has two parents, nodes {p} and {}",
                        node.index()
                    )));
                }
                parent[c] = Some(node.index());
            }
        }
        // With one parent each, a cycle is a walk up that never ends.
        for start in 0..n {
            let mut at = start;
            let mut steps = 0;
            while let Some(p) = parent[at] {
                at = p;
                steps += 1;
                if steps > n {
                    return Err(ImportError::Hierarchy(format!(
                        "node {start} lies on a cycle"
                    )));
                }
            }
        }
        let scene = doc.default_scene().or_else(|| doc.scenes().next());
        let roots: Vec<usize> = match &scene {
            Some(s) => s.nodes().map(|n| n.index()).collect(),
            None => (0..n).filter(|&i| parent[i].is_none()).collect(),
        };
        for &r in &roots {
            if let Some(p) = parent[r] {
                return Err(ImportError::Hierarchy(format!(
                    "scene root node {r} has a parent, node {p}"
                )));
            }
        }
        let mut in_scene = vec![false; n];
        let mut world = vec![Mat4::IDENTITY; n];
        let mut stack: Vec<(usize, usize)> = roots.iter().rev().map(|&r| (r, 1)).collect();
        let nodes: Vec<gltf::Node> = doc.nodes().collect();
        while let Some((i, depth)) = stack.pop() {
            if depth > limits.depth {
                return Err(ImportError::Limit {
                    limit: "depth",
                    value: depth,
                    max: limits.depth,
                });
            }
            if in_scene[i] {
                return Err(ImportError::Hierarchy(format!(
                    "node {i} is reached twice from the scene"
                )));
            }
            in_scene[i] = true;
            let local = Mat4::from_cols_array_2d(&nodes[i].transform().matrix());
            if !local.is_finite() {
                return Err(ImportError::Content(format!(
                    "node {i} has a non-finite transform"
                )));
            }
            world[i] = parent[i].map_or(Mat4::IDENTITY, |p| world[p]) * local;
            for c in nodes[i].children().collect::<Vec<_>>().into_iter().rev() {
                stack.push((c.index(), depth + 1));
            }
        }
        Ok(Self {
            parent,
            roots,
            in_scene,
            world,
        })
    }

    /// Whether a proper ancestor of `node` is in `set`.
    pub(super) fn has_ancestor_in(&self, node: usize, set: &[bool]) -> bool {
        let mut at = self.parent[node];
        while let Some(p) = at {
            if set[p] {
                return true;
            }
            at = self.parent[p];
        }
        false
    }
}
