//! Subdivision near joints (paper §3; issue 9): the invariants on every
//! fixture and the paper's arm, 1:3 and 1:4, levels 1–3 and adaptive;
//! attributes at known points; welded seams under a posed frame; bones
//! blending's `t` recomputed, not interpolated; bad plans refused.
//!
//! Every expectation is computed from geometry here (areas, edge counts,
//! midpoints, the arm's analytic weights), not from the subdivision code.

use crate::common;

/// Subdivision here is never stopped.
static NEVER: skinwire::skin::Cancel = skinwire::skin::Cancel::never();

use std::collections::HashMap;

use glam::{DVec3, Quat, Vec3};
use skinwire::procedural::{arm, paper_arm, paper_arm_spec};
use skinwire::rig::Rig;
use skinwire::rig::subdivide::subdivide;
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::subdivision::{
    MAX_ADAPTIVE_LEVELS, Mode, Plan, Scheme, Stop, SubdivisionError, weld_by_position,
};
use skinwire::skin::{
    BindingMode, BonesBlendingBinding, BonesBlendingConfig, Frame, JointCache, JointIndex, Method,
    Pose, deform,
};

const FIXTURES: [&str; 5] = [
    "SimpleSkin.gltf",
    "RiggedSimple.gltf",
    "RiggedFigure.gltf",
    "CesiumMan.gltf",
    "RiggedSimple.glb",
];

fn triangles(rig: &Rig) -> Vec<[u32; 3]> {
    rig.primitives
        .iter()
        .flat_map(|p| {
            p.indices
                .chunks_exact(3)
                .map(move |t| [t[0], t[1], t[2]].map(|v| v + p.first_vertex as u32))
        })
        .collect()
}

fn welded(rig: &Rig) -> Vec<[u32; 3]> {
    let w = weld_by_position(rig.mesh.positions());
    triangles(rig)
        .into_iter()
        .map(|t| t.map(|v| w[v as usize]))
        .collect()
}

fn p64(rig: &Rig, v: u32) -> DVec3 {
    let [x, y, z] = rig.mesh.positions()[v as usize];
    DVec3::new(x.into(), y.into(), z.into())
}

