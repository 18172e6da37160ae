//! The `cor` method (centers of rotation, issue 29) through `deform`: every
//! kernel set, on one thread and on many, against the scalar formula
//! (`centers::deform_vertex`, which the reference runs) on random rigs with
//! local triangles, on an arm at a twist and a bend, with vertices past
//! four influences, and with morph targets (morph in bind space, then
//! skin, centers unchanged); bit-identical across thread counts; refused on
//! a mesh without centers.

use crate::common;

use common::{backends, fast, max_dist, pose_each};
use glam::{Quat, Vec3};
use skinwire::procedural::{ArmSpec, SplitMix, bench_mesh, cylinder_arm, cylinder_arm_triangles};
use skinwire::skin::centers::{Centers, SIGMA};
use skinwire::skin::hits::Triangles;
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{
    Backend, Cancel, DeformOptions, Frame, JointCache, LbsPath, Method, MethodKind,
    PARALLEL_THRESHOLD, Pose, SkinError, SkinnedMesh, SparseTarget, Threads, deform_with,
    kernel_name, reference,
};

/// Triangles over runs of neighbouring vertices, as a real mesh's are:
/// `(v, v+1, v+2)` and `(v, v+2, v+3)` for every other `v`.
fn strip_triangles(n: usize) -> Triangles {
    let corners: Vec<[u32; 3]> = (0..n.saturating_sub(3) as u32)
        .step_by(2)
        .flat_map(|v| [[v, v + 1, v + 2], [v, v + 2, v + 3]])
        .collect();
    Triangles::new(corners, n).unwrap()
}

/// `mesh` with the centers its own bind vertices, weights and `tris` give.
fn with_computed_centers(mesh: SkinnedMesh, tris: &Triangles) -> SkinnedMesh {
    let c = Centers::compute(
        mesh.positions(),
        mesh.influences(),
        tris,
        SIGMA,
        &Cancel::never(),
    )
    .unwrap();
    // One influence everywhere: no center anywhere, and `cor` is LBS.
    let blended = mesh.influences().max_influences() > 1;
    assert_eq!(c.with_center() > 0, blended, "{} centers", c.with_center());
    mesh.with_centers(c).unwrap()
}

/// The test arm with `rings` rings of `segments`, and its centers.
fn arm(rings: usize, segments: usize) -> SkinnedMesh {
    let spec = ArmSpec {
        rings,
        segments,
        ..ArmSpec::default()
    };
    let mesh = cylinder_arm(spec).unwrap();
    let tris = Triangles::new(cylinder_arm_triangles(spec), mesh.vertex_count()).unwrap();
    with_computed_centers(mesh, &tris)
}

fn random_pose(mesh: &SkinnedMesh, seed: u64) -> Pose {
    pose_each(mesh, |j| {
        let mut rng = SplitMix(seed * 1000 + j as u64);
        let axis = Vec3::new(rng.signed(), rng.signed(), rng.signed()).normalize_or(Vec3::Y);
        RawJointPose {
            delta_rotation: Some(Quat::from_axis_angle(axis, 2.5 * rng.signed()).to_array()),
            ..Default::default()
        }
    })
}

/// Every kernel set, one thread and all, against the reference: positions
/// within `tol` of the mesh's size, normals within `tol` (unit vectors).
fn kernels_match_reference(mesh: &SkinnedMesh, pose: &Pose, tol: f32, what: &str) {
    let want = reference::deform(mesh, pose, Method::Cor, true).unwrap();
    let size = skinwire::skin::reference::bbox_diagonal(&want.positions).max(1.0);
    for backend in backends() {
        for threads in [Threads::Single, Threads::Auto] {
            let (p, n) = fast(mesh, pose, Method::Cor, true, backend, threads).unwrap();
            let dp = max_dist(&p, &want.positions) / size;
            let dn = max_dist(&n.unwrap(), want.normals.as_ref().unwrap());
            assert!(
                dp <= tol && dn <= tol,
                "{what} {backend:?} {threads:?}: positions off by {dp:e} of the size, normals by {dn:e}"
            );
        }
    }
}

