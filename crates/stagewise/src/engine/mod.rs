//! The Riccati engine: one backward sweep and one forward pass, configured by [`Options`].
//!
//! Each iteration at the nominal trajectory `(x̄, ū)`:
//!
//! 1. [`Solver::compute_derivatives`] (`linearize.rs`): `f_x, f_u, c_x, c_u, c_xx, c_ux, c_uu` of every stage,
//!    the terminal derivatives, the costate `λ_T = C_T,x`, `λ_t = c_x + f_x' λ_{t+1}` and the
//!    exact gradient `dJ/du_t = c_u + f_u' λ_{t+1}`;
//! 2. [`Solver::backward_pass`] (`backward.rs`, one stage at a time by the stages of `stage/`;
//!    the `Q_uu` factorizations in `linalg/factor.rs`, the sparse KKT alternative in `kkt.rs`): from
//!    `v_T = C_T,x`, `S_T = C_T,xx`,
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
//!    with `w` chosen by [`Curvature`] and `Q̃` the regularized blocks ([`Regularization`](crate::Regularization)).
//!    Without a Levenberg-Marquardt shift μ the gains solve with the matrix of the value
//!    function (`Q_uu`, or the shifted `Q̃_uu` of the shift schemes) and `Q̃_ux = Q_ux`, so the
//!    sweep uses the equal short forms `v_t = Q_x + Q_ux' k`, `S_t = Q_xx + Q_ux' K`.
//!    Systems with `nx <= 16`, `nu <= 8` run each stage in a fixed-size kernel
//!    ([`Options::fixed_size_kernels`]) that computes the same equations; larger ones run a
//!    stage in square-root form where `S_{t+1} = L L'` and `Q_uu` are positive definite
//!    (`stage/square_root.rs`, [`Options::square_root`]: `M' = [f_u f_x]' L`, the stacked
//!    `[Q_uu Q_ux; Q_xu Q_xx] = [c_uu c_ux; c_xu c_xx] + M'M (+ w·f_zz)` factored once, its
//!    trailing factor `L_t` with `S_t = L_t L_t'`);
//!    the predicted change is `dJ(a) = a d1 + a²/2 d2`, `d1 = sum k'Q_u`, `d2 = sum k'Q̃_uu k`
//!    (`Q̃_uu = Q_uu` when unregularized);
//! 3. [`Solver::try_step`] (`forward.rs`): the forward pass of [`Propagation`](options::Propagation) for a step size `a`;
//! 4. [`Solver::accept_step`].
//!
//! [`Solver::solve`] (`iteration.rs`) runs these with the line search and the stopping rules. Everything is
//! allocated in [`Solver::new`]; an iteration allocates nothing.

mod backward;
mod forward;
mod iterate;
mod iteration;
pub mod kkt;
mod linearize;
pub mod reuse;
/// The engine's configuration (kept at this path; it lives in [`crate::options`]).
pub use crate::options;
mod parallel;
pub mod shooting;
mod stage;

use crate::error::SolverError;
use crate::linalg::blocks::MatStack;
use crate::linalg::factor::{self as linalg, mm};
use crate::model::{Problem, StageDerivatives};
use crate::options::{BoundsTreatment, Curvature, Options, StepSolver};
use crate::result::{IterationRecord, Start, Status};
use crate::Differentiable;
use faer::{Accum, Mat, MatMut, MatRef};
use iterate::{Iterate, Linearization, LmState};
use stage::gain::Gains;
use stage::value::SForm;
use stage::{classical, fixed_size as fixed, square_root};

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

