//! The substep recursion of [`Discretized`] with the sizes as constants: `nx = N`, `nu = M`,
//! `N + M = P` and the scheme's stage count `S` (1: Euler, 4: RK4), for the small systems that
//! continuous-time models usually are (the dispatch in [`Discretized`] takes `N <= 6`,
//! `M <= 2`; larger systems run the general code). It covers the derivatives' forward and
//! backward passes and the rollout's [`Model::step`](crate::Model::step).
//!
//! Written by hand because the general code, on runtime sizes in a heap workspace, spent most
//! of its time at these sizes on bounds checks, loads and stores of the workspace and loops
//! the compiler cannot unroll, and no crate composes fixed-size blocks with a model's own
//! callbacks this way. Here every per-substep matrix is a stack array and the block structure
//! of `D = [F_x F_u; 0 I]` is used instead of a general `p×p` product:
//!
//! ```text
//!   T = P D:     T[:, c] = sum_{q<n} F[q, c] P[:, q]  (+ P[:, c] for c >= n)
//!   D' T:        (D'T)[i, j] = sum_{q<n} F[q, i] T[q, j]  (+ T[i, j] for i >= n)
//!   M D:         the same columns as T, for the n×p Jacobian M
//! ```
//!
//! and likewise `Z_i' W Z_i` with `Z_i = [S_i; 0 I]` for the RK stages. Where the recursion
//! needs a stage's Jacobians and weighted Hessian at one point (every Euler substep, the last
//! RK4 stage, whose adjoint `h b λ` is known before the linearization), it asks the model for
//! both in one call ([`ContinuousDynamics::jacobians_and_weighted_hessian`]).
//!
//! The general code forms `D` and multiplies by it, skipping only the zero factors of `P D`;
//! the terms dropped here are exact zeros (`0·y`, added to a sum) and the unit terms are exact
//! (`1·y`), and the remaining terms are summed in the same order, so the two paths agree to
//! the bit (up to the sign of an exact zero), which the tests check. Nothing fuses a
//! multiply-add, so no instruction-set dispatch is needed for equal results.
//!
//! Why by hand: per stage, this recursion takes 19.6 against 81-83 us on Test Problem 1
//! (1x1, 1000 substeps), 4.7 against 11.5 us on the pendulum and 17.0 against 32.7 us on the
//! cart-pole, one thread, best of 60 interleaved runs. The table and the steps that led to
//! it are in `docs/performance.md`, "The fixed-size substep recursion".

use super::{ContinuousDynamics, RunningCost};
use super::{CostRule, Discretized, DiscretizedWorkspace, Tableau};
use faer::MatMut;

/// Column-major fixed-size block: `a[j][i]` is entry `(i, j)`.
type Cols<const R: usize, const C: usize> = [[f64; R]; C];

/// `[I 0]`, n×p.
#[inline(always)]
fn identity_top<const N: usize, const P: usize>() -> Cols<N, P> {
    let mut a = [[0.0; N]; P];
    for (r, col) in a.iter_mut().enumerate().take(N) {
        col[r] = 1.0;
    }
    a
}

/// `A D` for `D = [F; 0 I]` (`F` n×p), `A` r×p: column c is `sum_{q<n, F[q,c] != 0} F[q,c]
/// A[:, q]`, plus `A[:, c]` for `c >= n` (the general product's terms, in its order).
#[inline(always)]
fn times_d<const R: usize, const N: usize, const P: usize>(
    a: &Cols<R, P>,
    f: &Cols<N, P>,
) -> Cols<R, P> {
    let mut out = [[0.0; R]; P];
    for c in 0..P {
        let mut col = [0.0; R];
        for q in 0..N {
            let s = f[c][q];
            if s != 0.0 {
                for r in 0..R {
                    col[r] += s * a[q][r];
                }
            }
        }
        if c >= N {
            for r in 0..R {
                col[r] += a[c][r];
            }
        }
        out[c] = col;
    }
    out
}

