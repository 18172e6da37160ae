//! Shared state: configuration, the store, the fan-out, the registry of
//! rigs (with the decoded-rig memory budget), and the compute gate.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tokio::sync::{Semaphore, watch};
use tokio_util::sync::CancellationToken;

use super::metrics::Metrics;
use super::pool::WorkspacePool;
use super::problem::Problem;
use crate::rig::{ImportLimits, Rig, RigSummary, import};
use crate::skin::Cancel;
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::store::RigStore;
use crate::streams::FanOut;
use crate::wire::bones_blending::BonesBlendingJson;

/// Jobs deforming fewer vertices run in place on the async worker. The
/// alternative, `block_in_place`, makes the runtime wake (or start) a
/// thread to take over the worker's other tasks: on a 100k-vertex stream
/// that cost 20% of the frame rate (1,040 against 1,260 frames/s here). At
/// ~450 Mvert/s, 131,072 vertices take about 0.3 ms, a few times tokio's
/// guidance for time between awaits but below one frame's network time;
/// larger rigs (1M vertices: 2+ ms) still leave the reactor.
pub const INLINE_VERTICES: usize = 131_072;

/// The size [`AppState::compute`] is given for a job that is not one
/// bounded frame: it runs on the blocking pool, under the request's
/// deadline, and can be cancelled.
pub const LONG_JOB: usize = usize::MAX;

/// Bytes as 1 KiB semaphore permits, rounded up, within the semaphore's range.
fn kib(bytes: usize) -> usize {
    bytes
        .div_ceil(1024)
        .min(Semaphore::MAX_PERMITS)
        .min(u32::MAX as usize)
}

/// Everything configurable about the service. See `skinwire serve --help`.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// Largest upload body.
    pub max_upload: usize,
    /// Largest body of every other route.
    pub max_body: usize,
    /// Bearer tokens for `/v1`, any of which is accepted (several, so a
    /// token can be rotated without downtime), each for its tenant; empty
    /// leaves `/v1` open to the shared tenant.
    pub tokens: Vec<super::tenant::AccessToken>,
    /// The tenant whose `/metrics` shows every series (`--operator-tenant`);
    /// where tokens name tenants, no other tenant sees server-wide series.
    pub operator_tenant: Option<String>,
    /// What each tenant may hold at once.
    pub quotas: super::tenant::Quotas,
    /// Most bytes of one rig's metadata (`meta.json`: names, clips,
    /// warnings), which stays in memory while the rig is stored.
    pub max_metadata_bytes: usize,
    /// Deadline for a whole request, body included.
    pub request_timeout: Duration,
    /// Bytes of decoded rigs kept in memory.
    pub rig_memory_budget: usize,
    /// Workspaces per rig.
    pub pool_size: usize,
    /// CPU jobs admitted at once before answering 503.
    pub max_inflight: usize,
    /// Long CPU jobs ([`LONG_JOB`]) running at once; past it, 503. Also
    /// what a cancelled job holds until it has stopped, so cancelled jobs
    /// never pile up on the cores.
    pub max_long_jobs: usize,
    /// Largest client WebSocket message.
    pub ws_max_message: usize,
    /// Largest client WebSocket frame.
    pub ws_max_frame: usize,
    /// Origins allowed by CORS and for WebSocket upgrades (`*` for any);
    /// empty disables CORS and lets only same-origin pages (and clients
    /// that send no `Origin`) open WebSockets.
    pub cors_origins: Vec<String>,
    /// The `Host` values the server answers to (DNS rebinding).
    pub allowed_hosts: super::browser::HostPolicy,
    /// Import limits.
    pub import_limits: ImportLimits,
    /// Most poses in one batch.
    pub max_batch: usize,
    /// Most bytes one batch answers with.
    pub max_batch_bytes: usize,
    /// Most keyframes a stream buffers.
    pub max_keyframes: usize,
    /// Highest stream frame rate.
    pub max_fps: f32,
    /// Most triangles a subdivided rig may have.
    pub max_subdivide_triangles: usize,
    /// Most units of work one CPU job may be estimated at before it
    /// starts ([`super::cost`]); past it, 422 `cost-exceeded`.
    pub max_job_cost: u64,
    /// Bytes of all upload bodies being read at once; past it, 503.
    pub max_upload_in_flight: usize,
    /// Connection cap and header timeout (`serve` only; in-process tests
    /// have no listener).
    pub connections: super::listener::ConnLimits,
    /// WebSocket sessions (streams and viewers) open at once; past it, 503.
    pub max_websockets: usize,
    /// A stream with no client frame, or a viewer whose channel had no
    /// frame, for this long is closed with 4008.
    pub ws_idle_timeout: Duration,
    /// A body that sends nothing for this long is cut with 408.
    pub body_idle_timeout: Duration,
    /// Split one frame across threads (large rigs). Off by default: the
    /// service already runs requests and streams side by side, and on a
    /// few cores splitting frames as well makes threads wait for each other.
    pub parallel_frames: bool,
}

