//! The feasibility restoration phase (Wächter and Biegler 2006, section 3.3), entered when
//! the filter line search finds no acceptable step size: from the point `z_R` where it
//! started, the interior-point iteration runs on
//!
//! ```text
//!   min  ρ Σ p + ζ/2 |D (z - z_R)|²
//!   s.t. the dynamics,  h = 0,  g + s - p = 0,  s >= 0,  p >= 0,
//! ```
//!
//! every inequality row made elastic by `p` (ρ = 1000, `ζ = √μ`, `D_i = min(1, 1/|z_R,i|)`,
//! IPOPT's choices), the dynamics and equalities kept exact in the recursion as in the main
//! phase. The row's multiplier `y` lies in `(0, ρ)` (`s y = μ`, `p (ρ - y) = μ`); eliminated
//! stage by stage, a row adds `G' Σ G` with `Σ = 1 / (s/y + p/(ρ - y))` to the Hessian and
//! `G' (y + Σ (g + μ/y - μ/(ρ - y)))` to the gradient, so the step is the same Riccati
//! recursion. Its steps are the linear (multiple-shooting) ones for every method, with the
//! Gauss-Newton curvature.
//!
//! It returns to the main phase at the first point whose infeasibility `θ` (slacks as they
//! are) is at most 0.9 times the one it started from and which the main filter, augmented
//! by that point, accepts. It ends the solve as locally infeasible when its own KKT error
//! falls below `tol` (the infeasibility is stationary) with `θ` still above `100 tol`.

use super::driver::{axpy, boundary_step, Ipm};
use super::filter::{Acceptance, Filter};
use super::linearize::Proximal;
use super::point::{Point, Values};
use super::residual::{barrier_objective, theta};
use super::riccati::{Riccati, Step};
use crate::error::SolverError;
use crate::observer::Observer;
use crate::options::Curvature;
use crate::result::{BarrierRecord, IterationRecord, Status};
use crate::Differentiable;

/// IPOPT's restoration penalty `ρ`.
const RHO: f64 = 1000.0;
/// The infeasibility reduction the phase must reach before it returns.
const REDUCTION: f64 = 0.9;

/// How the restoration phase ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Restored {
    /// back to the main phase at a point the filter accepts
    Feasible,
    /// the infeasibility is stationary at a positive value
    LocallyInfeasible,
    /// no acceptable step, or the iteration limit
    Failed,
    /// an observer stopped it, or the iteration limit (this status)
    Stopped(Status),
}

/// The restoration phase's state: its objective, elastic variables and filter.
pub(super) struct Restoration {
    pub(super) proximal: Proximal,
    /// `p` of every inequality row, its trial and step
    elastic: Vec<f64>,
    trial_elastic: Vec<f64>,
    dp: Vec<f64>,
    filter: Filter,
    /// the phase's barrier parameter
    current_mu: f64,
    /// the main phase's `μ` and its point's `(θ, φ)`
    mu_main: f64,
    theta_start: f64,
    phi_start: f64,
}

impl Restoration {
    /// The row terms of the elastic rows into the recursion: `Σ = 1/(s/y + p/(ρ-y))`,
    /// `w = y + Σ (g + μ/y - μ/(ρ - y))`.
    pub(super) fn rows(&self, r: &mut Riccati, p: &Point, v: &Values) {
        let mu = self.current_mu;
        for i in 0..r.w.len() {
            let (s, y, e) = (p.slacks[i], p.ineq[i], self.elastic[i]);
            let zp = RHO - y;
            let sigma = 1.0 / (s / y + e / zp);
            r.sigma[i] = sigma;
            r.w[i] = y + sigma * (v.ineq[i] + mu / y - mu / zp);
        }
    }

    /// `dy = Σ (G dz + g + μ/y - μ/(ρ-y))`, `ds = μ/y - s - (s/y) dy`,
    /// `dp = μ/(ρ-y) - p + (p/(ρ-y)) dy`; `dy` goes into the step's `dz`.
    pub(super) fn steps(&mut self, r: &Riccati, p: &Point, v: &Values, out: &mut Step) {
        let mu = self.current_mu;
        for i in 0..r.w.len() {
            let (s, y, e) = (p.slacks[i], p.ineq[i], self.elastic[i]);
            let zp = RHO - y;
            let dy = r.sigma[i] * (out.gdz[i] + v.ineq[i] + mu / y - mu / zp);
            out.dz[i] = dy;
            out.dy[i] = dy;
            out.ds[i] = mu / y - s - s / y * dy;
            self.dp[i] = mu / zp - e + e / zp * dy;
        }
    }