fn edge_counts(tris: &[[u32; 3]]) -> HashMap<(u32, u32), usize> {
    let mut m = HashMap::new();
    for t in tris {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *m.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    m
}

/// Σ area vectors of the triangles: kept by any refinement that keeps
/// every triangle's orientation; a flipped piece subtracts twice its own.
fn vector_area(rig: &Rig) -> DVec3 {
    triangles(rig)
        .iter()
        .map(|t| 0.5 * (p64(rig, t[1]) - p64(rig, t[0])).cross(p64(rig, t[2]) - p64(rig, t[0])))
        .sum()
}

fn area(rig: &Rig) -> f64 {
    triangles(rig)
        .iter()
        .map(|t| {
            0.5 * (p64(rig, t[1]) - p64(rig, t[0]))
                .cross(p64(rig, t[2]) - p64(rig, t[0]))
                .length()
        })
        .sum()
}

/// A T-vertex: some vertex sits exactly at the midpoint of an edge (the only
/// place a midpoint split can leave one), or, on small meshes, anywhere
/// strictly inside an edge.
fn t_vertices(rig: &Rig, brute: bool) -> usize {
    let pos = rig.mesh.positions();
    let at: HashMap<[u32; 3], u32> = pos
        .iter()
        .enumerate()
        .map(|(i, p)| (p.map(|c| (c + 0.0).to_bits()), i as u32))
        .collect();
    let edges = edge_counts(&welded(rig));
    let mut bad = 0;
    for &(a, b) in edges.keys() {
        let m = ((Vec3::from_array(pos[a as usize]) + Vec3::from_array(pos[b as usize])) * 0.5)
            .to_array();
        if at.contains_key(&m.map(|c| (c + 0.0).to_bits())) {
            bad += 1;
        }
        if brute {
            let (pa, pb) = (p64(rig, a), p64(rig, b));
            let len = (pb - pa).length();
            for v in 0..pos.len() as u32 {
                let q = p64(rig, v);
                let s = (q - pa).dot(pb - pa) / (len * len);
                let off = (q - pa - (pb - pa) * s).length();
                if s > 1e-4 && s < 1.0 - 1e-4 && off < 1e-6 * len {
                    bad += 1;
                }
            }
        }
    }
    bad
}

/// Every invariant of a refinement of `before` into `after`.
fn check(name: &str, before: &Rig, after: &Rig, brute: bool) {
    assert_eq!(
        t_vertices(before, brute),
        0,
        "{name}: the source has T-vertices"
    );
    assert_eq!(t_vertices(after, brute), 0, "{name}: T-vertices after");
    let e0 = edge_counts(&welded(before));
    let e1 = edge_counts(&welded(after));
    let max0 = e0.values().copied().max().unwrap();
    let max1 = e1.values().copied().max().unwrap();
    assert!(max1 <= max0.max(2), "{name}: an edge in {max1} triangles");
    let closed0 = e0.values().all(|&c| c == 2);
    let closed1 = e1.values().all(|&c| c == 2);
    assert!(!closed0 || closed1, "{name}: a closed mesh opened");
    // The boundary is kept: its total length is unchanged.
    let boundary = |rig: &Rig, e: &HashMap<(u32, u32), usize>| -> f64 {
        e.iter()
            .filter(|(_, c)| **c == 1)
            .map(|(&(a, b), _)| (p64(rig, a) - p64(rig, b)).length())
            .sum()
    };
    let (b0, b1) = (boundary(before, &e0), boundary(after, &e1));
    assert!(
        (b0 - b1).abs() <= 1e-5 * b0.max(1.0),
        "{name}: boundary {b0} → {b1}"
    );
    let (a0, a1) = (area(before), area(after));
    assert!(
        ((a1 - a0) / a0).abs() < 1e-6,
        "{name}: area {a0} → {a1} ({:e})",
        (a1 - a0) / a0
    );
    let (v0, v1) = (vector_area(before), vector_area(after));
    assert!(
        (v1 - v0).length() < 1e-6 * a0,
        "{name}: vector area {v0} → {v1}: a triangle flipped"
    );
    // Every original vertex is still there, in its part's order.
    for (p, q) in before.primitives.iter().zip(&after.primitives) {
        let old = &before.mesh.positions()[p.first_vertex..p.first_vertex + p.vertex_count];
        let kept = &after.mesh.positions()[q.first_vertex..q.first_vertex + p.vertex_count];
        assert_eq!(old, kept, "{name}: old vertices moved");
    }
}

/// Each new triangle faces as its parent: the parent is the original
/// triangle whose plane holds the new one's centroid inside it.
fn check_orientation(name: &str, before: &Rig, after: &Rig) {
    let old = triangles(before);
    let normal = |rig: &Rig, t: &[u32; 3]| {
        (p64(rig, t[1]) - p64(rig, t[0])).cross(p64(rig, t[2]) - p64(rig, t[0]))
    };
    for t in triangles(after) {
        let c = (p64(after, t[0]) + p64(after, t[1]) + p64(after, t[2])) / 3.0;
        let n = normal(after, &t);
        let parent = old.iter().find(|o| {
            let (a, b, cc) = (p64(before, o[0]), p64(before, o[1]), p64(before, o[2]));
            let on = normal(before, o);
            let unit = on.normalize();
            if (c - a).dot(unit).abs() > 1e-5 {
                return false;
            }
            // Inside: the three sub-areas have the parent's orientation.
            [(a, b), (b, cc), (cc, a)]
                .iter()
                .all(|(p, q)| (*q - *p).cross(c - *p).dot(on) > -1e-9)
        });
        let parent = parent.unwrap_or_else(|| panic!("{name}: triangle {t:?} has no parent"));
        assert!(
            n.dot(normal(before, parent)) > 0.0,
            "{name}: triangle {t:?} faces against its parent"
        );
    }
}

fn elbow(rig: &Rig) -> JointIndex {
    rig.mesh.skeleton().index(arm::ELBOW).unwrap()
}

fn weights_config() -> BonesBlendingConfig {
    BonesBlendingConfig {
        mode: BindingMode::Weights,
        joints: Vec::new(),
    }
}

fn plan<'a>(
    joints: &'a [JointIndex],
    scheme: Scheme,
    levels: usize,
    binding: Option<&'a BonesBlendingConfig>,
) -> Plan<'a> {
    Plan {
        joints,
        scheme,
        mode: Mode::Levels(levels),
        binding,
        max_triangles: 4_000_000,
        max_vertices: 4_000_000,
        max_morph_deltas: 16 << 20,
        cancel: &NEVER,
    }
}

