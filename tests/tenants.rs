//! Issue 24, finding 7: every token saw every rig (bob listed alice's rig,
//! downloaded its GLB and deleted it). Tokens now belong to tenants, and
//! another tenant's rig is 404 on every route of `ROUTES`, word for word
//! what a missing rig answers; quotas bound what one tenant holds.

use crate::common;

use common::service::{TempDir, spawn_server, state_in};
use common::tenants::{Answer, assert_apart, get, request, upload};
use skinwire::service::ServiceConfig;
use skinwire::service::tenant::{AccessToken, Quotas, Tenant};

const ALICE: &str = "alice-token_0123456789";
const BOB: &str = "bob-token_9876543210";
const SHARED: &str = "shared-token_000";

fn tokens() -> Vec<AccessToken> {
    vec![
        AccessToken {
            token: ALICE.into(),
            tenant: Tenant::parse("alice").unwrap(),
        },
        AccessToken {
            token: BOB.into(),
            tenant: Tenant::parse("bob").unwrap(),
        },
        SHARED.into(),
    ]
}

async fn server(quotas: Quotas, tag: &str) -> (TempDir, common::service::Server) {
    let dir = TempDir::new(tag);
    let config = ServiceConfig {
        tokens: tokens(),
        quotas,
        ..ServiceConfig::default()
    };
    let s = spawn_server(state_in(&dir, config).await).await;
    (dir, s)
}

fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> tokio::task::JoinHandle<T> {
    tokio::task::spawn_blocking(f)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_tenants_rig_is_not_found_on_every_route() {
    let (_dir, server) = server(Quotas::default(), "tenants-routes").await;
    let addr = server.addr.to_string();
    let ran = blocking(move || {
        let rig = upload(&addr, ALICE);
        let ran = assert_apart(&addr, &addr, ALICE, BOB, &rig);
        // The shared tenant is a tenant like the others.
        let rig = upload(&addr, ALICE);
        assert_apart(&addr, &addr, ALICE, SHARED, &rig);
        ran
    })
    .await
    .unwrap();
    println!("cross-tenant: {ran} route cases, each 404 for another tenant");
    assert_eq!(
        ran,
        skinwire::service::ROUTES
            .iter()
            .map(|(_, m)| m.len())
            .sum::<usize>()
    );
}

fn slug(a: &Answer) -> String {
    a.json()["type"].as_str().unwrap_or("").to_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stored_quotas_name_themselves_and_hold_under_concurrent_uploads() {
    let quotas = Quotas {
        rigs: 3,
        ..Quotas::default()
    };
    let (_dir, server) = server(quotas, "tenants-rigs").await;
    let addr = server.addr.to_string();
    blocking(move || {
        // Eight uploads at once against a quota of three: exactly three land.
        let glb = std::fs::read(format!(
            "{}/tests/fixtures/RiggedSimple.glb",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let answers: Vec<Answer> = std::thread::scope(|sc| {
            let handles: Vec<_> = (0..8)
                .map(|_| {
                    let (addr, glb) = (&addr, &glb);
                    sc.spawn(move || {
                        request(
                            addr,
                            "POST",
                            "/v1/rigs",
                            ALICE,
                            Some("model/gltf-binary"),
                            glb,
                            false,
                        )
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let created = answers.iter().filter(|a| a.status == 201).count();
        assert_eq!(created, 3, "three places, three uploads");
        for a in answers.iter().filter(|a| a.status != 201) {
            assert_eq!(a.status, 429, "{}", a.text());
            assert_eq!(slug(a), "/problems/quota-exceeded");
            assert_eq!(a.json()["quota"], "rigs");
            assert!(a.text().contains("--tenant-max-rigs"), "{}", a.text());
        }
        // Another tenant has its own three.
        upload(&addr, BOB);
        // Deleting one makes room again.
        let list = get(&addr, "/v1/rigs", ALICE).json();
        let first = list["rigs"][0]["id"].as_str().unwrap().to_owned();
        let d = request(
            &addr,
            "DELETE",
            &format!("/v1/rigs/{first}"),
            ALICE,
            None,
            b"",
            false,
        );
        assert_eq!(d.status, 204);
        upload(&addr, ALICE);
        // Subdividing makes a rig too, so it passes the same quota.
        let again = list["rigs"][1]["id"].as_str().unwrap().to_owned();
        let a = request(
            &addr,
            "POST",
            &format!("/v1/rigs/{again}/subdivide"),
            ALICE,
            Some("application/json"),
            br#"{"joints": ["node_2"]}"#,
            false,
        );
        assert_eq!(a.status, 429, "{}", a.text());
        assert_eq!(a.json()["quota"], "rigs");
    })
    .await
    .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stored_bytes_quota_counts_every_blob() {
    // RiggedSimple is stored as its upload (11.0 KB), its canonical GLB
    // (11.8 KB) and its metadata (about 3 KB). A quota of 40 KB holds one.
    let quotas = Quotas {
        stored_bytes: 40_000,
        ..Quotas::default()
    };
    let (_dir, server) = server(quotas, "tenants-bytes").await;
    let addr = server.addr.to_string();
    blocking(move || {
        let rig = upload(&addr, ALICE);
        let m = get(&addr, "/metrics", ALICE).text();
        let stored: u64 = m
            .lines()
            .find(|l| l.starts_with("skinwire_tenant_stored_bytes{tenant=\"alice\"}"))
            .and_then(|l| l.split_whitespace().last())
            .and_then(|v| v.parse().ok())
            .expect("alice's stored bytes are reported");
        let upload_len = std::fs::metadata(format!(
            "{}/tests/fixtures/RiggedSimple.glb",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap()
        .len();
        let glb_len = get(&addr, &format!("/v1/rigs/{rig}/gltf"), ALICE)
            .body
            .len() as u64;
        let summary = get(&addr, &format!("/v1/rigs/{rig}"), ALICE);
        let meta_len = summary.body.len() as u64;
        // centers.bin: a 52-byte header and 16 bytes a vertex.
        let centers_len = 52 + 16 * summary.json()["vertex_count"].as_u64().unwrap();
        // meta.json is the summary pretty-printed, with the configuration:
        // more than the summary, less than twice it.
        let blobs = upload_len + glb_len + centers_len;
        assert!(
            stored > blobs + meta_len && stored < blobs + 2 * meta_len + 1024,
            "stored {stored} bytes for blobs of {blobs} and a summary of {meta_len}"
        );
        let a = request(
            &addr,
            "POST",
            "/v1/rigs",
            ALICE,
            Some("model/gltf-binary"),
            &std::fs::read(format!(
                "{}/tests/fixtures/RiggedSimple.glb",
                env!("CARGO_MANIFEST_DIR")
            ))
            .unwrap(),
            false,
        );
        assert_eq!(a.status, 429, "{}", a.text());
        assert_eq!(a.json()["quota"], "stored-bytes");
        // Nothing of the refused upload stays behind.
        let list = get(&addr, "/v1/rigs", ALICE).json();
        assert_eq!(list["rigs"].as_array().unwrap().len(), 1);
        assert_eq!(list["rigs"][0]["id"], rig.as_str());
    })
    .await
    .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_quotas_bound_websockets_and_posted_channels() {
    use futures_util::StreamExt;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let quotas = Quotas {
        websockets: 3,
        channels: 1,
        ..Quotas::default()
    };
    let (_dir, server) = server(quotas, "tenants-live").await;
    let addr = server.addr.to_string();
    let rig = {
        let addr = addr.clone();
        blocking(move || upload(&addr, ALICE)).await.unwrap()
    };
    let bob_rig = {
        let addr = addr.clone();
        blocking(move || upload(&addr, BOB)).await.unwrap()
    };
    let open = |token: &'static str, path: String| {
        let url = format!("ws://{addr}{path}");
        async move {
            let mut req = url.into_client_request().unwrap();
            req.headers_mut()
                .insert("authorization", format!("Bearer {token}").parse().unwrap());
            tokio_tungstenite::connect_async(req).await
        }
    };
    let status = |r: Result<_, tokio_tungstenite::tungstenite::Error>| match r {
        Ok(_) => 101,
        Err(tokio_tungstenite::tungstenite::Error::Http(res)) => {
            let body = res.body().clone().unwrap_or_default();
            let p: serde_json::Value = serde_json::from_slice(&body).unwrap();
            assert_eq!(p["type"], "/problems/quota-exceeded", "{p}");
            assert!(p["quota"].is_string());
            res.status().as_u16()
        }
        Err(e) => panic!("{e}"),
    };
    // One posted channel: a second poster on another channel is refused;
    // a poster joining the same channel holds a place too.
    let (mut a1, _) = open(ALICE, format!("/v1/rigs/{rig}/stream?channel=one"))
        .await
        .unwrap();
    a1.next().await;
    assert_eq!(
        status(open(ALICE, format!("/v1/rigs/{rig}/stream?channel=two")).await),
        429
    );
    // Three sessions: a plain stream and a viewer fit, a fourth does not.
    let (_a2, _) = open(ALICE, format!("/v1/rigs/{rig}/stream")).await.unwrap();
    let (_a3, _) = open(ALICE, format!("/v1/rigs/{rig}/watch?channel=one"))
        .await
        .unwrap();
    assert_eq!(
        status(open(ALICE, format!("/v1/rigs/{rig}/stream")).await),
        429
    );
    // Bob is not held back by alice's sessions.
    let (_b1, _) = open(BOB, format!("/v1/rigs/{bob_rig}/stream?channel=one"))
        .await
        .unwrap();
    // A closed session gives its place back.
    a1.close(None).await.unwrap();
    drop(a1);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    loop {
        match open(ALICE, format!("/v1/rigs/{rig}/stream?channel=two")).await {
            Ok(_) => break,
            Err(_) if std::time::Instant::now() < deadline => {
                tokio::time::sleep(std::time::Duration::from_millis(20)).await
            }
            Err(e) => panic!("the closed poster's places never came back: {e}"),
        }
    }
}
