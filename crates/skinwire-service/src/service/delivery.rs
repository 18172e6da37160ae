//! What one viewer receives per second: the figures behind the
//! `skinwire_viewer_frames_per_second` and `…_bytes_per_second` histograms.
//!
//! Viewers get latest-value-wins delivery, so a viewer on a slow link gets
//! fewer frames rather than late ones; these rates say how many it got. A
//! window closes once a second has passed; a window in which the channel
//! offered the viewer nothing (an idle poster) says nothing about the
//! viewer's link and is dropped, not counted as 0 frames/s.

use std::time::{Duration, Instant};

/// The length of a measuring window.
pub const WINDOW: Duration = Duration::from_secs(1);

/// One viewer's deliveries since its window opened.
#[derive(Debug, Clone)]
pub struct DeliveryWindow {
    opened: Instant,
    offered: u64,
    frames: u64,
    bytes: u64,
}

/// A closed window's rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeliveryRate {
    /// Frames sent per second.
    pub frames_per_s: f64,
    /// Bytes sent per second.
    pub bytes_per_s: f64,
}

impl DeliveryWindow {
    /// A window opened at `now`.
    pub fn new(now: Instant) -> Self {
        Self {
            opened: now,
            offered: 0,
            frames: 0,
            bytes: 0,
        }
    }

    /// The channel had a new frame for this viewer (sent or skipped).
    pub fn offered(&mut self) {
        self.offered += 1;
    }

    /// A frame of `bytes` went out on the viewer's socket.
    pub fn sent(&mut self, bytes: usize) {
        self.frames += 1;
        self.bytes += bytes as u64;
    }

    /// The window's rates once [`WINDOW`] has passed at `now` (and a new
    /// window opened), if the channel offered anything in it.
    pub fn close(&mut self, now: Instant) -> Option<DeliveryRate> {
        let elapsed = now.saturating_duration_since(self.opened);
        if elapsed < WINDOW {
            return None;
        }
        let window = std::mem::replace(self, Self::new(now));
        let secs = elapsed.as_secs_f64();
        (window.offered > 0 || window.frames > 0).then(|| DeliveryRate {
            frames_per_s: window.frames as f64 / secs,
            bytes_per_s: window.bytes as f64 / secs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_reports_its_rates_once_a_second_has_passed() {
        let t0 = Instant::now();
        let mut w = DeliveryWindow::new(t0);
        for _ in 0..30 {
            w.offered();
            w.sent(1000);
        }
        assert_eq!(w.close(t0 + Duration::from_millis(999)), None);
        let r = w.close(t0 + Duration::from_millis(1500)).unwrap();
        assert!((r.frames_per_s - 20.0).abs() < 1e-9, "{r:?}");
        assert!((r.bytes_per_s - 20_000.0).abs() < 1e-6, "{r:?}");
        // The next window starts empty at the close.
        w.offered();
        let r = w.close(t0 + Duration::from_millis(2500)).unwrap();
        assert_eq!(r.frames_per_s, 0.0, "offered one, sent none");
    }

    #[test]
    fn an_idle_channel_says_nothing_and_a_skipping_viewer_counts_what_it_got() {
        let t0 = Instant::now();
        let mut w = DeliveryWindow::new(t0);
        assert_eq!(w.close(t0 + Duration::from_secs(5)), None, "idle");
        // 60 offered, 15 sent (a slow link skipping three in four).
        for i in 0..60 {
            w.offered();
            if i % 4 == 0 {
                w.sent(600_000);
            }
        }
        let r = w.close(t0 + Duration::from_secs(7)).unwrap();
        assert!((r.frames_per_s - 7.5).abs() < 1e-9, "{r:?}");
        assert!((r.bytes_per_s - 4_500_000.0).abs() < 1e-3, "{r:?}");
    }
}
