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
    let joints = joints.max(2);
    let descs = (0..joints)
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
    let skeleton = Skeleton::new(descs)?;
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
    let indices = (0..(vertices / 3 * 3) as u32).collect();
    let joint_nodes = (0..skel.len()).collect();
    Ok(crate::rig::Rig {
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
        clips: vec![Clip::new("bend", channels)],
        joint_nodes,
        materials: Default::default(),
        warnings: Vec::new(),
        mesh,
    })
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
    Ok(crate::rig::Rig {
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
        mesh,
    })
}
