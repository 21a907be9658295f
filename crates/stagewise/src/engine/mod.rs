//! The Riccati engine: one backward sweep and one forward pass, configured by [`Options`].
//!
//! Each iteration at the nominal trajectory `(x̄, ū)`:
//!
//! 1. [`Solver::compute_derivatives`]: `f_x, f_u, c_x, c_u, c_xx, c_ux, c_uu` of every stage,
//!    the terminal derivatives, the costate `λ_T = C_T,x`, `λ_t = c_x + f_x' λ_{t+1}` and the
//!    exact gradient `dJ/du_t = c_u + f_u' λ_{t+1}`;
//! 2. [`Solver::backward_pass`]: from `v_T = C_T,x`, `S_T = C_T,xx`,
//!
//!    ```text
//!    Q_x  = c_x  + f_x' v_{t+1}              Q_u  = c_u  + f_u' v_{t+1}
//!    Q_xx = c_xx + f_x' S_{t+1} f_x + w·f_xx
//!    Q_ux = c_ux + f_u' S_{t+1} f_x + w·f_ux
//!    Q_uu = c_uu + f_u' S_{t+1} f_u + w·f_uu
//!    k = -Q̃_uu^{-1} Q_u,   K = -Q̃_uu^{-1} Q̃_ux
//!    v_t = Q_x + K' Q_uu k + K' Q_u + Q_ux' k
//!    S_t = Q_xx + K' Q_uu K + K' Q_ux + Q_ux' K   (symmetrized)
//!    ```
//!
//!    with `w` chosen by [`Curvature`] and `Q̃` the regularized blocks ([`Regularization`]).
//!    Without a Levenberg-Marquardt shift μ the gains solve with the matrix of the value
//!    function (`Q_uu`, or the shifted `Q̃_uu` of the shift schemes) and `Q̃_ux = Q_ux`, so the
//!    sweep uses the equal short forms `v_t = Q_x + Q_ux' k`, `S_t = Q_xx + Q_ux' K`.
//!    Systems with `nx <= 16`, `nu <= 8` run each stage in a fixed-size kernel
//!    ([`Options::fixed_size_kernels`]) that computes the same equations;
//!    the predicted change is `dJ(a) = a d1 + a²/2 d2`, `d1 = sum k'Q_u`, `d2 = sum k'Q̃_uu k`
//!    (`Q̃_uu = Q_uu` when unregularized);
//! 3. [`Solver::try_step`]: the forward pass of [`Propagation`] for a step size `a`;
//! 4. [`Solver::accept_step`].
//!
//! [`Solver::solve`] runs these with the line search and the stopping rules. Everything is
//! allocated in [`Solver::new`]; an iteration allocates nothing.

mod fixed;
pub mod kkt;
pub(crate) mod linalg;
pub mod options;
mod parallel;
pub mod trace;

use crate::error::SolverError;
use crate::model::blocks::MatStack;
use crate::model::{zeros, DynamicsHessian, Problem, StageDerivatives, TerminalDerivatives};
use crate::observer::Observer;
use crate::Differentiable;
use faer::reborrow::ReborrowMut;
use faer::{Accum, Mat, MatMut, MatRef};
use linalg::{mm, QuuFactor};
use options::{AlphaStart, Curvature, Options, Propagation, Regularization, StepSolver};
use std::time::Instant;
use trace::{ConvergedBy, IterationRecord, SolveResult, Status};

fn col(v: &[f64]) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(v, v.len(), 1)
}
fn col_mut(v: &mut [f64]) -> MatMut<'_, f64> {
    let n = v.len();
    MatMut::from_column_major_slice_mut(v, n, 1)
}
/// `Err` naming the first non-finite derivative block of stage `stage`, if any.
fn finite(what: Option<&'static str>, stage: usize, iteration: usize) -> Result<(), SolverError> {
    match what {
        Some(what) => Err(SolverError::NonFiniteDerivative {
            what,
            stage,
            iteration,
        }),
        None => Ok(()),
    }
}

