//! The bench's codec rows (issue 12): bytes per frame and encode/decode
//! time of `q16` and `mq16` (key, previous, linear) over a clip in motion,
//! beside the deform time of the same frames, on CesiumMan and a
//! 100k-vertex procedural humanoid.

use std::time::{Duration, Instant};

use serde::Serialize;

use crate::procedural::MeshKind;
use crate::skin::clip::{Clip, Wrap};
use crate::skin::{
    DeformOptions, Frame, JointCache, Method, Pose, SkinnedMesh, Threads, deform_with,
};
use crate::wire::frame::{Encoding, HEADER_LEN, Q16_RANGE_LEN, Q16Hint, encode_q16_hinted};
use crate::wire::mq16::{Mq16Decoder, Mq16Encoder, Prediction};

/// Frames per second of the clips.
const FPS: f32 = 30.0;
/// Frames per pass over a clip.
const FRAMES: usize = 60;

/// One codec row.
#[derive(Debug, Clone, Serialize)]
pub struct CodecRow {
    /// The mesh.
    pub mesh: String,
    /// Its vertices.
    pub vertices: usize,
    /// Whether normals travel too.
    pub normals: bool,
    /// `q16`, or `mq16_key`, `mq16_previous`, `mq16_linear`; and
    /// `mq16_linear_14bit`, `mq16_linear_12bit`: bytes only (times 0), what a
    /// coarser step would give.
    pub encoding: String,
    /// Mean bytes per frame over the f32 frame's (frames 2 on).
    pub vs_f32: f64,
    /// Mean encode time per frame, µs (for `mq16`, after `q16`).
    pub encode_us: f64,
    /// Mean decode time per frame, µs (`mq16` to `q16`; 0 for `q16`).
    pub decode_us: f64,
    /// Mean LBS deform time per frame, µs, one thread.
    pub deform_us: f64,
}

/// The codec rows, each measured over passes of [`FRAMES`] frames until
/// `min_time` has gone by.
pub fn run(min_time: Duration) -> Result<Vec<CodecRow>, String> {
    let cesium = crate::rig::import(crate::fixtures::CESIUM_MAN, &Default::default())
        .map_err(|e| e.to_string())?;
    let cesium_clip = cesium
        .clips
        .first()
        .cloned()
        .ok_or("CesiumMan has no clip")?;
    let humanoid = MeshKind::Realistic
        .build(100_000, 64, 4)
        .map_err(|e| e.to_string())?;
    let humanoid_clip =
        crate::procedural::swing_clip(humanoid.skeleton()).map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    for (name, mesh, clip) in [
        ("CesiumMan", &cesium.mesh, &cesium_clip),
        ("humanoid_100k", &humanoid, &humanoid_clip),
    ] {
        for normals in [false, true] {
            rows.extend(measure(name, mesh, clip, normals, min_time)?);
        }
    }
    Ok(rows)
}

