//! Clip layers through the REST API and the CLI. Each layered frame is
//! checked against a frame of an explicit pose whose every joint (and
//! morph weight) is computed here, by the slerp or the weighted mean
//! written out, from the clip sampled at the layer's time: two layers of
//! CesiumMan's walk at two times, a mask over a subtree, an additive layer
//! of no motion, a pose over layers, and MorphArm's morph weights at half
//! weight. Bad layers get their problem.

use crate::common;

use common::service::{TempDir, call, post_json, state_in, upload};
use glam::Quat;
use serde_json::{Value, json};
use skinwire::rig::Rig;
use skinwire::service::{ServiceConfig, app};
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Pose, Skeleton, Transform};
use skinwire::wire::frame;

/// Each joint's local transform in `rig`'s first clip at `t`.
fn locals(rig: &Rig, t: f32) -> (Vec<Transform>, Vec<f32>) {
    let skel = rig.mesh.skeleton();
    let mut p = Pose::for_skeleton(skel);
    p.set_morph_weights(&rig.morph.defaults);
    rig.clips[0].sample_into(t, Wrap::Clamp, &mut p);
    let l = skel
        .joints()
        .map(|j| p.joint(j).apply(skel.rest(j)))
        .collect();
    (l, p.morph_weights().to_vec())
}

fn mix(a: &Transform, b: &Transform, u: f32) -> Transform {
    Transform {
        translation: a.translation.lerp(b.translation, u),
        rotation: a.rotation.slerp(b.rotation, u),
        scale: a.scale.lerp(b.scale, u),
    }
}

/// A pose JSON giving each listed joint its whole local transform.
fn pose_json(skel: &Skeleton, joints: &[(usize, Transform)]) -> Value {
    let mut map = serde_json::Map::new();
    for (j, t) in joints {
        let name = skel.name(skel.index(*j).unwrap()).to_owned();
        map.insert(
            name,
            json!({"rotation": t.rotation.to_array(), "translation": t.translation.to_array(), "scale": t.scale.to_array()}),
        );
    }
    json!({"joints": map})
}

struct Api {
    _dir: TempDir,
    app: axum::Router,
    id: String,
    rig: Rig,
}

async fn api(fixture: &str) -> Api {
    let dir = TempDir::new("layers");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let id = upload(&app, fixture).await;
    Api {
        _dir: dir,
        app,
        id,
        rig: common::load_fixture(fixture),
    }
}

impl Api {
    async fn deform(&self, body: Value) -> common::service::Reply {
        call(
            &self.app,
            post_json(&format!("/v1/rigs/{}/deform", self.id), body),
        )
        .await
    }

    async fn positions(&self, body: Value) -> Vec<[f32; 3]> {
        let r = self.deform(body).await;
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        frame::decode(&r.body).unwrap().positions
    }

    /// The farthest two frames' vertices are apart, over the rig's size.
    async fn apart(&self, a: Value, b: Value) -> f32 {
        let (pa, pb) = (self.positions(a).await, self.positions(b).await);
        let (lo, hi) = common::bbox(&pb);
        let diag = glam::Vec3::from(hi).distance(glam::Vec3::from(lo));
        common::max_dist(&pa, &pb) / diag
    }
}

#[tokio::test]
async fn two_layers_of_a_walk_are_the_slerp_of_its_two_times() {
    let a = api("CesiumMan.gltf").await;
    let (t1, t2) = (0.4, 1.3);
    let (l1, _) = locals(&a.rig, t1);
    let (l2, _) = locals(&a.rig, t2);
    // Weights 0.25 and 0.75: the second is 0.75 of the way.
    let want: Vec<_> = l1
        .iter()
        .zip(&l2)
        .map(|(x, y)| mix(x, y, 0.75))
        .enumerate()
        .collect();
    let layers = json!({"layers": [
        {"clip": 0, "time": t1, "weight": 0.25},
        {"clip": 0, "time": t2, "weight": 0.75}
    ]});
    let explicit = json!({"pose": pose_json(a.rig.mesh.skeleton(), &want)});
    let err = a.apart(layers.clone(), explicit).await;
    assert!(err < 1e-5, "{err:e} of the diagonal");
    // And it is not the clip at either time.
    let single = json!({"clip": {"index": 0, "time": t2}});
    assert!(a.apart(layers, single).await > 1e-3);
}

