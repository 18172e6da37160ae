//! Issue 10, finding 10: tokens browsers can use, and the `Origin` check.
//! A browser cannot set `Authorization` on a WebSocket, so the token may
//! come as the subprotocol `bearer.<token>` next to `skinwire.v1` (which
//! the server echoes, as browsers require). Several tokens are accepted at
//! once, for rotation. A page from another origin cannot open a stream
//! unless that origin is allowed.

use crate::common;

use axum::body::Body;
use axum::http::Request;
use common::service::{TempDir, call, spawn_server, state_in, upload};
use skinwire::service::{ServiceConfig, app};
use tokio_tungstenite::connect_async;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

const OLD: &str = "old-token_0123456789";
const NEW: &str = "new-token_9876543210";

fn ws_request(
    url: &str,
    protocols: Option<&str>,
    origin: Option<&str>,
) -> tokio_tungstenite::tungstenite::handshake::client::Request {
    let mut req = url.into_client_request().unwrap();
    if let Some(p) = protocols {
        req.headers_mut()
            .insert("sec-websocket-protocol", HeaderValue::from_str(p).unwrap());
    }
    if let Some(o) = origin {
        req.headers_mut()
            .insert("origin", HeaderValue::from_str(o).unwrap());
    }
    req
}

fn refused_status(r: Result<impl std::fmt::Debug, tokio_tungstenite::tungstenite::Error>) -> u16 {
    match r {
        Err(tokio_tungstenite::tungstenite::Error::Http(res)) => res.status().as_u16(),
        other => panic!("expected an HTTP refusal, got {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_browser_websocket_authenticates_with_the_token_subprotocol() {
    let dir = TempDir::new("auth-ws");
    let config = ServiceConfig {
        tokens: vec![OLD.into(), NEW.into()],
        ..ServiceConfig::default()
    };
    let server = spawn_server(state_in(&dir, config).await).await;
    let router = app(server.state.clone());
    let glb = common::service::fixture("RiggedSimple.glb");
    let r = call(
        &router,
        Request::post("/v1/rigs")
            .header("content-type", "model/gltf-binary")
            .header("authorization", format!("Bearer {NEW}"))
            .body(Body::from(glb))
            .unwrap(),
    )
    .await;
    let id = r.json()["id"].as_str().unwrap().to_owned();
    // Both tokens work on REST during a rotation.
    for t in [OLD, NEW] {
        let r = call(
            &router,
            Request::get("/v1/rigs")
                .header("authorization", format!("bearer {t}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await;
        assert_eq!(r.status, 200, "{t}");
    }
    let url = format!("ws://{}/v1/rigs/{id}/stream", server.addr);
    // No token: 401 before the upgrade.
    assert_eq!(
        refused_status(connect_async(ws_request(&url, None, None)).await),
        401
    );
    // A wrong token in the subprotocol: 401.
    assert_eq!(
        refused_status(
            connect_async(ws_request(&url, Some("skinwire.v1, bearer.nope"), None)).await
        ),
        401
    );
    // The right one: 101, and the server chose skinwire.v1, never the token.
    let (_ws, res) = connect_async(ws_request(
        &url,
        Some(&format!("skinwire.v1, bearer.{OLD}")),
        None,
    ))
    .await
    .expect("the token subprotocol is accepted");
    assert_eq!(res.headers()["sec-websocket-protocol"], "skinwire.v1");
    // The subprotocol is a WebSocket's way only: REST still needs the header.
    let r = call(
        &router,
        Request::get("/v1/rigs")
            .header("sec-websocket-protocol", format!("bearer.{OLD}"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(r.status, 401);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websockets_from_other_origins_are_refused_unless_allowed() {
    let dir = TempDir::new("auth-origin");
    let config = ServiceConfig {
        cors_origins: vec!["https://viewer.example".into()],
        ..ServiceConfig::default()
    };
    let server = spawn_server(state_in(&dir, config).await).await;
    let router = app(server.state.clone());
    let id = upload(&router, "RiggedSimple.glb").await;
    let url = format!("ws://{}/v1/rigs/{id}/watch?channel=c", server.addr);
    let r = connect_async(ws_request(&url, None, Some("https://evil.example"))).await;
    assert_eq!(refused_status(r), 403);
    // Same origin (the page the server itself serves), an allowed one, and
    // a client that sends no Origin are let in.
    let own = format!("http://{}", server.addr);
    for origin in [Some(own.as_str()), Some("https://viewer.example"), None] {
        connect_async(ws_request(&url, None, origin))
            .await
            .unwrap_or_else(|e| panic!("{origin:?}: {e}"));
    }
}
