"""Sampled-data estimators: the nominal model between samples, a correction at each sample.

An indicating system records 0.1-1 degree of crank angle per sample (116 us
at 1 deg and 1432 rpm). The continuous observer of :mod:`observer.smo`
interpolates the measurements between samples inside its Runge-Kutta steps
and uses continuous-time gains; at omega T = 2-7 that breaks down (eps_fe
5.8 at 1 deg per sample). The estimators here are continuous-discrete
instead (predict / correct):

* **predict**: from the last corrected state, the nominal model (eq. 13,
  :func:`observer.kernels.nominal_rhs`) plus one unknown acceleration per
  channel, d = (d_theta, d_q1, d_q2), held over the interval, integrated by
  RK4 sub-steps to the new sample's time; the gas pressure and the load
  linear between the two samples (both known when the new sample arrives:
  causal). The measurements are *not* interpolated.
* **correct**: with the measured states z = Cbar^-1 y (eq. 15) and the
  innovation e_i = z_i - x_i per channel, each channel's (position, rate,
  unknown acceleration) moves by a gain designed for that sample interval
  (a table over the intervals of the record, linear between its points),
  the channels weighted independently (a full, correlated measurement
  covariance gave cross gains and errors up to 15 in a prototype).
* **output**: theta_ddot = f(x+)_theta + d_theta at the sample, the
  acceleration the P-omega method needs; f is the nominal model, so d
  carries the friction and the nominal model's errors.

Two gain designs on that one structure (one compiled loop, ``_cd_run``):

``kalman`` (:class:`KalmanObserver`)
    The steady-state Kalman gain of each channel's linearised model (x_r =
    0) with white jerk noise of intensity ``accel_noise`` (rad^2/s^5) on its
    unknown acceleration and measurement noise ``meas_noise`` (rad, RMS),
    discretised exactly for the interval (Van Loan).
``smo`` (:class:`SampledSlidingModeObserver`)
    The paper's observer (eq. 18-28) made sample-aware: a Luenberger
    correction placing each channel's three error poles at exp(-lambda T)
    for continuous poles lambda = bandwidth x (1, 1.1, 1.2) (discrete pole
    placement, so omega T may be large), plus the switching term of eq.
    27-28 over the interval, k_ii T sat(e+_i / phi_i) on the position and
    k_(i+3)i T sat(e+_i / phi_i) on the rate, with the boundary layer phi_i,
    e+_i = (1 - L_i0) e_i the position error the linear correction leaves
    (applied to the prediction error itself, the switching kicks of the
    modal channels, ~3 rad/s a sample at 1 deg, made the estimate diverge).

Units: s, rad, rad/s, rad/s^2, Pa (across the piston), N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm
from scipy.signal import place_poles

from . import kernels as _kernels
from .kernels import kernel, nominal_rhs
from .nominal import NominalModel

__all__ = ["SampledGains", "SampledDataEstimator", "KalmanObserver",
           "SampledSlidingModeObserver", "design_kalman", "design_sampled_smo",
           "interval_grid"]


# ---------------------------------------------------------------- kernels
@kernel(inline=True)
def _cd_predict(x, d, p0, p1, l0, l1, nsub, h, P, C, W):
    """nsub RK4 sub-steps of h from x (in place): x' = f(x, p, l) + (0, d),
    p and l linear from (p0, l0) to (p1, l1) over the nsub h interval."""
    nn = x.size
    n = nn // 2
    k1, k2, k3, k4, xt = W[0], W[1], W[2], W[3], W[4]
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(nsub):
        fa, fm, fb = k / nsub, (k + 0.5) / nsub, (k + 1) / nsub
        nominal_rhs(x, p0 + (p1 - p0) * fa, l0 + (l1 - l0) * fa, P, C, k1)
        for r in range(nn):
            xt[r] = x[r] + hh * (k1[r] + (d[r - n] if r >= n else 0.0))
        pm, lm = p0 + (p1 - p0) * fm, l0 + (l1 - l0) * fm
        nominal_rhs(xt, pm, lm, P, C, k2)
        for r in range(nn):
            xt[r] = x[r] + hh * (k2[r] + (d[r - n] if r >= n else 0.0))
        nominal_rhs(xt, pm, lm, P, C, k3)
        for r in range(nn):
            xt[r] = x[r] + h * (k3[r] + (d[r - n] if r >= n else 0.0))
        nominal_rhs(xt, p0 + (p1 - p0) * fb, l0 + (l1 - l0) * fb, P, C, k4)
        for r in range(nn):
            dd = d[r - n] if r >= n else 0.0
            x[r] = x[r] + h6 * (k1[r] + 2.0 * k2[r] + 2.0 * k3[r] + k4[r]) + h * dd


@kernel(inline=True)
def _cd_gain_row(gT, gL, dt, out):
    """The gain table's row at interval dt, linear between grid points
    (clamped at the ends), into out."""
    m = gT.size
    if dt <= gT[0] or m == 1:
        for c in range(out.size):
            out[c] = gL[0, c]
        return
    if dt >= gT[m - 1]:
        for c in range(out.size):
            out[c] = gL[m - 1, c]
        return
    j = np.searchsorted(gT, dt) - 1
    w = (dt - gT[j]) / (gT[j + 1] - gT[j])
    for c in range(out.size):
        out[c] = gL[j, c] + w * (gL[j + 1, c] - gL[j, c])


@kernel()
def _cd_run(x, d, t, y, cinv, pg, tl, t_prev, p_prev, l_prev, started, max_substep, P, C, gT,
            gL, phi, W, g, xs, ds, acc, innov, sat_frac):
    """The estimator over samples: x (2n,), d (n,) advanced in place; per
    sample k: xs[k] (corrected state), ds[k], acc[k] (f(x+) + d, rad/s^2),
    innov[k] (z - x before the correction, z = Cbar^-1 y[k] with cinv the
    (n * n,) row-major inverse, summed left to right, so that a record and
    its samples one by one give the same bits), sat_frac[k] (channels
    outside their boundary layer, 0..1). g: (6n,) scratch for the gain row.
    Returns (t, p_gas, t_load) of the last sample."""
    n = d.size
    z = W[6]
    for k in range(t.size):
        for i in range(n):
            zi = 0.0
            for j in range(n):
                zi += cinv[i * n + j] * y[k, j]
            z[i] = zi
        if started:
            dt = t[k] - t_prev
            nsub = max(1, math.ceil(dt / max_substep))
            _cd_predict(x, d, p_prev, pg[k], l_prev, tl[k], nsub, dt / nsub, P, C, W)
            _cd_gain_row(gT, gL, dt, g)
            nsat = 0
            for i in range(n):
                e = z[i] - x[i]
                innov[k, i] = e
                s = 0.0
                if phi[i] > 0.0:
                    # the switching term acts on the error left after the
                    # linear correction (the sampled counterpart of the
                    # continuous observer's error), not on the prediction
                    # error, which is what the linear gain removes
                    ep = (1.0 - g[3 * i]) * e
                    s = max(-1.0, min(1.0, ep / phi[i]))
                    if abs(ep) >= phi[i]:
                        nsat += 1
                x[i] += g[3 * i] * e + g[3 * n + 3 * i] * s
                x[n + i] += g[3 * i + 1] * e + g[3 * n + 3 * i + 1] * s
                d[i] += g[3 * i + 2] * e + g[3 * n + 3 * i + 2] * s
            sat_frac[k] = nsat / n
        else:
            for i in range(n):  # start on the measurement
                innov[k, i] = z[i] - x[i]
                x[i] = z[i]
            sat_frac[k] = 0.0
            started = True
        nominal_rhs(x, pg[k], tl[k], P, C, W[5])
        for i in range(n):
            acc[k, i] = W[5][n + i] + d[i]
            ds[k, i] = d[i]
        for r in range(x.size):
            xs[k, r] = x[r]
        t_prev = t[k]
        p_prev = pg[k]
        l_prev = tl[k]
    return t_prev, p_prev, l_prev


# ---------------------------------------------------------------- gains
def interval_grid(intervals, *, step: float = 0.05, max_points: int = 16) -> np.ndarray:
    """A grid of sample intervals (s) spanning ``intervals`` for a gain
    table: log-spaced about ``step`` (5 %) apart, 2 to ``max_points``
    points (one if all are equal to 1e-9). The gains change smoothly with
    the interval (roughly as a power of it), so linear interpolation over 5 %
    is good to ~3e-4 of a gain."""
    dt = np.asarray(intervals, dtype=float)
    if dt.size == 0 or not np.all(np.isfinite(dt)) or np.any(dt <= 0):
        raise ValueError("sample intervals must be finite and > 0 s")
    lo, hi = float(dt.min()), float(dt.max())
    if hi - lo <= 1e-9 * hi:
        return np.array([hi])
    points = int(np.clip(math.ceil(math.log(hi / lo) / math.log1p(step)) + 1, 2, max_points))
    return np.geomspace(lo, hi, points)


@dataclass(frozen=True)
class SampledGains:
    """Correction gains of a sampled-data estimator, tabulated over the interval.

    intervals : (m,) s, increasing.
    correction : (m, n, 3) gains of each channel's (position, rate,
        acceleration) on its innovation (1, 1/s, 1/s^2).
    switching : (m, n, 3) corrections (rad, rad/s, rad/s^2) at |sat| = 1.
    boundary_layer : (n,) rad (0: no switching term).
    design : how the gains were made (method and its settings), for results.
    innovation_variance : (m, n) rad^2, the innovation variance the design
        expects (Kalman: H P H^T + R), or None.
    """

    intervals: np.ndarray
    correction: np.ndarray
    switching: np.ndarray
    boundary_layer: np.ndarray
    design: dict = field(default_factory=dict)
    innovation_variance: np.ndarray | None = None

    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """(gT (m,), gL (m, 6n)): the kernel's layout (correction, then switching)."""
        m, n, _ = self.correction.shape
        gl = np.hstack([self.correction.reshape(m, 3 * n), self.switching.reshape(m, 3 * n)])
        return np.ascontiguousarray(self.intervals, dtype=float), np.ascontiguousarray(gl)


