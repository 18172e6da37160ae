//! `GET /v1/rigs/{id}/stream`: a pose stream.
//!
//! ## `GET /v1/rigs/{id}/stream[?channel=NAME][&encoding=f32|q16|mq16]`
//! The server's first message is `{"type": "hello", "rig": summary}`. The
//! client sends JSON text; the server answers with binary `SKW1` frames.
//! - **Direct:** `{"seq": n, "method"?, "normals"?, "pose": POSE}`,
//!   `{"seq": n, "clip": {"name"|"index", "time", "loop"?}}` or
//!   `{"seq": n, "layers": [LAYER…], "pose"?: POSE}` → one frame, `seq` echoed.
//! - **Keyframes:** `{"keyframe": {"time": s, "pose": POSE}}` buffers a
//!   timestamped pose; `{"configure": {"fps", "delay_ms", "method"?, "normals"?, "timestamps"?}}`
//!   starts output at `fps`. Playback time is `now − t0 − delay`, where `t0`
//!   maps stream time to wall time at the first keyframe's arrival, so the
//!   delay is a jitter buffer: keyframes posted at 10 Hz are watched at a
//!   smooth 60 Hz. Each output frame interpolates the two keyframes around
//!   the playback time (slerp for rotations); before the first it holds the
//!   first, after the last it holds the last. Keyframes may arrive out of
//!   order (they are kept sorted); one that arrives after its time was played
//!   still serves frames after it. A keyframe at an existing time replaces
//!   it; past the buffer limit the oldest are dropped. With
//!   `"timestamps": true` each frame is preceded by
//!   `{"type": "frame", "seq", "time"}` giving its playback time.
//! - **Playback:** `{"play": {"clip" | "layers", "fade_ms"?, "speed"?, "loop"?, "fps"?, "method"?, "normals"?}}`
//!   plays a stored clip or clip layers, crossfading from what plays now
//!   over `fade_ms` (`ws::playback`); `{"stop": {}}` stops playback
//!   and keyframe output.
//! - **Raycast:** `{"raycast": {"id"?, "rays", "hits"?, "max_hits"?}}` is
//!   cast at the latest frame's pose and method and answered as the text
//!   `{"type": "raycast", "id", "seq", "method", "rays"}` (`ws::queries`).
//! - With `?joint_bounds=true` each frame is preceded by the text
//!   `{"type": "joint_bounds", "seq", "bounds", "joint_rule", "joints"}`.
//! - A bad message gets `{"type": "error", "problem": {…}}` and the stream
//!   stays open. A binary message closes with 1003, an oversized one with
//!   1009; shutdown closes with 1001.
//! - With `?channel=NAME` every frame is also published to that channel.
//!   With `&echo=false` too, the poster's socket gets no frames (text
//!   messages, errors included, still come): a remote poster driving a
//!   channel does not download what it publishes.
//! - With `?encoding=q16` frames use the quantised layout of
//!   [`crate::wire::frame`]: half the bytes; the core writes into the
//!   workspace and the frame is quantised from there.
//! - With `?encoding=mq16` the stream's socket gets those `q16` frames
//!   compressed ([`crate::wire::mq16`]), each predicted from the frames
//!   before it; its channel carries the `q16` frames.

use std::sync::Arc;
use std::time::Duration;

// The stream clocks read tokio's clock: the same as std's in the service,
// and one that tests can pause and advance (see the tests below).
use tokio::time::Instant;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::response::Response;
use bytes::Bytes;
use futures_util::FutureExt;
use tokio::time::{MissedTickBehavior, interval};

use super::membership::Member;
use super::playback::{Fade, FadeFrom, FadeScratch, Playback, Played};
use super::queries::{self, LatestFrame};
use super::session::{GaugeGuard, VIEWER_SEND_TIMEOUT, channel, error_message, limits};
use crate::pipeline::keyframes::KeyframeBuffer;
use crate::pipeline::{self, EncodeError, FrameError, FrameSpec, LayerPlan, PoseSource};
use crate::service::frame_buffers::FrameBuffers;
use crate::service::problem::Problem;
use crate::service::registry::LoadedRig;
use crate::service::request::ChannelQuery;
use crate::service::socket::{Inbox, Incoming, Out, Reader, Writer, WsUpgrade, close_code};
use crate::service::state::AppState;
use crate::service::tenant::{RigRef, Tenant};
use crate::skin::clip::Wrap;
use crate::skin::hits::Aabb;
use crate::skin::{MethodKind, Pose};
use crate::wire::WireError;
use crate::wire::frame::{self, Encoding};
use crate::wire::layer::LayerJson;
use crate::wire::pose::PoseJson;
use crate::wire::stream::{DirectPose, MessageLimits, Playing, StreamMessage};