/// Bytes a [`Solver`] allocates for `nx` states, `nu` controls and `horizon` stages: every
/// buffer that grows with the horizon, each sized by the function its constructor uses
/// (`Iterate::allocated_bytes`, `Linearization::allocated_bytes`, `MatStack::allocated_bytes`),
/// for the largest configuration (exact curvature with the Gauss-Newton fallback's candidate,
/// the square-root factors), and the trace's reservation; saturating instead of
/// overflowing. Not counted: the model's workspaces and the few `nx`-, `nu`-sized scratch
/// vectors (constant in the horizon), and the sparse KKT step's factorization.
pub fn memory_estimate(nx: usize, nu: usize, horizon: usize) -> u128 {
    let (n, m, t) = (nx as u128, nu as u128, horizon as u128);
    let stages = t.saturating_add(1);
    // cur, cand, best and the fallback's alt
    let iterates = Iterate::allocated_bytes(nx, nu, horizon).saturating_mul(4);
    let lin = Linearization::allocated_bytes(nx, nu, horizon, true);
    let value = MatStack::allocated_bytes(horizon + 1, nx, nx)
        .saturating_add(Gains::allocated_bytes(horizon, nx, nu));
    // lfac; k, qp_du, fd_gradient, fd_direction, quu_eigs; v, the two multiplier sets and the
    // fallback's copy of the QP multipliers
    let vectors = stages
        .saturating_mul(n.saturating_mul(n))
        .saturating_add(t.saturating_mul(m).saturating_mul(5))
        .saturating_add(stages.saturating_mul(n).saturating_mul(4))
        .saturating_mul(8);
    let s_form = stages.saturating_mul(std::mem::size_of::<SForm>() as u128);
    let trace = 1026 * std::mem::size_of::<IterationRecord>() as u128;
    [iterates, lin, value, vectors, s_form, trace]
        .into_iter()
        .fold(0u128, u128::saturating_add)
}

/// The problems the engine's `Solver` takes with `options`: general constraints and limits
/// in the augmented Lagrangian are [`crate::solve`]'s, control limits are the Riccati step's.
fn check_supported<M: crate::Model>(
    problem: &Problem<M>,
    options: &Options,
) -> Result<(), SolverError> {
    if problem.constraints().is_some() {
        return Err(SolverError::Unsupported {
            what: "general constraints",
            by: "the engine's Solver",
            hint: "solve the problem with stagewise::solve, which runs the interior-point \
                   method or the augmented Lagrangian around the engine",
        });
    }
    if problem.bounds().is_some() {
        if options.constraints.bounds == BoundsTreatment::AugmentedLagrangian {
            return Err(SolverError::Unsupported {
                what: "control limits in the augmented Lagrangian",
                by: "the engine's Solver",
                hint: "solve the problem with stagewise::solve, or keep the limits in \
                       the stage QP (constraints.bounds = StageQp)",
            });
        }
        if options.step == StepSolver::Kkt {
            return Err(SolverError::Unsupported {
                what: "control limits",
                by: "the sparse KKT step",
                hint: "use the Riccati step, or put the limits in the augmented \
                       Lagrangian (constraints.bounds = AugmentedLagrangian; the CLI's \
                       --constraints al)",
            });
        }
    }
    Ok(())
}

/// The controls clamped into the problem's control limits (with limits every iterate is
/// feasible, the first one too); borrowed as they are without limits.
fn clamped_controls<'u, M: crate::Model>(
    problem: &Problem<M>,
    controls: &'u [f64],
) -> std::borrow::Cow<'u, [f64]> {
    let Some(b) = problem.bounds() else {
        return std::borrow::Cow::Borrowed(controls);
    };
    let nu = problem.nu();
    let mut u = controls.to_vec();
    for t in 0..problem.horizon() {
        b.clamp(t, &mut u[t * nu..(t + 1) * nu]);
    }
    std::borrow::Cow::Owned(u)
}

