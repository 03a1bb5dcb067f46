"""Sliding-mode observer (eq. 17-28, after Slotine, Hedrick and Misawa 1987).

Estimator base class with a public :meth:`Estimator.step` that does the
bookkeeping and a small ``_step_impl`` per method (the ``OdeSolver``
contract), so the observer runs one sample at a time, on-line, or over a
whole record with :meth:`Estimator.run`.

The observer (eq. 18) is

    x_hat_dot = f(x_hat, P_gas, T_load) - kbar x_tilde - k sat(x_tilde / phi),

x_tilde = (x_hat - x_m)[:3], x_m = Cbar^-1 y (eq. 15). kbar (6 x 3) places the
poles of the nominal model linearised at x_r = 0 (or at the operating speed);
the switching gains are diagonal, k_ii from eq. 27,

    k_ii = eta_i + sum_j |kbar_ij x_tilde_j| + (x_tilde_(i+3))_bound,

and k_(i+3)i = k_ii (Delta f_(i+3))_max / (x_tilde_(i+3))_bound from eq. 28.
``boundary_layer`` phi_i replaces sgn by sat(x / phi_i) (phi = 0 is sgn).
Between samples the observer is integrated with fixed RK4 sub-steps, the
measurement interpolated linearly between the previous and the current
sample (both known when the current one arrives: causal).

Speed: the observer's right-hand side (nominal model, measured states,
injection) and the RK4 sub-steps of one sample are written once over plain
floats (``_observer_rhs``, ``_observer_rk4``) in the same order of operations
as the original numpy formulation, which stays available as
``SlidingModeObserver._derivative_reference`` / ``_step_impl_reference``
(``backend = "reference"``). With numba installed they are compiled on first
use (cached on disk), and :meth:`SlidingModeObserver.run` runs a whole record
in one compiled loop; without it the same functions run as pure Python.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.signal import place_poles

from . import kernels as _kernels
from .kernels import kernel, nominal_rhs
from .nominal import NominalModel

__all__ = ["Estimator", "SlidingModeObserver", "ObserverGains", "design_gains",
           "numba_available"]

TWO_PI = 2.0 * math.pi


class Estimator:
    """Base class: one sample at a time.

    Subclasses implement ``_step_impl(t0, t1, y0, y1, p_gas, t_load)``
    advancing ``self.x`` and returning the state derivative at t1.
    """

    n_outputs = 3

    def __init__(self, x0, t0: float = 0.0) -> None:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be 6 finite numbers (theta, q1, q2 and rates), got {x0!r}")
        self.x = x0.copy()
        self.t = float(t0)
        self.xdot = np.zeros(6)
        self._y_prev: np.ndarray | None = None

    def step(self, t: float, y, p_gas: float, t_load: float) -> np.ndarray:
        """Take the sample y (3 sensor values, rad) at time t (s); return the estimate.

        p_gas (Pa, across the piston) and t_load (N m) are the indicating
        system's values at this sample.
        """
        y = np.asarray(y, dtype=float)
        if y.shape != (self.n_outputs,) or not all(map(math.isfinite, y.tolist())):
            raise ValueError(f"y must be {self.n_outputs} finite sensor values, got {y!r}")
        if not (math.isfinite(p_gas) and math.isfinite(t_load)):
            raise ValueError("p_gas and t_load must be finite")
        if self._y_prev is None:
            self._y_prev = y
            self.t = float(t)
            self.xdot = self._derivative(self.x, y, p_gas, t_load)
            return self.x.copy()
        if not t > self.t:
            raise ValueError(f"samples must come in increasing time: t = {t!r} after {self.t!r}")
        self.xdot = self._step_impl(self.t, float(t), self._y_prev, y, p_gas, t_load)
        self.t = float(t)
        self._y_prev = y
        return self.x.copy()

    def run(self, t, y, p_gas, t_load, *, progress: bool = False):
        """Run over a record: t (n,), y (n, 3), p_gas and t_load (n,) or scalars.

        Returns (x_hat (n, 6), x_hat_dot (n, 6)).
        """
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        pg = np.broadcast_to(np.asarray(p_gas, dtype=float), t.shape)
        tl = np.broadcast_to(np.asarray(t_load, dtype=float), t.shape)
        xs = np.zeros((t.size, 6))
        xd = np.zeros((t.size, 6))
        it = range(t.size)
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(it, desc="observer", leave=False, mininterval=0.5)
        for k in it:
            xs[k] = self.step(t[k], y[k], float(pg[k]), float(tl[k]))
            xd[k] = self.xdot
        return xs, xd

    def _derivative(self, x, y, p_gas, t_load):  # pragma: no cover - abstract
        raise NotImplementedError

    def _step_impl(self, t0, t1, y0, y1, p_gas, t_load):  # pragma: no cover - abstract
        raise NotImplementedError


# ---------------------------------------------------------------- kernels
# Over arrays and floats, generic in the number of modes, so that numba
# compiles them as they are (observer.kernels.compiled) and CPython runs them
# unchanged. The model part is observer.kernels.nominal_rhs, the one
# definition of eq. 13; the injection's order of operations is the one of
# the reference derivative below, so both agree to round-off (the only
# difference: x_m = Cbar^-1 y is summed left to right here, while numpy's
# product goes through BLAS).
#
# G (gains): Cbar^-1 (n x n, row by row), kbar (2n x n, row by row), eta,
# rate_error_bound, boundary_layer, df_max / rate_error_bound (n each).
# W (work): (8, 2n) scratch rows: k1..k4, x_trial, y (n used), e (n), x_dot.


@kernel(inline=True)
def _sat(e, phi):
    if phi > 0:
        return max(-1.0, min(1.0, e / phi))
    return 1.0 if e > 0 else -1.0 if e < 0 else 0.0


@kernel(inline=True)
def _observer_rhs(x, y, p_gas, t_load, P, C, G, out, inj, e):
    """Observer right-hand side into out (2n), its injection into inj (2n)."""
    nominal_rhs(x, p_gas, t_load, P, C, out)
    n = int(P[0]) + 1
    nn = 2 * n
    ok = n * n
    oe = ok + nn * n
    for i in range(n):
        xm = 0.0
        for j in range(n):
            xm += G[i * n + j] * y[j]
        e[i] = x[i] - xm
    for r in range(nn):
        acc = 0.0
        for j in range(n):
            acc += G[ok + r * n + j] * e[j]
        inj[r] = acc
    for i in range(n):
        sa = 0.0
        for j in range(n):
            sa += abs(G[ok + i * n + j] * e[j])
        kii = (G[oe + i] + sa) + G[oe + n + i]
        sw = _sat(e[i], G[oe + 2 * n + i])
        inj[i] += kii * sw
        inj[n + i] += kii * G[oe + 3 * n + i] * sw
    for r in range(nn):
        out[r] = out[r] - inj[r]


@kernel()
def _observer_rk4(x, ya, yb, p_gas, t_load, nsub, h, P, C, G, W, xdot, inj):
    """nsub RK4 sub-steps of h from x (in place) with y linear from ya to yb,
    then the derivative at the end with y = yb into xdot and inj."""
    n = int(P[0]) + 1
    nn = 2 * n
    k1, k2, k3, k4, xt, ym, e = W[0], W[1], W[2], W[3], W[4], W[5], W[6]
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(nsub):
        fa, fm, fb = k / nsub, (k + 0.5) / nsub, (k + 1) / nsub
        for j in range(n):
            ym[j] = ya[j] + (yb[j] - ya[j]) * fa
        _observer_rhs(x, ym, p_gas, t_load, P, C, G, k1, inj, e)
        for j in range(n):
            ym[j] = ya[j] + (yb[j] - ya[j]) * fm
        for r in range(nn):
            xt[r] = x[r] + hh * k1[r]
        _observer_rhs(xt, ym, p_gas, t_load, P, C, G, k2, inj, e)
        for r in range(nn):
            xt[r] = x[r] + hh * k2[r]
        _observer_rhs(xt, ym, p_gas, t_load, P, C, G, k3, inj, e)
        for j in range(n):
            ym[j] = ya[j] + (yb[j] - ya[j]) * fb
        for r in range(nn):
            xt[r] = x[r] + h * k3[r]
        _observer_rhs(xt, ym, p_gas, t_load, P, C, G, k4, inj, e)
        for r in range(nn):
            x[r] = x[r] + h6 * (k1[r] + 2.0 * k2[r] + 2.0 * k3[r] + k4[r])
    _observer_rhs(x, yb, p_gas, t_load, P, C, G, xdot, inj, e)


@kernel()
def _observer_run(x, t, y, pg, tl, t_cur, y_prev, started, max_substep, P, C, G, W, xs, xd,
                  inj):
    """Estimator.run's loop over samples: x (2n,) advanced in place, xs / xd
    (rows per sample) and inj filled; returns the last sample's time."""
    for k in range(t.size):
        if started:
            dt = t[k] - t_cur
            nsub = max(1, math.ceil(dt / max_substep))
            _observer_rk4(x, y_prev, y[k], pg[k], tl[k], nsub, dt / nsub, P, C, G, W, xd[k],
                          inj)
        else:
            _observer_rhs(x, y[k], pg[k], tl[k], P, C, G, xd[k], inj, W[6])
            started = True
        for j in range(x.size):
            xs[k, j] = x[j]
        t_cur = t[k]
        y_prev = y[k]
    return t_cur


