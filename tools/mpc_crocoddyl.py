#!/usr/bin/env python3
"""The closed loop of `stagewise mpc` with Crocoddyl's FDDP, for comparison (issue 16).

The pendulum of crates/stagewise-problems/src/pendulum.rs with one explicit Euler step per
control interval and the cost on the control step (stagewise: --set dt=0.1 --set
cost_rule=control): x' = x + Dt f(x, u), f = (thetadot, (u - m g l sin theta) / (m l^2)),
c = Dt (1/2 (x - x_f)' Q (x - x_f) + 1/2 R u^2), C_T = 1/2 Qf |x - x_f|^2. The model is a
Crocoddyl ActionModelAbstract written in Python (Crocoddyl has no built-in pendulum), so its
calc/calcDiff pay Python's call cost at every node: the times measure that, not FDDP alone.

The loop: receding horizon N, no noise (so that both closed loops are the same), each tick
warm-started from the last solution shifted (last control repeated), the measured state as
x_0 of the shifted state trajectory (FDDP's infeasible start), at most 10 iterations.

    pip install crocoddyl==3.2.1
    python3 tools/mpc_crocoddyl.py --horizon 30 --steps 100
    stagewise mpc pendulum --set dt=0.1 --set cost_rule=control --horizon 30 --steps 100 \
        --warm gap --method ilqr --json

Prints one JSON object: closed-loop cost, iterations and solve time per tick (median, p99,
max), final state.
"""

import argparse
import json
import math
import time

import crocoddyl
import numpy as np

M, L, G, Q, R, QF, DT = 1.0, 1.0, 9.81, 3.0, 3.0, 30.0, 0.1
XF = np.array([math.pi, 0.0])


class Pendulum(crocoddyl.ActionModelAbstract):
    def __init__(self, terminal=False):
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(2), 1, 0)
        self.terminal = terminal

    def calc(self, data, x, u=None):
        e = x - XF
        if self.terminal or u is None:
            data.cost = 0.5 * QF * e.dot(e)
            data.xnext[:] = x
            return
        th, om = x[0], x[1]
        acc = (u[0] - M * G * L * math.sin(th)) / (M * L * L)
        data.xnext[0] = th + DT * om
        data.xnext[1] = om + DT * acc
        data.cost = DT * (0.5 * Q * e.dot(e) + 0.5 * R * u[0] * u[0])

    def calcDiff(self, data, x, u=None):
        e = x - XF
        if self.terminal or u is None:
            data.Lx[:] = QF * e
            data.Lxx[:, :] = QF * np.eye(2)
            return
        data.Fx[:, :] = [[1.0, DT], [-DT * G / L * math.cos(x[0]), 1.0]]
        # eigenpy passes n x 1 blocks as vectors
        data.Fu[:] = np.array([0.0, DT / (M * L * L)]).reshape(data.Fu.shape)
        data.Lx[:] = DT * Q * e
        data.Lu[:] = DT * R * u
        data.Lxx[:, :] = DT * Q * np.eye(2)
        data.Luu[:] = np.array([[DT * R]]).reshape(data.Luu.shape)
        data.Lxu[:] = 0.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizon", type=int, default=30)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--max-iter", type=int, default=10)
    a = ap.parse_args()
    n = a.horizon
    running, terminal = Pendulum(), Pendulum(terminal=True)
    x = np.zeros(2)
    problem = crocoddyl.ShootingProblem(x.copy(), [running] * n, terminal)
    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = 1e-12
    # the solve before the first tick, untimed
    solver.solve([x.copy()] * (n + 1), [np.zeros(1)] * n, 1000, False)
    initial = solver.iter
    xs, us = list(solver.xs), list(solver.us)
    plant, cost, times, iters = x.copy(), 0.0, [], []
    data = running.createData()
    for k in range(a.steps):
        start = time.perf_counter()
        if k > 0:
            xs = xs[1:] + [xs[-1]]
            us = us[1:] + [us[-1]]
            xs[0] = plant.copy()
            problem.x0 = plant.copy()
            solver.solve(xs, us, a.max_iter, False)
            xs, us = list(solver.xs), list(solver.us)
        times.append(time.perf_counter() - start)
        iters.append(solver.iter if k > 0 else 0)
        u = np.array(us[0])
        running.calc(data, plant, u)
        cost += data.cost
        plant = np.array(data.xnext)
    tdata = terminal.createData()
    terminal.calc(tdata, plant)
    cost += tdata.cost
    t = sorted(times)
    q = lambda p: t[min(len(t), max(1, math.ceil(p * len(t)))) - 1]
    print(json.dumps({
        "crocoddyl": crocoddyl.__version__,
        "horizon": n,
        "steps": a.steps,
        "initial_iterations": initial,
        "closed_loop_cost": cost,
        "total_iterations": int(sum(iters)),
        "solve_time": {"median": q(0.5), "p99": q(0.99), "max": t[-1]},
        "final_state": plant.tolist(),
    }, indent=1))


if __name__ == "__main__":
    main()
