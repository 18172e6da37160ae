//! glTF 2.0 → [`Rig`]. Parse, don't validate: every size, index and type is
//! checked before any data is read, so a `Rig` that exists is sound.
//!
//! ## What is accepted
//! - GLB, or glTF JSON whose buffers and images are all `data:` URIs.
//!   Import never touches the filesystem or the network; any other URI is an
//!   error that says how to fix the upload.
//! - The default scene (or scene 0; or, with no scene at all, every root
//!   node, with a warning). World transforms follow the spec: a node's
//!   `matrix` or TRS, through every ancestor, joint or not.
//!
//! ## The rig's vertex order
//! Mesh nodes in ascending node index; within a node, primitives in order;
//! within a primitive, vertices in accessor order. Every output (REST,
//! WebSocket, CLI) uses this order.
//!
//! ## Which meshes deform
//! - A node with a mesh and a skin joins the deformable mesh. Per the spec
//!   its own transform does not apply: vertices are skinned from mesh space
//!   by `Σ wᵢ · (world(jointᵢ) · IBMᵢ)`.
//! - A node with a mesh but no skin, below a joint, moves rigidly with its
//!   node (a sword in a hand): its vertices are bound to that node.
//! - Any other mesh node is static scenery and is left out, with a warning.
//!
//! ## Skins
//! The skeleton is the union of all skins' joints and their ancestors, in
//! depth-first order from the scene roots. Missing inverse bind matrices
//! are the identity. Every `JOINTS_n`/`WEIGHTS_n` set is read (u8 or u16
//! joints; f32, normalised u8 or normalised u16 weights). Weights are divided
//! by their sum, as three.js does; the count of vertices whose sum was not 1
//! is a warning. A vertex whose weights are all zero is bound rigidly to the
//! skin's root joint, with a warning (three.js binds it to the joint in its
//! first slot instead).
//!
//! ## Animations
//! Each animation becomes a clip named from the file, or `animation_<i>`.
//! Channels on non-joint ancestors count, because they move the joints
//! below. Morph-target weight channels are ignored with a warning; morph
//! targets themselves are applied at their default weights before skinning.
//! Non-triangle primitives are skipped with a warning.

use std::collections::HashMap;
use std::panic::{AssertUnwindSafe, catch_unwind};

use base64::Engine;
use glam::{Mat3, Mat4, Quat, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::util::ReadOutputs;
use gltf::json;
use thiserror::Error;

use super::{Image, MaterialSet, Primitive, Rig, glb};
use crate::skin::bindings::InfluencesBuilder;
use crate::skin::clip::{Channel, Clip, Interpolation, Property};
use crate::skin::skeleton::{JointDesc, Transform};
use crate::skin::{Cancel, Skeleton, SkinError, SkinnedMesh};

/// Import limits. Every limit error names the limit it hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImportLimits {
    /// Vertices in the deformable mesh, over all primitives.
    pub vertices: usize,
    /// Joints in the skeleton (skin joints and their ancestors).
    pub joints: usize,
    /// Non-zero influences on one vertex.
    pub influences: usize,
    /// Nodes in the file.
    pub nodes: usize,
    /// Depth of the node hierarchy (a root alone is 1).
    pub depth: usize,
}

impl Default for ImportLimits {
    /// 4M vertices (48 MiB of positions), 1,024 joints (four times the
    /// largest production character rigs), 16 influences (four
    /// `JOINTS_n` sets), 65,536 nodes, depth 256: generous for any
    /// real-time asset, small enough that a hostile file cannot exhaust
    /// memory or recursion.
    fn default() -> Self {
        Self {
            vertices: 4 * 1024 * 1024,
            joints: 1024,
            influences: 16,
            nodes: 65_536,
            depth: 256,
        }
    }
}

