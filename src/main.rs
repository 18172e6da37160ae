//! The `skinwire` command line: `serve`, `inspect`, `export`, `deform`,
//! `subdivide`, `analyze`, `report`, `bench`, `loadtest`, `probe`. Errors go
//! to stderr as one line, with a non-zero exit code.

#[path = "cli/paper.rs"]
mod paper;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use skinwire::request::{self, PoseSource};
use std::sync::Arc;

use skinwire::rig::{self, ImportLimits};
use skinwire::service::tenant::Quotas;
use skinwire::service::{self, AppState, ServiceConfig};
use skinwire::skin::bones_blending::BonesBlendingBinding;
use skinwire::skin::clip::Wrap;
use skinwire::skin::{Frame, JointCache, MethodKind, Pose};
use skinwire::store::FsStore;
use skinwire::streams::InProcess;
use skinwire::wire::bones_blending::BonesBlendingJson;
use skinwire::wire::frame::{self, JsonFrame};
use skinwire::wire::pose::PoseJson;

#[derive(Parser)]
#[command(
    name = "skinwire",
    version,
    about = "Real-time skinned-mesh deformation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    Lbs,
    /// Also spelled `bones_blending`, as in the API.
    #[value(alias = "bones_blending")]
    BonesBlending,
    Dqs,
    Rigid,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    /// The `SKW1` binary frame.
    Frame,
    /// `{"positions": [...], "normals": [...]}`.
    Json,
    /// The posed mesh as a static GLB.
    Glb,
}