def _channel_blocks(model: NominalModel) -> list[tuple[float, float]]:
    """Each channel's own linearised dynamics at x_r = 0: (a_i, c_i) of
    x_i'' = a_i x_i + c_i x_i' (stiffness and damping per unit modal mass;
    ~0 for theta)."""
    a = model.linearize()
    n = model.n_modes + 1
    return [(float(a[n + i, i]), float(a[n + i, n + i])) for i in range(n)]


def _channel_ct(a: float, c: float) -> np.ndarray:
    return np.array([[0.0, 1.0, 0.0], [a, c, 1.0], [0.0, 0.0, 0.0]])


def _discretise(ac: np.ndarray, q: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Qd) for x' = Ac x + G w, G = (0, 0, 1), E[w w] = q delta (Van Loan)."""
    gq = np.zeros((3, 3))
    gq[2, 2] = q
    big = np.zeros((6, 6))
    big[:3, :3] = -ac
    big[:3, 3:] = gq
    big[3:, 3:] = ac.T
    e = expm(big * dt)
    phi = e[3:, 3:].T
    qd = phi @ e[:3, 3:]
    return phi, 0.5 * (qd + qd.T)


def _as_channels(name: str, value, n: int, *, positive: bool = True) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)) or (np.any(arr <= 0) if positive else np.any(arr < 0)):
        rel = "> 0" if positive else ">= 0"
        raise ValueError(f"{name} must be {n} finite numbers {rel}, got {value!r}")
    return arr


