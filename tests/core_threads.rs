//! Single- and multi-threaded deformation give the same bits, with and
//! without morph targets (whose pass splits its touched vertices over the
//! threads too).

use crate::common;

use common::{backends, fast, pose_each};
use glam::Quat;
use skinwire::procedural::{SplitMix, bench_mesh};
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{
    BonesBlendingBinding, BonesBlendingConfig, Method, PARALLEL_THRESHOLD, SkinnedMesh,
    SparseTarget, Threads,
};

/// Targets that touch many vertices together (so the morph pass splits
/// them over the threads): two overlapping blocks with normal deltas, and
/// every seventh vertex, with runs that cross any chunk boundary.
fn with_targets(mesh: SkinnedMesh) -> SkinnedMesh {
    let n = mesh.vertex_count() as u32;
    let mut rng = SplitMix(3);
    let mut target = |vertices: Vec<u32>, normals: bool| {
        let mut delta = || [rng.signed() * 0.1, rng.signed() * 0.1, rng.signed() * 0.1];
        SparseTarget {
            positions: vertices.iter().map(|_| delta()).collect(),
            normals: normals.then(|| vertices.iter().map(|_| delta()).collect()),
            vertices,
        }
    };
    let list = vec![
        target((n / 9..n / 2).collect(), true),
        target((n / 3..n - 5).collect(), true),
        target((0..n).step_by(7).collect(), false),
    ];
    mesh.with_morph_targets(&list).unwrap()
}

#[test]
fn single_and_multi_threaded_results_are_bit_identical() {
    // Large enough to split into several tasks; an odd count so the last
    // task and the last SIMD block are partial.
    let plain = bench_mesh(3 * PARALLEL_THRESHOLD + 1237, 24, 4).unwrap();
    for mesh in [plain.clone(), with_targets(plain)] {
        same_bits_on_any_threads(&mesh);
    }
}

fn same_bits_on_any_threads(mesh: &SkinnedMesh) {
    let morphing = mesh.morph_targets().is_some();
    let binding = BonesBlendingBinding::build(mesh, &BonesBlendingConfig::default()).unwrap();
    let mut pose = pose_each(mesh, |j| RawJointPose {
        delta_rotation: Some(
            Quat::from_euler(glam::EulerRot::ZYX, 0.2, 0.1 * j as f32, 0.05).to_array(),
        ),
        ..Default::default()
    });
    if morphing {
        pose.set_morph_weights(&[0.6, -0.4, 1.1]);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(4)
        .build()
        .unwrap();
    for backend in backends() {
        for method in [
            Method::Rigid,
            Method::Lbs,
            Method::Dqs,
            Method::BonesBlending(&binding),
        ] {
            let one = fast(mesh, &pose, method, true, backend, Threads::Single).unwrap();
            let many =
                pool.install(|| fast(mesh, &pose, method, true, backend, Threads::Auto).unwrap());
            let bits =
                |v: &Vec<[f32; 3]>| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&one.0),
                bits(&many.0),
                "{} {} positions differ (morphing: {morphing})",
                method.kind().as_str(),
                backend.as_str()
            );
            assert_eq!(
                bits(one.1.as_ref().unwrap()),
                bits(many.1.as_ref().unwrap()),
                "normals differ"
            );
        }
    }
}
