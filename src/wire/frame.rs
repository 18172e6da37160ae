//! Deformed vertices on the wire.
//!
//! ## `SKW1`, the binary frame (all little-endian)
//! | bytes | field |
//! |---|---|
//! | 0–3 | magic `SKW1` |
//! | 4–7 | u32 sequence number (0 outside streams) |
//! | 8–11 | u32 vertex count N |
//! | 12–15 | u32 flags: bit 0 positions present, bit 1 normals present |
//! | 16… | N×3 f32 positions, then N×3 f32 normals when bit 1 is set |
//!
//! Vertices are in the rig's vertex order (see [`crate::rig::import`]).

use serde::Serialize;

use crate::skin::Frame;

/// The frame magic.
pub const MAGIC: &[u8; 4] = b"SKW1";
/// Header length in bytes.
pub const HEADER_LEN: usize = 16;
/// Flag: positions follow the header.
pub const FLAG_POSITIONS: u32 = 1;
/// Flag: normals follow the positions.
pub const FLAG_NORMALS: u32 = 2;

/// Bytes of an encoded frame.
pub fn encoded_len(frame: &Frame) -> usize {
    HEADER_LEN + frame.vertex_count() * 12 * if frame.normals().is_some() { 2 } else { 1 }
}

/// A growable byte buffer a frame can be appended to.
pub trait Sink {
    /// Appends bytes.
    fn put(&mut self, bytes: &[u8]);
    /// Reserves room for `n` more bytes.
    fn reserve_more(&mut self, n: usize);
}

impl Sink for Vec<u8> {
    fn put(&mut self, bytes: &[u8]) {
        self.extend_from_slice(bytes);
    }
    fn reserve_more(&mut self, n: usize) {
        self.reserve(n);
    }
}

impl Sink for bytes::BytesMut {
    fn put(&mut self, bytes: &[u8]) {
        self.extend_from_slice(bytes);
    }
    fn reserve_more(&mut self, n: usize) {
        self.reserve(n);
    }
}

fn put_floats(out: &mut impl Sink, data: &[[f32; 3]]) {
    let flat: &[f32] = bytemuck::cast_slice(data);
    if cfg!(target_endian = "little") {
        out.put(bytemuck::cast_slice(flat));
    } else {
        for x in flat {
            out.put(&x.to_le_bytes());
        }
    }
}

/// Appends the `SKW1` encoding of `frame` to `out`. With room for
/// [`encoded_len`] bytes already reserved, this does not allocate.
pub fn encode(seq: u32, frame: &Frame, out: &mut impl Sink) {
    out.reserve_more(encoded_len(frame));
    let normals = frame.normals();
    let flags = FLAG_POSITIONS | if normals.is_some() { FLAG_NORMALS } else { 0 };
    out.put(MAGIC);
    out.put(&seq.to_le_bytes());
    out.put(&(frame.vertex_count() as u32).to_le_bytes());
    out.put(&flags.to_le_bytes());
    put_floats(out, frame.positions());
    if let Some(n) = normals {
        put_floats(out, n);
    }
}

/// A decoded `SKW1` frame (for clients, tests and the load generator).
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// Sequence number.
    pub seq: u32,
    /// Positions.
    pub positions: Vec<[f32; 3]>,
    /// Normals, if present.
    pub normals: Option<Vec<[f32; 3]>>,
}

/// Decodes one `SKW1` frame; `None` if it is malformed.
pub fn decode(bytes: &[u8]) -> Option<Decoded> {
    if bytes.len() < HEADER_LEN || &bytes[..4] != MAGIC {
        return None;
    }
    let u =
        |at: usize| u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let (seq, n, flags) = (u(4), u(8) as usize, u(12));
    let with_normals = flags & FLAG_NORMALS != 0;
    let need = HEADER_LEN + n.checked_mul(12)? * if with_normals { 2 } else { 1 };
    if bytes.len() != need {
        return None;
    }
    let read = |start: usize| -> Vec<[f32; 3]> {
        (0..n)
            .map(|v| {
                let f = |c: usize| {
                    let at = start + (v * 3 + c) * 4;
                    f32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
                };
                [f(0), f(1), f(2)]
            })
            .collect()
    };
    Some(Decoded {
        seq,
        positions: read(HEADER_LEN),
        normals: with_normals.then(|| read(HEADER_LEN + n * 12)),
    })
}

/// Whether every position and normal is finite (JSON has no infinities,
/// and glTF needs finite bounds; `SKW1` carries any IEEE float).
pub fn all_finite(frame: &Frame) -> bool {
    let finite = |v: &[[f32; 3]]| v.iter().flatten().all(|x| x.is_finite());
    finite(frame.positions()) && frame.normals().is_none_or(finite)
}

/// The JSON frame: `{"positions": [x, y, z, …], "normals": […]}`, flat.
#[derive(Debug, Serialize)]
pub struct JsonFrame<'a> {
    /// Positions, flat.
    pub positions: &'a [f32],
    /// Normals, flat, when computed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub normals: Option<&'a [f32]>,
}

impl<'a> JsonFrame<'a> {
    /// Views a frame as JSON without copying.
    pub fn of(frame: &'a Frame) -> Self {
        Self {
            positions: bytemuck::cast_slice(frame.positions()),
            normals: frame.normals().map(bytemuck::cast_slice),
        }
    }
}

/// Appends a frame of `vertex_count` vertices to `buf`, letting `fill`
/// write the positions (and normals, if `normals`) straight into the
/// buffer: no copy of the vertices. Where the buffer is not 4-byte aligned,
/// or the host is big-endian, `fill` writes into scratch arrays that are
/// then encoded, with the same result.
pub fn encode_with<E>(
    seq: u32,
    vertex_count: usize,
    normals: bool,
    buf: &mut bytes::BytesMut,
    fill: impl FnOnce(&mut [[f32; 3]], Option<&mut [[f32; 3]]>) -> Result<(), E>,
) -> Result<(), E> {
    let arrays = vertex_count * 12 * if normals { 2 } else { 1 };
    let flags = FLAG_POSITIONS | if normals { FLAG_NORMALS } else { 0 };
    let start = buf.len();
    buf.reserve(HEADER_LEN + arrays);
    buf.extend_from_slice(MAGIC);
    buf.extend_from_slice(&seq.to_le_bytes());
    buf.extend_from_slice(&(vertex_count as u32).to_le_bytes());
    buf.extend_from_slice(&flags.to_le_bytes());
    let body = start + HEADER_LEN;
    buf.resize(body + arrays, 0);
    let in_place = cfg!(target_endian = "little")
        && bytemuck::try_cast_slice_mut::<u8, [f32; 3]>(&mut buf[body..]).is_ok();
    if in_place {
        let all: &mut [[f32; 3]] = bytemuck::cast_slice_mut(&mut buf[body..]);
        let (pos, nrm) = all.split_at_mut(vertex_count);
        return fill(pos, normals.then_some(nrm));
    }
    let mut pos = vec![[0f32; 3]; vertex_count];
    let mut nrm = vec![[0f32; 3]; if normals { vertex_count } else { 0 }];
    fill(&mut pos, normals.then_some(&mut nrm[..]))?;
    let mut at = body;
    for v in pos.iter().chain(nrm.iter()).flatten() {
        buf[at..at + 4].copy_from_slice(&v.to_le_bytes());
        at += 4;
    }
    Ok(())
}
