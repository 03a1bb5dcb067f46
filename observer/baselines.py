"""The P-omega baselines the paper compares against: low-pass filtering and Taraza's method.

Both give the rigid motion (theta, theta_dot, theta_ddot) at every row of a
bench record from the encoder angles alone; :func:`observer.pipeline.estimate`
turns it into T_fe with the engine's own rigid model (eq. 30), as for every
method (``method="lowpass"`` and ``method="taraza"``). The functions here are
the pure cores (arrays in, arrays out); the pipeline wraps them.

``lowpass`` (the paper's ref. 7, Nehme, Chalhoub and Henein, JSV 236 (2000))
    The gear-end encoder speed, low-pass filtered with zero phase, in the
    crank-angle domain: the rows are taken as the times t(theta) at which
    the encoder passes its angles (what an edge-timed encoder records).
    Rows that are not uniform in angle (time-sampled records, angle noise)
    are first resampled to a uniform angle grid of the median row step by a
    cubic spline of t(theta); the speed omega = 1 / (dt/dtheta) (three-point
    differences) is filtered forward and backward by a Butterworth filter
    (``scipy.signal.sosfiltfilt``: zero phase, twice the order's
    attenuation) with the cutoff in crank-angle orders (per revolution), and
    theta_ddot = omega domega/dtheta from the filtered speed. The result is
    read back at each row's angle (cubic spline). theta is the encoder angle
    itself. The paper's point (its section 1): a cutoff low enough to remove
    the elastic vibration also removes the superharmonics of the rigid
    motion, so no cutoff is right; the tuning (:mod:`observer.tuning`)
    chooses the least wrong one.

``taraza`` (the paper's ref. 8, Taraza, Henein and Bryzik, SAE 962006)
    Two encoders, at the gear end (y1) and at the flywheel (y2), and a
    lumped-mass model of the crankshaft with one elastic mode: two inertias
    at the two encoder stations joined by the shaft's torsional spring. In
    that model the spring's torque cancels from the sum of the two
    equations of motion, so the inertia-weighted mean angle
    theta_r = (J_g y1 + J_f y2) / (J_g + J_f) moves as a rigid body: it is
    the rigid motion P-omega needs. The lumped inertias come from the engine
    file's mass model (:func:`lumped_inertias`: every part of the
    crankshaft's polar inertia split between the two stations by the lever
    rule on its axial position, the rod and piston's mean equivalent inertia
    at the crank pin). Steady state (the method's assumption): the motion is
    periodic over the 720-deg cycle about a mean speed that changes at most
    slowly, so t(theta_r) is fitted by least squares over all rows at once
    as a trend (a cubic spline in theta_r with knots ``trend_cycles`` engine
    cycles apart: the slow change of the mean speed, e.g. a dynamometer
    still settling) plus the cycle's harmonics up to ``max_order``
    crank-angle orders (orders k/2, k = 1 .. 2 max_order), with fixed
    amplitudes;
    the derivatives are the fit's, analytically:
    theta_dot = 1 / t', theta_ddot = -t'' / t'^3. (A polynomial trend left
    the fit's residual at 0.7 mrad on a rigid record whose dynamometer was
    still settling by 0.1 % a cycle, and the non-periodic residual leaked
    into every harmonic: theta_ddot off by 100-800 rad/s^2; the spline
    trend brought that to 4-12 rad/s^2.) The cycle harmonics
    average the cycles (what is not cycle-periodic, noise or a transient,
    is rejected), and the truncation drops the higher elastic modes the
    one-mode model does not describe. A record whose cycle-mean speed
    drifts by more than :data:`STEADY_DRIFT` is outside the method's
    assumption (diagnostics ``speed_drift``, and a line in
    ``steady_state``).

Units: s, rad, rad/s, rad/s^2; orders per crank revolution; Hz.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import BSpline, CubicSpline
from scipy.signal import butter, sosfiltfilt

__all__ = ["lowpass_motion", "taraza_motion", "lumped_inertias", "lumped_weights",
           "LOWPASS_CUTOFF_ORDER", "LOWPASS_FILTER_ORDER", "TARAZA_MAX_ORDER",
           "TARAZA_TREND_CYCLES", "STEADY_DRIFT"]

TWO_PI = 2.0 * math.pi
CYCLE = 4.0 * math.pi

#: default cutoff of ``lowpass``, crank-angle orders (per revolution): chosen
#: by :mod:`observer.tuning` (benchmarks/tune_methods.py, benchmarks/tuning.json:
#: held-out eps_fe 0.129 with 25 orders on the flywheel encoder against 6.48
#: with the former default, 20 orders on the gear-end encoder)
LOWPASS_CUTOFF_ORDER = 25.0
#: Butterworth order of ``lowpass`` (applied twice by filtfilt)
LOWPASS_FILTER_ORDER = 4
#: default highest crank-angle order kept by ``taraza``: chosen by
#: :mod:`observer.tuning` (held-out eps_fe 0.137 with 25 orders and a trend
#: knot every half cycle against 0.145 with 20 orders and one a cycle)
TARAZA_MAX_ORDER = 25.0
#: knot spacing of the cubic-spline trend of t(theta) in ``taraza``, engine
#: cycles (chosen with TARAZA_MAX_ORDER)
TARAZA_TREND_CYCLES = 0.5
#: relative change of the cycle-mean speed over a record beyond which the
#: steady-state assumption of ``taraza`` does not hold (flagged, not refused)
STEADY_DRIFT = 0.01

_UNIFORM_TOL = 1e-6  # relative spread of the angle step below which rows are uniform


def _check_order(name: str, value, nyquist: float) -> float:
    """A crank-angle order in (0.5, 0.8 nyquist], one line naming the field otherwise."""
    hi = 0.8 * nyquist
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and 0.5 <= value <= hi):
        raise ValueError(f"{name} must be between 0.5 and {hi:.4g} crank-angle orders "
                         f"(0.8 of this record's Nyquist order {nyquist:.4g}), got {value!r}")
    return float(value)


def _nyquist_order(theta: np.ndarray) -> float:
    step = float(np.median(np.diff(theta)))
    return math.pi / step  # samples per revolution / 2


# ------------------------------------------------------------ lowpass
def lowpass_motion(t, theta, *, cutoff_order: float | None = None,
                   cutoff_hz: float | None = None,
                   filter_order: int = LOWPASS_FILTER_ORDER
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Rigid motion from one encoder by a zero-phase low-pass filter of its speed.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Row times in s, increasing.
    theta : ndarray, shape (n,)
        Encoder angle in rad at the rows, increasing (the engine turning
        forward).
    cutoff_order : float, optional
        Cutoff in crank-angle orders (per revolution), 0.5 .. 0.8 of the
        record's Nyquist order. Default :data:`LOWPASS_CUTOFF_ORDER` unless
        ``cutoff_hz`` is given.
    cutoff_hz : float, optional
        Cutoff in Hz instead, turned into orders at the record's mean speed
        (give one of the two).
    filter_order : int
        Butterworth order, 1 .. 10 (filtfilt doubles its attenuation).

    Returns
    -------
    theta, theta_dot, theta_ddot : ndarray, shape (n,)
        rad (the encoder angle), rad/s, rad/s^2.
    settings : dict
        The cutoff in orders and in Hz at the mean speed, the filter order,
        and whether the rows were resampled to a uniform angle.
    """
    from .pipeline import finite_difference_derivatives

    t = np.asarray(t, dtype=float)
    th = np.asarray(theta, dtype=float)
    if t.size < 8:
        raise ValueError("lowpass needs at least 8 rows")
    if np.any(np.diff(th) <= 0):
        raise ValueError("lowpass needs an increasing encoder angle (the engine turning "
                         "forward)")
    if isinstance(filter_order, bool) or not isinstance(filter_order, (int, np.integer)) or \
            not 1 <= filter_order <= 10:
        raise ValueError(f"filter_order must be an integer from 1 to 10, got {filter_order!r}")
    mean_speed = float((th[-1] - th[0]) / (t[-1] - t[0]))
    rev_hz = mean_speed / TWO_PI
    nyq = _nyquist_order(th)
    if cutoff_hz is not None and cutoff_order is not None:
        raise ValueError("give cutoff_order (crank-angle orders) or cutoff_hz (Hz), not both")
    if cutoff_hz is not None:
        if isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, (int, float)) or not (
                math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"cutoff_hz must be a positive number of Hz, got {cutoff_hz!r}")
        cutoff_order = _check_order(f"cutoff_hz = {cutoff_hz!r} Hz at {rev_hz:.4g} rev/s, "
                                    "i.e. cutoff_order", cutoff_hz / rev_hz, nyq)
    else:
        cutoff_order = _check_order("cutoff_order", LOWPASS_CUTOFF_ORDER
                                    if cutoff_order is None else cutoff_order, nyq)
    dth = np.diff(th)
    step = float(np.median(dth))
    uniform = bool(np.max(np.abs(dth - step)) <= _UNIFORM_TOL * step)
    if uniform:
        grid, tg = th, t
    else:
        n = int(round((th[-1] - th[0]) / step)) + 1
        grid = th[0] + step * np.arange(n)
        grid = grid[grid <= th[-1]]
        tg = CubicSpline(th, t)(grid)
    td, tdd = finite_difference_derivatives(grid, tg)  # dt/dtheta, d2t/dtheta2
    omega = 1.0 / td
    sos = butter(filter_order, cutoff_order / nyq, output="sos")
    wf, pad_kind = _filtfilt_padded(sos, omega, step, 2.0 * nyq / cutoff_order)
    dw = finite_difference_derivatives(grid, wf)[0]  # domega/dtheta
    acc = wf * dw
    if uniform:
        w_rows, a_rows = wf, acc
    else:
        w_rows = CubicSpline(grid, wf)(np.clip(th, grid[0], grid[-1]))
        a_rows = CubicSpline(grid, acc)(np.clip(th, grid[0], grid[-1]))
    settings = {"cutoff_order": cutoff_order, "cutoff_hz_at_mean_speed": cutoff_order * rev_hz,
                "filter_order": int(filter_order), "filter": "Butterworth, sosfiltfilt",
                "end_padding": pad_kind,
                "domain": "crank angle",
                "resampled": "uniform crank angle (cubic spline of t(theta))"
                if not uniform else "no (rows uniform in angle)"}
    return th.copy(), np.asarray(w_rows), np.asarray(a_rows), settings


