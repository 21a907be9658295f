//! The constraint set of a problem: the user's [`Constraints`] with their ranges, and state
//! bounds, assembled into the one-sided rows the solvers read,
//!
//! ```text
//!     h_t(x_t, u_t) = 0                                   (the user's equalities, unchanged)
//!     g_i - hi_i <= 0,   lo_i - g_i <= 0                  (each finite side of lo_i <= g_i <= hi_i)
//!     x_t,i - hi_i <= 0,   lo_i - x_t,i <= 0   t = 1..T   (each finite side of a state bound)
//! ```
//!
//! in that order at every stage. A row with the default range `(-inf, 0]` is the user's row
//! unchanged, and a problem whose rows all have it and no state bounds reads the user's
//! constraints directly. The state bounds' rows have their Jacobians written directly (a
//! `±1` entry) and no curvature: they take no differentiation.

use super::constraints::{per_stage, At, ConstraintDims, ConstraintJacobians, Constraints};
use crate::error::ModelError;
use std::sync::Arc;

/// Box limits `lo_t <= x_t <= hi_t` on the states at `t = 1..T` (`x_0` is fixed), stored per
/// stage (`T*nx` each, stage-major from `x_1`); an infinite side is no limit.
#[derive(Debug, Clone, PartialEq)]
pub struct StateBounds {
    nx: usize,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl StateBounds {
    /// Validates and expands the bounds: `nx` entries each (the same at every stage) or
    /// `T*nx` (for `x_1..x_T`), `(-inf, inf)` for a free state; no NaN, `lo < hi` (equal
    /// sides are an equality: write it as one), `lo < +inf`, `hi > -inf` ([`ModelError::Shape`], [`ModelError::InvalidRange`]).
    pub fn new(nx: usize, horizon: usize, lo: &[f64], hi: &[f64]) -> Result<Self, ModelError> {
        let expand = |v: &[f64], what: &'static str| -> Result<Vec<f64>, ModelError> {
            per_stage(v, nx, horizon).ok_or_else(|| ModelError::Shape {
                what,
                expected: format!("nx = {nx} (every stage) or T*nx = {horizon}*{nx} entries"),
                got: format!("{} entries", v.len()),
            })
        };
        let (lo, hi) = (
            expand(lo, "lower state bounds")?,
            expand(hi, "upper state bounds")?,
        );
        for (k, (&l, &h)) in lo.iter().zip(&hi).enumerate() {
            if l.is_finite() || h.is_finite() || l.is_nan() || h.is_nan() {
                check_range(l, h, || {
                    format!("state bound of x_{}[{}]", 1 + k / nx, k % nx)
                })?;
            }
        }
        Ok(Self { nx, lo, hi })
    }
    /// The bounds of `x_t`, `t = 1..T`.
    pub fn at(&self, t: usize) -> (&[f64], &[f64]) {
        let r = (t - 1) * self.nx..t * self.nx;
        (&self.lo[r.clone()], &self.hi[r])
    }
}

/// `Err` for a range that is NaN, reversed, empty, a point or unbounded on both sides.
fn check_range(lo: f64, hi: f64, what: impl FnOnce() -> String) -> Result<(), ModelError> {
    let reason = if lo.is_nan() || hi.is_nan() {
        Some("a side is NaN")
    } else if lo > hi {
        Some("lower side above upper side")
    } else if lo == f64::INFINITY || hi == f64::NEG_INFINITY {
        Some("the range is empty")
    } else if lo == hi {
        Some("the two sides are equal: write the row as an equality")
    } else if lo == f64::NEG_INFINITY && hi == f64::INFINITY {
        Some("no finite side: leave the row out")
    } else {
        None
    };
    match reason {
        Some(reason) => Err(ModelError::InvalidRange {
            what: what(),
            lo,
            hi,
            reason,
        }),
        None => Ok(()),
    }
}

/// One one-sided row made from a range or a bound: `sign (v - limit) <= 0`, `v` the user's
/// row `source`, the state `x_source` or (the interior-point method's limit rows) the control
/// `u_source`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Side {
    pub source: usize,
    /// `+1` for an upper side, `-1` for a lower one
    pub sign: f64,
    pub limit: f64,
}

