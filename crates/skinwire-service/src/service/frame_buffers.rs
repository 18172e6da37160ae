//! Frame-buffer recycling for streams: pure, so it is tested apart from
//! the sockets.

use bytes::{Bytes, BytesMut};

/// One stream's frame buffers. A frame leaves as `Bytes` (to the writer
/// task, and to a channel's viewers); its allocation is written again once
/// every clone is dropped, so a steady stream neither allocates nor zeroes
/// 1.2 MB per frame of a 100k-vertex rig.
#[derive(Default)]
pub struct FrameBuffers {
    sent: Vec<Bytes>,
}

impl FrameBuffers {
    /// Buffers kept per stream: the frame being computed, the one being
    /// sent and the writer queue's four. Past that, a frame still held
    /// (by a slow viewer) is let go and a new buffer allocated.
    pub const KEEP: usize = 6;

    /// A buffer no one else holds, or a new empty one.
    pub fn take(&mut self) -> BytesMut {
        if let Some(i) = self.sent.iter().position(Bytes::is_unique) {
            match self.sent.swap_remove(i).try_into_mut() {
                Ok(buf) => return buf,
                Err(still_shared) => self.sent.push(still_shared),
            }
        }
        BytesMut::new()
    }

    /// Remembers a sent frame, to write into again once it is free.
    pub fn keep(&mut self, frame: &Bytes) {
        if self.sent.len() >= Self::KEEP {
            self.sent.remove(0);
        }
        self.sent.push(frame.clone());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A buffer comes back once every clone of its frame is dropped, with
    /// its capacity, and not before; past `KEEP` frames the oldest is let go.
    #[test]
    fn a_frame_buffer_is_written_again_once_no_one_holds_it() {
        let mut fb = FrameBuffers::default();
        let mut first = fb.take();
        assert_eq!(first.capacity(), 0, "nothing to reuse yet");
        first.extend_from_slice(&[7u8; 4096]);
        let frame = first.freeze();
        let ptr = frame.as_ptr();
        let viewer = frame.clone();
        fb.keep(&frame);
        drop(frame);
        // A viewer still holds it: a new buffer.
        let other = fb.take();
        assert_ne!(other.as_ptr(), ptr);
        assert_eq!(other.capacity(), 0);
        drop(viewer);
        // Now no one does: the same allocation, whole.
        let again = fb.take();
        assert_eq!(again.as_ptr(), ptr);
        assert!(again.capacity() >= 4096);
        // KEEP + 1 frames held elsewhere: the first is forgotten.
        let held: Vec<Bytes> = (0..=FrameBuffers::KEEP)
            .map(|i| {
                let f = Bytes::from(vec![i as u8; 64]);
                fb.keep(&f);
                f
            })
            .collect();
        let first_ptr = held[0].as_ptr();
        drop(held);
        let mut seen = Vec::new();
        for _ in 0..FrameBuffers::KEEP {
            seen.push(fb.take().as_ptr());
        }
        assert!(!seen.contains(&first_ptr), "the oldest was kept past KEEP");
        assert_eq!(fb.take().capacity(), 0, "all kept buffers were handed out");
    }
}
