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

__all__ = ["Integrator", "Segment", "SolveIvp", "FixedStepRK4", "CompiledRK4", "as_integrator",
           "CompiledDOP853", "CompiledRadau"]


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
    nproj : int
        Steps after which the state was projected onto the closures
        (``SolveIvp(project_tol=...)``; 0 otherwise).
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
    nproj: int = 0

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


def _lapack_radau():
    """scipy's Radau with its dense LU factorisations and solves called straight
    through LAPACK (``getrf`` / ``getrs``) instead of ``scipy.linalg.lu_factor`` /
    ``lu_solve``, whose argument checks and array-API wrapper cost more than
    the solve itself at n = 113: same process, one BLAS thread, real solve 43
    -> 9 us, complex 104 -> 41 us, real LU 276 -> 190 us, complex 469 -> 344
    us; the same numbers (0.0 difference in the solutions). Everything else,
    step control and dense output included, is scipy's own."""
    from scipy.integrate import Radau
    from scipy.linalg.lapack import get_lapack_funcs
    from scipy.sparse import issparse

    probe_r, probe_c = np.zeros((1, 1)), np.zeros((1, 1), dtype=complex)
    getrf_r, getrs_r = get_lapack_funcs(("getrf", "getrs"), (probe_r,))
    getrf_c, getrs_c = get_lapack_funcs(("getrf", "getrs"), (probe_c,))

    class LapackRadau(Radau):
        def __init__(self, *args, projector=None, **kwargs):
            super().__init__(*args, **kwargs)
            # projector(t, y) -> projected y, or None where y is close enough to
            # the closures: applied after each accepted step
            self._projector = projector
            self.nproj = 0
            if issparse(self.J):  # pragma: no cover - the plant's Jacobians are dense
                return

            def lu(a):
                self.nlu += 1
                if np.iscomplexobj(a):
                    lu_, piv, _ = getrf_c(a, overwrite_a=True)
                    return lu_, piv, getrs_c
                lu_, piv, _ = getrf_r(a, overwrite_a=True)
                return lu_, piv, getrs_r

            def solve_lu(lu_piv, rhs):
                lu_, piv, getrs = lu_piv
                return getrs(lu_, piv, rhs)[0]

            self.lu = lu
            self.solve_lu = solve_lu

        def _step_impl(self):
            ok, msg = super()._step_impl()
            if ok and self._projector is not None:
                y = self._projector(self.t, self.y)
                if y is not None:
                    # the step's dense output keeps the unprojected end (its
                    # samples are within the projection tolerance of the
                    # closures); the next step starts on them, with f there
                    self.y = y
                    self.f = self.fun(self.t, y)
                    self.nproj += 1
            return ok, msg

    return LapackRadau


