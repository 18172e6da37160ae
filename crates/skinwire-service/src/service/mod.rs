//! The HTTP and WebSocket service (`skinwire serve`).
//!
//! `app(state)` builds the axum router, so tests can drive it in process;
//! `serve` binds, loads the store and runs until SIGTERM or Ctrl-C.

pub mod api;
pub mod browser;
pub mod channel_codec;
pub mod config;
pub mod cost;
pub mod delivery;
pub mod frame_buffers;
pub mod gate;
pub mod hits;
pub mod listener;
pub mod metrics;
pub mod new_rig;
pub mod pool;
pub mod problem;
pub mod registry;
pub mod relay;
pub mod request;
pub mod socket;
pub mod state;
pub mod subdivide;
pub mod tenant;
pub mod viewer;
pub mod ws;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use subtle::ConstantTimeEq;
use tower_http::cors::{AllowOrigin, Any, CorsLayer};

pub use config::ServiceConfig;
use problem::Problem;
pub use state::AppState;

/// Every route and its methods: the contract `openapi.yaml` documents
/// (a test checks that both are the same set).
pub const ROUTES: &[(&str, &[&str])] = &[
    ("/v1/rigs", &["GET", "POST"]),
    ("/v1/rigs/{id}", &["GET", "DELETE"]),
    ("/v1/rigs/{id}/gltf", &["GET"]),
    ("/v1/rigs/{id}/bones-blending", &["GET", "PUT"]),
    ("/v1/rigs/{id}/deform", &["POST"]),
    ("/v1/rigs/{id}/deform/batch", &["POST"]),
    ("/v1/rigs/{id}/subdivide", &["POST"]),
    ("/v1/rigs/{id}/analyze", &["POST"]),
    ("/v1/rigs/{id}/raycast", &["POST"]),
    ("/v1/rigs/{id}/nearest", &["POST"]),
    ("/v1/rigs/{id}/bounds", &["POST"]),
    ("/v1/rigs/{id}/stream", &["GET"]),
    ("/v1/rigs/{id}/watch", &["GET"]),
    ("/openapi.yaml", &["GET"]),
    ("/healthz", &["GET"]),
    ("/readyz", &["GET"]),
    ("/metrics", &["GET"]),
    ("/", &["GET"]),
    ("/viewer", &["GET"]),
    ("/viewer/{file}", &["GET"]),
];

/// The router with every route, error fallbacks and middleware.
pub fn app(state: AppState) -> Router {
    let v1 = Router::new()
        .route("/v1/rigs", post(api::create_rig).get(api::list_rigs))
        .route("/v1/rigs/{id}", get(api::get_rig).delete(api::delete_rig))
        .route("/v1/rigs/{id}/gltf", get(api::get_gltf))
        .route(
            "/v1/rigs/{id}/bones-blending",
            get(api::get_bones_blending).put(api::put_bones_blending),
        )
        .route("/v1/rigs/{id}/deform", post(api::deform))
        .route("/v1/rigs/{id}/deform/batch", post(api::deform_batch))
        .route("/v1/rigs/{id}/subdivide", post(subdivide::subdivide))
        .route("/v1/rigs/{id}/analyze", post(subdivide::analyze))
        .route("/v1/rigs/{id}/raycast", post(hits::raycast))
        .route("/v1/rigs/{id}/nearest", post(hits::nearest))
        .route("/v1/rigs/{id}/bounds", post(hits::bounds))
        .route("/v1/rigs/{id}/stream", get(ws::stream))
        .route("/v1/rigs/{id}/watch", get(ws::watch))
        .route_layer(middleware::from_fn_with_state(state.clone(), authorize));
    let ops = Router::new()
        .route("/openapi.yaml", get(api::openapi))
        .route("/healthz", get(api::healthz))
        .route("/readyz", get(api::readyz))
        // Per-rig series name rig ids: where /v1 needs a token, so does
        // /metrics (scrapers send it as a bearer token).
        .route(
            "/metrics",
            get(api::metrics).route_layer(middleware::from_fn_with_state(state.clone(), authorize)),
        );
    // The viewer's files hold no data: no token (the page asks for one).
    let page = Router::new()
        .route("/", get(viewer::root))
        .route("/viewer", get(viewer::page))
        .route("/viewer/{*file}", get(viewer::file));
    let mut router = Router::new()
        .merge(v1)
        .merge(ops)
        .merge(page)
        .fallback(api::not_found)
        .method_not_allowed_fallback(api::method_not_allowed)
        // A bug that panics a handler answers 500 (logged) instead of
        // dropping the connection.
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(
            panic_response,
        ))
        .layer(middleware::from_fn_with_state(state.clone(), observe))
        .layer(middleware::from_fn(problem_request_id))
        // No response is sniffed into another type (frames, GLBs, JSON).
        .layer(
            tower_http::set_header::SetResponseHeaderLayer::if_not_present(
                header::X_CONTENT_TYPE_OPTIONS,
                HeaderValue::from_static("nosniff"),
            ),
        )
        // Every request has an id (the client's `X-Request-Id`, or a new
        // UUID), echoed on the answer and carried by the access log's
        // span, so that a 5xx a client reports can be found in the log.
        .layer(tower_http::request_id::PropagateRequestIdLayer::x_request_id())
        .layer(
            tower_http::trace::TraceLayer::new_for_http()
                .make_span_with(access_span)
                .on_response(
                    tower_http::trace::DefaultOnResponse::new().level(tracing::Level::INFO),
                ),
        )
        .layer(tower_http::request_id::SetRequestIdLayer::x_request_id(
            tower_http::request_id::MakeRequestUuid,
        ));
    if let Some(cors) = cors(&state.config.cors_origins) {
        router = router.layer(cors);
    }
    // Outermost: a request from a page that may not use this server (a
    // foreign Host or Origin) is refused before anything else runs.
    router
        .layer(middleware::from_fn_with_state(state.clone(), browser_guard))
        .with_state(state)
}

