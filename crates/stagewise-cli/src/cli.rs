//! Command-line arguments.

use clap::{Args, Parser, Subcommand};

/// A count flag's value: a whole number, 0 or more (negative numbers reach this check, which
/// names the domain, instead of clap's advice to pass them after `--`).
fn count(s: &str) -> Result<usize, String> {
    s.trim()
        .parse::<usize>()
        .map_err(|_| format!("expected a whole number, 0 or more; got {s}"))
}

/// A tolerance's, a limit's or a step's value: a finite number greater than 0.
fn positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("expected a finite number greater than 0; got {s}")),
    }
}

/// A standard deviation's value: a finite number, 0 or more.
fn non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("expected a finite number, 0 or more; got {s}")),
    }
}

/// Trajectory optimization: iLQR, DDP, Stagewise Newton and Newton-SQP as one Riccati engine.
///
/// Exit codes: 0 success (for `solve`: converged); 1 a solve that ended without converging
/// (its result is printed all the same) or a failed check; 2 bad input or any other error.
#[derive(Debug, Parser)]
#[command(name = "stagewise", version, about, long_about)]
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
        #[arg(long, default_value_t = 5, value_parser = count, allow_hyphen_values = true)]
        stages: usize,
        /// Random points (x, u uniform in [-1, 1]) to check besides.
        #[arg(long, default_value_t = 3, value_parser = count, allow_hyphen_values = true)]
        random: usize,
        /// Seed of the random points and weights.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Fail (exit code 1) when a block's finite-difference error exceeds this.
        #[arg(long, default_value_t = 1e-4, value_parser = positive, allow_hyphen_values = true)]
        tol: f64,
    },
    /// Solve a problem with one of the paper's methods.
    Solve(Box<SolveArgs>),
    /// Run model predictive control in closed loop on a built-in problem: every control step
    /// the horizon moves, the solver restarts warm from the measured state, the first control
    /// is applied to the plant (exit code 1 if a swing-up misses its target).
    Mpc(Box<MpcArgs>),
    /// Time the fixed benchmark suite (LQR phases vs the dgemm peak, solves, scaling, threads).
    Bench {
        /// quick (small, for the tests) or full.
        #[arg(long, default_value = "full")]
        suite: String,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Threads for the parallel-derivatives case (default: all cores).
        #[arg(long, value_parser = count, allow_hyphen_values = true)]
        threads: Option<usize>,
    },
    /// Regenerate every table and figure of the paper into a report.
    Reproduce {
        /// Output folder.
        #[arg(long, default_value = "results")]
        out: std::path::PathBuf,
        /// Only these items (the paper's labels, comma-separated), e.g. `tab:iterations,fig:Quu_pd`.
        #[arg(long, value_delimiter = ',')]
        only: Option<Vec<String>>,
        /// Fewer Monte Carlo runs and iterations (about 37 s here; the full run about 2.5 minutes).
        #[arg(long)]
        quick: bool,
        /// Run the experiment groups one after another (in parallel by default; the same
        /// files but for the wall-clock times).
        #[arg(long)]
        serial: bool,
    },
}

