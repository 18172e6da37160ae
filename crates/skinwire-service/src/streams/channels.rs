//! Channels: the [`FanOut`] contract (join as a poster, publish, subscribe,
//! leave) and [`InProcess`], a latest-value-wins `watch` per channel.

use std::collections::HashMap;
use std::sync::Mutex;

use bytes::Bytes;
use tokio::sync::watch;

/// A channel: a rig id and a channel name, in the namespace (the tenant)
/// the rig belongs to.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ChannelKey {
    /// Whose rig it is: a replica that makes the channel's frames looks
    /// the rig up as this tenant's.
    pub tenant: String,
    /// The rig.
    pub rig: String,
    /// The channel name.
    pub name: String,
}

/// Channel names: 1–64 characters of letters, digits, `-`, `_`, `.`.
pub fn valid_channel_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

/// The newest frame of a channel (an encoded `SKW1` frame), if any.
pub type Latest = Option<Bytes>;

/// Why a channel cannot be joined.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FanOutError {
    /// The rig already has its most channels open.
    #[error("rig {rig} has {max} channels open, its limit; close one or reuse a name")]
    RigChannels {
        /// The rig.
        rig: String,
        /// The limit.
        max: usize,
    },
    /// The server already has its most channels open.
    #[error("the server has {max} channels open, its limit")]
    Channels {
        /// The limit.
        max: usize,
    },
}

/// Fan-out of encoded frames to channel subscribers.
///
/// A channel is open while a poster is on it: a poster joins with
/// [`FanOut::join`], within the limits. A viewer subscribes with
/// [`FanOut::subscribe`] to a name whether or not a poster is there yet:
/// it waits for one without opening the channel, so viewers never count
/// against the limits (they are bounded by the WebSocket sessions a
/// tenant and the server may have). Each calls [`FanOut::leave`] when
/// done; the last to leave frees the name and its frame.
pub trait FanOut: Send + Sync + 'static {
    /// Counts a poster on the channel, creating it within the limits.
    fn join(&self, key: &ChannelKey) -> Result<(), FanOutError>;
    /// Replaces the channel's newest frame and wakes its viewers.
    fn publish(&self, key: &ChannelKey, frame: Bytes);
    /// A receiver of the channel's newest frame; it sees the current frame
    /// at once (if there is one) and every later one it keeps up with. A
    /// name without a poster is waited on, not opened.
    fn subscribe(&self, key: &ChannelKey) -> Result<watch::Receiver<Latest>, FanOutError>;
    /// A poster (`poster: true`) or a viewer (whose receiver is dropped)
    /// has left; frees the channel when no one is on it.
    fn leave(&self, key: &ChannelKey, poster: bool);
    /// Forgets the channels of a rig (when the rig is deleted).
    fn drop_rig(&self, rig: &str);
    /// Channels open (with a poster).
    fn channel_count(&self) -> usize;
    /// Whether channels span replicas, so that a poster should hand each
    /// frame's recipe to [`FanOut::publish_recipe`] too.
    fn spans_replicas(&self) -> bool {
        false
    }
    /// Sends the recipe of the frame just published ([`crate::wire::recipe`])
    /// to the channel's other replicas, which make the frame themselves.
    fn publish_recipe(&self, _key: &ChannelKey, _recipe: Bytes) {}
}

/// Makes a channel frame from a recipe another replica sent: implemented
/// by the service (which has the rigs and the core), handed to a fan-out
/// that spans replicas. `None` when it cannot (the rig is gone, the
/// recipe does not fit it, the replica is at its compute limit): the
/// channel's viewers here skip that frame.
pub trait Relay: Send + Sync + 'static {
    /// The frame of `recipe` for channel `key`.
    fn render(
        &self,
        key: &ChannelKey,
        recipe: Bytes,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = Option<Bytes>> + Send>>;
}

