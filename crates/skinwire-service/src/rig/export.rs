//! [`Rig`] → GLB, written with `gltf-json`.
//!
//! - [`posed_glb`]: the deformed mesh as a static mesh. It carries the
//!   deformed `POSITION` and `NORMAL`, and keeps the source's indices,
//!   `TEXCOORD_0`, materials and embedded textures, one primitive per source
//!   primitive, so a posed CesiumMan opens textured in any viewer.
//! - [`rig_glb`]: the rig itself, skinned: joints as nodes with their rest
//!   TRS, `JOINTS_n`/`WEIGHTS_n`, inverse bind matrices and clips. Importing
//!   it again gives the same vertex order and the same deformation.
//!
//! Both pass the Khronos glTF-Validator with no errors (tested). A normal
//! that deformed to zero length (a collapsed vertex) is written as +Z,
//! because glTF requires unit normals.

use std::collections::BTreeMap;

use gltf::json;
use gltf::json::validation::{Checked, USize64};
use json::accessor::{ComponentType, GenericComponentType, Type};
use json::buffer::Target;

use super::glb;
use super::model::Rig;
use crate::skin::Frame;
use crate::skin::clip::{Interpolation, Property};

/// Builds a glTF root and its BIN chunk together.
struct Writer {
    root: json::Root,
    bin: Vec<u8>,
}

fn bytes_of<T: Copy>(data: &[T], f: impl Fn(&T, &mut Vec<u8>)) -> Vec<u8> {
    let mut out = Vec::with_capacity(std::mem::size_of_val(data));
    for x in data {
        f(x, &mut out);
    }
    out
}

impl Writer {
    fn new() -> Self {
        let root = json::Root {
            asset: json::Asset {
                copyright: None,
                extensions: None,
                extras: Default::default(),
                generator: Some(format!("skinwire {}", env!("CARGO_PKG_VERSION"))),
                min_version: None,
                version: "2.0".into(),
            },
            ..Default::default()
        };
        Self {
            root,
            bin: Vec::new(),
        }
    }

