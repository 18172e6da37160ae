//! LBS straight into 16-bit positions and normals (the `q16` wire arrays)
//! gives the integers that quantising the float frame gives, bit for bit,
//! over a box
//! that holds the frame, and its witness vertices' range (issue 4,
//! WebSocket throughput).

use crate::common;

use common::{backends, bbox, fast, pose_each};
use glam::Quat;
use skinwire::procedural::bench_mesh;
use skinwire::skin::pose::RawJointPose;
use skinwire::skin::{
    Backend, JointCache, Method, Pose, SkinError, SkinnedMesh, Threads, deform_lbs_quantised,
};

fn bent(mesh: &SkinnedMesh, amount: f32) -> Pose {
    pose_each(mesh, |j| RawJointPose {
        delta_rotation: Some(
            Quat::from_euler(glam::EulerRot::ZYX, amount, 0.07 * j as f32, -0.3 * amount)
                .to_array(),
        ),
        ..Default::default()
    })
}

/// The definition, per value, written out here.
fn quantise(p: f32, origin: f32, scale: f32) -> u16 {
    let y = (p - origin) * scale + 0.5;
    let y = if y > 0.0 { y } else { 0.0 };
    let y = if y < 65535.0 { y } else { 65535.0 };
    y as u16
}

/// The wire's snorm16, written out here: `round(n·32767)` half away from
/// zero, clamped to ±32767, as the i16's bits.
fn snorm(n: f32) -> u16 {
    let y = (n * 32767.0).clamp(-32767.0, 32767.0);
    let r = y + 0.5f32.copysign(y);
    (r as i32) as i16 as u16
}

#[test]
fn quantised_lbs_is_the_float_frame_quantised_bit_for_bit_within_its_box() {
    // Odd counts so the last SIMD block is partial; 1 to 4 influences.
    let (mut worst_ratio, mut worst_cover) = (0f32, 1f32);
    for (n, k) in [(1001usize, 1usize), (2003, 2), (4099, 4)] {
        let mesh = bench_mesh(n, 12, k).unwrap();
        for backend in backends() {
            for amount in [0.0f32, 0.4, 1.1] {
                let pose = bent(&mesh, amount);
                let (floats, float_normals) =
                    fast(&mesh, &pose, Method::Lbs, true, backend, Threads::Single).unwrap();
                let (lo, hi) = bbox(&floats);
                let (mut q, mut qn) = (vec![[0u16; 3]; n], vec![[0u16; 3]; n]);
                let mut cache = JointCache::new(mesh.skeleton());
                let got =
                    deform_lbs_quantised(&mesh, &pose, &mut cache, backend, &mut q, Some(&mut qn))
                        .unwrap();
                // Without normals: the same positions and box.
                let mut q_alone = vec![[0u16; 3]; n];
                let alone =
                    deform_lbs_quantised(&mesh, &pose, &mut cache, backend, &mut q_alone, None)
                        .unwrap();
                assert_eq!(alone, got);
                assert_eq!(q_alone, q);
                let label = format!("n={n} k={k} {} amount {amount}", backend.as_str());
                let Some(f) = got else {
                    assert_eq!(
                        backend,
                        Backend::Portable,
                        "{label}: only portable declines"
                    );
                    continue;
                };
                assert_ne!(backend, Backend::Portable, "{label}");
                let scale = f.step.map(|s| if s > 0.0 { 1.0 / s } else { 0.0 });
                for a in 0..3 {
                    // Weights sum to one: every position is inside the box.
                    let top = f.origin[a] + 65535.0 * f.step[a];
                    assert!(f.origin[a] <= lo[a] && hi[a] <= top, "{label}: axis {a}");
                    worst_ratio = worst_ratio.max((top - f.origin[a]) / (hi[a] - lo[a]));
                }
                for (v, (p, qv)) in floats.iter().zip(&q).enumerate() {
                    let want: [u16; 3] =
                        std::array::from_fn(|a| quantise(p[a], f.origin[a], scale[a]));
                    assert_eq!(*qv, want, "{label}: vertex {v}");
                }
                for (v, (nv, qv)) in float_normals.unwrap().iter().zip(&qn).enumerate() {
                    let want: [u16; 3] = std::array::from_fn(|a| snorm(nv[a]));
                    assert_eq!(*qv, want, "{label}: normal {v}");
                }
                // The witness range is the range of those vertices' values,
                // and spans most of the frame's own.
                let witnesses = mesh.lbs_groups().witnesses();
                assert!(!witnesses.is_empty(), "{label}");
                for a in 0..3 {
                    let values = witnesses.iter().map(|&w| q[w as usize][a]);
                    let (wlo, whi) = (values.clone().min().unwrap(), values.max().unwrap());
                    assert_eq!(
                        (f.witness_range.0[a], f.witness_range.1[a]),
                        (wlo, whi),
                        "{label}: axis {a}"
                    );
                    let all = q.iter().map(|v| v[a]);
                    let (qlo, qhi) = (all.clone().min().unwrap(), all.max().unwrap());
                    let covered = f32::from(whi - wlo) / f32::from(qhi - qlo).max(1.0);
                    worst_cover = worst_cover.min(covered);
                    assert!(
                        covered >= 0.9,
                        "{label}: axis {a}: witnesses span {covered:.3} of the frame"
                    );
                }
            }
        }
    }
    println!("joint box over the frame's bounding box, worst axis: {worst_ratio:.3}");
    println!("witness span over the frame's span, worst axis: {worst_cover:.3}");
}

