//! The box-constrained stage QP of control-limited DDP (Tassa, Mansard and Todorov,
//! "Control-limited differential dynamic programming", ICRA 2014; Crocoddyl's BoxDDP):
//!
//! ```text
//!     min_k  1/2 k' H k + q' k     s.t.  lo <= k <= hi      (H = Q̃_uu, q = Q_u,
//!                                                            lo = u_lo - ū, hi = u_hi - ū)
//! ```
//!
//! by projected Newton: at `k` (the start clamped into the box) the clamped set is
//! `C = {i : k_i = lo_i, g_i > 0} ∪ {i : k_i = hi_i, g_i < 0}` with `g = q + H k`; on the free
//! set `F` the Newton step `Δ_F = -H_FF^{-1} (q + H k_C)_F - k_F` (so `k_F + Δ_F` minimizes the
//! QP with `k_C` fixed), `Δ_C = 0`, and a projected Armijo search
//! `k ← clamp(k + s Δ)`, `s = 1, 0.6, 0.36, ...` until `J(new) - J(k) <= 0.1 s Δ'g`.
//! It stops when every control is clamped, when a full step left the free set unchanged (the
//! free-face minimizer, exact to rounding), or when `||g_F||_∞` is at rounding level.
//! The engine then uses `K_F = -H_FF^{-1} Q̃_ux,F` and zero feedback rows for `C`.
//!
//! Hand-written rather than a crate's: the QP is `nu`-dimensional (1-8 controls in every
//! built-in problem), solved once per stage and iteration with a warm start and no allocation;
//! the general QP solvers of the ecosystem (clarabel, osqp) allocate per solve and are
//! interior-point or ADMM methods that do not give the free set and its factor.

use faer::MatRef;

/// How a box QP ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BoxQpOutcome {
    /// solved (`iterations` projected-Newton steps)
    Solved { iterations: usize },
    /// `H_FF` is not positive definite on the free set
    NotPositiveDefinite,
}

/// What [`BoxQp::step`] reports besides the step and the gain.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BoxStep {
    /// controls at a limit with the gradient pushing out
    pub(crate) clamped: usize,
    /// `k'Hk`, the step's term of the predicted change
    pub(crate) d2: f64,
}

/// Scratch of the box QP for `n` controls.
pub(crate) struct BoxQp {
    n: usize,
    g: Vec<f64>,
    dir: Vec<f64>,
    cand: Vec<f64>,
    /// clamped flags of the current free set, and of the one factorized
    clamped: Vec<bool>,
    factored: Vec<bool>,
    /// indices of the free controls, and the Cholesky factor of H_FF (packed nf×nf, column-major)
    free: Vec<usize>,
    chol: Vec<f64>,
    y: Vec<f64>,
    have_factor: bool,
    /// the warm start: `k` of the previous iteration at this stage
    pub(crate) start: Vec<f64>,
}

const MAX_ITERATIONS: usize = 100;