_LAPACK_RADAU = None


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
    carry_step : bool
        Start each chunk that continues the previous one with its last step
        (default True; see :meth:`integrate`).
    lapack : bool
        Radau only: its dense LU factorisations and solves straight through
        LAPACK (default True; the same numbers, 1.4-4.6 times cheaper calls,
        see ``_lapack_radau``). False: scipy's Radau exactly as it ships.
    **options
        Passed to ``solve_ivp`` (``first_step``, ``max_step``, ``jac``, ...).
    """

    def __init__(self, method: str = "Radau", *, jacobian: str = "modal",
                 carry_step: bool = True, lapack: bool = True,
                 project_tol: float | None = None, **options: Any):
        if jacobian not in ("modal", "finite-difference"):
            raise ValueError(f"jacobian must be 'modal' or 'finite-difference', got {jacobian!r}")
        self.name = method
        self.method = method
        self.jacobian = jacobian
        self.carry_step = bool(carry_step)
        self.lapack = bool(lapack)
        if project_tol is not None and not (isinstance(project_tol, (int, float))
                                            and 0 < project_tol < 1e-3):
            raise ValueError(f"project_tol must be a closure error in m in (0, 1e-3) or None, "
                             f"got {project_tol!r}")
        self.project_tol = project_tol
        self.options = options
        # (ode, t_end, last step) of the last chunk: the next chunk of the same
        # run starts with that step instead of scipy's initial-step guess
        self._last: tuple[Any, float, float] | None = None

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
        """One chunk by ``solve_ivp``.

        With ``carry_step`` (default) a chunk that continues the previous one
        (same ``ode``, starting where it ended) starts with its last accepted
        step (capped at the chunk's length) instead of scipy's initial-step
        estimate, from which Radau climbed again at every projection.
        """
        opts = self._options(ode)
        t_a, t_b = float(t_span[0]), float(t_span[1])
        last = self._last
        if (self.carry_step and last is not None and "first_step" not in opts
                and last[0] is ode and abs(last[1] - t_a) <= 1e-12 * max(1.0, abs(t_a))):
            opts["first_step"] = min(last[2], t_b - t_a)
        method = self.method
        nproj = [0]
        if method == "Radau" and self.lapack:
            global _LAPACK_RADAU
            if _LAPACK_RADAU is None:
                _LAPACK_RADAU = _lapack_radau()
            method = _LAPACK_RADAU
            if self.project_tol is not None and hasattr(ode, "project_if_off"):
                tol = self.project_tol

                def projector(t, y):
                    out = ode.project_if_off(y, tol)
                    if out is not None:
                        nproj[0] += 1
                    return out

                opts["projector"] = projector
        sol = solve_ivp(ode, t_span, y0, method=method, rtol=rtol, atol=atol,
                        dense_output=True, events=list(events) or None, **opts)
        ts = getattr(sol.sol, "ts", None)
        if ts is not None and len(ts) >= 2 and sol.status == 0:
            # the last step ends at t_b exactly (clipped): the one before it
            # is the solver's own choice when there are several
            h = float(ts[-1] - ts[-2]) if len(ts) < 3 else float(max(ts[-1] - ts[-2],
                                                                       ts[-2] - ts[-3]))
            self._last = (ode, float(sol.t[-1]), h)
        else:
            self._last = None
        t_ev = list(sol.t_events) if sol.t_events is not None else []
        y_ev = [np.asarray(y).reshape(-1, y0.size) for y in sol.y_events] \
            if sol.y_events is not None else []
        status = -1 if sol.status < 0 else int(sol.status)
        return Segment(float(sol.t[-1]), sol.y[:, -1].copy(), sol.sol, status, sol.message,
                       t_ev, y_ev, int(sol.njev), int(sol.nlu), nproj[0])


def _event_hit(ev, g_old: float, g_new: float, dense, t_lo: float, t_hi: float, found: list,
               ys_found: list, stop_at):
    """Record ``ev``'s zero in [t_lo, t_hi] if its values g_old -> g_new cross in its
    ``direction`` (located by Brent's method on ``dense``, the step's dense output);
    return the earliest terminal stop (t, y) so far (``stop_at`` or this zero)."""
    d = getattr(ev, "direction", 0)
    crossed = (g_old < 0 <= g_new and d >= 0) or (g_old > 0 >= g_new and d <= 0)
    if not crossed or g_old == 0:
        return stop_at
    from scipy.optimize import brentq

    te = brentq(lambda tt: float(ev(tt, dense(tt)[:, 0])), t_lo, t_hi,
                xtol=1e-14 * max(1.0, abs(t_hi)))
    ye = dense(te)[:, 0]
    found.append(te)
    ys_found.append(ye)
    term = getattr(ev, "terminal", False)
    count = (1 if term else 0) if isinstance(term, (bool, np.bool_)) else int(term)
    if count and len(found) >= count and (stop_at is None or te < stop_at[0]):
        return (te, ye)
    return stop_at


#: how many extra right-hand sides an aligned chunk may cost per output sample it puts on a
#: step end (a sample's signals computed apart cost about one right-hand side and a fifth)
ALIGN_RHS_PER_SAMPLE = 1.2

#: how much longer than the given step an aligned chunk's step may be: 5 %, so omega * step
#: stays within 2.1 of RK4's 2.83 stability limit at the reduced plant's default margin of
#: 2.0. Without it a top mode a few per cent above the one that makes the step half a
#: degree at 1432 rpm (5.54 kHz with the corrected crank against 5.2 kHz) needs three steps
#: a degree to align, beyond the cost bound, and every sample's signals are computed apart
ALIGN_MAX_STRETCH = 1.05


def _rk4_step_count(step: float, t_a: float, t_b: float, times=None) -> int:
    """Steps of a fixed-step RK4 chunk (t_a, t_b): ``ceil((t_b - t_a) / step)``, or, given
    the run's output times, a count whose step ends fall on every output time in
    (t_a, t_b] (to 1e-9 of a step): the smallest from that one up, at a cost of at most
    :data:`ALIGN_RHS_PER_SAMPLE` right-hand sides per such sample (4 a step), else the
    largest below it whose step is at most :data:`ALIGN_MAX_STRETCH` times `step`. The
    loop's own step-end evaluations then give the samples' signals."""
    span = t_b - t_a
    n0 = max(1, int(np.ceil(span / step - 1e-9)))
    if times is None:
        return n0
    lo, hi = np.searchsorted(times, [t_a, t_b], side="right")
    inside = np.asarray(times[lo:hi], dtype=float) - t_a
    if inside.size == 0:
        return n0
    n_max = n0 + int(ALIGN_RHS_PER_SAMPLE * inside.size / 4.0)
    n_min = max(1, int(np.ceil(span / (step * ALIGN_MAX_STRETCH) - 1e-9)))
    frac = inside / span
    # the given step or shorter first; a longer one only when none of those aligns
    # (then the least stretch). Every candidate tested at once (the same products
    # frac * n): one loop over them in Python was 0.3-0.5 ms a chunk, a few per cent
    # of a reduced-plant cycle, ~30 candidates a 90-degree chunk at 1432 rpm
    # (in blocks of at most ~64 k products: a long chunk of dense samples has many)
    ns = np.concatenate([np.arange(n0, n_max + 1), np.arange(n0 - 1, n_min - 1, -1)])
    block = max(1, 65536 // frac.size)
    for b in range(0, ns.size, block):
        nb = ns[b:b + block]
        x = nb.astype(float)[:, None] * frac[None, :]
        hit = np.flatnonzero(np.all(np.abs(x - np.rint(x)) <= 1e-9, axis=1))
        if hit.size:
            return int(nb[hit[0]])
    return n0


def _step_end_indices(t_a: float, t_b: float, n: int, times) -> np.ndarray:
    """Indices (0..n) of the step ends of (t_a, t_b) in n steps that are output times
    (to 1e-9 of a step), ascending and unique."""
    if times is None:
        return np.zeros(0, dtype=np.int64)
    tol = 1e-9 * (t_b - t_a) / n
    lo = np.searchsorted(times, t_a - tol, side="left")
    hi = np.searchsorted(times, t_b + tol, side="right")
    x = (np.asarray(times[lo:hi], dtype=float) - t_a) / (t_b - t_a) * n
    j = np.rint(x)
    ok = (np.abs(x - j) <= 1e-9) & (j >= 0) & (j <= n)
    j = j[ok].astype(np.int64)
    if j.size < 2:
        return j
    if np.all(j[1:] >= j[:-1]):  # ascending times (simulate's): drop the repeats
        return j[np.concatenate(([True], j[1:] != j[:-1]))]
    return np.unique(j)


class FixedStepRK4:
    """Classical 4th-order Runge-Kutta at a fixed step: the explicit scheme of the reduced plant.

    Each chunk ``(t_a, t_b)`` is cut into ``ceil((t_b - t_a) / step)`` equal
    steps; four right-hand sides a step (plus one at the chunk's end for the
    dense output). Dense output is the cubic Hermite interpolant of the step
    ends' states and derivatives (4th-order steps, 3rd-order in between).
    Events as in ``solve_ivp``: a sign change of ``g`` between step ends (in
    the event's ``direction``) is located by Brent's method on the dense
    output; a terminal one ends the chunk there. ``rtol`` and ``atol`` are
    accepted and ignored (no error control: the step is the accuracy knob).

    Parameters
    ----------
    step : float
        Step in s, > 0. RK4 is stable for undamped modes up to
        omega * step = 2.83; :attr:`CrankSlider.default_integrator` picks it
        from the reduced plant's highest coupled mode.
    align_outputs : bool
        Adjust the step of a chunk (longer by at most
        :data:`ALIGN_MAX_STRETCH`, or shorter at a cost of at most
        :data:`ALIGN_RHS_PER_SAMPLE` right-hand sides per sample) so that its
        step ends fall on the run's
        output times (``ode.output_times``, which ``simulate`` sets), as
        :class:`CompiledRK4` does by default; default False (the same steps
        with any output grid).
    """

    name = "RK4"

    def __init__(self, step: float, *, align_outputs: bool = False) -> None:
        if not (isinstance(step, (int, float)) and np.isfinite(step) and 0 < step < 1e-2):
            raise ValueError(f"step must be a time step in s in (0, 0.01), got {step!r}")
        self.step = float(step)
        self.align_outputs = bool(align_outputs)

    def __repr__(self) -> str:
        extra = ", align_outputs=True" if self.align_outputs else ""
        return f"FixedStepRK4(step={self.step:.4g}{extra})"

    def _steps(self, ode, t_a: float, t_b: float) -> int:
        times = getattr(ode, "output_times", None) if self.align_outputs else None
        return _rk4_step_count(self.step, t_a, t_b, times)

    def integrate(self, ode, t_span, y0, *, rtol=None, atol=None, events=()) -> Segment:
        t_a, t_b = float(t_span[0]), float(t_span[1])
        n = self._steps(ode, t_a, t_b)
        h = (t_b - t_a) / n
        ts = [t_a]
        ys = [np.array(y0, dtype=float)]
        f = ode(t_a, ys[0])
        fs = [f]
        events = list(events)
        g_prev = [float(ev(t_a, ys[0])) for ev in events]
        t_ev: list[list[float]] = [[] for _ in events]
        y_ev: list[list[np.ndarray]] = [[] for _ in events]
        status, message = 0, "reached the end of the chunk"
        y = ys[0]
        for k in range(n):
            t = t_a + k * h
            k1 = f
            k2 = ode(t + 0.5 * h, y + 0.5 * h * k1)
            k3 = ode(t + 0.5 * h, y + 0.5 * h * k2)
            k4 = ode(t + h, y + h * k3)
            y = y + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
            t_new = t_b if k == n - 1 else t_a + (k + 1) * h
            if not np.all(np.isfinite(y)):
                return Segment(ts[-1], ys[-1], _Hermite(ts, ys, fs), -1,
                               f"non-finite state at t = {t_new:.6g} s (step {h:.3g} s "
                               "beyond the stability limit?)")
            f = ode(t_new, y)
            ts.append(t_new)
            ys.append(y)
            fs.append(f)
            stop_at = None
            for i, ev in enumerate(events):
                g_new = float(ev(t_new, y))
                g_old = g_prev[i]
                g_prev[i] = g_new
                stop_at = _event_hit(ev, g_old, g_new, _Hermite(ts[-2:], ys[-2:], fs[-2:]),
                                     ts[-2], t_new, t_ev[i], y_ev[i], stop_at)
            if stop_at is not None:
                te, ye = stop_at
                sol = _Hermite(ts, ys, fs)
                return Segment(te, ye, sol, 1, "a termination event occurred",
                               [np.array(x) for x in t_ev],
                               [np.array(x).reshape(-1, y.size) for x in y_ev])
        return Segment(t_b, y.copy(), _Hermite(ts, ys, fs), status, message,
                       [np.array(x) for x in t_ev],
                       [np.array(x).reshape(-1, y.size) for x in y_ev])


@dataclass
class _ChunkStart:
    """A compiled chunk's start (:meth:`_CompiledKernelCache._chunk_start`): the kernel,
    the span (s), the initial state (n,), the carried first step (s, or None) and the
    events' handler."""

    rk: Any
    t_a: float
    t_b: float
    y0: np.ndarray
    first: float | None
    evs: _StepEvents


class _CompiledKernelCache:
    """What CompiledRK4 and CompiledDOP853 share: the compiled kernel of a PlantODE, made
    once per PlantODE and remembered with the reason when there is none, and the
    chunk counts ``simulate`` reports."""

    fallback_reason: str | None
    _cache_name = ""                 # the PlantODE attribute the kernel is kept under
    _state_fallback: str | None = None  # the reason of a Python chunk with a kernel present

    def _unsuitable(self, plant) -> str | None:  # pragma: no cover - overridden
        raise NotImplementedError

    @staticmethod
    def _kernels():  # pragma: no cover - overridden
        """The compiled kernels' dict, None without numba."""
        raise NotImplementedError

    def _make_kernel(self, ode):  # pragma: no cover - overridden
        raise NotImplementedError

    def kernel(self, ode):
        """The compiled kernel of ``ode`` (made once per PlantODE), or None with
        :attr:`fallback_reason` set."""
        cache = ode.__dict__.get(self._cache_name)
        if cache is not None:
            self.fallback_reason = cache[1]
            return cache[0]
        from . import force_kernels as fk

        kern, reason = None, self._unsuitable(ode.plant)
        if reason is None and self._kernels() is None:
            reason = "numba is not available"
        if reason is None:
            try:
                kern = self._make_kernel(ode)
            except fk.ForcingNotCompilable as exc:
                reason = f"forcing not compilable: {exc.reason}"
        ode.__dict__[self._cache_name] = (kern, reason)
        self.fallback_reason = reason
        return kern

    def _chunk_start(self, ode, t_span, y0, rtol, atol, events
                     ) -> tuple[Segment | None, _ChunkStart | None]:
        """What CompiledDOP853 and CompiledRadau do before their loop: the compiled kernel
        or, without one, the chunk run in Python (``self._python``), counted either way;
        an empty span (t_a == t_b) as ``solve_ivp`` ends it (success, one point: the
        compiled loops' initial-step rule gives h0 = 0 there, which they reported as a
        too-small step); the carried first step of a chunk that continues the previous
        one (``self._last``); the events' :class:`_StepEvents`.

        Returns
        -------
        (segment, None)
            The chunk is done (Python fallback or empty span).
        (None, start)
            Run the compiled loop from ``start`` (:class:`_ChunkStart`).
        """
        rk = self.kernel(ode)
        if rk is None:
            _chunk_counts(ode)[1] += 1
            return self._python.integrate(ode, t_span, y0, rtol=rtol, atol=atol,
                                          events=events), None
        _chunk_counts(ode)[0] += 1
        t_a, t_b = float(t_span[0]), float(t_span[1])
        y0 = np.asarray(y0, dtype=float)
        n = y0.size
        if t_b == t_a:
            return Segment(t_b, y0.copy(), _Hermite(np.array([t_a]), y0[None, :].copy(),
                                                    np.zeros((1, n))), 0,
                           "The solver successfully reached the end of the integration "
                           "interval.", [np.zeros(0) for _ in events],
                           [np.zeros((0, n)) for _ in events]), None
        last = self._last
        first = None
        if last is not None and last[0] is ode and abs(last[1] - t_a) <= 1e-12 * max(1.0,
                                                                                    abs(t_a)):
            first = min(last[2], t_b - t_a)
        return None, _ChunkStart(rk, t_a, t_b, y0, first, _StepEvents(events, t_a, y0, rk))

    def _carry(self, ode, ts: np.ndarray) -> None:
        """Remember a finished chunk's last step for the next chunk, as SolveIvp does: the
        last step ends at t_b (clipped); the one before it is the solver's own choice
        when there are several."""
        h = float(ts[-1] - ts[-2]) if ts.size < 3 else float(max(ts[-1] - ts[-2],
                                                                  ts[-2] - ts[-3]))
        self._last = (ode, float(ts[-1]), h)

    def run_info(self, ode) -> dict:
        """Stats for ``simulate``: ``compiled`` (every chunk compiled), the chunks run each
        way and, if any ran in Python, why."""
        self.kernel(ode)
        done = _chunk_counts(ode)
        out = {"compiled": done[1] == 0 and done[0] > 0, "compiled_chunks": done[0],
               "python_chunks": done[1]}
        if done[1]:
            out["compiled_fallback"] = self.fallback_reason or self._state_fallback
        return out


class CompiledRK4(_CompiledKernelCache):
    """:class:`FixedStepRK4` with the steps in compiled code: the reduced plant's default.

    The same scheme, steps, dense output and events as :class:`FixedStepRK4`;
    each chunk's steps run in one call of
    :func:`crank_slider.reduced_kernel.rk4_steps` (numba) on the reduced state
    ``(z, z_dot, works)`` (``q = T z``: RK4 is linear, so the states are the
    Python scheme's to rounding), and ``simulate`` takes the output signals
    from :meth:`signals` (compiled too). Where the plant is not reduced, the
    forcing does not compile (a user gas model or load function: the reason
    is in :attr:`fallback_reason`), numba is missing or the state is not in
    the basis' subspace, a chunk runs on :class:`FixedStepRK4` instead.

    Events: an event with a ``linear`` attribute ``(indices, weights,
    const)`` (g = weights @ y[indices] + const, as the crank-angle and
    crank-speed events of :mod:`crank_slider.events` and simulate's stall
    guard carry) is evaluated on the step ends' states vectorised; any other
    event is called at every step end (Python, slower); zeros are located by
    Brent's method on the dense output, as in :class:`FixedStepRK4`.

    Output signals: with ``align_outputs`` (the default) each chunk's step
    is shortened (or, when no shorter one does, lengthened by at most
    :data:`ALIGN_MAX_STRETCH`) where that puts its step ends on the run's output times
    (``ode.output_times``, set by ``simulate``; see :class:`FixedStepRK4`),
    and the loop writes those samples' signals from the right-hand side it
    evaluates at each step end anyway (``ode.output_signals``);
    :meth:`signals` then recomputes only the samples that are not step ends
    of the run (an event's state, a grid the steps cannot meet).

    Parameters
    ----------
    step : float
        Step in s, in (0, 0.01): the longest step, but for an aligned chunk's
        stretch of at most :data:`ALIGN_MAX_STRETCH` (5 %: keep omega * step
        at least 5 % inside RK4's 2.83 when choosing it).
    align_outputs : bool
        Put the step ends on the output times where it pays (default True).
    """

    name = "RK4"

    def __init__(self, step: float, *, align_outputs: bool = True) -> None:
        self._python = FixedStepRK4(step, align_outputs=align_outputs)
        self.step = self._python.step
        self.align_outputs = self._python.align_outputs
        self.fallback_reason: str | None = None

    def __repr__(self) -> str:
        extra = "" if self.align_outputs else ", align_outputs=False"
        return f"CompiledRK4(step={self.step:.4g}{extra})"

    _cache_name = "_compiled_rk4"
    _state_fallback = "state outside the basis"

    def run_info(self, ode) -> dict:
        """The stats of :class:`_CompiledKernelCache` and ``aligned_steps``: the compiled
        chunks whose step ``align_outputs`` chose so that every output time inside the
        chunk is a step end (the step, and so the trajectory, then depends on the
        output grid: by ~2.5e-4 of the modal amplitudes at 1432 rpm, within the
        accuracy criterion's 1e-3), and ``form``: the right-hand side the chunks ran,
        "floating" or "exact" (the compiled kernel's, :attr:`ReducedKernel.form
        <crank_slider.reduced_kernel.ReducedKernel.form>`; chunks run in Python run the
        exact form), "floating + exact" for a run that mixed them."""
        out = super().run_info(ode)
        out["aligned_steps"] = int(ode.__dict__.get("_rk4_aligned_chunks", 0))
        kern = self.kernel(ode)
        compiled, python = _chunk_counts(ode)
        forms = []
        if kern is not None and compiled:
            forms.append(kern.form)
        if python and "exact" not in forms:
            forms.append("exact")
        if forms:
            out["form"] = " + ".join(forms)
        return out

    def _unsuitable(self, plant) -> str | None:
        return "not a reduced plant" if getattr(plant, "basis", None) is None else None

    @staticmethod
    def _kernels():
        from .reduced_kernel import kernels

        return kernels()

    def _make_kernel(self, ode):
        from .reduced_kernel import ReducedKernel

        return ReducedKernel(ode.plant, ode.forcing)

    def signals(self, ode, t, q, v) -> dict | None:
        """Every output signal at the samples, compiled; None where :meth:`kernel` is None.

        Samples that are step ends of this run's compiled chunks (the same time,
        and the same positions and velocities to 1e-12 of their size) take the row
        the loop wrote there; the others are computed now
        (:meth:`ReducedKernel.signal_array`)."""
        from .reduced_kernel import SIGNAL_NAMES

        rk = self.kernel(ode)
        if rk is None or t.size == 0:
            return None
        t = np.asarray(t, dtype=float)
        out = np.empty((t.size, len(SIGNAL_NAMES)))
        done = np.zeros(t.size, dtype=bool)
        rows = ode.__dict__.pop("_rk4_signal_rows", None)
        if rows:
            tr_ = np.concatenate([r[0] for r in rows])
            yr = np.concatenate([r[1] for r in rows])
            sr = np.concatenate([r[2] for r in rows])
            if not np.all(tr_[1:] >= tr_[:-1]):
                # the chunks of a run go forward and write their rows in order: sorted
                # already but for rows out of order
                order = np.argsort(tr_, kind="stable")
                tr_, yr, sr = tr_[order], yr[order], sr[order]
            nq = q.shape[1]
            tol_t = 1e-9 * self.step
            lo = np.searchsorted(tr_, t - tol_t, side="left")
            hi = np.searchsorted(tr_, t + tol_t, side="right")
            # a chunk boundary's time has two rows (the chunk's end, the next chunk's
            # projected start): the sample takes the one with its state (the dense output
            # at a step end: the same to rounding), within 1e-12 of the state's size
            i = np.flatnonzero(hi > lo)
            qi, vi = q[i], v[i]
            qs = 1e-12 * np.maximum(1.0, np.max(np.abs(qi), axis=1))
            vs = 1e-12 * np.maximum(1.0, np.max(np.abs(vi), axis=1))
            best = np.full(i.size, np.inf)
            lo_i, hi_i = lo[i], hi[i]
            pick = lo_i.copy()
            yq, yv = yr[:, :nq], yr[:, nq:2 * nq]
            for off in range(int(np.max(hi_i - lo_i, initial=0))):
                # only the samples with a row at this offset (all at 0; at 1 those on a
                # chunk boundary): the comparisons of the others were thrown away
                s = np.flatnonzero(lo_i + off < hi_i)
                j = lo_i[s] + off
                err = np.maximum(np.max(np.abs(yq[j] - qi[s]), axis=1) / qs[s],
                                 np.max(np.abs(yv[j] - vi[s]), axis=1) / vs[s])
                better = err < best[s]
                best[s[better]] = err[better]
                pick[s[better]] = j[better]
            ok = best <= 1.0
            out[i[ok]] = sr[pick[ok]]
            done[i[ok]] = True
        rest = np.flatnonzero(~done)
        if rest.size:
            out[rest] = rk.signal_array(t[rest], q[rest], v[rest])
        ode.__dict__["_rk4_signals_from_steps"] = int(done.sum())
        return {k: out[:, j].copy() for j, k in enumerate(SIGNAL_NAMES)}

    def integrate(self, ode, t_span, y0, *, rtol=None, atol=None, events=()) -> Segment:

        from .dynamics import BudgetExceeded

        rk = self.kernel(ode)
        yz0 = None if rk is None else rk.to_reduced(np.asarray(y0, dtype=float))
        if yz0 is None:
            _chunk_counts(ode)[1] += 1
            return self._python.integrate(ode, t_span, y0, rtol=rtol, atol=atol, events=events)
        _chunk_counts(ode)[0] += 1
        t_a, t_b = float(t_span[0]), float(t_span[1])
        n = self._python._steps(ode, t_a, t_b)
        h = (t_b - t_a) / n
        # the budget as PlantODE counts it: four right-hand sides a step, one at the start
        ode.nfev += 4 * n + 1
        if ode.max_nfev is not None and ode.nfev > ode.max_nfev:
            raise BudgetExceeded(f"{ode.nfev} right-hand sides (budget max_nfev = "
                                 f"{ode.max_nfev}) at t = {t_a:.6g} s")
        times = getattr(ode, "output_times", None)
        want = times is not None and getattr(ode, "output_signals", False)
        sig_idx = _step_end_indices(t_a, t_b, n, times if want else None)
        if times is not None and self.align_outputs:
            # stats["aligned_steps"]: chunks whose step ends meet every output time in
            # (t_a, t_b] (the step chosen from the output grid, see run_info)
            lo, hi = np.searchsorted(times, [t_a, t_b], side="right")
            inside = _step_end_indices(t_a, t_b, n, times[lo:hi])
            if hi > lo and inside.size == hi - lo:
                ode.__dict__["_rk4_aligned_chunks"] = \
                    ode.__dict__.get("_rk4_aligned_chunks", 0) + 1
        if sig_idx.size:
            status, k, _, _, yf, ff, sig = rk.steps_signals(t_a, t_b, n, yz0, sig_idx)
            ok = sig_idx <= k
            t_rows = t_a + h * sig_idx[ok]
            t_rows[sig_idx[ok] == n] = t_b
            ode.__dict__.setdefault("_rk4_signal_rows", []).append(
                (t_rows, yf[sig_idx[ok]], sig[ok]))
        else:
            status, k, _, _, yf, ff = rk.steps(t_a, t_b, n, yz0)
        if ode.wall_over():
            raise BudgetExceeded(f"wall time above the budget max_wall_time = "
                                 f"{ode.max_wall_time:.3g} s at t = {t_b:.6g} s")
        ts = t_a + h * np.arange(k + 1, dtype=float)
        if k == n:
            ts[-1] = t_b
        yf, ff = yf[:k + 1], ff[:k + 1]
        events = list(events)
        gs = [_event_values(ev, ts, yf, rk) for ev in events]
        t_ev: list[list[float]] = [[] for _ in events]
        y_ev: list[list[np.ndarray]] = [[] for _ in events]
        # the steps where some event changes sign (the test below decides), in order
        cand = np.zeros(k + 1, dtype=bool)
        for g in gs:
            cand[1:] |= ((g[:-1] < 0) & (g[1:] >= 0)) | ((g[:-1] > 0) & (g[1:] <= 0))
        for j in np.flatnonzero(cand):
            stop_at = None
            for i, ev in enumerate(events):
                stop_at = _event_hit(ev, gs[i][j - 1], gs[i][j],
                                     rk.dense(ts[j - 1:j + 1], yf[j - 1:j + 1], ff[j - 1:j + 1]),
                                     ts[j - 1], ts[j], t_ev[i], y_ev[i], stop_at)
            if stop_at is not None:
                te, ye = stop_at
                return Segment(te, ye, rk.dense(ts[:j + 1], yf[:j + 1], ff[:j + 1]), 1,
                               "a termination event occurred", [np.array(x) for x in t_ev],
                               [np.array(x).reshape(-1, yf.shape[1]) for x in y_ev])
        t_evs = [np.array(x) for x in t_ev]
        y_evs = [np.array(x).reshape(-1, yf.shape[1]) for x in y_ev]
        if status == -1:
            return Segment(ts[-1], yf[-1], rk.dense(ts, yf, ff), -1,
                           f"non-finite state at t = {ts[-1] + h:.6g} s (step {h:.3g} s "
                           "beyond the stability limit?)", t_evs, y_evs)
        if status == -2:
            return Segment(ts[-1], yf[-1], rk.dense(ts, yf, ff), -1,
                           f"singular reduced KKT matrix near t = {ts[-1]:.6g} s", t_evs, y_evs)
        return Segment(t_b, yf[-1].copy(), rk.dense(ts, yf, ff), 0,
                       "reached the end of the chunk", t_evs, y_evs)


def _chunk_counts(ode) -> list[int]:
    """[compiled, Python] chunks run so far on ``ode`` (one PlantODE per simulate run)."""
    return ode.__dict__.setdefault("_compiled_rk4_chunks", [0, 0])


def _event_values(ev, ts: np.ndarray, ys: np.ndarray, holder=None) -> np.ndarray:
    """g at the step ends (m,): vectorised for an event with ``linear = (indices, weights,
    const)`` (its dense coefficients remembered on ``holder``), else one call per
    step end."""
    lin = getattr(ev, "linear", None)
    if lin is None:
        return np.array([float(ev(t, y)) for t, y in zip(ts, ys, strict=True)])
    cache = holder.__dict__.setdefault("_event_rows", {}) if holder is not None else {}
    hit = cache.get(id(lin))
    if hit is None or hit[0] is not lin or hit[1].size != ys.shape[1]:
        idx, w, c = lin
        row = np.zeros(ys.shape[1])
        np.add.at(row, np.asarray(idx), np.asarray(w, dtype=float))
        hit = (lin, row, float(c))
        cache[id(lin)] = hit
    return ys @ hit[1] + hit[2]


class _Hermite:
    """Piecewise cubic Hermite interpolant through (t_k, y_k, f_k); call with times (m,)
    (or a scalar) to get states (n, m)."""

    def __init__(self, ts, ys, fs) -> None:
        self.t = np.asarray(ts, dtype=float)
        self.y = np.asarray(ys, dtype=float)
        self.f = np.asarray(fs, dtype=float)

    def __call__(self, t) -> np.ndarray:
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if self.t.size == 1:
            return np.repeat(self.y[:1].T, tt.size, axis=1)
        k = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, self.t.size - 2)
        h = self.t[k + 1] - self.t[k]
        s = ((tt - self.t[k]) / h)[:, None]
        h = h[:, None]
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        out = (h00 * self.y[k] + h10 * h * self.f[k] + h01 * self.y[k + 1]
               + h11 * h * self.f[k + 1])
        return out.T


class _StepEvents:
    """``solve_ivp``'s event handling on the steps of a compiled loop (CompiledDOP853,
    CompiledRadau): scipy's own ``prepare_events``, ``find_active_events`` and
    ``handle_events`` on each step's dense output, with the event values at the step
    ends vectorised for an event with a ``linear`` attribute (:func:`_event_values`).

    Terminal events with a linear form become the loop's stop rows (:attr:`stop`: it
    pauses after the step where one changes sign); with any other terminal event the
    loop runs in batches of 4 steps (:meth:`batch`). :attr:`hit` holds (t, step's
    dense output) of the terminal zero that ended the run, if any."""

    def __init__(self, events, t_a: float, y0: np.ndarray, holder) -> None:
        from scipy.integrate._ivp.ivp import prepare_events

        events = list(events)
        self.n_user = len(events)
        self.t_ev: list[list[float]] = [[] for _ in events]
        self.y_ev: list[list[np.ndarray]] = [[] for _ in events]
        self.stop = None
        self.hit: list = []
        self._holder = holder
        self.events = events
        self._term, self._lin = [], []
        if not events:
            return
        events, self.max_events, self.direction = prepare_events(events)
        self.events = events
        self.count = np.zeros(len(events))
        self.g_last = np.array([float(_event_values(ev, np.array([t_a]), y0[None, :],
                                                    holder)[0]) for ev in events])
        n = y0.size
        term = [i for i in range(len(events)) if np.isfinite(self.max_events[i])]
        lin = [i for i in term if getattr(events[i], "linear", None) is not None]
        self._term, self._lin = term, lin
        if lin:
            rows = np.zeros((len(lin), n))
            for r, i in enumerate(lin):
                idx, wts, _ = events[i].linear
                np.add.at(rows[r], np.asarray(idx), np.asarray(wts, dtype=float))
            self.stop = (rows, np.array([float(events[i].linear[2]) for i in lin]),
                         self.direction[lin])
        self.only_stops = len(lin) == len(events)

    def batch(self, default: int) -> int:
        """Steps per kernel call: 4 where a terminal event is not a stop row, else default."""
        return 4 if self.events and len(self._term) > len(self._lin) else default

    def on_batch(self, ts_b, yold_b, y_b, dense, paused: bool) -> bool:
        """solve_ivp's event handling on one kernel call's steps (ts_b (m + 1,) from the
        previous step end, their start states yold_b (m, n), the end state y_b, ``dense()``
        their dense output with ``.step(j)``), in order; True where a terminal event
        ends the run. Where every event is a stop row, a batch the loop did not pause
        has no sign change (the loop applied find_active_events' test)."""
        from scipy.integrate._ivp.ivp import find_active_events, handle_events

        events, holder, g_last = self.events, self._holder, self.g_last
        if self.only_stops and not paused:
            g_last[:] = [float(_event_values(ev, ts_b[-1:], y_b[None, :], holder)[0])
                         for ev in events]
            return False
        ends = np.vstack([yold_b[1:], y_b[None, :]])
        gs = np.array([_event_values(ev, ts_b[1:], ends, holder) for ev in events])
        gs = np.hstack([g_last[:, None], gs])  # (ne, m + 1)
        g_last[:] = gs[:, -1]
        up = (gs[:, :-1] <= 0) & (gs[:, 1:] >= 0)
        down = (gs[:, :-1] >= 0) & (gs[:, 1:] <= 0)
        d = self.direction[:, None]
        mask = (up & (d > 0)) | (down & (d < 0)) | ((up | down) & (d == 0))
        cand = np.flatnonzero(mask.any(axis=0))
        if not cand.size:
            return False
        batch = dense()
        for j in cand:
            active = find_active_events(gs[:, j], gs[:, j + 1], self.direction)
            step = batch.step(j)
            self.count[active] += 1
            idx, roots, terminate = handle_events(step, events, active, self.count,
                                                  self.max_events, ts_b[j], ts_b[j + 1])
            for e, te in zip(idx, roots, strict=True):
                self.t_ev[e].append(float(te))
                self.y_ev[e].append(step(te))
            if terminate:
                self.hit.append((float(roots[-1]), step))
                return True
        return False

    def restart(self, t: float, y: np.ndarray) -> None:
        """The event values carried to the next step taken at (t, y) (s, (n,)): after a
        step projection the next step starts at the projected state, not at the end
        of the last step's dense output."""
        if self.events:
            self.g_last[:] = [float(_event_values(ev, np.array([t]), y[None, :],
                                                  self._holder)[0]) for ev in self.events]

    def found(self, n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(t_events, y_events) as Segment holds them: per event (k,) and (k, n)."""
        return ([np.array(x) for x in self.t_ev],
                [np.array(x).reshape(-1, n) for x in self.y_ev])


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


class CompiledDOP853(_CompiledKernelCache):
    """scipy's DOP853 with its step loop and right-hand side compiled: the rigid plant's default.

    The same run as :class:`SolveIvp` ``("DOP853")`` (carry_step on): each
    chunk is one call of :func:`crank_slider.dop853_kernel.dop853_run`
    (numba), scipy's DOP853 step for step - the tableau imported from scipy,
    its initial-step selection, error norm, step-size control and dense
    output - on the rigid plant's compiled right-hand side
    (:func:`crank_slider.reduced_kernel.reduced_rhs` on the plant's own
    Pinocchio model exported with the identity basis; the state is
    ``PlantODE``'s ``(q, v, works)``). Only the order of the floating-point
    sums differs from scipy's, so the accepted steps and right-hand sides are
    scipy's and the states agree to rounding (``tests/test_compiled_dop853.py``).
    A chunk that continues the previous one starts with its last step, as
    :class:`SolveIvp` does.

    Events as ``solve_ivp`` handles them (scipy's own ``find_active_events``
    and ``handle_events`` on each step's dense output, with the event values at
    the step ends vectorised for an event with a ``linear`` attribute, as
    :class:`CompiledRK4`); a terminal event ends the chunk there (the compiled
    loop has run to the chunk's end: those right-hand sides are counted in
    ``nfev``). Where the plant is not the rigid plant, the forcing does not
    compile (a user gas model or load function: :attr:`fallback_reason`) or
    numba is missing, a chunk runs on ``SolveIvp("DOP853")`` instead;
    ``simulate``'s ``stats["compiled"]`` says whether every chunk compiled.
    ``max_wall_time`` is checked after each chunk. ``simulate`` takes the
    output signals from :meth:`signals` (compiled too; ``solver_iterations``
    0: no proximal iterations).
    """

    name = "DOP853"

    def __init__(self) -> None:
        self._python = SolveIvp("DOP853")
        self.fallback_reason: str | None = None
        self._last: tuple[Any, float, float] | None = None

    def __repr__(self) -> str:
        return "CompiledDOP853()"

    _cache_name = "_compiled_dop853"

    def _unsuitable(self, plant) -> str | None:
        return "not the rigid plant" if getattr(plant, "elastic", True) else None

    @staticmethod
    def _kernels():
        from .dop853_kernel import kernels

        return kernels()

    def _make_kernel(self, ode):
        from .dop853_kernel import RigidKernel

        return RigidKernel(ode.plant, ode.forcing)

    def signals(self, ode, t, q, v) -> dict | None:
        """Every output signal at the samples, compiled
        (:meth:`~crank_slider.dop853_kernel.RigidKernel.signals`); None where
        :meth:`kernel` is None (``simulate`` then computes them in Python)."""
        rk = self.kernel(ode)
        if rk is None or t.size == 0:
            return None
        return rk.signals(t, q, v)

    def integrate(self, ode, t_span, y0, *, rtol, atol, events=()) -> Segment:

        from .dop853_kernel import STATUS_BUDGET, STATUS_FINISHED, STATUS_SINGULAR
        from .dynamics import BudgetExceeded

        done, c = self._chunk_start(ode, t_span, y0, rtol, atol, events)
        if done is not None:
            return done
        rk, t_a, t_b, y0, first, evs = c.rk, c.t_a, c.t_b, c.y0, c.first, c.evs
        n = y0.size
        on_batch = None
        if evs.events:
            def on_batch(ts_b, yold_b, fd_b, y_b, paused):
                return evs.on_batch(ts_b, yold_b, y_b, lambda: rk.dense(ts_b, yold_b, fd_b),
                                    paused)

        cap = np.inf if ode.max_nfev is None else ode.max_nfev - ode.nfev
        status, ts, yold, fd, y_end, nfev = rk.run(t_a, t_b, y0, rtol, atol, first,
                                                   max_nfev=cap, max_steps=evs.batch(512),
                                                   stop=evs.stop, on_batch=on_batch)
        ode.nfev += nfev
        if status == STATUS_BUDGET and not evs.hit:
            self._last = None
            raise BudgetExceeded(f"{ode.nfev} right-hand sides done, the next step would pass "
                                 f"the budget max_nfev = {ode.max_nfev}, at t = {ts[-1]:.6g} s")
        if ode.wall_over():
            raise BudgetExceeded(f"wall time above the budget max_wall_time = "
                                 f"{ode.max_wall_time:.3g} s at t = {ts[-1]:.6g} s")
        m = ts.size - 1
        sol = rk.dense(ts, yold, fd) if m else None
        t_evs, y_evs = evs.found(n)
        if evs.hit:
            te, step = evs.hit[0]
            self._last = None
            return Segment(te, step(te), sol, 1, "A termination event occurred.", t_evs, y_evs)
        if status != STATUS_FINISHED:
            self._last = None
            msg = (f"singular KKT matrix near t = {ts[-1]:.6g} s" if status == STATUS_SINGULAR
                   else "Required step size is less than spacing between numbers.")
            return Segment(float(ts[-1]), y_end.copy(), sol, -1, msg, t_evs, y_evs)
        self._carry(ode, ts)
        return Segment(t_b, y_end.copy(), sol, 0,
                       "The solver successfully reached the end of the integration interval.",
                       t_evs, y_evs)


class CompiledRadau(_CompiledKernelCache):
    """scipy's Radau IIA with its step loop compiled: the full lumped elastic plant's default.

    The run of :class:`SolveIvp` ``("Radau", project_tol=...)`` (modal Jacobian,
    carry_step on): each chunk is one call of
    :func:`crank_slider.radau_kernel.radau_run` (numba) - scipy's Radau step for
    step: its tableau and constants imported from ``scipy.integrate._ivp.radau``,
    initial-step selection, simplified Newton iteration, error estimate,
    step-size control, Jacobian refresh and dense output - on the PlantODE's own
    copy of the compiled full-plant kernel
    (:attr:`~crank_slider.dynamics.PlantODE.full_kernel`:
    :func:`~crank_slider.full_kernel.full_rhs` and the modal Jacobian
    :func:`~crank_slider.full_kernel.full_jac`; two runs in two threads share no
    scratch). The Newton systems are solved through the second-order structure
    of the modal Jacobian (52 x 52 LU instead of 113 x 113; the same solutions
    to rounding, see :mod:`crank_slider.radau_kernel`). A chunk that continues
    the previous one starts with its last step, as :class:`SolveIvp` does.

    Step projection (``project_tol``, m): after an accepted step whose closure
    error exceeds it, the state is projected onto the closures (what
    :meth:`~crank_slider.dynamics.PlantODE.project_if_off` does, compiled:
    :meth:`~crank_slider.full_kernel.FullKernel.project`) and ``f`` refreshed
    there (a right-hand side within ``max_nfev``), before the events see the
    step's end, as ``SolveIvp(project_tol=...)`` does; not after a chunk's last
    step (``simulate`` projects at every chunk's end anyway). An empty span
    (t_a == t_b) is a one-point success, as in ``solve_ivp``.

    Events as :class:`CompiledDOP853` handles them (scipy's own event
    functions on each step's dense output; terminal events with a ``linear``
    form, such as :mod:`crank_slider.events`' and simulate's stall guard, pause
    the loop after their sign change; other terminal events run it in batches of
    4 steps). Budgets: ``max_nfev`` is checked before every right-hand side in the
    loop, ``max_wall_time`` after each kernel call (at most 256 steps). Where the
    plant is not the full lumped elastic plant, the forcing does not compile (a
    user gas model or load function), the PlantODE has no full kernel or numba is
    missing, a chunk runs on ``SolveIvp("Radau", project_tol=...)`` instead
    (:attr:`fallback_reason`; ``simulate``'s ``stats["compiled"]`` and
    ``stats["compiled_fallback"]``). An instance carries the last step from
    chunk to chunk of a run: runs in parallel threads each take their own (the
    default, :attr:`CrankSlider.default_integrator`, is a new one per run).

    Parameters
    ----------
    project_tol : float or None
        Closure error in m above which a step's state is projected, in (0, 1e-3);
        None: no step projection. :attr:`CrankSlider.default_integrator` passes
        :attr:`CrankSlider.default_step_projection_tol` (3e-10 m).

    Attributes
    ----------
    last_counts : dict
        Of the last compiled chunk: nfev, njev, nlu, steps, rejected, nproj.
    """

    name = "Radau"

    def __init__(self, project_tol: float | None = None) -> None:
        self._python = SolveIvp("Radau", project_tol=project_tol)  # checks project_tol
        self.project_tol = project_tol
        self.fallback_reason: str | None = None
        self._last: tuple[Any, float, float] | None = None
        self.last_counts: dict = {}

    def __repr__(self) -> str:
        extra = "" if self.project_tol is None else f"project_tol={self.project_tol:g}"
        return f"CompiledRadau({extra})"

    _cache_name = "_compiled_radau"

    def _unsuitable(self, plant) -> str | None:
        if not getattr(plant, "elastic", False) or getattr(plant, "basis", None) is not None:
            return "not the full lumped elastic plant"
        return None

    @staticmethod
    def _kernels():
        from .radau_kernel import kernels

        return kernels()

    def _make_kernel(self, ode):
        from . import force_kernels as fk
        from .radau_kernel import RadauKernel

        if getattr(ode, "full_kernel", None) is None:
            reason = getattr(ode, "full_kernel_reason", None) or "no full kernel"
            if getattr(ode, "compiled_reason", None) is not None:
                raise fk.ForcingNotCompilable(ode.compiled_reason)
            raise _NoKernel(reason)
        return RadauKernel(ode)

    def kernel(self, ode):
        """The compiled Radau kernel of ``ode`` (made once per PlantODE), or None with
        :attr:`fallback_reason` set."""
        import time

        from ._numba_cache import compile_seconds

        fresh = self._cache_name not in ode.__dict__
        t0, c0 = time.perf_counter(), compile_seconds()
        try:
            return super().kernel(ode)
        except _NoKernel as exc:
            ode.__dict__[self._cache_name] = (None, exc.reason)
            self.fallback_reason = exc.reason
            return None
        finally:
            # the kernel's cache load is not the run's time either: the wall-clock budget
            # moves by it (its compilations, if any, ode.wall_over leaves out already)
            if fresh and getattr(ode, "_deadline", None) is not None:
                ode._deadline += (time.perf_counter() - t0) - (compile_seconds() - c0)

    def integrate(self, ode, t_span, y0, *, rtol, atol, events=()) -> Segment:

        from .dynamics import BudgetExceeded
        from .radau_kernel import (
            S_T,
            STATUS_BUDGET,
            STATUS_FINISHED,
            STATUS_SINGULAR,
            STATUS_TOO_SMALL,
        )

        done, c = self._chunk_start(ode, t_span, y0, rtol, atol, events)
        if done is not None:
            return done
        rk, t_a, t_b, y0, first, evs = c.rk, c.t_a, c.t_b, c.y0, c.first, c.evs
        n = y0.size
        over = []

        def on_batch(ts_b, yold_b, y_b, dense, paused):
            if evs.events and evs.on_batch(ts_b, yold_b, y_b, dense, paused):
                return True
            if ode.wall_over():
                over.append(float(ts_b[-1]))
                return True
            return False

        tol = self.project_tol

        def projector(y):
            out = self._project(ode, rk, y, tol)
            if out is not None:
                # the events' values carried to the next step: the projected state's
                evs.restart(float(rk.st[S_T]), out)
            return out

        cap = np.inf if ode.max_nfev is None else ode.max_nfev - ode.nfev
        status, ts, yold, qd, y_end, counts = rk.run(
            t_a, t_b, y0, rtol, atol, first, max_nfev=cap, max_steps=evs.batch(256),
            stop=evs.stop, on_batch=on_batch, proj_tol=0.0 if tol is None else float(tol),
            projector=projector)
        self.last_counts = counts
        tot = ode.__dict__.setdefault("_radau_counts", {"steps": 0, "rejected": 0})
        tot["steps"] += counts["steps"]
        tot["rejected"] += counts["rejected"]
        ode.nfev += counts["nfev"]
        ode.njev += counts["njev"]
        if (status == STATUS_BUDGET and not evs.hit) or over:
            self._last = None
            if over:
                raise BudgetExceeded(f"wall time above the budget max_wall_time = "
                                     f"{ode.max_wall_time:.3g} s at t = {over[0]:.6g} s")
            raise BudgetExceeded(f"{ode.nfev} right-hand sides done, the next one would pass "
                                 f"the budget max_nfev = {ode.max_nfev}, at t = {ts[-1]:.6g} s")
        m = ts.size - 1
        sol = rk.dense(ts, yold, qd) if m else None
        t_evs, y_evs = evs.found(n)
        seg_counts = dict(njev=counts["njev"], nlu=counts["nlu"], nproj=counts["nproj"])
        if evs.hit:
            te, step = evs.hit[0]
            self._last = None
            return Segment(te, step(te), sol, 1, "A termination event occurred.", t_evs, y_evs,
                           **seg_counts)
        if status != STATUS_FINISHED:
            self._last = None
            if status == STATUS_SINGULAR:
                msg = f"singular mass or closure matrix near t = {ts[-1]:.6g} s"
            elif status == STATUS_TOO_SMALL:
                msg = ("Required step size is less than spacing between numbers "
                       f"(t = {ts[-1]:.6g} s; a non-finite right-hand side?).")
            else:  # pragma: no cover - every status is handled above
                msg = f"compiled Radau stopped with status {status}"
            return Segment(float(ts[-1]), y_end.copy(), sol, -1, msg, t_evs, y_evs,
                           **seg_counts)
        self._carry(ode, ts)
        return Segment(t_b, y_end.copy(), sol, 0,
                       "The solver successfully reached the end of the integration interval.",
                       t_evs, y_evs, **seg_counts)

    @staticmethod
    def _project(ode, rk, y: np.ndarray, tol: float) -> np.ndarray | None:
        """The step projection: ``y`` moved onto the closures if its closure error
        exceeds ``tol`` (m), else None, as ``PlantODE.project_if_off`` does, in one
        compiled call on the run's kernel copy (:meth:`FullKernel.project
        <crank_slider.full_kernel.FullKernel.project>`: 1.2 ms of Python and
        Pinocchio a projection before, 34 a cycle at 1432 rpm)."""
        return rk.fkl.project(y, tol)

    def run_info(self, ode) -> dict:
        """:meth:`_CompiledKernelCache.run_info` plus the compiled chunks' accepted
        ``steps`` and ``rejected`` step attempts (0 where none compiled)."""
        out = super().run_info(ode)
        tot = ode.__dict__.get("_radau_counts", {})
        out["steps"] = tot.get("steps", 0)
        out["rejected"] = tot.get("rejected", 0)
        return out


class _NoKernel(RuntimeError):
    """CompiledRadau: the PlantODE has no full kernel, for a reason other than its forcing."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason
