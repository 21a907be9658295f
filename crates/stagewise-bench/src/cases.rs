//! The cases of the suite: each a visitor over a built-in problem that times one thing, and
//! one function per section of the report that runs its cases.

use crate::peers::Peers;
use crate::report::{LimitsCase, Peak, PhaseCase, ScalingCase, SolveCase, ThreadsCase};
use crate::stats::{backward_flops, kernel_peak, peak, square_root_flops, timing, Timing};
use crate::BenchError;
use serde::Serialize;
use stagewise::closed_loop::{self, FeedbackPolicy};
use stagewise::derivatives::AdModel;
use stagewise::engine::kkt::KktSystem;
use stagewise::{
    Differentiable, Method, ModelError, NoObserver, Options, Problem, Solver, SolverError,
};
use stagewise_problems::{Builtin, Visitor};
use std::time::Instant;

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

/// A [`SolveTime`]: the time per iteration of the solve without its gradient check, its
/// iteration count, its time with the check (the default solve's), the check's own time, and
/// whether it converged with the check passed.
struct SolveTiming {
    per_iteration: f64,
    iterations: usize,
    to_convergence: f64,
    gradient_check: f64,
    converged: bool,
}

impl Visitor for SolveTime {
    type Output = Result<SolveTiming, BenchError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let u0 = vec![0.0; p.horizon() * p.nu()];
        // the iterations with the check off, then the check the default solve runs at
        // convergence, timed on its own at the same iterate
        let mut o = serial(self.method);
        o.stopping.check_gradient = false;
        let t = Instant::now();
        let mut s = Solver::new(p, o, &u0)?;
        let status = s.solve(&mut NoObserver)?;
        let iterations_time = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let agrees = status.converged().then(|| s.check_gradient()).flatten();
        let check = t.elapsed().as_secs_f64();
        Ok(SolveTiming {
            per_iteration: iterations_time / s.trace().len().max(1) as f64,
            iterations: s.iterations(),
            to_convergence: iterations_time + check,
            gradient_check: check,
            converged: status.converged() && agrees != Some(false),
        })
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
pub(crate) enum Start {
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

/// The square sizes the product kernel is also timed at (beside the peak's 256), the sizes
/// of issue 27's target against BLASFEO's dgemm.
const KERNEL_SIZES: [usize; 2] = [64, 128];

/// The LQR sizes, each with its phases, the general stage's backward pass where a fixed-size
/// kernel covers it, the in-cache sweep and the peers' figures; and the dgemm peak, measured
/// before each size and after them (the largest measurement is the one the fractions are
/// taken against).
pub(crate) fn lqr_phases(quick: bool, peers: &Peers) -> Result<(Vec<PhaseCase>, Peak), BenchError> {
    let (peak_size, peak_reps) = if quick { (256, 3) } else { (256, 15) };
    let mut peaks = Vec::new();
    let (mut faer_best, mut kernel_best) = (0.0f64, 0.0f64);
    let mut kernel_sizes: Vec<(usize, f64)> = KERNEL_SIZES.iter().map(|&n| (n, 0.0)).collect();
    let mut measure_peak = |peaks: &mut Vec<f64>| {
        let (f, k) = (
            peak(peak_size, peak_reps),
            kernel_peak(peak_size, peak_reps),
        );
        faer_best = faer_best.max(f);
        kernel_best = kernel_best.max(k);
        peaks.push(f.max(k));
        for (n, best) in &mut kernel_sizes {
            *best = best.max(kernel_peak(*n, peak_reps * (256 / *n).pow(2)));
        }
    };
    let all = [(4, 1), (12, 4), (50, 25), (100, 50)];
    let sizes = if quick { &all[..2] } else { &all[..] };
    let mut phases = Vec::new();
    for &(nx, nu) in sizes {
        measure_peak(&mut peaks);
        phases.push(lqr_phase(quick, nx, nu, peers)?);
    }
    measure_peak(&mut peaks);
    let pk = Peak {
        size: peak_size,
        gflops: peaks.iter().copied().fold(0.0, f64::max),
        measurements: peaks,
        faer_gflops: faer_best,
        kernel_gflops: kernel_best,
        kernel_sizes,
        kernel_isa: stagewise::linalg::kernels::isa().name().into(),
    };
    for p in &mut phases {
        p.fraction_of_peak = p.backward_gflops / pk.gflops;
        p.in_cache_fraction_of_peak = p.in_cache_gflops / pk.gflops;
    }
    Ok((phases, pk))
}

/// One LQR size (T = 100), the fractions of peak left to fill.
fn lqr_phase(quick: bool, nx: usize, nu: usize, peers: &Peers) -> Result<PhaseCase, BenchError> {
    let lqr = |t: &str| {
        build(
            "lqr",
            &[
                ("nx", nx.to_string()),
                ("nu", nu.to_string()),
                ("T", t.into()),
            ],
        )
    };
    let b = lqr("100")?;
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
        let general = b.visit(Phases {
            reps,
            fixed_size_kernels: false,
        })?;
        Some(general.1)
    } else {
        None
    };
    let one = b.visit(LqrOneStep)?;
    let gflops = backward_flops(nx, nu, 100) / bw.median / 1e9;
    let sqrt_stages = b.visit(SquareRootStages)?;
    let hpipm = peers.hpipm(nx, nu);
    let croc = peers.crocoddyl_backward(nx, nu);
    let hot = lqr("2")?.visit(RepeatedBackward { reps: reps * 20 })?;
    let hot_best = hot.iter().copied().fold(f64::INFINITY, f64::min);
    let hot_gflops = backward_flops(nx, nu, 2) / hot_best / 1e9;
    Ok(PhaseCase {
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
        crocoddyl_backward: croc,
        speedup_vs_crocoddyl: croc.map(|c| c / bw.median),
        iteration_speedup_vs_crocoddyl: croc.map(|c| c / it.median),
        converged_in_one_iteration: Some(one),
    })
}

/// iLQR and DDP on the solve cases, per iteration and to convergence.
pub(crate) fn solve_cases(quick: bool, peers: &Peers) -> Result<Vec<SolveCase>, BenchError> {
    let mut solves = Vec::new();
    let cases: Vec<(&str, Overrides)> = if quick {
        vec![("pendulum", vec![("T", "20".into())])]
    } else {
        vec![
            ("tp3", vec![]),
            ("tp4", vec![]),
            ("pendulum", vec![]),
            ("cartpole", vec![]),
        ]
    };
    for (name, set) in cases {
        let b = build(name, &set)?;
        for method in [Method::Ilqr, Method::Ddp] {
            let s = b.visit(SolveTime { method })?;
            solves.push(SolveCase {
                case: name.into(),
                method: method.name().into(),
                per_iteration: s.per_iteration,
                iterations: s.iterations,
                to_convergence: s.to_convergence,
                gradient_check: s.gradient_check,
                converged: s.converged,
                crocoddyl_per_iteration: if quick {
                    None
                } else {
                    peers.crocoddyl_per_iteration(name)
                },
            });
        }
    }
    Ok(solves)
}

/// One iteration's time over horizons from 10 to 100000 (the Riccati step, and the sparse
/// KKT step of the LQR up to 10000).
pub(crate) fn scaling_cases(quick: bool) -> Result<Vec<ScalingCase>, BenchError> {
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
    Ok(scaling)
}

/// The derivatives and the iteration on one thread and on `threads` (default: all cores),
/// and the engine's own choice.
pub(crate) fn thread_cases(
    quick: bool,
    threads: Option<usize>,
) -> Result<Vec<ThreadsCase>, BenchError> {
    let mut par = Vec::new();
    let lqr4 =
        |t: &str| -> Overrides { vec![("nx", "4".into()), ("nu", "1".into()), ("T", t.into())] };
    let cases: Vec<(&str, Overrides)> = if quick {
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
    for (name, set) in cases {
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
    Ok(par)
}

/// The iteration and the backward pass with control limits against without, at the limited
/// optimum.
pub(crate) fn limit_cases(quick: bool) -> Result<Vec<LimitsCase>, BenchError> {
    let mut limits = Vec::new();
    let cases: &[(&str, f64)] = if quick {
        &[("pendulum", 4.0)]
    } else {
        &[("pendulum", 4.0), ("cartpole", 20.0)]
    };
    for &(name, umax) in cases {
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
    Ok(limits)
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