/// `Err` for the first stage whose evaluation found a non-finite block: checked in stage
/// order, so the error names the same stage whatever the number of threads.
fn first_bad_stage(flags: &[Option<&'static str>], iteration: usize) -> Result<(), SolverError> {
    flags
        .iter()
        .enumerate()
        .try_for_each(|(t, what)| finite(*what, t, iteration))
}

/// `dst = src` column by column (faer's generic copy costs more than the copy for tiny blocks).
fn copy(dst: &mut Mat<f64>, src: &Mat<f64>) {
    for j in 0..src.ncols() {
        dst.col_as_slice_mut(j).copy_from_slice(src.col_as_slice(j));
    }
}

/// Makes `a` exactly symmetric by copying its lower triangle onto the upper one (the two
/// differ by rounding only). One strided read and one contiguous write per pair: half the
/// memory traffic of averaging the two, and 1.7x faster at n = 100.
fn symmetrize(mut a: MatMut<'_, f64>) {
    let n = a.nrows();
    for j in 1..n {
        for i in 0..j {
            a[(i, j)] = a[(j, i)];
        }
    }
}

/// Whether a fixed-size stage kernel covers systems of `nx` states and `nu` controls (then
/// [`Options::fixed_size_kernels`] selects it): `nx <= 16` and `nu <= 8`.
pub fn fixed_size_kernel_covers(nx: usize, nu: usize) -> bool {
    fixed::kernel(nx, nu).is_some()
}

/// `out = c + f' w`: `Q_x`, `Q_u` of the sweep (`w = v_{t+1}`), the costate and the gradient
/// (`w = λ_{t+1}`). Small `f` by one dot product per column, directly rather than through
/// [`mm`]'s copy-then-add (4x1 LQR derivatives 9.6 against 11.2 us); large `f` by faer's
/// matrix-vector product, which runs several columns at once (n = 100: 2.6 against 4.6 us
/// per stage for column dots).
fn first_order(out: &mut [f64], c: &[f64], f: MatRef<'_, f64>, w: &[f64]) {
    if f.nrows() * f.ncols() <= linalg::SMALL {
        for (j, (o, c)) in out.iter_mut().zip(c).enumerate() {
            *o = c + linalg::dot(crate::model::col_slice(f, j), w);
        }
    } else {
        out.copy_from_slice(c);
        mm(col_mut(out), Accum::Add, f.transpose(), col(w), 1.0);
    }
}

/// Bytes of stage-derivative buffers that one thread evaluates before running the costate step
/// over them, from the last block of stages back: about an eighth of the 2 MiB L2.
const DERIVATIVE_BLOCK_BYTES: usize = 256 * 1024;

/// The costate recursion `λ_t = c_x + f_x' λ_{t+1}` and the gradient
/// `∂J/∂u_t = c_u + f_u' λ_{t+1}` (in `du`, one stage at a time) for `t` from `hi - 1` down
/// to `lo`; returns `gmax` updated with the gradient's largest |entry|. `λ_hi` must be there.
fn costate_pass(
    costate: &mut [f64],
    du: &mut [f64],
    derivs: &[StageDerivatives],
    nx: usize,
    (lo, hi): (usize, usize),
    mut gmax: f64,
) -> f64 {
    for t in (lo..hi).rev() {
        let (head, tail) = costate.split_at_mut((t + 1) * nx);
        let lam_next = &tail[..nx];
        let d = &derivs[t];
        first_order(&mut head[t * nx..], d.cx(), d.fx(), lam_next);
        first_order(du, d.cu(), d.fu(), lam_next);
        gmax = du.iter().fold(gmax, |a, g| a.max(g.abs()));
    }
    gmax
}

/// `out = c + f' (S g)`: `Q_xx`, `Q_ux`, `Q_uu` without the curvature term (`sg = S_{t+1} f_x`
/// or `S_{t+1} f_u`).
fn second_order(mut out: MatMut<'_, f64>, c: MatRef<'_, f64>, f: MatRef<'_, f64>, sg: &Mat<f64>) {
    out.copy_from(c);
    mm(out, Accum::Add, f.transpose(), sg.as_ref(), 1.0);
}

/// `δx ← f_x δx + f_u δu`, the linearized dynamics of stage `d` (`scratch`: nx).
fn linear_step(d: &StageDerivatives, dx: &mut Vec<f64>, du: &[f64], scratch: &mut Vec<f64>) {
    mm(col_mut(scratch), Accum::Replace, d.fx(), col(dx), 1.0);
    mm(col_mut(scratch), Accum::Add, d.fu(), col(du), 1.0);
    std::mem::swap(dx, scratch);
}

/// Scratch of one stage of the backward sweep.
struct Sweep {
    qx: Mat<f64>,
    qu: Mat<f64>,
    qux: Mat<f64>,
    quu: Mat<f64>,
    quu_r: Mat<f64>,
    qux_r: Mat<f64>,
    sfx: Mat<f64>,
    sfu: Mat<f64>,
    quu_k: Mat<f64>,
    quu_kk: Mat<f64>,
    factor: QuuFactor,
}

/// Why a backward sweep did not produce a step.
enum SweepOutcome {
    Done,
    /// Levenberg-Marquardt: `Q̃_uu` not positive definite at this stage
    NotPositiveDefinite,
    /// `Q_uu` has a non-finite entry: the iterates diverged
    NonFinite,
}

/// The solver: a problem, its options and every buffer an iteration needs.
pub struct Solver<'p, M: Differentiable> {
    problem: &'p Problem<M>,
    opts: Options,
    nx: usize,
    nu: usize,
    horizon: usize,
    ws: M::Workspace,
    stages: parallel::Stages<M::Workspace>,
    // the iterate and the candidate
    xs: Vec<f64>,
    us: Vec<f64>,
    stage_costs: Vec<f64>,
    cost: f64,
    xs_new: Vec<f64>,
    us_new: Vec<f64>,
    stage_costs_new: Vec<f64>,
    cost_new: f64,
    // the best iterate
    xs_best: Vec<f64>,
    us_best: Vec<f64>,
    cost_best: f64,
    // derivatives at the iterate
    derivs: Vec<StageDerivatives>,
    /// per stage: the first non-finite derivative block of the last evaluation, if any
    non_finite: Vec<Option<&'static str>>,
    hess: Vec<DynamicsHessian>,
    term: TerminalDerivatives,
    costate: Vec<f64>,
    multipliers: Vec<f64>,
    have_multipliers: bool,
    gradient_norm: f64,
    derivatives_fresh: bool,
    // the QP solution
    k: Vec<f64>,
    gains: MatStack,
    v: Vec<f64>,
    s: MatStack,
    d1: f64,
    d2: f64,
    dx: Vec<f64>,
    dxn: Vec<f64>,
    du: Vec<f64>,
    qp_multipliers: Vec<f64>,
    qp_du: Vec<f64>,
    qp_fresh: bool,
    sweep: Sweep,
    /// the fixed-size stage kernel for this (nx, nu), if one covers it and it is enabled
    fixed: Option<fixed::Kernel>,
    kkt: Option<kkt::KktSystem>,
    // diagnostics of the last sweep
    min_eig: f64,
    not_pd: usize,
    reg_used: f64,
    sweeps: usize,
    quu_eigs: Vec<f64>,
    quu_profile: Option<Vec<f64>>,
    // state of the iteration
    mu: f64,
    mu_delta: f64,
    alpha_last: f64,
    gauss_newton_now: bool,
    iteration: usize,
    trace: Vec<IterationRecord>,
    status: Option<Status>,
}

