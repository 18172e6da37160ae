//! Skins and the skeleton: the joints of the skins that scene meshes use
//! and their inverse bind matrices (step 1), how each mesh node is bound
//! (step 2), the skeleton of those joints and their ancestors (step 3),
//! and the root joint a skin's weightless vertices follow.

use std::collections::HashMap;

use glam::{Mat4, Quat, Vec3};
use gltf::accessor::{DataType, Dimensions};

use super::accessors::expect_type;
use super::builder::Builder;
use super::error::ImportError;
use super::hierarchy::Graph;
use crate::skin::Skeleton;
use crate::skin::skeleton::{JointDesc, Transform};

/// What step 1 finds: which nodes are skin joints, and their inverse bind
/// matrices.
pub(super) struct SkinJoints {
    /// Whether each node is a joint of a used skin.
    pub(super) is_joint: Vec<bool>,
    /// The inverse bind matrix of each joint node.
    pub(super) ibm: HashMap<usize, Mat4>,
}

/// What step 3 makes: the skeleton, the node index of each joint, and the
/// joint of each node (if it is one).
pub(super) struct Bones {
    /// The skeleton.
    pub(super) skeleton: Skeleton,
    /// The glTF node of each joint.
    pub(super) order: Vec<usize>,
    /// The joint of each node, if it is one.
    pub(super) joint_of: Vec<Option<usize>>,
}

/// How a mesh node is bound.
pub(super) enum MeshNode {
    /// By skin `0`.
    Skinned(usize),
    /// Rigidly, to the joint it is (or hangs under).
    Rigid,
}

