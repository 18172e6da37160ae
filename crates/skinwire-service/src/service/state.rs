//! Shared state: configuration, the store, the fan-out, the registry of
//! rigs (with the decoded-rig memory budget), and the compute gate.
//!
//! The gate jobs pass is [`super::gate`], the registry of rigs
//! [`super::registry`], the configuration [`super::config`].

use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, RwLock};

use tokio::sync::{Semaphore, watch};
use tokio_util::sync::CancellationToken;

use super::metrics::Metrics;
use super::pool::WorkspacePool;
use super::problem::Problem;
use crate::rig::{Rig, import_stored};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::store::RigStore;
use crate::streams::FanOut;

use super::config::{ServiceConfig, kib};
use super::registry::{LoadedRig, RigEntry, RigMeta, RigRegistry};

/// The state every handler shares.
#[derive(Clone)]
pub struct AppState(pub Arc<Inner>);

/// What `AppState` points to.
pub struct Inner {
    /// Configuration.
    pub config: ServiceConfig,
    /// Durable rig storage.
    pub store: Arc<dyn RigStore>,
    /// Stream fan-out.
    pub fanout: Arc<dyn FanOut>,
    /// The `mq16` encoders of channels with `mq16` viewers.
    pub channel_codecs: super::channel_codec::ChannelCodecs,
    /// Rigs this replica is storing and registering right now, which the
    /// store's change feed must not register a second time (`resync`).
    pub local_writes: Mutex<std::collections::HashSet<String>>,
    /// Held by [`AppState::resync`]: one rig brought in line at a time.
    pub(super) resyncing: Mutex<()>,
    /// Metrics.
    pub metrics: Arc<Metrics>,
    /// The rigs.
    pub rigs: RigRegistry,
    pub(super) compute: Arc<Semaphore>,
    /// One permit per running long job (`max_long_jobs`).
    pub(super) long_jobs: Arc<Semaphore>,
    /// Each tenant's long-job places.
    pub(super) tenant_long_jobs: Mutex<HashMap<super::tenant::Tenant, Arc<Semaphore>>>,
    /// One permit per WebSocket session (`max_websockets`).
    pub(super) websockets: Arc<Semaphore>,
    /// What each tenant holds while connected (WebSockets, channels).
    pub usage: Arc<super::tenant::Usage>,
    /// The upload budget in KiB permits (`max_upload_in_flight`).
    pub(super) uploads: Arc<Semaphore>,
    /// The last error listing the store, while it cannot be listed.
    pub(super) store_error: Mutex<Option<String>>,
    pub(super) ready: watch::Sender<bool>,
    /// Cancelled at shutdown: streams close with 1001.
    pub shutdown: CancellationToken,
    /// Open WebSocket sessions, so shutdown can wait for their close frames
    /// (hyper does not track upgraded connections).
    pub sessions: tokio_util::task::TaskTracker,
}

impl std::ops::Deref for AppState {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

impl AppState {
    /// State over a store and a fan-out. Call [`AppState::load`] (or
    /// [`AppState::load_in_background`]) before serving `/v1`.
    pub fn new(config: ServiceConfig, store: Arc<dyn RigStore>, fanout: Arc<dyn FanOut>) -> Self {
        let inflight = config.max_inflight.max(1);
        let config_upload_budget = config.max_upload_in_flight;
        let websockets = config.max_websockets.max(1);
        let long_jobs = config.max_long_jobs.max(1);
        Self(Arc::new(Inner {
            config,
            store,
            fanout,
            channel_codecs: Default::default(),
            local_writes: Default::default(),
            resyncing: Default::default(),
            metrics: Arc::new(Metrics::new()),
            rigs: RigRegistry::default(),
            compute: Arc::new(Semaphore::new(inflight)),
            long_jobs: Arc::new(Semaphore::new(long_jobs)),
            tenant_long_jobs: Default::default(),
            websockets: Arc::new(Semaphore::new(websockets)),
            usage: Default::default(),
            uploads: Arc::new(Semaphore::new(kib(config_upload_budget))),
            store_error: Mutex::new(None),
            ready: watch::channel(false).0,
            shutdown: CancellationToken::new(),
            sessions: tokio_util::task::TaskTracker::new(),
        }))
    }

