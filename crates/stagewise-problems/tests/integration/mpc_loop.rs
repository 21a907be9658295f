//! Issue 16, the closed loop: model predictive control on the pendulum and the cart-pole
//! (`closed_loop::simulate_mpc`) with seeded Gaussian noise. References: the success
//! criterion of the paper's feedback experiments (`||x_T - x_target|| < 0.1`), the open-loop
//! optimum (noise-free, a shrinking horizon reproduces it), and the plant's own cost.

use stagewise::closed_loop::{simulate_mpc, MpcHorizon, MpcMode, MpcRun, MpcSettings};
use stagewise::constrained::ipm;
use stagewise::engine::reuse::{RtiStep, WarmStart};
use stagewise::{BoundsTreatment, Differentiable, Method, NoObserver, Problem, Solver, Status};
use stagewise_problems::{Builtin, Visitor};

/// Standard normal samples (xorshift64* and Box-Muller), seeded.
struct Normal(u64);
impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn sample(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

struct Loop {
    settings: MpcSettings,
    sigma: f64,
    seed: u64,
    plant: Builtin,
}

impl Visitor for Loop {
    type Output = MpcRun;
    fn visit<M: Differentiable + Clone + 'static>(self, p: &Problem<M>) -> MpcRun {
        let plant = self.plant.problem::<M>().unwrap();
        let mut rng = Normal(self.seed);
        let u0 = vec![0.0; p.horizon() * p.nu()];
        simulate_mpc(
            p,
            Method::Ddp.options(),
            &u0,
            plant.model(),
            &self.settings,
            |_, w| w.iter_mut().for_each(|v| *v = self.sigma * rng.sample()),
            |_, _| {},
        )
        .unwrap()
    }
}

fn run(name: &str, settings: MpcSettings, sigma: f64, seed: u64) -> MpcRun {
    let b = Builtin::build(name, &[]).unwrap();
    let steps = settings.steps.max(b.horizon()).to_string();
    let plant = Builtin::build(name, &[("T".into(), steps)]).unwrap();
    b.visit(Loop {
        settings,
        sigma,
        seed,
        plant,
    })
}

// RTI (one sweep and one step per tick) swings the pendulum up and keeps it upright under
// the noise sigma = 0.01 for 50 steps past the task (the seeded run).
#[test]
fn real_time_iterations_keep_the_pendulum_upright_under_noise() {
    let settings = MpcSettings {
        steps: 100,
        ..MpcSettings::new(MpcMode::RealTime(RtiStep::LineSearch))
    };
    for seed in [7, 8] {
        let r = run("pendulum", settings, 0.01, seed);
        assert_eq!(r.ticks.len(), 100);
        assert!(r.ticks.iter().skip(1).all(|t| t.iterations == 1));
        let worst = (60..=100)
            .map(|k| (r.states[2 * k] - std::f64::consts::PI).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.2, "seed {seed}: |theta - pi| up to {worst}");
        assert!(
            r.succeeded(&[std::f64::consts::PI, 0.0], 0.1),
            "seed {seed}"
        );
    }
}

// Without noise a shrinking horizon (the stages left of the task) replays the open-loop
// optimum: every tick converges in no iteration, the closed loop's cost is J*.
#[test]
fn a_noise_free_shrinking_horizon_replays_the_open_loop_optimum() {
    for name in ["pendulum", "cartpole"] {
        let b = Builtin::build(name, &[]).unwrap();
        struct Star;
        impl Visitor for Star {
            type Output = (f64, Vec<f64>);
            fn visit<M: Differentiable + Clone + 'static>(self, p: &Problem<M>) -> (f64, Vec<f64>) {
                let u0 = vec![0.0; p.horizon() * p.nu()];
                let mut s = Solver::new(p, Method::Ddp.options(), &u0).unwrap();
                assert_eq!(s.solve(&mut NoObserver).unwrap(), Status::Converged);
                (s.cost(), s.controls().to_vec())
            }
        }
        let (j, u) = b.visit(Star);
        let settings = MpcSettings {
            horizon: MpcHorizon::Shrinking,
            ..MpcSettings::new(MpcMode::Iterations(10))
        };
        let r = run(name, settings, 0.0, 1);
        assert_eq!(r.ticks.len(), b.horizon());
        assert!(r.ticks.iter().all(|t| t.status.converged()), "{name}");
        let d = r
            .controls
            .iter()
            .zip(&u)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            d < 1e-6 * u.iter().fold(1.0f64, |m, v| m.max(v.abs())),
            "{name}: {d:e}"
        );
        assert!(
            (r.cost - j).abs() < 1e-8 * j,
            "{name}: {} against J* = {j}",
            r.cost
        );
    }
}