def numba_available() -> bool:
    """Whether the compiled observer kernels can be used (numba importable)."""
    return _kernels.numba_available()


def _numba_kernels() -> dict | None:
    """The kernels compiled by numba (lazily; cached on disk), or None."""
    return _kernels.compiled()


@dataclass(frozen=True)
class ObserverGains:
    """Gains of the sliding-mode observer (SI units of the states)."""

    kbar: np.ndarray            # (6, 3) Luenberger gain
    eta: np.ndarray             # (3,) eq. 22
    rate_error_bound: np.ndarray  # (3,) desired |x_tilde_(i+3)| bound, rad/s
    df_max: np.ndarray          # (3,) educated guess of |Delta f_(i+3)|, rad/s^2
    boundary_layer: np.ndarray  # (3,) phi_i in rad; 0 means sgn
    poles: np.ndarray           # the placed poles (1/s)
    linearized_at: str
    placement: str = "given"    # how design_gains chose kbar; "given": by the caller


PLACEMENTS = ("decoupled", "robust")


def _decoupled_gain(a: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """kbar that places ``poles`` and decouples the linearised error dynamics.

    With A = [[0, I], [A21, A22]] and C = [I, 0], the error e = x_hat - x
    (positions e_p, rates e_v) obeys e_p' = -K1 e_p + e_v,
    e_v' = (A21 - K2) e_p + A22 e_v, i.e.

        e_p'' + (K1 - A22) e_p' + (K2 - A21 - A22 K1) e_p = 0.

    K1 = A22 + diag(alpha), K2 = A21 + A22 K1 + diag(beta) leaves three
    independent channels e_i'' + alpha_i e_i' + beta_i e_i = 0, channel i
    with the poles ``poles[2 i]``, ``poles[2 i + 1]`` (alpha = -(p + p'),
    beta = p p'). Cross-channel gains are then only the nominal model's own
    couplings.
    """
    pairs = np.asarray(poles, dtype=float).reshape(3, 2)
    alpha = -(pairs[:, 0] + pairs[:, 1])
    beta = pairs[:, 0] * pairs[:, 1]
    a21, a22 = a[3:, :3], a[3:, 3:]
    k1 = a22 + np.diag(alpha)
    k2 = a21 + a22 @ k1 + np.diag(beta)
    return np.vstack([k1, k2])


def design_gains(model: NominalModel, *, bandwidth: float = 2.0e4, eta=(1e-3, 1e-4, 1e-4),
                 rate_error_bound=(1.0, 0.5, 0.5), df_max=(300.0, 3e4, 3e4),
                 boundary_layer=(2e-4, 2e-5, 2e-5), linearize_at: float | None = None,
                 placement: str = "decoupled") -> ObserverGains:
    """Observer gains: kbar by pole placement, switching gains' constants.

    Parameters
    ----------
    bandwidth : float
        Luenberger poles at -bandwidth x (1.0, 1.1, ..., 1.5), rad/s; with
        ``placement="decoupled"`` theta's error channel gets (1.0, 1.1), q1's
        (1.2, 1.3), q2's (1.4, 1.5). Default 2e4, chosen by measurement on
        the two cases (below).
    linearize_at : float, optional
        Crank speed (rad/s) of the linearisation; default x_r = 0 (the paper).
    placement : {"decoupled", "robust"}
        How kbar places those poles (with three outputs, many gains do).
        ``"decoupled"`` (default): the gain that makes the linearised error
        dynamics three independent second-order channels, so that an error
        of the modal estimates does not reach the theta_dot equation through
        cross gains. ``"robust"``: scipy's ``place_poles`` (Tits-Yang, well
        conditioned eigenvectors), whose cross gain from q2's error into
        theta_ddot reached 5e7 1/s^2, 600 times the nominal model's own
        coupling: around firing TDC, where two modes cannot follow the
        measured q2 (the static deflection needs more modes), that gain
        fed a 2.5e-5 rad error of q2 into theta_ddot's injection (1.3e3
        rad/s^2 at its peak, mostly but not wholly cancelled by theta's own
        term; the rest, ~20 rad/s^2, is 5 N m of friction error).
        eps_fe measured over the last cycle of four (20 %-low nominal,
        0.5 % structural damping) for bandwidth 1e4 / 1.5e4 / 2e4 / 2.5e4 /
        3e4 rad/s (decoupled: ``benchmarks/case_sensitivity.py``, re-measured
        on the corrected crank of issue 12; robust: measured before that fix,
        not re-measured):

        ========  =======================================  ======================
        case      decoupled                                robust
        ========  =======================================  ======================
        1         0.103 / 0.075 / 0.083 / 0.111 / 0.155    0.127 / 0.183 / 0.143
        2         0.235 / 0.150 / 0.123 / 0.128 / 0.158    0.298 / 0.424 / 0.665
        ========  =======================================  ======================

        Decoupled gave the same figures at 2 % damping; robust did not
        (0.121 / 0.072 / 0.093 in case 1), which is how the coupling was
        found.
    eta, rate_error_bound, df_max, boundary_layer : 3 floats each
        eq. 22's eta_i, the desired bounds on the rate errors, the guessed
        largest model error of the rate equations, the boundary layers.
    """
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"bandwidth must be > 0 rad/s, got {bandwidth!r}")
    if placement not in PLACEMENTS:
        raise ValueError(f"placement must be one of {PLACEMENTS}, got {placement!r}")
    vals = {}
    for name, v in (("eta", eta), ("rate_error_bound", rate_error_bound), ("df_max", df_max),
                    ("boundary_layer", boundary_layer)):
        arr = np.asarray(v, dtype=float)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ValueError(f"{name} must be 3 finite numbers >= 0, got {v!r}")
        vals[name] = arr
    if np.any(vals["rate_error_bound"] <= 0):
        raise ValueError("rate_error_bound must be > 0 (it divides df_max, eq. 28)")
    x0 = np.zeros(6)
    where = "x_r = 0"
    if linearize_at is not None:
        x0[3] = float(linearize_at)
        where = f"theta_dot = {linearize_at:g} rad/s"
    a = model.linearize(x0)
    c = np.hstack([np.eye(3), np.zeros((3, 3))])
    poles = -bandwidth * np.array([1.0, 1.1, 1.2, 1.3, 1.4, 1.5])
    if placement == "decoupled":
        kbar = _decoupled_gain(a, poles)
    else:
        with warnings.catch_warnings():
            # scipy warns when its robustness iteration stops early; the poles
            # themselves are checked right below
            warnings.simplefilter("ignore", UserWarning)
            kbar = place_poles(a.T, c.T, poles, method="YT").gain_matrix.T
    got = np.linalg.eigvals(a - kbar @ c)
    if not (np.allclose(np.sort(got.real), np.sort(poles), rtol=1e-6)
            and np.all(np.abs(got.imag) <= 1e-6 * bandwidth)):
        raise RuntimeError(f"pole placement failed: wanted {poles}, got {got}")
    return ObserverGains(kbar, vals["eta"], vals["rate_error_bound"], vals["df_max"],
                         vals["boundary_layer"], np.sort(got.real), where, placement)


