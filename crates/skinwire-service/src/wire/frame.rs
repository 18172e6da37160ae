//! Deformed vertices on the wire.
//!
//! ## `SKW1`, the binary frame (all little-endian)
//! | bytes | field |
//! |---|---|
//! | 0–3 | magic `SKW1` |
//! | 4–7 | u32 sequence number (0 outside streams) |
//! | 8–11 | u32 vertex count N |
//! | 12–15 | u32 flags: bit 0 positions present, bit 1 normals present, bit 2 quantised, bit 3 `mq16` ([`super::mq16`]), bit 4 bounds trailer |
//! | 16… | N×3 f32 positions, then N×3 f32 normals when bit 1 is set |
//! | then, with bit 4 (f32 only, asked for) | f32×3 minimum, f32×3 maximum of the positions ([`append_bounds`]) |
//!
//! Vertices are in the rig's vertex order (see [`crate::rig::import`]).
//!
//! ## The quantised layout (`q16`, flag bit 2)
//! Half the bytes of `f32`, for viewers on real networks: a stream opts in
//! with `?encoding=q16`. After the same 16-byte header:
//! | bytes | field |
//! |---|---|
//! | 16–27 | f32×3 `origin`: the low corner of the box (below) |
//! | 28–39 | f32×3 `step`: the box's size / 65535 per axis |
//! | 40… | N×3 u16 positions, `p = origin + q × step`, then N×3 i16 normals, `n = q / 32767`, when bit 1 is set |
//!
//! `origin` and `origin + 65535 × step` bound every position, in a box at
//! most twice the frame's bounding box per axis: the bounding box itself;
//! on a stream, the last frame's grown by 1/16 on each side while this
//! frame fits in it and spans at least 3/4 of it (one pass over the frame
//! instead of two); or for LBS positions straight from the kernel, the
//! joints' moved rest boxes (`skin::deform_lbs_quantised`), used while the
//! frame's witness vertices show that box to be at most twice the frame's.
//! A position is off by at most half a step: 30 µm on a 2 m character at
//! worst, below what any display resolves. Every value must be finite (as
//! for JSON and glTF).

use serde::Serialize;

use crate::skin::{Backend, Frame, QuantisedFrame};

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
/// Flag (`f32` frames only): a 24-byte trailer after the arrays holds the
/// positions' bounds, f32×3 minimum then f32×3 maximum. Clients ask for it
/// (`?bounds=true`), so a client that expects exactly `16 + 12·N·arrays`
/// bytes never sees it.
pub const FLAG_BOUNDS: u32 = 16;
/// Bytes of the bounds trailer.
pub const BOUNDS_LEN: usize = 24;

/// How a frame's arrays are laid out on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Encoding {
    /// 32-bit floats, bit for bit what the core computed.
    #[default]
    F32,
    /// 16-bit integers over a box around the frame: half the bytes.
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
    /// The bounds trailer of an `f32` frame that carries one
    /// ([`FLAG_BOUNDS`]).
    pub bounds: Option<Bounds>,
}

/// The `SKW1` header of any frame (f32, q16 or mq16): `(seq, vertex
/// count, flags)`, without reading the body. `None` if `bytes` is shorter
/// than a header or lacks the magic.
pub fn header(bytes: &[u8]) -> Option<(u32, usize, u32)> {
    if bytes.len() < HEADER_LEN || &bytes[0..4] != MAGIC {
        return None;
    }
    let u = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
    Some((u(4), u(8) as usize, u(12)))
}

/// Where a well-formed `SKW1` frame keeps its parts.
struct Layout {
    seq: u32,
    n: usize,
    encoding: Encoding,
    with_normals: bool,
    /// Where the bounds trailer starts, if the frame has one.
    bounds_at: Option<usize>,
}

