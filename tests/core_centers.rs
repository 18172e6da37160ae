//! Centers of rotation (issue 29, Le & Hodgins 2016): the similarity by
//! hand, the pair-indexed sum against the sum over every triangle on
//! random meshes, the centers of a round arm on its axis by symmetry, a
//! rigid motion of every joint moving every vertex rigidly, and the twist
//! that collapses LBS keeping the arm round.

use glam::{Mat4, Quat, Vec3};
use skinwire::procedural::{ArmSpec, SplitMix, cylinder_arm, cylinder_arm_triangles};
use skinwire::skin::bindings::InfluencesBuilder;
use skinwire::skin::centers::{
    BIN_STEP, Centers, CentersError, SIGMA, centers_brute, deform_vertex, similarity,
};
use skinwire::skin::hits::Triangles;
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{Cancel, Pose, reference};

#[test]
fn similarity_by_hand() {
    let half = [(0, 0.5), (1, 0.5)];
    // Equal vectors: every pair's exponent is 0.
    assert!((similarity(&half, &half, SIGMA) - 0.0625).abs() < 1e-15);
    // One shared joint only: zero.
    assert_eq!(similarity(&[(0, 1.0)], &half, SIGMA), 0.0);
    assert_eq!(similarity(&[(0, 0.5), (2, 0.5)], &half, SIGMA), 0.0);
    // a_j b_k − a_k b_j = 0.5·0.7 − 0.5·0.3 = 0.2; exp(−0.04 / 0.01).
    let b = [(1, 0.7), (0, 0.3)];
    let want = 0.5 * 0.5 * 0.3 * 0.7 * (-4.0f64).exp();
    assert!((similarity(&half, &b, SIGMA) - want).abs() < 1e-15);
    // Three joints, equal: Σ_{j<k} a_j² a_k².
    let a = [(0, 0.2), (1, 0.3), (2, 0.5)];
    let want = 0.06f64.powi(2) + 0.1f64.powi(2) + 0.15f64.powi(2);
    assert!((similarity(&a, &a, SIGMA) - want).abs() < 1e-15);
}

#[test]
fn the_pair_index_sums_what_every_triangle_sums() {
    let mut rng = SplitMix(29);
    for round in 0..20 {
        let (n, joints) = (40 + round * 7, 5);
        let positions: Vec<[f32; 3]> = (0..n)
            .map(|_| std::array::from_fn(|_| rng.signed()))
            .collect();
        let mut b = InfluencesBuilder::new(joints);
        for _ in 0..n {
            let k = 1 + (rng.next_u64() % 4) as usize;
            let w: Vec<(usize, f32)> = (0..k)
                .map(|_| ((rng.next_u64() % joints as u64) as usize, 0.05 + rng.unit()))
                .collect();
            b.push(&w).unwrap();
        }
        let inf = b.finish();
        let corners: Vec<[u32; 3]> = (0..2 * n)
            .map(|_| std::array::from_fn(|_| (rng.next_u64() % n as u64) as u32))
            .collect();
        let tris = Triangles::new(corners, n).unwrap();
        let fast = Centers::compute(&positions, &inf, &tris, SIGMA, &Cancel::never()).unwrap();
        let slow = centers_brute(&positions, &inf, &tris, SIGMA);
        assert_eq!(fast.len(), n);
        for (v, want) in slow.iter().enumerate() {
            match (fast.of(v), want) {
                (None, None) => {}
                (Some(g), Some(w)) => {
                    for a in 0..3 {
                        assert!(
                            (g[a] as f64 - w[a]).abs() <= 1e-5 * (1.0 + w[a].abs()),
                            "round {round} vertex {v}: {g:?} against {w:?}"
                        );
                    }
                }
                (g, w) => panic!("round {round} vertex {v}: {g:?} against {w:?}"),
            }
        }
    }
}

/// The test arm, its exact centers, and its triangles.
fn arm_and_triangles() -> (ArmSpec, skinwire::skin::SkinnedMesh, Centers, Triangles) {
    let spec = ArmSpec {
        rings: 81,
        segments: 32,
        ..ArmSpec::default()
    };
    let mesh = cylinder_arm(spec).unwrap();
    let tris = Triangles::new(cylinder_arm_triangles(spec), mesh.vertex_count()).unwrap();
    let c = Centers::compute(
        mesh.positions(),
        mesh.influences(),
        &tris,
        SIGMA,
        &Cancel::never(),
    )
    .unwrap();
    (spec, mesh, c, tris)
}