/// Channels one rig and the whole server may have open at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelLimits {
    /// Per rig.
    pub per_rig: usize,
    /// In all.
    pub total: usize,
}

impl Default for ChannelLimits {
    /// 64 per rig, 4,096 in all: each holds one frame (up to a few MB on
    /// a large rig) while anyone is on it.
    fn default() -> Self {
        Self {
            per_rig: 64,
            total: 4096,
        }
    }
}

#[derive(Debug)]
struct Entry {
    tx: watch::Sender<Latest>,
    posters: usize,
}

/// In-process channels: one `tokio::sync::watch` per channel.
#[derive(Debug, Default)]
pub struct InProcess {
    channels: Mutex<HashMap<ChannelKey, Entry>>,
    limits: ChannelLimits,
}

impl InProcess {
    /// Channels under `limits`.
    pub fn with_limits(limits: ChannelLimits) -> Self {
        Self {
            channels: Mutex::default(),
            limits,
        }
    }

    /// Whether the channel is open here (someone is on it).
    pub fn is_open(&self, key: &ChannelKey) -> bool {
        self.channels
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .contains_key(key)
    }

    /// Runs `f` on the channel's entry, making one if there is none. With
    /// `poster`, a channel that has no poster yet (none, or only viewers
    /// waiting) opens within the limits: viewers alone never count, so
    /// viewers on made-up names cannot take a poster's place.
    fn entry<T>(
        &self,
        key: &ChannelKey,
        poster: bool,
        f: impl FnOnce(&mut Entry) -> T,
    ) -> Result<T, FanOutError> {
        let mut map = self.channels.lock().unwrap_or_else(|e| e.into_inner());
        let opening = poster && map.get(key).is_none_or(|e| e.posters == 0);
        if opening {
            let open = map.values().filter(|e| e.posters > 0).count();
            if open >= self.limits.total {
                return Err(FanOutError::Channels {
                    max: self.limits.total,
                });
            }
            let of_rig = map
                .iter()
                .filter(|(k, e)| e.posters > 0 && k.rig == key.rig)
                .count();
            if of_rig >= self.limits.per_rig {
                return Err(FanOutError::RigChannels {
                    rig: key.rig.clone(),
                    max: self.limits.per_rig,
                });
            }
        }
        let e = map.entry(key.clone()).or_insert_with(|| Entry {
            tx: watch::channel(None).0,
            posters: 0,
        });
        Ok(f(e))
    }
}

impl FanOut for InProcess {
    fn join(&self, key: &ChannelKey) -> Result<(), FanOutError> {
        self.entry(key, true, |e| e.posters += 1)
    }

    fn publish(&self, key: &ChannelKey, frame: Bytes) {
        let map = self.channels.lock().unwrap_or_else(|e| e.into_inner());
        // Only a joined poster publishes; a channel freed under it (its rig
        // deleted) takes no frame.
        if let Some(e) = map.get(key) {
            e.tx.send_replace(Some(frame));
        }
    }

    fn subscribe(&self, key: &ChannelKey) -> Result<watch::Receiver<Latest>, FanOutError> {
        let mut rx = self.entry(key, false, |e| e.tx.subscribe())?;
        // A viewer that joins mid-stream gets the current frame at once.
        rx.mark_changed();
        Ok(rx)
    }

    fn leave(&self, key: &ChannelKey, poster: bool) {
        let mut map = self.channels.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(e) = map.get_mut(key) {
            if poster {
                e.posters = e.posters.saturating_sub(1);
            }
            if e.posters == 0 && e.tx.receiver_count() == 0 {
                map.remove(key);
            }
        }
    }

    fn drop_rig(&self, rig: &str) {
        let mut map = self.channels.lock().unwrap_or_else(|e| e.into_inner());
        map.retain(|k, _| k.rig != rig);
    }

    fn channel_count(&self) -> usize {
        self.channels
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .filter(|e| e.posters > 0)
            .count()
    }
}
