//! The rig: what an imported glTF becomes. A [`Rig`] is a validated
//! skinned mesh (the core's [`SkinnedMesh`]), its clips, and what export
//! needs to write it back (primitives, UVs, materials, textures).

use gltf::json;
use serde::{Deserialize, Serialize};

use super::morph::{MorphSets, MorphSummary};

use crate::skin::SkinnedMesh;
use crate::skin::clip::Clip;

/// One triangle primitive of the source, and where its vertices sit in the
/// rig's vertex order.
#[derive(Debug, Clone, PartialEq)]
pub struct Primitive {
    /// The glTF node it came from.
    pub node: usize,
    /// The glTF mesh.
    pub mesh: usize,
    /// Its index within the mesh.
    pub index: usize,
    /// First vertex in the rig's order.
    pub first_vertex: usize,
    /// Number of vertices.
    pub vertex_count: usize,
    /// Triangle indices, relative to `first_vertex`.
    pub indices: Vec<u32>,
    /// `TEXCOORD_0`, if present.
    pub texcoords: Option<Vec<[f32; 2]>>,
    /// Further UV sets (`TEXCOORD_1`…) and vertex colours (`COLOR_n`), as
    /// floats, carried through to every export and interpolated by
    /// subdivision. At most [`MAX_EXTRA_ATTRIBUTES`], in semantic order.
    pub attributes: Vec<VertexAttribute>,
    /// Material index into [`MaterialSet::materials`].
    pub material: Option<usize>,
}

/// Extra attribute sets one primitive keeps; more are dropped with a
/// warning (glTF puts no bound on them, and each costs a vertex array).
pub const MAX_EXTRA_ATTRIBUTES: usize = 8;

/// Which glTF attribute a [`VertexAttribute`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum AttributeSemantic {
    /// `TEXCOORD_n`, n ≥ 1 (set 0 is [`Primitive::texcoords`]): two floats.
    TexCoord(u32),
    /// `COLOR_n`: RGBA, four floats in `[0, 1]` (RGB sources get alpha 1).
    Color(u32),
}

impl AttributeSemantic {
    /// The glTF attribute name, e.g. `COLOR_0`.
    pub fn name(self) -> String {
        match self {
            AttributeSemantic::TexCoord(n) => format!("TEXCOORD_{n}"),
            AttributeSemantic::Color(n) => format!("COLOR_{n}"),
        }
    }

    /// Floats per vertex.
    pub fn components(self) -> usize {
        match self {
            AttributeSemantic::TexCoord(_) => 2,
            AttributeSemantic::Color(_) => 4,
        }
    }
}

/// One extra per-vertex attribute of a primitive.
#[derive(Debug, Clone, PartialEq)]
pub struct VertexAttribute {
    /// Which attribute.
    pub semantic: AttributeSemantic,
    /// `components × vertex_count` floats.
    pub data: Vec<f32>,
}

/// An embedded image.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Its name in the source.
    pub name: Option<String>,
    /// `image/png` or `image/jpeg`.
    pub mime: String,
    /// The encoded image.
    pub bytes: Vec<u8>,
}

/// Materials, textures, samplers and images, carried through unchanged so
/// that a posed export looks like the source.
#[derive(Debug, Clone, Default)]
pub struct MaterialSet {
    /// Materials as in the source JSON.
    pub materials: Vec<json::Material>,
    /// Textures (sampler and image indices into the vectors here).
    pub textures: Vec<json::Texture>,
    /// Samplers.
    pub samplers: Vec<json::texture::Sampler>,
    /// Images, decoded from data URIs or buffer views.
    pub images: Vec<Image>,
    /// Extensions the materials use that are carried through.
    pub extensions_used: Vec<String>,
}

/// A validated, deformable rig.
#[derive(Debug, Clone)]
pub struct Rig {
    /// The skeleton, bind-space vertices and weights.
    pub mesh: SkinnedMesh,
    /// Keyframe clips, in the file's animation order.
    pub clips: Vec<Clip>,
    /// The glTF node of each skeleton joint.
    pub joint_nodes: Vec<usize>,
    /// Source primitives, in vertex order.
    pub primitives: Vec<Primitive>,
    /// Materials and textures.
    pub materials: MaterialSet,
    /// What import changed or left out.
    pub warnings: Vec<String>,
    /// The morphable mesh instances and their default weights (the
    /// targets' deltas are on `mesh`).
    pub morph: MorphSets,
}

