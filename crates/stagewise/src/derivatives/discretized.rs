//! [`AdModel`] of a discretized continuous-time model: the composed substep map written
//! generically, the reference its propagated derivatives are tested against.

use super::autodiff::{AdModel, Scalar};
use crate::model::continuous::{ContinuousDynamics, Discretized, RunningCost};

impl<C: ContinuousDynamics, L: RunningCost> AdModel for Discretized<C, L> {
    fn nx(&self) -> usize {
        self.ode.nx()
    }
    fn nu(&self) -> usize {
        self.ode.nu()
    }
    /// The composed substep map written generically: the reference that the propagated
    /// derivatives are tested against (allocates its stage buffers).
    fn stage<D: Scalar>(&self, t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        let n = self.ode.nx();
        let st = self.scheme.tableau().stages;
        let mut k = vec![D::from(0.0); st * n];
        let mut s = vec![D::from(0.0); n];
        self.integrate(
            self.start_time(t),
            (x, u),
            next,
            (&mut k, &mut s),
            None,
            true,
        )
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        self.cost.terminal(x)
    }
}