/// `out = D' T`, or `out += D' T` with `add`, for `D = [F; 0 I]`: entry `(i, j)` of `D' T` is
/// `sum_{q<n} F[q,i] T[q,j]`, plus `T[i,j]` for `i >= n`.
#[inline(always)]
fn d_transpose_times<const N: usize, const P: usize>(
    out: &mut Cols<P, P>,
    f: &Cols<N, P>,
    t: &Cols<P, P>,
    add: bool,
) {
    for j in 0..P {
        for i in 0..P {
            let mut dot = -0.0;
            for q in 0..N {
                dot += f[i][q] * t[j][q];
            }
            if i >= N {
                dot += t[j][i];
            }
            out[j][i] = if add { out[j][i] + dot } else { dot };
        }
    }
}

/// `μ = F_x' μ` (the adjoint's step back through one substep).
#[inline(always)]
fn adjoint_step<const N: usize, const P: usize>(f: &Cols<N, P>, mu: &[f64; N]) -> [f64; N] {
    let mut out = [0.0; N];
    for i in 0..N {
        let mut dot = -0.0;
        for q in 0..N {
            dot += f[i][q] * mu[q];
        }
        out[i] = dot;
    }
    out
}

/// `D' P D` for `D = [F; 0 I]` (the Hessian's step back through one substep).
#[inline(always)]
fn congruence<const N: usize, const P: usize>(pm: &Cols<P, P>, f: &Cols<N, P>) -> Cols<P, P> {
    let t = times_d(pm, f);
    let mut pn = [[0.0; P]; P];
    d_transpose_times(&mut pn, f, &t, false);
    pn
}

/// The stage quantities of one substep: the RK stage states `s_i`, `g_z(s_i)`, the stage
/// Jacobians `S_i = ∂s_i/∂z` and `F_z = ∂x_{k+1}/∂z`.
struct Linearization<const N: usize, const M: usize, const P: usize, const S: usize> {
    x: [[f64; N]; S],
    /// `g_z = [g_x g_u](s_i)`
    gz: [Cols<N, P>; S],
    s: [Cols<N, P>; S],
    fz: Cols<N, P>,
    /// `Hess(ā' g)` of the last stage, whose adjoint `ā = h b λ` is known before the
    /// linearization (`None`: not asked for, or `ā = 0`)
    w_last: Option<Hessian<N, M>>,
}

impl<const N: usize, const M: usize, const P: usize, const S: usize> Linearization<N, M, P, S> {
    /// The RK stages' `g_z` and `S_i` enter the weighted Hessian only with more than one stage
    /// (the later stages' adjoints, `Z_i` for `i >= 1`).
    const MULTI: usize = if S > 1 { 2 * S * N * P } else { 0 };

    /// Values a substep's linearization keeps in the memo: `x`, `fz` and, with more than one
    /// RK stage, `gz` and `s` (Euler: `N + N P`).
    const LEN: usize = S * N + N * P + Self::MULTI;

    /// Writes what the weighted Hessian needs into `out` (`LEN` values).
    #[inline(always)]
    fn store(&self, out: &mut [f64]) {
        let (x, rest) = out[..Self::LEN].split_at_mut(S * N);
        let (fz, rest) = rest.split_at_mut(N * P);
        x.copy_from_slice(self.x.as_flattened());
        fz.copy_from_slice(self.fz.as_flattened());
        if S > 1 {
            let (gz, s) = rest.split_at_mut(S * N * P);
            gz.copy_from_slice(self.gz.as_flattened().as_flattened());
            s.copy_from_slice(self.s.as_flattened().as_flattened());
        }
    }

