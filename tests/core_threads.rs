//! Single- and multi-threaded deformation give the same bits.

mod common;

use common::{backends, fast, pose_each};
use glam::Quat;
use skinwire::procedural::bench_mesh;
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{
    BonesBlendingBinding, BonesBlendingConfig, Method, PARALLEL_THRESHOLD, Threads,
};

#[test]
fn single_and_multi_threaded_results_are_bit_identical() {
    // Large enough to split into several tasks; an odd count so the last
    // task and the last SIMD block are partial.
    let mesh = bench_mesh(3 * PARALLEL_THRESHOLD + 1237, 24, 4).unwrap();
    let binding = BonesBlendingBinding::build(&mesh, &BonesBlendingConfig::default()).unwrap();
    let pose = pose_each(&mesh, |j| RawJointPose {
        delta_rotation: Some(
            Quat::from_euler(glam::EulerRot::ZYX, 0.2, 0.1 * j as f32, 0.05).to_array(),
        ),
        ..Default::default()
    });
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
            let one = fast(&mesh, &pose, method, true, backend, Threads::Single).unwrap();
            let many =
                pool.install(|| fast(&mesh, &pose, method, true, backend, Threads::Auto).unwrap());
            let bits =
                |v: &Vec<[f32; 3]>| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&one.0),
                bits(&many.0),
                "{} {} positions differ",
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