#[test]
fn the_arm_keeps_every_invariant_for_both_schemes_and_three_levels() {
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let joints = [elbow(&rig)];
    let cfg = weights_config();
    for scheme in [Scheme::Centroid, Scheme::Midpoint] {
        for levels in 1..=3 {
            let (out, done) = subdivide(&rig, &plan(&joints, scheme, levels, Some(&cfg))).unwrap();
            let name = format!("arm {} x{levels}", scheme.as_str());
            check(&name, &rig, &out, true);
            check_orientation(&name, &rig, &out);
            assert_eq!(done.levels.len(), levels);
            assert_eq!(done.stop, Stop::Levels);
            println!(
                "{name}: {} → {} triangles, {} → {} vertices",
                rig.triangle_count(),
                out.triangle_count(),
                rig.mesh.vertex_count(),
                out.mesh.vertex_count()
            );
        }
    }
}

#[test]
fn one_to_four_on_the_arm_counts_as_the_paper_draws_it() {
    // Weights binding: rings 3, 4, 5 (x = 3, 4, 5) are bound to the elbow;
    // the 2 × 12 × 2 = 48 triangles between them are connected. 1:4 makes
    // each four. Of each quad between rings 2–3 (and 5–6) one triangle has
    // its edge on the split ring, so 12 on each side are split in two.
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let cfg = weights_config();
    let joints = [elbow(&rig)];
    let (out, done) = subdivide(&rig, &plan(&joints, Scheme::Midpoint, 1, Some(&cfg))).unwrap();
    let l = &done.levels[0];
    assert_eq!(l.selected, 48);
    assert_eq!(l.repaired, 24);
    // Split edges: 3 rings × 12 ring edges + 2 × 12 × 2 between rings.
    let split_edges = 36 + 48;
    assert_eq!(
        out.mesh.vertex_count(),
        rig.mesh.vertex_count() + split_edges
    );
    assert_eq!(out.triangle_count(), rig.triangle_count() + 48 * 3 + 24);
    // 1:3 adds two triangles and one vertex per selected triangle.
    let (out3, _) = subdivide(&rig, &plan(&joints, Scheme::Centroid, 1, Some(&cfg))).unwrap();
    assert_eq!(out3.mesh.vertex_count(), rig.mesh.vertex_count() + 48);
    assert_eq!(out3.triangle_count(), rig.triangle_count() + 96);
}

#[test]
fn every_fixture_keeps_the_invariants() {
    for name in FIXTURES {
        let rig = common::load_fixture(name);
        let joints = [common::busiest_joint(&rig)];
        for scheme in [Scheme::Centroid, Scheme::Midpoint] {
            for levels in 1..=3 {
                let (out, _) = subdivide(&rig, &plan(&joints, scheme, levels, None)).unwrap();
                let label = format!("{name} {} x{levels}", scheme.as_str());
                check(&label, &rig, &out, rig.mesh.vertex_count() < 400);
                if levels == 1 {
                    check_orientation(&label, &rig, &out);
                }
                println!(
                    "{label}: {} → {} triangles",
                    rig.triangle_count(),
                    out.triangle_count()
                );
            }
        }
        // Adaptive, at the middle of the fixture's first clip, under LBS.
        let mut pose = Pose::for_skeleton(rig.mesh.skeleton());
        let clip = &rig.clips[0];
        clip.sample_into(
            clip.start() + 0.5 * clip.duration(),
            skinwire::skin::clip::Wrap::Clamp,
            &mut pose,
        );
        let frame = |m: &skinwire::skin::SkinnedMesh, _: &BonesBlendingBinding| {
            let mut f = Frame::new(m.vertex_count(), false);
            deform(
                m,
                &pose,
                Method::Lbs,
                &mut JointCache::new(m.skeleton()),
                &mut f,
            )?;
            Ok(f.positions().to_vec())
        };
        let p = Plan {
            mode: Mode::Adaptive {
                max_curvature: 5f32.to_radians(),
                frame: &frame,
            },
            max_triangles: 100_000,
            ..plan(&joints, Scheme::Midpoint, 1, None)
        };
        let (out, done) = subdivide(&rig, &p).unwrap();
        let label = format!("{name} adaptive");
        check(&label, &rig, &out, false);
        println!(
            "{label}: {} → {} triangles in {} levels, stop {:?}",
            rig.triangle_count(),
            out.triangle_count(),
            done.levels.len(),
            done.stop
        );
        assert!(out.triangle_count() <= 100_000);
    }
}

