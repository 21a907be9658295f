//! A new problem from scratch with the automatic source of derivatives only: a unicycle
//! driving to a goal.
//!
//! The stage is written once, generically over the scalar `D`; `AutoDiff` turns it into a
//! `Differentiable` model (exact first and second derivatives, the `w·f_zz` contraction
//! included). The example checks those derivatives against finite differences and evaluates a
//! rollout.
//!
//! Run with `cargo run --example unicycle`.

use stagewise::derivatives::{check_derivatives, AdModel, AutoDiff, Scalar};
use stagewise::Problem;

/// State `[p_x, p_y, θ]`, control `[v, ω]`, explicit Euler with step `dt`.
/// Cost: `dt/2 (r_v v² + r_ω ω²)` per stage, terminal `q_f/2 ||x - goal||²`.
struct Unicycle {
    dt: f64,
    r: [f64; 2],
    qf: f64,
    goal: [f64; 3],
}

impl AdModel for Unicycle {
    fn nx(&self) -> usize {
        3
    }
    fn nu(&self) -> usize {
        2
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + u[0] * x[2].cos() * self.dt;
        next[1] = x[1] + u[0] * x[2].sin() * self.dt;
        next[2] = x[2] + u[1] * self.dt;
        (u[0] * u[0] * self.r[0] + u[1] * u[1] * self.r[1]) * (0.5 * self.dt)
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        let mut c = D::from(0.0);
        for i in 0..3 {
            let e = x[i] - self.goal[i];
            c += e * e;
        }
        c * (0.5 * self.qf)
    }
}

pub fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = AutoDiff(Unicycle {
        dt: 0.1,
        r: [0.1, 0.1],
        qf: 100.0,
        goal: [1.0, 1.0, 0.0],
    });
    let problem = Problem::new(model, vec![0.0, 0.0, 0.0], 40)?;

    // 1. derivatives against central finite differences, at a curved point
    let report = check_derivatives(
        problem.model(),
        0,
        &[0.3, -0.2, 0.7],
        &[1.2, -0.4],
        &[1.0, -2.0, 0.5],
    )?;
    println!("worst relative error per block (AD vs finite differences):");
    for (block, err) in report.blocks() {
        println!("  {block:7} {err:.1e}");
    }
    if report.max() > 1e-5 {
        return Err(format!("derivative check failed: {:.1e}", report.max()).into());
    }

    // 2. a rollout: drive forward while turning left, then straight
    let controls: Vec<f64> = (0..problem.horizon())
        .flat_map(|t| if t < 10 { [1.0, 1.5] } else { [1.0, 0.0] })
        .collect();
    let rollout = problem.rollout(&controls)?;
    let last = &rollout.states[problem.horizon() * 3..];
    println!(
        "rollout: cost J = {:.4}, x_T = [{:.3}, {:.3}, {:.3}]",
        rollout.cost, last[0], last[1], last[2]
    );
    Ok(())
}
