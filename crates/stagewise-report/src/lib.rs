//! `stagewise reproduce`: every table and figure of *A Sequential Quadratic Programming
//! Perspective on Optimal Control* (Abhijeet and Suman Chakravorty) regenerated into a report
//! with our numbers beside the paper's.
//!
//! [`reproduce`] runs the experiments of [`ITEMS`] (ids equal to the paper's labels) and writes,
//! into the output folder, per item: the tables as CSV, the raw data as JSON, each figure as
//! SVG and PNG (and its data as CSV); then `report.md` and a self-contained `report.html`.
//! Random starts and noise are seeded; two runs write identical files.

mod experiments;
pub mod item;
pub mod plot;
pub mod write;

pub use experiments::feedback::{optimum, success_rates, Optimum};
pub use experiments::mpc::{run_case, swing_up_target, MpcCase, MpcOutcome};
pub use item::{Item, Table};

use std::path::{Path, PathBuf};
use thiserror::Error;

/// What can go wrong while reproducing.
#[derive(Debug, Error)]
pub enum ReportError {
    /// An unknown id in `--only`.
    #[error("unknown item `{0}`; items: {1}")]
    UnknownItem(String, String),
    /// A problem could not be built.
    #[error(transparent)]
    Problem(#[from] stagewise_problems::ParamError),
    /// A solve could not run.
    #[error("{0}: {1}")]
    Solver(String, stagewise::SolverError),
    /// A simulation failed.
    #[error("{0}: {1}")]
    Model(String, stagewise::ModelError),
    /// Writing a file failed.
    #[error("cannot write {0}: {1}")]
    Io(PathBuf, std::io::Error),
    /// The output folder names a file.
    #[error("--out {0} is a file; name a folder for the report (it is created if missing)")]
    OutIsFile(PathBuf),
    /// Drawing a figure failed.
    #[error("cannot draw a figure: {0}")]
    Plot(String),
}

/// The items, in the paper's order; each comment names the experiment group that produces the
/// items below it (`experiments::run` takes the groups as ranges of this list).
pub const ITEMS: [&str; 21] = [
    // 0..3: tables
    "tab:iterations",
    "tab:iterations_to_optimal",
    "tab:test_problem_3_results_alt",
    // 3..4: quu
    "fig:Quu_pd",
    // 4..11: cooling
    "fig:cool_pendulum",
    "fig:cool_cartpole",
    "fig:cool_TP1",
    "fig:cool_TP2",
    "fig:correction_lr",
    "tab:cost_pred_DDP_pen",
    "tab:cost_pred_DDP",
    // 11..12: near_optimum
    "fig:DDP_fast",
    // 12..13: forward_pass
    "fig:alpha_comp_SN",
    // 13..16: feedback
    "fig:feedback_comp",
    "fig:cartpole_feedback_states",
    "fig:pendulum_feedback_states",
    // 16..17: convergence (beyond the paper)
    "tab:convergence",
    // 17..19: constrained problems (beyond the paper)
    "tab:constrained",
    "fig:constrained",
    // 19..21: model predictive control (beyond the paper)
    "tab:mpc",
    "fig:mpc_times",
];

/// What to reproduce and where.
#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    /// output folder (created if missing)
    pub out: PathBuf,
    /// only these ids (all if `None`)
    pub only: Option<Vec<String>>,
    /// fewer Monte Carlo runs and iterations (see the report header)
    pub quick: bool,
    /// the experiment groups one after another instead of in parallel (the same files but
    /// for the wall-clock times: tested)
    pub serial: bool,
}

/// Progress of a run: called from the experiments.
pub trait Progress: Sync {
    /// `total` steps will follow.
    fn start(&self, total: u64);
    /// A step is starting, described by `what`.
    fn step(&self, what: &str);
    /// The item `id` is finished (its group ran; the files are written at the end).
    fn item_done(&self, id: &str) {
        let _ = id;
    }
    /// Done.
    fn finish(&self);
}

/// No progress output.
pub struct Silent;
impl Progress for Silent {
    fn start(&self, _: u64) {}
    fn step(&self, _: &str) {}
    fn finish(&self) {}
}

/// Progress on stderr: a bar (indicatif) on a terminal, else one line per step, `[k/n] 12 s:
/// fig:Quu_pd`, and one per finished item, `40 s: fig:Quu_pd finished`, so that a run whose
/// output goes to a file or a CI log shows where it is.
pub struct Bar {
    bar: indicatif::ProgressBar,
    lines: Option<Lines>,
}

/// The line-per-step form: steps so far, of how many, since when.
struct Lines {
    done: std::sync::atomic::AtomicU64,
    total: std::sync::atomic::AtomicU64,
    since: std::time::Instant,
}

