//! `skinwire loadtest --link` against a real server process: one row per
//! encoding, in order; each row's frame size is its layout's (f32
//! `16 + 12·N`, q16 `40 + 6·N`, mq16 below q16), every mq16 frame the
//! viewer got decoded, and the viewer got frames in every encoding.

use crate::common;

use std::process::Command;

use common::process::{serve_command, start};
use common::service::TempDir;

#[test]
fn the_link_run_reports_each_encodings_frames_as_its_layout_says() {
    let dir = TempDir::new("loadtest-link");
    let server = start(serve_command(&dir.0));
    let out = Command::new(env!("CARGO_BIN_EXE_skinwire"))
        .args(["loadtest", "--link", "--url"])
        .arg(format!("http://{}", server.addr))
        .args(["--duration", "2s", "--synthetic-vertices", "5000", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let encodings: Vec<&str> = rows
        .iter()
        .map(|r| r["encoding"].as_str().unwrap())
        .collect();
    assert_eq!(encodings, ["f32", "q16", "mq16"]);
    let n = rows[0]["vertices"].as_f64().unwrap();
    assert!(n > 4000.0, "the humanoid has {n} vertices");
    let size = |i: usize| rows[i]["bytes_per_frame"].as_f64().unwrap();
    assert_eq!(size(0), 16.0 + 12.0 * n, "f32 frames");
    assert_eq!(size(1), 40.0 + 6.0 * n, "q16 frames");
    assert!(size(2) < size(1), "mq16 frames are smaller than q16's");
    for r in &rows {
        assert!(r["frames_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert_eq!(r["decode_errors"], 0, "{r}");
        assert_eq!(r["poster_errors"], 0, "{r}");
        let p50 = r["latency_p50_ms"].as_f64().unwrap();
        let p99 = r["latency_p99_ms"].as_f64().unwrap();
        assert!(0.0 < p50 && p50 <= p99, "{r}");
    }
}
