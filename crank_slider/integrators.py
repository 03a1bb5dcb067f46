"""Integrators behind :func:`~crank_slider.simulate.simulate`: one interface, several schemes.

``simulate`` integrates chunk by chunk (projecting onto the closures between
chunks) and asks an :class:`Integrator` for each chunk:
``integrator.integrate(ode, (t_a, t_b), y_a, rtol=..., atol=..., events=...)``
returns a :class:`Segment`. :class:`SolveIvp` wraps any
:func:`scipy.integrate.solve_ivp` method; another scheme (an explicit fixed
step for a reduced model, a compiled loop) is a class with the same
``integrate`` method, passed as ``simulate(..., method=MyIntegrator())``.

``ode`` is a :class:`~crank_slider.dynamics.PlantODE`: ``ode(t, y)`` is the
right-hand side, ``ode.jac(t, y)`` its modal Jacobian.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["Integrator", "Segment", "SolveIvp", "as_integrator"]


@dataclass
class Segment:
    """One chunk integrated from t_a.

    Attributes
    ----------
    t_end : float
        Where the chunk stopped (s): t_b, or a terminal event's time.
    y_end : ndarray, shape (n,)
        The state there.
    sol : callable
        Dense output: ``sol(t)`` for t (shape (m,)) in [t_a, t_end] gives the
        states, shape (n, m).
    status : int
        0: reached t_b; 1: a terminal event stopped it; -1: the step failed.
    message : str
    t_events, y_events : list of ndarray
        Per event: times (k,) and states (k, n) of its zeros in the chunk.
    njev, nlu : int
        Jacobians and LU decompositions the scheme reports (0 if none).
    """

    t_end: float
    y_end: np.ndarray
    sol: Callable[[np.ndarray], np.ndarray] | None
    status: int
    message: str = ""
    t_events: list[np.ndarray] = field(default_factory=list)
    y_events: list[np.ndarray] = field(default_factory=list)
    njev: int = 0
    nlu: int = 0

    @property
    def success(self) -> bool:
        return self.status >= 0


class Integrator(Protocol):
    """What ``simulate`` needs of an integration scheme."""

    name: str

    def integrate(self, ode, t_span: tuple[float, float], y0: np.ndarray, *, rtol: float,
                  atol: np.ndarray, events: Sequence[Callable] = ()) -> Segment:
        """Integrate ``ode`` over ``t_span`` from ``y0``; events as in ``solve_ivp``."""
        ...  # pragma: no cover


_IMPLICIT = ("Radau", "BDF")  # LSODA takes neither jac_sparsity nor, here, the modal jac


class SolveIvp:
    """A :func:`scipy.integrate.solve_ivp` method as an :class:`Integrator`.

    Parameters
    ----------
    method : str
        ``"Radau"``, ``"BDF"``, ``"LSODA"``, ``"DOP853"``, ``"RK45"``, ``"RK23"``.
    jacobian : {"modal", "finite-difference"}
        For Radau and BDF: the plant's modal Jacobian (``ode.jac``:
        da/dq ~ -A K, da/dv ~ -A C) or scipy's finite differences (with the
        works' columns marked empty). "modal" needs an elastic plant; the
        rigid plant always uses finite differences.
    **options
        Passed to ``solve_ivp`` (``first_step``, ``max_step``, ``jac``, ...).
    """

    def __init__(self, method: str = "Radau", *, jacobian: str = "modal", **options: Any):
        if jacobian not in ("modal", "finite-difference"):
            raise ValueError(f"jacobian must be 'modal' or 'finite-difference', got {jacobian!r}")
        self.name = method
        self.method = method
        self.jacobian = jacobian
        self.options = options

    def __repr__(self) -> str:
        return f"SolveIvp({self.method!r}, jacobian={self.jacobian!r})"

    def _options(self, ode) -> dict:
        opts = dict(self.options)
        if self.method in _IMPLICIT and "jac" not in opts and "jac_sparsity" not in opts:
            if self.jacobian == "modal" and getattr(ode.plant, "elastic", False):
                opts["jac"] = ode.jac
            else:
                # no derivative depends on the work accumulators: their columns
                # are empty, which also spares the finite differences those columns
                n = ode.n
                sparsity = np.ones((n, n), dtype=bool)
                sparsity[:, ode.nq + ode.nv:] = False
                opts["jac_sparsity"] = sparsity
        return opts

    def integrate(self, ode, t_span, y0, *, rtol, atol, events=()) -> Segment:
        sol = solve_ivp(ode, t_span, y0, method=self.method, rtol=rtol, atol=atol,
                        dense_output=True, events=list(events) or None, **self._options(ode))
        t_ev = list(sol.t_events) if sol.t_events is not None else []
        y_ev = [np.asarray(y).reshape(-1, y0.size) for y in sol.y_events] \
            if sol.y_events is not None else []
        status = -1 if sol.status < 0 else int(sol.status)
        return Segment(float(sol.t[-1]), sol.y[:, -1].copy(), sol.sol, status, sol.message,
                       t_ev, y_ev, int(sol.njev), int(sol.nlu))


def as_integrator(method, options: dict) -> Integrator:
    """An :class:`Integrator` from ``simulate``'s ``method`` argument (a name or an object)."""
    if isinstance(method, str):
        return SolveIvp(method, **options)
    if not callable(getattr(method, "integrate", None)):
        raise TypeError("method must be a solve_ivp method name or an object with an "
                        f"integrate() method, got {method!r}")
    if options:
        raise TypeError(f"options {sorted(options)} go to the integrator's constructor when "
                        "method is an integrator object")
    return method
