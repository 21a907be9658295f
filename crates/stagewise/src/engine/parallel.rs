//! Per-stage evaluation across threads.
//!
//! The stages are split into contiguous chunks, one per thread, each with its own model
//! workspace (created once). A stage's result depends only on its own inputs, so the results
//! are bit-identical for any number of threads.
//!
//! The workspaces are written at every substep of a continuous-time model, so two of them
//! must not share a cache line: each is created on the pool thread that will mostly use it
//! (the allocator then serves it from that thread's arena, away from the others' buffers), and
//! the slots holding them are padded to whole cache lines. Created side by side on the main
//! thread they shared lines, and on 2 threads Test Problem 1's derivatives (1000 substeps per
//! stage) ran 1.06-1.16x faster than on 1 instead of 1.8-2.0x (`stagewise bench`).

use rayon::prelude::*;

/// The chunking and the per-chunk workspaces.
pub(crate) struct Stages<W> {
    pool: Option<rayon::ThreadPool>,
    /// whether `for_each` uses the pool
    parallel: bool,
    /// the pool exists but whether to use it is still to be decided ([`Stages::decide`])
    undecided: bool,
    chunk: usize,
    workspaces: Vec<Padded<W>>,
}

/// Serial evaluations shorter than this stay serial: waking the pool's threads and joining
/// them costs 7-20 us (the 4x1 LQR's derivatives: 1.3 us on one thread at T = 20, 8-20 us
/// on two), and up to about 200 us when the other core is busy on this shared machine: the
/// pendulum's derivatives at T = 20 (310 us serial) ran 0.8-1.7x faster on two threads (in
/// five `stagewise bench --suite quick` runs), at T = 50 (750 us) 1.6-1.8x.
const MIN_PARALLEL_SECONDS: f64 = 500e-6;

/// Serial evaluation time per KB of a stage's derivative storage below which the stages stay
/// serial. Derivatives evaluated on another core are read by the sweep from that core's cache,
/// which slowed the iterations whose models are cheap per byte of output: one iLQR iteration
/// (derivatives, sweep, forward pass) on 1 against 2 threads took 20.8 against 21.7 ms on Test
/// Problem 3 (0.1 us per KB), 10.9 against 11.5 ms on Test Problem 4 (0.07 us per KB) and 19.1
/// against 21.3 ms on the 100x50 LQR, though the derivatives alone ran 1.1-1.2x faster; the
/// pendulum (120 us per KB) took 877 against 668 us and the cart-pole 1230 against 810 us.
const MIN_PARALLEL_SECONDS_PER_KB: f64 = 1e-6;

/// Whether evaluating `horizon` stages of `stage_bytes` of derivatives each, which took
/// `serial_seconds` on one thread, should run on several threads: it must take at least
/// [`MIN_PARALLEL_SECONDS`] and at least [`MIN_PARALLEL_SECONDS_PER_KB`] per KB it writes.
pub(crate) fn pays_off(serial_seconds: f64, horizon: usize, stage_bytes: usize) -> bool {
    let kb = (horizon * stage_bytes) as f64 / 1024.0;
    serial_seconds >= MIN_PARALLEL_SECONDS && serial_seconds >= MIN_PARALLEL_SECONDS_PER_KB * kb
}

/// A value alone on its cache lines (128 bytes: two lines, for the adjacent-line prefetcher).
#[repr(align(128))]
struct Padded<W>(W);