/// Why a file was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ImportError {
    /// The GLB container is broken.
    #[error(transparent)]
    Container(#[from] super::glb::GlbError),
    /// The JSON does not parse, or is not glTF.
    #[error("invalid glTF JSON: {0}")]
    Json(String),
    /// glTF schema validation failed (indices out of range and the like).
    #[error("invalid glTF: {0}")]
    Invalid(String),
    /// A buffer or image refers to something outside the upload.
    #[error(
        "{what} {index} refers to {kind} \"{uri}\"; upload a GLB or embed the {what}s as data: URIs"
    )]
    ExternalUri {
        /// `"buffer"` or `"image"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// `"external file"`, `"a file:// URI"`, `"a path outside the upload"`, ...
        kind: &'static str,
        /// The URI as given.
        uri: String,
    },
    /// A `data:` URI cannot be decoded.
    #[error("{what} {index}: bad data URI: {reason}")]
    DataUri {
        /// `"buffer"` or `"image"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// A buffer view or accessor does not fit its data, or has the wrong type.
    #[error("{what} {index}: {reason}")]
    Layout {
        /// `"accessor"`, `"buffer view"`, `"buffer"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// The node hierarchy is not a forest.
    #[error("node hierarchy: {0}")]
    Hierarchy(String),
    /// A skin, mesh or animation is inconsistent.
    #[error("{0}")]
    Content(String),
    /// A configured limit was exceeded.
    #[error("the rig has {value} {limit}, over the limit of {max} (limit \"{limit}\")")]
    Limit {
        /// The limit's name: `vertices`, `joints`, `influences`, `nodes`,
        /// `depth`, `accessor elements`, `decoded accessor bytes`,
        /// `decoded animation bytes`, `image bytes`.
        limit: &'static str,
        /// The value found.
        value: usize,
        /// The limit.
        max: usize,
    },
    /// An extension the file requires is not supported.
    #[error("the file requires extension {0}, which skinwire does not support")]
    UnsupportedExtension(String),
    /// The core refused the skeleton, weights or clips.
    #[error(transparent)]
    Skin(#[from] SkinError),
    /// The caller stopped the import (its request's deadline passed).
    #[error(transparent)]
    Cancelled(#[from] crate::skin::Cancelled),
    /// The parser failed in a way the checks above did not foresee.
    #[error("the glTF parser failed on this file: {0}")]
    Internal(String),
}

/// Extensions whose data skinwire can carry without interpreting it.
const CARRIED_EXTENSIONS: &[&str] = &[
    "KHR_materials_emissive_strength",
    "KHR_materials_ior",
    "KHR_materials_specular",
    "KHR_materials_transmission",
    "KHR_materials_unlit",
    "KHR_texture_transform",
];

/// Imports a rig from GLB or self-contained glTF JSON bytes.
///
/// Untrusted input cannot crash the caller: a panic inside the glTF parser
/// is caught and reported as [`ImportError::Internal`].
pub fn import(bytes: &[u8], limits: &ImportLimits) -> Result<Rig, ImportError> {
    import_with(bytes, limits, &Cancel::never())
}

/// [`import`], stopped by `cancel` between primitives, vertices and
/// animation channels ([`ImportError::Cancelled`]).
pub fn import_with(
    bytes: &[u8],
    limits: &ImportLimits,
    cancel: &Cancel,
) -> Result<Rig, ImportError> {
    match catch_unwind(AssertUnwindSafe(|| import_checked(bytes, limits, cancel))) {
        Ok(result) => result,
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(ImportError::Internal(msg))
        }
    }
}

/// What gltf-json 1.4's validation misses or trips on, refused before it
/// runs: it indexes `accessors` by a primitive's POSITION before checking
/// that index (a panic inside the crate), and it never validates animation
/// channel targets, whose node index and path the `gltf` wrapper then
/// unwraps. Both were found by `fuzz/` (`tests/fixtures/fuzz/`); the
/// `catch_unwind` in [`import`] stays as the backstop for others.
fn check_before_validation(root: &json::Root) -> Result<(), ImportError> {
    use json::validation::Checked;
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let pos = Checked::Valid(json::mesh::Semantic::Positions);
            if let Some(a) = prim.attributes.get(&pos)
                && a.value() >= root.accessors.len()
            {
                return Err(ImportError::Invalid(format!(
                    "meshes[{m}].primitives[{p}].attributes.POSITION: accessor {} does not exist ({} accessors)",
                    a.value(),
                    root.accessors.len()
                )));
            }
        }
    }
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            if ch.target.node.value() >= root.nodes.len() {
                return Err(ImportError::Invalid(format!(
                    "animations[{a}].channels[{c}].target.node: node {} does not exist ({} nodes)",
                    ch.target.node.value(),
                    root.nodes.len()
                )));
            }
            if matches!(ch.target.path, Checked::Invalid) {
                return Err(ImportError::Invalid(format!(
                    "animations[{a}].channels[{c}].target.path: not one of translation, rotation, scale, weights"
                )));
            }
        }
    }
    Ok(())
}

fn layout(what: &'static str, index: usize, reason: impl Into<String>) -> ImportError {
    ImportError::Layout {
        what,
        index,
        reason: reason.into(),
    }
}

fn import_checked(
    bytes: &[u8],
    limits: &ImportLimits,
    cancel: &Cancel,
) -> Result<Rig, ImportError> {
    let (json_bytes, bin) = if bytes.starts_with(glb::MAGIC) {
        let chunks = glb::split(bytes)?;
        (chunks.json, chunks.bin)
    } else {
        let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
        if first != Some(&b'{') {
            return Err(ImportError::Json(
                "the body is neither a GLB (magic \"glTF\") nor a JSON object".into(),
            ));
        }
        (bytes, None)
    };
    let root: json::Root =
        json::deserialize::from_slice(json_bytes).map_err(|e| ImportError::Json(e.to_string()))?;
    if root.nodes.len() > limits.nodes {
        return Err(ImportError::Limit {
            limit: "nodes",
            value: root.nodes.len(),
            max: limits.nodes,
        });
    }
    for ext in &root.extensions_required {
        if !CARRIED_EXTENSIONS.contains(&ext.as_str()) {
            return Err(ImportError::UnsupportedExtension(ext.clone()));
        }
    }
    check_before_validation(&root)?;
    let doc = gltf::Document::from_json(root).map_err(|e| ImportError::Invalid(e.to_string()))?;
    let buffers = load_buffers(&doc, bin)?;
    check_views(&doc, &buffers)?;
    check_accessors(&doc, &buffers, limits, bytes.len())?;
    let images = load_images(&doc, &buffers, bytes.len())?;
    let graph = Graph::build(&doc, limits)?;
    Builder {
        doc: &doc,
        buffers: &buffers,
        graph: &graph,
        limits,
        warnings: Vec::new(),
        decoded_budget: decoded_budget(bytes.len()),
        cancel,
    }
    .build(images)
}

