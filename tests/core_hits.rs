//! Raycasts, nearest points and per-joint boxes on deformed meshes (issue
//! 28): analytic cases with answers worked out by hand, and the tree's
//! answers against testing every triangle, exactly, on random rays over
//! random poses of every method and on random triangle soups.

use glam::Quat;
use skinwire::procedural::{ArmSpec, SplitMix, cylinder_arm, cylinder_arm_triangles};
use skinwire::skin::hits::{
    Aabb, Bvh, HitError, HitMode, QueryPoint, Ray, Triangles, dominant_joint, joint_bounds,
    nearest, nearest_brute, raycast, raycast_brute, surface_normal,
};
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{Method, Pose, reference};

/// A unit square in z = 0, two triangles: (0,0)-(1,0)-(1,1) and
/// (0,0)-(1,1)-(0,1).
fn square() -> (Triangles, Vec<[f32; 3]>) {
    let p = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
    ];
    (Triangles::new(vec![[0, 1, 2], [0, 2, 3]], 4).unwrap(), p)
}

fn tree(t: &Triangles, p: &[[f32; 3]]) -> (Bvh, Vec<Aabb>) {
    let bvh = Bvh::build(t.clone(), p).unwrap();
    let mut boxes = Vec::new();
    bvh.refit(p, &mut boxes).unwrap();
    (bvh, boxes)
}

#[test]
fn a_ray_down_onto_a_square_hits_where_the_plane_says() {
    let (t, p) = square();
    let (bvh, boxes) = tree(&t, &p);
    let mut out = Vec::new();
    // From (0.75, 0.25, 2) straight down: distance 2, inside triangle 0,
    // whose corners (0,0), (1,0), (1,1) give it barycentrics
    // (1 − x, x − y, y) = (0.25, 0.5, 0.25).
    let ray = Ray::new([0.75, 0.25, 2.0], [0.0, 0.0, -3.0], None).unwrap();
    assert_eq!(
        raycast(&bvh, &boxes, &p, &ray, HitMode::Closest, &mut out),
        Ok(1)
    );
    let h = out[0];
    assert_eq!(h.triangle, 0);
    assert!((h.distance - 2.0).abs() < 1e-12, "{}", h.distance);
    for (got, want) in h.barycentric.iter().zip([0.25, 0.5, 0.25]) {
        assert!((got - want).abs() < 1e-12, "{:?}", h.barycentric);
    }
    assert_eq!(
        surface_normal(&t, &p, None, h.triangle, h.barycentric),
        [0.0, 0.0, 1.0]
    );
    // Too short to reach, pointing away, and along the plane: no hit.
    for ray in [
        Ray::new([0.75, 0.25, 2.0], [0.0, 0.0, -1.0], Some(1.99)).unwrap(),
        Ray::new([0.75, 0.25, 2.0], [0.0, 0.0, 1.0], None).unwrap(),
        Ray::new([-1.0, 0.5, 1.0], [1.0, 0.0, 0.0], None).unwrap(),
        Ray::new([1.5, 0.5, 1.0], [0.0, 0.0, -1.0], None).unwrap(),
    ] {
        assert_eq!(
            raycast(&bvh, &boxes, &p, &ray, HitMode::Closest, &mut out),
            Ok(0)
        );
    }
    // A slanted ray through (0.25, 0.75, 0), from one unit up and one back
    // along x: distance √2, triangle 1.
    let ray = Ray::new([-0.75, 0.75, 1.0], [1.0, 0.0, -1.0], None).unwrap();
    raycast(&bvh, &boxes, &p, &ray, HitMode::Closest, &mut out).unwrap();
    assert_eq!(out[0].triangle, 1);
    assert!((out[0].distance - 2f64.sqrt()).abs() < 1e-12);
}

