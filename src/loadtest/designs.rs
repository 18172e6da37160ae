//! The two ways a channel can span replicas, measured side by side on one
//! NATS server (`skinwire loadtest --replicas … --nats URL`), two clients
//! standing for the poster's replica A and a viewer's replica B:
//!
//! - **frames** (what `--fanout nats://` does): A deforms once and
//!   publishes the encoded frame through the product's own
//!   [`NatsFanOut`], in parts when over the server's `max_payload`; B hands
//!   it on. Measured through two `NatsFanOut`s, one per replica.
//! - **poses** (the design not kept): A publishes the pose (every joint's
//!   override, bit for bit), B deforms it with the same core for its own
//!   viewers. A prototype here: a pose codec and a raw subscriber.
//!
//! For each: pose-to-frame-ready latency at B (one clock, one process),
//! NATS bytes per frame, the compute per frame on A and on B, and, for
//! poses, how many of B's frames differ from A's (bit-identity).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bytes::{Bytes, BytesMut};
use futures_util::StreamExt;
use glam::{Quat, Vec3};
use serde::Serialize;

use super::{LoadConfig, percentile};
use crate::rig::{ImportLimits, Rig, import};
use crate::skin::clip::Wrap;
use crate::skin::pose::{JointPose, UnitQuat};
use crate::skin::{DeformOptions, JointCache, Method, Pose, Threads, deform_into};
use crate::streams::{ChannelKey, FanOut, InProcess, NatsFanOut};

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
    /// B's frames that differ from A's, bit for bit (poses only).
    pub mismatches: u64,
}

/// Both designs on one rig.
#[derive(Debug, Clone, Serialize)]
pub struct DesignsReport {
    /// Vertices.
    pub vertices: usize,
    /// Bytes of one frame.
    pub frame_bytes: usize,
    /// Bytes of one pose message.
    pub pose_bytes: usize,
    /// The two rows.
    pub rows: Vec<DesignRow>,
}

/// A rig and the per-frame state to deform it: one replica's core.
struct Deformer {
    rig: Rig,
    pose: Pose,
    cache: JointCache,
    buf: BytesMut,
}

impl Deformer {
    fn new(rig: Rig) -> Self {
        let skel = rig.mesh.skeleton();
        Self {
            pose: Pose::for_skeleton(skel),
            cache: JointCache::new(skel),
            buf: BytesMut::new(),
            rig,
        }
    }

    /// Samples the first clip at `time` into the pose.
    fn sample(&mut self, time: f32) {
        self.rig.clips[0].sample_into(time, Wrap::Loop, &mut self.pose);
    }

    /// Deforms the current pose into an f32 frame (positions), as a stream does.
    fn frame(&mut self, seq: u32) -> Result<Bytes, String> {
        let opts = DeformOptions {
            threads: Threads::Single,
            ..DeformOptions::default()
        };
        let (rig, pose, cache) = (&self.rig, &self.pose, &mut self.cache);
        crate::wire::frame::encode_with(
            seq,
            rig.mesh.vertex_count(),
            false,
            &mut self.buf,
            |p, n| deform_into(&rig.mesh, pose, Method::Lbs, cache, p, n, opts),
        )
        .map_err(|e| e.to_string())?;
        Ok(self.buf.split().freeze())
    }
}

const HAS_ROTATION: u8 = 1;
const HAS_DELTA: u8 = 2;
const HAS_TRANSLATION: u8 = 4;
const HAS_SCALE: u8 = 8;

/// A pose message: `seq` (u32 LE), then per joint a byte of which
/// overrides follow and their f32 components (LE), bit for bit.
fn encode_pose(seq: u32, pose: &Pose, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&seq.to_le_bytes());
    let put = |xs: &[f32], out: &mut Vec<u8>| {
        for x in xs {
            out.extend_from_slice(&x.to_le_bytes());
        }
    };
    for j in pose.as_slice() {
        let bit = |present: bool, flag: u8| if present { flag } else { 0 };
        let mask = bit(j.rotation.is_some(), HAS_ROTATION)
            | bit(j.delta_rotation.is_some(), HAS_DELTA)
            | bit(j.translation.is_some(), HAS_TRANSLATION)
            | bit(j.scale.is_some(), HAS_SCALE);
        out.push(mask);
        if let Some(q) = j.rotation {
            put(&q.get().to_array(), out);
        }
        if let Some(q) = j.delta_rotation {
            put(&q.get().to_array(), out);
        }
        if let Some(v) = j.translation {
            put(&v.to_array(), out);
        }
        if let Some(v) = j.scale {
            put(&v.to_array(), out);
        }
    }
}

