//! The cost-fuzz test (issue 24): small requests (at most 4 KB each) on
//! every route in `ROUTES`, against a real server, each measured alone:
//! the server's CPU time (/proc/PID/stat) and its peak resident memory
//! (VmHWM, reset through /proc/PID/clear_refs before each request).
//!
//! The bounds are the cost model's (ARCHITECTURE.md, "Cost model"): no
//! request, however built, may cost more than the deadline (2 s here) plus
//! the 100 ms a cancelled job takes to stop, and a refusal (a 4xx other
//! than 408) is decided at the edge, before any work: at most 150 ms.
//! Peak memory above the resting level stays under 320 MiB: the largest
//! job the flags allow is a 300,000-triangle subdivision. The generators
//! start from issue 24's findings (one-point meshes, fans on one edge,
//! view-less sparse accessors shared by many nodes, long names, deep
//! subdivisions, big batches) and mutate their sizes with a fixed seed,
//! so a run is the same run every time.

use crate::common;

use std::time::{Duration, Instant};

use common::hostile::*;
use common::process::{Process, serve_command, start};
use serde_json::{Value, json};
use skinwire::service::ROUTES;

/// Largest request the generators make.
const MAX_REQUEST: usize = 4096;
/// The server's deadline in this test.
const DEADLINE: Duration = Duration::from_secs(2);
/// The deadline, the 100 ms a cancelled job may take to stop, and the
/// 10 ms tick of /proc's CPU clock on both readings.
const MOST_CPU: Duration = Duration::from_millis(DEADLINE.as_millis() as u64 + 100 + 50);
/// Most CPU a refusal may cost.
const MOST_REFUSAL_CPU: Duration = Duration::from_millis(150);
/// Most peak memory a request may add.
const MOST_PEAK: u64 = 320 << 20;
/// Requests per route.
const ROUNDS: usize = 14;

/// SplitMix64: a fixed seed, the same requests on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// In `lo..=hi`.
    fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo + 1)
    }
    /// 2^k for k in `0..=bits`, minus a little: sizes across magnitudes.
    fn size(&mut self, bits: u32) -> u64 {
        let k = self.range(0, u64::from(bits));
        (1u64 << k).saturating_sub(self.range(0, 1))
    }
    fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.next() as usize % xs.len()]
    }
    fn quat(&mut self) -> Value {
        let a = (self.range(0, 6283) as f64) / 1000.0;
        let axis = self.pick(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let (s, c) = (a / 2.0).sin_cos();
        json!([axis[0] * s, axis[1] * s, axis[2] * s, c])
    }
}

/// One generated request.
struct Probe {
    method: &'static str,
    path: String,
    content_type: Option<&'static str>,
    body: Vec<u8>,
    what: String,
}

/// The rigs the probes aim at, uploaded before any is measured.
struct Targets {
    /// RiggedSimple (a chain of joints, 216 triangles).
    simple: String,
    /// CesiumMan (a walking figure, 19 joints).
    figure: String,
    /// Finding 1's rig: 2,000 triangles on one point.
    one_point: String,
    /// A rig made here and deleted by the DELETE probes.
    doomed: Vec<String>,
}

/// Finding 1 and 3's family: view-less sparse positions, `count` of them,
/// instanced by `nodes` nodes, optionally as a fan on one edge.
fn sparse_rig(rng: &mut Rng) -> (Vec<u8>, String) {
    let count = rng.size(23).max(3) as usize;
    let nodes = rng.range(1, 40) as usize;
    let fan = rng.range(0, 2) == 0;
    let indices: Option<Vec<u8>> =
        fan.then(|| (0..rng.range(1, 600)).flat_map(|_| [0u8, 1, 2]).collect());
    let sparse = [(1, [1.0, 0.0, 0.0]), (2, [0.0, 1.0, 0.0])];
    let doc = skinned(
        count,
        if rng.range(0, 1) == 0 { &sparse } else { &[] },
        indices.as_deref(),
        nodes,
    );
    (
        doc,
        format!(
            "sparse rig: {count} vertices, {nodes} nodes{}",
            if fan { ", a fan" } else { "" }
        ),
    )
}