    /// The linearization [`store`](Self::store) wrote into `src`, without `w_last` (and, for
    /// Euler, zeros for the unused `gz`, `s`).
    #[inline(always)]
    fn load(src: &[f64]) -> Self {
        let (x, rest) = src[..Self::LEN].split_at(S * N);
        let (fz, rest) = rest.split_at(N * P);
        let mut lin = Self {
            x: [[0.0; N]; S],
            gz: [[[0.0; N]; P]; S],
            s: [[[0.0; N]; P]; S],
            fz: [[0.0; N]; P],
            w_last: None,
        };
        lin.x.as_flattened_mut().copy_from_slice(x);
        lin.fz.as_flattened_mut().copy_from_slice(fz);
        if S > 1 {
            let (gz, s) = rest.split_at(S * N * P);
            lin.gz
                .as_flattened_mut()
                .as_flattened_mut()
                .copy_from_slice(gz);
            lin.s
                .as_flattened_mut()
                .as_flattened_mut()
                .copy_from_slice(s);
        }
        lin
    }
}

/// Values a memo keeps per substep at these sizes (see [`Linearization::store`]).
pub(super) const fn memo_len<const N: usize, const M: usize, const P: usize, const S: usize>(
) -> usize {
    Linearization::<N, M, P, S>::LEN
}

/// The tableau of the scheme with `S` stages (1: Euler, 4: RK4), a constant for the compiler.
#[inline(always)]
fn tableau<const S: usize>() -> &'static Tableau {
    match S {
        1 => &super::EULER,
        _ => &super::RK4,
    }
}

#[inline(always)]
fn linearize<
    C: ContinuousDynamics,
    const N: usize,
    const M: usize,
    const P: usize,
    const S: usize,
>(
    ode: &C,
    h: f64,
    x: &[f64; N],
    u: &[f64],
    lambda: Option<&[f64; N]>,
) -> Linearization<N, M, P, S> {
    let tab = tableau::<S>();
    let mut lin = Linearization {
        x: [[0.0; N]; S],
        gz: [[[0.0; N]; P]; S],
        s: [[[0.0; N]; P]; S],
        fz: identity_top(),
        w_last: None,
    };
    let mut k = [[0.0; N]; S];
    let mut kz = [[[0.0; N]; P]; S];
    for i in 0..S {
        // s_i = x + h sum_j a_ij k_j, S_i = [I 0] + h sum_j a_ij K_j
        let mut si = *x;
        let mut sz = identity_top::<N, P>();
        for j in 0..i {
            let a = tab.a[i][j];
            if a != 0.0 {
                for r in 0..N {
                    si[r] += h * a * k[j][r];
                }
                for c in 0..P {
                    for r in 0..N {
                        sz[c][r] += h * a * kz[j][c][r];
                    }
                }
            }
        }
        // the last stage's slope enters no later stage state
        if i + 1 < S {
            ode.xdot(&si, u, &mut k[i]);
        }
        // g_z = [g_x g_u] (n×p), written by the model into its two blocks
        let mut gz = [[0.0; N]; P];
        let (gx, gu) = gz.as_flattened_mut().split_at_mut(N * N);
        let jac = (
            MatMut::from_column_major_slice_mut(gx, N, N),
            MatMut::from_column_major_slice_mut(gu, N, M),
        );
        let abar = lambda
            .filter(|_| i + 1 == S)
            .map(|l| last_adjoint::<N, S>(h, l))
            .filter(|a| a.iter().any(|v| *v != 0.0));
        match abar {
            Some(abar) => {
                let mut hess = Hessian::<N, M>::zero();
                ode.jacobians_and_weighted_hessian(&si, u, &abar, jac, hess.views());
                lin.w_last = Some(hess);
            }
            None => ode.jacobians(&si, u, jac.0, jac.1),
        }
        // K_i = g_x S_i + [0 g_u] = g_z [S_i; 0 I]
        kz[i] = times_d(&gz, &sz);
        lin.x[i] = si;
        lin.gz[i] = gz;
        lin.s[i] = sz;
    }
    // F_z = [I 0] + h sum_i b_i K_i
    for (i, ki) in kz.iter().enumerate() {
        let b = h * tab.b[i];
        for c in 0..P {
            for r in 0..N {
                lin.fz[c][r] += b * ki[c][r];
            }
        }
    }
    lin
}