/// Most bytes of one rig's metadata, by default (`--max-metadata`):
/// 256 KiB, ten times CesiumMan's and room for 1,024 joints of 200-byte
/// names; 16 MB of joint names in one upload was refused nowhere before.
pub const MAX_METADATA_BYTES: usize = 256 << 10;

/// Most bytes one batch may answer with, by default (`--max-batch-bytes`):
/// 16 MiB, so that a 20 KB request cannot ask for 256 MiB.
pub const MAX_BATCH_BYTES: usize = 16 << 20;

impl Default for ServiceConfig {
    fn default() -> Self {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self {
            max_upload: 256 << 20,
            max_body: 1 << 20,
            tokens: Vec::new(),
            operator_tenant: None,
            quotas: super::tenant::Quotas::default(),
            max_metadata_bytes: MAX_METADATA_BYTES,
            request_timeout: Duration::from_secs(30),
            rig_memory_budget: 1 << 30,
            pool_size: threads,
            max_inflight: threads * 16,
            max_long_jobs: threads,
            ws_max_message: 1 << 20,
            ws_max_frame: 1 << 20,
            cors_origins: Vec::new(),
            allowed_hosts: super::browser::HostPolicy::Loopback,
            import_limits: ImportLimits::default(),
            max_batch: 1024,
            max_batch_bytes: MAX_BATCH_BYTES,
            max_keyframes: 256,
            max_fps: 240.0,
            max_subdivide_triangles: 2_000_000,
            max_job_cost: super::cost::DEFAULT_MAX_JOB_COST,
            max_upload_in_flight: 1 << 30,
            connections: super::listener::ConnLimits::default(),
            max_websockets: 1024,
            ws_idle_timeout: Duration::from_secs(120),
            body_idle_timeout: Duration::from_secs(10),
            parallel_frames: false,
        }
    }
}

/// What `meta.json` holds: everything the API reports about a rig without
/// decoding it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RigMeta {
    /// Server-generated opaque id.
    pub id: String,
    /// Whose rig it is (metadata written before tenants: the shared one).
    #[serde(default = "shared_tenant")]
    pub tenant: String,
    /// Bytes its blobs hold in the store (source, GLB, this metadata as
    /// first written); 0 in metadata written before it was counted.
    #[serde(default)]
    pub stored_bytes: u64,
    /// The name given at upload (or the id).
    pub name: String,
    /// RFC 3339 upload time.
    pub created_at: String,
    /// SHA-256 of the uploaded bytes, hex.
    pub content_sha256: String,
    /// The upload's media type.
    pub content_type: String,
    /// The bones-blending configuration as given.
    pub bones_blending_config: BonesBlendingJson,
    /// The configuration as resolved, with bound-vertex counts.
    pub bones_blending: serde_json::Value,
    /// Counts, joints, clips, warnings.
    pub summary: RigSummary,
    /// How the rig was derived from another (`POST …/subdivide`); absent
    /// for uploads and in metadata written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derived_from: Option<serde_json::Value>,
}

fn shared_tenant() -> String {
    super::tenant::Tenant::DEFAULT.to_owned()
}

