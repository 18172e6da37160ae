//! Morph targets in the core: a morphed frame from every kernel set and
//! path equals the reference skinning of a mesh whose bind vertices were
//! morphed densely, here, from the targets' own lists (glTF's order:
//! morph in bind space, then skin); zero weights change nothing, bit for
//! bit; bad targets and weights are refused; compact (16-bit) deltas stay
//! within `DELTA_TOLERANCE` of the f32 sum, and large deltas stay exact.

use crate::common;

use common::{backends, bbox_diagonal, max_dist};
use glam::{Quat, Vec3};
use skinwire::procedural::{SplitMix, bench_mesh};
use skinwire::skin::{
    BonesBlendingBinding, BonesBlendingConfig, DELTA_TOLERANCE, DeformOptions, Frame, JointCache,
    LbsPath, Method, Pose, SkinError, SkinnedMesh, SparseTarget, Threads, deform_with, reference,
};

/// Three overlapping targets: a dense block with normal deltas, one in ten
/// vertices spread over the mesh, and a block that overlaps the first.
fn targets(n: usize) -> Vec<SparseTarget> {
    let mut rng = SplitMix(7);
    let mut delta = || [rng.signed() * 0.2, rng.signed() * 0.2, rng.signed() * 0.2];
    let block = |a: usize, b: usize| (a as u32..b.min(n) as u32).collect::<Vec<_>>();
    let a = block(n / 10, n / 10 + n / 5);
    let b: Vec<u32> = (0..n as u32).step_by(10).collect();
    let c = block(n / 5, n / 5 + n / 8);
    vec![
        SparseTarget {
            positions: a.iter().map(|_| delta()).collect(),
            normals: Some(a.iter().map(|_| delta()).collect()),
            vertices: a,
        },
        SparseTarget {
            positions: b.iter().map(|_| delta()).collect(),
            normals: None,
            vertices: b,
        },
        SparseTarget {
            positions: c.iter().map(|_| delta()).collect(),
            normals: Some(c.iter().map(|_| delta()).collect()),
            vertices: c,
        },
    ]
}

/// The mesh with its bind vertices morphed at `weights`, summed here from
/// the targets' lists (not through `MorphTargets`).
fn morphed_mesh(mesh: &SkinnedMesh, targets: &[SparseTarget], weights: &[f32]) -> SkinnedMesh {
    let mut pos = mesh.positions().to_vec();
    let mut nrm = mesh.normals().unwrap().to_vec();
    for (t, w) in targets.iter().zip(weights) {
        for (k, &v) in t.vertices.iter().enumerate() {
            let v = v as usize;
            pos[v] = (Vec3::from(pos[v]) + *w * Vec3::from(t.positions[k])).to_array();
            if let Some(ns) = &t.normals {
                nrm[v] = (Vec3::from(nrm[v]) + *w * Vec3::from(ns[k])).to_array();
            }
        }
    }
    SkinnedMesh::new(
        mesh.skeleton().clone(),
        pos,
        Some(nrm),
        mesh.influences().clone(),
    )
    .unwrap()
}

fn pose(mesh: &SkinnedMesh) -> Pose {
    let skel = mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    for j in skel.joints() {
        let axis = Vec3::new(0.3, 1.0, 0.2 * j.get() as f32).normalize();
        let q = Quat::from_axis_angle(axis, 0.25 + 0.05 * j.get() as f32);
        pose.joint_mut(j).rotation = Some(skinwire::skin::UnitQuat::from_normalised(q).unwrap());
    }
    pose
}

