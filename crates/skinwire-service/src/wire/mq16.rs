//! `mq16`: `q16` frames compressed with meshoptimizer's vertex codec, as
//! key frames or as residuals against the frames a viewer already has.
//!
//! A frame's 16-bit integers (positions, and normals if present) are the
//! `q16` frame's; `mq16` only changes how they travel, so decoding gives
//! back the `q16` frame **byte for byte** (flag bit 3 cleared) and the
//! precision is the `q16` box's and nothing else.
//!
//! ## Layout (little-endian)
//! | bytes | field |
//! |---|---|
//! | 0–15 | the `SKW1` header, flags with bit 2 (`q16`) and bit 3 (`mq16`) set |
//! | 16–39 | the `q16` box: f32×3 `origin`, f32×3 `step` |
//! | 40 | u8 prediction: 0 key, 1 previous frame, 2 linear from the two previous |
//! | 41 | u8 bits: 16 |
//! | 42–43 | u16 reserved, 0 |
//! | 44–47 | u32 reference: the sequence number of the newest frame the prediction reads (`seq − 1`, or for a viewer that skipped frames the last one it got; the linear prediction also reads `reference − 1`), or `seq` for a key frame |
//! | 48–51 | u32 P: bytes of the position stream |
//! | 52–55 | u32 M: bytes of the normal stream (0 without normals) |
//! | 56–59 | u32 CRC-32 (IEEE) of the whole decoded `q16` frame |
//! | 60… | P bytes, then M bytes: meshoptimizer vertex streams (codec version 1) of 8-byte vertices `[x, y, z, 0]` as u16 |
//!
//! In a key frame the vertices are the `q16` integers. In a predicted
//! frame they are residuals `r = q − prediction` (wrapping u16), the
//! prediction being the previous frame's integers (1) or
//! `2·previous − the one before` (2, a linear motion model), the history
//! first re-expressed over this frame's box if the box moved (see
//! `rebox`: an exact f64 formula both ends compute alike). The codec
//! itself codes each byte as a zigzagged difference from the previous
//! vertex's, so the residuals go in as they are (zigzagging them first
//! measured 3–9% larger: CesiumMan linear 0.64 of `q16` against 0.59).
//!
//! A decoder keeps the last two frames it decoded; a predicted frame names
//! the newest frame it reads, and a decoder whose newest frame is another
//! (a viewer that lost a frame, or just joined) refuses it with
//! [`Mq16Error::MissingReference`] instead of drawing a wrong mesh. The
//! server therefore sends a predicted frame only to a viewer that received
//! the frames it references, and a key frame otherwise. A viewer that
//! skips frames (latest-value-wins on a slow link) gets frames predicted
//! from the last one it received, not key frames, so falling behind does
//! not make its frames larger. The codec's
//! decoder is safe on any input but may return garbage for a corrupt
//! stream; the CRC of the result catches that, so a corrupt frame is an
//! error, never a wrong mesh.

use meshopt::ffi;

use super::frame::{FLAG_NORMALS, FLAG_Q16, HEADER_LEN, Q16_RANGE_LEN, header};

/// Flag bit 3: the frame is `mq16`.
pub const FLAG_MQ16: u32 = 8;
/// Bytes before the codec streams.
pub const MQ16_HEADER_LEN: usize = HEADER_LEN + Q16_RANGE_LEN + 20;
/// The meshoptimizer vertex codec version written (decodable by
/// meshoptimizer 0.23 and later, including three.js's bundled decoder).
pub const CODEC_VERSION: i32 = 1;
/// The codec's compression level (0–3). Measured on the bench's clips
/// (docs/benchmarks.md): level 0 encodes a 100k-vertex key frame in 1.9 ms
/// against 2.8 ms for level 2, but its linear frames are 19% larger on
/// the humanoid and 11% on CesiumMan; the byte goal decides.
const CODEC_LEVEL: i32 = 2;
/// Bytes per codec vertex: three u16 and one of padding (the codec needs a
/// multiple of four).
const VERTEX_BYTES: usize = 8;
/// The most vertices one byte of a codec stream can stand for: a block of
/// 256 vertices whose byte lanes are all zero costs only its control bytes
/// (`VERTEX_BYTES / 4`).
const MAX_VERTICES_PER_STREAM_BYTE: usize = 256 / (VERTEX_BYTES / 4);

