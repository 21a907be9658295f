//! One module per subcommand.

mod bench;
mod check;
mod mpc;
mod problems;
mod reproduce;
mod solve;

use crate::cli::{Cli, Command};
use crate::error::CliError;
use std::io::Write;

/// Runs a parsed command, writing its output to `out`.
pub fn run(cli: Cli, out: &mut dyn Write) -> Result<(), CliError> {
    let output = &mut *out;
    match cli.command {
        Command::Problems => problems::run(out),
        Command::CheckDerivatives {
            problem,
            set,
            stages,
            random,
            seed,
            tol,
        } => check::run(out, &problem, &set, stages, random, seed, tol),
        Command::Bench {
            suite,
            json,
            threads,
        } => bench::run(output, &suite, json, threads),
        Command::Reproduce {
            out,
            only,
            quick,
            serial,
        } => reproduce::run(out, only, (quick, serial), output),
        Command::Solve(args) => solve::run(output, &args),
        Command::Mpc(args) => mpc::run(output, &args),
    }
}