/// The machine's available memory in bytes (`MemAvailable` of `/proc/meminfo`), where the
/// system tells it.
pub fn available_memory() -> Option<u128> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u128 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Whether a fixed-size stage kernel covers systems of `nx` states and `nu` controls (then
/// [`Options::fixed_size_kernels`] selects it): `nx <= 16` and `nu <= 8`.
pub fn fixed_size_kernel_covers(nx: usize, nu: usize) -> bool {
    fixed::kernel(nx, nu, false).is_some()
}

/// `out = c + f' w`: `Q_x`, `Q_u` of the sweep (`w = v_{t+1}`), the costate and the gradient
/// (`w = λ_{t+1}`). Small `f` by one dot product per column, directly rather than through
/// [`mm`]'s copy-then-add (4x1 LQR derivatives 9.6 against 11.2 us); large `f` by faer's
/// matrix-vector product, which runs several columns at once (n = 100: 2.6 against 4.6 us
/// per stage for column dots).
fn first_order(out: &mut [f64], c: &[f64], f: MatRef<'_, f64>, w: &[f64]) {
    if f.nrows() * f.ncols() <= linalg::SMALL {
        for (j, (o, c)) in out.iter_mut().zip(c).enumerate() {
            *o = c + linalg::dot(crate::linalg::col_slice(f, j), w);
        }
    } else {
        out.copy_from_slice(c);
        mm(col_mut(out), Accum::Add, f.transpose(), col(w), 1.0);
    }
}

/// The solver: a problem, its options and every buffer an iteration needs.
pub struct Solver<'p, M: Differentiable> {
    problem: &'p Problem<M>,
    /// the initial state (the problem's, until [`Solver::set_initial_state`])
    x0: Vec<f64>,
    /// how a new `x_0` or a shift makes the next iterate
    warm: reuse::WarmStart,
    /// the control limits (the problem's, until [`Solver::set_control_bounds`])
    bounds: Option<crate::model::ControlBounds>,
    opts: Options,
    nx: usize,
    nu: usize,
    horizon: usize,
    ws: M::Workspace,
    stages: parallel::Stages<M::Workspace>,
    /// the iterate, the candidate of the forward pass in progress, and the best accepted
    /// iterate of this solve
    cur: Iterate,
    cand: Iterate,
    best: Iterate,
    /// the exact-curvature candidate while the Gauss-Newton fallback step is tried (its
    /// `cost` and `gaps` unused; empty without the fallback)
    alt: Iterate,
    qp_multipliers_alt: Vec<f64>,
    /// the sweep and forward pass in progress are the Gauss-Newton fallback's
    fallback_now: bool,
    /// the gradient and a direction of the finite-difference check at convergence (`T*nu`)
    fd_gradient: Vec<f64>,
    fd_direction: Vec<f64>,
    /// the Gauss-Newton fallback's Levenberg-Marquardt state (swapped whole with `lm`)
    lm_fallback: LmState,
    /// the weight ν of the gaps in the merit `J + ν ||d||_1` (nondecreasing over a solve)
    merit_weight: f64,
    /// `v_{t+1} + S_{t+1} d_t` of the stage being swept (nx)
    v_gap: Vec<f64>,
    /// the sweep's gap terms of the predicted change: `sum_t (v_{t+1}' d_t + d_t' S_{t+1} d_t / 2)
    /// + v_0' δx_0 + δx_0' S_0 δx_0 / 2`
    gap_const: f64,
    /// the derivatives, costate and gradient at the current iterate
    lin: Linearization,
    /// the multipliers Newton-SQP carries (`(T+1)*nx`) and whether they are set
    multipliers: Vec<f64>,
    have_multipliers: bool,
    /// `J` when [`Solver::solve`] started (the scale of the gradient tolerance)
    start_cost: f64,
    /// derivatives and a sweep were attempted at the current iterate (by the solve loop)
    linearized_here: bool,
    // the QP solution
    k: Vec<f64>,
    /// the gains `K_t` of the last sweep (matrices, or the square-root stage's factor columns)
    gains: Gains,
    v: Vec<f64>,
    s: MatStack,
    /// the factors `L_t` of the value Hessians the square-root stage produced (`(T+1)*nx*nx`)
    lfac: Vec<f64>,
    /// per stage: which of `s` and `lfac` hold `S_t`
    s_form: Vec<SForm>,
    sqrt: square_root::Scratch,
    /// stages of the last sweep done by the square-root stage
    square_root_stages: usize,
    /// nx scratch
    tmp_n: Vec<f64>,
    dx: Vec<f64>,
    dxn: Vec<f64>,
    du: Vec<f64>,
    qp_multipliers: Vec<f64>,
    qp_du: Vec<f64>,
    qp_fresh: bool,
    sweep: classical::Scratch,
    /// the fixed-size stage kernel for this (nx, nu), if one covers it and it is enabled
    fixed: Option<fixed::Kernel>,
    kkt: Option<kkt::KktSystem>,
    /// the last sweep's predicted-change terms `d1`, `d2` and diagnostics (smallest `Q_uu`
    /// eigenvalue, stages where it is not positive definite, clamped controls, the
    /// regularization used)
    qp_stats: stage::StageStats,
    sweeps: usize,
    quu_eigs: Vec<f64>,
    quu_profile: Option<Vec<f64>>,
    // state of the iteration
    /// the Levenberg-Marquardt state in force
    lm: LmState,
    alpha_last: f64,
    gauss_newton_now: bool,
    iteration: usize,
    trace: Vec<IterationRecord>,
    status: Option<Status>,
}

