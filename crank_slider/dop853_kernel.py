"""scipy's DOP853 step loop compiled (numba), on the rigid plant's compiled right-hand side.

:func:`dop853_run` is the step loop of :class:`scipy.integrate.DOP853` as
``solve_ivp(..., method="DOP853", dense_output=True)`` runs it - the same
tableau (imported from ``scipy.integrate._ivp.dop853_coefficients``, not
retyped), the same initial-step selection (``select_initial_step``), error
norm (the 5th/3rd-order blend of ``DOP853._estimate_error_norm``), step-size
control (``SAFETY`` 0.9, factors in [0.2, 10], no growth right after a
rejection, the ``min_step`` floor) and dense output (the three extra stages
and the 7-term interpolant of ``Dop853DenseOutput``, evaluated by
:func:`dense_eval` as ``OdeSolution`` selects its segments) - with the
right-hand side :func:`crank_slider.reduced_kernel.reduced_rhs` (the plant's
own Pinocchio model exported by :func:`crank_slider.tree_kernel.export_tree`
with the identity basis: for the rigid plant the state ``(q, v, works)`` is
the kernel's ``(z, z_dot, works)``). Only the arithmetic's order differs
from scipy's (loops instead of BLAS dot products): the runs agree to
rounding, step for step.

:class:`RigidKernel` holds one rigid plant's exported arrays, a compiled
forcing and the scratch space; :class:`~crank_slider.integrators.CompiledDOP853`
is the integrator that ``simulate`` uses.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.integrate._ivp import dop853_coefficients as _dc

from . import _jit
from . import force_kernels as fk
from ._compiled_dense import Dop853Dense
from .reduced_kernel import N_WORKS, reduced_rhs
from .reduced_kernel import kernels as _reduced_kernels
from .tree_kernel import export_tree, new_work

if TYPE_CHECKING:  # pragma: no cover
    from .dynamics import Forcing
    from .plant import CrankSlider

__all__ = ["RigidKernel", "dop853_run", "dense_eval", "kernels", "TABLEAU", "N_STAGES",
           "INTERPOLATOR_POWER", "STATUS_RUNNING", "STATUS_FINISHED", "STATUS_TOO_SMALL",
           "STATUS_SINGULAR", "STATUS_BUDGET", "STATUS_PAUSED",
           "RIGID_SIGNAL_NAMES"]

#: scipy's DOP853: 12 stages, the 13th row of K is f(t + h, y_new)
N_STAGES = 12
INTERPOLATOR_POWER = _dc.INTERPOLATOR_POWER  # 7
_N_EXT = _dc.N_STAGES_EXTENDED  # 16
#: (A, B, C, E3, E5, D, A_extra, C_extra) as scipy.integrate.DOP853 slices them
TABLEAU = tuple(np.ascontiguousarray(a, dtype=float) for a in (
    _dc.A[:N_STAGES, :N_STAGES], _dc.B, _dc.C[:N_STAGES], _dc.E3, _dc.E5, _dc.D,
    _dc.A[N_STAGES + 1:], _dc.C[N_STAGES + 1:]))
SAFETY = 0.9  # scipy.integrate._ivp.rk's constants
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
ERROR_EXPONENT = -1.0 / (7 + 1)  # -1 / (error_estimator_order + 1)

STATUS_RUNNING = 0    # max_steps accepted steps done, t_bound not reached: call again
STATUS_FINISHED = 1   # reached t_bound
STATUS_TOO_SMALL = -1  # scipy's "Required step size is less than spacing between numbers."
STATUS_SINGULAR = -2  # the right-hand side's KKT matrix was singular
STATUS_BUDGET = -3    # the next step would pass nfev_cap right-hand sides
STATUS_PAUSED = 2     # a stop event changed sign in the last step: call again to go on


def _rms(x, n):
    """scipy's ``norm``: np.linalg.norm(x) / sqrt(n) of x[:n]."""
    s = 0.0
    for i in range(n):
        s += x[i] * x[i]
    return math.sqrt(s) / math.sqrt(n)


def _fun(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t, y, dy):
    """The plant's right-hand side (reduced_rhs) into dy; returns its status."""
    return reduced_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t, y, dy)


