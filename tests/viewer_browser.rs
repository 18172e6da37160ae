//! The web viewer in a real browser: Debian's `chromium` driven by
//! playwright-core (`viewer/test/browser.mjs`) against two `skinwire serve`
//! processes, one with `--token`. The script uploads the paper's arm and
//! CesiumMan through the page, twists the elbow in each encoding, compares
//! LBS and bones blending pixels in the split view, plays a clip, watches a
//! channel another client posts to, and repeats on the token server.
//!
//! `SKINWIRE_SCREENSHOTS=docs/screenshots cargo test --release --test
//! viewer_browser` also keeps its screenshots there (the README shows one).

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::process::{serve_command, start};

const TOKEN: &str = "viewer-test-token";

/// Debian's chromium, installed with apt when missing and allowed (as
/// `.ci/run` does), else a failure that says what to install.
fn chromium() -> PathBuf {
    let path = PathBuf::from(std::env::var("CHROMIUM").unwrap_or("/usr/bin/chromium".into()));
    if !path.exists() {
        eprintln!(
            "viewer_browser: {} missing; installing Debian's chromium",
            path.display()
        );
        let ok = Command::new("sh")
            .args([
                "-c",
                "apt-get update -qq && apt-get install -y -qq chromium > /dev/null",
            ])
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok && path.exists(),
            "the viewer's browser test needs Debian's chromium at {} (apt-get install chromium)",
            path.display()
        );
    }
    path
}

#[test]
fn viewer_in_a_real_browser() {
    common::ensure_peer_tools();
    let chromium = chromium();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let arm = skinwire::procedural::paper_arm(skinwire::procedural::paper_arm_spec()).unwrap();
    let arm_path = dir.path().join("arm.glb");
    std::fs::write(&arm_path, skinwire::rig::export::rig_glb(&arm)).unwrap();
    // RiggedSimple with its joint node_3 named like markup.
    let mut hostile: serde_json::Value = serde_json::from_slice(
        &std::fs::read(root.join("tests/fixtures/RiggedSimple.gltf")).unwrap(),
    )
    .unwrap();
    hostile["nodes"][3]["name"] = "<img src=x onerror=alert(1)>".into();
    let hostile_path = dir.path().join("hostile.gltf");
    std::fs::write(&hostile_path, serde_json::to_vec(&hostile).unwrap()).unwrap();
    let shots = match std::env::var_os("SKINWIRE_SCREENSHOTS") {
        Some(d) => root.join(d),
        None => dir.path().join("shots"),
    };
    std::fs::create_dir_all(&shots).unwrap();

    let open = start(serve_command(&dir.path().join("data-open")));
    let mut cmd = serve_command(&dir.path().join("data-token"));
    cmd.args(["--token", TOKEN]);
    let guarded = start(cmd);

    let out = Command::new("node")
        .arg("--experimental-websocket")
        .arg(root.join("viewer/test/browser.mjs"))
        .env("PEER", root.join("tools/peer"))
        .env("SKINWIRE_URL", format!("http://{}", open.addr))
        .env("SKINWIRE_TOKEN_URL", format!("http://{}", guarded.addr))
        .env("VIEWER_TOKEN", TOKEN)
        .env("ARM_GLB", &arm_path)
        .env("CESIUM", root.join("tests/fixtures/CesiumMan.gltf"))
        .env("HOSTILE", &hostile_path)
        .env("MORPH", root.join("tests/fixtures/MorphArm.gltf"))
        .env("SHOTS", &shots)
        .env("CHROMIUM", &chromium)
        .env("SKINWIRE_BIN", env!("CARGO_BIN_EXE_skinwire"))
        .output()
        .expect("node must be installed");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "the browser test failed:\n{text}");
    for shot in ["split-lbs-vs-bones-blending.png", "cesium-clip.png"] {
        let bytes = std::fs::read(shots.join(shot)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{shot} is not a PNG");
    }
}
