//! The benchmark suite behind `stagewise bench`: a fixed suite of timings, each case repeated (median and spread), with
//! the core's dgemm peak measured in the same run so that the backward pass is also reported
//! as GFLOP/s and as a fraction of that peak, beside the Crocoddyl 3.2.1 figures quoted in the
//! issue (same machine type, one thread).
//!
//! Suites: `quick` (what the tests run: small sizes, few repetitions), `full` (default).
//!
//! The peak is measured before each LQR size and once after them, and the largest
//! measurement is the one the fractions are taken against: on a shared machine a single
//! measurement taken during a busy moment read as low as 48 GFLOP/s against 66 in the next
//! run, and made the same backward pass look like 86% of peak instead of 65%.
//!
//! The scaling cases start from u = 0, as the suite defines, except where that rollout is not
//! finite: the benchmark LQR's A has |eigenvalues| > 1 and its cost overflows at T = 100000.
//! There the iteration starts from a stabilizing feedback rollout ([`feedback_start`]; the
//! time per iteration of a linear-quadratic problem does not depend on the iterate), and the
//! output says so.
//!
//! The LQR rows give the backward pass against Crocoddyl's backward pass (the figures
//! are backward-only), and also the whole iteration (derivatives, backward and forward pass,
//! timed together in each run) against the same figure: the stricter comparison.
//!
//! Each LQR size is also timed "in cache": the same sweep over T = 2 stages, whose data
//! (derivatives, value functions, gains: about 1 MB at 100x50) stays in the core's L2. At
//! T = 100 every stage's derivatives (260 KB at 100x50) come from L3 or memory instead; the
//! difference between the two per-stage times is that traffic, which the sweep cannot hide
//! behind its products (they are faer's, and a software prefetch burst only moves the wait).

#![warn(missing_docs)]

mod error;

pub use error::BenchError;
use serde::Serialize;
use stagewise::closed_loop::{self, FeedbackPolicy};
use stagewise::derivatives::AdModel;
use stagewise::engine::kkt::KktSystem;
use stagewise::{
    Differentiable, Method, ModelError, NoObserver, Options, Problem, Solver, SolverError,
};
use stagewise_problems::{Builtin, Visitor};
use std::io::Write;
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

