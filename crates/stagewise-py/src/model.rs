//! A model written in Python: an object with `nx`, `nu`, `step(t, x, u) -> (x_next, cost)` and
//! `terminal(x) -> cost`, and optionally `derivatives(t, x, u)` (a dict with `fx`, `fu`, `cx`,
//! `cu`, `cxx`, `cux`, `cuu`), `terminal_derivatives(x)` (`(cx, cxx)`) and
//! `dynamics_hessian(t, x, u, w)` (a dict with `xx`, `ux`, `uu`: the Hessian of `w' f`).
//! Missing derivatives are central finite differences (`stagewise::derivatives::FiniteDiff`
//! for the values, of the given Jacobians for `w·f_zz`).
//!
//! Every call attaches to the interpreter. The first Python exception (or a wrong return) is
//! kept with its stage and the call returns NaN, which the engine treats as a failed
//! evaluation; `solve` then raises that exception, naming the stage.

use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use stagewise::model::{DynamicsHessian, StageDerivatives, TerminalDerivatives};
use stagewise::{Differentiable, Model};
use std::sync::{Arc, Mutex};

/// The first error a Python model raised, with where (`"stage 3"`, `"the terminal cost"`).
pub type ErrorSlot = Arc<Mutex<Option<(String, PyErr)>>>;

/// A Python object as a [`Model`].
pub struct PyModel {
    pub obj: Py<PyAny>,
    pub nx: usize,
    pub nu: usize,
    pub has_derivatives: bool,
    pub has_terminal_derivatives: bool,
    pub has_hessian: bool,
    pub error: ErrorSlot,
}

impl PyModel {
    pub fn new(py: Python<'_>, obj: Py<PyAny>) -> PyResult<Self> {
        let b = obj.bind(py);
        let dim = |name: &str| -> PyResult<usize> {
            b.getattr(name)
                .and_then(|v| v.extract::<usize>())
                .map_err(|_| {
                    pyo3::exceptions::PyValueError::new_err(format!(
                        "a model needs an integer attribute `{name}` (>= 1)"
                    ))
                })
        };
        let (nx, nu) = (dim("nx")?, dim("nu")?);
        for m in ["step", "terminal"] {
            if !b.hasattr(m)? {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "a model needs a method `{m}`"
                )));
            }
        }
        Ok(Self {
            nx,
            nu,
            has_derivatives: b.hasattr("derivatives")?,
            has_terminal_derivatives: b.hasattr("terminal_derivatives")?,
            has_hessian: b.hasattr("dynamics_hessian")?,
            obj,
            error: Arc::new(Mutex::new(None)),
        })
    }

    /// Keeps the first error.
    fn fail(&self, at: String, e: PyErr) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some((at, e));
        }
    }

    pub fn failed(&self) -> bool {
        self.error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_some()
    }

    /// Takes the first error as a Python exception naming where it happened.
    pub fn take_error(&self, py: Python<'_>) -> Option<PyErr> {
        let taken = self.error.lock().unwrap_or_else(|p| p.into_inner()).take();
        taken.map(|(at, e)| {
            let _ = e
                .value(py)
                .call_method1("add_note", (format!("raised by the model at {at}"),));
            e
        })
    }
}

fn vec1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// `out` from a 1-D array of `out.len()` entries.
fn read1(what: &str, v: &Bound<'_, PyAny>, out: &mut [f64]) -> PyResult<()> {
    let a: PyReadonlyArray1<f64> = v.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err(format!("{what} must be a 1-D float array"))
    })?;
    let s = a.as_slice()?;
    if s.len() != out.len() {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what} has {} entries, expected {}",
            s.len(),
            out.len()
        )));
    }
    out.copy_from_slice(s);
    Ok(())
}

/// A `rows x cols` block from a 2-D array into `set(i, j, v)`.
fn read2(
    what: &str,
    v: &Bound<'_, PyAny>,
    rows: usize,
    cols: usize,
    mut set: impl FnMut(usize, usize, f64),
) -> PyResult<()> {
    let a: PyReadonlyArray2<f64> = v.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err(format!("{what} must be a 2-D float array"))
    })?;
    if a.shape() != [rows, cols] {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what} has shape {:?}, expected ({rows}, {cols})",
            a.shape()
        )));
    }
    let a = a.as_array();
    for i in 0..rows {
        for j in 0..cols {
            set(i, j, a[[i, j]]);
        }
    }
    Ok(())
}