/// Decodes one `data:` URI.
fn decode_data_uri(
    uri: &str,
    what: &'static str,
    index: usize,
) -> Result<(Option<String>, Vec<u8>), ImportError> {
    let bad = |reason: &str| ImportError::DataUri {
        what,
        index,
        reason: reason.into(),
    };
    let rest = &uri[5..];
    let comma = rest
        .find(',')
        .ok_or_else(|| bad("no ',' separates the header from the data"))?;
    let (header, data) = (&rest[..comma], &rest[comma + 1..]);
    let Some(media) = header.strip_suffix(";base64") else {
        return Err(bad("only base64 data URIs are supported"));
    };
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(data.trim())
        .map_err(|e| bad(&format!("invalid base64: {e}")))?;
    let media = (!media.is_empty()).then(|| media.to_owned());
    Ok((media, bytes))
}

fn classify_external(uri: &str) -> &'static str {
    let lower = uri.to_ascii_lowercase();
    if lower.starts_with("file:") {
        "a file:// URI"
    } else if uri.starts_with('/') || uri.split(['/', '\\']).any(|seg| seg == "..") {
        "a path outside the upload"
    } else if lower.contains("://") {
        "a network URI"
    } else {
        "external file"
    }
}

fn load_buffers(doc: &gltf::Document, bin: Option<&[u8]>) -> Result<Vec<Vec<u8>>, ImportError> {
    let mut out = Vec::new();
    for buffer in doc.buffers() {
        let i = buffer.index();
        let data = match buffer.source() {
            // Only the first buffer may be the BIN chunk (glTF §4.4.3.3):
            // each other one would be another copy of it.
            gltf::buffer::Source::Bin if i > 0 => {
                return Err(layout(
                    "buffer",
                    i,
                    "has no URI; only buffer 0 may refer to the GLB BIN chunk",
                ));
            }
            gltf::buffer::Source::Bin => match bin {
                Some(b) => b.to_vec(),
                None => {
                    return Err(layout(
                        "buffer",
                        i,
                        "has no URI, but the file has no GLB BIN chunk",
                    ));
                }
            },
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                decode_data_uri(uri, "buffer", i)?.1
            }
            gltf::buffer::Source::Uri(uri) => {
                return Err(ImportError::ExternalUri {
                    what: "buffer",
                    index: i,
                    kind: classify_external(uri),
                    uri: uri.to_owned(),
                });
            }
        };
        if data.len() < buffer.length() {
            return Err(layout(
                "buffer",
                i,
                format!(
                    "declares {} bytes but holds {}",
                    buffer.length(),
                    data.len()
                ),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

fn check_views(doc: &gltf::Document, buffers: &[Vec<u8>]) -> Result<(), ImportError> {
    for view in doc.views() {
        let i = view.index();
        let buf = view.buffer();
        let end = (view.offset() as u64) + (view.length() as u64);
        if end > buf.length() as u64 || end > buffers[buf.index()].len() as u64 {
            return Err(layout(
                "buffer view",
                i,
                format!(
                    "bytes {}..{end} lie past the end of buffer {} ({} bytes)",
                    view.offset(),
                    buf.index(),
                    buf.length()
                ),
            ));
        }
        if let Some(stride) = view.stride()
            && !(4..=252).contains(&stride)
        {
            return Err(layout(
                "buffer view",
                i,
                format!("byteStride {stride} is outside 4..=252"),
            ));
        }
    }
    Ok(())
}

/// What a file may decode to beyond four times its bytes: accessors
/// without a buffer view (zeros, or a few sparse values) cost nothing to
/// send, so what they decode to is bounded by this alone. 1 MiB: 87k
/// vertices of positions. It was 64 MiB, and a 1,267-byte file decoded to
/// a 4,194,297-vertex rig (issue 24, finding 3).
pub const DECODE_ALLOWANCE: u64 = 1 << 20;

/// Bytes the accessors of a file may decode to, in all and counting every
/// use (an accessor read by several primitives, a mesh instanced by
/// several nodes, counts each time): what its data can hold, four times
/// over (normalised integers widen to f32), plus [`DECODE_ALLOWANCE`].
/// Everything a rig holds is proportional to what it decodes, so a rig's
/// memory is bounded by the bytes sent plus a fixed amount.
pub fn decoded_budget(input_len: usize) -> u64 {
    DECODE_ALLOWANCE + 4 * input_len as u64
}

/// Bytes `acc` decodes to when read once: at least 4 bytes a component
/// (integers widen to f32 or u32).
fn decoded_bytes(acc: &gltf::Accessor) -> u64 {
    acc.count() as u64 * (acc.size() as u64).max(4 * acc.dimensions().multiplicity() as u64)
}

/// Bytes reading primitive `p` decodes: its attributes, indices and morph
/// targets, each as often as it is read.
fn primitive_decoded_bytes(p: &gltf::Primitive) -> u64 {
    let attributes: u64 = p.attributes().map(|(_, a)| decoded_bytes(&a)).sum();
    let indices = p.indices().map_or(0, |a| decoded_bytes(&a));
    let targets: u64 = p
        .morph_targets()
        .map(|t| {
            [t.positions(), t.normals(), t.tangents()]
                .into_iter()
                .flatten()
                .map(|a| decoded_bytes(&a))
                .sum::<u64>()
        })
        .sum();
    attributes + indices + targets
}

fn check_accessors(
    doc: &gltf::Document,
    buffers: &[Vec<u8>],
    limits: &ImportLimits,
    input_len: usize,
) -> Result<(), ImportError> {
    for acc in doc.accessors() {
        let i = acc.index();
        let count = acc.count() as u64;
        let comp = acc.data_type().size() as u64;
        let elem = acc.size() as u64;
        if let Some(view) = acc.view() {
            let offset = acc.offset() as u64;
            let stride = view.stride().map_or(elem, |s| s as u64);
            if !offset.is_multiple_of(comp) {
                return Err(layout(
                    "accessor",
                    i,
                    format!("byteOffset {offset} is not a multiple of its component size {comp}"),
                ));
            }
            if stride < elem || !stride.is_multiple_of(comp) {
                return Err(layout(
                    "accessor",
                    i,
                    format!("byte stride {stride} does not fit elements of {elem} bytes"),
                ));
            }
            if count > 0 {
                let need = offset + stride * (count - 1) + elem;
                if need > view.length() as u64 {
                    return Err(layout(
                        "accessor",
                        i,
                        format!(
                            "{count} elements need {need} bytes, but buffer view {} has {}",
                            view.index(),
                            view.length()
                        ),
                    ));
                }
            }
        }
        // An accessor without a buffer view is all zeros (spec §3.6.2.3),
        // plus its sparse values if any: nothing to bound here.
        if let Some(sparse) = acc.sparse() {
            let n = sparse.count() as u64;
            if n == 0 {
                return Err(layout(
                    "accessor",
                    i,
                    "sparse.count is 0; it must be at least 1",
                ));
            }
            if n > count {
                return Err(layout(
                    "accessor",
                    i,
                    format!("sparse.count {n} exceeds the accessor count {count}"),
                ));
            }
            let idx = sparse.indices();
            let isize = match idx.index_type() {
                gltf::accessor::sparse::IndexType::U8 => 1u64,
                gltf::accessor::sparse::IndexType::U16 => 2,
                gltf::accessor::sparse::IndexType::U32 => 4,
            };
            let iview = idx.view();
            if idx.offset() as u64 + n * isize > iview.length() as u64 {
                return Err(layout(
                    "accessor",
                    i,
                    "sparse indices lie past their buffer view",
                ));
            }
            let vview = sparse.values().view();
            if sparse.values().offset() as u64 + n * elem > vview.length() as u64 {
                return Err(layout(
                    "accessor",
                    i,
                    "sparse values lie past their buffer view",
                ));
            }
            // Every sparse index must address an element.
            let data = &buffers[iview.buffer().index()];
            let base = iview.offset() + idx.offset();
            for k in 0..n as usize {
                let at = base + k * isize as usize;
                let v = match isize {
                    1 => data[at] as u64,
                    2 => u16::from_le_bytes([data[at], data[at + 1]]) as u64,
                    _ => u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])
                        as u64,
                };
                if v >= count {
                    return Err(layout(
                        "accessor",
                        i,
                        format!("sparse index {v} is out of range (count {count})"),
                    ));
                }
            }
        }
    }
    // Bounded before anything is read: a 1 KB file once declared a
    // view-less accessor of 2e9 elements and decoded 8 GB.
    let budget = decoded_budget(input_len);
    // Three times as many elements as the most vertices a rig may have (at
    // least the default limit, so that a lower vertex limit is still the
    // one named): an index accessor has three per triangle, and a rig that
    // `subdivide` makes has twice as many triangles as vertices. What they
    // decode to is bounded by the budget below anyway.
    let max_elements = 3 * limits.vertices.max(ImportLimits::default().vertices);
    let mut decoded = 0u64;
    for acc in doc.accessors() {
        let count = acc.count() as u64;
        if count > max_elements as u64 {
            return Err(ImportError::Limit {
                limit: "accessor elements",
                value: acc.count(),
                max: max_elements,
            });
        }
        decoded += decoded_bytes(&acc);
        if decoded > budget {
            return Err(ImportError::Limit {
                limit: "decoded accessor bytes",
                value: usize::try_from(decoded).unwrap_or(usize::MAX),
                max: usize::try_from(budget).unwrap_or(usize::MAX),
            });
        }
    }
    Ok(())
}

fn load_images(
    doc: &gltf::Document,
    buffers: &[Vec<u8>],
    input_len: usize,
) -> Result<Vec<Image>, ImportError> {
    let mut out = Vec::new();
    // Images that name the same buffer view again would each copy it: all
    // of them together may hold no more than the upload did.
    let mut total = 0usize;
    for image in doc.images() {
        let i = image.index();
        let view_len = match image.source() {
            gltf::image::Source::View { view, .. } => view.length(),
            _ => 0,
        };
        total = total.saturating_add(view_len);
        if total > input_len {
            return Err(ImportError::Limit {
                limit: "image bytes",
                value: total,
                max: input_len,
            });
        }
        let (mime, bytes) = match image.source() {
            gltf::image::Source::View { view, mime_type } => {
                let data = &buffers[view.buffer().index()];
                (
                    Some(mime_type.to_owned()),
                    data[view.offset()..view.offset() + view.length()].to_vec(),
                )
            }
            gltf::image::Source::Uri { uri, mime_type } if uri.starts_with("data:") => {
                let (media, bytes) = decode_data_uri(uri, "image", i)?;
                (mime_type.map(str::to_owned).or(media), bytes)
            }
            gltf::image::Source::Uri { uri, .. } => {
                return Err(ImportError::ExternalUri {
                    what: "image",
                    index: i,
                    kind: classify_external(uri),
                    uri: uri.to_owned(),
                });
            }
        };
        let mime = mime.unwrap_or_else(|| sniff_mime(&bytes).to_owned());
        out.push(Image {
            name: image.name().map(str::to_owned),
            mime,
            bytes,
        });
    }
    Ok(out)
}

fn sniff_mime(bytes: &[u8]) -> &'static str {
    if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        "image/png"
    } else {
        "image/jpeg"
    }
}

