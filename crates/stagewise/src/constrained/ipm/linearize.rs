//! The linearization of the barrier problem at a point: per stage the dynamics Jacobians,
//! the cost gradient, the Lagrangian's Hessian of the method's curvature and the constraint
//! Jacobians.
//!
//! The Hessian of stage `t` is
//!
//! ```text
//!     H_t = ∇²c_t  +  w_t·∇²f_t  +  ν_t·∇²h_t + z_t·∇²g_t
//! ```
//!
//! with the dynamics weight `w_t` of the method ([`Curvature`]): none for Gauss-Newton (iLQR,
//! which leaves the constraints' second derivatives out too), the point's dynamics
//! multipliers `λ_{t+1}` for [`Curvature::Multipliers`] (SQP), the costate of the
//! Lagrangian at the point for [`Curvature::Costate`] (SN, Mixed), and the value gradient
//! `s_{t+1}` of the sweep itself for [`Curvature::ValueGradient`] (DDP, Hybrid), with the
//! carried rows' term `C̃_{t+1}'π_{t+1}` of the last step where rows are carried, which the
//! backward pass adds as it goes (`riccati.rs`).

use super::point::{Layout, Point};
use crate::error::SolverError;
use crate::linalg::{add_cols, copy_cols};
use crate::model::{
    ConstraintJacobians, DynamicsHessian, Problem, StageDerivatives, TerminalDerivatives,
};
use crate::options::Curvature;
use crate::Differentiable;
use faer::Mat;

/// The linearization of one stage (the terminal stage with no controls).
#[derive(Debug, Clone)]
pub(crate) struct StageLin {
    /// `f_x`, `f_u`
    pub a: Mat<f64>,
    pub b: Mat<f64>,
    /// the Lagrangian's Hessian blocks (without the sweep's own dynamics term)
    pub hxx: Mat<f64>,
    pub hux: Mat<f64>,
    pub huu: Mat<f64>,
    /// `c_x`, `c_u` of the cost
    pub cx: Vec<f64>,
    pub cu: Vec<f64>,
    /// `h_x`, `h_u`
    pub ex: Mat<f64>,
    pub eu: Mat<f64>,
    /// `g_x`, `g_u` of the inequality rows (general, then the limit rows)
    pub gx: Mat<f64>,
    pub gu: Mat<f64>,
}

impl StageLin {
    fn zeros(nx: usize, nu: usize, ne: usize, ni: usize) -> Self {
        Self {
            a: Mat::zeros(nx, nx),
            b: Mat::zeros(nx, nu),
            hxx: Mat::zeros(nx, nx),
            hux: Mat::zeros(nu, nx),
            huu: Mat::zeros(nu, nu),
            cx: vec![0.0; nx],
            cu: vec![0.0; nu],
            ex: Mat::zeros(ne, nx),
            eu: Mat::zeros(ne, nu),
            gx: Mat::zeros(ni, nx),
            gu: Mat::zeros(ni, nu),
        }
    }
}

/// The restoration phase's objective `ζ/2 |D (z - z_R)|²` in place of the model's cost
/// (`w = ζ D²` per entry of the states and controls): its gradient and Hessian replace the
/// cost's in the linearization.
#[derive(Debug, Clone)]
pub(crate) struct Proximal {
    pub states: Vec<f64>,
    pub controls: Vec<f64>,
    pub wx: Vec<f64>,
    pub wu: Vec<f64>,
}

impl Proximal {
    fn replace_cost(&self, l: &Layout, p: &Point, t: usize, s: &mut StageLin) {
        let nx = l.nx;
        s.hxx.fill(0.0);
        for i in 0..nx {
            let k = t * nx + i;
            s.hxx[(i, i)] = self.wx[k];
            s.cx[i] = self.wx[k] * (p.states[k] - self.states[k]);
        }
        if t < l.horizon {
            s.hux.fill(0.0);
            s.huu.fill(0.0);
            for i in 0..l.nu {
                let k = t * l.nu + i;
                s.huu[(i, i)] = self.wu[k];
                s.cu[i] = self.wu[k] * (p.controls[k] - self.controls[k]);
            }
        }
    }
}

/// The linearization of every stage and the model's scratch for it.
pub(crate) struct Linearization {
    pub stages: Vec<StageLin>,
    d: StageDerivatives,
    dh: DynamicsHessian,
    td: TerminalDerivatives,
    jac: Option<ConstraintJacobians>,
    /// the dynamics weight of the costate curvature, `(T+1)*nx`
    pub costate: Vec<f64>,
}