/// Every backend, path, method and normal choice, at two weight sets, on
/// a small mesh, one with six influences per vertex (the wide table) and
/// one large enough for all threads and the grouped path.
#[test]
fn morphed_frames_equal_the_reference_of_the_morphed_mesh() {
    for (vertices, joints, influences) in [(3_000, 16, 4), (3_000, 12, 6), (40_000, 16, 2)] {
        let list = targets(vertices);
        let mesh = bench_mesh(vertices, joints, influences)
            .unwrap()
            .with_morph_targets(&list)
            .unwrap();
        let moved = mesh.morph_targets().unwrap().moved_vertices();
        assert!(moved < vertices, "the targets are sparse ({moved} moved)");
        let binding = BonesBlendingBinding::build(&mesh, &BonesBlendingConfig::default()).unwrap();
        assert!(binding.bound_vertices() > 0);
        let mut pose = pose(&mesh);
        let mut worst = 0f32;
        for weights in [[0.8, -0.5, 0.0], [0.3, 0.7, 1.2]] {
            pose.set_morph_weights(&weights);
            let target = morphed_mesh(&mesh, &list, &weights);
            let tol = 2e-5 * bbox_diagonal(target.positions());
            for method in [
                Method::Rigid,
                Method::Lbs,
                Method::Dqs,
                Method::BonesBlending(&binding),
            ] {
                for normals in [false, true] {
                    let want = reference::deform(&target, &pose, method, normals).unwrap();
                    for backend in backends() {
                        for path in [None, Some(LbsPath::PerVertex), Some(LbsPath::Grouped)] {
                            let options = DeformOptions {
                                threads: Threads::Auto,
                                backend,
                                path,
                            };
                            let mut cache = JointCache::new(mesh.skeleton());
                            let mut frame = Frame::new(vertices, normals);
                            deform_with(&mesh, &pose, method, &mut cache, &mut frame, options)
                                .unwrap();
                            let label = format!(
                                "{vertices}v K={influences} {} {backend:?} {path:?} normals {normals} w {weights:?}",
                                method.kind().as_str()
                            );
                            let d = max_dist(frame.positions(), &want.positions);
                            assert!(d <= tol, "{label}: positions off by {d} (tolerance {tol})");
                            if normals {
                                let dn = max_dist(
                                    frame.normals().unwrap(),
                                    want.normals.as_ref().unwrap(),
                                );
                                assert!(dn <= 1e-4, "{label}: normals off by {dn}");
                            }
                            worst = worst.max(d / tol);
                        }
                    }
                }
            }
        }
        println!(
            "{vertices} vertices, K={influences}: worst position error {worst:.3} of the tolerance"
        );
    }
}

/// All weights zero, or none given: exactly the frame of the mesh
/// without targets, bit for bit.
#[test]
fn zero_weights_change_nothing() {
    let plain_mesh = bench_mesh(5_000, 16, 4).unwrap();
    let mesh = plain_mesh
        .clone()
        .with_morph_targets(&targets(5_000))
        .unwrap();
    let mut pose = pose(&mesh);
    for method in [Method::Lbs, Method::Dqs, Method::Rigid] {
        let mut cache = JointCache::new(mesh.skeleton());
        let mut plain = Frame::new(5_000, true);
        pose.set_morph_weights(&[]);
        deform_with(
            &plain_mesh,
            &pose,
            method,
            &mut cache,
            &mut plain,
            DeformOptions::default(),
        )
        .unwrap();
        for weights in [&[][..], &[0.0; 3][..]] {
            pose.set_morph_weights(weights);
            let mut frame = Frame::new(5_000, true);
            deform_with(
                &mesh,
                &pose,
                method,
                &mut cache,
                &mut frame,
                DeformOptions::default(),
            )
            .unwrap();
            assert_eq!(frame, plain, "{} {weights:?}", method.kind().as_str());
        }
    }
}

