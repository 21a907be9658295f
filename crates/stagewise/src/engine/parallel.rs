//! Per-stage evaluation across threads.
//!
//! The stages are split into contiguous chunks, one per thread, each with its own model
//! workspace (created once). A stage's result depends only on its own inputs, so the results
//! are bit-identical for any number of threads.

use rayon::prelude::*;

/// The chunking and the per-chunk workspaces.
pub(crate) struct Stages<W> {
    pool: Option<rayon::ThreadPool>,
    chunk: usize,
    workspaces: Vec<W>,
}

impl<W: Send> Stages<W> {
    /// `threads`: `None` for all available cores, `Some(n)` for n.
    pub(crate) fn new(
        threads: Option<usize>,
        horizon: usize,
        make: impl Fn() -> W,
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
        Ok(Self {
            pool,
            chunk,
            workspaces: (0..n).map(|_| make()).collect(),
        })
    }

    /// Runs `results[t] = f(t, &mut out[t], workspace)` for every stage t (`results` as long
    /// as `out`): a per-stage check (finiteness) runs while the stage's data is still in cache.
    pub(crate) fn for_each<T: Send, R: Send>(
        &mut self,
        out: &mut [T],
        results: &mut [R],
        f: impl Fn(usize, &mut T, &mut W) -> R + Sync,
    ) {
        let chunk = self.chunk;
        match &self.pool {
            None => {
                let ws = &mut self.workspaces[0];
                for (t, (o, r)) in out.iter_mut().zip(results.iter_mut()).enumerate() {
                    *r = f(t, o, ws);
                }
            }
            Some(pool) => {
                let workspaces = &mut self.workspaces;
                pool.install(|| {
                    out.par_chunks_mut(chunk)
                        .zip(results.par_chunks_mut(chunk))
                        .zip(workspaces.par_iter_mut())
                        .enumerate()
                        .for_each(|(c, ((outs, rs), ws))| {
                            for (i, (o, r)) in outs.iter_mut().zip(rs.iter_mut()).enumerate() {
                                *r = f(c * chunk + i, o, ws);
                            }
                        })
                });
            }
        }
    }
}