    fn view(&mut self, bytes: &[u8], target: Option<Target>) -> json::Index<json::buffer::View> {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.buffer_views.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: target.map(Checked::Valid),
            extensions: None,
            extras: Default::default(),
        });
        json::Index::new(self.root.buffer_views.len() as u32 - 1)
    }

    fn accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        component: ComponentType,
        type_: Type,
        target: Option<Target>,
        bounds: Option<(Vec<f32>, Vec<f32>)>,
    ) -> json::Index<json::Accessor> {
        let view = self.view(bytes, target);
        let (min, max) = match bounds {
            Some((lo, hi)) => (Some(json::Value::from(lo)), Some(json::Value::from(hi))),
            None => (None, None),
        };
        self.root.accessors.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Checked::Valid(GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Checked::Valid(type_),
            min,
            max,
            name: None,
            normalized: false,
            sparse: None,
        });
        json::Index::new(self.root.accessors.len() as u32 - 1)
    }

    fn vec3(&mut self, data: &[[f32; 3]], bounds: bool) -> json::Index<json::Accessor> {
        let b = bounds.then(|| {
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for p in data {
                for c in 0..3 {
                    lo[c] = lo[c].min(p[c]);
                    hi[c] = hi[c].max(p[c]);
                }
            }
            (lo.to_vec(), hi.to_vec())
        });
        let bytes = bytes_of(data, |p, o| {
            p.iter().for_each(|x| o.extend_from_slice(&x.to_le_bytes()))
        });
        self.accessor(
            &bytes,
            data.len(),
            ComponentType::F32,
            Type::Vec3,
            Some(Target::ArrayBuffer),
            b,
        )
    }

    fn floats(
        &mut self,
        data: &[f32],
        type_: Type,
        per: usize,
        bounds: bool,
        target: Option<Target>,
    ) -> json::Index<json::Accessor> {
        let b = bounds.then(|| {
            let mut lo = vec![f32::INFINITY; per];
            let mut hi = vec![f32::NEG_INFINITY; per];
            for chunk in data.chunks(per) {
                for c in 0..per {
                    lo[c] = lo[c].min(chunk[c]);
                    hi[c] = hi[c].max(chunk[c]);
                }
            }
            (lo, hi)
        });
        let bytes = bytes_of(data, |x, o| o.extend_from_slice(&x.to_le_bytes()));
        self.accessor(
            &bytes,
            data.len() / per,
            ComponentType::F32,
            type_,
            target,
            b,
        )
    }

    fn indices(&mut self, data: &[u32]) -> json::Index<json::Accessor> {
        let bytes = bytes_of(data, |x, o| o.extend_from_slice(&x.to_le_bytes()));
        self.accessor(
            &bytes,
            data.len(),
            ComponentType::U32,
            Type::Scalar,
            Some(Target::ElementArrayBuffer),
            None,
        )
    }

    /// Copies materials, textures, samplers and images (as buffer views).
    fn materials(&mut self, rig: &Rig) {
        let m = &rig.materials;
        self.root.materials = m.materials.clone();
        self.root.textures = m.textures.clone();
        self.root.samplers = m.samplers.clone();
        for image in &m.images {
            let view = self.view(&image.bytes, None);
            self.root.images.push(json::Image {
                buffer_view: Some(view),
                mime_type: Some(json::image::MimeType(image.mime.clone())),
                name: image.name.clone(),
                uri: None,
                extensions: None,
                extras: Default::default(),
            });
        }
        self.root.extensions_used = m.extensions_used.clone();
    }

    fn finish(mut self) -> Vec<u8> {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.root.buffers.push(json::Buffer {
            byte_length: USize64::from(self.bin.len()),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
        let json = json::serialize::to_vec(&self.root).expect("glTF JSON always serialises");
        glb::write(&json, &self.bin)
    }
}

fn unit_normals(normals: &[[f32; 3]]) -> Vec<[f32; 3]> {
    normals
        .iter()
        .map(|n| {
            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if l > 1e-6 {
                [n[0] / l, n[1] / l, n[2] / l]
            } else {
                [0.0, 0.0, 1.0]
            }
        })
        .collect()
}

fn primitive(
    w: &mut Writer,
    p: &super::model::Primitive,
    positions: &[[f32; 3]],
    normals: Option<&[[f32; 3]]>,
) -> json::mesh::Primitive {
    let range = p.first_vertex..p.first_vertex + p.vertex_count;
    let mut attributes = BTreeMap::new();
    let pos = w.vec3(&positions[range.clone()], true);
    attributes.insert(Checked::Valid(json::mesh::Semantic::Positions), pos);
    if let Some(ns) = normals {
        let n = w.vec3(&unit_normals(&ns[range.clone()]), false);
        attributes.insert(Checked::Valid(json::mesh::Semantic::Normals), n);
    }
    if let Some(uv) = &p.texcoords {
        let flat: Vec<f32> = uv.iter().flatten().copied().collect();
        let t = w.floats(&flat, Type::Vec2, 2, false, Some(Target::ArrayBuffer));
        attributes.insert(Checked::Valid(json::mesh::Semantic::TexCoords(0)), t);
    }
    // glTF wants each semantic's sets numbered 0, 1, … without gaps; an
    // imported rig already is, a rig built in code may not be.
    let (mut next_uv, mut next_colour) = (u32::from(p.texcoords.is_some()), 0u32);
    for a in &p.attributes {
        let (ty, semantic) = match a.semantic {
            super::model::AttributeSemantic::TexCoord(_) => {
                next_uv += 1;
                (Type::Vec2, json::mesh::Semantic::TexCoords(next_uv - 1))
            }
            super::model::AttributeSemantic::Color(_) => {
                next_colour += 1;
                (Type::Vec4, json::mesh::Semantic::Colors(next_colour - 1))
            }
        };
        let acc = w.floats(
            &a.data,
            ty,
            a.semantic.components(),
            false,
            Some(Target::ArrayBuffer),
        );
        attributes.insert(Checked::Valid(semantic), acc);
    }
    let indices = w.indices(&p.indices);
    json::mesh::Primitive {
        attributes,
        extensions: None,
        extras: Default::default(),
        indices: Some(indices),
        material: p.material.map(|m| json::Index::new(m as u32)),
        mode: Checked::Valid(json::mesh::Mode::Triangles),
        targets: None,
    }
}

fn node(name: Option<String>) -> json::Node {
    json::Node {
        camera: None,
        children: None,
        extensions: None,
        extras: Default::default(),
        matrix: None,
        mesh: None,
        name,
        rotation: None,
        scale: None,
        translation: None,
        skin: None,
        weights: None,
    }
}

/// The deformed mesh as a static GLB.
pub fn posed_glb(rig: &Rig, frame: &Frame) -> Vec<u8> {
    let mut w = Writer::new();
    w.materials(rig);
    let prims = rig
        .primitives
        .iter()
        .map(|p| primitive(&mut w, p, frame.positions(), frame.normals()))
        .collect();
    w.root.meshes.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("posed".into()),
        primitives: prims,
        weights: None,
    });
    let mut n = node(Some("posed".into()));
    n.mesh = Some(json::Index::new(0));
    w.root.nodes.push(n);
    w.root.scenes.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: None,
        nodes: vec![json::Index::new(0)],
    });
    w.root.scene = Some(json::Index::new(0));
    w.finish()
}

