//! The `SKW1` frame decoder on arbitrary bytes: it never panics, what
//! decodes is exactly as long as its layout says (bounds trailer
//! included), and it re-encodes (f32 layout) to a frame that decodes to
//! the same positions and normals.
#![no_main]

use libfuzzer_sys::fuzz_target;
use skinwire::skin::Frame;
use skinwire::wire::frame::{BOUNDS_LEN, Encoding, decode, encode};

fuzz_target!(|data: &[u8]| {
    let Some(d) = decode(data) else {
        return;
    };
    // An f32 frame may end with its bounds trailer (flag bit 4).
    let trailer = if d.bounds.is_some() { BOUNDS_LEN } else { 0 };
    assert_eq!(
        data.len(),
        d.encoding.frame_len(d.positions.len(), d.normals.is_some()) + trailer
    );
    let frame = Frame::from_vertices(d.positions.clone(), d.normals.clone());
    let mut bytes = Vec::new();
    encode(d.seq, &frame, &mut bytes);
    let again = decode(&bytes).expect("an encoded frame decodes");
    assert_eq!(again.encoding, Encoding::F32);
    assert_eq!(again.seq, d.seq);
    let bits = |v: &[[f32; 3]]| v.iter().map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
    assert_eq!(bits(&again.positions), bits(&d.positions));
    assert_eq!(
        again.normals.as_deref().map(bits),
        d.normals.as_deref().map(bits)
    );
});
