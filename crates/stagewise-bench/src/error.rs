//! Errors of the benchmark suite.

use thiserror::Error;

/// What stopped a benchmark case.
#[derive(Debug, Error)]
pub enum BenchError {
    /// A problem name or parameter is wrong.
    #[error(transparent)]
    Param(#[from] stagewise_problems::ParamError),
    /// The model rejected an input.
    #[error(transparent)]
    Model(#[from] stagewise::ModelError),
    /// The solver rejected its options or start.
    #[error(transparent)]
    Solver(#[from] stagewise::SolverError),
    /// Writing the output failed.
    #[error("cannot write output: {0}")]
    Io(#[from] std::io::Error),
    /// A case did not run as the suite defines it (a sweep that stopped early, a failed KKT solve).
    #[error("{0}")]
    Case(String),
    /// A bad argument (unknown suite, zero threads).
    #[error("{0}")]
    Usage(String),
}
