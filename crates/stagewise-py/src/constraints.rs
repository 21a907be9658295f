//! General constraints written in Python: an object with `dims(t) -> (n_eq, n_ineq)` and
//! `evaluate(t, x, u) -> (eq, ineq)` (`h(x, u) = 0`, `g(x, u) <= 0` by default), and
//! optionally `bounds(t) -> (lo, hi)` (the ranges `lo <= g <= hi` of the inequality rows)
//! and `jacobians(t, x, u)` (a dict with `eq_x`, `eq_u`, `ineq_x`, `ineq_u`); `t = T` is
//! the terminal stage, where `u` is empty. Missing Jacobians are central finite differences,
//! the curvature the interior-point method needs four-point differences
//! ([`Constraints::hessian`]'s default).
//!
//! As for the model ([`crate::model`]), the first Python exception or wrong return is kept
//! with its stage (in the model's slot, so that `solve` raises it) and the call returns NaN.

use crate::model::ErrorSlot;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use stagewise::model::{At, ConstraintDims, ConstraintJacobians, Constraints};

/// A Python object as [`Constraints`] of a horizon-`T` problem.
pub struct PyConstraints {
    pub obj: Py<PyAny>,
    pub horizon: usize,
    pub has_bounds: bool,
    pub has_jacobians: bool,
    pub error: ErrorSlot,
}

impl PyConstraints {
    pub fn new(py: Python<'_>, obj: Py<PyAny>, horizon: usize, error: ErrorSlot) -> PyResult<Self> {
        let b = obj.bind(py);
        for m in ["dims", "evaluate"] {
            if !b.hasattr(m)? {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "invalid option `constraints`: the object needs a method `{m}`"
                )));
            }
        }
        Ok(Self {
            has_bounds: b.hasattr("bounds")?,
            has_jacobians: b.hasattr("jacobians")?,
            obj,
            horizon,
            error,
        })
    }
    fn t(&self, at: At) -> usize {
        match at {
            At::Stage(t) => t,
            At::Terminal => self.horizon,
        }
    }
    fn failed(&self) -> bool {
        self.error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_some()
    }
    /// Keeps the first error, naming the method and the stage.
    fn fail(&self, what: &str, at: At, e: PyErr) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some((format!("raised by the constraints' `{what}` at {at}"), e));
        }
    }
}

fn vec1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

impl Constraints for PyConstraints {
    fn dims(&self, at: At) -> ConstraintDims {
        if self.failed() {
            return ConstraintDims::default();
        }
        Python::attach(|py| {
            let r = self
                .obj
                .bind(py)
                .call_method1("dims", (self.t(at),))
                .and_then(|v| {
                    v.extract::<(usize, usize)>().map_err(|_| {
                        pyo3::exceptions::PyTypeError::new_err(
                            "dims(t) must return (n_eq, n_ineq), two non-negative integers",
                        )
                    })
                });
            match r {
                Ok((eq, ineq)) => ConstraintDims { eq, ineq },
                Err(e) => {
                    self.fail("dims", at, e);
                    ConstraintDims::default()
                }
            }
        })
    }
    fn evaluate(&self, at: At, x: &[f64], u: &[f64], eq: &mut [f64], ineq: &mut [f64]) {
        if self.failed() {
            eq.fill(f64::NAN);
            ineq.fill(f64::NAN);
            return;
        }
        Python::attach(|py| {
            let r = (|| -> PyResult<()> {
                let out = self
                    .obj
                    .bind(py)
                    .call_method1("evaluate", (self.t(at), vec1(py, x), vec1(py, u)))?;
                let (e, g): (Bound<'_, PyAny>, Bound<'_, PyAny>) = out.extract().map_err(|_| {
                    pyo3::exceptions::PyTypeError::new_err(
                        "evaluate(t, x, u) must return (eq, ineq), two 1-D float arrays",
                    )
                })?;
                crate::model::read1("evaluate's eq", &e, eq)?;
                crate::model::read1("evaluate's ineq", &g, ineq)
            })();
            if let Err(e) = r {
                self.fail("evaluate", at, e);
                eq.fill(f64::NAN);
                ineq.fill(f64::NAN);
            }
        })
    }
    fn jacobians(&self, at: At, x: &[f64], u: &[f64], out: &mut ConstraintJacobians) {
        if !self.has_jacobians {
            out.finite_differences(|x, u, eq, ineq| self.evaluate(at, x, u, eq, ineq), x, u);
            return;
        }
        let (nx, nu, d) = (x.len(), u.len(), out.dims());
        let r = Python::attach(|py| -> PyResult<()> {
            let got = self
                .obj
                .bind(py)
                .call_method1("jacobians", (self.t(at), vec1(py, x), vec1(py, u)))?;
            let dict = got.cast::<PyDict>().map_err(|_| {
                pyo3::exceptions::PyTypeError::new_err(
                    "jacobians(t, x, u) must return a dict with eq_x, eq_u, ineq_x, ineq_u",
                )
            })?;
            let mut b = out.blocks_mut();
            let blocks = [
                ("eq_x", d.eq, nx, &mut b.eq_x),
                ("eq_u", d.eq, nu, &mut b.eq_u),
                ("ineq_x", d.ineq, nx, &mut b.ineq_x),
                ("ineq_u", d.ineq, nu, &mut b.ineq_u),
            ];
            for (key, rows, cols, m) in blocks {
                if rows == 0 || cols == 0 {
                    continue;
                }
                let v = dict.get_item(key)?.ok_or_else(|| {
                    pyo3::exceptions::PyKeyError::new_err(format!(
                        "jacobians(t, x, u) has no `{key}` ({rows}x{cols})"
                    ))
                })?;
                crate::model::read2(&format!("jacobians' {key}"), &v, rows, cols, |i, j, a| {
                    m[(i, j)] = a
                })?;
            }
            Ok(())
        });
        if let Err(e) = r {
            self.fail("jacobians", at, e);
            let b = out.blocks_mut();
            for mut m in [b.eq_x, b.eq_u, b.ineq_x, b.ineq_u] {
                m.fill(f64::NAN);
            }
        }
    }
    fn ineq_bounds(&self, at: At, lo: &mut [f64], hi: &mut [f64]) {
        if !self.has_bounds || self.failed() || lo.is_empty() {
            return;
        }
        Python::attach(|py| {
            let r = (|| -> PyResult<()> {
                let out = self.obj.bind(py).call_method1("bounds", (self.t(at),))?;
                let (l, h): (Bound<'_, PyAny>, Bound<'_, PyAny>) = out.extract().map_err(|_| {
                    pyo3::exceptions::PyTypeError::new_err(
                        "bounds(t) must return (lo, hi), two 1-D float arrays",
                    )
                })?;
                crate::model::read1("bounds' lo", &l, lo)?;
                crate::model::read1("bounds' hi", &h, hi)
            })();
            if let Err(e) = r {
                self.fail("bounds", at, e);
            }
        })
    }
}
