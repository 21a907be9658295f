//! Phase 2: the QP step. The backward Riccati sweep (a loop over the stages of `stage/`: the
//! square-root, fixed-size and classical stages, with the Levenberg-Marquardt retries), the QP
//! multipliers `λ_t = v_t + S_t δx_t`, and the sparse KKT alternative of `kkt.rs`.

use super::stage::value::{apply_s, ensure_factor, ensure_matrix, SForm};
use super::stage::{classical, fixed_size as fixed, square_root, StageOutcome};
use super::{finite, forward::linear_step, Solver};
use crate::error::SolverError;
use crate::options::{Curvature, Regularization, StepSolver};
use crate::result::Status;
use crate::Differentiable;

/// The `v_{t+1}` a stage uses: `v_hi` itself, or with gaps `v_{t+1} + S_{t+1} d_t`
/// (`v_gap`).
fn next_value<'a>(v_hi: &'a [f64], v_gap: &'a [f64], gapped: bool) -> &'a [f64] {
    if gapped {
        v_gap
    } else {
        v_hi
    }
}

/// Whether a stage kernel did the stage.
enum Handled {
    Yes,
    /// the next kernel in line does it
    No,
    /// the sweep ends
    Stop(SweepOutcome),
}

/// Why a backward sweep did not produce a step.
pub(super) enum SweepOutcome {
    Done,
    /// Levenberg-Marquardt: `Q̃_uu` not positive definite at this stage
    NotPositiveDefinite,
    /// `Q_uu` has a non-finite entry: the iterates diverged
    NonFinite,
}

impl<'p, M: Differentiable> Solver<'p, M> {
    /// Computes the QP step: the backward Riccati sweep (with the Levenberg-Marquardt retries
    /// it needs) or, for [`StepSolver::Kkt`], the sparse KKT solve. `Ok(None)` when a step was
    /// computed, `Ok(Some(status))` when it could not be (μ limit, divergence).
    pub fn backward_pass(&mut self) -> Result<Option<Status>, SolverError> {
        self.sweeps = 0;
        if self.opts.step == StepSolver::Kkt {
            self.sweeps = 1;
            return self.kkt_step().map(|_| None);
        }
        loop {
            self.sweeps += 1;
            match self.sweep()? {
                SweepOutcome::Done => return Ok(None),
                SweepOutcome::NonFinite => return Ok(Some(Status::Diverged)),
                SweepOutcome::NotPositiveDefinite => {
                    if !self.increase_mu() {
                        return Ok(Some(Status::RegularizationLimit));
                    }
                }
            }
        }
    }

    pub(super) fn increase_mu(&mut self) -> bool {
        if let Regularization::LevenbergMarquardt {
            min, max, factor, ..
        } = self.opts.regularization
        {
            self.lm.delta = (self.lm.delta * factor).max(factor);
            self.lm.mu = (self.lm.mu * self.lm.delta).max(min);
            self.lm.mu <= max
        } else {
            false
        }
    }

    pub(super) fn decrease_mu(&mut self) {
        if let Regularization::LevenbergMarquardt { min, factor, .. } = self.opts.regularization {
            self.lm.delta = (self.lm.delta / factor).min(1.0 / factor);
            self.lm.mu *= self.lm.delta;
            if self.lm.mu < min {
                self.lm.mu = 0.0;
            }
        }
    }

    /// One backward sweep from `v_T = C_T,x`, `S_T = C_T,xx`: each stage by the square-root
    /// stage where it applies, else the fixed-size kernel, else the classical stage (see
    /// `stage/`); then the QP multipliers where they are needed every iteration.
    fn sweep(&mut self) -> Result<SweepOutcome, SolverError> {
        let (nx, t_end) = (self.nx, self.horizon);
        let record_eigs =
            self.opts.quu_eigenvalues || self.opts.quu_profile_iteration == Some(self.iteration);
        self.v[t_end * nx..].copy_from_slice(self.lin.term.x());
        self.s.get_mut(t_end).copy_from(self.lin.term.xx());
        self.s_form[t_end] = SForm::Matrix;
        self.square_root_stages = 0;
        self.gap_const = 0.0;
        let gapped = !self.cur.gaps.is_zero();
        self.qp_stats = super::stage::StageStats::new();
        self.qp_stats.min_eig = if record_eigs { f64::INFINITY } else { f64::NAN };
        self.qp_stats.reg_used = match self.opts.regularization {
            Regularization::LevenbergMarquardt { .. } => self.lm.mu,
            _ => 0.0,
        };
        for t in (0..t_end).rev() {
            if gapped {
                self.gap_value(t);
            }
            self.stage_box(t);
            if self.curvature_now() == Curvature::ValueGradient {
                self.ddp_hessian(t)?;
            }
            if self.square_root_stage(t, record_eigs) {
                continue;
            }
            match self.fixed_stage(t, record_eigs) {
                Handled::Yes => continue,
                Handled::Stop(outcome) => return Ok(outcome),
                Handled::No => {}
            }
            if let Some(outcome) = self.classical_stage(t, record_eigs)? {
                return Ok(outcome);
            }
        }
        if self.opts.quu_profile_iteration == Some(self.iteration) && self.quu_profile.is_none() {
            // allocation outside the steady state: only at the requested iteration
            self.quu_profile = Some(self.quu_eigs.clone());
        }
        // the QP multipliers are needed every iteration only by Newton-SQP; otherwise on demand
        self.qp_fresh = false;
        if self.opts.curvature == Curvature::Multipliers || gapped {
            let d1 = self.compute_qp_multipliers();
            if gapped {
                self.merit_model(d1);
            }
        }
        Ok(SweepOutcome::Done)
    }

