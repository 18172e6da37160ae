//! [`Rig`] → GLB, written with `gltf-json`.
//!
//! - [`posed_glb`]: the deformed mesh as a static mesh. It carries the
//!   deformed `POSITION` and `NORMAL`, and keeps the source's indices,
//!   `TEXCOORD_0`, materials and embedded textures, one primitive per source
//!   primitive, so a posed CesiumMan opens textured in any viewer.
//! - [`rig_glb`]: the rig itself, skinned: joints as nodes with their rest
//!   TRS, `JOINTS_n`/`WEIGHTS_n`, inverse bind matrices and clips. Importing
//!   it again gives the same vertex order and the same deformation. Each
//!   morphable mesh instance is a mesh and node of its own (glTF gives
//!   every primitive of a mesh the same targets), with its targets as
//!   sparse accessors, its default weights, its `targetNames` and its
//!   clips' `weights` channels; the names stay, so a pose's morph keys by
//!   name still select it (a key by mesh index follows the new numbering).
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

    /// A VEC3 float accessor of `count` elements, zero but at the
    /// ascending `indices`, where it holds `values` (a sparse accessor;
    /// with one explicit zero when nothing is moved, because the gltf
    /// crate, and so our own import, refuses an accessor with neither a
    /// buffer view nor sparse values, though glTF allows it); with bounds
    /// (a morph target's POSITION needs them).
    fn sparse_vec3(
        &mut self,
        count: usize,
        indices: &[u32],
        values: &[[f32; 3]],
        bounds: bool,
    ) -> json::Index<json::Accessor> {
        let (min, max) = if bounds {
            let zero = (indices.len() < count).then_some([0.0f32; 3]);
            let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for p in values.iter().chain(zero.iter()) {
                for c in 0..3 {
                    (lo[c], hi[c]) = (lo[c].min(p[c]), hi[c].max(p[c]));
                }
            }
            (
                Some(json::Value::from(lo.to_vec())),
                Some(json::Value::from(hi.to_vec())),
            )
        } else {
            (None, None)
        };
        let (indices, values) = if indices.is_empty() {
            (&[0u32][..], &[[0.0f32; 3]][..])
        } else {
            (indices, values)
        };
        let sparse = Some({
            let at = bytes_of(indices, |x, o| o.extend_from_slice(&x.to_le_bytes()));
            let vals = bytes_of(values, |p, o| {
                p.iter().for_each(|x| o.extend_from_slice(&x.to_le_bytes()))
            });
            json::accessor::sparse::Sparse {
                count: USize64::from(indices.len()),
                indices: json::accessor::sparse::Indices {
                    buffer_view: self.view(&at, None),
                    byte_offset: USize64(0),
                    component_type: Checked::Valid(json::accessor::IndexComponentType(
                        ComponentType::U32,
                    )),
                    extensions: None,
                    extras: Default::default(),
                },
                values: json::accessor::sparse::Values {
                    buffer_view: self.view(&vals, None),
                    byte_offset: USize64(0),
                    extensions: None,
                    extras: Default::default(),
                },
                extensions: None,
                extras: Default::default(),
            }
        });
        self.root.accessors.push(json::Accessor {
            buffer_view: None,
            byte_offset: None,
            count: USize64::from(count),
            component_type: Checked::Valid(GenericComponentType(ComponentType::F32)),
            extensions: None,
            extras: Default::default(),
            type_: Checked::Valid(Type::Vec3),
            min,
            max,
            name: None,
            normalized: false,
            sparse,
        });
        json::Index::new(self.root.accessors.len() as u32 - 1)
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

/// The rig as a skinned GLB: skeleton, weights, inverse bind matrices,
/// clips, morph targets.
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
    let ibm: Vec<f32> = skel
        .joints()
        .flat_map(|j| skel.inverse_bind(j).to_cols_array())
        .collect();
    let ibm_acc = w.floats(&ibm, Type::Mat4, 16, false, None);
    w.root.skins.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: Some(ibm_acc),
        joints: (0..nj).map(|j| json::Index::new(j as u32)).collect(),
        name: None,
        skeleton: None,
    });
    let skin = SkinAttributes::of(rig);
    // One mesh and skinned node per run of primitives with the same
    // morphable instance (or none), in rig order, so import reads the
    // vertices back in the same order.
    let mut morph_nodes = Vec::new();
    for (set, prims) in mesh_runs(rig) {
        let mut out = Vec::new();
        for p in &rig.primitives[prims] {
            let mut prim = skin.primitive(&mut w, p, rig);
            if let Some(set) = set {
                prim.targets = Some(morph_targets(&mut w, rig, set, p));
            }
            out.push(prim);
        }
        let index = w.root.meshes.len() as u32;
        let set_of = set.map(|s| &rig.morph.sets[s]);
        w.root.meshes.push(json::Mesh {
            extensions: None,
            extras: set_of.and_then(target_names),
            // A morphable instance keeps its names, and no others: names
            // are the keys a pose selects it by.
            name: match set_of {
                Some(s) => s.mesh_name.clone(),
                None => Some("skin".into()),
            },
            primitives: out,
            weights: set_of.map(|s| rig.morph.defaults[s.first..s.first + s.count].to_vec()),
        });
        let mut mesh_node = node(match set_of {
            Some(s) => s.node_name.clone(),
            None => Some("skinned mesh".into()),
        });
        mesh_node.mesh = Some(json::Index::new(index));
        mesh_node.skin = Some(json::Index::new(0));
        if let Some(s) = set_of {
            morph_nodes.push((s.first, w.root.nodes.len() as u32));
        }
        w.root.nodes.push(mesh_node);
    }
    for clip in &rig.clips {
        write_clip(&mut w, clip, &morph_nodes);
    }
    let mut roots: Vec<_> = skel
        .joints()
        .filter(|j| skel.parent(*j).is_none())
        .map(|j| json::Index::new(j.get() as u32))
        .collect();
    roots.extend((nj..w.root.nodes.len()).map(|n| json::Index::new(n as u32)));
    w.root.scenes.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: None,
        nodes: roots,
    });
    w.root.scene = Some(json::Index::new(0));
    w.finish()
}

