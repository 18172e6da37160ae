//! The soak (`skinwire soak`): many posters and viewers on one rig for a
//! long time, some viewers stuck (connected, never reading), against a
//! running server.
//!
//! Posters each drive a channel of their own in direct mode, paced at
//! `fps`; the readers watch those channels round-robin. A baseline phase
//! runs without stuck viewers, then the stuck ones join and the soak phase
//! runs. Reported per phase: frames delivered, errors of the well-behaved
//! clients, the viewers' frame latency (a poster's send to a viewer's
//! receipt of that frame, p50 and p99) and their mean frame rate; and the
//! rate with stuck viewers over the rate without, the server's peak RSS
//! (with `server_pid`), and whether each figure met its bound.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio_tungstenite::tungstenite::Message;

use crate::fixtures::CESIUM_MAN;
use crate::loadtest::{LoadConfig, Ws, pose_message, upload, ws_connect};

/// What to run.
#[derive(Debug, Clone)]
pub struct SoakConfig {
    /// `http://host:port`.
    pub url: String,
    /// Bearer token.
    pub token: Option<String>,
    /// The rig; `None` uploads CesiumMan.
    pub rig: Option<String>,
    /// Posting streams, one channel each.
    pub posters: usize,
    /// Viewers in all, the stuck ones included.
    pub viewers: usize,
    /// Viewers that connect and never read.
    pub stuck: usize,
    /// Each poster's frame rate.
    pub fps: f64,
    /// Length of the phase without stuck viewers.
    pub baseline: Duration,
    /// Length of the phase with them.
    pub duration: Duration,
    /// The server's process id, to read its peak RSS (`VmHWM`).
    pub server_pid: Option<u32>,
    /// Largest peak RSS that passes.
    pub max_rss: u64,
    /// Smallest ratio of the readers' rate with stuck viewers to without.
    pub min_ratio: f64,
}

/// One phase's figures.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Phase {
    /// Seconds it ran.
    pub seconds: f64,
    /// Frames the posters received back.
    pub poster_frames: u64,
    /// Frames the reading viewers received.
    pub viewer_frames: u64,
    /// The readers' mean frames per second each.
    pub viewer_fps: f64,
    /// Viewer frame latency, median, milliseconds.
    pub latency_p50_ms: f64,
    /// Viewer frame latency, 99th percentile, milliseconds.
    pub latency_p99_ms: f64,
    /// Errors of well-behaved clients (a poster or reader cut off, an
    /// error message).
    pub errors: u64,
}

/// The soak's result.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// Vertices of the rig.
    pub vertices: u64,
    /// Posters.
    pub posters: usize,
    /// Reading viewers.
    pub readers: usize,
    /// Stuck viewers.
    pub stuck: usize,
    /// Without stuck viewers.
    pub baseline: Phase,
    /// With them.
    pub soak: Phase,
    /// `soak.viewer_fps / baseline.viewer_fps`.
    pub rate_ratio: f64,
    /// The server's peak resident set, bytes.
    pub peak_rss_bytes: Option<u64>,
    /// Every figure within its bound.
    pub passed: bool,
    /// What failed, if anything.
    pub failures: Vec<String>,
}

/// Counters the clients add to; one set per phase.
#[derive(Default)]
struct Tally {
    poster_frames: AtomicU64,
    viewer_frames: AtomicU64,
    errors: AtomicU64,
    latencies_ms: Mutex<Vec<f32>>,
}

/// Send times of each channel's recent frames, by sequence number.
struct SentTimes(Mutex<Vec<(u32, Instant)>>);

const SENT_RING: usize = 512;

impl SentTimes {
    fn new() -> Self {
        Self(Mutex::new(Vec::with_capacity(SENT_RING)))
    }
    fn record(&self, seq: u32, at: Instant) {
        let mut v = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if v.len() < SENT_RING {
            v.push((seq, at));
        } else {
            v[seq as usize % SENT_RING] = (seq, at);
        }
    }
    fn get(&self, seq: u32) -> Option<Instant> {
        let v = self.0.lock().unwrap_or_else(|e| e.into_inner());
        v.iter().find(|(s, _)| *s == seq).map(|(_, t)| *t)
    }
}