// Warm starts are counted: the gap rule needs fewer iterations over a noisy closed loop than
// cold starts from zero controls, and the same seed gives the same run.
#[test]
fn warm_started_ticks_need_fewer_iterations_than_cold_ones() {
    for name in ["pendulum", "cartpole"] {
        let warm = MpcSettings {
            horizon: MpcHorizon::Shrinking,
            ..MpcSettings::new(MpcMode::Iterations(50))
        };
        let cold = MpcSettings {
            warm_start: false,
            ..warm
        };
        let (w, c) = (run(name, warm, 0.01, 3), run(name, cold, 0.01, 3));
        let count = |r: &MpcRun| r.ticks.iter().map(|t| t.iterations).sum::<usize>();
        assert!(
            2 * count(&w) < count(&c),
            "{name}: warm {} against cold {} iterations",
            count(&w),
            count(&c)
        );
        let again = run(name, warm, 0.01, 3);
        assert_eq!(again.states, w.states, "{name}: seeded");
        let feedback = MpcSettings {
            warm: WarmStart::Feedback,
            horizon: MpcHorizon::Receding,
            ..warm
        };
        // the feedback rule over a receding horizon runs too (100 steps)
        let r = run(name, feedback, 0.01, 3);
        assert_eq!(r.ticks.len(), 100);
        eprintln!(
            "{name}: warm {} cold {} feedback {}",
            count(&w),
            count(&c),
            count(&r)
        );
    }
}

/// The interior-point closed loop on `unicycle-obstacles` (noise-free, the plant the
/// controller's model), `steps` ticks of at most `budget` iterations.
struct IpmLoop(Method, usize, usize);

impl Visitor for IpmLoop {
    type Output = MpcRun;
    fn visit<M: Differentiable + Clone + 'static>(self, p: &Problem<M>) -> MpcRun {
        let IpmLoop(method, steps, budget) = self;
        let mut o = method.options();
        o.constraints.bounds = BoundsTreatment::InteriorPoint;
        let settings = MpcSettings {
            steps,
            ..MpcSettings::new(MpcMode::Iterations(budget))
        };
        let u0 = vec![0.0; p.horizon() * p.nu()];
        simulate_mpc(p, o, &u0, p.model(), &settings, |_, _| {}, |_, _| {}).unwrap()
    }
}

/// Ticks of the [`IpmSolver`] (shift, a measured state off the plan, a warm-started solve)
/// against cold interior-point solves of the same horizon from the tick's controls (fresh
/// slacks, multipliers and barrier): `(warm cost, cold cost)` per tick.
struct WarmAgainstCold(Method);

impl Visitor for WarmAgainstCold {
    type Output = Vec<(f64, f64)>;
    fn visit<M: Differentiable + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut o = self.0.options();
        o.constraints.bounds = BoundsTreatment::InteriorPoint;
        let u0 = vec![0.0; p.horizon() * p.nu()];
        let mut s = ipm::IpmSolver::new(p, &o, &u0).unwrap();
        assert_eq!(s.solve(&mut NoObserver).unwrap(), Status::Converged);
        s.set_budget(50);
        let mut pairs = Vec::new();
        for k in 0..8 {
            let mut x = s.states()[3..6].to_vec();
            x[1] += 0.01 * (k % 3) as f64 - 0.01;
            s.shift().unwrap();
            s.set_initial_state(&x).unwrap();
            assert_eq!(
                s.solve(&mut NoObserver).unwrap(),
                Status::Converged,
                "tick {k}"
            );
            let q = p.clone().with_initial_state(&x).unwrap();
            let cold = ipm::solve(&q, &o, s.controls(), &mut NoObserver).unwrap();
            assert_eq!(
                cold.result.status,
                Status::Converged,
                "cold solve at tick {k}"
            );
            pairs.push((s.cost(), cold.result.cost));
        }
        pairs
    }
}

#[test]
fn interior_point_ticks_keep_the_constraints() {
    let b = Builtin::build("unicycle-obstacles", &[]).unwrap();
    for method in [Method::Sqp, Method::Ddp] {
        // a budget of 40 iterations a tick (DDP's hardest tick takes 16, SQP's 17)
        let run = b.visit(IpmLoop(method, 20, 40));
        let who = method.name();
        for (k, t) in run.ticks.iter().enumerate() {
            assert_eq!(t.status, Status::Converged, "{who}: tick {k}");
        }
        // warm-started ticks from the shifted solution need a fraction of the cold solve's
        // 121 (SQP) and 131 (DDP) iterations: 10.4 and 11.1 a tick here
        let its: usize = run.ticks[1..].iter().map(|t| t.iterations).sum();
        assert!(its <= 25 * (run.ticks.len() - 1), "{who}: {its} iterations");
        // the plant (noise-free, the plan's first step) keeps out of both obstacles
        for x in run.states.chunks(3) {
            for (c, r) in [((1.0, 0.2), 0.4), ((2.0, -0.2), 0.4)] {
                let d = ((x[0] - c.0).powi(2) + (x[1] - c.1).powi(2)).sqrt();
                assert!(
                    d >= r - 1e-8,
                    "{who}: the plant at {x:?} is inside an obstacle"
                );
            }
        }
    }
}

#[test]
fn warm_started_interior_point_ticks_reach_the_points_cold_solves_reach() {
    let b = Builtin::build("unicycle-obstacles", &[]).unwrap();
    for method in [Method::Sqp, Method::Ddp] {
        for (warm, cold) in b.visit(WarmAgainstCold(method)) {
            let who = method.name();
            assert!(
                (warm - cold).abs() <= 1e-7 * cold.abs(),
                "{who}: {warm} against {cold}"
            );
        }
    }
}
