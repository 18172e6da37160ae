//! Morph targets (step 4, beside the vertices): every target of every
//! primitive of a mesh with targets, POSITION and NORMAL deltas (sparse
//! accessors included; TANGENT is not read: the rig carries no tangents),
//! in rig vertex order and bind space, within the `morph_deltas` limit;
//! names from `mesh.extras.targetNames`; default weights from the node,
//! else the mesh, else zero.

use glam::{Mat3, Vec3};
use gltf::accessor::{DataType, Dimensions};

use super::accessors::expect_type;
use super::builder::Builder;
use super::error::ImportError;
use crate::rig::morph::{MorphSet, MorphSets};
use crate::skin::SparseTarget;

/// Targets whose weights a file may animate or a pose may set, per mesh:
/// glTF sets no bound, and ARKit's face has 52.
pub const MAX_TARGETS_PER_MESH: usize = 256;
/// Targets in a whole rig, over every morphable mesh instance: what every
/// pose carries, so it bounds each frame's weight work.
pub const MAX_TARGETS_PER_RIG: usize = 1024;
/// Bytes of one target name (`mesh.extras.targetNames`); a mesh with a
/// longer name keeps its targets, unnamed, with a warning.
pub const MAX_TARGET_NAME: usize = 256;

/// The targets read so far, and the sets they belong to.
#[derive(Debug, Default)]
pub(super) struct Morphs {
    pub sets: MorphSets,
    pub targets: Vec<SparseTarget>,
    /// Deltas read, against the limit.
    deltas: usize,
}

/// How a primitive's deltas reach bind space: unchanged for a skinned
/// mesh (its bind space is its mesh space), by its node's rest world
/// transform for a rigid one, normals as the importer moves the rigid
/// mesh's normals (the normal matrix, then the rest normal's scale).
pub(super) struct DeltaSpace<'a> {
    /// The linear part of the node's rest world transform, and its normal matrix.
    pub rigid: Option<(Mat3, Mat3)>,
    /// The primitive's normals as read (or computed), before they were
    /// moved: one per vertex.
    pub normals: &'a [[f32; 3]],
}

/// The number of targets every triangle primitive of `mesh` has, if they
/// agree (glTF requires it; a mesh where they do not, or with no triangle
/// primitive, is read without targets, with a warning for the first).
fn target_count(mesh: &gltf::Mesh, warnings: &mut Vec<String>) -> Result<usize, ImportError> {
    let mut counts = mesh
        .primitives()
        .filter(|p| p.mode() == gltf::mesh::Mode::Triangles)
        .map(|p| p.morph_targets().len());
    let first = counts.next().unwrap_or(0);
    if counts.any(|c| c != first) {
        warnings.push(format!(
            "mesh {}: its primitives have different numbers of morph targets; read without them",
            mesh.index()
        ));
        return Ok(0);
    }
    if first > MAX_TARGETS_PER_MESH {
        return Err(ImportError::Limit {
            limit: "morph targets per mesh",
            value: first,
            max: MAX_TARGETS_PER_MESH,
        });
    }
    Ok(first)
}

/// `mesh.extras.targetNames`, if it is a list of one string per target,
/// none longer than [`MAX_TARGET_NAME`].
fn target_names(mesh: &gltf::Mesh, count: usize) -> Vec<String> {
    #[derive(serde::Deserialize)]
    struct Extras {
        #[serde(rename = "targetNames")]
        target_names: Vec<String>,
    }
    mesh.extras()
        .as_ref()
        .and_then(|raw| serde_json::from_str::<Extras>(raw.get()).ok())
        .map(|e| e.target_names)
        .filter(|n| n.len() == count && n.iter().all(|t| t.len() <= MAX_TARGET_NAME))
        .unwrap_or_default()
}

