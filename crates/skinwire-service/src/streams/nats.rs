//! `--fanout nats://…`: channels that span replicas. Each replica keeps
//! its own in-process channels for its own posters and viewers (so
//! latest-wins and a stuck viewer stay local), and while a channel is open
//! here it is subscribed to the channel's NATS subject:
//! `PREFIX.ch.RIG.HEX(NAME)` (hex, because a channel name may contain
//! `.`, NATS's token separator).
//!
//! **Poses travel, not frames** (measured against frames, see
//! ARCHITECTURE.md): the poster's replica publishes each frame's recipe
//! ([`crate::wire::recipe`]: the pose as deformed, the method, the
//! encoding and its `q16` state), a few hundred bytes to a few KB, and
//! every other replica with the channel open makes the frame with the
//! same core for its own viewers, bit for bit the poster's ([`Relay`]).
//! A replica that falls behind renders only the newest recipe it has
//! (latest wins across replicas too). Messages carry the sender's replica
//! id, and a replica ignores its own.

use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use std::sync::OnceLock;

use bytes::Bytes;
use futures_util::{FutureExt, StreamExt};
use tokio::sync::watch;

use super::channels::{ChannelKey, FanOut, FanOutError, InProcess, Latest, Relay};
use crate::nats::NatsLink;

const REPLICA: &str = "Skinwire-Replica";
/// Room left in a message for its headers.
const HEADER_ROOM: usize = 512;
/// Recipes queued for NATS before newer ones are dropped (and counted).
const QUEUE: usize = 64;

struct Sub {
    users: usize,
    task: tokio::task::AbortHandle,
    /// The channel's subject, made once (a publish clones it, no format).
    subject: async_nats::Subject,
}

/// Channels on NATS core subjects, over in-process channels.
pub struct NatsFanOut {
    local: Arc<InProcess>,
    link: Arc<NatsLink>,
    replica: String,
    subs: Mutex<HashMap<ChannelKey, Sub>>,
    outbox: tokio::sync::mpsc::Sender<(async_nats::Subject, Bytes)>,
    /// Makes frames from other replicas' recipes; set once the service
    /// exists ([`NatsFanOut::set_relay`]).
    relay: Arc<OnceLock<Arc<dyn Relay>>>,
}

/// The largest recipe a message takes: the server's `max_payload` less
/// room for the headers.
fn payload_limit(client: &async_nats::Client) -> usize {
    client.max_payload().saturating_sub(HEADER_ROOM)
}

/// The bytes of a header block on the wire: `NATS/1.0\r\n`, a
/// `name: value\r\n` line per header, and the closing `\r\n`.
pub fn header_block_len(h: &async_nats::HeaderMap) -> usize {
    let lines: usize = h
        .iter()
        .map(|(k, vs)| {
            vs.iter()
                .map(|v| AsRef::<str>::as_ref(k).len() + 2 + v.as_str().len() + 2)
                .sum::<usize>()
        })
        .sum();
    10 + lines + 2
}

fn hex(s: &str) -> String {
    s.bytes().map(|b| format!("{b:02x}")).collect()
}

