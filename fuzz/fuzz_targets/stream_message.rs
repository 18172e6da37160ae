//! The stream message parser on arbitrary text: it never panics, and
//! every message it accepts has its numbers in the documented ranges; a
//! pose it accepts resolves against a real skeleton or is refused with
//! an error, never a panic, and so do clip layers, blended into a pose.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use skinwire::pipeline::{LayerPlan, PoseSource, fill_pose};
use skinwire::rig::Rig;
use skinwire::rig::import::{ImportLimits, import};
use skinwire::skin::clip::Wrap;
use skinwire::wire::layer::LayerJson;
use skinwire::wire::pose::PoseJson;
use skinwire::wire::stream::{
    DirectPose, MAX_DELAY_MS, MAX_FADE_MS, MAX_KEYFRAME_TIME, MAX_SPEED, MIN_FPS, MessageLimits,
    Playing, StreamMessage,
};

const LIMITS: MessageLimits = MessageLimits { max_fps: 240.0 };

fn rig() -> &'static Rig {
    static RIG: OnceLock<Rig> = OnceLock::new();
    RIG.get_or_init(|| {
        import(
            include_bytes!("../../tests/fixtures/RiggedSimple.glb"),
            &ImportLimits::default(),
        )
        .expect("the fixture imports")
    })
}

/// Layers the parser accepted resolve against the rig and blend, or are
/// refused with an error.
fn layers(layers: &[LayerJson], pose: Option<&PoseJson>, advance: f32) {
    assert!((1..=skinwire::skin::layer::MAX_LAYERS).contains(&layers.len()));
    let Ok(plan) = LayerPlan::resolve(rig(), layers) else {
        return;
    };
    let mut out = skinwire::skin::Pose::for_skeleton(rig().mesh.skeleton());
    let source = PoseSource::Layers {
        plan: &plan,
        advance,
        wrap: Wrap::Loop,
        pose,
    };
    let _ = fill_pose(rig(), source, &mut out);
}

fn fps_ok(fps: f32) -> bool {
    (MIN_FPS..=LIMITS.max_fps).contains(&fps)
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(msg) = StreamMessage::parse(text, &LIMITS) else {
        return;
    };
    let skeleton = rig().mesh.skeleton();
    match msg {
        StreamMessage::Keyframe { time, pose } => {
            assert!(time.is_finite() && time.abs() <= MAX_KEYFRAME_TIME);
            let _ = pose.to_pose(skeleton);
        }
        StreamMessage::Configure { fps, delay, .. } => {
            assert!(fps_ok(fps));
            assert!(delay.as_secs_f64() * 1000.0 <= MAX_DELAY_MS + 1e-6);
        }
        StreamMessage::Play {
            fps,
            speed,
            what,
            fade,
            ..
        } => {
            assert!(fps_ok(fps));
            assert!(speed.is_finite() && speed.abs() <= MAX_SPEED);
            assert!(fade.as_secs_f64() * 1000.0 <= MAX_FADE_MS + 1e-6);
            match what {
                Playing::Clip(clip) => {
                    let _ = rig().select_clip(skinwire::pipeline::clip_sel(&clip));
                }
                // A day of playback at the fastest speed.
                Playing::Layers(l) => layers(&l, None, speed * 86_400.0),
            }
        }
        StreamMessage::Direct { what, .. } => match what {
            DirectPose::Pose(p) => {
                let _ = p.to_pose(skeleton);
            }
            DirectPose::Clip { key, .. } => {
                let _ = rig().select_clip(skinwire::pipeline::clip_sel(&key));
            }
            DirectPose::Layers { layers: l, pose } => layers(&l, pose.as_ref(), 0.0),
        },
        StreamMessage::Stop => {}
        StreamMessage::Raycast { rays, mode, .. } => {
            assert!(rays.len() <= skinwire::wire::hits::MAX_QUERIES);
            if let skinwire::skin::hits::HitMode::All(m) = mode {
                assert!(m.saturating_mul(rays.len()) <= skinwire::wire::hits::MOST_REPORTED_HITS);
            }
            for r in &rays {
                let d = r.direction();
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                assert!(r.origin().iter().all(|c| c.is_finite()) && (len - 1.0).abs() < 1e-9);
            }
        }
    }
});
