//! The per-rig joint-cache pool: a bounded set of per-frame workspaces
//! (the core's `JointCache`, a `Pose`, a `Frame` and an encode buffer).
//!
//! Each REST request and each stream frame checks one out and returns it,
//! so a steady stream reuses the same buffers frame after frame. The bound
//! (default: the number of worker threads) caps the memory a rig can take
//! under load; a checkout beyond it waits for a return.

use std::sync::{Arc, Mutex};

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use super::metrics::Metrics;
use crate::pipeline::Workspace;
use crate::skin::Skeleton;

/// A bounded pool of workspaces for one rig.
#[derive(Debug)]
pub struct WorkspacePool {
    free: Mutex<Vec<Workspace>>,
    permits: Arc<Semaphore>,
    skeleton: Skeleton,
    vertices: usize,
    metrics: Arc<Metrics>,
    /// This pool's share of `skinwire_pool_workspace_bytes{rig}`, which
    /// every pool of the rig adds to (a reload makes a new pool while
    /// requests may still hold the old one), taken out when it is dropped.
    own: std::sync::atomic::AtomicI64,
    rig: String,
}

impl WorkspacePool {
    /// A pool of at most `size` workspaces for this skeleton and vertex
    /// count, reporting its bytes under `rig`.
    pub fn new(
        skeleton: Skeleton,
        vertices: usize,
        size: usize,
        metrics: Arc<Metrics>,
        rig: &str,
    ) -> Self {
        Self {
            free: Mutex::new(Vec::new()),
            permits: Arc::new(Semaphore::new(size.max(1))),
            skeleton,
            vertices,
            metrics,
            own: std::sync::atomic::AtomicI64::new(0),
            rig: rig.to_owned(),
        }
    }

    /// Takes a workspace, waiting if all are out. Reuses a returned one when
    /// there is one (a hit); creates one otherwise (a miss, at most `size` ever).
    pub async fn checkout(self: &Arc<Self>) -> Pooled {
        self.metrics.pool_checkouts.inc();
        let permit = match self.permits.clone().try_acquire_owned() {
            Ok(p) => p,
            Err(_) => {
                self.metrics.pool_waits.inc();
                self.permits
                    .clone()
                    .acquire_owned()
                    .await
                    .expect("the pool's semaphore is never closed")
            }
        };
        let reused = self.free.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let ws = match reused {
            Some(ws) => {
                self.metrics.pool_hits.inc();
                ws
            }
            None => {
                self.metrics.pool_misses.inc();
                let ws = Workspace::new(&self.skeleton, self.vertices);
                let b = (ws.cache.heap_bytes() + ws.frame.heap_bytes()) as i64;
                // Looked up each time (a miss is rare): the series may have
                // been removed since by an older pool of the rig.
                self.metrics
                    .pool_bytes
                    .with_label_values(&[&self.rig])
                    .add(b);
                self.own.fetch_add(b, std::sync::atomic::Ordering::Relaxed);
                ws
            }
        };
        Pooled {
            ws: Some(ws),
            pool: Arc::clone(self),
            _permit: permit,
        }
    }

    /// Bytes of every workspace this pool made.
    pub fn workspace_bytes(&self) -> usize {
        self.own.load(std::sync::atomic::Ordering::Relaxed).max(0) as usize
    }
}

impl Drop for WorkspacePool {
    /// The pool's workspaces are freed with it (the rig evicted or deleted,
    /// and no request holding it): its bytes leave the rig's gauge, and the
    /// series goes once no pool of the rig holds any.
    fn drop(&mut self) {
        let own = self.own.load(std::sync::atomic::Ordering::Relaxed);
        if own == 0 {
            return;
        }
        let gauge = self.metrics.pool_bytes.with_label_values(&[&self.rig]);
        gauge.sub(own);
        if gauge.get() <= 0 {
            let _ = self.metrics.pool_bytes.remove_label_values(&[&self.rig]);
        }
    }
}

/// A checked-out workspace; returns itself to the pool when dropped.
#[derive(Debug)]
pub struct Pooled {
    ws: Option<Workspace>,
    pool: Arc<WorkspacePool>,
    _permit: OwnedSemaphorePermit,
}

impl std::ops::Deref for Pooled {
    type Target = Workspace;
    fn deref(&self) -> &Workspace {
        self.ws.as_ref().expect("present until drop")
    }
}

impl std::ops::DerefMut for Pooled {
    fn deref_mut(&mut self) -> &mut Workspace {
        self.ws.as_mut().expect("present until drop")
    }
}

impl Drop for Pooled {
    fn drop(&mut self) {
        if let Some(ws) = self.ws.take() {
            self.pool
                .free
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(ws);
        }
    }
}