fn timing(mut samples: Vec<f64>) -> Timing {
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

/// HPIPM 0.1 on BLASFEO (target SKYLAKE_X, square-root Riccati, the unconstrained OCP QP of the
/// same LQR with `x_0` eliminated): one factorization + solve, the best of the measured range,
/// built from source on this project's machine type (2-core Intel Xeon with AVX-512, one
/// core; issue 18). The bench does not build HPIPM; these are the reference column.
pub const HPIPM: [(usize, usize, f64); 4] = [
    (4, 1, 18.7e-6),
    (12, 4, 53.5e-6),
    (50, 25, 1.44e-3),
    (100, 50, 8.3e-3),
];

/// The dgemm peak: the largest of several measurements spread through the run (before each
/// LQR size and after them), so that a measurement taken while the shared machine was busy
/// does not inflate the fractions of peak; each measurement is the better of faer's dgemm and
/// stagewise's own kernel (`stagewise::kernels::gemm`) at the same size.
#[derive(Serialize)]
struct Peak {
    size: usize,
    gflops: f64,
    /// each measurement (the median of its repetitions, the better of the two), GFLOP/s, in
    /// run order
    measurements: Vec<f64>,
    /// the best of faer's dgemm and of stagewise's kernel over the run
    faer_gflops: f64,
    kernel_gflops: f64,
    /// the instruction set the kernels run (`avx512`, `avx2`, `baseline`)
    kernel_isa: String,
}

#[derive(Serialize)]
struct PhaseCase {
    case: String,
    nx: usize,
    nu: usize,
    horizon: usize,
    derivatives: Timing,
    backward: Timing,
    /// the backward pass with the fixed-size kernels off (general stage), when they apply
    general_backward: Option<Timing>,
    /// `general_backward / backward`: what the fixed-size kernels gain, same run
    kernel_speedup: Option<f64>,
    forward: Timing,
    /// the whole iteration: derivatives, backward and forward pass of the same run, summed
    iteration: Timing,
    backward_gflops: f64,
    /// the same time by the square-root count ([`square_root_flops`])
    backward_gflops_square_root: f64,
    /// stages of the timed sweep done in square-root form (the fixed-size kernels take the
    /// small sizes)
    square_root_stages: usize,
    /// backward plus forward pass (medians): what HPIPM's factorization + solve does
    backward_forward: f64,
    /// HPIPM's factorization + solve ([`HPIPM`]) and it over `backward_forward`
    hpipm: Option<f64>,
    hpipm_ratio: Option<f64>,
    fraction_of_peak: f64,
    /// the backward pass per stage over T = 2 stages (the data stays in cache), seconds: the
    /// best of the solver instances below
    in_cache_backward_per_stage: f64,
    /// the same for each solver instance (each the median of its sweeps)
    in_cache_instances_per_stage: Vec<f64>,
    /// GFLOP/s of the best instance
    in_cache_gflops: f64,
    /// its GFLOP/s as a fraction of the peak
    in_cache_fraction_of_peak: f64,
    /// Crocoddyl's backward pass (the figures)
    crocoddyl_backward: Option<f64>,
    /// Crocoddyl's backward pass over ours
    speedup_vs_crocoddyl: Option<f64>,
    /// Crocoddyl's backward pass over our whole iteration (the stricter comparison: theirs
    /// leaves out the derivatives and the forward pass)
    iteration_speedup_vs_crocoddyl: Option<f64>,
    converged_in_one_iteration: Option<bool>,
}

#[derive(Serialize)]
struct SolveCase {
    case: String,
    method: String,
    per_iteration: f64,
    iterations: usize,
    to_convergence: f64,
    converged: bool,
    crocoddyl_per_iteration: Option<f64>,
}

#[derive(Serialize)]
struct ScalingCase {
    case: String,
    horizon: usize,
    riccati_per_iteration: Option<f64>,
    riccati_per_stage: Option<f64>,
    kkt_step: Option<f64>,
    /// where the timed iteration started (`None`: not measurable)
    start: Option<Start>,
}

#[derive(Serialize)]
struct ThreadsCase {
    case: String,
    threads: usize,
    derivatives_1_thread: f64,
    derivatives_n_threads: f64,
    speedup: f64,
    /// one iLQR iteration (derivatives, backward and forward pass) on 1 and on `threads`
    iteration_1_thread: f64,
    iteration_n_threads: f64,
    iteration_speedup: f64,
    /// what the solver chose with `Options::threads = None` (after its first evaluation)
    default_parallel: bool,
}

/// The cost of control limits in the stage QP: one iteration (derivatives, backward pass,
/// forward pass at a = 1) and the backward pass alone, with the limits and without them, at
/// the same trajectory (the limited optimum, where the limits are active), timed interleaved.
#[derive(Serialize)]
struct LimitsCase {
    case: String,
    method: String,
    /// controls at a limit at the trajectory
    clamped: usize,
    iteration_unlimited: f64,
    iteration_limited: f64,
    iteration_ratio: f64,
    backward_unlimited: f64,
    backward_limited: f64,
    backward_ratio: f64,
}

#[derive(Serialize)]
struct Report {
    suite: String,
    peak: Peak,
    phases: Vec<PhaseCase>,
    solves: Vec<SolveCase>,
    scaling: Vec<ScalingCase>,
    threads: Vec<ThreadsCase>,
    limits: Vec<LimitsCase>,
}

/// [`LimitsCase`] for `|u| <= umax` on a problem without limits.
struct LimitsCost {
    umax: f64,
    method: Method,
    reps: usize,
}
impl Visitor for LimitsCost {
    /// (clamped, iteration unlimited, limited, backward unlimited, limited)
    type Output = Result<(usize, Timing, Timing, Timing, Timing), BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let nu = p.nu();
        let limited = p
            .clone()
            .with_control_bounds(&vec![-self.umax; nu], &vec![self.umax; nu])?;
        let opt = stagewise::solve(
            &limited,
            serial(self.method),
            &vec![0.0; p.horizon() * nu],
            &mut NoObserver,
        )?;
        let clamped = limited.bounds().map_or(0, |b| b.active(&opt.controls, 0.0));
        let mut a = Solver::new(p, serial(self.method), &opt.controls)?;
        let mut b = Solver::new(&limited, serial(self.method), &opt.controls)?;
        let (mut ia, mut ib, mut ba, mut bb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        // interleaved: without, then with the limits, in every repetition
        for _ in 0..self.reps {
            for (s, it, bw) in [(&mut a, &mut ia, &mut ba), (&mut b, &mut ib, &mut bb)] {
                let [pd, pb, pf] = time_phases(s)?;
                it.push(pd + pb + pf);
                bw.push(pb);
            }
        }
        Ok((clamped, timing(ia), timing(ib), timing(ba), timing(bb)))
    }
}

/// One measurement of stagewise's own product kernel: the median GFLOP/s of `reps` products
/// of size `size`.
fn kernel_peak(size: usize, reps: usize) -> f64 {
    use stagewise::kernels;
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
fn peak(size: usize, reps: usize) -> f64 {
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

fn serial(method: Method) -> Options {
    let mut o = method.options();
    o.threads = Some(1);
    o
}

/// A solver for `p` from u = 0.
fn from_zero<M: Differentiable>(p: &Problem<M>, o: Options) -> Result<Solver<'_, M>, BenchError> {
    Ok(Solver::new(p, o, &vec![0.0; p.horizon() * p.nu()])?)
}

/// One iteration's three phases at the solver's iterate, timed: derivatives, backward pass,
/// forward pass at a = 1 (the iterate is not changed).
fn time_phases<M: Differentiable>(s: &mut Solver<'_, M>) -> Result<[f64; 3], BenchError> {
    let t = Instant::now();
    s.compute_derivatives()?;
    let t1 = Instant::now();
    s.backward_pass()?;
    let t2 = Instant::now();
    s.try_step(1.0);
    let t3 = Instant::now();
    Ok([
        (t1 - t).as_secs_f64(),
        (t2 - t1).as_secs_f64(),
        (t3 - t2).as_secs_f64(),
    ])
}

/// The square-root stages of one sweep at u = 0 with the default options.
struct SquareRootStages;
impl Visitor for SquareRootStages {
    type Output = Result<usize, BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut s = from_zero(p, serial(Method::Ilqr))?;
        s.compute_derivatives()?;
        s.backward_pass()?;
        Ok(s.square_root_stages())
    }
}

/// Times the three phases of one iteration at the start (repeated `reps` times).
struct Phases {
    reps: usize,
    fixed_size_kernels: bool,
}

impl Visitor for Phases {
    /// derivatives, backward pass, forward pass, the three together
    type Output = Result<(Timing, Timing, Timing, Timing), BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut o = serial(Method::Ilqr);
        o.fixed_size_kernels = self.fixed_size_kernels;
        let mut s = from_zero(p, o)?;
        let (mut d, mut b, mut f, mut it) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..self.reps {
            let [pd, pb, pf] = time_phases(&mut s)?;
            d.push(pd);
            b.push(pb);
            f.push(pf);
            it.push(pd + pb + pf);
        }
        Ok((timing(d), timing(b), timing(f), timing(it)))
    }
}