#[test]
fn the_nearest_point_of_a_square_is_its_projection_or_its_edge() {
    let (t, p) = square();
    let (bvh, boxes) = tree(&t, &p);
    // Above the inside: the foot of the perpendicular, 3 away.
    let q = QueryPoint::new([0.25, 0.75, 3.0]).unwrap();
    let h = nearest(&bvh, &boxes, &p, &q, f64::INFINITY)
        .unwrap()
        .unwrap();
    assert!((h.distance - 3.0).abs() < 1e-12);
    assert!((h.point[0] - 0.25).abs() < 1e-12 && (h.point[1] - 0.75).abs() < 1e-12);
    // Beside the edge x = 1 at height 3: the edge point (1, 0.5, 0), at
    // distance √(1² + 3²).
    let q = QueryPoint::new([2.0, 0.5, 3.0]).unwrap();
    let h = nearest(&bvh, &boxes, &p, &q, f64::INFINITY)
        .unwrap()
        .unwrap();
    assert!((h.distance - 10f64.sqrt()).abs() < 1e-12, "{}", h.distance);
    assert!((h.point[0] - 1.0).abs() < 1e-12 && (h.point[1] - 0.5).abs() < 1e-12);
    assert_eq!(nearest(&bvh, &boxes, &p, &q, 3.0).unwrap(), None);
}

#[test]
fn bad_queries_are_refused_by_their_types() {
    let nan = f32::NAN;
    assert!(matches!(
        Ray::new([nan, 0.0, 0.0], [1.0, 0.0, 0.0], None),
        Err(HitError::NotFinite { what: "origin", .. })
    ));
    assert!(matches!(
        Ray::new([0.0; 3], [0.0, f32::INFINITY, 0.0], None),
        Err(HitError::NotFinite {
            what: "direction",
            ..
        })
    ));
    assert_eq!(
        Ray::new([0.0; 3], [0.0; 3], None),
        Err(HitError::ZeroDirection([0.0; 3]))
    );
    // A tiny direction is still a direction: normalised in f64, the ray
    // meets what a unit one meets.
    assert_eq!(
        Ray::new([0.0; 3], [1e-30, 0.0, 0.0], None).unwrap().at(2.0),
        [2.0, 0.0, 0.0]
    );
    assert_eq!(
        Ray::new([0.0; 3], [1.0, 0.0, 0.0], Some(-1.0)),
        Err(HitError::BadMaxDistance(-1.0))
    );
    assert!(Ray::new([0.0; 3], [1.0, 0.0, 0.0], Some(nan)).is_err());
    assert!(QueryPoint::new([0.0, nan, 0.0]).is_err());
    assert_eq!(
        Triangles::new(vec![[0, 1, 4]], 4),
        Err(HitError::VertexOutOfRange {
            triangle: 0,
            vertex: 4,
            vertices: 4
        })
    );
    let (t, p) = square();
    let (bvh, boxes) = tree(&t, &p);
    let ray = Ray::new([0.5, 0.5, 1.0], [0.0, 0.0, -1.0], None).unwrap();
    assert_eq!(
        raycast(
            &bvh,
            &boxes,
            &p[..3],
            &ray,
            HitMode::Closest,
            &mut Vec::new()
        ),
        Err(HitError::FrameMismatch {
            got: 3,
            expected: 4
        })
    );
}

/// Random rays aimed near the mesh's box, from outside and inside it.
fn random_rays(rng: &mut SplitMix, b: &Aabb, n: usize) -> Vec<Ray> {
    let mut pick = |lo: f32, hi: f32, pad: f32| lo - pad + (hi - lo + 2.0 * pad) * rng.unit();
    let pad = 0.5;
    (0..n)
        .map(|i| {
            let o: [f32; 3] = std::array::from_fn(|k| pick(b.min[k], b.max[k], 2.0 * pad));
            let target: [f32; 3] = std::array::from_fn(|k| pick(b.min[k], b.max[k], pad));
            let d = std::array::from_fn(|k| target[k] - o[k]);
            let max = if i % 3 == 0 {
                Some(pick(0.0, 4.0, 0.0))
            } else {
                None
            };
            Ray::new(o, d, max).unwrap_or_else(|_| Ray::new(o, [1.0, 0.0, 0.0], None).unwrap())
        })
        .collect()
}