impl Bar {
    /// A new bar on stderr (lines when stderr is not a terminal).
    pub fn new() -> Self {
        use std::io::IsTerminal;
        let lines = (!std::io::stderr().is_terminal()).then(|| Lines {
            done: 0.into(),
            total: 0.into(),
            since: std::time::Instant::now(),
        });
        let b = indicatif::ProgressBar::new(0);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        Self { bar: b, lines }
    }
}

impl Default for Bar {
    fn default() -> Self {
        Self::new()
    }
}

impl Progress for Bar {
    fn start(&self, total: u64) {
        self.bar.set_length(total);
        if let Some(l) = &self.lines {
            l.total.store(total, std::sync::atomic::Ordering::Relaxed);
        }
    }
    fn step(&self, what: &str) {
        self.bar.set_message(what.to_string());
        self.bar.inc(1);
        if let Some(l) = &self.lines {
            let k = 1 + l.done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let n = l.total.load(std::sync::atomic::Ordering::Relaxed);
            let s = l.since.elapsed().as_secs();
            eprintln!("[{k}/{n}] {s} s: {what}");
        }
    }
    fn item_done(&self, id: &str) {
        if let Some(l) = &self.lines {
            eprintln!("{} s: {id} finished", l.since.elapsed().as_secs());
        }
    }
    fn finish(&self) {
        self.bar.finish_with_message("done");
        if let Some(l) = &self.lines {
            eprintln!("done in {} s", l.since.elapsed().as_secs());
        }
    }
}

/// Runs the requested items and writes the report; returns the items.
pub fn reproduce(
    opts: &ReproduceOptions,
    progress: &dyn Progress,
) -> Result<Vec<Item>, ReportError> {
    let wanted: Vec<&'static str> = match &opts.only {
        None => ITEMS.to_vec(),
        Some(ids) => {
            let mut v = Vec::new();
            for id in ids {
                let found = ITEMS
                    .iter()
                    .find(|i| **i == id.as_str())
                    .ok_or_else(|| ReportError::UnknownItem(id.clone(), ITEMS.join(", ")))?;
                v.push(*found);
            }
            v
        }
    };
    if opts.out.exists() && !opts.out.is_dir() {
        return Err(ReportError::OutIsFile(opts.out.clone()));
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| ReportError::Io(opts.out.clone(), e))?;
    write::sweep_stale(&opts.out)?;
    let ctx = experiments::Context {
        quick: opts.quick,
        progress,
        serial: opts.serial,
    };
    let items = experiments::run(&ctx, &wanted)?;
    let left = earlier_items(&opts.out, &wanted);
    write_all(&opts.out, &items, opts.quick, &left)?;
    progress.finish();
    Ok(items)
}

/// The items not in `wanted` whose files (`{slug}.json`) an earlier run left in `dir`: a
/// `--only` run writes its own items and a report of them, and leaves these as they were.
pub fn earlier_items(dir: &Path, wanted: &[&'static str]) -> Vec<&'static str> {
    ITEMS
        .iter()
        .filter(|id| !wanted.contains(id))
        .filter(|id| dir.join(format!("{}.json", id.replace(':', "_"))).is_file())
        .copied()
        .collect()
}

fn write_all(
    dir: &Path,
    items: &[Item],
    quick: bool,
    left: &[&'static str],
) -> Result<(), ReportError> {
    for item in items {
        write::write_item(dir, item)?;
    }
    let mut header = vec![
        "Regenerated by `stagewise reproduce`; every number below is computed by this run. Iteration counts are given two ways: `7 digits` is the first iterate whose cost agrees with the converged cost to 7 significant digits (|J_k - J*| <= 5e-7 |J*|, the precision the paper prints), `solver` is the count under stagewise's own stopping rule (converged: gradient <= 1e-7 max(1,|J|), confirmed by finite differences; or the status that ended it).".to_string(),
        "Random starts are standard-normal controls from ChaCha8 with the seed stated per item; noise is seeded per simulation.".to_string(),
    ];
    if !left.is_empty() {
        header.push(format!(
            "This report covers the items of this run only; files of earlier runs are left in this folder for: {}.",
            left.join(", ")
        ));
    }
    if quick {
        header.push("QUICK RUN (--quick): 100 instead of 1000 Monte Carlo runs per noise level, 20 instead of 100 closed-loop runs for the state bands, starts 1 and 3 only in tab:iterations and tab:iterations_to_optimal, one multistart seed, at most 30 SN iterations on TP-4, at most 15 (TP-1: 2) iterations for the cooling figures and 20 for fig:DDP_fast; the full run is `stagewise reproduce`.".to_string());
    }
    write::write_report(dir, items, &header)
}
