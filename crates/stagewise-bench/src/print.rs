//! The printed report: one aligned table per section.

use crate::cases::Start;
use crate::report::Report;
use crate::BenchError;
use std::io::Write;

fn us(s: f64) -> String {
    if s < 1e-3 {
        format!("{:.1} us", s * 1e6)
    } else if s < 1.0 {
        format!("{:.2} ms", s * 1e3)
    } else {
        format!("{s:.2} s")
    }
}

/// Prints `rows` (the first is the header) as a table: each column as wide as its widest cell,
/// the first left-aligned, the others right-aligned, two spaces apart.
fn aligned(out: &mut dyn Write, rows: &[Vec<String>]) -> Result<(), BenchError> {
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(0);
    let width: Vec<usize> = (0..cols)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    for r in rows {
        let mut line = String::from(" ");
        for (c, cell) in r.iter().enumerate() {
            let pad = width[c] - cell.chars().count();
            line.push(' ');
            if c == 0 {
                line.push_str(cell);
                line.push_str(&" ".repeat(pad));
            } else {
                line.push(' ');
                line.push_str(&" ".repeat(pad));
                line.push_str(cell);
            }
        }
        writeln!(out, "{}", line.trim_end())?;
    }
    Ok(())
}

/// The whole report, section by section.
pub(crate) fn print_report(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    print_peak(out, r)?;
    print_lqr(out, r)?;
    print_solves(out, r)?;
    print_scaling(out, r)?;
    print_threads(out, r)?;
    print_limits(out, r)?;
    Ok(())
}