#[tokio::test]
async fn a_mask_moves_only_its_subtree_and_an_additive_layer_of_no_motion_nothing() {
    let a = api("CesiumMan.gltf").await;
    let skel = a.rig.mesh.skeleton();
    // A joint half way down the hierarchy, and its descendants found by
    // walking each joint's parents.
    let root = skel.joints().find(|j| skel.depth(*j) == 3).unwrap();
    let under = |j| {
        let mut k = Some(j);
        while let Some(x) = k {
            if x == root {
                return true;
            }
            k = skel.parent(x);
        }
        false
    };
    let t = 0.9;
    let (l, _) = locals(&a.rig, t);
    let want: Vec<_> = skel
        .joints()
        .filter(|j| under(*j))
        .map(|j| (j.get(), l[j.get()]))
        .collect();
    assert!(want.len() > 1 && want.len() < skel.len(), "{}", want.len());
    let masked = json!({"layers": [{"clip": 0, "time": t, "mask": [skel.name(root)]}]});
    let explicit = json!({"pose": pose_json(skel, &want)});
    assert!(a.apart(masked, explicit.clone()).await < 1e-5);
    // An additive layer whose time is its reference's: no difference.
    let still = json!({"layers": [
        {"clip": 0, "time": t, "mask": [skel.name(root)]},
        {"clip": 0, "time": 0.5, "additive": true, "reference": {"time": 0.5}}
    ]});
    assert!(a.apart(still, explicit).await < 1e-5);
}

#[tokio::test]
async fn a_pose_given_with_layers_is_applied_over_them() {
    let a = api("CesiumMan.gltf").await;
    let skel = a.rig.mesh.skeleton();
    let t = 0.7;
    let (l, _) = locals(&a.rig, t);
    let j = common::busiest_joint(&a.rig);
    let q = Quat::from_rotation_z(0.8);
    let mut want: Vec<_> = l.iter().copied().enumerate().collect();
    want[j.get()].1.rotation = q;
    let over = json!({"joints": {skel.name(j): {"rotation": q.to_array()}}});
    let layered = json!({"layers": [{"clip": 0, "time": t}], "pose": over});
    let explicit = json!({"pose": pose_json(skel, &want)});
    assert!(a.apart(layered, explicit).await < 1e-5);
}

#[tokio::test]
async fn morph_weights_blend_through_a_layer_at_half_weight() {
    let a = api("MorphArm.gltf").await;
    let skel = a.rig.mesh.skeleton();
    let t = 0.6;
    let (l, sampled) = locals(&a.rig, t);
    let defaults = &a.rig.morph.defaults;
    assert_eq!(defaults.len(), 3, "arm's two targets and visor's one");
    // Half way from rest and from the defaults.
    let want: Vec<_> = skel
        .joints()
        .map(|j| (j.get(), mix(skel.rest(j), &l[j.get()], 0.5)))
        .collect();
    let w: Vec<f32> = defaults
        .iter()
        .zip(&sampled)
        .map(|(d, s)| 0.5 * d + 0.5 * s)
        .collect();
    assert!(
        w.iter().zip(defaults).any(|(w, d)| (w - d).abs() > 0.05),
        "the clip moves a weight at {t}: {w:?}"
    );
    let mut explicit = pose_json(skel, &want);
    explicit["morph"] = json!({"arm": [w[0], w[1]], "visor": [w[2]]});
    let layered = json!({"layers": [{"clip": "wave", "time": t, "weight": 0.5}]});
    let err = a.apart(layered, json!({"pose": explicit})).await;
    assert!(err < 1e-5, "{err:e}");
}

#[tokio::test]
async fn bad_layers_are_problems_that_name_the_layer() {
    let a = api("RiggedSimple.glb").await;
    let many: Vec<Value> = (0..17).map(|_| json!({"clip": 0})).collect();
    for (body, status, slug, says) in [
        (
            json!({"layers": [{"clip": 0}, {"clip": 0, "weight": 1.5}]}),
            422,
            "invalid-layer",
            "layer 1: weight 1.5",
        ),
        (
            json!({"layers": [{"clip": 0, "mask": ["no_such_joint"]}]}),
            422,
            "invalid-layer",
            "no_such_joint",
        ),
        (
            json!({"layers": [{"clip": "nope"}]}),
            422,
            "unknown-clip",
            "layer 0",
        ),
        (
            json!({"layers": [{"clip": 0, "time": 1e39}]}),
            422,
            "invalid-layer",
            "time inf is not a finite",
        ),
        (
            json!({"layers": [{"clip": 0, "reference": {"time": 0.0}}]}),
            400,
            "bad-request",
            "additive",
        ),
        (
            json!({"layers": [], "pose": {}}),
            400,
            "bad-request",
            "empty",
        ),
        (json!({"layers": many}), 400, "bad-request", "limit of 16"),
        (
            json!({"layers": [{"clip": 0}], "clip": {"index": 0, "time": 0.0}}),
            400,
            "bad-request",
            "not both",
        ),
        (
            json!({"layers": [{"clip": 0, "blend": "add"}]}),
            400,
            "bad-request",
            "unknown field",
        ),
    ] {
        let r = a.deform(body.clone()).await;
        let p = r.assert_problem(status, slug);
        let detail = p["detail"].as_str().unwrap();
        assert!(detail.contains(says), "{body}: {detail}");
    }
}