#[test]
fn new_vertices_carry_the_arms_analytic_attributes() {
    // On the arm the elbow weight is clamp((x − 2) / 4, 0, 1), linear
    // between rings, and a normal is radial: every new vertex of one 1:4
    // level, a midpoint of two vertices on the circle, lies at their mean
    // angle, so its interpolated normal is radial at its own position.
    // Two levels keep the weights linear.
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let cfg = weights_config();
    let joints = [elbow(&rig)];
    let (out1, _) = subdivide(&rig, &plan(&joints, Scheme::Midpoint, 1, Some(&cfg))).unwrap();
    let n0 = rig.mesh.vertex_count();
    let normals = out1.mesh.normals().unwrap();
    for (v, (p, n)) in out1
        .mesh
        .positions()
        .iter()
        .zip(normals)
        .enumerate()
        .skip(n0)
    {
        let radial = Vec3::new(0.0, p[1], p[2]).normalize();
        let n = Vec3::from_array(*n);
        assert!((n.length() - 1.0).abs() < 1e-6, "normal not unit");
        assert!(
            n.dot(radial) > 1.0 - 1e-6,
            "vertex {v}: normal {n} vs {radial}"
        );
    }
    let (out, _) = subdivide(&rig, &plan(&joints, Scheme::Midpoint, 2, Some(&cfg))).unwrap();
    for v in n0..out.mesh.vertex_count() {
        let [x, _, _] = out.mesh.positions()[v];
        let we: f32 = out
            .mesh
            .influences()
            .vertex(v)
            .filter(|(j, _)| *j == arm::ELBOW)
            .map(|(_, w)| w)
            .sum();
        let expected = ((x - 2.0) / 4.0).clamp(0.0, 1.0);
        assert!(
            (we - expected).abs() < 1e-6,
            "vertex {v} at x={x}: {we} vs {expected}"
        );
    }
}

#[test]
fn bones_blending_t_is_recomputed_from_weights_and_from_position() {
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let joints = [elbow(&rig)];
    // Weights binding: t = w_elbow / (w_shoulder + w_elbow) of the blended weights.
    let cfg = weights_config();
    let (out, _) = subdivide(&rig, &plan(&joints, Scheme::Midpoint, 1, Some(&cfg))).unwrap();
    let b = BonesBlendingBinding::build(&out.mesh, &cfg).unwrap();
    let mut checked = 0;
    for (v, j, t) in b.assignments() {
        assert_eq!(j.get(), arm::ELBOW);
        let x = out.mesh.positions()[v][0];
        assert!((t - (x - 2.0) / 4.0).abs() < 1e-6, "v{v} x={x} t={t}");
        checked += 1;
    }
    assert!(checked > 36, "{checked}");
    // Geometric binding: t = clamp((x − L − t_min) / (t_max − t_min)).
    let geo = BonesBlendingConfig {
        mode: BindingMode::Geometric,
        joints: vec![skinwire::skin::JointConfig {
            joint: elbow(&rig),
            t_min: Some(-1.5),
            t_max: Some(1.5),
            child: None,
            curve: skinwire::skin::TCurve::Linear,
        }],
    };
    let (out, _) = subdivide(&rig, &plan(&joints, Scheme::Midpoint, 1, Some(&geo))).unwrap();
    let b = BonesBlendingBinding::build(&out.mesh, &geo).unwrap();
    for (v, _, t) in b.assignments() {
        let x = out.mesh.positions()[v][0];
        let expected = ((x - 4.0 + 1.5) / 3.0).clamp(0.0, 1.0);
        assert!(
            (t - expected).abs() < 1e-6,
            "v{v} x={x} t={t} vs {expected}"
        );
    }
}

