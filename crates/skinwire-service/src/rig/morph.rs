//! A rig's morph targets as the API names them. The deltas are the core's
//! ([`crate::skin::MorphTargets`], on the rig's mesh); here is what a
//! client sees: each morphable mesh instance (a node whose mesh has
//! targets), the keys that name it, its target names and default weights,
//! and the rules by which a key selects it.

use serde::{Deserialize, Serialize};

/// One node's instance of a mesh with morph targets: its targets are
/// `first..first + count` of the rig's.
#[derive(Debug, Clone, PartialEq)]
pub struct MorphSet {
    /// The glTF node.
    pub node: usize,
    /// The glTF mesh.
    pub mesh: usize,
    /// The node's name, if it has one.
    pub node_name: Option<String>,
    /// The mesh's name, if it has one.
    pub mesh_name: Option<String>,
    /// Names from `mesh.extras.targetNames`, one per target, or none.
    pub target_names: Vec<String>,
    /// Its first target among the rig's.
    pub first: usize,
    /// Its number of targets.
    pub count: usize,
}

impl MorphSet {
    /// The keys a request may name it by: the mesh's name, the node's
    /// name, the mesh index in decimal.
    pub fn keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = [&self.mesh_name, &self.node_name]
            .into_iter()
            .flatten()
            .cloned()
            .collect();
        keys.push(self.mesh.to_string());
        keys.dedup();
        keys
    }

    /// The target a name (or a decimal index) gives, within this set.
    pub fn target(&self, name: &str) -> Option<usize> {
        match self.target_names.iter().position(|n| n == name) {
            Some(t) => Some(t),
            None => name.parse::<usize>().ok().filter(|&t| t < self.count),
        }
    }
}

/// Every morphable mesh instance of a rig, and every target's default
/// weight (the node's `weights`, else the mesh's, else zero, as glTF says).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MorphSets {
    /// In rig vertex order.
    pub sets: Vec<MorphSet>,
    /// One per target of the rig.
    pub defaults: Vec<f32>,
}

/// Why a morph key selects nothing, or too much.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MorphKeyError {
    /// No mesh has this key.
    #[error("no morphable mesh is named \"{0}\" (the rig summary's morph list has the keys)")]
    Unknown(String),
    /// The key names more than one mesh.
    #[error("morph key \"{key}\" names {count} meshes (indices {meshes}); use a mesh index")]
    Ambiguous {
        /// The key.
        key: String,
        /// How many meshes it names.
        count: usize,
        /// Their indices, comma-separated.
        meshes: String,
    },
}

impl MorphSets {
    /// Targets in all.
    pub fn target_count(&self) -> usize {
        self.defaults.len()
    }

    /// The sets a key selects: those of the one mesh it names. A node's
    /// name selects that node's instance; the mesh's name or index, every
    /// instance of the mesh.
    pub fn select(&self, key: &str) -> Result<Vec<&MorphSet>, MorphKeyError> {
        let by_node: Vec<&MorphSet> = self
            .sets
            .iter()
            .filter(|s| s.node_name.as_deref() == Some(key))
            .collect();
        let by_mesh: Vec<&MorphSet> = self
            .sets
            .iter()
            .filter(|s| s.mesh_name.as_deref() == Some(key) || s.mesh.to_string() == key)
            .collect();
        let mut meshes: Vec<usize> = by_node.iter().chain(&by_mesh).map(|s| s.mesh).collect();
        meshes.sort_unstable();
        meshes.dedup();
        match meshes.len() {
            0 => Err(MorphKeyError::Unknown(key.to_owned())),
            1 if by_node.is_empty() => Ok(by_mesh),
            1 => Ok(by_node),
            count => Err(MorphKeyError::Ambiguous {
                key: key.to_owned(),
                count,
                meshes: meshes
                    .iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }

    /// What the rig summary lists.
    pub fn summary(&self) -> Vec<MorphSummary> {
        self.sets
            .iter()
            .map(|s| MorphSummary {
                mesh: s.mesh,
                node: s.node,
                keys: s.keys(),
                targets: s.target_names.clone(),
                target_count: s.count,
                weights: self.defaults[s.first..s.first + s.count].to_vec(),
            })
            .collect()
    }
}

/// A morphable mesh instance in the rig summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MorphSummary {
    /// The glTF mesh index.
    pub mesh: usize,
    /// The glTF node that instances it.
    pub node: usize,
    /// The keys a pose's `morph` may name it by.
    pub keys: Vec<String>,
    /// Target names (`mesh.extras.targetNames`), empty if the file has none.
    pub targets: Vec<String>,
    /// How many targets it has.
    pub target_count: usize,
    /// The default weights (node, else mesh, else zero).
    pub weights: Vec<f32>,
}