impl NatsFanOut {
    /// Channels under `local`'s limits, spanning replicas through `link`.
    pub fn new(local: InProcess, link: Arc<NatsLink>) -> Self {
        let (outbox, mut rx) = tokio::sync::mpsc::channel::<(async_nats::Subject, Bytes)>(QUEUE);
        let replica = uuid::Uuid::new_v4().simple().to_string();
        let client = link.client().clone();
        let counters = Arc::clone(&link.counters);
        let me = replica.clone();
        // One task publishes, so recipes leave in the order they were made.
        link.spawn(async move {
            while let Some((subject, recipe)) = rx.recv().await {
                // A recipe over the server's limit (a skeleton of many
                // thousand joints on a NATS with a small max_payload) is
                // dropped and counted, never sent in part.
                if recipe.len() > payload_limit(&client) {
                    counters.dropped.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let mut h = async_nats::HeaderMap::new();
                h.insert(REPLICA, me.as_str());
                let bytes = recipe.len() + header_block_len(&h);
                if client
                    .publish_with_headers(subject, h, recipe)
                    .await
                    .is_err()
                {
                    counters.dropped.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                counters.published_messages.fetch_add(1, Ordering::Relaxed);
                counters
                    .published_bytes
                    .fetch_add(bytes as u64, Ordering::Relaxed);
            }
        });
        Self {
            local: Arc::new(local),
            link,
            replica,
            subs: Mutex::new(HashMap::new()),
            outbox,
            relay: Arc::new(OnceLock::new()),
        }
    }

    /// Sets what makes frames from other replicas' recipes (once; later
    /// calls are ignored). Until it is set, recipes are skipped.
    pub fn set_relay(&self, relay: Arc<dyn Relay>) {
        let _ = self.relay.set(relay);
    }

    fn subject(&self, key: &ChannelKey) -> async_nats::Subject {
        let prefix = &self.link.options().prefix;
        format!("{prefix}.ch.{}.{}", key.rig, hex(&key.name)).into()
    }

    /// The largest recipe a message takes (bytes).
    pub fn max_recipe(&self) -> usize {
        payload_limit(self.link.client())
    }

    /// Counts a user of the channel's subscription, subscribing if first.
    fn hold(&self, key: &ChannelKey) {
        let mut subs = self.subs.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = subs.get_mut(key) {
            s.users += 1;
            return;
        }
        let client = self.link.client().clone();
        let subject = self.subject(key);
        let local = Arc::clone(&self.local);
        let me = self.replica.clone();
        let key2 = key.clone();
        let relay = Arc::clone(&self.relay);
        let task = self.link.spawn({
            let subject = subject.clone();
            async move {
                let mut sub = match client.subscribe(subject.clone()).await {
                    Ok(s) => s,
                    Err(e) => {
                        tracing::warn!(subject = %subject, error = %e, "cannot subscribe to a channel on NATS");
                        return;
                    }
                };
                let foreign = |m: &async_nats::Message| {
                    m.headers
                        .as_ref()
                        .and_then(|h| h.get(REPLICA))
                        .is_some_and(|v| v.as_str() != me.as_str())
                };
                while let Some(msg) = sub.next().await {
                    // Latest wins: of the recipes already here, only the
                    // newest from another replica is rendered.
                    let mut newest = foreign(&msg).then_some(msg);
                    while let Some(Some(m)) = sub.next().now_or_never() {
                        if foreign(&m) {
                            newest = Some(m);
                        }
                    }
                    let (Some(msg), Some(relay)) = (newest, relay.get()) else {
                        continue;
                    };
                    if let Some(frame) = relay.render(&key2, msg.payload).await {
                        local.publish(&key2, frame);
                    }
                }
            }
        });
        subs.insert(
            key.clone(),
            Sub {
                users: 1,
                task,
                subject,
            },
        );
    }

    fn release(&self, key: &ChannelKey) {
        let mut subs = self.subs.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(s) = subs.get_mut(key) {
            s.users = s.users.saturating_sub(1);
            if s.users == 0 {
                s.task.abort();
                subs.remove(key);
            }
        }
    }
}

impl FanOut for NatsFanOut {
    fn join(&self, key: &ChannelKey) -> Result<(), FanOutError> {
        self.local.join(key)?;
        self.hold(key);
        Ok(())
    }

    fn publish(&self, key: &ChannelKey, frame: Bytes) {
        self.local.publish(key, frame);
    }

    fn spans_replicas(&self) -> bool {
        true
    }

    fn publish_recipe(&self, key: &ChannelKey, recipe: Bytes) {
        // A poster has joined, so its channel is held; one freed under it
        // (its rig deleted) takes no recipe, as in process.
        let subject = match self.subs.lock().unwrap_or_else(|e| e.into_inner()).get(key) {
            Some(s) => s.subject.clone(),
            None => return,
        };
        if self.outbox.try_send((subject, recipe)).is_err() {
            self.link.counters.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn subscribe(&self, key: &ChannelKey) -> Result<watch::Receiver<Latest>, FanOutError> {
        let rx = self.local.subscribe(key)?;
        self.hold(key);
        Ok(rx)
    }

    fn leave(&self, key: &ChannelKey, poster: bool) {
        self.local.leave(key, poster);
        self.release(key);
    }

    fn drop_rig(&self, rig: &str) {
        self.local.drop_rig(rig);
        let mut subs = self.subs.lock().unwrap_or_else(|e| e.into_inner());
        subs.retain(|k, s| {
            if k.rig == rig {
                s.task.abort();
            }
            k.rig != rig
        });
    }

    fn channel_count(&self) -> usize {
        self.local.channel_count()
    }
}
