//! `stagewise reproduce`: the paper's tables and figures into a report.

use crate::error::CliError;
use stagewise_report::{reproduce, Bar, ReproduceOptions};
use std::io::Write;
use std::path::PathBuf;

pub fn run(
    out_dir: PathBuf,
    only: Option<Vec<String>>,
    (quick, serial): (bool, bool),
    out: &mut dyn Write,
) -> Result<(), CliError> {
    let opts = ReproduceOptions {
        out: out_dir.clone(),
        only,
        quick,
        serial,
    };
    let started = std::time::Instant::now();
    // SIGINT/SIGTERM: remove the temporary files in flight, then exit (130, as a shell does)
    let _ = ctrlc::set_handler(|| {
        stagewise_report::write::remove_temporaries();
        std::process::exit(130);
    });
    let wanted: Vec<&'static str> = match &opts.only {
        None => stagewise_report::ITEMS.to_vec(),
        Some(ids) => stagewise_report::ITEMS
            .iter()
            .filter(|i| ids.iter().any(|id| id == *i))
            .copied()
            .collect(),
    };
    let left = stagewise_report::earlier_items(&out_dir, &wanted);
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
    if !left.is_empty() {
        writeln!(
            out,
            "left the files of earlier runs for {} items not in this report: {}",
            left.len(),
            left.join(", ")
        )?;
    }
    Ok(())
}