impl Linearization {
    pub fn new<M: Differentiable>(problem: &Problem<M>, l: &Layout) -> Self {
        let stages = (0..=l.horizon)
            .map(|t| StageLin::zeros(l.nx, l.nu_at(t), l.n_eq(t), l.n_ineq(t)))
            .collect();
        Self {
            stages,
            d: StageDerivatives::zeros(l.nx, l.nu),
            dh: DynamicsHessian::zeros(l.nx, l.nu),
            td: TerminalDerivatives::zeros(l.nx),
            jac: problem
                .constraints()
                .map(|s| ConstraintJacobians::new(l.nx, l.nu, s.max_dims())),
            costate: vec![0.0; (l.horizon + 1) * l.nx],
        }
    }

    /// Linearizes at `p` with the curvature `curv` (the exact ones add the constraints'
    /// multiplier-weighted Hessians), the cost replaced by `proximal` if given (the
    /// restoration phase); `Err` names the first non-finite block.
    pub fn compute<M: Differentiable>(
        &mut self,
        problem: &Problem<M>,
        l: &Layout,
        p: &Point,
        (curv, proximal): (Curvature, Option<&Proximal>),
        (ws, iteration): (&mut M::Workspace, usize),
    ) -> Result<(), SolverError> {
        let model = problem.model();
        for t in 0..l.horizon {
            self.d.clear();
            model.derivatives(t, p.x(l, t), p.u(l, t), &mut self.d, ws);
            non_finite(self.d.first_non_finite(), t, iteration)?;
            let s = &mut self.stages[t];
            copy(&mut s.a, self.d.fx());
            copy(&mut s.b, self.d.fu());
            copy(&mut s.hxx, self.d.cxx());
            copy(&mut s.hux, self.d.cux());
            copy(&mut s.huu, self.d.cuu());
            s.cx.copy_from_slice(self.d.cx());
            s.cu.copy_from_slice(self.d.cu());
        }
        self.td.clear();
        model.terminal_derivatives(p.x(l, l.horizon), &mut self.td, ws);
        non_finite(self.td.first_non_finite(), l.horizon, iteration)?;
        let term = &mut self.stages[l.horizon];
        copy(&mut term.hxx, self.td.xx());
        term.cx.copy_from_slice(self.td.x());
        if let Some(prox) = proximal {
            for (t, s) in self.stages.iter_mut().enumerate() {
                prox.replace_cost(l, p, t, s);
            }
        }
        self.constraint_jacobians(problem, l, p, curv != Curvature::GaussNewton, iteration)?;
        self.dynamics_term(problem, l, p, curv, ws, iteration)
    }

    /// `h_x, h_u, g_x, g_u` of every stage, the limit rows' unit entries and, for the exact
    /// curvatures, `ν·∇²h + z·∇²g` added to the Hessian.
    fn constraint_jacobians<M: Differentiable>(
        &mut self,
        problem: &Problem<M>,
        l: &Layout,
        p: &Point,
        exact: bool,
        iteration: usize,
    ) -> Result<(), SolverError> {
        for t in 0..=l.horizon {
            let s = &mut self.stages[t];
            s.gx.fill(0.0);
            s.gu.fill(0.0);
            let ng = l.general[t];
            if let (Some(set), Some(jac)) = (problem.constraints(), self.jac.as_mut()) {
                let at = set.at(t);
                jac.reset(set.dims(t));
                set.constraints().jacobians(at, p.x(l, t), p.u(l, t), jac);
                if let Some(what) = jac.first_non_finite() {
                    return Err(SolverError::NonFiniteDerivative {
                        what,
                        stage: t,
                        iteration,
                    });
                }
                let nu = l.nu_at(t);
                copy(&mut s.ex, jac.eq_x());
                copy(&mut s.eu, jac.eq_u().subcols(0, nu));
                copy_cols(s.gx.as_mut().subrows_mut(0, ng), jac.ineq_x());
                copy_cols(
                    s.gu.as_mut().subrows_mut(0, ng),
                    jac.ineq_u().subcols(0, nu),
                );
                if exact && (l.n_eq(t) + ng) > 0 {
                    let (e0, e1) = (l.eq_off[t], l.eq_off[t + 1]);
                    let i0 = l.ineq_off[t];
                    let w = (&p.eq[e0..e1], &p.rows[i0..i0 + ng]);
                    set.constraints().hessian(at, p.x(l, t), p.u(l, t), w, jac);
                    let h = jac.hessian();
                    if (0..h.ncols()).any(|j| (0..h.nrows()).any(|i| !h[(i, j)].is_finite())) {
                        let what = "constraint Hessian";
                        return Err(SolverError::NonFiniteDerivative {
                            what,
                            stage: t,
                            iteration,
                        });
                    }
                    add_blocks(s, h);
                }
            }
            for (k, b) in l.bound_rows[t].iter().enumerate() {
                s.gu[(ng + k, b.source)] = b.sign;
            }
        }
        Ok(())
    }

