"""Friction from a bench record, without the truth: ``estimate(record, params, method=...)``.

What a user runs on their own files. The record (:class:`crank_slider.records.
BenchRecord`, or anything with its fields) brings the measured signals: time,
the encoder angles y1 (and y2), the twist y3, the absolute cylinder pressure,
and the load torque. The engine file (:class:`crank_slider.EngineParameters`)
brings geometry, masses, inertias and stiffnesses - never its friction model
(friction is what is estimated) and never a built-in gas trace (the record's
pressure is used). Each method gives the rigid motion (theta, theta_dot,
theta_ddot) at every row; the P-omega method (eq. 30, on the engine's own
rigid model, :class:`observer.p_omega.TabulatedPOmega`) turns it into T_fe.

Methods (``METHODS``; each says which channels it needs):

``kalman`` (default)
    Continuous-discrete Kalman-type observer with unknown-acceleration
    states (:class:`observer.sampled.KalmanObserver`); needs y1, y2, y3.
    Before it runs, its nominal model's crank inertia is fitted to the
    record and the measured states are corrected for the left-out modes'
    static deflection (``inertia="record"``, the default; ``"file"``: the
    engine file's inertia as it is). The same for ``smo``.
``smo``
    The paper's sliding-mode observer made sample-aware
    (:class:`observer.sampled.SampledSlidingModeObserver`); needs y1, y2, y3.
``smo-continuous``
    The paper's observer as first built (:class:`observer.smo.
    SlidingModeObserver`, measurements interpolated between samples): kept
    as a baseline; it needs about 0.1 deg per sample or finer.
``raw``
    P-omega on the gear-end encoder y1, derivatives by finite differences
    (the T_fc of the paper); needs y1 only.
``modal``
    P-omega on theta_m of x_m = Cbar^-1 y (eq. 15), the same finite
    differences; needs y1, y2, y3.
``lowpass``
    P-omega on the encoder speed low-pass filtered with zero phase in the
    crank-angle domain (the paper's ref. 7; :mod:`observer.baselines`):
    ``cutoff_order`` (crank-angle orders, default 25) or ``cutoff_hz``,
    ``filter_order``, ``encoder`` ("y1", "y2" or "auto": the flywheel
    encoder y2 when recorded); needs y1.
``taraza``
    Taraza's method (the paper's ref. 8; :mod:`observer.baselines`): the
    inertia-weighted mean of the two encoders from a two-inertia lumping of
    the engine file's mass model, fitted at steady state as a trend plus the
    cycle's harmonics up to ``max_order``; needs y1, y2. Assumes a steady
    state (diagnostics ``speed_drift``, ``steady_state``).

An engine description error reaches every method through ``params``: pass
``params.scaled(0.8)`` (with ``nominal_factor=1.0``) and the P-omega step of
every method and the observers' nominal model both use the scaled engine
(:func:`estimate`).

The P-omega step's crank inertia (``p_omega_inertia``, every method): the
engine file's as given ("file", the default), the record's own fit put into
the file ("record"), or the fit only where it differs from the file's by more
than the fit's bias and uncertainty allow ("auto"; :func:`estimate` has the
measurement). A file whose crank inertia is off by 5-20 % gives eps_fe
0.8-3.7 on the file's inertia, 0.12-0.30 on the fit.

Cycles are delimited at theta = k 720 deg of the estimated angle (0 at
gas-exchange TDC, as the record's y1); partial cycles are dropped. Per cycle:
the mean friction torque over crank angle, (1 / 4 pi) integral T_f dtheta,
and FMEP = -4 pi mean(T_f) / V_d (positive while friction takes work).

Units: s, rad, rad/s, rad/s^2, Pa inside; N m for torques; bar for FMEP.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from crank_slider import CrankSlider, EngineParameters, FrictionParameters

from .nominal import NominalModel
from .p_omega import TabulatedPOmega

__all__ = ["estimate", "EstimateResult", "EstimationError", "EstimationWarning", "METHODS",
           "DEFAULT_METHOD", "P_OMEGA_INERTIA", "cycle_table", "finite_difference_derivatives"]

FOUR_PI = 4.0 * math.pi
DEFAULT_METHOD = "kalman"


class EstimationError(RuntimeError):
    """The estimate went physically wrong (divergence): no number is returned."""


class EstimationWarning(UserWarning):
    """The estimate is suspect (see the result's diagnostics)."""


# ------------------------------------------------------------ engine context
@lru_cache(maxsize=8)
def _without_friction(params: EngineParameters) -> EngineParameters:
    """The engine with the default friction constants: what the estimation
    side builds its models from, so that no result can depend on the engine
    file's friction model (friction is the unknown)."""
    return params.replace(friction=FrictionParameters())


@lru_cache(maxsize=8)
def _nominal_cached(params: EngineParameters, factor: float) -> NominalModel:
    return NominalModel(params, factor=factor)


@lru_cache(maxsize=8)
def _nominal_refitted(params: EngineParameters, factor: float,
                      fitted: EngineParameters) -> NominalModel:
    """The nominal model of ``fitted``: ``params`` times ``factor`` with
    another flywheel (the record's crank inertia), the rigid tables reused
    (the flywheel is not in them)."""
    base = _nominal(params, factor)
    return NominalModel(fitted, params=fitted, tables=base.rigid_tables)


def _nominal(params: EngineParameters, factor: float) -> NominalModel:
    return _nominal_cached(_without_friction(params), factor)


@lru_cache(maxsize=8)
def _p_omega_cached(params: EngineParameters) -> TabulatedPOmega:
    return TabulatedPOmega(CrankSlider(params, elastic=False))


def _p_omega(params: EngineParameters) -> TabulatedPOmega:
    return _p_omega_cached(_without_friction(params))


@lru_cache(maxsize=16)
def _p_omega_refitted_cached(params: EngineParameters,
                             fitted: EngineParameters) -> TabulatedPOmega:
    return TabulatedPOmega(CrankSlider(fitted, elastic=False),
                           tables=_p_omega_cached(params).rigid_tables)


def _p_omega_refitted(params: EngineParameters, fitted: EngineParameters) -> TabulatedPOmega:
    """P-omega of ``fitted``: ``params`` with another flywheel (the record's crank
    inertia, :func:`observer.calibrate.with_crankshaft_inertia`), the rigid tables
    of ``params`` reused (the flywheel is not in them; tests/test_p_omega_inertia.py
    checks them against a fresh evaluation)."""
    return _p_omega_refitted_cached(_without_friction(params), _without_friction(fitted))


@dataclass
class _Context:
    """What every method is given: the record's signals in SI units, the engine."""

    t: np.ndarray
    y: dict[str, np.ndarray]  # "y1", and "y2", "y3" where recorded (rad)
    p_gas: np.ndarray  # Pa across the piston (record's absolute pressure - crankcase)
    t_load: np.ndarray  # N m
    params: EngineParameters
    nominal_factor: float
    progress: bool = False
    # set: the nominal model's parameters (params times nominal_factor, the
    # flywheel refitted to the record's crank inertia)
    nominal_params: EngineParameters | None = None

    @property
    def nominal(self) -> NominalModel:
        if self.nominal_params is not None:
            return _nominal_refitted(self.params, self.nominal_factor,
                                     _without_friction(self.nominal_params))
        return _nominal(self.params, self.nominal_factor)

    @property
    def mean_speed(self) -> float:
        y1 = self.y["y1"]
        return float((y1[-1] - y1[0]) / (self.t[-1] - self.t[0]))

    def y_matrix(self) -> np.ndarray:
        return np.column_stack([self.y["y1"], self.y["y2"], self.y["y3"]])

    def initial_state(self, z0: np.ndarray) -> np.ndarray:
        """Positions from the first measured states, theta_dot from the first
        two encoder samples, modal rates zero."""
        n = z0.size
        x0 = np.zeros(2 * n)
        x0[:n] = z0
        t, y1 = self.t, self.y["y1"]
        x0[n] = (y1[1] - y1[0]) / (t[1] - t[0])
        return x0


@dataclass
class _MethodOutput:
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    q: np.ndarray | None
    diagnostics: dict
    settings: dict
    # what _inertia_from_record gave when the method fitted the crank inertia to
    # the record (inertia="record"), for the P-omega step to reuse; None: not tried
    inertia_fit: dict | None = None


# ------------------------------------------------------------ methods
def finite_difference_derivatives(t, x) -> tuple[np.ndarray, np.ndarray]:
    """(x_dot, x_ddot) by three-point differences on a non-uniform grid
    (second order inside; the end rows take their neighbour's stencil)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size < 3:
        raise ValueError("finite differences need at least 3 samples")
    h1 = t[1:-1] - t[:-2]
    h2 = t[2:] - t[1:-1]
    xm, x0, xp = x[:-2], x[1:-1], x[2:]
    d1 = (-h2 / (h1 * (h1 + h2)) * xm + (h2 - h1) / (h1 * h2) * x0
          + h1 / (h2 * (h1 + h2)) * xp)
    d2 = 2.0 * (xm / (h1 * (h1 + h2)) - x0 / (h1 * h2) + xp / (h2 * (h1 + h2)))
    xd = np.empty_like(x)
    xdd = np.empty_like(x)
    xd[1:-1], xdd[1:-1] = d1, d2
    # ends: the neighbouring stencil's polynomial evaluated at the end point
    xd[0] = d1[0] - d2[0] * h1[0]
    xd[-1] = d1[-1] + d2[-1] * h2[-1]
    xdd[0], xdd[-1] = d2[0], d2[-1]
    return xd, xdd


def _method_raw(ctx: _Context) -> _MethodOutput:
    th = ctx.y["y1"]
    thd, thdd = finite_difference_derivatives(ctx.t, th)
    return _MethodOutput(th.copy(), thd, thdd, None, {}, {"derivatives": "3-point"})


def _method_modal(ctx: _Context) -> _MethodOutput:
    nom = ctx.nominal
    z = nom.measured_states(ctx.y_matrix())
    thd, thdd = finite_difference_derivatives(ctx.t, z[:, 0])
    return _MethodOutput(z[:, 0].copy(), thd, thdd, z[:, 1:].copy(), {},
                         {"derivatives": "3-point", "nominal_modes": list(nom.modal.index)})


# the jerk intensity of theta's unknown acceleration at 1432 rpm, rad^2/s^5,
# scaled with the mean speed cubed (the friction and the model's errors
# change over crank angle, so their rate over time grows with speed). Chosen by
# observer.tuning (docs/tuning.md): 3e5 gave held-out eps_fe 0.275 (kalman) and
# 0.272 (smo) on held elastic records at 1432 and 2200 rpm, against 0.349 and
# 0.338 with the former 1e6; the issue-10 bounds of tests/test_estimate.py
# (fast and slow) hold with it
KALMAN_ACCEL_NOISE = 3.0e5
KALMAN_REFERENCE_SPEED = 150.0  # rad/s
KALMAN_MODAL_ACCEL_NOISE = 1.0e12
NOISE_ROWS = 4000  # innovations the measurement-noise estimate uses


def _kalman_accel_noise(ctx: _Context, accel_noise, modal_accel_noise) -> list[float]:
    if accel_noise is None:
        accel_noise = KALMAN_ACCEL_NOISE * (abs(ctx.mean_speed) / KALMAN_REFERENCE_SPEED) ** 3
    n = ctx.nominal.n_modes + 1
    return [float(accel_noise)] + [float(modal_accel_noise)] * (n - 1)


def _estimated_noise(ctx: _Context, grid, x0, accel_noise, max_substep) -> np.ndarray:
    """Measurement noise of z = Cbar^-1 y from a first Kalman pass at the
    floor noise (:func:`observer.sampled.noise_from_innovations`)."""
    from . import sampled as S

    nom = ctx.nominal
    # a few thousand innovations past the start give the variance to ~3 %.
    # The gains must be those of each row's own interval here too: the
    # gains of the median interval alone, applied on a 700 rpm record whose
    # rows on encoder edges vary in interval with the crank speed, made the
    # estimate diverge near firing TDC (tests/test_estimate.py)
    g = S.design_kalman(nom, grid, accel_noise=accel_noise, meas_noise=S.MEAS_NOISE_FLOOR)
    k0 = max(10, ctx.t.size // 20)
    end = min(ctx.t.size, k0 + NOISE_ROWS)
    r = S.KalmanObserver(nom, g, x0, max_substep=max_substep).run(
        ctx.t[:end], ctx.y_matrix()[:end], ctx.p_gas[:end], ctx.t_load[:end])
    return S.noise_from_innovations(nom, g, float(np.median(np.diff(ctx.t))),
                                    r.innovation[k0:])


def _meas_noise(meas_noise, n: int):
    if isinstance(meas_noise, str):
        if meas_noise != "auto":
            raise ValueError(f"meas_noise must be 'auto' or rad (1 or {n} numbers), got "
                             f"{meas_noise!r}")
        return None
    return meas_noise


def _sampled_output(ctx: _Context, est, gains, grid, info: dict) -> _MethodOutput:
    nom = ctx.nominal
    t = ctx.t
    r = est.run(t, ctx.y_matrix(), ctx.p_gas, ctx.t_load)
    n = nom.n_modes + 1
    k0 = max(10, t.size // 20)
    innov = r.innovation[k0:]
    diag = {"innovation_rms": np.sqrt(np.mean(innov**2, axis=0)).tolist(),
            "innovation_max": np.max(np.abs(innov), axis=0).tolist(), **info}
    if est.name == "smo":
        diag["boundary_layer_outside"] = float(np.mean(r.saturated[k0:]))
    settings = {**gains.design, "max_substep": est.max_substep,
                "static_correction": "static_correction_rms" in info,
                "inertia": info.get("inertia_source", "file"),
                "nominal_crankshaft_inertia": nom.params.crankshaft_inertia,
                "gain_table_intervals": grid.size, "nominal_modes": list(nom.modal.index)}
    settings.pop("method", None)
    return _MethodOutput(r.x[:, 0].copy(), r.x[:, n].copy(), r.acceleration[:, 0].copy(),
                         r.x[:, 1:n].copy(), diag, settings)


def _statically_corrected(ctx: _Context, static_correction) -> tuple[_Context, dict]:
    """The context with y1, y2, y3 less the left-out modes' quasi-static
    deflection (:meth:`observer.nominal.NominalModel.quasi_static_deflection`,
    theta and its derivatives from x_m = Cbar^-1 y by finite differences), when
    ``static_correction`` is True.

    On by default together with the crank inertia fitted to the record
    (:func:`_calibrated`; ``inertia="record"``), off with ``inertia="file"``
    unless asked for: it makes the measured modal states the plant's (q2's
    regression slope 1.09 against -0.07, default engine, 1000 rpm), and with
    an exact engine description it cuts eps_fe 2.5-5 times on ideal 1 deg
    rows (0.071 -> 0.019 at 1000 rpm) and 1.5-1.8 times on the realistic
    bench; but with the paper's 20 %-low nominal taken as it is it doubles
    eps_fe (0.10 -> 0.21): the uncorrected, wrong modal states happen to take
    back about a third of the nominal's inertia error in theta_ddot (README,
    "Which method"). With the inertia fitted first, the 20 %-low nominal
    gives 0.028 there.
    """
    if not isinstance(static_correction, bool):
        raise ValueError(f"static_correction must be True or False, got {static_correction!r}")
    if not static_correction:
        return ctx, {}
    nom = ctx.nominal
    y = ctx.y_matrix()
    th = nom.measured_states(y)[:, 0]
    thd, thdd = finite_difference_derivatives(ctx.t, th)
    dy = nom.quasi_static_deflection(th, thd, thdd, ctx.p_gas, ctx.t_load)
    ys = {name: y[:, k] - dy[:, k] for k, name in enumerate(("y1", "y2", "y3"))}
    info = {"static_correction_rms": np.sqrt(np.mean(dy**2, axis=0)).tolist()}
    return replace(ctx, y={**ctx.y, **ys}), info


INERTIA_SOURCES = ("record", "file")


def _inertia_from_record(ctx: _Context) -> tuple[float | None, dict]:
    """The nominal model's crankshaft inertia fitted to the record itself
    (kg m^2), or None with the reason when the record does not allow it.

    The regression of :func:`observer.calibrate.fit_inertia` (the nominal
    model's first row, eq. 13, band-passed over cycle orders 6..30 so that the
    mean friction and its slow change drop out), on the record as it is,
    fired or not, on rows at most 0.5 deg apart (a record finer than 0.25 deg
    thinned to every k-th row, ``inertia_fit_row_step``: :func:`observer.
    calibrate._fit_decimation`): theta and the throw angle from the nominal's measured
    states x_m = Cbar^-1 y, the rod, piston, gas and gravity terms from the
    nominal's own rigid model (its masses, the engine file's geometry), the
    record's pressure and load. Nothing but the record and the engine file is
    read. Measured on the default engine, 1000 rpm, 26 N m, two cycles at
    1 deg (ideal and realistic sensors): 0.2600 kg m^2 against the plant's
    0.25722 (1.1 % high: the friction's ripple in phase with theta_ddot) from
    the 20 %-low file's 0.20577, and the same from the exact file. Any row
    spacing of a bench (0.1-1 deg): at 700 rpm, 22 N m, ideal, 0.26086 /
    0.26074 / 0.26071 / 0.26070 at 1 / 0.5 / 0.2 / 0.1 deg per row (the
    band-pass in second-order sections, :func:`observer.calibrate._band_pass`;
    before, its unstable (b, a) form gave -0.10 at 0.1 deg; these figures from
    before the thinning). With an 80 MHz edge counter at 1432 rpm (the study's
    base point, elastic plant) the 0.1-deg rows were refused before the
    thinning (uncertainty 7.9 %, the counter's quantization in the band);
    thinned, see README "Friction from a test bench".
    """
    from .calibrate import (
        DEFAULT_BAND,
        CalibrationError,
        _band_layout,
        _fit_decimation,
        _inertia_regression,
        _inertia_uncertainty,
    )

    nom = ctx.nominal
    rpc = None
    try:
        lo, hi, rpc, trim = _band_layout(ctx.t, ctx.y["y1"], DEFAULT_BAND)
        z = nom.measured_states(ctx.y_matrix())
        phi = np.asarray(nom.throw_angle(z.T), dtype=float)
        i0 = nom.params.crankshaft_inertia
        fit, se, res, i_lo, i_hi, k_rows = _inertia_regression(
            ctx.t, z[:, 0].copy(), phi, ctx.p_gas, ctx.t_load, _p_omega(nom.params), i0,
            (lo, hi), rpc, trim)
    except CalibrationError as exc:
        out = {"inertia_source": "file", "inertia_not_fitted": str(exc)}
        if rpc is not None:  # the layout was made: the rows the fit would have used
            out["inertia_fit_row_step"] = _fit_decimation(rpc)
        return None, out
    _, stderr = _inertia_uncertainty(se, i_lo, i_hi)
    lo_f, hi_f = INERTIA_FIT_RANGE
    reason = None
    if not (math.isfinite(fit) and lo_f * i0 <= fit <= hi_f * i0):
        reason = (f"the fitted crank inertia {fit:.4g} kg m^2 is outside the plausible "
                  f"{lo_f:g} .. {hi_f:g} times the file's {i0:.4g} kg m^2")
    elif not stderr <= INERTIA_FIT_MAX_REL_STDERR * fit:
        reason = (f"the fitted crank inertia {fit:.4g} kg m^2 is uncertain by {stderr:.2g} "
                  f"(standard error and half-band spread), more than "
                  f"{100 * INERTIA_FIT_MAX_REL_STDERR:g} %")
    if reason is not None:
        return None, {"inertia_source": "file", "inertia_not_fitted": reason,
                      "inertia_rejected_kg_m2": fit, "inertia_stderr_kg_m2": stderr,
                      "inertia_fit_row_step": k_rows}
    return fit, {"inertia_source": "record", "inertia_fitted_kg_m2": fit,
                 "inertia_file_kg_m2": i0, "inertia_stderr_kg_m2": stderr,
                 "inertia_fit_row_step": k_rows}


#: a fitted crank inertia is used only inside these multiples of the engine file's (a file
#: off by more than a factor of two is not "roughly known") ...
INERTIA_FIT_RANGE = (0.5, 2.0)
#: ... and with its standard error and half-band spread at most this fraction of it (the
#: fits on this project's records: 0.8-1.0 %)
INERTIA_FIT_MAX_REL_STDERR = 0.05


def _calibrated(ctx: _Context, inertia: str, static_correction) -> tuple[_Context, bool, dict]:
    """The context whose nominal model carries the record's crank inertia
    (``inertia="record"``, by the flywheel's thickness as
    :func:`observer.calibrate.with_crankshaft_inertia` does), and whether the
    static correction applies (default: when the inertia was fitted)."""
    if inertia not in INERTIA_SOURCES:
        raise ValueError(f"inertia must be one of {INERTIA_SOURCES}, got {inertia!r}")
    if static_correction is not None and not isinstance(static_correction, bool):
        raise ValueError(f"static_correction must be True, False or None (default: on when "
                         f"the inertia is fitted to the record), got {static_correction!r}")
    info: dict = {"inertia_source": "file"}
    if inertia == "record":
        fit, info = _inertia_from_record(ctx)
        if fit is not None:
            from .calibrate import CalibrationError, with_crankshaft_inertia

            try:
                p = with_crankshaft_inertia(ctx.nominal.params, fit)
            except CalibrationError as exc:
                info = {"inertia_source": "file", "inertia_not_fitted": str(exc)}
            else:
                ctx = replace(ctx, nominal_params=p)
    if inertia == "record" and info["inertia_source"] != "record":
        # said, not only recorded: the run is then the file-inertia estimator
        warnings.warn(f"estimate: crank inertia not fitted to the record "
                      f"({info['inertia_not_fitted']}); the engine file's inertia is used"
                      + ("" if static_correction else " and the static correction is off")
                      + " (inertia='file' says so explicitly)", EstimationWarning, stacklevel=4)
    if static_correction is None:
        static_correction = info["inertia_source"] == "record"
    return ctx, static_correction, info


#: where the P-omega step (eq. 30) takes the crank inertia from (``estimate``'s
#: ``p_omega_inertia``): the engine file, the record's fit, or the fit where it differs
#: from the file by more than the threshold below
P_OMEGA_INERTIA = ("file", "record", "auto")
#: "auto" takes the fit when |fit - file| > P_OMEGA_AUTO_REL * file + P_OMEGA_AUTO_K * u,
#: u the fit's standard uncertainty (:func:`observer.calibrate._inertia_uncertainty`,
#: 0.6-1.0 % of it on the paper's cases): the largest bias of the fit measured on an
#: exact file (+0.83 .. +1.35 %: the friction's ripple in phase with theta_ddot; the
#: paper's cases, ideal and realistic 1-deg rows, benchmarks/p_omega_inertia_table.py)
#: rounded up, plus two uncertainties. estimate's docstring has the measurement.
P_OMEGA_AUTO_REL = 0.015
P_OMEGA_AUTO_K = 2.0


def _auto_threshold(i_file: float, stderr: float) -> float:
    """How far (kg m^2) the record's fit must lie from the file's crank inertia
    ``i_file`` for "auto" to take it (and for "file" to warn): P_OMEGA_AUTO_REL of
    the file's plus P_OMEGA_AUTO_K times the fit's standard uncertainty."""
    return P_OMEGA_AUTO_REL * i_file + P_OMEGA_AUTO_K * stderr


def _warn_if_the_fit_disagrees(ctx: _Context, out: _MethodOutput, info: dict) -> None:
    """With ``p_omega_inertia="file"``: where the method fitted its nominal model's
    crank inertia to the record at nominal factor 1 (kalman, smo; no fit is made
    for this alone) and the fit lies further from the file's than "auto"'s
    threshold, say so (an EstimationWarning; ``p_omega_inertia_fitted_kg_m2``,
    ``_threshold_kg_m2``, ``_reason`` in the diagnostics): the file's inertia is
    then likely wrong, and P-omega's friction with it by (I_file - I_fit)
    theta_ddot (eps_fe 0.8-3.7 for files 5-20 % off, README)."""
    cal = out.inertia_fit if ctx.nominal_factor == 1.0 else None
    if not cal or cal.get("inertia_source") != "record":
        return
    i_file = ctx.params.crankshaft_inertia
    fit, u = float(cal["inertia_fitted_kg_m2"]), float(cal["inertia_stderr_kg_m2"])
    thr = _auto_threshold(i_file, u)
    if abs(fit - i_file) <= thr:
        return
    reason = (f"the record's crank-inertia fit {fit:.5g} kg m^2 differs from the engine "
              f"file's {i_file:.5g} by {100 * (fit / i_file - 1):+.1f} %, more than the "
              f"{100 * thr / i_file:.1f} % the fit's bias and uncertainty explain")
    info.update({"p_omega_inertia_fitted_kg_m2": fit, "p_omega_inertia_stderr_kg_m2": u,
                 "p_omega_inertia_threshold_kg_m2": thr, "p_omega_inertia_reason": reason})
    warnings.warn(f"estimate: {reason}; P-omega runs on the file's (p_omega_inertia='file'): "
                  "p_omega_inertia='auto' takes the fit, `crank-slider calibrate` corrects "
                  "the file", EstimationWarning, stacklevel=4)


def _p_omega_engine(ctx: _Context, out: _MethodOutput, choice: str
                    ) -> tuple[EngineParameters, dict]:
    """The engine the P-omega step runs on (``params``, or ``params`` with the
    record's crank inertia) and the diagnostics that say which and why
    (``p_omega_inertia_*``: source, the inertia used, the file's, the fit and its
    standard uncertainty, the "auto" threshold, the reason for the file's), all
    in kg m^2.

    The fit is :func:`_inertia_from_record` on the record and the engine file
    at nominal factor 1 (the file's own rod and piston, those P-omega uses):
    the one the method made when it fitted its nominal model at factor 1
    (kalman, smo with ``inertia="record"``), else made here, once.
    """
    i_file = ctx.params.crankshaft_inertia
    info: dict = {"p_omega_inertia_file_kg_m2": i_file}
    if choice == "file":
        info.update({"p_omega_inertia_source": "file", "p_omega_inertia_kg_m2": i_file})
        _warn_if_the_fit_disagrees(ctx, out, info)
        return ctx.params, info
    from .calibrate import CalibrationError, with_crankshaft_inertia

    cal = out.inertia_fit if ctx.nominal_factor == 1.0 else None
    # a refused fit reused from the method was already reported by it (_calibrated's
    # EstimationWarning): the reason goes to the diagnostics, not into a second warning
    reported = cal is not None
    if cal is None:
        missing = [c for c in ("y1", "y2", "y3") if c not in ctx.y]
        if missing:
            cal = {"inertia_source": "file",
                   "inertia_not_fitted": f"the crank-inertia fit needs y1, y2 and y3; the "
                                         f"record has no {', '.join(missing)}"}
        else:
            try:
                _, cal = _inertia_from_record(replace(ctx, nominal_factor=1.0,
                                                      nominal_params=None))
            except (np.linalg.LinAlgError, ValueError) as exc:  # e.g. NaN rows under "warn"
                cal = {"inertia_source": "file", "inertia_not_fitted": f"the fit failed: {exc}"}
    fit = cal.get("inertia_fitted_kg_m2") if cal["inertia_source"] == "record" else None
    stderr = cal.get("inertia_stderr_kg_m2")
    if stderr is not None:
        info["p_omega_inertia_stderr_kg_m2"] = float(stderr)
    reason, warn = cal.get("inertia_not_fitted"), fit is None and not reported
    if fit is not None:
        info["p_omega_inertia_fitted_kg_m2"] = float(fit)
        if choice == "auto":
            thr = _auto_threshold(i_file, float(stderr))
            info["p_omega_inertia_threshold_kg_m2"] = thr
            if abs(fit - i_file) <= thr:
                reason = (f"the fit {fit:.5g} kg m^2 is within the threshold {thr:.3g} kg m^2 "
                          f"({100 * P_OMEGA_AUTO_REL:g} % of the file's {i_file:.5g} + "
                          f"{P_OMEGA_AUTO_K:g} x its uncertainty {stderr:.2g}) of the file's")
                fit = None
    params = ctx.params
    if fit is not None:
        try:
            params = with_crankshaft_inertia(ctx.params, fit)
        except CalibrationError as exc:
            reason, warn = str(exc), True
    if params is ctx.params:
        info.update({"p_omega_inertia_source": "file", "p_omega_inertia_kg_m2": i_file,
                     "p_omega_inertia_reason": str(reason)})
        if warn:
            warnings.warn(f"estimate: P-omega on the engine file's crank inertia {i_file:.5g} "
                          f"kg m^2 (p_omega_inertia={choice!r}; the record's fit was not "
                          f"usable: {reason})", EstimationWarning, stacklevel=3)
        return params, info
    info.update({"p_omega_inertia_source": "record",
                 "p_omega_inertia_kg_m2": float(params.crankshaft_inertia)})
    if choice == "auto":
        info["p_omega_inertia_reason"] = (
            f"the fit differs from the file's by {abs(fit - i_file):.3g} kg m^2, more than "
            f"the threshold {info['p_omega_inertia_threshold_kg_m2']:.3g}")
    return params, info


def _method_kalman(ctx: _Context, *, accel_noise: float | None = None,
                   modal_accel_noise: float = KALMAN_MODAL_ACCEL_NOISE, meas_noise="auto",
                   max_substep: float | None = None, inertia: str = "record",
                   static_correction: bool | None = None) -> _MethodOutput:
    from . import sampled as S

    ctx, static_correction, cal = _calibrated(ctx, inertia, static_correction)
    ctx, info = _statically_corrected(ctx, static_correction)
    info.update(cal)
    nom = ctx.nominal
    grid = S.interval_grid(np.diff(ctx.t))
    x0 = ctx.initial_state(nom.measured_states(ctx.y_matrix()[0]))
    q = _kalman_accel_noise(ctx, accel_noise, modal_accel_noise)
    sig = _meas_noise(meas_noise, nom.n_modes + 1)
    if sig is None:
        sig = _estimated_noise(ctx, grid, x0, q, max_substep)
        info["meas_noise_estimated"] = sig.tolist()
    g = S.design_kalman(nom, grid, accel_noise=q, meas_noise=sig)
    out = _sampled_output(ctx, S.KalmanObserver(nom, g, x0, max_substep=max_substep), g,
                          grid, info)
    out.inertia_fit = cal if inertia == "record" else None
    return out


def _method_smo(ctx: _Context, *, bandwidth="auto", meas_noise="auto",
                accel_noise: float | None = None,
                modal_accel_noise: float = KALMAN_MODAL_ACCEL_NOISE,
                max_substep: float | None = None, inertia: str = "record",
                static_correction: bool | None = None, **options) -> _MethodOutput:
    from . import sampled as S

    ctx, static_correction, cal = _calibrated(ctx, inertia, static_correction)
    ctx, info = _statically_corrected(ctx, static_correction)
    info.update(cal)
    nom = ctx.nominal
    grid = S.interval_grid(np.diff(ctx.t))
    x0 = ctx.initial_state(nom.measured_states(ctx.y_matrix()[0]))
    if isinstance(bandwidth, str):
        if bandwidth != "auto":
            raise ValueError(f"bandwidth must be 'auto' or rad/s (1 or 3 numbers), got "
                             f"{bandwidth!r}")
        # the bandwidth the Kalman design finds for this record's noise
        q = _kalman_accel_noise(ctx, accel_noise, modal_accel_noise)
        sig = _meas_noise(meas_noise, nom.n_modes + 1)
        if sig is None:
            sig = _estimated_noise(ctx, grid, x0, q, max_substep)
            info["meas_noise_estimated"] = sig.tolist()
        gk = S.design_kalman(nom, grid, accel_noise=q, meas_noise=sig)
        bandwidth = S.equivalent_bandwidth(nom, gk, float(np.median(np.diff(ctx.t))))
        info["bandwidth_from_kalman"] = bandwidth.tolist()
    g = S.design_sampled_smo(nom, grid, bandwidth=bandwidth, **options)
    out = _sampled_output(ctx, S.SampledSlidingModeObserver(nom, g, x0,
                                                            max_substep=max_substep), g, grid,
                          info)
    out.inertia_fit = cal if inertia == "record" else None
    return out


def _method_smo_continuous(ctx: _Context, **gain_options) -> _MethodOutput:
    from .smo import SlidingModeObserver, design_gains

    nom = ctx.nominal
    y = ctx.y_matrix()
    gains = design_gains(nom, **gain_options)
    x0 = ctx.initial_state(nom.measured_states(y[0]))
    obs = SlidingModeObserver(nom, gains, x0, t0=ctx.t[0])
    xe, xed = obs.run(ctx.t, y, ctx.p_gas, ctx.t_load, progress=ctx.progress)
    n = nom.n_modes + 1
    z = nom.measured_states(y)
    k0 = max(10, ctx.t.size // 20)
    innov = (z - xe[:, :n])[k0:]
    diag = {"innovation_rms": np.sqrt(np.mean(innov**2, axis=0)).tolist(),
            "innovation_max": np.max(np.abs(innov), axis=0).tolist()}
    settings = {"poles": gains.poles.tolist(), "placement": gains.placement,
                "linearized_at": gains.linearized_at, "nominal_modes": list(nom.modal.index)}
    return _MethodOutput(xe[:, 0].copy(), xe[:, n].copy(), xed[:, n].copy(),
                         xe[:, 1:n].copy(), diag, settings)


def _method_lowpass(ctx: _Context, *, cutoff_order: float | None = None,
                    cutoff_hz: float | None = None, filter_order: int | None = None,
                    encoder: str = "auto") -> _MethodOutput:
    """P-omega on a zero-phase low-pass-filtered encoder speed (the paper's ref. 7;
    :func:`observer.baselines.lowpass_motion`): crank-angle domain, rows
    resampled to a uniform angle when they are not; ``cutoff_order`` in
    crank-angle orders or ``cutoff_hz`` in Hz; ``encoder`` "y1" (gear end),
    "y2" (flywheel) or "auto" (default: y2 when the record has it, else y1;
    the tuning found the flywheel encoder far better, 0.13 against 6.5)."""
    from . import baselines as B

    if encoder not in ("y1", "y2", "auto"):
        raise ValueError(f"encoder must be 'y1' (gear end), 'y2' (flywheel) or 'auto', got "
                         f"{encoder!r}")
    if encoder == "auto":
        encoder = "y2" if "y2" in ctx.y else "y1"
    if encoder not in ctx.y:
        raise ValueError(f"lowpass with encoder={encoder!r} needs a {encoder} column; the "
                         f"record has {', '.join(sorted(ctx.y))}")
    th, thd, thdd, settings = B.lowpass_motion(
        ctx.t, ctx.y[encoder], cutoff_order=cutoff_order, cutoff_hz=cutoff_hz,
        filter_order=B.LOWPASS_FILTER_ORDER if filter_order is None else filter_order)
    settings["encoder"] = encoder
    return _MethodOutput(th, thd, thdd, None, {}, settings)


def _method_taraza(ctx: _Context, *, max_order: float | None = None,
                   trend_cycles: float | None = None) -> _MethodOutput:
    """Taraza's two-encoder lumped-mass method at steady state (the paper's ref. 8;
    :func:`observer.baselines.taraza_motion`): theta_r, the inertia-weighted
    mean of y1 and y2 from the engine file's two-inertia lumping, fitted as a
    trend plus the cycle's harmonics up to ``max_order`` crank-angle orders."""
    from . import baselines as B

    w = B.lumped_weights(_without_friction(ctx.params))
    th, thd, thdd, settings, diag = B.taraza_motion(
        ctx.t, ctx.y["y1"], ctx.y["y2"], w,
        max_order=B.TARAZA_MAX_ORDER if max_order is None else max_order,
        trend_cycles=B.TARAZA_TREND_CYCLES if trend_cycles is None else trend_cycles)
    return _MethodOutput(th, thd, thdd, None, diag, settings)


@dataclass(frozen=True)
class _Method:
    function: Any
    needs: tuple[str, ...]
    summary: str


METHODS: dict[str, _Method] = {
    "kalman": _Method(_method_kalman, ("y1", "y2", "y3"),
                      "continuous-discrete Kalman observer with unknown accelerations"),
    "smo": _Method(_method_smo, ("y1", "y2", "y3"),
                   "the paper's sliding-mode observer, sample-aware"),
    "smo-continuous": _Method(_method_smo_continuous, ("y1", "y2", "y3"),
                              "the paper's observer, measurements interpolated (baseline)"),
    "raw": _Method(_method_raw, ("y1",), "P-omega on y1, finite differences (T_fc)"),
    "modal": _Method(_method_modal, ("y1", "y2", "y3"),
                     "P-omega on Cbar^-1 y, finite differences"),
    "lowpass": _Method(_method_lowpass, ("y1",),
                       "P-omega on a zero-phase low-pass-filtered encoder speed (ref. 7)"),
    "taraza": _Method(_method_taraza, ("y1", "y2"),
                      "two encoders, two-inertia model, steady-state harmonics (ref. 8)"),
}


# ------------------------------------------------------------ cycles
def cycle_table(theta, t, torque, displacement: float) -> dict[str, np.ndarray]:
    """Complete engine cycles of a run: theta in [4 pi k, 4 pi (k + 1)].

    Returns arrays ``cycle`` (k), ``t_start``, ``t_end`` (s), ``T_f_mean``
    (N m, the mean over crank angle) and ``fmep`` (bar, -4 pi mean / V_d).
    theta must increase (the engine turning forward).
    """
    theta = np.asarray(theta, dtype=float)
    t = np.asarray(t, dtype=float)
    torque = np.asarray(torque, dtype=float)
    out = {k: [] for k in ("cycle", "t_start", "t_end", "T_f_mean", "fmep")}
    if theta.size >= 2 and np.all(np.diff(theta) > 0):
        # a boundary within half a row of the first or last row counts as
        # reached (a record starting at y1 = 0 has an estimated theta of a
        # few 1e-5 rad there); the torque there is the end row's
        tol = 0.5 * float(np.median(np.diff(theta))) / FOUR_PI
        k_first = math.ceil(theta[0] / FOUR_PI - tol)
        k_last = math.floor(theta[-1] / FOUR_PI + tol) - 1
        for k in range(k_first, k_last + 1):
            a, b = FOUR_PI * k, FOUR_PI * (k + 1)
            inside = (theta > a) & (theta < b)
            th = np.concatenate([[a], theta[inside], [b]])
            tq = np.concatenate([[np.interp(a, theta, torque)], torque[inside],
                                 [np.interp(b, theta, torque)]])
            mean = float(np.trapezoid(tq, th) / FOUR_PI)
            out["cycle"].append(k)
            out["t_start"].append(float(np.interp(a, theta, t)))
            out["t_end"].append(float(np.interp(b, theta, t)))
            out["T_f_mean"].append(mean)
            out["fmep"].append(-FOUR_PI * mean / displacement / 1e5)
    return {k: np.asarray(v, dtype=int if k == "cycle" else float) for k, v in out.items()}


# ------------------------------------------------------------ result
@dataclass
class EstimateResult:
    """Friction estimated from a bench record (rows = the record's rows).

    Attributes
    ----------
    t : (N,) s.
    theta, theta_dot, theta_ddot : (N,) rad, rad/s, rad/s^2: the rigid
        motion the method estimated.
    T_fe : (N,) N m, the P-omega friction torque (negative while friction
        resists forward rotation).
    q : (N, m) or None, rad: modal estimates where the method has them.
    cycles : dict of arrays, :func:`cycle_table` of T_fe.
    fmep_mean, fmep_stderr : bar, over the complete cycles (stderr NaN
        with fewer than two).
    T_f_mean, T_f_mean_stderr : N m, likewise.
    diagnostics : innovation RMS and maximum per channel (rad), estimated
        measurement noise, time outside the boundary layer (smo), speed
        mismatch, ``diverged`` and ``warnings``.
    settings : every setting that made the result (method, its options,
        nominal factor, engine parameters, record source).
    """

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    T_fe: np.ndarray
    q: np.ndarray | None
    cycles: dict
    diagnostics: dict
    settings: dict
    method: str = DEFAULT_METHOD
    wall_time: float = 0.0
    fmep_mean: float = field(init=False)
    fmep_stderr: float = field(init=False)
    T_f_mean: float = field(init=False)
    T_f_mean_stderr: float = field(init=False)

    def __post_init__(self) -> None:
        self.fmep_mean, self.fmep_stderr = _mean_stderr(self.cycles["fmep"])
        self.T_f_mean, self.T_f_mean_stderr = _mean_stderr(self.cycles["T_f_mean"])

    def __len__(self) -> int:
        return self.t.size

    def last_cycle(self) -> np.ndarray:
        """Boolean mask of the rows of the last complete cycle (empty if none)."""
        if self.cycles["cycle"].size == 0:
            return np.zeros(self.t.size, dtype=bool)
        k = int(self.cycles["cycle"][-1])
        return (self.theta >= FOUR_PI * k) & (self.theta <= FOUR_PI * (k + 1))

    def to_pandas(self):
        """Rows as a DataFrame (plain names, SI units, t as the index)."""
        import pandas as pd

        cols = {"theta": self.theta, "theta_dot": self.theta_dot,
                "theta_ddot": self.theta_ddot, "T_fe": self.T_fe}
        if self.q is not None:
            for j in range(self.q.shape[1]):
                cols[f"q{j + 1}"] = self.q[:, j]
        return pd.DataFrame(cols, index=pd.Index(self.t, name="t"))

    def cycles_to_pandas(self):
        import pandas as pd

        return pd.DataFrame(self.cycles)


def _mean_stderr(v) -> tuple[float, float]:
    v = np.asarray(v, dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    se = float(np.std(v, ddof=1) / math.sqrt(v.size)) if v.size > 1 else float("nan")
    return float(np.mean(v)), se


# ------------------------------------------------------------ estimate
def _record_arrays(record, load, method: str):
    t = np.asarray(record.t, dtype=float)
    y = {"y1": np.asarray(record.y1, dtype=float)}
    for name in ("y2", "y3"):
        v = getattr(record, name, None)
        if v is not None:
            y[name] = np.asarray(v, dtype=float)
    needs = METHODS[method].needs
    missing = [c for c in needs if c not in y]
    if missing:
        have = ", ".join(sorted(y))
        raise ValueError(f"method {method!r} needs {', '.join(needs)}; the record has "
                         f"{have} (missing {', '.join(missing)}); method 'raw' needs y1 only")
    t_load = getattr(record, "t_load", None)
    if t_load is None:
        if load is None:
            raise ValueError("the record has no T_load column: give a constant load in N m, "
                             "positive resisting rotation (load= in Python, --load on the "
                             "command line)")
        if not (isinstance(load, (int, float)) and math.isfinite(load)):
            raise ValueError(f"load must be a finite number of N m, got {load!r}")
        t_load = np.full(t.size, float(load))
    else:
        t_load = np.asarray(t_load, dtype=float)
        if load is not None:
            raise ValueError("the record has a T_load column: leave load= unset")
    return t, y, np.asarray(record.p_cyl, dtype=float), t_load


def _check_health(res_theta, res_theta_dot, ctx: _Context, diag: dict) -> list[str]:
    """Divergence checks against the record itself (never the truth)."""
    problems = []
    finite = bool(np.all(np.isfinite(res_theta)) and np.all(np.isfinite(res_theta_dot)))
    if not finite:
        problems.append("the estimate is not finite")
        return problems
    # the estimated angle must follow the encoder: its mean speed over each
    # tenth of the record within 2 % of the encoder's own
    t, y1 = ctx.t, ctx.y["y1"]
    edges = np.linspace(0, t.size - 1, 11).astype(int)
    worst = 0.0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a < 2:
            continue
        w_enc = (y1[b] - y1[a]) / (t[b] - t[a])
        w_est = (res_theta[b] - res_theta[a]) / (t[b] - t[a])
        worst = max(worst, abs(w_est - w_enc) / max(abs(w_enc), 1e-9))
    diag["speed_mismatch"] = worst
    if worst > 0.02:
        problems.append(f"the estimated crank angle departs from the encoder's "
                        f"(speed mismatch {100 * worst:.1f} % over a tenth of the record)")
    if np.any(res_theta_dot <= 0):
        k = int(np.argmax(res_theta_dot <= 0))
        problems.append(f"the estimated crank speed reaches {res_theta_dot[k]:.3g} rad/s at "
                        f"t = {t[k]:.6g} s (row {k + 2} of the file)")
    return problems


def estimate(record, params: EngineParameters, *, method: str = DEFAULT_METHOD,
             nominal_factor: float = 1.0, load: float | None = None,
             on_divergence: str = "raise", progress: bool = False,
             p_omega_inertia: str = "file", **options) -> EstimateResult:
    """Instantaneous friction torque from a bench record, without the truth.

    Parameters
    ----------
    record : crank_slider.records.BenchRecord
        Measured signals (t in s, y1..y3 in rad, p_cyl absolute in Pa,
        t_load in N m); only the channels the method needs are read.
    params : EngineParameters
        The engine's geometry, masses, inertias, stiffnesses (its friction
        model is not used).
    method : str
        One of :data:`METHODS` (default ``"kalman"``).
    nominal_factor : float
        Scales the nominal model's masses, inertias, stiffnesses and damping
        (0.8: the paper's 20 %-low nominal; 1.0: the engine file as is).
        Between 0.5 and 1.5. P-omega uses ``params`` as given (its crank
        inertia aside, see ``p_omega_inertia``): to give every method (the
        P-omega baselines too) a wrong engine description, pass a scaled
        engine (``params.scaled(0.8)``) with ``nominal_factor=1.0``; the
        observers' nominal model is then the scaled engine as well.
    load : float, optional
        Constant load torque in N m when the record has no T_load column.
    on_divergence : {"raise", "warn"}
        A diverged estimate raises :class:`EstimationError` (default) or
        warns (:class:`EstimationWarning`) and is flagged in diagnostics.
    p_omega_inertia : {"file", "record", "auto"}
        The crankshaft inertia (kg m^2) of the P-omega step (eq. 30), for
        every method. ``"file"`` (default): ``params`` as given, the
        estimate as it was before this option; where kalman or smo fitted
        their nominal model to the record (``inertia="record"``, nominal
        factor 1) and that fit lies beyond "auto"'s threshold from the
        file's, an :class:`EstimationWarning` says so (the file's inertia is
        then likely wrong; diagnostics ``p_omega_inertia_fitted_kg_m2``,
        ``_threshold_kg_m2``, ``_reason``). ``"record"``: ``params`` with
        its crankshaft inertia replaced by the record's own fit
        (:func:`_inertia_from_record` on the record and ``params`` at nominal
        factor 1, the file's own rod and piston; put in by the flywheel's
        thickness, :func:`observer.calibrate.with_crankshaft_inertia`). The fit
        is made once: kalman and smo reuse the one their nominal model got
        (``inertia="record"``, nominal factor 1), other methods make it here.
        It needs y1, y2, y3 and 1.7 cycles; without a usable fit the file's
        inertia is used, with the reason in the diagnostics and an
        :class:`EstimationWarning`. ``"auto"``: the fit only where |fit -
        file| > P_OMEGA_AUTO_REL (1.5 %) of the file's + P_OMEGA_AUTO_K (2)
        times the fit's standard uncertainty u
        (:func:`observer.calibrate._inertia_uncertainty`), else the file's.
        Why: on the paper's cases (ideal and realistic 1-deg rows, kalman
        and lowpass, benchmarks/p_omega_inertia_table.py) the fit is +0.83 ..
        +1.35 % off the plant's with u 0.57-1.05 %, so the threshold is
        2.7-4.2 % of the file's; an exact file then stays (its |fit - file| at
        most 0.38 of the threshold) and keeps eps_fe 0.016-0.158, where
        "record" gives 0.136-0.242; files 3-20 % low, 10 % high or all 20 %
        low (``scaled(0.8)``) go to the fit (eps_fe 0.12-0.30, against
        0.48-3.67 on the file's); files 2 % low or 2-3 % high stay (0.32-0.54,
        the fit would give 0.13-0.24; 2 % low sits at 0.95 of it): the
        fit's bias cannot be told from such an error. A threshold of 2 u
        alone gave a lower mean over those rows (0.230 against 0.263) but
        the fit's bias reaches +2.4 % on realistic 0.1-deg rows (README), which
        would move an exact file onto the fit. Diagnostics
        ``p_omega_inertia_source`` ("file" / "record"),
        ``p_omega_inertia_kg_m2`` (the inertia used), ``_file_kg_m2``,
        ``_fitted_kg_m2``, ``_stderr_kg_m2``, ``_threshold_kg_m2`` (auto),
        ``_reason`` (why the file's); settings ``p_omega_inertia`` and
        ``p_omega_crankshaft_inertia``.
    **options
        The method's own settings (e.g. ``accel_noise``, ``meas_noise`` for
        kalman; ``bandwidth``, ``boundary_layer`` for smo). For both:
        ``inertia`` ("record", default: the nominal model's crank inertia
        fitted to the record itself, :func:`_inertia_from_record`, falling
        back to the file's, with the reason in the diagnostics, on a record
        shorter than 1.7 cycles; "file": the engine file's times
        ``nominal_factor``, the estimator before issue 12) and
        ``static_correction`` (None, default: on when the inertia was fitted;
        True / False: the left-out modes' quasi-static deflection removed
        from y before x_m = Cbar^-1 y or not, see ``_statically_corrected``).
        These change the nominal model only; P-omega's inertia is
        ``p_omega_inertia``'s.

    Returns
    -------
    EstimateResult
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    if not isinstance(params, EngineParameters):
        raise TypeError(f"params must be EngineParameters, got {type(params).__name__}")
    if isinstance(nominal_factor, bool) or not isinstance(nominal_factor, (int, float)) or not (
            math.isfinite(nominal_factor) and 0.5 <= nominal_factor <= 1.5):
        raise ValueError(f"nominal_factor must be between 0.5 and 1.5, got {nominal_factor!r}")
    if on_divergence not in ("raise", "warn"):
        raise ValueError(f"on_divergence must be 'raise' or 'warn', got {on_divergence!r}")
    if not isinstance(p_omega_inertia, str) or p_omega_inertia not in P_OMEGA_INERTIA:
        raise ValueError(f"p_omega_inertia must be one of {', '.join(map(repr, P_OMEGA_INERTIA))}"
                         f" (the crank inertia P-omega uses), got {p_omega_inertia!r}")
    spec = METHODS[method]
    t, y, p_cyl, t_load = _record_arrays(record, load, method)
    if t.size < 3:
        raise ValueError("the record needs at least 3 rows")
    # data faults first (observer.health): a frozen, reversed or jumping
    # encoder or a NaN is found where it begins, before any estimation
    from .health import check_channels

    enc = [c for c in ("y1", "y2") if c in y]
    data_findings = check_channels(t, np.column_stack([y[c] for c in enc]), names=enc)
    data_errors = [f for f in data_findings if f.severity == "error"]
    if data_errors:
        msg = (f"estimate ({method}): the record's data fail the health check: "
               f"{data_errors[0]}" + (f" (and {len(data_errors) - 1} more)"
                                      if len(data_errors) > 1 else ""))
        if on_divergence == "raise":
            raise EstimationError(msg)
        warnings.warn(msg, EstimationWarning, stacklevel=2)
    wall = time.perf_counter()
    ctx = _Context(t, y, p_cyl - params.crankcase_pressure, t_load, params,
                   float(nominal_factor), progress)
    # one BLAS thread: the gain designs solve hundreds of 3 x 3 Riccati
    # equations, each 20-50 times slower with OpenBLAS threads spinning on a
    # busy 2-core machine (measured: 23 ms a triangular solve)
    with threadpool_limits(limits=1, user_api="blas"):
        out = spec.function(ctx, **options)
        # the P-omega step's fit (and its factor-1 nominal model) too: the same BLAS
        # thread as the method's own fit, so a reused and a fresh fit agree to the bit
        po_params, po_info = _p_omega_engine(ctx, out, p_omega_inertia)
    tab = _p_omega(params) if po_params is params else _p_omega_refitted(params, po_params)
    tfe = np.asarray(tab(out.theta, out.theta_dot, out.theta_ddot, ctx.p_gas, ctx.t_load))
    diag = dict(out.diagnostics)
    diag.update(po_info)
    problems = [str(f) for f in data_errors] + _check_health(out.theta, out.theta_dot, ctx,
                                                             diag)
    diag["data_findings"] = [str(f) for f in data_findings]
    diverged = bool(problems)
    diag["diverged"] = diverged
    diag["warnings"] = problems
    cycles = cycle_table(out.theta, t, tfe, params.displacement) if not diverged else \
        cycle_table(np.zeros(0), np.zeros(0), np.zeros(0), params.displacement)
    settings = {"method": method, "nominal_factor": float(nominal_factor),
                "p_omega_inertia": p_omega_inertia,
                "p_omega_crankshaft_inertia": po_info["p_omega_inertia_kg_m2"],
                "options": {k: _plain(v) for k, v in options.items()},
                "method_settings": {k: _plain(v) for k, v in out.settings.items()},
                "record": {"source": str(getattr(record, "source", "")), "rows": int(t.size),
                           "channels": sorted(y), "load_column": getattr(record, "t_load",
                                                                         None) is not None},
                "engine": params.to_dict()}
    if load is not None:
        settings["load"] = float(load)
    res = EstimateResult(t, out.theta, out.theta_dot, out.theta_ddot, tfe, out.q, cycles,
                         diag, settings, method, time.perf_counter() - wall)
    if diverged:
        msg = f"estimate ({method}) diverged: " + "; ".join(problems)
        if on_divergence == "raise":
            raise EstimationError(msg)
        warnings.warn(msg, EstimationWarning, stacklevel=2)
    return res


def _plain(v):
    """A settings value as TOML-able plain data."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    return v
