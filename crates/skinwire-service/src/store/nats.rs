//! `--store nats://HOST:PORT[/BUCKET]`: rigs in NATS JetStream, shared by
//! every replica. The blobs (`source`, `rig.glb`, `centers.bin`) are objects `RIG/KEY` in
//! the object store `BUCKET`; `meta.json` is the value of key `RIG` in the
//! key-value bucket `BUCKET-meta`. The metadata is written last, as on
//! disk, so a rig exists once its key does, and a reader that finds the
//! key finds the objects it names. A DELETE removes the key first.
//!
//! Every replica watches the key-value bucket; [`RigStore::watch`] hands
//! the rig ids that changed to the service, which brings them in line.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex, OnceLock};

use futures_util::StreamExt;
use tokio::io::AsyncReadExt;

use super::contract::{Blob, RigStore, StoreError, valid_key};
use super::snapshot;
use crate::nats::{NatsError, NatsLink};

/// Rigs on NATS JetStream.
pub struct NatsStore {
    link: Arc<NatsLink>,
    /// Set once the buckets are open: at start if NATS answers, else by
    /// the first operation (or the watch task) after it does.
    buckets: Arc<OnceLock<Buckets>>,
    bucket: String,
    changes: Mutex<Option<tokio::sync::mpsc::UnboundedReceiver<String>>>,
    /// See [`ABANDONED_AFTER`].
    abandoned_after: std::time::Duration,
}

/// The object store and the key-value bucket.
#[derive(Clone)]
struct Buckets {
    objects: async_nats::jetstream::object_store::ObjectStore,
    meta: async_nats::jetstream::kv::Store,
}

fn nats_error(op: &'static str, e: impl std::fmt::Display) -> NatsError {
    NatsError::Op {
        op,
        detail: e.to_string(),
    }
}

impl From<NatsError> for StoreError {
    fn from(e: NatsError) -> Self {
        StoreError::Unavailable(e.to_string())
    }
}

/// Opens (creating if needed) the object store `name` and the key-value
/// bucket `name-meta`, once; later calls return the same handles.
fn open_buckets(
    link: &NatsLink,
    cell: &OnceLock<Buckets>,
    name: &str,
) -> Result<Buckets, NatsError> {
    if let Some(b) = cell.get() {
        return Ok(b.clone());
    }
    let js = link.jetstream();
    let name = name.to_owned();
    let opened = link.block("opening the buckets", async move {
        use async_nats::jetstream::object_store;
        let objects = match js.get_object_store(&name).await {
            Ok(o) => o,
            Err(_) => js
                .create_object_store(object_store::Config {
                    bucket: name.clone(),
                    description: Some("skinwire rigs: RIG/source, RIG/rig.glb".into()),
                    storage: async_nats::jetstream::stream::StorageType::File,
                    ..Default::default()
                })
                .await
                .map_err(|e| nats_error("creating the object store", e))?,
        };
        let meta = NatsLink::key_value(&js, &format!("{name}-meta")).await?;
        Ok(Buckets { objects, meta })
    })?;
    Ok(cell.get_or_init(|| opened).clone())
}

