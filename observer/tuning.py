"""One tuning procedure for every method's knobs: chosen on some records, scored on others.

A method's knobs (``lowpass``: cutoff and encoder; ``taraza``: highest order
and trend knots; ``kalman`` and ``smo``: the intensity of the unknown
acceleration, as a factor on the speed-scaled default) are chosen by the
same procedure for every method, so that no method is a straw man:

1. :func:`tune` runs :func:`observer.pipeline.estimate` with every
   combination of the method's grid (:data:`GRIDS`, or the caller's) on the
   *training* cases and keeps the combination with the lowest mean eps_fe
   (observer.metrics: RMS(T_fe - T_fa) / RMS(T_fa) over the last complete
   cycle) over them. This is the only place the truth is used to choose.
   An estimate that fails or diverges scores +inf for that case.
2. :func:`score` then runs the chosen settings, and the method's defaults,
   on *held-out* cases (other speeds, loads, seeds): the truth only scores
   them; nothing is chosen there.
3. :func:`tuning_table` lays the results out, one row per method: the
   chosen settings, the training eps, the held-out eps with the chosen
   settings and with the defaults.

Knob values that depend on the record are derived from the record alone
(never the truth): the Kalman/smo factor multiplies
``KALMAN_ACCEL_NOISE (omega_mean / 150 rad/s)^3``, omega_mean from y1.

Units: eps_fe dimensionless; cutoffs in crank-angle orders; accel_noise
in rad^2/s^5.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Knob", "TuningCase", "TuningResult", "GRIDS", "tune", "score", "tuning_table",
           "format_table"]


@dataclass(frozen=True)
class Knob:
    """One tunable setting: a name, the values tried, and how a value becomes
    ``estimate`` options for a record (default: ``{name: value}``)."""

    name: str
    values: tuple
    to_options: Callable[[Any, Any], dict] | None = None

    def options(self, value, record) -> dict:
        if self.to_options is None:
            return {self.name: value}
        return self.to_options(value, record)


def _accel_noise(factor, record) -> dict:
    """accel_noise = factor x the default's speed-cubed scaling (from y1 only)."""
    from .pipeline import KALMAN_ACCEL_NOISE, KALMAN_REFERENCE_SPEED

    y1, t = np.asarray(record.y1, float), np.asarray(record.t, float)
    w = abs((y1[-1] - y1[0]) / (t[-1] - t[0]))
    return {"accel_noise": float(factor) * KALMAN_ACCEL_NOISE
            * (w / KALMAN_REFERENCE_SPEED) ** 3}


#: The grids tried for each method (methods without knobs: raw, modal).
GRIDS: dict[str, tuple[Knob, ...]] = {
    "lowpass": (Knob("cutoff_order", (5.0, 8.0, 12.0, 16.0, 20.0, 25.0, 30.0, 40.0)),
                Knob("encoder", ("y1", "y2"))),
    "taraza": (Knob("max_order", (8.0, 12.0, 16.0, 20.0, 25.0, 30.0)),
               Knob("trend_cycles", (0.5, 1.0, 2.0))),
    "kalman": (Knob("accel_noise_factor", (0.1, 0.3, 1.0, 3.0, 10.0), _accel_noise),),
    "smo": (Knob("accel_noise_factor", (0.1, 0.3, 1.0, 3.0, 10.0), _accel_noise),),
}


@dataclass
class TuningCase:
    """A record and its truth, with a label (speed, load, seed, condition)."""

    record: Any
    truth: Any
    label: str = ""


@dataclass
class TuningResult:
    """What :func:`tune` chose for one method.

    Attributes
    ----------
    method : str
    settings : dict
        The chosen value of each knob (empty for a method without knobs).
    train_eps : float
        Mean eps_fe over the training cases with those settings.
    trials : list of dict
        Every combination tried: its settings, per-case eps and the mean.
    knobs : tuple of Knob
    """

    method: str
    settings: dict
    train_eps: float
    trials: list = field(default_factory=list)
    knobs: tuple = ()

    def options(self, record) -> dict:
        """``estimate`` options of the chosen settings for ``record``."""
        return _options(self.knobs, self.settings, record)


def _options(knobs, settings: dict, record) -> dict:
    out: dict = {}
    for k in knobs:
        if k.name in settings:
            out.update(k.options(settings[k.name], record))
    return out


