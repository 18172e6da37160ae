//! `GET /v1/rigs/{id}/watch?channel=NAME`: a viewer of a channel.
//!
//! A viewer: `{"type": "hello", "rig": summary, "channel": NAME}`, then the
//! channel's current frame at once and every newer one it keeps up with.
//! Latest-value-wins: a slow viewer skips frames and slows no one; one that
//! accepts nothing for 30 s is closed.

use std::sync::Arc;
use std::time::Duration;

// The stream clocks read tokio's clock: the same as std's in the service,
// and one that tests can pause and advance (see the tests below).
use tokio::time::Instant;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::response::Response;
use bytes::Bytes;

use super::membership::Member;
use super::session::{GaugeGuard, VIEWER_SEND_TIMEOUT, channel, limits};
use crate::service::delivery::DeliveryWindow;
use crate::service::problem::Problem;
use crate::service::request::ChannelQuery;
use crate::service::socket::{Incoming, Out, Reader, Writer, WsUpgrade, close_code};
use crate::service::state::AppState;
use crate::service::tenant::RigRef;
use crate::wire::frame::{self};

/// `GET /v1/rigs/{id}/watch`.
pub async fn watch(
    State(s): State<AppState>,
    rig: RigRef,
    query: Result<Query<ChannelQuery>, QueryRejection>,
    ws: Result<WsUpgrade, Problem>,
) -> Result<Response, Problem> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let Some(key) = channel(&q, &rig, true)? else {
        return Err(Problem::bad_request("give ?channel=NAME"));
    };
    let mq16 = match q.get("encoding").map(String::as_str) {
        None => false,
        Some("mq16") => true,
        Some(e) => {
            return Err(Problem::bad_request(format!(
                "encoding {e:?}: viewers receive frames in the poster's encoding \
                 (GET …/stream?encoding=), or \"mq16\" compressed from it; \
                 the flags of each frame say which"
            )));
        }
    };
    let ws = ws?;
    let entry = s.entry(&rig).await?;
    let slot = s.websocket_slot(&rig.tenant)?;
    let hello =
        serde_json::json!({"type": "hello", "rig": entry.meta().to_json(), "channel": key.name})
            .to_string();
    let codec = mq16.then(|| s.channel_codecs.get(&key));
    let member = Member::viewer(&s, key)?;
    let sessions = s.sessions.clone();
    Ok(ws.on_upgrade(limits(&s), move |reader, writer| {
        sessions.track_future(async move {
            let _slot = slot;
            let _open = GaugeGuard::new(&s.metrics.viewers);
            view(s.clone(), member, codec, reader, writer, hello).await;
        })
    }))
}

type SharedCodec = Arc<std::sync::Mutex<crate::service::channel_codec::ChannelCodec>>;

/// The sequence numbers of the last two frames a viewer was sent, oldest
/// first: `Copy`, so handing it to the encoder's thread allocates nothing.
#[derive(Debug, Clone, Copy, Default)]
struct Held {
    seqs: [u32; 2],
    len: usize,
}

impl Held {
    fn as_slice(&self) -> &[u32] {
        &self.seqs[..self.len]
    }

    fn push(&mut self, seq: u32) {
        if self.len == 2 {
            self.seqs[0] = self.seqs[1];
            self.seqs[1] = seq;
        } else {
            self.seqs[self.len] = seq;
            self.len += 1;
        }
    }
}

/// The `mq16` form of channel frame `f` for a viewer holding `held`, encoded
/// off the runtime's threads (a 100k-vertex frame takes milliseconds).
/// Updates `held`; `None` if the frame cannot be encoded (logged).
async fn mq16_for(s: &AppState, codec: &SharedCodec, f: Bytes, held: &mut Held) -> Option<Bytes> {
    let codec = codec.clone();
    let have = *held;
    let seq = frame_seq(&f);
    let sent = tokio::task::spawn_blocking(move || {
        codec
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .encode_for(&f, have.as_slice())
    })
    .await;
    match sent {
        Ok(Ok(sent)) => {
            let form = match sent.form {
                crate::wire::mq16::Prediction::Key => "key",
                crate::wire::mq16::Prediction::Previous => "previous",
                crate::wire::mq16::Prediction::Linear => "linear",
            };
            s.metrics.mq16_frames.with_label_values(&[form]).inc();
            if sent.stray {
                *held = Held::default();
            } else if let Some(seq) = seq {
                held.push(seq);
            }
            Some(sent.bytes)
        }
        Ok(Err(e)) => {
            tracing::warn!(error = %e, "mq16: a channel frame could not be encoded; skipped");
            None
        }
        Err(e) => {
            tracing::error!(error = %e, "mq16: the encoder task failed");
            None
        }
    }
}

