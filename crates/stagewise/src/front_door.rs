//! The front door: [`solve`] takes every problem the model can state, [`solve_from`] the
//! same from a [`Start`] with states (multiple shooting) and multipliers.

use crate::error::SolverError;
use crate::model::Problem;
use crate::observer::Observer;
use crate::result::{SolveResult, Start};
use crate::{Differentiable, Options, Solver};

/// Solves `problem` from `initial_controls` (`T*nu`, stage-major) with `options`, whatever
/// constraints it has:
///
/// * none: one engine solve ([`Solver::new`], [`Solver::solve`], [`Solver::result`]);
/// * control limits only, in the stage QP (where the default
///   [`BoundsTreatment::Automatic`](crate::BoundsTreatment::Automatic) puts them): one
///   engine solve with the box QP in every stage, reported with the limits' multipliers;
/// * general constraints, by the treatment
///   [`ConstraintOptions::bounds`](crate::ConstraintOptions::bounds) resolves to
///   ([`BoundsTreatment::resolve`](crate::BoundsTreatment::resolve)): by default the
///   interior-point method of [`crate::constrained::ipm`] for the exact-curvature methods
///   (`converged`: IPOPT's scaled KKT error within [`IpmOptions::tol`](crate::IpmOptions::tol))
///   and the augmented-Lagrangian outer loop of [`crate::constrained`] around the engine
///   for iLQR and Hybrid (`converged`: the violation, the Lagrangian's stationarity and the
///   complementarity within [`Options::constraints`]' tolerances), at the returned iterate.
///
/// The result's [`SolveResult::constraints`] carries the treatment, the violation,
/// stationarity, multipliers (and the augmented Lagrangian's outer records) whenever the
/// problem has constraints. An option that cannot
/// honour the problem's constraints (the sparse KKT step with control limits in the stage
/// QP) is an error naming it ([`SolverError::Unsupported`]).
///
/// A double integrator that must reach `x_T = (1, 0)` with `|u| <= 2` and the position at
/// most 1.05, `dt = 0.05`, `T = 100`, cost `sum 0.5 u² dt`. In continuous time the
/// minimum-energy transfer costs `6 / 125 = 0.048`, the limits slack at the optimum:
///
/// ```
/// use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
/// use stagewise::model::{AdConstraints, At, ConstraintDims};
/// use stagewise::{solve, BoundsTreatment, Method, NoObserver, Problem};
///
/// const DT: f64 = 0.05;
/// /// x = (position, velocity), x' = (p + dt v, v + dt u), c = 0.5 u² dt
/// struct DoubleIntegrator;
/// impl AdModel for DoubleIntegrator {
///     fn nx(&self) -> usize { 2 }
///     fn nu(&self) -> usize { 1 }
///     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
///         next[0] = x[0] + x[1] * DT;
///         next[1] = x[1] + u[0] * DT;
///         u[0] * u[0] * (0.5 * DT)
///     }
///     fn terminal<D: Scalar>(&self, _x: &[D]) -> D { D::from(0.0) }
/// }
/// /// x_T = (1, 0); position <= 1.05 at every stage
/// struct Reach;
/// impl AdConstraints for Reach {
///     fn dims(&self, at: At) -> ConstraintDims {
///         match at {
///             At::Terminal => ConstraintDims { eq: 2, ineq: 1 },
///             At::Stage(_) => ConstraintDims { eq: 0, ineq: 1 },
///         }
///     }
///     fn evaluate<D: Scalar>(&self, at: At, x: &[D], _u: &[D], eq: &mut [D], ineq: &mut [D]) {
///         if at == At::Terminal {
///             eq[0] = x[0] - 1.0;
///             eq[1] = x[1];
///         }
///         ineq[0] = x[0] - 1.05; // g <= 0
///     }
/// }
/// let problem = Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], 100).unwrap()
///     .with_control_bounds(&[-2.0], &[2.0]).unwrap()
///     .with_constraints(AutoDiff(Reach)).unwrap();
/// let r = solve(&problem, Method::Ddp.options(), &[0.0; 100], &mut NoObserver).unwrap();
/// assert!(r.status.converged(), "{}", r.status);
/// let x_t = &r.states[200..202];
/// assert!((x_t[0] - 1.0).abs() < 1e-6 && x_t[1].abs() < 1e-6);
/// assert!((r.cost - 0.048).abs() < 2e-3, "J = {}", r.cost);
/// // DDP: the interior point by default, to its tolerance 1e-8
/// assert_eq!(r.constraints.as_ref().unwrap().treatment, BoundsTreatment::InteriorPoint);
/// assert!(r.max_violation() <= 1e-8);
/// ```
pub fn solve<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    initial_controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    solve_from(
        problem,
        options,
        Start::controls(initial_controls),
        observer,
    )
}

