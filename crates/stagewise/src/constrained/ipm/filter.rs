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
//!
//! IPOPT's filter reset heuristic (`max_filter_resets = 5`, `filter_reset_trigger = 5`): when
//! in 5 successive line searches a trial point that passed the decrease test was rejected by
//! the filter's entries, the entries are cleared (at most 5 times a solve). Without it a
//! point the restoration phase returns at a larger `φ` than the entries of the steps before
//! it is held to their `θ` (`unicycle-min-time`, SQP: 350 iterations at step sizes of 1e-4,
//! until the iteration limit; the reset and the multipliers' restart after the restoration
//! phase, both, took it out).

/// `γ_θ`, `γ_φ` of the sufficient decrease.
const GAMMA_THETA: f64 = 1e-5;
const GAMMA_PHI: f64 = 1e-5;
/// Armijo constant `η_φ`.
const ETA_PHI: f64 = 1e-4;
/// switching condition exponents `s_φ`, `s_θ` and `δ`.
const S_PHI: f64 = 2.3;
const S_THETA: f64 = 1.1;
const DELTA: f64 = 1.0;
/// IPOPT's `filter_reset_trigger` and `max_filter_resets`.
const RESET_TRIGGER: usize = 5;
const MAX_RESETS: usize = 5;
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
    resets: Resets,
}

/// The state of the reset heuristic: successive line searches blocked by the entries, resets
/// done, and whether the current search was blocked.
#[derive(Debug, Clone, Copy, Default)]
struct Resets {
    successive: usize,
    done: usize,
    blocked: bool,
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
            resets: Resets::default(),
        }
    }
    /// An empty filter for the initial infeasibility `theta0`, in this one's buffer.
    pub fn restart(&mut self, theta0: f64) {
        self.entries.clear();
        self.theta_min = 1e-4 * theta0.max(1.0);
        self.theta_max = 1e4 * theta0.max(1.0);
        self.resets = Resets::default();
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
    pub fn accepts(&self, k: (f64, f64, f64), trial: (f64, f64, f64)) -> Option<Acceptance> {
        self.verdict(k, trial).0
    }
    /// As [`accepts`](Self::accepts), for a trial of the line search: a rejected trial that
    /// passes the decrease test is noted as blocked by the entries (the reset heuristic).
    pub fn judge(&mut self, k: (f64, f64, f64), trial: (f64, f64, f64)) -> Option<Acceptance> {
        let (accepted, blocked) = self.verdict(k, trial);
        self.resets.blocked |= blocked;
        accepted
    }
    /// The acceptance, and whether the entries alone rejected it.
    fn verdict(
        &self,
        k: (f64, f64, f64),
        (theta, phi, alpha): (f64, f64, f64),
    ) -> (Option<Acceptance>, bool) {
        if !(theta.is_finite() && phi.is_finite()) || theta > self.theta_max {
            return (None, false);
        }
        let decrease = self.decrease(k, (theta, phi, alpha));
        match self.dominated(theta, phi) {
            true => (None, decrease.is_some()),
            false => (decrease, false),
        }
    }
    /// The decrease test alone (the f-type Armijo condition or the h-type decrease).
    fn decrease(
        &self,
        (theta_k, phi_k, dphi): (f64, f64, f64),
        (theta, phi, alpha): (f64, f64, f64),
    ) -> Option<Acceptance> {
        let switching = dphi < 0.0 && alpha * (-dphi).powf(S_PHI) > DELTA * theta_k.powf(S_THETA);
        if theta_k <= self.theta_min && switching {
            return le(phi, phi_k + ETA_PHI * alpha * dphi, phi_k).then_some(Acceptance::FType);
        }
        let ok = le(theta, (1.0 - GAMMA_THETA) * theta_k, theta_k)
            || le(phi, phi_k - GAMMA_PHI * theta_k, phi_k);
        ok.then_some(Acceptance::HType)
    }
    /// Starts a line search: clears the entries if the last `RESET_TRIGGER` (5) searches were
    /// blocked by them (the reset heuristic; `true` when it cleared them).
    pub fn begin_search(&mut self) -> bool {
        let r = &mut self.resets;
        let mut cleared = false;
        if r.done < MAX_RESETS {
            if r.blocked {
                r.successive += 1;
                if r.successive >= RESET_TRIGGER {
                    self.entries.clear();
                    r.successive = 0;
                    r.done += 1;
                    cleared = true;
                }
            } else {
                r.successive = 0;
            }
        }
        r.blocked = false;
        cleared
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

    /// The reset heuristic: the entries clear after 5 successive searches in which a trial
    /// that passes the decrease test was dominated by them (IPOPT's `filter_reset_trigger`), a
    /// search without one starts the count again, and at most 5 resets happen.
    #[test]
    fn five_successive_searches_blocked_by_the_entries_clear_them() {
        let mut f = Filter::new(1.0);
        let k = (1.0, 5.0, -1.0);
        // θ falls enough (h-type), but the entry (0.1, 1) dominates it
        let blocked = (0.5, 6.0, 1.0);
        // neither θ nor φ falls enough: rejected by the decrease test, not by the entries
        let no_decrease = (1.0, 5.0, 1.0);
        f.augment(
            0.1 / (1.0 - GAMMA_THETA),
            1.0 + GAMMA_PHI * 0.1 / (1.0 - GAMMA_THETA),
        );
        assert_eq!(f.accepts(k, blocked), None);
        let search = |f: &mut Filter, trial| {
            let cleared = f.begin_search();
            f.judge(k, trial);
            cleared
        };
        for _ in 0..4 {
            assert!(!search(&mut f, no_decrease));
        }
        assert_eq!(f.entries.len(), 1);
        // four blocked searches, one that is not, then five blocked ones: the count restarts
        let pattern = [blocked, blocked, blocked, blocked, no_decrease];
        for trial in pattern {
            assert!(!search(&mut f, trial));
        }
        for _ in 0..5 {
            assert!(!search(&mut f, blocked));
        }
        // the sixth search sees five blocked ones before it
        assert!(f.begin_search());
        assert!(f.entries.is_empty());
        assert_eq!(f.accepts(k, blocked), Some(Acceptance::HType));
        // at most five resets
        let mut resets = 1;
        for _ in 0..100 {
            f.augment(
                0.1 / (1.0 - GAMMA_THETA),
                1.0 + GAMMA_PHI * 0.1 / (1.0 - GAMMA_THETA),
            );
            f.judge(k, blocked);
            resets += usize::from(f.begin_search());
        }
        assert_eq!(resets, MAX_RESETS);
    }
}