/// [`browser::check`] on every route but the health probes, before routing.
async fn browser_guard(State(s): State<AppState>, req: Request, next: Next) -> Response {
    if !browser::PROBES.contains(&req.uri().path())
        && let Err(p) = browser::check(
            req.headers(),
            &s.config.allowed_hosts,
            &s.config.cors_origins,
        )
    {
        return p.into_response();
    }
    next.run(req).await
}

fn panic_response(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let msg = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    Problem::internal("a handler panicked", msg).into_response()
}

fn cors(origins: &[String]) -> Option<CorsLayer> {
    if origins.is_empty() {
        return None;
    }
    let layer = CorsLayer::new()
        .allow_methods([Method::GET, Method::POST, Method::PUT, Method::DELETE])
        .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE, header::ACCEPT])
        .expose_headers([header::LOCATION]);
    Some(if origins.iter().any(|o| o == "*") {
        layer.allow_origin(Any)
    } else {
        let list: Vec<HeaderValue> = origins
            .iter()
            .filter_map(|o| HeaderValue::from_str(o).ok())
            .collect();
        layer.allow_origin(AllowOrigin::list(list))
    })
}

pub use socket::{WS_PROTOCOL, WS_TOKEN_PREFIX};

/// On `/v1` and `/metrics`: the bearer token when tokens are configured
/// (from `Authorization`, or on a WebSocket upgrade from the subprotocol
/// `bearer.<token>`), which names the caller's tenant ([`tenant::Caller`]).
/// The `Origin` of every request was checked before ([`browser::guard`]).
async fn authorize(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let upgrade = is_websocket_upgrade(req.headers());
    let mut req = req;
    if !s.config.tokens.is_empty() {
        let header_token = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(bearer_token);
        let protocol_token = upgrade.then(|| subprotocol_token(req.headers())).flatten();
        let tenant = header_token
            .or(protocol_token.as_deref())
            .and_then(|given| tenant_of(given, &s.config.tokens));
        let Some(tenant) = tenant else {
            return Problem::new(
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "Unauthorized",
                "this route needs Authorization: Bearer <token> (a browser's WebSocket: \
                 the subprotocols skinwire.v1 and bearer.<token>)",
            )
            .into_response();
        };
        req.extensions_mut().insert(tenant::Caller(tenant));
    }
    next.run(req).await
}

fn is_websocket_upgrade(headers: &axum::http::HeaderMap) -> bool {
    headers
        .get(header::UPGRADE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| {
            v.split(',')
                .any(|t| t.trim().eq_ignore_ascii_case("websocket"))
        })
}

/// The token a WebSocket client offers as the subprotocol `bearer.<token>`.
fn subprotocol_token(headers: &axum::http::HeaderMap) -> Option<String> {
    headers
        .get_all(header::SEC_WEBSOCKET_PROTOCOL)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .find_map(|p| p.trim().strip_prefix(WS_TOKEN_PREFIX).map(str::to_owned))
}

/// The tenant of `given` if it is one of `tokens`, comparing with every
/// one of them (no early exit), each in constant time.
fn tenant_of(given: &str, tokens: &[tenant::AccessToken]) -> Option<tenant::Tenant> {
    tokens.iter().fold(None, |found, t| {
        let hit = tokens_match(given, &t.token);
        if hit && found.is_none() {
            Some(t.tenant.clone())
        } else {
            found
        }
    })
}