# rad: the measurement noise is never assumed below this. Far below any real
# bench (edges timed at 80 MHz at 700 rpm: 9e-7 rad; 1 GHz: 7e-8 rad), it
# only matters on noise-free simulated records, where the noise estimated
# from the innovations is of order 1e-10 rad: a floor of 1e-8 held the
# bandwidth down there (eps_fe 0.042 against 0.018 at 0.075 deg, case 1)
MEAS_NOISE_FLOOR = 1e-9


@kernel()
def _filter_dare_kernel(phi, qd, r2, tol, max_iter, out):
    """The doubling iteration of :func:`_filter_dare` into out (3, 3); returns
    the iterations taken, or -1 if it did not converge."""
    a = np.ascontiguousarray(phi.T)
    g = np.zeros((3, 3))
    g[0, 0] = 1.0 / r2
    h = qd.copy()
    eye = np.eye(3)
    for it in range(max_iter):
        w = np.linalg.solve(eye + g @ h, eye)
        at = np.ascontiguousarray(a.T)
        aw = a @ w
        a_new = aw @ a
        g_new = g + aw @ g @ at
        h_new = h + at @ h @ w @ a
        done = np.max(np.abs(h_new - h)) <= tol * np.max(np.abs(h_new))
        a = a_new
        g = 0.5 * (g_new + np.ascontiguousarray(g_new.T))
        h = 0.5 * (h_new + np.ascontiguousarray(h_new.T))
        if done:
            for i in range(3):
                for j in range(3):
                    out[i, j] = h[i, j]
            return it + 1
    return -1


