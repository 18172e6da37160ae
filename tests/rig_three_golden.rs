//! skinwire's LBS against three.js's CPU skinning (`SkinnedMesh.applyBoneTransform`),
//! kept as golden files made by `tools/peer/make-golden.mjs` (issue 3).

use crate::common;

use common::{bbox_diagonal, max_dist};
use serde::Deserialize;
use skinwire::rig::{ImportLimits, import};
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Frame, JointCache, Method, Pose, deform};

#[derive(Deserialize)]
struct Golden {
    fixture: String,
    three: String,
    samples: Vec<Sample>,
}

#[derive(Deserialize)]
struct Sample {
    clip: i64,
    time: Option<f32>,
    positions: Vec<f32>,
}

const FIXTURES: [(&str, &str); 5] = [
    ("SimpleSkin.gltf", "SimpleSkin.json"),
    ("RiggedSimple.gltf", "RiggedSimple.json"),
    ("RiggedSimple.glb", "RiggedSimple.glb.json"),
    ("RiggedFigure.gltf", "RiggedFigure.json"),
    ("CesiumMan.gltf", "CesiumMan.json"),
];

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// Every fixture, every clip, every time: max error at most 1e-5 of the
/// bounding-box diagonal.
#[test]
fn lbs_matches_three_js_on_every_fixture_clip_and_time() {
    for (model, golden) in FIXTURES {
        let g: Golden = serde_json::from_slice(&fixture(&format!("golden/{golden}"))).unwrap();
        assert_eq!(g.fixture, model);
        let rig = import(&fixture(model), &ImportLimits::default()).unwrap();
        let skel = rig.mesh.skeleton();
        let mut cache = JointCache::new(skel);
        let mut pose = Pose::for_skeleton(skel);
        let mut frame = Frame::new(rig.mesh.vertex_count(), false);
        let mut worst = 0.0f32;
        let mut clips_seen = std::collections::BTreeSet::new();
        for s in &g.samples {
            let want: Vec<[f32; 3]> = s.positions.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            assert_eq!(want.len(), rig.mesh.vertex_count(), "{model}: vertex count");
            if s.clip < 0 {
                pose.reset();
            } else {
                rig.clips[s.clip as usize].sample_into(s.time.unwrap(), Wrap::Clamp, &mut pose);
                clips_seen.insert(s.clip);
            }
            deform(&rig.mesh, &pose, Method::Lbs, &mut cache, &mut frame).unwrap();
            let err = max_dist(frame.positions(), &want) / bbox_diagonal(&want);
            assert!(
                err <= 1e-5,
                "{model}: clip {} at t = {:?}: max error {err:e} of the bbox diagonal",
                s.clip,
                s.time
            );
            worst = worst.max(err);
        }
        assert_eq!(
            clips_seen.len(),
            rig.clips.len(),
            "{model}: every clip is covered"
        );
        println!(
            "{model}: max LBS error vs three.js r{} = {worst:.2e} of the bbox diagonal over {} samples",
            g.three,
            g.samples.len()
        );
    }
}