/// One stage's rows beyond the user's own: the sides of its ranges (`None` when every row
/// is `g <= 0`) and of its state bounds.
#[derive(Debug, Clone, Default)]
struct StageRows {
    ranges: Option<Vec<Side>>,
    states: Vec<Side>,
}

/// The rows of each finite side of `lo_i <= v_i <= hi_i`, the upper side first.
pub(crate) fn sides_of(lo: &[f64], hi: &[f64]) -> Vec<Side> {
    let mut rows = Vec::new();
    for (i, (&l, &h)) in lo.iter().zip(hi).enumerate() {
        if h.is_finite() {
            rows.push(Side {
                source: i,
                sign: 1.0,
                limit: h,
            });
        }
        if l.is_finite() {
            rows.push(Side {
                source: i,
                sign: -1.0,
                limit: l,
            });
        }
    }
    rows
}

/// The user's constraints (if any) with their ranges and the state bounds, as one-sided rows
/// (see the module's documentation).
struct Assembled {
    user: Option<Arc<dyn Constraints>>,
    /// the user's dimensions per stage (`T + 1`)
    user_dims: Vec<ConstraintDims>,
    rows: Vec<StageRows>,
}

impl Assembled {
    fn index(&self, at: At) -> usize {
        match at {
            At::Stage(t) => t,
            At::Terminal => self.rows.len() - 1,
        }
    }
    /// The one-sided rows the user's inequalities make at stage `t`.
    fn range_rows(&self, t: usize) -> usize {
        match &self.rows[t].ranges {
            Some(r) => r.len(),
            None => self.user_dims[t].ineq,
        }
    }
}

impl Constraints for Assembled {
    fn dims(&self, at: At) -> ConstraintDims {
        let t = self.index(at);
        ConstraintDims {
            eq: self.user_dims[t].eq,
            ineq: self.range_rows(t) + self.rows[t].states.len(),
        }
    }
    fn evaluate(&self, at: At, x: &[f64], u: &[f64], eq: &mut [f64], ineq: &mut [f64]) {
        let t = self.index(at);
        let (m, r) = (self.user_dims[t].ineq, self.range_rows(t));
        if let Some(c) = &self.user {
            c.evaluate(at, x, u, eq, &mut ineq[..m]);
        }
        if let Some(sides) = &self.rows[t].ranges {
            // each user row i moves to a position >= i: from the last row back, in place
            for (k, s) in sides.iter().enumerate().rev() {
                ineq[k] = s.sign * (ineq[s.source] - s.limit);
            }
        }
        for (k, s) in self.rows[t].states.iter().enumerate() {
            ineq[r + k] = s.sign * (x[s.source] - s.limit);
        }
    }
    fn jacobians(&self, at: At, x: &[f64], u: &[f64], out: &mut ConstraintJacobians) {
        let t = self.index(at);
        let (all, r) = (out.dims, self.range_rows(t));
        if let Some(c) = &self.user {
            out.dims = self.user_dims[t];
            c.jacobians(at, x, u, out);
            out.dims = all;
        }
        if let Some(sides) = &self.rows[t].ranges {
            for (k, s) in sides.iter().enumerate().rev() {
                for j in 0..out.ineq_x.ncols() {
                    out.ineq_x[(k, j)] = s.sign * out.ineq_x[(s.source, j)];
                }
                for j in 0..out.ineq_u.ncols() {
                    out.ineq_u[(k, j)] = s.sign * out.ineq_u[(s.source, j)];
                }
            }
        }
        for (k, s) in self.rows[t].states.iter().enumerate() {
            for j in 0..out.ineq_x.ncols() {
                out.ineq_x[(r + k, j)] = 0.0;
            }
            out.ineq_u.as_mut().row_mut(r + k).fill(0.0);
            out.ineq_x[(r + k, s.source)] = s.sign;
        }
    }
    /// The user's curvature with each row's weight `Σ_sides sign w` (state bounds have none).
    fn hessian(
        &self,
        at: At,
        x: &[f64],
        u: &[f64],
        (w_eq, w_ineq): (&[f64], &[f64]),
        out: &mut ConstraintJacobians,
    ) {
        let t = self.index(at);
        let Some(c) = &self.user else {
            out.hessian_mut(x.len() + u.len());
            return;
        };
        let m = self.user_dims[t].ineq;
        let mut w = std::mem::take(&mut out.weights);
        match &self.rows[t].ranges {
            Some(sides) => {
                w[..m].fill(0.0);
                for (k, s) in sides.iter().enumerate() {
                    w[s.source] += s.sign * w_ineq[k];
                }
            }
            None => w[..m].copy_from_slice(&w_ineq[..m]),
        }
        let all = out.dims;
        out.dims = self.user_dims[t];
        c.hessian(at, x, u, (w_eq, &w[..m]), out);
        out.dims = all;
        out.weights = w;
    }
    fn name(&self, at: At, eq: bool, index: usize) -> String {
        let t = self.index(at);
        let r = self.range_rows(t);
        let user = |eq, i| match &self.user {
            Some(c) => c.name(at, eq, i),
            None => format!("{}[{i}]", if eq { "h" } else { "g" }),
        };
        if eq {
            return user(true, index);
        }
        if index >= r {
            let s = self.rows[t].states[index - r];
            let op = if s.sign > 0.0 { "<=" } else { ">=" };
            return format!("x[{}] {op} {}", s.source, s.limit);
        }
        match &self.rows[t].ranges {
            Some(sides) => {
                let s = sides[index];
                let op = if s.sign > 0.0 { "<=" } else { ">=" };
                format!("{} {op} {}", user(false, s.source), s.limit)
            }
            None => user(false, index),
        }
    }
}

