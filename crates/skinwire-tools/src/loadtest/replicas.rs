//! `skinwire loadtest --replicas URL,…`: replicas sharing rigs and channels
//! through NATS, driven from one client process.
//!
//! - REST deform throughput with 1, 2, … replicas: the same clients spread
//!   round-robin over the first k replicas.
//! - Fan-out latency: a poster on the first replica paced at `fps`, one
//!   viewer on the same replica, then one on the second (through NATS),
//!   taking turns; each frame's latency is its arrival at the viewer less
//!   the moment its pose was sent (one clock: both ends are here).
//! - NATS bytes per frame: the poster's replica's
//!   `skinwire_nats_published_bytes_total` over the frames posted.
//! - With `--nats URL`, the two fan-out designs side by side
//!   ([`super::designs`]).

use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio_tungstenite::tungstenite::Message;

use super::{LoadConfig, RestRow, percentile, pose_message, rest_on, ws_connect};

/// What to run.
#[derive(Debug, Clone)]
pub struct ReplicasConfig {
    /// The replicas, `http://host:port` each; the first hosts the poster.
    pub urls: Vec<String>,
    /// Bearer token.
    pub token: Option<String>,
    /// Rigs to test; empty uploads CesiumMan and a synthetic rig.
    pub rigs: Vec<String>,
    /// Vertices of the synthetic rig.
    pub synthetic_vertices: usize,
    /// Time per measurement.
    pub duration: Duration,
    /// REST clients in all (spread over the replicas).
    pub clients: usize,
    /// The fan-out poster's rate, poses per second.
    pub fps: f64,
    /// A NATS server for the design comparison, if any.
    pub nats: Option<String>,
}

/// REST throughput over k replicas.
#[derive(Debug, Clone, Serialize)]
pub struct ScaleRow {
    /// Replicas the clients were spread over.
    pub replicas: usize,
    /// The measurement.
    pub rest: RestRow,
}

/// Pose-to-viewer latency over one path.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyRow {
    /// `same replica` or `across NATS`.
    pub path: String,
    /// Frames posted (after the warm-up).
    pub posted: u64,
    /// Frames the viewer received of those.
    pub received: u64,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
}

/// Everything measured on one rig.
#[derive(Debug, Clone, Serialize)]
pub struct ReplicasRigReport {
    /// Rig id.
    pub rig: String,
    /// Rig name.
    pub name: String,
    /// Vertices.
    pub vertices: usize,
    /// REST rows, one per replica count.
    pub scale: Vec<ScaleRow>,
    /// Fan-out latency, same replica and across NATS.
    pub latency: Vec<LatencyRow>,
    /// Bytes of one frame as the viewers get it.
    pub frame_bytes: f64,
    /// NATS messages the poster's replica published per frame.
    pub nats_messages_per_frame: f64,
    /// Their bytes per frame (payloads and headers).
    pub nats_bytes_per_frame: f64,
    /// The design comparison, with `--nats`.
    pub designs: Option<super::designs::DesignsReport>,
}

fn replica(cfg: &ReplicasConfig, i: usize) -> LoadConfig {
    LoadConfig {
        duration: cfg.duration,
        ..LoadConfig::endpoint(&cfg.urls[i], cfg.token.clone())
    }
}

