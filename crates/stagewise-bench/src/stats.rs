//! Statistics of repeated timings, the flop models of the backward sweep, and the dgemm
//! peak the sweep is measured against.

use serde::Serialize;
use std::time::Instant;

/// Median and spread of repeated timings, in seconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Timing {
    /// median of the runs
    pub median: f64,
    /// fastest run
    pub min: f64,
    /// slowest run
    pub max: f64,
    /// number of runs
    pub runs: usize,
}

pub(crate) fn timing(mut samples: Vec<f64>) -> Timing {
    samples.sort_by(f64::total_cmp);
    let n = samples.len();
    Timing {
        median: if n % 2 == 1 {
            samples[n / 2]
        } else {
            0.5 * (samples[n / 2 - 1] + samples[n / 2])
        },
        min: samples[0],
        max: samples[n - 1],
        runs: n,
    }
}

/// Flops of one backward sweep without a Levenberg-Marquardt shift, as the engine computes it
/// (general products, no symmetry exploited), per stage: `S f_x`, `f_x' S f_x` (`2n³` each),
/// `S f_u`, `f_u' S f_x`, `Q_ux' K` (`2n²m` each), `f_u' S f_u` and the two triangular solves
/// for `K` (`2m²n` each), the Cholesky factorization (`m³/3`) and the vector terms
/// (`Q_x`, `Q_u`, `k`, `v`: `2n² + 4nm + 2m²`). The fixed-size kernels of small systems are
/// credited with the same count for the unpadded sizes.
pub fn backward_flops(n: usize, m: usize, horizon: usize) -> f64 {
    let (n, m) = (n as f64, m as f64);
    let stage = 4.0 * n * n * n
        + 6.0 * m * n * n
        + 4.0 * m * m * n
        + m * m * m / 3.0
        + 2.0 * n * n
        + 4.0 * m * n
        + 2.0 * m * m;
    stage * horizon as f64
}

/// Flops of one backward sweep in square-root form (`Options::square_root`), per stage with
/// `p = n + m`: `L' [f_u f_x]` (`n² p`, triangular), the rank-n update of the stacked `Q`
/// (`p² n`, one triangle), its Cholesky factorization (`p³/3`), `K` (`m² n`) and the vector
/// terms (`Q_x`, `Q_u`, `y`, `k`, `v`: `2np + 2m² + 2nm`). At m = n/2 about 1.65x fewer than
/// [`backward_flops`].
pub fn square_root_flops(n: usize, m: usize, horizon: usize) -> f64 {
    let (n, m) = (n as f64, m as f64);
    let p = n + m;
    let stage = n * n * p
        + p * p * n
        + p * p * p / 3.0
        + m * m * n
        + 2.0 * n * p
        + 2.0 * m * m
        + 2.0 * n * m;
    stage * horizon as f64
}

/// One measurement of stagewise's own product kernel: the median GFLOP/s of `reps` products
/// of size `size`.
pub(crate) fn kernel_peak(size: usize, reps: usize) -> f64 {
    use stagewise::linalg::kernels;
    let a: Vec<f64> = (0..size * size)
        .map(|k| ((k % size * 7 + k / size * 3) % 11) as f64 / 11.0)
        .collect();
    let mut c = vec![0.0; size * size];
    let mut samples = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        kernels::gemm(
            kernels::isa(),
            (size, size, size),
            1.0,
            (&a, size),
            (&a, size),
            (&mut c, size),
        );
        samples.push(t.elapsed().as_secs_f64());
    }
    let s = timing(samples);
    2.0 * (size as f64).powi(3) / s.median / 1e9
}

/// One peak measurement: the median GFLOP/s of `reps` products of size `size` by faer.
pub(crate) fn peak(size: usize, reps: usize) -> f64 {
    use faer::{linalg::matmul::matmul, Accum, Mat, Par};
    let a = Mat::<f64>::from_fn(size, size, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0);
    let b = a.clone();
    let mut c = Mat::<f64>::zeros(size, size);
    let mut samples = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        matmul(
            c.as_mut(),
            Accum::Replace,
            a.as_ref(),
            b.as_ref(),
            1.0,
            Par::Seq,
        );
        samples.push(t.elapsed().as_secs_f64());
    }
    let s = timing(samples);
    2.0 * (size as f64).powi(3) / s.median / 1e9
}