/// Reads a pose message into `pose` (sized for the rig): its `seq`, or
/// `None` if it is short, long, or carries a non-finite number.
fn decode_pose(bytes: &[u8], pose: &mut Pose) -> Option<u32> {
    /// A cursor over the message.
    struct Cursor<'a>(&'a [u8]);
    impl Cursor<'_> {
        fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
            let (head, rest) = self.0.split_at_checked(N)?;
            self.0 = rest;
            head.try_into().ok()
        }
        fn floats<const N: usize>(&mut self) -> Option<[f32; N]> {
            let mut v = [0.0; N];
            for x in &mut v {
                *x = f32::from_le_bytes(self.take()?);
                if !x.is_finite() {
                    return None;
                }
            }
            Some(v)
        }
    }
    let mut c = Cursor(bytes);
    let seq = u32::from_le_bytes(c.take()?);
    let mut parsed = Vec::with_capacity(pose.len());
    for _ in 0..pose.len() {
        let [mask] = c.take()?;
        let mut j = JointPose::default();
        if mask & HAS_ROTATION != 0 {
            j.rotation = Some(UnitQuat::from_unit(Quat::from_array(c.floats()?)));
        }
        if mask & HAS_DELTA != 0 {
            j.delta_rotation = Some(UnitQuat::from_unit(Quat::from_array(c.floats()?)));
        }
        if mask & HAS_TRANSLATION != 0 {
            j.translation = Some(Vec3::from_array(c.floats()?));
        }
        if mask & HAS_SCALE != 0 {
            j.scale = Some(Vec3::from_array(c.floats()?));
        }
        parsed.push(j);
    }
    if !c.0.is_empty() {
        return None;
    }
    for (i, j) in parsed.into_iter().enumerate() {
        *pose.joint_mut(crate::skin::JointIndex::from_raw(i)) = j;
    }
    Some(seq)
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
        mismatches: arrivals.mismatches,
    }
}

const WARM: Duration = Duration::from_millis(300);

