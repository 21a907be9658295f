//! Python bindings of stagewise: `import stagewise`. The functions mirror the Rust API
//! (`stagewise::solve`, `stagewise::Options`, the built-in problems of `stagewise-problems`,
//! `stagewise reproduce`); the Python package (`python/stagewise/`) re-exports them with
//! docstrings and type stubs. The interpreter is released while Rust runs; a model written in
//! Python re-attaches for each of its calls ([`model`]).

mod constraints;
mod model;
mod options;

use model::{PyModel, WithDerivatives};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use stagewise::derivatives::FiniteDiff;
use stagewise::observer::Observer;
use stagewise::{Differentiable, IterationRecord, Method, Options};
use stagewise_problems::{params::parse_overrides, Builtin};
use std::ops::ControlFlow;

/// A problem: a built-in one (`stagewise.problem(name, **params)`) or a model written in
/// Python (`stagewise.Problem(model, x0, horizon)`).
#[pyclass(name = "Problem", module = "stagewise", frozen)]
pub struct PyProblem {
    kind: Kind,
}

enum Kind {
    Builtin(Box<Builtin>),
    User(User),
}

/// A problem around a Python model: what `Problem(...)` was given, validated.
struct User {
    model: Py<PyAny>,
    x0: Vec<f64>,
    horizon: usize,
    /// control limits `(lo, hi)`
    bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// state bounds `(lo, hi)`
    state_bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// general constraints (see [`constraints`])
    constraints: Option<Py<PyAny>>,
}

impl User {
    /// The Rust problem of model `m` (whose error slot the constraints share) with this
    /// problem's limits, bounds and constraints; a Python exception raised while reading the
    /// constraints' dimensions or ranges is raised here.
    fn problem<M: model::HasPyModel>(
        &self,
        py: Python<'_>,
        m: M,
    ) -> PyResult<stagewise::Problem<M>> {
        let slot = m.py_model().error.clone();
        let mut p =
            stagewise::Problem::new(m, self.x0.clone(), self.horizon).map_err(value_error)?;
        if let Some((lo, hi)) = &self.bounds {
            p = p.with_control_bounds(lo, hi).map_err(value_error)?;
        }
        if let Some((lo, hi)) = &self.state_bounds {
            p = p.with_state_bounds(lo, hi).map_err(value_error)?;
        }
        if let Some(c) = &self.constraints {
            let c =
                constraints::PyConstraints::new(py, c.clone_ref(py), self.horizon, slot.clone())?;
            let built = p.with_constraints(c);
            if let Some(e) = model::take_error(py, &slot) {
                return Err(e);
            }
            p = built.map_err(value_error)?;
        }
        Ok(p)
    }
}

/// `lo`, `hi` with the missing side infinite (`None` when both are missing).
fn sides(lo: Option<Vec<f64>>, hi: Option<Vec<f64>>, n: usize) -> Option<(Vec<f64>, Vec<f64>)> {
    match (lo, hi) {
        (None, None) => None,
        (lo, hi) => Some((
            lo.unwrap_or_else(|| vec![f64::NEG_INFINITY; n]),
            hi.unwrap_or_else(|| vec![f64::INFINITY; n]),
        )),
    }
}

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