    /// Threading for one frame, from `parallel_frames`.
    pub fn deform_options(&self) -> crate::skin::DeformOptions {
        crate::skin::DeformOptions {
            threads: if self.config.parallel_frames {
                crate::skin::Threads::Auto
            } else {
                crate::skin::Threads::Single
            },
            ..Default::default()
        }
    }

    /// Whether the store has been loaded.
    pub fn is_ready(&self) -> bool {
        *self.ready.borrow()
    }

    /// Waits until the store is loaded; 503 at once while it cannot be
    /// listed (an empty registry then is not the store's content).
    pub async fn wait_ready(&self) -> Result<(), Problem> {
        let mut rx = self.ready.subscribe();
        loop {
            if *rx.borrow_and_update() {
                return Ok(());
            }
            if let Some(e) = self.store_error() {
                return Err(Problem::unavailable(
                    "not-ready",
                    "Not ready",
                    format!("the store cannot be listed ({e}); retrying"),
                    2,
                ));
            }
            // Woken by readiness, or checked again for a listing error.
            let _ = tokio::time::timeout(std::time::Duration::from_millis(200), rx.changed()).await;
        }
    }

    /// Registers every rig of the store from its metadata alone: a rig is
    /// decoded at its first use ([`AppState::loaded`]), so start-up reads
    /// one `meta.json` a rig and its time does not grow with the rigs'
    /// sizes (the replica or process that stored a rig checked it then).
    /// An entry whose metadata is unreadable, or names another rig, is
    /// skipped with a logged error; it is never served and never fatal. A
    /// rig whose source no longer decodes answers its uses with 500
    /// `rig-unreadable`. Returns (registered, skipped), or `None` when the
    /// store cannot even be listed: then the service stays not ready
    /// (`/readyz` 503 with the reason) rather than serve an empty store as
    /// if it were the real one.
    pub async fn load(&self) -> Option<(usize, usize)> {
        let this = self.clone();
        let loaded = tokio::task::spawn_blocking(move || {
            // The watch's changes wait until the listing is registered, then
            // apply in order over it: a rig deleted during the listing is
            // unregistered after it, not registered again by it.
            let _one = this.resyncing.lock().unwrap_or_else(|p| p.into_inner());
            let listed = match this.store.list_meta() {
                Ok(listed) => listed,
                Err(e) => {
                    tracing::error!(error = %e, "cannot list the store; not ready");
                    *this.store_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
                    return None;
                }
            };
            let (mut ok, mut bad) = (0, 0);
            for (id, meta) in listed {
                // meta.json is written last, just before the 201: a rig
                // without one was never acknowledged (see `sweep_incomplete`).
                let Some(meta) = meta else {
                    // The listing may be older than an upload of this
                    // process that has finished since: look again, now.
                    if this.rigs.get(&id).is_none()
                        && matches!(this.store.get(&id, "meta.json"), Ok(None))
                    {
                        this.sweep_incomplete(&id);
                    }
                    continue;
                };
                match this.register_stored(&id, &meta) {
                    Ok(()) => ok += 1,
                    Err(e) => {
                        bad += 1;
                        tracing::error!(rig = %id, error = %e, "skipping a stored rig that cannot be loaded");
                    }
                }
            }
            Some((ok, bad))
        })
        .await
        .ok()
        .flatten();
        if loaded.is_some() {
            *self.store_error.lock().unwrap_or_else(|p| p.into_inner()) = None;
            self.metrics.rigs_stored.set(self.rigs.len() as i64);
            self.ready.send_replace(true);
            if self.store.shared() {
                self.sweep_in_background();
            }
        }
        loaded
    }

