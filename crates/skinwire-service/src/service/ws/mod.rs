//! WebSocket pose streams and viewer channels: the two routes' sessions.
//!
//! - [`stream`] (`GET /v1/rigs/{id}/stream`): a client posts poses,
//!   keyframes or plays clips and gets frames back (and publishes them to a
//!   channel).
//! - [`watch`] (`GET /v1/rigs/{id}/watch`): a viewer of a channel.
//! - `playback`: a stream's playback mode (a clip or clip layers) and its
//!   crossfades.
//! - `queries`: what a stream answers about its frames (a `raycast`
//!   message, `?joint_bounds=true`).
//! - [`membership`]: a poster's or viewer's place on a channel.
//! - [`session`]: what both kinds of session share (limits, gauges, error
//!   messages, the channel query).
//!
//! Frames are made by [`crate::pipeline`]; this module only moves them.

pub mod membership;
mod playback;
mod queries;
pub mod session;
pub mod stream;
pub mod watch;

pub use membership::Member;
pub use session::VIEWER_SEND_TIMEOUT;
pub use stream::stream;
pub use watch::watch;