#[pymethods]
impl PyProblem {
    /// `Problem(model, x0, horizon, u_min=None, u_max=None, x_min=None, x_max=None,
    /// constraints=None)`: a model written in Python (see the package docstring) from `x0`
    /// over `horizon` stages, with optional control limits and state bounds (`nu` or `nx`
    /// entries, the same at every stage, or `horizon` times as many; the state bounds apply
    /// to `x_1..x_T`) and general constraints (an object with `dims(t)` and
    /// `evaluate(t, x, u)`, see the package docstring).
    #[new]
    #[pyo3(signature = (model, x0, horizon, u_min=None, u_max=None, x_min=None, x_max=None, constraints=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: Py<PyAny>,
        x0: Vec<f64>,
        horizon: usize,
        u_min: Option<Vec<f64>>,
        u_max: Option<Vec<f64>>,
        x_min: Option<Vec<f64>>,
        x_max: Option<Vec<f64>>,
        constraints: Option<Py<PyAny>>,
    ) -> PyResult<Self> {
        let m = PyModel::new(py, model.clone_ref(py))?;
        let user = User {
            bounds: sides(u_min, u_max, m.nu),
            state_bounds: sides(x_min, x_max, m.nx),
            model,
            x0,
            horizon,
            constraints,
        };
        // the checks of the Rust constructors
        user.problem(py, FiniteDiff(m))?;
        Ok(Self {
            kind: Kind::User(user),
        })
    }
    /// States per stage.
    #[getter]
    fn nx(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(match &self.kind {
            Kind::Builtin(b) => b.nx(),
            Kind::User(u) => PyModel::new(py, u.model.clone_ref(py))?.nx,
        })
    }
    /// Controls per stage.
    #[getter]
    fn nu(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(match &self.kind {
            Kind::Builtin(b) => b.nu(),
            Kind::User(u) => PyModel::new(py, u.model.clone_ref(py))?.nu,
        })
    }
    /// Stages T.
    #[getter]
    fn horizon(&self) -> usize {
        match &self.kind {
            Kind::Builtin(b) => b.horizon(),
            Kind::User(u) => u.horizon,
        }
    }
    /// The built-in problem's name (None for a Python model).
    #[getter]
    fn name(&self) -> Option<&'static str> {
        match &self.kind {
            Kind::Builtin(b) => Some(b.name()),
            Kind::User(_) => None,
        }
    }
    fn __repr__(&self) -> String {
        match &self.kind {
            Kind::Builtin(b) => format!(
                "stagewise.problem({:?}) (nx = {}, nu = {}, T = {})",
                b.name(),
                b.nx(),
                b.nu(),
                b.horizon()
            ),
            Kind::User(u) => {
                format!("stagewise.Problem(<python model>, T = {})", u.horizon)
            }
        }
    }
}

/// The result of `solve`: the returned iterate (the last one if converged, else the best),
/// its gradient and the gains of the sweep at it, and the trace.
#[pyclass(name = "SolveResult", module = "stagewise", frozen)]
pub struct PyResult_ {
    r: stagewise::SolveResult,
    /// the model's derivatives were finite differences of its values (a Python model
    /// without `derivatives`): a non-finite "derivative" is a non-finite value it returned
    by_differences: bool,
}

/// One trace record as a dict: the core's serialization of it
/// ([`stagewise::result::TraceRecordJson`], the records of the CLI's `--json`), timings
/// included.
fn record_dict<'py>(py: Python<'py>, r: &IterationRecord) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, &stagewise::result::TraceRecordJson::new(r, true))
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

fn matrix<'py>(
    py: Python<'py>,
    v: &[f64],
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_slice(py, v).reshape([rows, cols])
}