impl Model for PyModel {
    type Workspace = ();
    fn nx(&self) -> usize {
        self.nx
    }
    fn nu(&self) -> usize {
        self.nu
    }
    fn workspace(&self) {}
    fn step(&self, t: usize, x: &[f64], u: &[f64], next: &mut [f64], _: &mut ()) -> f64 {
        if self.failed() {
            next.fill(f64::NAN);
            return f64::NAN;
        }
        Python::attach(|py| {
            let r = (|| -> PyResult<f64> {
                let out = self
                    .obj
                    .bind(py)
                    .call_method1("step", (t, vec1(py, x), vec1(py, u)))?;
                let (xn, c): (Bound<'_, PyAny>, f64) = out.extract().map_err(|_| {
                    pyo3::exceptions::PyTypeError::new_err(
                        "step(t, x, u) must return (x_next, cost)",
                    )
                })?;
                read1("step's x_next", &xn, next)?;
                Ok(c)
            })();
            r.unwrap_or_else(|e| {
                self.fail(format!("stage {t}"), e);
                next.fill(f64::NAN);
                f64::NAN
            })
        })
    }
    fn terminal_cost(&self, x: &[f64], _: &mut ()) -> f64 {
        if self.failed() {
            return f64::NAN;
        }
        Python::attach(|py| {
            let r = (|| -> PyResult<f64> {
                self.obj
                    .bind(py)
                    .call_method1("terminal", (vec1(py, x),))?
                    .extract::<f64>()
            })();
            r.unwrap_or_else(|e| {
                self.fail("the terminal cost".into(), e);
                f64::NAN
            })
        })
    }
}

/// The model with its own Jacobians (`derivatives`), the missing pieces by finite
/// differences.
pub struct WithDerivatives(pub PyModel);

impl Model for WithDerivatives {
    type Workspace = ();
    fn nx(&self) -> usize {
        self.0.nx
    }
    fn nu(&self) -> usize {
        self.0.nu
    }
    fn workspace(&self) {}
    fn step(&self, t: usize, x: &[f64], u: &[f64], next: &mut [f64], ws: &mut ()) -> f64 {
        self.0.step(t, x, u, next, ws)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut ()) -> f64 {
        self.0.terminal_cost(x, ws)
    }
}

impl WithDerivatives {
    fn jacobians(&self, t: usize, x: &[f64], u: &[f64], out: &mut StageDerivatives) {
        let m = &self.0;
        if m.failed() {
            out.blocks_mut().fx[(0, 0)] = f64::NAN;
            return;
        }
        let (n, k) = (m.nx, m.nu);
        Python::attach(|py| {
            let r = (|| -> PyResult<()> {
                let d = m
                    .obj
                    .bind(py)
                    .call_method1("derivatives", (t, vec1(py, x), vec1(py, u)))?;
                let d = d.cast::<PyDict>().map_err(|_| {
                    pyo3::exceptions::PyTypeError::new_err(
                        "derivatives(t, x, u) must return a dict with fx, fu, cx, cu, cxx, cux, cuu",
                    )
                })?;
                let item = |key: &str| -> PyResult<Bound<'_, PyAny>> {
                    d.get_item(key)?.ok_or_else(|| {
                        pyo3::exceptions::PyKeyError::new_err(format!(
                            "derivatives(t, x, u) lacks `{key}`"
                        ))
                    })
                };
                let mut b = out.blocks_mut();
                read2("fx", &item("fx")?, n, n, |i, j, v| b.fx[(i, j)] = v)?;
                read2("fu", &item("fu")?, n, k, |i, j, v| b.fu[(i, j)] = v)?;
                read2("cxx", &item("cxx")?, n, n, |i, j, v| b.cxx[(i, j)] = v)?;
                read2("cux", &item("cux")?, k, n, |i, j, v| b.cux[(i, j)] = v)?;
                read2("cuu", &item("cuu")?, k, k, |i, j, v| b.cuu[(i, j)] = v)?;
                let (mut cx, mut cu) = (vec![0.0; n], vec![0.0; k]);
                read1("cx", &item("cx")?, &mut cx)?;
                read1("cu", &item("cu")?, &mut cu)?;
                b.cx.copy_from_slice(&cx);
                b.cu.copy_from_slice(&cu);
                Ok(())
            })();
            if let Err(e) = r {
                m.fail(format!("stage {t} (derivatives)"), e);
                out.blocks_mut().fx[(0, 0)] = f64::NAN;
            }
        })
    }
}

