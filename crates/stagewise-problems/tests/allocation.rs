//! No allocation in the iteration loop: after `Solver::new` has built the workspace, a whole
//! `solve` of a nonlinear problem allocates nothing, for every method. Counted by a global
//! allocator that counts the allocations of the current thread (with `threads = 1`; the
//! parallel stage evaluation runs inside rayon, whose scheduler may allocate).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
    static BYTES: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        let _ = BYTES.try_with(|c| c.set(c.get() + layout.size()));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        let _ = BYTES.try_with(|c| c.set(c.get() + new_size.saturating_sub(layout.size())));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

fn bytes_allocated() -> usize {
    BYTES.with(|c| c.get())
}

/// The built-in problem `name` with the parameters `set` (as the CLI's `--set k=v`).
fn build(name: &str, set: &[(&str, &str)]) -> Builtin {
    let set: Vec<(String, String)> = set
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Builtin::build(name, &set).unwrap()
}

use stagewise::constrained::augmented::{AlParams, Augmented};
use stagewise::constrained::{BoundsTreatment, Multipliers};
use stagewise::derivatives::AdModel;
use stagewise::{Differentiable, Method, NoObserver, Problem, Solver};
use stagewise_problems::{Builtin, Visitor};

/// Allocations during one solve (and its iterations): with `.1`, after one solve of the same
/// problem in this thread (faer's product kernels allocate their packing buffer once per
/// thread, on first use: one allocation, which the classical stage meets beyond the
/// fixed-size kernels' sizes).
struct CountSolve(Method, bool);

impl Visitor for CountSolve {
    type Output = (usize, usize);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(
        self,
        p: &Problem<M>,
    ) -> (usize, usize) {
        let mut o = self.0.options();
        o.stopping.max_iterations = 15;
        // serial stage evaluation: rayon's scheduler (threads > 1) may allocate
        o.threads = Some(1);
        let u0 = vec![0.1; p.horizon() * p.nu()];
        if p.constraints().is_some() {
            // the inner solve of the augmented Lagrangian, on the augmented model
            let mult = Multipliers::for_problem(p);
            let params = AlParams::new(mult, 10.0);
            let aug = Augmented::new(p, &params, BoundsTreatment::AugmentedLagrangian);
            let q = Problem::new(aug, p.x0().to_vec(), p.horizon()).unwrap();
            let mut solver = Solver::new(&q, o, &u0).unwrap();
            let before = allocations();
            solver.solve(&mut NoObserver).unwrap();
            return (allocations() - before, solver.trace().len());
        }
        if self.1 {
            Solver::new(p, o, &u0)
                .unwrap()
                .solve(&mut NoObserver)
                .unwrap();
        }
        let mut solver = Solver::new(p, o, &u0).unwrap();
        let before = allocations();
        solver.solve(&mut NoObserver).unwrap();
        let during = allocations() - before;
        (during, solver.trace().len())
    }
}

#[test]
fn no_allocation_in_the_iteration_loop() {
    let cases: [(&str, &[(&str, &str)]); 7] = [
        ("pendulum", &[]),
        // control limits in the stage QP, active
        ("pendulum", &[("u_max", "2")]),
        ("cartpole", &[("T", "20"), ("u_max", "5")]),
        // general constraints (automatic Jacobians) in the augmented cost
        ("unicycle-obstacles", &[]),
        ("cartpole", &[("T", "20")]),
        ("tp4", &[("n", "12"), ("m", "4"), ("T", "15")]),
        // beyond the fixed-size kernels: the square-root stage and its classical fallback
        ("tp4", &[("n", "20"), ("m", "5"), ("T", "15")]),
    ];
    for (name, set) in cases {
        let warm = set.contains(&("n", "20"));
        let b = build(name, set);
        for m in Method::ALL {
            let (n, iterations) = b.visit(CountSolve(m, warm));
            assert!(
                iterations >= 2,
                "{name} {m:?}: only {iterations} iterations ran"
            );
            assert_eq!(
                n, 0,
                "{name} {m:?}: {n} allocations in {iterations} iterations"
            );
        }
    }
}

struct Ticks(Method);