/// How a request names a clip. The API's typed `name` and `index` never
/// mix: a clip named "1" is not clip 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClipSel<'a> {
    /// By name.
    Name(&'a str),
    /// By index.
    Index(usize),
    /// By name, else by a decimal index (the CLI's `--animation`).
    NameOrIndex(&'a str),
}

impl std::fmt::Display for ClipSel<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClipSel::Name(n) | ClipSel::NameOrIndex(n) => write!(f, "{n:?}"),
            ClipSel::Index(i) => write!(f, "with index {i}"),
        }
    }
}

/// A joint as the summary lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointSummary {
    /// Skeleton index, used by poses.
    pub index: usize,
    /// Name (the node's, or `node_<i>`).
    pub name: String,
    /// The glTF node.
    pub node: usize,
    /// Parent joint index.
    pub parent: Option<usize>,
}

/// A clip as the summary lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipSummary {
    /// Index, usable where names are missing or repeated.
    pub index: usize,
    /// Name.
    pub name: String,
    /// Seconds from first to last key.
    pub duration: f32,
    /// Time of the first key.
    pub start: f32,
}

/// What `skinwire inspect` prints and the API returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigSummary {
    /// Vertices, in the documented vertex order.
    pub vertex_count: usize,
    /// Triangles.
    pub triangle_count: usize,
    /// The most non-zero influences on one vertex.
    pub max_influences: usize,
    /// Whether the mesh carries normals (it always does after import).
    pub has_normals: bool,
    /// Joints.
    pub joints: Vec<JointSummary>,
    /// Clips.
    pub clips: Vec<ClipSummary>,
    /// Meshes with morph targets: their keys, target names, default weights
    /// (absent from summaries stored before morph targets: none).
    #[serde(default)]
    pub morph: Vec<MorphSummary>,
    /// Import warnings.
    pub warnings: Vec<String>,
}

impl Rig {
    /// Triangles over all primitives.
    pub fn triangle_count(&self) -> usize {
        self.primitives.iter().map(|p| p.indices.len() / 3).sum()
    }

    /// The summary.
    pub fn summary(&self) -> RigSummary {
        let skel = self.mesh.skeleton();
        RigSummary {
            vertex_count: self.mesh.vertex_count(),
            triangle_count: self.triangle_count(),
            max_influences: self.mesh.influences().max_influences(),
            has_normals: self.mesh.normals().is_some(),
            joints: skel
                .joints()
                .map(|j| JointSummary {
                    index: j.get(),
                    name: skel.name(j).to_owned(),
                    node: self.joint_nodes[j.get()],
                    parent: skel.parent(j).map(|p| p.get()),
                })
                .collect(),
            clips: self
                .clips
                .iter()
                .enumerate()
                .map(|(index, c)| ClipSummary {
                    index,
                    name: c.name().to_owned(),
                    duration: c.duration(),
                    start: c.start(),
                })
                .collect(),
            morph: self.morph.summary(),
            warnings: self.warnings.clone(),
        }
    }

    /// Finds a clip as `sel` says: by name, by index, or (the CLI's
    /// `--animation`) by name and else by a decimal index.
    pub fn select_clip(&self, sel: ClipSel<'_>) -> Option<(usize, &Clip)> {
        match sel {
            ClipSel::Name(n) => self.clips.iter().enumerate().find(|(_, c)| c.name() == n),
            ClipSel::Index(i) => self.clips.get(i).map(|c| (i, c)),
            ClipSel::NameOrIndex(k) => self.clip(k),
        }
    }

    /// Finds a clip by name, or by index written as a decimal string.
    pub fn clip(&self, key: &str) -> Option<(usize, &Clip)> {
        self.clips
            .iter()
            .enumerate()
            .find(|(_, c)| c.name() == key)
            .or_else(|| {
                key.parse::<usize>()
                    .ok()
                    .and_then(|i| self.clips.get(i).map(|c| (i, c)))
            })
    }

    /// Bytes held by the decoded rig, for the memory budget.
    pub fn heap_bytes(&self) -> usize {
        let prims: usize = self
            .primitives
            .iter()
            .map(|p| {
                p.indices.capacity() * 4
                    + p.texcoords.as_ref().map_or(0, |t| t.capacity() * 8)
                    + p.attributes
                        .iter()
                        .map(|a| a.data.capacity() * 4)
                        .sum::<usize>()
            })
            .sum();
        let clips: usize = self
            .clips
            .iter()
            .flat_map(|c| c.channels())
            .map(|ch| (ch.times().len() + ch.values().len()) * 4)
            .sum();
        let images: usize = self
            .materials
            .images
            .iter()
            .map(|i| i.bytes.capacity())
            .sum();
        self.mesh.heap_bytes() + prims + clips + images
    }
}
