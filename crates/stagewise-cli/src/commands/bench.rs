//! `stagewise bench`: the suite of `stagewise-bench`, printed as tables or one JSON object.

use crate::error::CliError;
use std::io::Write;

pub fn run(
    out: &mut dyn Write,
    suite: &str,
    json: bool,
    threads: Option<usize>,
) -> Result<(), CliError> {
    stagewise_bench::run(out, suite, json, threads).map_err(CliError::from)
}
