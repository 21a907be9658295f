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
    chunk: usize,
    workspaces: Vec<Padded<W>>,
}

/// A value alone on its cache lines (128 bytes: two lines, for the adjacent-line prefetcher).
#[repr(align(128))]
struct Padded<W>(W);

impl<W: Send> Stages<W> {
    /// `threads`: `None` for all available cores, `Some(n)` for n.
    pub(crate) fn new(
        threads: Option<usize>,
        horizon: usize,
        make: impl Fn() -> W + Sync,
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
            Some(pool) => pool.broadcast(|_| Padded(make())),
            None => vec![Padded(make())],
        };
        Ok(Self {
            pool,
            chunk,
            workspaces,
        })
    }

    /// Whether the stages run on the calling thread alone.
    pub(crate) fn is_serial(&self) -> bool {
        self.pool.is_none()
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
                let ws = &mut self.workspaces[0].0;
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
