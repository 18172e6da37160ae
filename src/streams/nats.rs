//! `--fanout nats://…`: channels that span replicas. Each replica keeps
//! its own in-process channels for its own posters and viewers (so
//! latest-wins and a stuck viewer stay local), and while a channel is open
//! here it is subscribed to the channel's NATS subject:
//! `PREFIX.ch.RIG.HEX(NAME)` (hex, because a channel name may contain
//! `.`, NATS's token separator).
//!
//! **Frames travel, not poses**: the poster's replica deforms once and
//! publishes the encoded frame; the others hand it to their viewers. A
//! frame over the server's `max_payload` (1 MiB by default) travels in
//! parts (headers `Skinwire-Frame`, `Skinwire-Part: i/n`), reassembled
//! at the receiver; a frame whose parts do not all arrive before the next
//! frame's is dropped (latest wins). Messages carry the sender's replica
//! id, and a replica ignores its own.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use bytes::{Bytes, BytesMut};
use futures_util::StreamExt;
use tokio::sync::watch;

use super::{ChannelKey, FanOut, FanOutError, InProcess, Latest};
use crate::nats::NatsLink;

const REPLICA: &str = "Skinwire-Replica";
const FRAME: &str = "Skinwire-Frame";
const PART: &str = "Skinwire-Part";
/// Room left in a message for its headers.
const HEADER_ROOM: usize = 512;
/// Frames queued for NATS before newer ones are dropped (and counted).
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
}

/// The largest part a frame travels in: the server's `max_payload` less
/// room for the headers.
fn part_limit(client: &async_nats::Client) -> usize {
    client.max_payload().saturating_sub(HEADER_ROOM).max(4096)
}

/// The bytes of a header block on the wire: `NATS/1.0\r\n`, a
/// `name: value\r\n` line per header, and the closing `\r\n`.
fn header_block_len(h: &async_nats::HeaderMap) -> usize {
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
        let frames = Arc::new(AtomicU64::new(0));
        let numbering = Arc::clone(&frames);
        // One task publishes, so frames leave in the order they were made.
        link.spawn(async move {
            while let Some((subject, frame)) = rx.recv().await {
                // The server's limit, known once connected (NATS may come
                // up after skinwire does).
                let max_part = part_limit(&client);
                let id = numbering.fetch_add(1, Ordering::Relaxed).to_string();
                let parts = frame.len().div_ceil(max_part).max(1);
                for i in 0..parts {
                    let mut h = async_nats::HeaderMap::new();
                    h.insert(REPLICA, me.as_str());
                    h.insert(FRAME, id.as_str());
                    h.insert(PART, format!("{i}/{parts}").as_str());
                    let body = frame.slice(i * max_part..((i + 1) * max_part).min(frame.len()));
                    let bytes = body.len() + header_block_len(&h);
                    if client
                        .publish_with_headers(subject.clone(), h, body)
                        .await
                        .is_err()
                    {
                        counters.dropped.fetch_add(1, Ordering::Relaxed);
                        break;
                    }
                    counters.published_messages.fetch_add(1, Ordering::Relaxed);
                    counters
                        .published_bytes
                        .fetch_add(bytes as u64, Ordering::Relaxed);
                }
            }
        });
        Self {
            local: Arc::new(local),
            link,
            replica,
            subs: Mutex::new(HashMap::new()),
            outbox,
        }
    }

    fn subject(&self, key: &ChannelKey) -> async_nats::Subject {
        let prefix = &self.link.options().prefix;
        format!("{prefix}.ch.{}.{}", key.rig, hex(&key.name)).into()
    }

    /// The largest part a frame travels in (bytes).
    pub fn max_part(&self) -> usize {
        part_limit(self.link.client())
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
        let counters = Arc::clone(&self.link.counters);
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
                // The frame being reassembled: its id, its parts.
                let mut building: Option<(String, Vec<Option<Bytes>>)> = None;
                while let Some(msg) = sub.next().await {
                    let Some(h) = msg.headers.as_ref() else { continue };
                    if h.get(REPLICA).map(|v| v.as_str()) == Some(me.as_str()) {
                        continue;
                    }
                    let (Some(id), Some(part)) = (h.get(FRAME), h.get(PART)) else { continue };
                    let Some((i, n)) = part
                        .as_str()
                        .split_once('/')
                        .and_then(|(i, n)| Some((i.parse::<usize>().ok()?, n.parse::<usize>().ok()?)))
                    else {
                        continue;
                    };
                    if n == 0 || i >= n || n > 4096 {
                        continue;
                    }
                    if n == 1 {
                        local.publish(&key2, msg.payload);
                        continue;
                    }
                    let fresh = !matches!(&building, Some((b, parts)) if b == id.as_str() && parts.len() == n);
                    if fresh {
                        if building.is_some() {
                            counters.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                        building = Some((id.as_str().to_owned(), vec![None; n]));
                    }
                    let (_, parts) = building.as_mut().expect("set above");
                    parts[i] = Some(msg.payload);
                    if parts.iter().all(Option::is_some) {
                        let mut whole = BytesMut::new();
                        for p in parts.iter().flatten() {
                            whole.extend_from_slice(p);
                        }
                        building = None;
                        local.publish(&key2, whole.freeze());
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
        self.local.publish(key, frame.clone());
        // A poster has joined, so its channel is held; one freed under it
        // (its rig deleted) takes no frame, as in process.
        let subject = match self.subs.lock().unwrap_or_else(|e| e.into_inner()).get(key) {
            Some(s) => s.subject.clone(),
            None => return,
        };
        if self.outbox.try_send((subject, frame)).is_err() {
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