impl NatsStore {
    /// The store on the object store `bucket` and the key-value bucket
    /// `bucket-meta` (both created if missing), watching the latter. NATS
    /// need not be up: until it answers, every operation is
    /// [`StoreError::Unavailable`] and [`RigStore::available`] is false,
    /// so the service starts, says so, and fails `/readyz`.
    pub fn open(link: Arc<NatsLink>, bucket: &str) -> Self {
        let name = format!("{}-{bucket}", link.options().prefix);
        let buckets = Arc::new(OnceLock::new());
        if link.connected()
            && let Err(e) = open_buckets(&link, &buckets, &name)
        {
            tracing::warn!(error = %e, "cannot open the NATS buckets yet; retrying");
        }
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let (cell, watcher, bucket_name) = (Arc::clone(&buckets), Arc::clone(&link), name.clone());
        link.spawn(async move {
            // Reconnects resume the watch where it stopped; a watch that
            // ends (the bucket was removed) is retried, and so is opening
            // the buckets while NATS is not there yet.
            loop {
                let meta = match cell.get() {
                    Some(b) => Some(b.meta.clone()),
                    None if watcher.connected() => {
                        let (l, c, n) = (Arc::clone(&watcher), Arc::clone(&cell), bucket_name.clone());
                        // `block` waits on a std channel: not on this runtime's worker.
                        let opened = tokio::task::spawn_blocking(move || open_buckets(&l, &c, &n)).await;
                        match opened {
                            Ok(Ok(b)) => {
                                tracing::info!("NATS buckets open");
                                Some(b.meta)
                            }
                            Ok(Err(e)) => {
                                tracing::warn!(error = %e, "cannot open the NATS buckets; retrying");
                                None
                            }
                            Err(_) => None,
                        }
                    }
                    None => None,
                };
                if let Some(meta) = meta {
                    match meta.watch_all_from_revision(1).await {
                        Ok(mut w) => {
                            while let Some(entry) = w.next().await {
                                match entry {
                                    Ok(e) => {
                                        if tx.send(e.key).is_err() {
                                            return;
                                        }
                                    }
                                    Err(e) => {
                                        tracing::warn!(error = %e, "NATS metadata watch");
                                        break;
                                    }
                                }
                            }
                        }
                        Err(e) => {
                            tracing::warn!(error = %e, "cannot watch the NATS metadata; retrying")
                        }
                    }
                }
                tokio::time::sleep(std::time::Duration::from_millis(500)).await;
            }
        });
        Self {
            link,
            buckets,
            bucket: name,
            changes: Mutex::new(Some(rx)),
            abandoned_after: ABANDONED_AFTER,
        }
    }

    /// The store with blobs without metadata taken as abandoned once older
    /// than `age` rather than [`ABANDONED_AFTER`].
    pub fn abandoned_after(mut self, age: std::time::Duration) -> Self {
        self.abandoned_after = age;
        self
    }

    /// The buckets, opening them if NATS has come up since.
    fn buckets(&self) -> Result<Buckets, StoreError> {
        Ok(open_buckets(&self.link, &self.buckets, &self.bucket)?)
    }

    fn check(rig: &str, key: &str) -> Result<(), StoreError> {
        for k in [rig, key] {
            if !valid_key(k) {
                return Err(StoreError::BadKey(k.to_owned()));
            }
        }
        Ok(())
    }
}

const META: &str = "meta.json";

/// The blobs the service writes before `meta.json`.
/// (`centers.bin` is `rig::centers::BLOB`, which the store does not read.)
const BLOBS: [&str; 3] = ["source", "rig.glb", "centers.bin"];

/// How old the blobs of a rig without metadata must be before a starting
/// replica removes them. An upload writes its blobs and its metadata
/// within seconds (three operations of at most [`crate::nats::OP_TIMEOUT`]
/// each); younger blobs may be another replica's upload in flight, and
/// removing them would lose a rig it is about to acknowledge.
pub const ABANDONED_AFTER: std::time::Duration = std::time::Duration::from_secs(15 * 60);

/// What a snapshot listing of the store's two buckets needs, owned, so
/// that it moves into the link's task.
struct Lister {
    client: async_nats::Client,
    js: async_nats::jetstream::Context,
    name: String,
}

impl Lister {
    fn of(store: &NatsStore) -> Self {
        Self {
            client: store.link.client().clone(),
            js: store.link.jetstream(),
            name: store.bucket.clone(),
        }
    }

    /// The keys of the key-value bucket `name-meta`, as of now.
    async fn keys(&self) -> Result<Vec<String>, NatsError> {
        Ok(self
            .entries(true)
            .await?
            .into_iter()
            .map(|(k, _)| k)
            .collect())
    }