/// The token of an `Authorization` value whose scheme is `Bearer`, in any
/// case (RFC 9110 §11.1: schemes are case-insensitive).
fn bearer_token(value: &str) -> Option<&str> {
    let (scheme, token) = value.trim().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// Constant-time comparison that leaks neither the content nor the length:
/// both sides are hashed to 32 bytes first (`ct_eq` on slices of unequal
/// length returns at once).
pub fn tokens_match(given: &str, expected: &str) -> bool {
    use sha2::{Digest, Sha256};
    let (a, b) = (
        Sha256::digest(given.as_bytes()),
        Sha256::digest(expected.as_bytes()),
    );
    a.as_slice().ct_eq(b.as_slice()).into()
}

/// Metrics per route template and the whole-request deadline.
async fn observe(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |p| p.as_str().to_owned());
    let method = method_label(req.method());
    let start = Instant::now();
    let res = match tokio::time::timeout(s.config.request_timeout, next.run(req)).await {
        Ok(res) => res,
        Err(_) => Problem::new(
            StatusCode::REQUEST_TIMEOUT,
            "request-timeout",
            "Request timeout",
            format!(
                "the request did not complete within {} s (the deadline includes reading the body)",
                s.config.request_timeout.as_secs_f32()
            ),
        )
        .into_response(),
    };
    // A 500's cause is logged here, once, in the request's span (so with
    // its request id), not where the problem was made.
    if let Some(problem::InternalCause(cause)) = res.extensions().get::<problem::InternalCause>() {
        tracing::error!(%route, %cause, status = res.status().as_u16(), "internal error");
    }
    s.metrics
        .requests
        .with_label_values(&[&route, method, res.status().as_str()])
        .inc();
    s.metrics
        .latency
        .with_label_values(&[&route])
        .observe(start.elapsed().as_secs_f64());
    res
}

/// Puts the request id into every problem document, so a client that
/// reports a 5xx can quote the id its log lines carry. Problem documents
/// are small and made by this service, so reading one whole is bounded.
async fn problem_request_id(req: Request, next: Next) -> Response {
    let id = req
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned);
    let res = next.run(req).await;
    let is_problem = res
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(problem::PROBLEM_JSON.as_bytes()));
    let Some(id) = id.filter(|_| is_problem) else {
        return res;
    };
    let (mut parts, body) = res.into_parts();
    let bytes = match axum::body::to_bytes(body, 64 * 1024).await {
        Ok(b) => b,
        Err(_) => return Response::from_parts(parts, axum::body::Body::empty()),
    };
    let body = match serde_json::from_slice::<serde_json::Map<String, serde_json::Value>>(&bytes) {
        Ok(mut doc) => {
            doc.insert("request_id".into(), id.into());
            serde_json::to_vec(&doc).map_or(bytes, Into::into)
        }
        Err(_) => bytes,
    };
    parts.headers.remove(header::CONTENT_LENGTH);
    Response::from_parts(parts, axum::body::Body::from(body))
}

/// The access log's span: method, path and the request id.
fn access_span(req: &Request) -> tracing::Span {
    let id = req
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    tracing::info_span!("request", method = %req.method(), path = %req.uri().path(), request_id = %id)
}

/// The method as a metrics label: the standard methods by name, any other
/// as `other`, so invented methods cannot mint new series.
fn method_label(m: &Method) -> &'static str {
    match *m {
        Method::GET => "GET",
        Method::HEAD => "HEAD",
        Method::POST => "POST",
        Method::PUT => "PUT",
        Method::DELETE => "DELETE",
        Method::OPTIONS => "OPTIONS",
        Method::PATCH => "PATCH",
        _ => "other",
    }
}

/// The warning due when the service listens beyond loopback with no token:
/// every rig can then be read, replaced and deleted by anyone who reaches
/// the port (the Dockerfile listens on 0.0.0.0).
pub fn exposure_warning(addr: SocketAddr, has_token: bool) -> Option<String> {
    (!addr.ip().is_loopback() && !has_token).then(|| {
        format!(
            "listening on {addr}, beyond loopback, without --token: anyone who reaches this \
             port can read, replace and delete every rig; set --token (or SKINWIRE_TOKEN)"
        )
    })
}

/// Serves until SIGTERM or Ctrl-C, then drains HTTP requests, closes
/// WebSockets with 1001, and returns within `grace`.
pub async fn serve(addr: SocketAddr, state: AppState, grace: Duration) -> std::io::Result<()> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let local = listener.local_addr()?;
    tracing::info!(listen = %local, data = %state.store.describe(), "skinwire listening on http://{local}");
    if let Some(w) = exposure_warning(local, !state.config.tokens.is_empty()) {
        tracing::warn!("{w}");
    }
    state.load_in_background();
    state.follow_store();
    // The viewer's gzip (about 0.2 s of one core) is made off the reactor.
    tokio::task::spawn_blocking(viewer::encode_all);
    let shutdown = state.shutdown.clone();
    let state_sessions = state.sessions.clone();
    let limits = state.config.connections;
    let metrics = Arc::clone(&state.metrics);
    tokio::spawn({
        let shutdown = shutdown.clone();
        async move {
            wait_for_signal().await;
            tracing::info!("shutting down: draining requests, closing streams with 1001");
            shutdown.cancel();
        }
    });
    let handle = tokio::spawn(listener::run(
        listener,
        app(state),
        limits,
        metrics,
        shutdown.clone(),
    ));
    shutdown.cancelled().await;
    let sessions = state_sessions;
    sessions.close();
    let drained = async {
        let served = handle.await;
        // WebSocket sessions were told to close with 1001; let them finish.
        sessions.wait().await;
        served
    };
    match tokio::time::timeout(grace, drained).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(std::io::Error::other(e)),
        Err(_) => {
            tracing::warn!(
                grace_s = grace.as_secs_f32(),
                "connections still open after the grace period; exiting"
            );
            Ok(())
        }
    }
}

async fn wait_for_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
