//! The document: GLB or JSON bytes parsed into a `gltf::Document`, after
//! the checks its own validation lacks (node count, required extensions,
//! the indices gltf-json 1.4 reads before it checks them).

use gltf::json;

use super::error::ImportError;
use super::limits::ImportLimits;
use super::materials::CARRIED_EXTENSIONS;
use crate::rig::glb;

/// The glTF document in `bytes` (GLB, or JSON starting with `{`),
/// with its GLB BIN chunk if any: parsed, the node limit and required
/// extensions checked, then validated by gltf-json.
pub(super) fn read_document<'b>(
    bytes: &'b [u8],
    limits: &ImportLimits,
) -> Result<(gltf::Document, Option<&'b [u8]>), ImportError> {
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
    Ok((doc, bin))
}

/// What gltf-json 1.4's validation misses or trips on, refused before it
/// runs: it indexes `accessors` by a primitive's POSITION before checking
/// that index (a panic inside the crate), and it never validates animation
/// channel targets, whose node index and path the `gltf` wrapper then
/// unwraps. Both were found by `fuzz/` (`tests/fixtures/fuzz/`); the
/// `catch_unwind` in [`import`](crate::rig::import()) stays as the backstop
/// for others.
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
