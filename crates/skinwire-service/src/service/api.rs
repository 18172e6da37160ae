//! REST handlers. They parse and check input, hand CPU work to the state's
//! compute gate, and encode results: no math happens here.

use std::sync::Arc;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use sha2::{Digest, Sha256};

use super::cost::Work;
use super::problem::Problem;
use super::registry::RigMeta;
use super::state::AppState;
use super::tenant::{Caller, RigRef};
use crate::pipeline::{self, PoseSource};
use crate::rig::{export, import_with};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::wire::WireError;
use crate::wire::bones_blending::BonesBlendingJson;
use crate::wire::frame;

use super::new_rig::{NewRig, metadata_fits, quota_room, store_new_rig};
use super::request::{
    ClipRef, Format, GLB, GLTF_JSON, OCTET, check_declared_length, committed, declared_length,
    json_body, json_bytes, json_response, layered_source_of, media_type, negotiate, read_body,
    store_op,
};
use crate::wire::body::{BatchBody, DeformBody};

/// Query of `POST /v1/rigs`.
#[derive(Debug, Deserialize)]
pub struct CreateQuery {
    name: Option<String>,
}

/// `POST /v1/rigs`: upload a rig.
pub async fn create_rig(
    State(s): State<AppState>,
    Caller(tenant): Caller,
    query: Result<Query<CreateQuery>, QueryRejection>,
    request: Request,
) -> Result<Response, Problem> {
    let Query(query) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    // A tenant at its rig quota is told before its body is read.
    quota_room(&s, &tenant, 0)?;
    let headers = request.headers().clone();
    let content_type = match media_type(&headers).as_deref() {
        Some(GLB) => GLB,
        Some(GLTF_JSON) => GLTF_JSON,
        other => {
            return Err(Problem::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "Unsupported media type",
                format!(
                    "Content-Type {:?} is not accepted; send model/gltf-binary (GLB) or model/gltf+json (self-contained glTF)",
                    other.unwrap_or("(none)")
                ),
            ));
        }
    };
    if let Some(name) = &query.name
        && (name.is_empty() || name.chars().count() > 200 || name.chars().any(char::is_control))
    {
        return Err(Problem::bad_request(
            "name must be 1 to 200 characters with no control characters",
        ));
    }
    check_declared_length(&headers, s.config.max_upload, "upload")?;
    // Every upload in flight holds as much of the in-flight budget as it
    // has received, until it is stored or fails.
    let mut share = s.upload_share(declared_length(&headers))?;
    let (limit, idle) = (s.config.max_upload, s.config.body_idle_timeout);
    let body = read_body(request.into_body(), limit, "upload", idle, |n| {
        share.grow(n)
    })
    .await?;
    let digest = hex::encode(Sha256::digest(&body));
    if let Some(claimed) = headers.get("content-sha256") {
        let claimed = claimed.to_str().unwrap_or("").trim().to_ascii_lowercase();
        if claimed.len() != 64 || !claimed.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(Problem::bad_request("Content-SHA256 must be 64 hex digits"));
        }
        if claimed != digest {
            return Err(Problem::new(
                StatusCode::BAD_REQUEST,
                "digest-mismatch",
                "Digest mismatch",
                format!("Content-SHA256 is {claimed}, but the body's SHA-256 is {digest}"),
            ));
        }
    }
    let limits = s.config.import_limits;
    let bytes = body.clone();
    let decoded = s
        .compute_long(&tenant, move |cancel| -> Result<_, Problem> {
            let rig = import_with(&bytes, &limits, cancel)?;
            let config = BonesBlendingJson::default();
            let resolved = config.resolve(rig.mesh.skeleton())?;
            let binding = BonesBlendingBinding::build(&rig.mesh, &resolved)?;
            let glb = export::rig_glb(&rig);
            let centers = crate::rig::centers::blob(&rig);
            Ok((rig, binding, config, glb, centers))
        })
        .await??;
    let (rig, binding, config, glb, centers) = decoded;
    let new = NewRig {
        tenant,
        name: query.name,
        content_sha256: digest,
        content_type: content_type.to_owned(),
        source: body,
        glb,
        centers,
        derived_from: None,
    };
    store_new_rig(&s, new, rig, binding, config).await
}

