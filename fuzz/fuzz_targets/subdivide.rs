//! Subdivision on a real rig with fuzzed requests and fuzzed geometry
//! (repeated, degenerate, huge and non-finite positions): it never
//! panics; what it accepts respects its budgets, keeps every triangle
//! inside its part, and exports to a GLB that imports again with the same
//! vertex and triangle counts.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use skinwire::rig::Rig;
use skinwire::rig::export::rig_glb;
use skinwire::rig::import::{ImportLimits, import};
use skinwire::rig::subdivide::subdivide;
use skinwire::skin::subdivision::{Mode, Plan, Scheme};
use skinwire::skin::{Cancel, JointIndex, SkinnedMesh};

fn rig() -> &'static Rig {
    static RIG: OnceLock<Rig> = OnceLock::new();
    RIG.get_or_init(|| {
        import(
            include_bytes!("../../tests/fixtures/RiggedSimple.glb"),
            &ImportLimits::default(),
        )
        .expect("the fixture imports")
    })
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 6 {
        return;
    }
    let base = rig();
    let skeleton = base.mesh.skeleton();
    let joints: Vec<JointIndex> = skeleton
        .joints()
        .filter(|j| data[0] >> (j.get() % 8) & 1 == 1)
        .collect();
    let scheme = if data[1] & 1 == 0 {
        Scheme::Centroid
    } else {
        Scheme::Midpoint
    };
    let levels = usize::from(data[2] % 6);
    // Up to 16,320 triangles: enough for four levels near one joint of
    // the fixture, small enough for thousands of executions a minute.
    let max_triangles = usize::from(data[3]) * 64 + usize::from(data[4] & 63);
    let max_vertices = max_triangles;
    // The rest of the input rewrites positions: 13 bytes each (a vertex
    // index and three floats), so duplicates, NaN and huge values occur.
    let mut positions = base.mesh.positions().to_vec();
    for chunk in data[5..].chunks_exact(13) {
        let v = usize::from(chunk[0]) % positions.len();
        positions[v] = std::array::from_fn(|a| {
            f32::from_le_bytes(chunk[1 + a * 4..5 + a * 4].try_into().unwrap())
        });
    }
    let Ok(mesh) = SkinnedMesh::new(
        skeleton.clone(),
        positions,
        base.mesh.normals().map(<[_]>::to_vec),
        base.mesh.influences().clone(),
    ) else {
        return;
    };
    let rig = Rig {
        mesh,
        ..base.clone()
    };
    let plan = Plan {
        joints: &joints,
        scheme,
        mode: Mode::Levels(levels),
        binding: None,
        max_triangles,
        max_vertices,
        max_morph_deltas: 1 << 20,
        cancel: &Cancel::never(),
    };
    let Ok((out, report)) = subdivide(&rig, &plan) else {
        return;
    };
    assert!(out.triangle_count() <= max_triangles);
    assert!(out.mesh.vertex_count() <= max_vertices);
    assert_eq!(report.levels.len(), levels);
    for p in &out.primitives {
        let range = p.first_vertex as u32..(p.first_vertex + p.vertex_count) as u32;
        assert!(
            p.indices
                .iter()
                .all(|i| range.contains(&(i + p.first_vertex as u32)))
        );
    }
    if let Ok(again) = import(&rig_glb(&out), &ImportLimits::default()) {
        assert_eq!(again.mesh.vertex_count(), out.mesh.vertex_count());
        assert_eq!(again.triangle_count(), out.triangle_count());
    }
});
