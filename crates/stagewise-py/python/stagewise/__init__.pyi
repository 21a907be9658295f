"""Type stubs of stagewise (the native module stagewise._stagewise)."""

from typing import Any, Dict, List, Optional, Protocol, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

METHODS: List[str]
"""The method names: ilqr, ddp, sn, mixed, sqp, hybrid."""

class Model(Protocol):
    """A model written in Python (see the package docstring)."""

    nx: int
    nu: int

    def step(self, t: int, x: npt.NDArray[np.float64], u: npt.NDArray[np.float64]) -> Tuple[npt.ArrayLike, float]: ...
    def terminal(self, x: npt.NDArray[np.float64]) -> float: ...

class Constraints(Protocol):
    """General constraints written in Python (see the package docstring); ``t = T`` is the
    terminal stage. Optional: ``bounds(t) -> (lo, hi)`` and ``jacobians(t, x, u)``."""

    def dims(self, t: int) -> Tuple[int, int]: ...
    def evaluate(
        self, t: int, x: npt.NDArray[np.float64], u: npt.NDArray[np.float64]
    ) -> Tuple[npt.ArrayLike, npt.ArrayLike]: ...

class Problem:
    """A built-in problem (``problem(name)``) or a model written in Python."""

    def __init__(
        self,
        model: Model,
        x0: Sequence[float],
        horizon: int,
        u_min: Optional[Sequence[float]] = None,
        u_max: Optional[Sequence[float]] = None,
        x_min: Optional[Sequence[float]] = None,
        x_max: Optional[Sequence[float]] = None,
        constraints: Optional[Constraints] = None,
    ) -> None: ...
    @property
    def nx(self) -> int: ...
    @property
    def nu(self) -> int: ...
    @property
    def horizon(self) -> int: ...
    @property
    def name(self) -> Optional[str]: ...

class SolveResult:
    """The returned iterate of a solve, its gradient, the gains at it and the trace."""

    @property
    def status(self) -> str: ...
    @property
    def converged(self) -> bool: ...
    @property
    def cost(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def gradient_norm(self) -> float: ...
    @property
    def max_gap(self) -> float: ...
    @property
    def controls(self) -> npt.NDArray[np.float64]:
        """(T, nu)"""
    @property
    def states(self) -> npt.NDArray[np.float64]:
        """(T+1, nx)"""
    @property
    def gradient(self) -> npt.NDArray[np.float64]:
        """(T, nu)"""
    @property
    def feedforward(self) -> npt.NDArray[np.float64]:
        """(T, nu)"""
    @property
    def feedback(self) -> npt.NDArray[np.float64]:
        """(T, nu, nx)"""
    @property
    def trace(self) -> List[Dict[str, Any]]: ...
    @property
    def max_violation(self) -> Optional[float]: ...
    @property
    def stationarity(self) -> Optional[float]: ...
    @property
    def complementarity(self) -> Optional[float]: ...
    @property
    def multipliers(self) -> Optional[Dict[str, npt.NDArray[np.float64]]]: ...

def problems() -> List[Dict[str, Any]]:
    """Every built-in problem: name, summary, constraints, params {key: (default, doc)}."""

def problem(name: str, **params: Union[int, float, str, bool]) -> Problem:
    """A built-in problem with parameter overrides, as ``stagewise solve --set``."""

def solve(
    problem: Problem,
    method: str = "ddp",
    start: Optional[int] = None,
    controls: Optional[npt.ArrayLike] = None,
    states: Optional[npt.ArrayLike] = None,
    multipliers: Optional[Dict[str, npt.ArrayLike]] = None,
    **options: Any,
) -> SolveResult:
    """Solves ``problem`` by ``method`` from a numbered start or given controls (T, nu),
    and given states (T+1, nx, multiple shooting) and multipliers (a result's dict)."""

def reproduce(out: str = "results", quick: bool = False, only: Optional[List[str]] = None) -> List[str]:
    """Writes the report of ``stagewise reproduce`` into ``out``; returns the item ids."""

def check_derivatives(
    problem: Problem,
    t: int,
    x: Sequence[float],
    u: Sequence[float],
    w: Optional[Sequence[float]] = None,
) -> Dict[str, float]:
    """The relative error of every derivative block against central finite differences."""

def closed_loop(
    problem: Problem, result: SolveResult, noise: Optional[npt.ArrayLike] = None
) -> Dict[str, Any]:
    """The feedback u = u* + K (x - x*) of ``result`` simulated with state noise (T, nx):
    states (T+1, nx), controls (T, nu), cost."""