fn upload_probe(rng: &mut Rng) -> Probe {
    let (body, what) = match rng.range(0, 3) {
        0 | 1 => sparse_rig(rng),
        2 => {
            let joints = rng.range(2, 40) as usize;
            let len = rng.range(7, 90) as usize;
            (
                long_names(joints, len),
                format!("{joints} joints named with {len} bytes"),
            )
        }
        _ => {
            // A real file cut short, or with a byte changed.
            let doc: Value = serde_json::from_slice(&fixture("SimpleSkin.gltf")).unwrap();
            let mut b = serde_json::to_vec(&doc).unwrap();
            let at = rng.range(0, b.len() as u64 - 1) as usize;
            if rng.range(0, 1) == 0 {
                b.truncate(at);
            } else {
                b[at] = rng.range(32, 126) as u8;
            }
            (
                b,
                format!("SimpleSkin.gltf (compact) cut or changed at byte {at}"),
            )
        }
    };
    Probe {
        method: "POST",
        path: "/v1/rigs".into(),
        content_type: Some("model/gltf+json"),
        body,
        what,
    }
}

fn rig_of<'a>(rng: &mut Rng, t: &'a Targets) -> (&'a str, &'static [&'static str]) {
    const SIMPLE: &[&str] = &["node_0", "node_2", "node_3", "node_4"];
    const FIGURE: &[&str] = &["node_2", "node_12", "node_16", "node_8"];
    const ONE: &[&str] = &["root", "tip"];
    match rng.range(0, 2) {
        0 => (&t.simple, SIMPLE),
        1 => (&t.figure, FIGURE),
        _ => (&t.one_point, ONE),
    }
}

fn pose(rng: &mut Rng, joints: &[&str]) -> Value {
    let mut m = serde_json::Map::new();
    for _ in 0..rng.range(0, 3) {
        let key = if rng.range(0, 1) == 0 {
            "rotation"
        } else {
            "delta_rotation"
        };
        m.insert((rng.pick(joints)).to_owned(), json!({ key: rng.quat() }));
    }
    json!({ "joints": m })
}

fn method(rng: &mut Rng) -> &'static str {
    rng.pick(&["lbs", "bones_blending", "dqs", "rigid", "cor"])
}

fn json_probe(method: &'static str, path: String, body: Value, what: String) -> Probe {
    Probe {
        method,
        path,
        content_type: Some("application/json"),
        body: serde_json::to_vec(&body).unwrap(),
        what,
    }
}