/// Waits until every replica answers `GET /v1/rigs/{rig}` with 200.
async fn on_every_replica(cfg: &ReplicasConfig, rig: &str) -> Result<(), String> {
    for i in 0..cfg.urls.len() {
        let deadline = Instant::now() + Duration::from_secs(10);
        while super::get_json(&replica(cfg, i), &format!("/v1/rigs/{rig}"))
            .await
            .is_err()
        {
            if Instant::now() > deadline {
                return Err(format!("rig {rig} did not reach {}", cfg.urls[i]));
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    Ok(())
}

/// What one fan-out run measured.
struct Run {
    row: LatencyRow,
    frame_bytes: f64,
    messages_per_frame: f64,
    bytes_per_frame: f64,
}

/// One fan-out run: a poster on replica 0 with `echo=false`, a viewer on
/// replica `viewer`; the latency of every frame after a warm-up that lets
/// the channel's NATS subscriptions settle.
async fn latency(
    cfg: &ReplicasConfig,
    rig: &str,
    clip_len: f32,
    viewer: usize,
) -> Result<Run, String> {
    let channel = format!("lat-{}", uuid::Uuid::new_v4().simple());
    let mut watch = ws_connect(
        &replica(cfg, viewer),
        &format!("/v1/rigs/{rig}/watch?channel={channel}"),
    )
    .await?;
    let mut sent: Vec<Instant> = Vec::new();
    let (stop_tx, mut stop) = tokio::sync::watch::channel(false);
    let reader = tokio::spawn(async move {
        let mut arrivals = Vec::new();
        let mut frame_bytes = 0usize;
        loop {
            tokio::select! {
                _ = stop.changed() => break,
                m = watch.next() => match m {
                    Some(Ok(Message::Binary(b))) => {
                        if let Some((seq, _, _)) = crate::wire::frame::header(&b) {
                            arrivals.push((seq, Instant::now()));
                            frame_bytes = b.len();
                        }
                    }
                    Some(Ok(_)) => {}
                    _ => break,
                },
            }
        }
        (arrivals, frame_bytes)
    });
    let mut poster = ws_connect(
        &replica(cfg, 0),
        &format!("/v1/rigs/{rig}/stream?channel={channel}&echo=false"),
    )
    .await?;
    let origin = replica(cfg, 0);
    let published = || async {
        Ok::<_, String>((
            super::metric_sum(&origin, "skinwire_nats_published_messages_total").await?,
            super::metric_sum(&origin, "skinwire_nats_published_bytes_total").await?,
        ))
    };
    let mut pace = tokio::time::interval(Duration::from_secs_f64(1.0 / cfg.fps.max(1.0)));
    pace.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let warm = Duration::from_millis(500);
    let mut seq = 0u64;
    // NATS counters reach /metrics once a second: read them quiet, before
    // the first frame and a second after the last.
    tokio::time::sleep(Duration::from_millis(1100)).await;
    let before = published().await?;
    let start = Instant::now();
    let mut first_measured = None;
    while start.elapsed() < warm + cfg.duration {
        pace.tick().await;
        if first_measured.is_none() && start.elapsed() >= warm {
            first_measured = Some(seq);
        }
        sent.push(Instant::now());
        poster
            .send(pose_message(seq, clip_len))
            .await
            .map_err(|e| e.to_string())?;
        seq += 1;
    }
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let after = published().await?;
    let _ = stop_tx.send(true);
    let (arrivals, frame_bytes) = reader.await.map_err(|e| e.to_string())?;
    let first = first_measured.unwrap_or(0);
    let mut lat: Vec<f64> = arrivals
        .iter()
        .filter(|(s, _)| u64::from(*s) >= first)
        .filter_map(|(s, at)| {
            let t = *sent.get(*s as usize)?;
            Some(at.saturating_duration_since(t).as_secs_f64() * 1e3)
        })
        .collect();
    lat.sort_by(f64::total_cmp);
    let posted = seq - first;
    let (before_msgs, before_bytes) = before;
    let row = LatencyRow {
        path: if viewer == 0 {
            "same replica".into()
        } else {
            "across NATS".into()
        },
        posted,
        received: lat.len() as u64,
        p50_ms: percentile(&lat, 0.5),
        p99_ms: percentile(&lat, 0.99),
    };
    // Every frame posted was published, the warm-up's too.
    let per_frame = |x: f64| x.max(0.0) / seq.max(1) as f64;
    Ok(Run {
        row,
        frame_bytes: frame_bytes as f64,
        messages_per_frame: per_frame(after.0 - before_msgs),
        bytes_per_frame: per_frame(after.1 - before_bytes),
    })
}

/// Runs everything; `progress` gets a line per step.
pub async fn run(
    cfg: &ReplicasConfig,
    mut progress: impl FnMut(&str),
) -> Result<Vec<ReplicasRigReport>, String> {
    if cfg.urls.len() < 2 {
        return Err("--replicas needs at least one replica besides --url".into());
    }
    let first = replica(cfg, 0);
    let mut rigs = cfg.rigs.clone();
    if rigs.is_empty() {
        progress("uploading CesiumMan and a synthetic rig to the first replica");
        rigs = super::default_rigs(&first, cfg.synthetic_vertices).await?;
    }
    let mut out = Vec::new();
    for rig in rigs {
        on_every_replica(cfg, &rig).await?;
        let summary = super::get_json(&first, &format!("/v1/rigs/{rig}")).await?;
        let vertices = summary["vertex_count"].as_u64().unwrap_or(0) as usize;
        let name = summary["name"].as_str().unwrap_or("").to_owned();
        let clip_len = summary["clips"][0]["duration"].as_f64().unwrap_or(1.0) as f32;
        let mut scale = Vec::new();
        for k in 1..=cfg.urls.len() {
            progress(&format!(
                "{name}: REST, {} clients over {k} replicas",
                cfg.clients
            ));
            let row = rest_on(&first, &cfg.urls[..k], &rig, cfg.clients, false, clip_len).await?;
            scale.push(ScaleRow {
                replicas: k,
                rest: row,
            });
        }
        // Same replica and across NATS take turns, three runs each, so a
        // slow spell of the shared machine weighs on both alike.
        progress(&format!(
            "{name}: fan-out latency, same replica and across NATS, interleaved"
        ));
        let slice = ReplicasConfig {
            duration: cfg.duration / 3,
            ..cfg.clone()
        };
        let mut local = Vec::new();
        let mut remote = Vec::new();
        for _ in 0..3 {
            local.push(latency(&slice, &rig, clip_len, 0).await?);
            remote.push(latency(&slice, &rig, clip_len, 1).await?);
        }
        let merged = |runs: &[Run]| LatencyRow {
            path: runs[0].row.path.clone(),
            posted: runs.iter().map(|r| r.row.posted).sum(),
            received: runs.iter().map(|r| r.row.received).sum(),
            // The median run's figures: percentiles do not add.
            p50_ms: median(runs.iter().map(|r| r.row.p50_ms)),
            p99_ms: median(runs.iter().map(|r| r.row.p99_ms)),
        };
        let designs = match &cfg.nats {
            Some(url) => {
                progress(&format!("{name}: fan-out designs on {url}"));
                Some(super::designs::compare(url, &first, &rig, cfg.fps, cfg.duration).await?)
            }
            None => None,
        };
        out.push(ReplicasRigReport {
            rig,
            name,
            vertices,
            scale,
            latency: vec![merged(&local), merged(&remote)],
            frame_bytes: remote[0].frame_bytes,
            nats_messages_per_frame: median(remote.iter().map(|r| r.messages_per_frame)),
            nats_bytes_per_frame: median(remote.iter().map(|r| r.bytes_per_frame)),
            designs,
        });
    }
    Ok(out)
}

fn median(xs: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = xs.collect();
    v.sort_by(f64::total_cmp);
    percentile(&v, 0.5)
}

/// A fixed-width report.
pub fn table(reports: &[ReplicasRigReport]) -> String {
    let mut s = String::new();
    for r in reports {
        s += &format!("rig {} ({}, {} vertices)\n", r.name, r.rig, r.vertices);
        s += &format!(
            "  {:<9} {:>7} {:>10} {:>8} {:>8} {:>6}\n",
            "replicas", "clients", "req/s", "p50 ms", "p99 ms", "errors"
        );
        let one = r.scale.first().map_or(1.0, |x| x.rest.rps.max(1e-9));
        for x in &r.scale {
            s += &format!(
                "  {:<9} {:>7} {:>10.0} {:>8.3} {:>8.3} {:>6}   {:.2}x one replica\n",
                x.replicas,
                x.rest.clients,
                x.rest.rps,
                x.rest.p50_ms,
                x.rest.p99_ms,
                x.rest.errors,
                x.rest.rps / one
            );
        }
        for l in &r.latency {
            s += &format!(
                "  fan-out latency, {:<13} p50 {:>7.3} ms  p99 {:>7.3} ms  ({} of {} frames)\n",
                l.path, l.p50_ms, l.p99_ms, l.received, l.posted
            );
        }
        s += &format!(
            "  NATS per frame: {:.2} messages, {:.0} bytes (the frame: {:.0} bytes, ratio {:.3})\n",
            r.nats_messages_per_frame,
            r.nats_bytes_per_frame,
            r.frame_bytes,
            r.nats_bytes_per_frame / r.frame_bytes.max(1.0)
        );
        if let Some(d) = &r.designs {
            s += &super::designs::table(d);
        }
    }
    s
}