/// The solver's own model workspace (its serial evaluations, over every stage) and the
/// threads' (one per chunk), each prepared for its stages and for the dynamics Hessians when
/// the method asks for them (every curvature but Gauss-Newton), of the workspace that
/// evaluated the stage's derivatives ([`parallel::Stages::evaluating`]).
fn workspaces<M: Differentiable>(
    problem: &Problem<M>,
    threads: Option<usize>,
    hessians: bool,
) -> Result<(M::Workspace, parallel::Stages<M::Workspace>), SolverError> {
    let (model, horizon) = (problem.model(), problem.horizon());
    let mut ws = model.workspace();
    model.prepare_workspace(&mut ws, 0..horizon, hessians);
    let stages = parallel::Stages::new(threads, horizon, |chunk| {
        let mut w = model.workspace();
        model.prepare_workspace(&mut w, chunk, hessians);
        w
    })
    .map_err(|reason| SolverError::InvalidOption {
        field: "threads",
        reason,
    })?;
    Ok((ws, stages))
}

impl<'p, M: Differentiable> Solver<'p, M> {
    /// Validates the options and the initial controls (`T*nu`, stage-major), allocates every
    /// buffer and rolls out the initial trajectory.
    pub fn new(
        problem: &'p Problem<M>,
        options: Options,
        initial_controls: &[f64],
    ) -> Result<Self, SolverError> {
        Self::build(problem, options, initial_controls, true)
    }

    /// As [`new`](Self::new), with the iterate `(states, controls)` as they are (multiple
    /// shooting, [`set_trajectory`](Self::set_trajectory)) instead of the controls' rollout,
    /// which is never computed: a start whose rollout leaves the finite numbers (an unstable
    /// system's) is a start here.
    pub fn from_trajectory(
        problem: &'p Problem<M>,
        options: Options,
        states: &[f64],
        controls: &[f64],
    ) -> Result<Self, SolverError> {
        let mut solver = Self::build(problem, options, controls, false)?;
        solver.set_trajectory(states, controls)?;
        Ok(solver)
    }

    /// The solver at `start`'s controls, and at its states when given
    /// ([`from_trajectory`](Self::from_trajectory)); its multipliers are not the engine's
    /// (the constraints' treatments take them).
    pub fn from_start(
        problem: &'p Problem<M>,
        options: Options,
        start: Start<'_>,
    ) -> Result<Self, SolverError> {
        match start.states {
            Some(states) => Self::from_trajectory(problem, options, states, start.controls),
            None => Self::new(problem, options, start.controls),
        }
    }

    /// The solver at `initial_controls`, their rollout its iterate if `roll_out` (else the
    /// iterate's states and cost are left for [`set_trajectory`](Self::set_trajectory)).
    fn build(
        problem: &'p Problem<M>,
        options: Options,
        initial_controls: &[f64],
        roll_out: bool,
    ) -> Result<Self, SolverError> {
        options.validate()?;
        problem.check_controls(initial_controls)?;
        let (nx, nu, horizon) = (problem.nx(), problem.nu(), problem.horizon());
        check_supported(problem, &options)?;
        let clamped = clamped_controls(problem, initial_controls);
        let initial_controls = &clamped[..];
        let bytes = memory_estimate(nx, nu, horizon);
        if let Some(available) = available_memory().filter(|&a| bytes > a) {
            return Err(SolverError::TooLarge {
                nx,
                nu,
                horizon,
                bytes,
                available,
            });
        }
        let hessians = options.curvature != Curvature::GaussNewton;
        let (mut ws, stages) = workspaces(problem, options.threads, hessians)?;
        let mut cur = Iterate::new(nx, horizon, initial_controls);
        cur.cost = if roll_out {
            problem.rollout_into(initial_controls, &mut cur.xs, &mut cur.stage_costs, &mut ws)?
        } else {
            f64::NAN
        };
        let lm = LmState::initial(options.regularization);
        let kkt = (options.step == StepSolver::Kkt).then(|| kkt::KktSystem::new(nx, nu, horizon));
        let fixed = if options.fixed_size_kernels {
            fixed::kernel(nx, nu, problem.bounds().is_some())
        } else {
            None
        };
        // the gains' factor columns: only where square-root stages can run
        let square_root_gains = options.square_root && fixed.is_none();
        let max_iter = options.stopping.max_iterations;
        let gauss_newton_only = !hessians;
        let fallback = !gauss_newton_only && options.gauss_newton_fallback;
        Ok(Self {
            problem,
            x0: problem.x0().to_vec(),
            warm: reuse::WarmStart::OpenLoop,
            bounds: problem.bounds().cloned(),
            merit_weight: 0.0,
            v_gap: vec![0.0; nx],
            gap_const: 0.0,
            opts: options,
            nx,
            nu,
            horizon,
            ws,
            stages,
            alt: if fallback {
                Iterate::new(nx, horizon, initial_controls)
            } else {
                Iterate::empty()
            },
            qp_multipliers_alt: vec![0.0; if fallback { (horizon + 1) * nx } else { 0 }],
            fallback_now: false,
            lm_fallback: lm,
            fd_gradient: vec![0.0; horizon * nu],
            fd_direction: vec![0.0; horizon * nu],
            cand: cur.clone(),
            best: cur.clone(),
            lin: Linearization::new(nx, nu, horizon, !gauss_newton_only),
            multipliers: vec![0.0; (horizon + 1) * nx],
            have_multipliers: false,
            linearized_here: false,
            start_cost: cur.cost,
            cur,
            k: vec![0.0; horizon * nu],
            gains: Gains::new(horizon, nx, nu, square_root_gains),
            v: vec![0.0; (horizon + 1) * nx],
            s: MatStack::zeros(horizon + 1, nx, nx),
            lfac: if options.square_root {
                vec![0.0; (horizon + 1) * nx * nx]
            } else {
                Vec::new()
            },
            s_form: vec![SForm::Matrix; horizon + 1],
            sqrt: square_root::Scratch::new(
                if options.square_root { nx } else { 0 },
                if options.square_root { nu } else { 0 },
            ),
            square_root_stages: 0,
            tmp_n: vec![0.0; nx],
            dx: vec![0.0; nx],
            dxn: vec![0.0; nx],
            du: vec![0.0; nu],
            qp_multipliers: vec![0.0; (horizon + 1) * nx],
            qp_du: vec![0.0; horizon * nu],
            qp_fresh: false,
            sweep: classical::Scratch::new(nx, nu, problem.bounds().is_some()),
            fixed,
            kkt,
            qp_stats: stage::StageStats::new(),
            sweeps: 0,
            quu_eigs: vec![0.0; horizon * nu],
            quu_profile: None,
            lm,
            alpha_last: 1.0,
            gauss_newton_now: options.curvature == Curvature::GaussNewton,
            iteration: 0,
            trace: Vec::with_capacity(max_iter.saturating_add(2).min(1024)),
            status: None,
        })
    }

