//! Constraints, the model side: box limits on the controls and general equality and
//! inequality constraints,
//!
//! ```text
//!     u_lo,t <= u_t <= u_hi,t                          (ControlBounds, either side may be ±inf)
//!     h_t(x_t, u_t) = 0,   g_t(x_t, u_t) <= 0          t = 0..T-1   (Constraints, At::Stage(t))
//!     h_T(x_T) = 0,        g_T(x_T) <= 0                            (Constraints, At::Terminal)
//! ```
//!
//! with ranges `lo <= g <= hi` in place of `g <= 0` where [`Constraints::ineq_bounds`] gives
//! them, and bounds on the states ([`StateBounds`](super::StateBounds)): the problem's
//! [`ConstraintSet`](super::ConstraintSet) turns both into one-sided rows.
//!
//! Box limits are solved inside the stage QP (`engine/stage/box_qp.rs`) or, on request, by the
//! augmented Lagrangian of [`crate::constrained`], which handles the general constraints.
//!
//! The Jacobians `h_x, h_u, g_x, g_u` have the three sources of the rest of the model:
//! hand-written (override [`Constraints::jacobians`]), automatic (write the constraints once
//! over a [`Scalar`] as an [`AdConstraints`] and wrap them in [`AutoDiff`](crate::derivatives::AutoDiff)), and central finite
//! differences (the default of [`Constraints::jacobians`]).

use crate::error::ModelError;
use crate::model::Scalar;
use faer::{Mat, MatMut, MatRef};
use num_dual::{Dual64, HyperDual64};

/// Where a constraint applies: a running stage `t = 0..T-1` on `(x_t, u_t)`, or the terminal
/// state `x_T`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum At {
    /// stage `t` (constraints on `x_t` and `u_t`)
    Stage(usize),
    /// the terminal state `x_T` (no control)
    Terminal,
}

impl core::fmt::Display for At {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            At::Stage(t) => write!(f, "stage {t}"),
            At::Terminal => write!(f, "the terminal stage"),
        }
    }
}

/// The number of equality (`h`) and inequality (`g`) constraints at one stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ConstraintDims {
    /// equalities `h = 0`
    pub eq: usize,
    /// inequalities `g <= 0`
    pub ineq: usize,
}