def _filter_dare(phi: np.ndarray, qd: np.ndarray, r2: float, *, tol: float = 1e-13,
                 max_iter: int = 60) -> np.ndarray:
    """A priori steady-state covariance P of the filter Riccati equation

        P = Phi P Phi^T - Phi P H^T (H P H^T + r2)^-1 H P Phi^T + Qd,  H = (1, 0, 0),

    by the structure-preserving doubling algorithm (quadratic convergence,
    ~10 iterations here), compiled with the other kernels: scipy's
    generalised-eigenvalue solve_discrete_are, which it is tested against,
    left residuals up to 8e-4 on these channels, and the numpy version of
    this loop was the largest cost of an estimate (36 designs, 0.1 s)."""
    k = _kernels.compiled()
    f = k["_filter_dare_kernel"] if k is not None else _filter_dare_kernel
    out = np.empty((3, 3))
    if f(np.ascontiguousarray(phi, dtype=float), np.ascontiguousarray(qd, dtype=float),
         float(r2), float(tol), int(max_iter), out) < 0:
        raise RuntimeError("the Kalman gain design did not converge (doubling algorithm)")
    return out


def design_kalman(model: NominalModel, intervals, *, accel_noise, meas_noise) -> SampledGains:
    """Steady-state Kalman correction gains per channel and sample interval.

    Parameters
    ----------
    model : NominalModel
    intervals : array_like
        Grid of sample intervals (s), e.g. :func:`interval_grid` of a record.
    accel_noise : float or (n,)
        Intensity of the white jerk driving each channel's unknown
        acceleration, rad^2/s^5: how fast the model's error (friction, the
        nominal parameters' error) may change. Higher: faster, noisier.
    meas_noise : float or (n,)
        RMS noise of the measured states z = Cbar^-1 y, rad (floored at
        ``MEAS_NOISE_FLOOR``, 1e-9 rad).
    """
    n = model.n_modes + 1
    q = _as_channels("accel_noise", accel_noise, n)
    r = np.maximum(_as_channels("meas_noise", meas_noise, n, positive=False),
                   MEAS_NOISE_FLOOR)
    grid = np.asarray(intervals, dtype=float)
    blocks = _channel_blocks(model)
    h = np.array([[1.0, 0.0, 0.0]])
    gains = np.zeros((grid.size, n, 3))
    s_var = np.zeros((grid.size, n))
    for k, dt in enumerate(grid):
        for i, (a, c) in enumerate(blocks):
            phi, qd = _discretise(_channel_ct(a, c), q[i], float(dt))
            p = _filter_dare(phi, qd, r[i] ** 2)
            s_var[k, i] = float((h @ p @ h.T)[0, 0]) + r[i] ** 2
            gains[k, i] = (p @ h.T).ravel() / s_var[k, i]
    design = {"method": "kalman", "accel_noise": q.tolist(), "meas_noise": r.tolist(),
              "linearized_at": "x_r = 0"}
    return SampledGains(grid, gains, np.zeros_like(gains), np.zeros(n), design, s_var)


