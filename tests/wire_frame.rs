//! The `SKW1` frame encodings: f32 and the quantised `q16` layout (issue 4,
//! WebSocket throughput). Expectations are computed here from the layout's
//! definition, not by calling the encoder twice.

use crate::common;

use bytes::BytesMut;
use common::{bbox, q16_range};
use skinwire::skin::Frame;
use skinwire::wire::frame::{self, Encoding, NotFinite};

/// A small deterministic generator (xorshift), so the cases are fixed.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn q16(frame: &Frame) -> Result<Vec<u8>, NotFinite> {
    let mut out =
        vec![0u8; Encoding::Q16.frame_len(frame.vertex_count(), frame.normals().is_some())];
    frame::encode_q16(9, frame, &mut out)?;
    Ok(out)
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

#[test]
fn q16_values_on_the_grid_decode_exactly_with_their_integers() {
    // Per axis the range is 65535 steps of a power of two, so origin + q·step
    // is exact in f32 and every grid value must come back bit for bit.
    let steps = [1.0f32 / 256.0, 1.0 / 1024.0, 1.0 / 64.0];
    let origin = [-8.0f32, 3.0, -100.0];
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let n = 1001;
    let mut ks = Vec::new();
    let positions: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let k: [u16; 3] = std::array::from_fn(|_| match i {
                0 => 0,
                1 => 65535,
                _ => (rng.next() >> 48) as u16,
            });
            ks.push(k);
            std::array::from_fn(|a| origin[a] + f32::from(k[a]) * steps[a])
        })
        .collect();
    let f = Frame::from_vertices(positions.clone(), None);
    let bytes = q16(&f).unwrap();
    assert_eq!(
        bytes.len(),
        16 + 24 + n * 6,
        "header, range, 6 bytes a vertex"
    );
    let d = frame::decode(&bytes).unwrap();
    assert_eq!(d.seq, 9);
    assert_eq!(d.encoding, Encoding::Q16);
    assert_eq!(d.positions, positions);
    assert!(d.normals.is_none());
    for (v, k) in ks.iter().enumerate() {
        for (a, &q) in k.iter().enumerate() {
            assert_eq!(
                u16_at(&bytes, 40 + (v * 3 + a) * 2),
                q,
                "vertex {v} axis {a}"
            );
        }
    }
}

#[test]
fn q16_positions_are_within_half_a_step_and_normals_within_half_a_unit() {
    let mut rng = Rng(12345);
    let n = 5000;
    let positions: Vec<[f32; 3]> = (0..n)
        .map(|_| std::array::from_fn(|a| (rng.unit() - 0.5) * [2.0, 1.0, 0.3][a] + 0.7))
        .collect();
    let normals: Vec<[f32; 3]> = (0..n)
        .map(|_| {
            let v = glam::Vec3::new(rng.unit() - 0.5, rng.unit() - 0.5, rng.unit() - 0.5)
                .normalize_or(glam::Vec3::Z);
            v.to_array()
        })
        .collect();
    let f = Frame::from_vertices(positions.clone(), Some(normals.clone()));
    let bytes = q16(&f).unwrap();
    assert_eq!(bytes.len(), 16 + 24 + n * 12);
    let d = frame::decode(&bytes).unwrap();
    // The step, from the definition: the bounding box over 65535.
    let (lo, hi) = bbox(&positions);
    let mut worst = [0f32; 3];
    for (p, q) in positions.iter().zip(&d.positions) {
        for a in 0..3 {
            let step = (hi[a] - lo[a]) / 65535.0;
            let err = (p[a] - q[a]).abs();
            worst[a] = worst[a].max(err / step);
            // Half a step, plus the f32 rounding of origin + q·step.
            assert!(
                err <= 0.5 * step + 2.0 * f32::EPSILON * p[a].abs().max(1.0),
                "{p:?} {q:?}"
            );
        }
    }
    println!("q16 worst position error, in steps: {worst:?}");
    assert!(
        worst.iter().all(|w| *w > 0.3),
        "the test exercises rounding: {worst:?}"
    );
    let dn = d.normals.unwrap();
    let mut worst_n = 0f32;
    for (n, m) in normals.iter().zip(&dn) {
        for a in 0..3 {
            let err = (n[a] - m[a]).abs();
            worst_n = worst_n.max(err);
            assert!(err <= 0.5 / 32767.0 + 1e-7, "{n:?} {m:?}");
        }
    }
    println!(
        "q16 worst normal component error: {worst_n:e} (bound {:e})",
        0.5 / 32767.0
    );
    // The bytes themselves: the first normal component as snorm16.
    let first = i16::from_le_bytes([bytes[40 + n * 6], bytes[40 + n * 6 + 1]]);
    assert_eq!(first, (normals[0][0] * 32767.0).round() as i16);
}

