//! The glTF/GLB importer on arbitrary bytes. Invariants: it never panics;
//! what imports, exports to a GLB that imports again to the same rig
//! (vertices, triangles, joints, clips, rest positions bit for bit). Run
//! with `-rss_limit_mb` so an input that makes the importer allocate far
//! more than its limits allow is a finding (fuzz/README.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use skinwire::rig::Rig;
use skinwire::rig::export::rig_glb;
use skinwire::rig::import::{ImportLimits, import};

/// Small limits keep each execution fast; the bounds scale with them.
const LIMITS: ImportLimits = ImportLimits {
    vertices: 65_536,
    joints: 256,
    influences: 16,
    nodes: 4096,
    depth: 64,
    morph_deltas: 1 << 20,
    center_terms: 1 << 22,
};

/// Vertices, triangles, joints (name, parent) and clip names.
type Shape = (usize, usize, Vec<(String, Option<usize>)>, Vec<String>);

fn shape(r: &Rig) -> Shape {
    let s = r.summary();
    (
        s.vertex_count,
        s.triangle_count,
        s.joints.into_iter().map(|j| (j.name, j.parent)).collect(),
        // What export writes: clips with a joint channel (glTF needs one;
        // the rig's GLB carries no morph targets, so no weight channels).
        r.clips
            .iter()
            .filter(|c| !c.channels().is_empty())
            .map(|c| c.name().to_owned())
            .collect(),
    )
}

fuzz_target!(|data: &[u8]| {
    let Ok(rig) = import(data, &LIMITS) else {
        return;
    };
    let glb = rig_glb(&rig);
    let again = import(&glb, &LIMITS).expect("an exported rig imports again");
    assert_eq!(shape(&again), shape(&rig));
    let bits = |r: &Rig| -> Vec<[u32; 3]> {
        r.mesh
            .positions()
            .iter()
            .map(|p| p.map(f32::to_bits))
            .collect()
    };
    assert_eq!(bits(&again), bits(&rig), "rest positions survive export");
});