#[pymethods]
impl PyResult_ {
    /// How the solve ended (`"converged"`, `"max iterations"`, ...). A Python model without
    /// `derivatives` whose step or cost turned NaN or infinite near the iterate (where its
    /// finite differences evaluate it) reports `"non-finite model values at stage t (in its
    /// finite differences)"`, not derivatives it never supplied.
    #[getter]
    fn status(&self) -> String {
        match self.r.status {
            stagewise::Status::NonFiniteDerivatives { stage } if self.by_differences => {
                format!("non-finite model values at stage {stage} (in its finite differences)")
            }
            s => s.name().to_string(),
        }
    }
    /// Whether first-order optimality (and, with constraints, feasibility) holds at the
    /// returned iterate.
    #[getter]
    fn converged(&self) -> bool {
        self.r.status.converged()
    }
    /// J of the returned iterate.
    #[getter]
    fn cost(&self) -> f64 {
        self.r.cost
    }
    /// Iterations run (inner iterations with constraints).
    #[getter]
    fn iterations(&self) -> usize {
        self.r.iterations
    }
    /// max_t |dJ/du_t|_inf at the returned iterate.
    #[getter]
    fn gradient_norm(&self) -> f64 {
        self.r.gradient_norm
    }
    /// The largest |gap| of the returned iterate (multiple shooting; 0 in single shooting).
    #[getter]
    fn max_gap(&self) -> f64 {
        self.r.max_gap
    }
    /// Controls, shape (T, nu).
    #[getter]
    fn controls<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.r.controls, self.r.horizon, self.r.nu)
    }
    /// States, shape (T+1, nx).
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.r.states, self.r.horizon + 1, self.r.nx)
    }
    /// The gradient dJ/du, shape (T, nu).
    #[getter]
    fn gradient<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.r.gradient, self.r.horizon, self.r.nu)
    }
    /// Feedforward terms k_t, shape (T, nu).
    #[getter]
    fn feedforward<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.r.feedforward, self.r.horizon, self.r.nu)
    }
    /// Feedback gains K_t, shape (T, nu, nx): u = u* + K_t (x - x*).
    #[getter]
    fn feedback<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let (t, m, n) = (self.r.horizon, self.r.nu, self.r.nx);
        // stored column-major per stage (K_t[:, j] contiguous)
        let mut v = vec![0.0; t * m * n];
        for s in 0..t {
            for j in 0..n {
                for i in 0..m {
                    v[s * m * n + i * n + j] = self.r.feedback[s * m * n + j * m + i];
                }
            }
        }
        PyArray1::from_vec(py, v).reshape([t, m, n])
    }
    /// One dict per iteration (the fields of the Rust `IterationRecord`).
    #[getter]
    fn trace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let l = PyList::empty(py);
        for r in &self.r.trace {
            l.append(record_dict(py, r)?)?;
        }
        Ok(l)
    }
    /// Constrained problems: the largest constraint violation (None without constraints).
    #[getter]
    fn max_violation(&self) -> Option<f64> {
        self.r.constraints.as_ref().map(|c| c.max_violation)
    }
    /// Constrained problems: the Lagrangian's stationarity (None without constraints).
    #[getter]
    fn stationarity(&self) -> Option<f64> {
        self.r.constraints.as_ref().map(|c| c.stationarity)
    }
    /// Constrained problems: the complementarity `max_j μ_j max(0, -g_j) / max(1, max μ)`,
    /// how far an inequality under a positive multiplier is slack (None without constraints).
    #[getter]
    fn complementarity(&self) -> Option<f64> {
        self.r.constraints.as_ref().map(|c| c.complementarity)
    }
    /// Constrained problems: the multipliers `{"eq", "ineq", "bounds"}` (None without).
    #[getter]
    fn multipliers<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(m) = self.r.multipliers() else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("eq", PyArray1::from_slice(py, &m.eq))?;
        d.set_item("ineq", PyArray1::from_slice(py, &m.ineq))?;
        d.set_item("bounds", PyArray1::from_slice(py, &m.bounds))?;
        Ok(Some(d))
    }
    /// constraints="ipm": the slacks `s = -g` of the inequality rows, stage by stage, each
    /// stage's general inequalities then its limit rows (None for the other treatments).
    #[getter]
    fn slacks<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        let c = self.r.constraints.as_ref()?;
        (c.treatment == stagewise::BoundsTreatment::InteriorPoint)
            .then(|| PyArray1::from_slice(py, &c.slacks))
    }
    fn __repr__(&self) -> String {
        format!(
            "SolveResult(status={:?}, cost={}, iterations={})",
            self.status(),
            self.r.cost,
            self.r.iterations
        )
    }
}

