//! `mq16` for a channel's viewers, encoded once per channel and form.
//!
//! A channel carries its poster's frames (`f32` or `q16`). Viewers that
//! watch with `?encoding=mq16` share one [`ChannelCodec`] per channel: it
//! turns each frame into `q16` (an `f32` frame over a sticky box, a `q16`
//! frame as it is) and encodes the forms viewers ask for, each at most once
//! per frame: a key frame, or a frame predicted from the previous one or
//! from the two previous. Each viewer asks for the form its own last
//! frames allow (it may have skipped frames, or just joined), so every
//! frame it is sent decodes at once, and the work does not grow with the
//! number of viewers who keep up.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};

use bytes::Bytes;

use crate::skin::Frame;
use crate::streams::ChannelKey;
use crate::wire::frame::{self, Encoding, FLAG_Q16, Q16Hint};
use crate::wire::mq16::{Mq16Encoder, Prediction};

/// The forms of one frame, encoded on demand.
#[derive(Default)]
struct Forms {
    seq: Option<u32>,
    q16: Option<Bytes>,
    encoded: [Option<Bytes>; 3],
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
        let seq = seq_of(frame).ok_or(ChannelCodecError::Frame("too short"))?;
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
                if let Some(q16) = self.current.q16.take()
                    && !self.encoder.commit()
                {
                    self.encoder.push(&q16)?;
                }
                let q16 = self.q16_of(frame)?;
                self.current = Forms {
                    seq: Some(seq),
                    q16: Some(q16),
                    encoded: Default::default(),
                };
            }
        }
        let has = |s: u32| held.contains(&s);
        let wanted = match (has(seq.wrapping_sub(1)), has(seq.wrapping_sub(2))) {
            (true, true) => Prediction::Linear,
            (true, false) => Prediction::Previous,
            _ => Prediction::Key,
        };
        // The encoder's history may lack what the viewer holds (frames no
        // viewer was sent are never pushed): fall back to what it has.
        let form = [wanted, Prediction::Previous, Prediction::Key]
            .into_iter()
            .filter(|p| p.history() <= wanted.history())
            .find(|p| self.encoder_follows(seq, *p) && self.encoder.can_predict(*p))
            .unwrap_or(Prediction::Key);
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

    /// Whether the history ends right before `seq` (prediction needs it).
    fn encoder_follows(&self, seq: u32, p: Prediction) -> bool {
        p == Prediction::Key || self.encoder.newest_seq() == Some(seq.wrapping_sub(1))
    }

    /// The `q16` frame of a channel frame.
    fn q16_of(&mut self, frame: &Bytes) -> Result<Bytes, ChannelCodecError> {
        let flags = flags_of(frame).ok_or(ChannelCodecError::Frame("too short"))?;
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

fn seq_of(f: &[u8]) -> Option<u32> {
    (f.len() >= 16).then(|| u32::from_le_bytes([f[4], f[5], f[6], f[7]]))
}

fn flags_of(f: &[u8]) -> Option<u32> {
    (f.len() >= 16).then(|| u32::from_le_bytes([f[12], f[13], f[14], f[15]]))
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