/// The arm with a UV seam along angle 0: those vertices are duplicated with
/// u = 1 and the last segment's triangles use the copies.
fn seamed_arm() -> Rig {
    let spec = paper_arm_spec();
    let mut rig = paper_arm(spec).unwrap();
    let s = spec.segments;
    let n = rig.mesh.vertex_count();
    let mut positions = rig.mesh.positions().to_vec();
    let mut normals = rig.mesh.normals().unwrap().to_vec();
    let mut lists: Vec<Vec<(usize, f32)>> = (0..n)
        .map(|v| rig.mesh.influences().vertex(v).collect())
        .collect();
    let mut uv: Vec<[f32; 2]> = (0..n)
        .map(|v| {
            let [x, y, z] = positions[v];
            let a = z.atan2(y).rem_euclid(std::f32::consts::TAU) / std::f32::consts::TAU;
            [a, x / 8.0]
        })
        .collect();
    let mut copy = HashMap::new();
    for ring in 0..spec.rings {
        let v = ring * s;
        copy.insert(v as u32, positions.len() as u32);
        positions.push(positions[v]);
        normals.push(normals[v]);
        lists.push(lists[v].clone());
        uv.push([1.0, uv[v][1]]);
    }
    let p = &mut rig.primitives[0];
    for t in p.indices.chunks_exact_mut(3) {
        // Triangles of the last segment (they touch segment s−1 and 0 of a ring).
        let seg = |v: u32| (v as usize) < n - 2 && v as usize % s == s - 1;
        if t.iter().any(|&v| seg(v)) {
            for v in t.iter_mut() {
                if let Some(&c) = copy.get(v) {
                    *v = c;
                }
            }
        }
    }
    p.vertex_count = positions.len();
    p.texcoords = Some(uv);
    let infl = skinwire::skin::Influences::from_lists(3, &lists).unwrap();
    rig.mesh = skinwire::skin::SkinnedMesh::new(
        rig.mesh.skeleton().clone(),
        positions,
        Some(normals),
        infl,
    )
    .unwrap();
    rig
}

fn posed(rig: &Rig, method: Method<'_>, pose: &Pose) -> Vec<[f32; 3]> {
    let mut frame = Frame::new(rig.mesh.vertex_count(), false);
    let mut cache = JointCache::new(rig.mesh.skeleton());
    deform(&rig.mesh, pose, method, &mut cache, &mut frame).unwrap();
    frame.positions().to_vec()
}

fn twisted_elbow(rig: &Rig, angle: f32) -> Pose {
    let skel = rig.mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    pose.set_raw(
        skel,
        "elbow",
        &RawJointPose {
            delta_rotation: Some(
                (Quat::from_rotation_x(angle) * Quat::from_rotation_z(0.7)).to_array(),
            ),
            ..Default::default()
        },
    )
    .unwrap();
    pose
}

#[test]
fn welded_seams_stay_welded_under_a_posed_frame() {
    let seamed = seamed_arm();
    let cfg = weights_config();
    let joints = [elbow(&seamed)];
    let cesium = common::load_fixture("CesiumMan.gltf");
    let cj = [common::busiest_joint(&cesium)];
    for (name, rig, joints, cfg) in [
        ("seamed arm", &seamed, &joints[..], Some(&cfg)),
        ("CesiumMan", &cesium, &cj[..], None),
    ] {
        for scheme in [Scheme::Midpoint, Scheme::Centroid] {
            let (out, _) = subdivide(rig, &plan(joints, scheme, 2, cfg)).unwrap();
            check(name, rig, &out, false);
            let weld = weld_by_position(out.mesh.positions());
            let seams = weld
                .iter()
                .enumerate()
                .filter(|(v, w)| **w as usize != *v)
                .count();
            let before = weld_by_position(rig.mesh.positions());
            let seams_before = before
                .iter()
                .enumerate()
                .filter(|(v, w)| **w as usize != *v)
                .count();
            assert!(
                seams > seams_before || scheme == Scheme::Centroid,
                "{name}: no new seam vertex"
            );
            let binding = BonesBlendingBinding::build(&out.mesh, &weights_config()).unwrap();
            let pose = match name {
                "CesiumMan" => {
                    let mut p = Pose::for_skeleton(out.mesh.skeleton());
                    let c = &out.clips[0];
                    c.sample_into(
                        c.start() + 0.5 * c.duration(),
                        skinwire::skin::clip::Wrap::Clamp,
                        &mut p,
                    );
                    p
                }
                _ => twisted_elbow(&out, 2.5),
            };
            for method in [Method::Lbs, Method::Dqs, Method::BonesBlending(&binding)] {
                let f = posed(&out, method, &pose);
                for (v, &w) in weld.iter().enumerate() {
                    assert_eq!(
                        f[v], f[w as usize],
                        "{name}: seam vertex {v} and {w} parted"
                    );
                }
            }
            println!(
                "{name} {}: {seams} seam vertices stay welded",
                scheme.as_str()
            );
        }
    }
    // The seam's UVs are interpolated per side: u = 1 on the copies.
    let (out, _) = subdivide(&seamed, &plan(&joints, Scheme::Midpoint, 1, Some(&cfg))).unwrap();
    let uv = out.primitives[0].texcoords.as_ref().unwrap();
    let weld = weld_by_position(out.mesh.positions());
    let mut pairs = 0;
    for (v, &w) in weld.iter().enumerate() {
        if w as usize != v {
            assert_eq!(uv[v][0], 1.0, "copy side has u = 1");
            assert_eq!(uv[w as usize][0], 0.0, "first side has u = 0");
            assert_eq!(uv[v][1], uv[w as usize][1]);
            pairs += 1;
        }
    }
    assert!(pairs > spec_rings(), "{pairs}");
}