    /// Multiple shooting: the value function of stage t+1 expanded at `f(x̄_t, ū_t) =
    /// x̄_{t+1} + d_t`, `v_{t+1} + S_{t+1} d_t` (into `v_gap`), and its change there
    /// `v' d + d' S d / 2 = d' (v + (v + S d)) / 2` (into `gap_const`).
    fn gap_value(&mut self, t: usize) {
        let nx = self.nx;
        let g = self.cur.gaps.stage(t);
        let vn = &self.v[(t + 1) * nx..(t + 2) * nx];
        self.v_gap.copy_from_slice(vn);
        apply_s(
            &self.s,
            &self.lfac,
            self.s_form[t + 1],
            t + 1,
            g,
            &mut self.tmp_n,
            &mut self.v_gap,
        );
        self.gap_const += 0.5
            * g.iter()
                .zip(vn.iter().zip(&self.v_gap))
                .map(|(d, (a, b))| d * (a + b))
                .sum::<f64>();
    }

    /// Control limits: the box of the step `k` at stage `t` (`u_lo - ū`, `u_hi - ū`) and the
    /// box QP's warm start, this stage's `k` of the previous sweep.
    fn stage_box(&mut self, t: usize) {
        let nu = self.nu;
        let sw = &mut self.sweep;
        if let (Some(b), Some(qp)) = (self.bounds.as_ref(), sw.boxqp.as_mut()) {
            let u = &self.cur.us[t * nu..(t + 1) * nu];
            for i in 0..nu {
                sw.k_lo[i] = b.lo(t)[i] - u[i];
                sw.k_hi[i] = b.hi(t)[i] - u[i];
            }
            qp.start.copy_from_slice(&self.k[t * nu..(t + 1) * nu]);
        }
    }

