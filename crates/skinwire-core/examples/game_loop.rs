//! skinwire-core in a game loop: build a skinned arm once, then bend its
//! elbow every frame and deform it with LBS, bones blending and DQS into
//! buffers that are reused frame after frame (no allocation per frame).
//!
//! `cargo run -p skinwire-core --example game_loop`

use glam::{Quat, Vec3};
use skinwire_core::bindings::InfluencesBuilder;
use skinwire_core::bones_blending::{BindingMode, BonesBlendingConfig, JointConfig, TCurve};
use skinwire_core::skeleton::JointDesc;
use skinwire_core::{
    BonesBlendingBinding, Frame, JointCache, Method, Pose, Skeleton, SkinError, SkinnedMesh,
    Transform, UnitQuat, deform,
};

/// An arm along +X: shoulder at 0, elbow at 1, wrist at 2; rings of eight
/// vertices whose weights blend from the upper arm to the forearm around
/// the elbow.
fn arm() -> Result<SkinnedMesh, SkinError> {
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
        joint("elbow", Some(0), 1.0),
        joint("wrist", Some(1), 1.0),
    ])?;
    let (rings, segments, radius) = (21, 8, 0.15);
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut weights = InfluencesBuilder::new(skeleton.len());
    for ring in 0..rings {
        let x = 2.0 * ring as f32 / (rings - 1) as f32;
        let forearm = ((x - 0.8) / 0.4).clamp(0.0, 1.0);
        for s in 0..segments {
            let (sin, cos) = (std::f32::consts::TAU * s as f32 / segments as f32).sin_cos();
            positions.push([x, radius * cos, radius * sin]);
            normals.push([0.0, cos, sin]);
            weights.push(&[(0, 1.0 - forearm), (1, forearm)])?;
        }
    }
    SkinnedMesh::new(skeleton, positions, Some(normals), weights.finish())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Once, at load time: the mesh, the bones-blending binding of the
    // elbow (paper §3), and one cache and frame per method.
    let mesh = arm()?;
    let elbow = mesh.skeleton().find("elbow")?;
    let config = BonesBlendingConfig {
        mode: BindingMode::Geometric,
        joints: vec![JointConfig {
            joint: elbow,
            t_min: None,
            t_max: None,
            child: None,
            curve: TCurve::Linear,
        }],
    };
    let binding = BonesBlendingBinding::build(&mesh, &config)?;
    let methods = [
        ("lbs", Method::Lbs),
        ("bones blending", Method::BonesBlending(&binding)),
        ("dqs", Method::Dqs),
    ];
    let mut pose = Pose::for_skeleton(mesh.skeleton());
    let mut caches: Vec<JointCache> = methods
        .iter()
        .map(|_| JointCache::new(mesh.skeleton()))
        .collect();
    let mut frames: Vec<Frame> = methods
        .iter()
        .map(|_| Frame::new(mesh.vertex_count(), true))
        .collect();

    // Every frame: a new elbow angle, then each method into its buffers.
    for tick in 0..=4 {
        let angle = std::f32::consts::FRAC_PI_2 * tick as f32 / 4.0;
        let q = Quat::from_rotation_z(angle);
        pose.joint_mut(elbow).rotation = Some(UnitQuat::new(q.to_array())?);
        for ((name, method), (cache, frame)) in
            methods.iter().zip(caches.iter_mut().zip(frames.iter_mut()))
        {
            deform(&mesh, &pose, *method, cache, frame)?;
            // The ring at the elbow (ring 10) is where the methods differ:
            // LBS collapses it as the elbow bends, bones blending and DQS
            // keep its radius.
            let ring: Vec<Vec3> = frame.positions()[80..88]
                .iter()
                .map(|p| Vec3::from_array(*p))
                .collect();
            let centre = ring.iter().copied().sum::<Vec3>() / ring.len() as f32;
            let radius = ring.iter().map(|p| p.distance(centre)).sum::<f32>() / ring.len() as f32;
            let tip = Vec3::from_array(frame.positions()[mesh.vertex_count() - 1]);
            println!(
                "{:>5.1}°  {name:<15} elbow ring radius {radius:.4}  tip {:+.3} {:+.3} {:+.3}",
                angle.to_degrees(),
                tip.x,
                tip.y,
                tip.z
            );
        }
    }
    Ok(())
}
