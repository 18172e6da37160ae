//! `skinwire loadtest`: drives a running server over loopback for a
//! bounded time and reports throughput and latency, next to the in-process
//! core on the same rig and poses, in one run.
//!
//! For each rig (CesiumMan, and a synthetic 100k-vertex rig, both uploaded
//! by the run unless `--rig` names one):
//! - REST deform (binary) at 1, 8 and 32 concurrent clients, each on its own
//!   keep-alive connection: requests/s, p50 and p99 latency; JSON at 8.
//! - WebSocket direct mode: frames/s and delivered vertices/s, with a few
//!   poses in flight, in f32 frames and in `q16` frames.
//! - Watch fan-out: per-viewer frames/s with 1 viewer and with 16.
//! - The in-process core, one thread, on the same poses: vertices/s.
//! - The rig's memory from `/metrics`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use bytes::Bytes;
use futures_util::{SinkExt, StreamExt};
use http_body_util::{BodyExt, Full};
use hyper::Request;
use hyper_util::rt::TokioIo;
use serde::Serialize;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;

use crate::rig::{ImportLimits, import};

pub mod designs;
pub mod link;
pub mod replicas;

/// A client WebSocket.
pub(crate) type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<TcpStream>>;
use crate::skin::clip::Wrap;
use crate::skin::{DeformOptions, Frame, JointCache, Method, Pose, Threads, deform_with};

/// What to run.
#[derive(Debug, Clone)]
pub struct LoadConfig {
    /// `http://host:port`.
    pub url: String,
    /// Rigs to test; empty uploads CesiumMan and a synthetic rig.
    pub rigs: Vec<String>,
    /// Bearer token.
    pub token: Option<String>,
    /// Time per measurement.
    pub duration: Duration,
    /// Concurrency levels for REST.
    pub clients: Vec<usize>,
    /// Vertices of the synthetic rig.
    pub synthetic_vertices: usize,
    /// Viewers for the fan-out measurement.
    pub viewers: usize,
    /// Frame rate of the fan-out poster.
    pub fanout_fps: f64,
}

impl LoadConfig {
    /// A server and token, every measurement setting at its CLI default.
    pub fn endpoint(url: &str, token: Option<String>) -> Self {
        Self {
            url: url.to_owned(),
            rigs: Vec::new(),
            token,
            duration: Duration::from_secs(3),
            clients: vec![1, 8, 32],
            synthetic_vertices: 100_000,
            viewers: 16,
            fanout_fps: 60.0,
        }
    }
}

/// One REST measurement.
#[derive(Debug, Clone, Serialize)]
pub struct RestRow {
    /// `frame` or `json`.
    pub format: String,
    /// Concurrent clients.
    pub clients: usize,
    /// Requests completed.
    pub requests: u64,
    /// Requests per second.
    pub rps: f64,
    /// Median latency, ms.
    pub p50_ms: f64,
    /// 99th percentile latency, ms.
    pub p99_ms: f64,
    /// Non-200 answers.
    pub errors: u64,
}