fn spec_rings() -> usize {
    paper_arm_spec().rings
}

#[test]
fn adaptive_refines_until_the_curvature_is_under_the_threshold() {
    // With smoothstep t the bent skin is smooth, so refinement drives the
    // paper's curvature down and the adaptive mode converges. With the
    // paper's linear t it cannot: t's slope jumps at the blend edges (x = 2
    // and 6), a crease (measured: > 20° added at θ = 1.6) that no
    // refinement removes, so it runs into its triangle budget.
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let joints = [elbow(&rig)];
    let skel = rig.mesh.skeleton().clone();
    let mut pose = Pose::for_skeleton(&skel);
    pose.set_raw(
        &skel,
        "elbow",
        &RawJointPose {
            delta_rotation: Some(Quat::from_rotation_z(1.6).to_array()),
            ..Default::default()
        },
    )
    .unwrap();
    let frame = |m: &skinwire::skin::SkinnedMesh, b: &BonesBlendingBinding| {
        let mut f = Frame::new(m.vertex_count(), false);
        deform(
            m,
            &pose,
            Method::BonesBlending(b),
            &mut JointCache::new(m.skeleton()),
            &mut f,
        )?;
        Ok(f.positions().to_vec())
    };
    let limit = 12f32.to_radians();
    let smooth = BonesBlendingConfig {
        mode: BindingMode::Weights,
        joints: vec![skinwire::skin::JointConfig {
            joint: elbow(&rig),
            t_min: None,
            t_max: None,
            child: None,
            curve: skinwire::skin::TCurve::Smoothstep,
        }],
    };
    let p = Plan {
        mode: Mode::Adaptive {
            max_curvature: limit,
            frame: &frame,
        },
        ..plan(&joints, Scheme::Midpoint, 1, Some(&smooth))
    };
    let (out, done) = subdivide(&rig, &p).unwrap();
    check("adaptive arm", &rig, &out, false);
    let per_level: Vec<f32> = done
        .levels
        .iter()
        .map(|l| l.max_curvature.unwrap().to_degrees())
        .collect();
    println!(
        "adaptive smoothstep: {} levels, stop {:?}, curvature per level {per_level:?}, final {:?} deg",
        done.levels.len(),
        done.stop,
        done.final_curvature.map(f32::to_degrees)
    );
    assert!(per_level[0] > 12.0, "the coarse arm is over the threshold");
    assert_eq!(done.stop, Stop::Converged, "{:?}", done.levels);
    assert!(done.final_curvature.unwrap() <= limit);
    assert!(out.triangle_count() > rig.triangle_count());

    let cfg = weights_config();
    let linear = Plan {
        binding: Some(&cfg),
        max_triangles: 100_000,
        ..p
    };
    let (_, done) = subdivide(&rig, &linear).unwrap();
    println!(
        "adaptive linear: stop {:?}, final {:?} deg",
        done.stop,
        done.final_curvature.map(f32::to_degrees)
    );
    assert_eq!(done.stop, Stop::Budget);
    assert!(done.levels.len() < MAX_ADAPTIVE_LEVELS);
    assert!(done.final_curvature.unwrap().to_degrees() > 20.0);

    // With a budget just above the mesh, it stops at the budget, unrefined.
    let tight = Plan {
        max_triangles: rig.triangle_count() + 10,
        ..p
    };
    let (out, done) = subdivide(&rig, &tight).unwrap();
    assert_eq!(done.stop, Stop::Budget);
    assert_eq!(out.triangle_count(), rig.triangle_count());
}