/// The layout of `bytes` as an `SKW1` frame; `None` if it is malformed.
fn layout(bytes: &[u8]) -> Option<Layout> {
    let (seq, n, flags) = header(bytes)?;
    let with_normals = flags & FLAG_NORMALS != 0;
    let encoding = if flags & FLAG_Q16 != 0 {
        Encoding::Q16
    } else {
        Encoding::F32
    };
    n.checked_mul(24)?;
    let with_bounds = flags & FLAG_BOUNDS != 0;
    if with_bounds && encoding != Encoding::F32 {
        return None;
    }
    let arrays_end = encoding.frame_len(n, with_normals);
    if bytes.len() != arrays_end + if with_bounds { BOUNDS_LEN } else { 0 } {
        return None;
    }
    Some(Layout {
        seq,
        n,
        encoding,
        with_normals,
        bounds_at: with_bounds.then_some(arrays_end),
    })
}

fn le_u32(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}

fn le_f32(bytes: &[u8], at: usize) -> f32 {
    f32::from_bits(le_u32(bytes, at))
}

fn le_u16(bytes: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([bytes[at], bytes[at + 1]])
}

/// An `f32` or `q16` frame's positions in vertex order, as a client
/// decodes them (dequantised from `q16`), read in place; `None` if
/// `bytes` is not a well-formed frame.
pub fn positions(bytes: &[u8]) -> Option<impl ExactSizeIterator<Item = [f32; 3]> + '_> {
    let l = layout(bytes)?;
    Some(positions_of(bytes, &l))
}

fn positions_of<'a>(
    bytes: &'a [u8],
    l: &Layout,
) -> impl ExactSizeIterator<Item = [f32; 3]> + use<'a> {
    let q16 = l.encoding == Encoding::Q16;
    // Only a q16 frame has a range after its header: an f32 frame of one
    // vertex is shorter than header and range.
    let range = |at: usize| -> [f32; 3] {
        std::array::from_fn(|a| if q16 { le_f32(bytes, at + a * 4) } else { 0.0 })
    };
    let (origin, step) = (range(HEADER_LEN), range(HEADER_LEN + 12));
    let body = HEADER_LEN + Q16_RANGE_LEN;
    (0..l.n).map(move |v| {
        std::array::from_fn(|a| {
            if q16 {
                origin[a] + f32::from(le_u16(bytes, body + (v * 3 + a) * 2)) * step[a]
            } else {
                le_f32(bytes, HEADER_LEN + (v * 3 + a) * 4)
            }
        })
    })
}

/// Decodes one `SKW1` frame; `None` if it is malformed.
pub fn decode(bytes: &[u8]) -> Option<Decoded> {
    let l = layout(bytes)?;
    let n = l.n;
    let bounds = l.bounds_at.map(|at| {
        let b: [f32; 6] = std::array::from_fn(|i| le_f32(bytes, at + 4 * i));
        ([b[0], b[1], b[2]], [b[3], b[4], b[5]])
    });
    let normals = l.with_normals.then(|| match l.encoding {
        Encoding::F32 => (0..n)
            .map(|v| std::array::from_fn(|c| le_f32(bytes, HEADER_LEN + (n * 3 + v * 3 + c) * 4)))
            .collect(),
        Encoding::Q16 => {
            let at = HEADER_LEN + Q16_RANGE_LEN + n * 6;
            (0..n)
                .map(|v| {
                    std::array::from_fn(|a| {
                        f32::from(le_u16(bytes, at + (v * 3 + a) * 2) as i16) / 32767.0
                    })
                })
                .collect()
        }
    });
    Some(Decoded {
        seq: l.seq,
        encoding: l.encoding,
        positions: positions_of(bytes, &l).collect(),
        normals,
        bounds,
    })
}

