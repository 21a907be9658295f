"""The Python bindings against independent references: the Rust CLI's own result (the
`stagewise` binary, `solve --json --no-timings`), a pendulum written here in Python against the
built-in one, and the sweep example run with one and two worker processes.

Run by .ci/run after `pip install ./crates/stagewise-py` in a fresh virtual environment; the
CLI binary is `target/release/stagewise` of the workspace (or $STAGEWISE_CLI).
"""

import json
import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import stagewise

ROOT = pathlib.Path(__file__).resolve().parents[3]
CLI = os.environ.get("STAGEWISE_CLI", str(ROOT / "target" / "release" / "stagewise"))
EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"

# every built-in problem; Test Problem 1 with 100 substeps per step instead of 1000 (the Rust
# convergence test does the same to stay fast)
PROBLEMS = [
    (p["name"], {"dt": "1e-4"} if p["name"] == "tp1" else {})
    for p in stagewise.problems()
]


def cli_solve(name, method, params):
    args = [CLI, "solve", name, "--method", method, "--json", "--no-timings"]
    for k, v in params.items():
        args += ["--set", f"{k}={v}"]
    out = subprocess.run(args, capture_output=True, text=True)
    assert out.returncode in (0, 1), out.stderr
    return json.loads(out.stdout)


@pytest.mark.parametrize("name,params", PROBLEMS, ids=[p[0] for p in PROBLEMS])
def test_every_builtin_problem_and_method_equals_the_cli_bit_for_bit(name, params):
    p = stagewise.problem(name, **params)
    for method in stagewise.METHODS:
        ref = cli_solve(name, method, params)
        # the same options as the CLI's (no Q_uu eigenvalue diagnostic in either)
        r = stagewise.solve(p, method)
        assert r.status == ref["status"], (name, method)
        assert r.iterations == ref["iterations"], (name, method)
        assert r.cost == ref["cost"], (name, method, r.cost, ref["cost"])
        assert r.controls.ravel().tolist() == ref["controls"], (name, method)
        assert r.states.shape == (p.horizon + 1, p.nx)
        assert r.feedback.shape == (p.horizon, p.nu, p.nx)


M, L, G, Q, R, QF, DT = 1.0, 1.0, 9.81, 3.0, 3.0, 30.0, 0.1
XF = np.array([math.pi, 0.0])


class Pendulum:
    """The built-in pendulum with one Euler step per control interval and the cost on the
    control step (`problem("pendulum", dt=0.1, cost_rule="control")`), with exact
    derivatives."""

    nx, nu = 2, 1

    def step(self, t, x, u):
        acc = (u[0] - M * G * L * math.sin(x[0])) / (M * L * L)
        e = x - XF
        return np.array([x[0] + DT * x[1], x[1] + DT * acc]), DT * (
            0.5 * Q * float(e @ e) + 0.5 * R * u[0] * u[0]
        )

    def terminal(self, x):
        e = x - XF
        return 0.5 * QF * float(e @ e)

    def derivatives(self, t, x, u):
        e = x - XF
        return {
            "fx": np.array([[1.0, DT], [-DT * G / L * math.cos(x[0]), 1.0]]),
            "fu": np.array([[0.0], [DT / (M * L * L)]]),
            "cx": DT * Q * e,
            "cu": np.array([DT * R * u[0]]),
            "cxx": DT * Q * np.eye(2),
            "cux": np.zeros((1, 2)),
            "cuu": np.array([[DT * R]]),
        }

    def terminal_derivatives(self, x):
        return QF * (x - XF), QF * np.eye(2)

    def dynamics_hessian(self, t, x, u, w):
        # w' f: only f_1 depends nonlinearly on theta, d2/dtheta2 = DT g/l sin(theta)
        return {
            "xx": np.array([[w[1] * DT * G / L * math.sin(x[0]), 0.0], [0.0, 0.0]]),
            "ux": np.zeros((1, 2)),
            "uu": np.zeros((1, 1)),
        }


class PendulumFd(Pendulum):
    """The same without derivatives: finite differences."""

    derivatives = None
    terminal_derivatives = None
    dynamics_hessian = None


def plain(cls):
    """A class with only nx, nu, step and terminal."""

    class Plain:
        nx, nu = cls.nx, cls.nu
        step = cls.step
        terminal = cls.terminal

    return Plain()


