//! Helpers shared by the integration tests.
#![allow(dead_code, unused_imports, clippy::type_complexity)]

/// Positions and, when asked for, normals.
pub type Output = (Vec<[f32; 3]>, Option<Vec<[f32; 3]>>);

/// Positions and normals.
pub type Output2 = (Vec<[f32; 3]>, Vec<[f32; 3]>);

use glam::Vec3;
use skinwire::skin::{
    Backend, DeformOptions, Frame, JointCache, Method, Pose, SkinError, SkinnedMesh, Threads,
    deform_with, reference,
};

/// Every kernel set this CPU runs.
pub fn backends() -> Vec<Backend> {
    let (run, skip): (Vec<Backend>, Vec<Backend>) =
        Backend::ALL.into_iter().partition(|b| b.is_supported());
    for b in &skip {
        // Said on every call, so a CI log shows what a green run did not test.
        eprintln!("NOT TESTED HERE: the {b:?} kernels (this CPU does not run them)");
    }
    assert!(!run.is_empty(), "no backend runs on this CPU");
    run
}

/// Runs the fast path once and returns (positions, normals).
pub fn fast(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    normals: bool,
    backend: Backend,
    threads: Threads,
) -> Result<Output, SkinError> {
    let mut cache = JointCache::new(mesh.skeleton());
    let mut frame = Frame::new(mesh.vertex_count(), normals);
    deform_with(
        mesh,
        pose,
        method,
        &mut cache,
        &mut frame,
        DeformOptions {
            threads,
            backend,
            path: None,
        },
    )?;
    Ok((
        frame.positions().to_vec(),
        frame.normals().map(|n| n.to_vec()),
    ))
}

/// Fast results of every backend plus the reference, labelled.
pub fn all_impls(
    mesh: &SkinnedMesh,
    pose: &Pose,
    method: Method<'_>,
    normals: bool,
) -> Vec<(String, Vec<[f32; 3]>, Option<Vec<[f32; 3]>>)> {
    let mut out = Vec::new();
    for b in backends() {
        let (p, n) = fast(mesh, pose, method, normals, b, Threads::Auto).expect("fast deform");
        out.push((format!("{}/{}", method.kind().as_str(), b.as_str()), p, n));
    }
    let r = reference::deform(mesh, pose, method, normals).expect("reference deform");
    out.push((
        format!("{}/reference", method.kind().as_str()),
        r.positions,
        r.normals,
    ));
    out
}

/// Largest distance between corresponding points.
pub fn max_dist(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| Vec3::from_array(*p).distance(Vec3::from_array(*q)))
        .fold(0.0, f32::max)
}

pub use skinwire::skin::reference::bbox_diagonal;
pub mod hostile;
pub mod process;
pub mod service;
pub mod tenants;
pub mod ws;

/// Per-axis bounds of `points`, `(min, max)`.
pub fn bbox(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

/// The `q16` range of an `SKW1` frame: `(origin, step)`, read from bytes
/// 16–39 as the layout defines them.
pub fn q16_range(bytes: &[u8]) -> ([f32; 3], [f32; 3]) {
    let f = |at: usize| f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    (
        std::array::from_fn(|a| f(16 + a * 4)),
        std::array::from_fn(|a| f(28 + a * 4)),
    )
}

/// A pose that sets `raw(j)` on every joint `j` of `mesh`'s skeleton.
pub fn pose_each(
    mesh: &SkinnedMesh,
    raw: impl Fn(usize) -> skinwire::skin::pose::RawJointPose,
) -> Pose {
    let skel = mesh.skeleton();
    let mut pose = Pose::for_skeleton(skel);
    for j in 0..skel.len() {
        pose.set_raw(skel, &j.to_string(), &raw(j)).unwrap();
    }
    pose
}

/// Installs the pinned peers (three.js, the Khronos glTF-Validator,
/// playwright-core for the viewer's browser test) on
/// first use, so that `cargo test` alone works on a fresh machine (it needs
/// Node.js, npm and the npm registry).
pub fn ensure_peer_tools() {
    let peer = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/peer");
    if ["gltf-validator", "three", "playwright-core"]
        .iter()
        .all(|m| peer.join("node_modules").join(m).exists())
    {
        return;
    }
    let status = std::process::Command::new("npm")
        .args(["ci", "--no-audit", "--no-fund", "--prefix"])
        .arg(&peer)
        .status()
        .expect("npm must be installed to fetch the peer tools");
    assert!(status.success(), "npm ci --prefix tools/peer failed");
}

/// Runs `node --test SCRIPT` (a path under the crate) with `FRAMES_VAR`
/// naming `frames` and `MESHOPT_DECODER` naming three.js's meshopt
/// decoder; fails with node's output unless every test passes, and
/// returns its report.
pub fn node_test(script: &str, frames_var: &str, frames: &std::path::Path) -> String {
    ensure_peer_tools();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new("node")
        .arg("--test")
        .arg(root.join(script))
        .env(frames_var, frames)
        .env(
            "MESHOPT_DECODER",
            root.join("tools/peer/node_modules/three/examples/jsm/libs/meshopt_decoder.module.js"),
        )
        .output()
        .expect("node must be installed");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    println!("{text}");
    assert!(
        out.status.success(),
        "node --test {script} failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

/// Runs `node tools/peer/SCRIPT ARGS…` and returns its standard output.
pub fn run_peer(script: &str, args: &[&std::ffi::OsStr]) -> String {
    ensure_peer_tools();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tools/peer")
        .join(script);
    let out = std::process::Command::new("node")
        .arg(&path)
        .args(args)
        .output()
        .expect("node must be installed to run the peer tools");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

/// The joint that dominates the most vertices of `rig`, so that it has
/// connected triangles under the dominant-joint rule.
pub fn busiest_joint(rig: &skinwire::rig::Rig) -> skinwire::skin::JointIndex {
    let mut count = vec![0usize; rig.mesh.skeleton().len()];
    for v in 0..rig.mesh.vertex_count() {
        count[rig.mesh.influences().dominant(v)] += 1;
    }
    let j = (0..count.len()).max_by_key(|&j| count[j]).unwrap();
    rig.mesh.skeleton().index(j).unwrap()
}

/// A fixture imported with the default limits.
pub fn load_fixture(name: &str) -> skinwire::rig::Rig {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    skinwire::rig::import(
        &std::fs::read(path).unwrap(),
        &skinwire::rig::ImportLimits::default(),
    )
    .unwrap()
}

/// A one-second clip named `name` that turns `joint` from its rest
/// rotation to `to` (linear keys at 0 s and 1 s).
pub fn rotation_clip(
    name: &str,
    joint: skinwire::skin::JointIndex,
    to: glam::Quat,
) -> skinwire::skin::clip::Clip {
    use skinwire::skin::clip::{Channel, Clip, Interpolation, Property};
    let mut values = glam::Quat::IDENTITY.to_array().to_vec();
    values.extend_from_slice(&to.to_array());
    let ch = Channel::new(
        joint,
        Property::Rotation,
        Interpolation::Linear,
        vec![0.0, 1.0],
        values,
    )
    .unwrap();
    Clip::new(name, vec![ch])
}