#[test]
fn q16_a_flat_axis_has_a_zero_step_and_decodes_exactly() {
    let positions: Vec<[f32; 3]> = (0..100).map(|i| [i as f32, 2.5, -(i as f32)]).collect();
    let bytes = q16(&Frame::from_vertices(positions.clone(), None)).unwrap();
    let step_y = f32::from_le_bytes(bytes[32..36].try_into().unwrap());
    assert_eq!(step_y, 0.0);
    let d = frame::decode(&bytes).unwrap();
    assert!(d.positions.iter().all(|p| p[1] == 2.5));
    // An empty frame is a valid frame too.
    let empty = q16(&Frame::from_vertices(Vec::new(), None)).unwrap();
    assert_eq!(
        frame::decode(&empty).unwrap().positions,
        Vec::<[f32; 3]>::new()
    );
}

#[test]
fn q16_refuses_values_it_cannot_represent() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut p = vec![[0.0f32; 3]; 40];
        p[29][1] = bad;
        assert_eq!(q16(&Frame::from_vertices(p, None)), Err(NotFinite), "{bad}");
    }
    // Finite, but max − min overflows f32.
    let p = vec![[3e38f32, 0.0, 0.0], [-3e38, 0.0, 0.0]];
    assert_eq!(q16(&Frame::from_vertices(p, None)), Err(NotFinite));
    let mut n = vec![[0.0f32, 0.0, 1.0]; 3];
    n[2][0] = f32::NAN;
    assert_eq!(
        q16(&Frame::from_vertices(vec![[0.0; 3]; 3], Some(n))),
        Err(NotFinite)
    );
}

#[test]
fn f32_frames_written_into_a_used_buffer_are_exact_and_sized() {
    // f32_arrays overwrites a reused buffer without zeroing it: whatever
    // it held before must not show through, longer or shorter.
    let positions: Vec<[f32; 3]> = (0..7).map(|i| [i as f32, 0.5, -1.0]).collect();
    let normals: Vec<[f32; 3]> = (0..7).map(|_| [0.0, 1.0, 0.0]).collect();
    for held in [0usize, 3, 200, 10_000] {
        let mut buf = BytesMut::from(&vec![0xABu8; held][..]);
        let (pos, nrm) = frame::f32_arrays(5, 7, true, &mut buf).expect("an aligned buffer");
        pos.copy_from_slice(&positions);
        nrm.unwrap().copy_from_slice(&normals);
        assert_eq!(buf.len(), 16 + 7 * 24, "held {held}");
        let d = frame::decode(&buf).unwrap();
        assert_eq!((d.seq, d.encoding), (5, Encoding::F32));
        assert_eq!(d.positions, positions);
        assert_eq!(d.normals.as_deref(), Some(&normals[..]));
    }
}

#[test]
fn encodings_parse_by_name() {
    assert_eq!(Encoding::parse("f32"), Some(Encoding::F32));
    assert_eq!(Encoding::parse("q16"), Some(Encoding::Q16));
    assert_eq!(Encoding::parse("F32"), None);
    assert_eq!(Encoding::F32.frame_len(100, false), 1216);
    assert_eq!(Encoding::Q16.frame_len(100, false), 640);
}

fn hinted(frame: &Frame, hint: &mut frame::Q16Hint) -> Result<Vec<u8>, NotFinite> {
    let mut out = vec![0u8; Encoding::Q16.frame_len(frame.vertex_count(), false)];
    frame::encode_q16_hinted(3, frame, &mut out, hint)?;
    Ok(out)
}