fn arm() -> (ArmSpec, skinwire::skin::SkinnedMesh, Centers) {
    let (spec, mesh, c, _) = arm_and_triangles();
    (spec, mesh, c)
}

#[test]
fn a_round_arms_centers_lie_on_its_axis_and_one_joint_vertices_have_none() {
    let (spec, mesh, c) = arm();
    let mut blended = 0;
    for v in 0..mesh.vertex_count() {
        let two = mesh
            .influences()
            .vertex(v)
            .filter(|&(_, w)| w > 0.0)
            .count()
            >= 2;
        match c.of(v) {
            Some(p) => {
                assert!(two, "vertex {v} of one joint has a center");
                blended += 1;
                // Each ring is symmetric about the x axis.
                assert!(
                    p[1].abs() < 1e-5 * spec.radius && p[2].abs() < 1e-5 * spec.radius,
                    "vertex {v}: {p:?}"
                );
                assert!(
                    p[0] > 0.0 && p[0] < 2.0 * spec.bone_length,
                    "vertex {v}: {p:?}"
                );
            }
            None => assert!(!two, "blended vertex {v} has no center"),
        }
    }
    println!(
        "{blended} of {} vertices have a center",
        mesh.vertex_count()
    );
    assert!(blended > 0 && blended == c.with_center());
}

fn elbow_pose(mesh: &skinwire::skin::SkinnedMesh, q: Quat) -> Vec<Mat4> {
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let raw = RawJointPose {
        delta_rotation: Some(q.to_array()),
        ..Default::default()
    };
    pose.set_raw(mesh.skeleton(), "elbow", &raw).unwrap();
    reference::skinning_matrices(mesh, &pose).unwrap()
}

fn deformed(mesh: &skinwire::skin::SkinnedMesh, c: &Centers, m: &[Mat4]) -> Vec<Vec3> {
    (0..mesh.vertex_count())
        .map(|v| {
            let w: Vec<(usize, f32)> = mesh.influences().vertex(v).collect();
            let p = Vec3::from_array(mesh.positions()[v]);
            deform_vertex(m, &w, p, Vec3::X, c.of(v).map(Vec3::from_array)).0
        })
        .collect()
}

#[test]
fn a_rigid_motion_of_every_joint_moves_every_vertex_rigidly() {
    let (_, mesh, c) = arm();
    let r = Quat::from_axis_angle(Vec3::new(0.3, -0.5, 0.8).normalize(), 1.1);
    let move_all = Mat4::from_rotation_translation(r, Vec3::new(0.5, -2.0, 3.0));
    let m: Vec<Mat4> = elbow_pose(&mesh, Quat::IDENTITY)
        .iter()
        .map(|s| move_all * *s)
        .collect();
    for (v, got) in deformed(&mesh, &c, &m).iter().enumerate() {
        let want = move_all.transform_point3(Vec3::from_array(mesh.positions()[v]));
        assert!(
            got.distance(want) < 1e-4,
            "vertex {v}: {got} against {want}"
        );
    }
}

#[test]
fn a_150_degree_twist_keeps_the_arm_round_where_lbs_collapses() {
    let (spec, mesh, c) = arm();
    let m = elbow_pose(&mesh, Quat::from_rotation_x(150f32.to_radians()));
    let radius = |p: Vec3| (p.y * p.y + p.z * p.z).sqrt() / spec.radius;
    let cor = deformed(&mesh, &c, &m);
    let (mut worst_cor, mut worst_lbs) = (f32::MAX, f32::MAX);
    for (v, moved) in cor.iter().enumerate() {
        let w: Vec<(usize, f32)> = mesh.influences().vertex(v).collect();
        let lbs = w.iter().fold(Mat4::ZERO, |a, &(j, x)| a + m[j] * x);
        let p = Vec3::from_array(mesh.positions()[v]);
        worst_lbs = worst_lbs.min(radius(lbs.transform_point3(p)));
        worst_cor = worst_cor.min(radius(*moved));
    }
    println!(
        "150° twist: the thinnest point keeps {worst_cor:.3} of the radius with centers, {worst_lbs:.3} with LBS"
    );
    assert!(worst_lbs < 0.3, "LBS keeps {worst_lbs} of the radius");
    assert!(
        worst_cor >= 0.9,
        "centers of rotation keep {worst_cor} of the radius"
    );
}

