//! Rigs the code builds itself: the paper's two-bone arm and the bench meshes.
//!
//! They have known geometry, so tests can state exact expectations (a
//! vertex's distance from the bone axis, say) without any file.

use glam::{Quat, Vec3};

use crate::skin::bindings::InfluencesBuilder;
use crate::skin::skeleton::{JointDesc, Skeleton, Transform};
use crate::skin::{SkinError, SkinnedMesh};

/// Shape of the two-bone cylinder arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmSpec {
    /// Cylinder radius `r`.
    pub radius: f32,
    /// Length of each bone (upper arm, forearm).
    pub bone_length: f32,
    /// Rings of vertices along the arm (including both ends).
    pub rings: usize,
    /// Vertices per ring.
    pub segments: usize,
    /// Half-width of the LBS blend region around the elbow, along the arm.
    pub blend_half_width: f32,
}

impl Default for ArmSpec {
    fn default() -> Self {
        Self {
            radius: 0.5,
            bone_length: 4.0,
            rings: 41,
            segments: 16,
            blend_half_width: 1.0,
        }
    }
}

/// Joint indices of the arm.
pub mod arm {
    /// The shoulder, at the origin (root).
    pub const SHOULDER: usize = 0;
    /// The elbow, at `(L, 0, 0)`.
    pub const ELBOW: usize = 1;
    /// The wrist, at `(2L, 0, 0)`: the end of the forearm bone.
    pub const WRIST: usize = 2;
}

/// A cylinder of radius `r` outspread along +X from the shoulder at the
/// origin through the elbow at `L` to the wrist at `2L` (the paper's Figs. 4
/// and 8). LBS weights fall linearly from the upper arm to the forearm over
/// `L ± blend_half_width`; the middle ring is weighted 0.5/0.5. Normals point
/// radially outwards. Inverse bind matrices are derived from the rest pose.
pub fn cylinder_arm(spec: ArmSpec) -> Result<SkinnedMesh, SkinError> {
    let l = spec.bone_length;
    let joint = |name: &str, parent, x| JointDesc {
        name: name.into(),
        parent,
        rest: Transform {
            translation: Vec3::new(x, 0.0, 0.0),
            ..Transform::IDENTITY
        },
        inverse_bind: None,
    };
    let skeleton = Skeleton::new(vec![
        joint("shoulder", None, 0.0),
        joint("elbow", Some(0), l),
        joint("wrist", Some(1), l),
    ])?;
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut b = InfluencesBuilder::new(3);
    for ring in 0..spec.rings {
        let x = 2.0 * l * ring as f32 / (spec.rings - 1) as f32;
        let w1 =
            ((x - (l - spec.blend_half_width)) / (2.0 * spec.blend_half_width)).clamp(0.0, 1.0);
        for s in 0..spec.segments {
            let a = std::f32::consts::TAU * s as f32 / spec.segments as f32;
            let (sin, cos) = a.sin_cos();
            positions.push([x, spec.radius * cos, spec.radius * sin]);
            normals.push([0.0, cos, sin]);
            b.push(&[(arm::SHOULDER, 1.0 - w1), (arm::ELBOW, w1)])?;
        }
    }
    SkinnedMesh::new(skeleton, positions, Some(normals), b.finish())
}

/// Triangles of [`cylinder_arm`]: two per quad between consecutive rings,
/// wound outwards.
pub fn cylinder_arm_triangles(spec: ArmSpec) -> Vec<[u32; 3]> {
    let s = spec.segments as u32;
    let mut tris = Vec::new();
    for ring in 0..spec.rings as u32 - 1 {
        for k in 0..s {
            let a = ring * s + k;
            let b = ring * s + (k + 1) % s;
            let (c, d) = (a + s, b + s);
            tris.push([a, b, d]);
            tris.push([a, d, c]);
        }
    }
    tris
}