/// A probe for `route` and `verb`; `None` for a route with no generator,
/// which fails the test (a new route must enter the cost model).
fn probe(rng: &mut Rng, t: &mut Targets, route: &str, verb: &str) -> Option<Probe> {
    let (rig, joints) = rig_of(rng, t);
    let rig = rig.to_owned();
    let get = |path: String| Probe {
        method: "GET",
        path,
        content_type: None,
        body: Vec::new(),
        what: String::new(),
    };
    Some(match (route, verb) {
        ("/v1/rigs", "POST") => upload_probe(rng),
        ("/v1/rigs", "GET") => get(format!("/v1/rigs?limit={}", rng.range(1, 1000))),
        ("/v1/rigs/{id}", "GET") => get(format!("/v1/rigs/{rig}")),
        ("/v1/rigs/{id}", "DELETE") => Probe {
            method: "DELETE",
            path: format!("/v1/rigs/{}", t.doomed.pop().unwrap_or(rig)),
            content_type: None,
            body: Vec::new(),
            what: String::new(),
        },
        ("/v1/rigs/{id}/gltf", "GET") => get(format!("/v1/rigs/{rig}/gltf")),
        ("/v1/rigs/{id}/bones-blending", "GET") => get(format!("/v1/rigs/{rig}/bones-blending")),
        ("/v1/rigs/{id}/bones-blending", "PUT") => {
            let binding = rng.pick(&["weights", "geometric"]);
            let list: Vec<Value> = (0..rng.range(0, joints.len() as u64))
                .map(|k| json!({"joint": joints[k as usize]}))
                .collect();
            json_probe(
                "PUT",
                format!("/v1/rigs/{rig}/bones-blending"),
                json!({"binding": binding, "joints": list}),
                format!("{binding} binding of {} joints", list.len()),
            )
        }
        ("/v1/rigs/{id}/deform", "POST") => {
            let mut body = json!({"method": method(rng), "normals": rng.range(0, 1) == 1, "pose": pose(rng, joints)});
            // Half the probes pose from clip layers (up to the limit of
            // 16, masked and additive ones among them) under the pose.
            let n = if rng.range(0, 1) == 1 {
                rng.range(1, 16)
            } else {
                0
            };
            if n > 0 {
                let layers: Vec<Value> = (0..n)
                    .map(|_| {
                        let mask: Vec<&str> = (0..rng.range(0, 3))
                            .map(|_| joints[rng.range(0, joints.len() as u64 - 1) as usize])
                            .collect();
                        json!({"clip": 0, "time": rng.range(0, 4000) as f64 / 1000.0,
                               "weight": rng.range(0, 100) as f64 / 100.0,
                               "additive": rng.range(0, 3) == 0, "mask": mask})
                    })
                    .collect();
                body["layers"] = json!(layers);
            }
            json_probe(
                "POST",
                format!("/v1/rigs/{rig}/deform"),
                body,
                format!("{n} layers"),
            )
        }
        ("/v1/rigs/{id}/deform/batch", "POST") => {
            // As many poses as fit in 4 KB: `{"joints":{}}` is 13 bytes.
            let n = rng.range(1, 290) as usize;
            json_probe(
                "POST",
                format!("/v1/rigs/{rig}/deform/batch"),
                json!({"method": method(rng), "normals": true, "poses": vec![json!({"joints": {}}); n]}),
                format!("{n} poses"),
            )
        }
        ("/v1/rigs/{id}/subdivide", "POST") => {
            let pick: Vec<&str> = (0..rng.range(1, 3)).map(|_| rng.pick(joints)).collect();
            let mut pick = pick;
            pick.dedup();
            let body = if rng.range(0, 1) == 0 {
                json!({"joints": pick, "scheme": rng.pick(&["1:3", "1:4"]), "levels": rng.range(1, 4)})
            } else {
                json!({"joints": pick, "adaptive": {"max_curvature_deg": rng.range(1, 60),
                    "pose": pose(rng, joints), "method": method(rng)}})
            };
            let what = body.to_string();
            json_probe("POST", format!("/v1/rigs/{rig}/subdivide"), body, what)
        }
        ("/v1/rigs/{id}/analyze", "POST") => {
            let body = json!({"joints": [rng.pick(joints)], "pose": pose(rng, joints)});
            let what = body.to_string();
            json_probe("POST", format!("/v1/rigs/{rig}/analyze"), body, what)
        }
        ("/v1/rigs/{id}/raycast", "POST") => {
            // As many rays as fit in 4 KB (about 60 bytes each), half of
            // them asking for every hit: each may meet every triangle.
            let n = rng.range(0, 60) as usize;
            let rays: Vec<Value> = (0..n)
                .map(|_| {
                    let mut c = || (rng.range(0, 2000) as f64 - 1000.0) / 100.0;
                    json!({"origin": [c(), c(), c()], "direction": [c(), c(), c()]})
                })
                .collect();
            let mut body = json!({"method": method(rng), "pose": pose(rng, joints), "rays": rays});
            if rng.range(0, 1) == 1 {
                body["hits"] = json!("all");
                body["max_hits"] = json!(rng.range(1, 256));
            }
            json_probe(
                "POST",
                format!("/v1/rigs/{rig}/raycast"),
                body,
                format!("{n} rays"),
            )
        }
        ("/v1/rigs/{id}/nearest", "POST") => {
            let n = rng.range(0, 120) as usize;
            let points: Vec<Value> = (0..n)
                .map(|_| {
                    json!([
                        rng.range(0, 40) as f64 - 20.0,
                        rng.range(0, 40) as f64 - 20.0,
                        rng.range(0, 40) as f64 - 20.0
                    ])
                })
                .collect();
            let body = json!({"method": method(rng), "pose": pose(rng, joints), "points": points});
            json_probe(
                "POST",
                format!("/v1/rigs/{rig}/nearest"),
                body,
                format!("{n} points"),
            )
        }
        ("/v1/rigs/{id}/bounds", "POST") => {
            let body = json!({"method": method(rng), "pose": pose(rng, joints)});
            json_probe(
                "POST",
                format!("/v1/rigs/{rig}/bounds"),
                body,
                String::new(),
            )
        }
        // The WebSocket routes are measured with their messages below; over
        // plain HTTP they answer 426 at once.
        ("/v1/rigs/{id}/stream", "GET") => get(format!("/v1/rigs/{rig}/stream")),
        ("/v1/rigs/{id}/watch", "GET") => get(format!("/v1/rigs/{rig}/watch?channel=c")),
        ("/openapi.yaml", "GET") => get("/openapi.yaml".into()),
        ("/healthz", "GET") => get("/healthz".into()),
        ("/readyz", "GET") => get("/readyz".into()),
        ("/metrics", "GET") => get("/metrics".into()),
        ("/", "GET") => get("/".into()),
        ("/viewer", "GET") => get("/viewer".into()),
        ("/viewer/{file}", "GET") => get(format!(
            "/viewer/{}",
            rng.pick(&["app.js", "style.css", "../Cargo.toml", "mq16.js", "nope"])
        )),
        _ => return None,
    })
}