/// What a frame is predicted from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Prediction {
    /// Nothing: the frame decodes on its own.
    Key,
    /// The previous frame.
    Previous,
    /// The two previous frames, extrapolated linearly.
    Linear,
}

impl Prediction {
    fn byte(self) -> u8 {
        match self {
            Prediction::Key => 0,
            Prediction::Previous => 1,
            Prediction::Linear => 2,
        }
    }

    fn from_byte(b: u8) -> Option<Self> {
        match b {
            0 => Some(Prediction::Key),
            1 => Some(Prediction::Previous),
            2 => Some(Prediction::Linear),
            _ => None,
        }
    }

    /// Frames of history this prediction needs.
    pub fn history(self) -> usize {
        match self {
            Prediction::Key => 0,
            Prediction::Previous => 1,
            Prediction::Linear => 2,
        }
    }
}

/// Why a frame cannot be encoded or decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Mq16Error {
    /// The input is shorter than its header or its lengths say.
    #[error("mq16 frame truncated: {got} bytes, {need} needed")]
    Truncated {
        /// Bytes given.
        got: usize,
        /// Bytes the header implies.
        need: usize,
    },
    /// Not a frame of this layout.
    #[error("not an mq16 frame: {0}")]
    Layout(&'static str),
    /// A predicted frame whose reference frames the decoder does not hold.
    #[error(
        "frame {seq} is predicted from frame {reference} and the {history} before it, \
         which this decoder has not decoded; wait for the next key frame"
    )]
    MissingReference {
        /// The frame's sequence number.
        seq: u32,
        /// The newest frame it needs.
        reference: u32,
        /// How many frames it needs.
        history: usize,
    },
    /// The codec stream is corrupt.
    #[error("mq16 {what} stream corrupt (meshoptimizer error {code})")]
    Codec {
        /// Which stream.
        what: &'static str,
        /// The codec's error code.
        code: i32,
    },
    /// The decoded integers do not match the frame's checksum: the frame
    /// was corrupted on the way.
    #[error("mq16 frame {seq} fails its checksum: corrupt")]
    Checksum {
        /// The frame's sequence number.
        seq: u32,
    },
    /// The frame to encode is not a `q16` frame or does not match the
    /// history's vertex count or attributes.
    #[error("cannot encode: {0}")]
    Input(&'static str),
}

/// The integers of one `q16` frame, as the codec sees them.
#[derive(Debug, Clone, Default, PartialEq)]
struct Integers {
    seq: u32,
    vertices: usize,
    normals: bool,
    /// The `q16` box: origin and step per axis.
    range: [f32; 6],
    /// `[x, y, z, 0]` per vertex.
    positions: Vec<[u16; 4]>,
    /// `[x, y, z, 0]` per vertex, empty without normals.
    normal_values: Vec<[u16; 4]>,
}

impl Integers {
    /// Reads the integers of a `q16` frame into `self`, reusing memory.
    fn read_q16(&mut self, q16: &[u8]) -> Result<(), Mq16Error> {
        let (seq, n, flags) = header(q16).ok_or(Mq16Error::Input("not an SKW1 frame"))?;
        if flags & FLAG_Q16 == 0 || flags & FLAG_MQ16 != 0 {
            return Err(Mq16Error::Input("not a q16 frame"));
        }
        let normals = flags & FLAG_NORMALS != 0;
        let body = HEADER_LEN + Q16_RANGE_LEN;
        let need = body + n * 6 * (1 + usize::from(normals));
        if q16.len() != need {
            return Err(Mq16Error::Input(
                "q16 frame length does not match its header",
            ));
        }
        self.seq = seq;
        self.vertices = n;
        self.normals = normals;
        self.range = read_range(q16);
        read_u16x3(&q16[body..body + n * 6], &mut self.positions);
        if normals {
            read_u16x3(&q16[body + n * 6..], &mut self.normal_values);
        } else {
            self.normal_values.clear();
        }
        Ok(())
    }
}

