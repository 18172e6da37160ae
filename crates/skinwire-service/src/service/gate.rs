//! The gate every job passes: the compute gate (admission, in place or on
//! the blocking pool, cancelled with its wait), long-job places per tenant,
//! the upload budget, WebSocket places and the cost check.

use std::sync::Arc;

use tokio::sync::Semaphore;

use super::metrics::Metrics;
use super::problem::Problem;
use crate::skin::Cancel;

use super::config::kib;
use super::state::AppState;

/// Jobs deforming fewer vertices run in place on the async worker. The
/// alternative, `block_in_place`, makes the runtime wake (or start) a
/// thread to take over the worker's other tasks: on a 100k-vertex stream
/// that cost 20% of the frame rate (1,040 against 1,260 frames/s here). At
/// ~450 Mvert/s, 131,072 vertices take about 0.3 ms, a few times tokio's
/// guidance for time between awaits but below one frame's network time;
/// larger rigs (1M vertices: 2+ ms) still leave the reactor.
pub const INLINE_VERTICES: usize = 131_072;

/// The size [`AppState::compute`] is given for a job that is not one
/// bounded frame: it runs on the blocking pool, under the request's
/// deadline, and can be cancelled.
pub const LONG_JOB: usize = usize::MAX;

/// The permits of the upload budget one upload holds: a KiB for each KiB
/// it has received, given back when it is dropped (the upload stored, or
/// failed).
pub struct UploadShare {
    uploads: Arc<Semaphore>,
    held: Option<tokio::sync::OwnedSemaphorePermit>,
    kib: usize,
    metrics: Arc<Metrics>,
}

impl UploadShare {
    /// Holds the budget for `received` bytes in all: 503 with
    /// `Retry-After` when the uploads in flight have received the rest.
    pub fn grow(&mut self, received: usize) -> Result<(), Problem> {
        let want = kib(received);
        if want <= self.kib {
            return Ok(());
        }
        let more = Arc::clone(&self.uploads)
            .try_acquire_many_owned((want - self.kib) as u32)
            .map_err(|_| {
                self.metrics.overload.inc();
                Problem::unavailable(
                    "overloaded",
                    "Overloaded",
                    "uploads in flight have received the whole upload budget \
                     (--max-upload-in-flight); retry shortly",
                    1,
                )
            })?;
        match &mut self.held {
            Some(h) => h.merge(more),
            None => self.held = Some(more),
        }
        self.kib = want;
        Ok(())
    }
}

/// Cancels a job when the future waiting for it is dropped.
struct CancelOnDrop(Cancel);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

/// One WebSocket session's place: in the server's count and in its
/// tenant's quota, both given back when it is dropped.
#[derive(Debug)]
pub struct WsSlot {
    _permit: tokio::sync::OwnedSemaphorePermit,
    _quota: super::tenant::Held,
}

impl AppState {
    /// The upload budget's part for one upload, which grows with the
    /// bytes it has received ([`UploadShare::grow`]), never with what it
    /// announces: a client that announces 256 MiB and sends nothing holds
    /// nothing. 413 when the announced length alone is more than the whole
    /// budget.
    pub fn upload_share(&self, announced: Option<u64>) -> Result<UploadShare, Problem> {
        let budget = self.config.max_upload_in_flight;
        if let Some(n) = announced
            && n > budget as u64
        {
            return Err(Problem::new(
                axum::http::StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                "Payload too large",
                format!(
                    "the upload is announced as {n} bytes, more than all uploads in flight may hold ({budget})"
                ),
            ));
        }
        Ok(UploadShare {
            uploads: Arc::clone(&self.uploads),
            held: None,
            kib: 0,
            metrics: Arc::clone(&self.metrics),
        })
    }