impl Visitor for Ticks {
    type Output = (usize, usize);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(
        self,
        p: &Problem<M>,
    ) -> (usize, usize) {
        use stagewise::engine::reuse::{RtiStep, ShiftTail, WarmStart};
        let mut o = self.0.options();
        o.threads = Some(1);
        o.stopping.max_iterations = 20;
        let u0 = vec![0.1; p.horizon() * p.nu()];
        let mut solver = Solver::new(p, o, &u0).unwrap();
        solver.solve(&mut NoObserver).unwrap();
        let mut x = vec![0.0; p.nx()];
        let (lo, hi) = (vec![-25.0; p.nu()], vec![25.0; p.nu()]);
        let (mut xs, mut us) = (solver.states().to_vec(), solver.controls().to_vec());
        let before = allocations();
        let mut iterations = 0;
        for tick in 0..100 {
            // the predicted next state, slightly perturbed, as the measurement; every warm
            // start rule, both tails, full solves and real-time iterations
            x.copy_from_slice(&solver.states()[p.nx()..2 * p.nx()]);
            x[0] += 1e-3 * (tick % 5) as f64;
            let tail = if tick % 2 == 0 {
                ShiftTail::RepeatLast
            } else {
                ShiftTail::LastGain
            };
            let warm = [WarmStart::OpenLoop, WarmStart::Feedback, WarmStart::Gap][tick % 3];
            solver.set_warm_start(warm).unwrap();
            solver.shift(tail).unwrap();
            solver.set_initial_state(&x).unwrap();
            if p.bounds().is_some() {
                solver
                    .set_control_bounds(p.horizon() - 1, &lo, &hi)
                    .unwrap();
            }
            if tick % 10 == 9 {
                // multiple shooting: states off the dynamics
                xs.copy_from_slice(solver.states());
                us.copy_from_slice(solver.controls());
                for (k, v) in xs.iter_mut().enumerate() {
                    *v += 1e-3 * (k % 3) as f64;
                }
                solver.set_trajectory(&xs, &us).unwrap();
            }
            if tick % 4 == 3 {
                solver
                    .solve_rti(RtiStep::LineSearch, &mut NoObserver)
                    .unwrap();
            } else {
                solver.set_budget(Some(3), None).unwrap();
                solver.set_gradient_check(tick % 2 == 0);
                solver.solve(&mut NoObserver).unwrap();
            }
            iterations += solver.trace().len();
        }
        (allocations() - before, iterations)
    }
}

#[test]
fn no_allocation_in_model_predictive_control_ticks() {
    for (name, set) in [("pendulum", &[][..]), ("cartpole", &[("u_max", "20")][..])] {
        let b = build(name, set);
        for m in Method::ALL {
            let (n, iterations) = b.visit(Ticks(m));
            assert!(
                iterations >= 100,
                "{name} {m:?}: {iterations} iterations in 100 ticks"
            );
            assert_eq!(n, 0, "{name} {m:?}: {n} allocations in 100 ticks");
        }
    }
}

/// The augmented-Lagrangian outer loop through `stagewise::solve`: the allocations counted
/// at every inner iteration's record, and the outer iterations told apart by the inner
/// iteration counter starting again at 0.
struct CountOuter(Method, BoundsTreatment);

impl Visitor for CountOuter {
    /// (allocations from the last record of the first outer iteration to the return,
    /// outer iterations, records)
    type Output = (usize, usize, usize);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(
        self,
        p: &Problem<M>,
    ) -> (usize, usize, usize) {
        let mut o = self.0.options();
        o.threads = Some(1);
        o.stopping.max_iterations = 40;
        o.constraints.max_outer_iterations = 6;
        o.constraints.bounds = self.1;
        let u0 = vec![0.1; p.horizon() * p.nu()];
        // (inner iteration, allocations so far) at every record, in a buffer reserved
        // beforehand so that the observer allocates nothing itself
        let mut seen: Vec<(usize, usize)> = Vec::with_capacity(10_000);
        let mut observer = |r: &stagewise::IterationRecord| {
            if seen.len() < seen.capacity() {
                seen.push((r.iteration, allocations()));
            }
            std::ops::ControlFlow::Continue(())
        };
        let result = stagewise::solve(p, o, &u0, &mut observer);
        let end = allocations();
        let result = result.unwrap();
        let outer = result.outer_iterations();
        // the first record of the second outer iteration; the one before it is the first
        // outer iteration's last
        let second = seen
            .iter()
            .enumerate()
            .skip(1)
            .find(|(_, (iteration, _))| *iteration == 0)
            .map(|(k, _)| k);
        let Some(second) = second else {
            return (0, outer, seen.len());
        };
        (end - seen[second - 1].1, outer, seen.len())
    }
}