def _filtfilt_padded(sos, x: np.ndarray, step: float, period_samples: float
                     ) -> tuple[np.ndarray, str]:
    """Zero-phase filter of a crank-angle signal with its ends padded.

    The pad is 4 cutoff periods long (at most one engine cycle). With more
    than 1.5 engine cycles of rows, each end is padded with the signal one
    engine cycle away (720 deg), shifted to meet the end value: the filter's
    start-up transient then runs over engine-like data instead of the
    record: on a test signal (orders up to 3, 20-order cutoff, 1 deg rows)
    theta_ddot was off by 117 rad/s^2 at the record's ends with an odd
    extension and 4.5 with this one, against 1.3 inside (scipy's default
    pad is ~15 samples). Shorter records take scipy's odd extension.
    """
    n = x.size
    per_cycle = int(round(CYCLE / step))
    pad = int(min(math.ceil(4.0 * period_samples), per_cycle, n - 1))
    if n >= 1.5 * per_cycle and pad >= 1:
        head = x[per_cycle - pad:per_cycle] - x[per_cycle] + x[0]
        tail = x[n - 1 - per_cycle + 1:n - 1 - per_cycle + 1 + pad] - x[n - 1 - per_cycle] \
            + x[-1]
        ext = np.concatenate([head, x, tail])
        y = sosfiltfilt(sos, ext, padtype=None)
        return y[pad:pad + n], "one engine cycle away (720 deg), shifted to the end values"
    return sosfiltfilt(sos, x, padlen=pad), "odd extension"


