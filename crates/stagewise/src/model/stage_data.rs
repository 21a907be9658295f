//! Time-varying data of a model that changes between solves: a reference trajectory
//! `x_ref,t`, `u_ref,t`, weights, a measured disturbance, any per-stage parameter.
//!
//! A [`Solver`](crate::Solver) borrows its [`Problem`](crate::Problem) for its whole life, so
//! model predictive control cannot rebuild the model every tick. A model whose stage cost
//! depends on such data holds an `Arc<StageData>` and reads it in `stage`/`derivatives`; the
//! caller keeps a clone of the `Arc`, writes the new data between solves and tells the solver
//! ([`Solver::model_changed`](crate::Solver::model_changed)). The entries are
//! atomics (relaxed loads and stores: on x86-64 plain moves), so the data is `Sync` and the
//! solver's threads read it while nothing writes; writing during a solve is allowed but gives
//! that solve a mix of old and new values. Updates do not allocate.
//!
//! ```
//! use std::sync::Arc;
//! use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
//! use stagewise::model::StageData;
//! use stagewise::{Method, NoObserver, Problem, Solver};
//!
//! /// x' = x + 0.1 u, tracking x_ref,t: ℓ = (x - x_ref,t)² + 0.1 u²
//! struct Track(Arc<StageData>);
//! impl AdModel for Track {
//!     fn nx(&self) -> usize { 1 }
//!     fn nu(&self) -> usize { 1 }
//!     fn stage<D: Scalar>(&self, t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
//!         next[0] = x[0] + u[0] * 0.1;
//!         let e = x[0] - self.0.get(t, 0);
//!         e * e + u[0] * u[0] * 0.1
//!     }
//!     fn terminal<D: Scalar>(&self, x: &[D]) -> D {
//!         let e = x[0] - self.0.get(self.0.stages() - 1, 0);
//!         e * e * 10.0
//!     }
//! }
//! let reference = Arc::new(StageData::new(21, 1, 0.0)); // x_ref,0..x_ref,20
//! let problem = Problem::new(AutoDiff(Track(reference.clone())), vec![0.0], 20).unwrap();
//! let mut solver = Solver::new(&problem, Method::Ddp.options(), &[0.0; 20]).unwrap();
//! solver.solve(&mut NoObserver).unwrap();
//! assert!(solver.cost().abs() < 1e-12); // x_ref = 0: nothing to do
//! // a new reference between solves, without rebuilding anything
//! reference.fill(1.0);
//! solver.model_changed().unwrap();
//! solver.solve(&mut NoObserver).unwrap();
//! assert!(solver.states()[20] > 0.5); // the state moved towards 1
//! ```

use crate::error::ModelError;
use std::sync::atomic::{AtomicU64, Ordering};

/// A table of `stages × width` numbers that a model reads and its user rewrites between
/// solves (see the [module](self)); row `t` is the data of stage `t`.
#[derive(Debug)]
pub struct StageData {
    stages: usize,
    width: usize,
    v: Vec<AtomicU64>,
}

impl StageData {
    /// `stages` rows of `width` entries, every entry `fill`.
    pub fn new(stages: usize, width: usize, fill: f64) -> Self {
        Self {
            stages,
            width,
            v: (0..stages * width)
                .map(|_| AtomicU64::new(fill.to_bits()))
                .collect(),
        }
    }
    /// From `stages * width` values, stage-major.
    pub fn from_rows(width: usize, values: &[f64]) -> Result<Self, ModelError> {
        if width == 0 || !values.len().is_multiple_of(width) {
            return Err(ModelError::Shape {
                what: "stage data",
                expected: format!("a multiple of the width {width}"),
                got: values.len().to_string(),
            });
        }
        let d = Self::new(values.len() / width, width, 0.0);
        for (a, v) in d.v.iter().zip(values) {
            a.store(v.to_bits(), Ordering::Relaxed);
        }
        Ok(d)
    }
    /// Rows.
    pub fn stages(&self) -> usize {
        self.stages
    }
    /// Entries per row.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Entry `i` of row `t`.
    ///
    /// # Panics
    /// If `t >= stages()` or `i >= width()`.
    #[inline]
    pub fn get(&self, t: usize, i: usize) -> f64 {
        assert!(
            i < self.width,
            "stage data index {i} >= width {}",
            self.width
        );
        f64::from_bits(self.v[t * self.width + i].load(Ordering::Relaxed))
    }
    /// Row `t` into `out` (`width()` entries).
    pub fn row_into(&self, t: usize, out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(self.width) {
            *o = self.get(t, i);
        }
    }
    /// Sets row `t` (`width()` entries, finite).
    pub fn set_row(&self, t: usize, row: &[f64]) -> Result<(), ModelError> {
        if t >= self.stages {
            return Err(ModelError::StageOutOfRange {
                stage: t,
                horizon: self.stages,
            });
        }
        if row.len() != self.width {
            return Err(ModelError::Shape {
                what: "stage data row",
                expected: self.width.to_string(),
                got: row.len().to_string(),
            });
        }
        if let Some(i) = row.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::InvalidParameter {
                name: format!("stage data [{t}][{i}]"),
                reason: format!("{} is not finite", row[i]),
            });
        }
        for (a, v) in self.v[t * self.width..(t + 1) * self.width].iter().zip(row) {
            a.store(v.to_bits(), Ordering::Relaxed);
        }
        Ok(())
    }
    /// Every entry `value`.
    pub fn fill(&self, value: f64) {
        for a in &self.v {
            a.store(value.to_bits(), Ordering::Relaxed);
        }
    }
    /// Moves every row one stage earlier (row `t` ← row `t+1`) and keeps the last row: the
    /// companion of [`Solver::shift`](crate::Solver::shift) for a reference that moves with the
    /// horizon (then [`set_row`](Self::set_row) the new last row).
    pub fn shift(&self) {
        for k in 0..self.v.len().saturating_sub(self.width) {
            let next = self.v[k + self.width].load(Ordering::Relaxed);
            self.v[k].store(next, Ordering::Relaxed);
        }
    }
}

pub(crate) type Blocks<'a> = (
    faer::MatMut<'a, f64>,
    faer::MatMut<'a, f64>,
    faer::MatMut<'a, f64>,
);

/// Stores the symmetric entry `(i, j)`, `i <= j`, of a Hessian over `z = (x, u)` into its blocks.
pub(crate) fn set_sym(blocks: Blocks<'_>, n: usize, i: usize, j: usize, v: f64) {
    let (mut xx, mut ux, mut uu) = blocks;
    match (i < n, j < n) {
        (true, true) => {
            xx[(i, j)] = v;
            xx[(j, i)] = v;
        }
        (true, false) => ux[(j - n, i)] = v,
        (false, false) => {
            uu[(i - n, j - n)] = v;
            uu[(j - n, i - n)] = v;
        }
        (false, true) => ux[(i - n, j)] = v,
    }
}