/// A built-in problem, its parameters and where its control limits go.
type OuterCase = (
    &'static str,
    &'static [(&'static str, &'static str)],
    BoundsTreatment,
);

#[test]
fn no_allocation_in_the_outer_loop_after_its_first_iteration() {
    let cases: [OuterCase; 4] = [
        // inequalities (the obstacles), automatic Jacobians
        ("unicycle-obstacles", &[], BoundsTreatment::StageQp),
        // terminal equalities and control limits in the stage QP
        ("pendulum-reach", &[], BoundsTreatment::StageQp),
        // control limits in the augmented Lagrangian
        (
            "pendulum",
            &[("u_max", "4")],
            BoundsTreatment::AugmentedLagrangian,
        ),
        (
            "cartpole",
            &[("T", "20"), ("u_max", "20")],
            BoundsTreatment::AugmentedLagrangian,
        ),
    ];
    for (name, set, bounds) in cases {
        let b = build(name, set);
        for m in Method::ALL {
            let (n, outer, records) = b.visit(CountOuter(m, bounds));
            assert!(
                outer >= 2,
                "{name} {m:?}: only {outer} outer iterations ran ({records} records)"
            );
            assert_eq!(
                n, 0,
                "{name} {m:?}: {n} allocations after the first of {outer} outer iterations"
            );
        }
    }
}

/// Bytes `Solver::new` allocates (DDP with the square-root stage and without the fixed-size
/// kernels, which would take the square-root stage's place and its gains' factor columns: the
/// largest configuration), and the solver's memory estimate.
struct NewBytes;

impl Visitor for NewBytes {
    type Output = (usize, u128);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> (usize, u128) {
        let mut o = Method::Ddp.options();
        o.threads = Some(1);
        o.square_root = true;
        o.fixed_size_kernels = false;
        let u0 = vec![0.1; p.horizon() * p.nu()];
        let before = bytes_allocated();
        let solver = Solver::new(p, o, &u0).unwrap();
        let counted = bytes_allocated() - before;
        drop(solver);
        let estimate = stagewise::engine::memory_estimate(p.nx(), p.nu(), p.horizon());
        (counted, estimate)
    }
}

/// The memory estimate `Solver::new` checks against the available memory is the sum of the
/// sizes its constructors allocate by, for every buffer that grows with the horizon: counted
/// at two horizons of one size, the estimate grows as the allocation does (to the buffers of
/// the configuration it assumes and the counted one lacks: none here, DDP with the
/// square-root stage is the largest), and what it leaves out (the model's workspaces, the
/// stage scratch) does not grow with the horizon.
#[test]
fn the_memory_estimate_grows_as_the_solver_allocates() {
    let cases: [(&str, [(&str, &str); 2]); 3] = [
        ("tp4", [("n", "20"), ("m", "5")]),
        ("tp4", [("n", "60"), ("m", "20")]),
        ("lqr", [("nx", "12"), ("nu", "4")]),
    ];
    for (name, set) in cases {
        let mut at = Vec::new();
        for horizon in ["20", "60"] {
            let set: Vec<(&str, &str)> = set.iter().copied().chain([("T", horizon)]).collect();
            at.push(build(name, &set).visit(NewBytes));
        }
        let counted = (at[1].0 - at[0].0) as f64;
        let estimate = (at[1].1 - at[0].1) as f64;
        eprintln!("{name} {set:?}: T 20 -> 60 adds {counted} bytes, the estimate {estimate}; at T = 60 {} against {}", at[1].0, at[1].1);
        assert!(
            (counted - estimate).abs() <= 1e-3 * counted,
            "{name} {set:?}: 40 more stages allocate {counted} bytes, the estimate adds {estimate}"
        );
    }
}