/// The suite and the dgemm peak.
fn print_peak(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    writeln!(
        out,
        "stagewise bench --suite {} (one thread unless stated)",
        r.suite
    )?;
    writeln!(
        out,
        "dgemm peak ({}x{}, the better of faer {:.1} and stagewise's kernel [{}] {:.1}): {:.1} GFLOP/s, the largest of {} measurements through the run ({})",
        r.peak.size,
        r.peak.size,
        r.peak.faer_gflops,
        r.peak.kernel_isa,
        r.peak.kernel_gflops,
        r.peak.gflops,
        r.peak.measurements.len(),
        r.peak
            .measurements
            .iter()
            .map(|g| format!("{g:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    writeln!(
        out,
        "stagewise's kernel [{}] at smaller sizes: {}",
        r.peak.kernel_isa,
        r.peak
            .kernel_sizes
            .iter()
            .map(|(n, g)| format!("{n}x{n} {g:.1} GFLOP/s"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    Ok(())
}

/// The LQR tables: phases, against HPIPM, rates.
fn print_lqr(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    writeln!(
        out,
        "\nLQR, one iteration at u = 0: times (median over runs, [min, max] for the backward pass; \
         general stage: the backward pass without the fixed-size kernels, and the kernels' speed-up):"
    )?;
    let mut times = vec![vec![
        "case".to_string(),
        "derivatives".into(),
        "backward [min, max]".into(),
        "general stage".into(),
        "forward".into(),
        "iteration".into(),
    ]];
    for p in &r.phases {
        times.push(vec![
            p.case.clone(),
            us(p.derivatives.median),
            format!(
                "{} [{}, {}]",
                us(p.backward.median),
                us(p.backward.min),
                us(p.backward.max)
            ),
            match (p.general_backward, p.kernel_speedup) {
                (Some(g), Some(x)) => format!("{} ({x:.2}x)", us(g.median)),
                _ => "-".into(),
            },
            us(p.forward.median),
            us(p.iteration.median),
        ]);
    }
    aligned(out, &times)?;
    writeln!(
        out,
        "\nLQR, backward + forward pass against HPIPM's factorization + solve ({}); GFLOP/s of \
         the backward pass by the classical and by the square-root flop count, and the stages it \
         ran in square-root form:",
        r.hpipm_source
    )?;
    let mut hp = vec![vec![
        "case".to_string(),
        "backward".into(),
        "backward + forward".into(),
        "HPIPM".into(),
        "HPIPM / ours".into(),
        "GFLOP/s classical".into(),
        "GFLOP/s square-root".into(),
        "square-root stages".into(),
    ]];
    for p in &r.phases {
        hp.push(vec![
            p.case.clone(),
            us(p.backward.median),
            us(p.backward_forward),
            p.hpipm.map_or("-".into(), us),
            p.hpipm_ratio.map_or("-".into(), |x| format!("{x:.2}x")),
            format!("{:.1}", p.backward_gflops),
            format!("{:.1}", p.backward_gflops_square_root),
            format!("{}/{}", p.square_root_stages, p.horizon),
        ]);
    }
    aligned(out, &hp)?;
    writeln!(
        out,
        "\nLQR, the backward pass against the peak and Crocoddyl (in cache: the same sweep over T = 2 \
         stages, best and slowest of 3 solver instances; speed-up: Crocoddyl's backward pass over \
         ours, and over our whole iteration; 1-step: iLQR lands on the Riccati solution in one \
         iteration):"
    )?;
    let mut rates = vec![vec![
        "case".to_string(),
        "GFLOP/s".into(),
        "of peak".into(),
        "in cache [us/stage] (of peak)".into(),
        "slowest [us/stage]".into(),
        "Crocoddyl backward".into(),
        "speed-up".into(),
        "speed-up (iteration)".into(),
        "1-step".into(),
    ]];
    for p in &r.phases {
        rates.push(vec![
            p.case.clone(),
            format!("{:.1}", p.backward_gflops),
            format!("{:.0}%", 100.0 * p.fraction_of_peak),
            format!(
                "{:.2} ({:.0}%)",
                p.in_cache_backward_per_stage * 1e6,
                100.0 * p.in_cache_fraction_of_peak
            ),
            format!(
                "{:.2}",
                p.in_cache_instances_per_stage
                    .iter()
                    .copied()
                    .fold(0.0, f64::max)
                    * 1e6
            ),
            p.crocoddyl_backward.map_or("-".into(), us),
            p.speedup_vs_crocoddyl
                .map_or("-".into(), |x| format!("{x:.2}x")),
            p.iteration_speedup_vs_crocoddyl
                .map_or("-".into(), |x| format!("{x:.2}x")),
            p.converged_in_one_iteration
                .map_or("-", |b| if b { "yes" } else { "NO" })
                .into(),
        ]);
    }
    aligned(out, &rates)?;
    Ok(())
}

/// The solves.
fn print_solves(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    writeln!(out, "\nSolves from start 1 (robust defaults):")?;
    for s in &r.solves {
        writeln!(
            out,
            "  {:<10} {:<5} {:>11}/iteration  {:>4} iterations  {:>10} total ({} the gradient check)  {}{}",
            s.case,
            s.method,
            us(s.per_iteration),
            s.iterations,
            us(s.to_convergence),
            us(s.gradient_check),
            if s.converged {
                "converged"
            } else {
                "not converged"
            },
            s.crocoddyl_per_iteration.map_or(String::new(), |c| format!(
                "  (Crocoddyl {}/iteration)",
                us(c)
            ))
        )?;
    }
    Ok(())
}

/// The scaling over horizons.
fn print_scaling(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    writeln!(
        out,
        "\nScaling in T (one iLQR iteration; sparse KKT step for the LQR):"
    )?;
    for s in &r.scaling {
        let (Some(it), Some(st)) = (s.riccati_per_iteration, s.riccati_per_stage) else {
            writeln!(
                out,
                "  {:<10} T={:<7} not measurable: the rollouts of u = 0 and of the feedback start overflow",
                s.case, s.horizon
            )?;
            continue;
        };
        let mut note = s.kkt_step.map_or(String::new(), |k| {
            format!("KKT step {} ({:.1}x the Riccati iteration)", us(k), k / it)
        });
        if s.start == Some(Start::Feedback) {
            note.push_str("(from u_t = K x_t: the rollout of u = 0 overflows)");
        }
        writeln!(
            out,
            "  {:<10} T={:<7} {:>11}/iteration  {:>9}/stage  {note}",
            s.case,
            s.horizon,
            us(it),
            us(st)
        )?;
    }
    Ok(())
}

/// The thread cases.
fn print_threads(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    writeln!(
        out,
        "\nParallel derivatives (derivatives alone, then one whole iLQR iteration; default: what the solver chooses with Options::threads = None):"
    )?;
    for t in &r.threads {
        writeln!(
            out,
            "  {:<10} 1 thread {:>10}  {} threads {:>10}  speed-up {:.2}x   iteration {:>10} vs {:>10}  speed-up {:.2}x   default: {}",
            t.case,
            us(t.derivatives_1_thread),
            t.threads,
            us(t.derivatives_n_threads),
            t.speedup,
            us(t.iteration_1_thread),
            us(t.iteration_n_threads),
            t.iteration_speedup,
            if t.default_parallel { "all cores" } else { "1 thread" }
        )?;
    }
    Ok(())
}

/// The control-limit cases.
fn print_limits(out: &mut dyn Write, r: &Report) -> Result<(), BenchError> {
    writeln!(
        out,
        "\nControl limits in the stage QP (at the limited optimum, best of interleaved runs; without limits / with them):"
    )?;
    for l in &r.limits {
        writeln!(
            out,
            "  {:<20} {:<5} {:>3} controls clamped   iteration {:>10} / {:>10} ({:.2}x)   backward pass {:>10} / {:>10} ({:.2}x)",
            l.case,
            l.method,
            l.clamped,
            us(l.iteration_unlimited),
            us(l.iteration_limited),
            l.iteration_ratio,
            us(l.backward_unlimited),
            us(l.backward_limited),
            l.backward_ratio
        )?;
    }
    Ok(())
}