/// Stops a solve whose Python model raised, or on Ctrl-C: after every iteration it takes the
/// interpreter's lock for a moment and asks it for pending signals (`check_signals`), so a
/// KeyboardInterrupt ends a solve within one iteration.
struct StopOnError<'a> {
    model: Option<&'a PyModel>,
    interrupted: Option<PyErr>,
}
impl Observer for StopOnError<'_> {
    fn on_iteration(&mut self, _: &IterationRecord) -> ControlFlow<()> {
        if let Some(m) = self.model {
            if m.failed() {
                return ControlFlow::Break(());
            }
        }
        match Python::attach(|py| py.check_signals()) {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                self.interrupted = Some(e);
                ControlFlow::Break(())
            }
        }
    }
}

/// A solve's result, or the solver's error, or the signal (KeyboardInterrupt) that stopped it.
type Outcome = Result<Result<PyResult_, stagewise::SolverError>, PyErr>;

/// Where a solve from Python starts: the controls, and the states and multipliers
/// (`eq`, `ineq`, `bounds`) when given.
struct PyStart {
    controls: Vec<f64>,
    states: Option<Vec<f64>>,
    multipliers: Option<[Vec<f64>; 3]>,
}

impl PyStart {
    /// The arguments `states` (an array `(T+1, nx)`) and `multipliers` (a dict of arrays
    /// `eq`, `ineq`, `bounds`, as `SolveResult.multipliers` returns them) read into floats.
    fn new(
        controls: Vec<f64>,
        states: Option<Bound<'_, PyAny>>,
        multipliers: Option<Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let states = match states {
            None => None,
            Some(x) => Some(floats(&x, "states", "a float array of shape (T+1, nx)")?),
        };
        let multipliers = match multipliers {
            None => None,
            Some(m) => {
                let what =
                    "a dict of float arrays eq, ineq and bounds (as SolveResult.multipliers)";
                let d = m.cast::<PyDict>().map_err(|_| {
                    PyValueError::new_err(format!("invalid option `multipliers`: {what}"))
                })?;
                let mut lists: [Vec<f64>; 3] = Default::default();
                for (list, key) in lists.iter_mut().zip(["eq", "ineq", "bounds"]) {
                    let v = d.get_item(key)?.ok_or_else(|| {
                        PyValueError::new_err(format!(
                            "invalid option `multipliers`: no `{key}` ({what})"
                        ))
                    })?;
                    *list = floats(&v, &format!("multipliers[\"{key}\"]"), "a float array")?;
                }
                Some(lists)
            }
        };
        Ok(Self {
            controls,
            states,
            multipliers,
        })
    }
}

/// The entries of a float array, row-major; `ValueError` naming `name` otherwise.
fn floats(a: &Bound<'_, PyAny>, name: &str, what: &str) -> PyResult<Vec<f64>> {
    let a = numpy::PyReadonlyArrayDyn::<f64>::extract(a.as_borrowed())
        .map_err(|_| PyValueError::new_err(format!("invalid option `{name}`: {what}")))?;
    Ok(a.as_array().iter().copied().collect())
}

fn run<M: Differentiable>(
    p: &stagewise::Problem<M>,
    options: Options,
    start: &PyStart,
    model: Option<&PyModel>,
) -> Outcome {
    let mut stop = StopOnError {
        model,
        interrupted: None,
    };
    let mut multipliers = None;
    if let Some([eq, ineq, bounds]) = &start.multipliers {
        let mut m = stagewise::Multipliers::for_problem(p);
        (m.eq, m.ineq, m.bounds) = (eq.clone(), ineq.clone(), bounds.clone());
        multipliers = Some(m);
    }
    let mut from = stagewise::Start::controls(&start.controls);
    if let Some(x) = &start.states {
        from = from.with_states(x);
    }
    if let Some(m) = &multipliers {
        from = from.with_multipliers(m);
    }
    let r = stagewise::solve_from(p, options, from, &mut stop);
    if let Some(e) = stop.interrupted {
        return Err(e);
    }
    let by_differences = model.is_some_and(|m| !m.has_derivatives && !m.has_vectorized);
    Ok(r.map(|r| PyResult_ { r, by_differences }))
}

