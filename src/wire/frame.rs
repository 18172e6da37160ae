//! Deformed vertices on the wire.
//!
//! ## `SKW1`, the binary frame (all little-endian)
//! | bytes | field |
//! |---|---|
//! | 0–3 | magic `SKW1` |
//! | 4–7 | u32 sequence number (0 outside streams) |
//! | 8–11 | u32 vertex count N |
//! | 12–15 | u32 flags: bit 0 positions present, bit 1 normals present, bit 2 quantised |
//! | 16… | N×3 f32 positions, then N×3 f32 normals when bit 1 is set |
//!
//! Vertices are in the rig's vertex order (see [`crate::rig::import`]).
//!
//! ## The quantised layout (`q16`, flag bit 2)
//! Half the bytes of `f32`, for viewers on real networks: a stream opts in
//! with `?encoding=q16`. After the same 16-byte header:
//! | bytes | field |
//! |---|---|
//! | 16–27 | f32×3 `origin`: the frame's minimum x, y, z |
//! | 28–39 | f32×3 `step`: (max − min) / 65535 per axis |
//! | 40… | N×3 u16 positions, `p = origin + q × step`, then N×3 i16 normals, `n = q / 32767`, when bit 1 is set |
//!
//! The range is the frame's own bounding box, so a position is off by at
//! most half a step: 15 µm on a 2 m character, below what any display
//! resolves. Every value must be finite (as for JSON and glTF).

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
/// Flag: the arrays are quantised to 16 bits (the `q16` layout).
pub const FLAG_Q16: u32 = 4;
/// Bytes of the `q16` range (origin and step) after the header.
pub const Q16_RANGE_LEN: usize = 24;

/// How a frame's arrays are laid out on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Encoding {
    /// 32-bit floats, bit for bit what the core computed.
    #[default]
    F32,
    /// 16-bit integers over the frame's bounding box: half the bytes.
    Q16,
}

impl Encoding {
    /// Parses `f32` or `q16`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "f32" => Some(Self::F32),
            "q16" => Some(Self::Q16),
            _ => None,
        }
    }

    /// Bytes of a frame of `vertices` vertices, with or without normals.
    pub fn frame_len(self, vertices: usize, normals: bool) -> usize {
        let arrays = if normals { 2 } else { 1 };
        match self {
            Self::F32 => HEADER_LEN + vertices * 12 * arrays,
            Self::Q16 => HEADER_LEN + Q16_RANGE_LEN + vertices * 6 * arrays,
        }
    }
}

/// Why a frame cannot be quantised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "the pose deforms vertices beyond f32 range (a scale or translation is too large); \
     the q16 encoding needs finite values"
)]
pub struct NotFinite;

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
    /// The layout it came in.
    pub encoding: Encoding,
    /// Positions (dequantised from `q16`).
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
    let f = |at: usize| f32::from_bits(u(at));
    let h = |at: usize| u16::from_le_bytes([bytes[at], bytes[at + 1]]);
    let (seq, n, flags) = (u(4), u(8) as usize, u(12));
    let with_normals = flags & FLAG_NORMALS != 0;
    let encoding = if flags & FLAG_Q16 != 0 {
        Encoding::Q16
    } else {
        Encoding::F32
    };
    n.checked_mul(24)?;
    if bytes.len() != encoding.frame_len(n, with_normals) {
        return None;
    }
    let (positions, normals) = match encoding {
        Encoding::F32 => {
            let read = |start: usize| -> Vec<[f32; 3]> {
                (0..n)
                    .map(|v| std::array::from_fn(|c| f(start + (v * 3 + c) * 4)))
                    .collect()
            };
            (
                read(HEADER_LEN),
                with_normals.then(|| read(HEADER_LEN + n * 12)),
            )
        }
        Encoding::Q16 => {
            let origin: [f32; 3] = std::array::from_fn(|a| f(HEADER_LEN + a * 4));
            let step: [f32; 3] = std::array::from_fn(|a| f(HEADER_LEN + 12 + a * 4));
            let body = HEADER_LEN + Q16_RANGE_LEN;
            let q = |v: usize, c: usize, start: usize| h(start + (v * 3 + c) * 2);
            let positions = (0..n)
                .map(|v| std::array::from_fn(|a| origin[a] + f32::from(q(v, a, body)) * step[a]))
                .collect();
            let normals = with_normals.then(|| {
                (0..n)
                    .map(|v| {
                        std::array::from_fn(|a| f32::from(q(v, a, body + n * 6) as i16) / 32767.0)
                    })
                    .collect()
            });
            (positions, normals)
        }
    };
    Some(Decoded {
        seq,
        encoding,
        positions,
        normals,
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

/// `buf` resized to `len` bytes, keeping (not zeroing) what it holds.
pub fn sized(buf: &mut bytes::BytesMut, len: usize) -> &mut [u8] {
    buf.truncate(len);
    if buf.len() < len {
        buf.resize(len, 0);
    }
    &mut buf[..]
}

fn put_header(out: &mut [u8], seq: u32, vertex_count: usize, flags: u32) {
    out[..4].copy_from_slice(MAGIC);
    out[4..8].copy_from_slice(&seq.to_le_bytes());
    out[8..12].copy_from_slice(&(vertex_count as u32).to_le_bytes());
    out[12..16].copy_from_slice(&flags.to_le_bytes());
}

/// Per-axis minimum and maximum of `points`, or `None` if a value is not
/// finite.
fn bounds(points: &[[f32; 3]]) -> Option<([f32; 3], [f32; 3])> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { bounds_avx2(points) };
    }
    bounds_body(points)
}