/// The rig as a skinned GLB: skeleton, weights, inverse bind matrices, clips.
pub fn rig_glb(rig: &Rig) -> Vec<u8> {
    let mut w = Writer::new();
    w.materials(rig);
    let mesh = &rig.mesh;
    let skel = mesh.skeleton();
    let nj = skel.len();
    // Joints first, as nodes 0..nj, with their rest transforms.
    for j in skel.joints() {
        let rest = skel.rest(j);
        let mut n = node(Some(skel.name(j).to_owned()));
        n.translation = Some(rest.translation.to_array());
        n.rotation = Some(json::scene::UnitQuaternion(rest.rotation.to_array()));
        n.scale = Some(rest.scale.to_array());
        let children: Vec<_> = skel
            .children(j)
            .iter()
            .map(|c| json::Index::new(c.get() as u32))
            .collect();
        n.children = (!children.is_empty()).then_some(children);
        w.root.nodes.push(n);
    }
    // Weights, four per set; unused slots are joint 0 with weight 0, as the
    // validator expects (a zero weight on another joint draws a warning).
    let infl = mesh.influences();
    let sets = infl.max_influences().div_ceil(4).max(1);
    let n = mesh.vertex_count();
    let mut joints = vec![vec![0u16; n * 4]; sets];
    let mut weights = vec![vec![0f32; n * 4]; sets];
    for v in 0..n {
        let list: Vec<(usize, f32)> = infl.vertex(v).collect();
        for slot in 0..sets * 4 {
            let (j, wt) = list.get(slot).copied().unwrap_or((0, 0.0));
            joints[slot / 4][v * 4 + slot % 4] = j as u16;
            weights[slot / 4][v * 4 + slot % 4] = wt;
        }
    }
    let ibm: Vec<f32> = skel
        .joints()
        .flat_map(|j| skel.inverse_bind(j).to_cols_array())
        .collect();
    let ibm_acc = w.floats(&ibm, Type::Mat4, 16, false, None);
    let mut prims = Vec::new();
    for p in &rig.primitives {
        let mut prim = primitive(&mut w, p, mesh.positions(), mesh.normals());
        let range = p.first_vertex * 4..(p.first_vertex + p.vertex_count) * 4;
        for s in 0..sets {
            let jb = bytes_of(&joints[s][range.clone()], |x, o| {
                o.extend_from_slice(&x.to_le_bytes())
            });
            let ja = w.accessor(
                &jb,
                p.vertex_count,
                ComponentType::U16,
                Type::Vec4,
                Some(Target::ArrayBuffer),
                None,
            );
            let wa = w.floats(
                &weights[s][range.clone()],
                Type::Vec4,
                4,
                false,
                Some(Target::ArrayBuffer),
            );
            prim.attributes
                .insert(Checked::Valid(json::mesh::Semantic::Joints(s as u32)), ja);
            prim.attributes
                .insert(Checked::Valid(json::mesh::Semantic::Weights(s as u32)), wa);
        }
        prims.push(prim);
    }
    w.root.meshes.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("skin".into()),
        primitives: prims,
        weights: None,
    });
    w.root.skins.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: Some(ibm_acc),
        joints: (0..nj).map(|j| json::Index::new(j as u32)).collect(),
        name: None,
        skeleton: None,
    });
    let mut mesh_node = node(Some("skinned mesh".into()));
    mesh_node.mesh = Some(json::Index::new(0));
    mesh_node.skin = Some(json::Index::new(0));
    w.root.nodes.push(mesh_node);
    // glTF requires at least one channel per animation; a clip without any
    // (all its channels targeted nodes that move nothing) is not written.
    for clip in rig.clips.iter().filter(|c| !c.channels().is_empty()) {
        let mut channels = Vec::new();
        let mut samplers = Vec::new();
        for ch in clip.channels() {
            let input = w.floats(ch.times(), Type::Scalar, 1, true, None);
            let (ty, per, path) = match ch.property() {
                Property::Translation => (Type::Vec3, 3, json::animation::Property::Translation),
                Property::Rotation => (Type::Vec4, 4, json::animation::Property::Rotation),
                Property::Scale => (Type::Vec3, 3, json::animation::Property::Scale),
            };
            let output = w.floats(ch.values(), ty, per, false, None);
            let interpolation = match ch.interpolation() {
                Interpolation::Linear => json::animation::Interpolation::Linear,
                Interpolation::Step => json::animation::Interpolation::Step,
                Interpolation::CubicSpline => json::animation::Interpolation::CubicSpline,
            };
            samplers.push(json::animation::Sampler {
                extensions: None,
                extras: Default::default(),
                input,
                interpolation: Checked::Valid(interpolation),
                output,
            });
            channels.push(json::animation::Channel {
                sampler: json::Index::new(samplers.len() as u32 - 1),
                target: json::animation::Target {
                    extensions: None,
                    extras: Default::default(),
                    node: json::Index::new(ch.joint().get() as u32),
                    path: Checked::Valid(path),
                },
                extensions: None,
                extras: Default::default(),
            });
        }
        w.root.animations.push(json::Animation {
            extensions: None,
            extras: Default::default(),
            channels,
            name: Some(clip.name().to_owned()),
            samplers,
        });
    }
    let mut roots: Vec<_> = skel
        .joints()
        .filter(|j| skel.parent(*j).is_none())
        .map(|j| json::Index::new(j.get() as u32))
        .collect();
    roots.push(json::Index::new(nj as u32));
    w.root.scenes.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: None,
        nodes: roots,
    });
    w.root.scene = Some(json::Index::new(0));
    w.finish()
}
