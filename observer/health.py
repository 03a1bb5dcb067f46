"""Health checks of measured channels and of an observer's innovations.

An observer fed a frozen encoder, a reversed one or a jump in the data does
not complain: it returns a friction torque, and a wrong one (-1.7e5 N m,
7.2e7 N m were seen). These checks look at the data and at the observer's
innovations and return :class:`Finding` objects that say what is wrong,
where it began (sample index and time) and how bad it is.

Checks and thresholds (each finding is a ``"warning"`` at the warning level
and an ``"error"`` at the refusal level; ``observe`` prints warnings and
refuses, exit status 3, on errors):

============  ==========================================  ==============  ==============
check         what                                        warning         refusal
============  ==========================================  ==============  ==============
nan           a sample that is NaN or infinite            -               any
frozen        an encoder angle that does not change       0.5 deg         2 deg
              (exactly) over a stretch of samples         of rotation     of rotation
reversed      an encoder that turns against the engine    -               1 deg of
              (consecutive backward steps), or a whole                    rotation
              channel whose direction is opposite
jump          the crank speed changing between two        5 %             8 %
              5-deg windows (a step in speed or angle).   x (600 rpm /    x (600 rpm /
              Healthy: 2.9 % at 700 rpm, 0.6 % at 1432    speed)^2        speed)^2
              rpm (the paper's cases, firing, elastic)    below 600 rpm   below 600 rpm
divergence    |theta_m - theta_e| after the start-up       0.01 rad        0.05 rad
              (the first 0.1 revolution), or a non-
              finite estimate
============  ==========================================  ==============  ==============

The measured rotation is counted from the channel's own median speed. A
firing engine's own speed change over a fixed crank angle grows as
1/speed^2 (torque / inertia x angle / speed^2), hence the scaling of the
jump levels below 600 rpm: there a 10 % jump is flagged only if it exceeds
the scaled levels. The start-up of a healthy run (the paper's cases: the observer starts 27 and
25 rad/s off and converges within 0.01 revolution) trips none of them;
``tests/test_health.py`` checks that, and that the faults are flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = ["Finding", "HealthReport", "HealthError", "check_channels", "check_innovations",
           "THRESHOLDS"]

#: Warning and refusal levels of each check (see the module docstring).
THRESHOLDS = {
    "frozen_deg": (0.5, 2.0),
    "reversed_deg": (None, 1.0),
    "jump_fraction": (0.05, 0.08),
    "jump_window_deg": 5.0,
    "jump_reference_rpm": 600.0,
    "divergence_rad": (0.01, 0.05),
    "startup_rev": 0.1,
}

Severity = Literal["warning", "error"]


@dataclass(frozen=True)
class Finding:
    """One problem found: which check, on which channel, from which sample, how bad."""

    check: str
    channel: str
    index: int
    time: float
    severity: Severity
    detail: str

    def __str__(self) -> str:
        return (f"{self.severity}: {self.check} on {self.channel} from sample {self.index} "
                f"(t = {self.time:.6g} s): {self.detail}")


class HealthError(Exception):
    """Data or observer failed a health check at the refusal level (exit status 3)."""

    def __init__(self, report: HealthReport) -> None:
        self.report = report
        first = report.errors[0]
        more = len(report.errors) - 1
        super().__init__(str(first) + (f" (and {more} more)" if more else ""))


@dataclass
class HealthReport:
    """The findings of the checks, first sample first."""

    findings: list[Finding] = field(default_factory=list)

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == "error"]

    @property
    def warnings(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == "warning"]

    @property
    def ok(self) -> bool:
        """No finding at the refusal level."""
        return not self.errors

    def extend(self, more) -> HealthReport:
        self.findings = sorted([*self.findings, *more], key=lambda f: (f.index, f.check))
        return self

    def raise_for_errors(self) -> None:
        """Raise :class:`HealthError` if any finding is at the refusal level."""
        if self.errors:
            raise HealthError(self)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of each run of True in a 1-D boolean array."""
    if mask.size == 0:
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), (ends - starts).tolist(), strict=True))


def _finite_channel(t, y, name) -> Finding | None:
    bad = np.flatnonzero(~np.isfinite(y))
    if bad.size:
        i = int(bad[0])
        return Finding("nan", name, i, float(t[i]), "error",
                       f"{bad.size} non-finite sample(s), the first {y[i]}")
    return None