def _eps(method: str, case: TuningCase, params, nominal_factor: float, options: dict) -> float:
    from .metrics import compare
    from .pipeline import EstimationError, estimate

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = estimate(case.record, params, method=method, nominal_factor=nominal_factor,
                           on_divergence="warn", **options)
        if res.diagnostics.get("diverged"):
            return math.inf
        e = float(compare(res, case.truth, params)["eps_fe"])
    except (EstimationError, ValueError, np.linalg.LinAlgError):
        return math.inf
    return e if math.isfinite(e) else math.inf


def tune(method: str, train: Sequence[TuningCase], params, *, nominal_factor: float = 1.0,
         grid: Sequence[Knob] | None = None) -> TuningResult:
    """Choose ``method``'s knobs on the training cases (lowest mean eps_fe).

    Parameters
    ----------
    method : str
        One of :data:`observer.pipeline.METHODS`.
    train : sequence of TuningCase
        Records with their truth; the truth scores each trial here.
    params : EngineParameters
        The engine description every method is given (a scaled one for a
        description-error study).
    nominal_factor : float
        As for :func:`~observer.pipeline.estimate`.
    grid : sequence of Knob, optional
        Default :data:`GRIDS` [method] (no knobs: the defaults are scored).
    """
    from .pipeline import METHODS

    if method not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    if not train:
        raise ValueError("tune needs at least one training case")
    knobs = tuple(GRIDS.get(method, ()) if grid is None else grid)
    trials = []
    for combo in itertools.product(*(k.values for k in knobs)):
        settings = {k.name: v for k, v in zip(knobs, combo, strict=True)}
        per = [_eps(method, c, params, nominal_factor, _options(knobs, settings, c.record))
               for c in train]
        trials.append({"settings": settings, "eps": per, "mean": float(np.mean(per))})
    best = min(trials, key=lambda tr: tr["mean"])
    return TuningResult(method, dict(best["settings"]), best["mean"], trials, knobs)


def score(method: str, cases: Sequence[TuningCase], params, *, nominal_factor: float = 1.0,
          tuned: TuningResult | None = None) -> list[float]:
    """eps_fe on each case with the tuned settings (or the method's defaults)."""
    return [_eps(method, c, params, nominal_factor,
                 tuned.options(c.record) if tuned is not None else {}) for c in cases]


def tuning_table(methods: Sequence[str], train: Sequence[TuningCase],
                 held_out: Sequence[TuningCase], params, *, nominal_factor: float = 1.0
                 ) -> list[dict]:
    """The whole procedure for several methods: one row each.

    Row keys: ``method``, ``settings`` (chosen), ``train_eps`` (mean),
    ``held_out_eps`` and ``held_out_eps_default`` (means over the held-out
    cases), ``held_out`` and ``held_out_default`` (per case),
    ``beats_default`` (the tuned settings are better on the held-out cases).
    """
    rows = []
    for m in methods:
        tr = tune(m, train, params, nominal_factor=nominal_factor)
        e_t = score(m, held_out, params, nominal_factor=nominal_factor, tuned=tr)
        e_d = score(m, held_out, params, nominal_factor=nominal_factor)
        rows.append({"method": m, "settings": tr.settings, "train_eps": tr.train_eps,
                     "held_out_eps": float(np.mean(e_t)),
                     "held_out_eps_default": float(np.mean(e_d)),
                     "held_out": e_t, "held_out_default": e_d,
                     "beats_default": bool(np.mean(e_t) < np.mean(e_d))})
    return rows


def format_table(rows: Sequence[dict]) -> str:
    """A markdown table of :func:`tuning_table`'s rows."""
    lines = ["| method | chosen settings | train eps_fe | held-out eps_fe (tuned) | "
             "held-out eps_fe (defaults) |", "|---|---|---|---|---|"]
    for r in rows:
        s = ", ".join(f"{k} = {v}" for k, v in r["settings"].items()) or "(no knobs)"
        lines.append(f"| {r['method']} | {s} | {r['train_eps']:.3f} | {r['held_out_eps']:.3f} "
                     f"| {r['held_out_eps_default']:.3f} |")
    return "\n".join(lines)
