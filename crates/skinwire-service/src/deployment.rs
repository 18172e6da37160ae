//! The composition root of the service: from [`ServeOptions`] (the
//! `skinwire serve` flags) to a running server, with its store (a data
//! folder or NATS JetStream), its channels (in process or spanning replicas
//! through NATS), the replica relay and the NATS counters on `/metrics`. The
//! binary parses arguments and calls [`run`]; a crate that embeds the
//! service calls [`run`] or [`start`] the same way.

use std::path::PathBuf;
use std::sync::Arc;

use clap::ValueEnum;

use crate::nats::{NatsCounters, NatsLink, NatsOptions};
use crate::rig::ImportLimits;
use crate::service::tenant::{AccessToken, Quotas};
use crate::service::{self, AppState, ServiceConfig};
use crate::store::{FsStore, NatsStore, RigStore};
use crate::streams::{ChannelLimits, FanOut, InProcess, NatsFanOut};

/// Why the service did not start, or stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// An option is out of range or names what does not exist.
    #[error("{0}")]
    Config(String),
    /// The token file could not be read.
    #[error("--token-file {path}: {source}")]
    TokenFile {
        /// The file.
        path: PathBuf,
        /// What reading it said.
        source: std::io::Error,
    },
    /// The data folder could not be opened.
    #[error("data folder {path}: {source}")]
    Data {
        /// The folder.
        path: PathBuf,
        /// What opening it said.
        source: crate::store::StoreError,
    },
    /// A NATS URL is malformed or its server unreachable.
    #[error("NATS: {0}")]
    Nats(String),
    /// The runtime could not start, or the listener failed.
    #[error("serve on {addr}: {source}")]
    Io {
        /// The listening address.
        addr: std::net::SocketAddr,
        /// The error.
        source: std::io::Error,
    },
}