/// At the rest pose a frame is the morphed bind mesh itself, so the morph
/// pass's error can be read against the sum written out in f64: a target
/// of deltas just small enough for the compact layout is off by at most
/// its weight times the tolerance (and by more than rounding, so the
/// layout was used); a target of deltas too large for it is as exact as
/// f32 addition.
#[test]
fn compact_deltas_stay_within_the_tolerance_and_large_ones_stay_exact() {
    let n = 3_000;
    let mesh = bench_mesh(n, 16, 4).unwrap();
    let tol = DELTA_TOLERANCE as f64 * bbox_diagonal(mesh.positions()) as f64;
    // Compact needs max|d|/32767/2 <= tol: 0.9 of that bound, and 3x it.
    let (small, large) = (0.9 * 65534.0 * tol, 3.0 * 65534.0 * tol);
    let mut rng = SplitMix(11);
    let mut target = |a: u32, b: u32, size: f64| {
        let vertices: Vec<u32> = (a..b).collect();
        let positions = vertices
            .iter()
            .map(|_| [0; 3].map(|_: i32| (rng.signed() as f64 * size) as f32))
            .collect();
        SparseTarget {
            vertices,
            positions,
            normals: None,
        }
    };
    let list = vec![target(0, 1_000, small), target(500, 1_500, large)];
    let weights = [0.7f32, -1.3];
    let mesh = mesh.with_morph_targets(&list).unwrap();
    let mut want: Vec<[f64; 3]> = mesh.positions().iter().map(|p| p.map(f64::from)).collect();
    for (t, w) in list.iter().zip(weights) {
        for (k, &v) in t.vertices.iter().enumerate() {
            (0..3).for_each(|c| want[v as usize][c] += w as f64 * t.positions[k][c] as f64);
        }
    }
    let reach = mesh
        .positions()
        .iter()
        .flatten()
        .fold(0f32, |m, c| m.max(c.abs()));
    let rounding = 8.0 * f32::EPSILON as f64 * reach as f64;
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    pose.set_morph_weights(&weights);
    for backend in backends() {
        for path in [Some(LbsPath::PerVertex), Some(LbsPath::Grouped)] {
            let mut frame = Frame::new(n, false);
            let mut cache = JointCache::new(mesh.skeleton());
            let options = DeformOptions {
                threads: Threads::Single,
                backend,
                path,
            };
            deform_with(&mesh, &pose, Method::Lbs, &mut cache, &mut frame, options).unwrap();
            let err = |range: std::ops::Range<usize>| {
                range
                    .flat_map(|v| (0..3).map(move |c| (v, c)))
                    .map(|(v, c)| (frame.positions()[v][c] as f64 - want[v][c]).abs())
                    .fold(0f64, f64::max)
            };
            let label = format!("{backend:?} {path:?}");
            let (compact, both, exact) = (err(0..500), err(500..1_000), err(1_000..1_500));
            assert!(
                compact <= 0.7 * tol + rounding,
                "{label}: compact off by {compact}"
            );
            assert!(
                compact > 0.05 * 0.7 * tol,
                "{label}: compact layout unused ({compact})"
            );
            assert!(
                both <= 0.7 * tol + rounding,
                "{label}: overlap off by {both}"
            );
            assert!(exact <= rounding, "{label}: large deltas off by {exact}");
            assert!(err(1_500..n) <= rounding, "{label}: unmoved vertices moved");
        }
    }
}

/// Targets that break a rule, and weights that do, are refused with the
/// target named.
#[test]
fn bad_targets_and_weights_are_refused() {
    let mesh = bench_mesh(100, 4, 2).unwrap();
    let one = |vertices: Vec<u32>, positions: Vec<[f32; 3]>| SparseTarget {
        vertices,
        positions,
        normals: None,
    };
    let cases = [
        (one(vec![3, 2], vec![[0.0; 3]; 2]), "not strictly ascending"),
        (one(vec![2, 2], vec![[0.0; 3]; 2]), "not strictly ascending"),
        (
            one(vec![100], vec![[0.0; 3]]),
            "past the mesh's 100 vertices",
        ),
        (
            one(vec![1, 2], vec![[0.0; 3]]),
            "1 position deltas for 2 vertices",
        ),
        (
            one(vec![5], vec![[f32::NAN, 0.0, 0.0]]),
            "vertex 5: position delta is not finite",
        ),
    ];
    for (bad, why) in cases {
        let good = one(vec![0], vec![[1.0; 3]]);
        let err = mesh.clone().with_morph_targets(&[good, bad]).unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, SkinError::BadMorphTarget { target: 1, .. }) && text.contains(why),
            "{text}"
        );
    }
    let mesh = mesh
        .with_morph_targets(&[one(vec![0, 1], vec![[1.0; 3]; 2])])
        .unwrap();
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let mut cache = JointCache::new(mesh.skeleton());
    let mut frame = Frame::new(100, false);
    for (weights, why) in [
        (&[0.5, 0.5][..], "2 morph weights for 1 morph targets"),
        (
            &[f32::INFINITY][..],
            "morph target 0: weight inf is not a finite number within ±10000",
        ),
        (
            &[2e4][..],
            "morph target 0: weight 20000 is not a finite number within ±10000",
        ),
    ] {
        pose.set_morph_weights(weights);
        let err = deform_with(
            &mesh,
            &pose,
            Method::Lbs,
            &mut cache,
            &mut frame,
            DeformOptions::default(),
        )
        .unwrap_err();
        assert_eq!(err.to_string(), why);
    }
}