/// Rigs a page of `GET /v1/rigs` lists by default.
pub const PAGE_DEFAULT: usize = 100;
/// Most rigs one page lists.
pub const PAGE_MAX: usize = 1000;
/// Most bytes of summaries one page carries: a page of rigs with large
/// metadata stops early (with a cursor), so one answer stays small.
pub const PAGE_BYTES: usize = 1 << 20;

/// Query of `GET /v1/rigs`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    limit: Option<usize>,
    cursor: Option<String>,
}

/// The opaque cursor after the rig `meta`: its position in the order
/// (created_at, id), base64url.
fn cursor_after(meta: &RigMeta) -> String {
    use base64::Engine;
    base64::engine::general_purpose::URL_SAFE_NO_PAD
        .encode(format!("{}\n{}", meta.created_at, meta.id))
}

/// The position a cursor names, or 400.
fn parse_cursor(cursor: &str) -> Result<(String, String), Problem> {
    use base64::Engine;
    let bad = || Problem::bad_request(format!("cursor {cursor:?} is not one this server gave"));
    let raw = base64::engine::general_purpose::URL_SAFE_NO_PAD
        .decode(cursor)
        .map_err(|_| bad())?;
    let text = String::from_utf8(raw).map_err(|_| bad())?;
    let (at, id) = text.split_once('\n').ok_or_else(bad)?;
    Ok((at.to_owned(), id.to_owned()))
}

/// `GET /v1/rigs[?limit=N][&cursor=C]`: the caller's rigs, oldest first, a
/// page at a time; `next_cursor` is present when more follow.
pub async fn list_rigs(
    State(s): State<AppState>,
    Caller(tenant): Caller,
    query: Result<Query<ListQuery>, QueryRejection>,
) -> Result<Response, Problem> {
    let Query(q) = query.map_err(|e| Problem::bad_request(e.body_text()))?;
    let limit = q.limit.unwrap_or(PAGE_DEFAULT);
    if !(1..=PAGE_MAX).contains(&limit) {
        return Err(Problem::bad_request(format!(
            "limit must be 1 to {PAGE_MAX}, not {limit}"
        )));
    }
    let after = q.cursor.as_deref().map(parse_cursor).transpose()?;
    s.wait_ready().await?;
    let page = s.rigs.page(
        tenant.as_str(),
        after.as_ref().map(|(a, b)| (a.as_str(), b.as_str())),
        limit,
        PAGE_BYTES,
    );
    let next = page
        .more
        .then(|| page.rigs.last().map(cursor_after))
        .flatten();
    let rigs: Vec<serde_json::Value> = page.rigs.iter().map(RigMeta::to_json).collect();
    let mut body = serde_json::json!({ "rigs": rigs });
    if let Some(n) = next {
        body["next_cursor"] = n.into();
    }
    Ok(json_response(StatusCode::OK, &body))
}

/// `GET /v1/rigs/{id}`.
pub async fn get_rig(State(s): State<AppState>, rig: RigRef) -> Result<Response, Problem> {
    let entry = s.entry(&rig).await?;
    Ok(json_response(StatusCode::OK, &entry.meta().to_json()))
}

/// `DELETE /v1/rigs/{id}`.
pub async fn delete_rig(State(s): State<AppState>, rig: RigRef) -> Result<Response, Problem> {
    let entry = s.entry(&rig).await?;
    let state = s.clone();
    let id = rig.id.clone();
    committed(async move {
        let _writing = entry.write_lock.lock().await;
        if entry.is_deleted() {
            return Err(rig.not_found());
        }
        let store = Arc::clone(&state.store);
        let rid = id.clone();
        store_op("deleting a rig", move || store.delete(&rid)).await?;
        entry.mark_deleted();
        state.unregister(&id);
        state.fanout.drop_rig(&id);
        tracing::info!(rig = %id, "rig deleted");
        Ok(())
    })
    .await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

/// `GET /v1/rigs/{id}/gltf`: the stored skinned GLB.
pub async fn get_gltf(State(s): State<AppState>, rig: RigRef) -> Result<Response, Problem> {
    s.entry(&rig).await?;
    let store = Arc::clone(&s.store);
    let (rid, id) = (rig.id.clone(), rig.id);
    let blob = store_op("reading a rig", move || store.open(&rid, "rig.glb"))
        .await?
        .ok_or_else(|| Problem::not_found(format!("rig {id} has no stored GLB")))?;
    let len = blob.len;
    Ok((
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(GLB)),
            (header::CONTENT_LENGTH, HeaderValue::from(len)),
        ],
        axum::body::Body::from_stream(blob_chunks(blob.reader)),
    )
        .into_response())
}

