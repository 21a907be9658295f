//! Central finite differences: a fallback source of derivatives and the checker that every
//! built-in model is tested against.
//!
//! First derivatives: `(g(z + h e_i) - g(z - h e_i)) / 2h` with `h = 6e-6 max(1, |z_i|)`
//! (about the cube root of machine epsilon). Second derivatives of a scalar `φ`:
//! `(φ(z+h_i e_i+h_j e_j) - φ(z+h_i e_i-h_j e_j) - φ(z-h_i e_i+h_j e_j) + φ(z-h_i e_i-h_j e_j)) / 4h_ih_j`
//! with `h = 1e-4 max(1, |z|)` (about the fourth root), applied to `c_t`, `w' f_t` and `C_T`.
//! Expect about 1e-8 relative accuracy for first and 1e-6 for second derivatives on well-scaled
//! models.

use crate::model::stage_data::set_sym;
use crate::model::{DynamicsHessian, Model, StageDerivatives, TerminalDerivatives};
use crate::Differentiable;
use faer::reborrow::ReborrowMut;

const H1: f64 = 6e-6;
const H2: f64 = 1e-4;

/// The finite-difference source of derivatives: any [`Model`] becomes [`Differentiable`].
#[derive(Debug, Clone, Copy, Default)]
pub struct FiniteDiff<M>(pub M);

/// Scratch of [`FiniteDiff`]: the wrapped model's workspace and perturbed copies.
#[derive(Debug, Clone)]
pub struct FdWorkspace<W> {
    inner: W,
    z: Vec<f64>,
    fp: Vec<f64>,
    fm: Vec<f64>,
}

enum Scalarized<'a> {
    Cost,
    Weighted(&'a [f64]),
    Terminal,
}

impl<M: Model> FiniteDiff<M> {
    fn eval(&self, t: usize, z: &[f64], out: &mut [f64], inner: &mut M::Workspace) -> f64 {
        let n = self.0.nx();
        self.0.step(t, &z[..n], &z[n..], out, inner)
    }

    fn scalar(&self, t: usize, what: &Scalarized<'_>, ws: &mut FdWorkspace<M::Workspace>) -> f64 {
        let n = self.0.nx();
        match what {
            Scalarized::Cost => self.eval(t, &ws.z, &mut ws.fp, &mut ws.inner),
            Scalarized::Weighted(w) => {
                self.eval(t, &ws.z, &mut ws.fp, &mut ws.inner);
                ws.fp.iter().zip(w.iter()).map(|(a, b)| a * b).sum()
            }
            Scalarized::Terminal => self.0.terminal_cost(&ws.z[..n], &mut ws.inner),
        }
    }

    /// Fills the symmetric Hessian of the scalarized output over the first `p` entries of `ws.z`.
    fn hessian(
        &self,
        t: usize,
        p: usize,
        what: Scalarized<'_>,
        ws: &mut FdWorkspace<M::Workspace>,
        mut set: impl FnMut(usize, usize, f64),
    ) {
        for i in 0..p {
            for j in i..p {
                let hi = H2 * ws.z[i].abs().max(1.0);
                let hj = H2 * ws.z[j].abs().max(1.0);
                let (zi, zj) = (ws.z[i], ws.z[j]);
                ws.z[i] += hi;
                ws.z[j] += hj;
                let fpp = self.scalar(t, &what, ws);
                ws.z[j] -= 2.0 * hj;
                let fpm = self.scalar(t, &what, ws);
                ws.z[i] -= 2.0 * hi;
                let fmm = self.scalar(t, &what, ws);
                ws.z[j] += 2.0 * hj;
                let fmp = self.scalar(t, &what, ws);
                ws.z[i] = zi;
                ws.z[j] = zj;
                set(i, j, (fpp - fpm - fmp + fmm) / (4.0 * hi * hj));
            }
        }
    }

    fn load(&self, x: &[f64], u: &[f64], ws: &mut FdWorkspace<M::Workspace>) {
        let n = x.len();
        ws.z[..n].copy_from_slice(x);
        ws.z[n..n + u.len()].copy_from_slice(u);
    }
}

impl<M: Model> Model for FiniteDiff<M> {
    type Workspace = FdWorkspace<M::Workspace>;
    fn nx(&self) -> usize {
        self.0.nx()
    }
    fn nu(&self) -> usize {
        self.0.nu()
    }
    fn workspace(&self) -> Self::Workspace {
        let n = self.0.nx();
        FdWorkspace {
            inner: self.0.workspace(),
            z: vec![0.0; n + self.0.nu()],
            fp: vec![0.0; n],
            fm: vec![0.0; n],
        }
    }
    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Self::Workspace,
    ) -> f64 {
        self.0.step(t, x, u, next, &mut ws.inner)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut Self::Workspace) -> f64 {
        self.0.terminal_cost(x, &mut ws.inner)
    }
}