impl RigMeta {
    /// Bytes of the summary object as JSON.
    pub fn json_len(&self) -> usize {
        serde_json::to_vec(&self.to_json()).map_or(0, |v| v.len())
    }

    /// The API's summary object.
    pub fn to_json(&self) -> serde_json::Value {
        let s = &self.summary;
        let mut v = serde_json::json!({
            "id": self.id,
            "name": self.name,
            "vertex_count": s.vertex_count,
            "triangle_count": s.triangle_count,
            "max_influences": s.max_influences,
            "joints": s.joints,
            "clips": s.clips,
            "bones_blending": self.bones_blending,
            "warnings": s.warnings,
            "content_sha256": self.content_sha256,
            "created_at": self.created_at,
        });
        if let Some(d) = &self.derived_from {
            v["derived_from"] = d.clone();
        }
        v
    }
}

/// A decoded rig, ready to deform.
#[derive(Debug)]
pub struct LoadedRig {
    /// The rig.
    pub rig: Rig,
    /// The current bones-blending binding (replaced by PUT).
    pub binding: RwLock<Arc<BonesBlendingBinding>>,
    /// Per-frame workspaces.
    pub pool: Arc<WorkspacePool>,
}

impl LoadedRig {
    /// Bytes of the vertex and binding arrays (positions, normals, weights,
    /// the bones-blending blocks, triangles and UVs).
    pub fn array_bytes(&self) -> usize {
        let prims: usize = self
            .rig
            .primitives
            .iter()
            .map(|p| {
                p.indices.len() * 4
                    + p.texcoords.as_ref().map_or(0, |t| t.len() * 8)
                    + p.attributes.iter().map(|a| a.data.len() * 4).sum::<usize>()
            })
            .sum();
        self.rig.mesh.heap_bytes() + self.binding().heap_bytes() + prims
    }

    /// Everything the stored rig holds while decoded: its arrays, clips,
    /// images and binding. Per-frame workspaces are counted apart
    /// ([`WorkspacePool::workspace_bytes`]): they scale with concurrency,
    /// not with the rig.
    pub fn resident_bytes(&self) -> usize {
        self.rig.heap_bytes() + self.binding().heap_bytes()
    }

    /// The current binding.
    pub fn binding(&self) -> Arc<BonesBlendingBinding> {
        Arc::clone(&self.binding.read().unwrap_or_else(|e| e.into_inner()))
    }
}

/// The permits of the upload budget one upload holds: a KiB for each KiB
/// it has received, given back when it is dropped (the upload stored, or
/// failed).
pub struct UploadShare {
    uploads: Arc<Semaphore>,
    held: Option<tokio::sync::OwnedSemaphorePermit>,
    kib: usize,
    metrics: Arc<Metrics>,
}

impl UploadShare {
    /// Holds the budget for `received` bytes in all: 503 with
    /// `Retry-After` when the uploads in flight have received the rest.
    pub fn grow(&mut self, received: usize) -> Result<(), Problem> {
        let want = kib(received);
        if want <= self.kib {
            return Ok(());
        }
        let more = Arc::clone(&self.uploads)
            .try_acquire_many_owned((want - self.kib) as u32)
            .map_err(|_| {
                self.metrics.overload.inc();
                Problem::unavailable(
                    "overloaded",
                    "Overloaded",
                    "uploads in flight have received the whole upload budget \
                     (--max-upload-in-flight); retry shortly",
                    1,
                )
            })?;
        match &mut self.held {
            Some(h) => h.merge(more),
            None => self.held = Some(more),
        }
        self.kib = want;
        Ok(())
    }
}

/// Cancels a job when the future waiting for it is dropped.
struct CancelOnDrop(Cancel);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

/// One WebSocket session's place: in the server's count and in its
/// tenant's quota, both given back when it is dropped.
#[derive(Debug)]
pub struct WsSlot {
    _permit: tokio::sync::OwnedSemaphorePermit,
    _quota: super::tenant::Held,
}

