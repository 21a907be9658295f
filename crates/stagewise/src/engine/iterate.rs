//! The engine's state as values: an iterate (current, candidate, best) and the
//! Levenberg-Marquardt state, each moved or copied whole.

use super::shooting::Gaps;
use crate::model::{DynamicsHessian, StageDerivatives, TerminalDerivatives};

/// One trajectory of the solve: states, controls, stage costs, the cost and (multiple
/// shooting) the gaps.
#[derive(Debug, Clone)]
pub(super) struct Iterate {
    /// `x_0..x_T`, `(T+1)*nx`
    pub xs: Vec<f64>,
    /// `u_0..u_{T-1}`, `T*nu`
    pub us: Vec<f64>,
    /// `c_0..c_{T-1}, C_T`, `T+1`
    pub stage_costs: Vec<f64>,
    /// `J = sum of stage_costs`
    pub cost: f64,
    /// `x_0 - x̄_0` and `d_t = f(x̄_t, ū_t) - x̄_{t+1}`; zero in single shooting
    pub gaps: Gaps,
}

impl Iterate {
    /// Zero states and costs, the controls `us`.
    pub fn new(nx: usize, horizon: usize, us: &[f64]) -> Self {
        Self {
            xs: vec![0.0; (horizon + 1) * nx],
            us: us.to_vec(),
            stage_costs: vec![0.0; horizon + 1],
            cost: 0.0,
            gaps: Gaps::zeros(horizon, nx),
        }
    }

    /// Bytes [`new`](Self::new) allocates: states, controls, stage costs and gaps.
    pub fn allocated_bytes(nx: usize, nu: usize, horizon: usize) -> u128 {
        let (n, m, t) = (nx as u128, nu as u128, horizon as u128);
        let states = t.saturating_add(1).saturating_mul(n);
        let entries = states
            .saturating_mul(2)
            .saturating_add(t.saturating_mul(m))
            .saturating_add(t.saturating_add(1));
        entries.saturating_mul(8)
    }

    /// No buffers (a slot that is never used).
    pub fn empty() -> Self {
        Self {
            xs: Vec::new(),
            us: Vec::new(),
            stage_costs: Vec::new(),
            cost: f64::NAN,
            gaps: Gaps::zeros(0, 0),
        }
    }

    /// `self = other` without allocating (the gaps only where either has any).
    pub fn copy_from(&mut self, other: &Self) {
        self.copy_trajectory_from(other);
        if !(self.gaps.is_zero() && other.gaps.is_zero()) {
            self.gaps.copy_from(&other.gaps);
        }
    }

    /// The trajectory part (states, controls, stage costs, cost) of `other`, the gaps kept.
    pub fn copy_trajectory_from(&mut self, other: &Self) {
        self.xs.copy_from_slice(&other.xs);
        self.us.copy_from_slice(&other.us);
        self.stage_costs.copy_from_slice(&other.stage_costs);
        self.cost = other.cost;
    }
}

/// The Levenberg-Marquardt state: the shift μ and its growth factor Δ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct LmState {
    /// μ
    pub mu: f64,
    /// Δ
    pub delta: f64,
}

impl LmState {
    /// The state a solver starts with: μ at the rule's initial value (0 for the other
    /// regularizations), Δ = 1.
    pub fn initial(regularization: crate::options::Regularization) -> Self {
        let mu = match regularization {
            crate::options::Regularization::LevenbergMarquardt { initial, .. } => initial,
            _ => 0.0,
        };
        Self { mu, delta: 1.0 }
    }
}

/// The linearization at the current iterate: every stage's derivatives, the dynamics
/// Hessians `w·f_zz` (the curvatures other than Gauss-Newton), the terminal derivatives, the
/// costate `λ_T = C_T,x`, `λ_t = c_x + f_x' λ_{t+1}` and the gradient's largest |entry|,
/// with whether they describe the current iterate (`fresh`).
pub(super) struct Linearization {
    pub derivs: Vec<StageDerivatives>,
    /// per stage: the first non-finite derivative block of the last evaluation, if any
    pub non_finite: Vec<Option<&'static str>>,
    pub hess: Vec<DynamicsHessian>,
    pub term: TerminalDerivatives,
    /// `λ_0..λ_T`, `(T+1)*nx`
    pub costate: Vec<f64>,
    /// `max_t ||c_u + f_u' λ_{t+1}||_∞` (projected onto the control limits)
    pub gradient_norm: f64,
    /// evaluated at the current iterate (cleared when the iterate changes)
    pub fresh: bool,
}

impl Linearization {
    /// Bytes [`new`](Self::new) allocates: every stage's derivatives (and dynamics Hessians),
    /// the terminal derivatives, the failure marks and the costate.
    pub fn allocated_bytes(nx: usize, nu: usize, horizon: usize, with_hessians: bool) -> u128 {
        let t = horizon as u128;
        // each stage's blocks, and the struct holding them in the vector of stages
        let size = |s: usize| s as u128;
        let hess = if with_hessians {
            DynamicsHessian::allocated_bytes(nx, nu) + size(std::mem::size_of::<DynamicsHessian>())
        } else {
            0
        };
        let per_stage = StageDerivatives::allocated_bytes(nx, nu)
            .saturating_add(size(std::mem::size_of::<StageDerivatives>()))
            .saturating_add(hess)
            .saturating_add(size(std::mem::size_of::<Option<&'static str>>()));
        let costate = t
            .saturating_add(1)
            .saturating_mul(nx as u128)
            .saturating_mul(8);
        t.saturating_mul(per_stage)
            .saturating_add(TerminalDerivatives::allocated_bytes(nx))
            .saturating_add(costate)
    }

    /// Buffers for `horizon` stages; the dynamics Hessians only `with_hessians` (iLQR never
    /// reads them: at nx = 4 their three blocks were a quarter of the solver's memory per
    /// stage).
    pub fn new(nx: usize, nu: usize, horizon: usize, with_hessians: bool) -> Self {
        Self {
            derivs: (0..horizon)
                .map(|_| StageDerivatives::zeros(nx, nu))
                .collect(),
            non_finite: vec![None; horizon],
            hess: if with_hessians {
                (0..horizon)
                    .map(|_| DynamicsHessian::zeros(nx, nu))
                    .collect()
            } else {
                Vec::new()
            },
            term: TerminalDerivatives::zeros(nx),
            costate: vec![0.0; (horizon + 1) * nx],
            gradient_norm: f64::NAN,
            fresh: false,
        }
    }
}