    /// Runs CPU work off the async reactor. Refuses with 503 (and
    /// `Retry-After`) when `max_inflight` jobs are already admitted, so load
    /// never queues without bound. `vertices` is the size of a frame job in
    /// vertices deformed, or [`LONG_JOB`] for work whose time is not bounded
    /// by one frame of the rig (import, subdivision, analysis, a binding).
    ///
    /// Frame jobs under [`INLINE_VERTICES`] run in place: a few
    /// microseconds, less than any hand-off costs. Larger frame jobs run in
    /// `block_in_place`: one frame of the largest rig the import limits
    /// allow takes tens of milliseconds, and a hand-off to a pool cost
    /// streams 20% of their rate. Long jobs run on the blocking pool, never
    /// on the thread of the future that waits for them, so the request's
    /// deadline fires while they run: dropping the wait (the deadline, a
    /// client that went away) cancels the job's [`Cancel`], which its long
    /// loops look at every [`crate::skin::cancel::CHECK_EVERY`] elements,
    /// and the job stops and gives its place back.
    pub async fn compute<T: Send + 'static>(
        &self,
        vertices: usize,
        job: impl FnOnce(&Cancel) -> T + Send + 'static,
    ) -> Result<T, Problem> {
        let permit = self.admit()?;
        self.compute_admitted(permit, vertices, job).await
    }

    /// A long job ([`LONG_JOB`]) of `tenant`'s: [`AppState::compute`] once
    /// it has one of the tenant's places ([`super::tenant::Quotas::long_jobs`])
    /// and then one of `max_long_jobs`, both held until the job has
    /// stopped (not only until its wait is dropped, so jobs past their
    /// deadline never pile up on the cores). Waiting is in turn (tokio's
    /// semaphores are fair) and bounded by the request's deadline, and
    /// holds no place in the compute gate, so one tenant's queue of long
    /// jobs neither starves another tenant's nor anyone's frames.
    pub async fn compute_long<T: Send + 'static>(
        &self,
        tenant: &super::tenant::Tenant,
        job: impl FnOnce(&Cancel) -> T + Send + 'static,
    ) -> Result<T, Problem> {
        let closed = |e| Problem::internal("waiting for a long-job place", e);
        let mine = self
            .tenant_long_jobs(tenant)
            .acquire_owned()
            .await
            .map_err(closed)?;
        let place = Arc::clone(&self.long_jobs)
            .acquire_owned()
            .await
            .map_err(closed)?;
        self.compute(LONG_JOB, move |cancel| {
            let _held = (mine, place);
            job(cancel)
        })
        .await
    }

    /// Whether tokens name tenants (else every caller shares one).
    pub fn has_tenants(&self) -> bool {
        self.config
            .tokens
            .iter()
            .any(|t| t.tenant != super::tenant::Tenant::shared())
    }

    /// The semaphore of `tenant`'s long-job places, made on first use
    /// (tenants are the token file's: a bounded set).
    fn tenant_long_jobs(&self, tenant: &super::tenant::Tenant) -> Arc<Semaphore> {
        let slots = self.config.max_long_jobs.max(1);
        let share = match self.config.quotas.long_jobs {
            0 if self.has_tenants() => slots.div_ceil(2),
            0 => slots,
            n => n,
        };
        let mut map = self
            .tenant_long_jobs
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        Arc::clone(
            map.entry(tenant.clone())
                .or_insert_with(|| Arc::new(Semaphore::new(share))),
        )
    }

    /// A place for one WebSocket session of `tenant`, held for its life:
    /// 429 past the tenant's quota, 503 with `Retry-After` past
    /// `max_websockets` (both checked before the upgrade).
    pub fn websocket_slot(&self, tenant: &super::tenant::Tenant) -> Result<WsSlot, Problem> {
        use super::tenant::{LiveQuota, Quota, quota_problem};
        let limit = self.config.quotas.websockets;
        let quota = self
            .usage
            .take(tenant, LiveQuota::Websockets, limit)
            .map_err(|n| {
                self.metrics.websockets_refused.inc();
                quota_problem(
                    &self.metrics,
                    tenant,
                    Quota::Websockets,
                    limit as u64,
                    &format!("{n} WebSocket sessions are open; close one"),
                )
            })?;
        let permit = Arc::clone(&self.websockets)
            .try_acquire_owned()
            .map_err(|_| {
                self.metrics.websockets_refused.inc();
                Problem::unavailable(
                    "too-many-websockets",
                    "Too many WebSockets",
                    format!(
                        "the server has its {} WebSocket sessions open; retry later",
                        self.config.max_websockets
                    ),
                    1,
                )
            })?;
        Ok(WsSlot {
            _permit: permit,
            _quota: quota,
        })
    }

    /// `Ok` when `work` fits `--max-job-cost` ([`super::cost`]); else 422
    /// `cost-exceeded`, counted by route. Handlers ask before the work.
    pub fn afford(&self, work: super::cost::Work) -> Result<(), Problem> {
        super::cost::check(work, self.config.max_job_cost).map_err(|e| {
            self.metrics
                .cost_refused
                .with_label_values(&[e.route])
                .inc();
            Problem::from(*e)
        })
    }

    /// A place behind the compute gate, or 503 with `Retry-After`. Handlers
    /// that must wait for a workspace take it first, so that waiting for a
    /// hot rig's workspaces is bounded by the gate too (it queued to the
    /// request deadline before).
    pub fn admit(&self) -> Result<tokio::sync::OwnedSemaphorePermit, Problem> {
        Arc::clone(&self.compute).try_acquire_owned().map_err(|_| {
            self.metrics.overload.inc();
            Problem::unavailable(
                "overloaded",
                "Overloaded",
                "the server is at its compute limit; retry shortly",
                1,
            )
        })
    }

    /// [`AppState::compute`] with a place already taken by [`AppState::admit`].
    pub async fn compute_admitted<T: Send + 'static>(
        &self,
        permit: tokio::sync::OwnedSemaphorePermit,
        vertices: usize,
        job: impl FnOnce(&Cancel) -> T + Send + 'static,
    ) -> Result<T, Problem> {
        if vertices < INLINE_VERTICES {
            let out = job(&Cancel::never());
            drop(permit);
            return Ok(out);
        }
        if vertices != LONG_JOB
            && tokio::runtime::Handle::current().runtime_flavor()
                == tokio::runtime::RuntimeFlavor::MultiThread
        {
            let out = tokio::task::block_in_place(|| job(&Cancel::never()));
            drop(permit);
            return Ok(out);
        }
        let cancel = Cancel::new();
        let _stop = CancelOnDrop(cancel.clone());
        let running = self.metrics.jobs_running.clone();
        tokio::task::spawn_blocking(move || {
            running.inc();
            let out = job(&cancel);
            running.dec();
            drop(permit);
            out
        })
        .await
        .map_err(|e| Problem::internal("a compute job", e))
    }
}