/// Allocations of one interior-point solve of at most `.1` iterations (its setup and result
/// included) and the iterations it ran.
struct CountIpm(Method, usize);

impl Visitor for CountIpm {
    type Output = (usize, usize);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(
        self,
        p: &Problem<M>,
    ) -> (usize, usize) {
        let mut o = self.0.options();
        o.threads = Some(1);
        o.constraints.bounds = BoundsTreatment::InteriorPoint;
        o.constraints.ipm.max_iterations = self.1;
        // the finite-difference check of a converged solve builds a solver once, at the end
        // (pendulum-reach, SN, converges within 30 iterations)
        o.stopping.check_gradient = false;
        let u0 = vec![0.1; p.horizon() * p.nu()];
        let before = allocations();
        let sol = stagewise::constrained::ipm::solve(p, &o, &u0, &mut NoObserver).unwrap();
        (allocations() - before, sol.result.iterations)
    }
}

/// Issue 26: the interior-point iteration allocates nothing: a solve of 30 iterations makes
/// exactly as many allocations as one of 10 (its setup and its result), with equality rows
/// (the generalized recursion's SVDs, at every stage where terminal rows are carried), state
/// and control rows, the second-order correction and the restoration phase.
#[test]
fn no_allocation_per_interior_point_iteration() {
    let cases: [(&str, &[(&str, &str)]); 5] = [
        ("unicycle-obstacles", &[]),
        ("pendulum", &[("u_max", "4")]),
        ("pendulum-reach", &[]),
        ("cartpole-swingup", &[]),
        ("unicycle-min-time", &[]),
    ];
    for (name, set) in cases {
        let b = build(name, set);
        for m in Method::ALL {
            let (short, k1) = b.visit(CountIpm(m, 10));
            let (long, k2) = b.visit(CountIpm(m, 30));
            assert!(k1 == 10 && k2 > k1, "{name} {m:?}: {k1}, {k2} iterations");
            assert_eq!(
                long, short,
                "{name} {m:?}: {short} allocations in {k1} iterations, {long} in {k2}"
            );
        }
    }
}

/// Allocations of 40 warm-started interior-point ticks (shift, a measured state off the
/// plan, at most 5 iterations) after the initial solve, and the iterations they ran.
struct IpmTicks(Method);

impl Visitor for IpmTicks {
    type Output = (usize, usize);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(
        self,
        p: &Problem<M>,
    ) -> (usize, usize) {
        let mut o = self.0.options();
        o.threads = Some(1);
        o.constraints.bounds = BoundsTreatment::InteriorPoint;
        let u0 = vec![0.1; p.horizon() * p.nu()];
        let mut s = stagewise::constrained::ipm::IpmSolver::new(p, &o, &u0).unwrap();
        s.solve(&mut NoObserver).unwrap();
        s.set_budget(5);
        let nx = p.nx();
        let mut x = vec![0.0; nx];
        let before = allocations();
        let mut iterations = 0;
        for tick in 0..40 {
            x.copy_from_slice(&s.states()[nx..2 * nx]);
            x[0] += 1e-3 * (tick % 5) as f64;
            s.shift().unwrap();
            s.set_initial_state(&x).unwrap();
            s.solve(&mut NoObserver).unwrap();
            iterations += s.last_solve().1;
        }
        (allocations() - before, iterations)
    }
}

#[test]
fn no_allocation_in_interior_point_mpc_ticks() {
    let cases: [(&str, &[(&str, &str)]); 3] = [
        ("unicycle-obstacles", &[]),
        ("pendulum", &[("u_max", "4")]),
        ("cartpole-swingup", &[]),
    ];
    for (name, set) in cases {
        let b = build(name, set);
        for m in Method::ALL {
            let (n, iterations) = b.visit(IpmTicks(m));
            assert!(
                iterations >= 40,
                "{name} {m:?}: only {iterations} iterations ran"
            );
            assert_eq!(
                n, 0,
                "{name} {m:?}: {n} allocations in {iterations} iterations"
            );
        }
    }
}