fn read_u16x3(bytes: &[u8], out: &mut Vec<[u16; 4]>) {
    out.clear();
    out.extend(bytes.chunks_exact(6).map(|c| {
        [
            u16::from_le_bytes([c[0], c[1]]),
            u16::from_le_bytes([c[2], c[3]]),
            u16::from_le_bytes([c[4], c[5]]),
            0,
        ]
    }));
}

/// The `q16` box (origin, step) of a frame at least 40 bytes long.
fn read_range(bytes: &[u8]) -> [f32; 6] {
    std::array::from_fn(|i| {
        let at = HEADER_LEN + 4 * i;
        f32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"))
    })
}

/// History positions quantised over box `from`, re-expressed over box
/// `to` (into `out`), so that a frame whose box moved is still predicted
/// by the motion alone: per axis `q' = clamp(floor(q·k + b + 0.5), 0,
/// 65535)` with `k = step_from / step_to` and `b = (origin_from −
/// origin_to) / step_to`, all in f64 from the f32 header values, without
/// fused operations, so a JavaScript decoder (whose numbers are f64)
/// computes the same integers. Returns false (nothing written) when the
/// boxes are equal and the values can be used as they are.
fn rebox(from: &[f32; 6], to: &[f32; 6], values: &[[u16; 4]], out: &mut Vec<[u16; 4]>) -> bool {
    if from == to {
        return false;
    }
    let map = lane_map(from, to);
    out.clear();
    out.resize(values.len(), [0; 4]);
    #[cfg(target_arch = "x86_64")]
    if crate::skin::Backend::detect().has_avx2() {
        // SAFETY: the CPU has AVX2 (`has_avx2` holds only for sets it runs).
        unsafe { rebox_avx2(&map, values, out) };
        return true;
    }
    rebox_body(&map, values, out);
    true
}

/// Per lane of a `[x, y, z, 0]` record: `(k, b)` of [`rebox`], the
/// padding lane mapped to 0 (`floor(0·0 + 0 + 0.5)`).
fn lane_map(from: &[f32; 6], to: &[f32; 6]) -> [(f64, f64); 4] {
    let mut map = [(0.0, 0.0); 4];
    for (a, m) in map.iter_mut().enumerate().take(3) {
        let (o0, s0) = (f64::from(from[a]), f64::from(from[3 + a]));
        let (o1, s1) = (f64::from(to[a]), f64::from(to[3 + a]));
        if s1 > 0.0 {
            *m = (s0 / s1, (o0 - o1) / s1);
        }
    }
    map
}

/// [`rebox_body`] in AVX2 (`floor` is one instruction there; the x86-64
/// baseline calls libm for it), a record per register: this loop was a
/// third of the encode time of a predicted 100k-vertex frame whose box
/// moved (1.2 of 3.5 ms; now 2.8 ms in all), and the compiler left it
/// scalar.
///
/// # Safety
/// The CPU runs AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rebox_avx2(map: &[(f64, f64); 4], values: &[[u16; 4]], out: &mut [[u16; 4]]) {
    use std::arch::x86_64::*;
    // One record per iteration: its four u16 lanes as four f64 in one
    // register, the same operations in the same order as `rebox_body`
    // (IEEE multiply, add, add, floor; no fusing), so the integers are the
    // same. MAXPD returns its second operand when the first is a NaN,
    // which maps a NaN to 0 as `rebox_body` does.
    let k = _mm256_setr_pd(map[0].0, map[1].0, map[2].0, map[3].0);
    let b = _mm256_setr_pd(map[0].1, map[1].1, map[2].1, map[3].1);
    let (half, zero, top) = (
        _mm256_set1_pd(0.5),
        _mm256_setzero_pd(),
        _mm256_set1_pd(65535.0),
    );
    for (o, q) in out.iter_mut().zip(values) {
        // SAFETY: `q` and `o` are 8-byte records, read and written with
        // unaligned 64-bit moves.
        let v = unsafe { _mm_loadl_epi64(q.as_ptr().cast()) };
        let x = _mm256_cvtepi32_pd(_mm_cvtepu16_epi32(v));
        let y = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(x, k), b), half);
        let y = _mm256_min_pd(_mm256_max_pd(_mm256_floor_pd(y), zero), top);
        let i = _mm256_cvttpd_epi32(y);
        // SAFETY: as for the load: `o` has 8 writable bytes.
        unsafe { _mm_storel_epi64(o.as_mut_ptr().cast(), _mm_packus_epi32(i, i)) };
    }
}