fn measure(
    name: &str,
    mesh: &SkinnedMesh,
    clip: &Clip,
    normals: bool,
    min_time: Duration,
) -> Result<Vec<CodecRow>, String> {
    let n = mesh.vertex_count();
    let f32_len = Encoding::F32.frame_len(n, normals) as f64;
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let mut cache = JointCache::new(mesh.skeleton());
    let mut frame = Frame::new(n, normals);
    let mut q16 = vec![0u8; Encoding::Q16.frame_len(n, normals)];
    let forms = [Prediction::Key, Prediction::Previous, Prediction::Linear];
    // Per form: encoder, decoder, bytes, encode time, decode time.
    let mut state: Vec<(Mq16Encoder, Mq16Decoder, f64, Duration, Duration)> = forms
        .iter()
        .map(|_| {
            (
                Mq16Encoder::new(),
                Mq16Decoder::new(),
                0.0,
                Duration::ZERO,
                Duration::ZERO,
            )
        })
        .collect();
    // What coarser steps would give (`bits` below 16 is not offered yet):
    // linear prediction over the q16 integers shifted right by 16 − bits.
    let mut coarse: Vec<(u32, Mq16Encoder, Mq16Decoder, f64)> = COARSE_BITS
        .iter()
        .map(|&b| (b, Mq16Encoder::new(), Mq16Decoder::new(), 0.0))
        .collect();
    let mut shifted = Vec::new();
    let (mut deform_t, mut q16_t, mut q16_bytes, mut counted) =
        (Duration::ZERO, Duration::ZERO, 0.0, 0usize);
    let (mut buf, mut back) = (Vec::new(), Vec::new());
    let started = Instant::now();
    let mut passes = 0;
    while passes == 0 || started.elapsed() < min_time {
        let mut hint = Q16Hint::sticky();
        for s in &mut state {
            (s.0, s.1) = (Mq16Encoder::new(), Mq16Decoder::new());
        }
        for c in &mut coarse {
            (c.1, c.2) = (Mq16Encoder::new(), Mq16Decoder::new());
        }
        for i in 0..FRAMES {
            clip.sample_into(i as f32 / FPS, Wrap::Loop, &mut pose);
            let t = Instant::now();
            let one = DeformOptions {
                threads: Threads::Single,
                ..DeformOptions::default()
            };
            deform_with(mesh, &pose, Method::Lbs, &mut cache, &mut frame, one)
                .map_err(|e| e.to_string())?;
            let t_deform = t.elapsed();
            let t = Instant::now();
            encode_q16_hinted(i as u32, &frame, &mut q16, &mut hint)
                .map_err(|_| "a frame is not finite".to_string())?;
            let t_q16 = t.elapsed();
            let count = i >= 2;
            if count {
                deform_t += t_deform;
                q16_t += t_q16;
                q16_bytes += q16.len() as f64;
                counted += 1;
            }
            for (bits, enc, dec, bytes) in &mut coarse {
                coarsen(&q16, 16 - *bits, &mut shifted);
                let p = if enc.can_predict(Prediction::Linear) {
                    Prediction::Linear
                } else {
                    Prediction::Key
                };
                enc.encode(&shifted, p, &mut buf)
                    .map_err(|e| e.to_string())?;
                enc.commit();
                dec.decode(&buf, &mut back).map_err(|e| e.to_string())?;
                if back != shifted {
                    return Err(format!("{name}: {bits}-bit frame {i} does not decode"));
                }
                if count {
                    *bytes += buf.len() as f64;
                }
            }
            for (form, s) in forms.iter().zip(&mut state) {
                let p = if s.0.can_predict(*form) {
                    *form
                } else {
                    Prediction::Key
                };
                let t = Instant::now();
                s.0.encode(&q16, p, &mut buf).map_err(|e| e.to_string())?;
                let t_enc = t.elapsed();
                s.0.commit();
                let t = Instant::now();
                s.1.decode(&buf, &mut back).map_err(|e| e.to_string())?;
                let t_dec = t.elapsed();
                if back != q16 {
                    return Err(format!(
                        "{name}: mq16 {form:?} frame {i} does not decode to q16"
                    ));
                }
                if count {
                    s.2 += buf.len() as f64;
                    s.3 += t_enc;
                    s.4 += t_dec;
                }
            }
        }
        passes += 1;
    }
    let per = |d: Duration| d.as_secs_f64() * 1e6 / counted as f64;
    let deform_us = per(deform_t);
    let row = |encoding: &str, bytes: f64, enc: Duration, dec: Duration| CodecRow {
        mesh: name.to_string(),
        vertices: n,
        normals,
        encoding: encoding.to_string(),
        vs_f32: bytes / counted as f64 / f32_len,
        encode_us: per(enc),
        decode_us: per(dec),
        deform_us,
    };
    let mut rows = vec![row("q16", q16_bytes, q16_t, Duration::ZERO)];
    for (form, s) in forms.iter().zip(&state) {
        let label = match form {
            Prediction::Key => "mq16_key",
            Prediction::Previous => "mq16_previous",
            Prediction::Linear => "mq16_linear",
        };
        rows.push(row(label, s.2, s.3, s.4));
    }
    for (bits, _, _, bytes) in &coarse {
        let label = format!("mq16_linear_{bits}bit");
        rows.push(row(&label, *bytes, Duration::ZERO, Duration::ZERO));
    }
    Ok(rows)
}

/// The coarser steps measured (bytes only).
const COARSE_BITS: [u32; 2] = [14, 12];

/// `q16` with every integer shifted right by `shift` (normals
/// arithmetically, as signed): the integers a `bits = 16 − shift` step
/// would send. The box is left as it is; only sizes are read from this.
fn coarsen(q16: &[u8], shift: u32, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(q16);
    let n = u32::from_le_bytes([q16[8], q16[9], q16[10], q16[11]]) as usize;
    let start = HEADER_LEN + Q16_RANGE_LEN;
    for (i, v) in out[start..].chunks_exact_mut(2).enumerate() {
        let x = u16::from_le_bytes([v[0], v[1]]);
        let y = if i < 3 * n {
            x >> shift
        } else {
            ((x as i16) >> shift) as u16
        };
        v.copy_from_slice(&y.to_le_bytes());
    }
}

/// The codec rows as a table.
pub fn table(rows: &[CodecRow]) -> String {
    let mut s = String::from(
        "\nStream codecs over a clip at 30 frames/s (bytes as a fraction of f32; µs per frame, one thread)\n",
    );
    s += &format!(
        "{:<14} {:>8} {:>7} {:<18} {:>7} {:>10} {:>10} {:>10} {:>8}\n",
        "mesh",
        "vertices",
        "normals",
        "encoding",
        "/f32",
        "encode_us",
        "decode_us",
        "deform_us",
        "enc/def"
    );
    for r in rows {
        s += &format!(
            "{:<14} {:>8} {:>7} {:<18} {:>7.3} {:>10.1} {:>10.1} {:>10.1} {:>8.2}\n",
            r.mesh,
            r.vertices,
            r.normals,
            r.encoding,
            r.vs_f32,
            r.encode_us,
            r.decode_us,
            r.deform_us,
            r.encode_us / r.deform_us
        );
    }
    s
}
