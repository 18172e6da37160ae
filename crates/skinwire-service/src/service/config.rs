//! The service's configuration: every limit and default `skinwire serve`
//! sets, with the defaults an embedding crate starts from.

use std::time::Duration;

use tokio::sync::Semaphore;

use crate::rig::ImportLimits;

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

/// Bytes as 1 KiB semaphore permits, rounded up, within the semaphore's range.
pub(super) fn kib(bytes: usize) -> usize {
    bytes
        .div_ceil(1024)
        .min(Semaphore::MAX_PERMITS)
        .min(u32::MAX as usize)
}
