//! Meshes and primitives: every triangle primitive of the mesh nodes, in
//! the rig's vertex order (step 4): positions (their morph targets read
//! beside them, `morphs`), rigid meshes moved into bind space, normals (computed where missing),
//! indices, UV sets and colours, and the skinned mesh they make.

use glam::{Mat3, Vec3};
use gltf::accessor::{DataType, Dimensions};

use super::accessors::{check_count, expect_type, primitive_decoded_bytes};
use super::builder::Builder;
use super::error::{ImportError, layout};
use super::morphs::{DeltaSpace, Morphs};
use super::skins::MeshNode;
use crate::rig::model::AttributeSemantic;
use crate::rig::model::MAX_EXTRA_ATTRIBUTES;
use crate::rig::model::Primitive;
use crate::rig::model::VertexAttribute;
use crate::rig::morph::MorphSets;
use crate::skin::bindings::InfluencesBuilder;
use crate::skin::{Skeleton, SkinError, SkinnedMesh};

impl Builder<'_> {
    /// The vertices the mesh nodes make, checked against the vertex limit
    /// and the decode budget before any is read.
    fn vertex_budget(
        &self,
        nodes: &[gltf::Node],
        mesh_nodes: &[(usize, MeshNode)],
    ) -> Result<usize, ImportError> {
        let total: usize = mesh_nodes
            .iter()
            .flat_map(|(i, _)| nodes[*i].mesh().into_iter().flat_map(|m| m.primitives()))
            .filter(|p| p.mode() == gltf::mesh::Mode::Triangles)
            .filter_map(|p| p.get(&gltf::Semantic::Positions).map(|a| a.count()))
            .sum();
        if total > self.limits.vertices {
            return Err(ImportError::Limit {
                limit: "vertices",
                value: total,
                max: self.limits.vertices,
            });
        }
        // Every read counts: a primitive of a mesh that several nodes
        // instance is decoded once per node.
        let uses: u64 = mesh_nodes
            .iter()
            .flat_map(|(i, _)| nodes[*i].mesh().into_iter().flat_map(|m| m.primitives()))
            .filter(|p| p.mode() == gltf::mesh::Mode::Triangles)
            .map(|p| primitive_decoded_bytes(&p))
            .sum();
        if uses > self.decoded_budget {
            return Err(ImportError::Limit {
                limit: "decoded accessor bytes",
                value: usize::try_from(uses).unwrap_or(usize::MAX),
                max: usize::try_from(self.decoded_budget).unwrap_or(usize::MAX),
            });
        }
        Ok(total)
    }

    /// Step 4: every triangle primitive of the mesh nodes, in order: its
    /// vertices (morphed, rigid ones into bind space), normals (computed
    /// where missing), influences, indices and attributes, as the mesh.
    pub(super) fn vertices(
        &mut self,
        nodes: &[gltf::Node],
        mesh_nodes: &[(usize, MeshNode)],
        skeleton: Skeleton,
        joint_of: &[Option<usize>],
    ) -> Result<(SkinnedMesh, Vec<Primitive>, MorphSets), ImportError> {
        let (doc, graph) = (self.doc, self.graph);
        let skins: Vec<gltf::Skin> = doc.skins().collect();
        let total = self.vertex_budget(nodes, mesh_nodes)?;
        let mut positions: Vec<[f32; 3]> = Vec::with_capacity(total);
        let mut normals: Vec<[f32; 3]> = Vec::with_capacity(total);
        let mut influences = InfluencesBuilder::new(skeleton.len());
        let mut primitives = Vec::new();
        let mut zero_weight = 0usize;
        let mut computed_normals = 0usize;
        let mut list: Vec<(usize, f32)> = Vec::new();
        let mut morphs = Morphs::default();
        for (node_index, kind) in mesh_nodes {
            let node = &nodes[*node_index];
            let mesh = node.mesh().expect("mesh nodes have meshes");
            let first_target = self.begin_morph_set(&mut morphs, node, &mesh)?;
            for prim in mesh.primitives() {
                self.cancel.check()?;
                if prim.mode() != gltf::mesh::Mode::Triangles {
                    self.warnings.push(format!(
                        "mesh {} primitive {} is {:?}, not triangles; skipped",
                        mesh.index(),
                        prim.index(),
                        prim.mode()
                    ));
                    continue;
                }
                let PrimitiveData {
                    mut pos,
                    nrm,
                    texcoords,
                    attributes,
                    indices,
                } = self.read_primitive(&mesh, &prim)?;
                let vcount = pos.len();
                let mut nrm = match nrm {
                    Some(n) => n,
                    None => {
                        computed_normals += 1;
                        vertex_normals(&pos, &indices)
                    }
                };
                // Bind space for a rigid mesh is its node's rest world space.
                let a = graph.world[*node_index];
                let na = Mat3::from_mat4(a).inverse().transpose();
                if let Some(first_target) = first_target {
                    let space = DeltaSpace {
                        rigid: matches!(kind, MeshNode::Rigid).then(|| (Mat3::from_mat4(a), na)),
                        normals: &nrm,
                    };
                    let at = positions.len();
                    self.read_morph_deltas(&mut morphs, &prim, first_target, at, space)?;
                }
                match kind {
                    MeshNode::Rigid => {
                        let j = joint_of[*node_index].expect("rigid mesh nodes are joints");
                        for (p, q) in pos.iter_mut().zip(nrm.iter_mut()) {
                            *p = a.transform_point3(Vec3::from_array(*p)).to_array();
                            *q = (na * Vec3::from_array(*q)).normalize_or_zero().to_array();
                            influences.push(&[(j, 1.0)])?;
                        }
                    }
                    MeshNode::Skinned(s) => {
                        let skin = &skins[*s];
                        zero_weight += self.skin_weights(
                            skin,
                            (*s, mesh.index()),
                            &prim,
                            vcount,
                            joint_of,
                            &mut influences,
                            &mut list,
                        )?;
                    }
                }
                let first = positions.len();
                positions.extend_from_slice(&pos);
                normals.append(&mut nrm);
                primitives.push(Primitive {
                    node: *node_index,
                    mesh: mesh.index(),
                    index: prim.index(),
                    first_vertex: first,
                    vertex_count: vcount,
                    indices,
                    texcoords,
                    attributes,
                    material: prim.material().index(),
                });
            }
        }
        if positions.is_empty() {
            return Err(ImportError::Content(
                "the skinned meshes have no triangle primitives".into(),
            ));
        }
        let influences = influences.finish_with(self.cancel)?;
        if influences.renormalised() > 0 {
            self.warnings.push(format!(
                "{} vertices had weights that do not sum to 1; they were divided by their sum",
                influences.renormalised()
            ));
        }
        if zero_weight > 0 {
            self.warnings.push(format!(
                "{zero_weight} vertices had all-zero weights; they follow their skin's root joint rigidly"
            ));
        }
        if computed_normals > 0 {
            self.warnings.push(format!(
                "{computed_normals} primitives have no NORMAL; normals were computed from their triangles"
            ));
        }
        let mesh =
            SkinnedMesh::new_with(skeleton, positions, Some(normals), influences, self.cancel)
                .map_err(|e| match e {
                    SkinError::Cancelled(c) => ImportError::Cancelled(c),
                    SkinError::NonFiniteVertex { vertex, what } => ImportError::Content(format!(
                        "vertex {vertex} (in rig vertex order) has a non-finite {what}"
                    )),
                    other => ImportError::Skin(other),
                })?;
        let mesh = mesh
            .with_morph_targets(&morphs.targets)
            .map_err(ImportError::Skin)?;
        Ok((mesh, primitives, morphs.sets))
    }

    /// One triangle primitive's arrays as stored: positions, normals if it has them,
    /// texture coordinates, extra attributes and indices, each checked
    /// against the accessor rules and the vertex count.
    fn read_primitive(
        &mut self,
        mesh: &gltf::Mesh,
        prim: &gltf::Primitive,
    ) -> Result<PrimitiveData, ImportError> {
        let pos_acc = prim.get(&gltf::Semantic::Positions).ok_or_else(|| {
            ImportError::Content(format!(
                "mesh {} primitive {} has no POSITION",
                mesh.index(),
                prim.index()
            ))
        })?;
        expect_type(
            &pos_acc,
            "POSITION",
            Dimensions::Vec3,
            &[DataType::F32],
            false,
        )?;
        let reader = prim.reader(self.data());
        let pos: Vec<[f32; 3]> = reader
            .read_positions()
            .map(Iterator::collect)
            .unwrap_or_else(|| vec![[0.0; 3]; pos_acc.count()]);
        let vcount = pos.len();
        self.cancel.check()?;
        let nrm: Option<Vec<[f32; 3]>> = match prim.get(&gltf::Semantic::Normals) {
            Some(acc) => {
                expect_type(&acc, "NORMAL", Dimensions::Vec3, &[DataType::F32], false)?;
                check_count(&acc, vcount, "NORMAL")?;
                reader.read_normals().map(Iterator::collect)
            }
            None => None,
        };
        let texcoords: Option<Vec<[f32; 2]>> = match prim.get(&gltf::Semantic::TexCoords(0)) {
            Some(acc) => {
                expect_type(
                    &acc,
                    "TEXCOORD_0",
                    Dimensions::Vec2,
                    &[DataType::F32, DataType::U8, DataType::U16],
                    true,
                )?;
                check_count(&acc, vcount, "TEXCOORD_0")?;
                reader.read_tex_coords(0).map(|t| t.into_f32().collect())
            }
            None => None,
        };
        self.cancel.check()?;
        let attributes = self.read_extra_attributes(mesh.index(), prim, vcount)?;
        self.cancel.check()?;
        let indices = primitive_indices(mesh, prim, &reader, vcount)?;
        self.cancel.check()?;
        Ok(PrimitiveData {
            pos,
            nrm,
            texcoords,
            attributes,
            indices,
        })
    }

    /// `TEXCOORD_1`… and `COLOR_n` as floats, type-checked before they are
    /// read, at most [`MAX_EXTRA_ATTRIBUTES`] (the rest dropped with
    /// a warning).
    fn read_extra_attributes(
        &mut self,
        mesh: usize,
        prim: &gltf::Primitive<'_>,
        vcount: usize,
    ) -> Result<Vec<VertexAttribute>, ImportError> {
        let mut wanted: Vec<(AttributeSemantic, gltf::Accessor<'_>)> = prim
            .attributes()
            .filter_map(|(sem, acc)| match sem {
                gltf::Semantic::TexCoords(n) if n > 0 => {
                    Some((AttributeSemantic::TexCoord(n), acc))
                }
                gltf::Semantic::Colors(n) => Some((AttributeSemantic::Color(n), acc)),
                _ => None,
            })
            .collect();
        wanted.sort_by_key(|(s, _)| *s);
        if wanted.len() > MAX_EXTRA_ATTRIBUTES {
            self.warnings.push(format!(
                "mesh {} primitive {}: {} extra UV and colour sets; only the first {} are kept",
                mesh,
                prim.index(),
                wanted.len(),
                MAX_EXTRA_ATTRIBUTES
            ));
            wanted.truncate(MAX_EXTRA_ATTRIBUTES);
        }
        let reader = prim.reader(self.data());
        let mut out = Vec::with_capacity(wanted.len());
        for (sem, acc) in wanted {
            let name = sem.name();
            let types = [DataType::F32, DataType::U8, DataType::U16];
            match sem {
                AttributeSemantic::TexCoord(_) => {
                    expect_type(&acc, &name, Dimensions::Vec2, &types, true)?
                }
                AttributeSemantic::Color(_) => {
                    let dims = if acc.dimensions() == Dimensions::Vec3 {
                        Dimensions::Vec3
                    } else {
                        Dimensions::Vec4
                    };
                    expect_type(&acc, &name, dims, &types, true)?
                }
            }
            check_count(&acc, vcount, &name)?;
            let data: Vec<f32> = match sem {
                AttributeSemantic::TexCoord(n) => reader
                    .read_tex_coords(n)
                    .map(|t| t.into_f32().flatten().collect())
                    // An accessor without a buffer view is all zeros.
                    .unwrap_or_else(|| vec![0.0; vcount * 2]),
                AttributeSemantic::Color(n) => reader
                    .read_colors(n)
                    .map(|c| c.into_rgba_f32().flatten().collect())
                    .unwrap_or_else(|| vec![0.0; vcount * 4]),
            };
            if data.len() != vcount * sem.components() {
                return Err(layout(
                    "accessor",
                    acc.index(),
                    format!(
                        "{name} has {} values, expected {}",
                        data.len(),
                        vcount * sem.components()
                    ),
                ));
            }
            if let Some(bad) = data.iter().find(|x| !x.is_finite()) {
                return Err(ImportError::Content(format!(
                    "mesh {} primitive {}: {name} holds {bad}, which is not a finite number",
                    mesh,
                    prim.index()
                )));
            }
            out.push(VertexAttribute {
                semantic: sem,
                data,
            });
        }
        Ok(out)
    }
}

