//! `skinwire loadtest --link`: what a viewer on a real network receives.
//!
//! A poster posts a rig's clip at a fixed rate to a channel (with
//! `?echo=false`, so its own link carries poses, not frames) while one
//! viewer watches the channel, once per encoding: `f32`, `q16`, and `mq16`
//! (the viewer asks for it; the poster posts `q16`, which the channel's
//! encoder compresses). Poster and viewer run in this process on one
//! clock, so a frame's latency is from its pose's send to the frame's
//! arrival. Run across a shaped link (`tools/shaped-link.sh`: two network
//! namespaces, `tc netem`), it measures whether the encoding fits it.
//!
//! The first second of each run is a warm-up (TCP's slow start, the first
//! key frame) and is not counted.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio_tungstenite::tungstenite::Message;

use super::{LoadConfig, percentile, upload, ws_connect};
use crate::wire::mq16::Mq16Decoder;

/// Time at the start of each run that is not counted.
const WARM_UP: Duration = Duration::from_secs(1);

/// How frames travel to the viewer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkEncoding {
    /// The core's floats.
    F32,
    /// 16-bit positions over a box.
    Q16,
    /// `q16` compressed per viewer from its channel.
    Mq16,
}

impl LinkEncoding {
    /// Every encoding, in the report's order.
    pub const ALL: [LinkEncoding; 3] = [LinkEncoding::F32, LinkEncoding::Q16, LinkEncoding::Mq16];

    /// The query-string name.
    pub fn as_str(self) -> &'static str {
        match self {
            LinkEncoding::F32 => "f32",
            LinkEncoding::Q16 => "q16",
            LinkEncoding::Mq16 => "mq16",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|e| e.as_str() == s)
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// `http://host:port` of the server.
    pub url: String,
    /// Bearer token.
    pub token: Option<String>,
    /// A stored rig to play (its first clip); `None` uploads
    /// [`crate::procedural::humanoid_rig`] of `vertices`.
    pub rig: Option<String>,
    /// Vertices of the uploaded humanoid.
    pub vertices: usize,
    /// The poster's rate, poses per second.
    pub fps: f64,
    /// Each run's length, the warm-up included.
    pub duration: Duration,
    /// The encodings to run, in order.
    pub encodings: Vec<LinkEncoding>,
    /// Whether frames carry normals.
    pub normals: bool,
}

/// One encoding's figures.
#[derive(Debug, Clone, Serialize)]
pub struct LinkRow {
    /// The encoding.
    pub encoding: LinkEncoding,
    /// Vertices of the rig.
    pub vertices: usize,
    /// Poses posted per second (counted window).
    pub posted_per_s: f64,
    /// Frames the viewer received per second (counted window).
    pub frames_per_s: f64,
    /// Mean bytes per received frame.
    pub bytes_per_frame: f64,
    /// Received megabits per second.
    pub mbit_per_s: f64,
    /// Pose-to-frame latency, median, ms.
    pub latency_p50_ms: f64,
    /// Pose-to-frame latency, 99th percentile, ms.
    pub latency_p99_ms: f64,
    /// Posted frames the viewer never received (latest-value-wins skips).
    pub skipped: u64,
    /// Frames that failed to decode (`mq16`: must be 0).
    pub decode_errors: u64,
    /// Errors the poster's stream reported.
    pub poster_errors: u64,
    /// The first decode error, if any.
    pub first_error: Option<String>,
}

/// Uploads the rig if needed and runs every encoding in turn.
pub async fn run(cfg: &LinkConfig, mut progress: impl FnMut(&str)) -> Result<Vec<LinkRow>, String> {
    let lc = LoadConfig::endpoint(&cfg.url, cfg.token.clone());
    let rig = match &cfg.rig {
        Some(r) => r.clone(),
        None => {
            progress(&format!("uploading a {}-vertex humanoid", cfg.vertices));
            let rig = crate::procedural::humanoid_rig(cfg.vertices).map_err(|e| e.to_string())?;
            let glb = crate::rig::export::rig_glb(&rig);
            upload(
                &lc,
                glb,
                "model/gltf-binary",
                &format!("humanoid-{}", cfg.vertices),
            )
            .await?
        }
    };
    let summary = super::get_json(&lc, &format!("/v1/rigs/{rig}")).await?;
    let vertices = summary["vertex_count"].as_u64().unwrap_or(0) as usize;
    let clip_len = summary["clips"][0]["duration"]
        .as_f64()
        .ok_or_else(|| format!("rig {rig} has no clip to play"))?;
    let mut rows = Vec::new();
    for &encoding in &cfg.encodings {
        progress(&format!(
            "{}: {} poses/s for {:?}",
            encoding.as_str(),
            cfg.fps,
            cfg.duration
        ));
        rows.push(one(cfg, &lc, &rig, vertices, clip_len, encoding).await?);
    }
    Ok(rows)
}

/// When each pose was sent, by sequence number.
type SentAt = Arc<Mutex<Vec<Instant>>>;