#[test]
fn bad_plans_are_refused_with_their_reason() {
    let rig = paper_arm(paper_arm_spec()).unwrap();
    let joints = [elbow(&rig)];
    let cfg = weights_config();
    for levels in [0, 5] {
        let e = subdivide(&rig, &plan(&joints, Scheme::Midpoint, levels, Some(&cfg))).unwrap_err();
        assert_eq!(e, SubdivisionError::Levels(levels));
    }
    let e = subdivide(&rig, &plan(&[], Scheme::Midpoint, 1, Some(&cfg))).unwrap_err();
    assert_eq!(e, SubdivisionError::NoJoints);
    let small = Plan {
        max_triangles: rig.triangle_count() + 5,
        ..plan(&joints, Scheme::Midpoint, 1, Some(&cfg))
    };
    match subdivide(&rig, &small).unwrap_err() {
        SubdivisionError::BudgetExceeded {
            level: 1,
            triangles,
            ..
        } => {
            assert_eq!(triangles, rig.triangle_count() + 48 * 3 + 24)
        }
        other => panic!("{other:?}"),
    }
    // The wrist has no child bone region: no triangle is bound to it.
    let wrist = [rig.mesh.skeleton().index(arm::WRIST).unwrap()];
    let e = subdivide(&rig, &plan(&wrist, Scheme::Midpoint, 1, None)).unwrap_err();
    assert!(
        matches!(e, SubdivisionError::NothingConnected { .. }),
        "{e}"
    );
}

/// The arm with two UV sets and a vertex colour, each a linear
/// function of the bind position, so that interpolation can be checked
/// exactly anywhere.
fn attributed_arm() -> Rig {
    let mut rig = paper_arm(paper_arm_spec()).unwrap();
    let pos = rig.mesh.positions().to_vec();
    let uv1 = |p: &[f32; 3]| [p[0] / 8.0, p[1] + 0.5];
    let rgba = |p: &[f32; 3]| [p[0] / 8.0, p[1] + 0.5, p[2] + 0.5, 1.0];
    rig.primitives[0].texcoords = Some(pos.iter().map(|p| [p[0] / 8.0, p[2] + 0.5]).collect());
    rig.primitives[0].attributes = vec![
        skinwire::rig::VertexAttribute {
            semantic: skinwire::rig::AttributeSemantic::TexCoord(1),
            data: pos.iter().flat_map(uv1).collect(),
        },
        skinwire::rig::VertexAttribute {
            semantic: skinwire::rig::AttributeSemantic::Color(0),
            data: pos.iter().flat_map(rgba).collect(),
        },
    ];
    rig
}

#[test]
fn extra_uv_sets_and_colours_survive_export_and_interpolate_linearly() {
    let rig = attributed_arm();
    // Export and import keep them, bit for bit.
    let again = skinwire::rig::import(
        &skinwire::rig::export::rig_glb(&rig),
        &skinwire::rig::ImportLimits::default(),
    )
    .unwrap();
    assert_eq!(again.primitives[0].attributes, rig.primitives[0].attributes);
    assert_eq!(again.primitives[0].texcoords, rig.primitives[0].texcoords);
    let joints = [elbow(&rig)];
    let cfg = weights_config();
    for (scheme, levels) in [(Scheme::Midpoint, 2), (Scheme::Centroid, 2)] {
        let (out, _) = subdivide(&again, &plan(&joints, scheme, levels, Some(&cfg))).unwrap();
        let attrs = &out.primitives[0].attributes;
        let uv0 = out.primitives[0].texcoords.as_ref().unwrap();
        assert_eq!(attrs.len(), 2);
        assert_eq!(
            attrs[0].semantic,
            skinwire::rig::AttributeSemantic::TexCoord(1)
        );
        assert_eq!(
            attrs[1].semantic,
            skinwire::rig::AttributeSemantic::Color(0)
        );
        let n = out.mesh.vertex_count();
        assert_eq!(attrs[0].data.len(), 2 * n);
        assert_eq!(attrs[1].data.len(), 4 * n);
        for (v, p) in out.mesh.positions().iter().enumerate() {
            let want_uv = [p[0] / 8.0, p[1] + 0.5];
            let want_rgba = [p[0] / 8.0, p[1] + 0.5, p[2] + 0.5, 1.0];
            for (got, want) in attrs[0].data[2 * v..2 * v + 2].iter().zip(want_uv) {
                assert!((got - want).abs() < 1e-6, "v{v} uv1");
            }
            assert!((uv0[v][0] - p[0] / 8.0).abs() < 1e-6 && (uv0[v][1] - p[2] - 0.5).abs() < 1e-6);
            for (got, want) in attrs[1].data[4 * v..4 * v + 4].iter().zip(want_rgba) {
                assert!((got - want).abs() < 1e-6, "v{v} colour");
            }
        }
    }
}

