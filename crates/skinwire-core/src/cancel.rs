//! Stopping a long computation from outside.
//!
//! Subdivision, curvature, the quality metrics and refinement can take
//! seconds on a large mesh. A caller that no longer wants the answer (a
//! request past its deadline, a client that went away) sets the flag of a
//! [`Cancel`]; the computation looks at it between bounded pieces of work
//! ([`CHECK_EVERY`] elements at most) and returns [`Cancelled`]. The core
//! never reads a clock: when to give up is the caller's decision.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Elements (triangles, vertices, pairs) a loop may process between two
/// looks at the flag: about a millisecond of the slowest per-element work
/// here, so a cancelled job stops well within 100 ms.
pub const CHECK_EVERY: usize = 4096;

/// A computation was stopped before it finished.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "the computation was cancelled before it finished (its request's deadline passed, or its client went away)"
)]
pub struct Cancelled;

/// A flag a computation checks; cloning shares it. The default is never
/// set.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Option<Arc<AtomicBool>>);

impl Cancel {
    /// A token that is never cancelled (the CLI, the bench, tests).
    pub const fn never() -> Self {
        Self(None)
    }

    /// A token that [`Cancel::cancel`] on any clone stops.
    pub fn new() -> Self {
        Self(Some(Arc::new(AtomicBool::new(false))))
    }

    /// Stops every computation checking this token (or a clone).
    pub fn cancel(&self) {
        if let Some(f) = &self.0 {
            f.store(true, Ordering::Relaxed);
        }
    }

    /// Whether [`Cancel::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.as_ref().is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// `Err(Cancelled)` once cancelled.
    pub fn check(&self) -> Result<(), Cancelled> {
        if self.is_cancelled() {
            Err(Cancelled)
        } else {
            Ok(())
        }
    }

    /// [`Cancel::check`] on every [`CHECK_EVERY`]-th element `i`: the
    /// check inside a loop over elements.
    #[inline]
    pub fn every(&self, i: usize) -> Result<(), Cancelled> {
        if i.is_multiple_of(CHECK_EVERY) {
            self.check()
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clone_sees_the_cancel() {
        let c = Cancel::new();
        let seen = c.clone();
        assert!(seen.check().is_ok());
        c.cancel();
        assert_eq!(seen.check(), Err(Cancelled));
        assert_eq!(seen.every(0), Err(Cancelled));
        assert_eq!(
            seen.every(1),
            Ok(()),
            "only every CHECK_EVERY-th element looks"
        );
        let never = Cancel::never();
        never.cancel();
        assert!(never.check().is_ok());
    }
}
