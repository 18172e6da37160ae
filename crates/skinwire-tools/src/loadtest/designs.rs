//! The two ways a channel can span replicas, measured side by side on one
//! NATS server (`skinwire loadtest --replicas … --nats URL`), two clients
//! standing for the poster's replica A and a viewer's replica B:
//!
//! - **poses** (what `--fanout nats://` does): A publishes each frame's
//!   recipe ([`crate::wire::recipe`]) through the product's own
//!   [`NatsFanOut`]; B's makes the frame with the same core (a relay
//!   here, the service's [`crate::service::relay`] in a replica).
//! - **frames** (the design measured and not kept, a prototype here): A
//!   deforms once and publishes the encoded frame, in parts of at most the
//!   server's `max_payload` (less room for headers); B puts them together.
//!
//! For each: pose-to-frame-ready latency at B (one clock, one process),
//! NATS bytes per frame, the compute per frame on A and on B, this
//! process's CPU per frame, and, for poses, how many of B's frames differ
//! from A's (bit-identity).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bytes::{Bytes, BytesMut};
use futures_util::StreamExt;
use serde::Serialize;

use super::{LoadConfig, percentile};
use crate::pipeline::{FrameSpec, PoseSource, Workspace, fill_pose, render};
use crate::rig::{ImportLimits, Rig, import};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::clip::Wrap;
use crate::skin::{DeformOptions, MethodKind, Threads};
use crate::streams::{ChannelKey, FanOut, InProcess, NatsFanOut};
use crate::wire::bones_blending::BonesBlendingJson;
use crate::wire::frame::{Encoding, Q16Hint};

/// One design's figures.
#[derive(Debug, Clone, Serialize)]
pub struct DesignRow {
    /// `frames` or `poses`.
    pub design: String,
    /// Frames posted after the warm-up.
    pub posted: u64,
    /// Frames ready at B of those.
    pub received: u64,
    /// Pose-to-frame-ready-at-B median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// NATS bytes per frame (payloads and headers), A to one replica.
    pub nats_bytes_per_frame: f64,
    /// Compute on A per frame (median), µs: deform, encode and hand to
    /// the publisher, or sample and encode the pose.
    pub a_us_per_frame: f64,
    /// Compute on each viewer's replica per frame (median), µs.
    pub b_us_per_frame: f64,
    /// CPU time of this process (A and B and their NATS clients, not
    /// nats-server) per frame, µs, from `/proc/self/task/*/schedstat`.
    pub cpu_us_per_frame: f64,
    /// B's frames that differ from A's, bit for bit (poses only).
    pub mismatches: u64,
}

/// The CPU time of every thread of this process so far, ns (Linux; 0
/// elsewhere, which the report shows as 0).
fn process_cpu_ns() -> u64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// Both designs on one rig.
#[derive(Debug, Clone, Serialize)]
pub struct DesignsReport {
    /// Vertices.
    pub vertices: usize,
    /// Bytes of one frame.
    pub frame_bytes: usize,
    /// Bytes of one pose message (a recipe).
    pub pose_bytes: usize,
    /// The two rows.
    pub rows: Vec<DesignRow>,
}

/// A rig and the per-frame state to deform it: one replica's frame
/// pipeline.
struct Deformer {
    rig: Rig,
    binding: BonesBlendingBinding,
    ws: Workspace,
    buf: BytesMut,
}

impl Deformer {
    fn new(rig: Rig) -> Self {
        let skel = rig.mesh.skeleton();
        // No joint blended: the designs are measured with LBS.
        let binding = BonesBlendingJson::default()
            .resolve(skel)
            .and_then(|c| BonesBlendingBinding::build(&rig.mesh, &c).map_err(Into::into))
            .expect("the empty bones-blending configuration binds any rig");
        Self {
            ws: Workspace::new(skel, rig.mesh.vertex_count()),
            binding,
            buf: BytesMut::new(),
            rig,
        }
    }

    /// Samples the first clip at `time` into the pose.
    fn sample(&mut self, time: f32) {
        let source = PoseSource::ClipIndex {
            index: 0,
            time,
            wrap: Wrap::Loop,
        };
        fill_pose(&self.rig, source, &mut self.ws.pose).expect("a finite time of clip 0");
    }

    /// Deforms the current pose into an f32 frame (positions), as a stream does.
    fn frame(&mut self, seq: u32) -> Result<Bytes, String> {
        let spec = FrameSpec {
            seq,
            method: MethodKind::Lbs,
            normals: false,
            encoding: Encoding::F32,
            bounds: false,
            options: DeformOptions {
                threads: Threads::Single,
                ..DeformOptions::default()
            },
        };
        let buf = std::mem::take(&mut self.buf);
        let mut hint = Q16Hint::default();
        let (frame, _) = render(
            &self.rig,
            &self.binding,
            &mut self.ws,
            &spec,
            &mut hint,
            buf,
        )
        .map_err(|e| e.to_string())?;
        Ok(frame)
    }
}