/// One rig in the registry.
#[derive(Debug)]
pub struct RigEntry {
    /// Its metadata.
    pub meta: RwLock<RigMeta>,
    loaded: Mutex<Option<(Arc<LoadedRig>, usize)>>,
    load_lock: tokio::sync::Mutex<()>,
    /// Held by every change to the rig's stored blobs (a configuration
    /// PUT, the DELETE), so that they happen one after the other and none
    /// writes into a rig another has deleted.
    pub write_lock: tokio::sync::Mutex<()>,
    /// Set, under `write_lock`, once the rig is deleted from the store.
    deleted: std::sync::atomic::AtomicBool,
    last_used: AtomicU64,
}

impl RigEntry {
    /// Whether the rig was deleted (check under `write_lock`).
    pub fn is_deleted(&self) -> bool {
        self.deleted.load(Ordering::Acquire)
    }

    /// Marks the rig deleted (call under `write_lock`).
    pub fn mark_deleted(&self) {
        self.deleted.store(true, Ordering::Release);
    }

    /// Whether the rig is `tenant`'s.
    pub fn tenant_is(&self, tenant: &super::tenant::Tenant) -> bool {
        self.meta.read().unwrap_or_else(|e| e.into_inner()).tenant == tenant.as_str()
    }

    /// A snapshot of the metadata.
    pub fn meta(&self) -> RigMeta {
        self.meta.read().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

/// All rigs: metadata always in memory, decoded rigs under a byte budget.
#[derive(Debug, Default)]
pub struct RigRegistry {
    entries: RwLock<HashMap<String, Arc<RigEntry>>>,
    /// Rigs and stored bytes per tenant: those registered plus those
    /// reserved by uploads in flight, so that two uploads at once cannot
    /// both pass the last place of a quota.
    stored: Arc<Mutex<HashMap<String, Stored>>>,
    loaded_bytes: AtomicUsize,
    clock: AtomicU64,
}

/// What one tenant has stored.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Stored {
    /// Rigs.
    pub rigs: usize,
    /// Bytes of their blobs.
    pub bytes: u64,
}

/// A place for one rig of `bytes` in a tenant's quota, held from the
/// quota check until the rig is registered (which counts it for good) or
/// the upload fails; dropping it gives the place back.
#[derive(Debug)]
pub struct Reservation {
    stored: Arc<Mutex<HashMap<String, Stored>>>,
    tenant: String,
    bytes: u64,
}

impl Drop for Reservation {
    fn drop(&mut self) {
        let mut map = self.stored.lock().unwrap_or_else(|e| e.into_inner());
        sub_stored(&mut map, &self.tenant, self.bytes);
    }
}

fn sub_stored(map: &mut HashMap<String, Stored>, tenant: &str, bytes: u64) {
    if let Some(t) = map.get_mut(tenant) {
        t.rigs = t.rigs.saturating_sub(1);
        t.bytes = t.bytes.saturating_sub(bytes);
        if t.rigs == 0 {
            map.remove(tenant);
        }
    }
}

/// One page of a tenant's rigs, oldest first.
#[derive(Debug)]
pub struct Page {
    /// The rigs' metadata.
    pub rigs: Vec<RigMeta>,
    /// Whether more follow the last one.
    pub more: bool,
}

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
    /// store's change feed must not load a second time (`resync`).
    pub local_writes: Mutex<std::collections::HashSet<String>>,
    /// Held by [`AppState::resync`]: one rig brought in line at a time.
    resyncing: Mutex<()>,
    /// Metrics.
    pub metrics: Arc<Metrics>,
    /// The rigs.
    pub rigs: RigRegistry,
    compute: Arc<Semaphore>,
    /// One permit per running long job (`max_long_jobs`).
    long_jobs: Arc<Semaphore>,
    /// Each tenant's long-job places.
    tenant_long_jobs: Mutex<HashMap<super::tenant::Tenant, Arc<Semaphore>>>,
    /// One permit per WebSocket session (`max_websockets`).
    websockets: Arc<Semaphore>,
    /// What each tenant holds while connected (WebSockets, channels).
    pub usage: Arc<super::tenant::Usage>,
    /// The upload budget in KiB permits (`max_upload_in_flight`).
    uploads: Arc<Semaphore>,
    /// The last error listing the store, while it cannot be listed.
    store_error: Mutex<Option<String>>,
    ready: watch::Sender<bool>,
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

