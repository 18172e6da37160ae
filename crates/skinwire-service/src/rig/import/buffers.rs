//! Buffers and buffer views: each buffer's bytes from the GLB BIN chunk
//! or a `data:` URI (any other URI is refused), and every view checked to
//! lie inside its buffer.

use base64::Engine;

use super::error::{ImportError, layout};

/// Decodes one `data:` URI.
pub(super) fn decode_data_uri(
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

/// What kind of place a URI that is not `data:` points to, for the error.
pub(super) fn classify_external(uri: &str) -> &'static str {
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

/// Every buffer's bytes, from the GLB BIN chunk or a `data:` URI.
pub(super) fn load_buffers(
    doc: &gltf::Document,
    bin: Option<&[u8]>,
) -> Result<Vec<Vec<u8>>, ImportError> {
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

/// Every buffer view lies inside its buffer, with a stride in `4..=252`.
pub(super) fn check_views(doc: &gltf::Document, buffers: &[Vec<u8>]) -> Result<(), ImportError> {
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