def design_sampled_smo(model: NominalModel, intervals, *, bandwidth=2.0e4,
                       eta=1e-3, rate_error_bound=0.5, df_max=(300.0, 3e4, 3e4),
                       boundary_layer=(2e-4, 2e-5, 2e-5)) -> SampledGains:
    """Correction gains of the sample-aware sliding-mode observer.

    The Luenberger part places each channel's three a-posteriori error poles
    at z = exp(lambda T), lambda = ``bandwidth`` x (-1, -1/2 +- i sqrt(3)/2)
    rad/s (a Butterworth pattern; ``bandwidth``: one number, or one per channel),
    for the channel's model discretised over T (exactly, so omega T may be
    large). The switching part (eq. 27-28, with the constant part of
    k_ii): k_ii = eta_i + rate_error_bound_i and k_(i+3)i = k_ii df_max_i /
    rate_error_bound_i, applied over the interval, k T sat(e_i / phi_i).
    """
    n = model.n_modes + 1
    bw = _as_channels("bandwidth", bandwidth, n)
    eta = _as_channels("eta", eta, n, positive=False)
    xb = _as_channels("rate_error_bound", rate_error_bound, n)
    dfm = _as_channels("df_max", df_max, n, positive=False)
    bl = _as_channels("boundary_layer", boundary_layer, n, positive=False)
    grid = np.asarray(intervals, dtype=float)
    blocks = _channel_blocks(model)
    h = np.array([[1.0, 0.0, 0.0]])
    # a third-order Butterworth pattern on a circle of radius bandwidth: one
    # real pole and a pair at 60 deg from it (three real poles 1.0/1.1/1.2
    # x bandwidth gave eps_fe 0.25 to 217 at 1 deg per sample: see the README)
    spread = np.array([-1.0, complex(-0.5, math.sqrt(3) / 2), complex(-0.5, -math.sqrt(3) / 2)])
    gains = np.zeros((grid.size, n, 3))
    sw = np.zeros((grid.size, n, 3))
    kii = eta + xb
    for k, dt in enumerate(grid):
        for i, (a, c) in enumerate(blocks):
            zp = np.exp(bw[i] * spread * float(dt))
            phi = expm(_channel_ct(a, c) * float(dt))
            # error after correction: e+ = (I - L H) Phi e+_prev; the poles of
            # Phi^T - (H Phi)^T L^T are placed (single output: unique gain)
            res = place_poles(phi.T, (h @ phi).T, zp)
            gains[k, i] = np.real(res.gain_matrix).ravel()
            if bl[i] > 0:
                sw[k, i] = (kii[i] * dt, kii[i] * dfm[i] / xb[i] * dt, 0.0)
    design = {"method": "smo", "bandwidth": bw.tolist(), "eta": eta.tolist(),
              "rate_error_bound": xb.tolist(), "df_max": dfm.tolist(),
              "boundary_layer": bl.tolist(), "linearized_at": "x_r = 0"}
    return SampledGains(grid, gains, sw, bl, design)


# ---------------------------------------------------------------- estimators
@dataclass
class SampledRun:
    """What a sampled-data estimator gives over a record (rows = samples).

    x : (N, 2n) corrected states (theta, q..., rates), rad and rad/s.
    d : (N, n) unknown accelerations, rad/s^2.
    acceleration : (N, n) f(x+) + d, rad/s^2 (column 0: theta_ddot).
    innovation : (N, n) z - x before each correction, rad.
    saturated : (N,) fraction of channels outside their boundary layer.
    """

    x: np.ndarray
    d: np.ndarray
    acceleration: np.ndarray
    innovation: np.ndarray
    saturated: np.ndarray