/// One measured request.
struct Measured {
    status: u16,
    cpu: Duration,
    peak: u64,
}

fn measure(p: &Process, probe: &Probe) -> Measured {
    let (rest, _) = rss(p);
    reset_peak(p);
    let before = cpu(p);
    let headers: Vec<(&str, &str)> = probe
        .content_type
        .iter()
        .map(|ct| ("Content-Type", *ct))
        .collect();
    let a = request(&p.addr, probe.method, &probe.path, &headers, &probe.body);
    // The job's thread may still be finishing its last piece after the
    // answer (a cancelled job): wait for it before reading the clock.
    std::thread::sleep(Duration::from_millis(150));
    let spent = cpu(p) - before;
    let (_, peak) = rss(p);
    Measured {
        status: a.status,
        cpu: spent,
        peak: peak.saturating_sub(rest),
    }
}

fn setup(p: &Process) -> Targets {
    let simple = upload_fixture(&p.addr, "RiggedSimple.glb");
    let figure = upload_fixture(&p.addr, "CesiumMan.gltf");
    let a = upload(&p.addr, &skinned(6000, &[], None, 1), &[]);
    assert_eq!(a.status, 201, "{}", a.text());
    let one_point = a.json()["id"].as_str().unwrap().to_owned();
    let doomed = (0..ROUNDS)
        .map(|_| upload_fixture(&p.addr, "RiggedSimple.glb"))
        .collect();
    Targets {
        simple,
        figure,
        one_point,
        doomed,
    }
}