/// The portable loop `rebox_avx2` follows, a record per iteration.
#[inline(always)]
fn rebox_body(map: &[(f64, f64); 4], values: &[[u16; 4]], out: &mut [[u16; 4]]) {
    for (o, q) in out.iter_mut().zip(values) {
        for a in 0..4 {
            let (k, b) = map[a];
            // `as` saturates, and maps a NaN (a corrupt box) to 0, as
            // MAXPD does in `rebox_avx2` and the decoders in clients/ do.
            o[a] = (f64::from(q[a]) * k + b + 0.5).floor().clamp(0.0, 65535.0) as u16;
        }
    }
}

/// One array (positions or normals) of each history frame, `[newest, older]`.
type Frames<'a> = [&'a [[u16; 4]]; 2];

/// The last two frames an encoder pushed or a decoder decoded: what
/// predictions read. Encoder and decoder keep the same one, so a frame is
/// predicted from exactly what the viewer's decoder holds.
#[derive(Debug, Default)]
struct History {
    /// `[newest, older]`, valid per `held`.
    frames: [Integers; 2],
    held: usize,
    /// The frames' positions over the current frame's box, when it moved.
    reboxed: [Vec<[u16; 4]>; 2],
}

impl History {
    /// Whether it holds as many frames as `p` reads, consecutive for the
    /// linear prediction.
    fn consecutive(&self, p: Prediction) -> bool {
        self.held >= p.history()
            && (p != Prediction::Linear || self.frames[1].seq.wrapping_add(1) == self.frames[0].seq)
    }

    /// Whether frame `seq` (of `n` vertices, with or without normals) can
    /// be predicted by `p` from it: the frames `p` reads have the frame's
    /// shape, and the newest is another frame (the previous one, or for a
    /// viewer that skipped, an older one).
    fn supports(&self, p: Prediction, seq: u32, n: usize, normals: bool) -> bool {
        p == Prediction::Key
            || (self.consecutive(p)
                && self.frames[0].seq != seq
                && self.frames[..p.history()]
                    .iter()
                    .all(|h| h.vertices == n && h.normals == normals))
    }

    /// The newest frame's sequence number.
    fn newest_seq(&self) -> Option<u32> {
        (self.held > 0).then_some(self.frames[0].seq)
    }

    /// Makes `frame` the newest; `frame` gets the oldest's storage back.
    fn push_swap(&mut self, frame: &mut Integers) {
        self.frames.swap(0, 1);
        std::mem::swap(&mut self.frames[0], frame);
        self.held = (self.held + 1).min(2);
    }

    /// Makes the frame `fill` writes (into the oldest's storage) the
    /// newest; if it fails, the history is emptied.
    fn push_with<E>(&mut self, fill: impl FnOnce(&mut Integers) -> Result<(), E>) -> Result<(), E> {
        self.frames.swap(0, 1);
        if let Err(e) = fill(&mut self.frames[0]) {
            self.held = 0;
            return Err(e);
        }
        self.held = (self.held + 1).min(2);
        Ok(())
    }

    /// The positions and normals prediction `p` reads, for a frame over
    /// box `to`: each position history re-expressed over `to` where its
    /// own box differs (`rebox`), else as stored.
    fn over(&mut self, p: Prediction, to: &[f32; 6]) -> (Frames<'_>, Frames<'_>) {
        let moved = [0, 1].map(|i| {
            i < p.history()
                && rebox(
                    &self.frames[i].range,
                    to,
                    &self.frames[i].positions,
                    &mut self.reboxed[i],
                )
        });
        let (frames, reboxed) = (&self.frames, &self.reboxed);
        let positions = [0, 1].map(|i| {
            if moved[i] {
                &reboxed[i][..]
            } else {
                &frames[i].positions[..]
            }
        });
        (positions, [0, 1].map(|i| &frames[i].normal_values[..]))
    }
}

