//! What the four continuous-time problems share: Euler/RK4 discretization on `Δt/dt`
//! substeps and a quadratic cost, built from the parameters.

use crate::params::{ParamError, ParamKind, ParamSpec, Params};
use stagewise::model::{ContinuousDynamics, CostRule, Discretized, QuadraticCost, Scheme};

/// `scheme` and `cost_rule`, shared by the continuous-time problems.
pub(crate) const SCHEME: ParamSpec = ParamSpec {
    key: "scheme",
    default: "euler",
    kind: ParamKind::Choice(&["euler", "rk4"]),
    doc: "integrator of each substep",
};
pub(crate) const COST_RULE: ParamSpec = ParamSpec {
    key: "cost_rule",
    default: "substeps",
    kind: ParamKind::Choice(&["substeps", "control"]),
    doc: "running cost summed over the substeps (h*l) or once per control step (Dt*l)",
};

/// Builds `Discretized(ode)` with `Q = q I`, `R = r I`, `Q_f = qf I` (keys `Q`, `R`, `Qf`),
/// `Δt` = key `Dt`, substeps = `Dt/dt`.
pub(crate) fn discretize<C: ContinuousDynamics>(
    name: &str,
    ode: C,
    p: &Params,
    xf: Vec<f64>,
) -> Result<Discretized<C>, ParamError> {
    let model_err = |source| ParamError::Model {
        problem: name.into(),
        source,
    };
    let substeps = p.substeps("Dt", "dt")?;
    // the documented domains: Q, Q_f positive semidefinite, R positive definite
    // no terminal weight where the terminal state is constrained instead (pendulum-reach)
    let has_qf = p.specs().iter().any(|s| s.key == "Qf");
    let qf = if has_qf { p.nonnegative("Qf")? } else { 0.0 };
    let (q, r) = (p.nonnegative("Q")?, p.positive("R")?);
    let cost = QuadraticCost::scaled_identity(ode.nu(), q, r, qf, xf).map_err(model_err)?;
    let scheme = match p.choice("scheme") {
        "rk4" => Scheme::Rk4,
        _ => Scheme::Euler,
    };
    let rule = match p.choice("cost_rule") {
        "control" => CostRule::ControlStep,
        _ => CostRule::Substeps,
    };
    Discretized::new(ode, cost, p.positive("Dt")?, substeps, scheme, rule).map_err(model_err)
}

/// `|u| <= u_max` (key `u_max`) on every control of every stage, if the parameter is set.
pub(crate) fn limit_controls<M: stagewise::Model>(
    problem: stagewise::Problem<M>,
    p: &Params,
) -> Result<stagewise::Problem<M>, stagewise::ModelError> {
    match p.limit("u_max") {
        Some(v) => {
            let nu = problem.nu();
            problem.with_control_bounds(&vec![-v; nu], &vec![v; nu])
        }
        None => Ok(problem),
    }
}
