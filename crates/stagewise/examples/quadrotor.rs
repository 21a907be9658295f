//! A planar quadrotor flown to a hover point: the continuous-time dynamics and one RK4 step
//! per control interval written once over `D: Scalar` in the `AdModel` style, automatic
//! derivatives, and thrust limits `0 <= u_i <= u_max` in the stage QP.
//!
//! State `[p_x, p_y, θ, ṗ_x, ṗ_y, θ̇]`, controls the two rotor thrusts `[u_1, u_2]`:
//! `p̈_x = -(u_1 + u_2) sin θ / m`, `p̈_y = (u_1 + u_2) cos θ / m - g`,
//! `θ̈ = l (u_1 - u_2) / J`. Running cost `Δt (1/2 |x - x_goal|²_Q + r/2 |u - u_hover|²)`,
//! terminal `q_f/2 |x_T - x_goal|²`.
//!
//! Run with `cargo run --release --example quadrotor`.

use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::{solve, Method, NoObserver, Problem};

struct Quadrotor {
    m: f64,
    l: f64,
    inertia: f64,
    g: f64,
    dt: f64,
    q: [f64; 6],
    r: f64,
    qf: f64,
    goal: [f64; 6],
}

impl Quadrotor {
    fn hover(&self) -> f64 {
        0.5 * self.m * self.g
    }
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let thrust = u[0] + u[1];
        out[0] = x[3];
        out[1] = x[4];
        out[2] = x[5];
        out[3] = -(thrust * x[2].sin()) * (1.0 / self.m);
        out[4] = thrust * x[2].cos() * (1.0 / self.m) - self.g;
        out[5] = (u[0] - u[1]) * (self.l / self.inertia);
    }
}

impl AdModel for Quadrotor {
    fn nx(&self) -> usize {
        6
    }
    fn nu(&self) -> usize {
        2
    }
    /// One classic RK4 step of `xdot` over `Δt` under a zero-order hold.
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        let h = self.dt;
        let zero = D::from(0.0);
        let (mut k1, mut k2, mut k3, mut k4, mut s) =
            ([zero; 6], [zero; 6], [zero; 6], [zero; 6], [zero; 6]);
        self.xdot(x, u, &mut k1);
        for i in 0..6 {
            s[i] = x[i] + k1[i] * (0.5 * h);
        }
        self.xdot(&s, u, &mut k2);
        for i in 0..6 {
            s[i] = x[i] + k2[i] * (0.5 * h);
        }
        self.xdot(&s, u, &mut k3);
        for i in 0..6 {
            s[i] = x[i] + k3[i] * h;
        }
        self.xdot(&s, u, &mut k4);
        for i in 0..6 {
            next[i] = x[i] + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * (h / 6.0);
        }
        let mut c = zero;
        for i in 0..6 {
            let e = x[i] - self.goal[i];
            c += e * e * (0.5 * self.q[i]);
        }
        for j in 0..2 {
            let e = u[j] - self.hover();
            c += e * e * (0.5 * self.r);
        }
        c * h
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        let mut c = D::from(0.0);
        for i in 0..6 {
            let e = x[i] - self.goal[i];
            c += e * e;
        }
        c * (0.5 * self.qf)
    }
}

/// The distance of the final state from the hover point that counts as reached.
pub const GOAL_TOLERANCE: f64 = 1e-2;

pub fn main() -> Result<(), Box<dyn std::error::Error>> {
    let quad = Quadrotor {
        m: 1.0,
        l: 0.25,
        inertia: 0.01,
        g: 9.81,
        dt: 0.05,
        q: [1.0, 1.0, 0.1, 0.1, 0.1, 0.1],
        r: 0.1,
        qf: 1000.0,
        goal: [1.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    };
    let (hover, u_max) = (quad.hover(), 1.25 * quad.hover());
    let horizon = 60;
    let problem = Problem::new(AutoDiff(quad), vec![0.0; 6], horizon)?
        .with_control_bounds(&[0.0, 0.0], &[u_max, u_max])?;
    // start: hover thrust (the quadrotor stays where it is)
    let u0 = vec![hover; 2 * horizon];
    let r = solve(&problem, Method::Ddp.options(), &u0, &mut NoObserver)?;
    let last = &r.states[horizon * 6..];
    let miss = (0..6)
        .map(|i| (last[i] - [1.0, 1.0, 0.0, 0.0, 0.0, 0.0][i]).abs())
        .fold(0.0, f64::max);
    let peak = r.controls.iter().fold(0.0f64, |a, u| a.max(*u));
    let clamped = r
        .controls
        .iter()
        .filter(|u| **u == u_max || **u == 0.0)
        .count();
    println!(
        "ddp: {} in {} iterations, J = {:.6}, x_T = [{:.4}, {:.4}, {:.4}, {:.4}, {:.4}, {:.4}] ({:.1e} from the goal)",
        r.status.name(),
        r.iterations,
        r.cost,
        last[0],
        last[1],
        last[2],
        last[3],
        last[4],
        last[5],
        miss
    );
    println!(
        "thrust: peak {peak:.3} of the limit {u_max:.3}, {clamped} of {} controls at a limit",
        2 * horizon
    );
    if !r.status.converged() || miss > GOAL_TOLERANCE || peak > u_max {
        return Err("the quadrotor did not reach its hover point within its limits".into());
    }
    Ok(())
}
