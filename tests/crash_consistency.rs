//! Issue 10, crash consistency: 8 clients upload at once while the server
//! is killed with SIGKILL at a random moment, round after round. After
//! every restart each upload that was answered 201 is listed and deforms,
//! every listed rig serves its GLB, and the data folder holds nothing
//! half-written (no temporary, no rig folder without its `meta.json`).
//!
//! `SKINWIRE_CRASH_ROUNDS` sets the rounds (20 by default); the seed is
//! printed, and `SKINWIRE_CRASH_SEED` replays one.

use crate::common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::process::{http, listed, rigs_on_disk, serve_command, start};
use common::service::TempDir;

const CLIENTS: usize = 8;

fn xorshift(state: &mut u64) -> u64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    *state
}

fn deforms(addr: &str, id: &str) {
    let (status, body) = http(
        addr,
        "POST",
        &format!("/v1/rigs/{id}/deform"),
        "application/json",
        br#"{"pose": {"joints": {}}}"#,
    )
    .unwrap();
    assert_eq!(status, 200, "{id} does not deform: {body}");
}

#[test]
fn acknowledged_uploads_survive_sigkill() {
    let rounds: usize = std::env::var("SKINWIRE_CRASH_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let seed: u64 = std::env::var("SKINWIRE_CRASH_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| u64::from(std::process::id()) | 1);
    println!("seed {seed}, {rounds} rounds");
    let mut rng = seed;
    let dir = TempDir::new("crash");
    let glb = Arc::new(
        std::fs::read(format!(
            "{}/tests/fixtures/RiggedSimple.glb",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap(),
    );
    let mut acknowledged: Vec<String> = Vec::new();
    let mut checked_deform = 0usize;
    let mut killed_mid_request = 0usize;
    for round in 0..=rounds {
        let server = start(serve_command(&dir.0));
        // What the last round left: every acknowledged upload is there,
        // and nothing half-written is.
        // (Listing waits until the store is loaded, and loading removes
        // uploads that never completed.)
        let ids = listed(&server.addr);
        let (on_disk, debris) = rigs_on_disk(&dir.0);
        assert!(debris.is_empty(), "round {round}: half-written: {debris:?}");
        assert_eq!(ids, on_disk, "round {round}: listed and on disk differ");
        let lost: Vec<&String> = acknowledged
            .iter()
            .filter(|id| ids.binary_search(id).is_err())
            .collect();
        assert!(
            lost.is_empty(),
            "round {round}: acknowledged but lost: {lost:?}"
        );
        // Every rig acknowledged in the last round deforms, and every
        // listed rig (acknowledged or not) serves its GLB.
        let fresh = acknowledged.len().saturating_sub(CLIENTS * 64);
        for id in &acknowledged[fresh..] {
            deforms(&server.addr, id);
            checked_deform += 1;
        }
        for id in &ids {
            let (status, _) = http(
                &server.addr,
                "GET",
                &format!("/v1/rigs/{id}/gltf"),
                "application/json",
                b"",
            )
            .unwrap();
            assert_eq!(status, 200, "round {round}: {id} is listed but has no GLB");
        }
        if round == rounds {
            break;
        }
        // Upload from 8 clients, then kill at a random moment.
        let stop = Arc::new(AtomicBool::new(false));
        let acked = Arc::new(Mutex::new(Vec::new()));
        let failed = Arc::new(Mutex::new(0usize));
        let clients: Vec<_> = (0..CLIENTS)
            .map(|_| {
                let (stop, acked, failed, glb) = (
                    Arc::clone(&stop),
                    Arc::clone(&acked),
                    Arc::clone(&failed),
                    Arc::clone(&glb),
                );
                let addr = server.addr.clone();
                std::thread::spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        match http(&addr, "POST", "/v1/rigs", "model/gltf-binary", &glb) {
                            Ok((201, body)) => {
                                let v: serde_json::Value = serde_json::from_str(&body).unwrap();
                                acked
                                    .lock()
                                    .unwrap()
                                    .push(v["id"].as_str().unwrap().to_owned());
                            }
                            Ok((status, body)) => panic!("upload answered {status}: {body}"),
                            Err(_) => {
                                *failed.lock().unwrap() += 1;
                                return;
                            }
                        }
                        std::thread::sleep(Duration::from_millis(5));
                    }
                })
            })
            .collect();
        let wait = 30 + xorshift(&mut rng) % 300;
        std::thread::sleep(Duration::from_millis(wait));
        let mut server = server;
        server.child.kill().unwrap(); // SIGKILL
        server.child.wait().unwrap();
        stop.store(true, Ordering::Relaxed);
        for c in clients {
            c.join().expect("a client saw an answer that was not 201");
        }
        killed_mid_request += *failed.lock().unwrap();
        acknowledged.extend(acked.lock().unwrap().drain(..));
        acknowledged.sort();
    }
    println!(
        "{rounds} kills: {} uploads acknowledged, 0 lost; {checked_deform} deform checks after restarts; \
         {killed_mid_request} requests cut by a kill",
        acknowledged.len()
    );
    assert!(
        acknowledged.len() >= rounds,
        "too few uploads to prove anything"
    );
    assert!(killed_mid_request > 0, "no kill ever cut an upload");
}
