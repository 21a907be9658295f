"""stagewise: iLQR, DDP, Stagewise Newton, Mixed, Newton-SQP and Hybrid as one Riccati engine,
written in Rust, from Python (numpy arrays in and out).

After "A Sequential Quadratic Programming Perspective on Optimal Control" by Abhijeet and
Suman Chakravorty. The functions mirror the Rust API:

* ``problems()``: the built-in problems (name, summary, constraints, parameters and defaults);
* ``problem(name, **params)``: one of them, e.g. ``problem("pendulum", u_max=4)``;
* ``Problem(model, x0, horizon, u_min=None, u_max=None, x_min=None, x_max=None,
  constraints=None)``: a model written in Python, with control limits, bounds on the states
  ``x_1..x_T`` (``nu`` or ``nx`` entries, the same at every stage, or ``horizon`` times as
  many) and general constraints;
* ``solve(problem, method="ddp", start=None, controls=None, **options)``: a ``SolveResult``;
* ``check_derivatives(problem, t, x, u, w=None)``: the model's derivatives against finite
  differences, the relative error of every block;
* ``closed_loop(problem, result, noise=None)``: the feedback ``u = u* + K (x - x*)`` of a
  result simulated with state noise (T, nx);
* ``reproduce(out="results", quick=False, only=None)``: the report of ``stagewise reproduce``.

A model written in Python is an object with integer attributes ``nx`` and ``nu`` and methods

* ``step(t, x, u) -> (x_next, cost)`` (``x``, ``u``: 1-D float arrays; stage ``t``),
* ``terminal(x) -> cost``,

and optionally ``derivatives(t, x, u)`` returning a dict with ``fx`` (nx, nx), ``fu`` (nx,
nu), ``cx`` (nx,), ``cu`` (nu,), ``cxx`` (nx, nx), ``cux`` (nu, nx), ``cuu`` (nu, nu),
``terminal_derivatives(x) -> (cx, cxx)`` and ``dynamics_hessian(t, x, u, w)`` returning a dict
with ``xx``, ``ux``, ``uu`` (the Hessian of ``w' f``, for DDP, SN, SQP); or, vectorized,
``derivatives_all(ts, xs, us)`` for K stages at once (``ts`` (K,), ``xs`` (K, nx), ``us`` (K,
nu); the same keys stacked along a first axis of K), called once per iteration. Missing derivatives
are central finite differences: ``2 (nx + nu)`` calls of ``step`` per stage and iteration,
each a Python call (see the docs on what that costs). An exception raised in the model ends
the solve and reaches the caller with its traceback and a note naming the stage.

General constraints (``Problem(..., constraints=c)``) are an object with methods

* ``dims(t) -> (n_eq, n_ineq)`` for ``t = 0..T-1`` and ``t = T`` (the terminal stage),
* ``evaluate(t, x, u) -> (eq, ineq)``: ``h(x, u) = 0`` and ``g(x, u) <= 0`` (``u`` empty at
  ``t = T``),

and optionally ``bounds(t) -> (lo, hi)``, the ranges ``lo <= g <= hi`` of the inequality rows
(either side infinite; ``(-inf, 0]`` without it), and ``jacobians(t, x, u)`` returning a dict
with ``eq_x`` (n_eq, nx), ``eq_u`` (n_eq, nu), ``ineq_x``, ``ineq_u``; missing Jacobians are
central finite differences. They are solved by the augmented Lagrangian or, with
``constraints="ipm"``, the interior-point method.

Options are the Rust ``Options`` by keyword with the same names and defaults:
``curvature``, ``propagation``, ``regularization`` (``"none"``, ``"shift"``, ``"eigen-shift"``,
``"lm"``, or ``{"kind": name, ...}`` with the variant's ``margin``, ``delta`` or ``initial``,
``min``, ``max``, ``factor``), ``step``, ``threads``, ``fixed_size_kernels``, ``square_root``, ``gauss_newton_fallback``,
``switch_to_gauss_newton_below``, ``quu_eigenvalues``, ``quu_profile_iteration``; the
stopping rules by their names (``max_iterations``, ``gradient_tol``, ``predicted_tol``,
``cost_change_tol``, ``stall_iterations``, ``min_cost``, ``max_magnitude``, ``time_limit``,
``check_gradient``, ``gap_tol``) or as ``stopping={...}``; the line search as
``line_search={"factor": ..., "min_alpha": ..., "accept_ratio": ..., "require_decrease": ...,
"start": "one" | "last", "max_trials": ...}`` or ``"paper"``. A bad option raises
``ValueError`` naming it. The interpreter's lock is released while Rust runs.
"""

from ._stagewise import (  # noqa: F401
    METHODS,
    Problem,
    SolveResult,
    check_derivatives,
    closed_loop,
    problem,
    problems,
    reproduce,
    solve,
)

__all__ = [
    "METHODS",
    "Problem",
    "SolveResult",
    "check_derivatives",
    "closed_loop",
    "problem",
    "problems",
    "reproduce",
    "solve",
]