#[test]
fn kernels_equal_the_scalar_formula_on_random_rigs() {
    for (round, k) in [1, 2, 3, 4].into_iter().enumerate() {
        let n = 900 + 37 * round;
        let mesh = bench_mesh(n, 9, k).unwrap();
        let mesh = with_computed_centers(mesh, &strip_triangles(n));
        for seed in 0..3 {
            let pose = random_pose(&mesh, 100 * round as u64 + seed);
            kernels_match_reference(&mesh, &pose, 2e-5, &format!("K={k} seed {seed}"));
        }
    }
}

#[test]
fn kernels_equal_the_scalar_formula_past_four_influences() {
    let n = 700;
    let skeleton = bench_mesh(8, 12, 1).unwrap().skeleton().clone();
    let mut rng = SplitMix(41);
    let mut b = skinwire::skin::bindings::InfluencesBuilder::new(skeleton.len());
    let positions: Vec<[f32; 3]> = (0..n)
        .map(|v| [v as f32 * 0.01, rng.signed() * 0.3, rng.signed() * 0.3])
        .collect();
    let normals: Vec<[f32; 3]> = (0..n)
        .map(|_| {
            Vec3::new(rng.signed(), rng.signed(), 1.0)
                .normalize()
                .to_array()
        })
        .collect();
    for v in 0..n {
        // Every fifth vertex has six influences, the rest two to four.
        let k = if v % 5 == 0 { 6 } else { 2 + v % 3 };
        let first = (v * 11 / n).min(skeleton.len() - 6);
        let w: Vec<(usize, f32)> = (0..k).map(|i| (first + i, 0.1 + rng.unit())).collect();
        b.push(&w).unwrap();
    }
    let mesh = SkinnedMesh::new(skeleton, positions, Some(normals), b.finish()).unwrap();
    assert_eq!(mesh.influences().max_influences(), 6);
    let mesh = with_computed_centers(mesh, &strip_triangles(n));
    for seed in 0..3 {
        kernels_match_reference(&mesh, &random_pose(&mesh, seed), 2e-5, "wide");
    }
}

#[test]
fn kernels_equal_the_scalar_formula_on_a_twisted_and_a_bent_arm() {
    let mesh = arm(41, 24);
    for (what, q) in [
        ("150° twist", Quat::from_rotation_x(150f32.to_radians())),
        ("90° bend", Quat::from_rotation_z(90f32.to_radians())),
    ] {
        let mut pose = Pose::for_skeleton(mesh.skeleton());
        let raw = RawJointPose {
            delta_rotation: Some(q.to_array()),
            ..Default::default()
        };
        pose.set_raw(mesh.skeleton(), "elbow", &raw).unwrap();
        kernels_match_reference(&mesh, &pose, 1e-5, what);
    }
}

#[test]
fn kernels_equal_the_scalar_formula_on_the_fixture_rigs() {
    for name in ["CesiumMan.gltf", "RiggedFigure.gltf", "RiggedSimple.glb"] {
        let rig = common::load_fixture(name);
        let mesh = &rig.mesh;
        let c = mesh.centers().expect("import computes the centers");
        assert!(c.with_center() > 0, "{name}: no vertex has a center");
        let duration = rig.clips[0].duration();
        for step in 1..4 {
            let mut pose = Pose::for_skeleton(mesh.skeleton());
            let t = duration * step as f32 / 4.0;
            rig.clips[0].sample_into(t, skinwire::skin::clip::Wrap::Clamp, &mut pose);
            kernels_match_reference(mesh, &pose, 2e-5, &format!("{name} at {t} s"));
        }
    }
}

