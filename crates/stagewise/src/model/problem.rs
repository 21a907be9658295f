//! A validated problem: a model, the initial state `x_0` and the horizon `T`.

use super::constraint_set::{ConstraintSet, StateBounds};
use super::constraints::{Constraints, ControlBounds};
use super::Model;
use crate::error::ModelError;
use std::sync::Arc;

/// A finite-horizon problem `min sum_{t<T} c_t(x_t,u_t) + C_T(x_T)`, `x_{t+1} = f_t(x_t,u_t)`,
/// with `x_0` given, and optionally control limits `u_lo <= u_t <= u_hi`
/// ([`with_control_bounds`](Self::with_control_bounds)) and general constraints
/// `h = 0`, `g <= 0` ([`with_constraints`](Self::with_constraints)).
///
/// Controls and states are stored flat and stage-major: `u_t = controls[t*nu..(t+1)*nu]`,
/// `x_t = states[t*nx..(t+1)*nx]` for `t = 0..=T`.
#[derive(Debug, Clone)]
pub struct Problem<M> {
    model: M,
    x0: Vec<f64>,
    horizon: usize,
    bounds: Option<ControlBounds>,
    constraints: Option<ConstraintSet>,
}

/// The result of simulating a control sequence: `x_0..x_T`, the stage costs and the total.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// `(T+1)*nx` states, stage-major.
    pub states: Vec<f64>,
    /// `c_t(x_t, u_t)` for t = 0..T-1, then `C_T(x_T)` last (length T+1).
    pub stage_costs: Vec<f64>,
    /// `J = sum of stage_costs`.
    pub cost: f64,
}