/// The node forest, checked: one parent each, no cycles, bounded depth.
struct Graph {
    parent: Vec<Option<usize>>,
    roots: Vec<usize>,
    in_scene: Vec<bool>,
    /// Rest world matrix of every node in the scene.
    world: Vec<Mat4>,
}

impl Graph {
    fn build(doc: &gltf::Document, limits: &ImportLimits) -> Result<Self, ImportError> {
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

    fn has_ancestor_in(&self, node: usize, set: &[bool]) -> bool {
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

/// What step 1 finds: which nodes are skin joints, and their inverse bind
/// matrices.
struct SkinJoints {
    is_joint: Vec<bool>,
    ibm: HashMap<usize, Mat4>,
}

/// What step 3 makes: the skeleton, the node index of each joint, and the
/// joint of each node (if it is one).
struct Bones {
    skeleton: Skeleton,
    order: Vec<usize>,
    joint_of: Vec<Option<usize>>,
}

/// How a mesh node is bound.
enum MeshNode {
    /// By skin `0`.
    Skinned(usize),
    /// Rigidly, to the joint it is (or hangs under).
    Rigid,
}

struct Builder<'a> {
    doc: &'a gltf::Document,
    buffers: &'a [Vec<u8>],
    graph: &'a Graph,
    limits: &'a ImportLimits,
    warnings: Vec<String>,
    /// [`decoded_budget`] of the upload.
    decoded_budget: u64,
    /// Looked at between primitives, vertices and channels.
    cancel: &'a Cancel,
}

/// Checks an attribute accessor's type before it is read (the gltf crate's
/// readers assume the spec's types and panic on others).
fn expect_type(
    acc: &gltf::Accessor,
    what: &str,
    dims: Dimensions,
    types: &[DataType],
    normalized_ints: bool,
) -> Result<(), ImportError> {
    let dt = acc.data_type();
    let ok_type =
        types.contains(&dt) && (dt == DataType::F32 || !normalized_ints || acc.normalized());
    if acc.dimensions() != dims || !ok_type {
        return Err(layout(
            "accessor",
            acc.index(),
            format!(
                "used as {what}, but is {:?} of {:?}{}",
                acc.dimensions(),
                dt,
                if acc.normalized() {
                    " (normalized)"
                } else {
                    ""
                }
            ),
        ));
    }
    Ok(())
}

impl<'a> Builder<'a> {
    fn data(&self) -> impl Clone + Fn(gltf::Buffer<'_>) -> Option<&'a [u8]> + 'a {
        let buffers = self.buffers;
        move |b: gltf::Buffer<'_>| buffers.get(b.index()).map(Vec::as_slice)
    }

    /// The rig, in the steps the methods below take: skin joints, mesh
    /// nodes, skeleton, vertices, then clips and materials.
    fn build(mut self, images: Vec<Image>) -> Result<Rig, ImportError> {
        let doc = self.doc;
        let nodes: Vec<gltf::Node> = doc.nodes().collect();
        let joints = self.skin_joints(&nodes)?;
        let mesh_nodes = self.mesh_nodes(&nodes, &joints.is_joint)?;
        let Bones {
            skeleton,
            order,
            joint_of,
        } = self.skeleton(&nodes, &joints, &mesh_nodes)?;
        let (mesh, primitives) = self.vertices(&nodes, &mesh_nodes, skeleton, &joint_of)?;
        let clips = self.read_clips(&joint_of, mesh.skeleton())?;
        let json = doc.as_json();
        let materials = MaterialSet {
            materials: json.materials.clone(),
            textures: json.textures.clone(),
            samplers: json.samplers.clone(),
            images,
            extensions_used: json
                .extensions_used
                .iter()
                .filter(|e| CARRIED_EXTENSIONS.contains(&e.as_str()))
                .cloned()
                .collect(),
        };
        Ok(Rig {
            mesh,
            clips,
            joint_nodes: order,
            primitives,
            materials,
            warnings: self.warnings,
        })
    }

    /// Step 1: the joints of the skins that scene meshes use, and their
    /// inverse bind matrices (one per joint node, the same in every skin).
    fn skin_joints(&self, nodes: &[gltf::Node]) -> Result<SkinJoints, ImportError> {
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
    fn mesh_nodes(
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
                None => self.warnings.push(format!(
                    "mesh node {i} has no skin and no joint above it, so nothing moves it; it is left out"
                )),
            }
        }
        if mesh_nodes.is_empty() {
            return Err(ImportError::Content(
                "the scene has no skinned mesh (no node with both a mesh and a skin, nor a mesh under a joint)".into(),
            ));
        }

        Ok(mesh_nodes)
    }

    /// Step 3: the skeleton: skin joints, rigid mesh nodes and all their
    /// ancestors, depth-first from the scene roots (parents first).
    fn skeleton(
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
    fn vertices(
        &mut self,
        nodes: &[gltf::Node],
        mesh_nodes: &[(usize, MeshNode)],
        skeleton: Skeleton,
        joint_of: &[Option<usize>],
    ) -> Result<(SkinnedMesh, Vec<Primitive>), ImportError> {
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
        for (node_index, kind) in mesh_nodes {
            let node = &nodes[*node_index];
            let mesh = node.mesh().expect("mesh nodes have meshes");
            let morph_weights: Vec<f32> = node
                .weights()
                .or_else(|| mesh.weights())
                .map(<[f32]>::to_vec)
                .unwrap_or_default();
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
                } = self.read_primitive(&mesh, &prim, &morph_weights)?;
                let vcount = pos.len();
                let mut nrm = match nrm {
                    Some(n) => n,
                    None => {
                        computed_normals += 1;
                        vertex_normals(&pos, &indices)
                    }
                };
                match kind {
                    MeshNode::Rigid => {
                        // Bind space for a rigid mesh is its node's rest world space.
                        let a = graph.world[*node_index];
                        let na = Mat3::from_mat4(a).inverse().transpose();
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
        Ok((mesh, primitives))
    }

    /// One triangle primitive's arrays as stored, its morph targets applied
    /// at their default weights: positions, normals if it has them,
    /// texture coordinates, extra attributes and indices, each checked
    /// against the accessor rules and the vertex count.
    fn read_primitive(
        &mut self,
        mesh: &gltf::Mesh,
        prim: &gltf::Primitive,
        morph_weights: &[f32],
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
        let mut pos: Vec<[f32; 3]> = reader
            .read_positions()
            .map(Iterator::collect)
            .unwrap_or_else(|| vec![[0.0; 3]; pos_acc.count()]);
        let vcount = pos.len();
        self.cancel.check()?;
        let mut nrm: Option<Vec<[f32; 3]>> = match prim.get(&gltf::Semantic::Normals) {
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
        // Morph targets at their default weights, before skinning.
        let mut morphed = false;
        for (t, target) in reader.read_morph_targets().enumerate() {
            let w = morph_weights.get(t).copied().unwrap_or(0.0);
            if w == 0.0 {
                continue;
            }
            let (dp, dn, _) = target;
            if let Some(dp) = dp {
                for (p, d) in pos.iter_mut().zip(dp) {
                    for c in 0..3 {
                        p[c] += w * d[c];
                    }
                }
            }
            if let (Some(dn), Some(nrm)) = (dn, nrm.as_mut()) {
                for (p, d) in nrm.iter_mut().zip(dn) {
                    for c in 0..3 {
                        p[c] += w * d[c];
                    }
                }
            }
            morphed = true;
        }
        if morphed {
            self.warnings.push(format!(
                "mesh {} primitive {}: morph targets applied at their default weights before skinning",
                mesh.index(),
                prim.index()
            ));
        }
        Ok(PrimitiveData {
            pos,
            nrm,
            texcoords,
            attributes,
            indices,
        })
    }

    /// A skinned primitive's influences: its `JOINTS_n`/`WEIGHTS_n` sets,
    /// mapped from the skin's joint indices to the skeleton's, bounded by
    /// the influence limit; a vertex whose weights are all zero follows the
    /// skin's root. Returns how many did.
    #[allow(clippy::too_many_arguments)]
    fn skin_weights(
        &mut self,
        skin: &gltf::Skin,
        (s, mesh): (usize, usize),
        prim: &gltf::Primitive,
        vcount: usize,
        joint_of: &[Option<usize>],
        influences: &mut InfluencesBuilder,
        list: &mut Vec<(usize, f32)>,
    ) -> Result<usize, ImportError> {
        let graph = self.graph;
        let mut zero_weight = 0;
        let map: Vec<usize> = skin
            .joints()
            .map(|j| joint_of[j.index()].expect("skin joints are in the skeleton"))
            .collect();
        let root = skin_root(skin, graph, &map, joint_of);
        let sets = self.read_weight_sets(prim, vcount)?;
        if sets.is_empty() {
            return Err(ImportError::Content(format!(
                "mesh {} primitive {} has a skin but no JOINTS_0/WEIGHTS_0",
                mesh,
                prim.index()
            )));
        }
        for v in 0..vcount {
            self.cancel.every(v)?;
            list.clear();
            for (joints, weights) in &sets {
                for c in 0..4 {
                    let (j, w) = (joints[v][c] as usize, weights[v][c]);
                    if j >= map.len() {
                        return Err(ImportError::Content(format!(
                            "mesh {} primitive {}: vertex {v} names joint {j}, but skin {s} has {} joints",
                            mesh,
                            prim.index(),
                            map.len()
                        )));
                    }
                    if w != 0.0 {
                        list.push((map[j], w));
                    }
                }
            }
            if list.len() > self.limits.influences {
                return Err(ImportError::Limit {
                    limit: "influences",
                    value: list.len(),
                    max: self.limits.influences,
                });
            }
            let sum: f32 = list.iter().map(|x| x.1).sum();
            if sum <= 0.0 && list.iter().all(|x| x.1 >= 0.0) {
                zero_weight += 1;
                list.clear();
                list.push((root, 1.0));
            }
            influences.push(list).map_err(|e| match e {
                SkinError::BadWeight { weight, .. } => ImportError::Content(format!(
                    "mesh {} primitive {}: vertex {v} has weight {weight}, which is not a finite, non-negative number",
                    mesh,
                    prim.index()
                )),
                other => ImportError::Skin(other),
            })?;
        }
        Ok(zero_weight)
    }

    /// `TEXCOORD_1`… and `COLOR_n` as floats, type-checked before they are
    /// read, at most [`super::MAX_EXTRA_ATTRIBUTES`] (the rest dropped with
    /// a warning).
    fn read_extra_attributes(
        &mut self,
        mesh: usize,
        prim: &gltf::Primitive<'_>,
        vcount: usize,
    ) -> Result<Vec<super::VertexAttribute>, ImportError> {
        use super::AttributeSemantic;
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
        if wanted.len() > super::MAX_EXTRA_ATTRIBUTES {
            self.warnings.push(format!(
                "mesh {} primitive {}: {} extra UV and colour sets; only the first {} are kept",
                mesh,
                prim.index(),
                wanted.len(),
                super::MAX_EXTRA_ATTRIBUTES
            ));
            wanted.truncate(super::MAX_EXTRA_ATTRIBUTES);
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
            out.push(super::VertexAttribute {
                semantic: sem,
                data,
            });
        }
        Ok(out)
    }

    /// Every `JOINTS_n`/`WEIGHTS_n` pair, as `[u16; 4]` and `[f32; 4]` rows.
    #[allow(clippy::type_complexity)]
    fn read_weight_sets(
        &self,
        prim: &gltf::Primitive,
        vcount: usize,
    ) -> Result<Vec<(Vec<[u16; 4]>, Vec<[f32; 4]>)>, ImportError> {
        let reader = prim.reader(self.data());
        let mut sets = Vec::new();
        for set in 0.. {
            let (Some(ja), Some(wa)) = (
                prim.get(&gltf::Semantic::Joints(set)),
                prim.get(&gltf::Semantic::Weights(set)),
            ) else {
                break;
            };
            expect_type(
                &ja,
                "JOINTS",
                Dimensions::Vec4,
                &[DataType::U8, DataType::U16],
                false,
            )?;
            expect_type(
                &wa,
                "WEIGHTS",
                Dimensions::Vec4,
                &[DataType::F32, DataType::U8, DataType::U16],
                true,
            )?;
            check_count(&ja, vcount, "JOINTS")?;
            check_count(&wa, vcount, "WEIGHTS")?;
            let joints: Vec<[u16; 4]> = reader
                .read_joints(set)
                .map(|j| j.into_u16().collect())
                .unwrap_or_else(|| vec![[0; 4]; vcount]);
            let weights: Vec<[f32; 4]> = reader
                .read_weights(set)
                .map(|w| w.into_f32().collect())
                .unwrap_or_else(|| vec![[0.0; 4]; vcount]);
            sets.push((joints, weights));
        }
        Ok(sets)
    }

    fn read_clips(
        &mut self,
        joint_of: &[Option<usize>],
        skeleton: &Skeleton,
    ) -> Result<Vec<Clip>, ImportError> {
        let mut clips = Vec::new();
        // Channels may name the same accessors again and again; the keys
        // they decode together are bounded like the accessors themselves.
        let budget = self.decoded_budget;
        let decoded: u64 = self
            .doc
            .animations()
            .flat_map(|a| a.channels())
            .map(|ch| {
                let (i, o) = (ch.sampler().input(), ch.sampler().output());
                4 * i.count() as u64 + 4 * o.count() as u64 * o.dimensions().multiplicity() as u64
            })
            .sum();
        if decoded > budget {
            return Err(ImportError::Limit {
                limit: "decoded animation bytes",
                value: usize::try_from(decoded).unwrap_or(usize::MAX),
                max: usize::try_from(budget).unwrap_or(usize::MAX),
            });
        }
        for anim in self.doc.animations() {
            let a = anim.index();
            let name = anim
                .name()
                .map_or_else(|| format!("animation_{a}"), str::to_owned);
            let mut channels = Vec::new();
            let mut skipped = 0;
            let mut morph = false;
            for (c, ch) in anim.channels().enumerate() {
                self.cancel.every(c)?;
                let node = ch.target().node().index();
                let Some(joint) = joint_of[node] else {
                    skipped += 1;
                    continue;
                };
                let property = match ch.target().property() {
                    gltf::animation::Property::Translation => Property::Translation,
                    gltf::animation::Property::Rotation => Property::Rotation,
                    gltf::animation::Property::Scale => Property::Scale,
                    gltf::animation::Property::MorphTargetWeights => {
                        morph = true;
                        continue;
                    }
                };
                let sampler = ch.sampler();
                let input = sampler.input();
                expect_type(
                    &input,
                    "animation input",
                    Dimensions::Scalar,
                    &[DataType::F32],
                    false,
                )?;
                let output = sampler.output();
                match property {
                    Property::Rotation => expect_type(
                        &output,
                        "rotation output",
                        Dimensions::Vec4,
                        &[
                            DataType::F32,
                            DataType::I8,
                            DataType::U8,
                            DataType::I16,
                            DataType::U16,
                        ],
                        true,
                    )?,
                    _ => expect_type(
                        &output,
                        "translation/scale output",
                        Dimensions::Vec3,
                        &[DataType::F32],
                        false,
                    )?,
                }
                let interpolation = match sampler.interpolation() {
                    gltf::animation::Interpolation::Linear => Interpolation::Linear,
                    gltf::animation::Interpolation::Step => Interpolation::Step,
                    gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
                };
                let reader = ch.reader(self.data());
                let times: Vec<f32> = reader
                    .read_inputs()
                    .map(Iterator::collect)
                    .unwrap_or_default();
                let values: Vec<f32> = match reader.read_outputs() {
                    Some(ReadOutputs::Translations(it)) => it.flatten().collect(),
                    Some(ReadOutputs::Scales(it)) => it.flatten().collect(),
                    Some(ReadOutputs::Rotations(r)) => r.into_f32().flatten().collect(),
                    Some(ReadOutputs::MorphTargetWeights(_)) | None => Vec::new(),
                };
                let channel = Channel::new(
                    skeleton.index(joint)?,
                    property,
                    interpolation,
                    times,
                    values,
                )
                .map_err(|e| {
                    ImportError::Content(format!("animation {a} (\"{name}\") channel {c}: {e}"))
                })?;
                channels.push(channel);
            }
            if skipped > 0 {
                self.warnings.push(format!(
                    "animation {a}: {skipped} channels target nodes that move no vertex; ignored"
                ));
            }
            if morph {
                self.warnings.push(format!(
                    "animation {a}: morph-target weight channels are ignored"
                ));
            }
            clips.push(Clip::new(name, channels));
        }
        Ok(clips)
    }
}

/// A triangle primitive's arrays, as read ([`Builder::read_primitive`]).
struct PrimitiveData {
    pos: Vec<[f32; 3]>,
    nrm: Option<Vec<[f32; 3]>>,
    texcoords: Option<Vec<[f32; 2]>>,
    attributes: Vec<crate::rig::VertexAttribute>,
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

fn check_count(acc: &gltf::Accessor, vcount: usize, what: &str) -> Result<(), ImportError> {
    if acc.count() != vcount {
        return Err(layout(
            "accessor",
            acc.index(),
            format!(
                "{what} has {} elements but POSITION has {vcount}",
                acc.count()
            ),
        ));
    }
    Ok(())
}

/// The skeleton joint a vertex with all-zero weights follows: the skin's
/// `skeleton` node if it is a joint, else the first skin joint whose parent
/// is not a joint of the skin.
fn skin_root(skin: &gltf::Skin, graph: &Graph, map: &[usize], joint_of: &[Option<usize>]) -> usize {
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