/// `pn += Hess_z(λ' F)` of the substep linearized in `lin` (the RK stage adjoints and
/// `sum_i Z_i' Hess(ā_i' g)(s_i, u) Z_i`, module docs of [`super`]).
#[inline(always)]
fn add_weighted_hessian<
    C: ContinuousDynamics,
    const N: usize,
    const M: usize,
    const P: usize,
    const S: usize,
>(
    ode: &C,
    h: f64,
    u: &[f64],
    lambda: &[f64; N],
    lin: &Linearization<N, M, P, S>,
    pn: &mut Cols<P, P>,
) {
    let tab = tableau::<S>();
    let mut abar = [[0.0; N]; S];
    for i in (0..S).rev() {
        let mut ai = [0.0; N];
        for r in 0..N {
            ai[r] = h * tab.b[i] * lambda[r];
        }
        for l in (i + 1)..S {
            let a = tab.a[l][i];
            if a != 0.0 {
                // β_l = g_x(s_l)' ā_l
                for r in 0..N {
                    let mut beta = -0.0;
                    for q in 0..N {
                        beta += lin.gz[l][r][q] * abar[l][q];
                    }
                    ai[r] += h * a * beta;
                }
            }
        }
        abar[i] = ai;
    }
    for i in 0..S {
        if abar[i].iter().all(|v| *v == 0.0) {
            continue;
        }
        let wm = match lin.w_last.as_ref().filter(|_| i + 1 == S) {
            Some(hess) => hess.assemble(),
            None => {
                let mut hess = Hessian::<N, M>::zero();
                let (hxx, hux, huu) = hess.views();
                ode.weighted_hessian(&lin.x[i], u, &abar[i], hxx, hux, huu);
                hess.assemble()
            }
        };
        if i == 0 {
            // Z_0 = I
            for c in 0..P {
                for r in 0..P {
                    pn[c][r] += wm[c][r];
                }
            }
        } else {
            let t = times_d(&wm, &lin.s[i]);
            d_transpose_times(pn, &lin.s[i], &t, true);
        }
    }
}

/// The adjoint of the last RK stage, `ā = h b λ` (no later stage feeds back into it).
#[inline(always)]
fn last_adjoint<const N: usize, const S: usize>(h: f64, lambda: &[f64; N]) -> [f64; N] {
    let b = tableau::<S>().b[S - 1];
    std::array::from_fn(|r| h * b * lambda[r])
}

/// The blocks of `Hess(w' g)` as the model writes them.
struct Hessian<const N: usize, const M: usize> {
    xx: Cols<N, N>,
    ux: Cols<M, N>,
    uu: Cols<M, M>,
}

impl<const N: usize, const M: usize> Hessian<N, M> {
    #[inline(always)]
    fn zero() -> Self {
        Self {
            xx: [[0.0; N]; N],
            ux: [[0.0; M]; N],
            uu: [[0.0; M]; M],
        }
    }

    #[inline(always)]
    fn views(&mut self) -> (MatMut<'_, f64>, MatMut<'_, f64>, MatMut<'_, f64>) {
        (
            MatMut::from_column_major_slice_mut(self.xx.as_flattened_mut(), N, N),
            MatMut::from_column_major_slice_mut(self.ux.as_flattened_mut(), M, N),
            MatMut::from_column_major_slice_mut(self.uu.as_flattened_mut(), M, M),
        )
    }

    /// `W = [hxx hux'; hux huu]`, p×p.
    #[inline(always)]
    fn assemble<const P: usize>(&self) -> Cols<P, P> {
        let mut wm = [[0.0; P]; P];
        for c in 0..N {
            for r in 0..N {
                wm[c][r] = self.xx[c][r];
            }
            for r in 0..M {
                wm[c][N + r] = self.ux[c][r];
                wm[N + r][c] = self.ux[c][r];
            }
        }
        for c in 0..M {
            for r in 0..M {
                wm[N + c][N + r] = self.uu[c][r];
            }
        }
        wm
    }
}