class SampledDataEstimator:
    """Predict with the nominal model between samples, correct at each sample.

    The estimator contract of the sampled-data methods: :meth:`step` takes
    one sample (on-line), :meth:`run` a whole record (one compiled loop);
    both give the same numbers. Subclasses only design the gains.

    Parameters
    ----------
    model : NominalModel
    gains : SampledGains
    x0 : array_like, shape (2n,), optional
        Initial state; its positions are replaced by the first sample's
        measured states. Default: zero rates.
    max_substep : float, optional
        Largest RK4 sub-step of the prediction, s. Default 1 / omega_max of
        the nominal model's fastest mode (omega h <= 1, well inside RK4's
        stability region; 147 us for the 1.085 kHz mode (134 us for the 1.19 kHz
        it had before the mass-model fix of issue 12): one step a sample at
        1 deg and 1432 rpm). Finer steps moved eps_fe in the 4th digit
        (kalman, 20 %-low nominal, ideal rows: 0.0786 against 0.0787 with
        25 us steps at 0.95 deg per row, case 2; 0.0479 against 0.0480 at
        0.9 deg, case 1), as the correction at every sample absorbs the
        prediction's error.
    """

    name = "sampled"

    def __init__(self, model: NominalModel, gains: SampledGains, x0=None, *,
                 max_substep: float | None = None) -> None:
        n = model.n_modes + 1
        self.model = model
        self.gains = gains
        self.n_channels = n
        x0 = np.zeros(2 * n) if x0 is None else np.asarray(x0, dtype=float).copy()
        if x0.shape != (2 * n,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {2 * n} finite numbers (positions and rates), got "
                             f"{x0!r}")
        if max_substep is None:
            max_substep = 1.0 / float(np.max(model.modal.omega))
        if not (math.isfinite(max_substep) and max_substep > 0):
            raise ValueError(f"max_substep must be > 0 s, got {max_substep!r}")
        if gains.correction.shape[1] != n:
            raise ValueError(f"gains are for {gains.correction.shape[1]} channels, the model "
                             f"has {n}")
        self.x = x0
        self.d = np.zeros(n)
        self.max_substep = float(max_substep)
        self.t = None
        self._p = 0.0
        self._l = 0.0
        self._P, self._C = model.kernel_constants()
        self._gT, self._gL = gains.table()
        self._phi = np.ascontiguousarray(gains.boundary_layer, dtype=float)
        self._W = np.zeros((7, 2 * n))
        self._g = np.zeros(6 * n)
        self._cinv = np.ascontiguousarray(model._cbar_inv, dtype=float)
        self.backend = "numba" if _kernels.numba_available() else "python"

    @property
    def backend(self) -> str:
        return self._backend

    @backend.setter
    def backend(self, value: str) -> None:
        if value == "numba":
            k = _kernels.compiled()
            if k is None:
                raise RuntimeError(f"backend 'numba' needs numba: {_kernels.numba_error()}")
            self._run = k["_cd_run"]
        elif value == "python":
            self._run = _cd_run
        else:
            raise ValueError(f"backend must be 'numba' or 'python', got {value!r}")
        self._backend = value

    def measured_states(self, y) -> np.ndarray:
        """z = Cbar^-1 y (eq. 15), (N, n) from y (N, n)."""
        return np.asarray(y, dtype=float) @ self._cinv.T

    def run(self, t, y, p_gas, t_load) -> SampledRun:
        """Over a record: t (N,) s, y (N, n) rad, p_gas (N,) Pa, t_load (N,) N m."""
        t = np.ascontiguousarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        n = self.n_channels
        pg = np.ascontiguousarray(np.broadcast_to(np.asarray(p_gas, dtype=float), t.shape))
        tl = np.ascontiguousarray(np.broadcast_to(np.asarray(t_load, dtype=float), t.shape))
        if t.ndim != 1 or y.shape != (t.size, n):
            raise ValueError(f"t must be (N,) and y (N, {n}); got {t.shape} and {y.shape}")
        for name, arr in (("t", t), ("y", y), ("p_gas", pg), ("t_load", tl)):
            if not np.all(np.isfinite(arr)):
                k = int(np.argmax(~np.isfinite(arr).reshape(t.size, -1).all(axis=1)))
                raise ValueError(f"{name} is not finite at sample {k}")
        dts = np.diff(t)
        if t.size and self.t is not None and not t[0] > self.t:
            raise ValueError(f"samples must come in increasing time: t = {t[0]!r} after "
                             f"{self.t!r}")
        if np.any(dts <= 0):
            k = int(np.argmax(dts <= 0)) + 1
            raise ValueError(f"samples must come in increasing time: t[{k}] = {t[k]!r} after "
                             f"{t[k - 1]!r}")
        y = np.ascontiguousarray(y)
        nr = t.size
        xs, ds = np.zeros((nr, 2 * n)), np.zeros((nr, n))
        acc, innov, sat = np.zeros((nr, n)), np.zeros((nr, n)), np.zeros(nr)
        started = self.t is not None
        t_prev = self.t if started else 0.0
        out = self._run(self.x, self.d, t, y, self._cinv.ravel(), pg, tl, t_prev, self._p,
                        self._l, started,
                        self.max_substep, self._P, self._C, self._gT, self._gL, self._phi,
                        self._W, self._g, xs, ds, acc, innov, sat)
        if nr:
            self.t, self._p, self._l = (float(v) for v in out)
        return SampledRun(xs, ds, acc, innov, sat)

    def step(self, t: float, y, p_gas: float, t_load: float) -> np.ndarray:
        """One sample (on-line): t in s, y (n,) rad, p_gas Pa, t_load N m;
        returns the corrected state (a copy). The acceleration estimate of
        the sample is :attr:`acceleration`."""
        r = self.run(np.array([float(t)]), np.asarray(y, dtype=float).reshape(1, -1),
                     float(p_gas), float(t_load))
        self.acceleration = r.acceleration[0]
        self.innovation = r.innovation[0]
        return self.x.copy()


