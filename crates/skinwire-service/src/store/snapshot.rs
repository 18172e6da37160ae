//! Listing a JetStream bucket as it is when the listing begins.
//!
//! The client's own listings (`kv::Store::keys`, `ObjectStore::list`) end on
//! the entry after which nothing is pending. While other replicas write,
//! entries keep arriving and that moment may never come: a replica starting
//! beside one taking ~100 uploads/s listed for as long as the uploads went
//! on, and was not ready for all that time. While entries are removed, the
//! pending count the listing was started with goes stale and the entry it
//! waits for never comes at all. Here a listing ends at the stream's last
//! sequence taken before it starts, with a pause of [`LIST_IDLE`] without an
//! entry as the last resort for the second case.

use async_nats::jetstream::{self, consumer::DeliverPolicy};
use futures_util::StreamExt;

use crate::nats::NatsError;

/// How long a listing may go without an entry before it is taken as
/// complete. Entries of a listing arrive back to back; this only ends one
/// whose last entry was removed while it ran.
pub const LIST_IDLE: std::time::Duration = std::time::Duration::from_secs(2);

/// One subject's last message, as listed.
pub struct Listed {
    /// The subject.
    pub subject: String,
    /// Its headers, if any.
    pub headers: Option<async_nats::HeaderMap>,
    /// Its payload (empty when listed with `headers_only`).
    pub payload: bytes::Bytes,
}

fn op_error(op: &'static str, e: impl std::fmt::Display) -> NatsError {
    NatsError::Op {
        op,
        detail: e.to_string(),
    }
}

/// The last message of every subject under `filter` in the stream named
/// `stream`, as of its last sequence before the listing starts;
/// `headers_only` leaves the payloads on the server.
pub async fn last_per_subject(
    client: &async_nats::Client,
    js: &jetstream::Context,
    stream: &str,
    filter: String,
    headers_only: bool,
    op: &'static str,
) -> Result<Vec<Listed>, NatsError> {
    let stream = js.get_stream(stream).await.map_err(|e| op_error(op, e))?;
    let last = stream
        .get_info()
        .await
        .map_err(|e| op_error(op, e))?
        .state
        .last_sequence;
    if last == 0 {
        return Ok(Vec::new());
    }
    let consumer = stream
        .create_consumer(jetstream::consumer::push::OrderedConfig {
            deliver_subject: client.new_inbox(),
            description: Some("skinwire listing".into()),
            filter_subject: filter,
            headers_only,
            replay_policy: jetstream::consumer::ReplayPolicy::Instant,
            deliver_policy: DeliverPolicy::LastPerSubject,
            ..Default::default()
        })
        .await
        .map_err(|e| op_error(op, e))?;
    if consumer.cached_info().num_pending == 0 {
        return Ok(Vec::new());
    }
    let mut messages = consumer.messages().await.map_err(|e| op_error(op, e))?;
    let mut out = Vec::new();
    loop {
        let message = match tokio::time::timeout(LIST_IDLE, messages.next()).await {
            Ok(Some(m)) => m.map_err(|e| op_error(op, e))?,
            Ok(None) => return Ok(out),
            Err(_) => {
                tracing::debug!(
                    entries = out.len(),
                    "a listing stalled (entries removed while it ran); taking it as complete"
                );
                return Ok(out);
            }
        };
        let (sequence, pending) = {
            let info = message.info().map_err(|e| op_error(op, e))?;
            (info.stream_sequence, info.pending)
        };
        if sequence > last {
            // Written after the listing began.
            return Ok(out);
        }
        let message = message.split().0;
        out.push(Listed {
            subject: message.subject.to_string(),
            headers: message.headers,
            payload: message.payload,
        });
        if sequence == last || pending == 0 {
            return Ok(out);
        }
    }
}

/// Whether a key-value entry's headers mark a delete or a purge.
pub fn is_removal(headers: Option<&async_nats::HeaderMap>) -> bool {
    headers.is_some_and(|h| {
        h.get("KV-Operation")
            .is_some_and(|op| matches!(op.as_str(), "DEL" | "PURGE"))
            || h.get("Nats-Marker-Reason").is_some()
    })
}