/// Everything measured on one rig.
#[derive(Debug, Clone, Serialize)]
pub struct RigReport {
    /// Rig id.
    pub rig: String,
    /// Rig name.
    pub name: String,
    /// Vertices.
    pub vertices: usize,
    /// REST rows.
    pub rest: Vec<RestRow>,
    /// WebSocket direct mode frames per second.
    pub ws_frames_per_s: f64,
    /// WebSocket direct mode delivered vertices per second (millions).
    pub ws_mvert_per_s: f64,
    /// In-process core, one thread, millions of vertices per second.
    pub core_mvert_per_s: f64,
    /// `ws_mvert_per_s / core_mvert_per_s`.
    pub ws_vs_core: f64,
    /// WebSocket direct mode with `?encoding=q16`, frames per second.
    pub ws_q16_frames_per_s: f64,
    /// The same, delivered vertices per second (millions).
    pub ws_q16_mvert_per_s: f64,
    /// `ws_q16_mvert_per_s / core_mvert_per_s`.
    pub ws_q16_vs_core: f64,
    /// The fan-out poster's frame rate.
    pub fanout_poster_fps: f64,
    /// Frames per second reaching a lone viewer.
    pub single_viewer_fps: f64,
    /// Frames per second reaching each of N viewers (the slowest).
    pub fanout_min_viewer_fps: f64,
    /// Viewers in the fan-out run.
    pub fanout_viewers: usize,
    /// `fanout_min_viewer_fps / single_viewer_fps`.
    pub fanout_ratio: f64,
    /// `skinwire_rig_resident_bytes` of the rig.
    pub resident_bytes: f64,
    /// `skinwire_rig_array_bytes` of the rig.
    pub array_bytes: f64,
    /// `skinwire_pool_workspace_bytes` of the rig.
    pub workspace_bytes: f64,
}

fn host_port(url: &str) -> Result<String, String> {
    url.strip_prefix("http://")
        .map(|r| r.trim_end_matches('/').to_owned())
        .ok_or_else(|| format!("{url}: only http:// URLs are supported"))
}

/// A keep-alive HTTP/1.1 connection.
struct Conn {
    sender: hyper::client::conn::http1::SendRequest<Full<Bytes>>,
    host: String,
    token: Option<String>,
}

impl Conn {
    async fn open(host: &str, token: Option<String>) -> Result<Self, String> {
        let tcp = TcpStream::connect(host)
            .await
            .map_err(|e| format!("connect {host}: {e}"))?;
        tcp.set_nodelay(true).ok();
        let (sender, conn) = hyper::client::conn::http1::handshake(TokioIo::new(tcp))
            .await
            .map_err(|e| e.to_string())?;
        tokio::spawn(conn);
        Ok(Self {
            sender,
            host: host.to_owned(),
            token,
        })
    }

    async fn send(
        &mut self,
        method: &str,
        path: &str,
        ct: Option<&str>,
        accept: Option<&str>,
        body: Bytes,
    ) -> Result<(u16, Bytes), String> {
        self.sender.ready().await.map_err(|e| e.to_string())?;
        let mut b = Request::builder()
            .method(method)
            .uri(path)
            .header("host", &self.host);
        if let Some(ct) = ct {
            b = b.header("content-type", ct);
        }
        if let Some(a) = accept {
            b = b.header("accept", a);
        }
        if let Some(t) = &self.token {
            b = b.header("authorization", format!("Bearer {t}"));
        }
        let req = b.body(Full::new(body)).map_err(|e| e.to_string())?;
        let res = self
            .sender
            .send_request(req)
            .await
            .map_err(|e| e.to_string())?;
        let status = res.status().as_u16();
        let body = res
            .into_body()
            .collect()
            .await
            .map_err(|e| e.to_string())?
            .to_bytes();
        Ok((status, body))
    }
}

/// The `p` quantile (0..=1) of sorted samples, the nearest rank; 0 for none.
pub(crate) fn percentile<T: Copy + Into<f64>>(sorted: &[T], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize].into()
}

/// A body for request `i`: the rig's first clip at a time that varies.
fn deform_body(i: u64, duration: f32) -> Bytes {
    let t = (i % 97) as f32 / 97.0 * duration.max(1e-3);
    Bytes::from(format!(
        "{{\"method\":\"lbs\",\"clip\":{{\"index\":0,\"time\":{t}}}}}"
    ))
}

async fn rest(
    cfg: &LoadConfig,
    rig: &str,
    clients: usize,
    json: bool,
    clip_len: f32,
) -> Result<RestRow, String> {
    rest_on(
        cfg,
        std::slice::from_ref(&cfg.url),
        rig,
        clients,
        json,
        clip_len,
    )
    .await
}