/// General constraints `h(x, u) = 0`, `g(x, u) <= 0` per stage and at the terminal state.
///
/// Values come from [`evaluate`](Self::evaluate) into slices of the lengths
/// [`dims`](Self::dims) declares; Jacobians from [`jacobians`](Self::jacobians), by central
/// finite differences unless overridden. At [`At::Terminal`], `u` is empty and the `u`
/// blocks of the Jacobians are ignored.
///
/// ```
/// use stagewise::model::{At, ConstraintDims, ConstraintJacobians, Constraints};
/// /// x_T[0] = 1 and u_t[0] <= 2 x_t[0]
/// struct C;
/// impl Constraints for C {
///     fn dims(&self, at: At) -> ConstraintDims {
///         match at {
///             At::Stage(_) => ConstraintDims { eq: 0, ineq: 1 },
///             At::Terminal => ConstraintDims { eq: 1, ineq: 0 },
///         }
///     }
///     fn evaluate(&self, at: At, x: &[f64], u: &[f64], eq: &mut [f64], ineq: &mut [f64]) {
///         match at {
///             At::Stage(_) => ineq[0] = u[0] - 2.0 * x[0],
///             At::Terminal => eq[0] = x[0] - 1.0,
///         }
///     }
/// }
/// let mut jac = ConstraintJacobians::new(1, 1, ConstraintDims { eq: 1, ineq: 1 });
/// jac.reset(C.dims(At::Stage(0)));
/// C.jacobians(At::Stage(0), &[0.5], &[0.0], &mut jac);
/// assert!((jac.ineq_x()[(0, 0)] + 2.0).abs() < 1e-8);
/// assert!((jac.ineq_u()[(0, 0)] - 1.0).abs() < 1e-8);
/// ```
pub trait Constraints: Send + Sync {
    /// How many equalities and inequalities apply at `at`.
    fn dims(&self, at: At) -> ConstraintDims;
    /// Writes `h(x, u)` into `eq` and `g(x, u)` into `ineq` (lengths from [`dims`](Self::dims)).
    fn evaluate(&self, at: At, x: &[f64], u: &[f64], eq: &mut [f64], ineq: &mut [f64]);
    /// The Jacobians `h_x, h_u, g_x, g_u` into `out` (already [`reset`](ConstraintJacobians::reset)
    /// to this stage's dimensions and zeroed). The default: central finite differences of
    /// [`evaluate`](Self::evaluate), step `6e-6 max(1, |z_i|)`.
    fn jacobians(&self, at: At, x: &[f64], u: &[f64], out: &mut ConstraintJacobians) {
        out.finite_differences(|x, u, eq, ineq| self.evaluate(at, x, u, eq, ineq), x, u);
    }
    /// The Hessian of the weighted sum `φ(z) = w_eq' h(z) + w_ineq' g(z)` with respect to
    /// `z = (x, u)` into `out`'s [`hessian`](ConstraintJacobians::hessian) block
    /// (`(nx + nu)²`, `nx` only at [`At::Terminal`]): the constraints' part of the
    /// Lagrangian's curvature that the interior-point method's exact-curvature methods use.
    /// The default: the four-point central difference of `φ`,
    /// `(φ(z+h_i+h_j) - φ(z+h_i-h_j) - φ(z-h_i+h_j) + φ(z-h_i-h_j)) / (4 h_i h_j)`, step
    /// `1e-4 max(1, |z_i|)` (error about 1e-8 relative for smooth constraints).
    fn hessian(
        &self,
        at: At,
        x: &[f64],
        u: &[f64],
        (w_eq, w_ineq): (&[f64], &[f64]),
        out: &mut ConstraintJacobians,
    ) {
        out.hessian_by_differences(
            |x, u, eq, ineq| self.evaluate(at, x, u, eq, ineq),
            x,
            u,
            (w_eq, w_ineq),
        );
    }
    /// A name for constraint `index` of the given kind (`eq` is `true` for equalities), used
    /// in error messages and reports; `h[i]`/`g[i]` by default.
    fn name(&self, at: At, eq: bool, index: usize) -> String {
        let _ = at;
        format!("{}[{index}]", if eq { "h" } else { "g" })
    }
    /// The ranges of the inequality rows at `at`: row `i` reads `lo[i] <= g_i(x, u) <= hi[i]`,
    /// either side infinite. Read once per stage when the problem is built
    /// ([`Problem::with_constraints`](crate::Problem::with_constraints)), with `lo = -inf`
    /// and `hi = 0` filled in: the default keeps every row one-sided, `g <= 0`. A row needs
    /// one finite side, and `lo < hi` (a single point is an equality: declare it one).
    fn ineq_bounds(&self, at: At, lo: &mut [f64], hi: &mut [f64]) {
        let _ = (at, lo, hi);
    }
}

/// Constraints written once over a [`Scalar`], for [`AutoDiff`](crate::derivatives::AutoDiff) to differentiate exactly
/// (forward-mode dual numbers, one evaluation per input).
///
/// ```
/// use stagewise::derivatives::{AutoDiff, Scalar};
/// use stagewise::model::{AdConstraints, At, ConstraintDims, ConstraintJacobians, Constraints};
/// /// (x_0 - 1)² + x_1² >= 0.25 as 0.25 - (x_0 - 1)² - x_1² <= 0 at every stage
/// struct Disk;
/// impl AdConstraints for Disk {
///     fn dims(&self, _at: At) -> ConstraintDims { ConstraintDims { eq: 0, ineq: 1 } }
///     fn evaluate<D: Scalar>(&self, _at: At, x: &[D], _u: &[D], _eq: &mut [D], ineq: &mut [D]) {
///         ineq[0] = -(x[0] - 1.0) * (x[0] - 1.0) - x[1] * x[1] + 0.25;
///     }
/// }
/// let c = AutoDiff(Disk);
/// let mut jac = ConstraintJacobians::new(2, 1, ConstraintDims { eq: 0, ineq: 1 });
/// jac.reset(c.dims(At::Stage(3)));
/// c.jacobians(At::Stage(3), &[2.0, 0.5], &[0.0], &mut jac);
/// assert_eq!((jac.ineq_x()[(0, 0)], jac.ineq_x()[(0, 1)]), (-2.0, -1.0));
/// ```
pub trait AdConstraints: Send + Sync {
    /// As [`Constraints::dims`].
    fn dims(&self, at: At) -> ConstraintDims;
    /// As [`Constraints::evaluate`], over any [`Scalar`].
    fn evaluate<D: Scalar>(&self, at: At, x: &[D], u: &[D], eq: &mut [D], ineq: &mut [D]);
    /// As [`Constraints::name`].
    fn name(&self, at: At, eq: bool, index: usize) -> String {
        let _ = at;
        format!("{}[{index}]", if eq { "h" } else { "g" })
    }
    /// As [`Constraints::ineq_bounds`].
    fn ineq_bounds(&self, at: At, lo: &mut [f64], hi: &mut [f64]) {
        let _ = (at, lo, hi);
    }
}