#[test]
fn a_morphed_frame_equals_skinning_the_morphed_bind_vertices() {
    let n = 1200;
    let mesh = bench_mesh(n, 9, 3).unwrap();
    let tris = strip_triangles(n);
    let base = with_computed_centers(mesh.clone(), &tris);
    let mut rng = SplitMix(5);
    let vertices: Vec<u32> = (0..n as u32).filter(|v| v % 3 != 1).collect();
    let target = SparseTarget {
        positions: vertices
            .iter()
            .map(|_| [rng.signed() * 0.1, rng.signed() * 0.1, rng.signed() * 0.1])
            .collect(),
        normals: None,
        vertices,
    };
    let w = 0.7f32;
    let morphing = base
        .clone()
        .with_morph_targets(std::slice::from_ref(&target))
        .unwrap();
    // The morphed bind vertices, summed here; the same centers (they are
    // the rest mesh's, not the morphed one's).
    let mut pos = mesh.positions().to_vec();
    for (k, &v) in target.vertices.iter().enumerate() {
        pos[v as usize] =
            (Vec3::from(pos[v as usize]) + w * Vec3::from(target.positions[k])).to_array();
    }
    let centers = base.centers().unwrap().clone();
    let moved = SkinnedMesh::new(
        mesh.skeleton().clone(),
        pos,
        mesh.normals().map(<[_]>::to_vec),
        mesh.influences().clone(),
    )
    .unwrap()
    .with_centers(centers)
    .unwrap();
    // A pose that needs the sign test (the per-vertex kernel), and a mild
    // one that does not (the chain's grouped kernel, then the morph pass
    // over the moved vertices).
    let mild = pose_each(&mesh, |j| RawJointPose {
        delta_rotation: Some(Quat::from_rotation_z(0.1 + 0.03 * j as f32).to_array()),
        ..Default::default()
    });
    assert_eq!(morphing.lbs_path(), LbsPath::Grouped);
    for (what, mut pose, sign_free) in [
        ("random", random_pose(&mesh, 9), false),
        ("mild", mild, true),
    ] {
        let want = reference::deform(&moved, &pose, Method::Cor, true).unwrap();
        pose.set_morph_weights(&[w]);
        for backend in backends() {
            for threads in [Threads::Single, Threads::Auto] {
                let options = DeformOptions {
                    threads,
                    backend,
                    path: None,
                };
                let mut cache = JointCache::new(mesh.skeleton());
                let mut frame = Frame::new(n, true);
                deform_with(
                    &morphing,
                    &pose,
                    Method::Cor,
                    &mut cache,
                    &mut frame,
                    options,
                )
                .unwrap();
                assert_eq!(cache.sign_free(), sign_free, "{what}");
                let dp = max_dist(frame.positions(), &want.positions);
                let dn = max_dist(frame.normals().unwrap(), want.normals.as_ref().unwrap());
                assert!(
                    dp <= 1e-4 && dn <= 1e-4,
                    "{what} {backend:?} {threads:?}: off by {dp:e}, normals {dn:e}"
                );
            }
        }
    }
}

/// Centers replaced on a mesh whose grouped lanes were built: the next
/// frame uses the new ones, on either path.
#[test]
fn replaced_centers_replace_the_grouped_lanes() {
    let n = 1500;
    let mesh = bench_mesh(n, 9, 2).unwrap();
    assert_eq!(mesh.lbs_path(), LbsPath::Grouped);
    let points = |shift: f32| {
        Centers::from_points(
            mesh.positions()
                .iter()
                .map(|p| Some([p[0] + shift, p[1], p[2] - shift])),
        )
        .unwrap()
    };
    let mut mesh = mesh.clone().with_centers(points(0.5)).unwrap();
    let pose = pose_each(&mesh, |j| RawJointPose {
        delta_rotation: Some(Quat::from_rotation_x(0.4 + 0.01 * j as f32).to_array()),
        ..Default::default()
    });
    let before = fast(
        &mesh,
        &pose,
        Method::Cor,
        true,
        Backend::detect(),
        Threads::Single,
    )
    .unwrap();
    mesh.set_centers(points(-0.3)).unwrap();
    let want = reference::deform(&mesh, &pose, Method::Cor, true).unwrap();
    let size = reference::bbox_diagonal(&want.positions);
    for backend in backends() {
        for path in [LbsPath::Grouped, LbsPath::PerVertex] {
            let options = DeformOptions {
                threads: Threads::Single,
                backend,
                path: Some(path),
            };
            let mut cache = JointCache::new(mesh.skeleton());
            let mut frame = Frame::new(n, true);
            deform_with(&mesh, &pose, Method::Cor, &mut cache, &mut frame, options).unwrap();
            assert!(cache.sign_free());
            let dp = max_dist(frame.positions(), &want.positions) / size;
            assert!(
                dp <= 2e-6,
                "{backend:?} {path:?}: off by {dp:e} of the size"
            );
        }
    }
    // And the old centers gave another frame: the test can tell them apart.
    let apart = max_dist(&before.0, &want.positions) / size;
    println!("the two centers give frames {apart:e} of the size apart");
    assert!(apart > 50.0 * 2e-6, "{apart:e}");
}