/// [`rest`] with the clients spread round-robin over `urls`.
pub(crate) async fn rest_on(
    cfg: &LoadConfig,
    urls: &[String],
    rig: &str,
    clients: usize,
    json: bool,
    clip_len: f32,
) -> Result<RestRow, String> {
    let hosts = urls
        .iter()
        .map(|u| host_port(u))
        .collect::<Result<Vec<_>, _>>()?;
    let stop = Arc::new(AtomicBool::new(false));
    let counter = Arc::new(AtomicU64::new(0));
    let mut tasks = Vec::new();
    for i in 0..clients {
        let mut conn = Conn::open(&hosts[i % hosts.len()], cfg.token.clone()).await?;
        let (stop, counter) = (Arc::clone(&stop), Arc::clone(&counter));
        let path = format!("/v1/rigs/{rig}/deform");
        let accept = if json {
            "application/json"
        } else {
            "application/octet-stream"
        };
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let mut errors = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let i = counter.fetch_add(1, Ordering::Relaxed);
                let t = Instant::now();
                match conn
                    .send(
                        "POST",
                        &path,
                        Some("application/json"),
                        Some(accept),
                        deform_body(i, clip_len),
                    )
                    .await
                {
                    Ok((200, _)) => lat.push(t.elapsed().as_secs_f64() * 1e3),
                    Ok(_) | Err(_) => errors += 1,
                }
            }
            (lat, errors)
        }));
    }
    let start = Instant::now();
    tokio::time::sleep(cfg.duration).await;
    stop.store(true, Ordering::Relaxed);
    let mut lat = Vec::new();
    let mut errors = 0;
    for t in tasks {
        let (l, e) = t.await.map_err(|e| e.to_string())?;
        lat.extend(l);
        errors += e;
    }
    let elapsed = start.elapsed().as_secs_f64();
    lat.sort_by(f64::total_cmp);
    Ok(RestRow {
        format: if json { "json" } else { "frame" }.into(),
        clients,
        requests: lat.len() as u64,
        rps: lat.len() as f64 / elapsed,
        p50_ms: percentile(&lat, 0.5),
        p99_ms: percentile(&lat, 0.99),
        errors,
    })
}

pub(crate) async fn ws_connect(cfg: &LoadConfig, path: &str) -> Result<Ws, String> {
    let host = host_port(&cfg.url)?;
    let mut req = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
        format!("ws://{host}{path}"),
    )
    .map_err(|e| e.to_string())?;
    if let Some(t) = &cfg.token {
        req.headers_mut().insert(
            "authorization",
            format!("Bearer {t}")
                .parse()
                .map_err(|_| "bad token".to_string())?,
        );
    }
    let config = tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default()
        .max_message_size(Some(512 << 20))
        .max_frame_size(Some(512 << 20));
    let (mut ws, _) = tokio_tungstenite::connect_async_with_config(req, Some(config), true)
        .await
        .map_err(|e| format!("websocket {path}: {e}"))?;
    // The hello.
    ws.next()
        .await
        .ok_or("no hello")?
        .map_err(|e| e.to_string())?;
    Ok(ws)
}

pub(crate) fn pose_message(seq: u64, clip_len: f32) -> Message {
    let t = (seq % 97) as f32 / 97.0 * clip_len.max(1e-3);
    Message::Text(format!("{{\"seq\":{seq},\"clip\":{{\"index\":0,\"time\":{t}}}}}").into())
}

