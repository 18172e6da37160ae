//! A rig refined near joints: the core's [`subdivision`] applied to a
//! [`Rig`]'s primitives, giving a new rig with the same skeleton, clips
//! and materials.
//!
//! Each primitive is one [`Part`]: its new vertices follow its old ones, so
//! the rig's vertex order (node, primitive, accessor) still holds, and a
//! primitive's `TEXCOORD_0`, further UV sets and colours travel as
//! [`Attribute`]s (zero where a primitive lacks one). A primitive keeps
//! exactly the attributes it had. Morph targets travel with the core's
//! mesh (`skin::morph_refine` interpolates their deltas).

use super::model::{AttributeSemantic, Primitive, Rig, VertexAttribute};
use crate::skin::subdivision::{
    self, Attribute, Part, Plan, Subdivided, SubdivisionError, Surface,
};

const UV: &str = "TEXCOORD_0";

/// The rig's primitives as a core [`Surface`].
pub fn surface(rig: &Rig) -> Surface {
    let n = rig.mesh.vertex_count();
    let parts = rig
        .primitives
        .iter()
        .map(|p| Part {
            first_vertex: p.first_vertex as u32,
            vertex_count: p.vertex_count as u32,
            triangles: p
                .indices
                .chunks_exact(3)
                .map(|t| [0, 1, 2].map(|k| t[k] + p.first_vertex as u32))
                .collect(),
        })
        .collect();
    let mut attributes = Vec::new();
    if rig.primitives.iter().any(|p| p.texcoords.is_some()) {
        let mut data = vec![0.0f32; 2 * n];
        for p in &rig.primitives {
            if let Some(uv) = &p.texcoords {
                for (i, t) in uv.iter().enumerate() {
                    data[2 * (p.first_vertex + i)..2 * (p.first_vertex + i) + 2].copy_from_slice(t);
                }
            }
        }
        attributes.push(Attribute {
            name: UV.into(),
            components: 2,
            data,
        });
    }
    let mut semantics: Vec<AttributeSemantic> = rig
        .primitives
        .iter()
        .flat_map(|p| p.attributes.iter().map(|a| a.semantic))
        .collect();
    semantics.sort();
    semantics.dedup();
    for sem in semantics {
        let k = sem.components();
        let mut data = vec![0.0f32; k * n];
        for p in &rig.primitives {
            if let Some(a) = p.attributes.iter().find(|a| a.semantic == sem) {
                data[k * p.first_vertex..k * (p.first_vertex + p.vertex_count)]
                    .copy_from_slice(&a.data);
            }
        }
        attributes.push(Attribute {
            name: sem.name(),
            components: k,
            data,
        });
    }
    Surface { parts, attributes }
}

/// What subdivision did, without the refined mesh (which the rig holds).
#[derive(Debug, Clone)]
pub struct Refinement {
    /// One entry per level done.
    pub levels: Vec<crate::skin::subdivision::LevelReport>,
    /// Why it stopped.
    pub stop: crate::skin::subdivision::Stop,
    /// Adaptive: the largest curvature the pose adds (radians) over the
    /// result's connected triangles.
    pub final_curvature: Option<f32>,
}

/// The rig refined by `plan`, and what was done.
pub fn subdivide(rig: &Rig, plan: &Plan<'_>) -> Result<(Rig, Refinement), SubdivisionError> {
    let done = subdivision::subdivide(&rig.mesh, &surface(rig), plan)?;
    let uv = done.surface.attributes.iter().find(|a| a.name == UV);
    let primitives = rig
        .primitives
        .iter()
        .zip(&done.surface.parts)
        .map(|(p, part)| {
            let first = part.first_vertex as usize;
            let count = part.vertex_count as usize;
            Primitive {
                first_vertex: first,
                vertex_count: count,
                indices: part
                    .triangles
                    .iter()
                    .flatten()
                    .map(|&v| v - part.first_vertex)
                    .collect(),
                texcoords: p.texcoords.as_ref().and(uv).map(|a| {
                    a.data[2 * first..2 * (first + count)]
                        .chunks_exact(2)
                        .map(|c| [c[0], c[1]])
                        .collect()
                }),
                attributes: p
                    .attributes
                    .iter()
                    .filter_map(|own| {
                        let name = own.semantic.name();
                        let k = own.semantic.components();
                        let a = done.surface.attributes.iter().find(|a| a.name == name)?;
                        Some(VertexAttribute {
                            semantic: own.semantic,
                            data: a.data[k * first..k * (first + count)].to_vec(),
                        })
                    })
                    .collect(),
                ..p.clone()
            }
        })
        .collect();
    plan.cancel.check().map_err(crate::skin::SkinError::from)?;
    let Subdivided {
        mesh,
        levels,
        stop,
        final_curvature,
        ..
    } = done;
    // Moved, not cloned: a million-vertex mesh with its grouped layout
    // took a tenth of a second to copy.
    let out = Rig {
        mesh,
        clips: rig.clips.clone(),
        joint_nodes: rig.joint_nodes.clone(),
        primitives,
        materials: rig.materials.clone(),
        warnings: rig.warnings.clone(),
        // The core carries the targets onto the refined mesh in their
        // order, so the sets and defaults stand as they are.
        morph: rig.morph.clone(),
    };
    Ok((
        out,
        Refinement {
            levels,
            stop,
            final_curvature,
        },
    ))
}
