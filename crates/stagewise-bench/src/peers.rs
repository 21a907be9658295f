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

/// HPIPM's figures on one machine type.
#[derive(Debug, Clone, Deserialize)]
pub struct Hpipm {
    /// the kernels' instruction set on that machine type (`avx512`, `avx2`): the figures
    /// the bench compares with are those of the instance it runs
    pub isa: String,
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
    /// HPIPM on BLASFEO, one entry per machine type
    pub hpipm: Vec<Hpipm>,
    /// Crocoddyl
    pub crocoddyl: Crocoddyl,
}

impl Peers {
    /// The figures of `peers.json` (compiled in).
    pub fn load() -> Result<Self, BenchError> {
        serde_json::from_str(include_str!("../peers.json"))
            .map_err(|e| BenchError::Case(format!("peers.json: {e}")))
    }
    /// HPIPM's figures measured on the machine type whose kernels are `isa` (`avx512`,
    /// `avx2`), if any.
    pub fn hpipm_for(&self, isa: &str) -> Option<&Hpipm> {
        self.hpipm.iter().find(|h| h.isa == isa)
    }
    /// HPIPM's factorization + solve at `(nx, nu)` on the machine type of the kernels this
    /// process runs ([`stagewise::linalg::kernels::isa`]), if measured.
    pub fn hpipm(&self, nx: usize, nu: usize) -> Option<f64> {
        let isa = stagewise::linalg::kernels::isa().name();
        find(&self.hpipm_for(isa)?.lqr, nx, nu)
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

    // Reference: the figures of the issue that measured them (issue 18's HPIPM table on
    // AVX-512, issue 27's on AVX2, the Crocoddyl figures of the performance issue).
    #[test]
    fn the_data_file_holds_the_measured_figures() {
        let p = Peers::load().unwrap();
        let find_at = |isa, nx, nu| find(&p.hpipm_for(isa).unwrap().lqr, nx, nu);
        assert_eq!(find_at("avx512", 4, 1), Some(18.7e-6));
        assert_eq!(find_at("avx512", 100, 50), Some(8.3e-3));
        assert_eq!(find_at("avx2", 12, 4), Some(90.8e-6));
        assert_eq!(find_at("avx2", 7, 7), None);
        assert!(p.hpipm_for("baseline").is_none());
        let here = stagewise::linalg::kernels::isa().name();
        assert_eq!(
            p.hpipm(50, 25),
            p.hpipm_for(here).map(|h| find(&h.lqr, 50, 25).unwrap())
        );
        assert_eq!(p.crocoddyl_backward(50, 25), Some(8.1e-3));
        assert_eq!(p.crocoddyl_per_iteration("tp4"), Some(35e-3));
        assert_eq!(p.crocoddyl_per_iteration("pendulum"), None);
        assert!(p.hpipm.iter().all(|h| h.lqr.len() == 4));
        assert_eq!(p.crocoddyl.lqr_backward.len(), 4);
    }
}