class SlidingModeObserver(Estimator):
    """The observer of eq. 18 on a :class:`~observer.nominal.NominalModel`.

    Parameters
    ----------
    model : NominalModel
    gains : ObserverGains
    x0 : array_like, shape (6,)
        Initial estimate (the paper: (0, 5e-5, 5e-5, 100 or 125, 0, 0)).
    t0 : float
    max_substep : float
        Largest RK4 sub-step in s (default: 0.5 / (1.5 bandwidth) for the
        fastest placed pole, well inside RK4's stability region).

    Attributes
    ----------
    backend : {"numba", "python", "reference"}
        How a sample is integrated: the float kernels compiled by numba (the
        default when numba is installed), the same kernels in pure Python
        (the default otherwise), or the original numpy formulation. All three
        agree to round-off. The model's and the gains' constants are taken
        at construction.
    """

    BACKENDS = ("numba", "python", "reference")

    def __init__(self, model: NominalModel, gains: ObserverGains, x0, t0: float = 0.0,
                 max_substep: float | None = None) -> None:
        super().__init__(x0, t0)
        self.model = model
        self.gains = gains
        fastest = float(np.max(np.abs(gains.poles)))
        self.max_substep = 0.5 / fastest if max_substep is None else float(max_substep)
        self._kbar = [list(map(float, row)) for row in gains.kbar]
        self._kx = np.array(gains.df_max / gains.rate_error_bound)
        n = model.n_modes + 1
        self.injection = np.zeros(2 * n)
        self._kp, self._kc = model.kernel_constants()
        self._g = np.ascontiguousarray(np.concatenate([
            model._cbar_inv.ravel(), np.asarray(gains.kbar, dtype=float).ravel(), gains.eta,
            gains.rate_error_bound, gains.boundary_layer, self._kx]), dtype=float)
        self._w = np.zeros((8, 2 * n))
        # a subclass with its own _derivative or _step_impl keeps the generic path
        cls = type(self)
        self._own_derivative = cls._derivative is not SlidingModeObserver._derivative
        self._generic = self._own_derivative or cls._step_impl is not SlidingModeObserver._step_impl
        self.backend = "numba" if numba_available() else "python"

    @property
    def backend(self) -> str:
        return self._backend

    @backend.setter
    def backend(self, value: str) -> None:
        if value not in self.BACKENDS:
            raise ValueError(f"backend must be one of {self.BACKENDS}, got {value!r}")
        self._k = None
        if value == "numba":
            kernels = _numba_kernels()
            if kernels is None:
                raise RuntimeError(f"backend 'numba' needs numba: {_kernels.numba_error()}")
            self._k = kernels
        elif value == "python":
            self._k = {"_observer_rhs": _observer_rhs, "_observer_rk4": _observer_rk4,
                       "_observer_run": _observer_run}
        self._backend = value
        self._fast = value != "reference" and not self._generic

    # ------------------------------------------------------------ fast path
    def step(self, t: float, y, p_gas: float, t_load: float) -> np.ndarray:
        if not self._fast:
            return super().step(t, y, p_gas, t_load)
        # Estimator.step's checks and bookkeeping around the kernel
        y = np.asarray(y, dtype=float)
        self._check_inputs(y, p_gas, t_load)
        xdot = np.empty(self.x.size)
        if self._y_prev is None:
            self._k["_observer_rhs"](self.x, y, float(p_gas), float(t_load), self._kp,
                                     self._kc, self._g, xdot, self.injection, self._w[6])
            self.t = float(t)
        else:
            if not t > self.t:
                raise ValueError(f"samples must come in increasing time: t = {t!r} after "
                                 f"{self.t!r}")
            t1 = float(t)
            dt = t1 - self.t
            nsub = max(1, math.ceil(dt / self.max_substep))
            x = self.x.copy()
            self._k["_observer_rk4"](x, self._y_prev, y, float(p_gas), float(t_load), nsub,
                                     dt / nsub, self._kp, self._kc, self._g, self._w, xdot,
                                     self.injection)
            self.x = x
            self.t = t1
        self._y_prev = y
        self.xdot = xdot
        return self.x.copy()

    def _check_inputs(self, y, p_gas, t_load) -> None:
        """Estimator.step's input checks, raising its errors."""
        if y.shape != (self.n_outputs,) or not all(map(math.isfinite, y.tolist())):
            raise ValueError(f"y must be {self.n_outputs} finite sensor values, got {y!r}")
        if not (math.isfinite(p_gas) and math.isfinite(t_load)):
            raise ValueError("p_gas and t_load must be finite")

    def _derivative(self, x, y, p_gas, t_load):
        """Observer right-hand side with measurement y (3,)."""
        if self._backend == "reference":
            return self._derivative_reference(x, y, p_gas, t_load)
        y = np.asarray(y, dtype=float)
        out = np.empty(self.x.size)
        self.injection = np.empty(self.x.size)
        self._k["_observer_rhs"](np.asarray(x, dtype=float), y, float(p_gas), float(t_load),
                                 self._kp, self._kc, self._g, out, self.injection, self._w[6])
        return out

    def _step_impl(self, t0, t1, y0, y1, p_gas, t_load):
        if self._backend == "reference" or self._own_derivative:
            return self._step_impl_reference(t0, t1, y0, y1, p_gas, t_load)
        dt = t1 - t0
        nsub = max(1, math.ceil(dt / self.max_substep))
        x = self.x.copy()
        xdot = np.empty(x.size)
        self._k["_observer_rk4"](x, y0, y1, float(p_gas), float(t_load), nsub, dt / nsub,
                                 self._kp, self._kc, self._g, self._w, xdot, self.injection)
        self.x = x
        return xdot

    def run(self, t, y, p_gas, t_load, *, progress: bool = False):
        """Run over a record: t (n,), y (n, 3), p_gas and t_load (n,) or scalars.

        Returns (x_hat (n, 6), x_hat_dot (n, 6)), the same as stepping
        sample by sample; with the numba backend in one compiled loop.
        """
        if self._backend != "numba" or self._generic:
            return super().run(t, y, p_gas, t_load, progress=progress)
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        pg = np.broadcast_to(np.asarray(p_gas, dtype=float), t.shape)
        tl = np.broadcast_to(np.asarray(t_load, dtype=float), t.shape)
        started = self._y_prev is not None
        ok = (t.ndim == 1 and y.shape == (t.size, self.n_outputs) and t.size > 0
              and bool(np.all(np.isfinite(t))) and bool(np.all(np.isfinite(y)))
              and bool(np.all(np.isfinite(pg))) and bool(np.all(np.isfinite(tl)))
              and bool(np.all(np.diff(t) > 0)) and (not started or t[0] > self.t)
              and self.max_substep > 0)
        if not ok:  # the sample-by-sample loop raises where the first bad sample is
            return super().run(t, y, p_gas, t_load, progress=progress)
        ns = self.x.size
        xs = np.zeros((t.size, ns))
        xd = np.zeros((t.size, ns))
        x = self.x.copy()
        y_prev = self._y_prev if started else y[0]
        t_cur = self.t
        loop = self._k["_observer_run"]
        chunk = t.size if not progress else 2000
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=t.size, desc="observer", leave=False, mininterval=0.5)
        for a in range(0, t.size, chunk):
            b = min(a + chunk, t.size)
            t_cur = loop(x, t[a:b], np.ascontiguousarray(y[a:b]), np.ascontiguousarray(pg[a:b]),
                         np.ascontiguousarray(tl[a:b]), t_cur, np.ascontiguousarray(y_prev),
                         started, self.max_substep, self._kp, self._kc, self._g, self._w,
                         xs[a:b], xd[a:b], self.injection)
            started = True
            y_prev = y[b - 1]
            if bar is not None:
                bar.update(b - a)
        if bar is not None:
            bar.close()
        self.x = x
        self.xdot = xd[-1].copy()
        self.t = float(t_cur)
        self._y_prev = y[-1]
        return xs, xd

    # ------------------------------------------------------------ reference
    def _derivative_reference(self, x, y, p_gas, t_load):
        """Observer right-hand side with measurement y (3,): the original
        numpy formulation (``backend = "reference"``)."""
        m = self.model
        xm = m._cbar_inv @ y
        e = (x[0] - xm[0], x[1] - xm[1], x[2] - xm[2])
        f = m.rhs(x, p_gas, t_load)
        g = self.gains
        kb = self._kbar
        out = np.array(f)
        inj = np.zeros(6)
        for r in range(6):
            inj[r] = kb[r][0] * e[0] + kb[r][1] * e[1] + kb[r][2] * e[2]
        for i in range(3):
            kii = g.eta[i] + sum(abs(kb[i][j] * e[j]) for j in range(3)) + g.rate_error_bound[i]
            phi = g.boundary_layer[i]
            sw = (max(-1.0, min(1.0, e[i] / phi)) if phi > 0
                  else (1.0 if e[i] > 0 else -1.0 if e[i] < 0 else 0.0))
            inj[i] += kii * sw
            inj[i + 3] += kii * self._kx[i] * sw
        self.injection = inj
        return out - inj

    def _step_impl_reference(self, t0, t1, y0, y1, p_gas, t_load):
        """RK4 sub-steps between two samples: the original formulation."""
        deriv = self._derivative if self._own_derivative else self._derivative_reference
        dt = t1 - t0
        n = max(1, math.ceil(dt / self.max_substep))
        h = dt / n
        x = self.x
        for k in range(n):
            ya = y0 + (y1 - y0) * (k / n)
            ym = y0 + (y1 - y0) * ((k + 0.5) / n)
            yb = y0 + (y1 - y0) * ((k + 1) / n)
            k1 = deriv(x, ya, p_gas, t_load)
            k2 = deriv(x + 0.5 * h * k1, ym, p_gas, t_load)
            k3 = deriv(x + 0.5 * h * k2, ym, p_gas, t_load)
            k4 = deriv(x + h * k3, yb, p_gas, t_load)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x
        return deriv(x, y1, p_gas, t_load)