    /// The options.
    pub fn options(&self) -> &Options {
        &self.opts
    }
    /// `J` of the current iterate.
    pub fn cost(&self) -> f64 {
        self.cur.cost
    }
    /// The current states `(T+1)*nx`.
    pub fn states(&self) -> &[f64] {
        &self.cur.xs
    }
    /// The current controls `T*nu`.
    pub fn controls(&self) -> &[f64] {
        &self.cur.us
    }
    /// The costate `λ_0..λ_T` (`(T+1)*nx`) of the last [`compute_derivatives`](Self::compute_derivatives).
    pub fn costate(&self) -> &[f64] {
        &self.lin.costate
    }
    /// Whether [`compute_derivatives`](Self::compute_derivatives) evaluates the stages on
    /// several threads: as [`Options::threads`] asks, or, when it is `None`, as chosen from the
    /// first evaluation (serial until then; see [`Options::threads`]).
    pub fn parallel_derivatives(&self) -> bool {
        !self.stages.is_serial()
    }
    /// `max_t ||c_u + f_u' λ_{t+1}||_∞` of the last [`compute_derivatives`](Self::compute_derivatives).
    pub fn gradient_norm(&self) -> f64 {
        self.lin.gradient_norm
    }
    /// The exact gradient `dJ/du_t = c_u + f_u' λ_{t+1}` (`T*nu`), into `out`.
    pub fn gradient(&self, out: &mut [f64]) {
        let (nx, nu) = (self.nx, self.nu);
        for t in 0..self.horizon {
            first_order(
                &mut out[t * nu..(t + 1) * nu],
                self.lin.derivs[t].cu(),
                self.lin.derivs[t].fu(),
                &self.lin.costate[(t + 1) * nx..(t + 2) * nx],
            );
        }
    }
    /// Feedforward `k_t` of the last sweep.
    pub fn feedforward(&self, t: usize) -> &[f64] {
        &self.k[t * self.nu..(t + 1) * self.nu]
    }
    /// Feedback `K_t` (nu×nx) of the last sweep, column `j` (the gains on state `j`, `nu`
    /// entries): `u_t = ū_t + a k_t + sum_j K_t[:, j] (x_t - x̄_t)[j]`. A square-root stage
    /// keeps its gain as the factor columns `[L_uu; L_xu]` of its stage QP, which the forward
    /// pass applies as `K δx = -L_uu^{-T} (L_xu' δx)`; the matrix `K_t = -L_uu^{-T} L_xu'` is
    /// formed here on first use (hence `&mut self`).
    pub fn feedback_column(&mut self, t: usize, j: usize) -> &[f64] {
        self.gains.col(t, j)
    }
    /// Feedback `K_t` (nu×nx) of the last sweep into `out` (`nu*nx` entries, column-major:
    /// the layout of [`SolveResult::feedback`](crate::SolveResult::feedback) per stage),
    /// formed from the factor columns where the stage holds those.
    ///
    /// # Panics
    /// If `out` does not have `nu*nx` entries.
    pub fn feedback_into(&self, t: usize, out: &mut [f64]) {
        assert_eq!(
            out.len(),
            self.nu * self.nx,
            "feedback_into needs nu*nx entries"
        );
        self.gains.write_into(t, out);
    }
    /// Feedback `K_t` (nu×nx) of the last sweep as a faer view (formed on first use, as in
    /// [`feedback_column`](Self::feedback_column)).
    pub fn feedback(&mut self, t: usize) -> MatRef<'_, f64> {
        self.gains.get(t)
    }
    /// Value gradient `v_t` of the last sweep.
    pub fn value_gradient(&self, t: usize) -> &[f64] {
        &self.v[t * self.nx..(t + 1) * self.nx]
    }
    /// Value Hessian `S_t` (nx×nx) of the last sweep into `out` (`nx*nx` entries,
    /// column-major).
    ///
    /// # Panics
    /// If `out` does not have `nx*nx` entries.
    pub fn value_hessian_into(&mut self, t: usize, out: &mut [f64]) {
        assert_eq!(
            out.len(),
            self.nx * self.nx,
            "value_hessian_into needs nx*nx entries"
        );
        let nx = self.nx;
        let s = self.value_hessian(t);
        for (j, o) in out.chunks_exact_mut(nx).enumerate() {
            for (i, v) in o.iter_mut().enumerate() {
                *v = s[(i, j)];
            }
        }
    }
    /// Value Hessian `S_t` of the last sweep as a faer view (formed as `L_t L_t'` here if
    /// the square-root stage left only its factor).
    pub fn value_hessian(&mut self, t: usize) -> MatRef<'_, f64> {
        self.value_hessian_formed(t);
        self.s.get(t)
    }
    /// Which stages of the last sweep ran the square-root stage.
    pub fn square_root_stages(&self) -> usize {
        self.square_root_stages
    }
    /// `(d1, d2)` of the last sweep: `dJ(a) = a d1 + a²/2 d2`.
    pub fn expected_change_terms(&self) -> (f64, f64) {
        (self.qp_stats.d1, self.qp_stats.d2)
    }
    /// `dJ(a)`.
    pub fn expected_change(&self, alpha: f64) -> f64 {
        alpha * self.qp_stats.d1 + 0.5 * alpha * alpha * self.qp_stats.d2
    }
    /// The derivatives of stage `t` at the current iterate.
    pub fn stage_derivatives(&self, t: usize) -> &StageDerivatives {
        &self.lin.derivs[t]
    }
    /// The weights `w_{t+1}` the next sweep uses for stage `t`, if they are known before the
    /// sweep (costate or multipliers; `None` for Gauss-Newton and DDP).
    pub fn curvature_weights(&self, t: usize) -> Option<&[f64]> {
        let nx = self.nx;
        match self.curvature_now() {
            Curvature::Costate => Some(&self.lin.costate[(t + 1) * nx..(t + 2) * nx]),
            Curvature::Multipliers => {
                let src = if self.have_multipliers {
                    &self.multipliers
                } else {
                    &self.lin.costate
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

    /// The curvature of the step in progress: the method's, or Gauss-Newton after the switch
    /// ([`Options::switch_to_gauss_newton_below`]) and for the Gauss-Newton fallback's step.
    /// The one place the sweep, the derivatives, the KKT step and the records read it from.
    fn curvature_now(&self) -> Curvature {
        if self.gauss_newton_now || self.fallback_now {
            Curvature::GaussNewton
        } else {
            self.opts.curvature
        }
    }

    /// The propagation of the step in progress: the method's, or nonlinear for the
    /// Gauss-Newton fallback's step (which is iLQR's).
    fn propagation_now(&self) -> crate::options::Propagation {
        if self.fallback_now {
            crate::options::Propagation::Nonlinear
        } else {
            self.opts.propagation
        }
    }
}
