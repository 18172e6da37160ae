//! `mq16` for a channel's viewers, encoded once per channel and form.
//!
//! A channel carries its poster's frames (`f32` or `q16`). Viewers that
//! watch with `?encoding=mq16` share one [`ChannelCodec`] per channel: it
//! turns each frame into `q16` (an `f32` frame over a sticky box, a `q16`
//! frame as it is) and encodes the forms viewers ask for, each at most once
//! per frame: a key frame, a frame predicted from the two previous
//! (linear), or from the last frame the viewer got (previous). Each viewer
//! asks for the form its own last frames allow, so every frame it is sent
//! decodes at once, and the work does not grow with the number of viewers
//! who keep up. A viewer on a slow link skips frames (latest-value-wins):
//! its frames are predicted from the last one it got, which the codec
//! keeps among the [`RECENT`] frames last sent, so falling behind does not
//! turn its frames into key frames, which are larger and would make it
//! fall further behind. Each distinct reference costs one encode per
//! frame, so the work grows with the number of distinct lags, at most
//! [`RECENT`].

use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};

use bytes::Bytes;

use crate::skin::Frame;
use crate::streams::ChannelKey;
use crate::wire::frame::{self, Encoding, FLAG_Q16, Q16Hint};
use crate::wire::mq16::{Mq16Encoder, Prediction};

/// Frames last sent to some viewer, kept as references for viewers that
/// skipped: a viewer whose last frame is older gets a key frame.
pub const RECENT: usize = 8;

/// The forms of one frame, encoded on demand.
#[derive(Default)]
struct Forms {
    seq: Option<u32>,
    q16: Option<Bytes>,
    encoded: [Option<Bytes>; 3],
    /// Previous-frame predictions from older references: `(reference, bytes)`.
    from_older: Vec<(u32, Bytes)>,
}

/// What [`ChannelCodec::encode_for`] gives a viewer.
#[derive(Debug, Clone)]
pub struct Sent {
    /// The `mq16` frame.
    pub bytes: Bytes,
    /// Its form.
    pub form: Prediction,
    /// A key frame made apart from the shared history (see `encode_for`).
    pub stray: bool,
}

/// One channel's encoder.
pub struct ChannelCodec {
    /// History: every frame before `current.seq` that a viewer was sent.
    encoder: Mq16Encoder,
    /// The newest frame a viewer asked for, not yet in the history.
    current: Forms,
    /// Quantises `f32` frames over a box kept from frame to frame.
    hint: Q16Hint,
    /// Encodes a frame older than `current` (a viewer that read late).
    stray: Mq16Encoder,
    /// The `q16` of the last [`RECENT`] frames sent, oldest first.
    recent: std::collections::VecDeque<(u32, Bytes)>,
    /// Predicts from a recent frame that is not the history's newest.
    side: Mq16Encoder,
}