    /// The keys of the key-value bucket `name-meta` and their values (empty
    /// with `headers_only`), as of now, in one pass over the bucket.
    async fn entries(&self, headers_only: bool) -> Result<Vec<(String, bytes::Bytes)>, NatsError> {
        let name = &self.name;
        let prefix = format!("$KV.{name}-meta.");
        let listed = snapshot::last_per_subject(
            &self.client,
            &self.js,
            &format!("KV_{name}-meta"),
            format!("{prefix}>"),
            headers_only,
            "listing rigs",
        )
        .await?;
        Ok(listed
            .into_iter()
            .filter(|m| !snapshot::is_removal(m.headers.as_ref()))
            .filter_map(|m| {
                let key = m.subject.strip_prefix(&prefix)?.to_owned();
                Some((key, m.payload))
            })
            .collect())
    }

    /// The names of the objects in the object store `name` (not deleted),
    /// as of now.
    async fn objects(&self) -> Result<Vec<String>, NatsError> {
        let name = &self.name;
        let listed = snapshot::last_per_subject(
            &self.client,
            &self.js,
            &format!("OBJ_{name}"),
            format!("$O.{name}.M.>"),
            false,
            "listing blobs",
        )
        .await?;
        let mut names = Vec::new();
        for m in listed {
            let info: async_nats::jetstream::object_store::ObjectInfo =
                serde_json::from_slice(&m.payload).map_err(|e| nats_error("listing blobs", e))?;
            if !info.deleted {
                names.push(info.name);
            }
        }
        Ok(names)
    }
}

/// Whether blobs last written at `newest` (Unix seconds, by the writer's
/// clock) are older than `limit` at `now`.
/// Bytes of one piece of a streamed blob.
const BLOB_PIECE: usize = 64 * 1024;

/// The reading end of [`NatsStore::open`]: blocking reads (the service
/// calls it off the reactor) of the pieces the link's task sends.
struct PieceReader {
    rx: tokio::sync::mpsc::Receiver<std::io::Result<Vec<u8>>>,
    piece: Vec<u8>,
    at: usize,
}