/// The Jacobians `h_x` (n_eq×nx), `h_u` (n_eq×nu), `g_x` (n_ineq×nx), `g_u` (n_ineq×nu) of
/// one stage, with the scratch the finite-difference and automatic sources need: allocated
/// once for the largest dimensions, [`reset`](Self::reset) to each stage's.
#[derive(Debug, Clone)]
pub struct ConstraintJacobians {
    nx: usize,
    nu: usize,
    pub(crate) dims: ConstraintDims,
    pub(crate) eq_x: Mat<f64>,
    pub(crate) eq_u: Mat<f64>,
    pub(crate) ineq_x: Mat<f64>,
    pub(crate) ineq_u: Mat<f64>,
    z: Vec<f64>,
    /// h(z + h e_i), h(z - h e_i), g(z + h e_i), g(z - h e_i)
    fd: [Vec<f64>; 4],
    pub(crate) ad: Vec<Dual64>,
    /// the weighted Hessian of [`Constraints::hessian`], `(nx+nu)²`
    pub(crate) hess: Mat<f64>,
    pub(crate) hd: Vec<HyperDual64>,
    hess_dim: usize,
    /// the weights of the user's rows behind two-sided ranges (`model/constraint_set.rs`)
    pub(crate) weights: Vec<f64>,
}

/// Mutable views of the four blocks of a [`ConstraintJacobians`] at the current dimensions.
pub struct ConstraintJacobiansMut<'a> {
    /// `h_x` (n_eq×nx)
    pub eq_x: MatMut<'a, f64>,
    /// `h_u` (n_eq×nu)
    pub eq_u: MatMut<'a, f64>,
    /// `g_x` (n_ineq×nx)
    pub ineq_x: MatMut<'a, f64>,
    /// `g_u` (n_ineq×nu)
    pub ineq_u: MatMut<'a, f64>,
}

impl ConstraintJacobians {
    /// Buffers for `nx` states, `nu` controls and at most `max` constraints of each kind.
    pub fn new(nx: usize, nu: usize, max: ConstraintDims) -> Self {
        let (ne, ni) = (max.eq, max.ineq);
        Self {
            nx,
            nu,
            dims: max,
            eq_x: Mat::zeros(ne, nx),
            eq_u: Mat::zeros(ne, nu),
            ineq_x: Mat::zeros(ni, nx),
            ineq_u: Mat::zeros(ni, nu),
            z: vec![0.0; nx + nu],
            fd: [vec![0.0; ne], vec![0.0; ne], vec![0.0; ni], vec![0.0; ni]],
            ad: vec![Dual64::from(0.0); nx + nu + ne + ni],
            hess: Mat::zeros(nx + nu, nx + nu),
            hd: vec![HyperDual64::from(0.0); nx + nu + ne + ni],
            hess_dim: 0,
            weights: vec![0.0; ni],
        }
    }

    /// Sets the dimensions of the next stage (at most those of [`new`](Self::new)) and zeroes
    /// the blocks.
    ///
    /// # Panics
    /// If `dims` exceeds the allocated maximum.
    pub fn reset(&mut self, dims: ConstraintDims) {
        assert!(
            dims.eq <= self.eq_x.nrows() && dims.ineq <= self.ineq_x.nrows(),
            "constraint dimensions {dims:?} exceed the allocated ones"
        );
        self.dims = dims;
        self.eq_x.fill(0.0);
        self.eq_u.fill(0.0);
        self.ineq_x.fill(0.0);
        self.ineq_u.fill(0.0);
    }