impl<'p, M: Differentiable> Solver<'p, M> {
    /// Validates the options and the initial controls (`T*nu`, stage-major), allocates every
    /// buffer and rolls out the initial trajectory.
    pub fn new(
        problem: &'p Problem<M>,
        options: Options,
        initial_controls: &[f64],
    ) -> Result<Self, SolverError> {
        options.validate()?;
        problem.check_controls(initial_controls)?;
        let (nx, nu, horizon) = (problem.nx(), problem.nu(), problem.horizon());
        let mut ws = problem.model().workspace();
        let stages =
            parallel::Stages::new(options.threads, horizon, || problem.model().workspace())
                .map_err(|reason| SolverError::InvalidOption {
                    field: "threads",
                    reason,
                })?;
        let mut xs = vec![0.0; (horizon + 1) * nx];
        let mut stage_costs = vec![0.0; horizon + 1];
        let cost = problem.rollout_into(initial_controls, &mut xs, &mut stage_costs, &mut ws)?;
        let mu = match options.regularization {
            Regularization::LevenbergMarquardt { initial, .. } => initial,
            _ => 0.0,
        };
        let kkt = (options.step == StepSolver::Kkt).then(|| kkt::KktSystem::new(nx, nu, horizon));
        let max_iter = options.stopping.max_iterations;
        let gauss_newton_only = options.curvature == Curvature::GaussNewton;
        Ok(Self {
            problem,
            opts: options,
            nx,
            nu,
            horizon,
            ws,
            stages,
            xs_new: xs.clone(),
            xs_best: xs.clone(),
            xs,
            us: initial_controls.to_vec(),
            us_new: initial_controls.to_vec(),
            us_best: initial_controls.to_vec(),
            stage_costs_new: stage_costs.clone(),
            stage_costs,
            cost,
            cost_new: cost,
            cost_best: cost,
            non_finite: vec![None; horizon],
            derivs: (0..horizon)
                .map(|_| StageDerivatives::zeros(nx, nu))
                .collect(),
            // w·f_zz enters only the curvatures other than Gauss-Newton (iLQR never reads it:
            // at nx = 4 its three blocks were a quarter of the solver's memory per stage)
            hess: if gauss_newton_only {
                Vec::new()
            } else {
                (0..horizon)
                    .map(|_| DynamicsHessian::zeros(nx, nu))
                    .collect()
            },
            term: TerminalDerivatives::zeros(nx),
            costate: vec![0.0; (horizon + 1) * nx],
            multipliers: vec![0.0; (horizon + 1) * nx],
            have_multipliers: false,
            gradient_norm: f64::NAN,
            derivatives_fresh: false,
            k: vec![0.0; horizon * nu],
            gains: MatStack::zeros(horizon, nu, nx),
            v: vec![0.0; (horizon + 1) * nx],
            s: MatStack::zeros(horizon + 1, nx, nx),
            d1: 0.0,
            d2: 0.0,
            dx: vec![0.0; nx],
            dxn: vec![0.0; nx],
            du: vec![0.0; nu],
            qp_multipliers: vec![0.0; (horizon + 1) * nx],
            qp_du: vec![0.0; horizon * nu],
            qp_fresh: false,
            sweep: Sweep {
                qx: zeros(nx, 1),
                qu: zeros(nu, 1),
                qux: zeros(nu, nx),
                quu: zeros(nu, nu),
                quu_r: zeros(nu, nu),
                qux_r: zeros(nu, nx),
                sfx: zeros(nx, nx),
                sfu: zeros(nx, nu),
                quu_k: zeros(nu, 1),
                quu_kk: zeros(nu, nx),
                factor: QuuFactor::new(nu, nx),
            },
            fixed: if options.fixed_size_kernels {
                fixed::kernel(nx, nu)
            } else {
                None
            },
            kkt,
            min_eig: f64::NAN,
            not_pd: 0,
            reg_used: 0.0,
            sweeps: 0,
            quu_eigs: vec![0.0; horizon * nu],
            quu_profile: None,
            mu,
            mu_delta: 1.0,
            alpha_last: 1.0,
            gauss_newton_now: options.curvature == Curvature::GaussNewton,
            iteration: 0,
            trace: Vec::with_capacity(max_iter + 1),
            status: None,
        })
    }