impl Builder<'_> {
    /// Opens the set of a mesh node whose mesh has targets: its names and
    /// default weights, and an empty list per target. `None` for a mesh
    /// without targets.
    pub(super) fn begin_morph_set(
        &mut self,
        morphs: &mut Morphs,
        node: &gltf::Node,
        mesh: &gltf::Mesh,
    ) -> Result<Option<usize>, ImportError> {
        let count = target_count(mesh, &mut self.warnings)?;
        if count == 0 {
            return Ok(None);
        }
        let total = morphs.sets.defaults.len() + count;
        if total > MAX_TARGETS_PER_RIG {
            return Err(ImportError::Limit {
                limit: "morph targets per rig",
                value: total,
                max: MAX_TARGETS_PER_RIG,
            });
        }
        let given = node.weights().or_else(|| mesh.weights());
        let mut defaults = vec![0.0f32; count];
        match given {
            Some(w) if w.len() == count && w.iter().all(|x| x.is_finite()) => {
                defaults.copy_from_slice(w)
            }
            Some(w) => self.warnings.push(format!(
                "node {}: {} default morph weights for {count} targets (or not finite); zeros used",
                node.index(),
                w.len()
            )),
            None => {}
        }
        let first = morphs.sets.defaults.len();
        morphs.sets.defaults.extend_from_slice(&defaults);
        morphs.sets.sets.push(MorphSet {
            node: node.index(),
            mesh: mesh.index(),
            node_name: node.name().map(str::to_owned),
            mesh_name: mesh.name().map(str::to_owned),
            target_names: target_names(mesh, count),
            first,
            count,
        });
        morphs
            .targets
            .resize_with(first + count, SparseTarget::default);
        Ok(Some(first))
    }

    /// Appends one primitive's deltas, for rig vertices from
    /// `first_vertex`, to the targets from `first_target`.
    pub(super) fn read_morph_deltas(
        &mut self,
        morphs: &mut Morphs,
        prim: &gltf::Primitive,
        first_target: usize,
        first_vertex: usize,
        space: DeltaSpace<'_>,
    ) -> Result<(), ImportError> {
        let vcount = space.normals.len();
        let targets = prim.morph_targets().len();
        morphs.deltas = morphs.deltas.saturating_add(targets.saturating_mul(vcount));
        // The core indexes deltas with `u32`: no limit reaches past it.
        let max = self.limits.morph_deltas.min(u32::MAX as usize);
        if morphs.deltas > max {
            return Err(ImportError::Limit {
                limit: "morph deltas",
                value: morphs.deltas,
                max,
            });
        }
        for target in prim.morph_targets() {
            for acc in [target.positions(), target.normals()].into_iter().flatten() {
                expect_type(
                    &acc,
                    "morph target",
                    Dimensions::Vec3,
                    &[DataType::F32],
                    false,
                )?;
                if acc.count() != vcount {
                    return Err(ImportError::Content(format!(
                        "morph target accessor {} has {} elements for {vcount} vertices",
                        acc.index(),
                        acc.count()
                    )));
                }
            }
        }
        let reader = prim.reader(self.data());
        for (t, (dp, dn, _)) in reader.read_morph_targets().enumerate() {
            self.cancel.check()?;
            let dp: Vec<[f32; 3]> = dp.map_or_else(|| vec![[0.0; 3]; vcount], Iterator::collect);
            let dn: Option<Vec<[f32; 3]>> = dn.map(Iterator::collect);
            let out = &mut morphs.targets[first_target + t];
            push_deltas(out, first_vertex, &dp, dn.as_deref(), &space);
        }
        Ok(())
    }
}

/// The vertices of one primitive a target moves, into bind space and
/// appended to `out` (rig vertex order is ascending across primitives).
fn push_deltas(
    out: &mut SparseTarget,
    first_vertex: usize,
    dp: &[[f32; 3]],
    dn: Option<&[[f32; 3]]>,
    space: &DeltaSpace<'_>,
) {
    if dn.is_some() && out.normals.is_none() {
        out.normals = Some(vec![[0.0; 3]; out.vertices.len()]);
    }
    for (i, d) in dp.iter().enumerate() {
        let n = dn.and_then(|n| n.get(i)).copied().unwrap_or([0.0; 3]);
        if *d == [0.0; 3] && n == [0.0; 3] {
            continue;
        }
        let (d, n) = match space.rigid {
            None => (*d, n),
            Some((a, na)) => {
                // The rest normal was moved by `na` and scaled to unit
                // length; its delta takes the same scale.
                let rest = na * Vec3::from(space.normals.get(i).copied().unwrap_or([0.0; 3]));
                let scale = if rest.length() > 0.0 {
                    1.0 / rest.length()
                } else {
                    1.0
                };
                (
                    (a * Vec3::from(*d)).to_array(),
                    (na * Vec3::from(n) * scale).to_array(),
                )
            }
        };
        out.vertices.push((first_vertex + i) as u32);
        out.positions.push(d);
        if let Some(ns) = out.normals.as_mut() {
            ns.push(n);
        }
    }
}