/// The tree against every triangle on `rays` and as many query points.
fn agrees_with_brute(
    t: &Triangles,
    rest: &[[f32; 3]],
    posed: &[[f32; 3]],
    rng: &mut SplitMix,
) -> usize {
    let bvh = Bvh::build(t.clone(), rest).unwrap();
    let mut boxes = Vec::new();
    bvh.refit(posed, &mut boxes).unwrap();
    let mut frame_box = Aabb::EMPTY;
    posed.iter().for_each(|p| frame_box.grow(*p));
    assert_eq!(boxes[0], frame_box, "the root's box is the frame's");
    let (mut a, mut b) = (Vec::new(), Vec::new());
    let mut hits = 0;
    for ray in random_rays(rng, &frame_box, 300) {
        for mode in [HitMode::Closest, HitMode::All(usize::MAX), HitMode::All(2)] {
            let na = raycast(&bvh, &boxes, posed, &ray, mode, &mut a).unwrap();
            let nb = raycast_brute(t, posed, &ray, mode, &mut b).unwrap();
            assert_eq!((na, &a), (nb, &b), "{ray:?} {mode:?}");
            hits += a.len();
        }
    }
    for ray in random_rays(rng, &frame_box, 100) {
        let q = QueryPoint::new(ray.at(0.0).map(|c| c as f32)).unwrap();
        for max in [f64::INFINITY, 0.3] {
            let x = nearest(&bvh, &boxes, posed, &q, max).unwrap();
            let y = nearest_brute(t, posed, &q, max).unwrap();
            assert_eq!(x, y, "{q:?} within {max}");
        }
    }
    hits
}

#[test]
fn the_tree_answers_what_every_triangle_answers_on_posed_arms() {
    let spec = ArmSpec::default();
    let mesh = cylinder_arm(spec).unwrap();
    let t = Triangles::new(cylinder_arm_triangles(spec), mesh.vertex_count()).unwrap();
    let mut rng = SplitMix(28);
    let mut hits = 0;
    for round in 0..4 {
        let mut pose = Pose::for_skeleton(mesh.skeleton());
        for joint in ["shoulder", "elbow"] {
            let axis = glam::Vec3::new(rng.signed(), rng.signed(), rng.signed())
                .normalize_or(glam::Vec3::Z);
            let q = Quat::from_axis_angle(axis, 2.5 * rng.signed());
            let raw = RawJointPose {
                delta_rotation: Some(q.to_array()),
                ..Default::default()
            };
            pose.set_raw(mesh.skeleton(), joint, &raw).unwrap();
        }
        let method = [Method::Lbs, Method::Dqs, Method::Rigid, Method::Lbs][round];
        let posed = reference::deform(&mesh, &pose, method, false)
            .unwrap()
            .positions;
        hits += agrees_with_brute(&t, mesh.positions(), &posed, &mut rng);
    }
    assert!(hits > 500, "the rays hit the arm: {hits} hits");
}

#[test]
fn the_tree_answers_what_every_triangle_answers_on_soups() {
    // Random triangles with shared, repeated and degenerate ones: the tree
    // is built at one set of positions and queried at another.
    let mut rng = SplitMix(0x5009);
    for n in [1usize, 3, 17, 400] {
        let vertices = 3 * n;
        let rest: Vec<[f32; 3]> = (0..vertices)
            .map(|_| [rng.signed(), rng.signed(), rng.signed()])
            .collect();
        let moved: Vec<[f32; 3]> = rest
            .iter()
            .map(|p| p.map(|c| c + 0.3 * rng.signed()))
            .collect();
        let mut corners: Vec<[u32; 3]> = (0..n as u32)
            .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
            .collect();
        corners.push([0, 0, 0]);
        corners.push(corners[0]);
        if vertices >= 6 {
            corners.push([0, 1, 4]);
        }
        let t = Triangles::new(corners, vertices).unwrap();
        agrees_with_brute(&t, &rest, &moved, &mut rng);
    }
}