/// `GET /v1/rigs/{id}/stream`.
pub async fn stream(
    State(s): State<AppState>,
    rig: RigRef,
    query: Result<Query<ChannelQuery>, QueryRejection>,
    ws: Result<WsUpgrade, Problem>,
) -> Result<Response, Problem> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let key = channel(&q, &rig, false)?;
    // `mq16`: the stream quantises as `q16` (which its channel carries)
    // and compresses that for its own socket.
    let (encoding, mq16) = match q.get("encoding").map(String::as_str) {
        None => (Encoding::F32, false),
        Some("mq16") => (Encoding::Q16, true),
        Some(e) => (
            Encoding::parse(e).ok_or_else(|| {
                Problem::bad_request(format!(
                    "encoding {e:?} is not one of \"f32\", \"q16\", \"mq16\""
                ))
            })?,
            false,
        ),
    };
    let bounds = flag(&q, "bounds")?.unwrap_or(false);
    if bounds && encoding != Encoding::F32 {
        return Err(Problem::bad_request(
            "bounds=true is for f32 frames: a q16 or mq16 frame's box is its bounds",
        ));
    }
    let echo = flag(&q, "echo")?.unwrap_or(true);
    if !echo && key.is_none() {
        return Err(Problem::bad_request(
            "echo=false is for posters: give ?channel=NAME, or the stream has nowhere to send its frames",
        ));
    }
    let joint_bounds = flag(&q, "joint_bounds")?.unwrap_or(false);
    // A request that is no upgrade gets its 426 before the rig is loaded.
    let ws = ws?;
    let (entry, loaded) = s.loaded(&rig).await?;
    // Every frame of the stream costs at least this much (with joint
    // boxes, one more pass over the frame: a bounds query's price).
    s.afford(match joint_bounds {
        true => crate::service::cost::Work::query(&loaded, 0, 0, false),
        false => crate::service::cost::Work::frame(&loaded.rig, false),
    })?;
    let slot = s.websocket_slot(&rig.tenant)?;
    let hello = serde_json::json!({"type": "hello", "rig": entry.meta().to_json()}).to_string();
    // Joined before the upgrade, so that a full server refuses it with 503.
    let member = key.map(|k| Member::poster(&s, &rig, k)).transpose()?;
    let sessions = s.sessions.clone();
    Ok(ws.on_upgrade(limits(&s), move |reader, writer| {
        sessions.track_future(async move {
            let _slot = slot;
            let _open = GaugeGuard::new(&s.metrics.streams_open);
            // Without echo nobody reads the poster's compressed frames.
            let options = StreamOptions {
                encoding,
                mq16: mq16 && echo,
                bounds,
                joint_bounds,
                echo,
            };
            Stream::new(s.clone(), rig.tenant, loaded, member, options)
                .run(reader, writer, hello)
                .await;
        })
    }))
}

/// A `true`/`false` query parameter, `None` when absent.
fn flag(q: &ChannelQuery, name: &str) -> Result<Option<bool>, Problem> {
    match q.get(name).map(String::as_str) {
        None => Ok(None),
        Some("true") => Ok(Some(true)),
        Some("false") => Ok(Some(false)),
        Some(v) => Err(Problem::bad_request(format!(
            "{name} {v:?} is not one of \"true\", \"false\""
        ))),
    }
}

/// How a stream's frames are sent, from its query.
#[derive(Debug, Clone, Copy)]
struct StreamOptions {
    encoding: Encoding,
    /// Its own socket gets `mq16` frames.
    mq16: bool,
    /// `f32` frames carry their bounds trailer.
    bounds: bool,
    /// Each frame is preceded by its joint boxes.
    joint_bounds: bool,
    /// The poster's socket gets its frames.
    echo: bool,
}

/// socket has every earlier frame of the stream, so the frame is predicted
/// linearly from the two before it when the client's sequence numbers
/// follow each other, else from the previous frame whatever its number (a
/// repeated number gets a key frame).
fn poster_mq16(
    enc: &mut crate::wire::mq16::Mq16Encoder,
    q16: &[u8],
    seq: u32,
) -> Result<Bytes, EncodeError> {
    use crate::wire::mq16::Prediction;
    let newest = enc.newest_seq();
    let form = if newest == Some(seq.wrapping_sub(1)) && enc.can_predict(Prediction::Linear) {
        Prediction::Linear
    } else if newest.is_some_and(|n| n != seq) && enc.can_predict(Prediction::Previous) {
        Prediction::Previous
    } else {
        Prediction::Key
    };
    let mut out = Vec::new();
    enc.encode(q16, form, &mut out)?;
    enc.commit();
    Ok(Bytes::from(out))
}

/// What the output clock produces.
enum Clock {
    Keyframes { delay: Duration },
    Playback { now: Playback, fade: Option<Fade> },
}

struct Output {
    clock: Clock,
    method: MethodKind,
    normals: bool,
    timestamps: bool,
    ticker: tokio::time::Interval,
}

struct Stream {
    s: AppState,
    /// Whose stream it is: a long raycast runs in this tenant's places.
    tenant: Tenant,
    rig: Arc<LoadedRig>,
    member: Option<Member>,
    encoding: Encoding,
    q16_hint: frame::Q16Hint,
    /// With `?encoding=mq16`: compresses this stream's `q16` frames for its
    /// own socket, which receives every frame in order, so after the
    /// first two each is predicted from the two before.
    mq16: Option<crate::wire::mq16::Mq16Encoder>,
    /// With `?bounds=true` (f32 only): each frame carries its bounds trailer.
    bounds: bool,
    /// Without `?echo=false`: the poster's socket gets its frames too. A
    /// remote poster that drives a channel need not download every frame it
    /// publishes over its own link.
    echo: bool,
    buffers: FrameBuffers,
    keyframes: KeyframeBuffer,
    t0: Option<Instant>,
    output: Option<Output>,
    out_seq: u32,
    scratch: Pose,
    /// A playback's crossfade poses.
    fade: FadeScratch,
    /// With a fan-out that spans replicas, on a channel: the last frame's
    /// recipe ([`crate::wire::recipe`]), its buffer reused.
    recipe: Option<Vec<u8>>,
    /// The latest frame's pose, for a raycast message.
    latest: Option<LatestFrame>,
    /// With `?joint_bounds=true`: the joint boxes, reused frame to frame.
    joint_boxes: Option<Vec<Aabb>>,
}

/// A frame made, and the text message that goes before it, if any.
struct Produced {
    frame: Bytes,
    joint_bounds: Option<String>,
}

