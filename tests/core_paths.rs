//! Issue 11: the LBS path is chosen per mesh from its layout, and every
//! path gives the reference's result on every kind of mesh: the chain
//! (long runs of few joint sets), uniform random weights (a set per
//! vertex) and the realistic humanoid (short runs of many sets).

use crate::common;

use common::{backends, max_dist};
use skinwire::procedural::MeshKind;
use skinwire::skin::{
    DeformOptions, Frame, JointCache, LbsPath, Method, Pose, SkinnedMesh, Threads, deform_with,
    kernel_name, reference,
};

fn pose(mesh: &SkinnedMesh) -> Pose {
    let skel = mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    for j in skel.joints() {
        let a = 0.2 + 0.05 * (j.get() % 9) as f32;
        let raw = skinwire::skin::pose::RawJointPose {
            delta_rotation: Some(
                glam::Quat::from_rotation_z(a)
                    .mul_quat(glam::Quat::from_rotation_x(0.5 * a))
                    .to_array(),
            ),
            ..Default::default()
        };
        pose.set_raw(skel, &j.get().to_string(), &raw).unwrap();
    }
    pose
}

/// A frame's positions and normals.
type Attributes = (Vec<[f32; 3]>, Option<Vec<[f32; 3]>>);

/// A frame's positions and normals, and whether it was sign-free (DQS and
/// `cor` take their grouped kernels only then).
fn run(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    normals: bool,
    options: DeformOptions,
) -> (Attributes, bool) {
    let mut cache = JointCache::new(mesh.skeleton());
    let mut frame = Frame::new(mesh.vertex_count(), normals);
    deform_with(mesh, pose, method, &mut cache, &mut frame, options).unwrap();
    (
        (
            frame.positions().to_vec(),
            frame.normals().map(<[_]>::to_vec),
        ),
        cache.sign_free(),
    )
}

#[test]
fn random_meshes_take_the_per_vertex_path_and_chains_the_grouped_one() {
    for k in [1, 2, 4] {
        let chain = MeshKind::Chain.build(20_000, 64, k).unwrap();
        let random = MeshKind::Random.build(20_000, 64, k).unwrap();
        let (cp, cwhy) = chain.set_layout().choose();
        let (rp, rwhy) = random.set_layout().choose();
        println!("k={k} chain: {} ({cwhy})", cp.as_str());
        println!("k={k} random: {} ({rwhy})", rp.as_str());
        assert_eq!(chain.lbs_path(), LbsPath::Grouped, "{cwhy}");
        assert!(chain.set_layout().sets <= 64, "{cwhy}");
        assert_eq!(random.lbs_path(), LbsPath::PerVertex, "{rwhy}");
    }
    let realistic = MeshKind::Realistic.build(20_000, 64, 4).unwrap();
    assert_eq!(realistic.skeleton().len(), 41, "the humanoid's joints");
    let l = realistic.set_layout();
    println!("realistic: {:?} -> {}", l, realistic.lbs_path().as_str());
    assert!(
        l.sets > 39 && l.mean_run < 8.0,
        "{l:?}: not like a real rig"
    );
}