/// The arguments of `solve`.
#[derive(Debug, Args)]
pub struct SolveArgs {
    /// Problem name (see `stagewise problems`).
    pub problem: String,
    /// ilqr, ddp, sn, mixed, sqp or hybrid.
    #[arg(long, default_value = "ilqr")]
    pub method: String,
    /// Numbered starting point (1 is u = 0).
    #[arg(long, conflicts_with = "random_start", value_parser = count, allow_hyphen_values = true)]
    pub start: Option<usize>,
    /// Seeded standard-normal random start.
    #[arg(long, value_name = "SEED")]
    pub random_start: Option<u64>,
    /// Override a problem parameter, e.g. `--set n=20 --set T=10`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Iteration limit.
    #[arg(long, value_parser = count, allow_hyphen_values = true)]
    pub max_iter: Option<usize>,
    /// Converged when the largest |entry| of the gradient dJ/du is at most this times max(1, min(|J|, |J_0|)), J_0 the starting cost (default 1e-7).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    pub grad_tol: Option<f64>,
    /// The cost's relative rounding level and the smallest measurable relative cost change (default 1e-12).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    pub tol: Option<f64>,
    /// Wall-clock limit in seconds.
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    pub time_limit: Option<f64>,
    /// none, shift (shift-if-indefinite), eigen-shift or lm (Levenberg-Marquardt, the default).
    #[arg(long)]
    pub regularization: Option<String>,
    /// The paper's line search: reduce a while actual/predicted < 0, no decrease required.
    #[arg(long)]
    pub paper_line_search: bool,
    /// Start each line search at the last accepted step size (the paper's cooling).
    #[arg(long)]
    pub keep_alpha: bool,
    /// Step computation: riccati (default) or kkt (sparse KKT solve; sqp and sn only).
    #[arg(long, default_value = "riccati")]
    pub step: String,
    /// Add the table of every iteration after the summary.
    #[arg(long)]
    pub verbose: bool,
    /// Print one JSON object instead of a table (with the feedforward, the feedback gains and
    /// the costate at the returned iterate).
    #[arg(long)]
    pub json: bool,
    /// Leave the timings out of `--json`, so that its bytes are the same across runs and
    /// thread counts.
    #[arg(long)]
    pub no_timings: bool,
    /// Record the smallest eigenvalue of Q_uu every iteration (the trace's
    /// `min_quu_eigenvalue`, the verbose table's `min eig Quu`). A diagnostic: it costs an
    /// eigendecomposition per stage and takes the stages off the fixed-size and square-root
    /// kernels, so the solve runs slower than the library's default (without it the column
    /// is NaN).
    #[arg(long)]
    pub quu_eigenvalues: bool,
    /// Threads for the per-stage derivatives (default: all cores if the first evaluation, timed
    /// on one thread, shows they pay off, else one; results are identical).
    #[arg(long, value_parser = count, allow_hyphen_values = true)]
    pub threads: Option<usize>,
    /// auto (the default): control limits alone in the stage QP; general constraints by the
    /// interior-point method for ddp, sn, mixed and sqp and by the augmented Lagrangian for
    /// ilqr and hybrid. Or: control limits in the stage QP with general constraints by the
    /// augmented Lagrangian (box), everything in the augmented Lagrangian (al), everything in
    /// the primal-dual interior-point method (ipm).
    #[arg(long, default_value = "auto")]
    pub constraints: String,
    /// --constraints ipm: the KKT error to reach (primal infeasibility, scaled dual
    /// infeasibility, scaled complementarity; default 1e-8).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    pub ipm_tol: Option<f64>,
    /// --constraints ipm: the barrier parameter's update, monotone (Fiacco-McCormick, the
    /// default) or adaptive (the LOQO rule).
    #[arg(long, default_value = "monotone")]
    pub barrier: String,
    /// Constrained problems: converged when the largest violation is at most this (default 1e-6).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    pub violation_tol: Option<f64>,
    /// Constrained problems: and the Lagrangian's gradient at most this times max(1, |J|) (default 1e-6).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    pub stationarity_tol: Option<f64>,
    /// Constrained problems: the limit on augmented-Lagrangian outer iterations (default 50).
    #[arg(long, value_parser = count, allow_hyphen_values = true)]
    pub max_outer: Option<usize>,
}

/// The arguments of `mpc`.
#[derive(Debug, Args)]
pub struct MpcArgs {
    /// Problem name (see `stagewise problems`).
    pub problem: String,
    /// Override a parameter of the controller and the plant, e.g. `--set u_max=4`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Override a parameter of the plant only (a model mismatch), e.g. `--plant-set m=1.1`.
    #[arg(long = "plant-set", value_name = "KEY=VALUE")]
    pub plant_set: Vec<String>,
    /// The controller's horizon N (default: the problem's T).
    #[arg(long, value_parser = count, allow_hyphen_values = true)]
    pub horizon: Option<usize>,
    /// Control steps to simulate (default: the problem's T, the paper's task).
    #[arg(long, value_parser = count, allow_hyphen_values = true)]
    pub steps: Option<usize>,
    /// ilqr, ddp, sn, mixed, sqp or hybrid.
    #[arg(long, default_value = "ddp")]
    pub method: String,
    /// Iteration limit of each tick's solve.
    #[arg(long, default_value_t = 10, conflicts_with = "rti", value_parser = count, allow_hyphen_values = true)]
    pub max_iter: usize,
    /// One real-time iteration per tick (acados' SQP-RTI): one sweep, one forward pass.
    #[arg(long)]
    pub rti: bool,
    /// With --rti: a fixed step size instead of the line search.
    #[arg(long, value_name = "A", value_parser = positive, allow_hyphen_values = true)]
    pub rti_step: Option<f64>,
    /// Wall-clock budget of each tick's solve in milliseconds.
    #[arg(long, value_name = "B", value_parser = positive, allow_hyphen_values = true)]
    pub budget_ms: Option<f64>,
    /// Standard deviation of the Gaussian state noise added after every step.
    #[arg(long, default_value_t = 0.0, value_name = "SIGMA", value_parser = non_negative, allow_hyphen_values = true)]
    pub noise: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1, value_name = "S")]
    pub seed: u64,
    /// Shrinking horizon: each tick plans to the task's end (the stages k..T left), as the
    /// paper's feedback policies do; runs T steps (default: receding, N stages ahead).
    #[arg(long)]
    pub shrinking: bool,
    /// Cold start every tick (the initial controls) instead of the shifted last solution.
    #[arg(long)]
    pub cold: bool,
    /// How the warm start meets the measured state: gap (keep the states, the initial gap
    /// closes in the first step; multiple shooting), feedback (roll out with the last gains)
    /// or open-loop (roll out the controls).
    #[arg(long, default_value = "gap")]
    pub warm: String,
    /// Control limits in the stage QP (box) or every constraint in the primal-dual
    /// interior-point method (ipm; receding horizon, warm-started ticks). Default (auto): ipm
    /// for a problem with general constraints, else box.
    #[arg(long)]
    pub constraints: Option<String>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}