/// The backward pass repeated on the same derivatives (evaluated once): on a short horizon
/// its data stays in cache. Timed on [`IN_CACHE_INSTANCES`] solvers alive at once (so that
/// their buffers lie at different places in the heap), each the median of `reps` sweeps:
/// the in-cache sweep depends on where the allocator put its buffers (at 50x25, 27 us per
/// stage in a fresh process, 33-46 us after other solvers were dropped, 83 us in one bench
/// run), so one instance can misreport it.
struct RepeatedBackward {
    reps: usize,
}

/// Solver instances of the in-cache timing.
const IN_CACHE_INSTANCES: usize = 3;

impl Visitor for RepeatedBackward {
    type Output = Result<Vec<f64>, BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut solvers = Vec::with_capacity(IN_CACHE_INSTANCES);
        for _ in 0..IN_CACHE_INSTANCES {
            let mut s = from_zero(p, serial(Method::Ilqr))?;
            s.compute_derivatives()?;
            solvers.push(s);
        }
        let mut medians = Vec::with_capacity(IN_CACHE_INSTANCES);
        for s in &mut solvers {
            let mut b = Vec::with_capacity(self.reps);
            for _ in 0..self.reps {
                let t = Instant::now();
                s.backward_pass()?;
                b.push(t.elapsed().as_secs_f64());
            }
            medians.push(timing(b).median);
        }
        Ok(medians)
    }
}

/// iLQR on an LQR: one iteration must land on the Riccati solution (gradient ~ 0).
struct LqrOneStep;
impl Visitor for LqrOneStep {
    type Output = Result<bool, BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut s = from_zero(p, serial(Method::Ilqr))?;
        s.compute_derivatives()?;
        s.backward_pass()?;
        let step = s.qp_step().to_vec();
        s.solve(&mut NoObserver)?;
        let r = s.result();
        let diff = r
            .controls
            .iter()
            .zip(&step)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        Ok(r.iterations == 1 && r.status.converged() && diff < 1e-10)
    }
}

struct SolveTime {
    method: Method,
}
impl Visitor for SolveTime {
    type Output = Result<(f64, usize, f64, bool), BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let u0 = vec![0.0; p.horizon() * p.nu()];
        let t = Instant::now();
        let r = stagewise::solve(p, serial(self.method), &u0, &mut NoObserver)?;
        let total = t.elapsed().as_secs_f64();
        let its = r.trace.len().max(1);
        Ok((
            total / its as f64,
            r.iterations,
            total,
            r.status.converged(),
        ))
    }
}

/// Horizon of the sweep whose first-stage gain makes the stabilizing start of [`feedback_start`].
const GAIN_HORIZON: usize = 200;