/// `out[i] = combine(input[i], prediction[i])` over the u16 lanes, the
/// prediction from the history (`[newest, older]`): nothing for a key
/// frame (the input is copied), the previous frame, or `2·previous −
/// older`, all wrapping. Flat loops, padding included (0 in the history,
/// so it passes through), which the compiler vectorises. The encoder's
/// residuals combine with `wrapping_sub`, the decoder's values with
/// `wrapping_add`.
#[inline(always)]
fn predicted(
    p: Prediction,
    input: &[[u16; 4]],
    h: Frames<'_>,
    out: &mut Vec<[u16; 4]>,
    combine: impl Fn(u16, u16) -> u16,
) {
    out.clear();
    out.resize(input.len(), [0; 4]);
    let o: &mut [u16] = bytemuck::cast_slice_mut(out);
    let x: &[u16] = bytemuck::cast_slice(input);
    let (h0, h1): (&[u16], &[u16]) = (bytemuck::cast_slice(h[0]), bytemuck::cast_slice(h[1]));
    match p {
        Prediction::Key => o.copy_from_slice(x),
        Prediction::Previous => {
            assert_eq!(h0.len(), x.len());
            for ((o, x), a) in o.iter_mut().zip(x).zip(h0) {
                *o = combine(*x, *a);
            }
        }
        Prediction::Linear => {
            assert!(h0.len() == x.len() && h1.len() == x.len());
            for (((o, x), a), b) in o.iter_mut().zip(x).zip(h0).zip(h1) {
                *o = combine(*x, a.wrapping_mul(2).wrapping_sub(*b));
            }
        }
    }
}

/// Appends the codec stream of `vertices` to `out`; returns its length.
fn encode_stream(vertices: &[[u16; 4]], out: &mut Vec<u8>) -> usize {
    // SAFETY: plain arithmetic on sizes.
    let bound = unsafe { ffi::meshopt_encodeVertexBufferBound(vertices.len(), VERTEX_BYTES) };
    let start = out.len();
    out.resize(start + bound, 0);
    // SAFETY: `out[start..]` has `bound` writable bytes, the codec's worst
    // case for this count and size; `vertices` holds `len` records of
    // `VERTEX_BYTES` bytes (`[u16; 4]`), padding included and zeroed.
    let written = unsafe {
        ffi::meshopt_encodeVertexBufferLevel(
            out.as_mut_ptr().add(start),
            bound,
            vertices.as_ptr().cast(),
            vertices.len(),
            VERTEX_BYTES,
            CODEC_LEVEL,
            CODEC_VERSION,
        )
    };
    // The codec fails only if the buffer is too small, and it has its bound.
    assert!(written > 0 || vertices.is_empty(), "meshopt encode failed");
    out.truncate(start + written);
    written
}

/// Decodes a codec stream of `n` vertices into `out`.
fn decode_stream(
    stream: &[u8],
    n: usize,
    what: &'static str,
    out: &mut Vec<[u16; 4]>,
) -> Result<(), Mq16Error> {
    out.clear();
    out.resize(n, [0; 4]);
    // SAFETY: `out` has `n` records of `VERTEX_BYTES` bytes; the decoder
    // reads at most `stream.len()` bytes and is documented safe for
    // untrusted input.
    let code = unsafe {
        ffi::meshopt_decodeVertexBuffer(
            out.as_mut_ptr().cast(),
            n,
            VERTEX_BYTES,
            stream.as_ptr(),
            stream.len(),
        )
    };
    if code != 0 {
        return Err(Mq16Error::Codec { what, code });
    }
    Ok(())
}