impl std::io::Read for PieceReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.at == self.piece.len() {
            match self.rx.blocking_recv() {
                None => return Ok(0),
                Some(Err(e)) => return Err(e),
                Some(Ok(p)) => {
                    self.piece = p;
                    self.at = 0;
                }
            }
        }
        let n = buf.len().min(self.piece.len() - self.at);
        buf[..n].copy_from_slice(&self.piece[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

fn older_than(newest: i64, now: i64, limit: std::time::Duration) -> bool {
    now.saturating_sub(newest) > limit.as_secs() as i64
}

/// How long listing the store may take.
const LIST_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

impl RigStore for NatsStore {
    fn put(&self, rig: &str, key: &str, bytes: &[u8]) -> Result<(), StoreError> {
        Self::check(rig, key)?;
        // Only the blobs `delete` knows by name, so that deleting a rig
        // never has to list the store to find the others.
        if key != META && !BLOBS.contains(&key) {
            return Err(StoreError::BadKey(key.to_owned()));
        }
        let data = bytes::Bytes::copy_from_slice(bytes);
        if key == META {
            let kv = self.buckets()?.meta;
            let rig = rig.to_owned();
            self.link.block("writing metadata", async move {
                kv.put(&rig, data)
                    .await
                    .map_err(|e| nats_error("writing metadata", e))?;
                Ok(())
            })?;
        } else {
            let os = self.buckets()?.objects;
            let name = format!("{rig}/{key}");
            // Chunks must fit a message: 128 KiB unless the server allows less.
            let chunk = (128 << 10).min(
                self.link
                    .client()
                    .server_info()
                    .max_payload
                    .saturating_sub(1024)
                    .max(1024),
            );
            self.link.block("writing a blob", async move {
                let meta = async_nats::jetstream::object_store::ObjectMetadata {
                    name,
                    chunk_size: Some(chunk),
                    ..Default::default()
                };
                os.put(meta, &mut &data[..])
                    .await
                    .map_err(|e| nats_error("writing a blob", e))?;
                Ok(())
            })?;
        }
        Ok(())
    }

    fn get(&self, rig: &str, key: &str) -> Result<Option<Vec<u8>>, StoreError> {
        Self::check(rig, key)?;
        if key == META {
            let kv = self.buckets()?.meta;
            let rig = rig.to_owned();
            return Ok(self.link.block("reading metadata", async move {
                let v = kv
                    .get(&rig)
                    .await
                    .map_err(|e| nats_error("reading metadata", e))?;
                Ok(v.map(|b| b.to_vec()))
            })?);
        }
        let os = self.buckets()?.objects;
        let name = format!("{rig}/{key}");
        Ok(self.link.block("reading a blob", async move {
            use async_nats::jetstream::object_store::GetErrorKind;
            let mut obj = match os.get(name.as_str()).await {
                Ok(o) => o,
                Err(e) if e.kind() == GetErrorKind::NotFound => return Ok(None),
                Err(e) => return Err(nats_error("reading a blob", e)),
            };
            let mut out = Vec::new();
            obj.read_to_end(&mut out)
                .await
                .map_err(|e| nats_error("reading a blob", e))?;
            Ok(Some(out))
        })?)
    }

    /// Streams the blob: a task on the link's runtime reads it piece by
    /// piece into a channel of two pieces, which the reader drains as its
    /// caller asks. A client that reads slowly or never holds two pieces
    /// (128 KiB), not the blob (a 15.6 MB GLB was read whole per request,
    /// +142 MB for eight clients that did not read: issue 24, finding 9).
    fn open(&self, rig: &str, key: &str) -> Result<Option<Blob>, StoreError> {
        if key == META {
            return Ok(self.get(rig, key)?.map(|bytes| Blob {
                len: bytes.len() as u64,
                reader: Box::new(std::io::Cursor::new(bytes)),
            }));
        }
        Self::check(rig, key)?;
        let os = self.buckets()?.objects;
        let name = format!("{rig}/{key}");
        let opened = self.link.block("opening a blob", async move {
            use async_nats::jetstream::object_store::GetErrorKind;
            match os.get(name.as_str()).await {
                Ok(o) => Ok(Some(o)),
                Err(e) if e.kind() == GetErrorKind::NotFound => Ok(None),
                Err(e) => Err(nats_error("reading a blob", e)),
            }
        })?;
        let Some(mut obj) = opened else {
            return Ok(None);
        };
        let len = obj.info().size as u64;
        let (tx, rx) = tokio::sync::mpsc::channel::<std::io::Result<Vec<u8>>>(2);
        self.link.spawn(async move {
            loop {
                let mut piece = vec![0u8; BLOB_PIECE];
                let got = obj.read(&mut piece).await;
                let last = !matches!(got, Ok(n) if n > 0);
                let item = got.map(|n| {
                    piece.truncate(n);
                    piece
                });
                // The reader went away (the client did): stop reading.
                if tx.send(item).await.is_err() || last {
                    return;
                }
            }
        });
        Ok(Some(Blob {
            len,
            reader: Box::new(PieceReader {
                rx,
                piece: Vec::new(),
                at: 0,
            }),
        }))
    }

    fn list(&self) -> Result<Vec<String>, StoreError> {
        self.buckets()?;
        let lister = Lister::of(self);
        // A listing reads every key and object name: its time grows with
        // the store (900 rigs took over 5 s in CI after a NATS restart).
        Ok(self
            .link
            .block_for("listing rigs", LIST_TIMEOUT, async move {
                let mut ids: BTreeSet<String> = lister.keys().await?.into_iter().collect();
                // Objects without metadata: an upload in flight, or one
                // that never completed (see `abandoned`).
                ids.extend(
                    lister
                        .objects()
                        .await?
                        .into_iter()
                        .filter_map(|o| o.split_once('/').map(|(rig, _)| rig.to_owned())),
                );
                Ok(ids.into_iter().filter(|id| valid_key(id)).collect())
            })?)
    }

    fn list_meta(&self) -> Result<Vec<super::contract::ListedRig>, StoreError> {
        self.buckets()?;
        let lister = Lister::of(self);
        // The metadata bucket only, values included: one message a rig, no
        // object listing (blobs without metadata are swept later, from
        // `list`).
        Ok(self
            .link
            .block_for("listing rigs", LIST_TIMEOUT, async move {
                Ok(lister
                    .entries(false)
                    .await?
                    .into_iter()
                    .filter(|(id, _)| valid_key(id))
                    .map(|(id, meta)| (id, Some(meta.to_vec())))
                    .collect())
            })?)
    }

    fn delete(&self, rig: &str) -> Result<(), StoreError> {
        Self::check(rig, META)?;
        let Buckets {
            objects: os,
            meta: kv,
        } = self.buckets()?;
        let rig = rig.to_owned();
        Ok(self.link.block("deleting a rig", async move {
            // The key first: from then on the rig does not exist for anyone.
            kv.purge(&rig)
                .await
                .map_err(|e| nats_error("deleting metadata", e))?;
            // The blobs the service writes, by name: listing the objects to
            // find others would read the whole store (object names are not
            // filtered by prefix on the server), and there are no others
            // (`put` refuses keys outside `BLOBS` and `meta.json`).
            for n in BLOBS.iter().map(|b| format!("{rig}/{b}")) {
                use async_nats::jetstream::object_store::DeleteErrorKind;
                match os.delete(n.as_str()).await {
                    Ok(()) => {}
                    Err(e) if e.kind() == DeleteErrorKind::NotFound => {}
                    Err(e) => return Err(nats_error("deleting a blob", e)),
                }
            }
            Ok(())
        })?)
    }

    fn abandoned(&self, rig: &str) -> Result<bool, StoreError> {
        Self::check(rig, META)?;
        let os = self.buckets()?.objects;
        let prefix = format!("{rig}/");
        let limit = self.abandoned_after;
        let newest = self.link.block("reading blob times", async move {
            use async_nats::jetstream::object_store::InfoErrorKind;
            let mut newest: Option<i64> = None;
            for b in BLOBS {
                match os.info(format!("{prefix}{b}")).await {
                    Ok(info) if info.deleted => {}
                    // A blob without a time cannot be dated: never old.
                    Ok(info) => {
                        let t = info.modified.map_or(i64::MAX, |m| m.unix_timestamp());
                        newest = Some(newest.map_or(t, |n| n.max(t)));
                    }
                    Err(e) if e.kind() == InfoErrorKind::NotFound => {}
                    Err(e) => return Err(nats_error("reading blob times", e)),
                }
            }
            Ok(newest)
        })?;
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs() as i64);
        Ok(newest.is_none_or(|t| older_than(t, now, limit)))
    }

    fn describe(&self) -> String {
        format!(
            "NATS {} (objects {}, metadata {}-meta)",
            self.link.options().url,
            self.bucket,
            self.bucket
        )
    }

    fn watch(&self) -> Option<tokio::sync::mpsc::UnboundedReceiver<String>> {
        self.changes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
    }

    fn shared(&self) -> bool {
        true
    }

    fn available(&self) -> bool {
        // Never blocks (readyz asks on the reactor): the watch task opens
        // the buckets within half a second of NATS answering.
        self.link.connected() && self.buckets.get().is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blobs_are_abandoned_only_past_the_age() {
        let limit = std::time::Duration::from_secs(900);
        assert!(!older_than(1_000, 1_000, limit), "just written");
        assert!(!older_than(1_000, 1_900, limit), "exactly the age");
        assert!(older_than(1_000, 1_901, limit), "a second past it");
        assert!(
            !older_than(2_000, 1_000, limit),
            "written ahead of this clock"
        );
        assert!(!older_than(i64::MAX, 1_000, limit), "undated");
    }
}
