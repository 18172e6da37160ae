//! The deformable mesh: a skeleton, bind-space vertices and their influences.

use glam::Vec3;

use super::bindings::Influences;
use super::cancel::Cancel;
use super::error::SkinError;
use std::sync::OnceLock;

use super::centers::Centers;
use super::lbs_groups::{Lanes, LbsGroups};
use super::morph::{Base, MorphTargets, SparseTarget};
use super::path::{LbsPath, SetLayout};
use super::skeleton::Skeleton;

/// A validated skinned mesh. Positions and normals are in bind space (the
/// space the inverse bind matrices map from), as `[f32; 3]` so they can be
/// copied to the wire unchanged.
#[derive(Debug, Clone)]
pub struct SkinnedMesh {
    skeleton: Skeleton,
    positions: Vec<[f32; 3]>,
    normals: Option<Vec<[f32; 3]>>,
    influences: Influences,
    /// How its vertices fall into joint sets, and the LBS path that gives.
    layout: SetLayout,
    /// The path without and with normals.
    path: [LbsPath; 2],
    /// The grouped layout: built with the mesh when the mesh takes the
    /// grouped path, otherwise only if a caller forces that path (a random
    /// 1M-vertex mesh's blocks would hold 256 MB of padding).
    groups: OnceLock<LbsGroups>,
    /// Morph targets, if the mesh has any.
    morph: Option<MorphTargets>,
    /// Centers of rotation, for the `cor` method, if computed.
    centers: Option<Centers>,
    /// The centers of the morph targets' moved vertices, in their order,
    /// for the morph pass (empty without centers or targets).
    moved_centers: Vec<[f32; 4]>,
    /// The centers in the grouped blocks' lanes (`LbsGroups::center_lanes`),
    /// built with the centers when the groups are, else on first use.
    center_lanes: OnceLock<Vec<Lanes>>,
}

/// Meshes are equal when their data are; the derived layouts follow.
impl PartialEq for SkinnedMesh {
    fn eq(&self, o: &Self) -> bool {
        self.skeleton == o.skeleton
            && self.positions == o.positions
            && self.normals == o.normals
            && self.influences == o.influences
            && self.morph == o.morph
            && self.centers == o.centers
    }
}

impl SkinnedMesh {
    /// Checks that every array has one entry per vertex and every value is finite.
    /// Normals are normalised; a zero normal stays zero.
    pub fn new(
        skeleton: Skeleton,
        positions: Vec<[f32; 3]>,
        normals: Option<Vec<[f32; 3]>>,
        influences: Influences,
    ) -> Result<Self, SkinError> {
        Self::new_with(skeleton, positions, normals, influences, &Cancel::never())
    }

    /// [`SkinnedMesh::new`], stopped by `cancel` while it lays the grouped
    /// blocks out (the importer and subdivision, on large meshes).
    pub fn new_with(
        skeleton: Skeleton,
        positions: Vec<[f32; 3]>,
        normals: Option<Vec<[f32; 3]>>,
        influences: Influences,
        cancel: &Cancel,
    ) -> Result<Self, SkinError> {
        let n = positions.len();
        if influences.vertex_count() != n {
            return Err(SkinError::LengthMismatch {
                what: "influences",
                got: influences.vertex_count(),
                expected: n,
            });
        }
        if let Some((vertex, joint)) = influences.joint_past(skeleton.len()) {
            return Err(SkinError::InfluenceJointOutOfRange {
                vertex,
                joint,
                count: skeleton.len(),
            });
        }
        if let Some(v) = positions
            .iter()
            .position(|p| !Vec3::from_array(*p).is_finite())
        {
            return Err(SkinError::NonFiniteVertex {
                vertex: v,
                what: "position",
            });
        }
        let normals = match normals {
            None => None,
            Some(mut ns) => {
                if ns.len() != n {
                    return Err(SkinError::LengthMismatch {
                        what: "normals",
                        got: ns.len(),
                        expected: n,
                    });
                }
                for (v, nrm) in ns.iter_mut().enumerate() {
                    let x = Vec3::from_array(*nrm);
                    if !x.is_finite() {
                        return Err(SkinError::NonFiniteVertex {
                            vertex: v,
                            what: "normal",
                        });
                    }
                    *nrm = x.normalize_or_zero().to_array();
                }
                Some(ns)
            }
        };
        let layout = SetLayout::of(&influences);
        let path = [layout.choose_for(false).0, layout.choose_for(true).0];
        let groups = OnceLock::new();
        if path.contains(&LbsPath::Grouped) {
            let _ = groups.set(LbsGroups::build_with(
                &influences,
                &positions,
                normals.as_deref(),
                cancel,
            )?);
        }
        Ok(Self {
            skeleton,
            positions,
            normals,
            influences,
            layout,
            path,
            groups,
            morph: None,
            centers: None,
            moved_centers: Vec::new(),
            center_lanes: OnceLock::new(),
        })
    }