#[test]
fn q16_streams_reuse_the_last_box_grown_by_a_sixteenth_while_it_fits() {
    let mut rng = Rng(777);
    let base: Vec<[f32; 3]> = (0..999)
        .map(|_| std::array::from_fn(|a| rng.unit() * [1.0, 2.0, 0.5][a]))
        .collect();
    let shifted =
        |d: f32| -> Vec<[f32; 3]> { base.iter().map(|p| [p[0] + d, p[1] - d, p[2]]).collect() };
    let mut hint = frame::Q16Hint::default();
    // First frame: its own bounding box.
    let first = hinted(&Frame::from_vertices(base.clone(), None), &mut hint).unwrap();
    let (lo, hi) = bbox(&base);
    let (origin, step) = q16_range(&first);
    assert_eq!(origin, lo);
    for a in 0..3 {
        assert_eq!(step[a], (hi[a] - lo[a]) / 65535.0);
    }
    // A small move stays inside the grown box: sent over it, within half
    // of its step, which is at most 4/3 of the tight one.
    let moved = shifted(0.01);
    let bytes = hinted(&Frame::from_vertices(moved.clone(), None), &mut hint).unwrap();
    let (origin, step) = q16_range(&bytes);
    for a in 0..3 {
        let pad = (hi[a] - lo[a]) / 16.0 + 4.0 * f32::EPSILON * lo[a].abs().max(hi[a].abs());
        assert_eq!(origin[a], lo[a] - pad, "axis {a}: the last box, grown");
        let (mlo, mhi) = bbox(&moved);
        assert!(step[a] <= (mhi[a] - mlo[a]) / 65535.0 * 4.0 / 3.0 * (1.0 + 1e-6));
    }
    let d = frame::decode(&bytes).unwrap();
    for (p, q) in moved.iter().zip(&d.positions) {
        for a in 0..3 {
            assert!(
                (p[a] - q[a]).abs() <= 0.5 * step[a] + 4.0 * f32::EPSILON,
                "{p:?} {q:?}"
            );
        }
    }
    // A jump out of it: the frame's own box again.
    let jumped = shifted(0.5);
    let bytes = hinted(&Frame::from_vertices(jumped.clone(), None), &mut hint).unwrap();
    assert_eq!(q16_range(&bytes).0, bbox(&jumped).0);
    // A frame that shrank to a small part of the box: its own box too.
    let small: Vec<[f32; 3]> = jumped
        .iter()
        .map(|p| [p[0] * 0.5, p[1] * 0.5, p[2] * 0.5])
        .collect();
    let bytes = hinted(&Frame::from_vertices(small.clone(), None), &mut hint).unwrap();
    assert_eq!(q16_range(&bytes).0, bbox(&small).0);
    // Not finite, with a hint: refused all the same.
    let mut bad = small.clone();
    bad[500][2] = f32::NAN;
    assert_eq!(
        hinted(&Frame::from_vertices(bad, None), &mut hint),
        Err(NotFinite)
    );
}

/// Frames of no and one vertex, f32 and q16, decode and read in place
/// (`frame::positions`) to what was encoded: an f32 frame of one vertex is
/// shorter than a q16 frame's header and range, which only q16 reads
/// (found by the `frame_decode` fuzzer).
#[test]
fn tiny_frames_decode_and_read_in_place() {
    for n in [0usize, 1, 2] {
        let positions: Vec<[f32; 3]> = (0..n).map(|v| [v as f32, 1.5, -2.0]).collect();
        let f = Frame::from_vertices(positions.clone(), None);
        let mut bytes = Vec::new();
        frame::encode(7, &f, &mut bytes);
        assert_eq!(bytes.len(), 16 + 12 * n);
        assert_eq!(frame::decode(&bytes).unwrap().positions, positions);
        assert_eq!(
            frame::positions(&bytes).unwrap().collect::<Vec<_>>(),
            positions
        );
        if n > 0 {
            let q = q16(&f).unwrap();
            let read: Vec<[f32; 3]> = frame::positions(&q).unwrap().collect();
            assert_eq!(read, frame::decode(&q).unwrap().positions);
            for (r, p) in read.iter().zip(&positions) {
                for a in 0..3 {
                    assert!(
                        (r[a] - p[a]).abs() <= 1e-4 * (1.0 + p[a].abs()),
                        "{r:?} {p:?}"
                    );
                }
            }
        }
    }
}
