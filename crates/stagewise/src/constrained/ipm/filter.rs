//! The filter of the line search (Wächter and Biegler 2006, section 2.3), with IPOPT's
//! constants: a trial point of infeasibility `θ` and barrier objective `φ` is acceptable to
//! the point `(θ_k, φ_k)` if it is not in the filter and
//!
//! ```text
//!   f-type (θ_k <= θ_min and the switching condition α(-dφ)^2.3 > θ_k^1.1 holds):
//!        φ <= φ_k + 1e-4 α dφ                         (Armijo; the filter is not augmented)
//!   otherwise:  θ <= (1 - 1e-5) θ_k  or  φ <= φ_k - 1e-5 θ_k   (the filter is augmented)
//! ```
//!
//! and `θ <= θ_max`; `θ_min = 1e-4 max(1, θ_0)`, `θ_max = 1e4 max(1, θ_0)`.

/// `γ_θ`, `γ_φ` of the sufficient decrease.
const GAMMA_THETA: f64 = 1e-5;
const GAMMA_PHI: f64 = 1e-5;
/// Armijo constant `η_φ`.
const ETA_PHI: f64 = 1e-4;
/// switching condition exponents `s_φ`, `s_θ` and `δ`.
const S_PHI: f64 = 2.3;
const S_THETA: f64 = 1.1;
const DELTA: f64 = 1.0;
/// `γ_α` of the smallest step size.
const GAMMA_ALPHA: f64 = 0.05;

/// `a <= b` up to rounding in `base`'s magnitude (IPOPT's `Compare_le`: a slack of
/// `10 ε |base|`): near the solution `φ` changes by less than its own rounding, and an exact
/// comparison would reject the converging steps.
fn le(a: f64, b: f64, base: f64) -> bool {
    a - b <= 10.0 * f64::EPSILON * base.abs()
}

/// The filter: the `(θ, φ)` pairs a trial point must not be dominated by.
#[derive(Debug, Clone, Default)]
pub struct Filter {
    entries: Vec<(f64, f64)>,
    theta_min: f64,
    theta_max: f64,
}

/// How a trial point was accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Acceptance {
    /// by the Armijo condition on `φ` under the switching condition
    FType,
    /// by sufficient decrease of `θ` or `φ` (the filter grows)
    HType,
}

impl Filter {
    /// An empty filter for the initial infeasibility `theta0`.
    pub fn new(theta0: f64) -> Self {
        Self {
            entries: Vec::with_capacity(64),
            theta_min: 1e-4 * theta0.max(1.0),
            theta_max: 1e4 * theta0.max(1.0),
        }
    }
    /// An empty filter for the initial infeasibility `theta0`, in this one's buffer.
    pub fn restart(&mut self, theta0: f64) {
        self.entries.clear();
        self.theta_min = 1e-4 * theta0.max(1.0);
        self.theta_max = 1e4 * theta0.max(1.0);
    }
    /// Empties the filter (after a change of `μ`).
    pub fn reset(&mut self) {
        self.entries.clear();
    }
    fn dominated(&self, theta: f64, phi: f64) -> bool {
        self.entries.iter().any(|&(t, p)| theta >= t && phi >= p)
    }
    /// Whether `(theta, phi)` at step size `alpha` is acceptable to the point
    /// `(theta_k, phi_k)` with the directional derivative `dphi`.
    pub fn accepts(
        &self,
        (theta_k, phi_k, dphi): (f64, f64, f64),
        (theta, phi, alpha): (f64, f64, f64),
    ) -> Option<Acceptance> {
        if !(theta.is_finite() && phi.is_finite()) || theta > self.theta_max {
            return None;
        }
        if self.dominated(theta, phi) {
            return None;
        }
        let switching = dphi < 0.0 && alpha * (-dphi).powf(S_PHI) > DELTA * theta_k.powf(S_THETA);
        if theta_k <= self.theta_min && switching {
            return le(phi, phi_k + ETA_PHI * alpha * dphi, phi_k).then_some(Acceptance::FType);
        }
        let ok = le(theta, (1.0 - GAMMA_THETA) * theta_k, theta_k)
            || le(phi, phi_k - GAMMA_PHI * theta_k, phi_k);
        ok.then_some(Acceptance::HType)
    }
    /// Adds the margin of the point `(theta_k, phi_k)` after an h-type step.
    pub fn augment(&mut self, theta_k: f64, phi_k: f64) {
        let (t, p) = ((1.0 - GAMMA_THETA) * theta_k, phi_k - GAMMA_PHI * theta_k);
        self.entries.retain(|&(a, b)| !(a >= t && b >= p));
        self.entries.push((t, p));
    }
    /// The smallest step size before the restoration phase (IPOPT's `α_min`).
    pub fn alpha_min(&self, theta_k: f64, dphi: f64) -> f64 {
        let m = if dphi < 0.0 {
            let base = GAMMA_THETA.min(GAMMA_PHI * theta_k / -dphi);
            if theta_k <= self.theta_min {
                base.min(DELTA * theta_k.powf(S_THETA) / (-dphi).powf(S_PHI))
            } else {
                base
            }
        } else {
            GAMMA_THETA
        };
        (GAMMA_ALPHA * m).max(1e-14)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The acceptance rules on hand-made points (the paper's conditions, computed by hand).
    #[test]
    fn the_filter_accepts_decrease_and_rejects_dominated_points() {
        let mut f = Filter::new(1.0);
        // h-type: θ falls
        assert_eq!(
            f.accepts((1.0, 5.0, -1.0), (0.5, 6.0, 1.0)),
            Some(Acceptance::HType)
        );
        // neither θ nor φ falls enough
        assert_eq!(f.accepts((1.0, 5.0, -1.0), (1.0, 5.0, 1.0)), None);
        f.augment(1.0, 5.0);
        // dominated by the entry (1 - 1e-5, 5 - 1e-5)
        assert_eq!(f.accepts((0.5, 4.0, -1.0), (0.99999, 4.99999, 1.0)), None);
        // f-type near feasibility: θ_k = 1e-6 <= θ_min = 1e-4, switching holds
        let f = Filter::new(1.0);
        assert_eq!(
            f.accepts((1e-6, 5.0, -1.0), (1e-6, 4.0, 1.0)),
            Some(Acceptance::FType)
        );
        assert_eq!(f.accepts((1e-6, 5.0, -1.0), (1e-7, 5.0, 1.0)), None);
    }
}