/// Controls `u_t = K x_t` along their own closed-loop rollout ([`closed_loop::simulate`] with
/// `x* = 0`, `u* = 0` and no noise), with `K` the first gain of one iLQR sweep over
/// [`GAIN_HORIZON`] stages from u = 0 (for a linear-quadratic problem, the Riccati gain of
/// that horizon, which stabilizes the closed loop). `None` if that rollout is not finite
/// either.
fn feedback_start<M: Differentiable + Clone>(
    p: &Problem<M>,
) -> Result<Option<Vec<f64>>, BenchError> {
    let short = Problem::new(p.model().clone(), p.x0().to_vec(), GAIN_HORIZON)?;
    let mut s = from_zero(&short, serial(Method::Ilqr))?;
    s.compute_derivatives()?;
    if s.backward_pass()?.is_some() {
        return Ok(None);
    }
    let (nx, nu, horizon) = (p.nx(), p.nu(), p.horizon());
    // the same gain at every stage, nu x nx column-major as the policy takes it
    let k = s.feedback(0);
    let k: Vec<f64> = (0..nx)
        .flat_map(|j| (0..nu).map(move |i| k[(i, j)]))
        .collect();
    let gains = k.repeat(horizon);
    let (states, controls) = (vec![0.0; (horizon + 1) * nx], vec![0.0; horizon * nu]);
    let policy = FeedbackPolicy {
        states: &states,
        controls: &controls,
        gains: &gains,
    };
    match closed_loop::simulate(p, policy, |_, _| {}, &mut p.model().workspace()) {
        Ok(run) => Ok(Some(run.controls)),
        Err(ModelError::NonFinite { .. }) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

/// Whether `e` is [`Solver::new`] rejecting a start whose rollout is not finite.
fn rollout_overflows(e: &BenchError) -> bool {
    matches!(
        e,
        BenchError::Solver(SolverError::Model(ModelError::NonFinite { .. }))
    )
}

/// Where a scaling case starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Start {
    /// u = 0, as the suite defines
    Zero,
    /// `u_t = K x_t` ([`feedback_start`]): the rollout of u = 0 overflows
    Feedback,
}

struct Scaling {
    kkt: bool,
}
impl Visitor for Scaling {
    type Output = Result<Option<(f64, Option<f64>, Start)>, BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        // the benchmark LQR's A is not stable (|eig| > 1): at T = 100000 the rollout of u = 0
        // overflows. The time per iteration of a linear-quadratic problem does not depend on
        // the iterate, so such a case starts from a stabilizing feedback rollout instead, and
        // says so; if that fails too, the case is reported as not measurable, not as an error
        let (mut s, start) = match from_zero(p, serial(Method::Ilqr)) {
            Ok(s) => (s, Start::Zero),
            Err(e) if rollout_overflows(&e) => {
                let Some(us) = feedback_start(p)? else {
                    return Ok(None);
                };
                match Solver::new(p, serial(Method::Ilqr), &us).map_err(BenchError::from) {
                    Ok(s) => (s, Start::Feedback),
                    Err(e) if rollout_overflows(&e) => return Ok(None),
                    Err(e) => return Err(e),
                }
            }
            Err(e) => return Err(e),
        };
        let mut samples = Vec::new();
        for _ in 0..3 {
            let t = Instant::now();
            s.compute_derivatives()?;
            s.backward_pass()?;
            s.try_step(1.0);
            samples.push(t.elapsed().as_secs_f64());
        }
        let riccati = timing(samples).median;
        let kkt = if self.kkt {
            // the derivatives of the last timed iteration are at the current iterate (a trial
            // step does not move it): the KKT system is built from them
            let derivs: Vec<_> = (0..p.horizon())
                .map(|t| s.stage_derivatives(t).clone())
                .collect();
            let mut term = stagewise::TerminalDerivatives::zeros(p.nx());
            let mut ws = p.model().workspace();
            p.model()
                .terminal_derivatives(&s.states()[p.horizon() * p.nx()..], &mut term, &mut ws);
            let mut k = KktSystem::new(p.nx(), p.nu(), p.horizon());
            let t = Instant::now();
            k.solve(&derivs, None, &term)
                .map_err(|_| BenchError::Case("KKT solve failed".into()))?;
            Some(t.elapsed().as_secs_f64())
        } else {
            None
        };
        Ok(Some((riccati, kkt, start)))
    }
}

/// The derivatives alone and one whole iLQR iteration from `start`, median times, on
/// `threads` threads (`None`: the solver's own choice), and whether the derivatives ran on
/// several threads.
struct ThreadTime {
    name: &'static str,
    start: Vec<f64>,
    threads: Option<usize>,
}
impl Visitor for ThreadTime {
    type Output = Result<(f64, f64, bool), BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut o = serial(Method::Ilqr);
        o.threads = self.threads;
        let mut s = Solver::new(p, o, &self.start)?;
        // one untimed evaluation (thread start-up, first touch of the buffers, the solver's
        // choice of threads), then repeats until about 0.1 s or 3 runs, at most 41
        let t = Instant::now();
        s.compute_derivatives()?;
        let reps = ((0.1 / t.elapsed().as_secs_f64()) as usize).clamp(3, 41);
        let (mut d, mut it) = (Vec::new(), Vec::new());
        for _ in 0..reps {
            let t = Instant::now();
            s.compute_derivatives()?;
            d.push(t.elapsed().as_secs_f64());
            // an iteration whose sweep stopped early would be timed short
            if let Some(status) = s.backward_pass()? {
                return Err(BenchError::Case(format!(
                    "bench case {}: the backward pass at the start ended with {status:?}",
                    self.name
                )));
            }
            s.try_step(1.0);
            it.push(t.elapsed().as_secs_f64());
        }
        Ok((
            timing(d).median,
            timing(it).median,
            s.parallel_derivatives(),
        ))
    }
}

