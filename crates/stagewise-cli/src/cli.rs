//! Command-line arguments.

use clap::{Parser, Subcommand};

/// Trajectory optimization: iLQR, DDP, Stagewise Newton and Newton-SQP as one Riccati engine.
#[derive(Debug, Parser)]
#[command(name = "stagewise", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// List the built-in problems with their parameters and defaults.
    Problems,
    /// Check a problem's derivatives against automatic differentiation and finite differences.
    CheckDerivatives {
        /// Problem name (see `stagewise problems`).
        problem: String,
        /// Override a parameter, e.g. `--set n=20 --set T=10`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Stages of the nominal rollout of start 1 to check (evenly spaced).
        #[arg(long, default_value_t = 5)]
        stages: usize,
        /// Random points (x, u uniform in [-1, 1]) to check besides.
        #[arg(long, default_value_t = 3)]
        random: usize,
        /// Seed of the random points and weights.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Fail (exit code 1) when a block's finite-difference error exceeds this.
        #[arg(long, default_value_t = 1e-4)]
        tol: f64,
    },
}