/// Which phase the clients count into (0 baseline, 1 soak, 2 stopping).
struct Clock {
    phase: AtomicU64,
    tallies: [Tally; 2],
}

impl Clock {
    fn tally(&self) -> Option<&Tally> {
        self.tallies
            .get(self.phase.load(Ordering::Relaxed) as usize)
    }
    fn stopping(&self) -> bool {
        self.phase.load(Ordering::Relaxed) >= 2
    }
}

fn frame_seq(bytes: &[u8]) -> Option<u32> {
    crate::wire::frame::header(bytes).map(|(seq, _, _)| seq)
}

fn phase_of(t: &Tally, seconds: f64, readers: usize) -> Phase {
    let mut lat = std::mem::take(&mut *t.latencies_ms.lock().unwrap_or_else(|e| e.into_inner()));
    lat.sort_by(f32::total_cmp);
    let viewer_frames = t.viewer_frames.load(Ordering::Relaxed);
    Phase {
        seconds,
        poster_frames: t.poster_frames.load(Ordering::Relaxed),
        viewer_frames,
        viewer_fps: viewer_frames as f64 / seconds.max(1e-9) / readers.max(1) as f64,
        latency_p50_ms: crate::loadtest::percentile(&lat, 0.5),
        latency_p99_ms: crate::loadtest::percentile(&lat, 0.99),
        errors: t.errors.load(Ordering::Relaxed),
    }
}

