//! What the suite reports: one serializable record per case, the JSON object of
//! `stagewise bench --json` and the input of the printed tables.

use crate::cases::Start;
use crate::stats::Timing;
use serde::Serialize;

/// The dgemm peak: the largest of several measurements spread through the run (before each
/// LQR size and after them), so that a measurement taken while the shared machine was busy
/// does not inflate the fractions of peak; each measurement is the better of faer's dgemm and
/// stagewise's own kernel (`stagewise::linalg::kernels::gemm`) at the same size.
#[derive(Serialize)]
pub(crate) struct Peak {
    pub(crate) size: usize,
    pub(crate) gflops: f64,
    /// each measurement (the median of its repetitions, the better of the two), GFLOP/s, in
    /// run order
    pub(crate) measurements: Vec<f64>,
    /// the best of faer's dgemm and of stagewise's kernel over the run
    pub(crate) faer_gflops: f64,
    pub(crate) kernel_gflops: f64,
    /// stagewise's kernel at smaller square sizes `(n, GFLOP/s)`, the best over the run
    pub(crate) kernel_sizes: Vec<(usize, f64)>,
    /// the instruction set the kernels run (`avx512`, `avx2`, `baseline`)
    pub(crate) kernel_isa: String,
}

#[derive(Serialize)]
pub(crate) struct PhaseCase {
    pub(crate) case: String,
    pub(crate) nx: usize,
    pub(crate) nu: usize,
    pub(crate) horizon: usize,
    pub(crate) derivatives: Timing,
    pub(crate) backward: Timing,
    /// the backward pass with the fixed-size kernels off (general stage), when they apply
    pub(crate) general_backward: Option<Timing>,
    /// `general_backward / backward`: what the fixed-size kernels gain, same run
    pub(crate) kernel_speedup: Option<f64>,
    pub(crate) forward: Timing,
    /// the whole iteration: derivatives, backward and forward pass of the same run, summed
    pub(crate) iteration: Timing,
    pub(crate) backward_gflops: f64,
    /// the same time by the square-root count ([`square_root_flops`])
    pub(crate) backward_gflops_square_root: f64,
    /// stages of the timed sweep done in square-root form (the fixed-size kernels take the
    /// small sizes)
    pub(crate) square_root_stages: usize,
    /// backward plus forward pass (medians): what HPIPM's factorization + solve does
    pub(crate) backward_forward: f64,
    /// HPIPM's factorization + solve ([`HPIPM`]) and it over `backward_forward`
    pub(crate) hpipm: Option<f64>,
    pub(crate) hpipm_ratio: Option<f64>,
    pub(crate) fraction_of_peak: f64,
    /// the backward pass per stage over T = 2 stages (the data stays in cache), seconds: the
    /// best of the solver instances below
    pub(crate) in_cache_backward_per_stage: f64,
    /// the same for each solver instance (each the median of its sweeps)
    pub(crate) in_cache_instances_per_stage: Vec<f64>,
    /// GFLOP/s of the best instance
    pub(crate) in_cache_gflops: f64,
    /// its GFLOP/s as a fraction of the peak
    pub(crate) in_cache_fraction_of_peak: f64,
    /// Crocoddyl's backward pass (the figures)
    pub(crate) crocoddyl_backward: Option<f64>,
    /// Crocoddyl's backward pass over ours
    pub(crate) speedup_vs_crocoddyl: Option<f64>,
    /// Crocoddyl's backward pass over our whole iteration (the stricter comparison: theirs
    /// leaves out the derivatives and the forward pass)
    pub(crate) iteration_speedup_vs_crocoddyl: Option<f64>,
    pub(crate) converged_in_one_iteration: Option<bool>,
}

#[derive(Serialize)]
pub(crate) struct SolveCase {
    pub(crate) case: String,
    pub(crate) method: String,
    /// the iterations' wall time over their count, without the finite-difference gradient
    /// check at convergence ([`Stopping::check_gradient`](stagewise::Stopping::check_gradient)
    /// off: a fixed price per solve, `2 T nu` to `6 T nu` rollouts, which a few iterations would otherwise
    /// carry: pendulum DDP 2.1 -> 1.1 ms)
    pub(crate) per_iteration: f64,
    pub(crate) iterations: usize,
    /// the default solve's wall time: the iterations and the gradient check
    pub(crate) to_convergence: f64,
    /// the gradient check's wall time, run on its own at the converged iterate
    /// ([`Solver::check_gradient`](stagewise::Solver::check_gradient))
    pub(crate) gradient_check: f64,
    pub(crate) converged: bool,
    pub(crate) crocoddyl_per_iteration: Option<f64>,
}

#[derive(Serialize)]
pub(crate) struct ScalingCase {
    pub(crate) case: String,
    pub(crate) horizon: usize,
    pub(crate) riccati_per_iteration: Option<f64>,
    pub(crate) riccati_per_stage: Option<f64>,
    pub(crate) kkt_step: Option<f64>,
    /// where the timed iteration started (`None`: not measurable)
    pub(crate) start: Option<Start>,
}

#[derive(Serialize)]
pub(crate) struct ThreadsCase {
    pub(crate) case: String,
    pub(crate) threads: usize,
    pub(crate) derivatives_1_thread: f64,
    pub(crate) derivatives_n_threads: f64,
    pub(crate) speedup: f64,
    /// one iLQR iteration (derivatives, backward and forward pass) on 1 and on `threads`
    pub(crate) iteration_1_thread: f64,
    pub(crate) iteration_n_threads: f64,
    pub(crate) iteration_speedup: f64,
    /// what the solver chose with `Options::threads = None` (after its first evaluation)
    pub(crate) default_parallel: bool,
}

/// The cost of control limits in the stage QP: one iteration (derivatives, backward pass,
/// forward pass at a = 1) and the backward pass alone, with the limits and without them, at
/// the same trajectory (the limited optimum, where the limits are active), timed interleaved.
#[derive(Serialize)]
pub(crate) struct LimitsCase {
    pub(crate) case: String,
    pub(crate) method: String,
    /// controls at a limit at the trajectory
    pub(crate) clamped: usize,
    pub(crate) iteration_unlimited: f64,
    pub(crate) iteration_limited: f64,
    pub(crate) iteration_ratio: f64,
    pub(crate) backward_unlimited: f64,
    pub(crate) backward_limited: f64,
    pub(crate) backward_ratio: f64,
}

#[derive(Serialize)]
pub(crate) struct Report {
    pub(crate) suite: String,
    pub(crate) peak: Peak,
    pub(crate) phases: Vec<PhaseCase>,
    pub(crate) solves: Vec<SolveCase>,
    pub(crate) scaling: Vec<ScalingCase>,
    pub(crate) threads: Vec<ThreadsCase>,
    pub(crate) limits: Vec<LimitsCase>,
    /// where HPIPM's figures come from (printed with their table, not serialized)
    #[serde(skip)]
    pub(crate) hpipm_source: String,
}