    /// On a shared store, whose metadata listing leaves out rigs with blobs
    /// but no metadata: finds those after the service is ready (the full
    /// listing reads every object's name, so it grows with the store) and
    /// removes the abandoned ones.
    fn sweep_in_background(&self) {
        let this = self.clone();
        tokio::task::spawn_blocking(move || {
            let ids = match this.store.list() {
                Ok(ids) => ids,
                Err(e) => {
                    tracing::warn!(error = %e, "cannot list the store for abandoned uploads");
                    return;
                }
            };
            for id in ids.iter().filter(|id| this.rigs.get(id).is_none()) {
                if matches!(this.store.get(id, "meta.json"), Ok(None)) {
                    this.sweep_incomplete(id);
                }
            }
        });
    }

    /// Removes rig `id`, which has blobs but no `meta.json`, if it is an
    /// abandoned upload rather than one in flight.
    fn sweep_incomplete(&self, id: &str) {
        let local = self
            .local_writes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .contains(id);
        if local {
            return;
        }
        match self.store.abandoned(id) {
            Ok(true) => match self.store.delete(id) {
                Ok(()) => tracing::warn!(rig = %id, "removed an upload that never completed"),
                Err(e) => {
                    tracing::error!(rig = %id, error = %e, "cannot remove an upload that never completed")
                }
            },
            Ok(false) => {
                tracing::info!(rig = %id, "blobs without metadata are recent (an upload in flight on another replica); left alone")
            }
            Err(e) => {
                tracing::warn!(rig = %id, error = %e, "cannot tell whether an upload without metadata is abandoned; left alone")
            }
        }
    }

    /// Brings the registry in line with the store for rig `id`, which
    /// another replica changed (`RigStore::watch`): a new rig is registered
    /// (undecoded), a
    /// deleted one dropped (with its channels), a new bones-blending
    /// configuration rebuilt. Blocking. Uploads of this replica are
    /// skipped while they are being registered (`local_writes`).
    pub fn resync(&self, id: &str) {
        // One at a time: the watch and a lookup (`entry`) may both come
        // for the same new rig, which must be registered once.
        let _one = self.resyncing.lock().unwrap_or_else(|p| p.into_inner());
        if self
            .local_writes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .contains(id)
        {
            return;
        }
        match self.store.get(id, "meta.json") {
            Ok(None) => {
                if let Some(entry) = self.rigs.get(id) {
                    entry.mark_deleted();
                    self.unregister(id);
                    self.fanout.drop_rig(id);
                    tracing::info!(rig = %id, "rig deleted on another replica");
                }
            }
            Ok(Some(bytes)) => {
                let meta: RigMeta = match serde_json::from_slice(&bytes) {
                    Ok(m) => m,
                    Err(e) => {
                        tracing::warn!(rig = %id, error = %e, "ignoring unreadable metadata from another replica");
                        return;
                    }
                };
                let Some(entry) = self.rigs.get(id) else {
                    match self.register_stored(id, &bytes) {
                        Ok(()) => {
                            self.metrics.rigs_stored.set(self.rigs.len() as i64);
                            tracing::info!(rig = %id, "rig added on another replica");
                        }
                        Err(e) => {
                            tracing::warn!(rig = %id, error = %e, "cannot load a rig another replica added")
                        }
                    }
                    return;
                };
                let same = serde_json::to_value(&entry.meta().bones_blending_config).ok()
                    == serde_json::to_value(&meta.bones_blending_config).ok();
                if !same && let Some(l) = entry.cached(&self.rigs) {
                    match binding_for(&l.rig, &meta.bones_blending_config) {
                        Ok(b) => {
                            *l.binding.write().unwrap_or_else(|e| e.into_inner()) = Arc::new(b)
                        }
                        Err(e) => {
                            tracing::warn!(rig = %id, error = %e, "another replica's bones-blending configuration does not fit");
                            return;
                        }
                    }
                }
                *entry.meta.write().unwrap_or_else(|e| e.into_inner()) = meta;
                if !same {
                    tracing::info!(rig = %id, "bones blending changed on another replica");
                }
            }
            Err(e) => {
                tracing::warn!(rig = %id, error = %e, "cannot read a rig another replica changed")
            }
        }
    }