/// A triangle primitive's arrays, as read ([`Builder::read_primitive`]).
struct PrimitiveData {
    pos: Vec<[f32; 3]>,
    nrm: Option<Vec<[f32; 3]>>,
    texcoords: Option<Vec<[f32; 2]>>,
    attributes: Vec<VertexAttribute>,
    indices: Vec<u32>,
}

/// A primitive's indices (`0..vcount` when it has none), each below
/// `vcount`, a whole number of triangles.
fn primitive_indices<'a, 's, F>(
    mesh: &gltf::Mesh,
    prim: &gltf::Primitive,
    reader: &gltf::mesh::Reader<'a, 's, F>,
    vcount: usize,
) -> Result<Vec<u32>, ImportError>
where
    F: Clone + Fn(gltf::Buffer<'a>) -> Option<&'s [u8]>,
{
    let indices: Vec<u32> = match prim.indices() {
        Some(acc) => {
            expect_type(
                &acc,
                "indices",
                Dimensions::Scalar,
                &[DataType::U8, DataType::U16, DataType::U32],
                false,
            )?;
            let ix: Vec<u32> = reader
                .read_indices()
                .map(|r| r.into_u32().collect())
                .unwrap_or_default();
            if let Some(bad) = ix.iter().find(|&&x| x as usize >= vcount) {
                return Err(ImportError::Content(format!(
                    "mesh {} primitive {}: index {bad} is out of range ({vcount} vertices)",
                    mesh.index(),
                    prim.index()
                )));
            }
            ix
        }
        None => (0..vcount as u32).collect(),
    };
    if !indices.len().is_multiple_of(3) {
        return Err(ImportError::Content(format!(
            "mesh {} primitive {}: {} indices is not a whole number of triangles",
            mesh.index(),
            prim.index(),
            indices.len()
        )));
    }
    Ok(indices)
}

/// Area-weighted vertex normals from triangles.
fn vertex_normals(pos: &[[f32; 3]], indices: &[u32]) -> Vec<[f32; 3]> {
    let mut acc = vec![Vec3::ZERO; pos.len()];
    for t in indices.chunks_exact(3) {
        let [a, b, c] = [t[0] as usize, t[1] as usize, t[2] as usize];
        let (pa, pb, pc) = (
            Vec3::from_array(pos[a]),
            Vec3::from_array(pos[b]),
            Vec3::from_array(pos[c]),
        );
        let n = (pb - pa).cross(pc - pa);
        acc[a] += n;
        acc[b] += n;
        acc[c] += n;
    }
    acc.into_iter()
        .map(|n| n.normalize_or(Vec3::Z).to_array())
        .collect()
}