impl<M: Model> Differentiable for FiniteDiff<M> {
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Self::Workspace,
    ) {
        let n = x.len();
        let p = n + u.len();
        self.load(x, u, ws);
        let mut out = out.blocks_mut();
        for i in 0..p {
            let h = H1 * ws.z[i].abs().max(1.0);
            let zi = ws.z[i];
            ws.z[i] = zi + h;
            let cp = self.eval(t, &ws.z, &mut ws.fp, &mut ws.inner);
            ws.z[i] = zi - h;
            let cm = self.eval(t, &ws.z, &mut ws.fm, &mut ws.inner);
            ws.z[i] = zi;
            for r in 0..n {
                let d = (ws.fp[r] - ws.fm[r]) / (2.0 * h);
                if i < n {
                    out.fx[(r, i)] = d;
                } else {
                    out.fu[(r, i - n)] = d;
                }
            }
            let g = (cp - cm) / (2.0 * h);
            if i < n {
                out.cx[i] = g;
            } else {
                out.cu[i - n] = g;
            }
        }
        let (cxx, cux, cuu) = (&mut out.cxx, &mut out.cux, &mut out.cuu);
        self.hessian(t, p, Scalarized::Cost, ws, |i, j, v| {
            set_sym((cxx.rb_mut(), cux.rb_mut(), cuu.rb_mut()), n, i, j, v)
        });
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
        let mut out = out.blocks_mut();
        let n = x.len();
        let p = n + u.len();
        self.load(x, u, ws);
        let (xx, ux, uu) = (&mut out.xx, &mut out.ux, &mut out.uu);
        self.hessian(t, p, Scalarized::Weighted(w), ws, |i, j, v| {
            set_sym((xx.rb_mut(), ux.rb_mut(), uu.rb_mut()), n, i, j, v)
        });
    }

    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        ws: &mut Self::Workspace,
    ) {
        let mut out = out.blocks_mut();
        let n = x.len();
        ws.z[..n].copy_from_slice(x);
        for i in 0..n {
            let h = H1 * x[i].abs().max(1.0);
            ws.z[i] = x[i] + h;
            let cp = self.0.terminal_cost(&ws.z[..n], &mut ws.inner);
            ws.z[i] = x[i] - h;
            let cm = self.0.terminal_cost(&ws.z[..n], &mut ws.inner);
            ws.z[i] = x[i];
            out.x[i] = (cp - cm) / (2.0 * h);
        }
        let xx = &mut out.xx;
        self.hessian(0, n, Scalarized::Terminal, ws, |i, j, v| {
            xx[(i, j)] = v;
            xx[(j, i)] = v;
        });
    }
}

/// The largest relative error of each derivative block of a model against a reference:
/// `max_ij |a_ij - b_ij| / max(1, max_ij |b_ij|)` (relative for blocks of size above 1,
/// absolute below).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DerivativeReport {
    /// `f_x`
    pub fx: f64,
    /// `f_u`
    pub fu: f64,
    /// `c_x`
    pub cx: f64,
    /// `c_u`
    pub cu: f64,
    /// `c_xx`
    pub cxx: f64,
    /// `c_ux`
    pub cux: f64,
    /// `c_uu`
    pub cuu: f64,
    /// `w·f_xx`
    pub wfxx: f64,
    /// `w·f_ux`
    pub wfux: f64,
    /// `w·f_uu`
    pub wfuu: f64,
    /// `C_T,x`
    pub terminal_x: f64,
    /// `C_T,xx`
    pub terminal_xx: f64,
}