/// Appends the bounds trailer ([`FLAG_BOUNDS`]) to the `f32` frame in
/// `buf` and sets its flag: one pass over the positions (the same AVX2
/// pass `q16` uses). `NotFinite` if a position is not finite, in which
/// case the frame is left as it was.
pub fn append_bounds(buf: &mut bytes::BytesMut) -> Result<(), NotFinite> {
    let u = |b: &[u8], at: usize| u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
    assert!(buf.len() >= HEADER_LEN, "an SKW1 frame");
    let (n, flags) = (u(buf, 8) as usize, u(buf, 12));
    assert_eq!(
        flags & (FLAG_Q16 | FLAG_BOUNDS),
        0,
        "an f32 frame without bounds"
    );
    let arrays = &buf[HEADER_LEN..HEADER_LEN + n * 12];
    let b = match bytemuck::try_cast_slice::<u8, [f32; 3]>(arrays) {
        Ok(points) if cfg!(target_endian = "little") => bounds(points),
        _ => {
            let points: Vec<[f32; 3]> = arrays
                .chunks_exact(12)
                .map(|c| std::array::from_fn(|a| f32::from_bits(u(c, a * 4))))
                .collect();
            bounds(&points)
        }
    };
    let (lo, hi) = match b {
        _ if n == 0 => ([0.0; 3], [0.0; 3]),
        Some(b) => b,
        None => return Err(NotFinite),
    };
    buf[12..16].copy_from_slice(&(flags | FLAG_BOUNDS).to_le_bytes());
    for v in lo.iter().chain(&hi) {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    Ok(())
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

/// Per-axis bounds: `(min, max)`.
pub type Bounds = ([f32; 3], [f32; 3]);

/// Running per-lane minimum, maximum and finiteness of 24 lanes (eight
/// points, x y z interleaved), kept in registers by the loops below.
struct Extent {
    lo: [f32; 24],
    hi: [f32; 24],
    // x · 0 is ±0 for every finite x and NaN otherwise: one multiply-add per
    // value finds a NaN or an infinity, which min and max would pass over.
    poison: [f32; 24],
}

impl Extent {
    #[inline(always)]
    fn new() -> Self {
        Self {
            lo: [f32::INFINITY; 24],
            hi: [f32::NEG_INFINITY; 24],
            poison: [0.0; 24],
        }
    }

    #[inline(always)]
    fn add(&mut self, i: usize, x: f32) {
        self.lo[i] = if x < self.lo[i] { x } else { self.lo[i] };
        self.hi[i] = if x > self.hi[i] { x } else { self.hi[i] };
        self.poison[i] += x * 0.0;
    }

    /// The per-axis bounds, or `None` if a value was not finite.
    fn finish(self) -> Option<Bounds> {
        if self.poison.iter().any(|p| *p != 0.0) {
            return None;
        }
        let (mut min, mut max) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for i in 0..24 {
            min[i % 3] = min[i % 3].min(self.lo[i]);
            max[i % 3] = max[i % 3].max(self.hi[i]);
        }
        Some((min, max))
    }
}

/// Per-axis minimum and maximum of `points`, or `None` if a value is not
/// finite.
fn bounds(points: &[[f32; 3]]) -> Option<Bounds> {
    #[cfg(target_arch = "x86_64")]
    if Backend::detect().has_avx2() {
        // SAFETY: the CPU has AVX2 (`has_avx2` holds only for sets it runs).
        return unsafe { bounds_avx2(points) };
    }
    bounds_body(points)
}

/// [`bounds`] compiled for AVX2: twice the lanes of the x86-64 baseline.
///
/// # Safety
/// The CPU runs AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bounds_avx2(points: &[[f32; 3]]) -> Option<Bounds> {
    bounds_body(points)
}

/// Eight points at a time in 24 lanes, so that it vectorises.
#[inline(always)]
fn bounds_body(points: &[[f32; 3]]) -> Option<Bounds> {
    let flat: &[f32] = bytemuck::cast_slice(points);
    let mut e = Extent::new();
    let mut blocks = flat.chunks_exact(24);
    for b in &mut blocks {
        for (i, &x) in b.iter().enumerate() {
            e.add(i, x);
        }
    }
    for (i, &x) in blocks.remainder().iter().enumerate() {
        e.add(i, x);
    }
    e.finish()
}

/// Writes `round((x − origin)·scale)` clamped to `0..=65535` (positions),
/// or with `SNORM`, `round(x · 32767)` clamped to ±32767 as two's
/// complement (unit normals), as 16-bit little-endian integers. Returns the
/// exact bounds of `src`, or `None` if a value is not finite (the output is
/// then meaningless, but nothing undefined happened).
fn quantise<const SNORM: bool>(
    src: &[f32],
    origin: [f32; 3],
    scale: [f32; 3],
    out: &mut [u8],
) -> Option<Bounds> {
    #[cfg(target_arch = "x86_64")]
    if Backend::detect().has_avx2() {
        // SAFETY: the CPU has AVX2 (`has_avx2` holds only for sets it runs).
        return unsafe { quantise_avx2::<SNORM>(src, origin, scale, out) };
    }
    quantise_body::<SNORM>(src, origin, scale, out)
}

/// [`quantise`] compiled for AVX2, whose 8-lane pack the baseline lacks
/// (on SSE2 the packing shuffles were most of the loop).
///
/// # Safety
/// The CPU runs AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn quantise_avx2<const SNORM: bool>(
    src: &[f32],
    origin: [f32; 3],
    scale: [f32; 3],
    out: &mut [u8],
) -> Option<Bounds> {
    quantise_body::<SNORM>(src, origin, scale, out)
}