    /// The upload budget's part for one upload, which grows with the
    /// bytes it has received ([`UploadShare::grow`]), never with what it
    /// announces: a client that announces 256 MiB and sends nothing holds
    /// nothing. 413 when the announced length alone is more than the whole
    /// budget.
    pub fn upload_share(&self, announced: Option<u64>) -> Result<UploadShare, Problem> {
        let budget = self.config.max_upload_in_flight;
        if let Some(n) = announced
            && n > budget as u64
        {
            return Err(Problem::new(
                axum::http::StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                "Payload too large",
                format!(
                    "the upload is announced as {n} bytes, more than all uploads in flight may hold ({budget})"
                ),
            ));
        }
        Ok(UploadShare {
            uploads: Arc::clone(&self.uploads),
            held: None,
            kib: 0,
            metrics: Arc::clone(&self.metrics),
        })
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

    /// Reloads every rig from the store. A partial or corrupt entry is
    /// skipped with a logged error; it is never served and never fatal.
    /// Returns (loaded, skipped), or `None` when the store cannot even be
    /// listed: then the service stays not ready (`/readyz` 503 with the
    /// reason) rather than serve an empty store as if it were the real one.
    pub async fn load(&self) -> Option<(usize, usize)> {
        let this = self.clone();
        let loaded = tokio::task::spawn_blocking(move || {
            let ids = match this.store.list() {
                Ok(ids) => ids,
                Err(e) => {
                    tracing::error!(error = %e, "cannot list the store; not ready");
                    *this.store_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
                    return None;
                }
            };
            let (mut ok, mut bad) = (0, 0);
            for id in ids {
                // meta.json is written last, just before the 201: a rig
                // without one was never acknowledged. It is an upload in
                // flight (this replica's own, accepted while it loads, or on
                // a shared store another replica's), which is left alone, or
                // one abandoned when a server stopped mid-upload, which is
                // removed: that loses nothing anyone was told is stored.
                if matches!(this.store.get(&id, "meta.json"), Ok(None)) {
                    this.sweep_incomplete(&id);
                    continue;
                }
                match this.load_entry(&id) {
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
        }
        loaded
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
    /// another replica changed (`RigStore::watch`): a new rig is loaded, a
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
                    match self.load_entry(id) {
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
                    tracing::info!(loaded = ok, skipped = bad, "store loaded");
                    return;
                }
                tokio::select! {
                    _ = this.shutdown.cancelled() => return,
                    _ = tokio::time::sleep(std::time::Duration::from_secs(2)) => {}
                }
            }
        });
    }

    fn load_entry(&self, id: &str) -> Result<(), String> {
        let meta = self
            .store
            .get(id, "meta.json")
            .map_err(|e| e.to_string())?
            .ok_or("no meta.json: the upload never completed")?;
        let meta: RigMeta = serde_json::from_slice(&meta).map_err(|e| format!("meta.json: {e}"))?;
        if meta.id != id {
            return Err(format!("meta.json names rig {}, not {id}", meta.id));
        }
        // Decode once to prove the entry is sound; keep it if the budget allows.
        let loaded = self.decode(&meta)?;
        let entry = self.rigs.insert(meta);
        self.keep_loaded(&entry, loaded);
        Ok(())
    }

    /// Decodes a stored rig (blocking).
    fn decode(&self, meta: &RigMeta) -> Result<Arc<LoadedRig>, String> {
        let source = self
            .store
            .get(&meta.id, "source")
            .map_err(|e| e.to_string())?
            .ok_or("no source blob")?;
        if self
            .store
            .get(&meta.id, "rig.glb")
            .map_err(|e| e.to_string())?
            .is_none()
        {
            return Err("no rig.glb blob".into());
        }
        let rig = import(&source, &self.config.import_limits).map_err(|e| e.to_string())?;
        let binding = binding_for(&rig, &meta.bones_blending_config)?;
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
                    .map_err(|e| Problem::internal("reloading a rig", e))?
                    .map_err(|e| Problem::internal("reloading a rig", e))?;
                    self.keep_loaded(&entry, Arc::clone(&loaded));
                    loaded
                }
            }
        };
        Ok((entry, loaded))
    }

    /// Runs CPU work off the async reactor. Refuses with 503 (and
    /// `Retry-After`) when `max_inflight` jobs are already admitted, so load
    /// never queues without bound. `vertices` is the size of a frame job in
    /// vertices deformed, or [`LONG_JOB`] for work whose time is not bounded
    /// by one frame of the rig (import, subdivision, analysis, a binding).
    ///
    /// Frame jobs under [`INLINE_VERTICES`] run in place: a few
    /// microseconds, less than any hand-off costs. Larger frame jobs run in
    /// `block_in_place`: one frame of the largest rig the import limits
    /// allow takes tens of milliseconds, and a hand-off to a pool cost
    /// streams 20% of their rate. Long jobs run on the blocking pool, never
    /// on the thread of the future that waits for them, so the request's
    /// deadline fires while they run: dropping the wait (the deadline, a
    /// client that went away) cancels the job's [`Cancel`], which its long
    /// loops look at every [`crate::skin::cancel::CHECK_EVERY`] elements,
    /// and the job stops and gives its place back.
    pub async fn compute<T: Send + 'static>(
        &self,
        vertices: usize,
        job: impl FnOnce(&Cancel) -> T + Send + 'static,
    ) -> Result<T, Problem> {
        let permit = self.admit()?;
        self.compute_admitted(permit, vertices, job).await
    }

    /// A long job ([`LONG_JOB`]) of `tenant`'s: [`AppState::compute`] once
    /// it has one of the tenant's places ([`super::tenant::Quotas::long_jobs`])
    /// and then one of `max_long_jobs`, both held until the job has
    /// stopped (not only until its wait is dropped, so jobs past their
    /// deadline never pile up on the cores). Waiting is in turn (tokio's
    /// semaphores are fair) and bounded by the request's deadline, and
    /// holds no place in the compute gate, so one tenant's queue of long
    /// jobs neither starves another tenant's nor anyone's frames.
    pub async fn compute_long<T: Send + 'static>(
        &self,
        tenant: &super::tenant::Tenant,
        job: impl FnOnce(&Cancel) -> T + Send + 'static,
    ) -> Result<T, Problem> {
        let closed = |e| Problem::internal("waiting for a long-job place", e);
        let mine = self
            .tenant_long_jobs(tenant)
            .acquire_owned()
            .await
            .map_err(closed)?;
        let place = Arc::clone(&self.long_jobs)
            .acquire_owned()
            .await
            .map_err(closed)?;
        self.compute(LONG_JOB, move |cancel| {
            let _held = (mine, place);
            job(cancel)
        })
        .await
    }

    /// Whether tokens name tenants (else every caller shares one).
    pub fn has_tenants(&self) -> bool {
        self.config
            .tokens
            .iter()
            .any(|t| t.tenant != super::tenant::Tenant::shared())
    }

    /// The semaphore of `tenant`'s long-job places, made on first use
    /// (tenants are the token file's: a bounded set).
    fn tenant_long_jobs(&self, tenant: &super::tenant::Tenant) -> Arc<Semaphore> {
        let slots = self.config.max_long_jobs.max(1);
        let share = match self.config.quotas.long_jobs {
            0 if self.has_tenants() => slots.div_ceil(2),
            0 => slots,
            n => n,
        };
        let mut map = self
            .tenant_long_jobs
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        Arc::clone(
            map.entry(tenant.clone())
                .or_insert_with(|| Arc::new(Semaphore::new(share))),
        )
    }

    /// A place for one WebSocket session of `tenant`, held for its life:
    /// 429 past the tenant's quota, 503 with `Retry-After` past
    /// `max_websockets` (both checked before the upgrade).
    pub fn websocket_slot(&self, tenant: &super::tenant::Tenant) -> Result<WsSlot, Problem> {
        use super::tenant::{LiveQuota, Quota, quota_problem};
        let limit = self.config.quotas.websockets;
        let quota = self
            .usage
            .take(tenant, LiveQuota::Websockets, limit)
            .map_err(|n| {
                self.metrics.websockets_refused.inc();
                quota_problem(
                    &self.metrics,
                    tenant,
                    Quota::Websockets,
                    limit as u64,
                    &format!("{n} WebSocket sessions are open; close one"),
                )
            })?;
        let permit = Arc::clone(&self.websockets)
            .try_acquire_owned()
            .map_err(|_| {
                self.metrics.websockets_refused.inc();
                Problem::unavailable(
                    "too-many-websockets",
                    "Too many WebSockets",
                    format!(
                        "the server has its {} WebSocket sessions open; retry later",
                        self.config.max_websockets
                    ),
                    1,
                )
            })?;
        Ok(WsSlot {
            _permit: permit,
            _quota: quota,
        })
    }

    /// `Ok` when `work` fits `--max-job-cost` ([`super::cost`]); else 422
    /// `cost-exceeded`, counted by route. Handlers ask before the work.
    pub fn afford(&self, work: super::cost::Work) -> Result<(), Problem> {
        super::cost::check(work, self.config.max_job_cost).map_err(|e| {
            self.metrics
                .cost_refused
                .with_label_values(&[e.route])
                .inc();
            Problem::from(*e)
        })
    }

    /// A place behind the compute gate, or 503 with `Retry-After`. Handlers
    /// that must wait for a workspace take it first, so that waiting for a
    /// hot rig's workspaces is bounded by the gate too (it queued to the
    /// request deadline before).
    pub fn admit(&self) -> Result<tokio::sync::OwnedSemaphorePermit, Problem> {
        Arc::clone(&self.compute).try_acquire_owned().map_err(|_| {
            self.metrics.overload.inc();
            Problem::unavailable(
                "overloaded",
                "Overloaded",
                "the server is at its compute limit; retry shortly",
                1,
            )
        })
    }

    /// [`AppState::compute`] with a place already taken by [`AppState::admit`].
    pub async fn compute_admitted<T: Send + 'static>(
        &self,
        permit: tokio::sync::OwnedSemaphorePermit,
        vertices: usize,
        job: impl FnOnce(&Cancel) -> T + Send + 'static,
    ) -> Result<T, Problem> {
        if vertices < INLINE_VERTICES {
            let out = job(&Cancel::never());
            drop(permit);
            return Ok(out);
        }
        if vertices != LONG_JOB
            && tokio::runtime::Handle::current().runtime_flavor()
                == tokio::runtime::RuntimeFlavor::MultiThread
        {
            let out = tokio::task::block_in_place(|| job(&Cancel::never()));
            drop(permit);
            return Ok(out);
        }
        let cancel = Cancel::new();
        let _stop = CancelOnDrop(cancel.clone());
        let running = self.metrics.jobs_running.clone();
        tokio::task::spawn_blocking(move || {
            running.inc();
            let out = job(&cancel);
            running.dec();
            drop(permit);
            out
        })
        .await
        .map_err(|e| Problem::internal("a compute job", e))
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

impl RigEntry {
    fn cached(&self, reg: &RigRegistry) -> Option<Arc<LoadedRig>> {
        let l = self
            .loaded
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|(l, _)| Arc::clone(l));
        if l.is_some() {
            self.last_used.store(reg.tick(), Ordering::Relaxed);
        }
        l
    }
}

