//! skinwire's raycasts against three.js r187's `Raycaster` on its
//! CPU-skinned `SkinnedMesh` (issue 28), kept as golden files made by
//! `tools/peer/make-raycast-golden.mjs`: the same rays at the same clip
//! times of three fixture rigs, each answer within 1e-5 of the bounding-box
//! diagonal in distance and point, on the same triangle.

use crate::common;

use common::bbox_diagonal;
use serde::Deserialize;
use skinwire::pipeline::hits::{HitSurface, raycast};
use skinwire::pipeline::{self, PoseSource, Settings, Workspace};
use skinwire::rig::Rig;
use skinwire::skin::bones_blending::BonesBlendingBinding;
use skinwire::skin::clip::Wrap;
use skinwire::skin::hits::{HitMode, Ray};
use skinwire::skin::{BonesBlendingConfig, Cancel, MethodKind};

#[derive(Deserialize)]
struct Golden {
    fixture: String,
    three: String,
    samples: Vec<Sample>,
}

#[derive(Deserialize)]
struct Sample {
    clip: usize,
    time: f32,
    rays: Vec<GoldenRay>,
}

#[derive(Deserialize)]
struct GoldenRay {
    origin: [f32; 3],
    direction: [f32; 3],
    hit: Option<GoldenHit>,
}

#[derive(Deserialize)]
struct GoldenHit {
    distance: f64,
    point: [f64; 3],
    mesh: usize,
    primitive: usize,
    face: usize,
}

/// The rig posed at `clip`, `time` (clamped, as three's seek is) by LBS,
/// three's method.
fn posed(rig: &Rig, clip: usize, time: f32) -> Workspace {
    let binding = BonesBlendingBinding::build(&rig.mesh, &BonesBlendingConfig::default()).unwrap();
    let mut ws = Workspace::new(rig.mesh.skeleton(), rig.mesh.vertex_count());
    let source = PoseSource::ClipIndex {
        index: clip,
        time,
        wrap: Wrap::Clamp,
    };
    let settings = Settings::new(MethodKind::Lbs, rig.mesh.normals().is_some());
    pipeline::deform(rig, &binding, source, settings, &mut ws).unwrap();
    ws
}

#[test]
fn raycasts_match_three_js_on_skinned_fixtures_at_clip_times() {
    for model in ["CesiumMan", "RiggedFigure", "RiggedSimple"] {
        let text = common::service::fixture(&format!("golden/raycast/{model}.json"));
        let g: Golden = serde_json::from_slice(&text).unwrap();
        assert_eq!(g.fixture, format!("{model}.gltf"));
        let rig = common::load_fixture(&g.fixture);
        let surface = HitSurface::of(&rig).unwrap();
        let (mut worst, mut hits, mut rays_cast) = (0.0f64, 0, 0);
        for s in &g.samples {
            let ws = posed(&rig, s.clip, s.time);
            let diag = f64::from(bbox_diagonal(ws.frame.positions()));
            let rays: Vec<Ray> = s
                .rays
                .iter()
                .map(|r| Ray::new(r.origin, r.direction, None).unwrap())
                .collect();
            let answers = raycast(
                &rig,
                &surface,
                &ws.frame,
                &rays,
                HitMode::Closest,
                &Cancel::default(),
            )
            .unwrap();
            for (i, (want, got)) in s.rays.iter().zip(&answers).enumerate() {
                let at = format!("{model} clip {} at {} s, ray {i}", s.clip, s.time);
                rays_cast += 1;
                let (w, h) = match (&want.hit, got.hits.first()) {
                    (None, None) => continue,
                    (Some(w), Some(h)) => (w, h),
                    (w, h) => panic!("{at}: three {:?}, skinwire {:?}", w.is_some(), h),
                };
                hits += 1;
                let dd = (h.distance - w.distance).abs() / diag;
                let dp = (0..3)
                    .map(|k| (h.point[k] - w.point[k]).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    / diag;
                assert!(
                    dd <= 1e-5 && dp <= 1e-5,
                    "{at}: distance {dd:e}, point {dp:e} of the diagonal"
                );
                worst = worst.max(dd).max(dp);
                let t = h.triangle;
                assert_eq!(
                    (t.mesh, t.primitive, t.index),
                    (w.mesh, w.primitive, w.face),
                    "{at}"
                );
            }
        }
        // Most rays aim at the surface: the comparison is of hits.
        assert!(
            hits * 4 >= rays_cast * 3,
            "{model}: {hits} of {rays_cast} hit"
        );
        println!(
            "{model}: {hits} hits of {rays_cast} rays, worst {worst:.2e} of the diagonal against three.js r{}",
            g.three
        );
    }
}