async fn view(
    s: AppState,
    mut member: Member,
    codec: Option<SharedCodec>,
    reader: Reader,
    mut w: Writer,
    hello: String,
) {
    let mut held = Held::default();
    let mut last_flags = 0u32;
    if w.send(&Out::Text(hello)).await.is_err() {
        return;
    }
    let mut incoming = reader.spawn();
    let rx = member.rx.as_mut().expect("a viewer has a receiver");
    let mut last_seq: Option<u32> = None;
    let mut window = DeliveryWindow::new(std::time::Instant::now());
    let mut window_tick = tokio::time::interval(crate::service::delivery::WINDOW);
    window_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // A viewer whose channel has had no frame (no poster) for this long
    // holds a session for nothing.
    let idle = s.config.ws_idle_timeout;
    let mut last_frame = Instant::now();
    let bye = loop {
        if let Some(rate) = window.close(std::time::Instant::now()) {
            let encoding = if codec.is_some() {
                "mq16"
            } else {
                frame_encoding(last_flags)
            };
            s.metrics
                .viewer_fps
                .with_label_values(&[encoding])
                .observe(rate.frames_per_s);
            s.metrics
                .viewer_bytes_per_s
                .with_label_values(&[encoding])
                .observe(rate.bytes_per_s);
        }
        tokio::select! {
            _ = s.shutdown.cancelled() => break Some((close_code::AWAY, "server shutting down")),
            _ = tokio::time::sleep_until(last_frame + idle) => {
                s.metrics.ws_idle_closed.with_label_values(&["viewer"]).inc();
                break Some((close_code::IDLE, "idle: the channel had no poster within --ws-idle-timeout"));
            }
            _ = window_tick.tick() => {}
            changed = rx.changed() => {
                last_frame = Instant::now();
                if changed.is_err() {
                    break Some((close_code::AWAY, "channel closed"));
                }
                let Some(f) = rx.borrow_and_update().clone() else { continue };
                window.offered();
                last_flags = frame_flags(&f);
                if let Some(d) = frame_seq(&f) {
                    if let Some(prev) = last_seq && d > prev.wrapping_add(1) {
                        s.metrics.viewer_skipped.inc_by(u64::from(d - prev - 1));
                    }
                    last_seq = Some(d);
                }
                let f = match &codec {
                    None => f,
                    Some(c) => match mq16_for(&s, c, f, &mut held).await {
                        Some(b) => b,
                        None => continue,
                    },
                };
                let len = f.len();
                let frame = Out::Binary(f);
                tokio::select! {
                    sent = tokio::time::timeout(VIEWER_SEND_TIMEOUT, w.send(&frame)) => match sent {
                        Ok(Ok(())) => {
                            s.metrics.frame_bytes.with_label_values(&["viewer"]).inc_by(len as u64);
                            window.sent(len);
                        }
                        _ => return,
                    },
                    _ = s.shutdown.cancelled() => return,
                }
            }
            msg = incoming.recv() => match msg {
                Some(Incoming::Control(out)) => {
                    if w.send(&out).await.is_err() {
                        return;
                    }
                }
                None | Some(Incoming::Closed) => break None,
                Some(Incoming::Failed(code)) => break code.map(|c| (c, "protocol error")),
                Some(Incoming::Binary) => break Some((close_code::UNSUPPORTED, "viewers send no binary messages")),
                Some(Incoming::Text(_)) => {}
            },
        }
    };
    if let Some((code, reason)) = bye {
        let _ =
            tokio::time::timeout(Duration::from_secs(1), w.send(&Out::Close(code, reason))).await;
    }
}

fn frame_seq(f: &[u8]) -> Option<u32> {
    frame::header(f).map(|(seq, _, _)| seq)
}

fn frame_flags(f: &[u8]) -> u32 {
    frame::header(f).map_or(0, |(_, _, flags)| flags)
}

/// The metric label of a channel frame's encoding, from its flags.
fn frame_encoding(flags: u32) -> &'static str {
    if flags & frame::FLAG_Q16 != 0 {
        "q16"
    } else {
        "f32"
    }
}