def dop853_run(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v,
               A, B, C, E3, E5, D, AX, CX, t_bound, rtol, atol, max_steps, first,
               nfev_cap, ev_rows, ev_c, ev_dir, g_prev, st, y, f, K, yt, scale, Ts, Yold,
               Fd):
    """Accepted DOP853 steps of the plant from (st[0], y) towards t_bound (> st[0]).

    Parameters
    ----------
    tr ... v
        :func:`~crank_slider.reduced_kernel.reduced_rhs`'s model, forcing and scratch.
    A ... CX
        :data:`TABLEAU`.
    t_bound : float
        End of the chunk (s).
    rtol : float
    atol : ndarray, shape (n,)
    max_steps : int
        Accepted steps to do at most in this call (the buffers' length).
    first : float
        0: a fresh start (f = fun(t, y), then scipy's ``select_initial_step``,
        two right-hand sides); > 0: that first step (s; ``first_step`` of
        solve_ivp, f computed here too); < 0: resume (``f`` and ``st[1]``
        hold the solver's state of the previous call).
    nfev_cap : float
        Right-hand sides allowed in all (st[2] counts them): a step attempt that
        could pass it (12 + 3) is not started (``STATUS_BUDGET``).
    ev_rows, ev_c, ev_dir : ndarray, shape (ne, n), (ne,), (ne,)
        Stop events g = ev_rows @ y + ev_c (the terminal events' ``linear`` form),
        ``direction`` as in solve_ivp: after a step across which one changes sign
        as ``find_active_events`` decides, the loop pauses (``STATUS_PAUSED``).
    g_prev : ndarray, shape (ne,)
        In/out: their values at st[0].
    st : ndarray, shape (4,)
        In/out: [t (s), h_abs (s), right-hand sides done, stop flag]; the flag
        is set to 1 where a stop event changed sign in this call's last step
        (the loop pauses there, or it ended the chunk).
    y, f : ndarray, shape (n,)
        In/out: the state and its derivative at st[0].
    K, yt, scale : (16, n), (n,), (n,) scratch.
    Ts, Yold, Fd : (max_steps + 1,), (max_steps, n), (max_steps, 7, n)
        Out: step ends Ts[0..k] (Ts[0] the start), each step's start state and
        its dense-output coefficients (``Dop853DenseOutput.F``).

    Returns
    -------
    (status, k)
        k accepted steps written; status one of ``STATUS_*``.
    """
    n = y.size
    t = st[0]
    nfev = 0
    if first >= 0.0:
        if _fun(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t, y, f) != 0:
            return STATUS_SINGULAR, 0
        nfev += 1
        if first > 0.0:
            st[1] = first
        else:
            # select_initial_step (common.py), direction +1, order 7
            interval = abs(t_bound - t)
            for i in range(n):
                scale[i] = atol[i] + abs(y[i]) * rtol
                yt[i] = y[i] / scale[i]
            d0 = _rms(yt, n)
            for i in range(n):
                yt[i] = f[i] / scale[i]
            d1 = _rms(yt, n)
            if d0 < 1e-5 or d1 < 1e-5:
                h0 = 1e-6
            else:
                h0 = 0.01 * d0 / d1
            h0 = min(h0, interval)
            for i in range(n):
                yt[i] = y[i] + h0 * f[i]
            if _fun(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t + h0, yt,
                    K[1]) != 0:
                return STATUS_SINGULAR, 0
            nfev += 1
            for i in range(n):
                yt[i] = (K[1, i] - f[i]) / scale[i]
            d2 = _rms(yt, n) / h0
            if d1 <= 1e-15 and d2 <= 1e-15:
                h1 = max(1e-6, h0 * 1e-3)
            else:
                h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
            st[1] = min(100 * h0, h1, interval)
    Ts[0] = t
    st[3] = 0.0
    k = 0
    status = STATUS_RUNNING
    while k < max_steps:
        # ----- RungeKutta._step_impl
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        h_abs = st[1]
        if h_abs < min_step:
            h_abs = min_step
        rejected = False
        accepted = False
        h = 0.0
        t_new = t
        while not accepted:
            if h_abs < min_step:
                st[2] += nfev
                return STATUS_TOO_SMALL, k
            if st[2] + nfev + 15 > nfev_cap:
                st[0] = t
                st[2] += nfev
                return STATUS_BUDGET, k
            h = h_abs
            t_new = t + h
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            # rk_step
            for i in range(n):
                K[0, i] = f[i]
            for s in range(1, N_STAGES):
                for i in range(n):
                    acc = 0.0
                    for j in range(s):
                        acc += K[j, i] * A[s, j]
                    yt[i] = y[i] + acc * h
                if _fun(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t + C[s] * h,
                        yt, K[s]) != 0:
                    st[2] += nfev
                    return STATUS_SINGULAR, k
                nfev += 1
            for i in range(n):
                acc = 0.0
                for j in range(N_STAGES):
                    acc += K[j, i] * B[j]
                yt[i] = y[i] + h * acc
            if _fun(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t + h, yt,
                    K[N_STAGES]) != 0:
                st[2] += nfev
                return STATUS_SINGULAR, k
            nfev += 1
            # DOP853._estimate_error_norm
            for i in range(n):
                scale[i] = atol[i] + max(abs(y[i]), abs(yt[i])) * rtol
            e5 = 0.0
            e3 = 0.0
            for i in range(n):
                a5 = 0.0
                a3 = 0.0
                for j in range(N_STAGES + 1):
                    a5 += K[j, i] * E5[j]
                    a3 += K[j, i] * E3[j]
                a5 /= scale[i]
                a3 /= scale[i]
                e5 += a5 * a5
                e3 += a3 * a3
            # np.linalg.norm(err)**2: the square of the rounded root, as scipy
            e5 = math.sqrt(e5) ** 2
            e3 = math.sqrt(e3) ** 2
            if e5 == 0.0 and e3 == 0.0:
                error_norm = 0.0
            else:
                error_norm = abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * n)
            if error_norm < 1:
                if error_norm == 0:
                    factor = MAX_FACTOR
                else:
                    factor = min(MAX_FACTOR, SAFETY * error_norm ** ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                h_abs *= max(MIN_FACTOR, SAFETY * error_norm ** ERROR_EXPONENT)
                rejected = True
        # ----- DOP853._dense_output_impl over [t, t_new] (h = h_previous)
        for s in range(N_STAGES + 1, _N_EXT):
            a = AX[s - N_STAGES - 1]
            for i in range(n):
                acc = 0.0
                for j in range(s):
                    acc += K[j, i] * a[j]
                scale[i] = y[i] + acc * h  # scale is free here: the stage's state
            if _fun(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v,
                    t + CX[s - N_STAGES - 1] * h, scale, K[s]) != 0:
                st[2] += nfev
                return STATUS_SINGULAR, k
            nfev += 1
        F = Fd[k]
        for i in range(n):
            Yold[k, i] = y[i]
            dyv = yt[i] - y[i]
            F[0, i] = dyv
            F[1, i] = h * K[0, i] - dyv
            F[2, i] = 2 * dyv - h * (K[N_STAGES, i] + K[0, i])
            for r in range(INTERPOLATOR_POWER - 3):
                acc = 0.0
                for j in range(_N_EXT):
                    acc += D[r, j] * K[j, i]
                F[3 + r, i] = h * acc
            y[i] = yt[i]
            f[i] = K[N_STAGES, i]
        t = t_new
        st[1] = h_abs
        k += 1
        Ts[k] = t
        hit = False
        for e in range(ev_c.size):
            g = ev_c[e]
            for i in range(n):
                g += ev_rows[e, i] * y[i]
            go = g_prev[e]
            g_prev[e] = g
            up = go <= 0 and g >= 0
            down = go >= 0 and g <= 0
            d = ev_dir[e]
            if (up and d > 0) or (down and d < 0) or ((up or down) and d == 0):
                hit = True
        if hit:
            st[3] = 1.0
        if t - t_bound >= 0:
            status = STATUS_FINISHED
            break
        if hit:
            status = STATUS_PAUSED
            break
    st[0] = t
    st[2] += nfev
    return status, k


def dense_eval(ts, Yold, Fd, tt, out):
    """out[:, j] = the DOP853 dense output at tt[j] (``OdeSolution(ts, interpolants)``:
    segment by searchsorted(ts, t, 'left') - 1, clipped; ``Dop853DenseOutput``'s
    formula). ts (m + 1,), Yold (m, n), Fd (m, 7, n), out (n, len(tt))."""
    m = Yold.shape[0]
    n = Yold.shape[1]
    for j in range(tt.size):
        t = tt[j]
        lo = 0
        hi = m + 1
        while lo < hi:  # searchsorted side="left": first index with ts[idx] >= t
            mid = (lo + hi) // 2
            if ts[mid] < t:
                lo = mid + 1
            else:
                hi = mid
        seg = lo - 1
        if seg < 0:
            seg = 0
        if seg > m - 1:
            seg = m - 1
        t_old = ts[seg]
        x = (t - t_old) / (ts[seg + 1] - t_old)
        F = Fd[seg]
        for i in range(n):
            yy = 0.0
            for r in range(INTERPOLATOR_POWER):
                yy += F[INTERPOLATOR_POWER - 1 - r, i]
                if r % 2 == 0:
                    yy *= x
                else:
                    yy *= 1 - x
            out[i, j] = yy + Yold[seg, i]
    return out


def _signals_at_py():  # pragma: no cover - numba is a dependency
    from .reduced_kernel import signals_at

    return signals_at


def _rigid_signal_names() -> tuple[str, ...]:
    """reduced_kernel.SIGNAL_NAMES without the modal block (q1..q4_dot): the columns
    signals_at writes for a model without modes, in order."""
    from .reduced_kernel import SIGNAL_NAMES

    i0 = SIGNAL_NAMES.index("q1")
    return SIGNAL_NAMES[:i0] + SIGNAL_NAMES[SIGNAL_NAMES.index("y1"):]


#: the signals :meth:`RigidKernel.signals` returns (those of ``simulate`` for the rigid plant)
RIGID_SIGNAL_NAMES = _rigid_signal_names()

_COMPILED: dict | None = None


def kernels() -> dict | None:
    """:func:`dop853_run` and :func:`dense_eval` compiled (calling the compiled
    ``reduced_rhs``), by name; None when numba is missing."""
    global _COMPILED
    if _COMPILED is None:
        rk = _reduced_kernels()
        if rk is None:
            return None
        _COMPILED = _jit.compile_functions([dop853_run, dense_eval, _fun, _rms],
                                           overrides={"reduced_rhs": rk["reduced_rhs"]})
    return _COMPILED


class RigidKernel:
    """The rigid plant and a forcing, ready for the compiled DOP853 loop.

    Parameters
    ----------
    plant : CrankSlider
        The rigid plant (``elastic=False``).
    forcing : Forcing
        Must be compilable (:func:`crank_slider.force_kernels.compile_forcing`
        raises :class:`~crank_slider.force_kernels.ForcingNotCompilable` otherwise).

    Attributes
    ----------
    n : int
        State size nq + nv + 9 (the state of ``PlantODE``).
    compiled : bool
        Whether numba compiled the kernels (else the same functions run in Python).
    """

    def __init__(self, plant: CrankSlider, forcing: Forcing) -> None:
        from .reduced_kernel import _compiled_forcing

        if plant.elastic:
            raise ValueError("RigidKernel needs the rigid plant (elastic=False)")
        self.plant = plant
        self.cf = _compiled_forcing(plant, forcing)
        tr = plant.__dict__.get("_rigid_tree_arrays")
        if tr is None:
            tr = export_tree(plant, np.eye(plant.nv))
            plant.__dict__["_rigid_tree_arrays"] = tr
        self.tr = tr
        k = kernels()
        self.compiled = k is not None
        if k is None:  # pragma: no cover - numba is a dependency
            k = {"dop853_run": dop853_run, "dense_eval": dense_eval,
                 "reduced_rhs": reduced_rhs}
        else:
            k = dict(k, reduced_rhs=_reduced_kernels()["reduced_rhs"])
        self._k = k
        nj, nc3 = int(tr.ints[0]), 3 * int(tr.ints[2])
        self.n = 2 * nj + N_WORKS
        self.work = new_work(tr)
        self._scr = (np.zeros(nj), np.zeros(fk.N_OUT), np.zeros(nj), np.zeros(nj),
                     np.zeros(nc3), np.zeros(nj), np.zeros(nj))
        n = self.n
        self._K = np.zeros((_N_EXT, n))
        self._yt = np.zeros(n)
        self._scale = np.zeros(n)

    def _common(self):
        hj, fo, tau, zdd, lam, q, v = self._scr
        return (self.tr, self.work, hj, self.cf.consts, self.cf.gas_tab, fo, tau, zdd, lam,
                q, v)

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt at (t, y) (s; state (q, v, works)), shape (n,): as ``PlantODE(t, y)``."""
        dy = np.zeros(self.n)
        info = self._k["reduced_rhs"](*self._common(), float(t),
                                      np.ascontiguousarray(y, dtype=float), dy)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular KKT matrix (pivot {info})")
        return dy

    def run(self, t_a: float, t_b: float, y0: np.ndarray, rtol: float, atol: np.ndarray,
            first_step: float | None, *, max_steps: int = 512, max_nfev: float = math.inf,
            stop=None, on_batch=None):
        """DOP853 from (t_a, y0) to t_b, as ``solve_ivp(method="DOP853", dense_output=True,
        first_step=first_step)`` runs it.

        Returns
        -------
        status : int
            ``STATUS_FINISHED`` or a failure ``STATUS_*`` (``STATUS_BUDGET``: the
            run stopped at ts[-1] before passing ``max_nfev`` right-hand sides).
        ts : ndarray, shape (m + 1,)
            Step ends (s), ts[0] = t_a.
        yold, fd : ndarray, shape (m, n), (m, 7, n)
            Each step's start state and dense-output coefficients.
        y_end : ndarray, shape (n,)
        nfev : int
            Right-hand sides evaluated (scipy's count: 1 + 1 for the initial-step
            guess, 12 a step tried, 3 an accepted step's dense output).

        ``stop`` = (rows (ne, n), consts (ne,), directions (ne,)): linear events
        after whose sign change the loop pauses; ``on_batch(ts, yold, fd, y,
        paused)`` is called after each kernel call with that call's steps (ts
        from the previous step end) and whether a stop event changed sign in its
        last step (it paused the loop or ended the chunk), and
        returns True to end the run there (the status is then ``STATUS_PAUSED``).
        """
        n = self.n
        st = np.array([float(t_a), 0.0, 0.0, 0.0])
        y = np.array(y0, dtype=float)
        f = np.zeros(n)
        atol = np.asarray(atol, dtype=float)
        if atol.shape != (n,):  # simulate passes a vector; a scalar as solve_ivp takes it
            atol = np.full(n, float(atol))
        atol = np.ascontiguousarray(atol)
        first = 0.0 if first_step is None else float(first_step)
        parts_t, parts_y, parts_f = [np.array([float(t_a)])], [], []
        if stop is None:
            rows, cs, dirs = np.zeros((0, n)), np.zeros(0), np.zeros(0)
        else:
            rows, cs, dirs = (np.ascontiguousarray(a, dtype=float) for a in stop)
        g_prev = rows @ y + cs
        status = STATUS_RUNNING
        run = self._k["dop853_run"]
        grow = on_batch is None
        while status in (STATUS_RUNNING, STATUS_PAUSED):
            ts = np.empty(max_steps + 1)
            yold = np.empty((max_steps, n))
            fd = np.empty((max_steps, INTERPOLATOR_POWER, n))
            status, k = run(*self._common(), *TABLEAU, float(t_b), float(rtol), atol,
                            int(max_steps), first, float(max_nfev), rows, cs, dirs, g_prev,
                            st, y, f, self._K, self._yt, self._scale, ts, yold, fd)
            first = -1.0
            parts_t.append(ts[1:k + 1])
            parts_y.append(yold[:k])
            parts_f.append(fd[:k])
            if on_batch is not None and k and on_batch(ts[:k + 1], yold[:k], fd[:k], y,
                                                       st[3] != 0.0):
                status = STATUS_PAUSED
                break
            if grow:
                max_steps = min(4 * max_steps, 8192)
        ts = np.concatenate(parts_t)
        yold = np.concatenate(parts_y) if parts_y else np.zeros((0, n))
        fd = np.concatenate(parts_f) if parts_f else np.zeros((0, INTERPOLATOR_POWER, n))
        return int(status), ts, yold, fd, y, int(st[2])

    def signals(self, t: np.ndarray, q: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
        """Every output signal of the rigid plant (:data:`RIGID_SIGNAL_NAMES`, as
        ``simulate``'s Python path names them) at the states (q[i], v[i]) and times
        t[i] (s), shape (m,) each: :func:`crank_slider.reduced_kernel.signals_at`
        (compiled) on the rigid tree arrays, which have no modes (its modal
        columns are then absent). ``solver_iterations`` is 0: the KKT system is
        solved directly, not by Pinocchio's proximal iterations."""
        from .reduced_kernel import _N_SIG
        from .reduced_kernel import kernels as rkk

        k = rkk()
        fn = k["signals_at"] if k is not None else _signals_at_py()
        t = np.ascontiguousarray(t, dtype=float)
        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        v = np.ascontiguousarray(np.atleast_2d(v), dtype=float)
        out = np.zeros((t.size, _N_SIG))
        bad = fn(*self._common()[:9], t, q, v, out)
        if bad != 0:
            raise np.linalg.LinAlgError(f"singular KKT matrix at sample {bad - 1}")
        return {name: out[:, j].copy() for j, name in enumerate(RIGID_SIGNAL_NAMES)}

    def dense(self, ts: np.ndarray, yold: np.ndarray, fd: np.ndarray) -> Dop853Dense:
        """The dense output of a run's steps (as scipy's ``OdeSolution``)."""
        return Dop853Dense(ts, yold, fd, self._k["dense_eval"])