    /// `θ_R = |gaps|_1 + |h|_1 + |g + s - p|_1`.
    fn theta(&self, p: &Point, v: &Values, elastic: &[f64]) -> f64 {
        let mut t: f64 = v.gaps.iter().chain(&v.eq).map(|g| g.abs()).sum();
        for i in 0..elastic.len() {
            t += (v.ineq[i] + p.slacks[i] - elastic[i]).abs();
        }
        t
    }

    /// `φ_R = ρ Σ p + ζ/2 |D (z - z_R)|² - μ Σ (ln s + ln p)`.
    fn phi(&self, p: &Point, elastic: &[f64]) -> f64 {
        let prox = &self.proximal;
        let quad = |z: &[f64], r: &[f64], w: &[f64]| -> f64 {
            z.iter()
                .zip(r)
                .zip(w)
                .map(|((z, r), w)| 0.5 * w * (z - r) * (z - r))
                .sum()
        };
        let mut f = RHO * elastic.iter().sum::<f64>()
            + quad(&p.states, &prox.states, &prox.wx)
            + quad(&p.controls, &prox.controls, &prox.wu);
        let logs: f64 = p.slacks.iter().chain(elastic).map(|s| s.ln()).sum();
        f -= self.current_mu * logs;
        f
    }
}

impl Restoration {
    /// The phase's buffers for the points of `p`'s layout, allocated before the first
    /// iteration so that entering the phase allocates nothing.
    pub(super) fn buffers(p: &Point, v: &Values) -> Self {
        Self::start(None, p, v, 1.0)
    }
    /// The phase from the point `p` with values `v` at the main phase's `μ`, in the buffers
    /// of `spare` (a phase run before) when given: a second entry allocates nothing.
    fn start(spare: Option<Restoration>, p: &Point, v: &Values, mu: f64) -> Self {
        let zeta = mu.sqrt();
        let weight = |w: &mut Vec<f64>, z: &[f64]| {
            w.clear();
            w.extend(z.iter().map(|z| zeta * (1.0f64).min(1.0 / z.abs()).powi(2)));
        };
        let c_max = v
            .gaps
            .iter()
            .chain(&v.eq)
            .fold(0.0f64, |m, g| m.max(g.abs()));
        let r_max = v
            .ineq
            .iter()
            .zip(&p.slacks)
            .fold(c_max, |m, (g, s)| m.max((g + s).abs()));
        let mut r = spare.unwrap_or_else(|| Self {
            proximal: Proximal {
                states: Vec::new(),
                controls: Vec::new(),
                wx: Vec::new(),
                wu: Vec::new(),
            },
            trial_elastic: Vec::new(),
            dp: Vec::new(),
            elastic: Vec::new(),
            filter: Filter::new(0.0),
            mu_main: 0.0,
            theta_start: 0.0,
            phi_start: 0.0,
            current_mu: 0.0,
        });
        r.proximal.states.clone_from(&p.states);
        r.proximal.controls.clone_from(&p.controls);
        weight(&mut r.proximal.wx, &p.states);
        weight(&mut r.proximal.wu, &p.controls);
        for b in [&mut r.elastic, &mut r.trial_elastic, &mut r.dp] {
            b.clear();
            b.resize(v.ineq.len(), 0.0);
        }
        r.mu_main = mu;
        r.theta_start = theta(p, v);
        r.phi_start = barrier_objective(p, v, mu);
        r.current_mu = mu.max(r_max);
        r
    }
}

