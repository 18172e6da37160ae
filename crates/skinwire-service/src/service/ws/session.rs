//! What every WebSocket session shares: its message limits, the channel it
//! names, a gauge held while it lives and how an error reads as a message.

use std::time::Duration;

// The stream clocks read tokio's clock: the same as std's in the service,
// and one that tests can pause and advance (see the tests below).

use crate::service::problem::Problem;
use crate::service::request::ChannelQuery;
use crate::service::socket::{Limits, Out};
use crate::service::state::AppState;
use crate::service::tenant::RigRef;
use crate::streams::{ChannelKey, valid_channel_name};

/// A viewer that accepts nothing for this long is closed.
pub const VIEWER_SEND_TIMEOUT: Duration = Duration::from_secs(30);

pub(super) fn limits(s: &AppState) -> Limits {
    Limits {
        max_message: s.config.ws_max_message,
        max_frame: s.config.ws_max_frame,
    }
}

pub(super) fn channel(
    q: &ChannelQuery,
    rig: &RigRef,
    required: bool,
) -> Result<Option<ChannelKey>, Problem> {
    match q.get("channel") {
        Some(name) if valid_channel_name(name) => Ok(Some(ChannelKey {
            tenant: rig.tenant.as_str().to_owned(),
            rig: rig.id.clone(),
            name: name.clone(),
        })),
        Some(name) => Err(Problem::bad_request(format!(
            "channel {name:?} must be 1 to 64 letters, digits, '-', '_' or '.'"
        ))),
        None if required => Err(Problem::bad_request("give ?channel=NAME")),
        None => Ok(None),
    }
}

/// Counts a session in a gauge for as long as it lives, unwinding included,
/// so that a panic cannot leave the gauge high.
pub(super) struct GaugeGuard(prometheus::IntGauge);

impl GaugeGuard {
    pub(super) fn new(g: &prometheus::IntGauge) -> Self {
        g.inc();
        Self(g.clone())
    }
}

impl Drop for GaugeGuard {
    fn drop(&mut self) {
        self.0.dec();
    }
}

pub(super) fn error_message(p: &Problem) -> Out {
    error_reply(p, None)
}

/// An error message; with `id`, the answer to the message that sent it
/// (a raycast), so a client that does not wait can tell which failed.
pub(super) fn error_reply(p: &Problem, id: Option<u32>) -> Out {
    // A stream has no response for the HTTP middleware to log a 500 from.
    if let Some(cause) = &p.cause {
        tracing::error!(%cause, "internal error on a stream");
    }
    let mut m = serde_json::json!({"type": "error", "problem": p});
    if let Some(id) = id {
        m["id"] = id.into();
    }
    Out::Text(m.to_string())
}