# ------------------------------------------------------------ taraza
def lumped_inertias(params) -> dict[str, float]:
    """Two-inertia lumping of the crank-slider at the encoder stations, kg m^2.

    Every part of the crankshaft's mass model (:func:`crank_slider.geometry.
    crank_layout`: shaft members, gear, flywheel, counterweights) has its
    polar inertia about the shaft axis K split between the gear station and
    the flywheel station by the lever rule on the axial position of its
    centre of mass; the rod and piston add their mean equivalent inertia
    (:func:`crank_slider.load.reciprocating_inertia`, (m_rot + m_osc / 2) r^2)
    at the crank pin.

    Returns
    -------
    dict
        ``gear``, ``flywheel`` (kg m^2) and their sum ``total``.
    """
    from crank_slider.geometry import crank_layout
    from crank_slider.load import reciprocating_inertia

    lay = crank_layout(params)
    z_g = float(lay.nodes["gear"][2])
    z_f = float(lay.nodes["flywheel"][2])
    parts = [m.piece(0.0, 1.0, params.density) for m in lay.members]
    parts += [lump.props for lump in lay.lumps]
    j_g = j_f = 0.0
    for mp in parts:
        j = float(mp.about(np.zeros(3))[2, 2])
        s = (float(mp.com[2]) - z_g) / (z_f - z_g)
        j_g += (1.0 - s) * j
        j_f += s * j
    j_rs = reciprocating_inertia(params)
    z_pin = 0.5 * (float(lay.nodes["web1_tip"][2]) + float(lay.nodes["web2_tip"][2]))
    s = (z_pin - z_g) / (z_f - z_g)
    j_g += (1.0 - s) * j_rs
    j_f += s * j_rs
    return {"gear": j_g, "flywheel": j_f, "total": j_g + j_f}