/// The general constraints of a [`Problem`](crate::Problem), with their dimensions per stage
/// (index T for the terminal stage): the user's [`Constraints`] with their ranges
/// ([`Constraints::ineq_bounds`]) and the [`StateBounds`], as one-sided rows `h = 0`,
/// `g <= 0` (see the module's documentation for their order).
#[derive(Clone)]
pub struct ConstraintSet {
    imp: Arc<dyn Constraints>,
    user: Option<Arc<dyn Constraints>>,
    states: Option<StateBounds>,
    dims: Vec<ConstraintDims>,
    max: ConstraintDims,
}

impl core::fmt::Debug for ConstraintSet {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ConstraintSet")
            .field("eq", &self.total().eq)
            .field("ineq", &self.total().ineq)
            .finish()
    }
}

/// `At` of stage index `t` of a horizon `T`.
fn at_of(t: usize, horizon: usize) -> At {
    if t == horizon {
        At::Terminal
    } else {
        At::Stage(t)
    }
}

impl ConstraintSet {
    /// Reads and validates the dimensions and ranges of `c` for `horizon` stages of `nx`
    /// states and `nu` controls: at most `nx` terminal equalities, at most `nx + nu` at a
    /// stage (more cannot be independent), every range as [`Constraints::ineq_bounds`] asks.
    pub fn new(
        c: impl Constraints + 'static,
        nx: usize,
        nu: usize,
        horizon: usize,
    ) -> Result<Self, ModelError> {
        Self::assemble(Some(Arc::new(c)), None, (nx, nu, horizon))
    }

    /// This set with the state bounds `states` (replacing any it had).
    pub(crate) fn with_states(
        user: Option<&ConstraintSet>,
        states: StateBounds,
        (nx, nu, horizon): (usize, usize, usize),
    ) -> Result<Self, ModelError> {
        let user = user.and_then(|s| s.user.clone());
        Self::assemble(user, Some(states), (nx, nu, horizon))
    }

    /// This set's state bounds with the user's constraints `c` (replacing any it had).
    pub(crate) fn with_user(
        existing: Option<&ConstraintSet>,
        c: Arc<dyn Constraints>,
        dims: (usize, usize, usize),
    ) -> Result<Self, ModelError> {
        let states = existing.and_then(|s| s.states.clone());
        Self::assemble(Some(c), states, dims)
    }