#[test]
fn quantised_lbs_declines_wide_vertices_and_checks_lengths() {
    // Six influences: more than the fixed rows hold.
    let mesh = bench_mesh(300, 10, 6).unwrap();
    let pose = bent(&mesh, 0.3);
    let mut q = vec![[0u16; 3]; 300];
    for backend in backends() {
        let got = deform_lbs_quantised(
            &mesh,
            &pose,
            &mut JointCache::new(mesh.skeleton()),
            backend,
            &mut q,
            None,
        )
        .unwrap();
        assert_eq!(got, None, "{}", backend.as_str());
    }
    let mut short = vec![[0u16; 3]; 299];
    let mut cache = JointCache::new(mesh.skeleton());
    let short_positions = deform_lbs_quantised(
        &mesh,
        &pose,
        &mut cache,
        Backend::Portable,
        &mut short,
        None,
    );
    let mut short_normals = short.clone();
    let short_normals = deform_lbs_quantised(
        &mesh,
        &pose,
        &mut cache,
        Backend::Portable,
        &mut q,
        Some(&mut short_normals),
    );
    for got in [short_positions, short_normals] {
        assert!(
            matches!(got, Err(SkinError::Mismatch { what: "frame", .. })),
            "{got:?}"
        );
    }
    // Normals asked of a mesh without them.
    let bare = SkinnedMesh::new(
        mesh.skeleton().clone(),
        mesh.positions().to_vec(),
        None,
        mesh.influences().clone(),
    )
    .unwrap();
    let mut qn = vec![[0u16; 3]; 300];
    for backend in backends() {
        let got = deform_lbs_quantised(&bare, &pose, &mut cache, backend, &mut q, Some(&mut qn));
        assert_eq!(got, Err(SkinError::NoNormals), "{}", backend.as_str());
    }
}

#[test]
fn quantised_lbs_declines_a_pose_whose_matrices_overflow() {
    // Scale 1e30 on every joint of a chain: the skinning matrices overflow
    // to infinity two joints down, and no box can hold the frame.
    let mesh = bench_mesh(500, 6, 2).unwrap();
    let skel = mesh.skeleton();
    let pose = pose_each(&mesh, |_| RawJointPose {
        scale: Some([1e30; 3]),
        ..Default::default()
    });
    let mut q = vec![[0u16; 3]; 500];
    for backend in backends() {
        let got = deform_lbs_quantised(
            &mesh,
            &pose,
            &mut JointCache::new(skel),
            backend,
            &mut q,
            None,
        );
        assert!(matches!(got, Ok(None)), "{}: {got:?}", backend.as_str());
    }
}

#[test]
fn quantised_normals_decline_matrices_whose_cofactors_could_overflow() {
    // Scale 1e10 at the root: every matrix is finite and so is the box, but
    // a normal's squared cofactors would pass f32's range. Positions alone
    // still take the kernel path.
    let mesh = bench_mesh(500, 6, 2).unwrap();
    let pose = pose_each(&mesh, |j| RawJointPose {
        scale: (j == 0).then_some([1e10; 3]),
        ..Default::default()
    });
    let (mut q, mut qn) = (vec![[0u16; 3]; 500], vec![[0u16; 3]; 500]);
    let mut cache = JointCache::new(mesh.skeleton());
    for backend in backends().into_iter().filter(|b| *b != Backend::Portable) {
        let with = deform_lbs_quantised(&mesh, &pose, &mut cache, backend, &mut q, Some(&mut qn));
        assert!(matches!(with, Ok(None)), "{}: {with:?}", backend.as_str());
        let alone = deform_lbs_quantised(&mesh, &pose, &mut cache, backend, &mut q, None);
        assert!(
            matches!(alone, Ok(Some(_))),
            "{}: {alone:?}",
            backend.as_str()
        );
    }
}

/// The fused `q16` kernel is the grouped path's: it runs on a mesh whose
/// layout chose that path (for the attributes asked) and declines one that
/// chose the per-vertex path, which is then deformed into floats and
/// quantised from them (issue 11: the quantised path follows the choice).
#[test]
fn quantised_lbs_follows_the_meshes_path_choice() {
    use skinwire::procedural::MeshKind;
    use skinwire::skin::LbsPath;
    let n = 4099;
    for backend in backends() {
        if backend == Backend::Portable {
            continue;
        }
        for kind in [MeshKind::Chain, MeshKind::Random] {
            let mesh = kind.build(n, 64, 4).unwrap();
            let pose = bent(&mesh, 0.4);
            for normals in [false, true] {
                let (mut q, mut qn) = (vec![[0u16; 3]; n], vec![[0u16; 3]; n]);
                let mut cache = JointCache::new(mesh.skeleton());
                let got = deform_lbs_quantised(
                    &mesh,
                    &pose,
                    &mut cache,
                    backend,
                    &mut q,
                    normals.then_some(&mut qn[..]),
                )
                .unwrap();
                let label = format!("{} normals={normals} {}", kind.as_str(), backend.as_str());
                match mesh.lbs_path_for(normals) {
                    LbsPath::Grouped => assert!(got.is_some(), "{label}: grouped, yet declined"),
                    LbsPath::PerVertex => assert!(got.is_none(), "{label}: per-vertex, yet fused"),
                }
            }
            let expected = if kind == MeshKind::Chain {
                LbsPath::Grouped
            } else {
                LbsPath::PerVertex
            };
            assert_eq!(mesh.lbs_path_for(false), expected, "{}", kind.as_str());
        }
    }
}