impl<W: Send> Stages<W> {
    /// `threads`: `Some(n)` for n; `None` for all available cores if [`Stages::decide`] finds
    /// that it pays off, else one (serial until then). `make(stages)` makes the workspace of
    /// the chunk `stages` (none without a pool: the serial evaluations use the caller's).
    pub(crate) fn new(
        threads: Option<usize>,
        horizon: usize,
        make: impl Fn(std::ops::Range<usize>) -> W + Sync,
    ) -> Result<Self, String> {
        let n = threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .clamp(1, horizon.max(1));
        let pool = if n > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| format!("cannot start {n} threads: {e}"))?,
            )
        } else {
            None
        };
        let chunk = horizon.div_ceil(n).max(1);
        let workspaces = match &pool {
            Some(pool) => pool.broadcast(|ctx| {
                let lo = (ctx.index() * chunk).min(horizon);
                Padded(make(lo..(lo + chunk).min(horizon)))
            }),
            None => Vec::new(),
        };
        let automatic = threads.is_none() && pool.is_some();
        Ok(Self {
            parallel: pool.is_some() && !automatic,
            undecided: automatic,
            pool,
            chunk,
            workspaces,
        })
    }

    /// The workspace that evaluates stage `t`: the chunk's one [`for_each`](Self::for_each)
    /// uses when parallel, else the caller's own (the serial evaluations').
    pub(crate) fn evaluating<'a>(&'a mut self, t: usize, own: &'a mut W) -> &'a mut W {
        if !self.parallel {
            return own;
        }
        let c = (t / self.chunk).min(self.workspaces.len() - 1);
        &mut self.workspaces[c].0
    }

    /// Whether the stages run on the calling thread alone.
    pub(crate) fn is_serial(&self) -> bool {
        !self.parallel
    }

    /// Whether the choice between one thread and the pool is still to be made.
    pub(crate) fn undecided(&self) -> bool {
        self.undecided
    }

    /// Makes the choice from a serial evaluation ([`pays_off`]); later calls change nothing.
    pub(crate) fn decide(&mut self, serial_seconds: f64, horizon: usize, stage_bytes: usize) {
        if self.undecided {
            self.undecided = false;
            self.parallel = pays_off(serial_seconds, horizon, stage_bytes);
        }
    }

    /// Runs `results[t] = f(t, &mut out[t], workspace)` for every stage t (`results` as long
    /// as `out`), each stage in the workspace that [`evaluating`](Self::evaluating) names
    /// (`own` when serial): a per-stage check (finiteness) runs while the stage's data is
    /// still in cache.
    pub(crate) fn for_each<T: Send, R: Send>(
        &mut self,
        out: &mut [T],
        results: &mut [R],
        own: &mut W,
        f: impl Fn(usize, &mut T, &mut W) -> R + Sync,
    ) {
        let chunk = self.chunk;
        match self.pool.as_ref().filter(|_| self.parallel) {
            None => {
                for (t, (o, r)) in out.iter_mut().zip(results.iter_mut()).enumerate() {
                    *r = f(t, o, own);
                }
            }
            Some(pool) => {
                let workspaces = &mut self.workspaces;
                pool.install(|| {
                    out.par_chunks_mut(chunk)
                        .zip(results.par_chunks_mut(chunk))
                        .zip(workspaces.par_iter_mut())
                        .enumerate()
                        .for_each(|(c, ((outs, rs), Padded(ws)))| {
                            for (i, (o, r)) in outs.iter_mut().zip(rs.iter_mut()).enumerate() {
                                *r = f(c * chunk + i, o, ws);
                            }
                        })
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::pays_off;

    // The measured cases of the constants' documentation (serial evaluation time, stages,
    // bytes of one stage's derivative storage as `StageDerivatives::bytes` gives them).
    #[test]
    fn parallel_evaluation_pays_off_for_models_expensive_per_byte_only() {
        // pendulum: 748 us for 50 stages of 128 bytes; Test Problem 1: 235 ms, 2500 x 56 bytes
        assert!(pays_off(748e-6, 50, 128));
        assert!(pays_off(0.235, 2500, 56));
        // Test Problem 3: 2.67 ms for 100 stages of 260 KB; 100x50 LQR 1.84 ms, 275 KB
        assert!(!pays_off(2.67e-3, 100, 260 * 1024));
        assert!(!pays_off(1.84e-3, 100, 275 * 1024));
        // 4x1 LQR: 6 us in all, too short whatever its size
        assert!(!pays_off(6e-6, 100, 368));
        // pendulum at T = 20 (310 us): too short to gain reliably
        assert!(!pays_off(310e-6, 20, 128));
        // the two limits
        assert!(pays_off(500e-6, 10, 1024) && !pays_off(499e-6, 10, 1024));
        assert!(pays_off(1.01e-3, 1000, 1024) && !pays_off(0.99e-3, 1000, 1024));
    }
}