#[test]
fn joint_boxes_partition_the_frame_and_name_the_weighted_joint() {
    let spec = ArmSpec::default();
    let mesh = cylinder_arm(spec).unwrap();
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let raw = RawJointPose {
        delta_rotation: Some(Quat::from_rotation_z(1.2).to_array()),
        ..Default::default()
    };
    pose.set_raw(mesh.skeleton(), "elbow", &raw).unwrap();
    let posed = reference::deform(&mesh, &pose, Method::Lbs, false)
        .unwrap()
        .positions;
    let mut boxes = Vec::new();
    let returned = joint_bounds(
        mesh.influences(),
        posed.iter().copied(),
        mesh.skeleton().len(),
        &mut boxes,
    );
    let (mut all, mut union) = (Aabb::EMPTY, Aabb::EMPTY);
    posed.iter().for_each(|p| all.grow(*p));
    for b in boxes.iter().filter(|b| !b.is_empty()) {
        union = Aabb::union(&union, b);
    }
    assert_eq!(union, all);
    // What it returns is the frame's box, grown point by point here.
    assert_eq!(returned, all);
    // Each box is exactly its dominated vertices' box, counted apart.
    for (j, b) in boxes.iter().enumerate() {
        let mut want = Aabb::EMPTY;
        for (v, p) in posed.iter().enumerate() {
            if mesh.influences().dominant(v) == j {
                want.grow(*p);
            }
        }
        assert_eq!(*b, want, "joint {j}");
    }
    // The arm's first ring is all upper arm and its last all forearm: a
    // hit at a corner of their triangles names that joint.
    let t = Triangles::new(cylinder_arm_triangles(spec), mesh.vertex_count()).unwrap();
    let last = t.len() as u32 - 1;
    assert_eq!(dominant_joint(mesh.influences(), &t, 0, [1.0, 0.0, 0.0]), 0);
    assert_eq!(
        dominant_joint(mesh.influences(), &t, last, [1.0, 0.0, 0.0]),
        1
    );
}

#[test]
fn a_stack_of_one_triangle_keeps_only_what_it_reports_and_counts_the_rest() {
    // 1,000 copies of one triangle: every ray through it meets them all at
    // one distance; `All(5)` reports the five lowest triangles and counts
    // the thousand.
    let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let t = Triangles::new(vec![[0, 1, 2]; 1000], 3).unwrap();
    let (bvh, boxes) = tree(&t, &p);
    let ray = Ray::new([0.2, 0.2, 1.0], [0.0, 0.0, -1.0], None).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    assert_eq!(
        raycast(&bvh, &boxes, &p, &ray, HitMode::All(5), &mut a),
        Ok(1000)
    );
    assert_eq!(
        raycast_brute(&t, &p, &ray, HitMode::All(5), &mut b),
        Ok(1000)
    );
    assert_eq!(a, b);
    assert_eq!(
        a.iter().map(|h| h.triangle).collect::<Vec<_>>(),
        [0, 1, 2, 3, 4]
    );
    assert!(a.capacity() <= 64, "kept {} hits", a.capacity());
    raycast(&bvh, &boxes, &p, &ray, HitMode::Closest, &mut a).unwrap();
    assert_eq!(a[0].triangle, 0, "ties go to the lowest triangle");
}

#[test]
fn far_origins_and_far_points_still_agree_with_every_triangle() {
    let spec = ArmSpec::default();
    let mesh = cylinder_arm(spec).unwrap();
    let t = Triangles::new(cylinder_arm_triangles(spec), mesh.vertex_count()).unwrap();
    let p = mesh.positions();
    let (bvh, boxes) = tree(&t, p);
    let mut rng = SplitMix(0xFA4);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for far in [1e3f32, 1e6, 1e9] {
        for _ in 0..40 {
            let dir = [rng.signed(), rng.signed(), rng.signed()];
            let o = dir.map(|c| -c * far);
            // Aimed back at a point of the arm's box.
            let target = [8.0 * rng.unit(), rng.signed() * 0.6, rng.signed() * 0.6];
            let d = std::array::from_fn(|k| target[k] - o[k]);
            let ray = Ray::new(o, d, None).unwrap();
            let na = raycast(&bvh, &boxes, p, &ray, HitMode::Closest, &mut a).unwrap();
            let nb = raycast_brute(&t, p, &ray, HitMode::Closest, &mut b).unwrap();
            assert_eq!((na, &a), (nb, &b), "from {far}");
            let q = QueryPoint::new(o).unwrap();
            assert_eq!(
                nearest(&bvh, &boxes, p, &q, f64::INFINITY).unwrap(),
                nearest_brute(&t, p, &q, f64::INFINITY).unwrap(),
                "from {far}"
            );
        }
    }
}
