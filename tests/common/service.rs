//! Helpers for the service tests: state on a temporary data folder, calls
//! through the router in process, and a real server on port 0.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::http::{HeaderMap, Request, StatusCode};
use http_body_util::BodyExt;
use skinwire::service::{AppState, ServiceConfig, app};
use skinwire::store::FsStore;
use skinwire::streams::InProcess;
use tower::ServiceExt;

/// A fresh data folder (tempfile's), removed when dropped; `.0` is its path.
pub struct TempDir(pub PathBuf, #[allow(dead_code)] tempfile::TempDir);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let dir = tempfile::Builder::new()
            .prefix(&format!("skinwire-{tag}-"))
            .tempdir()
            .unwrap();
        Self(dir.path().to_path_buf(), dir)
    }
}

/// State over `dir`, with the store loaded.
pub async fn state_in(dir: &TempDir, config: ServiceConfig) -> AppState {
    let store = FsStore::open(&dir.0).unwrap();
    let s = AppState::new(config, Arc::new(store), Arc::new(InProcess::default()));
    s.load().await;
    s
}

/// A response, read whole.
pub struct Reply {
    pub status: StatusCode,
    pub headers: HeaderMap,
    pub body: Bytes,
}

impl Reply {
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {:?}", String::from_utf8_lossy(&self.body)))
    }

    pub fn content_type(&self) -> &str {
        self.headers
            .get("content-type")
            .map_or("", |v| v.to_str().unwrap())
    }

    /// Asserts an RFC 9457 problem with this status and `type` slug.
    pub fn assert_problem(&self, status: u16, slug: &str) -> serde_json::Value {
        assert_eq!(
            self.status.as_u16(),
            status,
            "body: {}",
            String::from_utf8_lossy(&self.body)
        );
        assert_eq!(self.content_type(), "application/problem+json");
        let p = self.json();
        assert_eq!(p["type"], format!("/problems/{slug}"), "{p}");
        assert_eq!(p["status"], status);
        assert!(p["title"].as_str().is_some_and(|t| !t.is_empty()));
        assert!(p["detail"].as_str().is_some_and(|t| !t.is_empty()));
        p
    }
}

pub async fn call(app: &Router, req: Request<Body>) -> Reply {
    let res = app.clone().oneshot(req).await.unwrap();
    let status = res.status();
    let headers = res.headers().clone();
    let body = res.into_body().collect().await.unwrap().to_bytes();
    Reply {
        status,
        headers,
        body,
    }
}

pub fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

pub fn content_type_of(name: &str) -> &'static str {
    if name.ends_with(".glb") {
        "model/gltf-binary"
    } else {
        "model/gltf+json"
    }
}

/// Uploads bytes; returns the new rig's summary.
pub async fn upload_bytes(app: &Router, bytes: Vec<u8>, content_type: &str) -> serde_json::Value {
    let r = call(
        app,
        Request::post("/v1/rigs")
            .header("content-type", content_type)
            .body(Body::from(bytes))
            .unwrap(),
    )
    .await;
    assert_eq!(
        r.status,
        StatusCode::CREATED,
        "{}",
        String::from_utf8_lossy(&r.body)
    );
    r.json()
}

pub async fn upload(app: &Router, name: &str) -> String {
    upload_bytes(app, fixture(name), content_type_of(name)).await["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

pub fn post_json(uri: &str, body: serde_json::Value) -> Request<Body> {
    Request::post(uri)
        .header("content-type", "application/json")
        .body(Body::from(body.to_string()))
        .unwrap()
}

/// A real server on 127.0.0.1:0, for WebSocket tests.
pub struct Server {
    pub addr: SocketAddr,
    pub state: AppState,
    pub task: tokio::task::JoinHandle<()>,
}

pub async fn spawn_server(state: AppState) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let router = app(state.clone());
    let shutdown = state.shutdown.clone();
    // The product's accept loop, with its connection cap and header timeout.
    let limits = state.config.connections;
    let metrics = std::sync::Arc::clone(&state.metrics);
    let task = tokio::spawn(skinwire::service::listener::run(
        listener, router, limits, metrics, shutdown,
    ));
    Server { addr, state, task }
}

/// The `/metrics` text of `app`.
pub async fn metrics_text(app: &Router) -> String {
    let r = call(app, Request::get("/metrics").body(Body::empty()).unwrap()).await;
    String::from_utf8(r.body.to_vec()).unwrap()
}
