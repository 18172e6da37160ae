//! The registry of rigs: each rig's metadata, its decoded form while it
//! is resident (under the decoded-rig memory budget, least recently used
//! evicted), and each tenant's stored bytes and reservations.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, RwLock};

use serde::{Deserialize, Serialize};

use super::pool::WorkspacePool;
use crate::pipeline::HitSurface;
use crate::rig::{Rig, RigSummary};
use crate::skin::bones_blending::BonesBlendingBinding;
use crate::skin::hits::HitError;
use crate::wire::bones_blending::BonesBlendingJson;

/// What `meta.json` holds: everything the API reports about a rig without
/// decoding it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RigMeta {
    /// Server-generated opaque id.
    pub id: String,
    /// Whose rig it is (metadata written before tenants: the shared one).
    #[serde(default = "shared_tenant")]
    pub tenant: String,
    /// Bytes its blobs hold in the store (source, GLB, this metadata as
    /// first written); 0 in metadata written before it was counted.
    #[serde(default)]
    pub stored_bytes: u64,
    /// The name given at upload (or the id).
    pub name: String,
    /// RFC 3339 upload time.
    pub created_at: String,
    /// SHA-256 of the uploaded bytes, hex.
    pub content_sha256: String,
    /// The upload's media type.
    pub content_type: String,
    /// The bones-blending configuration as given.
    pub bones_blending_config: BonesBlendingJson,
    /// The configuration as resolved, with bound-vertex counts.
    pub bones_blending: serde_json::Value,
    /// Counts, joints, clips, warnings.
    pub summary: RigSummary,
    /// How the rig was derived from another (`POST …/subdivide`); absent
    /// for uploads and in metadata written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derived_from: Option<serde_json::Value>,
}

fn shared_tenant() -> String {
    super::tenant::Tenant::DEFAULT.to_owned()
}

impl RigMeta {
    /// Bytes of the summary object as JSON.
    pub fn json_len(&self) -> usize {
        serde_json::to_vec(&self.to_json()).map_or(0, |v| v.len())
    }

    /// The API's summary object.
    pub fn to_json(&self) -> serde_json::Value {
        let s = &self.summary;
        let mut v = serde_json::json!({
            "id": self.id,
            "name": self.name,
            "vertex_count": s.vertex_count,
            "triangle_count": s.triangle_count,
            "max_influences": s.max_influences,
            "joints": s.joints,
            "clips": s.clips,
            "morph": s.morph,
            "bones_blending": self.bones_blending,
            "warnings": s.warnings,
            "content_sha256": self.content_sha256,
            "created_at": self.created_at,
        });
        if let Some(d) = &self.derived_from {
            v["derived_from"] = d.clone();
        }
        v
    }
}

/// A decoded rig, ready to deform.
#[derive(Debug)]
pub struct LoadedRig {
    /// The rig.
    pub rig: Rig,
    /// The current bones-blending binding (replaced by PUT).
    pub binding: RwLock<Arc<BonesBlendingBinding>>,
    /// Per-frame workspaces.
    pub pool: Arc<WorkspacePool>,
    /// The triangles' tree for surface queries, built at the first one.
    pub surface: OnceLock<Arc<HitSurface>>,
}

impl LoadedRig {
    /// The rig's surface tree, built now if no query has built it yet (two
    /// first queries at once may both build it; one is kept).
    pub fn surface(&self) -> Result<Arc<HitSurface>, HitError> {
        if let Some(s) = self.surface.get() {
            return Ok(Arc::clone(s));
        }
        let built = Arc::new(HitSurface::of(&self.rig)?);
        Ok(Arc::clone(self.surface.get_or_init(|| built)))
    }

    /// Bytes of the vertex and binding arrays (positions, normals, weights,
    /// the bones-blending blocks, triangles and UVs).
    pub fn array_bytes(&self) -> usize {
        let prims: usize = self
            .rig
            .primitives
            .iter()
            .map(|p| {
                p.indices.len() * 4
                    + p.texcoords.as_ref().map_or(0, |t| t.len() * 8)
                    + p.attributes.iter().map(|a| a.data.len() * 4).sum::<usize>()
            })
            .sum();
        self.rig.mesh.heap_bytes() + self.binding().heap_bytes() + prims
    }