/// `skinwire serve`'s options: every flag is also an environment variable.
/// An embedding crate flattens them into its own command line
/// (`#[command(flatten)]`) or fills them from `ServeOptions::parse_from`.
#[derive(clap::Args, Debug, Clone)]
pub struct ServeOptions {
    /// Address to listen on.
    #[arg(long, env = "SKINWIRE_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: std::net::SocketAddr,
    /// Data folder: one sub-folder per rig under rigs/.
    #[arg(long, env = "SKINWIRE_DATA", default_value = "./data")]
    pub data: PathBuf,
    /// Keep rigs in NATS JetStream instead of --data, shared by replicas:
    /// `nats://HOST:PORT[/BUCKET]` (bucket default `rigs`).
    #[arg(long, env = "SKINWIRE_STORE")]
    pub store: Option<String>,
    /// Channels that span replicas through NATS: `nats://HOST:PORT`.
    #[arg(long, env = "SKINWIRE_FANOUT")]
    pub fanout: Option<String>,
    /// A NATS credentials file (JWT and seed).
    #[arg(long, env = "SKINWIRE_NATS_CREDENTIALS")]
    pub nats_credentials: Option<PathBuf>,
    /// A CA certificate for NATS over TLS (`tls://` URLs, or --nats-tls).
    #[arg(long, env = "SKINWIRE_NATS_TLS_CA")]
    pub nats_tls_ca: Option<PathBuf>,
    /// Require TLS to NATS even with a `nats://` URL.
    #[arg(long, env = "SKINWIRE_NATS_TLS")]
    pub nats_tls: bool,
    /// First token of skinwire's NATS subjects and bucket names.
    #[arg(long, env = "SKINWIRE_NATS_PREFIX", default_value = "skinwire")]
    pub nats_prefix: String,
    /// Require `Authorization: Bearer <TOKEN>` on /v1 routes. Repeat (or
    /// separate with commas) to accept several while rotating.
    #[arg(
        long,
        env = "SKINWIRE_TOKEN",
        hide_env_values = true,
        value_delimiter = ','
    )]
    pub token: Vec<String>,
    /// A file of tokens, one per line, `TOKEN` (the shared tenant) or
    /// `TOKEN TENANT` (`#` starts a comment), accepted with those of
    /// --token; keeps tokens out of the process list.
    #[arg(long, env = "SKINWIRE_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// Largest upload (e.g. 256MiB).
    #[arg(long, env = "SKINWIRE_MAX_UPLOAD", default_value = "256MiB", value_parser = parse_size)]
    pub max_upload: usize,
    /// Channels one rig may have open (posters and viewers on them); past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_CHANNELS_PER_RIG", default_value_t = ChannelLimits::default().per_rig)]
    pub max_channels_per_rig: usize,
    /// Channels the server may have open in all; past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_CHANNELS", default_value_t = ChannelLimits::default().total)]
    pub max_channels: usize,
    /// HTTP connections open at once; past it, 503 and close.
    #[arg(long, env = "SKINWIRE_MAX_CONNECTIONS", default_value_t = service::listener::ConnLimits::default().max_connections)]
    pub max_connections: usize,
    /// Time to send a complete request head, and to sit idle between
    /// keep-alive requests, before the connection is closed.
    #[arg(long, env = "SKINWIRE_HEADER_TIMEOUT", default_value = "10s", value_parser = humantime::parse_duration)]
    pub header_timeout: std::time::Duration,
    /// A connection whose writes make no progress for this long (its
    /// client reads nothing) is dropped.
    #[arg(long, env = "SKINWIRE_WRITE_TIMEOUT", default_value = "30s", value_parser = humantime::parse_duration)]
    pub write_timeout: std::time::Duration,
    /// A request body that sends nothing for this long is cut with 408.
    #[arg(long, env = "SKINWIRE_BODY_IDLE_TIMEOUT", default_value = "10s", value_parser = humantime::parse_duration)]
    pub body_idle_timeout: std::time::Duration,
    /// A stream with no client message, or a viewer whose channel has no
    /// poster, for this long is closed with 4008.
    #[arg(long, env = "SKINWIRE_WS_IDLE_TIMEOUT", default_value = "120s", value_parser = humantime::parse_duration)]
    pub ws_idle_timeout: std::time::Duration,
    /// Most bytes a connection may have written and not yet sent
    /// (TCP_NOTSENT_LOWAT): slow viewers then skip frames instead of
    /// queueing them in the kernel; 0 leaves the kernel's default.
    #[arg(long, env = "SKINWIRE_UNSENT_LIMIT", default_value = "256KiB", value_parser = parse_size)]
    pub unsent_limit: usize,
    /// WebSocket sessions (streams and viewers) open at once; past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_WEBSOCKETS", default_value_t = ServiceConfig::default().max_websockets)]
    pub max_websockets: usize,
    /// Most bytes one `deform/batch` answers with; larger batches are 422.
    #[arg(long, env = "SKINWIRE_MAX_BATCH_BYTES", default_value = "16MiB", value_parser = parse_size)]
    pub max_batch_bytes: usize,
    /// Bytes of all upload bodies being read at once; past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_UPLOAD_IN_FLIGHT", default_value = "1GiB", value_parser = parse_size)]
    pub max_upload_in_flight: usize,
    /// Largest body of every other route.
    #[arg(long, env = "SKINWIRE_MAX_BODY", default_value = "1MiB", value_parser = parse_size)]
    pub max_body: usize,
    /// Deadline for a whole request, body included (e.g. 30s).
    #[arg(long, env = "SKINWIRE_REQUEST_TIMEOUT", default_value = "30s", value_parser = humantime::parse_duration)]
    pub request_timeout: std::time::Duration,
    /// Memory for decoded rigs; the least recently used are evicted past it.
    #[arg(long, env = "SKINWIRE_RIG_MEMORY", default_value = "1GiB", value_parser = parse_size)]
    pub rig_memory: usize,
    /// Workspaces per rig (default: worker threads).
    #[arg(long, env = "SKINWIRE_POOL_SIZE")]
    pub pool_size: Option<usize>,
    /// CPU jobs admitted at once; more get 503 with Retry-After (default: 16 per thread).
    #[arg(long, env = "SKINWIRE_MAX_INFLIGHT")]
    pub max_inflight: Option<usize>,
    /// Long CPU jobs (uploads, subdivisions, analyses, bindings) running
    /// at once; past it 503 [default: threads].
    #[arg(long, env = "SKINWIRE_MAX_LONG_JOBS")]
    pub max_long_jobs: Option<usize>,
    /// Long jobs one tenant may run at once (429 past it); 0: half of
    /// --max-long-jobs, rounded up.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_LONG_JOBS", default_value_t = 0)]
    pub tenant_max_long_jobs: usize,
    /// The tenant (a name from --token-file) whose /metrics shows every
    /// series; where tokens name tenants, the others see only their own.
    #[arg(long, env = "SKINWIRE_OPERATOR_TENANT")]
    pub operator_tenant: Option<String>,
    /// Largest client WebSocket message; larger closes with 1009.
    #[arg(long, env = "SKINWIRE_WS_MAX_MESSAGE", default_value = "1MiB", value_parser = parse_size)]
    pub ws_max_message: usize,
    /// Largest client WebSocket frame.
    #[arg(long, env = "SKINWIRE_WS_MAX_FRAME", default_value = "1MiB", value_parser = parse_size)]
    pub ws_max_frame: usize,
    /// Origins allowed by CORS, comma-separated, or `*`; unset disables
    /// CORS. A request whose `Origin` is neither the server's own nor one
    /// of these is refused (403) on every route.
    #[arg(long, env = "SKINWIRE_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
    /// Host names the server answers to, comma-separated (`.example.com`
    /// includes subdomains, `*` any); others get 421. Default: loopback
    /// names for a loopback --addr, any host otherwise.
    #[arg(long, env = "SKINWIRE_ALLOWED_HOSTS", value_delimiter = ',')]
    pub allowed_hosts: Vec<String>,
    /// Time to drain requests and close streams at shutdown.
    #[arg(long, env = "SKINWIRE_SHUTDOWN_GRACE", default_value = "10s", value_parser = humantime::parse_duration)]
    pub shutdown_grace: std::time::Duration,
    /// Import limit: vertices per rig.
    #[arg(long, env = "SKINWIRE_MAX_VERTICES", default_value_t = ImportLimits::default().vertices)]
    pub max_vertices: usize,
    /// Import limit: joints per rig.
    #[arg(long, env = "SKINWIRE_MAX_JOINTS", default_value_t = ImportLimits::default().joints)]
    pub max_joints: usize,
    /// Import limit: influences per vertex.
    #[arg(long, env = "SKINWIRE_MAX_INFLUENCES", default_value_t = ImportLimits::default().influences)]
    pub max_influences: usize,
    /// Import limit: nodes per file.
    #[arg(long, env = "SKINWIRE_MAX_NODES", default_value_t = ImportLimits::default().nodes)]
    pub max_nodes: usize,
    /// Import limit: hierarchy depth.
    #[arg(long, env = "SKINWIRE_MAX_DEPTH", default_value_t = ImportLimits::default().depth)]
    pub max_depth: usize,
    /// Import limit: morph-target deltas per rig (targets × vertices).
    #[arg(long, env = "SKINWIRE_MAX_MORPH_DELTAS", default_value_t = ImportLimits::default().morph_deltas)]
    pub max_morph_deltas: usize,
    /// Import limit: similarity terms a rig's centers of rotation may take
    /// (past it the rig is kept without them, and `cor` is refused on it).
    #[arg(long, env = "SKINWIRE_MAX_CENTER_TERMS", default_value_t = ImportLimits::default().center_terms)]
    pub max_center_terms: u64,
    /// Most triangles a rig made by `POST …/subdivide` may have.
    #[arg(long, env = "SKINWIRE_MAX_SUBDIVIDE_TRIANGLES", default_value_t = ServiceConfig::default().max_subdivide_triangles)]
    pub max_subdivide_triangles: usize,
    /// Most units of work (about a vertex-influence each) one CPU job may
    /// be estimated at; larger jobs are 422 `cost-exceeded` before they
    /// start (ARCHITECTURE.md, "Cost model").
    #[arg(long, env = "SKINWIRE_MAX_JOB_COST", default_value_t = ServiceConfig::default().max_job_cost)]
    pub max_job_cost: u64,
    /// Most bytes of one rig's metadata (names, clips, warnings), kept in
    /// memory while the rig is stored; larger uploads are 422.
    #[arg(long, env = "SKINWIRE_MAX_METADATA", default_value = "256KiB", value_parser = parse_size)]
    pub max_metadata: usize,
    /// Quota: rigs one tenant may store.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_RIGS", default_value_t = Quotas::default().rigs)]
    pub tenant_max_rigs: usize,
    /// Quota: bytes one tenant's rigs may hold in the store.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_STORED_BYTES", default_value = "16GiB", value_parser = parse_size)]
    pub tenant_max_stored_bytes: usize,
    /// Quota: channels one tenant may post on at once.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_CHANNELS", default_value_t = Quotas::default().channels)]
    pub tenant_max_channels: usize,
    /// Quota: WebSocket sessions one tenant may have open.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_WEBSOCKETS", default_value_t = Quotas::default().websockets)]
    pub tenant_max_websockets: usize,
    /// Log format.
    #[arg(long, env = "SKINWIRE_LOG_FORMAT", value_enum, default_value = "text")]
    pub log_format: LogFormat,
}