/// [`bounds`] compiled for AVX2: twice the lanes of the x86-64 baseline.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bounds_avx2(points: &[[f32; 3]]) -> Option<([f32; 3], [f32; 3])> {
    bounds_body(points)
}

/// Eight points at a time in 24 lanes, so that it vectorises.
#[inline(always)]
fn bounds_body(points: &[[f32; 3]]) -> Option<([f32; 3], [f32; 3])> {
    let flat: &[f32] = bytemuck::cast_slice(points);
    let (mut lo, mut hi) = ([f32::INFINITY; 24], [f32::NEG_INFINITY; 24]);
    // x · 0 is ±0 for every finite x and NaN otherwise: one multiply-add per value
    // finds a NaN or an infinity, which min and max would pass over.
    let mut poison = [0f32; 24];
    let mut blocks = flat.chunks_exact(24);
    for b in &mut blocks {
        for i in 0..24 {
            lo[i] = if b[i] < lo[i] { b[i] } else { lo[i] };
            hi[i] = if b[i] > hi[i] { b[i] } else { hi[i] };
            poison[i] += b[i] * 0.0;
        }
    }
    for (i, &x) in blocks.remainder().iter().enumerate() {
        lo[i] = lo[i].min(x);
        hi[i] = hi[i].max(x);
        poison[i] += x * 0.0;
    }
    if poison.iter().any(|p| *p != 0.0) {
        return None;
    }
    let (mut min, mut max) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for i in 0..24 {
        min[i % 3] = min[i % 3].min(lo[i]);
        max[i % 3] = max[i % 3].max(hi[i]);
    }
    Some((min, max))
}

/// Writes `clamp((x − origin)·scale + bias)`, rounded to nearest, as
/// 16-bit little-endian integers (two's complement below zero).
fn quantise(src: &[f32], origin: [f32; 3], scale: [f32; 3], range: [f32; 3], out: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { quantise_avx2(src, origin, scale, range, out) };
    }
    quantise_body(src, origin, scale, range, out)
}

/// [`quantise`] compiled for AVX2, whose 8-lane pack the baseline lacks
/// (on SSE2 the packing shuffles were most of the loop).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn quantise_avx2(
    src: &[f32],
    origin: [f32; 3],
    scale: [f32; 3],
    range: [f32; 3],
    out: &mut [u8],
) {
    quantise_body(src, origin, scale, range, out)
}