@pytest.mark.parametrize("method", ["ilqr", "ddp", "sqp"])
def test_a_python_pendulum_equals_the_builtin_one(method):
    builtin = stagewise.solve(stagewise.problem("pendulum", dt=0.1, cost_rule="control"), method)
    mine = stagewise.solve(stagewise.Problem(Pendulum(), [0.0, 0.0], 50), method)
    assert builtin.converged and mine.converged
    assert abs(mine.cost - builtin.cost) <= 1e-10 * builtin.cost
    assert np.max(np.abs(mine.controls - builtin.controls)) < 1e-8
    # finite differences of the model's values only: the same optimum, looser
    fd = stagewise.solve(stagewise.Problem(plain(Pendulum), [0.0, 0.0], 50), method)
    assert fd.converged, fd.status
    assert abs(fd.cost - builtin.cost) <= 1e-7 * builtin.cost


class Raising(Pendulum):
    """Raises at stage 7 once the controls have moved away from zero."""

    def step(self, t, x, u):
        if t == 7 and abs(u[0]) > 1e-3:
            raise ArithmeticError("the model failed")
        return Pendulum.step(self, t, x, u)


def test_an_exception_in_the_model_reaches_the_caller_naming_the_stage():
    p = stagewise.Problem(Raising(), [0.0, 0.0], 50)
    with pytest.raises(ArithmeticError, match="the model failed") as info:
        stagewise.solve(p, "ddp")
    notes = getattr(info.value, "__notes__", [])
    assert any("stage 7" in n for n in notes), notes
    # the traceback reaches into the model
    assert any(f.name == "step" for f in __import__("traceback").extract_tb(info.tb))
    # the problem and the module stay usable
    r = stagewise.solve(stagewise.Problem(Pendulum(), [0.0, 0.0], 50), "ddp")
    assert r.converged


def test_bad_options_raise_value_error_naming_the_option():
    p = stagewise.problem("tp3-t20")
    for kwargs, name in [
        ({"max_iterations": "ten"}, "max_iterations"),
        ({"gradient_tol": -1.0}, "gradient_tol"),
        ({"regularization": "magic"}, "regularization"),
        ({"line_search": {"factor": 2.0}}, "line_search.factor"),
        ({"line_search": {"speed": 1}}, "line_search.speed"),
        ({"stopping": {"max_iters": 3}}, "stopping.max_iters"),
        ({"threads": 0}, "threads"),
        ({"regularization": {"kind": "lm", "factor": 0.5}}, "regularization"),
        ({"regularization": {"kind": "shift", "delta": 1.0}}, "regularization.delta"),
        ({"regularization": {"margin": 1.0}}, "regularization.kind"),
        ({"no_such_option": 1}, "no_such_option"),
    ]:
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            stagewise.solve(p, "ilqr", **kwargs)
    with pytest.raises(ValueError, match="method"):
        stagewise.solve(p, "newton")
    with pytest.raises(ValueError, match="T"):
        stagewise.problem("pendulum", T=0)
    with pytest.raises(ValueError, match="controls"):
        stagewise.solve(p, "ilqr", controls=np.zeros(3))
    # the same options work and change the solve
    r = stagewise.solve(p, "ilqr", max_iterations=2, check_gradient=False)
    assert r.status == "max iterations" and r.iterations == 2
    r = stagewise.solve(p, "ilqr", stopping={"max_iterations": 3}, line_search="paper")
    assert r.iterations <= 3
    a = stagewise.solve(p, "ddp", regularization={"kind": "lm", "initial": 1.0})
    b = stagewise.solve(p, "ddp", regularization="lm")
    assert a.converged and b.converged
    assert a.trace[0]["regularization"] != b.trace[0]["regularization"]


def test_constrained_problems_report_violation_and_multipliers():
    r = stagewise.solve(stagewise.problem("pendulum-reach"), "ddp")
    assert r.converged
    # IPOPT's optimum (tools/reference_ipopt.py)
    assert abs(r.cost - 106.336985356120) < 1e-5
    assert r.max_violation <= 1e-6
    assert 0.0 <= r.complementarity <= 1e-6
    assert r.multipliers["eq"].size > 0
    assert stagewise.solve(stagewise.problem("pendulum"), "ddp").max_violation is None