/// How the service logs.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

/// Parses `1024`, `64KiB`, `256MiB`, `1GiB` (also `KB`/`MB`/`GB` as powers of 1000).
pub fn parse_size(s: &str) -> Result<usize, String> {
    let s = s.trim();
    let split = s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
    let (num, unit) = s.split_at(split);
    let n: usize = num
        .parse()
        .map_err(|_| format!("{s:?} is not a size like 256MiB"))?;
    let mult = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "kib" | "k" => 1 << 10,
        "mib" | "m" => 1 << 20,
        "gib" | "g" => 1 << 30,
        "kb" => 1000,
        "mb" => 1_000_000,
        "gb" => 1_000_000_000,
        _ => {
            return Err(format!(
                "{s:?}: unknown unit {unit:?} (use B, KiB, MiB, GiB)"
            ));
        }
    };
    n.checked_mul(mult)
        .ok_or_else(|| format!("{s:?} is too large"))
}

/// The tokens of `--token` and `--token-file` (`TOKEN` or `TOKEN TENANT`
/// lines), each with its tenant.
fn read_tokens(
    given: &[String],
    file: Option<&std::path::Path>,
) -> Result<Vec<AccessToken>, ServeError> {
    let text = file
        .map(|path| {
            std::fs::read_to_string(path).map_err(|source| ServeError::TokenFile {
                path: path.to_owned(),
                source,
            })
        })
        .transpose()?;
    crate::service::tenant::parse_tokens(given, text.as_deref()).map_err(ServeError::Config)
}

