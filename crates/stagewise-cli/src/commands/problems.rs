//! `stagewise problems`: the built-in problems, their parameters and defaults.

use crate::error::CliError;
use stagewise_problems::{ParamKind, PROBLEMS};
use std::io::Write;

pub fn run(out: &mut dyn Write) -> Result<(), CliError> {
    for p in PROBLEMS {
        writeln!(out, "{}: {}", p.name, p.summary)?;
        if !p.constraints.is_empty() {
            writeln!(out, "  constraints: {}", p.constraints)?;
        }
        writeln!(
            out,
            "  starts: 1..={} (1 is u = 0), or a seeded random start",
            p.numbered_starts
        )?;
        for s in p.params {
            let kind = match s.kind {
                ParamKind::Real => "real".to_string(),
                ParamKind::Int => "int".to_string(),
                ParamKind::Limit => "none|real>0".to_string(),
                ParamKind::Choice(c) => c.join("|"),
            };
            writeln!(
                out,
                "  {:<10} = {:<8} {:<16} {}",
                s.key, s.default, kind, s.doc
            )?;
        }
        writeln!(out)?;
    }
    Ok(())
}
