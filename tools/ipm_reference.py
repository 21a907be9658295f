"""IPOPT and FATROP (through CasADi) on the constrained built-in problems, for issue 26.

Run once (`pip install casadi`; `python3 tools/ipm_reference.py`). Each problem is written
here from its definition in `stagewise problems` (not from stagewise's code) as a
multiple-shooting NLP over (x_0, u_0, x_1, u_1, ..., x_T) in FATROP's stage order (per stage:
the dynamics row x_{t+1} - F(x_t, u_t) first, then the stage's own constraints), with the
control limits as bounds on the variables. Printed per problem:

* IPOPT's optimum at tol 1e-12 from the problem's start 1 (the rollout of its initial controls),
  the reference value the tests compare with;
* IPOPT and FATROP at tol 1e-8 from the same start: status, iterations, wall time of the
  solve (best of 3; the functions expanded to CasADi's SX, the fast form);
* for the problems with several local optima (`--multistart`), the distinct optima IPOPT
  reaches from seeded random controls;
* with `--trace`, IPOPT's iterates at tol 1e-8 from the same start with zero initial
  constraint multipliers (`constr_mult_init_max = 0`, stagewise's start): objective, inf_pr and
  inf_du of every fourth iteration, the values the trace test compares stagewise's SQP with.

Discretization as stagewise's: the pendulum and the cart-pole by 100 explicit Euler substeps
of h = 1e-3 per control interval of 0.1 with the running cost summed over the substeps,
sum_substeps h (q/2 |x - x_f|^2 + r/2 u^2), the cost taken at each substep's start.
"""

import math
import random
import sys
import time

import casadi as ca


def euler(xdot, q, r, xf, substeps=100, h=1e-3):
    def step(x, u):
        cost = 0
        for _ in range(substeps):
            d = x - ca.DM(xf)
            cost += h * (0.5 * q * ca.dot(d, d) + 0.5 * r * ca.dot(u, u))
            x = x + h * xdot(x, u)
        return x, cost
    return step


def pendulum_xdot(x, u):
    return ca.vertcat(x[1], u[0] - 9.81 * ca.sin(x[0]))


def cartpole_xdot(x, u):
    mc, mp, l, g = 1.0, 0.1, 0.5, 9.81
    mt = mc + mp
    s, c = ca.sin(x[2]), ca.cos(x[2])
    tmp = (u[0] + mp * l * x[3] ** 2 * s) / mt
    thdd = (g * s - c * tmp) / (l * (4.0 / 3.0 - mp * c * c / mt))
    xdd = tmp - mp * l * thdd * c / mt
    return ca.vertcat(x[1], xdd, x[3], thdd)


def unicycle_step(x, u):
    dt = 0.1
    return x + dt * ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1]), \
        0.5 * dt * (u[0] ** 2 + u[1] ** 2)


def min_time_step(x, u):
    h = u[2]
    return x + h * ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1]), \
        h + 0.01 * h * (u[0] ** 2 + u[1] ** 2)


def obstacles(x, u):
    return [r * r - (x[0] - cx) ** 2 - (x[1] - cy) ** 2
            for cx, cy, r in [(1.0, 0.2, 0.4), (2.0, -0.2, 0.4)]]


# name: (nx, nu, T, x0, step, terminal cost, u_lo, u_hi, stage inequalities (t, x, u) -> [g <= 0],
#        terminal equality target or None, initial controls)
PROBLEMS = {
    "pendulum --set u_max=4": (
        2, 1, 50, [0, 0], euler(pendulum_xdot, 3, 3, [math.pi, 0]),
        lambda x: 15.0 * ((x[0] - math.pi) ** 2 + x[1] ** 2), [-4], [4],
        lambda t, x, u: [], None, [0.0]),
    "cartpole --set u_max=20": (
        4, 1, 30, [0, 0, math.pi, 0], euler(cartpole_xdot, 10, 0.001, [0, 0, 0, 0]),
        lambda x: 5e3 * ca.dot(x, x), [-20], [20], lambda t, x, u: [], None, [0.0]),
    "pendulum-reach": (
        2, 1, 50, [0, 0], euler(pendulum_xdot, 3, 3, [math.pi, 0]), lambda x: 0, [-5], [5],
        lambda t, x, u: [], [math.pi, 0], [0.0]),
    "unicycle-obstacles": (
        3, 2, 50, [0, 0, 0], unicycle_step, lambda x: 0, [-1.5, -3], [1.5, 3],
        lambda t, x, u: obstacles(x, u) if t >= 1 else [], [3, 0, 0], [0.0, 0.0]),
    "cartpole-swingup": (
        4, 1, 30, [0, 0, math.pi, 0], euler(cartpole_xdot, 10, 0.001, [0, 0, 0, 0]),
        lambda x: 0, [-20], [20], lambda t, x, u: [x[0] - 1.0, -x[0] - 1.0], [0, 0, 0, 0],
        [0.0]),
    "unicycle-min-time": (
        3, 3, 40, [0, 0, 0], min_time_step, lambda x: 0, [-1.5, -3, 0.02], [1.5, 3, 0.2],
        lambda t, x, u: obstacles(x, u) if t >= 1 else [], [3, 0, 0], [1.0, 0.0, 0.1]),
}


