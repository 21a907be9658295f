#!/usr/bin/env python3
"""What Python costs (issue 17): a built-in problem solved from Python against the CLI's own
solve time (best of N, interleaved, same machine and run), and the cost per call of a model
written in Python (its `step` and `derivatives`), with exact derivatives and with finite
differences.

    pip install ./crates/stagewise-py
    python3 tools/python_overhead.py [--cli target/release/stagewise] [--runs 7]
"""

import argparse
import importlib.util
import pathlib
import re
import subprocess
import time

import stagewise

ROOT = pathlib.Path(__file__).resolve().parents[1]


def cli_time(cli, name, method):
    out = subprocess.run([cli, "solve", name, "--method", method], capture_output=True, text=True).stdout
    return float(re.search(r"time\s+([0-9.]+) s", out).group(1))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cli", default=str(ROOT / "target" / "release" / "stagewise"))
    ap.add_argument("--runs", type=int, default=7)
    a = ap.parse_args()
    print("built-in problems, best of %d (s): Python solve call / CLI solve time" % a.runs)
    for name, method in [("pendulum", "ddp"), ("cartpole", "ddp"), ("tp3", "ilqr"), ("tp2", "sqp")]:
        p = stagewise.problem(name)
        py, cl = [], []
        for _ in range(a.runs):
            t = time.perf_counter()
            stagewise.solve(p, method, quu_eigenvalues=True)
            py.append(time.perf_counter() - t)
            cl.append(cli_time(a.cli, name, method))
        print(f"  {name:<9} {method:<5} {min(py):.4f} / {min(cl):.3f}  ratio {min(py) / min(cl):.3f}")

    spec = importlib.util.spec_from_file_location("t", ROOT / "crates/stagewise-py/tests/test_stagewise.py")
    t = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(t)

    class Counted(t.Pendulum):
        calls = {"step": 0, "derivatives": 0}

        def step(self, k, x, u):
            Counted.calls["step"] += 1
            return t.Pendulum.step(self, k, x, u)

        def derivatives(self, k, x, u):
            Counted.calls["derivatives"] += 1
            return t.Pendulum.derivatives(self, k, x, u)

    class CountedFd:
        nx, nu = 2, 1
        calls = {"step": 0}

        def step(self, k, x, u):
            CountedFd.calls["step"] += 1
            return t.Pendulum.step(self, k, x, u)

        def terminal(self, x):
            return t.Pendulum.terminal(self, x)

    class CountedVec(t.PendulumVectorized):
        calls = {"step": 0, "derivatives_all": 0}

        def step(self, k, x, u):
            CountedVec.calls["step"] += 1
            return t.Pendulum.step(self, k, x, u)

        def derivatives_all(self, ts, xs, us):
            CountedVec.calls["derivatives_all"] += 1
            return t.PendulumVectorized.derivatives_all(self, ts, xs, us)

    print("a pendulum written in Python (one Euler step per control interval), iLQR, T = 50:")
    for label, model in [
        ("exact derivatives", Counted()),
        ("vectorized", CountedVec()),
        ("finite differences", CountedFd()),
    ]:
        for k in model.calls:
            model.calls[k] = 0
        best = float("inf")
        for _ in range(3):
            for k in model.calls:
                model.calls[k] = 0
            s = time.perf_counter()
            r = stagewise.solve(stagewise.Problem(model, [0.0, 0.0], 50), "ilqr", check_gradient=False)
            best = min(best, time.perf_counter() - s)
        calls = sum(model.calls.values())
        print(f"  {label:<19} {best:.3f} s, {r.iterations} iterations, {calls} Python calls, "
              f"{best / calls * 1e6:.1f} us per call, {best / (r.iterations * 50) * 1e6:.0f} us per stage and iteration")
    builtin = stagewise.problem("pendulum", dt=0.1, cost_rule="control")
    s = time.perf_counter()
    r = stagewise.solve(builtin, "ilqr", check_gradient=False)
    b = time.perf_counter() - s
    print(f"  the built-in one    {b:.4f} s, {r.iterations} iterations, "
          f"{b / (r.iterations * 50) * 1e6:.2f} us per stage and iteration")


if __name__ == "__main__":
    main()