    /// DDP: `w·f_zz` with `w = v_{t+1}` of this sweep, evaluated now.
    fn ddp_hessian(&mut self, t: usize) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let v_next = if self.cur.gaps.is_zero() {
            &self.v[(t + 1) * nx..(t + 2) * nx]
        } else {
            &self.v_gap[..]
        };
        let h = &mut self.lin.hess[t];
        h.clear();
        // the workspace that evaluated the stage's derivatives (a model may keep what the
        // contraction at the same point reuses: a discretized model's substep memo)
        let ws = self.stages.evaluating(t, &mut self.ws);
        self.problem.model().dynamics_hessian(
            t,
            &self.cur.xs[t * nx..(t + 1) * nx],
            &self.cur.us[t * nu..(t + 1) * nu],
            v_next,
            h,
            ws,
        );
        finite(h.first_non_finite(), t, self.iteration)
    }

    /// The square-root stage, where it applies (no fixed-size kernel: small systems, where
    /// those win; no eigenvalue diagnostics; no Levenberg-Marquardt shift, whose `Q̃_ux` is
    /// not a product through `S_{t+1}`; `S_{t+1}` factors) and its step stays inside the
    /// control limits. `true` when it did the stage.
    fn square_root_stage(&mut self, t: usize, record_eigs: bool) -> bool {
        let (nx, nu) = (self.nx, self.nu);
        let on = self.opts.square_root && self.fixed.is_none() && !record_eigs && self.lm.mu == 0.0;
        if !on
            || !ensure_factor(
                &self.s,
                &mut self.lfac,
                &mut self.s_form[t + 1],
                t + 1,
                &mut self.sqrt,
            )
        {
            return false;
        }
        let curved = self.curvature_now() != Curvature::GaussNewton;
        let nn = nx * nx;
        let (v_lo, v_hi) = self.v.split_at_mut((t + 1) * nx);
        let v_next = next_value(&v_hi[..nx], &self.v_gap, !self.cur.gaps.is_zero());
        let (l_lo, l_hi) = self.lfac.split_at_mut((t + 1) * nn);
        let inp = square_root::StageIn {
            d: &self.lin.derivs[t],
            h: curved.then(|| &self.lin.hess[t]),
            s_next: &l_hi[..nn],
            v_next,
            mu: 0.0,
            regularization: self.opts.regularization,
            record_eigs: false,
            at: (t, self.iteration),
        };
        let mut out = square_root::StageOut {
            k: &mut self.k[t * nu..(t + 1) * nu],
            gain: self.gains.factor_slot(t),
            v: &mut v_lo[t * nx..(t + 1) * nx],
            s: square_root::Value {
                l: &mut l_lo[t * nn..],
                s: self.s.get_mut(t),
            },
            quu_eigs: &mut [],
        };
        match square_root::stage(&mut self.sqrt, &inp, &mut out) {
            // a step outside the control limits: the classical stage solves the box QP
            StageOutcome::Done {
                d1, d2, factored, ..
            } if self.sweep.step_inside(out.k) => {
                self.qp_stats.d1 += d1;
                self.qp_stats.d2 += d2;
                self.square_root_stages += 1;
                self.gains.set_factor(t);
                self.s_form[t] = if factored {
                    SForm::Factor
                } else {
                    SForm::Matrix
                };
                true
            }
            _ => false,
        }
    }

    /// The fixed-size kernel, where one covers the size (and no eigenvalue diagnostics are
    /// asked for), with the stage's box under control limits; `S_{t+1}` is made a matrix for
    /// it and the classical stage.
    fn fixed_stage(&mut self, t: usize, record_eigs: bool) -> Handled {
        let (nx, nu) = (self.nx, self.nu);
        // the classical and fixed-size stages read S_{t+1} as a matrix
        ensure_matrix(
            &mut self.s,
            &self.lfac,
            &mut self.s_form[t + 1],
            t + 1,
            &mut self.sqrt,
        );
        self.s_form[t] = SForm::Matrix;
        let Some(kernel) = self.fixed.filter(|_| !record_eigs) else {
            return Handled::No;
        };
        let curved = self.curvature_now() != Curvature::GaussNewton;
        let (v_lo, v_hi) = self.v.split_at_mut((t + 1) * nx);
        let v_next = next_value(&v_hi[..nx], &self.v_gap, !self.cur.gaps.is_zero());
        let (mut st, s_next) = self.s.split_next_cols(t);
        let inp = fixed::StageIn {
            d: &self.lin.derivs[t],
            h: curved.then(|| &self.lin.hess[t]),
            s_next,
            v_next,
            mu: self.lm.mu,
            regularization: self.opts.regularization,
            record_eigs: false,
            at: (t, self.iteration),
        };
        let mut out = fixed::StageOut {
            k: &mut self.k[t * nu..(t + 1) * nu],
            gain: self.gains.cols_mut(t),
            v: &mut v_lo[t * nx..],
            s: st.rb(),
            quu_eigs: &mut [],
        };
        match kernel(&inp, &mut out, self.sweep.step_box()) {
            StageOutcome::Done {
                d1,
                d2,
                quu_not_pd,
                clamped,
                ..
            } => {
                self.qp_stats.d1 += d1;
                self.qp_stats.d2 += d2;
                self.qp_stats.not_pd += usize::from(quu_not_pd);
                self.qp_stats.clamped += clamped;
                Handled::Yes
            }
            StageOutcome::NonFinite => Handled::Stop(SweepOutcome::NonFinite),
            // the classical stage handles it (fallbacks, diagnostics; the box QP's matrix not
            // positive definite on the free set)
            StageOutcome::NotPositiveDefinite => Handled::No,
        }
    }

    /// The classical stage (`stage/classical.rs`); `Some(outcome)` when it stops the sweep.
    fn classical_stage(
        &mut self,
        t: usize,
        record_eigs: bool,
    ) -> Result<Option<SweepOutcome>, SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let curved = self.curvature_now() != Curvature::GaussNewton;
        let (v_lo, v_hi) = self.v.split_at_mut((t + 1) * nx);
        let v_next = next_value(&v_hi[..nx], &self.v_gap, !self.cur.gaps.is_zero());
        let (st, s_next) = self.s.split_next_cols(t);
        let inp = classical::StageIn {
            d: &self.lin.derivs[t],
            h: curved.then(|| &self.lin.hess[t]),
            s_next: s_next.mat(),
            v_next,
            mu: self.lm.mu,
            regularization: self.opts.regularization,
            record_eigs,
            at: (t, self.iteration),
        };
        let mut out = classical::StageOut {
            k: &mut self.k[t * nu..(t + 1) * nu],
            gain: self.gains.matrix_mut(t),
            v: &mut v_lo[t * nx..],
            s: st.mat(),
            quu_eigs: &mut self.quu_eigs[t * nu..(t + 1) * nu],
        };
        Ok(
            match classical::stage(&mut self.sweep, &inp, &mut out, &mut self.qp_stats)? {
                StageOutcome::Done { d1, d2, .. } => {
                    self.qp_stats.d1 += d1;
                    self.qp_stats.d2 += d2;
                    None
                }
                StageOutcome::NotPositiveDefinite => Some(SweepOutcome::NotPositiveDefinite),
                StageOutcome::NonFinite => Some(SweepOutcome::NonFinite),
            },
        )
    }

    /// `λ_t = v_t + S_t δx_t` along the linear propagation of the full step (with gaps,
    /// `δx_0 = x_0 - x̄_0` and `+ d_t` in each step); returns, with gaps, the directional
    /// derivative of `J` along the step, `sum_t (c_x' δx_t + c_u' δu_t) + C_T,x' δx_T` (0
    /// without).
    pub(super) fn compute_qp_multipliers(&mut self) -> f64 {
        self.qp_fresh = true;
        let (nx, nu) = (self.nx, self.nu);
        let gapped = !self.cur.gaps.is_zero();
        if gapped {
            self.dx.copy_from_slice(self.cur.gaps.initial());
        } else {
            self.dx.fill(0.0);
        }
        let dot = crate::linalg::factor::dot;
        let mut slope = 0.0;
        for t in 0..=self.horizon {
            let lam = &mut self.qp_multipliers[t * nx..(t + 1) * nx];
            lam.copy_from_slice(&self.v[t * nx..(t + 1) * nx]);
            apply_s(
                &self.s,
                &self.lfac,
                self.s_form[t],
                t,
                &self.dx,
                &mut self.tmp_n,
                lam,
            );
            if t == self.horizon {
                if gapped {
                    slope += dot(self.lin.term.x(), &self.dx);
                }
                break;
            }
            // δu = k + K δx ; δx' = f_x δx + f_u δu
            self.du.copy_from_slice(&self.k[t * nu..(t + 1) * nu]);
            self.gains.apply(t, &self.dx, &mut self.du);
            self.qp_du[t * nu..(t + 1) * nu].copy_from_slice(&self.du);
            let d = &self.lin.derivs[t];
            if gapped {
                slope += dot(d.cx(), &self.dx) + dot(d.cu(), &self.du);
            }
            linear_step(d, &mut self.dx, &self.du, &mut self.dxn);
            if gapped {
                for (x, g) in self.dx.iter_mut().zip(self.cur.gaps.stage(t)) {
                    *x += g;
                }
            }
        }
        slope
    }

    /// `S_t` as a matrix in `s` (formed from its factor if needed).
    pub(super) fn value_hessian_formed(&mut self, t: usize) {
        ensure_matrix(
            &mut self.s,
            &self.lfac,
            &mut self.s_form[t],
            t,
            &mut self.sqrt,
        );
    }

    fn kkt_step(&mut self) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let use_hess = self.curvature_now() != Curvature::GaussNewton;
        let kkt = self.kkt.as_mut().expect("allocated for StepSolver::Kkt");
        let hess = if use_hess {
            Some(&self.lin.hess[..])
        } else {
            None
        };
        let (d1, d2) = kkt
            .solve(&self.lin.derivs, hess, &self.lin.term)
            .map_err(|_| SolverError::SingularKkt {
                iteration: self.iteration,
            })?;
        self.qp_stats.d1 = d1;
        self.qp_stats.d2 = d2;
        for t in 0..self.horizon {
            self.k[t * nu..(t + 1) * nu].copy_from_slice(kkt.du(t));
            self.gains.matrix_mut(t).fill(0.0);
        }
        self.qp_du.copy_from_slice(&self.k);
        self.qp_fresh = true;
        for t in 0..=self.horizon {
            self.qp_multipliers[t * nx..(t + 1) * nx].copy_from_slice(kkt.lambda(t));
        }
        self.qp_stats.min_eig = f64::NAN;
        self.qp_stats.not_pd = 0;
        self.qp_stats.reg_used = 0.0;
        Ok(())
    }
}
