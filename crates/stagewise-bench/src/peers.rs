//! The peers' figures the bench reports beside its own (HPIPM's factorization + solve,
//! Crocoddyl's backward pass and iteration), read from `peers.json` beside the crate's
//! manifest: data with its provenance, not constants in code. The bench builds neither peer.

use crate::BenchError;
use serde::Deserialize;

/// One LQR size's figure.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct LqrFigure {
    /// states
    pub nx: usize,
    /// controls
    pub nu: usize,
    /// seconds (T = 100)
    pub seconds: f64,
}

/// One solve case's figure.
#[derive(Debug, Clone, Deserialize)]
pub struct SolveFigure {
    /// the built-in problem
    pub case: String,
    /// seconds per iteration
    pub seconds: f64,
}

/// HPIPM's figures.
#[derive(Debug, Clone, Deserialize)]
pub struct Hpipm {
    /// where the figures come from (printed with the table)
    pub source: String,
    /// what was measured
    pub what: String,
    /// factorization + solve of the benchmark LQR
    pub lqr: Vec<LqrFigure>,
}

/// Crocoddyl's figures.
#[derive(Debug, Clone, Deserialize)]
pub struct Crocoddyl {
    /// where the figures come from
    pub source: String,
    /// the backward pass of the benchmark LQR
    pub lqr_backward: Vec<LqrFigure>,
    /// one iteration of a solve
    pub per_iteration: Vec<SolveFigure>,
}

/// Every peer figure.
#[derive(Debug, Clone, Deserialize)]
pub struct Peers {
    /// HPIPM on BLASFEO
    pub hpipm: Hpipm,
    /// Crocoddyl
    pub crocoddyl: Crocoddyl,
}

impl Peers {
    /// The figures of `peers.json` (compiled in).
    pub fn load() -> Result<Self, BenchError> {
        serde_json::from_str(include_str!("../peers.json"))
            .map_err(|e| BenchError::Case(format!("peers.json: {e}")))
    }
    /// HPIPM's factorization + solve at `(nx, nu)`, if measured.
    pub fn hpipm(&self, nx: usize, nu: usize) -> Option<f64> {
        find(&self.hpipm.lqr, nx, nu)
    }
    /// Crocoddyl's backward pass at `(nx, nu)`, if measured.
    pub fn crocoddyl_backward(&self, nx: usize, nu: usize) -> Option<f64> {
        find(&self.crocoddyl.lqr_backward, nx, nu)
    }
    /// Crocoddyl's iteration on a solve case, if measured.
    pub fn crocoddyl_per_iteration(&self, case: &str) -> Option<f64> {
        self.crocoddyl
            .per_iteration
            .iter()
            .find(|f| f.case == case)
            .map(|f| f.seconds)
    }
}

fn find(figures: &[LqrFigure], nx: usize, nu: usize) -> Option<f64> {
    figures
        .iter()
        .find(|f| (f.nx, f.nu) == (nx, nu))
        .map(|f| f.seconds)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference: the figures of the issue that measured them (issue 18's HPIPM table, the
    // Crocoddyl figures of the performance issue), as they were in the code before.
    #[test]
    fn the_data_file_holds_the_measured_figures() {
        let p = Peers::load().unwrap();
        assert_eq!(p.hpipm(4, 1), Some(18.7e-6));
        assert_eq!(p.hpipm(100, 50), Some(8.3e-3));
        assert_eq!(p.hpipm(7, 7), None);
        assert_eq!(p.crocoddyl_backward(50, 25), Some(8.1e-3));
        assert_eq!(p.crocoddyl_per_iteration("tp4"), Some(35e-3));
        assert_eq!(p.crocoddyl_per_iteration("pendulum"), None);
        assert_eq!(p.hpipm.lqr.len(), 4);
        assert_eq!(p.crocoddyl.lqr_backward.len(), 4);
    }
}
