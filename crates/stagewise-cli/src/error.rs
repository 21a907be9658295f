//! Errors of the command line; each is printed as `error: ...` with a non-zero exit code.

use thiserror::Error;

/// What went wrong in a command.
#[derive(Debug, Error)]
pub enum CliError {
    /// A problem name, parameter or start is wrong.
    #[error(transparent)]
    Param(#[from] stagewise_problems::ParamError),
    /// The model rejected an input.
    #[error(transparent)]
    Model(#[from] stagewise::ModelError),
    /// The solver rejected its options or start, or a model's derivatives (exit code 2).
    #[error(transparent)]
    Solver(#[from] stagewise::SolverError),
    /// A benchmark case failed (exit code 1) or its arguments are wrong (2).
    #[error(transparent)]
    Bench(#[from] stagewise_bench::BenchError),
    /// Writing the output failed.
    #[error("cannot write output: {0}")]
    Io(#[from] std::io::Error),
    /// A solve ended without converging (exit code 1); its result was printed.
    #[error("the solve ended without converging: {0}")]
    NotConverged(String),
    /// A check ran and failed (exit code 1).
    #[error("{0}")]
    CheckFailed(String),
    /// Any other invalid argument.
    #[error("{0}")]
    Usage(String),
}

impl CliError {
    /// 1 for a solve that did not converge or a failed check, 2 for bad input or any other
    /// error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::CheckFailed(_) | CliError::NotConverged(_) => 1,
            CliError::Bench(stagewise_bench::BenchError::Case(_)) => 1,
            _ => 2,
        }
    }
}