impl<M: Differentiable> Ipm<'_, M> {
    /// Runs the restoration phase from the current point, counting its iterations in `k`.
    pub(super) fn restore(
        &mut self,
        k: &mut usize,
        observer: &mut dyn Observer,
    ) -> Result<Restored, SolverError> {
        let spare = self.resto_spare.take();
        let mut r = Restoration::start(spare, &self.point, &self.values, self.mu);
        for i in 0..r.elastic.len() {
            // on the row and centred: s - p = -g, s y = μ, p (ρ - y) = μ
            let (mu, g) = (r.current_mu, self.values.ineq[i]);
            let y = centred_multiplier(g, mu);
            self.point.ineq[i] = y;
            self.point.slacks[i] = mu / y;
            r.elastic[i] = mu / (RHO - y);
        }
        // the restoration problem's equality multipliers start at zero (IPOPT's choice): the
        // main phase's, from steps that got nowhere, say nothing about it
        self.point.zero_equality_multipliers();
        // one multiplier per elastic row in the phase: `y` follows it
        self.point.rows.copy_from_slice(&self.point.ineq);
        r.filter
            .restart(r.theta(&self.point, &self.values, &r.elastic));
        self.filter.augment(r.theta_start, r.phi_start);
        self.resto = Some(r);
        // Gauss-Newton curvature: the phase's multipliers start at zero and its objective is a
        // proximal term, so the exact curvatures' terms carry no information early on; on
        // unicycle-obstacles from u = 0 the exact ones' restorations ended without a step
        // (SQP, DDP) or took 2x the iterations (SN: 373 against 177 for DDP)
        let curvature = std::mem::replace(&mut self.curvature, Curvature::GaussNewton);
        let outcome = self.restoration_loop(k, observer);
        self.curvature = curvature;
        let r = self.resto.take().expect("the phase's state");
        self.mu = r.mu_main;
        self.resto_spare = Some(r);
        if matches!(outcome, Ok(Restored::Feasible)) {
            // the multipliers restart: the equalities' at zero (IPOPT's
            // `constr_mult_reset_threshold = 0`), the inequalities' on the central path of
            // the main phase's μ; the phase's own multipliers belong to its objective, and
            // kept they left unicycle-min-time (SQP) at dual infeasibility 1 and μ = 2.5e-9
            // for 350 iterations even with the filter reset (`filter.rs`)
            self.point.zero_equality_multipliers();
            for (z, s) in self.point.ineq.iter_mut().zip(&self.point.slacks) {
                *z = self.mu / s;
            }
            self.point.restart_rows(&self.layout);
            // and the carried rows' `π` the phase's forward recursions left (DDP's term)
            self.riccati.forget_carried_multipliers();
        }
        outcome
    }

    fn restoration_loop(
        &mut self,
        k: &mut usize,
        observer: &mut dyn Observer,
    ) -> Result<Restored, SolverError> {
        loop {
            if *k >= self.opts.max_iterations {
                return Ok(Restored::Stopped(Status::MaxIterations));
            }
            self.mu = self.resto.as_ref().expect("running").current_mu;
            self.linearize(*k)?;
            let err = self.error();
            let (inf_pr, compl) = self.restoration_measures();
            let r = self.resto.as_mut().expect("running");
            let kkt = (err.inf_du / err.s_d).max(inf_pr).max(compl / err.s_c);
            if kkt <= self.opts.tol && theta(&self.point, &self.values) > 100.0 * self.opts.tol {
                return Ok(Restored::LocallyInfeasible);
            }
            // the phase's own monotone barrier update
            if kkt <= 10.0 * r.current_mu && r.current_mu > self.opts.tol / 10.0 {
                let m = r.current_mu;
                r.current_mu = (self.opts.tol / 10.0).max((0.2 * m).min(m.powf(1.5)));
                r.filter.reset();
                self.mu = r.current_mu;
            }
            let mut rec = IterationRecord::new(*k, self.values.cost);
            rec.gradient_norm = err.inf_du;
            rec.barrier = Some(BarrierRecord {
                inf_pr: err.inf_pr,
                inf_du: err.inf_du,
                complementarity: err.compl,
                mu: self.mu,
                alpha_du: 0.0,
                restoration: true,
            });
            match self.compute_step(*k, &mut rec)? {
                Some(d) => rec.regularization = d,
                None => return Ok(Restored::Failed),
            }
            let accepted = self.restoration_line_search(&mut rec);
            rec.new_cost = self.values.cost;
            self.trace.push(rec);
            *k += 1;
            let flow = observer.on_iteration(&rec);
            observer.on_iterate(&self.point.states, &self.point.controls);
            if flow.is_break() {
                return Ok(Restored::Stopped(Status::StoppedByObserver));
            }
            if !accepted {
                return Ok(Restored::Failed);
            }
            if self.back_to_main() {
                return Ok(Restored::Feasible);
            }
        }
    }

    /// The phase's primal infeasibility `max(|gaps|, |h|, |g + s - p|)` and complementarity
    /// `max(s y, p (ρ - y))`.
    fn restoration_measures(&self) -> (f64, f64) {
        let r = self.resto.as_ref().expect("running");
        let v = &self.values;
        let mut pr = v
            .gaps
            .iter()
            .chain(&v.eq)
            .fold(0.0f64, |m, g| m.max(g.abs()));
        let mut c = 0.0f64;
        for i in 0..r.elastic.len() {
            let (s, y, e) = (self.point.slacks[i], self.point.ineq[i], r.elastic[i]);
            pr = pr.max((v.ineq[i] + s - e).abs());
            c = c.max(s * y).max(e * (RHO - y));
        }
        (pr, c)
    }

    /// Whether the point is back: `θ <= 0.9 θ_start` and acceptable to the main filter.
    fn back_to_main(&self) -> bool {
        let r = self.resto.as_ref().expect("running");
        let th = theta(&self.point, &self.values);
        let ph = barrier_objective(&self.point, &self.values, r.mu_main);
        th <= REDUCTION * r.theta_start
            && self
                .filter
                .accepts((r.theta_start, r.phi_start, 0.0), (th, ph, 1.0))
                .is_some()
    }

    /// The phase's filter line search on `(θ_R, φ_R)`, linear steps, the boundary rule on
    /// `s`, `p` (primal) and `y`, `ρ - y` (dual).
    fn restoration_line_search(&mut self, rec: &mut IterationRecord) -> bool {
        let mut r = self.resto.take().expect("running");
        let mu = r.current_mu;
        let tau = (1.0 - mu).max(0.99);
        let d = &self.step;
        let alpha_max = boundary_step(&self.point.slacks, &d.ds, tau)
            .min(boundary_step(&r.elastic, &r.dp, tau));
        // the boundary rule on ρ - y, whose step is -dy (in place, allocation-free)
        let upper = self
            .point
            .ineq
            .iter()
            .zip(&d.dz)
            .fold(1.0f64, |a, (y, dy)| {
                let (v, dv) = (RHO - y, -dy);
                if dv < 0.0 {
                    a.min(-tau * v / dv)
                } else {
                    a
                }
            });
        let alpha_y = boundary_step(&self.point.ineq, &d.dz, tau).min(upper);
        let theta_k = r.theta(&self.point, &self.values, &r.elastic);
        let phi_k = r.phi(&self.point, &r.elastic);

        let dphi = restoration_slope(&r, &self.point, d);
        let alpha_min = r.filter.alpha_min(theta_k, dphi);
        let mut alpha = alpha_max;
        let mut accepted = false;
        while alpha >= alpha_min {
            rec.line_search_trials += 1;
            let (p, d, t) = (&self.point, &self.step, &mut self.trial);
            axpy(&mut t.states, &p.states, alpha, &d.dx);
            axpy(&mut t.controls, &p.controls, alpha, &d.du);
            axpy(&mut t.slacks, &p.slacks, alpha, &d.ds);
            axpy(&mut t.dynamics, &p.dynamics, alpha, &d.dlam);
            axpy(&mut t.eq, &p.eq, alpha, &d.deq);
            axpy(&mut t.ineq, &p.ineq, alpha_y, &d.dz);
            t.rows.copy_from_slice(&t.ineq);
            axpy(&mut r.trial_elastic, &r.elastic, alpha, &r.dp);
            let ok = self
                .trial_values
                .evaluate(self.problem, &self.layout, &self.trial, &mut self.ws)
                .is_ok();
            if ok {
                let th = r.theta(&self.trial, &self.trial_values, &r.trial_elastic);
                let ph = r.phi(&self.trial, &r.trial_elastic);
                if let Some(a) = r.filter.accepts((theta_k, phi_k, dphi), (th, ph, alpha)) {
                    if a == Acceptance::HType {
                        r.filter.augment(theta_k, phi_k);
                    }
                    std::mem::swap(&mut self.point, &mut self.trial);
                    std::mem::swap(&mut self.values, &mut self.trial_values);
                    std::mem::swap(&mut r.elastic, &mut r.trial_elastic);
                    rec.alpha = alpha;
                    if let Some(b) = rec.barrier.as_mut() {
                        b.alpha_du = alpha_y;
                    }
                    accepted = true;
                    break;
                }
            }
            alpha *= 0.5;
        }
        self.resto = Some(r);
        accepted
    }
}