fn solver_error(e: stagewise::SolverError) -> PyErr {
    match e {
        stagewise::SolverError::InvalidOption { .. } | stagewise::SolverError::Model(_) => {
            value_error(e)
        }
        e => PyRuntimeError::new_err(e.to_string()),
    }
}

/// solve(problem, method="ddp", start=None, controls=None, states=None, multipliers=None,
///       **options) -> SolveResult
///
/// Solves `problem` (from `stagewise.problem(name, **params)` or `stagewise.Problem(model,
/// x0, horizon, ...)`) with one of the paper's methods and returns its `SolveResult` (status,
/// converged, cost, iterations, states, controls, gains, trace; with constraints also
/// max_violation, stationarity, complementarity and multipliers). Ctrl-C stops the solve
/// within one iteration and raises KeyboardInterrupt. A bad argument raises ValueError naming
/// it; a numerical failure is a status of the result, not an exception.
///
/// Arguments:
///     problem: Problem. The problem to solve.
///     method: str = "ddp". "ilqr", "ddp", "sn" (Stagewise Newton), "mixed", "sqp"
///         (Newton-SQP) or "hybrid".
///     start: int | None = None. A built-in problem's numbered start (1 is u = 0, the
///         default; a Python model has start 1 only).
///     controls: array (T, nu) | None = None. Initial controls instead of a start.
///     states: array (T+1, nx) | None = None. Initial states (multiple shooting): the
///         iterate is (states, controls) as they are, its gaps f(x_t, u_t) - x_{t+1}
///         closed by the steps; without them the states are the controls' rollout.
///     multipliers: dict | None = None. Initial multipliers of the constraints, the dict
///         of arrays "eq", "ineq", "bounds" a constrained SolveResult.multipliers returns:
///         the augmented Lagrangian's first estimate, the interior point's warm start
///         (see `stagewise::Start`). ValueError when they do not fit the problem.
///
/// Options (keywords; the Rust names and defaults of `stagewise::Options`, the method's
/// preset where it sets one):
///     max_iterations: int = 1000. Iteration limit.
///     gradient_tol: float = 1e-7. Converged when max |dJ/du| <= gradient_tol *
///         max(1, min(|J|, |J_0|)).
///     predicted_tol: float = 1e-12. The cost's relative rounding level.
///     cost_change_tol: float = 1e-12. The smallest measurable relative cost change.
///     stall_iterations: int = 10. Iterations without progress before `stalled`.
///     min_cost: float = -1e30, max_magnitude: float = 1e15. Divergence bounds (status
///         `diverged`).
///     time_limit: float | None = None. Wall-clock limit in seconds.
///     check_gradient: bool = True. Check the gradient by finite differences at convergence.
///     gap_tol: float = 1e-9. Multiple shooting: the largest gap a converged iterate keeps.
///     stopping: dict. The stopping rules above as one dict.
///     line_search: "default" | "paper" | dict(factor, min_alpha, accept_ratio,
///         require_decrease, max_trials, start="one"|"last").
///     curvature: "gauss-newton" | "value-gradient" | "costate" | "multipliers".
///     propagation: "nonlinear" | "linear".
///     regularization: "none" | "shift" | "eigen-shift" | "lm" | dict(kind=..., and the
///         kind's parameters: margin; delta; initial, min, max, factor).
///     step: "riccati" | "kkt". The sweep, or the sparse KKT solve (sn and sqp only).
///     switch_to_gauss_newton_below: float | None. Hybrid: switch for good below this step.
///     gauss_newton_fallback: bool. Exact curvatures: also try the Gauss-Newton step.
///     quu_eigenvalues: bool = False. Record Q_uu's smallest eigenvalue (a slow diagnostic).
///     quu_profile_iteration: int | None. Record every stage's Q_uu eigenvalues there.
///     fixed_size_kernels: bool = True, square_root: bool = True. The fast stages.
///     threads: int | None = None. Threads for the stage derivatives (None: automatic).
///     constraints: "auto" | "box" | "al" | "ipm" = "auto". auto: control limits alone in
///         the stage QP, general constraints by the interior-point method for ddp, sn, mixed
///         and sqp and by the augmented Lagrangian for ilqr and hybrid. box: control limits
///         in the stage QP and general constraints by the augmented Lagrangian; al:
///         everything in the augmented Lagrangian; ipm: everything in the primal-dual
///         interior-point method (its trace rows carry inf_pr, inf_du, complementarity, mu,
///         alpha_du, restoration).
///     ipm_tol: float = 1e-8. constraints="ipm": the KKT error to reach.
///     ipm_max_iterations: int = 500. constraints="ipm": its iteration limit.
///     barrier: "monotone" | "adaptive" = "monotone". constraints="ipm": how mu falls.
#[pyfunction]
#[pyo3(signature = (problem, method="ddp", start=None, controls=None, states=None, multipliers=None, **options))]
fn solve(
    py: Python<'_>,
    problem: &PyProblem,
    method: &str,
    start: Option<Bound<'_, PyAny>>,
    controls: Option<Bound<'_, PyAny>>,
    states: Option<Bound<'_, PyAny>>,
    multipliers: Option<Bound<'_, PyAny>>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyResult_> {
    let start: Option<usize> = match start {
        // (Python's None arrives as None)
        None => None,
        Some(s) => Some(s.extract::<usize>().map_err(|_| {
            PyValueError::new_err(format!(
                "invalid option `start`: the number of a built-in start, 1, 2, ... (initial \
                 controls go in `controls`); got {}",
                s.repr().map_or_else(|_| "?".into(), |r| r.to_string())
            ))
        })?),
    };
    let m: Method = method
        .parse()
        .map_err(|e| PyValueError::new_err(format!("invalid option `method`: {e}")))?;
    let mut o = options::options(m, options)?;
    let controls: Option<Vec<f64>> = match controls {
        None => None,
        Some(c) => Some(floats(&c, "controls", "a float array of shape (T, nu)")?),
    };
    if controls.is_some() && start.is_some() {
        return Err(PyValueError::new_err(
            "invalid option `start`: give start or controls, not both",
        ));
    }
    match &problem.kind {
        Kind::Builtin(b) => {
            let u0 = match controls {
                Some(u) => u,
                None => b.start(start.unwrap_or(1)).map_err(value_error)?,
            };
            let b: &Builtin = b;
            let from = PyStart::new(u0, states, multipliers)?;
            py.detach(|| stagewise_problems::with_problem!(b, p => run(p, o, &from, None)))?
                .map_err(solver_error)
        }
        Kind::User(user) => {
            let pm = PyModel::new(py, user.model.clone_ref(py))?;
            // a Python model is called under the interpreter's lock: one thread
            o.threads = Some(1);
            let u0 = match (controls, start) {
                (Some(u), _) => u,
                (None, None | Some(1)) => vec![0.0; user.horizon * pm.nu],
                (None, Some(k)) => {
                    return Err(PyValueError::new_err(format!(
                        "invalid option `start`: a Python model has start 1 (u = 0) only, got {k}"
                    )))
                }
            };
            let from = PyStart::new(u0, states, multipliers)?;
            if pm.has_vectorized {
                let m = model::Vectorized::new(pm, user.horizon);
                solve_user(py, user.problem(py, m)?, o, &from)
            } else if pm.has_derivatives {
                solve_user(py, user.problem(py, WithDerivatives(pm))?, o, &from)
            } else {
                solve_user(py, user.problem(py, FiniteDiff(pm))?, o, &from)
            }
        }
    }
}