/// Eight vertices (24 lanes) at a time, so that it vectorises. `range` is
/// `[bias, lo, hi]`.
#[inline(always)]
fn quantise_body(
    src: &[f32],
    origin: [f32; 3],
    scale: [f32; 3],
    [bias, lo, hi]: [f32; 3],
    out: &mut [u8],
) {
    let o: [f32; 24] = std::array::from_fn(|i| origin[i % 3]);
    let k: [f32; 24] = std::array::from_fn(|i| scale[i % 3]);
    let one = |x: f32, i: usize| -> u16 {
        let y = ((x - o[i]) * k[i] + bias).clamp(lo, hi);
        // Round half away from zero, then truncate; the clamp keeps the
        // value inside i32, so the unchecked conversion is sound.
        let r = y + if y < 0.0 { -0.5 } else { 0.5 } - bias;
        // SAFETY: r is finite and within [lo − 0.5, hi + 0.5] ⊂ i32.
        (unsafe { r.to_int_unchecked::<i32>() }) as u16
    };
    let words: Option<&mut [u16]> = if cfg!(target_endian = "little") {
        bytemuck::try_cast_slice_mut(out).ok()
    } else {
        None
    };
    match words {
        Some(words) => {
            let mut dst = words.chunks_exact_mut(24);
            let mut blocks = src.chunks_exact(24);
            for (b, d) in (&mut blocks).zip(&mut dst) {
                for i in 0..24 {
                    d[i] = one(b[i], i);
                }
            }
            for (i, (x, d)) in blocks
                .remainder()
                .iter()
                .zip(dst.into_remainder())
                .enumerate()
            {
                *d = one(*x, i);
            }
        }
        None => {
            for (i, (x, d)) in src.iter().zip(out.chunks_exact_mut(2)).enumerate() {
                d.copy_from_slice(&one(*x, i % 24).to_le_bytes());
            }
        }
    }
}

/// Writes the `q16` encoding of `frame` into `out`, which must be
/// [`Encoding::frame_len`] bytes long. Allocates nothing.
pub fn encode_q16(seq: u32, frame: &Frame, out: &mut [u8]) -> Result<(), NotFinite> {
    let n = frame.vertex_count();
    let normals = frame.normals();
    assert_eq!(out.len(), Encoding::Q16.frame_len(n, normals.is_some()));
    let (origin, step) = match bounds(frame.positions()) {
        Some((min, max)) if n > 0 => {
            let step = std::array::from_fn(|a| (max[a] - min[a]) / 65535.0);
            if !step.iter().all(|s: &f32| s.is_finite()) {
                return Err(NotFinite);
            }
            (min, step)
        }
        Some(_) => ([0.0; 3], [0.0; 3]),
        None => return Err(NotFinite),
    };
    if let Some(nrm) = normals
        && bounds(nrm).is_none()
    {
        return Err(NotFinite);
    }
    let flags = FLAG_POSITIONS | FLAG_Q16 | if normals.is_some() { FLAG_NORMALS } else { 0 };
    put_header(out, seq, n, flags);
    let (range, arrays) = out[HEADER_LEN..].split_at_mut(Q16_RANGE_LEN);
    for (i, v) in origin.iter().chain(step.iter()).enumerate() {
        range[i * 4..i * 4 + 4].copy_from_slice(&v.to_le_bytes());
    }
    let (pos_out, nrm_out) = arrays.split_at_mut(n * 6);
    // A zero step (a flat axis) quantises every value to 0.
    let inv = step.map(|s| if s > 0.0 { 1.0 / s } else { 0.0 });
    fn flat(v: &[[f32; 3]]) -> &[f32] {
        bytemuck::cast_slice(v)
    }
    // (x − origin)·inv lies in [0, 65535] up to rounding; +0.5 then
    // truncation rounds to nearest.
    quantise(
        flat(frame.positions()),
        origin,
        inv,
        [0.5, 0.0, 65535.0],
        pos_out,
    );
    if let Some(nrm) = normals {
        // Normals are unit: snorm16, q = round(n·32767), kept as the i16's bits.
        quantise(
            flat(nrm),
            [0.0; 3],
            [32767.0; 3],
            [0.0, -32767.0, 32767.0],
            nrm_out,
        );
    }
    Ok(())
}

/// Writes a frame of `vertex_count` vertices into `buf`, replacing what it
/// held, and lets `fill` write the positions (and normals, if `normals`)
/// straight into it: no copy of the vertices. Bytes the buffer already
/// holds are overwritten, not zeroed first, so a reused buffer costs no
/// memset (on a 100k-vertex stream the zeroing was 8% of the server's time).
/// Where the buffer is not 4-byte aligned, or the host is big-endian,
/// `fill` writes into scratch arrays that are then encoded, with the same
/// result.
pub fn encode_with<E>(
    seq: u32,
    vertex_count: usize,
    normals: bool,
    buf: &mut bytes::BytesMut,
    fill: impl FnOnce(&mut [[f32; 3]], Option<&mut [[f32; 3]]>) -> Result<(), E>,
) -> Result<(), E> {
    let arrays = vertex_count * 12 * if normals { 2 } else { 1 };
    let flags = FLAG_POSITIONS | if normals { FLAG_NORMALS } else { 0 };
    let total = HEADER_LEN + arrays;
    put_header(sized(buf, total), seq, vertex_count, flags);
    let body = HEADER_LEN;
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