#[test]
fn every_route_costs_at_most_its_bound() {
    let dir = tempfile::tempdir().unwrap();
    let mut cmd = serve_command(&dir.path().join("data"));
    cmd.args([
        "--request-timeout",
        &format!("{}ms", DEADLINE.as_millis()),
        "--max-subdivide-triangles",
        "300000",
    ]);
    let p = start(cmd);
    let mut targets = setup(&p);
    let mut rng = Rng(24);
    let mut failures = Vec::new();
    let mut report = Vec::new();
    for (route, verbs) in ROUTES {
        for verb in *verbs {
            let (mut most_cpu, mut most_peak) = (Duration::ZERO, 0u64);
            let mut statuses = std::collections::BTreeMap::<u16, usize>::new();
            for _ in 0..ROUNDS {
                let probe = probe(&mut rng, &mut targets, route, verb).unwrap_or_else(|| {
                    panic!("no generator for {verb} {route}: add it to the cost model and here")
                });
                assert!(
                    probe.body.len() <= MAX_REQUEST,
                    "{verb} {route}: {} bytes",
                    probe.body.len()
                );
                let m = measure(&p, &probe);
                *statuses.entry(m.status).or_default() += 1;
                most_cpu = most_cpu.max(m.cpu);
                most_peak = most_peak.max(m.peak);
                let refusal = (400..500).contains(&m.status) && m.status != 408;
                let bound = if refusal { MOST_REFUSAL_CPU } else { MOST_CPU };
                if m.cpu > bound || m.peak > MOST_PEAK || m.status >= 500 || m.status == 0 {
                    failures.push(format!(
                        "{verb} {} ({}, {} bytes): {} after {:?} of CPU (bound {bound:?}), peak +{} MiB",
                        probe.path, probe.what, probe.body.len(), m.status, m.cpu, m.peak >> 20
                    ));
                }
            }
            report.push(format!(
                "{verb:6} {route:32} most CPU {most_cpu:>8.2?}  most peak +{:>4} MiB  {statuses:?}",
                most_peak >> 20
            ));
        }
    }
    let (ws_report, ws_failures) = stream_messages(&p, &targets);
    report.extend(ws_report);
    failures.extend(ws_failures);
    println!("{}", report.join("\n"));
    assert!(
        failures.is_empty(),
        "over their bounds:\n{}",
        failures.join("\n")
    );
    // The server is still whole: every probe target answers.
    let a = request(
        &p.addr,
        "GET",
        &format!("/v1/rigs/{}", targets.figure),
        &[],
        b"",
    );
    assert_eq!(a.status, 200);
}

/// Stream messages, each at most 4 KB, measured per session of 12
/// messages held open for a second: keyframes, fast configure, playback
/// at extreme speeds, direct poses, raycasts and junk, every other session
/// with joint boxes per frame; and a viewer of a channel.
fn stream_messages(p: &Process, t: &Targets) -> (Vec<String>, Vec<String>) {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut rng = Rng(2024);
    let (mut report, mut failures) = (Vec::new(), Vec::new());
    for round in 0..6 {
        let (rig, joints) = rig_of(&mut rng, t);
        let messages: Vec<String> = (0..12)
            .map(|seq| {
                let m = match rng.range(0, 6) {
                    0 => json!({"seq": seq, "method": method(&mut rng), "normals": true, "pose": pose(&mut rng, joints)}),
                    1 => json!({"keyframe": {"time": rng.range(0, 10_000) as f64 / 100.0, "pose": pose(&mut rng, joints)}}),
                    2 => json!({"configure": {"fps": rng.range(1, 240), "delay_ms": rng.range(0, 500), "normals": true}}),
                    3 => json!({"play": {"clip": {"index": 0}, "speed": rng.pick(&[1e-9, 1.0, 1e9, -5.0]), "fps": 240}}),
                    4 => json!({"stop": {}}),
                    // As many rays as 4 KB holds, all hits, at the latest frame.
                    5 => json!({"raycast": {"hits": "all", "max_hits": 256, "rays": (0..36).map(|_| {
                        let c = |rng: &mut Rng| rng.range(0, 2000) as f64 / 1000.0 - 1.0;
                        json!({"origin": [c(&mut rng), c(&mut rng), 3.0], "direction": [c(&mut rng), c(&mut rng), -1.0]})
                    }).collect::<Vec<_>>()}}),
                    _ => json!({"seq": "x", "pose": "[[[["}),
                };
                m.to_string()
            })
            .collect();
        let boxes = if round % 2 == 1 {
            "?joint_bounds=true"
        } else {
            ""
        };
        let url = format!("ws://{}/v1/rigs/{rig}/stream{boxes}", p.addr);
        let (_, peak0) = rss(p);
        reset_peak(p);
        let before = cpu(p);
        let started = Instant::now();
        rt.block_on(async {
            let (mut ws, _) = tokio_tungstenite::connect_async(&url)
                .await
                .expect("upgrade");
            for m in &messages {
                assert!(m.len() <= MAX_REQUEST);
                ws.send(Message::text(m.clone())).await.unwrap();
            }
            // Read what comes for a second (frames at up to 240 fps).
            let until = tokio::time::Instant::now() + Duration::from_secs(1);
            while let Ok(Some(Ok(_))) = tokio::time::timeout_at(until, ws.next()).await {}
            let _ = ws.close(None).await;
        });
        std::thread::sleep(Duration::from_millis(100));
        let spent = cpu(p) - before;
        let (_, peak) = rss(p);
        let held = started.elapsed();
        // A session's bound: the deadline's worth of CPU per second held
        // (frames at 240 fps of the largest probe rig cost far less).
        let bound = MOST_CPU.mul_f64(held.as_secs_f64().max(1.0));
        let line = format!(
            "stream session {round}: {:?} of CPU over {held:.2?}, peak +{} MiB",
            spent,
            peak.saturating_sub(peak0.min(peak)) >> 20
        );
        if spent > bound || peak.saturating_sub(peak0) > MOST_PEAK {
            failures.push(format!("{line}: over the bound {bound:?} ({messages:?})"));
        }
        report.push(line);
    }
    // A viewer of a channel no poster opened: it waits, costing nothing.
    let before = cpu(p);
    rt.block_on(async {
        let url = format!("ws://{}/v1/rigs/{}/watch?channel=nobody", p.addr, t.simple);
        let (mut ws, _) = tokio_tungstenite::connect_async(&url)
            .await
            .expect("upgrade");
        let _ = tokio::time::timeout(Duration::from_millis(500), ws.next()).await;
        let _ = ws.close(None).await;
    });
    let spent = cpu(p) - before;
    report.push(format!("watch (no poster): {spent:?} of CPU over 0.5 s"));
    if spent > MOST_REFUSAL_CPU {
        failures.push(format!("a waiting viewer cost {spent:?}"));
    }
    (report, failures)
}