/// A solve of a Python model in one of its forms; its own exception first (it says what went
/// wrong, and where), then the solver's error.
fn solve_user<M: model::HasPyModel>(
    py: Python<'_>,
    p: stagewise::Problem<M>,
    o: Options,
    from: &PyStart,
) -> PyResult<PyResult_> {
    let r = py.detach(|| run(&p, o, from, Some(p.model().py_model())));
    if let Some(e) = p.model().py_model().take_error(py) {
        return Err(e);
    }
    r?.map_err(solver_error)
}

/// `problems()`: every built-in problem as a dict (name, summary, constraints, params).
#[pyfunction]
fn problems(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let l = PyList::empty(py);
    for p in stagewise_problems::PROBLEMS {
        let d = PyDict::new(py);
        d.set_item("name", p.name)?;
        d.set_item("summary", p.summary)?;
        d.set_item("constraints", p.constraints)?;
        let params = PyDict::new(py);
        for s in p.params {
            params.set_item(s.key, (s.default, s.doc))?;
        }
        d.set_item("params", params)?;
        l.append(d)?;
    }
    Ok(l)
}

/// `problem(name, **params)`: a built-in problem, parameters as in `stagewise solve --set`.
#[pyfunction]
#[pyo3(signature = (name, **params))]
fn problem(name: &str, params: Option<&Bound<'_, PyDict>>) -> PyResult<PyProblem> {
    let mut set = Vec::new();
    if let Some(d) = params {
        for (k, v) in d.iter() {
            let v = if let Ok(b) = v.extract::<bool>() {
                b.to_string()
            } else {
                v.str()?.to_string()
            };
            set.push(format!("{}={v}", k.extract::<String>()?));
        }
    }
    let b =
        Builtin::build(name, &parse_overrides(&set).map_err(value_error)?).map_err(value_error)?;
    Ok(PyProblem {
        kind: Kind::Builtin(Box::new(b)),
    })
}