#[test]
fn single_and_multi_threaded_frames_are_bit_identical() {
    let n = 3 * PARALLEL_THRESHOLD + 1237;
    let mesh = bench_mesh(n, 24, 4).unwrap();
    // Any points do for this test: it compares the kernel with itself.
    let mut rng = SplitMix(77);
    let centers = Centers::from_points(
        (0..n).map(|v| (v % 7 != 0).then(|| [rng.signed(), rng.signed() * 3.0, rng.signed()])),
    )
    .unwrap();
    let mesh = mesh.with_centers(centers).unwrap();
    let pose = random_pose(&mesh, 3);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(4)
        .build()
        .unwrap();
    let bits = |v: &[[f32; 3]]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
    for backend in backends() {
        let one = fast(&mesh, &pose, Method::Cor, true, backend, Threads::Single).unwrap();
        let many =
            pool.install(|| fast(&mesh, &pose, Method::Cor, true, backend, Threads::Auto).unwrap());
        assert!(
            bits(&one.0) == bits(&many.0),
            "{backend:?}: positions differ"
        );
        assert!(
            bits(one.1.as_ref().unwrap()) == bits(many.1.as_ref().unwrap()),
            "{backend:?}: normals differ"
        );
    }
}

/// The grouped kernel (a chain's blocks of one joint set each, on
/// sign-free frames) against the formula: with normals, with vertices
/// without a center among its blocks' lanes (LBS there, the cofactor
/// normals blended in), with a stretched joint (the matrices carry it, the
/// rotation is its polar part), on one thread and many, bit-identical.
#[test]
fn the_grouped_kernel_equals_the_scalar_formula_on_sign_free_frames() {
    let n = 2 * PARALLEL_THRESHOLD + 555;
    let mesh = bench_mesh(n, 24, 4).unwrap();
    assert_eq!(mesh.lbs_path(), LbsPath::Grouped);
    let mut rng = SplitMix(13);
    let centers = Centers::from_points(
        (0..n).map(|v| (v % 5 != 2).then(|| [rng.signed(), rng.signed() * 3.0, rng.signed()])),
    )
    .unwrap();
    let mesh = mesh.with_centers(centers).unwrap();
    for stretch in [None, Some([1.3, 0.8, 1.1])] {
        let pose = pose_each(&mesh, |j| RawJointPose {
            delta_rotation: Some(Quat::from_rotation_z(0.2 + 0.02 * j as f32).to_array()),
            scale: stretch.filter(|_| j == 5),
            ..Default::default()
        });
        let want = reference::deform(&mesh, &pose, Method::Cor, true).unwrap();
        let size = reference::bbox_diagonal(&want.positions);
        for backend in backends() {
            let mut bits = Vec::new();
            for threads in [Threads::Single, Threads::Auto] {
                let options = DeformOptions {
                    threads,
                    backend,
                    path: Some(LbsPath::Grouped),
                };
                let kernel = kernel_name(&mesh, MethodKind::Cor, true, options);
                let mut cache = JointCache::new(mesh.skeleton());
                let mut frame = Frame::new(n, true);
                deform_with(&mesh, &pose, Method::Cor, &mut cache, &mut frame, options).unwrap();
                let label = format!("{kernel} {threads:?} stretch {stretch:?}");
                assert!(cache.sign_free(), "{label}: the frame needs the sign test");
                if backend != skinwire::skin::Backend::Portable {
                    assert_eq!(kernel, "avx2/cor_group", "{label}");
                }
                let dp = max_dist(frame.positions(), &want.positions) / size;
                let dn = max_dist(frame.normals().unwrap(), want.normals.as_ref().unwrap());
                assert!(
                    dp <= 2e-6 && dn <= 2e-5,
                    "{label}: positions off by {dp:e} of the size, normals by {dn:e}"
                );
                bits.push(
                    frame
                        .positions()
                        .iter()
                        .chain(frame.normals().unwrap())
                        .flatten()
                        .map(|x| x.to_bits())
                        .collect::<Vec<_>>(),
                );
            }
            assert!(
                bits[0] == bits[1],
                "{backend:?} stretch {stretch:?}: threads change the bits"
            );
        }
    }
}