/// Bytes of a stored blob sent per chunk.
const BLOB_CHUNK: usize = 64 * 1024;

/// A blob as a body stream, one chunk read (off the reactor) each time
/// the connection can take one: a client that reads slowly, or never,
/// holds one chunk, not the file, and no thread while it waits.
fn blob_chunks(
    reader: Box<dyn std::io::Read + Send>,
) -> impl futures_util::Stream<Item = Result<bytes::Bytes, std::io::Error>> + Send {
    futures_util::stream::unfold(Some(reader), |state| async move {
        let mut reader = state?;
        let read = tokio::task::spawn_blocking(move || {
            let mut buf = vec![0u8; BLOB_CHUNK];
            let n = reader.read(&mut buf);
            (reader, buf, n)
        })
        .await;
        match read {
            Ok((reader, mut buf, Ok(n))) if n > 0 => {
                buf.truncate(n);
                Some((Ok(bytes::Bytes::from(buf)), Some(reader)))
            }
            Ok((_, _, Ok(_))) => None,
            Ok((_, _, Err(e))) => Some((Err(e), None)),
            Err(e) => Some((Err(std::io::Error::other(e)), None)),
        }
    })
}

/// `GET /v1/rigs/{id}/bones-blending`.
pub async fn get_bones_blending(
    State(s): State<AppState>,
    rig: RigRef,
) -> Result<Response, Problem> {
    let entry = s.entry(&rig).await?;
    let config = serde_json::to_value(&entry.meta().bones_blending_config)
        .map_err(|e| Problem::internal("encoding a configuration", e))?;
    Ok(json_response(StatusCode::OK, &config))
}

/// `PUT /v1/rigs/{id}/bones-blending`: replace the configuration.
pub async fn put_bones_blending(
    State(s): State<AppState>,
    rig: RigRef,
    request: Request,
) -> Result<Response, Problem> {
    let body = json_bytes(&s, request).await?;
    // The configuration is stored as sent: it cannot fit if its body does not.
    metadata_fits(&s, body.len())?;
    let config =
        BonesBlendingJson::from_slice(&body).map_err(|e| Problem::bad_request(e.to_string()))?;
    let (entry, loaded) = s.loaded(&rig).await?;
    s.afford(Work::binding(&loaded.rig, config.joints.len()))?;
    let l = Arc::clone(&loaded);
    let cfg = config.clone();
    let (binding, described) = s
        .compute_long(&rig.tenant, move |cancel| -> Result<_, Problem> {
            let skel = l.rig.mesh.skeleton();
            let resolved = cfg.resolve(skel).map_err(|e| match e {
                WireError::Skin(e) => e.into(),
                other => Problem::unprocessable(
                    "invalid-bones-blending",
                    "Invalid bones-blending configuration",
                    other.to_string(),
                ),
            })?;
            let binding = BonesBlendingBinding::build_with(&l.rig.mesh, &resolved, cancel)?;
            let described = BonesBlendingJson::describe(&binding, skel);
            Ok((binding, described))
        })
        .await??;
    let state = s.clone();
    let summary = committed(async move {
        let _writing = entry.write_lock.lock().await;
        if entry.is_deleted() {
            return Err(rig.not_found());
        }
        let id = rig.id;
        let mut meta = entry.meta();
        meta.bones_blending_config = config;
        meta.bones_blending = described;
        let meta_json = serde_json::to_vec_pretty(&meta)
            .map_err(|e| Problem::internal("encoding meta.json", e))?;
        metadata_fits(&state, meta_json.len())?;
        let store = Arc::clone(&state.store);
        let rid = id.clone();
        store_op("storing a configuration", move || {
            store.put(&rid, "meta.json", &meta_json)
        })
        .await?;
        *loaded.binding.write().unwrap_or_else(|e| e.into_inner()) = Arc::new(binding);
        let summary = meta.to_json();
        *entry.meta.write().unwrap_or_else(|e| e.into_inner()) = meta;
        state.keep_loaded(&entry, loaded);
        Ok(summary)
    })
    .await?;
    Ok(json_response(StatusCode::OK, &summary))
}

