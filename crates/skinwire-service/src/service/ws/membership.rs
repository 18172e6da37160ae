//! A poster's or viewer's membership of a channel: joined with the tenant's
//! channel quota, left when dropped.

// The stream clocks read tokio's clock: the same as std's in the service,
// and one that tests can pause and advance (see the tests below).

use crate::service::problem::Problem;
use crate::service::state::AppState;
use crate::service::tenant::{LiveQuota, Quota, RigRef, quota_problem};
use crate::streams::ChannelKey;

/// (dropping it, unwinding included) lets the last one out free the channel.
pub struct Member {
    s: AppState,
    /// The channel.
    pub(super) key: ChannelKey,
    /// A viewer's receiver of the channel's latest frame.
    pub(super) rx: Option<tokio::sync::watch::Receiver<crate::streams::Latest>>,
    /// A poster's place in its tenant's channel quota.
    _quota: Option<crate::service::tenant::Held>,
}

impl Member {
    /// A poster joining `key`, within its tenant's channel quota.
    pub(super) fn poster(s: &AppState, rig: &RigRef, key: ChannelKey) -> Result<Self, Problem> {
        let limit = s.config.quotas.channels;
        let quota = s
            .usage
            .take(&rig.tenant, LiveQuota::Channels, limit)
            .map_err(|n| {
                quota_problem(
                    &s.metrics,
                    &rig.tenant,
                    Quota::Channels,
                    limit as u64,
                    &format!("it posts on {n} channels; stop one"),
                )
            })?;
        s.fanout.join(&key)?;
        Ok(Self {
            s: s.clone(),
            key,
            rx: None,
            _quota: Some(quota),
        })
    }

    /// A viewer joining `key`.
    pub(super) fn viewer(s: &AppState, key: ChannelKey) -> Result<Self, Problem> {
        let rx = s.fanout.subscribe(&key)?;
        Ok(Self {
            s: s.clone(),
            key,
            rx: Some(rx),
            _quota: None,
        })
    }
}

impl Drop for Member {
    fn drop(&mut self) {
        let poster = self.rx.take().is_none();
        self.s.fanout.leave(&self.key, poster);
    }
}