    fn assemble(
        user: Option<Arc<dyn Constraints>>,
        states: Option<StateBounds>,
        (nx, nu, horizon): (usize, usize, usize),
    ) -> Result<Self, ModelError> {
        let user_dims: Vec<ConstraintDims> = (0..=horizon)
            .map(|t| match &user {
                Some(c) => c.dims(at_of(t, horizon)),
                None => ConstraintDims::default(),
            })
            .collect();
        for (t, d) in user_dims.iter().enumerate() {
            let limit = if t == horizon { nx } else { nx + nu };
            if d.eq > limit {
                return Err(ModelError::TooManyEqualities {
                    at: at_of(t, horizon).to_string(),
                    count: d.eq,
                    limit,
                });
            }
        }
        let mut rows = Vec::with_capacity(horizon + 1);
        for (t, d) in user_dims.iter().enumerate() {
            let ranges = match &user {
                Some(c) => ranges_of(&**c, at_of(t, horizon), d.ineq)?,
                None => None,
            };
            let states = match (&states, t) {
                (Some(b), 1..) => {
                    let (lo, hi) = b.at(t);
                    sides_of(lo, hi)
                }
                _ => Vec::new(),
            };
            rows.push(StageRows { ranges, states });
        }
        let plain = rows
            .iter()
            .all(|r| r.ranges.is_none() && r.states.is_empty());
        let imp: Arc<dyn Constraints> = match (&user, plain) {
            (Some(c), true) => c.clone(),
            _ => Arc::new(Assembled {
                user: user.clone(),
                user_dims,
                rows,
            }),
        };
        let dims: Vec<ConstraintDims> =
            (0..=horizon).map(|t| imp.dims(at_of(t, horizon))).collect();
        let max = dims
            .iter()
            .fold(ConstraintDims::default(), |a, d| ConstraintDims {
                eq: a.eq.max(d.eq),
                ineq: a.ineq.max(d.ineq),
            });
        Ok(Self {
            imp,
            user,
            states,
            dims,
            max,
        })
    }

    /// The constraints, as the one-sided rows the solvers read.
    pub fn constraints(&self) -> &dyn Constraints {
        &*self.imp
    }
    /// The state bounds, if any.
    pub fn state_bounds(&self) -> Option<&StateBounds> {
        self.states.as_ref()
    }
    /// The dimensions at stage `t` (`t = T` for the terminal stage), in one-sided rows.
    pub fn dims(&self, t: usize) -> ConstraintDims {
        self.dims[t]
    }
    /// The largest dimensions of any stage.
    pub fn max_dims(&self) -> ConstraintDims {
        self.max
    }
    /// The total number of each kind over all stages.
    pub fn total(&self) -> ConstraintDims {
        self.dims
            .iter()
            .fold(ConstraintDims::default(), |a, d| ConstraintDims {
                eq: a.eq + d.eq,
                ineq: a.ineq + d.ineq,
            })
    }
    /// `At` for stage index `t` of a horizon `T`.
    pub fn at(&self, t: usize) -> At {
        at_of(t, self.dims.len() - 1)
    }
}

/// The sides of the ranges of `c`'s `m` inequality rows at `at`, `None` when all are `g <= 0`.
fn ranges_of(c: &dyn Constraints, at: At, m: usize) -> Result<Option<Vec<Side>>, ModelError> {
    let (mut lo, mut hi) = (vec![f64::NEG_INFINITY; m], vec![0.0; m]);
    c.ineq_bounds(at, &mut lo, &mut hi);
    if lo.iter().all(|&l| l == f64::NEG_INFINITY) && hi.iter().all(|&h| h == 0.0) {
        return Ok(None);
    }
    for (i, (&l, &h)) in lo.iter().zip(&hi).enumerate() {
        check_range(l, h, || {
            format!("the range of {} at {at}", c.name(at, false, i))
        })?;
    }
    Ok(Some(sides_of(&lo, &hi)))
}