/// Encodes a stream's `q16` frames as `mq16`, keeping the last two as
/// history. One per channel: each frame is encoded at most once per form
/// whatever the number of viewers.
#[derive(Debug, Default)]
pub struct Mq16Encoder {
    history: History,
    current: Integers,
    scratch: Vec<[u16; 4]>,
    /// Whether `current` holds the last frame encoded, for `commit`.
    encoded: bool,
}

impl Mq16Encoder {
    /// An encoder with no history.
    pub fn new() -> Self {
        Self::default()
    }

    /// The predictions available for a frame following the last pushed one:
    /// enough history, and for the linear one two consecutive frames.
    pub fn can_predict(&self, p: Prediction) -> bool {
        self.history.consecutive(p)
    }

    /// The sequence number of the newest frame in the history.
    pub fn newest_seq(&self) -> Option<u32> {
        self.history.newest_seq()
    }

    /// Encodes the `q16` frame `q16` into `out` (cleared first) with
    /// prediction `p` from the frames pushed before it. A predicted frame
    /// has their vertex count and attributes and another sequence number
    /// than the newest; the linear prediction also follows them (its
    /// sequence number is the newest's plus one: it extrapolates one step).
    /// A previous-frame prediction may skip frames: it references the
    /// newest pushed frame, whatever its number, as a viewer that skipped
    /// frames holds the last one it got.
    pub fn encode(
        &mut self,
        q16: &[u8],
        p: Prediction,
        out: &mut Vec<u8>,
    ) -> Result<(), Mq16Error> {
        let mut cur = std::mem::take(&mut self.current);
        let result = cur.read_q16(q16).and_then(|()| {
            let one_step = p != Prediction::Linear
                || self.history.newest_seq().map(|s| s.wrapping_add(1)) == Some(cur.seq);
            if !(one_step && self.history.supports(p, cur.seq, cur.vertices, cur.normals)) {
                return Err(Mq16Error::Input(
                    "a predicted frame must come after the frames pushed, of its shape; \
                     a linear one right after two consecutive frames",
                ));
            }
            self.write(&cur, q16, p, out);
            Ok(())
        });
        self.current = cur;
        self.encoded = result.is_ok();
        result
    }

    fn write(&mut self, cur: &Integers, q16: &[u8], p: Prediction, out: &mut Vec<u8>) {
        out.clear();
        out.extend_from_slice(&q16[..HEADER_LEN + Q16_RANGE_LEN]);
        let flags = u32::from_le_bytes(out[12..16].try_into().expect("4 bytes")) | FLAG_MQ16;
        out[12..16].copy_from_slice(&flags.to_le_bytes());
        out.push(p.byte());
        out.push(16);
        out.extend_from_slice(&[0, 0]);
        let reference = match self.history.newest_seq() {
            Some(newest) if p != Prediction::Key => newest,
            _ => cur.seq,
        };
        out.extend_from_slice(&reference.to_le_bytes());
        let lengths = out.len();
        out.extend_from_slice(&[0; 8]);
        out.extend_from_slice(&crc32fast::hash(q16).to_le_bytes());
        let (hp, hn) = self.history.over(p, &cur.range);
        predicted(p, &cur.positions, hp, &mut self.scratch, u16::wrapping_sub);
        let plen = encode_stream(&self.scratch, out);
        let mut nlen = 0;
        if cur.normals {
            predicted(
                p,
                &cur.normal_values,
                hn,
                &mut self.scratch,
                u16::wrapping_sub,
            );
            nlen = encode_stream(&self.scratch, out);
        }
        out[lengths..lengths + 4].copy_from_slice(&(plen as u32).to_le_bytes());
        out[lengths + 4..lengths + 8].copy_from_slice(&(nlen as u32).to_le_bytes());
    }

    /// Records the frame last passed to [`Self::encode`] as the newest
    /// history, without reading it again (what [`Self::push`] does for a
    /// frame that was not encoded). Returns false if the last encode failed.
    pub fn commit(&mut self) -> bool {
        if !self.encoded {
            return false;
        }
        self.encoded = false;
        self.history.push_swap(&mut self.current);
        true
    }