    /// The options.
    pub fn options(&self) -> &Options {
        &self.opts
    }
    /// `J` of the current iterate.
    pub fn cost(&self) -> f64 {
        self.cost
    }
    /// The current states `(T+1)*nx`.
    pub fn states(&self) -> &[f64] {
        &self.xs
    }
    /// The current controls `T*nu`.
    pub fn controls(&self) -> &[f64] {
        &self.us
    }
    /// The costate `λ_0..λ_T` (`(T+1)*nx`) of the last [`compute_derivatives`](Self::compute_derivatives).
    pub fn costate(&self) -> &[f64] {
        &self.costate
    }
    /// Whether [`compute_derivatives`](Self::compute_derivatives) evaluates the stages on
    /// several threads: as [`Options::threads`] asks, or, when it is `None`, as chosen from the
    /// first evaluation (serial until then; see [`Options::threads`]).
    pub fn parallel_derivatives(&self) -> bool {
        !self.stages.is_serial()
    }
    /// `max_t ||c_u + f_u' λ_{t+1}||_∞` of the last [`compute_derivatives`](Self::compute_derivatives).
    pub fn gradient_norm(&self) -> f64 {
        self.gradient_norm
    }
    /// The exact gradient `dJ/du_t = c_u + f_u' λ_{t+1}` (`T*nu`), into `out`.
    pub fn gradient(&self, out: &mut [f64]) {
        let (nx, nu) = (self.nx, self.nu);
        for t in 0..self.horizon {
            first_order(
                &mut out[t * nu..(t + 1) * nu],
                self.derivs[t].cu(),
                self.derivs[t].fu(),
                &self.costate[(t + 1) * nx..(t + 2) * nx],
            );
        }
    }
    /// Feedforward `k_t` of the last sweep.
    pub fn feedforward(&self, t: usize) -> &[f64] {
        &self.k[t * self.nu..(t + 1) * self.nu]
    }
    /// Feedback `K_t` (nu×nx) of the last sweep.
    pub fn feedback(&self, t: usize) -> MatRef<'_, f64> {
        self.gains.get(t)
    }
    /// Value gradient `v_t` of the last sweep.
    pub fn value_gradient(&self, t: usize) -> &[f64] {
        &self.v[t * self.nx..(t + 1) * self.nx]
    }
    /// Value Hessian `S_t` of the last sweep.
    pub fn value_hessian(&self, t: usize) -> MatRef<'_, f64> {
        self.s.get(t)
    }
    /// `(d1, d2)` of the last sweep: `dJ(a) = a d1 + a²/2 d2`.
    pub fn expected_change_terms(&self) -> (f64, f64) {
        (self.d1, self.d2)
    }
    /// `dJ(a)`.
    pub fn expected_change(&self, alpha: f64) -> f64 {
        alpha * self.d1 + 0.5 * alpha * alpha * self.d2
    }
    /// The derivatives of stage `t` at the current iterate.
    pub fn stage_derivatives(&self, t: usize) -> &StageDerivatives {
        &self.derivs[t]
    }
    /// The weights `w_{t+1}` the next sweep uses for stage `t`, if they are known before the
    /// sweep (costate or multipliers; `None` for Gauss-Newton and DDP).
    pub fn curvature_weights(&self, t: usize) -> Option<&[f64]> {
        let nx = self.nx;
        match self.curvature_now() {
            Curvature::Costate => Some(&self.costate[(t + 1) * nx..(t + 2) * nx]),
            Curvature::Multipliers => {
                let src = if self.have_multipliers {
                    &self.multipliers
                } else {
                    &self.costate
                };
                Some(&src[(t + 1) * nx..(t + 2) * nx])
            }
            _ => None,
        }
    }
    /// The multipliers `λ_t = v_t + S_t δx_t` of the last QP solution (`(T+1)*nx`).
    pub fn qp_multipliers(&mut self) -> &[f64] {
        if !self.qp_fresh {
            self.compute_qp_multipliers();
        }
        &self.qp_multipliers
    }
    /// The control step `δu_t = k_t + K_t δx_t` of the last QP solution along the linearized
    /// dynamics (`T*nu`): the full (a = 1) step of the QP.
    pub fn qp_step(&mut self) -> &[f64] {
        if !self.qp_fresh {
            self.compute_qp_multipliers();
        }
        &self.qp_du
    }

    fn curvature_now(&self) -> Curvature {
        if self.gauss_newton_now {
            Curvature::GaussNewton
        } else {
            self.opts.curvature
        }
    }

    /// Evaluates every stage's derivatives at the current iterate, the terminal derivatives,
    /// the costate and the gradient; and, for the costate and multiplier curvatures, the
    /// contractions `w·f_zz`.
    pub fn compute_derivatives(&mut self) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let model = self.problem.model();
        let it = self.iteration;
        let t_end = self.horizon;
        self.term.clear();
        model.terminal_derivatives(&self.xs[t_end * nx..], &mut self.term, &mut self.ws);
        self.costate[t_end * nx..].copy_from_slice(self.term.x());
        let mut gmax = 0.0f64;
        let (xs, us) = (&self.xs, &self.us);
        let eval = |t: usize, d: &mut StageDerivatives, ws: &mut M::Workspace| {
            d.clear();
            model.derivatives(
                t,
                &xs[t * nx..(t + 1) * nx],
                &us[t * nu..(t + 1) * nu],
                d,
                ws,
            );
        };
        // with the thread count left to the solver, the first evaluation runs serially and
        // is timed to choose between one thread and all cores
        let timed = self.stages.undecided().then(Instant::now);
        let stage_bytes = self.derivs[0].bytes();
        if self.stages.is_serial() {
            // blocks of stages from the last block back, each evaluated in stage order and
            // then swept by the costate step while its derivatives are still in cache (a
            // separate pass over all stages cost 35-40% of the derivatives of the 4x1 LQR at
            // T = 10^4)
            let block = (DERIVATIVE_BLOCK_BYTES / stage_bytes).max(1);
            let mut hi = t_end;
            while hi > 0 {
                let lo = hi.saturating_sub(block);
                for t in lo..hi {
                    eval(t, &mut self.derivs[t], &mut self.ws);
                }
                // checked after the whole block: read right after the model's stores, the
                // check waited on them (4x1 LQR derivatives: 8.2 against 7.6 us at T = 100)
                for t in lo..hi {
                    self.non_finite[t] = self.derivs[t].first_non_finite();
                }
                gmax = costate_pass(
                    &mut self.costate,
                    &mut self.du,
                    &self.derivs,
                    nx,
                    (lo, hi),
                    gmax,
                );
                hi = lo;
            }
        } else {
            self.stages
                .for_each(&mut self.derivs, &mut self.non_finite, |t, d, ws| {
                    eval(t, d, ws);
                    d.first_non_finite()
                });
            gmax = costate_pass(
                &mut self.costate,
                &mut self.du,
                &self.derivs,
                nx,
                (0, t_end),
                gmax,
            );
        }
        if let Some(start) = timed {
            let seconds = start.elapsed().as_secs_f64();
            self.stages.decide(seconds, t_end, stage_bytes);
        }
        // the stages' errors first (in stage order, whatever the evaluation order), then the
        // terminal one
        first_bad_stage(&self.non_finite, it)?;
        finite(self.term.first_non_finite(), t_end, it)?;
        self.gradient_norm = gmax;
        // contractions known before the sweep
        if matches!(
            self.curvature_now(),
            Curvature::Costate | Curvature::Multipliers
        ) {
            let src = if self.curvature_now() == Curvature::Multipliers && self.have_multipliers {
                &self.multipliers
            } else {
                &self.costate
            };
            let (xs, us) = (&self.xs, &self.us);
            self.stages
                .for_each(&mut self.hess, &mut self.non_finite, |t, h, ws| {
                    h.clear();
                    model.dynamics_hessian(
                        t,
                        &xs[t * nx..(t + 1) * nx],
                        &us[t * nu..(t + 1) * nu],
                        &src[(t + 1) * nx..(t + 2) * nx],
                        h,
                        ws,
                    );
                    h.first_non_finite()
                });
            first_bad_stage(&self.non_finite, it)?;
        }
        self.derivatives_fresh = true;
        Ok(())
    }

    /// Computes the QP step: the backward Riccati sweep (with the Levenberg-Marquardt retries
    /// it needs) or, for [`StepSolver::Kkt`], the sparse KKT solve. `Ok(None)` when a step was
    /// computed, `Ok(Some(status))` when it could not be (μ limit, divergence).
    pub fn backward_pass(&mut self) -> Result<Option<Status>, SolverError> {
        self.sweeps = 0;
        if self.opts.step == StepSolver::Kkt {
            self.sweeps = 1;
            return self.kkt_step().map(|_| None);
        }
        loop {
            self.sweeps += 1;
            match self.sweep()? {
                SweepOutcome::Done => return Ok(None),
                SweepOutcome::NonFinite => return Ok(Some(Status::Diverged)),
                SweepOutcome::NotPositiveDefinite => {
                    if !self.increase_mu() {
                        return Ok(Some(Status::RegularizationLimit));
                    }
                }
            }
        }
    }

    fn increase_mu(&mut self) -> bool {
        if let Regularization::LevenbergMarquardt {
            min, max, factor, ..
        } = self.opts.regularization
        {
            self.mu_delta = (self.mu_delta * factor).max(factor);
            self.mu = (self.mu * self.mu_delta).max(min);
            self.mu <= max
        } else {
            false
        }
    }

    fn decrease_mu(&mut self) {
        if let Regularization::LevenbergMarquardt { min, factor, .. } = self.opts.regularization {
            self.mu_delta = (self.mu_delta / factor).min(1.0 / factor);
            self.mu *= self.mu_delta;
            if self.mu < min {
                self.mu = 0.0;
            }
        }
    }

    fn sweep(&mut self) -> Result<SweepOutcome, SolverError> {
        let (nx, nu, t_end) = (self.nx, self.nu, self.horizon);
        let curvature = self.curvature_now();
        let record_eigs =
            self.opts.quu_eigenvalues || self.opts.quu_profile_iteration == Some(self.iteration);
        let it = self.iteration;
        self.v[t_end * nx..].copy_from_slice(self.term.x());
        self.s.get_mut(t_end).copy_from(self.term.xx());
        self.d1 = 0.0;
        self.d2 = 0.0;
        self.min_eig = if record_eigs { f64::INFINITY } else { f64::NAN };
        self.not_pd = 0;
        self.reg_used = match self.opts.regularization {
            Regularization::LevenbergMarquardt { .. } => self.mu,
            _ => 0.0,
        };
        for t in (0..t_end).rev() {
            let d = &self.derivs[t];
            let sw = &mut self.sweep;
            let (v_lo, v_hi) = self.v.split_at_mut((t + 1) * nx);
            let v_next = &v_hi[..nx];
            let (mut st, s_next) = self.s.split_next_cols(t);
            // DDP: w = v_{t+1}, evaluated now
            if curvature == Curvature::ValueGradient {
                let h = &mut self.hess[t];
                h.clear();
                self.problem.model().dynamics_hessian(
                    t,
                    &self.xs[t * nx..(t + 1) * nx],
                    &self.us[t * nu..(t + 1) * nu],
                    v_next,
                    h,
                    &mut self.ws,
                );
                finite(h.first_non_finite(), t, it)?;
            }
            if let (Some(kernel), false) = (self.fixed, record_eigs) {
                let inp = fixed::StageIn {
                    d,
                    h: (curvature != Curvature::GaussNewton).then(|| &self.hess[t]),
                    s_next,
                    v_next,
                    mu: self.mu,
                };
                let mut out = fixed::StageOut {
                    k: &mut self.k[t * nu..(t + 1) * nu],
                    gain: self.gains.cols_mut(t),
                    v: &mut v_lo[t * nx..],
                    s: st.rb(),
                };
                match kernel(&inp, &mut out) {
                    fixed::Outcome::Done { d1, d2, quu_not_pd } => {
                        self.d1 += d1;
                        self.d2 += d2;
                        self.not_pd += usize::from(quu_not_pd);
                        continue;
                    }
                    fixed::Outcome::NonFinite => return Ok(SweepOutcome::NonFinite),
                    // the general stage below handles it (fallbacks, diagnostics)
                    fixed::Outcome::NotPositiveDefinite => {}
                }
            }
            let (mut st, s_next) = (st.mat(), s_next.mat());
            // Q_x, Q_u
            first_order(sw.qx.col_as_slice_mut(0), d.cx(), d.fx(), v_next);
            first_order(sw.qu.col_as_slice_mut(0), d.cu(), d.fu(), v_next);
            // S f_x, S f_u
            mm(sw.sfx.as_mut(), Accum::Replace, s_next, d.fx(), 1.0);
            mm(sw.sfu.as_mut(), Accum::Replace, s_next, d.fu(), 1.0);
            // Q_xx is formed in S_t's buffer, which the value update below completes
            second_order(st.rb_mut(), d.cxx(), d.fx(), &sw.sfx);
            second_order(sw.qux.as_mut(), d.cux(), d.fu(), &sw.sfx);
            second_order(sw.quu.as_mut(), d.cuu(), d.fu(), &sw.sfu);
            if curvature != Curvature::GaussNewton {
                let h = &self.hess[t];
                st += h.xx();
                sw.qux += h.ux();
                sw.quu += h.uu();
            }
            // Q_xx is not symmetrized: S_t is, and symmetrizing is linear
            symmetrize(sw.quu.as_mut());
            if !crate::model::all_finite(&sw.quu) {
                return Ok(SweepOutcome::NonFinite);
            }
            // diagnostics on the unregularized Q_uu
            // μ > 0 only under Levenberg-Marquardt: then Q̃_uu differs from Q_uu
            let unshifted = self.mu == 0.0;
            let lmin = if record_eigs {
                let l = sw.factor.eigen(sw.quu.as_ref(), false);
                for i in 0..nu {
                    self.quu_eigs[t * nu + i] = sw.factor.evals[(i, 0)];
                }
                self.min_eig = self.min_eig.min(l);
                if !(l > 0.0) {
                    self.not_pd += 1;
                }
                l
            } else {
                // counted below from the factorization when Q̃_uu = Q_uu (no shift in force)
                if !unshifted && !sw.factor.cholesky(&sw.quu) {
                    self.not_pd += 1;
                }
                f64::NAN
            };
            let count_from_factor = !record_eigs && unshifted;
            // regularized blocks and the factorization
            if !unshifted {
                copy(&mut sw.quu_r, &sw.quu);
                copy(&mut sw.qux_r, &sw.qux);
                mm(
                    sw.quu_r.as_mut(),
                    Accum::Add,
                    d.fu().transpose(),
                    d.fu(),
                    self.mu,
                );
                mm(
                    sw.qux_r.as_mut(),
                    Accum::Add,
                    d.fu().transpose(),
                    d.fx(),
                    self.mu,
                );
                for i in 0..nu {
                    sw.quu_r[(i, i)] += self.mu;
                }
            }
            let chol_ok = sw
                .factor
                .cholesky(if unshifted { &sw.quu } else { &sw.quu_r });
            if !chol_ok && unshifted {
                // the fallbacks below work on Q̃_uu
                copy(&mut sw.quu_r, &sw.quu);
            }
            if count_from_factor && !chol_ok {
                self.not_pd += 1;
            }
            match self.opts.regularization {
                Regularization::LevenbergMarquardt { .. } => {
                    if !chol_ok {
                        return Ok(SweepOutcome::NotPositiveDefinite);
                    }
                }
                Regularization::None => {
                    if !chol_ok {
                        if !sw.factor.eigen(sw.quu_r.as_ref(), true).is_finite() {
                            return Ok(SweepOutcome::NonFinite);
                        }
                        let (amin, amax) = sw.factor.abs_eigenvalue_range();
                        if !(amin > 1e-13 * amax.max(1.0)) {
                            return Err(SolverError::SingularQuu {
                                stage: t,
                                iteration: it,
                                min_abs_eigenvalue: amin,
                                max_abs_eigenvalue: amax,
                            });
                        }
                        sw.factor.use_eigen();
                    }
                }
                Regularization::ShiftIfIndefinite { margin } => {
                    if !chol_ok {
                        let l = if lmin.is_nan() {
                            sw.factor.eigen(sw.quu.as_ref(), false)
                        } else {
                            lmin
                        };
                        if !l.is_finite() {
                            return Ok(SweepOutcome::NonFinite);
                        }
                        // the shifted Q_uu's smallest eigenvalue: the margin, but at least
                        // 1e-3 of the largest |eigenvalue|, so that Q̃_uu^{-1} stays bounded
                        let lmax = sw.factor.abs_eigenvalue_range().1;
                        let floor = margin.max(1e-3 * lmax);
                        let beta = (-l).max(0.0) + floor;
                        for i in 0..nu {
                            sw.quu_r[(i, i)] += beta;
                        }
                        self.reg_used = self.reg_used.max(beta);
                        if !sw.factor.cholesky(&sw.quu_r) {
                            // rounding: shift by the margin once more
                            for i in 0..nu {
                                sw.quu_r[(i, i)] += margin.max(1e-12 * beta);
                            }
                            if !sw.factor.cholesky(&sw.quu_r) {
                                return Err(SolverError::SingularQuu {
                                    stage: t,
                                    iteration: it,
                                    min_abs_eigenvalue: l.abs(),
                                    max_abs_eigenvalue: beta,
                                });
                            }
                        }
                    }
                }
                Regularization::EigenShift { delta } => {
                    if !chol_ok {
                        if !sw.factor.eigen(sw.quu_r.as_ref(), true).is_finite() {
                            return Ok(SweepOutcome::NonFinite);
                        }
                        let lmax = sw.factor.abs_eigenvalue_range().1;
                        let floor = delta.max(1e-3 * lmax);
                        for i in 0..nu {
                            let l = sw.factor.evals[(i, 0)];
                            let lm = l.abs().max(floor);
                            self.reg_used = self.reg_used.max(lm - l);
                            sw.factor.evals[(i, 0)] = lm;
                        }
                        sw.factor.use_eigen();
                    }
                }
            }
            // gains (Q̃_ux = Q_ux without a μ shift)
            let qux_r = if unshifted { &sw.qux } else { &sw.qux_r };
            let kt = &mut self.k[t * nu..(t + 1) * nu];
            sw.factor.solve_neg(sw.qu.as_ref(), col_mut(kt));
            sw.factor.solve_neg(qux_r.as_ref(), self.gains.get_mut(t));
            let gk = self.gains.get(t);
            let kt_ref: &[f64] = kt;
            self.d1 += kt_ref
                .iter()
                .zip(sw.qu.col_as_slice(0))
                .map(|(a, b)| a * b)
                .sum::<f64>();
            // d2 = k' Q̃_uu k with the matrix the step minimizes (Q_uu itself when unregularized),
            // so that a regularized step's prediction is consistent with the step
            self.d2 += sw.factor.quad_form(kt_ref);
            let vt = &mut v_lo[t * nx..];
            vt.copy_from_slice(sw.qx.col_as_slice(0));
            if !unshifted {
                // Levenberg-Marquardt (Tassa et al.): the value function of the step with the
                // unregularized blocks, v = Q_x + K'(Q_uu k + Q_u) + Q_ux' k and
                // S = Q_xx + K' Q_uu K + K' Q_ux + Q_ux' K
                mm(
                    sw.quu_k.as_mut(),
                    Accum::Replace,
                    sw.quu.as_ref(),
                    col(kt_ref),
                    1.0,
                );
                for (q, a) in sw
                    .quu_k
                    .col_as_slice_mut(0)
                    .iter_mut()
                    .zip(sw.qu.col_as_slice(0))
                {
                    *q += a;
                }
                mm(
                    col_mut(vt),
                    Accum::Add,
                    gk.transpose(),
                    sw.quu_k.as_ref(),
                    1.0,
                );
                mm(
                    sw.quu_kk.as_mut(),
                    Accum::Replace,
                    sw.quu.as_ref(),
                    gk.as_ref(),
                    1.0,
                );
                mm(
                    st.rb_mut(),
                    Accum::Add,
                    gk.transpose(),
                    sw.quu_kk.as_ref(),
                    1.0,
                );
                mm(
                    st.rb_mut(),
                    Accum::Add,
                    gk.transpose(),
                    sw.qux.as_ref(),
                    1.0,
                );
            }
            // Without a μ shift the gains solve with the matrix of the value function (Q_uu,
            // or the shifted Q̃_uu of the shift schemes, whose step is the solution of the QP
            // with Q̃_uu), K = -Q̃_uu^{-1} Q_ux, so K'(Q̃_uu k + Q_u) = 0 and
            // K' Q̃_uu K + K' Q_ux = 0: v = Q_x + Q_ux' k, S = Q_xx + Q_ux' K.
            mm(
                col_mut(vt),
                Accum::Add,
                sw.qux.transpose(),
                col(kt_ref),
                1.0,
            );
            mm(
                st.rb_mut(),
                Accum::Add,
                sw.qux.transpose(),
                gk.as_ref(),
                1.0,
            );
            symmetrize(st.rb_mut());
        }
        if self.opts.quu_profile_iteration == Some(self.iteration) && self.quu_profile.is_none() {
            // allocation outside the steady state: only at the requested iteration
            self.quu_profile = Some(self.quu_eigs.clone());
        }
        // the QP multipliers are needed every iteration only by Newton-SQP; otherwise on demand
        self.qp_fresh = false;
        if self.opts.curvature == Curvature::Multipliers {
            self.compute_qp_multipliers();
        }
        Ok(SweepOutcome::Done)
    }

    /// `λ_t = v_t + S_t δx_t` along the linear propagation of the full step.
    fn compute_qp_multipliers(&mut self) {
        self.qp_fresh = true;
        let (nx, nu) = (self.nx, self.nu);
        self.dx.fill(0.0);
        for t in 0..=self.horizon {
            let lam = &mut self.qp_multipliers[t * nx..(t + 1) * nx];
            lam.copy_from_slice(&self.v[t * nx..(t + 1) * nx]);
            mm(col_mut(lam), Accum::Add, self.s.get(t), col(&self.dx), 1.0);
            if t == self.horizon {
                break;
            }
            // δu = k + K δx ; δx' = f_x δx + f_u δu
            self.du.copy_from_slice(&self.k[t * nu..(t + 1) * nu]);
            mm(
                col_mut(&mut self.du),
                Accum::Add,
                self.gains.get(t),
                col(&self.dx),
                1.0,
            );
            self.qp_du[t * nu..(t + 1) * nu].copy_from_slice(&self.du);
            linear_step(&self.derivs[t], &mut self.dx, &self.du, &mut self.dxn);
        }
    }

    fn kkt_step(&mut self) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let kkt = self.kkt.as_mut().expect("allocated for StepSolver::Kkt");
        let use_hess = self.opts.curvature != Curvature::GaussNewton && !self.gauss_newton_now;
        let hess = if use_hess { Some(&self.hess[..]) } else { None };
        let (d1, d2) =
            kkt.solve(&self.derivs, hess, &self.term)
                .map_err(|_| SolverError::SingularKkt {
                    iteration: self.iteration,
                })?;
        self.d1 = d1;
        self.d2 = d2;
        for t in 0..self.horizon {
            self.k[t * nu..(t + 1) * nu].copy_from_slice(kkt.du(t));
            self.gains.get_mut(t).fill(0.0);
        }
        self.qp_du.copy_from_slice(&self.k);
        self.qp_fresh = true;
        for t in 0..=self.horizon {
            self.qp_multipliers[t * nx..(t + 1) * nx].copy_from_slice(kkt.lambda(t));
        }
        self.min_eig = f64::NAN;
        self.not_pd = 0;
        self.reg_used = 0.0;
        Ok(())
    }

    /// The forward pass for step size `a` into the candidate; returns its cost (`+inf` if the
    /// rollout left the finite numbers).
    pub fn try_step(&mut self, alpha: f64) -> f64 {
        let (nx, nu) = (self.nx, self.nu);
        let model = self.problem.model();
        self.xs_new[..nx].copy_from_slice(self.problem.x0());
        self.dx.fill(0.0);
        let mut total = 0.0;
        for t in 0..self.horizon {
            if self.opts.propagation == Propagation::Nonlinear {
                for i in 0..nx {
                    self.dx[i] = self.xs_new[t * nx + i] - self.xs[t * nx + i];
                }
            }
            // δu = a k + K δx
            for i in 0..nu {
                self.du[i] = alpha * self.k[t * nu + i];
            }
            mm(
                col_mut(&mut self.du),
                Accum::Add,
                self.gains.get(t),
                col(&self.dx),
                1.0,
            );
            for i in 0..nu {
                self.us_new[t * nu + i] = self.us[t * nu + i] + self.du[i];
            }
            if self.opts.propagation == Propagation::Linear {
                linear_step(&self.derivs[t], &mut self.dx, &self.du, &mut self.dxn);
            }
            let (head, tail) = self.xs_new.split_at_mut((t + 1) * nx);
            let c = model.step(
                t,
                &head[t * nx..],
                &self.us_new[t * nu..(t + 1) * nu],
                &mut tail[..nx],
                &mut self.ws,
            );
            self.stage_costs_new[t] = c;
            total += c;
            if !total.is_finite() || tail[..nx].iter().any(|v| !v.is_finite()) {
                self.cost_new = f64::INFINITY;
                return self.cost_new;
            }
        }
        let ct = model.terminal_cost(&self.xs_new[self.horizon * nx..], &mut self.ws);
        self.stage_costs_new[self.horizon] = ct;
        total += ct;
        self.cost_new = if total.is_finite() {
            total
        } else {
            f64::INFINITY
        };
        self.cost_new
    }

    /// Makes the candidate of the last [`try_step`](Self::try_step) (taken with step `alpha`)
    /// the iterate; carries the QP multipliers for Newton-SQP (`λ ← λ + a (λ^QP - λ)`).
    pub fn accept_step(&mut self, alpha: f64) {
        if self.opts.curvature == Curvature::Multipliers {
            if !self.have_multipliers {
                self.multipliers.copy_from_slice(&self.costate);
                self.have_multipliers = true;
            }
            for (m, q) in self.multipliers.iter_mut().zip(&self.qp_multipliers) {
                *m += alpha * (q - *m);
            }
        }
        std::mem::swap(&mut self.xs, &mut self.xs_new);
        std::mem::swap(&mut self.us, &mut self.us_new);
        std::mem::swap(&mut self.stage_costs, &mut self.stage_costs_new);
        self.cost = self.cost_new;
        if self.cost < self.cost_best {
            self.cost_best = self.cost;
            self.xs_best.copy_from_slice(&self.xs);
            self.us_best.copy_from_slice(&self.us);
        }
        self.derivatives_fresh = false;
    }

    fn finish(
        &mut self,
        status: Status,
        record: IterationRecord,
        observer: &mut dyn Observer,
    ) -> Status {
        self.trace.push(record);
        let _ = observer.on_iteration(&record);
        self.status = Some(status);
        status
    }

    /// Runs iterations until a stopping rule fires. Errors only for model failures and, with
    /// [`Regularization::None`], a singular `Q_uu`; every numerical outcome is the status.
    pub fn solve(&mut self, observer: &mut dyn Observer) -> Result<Status, SolverError> {
        let start = Instant::now();
        let stop = self.opts.stopping;
        let ls = self.opts.line_search;
        loop {
            if self.iteration >= stop.max_iterations {
                self.status = Some(Status::MaxIterations);
                return Ok(Status::MaxIterations);
            }
            if let Some(limit) = stop.time_limit {
                if start.elapsed().as_secs_f64() >= limit {
                    self.status = Some(Status::TimeLimit);
                    return Ok(Status::TimeLimit);
                }
            }
            let mut rec = IterationRecord::new(self.iteration, self.cost);
            rec.gauss_newton = self.curvature_now() == Curvature::GaussNewton;
            let t0 = Instant::now();
            if !self.derivatives_fresh {
                self.compute_derivatives()?;
            }
            rec.gradient_norm = self.gradient_norm;
            let t1 = Instant::now();
            rec.timings.derivatives = (t1 - t0).as_secs_f64();
            let failed = self.backward_pass()?;
            rec.timings.backward = t1.elapsed().as_secs_f64();
            rec.backward_sweeps = self.sweeps;
            if let Some(status) = failed {
                rec.regularization = self.mu;
                return Ok(self.finish(status, rec, observer));
            }
            rec.regularization = self.reg_used;
            rec.min_quu_eigenvalue = self.min_eig;
            rec.quu_not_pd = self.not_pd;
            rec.predicted_reduction = self.expected_change(1.0);
            let scale = self.cost.abs().max(1.0);
            if self.gradient_norm <= stop.gradient_tol {
                return Ok(self.finish(Status::Converged(ConvergedBy::Gradient), rec, observer));
            }
            if rec.predicted_reduction.abs() <= stop.predicted_tol * scale {
                return Ok(self.finish(
                    Status::Converged(ConvergedBy::PredictedReduction),
                    rec,
                    observer,
                ));
            }
            // line search
            let t2 = Instant::now();
            let mut alpha = match ls.start {
                AlphaStart::One => 1.0,
                AlphaStart::Last => self.alpha_last,
            };
            let mut accepted = None;
            while alpha >= ls.min_alpha {
                rec.line_search_trials += 1;
                let j = self.try_step(alpha);
                let actual = j - self.cost;
                let pred = self.expected_change(alpha);
                let ratio = actual / pred;
                let ok = j.is_finite()
                    && ratio >= ls.accept_ratio
                    && (!ls.require_decrease || actual < 0.0);
                if ok {
                    accepted = Some((alpha, actual, pred));
                    break;
                }
                alpha *= ls.factor;
            }
            rec.timings.forward = t2.elapsed().as_secs_f64();
            let Some((alpha, actual, pred)) = accepted else {
                // Levenberg-Marquardt: more regularization and another sweep at this iterate
                // (the KKT step has no regularization to increase)
                if matches!(
                    self.opts.regularization,
                    Regularization::LevenbergMarquardt { .. }
                ) && self.opts.step == StepSolver::Riccati
                {
                    if self.increase_mu() {
                        self.trace.push(rec);
                        self.iteration += 1;
                        if observer.on_iteration(&rec).is_break() {
                            self.status = Some(Status::StoppedByObserver);
                            return Ok(Status::StoppedByObserver);
                        }
                        continue;
                    }
                    return Ok(self.finish(Status::RegularizationLimit, rec, observer));
                }
                return Ok(self.finish(Status::LineSearchFailed, rec, observer));
            };
            let old = self.cost;
            self.accept_step(alpha);
            self.decrease_mu();
            self.alpha_last = alpha;
            rec.alpha = alpha;
            rec.actual_reduction = actual;
            rec.predicted_reduction_accepted = pred;
            rec.new_cost = self.cost;
            if let Some(threshold) = self.opts.switch_to_gauss_newton_below {
                if alpha < threshold {
                    self.gauss_newton_now = true;
                }
            }
            self.trace.push(rec);
            self.iteration += 1;
            if observer.on_iteration(&rec).is_break() {
                self.status = Some(Status::StoppedByObserver);
                return Ok(Status::StoppedByObserver);
            }
            if (old - self.cost).abs() <= stop.cost_change_tol * old.abs().max(1.0) {
                self.status = Some(Status::Converged(ConvergedBy::CostChange));
                return Ok(Status::Converged(ConvergedBy::CostChange));
            }
        }
    }

    /// The trace so far.
    pub fn trace(&self) -> &[IterationRecord] {
        &self.trace
    }

    /// The result: the best iterate (lowest cost seen on the accepted trajectory), the gains
    /// of the last backward sweep and the trace. Allocates.
    pub fn result(&self) -> SolveResult {
        let (nx, nu) = (self.nx, self.nu);
        let mut feedback = Vec::with_capacity(self.horizon * nu * nx);
        for t in 0..self.horizon {
            for j in 0..nx {
                feedback.extend_from_slice(self.gains.col(t, j));
            }
        }
        SolveResult {
            status: self.status.unwrap_or(Status::MaxIterations),
            iterations: self.iteration,
            cost: self.cost_best,
            states: self.xs_best.clone(),
            controls: self.us_best.clone(),
            feedback,
            feedforward: self.k.clone(),
            trace: self.trace.clone(),
            quu_profile: self.quu_profile.clone(),
        }
    }
}

/// Solves `problem` from `initial_controls` with `options`: [`Solver::new`], then
/// [`Solver::solve`], then [`Solver::result`].
pub fn solve<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    initial_controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    let mut solver = Solver::new(problem, options, initial_controls)?;
    solver.solve(observer)?;
    Ok(solver.result())
}