fn hash(b: &[u8]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    b.hash(&mut h);
    h.finish()
}

/// Arrival times by seq, and B's compute.
#[derive(Default)]
struct Arrivals {
    at: Vec<(u32, Instant)>,
    b_micros: Vec<f64>,
    mismatches: u64,
}

fn row(
    design: &str,
    sent: &[Instant],
    first: u32,
    arrivals: &Arrivals,
    nats_bytes: f64,
    a_micros: &mut [f64],
    cpu_ns: u64,
) -> DesignRow {
    let median = |v: &mut [f64]| {
        v.sort_by(f64::total_cmp);
        percentile(v, 0.5)
    };
    let mut lat: Vec<f64> = arrivals
        .at
        .iter()
        .filter(|(s, _)| *s >= first)
        .filter_map(|(s, t)| {
            let sent = sent.get(*s as usize)?;
            Some(t.saturating_duration_since(*sent).as_secs_f64() * 1e3)
        })
        .collect();
    lat.sort_by(f64::total_cmp);
    let frames = sent.len().max(1) as f64;
    DesignRow {
        design: design.into(),
        posted: (sent.len() as u64).saturating_sub(u64::from(first)),
        received: lat.len() as u64,
        p50_ms: percentile(&lat, 0.5),
        p99_ms: percentile(&lat, 0.99),
        nats_bytes_per_frame: nats_bytes / frames,
        a_us_per_frame: median(a_micros),
        b_us_per_frame: median(&mut arrivals.b_micros.clone()),
        cpu_us_per_frame: cpu_ns as f64 / 1e3 / frames,
        mismatches: arrivals.mismatches,
    }
}

const WARM: Duration = Duration::from_millis(300);

/// A poster's clock: ticks at `fps` for the warm-up and `duration`,
/// numbering frames and keeping when each was posted.
struct Clock {
    pace: tokio::time::Interval,
    start: Instant,
    duration: Duration,
    sent: Vec<Instant>,
    first: Option<u32>,
}

impl Clock {
    fn new(fps: f64, duration: Duration) -> Self {
        Self {
            pace: tokio::time::interval(Duration::from_secs_f64(1.0 / fps.max(1.0))),
            start: Instant::now(),
            duration,
            sent: Vec::new(),
            first: None,
        }
    }

    /// Waits for the next tick: the frame's number, or `None` when done.
    async fn next(&mut self) -> Option<u32> {
        if self.start.elapsed() >= WARM + self.duration {
            return None;
        }
        self.pace.tick().await;
        let seq = self.sent.len() as u32;
        if self.first.is_none() && self.start.elapsed() >= WARM {
            self.first = Some(seq);
        }
        self.sent.push(Instant::now());
        Some(seq)
    }
}

/// Connects a NATS link (blocking, off the async threads).
async fn link(url: &str) -> Result<Arc<crate::nats::NatsLink>, String> {
    let (opts, _) = crate::nats::NatsOptions::parse(url, "skinwire-bench", "rigs")
        .map_err(|e| e.to_string())?;
    let link = tokio::task::spawn_blocking(move || crate::nats::NatsLink::connect(opts))
        .await
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
    if !link.connected() {
        return Err(format!("NATS at {url} does not answer"));
    }
    Ok(link)
}