impl Builder<'_> {
    /// Step 1: the joints of the skins that scene meshes use, and their
    /// inverse bind matrices (one per joint node, the same in every skin).
    pub(super) fn skin_joints(&self, nodes: &[gltf::Node]) -> Result<SkinJoints, ImportError> {
        let (doc, graph, n) = (self.doc, self.graph, nodes.len());
        let mut is_joint = vec![false; n];
        let mut ibm: HashMap<usize, Mat4> = HashMap::new();
        let used_skins: Vec<usize> = {
            let mut v: Vec<usize> = nodes
                .iter()
                .filter(|nd| graph.in_scene[nd.index()] && nd.mesh().is_some())
                .filter_map(|nd| nd.skin().map(|s| s.index()))
                .collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        let skins: Vec<gltf::Skin> = doc.skins().collect();
        for &s in &used_skins {
            let skin = &skins[s];
            let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
            if joints.is_empty() {
                return Err(ImportError::Content(format!("skin {s} has no joints")));
            }
            if let Some((k, j)) = joints
                .iter()
                .enumerate()
                .find(|(_, j)| !graph.in_scene[**j])
            {
                return Err(ImportError::Content(format!(
                    "skin {s}: joint {k} (node {j}) is not in the scene"
                )));
            }
            let mats: Vec<Mat4> = match skin.inverse_bind_matrices() {
                Some(acc) => {
                    expect_type(
                        &acc,
                        "inverse bind matrices",
                        Dimensions::Mat4,
                        &[DataType::F32],
                        false,
                    )?;
                    if acc.count() < joints.len() {
                        return Err(ImportError::Content(format!(
                            "skin {s} has {} joints but only {} inverse bind matrices",
                            joints.len(),
                            acc.count()
                        )));
                    }
                    let reader = skin.reader(self.data());
                    match reader.read_inverse_bind_matrices() {
                        Some(it) => it.map(|m| Mat4::from_cols_array_2d(&m)).collect(),
                        None => vec![Mat4::IDENTITY; joints.len()],
                    }
                }
                None => vec![Mat4::IDENTITY; joints.len()],
            };
            for (k, &j) in joints.iter().enumerate() {
                is_joint[j] = true;
                if let Some(prev) = ibm.insert(j, mats[k])
                    && prev != mats[k]
                {
                    return Err(ImportError::Content(format!(
                        "node {j} is a joint of several skins with different inverse bind matrices; not supported"
                    )));
                }
            }
        }

        Ok(SkinJoints { is_joint, ibm })
    }

    /// Step 2: the mesh nodes, in ascending node index: skinned, rigid
    /// (under a joint), or left out with a warning.
    pub(super) fn mesh_nodes(
        &mut self,
        nodes: &[gltf::Node],
        is_joint: &[bool],
    ) -> Result<Vec<(usize, MeshNode)>, ImportError> {
        let graph = self.graph;
        let mut mesh_nodes: Vec<(usize, MeshNode)> = Vec::new();
        for nd in nodes {
            let i = nd.index();
            if !graph.in_scene[i] || nd.mesh().is_none() {
                continue;
            }
            match nd.skin() {
                Some(s) => mesh_nodes.push((i, MeshNode::Skinned(s.index()))),
                None if graph.has_ancestor_in(i, is_joint) || is_joint[i] => mesh_nodes.push((i, MeshNode::Rigid)),
                // A mesh with morph targets and nothing above to move it
                // still morphs: its node becomes a joint of its own (a
                // pose may move it), and the mesh is rigid to it.
                None if nd.mesh().is_some_and(|m| m.primitives().any(|p| p.morph_targets().len() > 0)) => {
                    mesh_nodes.push((i, MeshNode::Rigid))
                }
                None => self.warnings.push(format!(
                    "mesh node {i} has no skin and no joint above it, so nothing moves it; it is left out"
                )),
            }
        }
        if mesh_nodes.is_empty() {
            return Err(ImportError::Content(
                "the scene has no skinned mesh (no node with both a mesh and a skin, nor a mesh under a joint or with morph targets)".into(),
            ));
        }

        Ok(mesh_nodes)
    }

    /// Step 3: the skeleton: skin joints, rigid mesh nodes and all their
    /// ancestors, depth-first from the scene roots (parents first).
    pub(super) fn skeleton(
        &self,
        nodes: &[gltf::Node],
        joints: &SkinJoints,
        mesh_nodes: &[(usize, MeshNode)],
    ) -> Result<Bones, ImportError> {
        let (graph, n) = (self.graph, nodes.len());
        let mut needed = joints.is_joint.clone();
        for (i, k) in mesh_nodes {
            if matches!(k, MeshNode::Rigid) {
                needed[*i] = true;
            }
        }
        for i in 0..n {
            if needed[i] {
                let mut at = graph.parent[i];
                while let Some(p) = at {
                    needed[p] = true;
                    at = graph.parent[p];
                }
            }
        }
        let mut order: Vec<usize> = Vec::new();
        let mut stack: Vec<usize> = graph.roots.iter().rev().copied().collect();
        while let Some(i) = stack.pop() {
            if !needed[i] {
                continue;
            }
            order.push(i);
            for c in nodes[i].children().collect::<Vec<_>>().into_iter().rev() {
                stack.push(c.index());
            }
        }
        if order.len() > self.limits.joints {
            return Err(ImportError::Limit {
                limit: "joints",
                value: order.len(),
                max: self.limits.joints,
            });
        }
        let mut joint_of: Vec<Option<usize>> = vec![None; n];
        for (k, &i) in order.iter().enumerate() {
            joint_of[i] = Some(k);
        }
        let descs = order
            .iter()
            .map(|&i| {
                let (t, r, s) = nodes[i].transform().decomposed();
                JointDesc {
                    name: nodes[i]
                        .name()
                        .map_or_else(|| format!("node_{i}"), str::to_owned),
                    parent: graph.parent[i].and_then(|p| joint_of[p]),
                    rest: Transform {
                        translation: Vec3::from_array(t),
                        rotation: Quat::from_array(r),
                        scale: Vec3::from_array(s),
                    },
                    inverse_bind: joints.ibm.get(&i).copied(),
                }
            })
            .collect();
        let skeleton = Skeleton::new(descs)?;

        Ok(Bones {
            skeleton,
            order,
            joint_of,
        })
    }
}

/// The skeleton joint a vertex with all-zero weights follows: the skin's
/// `skeleton` node if it is a joint, else the first skin joint whose parent
/// is not a joint of the skin.
pub(super) fn skin_root(
    skin: &gltf::Skin,
    graph: &Graph,
    map: &[usize],
    joint_of: &[Option<usize>],
) -> usize {
    if let Some(s) = skin.skeleton()
        && let Some(j) = joint_of[s.index()]
    {
        return j;
    }
    let members: Vec<usize> = skin.joints().map(|j| j.index()).collect();
    skin.joints()
        .enumerate()
        .find(|(_, j)| graph.parent[j.index()].is_none_or(|p| !members.contains(&p)))
        .map_or(map[0], |(k, _)| map[k])
}