    /// The dynamics term `w_t·∇²f_t` for the costate and multiplier curvatures (the value
    /// gradient's is the sweep's).
    fn dynamics_term<M: Differentiable>(
        &mut self,
        problem: &Problem<M>,
        l: &Layout,
        p: &Point,
        curv: Curvature,
        ws: &mut M::Workspace,
        iteration: usize,
    ) -> Result<(), SolverError> {
        let weights = match curv {
            Curvature::Multipliers => &p.dynamics,
            Curvature::Costate => {
                self.costate_at(l, p);
                &self.costate
            }
            Curvature::GaussNewton | Curvature::ValueGradient => return Ok(()),
        };
        let nx = l.nx;
        for t in 0..l.horizon {
            let w = &weights[(t + 1) * nx..(t + 2) * nx];
            self.dh.clear();
            problem
                .model()
                .dynamics_hessian(t, p.x(l, t), p.u(l, t), w, &mut self.dh, ws);
            non_finite(self.dh.first_non_finite(), t, iteration)?;
            let s = &mut self.stages[t];
            add_cols(s.hxx.as_mut(), self.dh.xx());
            add_cols(s.hux.as_mut(), self.dh.ux());
            add_cols(s.huu.as_mut(), self.dh.uu());
        }
        Ok(())
    }

    /// The costate of the Lagrangian at `p`: `λ_T = C_T,x + h_x'ν_T + g_x'y_T`,
    /// `λ_t = c_x + f_x'λ_{t+1} + h_x'ν_t + g_x'y_t`.
    fn costate_at(&mut self, l: &Layout, p: &Point) {
        let nx = l.nx;
        for t in (0..=l.horizon).rev() {
            let s = &self.stages[t];
            let (head, tail) = self.costate.split_at_mut((t + 1) * nx);
            let lam = &mut head[t * nx..];
            lam.copy_from_slice(&s.cx);
            if t < l.horizon {
                add_transpose_times(lam, &s.a, &tail[..nx]);
            }
            add_transpose_times(lam, &s.ex, &p.eq[l.eq_off[t]..l.eq_off[t + 1]]);
            add_transpose_times(lam, &s.gx, &p.rows[l.ineq_off[t]..l.ineq_off[t + 1]]);
        }
    }
}

/// `out += m' v`.
pub(crate) fn add_transpose_times(out: &mut [f64], m: &Mat<f64>, v: &[f64]) {
    for (j, o) in out.iter_mut().enumerate() {
        let c = m.col_as_slice(j);
        *o += c.iter().zip(v).map(|(a, b)| a * b).sum::<f64>();
    }
}

/// `out += m v`.
pub(crate) fn add_times(out: &mut [f64], m: &Mat<f64>, v: &[f64]) {
    for (j, vj) in v.iter().enumerate() {
        if *vj != 0.0 {
            for (o, a) in out.iter_mut().zip(m.col_as_slice(j)) {
                *o += a * vj;
            }
        }
    }
}

/// Adds the `(x, u)` Hessian `h` to the stage's blocks.
fn add_blocks(s: &mut StageLin, h: faer::MatRef<'_, f64>) {
    let nx = s.hxx.nrows();
    let nu = s.huu.nrows();
    add_cols(s.hxx.as_mut(), h.submatrix(0, 0, nx, nx));
    if nu > 0 {
        add_cols(s.hux.as_mut(), h.submatrix(nx, 0, nu, nx));
        add_cols(s.huu.as_mut(), h.submatrix(nx, nx, nu, nu));
    }
}

fn copy(dst: &mut Mat<f64>, src: faer::MatRef<'_, f64>) {
    copy_cols(dst.as_mut(), src);
}

fn non_finite(
    what: Option<&'static str>,
    stage: usize,
    iteration: usize,
) -> Result<(), SolverError> {
    match what {
        Some(what) => Err(SolverError::NonFiniteDerivative {
            what,
            stage,
            iteration,
        }),
        None => Ok(()),
    }
}
