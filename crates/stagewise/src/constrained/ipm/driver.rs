//! The interior-point iteration: start, step, line search, barrier update, stopping rules.

use super::filter::{Acceptance, Filter};
use super::linearize::Linearization;
use super::point::{pushed_slack, Layout, Point, Values};
use super::residual::{barrier_objective, kkt_error, theta, violation, KktError};
use super::restoration::{Restoration, Restored};
use super::riccati::{Riccati, Step, SweepError};
use super::{BarrierUpdate, IpmOptions, IpmSolution};
use crate::error::{ModelError, SolverError};
use crate::model::{DynamicsHessian, Problem};
use crate::observer::Observer;
use crate::options::{BoundsTreatment, Curvature, Options, Propagation};
use crate::result::{
    BarrierRecord, ConstraintReport, IterationRecord, Multipliers, SolveResult, Start, Status,
};
use crate::Differentiable;
use faer::Mat;
use std::time::Instant;

/// The dynamics term the sweep adds itself: none (the linearization holds the method's),
/// DDP's `s_{t+1}·f_zz`, or the dynamics multipliers' `λ_{t+1}·f_zz` (DDP's inertia retries,
/// [`Ipm::compute_step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum DynTerm {
    None,
    ValueGradient,
    Multipliers,
}

impl DynTerm {
    fn of(c: Curvature) -> Self {
        match c {
            Curvature::ValueGradient => DynTerm::ValueGradient,
            _ => DynTerm::None,
        }
    }
}

/// IPOPT's inertia-correction constants: `δ_0`, `δ_min`, `δ_max`, `κ⁻`, `κ⁺`, `κ̄⁺`.
const DELTA_0: f64 = 1e-4;
const DELTA_MIN: f64 = 1e-20;
const DELTA_MAX: f64 = 1e40;
/// `κ_Σ`: the multipliers are kept within `[μ/(κ_Σ s), κ_Σ μ/s]` after a step.
const KAPPA_SIGMA: f64 = 1e10;
/// The rounding a trial slack may fall below the boundary margin `(1 - τ) s`, relative to
/// `s`: at the fraction-to-the-boundary step size itself `s + α ds` is `(1 - τ) s` only up to
/// rounding, and an exact test rejected that step about half the time (IPOPT takes it;
/// cartpole-swingup, SQP: 146 -> 131 iterations, the first 31 then IPOPT's to 8 digits).
const BOUNDARY_ROUNDING: f64 = 10.0 * f64::EPSILON;

