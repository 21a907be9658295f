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

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use stagewise::model::{DynamicsHessian, StageDerivatives, TerminalDerivatives};
use stagewise::{Differentiable, Model};
use std::sync::{Arc, Mutex};

/// The first error a Python model or its constraints raised, with the note that says where
/// (`"raised by the model at stage 3"`).
pub type ErrorSlot = Arc<Mutex<Option<(String, PyErr)>>>;

/// A Python object as a [`Model`].
pub struct PyModel {
    pub obj: Py<PyAny>,
    pub nx: usize,
    pub nu: usize,
    pub has_derivatives: bool,
    pub has_terminal_derivatives: bool,
    pub has_hessian: bool,
    pub has_vectorized: bool,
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
            has_vectorized: b.hasattr("derivatives_all")?,
            obj,
            error: Arc::new(Mutex::new(None)),
        })
    }

    /// Keeps the first error.
    fn fail(&self, at: String, e: PyErr) {
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some((format!("raised by the model at {at}"), e));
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
        take_error(py, &self.error)
    }
}

/// Takes the first error of `slot` as a Python exception with its note (where it happened).
pub fn take_error(py: Python<'_>, slot: &ErrorSlot) -> Option<PyErr> {
    let taken = slot.lock().unwrap_or_else(|p| p.into_inner()).take();
    taken.map(|(note, e)| {
        let _ = e.value(py).call_method1("add_note", (note,));
        e
    })
}

