//! Zero heap allocations per frame after warm-up, proven with a counting
//! global allocator. This file is its own test binary so that no other test
//! allocates while it counts.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use glam::Quat;
use skinwire::procedural::bench_mesh;
use skinwire::skin::clip::{Channel, Clip, Interpolation, Property, Wrap};
use skinwire::skin::{
    BonesBlendingBinding, BonesBlendingConfig, Frame, JointCache, Method, Pose, SkinnedMesh,
    SparseTarget, deform,
};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator and only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// 1,000 frames of every method, with and without normals, on a mesh large
/// enough to run on all threads and one small enough to run on one, with the
/// pose sampled from a clip each frame: not one allocation after warm-up.
///
/// The frames run inside a rayon pool, as they do in the service and the
/// bench: a parallel loop started from outside any pool goes through rayon's
/// global injector queue, which allocates a block per 63 jobs it carries.
/// Inside the pool, work is split through the workers' own deques, which do
/// not allocate once grown.
#[test]
fn deform_allocates_nothing_after_warm_up() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    pool.install(|| {
        // Start every worker and let it settle before anything is counted:
        // thread start-up allocates (thread-locals, stacks' bookkeeping).
        for _ in 0..10 {
            rayon::broadcast(|_| std::hint::black_box(0));
        }
        run_frames()
    });
}

fn run_frames() {
    for vertices in [5_000, 100_000] {
        let mesh = bench_mesh(vertices, 16, 4).unwrap();
        // Centers for `cor`: any points serve a count of allocations.
        let centers = skinwire::skin::centers::Centers::from_points(
            mesh.positions()
                .iter()
                .enumerate()
                .map(|(v, p)| (v % 9 != 4).then_some([p[0] + 0.1, p[1], p[2]])),
        )
        .unwrap();
        let mesh = mesh.with_centers(centers).unwrap();
        let binding = BonesBlendingBinding::build(&mesh, &BonesBlendingConfig::default()).unwrap();
        assert!(binding.bound_vertices() > 0);
        let skel = mesh.skeleton();
        let channels = skel
            .joints()
            .map(|j| {
                let q = Quat::from_rotation_z(0.5 + 0.1 * j.get() as f32);
                let mut v = Quat::IDENTITY.to_array().to_vec();
                v.extend_from_slice(&q.to_array());
                Channel::new(
                    j,
                    Property::Rotation,
                    Interpolation::Linear,
                    vec![0.0, 1.0],
                    v,
                )
                .unwrap()
            })
            .collect();
        let clip = Clip::new("wave", channels);
        let mut cache = JointCache::new(skel);
        let mut pose = Pose::for_skeleton(skel);
        for normals in [false, true] {
            let mut frame = Frame::new(mesh.vertex_count(), normals);
            for method in [
                Method::Rigid,
                Method::Lbs,
                Method::Dqs,
                Method::Cor,
                Method::BonesBlending(&binding),
            ] {
                // Warm-up: first frame may size the cache's per-method parts
                // and let rayon start its threads.
                for i in 0..3 {
                    clip.sample_into(i as f32 * 0.1, Wrap::Loop, &mut pose);
                    deform(&mesh, &pose, method, &mut cache, &mut frame).unwrap();
                }
                let before = ALLOCATIONS.load(Ordering::SeqCst);
                for i in 0..1000 {
                    clip.sample_into(i as f32 / 60.0, Wrap::Loop, &mut pose);
                    deform(&mesh, &pose, method, &mut cache, &mut frame).unwrap();
                }
                let after = ALLOCATIONS.load(Ordering::SeqCst);
                println!(
                    "{} vertices, {}, normals {normals}: {} allocations in 1000 frames",
                    vertices,
                    method.kind().as_str(),
                    after - before
                );
                assert_eq!(after - before, 0, "{} allocated", method.kind().as_str());
            }
        }
        morphed_frames(&mesh, &binding, &clip);
        layered_frames(&mesh, &clip);
    }
}

