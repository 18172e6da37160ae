//! What the REST handlers (and the stream and subdivision routes) share
//! about a request: reading a body within its limits and deadline, JSON
//! content types, content negotiation, the pose source a body names,
//! problem answers for the store's errors, and the media types.

use std::collections::HashMap;

use axum::body::{Body, Bytes};
use axum::extract::Request;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::problem::Problem;
use super::state::AppState;
use crate::pipeline::{self, PoseSource};
use crate::wire::pose::PoseJson;

pub use crate::wire::select::{ClipKey, ClipRef, MethodName};

/// The media type of `SKW1` frames.
pub const OCTET: &str = "application/octet-stream";

/// GLB.
pub const GLB: &str = "model/gltf-binary";

/// glTF JSON.
pub const GLTF_JSON: &str = "model/gltf+json";

/// Reads a body up to `limit` bytes: 413 past it, 408 when `idle` passes
/// without a byte (a client that announces a body and sends none holds a
/// connection, and an upload its budget, for no more than that). `received`
/// hears the running total before each piece is kept.
pub async fn read_body(
    body: Body,
    limit: usize,
    what: &str,
    idle: std::time::Duration,
    mut received: impl FnMut(usize) -> Result<(), Problem>,
) -> Result<Bytes, Problem> {
    use http_body_util::BodyExt;
    let mut body = body;
    let mut buf = bytes::BytesMut::new();
    loop {
        let frame = match tokio::time::timeout(idle, body.frame()).await {
            Err(_) => {
                return Err(Problem::new(
                    StatusCode::REQUEST_TIMEOUT,
                    "body-timeout",
                    "Body timeout",
                    format!(
                        "the {what} sent nothing for {} s (--body-idle-timeout) after {} bytes",
                        idle.as_secs_f32(),
                        buf.len()
                    ),
                ));
            }
            Ok(None) => break,
            Ok(Some(Err(e))) => {
                return Err(Problem::bad_request(format!(
                    "could not read the request body: {e}"
                )));
            }
            Ok(Some(Ok(frame))) => frame,
        };
        let Ok(data) = frame.into_data() else {
            continue;
        };
        let total = buf.len() + data.len();
        if total > limit {
            return Err(too_large(what, limit, None));
        }
        received(total)?;
        buf.extend_from_slice(&data);
    }
    Ok(buf.freeze())
}

/// 413 at once when `Content-Length` announces more than `limit`: the body
/// is never read (a 300 MiB upload was read up to the limit before).
pub fn check_declared_length(headers: &HeaderMap, limit: usize, what: &str) -> Result<(), Problem> {
    match declared_length(headers) {
        Some(n) if n > limit as u64 => Err(too_large(what, limit, Some(n))),
        _ => Ok(()),
    }
}

/// The body length `Content-Length` announces, if it does.
pub fn declared_length(headers: &HeaderMap) -> Option<u64> {
    headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok())
}

fn too_large(what: &str, limit: usize, declared: Option<u64>) -> Problem {
    Problem::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        "payload-too-large",
        "Payload too large",
        match declared {
            Some(n) => format!(
                "the {what} is announced as {n} bytes, more than the limit of {limit} bytes"
            ),
            None => format!("the {what} is larger than the limit of {limit} bytes"),
        },
    )
}

/// Whether a media type is JSON: `application/json` or any `+json`.
pub fn is_json(media_type: &str) -> bool {
    media_type == "application/json"
        || media_type
            .split_once('/')
            .is_some_and(|(_, sub)| sub.ends_with("+json"))
}

/// The bytes of a JSON request body under `--max-body`: 415 unless its
/// `Content-Type` is JSON (a page on another site can send `text/plain`
/// without asking, never `application/json`), 413 past the limit.
pub async fn json_bytes(s: &AppState, request: Request) -> Result<Bytes, Problem> {
    let ty = media_type(request.headers());
    if !ty.as_deref().is_some_and(is_json) {
        return Err(Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            "Unsupported media type",
            format!(
                "Content-Type {:?} is not accepted; this route takes JSON: send \
                 Content-Type: application/json (curl --json does)",
                ty.as_deref().unwrap_or("(none)")
            ),
        ));
    }
    check_declared_length(request.headers(), s.config.max_body, "request body")?;
    let idle = s.config.body_idle_timeout;
    read_body(
        request.into_body(),
        s.config.max_body,
        "request body",
        idle,
        |_| Ok(()),
    )
    .await
}

/// Reads a JSON request body under `--max-body` into `T`: 415 when it is
/// not sent as JSON, 413 past the limit, 400 with serde's message when it
/// is not the documented shape.
pub async fn json_body<T: serde::de::DeserializeOwned>(
    s: &AppState,
    request: Request,
) -> Result<T, Problem> {
    let body = json_bytes(s, request).await?;
    serde_json::from_slice(&body)
        .map_err(|e| Problem::bad_request(format!("invalid JSON body: {e}")))
}

