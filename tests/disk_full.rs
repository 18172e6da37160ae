//! Issue 10, finding 9: a full disk and a read-only one, for real. The
//! server runs in a mount namespace of its own (`unshare`) on a 2 MiB
//! tmpfs. Uploads go on until the disk is full: that one is 507, every
//! earlier 201 is listed and complete, and nothing half-written is left
//! (no temporary, no folder without its `meta.json`). Deleting a rig makes
//! room again. With the rigs folder read-only, uploads get 503
//! `store-read-only`.
//! The folder is inspected through `/proc/<pid>/root`, which resolves in
//! the server's namespace.
//!
//! Needs `unshare` and a mount namespace: root, or unprivileged user
//! namespaces. CI runs as root; the test fails (it does not skip) where
//! neither is available.

use crate::common;

use std::path::PathBuf;
use std::process::Command;

use common::process::{Process, http, listed, rigs_on_disk, start};

struct Server {
    process: Process,
    /// The data folder as this process sees it, through the server's root.
    data: PathBuf,
    mount: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.process.child.kill();
        let _ = self.process.child.wait();
        let _ = std::fs::remove_dir_all(&self.mount);
    }
}

fn start_on_tmpfs(size: &str) -> Server {
    let mount = std::env::temp_dir()
        .join(format!("skinwire-full-{}", uuid::Uuid::new_v4().simple()))
        .display()
        .to_string();
    std::fs::create_dir_all(&mount).unwrap();
    let is_root = std::fs::read_to_string("/proc/self/status")
        .unwrap()
        .lines()
        .any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0"));
    let mut cmd = Command::new("unshare");
    if !is_root {
        cmd.args(["--user", "--map-root-user"]);
    }
    cmd.args(["--mount", "--propagation", "private", "sh", "-c"]);
    cmd.arg(format!(
        "mount -t tmpfs -o size={size} skinwire-test \"$0\" && exec \"$1\" serve --addr 127.0.0.1:0 --log-format text --data \"$0\""
    ));
    cmd.arg(&mount).arg(env!("CARGO_BIN_EXE_skinwire"));
    let process = start(cmd);
    let data = PathBuf::from(format!("/proc/{}/root{mount}", process.child.id()));
    Server {
        process,
        data,
        mount,
    }
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

#[test]
fn a_full_disk_answers_507_and_leaves_nothing_behind() {
    let server = start_on_tmpfs("2m");
    let glb = fixture("RiggedFigure.gltf");
    let mut stored = Vec::new();
    let mut full = None;
    for _ in 0..64 {
        let (status, body) = http(
            &server.process.addr,
            "POST",
            "/v1/rigs",
            "model/gltf+json",
            &glb,
        )
        .unwrap();
        match status {
            201 => {
                let v: serde_json::Value = serde_json::from_str(&body).unwrap();
                stored.push(v["id"].as_str().unwrap().to_owned());
            }
            _ => {
                full = Some((status, body));
                break;
            }
        }
    }
    let (status, body) = full.expect("64 uploads fit in 2 MiB: the tmpfs did not bound the disk");
    println!("{} uploads stored, then {status}: {body}", stored.len());
    assert_eq!(status, 507, "{body}");
    let problem: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        problem["type"], "/problems/insufficient-storage",
        "{problem}"
    );
    assert!(
        problem["request_id"]
            .as_str()
            .is_some_and(|id| !id.is_empty()),
        "{problem}"
    );
    assert!(!stored.is_empty());
    stored.sort();
    let (ids, debris) = rigs_on_disk(&server.data);
    assert!(debris.is_empty(), "half-written: {debris:?}");
    assert_eq!(ids, stored, "on disk: exactly the acknowledged uploads");
    assert_eq!(listed(&server.process.addr), stored);
    // Every stored rig still deforms.
    for id in &stored {
        let (status, body) = http(
            &server.process.addr,
            "POST",
            &format!("/v1/rigs/{id}/deform"),
            "application/json",
            br#"{"pose": {"joints": {}}}"#,
        )
        .unwrap();
        assert_eq!(status, 200, "{id}: {body}");
    }
    // Room again after a delete.
    let (status, _) = http(
        &server.process.addr,
        "DELETE",
        &format!("/v1/rigs/{}", stored[0]),
        "application/json",
        b"",
    )
    .unwrap();
    assert_eq!(status, 204);
    let (status, body) = http(
        &server.process.addr,
        "POST",
        "/v1/rigs",
        "model/gltf+json",
        &glb,
    )
    .unwrap();
    assert_eq!(status, 201, "{body}");

    // Read-only: a specific answer, nothing changes. The rigs folder is
    // bound over itself read-only (the whole tmpfs cannot be remounted
    // read-only while the server holds its lock file open for writing).
    let remount = Command::new("nsenter")
        .args([
            "-t",
            &server.process.child.id().to_string(),
            "-m",
            "sh",
            "-c",
        ])
        .arg("mount --bind \"$0/rigs\" \"$0/rigs\" && mount -o remount,bind,ro \"$0/rigs\"")
        .arg(&server.mount)
        .status()
        .unwrap();
    assert!(remount.success(), "remount read-only failed");
    let before = rigs_on_disk(&server.data).0;
    let (status, body) = http(
        &server.process.addr,
        "POST",
        "/v1/rigs",
        "model/gltf+json",
        &glb,
    )
    .unwrap();
    println!("read-only: {status}: {body}");
    assert_eq!(status, 503, "{body}");
    let problem: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(problem["type"], "/problems/store-read-only", "{problem}");
    assert_eq!(rigs_on_disk(&server.data).0, before);
}
