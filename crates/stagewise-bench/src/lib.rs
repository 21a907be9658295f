//! The benchmark suite behind `stagewise bench`: a fixed suite of timings, each case repeated (median and spread), with
//! the core's dgemm peak measured in the same run so that the backward pass is also reported
//! as GFLOP/s and as a fraction of that peak, beside the peers' figures (HPIPM, Crocoddyl) of `peers.json`.
//!
//! Suites: `quick` (what the tests run: small sizes, few repetitions), `full` (default).
//!
//! The peak is measured before each LQR size and once after them, and the largest
//! measurement is the one the fractions are taken against: on a shared machine a single
//! measurement taken during a busy moment read as low as 48 GFLOP/s against 66 in the next
//! run, and made the same backward pass look like 86% of peak instead of 65%.
//!
//! The scaling cases start from u = 0, as the suite defines, except where that rollout is not
//! finite: the benchmark LQR's A has |eigenvalues| > 1 and its cost overflows at T = 100000.
//! There the iteration starts from a stabilizing feedback rollout ([`feedback_start`]; the
//! time per iteration of a linear-quadratic problem does not depend on the iterate), and the
//! output says so.
//!
//! The LQR rows give the backward pass against Crocoddyl's backward pass (the figures
//! are backward-only), and also the whole iteration (derivatives, backward and forward pass,
//! timed together in each run) against the same figure: the stricter comparison.
//!
//! Each LQR size is also timed "in cache": the same sweep over T = 2 stages, whose data
//! (derivatives, value functions, gains: about 1 MB at 100x50) stays in the core's L2. At
//! T = 100 every stage's derivatives (260 KB at 100x50) come from L3 or memory instead; the
//! difference between the two per-stage times is that traffic, which the sweep cannot hide
//! behind its products (they are faer's, and a software prefetch burst only moves the wait).

//! Layout: `stats.rs` (timings, flop models, the peak), `cases.rs` (the cases and one
//! function per section), `report.rs` (the serialized records), `print.rs` (the tables),
//! `peers.rs` (the peers' figures, read from `peers.json`).

#![warn(missing_docs)]

mod cases;
mod error;
pub mod peers;
mod print;
mod report;
pub mod stats;

pub use error::BenchError;
use report::Report;
pub use stats::{backward_flops, square_root_flops, Timing};
use std::io::Write;

/// Runs the suite `quick` or `full` and writes its tables (or, with `json`, one JSON object)
/// to `out`; `threads` is the thread count of the parallel cases (default: all cores).
pub fn run(
    out: &mut dyn Write,
    suite: &str,
    json: bool,
    threads: Option<usize>,
) -> Result<(), BenchError> {
    let quick = match suite {
        "quick" => true,
        "full" => false,
        s => {
            return Err(BenchError::Usage(format!(
                "unknown suite `{s}`; suites: quick, full"
            )))
        }
    };
    if threads == Some(0) {
        return Err(BenchError::Usage("--threads must be at least 1".into()));
    }
    let peers = peers::Peers::load()?;
    let (phases, peak) = cases::lqr_phases(quick, &peers)?;
    let report = Report {
        suite: suite.into(),
        peak,
        phases,
        solves: cases::solve_cases(quick, &peers)?,
        scaling: cases::scaling_cases(quick)?,
        threads: cases::thread_cases(quick, threads)?,
        limits: cases::limit_cases(quick)?,
        hpipm_source: peers
            .hpipm_for(stagewise::linalg::kernels::isa().name())
            .map_or_else(
                || "no HPIPM figures for this instruction set".into(),
                |h| h.source.clone(),
            ),
    };
    if json {
        serde_json::to_writer_pretty(&mut *out, &report).map_err(std::io::Error::from)?;
        writeln!(out)?;
        return Ok(());
    }
    print::print_report(out, &report)?;
    Ok(())
}
