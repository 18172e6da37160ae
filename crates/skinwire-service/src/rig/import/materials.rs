//! Materials and textures: the extensions skinwire carries without
//! interpreting them, the images (from buffer views or `data:` URIs), and
//! the [`MaterialSet`] that export writes back unchanged.

use super::buffers::{classify_external, decode_data_uri};
use super::error::ImportError;
use crate::rig::model::Image;
use crate::rig::model::MaterialSet;

/// Extensions whose data skinwire can carry without interpreting it.
pub(super) const CARRIED_EXTENSIONS: &[&str] = &[
    "KHR_materials_emissive_strength",
    "KHR_materials_ior",
    "KHR_materials_specular",
    "KHR_materials_transmission",
    "KHR_materials_unlit",
    "KHR_texture_transform",
];

/// Every image's bytes, from a buffer view or a `data:` URI, all of
/// them together no larger than the upload.
pub(super) fn load_images(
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

/// The materials, textures and samplers as in the source, with `images`
/// and the carried extensions the file uses.
pub(super) fn material_set(doc: &gltf::Document, images: Vec<Image>) -> MaterialSet {
    let json = doc.as_json();
    MaterialSet {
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
    }
}