impl ServeOptions {
    /// The service's configuration these options give (ranges clamped,
    /// the token file read, the operator tenant checked).
    pub fn config(&self) -> Result<ServiceConfig, ServeError> {
        let defaults = ServiceConfig::default();
        let config = ServiceConfig {
            max_upload: self.max_upload,
            max_body: self.max_body,
            tokens: read_tokens(&self.token, self.token_file.as_deref())?,
            operator_tenant: self.operator_tenant.clone(),
            request_timeout: self.request_timeout,
            rig_memory_budget: self.rig_memory,
            pool_size: self.pool_size.unwrap_or(defaults.pool_size).max(1),
            max_inflight: self.max_inflight.unwrap_or(defaults.max_inflight).max(1),
            max_long_jobs: self.max_long_jobs.unwrap_or(defaults.max_long_jobs).max(1),
            ws_max_message: self.ws_max_message,
            ws_max_frame: self.ws_max_frame,
            cors_origins: self.cors_origins.clone(),
            allowed_hosts: crate::service::browser::HostPolicy::for_listener(
                &self.allowed_hosts,
                self.addr,
            ),
            import_limits: ImportLimits {
                vertices: self.max_vertices,
                joints: self.max_joints,
                influences: self.max_influences,
                nodes: self.max_nodes,
                depth: self.max_depth,
                morph_deltas: self.max_morph_deltas,
                center_terms: self.max_center_terms,
            },
            max_subdivide_triangles: self.max_subdivide_triangles.max(1),
            max_job_cost: self.max_job_cost.max(1),
            max_upload_in_flight: self.max_upload_in_flight.max(1),
            max_batch_bytes: self.max_batch_bytes.max(1),
            connections: crate::service::listener::ConnLimits {
                max_connections: self.max_connections.max(1),
                header_timeout: self
                    .header_timeout
                    .max(std::time::Duration::from_millis(100)),
                unsent_limit: u32::try_from(self.unsent_limit).map_err(|_| {
                    ServeError::Config(format!(
                        "--unsent-limit {} is over 4 GiB",
                        self.unsent_limit
                    ))
                })?,
                write_timeout: self
                    .write_timeout
                    .max(std::time::Duration::from_millis(100)),
            },
            body_idle_timeout: self
                .body_idle_timeout
                .max(std::time::Duration::from_millis(100)),
            ws_idle_timeout: self
                .ws_idle_timeout
                .max(std::time::Duration::from_millis(100)),
            max_websockets: self.max_websockets.max(1),
            max_metadata_bytes: self.max_metadata.max(1024),
            quotas: Quotas {
                rigs: self.tenant_max_rigs,
                stored_bytes: self.tenant_max_stored_bytes as u64,
                channels: self.tenant_max_channels,
                websockets: self.tenant_max_websockets,
                long_jobs: self.tenant_max_long_jobs,
            },
            ..defaults
        };
        if let Some(op) = &config.operator_tenant
            && !config.tokens.iter().any(|t| t.tenant.as_str() == op)
        {
            return Err(ServeError::Config(format!(
                "--operator-tenant {op:?} is no tenant of --token-file (lines `TOKEN TENANT`)"
            )));
        }
        Ok(config)
    }
}