/// `reproduce(out="results", quick=False, only=None)`: the report of `stagewise reproduce`;
/// returns the ids written.
#[pyfunction]
#[pyo3(signature = (out="results", quick=false, only=None))]
fn reproduce(
    py: Python<'_>,
    out: &str,
    quick: bool,
    only: Option<Vec<String>>,
) -> PyResult<Vec<String>> {
    let opts = stagewise_report::ReproduceOptions {
        out: out.into(),
        only,
        quick,
        serial: false,
    };
    py.detach(|| {
        stagewise_report::reproduce(&opts, &stagewise_report::Silent)
            .map(|items| items.iter().map(|i| i.id.to_string()).collect())
            .map_err(|e| e.to_string())
    })
    .map_err(PyRuntimeError::new_err)
}

fn report_dict<'py>(
    py: Python<'py>,
    r: &stagewise::derivatives::DerivativeReport,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, err) in r.blocks() {
        d.set_item(name, err)?;
    }
    Ok(d)
}

/// `check_derivatives(problem, t, x, u, w=None)`: the model's derivatives at stage `t`, point
/// `(x, u)` and weight `w` (of `w·f_zz`; default ones) against central finite differences of
/// its values: the relative error of every block, `{"f_x": ..., ...}`. A Python model without
/// `derivatives` has finite differences on both sides (errors 0).
#[pyfunction]
#[pyo3(signature = (problem, t, x, u, w=None))]
fn check_derivatives<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    t: usize,
    x: Vec<f64>,
    u: Vec<f64>,
    w: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    use stagewise::derivatives::check_derivatives as check;
    let w = w.unwrap_or_else(|| vec![1.0; x.len()]);
    let r = match &problem.kind {
        Kind::Builtin(b) => {
            let b: &Builtin = b;
            stagewise_problems::with_problem!(b, p => check(p.model(), t, &x, &u, &w))
                .map_err(value_error)?
        }
        Kind::User(user) => {
            let pm = PyModel::new(py, user.model.clone_ref(py))?;
            let r = if pm.has_derivatives {
                let m = WithDerivatives(pm);
                let r = check(&m, t, &x, &u, &w);
                if let Some(e) = m.0.take_error(py) {
                    return Err(e);
                }
                r
            } else {
                let m = FiniteDiff(pm);
                let r = check(&m, t, &x, &u, &w);
                if let Some(e) = m.0.take_error(py) {
                    return Err(e);
                }
                r
            };
            r.map_err(value_error)?
        }
    };
    report_dict(py, &r)
}