    /// Records the `q16` frame `q16` as the newest history (after encoding
    /// it in every form wanted).
    pub fn push(&mut self, q16: &[u8]) -> Result<(), Mq16Error> {
        self.encoded = false;
        self.history.push_with(|f| f.read_q16(q16))
    }
}

/// Decodes `mq16` frames back into `q16` frames, keeping the last two.
#[derive(Debug, Default)]
pub struct Mq16Decoder {
    history: History,
    current: Integers,
    scratch: Vec<[u16; 4]>,
    /// `None`: [`DEFAULT_MAX_VERTICES`].
    max_vertices: Option<usize>,
}

/// The most vertices a decoder accepts unless told otherwise (16M: the
/// arrays it sizes for a frame then stay under 400 MB).
pub const DEFAULT_MAX_VERTICES: usize = 1 << 24;

impl Mq16Decoder {
    /// A decoder with no history: it decodes key frames until it has some.
    pub fn new() -> Self {
        Self::default()
    }

    /// A decoder that refuses frames of more than `max` vertices.
    pub fn with_max_vertices(max: usize) -> Self {
        Self {
            max_vertices: Some(max),
            ..Self::default()
        }
    }

    fn max_vertices(&self) -> usize {
        self.max_vertices.unwrap_or(DEFAULT_MAX_VERTICES)
    }