def lumped_weights(params) -> tuple[float, float]:
    """(w_gear, w_flywheel), summing to 1: theta_r = w_gear y1 + w_flywheel y2."""
    j = lumped_inertias(params)
    return j["gear"] / j["total"], j["flywheel"] / j["total"]


def _trend_knots(th0: float, th1: float, trend_cycles: float) -> np.ndarray:
    """Clamped cubic B-spline knots over [th0, th1], about ``trend_cycles`` engine
    cycles apart."""
    n = max(1, int(round((th1 - th0) / (CYCLE * trend_cycles))))
    inner = np.linspace(th0, th1, n + 1)
    return np.concatenate([[th0] * 3, inner, [th1] * 3])


def taraza_motion(t, y1, y2, weights: tuple[float, float], *,
                  max_order: float = TARAZA_MAX_ORDER,
                  trend_cycles: float = TARAZA_TREND_CYCLES
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict, dict]:
    """Rigid motion from two encoders and a two-inertia model, at steady state.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Row times in s.
    y1, y2 : ndarray, shape (n,)
        Gear-end and flywheel-end encoder angles, rad.
    weights : (float, float)
        (w_gear, w_flywheel) of :func:`lumped_weights`.
    max_order : float
        Highest crank-angle order kept (per revolution), 0.5 .. 0.8 of the
        record's Nyquist order; the fit has 2 max_order cycle harmonics.
    trend_cycles : float
        Knot spacing of the cubic-spline trend of t(theta_r), engine cycles,
        0.5 .. 1000 (large: one cubic over the record, a constant or slowly
        changing mean speed).

    Returns
    -------
    theta, theta_dot, theta_ddot : ndarray, shape (n,)
        rad (theta_r, measured), rad/s, rad/s^2 (the fit's derivatives).
    settings, diagnostics : dict
        Settings (weights, orders, harmonics); diagnostics ``speed_drift``
        (relative change of the cycle-mean speed, first to last complete
        cycle), ``fit_residual_rad`` (RMS of the fit's time residual times
        the mean speed), ``steady_state`` (a sentence).
    """
    t = np.asarray(t, dtype=float)
    w1, w2 = (float(w) for w in weights)
    th = w1 * np.asarray(y1, dtype=float) + w2 * np.asarray(y2, dtype=float)
    if t.size < 8 or np.any(np.diff(th) <= 0):
        raise ValueError("taraza needs at least 8 rows with an increasing lumped angle "
                         "(the engine turning forward)")
    if isinstance(trend_cycles, bool) or not isinstance(trend_cycles, (int, float)) or not (
            math.isfinite(trend_cycles) and 0.5 <= trend_cycles <= 1000):
        raise ValueError(f"trend_cycles must be between 0.5 and 1000 engine cycles (knot "
                         f"spacing of the trend), got {trend_cycles!r}")
    span = float(th[-1] - th[0])
    if span < CYCLE * 0.999:
        raise ValueError(f"taraza needs at least one complete 720-deg cycle (the record "
                         f"covers {math.degrees(span):.0f} deg)")
    max_order = _check_order("max_order", max_order, _nyquist_order(th))
    k = np.arange(1, int(math.floor(2.0 * max_order + 1e-9)) + 1, dtype=float)
    knots = _trend_knots(float(th[0]), float(th[-1]), float(trend_cycles))
    basis = BSpline.design_matrix(th, knots, 3).toarray()
    nb = basis.shape[1]
    arg = np.outer(th, 0.5 * k)
    cos, sin = np.cos(arg), np.sin(arg)
    a = np.hstack([basis, cos, sin])
    tc = float(np.mean(t))
    # the trend and the lowest harmonics overlap (a spline with knots a
    # cycle apart can follow order 0.5): the minimum-norm solution splits
    # them somehow, and only their sum, which is well determined, is used
    coef, *_ = np.linalg.lstsq(a, t - tc, rcond=None)
    resid = t - tc - a @ coef
    trend = BSpline(knots, coef[:nb], 3)
    ca, sa = coef[nb:nb + k.size], coef[nb + k.size:]
    hk = 0.5 * k
    t1 = trend.derivative(1)(th) + (-sin * hk) @ ca + (cos * hk) @ sa
    t2 = trend.derivative(2)(th) + (-cos * hk**2) @ ca + (-sin * hk**2) @ sa
    omega = 1.0 / t1
    acc = -t2 * omega**3
    mean_speed = span / float(t[-1] - t[0])
    # cycle-mean speeds of the complete cycles (from the rows, not the fit)
    n_cyc = int(span // CYCLE)
    means = []
    for j in range(n_cyc):
        a0, b0 = th[0] + CYCLE * j, th[0] + CYCLE * (j + 1)
        ta, tb = np.interp([a0, b0], th, t)
        means.append(CYCLE / (tb - ta))
    drift = float(abs(means[-1] - means[0]) / means[0]) if len(means) > 1 else 0.0
    steady = (f"cycle-mean speed drifts by {100 * drift:.2f} %: "
              + ("steady state (the method's assumption holds)" if drift <= STEADY_DRIFT
                 else f"NOT steady state (above {100 * STEADY_DRIFT:g} %): taraza's fit "
                      "assumes a cycle-periodic motion"))
    settings = {"weights": [w1, w2], "max_order": max_order, "harmonics": int(k.size),
                "trend_cycles": float(trend_cycles),
                "model": "two inertias, one elastic mode",
                "derivatives": "least-squares fit of t(theta_r): cubic-spline trend + cycle "
                               "harmonics"}
    diag = {"speed_drift": drift, "fit_residual_rad": float(np.sqrt(np.mean(resid**2))
                                                           * mean_speed),
            "steady_state": steady}
    return th, omega, acc, settings, diag