fn simulate_with_workspace<M: stagewise::Model>(
    p: &stagewise::Problem<M>,
    policy: stagewise::closed_loop::FeedbackPolicy<'_>,
    noise: impl FnMut(usize, &mut [f64]),
) -> Result<stagewise::closed_loop::ClosedLoopRun, stagewise::ModelError> {
    let mut ws = p.model().workspace();
    stagewise::closed_loop::simulate(p, policy, noise, &mut ws)
}

/// `closed_loop(problem, result, noise=None)`: the feedback `u_t = u*_t + K_t (x_t - x*_t)` of
/// `result` (its controls, states and gains) on `problem` from its `x_0`, with the state noise
/// `noise` (T, nx) added after every step (None: none): a dict with `states` (T+1, nx),
/// `controls` (T, nu) and `cost`.
#[pyfunction]
#[pyo3(signature = (problem, result, noise=None))]
fn closed_loop<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    result: &PyResult_,
    noise: Option<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    use stagewise::closed_loop::{simulate, FeedbackPolicy};
    let (n, t_end) = (result.r.nx, result.r.horizon);
    let w: Vec<f64> = match noise {
        None => vec![0.0; t_end * n],
        Some(a) => {
            let a = numpy::PyReadonlyArrayDyn::<f64>::extract(a.as_borrowed())
                .map_err(|_| value_error("noise must be a float array of shape (T, nx)"))?;
            let v: Vec<f64> = a.as_array().iter().copied().collect();
            if v.len() != t_end * n {
                return Err(value_error(format!(
                    "noise has {} entries, expected T*nx = {}",
                    v.len(),
                    t_end * n
                )));
            }
            v
        }
    };
    let policy = FeedbackPolicy {
        states: &result.r.states,
        controls: &result.r.controls,
        gains: &result.r.feedback,
    };
    let noise = |t: usize, out: &mut [f64]| out.copy_from_slice(&w[t * n..(t + 1) * n]);
    let run = match &problem.kind {
        Kind::Builtin(b) => {
            let b: &Builtin = b;
            stagewise_problems::with_problem!(b, p => simulate_with_workspace(p, policy, noise))
                .map_err(value_error)?
        }
        Kind::User(user) => {
            let pm = PyModel::new(py, user.model.clone_ref(py))?;
            let p =
                stagewise::Problem::new(pm, user.x0.clone(), user.horizon).map_err(value_error)?;
            let r = simulate(&p, policy, noise, &mut ());
            if let Some(e) = p.model().take_error(py) {
                return Err(e);
            }
            r.map_err(value_error)?
        }
    };
    let d = PyDict::new(py);
    d.set_item("states", matrix(py, &run.states, t_end + 1, n)?)?;
    d.set_item("controls", matrix(py, &run.controls, t_end, result.r.nu)?)?;
    d.set_item("cost", run.cost)?;
    Ok(d)
}

/// The native module `stagewise._stagewise` (the package `stagewise` re-exports it).
#[pymodule]
fn _stagewise(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyProblem>()?;
    m.add_class::<PyResult_>()?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(problems, m)?)?;
    m.add_function(wrap_pyfunction!(problem, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce, m)?)?;
    m.add_function(wrap_pyfunction!(check_derivatives, m)?)?;
    m.add_function(wrap_pyfunction!(closed_loop, m)?)?;
    m.add(
        "METHODS",
        Method::ALL.iter().map(|m| m.name()).collect::<Vec<_>>(),
    )?;
    Ok(())
}