/// [`solve`] from `start`: controls, and states (multiple shooting) or multipliers where
/// given (see [`Start`]). A start that does not fit the problem (lengths, non-finite
/// entries, negative inequality multipliers) is an error naming the entry; with states,
/// `converged` also needs every gap within [`Stopping::gap_tol`](crate::Stopping::gap_tol)
/// (the engine) or the constraint tolerance (the augmented Lagrangian counts the gaps in
/// its violation; the interior-point method in its primal infeasibility).
///
/// A double integrator (`x = (p, v)`, `dt = 0.1`, `T = 20`, cost `sum 0.5 u² dt`) that must
/// reach `x_T = (1, 0)`, started from the straight line of states from `(0, 0)` to `(1, 0)`
/// and zero controls, then again from the solution and its multipliers:
///
/// ```
/// use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
/// use stagewise::model::{AdConstraints, At, ConstraintDims};
/// use stagewise::{solve_from, Method, NoObserver, Problem, Start};
///
/// struct DoubleIntegrator;
/// impl AdModel for DoubleIntegrator {
///     fn nx(&self) -> usize { 2 }
///     fn nu(&self) -> usize { 1 }
///     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
///         next[0] = x[0] + x[1] * 0.1;
///         next[1] = x[1] + u[0] * 0.1;
///         u[0] * u[0] * 0.05
///     }
///     fn terminal<D: Scalar>(&self, _x: &[D]) -> D { D::from(0.0) }
/// }
/// struct Reach;
/// impl AdConstraints for Reach {
///     fn dims(&self, at: At) -> ConstraintDims {
///         let eq = if at == At::Terminal { 2 } else { 0 };
///         ConstraintDims { eq, ineq: 0 }
///     }
///     fn evaluate<D: Scalar>(&self, at: At, x: &[D], _u: &[D], eq: &mut [D], _g: &mut [D]) {
///         if at == At::Terminal {
///             eq[0] = x[0] - 1.0;
///             eq[1] = x[1];
///         }
///     }
/// }
/// let problem = Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], 20).unwrap()
///     .with_constraints(AutoDiff(Reach)).unwrap();
/// let line: Vec<f64> = (0..=20).flat_map(|t| [t as f64 / 20.0, 0.0]).collect();
/// let u0 = [0.0; 20];
/// let start = Start::controls(&u0).with_states(&line);
/// let r = solve_from(&problem, Method::Ddp.options(), start, &mut NoObserver).unwrap();
/// assert!(r.status.converged(), "{}", r.status);
/// assert!((r.states[40] - 1.0).abs() < 1e-6 && r.max_violation() <= 1e-6);
/// // warm: the solution's controls, states and multipliers
/// let w = solve_from(&problem, Method::Ddp.options(), r.warm_start(), &mut NoObserver).unwrap();
/// assert!(w.status.converged() && w.iterations <= r.iterations, "{}", w.status);
/// assert!((w.cost - r.cost).abs() <= 1e-6 * r.cost);
/// ```
pub fn solve_from<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    start: Start<'_>,
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    if let Some(m) = start.multipliers {
        m.check_for(problem)?;
    }
    if problem.constraints().is_some() || problem.bounds().is_some() {
        return crate::constrained::solve(problem, options, start, observer);
    }
    let mut solver = Solver::from_start(problem, options, start)?;
    solver.solve(observer)?;
    Ok(solver.result())
}
