//! The form a stage's value Hessian `S_t` is held in: the matrix (in `Solver::s`), its
//! factor `L_t` with `S_t = L_t L_t'` (in `Solver::lfac`, from the square-root stage), or
//! both; and the matrix when it was found not positive definite enough to factor (tried once
//! a sweep).

use super::square_root;
use crate::engine::{col, col_mut};
use crate::linalg::blocks::MatStack;
use crate::linalg::factor::mm;
use faer::Accum;

/// Which of `S_t` and `L_t` are held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(in crate::engine) enum SForm {
    /// `S_t` as a matrix only
    Matrix,
    /// `S_t` as a matrix, found not positive definite enough to factor
    MatrixUnfactorable,
    /// `L_t` only
    Factor,
    /// both
    Both,
}

impl SForm {
    fn has_matrix(self) -> bool {
        self != SForm::Factor
    }
}

/// `out += S_t x` from whichever form stage `t` holds.
pub(in crate::engine) fn apply_s(
    s: &MatStack,
    lfac: &[f64],
    form: SForm,
    t: usize,
    x: &[f64],
    tmp: &mut [f64],
    out: &mut [f64],
) {
    let n = x.len();
    if form.has_matrix() {
        mm(col_mut(out), Accum::Add, s.get(t), col(x), 1.0);
    } else {
        square_root::apply_factor(&lfac[t * n * n..(t + 1) * n * n], n, x, tmp, out);
    }
}

/// Makes `S_t` available as a matrix (from its factor if that is all there is).
pub(in crate::engine) fn ensure_matrix(
    s: &mut MatStack,
    lfac: &[f64],
    form: &mut SForm,
    t: usize,
    sc: &mut square_root::Scratch,
) {
    if *form == SForm::Factor {
        let n = s.get(t).nrows();
        sc.form(&lfac[t * n * n..(t + 1) * n * n], s.get_mut(t));
        *form = SForm::Both;
    }
}

/// Makes `S_t`'s factor available (factoring the matrix once a sweep); false if `S_t` is not
/// positive definite enough ([`square_root::PIVOT_REL`]).
pub(in crate::engine) fn ensure_factor(
    s: &MatStack,
    lfac: &mut [f64],
    form: &mut SForm,
    t: usize,
    sc: &mut square_root::Scratch,
) -> bool {
    match *form {
        SForm::Factor | SForm::Both => true,
        SForm::MatrixUnfactorable => false,
        SForm::Matrix => {
            let st = s.get(t);
            let n = st.nrows();
            if sc.factor(st, &mut lfac[t * n * n..(t + 1) * n * n]) {
                *form = SForm::Both;
                true
            } else {
                *form = SForm::MatrixUnfactorable;
                false
            }
        }
    }
}