impl<M: Model> Problem<M> {
    /// Builds and validates a problem: `nx, nu >= 1`, `T >= 1`, `x0` of length `nx`, finite.
    pub fn new(model: M, x0: Vec<f64>, horizon: usize) -> Result<Self, ModelError> {
        if model.nx() == 0 {
            return Err(ModelError::ZeroStateDim);
        }
        if model.nu() == 0 {
            return Err(ModelError::ZeroControlDim);
        }
        if horizon == 0 {
            return Err(ModelError::ZeroHorizon);
        }
        if x0.len() != model.nx() {
            return Err(ModelError::X0Length {
                expected: model.nx(),
                got: x0.len(),
            });
        }
        if let Some((index, &value)) = x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteX0 { index, value });
        }
        Ok(Self {
            model,
            x0,
            horizon,
            bounds: None,
            constraints: None,
        })
    }

    /// Adds box limits `lo <= u_t <= hi` on the controls: `nu` entries each (the same at every
    /// stage) or `T*nu` (stage-major); `±inf` for no limit. Validated: lengths, no NaN,
    /// `lo <= hi` ([`ModelError::BoundsLength`], [`ModelError::InvalidBound`]).
    ///
    /// ```
    /// # use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
    /// # #[derive(Clone)]
    /// # struct M;
    /// # impl AdModel for M {
    /// #     fn nx(&self) -> usize { 1 }
    /// #     fn nu(&self) -> usize { 1 }
    /// #     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], n: &mut [D]) -> D { n[0] = x[0] + u[0]; u[0] * u[0] }
    /// #     fn terminal<D: Scalar>(&self, x: &[D]) -> D { (x[0] - 1.0) * (x[0] - 1.0) }
    /// # }
    /// use stagewise::Problem;
    /// let p = Problem::new(AutoDiff(M), vec![0.0], 10).unwrap();
    /// assert!(p.clone().with_control_bounds(&[-1.0], &[1.0]).is_ok());
    /// assert!(p.clone().with_control_bounds(&[1.0], &[-1.0]).is_err());
    /// assert!(p.with_control_bounds(&[f64::NAN], &[1.0]).is_err());
    /// ```
    pub fn with_control_bounds(mut self, lo: &[f64], hi: &[f64]) -> Result<Self, ModelError> {
        self.bounds = Some(ControlBounds::new(self.nu(), self.horizon, lo, hi)?);
        Ok(self)
    }

    /// Adds general constraints `h_t = 0`, `lo <= g_t <= hi` (see [`Constraints`] and its
    /// [`ineq_bounds`](Constraints::ineq_bounds); `g_t <= 0` by default), replacing any given
    /// before; their dimensions and ranges are read and validated now
    /// ([`ModelError::TooManyEqualities`], [`ModelError::InvalidRange`]).
    pub fn with_constraints(mut self, c: impl Constraints + 'static) -> Result<Self, ModelError> {
        let dims = (self.nx(), self.nu(), self.horizon);
        let set = ConstraintSet::with_user(self.constraints.as_ref(), Arc::new(c), dims)?;
        self.constraints = Some(set);
        Ok(self)
    }

    /// Adds bounds `lo <= x_t <= hi` on the states at `t = 1..T` (`x_0` is given): `nx`
    /// entries each (the same at every stage) or `T*nx` (stage-major from `x_1`), `±inf` for
    /// no bound, replacing any given before. They are general inequality rows with exact
    /// Jacobians and no curvature (for the augmented Lagrangian and the interior-point method;
    /// see [`StateBounds`]). Validated: lengths, no NaN, `lo < hi`.
    ///
    /// ```
    /// # use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
    /// # #[derive(Clone)]
    /// # struct M;
    /// # impl AdModel for M {
    /// #     fn nx(&self) -> usize { 1 }
    /// #     fn nu(&self) -> usize { 1 }
    /// #     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], n: &mut [D]) -> D { n[0] = x[0] + u[0]; u[0] * u[0] }
    /// #     fn terminal<D: Scalar>(&self, x: &[D]) -> D { (x[0] - 1.0) * (x[0] - 1.0) }
    /// # }
    /// use stagewise::Problem;
    /// let p = Problem::new(AutoDiff(M), vec![0.0], 10).unwrap();
    /// let bounded = p.clone().with_state_bounds(&[f64::NEG_INFINITY], &[0.8]).unwrap();
    /// // one row x_t <= 0.8 at each of x_1..x_10
    /// assert_eq!(bounded.constraints().unwrap().total().ineq, 10);
    /// assert!(p.with_state_bounds(&[1.0], &[1.0]).is_err()); // an equality, not a bound
    /// ```
    pub fn with_state_bounds(mut self, lo: &[f64], hi: &[f64]) -> Result<Self, ModelError> {
        let dims = (self.nx(), self.nu(), self.horizon);
        let bounds = StateBounds::new(self.nx(), self.horizon, lo, hi)?;
        let set = ConstraintSet::with_states(self.constraints.as_ref(), bounds, dims)?;
        self.constraints = Some(set);
        Ok(self)
    }

    /// This problem from another initial state `x0` (`nx` finite entries), its limits and
    /// constraints kept: the problem a receding-horizon controller solves at a measured state.
    pub fn with_initial_state(mut self, x0: &[f64]) -> Result<Self, ModelError> {
        if x0.len() != self.nx() {
            return Err(ModelError::X0Length {
                expected: self.nx(),
                got: x0.len(),
            });
        }
        if let Some((index, &value)) = x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteX0 { index, value });
        }
        self.x0.copy_from_slice(x0);
        Ok(self)
    }

    /// The control limits, if any.
    pub fn bounds(&self) -> Option<&ControlBounds> {
        self.bounds.as_ref()
    }
    /// The general constraints, if any.
    pub fn constraints(&self) -> Option<&ConstraintSet> {
        self.constraints.as_ref()
    }
    /// This problem without its control limits (for treating them another way).
    pub fn without_control_bounds(&self) -> Self
    where
        M: Clone,
    {
        Self {
            bounds: None,
            ..self.clone()
        }
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }
    /// `x_0`.
    pub fn x0(&self) -> &[f64] {
        &self.x0
    }
    /// The number of control stages `T`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// `nx`.
    pub fn nx(&self) -> usize {
        self.model.nx()
    }
    /// `nu`.
    pub fn nu(&self) -> usize {
        self.model.nu()
    }

    /// Checks that `controls` has `T*nu` finite entries.
    pub fn check_controls(&self, controls: &[f64]) -> Result<(), ModelError> {
        let nu = self.nu();
        let expected = self.horizon * nu;
        if controls.len() != expected {
            return Err(ModelError::ControlsLength {
                expected,
                got: controls.len(),
            });
        }
        if let Some((i, &value)) = controls.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteControl {
                stage: i / nu,
                index: i % nu,
                value,
            });
        }
        Ok(())
    }

    /// Checks that `states` has `(T+1)*nx` finite entries.
    pub fn check_states(&self, states: &[f64]) -> Result<(), ModelError> {
        let nx = self.nx();
        let expected = (self.horizon + 1) * nx;
        if states.len() != expected {
            return Err(ModelError::StatesLength {
                expected,
                got: states.len(),
            });
        }
        if let Some((i, &value)) = states.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteState {
                stage: i / nx,
                index: i % nx,
                value,
            });
        }
        Ok(())
    }

    /// Simulates `controls` from `x_0` into `states` (length `(T+1)*nx`) and `stage_costs`
    /// (length `T+1`, terminal last); returns the total cost. Does not allocate.
    ///
    /// A non-finite state or cost is reported with its stage.
    pub fn rollout_into(
        &self,
        controls: &[f64],
        states: &mut [f64],
        stage_costs: &mut [f64],
        ws: &mut M::Workspace,
    ) -> Result<f64, ModelError> {
        self.rollout_from(&self.x0, controls, states, stage_costs, ws)
    }

    /// [`rollout_into`](Self::rollout_into) from another initial state `x0` (`nx` entries):
    /// the same model and horizon from a new measured state, as model predictive control
    /// needs. Does not allocate.
    pub fn rollout_from(
        &self,
        x0: &[f64],
        controls: &[f64],
        states: &mut [f64],
        stage_costs: &mut [f64],
        ws: &mut M::Workspace,
    ) -> Result<f64, ModelError> {
        let (nx, nu, t_max) = (self.nx(), self.nu(), self.horizon);
        debug_assert_eq!(states.len(), (t_max + 1) * nx);
        debug_assert_eq!(stage_costs.len(), t_max + 1);
        states[..nx].copy_from_slice(x0);
        let mut total = 0.0;
        for t in 0..t_max {
            let (head, tail) = states.split_at_mut((t + 1) * nx);
            let x = &head[t * nx..];
            let next = &mut tail[..nx];
            let c = self.checked_step(t, x, &controls[t * nu..(t + 1) * nu], next, ws)?;
            stage_costs[t] = c;
            total += c;
        }
        let ct = self.terminal_cost(&states[t_max * nx..], ws)?;
        stage_costs[t_max] = ct;
        Ok(total + ct)
    }

    /// `J = sum_t c_t(x_t, u_t) + C_T(x_T)` at `(states, controls)` as they are (whether or
    /// not they satisfy the dynamics: a multiple-shooting iterate), the stage costs into
    /// `stage_costs` (`T+1`, terminal last); `next` (`nx`) is scratch for the model's step.
    /// A non-finite cost or next state is reported with its stage. Does not allocate.
    pub fn cost_along(
        &self,
        (states, controls): (&[f64], &[f64]),
        stage_costs: &mut [f64],
        next: &mut [f64],
        ws: &mut M::Workspace,
    ) -> Result<f64, ModelError> {
        let (nx, nu, t_max) = (self.nx(), self.nu(), self.horizon);
        let mut total = 0.0;
        for t in 0..t_max {
            let (x, u) = (
                &states[t * nx..(t + 1) * nx],
                &controls[t * nu..(t + 1) * nu],
            );
            let c = self.checked_step(t, x, u, next, ws)?;
            stage_costs[t] = c;
            total += c;
        }
        let ct = self.terminal_cost(&states[t_max * nx..], ws)?;
        stage_costs[t_max] = ct;
        Ok(total + ct)
    }

    /// The model's step `next = f_t(x, u)`, returning `c_t(x, u)`; a non-finite cost or next
    /// state is an error naming the stage.
    fn checked_step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut M::Workspace,
    ) -> Result<f64, ModelError> {
        let c = self.model.step(t, x, u, next, ws);
        let what = if !c.is_finite() {
            "stage cost"
        } else if next.iter().any(|v| !v.is_finite()) {
            "next state"
        } else {
            return Ok(c);
        };
        Err(ModelError::NonFinite { what, stage: t })
    }

    /// `C_T(x_T)`, an error naming the terminal stage if it is not finite.
    fn terminal_cost(&self, x: &[f64], ws: &mut M::Workspace) -> Result<f64, ModelError> {
        let ct = self.model.terminal_cost(x, ws);
        if !ct.is_finite() {
            return Err(ModelError::NonFinite {
                what: "terminal cost",
                stage: self.horizon,
            });
        }
        Ok(ct)
    }

    /// Simulates `controls` (validated first) and returns the states and costs.
    pub fn rollout(&self, controls: &[f64]) -> Result<Rollout, ModelError> {
        self.check_controls(controls)?;
        let mut states = vec![0.0; (self.horizon + 1) * self.nx()];
        let mut stage_costs = vec![0.0; self.horizon + 1];
        let mut ws = self.model.workspace();
        let cost = self.rollout_into(controls, &mut states, &mut stage_costs, &mut ws)?;
        Ok(Rollout {
            states,
            stage_costs,
            cost,
        })
    }
}