def check_channels(t, y, names=("y1", "y2"), *, direction: int = 1) -> list[Finding]:
    """Check encoder channels (crank angles, rad, cumulative) for faults.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times in s, increasing.
    y : array_like, shape (n,) or (n, m)
        Encoder angles in rad, one column per channel.
    names : sequence of str
        Channel names for the findings (``m`` of them).
    direction : {1, -1}
        The direction the engine turns (+1: the angle increases).

    Returns
    -------
    list of Finding
        NaN, frozen, reversed and jump findings (see the module docstring).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.shape[0] != t.size:
        raise ValueError(f"y must have {t.size} rows (one per time), got shape {y.shape}")
    names = list(names)[: y.shape[1]] + [f"y{k + 1}" for k in range(len(names), y.shape[1])]
    out: list[Finding] = []
    if t.size < 3:
        return out
    dt = float(np.median(np.diff(t)))
    for k, name in enumerate(names):
        yk = y[:, k]
        nan = _finite_channel(t, yk, name)
        if nan is not None:
            out.append(nan)
            yk = yk[: nan.index]
            if yk.size < 3:
                continue
        dy = np.diff(yk)
        moving = dy[dy != 0.0]
        if moving.size == 0:
            out.append(Finding("frozen", name, 0, float(t[0]), "error",
                               "the channel never changes"))
            continue
        # |rad/s|, robust to faults over part of the record (frozen samples left out);
        # the direction is the engine's (a channel turning the other way is reversed)
        speed = float(np.median(np.abs(moving))) / dt
        per_deg = math.radians(1.0) / (abs(speed) * dt)  # samples per degree
        # frozen: exactly constant
        warn, err = THRESHOLDS["frozen_deg"]
        for start, length in _runs(dy == 0.0):
            deg = length / per_deg
            if deg >= warn:
                out.append(Finding("frozen", name, start, float(t[start]),
                                   "error" if deg >= err else "warning",
                                   f"unchanged over {length} samples ({deg:.2g} deg)"))
        # reversed stretch: consecutive backward steps
        err = THRESHOLDS["reversed_deg"][1]
        for start, length in _runs(dy * direction < 0.0):
            deg = length / per_deg
            if deg >= err:
                out.append(Finding("reversed", name, start, float(t[start]), "error",
                                   f"turning backwards over {length} samples ({deg:.2g} deg)"))
        # jump: the speed over the next window against the previous one
        w = max(2, int(round(THRESHOLDS["jump_window_deg"] * per_deg)))
        if yk.size > 2 * w:
            i = np.arange(w, yk.size - w)
            tt = t[: yk.size]
            before = (yk[i] - yk[i - w]) / (tt[i] - tt[i - w])
            after = (yk[i + w] - yk[i]) / (tt[i + w] - tt[i])
            rel = np.abs(after - before) / abs(speed)
            w_ref = THRESHOLDS["jump_reference_rpm"] * math.pi / 30
            scale = max(1.0, (w_ref / speed) ** 2)
            warn, err = (scale * v for v in THRESHOLDS["jump_fraction"])
            for level, thr in (("error", err), ("warning", warn)):
                hit = np.flatnonzero(rel > thr)
                if hit.size:
                    j = int(i[hit[0]])
                    # the jump's own sample: where the per-sample step departs most
                    lo, hi = max(0, j - w), min(dy.size, j + w)
                    ref = np.median(dy[lo:hi])
                    j = lo + int(np.argmax(np.abs(dy[lo:hi] - ref))) + 1
                    out.append(Finding("jump", name, j, float(t[j]), level,
                                       f"crank speed changed by {100 * float(rel.max()):.3g} % "
                                       f"between two {THRESHOLDS['jump_window_deg']:g}-deg "
                                       f"windows"))
                    break
    return sorted(out, key=lambda f: (f.index, f.check))


def check_innovations(t, theta_m, theta_e, *, speed: float | None = None,
                      name: str = "theta") -> list[Finding]:
    """Divergence of an observer: its angle against the measured one, after the start-up.

    Parameters
    ----------
    t : array_like, shape (n,)
        Times in s.
    theta_m, theta_e : array_like, shape (n,)
        Measured (``Cbar^-1 y``) and estimated crank angle in rad.
    speed : float, optional
        Mean crank speed in rad/s, for the start-up length (default: from
        ``theta_m``).
    name : str
        Channel name in the findings.
    """
    t = np.asarray(t, dtype=float)
    tm = np.asarray(theta_m, dtype=float)
    te = np.asarray(theta_e, dtype=float)
    out: list[Finding] = []
    for label, arr in ((f"{name}_e", te), (f"{name}_m", tm)):
        nan = _finite_channel(t, arr, label)
        if nan is not None:
            out.append(Finding("divergence" if label.endswith("_e") else "nan", label,
                               nan.index, nan.time, "error", nan.detail))
    if out or t.size < 2:
        return out
    if speed is None:
        speed = (tm[-1] - tm[0]) / (t[-1] - t[0])
    t_start = t[0] + THRESHOLDS["startup_rev"] * 2 * math.pi / max(abs(speed), 1e-9)
    after = t >= t_start
    err_abs = np.abs(tm - te)
    warn, refuse = THRESHOLDS["divergence_rad"]
    for level, thr in (("error", refuse), ("warning", warn)):
        hit = np.flatnonzero(after & (err_abs > thr))
        if hit.size:
            i = int(hit[0])
            out.append(Finding("divergence", f"innovation {name}_m - {name}_e", i, float(t[i]),
                               level, f"|{name}_m - {name}_e| reached "
                               f"{float(err_abs[after].max()):.3g} rad (limit {thr:g})"))
            break
    return out
