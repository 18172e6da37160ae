//! The GLB container (glTF 2.0 §4.4): a 12-byte header, a JSON chunk and an
//! optional BIN chunk. Parsed here, rather than by the gltf crate, so that a
//! broken container gets an error that says exactly what is wrong.

/// Why a GLB container is broken; the message says exactly what is wrong
/// (wrapped by [`super::import::ImportError::Container`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct GlbError(pub String);

/// `glTF` in little-endian ASCII.
pub const MAGIC: &[u8; 4] = b"glTF";
const JSON: u32 = 0x4E4F_534A;
const BIN: u32 = 0x004E_4942;

/// The chunks of a GLB file.
#[derive(Debug)]
pub struct Chunks<'a> {
    /// The JSON chunk.
    pub json: &'a [u8],
    /// The BIN chunk, if present.
    pub bin: Option<&'a [u8]>,
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Splits a GLB into its chunks, checking every length against the data.
pub fn split(data: &[u8]) -> Result<Chunks<'_>, GlbError> {
    let bad = |msg: String| Err(GlbError(msg));
    if data.len() < 12 {
        return bad(format!(
            "truncated GLB: {} bytes, the header alone is 12",
            data.len()
        ));
    }
    if &data[..4] != MAGIC {
        return bad("not a GLB: the file does not start with the magic \"glTF\"".into());
    }
    let version = u32_at(data, 4);
    if version != 2 {
        return bad(format!("GLB version {version} is not supported (only 2)"));
    }
    let total = u32_at(data, 8) as usize;
    if total > data.len() {
        return bad(format!(
            "truncated GLB: the header says {total} bytes, the file has {}",
            data.len()
        ));
    }
    let data = &data[..total];
    let mut at = 12;
    let mut json = None;
    let mut bin = None;
    let mut index = 0;
    while at < data.len() {
        if data.len() - at < 8 {
            return bad(format!(
                "truncated GLB: chunk {index} header at byte {at} is cut off"
            ));
        }
        let len = u32_at(data, at) as usize;
        let kind = u32_at(data, at + 4);
        let start = at + 8;
        if len > data.len() - start {
            return bad(format!(
                "GLB chunk {index} claims {len} bytes at byte {start}, past the end of the file ({} bytes)",
                data.len()
            ));
        }
        let body = &data[start..start + len];
        match (index, kind) {
            (0, JSON) => json = Some(body),
            (0, _) => return bad("the first GLB chunk is not JSON".into()),
            (1, BIN) => bin = Some(body),
            // Unknown chunk types must be ignored (§4.4.3.1).
            _ => {}
        }
        at = start + len;
        index += 1;
    }
    match json {
        Some(json) => Ok(Chunks { json, bin }),
        None => bad("the GLB has no JSON chunk".into()),
    }
}

/// Writes a GLB: JSON padded with spaces and BIN with zeros to 4 bytes.
pub fn write(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let pad = |n: usize| (4 - n % 4) % 4;
    let json_len = json.len() + pad(json.len());
    let bin_len = bin.len() + pad(bin.len());
    let total = 12 + 8 + json_len + if bin.is_empty() { 0 } else { 8 + bin_len };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_len as u32).to_le_bytes());
    out.extend_from_slice(&JSON.to_le_bytes());
    out.extend_from_slice(json);
    out.resize(out.len() + pad(json.len()), b' ');
    if !bin.is_empty() {
        out.extend_from_slice(&(bin_len as u32).to_le_bytes());
        out.extend_from_slice(&BIN.to_le_bytes());
        out.extend_from_slice(bin);
        out.resize(out.len() + pad(bin.len()), 0);
    }
    out
}