def test_starts_from_states_and_multipliers():
    p = stagewise.problem("pendulum-reach")
    # the straight line of states from (0, 0) to the target (pi, 0): gaps at every stage
    n = p.horizon + 1
    line = np.stack([np.linspace(0.0, np.pi, n), np.zeros(n)], axis=1)
    for constraints in ["box", "ipm"]:
        r = stagewise.solve(p, "ddp", states=line, constraints=constraints)
        assert r.converged, (constraints, r.status)
        # IPOPT's optimum (tools/reference_ipopt.py)
        assert abs(r.cost - 106.336985356120) < 1e-5
        assert r.max_violation <= 1e-6
        # warm: the solution's controls and multipliers
        w = stagewise.solve(
            p, "ddp", controls=r.controls, multipliers=r.multipliers, constraints=constraints
        )
        assert w.converged and abs(w.cost - r.cost) < 1e-6
        assert w.iterations < r.iterations
    bad = dict(r.multipliers)
    bad["eq"] = bad["eq"][:1]
    with pytest.raises(ValueError, match="eq: 1 entries, the problem has 2"):
        stagewise.solve(p, "ddp", multipliers=bad)
    with pytest.raises(ValueError, match="multipliers"):
        stagewise.solve(p, "ddp", multipliers={"eq": bad["eq"]})
    with pytest.raises(ValueError, match=r"states have 2 entries, expected \(T\+1\)\*nx = 102"):
        stagewise.solve(p, "ddp", states=np.array([1.0, 2.0]))


def test_the_interior_point_method_through_python():
    p = stagewise.problem("cartpole-swingup")
    r = stagewise.solve(p, "sqp", constraints="ipm")
    assert r.converged, r.status
    # IPOPT's optimum (tools/ipm_reference.py, tol 1e-12)
    assert abs(r.cost - 134.872926418053) < 1e-6
    assert r.max_violation <= 1e-8
    assert "mu" in r.trace[0] and "inf_pr" in r.trace[0]
    assert r.multipliers["eq"].size == 4
    assert r.slacks.size == 30 * 2 + 30 * 2 and (r.slacks > 0).all()
    # the default (auto) is the interior point for sqp, the augmented Lagrangian for ilqr
    assert stagewise.solve(p, "sqp").slacks.size == r.slacks.size
    assert stagewise.solve(p, "sqp", constraints="box").slacks is None
    assert stagewise.solve(p, "ilqr").slacks is None
    with pytest.raises(ValueError, match="barrier"):
        stagewise.solve(p, "sqp", constraints="ipm", barrier="sideways")
    with pytest.raises(ValueError, match="constraints"):
        stagewise.solve(p, "sqp", constraints="penalty")


def run_example(name, *args):
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, cwd="/tmp"
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_the_examples_run_and_reach_their_goals():
    out = run_example("pendulum_methods.py")
    assert out.count("converged") == 6, out
    out = run_example("unicycle.py")
    assert out.startswith("converged"), out
    err = float(out.rsplit("=", 1)[1])
    assert err < 1e-2, out


def test_the_sweep_gives_identical_results_with_one_and_two_workers():
    sys.path.insert(0, str(EXAMPLES))
    import sweep

    one = sweep.sweep(range(6), workers=1)
    two = sweep.sweep(range(6), workers=2)
    assert one == two
    assert all(r[1] == "converged" for r in one)
    out = run_example("sweep.py", "--workers", "2", "--seeds", "4")
    assert "4 of 4 converged" in out


class WrongJacobian(Pendulum):
    def derivatives(self, t, x, u):
        d = Pendulum.derivatives(self, t, x, u)
        d["fu"] = 2.0 * d["fu"]
        return d


def test_check_derivatives_finds_a_wrong_jacobian():
    x, u = [0.3, -0.2], [0.5]
    for p in [stagewise.problem("pendulum"), stagewise.Problem(Pendulum(), [0.0, 0.0], 50)]:
        errors = stagewise.check_derivatives(p, 3, x, u)
        assert set(errors) >= {"f_x", "f_u", "c_x", "c_uu"}
        assert max(errors.values()) < 1e-5, errors
    bad = stagewise.check_derivatives(stagewise.Problem(WrongJacobian(), [0.0, 0.0], 50), 3, x, u)
    # f_u = 0.1 doubled: an error of 0.1 (relative to max(1, |f_u|))
    assert bad["f_u"] > 0.05 and bad["f_x"] < 1e-5, bad
    with pytest.raises(ValueError, match="x"):
        stagewise.check_derivatives(stagewise.problem("pendulum"), 0, [0.0], u)


def test_closed_loop_without_noise_replays_the_optimum():
    for p in [stagewise.problem("pendulum"), stagewise.Problem(Pendulum(), [0.0, 0.0], 50)]:
        r = stagewise.solve(p, "ddp")
        run = stagewise.closed_loop(p, r)
        assert np.max(np.abs(run["states"] - r.states)) < 1e-12
        assert abs(run["cost"] - r.cost) < 1e-12 * r.cost
        noisy = stagewise.closed_loop(p, r, noise=np.random.default_rng(1).normal(0, 0.01, (50, 2)))
        assert np.linalg.norm(noisy["states"][-1] - XF) < 0.1, "the feedback holds"
    with pytest.raises(ValueError, match="noise"):
        stagewise.closed_loop(p, r, noise=np.zeros(3))