/// The size rule of `skin::path`: positions only, a frame over
/// `LARGE_FRAME_BYTES` needs runs of `LARGE_FRAME_MIN_RUN` for the grouped
/// path; with normals, and for smaller frames, the runs of 2 suffice.
#[test]
fn large_positions_only_frames_need_long_runs_for_the_grouped_path() {
    use skinwire::skin::SetLayout;
    use skinwire::skin::path::{LARGE_FRAME_BYTES, LARGE_FRAME_MIN_RUN};
    let large = LARGE_FRAME_BYTES / 12 + 1;
    let layout = |vertices, mean_run| SetLayout {
        vertices,
        sets: 58,
        mean_run,
        fill: 0.95,
    };
    let short = LARGE_FRAME_MIN_RUN / 2.0;
    for (l, without, with) in [
        (layout(large, short), LbsPath::PerVertex, LbsPath::Grouped),
        (
            layout(large, LARGE_FRAME_MIN_RUN),
            LbsPath::Grouped,
            LbsPath::Grouped,
        ),
        (layout(large - 1, short), LbsPath::Grouped, LbsPath::Grouped),
        (layout(large, 1.5), LbsPath::PerVertex, LbsPath::PerVertex),
    ] {
        let (p0, why0) = l.choose_for(false);
        let (p1, why1) = l.choose_for(true);
        assert_eq!(p0, without, "{l:?} positions only: {why0}");
        assert_eq!(p1, with, "{l:?} with normals: {why1}");
    }
    // A mesh stores both choices, and builds the grouped layout if either
    // is grouped.
    let mesh = MeshKind::Realistic.build(large, 64, 4).unwrap();
    let l = mesh.set_layout();
    assert!(l.mean_run < LARGE_FRAME_MIN_RUN, "{l:?}");
    assert_eq!(mesh.lbs_path_for(false), LbsPath::PerVertex, "{l:?}");
    assert_eq!(mesh.lbs_path_for(true), LbsPath::Grouped, "{l:?}");
}

/// `mesh` with a center near every vertex but every seventh, which has
/// none (then `cor` is LBS there): any points serve a test of the kernels
/// against the formula.
fn with_some_centers(mesh: SkinnedMesh) -> SkinnedMesh {
    let points = mesh
        .positions()
        .iter()
        .enumerate()
        .map(|(v, p)| (v % 7 != 3).then(|| [p[0] * 0.9 + 0.01, p[1] * 0.8, p[2] * 0.7 - 0.02]));
    let centers = skinwire::skin::centers::Centers::from_points(points).unwrap();
    mesh.with_centers(centers).unwrap()
}

/// Every path and kernel set against the scalar reference, rigid, LBS,
/// DQS and `cor`, with and without normals, on the three kinds; and each
/// bit-identical on one thread and many (meshes above the parallel
/// threshold). The vertex count is odd so that the batch kernels end on a
/// partial batch.
#[test]
fn every_path_equals_the_reference_on_every_mesh_kind() {
    for kind in MeshKind::ALL {
        for k in [1, 2, 4] {
            let mesh = with_some_centers(kind.build(40_003, 64, k).unwrap());
            let pose = pose(&mesh);
            let diag = reference::bbox_diagonal(mesh.positions());
            for method in [Method::Rigid, Method::Lbs, Method::Dqs, Method::Cor] {
                let want = reference::deform(&mesh, &pose, method, true).unwrap();
                for backend in backends() {
                    for path in [LbsPath::Grouped, LbsPath::PerVertex] {
                        for normals in [false, true] {
                            let opts = |threads| DeformOptions {
                                threads,
                                backend,
                                path: Some(path),
                            };
                            let label = format!(
                                "{} k={k} {} {} {} normals={normals} ({})",
                                kind.as_str(),
                                method.kind().as_str(),
                                backend.as_str(),
                                path.as_str(),
                                kernel_name(&mesh, method.kind(), normals, opts(Threads::Single)),
                            );
                            let ((p1, n1), sign_free) =
                                run(&mesh, &pose, method, normals, opts(Threads::Single));
                            let ((pn, nn), _) =
                                run(&mesh, &pose, method, normals, opts(Threads::Auto));
                            // The chain blends neighbours only: this pose
                            // needs no sign test there, so its grouped DQS
                            // and `cor` rows run the grouped kernels.
                            if kind == MeshKind::Chain
                                && matches!(method, Method::Dqs | Method::Cor)
                            {
                                assert!(sign_free, "{label}: not sign-free");
                            }
                            assert_eq!(p1, pn, "{label}: threads change the positions");
                            assert_eq!(n1, nn, "{label}: threads change the normals");
                            let dp = max_dist(&p1, &want.positions) / diag;
                            assert!(dp < 1e-5, "{label}: positions {dp:e} of the diagonal");
                            if normals {
                                let dn =
                                    max_dist(n1.as_ref().unwrap(), want.normals.as_ref().unwrap());
                                assert!(dn < 1e-4, "{label}: normals {dn:e}");
                                // Unit to within 1e-6: the AVX2 kernels scale
                                // by a refined reciprocal square root estimate.
                                let worst = n1
                                    .as_ref()
                                    .unwrap()
                                    .iter()
                                    .map(|n| (glam::Vec3::from(*n).length() - 1.0).abs())
                                    .fold(0f32, f32::max);
                                assert!(worst < 1e-6, "{label}: |n| off 1 by {worst:e}");
                            }
                        }
                    }
                }
            }
        }
    }
}