impl<C: ContinuousDynamics, L: RunningCost> Discretized<C, L> {
    /// [`integrate`](Discretized::integrate) with `nx = N` and `S` stages: `x` in, `next` out,
    /// the running cost returned if `with_cost` (else 0), `x_0..x_N` stored in `store` if given.
    #[inline(always)]
    pub(super) fn integrate_fixed<const N: usize, const S: usize>(
        &self,
        t0: f64,
        (x, u): (&[f64], &[f64]),
        next: &mut [f64],
        mut store: Option<&mut [f64]>,
        with_cost: bool,
    ) -> f64 {
        let h = self.substep_dt();
        let tab = tableau::<S>();
        let substep_cost = with_cost && self.rule == CostRule::Substeps;
        let mut xk: [f64; N] = std::array::from_fn(|r| x[r]);
        let mut cost = 0.0;
        let mut k = [[0.0; N]; S];
        for sub in 0..self.substeps {
            if let Some(st) = store.as_deref_mut() {
                st[sub * N..(sub + 1) * N].copy_from_slice(&xk);
            }
            if substep_cost {
                cost += self.cost.running(t0 + sub as f64 * h, &xk, u) * h;
            }
            for i in 0..S {
                let mut s = xk;
                for j in 0..i {
                    let a = tab.a[i][j];
                    if a != 0.0 {
                        for r in 0..N {
                            s[r] += k[j][r] * (h * a);
                        }
                    }
                }
                let (_, ki) = k.split_at_mut(i);
                self.ode.xdot(&s, u, &mut ki[0]);
            }
            for (i, ki) in k.iter().enumerate() {
                for r in 0..N {
                    xk[r] += ki[r] * (h * tab.b[i]);
                }
            }
        }
        if let Some(st) = store {
            st[self.substeps * N..(self.substeps + 1) * N].copy_from_slice(&xk);
        }
        if with_cost && self.rule == CostRule::ControlStep {
            cost = self.cost.running(t0, x, u) * self.control_dt;
        }
        next[..N].copy_from_slice(&xk);
        cost
    }

    /// [`backward_in`](Discretized::backward_in) with `(nx, nu) = (N, M)`, `P = N + M`: the
    /// same results in `ws.mu`, `ws.nu`, `ws.p` and (if `jacobian`) `ws.m`.
    #[inline(always)]
    pub(super) fn backward_fixed<const N: usize, const M: usize, const P: usize, const S: usize>(
        &self,
        t0: f64,
        u: &[f64],
        w: Option<&[f64]>,
        with_cost: bool,
        jacobian: bool,
        mut memo: Option<&mut [f64]>,
        ws: &mut DiscretizedWorkspace,
    ) {
        debug_assert_eq!(N + M, P);
        let h = self.substep_dt();
        let substep_cost = with_cost && self.rule == CostRule::Substeps;
        let mut mu = [0.0; N];
        if let Some(w) = w {
            mu.copy_from_slice(w);
        }
        let mut nu = [0.0; M];
        let mut pm = [[0.0; P]; P];
        let mut mj = identity_top::<N, P>();
        for k in (0..self.substeps).rev() {
            let xk: [f64; N] = std::array::from_fn(|r| ws.xs[k * N + r]);
            let weight = Some(&mu).filter(|mu| mu.iter().any(|v| *v != 0.0));
            let lin = linearize::<C, N, M, P, S>(&self.ode, h, &xk, u, weight);
            if let Some(buf) = memo.as_deref_mut() {
                lin.store(&mut buf[k * Linearization::<N, M, P, S>::LEN..]);
            }
            // P_k = D' P D + Hess(μ' F) + h ℓ_zz
            let mut pn = congruence(&pm, &lin.fz);
            if weight.is_some() {
                add_weighted_hessian(&self.ode, h, u, &mu, &lin, &mut pn);
            }
            let time = t0 + k as f64 * h;
            if substep_cost {
                self.cost
                    .add_hessian(time, &xk, u, h, pn.as_flattened_mut());
            }
            pm = pn;
            // ν += F_u' μ + h ℓ_u ; μ = F_x' μ + h ℓ_x
            for i in 0..M {
                let mut dot = -0.0;
                for q in 0..N {
                    dot += lin.fz[N + i][q] * mu[q];
                }
                nu[i] += dot;
            }
            mu = adjoint_step(&lin.fz, &mu);
            if substep_cost {
                self.cost
                    .add_gradient(time, &xk, u, h, &mut mu, &mut nu, &mut ws.cost_scratch);
            }
            if jacobian {
                mj = times_d(&mj, &lin.fz);
            }
        }
        if with_cost && self.rule == CostRule::ControlStep {
            let dt = self.control_dt;
            let x0: [f64; N] = std::array::from_fn(|r| ws.xs[r]);
            self.cost.add_hessian(t0, &x0, u, dt, pm.as_flattened_mut());
            self.cost
                .add_gradient(t0, &x0, u, dt, &mut mu, &mut nu, &mut ws.cost_scratch);
        }
        ws.mu.copy_from_slice(&mu);
        ws.nu.copy_from_slice(&nu);
        ws.p.copy_from_slice(pm.as_flattened());
        if jacobian {
            ws.m.copy_from_slice(mj.as_flattened());
        }
    }
}