/// `(key, value)` parameter overrides.
type Overrides = Vec<(&'static str, String)>;

fn build(name: &str, set: &[(&str, String)]) -> Result<Builtin, BenchError> {
    let s: Vec<(String, String)> = set
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    Ok(Builtin::build(name, &s)?)
}

/// Runs the suite `quick` or `full` and writes its tables (or, with `json`, one JSON object)
/// to `out`; `threads` is the thread count of the parallel cases (default: all cores).
pub fn run(
    out: &mut dyn Write,
    suite: &str,
    json: bool,
    threads: Option<usize>,
) -> Result<(), BenchError> {
    let quick = match suite {
        "quick" => true,
        "full" => false,
        s => {
            return Err(BenchError::Usage(format!(
                "unknown suite `{s}`; suites: quick, full"
            )))
        }
    };
    if threads == Some(0) {
        return Err(BenchError::Usage("--threads must be at least 1".into()));
    }
    let (peak_size, peak_reps) = if quick { (256, 3) } else { (256, 15) };
    let mut peaks = Vec::new();
    let (mut faer_best, mut kernel_best) = (0.0f64, 0.0f64);
    let mut measure_peak = |peaks: &mut Vec<f64>| {
        let (f, k) = (
            peak(peak_size, peak_reps),
            kernel_peak(peak_size, peak_reps),
        );
        faer_best = faer_best.max(f);
        kernel_best = kernel_best.max(k);
        peaks.push(f.max(k));
    };
    let crocoddyl = [
        (4, 1, 33e-6),
        (12, 4, 200e-6),
        (50, 25, 8.1e-3),
        (100, 50, 51.6e-3),
    ];
    let sizes: &[(usize, usize, f64)] = if quick { &crocoddyl[..2] } else { &crocoddyl };
    let mut phases = Vec::new();
    for &(nx, nu, croc) in sizes {
        measure_peak(&mut peaks);
        let b = build(
            "lqr",
            &[
                ("nx", nx.to_string()),
                ("nu", nu.to_string()),
                ("T", "100".into()),
            ],
        )?;
        let reps = if quick {
            5
        } else if nx <= 12 {
            200
        } else {
            20
        };
        let (d, bw, f, it) = b.visit(Phases {
            reps,
            fixed_size_kernels: true,
        })?;
        let general = if stagewise::engine::fixed_size_kernel_covers(nx, nu) {
            Some(
                b.visit(Phases {
                    reps,
                    fixed_size_kernels: false,
                })?
                .1,
            )
        } else {
            None
        };
        let one = b.visit(LqrOneStep)?;
        let gflops = backward_flops(nx, nu, 100) / bw.median / 1e9;
        let sqrt_stages = b.visit(SquareRootStages)?;
        let hpipm = HPIPM.iter().find(|h| (h.0, h.1) == (nx, nu)).map(|h| h.2);
        let hot = build(
            "lqr",
            &[
                ("nx", nx.to_string()),
                ("nu", nu.to_string()),
                ("T", "2".into()),
            ],
        )?
        .visit(RepeatedBackward { reps: reps * 20 })?;
        let hot_best = hot.iter().copied().fold(f64::INFINITY, f64::min);
        let hot_gflops = backward_flops(nx, nu, 2) / hot_best / 1e9;
        phases.push(PhaseCase {
            case: format!("lqr {nx}x{nu}x100"),
            nx,
            nu,
            horizon: 100,
            derivatives: d,
            backward: bw,
            general_backward: general,
            kernel_speedup: general.map(|g| g.median / bw.median),
            forward: f,
            iteration: it,
            backward_gflops: gflops,
            backward_gflops_square_root: square_root_flops(nx, nu, 100) / bw.median / 1e9,
            square_root_stages: sqrt_stages,
            backward_forward: bw.median + f.median,
            hpipm,
            hpipm_ratio: hpipm.map(|h| h / (bw.median + f.median)),
            fraction_of_peak: f64::NAN,
            in_cache_backward_per_stage: hot_best / 2.0,
            in_cache_instances_per_stage: hot.iter().map(|h| h / 2.0).collect(),
            in_cache_gflops: hot_gflops,
            in_cache_fraction_of_peak: f64::NAN,
            crocoddyl_backward: Some(croc),
            speedup_vs_crocoddyl: Some(croc / bw.median),
            iteration_speedup_vs_crocoddyl: Some(croc / it.median),
            converged_in_one_iteration: Some(one),
        });
    }
    measure_peak(&mut peaks);
    let pk = Peak {
        size: peak_size,
        gflops: peaks.iter().copied().fold(0.0, f64::max),
        measurements: peaks,
        faer_gflops: faer_best,
        kernel_gflops: kernel_best,
        kernel_isa: stagewise::kernels::isa().name().into(),
    };
    for p in &mut phases {
        p.fraction_of_peak = p.backward_gflops / pk.gflops;
        p.in_cache_fraction_of_peak = p.in_cache_gflops / pk.gflops;
    }
    let mut solves = Vec::new();
    let solve_cases: Vec<(&str, Overrides, Option<f64>)> = if quick {
        vec![("pendulum", vec![("T", "20".into())], None)]
    } else {
        vec![
            ("tp3", vec![], Some(64e-3)),
            ("tp4", vec![], Some(35e-3)),
            ("pendulum", vec![], None),
            ("cartpole", vec![], None),
        ]
    };
    for (name, set, croc) in solve_cases {
        let b = build(name, &set)?;
        for method in [Method::Ilqr, Method::Ddp] {
            let (per, its, total, conv) = b.visit(SolveTime { method })?;
            solves.push(SolveCase {
                case: name.into(),
                method: method.name().into(),
                per_iteration: per,
                iterations: its,
                to_convergence: total,
                converged: conv,
                crocoddyl_per_iteration: croc,
            });
        }
    }
    let mut scaling = Vec::new();
    let horizons: &[usize] = if quick {
        &[10, 100]
    } else {
        &[10, 100, 1000, 10000, 100000]
    };
    for &h in horizons {
        for (case, name, set) in [
            ("lqr 4x1", "lqr", vec![("T", h.to_string())]),
            ("pendulum", "pendulum", vec![("T", h.to_string())]),
        ] {
            let b = build(name, &set)?;
            let kkt = case == "lqr 4x1" && h <= 10000;
            let m = b.visit(Scaling { kkt })?;
            scaling.push(ScalingCase {
                case: case.into(),
                horizon: h,
                riccati_per_iteration: m.map(|x| x.0),
                riccati_per_stage: m.map(|x| x.0 / h as f64),
                kkt_step: m.and_then(|x| x.1),
                start: m.map(|x| x.2),
            });
        }
    }
    let mut par = Vec::new();
    let lqr4 =
        |t: &str| -> Overrides { vec![("nx", "4".into()), ("nu", "1".into()), ("T", t.into())] };
    let par_cases: Vec<(&str, Overrides)> = if quick {
        vec![("pendulum", vec![("T", "20".into())]), ("lqr", lqr4("20"))]
    } else {
        vec![
            ("pendulum", vec![]),
            ("cartpole", vec![]),
            ("tp1", vec![]),
            ("tp3", vec![]),
            ("tp4", vec![]),
            ("lqr", lqr4("100")),
        ]
    };
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    for (name, set) in par_cases {
        let b = build(name, &set)?;
        let time = |threads| {
            b.visit(ThreadTime {
                name,
                start: b.start(1)?,
                threads,
            })
        };
        let (one, it_one, _) = time(Some(1))?;
        let (many, it_many, _) = time(Some(n))?;
        let (_, _, default_parallel) = time(None)?;
        par.push(ThreadsCase {
            case: name.into(),
            threads: n,
            derivatives_1_thread: one,
            derivatives_n_threads: many,
            speedup: one / many,
            iteration_1_thread: it_one,
            iteration_n_threads: it_many,
            iteration_speedup: it_one / it_many,
            default_parallel,
        });
    }
    let mut limits = Vec::new();
    let limit_cases: &[(&str, f64)] = if quick {
        &[("pendulum", 4.0)]
    } else {
        &[("pendulum", 4.0), ("cartpole", 20.0)]
    };
    for &(name, umax) in limit_cases {
        let b = build(name, &[])?;
        for method in [Method::Ilqr, Method::Ddp] {
            let (clamped, ia, ib, ba, bb) = b.visit(LimitsCost {
                umax,
                method,
                reps: if quick { 20 } else { 200 },
            })?;
            limits.push(LimitsCase {
                case: format!("{name} |u| <= {umax}"),
                method: method.name().into(),
                clamped,
                iteration_unlimited: ia.min,
                iteration_limited: ib.min,
                iteration_ratio: ib.min / ia.min,
                backward_unlimited: ba.min,
                backward_limited: bb.min,
                backward_ratio: bb.min / ba.min,
            });
        }
    }
    let report = Report {
        suite: suite.into(),
        peak: pk,
        phases,
        solves,
        scaling,
        threads: par,
        limits,
    };
    if json {
        serde_json::to_writer_pretty(&mut *out, &report).map_err(std::io::Error::from)?;
        writeln!(out)?;
        return Ok(());
    }
    print_report(out, &report)?;
    Ok(())
}

fn us(s: f64) -> String {
    if s < 1e-3 {
        format!("{:.1} us", s * 1e6)
    } else if s < 1.0 {
        format!("{:.2} ms", s * 1e3)
    } else {
        format!("{s:.2} s")
    }
}

/// Prints `rows` (the first is the header) as a table: each column as wide as its widest cell,
/// the first left-aligned, the others right-aligned, two spaces apart.
fn aligned(out: &mut dyn Write, rows: &[Vec<String>]) -> Result<(), BenchError> {
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(0);
    let width: Vec<usize> = (0..cols)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    for r in rows {
        let mut line = String::from(" ");
        for (c, cell) in r.iter().enumerate() {
            let pad = width[c] - cell.chars().count();
            line.push(' ');
            if c == 0 {
                line.push_str(cell);
                line.push_str(&" ".repeat(pad));
            } else {
                line.push(' ');
                line.push_str(&" ".repeat(pad));
                line.push_str(cell);
            }
        }
        writeln!(out, "{}", line.trim_end())?;
    }
    Ok(())
}

fn print_report(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    writeln!(
        out,
        "stagewise bench --suite {} (one thread unless stated)",
        r.suite
    )?;
    writeln!(
        out,
        "dgemm peak ({}x{}, the better of faer {:.1} and stagewise's kernel [{}] {:.1}): {:.1} GFLOP/s, the largest of {} measurements through the run ({})",
        r.peak.size,
        r.peak.size,
        r.peak.faer_gflops,
        r.peak.kernel_isa,
        r.peak.kernel_gflops,
        r.peak.gflops,
        r.peak.measurements.len(),
        r.peak
            .measurements
            .iter()
            .map(|g| format!("{g:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    writeln!(
        out,
        "\nLQR, one iteration at u = 0: times (median over runs, [min, max] for the backward pass; \
         general stage: the backward pass without the fixed-size kernels, and the kernels' speed-up):"
    )?;
    let mut times = vec![vec![
        "case".to_string(),
        "derivatives".into(),
        "backward [min, max]".into(),
        "general stage".into(),
        "forward".into(),
        "iteration".into(),
    ]];
    for p in &r.phases {
        times.push(vec![
            p.case.clone(),
            us(p.derivatives.median),
            format!(
                "{} [{}, {}]",
                us(p.backward.median),
                us(p.backward.min),
                us(p.backward.max)
            ),
            match (p.general_backward, p.kernel_speedup) {
                (Some(g), Some(x)) => format!("{} ({x:.2}x)", us(g.median)),
                _ => "-".into(),
            },
            us(p.forward.median),
            us(p.iteration.median),
        ]);
    }
    aligned(out, &times)?;
    writeln!(
        out,
        "\nLQR, backward + forward pass against HPIPM's factorization + solve (HPIPM on BLASFEO \
         SKYLAKE_X, measured on this project's machine type, a 2-core Intel Xeon with AVX-512, \
         one core; not built by the bench); GFLOP/s of the backward pass by the classical and by \
         the square-root flop count, and the stages it ran in square-root form:"
    )?;
    let mut hp = vec![vec![
        "case".to_string(),
        "backward".into(),
        "backward + forward".into(),
        "HPIPM".into(),
        "HPIPM / ours".into(),
        "GFLOP/s classical".into(),
        "GFLOP/s square-root".into(),
        "square-root stages".into(),
    ]];
    for p in &r.phases {
        hp.push(vec![
            p.case.clone(),
            us(p.backward.median),
            us(p.backward_forward),
            p.hpipm.map_or("-".into(), us),
            p.hpipm_ratio.map_or("-".into(), |x| format!("{x:.2}x")),
            format!("{:.1}", p.backward_gflops),
            format!("{:.1}", p.backward_gflops_square_root),
            format!("{}/{}", p.square_root_stages, p.horizon),
        ]);
    }
    aligned(out, &hp)?;
    writeln!(
        out,
        "\nLQR, the backward pass against the peak and Crocoddyl (in cache: the same sweep over T = 2 \
         stages, best and slowest of 3 solver instances; speed-up: Crocoddyl's backward pass over \
         ours, and over our whole iteration; 1-step: iLQR lands on the Riccati solution in one \
         iteration):"
    )?;
    let mut rates = vec![vec![
        "case".to_string(),
        "GFLOP/s".into(),
        "of peak".into(),
        "in cache [us/stage] (of peak)".into(),
        "slowest [us/stage]".into(),
        "Crocoddyl backward".into(),
        "speed-up".into(),
        "speed-up (iteration)".into(),
        "1-step".into(),
    ]];
    for p in &r.phases {
        rates.push(vec![
            p.case.clone(),
            format!("{:.1}", p.backward_gflops),
            format!("{:.0}%", 100.0 * p.fraction_of_peak),
            format!(
                "{:.2} ({:.0}%)",
                p.in_cache_backward_per_stage * 1e6,
                100.0 * p.in_cache_fraction_of_peak
            ),
            format!(
                "{:.2}",
                p.in_cache_instances_per_stage
                    .iter()
                    .copied()
                    .fold(0.0, f64::max)
                    * 1e6
            ),
            p.crocoddyl_backward.map_or("-".into(), us),
            p.speedup_vs_crocoddyl
                .map_or("-".into(), |x| format!("{x:.2}x")),
            p.iteration_speedup_vs_crocoddyl
                .map_or("-".into(), |x| format!("{x:.2}x")),
            p.converged_in_one_iteration
                .map_or("-", |b| if b { "yes" } else { "NO" })
                .into(),
        ]);
    }
    aligned(out, &rates)?;
    writeln!(out, "\nSolves from start 1 (robust defaults):")?;
    for s in &r.solves {
        writeln!(
            out,
            "  {:<10} {:<5} {:>11}/iteration  {:>4} iterations  {:>10} total  {}{}",
            s.case,
            s.method,
            us(s.per_iteration),
            s.iterations,
            us(s.to_convergence),
            if s.converged {
                "converged"
            } else {
                "not converged"
            },
            s.crocoddyl_per_iteration.map_or(String::new(), |c| format!(
                "  (Crocoddyl {}/iteration)",
                us(c)
            ))
        )?;
    }
    writeln!(
        out,
        "\nScaling in T (one iLQR iteration; sparse KKT step for the LQR):"
    )?;
    for s in &r.scaling {
        let (Some(it), Some(st)) = (s.riccati_per_iteration, s.riccati_per_stage) else {
            writeln!(
                out,
                "  {:<10} T={:<7} not measurable: the rollouts of u = 0 and of the feedback start overflow",
                s.case, s.horizon
            )?;
            continue;
        };
        let mut note = s.kkt_step.map_or(String::new(), |k| {
            format!("KKT step {} ({:.1}x the Riccati iteration)", us(k), k / it)
        });
        if s.start == Some(Start::Feedback) {
            note.push_str("(from u_t = K x_t: the rollout of u = 0 overflows)");
        }
        writeln!(
            out,
            "  {:<10} T={:<7} {:>11}/iteration  {:>9}/stage  {note}",
            s.case,
            s.horizon,
            us(it),
            us(st)
        )?;
    }
    writeln!(
        out,
        "\nParallel derivatives (derivatives alone, then one whole iLQR iteration; default: what the solver chooses with Options::threads = None):"
    )?;
    for t in &r.threads {
        writeln!(
            out,
            "  {:<10} 1 thread {:>10}  {} threads {:>10}  speed-up {:.2}x   iteration {:>10} vs {:>10}  speed-up {:.2}x   default: {}",
            t.case,
            us(t.derivatives_1_thread),
            t.threads,
            us(t.derivatives_n_threads),
            t.speedup,
            us(t.iteration_1_thread),
            us(t.iteration_n_threads),
            t.iteration_speedup,
            if t.default_parallel { "all cores" } else { "1 thread" }
        )?;
    }
    writeln!(
        out,
        "\nControl limits in the stage QP (at the limited optimum, best of interleaved runs; without limits / with them):"
    )?;
    for l in &r.limits {
        writeln!(
            out,
            "  {:<20} {:<5} {:>3} controls clamped   iteration {:>10} / {:>10} ({:.2}x)   backward pass {:>10} / {:>10} ({:.2}x)",
            l.case,
            l.method,
            l.clamped,
            us(l.iteration_unlimited),
            us(l.iteration_limited),
            l.iteration_ratio,
            us(l.backward_unlimited),
            us(l.backward_limited),
            l.backward_ratio
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use stagewise_problems::lqr::Lqr;

    // Reference: the model's rollout. At T = 10^5 the cost of the benchmark LQR's rollout of
    // u = 0 overflows (|eig(A)| > 1), the feedback start's states decay: it stabilizes the
    // closed loop.
    #[test]
    fn feedback_start_stabilizes_the_lqr_where_u_zero_overflows() {
        let p = Problem::new(Lqr::new(4, 1), vec![1.0; 4], 100_000).unwrap();
        // the rollout stops at the first stage whose cost or state is not finite
        assert!(matches!(
            p.rollout(&vec![0.0; p.horizon()]),
            Err(ModelError::NonFinite { .. })
        ));
        assert!(from_zero(&p, serial(Method::Ilqr)).is_err());
        let us = feedback_start(&p).unwrap().expect("a stabilizing start");
        let run = p.rollout(&us).expect("a finite rollout");
        assert!(run.cost.is_finite());
        let norm = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>().sqrt();
        let xs: Vec<&[f64]> = run.states.chunks(p.nx()).collect();
        assert!(xs.iter().all(|x| x.iter().all(|v| v.is_finite())));
        // |x_t| at t = 0, 10^3, 10^4, 10^5: 2, 0.041, 0.031, 0.0024 (one mode is weakly
        // controlled, so the decay is slow, but it decays)
        let at: Vec<f64> = [0, 1000, 10_000, 100_000]
            .iter()
            .map(|&t| norm(xs[t]))
            .collect();
        assert!(at.windows(2).all(|w| w[1] < w[0]), "{at:?}");
        assert!(at[3] < 0.01 * at[0], "{at:?}");
    }
}