    /// The current dimensions.
    pub fn dims(&self) -> ConstraintDims {
        self.dims
    }
    /// `h_x` (n_eq×nx).
    pub fn eq_x(&self) -> MatRef<'_, f64> {
        self.eq_x.as_ref().subrows(0, self.dims.eq)
    }
    /// `h_u` (n_eq×nu).
    pub fn eq_u(&self) -> MatRef<'_, f64> {
        self.eq_u.as_ref().subrows(0, self.dims.eq)
    }
    /// `g_x` (n_ineq×nx).
    pub fn ineq_x(&self) -> MatRef<'_, f64> {
        self.ineq_x.as_ref().subrows(0, self.dims.ineq)
    }
    /// `g_u` (n_ineq×nu).
    pub fn ineq_u(&self) -> MatRef<'_, f64> {
        self.ineq_u.as_ref().subrows(0, self.dims.ineq)
    }
    /// Mutable views of the four blocks.
    pub fn blocks_mut(&mut self) -> ConstraintJacobiansMut<'_> {
        let (ne, ni) = (self.dims.eq, self.dims.ineq);
        ConstraintJacobiansMut {
            eq_x: self.eq_x.as_mut().subrows_mut(0, ne),
            eq_u: self.eq_u.as_mut().subrows_mut(0, ne),
            ineq_x: self.ineq_x.as_mut().subrows_mut(0, ni),
            ineq_u: self.ineq_u.as_mut().subrows_mut(0, ni),
        }
    }

    /// The first non-finite block (`"h_x"`, `"h_u"`, `"g_x"`, `"g_u"`), if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        let bad = |m: MatRef<'_, f64>| {
            (0..m.ncols()).any(|j| (0..m.nrows()).any(|i| !m[(i, j)].is_finite()))
        };
        [
            ("h_x", self.eq_x()),
            ("h_u", self.eq_u()),
            ("g_x", self.ineq_x()),
            ("g_u", self.ineq_u()),
        ]
        .into_iter()
        .find(|(_, m)| bad(*m))
        .map(|(n, _)| n)
    }

    /// The weighted Hessian `∇²(w_eq'h + w_ineq'g)` of the last [`Constraints::hessian`]
    /// call: `(nx + nu)²` at a running stage, `nx²` at the terminal one, `(x, u)` order.
    pub fn hessian(&self) -> MatRef<'_, f64> {
        let p = self.hess_dim;
        self.hess.as_ref().submatrix(0, 0, p, p)
    }
    /// Mutable view of the weighted Hessian at `p = nx + u.len()` inputs, zeroed.
    pub fn hessian_mut(&mut self, p: usize) -> MatMut<'_, f64> {
        self.hess_dim = p;
        let mut h = self.hess.as_mut().submatrix_mut(0, 0, p, p);
        h.fill(0.0);
        h
    }

    /// [`Constraints::hessian`]'s default: the four-point central difference of
    /// `φ = w_eq'h + w_ineq'g`, step `1e-4 max(1, |z_i|)`, without allocating.
    pub fn hessian_by_differences(
        &mut self,
        eval: impl Fn(&[f64], &[f64], &mut [f64], &mut [f64]),
        x: &[f64],
        u: &[f64],
        (w_eq, w_ineq): (&[f64], &[f64]),
    ) {
        let (n, m) = (x.len(), u.len());
        let (ne, ni) = (self.dims.eq, self.dims.ineq);
        self.z[..n].copy_from_slice(x);
        self.z[n..n + m].copy_from_slice(u);
        let steps = |z: f64| 1e-4 * z.abs().max(1.0);
        let [e, _, g, _] = &mut self.fd;
        let mut phi = |z: &[f64]| {
            let (zx, zu) = z.split_at(n);
            eval(zx, zu, &mut e[..ne], &mut g[..ni]);
            let a: f64 = e[..ne].iter().zip(w_eq).map(|(h, w)| h * w).sum();
            a + g[..ni].iter().zip(w_ineq).map(|(g, w)| g * w).sum::<f64>()
        };
        self.hess_dim = n + m;
        for i in 0..n + m {
            for j in 0..=i {
                let (zi, zj) = (self.z[i], self.z[j]);
                let (hi, hj) = (steps(zi), steps(zj));
                let mut corner = |a: f64, b: f64, z: &mut [f64]| {
                    z[i] = zi + a * hi;
                    z[j] += b * hj;
                    let v = phi(&z[..n + m]);
                    z[i] = zi;
                    z[j] = zj;
                    v
                };
                let z = &mut self.z;
                let d = corner(1.0, 1.0, z) - corner(1.0, -1.0, z) - corner(-1.0, 1.0, z)
                    + corner(-1.0, -1.0, z);
                let v = d / (4.0 * hi * hj);
                self.hess[(i, j)] = v;
                self.hess[(j, i)] = v;
            }
        }
    }

    /// Central finite differences of `eval(x, u, eq, ineq)` at `(x, u)` into the blocks
    /// (step `6e-6 max(1, |z_i|)`), without allocating.
    pub fn finite_differences(
        &mut self,
        eval: impl Fn(&[f64], &[f64], &mut [f64], &mut [f64]),
        x: &[f64],
        u: &[f64],
    ) {
        let (n, m) = (x.len(), u.len());
        debug_assert!(n == self.nx && m <= self.nu);
        let (ne, ni) = (self.dims.eq, self.dims.ineq);
        self.z[..n].copy_from_slice(x);
        self.z[n..n + m].copy_from_slice(u);
        for i in 0..n + m {
            let zi = self.z[i];
            let h = 6e-6 * zi.abs().max(1.0);
            let [ep, em, ip, im] = &mut self.fd;
            self.z[i] = zi + h;
            let (zx, zu) = self.z[..n + m].split_at(n);
            eval(zx, zu, &mut ep[..ne], &mut ip[..ni]);
            self.z[i] = zi - h;
            let (zx, zu) = self.z[..n + m].split_at(n);
            eval(zx, zu, &mut em[..ne], &mut im[..ni]);
            self.z[i] = zi;
            for r in 0..ne {
                let d = (ep[r] - em[r]) / (2.0 * h);
                if i < n {
                    self.eq_x[(r, i)] = d;
                } else {
                    self.eq_u[(r, i - n)] = d;
                }
            }
            for r in 0..ni {
                let d = (ip[r] - im[r]) / (2.0 * h);
                if i < n {
                    self.ineq_x[(r, i)] = d;
                } else {
                    self.ineq_u[(r, i - n)] = d;
                }
            }
        }
    }
}

