//! The messages a poster sends on `/v1/rigs/{id}/stream`, parsed at the
//! edge into a [`StreamMessage`] whose every number is in range, so the
//! session that runs it cannot be handed a time `Duration` arithmetic
//! overflows on or a rate that never ticks.

use std::time::Duration;

use serde::Deserialize;

use super::WireError;
use super::hits::{HitsWanted, RayJson, mode_of, rays_of};
use super::layer::{LayerJson, check_layers};
use super::pose::PoseJson;
use super::select::{ClipKey, ClipRef, MethodName};
use crate::skin::MethodKind;
use crate::skin::clip::Wrap;
use crate::skin::hits::{HitMode, Ray};

/// Keyframe times are within ±this many seconds (a day): far beyond any
/// stream's length, and small enough that no `Duration` or `Instant`
/// arithmetic on them can overflow.
pub const MAX_KEYFRAME_TIME: f64 = 86_400.0;
/// The slowest output rate a stream may ask for (one frame per 10 s).
pub const MIN_FPS: f32 = 0.1;
/// The largest jitter-buffer delay, in milliseconds.
pub const MAX_DELAY_MS: f64 = 60_000.0;
/// The largest playback speed, either way.
pub const MAX_SPEED: f32 = 1000.0;
/// The longest crossfade between two playbacks, in milliseconds.
pub const MAX_FADE_MS: f64 = 60_000.0;

/// What the parser needs to know of the server's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageLimits {
    /// The fastest output rate the server allows.
    pub max_fps: f32,
}

/// One poster message, validated.
#[derive(Debug, Clone)]
pub enum StreamMessage {
    /// One frame now, echoing `seq`.
    Direct {
        /// Echoed on the frame.
        seq: u32,
        /// The skinning method.
        method: MethodKind,
        /// Whether the frame carries normals.
        normals: bool,
        /// The pose to deform.
        what: DirectPose,
    },
    /// A timestamped pose for the jitter buffer.
    Keyframe {
        /// Stream time, seconds, within ±[`MAX_KEYFRAME_TIME`].
        time: f64,
        /// The pose (resolved against the rig by the session).
        pose: PoseJson,
    },
    /// Start interpolated keyframe output.
    Configure {
        /// Output rate, [`MIN_FPS`] to the server's maximum.
        fps: f32,
        /// The jitter buffer's delay.
        delay: Duration,
        /// The skinning method.
        method: MethodKind,
        /// Whether frames carry normals.
        normals: bool,
        /// Whether each frame is preceded by its playback time.
        timestamps: bool,
    },
    /// Play a stored clip, or clip layers.
    Play {
        /// Which clip, or which layers.
        what: Playing,
        /// The crossfade from the playback before (zero: a cut).
        fade: Duration,
        /// Playback speed, within ±[`MAX_SPEED`].
        speed: f32,
        /// Loop or clamp at the end.
        wrap: Wrap,
        /// Output rate, [`MIN_FPS`] to the server's maximum.
        fps: f32,
        /// The skinning method.
        method: MethodKind,
        /// Whether frames carry normals.
        normals: bool,
    },
    /// Stop playback and keyframe output.
    Stop,
    /// Rays cast at the stream's latest frame, answered as a text message.
    Raycast {
        /// Echoed on the answer, so a client can match answers to asks.
        id: Option<u32>,
        /// The rays, at most [`super::hits::MAX_QUERIES`], each checked.
        rays: Vec<Ray>,
        /// Which hits each ray reports.
        mode: HitMode,
    },
}

/// What a playback plays.
#[derive(Debug, Clone)]
pub enum Playing {
    /// One clip from its first key.
    Clip(ClipKey),
    /// Clip layers, each from its own time.
    Layers(Vec<LayerJson>),
}

/// The pose of a direct message.
#[derive(Debug, Clone)]
pub enum DirectPose {
    /// Joint rotations given in the message.
    Pose(PoseJson),
    /// Clip layers, with a pose over them.
    Layers {
        /// The layers (shape-checked).
        layers: Vec<LayerJson>,
        /// Joints and morph weights written over the blend.
        pose: Option<PoseJson>,
    },
    /// A stored clip at a time.
    Clip {
        /// Which clip.
        key: ClipKey,
        /// Seconds (range-checked against the clip when sampled).
        time: f32,
        /// Loop or clamp.
        wrap: Wrap,
    },
}