impl BoxQp {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            n,
            g: vec![0.0; n],
            dir: vec![0.0; n],
            cand: vec![0.0; n],
            clamped: vec![false; n],
            factored: vec![false; n],
            free: Vec::with_capacity(n),
            chol: vec![0.0; n * n],
            y: vec![0.0; n],
            have_factor: false,
            start: vec![0.0; n],
        }
    }

    /// The free controls of the last solve.
    #[cfg(test)]
    pub(crate) fn free(&self) -> &[usize] {
        &self.free
    }

    /// `1/2 k'Hk + q'k`.
    fn value(h: MatRef<'_, f64>, q: &[f64], k: &[f64]) -> f64 {
        let n = k.len();
        let mut v = 0.0;
        for j in 0..n {
            let mut hk = 0.0;
            for i in 0..n {
                hk += h[(i, j)] * k[i];
            }
            v += k[j] * (0.5 * hk + q[j]);
        }
        v
    }

    /// Cholesky of `H_FF` into `chol` (nf×nf); false if not positive definite.
    fn factor(&mut self, h: MatRef<'_, f64>) -> bool {
        let nf = self.free.len();
        let l = &mut self.chol;
        for (b, &j) in self.free.iter().enumerate() {
            for (a, &i) in self.free.iter().enumerate() {
                l[a + b * nf] = h[(i, j)];
            }
        }
        for j in 0..nf {
            let mut d = l[j + j * nf];
            for p in 0..j {
                d -= l[j + p * nf] * l[j + p * nf];
            }
            if !(d > 0.0) || !d.is_finite() {
                return false;
            }
            let d = d.sqrt();
            l[j + j * nf] = d;
            for i in j + 1..nf {
                let mut s = l[i + j * nf];
                for p in 0..j {
                    s -= l[i + p * nf] * l[j + p * nf];
                }
                l[i + j * nf] = s / d;
            }
        }
        true
    }

    /// `y ← H_FF^{-1} y` with the factor (y of length nf).
    fn solve_in_place(chol: &[f64], nf: usize, y: &mut [f64]) {
        for j in 0..nf {
            y[j] /= chol[j + j * nf];
            let yj = y[j];
            for i in j + 1..nf {
                y[i] -= chol[i + j * nf] * yj;
            }
        }
        for j in (0..nf).rev() {
            let mut s = y[j];
            for i in j + 1..nf {
                s -= chol[i + j * nf] * y[i];
            }
            y[j] = s / chol[j + j * nf];
        }
    }

    /// `out_F = -H_FF^{-1} rhs_F` for each column of `rhs` (n×r), rows of `C` zero: the
    /// feedback gains of the clamped QP.
    pub(crate) fn solve_free_neg(&mut self, rhs: MatRef<'_, f64>, mut out: faer::MatMut<'_, f64>) {
        let nf = self.free.len();
        for c in 0..rhs.ncols() {
            for i in 0..self.n {
                out[(i, c)] = 0.0;
            }
            for (a, &i) in self.free.iter().enumerate() {
                self.y[a] = -rhs[(i, c)];
            }
            Self::solve_in_place(&self.chol, nf, &mut self.y[..nf]);
            for (a, &i) in self.free.iter().enumerate() {
                out[(i, c)] = self.y[a];
            }
        }
    }

    /// The box-limited stage step: `k` the QP's solution (from the warm start), the gain
    /// `K_F = -H_FF^{-1} Q̃_ux,F` with zero rows for the clamped controls (`qux_r` is `Q̃_ux`,
    /// `gain` nu×nx), the controls clamped and `d2 = k'Hk`; `None` when `H_FF` is not positive
    /// definite.
    pub(crate) fn step(
        &mut self,
        (h, q): (MatRef<'_, f64>, &[f64]),
        (lo, hi): (&[f64], &[f64]),
        k: &mut [f64],
        (qux_r, gain): (MatRef<'_, f64>, faer::MatMut<'_, f64>),
    ) -> Option<BoxStep> {
        if self.solve(h, q, lo, hi, k) == BoxQpOutcome::NotPositiveDefinite {
            return None;
        }
        self.solve_free_neg(qux_r, gain);
        let n = k.len();
        let d2 = (0..n)
            .map(|j| k[j] * (0..n).map(|i| h[(i, j)] * k[i]).sum::<f64>())
            .sum::<f64>();
        Some(BoxStep {
            clamped: n - self.free.len(),
            d2,
        })
    }

    /// Solves the box QP from the warm start `self.start` into `k`. On return `free()` and the
    /// factor describe the solution's free set.
    pub(crate) fn solve(
        &mut self,
        h: MatRef<'_, f64>,
        q: &[f64],
        lo: &[f64],
        hi: &[f64],
        k: &mut [f64],
    ) -> BoxQpOutcome {
        let n = self.n;
        for i in 0..n {
            k[i] = self.start[i].clamp(lo[i], hi[i]);
        }
        self.have_factor = false;
        let mut value = Self::value(h, q, k);
        let scale = q.iter().fold(0.0f64, |a, v| a.max(v.abs()))
            + (0..n).fold(0.0f64, |a, i| a.max(h[(i, i)].abs()));
        let mut full_step_same_set = false;
        for iteration in 0..MAX_ITERATIONS {
            // g = q + H k, and the clamped set
            for i in 0..n {
                let mut s = q[i];
                for j in 0..n {
                    s += h[(i, j)] * k[j];
                }
                self.g[i] = s;
            }
            self.free.clear();
            for i in 0..n {
                self.clamped[i] =
                    (k[i] == lo[i] && self.g[i] > 0.0) || (k[i] == hi[i] && self.g[i] < 0.0);
                if !self.clamped[i] {
                    self.free.push(i);
                }
            }
            if self.free.is_empty() {
                return BoxQpOutcome::Solved {
                    iterations: iteration,
                };
            }
            let changed = !self.have_factor || self.clamped != self.factored;
            if changed {
                if !self.factor(h) {
                    return BoxQpOutcome::NotPositiveDefinite;
                }
                self.factored.copy_from_slice(&self.clamped);
                self.have_factor = true;
            } else if full_step_same_set {
                return BoxQpOutcome::Solved {
                    iterations: iteration,
                };
            }
            let gmax = self
                .free
                .iter()
                .fold(0.0f64, |a, &i| a.max(self.g[i].abs()));
            if gmax <= 1e-14 * scale.max(f64::MIN_POSITIVE) {
                return BoxQpOutcome::Solved {
                    iterations: iteration,
                };
            }
            // Newton step on the free set with the clamped controls fixed
            let nf = self.free.len();
            for (a, &i) in self.free.iter().enumerate() {
                // (q + H k_C)_i = g_i - (H k_F)_i
                let mut s = self.g[i];
                for &j in &self.free {
                    s -= h[(i, j)] * k[j];
                }
                self.y[a] = -s;
            }
            Self::solve_in_place(&self.chol, nf, &mut self.y[..nf]);
            self.dir.fill(0.0);
            for (a, &i) in self.free.iter().enumerate() {
                self.dir[i] = self.y[a] - k[i];
            }
            let slope: f64 = self.dir.iter().zip(&self.g).map(|(d, g)| d * g).sum();
            if !(slope < 0.0) {
                // no descent left (rounding)
                return BoxQpOutcome::Solved {
                    iterations: iteration,
                };
            }
            let mut step = 1.0;
            loop {
                let mut projected = false;
                for i in 0..n {
                    let c = (k[i] + step * self.dir[i]).clamp(lo[i], hi[i]);
                    projected |= c != k[i] + step * self.dir[i];
                    self.cand[i] = c;
                }
                let new = Self::value(h, q, &self.cand);
                if new - value <= 0.1 * step * slope {
                    k.copy_from_slice(&self.cand);
                    value = new;
                    full_step_same_set = step == 1.0 && !projected;
                    break;
                }
                step *= 0.6;
                if step < 1e-20 {
                    return BoxQpOutcome::Solved {
                        iterations: iteration,
                    };
                }
            }
        }
        BoxQpOutcome::Solved {
            iterations: MAX_ITERATIONS,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::prelude::Solve;
    use faer::Mat;

    /// xorshift64*: a seeded stream in [0, 1) (no rand dependency in this crate)
    struct Rng(u64);
    impl Rng {
        fn unit(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn gen_range(&mut self, r: core::ops::Range<f64>) -> f64 {
            r.start + (r.end - r.start) * self.unit()
        }
        fn gen_bool(&mut self, p: f64) -> bool {
            self.unit() < p
        }
    }

    /// The box QP's minimizer by enumerating every assignment of each control to its lower
    /// bound, upper bound or free (3^n faces): on each face the free controls solve the
    /// reduced linear system, the candidate must be feasible, and the best value wins.
    fn brute_force(h: &Mat<f64>, q: &[f64], lo: &[f64], hi: &[f64]) -> (Vec<f64>, f64) {
        let n = q.len();
        let mut best = (vec![0.0; n], f64::INFINITY);
        for code in 0..3usize.pow(n as u32) {
            let mut c = code;
            let mut k = vec![0.0; n];
            let mut free = Vec::new();
            for i in 0..n {
                match c % 3 {
                    0 => k[i] = lo[i],
                    1 => k[i] = hi[i],
                    _ => free.push(i),
                }
                c /= 3;
            }
            if k.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let nf = free.len();
            let mut a = Mat::<f64>::zeros(nf, nf);
            let mut b = Mat::<f64>::zeros(nf, 1);
            for (r, &i) in free.iter().enumerate() {
                let mut s = -q[i];
                for j in 0..n {
                    if !free.contains(&j) {
                        s -= h[(i, j)] * k[j];
                    }
                }
                b[(r, 0)] = s;
                for (cc, &j) in free.iter().enumerate() {
                    a[(r, cc)] = h[(i, j)];
                }
            }
            if nf > 0 {
                let x = a.full_piv_lu().solve(&b);
                for (r, &i) in free.iter().enumerate() {
                    k[i] = x[(r, 0)];
                }
            }
            if (0..n).any(|i| k[i] < lo[i] - 1e-12 || k[i] > hi[i] + 1e-12) {
                continue;
            }
            let v = BoxQp::value(h.as_ref(), q, &k);
            if v < best.1 {
                best = (k, v);
            }
        }
        best
    }

    #[test]
    fn projected_newton_equals_brute_force_enumeration() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let mut active = 0;
        for case in 0..400 {
            let n = 1 + case % 5;
            // H = A A' + 0.1 I, well and badly scaled
            let a = Mat::<f64>::from_fn(n, n, |_, _| rng.gen_range(-1.0..1.0));
            let mut h = &a * a.transpose();
            for i in 0..n {
                h[(i, i)] += 0.1;
            }
            let q: Vec<f64> = (0..n).map(|_| rng.gen_range(-3.0..3.0)).collect();
            let lo: Vec<f64> = (0..n)
                .map(|_| {
                    if rng.gen_bool(0.15) {
                        f64::NEG_INFINITY
                    } else {
                        rng.gen_range(-2.0..0.0)
                    }
                })
                .collect();
            let hi: Vec<f64> = (0..n)
                .map(|_| {
                    if rng.gen_bool(0.15) {
                        f64::INFINITY
                    } else {
                        rng.gen_range(0.0..2.0)
                    }
                })
                .collect();
            let (want, vbest) = brute_force(&h, &q, &lo, &hi);
            let mut qp = BoxQp::new(n);
            for i in 0..n {
                qp.start[i] = rng.gen_range(-3.0..3.0);
            }
            let mut k = vec![0.0; n];
            let out = qp.solve(h.as_ref(), &q, &lo, &hi, &mut k);
            assert!(matches!(out, BoxQpOutcome::Solved { iterations } if iterations < 50));
            for i in 0..n {
                assert!(
                    (k[i] - want[i]).abs() <= 1e-9 * (1.0 + want[i].abs()),
                    "case {case}: k = {k:?}, enumeration {want:?}"
                );
            }
            let v = BoxQp::value(h.as_ref(), &q, &k);
            assert!(v <= vbest + 1e-12 * (1.0 + vbest.abs()));
            active += n - qp.free().len();
            // the feedback of the free set solves the reduced system, zero on the clamped rows
            let rhs = Mat::<f64>::from_fn(n, 2, |i, j| (i + 2 * j) as f64 - 1.5);
            let mut gains = Mat::<f64>::zeros(n, 2);
            qp.solve_free_neg(rhs.as_ref(), gains.as_mut());
            let free = qp.free().to_vec();
            for c in 0..2 {
                for &i in &free {
                    let r: f64 =
                        free.iter().map(|&j| h[(i, j)] * gains[(j, c)]).sum::<f64>() + rhs[(i, c)];
                    assert!(r.abs() < 1e-9, "case {case}: H_FF K_F + rhs_F = {r}");
                }
                for i in (0..n).filter(|i| !free.contains(i)) {
                    assert_eq!(gains[(i, c)], 0.0);
                }
            }
        }
        // the cases exercise clamped controls, not only interior minima
        assert!(active > 200, "{active} clamped controls in all cases");
    }

    #[test]
    fn indefinite_free_block_is_reported() {
        let h = Mat::from_fn(2, 2, |i, j| if i == j { -1.0 } else { 0.0 });
        let mut qp = BoxQp::new(2);
        let mut k = [0.0; 2];
        let out = qp.solve(h.as_ref(), &[0.5, 0.5], &[-1.0; 2], &[1.0; 2], &mut k);
        assert_eq!(out, BoxQpOutcome::NotPositiveDefinite);
    }
}