/// DQS and `cor` on frames that need the hemisphere test, per vertex, on
/// skeletons below and above `SIGN_TABLE_JOINTS` (the frame's table of
/// antipodal pairs, and the dot product per influence without it),
/// against the reference, positions and normals, one thread and many
/// (the meshes are past the parallel threshold). One workspace serves two
/// meshes of the same skeleton with different pairs in turn, and then the
/// first again, so that a sign left in the table by another mesh or frame
/// would show.
#[test]
fn both_hemisphere_rules_equal_the_reference() {
    use skinwire::skin::PARALLEL_THRESHOLD;
    use skinwire::skin::cache::SIGN_TABLE_JOINTS;
    for joints in [SIGN_TABLE_JOINTS / 2, SIGN_TABLE_JOINTS + 72] {
        let meshes = [2 * PARALLEL_THRESHOLD + 11, PARALLEL_THRESHOLD + 4_001]
            .map(|n| with_some_centers(MeshKind::Random.build(n, joints, 4).unwrap()));
        assert!(meshes[0].skeleton() == meshes[1].skeleton());
        let pose = |seed: u64| {
            common::pose_each(&meshes[0], |j| {
                let mut rng = skinwire::procedural::SplitMix(seed + j as u64);
                let axis = glam::Vec3::new(rng.signed(), rng.signed(), rng.signed())
                    .normalize_or(glam::Vec3::Y);
                skinwire::skin::pose::RawJointPose {
                    delta_rotation: Some(glam::Quat::from_axis_angle(axis, 2.5).to_array()),
                    ..Default::default()
                }
            })
        };
        for method in [Method::Dqs, Method::Cor] {
            for backend in backends() {
                let mut frames = Vec::new();
                for threads in [Threads::Single, Threads::Auto] {
                    let options = DeformOptions {
                        threads,
                        backend,
                        path: Some(LbsPath::PerVertex),
                    };
                    let mut cache = JointCache::new(meshes[0].skeleton());
                    for (round, (m, seed)) in
                        [(0, 900), (1, 2_000), (0, 3_100)].into_iter().enumerate()
                    {
                        let (mesh, pose) = (&meshes[m], pose(seed));
                        let want = reference::deform(mesh, &pose, method, true).unwrap();
                        let diag = reference::bbox_diagonal(mesh.positions());
                        let mut frame = Frame::new(mesh.vertex_count(), true);
                        deform_with(mesh, &pose, method, &mut cache, &mut frame, options).unwrap();
                        let label = format!(
                            "{joints} joints {} {} {threads:?} round {round}",
                            method.kind().as_str(),
                            backend.as_str()
                        );
                        assert!(!cache.sign_free(), "{label}: the pose needs no sign test");
                        let dp = max_dist(frame.positions(), &want.positions) / diag;
                        let dn = max_dist(frame.normals().unwrap(), want.normals.as_ref().unwrap());
                        assert!(
                            dp < 1e-5 && dn < 1e-4,
                            "{label}: positions {dp:e}, normals {dn:e}"
                        );
                        frames.push((
                            frame.positions().to_vec(),
                            frame.normals().unwrap().to_vec(),
                        ));
                    }
                }
                let (one, many) = frames.split_at(frames.len() / 2);
                assert!(
                    one == many,
                    "{joints} joints {backend:?}: threads change the frames"
                );
            }
        }
    }
}