class PendulumVectorized:
    """The same pendulum, its derivatives for all stages in one call."""

    nx, nu = 2, 1
    step = Pendulum.step
    terminal = Pendulum.terminal
    calls = 0

    def derivatives_all(self, ts, xs, us):
        PendulumVectorized.calls += 1
        k = len(ts)
        fx = np.zeros((k, 2, 2))
        fx[:, 0, 0] = 1.0
        fx[:, 0, 1] = DT
        fx[:, 1, 0] = -DT * G / L * np.cos(xs[:, 0])
        fx[:, 1, 1] = 1.0
        fu = np.zeros((k, 2, 1))
        fu[:, 1, 0] = DT / (M * L * L)
        return {
            "fx": fx,
            "fu": fu,
            "cx": DT * Q * (xs - XF),
            "cu": DT * R * us,
            "cxx": np.broadcast_to(DT * Q * np.eye(2), (k, 2, 2)).copy(),
            "cux": np.zeros((k, 1, 2)),
            "cuu": np.full((k, 1, 1), DT * R),
        }


@pytest.mark.parametrize("method", ["ilqr", "ddp"])
def test_a_vectorized_model_is_called_once_per_iteration(method):
    builtin = stagewise.solve(stagewise.problem("pendulum", dt=0.1, cost_rule="control"), method)
    PendulumVectorized.calls = 0
    r = stagewise.solve(stagewise.Problem(PendulumVectorized(), [0.0, 0.0], 50), method)
    assert r.converged
    assert abs(r.cost - builtin.cost) <= 1e-10 * builtin.cost
    if method == "ilqr":
        # one batch per evaluation of the derivatives (the iterations and the returned iterate)
        assert PendulumVectorized.calls == r.iterations + 1, (PendulumVectorized.calls, r.iterations)


def test_the_interpreter_lock_is_released_while_rust_solves():
    # counted, not timed: a second thread runs Python while the solve runs; if the solve held
    # the lock, the counter could not move until it returned
    import threading

    p = stagewise.problem("cartpole")
    done = threading.Event()
    during = []

    def work():
        stagewise.solve(p, "ddp")
        done.set()

    t = threading.Thread(target=work)
    count = 0
    t.start()
    while not done.is_set():
        count += 1
        if count % 1000 == 0:
            during.append(count)
    t.join()
    assert count > 10_000, count


def test_reproduce_writes_the_requested_items(tmp_path):
    ids = stagewise.reproduce(out=str(tmp_path), quick=True, only=["tab:test_problem_3_results_alt"])
    assert ids == ["tab:test_problem_3_results_alt"]
    assert (tmp_path / "tab_test_problem_3_results_alt.csv").is_file()
    with pytest.raises(RuntimeError, match="unknown item"):
        stagewise.reproduce(out=str(tmp_path), only=["tab:nope"])


def test_the_sweep_on_dask_equals_the_process_pool():
    pytest.importorskip("dask.distributed")
    sys.path.insert(0, str(EXAMPLES))
    import sweep

    assert sweep.sweep(range(4), workers=2, executor="dask") == sweep.sweep(range(4), workers=1)


def test_ctrl_c_stops_a_solve_within_an_iteration():
    # SIGINT from a timer thread 0.3 s into a solve that would run until its 30 s time
    # limit (its tolerance cannot be met); the solve checks for signals after every
    # iteration, so KeyboardInterrupt comes at once, far before the limit
    import os
    import signal
    import threading
    import time

    p = stagewise.problem("tp1")
    # Python's own Ctrl-C handler, whatever the process inherited: a shell starts background
    # jobs with SIGINT ignored, and Python then installs none (a CI run in the background
    # failed so)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT))
    start = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            stagewise.solve(
                p,
                "sn",
                gradient_tol=1e-300,
                stall_iterations=10**9,
                max_iterations=10**9,
                time_limit=30.0,
                check_gradient=False,
            )
    finally:
        timer.join()
        signal.signal(signal.SIGINT, previous)
    elapsed = time.monotonic() - start
    assert elapsed < 15.0, elapsed


def test_bad_arguments_are_value_errors_naming_them():
    p = stagewise.problem("pendulum")
    with pytest.raises(ValueError, match="max_iterations.*0 or more; got -5"):
        stagewise.solve(p, "ddp", max_iterations=-5)
    with pytest.raises(ValueError, match="`start`.*controls"):
        stagewise.solve(p, "ddp", start=np.zeros(3))
    with pytest.raises(ValueError, match="`method`"):
        stagewise.solve(p, "newton")


