"""A unicycle written in pure Python, driven to a goal: x = (px, py, heading), u = (speed,
turn rate), Euler steps of 0.1 s. No derivatives given: stagewise takes central finite
differences of `step` (2 (nx + nu) = 10 Python calls per stage and iteration).

    python crates/stagewise-py/examples/unicycle.py
"""

import math

import numpy as np

import stagewise

DT = 0.1
GOAL = np.array([2.0, 1.0, 0.0])


class Unicycle:
    nx = 3
    nu = 2

    def step(self, t, x, u):
        px, py, th = x
        v, w = u
        nxt = np.array([px + DT * v * math.cos(th), py + DT * v * math.sin(th), th + DT * w])
        cost = DT * (0.01 * (v * v + w * w) + 0.1 * float((x - GOAL) @ (x - GOAL)))
        return nxt, cost

    def terminal(self, x):
        e = x - GOAL
        return 50.0 * float(e @ e)


def main():
    p = stagewise.Problem(Unicycle(), [0.0, 0.0, 0.0], 40)
    r = stagewise.solve(p, "ilqr")
    err = float(np.linalg.norm(r.states[-1] - GOAL))
    print(f"{r.status} after {r.iterations} iterations, J = {r.cost:.6f}, |x_T - goal| = {err:.2e}")
    return r, err


if __name__ == "__main__":
    main()