#[test]
fn a_mesh_without_centers_is_refused_and_wrong_lengths_too() {
    let mesh = bench_mesh(100, 4, 2).unwrap();
    let pose = Pose::for_skeleton(mesh.skeleton());
    for backend in backends() {
        let got = fast(&mesh, &pose, Method::Cor, false, backend, Threads::Single);
        assert!(matches!(got, Err(SkinError::NoCenters)), "{got:?}");
    }
    assert!(matches!(
        reference::deform(&mesh, &pose, Method::Cor, false),
        Err(SkinError::NoCenters)
    ));
    let short = Centers::from_points((0..99).map(|_| None)).unwrap();
    assert!(matches!(
        mesh.clone().with_centers(short),
        Err(SkinError::Mismatch {
            got: 99,
            expected: 100,
            ..
        })
    ));
    assert!(Centers::from_points([Some([f32::NAN, 0.0, 0.0])]).is_none());
}

#[test]
fn a_90_degree_bend_bulges_no_more_than_dqs_and_changes_distances_less_than_lbs() {
    // Issue 29: at a 90° bend the relative change of distance to the
    // joint is no larger than DQS's, "the bulge". Each vertex's distance
    // to the bent joint, posed over rest, minus one: its largest value is
    // the bulge (skin pushed away from the joint), its largest magnitude
    // any change. On this arm DQS blends the identity with a rotation
    // about the joint, so it keeps every distance (0 both ways); `cor`
    // moves each center by LBS, which pulls the centers towards the joint
    // at a bend, so it never pushes skin out (bulge ≤ DQS's) but draws
    // the inside of the bend in, by less than half of LBS's change.
    let mesh = arm(81, 32);
    let elbow = mesh.skeleton().find("elbow").unwrap();
    let joint = mesh.skeleton().bind_position(elbow);
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let raw = RawJointPose {
        delta_rotation: Some(Quat::from_rotation_z(90f32.to_radians()).to_array()),
        ..Default::default()
    };
    pose.set_raw(mesh.skeleton(), "elbow", &raw).unwrap();
    // (largest increase, largest magnitude) of the relative change.
    let change = |method: Method<'_>| {
        let (p, _) = fast(
            &mesh,
            &pose,
            method,
            false,
            skinwire::skin::Backend::detect(),
            Threads::Single,
        )
        .unwrap();
        (0..mesh.vertex_count())
            .map(|v| {
                let rest = Vec3::from(mesh.positions()[v]).distance(joint);
                Vec3::from(p[v]).distance(joint) / rest - 1.0
            })
            .fold((f32::MIN, 0f32), |(up, any), c| {
                (up.max(c), any.max(c.abs()))
            })
    };
    let (cor, dqs, lbs) = (
        change(Method::Cor),
        change(Method::Dqs),
        change(Method::Lbs),
    );
    println!(
        "90° bend, distance to the elbow, posed over rest − 1, largest (bulge) and largest magnitude: \
         cor {:.4} {:.4}, dqs {:.4} {:.4}, lbs {:.4} {:.4}",
        cor.0, cor.1, dqs.0, dqs.1, lbs.0, lbs.1
    );
    assert!(dqs.1 < 1e-4, "dqs {dqs:?}");
    assert!(
        cor.0 <= dqs.0 + 1e-4,
        "cor bulges by {} against dqs's {}",
        cor.0,
        dqs.0
    );
    assert!(cor.1 < 0.5 * lbs.1, "cor {cor:?} against lbs {lbs:?}");
}