/// `POST /v1/rigs/{id}/deform`.
pub async fn deform(
    State(s): State<AppState>,
    rig: RigRef,
    headers: HeaderMap,
    request: Request,
) -> Result<Response, Problem> {
    let format = negotiate(&headers, &[Format::Frame, Format::Json, Format::Glb])?;
    let req: DeformBody = json_body(&s, request).await?;
    let key = req.clip.as_ref().map(ClipRef::key).transpose()?;
    let layers = req.layers.as_deref();
    layered_source_of(&req.pose, &req.clip, &key, layers, None)?;
    let (_, loaded) = s.loaded(&rig).await?;
    let n_layers = layers.map_or(0, <[_]>::len);
    s.afford(Work::layered_frame(&loaded.rig, req.normals, n_layers))?;
    let plan = layers
        .map(|l| pipeline::LayerPlan::resolve(&loaded.rig, l))
        .transpose()
        .map_err(pipeline::RequestError::from)?;
    // Through the gate before waiting for a workspace: a hot rig answers
    // 503 rather than queueing to the deadline.
    let permit = s.admit()?;
    let mut ws = loaded.pool.checkout().await;
    let l = Arc::clone(&loaded);
    let options = s.deform_options();
    let out = s
        .compute_admitted(
            permit,
            l.rig.mesh.vertex_count(),
            move |_| -> Result<Vec<u8>, Problem> {
                let source = layered_source_of(
                    &req.pose,
                    &req.clip,
                    &key,
                    req.layers.as_deref(),
                    plan.as_ref(),
                )?
                .expect("a layered source once the plan is made");
                let ws = &mut *ws;
                let settings = pipeline::Settings {
                    kind: req.method.kind(),
                    normals: req.normals,
                    options,
                };
                pipeline::deform(&l.rig, &l.binding(), source, settings, ws)?;
                Ok(pipeline::encode_document(
                    &l.rig,
                    &ws.frame,
                    document(format),
                )?)
            },
        )
        .await??;
    s.metrics.frames.with_label_values(&["rest"]).inc();
    s.metrics
        .frame_bytes
        .with_label_values(&["rest"])
        .inc_by(out.len() as u64);
    let ct = match format {
        Format::Frame => OCTET,
        Format::Json => "application/json",
        Format::Glb => GLB,
    };
    Ok(([(header::CONTENT_TYPE, ct)], out).into_response())
}

/// The pipeline's document for a negotiated format.
fn document(format: Format) -> pipeline::Document {
    match format {
        Format::Frame => pipeline::Document::Frame,
        Format::Json => pipeline::Document::Json,
        Format::Glb => pipeline::Document::Glb,
    }
}

/// `POST /v1/rigs/{id}/deform/batch`: frames one after another, `seq` = index.
pub async fn deform_batch(
    State(s): State<AppState>,
    rig: RigRef,
    headers: HeaderMap,
    request: Request,
) -> Result<Response, Problem> {
    negotiate(&headers, &[Format::Frame])?;
    let req: BatchBody = json_body(&s, request).await?;
    if req.poses.len() > s.config.max_batch {
        return Err(Problem::unprocessable(
            "batch-too-large",
            "Batch too large",
            format!(
                "{} poses, over the limit of {}",
                req.poses.len(),
                s.config.max_batch
            ),
        ));
    }
    let (_, loaded) = s.loaded(&rig).await?;
    let per =
        frame::HEADER_LEN + loaded.rig.mesh.vertex_count() * 12 * if req.normals { 2 } else { 1 };
    let max = s.config.max_batch_bytes;
    if per.saturating_mul(req.poses.len()) > max {
        return Err(Problem::unprocessable(
            "batch-too-large",
            "Batch too large",
            format!(
                "the batch would answer {} bytes, over the limit of {max}; send fewer poses per batch",
                per.saturating_mul(req.poses.len())
            ),
        ));
    }
    s.afford(Work::batch(&loaded.rig, req.poses.len(), req.normals))?;
    let permit = s.admit()?;
    let mut ws = loaded.pool.checkout().await;
    let l = Arc::clone(&loaded);
    let n = req.poses.len();
    let settings = pipeline::Settings {
        kind: req.method.kind(),
        normals: req.normals,
        options: s.deform_options(),
    };
    let out = s
        .compute_admitted(
            permit,
            l.rig.mesh.vertex_count().saturating_mul(n),
            move |cancel| -> Result<Vec<u8>, Problem> {
                let ws = &mut *ws;
                let binding = l.binding();
                let mut out = Vec::with_capacity(per * n);
                for (i, pose) in req.poses.iter().enumerate() {
                    cancel.check().map_err(crate::skin::SkinError::from)?;
                    pipeline::deform(&l.rig, &binding, PoseSource::Pose(pose), settings, ws)
                        .map_err(|e| {
                            let mut p = Problem::from(e);
                            p.detail = format!("pose {i}: {}", p.detail);
                            p
                        })?;
                    frame::encode(i as u32, &ws.frame, &mut out);
                }
                Ok(out)
            },
        )
        .await??;
    s.metrics
        .frames
        .with_label_values(&["batch"])
        .inc_by(n as u64);
    s.metrics
        .frame_bytes
        .with_label_values(&["batch"])
        .inc_by(out.len() as u64);
    Ok(([(header::CONTENT_TYPE, OCTET)], out).into_response())
}