fn vec1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// `out` from a 1-D array of `out.len()` entries.
pub(crate) fn read1(what: &str, v: &Bound<'_, PyAny>, out: &mut [f64]) -> PyResult<()> {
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
pub(crate) fn read2(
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

/// `out = ∂²(w' f)/∂z²` by central differences of `f_z(z)' w`, with `jac(x, u, d)` the
/// Jacobians at a point (2 (nx + nu) evaluations).
fn fd_dynamics_hessian(
    (n, k): (usize, usize),
    x: &[f64],
    u: &[f64],
    w: &[f64],
    mut jac: impl FnMut(&[f64], &[f64], &mut StageDerivatives),
    out: &mut DynamicsHessian,
) {
    let nz = n + k;
    let mut z = [x, u].concat();
    let mut plus = StageDerivatives::zeros(n, k);
    let mut minus = StageDerivatives::zeros(n, k);
    let g = |d: &StageDerivatives, j: usize| -> f64 {
        (0..n)
            .map(|i| {
                w[i] * if j < n {
                    d.fx()[(i, j)]
                } else {
                    d.fu()[(i, j - n)]
                }
            })
            .sum()
    };
    let mut h = vec![0.0; nz * nz];
    for c in 0..nz {
        let step = 1e-6 * z[c].abs().max(1.0);
        let z0 = z[c];
        z[c] = z0 + step;
        plus.clear();
        jac(&z[..n], &z[n..], &mut plus);
        z[c] = z0 - step;
        minus.clear();
        jac(&z[..n], &z[n..], &mut minus);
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

/// `dst = src`, block by block.
fn copy_blocks(dst: &mut StageDerivatives, src: &StageDerivatives) {
    let mut b = dst.blocks_mut();
    b.fx.copy_from(src.fx());
    b.fu.copy_from(src.fu());
    b.cx.copy_from_slice(src.cx());
    b.cu.copy_from_slice(src.cu());
    b.cxx.copy_from(src.cxx());
    b.cux.copy_from(src.cux());
    b.cuu.copy_from(src.cuu());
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
        // central differences of f_z(z)' w over z = (x, u), of the model's own Jacobians
        fd_dynamics_hessian((n, k), x, u, w, |x, u, d| self.jacobians(t, x, u, d), out);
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

/// A vectorized Python model: `derivatives_all(ts, xs, us)` evaluates the blocks of many
/// stages in one call (`ts` (K,) ints, `xs` (K, nx), `us` (K, nu); returns a dict of stacked
/// arrays `fx` (K, nx, nx), `fu` (K, nx, nu), `cx` (K, nx), `cu` (K, nu), `cxx` (K, nx, nx),
/// `cux` (K, nu, nx), `cuu` (K, nu, nu)). The solver's [`Differentiable::prepare_derivatives`]
/// calls it once for all `T` stages per iteration; the per-stage calls are then copies
/// (a stage asked at another point, as the finite differences of `w·f_zz` do, is one call
/// with K = 1).
pub struct Vectorized {
    pub model: PyModel,
    /// the blocks of every stage at the prepared trajectory, and that trajectory's `(x, u)`
    cache: Mutex<(Vec<StageDerivatives>, Vec<f64>, Vec<f64>)>,
}

impl Vectorized {
    pub fn new(model: PyModel, horizon: usize) -> Self {
        let (n, k) = (model.nx, model.nu);
        Self {
            cache: Mutex::new((
                (0..horizon)
                    .map(|_| StageDerivatives::zeros(n, k))
                    .collect(),
                vec![f64::NAN; horizon * n],
                vec![f64::NAN; horizon * k],
            )),
            model,
        }
    }

    /// `derivatives_all` at stages `ts` into `outs` (one per stage); `false` after an error.
    fn batch(&self, ts: &[usize], xs: &[f64], us: &[f64], outs: &mut [StageDerivatives]) -> bool {
        let m = &self.model;
        if m.failed() {
            return false;
        }
        let (n, k, count) = (m.nx, m.nu, ts.len());
        Python::attach(|py| {
            let r = (|| -> PyResult<()> {
                let xs_a = PyArray1::from_slice(py, xs).reshape([count, n])?;
                let us_a = PyArray1::from_slice(py, us).reshape([count, k])?;
                let ts_a = PyArray1::from_vec(py, ts.iter().map(|&t| t as i64).collect());
                let d = m
                    .obj
                    .bind(py)
                    .call_method1("derivatives_all", (ts_a, xs_a, us_a))?;
                let d = d.cast::<PyDict>().map_err(|_| {
                    pyo3::exceptions::PyTypeError::new_err(
                        "derivatives_all(ts, xs, us) must return a dict of stacked arrays",
                    )
                })?;
                let block = |key: &str, rows: usize, cols: usize| -> PyResult<Vec<f64>> {
                    let v = d.get_item(key)?.ok_or_else(|| {
                        pyo3::exceptions::PyKeyError::new_err(format!(
                            "derivatives_all lacks `{key}`"
                        ))
                    })?;
                    let a: numpy::PyReadonlyArrayDyn<f64> = v.extract().map_err(|_| {
                        pyo3::exceptions::PyTypeError::new_err(format!(
                            "derivatives_all's {key} must be a float array"
                        ))
                    })?;
                    let want = [count, rows, cols];
                    let shape = a.shape();
                    let ok = if cols == 0 {
                        shape == &want[..2]
                    } else {
                        shape == want
                    };
                    if !ok {
                        return Err(pyo3::exceptions::PyValueError::new_err(format!(
                            "derivatives_all's {key} has shape {shape:?}, expected {:?}",
                            if cols == 0 { &want[..2] } else { &want[..] }
                        )));
                    }
                    Ok(a.as_array().iter().copied().collect())
                };
                let (fx, fu, cx, cu) = (
                    block("fx", n, n)?,
                    block("fu", n, k)?,
                    block("cx", n, 0)?,
                    block("cu", k, 0)?,
                );
                let (cxx, cux, cuu) = (
                    block("cxx", n, n)?,
                    block("cux", k, n)?,
                    block("cuu", k, k)?,
                );
                for (s, out) in outs.iter_mut().enumerate() {
                    let mut b = out.blocks_mut();
                    for i in 0..n {
                        for j in 0..n {
                            b.fx[(i, j)] = fx[s * n * n + i * n + j];
                            b.cxx[(i, j)] = cxx[s * n * n + i * n + j];
                        }
                        for j in 0..k {
                            b.fu[(i, j)] = fu[s * n * k + i * k + j];
                        }
                        b.cx[i] = cx[s * n + i];
                    }
                    for i in 0..k {
                        for j in 0..n {
                            b.cux[(i, j)] = cux[s * k * n + i * n + j];
                        }
                        for j in 0..k {
                            b.cuu[(i, j)] = cuu[s * k * k + i * k + j];
                        }
                        b.cu[i] = cu[s * k + i];
                    }
                }
                Ok(())
            })();
            r.map_err(|e| {
                let at = if ts.len() == 1 {
                    format!("stage {} (derivatives_all)", ts[0])
                } else {
                    format!("stages 0..{} (derivatives_all)", ts.len())
                };
                m.fail(at, e)
            })
            .is_ok()
        })
    }
}

impl Model for Vectorized {
    type Workspace = ();
    fn nx(&self) -> usize {
        self.model.nx
    }
    fn nu(&self) -> usize {
        self.model.nu
    }
    fn workspace(&self) {}
    fn step(&self, t: usize, x: &[f64], u: &[f64], next: &mut [f64], ws: &mut ()) -> f64 {
        self.model.step(t, x, u, next, ws)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut ()) -> f64 {
        self.model.terminal_cost(x, ws)
    }
}

impl Differentiable for Vectorized {
    fn prepare_derivatives(&self, xs: &[f64], us: &[f64]) {
        let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        let (blocks, cx, cu) = &mut *cache;
        let t_end = blocks.len();
        let n = self.model.nx;
        for b in blocks.iter_mut() {
            b.clear();
        }
        let ts: Vec<usize> = (0..t_end).collect();
        if self.batch(&ts, &xs[..t_end * n], us, blocks) {
            cx.copy_from_slice(&xs[..t_end * n]);
            cu.copy_from_slice(us);
        } else {
            cx.fill(f64::NAN);
        }
    }
    fn derivatives(&self, t: usize, x: &[f64], u: &[f64], out: &mut StageDerivatives, _: &mut ()) {
        let (n, k) = (self.model.nx, self.model.nu);
        {
            let cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
            let (blocks, cx, cu) = &*cache;
            // the prepared trajectory's stage: a copy
            if t < blocks.len() && cx[t * n..(t + 1) * n] == *x && cu[t * k..(t + 1) * k] == *u {
                copy_blocks(out, &blocks[t]);
                return;
            }
        }
        if !self.batch(&[t], x, u, std::slice::from_mut(out)) {
            out.blocks_mut().fx[(0, 0)] = f64::NAN;
        }
    }
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut (),
    ) {
        // central differences of f_z' w over z, each point one batch of K = 1
        let (n, k) = (self.model.nx, self.model.nu);
        fd_dynamics_hessian(
            (n, k),
            x,
            u,
            w,
            |x, u, d| self.derivatives(t, x, u, d, ws),
            out,
        );
    }
    fn terminal_derivatives(&self, x: &[f64], out: &mut TerminalDerivatives, _: &mut ()) {
        let fd = stagewise::derivatives::FiniteDiff(TerminalOnly(&self.model));
        fd.terminal_derivatives(x, out, &mut fd.workspace());
    }
}

/// The Python model inside each of the three forms.
pub trait HasPyModel: Differentiable {
    fn py_model(&self) -> &PyModel;
}
impl HasPyModel for WithDerivatives {
    fn py_model(&self) -> &PyModel {
        &self.0
    }
}
impl HasPyModel for Vectorized {
    fn py_model(&self) -> &PyModel {
        &self.model
    }
}
impl HasPyModel for stagewise::derivatives::FiniteDiff<PyModel> {
    fn py_model(&self) -> &PyModel {
        &self.0
    }
}