/// The frames design, a prototype: A publishes each frame in parts, B
/// puts them together (headers `frame` and `part: i/n`).
async fn frames(url: &str, rig: Rig, fps: f64, duration: Duration) -> Result<DesignRow, String> {
    let connect = |u: String| async move {
        async_nats::connect(u.as_str())
            .await
            .map_err(|e| format!("NATS {u}: {e}"))
    };
    let (ca, cb) = (
        connect(url.to_owned()).await?,
        connect(url.to_owned()).await?,
    );
    let subject = format!("skinwire-bench.frames.{}", uuid::Uuid::new_v4().simple());
    let mut sub = cb
        .subscribe(subject.clone())
        .await
        .map_err(|e| e.to_string())?;
    cb.flush().await.map_err(|e| e.to_string())?;
    let arrivals = Arc::new(Mutex::new(Arrivals::default()));
    let sink = Arc::clone(&arrivals);
    let reader = tokio::spawn(async move {
        let mut building: Option<(String, Vec<Option<Bytes>>)> = None;
        while let Some(msg) = sub.next().await {
            let t = Instant::now();
            let Some(h) = msg.headers.as_ref() else {
                continue;
            };
            let (Some(id), Some(part)) = (h.get("frame"), h.get("part")) else {
                continue;
            };
            let Some((i, n)) = part
                .as_str()
                .split_once('/')
                .and_then(|(i, n)| Some((i.parse::<usize>().ok()?, n.parse::<usize>().ok()?)))
            else {
                continue;
            };
            if n == 0 || i >= n {
                continue;
            }
            if !matches!(&building, Some((b, p)) if b == id.as_str() && p.len() == n) {
                building = Some((id.as_str().to_owned(), vec![None; n]));
            }
            let (_, parts) = building.as_mut().expect("set above");
            parts[i] = Some(msg.payload);
            if parts.iter().all(Option::is_some) {
                let mut whole = BytesMut::new();
                for p in parts.iter().flatten() {
                    whole.extend_from_slice(p);
                }
                building = None;
                if let Some((seq, _, _)) = crate::wire::frame::header(&whole) {
                    let done = Instant::now();
                    let mut a = sink.lock().unwrap_or_else(|e| e.into_inner());
                    a.at.push((seq, done));
                    a.b_micros.push(done.duration_since(t).as_secs_f64() * 1e6);
                }
            }
        }
    });
    let max_part = ca.max_payload().saturating_sub(512).max(4096);
    let cpu = process_cpu_ns();
    let mut core = Deformer::new(rig);
    let clip_len = core.rig.clips[0].duration().max(1e-3);
    let (mut a_micros, mut nats_bytes) = (Vec::new(), 0.0);
    let mut clock = Clock::new(fps, duration);
    while let Some(seq) = clock.next().await {
        let t = Instant::now();
        core.sample((seq as f32 / 30.0) % clip_len);
        let f = core.frame(seq)?;
        a_micros.push(t.elapsed().as_secs_f64() * 1e6);
        let parts = f.len().div_ceil(max_part).max(1);
        for i in 0..parts {
            let mut h = async_nats::HeaderMap::new();
            h.insert("frame", seq.to_string().as_str());
            h.insert("part", format!("{i}/{parts}").as_str());
            let body = f.slice(i * max_part..((i + 1) * max_part).min(f.len()));
            nats_bytes += (body.len() + crate::streams::nats_header_block_len(&h)) as f64;
            ca.publish_with_headers(subject.clone(), h, body)
                .await
                .map_err(|e| e.to_string())?;
        }
    }
    ca.flush().await.map_err(|e| e.to_string())?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let cpu = process_cpu_ns().saturating_sub(cpu);
    reader.abort();
    let got = std::mem::take(&mut *arrivals.lock().unwrap_or_else(|e| e.into_inner()));
    Ok(row(
        "frames",
        &clock.sent,
        clock.first.unwrap_or(0),
        &got,
        nats_bytes,
        &mut a_micros,
        cpu,
    ))
}

/// B's relay in the harness: its own core on the rig, recording when
/// each frame is ready and whether it is A's.
struct HarnessRelay {
    core: Mutex<Deformer>,
    arrivals: Arc<Mutex<Arrivals>>,
    expected: Arc<Mutex<HashMap<u32, u64>>>,
}

