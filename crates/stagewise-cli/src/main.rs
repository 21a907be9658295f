//! The `stagewise` command line: a thin `main` around [`commands::run`], which returns a `Result`.

mod cli;
mod commands;
mod error;

use clap::Parser;
use std::io::Write;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match commands::run(args, &mut out) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // a full or closed stderr must not turn the exit code into a panic's
            let prefix = match e {
                error::CliError::NotConverged(_) => "note",
                _ => "error",
            };
            let _ = writeln!(std::io::stderr(), "{prefix}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