pub(super) fn media_type(headers: &HeaderMap) -> Option<String> {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .map(|v| {
            v.split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase()
        })
}

/// A JSON body with `status`.
pub fn json_response(status: StatusCode, value: &serde_json::Value) -> Response {
    let mut res = (status, value.to_string()).into_response();
    res.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    res
}

/// What `Accept` asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `SKW1`.
    Frame,
    /// JSON arrays.
    Json,
    /// Posed GLB.
    Glb,
}

/// Content negotiation on `Accept` (first acceptable type in the header's
/// order; `q=0` excludes). No header, or `*/*`, gives `SKW1`.
pub fn negotiate(headers: &HeaderMap, allowed: &[Format]) -> Result<Format, Problem> {
    let Some(accept) = headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()) else {
        return Ok(allowed[0]);
    };
    for item in accept.split(',') {
        let mut parts = item.split(';');
        let ty = parts.next().unwrap_or("").trim().to_ascii_lowercase();
        if parts.any(|p| p.trim().replace(' ', "") == "q=0") {
            continue;
        }
        let f = match ty.as_str() {
            OCTET => Format::Frame,
            "application/json" => Format::Json,
            GLB => Format::Glb,
            "*/*" | "application/*" => allowed[0],
            _ => continue,
        };
        if allowed.contains(&f) {
            return Ok(f);
        }
    }
    Err(Problem::new(
        StatusCode::NOT_ACCEPTABLE,
        "not-acceptable",
        "Not acceptable",
        format!(
            "this route answers {}; Accept was {accept:?}",
            allowed
                .iter()
                .map(|f| match f {
                    Format::Frame => OCTET,
                    Format::Json => "application/json",
                    Format::Glb => GLB,
                })
                .collect::<Vec<_>>()
                .join(", ")
        ),
    ))
}

/// Exactly one of a pose or a clip reference, as a request source.
pub fn source_of<'a>(
    pose: &'a Option<PoseJson>,
    clip: &'a Option<ClipRef>,
    key: &'a Option<ClipKey>,
) -> Result<PoseSource<'a>, Problem> {
    match (pose, clip, key) {
        (Some(p), None, _) => Ok(PoseSource::Pose(p)),
        (None, Some(c), Some(k)) => Ok(PoseSource::Clip {
            clip: pipeline::clip_sel(k),
            time: c.time,
            wrap: c.wrap(),
        }),
        _ => Err(Problem::bad_request(
            "give exactly one of \"pose\" or \"clip\"",
        )),
    }
}

/// A deform's pose input: clip layers (with a pose over them, optionally)
/// once they are resolved into `plan`, else exactly one of a pose or a
/// clip. With `plan` absent it checks only the shape, before the rig is
/// loaded: `layers` is checked by [`crate::wire::layer::check_layers`].
pub fn layered_source_of<'a>(
    pose: &'a Option<PoseJson>,
    clip: &'a Option<ClipRef>,
    key: &'a Option<ClipKey>,
    layers: Option<&[crate::wire::layer::LayerJson]>,
    plan: Option<&'a crate::pipeline::LayerPlan>,
) -> Result<Option<PoseSource<'a>>, Problem> {
    let Some(layers) = layers else {
        return source_of(pose, clip, key).map(Some);
    };
    crate::wire::layer::check_layers(layers)?;
    if clip.is_some() {
        return Err(Problem::bad_request(
            "give \"layers\" or \"clip\", not both (a clip is a layer: {\"clip\": …, \"time\": …})",
        ));
    }
    Ok(plan.map(|plan| PoseSource::Layers {
        plan,
        advance: 0.0,
        wrap: crate::skin::clip::Wrap::Clamp,
        pose: pose.as_ref(),
    }))
}

/// Query of the stream routes.
pub type ChannelQuery = HashMap<String, String>;

/// Runs a store operation on the blocking pool; a failure is a logged 500.
pub(crate) async fn store_op<T: Send + 'static>(
    what: &'static str,
    op: impl FnOnce() -> Result<T, crate::store::StoreError> + Send + 'static,
) -> Result<T, Problem> {
    tokio::task::spawn_blocking(op)
        .await
        .map_err(|e| Problem::internal(what, e))?
        .map_err(|e| super::problem::store_problem(what, e))
}

/// Runs a change to the store and the registry to its end even when the
/// request that started it is cut (the deadline, a client that goes away):
/// dropping the handler then drops only this wait, never a half-done
/// change, so disk and memory agree whatever the client does.
pub(crate) async fn committed<T: Send + 'static>(
    change: impl std::future::Future<Output = Result<T, Problem>> + Send + 'static,
) -> Result<T, Problem> {
    tokio::spawn(change)
        .await
        .map_err(|e| Problem::internal("a store change", e))?
}
