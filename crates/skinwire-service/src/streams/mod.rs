//! Stream fan-out: a poster's frames reach every viewer of its channel.
//!
//! Behind a small trait so that replicas can later share channels through
//! a distributed engine; the default is in-process. Delivery is
//! **latest-value-wins**: a channel holds only its newest frame, so a slow
//! viewer skips frames instead of queueing them, never slows the poster or
//! other viewers, and memory per channel is one frame.

mod channels;
mod nats;

pub use channels::{
    ChannelKey, ChannelLimits, FanOut, FanOutError, InProcess, Latest, Relay, valid_channel_name,
};
pub use nats::{NatsFanOut, header_block_len as nats_header_block_len};