/// NATS links by URL: the store and the fan-out share one connection when
/// they name the same server.
struct Links<'a> {
    options: &'a ServeOptions,
    open: Vec<(String, Arc<NatsLink>)>,
}

impl Links<'_> {
    /// The link to `spec`'s server and the bucket or name it gives.
    fn link_for(
        &mut self,
        spec: &str,
        default_name: &str,
    ) -> Result<(Arc<NatsLink>, String), ServeError> {
        let a = self.options;
        let (mut opts, name) = NatsOptions::parse(spec, &a.nats_prefix, default_name)
            .map_err(|e| ServeError::Nats(e.to_string()))?;
        opts.credentials = a.nats_credentials.clone();
        opts.tls_ca = a.nats_tls_ca.clone();
        opts.tls_required |= a.nats_tls;
        if let Some((_, l)) = self.open.iter().find(|(u, _)| *u == opts.url) {
            return Ok((Arc::clone(l), name));
        }
        let url = opts.url.clone();
        let link = NatsLink::connect(opts).map_err(|e| ServeError::Nats(e.to_string()))?;
        self.open.push((url, Arc::clone(&link)));
        Ok((link, name))
    }
}

/// Runs the service the options describe on a runtime of its own until
/// it is shut down (SIGTERM or Ctrl-C).
pub fn run(options: &ServeOptions) -> Result<(), ServeError> {
    let addr = options.addr;
    let runtime = server_runtime().map_err(|source| ServeError::Io { addr, source })?;
    // The NATS links connect on a runtime of their own, before this one.
    let composed = start(options)?;
    runtime.block_on(async move {
        let state = composed.into_state()?;
        service::serve(addr, state, options.shutdown_grace)
            .await
            .map_err(|source| ServeError::Io { addr, source })
    })
}

/// A service composed and not yet serving: its configuration, store and
/// channels. [`Composed::into_state`] makes its [`AppState`] (inside a
/// tokio runtime), for [`service::serve`] or for an embedding router.
pub struct Composed {
    config: ServiceConfig,
    store: Arc<dyn RigStore>,
    channels: ChannelLimits,
    fanout_link: Option<Arc<NatsLink>>,
    /// The NATS links opened, by URL, whose counters go to `/metrics`.
    links: Vec<(String, Arc<NatsLink>)>,
}