async fn one(
    cfg: &LinkConfig,
    lc: &LoadConfig,
    rig: &str,
    vertices: usize,
    clip_len: f64,
    encoding: LinkEncoding,
) -> Result<LinkRow, String> {
    let channel = format!(
        "link-{}-{}",
        encoding.as_str(),
        uuid::Uuid::new_v4().simple()
    );
    let viewer_query = match encoding {
        LinkEncoding::Mq16 => "&encoding=mq16",
        _ => "",
    };
    let poster_encoding = match encoding {
        LinkEncoding::F32 => "f32",
        _ => "q16",
    };
    let mut viewer = ws_connect(
        lc,
        &format!("/v1/rigs/{rig}/watch?channel={channel}{viewer_query}"),
    )
    .await?;
    let poster = ws_connect(
        lc,
        &format!("/v1/rigs/{rig}/stream?channel={channel}&encoding={poster_encoding}&echo=false"),
    )
    .await?;
    let sent_at: SentAt = Arc::new(Mutex::new(Vec::new()));
    let start = Instant::now();
    let counted_from = start + WARM_UP.min(cfg.duration / 2);
    let end = start + cfg.duration;
    let posting = tokio::spawn(post(
        poster,
        Arc::clone(&sent_at),
        cfg.fps,
        clip_len,
        cfg.normals,
        end,
    ));

    let mut decoder =
        (encoding == LinkEncoding::Mq16).then(|| Mq16Decoder::with_max_vertices(vertices));
    let mut decoded = Vec::new();
    let (mut frames, mut bytes, mut decode_errors) = (0u64, 0u64, 0u64);
    let mut latencies = Vec::new();
    let mut first_error = None;
    // Frames still in flight when posting stops get a moment to arrive.
    let drain_until = end + Duration::from_millis(500);
    loop {
        let left = drain_until.saturating_duration_since(Instant::now());
        let msg = match tokio::time::timeout(left, viewer.next()).await {
            Err(_) => break,
            Ok(Some(Ok(m))) => m,
            Ok(other) => return Err(format!("the viewer's socket ended: {other:?}")),
        };
        let Message::Binary(b) = msg else { continue };
        let arrived = Instant::now();
        if let Some(d) = decoder.as_mut()
            && let Err(e) = d.decode(&b, &mut decoded)
        {
            decode_errors += 1;
            first_error.get_or_insert_with(|| e.to_string());
        }
        let Some((seq, _, _)) = crate::wire::frame::header(&b) else {
            decode_errors += 1;
            continue;
        };
        let sent = sent_at
            .lock()
            .map_err(|e| e.to_string())?
            .get(seq as usize)
            .copied();
        match sent {
            Some(t) if t >= counted_from && t < end => {
                frames += 1;
                bytes += b.len() as u64;
                latencies.push(arrived.duration_since(t).as_secs_f64() * 1e3);
            }
            _ => {}
        }
    }
    let poster_errors = posting.await.map_err(|e| e.to_string())??;
    let _ = viewer.close(None).await;
    let sent = sent_at.lock().map_err(|e| e.to_string())?;
    let posted = sent
        .iter()
        .filter(|t| **t >= counted_from && **t < end)
        .count() as u64;
    let window = end.duration_since(counted_from).as_secs_f64();
    latencies.sort_by(f64::total_cmp);
    Ok(LinkRow {
        encoding,
        vertices,
        posted_per_s: posted as f64 / window,
        frames_per_s: frames as f64 / window,
        bytes_per_frame: bytes as f64 / frames.max(1) as f64,
        mbit_per_s: bytes as f64 * 8.0 / window / 1e6,
        latency_p50_ms: percentile(&latencies, 0.5),
        latency_p99_ms: percentile(&latencies, 0.99),
        skipped: posted.saturating_sub(frames),
        decode_errors,
        poster_errors,
        first_error,
    })
}

/// Posts the clip at `fps` until `end`, recording each pose's send time;
/// reads the poster's socket for errors. Returns the errors counted.
async fn post(
    ws: super::Ws,
    sent_at: SentAt,
    fps: f64,
    clip_len: f64,
    normals: bool,
    end: Instant,
) -> Result<u64, String> {
    let (mut tx, mut rx) = ws.split();
    let errors = tokio::spawn(async move {
        let mut n = 0u64;
        while let Some(Ok(m)) = rx.next().await {
            if matches!(m, Message::Text(t) if t.contains("\"error\"")) {
                n += 1;
            }
        }
        n
    });
    let mut pace = tokio::time::interval(Duration::from_secs_f64(1.0 / fps.clamp(0.1, 1000.0)));
    pace.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut seq = 0u64;
    while Instant::now() < end {
        pace.tick().await;
        let time = (seq as f64 / fps) % clip_len.max(1e-3);
        let msg = format!(
            "{{\"seq\":{seq},\"normals\":{normals},\"clip\":{{\"index\":0,\"time\":{time}}}}}"
        );
        sent_at
            .lock()
            .map_err(|e| e.to_string())?
            .push(Instant::now());
        tx.send(Message::Text(msg.into()))
            .await
            .map_err(|e| format!("poster: {e}"))?;
        seq += 1;
    }
    let _ = tx.close().await;
    // The reader ends with the close handshake; a server that never
    // answers it does not hold the report up.
    Ok(tokio::time::timeout(Duration::from_secs(2), errors)
        .await
        .ok()
        .and_then(Result::ok)
        .unwrap_or(0))
}

/// A fixed-width report.
pub fn table(rows: &[LinkRow]) -> String {
    let mut s = format!(
        "{:<6} {:>9} {:>9} {:>9} {:>12} {:>8} {:>8} {:>8} {:>8} {:>7}\n",
        "enc",
        "vertices",
        "posted/s",
        "frames/s",
        "bytes/frame",
        "Mbit/s",
        "p50 ms",
        "p99 ms",
        "skipped",
        "errors"
    );
    for r in rows {
        s += &format!(
            "{:<6} {:>9} {:>9.1} {:>9.1} {:>12.0} {:>8.1} {:>8.1} {:>8.1} {:>8} {:>7}\n",
            r.encoding.as_str(),
            r.vertices,
            r.posted_per_s,
            r.frames_per_s,
            r.bytes_per_frame,
            r.mbit_per_s,
            r.latency_p50_ms,
            r.latency_p99_ms,
            r.skipped,
            r.decode_errors + r.poster_errors
        );
    }
    s
}