    /// The mesh with these morph targets, each checked against it
    /// (vertices in range and strictly ascending, one delta per vertex,
    /// every delta finite); none leaves it without.
    pub fn with_morph_targets(mut self, targets: &[SparseTarget]) -> Result<Self, SkinError> {
        self.morph = None;
        if !targets.is_empty() {
            let base = Base {
                positions: &self.positions,
                normals: self.normals.as_deref(),
                influences: &self.influences,
                joint_count: self.skeleton.len(),
            };
            self.morph = Some(MorphTargets::new(&base, targets)?);
        }
        self.gather_moved_centers();
        Ok(self)
    }

    /// The mesh with these centers of rotation (from
    /// [`Centers::compute`] over this mesh's own bind vertices, weights
    /// and triangles), so that it can be deformed by [`Method::Cor`].
    ///
    /// [`Method::Cor`]: crate::Method::Cor
    pub fn with_centers(mut self, centers: Centers) -> Result<Self, SkinError> {
        self.set_centers(centers)?;
        Ok(self)
    }

    /// [`Self::with_centers`] in place.
    pub fn set_centers(&mut self, centers: Centers) -> Result<(), SkinError> {
        if centers.len() != self.vertex_count() {
            return Err(SkinError::Mismatch {
                what: "centers of rotation",
                got: centers.len(),
                expected: self.vertex_count(),
                unit: "vertices",
            });
        }
        self.center_lanes = OnceLock::new();
        if let Some(groups) = self.groups.get() {
            let lanes = groups.center_lanes(centers.rows(), &self.positions);
            self.center_lanes = OnceLock::from(lanes);
        }
        self.centers = Some(centers);
        self.gather_moved_centers();
        Ok(())
    }

    /// The centers in the grouped blocks' lanes, for the grouped `cor`
    /// kernel; `None` without centers.
    pub(crate) fn center_lanes(&self) -> Option<&[Lanes]> {
        let centers = self.centers.as_ref()?;
        Some(self.center_lanes.get_or_init(|| {
            self.lbs_groups()
                .center_lanes(centers.rows(), &self.positions)
        }))
    }

    /// Its centers of rotation, if computed.
    pub fn centers(&self) -> Option<&Centers> {
        self.centers.as_ref()
    }

    /// The centers of the morph pass's moved vertices, in its order.
    pub(crate) fn moved_centers(&self) -> &[[f32; 4]] {
        &self.moved_centers
    }

    fn gather_moved_centers(&mut self) {
        self.moved_centers = match (&self.centers, &self.morph) {
            (Some(c), Some(m)) => m.moved.iter().map(|&v| c.rows()[v as usize]).collect(),
            _ => Vec::new(),
        };
    }

    /// Its morph targets, if any.
    pub fn morph_targets(&self) -> Option<&MorphTargets> {
        self.morph.as_ref()
    }

    /// The skeleton.
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Bind-space positions.
    pub fn positions(&self) -> &[[f32; 3]] {
        &self.positions
    }

    /// Bind-space unit normals, if the mesh has them.
    pub fn normals(&self) -> Option<&[[f32; 3]]> {
        self.normals.as_deref()
    }

    /// The vertex-blending weights.
    pub fn influences(&self) -> &Influences {
        &self.influences
    }

    /// Vertices grouped by joint set, for the grouped LBS kernel (built on
    /// first use when the mesh takes the per-vertex path).
    pub fn lbs_groups(&self) -> &LbsGroups {
        self.groups.get_or_init(|| {
            LbsGroups::build(&self.influences, &self.positions, self.normals.as_deref())
        })
    }

    /// The LBS path chosen for this mesh from its layout, for frames with
    /// normals (see [`Self::lbs_path_for`]).
    pub fn lbs_path(&self) -> LbsPath {
        self.path[1]
    }

    /// The LBS path chosen for this mesh from its layout, for frames with
    /// or without normals (`SetLayout::choose_for`).
    pub fn lbs_path_for(&self, normals: bool) -> LbsPath {
        self.path[usize::from(normals)]
    }

    /// How the vertices fall into joint sets.
    pub fn set_layout(&self) -> SetLayout {
        self.layout
    }

    /// Bytes held by the vertex and binding arrays, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.positions.capacity() * 12
            + self.normals.as_ref().map_or(0, |n| n.capacity() * 12)
            + self.influences.heap_bytes()
            + self.groups.get().map_or(0, LbsGroups::heap_bytes)
            + self.morph.as_ref().map_or(0, MorphTargets::heap_bytes)
            + self.centers.as_ref().map_or(0, Centers::heap_bytes)
            + self.moved_centers.capacity() * 16
            + self
                .center_lanes
                .get()
                .map_or(0, |l| l.capacity() * std::mem::size_of::<Lanes>())
    }
}
