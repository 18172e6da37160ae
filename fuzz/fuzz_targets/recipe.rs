//! The frame-recipe decoder (what replicas send each other) on arbitrary
//! bytes: it never panics, a recipe is decoded only for the skeleton size
//! it names, and what decodes re-encodes to a recipe that decodes to the
//! same head and pose.
#![no_main]

use libfuzzer_sys::fuzz_target;
use skinwire::skin::Pose;
use skinwire::wire::recipe::{decode, encode};

fuzz_target!(|data: &[u8]| {
    // The skeleton size the recipe names (bytes 10..12 without a q16
    // hint), capped, so that decoding can succeed.
    let joints = data
        .get(10..12)
        .map_or(0, |b| usize::from(u16::from_le_bytes([b[0], b[1]])))
        .min(512);
    for n in [joints, 3] {
        let mut pose = Pose::rest(n);
        let Some(head) = decode(data, &mut pose) else {
            assert_eq!(
                pose,
                Pose::rest(n),
                "a refused recipe leaves the pose alone"
            );
            continue;
        };
        let mut bytes = Vec::new();
        encode(&head, &pose, &mut bytes);
        let mut again = Pose::rest(n);
        assert_eq!(decode(&bytes, &mut again), Some(head));
        assert_eq!(again, pose);
    }
});