/// Eight vertices (24 lanes) at a time, so that it vectorises: positions
/// are sub, mul, add, max, min and a truncation per lane, plus the bounds.
#[inline(always)]
fn quantise_body<const SNORM: bool>(
    src: &[f32],
    origin: [f32; 3],
    scale: [f32; 3],
    out: &mut [u8],
) -> Option<Bounds> {
    let o: [f32; 24] = std::array::from_fn(|i| origin[i % 3]);
    let k: [f32; 24] = std::array::from_fn(|i| scale[i % 3]);
    // The clamps are written as comparisons so that a NaN becomes the lower
    // limit (as x86's max does) and every conversion below is sound; the
    // Extent reports the NaN.
    let clamp = |y: f32, lo: f32, hi: f32| {
        let y = if y > lo { y } else { lo };
        if y < hi { y } else { hi }
    };
    let one = |x: f32, i: usize| -> u16 {
        let r = if SNORM {
            // Round half away from zero, then truncate.
            let y = clamp(x * 32767.0, -32767.0, 32767.0);
            y + 0.5f32.copysign(y)
        } else {
            // Non-negative: +0.5 and truncation round to nearest.
            clamp((x - o[i]) * k[i] + 0.5, 0.0, 65535.0)
        };
        // SAFETY: r is finite and within ±65536 (clamped above), inside i32.
        (unsafe { r.to_int_unchecked::<i32>() }) as u16
    };
    let mut e = Extent::new();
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
                    e.add(i, b[i]);
                    d[i] = one(b[i], i);
                }
            }
            for (i, (x, d)) in blocks
                .remainder()
                .iter()
                .zip(dst.into_remainder())
                .enumerate()
            {
                e.add(i, *x);
                *d = one(*x, i);
            }
        }
        None => {
            for (i, (x, d)) in src.iter().zip(out.chunks_exact_mut(2)).enumerate() {
                e.add(i % 24, *x);
                d.copy_from_slice(&one(*x, i % 24).to_le_bytes());
            }
        }
    }
    e.finish()
}

/// What a stream remembers between `q16` frames: the last frame's bounds.
/// With it, a frame is quantised in one pass over a box grown from them,
/// instead of one pass for the bounds and one to quantise (on a 100k-vertex
/// stream each pass was as slow as a fifth of the skinning: both are
/// memory-bound).
///
/// A [`Q16Hint::sticky`] hint keeps the box itself instead: frames are
/// quantised over the same `origin` and `step` while they fit in it and
/// span at least 3/4 of it, so that the integers of consecutive frames
/// differ only by the motion, which is what `mq16`'s predicted frames
/// encode. When a frame leaves the box, a new one is taken: its bounds
/// grown by 1/16 a side. The precision is the same as the default's (a
/// box at most 4/3 of the frame per axis).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Q16Hint {
    last: Option<Bounds>,
    sticky: bool,
    kept: Option<Bounds>,
}