/// Why a frame cannot be encoded for a viewer.
#[derive(Debug, thiserror::Error)]
pub enum ChannelCodecError {
    /// The channel's frame is not an `SKW1` frame this codec reads.
    #[error("the channel's frame cannot be read: {0}")]
    Frame(&'static str),
    /// The codec refused it.
    #[error(transparent)]
    Codec(#[from] crate::wire::mq16::Mq16Error),
}

fn form_index(p: Prediction) -> usize {
    p.history()
}

impl Default for ChannelCodec {
    fn default() -> Self {
        Self {
            encoder: Mq16Encoder::new(),
            current: Forms::default(),
            hint: Q16Hint::sticky(),
            stray: Mq16Encoder::new(),
            recent: Default::default(),
            side: Mq16Encoder::new(),
        }
    }
}

impl ChannelCodec {
    /// The `mq16` frame of the channel's frame `frame` for a viewer whose
    /// last frames were `held` (sequence numbers), and the form it took.
    /// A frame older than the newest another viewer was sent is a key
    /// frame of its own (`Sent::stray`): its `q16` may differ from the
    /// one in the shared history, so the viewer must not count it as held.
    pub fn encode_for(&mut self, frame: &Bytes, held: &[u32]) -> Result<Sent, ChannelCodecError> {
        let (seq, _, _) =
            frame::header(frame).ok_or(ChannelCodecError::Frame("not an SKW1 frame"))?;
        match self.current.seq {
            Some(cur) if seq == cur => {}
            Some(cur) if seq.wrapping_sub(cur) > u32::MAX / 2 => {
                // Older than the newest frame another viewer was sent: a
                // key frame of its own, leaving the shared history alone.
                let q16 = self.q16_of(frame)?;
                let mut out = Vec::new();
                self.stray.encode(&q16, Prediction::Key, &mut out)?;
                return Ok(Sent {
                    bytes: Bytes::from(out),
                    form: Prediction::Key,
                    stray: true,
                });
            }
            _ => {
                // A newer frame: the current one joins the history. The
                // encoder's last frame is it (strays have their own), so
                // it is committed without unpacking it again.
                if let Some(q16) = self.current.q16.take() {
                    if !self.encoder.commit() {
                        self.encoder.push(&q16)?;
                    }
                    let cur = self.current.seq.expect("a current frame has its seq");
                    if self.recent.len() == RECENT {
                        self.recent.pop_front();
                    }
                    self.recent.push_back((cur, q16));
                }
                let q16 = self.q16_of(frame)?;
                self.current = Forms {
                    seq: Some(seq),
                    q16: Some(q16),
                    ..Forms::default()
                };
            }
        }
        let has = |s: u32| held.contains(&s);
        let newest_held = held.iter().copied().max_by_key(|s| s.wrapping_sub(seq));
        let linear = has(seq.wrapping_sub(1)) && has(seq.wrapping_sub(2));
        // The linear prediction, or the previous one from the history's
        // newest frame, when the viewer holds what they read.
        let main = if linear
            && self.encoder.newest_seq() == Some(seq.wrapping_sub(1))
            && self.encoder.can_predict(Prediction::Linear)
        {
            Some(Prediction::Linear)
        } else if newest_held.is_some()
            && newest_held == self.encoder.newest_seq()
            && self.encoder.can_predict(Prediction::Previous)
        {
            Some(Prediction::Previous)
        } else {
            None
        };
        if main.is_none()
            && let Some(reference) = newest_held
            && let Some(sent) = self.predicted_from_recent(seq, reference)?
        {
            return Ok(sent);
        }
        let form = main.unwrap_or(Prediction::Key);
        let slot = form_index(form);
        let sent = |bytes: Bytes| Sent {
            bytes,
            form,
            stray: false,
        };
        if let Some(b) = &self.current.encoded[slot] {
            return Ok(sent(b.clone()));
        }
        let q16 = self.current.q16.clone().expect("set above");
        let mut out = Vec::new();
        self.encoder.encode(&q16, form, &mut out)?;
        let b = Bytes::from(out);
        self.current.encoded[slot] = Some(b.clone());
        Ok(sent(b))
    }

    /// The current frame (`seq`) predicted from `reference`, a recent frame
    /// that is not the history's newest, for a viewer whose last frame it
    /// is; `None` if it is no longer kept.
    fn predicted_from_recent(
        &mut self,
        seq: u32,
        reference: u32,
    ) -> Result<Option<Sent>, ChannelCodecError> {
        let sent = |bytes: Bytes| Sent {
            bytes,
            form: Prediction::Previous,
            stray: false,
        };
        if let Some((_, b)) = self
            .current
            .from_older
            .iter()
            .find(|(r, _)| *r == reference)
        {
            return Ok(Some(sent(b.clone())));
        }
        let Some((_, q16_ref)) = self.recent.iter().find(|(s, _)| *s == reference) else {
            return Ok(None);
        };
        if self.side.newest_seq() != Some(reference) {
            self.side = Mq16Encoder::new();
            self.side.push(q16_ref)?;
        }
        debug_assert_eq!(self.current.seq, Some(seq));
        let q16 = self.current.q16.clone().expect("set by encode_for");
        let mut out = Vec::new();
        self.side.encode(&q16, Prediction::Previous, &mut out)?;
        let b = Bytes::from(out);
        self.current.from_older.push((reference, b.clone()));
        Ok(Some(sent(b)))
    }

    /// The `q16` frame of a channel frame.
    fn q16_of(&mut self, frame: &Bytes) -> Result<Bytes, ChannelCodecError> {
        let (_, _, flags) =
            frame::header(frame).ok_or(ChannelCodecError::Frame("not an SKW1 frame"))?;
        if flags & crate::wire::mq16::FLAG_MQ16 != 0 {
            return Err(ChannelCodecError::Frame("already mq16"));
        }
        if flags & FLAG_Q16 != 0 {
            return Ok(frame.clone());
        }
        let d = frame::decode(frame).ok_or(ChannelCodecError::Frame("not an SKW1 frame"))?;
        let n = d.positions.len();
        let normals = d.normals.is_some();
        let f = Frame::from_vertices(d.positions, d.normals);
        let mut out = vec![0u8; Encoding::Q16.frame_len(n, normals)];
        frame::encode_q16_hinted(d.seq, &f, &mut out, &mut self.hint)
            .map_err(|_| ChannelCodecError::Frame("a value is not finite"))?;
        Ok(Bytes::from(out))
    }
}

/// The codecs of the channels that have `mq16` viewers. A viewer holds its
/// channel's codec; the registry only remembers it weakly, so the codec
/// goes with the last such viewer.
#[derive(Default)]
pub struct ChannelCodecs {
    codecs: Mutex<HashMap<ChannelKey, Weak<Mutex<ChannelCodec>>>>,
}

impl ChannelCodecs {
    /// The codec of `key`, created if no viewer holds one.
    pub fn get(&self, key: &ChannelKey) -> Arc<Mutex<ChannelCodec>> {
        let mut map = self.codecs.lock().expect("codec registry");
        map.retain(|_, w| w.strong_count() > 0);
        if let Some(c) = map.get(key).and_then(Weak::upgrade) {
            return c;
        }
        let c = Arc::new(Mutex::new(ChannelCodec::default()));
        map.insert(key.clone(), Arc::downgrade(&c));
        c
    }
}
