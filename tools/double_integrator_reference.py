"""IPOPT (through CasADi) on the double integrator of docs/constraints.md, for the tests of
two-sided inequality rows and state bounds (crates/stagewise/tests/ranges.rs).

Run once (`pip install casadi`; `python3 tools/double_integrator_reference.py`). The problem is
written here from its definition in docs/constraints.md, not from stagewise's code:

    x = (p, v),  x_{t+1} = (p + dt v + dt^2/2 u, v + dt u),  dt = 0.05,  T = 100,
    J = sum_t 0.5 u_t^2 dt,  x_0 = (0, 0),  x_T = (1, 0),

* "doc":    |u_t| <= 2,  p_t <= 1.05                         (the docs' example)
* "active": -0.3 <= u_t <= 0.2,  |v_t| <= 0.28   t = 1..T     (both ranges bind)

Printed: IPOPT's optimum at tol 1e-12 (bounds not relaxed: bound_relax_factor 0), iterations, and how many rows are active (within 1e-7).
"""

import casadi as ca

DT, T = 0.05, 100


def solve(u_lo, u_hi, v_max, p_max):
    opti = ca.Opti()
    x = opti.variable(2, T + 1)
    u = opti.variable(1, T)
    opti.subject_to(x[:, 0] == ca.DM([0.0, 0.0]))
    cost = 0
    for t in range(T):
        p, v = x[0, t], x[1, t]
        opti.subject_to(x[0, t + 1] == p + DT * v + 0.5 * DT * DT * u[0, t])
        opti.subject_to(x[1, t + 1] == v + DT * u[0, t])
        opti.subject_to(opti.bounded(u_lo, u[0, t], u_hi))
        cost += 0.5 * u[0, t] ** 2 * DT
    for t in range(1, T + 1):
        if p_max is not None:
            opti.subject_to(x[0, t] <= p_max)
        if v_max is not None:
            opti.subject_to(opti.bounded(-v_max, x[1, t], v_max))
    opti.subject_to(x[:, T] == ca.DM([1.0, 0.0]))
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False}, {"tol": 1e-12, "print_level": 0, "bound_relax_factor": 0.0})
    sol = opti.solve()
    us = sol.value(u)
    vs = sol.value(x[1, :])
    active_u = sum(1 for a in us if a >= u_hi - 1e-7 or a <= u_lo + 1e-7)
    active_v = 0 if v_max is None else sum(1 for a in vs[1:] if abs(a) >= v_max - 1e-7)
    stats = sol.stats()
    return sol.value(cost), stats["iter_count"], active_u, active_v


for name, args in [("doc", (-2.0, 2.0, None, 1.05)), ("active", (-0.3, 0.2, 0.28, None))]:
    j, it, au, av = solve(*args)
    print(f"{name}: J* = {j:.15g}  ({it} iterations; active: {au} control rows, {av} velocity rows)")