/// Solves `problem` by the interior-point method from the controls `initial_controls`
/// (single shooting: the states are their rollout), with the curvature and propagation of
/// `options` (a method's preset, [`crate::Method::options`]) and the settings
/// `options.constraints.ipm`. The front door [`crate::solve`] calls this for
/// [`BoundsTreatment::InteriorPoint`].
pub fn solve<M: Differentiable>(
    problem: &Problem<M>,
    options: &Options,
    initial_controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<IpmSolution, SolverError> {
    solve_from(problem, options, None, initial_controls, observer)
}

/// As [`solve`], from states and controls when `states` is given (multiple shooting: the
/// gaps `f(x_t, u_t) - x_{t+1}` are closed by the steps; `x_0` is replaced by the problem's).
pub fn solve_from<M: Differentiable>(
    problem: &Problem<M>,
    options: &Options,
    states: Option<&[f64]>,
    controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<IpmSolution, SolverError> {
    let start = Start {
        controls,
        states,
        multipliers: None,
    };
    solve_start(problem, options, start, observer)
}

/// As [`solve_from`], from a [`Start`]. A converged solve is checked by finite differences
/// where [`Stopping::check_gradient`](crate::options::Stopping::check_gradient) asks
/// ([`Status::DerivativeMismatch`] if the derivatives do not describe the model, `check.rs`).
/// With the start's multipliers a warm start in IPOPT's manner
/// (`warm_start_init_point`): `ν = λ`, each inequality row's `z` the given `μ` but at least
/// [`WARM_PUSH`], its slack `s = max(-g, WARM_PUSH max(1, |g|))`, and the barrier restarted
/// at the point's average complementarity, `μ = clamp(s'z / m, max(1e-6, tol / 10), μ_init)`.
pub fn solve_start<M: Differentiable>(
    problem: &Problem<M>,
    options: &Options,
    start: Start<'_>,
    observer: &mut dyn Observer,
) -> Result<IpmSolution, SolverError> {
    options.validate()?;
    let ipm = options.constraints.ipm;
    let mut run = Ipm::new(problem, options, &ipm, start.states, start.controls)?;
    if let Some(m) = start.multipliers {
        m.check_for(problem)?;
        run.warm_duals(m);
    }
    let mut solution = run.iterate(observer)?;
    let r = &mut solution.result;
    if let (Status::NonFiniteDerivatives { .. }, Some(set)) = (r.status, problem.constraints()) {
        // a constraint's Jacobian, named as the augmented Lagrangian names it
        let dims = (problem.nx(), problem.nu(), problem.horizon());
        super::super::check_jacobians(set, dims, (&r.states, &r.controls))?;
    }
    if r.status == Status::Converged && options.stopping.check_gradient {
        if let Some(false) = super::check::derivatives_agree(problem, options, r)? {
            r.status = Status::DerivativeMismatch;
        }
    }
    Ok(solution)
}

/// A warm start's least slack (relative to `max(1, |g|)`) and least multiplier: IPOPT's
/// `warm_start_bound_push` and `warm_start_mult_bound_push`.
pub const WARM_PUSH: f64 = 1e-3;

/// The warm start's barrier parameter is at least this. Measured on 19 noise-free ticks of
/// `unicycle-obstacles` (`crates/stagewise-problems/tests/integration/mpc_loop.rs`, 30 iterations a
/// tick), total iterations and ticks not converged, SQP / DDP: floor 1e-9: 191, 0 / 521, 8;
/// 1e-7: 211, 0 / 428, 1; 1e-6: 218, 0 / 386, 0; 1e-5: 257, 0 / 362, 0; 1e-4: 297, 0 / DDP
/// ticks failing. A barrier at the converged solve's `μ` leaves no room to move the active
/// set; one far above it walks the central path again. (DDP measured before its inertia
/// retries took the multipliers' curvature; with them, at 1e-6 and 40 iterations a tick, SQP
/// 198 and DDP 211, `interior_point_ticks_keep_the_constraints`.)
const WARM_MU_FLOOR: f64 = 1e-6;

/// The Newton step of the barrier KKT system at the primal-dual point `point` for the
/// barrier parameter `mu`, without inertia correction (`δ_w = 0`), with the curvature of
/// `options`: one backward and one forward Riccati recursion ([`super::riccati`]). A public
/// step of the method for tests and experiments (the dense-KKT comparison). `Err` when the
/// model fails at the point or a stage's reduced Hessian is not positive definite.
pub fn newton_step<M: Differentiable>(
    problem: &Problem<M>,
    options: &Options,
    point: &Point,
    mu: f64,
) -> Result<Step, SolverError> {
    let ipm = options.constraints.ipm;
    let mut run = Ipm::new(problem, options, &ipm, Some(&point.states), &point.controls)?;
    run.point.copy_from(point);
    run.values
        .evaluate(problem, &run.layout, &run.point, &mut run.ws)?;
    run.mu = mu;
    run.linearize(0)?;
    match run.sweep(0.0, DynTerm::of(run.curvature)) {
        Ok(()) => {}
        Err(SweepError::NotPositiveDefinite { stage }) => {
            return Err(SolverError::InvalidOption {
                field: "point",
                reason: format!("the reduced Hessian of stage {stage} is not positive definite"),
            })
        }
        Err(SweepError::NonFinite { stage }) => {
            let what = "the Riccati recursion";
            return Err(SolverError::NonFiniteDerivative {
                what,
                stage,
                iteration: 0,
            });
        }
    }
    let args = (&run.layout, &run.lin.stages[..], &run.point, &run.values);
    run.riccati.forward(args, &mut run.step);
    run.riccati
        .interior_steps(&run.point, &run.values, mu, &mut run.step);
    Ok(run.step)
}

/// The state of one interior-point solve.
pub(super) struct Ipm<'a, M: Differentiable> {
    pub(super) problem: &'a Problem<M>,
    pub(super) opts: IpmOptions,
    pub(super) layout: Layout,
    pub(super) curvature: Curvature,
    pub(super) propagation: Propagation,
    /// Hybrid's switch to Gauss-Newton below this accepted step size
    hybrid: Option<f64>,
    pub(super) ws: M::Workspace,
    pub(super) point: Point,
    pub(super) trial: Point,
    pub(super) values: Values,
    pub(super) trial_values: Values,
    pub(super) lin: Linearization,
    pub(super) riccati: Riccati,
    pub(super) step: Step,
    pub(super) filter: Filter,
    pub(super) mu: f64,
    delta_last: f64,
    /// the matrix of the last step: its `δ_w` and the dynamics term the sweep added (the
    /// second-order correction solves with the same matrix)
    step_matrix: (f64, DynTerm),
    dh: DynamicsHessian,
    grad: Vec<f64>,
    pub(super) trace: Vec<IterationRecord>,
    /// the restoration phase, while it runs
    pub(super) resto: Option<Restoration>,
    /// the buffers of the last restoration phase, for the next
    pub(super) resto_spare: Option<Restoration>,
    /// the residuals of the second-order correction
    soc: Values,
    /// the step the second-order correction falls back to
    saved_step: Step,
    /// the rollout's `x_{t+1}` and deviation `x_t - x̄_t - α dx_t`
    rollout_next: Vec<f64>,
    rollout_dev: Vec<f64>,
}

impl<'a, M: Differentiable> Ipm<'a, M> {
    pub(super) fn new(
        problem: &'a Problem<M>,
        options: &Options,
        opts: &IpmOptions,
        states: Option<&[f64]>,
        controls: &[f64],
    ) -> Result<Self, SolverError> {
        let layout = Layout::new(problem);
        let (nx, nu, horizon) = (layout.nx, layout.nu, layout.horizon);
        if controls.len() != horizon * nu {
            let e = ModelError::ControlsLength {
                expected: horizon * nu,
                got: controls.len(),
            };
            return Err(e.into());
        }
        if let Some(s) = states {
            problem.check_states(s)?;
        }
        let mut point = Point::zeros(&layout);
        point.controls.copy_from_slice(controls);
        let mut ws = problem.model().workspace();
        let hessians = options.curvature != Curvature::GaussNewton;
        problem
            .model()
            .prepare_workspace(&mut ws, 0..layout.horizon, hessians);
        match states {
            Some(s) => point.states.copy_from_slice(s),
            None => rollout(problem, &layout, &mut point, &mut ws)?,
        }
        point.states[..nx].copy_from_slice(problem.x0());
        let mut values = Values::zeros(&layout);
        values.evaluate(problem, &layout, &point, &mut ws)?;
        for (i, g) in values.ineq.iter().enumerate() {
            // pushed inside: s = max(-g, bound_push max(1, |g|))
            point.slacks[i] = pushed_slack(*g, opts.bound_push);
            point.ineq[i] = opts.mult_init;
        }
        point.restart_rows(&layout);
        let hybrid = options.switch_to_gauss_newton_below;
        Ok(Self {
            problem,
            opts: *opts,
            curvature: options.curvature,
            propagation: options.propagation,
            hybrid,
            trial: point.clone(),
            trial_values: values.clone(),
            lin: Linearization::new(problem, &layout),
            riccati: Riccati::new(&layout, options.fixed_size_kernels),
            step: Step::zeros(&layout),
            filter: Filter::new(0.0),
            mu: opts.mu_init,
            delta_last: 0.0,
            step_matrix: (0.0, DynTerm::None),
            dh: DynamicsHessian::zeros(nx, nu),
            grad: vec![0.0; (horizon + 1) * nx + horizon * nu],
            trace: Vec::with_capacity(opts.max_iterations.min(10_000) + 1),
            resto: None,
            resto_spare: Some(Restoration::buffers(&point, &values)),
            soc: values.clone(),
            saved_step: Step::zeros(&layout),
            rollout_next: vec![0.0; nx],
            rollout_dev: vec![0.0; nx],
            layout,
            ws,
            point,
            values,
        })
    }

    /// The multipliers of a warm start (see [`solve_start`]) at the point's values, then the
    /// barrier restart.
    fn warm_duals(&mut self, m: &Multipliers) {
        let (l, p) = (&self.layout, &mut self.point);
        p.eq.copy_from_slice(&m.eq);
        for t in 0..=l.horizon {
            let (i0, ng) = (l.ineq_off[t], l.general[t]);
            let general = &m.ineq[m.ineq_off[t]..m.ineq_off[t] + ng];
            p.ineq[i0..i0 + ng].copy_from_slice(general);
            for (k, b) in l.bound_rows[t].iter().enumerate() {
                let side = usize::from(b.sign > 0.0);
                p.ineq[i0 + ng + k] = m.bounds[2 * (t * l.nu + b.source) + side];
            }
        }
        // `y` as given, `z` pushed off zero
        p.rows.copy_from_slice(&p.ineq);
        for (i, g) in self.values.ineq.iter().enumerate() {
            p.slacks[i] = pushed_slack(*g, WARM_PUSH);
            p.ineq[i] = p.ineq[i].max(WARM_PUSH);
        }
        p.limit_rows_follow(l);
        self.restart_barrier();
    }

    /// A warm start's barrier parameter: the point's average complementarity
    /// `μ = clamp(s'z / m, max(1e-6, tol / 10), μ_init)` (a warm start needs no central path
    /// from `μ_init`, but room to move its active set); unchanged without inequality rows.
    pub(super) fn restart_barrier(&mut self) {
        let m = self.point.slacks.len();
        if m > 0 {
            let p = &self.point;
            let avg = p
                .slacks
                .iter()
                .zip(&p.ineq)
                .map(|(s, z)| s * z)
                .sum::<f64>()
                / m as f64;
            let floor = WARM_MU_FLOOR.max(self.opts.tol / 10.0);
            self.mu = avg.clamp(floor, self.opts.mu_init.max(floor));
        }
    }

    /// The main loop.
    fn iterate(&mut self, observer: &mut dyn Observer) -> Result<IpmSolution, SolverError> {
        let (status, k) = self.run(observer)?;
        self.finish(status, k)
    }

    /// The main loop from the current point: its status and iterations, the point left
    /// linearized (allocation-free: the ticks of model predictive control run this).
    pub(super) fn run(
        &mut self,
        observer: &mut dyn Observer,
    ) -> Result<(Status, usize), SolverError> {
        self.trace.clear();
        self.filter.restart(theta(&self.point, &self.values));
        let mut acceptable = 0;
        let mut k = 0;
        loop {
            let clock = Instant::now();
            if let Err(e) = self.linearize(k) {
                return Ok((non_finite_status(e)?, k));
            }
            let mut err = self.error();
            if err.within(self.opts.tol) {
                return Ok((Status::Converged, k));
            }
            acceptable = if err.within(self.opts.acceptable_tol) {
                acceptable + 1
            } else {
                0
            };
            if acceptable >= self.opts.acceptable_iter {
                return Ok((Status::Acceptable, k));
            }
            if k >= self.opts.max_iterations {
                let s = if acceptable > 0 {
                    Status::Acceptable
                } else {
                    Status::MaxIterations
                };
                return Ok((s, k));
            }
            self.update_barrier(&mut err);
            let mut rec = self.new_record(k, &err);
            rec.timings.derivatives = clock.elapsed().as_secs_f64();
            let clock = Instant::now();
            match self.compute_step(k, &mut rec)? {
                Some(d) => rec.regularization = d,
                None => return Ok((Status::RegularizationLimit, k)),
            };
            rec.timings.backward = clock.elapsed().as_secs_f64();
            let clock = Instant::now();
            let accepted = self.line_search(&mut rec);
            rec.timings.forward = clock.elapsed().as_secs_f64();
            rec.new_cost = self.values.cost;
            self.trace.push(rec);
            let flow = observer.on_iteration(&rec);
            observer.on_iterate(&self.point.states, &self.point.controls);
            k += 1;
            if flow.is_break() {
                self.linearize(k).ok();
                return Ok((Status::StoppedByObserver, k));
            }
            if !accepted && err.within(self.opts.acceptable_tol) {
                // IPOPT's rule: no restoration from a point at the acceptable level (its
                // infeasibility is already negligible; the Gauss-Newton steps end here)
                return Ok((Status::Acceptable, k));
            }
            if !accepted {
                match self.restore(&mut k, observer)? {
                    Restored::Feasible => {}
                    Restored::LocallyInfeasible => {
                        return self.relinearized(Status::LocallyInfeasible, k)
                    }
                    Restored::Failed => return self.relinearized(Status::RestorationFailed, k),
                    Restored::Stopped(s) => return self.relinearized(s, k),
                }
            }
            if self.hybrid.is_some_and(|a| rec.alpha < a) {
                self.curvature = Curvature::GaussNewton;
            }
        }
    }

    /// The status after linearizing at the point (which the restoration phase left
    /// linearized for its own objective).
    fn relinearized(&mut self, status: Status, k: usize) -> Result<(Status, usize), SolverError> {
        match self.linearize(k) {
            Ok(()) => Ok((status, k)),
            Err(e) => Ok((non_finite_status(e)?, k)),
        }
    }

    /// The record of iteration `k` before its step.
    fn new_record(&self, k: usize, err: &KktError) -> IterationRecord {
        let mut rec = IterationRecord::new(k, self.values.cost);
        rec.gradient_norm = err.inf_du;
        rec.max_gap = self.values.gaps.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        rec.gauss_newton = self.curvature == Curvature::GaussNewton;
        rec.barrier = Some(BarrierRecord {
            inf_pr: err.inf_pr,
            inf_du: err.inf_du,
            complementarity: err.compl,
            mu: self.mu,
            alpha_du: 0.0,
            restoration: false,
        });
        rec
    }

    pub(super) fn linearize(&mut self, k: usize) -> Result<(), SolverError> {
        let (p, l) = (&self.point, &self.layout);
        let prox = self.resto.as_ref().map(|r| &r.proximal);
        self.lin.compute(
            self.problem,
            l,
            p,
            (self.curvature, prox),
            (&mut self.ws, k),
        )
    }

    pub(super) fn error(&mut self) -> KktError {
        let args = (
            &self.layout,
            &self.lin.stages[..],
            &self.point,
            &self.values,
        );
        kkt_error(args, self.mu, &mut self.grad)
    }

    /// The monotone rule's `μ` decrease while the barrier problem is solved to `10 μ`, or
    /// the adaptive rule's `μ`; the filter is reset when `μ` changes.
    fn update_barrier(&mut self, err: &mut KktError) {
        let floor = self.opts.tol / 10.0;
        let before = self.mu;
        match self.opts.barrier {
            BarrierUpdate::Monotone => {
                while self.mu > floor && err.scaled(true) <= 10.0 * self.mu {
                    self.mu = floor.max((0.2 * self.mu).min(self.mu.powf(1.5)));
                    *err = self.error();
                }
            }
            BarrierUpdate::Adaptive => {
                let m = self.point.slacks.len();
                if m > 0 {
                    let sz = || {
                        self.point
                            .slacks
                            .iter()
                            .zip(&self.point.ineq)
                            .map(|(s, z)| s * z)
                    };
                    let avg = sz().sum::<f64>() / m as f64;
                    let xi = sz().fold(f64::INFINITY, f64::min) / avg;
                    let sigma = 0.1 * (0.05 * (1.0 - xi) / xi).min(2.0).powi(3);
                    self.mu = (sigma * avg).max(floor);
                }
            }
        }
        if self.mu != before {
            self.filter.reset();
        }
    }

    /// The Newton step with inertia correction; `Some(δ_w)` used, `None` past `δ_max`.
    pub(super) fn compute_step(
        &mut self,
        k: usize,
        rec: &mut IterationRecord,
    ) -> Result<Option<f64>, SolverError> {
        let mut delta = 0.0;
        let mut term = DynTerm::of(self.curvature);
        loop {
            rec.backward_sweeps += 1;
            match self.sweep(delta, term) {
                Ok(()) => break,
                Err(SweepError::NotPositiveDefinite { .. }) => {}
                Err(SweepError::NonFinite { stage }) => {
                    return Err(SolverError::NonFiniteDerivative {
                        what: "the Riccati recursion",
                        stage,
                        iteration: k,
                    })
                }
            }
            if delta == 0.0 {
                rec.quu_not_pd = 1;
            }
            if term == DynTerm::ValueGradient {
                // DDP's term s_{t+1}·f_zz grows with δ_w where the equalities fix the gains
                // (S_t gains δ K'K), so no δ_w makes it positive definite: the retries take
                // the dynamics multipliers' λ_{t+1}·f_zz instead (Newton's Lagrangian Hessian
                // at the point, SQP's, which δ_w does correct). With Gauss-Newton retries
                // (the engine's fallback) DDP's steps there were Gauss-Newton's and converged
                // linearly: the six constrained built-ins 918 -> 550 iterations, from random
                // starts on unicycle-min-time 1 -> 9 of 10 converged. Hybrid keeps
                // Gauss-Newton, the curvature it switches to anyway (with the multipliers'
                // retries pendulum-reach took 299 iterations to the acceptable level, not 40)
                term = if self.hybrid.is_some() {
                    DynTerm::None
                } else {
                    DynTerm::Multipliers
                };
                rec.gauss_newton_fallback = true;
                continue;
            }
            delta = if delta == 0.0 {
                if self.delta_last == 0.0 {
                    DELTA_0
                } else {
                    (self.delta_last / 3.0).max(DELTA_MIN)
                }
            } else if self.delta_last == 0.0 {
                100.0 * delta
            } else {
                8.0 * delta
            };
            if delta > DELTA_MAX {
                return Ok(None);
            }
        }
        if delta > 0.0 {
            self.delta_last = delta;
        }
        self.step_matrix = (delta, term);
        self.solve_step();
        Ok(Some(delta))
    }

    /// The step of the last step's matrix (its `δ_w`, no inertia search) with the current
    /// right-hand side: the second-order correction's, as IPOPT's (the same factorization).
    /// `false` if the sweep fails there.
    fn step_same_matrix(&mut self) -> bool {
        let (delta, term) = self.step_matrix;
        let ok = self.sweep(delta, term).is_ok();
        if ok {
            self.solve_step();
        }
        ok
    }

    /// The forward recursion after a successful sweep and the slack and multiplier steps.
    fn solve_step(&mut self) {
        let args = (
            &self.layout,
            &self.lin.stages[..],
            &self.point,
            &self.values,
        );
        self.riccati.forward(args, &mut self.step);
        match self.resto.as_mut() {
            None => self
                .riccati
                .interior_steps(&self.point, &self.values, self.mu, &mut self.step),
            Some(r) => r.steps(&self.riccati, &self.point, &self.values, &mut self.step),
        }
    }

    /// One backward sweep at `δ_w`, with the dynamics term `term` added by the sweep.
    fn sweep(&mut self, delta_w: f64, term: DynTerm) -> Result<(), SweepError> {
        let (l, p) = (&self.layout, &self.point);
        let model = self.problem.model();
        let (dh, ws) = (&mut self.dh, &mut self.ws);
        let mut dyn_term = |t: usize, w: &[f64], h: &mut [&mut Mat<f64>; 3]| {
            let w = match term {
                DynTerm::None => return true,
                DynTerm::ValueGradient => w,
                DynTerm::Multipliers => &p.dynamics[(t + 1) * l.nx..(t + 2) * l.nx],
            };
            dh.clear();
            model.dynamics_hessian(t, p.x(l, t), p.u(l, t), w, dh, ws);
            if dh.first_non_finite().is_some() {
                return false;
            }
            *h[0] += dh.xx();
            *h[1] += dh.ux();
            *h[2] += dh.uu();
            true
        };
        match self.resto.as_ref() {
            None => self
                .riccati
                .interior_rows((l, p, &self.values), self.mu, delta_w),
            Some(r) => r.rows(&mut self.riccati, p, &self.values),
        }
        let args = (l, &self.lin.stages[..], &self.values);
        self.riccati.backward(args, delta_w, &mut dyn_term)
    }

    /// The filter line search from the fraction-to-the-boundary step; `false` when no step
    /// size down to `α_min` is accepted.
    fn line_search(&mut self, rec: &mut IterationRecord) -> bool {
        let tau = (1.0 - self.mu).max(0.99);
        let alpha_max = boundary_step(&self.point.slacks, &self.step.ds, tau);
        let alpha_z = boundary_step(&self.point.ineq, &self.step.dz, tau);
        let theta_k = theta(&self.point, &self.values);
        let phi_k = barrier_objective(&self.point, &self.values, self.mu);
        let dphi = self.directional_derivative();
        let alpha_min = self.filter.alpha_min(theta_k, dphi);
        // a rolled-out trial the filter rejects is tried again as the linear step of the same
        // size (its gaps open, as in multiple shooting): on the swing-ups to a terminal
        // equality the rollouts alone stalled at step sizes of 1e-3
        let modes: &[Propagation] = match self.propagation {
            Propagation::Linear => &[Propagation::Linear],
            Propagation::Nonlinear => &[Propagation::Nonlinear, Propagation::Linear],
        };
        let merit = (theta_k, phi_k, dphi);
        self.filter.begin_search();
        let mut alpha = alpha_max;
        while alpha >= alpha_min {
            for &mode in modes {
                rec.line_search_trials += 1;
                if self.trial_point(alpha, alpha_z, tau, mode) && self.accept(merit, alpha) {
                    rec.alpha = alpha;
                    if let Some(b) = rec.barrier.as_mut() {
                        b.alpha_du = alpha_z;
                    }
                    return true;
                }
            }
            let soc = self.propagation == Propagation::Linear && alpha == alpha_max;
            if soc && self.second_order_correction(merit, alpha, (tau, rec)) {
                return true;
            }
            alpha *= 0.5;
        }
        false
    }

    /// Takes the trial point if the filter accepts it against `(θ_k, φ_k, dφ)`.
    fn accept(&mut self, (theta_k, phi_k, dphi): (f64, f64, f64), alpha: f64) -> bool {
        let th = theta(&self.trial, &self.trial_values);
        let ph = barrier_objective(&self.trial, &self.trial_values, self.mu);
        match self.filter.judge((theta_k, phi_k, dphi), (th, ph, alpha)) {
            Some(a) => {
                if a == Acceptance::HType {
                    self.filter.augment(theta_k, phi_k);
                }
                std::mem::swap(&mut self.point, &mut self.trial);
                std::mem::swap(&mut self.values, &mut self.trial_values);
                true
            }
            None => false,
        }
    }

    /// IPOPT's second-order correction after the first trial step size `alpha` was
    /// rejected without reducing `θ`: up to 4 steps of the same KKT system with the
    /// constraint residual `c_soc ← α_soc c_soc + c(trial)` (from `c(x_k)`), each from the
    /// point, taken if the filter accepts it (judged with the original step size and slope),
    /// continued while `θ` falls by 0.99. The original step is kept for the backtracking.
    fn second_order_correction(
        &mut self,
        merit: (f64, f64, f64),
        alpha: f64,
        (tau, rec): (f64, &mut IterationRecord),
    ) -> bool {
        let theta_k = merit.0;
        let mut theta_prev = theta(&self.trial, &self.trial_values);
        if theta_prev < theta_k || !self.trial_values.cost.is_finite() {
            return false;
        }
        self.saved_step.copy_from(&self.step);
        self.soc.copy_residuals(&self.values, &self.point, 1.0);
        let mut alpha_soc = alpha;
        let mut accepted = false;
        for _ in 0..4 {
            self.soc
                .add_residuals(&self.trial_values, &self.trial, alpha_soc, &self.point);
            std::mem::swap(&mut self.values, &mut self.soc);
            let stepped = self.step_same_matrix();
            std::mem::swap(&mut self.values, &mut self.soc);
            if !stepped {
                break;
            }
            alpha_soc = boundary_step(&self.point.slacks, &self.step.ds, tau);
            let alpha_z = boundary_step(&self.point.ineq, &self.step.dz, tau);
            rec.line_search_trials += 1;
            if !self.trial_point(alpha_soc, alpha_z, tau, Propagation::Linear) {
                break;
            }
            if self.accept(merit, alpha) {
                rec.alpha = alpha_soc;
                if let Some(b) = rec.barrier.as_mut() {
                    b.alpha_du = alpha_z;
                }
                accepted = true;
                break;
            }
            let th = theta(&self.trial, &self.trial_values);
            if th > 0.99 * theta_prev {
                break;
            }
            theta_prev = th;
        }
        if !accepted {
            std::mem::swap(&mut self.step, &mut self.saved_step);
        }
        accepted
    }

    /// `∇φ' d = c_z'dz - μ Σ ds/s` of the linear step.
    pub(super) fn directional_derivative(&self) -> f64 {
        let l = &self.layout;
        let (nx, nu) = (l.nx, l.nu);
        let mut d = 0.0;
        for t in 0..=l.horizon {
            let s = &self.lin.stages[t];
            let dx = &self.step.dx[t * nx..(t + 1) * nx];
            d += s.cx.iter().zip(dx).map(|(a, b)| a * b).sum::<f64>();
            if t < l.horizon {
                let du = &self.step.du[t * nu..(t + 1) * nu];
                d += s.cu.iter().zip(du).map(|(a, b)| a * b).sum::<f64>();
            }
        }
        let barrier: f64 = self
            .step
            .ds
            .iter()
            .zip(&self.point.slacks)
            .map(|(ds, s)| ds / s)
            .sum();
        d - self.mu * barrier
    }

    /// The trial point at step size `alpha` (`alpha_z` for the slacks' bound multipliers `z`;
    /// the rows' `y` with `alpha`, as IPOPT's `y_d`) and its values; `false` if the model
    /// failed there or a slack left the boundary margin.
    pub(super) fn trial_point(
        &mut self,
        alpha: f64,
        alpha_z: f64,
        tau: f64,
        mode: Propagation,
    ) -> bool {
        let (p, d, t) = (&self.point, &self.step, &mut self.trial);
        axpy(&mut t.dynamics, &p.dynamics, alpha, &d.dlam);
        axpy(&mut t.eq, &p.eq, alpha, &d.deq);
        axpy(&mut t.ineq, &p.ineq, alpha_z, &d.dz);
        axpy(&mut t.rows, &p.rows, alpha, &d.dy);
        match mode {
            Propagation::Linear => {
                axpy(&mut t.states, &p.states, alpha, &d.dx);
                axpy(&mut t.controls, &p.controls, alpha, &d.du);
                axpy(&mut t.slacks, &p.slacks, alpha, &d.ds);
            }
            Propagation::Nonlinear => {
                if !self.nonlinear_rollout(alpha) {
                    return false;
                }
            }
        }
        let t = &mut self.trial;
        if t.slacks
            .iter()
            .zip(&self.point.slacks)
            .any(|(s, s0)| *s < (1.0 - tau) * s0 - BOUNDARY_ROUNDING * s0)
        {
            return false;
        }
        for ((z, s), _) in t.ineq.iter_mut().zip(&t.slacks).zip(0..) {
            *z = z.clamp(self.mu / (KAPPA_SIGMA * s), KAPPA_SIGMA * self.mu / s);
        }
        t.limit_rows_follow(&self.layout);
        let ok = self
            .trial_values
            .evaluate(self.problem, &self.layout, &self.trial, &mut self.ws);
        ok.is_ok()
    }

    /// The rollout of the step's controls with its feedback on the deviation from the linear
    /// step, `u_t = ū_t + α du_t + K_t (x_t - x̄_t - α dx_t)`, `x_{t+1} = f(x_t, u_t) - (1-α) d̄_t`,
    /// and the slacks `s = s̄ - α r̄ - G (z - z̄)` that keep the linearized rows.
    fn nonlinear_rollout(&mut self, alpha: f64) -> bool {
        let l = &self.layout;
        let (nx, nu) = (l.nx, l.nu);
        let (p, d, tr) = (&self.point, &self.step, &mut self.trial);
        tr.states[..nx].copy_from_slice(&p.states[..nx]);
        let (next, dev) = (&mut self.rollout_next, &mut self.rollout_dev);
        for t in 0..l.horizon {
            for i in 0..nx {
                dev[i] = tr.states[t * nx + i] - p.states[t * nx + i] - alpha * d.dx[t * nx + i];
            }
            let (gain, _) = self.riccati.gains(t);
            for i in 0..nu {
                let fb: f64 = (0..nx).map(|j| gain[(i, j)] * dev[j]).sum();
                tr.controls[t * nu + i] = p.controls[t * nu + i] + alpha * d.du[t * nu + i] + fb;
            }
            let (xt, ut) = (
                &tr.states[t * nx..(t + 1) * nx],
                &tr.controls[t * nu..(t + 1) * nu],
            );
            self.problem.model().step(t, xt, ut, next, &mut self.ws);
            if next.iter().any(|v| !v.is_finite()) {
                return false;
            }
            for i in 0..nx {
                let gap = self.values.gaps[t * nx + i];
                tr.states[(t + 1) * nx + i] = next[i] - (1.0 - alpha) * gap;
            }
        }
        for t in 0..=l.horizon {
            let s = &self.lin.stages[t];
            let (i0, ng) = (l.ineq_off[t], l.general[t]);
            let dx = |j: usize| tr.states[t * nx + j] - p.states[t * nx + j];
            let du = |j: usize| tr.controls[t * nu + j] - p.controls[t * nu + j];
            let slack = |i: usize, gdz: f64| {
                p.slacks[i] - alpha * (self.values.ineq[i] + p.slacks[i]) - gdz
            };
            for r in 0..ng {
                let mut gdz = 0.0;
                for j in 0..nx {
                    gdz += s.gx.col_as_slice(j)[r] * dx(j);
                }
                for j in 0..l.nu_at(t) {
                    gdz += s.gu.col_as_slice(j)[r] * du(j);
                }
                tr.slacks[i0 + r] = slack(i0 + r, gdz);
            }
            // a control limit's row: `G dz = ±du_source` (its other products are zeros)
            for (k, b) in l.bound_rows[t].iter().enumerate() {
                tr.slacks[i0 + ng + k] = slack(i0 + ng + k, b.sign * du(b.source));
            }
        }
        true
    }

    /// The result at the current point (linearized there): its KKT measures, the gains of a
    /// sweep at it, its multipliers.
    pub(super) fn finish(
        &mut self,
        status: Status,
        iterations: usize,
    ) -> Result<IpmSolution, SolverError> {
        let err = self.error();
        let l = &self.layout;
        let (nx, nu, horizon) = (l.nx, l.nu, l.horizon);
        let linearized = !matches!(status, Status::NonFiniteDerivatives { .. });
        let mut rec = IterationRecord::new(iterations, self.values.cost);
        let gains = linearized
            && self
                .compute_step(iterations, &mut rec)
                .ok()
                .flatten()
                .is_some();
        let mut feedback = vec![0.0; horizon * nu * nx];
        let mut feedforward = vec![0.0; horizon * nu];
        if gains {
            for t in 0..horizon {
                let (g, k) = self.riccati.gains(t);
                feedforward[t * nu..(t + 1) * nu].copy_from_slice(k);
                for j in 0..nx {
                    for i in 0..nu {
                        feedback[t * nu * nx + j * nu + i] = g[(i, j)];
                    }
                }
            }
        }
        let gradient = if linearized {
            self.grad[(horizon + 1) * nx..].to_vec()
        } else {
            vec![f64::NAN; horizon * nu]
        };
        let result = SolveResult {
            status,
            iterations,
            cost: self.values.cost,
            nx,
            nu,
            horizon,
            max_gap: self.values.gaps.iter().fold(0.0f64, |m, g| m.max(g.abs())),
            gradient_norm: if linearized { err.inf_du } else { f64::NAN },
            gradient,
            quu_not_pd: rec.quu_not_pd,
            states: self.point.states.clone(),
            controls: self.point.controls.clone(),
            feedback,
            feedforward,
            costate: self.point.dynamics.clone(),
            trace: std::mem::take(&mut self.trace),
            quu_profile: None,
            constraints: Some(self.report(&err)),
        };
        Ok(IpmSolution {
            result,
            point: self.point.clone(),
        })
    }

    /// The constraints' part of the result: violation, stationarity, complementarity
    /// `max z_j max(0, -g_j)`, the multipliers in the front door's layout, the slacks.
    fn report(&self, err: &KktError) -> ConstraintReport {
        let l = &self.layout;
        let p = &self.point;
        let mut m = Multipliers::zeros(self.problem.constraints(), l.nu, l.horizon);
        m.eq.copy_from_slice(&p.eq);
        let mut compl = 0.0f64;
        for t in 0..=l.horizon {
            let (i0, ng) = (l.ineq_off[t], l.general[t]);
            let general = m.ineq_off[t];
            m.ineq[general..general + ng].copy_from_slice(&p.rows[i0..i0 + ng]);
            for (k, b) in l.bound_rows[t].iter().enumerate() {
                let side = usize::from(b.sign > 0.0);
                m.bounds[2 * (t * l.nu + b.source) + side] = p.ineq[i0 + ng + k];
            }
            for r in 0..l.n_ineq(t) {
                compl = compl.max(p.ineq[i0 + r] * (-self.values.ineq[i0 + r]).max(0.0));
            }
        }
        ConstraintReport {
            treatment: BoundsTreatment::InteriorPoint,
            max_violation: violation(&self.values),
            stationarity: err.inf_du,
            complementarity: compl,
            multipliers: m,
            slacks: p.slacks.clone(),
            outer: Vec::new(),
        }
    }
}

/// The status for a linearization that failed, or the error if it is not the model's.
fn non_finite_status(e: SolverError) -> Result<Status, SolverError> {
    match e {
        SolverError::NonFiniteDerivative { stage, .. } => {
            Ok(Status::NonFiniteDerivatives { stage })
        }
        e => Err(e),
    }
}

/// The states of `p`'s controls rolled out from `x_0`.
fn rollout<M: Differentiable>(
    problem: &Problem<M>,
    l: &Layout,
    p: &mut Point,
    ws: &mut M::Workspace,
) -> Result<(), SolverError> {
    let nx = l.nx;
    p.states[..nx].copy_from_slice(problem.x0());
    for t in 0..l.horizon {
        let (head, tail) = p.states.split_at_mut((t + 1) * nx);
        let u = &p.controls[t * l.nu..(t + 1) * l.nu];
        problem
            .model()
            .step(t, &head[t * nx..], u, &mut tail[..nx], ws);
    }
    Ok(())
}

/// `out = a + alpha d`.
pub(super) fn axpy(out: &mut [f64], a: &[f64], alpha: f64, d: &[f64]) {
    for ((o, a), d) in out.iter_mut().zip(a).zip(d) {
        *o = a + alpha * d;
    }
}

/// The largest `α <= 1` with `v + α dv >= (1 - τ) v`.
pub(super) fn boundary_step(v: &[f64], dv: &[f64], tau: f64) -> f64 {
    v.iter().zip(dv).fold(
        1.0f64,
        |a, (v, d)| if *d < 0.0 { a.min(-tau * v / d) } else { a },
    )
}