impl DerivativeReport {
    /// `(block name, error)` for every block, in a fixed order.
    pub fn blocks(&self) -> [(&'static str, f64); 12] {
        [
            ("f_x", self.fx),
            ("f_u", self.fu),
            ("c_x", self.cx),
            ("c_u", self.cu),
            ("c_xx", self.cxx),
            ("c_ux", self.cux),
            ("c_uu", self.cuu),
            ("w·f_xx", self.wfxx),
            ("w·f_ux", self.wfux),
            ("w·f_uu", self.wfuu),
            ("C_T,x", self.terminal_x),
            ("C_T,xx", self.terminal_xx),
        ]
    }

    /// The worst block.
    pub fn max(&self) -> f64 {
        self.blocks().iter().map(|b| b.1).fold(0.0, f64::max)
    }

    /// Block-wise maximum of two reports.
    pub fn worst(&self, other: &Self) -> Self {
        let a = self.blocks();
        let b = other.blocks();
        let v: Vec<f64> = a.iter().zip(b.iter()).map(|(p, q)| p.1.max(q.1)).collect();
        Self {
            fx: v[0],
            fu: v[1],
            cx: v[2],
            cu: v[3],
            cxx: v[4],
            cux: v[5],
            cuu: v[6],
            wfxx: v[7],
            wfux: v[8],
            wfuu: v[9],
            terminal_x: v[10],
            terminal_xx: v[11],
        }
    }
}

fn rel_err(a: impl Iterator<Item = f64>, b: impl Iterator<Item = f64>) -> f64 {
    let mut diff = 0.0f64;
    let mut scale = 1.0f64;
    for (x, y) in a.zip(b) {
        diff = diff.max((x - y).abs());
        scale = scale.max(y.abs());
        if !(x.is_finite() && y.is_finite()) {
            return f64::INFINITY;
        }
    }
    diff / scale
}

fn mat_iter(m: faer::MatRef<'_, f64>) -> impl Iterator<Item = f64> + '_ {
    (0..m.ncols()).flat_map(move |j| crate::linalg::col_slice(m, j).iter().copied())
}

/// Compares every derivative block of `model` with those of `reference` at stage `t`, point
/// `(x, u)`, weight `w` (for `w·f_zz`; the terminal blocks are evaluated at `x`).
pub fn compare_derivatives<A: Differentiable, B: Differentiable>(
    model: &A,
    reference: &B,
    t: usize,
    x: &[f64],
    u: &[f64],
    w: &[f64],
) -> DerivativeReport {
    let (n, m) = (model.nx(), model.nu());
    let mut wa = model.workspace();
    let mut wb = reference.workspace();
    let mut da = StageDerivatives::zeros(n, m);
    let mut db = StageDerivatives::zeros(n, m);
    model.derivatives(t, x, u, &mut da, &mut wa);
    reference.derivatives(t, x, u, &mut db, &mut wb);
    let mut ha = DynamicsHessian::zeros(n, m);
    let mut hb = DynamicsHessian::zeros(n, m);
    model.dynamics_hessian(t, x, u, w, &mut ha, &mut wa);
    reference.dynamics_hessian(t, x, u, w, &mut hb, &mut wb);
    let mut ta = TerminalDerivatives::zeros(n);
    let mut tb = TerminalDerivatives::zeros(n);
    model.terminal_derivatives(x, &mut ta, &mut wa);
    reference.terminal_derivatives(x, &mut tb, &mut wb);
    let v = |a: &[f64], b: &[f64]| rel_err(a.iter().copied(), b.iter().copied());
    let mm = |a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>| rel_err(mat_iter(a), mat_iter(b));
    DerivativeReport {
        fx: mm(da.fx(), db.fx()),
        fu: mm(da.fu(), db.fu()),
        cx: v(da.cx(), db.cx()),
        cu: v(da.cu(), db.cu()),
        cxx: mm(da.cxx(), db.cxx()),
        cux: mm(da.cux(), db.cux()),
        cuu: mm(da.cuu(), db.cuu()),
        wfxx: mm(ha.xx(), hb.xx()),
        wfux: mm(ha.ux(), hb.ux()),
        wfuu: mm(ha.uu(), hb.uu()),
        terminal_x: v(ta.x(), tb.x()),
        terminal_xx: mm(ta.xx(), tb.xx()),
    }
}

/// The public derivative checker: `model`'s derivatives against central finite differences
/// of its own values, at stage `t`, point `(x, u)` and weight `w` (the `w` of `w·f_zz`).
/// `x` and `w` must have `nx` entries and `u` `nu`, all finite; the error names the argument.
pub fn check_derivatives<M: Differentiable>(
    model: &M,
    t: usize,
    x: &[f64],
    u: &[f64],
    w: &[f64],
) -> Result<DerivativeReport, crate::ModelError> {
    let (n, m) = (model.nx(), model.nu());
    for (what, v, len) in [("x", x, n), ("u", u, m), ("w", w, n)] {
        if v.len() != len {
            return Err(crate::ModelError::Shape {
                what,
                expected: format!("{len} entries"),
                got: format!("{} entries", v.len()),
            });
        }
        if let Some(i) = v.iter().position(|a| !a.is_finite()) {
            return Err(crate::ModelError::InvalidParameter {
                name: format!("{what}[{i}]"),
                reason: format!("{} is not finite", v[i]),
            });
        }
    }
    Ok(compare_derivatives(model, &FiniteDiff(model), t, x, u, w))
}

/// The constraint Jacobians of `c` (from [`Constraints::jacobians`](crate::model::Constraints::jacobians):
/// hand-written, automatic or finite differences) against central finite differences of its
/// values at `at`, `(x, u)` (`u` empty at the terminal stage): the worst relative error over
/// `h_x, h_u, g_x, g_u` (0 where there are no constraints).
pub fn check_constraint_jacobians(
    c: &dyn crate::model::Constraints,
    at: crate::model::At,
    x: &[f64],
    u: &[f64],
    nu: usize,
) -> f64 {
    use crate::model::ConstraintJacobians;
    let dims = c.dims(at);
    let (mut a, mut b) = (
        ConstraintJacobians::new(x.len(), nu, dims),
        ConstraintJacobians::new(x.len(), nu, dims),
    );
    a.reset(dims);
    b.reset(dims);
    c.jacobians(at, x, u, &mut a);
    b.finite_differences(|x, u, eq, ineq| c.evaluate(at, x, u, eq, ineq), x, u);
    let mm = |p: faer::MatRef<'_, f64>, q: faer::MatRef<'_, f64>| rel_err(mat_iter(p), mat_iter(q));
    [
        mm(a.eq_x(), b.eq_x()),
        mm(a.eq_u(), b.eq_u()),
        mm(a.ineq_x(), b.ineq_x()),
        mm(a.ineq_u(), b.ineq_u()),
    ]
    .into_iter()
    .fold(0.0, f64::max)
}