/// `skinwire serve`: every flag is also an environment variable.
#[derive(clap::Args, Debug)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "SKINWIRE_ADDR", default_value = "127.0.0.1:8080")]
    addr: std::net::SocketAddr,
    /// Data folder: one sub-folder per rig under rigs/.
    #[arg(long, env = "SKINWIRE_DATA", default_value = "./data")]
    data: PathBuf,
    /// Keep rigs in NATS JetStream instead of --data, shared by replicas:
    /// `nats://HOST:PORT[/BUCKET]` (bucket default `rigs`).
    #[arg(long, env = "SKINWIRE_STORE")]
    store: Option<String>,
    /// Channels that span replicas through NATS: `nats://HOST:PORT`.
    #[arg(long, env = "SKINWIRE_FANOUT")]
    fanout: Option<String>,
    /// A NATS credentials file (JWT and seed).
    #[arg(long, env = "SKINWIRE_NATS_CREDENTIALS")]
    nats_credentials: Option<PathBuf>,
    /// A CA certificate for NATS over TLS (`tls://` URLs, or --nats-tls).
    #[arg(long, env = "SKINWIRE_NATS_TLS_CA")]
    nats_tls_ca: Option<PathBuf>,
    /// Require TLS to NATS even with a `nats://` URL.
    #[arg(long, env = "SKINWIRE_NATS_TLS")]
    nats_tls: bool,
    /// First token of skinwire's NATS subjects and bucket names.
    #[arg(long, env = "SKINWIRE_NATS_PREFIX", default_value = "skinwire")]
    nats_prefix: String,
    /// Require `Authorization: Bearer <TOKEN>` on /v1 routes. Repeat (or
    /// separate with commas) to accept several while rotating.
    #[arg(
        long,
        env = "SKINWIRE_TOKEN",
        hide_env_values = true,
        value_delimiter = ','
    )]
    token: Vec<String>,
    /// A file of tokens, one per line, `TOKEN` (the shared tenant) or
    /// `TOKEN TENANT` (`#` starts a comment), accepted with those of
    /// --token; keeps tokens out of the process list.
    #[arg(long, env = "SKINWIRE_TOKEN_FILE")]
    token_file: Option<PathBuf>,
    /// Largest upload (e.g. 256MiB).
    #[arg(long, env = "SKINWIRE_MAX_UPLOAD", default_value = "256MiB", value_parser = parse_size)]
    max_upload: usize,
    /// Channels one rig may have open (posters and viewers on them); past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_CHANNELS_PER_RIG", default_value_t = skinwire::streams::ChannelLimits::default().per_rig)]
    max_channels_per_rig: usize,
    /// Channels the server may have open in all; past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_CHANNELS", default_value_t = skinwire::streams::ChannelLimits::default().total)]
    max_channels: usize,
    /// HTTP connections open at once; past it, 503 and close.
    #[arg(long, env = "SKINWIRE_MAX_CONNECTIONS", default_value_t = skinwire::service::listener::ConnLimits::default().max_connections)]
    max_connections: usize,
    /// Time to send a complete request head, and to sit idle between
    /// keep-alive requests, before the connection is closed.
    #[arg(long, env = "SKINWIRE_HEADER_TIMEOUT", default_value = "10s", value_parser = humantime::parse_duration)]
    header_timeout: std::time::Duration,
    /// A connection whose writes make no progress for this long (its
    /// client reads nothing) is dropped.
    #[arg(long, env = "SKINWIRE_WRITE_TIMEOUT", default_value = "30s", value_parser = humantime::parse_duration)]
    write_timeout: std::time::Duration,
    /// A request body that sends nothing for this long is cut with 408.
    #[arg(long, env = "SKINWIRE_BODY_IDLE_TIMEOUT", default_value = "10s", value_parser = humantime::parse_duration)]
    body_idle_timeout: std::time::Duration,
    /// A stream with no client message, or a viewer whose channel has no
    /// poster, for this long is closed with 4008.
    #[arg(long, env = "SKINWIRE_WS_IDLE_TIMEOUT", default_value = "120s", value_parser = humantime::parse_duration)]
    ws_idle_timeout: std::time::Duration,
    /// Most bytes a connection may have written and not yet sent
    /// (TCP_NOTSENT_LOWAT): slow viewers then skip frames instead of
    /// queueing them in the kernel; 0 leaves the kernel's default.
    #[arg(long, env = "SKINWIRE_UNSENT_LIMIT", default_value = "256KiB", value_parser = parse_size)]
    unsent_limit: usize,
    /// WebSocket sessions (streams and viewers) open at once; past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_WEBSOCKETS", default_value_t = ServiceConfig::default().max_websockets)]
    max_websockets: usize,
    /// Most bytes one `deform/batch` answers with; larger batches are 422.
    #[arg(long, env = "SKINWIRE_MAX_BATCH_BYTES", default_value = "16MiB", value_parser = parse_size)]
    max_batch_bytes: usize,
    /// Bytes of all upload bodies being read at once; past it, 503.
    #[arg(long, env = "SKINWIRE_MAX_UPLOAD_IN_FLIGHT", default_value = "1GiB", value_parser = parse_size)]
    max_upload_in_flight: usize,
    /// Largest body of every other route.
    #[arg(long, env = "SKINWIRE_MAX_BODY", default_value = "1MiB", value_parser = parse_size)]
    max_body: usize,
    /// Deadline for a whole request, body included (e.g. 30s).
    #[arg(long, env = "SKINWIRE_REQUEST_TIMEOUT", default_value = "30s", value_parser = humantime::parse_duration)]
    request_timeout: std::time::Duration,
    /// Memory for decoded rigs; the least recently used are evicted past it.
    #[arg(long, env = "SKINWIRE_RIG_MEMORY", default_value = "1GiB", value_parser = parse_size)]
    rig_memory: usize,
    /// Workspaces per rig (default: worker threads).
    #[arg(long, env = "SKINWIRE_POOL_SIZE")]
    pool_size: Option<usize>,
    /// CPU jobs admitted at once; more get 503 with Retry-After (default: 16 per thread).
    #[arg(long, env = "SKINWIRE_MAX_INFLIGHT")]
    max_inflight: Option<usize>,
    /// Long CPU jobs (uploads, subdivisions, analyses, bindings) running
    /// at once; past it 503 [default: threads].
    #[arg(long, env = "SKINWIRE_MAX_LONG_JOBS")]
    max_long_jobs: Option<usize>,
    /// Long jobs one tenant may run at once (429 past it); 0: half of
    /// --max-long-jobs, rounded up.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_LONG_JOBS", default_value_t = 0)]
    tenant_max_long_jobs: usize,
    /// The tenant (a name from --token-file) whose /metrics shows every
    /// series; where tokens name tenants, the others see only their own.
    #[arg(long, env = "SKINWIRE_OPERATOR_TENANT")]
    operator_tenant: Option<String>,
    /// Largest client WebSocket message; larger closes with 1009.
    #[arg(long, env = "SKINWIRE_WS_MAX_MESSAGE", default_value = "1MiB", value_parser = parse_size)]
    ws_max_message: usize,
    /// Largest client WebSocket frame.
    #[arg(long, env = "SKINWIRE_WS_MAX_FRAME", default_value = "1MiB", value_parser = parse_size)]
    ws_max_frame: usize,
    /// Origins allowed by CORS, comma-separated, or `*`; unset disables
    /// CORS. A request whose `Origin` is neither the server's own nor one
    /// of these is refused (403) on every route.
    #[arg(long, env = "SKINWIRE_CORS_ORIGINS", value_delimiter = ',')]
    cors_origins: Vec<String>,
    /// Host names the server answers to, comma-separated (`.example.com`
    /// includes subdomains, `*` any); others get 421. Default: loopback
    /// names for a loopback --addr, any host otherwise.
    #[arg(long, env = "SKINWIRE_ALLOWED_HOSTS", value_delimiter = ',')]
    allowed_hosts: Vec<String>,
    /// Time to drain requests and close streams at shutdown.
    #[arg(long, env = "SKINWIRE_SHUTDOWN_GRACE", default_value = "10s", value_parser = humantime::parse_duration)]
    shutdown_grace: std::time::Duration,
    /// Import limit: vertices per rig.
    #[arg(long, env = "SKINWIRE_MAX_VERTICES", default_value_t = ImportLimits::default().vertices)]
    max_vertices: usize,
    /// Import limit: joints per rig.
    #[arg(long, env = "SKINWIRE_MAX_JOINTS", default_value_t = ImportLimits::default().joints)]
    max_joints: usize,
    /// Import limit: influences per vertex.
    #[arg(long, env = "SKINWIRE_MAX_INFLUENCES", default_value_t = ImportLimits::default().influences)]
    max_influences: usize,
    /// Import limit: nodes per file.
    #[arg(long, env = "SKINWIRE_MAX_NODES", default_value_t = ImportLimits::default().nodes)]
    max_nodes: usize,
    /// Import limit: hierarchy depth.
    #[arg(long, env = "SKINWIRE_MAX_DEPTH", default_value_t = ImportLimits::default().depth)]
    max_depth: usize,
    /// Most triangles a rig made by `POST …/subdivide` may have.
    #[arg(long, env = "SKINWIRE_MAX_SUBDIVIDE_TRIANGLES", default_value_t = ServiceConfig::default().max_subdivide_triangles)]
    max_subdivide_triangles: usize,
    /// Most units of work (about a vertex-influence each) one CPU job may
    /// be estimated at; larger jobs are 422 `cost-exceeded` before they
    /// start (ARCHITECTURE.md, "Cost model").
    #[arg(long, env = "SKINWIRE_MAX_JOB_COST", default_value_t = ServiceConfig::default().max_job_cost)]
    max_job_cost: u64,
    /// Most bytes of one rig's metadata (names, clips, warnings), kept in
    /// memory while the rig is stored; larger uploads are 422.
    #[arg(long, env = "SKINWIRE_MAX_METADATA", default_value = "256KiB", value_parser = parse_size)]
    max_metadata: usize,
    /// Quota: rigs one tenant may store.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_RIGS", default_value_t = Quotas::default().rigs)]
    tenant_max_rigs: usize,
    /// Quota: bytes one tenant's rigs may hold in the store.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_STORED_BYTES", default_value = "16GiB", value_parser = parse_size)]
    tenant_max_stored_bytes: usize,
    /// Quota: channels one tenant may post on at once.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_CHANNELS", default_value_t = Quotas::default().channels)]
    tenant_max_channels: usize,
    /// Quota: WebSocket sessions one tenant may have open.
    #[arg(long, env = "SKINWIRE_TENANT_MAX_WEBSOCKETS", default_value_t = Quotas::default().websockets)]
    tenant_max_websockets: usize,
    /// Log format.
    #[arg(long, env = "SKINWIRE_LOG_FORMAT", value_enum, default_value = "text")]
    log_format: LogFormat,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