/// The JSON of a message, before validation.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMessage {
    seq: Option<u32>,
    method: Option<MethodName>,
    normals: Option<bool>,
    pose: Option<PoseJson>,
    clip: Option<ClipRef>,
    layers: Option<Vec<LayerJson>>,
    keyframe: Option<RawKeyframe>,
    configure: Option<RawConfigure>,
    play: Option<RawPlay>,
    stop: Option<serde_json::Value>,
    raycast: Option<RawRaycast>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRaycast {
    id: Option<u32>,
    rays: Vec<RayJson>,
    #[serde(default)]
    hits: HitsWanted,
    max_hits: Option<usize>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawKeyframe {
    time: f64,
    pose: PoseJson,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfigure {
    fps: Option<f32>,
    delay_ms: Option<f64>,
    method: Option<MethodName>,
    normals: Option<bool>,
    timestamps: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlay {
    clip: Option<ClipKey>,
    layers: Option<Vec<LayerJson>>,
    fade_ms: Option<f64>,
    speed: Option<f32>,
    #[serde(rename = "loop")]
    looping: Option<bool>,
    fps: Option<f32>,
    method: Option<MethodName>,
    normals: Option<bool>,
}

fn shape(msg: impl Into<String>) -> WireError {
    WireError::Shape(msg.into())
}

impl StreamMessage {
    /// Parses and range-checks one text message.
    pub fn parse(text: &str, limits: &MessageLimits) -> Result<Self, WireError> {
        let msg: RawMessage = serde_json::from_str(text)?;
        let kinds = [
            msg.pose.is_some() || msg.clip.is_some() || msg.layers.is_some(),
            msg.keyframe.is_some(),
            msg.configure.is_some(),
            msg.play.is_some(),
            msg.stop.is_some(),
            msg.raycast.is_some(),
        ];
        if kinds.iter().filter(|k| **k).count() != 1 {
            return Err(shape(
                "a message is exactly one of: a direct pose, clip or layers (with seq), keyframe, configure, play, stop, raycast",
            ));
        }
        if let Some(r) = msg.raycast {
            if msg.seq.is_some() || msg.method.is_some() || msg.normals.is_some() {
                return Err(shape(
                    "a raycast is cast at the latest frame, with its method: it takes no \"seq\", \"method\" or \"normals\"",
                ));
            }
            return Ok(Self::Raycast {
                id: r.id,
                mode: mode_of(r.hits, r.max_hits, r.rays.len())?,
                rays: rays_of(&r.rays)?,
            });
        }
        let method = |m: Option<MethodName>| m.unwrap_or_default().kind();
        if let Some(k) = msg.keyframe {
            if !(k.time.is_finite() && k.time.abs() <= MAX_KEYFRAME_TIME) {
                return Err(shape(format!(
                    "keyframe time must be a finite number of seconds within ±{MAX_KEYFRAME_TIME}, not {}",
                    k.time
                )));
            }
            return Ok(Self::Keyframe {
                time: k.time,
                pose: k.pose,
            });
        }
        if let Some(c) = msg.configure {
            let delay = c.delay_ms.unwrap_or(100.0);
            if !(0.0..=MAX_DELAY_MS).contains(&delay) {
                return Err(shape(format!(
                    "delay_ms must be between 0 and {MAX_DELAY_MS}, not {delay}"
                )));
            }
            return Ok(Self::Configure {
                fps: fps(c.fps, limits)?,
                delay: Duration::from_secs_f64(delay / 1000.0),
                method: method(c.method),
                normals: c.normals.unwrap_or(false),
                timestamps: c.timestamps.unwrap_or(false),
            });
        }
        if let Some(p) = msg.play {
            let speed = p.speed.unwrap_or(1.0);
            if !(speed.is_finite() && speed.abs() <= MAX_SPEED) {
                return Err(shape(format!(
                    "speed must be a finite number within ±{MAX_SPEED}, not {speed}"
                )));
            }
            let fade = p.fade_ms.unwrap_or(0.0);
            if !(0.0..=MAX_FADE_MS).contains(&fade) {
                return Err(shape(format!(
                    "fade_ms must be between 0 and {MAX_FADE_MS}, not {fade}"
                )));
            }
            let what = match (p.clip, p.layers) {
                (Some(c), None) => Playing::Clip(c),
                (None, Some(l)) => {
                    check_layers(&l)?;
                    Playing::Layers(l)
                }
                _ => return Err(shape("play gives exactly one of \"clip\" or \"layers\"")),
            };
            return Ok(Self::Play {
                what,
                fade: Duration::from_secs_f64(fade / 1000.0),
                speed,
                wrap: if p.looping.unwrap_or(true) {
                    Wrap::Loop
                } else {
                    Wrap::Clamp
                },
                fps: fps(p.fps, limits)?,
                method: method(p.method),
                normals: p.normals.unwrap_or(false),
            });
        }
        if msg.stop.is_some() {
            return Ok(Self::Stop);
        }
        let seq = msg
            .seq
            .ok_or_else(|| shape("a direct pose or clip needs \"seq\""))?;
        let what = match (msg.pose, msg.clip, msg.layers) {
            (pose, None, Some(layers)) => {
                check_layers(&layers)?;
                DirectPose::Layers { layers, pose }
            }
            (Some(p), None, None) => DirectPose::Pose(p),
            (None, Some(c), None) => DirectPose::Clip {
                key: c.key()?,
                time: c.time,
                wrap: c.wrap(),
            },
            _ => {
                return Err(shape(
                    "give exactly one of \"pose\", \"clip\" or \"layers\" (a pose may go with layers)",
                ));
            }
        };
        Ok(Self::Direct {
            seq,
            method: method(msg.method),
            normals: msg.normals.unwrap_or(false),
            what,
        })
    }
}

/// An output rate: 60 unless given, [`MIN_FPS`] to the server's maximum.
fn fps(given: Option<f32>, limits: &MessageLimits) -> Result<f32, WireError> {
    let fps = given.unwrap_or(60.0);
    if fps.is_finite() && (MIN_FPS..=limits.max_fps).contains(&fps) {
        Ok(fps)
    } else {
        Err(shape(format!(
            "fps must be between {MIN_FPS} and {}, not {fps}",
            limits.max_fps
        )))
    }
}