/// Direct mode with `window` poses in flight: frames per second.
///
/// The client runs on a thread and a one-thread runtime of its own, as a
/// browser tab's script thread does: on the shared multi-thread runtime a
/// frame's readiness woke a worker that then woke this task, thread
/// switches that the load generator, not the server, cost on the cores
/// they share (on the 100k rig, three interleaved runs each: f32 1,551 →
/// 1,800 frames/s, q16 2,363 → 2,590).
async fn ws_direct(
    cfg: &LoadConfig,
    rig: &str,
    clip_len: f32,
    window: u64,
    encoding: &str,
) -> Result<f64, String> {
    let cfg = cfg.clone();
    let path = format!("/v1/rigs/{rig}/stream?encoding={encoding}");
    let client = async move {
        let mut ws = ws_connect(&cfg, &path).await?;
        let (mut sent, mut got) = (0u64, 0u64);
        let start = Instant::now();
        while start.elapsed() < cfg.duration {
            while sent < got + window {
                ws.send(pose_message(sent, clip_len))
                    .await
                    .map_err(|e| e.to_string())?;
                sent += 1;
            }
            match ws.next().await {
                Some(Ok(Message::Binary(_))) => got += 1,
                Some(Ok(Message::Text(t))) => return Err(format!("stream error: {t}")),
                Some(Ok(_)) => {}
                other => return Err(format!("stream ended: {other:?}")),
            }
        }
        let fps = got as f64 / start.elapsed().as_secs_f64();
        let _ = ws.close(None).await;
        Ok(fps)
    };
    tokio::task::spawn_blocking(move || {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?
            .block_on(client)
    })
    .await
    .map_err(|e| e.to_string())?
}

