//! Storing a new rig, for the upload and the subdivision routes alike: the
//! tenant's quota reserved first, the blobs written, the registry and the
//! replicas told; and the metadata budget a stored rig keeps to.

use std::sync::Arc;

use axum::body::Bytes;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::Response;

use super::problem::Problem;
use super::registry::RigMeta;
use super::request::{committed, json_response, store_op};
use super::state::AppState;
use super::tenant::{Quota, Tenant, quota_problem};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::wire::bones_blending::BonesBlendingJson;

/// A rig about to be stored: its blobs and what its summary says of them.
pub struct NewRig {
    /// Whose it is.
    pub tenant: Tenant,
    /// The name given (the id when `None`).
    pub name: Option<String>,
    /// SHA-256 of `source`, hex.
    pub content_sha256: String,
    /// The media type of `source`.
    pub content_type: String,
    /// The bytes restart re-imports.
    pub source: Bytes,
    /// The canonical skinned GLB.
    pub glb: Vec<u8>,
    /// `centers.bin`, if the rig has centers of rotation (made where the
    /// rig was decoded, off the async threads: it hashes the whole mesh).
    pub centers: Option<Vec<u8>>,
    /// How it was derived from another rig, if it was.
    pub derived_from: Option<serde_json::Value>,
}

/// Marks a rig this replica is storing, for as long as it lives, so the
/// store's change feed does not load it a second time.
struct LocalWrite<'a>(&'a AppState, String);

impl<'a> LocalWrite<'a> {
    fn new(s: &'a AppState, id: &str) -> Self {
        s.local_writes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(id.to_owned());
        Self(s, id.to_owned())
    }
}

impl Drop for LocalWrite<'_> {
    fn drop(&mut self) {
        self.0
            .local_writes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(&self.1);
    }
}

/// Stores a decoded rig (source, GLB, then `meta.json`), registers it and
/// answers 201 with its summary and `Location`.
pub async fn store_new_rig(
    s: &AppState,
    new: NewRig,
    rig: crate::rig::Rig,
    binding: BonesBlendingBinding,
    config: BonesBlendingJson,
) -> Result<Response, Problem> {
    let id = uuid::Uuid::new_v4().simple().to_string();
    // RFC 3339 in UTC, to the microsecond (humantime, which the CLI uses
    // for durations already, rather than a date library for one call).
    let created_at = humantime::format_rfc3339_micros(std::time::SystemTime::now()).to_string();
    let mut meta = RigMeta {
        id: id.clone(),
        tenant: new.tenant.as_str().to_owned(),
        stored_bytes: 0,
        name: new.name.unwrap_or_else(|| id.clone()),
        created_at,
        content_sha256: new.content_sha256,
        content_type: new.content_type,
        bones_blending: BonesBlendingJson::describe(&binding, rig.mesh.skeleton()),
        bones_blending_config: config,
        summary: rig.summary(),
        derived_from: new.derived_from,
    };
    let meta_len = serde_json::to_vec_pretty(&meta)
        .map_err(|e| Problem::internal("encoding meta.json", e))?
        .len();
    metadata_fits(s, meta_len)?;
    let centers = new.centers;
    let centers_len = centers.as_ref().map_or(0, Vec::len);
    // What the store will hold; the count itself adds a few digits.
    meta.stored_bytes = (new.source.len() + new.glb.len() + centers_len + meta_len + 24) as u64;
    let reservation = reserve(s, &new.tenant, meta.stored_bytes)?;
    let meta_json =
        serde_json::to_vec_pretty(&meta).map_err(|e| Problem::internal("encoding meta.json", e))?;
    let (source, glb) = (new.source, new.glb);
    let state = s.clone();
    let rid = id.clone();
    let summary = committed(async move {
        let store = Arc::clone(&state.store);
        let _local = LocalWrite::new(&state, &rid);
        let written = store_op("storing a rig", {
            let (store, rid) = (Arc::clone(&store), rid.clone());
            move || {
                store.put(&rid, "source", &source)?;
                store.put(&rid, "rig.glb", &glb)?;
                if let Some(c) = &centers {
                    store.put(&rid, crate::rig::centers::BLOB, c)?;
                }
                // Written last: a rig exists once its meta.json does.
                store.put(&rid, "meta.json", &meta_json)
            }
        })
        .await;
        if let Err(p) = written {
            // Nothing half-written stays behind (a full disk, say).
            let _ = store_op("cleaning a failed upload", move || store.delete(&rid)).await;
            return Err(p);
        }
        let loaded = state.assemble(&rid, rig, binding);
        let summary = meta.to_json();
        state.register(meta, loaded);
        // Registered, so counted by the registry: the place is its own now.
        drop(reservation);
        tracing::info!(rig = %rid, "rig stored");
        Ok(summary)
    })
    .await?;
    let mut res = json_response(StatusCode::CREATED, &summary);
    res.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&format!("/v1/rigs/{id}")).expect("ids are ASCII"),
    );
    Ok(res)
}

/// 429 when `tenant` could not store one more rig of `bytes`.
pub(crate) fn quota_room(s: &AppState, tenant: &Tenant, bytes: u64) -> Result<(), Problem> {
    drop(reserve(s, tenant, bytes)?);
    Ok(())
}

/// A place in `tenant`'s quotas for a rig of `bytes`, or 429 naming the
/// quota it would pass.
fn reserve(
    s: &AppState,
    tenant: &Tenant,
    bytes: u64,
) -> Result<super::registry::Reservation, Problem> {
    let q = &s.config.quotas;
    s.rigs.reserve(tenant.as_str(), bytes, q).map_err(|quota| {
        let now = s.rigs.stored(tenant.as_str());
        let (limit, detail) = match quota {
            Quota::Rigs => (
                q.rigs as u64,
                format!("{} rigs are stored; delete one", now.rigs),
            ),
            _ => (
                q.stored_bytes,
                format!(
                    "{} bytes are stored and this rig needs {bytes}; delete rigs to make room",
                    now.bytes
                ),
            ),
        };
        quota_problem(&s.metrics, tenant, quota, limit, &detail)
    })
}

/// 422 `rig-limit` when a rig's `meta.json` would be over `--max-metadata`:
/// it is kept in memory for the rig's life, so every route that grows it
/// (an upload, a configuration) checks it.
pub(super) fn metadata_fits(s: &AppState, meta_len: usize) -> Result<(), Problem> {
    if meta_len <= s.config.max_metadata_bytes {
        return Ok(());
    }
    Err(Problem::unprocessable(
        "rig-limit",
        "Rig limit",
        format!(
            "the rig's metadata (joint, clip and node names, warnings, configuration) would be \
             {meta_len} bytes, over the limit of {} (limit \"metadata bytes\", --max-metadata)",
            s.config.max_metadata_bytes
        ),
    ))
}