impl Composed {
    /// The state, with the replica relay on the NATS fan-out if there is
    /// one and the NATS links' counters on `/metrics`. Call it inside a
    /// tokio runtime: the counters are copied by a task.
    pub fn into_state(self) -> Result<AppState, ServeError> {
        let channels = InProcess::with_limits(self.channels);
        let (fanout, nats_fanout): (Arc<dyn FanOut>, Option<Arc<NatsFanOut>>) =
            match self.fanout_link {
                Some(link) => {
                    let f = Arc::new(NatsFanOut::new(channels, link));
                    (Arc::clone(&f) as _, Some(f))
                }
                None => (Arc::new(channels), None),
            };
        let state = AppState::new(self.config, self.store, fanout);
        if let Some(f) = &nats_fanout {
            f.set_relay(service::relay::ServiceRelay::new(&state));
        }
        for (url, link) in &self.links {
            nats_metrics(&state, url, Arc::clone(&link.counters)).map_err(ServeError::Config)?;
        }
        Ok(state)
    }
}

/// Composes the service the options describe: reads the configuration,
/// opens the store and connects to NATS where the options say. Call it
/// outside a tokio runtime: a NATS link connects on a runtime of its own
/// and blocks until it is up (or its start wait passes); then make the
/// state with [`Composed::into_state`] inside the runtime that serves.
pub fn start(options: &ServeOptions) -> Result<Composed, ServeError> {
    let a = options;
    let config = a.config()?;
    let channels = ChannelLimits {
        per_rig: a.max_channels_per_rig.max(1),
        total: a.max_channels.max(1),
    };
    let mut links = Links {
        options: a,
        open: Vec::new(),
    };
    let store: Arc<dyn RigStore> = match &a.store {
        Some(spec) => {
            let (link, bucket) = links.link_for(spec, "rigs")?;
            Arc::new(NatsStore::open(link, &bucket))
        }
        None => Arc::new(FsStore::open(&a.data).map_err(|source| ServeError::Data {
            path: a.data.clone(),
            source,
        })?),
    };
    let fanout_link = match &a.fanout {
        Some(spec) => Some(links.link_for(spec, "rigs")?.0),
        None => None,
    };
    Ok(Composed {
        config,
        store,
        channels,
        fanout_link,
        links: links.open,
    })
}

/// The NATS link's counters on `/metrics` (`skinwire_nats_*{url}`),
/// copied from its atomics once a second.
fn nats_metrics(state: &AppState, url: &str, counters: Arc<NatsCounters>) -> Result<(), String> {
    use prometheus::{IntCounter, Opts};
    use std::sync::atomic::Ordering::Relaxed;
    let counter = |name: &str, help: &str| -> Result<IntCounter, String> {
        let c = IntCounter::with_opts(Opts::new(name, help).const_label("url", url))
            .map_err(|e| e.to_string())?;
        state.metrics.register(Box::new(c.clone()))?;
        Ok(c)
    };
    let round_trips = counter(
        "nats_round_trips_total",
        "Blocking NATS operations (the store's)",
    )?;
    let micros = counter("nats_round_trip_microseconds_total", "Their total time, µs")?;
    let reconnects = counter("nats_reconnects_total", "NATS connections re-established")?;
    let dropped = counter(
        "nats_dropped_messages_total",
        "Fan-out frames not sent, or not received whole",
    )?;
    let published = counter(
        "nats_published_messages_total",
        "Fan-out messages published",
    )?;
    let published_bytes = counter(
        "nats_published_bytes_total",
        "Their payload and header bytes",
    )?;
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(std::time::Duration::from_secs(1));
        loop {
            tick.tick().await;
            for (c, v) in [
                (&round_trips, &counters.round_trips),
                (&micros, &counters.round_trip_micros),
                (&reconnects, &counters.reconnects),
                (&dropped, &counters.dropped),
                (&published, &counters.published_messages),
                (&published_bytes, &counters.published_bytes),
            ] {
                let now = v.load(Relaxed);
                c.inc_by(now.saturating_sub(c.get()));
            }
        }
    });
    Ok(())
}

/// The server's multi-threaded runtime, one worker per core, without the
/// LIFO slot where tokio_unstable allows it (see `.cargo/config.toml`).
fn server_runtime() -> std::io::Result<tokio::runtime::Runtime> {
    let mut builder = tokio::runtime::Builder::new_multi_thread();
    builder.enable_all();
    #[cfg(tokio_unstable)]
    builder.disable_lifo_slot();
    builder.build()
}