/// The peak resident set of a process, from `/proc/<pid>/status` (Linux).
pub fn peak_rss(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Runs the soak.
pub async fn run(cfg: &SoakConfig, mut progress: impl FnMut(&str)) -> Result<SoakReport, String> {
    check(cfg)?;
    let load = load_config(cfg);
    let rig = soak_rig(cfg, &load, &mut progress).await?;
    let readers = cfg.viewers - cfg.stuck;
    let clock = Arc::new(Clock {
        phase: AtomicU64::new(0),
        tallies: [Tally::default(), Tally::default()],
    });
    let sent: Arc<Vec<SentTimes>> = Arc::new((0..cfg.posters).map(|_| SentTimes::new()).collect());
    let run_id = uuid::Uuid::new_v4().simple().to_string();
    let channel = |i: usize| format!("soak-{}-{i}", &run_id[..8]);

    progress(&format!("{readers} readers on {} channels", cfg.posters));
    let mut tasks = Vec::new();
    for r in 0..readers {
        let ch = r % cfg.posters;
        let ws = ws_connect(
            &load,
            &format!("/v1/rigs/{rig}/watch?channel={}", channel(ch)),
        )
        .await?;
        let (clock, sent) = (Arc::clone(&clock), Arc::clone(&sent));
        tasks.push(tokio::spawn(read_frames(ws, ch, clock, sent)));
    }
    progress(&format!("{} posters at {} fps", cfg.posters, cfg.fps));
    let mut vertices = 0u64;
    for p in 0..cfg.posters {
        let ws = ws_connect(
            &load,
            &format!("/v1/rigs/{rig}/stream?channel={}", channel(p)),
        )
        .await?;
        let (clock, sent) = (Arc::clone(&clock), Arc::clone(&sent));
        if p == 0 {
            let host = crate::loadtest::get_json(&load, &format!("/v1/rigs/{rig}")).await?;
            vertices = host["vertex_count"].as_u64().unwrap_or(0);
        }
        tasks.push(tokio::spawn(post_poses(ws, p, cfg.fps, clock, sent)));
    }

    progress(&format!("baseline: {} s", cfg.baseline.as_secs_f64()));
    let start = Instant::now();
    tokio::time::sleep(cfg.baseline).await;
    let baseline_s = start.elapsed().as_secs_f64();
    // The stuck viewers: connected, hello read, then never polled again.
    let mut stuck = Vec::new();
    for s in 0..cfg.stuck {
        stuck.push(
            ws_connect(
                &load,
                &format!("/v1/rigs/{rig}/watch?channel={}", channel(s % cfg.posters)),
            )
            .await?,
        );
    }
    clock.phase.store(1, Ordering::Relaxed);
    progress(&format!(
        "soak: {} s with {} stuck viewers",
        cfg.duration.as_secs_f64(),
        cfg.stuck
    ));
    let start = Instant::now();
    tokio::time::sleep(cfg.duration).await;
    let soak_s = start.elapsed().as_secs_f64();
    clock.phase.store(2, Ordering::Relaxed);
    for t in tasks {
        let _ = t.await;
    }
    drop(stuck);

    let baseline = phase_of(&clock.tallies[0], baseline_s, readers);
    let soak = phase_of(&clock.tallies[1], soak_s, readers);
    let rate_ratio = soak.viewer_fps / baseline.viewer_fps.max(1e-9);
    let peak_rss_bytes = cfg.server_pid.and_then(peak_rss);
    let failures = failures(cfg, &baseline, &soak, rate_ratio, peak_rss_bytes);
    Ok(SoakReport {
        vertices,
        posters: cfg.posters,
        readers,
        stuck: cfg.stuck,
        baseline,
        soak,
        rate_ratio,
        peak_rss_bytes,
        passed: failures.is_empty(),
        failures,
    })
}

/// Refuses more stuck viewers than viewers, no poster, or an fps outside
/// (0, 240].
fn check(cfg: &SoakConfig) -> Result<(), String> {
    if cfg.stuck > cfg.viewers {
        return Err(format!(
            "--stuck {} is more than --viewers {}",
            cfg.stuck, cfg.viewers
        ));
    }
    if cfg.posters == 0 || !(cfg.fps > 0.0 && cfg.fps <= 240.0) {
        return Err("give at least one poster and an fps in (0, 240]".into());
    }
    Ok(())
}

/// The load test's settings the soak's clients connect with.
fn load_config(cfg: &SoakConfig) -> LoadConfig {
    LoadConfig {
        url: cfg.url.clone(),
        rigs: Vec::new(),
        token: cfg.token.clone(),
        duration: cfg.duration,
        clients: Vec::new(),
        synthetic_vertices: 0,
        viewers: 0,
        fanout_fps: cfg.fps,
    }
}

/// The rig to soak: `cfg.rig`, or CesiumMan uploaded.
async fn soak_rig(
    cfg: &SoakConfig,
    load: &LoadConfig,
    progress: &mut impl FnMut(&str),
) -> Result<String, String> {
    Ok(match &cfg.rig {
        Some(r) => r.clone(),
        None => {
            progress("uploading CesiumMan");
            upload(
                load,
                CESIUM_MAN.to_vec(),
                "model/gltf+json",
                "CesiumMan-soak",
            )
            .await?
        }
    })
}

/// A reading viewer of channel `ch`: counts its frames and their latency
/// from the poster's send, until the soak stops or the server cuts it off.
async fn read_frames(mut ws: Ws, ch: usize, clock: Arc<Clock>, sent: Arc<Vec<SentTimes>>) {
    loop {
        let next = tokio::time::timeout(Duration::from_millis(250), ws.next()).await;
        if clock.stopping() {
            return;
        }
        match next {
            Err(_) => {}
            Ok(Some(Ok(Message::Binary(b)))) => {
                let Some(t) = clock.tally() else { continue };
                t.viewer_frames.fetch_add(1, Ordering::Relaxed);
                if let Some(at) = frame_seq(&b).and_then(|s| sent[ch].get(s)) {
                    t.latencies_ms
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push(at.elapsed().as_secs_f32() * 1000.0);
                }
            }
            Ok(Some(Ok(_))) => {}
            Ok(_) => {
                if let Some(t) = clock.tally() {
                    t.errors.fetch_add(1, Ordering::Relaxed);
                }
                return;
            }
        }
    }
}

/// Poster `p`: sends a pose at `fps` on its channel, recording each send
/// time, and waits for each frame back, until the soak stops or the
/// server cuts it off.
async fn post_poses(mut ws: Ws, p: usize, fps: f64, clock: Arc<Clock>, sent: Arc<Vec<SentTimes>>) {
    let mut pace = tokio::time::interval(Duration::from_secs_f64(1.0 / fps));
    pace.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut seq = 0u32;
    loop {
        pace.tick().await;
        if clock.stopping() {
            return;
        }
        sent[p].record(seq, Instant::now());
        if ws.send(pose_message(u64::from(seq), 1.0)).await.is_err() {
            if let Some(t) = clock.tally() {
                t.errors.fetch_add(1, Ordering::Relaxed);
            }
            return;
        }
        seq = seq.wrapping_add(1);
        loop {
            match ws.next().await {
                Some(Ok(Message::Binary(_))) => {
                    if let Some(t) = clock.tally() {
                        t.poster_frames.fetch_add(1, Ordering::Relaxed);
                    }
                    break;
                }
                Some(Ok(Message::Text(_))) => {
                    // An error message: the pose was refused.
                    if let Some(t) = clock.tally() {
                        t.errors.fetch_add(1, Ordering::Relaxed);
                    }
                    break;
                }
                Some(Ok(_)) => {}
                _ => {
                    if let Some(t) = clock.tally() {
                        t.errors.fetch_add(1, Ordering::Relaxed);
                    }
                    return;
                }
            }
        }
    }
}

/// Every figure of the two phases outside its bound, described.
fn failures(
    cfg: &SoakConfig,
    baseline: &Phase,
    soak: &Phase,
    rate_ratio: f64,
    peak_rss_bytes: Option<u64>,
) -> Vec<String> {
    let mut failures = Vec::new();
    if baseline.errors + soak.errors > 0 {
        failures.push(format!(
            "{} errors of well-behaved clients",
            baseline.errors + soak.errors
        ));
    }
    if rate_ratio < cfg.min_ratio {
        failures.push(format!(
            "the readers' rate with stuck viewers is {rate_ratio:.2}× the rate without (bound {})",
            cfg.min_ratio
        ));
    }
    if soak.viewer_frames == 0 {
        failures.push("no viewer frame was delivered".into());
    }
    if let Some(rss) = peak_rss_bytes
        && rss > cfg.max_rss
    {
        failures.push(format!(
            "server peak RSS {} MiB over the bound {} MiB",
            rss >> 20,
            cfg.max_rss >> 20
        ));
    }
    failures
}

/// The report as a short table.
pub fn table(r: &SoakReport) -> String {
    let row = |name: &str, p: &Phase| {
        format!(
            "| {name} | {:.0} | {} | {} | {:.1} | {:.1} | {:.1} | {} |\n",
            p.seconds,
            p.poster_frames,
            p.viewer_frames,
            p.viewer_fps,
            p.latency_p50_ms,
            p.latency_p99_ms,
            p.errors
        )
    };
    let mut out = format!(
        "{} posters, {} readers, {} stuck viewers, {} vertices\n\n\
         | phase | s | poster frames | viewer frames | viewer fps | p50 ms | p99 ms | errors |\n\
         |---|---|---|---|---|---|---|---|\n",
        r.posters, r.readers, r.stuck, r.vertices
    );
    out += &row("without stuck viewers", &r.baseline);
    out += &row("with stuck viewers", &r.soak);
    out += &format!("\nrate with / without stuck viewers: {:.2}\n", r.rate_ratio);
    if let Some(rss) = r.peak_rss_bytes {
        out += &format!("server peak RSS: {} MiB\n", rss >> 20);
    }
    out += if r.passed {
        "passed\n".to_string()
    } else {
        format!("FAILED: {}\n", r.failures.join("; "))
    }
    .as_str();
    out
}