/// The frames design through two `NatsFanOut`s (replicas A and B).
async fn frames(url: &str, rig: Rig, fps: f64, duration: Duration) -> Result<DesignRow, String> {
    let link = |url: String| async move {
        let (opts, _) = crate::nats::NatsOptions::parse(&url, "skinwire-bench", "rigs")
            .map_err(|e| e.to_string())?;
        tokio::task::spawn_blocking(move || crate::nats::NatsLink::connect(opts))
            .await
            .map_err(|e| e.to_string())?
            .map_err(|e| e.to_string())
    };
    let (la, lb) = (link(url.to_owned()).await?, link(url.to_owned()).await?);
    if !la.connected() || !lb.connected() {
        return Err(format!("NATS at {url} does not answer"));
    }
    let a = NatsFanOut::new(InProcess::default(), Arc::clone(&la));
    let b = NatsFanOut::new(InProcess::default(), Arc::clone(&lb));
    let key = ChannelKey {
        rig: "bench".into(),
        name: uuid::Uuid::new_v4().simple().to_string(),
    };
    let mut rx = b.subscribe(&key).map_err(|e| e.to_string())?;
    a.join(&key).map_err(|e| e.to_string())?;
    let arrivals = Arc::new(Mutex::new(Arrivals::default()));
    let sink = Arc::clone(&arrivals);
    let reader = tokio::spawn(async move {
        while rx.changed().await.is_ok() {
            let seq = rx
                .borrow_and_update()
                .as_ref()
                .and_then(|f| crate::wire::frame::header(f));
            if let Some((seq, _, _)) = seq {
                sink.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .at
                    .push((seq, Instant::now()));
            }
        }
    });
    // Subscriptions are made on the links' runtimes: let them settle.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let before = la
        .counters
        .published_bytes
        .load(std::sync::atomic::Ordering::Relaxed);
    let mut core = Deformer::new(rig);
    let clip_len = core.rig.clips[0].duration().max(1e-3);
    let (mut sent, mut a_micros, mut first) = (Vec::new(), Vec::new(), None);
    let mut pace = tokio::time::interval(Duration::from_secs_f64(1.0 / fps.max(1.0)));
    let start = Instant::now();
    while start.elapsed() < WARM + duration {
        pace.tick().await;
        if first.is_none() && start.elapsed() >= WARM {
            first = Some(sent.len() as u32);
        }
        let seq = sent.len() as u32;
        let t = Instant::now();
        sent.push(t);
        core.sample((seq as f32 / 30.0) % clip_len);
        let f = core.frame(seq)?;
        a.publish(&key, f);
        a_micros.push(t.elapsed().as_secs_f64() * 1e6);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let nats_bytes = la
        .counters
        .published_bytes
        .load(std::sync::atomic::Ordering::Relaxed)
        - before;
    a.leave(&key, true);
    b.leave(&key, false);
    reader.abort();
    let got = std::mem::take(&mut *arrivals.lock().unwrap_or_else(|e| e.into_inner()));
    Ok(row(
        "frames",
        &sent,
        first.unwrap_or(0),
        &got,
        nats_bytes as f64,
        &mut a_micros,
    ))
}

/// The poses design: A publishes poses, B deforms them.
async fn poses(url: &str, rig: Rig, fps: f64, duration: Duration) -> Result<DesignRow, String> {
    let connect = |u: String| async move {
        async_nats::connect(u.as_str())
            .await
            .map_err(|e| format!("NATS {u}: {e}"))
    };
    let (ca, cb) = (
        connect(url.to_owned()).await?,
        connect(url.to_owned()).await?,
    );
    let subject = format!("skinwire-bench.poses.{}", uuid::Uuid::new_v4().simple());
    let mut sub = cb
        .subscribe(subject.clone())
        .await
        .map_err(|e| e.to_string())?;
    cb.flush().await.map_err(|e| e.to_string())?;
    // What A's own frames hash to, so B's can be compared bit for bit.
    let expected: Arc<Mutex<HashMap<u32, u64>>> = Arc::default();
    let arrivals = Arc::new(Mutex::new(Arrivals::default()));
    let (sink, want) = (Arc::clone(&arrivals), Arc::clone(&expected));
    let mut replica_b = Deformer::new(rig.clone());
    let reader = tokio::spawn(async move {
        while let Some(msg) = sub.next().await {
            let t = Instant::now();
            let Some(seq) = decode_pose(&msg.payload, &mut replica_b.pose) else {
                continue;
            };
            let Ok(f) = replica_b.frame(seq) else {
                continue;
            };
            let done = Instant::now();
            let mut a = sink.lock().unwrap_or_else(|e| e.into_inner());
            a.at.push((seq, done));
            a.b_micros.push(done.duration_since(t).as_secs_f64() * 1e6);
            let same = want.lock().unwrap_or_else(|e| e.into_inner()).get(&seq) == Some(&hash(&f));
            a.mismatches += u64::from(!same);
        }
    });
    let mut core = Deformer::new(rig);
    let clip_len = core.rig.clips[0].duration().max(1e-3);
    let (mut sent, mut a_micros, mut nats_bytes, mut first) = (Vec::new(), Vec::new(), 0.0, None);
    let mut msg = Vec::new();
    let mut pace = tokio::time::interval(Duration::from_secs_f64(1.0 / fps.max(1.0)));
    let start = Instant::now();
    while start.elapsed() < WARM + duration {
        pace.tick().await;
        if first.is_none() && start.elapsed() >= WARM {
            first = Some(sent.len() as u32);
        }
        let seq = sent.len() as u32;
        let t = Instant::now();
        sent.push(t);
        core.sample((seq as f32 / 30.0) % clip_len);
        encode_pose(seq, &core.pose, &mut msg);
        a_micros.push(t.elapsed().as_secs_f64() * 1e6);
        nats_bytes += msg.len() as f64;
        // A's frame for its own viewers (not in A's figure: the frames
        // design does the same work), kept to check B's against.
        let own = core.frame(seq)?;
        expected
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(seq, hash(&own));
        ca.publish(subject.clone(), Bytes::copy_from_slice(&msg))
            .await
            .map_err(|e| e.to_string())?;
    }
    ca.flush().await.map_err(|e| e.to_string())?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    reader.abort();
    let got = std::mem::take(&mut *arrivals.lock().unwrap_or_else(|e| e.into_inner()));
    Ok(row(
        "poses",
        &sent,
        first.unwrap_or(0),
        &got,
        nats_bytes,
        &mut a_micros,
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
    encode_pose(0, &probe.pose, &mut msg);
    let f = frames(url, rig.clone(), fps, duration).await?;
    let p = poses(url, rig, fps, duration).await?;
    Ok(DesignsReport {
        vertices,
        frame_bytes,
        pose_bytes: msg.len(),
        rows: vec![f, p],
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
            "  {:<7} {:>9.3} {:>9.3} {:>12.0} {:>10.1} {:>10.1} {:>10}   ({} of {} frames)\n",
            r.design,
            r.p50_ms,
            r.p99_ms,
            r.nats_bytes_per_frame,
            r.a_us_per_frame,
            r.b_us_per_frame,
            r.mismatches,
            r.received,
            r.posted
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pose through the codec deforms to the same bytes as the original.
    #[test]
    fn a_pose_message_round_trips_bit_for_bit() {
        let rig = import(crate::fixtures::CESIUM_MAN, &ImportLimits::default()).unwrap();
        let mut a = Deformer::new(rig.clone());
        let mut b = Deformer::new(rig);
        a.sample(0.37);
        let mut msg = Vec::new();
        encode_pose(7, &a.pose, &mut msg);
        assert_eq!(decode_pose(&msg, &mut b.pose), Some(7));
        assert_eq!(a.pose, b.pose);
        assert_eq!(a.frame(7).unwrap(), b.frame(7).unwrap());
        // Truncated, extended, or non-finite: refused.
        assert_eq!(decode_pose(&msg[..msg.len() - 1], &mut b.pose), None);
        msg.push(0);
        assert_eq!(decode_pose(&msg, &mut b.pose), None);
        let mut p = a.pose.clone();
        p.joint_mut(crate::skin::JointIndex::from_raw(0)).rotation =
            Some(UnitQuat::from_unit(Quat::IDENTITY));
        encode_pose(7, &p, &mut msg);
        assert_eq!(decode_pose(&msg, &mut b.pose), Some(7));
        // The first joint's rotation's x.
        msg[5..9].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(decode_pose(&msg, &mut b.pose), None);
    }
}