#[test]
fn binned_sums_stay_near_the_exact_ones() {
    // The bound on each term's Gaussian factor, by its formula.
    let bound = skinwire::skin::centers::bin_error_bound(SIGMA, BIN_STEP);
    assert!((bound - (2.0 / std::f64::consts::E).sqrt() * 10.0 / 512.0).abs() < 1e-12);
    let (_, arm, exact, tris) = arm_and_triangles();
    let mut rng = SplitMix(31);
    let mut cases = vec![(
        arm.positions().to_vec(),
        arm.influences().clone(),
        tris,
        exact,
    )];
    for _ in 0..5 {
        let n = 400;
        let positions: Vec<[f32; 3]> = (0..n)
            .map(|v| [v as f32 * 0.01, rng.signed() * 0.2, rng.signed() * 0.2])
            .collect();
        let mut b = InfluencesBuilder::new(6);
        for v in 0..n {
            let first = (v * 5 / n).min(3);
            let w: Vec<(usize, f32)> = (0..1 + v % 3)
                .map(|i| (first + i, 0.1 + rng.unit()))
                .collect();
            b.push(&w).unwrap();
        }
        let inf = b.finish();
        let corners: Vec<[u32; 3]> = (0..n as u32 - 2).map(|v| [v, v + 1, v + 2]).collect();
        let tris = Triangles::new(corners, n).unwrap();
        let exact = Centers::compute(&positions, &inf, &tris, SIGMA, &Cancel::never()).unwrap();
        cases.push((positions, inf, tris, exact));
    }
    for (i, (positions, inf, tris, exact)) in cases.iter().enumerate() {
        let binned = Centers::compute_binned(
            positions,
            inf,
            tris,
            SIGMA,
            BIN_STEP,
            u64::MAX,
            &Cancel::never(),
        )
        .unwrap();
        let size = reference::bbox_diagonal(positions);
        let mut worst = 0f32;
        for v in 0..positions.len() {
            match (binned.of(v), exact.of(v)) {
                (None, None) => {}
                (Some(a), Some(b)) => worst = worst.max(Vec3::from(a).distance(Vec3::from(b))),
                (a, b) => panic!("case {i} vertex {v}: {a:?} against {b:?}"),
            }
        }
        println!(
            "case {i}: binned centers within {:.2e} of the size",
            worst / size
        );
        assert!(worst <= 2e-3 * size, "case {i}: {worst} of {size}");
    }
}

#[test]
fn over_the_budget_no_sum_is_taken() {
    let (_, arm, _, tris) = arm_and_triangles();
    let (p, w) = (arm.positions(), arm.influences());
    for got in [
        Centers::compute_within(p, w, &tris, SIGMA, 10, &Cancel::never()),
        Centers::compute_binned(p, w, &tris, SIGMA, BIN_STEP, 10, &Cancel::never()),
    ] {
        match got {
            Err(CentersError::TooCostly { terms, limit: 10 }) => assert!(terms > 10),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn a_hostile_weight_layout_is_refused_before_its_indexes_are_built() {
    // 1,000 vertices of 16 influences over 1,000 joints, and 200,000
    // triangles over them: each triangle's mean weights name up to 48
    // joints, 1,128 pairs, so the indexes would hold about 225M entries
    // (tens of GB). The count before them refuses it.
    let (n, joints) = (1000usize, 1000usize);
    let mut rng = SplitMix(99);
    let mut b = InfluencesBuilder::new(joints);
    for _ in 0..n {
        let w: Vec<(usize, f32)> = (0..16)
            .map(|_| ((rng.next_u64() % joints as u64) as usize, 0.1 + rng.unit()))
            .collect();
        b.push(&w).unwrap();
    }
    let inf = b.finish();
    let positions: Vec<[f32; 3]> = (0..n)
        .map(|_| std::array::from_fn(|_| rng.signed()))
        .collect();
    let corners: Vec<[u32; 3]> = (0..200_000)
        .map(|_| std::array::from_fn(|_| (rng.next_u64() % n as u64) as u32))
        .collect();
    let tris = Triangles::new(corners, n).unwrap();
    let limit = 1u64 << 30;
    for got in [
        Centers::compute_binned(
            &positions,
            &inf,
            &tris,
            SIGMA,
            BIN_STEP,
            limit,
            &Cancel::never(),
        ),
        Centers::compute_within(&positions, &inf, &tris, SIGMA, limit, &Cancel::never()),
    ] {
        match got {
            Err(CentersError::TooCostly { terms, .. }) => {
                let entries = terms / skinwire::skin::centers::ENTRY_TERMS;
                println!("refused: {entries} index entries");
                assert!(entries > 100_000_000, "{entries}");
            }
            other => panic!("{:?}", other.map(|c| c.len())),
        }
    }
}