impl RigRegistry {
    fn tick(&self) -> u64 {
        self.clock.fetch_add(1, Ordering::Relaxed)
    }

    fn insert(&self, meta: RigMeta) -> Arc<RigEntry> {
        let id = meta.id.clone();
        let (tenant, bytes) = (meta.tenant.clone(), meta.stored_bytes);
        let entry = Arc::new(RigEntry {
            meta: RwLock::new(meta),
            loaded: Mutex::new(None),
            load_lock: tokio::sync::Mutex::new(()),
            write_lock: tokio::sync::Mutex::new(()),
            deleted: std::sync::atomic::AtomicBool::new(false),
            last_used: AtomicU64::new(0),
        });
        let old = self
            .entries
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .insert(id, Arc::clone(&entry));
        let mut stored = self.stored.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(old) = old {
            let m = old.meta();
            sub_stored(&mut stored, &m.tenant, m.stored_bytes);
        }
        let t = stored.entry(tenant).or_default();
        t.rigs += 1;
        t.bytes += bytes;
        entry
    }

    fn remove(&self, id: &str) -> Option<Arc<RigEntry>> {
        let old = self
            .entries
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .remove(id);
        if let Some(old) = &old {
            let m = old.meta();
            let mut stored = self.stored.lock().unwrap_or_else(|e| e.into_inner());
            sub_stored(&mut stored, &m.tenant, m.stored_bytes);
        }
        old
    }

