//! Observers receive each iteration's record; the solver itself never prints.

use crate::result::IterationRecord;
use std::io::Write;
use std::ops::ControlFlow;

/// Receives every [`IterationRecord`]; returning `ControlFlow::Break(())` stops the solve
/// (status `StoppedByObserver`). Methods default to no-ops.
pub trait Observer {
    /// Called after each iteration.
    fn on_iteration(&mut self, _record: &IterationRecord) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    /// Called after [`on_iteration`](Self::on_iteration) with the iterate the iteration left
    /// (`(T+1)*nx` states and `T*nu` controls, stage-major): for plotting iterates or checking
    /// them (e.g. that every iterate respects the control limits).
    fn on_iterate(&mut self, _states: &[f64], _controls: &[f64]) {}
}

/// Observes nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;
impl Observer for NoObserver {}

impl<F: FnMut(&IterationRecord) -> ControlFlow<()>> Observer for F {
    fn on_iteration(&mut self, record: &IterationRecord) -> ControlFlow<()> {
        self(record)
    }
}

/// A verbose table like Crocoddyl's, written to any `Write` (so tests can capture it).
#[derive(Debug)]
pub struct VerbosePrinter<W: Write> {
    out: W,
    printed: usize,
}

impl<W: Write> VerbosePrinter<W> {
    /// Prints to `out`.
    pub fn new(out: W) -> Self {
        Self { out, printed: 0 }
    }

    /// The writer back.
    pub fn into_inner(self) -> W {
        self.out
    }

    /// The header line.
    pub const HEADER: &'static str =
        " iter        cost     dJ(1)pred      actual       alpha  trials      reg   min eig Quu  !pd   |grad|_inf";
}

impl<W: Write> Observer for VerbosePrinter<W> {
    fn on_iteration(&mut self, r: &IterationRecord) -> ControlFlow<()> {
        if self.printed.is_multiple_of(20) {
            let _ = writeln!(self.out, "{}", Self::HEADER);
        }
        self.printed += 1;
        let _ = writeln!(
            self.out,
            "{:5} {:11.5e} {:13.4e} {:11.4e} {:11.4e} {:7} {:8.1e} {:13.4e} {:4} {:12.4e}",
            r.iteration,
            r.cost,
            r.predicted_reduction,
            r.actual_reduction,
            r.alpha,
            r.line_search_trials,
            r.regularization,
            r.min_quu_eigenvalue,
            r.quu_not_pd,
            r.gradient_norm
        );
        ControlFlow::Continue(())
    }
}
