//! A continuous-time model written by the user with automatic derivatives only: a pendulum
//! with viscous friction and a motor lag, `xdot = g(x, u)` and the running cost written once
//! over `D: Scalar`, discretized by RK4 on substeps under a zero-order hold (exact Jacobians
//! and w-Hessians through the substeps, from dual numbers), swung up by DDP and then stabilized
//! by its feedback gains under state noise.
//!
//! State `[θ, θ̇, τ]` (angle from hanging down, rate, motor torque), control `u` (torque
//! command): `θ̈ = τ - b θ̇ - (g/l) sin θ`, `τ̇ = (u - τ)/T_m`. Running cost
//! `1/2 |x - (π, 0, 0)|² + 1/2 r u²`, terminal `q_f/2 |x_T - (π, 0, 0)|²`.
//!
//! Run with `cargo run --release --example swing_up`.

use stagewise::closed_loop::{simulate, FeedbackPolicy};
use stagewise::derivatives::Scalar;
use stagewise::model::{ContinuousDynamics, CostRule, Discretized, RunningCost, Scheme};
use stagewise::{solve, Method, Model, NoObserver, Problem};

struct LaggedPendulum {
    friction: f64,
    g_over_l: f64,
    motor_lag: f64,
}

impl ContinuousDynamics for LaggedPendulum {
    fn nx(&self) -> usize {
        3
    }
    fn nu(&self) -> usize {
        1
    }
    // only xdot: the Jacobians and w-Hessians default to automatic differentiation
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        out[0] = x[1];
        out[1] = x[2] - x[1] * self.friction - x[0].sin() * self.g_over_l;
        out[2] = (u[0] - x[2]) * (1.0 / self.motor_lag);
    }
}

struct UprightCost {
    r: f64,
    qf: f64,
}

impl UprightCost {
    fn error<D: Scalar>(x: &[D]) -> D {
        let e0 = x[0] - std::f64::consts::PI;
        e0 * e0 + x[1] * x[1] + x[2] * x[2]
    }
}

impl RunningCost for UprightCost {
    fn running<D: Scalar>(&self, _time: f64, x: &[D], u: &[D]) -> D {
        (Self::error(x) + u[0] * u[0] * self.r) * 0.5
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        Self::error(x) * (0.5 * self.qf)
    }
}

/// The distance from upright that counts as swung up (after the solve) and as stabilized
/// (after the noisy closed loop).
pub const GOAL_TOLERANCE: f64 = 1e-2;
pub const STABILIZED_TOLERANCE: f64 = 0.1;

pub fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ode = LaggedPendulum {
        friction: 0.1,
        g_over_l: 9.81,
        motor_lag: 0.05,
    };
    let cost = UprightCost { r: 0.1, qf: 1000.0 };
    // Δt = 0.05 with 5 RK4 substeps, T = 80 (4 s)
    let model = Discretized::new(ode, cost, 0.05, 5, Scheme::Rk4, CostRule::Substeps)?;
    let horizon = 80;
    let problem = Problem::new(model, vec![0.0; 3], horizon)?;
    let r = solve(
        &problem,
        Method::Ddp.options(),
        &vec![0.0; horizon],
        &mut NoObserver,
    )?;
    let upright = [std::f64::consts::PI, 0.0, 0.0];
    let last = &r.states[horizon * 3..];
    let miss = (0..3)
        .map(|i| (last[i] - upright[i]).abs())
        .fold(0.0, f64::max);
    println!(
        "swing-up (DDP): {} in {} iterations, J = {:.4}, x_T = [{:.4}, {:.4}, {:.4}]",
        r.status.name(),
        r.iterations,
        r.cost,
        last[0],
        last[1],
        last[2]
    );
    if !r.status.converged() || miss > GOAL_TOLERANCE {
        return Err("the swing-up did not reach upright".into());
    }
    // stabilization: the policy u = u* + K (x - x*) on the plant with seeded state noise
    let policy = FeedbackPolicy {
        states: &r.states,
        controls: &r.controls,
        gains: &r.feedback,
    };
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut noise = |_t: usize, w: &mut [f64]| {
        for v in w.iter_mut() {
            // uniform in [-0.005, 0.005] (xorshift)
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            *v = 0.01 * ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
        }
    };
    let mut ws = problem.model().workspace();
    let run = simulate(&problem, policy, &mut noise, &mut ws)?;
    let error = run.final_error(&upright);
    println!(
        "closed loop with noise: final distance from upright {error:.2e}, cost {:.4}",
        run.cost
    );
    if error > STABILIZED_TOLERANCE {
        return Err("the feedback did not stabilize the pendulum".into());
    }
    Ok(())
}