def test_help_of_solve_lists_every_option():
    doc = stagewise.solve.__doc__
    for option in ["method", "start", "controls", "max_iterations", "gradient_tol",
                   "regularization", "line_search", "curvature", "threads", "KeyboardInterrupt"]:
        assert option in doc, option


class DoubleIntegrator:
    """x = (p, v), dt = 0.05: the double integrator of docs/constraints.md."""

    nx, nu = 2, 1
    dt = 0.05

    def step(self, t, x, u):
        dt = self.dt
        nxt = np.array([x[0] + dt * x[1] + 0.5 * dt * dt * u[0], x[1] + dt * u[0]])
        return nxt, 0.5 * u[0] ** 2 * dt

    def terminal(self, x):
        return 0.0


class Reach:
    """x_T = (1, 0), and the two-sided row -0.3 <= u_t <= 0.2 at every stage."""

    def __init__(self, horizon, jacobians=False, fail_at=None):
        self.horizon, self.fail_at = horizon, fail_at
        if jacobians:
            self.jacobians = self._jacobians

    def dims(self, t):
        return (2, 0) if t == self.horizon else (0, 1)

    def evaluate(self, t, x, u):
        if t == self.fail_at:
            raise RuntimeError("constraint evaluation failed on purpose")
        if t == self.horizon:
            return np.array([x[0] - 1.0, x[1]]), np.zeros(0)
        return np.zeros(0), np.array([u[0]])

    def bounds(self, t):
        return np.array([-0.3]), np.array([0.2])

    def _jacobians(self, t, x, u):
        if t == self.horizon:
            return {"eq_x": np.eye(2)}  # the empty blocks need no entry
        return {"ineq_x": np.zeros((1, 2)), "ineq_u": np.ones((1, 1))}


def test_constraints_written_in_python_reach_ipopts_optimum():
    # IPOPT's optimum of the "active" double integrator (tools/double_integrator_reference.py,
    # tol 1e-12, bounds not relaxed): 14 control rows and 19 velocity rows active
    j_star = 0.0493327092398461
    for jac in [False, True]:
        p = stagewise.Problem(
            DoubleIntegrator(), [0.0, 0.0], 100, x_min=[-np.inf, -0.28], x_max=[np.inf, 0.28],
            constraints=Reach(100, jacobians=jac),
        )
        r = stagewise.solve(p, "sqp", constraints="ipm", ipm_tol=1e-10)
        assert r.status == "converged", r.status
        assert abs(r.cost - j_star) <= 1e-8 * j_star, r.cost
        assert r.max_violation <= 1e-8
        assert np.abs(r.states[:, 1]).max() <= 0.28 + 1e-8
        assert r.controls.max() <= 0.2 + 1e-8
    # the augmented Lagrangian on the same problem, to its violation tolerance 1e-6
    r = stagewise.solve(p, "ddp")
    assert r.converged and abs(r.cost - j_star) <= 1e-4 * j_star, (r.status, r.cost)


def test_constraints_written_in_python_report_their_errors():
    with pytest.raises(RuntimeError, match="on purpose") as e:
        p = stagewise.Problem(DoubleIntegrator(), [0.0, 0.0], 10, constraints=Reach(10, fail_at=3))
        stagewise.solve(p, "ddp", constraints="ipm")
    assert "raised by the constraints' `evaluate` at stage 3" in e.value.__notes__
    with pytest.raises(ValueError, match="dims"):
        stagewise.Problem(DoubleIntegrator(), [0.0, 0.0], 10, constraints=object())

    class BadRange(Reach):
        def bounds(self, t):
            return np.array([1.0]), np.array([1.0])

    with pytest.raises(ValueError, match="equality"):
        stagewise.Problem(DoubleIntegrator(), [0.0, 0.0], 10, constraints=BadRange(10))
    with pytest.raises(ValueError, match="state bounds"):
        stagewise.Problem(DoubleIntegrator(), [0.0, 0.0], 10, x_min=[0.0])


class SqrtCost:
    """x+ = x + u, cost sqrt(x - 1) + u^2 from x0 = 1: finite at the iterate, NaN just left of
    it, where central differences evaluate the step."""

    nx, nu = 1, 1

    def step(self, t, x, u):
        return x + u, float(np.sqrt(x[0] - 1.0)) + u[0] ** 2

    def terminal(self, x):
        return 0.0


def test_a_model_without_derivatives_is_told_about_its_values_not_derivatives():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's sqrt of a negative number
        r = stagewise.solve(stagewise.Problem(SqrtCost(), [1.0], 3), "ilqr")
    assert r.status == "non-finite model values at stage 0 (in its finite differences)", r.status
    assert not r.converged