/// `GET /openapi.yaml`.
pub async fn openapi() -> Response {
    (
        [(header::CONTENT_TYPE, "application/yaml")],
        include_str!("../../../../openapi.yaml"),
    )
        .into_response()
}

/// `GET /healthz`: the process is up.
pub async fn healthz() -> Response {
    json_response(StatusCode::OK, &serde_json::json!({ "status": "ok" }))
}

/// `GET /readyz`: the store is loaded.
pub async fn readyz(State(s): State<AppState>) -> Response {
    if s.is_ready() && !s.store.available() {
        return Problem::unavailable(
            "not-ready",
            "Not ready",
            "the shared store (NATS) cannot be reached; rigs in memory still deform, uploads answer 503",
            2,
        )
        .into_response();
    }
    if s.is_ready() {
        json_response(
            StatusCode::OK,
            // The rig count tells anyone how much all tenants store: only
            // a server without tenants says it.
            &if s.has_tenants() {
                serde_json::json!({ "status": "ready" })
            } else {
                serde_json::json!({ "status": "ready", "rigs": s.rigs.len() })
            },
        )
    } else {
        let detail = match s.store_error() {
            Some(e) => format!("the store cannot be listed ({e}); retrying"),
            None => "the store is still loading".to_owned(),
        };
        Problem::unavailable("not-ready", "Not ready", detail, 2).into_response()
    }
}

/// `GET /metrics`: Prometheus text format. Each tenant sees the server's
/// own series, and of the series that name a rig or a tenant only its
/// own.
pub async fn metrics(State(s): State<AppState>, Caller(tenant): Caller) -> Response {
    let m = &s.metrics;
    let (websockets, channels) = s.usage.of(&tenant);
    let stored = s.rigs.stored(tenant.as_str());
    let t = [tenant.as_str()];
    m.tenant_rigs.with_label_values(&t).set(stored.rigs as i64);
    m.tenant_stored_bytes
        .with_label_values(&t)
        .set(stored.bytes as i64);
    m.tenant_websockets
        .with_label_values(&t)
        .set(websockets as i64);
    m.tenant_channels.with_label_values(&t).set(channels as i64);
    // Where tokens name tenants, a server-wide series (requests, rigs
    // stored, memory) tells one tenant what the others do: a tenant then
    // sees only series that name it or its rigs, and the operator's
    // tenant everything.
    let operator = s.config.operator_tenant.as_deref() == Some(tenant.as_str());
    let scoped = s.has_tenants() && !operator;
    let text = m.render_series(|labels| {
        let mut own = false;
        for (label, value) in labels {
            match *label {
                "tenant" if *value != tenant.as_str() && !operator => return false,
                "rig"
                    if !operator
                        && s.rigs
                            .tenant_of(value)
                            .is_some_and(|t| t != tenant.as_str()) =>
                {
                    return false;
                }
                "tenant" | "rig" => own = true,
                _ => {}
            }
        }
        own || !scoped
    });
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response()
}

/// Unknown routes: 404 as problem+json.
pub async fn not_found(uri: axum::http::Uri) -> Problem {
    Problem::not_found(format!("no route {}", uri.path()))
}

/// Known routes, wrong method: 405 as problem+json.
pub async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> Problem {
    Problem::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method-not-allowed",
        "Method not allowed",
        format!(
            "{method} is not allowed on {}; see /openapi.yaml",
            uri.path()
        ),
    )
}
