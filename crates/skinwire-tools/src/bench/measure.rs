//! What the bench's row families share: how a row is timed (rounds of
//! bursts), the memcpy baseline and the agreement checks against the
//! scalar reference.

use std::time::{Duration, Instant};

use glam::Vec3;
use rayon::prelude::*;

/// Bursts per row: the rows take turns, so a slow spell of the shared
/// machine is spread over every row instead of landing on one.
pub(super) const ROUNDS: u32 = 3;

/// One burst of a row: one untimed call (so its data is as warm as in
/// steady use), then timed calls, at least three and for at least `burst`,
/// each call's seconds pushed to `samples`.
pub(super) fn time_burst<E>(
    burst: Duration,
    samples: &mut Vec<f64>,
    mut once: impl FnMut() -> Result<(), E>,
) -> Result<(), E> {
    once()?;
    let start = Instant::now();
    let mut k = 0;
    while k < 3 || start.elapsed() < burst {
        let t = Instant::now();
        once()?;
        samples.push(t.elapsed().as_secs_f64());
        k += 1;
    }
    Ok(())
}

pub(crate) fn max_rel_error(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    let diag = crate::skin::reference::bbox_diagonal(b).max(1e-12) as f64;
    a.iter()
        .zip(b)
        .map(|(p, q)| Vec3::from_array(*p).distance(Vec3::from_array(*q)) as f64)
        .fold(0.0, f64::max)
        / diag
}

/// The largest distance between matching unit normals (0 without normals).
/// Normals are directions, so the error is absolute, not over a diagonal.
pub(crate) fn max_normal_error(a: Option<&[[f32; 3]]>, b: Option<&[[f32; 3]]>) -> f64 {
    match (a, b) {
        (Some(a), Some(b)) => a
            .iter()
            .zip(b)
            .map(|(p, q)| Vec3::from_array(*p).distance(Vec3::from_array(*q)) as f64)
            .fold(0.0, f64::max),
        (None, None) => 0.0,
        _ => f64::INFINITY,
    }
}

/// Largest normal error a fast path may show against the reference (unit
/// vectors, 0.06°). The kernels reorder the cofactor arithmetic and use
/// FMA, and uniform random weights over four random joints make nearly
/// singular blended matrices whose cofactor direction amplifies rounding:
/// the grouped path showed 1.6e-4 on the 1M `random` mesh, LBS-4. A wrong
/// kernel is off by far more (an unchanged bind normal: about 1).
pub const NORMAL_AGREEMENT: f64 = 1e-3;

/// The memcpy baseline: `src` into `dst`, on one thread or in 1 MiB
/// chunks across the pool.
pub(crate) fn copy_bytes(threads: usize, src: &[u8], dst: &mut [u8]) {
    if threads == 1 {
        dst.copy_from_slice(src);
    } else {
        dst.par_chunks_mut(1 << 20)
            .zip(src.par_chunks(1 << 20))
            .for_each(|(d, s)| d.copy_from_slice(s));
    }
    std::hint::black_box(dst);
}

/// A pool of `threads` threads for a row family, and the core's threading
/// for it (one thread: the calling thread only).
pub(super) fn pool_of(threads: usize) -> Result<(rayon::ThreadPool, crate::skin::Threads), String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    let mode = if threads == 1 {
        crate::skin::Threads::Single
    } else {
        crate::skin::Threads::Auto
    };
    Ok((pool, mode))
}

/// The median of `samples` (sorted in place).
pub(super) fn median(samples: &mut [f64]) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}
