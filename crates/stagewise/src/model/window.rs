//! A problem's stages `first..T` as a problem of their own: the shrinking horizon of model
//! predictive control on a task that ends at `T` ([`Problem::window`]).

use super::{DynamicsHessian, Model, Problem, StageDerivatives, TerminalDerivatives};
use crate::error::ModelError;
use crate::Differentiable;

/// The model of stages `first..` of another: its stage `t` is the other's stage `first + t`
/// (so time-varying dynamics and costs keep their time).
#[derive(Debug, Clone, Copy)]
pub struct Window<'a, M> {
    model: &'a M,
    first: usize,
}

impl<'a, M> Window<'a, M> {
    /// Stages `first..` of `model`.
    pub fn new(model: &'a M, first: usize) -> Self {
        Self { model, first }
    }
    /// The first stage.
    pub fn first(&self) -> usize {
        self.first
    }
}

impl<M: Model> Model for Window<'_, M> {
    type Workspace = M::Workspace;
    fn nx(&self) -> usize {
        self.model.nx()
    }
    fn nu(&self) -> usize {
        self.model.nu()
    }
    fn workspace(&self) -> Self::Workspace {
        self.model.workspace()
    }
    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Self::Workspace,
    ) -> f64 {
        self.model.step(self.first + t, x, u, next, ws)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut Self::Workspace) -> f64 {
        self.model.terminal_cost(x, ws)
    }
}

impl<M: Differentiable> Differentiable for Window<'_, M> {
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.model.derivatives(self.first + t, x, u, out, ws)
    }
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut Self::Workspace,
    ) {
        self.model
            .dynamics_hessian(self.first + t, x, u, w, out, ws)
    }
    /// The other's stages `first + stages`.
    fn prepare_workspace(
        &self,
        ws: &mut Self::Workspace,
        stages: core::ops::Range<usize>,
        dynamics_hessians: bool,
    ) {
        let shifted = self.first + stages.start..self.first + stages.end;
        self.model.prepare_workspace(ws, shifted, dynamics_hessians)
    }
    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.model.terminal_derivatives(x, out, ws)
    }
}

impl<M: Model> Problem<M> {
    /// Stages `first..T` from the state `x0` as a problem of `T - first` stages, with the
    /// control limits of those stages. General constraints are not carried over
    /// ([`ModelError::InvalidParameter`] if there are any) and `first < T`
    /// ([`ModelError::StageOutOfRange`]). Allocates (the limits and `x0`).
    pub fn window(&self, first: usize, x0: &[f64]) -> Result<Problem<Window<'_, M>>, ModelError> {
        let t_end = self.horizon();
        if first >= t_end {
            return Err(ModelError::StageOutOfRange {
                stage: first,
                horizon: t_end,
            });
        }
        if self.constraints().is_some() {
            return Err(ModelError::InvalidParameter {
                name: "window".into(),
                reason: "a window of a problem with general constraints is not supported".into(),
            });
        }
        let p = Problem::new(Window::new(self.model(), first), x0.to_vec(), t_end - first)?;
        match self.bounds() {
            Some(b) => {
                let nu = self.nu();
                p.with_control_bounds(&b.all_lo()[first * nu..], &b.all_hi()[first * nu..])
            }
            None => Ok(p),
        }
    }
}
