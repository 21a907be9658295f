//! `stagewise check-derivatives`: the problem's hand-written derivatives against automatic
//! differentiation and central finite differences.

use crate::error::CliError;
use rand::{Rng, SeedableRng};
use stagewise::derivatives::{
    check_constraint_jacobians, check_derivatives, compare_derivatives, AdModel, AutoDiff,
    DerivativeReport,
};
use stagewise::model::At;
use stagewise::{Differentiable, Problem};
use stagewise_problems::{params::parse_overrides, Builtin, Visitor};
use std::io::Write;

struct Checker {
    stages: usize,
    random: usize,
    seed: u64,
}

/// Points checked, the model's blocks against AD and FD, and the constraint Jacobians
/// against FD (`None` without general constraints).
type Outcome = Result<(usize, DerivativeReport, DerivativeReport, Option<f64>), CliError>;

impl Visitor for Checker {
    type Output = Outcome;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Outcome {
        let (nx, nu, horizon) = (p.nx(), p.nu(), p.horizon());
        let nominal = p.rollout(&vec![0.0; horizon * nu])?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let mut points = Vec::new();
        let k = self.stages.min(horizon);
        for i in 0..k {
            let t = if k > 1 {
                i * (horizon - 1) / (k - 1)
            } else {
                0
            };
            points.push((
                t,
                nominal.states[t * nx..(t + 1) * nx].to_vec(),
                vec![0.0; nu],
            ));
        }
        for _ in 0..self.random {
            let t = rng.random_range(0..horizon);
            let x = (0..nx).map(|_| rng.random_range(-1.0..1.0)).collect();
            let u = (0..nu).map(|_| rng.random_range(-1.0..1.0)).collect();
            points.push((t, x, u));
        }
        let ad_model = AutoDiff(p.model().clone());
        let (mut ad, mut fd) = (DerivativeReport::default(), DerivativeReport::default());
        for (t, x, u) in &points {
            let w: Vec<f64> = (0..nx).map(|_| rng.random_range(-1.0..1.0)).collect();
            ad = ad.worst(&compare_derivatives(p.model(), &ad_model, *t, x, u, &w));
            fd = fd.worst(&check_derivatives(p.model(), *t, x, u, &w)?);
        }
        // constraint Jacobians at the same points (and the terminal stage at each point's x)
        let constraints = p.constraints().map(|set| {
            points
                .iter()
                .flat_map(|(t, x, u)| {
                    [
                        check_constraint_jacobians(set.constraints(), At::Stage(*t), x, u, nu),
                        check_constraint_jacobians(set.constraints(), At::Terminal, x, &[], nu),
                    ]
                })
                .fold(0.0, f64::max)
        });
        Ok((points.len(), ad, fd, constraints))
    }
}

pub fn run(
    out: &mut dyn Write,
    problem: &str,
    set: &[String],
    stages: usize,
    random: usize,
    seed: u64,
    tol: f64,
) -> Result<(), CliError> {
    if !(tol.is_finite() && tol > 0.0) {
        return Err(CliError::Usage(format!(
            "--tol must be a positive number, got {tol}"
        )));
    }
    if stages + random == 0 {
        return Err(CliError::Usage(
            "--stages and --random are both 0: nothing to check".into(),
        ));
    }
    let b = Builtin::build(problem, &parse_overrides(set)?)?;
    let (points, ad, fd, constraints) = b.visit(Checker {
        stages,
        random,
        seed,
    })?;
    writeln!(
        out,
        "{}: nx={}, nu={}, T={}; {points} points ({} of the start-1 rollout, {random} random)",
        b.name(),
        b.nx(),
        b.nu(),
        b.horizon(),
        points - random
    )?;
    writeln!(out, "worst relative error of the hand-written derivatives")?;
    writeln!(out, "  {:<8} {:>12} {:>12}", "block", "vs AD", "vs FD")?;
    for ((name, a), (_, f)) in ad.blocks().iter().zip(fd.blocks().iter()) {
        writeln!(out, "  {name:<8} {a:>12.2e} {f:>12.2e}")?;
    }
    if let Some(c) = constraints {
        writeln!(out, "  {:<8} {:>12} {c:>12.2e}", "h_z, g_z", "")?;
    }
    let fd_worst = fd.max().max(constraints.unwrap_or(0.0));
    if fd_worst > tol {
        return Err(CliError::CheckFailed(format!(
            "derivative check failed: worst finite-difference error {fd_worst:.2e} > tol {tol:.0e}"
        )));
    }
    writeln!(
        out,
        "ok: every block within {tol:.0e} of finite differences"
    )?;
    Ok(())
}