    /// Everything the stored rig holds while decoded: its arrays, clips,
    /// images and binding. Per-frame workspaces are counted apart
    /// ([`WorkspacePool::workspace_bytes`]): they scale with concurrency,
    /// not with the rig.
    /// The surface tree is counted as if built (about 44 bytes a
    /// triangle, [`HitSurface::bytes_for`]), so a query never takes the
    /// registry past its budget unseen.
    pub fn resident_bytes(&self) -> usize {
        self.rig.heap_bytes()
            + self.binding().heap_bytes()
            + HitSurface::bytes_for(self.rig.triangle_count())
    }

    /// The current binding.
    pub fn binding(&self) -> Arc<BonesBlendingBinding> {
        Arc::clone(&self.binding.read().unwrap_or_else(|e| e.into_inner()))
    }
}

/// One rig in the registry.
#[derive(Debug)]
pub struct RigEntry {
    /// Its metadata.
    pub meta: RwLock<RigMeta>,
    pub(super) loaded: Mutex<Option<(Arc<LoadedRig>, usize)>>,
    pub(super) load_lock: tokio::sync::Mutex<()>,
    /// Held by every change to the rig's stored blobs (a configuration
    /// PUT, the DELETE), so that they happen one after the other and none
    /// writes into a rig another has deleted.
    pub write_lock: tokio::sync::Mutex<()>,
    /// Set, under `write_lock`, once the rig is deleted from the store.
    pub(super) deleted: std::sync::atomic::AtomicBool,
    pub(super) last_used: AtomicU64,
}

impl RigEntry {
    /// Whether the rig was deleted (check under `write_lock`).
    pub fn is_deleted(&self) -> bool {
        self.deleted.load(Ordering::Acquire)
    }

    /// Marks the rig deleted (call under `write_lock`).
    pub fn mark_deleted(&self) {
        self.deleted.store(true, Ordering::Release);
    }

    /// Whether the rig is `tenant`'s.
    pub fn tenant_is(&self, tenant: &super::tenant::Tenant) -> bool {
        self.meta.read().unwrap_or_else(|e| e.into_inner()).tenant == tenant.as_str()
    }

    /// A snapshot of the metadata.
    pub fn meta(&self) -> RigMeta {
        self.meta.read().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

/// All rigs: metadata always in memory, decoded rigs under a byte budget.
#[derive(Debug, Default)]
pub struct RigRegistry {
    pub(super) entries: RwLock<HashMap<String, Arc<RigEntry>>>,
    /// Rigs and stored bytes per tenant: those registered plus those
    /// reserved by uploads in flight, so that two uploads at once cannot
    /// both pass the last place of a quota.
    pub(super) stored: Arc<Mutex<HashMap<String, Stored>>>,
    pub(super) loaded_bytes: AtomicUsize,
    pub(super) clock: AtomicU64,
}

/// What one tenant has stored.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Stored {
    /// Rigs.
    pub rigs: usize,
    /// Bytes of their blobs.
    pub bytes: u64,
}

/// A place for one rig of `bytes` in a tenant's quota, held from the
/// quota check until the rig is registered (which counts it for good) or
/// the upload fails; dropping it gives the place back.
#[derive(Debug)]
pub struct Reservation {
    pub(super) stored: Arc<Mutex<HashMap<String, Stored>>>,
    pub(super) tenant: String,
    pub(super) bytes: u64,
}

impl Drop for Reservation {
    fn drop(&mut self) {
        let mut map = self.stored.lock().unwrap_or_else(|e| e.into_inner());
        sub_stored(&mut map, &self.tenant, self.bytes);
    }
}

pub(super) fn sub_stored(map: &mut HashMap<String, Stored>, tenant: &str, bytes: u64) {
    if let Some(t) = map.get_mut(tenant) {
        t.rigs = t.rigs.saturating_sub(1);
        t.bytes = t.bytes.saturating_sub(bytes);
        if t.rigs == 0 {
            map.remove(tenant);
        }
    }
}

/// One page of a tenant's rigs, oldest first.
#[derive(Debug)]
pub struct Page {
    /// The rigs' metadata.
    pub rigs: Vec<RigMeta>,
    /// Whether more follow the last one.
    pub more: bool,
}

impl RigEntry {
    pub(super) fn cached(&self, reg: &RigRegistry) -> Option<Arc<LoadedRig>> {
        let l = self
            .loaded
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|(l, _)| Arc::clone(l));
        if l.is_some() {
            self.last_used.store(reg.tick(), Ordering::Relaxed);
        }
        l
    }
}

impl RigRegistry {
    pub(super) fn tick(&self) -> u64 {
        self.clock.fetch_add(1, Ordering::Relaxed)
    }