enum Produce<'a> {
    Json(&'a PoseJson),
    Clip {
        index: usize,
        time: f32,
        wrap: Wrap,
    },
    Layers {
        plan: Arc<LayerPlan>,
        advance: f32,
        wrap: Wrap,
        pose: Option<&'a PoseJson>,
    },
    Pose(&'a Pose),
}

impl Stream {
    fn new(
        s: AppState,
        tenant: Tenant,
        rig: Arc<LoadedRig>,
        member: Option<Member>,
        options: StreamOptions,
    ) -> Self {
        let scratch = Pose::for_skeleton(rig.rig.mesh.skeleton());
        let keyframes = KeyframeBuffer::new(s.config.max_keyframes);
        let recipe = (member.is_some() && s.fanout.spans_replicas()).then(Vec::new);
        Self {
            s,
            tenant,
            rig,
            member,
            encoding: options.encoding,
            q16_hint: frame::Q16Hint::default(),
            mq16: options.mq16.then(crate::wire::mq16::Mq16Encoder::new),
            bounds: options.bounds,
            echo: options.echo,
            buffers: FrameBuffers::default(),
            keyframes,
            t0: None,
            output: None,
            out_seq: 0,
            scratch,
            fade: FadeScratch::default(),
            recipe,
            latest: None,
            joint_boxes: options.joint_bounds.then(Vec::new),
        }
    }

    async fn run(mut self, reader: Reader, mut w: Writer, hello: String) {
        if w.send(&Out::Text(hello)).await.is_err() {
            return;
        }
        let mut incoming = reader.spawn();
        // A writer task sends while the next frame is computed, so a stream's
        // frame rate is bounded by the slower of the two, not their sum. The
        // small queue is the back-pressure: a poster that stops reading stops
        // the stream at 4 frames ahead.
        let (tx, mut rx) = tokio::sync::mpsc::channel::<Out>(4);
        let mut writer = tokio::spawn(async move {
            while let Some(m) = rx.recv().await {
                let last = matches!(m, Out::Close(..));
                // A poster that stops reading for this long is dropped, as
                // a viewer is: its writer must not wait for ever.
                let sent = tokio::time::timeout(VIEWER_SEND_TIMEOUT, w.send(&m)).await;
                if !matches!(sent, Ok(Ok(()))) || last {
                    break;
                }
            }
        });
        // A bug that panics while serving closes the stream with 1011 (and
        // is logged) instead of dropping the socket without a close frame.
        let served = std::panic::AssertUnwindSafe(self.serve(&mut incoming, &tx))
            .catch_unwind()
            .await;
        if let Err(panic) = served {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            tracing::error!(panic = %what, "a stream task panicked; closing it with 1011");
            let _ = tx
                .send(Out::Close(close_code::INTERNAL, "internal error"))
                .await;
        }
        drop(tx);
        // A writer stuck on a client that does not read is not waited for
        // past a second (shutdown has a grace period to keep).
        if tokio::time::timeout(Duration::from_secs(1), &mut writer)
            .await
            .is_err()
        {
            writer.abort();
        }
    }

    /// The stream's loop: client messages and output ticks until it ends.
    async fn serve(&mut self, incoming: &mut Inbox, tx: &tokio::sync::mpsc::Sender<Out>) {
        let shutdown = self.s.shutdown.clone();
        let idle = self.s.config.ws_idle_timeout;
        // Any frame from the client (a message, a ping) is activity, and so
        // is output (keyframes, a clip playing); a stream with neither for
        // `idle` holds a session for nothing.
        let mut heard = Instant::now();
        loop {
            let tick = async {
                match self.output.as_mut() {
                    Some(o) => {
                        o.ticker.tick().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            let replies = tokio::select! {
                _ = shutdown.cancelled() => {
                    let close = Out::Close(close_code::AWAY, "server shutting down");
                    let _ = tokio::time::timeout(Duration::from_millis(500), tx.send(close)).await;
                    break;
                }
                _ = tokio::time::sleep_until(heard + idle) => {
                    self.s.metrics.ws_idle_closed.with_label_values(&["stream"]).inc();
                    let close = Out::Close(close_code::IDLE, "idle: no message from the client within --ws-idle-timeout");
                    let _ = tokio::time::timeout(Duration::from_millis(500), tx.send(close)).await;
                    break;
                }
                _ = tick => Replies::Tick(self.tick().await),
                msg = incoming.recv() => match msg {
                    None | Some(Incoming::Closed) => break,
                    Some(Incoming::Control(out)) => Replies::Many(vec![out]),
                    Some(Incoming::Failed(code)) => {
                        if let Some(code) = code {
                            let reason = if code == close_code::SIZE { "message too large" } else { "protocol error" };
                            let _ = tx.send(Out::Close(code, reason)).await;
                        }
                        break;
                    }
                    Some(Incoming::Binary) => {
                        let _ = tx.send(Out::Close(close_code::UNSUPPORTED, "send poses as JSON text messages")).await;
                        break;
                    }
                    Some(Incoming::Text(t)) => Replies::Many(self.handle(&t).await),
                },
            };
            // Every branch that does not end the stream is activity.
            heard = Instant::now();
            let (tick, many) = match replies {
                Replies::Tick(t) => (t, Vec::new()),
                Replies::Many(m) => ([None, None, None], m),
            };
            let echo = self.echo;
            let sent = tick.into_iter().flatten().chain(many);
            for m in sent.filter(|m| echo || !matches!(m, Out::Binary(_))) {
                // The queue is full while the client does not read; shutdown
                // must still get through.
                tokio::select! {
                    sent = tx.send(m) => if sent.is_err() { return },
                    _ = shutdown.cancelled() => {
                        let _ = tx.try_send(Out::Close(close_code::AWAY, "server shutting down"));
                        return;
                    }
                }
            }
        }
    }

    /// Computes one frame and encodes it with `seq`; publishes it to the
    /// channel, if any.
    async fn produce(
        &mut self,
        what: Produce<'_>,
        method: MethodKind,
        normals: bool,
        seq: u32,
        source: &'static str,
    ) -> Result<Produced, Problem> {
        let permit = self.s.admit()?;
        let mut ws = self.rig.pool.checkout().await;
        let rig = Arc::clone(&self.rig);
        let buf = self.buffers.take();
        // The compute job needs owned input: the pose JSON, a clip key, or
        // the pose itself, copied into the workspace.
        let input = match what {
            Produce::Json(p) => JobInput::Json(p.clone()),
            Produce::Clip { index, time, wrap } => JobInput::Clip(index, time, wrap),
            Produce::Layers {
                plan,
                advance,
                wrap,
                pose,
            } => JobInput::Layers(plan, advance, wrap, pose.cloned()),
            Produce::Pose(p) => {
                ws.pose.copy_from(p);
                JobInput::Posed
            }
        };
        let options = self.s.deform_options();
        let cost = self.rig.rig.mesh.vertex_count();
        let encoding = self.encoding;
        let with_bounds = self.bounds;
        let mut hint = self.q16_hint;
        let mut mq16 = self.mq16.take();
        let mut recipe = self.recipe.take();
        let mut latest = self.latest.take();
        let mut boxes = self.joint_boxes.take();
        let (result, hint, mq16, recipe, latest, boxes) = self
            .s
            .compute_admitted(permit, cost, move |_| {
                let ws = &mut *ws;
                let source = match &input {
                    JobInput::Json(p) => PoseSource::Pose(p),
                    JobInput::Clip(index, time, wrap) => PoseSource::ClipIndex {
                        index: *index,
                        time: *time,
                        wrap: *wrap,
                    },
                    JobInput::Layers(plan, advance, wrap, pose) => PoseSource::Layers {
                        plan,
                        advance: *advance,
                        wrap: *wrap,
                        pose: pose.as_ref(),
                    },
                    JobInput::Posed => PoseSource::Posed,
                };
                // Pose first, then deform straight into the bytes that go on
                // the wire.
                let posed =
                    pipeline::fill_pose_with(&rig.rig, source, &mut ws.pose, &mut ws.layers);
                // Another replica makes this frame from its recipe: the
                // pose as deformed, and the q16 hint before this frame.
                if let Some(r) = recipe.as_mut()
                    && posed.is_ok()
                {
                    let head = crate::wire::recipe::RecipeHead {
                        seq,
                        method,
                        normals,
                        encoding,
                        bounds: with_bounds,
                        hint,
                    };
                    crate::wire::recipe::encode(&head, &ws.pose, r);
                }
                let spec = FrameSpec {
                    seq,
                    method,
                    normals,
                    encoding,
                    bounds: with_bounds,
                    options,
                };
                let binding = rig.binding();
                let r = posed
                    .map_err(FrameError::from)
                    .and_then(|()| pipeline::render(&rig.rig, &binding, ws, &spec, &mut hint, buf));
                // The poster's own compressed frame, from the q16 one; the
                // channel carries the q16 frame. The joint boxes are those
                // of the frame as sent, before compression (which decodes
                // to the same q16 frame).
                let r = r.and_then(|(bytes, fused)| {
                    let packed = match mq16.as_mut() {
                        Some(enc) => Some(poster_mq16(enc, &bytes, seq)?),
                        None => None,
                    };
                    queries::remember(&mut latest, &ws.pose, seq, method, &binding);
                    let text = boxes
                        .as_mut()
                        .and_then(|b| queries::joint_bounds_text(&rig.rig, &bytes, seq, b));
                    Ok((bytes, fused, packed, text))
                });
                (r, hint, mq16, recipe, latest, boxes)
            })
            .await?;
        self.q16_hint = hint;
        self.mq16 = mq16;
        self.recipe = recipe;
        self.latest = latest;
        self.joint_boxes = boxes;
        let (bytes, fused, packed, joint_bounds) = result?;
        if let Some(fused) = fused {
            let path = if fused { "kernel" } else { "floats" };
            self.s.metrics.q16_frames.with_label_values(&[path]).inc();
        }
        self.buffers.keep(&bytes);
        self.s.metrics.frames.with_label_values(&[source]).inc();
        self.s
            .metrics
            .frame_bytes
            .with_label_values(&[source])
            .inc_by(bytes.len() as u64);
        if let Some(k) = self.member.as_ref().map(|m| &m.key) {
            self.s.fanout.publish(k, bytes.clone());
            if let Some(r) = &self.recipe {
                self.s.fanout.publish_recipe(k, Bytes::copy_from_slice(r));
            }
        }
        Ok(Produced {
            frame: packed.unwrap_or(bytes),
            joint_bounds,
        })
    }

    async fn handle(&mut self, text: &str) -> Vec<Out> {
        let limits = MessageLimits {
            max_fps: self.s.config.max_fps,
        };
        let msg = match StreamMessage::parse(text, &limits) {
            Ok(m) => m,
            Err(WireError::Json(e)) => {
                return vec![error_message(&Problem::bad_request(format!(
                    "invalid message: {e}"
                )))];
            }
            // A malformed message is 400; rays that are not rays, 422.
            Err(e) => return vec![error_message(&Problem::from(e))],
        };
        match self.dispatch(msg).await {
            Ok(out) => out,
            Err(p) => vec![error_message(&p)],
        }
    }

    async fn dispatch(&mut self, msg: StreamMessage) -> Result<Vec<Out>, Problem> {
        match msg {
            StreamMessage::Keyframe { time, pose } => {
                let mut posed = Pose::for_skeleton(self.rig.rig.mesh.skeleton());
                pipeline::fill_pose(&self.rig.rig, PoseSource::Pose(&pose), &mut posed)?;
                let pose = posed;
                if self.t0.is_none() {
                    // Within MAX_KEYFRAME_TIME; an uptime shorter than the
                    // time starts the clock now rather than before the epoch.
                    let back = Duration::from_secs_f64(time.max(0.0));
                    self.t0 = Some(
                        Instant::now()
                            .checked_sub(back)
                            .unwrap_or_else(Instant::now),
                    );
                }
                self.keyframes.insert(time, pose);
                Ok(Vec::new())
            }
            StreamMessage::Configure {
                fps,
                delay,
                method,
                normals,
                timestamps,
            } => {
                self.output = Some(Output {
                    clock: Clock::Keyframes { delay },
                    method,
                    normals,
                    timestamps,
                    ticker: ticker(fps),
                });
                Ok(Vec::new())
            }
            StreamMessage::Play {
                what,
                fade,
                speed,
                wrap,
                fps,
                method,
                normals,
            } => {
                let played = match what {
                    Playing::Clip(clip) => {
                        let Some((index, _)) = self.rig.rig.select_clip(pipeline::clip_sel(&clip))
                        else {
                            return Err(Problem::from(pipeline::RequestError::UnknownClip(
                                pipeline::clip_sel(&clip).to_string(),
                            )));
                        };
                        Played::Clip(index)
                    }
                    Playing::Layers(layers) => Played::Layers(self.plan(&layers, normals)?),
                };
                let now = Instant::now();
                let from = self.fade_from(now, fade);
                self.output = Some(Output {
                    clock: Clock::Playback {
                        now: Playback {
                            played,
                            speed,
                            wrap,
                            started: now,
                        },
                        fade: from,
                    },
                    method,
                    normals,
                    timestamps: false,
                    ticker: ticker(fps),
                });
                Ok(Vec::new())
            }
            StreamMessage::Stop => {
                self.output = None;
                Ok(Vec::new())
            }
            StreamMessage::Direct {
                seq,
                method,
                normals,
                what,
            } => {
                let what = match &what {
                    DirectPose::Pose(p) => Produce::Json(p),
                    DirectPose::Layers { layers, pose } => Produce::Layers {
                        plan: self.plan(layers, normals)?,
                        advance: 0.0,
                        wrap: Wrap::Clamp,
                        pose: pose.as_ref(),
                    },
                    DirectPose::Clip { key, time, wrap } => {
                        let (index, _) = self
                            .rig
                            .rig
                            .select_clip(pipeline::clip_sel(key))
                            .ok_or_else(|| {
                                Problem::from(pipeline::RequestError::UnknownClip(
                                    pipeline::clip_sel(key).to_string(),
                                ))
                            })?;
                        Produce::Clip {
                            index,
                            time: *time,
                            wrap: *wrap,
                        }
                    }
                };
                let made = self.produce(what, method, normals, seq, "stream").await?;
                let boxes = made.joint_bounds.map(Out::Text);
                Ok(boxes.into_iter().chain([Out::Binary(made.frame)]).collect())
            }
            StreamMessage::Raycast { id, rays, mode } => {
                let latest = self.latest.as_ref();
                let ask = queries::Ask { id, rays, mode };
                let answer = queries::raycast(&self.s, &self.tenant, &self.rig, latest, ask);
                Ok(vec![answer.await])
            }
        }
    }

    /// What a new `play` with a `fade` of this length fades from: what is
    /// playing now, or, during a fade, the pose on screen, held still;
    /// from keyframes or nothing it is a cut.
    fn fade_from(&mut self, at: Instant, fade: Duration) -> Option<Fade> {
        let Some(Clock::Playback { now, fade: current }) = self.output.take().map(|o| o.clock)
        else {
            return None;
        };
        if fade.is_zero() {
            return None;
        }
        let from = match current
            .as_ref()
            .and_then(|f| f.progress(at).map(|u| (f, u)))
        {
            Some((f, u)) => {
                let mut pose = Pose::for_skeleton(self.rig.rig.mesh.skeleton());
                // A pose that cannot be blended (a time past f32 range)
                // fades from the playback being faded to instead.
                match self.fade.blend(&self.rig.rig, f, &now, u, at, &mut pose) {
                    Ok(()) => FadeFrom::Still(pose),
                    Err(_) => FadeFrom::Playing(now),
                }
            }
            None => FadeFrom::Playing(now),
        };
        Some(Fade {
            from,
            started: at,
            length: fade,
        })
    }

    /// A message's layers resolved against the rig, once they fit the
    /// cost budget of a frame.
    fn plan(&self, layers: &[LayerJson], normals: bool) -> Result<Arc<LayerPlan>, Problem> {
        let rig = &self.rig.rig;
        self.s.afford(crate::service::cost::Work::layered_frame(
            rig,
            normals,
            layers.len(),
        ))?;
        let plan = LayerPlan::resolve(rig, layers).map_err(pipeline::RequestError::from)?;
        Ok(Arc::new(plan))
    }

    /// One tick of the output clock: at most a timestamp, joint boxes and
    /// a frame, in an array, so a steady stream allocates no list per frame.
    async fn tick(&mut self) -> [Option<Out>; 3] {
        let Some(out) = &self.output else {
            return [None, None, None];
        };
        let (method, normals, timestamps) = (out.method, out.normals, out.timestamps);
        let seq = self.out_seq;
        let (result, time) = match &out.clock {
            Clock::Playback { now, fade } => {
                let at = Instant::now();
                let time = now.time(&self.rig.rig, at);
                let r = match fade.as_ref().and_then(|f| f.progress(at).map(|u| (f, u))) {
                    Some((f, u)) => {
                        let mut pose = std::mem::replace(&mut self.scratch, Pose::rest(0));
                        let blended = self.fade.blend(&self.rig.rig, f, now, u, at, &mut pose);
                        let r = match blended {
                            Ok(()) => {
                                self.produce(Produce::Pose(&pose), method, normals, seq, "playback")
                                    .await
                            }
                            Err(e) => Err(Problem::from(e)),
                        };
                        self.scratch = pose;
                        r
                    }
                    None => {
                        let what = match &now.played {
                            Played::Clip(index) => Produce::Clip {
                                index: *index,
                                time,
                                wrap: now.wrap,
                            },
                            Played::Layers(plan) => Produce::Layers {
                                plan: Arc::clone(plan),
                                advance: time,
                                wrap: now.wrap,
                                pose: None,
                            },
                        };
                        self.produce(what, method, normals, seq, "playback").await
                    }
                };
                (r, f64::from(time))
            }
            Clock::Keyframes { delay } => {
                let (Some(t0), false) = (self.t0, self.keyframes.is_empty()) else {
                    return [None, None, None];
                };
                let tau = (Instant::now() - t0).as_secs_f64() - delay.as_secs_f64();
                self.keyframes
                    .sample_into(tau, self.rig.rig.mesh.skeleton(), &mut self.scratch);
                let pose = std::mem::replace(&mut self.scratch, Pose::rest(0));
                let r = self
                    .produce(Produce::Pose(&pose), method, normals, seq, "keyframe")
                    .await;
                self.scratch = pose;
                (r, tau)
            }
        };
        self.out_seq = self.out_seq.wrapping_add(1);
        match result {
            Ok(made) => {
                let stamp = timestamps.then(|| {
                    Out::Text(
                        serde_json::json!({"type": "frame", "seq": seq, "time": time}).to_string(),
                    )
                });
                let boxes = made.joint_bounds.map(Out::Text);
                [stamp, boxes, Some(Out::Binary(made.frame))]
            }
            Err(p) if p.status == 503 => [None, None, None],
            Err(p) => {
                self.output = None;
                [Some(error_message(&p)), None, None]
            }
        }
    }
}

/// What one turn of the stream loop sends back.
enum Replies {
    /// An output tick: a timestamp, joint boxes and a frame, without a
    /// heap list.
    Tick([Option<Out>; 3]),
    /// Answers to a client message.
    Many(Vec<Out>),
}

enum JobInput {
    Json(PoseJson),
    /// Clip layers, advanced and wrapped, with a pose over them.
    Layers(Arc<LayerPlan>, f32, Wrap, Option<PoseJson>),
    /// A clip of the rig by index (checked), a time and a wrap.
    Clip(usize, f32, Wrap),
    /// The pose is in the workspace already.
    Posed,
}

fn ticker(fps: f32) -> tokio::time::Interval {
    let mut t = interval(Duration::from_secs_f64(1.0 / f64::from(fps)));
    t.set_missed_tick_behavior(MissedTickBehavior::Skip);
    t
}

/// The stream loop driven over channels, on tokio's paused clock: the
/// frames of a keyframe or playback stream fall on exact tick times, so
/// what the socket tests can only bound by the wall clock is asserted
/// exactly here.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::{ServiceConfig, app};
    use crate::skin::{Method, reference};
    use crate::store::FsStore;
    use crate::streams::InProcess;
    use axum::body::Body;
    use axum::http::Request;
    use glam::Quat;
    use serde_json::{Value, json};
    use tokio::sync::mpsc;
    use tower::ServiceExt;

    /// tokio's timer wheel fires on whole milliseconds after a deadline: on
    /// the paused clock a tick due at `k/30` s comes up to 2 ms later, and
    /// that does not accumulate (each deadline is `k` periods from the
    /// first).
    const TIMER_RESOLUTION: f64 = 2.0e-3 + 1e-9;

    struct Harness {
        _dir: tempfile::TempDir,
        s: AppState,
        loaded: Arc<LoadedRig>,
    }

    /// State on a fresh data folder with `fixture` uploaded through the API.
    async fn harness(fixture: &str) -> Harness {
        let dir = tempfile::tempdir().unwrap();
        let store = FsStore::open(dir.path()).unwrap();
        let s = AppState::new(
            ServiceConfig::default(),
            Arc::new(store),
            Arc::new(InProcess::default()),
        );
        s.load().await;
        // The workspace's fixtures, at its root.
        let path = format!(
            "{}/../../tests/fixtures/{fixture}",
            env!("CARGO_MANIFEST_DIR")
        );
        let upload = Request::post("/v1/rigs")
            .header("content-type", "model/gltf-binary")
            .body(Body::from(std::fs::read(path).unwrap()))
            .unwrap();
        let r = app(s.clone()).oneshot(upload).await.unwrap();
        assert_eq!(r.status(), 201);
        let body = axum::body::to_bytes(r.into_body(), usize::MAX)
            .await
            .unwrap();
        let id = serde_json::from_slice::<Value>(&body).unwrap()["id"]
            .as_str()
            .unwrap()
            .to_owned();
        let rig = crate::service::tenant::RigRef::new(Default::default(), &id).unwrap();
        let (_, loaded) = s.loaded(&rig).await.unwrap();
        Harness {
            _dir: dir,
            s,
            loaded,
        }
    }

    /// A stream task whose client is two channels.
    fn open(h: &Harness) -> (mpsc::Sender<Incoming>, mpsc::Receiver<Out>) {
        let (client, inbox) = mpsc::channel(16);
        let (tx, frames) = mpsc::channel(4);
        let options = StreamOptions {
            encoding: Encoding::F32,
            mq16: false,
            bounds: false,
            joint_bounds: false,
            echo: true,
        };
        let mut stream = Stream::new(
            h.s.clone(),
            Tenant::default(),
            Arc::clone(&h.loaded),
            None,
            options,
        );
        tokio::spawn(async move {
            stream.serve(&mut Inbox::from_channel(inbox), &tx).await;
        });
        (client, frames)
    }

    async fn say(client: &mpsc::Sender<Incoming>, v: Value) {
        client.send(Incoming::Text(v.to_string())).await.unwrap();
    }

    async fn next_frame(frames: &mut mpsc::Receiver<Out>) -> frame::Decoded {
        match frames.recv().await {
            Some(Out::Binary(b)) => frame::decode(&b).expect("an SKW1 frame"),
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    /// The scalar reference's positions for `pose`.
    fn expected(h: &Harness, pose: &Pose) -> Vec<[f32; 3]> {
        reference::deform(&h.loaded.rig.mesh, pose, Method::Lbs, false)
            .unwrap()
            .positions
    }

    fn max_dist(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(p, q)| glam::Vec3::from(*p).distance(glam::Vec3::from(*q)))
            .fold(0.0, f32::max)
    }

    #[tokio::test]
    async fn keyframe_frames_fall_on_every_tick_and_are_the_slerp_there() {
        let h = harness("RiggedSimple.glb").await;
        tokio::time::pause();
        let (client, mut frames) = open(&h);
        let (a, b, c) = (
            Quat::from_rotation_y(0.1),
            Quat::from_rotation_y(1.4) * Quat::from_rotation_x(0.5),
            Quat::from_rotation_x(-0.7),
        );
        let kf = |t: f64, q: Quat| json!({"keyframe": {"time": t, "pose": {"joints": {"node_3": {"rotation": q.to_array()}}}}});
        // Out of order: the 1 s keyframe is sorted in between.
        say(&client, kf(0.0, a)).await;
        say(&client, kf(2.0, b)).await;
        say(&client, kf(1.0, c)).await;
        say(
            &client,
            json!({"configure": {"fps": 30, "delay_ms": 0, "timestamps": true}}),
        )
        .await;
        let skel = h.loaded.rig.mesh.skeleton();
        let j = skel.find("node_3").unwrap();
        // 2.5 s of stream: every tick present, none skipped or doubled.
        for k in 0..=75u32 {
            let stamp: Value = match frames.recv().await {
                Some(Out::Text(t)) => serde_json::from_str(&t).unwrap(),
                other => panic!("expected a timestamp, got {other:?}"),
            };
            assert_eq!(stamp["type"], "frame");
            assert_eq!(stamp["seq"], k);
            let time = stamp["time"].as_f64().unwrap();
            assert!(
                (time - f64::from(k) / 30.0).abs() <= TIMER_RESOLUTION,
                "frame {k} at {time} s"
            );
            let f = next_frame(&mut frames).await;
            assert_eq!(f.seq, k);
            let q = match time {
                t if t <= 0.0 => a,
                t if t < 1.0 => a.slerp(c, t as f32),
                t if t < 2.0 => c.slerp(b, (t - 1.0) as f32),
                _ => b,
            };
            let mut pose = Pose::for_skeleton(skel);
            pose.joint_mut(j).rotation = Some(crate::skin::UnitQuat::new(q.to_array()).unwrap());
            let err = max_dist(&f.positions, &expected(&h, &pose));
            assert!(err < 1e-5, "frame {k} at {time} s: {err:e} from the slerp");
        }
        client.send(Incoming::Closed).await.unwrap();
    }

    #[tokio::test]
    async fn playback_sends_one_frame_per_tick_of_the_clip_at_its_speed() {
        let h = harness("RiggedSimple.glb").await;
        tokio::time::pause();
        let (client, mut frames) = open(&h);
        let start = Instant::now();
        say(
            &client,
            json!({"play": {"clip": 0, "speed": 2.0, "loop": true, "fps": 30}}),
        )
        .await;
        let clip = &h.loaded.rig.clips[0];
        let mut pose = Pose::for_skeleton(h.loaded.rig.mesh.skeleton());
        // Two seconds of the paused clock: 61 frames, each at its tick.
        for k in 0..=60u32 {
            let f = next_frame(&mut frames).await;
            let at = (Instant::now() - start).as_secs_f64();
            assert_eq!(f.seq, k);
            assert!(
                (at - f64::from(k) / 30.0).abs() <= TIMER_RESOLUTION,
                "frame {k} at {at} s"
            );
            // The clip time at the frame's tick: speed 2 from the start.
            let t = clip.start() + 2.0 * at as f32;
            clip.sample_into(t, Wrap::Loop, &mut pose);
            let err = max_dist(&f.positions, &expected(&h, &pose));
            assert!(err < 1e-4, "frame {k} (clip time {t}): {err:e}");
        }
        say(&client, json!({"stop": {}})).await;
        // Stopped: the clock runs on and no frame comes.
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert!(frames.try_recv().is_err(), "a frame after stop");
        client.send(Incoming::Closed).await.unwrap();
    }

    /// A pose with every joint's full local transform.
    fn full_pose(skel: &crate::skin::Skeleton, locals: &[crate::skin::Transform]) -> Pose {
        let mut pose = Pose::for_skeleton(skel);
        for (j, t) in skel.joints().zip(locals) {
            *pose.joint_mut(j) = crate::skin::pose::JointPose {
                rotation: Some(crate::skin::UnitQuat::new(t.rotation.to_array()).unwrap()),
                delta_rotation: None,
                translation: Some(t.translation),
                scale: Some(t.scale),
            };
        }
        pose
    }

    /// Slerp and lerp of two local transforms, written out.
    fn mix(
        a: &crate::skin::Transform,
        b: &crate::skin::Transform,
        u: f32,
    ) -> crate::skin::Transform {
        crate::skin::Transform {
            translation: a.translation.lerp(b.translation, u),
            rotation: a.rotation.slerp(b.rotation, u),
            scale: a.scale.lerp(b.scale, u),
        }
    }

    #[tokio::test]
    async fn a_crossfade_blends_the_clip_playing_into_the_layers_played_next() {
        let h = harness("RiggedSimple.glb").await;
        tokio::time::pause();
        let (client, mut frames) = open(&h);
        let start = Instant::now();
        say(&client, json!({"play": {"clip": 0, "fps": 30}})).await;
        // Half of the clip half a second ahead, faded into over a second.
        let layer = json!({"clip": 0, "time": h.loaded.rig.clips[0].start() + 0.5, "weight": 0.5});
        say(
            &client,
            json!({"play": {"layers": [layer], "fade_ms": 1000, "fps": 30}}),
        )
        .await;
        let skel = h.loaded.rig.mesh.skeleton();
        let clip = &h.loaded.rig.clips[0];
        let local_at = |t: f32| {
            let mut p = Pose::for_skeleton(skel);
            clip.sample_into(t, Wrap::Clamp, &mut p);
            skel.joints()
                .map(|j| p.joint(j).apply(skel.rest(j)))
                .collect::<Vec<_>>()
        };
        let mut seen_mid_fade = false;
        let mut seen_after = false;
        while !seen_after {
            let f = next_frame(&mut frames).await;
            let at = (Instant::now() - start).as_secs_f32();
            let a = local_at(clip.start() + at);
            let b: Vec<_> = skel
                .joints()
                .zip(local_at(clip.start() + 0.5 + at))
                .map(|(j, t)| mix(skel.rest(j), &t, 0.5))
                .collect();
            let u = at.min(1.0);
            let want: Vec<_> = a.iter().zip(&b).map(|(a, b)| mix(a, b, u)).collect();
            let err = max_dist(&f.positions, &expected(&h, &full_pose(skel, &want)));
            assert!(err < 1e-4, "at {at} s (fade {u}): {err:e}");
            seen_mid_fade |= (0.3..0.7).contains(&u);
            seen_after = at > 1.1;
        }
        assert!(seen_mid_fade);
        client.send(Incoming::Closed).await.unwrap();
    }

    #[tokio::test]
    async fn a_direct_layers_message_takes_its_pose_over_the_blend() {
        let h = harness("RiggedSimple.glb").await;
        let (client, mut frames) = open(&h);
        let skel = h.loaded.rig.mesh.skeleton();
        let clip = &h.loaded.rig.clips[0];
        let j = skel.find("node_3").unwrap();
        let q = Quat::from_rotation_x(0.9);
        say(
            &client,
            json!({"seq": 7, "layers": [{"clip": 0, "time": clip.start() + 0.25}],
                   "pose": {"joints": {"node_3": {"rotation": q.to_array()}}}}),
        )
        .await;
        let f = next_frame(&mut frames).await;
        assert_eq!(f.seq, 7);
        let mut pose = Pose::for_skeleton(skel);
        clip.sample_into(clip.start() + 0.25, Wrap::Clamp, &mut pose);
        pose.joint_mut(j).rotation = Some(crate::skin::UnitQuat::new(q.to_array()).unwrap());
        let err = max_dist(&f.positions, &expected(&h, &pose));
        assert!(err < 1e-5, "{err:e}");
        // A bad layer is an error message; the stream stays open.
        say(
            &client,
            json!({"seq": 8, "layers": [{"clip": 0, "weight": 2.0}]}),
        )
        .await;
        match frames.recv().await {
            Some(Out::Text(t)) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                assert_eq!(
                    v["problem"]["type"].as_str().unwrap().rsplit('/').next(),
                    Some("invalid-layer"),
                    "{t}"
                );
            }
            other => panic!("expected an error, got {other:?}"),
        }
        client.send(Incoming::Closed).await.unwrap();
    }

    #[tokio::test]
    async fn a_play_during_a_fade_fades_from_the_pose_on_screen() {
        let h = harness("RiggedSimple.glb").await;
        tokio::time::pause();
        let (client, mut frames) = open(&h);
        let start = h.loaded.rig.clips[0].start();
        // Held still: speed 0, so any motion is the fade's.
        let still = |t: f32| json!({"play": {"layers": [{"clip": 0, "time": start + t}], "speed": 0.0, "fps": 30, "fade_ms": 1000}});
        say(&client, still(0.0)).await;
        say(&client, still(1.0)).await;
        let mut last: Option<Vec<[f32; 3]>> = None;
        let mut steps = Vec::new();
        for k in 0..30 {
            if k == 15 {
                // Half way through the fade to 1.0, a new fade to 0.5.
                say(&client, still(0.5)).await;
            }
            let f = next_frame(&mut frames).await;
            if let Some(l) = &last {
                steps.push(max_dist(l, &f.positions));
            }
            last = Some(f.positions);
        }
        let typical = steps[..10].iter().copied().fold(0.0, f32::max);
        let worst = steps.iter().copied().fold(0.0, f32::max);
        assert!(typical > 0.0, "the first fade moves");
        assert!(
            worst < 3.0 * typical,
            "a jump of {worst} against steps of {typical}"
        );
        client.send(Incoming::Closed).await.unwrap();
    }
}