impl Differentiable for WithDerivatives {
    fn derivatives(&self, t: usize, x: &[f64], u: &[f64], out: &mut StageDerivatives, _: &mut ()) {
        self.jacobians(t, x, u, out);
    }
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        _: &mut (),
    ) {
        let m = &self.0;
        let (n, k) = (m.nx, m.nu);
        if m.has_hessian && !m.failed() {
            let ok = Python::attach(|py| {
                let r = (|| -> PyResult<()> {
                    let d = m.obj.bind(py).call_method1(
                        "dynamics_hessian",
                        (t, vec1(py, x), vec1(py, u), vec1(py, w)),
                    )?;
                    let d = d.cast::<PyDict>().map_err(|_| {
                        pyo3::exceptions::PyTypeError::new_err(
                            "dynamics_hessian(t, x, u, w) must return a dict with xx, ux, uu",
                        )
                    })?;
                    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
                        d.get_item(key)?.ok_or_else(|| {
                            pyo3::exceptions::PyKeyError::new_err(format!(
                                "dynamics_hessian lacks `{key}`"
                            ))
                        })
                    };
                    let mut b = out.blocks_mut();
                    read2("xx", &get("xx")?, n, n, |i, j, v| b.xx[(i, j)] = v)?;
                    read2("ux", &get("ux")?, k, n, |i, j, v| b.ux[(i, j)] = v)?;
                    read2("uu", &get("uu")?, k, k, |i, j, v| b.uu[(i, j)] = v)?;
                    Ok(())
                })();
                r.map_err(|e| m.fail(format!("stage {t} (dynamics_hessian)"), e))
                    .is_ok()
            });
            if !ok {
                out.blocks_mut().xx[(0, 0)] = f64::NAN;
            }
            return;
        }
        // central differences of g(z) = f_z(z)' w over z = (x, u)
        let nz = n + k;
        let mut z = [x, u].concat();
        let mut plus = StageDerivatives::zeros(n, k);
        let mut minus = StageDerivatives::zeros(n, k);
        let g = |d: &StageDerivatives, j: usize| -> f64 {
            // column j of f_z, dotted with w
            (0..n)
                .map(|i| {
                    let fz = if j < n {
                        d.fx()[(i, j)]
                    } else {
                        d.fu()[(i, j - n)]
                    };
                    fz * w[i]
                })
                .sum()
        };
        let mut h = vec![0.0; nz * nz];
        for c in 0..nz {
            let step = 1e-6 * z[c].abs().max(1.0);
            let z0 = z[c];
            z[c] = z0 + step;
            plus.clear();
            self.jacobians(t, &z[..n], &z[n..], &mut plus);
            z[c] = z0 - step;
            minus.clear();
            self.jacobians(t, &z[..n], &z[n..], &mut minus);
            z[c] = z0;
            for r in 0..nz {
                h[r * nz + c] = (g(&plus, r) - g(&minus, r)) / (2.0 * step);
            }
        }
        let mut b = out.blocks_mut();
        for i in 0..nz {
            for j in 0..nz {
                let v = 0.5 * (h[i * nz + j] + h[j * nz + i]);
                match (i < n, j < n) {
                    (true, true) => b.xx[(i, j)] = v,
                    (false, true) => b.ux[(i - n, j)] = v,
                    (false, false) => b.uu[(i - n, j - n)] = v,
                    _ => {}
                }
            }
        }
    }
    fn terminal_derivatives(&self, x: &[f64], out: &mut TerminalDerivatives, ws: &mut ()) {
        let m = &self.0;
        if m.has_terminal_derivatives && !m.failed() {
            let n = m.nx;
            let ok = Python::attach(|py| {
                let r = (|| -> PyResult<()> {
                    let d = m
                        .obj
                        .bind(py)
                        .call_method1("terminal_derivatives", (vec1(py, x),))?;
                    let (cx, cxx): (Bound<'_, PyAny>, Bound<'_, PyAny>) = d.extract()?;
                    let mut g = vec![0.0; n];
                    read1("terminal cx", &cx, &mut g)?;
                    let mut b = out.blocks_mut();
                    b.x.copy_from_slice(&g);
                    read2("terminal cxx", &cxx, n, n, |i, j, v| b.xx[(i, j)] = v)?;
                    Ok(())
                })();
                r.map_err(|e| m.fail("the terminal cost (derivatives)".into(), e))
                    .is_ok()
            });
            if !ok {
                out.blocks_mut().x[0] = f64::NAN;
            }
            return;
        }
        // finite differences of the terminal cost
        stagewise::derivatives::FiniteDiff(TerminalOnly(m)).terminal_derivatives(
            x,
            out,
            &mut stagewise::derivatives::FiniteDiff(TerminalOnly(m)).workspace(),
        );
        let _ = ws;
    }
}

/// The terminal cost of a model, for finite differences of it alone.
struct TerminalOnly<'a>(&'a PyModel);
impl Model for TerminalOnly<'_> {
    type Workspace = ();
    fn nx(&self) -> usize {
        self.0.nx
    }
    fn nu(&self) -> usize {
        self.0.nu
    }
    fn workspace(&self) {}
    fn step(&self, t: usize, x: &[f64], u: &[f64], next: &mut [f64], ws: &mut ()) -> f64 {
        self.0.step(t, x, u, next, ws)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut ()) -> f64 {
        self.0.terminal_cost(x, ws)
    }
}