/// `Err` for the first entry of `lo`, `hi` (stage-major from stage `first`) that is NaN, or
/// whose box is reversed or empty.
fn check_box(nu: usize, first: usize, lo: &[f64], hi: &[f64]) -> Result<(), ModelError> {
    for (i, (&l, &h)) in lo.iter().zip(hi).enumerate() {
        let reason = if l.is_nan() || h.is_nan() {
            Some("a bound is NaN")
        } else if l > h {
            Some("lower bound above upper bound")
        } else if l == f64::INFINITY || h == f64::NEG_INFINITY {
            Some("the box is empty")
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(ModelError::InvalidBound {
                stage: first + i / nu,
                index: i % nu,
                lo: l,
                hi: h,
                reason,
            });
        }
    }
    Ok(())
}

/// `v` for `stages` stages of `n` entries: `n` entries repeated at every stage, or
/// `stages * n` as they are; `None` for any other length.
pub(crate) fn per_stage(v: &[f64], n: usize, stages: usize) -> Option<Vec<f64>> {
    if v.len() == n {
        Some(v.iter().copied().cycle().take(n * stages).collect())
    } else if v.len() == n * stages {
        Some(v.to_vec())
    } else {
        None
    }
}

/// Box limits `u_lo,t <= u_t <= u_hi,t` on the controls, per stage (`T*nu` each, stage-major);
/// an infinite side is no limit.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlBounds {
    nu: usize,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl ControlBounds {
    /// Validates and expands the limits: `lo` and `hi` have `nu` entries (the same at every
    /// stage) or `T*nu`; no NaN, `lo <= hi`, `lo < +inf`, `hi > -inf`.
    pub fn new(nu: usize, horizon: usize, lo: &[f64], hi: &[f64]) -> Result<Self, ModelError> {
        let expand = |v: &[f64], which: &'static str| -> Result<Vec<f64>, ModelError> {
            per_stage(v, nu, horizon).ok_or(ModelError::BoundsLength {
                which,
                nu,
                horizon,
                got: v.len(),
            })
        };
        let (lo, hi) = (expand(lo, "lower")?, expand(hi, "upper")?);
        check_box(nu, 0, &lo, &hi)?;
        Ok(Self { nu, lo, hi })
    }

    /// Replaces the limits of stage `t` (`nu` entries each; the checks of [`new`](Self::new)):
    /// time-varying limits, as model predictive control changes them between solves. Does
    /// not allocate.
    pub fn set_stage(&mut self, t: usize, lo: &[f64], hi: &[f64]) -> Result<(), ModelError> {
        let (nu, horizon) = (self.nu, self.lo.len() / self.nu.max(1));
        if t >= horizon {
            return Err(ModelError::StageOutOfRange { stage: t, horizon });
        }
        for (v, which) in [(lo, "lower"), (hi, "upper")] {
            if v.len() != nu {
                return Err(ModelError::BoundsLength {
                    which,
                    nu,
                    horizon: 1,
                    got: v.len(),
                });
            }
        }
        check_box(nu, t, lo, hi)?;
        self.lo[t * nu..(t + 1) * nu].copy_from_slice(lo);
        self.hi[t * nu..(t + 1) * nu].copy_from_slice(hi);
        Ok(())
    }

    /// `u_lo,t`.
    pub fn lo(&self, t: usize) -> &[f64] {
        &self.lo[t * self.nu..(t + 1) * self.nu]
    }
    /// `u_hi,t`.
    pub fn hi(&self, t: usize) -> &[f64] {
        &self.hi[t * self.nu..(t + 1) * self.nu]
    }
    /// All lower limits (`T*nu`).
    pub fn all_lo(&self) -> &[f64] {
        &self.lo
    }
    /// All upper limits (`T*nu`).
    pub fn all_hi(&self) -> &[f64] {
        &self.hi
    }
    /// Whether some limit is finite.
    pub fn any_finite(&self) -> bool {
        self.lo.iter().chain(&self.hi).any(|v| v.is_finite())
    }
    /// Clamps `u_t` into the box.
    #[inline]
    pub fn clamp(&self, t: usize, u: &mut [f64]) {
        for ((u, l), h) in u.iter_mut().zip(self.lo(t)).zip(self.hi(t)) {
            *u = u.clamp(*l, *h);
        }
    }
    /// Whether `u`, control `i` of stage `t`, is at (or beyond) one of its limits.
    #[inline]
    pub fn at_limit(&self, t: usize, i: usize, u: f64) -> bool {
        u <= self.lo(t)[i] || u >= self.hi(t)[i]
    }
    /// The projected gradient of stage `t`: a component of `g` at its lower limit with
    /// `g > 0`, or at its upper limit with `g < 0` (pointing out of the box), becomes zero.
    #[inline]
    pub fn project_gradient(&self, t: usize, u: &[f64], g: &mut [f64]) {
        for (i, g) in g.iter_mut().enumerate() {
            if (u[i] <= self.lo(t)[i] && *g > 0.0) || (u[i] >= self.hi(t)[i] && *g < 0.0) {
                *g = 0.0;
            }
        }
    }
    /// The largest violation `max(u_lo - u, u - u_hi, 0)` of `controls` (`T*nu`).
    pub fn violation(&self, controls: &[f64]) -> f64 {
        controls
            .iter()
            .zip(self.lo.iter().zip(&self.hi))
            .fold(0.0f64, |a, (u, (l, h))| a.max(l - u).max(u - h))
    }
    /// The number of controls at a limit (within `tol · max(1, |limit|)`).
    pub fn active(&self, controls: &[f64], tol: f64) -> usize {
        controls
            .iter()
            .zip(self.lo.iter().zip(&self.hi))
            .filter(|(u, (l, h))| {
                (**u - **l).abs() <= tol * l.abs().max(1.0)
                    || (**h - **u).abs() <= tol * h.abs().max(1.0)
            })
            .count()
    }
}