    /// The entry of `id`, whoever's it is: for the registry's own upkeep
    /// (the store's change feed). Requests go through [`AppState::entry`].
    fn get(&self, id: &str) -> Option<Arc<RigEntry>> {
        self.entries
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .get(id)
            .cloned()
    }

    /// The tenant of rig `id`, if it is registered.
    pub fn tenant_of(&self, id: &str) -> Option<String> {
        self.get(id).map(|e| e.meta().tenant)
    }

    /// What `tenant` has stored, uploads in flight included.
    pub fn stored(&self, tenant: &str) -> Stored {
        self.stored
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(tenant)
            .copied()
            .unwrap_or_default()
    }

    /// Reserves a place for one rig of `bytes` in `tenant`'s quotas, or
    /// names the quota it would pass.
    pub fn reserve(
        &self,
        tenant: &str,
        bytes: u64,
        quotas: &super::tenant::Quotas,
    ) -> Result<Reservation, super::tenant::Quota> {
        let mut map = self.stored.lock().unwrap_or_else(|e| e.into_inner());
        let t = map.entry(tenant.to_owned()).or_default();
        if t.rigs >= quotas.rigs {
            return Err(super::tenant::Quota::Rigs);
        }
        if t.bytes.saturating_add(bytes) > quotas.stored_bytes {
            return Err(super::tenant::Quota::StoredBytes);
        }
        t.rigs += 1;
        t.bytes += bytes;
        Ok(Reservation {
            stored: Arc::clone(&self.stored),
            tenant: tenant.to_owned(),
            bytes,
        })
    }