/// A synthetic mesh for the bench: a chain of `joints` joints along +X,
/// each bone 1 unit long with a small rest rotation, and `vertices`
/// vertices spread along the chain in runs of one bone each (as real meshes
/// come, part by part). Each vertex has `influences` non-zero weights on
/// consecutive joints of the chain; positions and normals are deterministic
/// pseudo-random around the bone.
pub fn bench_mesh(
    vertices: usize,
    joints: usize,
    influences: usize,
) -> Result<SkinnedMesh, SkinError> {
    let skeleton = chain_skeleton(joints)?;
    let joints = skeleton.len();
    let mut rng = SplitMix(0x5EED_5EED);
    let mut positions = Vec::with_capacity(vertices);
    let mut normals = Vec::with_capacity(vertices);
    let mut b = InfluencesBuilder::new(joints);
    let per_bone = vertices.div_ceil(joints - 1).max(1);
    let mut list = Vec::with_capacity(influences);
    for v in 0..vertices {
        // Vertices of bone `bone` lie around the segment from joint `bone`
        // to `bone + 1`, in bind space.
        let bone = (v / per_bone).min(joints - 2);
        let from = skeleton.bind_position(skeleton.index(bone)?);
        let to = skeleton.bind_position(skeleton.index(bone + 1)?);
        let along = rng.unit();
        let dir = Vec3::new(rng.signed(), rng.signed(), rng.signed()).normalize_or(Vec3::Y);
        let p = from.lerp(to, along) + dir * 0.3;
        positions.push(p.to_array());
        normals.push(dir.to_array());
        list.clear();
        let mut rest = 1.0f32;
        for k in 0..influences {
            let w = if k + 1 == influences {
                rest
            } else {
                rest * (0.5 + 0.3 * rng.unit())
            };
            rest -= w;
            // Consecutive joints, so that every pair is a parent and child.
            list.push(((bone + k).min(joints - 1).max(bone.saturating_sub(k)), w));
        }
        b.push(&list)?;
    }
    SkinnedMesh::new(skeleton, positions, Some(normals), b.finish())
}

/// A tiny deterministic generator (SplitMix64): the bench and tests need
/// reproducible meshes, not statistical quality.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[-1, 1)`.
    pub fn signed(&mut self) -> f32 {
        2.0 * self.unit() - 1.0
    }
}