/// Parses `1024`, `64KiB`, `256MiB`, `1GiB` (also `KB`/`MB`/`GB` as powers of 1000).
fn parse_size(s: &str) -> Result<usize, String> {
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

#[derive(Subcommand)]
enum Command {
    /// Run the HTTP and WebSocket service on a data folder.
    Serve(Box<ServeArgs>),
    /// Print a rig's summary (vertices, triangles, joints, clips, warnings) as JSON.
    Inspect {
        /// A GLB or self-contained glTF file.
        file: PathBuf,
    },
    /// Write a rig as skinwire stores it: a skinned GLB with joints, weights,
    /// inverse bind matrices, clips, materials and textures.
    Export {
        /// A GLB or self-contained glTF file.
        file: PathBuf,
        /// Output GLB.
        #[arg(long)]
        out: PathBuf,
    },
    /// Deform a rig offline, through the same core as the service.
    Deform(DeformArgs),
    /// Subdivide the triangles near joints (paper §3, 1:3 or 1:4) into a new skinned GLB.
    Subdivide(paper::SubdivideArgs),
    /// Measure skin quality (curvature, distance, volume) per method and joint, as JSON.
    Analyze(paper::AnalyzeArgs),
    /// Reproduce the paper's experiments (Figs. 8, 9, 11, Tables 1–2) into a folder.
    Report(paper::ReportArgs),
    /// Exit 0 if a URL answers 2xx (the container health check).
    Probe {
        /// What to fetch.
        #[arg(long, default_value = "http://127.0.0.1:8080/healthz")]
        url: String,
    },
    /// Drive a running server over loopback and report throughput and latency.
    Loadtest {
        /// The server.
        #[arg(long, default_value = "http://127.0.0.1:8080")]
        url: String,
        /// A rig to test (repeatable); default uploads CesiumMan and a synthetic rig.
        #[arg(long)]
        rig: Vec<String>,
        /// Bearer token.
        #[arg(long, env = "SKINWIRE_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// Time per measurement.
        #[arg(long, default_value = "3s", value_parser = humantime::parse_duration)]
        duration: std::time::Duration,
        /// REST concurrency levels.
        #[arg(long, value_delimiter = ',', default_value = "1,8,32")]
        clients: Vec<usize>,
        /// Vertices of the synthetic rig.
        #[arg(long, default_value_t = 100_000)]
        synthetic_vertices: usize,
        /// Viewers in the fan-out measurement.
        #[arg(long, default_value_t = 16)]
        viewers: usize,
        /// Frame rate of the fan-out poster.
        #[arg(long, default_value_t = 60.0)]
        fanout_fps: f64,
        /// Instead of everything above: one viewer watching a poster that
        /// plays a clip at --link-fps, per encoding (frames/s received,
        /// pose-to-frame latency), for a server across a real or shaped
        /// link (`tools/shaped-link.sh`). Uploads a humanoid of
        /// --synthetic-vertices unless --rig names one.
        #[arg(long)]
        link: bool,
        /// The link run's poster rate, poses per second.
        #[arg(long, default_value_t = 30.0)]
        link_fps: f64,
        /// The link run's encodings.
        #[arg(long, value_delimiter = ',', default_value = "f32,q16,mq16")]
        encodings: Vec<String>,
        /// The link run's frames carry normals.
        #[arg(long)]
        normals: bool,
        /// Instead of everything above: replicas on NATS. The other
        /// replicas' URLs (comma-separated); --url is the first, where rigs
        /// are uploaded and the fan-out poster posts. REST throughput over
        /// 1..n replicas (--clients' largest value, spread round-robin),
        /// fan-out latency on one replica and across NATS at --link-fps,
        /// NATS bytes per frame.
        #[arg(long, value_delimiter = ',')]
        replicas: Vec<String>,
        /// With --replicas: a NATS server on which to measure both fan-out
        /// designs (frames and poses) side by side.
        #[arg(long)]
        nats: Option<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Posters and viewers on one rig for a long time, some viewers never
    /// reading: delivered frames, errors, latency, the others' rate with
    /// and without the stuck viewers, the server's peak RSS. Exits 1 when a
    /// figure misses its bound.
    Soak {
        /// The server.
        #[arg(long, default_value = "http://127.0.0.1:8080")]
        url: String,
        /// Bearer token.
        #[arg(long, env = "SKINWIRE_TOKEN", hide_env_values = true)]
        token: Option<String>,
        /// The rig; default uploads CesiumMan.
        #[arg(long)]
        rig: Option<String>,
        /// Posting streams (one channel each).
        #[arg(long, default_value_t = 32)]
        posters: usize,
        /// Viewers in all, the stuck ones included.
        #[arg(long, default_value_t = 64)]
        viewers: usize,
        /// Viewers that connect and never read.
        #[arg(long, default_value_t = 16)]
        stuck: usize,
        /// Each poster's frame rate.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// The phase without stuck viewers.
        #[arg(long, default_value = "20s", value_parser = humantime::parse_duration)]
        baseline: std::time::Duration,
        /// The phase with them.
        #[arg(long, default_value = "60s", value_parser = humantime::parse_duration)]
        duration: std::time::Duration,
        /// The server's pid, to check its peak RSS.
        #[arg(long)]
        server_pid: Option<u32>,
        /// Largest server peak RSS that passes (measured: 15–20 MiB on
        /// CesiumMan; the bound leaves room for allocator growth).
        #[arg(long, default_value = "128MiB", value_parser = parse_size)]
        max_rss: usize,
        /// Smallest ratio of the readers' rate with stuck viewers to without.
        #[arg(long, default_value_t = 0.8)]
        min_ratio: f64,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Time every skinning method on synthetic meshes (one run, ratios within it).
    Bench {
        /// Mesh size; default runs 10k, 100k and 1M.
        #[arg(long)]
        vertices: Option<usize>,
        /// Threads; default runs 1 and all.
        #[arg(long)]
        threads: Option<usize>,
        /// Print JSON: `{backend, cpu, rows, meshes}`, one object per row.
        #[arg(long)]
        json: bool,
        /// Minimum milliseconds per row.
        #[arg(long, default_value_t = 300)]
        min_ms: u64,
        /// Mesh kinds for the path rows (chain, random, realistic), or `none`.
        #[arg(long, value_delimiter = ',', default_value = "chain,random,realistic")]
        meshes: Vec<String>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Serve(args) => serve(*args),
        Command::Inspect { file } => inspect(&file),
        Command::Export { file, out } => load_rig(&file).and_then(|rig| {
            std::fs::write(&out, rig::export::rig_glb(&rig))
                .map_err(|e| format!("{}: {e}", out.display()))
        }),
        Command::Deform(args) => deform(args),
        Command::Subdivide(args) => paper::subdivide(args),
        Command::Analyze(args) => paper::analyze(args),
        Command::Report(args) => paper::report(args),
        Command::Probe { url } => probe(&url),
        Command::Loadtest {
            url,
            rig,
            token,
            duration,
            clients,
            synthetic_vertices,
            link_fps,
            replicas,
            nats,
            json,
            ..
        } if !replicas.is_empty() => {
            let config = skinwire::loadtest::replicas::ReplicasConfig {
                urls: std::iter::once(url).chain(replicas).collect(),
                token,
                rigs: rig,
                synthetic_vertices,
                duration,
                clients: clients.iter().copied().max().unwrap_or(16),
                fps: link_fps,
                nats,
            };
            let run = skinwire::loadtest::replicas::run(&config, |m| {
                eprintln!("loadtest --replicas: {m}")
            });
            measure(run, json, |r| skinwire::loadtest::replicas::table(r)).map(drop)
        }
        Command::Loadtest {
            url,
            rig,
            token,
            duration,
            synthetic_vertices,
            link: true,
            link_fps,
            encodings,
            normals,
            json,
            ..
        } => link(
            skinwire::loadtest::link::LinkConfig {
                url,
                token,
                rig: rig.into_iter().next(),
                vertices: synthetic_vertices,
                fps: link_fps,
                duration,
                encodings: Vec::new(),
                normals,
            },
            &encodings,
            json,
        ),
        Command::Loadtest {
            url,
            rig,
            token,
            duration,
            clients,
            synthetic_vertices,
            viewers,
            fanout_fps,
            link: false,
            json,
            ..
        } => loadtest(
            skinwire::loadtest::LoadConfig {
                url,
                rigs: rig,
                token,
                duration,
                clients,
                synthetic_vertices,
                viewers,
                fanout_fps,
            },
            json,
        ),
        Command::Soak {
            url,
            token,
            rig,
            posters,
            viewers,
            stuck,
            fps,
            baseline,
            duration,
            server_pid,
            max_rss,
            min_ratio,
            json,
        } => soak(
            skinwire::soak::SoakConfig {
                url,
                token,
                rig,
                posters,
                viewers,
                stuck,
                fps,
                baseline,
                duration,
                server_pid,
                max_rss: max_rss as u64,
                min_ratio,
            },
            json,
        ),
        Command::Bench {
            vertices,
            threads,
            json,
            min_ms,
            meshes,
        } => bench(vertices, threads, json, min_ms, &meshes),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skinwire: {e}");
            ExitCode::FAILURE
        }
    }
}

fn bench(
    vertices: Option<usize>,
    threads: Option<usize>,
    json: bool,
    min_ms: u64,
    meshes: &[String],
) -> Result<(), String> {
    let mut config = skinwire::bench::BenchConfig::standard(threads);
    if let Some(n) = vertices {
        config.sizes = vec![n];
    }
    config.min_time = std::time::Duration::from_millis(min_ms);
    config.mesh_kinds = meshes
        .iter()
        .filter(|m| m.as_str() != "none")
        .map(|m| {
            skinwire::procedural::MeshKind::parse(m).ok_or_else(|| {
                format!("--meshes: {m:?} is not one of chain, random, realistic, none")
            })
        })
        .collect::<Result<_, _>>()?;
    let report = skinwire::bench::run(&config, |msg| eprintln!("bench: {msg}"))?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

fn read(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

fn load_rig(path: &Path) -> Result<rig::Rig, String> {
    let bytes = read(path)?;
    rig::import(&bytes, &ImportLimits::default()).map_err(|e| format!("{}: {e}", path.display()))
}

fn inspect(file: &Path) -> Result<(), String> {
    let rig = load_rig(file)?;
    let mut summary = serde_json::to_value(rig.summary()).map_err(|e| e.to_string())?;
    // Which LBS path the mesh takes, and why (issue 11): the service makes
    // the same choice when it loads the rig.
    let layout = rig.mesh.set_layout();
    let (path, why) = layout.choose();
    let (positions_path, positions_why) = layout.choose_for(false);
    summary["lbs_path"] = serde_json::json!({
        "path": path.as_str(),
        "why": why,
        "positions_only": { "path": positions_path.as_str(), "why": positions_why },
        "joint_sets": layout.sets,
        "mean_run": layout.mean_run,
        "fill": layout.fill,
    });
    let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    println!("{text}");
    Ok(())
}

/// `skinwire deform`.
#[derive(clap::Args)]
struct DeformArgs {
    /// A GLB or self-contained glTF file.
    #[arg(long)]
    rig: PathBuf,
    /// A pose: {"joints": {"<name or index>": {"rotation": [x,y,z,w], ...}}}.
    #[arg(long, conflicts_with = "animation")]
    pose: Option<PathBuf>,
    /// A clip of the rig, by name or index.
    #[arg(long, requires = "time")]
    animation: Option<String>,
    /// Seconds into the clip (clamped to its keys).
    #[arg(long)]
    time: Option<f32>,
    /// Skinning method.
    #[arg(long, value_enum, default_value = "lbs")]
    method: MethodArg,
    /// Bones-blending configuration: {"binding": "geometric"|"weights", "joints": [...]}.
    #[arg(long)]
    bones_blending: Option<PathBuf>,
    /// Compute normals too.
    #[arg(long)]
    normals: bool,
    /// Output format.
    #[arg(long, value_enum, default_value = "frame")]
    format: FormatArg,
    /// Output file.
    #[arg(long)]
    out: PathBuf,
}

fn deform(a: DeformArgs) -> Result<(), String> {
    let rig = load_rig(&a.rig)?;
    let skel = rig.mesh.skeleton();
    let config = match &a.bones_blending {
        Some(path) => BonesBlendingJson::from_slice(&read(path)?)
            .map_err(|e| format!("{}: {e}", path.display()))?,
        None => BonesBlendingJson::default(),
    };
    let resolved = config
        .resolve(skel)
        .map_err(|e| format!("bones blending: {e}"))?;
    let binding = BonesBlendingBinding::build(&rig.mesh, &resolved).map_err(|e| e.to_string())?;
    let pose_json;
    let source = match (&a.pose, &a.animation) {
        (Some(path), _) => {
            pose_json = PoseJson::from_slice(&read(path)?)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            PoseSource::Pose(&pose_json)
        }
        (None, Some(clip)) => PoseSource::Clip {
            clip: rig::ClipSel::NameOrIndex(clip),
            time: a.time.unwrap_or(0.0),
            wrap: Wrap::Clamp,
        },
        (None, None) => return Err("give --pose FILE or --animation NAME --time SECONDS".into()),
    };
    let kind = match a.method {
        MethodArg::Lbs => MethodKind::Lbs,
        MethodArg::BonesBlending => MethodKind::BonesBlending,
        MethodArg::Dqs => MethodKind::Dqs,
        MethodArg::Rigid => MethodKind::Rigid,
    };
    let mut pose = Pose::for_skeleton(skel);
    let mut cache = JointCache::new(skel);
    let mut frame = Frame::new(rig.mesh.vertex_count(), a.normals);
    request::run(
        &rig,
        &binding,
        source,
        request::Settings::new(kind, a.normals),
        &mut pose,
        &mut cache,
        &mut frame,
    )
    .map_err(|e| e.to_string())?;
    if !matches!(a.format, FormatArg::Frame) && !frame::all_finite(&frame) {
        return Err(
            "the pose deforms vertices beyond f32 range (a scale or translation is too large); \
                    --format frame carries them as IEEE floats"
                .into(),
        );
    }
    let bytes = match a.format {
        FormatArg::Frame => {
            let mut out = Vec::new();
            frame::encode(0, &frame, &mut out);
            out
        }
        FormatArg::Json => serde_json::to_vec(&JsonFrame::of(&frame)).map_err(|e| e.to_string())?,
        FormatArg::Glb => rig::export::posed_glb(&rig, &frame),
    };
    std::fs::write(&a.out, bytes).map_err(|e| format!("{}: {e}", a.out.display()))
}

/// The tokens of `--token` and `--token-file` (`TOKEN` or `TOKEN TENANT`
/// lines), each with its tenant.
fn read_tokens(
    given: &[String],
    file: Option<&std::path::Path>,
) -> Result<Vec<skinwire::service::tenant::AccessToken>, String> {
    let text = file
        .map(|path| {
            std::fs::read_to_string(path)
                .map_err(|e| format!("--token-file {}: {e}", path.display()))
        })
        .transpose()?;
    skinwire::service::tenant::parse_tokens(given, text.as_deref())
}

fn serve(a: ServeArgs) -> Result<(), String> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("info,tower_http=warn,async_nats=warn")
    });
    let builder = tracing_subscriber::fmt().with_env_filter(filter);
    match a.log_format {
        LogFormat::Text => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
    let defaults = ServiceConfig::default();
    let config = ServiceConfig {
        max_upload: a.max_upload,
        max_body: a.max_body,
        tokens: read_tokens(&a.token, a.token_file.as_deref())?,
        operator_tenant: a.operator_tenant.clone(),
        request_timeout: a.request_timeout,
        rig_memory_budget: a.rig_memory,
        pool_size: a.pool_size.unwrap_or(defaults.pool_size).max(1),
        max_inflight: a.max_inflight.unwrap_or(defaults.max_inflight).max(1),
        max_long_jobs: a.max_long_jobs.unwrap_or(defaults.max_long_jobs).max(1),
        ws_max_message: a.ws_max_message,
        ws_max_frame: a.ws_max_frame,
        cors_origins: a.cors_origins,
        allowed_hosts: skinwire::service::browser::HostPolicy::for_listener(
            &a.allowed_hosts,
            a.addr,
        ),
        import_limits: ImportLimits {
            vertices: a.max_vertices,
            joints: a.max_joints,
            influences: a.max_influences,
            nodes: a.max_nodes,
            depth: a.max_depth,
        },
        max_subdivide_triangles: a.max_subdivide_triangles.max(1),
        max_job_cost: a.max_job_cost.max(1),
        max_upload_in_flight: a.max_upload_in_flight.max(1),
        max_batch_bytes: a.max_batch_bytes.max(1),
        connections: skinwire::service::listener::ConnLimits {
            max_connections: a.max_connections.max(1),
            header_timeout: a.header_timeout.max(std::time::Duration::from_millis(100)),
            unsent_limit: u32::try_from(a.unsent_limit)
                .map_err(|_| format!("--unsent-limit {} is over 4 GiB", a.unsent_limit))?,
            write_timeout: a.write_timeout.max(std::time::Duration::from_millis(100)),
        },
        body_idle_timeout: a
            .body_idle_timeout
            .max(std::time::Duration::from_millis(100)),
        ws_idle_timeout: a.ws_idle_timeout.max(std::time::Duration::from_millis(100)),
        max_websockets: a.max_websockets.max(1),
        max_metadata_bytes: a.max_metadata.max(1024),
        quotas: Quotas {
            rigs: a.tenant_max_rigs,
            stored_bytes: a.tenant_max_stored_bytes as u64,
            channels: a.tenant_max_channels,
            websockets: a.tenant_max_websockets,
            long_jobs: a.tenant_max_long_jobs,
        },
        ..defaults
    };
    if let Some(op) = &config.operator_tenant
        && !config.tokens.iter().any(|t| t.tenant.as_str() == op)
    {
        return Err(format!(
            "--operator-tenant {op:?} is no tenant of --token-file (lines `TOKEN TENANT`)"
        ));
    }
    let channel_limits = (a.max_channels_per_rig.max(1), a.max_channels.max(1));
    // One NATS connection for the store and the fan-out, when both use the
    // same server.
    let mut links: Vec<(String, Arc<skinwire::nats::NatsLink>)> = Vec::new();
    let mut link_for = |spec: &str,
                        default_name: &str|
     -> Result<(Arc<skinwire::nats::NatsLink>, String), String> {
        let (mut opts, name) =
            skinwire::nats::NatsOptions::parse(spec, &a.nats_prefix, default_name)
                .map_err(|e| e.to_string())?;
        opts.credentials = a.nats_credentials.clone();
        opts.tls_ca = a.nats_tls_ca.clone();
        opts.tls_required |= a.nats_tls;
        if let Some((_, l)) = links.iter().find(|(u, _)| *u == opts.url) {
            return Ok((Arc::clone(l), name));
        }
        let url = opts.url.clone();
        let link = skinwire::nats::NatsLink::connect(opts).map_err(|e| e.to_string())?;
        links.push((url, Arc::clone(&link)));
        Ok((link, name))
    };
    let store: Arc<dyn skinwire::store::RigStore> = match &a.store {
        Some(spec) => {
            let (link, bucket) = link_for(spec, "rigs")?;
            Arc::new(skinwire::store::NatsStore::open(link, &bucket))
        }
        None => Arc::new(
            FsStore::open(&a.data).map_err(|e| format!("data folder {}: {e}", a.data.display()))?,
        ),
    };
    let fanout_link = match &a.fanout {
        Some(spec) => Some(link_for(spec, "rigs")?.0),
        None => None,
    };
    let runtime = server_runtime().map_err(|e| e.to_string())?;
    runtime.block_on(async move {
        let channels = InProcess::with_limits(skinwire::streams::ChannelLimits {
            per_rig: channel_limits.0,
            total: channel_limits.1,
        });
        type Fans = (
            Arc<dyn skinwire::streams::FanOut>,
            Option<Arc<skinwire::streams::NatsFanOut>>,
        );
        let (fanout, nats_fanout): Fans = match fanout_link {
            Some(link) => {
                let f = Arc::new(skinwire::streams::NatsFanOut::new(channels, link));
                (Arc::clone(&f) as _, Some(f))
            }
            None => (Arc::new(channels), None),
        };
        let state = AppState::new(config, store, fanout);
        if let Some(f) = &nats_fanout {
            f.set_relay(service::relay::ServiceRelay::new(&state));
        }
        for (url, link) in &links {
            nats_metrics(&state, url, Arc::clone(&link.counters))?;
        }
        service::serve(a.addr, state, a.shutdown_grace)
            .await
            .map_err(|e| format!("serve on {}: {e}", a.addr))
    })
}

/// The NATS link's counters on `/metrics` (`skinwire_nats_*{url}`),
/// copied from its atomics once a second.
fn nats_metrics(
    state: &AppState,
    url: &str,
    counters: Arc<skinwire::nats::NatsCounters>,
) -> Result<(), String> {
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

/// Runs a client-side measurement on a runtime of its own and prints its
/// report: JSON, or the table `table` makes.
fn measure<T: serde::Serialize>(
    run: impl std::future::Future<Output = Result<T, String>>,
    json: bool,
    table: impl Fn(&T) -> String,
) -> Result<T, String> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let report = runtime.block_on(run)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", table(&report));
    }
    Ok(report)
}

fn loadtest(config: skinwire::loadtest::LoadConfig, json: bool) -> Result<(), String> {
    let run = skinwire::loadtest::run(&config, |m| eprintln!("loadtest: {m}"));
    measure(run, json, |r| skinwire::loadtest::table(r)).map(drop)
}

fn link(
    mut config: skinwire::loadtest::link::LinkConfig,
    encodings: &[String],
    json: bool,
) -> Result<(), String> {
    config.encodings = encodings
        .iter()
        .map(|e| {
            skinwire::loadtest::link::LinkEncoding::parse(e)
                .ok_or_else(|| format!("--encodings: {e:?} is not f32, q16 or mq16"))
        })
        .collect::<Result<_, _>>()?;
    if !(config.fps.is_finite() && (0.1..=1000.0).contains(&config.fps)) {
        return Err(format!("--link-fps {} is not in 0.1..=1000", config.fps));
    }
    let run = skinwire::loadtest::link::run(&config, |m| eprintln!("loadtest --link: {m}"));
    measure(run, json, |r| skinwire::loadtest::link::table(r)).map(drop)
}

fn soak(config: skinwire::soak::SoakConfig, json: bool) -> Result<(), String> {
    let run = skinwire::soak::run(&config, |m| eprintln!("soak: {m}"));
    let report = measure(run, json, skinwire::soak::table)?;
    if report.passed {
        Ok(())
    } else {
        Err(format!("soak failed: {}", report.failures.join("; ")))
    }
}

fn probe(url: &str) -> Result<(), String> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let status = runtime.block_on(async {
        tokio::time::timeout(
            std::time::Duration::from_secs(3),
            skinwire::loadtest::get_status(url),
        )
        .await
        .map_err(|_| format!("{url}: no answer within 3 s"))?
    })?;
    if (200..300).contains(&status) {
        Ok(())
    } else {
        Err(format!("{url}: status {status}"))
    }
}
