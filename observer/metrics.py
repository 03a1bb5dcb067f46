"""Comparison with the truth, after the estimate: T_fa and the friction errors.

The estimation side never reads the truth (:func:`observer.pipeline.estimate`
takes a bench record only); this module is where the two meet. T_fa is the
P-omega method on the plant's exact rigid motion with the *true* pressure and
load (the engine's own parameters), the reference every estimate is scored
against: eps_X = RMS(T_X - T_fa) / RMS(T_fa) over the last complete engine
cycle of the estimate (theta in [4 pi k, 4 pi (k + 1)]).
"""

from __future__ import annotations

import math

import numpy as np

from crank_slider import EngineParameters

__all__ = ["add_t_fa", "compare", "eps"]


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def eps(estimate, reference) -> float:
    """RMS(estimate - reference) / RMS(reference)."""
    estimate, reference = np.asarray(estimate, dtype=float), np.asarray(reference, dtype=float)
    return _rms(estimate - reference) / _rms(reference)


def add_t_fa(truth, params: EngineParameters) -> np.ndarray:
    """T_fa (N m) on the truth's rows: P-omega on its theta, theta_dot,
    theta_ddot with its true absolute pressure and load; stored in
    ``truth.extra["T_fa"]`` when the truth has an ``extra`` dict."""
    from .pipeline import _p_omega

    tab = _p_omega(params)
    t_fa = np.asarray(tab(np.asarray(truth.theta, float), np.asarray(truth.theta_dot, float),
                          np.asarray(truth.theta_ddot, float),
                          np.asarray(truth.p_cyl, float) - params.crankcase_pressure,
                          np.asarray(truth.t_load, float)))
    extra = getattr(truth, "extra", None)
    if isinstance(extra, dict):
        extra["T_fa"] = t_fa
    return t_fa


def compare(result, truth, params: EngineParameters) -> dict:
    """Errors of an :class:`~observer.pipeline.EstimateResult` against the truth.

    The truth must be on the result's rows (the same times, to 1e-9 s).
    Returns ``eps_fe`` over the last complete cycle (vs T_fa), ``eps_fe_T_f``
    (vs the plant's own T_f), ``eps_fe_cycles`` (per complete cycle), the
    FMEP of the estimate and of T_fa over the same cycles (bar) and the RMS
    errors of theta (rad) and theta_dot (rad/s).
    """
    from .pipeline import cycle_table

    t = np.asarray(truth.t, dtype=float)
    if t.shape != result.t.shape or np.max(np.abs(t - result.t)) > 1e-9:
        raise ValueError("the truth is not on the estimate's rows (times differ)")
    t_fa = add_t_fa(truth, params)
    tf = np.asarray(truth.T_f, dtype=float)
    out = {"method": result.method}
    mask = result.last_cycle()
    if not mask.any():
        raise ValueError("the estimate has no complete engine cycle to compare over")
    out["eps_fe"] = eps(result.T_fe[mask], t_fa[mask])
    out["eps_fe_T_f"] = eps(result.T_fe[mask], tf[mask])
    out["eps_fa_T_f"] = eps(t_fa[mask], tf[mask])
    per = []
    for k in result.cycles["cycle"]:
        m = (result.theta >= 4 * math.pi * k) & (result.theta <= 4 * math.pi * (k + 1))
        per.append(eps(result.T_fe[m], t_fa[m]))
    out["eps_fe_cycles"] = per
    ref = cycle_table(np.asarray(truth.theta, float), t, t_fa, params.displacement)
    out["fmep_T_fa"] = ref["fmep"].tolist()
    out["fmep_T_fe"] = result.cycles["fmep"].tolist()
    out["rms_theta_error"] = _rms(result.theta[mask] - np.asarray(truth.theta)[mask])
    out["rms_theta_dot_error"] = _rms(result.theta_dot[mask]
                                      - np.asarray(truth.theta_dot)[mask])
    return out