impl crate::streams::Relay for HarnessRelay {
    fn render(
        &self,
        _key: &ChannelKey,
        recipe: Bytes,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = Option<Bytes>> + Send>> {
        let t = Instant::now();
        let mut core = self.core.lock().unwrap_or_else(|e| e.into_inner());
        let frame = crate::wire::recipe::decode(&recipe, &mut core.ws.pose)
            .and_then(|head| core.frame(head.seq).ok());
        let done = Instant::now();
        if let Some(f) = &frame
            && let Some((seq, _, _)) = crate::wire::frame::header(f)
        {
            let same = self
                .expected
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .get(&seq)
                == Some(&hash(f));
            let mut a = self.arrivals.lock().unwrap_or_else(|e| e.into_inner());
            a.at.push((seq, done));
            a.b_micros.push(done.duration_since(t).as_secs_f64() * 1e6);
            a.mismatches += u64::from(!same);
        }
        Box::pin(std::future::ready(frame))
    }
}

/// The poses design through two `NatsFanOut`s (replicas A and B).
async fn poses(url: &str, rig: Rig, fps: f64, duration: Duration) -> Result<DesignRow, String> {
    let (la, lb) = (link(url).await?, link(url).await?);
    let a = NatsFanOut::new(InProcess::default(), Arc::clone(&la));
    let b = NatsFanOut::new(InProcess::default(), Arc::clone(&lb));
    let arrivals = Arc::new(Mutex::new(Arrivals::default()));
    // What A's own frames hash to, so B's can be compared bit for bit.
    let expected: Arc<Mutex<HashMap<u32, u64>>> = Arc::default();
    b.set_relay(Arc::new(HarnessRelay {
        core: Mutex::new(Deformer::new(rig.clone())),
        arrivals: Arc::clone(&arrivals),
        expected: Arc::clone(&expected),
    }));
    let key = ChannelKey {
        tenant: "default".into(),
        rig: "bench".into(),
        name: uuid::Uuid::new_v4().simple().to_string(),
    };
    let _rx = b.subscribe(&key).map_err(|e| e.to_string())?;
    a.join(&key).map_err(|e| e.to_string())?;
    // Subscriptions are made on the links' runtimes: let them settle.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let bytes = || {
        la.counters
            .published_bytes
            .load(std::sync::atomic::Ordering::Relaxed)
    };
    let before = bytes();
    let cpu = process_cpu_ns();
    let mut core = Deformer::new(rig);
    let clip_len = core.rig.clips[0].duration().max(1e-3);
    let mut a_micros = Vec::new();
    let mut recipe = Vec::new();
    let mut clock = Clock::new(fps, duration);
    while let Some(seq) = clock.next().await {
        let t = Instant::now();
        core.sample((seq as f32 / 30.0) % clip_len);
        let head = crate::wire::recipe::RecipeHead {
            seq,
            method: crate::skin::MethodKind::Lbs,
            normals: false,
            encoding: crate::wire::frame::Encoding::F32,
            bounds: false,
            hint: Default::default(),
        };
        crate::wire::recipe::encode(&head, &core.ws.pose, &mut recipe);
        a_micros.push(t.elapsed().as_secs_f64() * 1e6);
        // A's frame for its own viewers (not in A's figure: the frames
        // design makes it too), kept to check B's against.
        let own = core.frame(seq)?;
        expected
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(seq, hash(&own));
        a.publish(&key, own);
        a.publish_recipe(&key, Bytes::copy_from_slice(&recipe));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let cpu = process_cpu_ns().saturating_sub(cpu);
    let nats_bytes = bytes() - before;
    a.leave(&key, true);
    b.leave(&key, false);
    let got = std::mem::take(&mut *arrivals.lock().unwrap_or_else(|e| e.into_inner()));
    Ok(row(
        "poses",
        &clock.sent,
        clock.first.unwrap_or(0),
        &got,
        nats_bytes as f64,
        &mut a_micros,
        cpu,
    ))
}

/// Both designs on rig `rig` of the replica `first` (downloaded as GLB),
/// frames then poses, each for `duration` at `fps`.
pub async fn compare(
    url: &str,
    first: &LoadConfig,
    rig: &str,
    fps: f64,
    duration: Duration,
) -> Result<DesignsReport, String> {
    let glb = super::get_bytes(first, &format!("/v1/rigs/{rig}/gltf")).await?;
    let rig = tokio::task::spawn_blocking(move || import(&glb, &ImportLimits::default()))
        .await
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
    if rig.clips.is_empty() {
        return Err("the design comparison plays the rig's first clip; it has none".into());
    }
    let vertices = rig.mesh.vertex_count();
    let mut probe = Deformer::new(rig.clone());
    probe.sample(0.0);
    let frame_bytes = probe.frame(0)?.len();
    let mut msg = Vec::new();
    let head = crate::wire::recipe::RecipeHead {
        seq: 0,
        method: crate::skin::MethodKind::Lbs,
        normals: false,
        encoding: crate::wire::frame::Encoding::F32,
        bounds: false,
        hint: Default::default(),
    };
    crate::wire::recipe::encode(&head, &probe.ws.pose, &mut msg);
    let p = poses(url, rig.clone(), fps, duration).await?;
    let f = frames(url, rig, fps, duration).await?;
    Ok(DesignsReport {
        vertices,
        frame_bytes,
        pose_bytes: msg.len(),
        rows: vec![p, f],
    })
}

/// The comparison as table lines.
pub fn table(d: &DesignsReport) -> String {
    let mut s = format!(
        "  fan-out designs (one frame {} bytes, one pose {} bytes):\n  {:<7} {:>9} {:>9} {:>12} {:>10} {:>10} {:>10}\n",
        d.frame_bytes,
        d.pose_bytes,
        "design",
        "p50 ms",
        "p99 ms",
        "NATS B/frame",
        "A µs/frame",
        "B µs/frame",
        "mismatch"
    );
    for r in &d.rows {
        s += &format!(
            "  {:<7} {:>9.3} {:>9.3} {:>12.0} {:>10.1} {:>10.1} {:>11.1} {:>9}   ({} of {} frames)\n",
            r.design,
            r.p50_ms,
            r.p99_ms,
            r.nats_bytes_per_frame,
            r.a_us_per_frame,
            r.b_us_per_frame,
            r.cpu_us_per_frame,
            r.mismatches,
            r.received,
            r.posted
        );
    }
    s
}