    /// Decodes `bytes` into the `q16` frame it stands for (`out`, cleared
    /// first), and keeps it as history. On an error the history is kept
    /// as it was, so a later frame that needs it still decodes.
    pub fn decode(&mut self, bytes: &[u8], out: &mut Vec<u8>) -> Result<(), Mq16Error> {
        let short = |need: usize| Mq16Error::Truncated {
            got: bytes.len(),
            need,
        };
        if bytes.len() < MQ16_HEADER_LEN {
            return Err(short(MQ16_HEADER_LEN));
        }
        let (seq, n, flags) = header(bytes).ok_or(Mq16Error::Layout("bad magic"))?;
        if flags & (FLAG_Q16 | FLAG_MQ16) != FLAG_Q16 | FLAG_MQ16 {
            return Err(Mq16Error::Layout("flags lack q16 and mq16"));
        }
        let normals = flags & FLAG_NORMALS != 0;
        let at = HEADER_LEN + Q16_RANGE_LEN;
        let p = Prediction::from_byte(bytes[at]).ok_or(Mq16Error::Layout("unknown prediction"))?;
        if bytes[at + 1] != 16 {
            return Err(Mq16Error::Layout("only 16-bit frames are defined"));
        }
        if bytes[at + 2..at + 4] != [0, 0] {
            return Err(Mq16Error::Layout("reserved bytes are not zero"));
        }
        let u = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
        let reference = u(at + 4);
        let (plen, nlen) = (u(at + 8) as usize, u(at + 12) as usize);
        let crc = u(at + 16);
        let need = MQ16_HEADER_LEN
            .checked_add(plen)
            .and_then(|x| x.checked_add(nlen))
            .ok_or(Mq16Error::Layout("stream lengths overflow"))?;
        if bytes.len() != need {
            return Err(if bytes.len() < need {
                short(need)
            } else {
                Mq16Error::Layout("bytes after the streams")
            });
        }
        if normals != (nlen > 0) {
            return Err(Mq16Error::Layout("normal stream does not match the flags"));
        }
        // Memory is sized by the vertex count, so it is bounded before any
        // is: by the decoder's limit, and by what the stream can hold. The
        // codec spends at least its control bytes, two bits per byte lane,
        // on each block of at most 256 vertices: 2 bytes per 256 vertices
        // here, when every residual is zero (a still pose).
        if n > self.max_vertices() || n > plen.saturating_mul(MAX_VERTICES_PER_STREAM_BYTE) {
            return Err(Mq16Error::Layout(
                "more vertices than the stream can hold or the decoder allows",
            ));
        }
        if p == Prediction::Key {
            if reference != seq {
                return Err(Mq16Error::Layout("a key frame references itself"));
            }
        } else {
            let have = self.history.newest_seq() == Some(reference)
                && self.history.supports(p, seq, n, normals);
            if !have {
                return Err(Mq16Error::MissingReference {
                    seq,
                    reference,
                    history: p.history(),
                });
            }
        }
        let streams = &bytes[MQ16_HEADER_LEN..];
        let mut cur = std::mem::take(&mut self.current);
        let result = (|| {
            decode_stream(&streams[..plen], n, "position", &mut self.scratch)?;
            let (hp, hn) = self.history.over(p, &read_range(bytes));
            predicted(p, &self.scratch, hp, &mut cur.positions, u16::wrapping_add);
            if normals {
                decode_stream(&streams[plen..], n, "normal", &mut self.scratch)?;
                predicted(
                    p,
                    &self.scratch,
                    hn,
                    &mut cur.normal_values,
                    u16::wrapping_add,
                );
            } else {
                cur.normal_values.clear();
            }
            if cur
                .positions
                .iter()
                .chain(&cur.normal_values)
                .any(|v| v[3] != 0)
            {
                return Err(Mq16Error::Layout("non-zero padding"));
            }
            Ok(())
        })();
        if let Err(e) = result {
            self.current = cur;
            return Err(e);
        }
        cur.seq = seq;
        cur.vertices = n;
        cur.normals = normals;
        cur.range = read_range(bytes);
        out.clear();
        out.extend_from_slice(&bytes[..at]);
        let flags = flags & !FLAG_MQ16;
        out[12..16].copy_from_slice(&flags.to_le_bytes());
        let records = n * (1 + usize::from(normals));
        out.resize(at + records * 6, 0);
        for (dst, v) in out[at..]
            .chunks_exact_mut(6)
            .zip(cur.positions.iter().chain(&cur.normal_values))
        {
            dst[0..2].copy_from_slice(&v[0].to_le_bytes());
            dst[2..4].copy_from_slice(&v[1].to_le_bytes());
            dst[4..6].copy_from_slice(&v[2].to_le_bytes());
        }
        if crc32fast::hash(out) != crc {
            out.clear();
            self.current = cur;
            return Err(Mq16Error::Checksum { seq });
        }
        // The decoded frame becomes the newest history.
        self.history.push_swap(&mut cur);
        self.current = cur;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 re-boxing gives the portable loop's integers, on boxes
    /// that grow, shrink, shift past either end (clamped) or are corrupt
    /// (NaN, a zero step), and on every kind of value; the padding lane
    /// stays 0.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx2_rebox_is_the_portable_one() {
        if !crate::skin::Backend::detect().has_avx2() {
            eprintln!("no AVX2 on this CPU: only the portable rebox runs here");
            return;
        }
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let values: Vec<[u16; 4]> = (0..4099)
            .map(|i| match i {
                0 => [0, 0, 0, 0],
                1 => [65535, 65535, 65535, 0],
                _ => {
                    let r = next();
                    [r as u16, (r >> 16) as u16, (r >> 32) as u16, 0]
                }
            })
            .collect();
        let from = [-1.0f32, 0.0, 2.0, 3e-5, 3e-5, 3e-5];
        let boxes: [[f32; 6]; 6] = [
            [-1.1, 0.05, 1.9, 3.3e-5, 2.9e-5, 3e-5],
            [-0.5, -0.5, 2.5, 1e-5, 1e-5, 1e-5],
            [-3.0, 0.0, 2.0, 9e-5, 3e-5, 1e-4],
            [-1.0, f32::NAN, 2.0, 3e-5, 3e-5, 3e-5],
            [-1.0, 0.0, 2.0, 0.0, 3e-5, 3e-5],
            [-1.0, 0.0, 2.0, 3e-5, f32::NAN, 3e-5],
        ];
        for to in boxes {
            let mut avx2 = Vec::new();
            assert!(rebox(&from, &to, &values, &mut avx2));
            let map = lane_map(&from, &to);
            let mut portable = vec![[0u16; 4]; values.len()];
            rebox_body(&map, &values, &mut portable);
            assert!(avx2 == portable, "box {to:?}");
            assert!(avx2.iter().all(|v| v[3] == 0), "padding stays 0");
        }
    }
}
