//! `skinwire bench`, `loadtest`, `soak`: the measuring tools of
//! `skinwire-tools`, which a server built without the `tools` feature
//! leaves out. Each parses its flags into the tool's configuration once.

use skinwire::deployment::parse_size;
use skinwire::loadtest::{self, link, replicas};
use skinwire::{bench, procedural, soak};

/// `skinwire loadtest`.
#[derive(clap::Args)]
pub struct LoadtestArgs {
    /// The server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// A rig to test (repeatable); default uploads CesiumMan and a synthetic rig.
    #[arg(long)]
    pub rig: Vec<String>,
    /// Bearer token.
    #[arg(long, env = "SKINWIRE_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Time per measurement.
    #[arg(long, default_value = "3s", value_parser = humantime::parse_duration)]
    pub duration: std::time::Duration,
    /// REST concurrency levels.
    #[arg(long, value_delimiter = ',', default_value = "1,8,32")]
    pub clients: Vec<usize>,
    /// Vertices of the synthetic rig.
    #[arg(long, default_value_t = 100_000)]
    pub synthetic_vertices: usize,
    /// Viewers in the fan-out measurement.
    #[arg(long, default_value_t = 16)]
    pub viewers: usize,
    /// Frame rate of the fan-out poster.
    #[arg(long, default_value_t = 60.0)]
    pub fanout_fps: f64,
    /// Instead of everything above: one viewer watching a poster that
    /// plays a clip at --link-fps, per encoding (frames/s received,
    /// pose-to-frame latency), for a server across a real or shaped
    /// link (`tools/shaped-link.sh`). Uploads a humanoid of
    /// --synthetic-vertices unless --rig names one.
    #[arg(long)]
    pub link: bool,
    /// The link run's poster rate, poses per second.
    #[arg(long, default_value_t = 30.0)]
    pub link_fps: f64,
    /// The link run's encodings.
    #[arg(long, value_delimiter = ',', default_value = "f32,q16,mq16")]
    pub encodings: Vec<String>,
    /// The link run's frames carry normals.
    #[arg(long)]
    pub normals: bool,
    /// Instead of everything above: replicas on NATS. The other
    /// replicas' URLs (comma-separated); --url is the first, where rigs
    /// are uploaded and the fan-out poster posts. REST throughput over
    /// 1..n replicas (--clients' largest value, spread round-robin),
    /// fan-out latency on one replica and across NATS at --link-fps,
    /// NATS bytes per frame.
    #[arg(long, value_delimiter = ',')]
    pub replicas: Vec<String>,
    /// With --replicas: a NATS server on which to measure both fan-out
    /// designs (frames and poses) side by side.
    #[arg(long)]
    pub nats: Option<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `skinwire soak`.
#[derive(clap::Args)]
pub struct SoakArgs {
    /// The server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// Bearer token.
    #[arg(long, env = "SKINWIRE_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// The rig; default uploads CesiumMan.
    #[arg(long)]
    pub rig: Option<String>,
    /// Posting streams (one channel each).
    #[arg(long, default_value_t = 32)]
    pub posters: usize,
    /// Viewers in all, the stuck ones included.
    #[arg(long, default_value_t = 64)]
    pub viewers: usize,
    /// Viewers that connect and never read.
    #[arg(long, default_value_t = 16)]
    pub stuck: usize,
    /// Each poster's frame rate.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// The phase without stuck viewers.
    #[arg(long, default_value = "20s", value_parser = humantime::parse_duration)]
    pub baseline: std::time::Duration,
    /// The phase with them.
    #[arg(long, default_value = "60s", value_parser = humantime::parse_duration)]
    pub duration: std::time::Duration,
    /// The server's pid, to check its peak RSS.
    #[arg(long)]
    pub server_pid: Option<u32>,
    /// Largest server peak RSS that passes (measured: 15–20 MiB on
    /// CesiumMan; the bound leaves room for allocator growth).
    #[arg(long, default_value = "128MiB", value_parser = parse_size)]
    pub max_rss: usize,
    /// Smallest ratio of the readers' rate with stuck viewers to without.
    #[arg(long, default_value_t = 0.8)]
    pub min_ratio: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `skinwire bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Mesh size; default runs 10k, 100k and 1M.
    #[arg(long)]
    pub vertices: Option<usize>,
    /// Threads; default runs 1 and all.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print JSON: `{backend, cpu, rows, meshes, codec, morph}`, one object per row.
    #[arg(long)]
    pub json: bool,
    /// Minimum milliseconds per row.
    #[arg(long, default_value_t = 300)]
    pub min_ms: u64,
    /// Mesh kinds for the path rows (chain, random, realistic), or `none`.
    #[arg(long, value_delimiter = ',', default_value = "chain,random,realistic")]
    pub meshes: Vec<String>,
}

/// `skinwire bench`: the report as a table, or JSON.
pub fn bench(a: BenchArgs) -> Result<(), String> {
    let mut config = bench::BenchConfig::standard(a.threads);
    if let Some(n) = a.vertices {
        config.sizes = vec![n];
    }
    config.min_time = std::time::Duration::from_millis(a.min_ms);
    config.mesh_kinds = a
        .meshes
        .iter()
        .filter(|m| m.as_str() != "none")
        .map(|m| {
            procedural::MeshKind::parse(m).ok_or_else(|| {
                format!("--meshes: {m:?} is not one of chain, random, realistic, none")
            })
        })
        .collect::<Result<_, _>>()?;
    let report = bench::run(&config, |msg| eprintln!("bench: {msg}"))?;
    print_report(&report, a.json, |r| r.table())
}

/// `skinwire loadtest`: replicas on NATS (`--replicas`), one link
/// (`--link`), or the REST and fan-out figures of one server.
pub fn loadtest(a: LoadtestArgs) -> Result<(), String> {
    if !a.replicas.is_empty() {
        let config = replicas::ReplicasConfig {
            urls: std::iter::once(a.url).chain(a.replicas).collect(),
            token: a.token,
            rigs: a.rig,
            synthetic_vertices: a.synthetic_vertices,
            duration: a.duration,
            clients: a.clients.iter().copied().max().unwrap_or(16),
            fps: a.link_fps,
            nats: a.nats,
        };
        let run = replicas::run(&config, |m| eprintln!("loadtest --replicas: {m}"));
        return measure(run, a.json, |r| replicas::table(r)).map(drop);
    }
    if a.link {
        let encodings = a
            .encodings
            .iter()
            .map(|e| {
                link::LinkEncoding::parse(e)
                    .ok_or_else(|| format!("--encodings: {e:?} is not f32, q16 or mq16"))
            })
            .collect::<Result<_, _>>()?;
        if !(a.link_fps.is_finite() && (0.1..=1000.0).contains(&a.link_fps)) {
            return Err(format!("--link-fps {} is not in 0.1..=1000", a.link_fps));
        }
        let config = link::LinkConfig {
            url: a.url,
            token: a.token,
            rig: a.rig.into_iter().next(),
            vertices: a.synthetic_vertices,
            fps: a.link_fps,
            duration: a.duration,
            encodings,
            normals: a.normals,
        };
        let run = link::run(&config, |m| eprintln!("loadtest --link: {m}"));
        return measure(run, a.json, |r| link::table(r)).map(drop);
    }
    let config = loadtest::LoadConfig {
        url: a.url,
        rigs: a.rig,
        token: a.token,
        duration: a.duration,
        clients: a.clients,
        synthetic_vertices: a.synthetic_vertices,
        viewers: a.viewers,
        fanout_fps: a.fanout_fps,
    };
    let run = loadtest::run(&config, |m| eprintln!("loadtest: {m}"));
    measure(run, a.json, |r| loadtest::table(r)).map(drop)
}

/// `skinwire soak`: fails (exit 1) when a figure misses its bound.
pub fn soak(a: SoakArgs) -> Result<(), String> {
    let config = soak::SoakConfig {
        url: a.url,
        token: a.token,
        rig: a.rig,
        posters: a.posters,
        viewers: a.viewers,
        stuck: a.stuck,
        fps: a.fps,
        baseline: a.baseline,
        duration: a.duration,
        server_pid: a.server_pid,
        max_rss: a.max_rss as u64,
        min_ratio: a.min_ratio,
    };
    let run = soak::run(&config, |m| eprintln!("soak: {m}"));
    let report = measure(run, a.json, soak::table)?;
    if report.passed {
        Ok(())
    } else {
        Err(format!("soak failed: {}", report.failures.join("; ")))
    }
}

/// Runs a client-side measurement on a runtime of its own and prints its
/// report.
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
    print_report(&report, json, table)?;
    Ok(report)
}

/// Prints a report as pretty JSON, or as the table `table` makes.
fn print_report<T: serde::Serialize>(
    report: &T,
    json: bool,
    table: impl Fn(&T) -> String,
) -> Result<(), String> {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(report).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", table(report));
    }
    Ok(())
}
