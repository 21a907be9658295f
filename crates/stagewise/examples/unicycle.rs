//! A new problem from scratch with the automatic source of derivatives only: a unicycle
//! driven to a goal, solved by DDP and by iLQR.
//!
//! The stage is written once, generically over the scalar `D`; `AutoDiff` turns it into a
//! `Differentiable` model (exact first and second derivatives, the `w·f_zz` contraction
//! included). The example checks those derivatives against finite differences, then solves.
//!
//! Run with `cargo run --release --example unicycle`.

use stagewise::derivatives::{check_derivatives, AdModel, AutoDiff, Scalar};
use stagewise::{solve, Method, NoObserver, Problem};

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

/// The distance of the final state from the goal that counts as reached.
pub const GOAL_TOLERANCE: f64 = 1e-2;

pub fn main() -> Result<(), Box<dyn std::error::Error>> {
    let goal = [1.0, 1.0, 0.0];
    let model = AutoDiff(Unicycle {
        dt: 0.1,
        r: [0.1, 0.1],
        qf: 1000.0,
        goal,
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
    println!(
        "automatic derivatives against finite differences: worst relative error {:.1e}",
        report.max()
    );
    if report.max() > 1e-5 {
        return Err(format!("derivative check failed: {:.1e}", report.max()).into());
    }

    // 2. solve from u = 0 with DDP and with iLQR
    let u0 = vec![0.0; problem.horizon() * problem.nu()];
    for method in [Method::Ddp, Method::Ilqr] {
        let r = solve(&problem, method.options(), &u0, &mut NoObserver)?;
        let last = &r.states[problem.horizon() * 3..];
        let miss = (0..3)
            .map(|i| (last[i] - goal[i]).abs())
            .fold(0.0, f64::max);
        println!(
            "{:5}: {} in {} iterations, J = {:.6}, x_T = [{:.4}, {:.4}, {:.4}] ({:.1e} from the goal)",
            method.name(),
            r.status.name(),
            r.iterations,
            r.cost,
            last[0],
            last[1],
            last[2],
            miss
        );
        if !r.status.converged() || miss > GOAL_TOLERANCE {
            return Err(format!("{}: did not reach the goal", method.name()).into());
        }
    }
    Ok(())
}
