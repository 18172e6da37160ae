//! Compact deltas: the morph pass reads its deltas as 16-bit integers with
//! one scale per block of [`BLOCK`] deltas, where that is exact to within
//! [`DELTA_TOLERANCE`], and as the f32 deltas elsewhere.
//!
//! **Why.** A frame with many active targets is bound by reading their
//! deltas, not by the arithmetic: 52 face targets of 5,000 vertices are
//! 3.1 MB of f32 positions a frame, which no cache below the last level
//! holds once the skinning pass has streamed the mesh through it. Half the
//! bytes is close to half the time.
//!
//! **Exactness.** A block is compact only when rounding to its step moves
//! no component by more than the tolerance: the tolerance times the bind
//! bounding box's diagonal for positions, the tolerance itself for
//! normals (unit vectors), checked on the rounded values themselves. A
//! block of large deltas (a shape that moves a small mesh by its own size)
//! stays f32, so such a target is morphed as exactly as before. A block
//! whose deltas are all zero (the positions of a target that moves only
//! normals, or long stretches of explicit zeros) is skipped. The f32 deltas stay the rig's own: export,
//! subdivision and `MorphTargets::deltas` read them, never these.

/// Deltas per block (one scale each).
pub(crate) const BLOCK: usize = 512;

/// The largest error a compact block may add to one component of one
/// delta, over the bind bounding box's diagonal (positions) or absolute
/// (normals): 1e-6, a hundredth of the Khronos-sample tolerance this
/// project tests against (1e-5) and two orders finer than a 0.1 mm
/// tolerance on a human-sized rig.
pub const DELTA_TOLERANCE: f32 = 1e-6;

/// How a block of deltas is stored for the frame (`Blocks::kinds`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum BlockKind {
    /// Every delta zero: the block adds nothing.
    Zero,
    /// 16-bit values times this step.
    Compact(f32),
    /// The f32 deltas (the step would round past the tolerance).
    Exact,
}

/// One delta array (positions or normals) in compact form, index for index.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct CompactDeltas {
    /// Per block, its kind.
    pub(crate) kinds: Vec<BlockKind>,
    /// The 16-bit values, one per delta (zero in blocks not `Compact`).
    pub(crate) values: Vec<[i16; 3]>,
}

impl CompactDeltas {
    /// The compact form of `deltas`, each block compact where its step's
    /// rounding (half a step) is within `tolerance`.
    pub(crate) fn new(deltas: &[[f32; 3]], tolerance: f32) -> Self {
        let mut out = Self {
            kinds: Vec::with_capacity(deltas.len().div_ceil(BLOCK)),
            values: vec![[0; 3]; deltas.len()],
        };
        for (b, block) in deltas.chunks(BLOCK).enumerate() {
            debug_assert!(
                block.iter().flatten().all(|c| c.is_finite()),
                "deltas are checked finite"
            );
            let max = block.iter().flatten().fold(0f32, |m, c| m.max(c.abs()));
            let step = max / i16::MAX as f32;
            let at = b * BLOCK;
            let kind = if max == 0.0 {
                BlockKind::Zero
            } else if step.is_normal() && step * 0.5 <= tolerance {
                let values = &mut out.values[at..at + block.len()];
                for (q, d) in values.iter_mut().zip(block) {
                    // |d| ≤ max, so the quotient is within ±32767.
                    *q = d.map(|c| (c / step).round() as i16);
                }
                // The bound as met, not as planned: rounding the quotient
                // can add a little to half a step.
                let worst = values
                    .iter()
                    .zip(block)
                    .flat_map(|(q, d)| (0..3).map(move |k| (q[k] as f32 * step - d[k]).abs()));
                if worst.fold(0f32, f32::max) <= tolerance {
                    BlockKind::Compact(step)
                } else {
                    values.fill([0; 3]);
                    BlockKind::Exact
                }
            } else {
                BlockKind::Exact
            };
            out.kinds.push(kind);
        }
        out
    }

    /// The blocks a run's deltas `from..to` cross, each as its kind and
    /// its own part of the run.
    pub(crate) fn parts(
        &self,
        from: usize,
        to: usize,
    ) -> impl Iterator<Item = (BlockKind, usize, usize)> + '_ {
        let mut at = from;
        std::iter::from_fn(move || {
            if at >= to {
                return None;
            }
            let b = at / BLOCK;
            let end = ((b + 1) * BLOCK).min(to);
            let part = (self.kinds[b], at, end);
            at = end;
            Some(part)
        })
    }

    /// Bytes held, for memory accounting.
    pub(crate) fn heap_bytes(&self) -> usize {
        self.values.capacity() * 6 + self.kinds.capacity() * std::mem::size_of::<BlockKind>()
    }
}

/// The diagonal of the bounding box of `positions` (0 for none, and for
/// a box too large for f32: then no block is compact).
pub(crate) fn diagonal(positions: &[[f32; 3]]) -> f32 {
    let Some(first) = positions.first() else {
        return 0.0;
    };
    let (mut lo, mut hi) = (*first, *first);
    for p in positions {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
        }
    }
    let d: f64 = (0..3).map(|c| (hi[c] as f64 - lo[c] as f64).powi(2)).sum();
    let d = d.sqrt() as f32;
    if d.is_finite() { d } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_compact_only_within_the_tolerance() {
        // Block 0: small deltas (compact), block 1: zeros, block 2: one
        // delta too large for the tolerance (exact), then a short tail.
        let mut deltas = vec![[0.0f32; 3]; 3 * BLOCK + 5];
        for (i, d) in deltas[..BLOCK].iter_mut().enumerate() {
            *d = [0.01 * (i as f32 / BLOCK as f32), -0.004, 0.0];
        }
        deltas[2 * BLOCK + 3] = [1.0, 0.0, 0.0];
        deltas[3 * BLOCK + 1] = [0.0, 1e-3, 0.0];
        let c = CompactDeltas::new(&deltas, 1e-6);
        let step = 0.01 * (BLOCK - 1) as f32 / BLOCK as f32 / 32767.0;
        assert_eq!(c.kinds.len(), 4);
        assert!(matches!(c.kinds[0], BlockKind::Compact(s) if (s - step).abs() < 1e-12));
        assert_eq!(c.kinds[1], BlockKind::Zero);
        assert_eq!(c.kinds[2], BlockKind::Exact);
        assert!(matches!(c.kinds[3], BlockKind::Compact(_)));
        for (b, kind) in c.kinds.iter().enumerate() {
            let BlockKind::Compact(s) = *kind else {
                continue;
            };
            let end = ((b + 1) * BLOCK).min(deltas.len());
            let pairs = c.values[b * BLOCK..end].iter().zip(&deltas[b * BLOCK..end]);
            for (i, (q, d)) in pairs.enumerate() {
                for (k, (&q, &d)) in q.iter().zip(d).enumerate() {
                    let err = (q as f32 * s - d).abs();
                    assert!(err <= 0.5 * s * 1.0001, "delta {i}.{k}: off by {err}");
                    assert!(err <= 1e-6, "delta {i}.{k}: off by {err}");
                }
            }
        }
        let parts: Vec<_> = c.parts(BLOCK - 2, 2 * BLOCK + 1).collect();
        assert_eq!(
            parts.iter().map(|p| (p.1, p.2)).collect::<Vec<_>>(),
            vec![
                (BLOCK - 2, BLOCK),
                (BLOCK, 2 * BLOCK),
                (2 * BLOCK, 2 * BLOCK + 1)
            ]
        );
        assert_eq!(
            diagonal(&[[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [1.0, 1.0, 12.0]]),
            13.0
        );
    }
}