impl Q16Hint {
    /// A hint that keeps the quantisation box from frame to frame (above).
    pub fn sticky() -> Self {
        Self {
            sticky: true,
            ..Self::default()
        }
    }

    /// Bytes of [`Q16Hint::to_bytes`].
    pub const BYTES: usize = 49;

    /// The hint as bytes (for [`crate::wire::recipe`]): a flags byte (1
    /// `last`, 2 sticky, 4 `kept`), then `last` and `kept` as six `f32`
    /// each (zeros when absent).
    pub fn to_bytes(&self) -> [u8; Self::BYTES] {
        let mut out = [0u8; Self::BYTES];
        out[0] = u8::from(self.last.is_some())
            | u8::from(self.sticky) << 1
            | u8::from(self.kept.is_some()) << 2;
        for (slot, b) in [self.last, self.kept].into_iter().enumerate() {
            let (lo, hi) = b.unwrap_or_default();
            for (i, v) in lo.iter().chain(hi.iter()).enumerate() {
                let at = 1 + slot * 24 + i * 4;
                out[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// [`Q16Hint::to_bytes`] read back; `None` for unknown flags or a
    /// non-finite bound.
    pub fn from_bytes(b: &[u8; Self::BYTES]) -> Option<Self> {
        if b[0] & !7 != 0 {
            return None;
        }
        let bounds = |slot: usize| -> Option<Bounds> {
            let mut v = [0f32; 6];
            for (i, x) in v.iter_mut().enumerate() {
                let at = 1 + slot * 24 + i * 4;
                *x = f32::from_le_bytes(b[at..at + 4].try_into().ok()?);
                if !x.is_finite() {
                    return None;
                }
            }
            Some(([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
        };
        Some(Self {
            last: if b[0] & 1 != 0 {
                Some(bounds(0)?)
            } else {
                None
            },
            sticky: b[0] & 2 != 0,
            kept: if b[0] & 4 != 0 {
                Some(bounds(1)?)
            } else {
                None
            },
        })
    }

    /// Whether the hint keeps its box (the fused kernel path, whose box is
    /// the joints', cannot).
    pub fn is_sticky(&self) -> bool {
        self.sticky
    }
}

/// The box a frame is quantised over when the last one had `last`: grown
/// by 1/16 of its size on each side, plus a few ulps for flat axes.
fn grown(last: Bounds) -> Bounds {
    let (lo, hi) = last;
    let mut out = last;
    for a in 0..3 {
        let pad = (hi[a] - lo[a]) / 16.0 + 4.0 * f32::EPSILON * lo[a].abs().max(hi[a].abs());
        out.0[a] = lo[a] - pad;
        out.1[a] = hi[a] + pad;
    }
    out
}

/// Whether a frame with bounds `got` may be sent over the box `used`: it
/// lies inside, give or take `slack` steps of the box (rounding), and the
/// box is at most `ratio.0 / ratio.1` of the frame per axis, so that the
/// step stays within that factor of the tight one. A flat axis (span 0)
/// fits a box of a few ulps.
fn fits(got: Bounds, used: Bounds, slack: f32, ratio: (f32, f32)) -> bool {
    (0..3).all(|a| {
        let (span, used_span) = (got.1[a] - got.0[a], used.1[a] - used.0[a]);
        let flat = used_span <= 8.0 * f32::EPSILON * used.0[a].abs().max(used.1[a].abs());
        let slack = used_span / 65535.0 * slack;
        got.0[a] >= used.0[a] - slack
            && got.1[a] <= used.1[a] + slack
            && (span * ratio.0 >= used_span * ratio.1 || flat)
    })
}

/// Writes `origin` and `step` (the q16 range) into the 24 bytes after the
/// header.
fn put_range(range: &mut [u8], origin: [f32; 3], step: [f32; 3]) {
    for (i, v) in origin.iter().chain(step.iter()).enumerate() {
        range[i * 4..i * 4 + 4].copy_from_slice(&v.to_le_bytes());
    }
}

/// Writes the `q16` encoding of `frame` into `out`, which must be
/// [`Encoding::frame_len`] bytes long, over the frame's own bounding box.
/// Allocates nothing.
pub fn encode_q16(seq: u32, frame: &Frame, out: &mut [u8]) -> Result<(), NotFinite> {
    encode_q16_hinted(seq, frame, out, &mut Q16Hint::default())
}

/// [`encode_q16`] for the frames of one stream: over the frame's bounding
/// box, or over the last frame's grown by 1/16 a side while this frame fits
/// in it and fills 3/4 of it per axis (one pass instead of two). `hint`
/// learns this frame's bounds.
pub fn encode_q16_hinted(
    seq: u32,
    frame: &Frame,
    out: &mut [u8],
    hint: &mut Q16Hint,
) -> Result<(), NotFinite> {
    let n = frame.vertex_count();
    let normals = frame.normals();
    assert_eq!(out.len(), Encoding::Q16.frame_len(n, normals.is_some()));
    let flags = FLAG_POSITIONS | FLAG_Q16 | if normals.is_some() { FLAG_NORMALS } else { 0 };
    put_header(out, seq, n, flags);
    let (range, arrays) = out[HEADER_LEN..].split_at_mut(Q16_RANGE_LEN);
    let (pos_out, nrm_out) = arrays.split_at_mut(n * 6);
    let positions: &[f32] = bytemuck::cast_slice(frame.positions());
    // Quantises over `used`; the positions' own bounds come back.
    let over = |used: Bounds, range: &mut [u8], pos_out: &mut [u8]| {
        let (origin, max) = used;
        let step: [f32; 3] = std::array::from_fn(|a| (max[a] - origin[a]) / 65535.0);
        if !step.iter().all(|s| s.is_finite()) {
            return Err(NotFinite);
        }
        put_range(range, origin, step);
        // A zero step (a flat axis) quantises every value to 0.
        let inv = step.map(|s| if s > 0.0 { 1.0 / s } else { 0.0 });
        quantise::<false>(positions, origin, inv, pos_out).ok_or(NotFinite)
    };
    let tight = match (hint.sticky, hint.kept, hint.last) {
        (true, kept, _) if n > 0 => match kept {
            Some(used) => {
                let got = over(used, range, pos_out)?;
                if fits(got, used, 0.0, (4.0, 3.0)) {
                    got
                } else {
                    let fresh = grown(got);
                    over(fresh, range, pos_out)?;
                    hint.kept = Some(fresh);
                    got
                }
            }
            None => {
                let got = bounds(frame.positions()).ok_or(NotFinite)?;
                let fresh = grown(got);
                over(fresh, range, pos_out)?;
                hint.kept = Some(fresh);
                got
            }
        },
        (false, _, Some(last)) if n > 0 => {
            let used = grown(last);
            let got = over(used, range, pos_out)?;
            if !fits(got, used, 0.0, (4.0, 3.0)) {
                over(got, range, pos_out)?;
            }
            got
        }
        _ => {
            let got = bounds(frame.positions()).ok_or(NotFinite)?;
            if n > 0 {
                over(got, range, pos_out)?;
            } else {
                range.fill(0);
            }
            got
        }
    };
    if let Some(nrm) = normals {
        // Normals are unit: snorm16, q = round(n·32767), kept as the i16's bits.
        quantise::<true>(bytemuck::cast_slice(nrm), [0.0; 3], [1.0; 3], nrm_out)
            .ok_or(NotFinite)?;
    }
    hint.last = (n > 0).then_some(tight);
    Ok(())
}

/// A frame's position records and, if it has them, its normal records,
/// inside its outgoing buffer.
pub type Arrays<'a, T> = (&'a mut [[T; 3]], Option<&'a mut [[T; 3]]>);

/// The position (and, if `normals`, normal) records of a `q16` frame of
/// `vertex_count` vertices in `out` ([`Encoding::frame_len`] bytes), for a
/// kernel that quantises as it deforms (the core's fused LBS) to write
/// into; then [`finish_q16_fused`] writes the head. `None` where the path
/// does not apply (no vertices, a big-endian host, a buffer not 2-byte
/// aligned): encode from floats with [`encode_q16_hinted`].
pub fn q16_arrays(vertex_count: usize, normals: bool, out: &mut [u8]) -> Option<Arrays<'_, u16>> {
    let n = vertex_count;
    assert_eq!(out.len(), Encoding::Q16.frame_len(n, normals));
    if n == 0 || cfg!(target_endian = "big") {
        return None;
    }
    let arrays = &mut out[HEADER_LEN + Q16_RANGE_LEN..];
    let records = bytemuck::try_cast_slice_mut::<u8, [u16; 3]>(arrays).ok()?;
    let (pos, nrm) = records.split_at_mut(n);
    Some((pos, normals.then_some(nrm)))
}

/// Completes the `q16` frame whose records a fused kernel wrote through
/// [`q16_arrays`] over the box `f` it chose: `true` if the frame is
/// written. `false` if the witnesses do not show the box to be at most
/// twice the frame's bounds on every axis (the precision would suffer);
/// encode from floats instead with [`encode_q16_hinted`]. Either way
/// `hint` learns the witnesses' bounds.
pub fn finish_q16_fused(
    seq: u32,
    vertex_count: usize,
    normals: bool,
    out: &mut [u8],
    hint: &mut Q16Hint,
    f: &QuantisedFrame,
) -> bool {
    let n = vertex_count;
    assert_eq!(out.len(), Encoding::Q16.frame_len(n, normals));
    let (origin, step) = (f.origin, f.step);
    // A witness with value q was within half a step of origin + q·step, so
    // this box lies inside the frame's bounds.
    let (wlo, whi) = f.witness_range;
    let span = |a: usize| {
        let (l, h) = (wlo[a] as f32, whi[a] as f32);
        let (l, h) = if h > l { (l + 0.5, h - 0.5) } else { (l, l) };
        (origin[a] + l * step[a], origin[a] + h * step[a])
    };
    let inside: Bounds = (
        std::array::from_fn(|a| span(a).0),
        std::array::from_fn(|a| span(a).1),
    );
    hint.last = Some(inside);
    let top: [f32; 3] = std::array::from_fn(|a| origin[a] + 65535.0 * step[a]);
    if !fits(inside, (origin, top), 0.01, (2.0, 1.0)) {
        return false;
    }
    let flags = FLAG_POSITIONS | FLAG_Q16 | if normals { FLAG_NORMALS } else { 0 };
    let head = &mut out[..HEADER_LEN + Q16_RANGE_LEN];
    put_header(head, seq, n, flags);
    put_range(&mut head[HEADER_LEN..], origin, step);
    true
}

/// Writes the head of an `f32` frame of `vertex_count` vertices into
/// `buf`, replacing what it held, and gives its position (and, if
/// `normals`, normal) arrays for the deformation to write into: no copy of
/// the vertices. Bytes the buffer already holds are overwritten, not
/// zeroed first, so a reused buffer costs no memset (on a 100k-vertex
/// stream the zeroing was 8% of the server's time). `None` where the
/// buffer is not 4-byte aligned or the host is big-endian: deform into a
/// [`Frame`] and [`encode`] it instead, with the same bytes.
pub fn f32_arrays(
    seq: u32,
    vertex_count: usize,
    normals: bool,
    buf: &mut bytes::BytesMut,
) -> Option<Arrays<'_, f32>> {
    let arrays = vertex_count * 12 * if normals { 2 } else { 1 };
    let flags = FLAG_POSITIONS | if normals { FLAG_NORMALS } else { 0 };
    let total = HEADER_LEN + arrays;
    put_header(sized(buf, total), seq, vertex_count, flags);
    if cfg!(target_endian = "big") {
        return None;
    }
    let all = bytemuck::try_cast_slice_mut::<u8, [f32; 3]>(&mut buf[HEADER_LEN..]).ok()?;
    let (pos, nrm) = all.split_at_mut(vertex_count);
    Some((pos, normals.then_some(nrm)))
}