/// A synthetic rig (the bench mesh as a [`crate::rig::Rig`]): `vertices`
/// vertices on a `joints`-joint chain with `influences` weights each,
/// triangles over consecutive vertex triples, and one 2-second clip that
/// bends every joint. For service tests and load tests at sizes no fixture
/// has.
pub fn synthetic_rig(
    vertices: usize,
    joints: usize,
    influences: usize,
) -> Result<crate::rig::Rig, SkinError> {
    use crate::skin::clip::{Channel, Clip, Interpolation, Property};
    let mesh = bench_mesh(vertices, joints, influences)?;
    let skel = mesh.skeleton();
    let channels = skel
        .joints()
        .map(|j| {
            let rest = skel.rest(j).rotation;
            let bent = rest * Quat::from_rotation_z(0.4) * Quat::from_rotation_x(0.2);
            let mut values = rest.to_array().to_vec();
            values.extend_from_slice(&bent.to_array());
            values.extend_from_slice(&rest.to_array());
            Channel::new(
                j,
                Property::Rotation,
                Interpolation::Linear,
                vec![0.0, 1.0, 2.0],
                values,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    rig_of(mesh, Clip::new("bend", channels))
}

/// [`realistic_mesh`] with [`swing_clip`]: a humanoid in motion, the
/// shaped-link measurement's rig (and the bench's codec mesh).
pub fn humanoid_rig(vertices: usize) -> Result<crate::rig::Rig, SkinError> {
    let mesh = realistic_mesh(vertices, 4)?;
    let clip = swing_clip(mesh.skeleton())?;
    rig_of(mesh, clip)
}

/// Eight joints (1–8) swinging through ±0.6 rad (scaled up a little per
/// joint) about X or Z over 2 s: a clip in motion whose frames differ as a
/// walking character's do.
pub fn swing_clip(skel: &Skeleton) -> Result<crate::skin::clip::Clip, SkinError> {
    use crate::skin::clip::{Channel, Clip, Interpolation, Property};
    let times = vec![0.0, 0.5, 1.0, 1.5, 2.0];
    let channels = (1..=8.min(skel.len() - 1))
        .map(|j| {
            let joint = skel.index(j)?;
            let axis = if j % 2 == 0 { Vec3::X } else { Vec3::Z };
            let values = [0.0f32, 0.6, 0.0, -0.6, 0.0]
                .iter()
                .flat_map(|&a| Quat::from_axis_angle(axis, a * (1.0 + j as f32 * 0.1)).to_array())
                .collect();
            Channel::new(
                joint,
                Property::Rotation,
                Interpolation::Linear,
                times.clone(),
                values,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Clip::new("swing", channels))
}

/// A one-primitive rig of `mesh` (triangles over consecutive vertices, no
/// materials) with one clip.
fn rig_of(mesh: SkinnedMesh, clip: crate::skin::clip::Clip) -> Result<crate::rig::Rig, SkinError> {
    let skel = mesh.skeleton();
    let vertices = mesh.vertex_count();
    let indices = (0..(vertices / 3 * 3) as u32).collect();
    let joint_nodes = (0..skel.len()).collect();
    with_centers(crate::rig::Rig {
        primitives: vec![crate::rig::Primitive {
            node: skel.len(),
            mesh: 0,
            index: 0,
            first_vertex: 0,
            vertex_count: vertices,
            indices,
            texcoords: None,
            attributes: Vec::new(),
            material: None,
        }],
        clips: vec![clip],
        joint_nodes,
        materials: Default::default(),
        warnings: Vec::new(),
        morph: Default::default(),
        mesh,
    })
}

/// `rig` with its centers of rotation, as import gives them (within
/// import's default budget).
fn with_centers(rig: crate::rig::Rig) -> Result<crate::rig::Rig, SkinError> {
    let limit = crate::rig::import::CENTER_TERMS;
    Ok(crate::rig::centers::attach(
        rig,
        None,
        limit,
        &crate::skin::Cancel::never(),
    )?)
}

/// The report's arm: the paper's coarse two-bone cylinder (Figs. 4, 8),
/// closed by a cap at each end so that its volume is defined, as a
/// [`crate::rig::Rig`]. The defaults give 9 rings one unit apart, so one
/// ring sits at the elbow, and an LBS blend over `L ± 2` (rings 3 to 5 blend
/// both joints), so the weights binding of bones blending binds the three
/// middle rings and their triangles are the ones "connected to" the elbow.
pub fn paper_arm_spec() -> ArmSpec {
    ArmSpec {
        radius: 0.5,
        bone_length: 4.0,
        rings: 9,
        segments: 12,
        blend_half_width: 2.0,
    }
}

/// [`cylinder_arm`] with end caps (a centre vertex at each end, a fan of
/// outward-wound triangles), as a rig with one primitive and no clips.
pub fn paper_arm(spec: ArmSpec) -> Result<crate::rig::Rig, SkinError> {
    let open = cylinder_arm(spec)?;
    let skel = open.skeleton().clone();
    let n = open.vertex_count();
    let mut positions = open.positions().to_vec();
    let mut normals = open.normals().expect("the arm has normals").to_vec();
    let mut b = InfluencesBuilder::new(skel.len());
    for v in 0..n {
        let list: Vec<(usize, f32)> = open.influences().vertex(v).collect();
        b.push(&list)?;
    }
    let l = spec.bone_length;
    positions.push([0.0, 0.0, 0.0]);
    normals.push([-1.0, 0.0, 0.0]);
    b.push(&[(arm::SHOULDER, 1.0)])?;
    positions.push([2.0 * l, 0.0, 0.0]);
    normals.push([1.0, 0.0, 0.0]);
    b.push(&[(arm::ELBOW, 1.0)])?;
    let mut tris = cylinder_arm_triangles(spec);
    let s = spec.segments as u32;
    let last = (spec.rings as u32 - 1) * s;
    let (c0, c1) = (n as u32, n as u32 + 1);
    for k in 0..s {
        let k1 = (k + 1) % s;
        // Seen from -X (outside the first cap) and from +X (outside the last).
        tris.push([c0, k1, k]);
        tris.push([c1, last + k, last + k1]);
    }
    let mesh = SkinnedMesh::new(skel, positions, Some(normals), b.finish())?;
    let vertex_count = mesh.vertex_count();
    with_centers(crate::rig::Rig {
        primitives: vec![crate::rig::Primitive {
            node: mesh.skeleton().len(),
            mesh: 0,
            index: 0,
            first_vertex: 0,
            vertex_count,
            indices: tris.into_iter().flatten().collect(),
            texcoords: None,
            attributes: Vec::new(),
            material: None,
        }],
        clips: Vec::new(),
        joint_nodes: (0..mesh.skeleton().len()).collect(),
        materials: Default::default(),
        warnings: Vec::new(),
        morph: Default::default(),
        mesh,
    })
}

/// The bench's three kinds of input mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshKind {
    /// [`bench_mesh`]: a 64-joint chain, vertices in runs of one bone, so
    /// one joint set per bone: the grouped path's best case.
    Chain,
    /// [`random_mesh`]: uniform random joint indices and weights, the
    /// input ozz-animation benchmarks on: nearly every vertex its own set.
    Random,
    /// [`realistic_mesh`]: a humanoid skeleton, vertices in rings along
    /// each limb reordered locally as a vertex-cache optimiser does, smooth
    /// weights over up to four nearby bones.
    Realistic,
}

impl MeshKind {
    /// Every kind.
    pub const ALL: [MeshKind; 3] = [MeshKind::Chain, MeshKind::Random, MeshKind::Realistic];

    /// The bench's name.
    pub fn as_str(self) -> &'static str {
        match self {
            MeshKind::Chain => "chain",
            MeshKind::Random => "random",
            MeshKind::Realistic => "realistic",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
    }

    /// A mesh of this kind.
    pub fn build(
        self,
        vertices: usize,
        joints: usize,
        influences: usize,
    ) -> Result<SkinnedMesh, SkinError> {
        match self {
            MeshKind::Chain => bench_mesh(vertices, joints, influences),
            MeshKind::Random => random_mesh(vertices, joints, influences),
            MeshKind::Realistic => realistic_mesh(vertices, influences),
        }
    }
}

/// The chain skeleton of [`bench_mesh`].
fn chain_skeleton(joints: usize) -> Result<Skeleton, SkinError> {
    let descs = (0..joints.max(2))
        .map(|j| JointDesc {
            name: format!("j{j}"),
            parent: j.checked_sub(1),
            rest: Transform {
                translation: if j == 0 { Vec3::ZERO } else { Vec3::X },
                rotation: Quat::from_rotation_z(0.05 * ((j % 7) as f32 - 3.0)),
                scale: Vec3::ONE,
            },
            inverse_bind: None,
        })
        .collect();
    Skeleton::new(descs)
}

/// `vertices` vertices on [`bench_mesh`]'s chain with `influences`
/// distinct joints each, drawn uniformly at random, and random weights:
/// the worst case for grouping by joint set (at 100k vertices and four
/// influences, about 93,000 sets).
pub fn random_mesh(
    vertices: usize,
    joints: usize,
    influences: usize,
) -> Result<SkinnedMesh, SkinError> {
    let skeleton = chain_skeleton(joints)?;
    let joints = skeleton.len();
    let influences = influences.clamp(1, 4).min(joints);
    let mut rng = SplitMix(0xD1CE_D1CE);
    let mut positions = Vec::with_capacity(vertices);
    let mut normals = Vec::with_capacity(vertices);
    let mut b = InfluencesBuilder::new(joints);
    let mut list: Vec<(usize, f32)> = Vec::with_capacity(influences);
    for _ in 0..vertices {
        list.clear();
        while list.len() < influences {
            let j = (rng.next_u64() % joints as u64) as usize;
            if list.iter().all(|&(k, _)| k != j) {
                list.push((j, 0.05 + rng.unit()));
            }
        }
        let at = skeleton.bind_position(skeleton.index(list[0].0)?);
        let dir = Vec3::new(rng.signed(), rng.signed(), rng.signed()).normalize_or(Vec3::Y);
        positions.push((at + dir * 0.3).to_array());
        normals.push(dir.to_array());
        b.push(&list)?;
    }
    SkinnedMesh::new(skeleton, positions, Some(normals), b.finish())
}

/// The humanoid skeleton of [`realistic_mesh`]: hips, a 3-joint spine,
/// neck, head and head top; per side a shoulder, arm, forearm, hand and three
/// three-joint fingers; a thigh, shin, foot and toe: 41 joints. Returns the
/// skeleton and each bone as (joint, child) for the limbs vertices wrap.
fn humanoid() -> Result<(Skeleton, Vec<(usize, usize)>), SkinError> {
    let mut descs: Vec<JointDesc> = Vec::new();
    let mut add = |name: String, parent: Option<usize>, t: Vec3| {
        descs.push(JointDesc {
            name,
            parent,
            rest: Transform {
                translation: t,
                rotation: Quat::IDENTITY,
                scale: Vec3::ONE,
            },
            inverse_bind: None,
        });
        descs.len() - 1
    };
    let hips = add("hips".into(), None, Vec3::new(0.0, 1.0, 0.0));
    let s1 = add("spine1".into(), Some(hips), Vec3::new(0.0, 0.12, 0.0));
    let s2 = add("spine2".into(), Some(s1), Vec3::new(0.0, 0.15, 0.0));
    let s3 = add("spine3".into(), Some(s2), Vec3::new(0.0, 0.15, 0.0));
    let neck = add("neck".into(), Some(s3), Vec3::new(0.0, 0.12, 0.0));
    let head = add("head".into(), Some(neck), Vec3::new(0.0, 0.1, 0.0));
    let head_top = add("head_top".into(), Some(head), Vec3::new(0.0, 0.2, 0.0));
    let mut bones = vec![
        (hips, s1),
        (s1, s2),
        (s2, s3),
        (s3, neck),
        (neck, head),
        (head, head_top),
    ];
    for side in [-1.0f32, 1.0] {
        let tag = if side < 0.0 { "l" } else { "r" };
        let shoulder = add(
            format!("{tag}_shoulder"),
            Some(s3),
            Vec3::new(0.08 * side, 0.1, 0.0),
        );
        let arm = add(
            format!("{tag}_arm"),
            Some(shoulder),
            Vec3::new(0.12 * side, 0.0, 0.0),
        );
        let fore = add(
            format!("{tag}_forearm"),
            Some(arm),
            Vec3::new(0.28 * side, 0.0, 0.0),
        );
        let hand = add(
            format!("{tag}_hand"),
            Some(fore),
            Vec3::new(0.25 * side, 0.0, 0.0),
        );
        bones.extend([(shoulder, arm), (arm, fore), (fore, hand)]);
        for f in 0..3 {
            let z = 0.025 * (f as f32 - 1.0);
            let base = add(
                format!("{tag}_finger{f}_1"),
                Some(hand),
                Vec3::new(0.08 * side, 0.0, z),
            );
            let mid = add(
                format!("{tag}_finger{f}_2"),
                Some(base),
                Vec3::new(0.04 * side, 0.0, 0.0),
            );
            let tip = add(
                format!("{tag}_finger{f}_3"),
                Some(mid),
                Vec3::new(0.03 * side, 0.0, 0.0),
            );
            bones.extend([(hand, base), (base, mid), (mid, tip)]);
        }
        let thigh = add(
            format!("{tag}_thigh"),
            Some(hips),
            Vec3::new(0.1 * side, -0.05, 0.0),
        );
        let shin = add(
            format!("{tag}_shin"),
            Some(thigh),
            Vec3::new(0.0, -0.45, 0.0),
        );
        let foot = add(
            format!("{tag}_foot"),
            Some(shin),
            Vec3::new(0.0, -0.45, 0.0),
        );
        let toe = add(
            format!("{tag}_toe"),
            Some(foot),
            Vec3::new(0.0, -0.05, 0.15),
        );
        bones.extend([(thigh, shin), (shin, foot), (foot, toe)]);
    }
    Ok((Skeleton::new(descs)?, bones))
}

/// A humanoid-like skinned mesh of about `vertices` vertices: every bone
/// of [`humanoid`] wrapped in rings of 24 vertices (more rings on longer
/// bones), weights from the distance to the four nearest bones
/// (`exp(−(d/0.06)²)`, the automatic-weights look), and the vertex order a
/// vertex-cache optimiser leaves: rings in order along each limb, shuffled
/// within windows of 48 vertices (two rings), so the same joint set comes
/// in short runs, as in real rigs (CesiumMan: mean run 3.1).
pub fn realistic_mesh(vertices: usize, influences: usize) -> Result<SkinnedMesh, SkinError> {
    const RING: usize = 24;
    const WINDOW: usize = 48;
    let (skeleton, bones) = humanoid()?;
    let influences = influences.clamp(1, 4);
    let bind: Vec<Vec3> = skeleton
        .joints()
        .map(|j| skeleton.bind_position(j))
        .collect();
    let lengths: Vec<f32> = bones
        .iter()
        .map(|&(a, c)| (bind[c] - bind[a]).length())
        .collect();
    let total: f32 = lengths.iter().sum();
    let rings_total = vertices.div_ceil(RING).max(bones.len());
    let mut rng = SplitMix(0x4EA1_15EC);
    let mut positions = Vec::with_capacity(vertices);
    let mut normals = Vec::with_capacity(vertices);
    'limbs: for (bi, &(a, c)) in bones.iter().enumerate() {
        let rings = ((lengths[bi] / total) * rings_total as f32).ceil().max(1.0) as usize;
        let axis = (bind[c] - bind[a]).normalize_or(Vec3::Y);
        let side = axis.any_orthonormal_vector();
        let up = axis.cross(side);
        let radius = 0.02 + 0.05 * lengths[bi].min(0.4);
        for r in 0..rings {
            let along = (r as f32 + 0.5) / rings as f32;
            let centre = bind[a].lerp(bind[c], along);
            for k in 0..RING {
                if positions.len() == vertices {
                    break 'limbs;
                }
                let phi = std::f32::consts::TAU * (k as f32 + 0.3 * rng.unit()) / RING as f32;
                let dir = side * phi.cos() + up * phi.sin();
                positions.push((centre + dir * radius).to_array());
                normals.push(dir.to_array());
            }
        }
    }
    // Short of the target (rounding): more rings on the torso.
    while positions.len() < vertices {
        let phi = std::f32::consts::TAU * rng.unit();
        let centre = bind[1].lerp(bind[3], rng.unit());
        let dir = Vec3::new(phi.cos(), 0.0, phi.sin());
        positions.push((centre + dir * 0.12).to_array());
        normals.push(dir.to_array());
    }
    // The cache optimiser's local reordering.
    let mut order: Vec<usize> = (0..vertices).collect();
    for w in order.chunks_mut(WINDOW) {
        for i in (1..w.len()).rev() {
            let j = (rng.next_u64() % (i as u64 + 1)) as usize;
            w.swap(i, j);
        }
    }
    let mut b = InfluencesBuilder::new(skeleton.len());
    let mut near: Vec<(f32, usize)> = Vec::with_capacity(bones.len());
    let mut list: Vec<(usize, f32)> = Vec::with_capacity(influences);
    let (mut out_p, mut out_n) = (Vec::with_capacity(vertices), Vec::with_capacity(vertices));
    for &v in &order {
        let p = Vec3::from(positions[v]);
        near.clear();
        for &(a, c) in &bones {
            let seg = bind[c] - bind[a];
            let t = ((p - bind[a]).dot(seg) / seg.length_squared().max(1e-12)).clamp(0.0, 1.0);
            near.push(((p - (bind[a] + seg * t)).length(), a));
        }
        near.sort_by(|x, y| x.0.total_cmp(&y.0));
        list.clear();
        for &(d, j) in &near {
            if list.len() == influences {
                break;
            }
            if list.iter().all(|&(k, _)| k != j) {
                list.push((j, (-(d / 0.06).powi(2)).exp().max(1e-4)));
            }
        }
        b.push(&list)?;
        out_p.push(positions[v]);
        out_n.push(normals[v]);
    }
    SkinnedMesh::new(skeleton, out_p, Some(out_n), b.finish())
}
