//! Issue 10, findings 8 and 9: every store operation completes or leaves
//! no trace, whatever the client does; the data folder is locked; a full
//! or read-only disk gets a specific answer and leaves nothing behind.
//!
//! The cut-request tests slow the real data-folder store down (a wrapper
//! of `FsStore` that sleeps before a chosen operation), so that the request
//! deadline falls while the write is under way.

use crate::common;

use std::sync::Arc;
use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use common::service::{TempDir, call, fixture, upload};
use skinwire::service::{AppState, ServiceConfig, app};
use skinwire::store::{FsStore, RigStore, StoreError};
use skinwire::streams::InProcess;

/// `FsStore` with a sleep before `put` of one key, or before `delete`.
struct SlowStore {
    inner: FsStore,
    slow_put: Option<&'static str>,
    slow_delete: bool,
    delay: Duration,
}

impl RigStore for SlowStore {
    fn put(&self, rig: &str, key: &str, bytes: &[u8]) -> Result<(), StoreError> {
        if self.slow_put == Some(key) {
            std::thread::sleep(self.delay);
        }
        self.inner.put(rig, key, bytes)
    }
    fn get(&self, rig: &str, key: &str) -> Result<Option<Vec<u8>>, StoreError> {
        self.inner.get(rig, key)
    }
    fn list(&self) -> Result<Vec<String>, StoreError> {
        self.inner.list()
    }
    fn delete(&self, rig: &str) -> Result<(), StoreError> {
        if self.slow_delete {
            std::thread::sleep(self.delay);
        }
        self.inner.delete(rig)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

async fn slow_state(
    dir: &TempDir,
    slow_put: Option<&'static str>,
    slow_delete: bool,
    timeout: Duration,
) -> AppState {
    let store = SlowStore {
        inner: FsStore::open(&dir.0).unwrap(),
        slow_put,
        slow_delete,
        delay: Duration::from_millis(600),
    };
    let config = ServiceConfig {
        request_timeout: timeout,
        ..ServiceConfig::default()
    };
    let s = AppState::new(config, Arc::new(store), Arc::new(InProcess::default()));
    s.load().await;
    s
}

fn rig_ids_on_disk(dir: &TempDir) -> Vec<String> {
    let mut ids: Vec<String> = std::fs::read_dir(dir.0.join("rigs"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    ids.sort();
    ids
}

fn temporaries(dir: &TempDir) -> Vec<String> {
    let mut out = Vec::new();
    for rig in std::fs::read_dir(dir.0.join("rigs")).unwrap().flatten() {
        for f in std::fs::read_dir(rig.path())
            .into_iter()
            .flatten()
            .flatten()
        {
            let name = f.file_name().to_string_lossy().into_owned();
            if name.starts_with(".tmp-") {
                out.push(name);
            }
        }
    }
    out
}

async fn listed(app: &axum::Router) -> Vec<String> {
    let r = call(app, Request::get("/v1/rigs").body(Body::empty()).unwrap()).await;
    let mut ids: Vec<String> = r.json()["rigs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap().to_owned())
        .collect();
    ids.sort();
    ids
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_cut_by_the_deadline_is_stored_and_listed_together() {
    let dir = TempDir::new("cut-upload");
    let state = slow_state(&dir, Some("meta.json"), false, Duration::from_millis(200)).await;
    let app = app(state.clone());
    let r = call(
        &app,
        Request::post("/v1/rigs")
            .header("content-type", "model/gltf-binary")
            .body(Body::from(fixture("RiggedSimple.glb")))
            .unwrap(),
    )
    .await;
    r.assert_problem(408, "request-timeout");
    // The write goes on after the answer; once done, memory and disk agree.
    tokio::time::sleep(Duration::from_millis(900)).await;
    let on_disk = rig_ids_on_disk(&dir);
    assert_eq!(on_disk.len(), 1, "{on_disk:?}");
    assert_eq!(
        listed(&app).await,
        on_disk,
        "listed now, not only after a restart"
    );
    let r = call(
        &app,
        Request::get(format!("/v1/rigs/{}/gltf", on_disk[0]))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, StatusCode::OK);
    // And a restart sees the same.
    drop(app);
    drop(state);
    let again = common::service::state_in(&dir, ServiceConfig::default()).await;
    assert_eq!(listed(&skinwire::service::app(again)).await, on_disk);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_delete_cut_by_the_deadline_completes() {
    let dir = TempDir::new("cut-delete");
    let state = slow_state(&dir, None, true, Duration::from_millis(200)).await;
    let app = app(state.clone());
    let id = upload(&app, "RiggedSimple.glb").await;
    let r = call(
        &app,
        Request::delete(format!("/v1/rigs/{id}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    r.assert_problem(408, "request-timeout");
    tokio::time::sleep(Duration::from_millis(900)).await;
    for path in [format!("/v1/rigs/{id}"), format!("/v1/rigs/{id}/gltf")] {
        let r = call(&app, Request::get(&path).body(Body::empty()).unwrap()).await;
        assert_eq!(r.status, StatusCode::NOT_FOUND, "{path}");
    }
    assert!(rig_ids_on_disk(&dir).is_empty());
    assert!(listed(&app).await.is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_configuration_put_racing_a_delete_never_recreates_the_rig() {
    let dir = TempDir::new("put-delete");
    let state = slow_state(&dir, Some("meta.json"), false, Duration::from_secs(10)).await;
    let app = app(state.clone());
    // Uploading writes meta.json slowly too; that is fine here.
    let id = upload(&app, "RiggedSimple.glb").await;
    let put = {
        let app = app.clone();
        let id = id.clone();
        tokio::spawn(async move {
            call(
                &app,
                Request::put(format!("/v1/rigs/{id}/bones-blending"))
                    .header("content-type", "application/json")
                    .body(Body::from(r#"{"joints": []}"#))
                    .unwrap(),
            )
            .await
            .status
        })
    };
    // The DELETE arrives while the PUT is writing meta.json.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let del = call(
        &app,
        Request::delete(format!("/v1/rigs/{id}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    let put = put.await.unwrap();
    println!("PUT {put}, DELETE {}", del.status);
    assert_eq!(del.status, StatusCode::NO_CONTENT);
    assert!(
        put == StatusCode::OK || put == StatusCode::NOT_FOUND,
        "{put}"
    );
    tokio::time::sleep(Duration::from_millis(900)).await;
    assert!(
        rig_ids_on_disk(&dir).is_empty(),
        "the deleted rig's folder came back: {:?}",
        rig_ids_on_disk(&dir)
    );
    let r = call(
        &app,
        Request::get(format!("/v1/rigs/{id}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
}

#[test]
fn two_servers_cannot_share_a_data_folder() {
    let dir = TempDir::new("locked");
    let first = FsStore::open(&dir.0).unwrap();
    let second = FsStore::open(&dir.0).unwrap_err();
    let msg = second.to_string();
    println!("{msg}");
    assert!(matches!(second, StoreError::InUse { .. }), "{msg}");
    assert!(
        msg.contains(&format!("pid {}", std::process::id())),
        "{msg}"
    );
    drop(first);
    FsStore::open(&dir.0).expect("free again once the first is gone");
    assert!(temporaries(&dir).is_empty());
}

/// A store that fails every write with an I/O error the service cannot
/// classify (not full, not read-only): an internal error.
struct BrokenStore(FsStore);

impl RigStore for BrokenStore {
    fn put(&self, _rig: &str, key: &str, _bytes: &[u8]) -> Result<(), StoreError> {
        Err(StoreError::Io {
            op: "write",
            path: key.to_owned(),
            source: std::io::Error::other("the disk caught fire"),
        })
    }
    fn get(&self, rig: &str, key: &str) -> Result<Option<Vec<u8>>, StoreError> {
        self.0.get(rig, key)
    }
    fn list(&self) -> Result<Vec<String>, StoreError> {
        self.0.list()
    }
    fn delete(&self, rig: &str) -> Result<(), StoreError> {
        self.0.delete(rig)
    }
    fn describe(&self) -> String {
        self.0.describe()
    }
}

/// Log lines, collected.
#[derive(Clone, Default)]
struct Logs(Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Logs {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Issue 15: a 500's cause is logged once, by the middleware, on a line
/// that carries the request's id; the client gets the id and a generic
/// detail, never the cause.
#[tokio::test]
async fn an_internal_error_is_logged_once_with_its_request_id() {
    let logs = Logs::default();
    let writer = logs.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .finish();
    let _guard = tracing::subscriber::set_default(subscriber);
    let dir = TempDir::new("store-broken");
    let store = BrokenStore(FsStore::open(&dir.0).unwrap());
    let s = AppState::new(
        ServiceConfig::default(),
        Arc::new(store),
        Arc::new(InProcess::default()),
    );
    s.load().await;
    let router = app(s);
    let req = Request::post("/v1/rigs")
        .header("content-type", "model/gltf+json")
        .header("x-request-id", "req-4711")
        .body(Body::from(fixture("CesiumMan.gltf")))
        .unwrap();
    let reply = call(&router, req).await;
    assert_eq!(reply.status, StatusCode::INTERNAL_SERVER_ERROR);
    let body = reply.json();
    assert_eq!(body["request_id"], "req-4711", "{body}");
    assert!(
        !body.to_string().contains("caught fire"),
        "the cause reached the client: {body}"
    );
    let text = String::from_utf8(logs.0.lock().unwrap().clone()).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| l.contains("caught fire")).collect();
    assert_eq!(lines.len(), 1, "logged once:\n{text}");
    assert!(
        lines[0].contains("req-4711") && lines[0].contains("internal error"),
        "the line lacks the request id:\n{text}"
    );
}