/// The budget is checked before the work, at its edge: with
/// `--max-job-cost` set to exactly one RiggedSimple frame without normals
/// (vertices × most influences, from the rig's summary), that frame is
/// served, the same frame with normals (twice the units) and a batch of
/// two are refused with 422 `cost-exceeded`, and the refusals are counted
/// by route.
#[test]
fn a_job_past_the_budget_is_refused_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    // A first server only to read the rig's sizes.
    let sizes = {
        let p = start(serve_command(&dir.path().join("probe")));
        let id = upload_fixture(&p.addr, "RiggedSimple.glb");
        let s = request(&p.addr, "GET", &format!("/v1/rigs/{id}"), &[], b"").json();
        (
            s["vertex_count"].as_u64().unwrap(),
            s["max_influences"].as_u64().unwrap(),
        )
    };
    let (v, k) = sizes;
    assert!(v > 0 && k > 0);
    let mut cmd = serve_command(&dir.path().join("data"));
    cmd.args(["--max-job-cost", &(v * k).to_string()]);
    let p = start(cmd);
    let id = upload_fixture(&p.addr, "RiggedSimple.glb");
    let deform = |body: Value, path: &str| {
        request(
            &p.addr,
            "POST",
            &format!("/v1/rigs/{id}/{path}"),
            &[JSON],
            body.to_string().as_bytes(),
        )
    };
    let a = deform(json!({"pose": {"joints": {}}}), "deform");
    assert_eq!(a.status, 200, "{}", a.text());
    let a = deform(json!({"normals": true, "pose": {"joints": {}}}), "deform");
    assert_eq!(a.status, 422, "{}", a.text());
    assert_eq!(a.slug(), "/problems/cost-exceeded");
    let detail = a.json()["detail"].as_str().unwrap().to_owned();
    assert!(
        detail.contains(&format!("{} units", 2 * v * k))
            && detail.contains(&format!("budget of {}", v * k)),
        "{detail}"
    );
    let a = deform(
        json!({"poses": [{"joints": {}}, {"joints": {}}]}),
        "deform/batch",
    );
    assert_eq!(a.status, 422, "{}", a.text());
    assert_eq!(a.slug(), "/problems/cost-exceeded");
    let m = request(&p.addr, "GET", "/metrics", &[], b"").text();
    for route in ["deform", "batch"] {
        let line = format!("skinwire_cost_refused_total{{route=\"{route}\"}} 1");
        assert!(m.contains(&line), "{line} in /metrics");
    }
}