    /// Up to `limit` of `tenant`'s rigs after `after` (created_at, id),
    /// oldest first, stopping early once their summaries pass `max_bytes`
    /// (the first always fits, so paging always moves on).
    pub fn page(
        &self,
        tenant: &str,
        after: Option<(&str, &str)>,
        limit: usize,
        max_bytes: usize,
    ) -> Page {
        // Only the tenant's own rigs are copied, and of them only the
        // keys until the page is chosen: a listing costs its own rigs'
        // count and page, not every tenant's metadata.
        let mut keys: Vec<(String, String, Arc<RigEntry>)> = self
            .entries
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .filter_map(|e| {
                let m = e.meta.read().unwrap_or_else(|p| p.into_inner());
                let wanted = m.tenant == tenant
                    && after.is_none_or(|(t, id)| (m.created_at.as_str(), m.id.as_str()) > (t, id));
                wanted.then(|| (m.created_at.clone(), m.id.clone(), Arc::clone(e)))
            })
            .collect();
        keys.sort_by(|a, b| (&a.0, &a.1).cmp(&(&b.0, &b.1)));
        let mut v: Vec<RigMeta> = Vec::new();
        let mut bytes = 0usize;
        for (_, _, e) in keys.iter().take(limit) {
            let m = e.meta();
            bytes += m.json_len();
            if !v.is_empty() && bytes > max_bytes {
                break;
            }
            v.push(m);
        }
        let more = keys.len() > v.len();
        Page { rigs: v, more }
    }

    /// Number of rigs.
    pub fn len(&self) -> usize {
        self.entries.read().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn loaded_count(&self) -> usize {
        self.entries
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .filter(|e| e.loaded.lock().unwrap_or_else(|p| p.into_inner()).is_some())
            .count()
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