class KalmanObserver(SampledDataEstimator):
    """Continuous-discrete Kalman-type observer with unknown-acceleration
    states (method ``kalman``); gains from :func:`design_kalman`."""

    name = "kalman"


class SampledSlidingModeObserver(SampledDataEstimator):
    """The paper's sliding-mode observer made sample-aware (method ``smo``);
    gains from :func:`design_sampled_smo`."""

    name = "smo"


def noise_from_innovations(model: NominalModel, gains: SampledGains, dt: float,
                           innovation: np.ndarray) -> np.ndarray:
    """Measurement noise (rad RMS, per channel) implied by a run's innovations.

    For white measurement noise of unit variance alone, the steady-state
    innovation of a channel has variance gamma = 1 + H X H^T, X the state
    covariance of the closed-loop predictor x-_(k+1) = Phi (I - L H) x-_k +
    Phi L n_k (a discrete Lyapunov equation, at the interval dt). The
    innovations also carry the model's error, so var(e) / gamma is an upper
    bound of the noise variance: run with a small assumed noise (high
    gains, gamma of order 10-20) it is close to the noise where the noise
    dominates, and small on noise-free data.

    innovation : (N, n) rad, the run's innovations (start-up excluded by the caller).
    """
    from scipy.linalg import solve_discrete_lyapunov

    n = model.n_modes + 1
    blocks = _channel_blocks(model)
    k = int(np.clip(np.searchsorted(gains.intervals, dt), 0, gains.intervals.size - 1))
    h = np.array([[1.0, 0.0, 0.0]])
    out = np.zeros(n)
    for i, (a, c) in enumerate(blocks):
        phi = expm(_channel_ct(a, c) * float(dt))
        lg = gains.correction[k, i].reshape(3, 1)
        acl = phi @ (np.eye(3) - lg @ h)
        b = phi @ lg
        x = solve_discrete_lyapunov(acl, b @ b.T, method="bilinear")
        gamma = 1.0 + float((h @ x @ h.T)[0, 0])
        out[i] = math.sqrt(float(np.mean(np.square(innovation[:, i]))) / gamma)
    return out


def innovation_nll(gains: SampledGains, t, innovation, channel: int = 0,
                   start: int = 0) -> float:
    """Mean negative log-likelihood of one channel's innovations under the
    design's own innovation variance (Gaussian, per sample: log S + e^2 / S),
    from sample ``start`` on: the prediction-error criterion by which a
    Kalman filter's noise intensities are tuned from data alone."""
    if gains.innovation_variance is None:
        raise ValueError("these gains carry no innovation variance (not a Kalman design)")
    dt = np.diff(np.asarray(t, dtype=float))[max(start, 1) - 1:]
    e = np.asarray(innovation, dtype=float)[max(start, 1):, channel]
    sv = np.interp(dt, gains.intervals, gains.innovation_variance[:, channel])
    return float(np.mean(np.log(sv) + e * e / sv))


def equivalent_bandwidth(model: NominalModel, gains: SampledGains, dt: float) -> np.ndarray:
    """Per channel, the continuous bandwidth (rad/s) of a design's error
    dynamics at interval dt: the geometric mean of |ln z| / dt over the
    three closed-loop poles z of (I - L H) Phi. How the ``smo`` method takes
    its bandwidth from the Kalman design of the same record by default (a
    fixed 2e4 rad/s gave eps_fe 3.7 on a realistic 1 deg record, where the
    Kalman design chose ~1e4)."""
    blocks = _channel_blocks(model)
    k = int(np.clip(np.searchsorted(gains.intervals, dt), 0, gains.intervals.size - 1))
    h = np.array([[1.0, 0.0, 0.0]])
    out = np.zeros(len(blocks))
    for i, (a, c) in enumerate(blocks):
        phi = expm(_channel_ct(a, c) * float(dt))
        lg = gains.correction[k, i].reshape(3, 1)
        z = np.linalg.eigvals((np.eye(3) - lg @ h) @ phi)
        lam = np.abs(np.log(np.maximum(np.abs(z), 1e-12).astype(complex)
                            * np.exp(1j * np.angle(z)))) / dt
        out[i] = float(np.exp(np.mean(np.log(lam))))
    return out