/// A poster publishing at `fanout_fps` to a channel while `viewers` watch:
/// the slowest viewer's frames per second. The poster is paced, as a live
/// stream is: unpaced, the single-viewer run would measure the poster's own
/// round trip, and 16 viewers would measure the loopback's bandwidth.
async fn fanout(cfg: &LoadConfig, rig: &str, clip_len: f32, viewers: usize) -> Result<f64, String> {
    let channel = format!("load-{}", uuid::Uuid::new_v4().simple());
    let stop = Arc::new(AtomicBool::new(false));
    let mut tasks = Vec::new();
    for _ in 0..viewers {
        let mut ws = ws_connect(cfg, &format!("/v1/rigs/{rig}/watch?channel={channel}")).await?;
        let stop = Arc::clone(&stop);
        tasks.push(tokio::spawn(async move {
            let mut n = 0u64;
            let start = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                match tokio::time::timeout(Duration::from_millis(200), ws.next()).await {
                    Ok(Some(Ok(Message::Binary(_)))) => n += 1,
                    Ok(Some(Ok(_))) | Err(_) => {}
                    Ok(_) => break,
                }
            }
            n as f64 / start.elapsed().as_secs_f64()
        }));
    }
    let mut poster = ws_connect(cfg, &format!("/v1/rigs/{rig}/stream?channel={channel}")).await?;
    let start = Instant::now();
    let mut seq = 0u64;
    let mut pace = tokio::time::interval(Duration::from_secs_f64(1.0 / cfg.fanout_fps.max(1.0)));
    pace.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    while start.elapsed() < cfg.duration {
        pace.tick().await;
        poster
            .send(pose_message(seq, clip_len))
            .await
            .map_err(|e| e.to_string())?;
        seq += 1;
        loop {
            match poster.next().await {
                Some(Ok(Message::Binary(_))) => break,
                Some(Ok(_)) => {}
                other => return Err(format!("poster ended: {other:?}")),
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    let mut worst = f64::INFINITY;
    for t in tasks {
        worst = worst.min(t.await.map_err(|e| e.to_string())?);
    }
    Ok(worst)
}

/// The in-process core on the same rig (downloaded as GLB) and poses.
async fn core(cfg: &LoadConfig, rig: &str, clip_len: f32) -> Result<(f64, usize), String> {
    let host = host_port(&cfg.url)?;
    let mut conn = Conn::open(&host, cfg.token.clone()).await?;
    let (status, glb) = conn
        .send(
            "GET",
            &format!("/v1/rigs/{rig}/gltf"),
            None,
            None,
            Bytes::new(),
        )
        .await?;
    if status != 200 {
        return Err(format!("GET gltf: {status}"));
    }
    let duration = cfg.duration;
    tokio::task::spawn_blocking(move || {
        let rig = import(&glb, &ImportLimits::default()).map_err(|e| e.to_string())?;
        let skel = rig.mesh.skeleton();
        let mut pose = Pose::for_skeleton(skel);
        let mut cache = JointCache::new(skel);
        let mut frame = Frame::new(rig.mesh.vertex_count(), false);
        let opts = DeformOptions {
            threads: Threads::Single,
            ..DeformOptions::default()
        };
        let (mut frames, start) = (0u64, Instant::now());
        while start.elapsed() < duration {
            let t = (frames % 97) as f32 / 97.0 * clip_len.max(1e-3);
            rig.clips[0].sample_into(t, Wrap::Clamp, &mut pose);
            deform_with(&rig.mesh, &pose, Method::Lbs, &mut cache, &mut frame, opts)
                .map_err(|e| e.to_string())?;
            frames += 1;
        }
        let n = rig.mesh.vertex_count();
        Ok((
            frames as f64 * n as f64 / start.elapsed().as_secs_f64() / 1e6,
            n,
        ))
    })
    .await
    .map_err(|e| e.to_string())?
}

/// `GET path`'s body (2xx only).
pub(crate) async fn get_bytes(cfg: &LoadConfig, path: &str) -> Result<Bytes, String> {
    let host = host_port(&cfg.url)?;
    let mut conn = Conn::open(&host, cfg.token.clone()).await?;
    let (status, body) = conn.send("GET", path, None, None, Bytes::new()).await?;
    if !(200..300).contains(&status) {
        return Err(format!("GET {path}: {status}"));
    }
    Ok(body)
}

/// `GET path` as JSON (2xx only).
pub(crate) async fn get_json(cfg: &LoadConfig, path: &str) -> Result<serde_json::Value, String> {
    let host = host_port(&cfg.url)?;
    let mut conn = Conn::open(&host, cfg.token.clone()).await?;
    let (status, body) = conn.send("GET", path, None, None, Bytes::new()).await?;
    if !(200..300).contains(&status) {
        return Err(format!(
            "GET {path}: {status} {}",
            String::from_utf8_lossy(&body)
        ));
    }
    serde_json::from_slice(&body).map_err(|e| e.to_string())
}

/// The server's `/metrics` text.
async fn metrics_text(cfg: &LoadConfig) -> Result<String, String> {
    let host = host_port(&cfg.url)?;
    let mut conn = Conn::open(&host, None).await?;
    let (_, body) = conn
        .send("GET", "/metrics", None, None, Bytes::new())
        .await?;
    Ok(String::from_utf8_lossy(&body).into_owned())
}

async fn metric(cfg: &LoadConfig, name: &str, rig: &str) -> Result<f64, String> {
    let text = metrics_text(cfg).await?;
    let prefix = format!("{name}{{rig=\"{rig}\"}} ");
    Ok(text
        .lines()
        .find_map(|l| l.strip_prefix(&prefix))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0.0))
}

/// The sum of every series of metric `name` (any labels), 0 if none.
pub(crate) async fn metric_sum(cfg: &LoadConfig, name: &str) -> Result<f64, String> {
    let text = metrics_text(cfg).await?;
    Ok(text
        .lines()
        .filter(|l| {
            l.strip_prefix(name)
                .is_some_and(|r| r.starts_with('{') || r.starts_with(' '))
        })
        .filter_map(|l| l.rsplit(' ').next()?.trim().parse::<f64>().ok())
        .sum())
}

pub(crate) async fn upload(
    cfg: &LoadConfig,
    bytes: Vec<u8>,
    ct: &str,
    name: &str,
) -> Result<String, String> {
    let host = host_port(&cfg.url)?;
    let mut conn = Conn::open(&host, cfg.token.clone()).await?;
    let (status, body) = conn
        .send(
            "POST",
            &format!("/v1/rigs?name={name}"),
            Some(ct),
            None,
            Bytes::from(bytes),
        )
        .await?;
    if status != 201 {
        return Err(format!(
            "upload {name}: {status} {}",
            String::from_utf8_lossy(&body)
        ));
    }
    let v: serde_json::Value = serde_json::from_slice(&body).map_err(|e| e.to_string())?;
    v["id"]
        .as_str()
        .map(str::to_owned)
        .ok_or_else(|| "no id".into())
}

/// Uploads CesiumMan and a synthetic rig of `vertices`: their ids.
pub(crate) async fn default_rigs(cfg: &LoadConfig, vertices: usize) -> Result<Vec<String>, String> {
    let cesium = upload(
        cfg,
        crate::fixtures::CESIUM_MAN.to_vec(),
        "model/gltf+json",
        "CesiumMan",
    )
    .await?;
    let synthetic = crate::procedural::synthetic_rig(vertices, 64, 4).map_err(|e| e.to_string())?;
    let glb = crate::rig::export::rig_glb(&synthetic);
    let synthetic = upload(
        cfg,
        glb,
        "model/gltf-binary",
        &format!("synthetic-{vertices}"),
    )
    .await?;
    Ok(vec![cesium, synthetic])
}

/// Runs everything; `progress` gets a line per step.
pub async fn run(
    cfg: &LoadConfig,
    mut progress: impl FnMut(&str),
) -> Result<Vec<RigReport>, String> {
    let mut rigs = cfg.rigs.clone();
    if rigs.is_empty() {
        progress("uploading CesiumMan and a synthetic rig");
        rigs = default_rigs(cfg, cfg.synthetic_vertices).await?;
    }
    let mut out = Vec::new();
    for rig in rigs {
        let host = host_port(&cfg.url)?;
        let mut conn = Conn::open(&host, cfg.token.clone()).await?;
        let (status, body) = conn
            .send("GET", &format!("/v1/rigs/{rig}"), None, None, Bytes::new())
            .await?;
        if status != 200 {
            return Err(format!(
                "rig {rig}: {status} {}",
                String::from_utf8_lossy(&body)
            ));
        }
        let summary: serde_json::Value =
            serde_json::from_slice(&body).map_err(|e| e.to_string())?;
        let vertices = summary["vertex_count"].as_u64().unwrap_or(0) as usize;
        let name = summary["name"].as_str().unwrap_or("").to_owned();
        let clip_len = summary["clips"][0]["duration"].as_f64().unwrap_or(1.0) as f32;
        let mut rest_rows = Vec::new();
        for &c in &cfg.clients {
            progress(&format!("{name}: REST frame, {c} clients"));
            rest_rows.push(rest(cfg, &rig, c, false, clip_len).await?);
        }
        progress(&format!("{name}: REST json, 8 clients"));
        rest_rows.push(rest(cfg, &rig, 8, true, clip_len).await?);
        // WebSocket direct mode and the in-process core take turns in three
        // slices each, so that a slow spell of the shared machine weighs on
        // both sides of their ratio alike.
        progress(&format!(
            "{name}: WebSocket direct mode and the in-process core, interleaved"
        ));
        let slice = LoadConfig {
            duration: cfg.duration / 3,
            ..cfg.clone()
        };
        let (mut ws_sum, mut q16_sum, mut core_sum) = (0.0, 0.0, 0.0);
        for _ in 0..3 {
            ws_sum += ws_direct(&slice, &rig, clip_len, 8, "f32").await?;
            q16_sum += ws_direct(&slice, &rig, clip_len, 8, "q16").await?;
            core_sum += core(&slice, &rig, clip_len).await?.0;
        }
        let (ws_fps, q16_fps, core_mvps) = (ws_sum / 3.0, q16_sum / 3.0, core_sum / 3.0);
        let q16_mvps = q16_fps * vertices as f64 / 1e6;
        progress(&format!("{name}: fan-out, 1 viewer"));
        let one = fanout(cfg, &rig, clip_len, 1).await?;
        progress(&format!("{name}: fan-out, {} viewers", cfg.viewers));
        let many = fanout(cfg, &rig, clip_len, cfg.viewers).await?;
        let ws_mvps = ws_fps * vertices as f64 / 1e6;
        out.push(RigReport {
            resident_bytes: metric(cfg, "skinwire_rig_resident_bytes", &rig).await?,
            array_bytes: metric(cfg, "skinwire_rig_array_bytes", &rig).await?,
            workspace_bytes: metric(cfg, "skinwire_pool_workspace_bytes", &rig).await?,
            rig,
            name,
            vertices,
            rest: rest_rows,
            ws_frames_per_s: ws_fps,
            ws_mvert_per_s: ws_mvps,
            core_mvert_per_s: core_mvps,
            ws_vs_core: ws_mvps / core_mvps,
            ws_q16_frames_per_s: q16_fps,
            ws_q16_mvert_per_s: q16_mvps,
            ws_q16_vs_core: q16_mvps / core_mvps,
            fanout_poster_fps: cfg.fanout_fps,
            single_viewer_fps: one,
            fanout_min_viewer_fps: many,
            fanout_viewers: cfg.viewers,
            fanout_ratio: many / one,
        });
    }
    Ok(out)
}

/// A fixed-width report.
pub fn table(reports: &[RigReport]) -> String {
    let mut s = String::new();
    for r in reports {
        s += &format!("rig {} ({}, {} vertices)\n", r.name, r.rig, r.vertices);
        s += &format!(
            "  {:<6} {:>7} {:>9} {:>10} {:>8} {:>8} {:>6}\n",
            "format", "clients", "requests", "req/s", "p50 ms", "p99 ms", "errors"
        );
        for x in &r.rest {
            s += &format!(
                "  {:<6} {:>7} {:>9} {:>10.0} {:>8.3} {:>8.3} {:>6}\n",
                x.format, x.clients, x.requests, x.rps, x.p50_ms, x.p99_ms, x.errors
            );
        }
        let json8 = r.rest.iter().find(|x| x.format == "json");
        let bin8 = r
            .rest
            .iter()
            .find(|x| x.format == "frame" && x.clients == 8);
        if let (Some(j), Some(b)) = (json8, bin8) {
            s += &format!(
                "  JSON at 8 clients: {:.2}x the binary request rate\n",
                j.rps / b.rps
            );
        }
        s += &format!(
            "  WebSocket direct: {:.0} frames/s = {:.1} Mvert/s; in-process core (1 thread): {:.1} Mvert/s; ratio {:.2}\n",
            r.ws_frames_per_s, r.ws_mvert_per_s, r.core_mvert_per_s, r.ws_vs_core
        );
        s += &format!(
            "  WebSocket direct, q16 frames: {:.0} frames/s = {:.1} Mvert/s; ratio {:.2}\n",
            r.ws_q16_frames_per_s, r.ws_q16_mvert_per_s, r.ws_q16_vs_core
        );
        s += &format!(
            "  Fan-out (poster at {:.0} fps): 1 viewer {:.1} fps; {} viewers, slowest {:.1} fps; ratio {:.2}\n",
            r.fanout_poster_fps,
            r.single_viewer_fps,
            r.fanout_viewers,
            r.fanout_min_viewer_fps,
            r.fanout_ratio
        );
        s += &format!(
            "  Memory: resident {:.2} MB, vertex+binding arrays {:.2} MB (ratio {:.2}); workspaces {:.2} MB\n",
            r.resident_bytes / 1e6,
            r.array_bytes / 1e6,
            r.resident_bytes / r.array_bytes.max(1.0),
            r.workspace_bytes / 1e6
        );
    }
    s
}
