"""Independent reference optima of the constrained built-in problems, by IPOPT through CasADi.

Run once (`pip install casadi`; `python3 tools/reference_ipopt.py`); its printed costs are
recorded in `crates/stagewise-problems/tests/integration/constrained.rs`, which checks stagewise's optima
against them. Each problem is written here from its definition (not from stagewise's code) as a
multiple-shooting NLP over (x_0..x_T, u_0..u_{T-1}) with the same discretization:

* pendulum (`--set u_max=4`): theta'' = u - g sin(theta) (m = l = 1, g = 9.81), 100 explicit
  Euler substeps of h = 1e-3 per control interval of 0.1, T = 50, running cost
  sum_substeps h (3/2 |x - x_f|^2 + 3/2 u^2), terminal 30/2 |x_T - x_f|^2, x_f = (pi, 0),
  x_0 = 0, |u| <= 4;
* pendulum-reach: the same without the terminal cost, x_T = x_f as an equality, |u| <= 5;
* unicycle-obstacles: x+ = x + 0.1 (v cos th, v sin th, w), cost 0.05 (v^2 + w^2), T = 50,
  x_0 = 0, x_T = (3, 0, 0), |v| <= 1.5, |w| <= 3, |p - (1, 0.2)| >= 0.4 and
  |p - (2, -0.2)| >= 0.4 at t = 1..T.

IPOPT starts from the rollout of u = 0 (stagewise's start 1) with tol = 1e-12.
"""

import math

import casadi as ca


def pendulum_step(x, u):
    h, cost = 1e-3, 0
    xf = ca.DM([math.pi, 0.0])
    for _ in range(100):
        d = x - xf
        cost += h * (1.5 * ca.dot(d, d) + 1.5 * u * u)
        x = ca.vertcat(x[0] + h * x[1], x[1] + h * (u - 9.81 * ca.sin(x[0])))
    return x, cost


def unicycle_step(x, u):
    dt = 0.1
    nxt = x + dt * ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])
    return nxt, 0.5 * dt * (u[0] ** 2 + u[1] ** 2)


def solve(name, nx, nu, step, umax, terminal, reach, obstacles):
    T = 50
    xs = [ca.MX.sym(f"x{t}", nx) for t in range(T + 1)]
    us = [ca.MX.sym(f"u{t}", nu) for t in range(T)]
    xsym, usym = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
    nxt, c = step(xsym, usym)
    F = ca.Function("F", [xsym, usym], [nxt, c])
    J, g, lbg, ubg = 0, [], [], []
    g.append(xs[0])
    lbg += [0.0] * nx
    ubg += [0.0] * nx
    for t in range(T):
        xn, ct = F(xs[t], us[t])
        J += ct
        g.append(xs[t + 1] - xn)
        lbg += [0.0] * nx
        ubg += [0.0] * nx
        if obstacles and t + 1 <= T:
            for cx, cy, r in [(1.0, 0.2, 0.4), (2.0, -0.2, 0.4)]:
                p = xs[t + 1]
                g.append(r * r - (p[0] - cx) ** 2 - (p[1] - cy) ** 2)
                lbg.append(-ca.inf)
                ubg.append(0.0)
    J += terminal(xs[T])
    if reach is not None:
        g.append(xs[T] - ca.DM(reach))
        lbg += [0.0] * nx
        ubg += [0.0] * nx
    w = ca.vertcat(*xs, *us)
    lbw = [-ca.inf] * (nx * (T + 1)) + [-v for v in umax] * T
    ubw = [ca.inf] * (nx * (T + 1)) + list(umax) * T
    # start: the rollout of u = 0
    x0, init = ca.DM.zeros(nx), []
    xcur = x0
    for t in range(T + 1):
        init.append(xcur)
        if t < T:
            xcur = F(xcur, ca.DM.zeros(nu))[0]
    w0 = ca.vertcat(*init, ca.DM.zeros(nu * T))
    nlp = {"x": w, "f": J, "g": ca.vertcat(*g)}
    opts = {"ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.print_level": 0,
            "print_time": False, "ipopt.max_iter": 3000}
    S = ca.nlpsol("S", "ipopt", nlp, opts)
    r = S(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    status = S.stats()["return_status"]
    sol = r["x"].full().ravel()
    u = sol[nx * (T + 1):]
    print(f"{name}: J* = {float(r['f']):.12f} ({status}), max |u| = {abs(u).max():.6f}, "
          f"u_0 = {u[:nu]}")


if __name__ == "__main__":
    xf = [math.pi, 0.0]
    solve("pendulum --set u_max=4", 2, 1, pendulum_step, [4.0],
          lambda x: 15.0 * ca.dot(x - ca.DM(xf), x - ca.DM(xf)), None, False)
    solve("pendulum-reach", 2, 1, pendulum_step, [5.0], lambda x: 0, xf, False)
    solve("unicycle-obstacles", 3, 2, unicycle_step, [1.5, 3.0], lambda x: 0,
          [3.0, 0.0, 0.0], True)
