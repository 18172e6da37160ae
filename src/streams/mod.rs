//! Stream fan-out: a poster's frames reach every viewer of its channel.
//!
//! Behind a small trait so that replicas can later share channels through
//! a distributed engine; the default is in-process. Delivery is
//! **latest-value-wins**: a channel holds only its newest frame, so a slow
//! viewer skips frames instead of queueing them, never slows the poster or
//! other viewers, and memory per channel is one frame.

use std::collections::HashMap;
use std::sync::Mutex;

use bytes::Bytes;
use tokio::sync::watch;

/// A channel: a rig id and a channel name.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ChannelKey {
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

/// Fan-out of encoded frames to channel subscribers.
pub trait FanOut: Send + Sync + 'static {
    /// Replaces the channel's newest frame and wakes its viewers.
    fn publish(&self, key: &ChannelKey, frame: Bytes);
    /// A receiver of the channel's newest frame; it sees the current frame
    /// at once (if there is one) and every later one it keeps up with.
    fn subscribe(&self, key: &ChannelKey) -> watch::Receiver<Latest>;
    /// Forgets the channels of a rig (when the rig is deleted).
    fn drop_rig(&self, rig: &str);
}

/// In-process channels: one `tokio::sync::watch` per channel.
#[derive(Debug, Default)]
pub struct InProcess {
    channels: Mutex<HashMap<ChannelKey, watch::Sender<Latest>>>,
}

impl InProcess {
    fn sender(&self, key: &ChannelKey) -> watch::Sender<Latest> {
        let mut map = self.channels.lock().unwrap_or_else(|e| e.into_inner());
        map.entry(key.clone())
            .or_insert_with(|| watch::channel(None).0)
            .clone()
    }
}

impl FanOut for InProcess {
    fn publish(&self, key: &ChannelKey, frame: Bytes) {
        self.sender(key).send_replace(Some(frame));
    }

    fn subscribe(&self, key: &ChannelKey) -> watch::Receiver<Latest> {
        let mut rx = self.sender(key).subscribe();
        // A viewer that joins mid-stream gets the current frame at once.
        rx.mark_changed();
        rx
    }

    fn drop_rig(&self, rig: &str) {
        let mut map = self.channels.lock().unwrap_or_else(|e| e.into_inner());
        map.retain(|k, _| k.rig != rig);
    }
}
