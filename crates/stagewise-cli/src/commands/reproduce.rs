//! `stagewise reproduce`: the paper's tables and figures into a report.

use crate::error::CliError;
use stagewise_report::{reproduce, Bar, ReproduceOptions};
use std::io::Write;
use std::path::PathBuf;

pub fn run(
    out_dir: PathBuf,
    only: Option<Vec<String>>,
    quick: bool,
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let opts = ReproduceOptions {
        out: out_dir.clone(),
        only,
        quick,
    };
    let started = std::time::Instant::now();
    let items = reproduce(&opts, &Bar::new()).map_err(|e| CliError::Usage(e.to_string()))?;
    for item in &items {
        writeln!(out, "{:<32} {}", item.id, item.agreement)?;
    }
    writeln!(
        out,
        "wrote {} items, report.md and report.html to {} in {:.1} s",
        items.len(),
        out_dir.display(),
        started.elapsed().as_secs_f64()
    )?;
    Ok(())
}