/// Two targets on the seamed arm, their deltas smooth functions of the
/// position (so a seam's two copies move alike): one over the forearm
/// with normal deltas, one scattered over every seventh vertex.
fn morphing_arm() -> (Rig, Vec<skinwire::skin::SparseTarget>) {
    let rig = seamed_arm();
    let p = rig.mesh.positions();
    let forearm: Vec<u32> = (0..p.len() as u32)
        .filter(|&v| p[v as usize][0] > 3.5)
        .collect();
    let scattered: Vec<u32> = (0..p.len() as u32)
        .filter(|&v| {
            let [x, y, z] = p[v as usize];
            ((x * 3.0 + y * 5.0 + z * 7.0).abs() as u32).is_multiple_of(7)
        })
        .collect();
    let f = |v: &u32| {
        let [x, y, z] = p[*v as usize];
        [0.1 * x.sin(), 0.05 * x * y, 0.02 * z]
    };
    let g = |v: &u32| {
        let [x, y, z] = p[*v as usize];
        [0.03 * z, -0.04 * y, 0.06 * (x * 0.5).cos()]
    };
    let targets = vec![
        skinwire::skin::SparseTarget {
            positions: forearm.iter().map(f).collect(),
            normals: Some(forearm.iter().map(g).collect()),
            vertices: forearm,
        },
        skinwire::skin::SparseTarget {
            positions: scattered.iter().map(g).collect(),
            normals: None,
            vertices: scattered,
        },
    ];
    (rig, targets)
}

/// Morphing commutes with subdivision on positions: the refined mesh
/// morphed at some weights equals the morphed mesh refined (a new vertex
/// is a fixed combination of its parents, and so are its deltas).
#[test]
fn morph_targets_are_interpolated_so_that_morphing_commutes_with_subdivision() {
    let (rig, targets) = morphing_arm();
    let mut morphing = rig.clone();
    morphing.mesh = rig.mesh.clone().with_morph_targets(&targets).unwrap();
    let weights = [0.7, -0.4];
    let t = morphing.mesh.morph_targets().unwrap();
    let (bent, _) = t.morphed_bind(rig.mesh.positions(), rig.mesh.normals(), &weights);
    let mut morphed = rig.clone();
    morphed.mesh = skinwire::skin::SkinnedMesh::new(
        rig.mesh.skeleton().clone(),
        bent,
        rig.mesh.normals().map(<[_]>::to_vec),
        rig.mesh.influences().clone(),
    )
    .unwrap();
    let joints = [elbow(&rig)];
    let cfg = weights_config();
    for scheme in [Scheme::Midpoint, Scheme::Centroid] {
        let p = plan(&joints, scheme, 2, Some(&cfg));
        let (a, _) = subdivide(&morphing, &p).unwrap();
        let (b, _) = subdivide(&morphed, &p).unwrap();
        assert_eq!(a.mesh.vertex_count(), b.mesh.vertex_count());
        assert!(a.mesh.vertex_count() > rig.mesh.vertex_count());
        let ta = a
            .mesh
            .morph_targets()
            .expect("the refined mesh keeps its targets");
        assert_eq!(ta.target_count(), 2);
        assert!(ta.has_normals());
        assert!(
            ta.moved_vertices() > t.moved_vertices(),
            "new vertices near moved ones move too"
        );
        let (got, _) = ta.morphed_bind(a.mesh.positions(), a.mesh.normals(), &weights);
        let err = common::max_dist(&got, b.mesh.positions());
        assert!(err < 1e-5, "{}: {err:e}", scheme.as_str());
        // And the summary's morph list survives with the same targets.
        assert_eq!(a.morph, morphing.morph);
    }
}