/// Each vertex's joints and weights as glTF `JOINTS_n`/`WEIGHTS_n` sets.
struct SkinAttributes {
    sets: usize,
    joints: Vec<Vec<u16>>,
    weights: Vec<Vec<f32>>,
}

impl SkinAttributes {
    /// Four per set; unused slots are joint 0 with weight 0, as the
    /// validator expects (a zero weight on another joint draws a warning).
    fn of(rig: &Rig) -> Self {
        let infl = rig.mesh.influences();
        let sets = infl.max_influences().div_ceil(4).max(1);
        let n = rig.mesh.vertex_count();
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
        Self {
            sets,
            joints,
            weights,
        }
    }

    /// `p` with its bind positions and normals, and its skin attributes.
    fn primitive(
        &self,
        w: &mut Writer,
        p: &super::model::Primitive,
        rig: &Rig,
    ) -> json::mesh::Primitive {
        let mut prim = primitive(w, p, rig.mesh.positions(), rig.mesh.normals());
        let range = p.first_vertex * 4..(p.first_vertex + p.vertex_count) * 4;
        for s in 0..self.sets {
            let jb = bytes_of(&self.joints[s][range.clone()], |x, o| {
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
                &self.weights[s][range.clone()],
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
        prim
    }
}

/// The rig's primitives as runs of the same morphable instance (an index
/// into `rig.morph.sets`) or of none, in order.
fn mesh_runs(rig: &Rig) -> Vec<(Option<usize>, std::ops::Range<usize>)> {
    let set_of = |p: &super::model::Primitive| {
        rig.morph
            .sets
            .iter()
            .position(|s| s.node == p.node && s.mesh == p.mesh)
    };
    let mut runs: Vec<(Option<usize>, std::ops::Range<usize>)> = Vec::new();
    for (i, p) in rig.primitives.iter().enumerate() {
        let set = set_of(p);
        match runs.last_mut() {
            Some((s, r)) if *s == set => r.end = i + 1,
            _ => runs.push((set, i..i + 1)),
        }
    }
    runs
}

/// Primitive `p`'s targets of morphable instance `set`: each target's
/// deltas over the primitive's vertices, as sparse accessors.
fn morph_targets(
    w: &mut Writer,
    rig: &Rig,
    set: usize,
    p: &super::model::Primitive,
) -> Vec<json::mesh::MorphTarget> {
    let set = &rig.morph.sets[set];
    let Some(targets) = rig.mesh.morph_targets() else {
        return Vec::new();
    };
    let range = p.first_vertex as u32..(p.first_vertex + p.vertex_count) as u32;
    (set.first..set.first + set.count)
        .map(|t| {
            let (mut at, mut pos, mut nrm) = (Vec::new(), Vec::new(), Vec::new());
            for d in targets.deltas(t).filter(|d| range.contains(&d.vertex)) {
                at.push(d.vertex - range.start);
                pos.push(d.position);
                nrm.push(d.normal.unwrap_or([0.0; 3]));
            }
            json::mesh::MorphTarget {
                positions: Some(w.sparse_vec3(p.vertex_count, &at, &pos, true)),
                normals: targets
                    .has_normals()
                    .then(|| w.sparse_vec3(p.vertex_count, &at, &nrm, false)),
                tangents: None,
            }
        })
        .collect()
}

/// `mesh.extras.targetNames`, where the instance has names.
fn target_names(set: &super::morph::MorphSet) -> json::Extras {
    if set.target_names.is_empty() {
        return Default::default();
    }
    serde_json::value::to_raw_value(&serde_json::json!({ "targetNames": set.target_names })).ok()
}

/// One clip as a glTF animation: joint channels on the joint nodes, weight
/// channels on the node of the instance whose targets they drive
/// (`morph_nodes`: first target → node). glTF requires at least one
/// channel, so a clip with none is not written.
fn write_clip(w: &mut Writer, clip: &crate::skin::clip::Clip, morph_nodes: &[(usize, u32)]) {
    let mut channels = Vec::new();
    let mut samplers = Vec::new();
    let interpolation = |i: Interpolation| match i {
        Interpolation::Linear => json::animation::Interpolation::Linear,
        Interpolation::Step => json::animation::Interpolation::Step,
        Interpolation::CubicSpline => json::animation::Interpolation::CubicSpline,
    };
    let mut push = |w: &mut Writer, times: &[f32], output, interp, node: u32, path| {
        let input = w.floats(times, Type::Scalar, 1, true, None);
        samplers.push(json::animation::Sampler {
            extensions: None,
            extras: Default::default(),
            input,
            interpolation: Checked::Valid(interp),
            output,
        });
        channels.push(json::animation::Channel {
            sampler: json::Index::new(samplers.len() as u32 - 1),
            target: json::animation::Target {
                extensions: None,
                extras: Default::default(),
                node: json::Index::new(node),
                path: Checked::Valid(path),
            },
            extensions: None,
            extras: Default::default(),
        });
    };
    for ch in clip.channels() {
        let (ty, per, path) = match ch.property() {
            Property::Translation => (Type::Vec3, 3, json::animation::Property::Translation),
            Property::Rotation => (Type::Vec4, 4, json::animation::Property::Rotation),
            Property::Scale => (Type::Vec3, 3, json::animation::Property::Scale),
        };
        let output = w.floats(ch.values(), ty, per, false, None);
        let node = ch.joint().get() as u32;
        push(
            w,
            ch.times(),
            output,
            interpolation(ch.interpolation()),
            node,
            path,
        );
    }
    for ch in clip.weight_channels() {
        let Some(&(_, node)) = morph_nodes
            .iter()
            .find(|(first, _)| *first == ch.targets().0)
        else {
            continue;
        };
        let output = w.floats(ch.values(), Type::Scalar, 1, false, None);
        let path = json::animation::Property::MorphTargetWeights;
        push(
            w,
            ch.times(),
            output,
            interpolation(ch.interpolation()),
            node,
            path,
        );
    }
    if channels.is_empty() {
        return;
    }
    w.root.animations.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        channels,
        name: Some(clip.name().to_owned()),
        samplers,
    });
}
