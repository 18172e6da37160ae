//! The relay: a replica making channel frames from the recipes another
//! replica's poster sent ([`crate::streams::Relay`], `--fanout nats://`).
//!
//! A recipe is decoded into a pooled workspace of the rig and rendered
//! by [`crate::pipeline::render`], the poster's own code, so the frame is
//! the poster's bit for bit (the same core, the same pose, the same `q16`
//! state). The work passes the compute gate like any frame: a replica at
//! its limit skips the frame for its viewers (latest wins) instead of
//! queueing it. It runs on the service's runtime, not the NATS link's.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Weak};

use bytes::{Bytes, BytesMut};

use super::state::{AppState, Inner};
use super::tenant::{RigRef, Tenant};
use crate::pipeline::{FrameSpec, render};
use crate::streams::{ChannelKey, Relay};
use crate::wire::recipe;

/// The service's [`Relay`]. Holds the state weakly: the state holds the
/// fan-out that holds the relay.
pub struct ServiceRelay {
    state: Weak<Inner>,
    runtime: tokio::runtime::Handle,
}

impl ServiceRelay {
    /// A relay for `state`, rendering on the current runtime.
    pub fn new(state: &AppState) -> Arc<Self> {
        Arc::new(Self {
            state: Arc::downgrade(&state.0),
            runtime: tokio::runtime::Handle::current(),
        })
    }
}

/// Why a recipe made no frame.
enum Skip {
    /// The rig is gone here (deleted) or cannot be loaded.
    NoRig,
    /// The compute gate is full: latest wins, the next recipe will do.
    Overloaded,
    /// Not a recipe for this rig's skeleton, or it did not deform.
    BadRecipe,
}

/// The frame of recipe `bytes` for rig `rig`, made on this replica.
async fn make(s: &AppState, key: &ChannelKey, bytes: Bytes) -> Result<Bytes, Skip> {
    // Only a rig this replica has: one a viewer here is watching, as the
    // tenant the channel is of.
    let tenant = Tenant::parse(&key.tenant).map_err(|_| Skip::NoRig)?;
    let rig = RigRef::new(tenant, &key.rig).map_err(|_| Skip::NoRig)?;
    let (_, loaded) = s.loaded(&rig).await.map_err(|_| Skip::NoRig)?;
    let permit = s.admit().map_err(|_| Skip::Overloaded)?;
    let mut ws = loaded.pool.checkout().await;
    let options = s.deform_options();
    let cost = loaded.rig.mesh.vertex_count();
    s.compute_admitted(permit, cost, move |_| {
        let ws = &mut *ws;
        // The recipe is the pose source: it writes the workspace's pose.
        let head = recipe::decode(&bytes, &mut ws.pose).ok_or(Skip::BadRecipe)?;
        let spec = FrameSpec {
            seq: head.seq,
            method: head.method,
            normals: head.normals,
            encoding: head.encoding,
            bounds: head.bounds,
            options,
        };
        let mut hint = head.hint;
        render(
            &loaded.rig,
            &loaded.binding(),
            ws,
            &spec,
            &mut hint,
            BytesMut::new(),
        )
        .map(|(frame, _)| frame)
        .map_err(|_| Skip::BadRecipe)
    })
    .await
    .map_err(|_| Skip::Overloaded)?
}

impl Relay for ServiceRelay {
    fn render(
        &self,
        key: &ChannelKey,
        bytes: Bytes,
    ) -> Pin<Box<dyn Future<Output = Option<Bytes>> + Send>> {
        let Some(inner) = self.state.upgrade() else {
            return Box::pin(std::future::ready(None));
        };
        let s = AppState(inner);
        let key = key.clone();
        let job = self.runtime.spawn(async move {
            let out = make(&s, &key, bytes).await;
            let rig = &key.rig;
            let skipped = |reason: &str| {
                s.metrics.relay_skipped.with_label_values(&[reason]).inc();
                tracing::debug!(rig = %rig, reason, "a recipe from another replica made no frame");
                None
            };
            match out {
                Ok(frame) => {
                    s.metrics.frames.with_label_values(&["relay"]).inc();
                    Some(frame)
                }
                Err(Skip::NoRig) => skipped("no-rig"),
                Err(Skip::Overloaded) => skipped("overloaded"),
                Err(Skip::BadRecipe) => skipped("bad-recipe"),
            }
        });
        Box::pin(async move { job.await.ok().flatten() })
    }
}