    pub(super) fn insert(&self, meta: RigMeta) -> Arc<RigEntry> {
        let id = meta.id.clone();
        let (tenant, bytes) = (meta.tenant.clone(), meta.stored_bytes);
        let entry = Arc::new(RigEntry {
            meta: RwLock::new(meta),
            loaded: Mutex::new(None),
            load_lock: tokio::sync::Mutex::new(()),
            write_lock: tokio::sync::Mutex::new(()),
            deleted: std::sync::atomic::AtomicBool::new(false),
            last_used: AtomicU64::new(0),
        });
        let old = self
            .entries
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .insert(id, Arc::clone(&entry));
        let mut stored = self.stored.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(old) = old {
            let m = old.meta();
            sub_stored(&mut stored, &m.tenant, m.stored_bytes);
        }
        let t = stored.entry(tenant).or_default();
        t.rigs += 1;
        t.bytes += bytes;
        entry
    }

    pub(super) fn remove(&self, id: &str) -> Option<Arc<RigEntry>> {
        let old = self
            .entries
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .remove(id);
        if let Some(old) = &old {
            let m = old.meta();
            let mut stored = self.stored.lock().unwrap_or_else(|e| e.into_inner());
            sub_stored(&mut stored, &m.tenant, m.stored_bytes);
        }
        old
    }

    /// The entry of `id`, whoever's it is: for the registry's own upkeep
    /// (the store's change feed). Requests go through [`AppState::entry`].
    pub(super) fn get(&self, id: &str) -> Option<Arc<RigEntry>> {
        self.entries
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .get(id)
            .cloned()
    }

    /// The tenant of rig `id`, if it is registered.
    pub fn tenant_of(&self, id: &str) -> Option<String> {
        self.get(id).map(|e| e.meta().tenant)
    }

    /// What `tenant` has stored, uploads in flight included.
    pub fn stored(&self, tenant: &str) -> Stored {
        self.stored
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(tenant)
            .copied()
            .unwrap_or_default()
    }

    /// Reserves a place for one rig of `bytes` in `tenant`'s quotas, or
    /// names the quota it would pass.
    pub fn reserve(
        &self,
        tenant: &str,
        bytes: u64,
        quotas: &super::tenant::Quotas,
    ) -> Result<Reservation, super::tenant::Quota> {
        let mut map = self.stored.lock().unwrap_or_else(|e| e.into_inner());
        let t = map.entry(tenant.to_owned()).or_default();
        if t.rigs >= quotas.rigs {
            return Err(super::tenant::Quota::Rigs);
        }
        if t.bytes.saturating_add(bytes) > quotas.stored_bytes {
            return Err(super::tenant::Quota::StoredBytes);
        }
        t.rigs += 1;
        t.bytes += bytes;
        Ok(Reservation {
            stored: Arc::clone(&self.stored),
            tenant: tenant.to_owned(),
            bytes,
        })
    }

    /// Up to `limit` of `tenant`'s rigs after `after` (created_at, id),
    /// oldest first, stopping early once their summaries pass `max_bytes`
    /// (the first always fits, so paging always moves on).
    pub fn page(
        &self,
        tenant: &str,
        after: Option<(&str, &str)>,
        limit: usize,
        max_bytes: usize,
    ) -> Page {
        // Only the tenant's own rigs are copied, and of them only the
        // keys until the page is chosen: a listing costs its own rigs'
        // count and page, not every tenant's metadata.
        let mut keys: Vec<(String, String, Arc<RigEntry>)> = self
            .entries
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .filter_map(|e| {
                let m = e.meta.read().unwrap_or_else(|p| p.into_inner());
                let wanted = m.tenant == tenant
                    && after.is_none_or(|(t, id)| (m.created_at.as_str(), m.id.as_str()) > (t, id));
                wanted.then(|| (m.created_at.clone(), m.id.clone(), Arc::clone(e)))
            })
            .collect();
        keys.sort_by(|a, b| (&a.0, &a.1).cmp(&(&b.0, &b.1)));
        let mut v: Vec<RigMeta> = Vec::new();
        let mut bytes = 0usize;
        for (_, _, e) in keys.iter().take(limit) {
            let m = e.meta();
            bytes += m.json_len();
            if !v.is_empty() && bytes > max_bytes {
                break;
            }
            v.push(m);
        }
        let more = keys.len() > v.len();
        Page { rigs: v, more }
    }

    /// Number of rigs.
    pub fn len(&self) -> usize {
        self.entries.read().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub(super) fn loaded_count(&self) -> usize {
        self.entries
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .filter(|e| e.loaded.lock().unwrap_or_else(|p| p.into_inner()).is_some())
            .count()
    }
}