def nlp(name, controls=None):
    nx, nu, T, x0, step, term, ulo, uhi, ineq, target, u_init = PROBLEMS[name]
    xs = [ca.MX.sym(f"x{t}", nx) for t in range(T + 1)]
    us = [ca.MX.sym(f"u{t}", nu) for t in range(T)]
    xsym, usym = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
    F = ca.Function("F", [xsym, usym], list(step(xsym, usym)))
    w, lbw, ubw, g, lbg, ubg, J = [], [], [], [], [], [], 0
    for t in range(T + 1):
        w.append(xs[t])
        lbw += [-ca.inf] * nx
        ubw += [ca.inf] * nx
        if t < T:
            w.append(us[t])
            lbw += list(ulo)
            ubw += list(uhi)
            xn, c = F(xs[t], us[t])
            J += c
            g.append(xs[t + 1] - xn)
            lbg += [0.0] * nx
            ubg += [0.0] * nx
        if t == 0:
            g.append(xs[0] - ca.DM(x0))
            lbg += [0.0] * nx
            ubg += [0.0] * nx
        rows = ineq(t, xs[t], us[t] if t < T else None) if t < T or target is not None else []
        if t == T and name == "cartpole-swingup":
            rows = []  # the travel limit at the running stages only
        for r in rows:
            g.append(r)
            lbg.append(-ca.inf)
            ubg.append(0.0)
        if t == T:
            J += term(xs[T])
            if target is not None:
                g.append(xs[T] - ca.DM(target))
                lbg += [0.0] * nx
                ubg += [0.0] * nx
    # the start: the rollout of the initial controls
    u0 = controls if controls is not None else [list(u_init)] * T
    init, xc = [], ca.DM(x0)
    for t in range(T + 1):
        init.append(xc)
        if t < T:
            init.append(ca.DM(u0[t]))
            xc = F(xc, ca.DM(u0[t]))[0]
    return ({"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g)}, ca.vertcat(*init), lbw, ubw,
            lbg, ubg)


def run(name, solver, tol, controls=None, repeats=1):
    prob, w0, lbw, ubw, lbg, ubg = nlp(name, controls)
    if solver == "fatrop":
        opts = {"structure_detection": "auto", "fatrop.tol": tol, "fatrop.print_level": 0,
                "print_time": False, "fatrop.max_iter": 3000, "expand": True,
                "equality": [lo == hi for lo, hi in zip(lbg, ubg)]}
    else:
        opts = {"ipopt.tol": tol, "ipopt.print_level": 0, "print_time": False,
                "ipopt.max_iter": 3000, "expand": True}
        if tol < 1e-10:
            # the reference: feasibility at tol, and the bounds not relaxed (IPOPT's default
            # bound_relax_factor 1e-8 moves them by 1e-8 relative, the optimum with them)
            opts["ipopt.constr_viol_tol"] = tol
            opts["ipopt.bound_relax_factor"] = 0.0
    S = ca.nlpsol("S", solver, prob, opts)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = S(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
        best = min(best, time.perf_counter() - t0)
    st = S.stats()
    return float(r["f"]), st.get("return_status", st.get("success")), st["iter_count"], best


def trace(name):
    prob, w0, lbw, ubw, lbg, ubg = nlp(name)
    opts = {"ipopt.tol": 1e-8, "ipopt.print_level": 0, "print_time": False, "expand": True,
            "ipopt.constr_mult_init_max": 0.0}
    S = ca.nlpsol("S", "ipopt", prob, opts)
    S(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    it = S.stats()["iterations"]
    print(f"{name}: IPOPT iterates (k, objective, inf_pr, inf_du), {S.stats()['iter_count']} "
          "iterations")
    for k in range(0, len(it["obj"]), 4):
        print(f"  ({k}, {it['obj'][k]:.10e}, {it['inf_pr'][k]:.6e}, {it['inf_du'][k]:.6e}),")


if __name__ == "__main__":
    names = [a for a in sys.argv[1:] if not a.startswith("--")] or list(PROBLEMS)
    if "--trace" in sys.argv:
        for name in names:
            trace(name)
        sys.exit(0)
    for name in names:
        j, status, iters, _ = run(name, "ipopt", 1e-12)
        print(f"{name}: IPOPT tol 1e-12: J* = {j:.12f} ({status}, {iters} iterations)")
        for solver in ["ipopt", "fatrop"]:
            j, status, iters, secs = run(name, solver, 1e-8, repeats=3)
            print(f"  {solver:6s} tol 1e-8: J = {j:.12f} {status} {iters} iterations "
                  f"{secs * 1e3:.2f} ms")
        if "--multistart" in sys.argv:
            nx, nu, T, *_ = PROBLEMS[name]
            _, _, _, _, _, _, ulo, uhi, _, _, _ = PROBLEMS[name]
            optima = {}
            for seed in range(20):
                rng = random.Random(seed)
                u = [[rng.uniform(lo, hi) for lo, hi in zip(ulo, uhi)] for _ in range(T)]
                j, status, iters, _ = run(name, "ipopt", 1e-10, controls=u)
                if status == "Solve_Succeeded":
                    optima.setdefault(round(j, 6), []).append(seed)
            for j in sorted(optima):
                print(f"  local optimum J = {j:.6f} from seeds {optima[j]}")