/// Frames posed from clip layers (two override layers, one masked, and an
/// additive one) blend and deform without allocating after the first.
fn layered_frames(mesh: &SkinnedMesh, clip: &Clip) {
    use skinwire::skin::layer::{Blend, ClipSample, JointMask, Layer, LayerScratch, blend_layers};
    let skel = mesh.skeleton();
    let mask = JointMask::new(skel, &[skel.index(skel.len() / 2).unwrap()]);
    let mut scratch = LayerScratch::default();
    let mut cache = JointCache::new(skel);
    let mut pose = Pose::for_skeleton(skel);
    let mut frame = Frame::new(mesh.vertex_count(), false);
    let mut run = |i: usize| {
        let at = |time| ClipSample {
            clip,
            time,
            wrap: Wrap::Loop,
        };
        let t = i as f32 / 60.0;
        let layers = [
            Layer {
                sample: at(t),
                weight: 0.6,
                blend: Blend::Override,
                mask: None,
            },
            Layer {
                sample: at(t + 0.3),
                weight: 0.8,
                blend: Blend::Override,
                mask: Some(&mask),
            },
            Layer {
                sample: at(t * 2.0),
                weight: 0.5,
                blend: Blend::Additive {
                    reference: ClipSample::first_key(clip),
                },
                mask: None,
            },
        ];
        blend_layers(skel, &layers, &[], &mut scratch, &mut pose).unwrap();
        deform(mesh, &pose, Method::Lbs, &mut cache, &mut frame).unwrap();
    };
    for i in 0..3 {
        run(i);
    }
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for i in 0..300 {
        run(i);
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    println!(
        "{} vertices, layered lbs: {} allocations in 300 frames",
        mesh.vertex_count(),
        after - before
    );
    assert_eq!(after - before, 0, "layered frames allocated");
}

/// The same with morph targets: weights that change every frame, and
/// targets that turn on and off (more or fewer spans), allocate nothing
/// after the first morphed frame.
fn morphed_frames(mesh: &SkinnedMesh, binding: &BonesBlendingBinding, clip: &Clip) {
    let n = mesh.vertex_count() as u32;
    let target = |start: u32, step: usize| {
        let vertices: Vec<u32> = (start..n).step_by(step).collect();
        SparseTarget {
            positions: vertices
                .iter()
                .map(|v| [0.01 * (*v % 7) as f32, 0.0, 0.02])
                .collect(),
            normals: Some(vertices.iter().map(|_| [0.0, 0.1, 0.0]).collect()),
            vertices,
        }
    };
    let targets = [target(0, 3), target(n / 2, 1), target(5, 40)];
    let mesh = mesh.clone().with_morph_targets(&targets).unwrap();
    let skel = mesh.skeleton();
    let mut cache = JointCache::new(skel);
    let mut pose = Pose::for_skeleton(skel);
    pose.set_morph_weights(&[0.0; 3]);
    let weights = |i: usize| {
        [
            (i % 3) as f32 * 0.5,
            if i.is_multiple_of(2) { 0.7 } else { 0.0 },
            1.0,
        ]
    };
    for normals in [false, true] {
        let mut frame = Frame::new(mesh.vertex_count(), normals);
        for method in [
            Method::Rigid,
            Method::Lbs,
            Method::Dqs,
            Method::Cor,
            Method::BonesBlending(binding),
        ] {
            for i in 0..3 {
                clip.sample_into(i as f32 * 0.1, Wrap::Loop, &mut pose);
                pose.morph_weights_mut().copy_from_slice(&weights(i));
                deform(&mesh, &pose, method, &mut cache, &mut frame).unwrap();
            }
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            for i in 0..300 {
                clip.sample_into(i as f32 / 60.0, Wrap::Loop, &mut pose);
                pose.morph_weights_mut().copy_from_slice(&weights(i));
                deform(&mesh, &pose, method, &mut cache, &mut frame).unwrap();
            }
            let after = ALLOCATIONS.load(Ordering::SeqCst);
            println!(
                "{} vertices, morphed {}, normals {normals}: {} allocations in 300 frames",
                mesh.vertex_count(),
                method.kind().as_str(),
                after - before
            );
            assert_eq!(
                after - before,
                0,
                "morphed {} allocated",
                method.kind().as_str()
            );
        }
    }
}