impl<C: ContinuousDynamics, L: RunningCost> Discretized<C, L> {
    /// The contraction `w·f_zz` into `ws.p` from the substep linearizations the derivatives
    /// stored in `memo` at the same point: the recursion of
    /// [`backward_fixed`](Discretized::backward_fixed) with `w`, no cost and no Jacobian,
    /// whose operations it repeats in the same order, without the substep integration and the
    /// Jacobians' evaluation (the last RK stage's weighted Hessian by
    /// [`ContinuousDynamics::weighted_hessian`], which writes what
    /// [`ContinuousDynamics::jacobians_and_weighted_hessian`] writes there).
    #[inline(always)]
    pub(super) fn hessian_from_memo_fixed<
        const N: usize,
        const M: usize,
        const P: usize,
        const S: usize,
    >(
        &self,
        u: &[f64],
        w: &[f64],
        memo: &[f64],
        ws: &mut DiscretizedWorkspace,
    ) {
        let h = self.substep_dt();
        let len = Linearization::<N, M, P, S>::LEN;
        let mut mu: [f64; N] = std::array::from_fn(|r| w[r]);
        let mut pm = [[0.0; P]; P];
        for k in (0..self.substeps).rev() {
            let mut lin = Linearization::<N, M, P, S>::load(&memo[k * len..]);
            let weighted = mu.iter().any(|v| *v != 0.0);
            if weighted {
                let abar = last_adjoint::<N, S>(h, &mu);
                if abar.iter().any(|v| *v != 0.0) {
                    // what `jacobians_and_weighted_hessian` writes there, without the
                    // Jacobians the memo has
                    let mut hess = Hessian::<N, M>::zero();
                    let (hxx, hux, huu) = hess.views();
                    self.ode
                        .weighted_hessian(&lin.x[S - 1], u, &abar, hxx, hux, huu);
                    lin.w_last = Some(hess);
                }
            }
            let mut pn = congruence(&pm, &lin.fz);
            if weighted {
                add_weighted_hessian(&self.ode, h, u, &mu, &lin, &mut pn);
            }
            pm = pn;
            mu = adjoint_step(&lin.fz, &mu);
        }
        ws.p.copy_from_slice(pm.as_flattened());
    }
}

#[cfg(test)]
mod tests {
    use super::super::{CostRule, Discretized, QuadraticCost, Scheme};
    use super::*;
    use crate::derivatives::{compare_derivatives, AutoDiff, Scalar};
    use crate::model::Model;