    /// Follows the store's changes by other replicas, if it has any
    /// ([`RigStore::watch`]), until shutdown.
    pub fn follow_store(&self) {
        let Some(mut changes) = self.store.watch() else {
            return;
        };
        let this = self.clone();
        tokio::spawn(async move {
            loop {
                let id = tokio::select! {
                    _ = this.shutdown.cancelled() => return,
                    id = changes.recv() => match id { Some(id) => id, None => return },
                };
                let s = this.clone();
                let _ = tokio::task::spawn_blocking(move || s.resync(&id)).await;
            }
        });
    }

    /// Why the store could not be loaded, while it cannot.
    pub fn store_error(&self) -> Option<String> {
        self.store_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// [`AppState::load`] on a task, retried every 2 s while the store
    /// cannot be listed; `/readyz` answers 503 until it is done.
    pub fn load_in_background(&self) {
        let this = self.clone();
        tokio::spawn(async move {
            loop {
                if let Some((ok, bad)) = this.load().await {
                    tracing::info!(registered = ok, skipped = bad, "store loaded");
                    return;
                }
                tokio::select! {
                    _ = this.shutdown.cancelled() => return,
                    _ = tokio::time::sleep(std::time::Duration::from_secs(2)) => {}
                }
            }
        });
    }

    /// Registers rig `id` from its stored `meta.json` bytes, undecoded.
    fn register_stored(&self, id: &str, meta: &[u8]) -> Result<(), String> {
        let meta: RigMeta = serde_json::from_slice(meta).map_err(|e| format!("meta.json: {e}"))?;
        if meta.id != id {
            return Err(format!("meta.json names rig {}, not {id}", meta.id));
        }
        // A rig registered meanwhile (an upload here, or a change through
        // the watch) is newer than this listing: it stays as it is.
        if self.rigs.get(id).is_none() {
            self.rigs.insert(meta);
        }
        Ok(())
    }

    /// Decodes a stored rig (blocking).
    fn decode(&self, meta: &RigMeta) -> Result<Arc<LoadedRig>, DecodeError> {
        let source = self
            .store
            .get(&meta.id, "source")?
            .ok_or(DecodeError::Missing("source"))?;
        if self.store.open(&meta.id, "rig.glb")?.is_none() {
            return Err(DecodeError::Missing("rig.glb"));
        }
        // Rigs stored before centers of rotation were kept have none: they
        // are computed again, as is a blob that does not match the rig.
        let centers = self.store.get(&meta.id, crate::rig::centers::BLOB)?;
        let limits = &self.config.import_limits;
        let rig = import_stored(
            &source,
            limits,
            &crate::skin::Cancel::never(),
            centers.as_deref(),
        )
        .map_err(|e| DecodeError::Invalid(e.to_string()))?;
        let binding =
            binding_for(&rig, &meta.bones_blending_config).map_err(DecodeError::Invalid)?;
        Ok(self.assemble(&meta.id, rig, binding))
    }

    /// Wraps a rig and binding with a workspace pool.
    pub fn assemble(&self, id: &str, rig: Rig, binding: BonesBlendingBinding) -> Arc<LoadedRig> {
        let pool = Arc::new(WorkspacePool::new(
            rig.mesh.skeleton().clone(),
            rig.mesh.vertex_count(),
            self.config.pool_size,
            Arc::clone(&self.metrics),
            id,
        ));
        Arc::new(LoadedRig {
            rig,
            binding: RwLock::new(Arc::new(binding)),
            pool,
            surface: std::sync::OnceLock::new(),
        })
    }

    /// Keeps a decoded rig in memory and evicts least recently used others
    /// past the budget. A rig deleted meanwhile (a DELETE that won the race
    /// with its reload) is not kept, so its bytes never re-enter the budget.
    pub fn keep_loaded(&self, entry: &Arc<RigEntry>, loaded: Arc<LoadedRig>) {
        let bytes = loaded.resident_bytes();
        let id = entry.meta().id;
        {
            // Under the slot's lock, which `unregister` also takes after
            // the rig is marked deleted: either this comes first and
            // `unregister` takes it out again, or the mark is seen here.
            let mut slot = entry.loaded.lock().unwrap_or_else(|e| e.into_inner());
            if entry.is_deleted() {
                return;
            }
            self.metrics
                .rig_resident
                .with_label_values(&[&id])
                .set(bytes as i64);
            self.metrics
                .rig_arrays
                .with_label_values(&[&id])
                .set(loaded.array_bytes() as i64);
            if let Some((_, b)) = slot.replace((loaded, bytes)) {
                self.rigs.loaded_bytes.fetch_sub(b, Ordering::Relaxed);
            }
            self.rigs.loaded_bytes.fetch_add(bytes, Ordering::Relaxed);
        }
        entry.last_used.store(self.rigs.tick(), Ordering::Relaxed);
        self.evict(&id);
        self.report_memory();
    }

    fn evict(&self, keep: &str) {
        while self.rigs.loaded_bytes.load(Ordering::Relaxed) > self.config.rig_memory_budget {
            let victim = {
                let entries = self.rigs.entries.read().unwrap_or_else(|e| e.into_inner());
                entries
                    .iter()
                    .filter(|(id, e)| {
                        id.as_str() != keep
                            && e.loaded.lock().unwrap_or_else(|p| p.into_inner()).is_some()
                    })
                    .min_by_key(|(_, e)| e.last_used.load(Ordering::Relaxed))
                    .map(|(_, e)| Arc::clone(e))
            };
            let Some(v) = victim else { break };
            if let Some((_, b)) = v.loaded.lock().unwrap_or_else(|e| e.into_inner()).take() {
                self.rigs.loaded_bytes.fetch_sub(b, Ordering::Relaxed);
                let id = v.meta().id;
                // Its per-rig series go with it, so evicted rigs leave none.
                let _ = self.metrics.rig_resident.remove_label_values(&[&id]);
                let _ = self.metrics.rig_arrays.remove_label_values(&[&id]);
                tracing::info!(rig = %id, bytes = b, "evicted a decoded rig from memory");
            }
        }
    }

    fn report_memory(&self) {
        self.metrics
            .rig_memory
            .set(self.rigs.loaded_bytes.load(Ordering::Relaxed) as i64);
        self.metrics
            .rigs_loaded
            .set(self.rigs.loaded_count() as i64);
    }

    /// The registry entry of the rig `rig` names, waiting for the store to
    /// load first; 404 when there is none, or when it is another tenant's
    /// (the same answer, so that ids leak nothing). On a shared store a rig
    /// not in memory is looked up there before the answer is 404: another
    /// replica may have stored it a moment ago, and a client behind a load
    /// balancer that uploaded to it must find it here too, not only once the
    /// change has come through the watch.
    pub async fn entry(&self, rig: &super::tenant::RigRef) -> Result<Arc<RigEntry>, Problem> {
        self.wait_ready().await?;
        let mut found = self.rigs.get(&rig.id);
        if found.is_none() && self.store.shared() && self.store.available() {
            let (this, key) = (self.clone(), rig.id.clone());
            let _ = tokio::task::spawn_blocking(move || this.resync(&key)).await;
            found = self.rigs.get(&rig.id);
        }
        found
            .filter(|e| e.tenant_is(&rig.tenant))
            .ok_or_else(|| rig.not_found())
    }

    /// The decoded rig `rig` names, from memory or reloaded from the store.
    pub async fn loaded(
        &self,
        rig: &super::tenant::RigRef,
    ) -> Result<(Arc<RigEntry>, Arc<LoadedRig>), Problem> {
        let entry = self.entry(rig).await?;
        if let Some(l) = entry.cached(&self.rigs) {
            return Ok((entry, l));
        }
        let loaded = {
            let _guard = entry.load_lock.lock().await;
            match entry.cached(&self.rigs) {
                Some(l) => l,
                None => {
                    // Decoding is CPU work like any other: it passes the
                    // compute gate, so reloads under load answer 503.
                    let permit = self.admit()?;
                    let meta = entry.meta();
                    let this = self.clone();
                    let loaded = tokio::task::spawn_blocking(move || {
                        let _permit = permit;
                        this.decode(&meta)
                    })
                    .await
                    .map_err(|e| Problem::internal("reloading a rig", e))?;
                    let loaded = match loaded {
                        Ok(l) => l,
                        Err(e) => return Err(self.decode_problem(rig, &entry, e).await),
                    };
                    self.keep_loaded(&entry, Arc::clone(&loaded));
                    loaded
                }
            }
        };
        Ok((entry, loaded))
    }

    /// The answer to a rig that did not decode: the store's own problem
    /// when it could not be read (503 while it is down), 404 when its blobs
    /// are gone because another replica deleted it (seen once the store is
    /// asked again), else 500 `rig-unreadable`.
    async fn decode_problem(
        &self,
        rig: &super::tenant::RigRef,
        entry: &Arc<RigEntry>,
        e: DecodeError,
    ) -> Problem {
        match e {
            DecodeError::Store(e) => super::problem::store_problem("reading a rig", e),
            DecodeError::Missing(blob) => {
                let (this, id) = (self.clone(), rig.id.clone());
                if self.store.shared() {
                    let _ = tokio::task::spawn_blocking(move || this.resync(&id)).await;
                }
                if entry.is_deleted() || self.rigs.get(&rig.id).is_none() {
                    rig.not_found()
                } else {
                    Problem::rig_unreadable(format!("no {blob} blob"))
                }
            }
            DecodeError::Invalid(why) => Problem::rig_unreadable(why),
        }
    }

    /// Adds a rig to the registry and the gauges.
    pub fn register(&self, meta: RigMeta, loaded: Arc<LoadedRig>) -> Arc<RigEntry> {
        let entry = self.rigs.insert(meta);
        self.keep_loaded(&entry, loaded);
        self.metrics.rigs_stored.set(self.rigs.len() as i64);
        entry
    }

    /// Removes a rig from the registry (not the store).
    pub fn unregister(&self, id: &str) {
        if let Some(e) = self.rigs.remove(id) {
            let slot = e.loaded.lock().unwrap_or_else(|p| p.into_inner()).take();
            if let Some((_, b)) = slot {
                self.rigs.loaded_bytes.fetch_sub(b, Ordering::Relaxed);
            }
            let _ = self.metrics.rig_resident.remove_label_values(&[id]);
            let _ = self.metrics.rig_arrays.remove_label_values(&[id]);
        }
        self.metrics.rigs_stored.set(self.rigs.len() as i64);
        self.report_memory();
    }
}

/// The bones-blending binding of `rig` under a stored configuration.
fn binding_for(
    rig: &crate::rig::Rig,
    config: &crate::wire::bones_blending::BonesBlendingJson,
) -> Result<BonesBlendingBinding, String> {
    let resolved = config
        .resolve(rig.mesh.skeleton())
        .map_err(|e| e.to_string())?;
    BonesBlendingBinding::build(&rig.mesh, &resolved).map_err(|e| e.to_string())
}

/// Why a stored rig did not decode ([`AppState::loaded`] answers each
/// differently).
#[derive(Debug, thiserror::Error)]
enum DecodeError {
    /// The store could not be read.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// A blob is missing (deleted on another replica, or lost).
    #[error("no {0} blob")]
    Missing(&'static str),
    /// The source no longer imports, or its binding no longer fits.
    #[error("{0}")]
    Invalid(String),
}