/// The `y` in `(0, ρ)` with `μ/y - μ/(ρ - y) = -g` (the left side falls from `+∞` to `-∞`),
/// by bisection.
fn centred_multiplier(g: f64, mu: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, RHO);
    for _ in 0..200 {
        let y = 0.5 * (lo + hi);
        if mu / y - mu / (RHO - y) + g > 0.0 {
            lo = y;
        } else {
            hi = y;
        }
    }
    0.5 * (lo + hi)
}

/// `∇φ_R' d = ζD²(z - z_R)'dz + ρ Σ dp - μ Σ (ds/s + dp/p)`.
fn restoration_slope(r: &Restoration, p: &Point, d: &Step) -> f64 {
    let prox = &r.proximal;
    let lin = |z: &[f64], zr: &[f64], w: &[f64], dz: &[f64]| -> f64 {
        (0..z.len()).map(|i| w[i] * (z[i] - zr[i]) * dz[i]).sum()
    };
    let mut s = lin(&p.states, &prox.states, &prox.wx, &d.dx)
        + lin(&p.controls, &prox.controls, &prox.wu, &d.du);
    for i in 0..r.elastic.len() {
        s += RHO * r.dp[i] - r.current_mu * (d.ds[i] / p.slacks[i] + r.dp[i] / r.elastic[i]);
    }
    s
}