    /// A nonlinear `xdot` of any size with every coupling (state-state, state-control,
    /// control-control), derivatives by the trait's automatic defaults.
    #[derive(Clone)]
    struct Coupled(usize, usize);
    impl ContinuousDynamics for Coupled {
        fn nx(&self) -> usize {
            self.0
        }
        fn nu(&self) -> usize {
            self.1
        }
        fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
            let (n, m) = (self.0, self.1);
            for i in 0..n {
                let (a, b) = (x[(i + 1) % n], x[(i + 2) % n]);
                let (v, w) = (u[i % m], u[(i + 1) % m]);
                out[i] = a.sin() * v + x[i] * b * 0.3 - w * w * 0.1 + (x[i] * v).cos() * 0.2;
            }
        }
    }

    fn model(n: usize, m: usize, scheme: Scheme, rule: CostRule) -> Discretized<Coupled> {
        let xf: Vec<f64> = (0..n).map(|i| 0.5 - 0.2 * i as f64).collect();
        let mut q = crate::model::from_fn(n, n, |i, j| if i == j { 2.0 } else { 0.1 });
        q[(0, 0)] = 3.0;
        let r = crate::model::from_fn(m, m, |i, j| if i == j { 0.7 } else { 0.05 });
        let qf = crate::model::from_fn(n, n, |i, j| if i == j { 5.0 } else { 0.0 });
        let cost = QuadraticCost::new(q, r, qf, xf).unwrap();
        Discretized::new(Coupled(n, m), cost, 0.1, 7, scheme, rule).unwrap()
    }

    /// The general recursion on runtime sizes (the reference for the fixed-size copy).
    fn general(
        d: &Discretized<Coupled>,
        (x, u, w): (&[f64], &[f64], Option<&[f64]>),
        with_cost: bool,
        ws: &mut DiscretizedWorkspace,
    ) {
        let mut next = std::mem::take(&mut ws.next);
        let mut xs = std::mem::take(&mut ws.xs);
        let ks = (&mut ws.stage_k[..], &mut ws.s[..]);
        d.integrate(0.3, (x, u), &mut next, ks, Some(&mut xs), false);
        ws.next = next;
        ws.xs = xs;
        let dims = (d.ode.nx(), d.ode.nu());
        d.backward_in(dims, 0.3, u, w, with_cost, w.is_none(), ws);
    }

    // Every fixed size, both schemes and cost rules, with and without the weight: the
    // fixed-size copy (derivatives and the rollout's step) against the general code, equal to the bit (`==`, so that the sign of an
    // exact zero may differ), and both against automatic differentiation of the composed
    // substep map (an independent computation, 1e-10).
    #[test]
    fn the_fixed_size_recursion_equals_the_general_one_bitwise() {
        let mut cases = 0;
        for n in 1..=6 {
            for m in 1..=2 {
                for scheme in [Scheme::Euler, Scheme::Rk4] {
                    for rule in [CostRule::Substeps, CostRule::ControlStep] {
                        let d = model(n, m, scheme, rule);
                        let x: Vec<f64> = (0..n).map(|i| 0.4 - 0.3 * i as f64).collect();
                        let u: Vec<f64> = (0..m).map(|i| 0.8 - 0.9 * i as f64).collect();
                        let w: Vec<f64> = (0..n).map(|i| 0.6 - 0.25 * i as f64).collect();
                        for (weight, with_cost) in [(None, true), (Some(&w[..]), false)] {
                            let (mut wf, mut wg) = (d.workspace(), d.workspace());
                            d.forward_store(0.3, &x, &u, &mut wf);
                            d.backward(0.3, &u, weight, with_cost, weight.is_none(), None, &mut wf);
                            general(&d, (&x, &u, weight), with_cost, &mut wg);
                            assert_eq!(wf.xs, wg.xs, "{n}x{m} {scheme:?} states");
                            let mut outputs = vec![(&wf.p, &wg.p, "P")];
                            if weight.is_none() {
                                outputs.push((&wf.mu, &wg.mu, "mu"));
                                outputs.push((&wf.nu, &wg.nu, "nu"));
                                outputs.push((&wf.m, &wg.m, "M"));
                            }
                            for (a, b, what) in outputs {
                                assert_eq!(a, b, "{n}x{m} {scheme:?} {rule:?} {what}");
                            }
                            cases += 1;
                        }
                        // the rollout's step: next state and running cost
                        let mut ws = d.workspace();
                        let (mut nf, mut ng) = (vec![0.0; n], vec![0.0; n]);
                        let cf = d.step(3, &x, &u, &mut nf, &mut ws);
                        let ks = (&mut ws.stage_k[..], &mut ws.s[..]);
                        let cg = d.integrate(d.start_time(3), (&x, &u), &mut ng, ks, None, true);
                        assert_eq!((cf, &nf), (cg, &ng), "{n}x{m} {scheme:?} {rule:?} step");
                        let r = compare_derivatives(&d, &AutoDiff(d.clone()), 2, &x, &u, &w);
                        assert!(r.max() < 1e-10, "{n}x{m} {scheme:?}: {:?}", r.blocks());
                    }
                }
            }
        }
        assert_eq!(cases, 96);
    }

    // The substep memo (`SubstepMemo` in `super`): `w·f_zz` from the linearizations the
    // derivatives kept equals the recomputed contraction of a fresh workspace (bit for bit),
    // at every fixed size, both schemes; the memo is kept only in a workspace prepared for
    // dynamics Hessians, and a different point (x changed in the last bit) or stage recomputes.
    #[test]
    fn the_substep_memo_gives_the_recomputed_contraction() {
        use crate::model::{DynamicsHessian, StageDerivatives};
        use crate::Differentiable;
        for n in 1..=6 {
            for m in 1..=2 {
                for scheme in [Scheme::Euler, Scheme::Rk4] {
                    let d = model(n, m, scheme, CostRule::Substeps);
                    let x: Vec<f64> = (0..n).map(|i| 0.4 - 0.3 * i as f64).collect();
                    let u: Vec<f64> = (0..m).map(|i| 0.8 - 0.9 * i as f64).collect();
                    let w: Vec<f64> = (0..n).map(|i| 0.6 - 0.25 * i as f64).collect();
                    let mut x2 = x.clone();
                    x2[n - 1] = f64::from_bits(x2[n - 1].to_bits() + 1);
                    let fresh = |t: usize, x: &[f64]| {
                        let mut h = DynamicsHessian::zeros(n, m);
                        d.dynamics_hessian(t, x, &u, &w, &mut h, &mut d.workspace());
                        h
                    };
                    let mut der = StageDerivatives::zeros(n, m);
                    let mut h = DynamicsHessian::zeros(n, m);
                    // kept for the prepared stages only (2..5 and 0..3 have stage 2, 3..5
                    // has not), and only where Hessians are asked for
                    for (stages, hessians, kept) in [
                        (2..5, false, false),
                        (2..5, true, true),
                        (0..3, true, true),
                        (3..5, true, false),
                    ] {
                        let mut ws = d.workspace();
                        d.prepare_workspace(&mut ws, stages, hessians);
                        d.derivatives(2, &x, &u, &mut der, &mut ws);
                        assert_eq!(
                            ws.memo.get(2, (&x, &u)).is_some(),
                            kept,
                            "{n}x{m} {scheme:?}"
                        );
                    }
                    let mut ws = d.workspace();
                    d.prepare_workspace(&mut ws, 1..4, true);
                    d.derivatives(2, &x, &u, &mut der, &mut ws);
                    assert!(
                        ws.memo.get(2, (&x, &u)).is_some(),
                        "{n}x{m} {scheme:?}: not kept"
                    );
                    assert!(ws.memo.get(2, (&x2, &u)).is_none());
                    assert!(ws.memo.get(3, (&x, &u)).is_none());
                    for (t, xt) in [(2, &x), (2, &x2), (3, &x)] {
                        h.clear();
                        d.dynamics_hessian(t, xt, &u, &w, &mut h, &mut ws);
                        let r = fresh(t, xt);
                        for (a, b) in [(h.xx(), r.xx()), (h.ux(), r.ux()), (h.uu(), r.uu())] {
                            assert_eq!(a, b, "{n}x{m} {scheme:?} stage {t}");
                        }
                    }
                }
            }
        }
    }
}
