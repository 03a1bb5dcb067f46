"""Cylinder gas pressure as a periodic function of crank angle.

Every gas model here is a callable ``model(theta) -> p`` that returns the
*absolute* cylinder pressure in Pa at crank angle ``theta`` in rad, plus a
``derivative(theta)`` method returning dp/dtheta in Pa/rad (see
:class:`GasModel`).

Crank-angle convention
----------------------
``theta = 0`` at gas-exchange TDC, firing TDC at ``theta = 2*pi`` (360 deg),
one four-stroke cycle is ``4*pi`` (720 deg). ``theta`` is cumulative: any real
number is accepted and the pressure is periodic with period ``4*pi``.

Models
------
:class:`GasPressureTable`
    A periodic table of (crank angle, absolute pressure), e.g. a measured trace
    read from CSV, interpolated by a periodic shape-preserving cubic (PCHIP,
    Fritsch-Carlson slopes): value and first derivative continuous across the
    wrap, and between two adjacent rows the pressure stays within their
    values (no overshoot). Until version 0.1 this was a C2 periodic cubic
    spline, which overshoots at steps (a 1 -> 150 bar step went to -14 bar).
:class:`WiebeDieselPressure`
    A built-in single-zone closed-cycle model (polytropic compression and
    expansion with Wiebe heat release) shaped like a naturally aspirated
    direct-injection diesel trace, with smooth gas-exchange strokes.

:func:`pressure_difference` gives the pressure that pushes the piston,
``p_cyl - p_crankcase``.
"""

from __future__ import annotations

import csv
import functools
import math
import os
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import brentq

from ._io import atomic_open
from ._scalars import as_scalar
from .errors import ParameterError

__all__ = [
    "CYCLE_DEG",
    "CYCLE_RAD",
    "PA_PER_BAR",
    "PRESSURE_RANGE_PA",
    "GasModel",
    "GasPressureTable",
    "WiebeDieselPressure",
    "periodic_pchip_slopes",
    "pressure_difference",
]

#: Length of one four-stroke cycle in degrees of crank angle.
CYCLE_DEG: float = 720.0
#: Length of one four-stroke cycle in rad of crank angle.
CYCLE_RAD: float = 4.0 * math.pi
#: Pascal per bar.
PA_PER_BAR: float = 1.0e5

_ANGLE_HEADER = "crank_angle_deg"
_PRESSURE_HEADERS = {"pressure_bar": PA_PER_BAR, "pressure_pa": 1.0}
_MIN_ROWS = 8
#: Physical range of a tabulated absolute cylinder pressure in Pa: 0.01 bar
#: (a deep vacuum, below any throttled intake) to 500 bar (above the peak of
#: any production diesel, about 250 bar).
PRESSURE_RANGE_PA: tuple[float, float] = (1.0e3, 5.0e7)
# Relative tolerance on the closing row of a closed-span table.
_CLOSE_RTOL = 1e-9
# An open span may leave a wrap gap (first + 720 - last) of at most this many
# times the largest spacing inside the table.
_MAX_WRAP_GAP_FACTOR = 1.5
# Width (deg) of the blend, just before IVC, that takes the pressure from the
# flat intake level onto the slope of the closed-cycle compression at IVC.
_IVC_BLEND_DEG = 20.0


@runtime_checkable
class GasModel(Protocol):
    """Protocol shared by all gas models.

    A gas model is callable as ``model(theta)`` and has ``derivative(theta)``.
    """

    def __call__(self, theta: ArrayLike) -> float | NDArray[np.float64]:
        """Absolute cylinder pressure.

        Parameters
        ----------
        theta : float or array_like, any shape
            Crank angle in rad (cumulative; period ``4*pi``).

        Returns
        -------
        float or ndarray, same shape as `theta`
            Absolute cylinder pressure in Pa (a float for scalar input).
        """
        ...

    def derivative(self, theta: ArrayLike) -> float | NDArray[np.float64]:
        """Derivative of the pressure with respect to crank angle.

        Parameters
        ----------
        theta : float or array_like, any shape
            Crank angle in rad (cumulative; period ``4*pi``).

        Returns
        -------
        float or ndarray, same shape as `theta`
            dp/dtheta in Pa/rad (a float for scalar input).
        """
        ...


def _as_output(theta: ArrayLike, values: NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Return a float for scalar `theta`, else an array of `theta`'s shape."""
    if np.ndim(theta) == 0:
        return float(values)
    return values


def pressure_difference(
    model: GasModel, theta: ArrayLike, crankcase_pressure: float = 101325.0
) -> float | NDArray[np.float64]:
    """Pressure difference across the piston crown.

    Parameters
    ----------
    model : GasModel
        Any gas model (callable returning absolute cylinder pressure in Pa).
    theta : float or array_like, any shape
        Crank angle in rad (cumulative; period ``4*pi``).
    crankcase_pressure : float, optional
        Absolute crankcase pressure in Pa, finite and >= 0. Default 101325 Pa.

    Returns
    -------
    float or ndarray, same shape as `theta`
        ``p_cyl(theta) - crankcase_pressure`` in Pa; positive pushes the
        piston towards the crank.
    """
    pc = float(crankcase_pressure)
    if not math.isfinite(pc) or pc < 0.0:
        raise ParameterError(
            f"crankcase_pressure must be finite and >= 0 Pa, got {crankcase_pressure}")
    p = np.asarray(model(theta), dtype=float) - pc
    return _as_output(theta, p)


# ---------------------------------------------------------------------------
# Periodic table
# ---------------------------------------------------------------------------


def periodic_pchip_slopes(x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """Fritsch-Carlson (PCHIP) slopes of a periodic table, for monotone Hermite cubics.

    At a row where the data turn (the chords on either side differ in sign,
    or one is flat) the slope is 0; elsewhere it is the weighted harmonic
    mean of the two chords (Fritsch and Butland 1984, as in scipy's
    ``PchipInterpolator``), with the row before the first one being the last
    (periodic). Each Hermite cubic is then monotone on its interval, so it
    stays within the values of its two end rows.

    Parameters
    ----------
    x : array_like, shape (n + 1,)
        Strictly increasing abscissae; ``x[n] - x[0]`` is the period.
    y : array_like, shape (n + 1,)
        Values, ``y[n] == y[0]``.

    Returns
    -------
    ndarray, shape (n + 1,)
        dy/dx at each abscissa (``[n]`` equal to ``[0]``).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    h = np.diff(x)
    d = np.diff(y) / h
    h_prev, d_prev = np.roll(h, 1), np.roll(d, 1)
    w1 = 2.0 * h + h_prev
    w2 = h + 2.0 * h_prev
    m = np.zeros(h.size)
    same = (d_prev * d) > 0.0
    m[same] = (w1[same] + w2[same]) / (w1[same] / d_prev[same] + w2[same] / d[same])
    return np.append(m, m[0])


def _check_table(
    angle: ArrayLike,
    pressure: ArrayLike,
    label: Callable[[int], str],
    angle_name: str = "crank_angle_deg",
    pressure_name: str = "pressure_pa",
    to_pa: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """Validate a (crank angle in deg, pressure in Pa) table.

    Parameters
    ----------
    angle : array_like, shape (n,)
        Crank angles in deg.
    pressure : array_like, shape (n,)
        Absolute pressures (Pa, or the unit named by `pressure_name`).
    label : callable
        ``label(i)`` names row ``i`` in messages (``"row 3"``, ``"line 5"``).
    angle_name, pressure_name : str
        Names of the two columns in messages.
    to_pa : float
        Pa per unit of `pressure` (1e5 for bar), for the physical range check.

    Returns
    -------
    angle : ndarray, shape (n,)
        Copy as float64, deg.
    pressure : ndarray, shape (n,)
        Copy as float64, same unit as the input.
    closed : bool
        True if the last angle is the first plus 720 deg (closing row).
    """
    try:
        a = np.array(angle, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{angle_name} must be an array of real numbers: {exc}") from None
    try:
        p = np.array(pressure, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{pressure_name} must be an array of real numbers: {exc}") from None
    if a.ndim != 1:
        raise ParameterError(f"{angle_name} must be 1-D, got shape {a.shape}")
    if p.ndim != 1:
        raise ParameterError(f"{pressure_name} must be 1-D, got shape {p.shape}")
    if a.size != p.size:
        raise ParameterError(
            f"{angle_name} and {pressure_name} must have the same length, got {a.size} and {p.size}"
        )
    if a.size < _MIN_ROWS:
        raise ParameterError(f"table must have at least {_MIN_ROWS} rows, got {a.size}")
    for name, arr in ((angle_name, a), (pressure_name, p)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise ParameterError(f"{name} must be finite, got {arr[i]} at {label(i)}")
    lo, hi = (v / to_pa for v in PRESSURE_RANGE_PA)
    bad = np.flatnonzero((p < lo) | (p > hi))
    if bad.size:
        i = int(bad[0])
        raise ParameterError(
            f"{pressure_name} must be an absolute pressure in [{lo:g}, {hi:g}] "
            f"({PRESSURE_RANGE_PA[0] / PA_PER_BAR:g}-{PRESSURE_RANGE_PA[1] / PA_PER_BAR:g} bar), "
            f"got {p[i]} at {label(i)}")
    steps = np.diff(a)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ParameterError(
            f"{angle_name} must be strictly increasing, got {a[i]} at {label(i)} "
            f"after {a[i - 1]} at {label(i - 1)}"
        )
    first, last = a[0], a[-1]
    span = last - first
    end = first + CYCLE_DEG
    if abs(last - end) <= 1e-9 * max(1.0, abs(end)):
        # Closed span: the closing row repeats the first one.
        if abs(p[-1] - p[0]) > _CLOSE_RTOL * max(abs(p[0]), abs(p[-1])):
            raise ParameterError(
                f"table is not periodic: closed span {first}..{last} deg but {pressure_name} "
                f"{p[-1]} at {label(a.size - 1)} differs from {p[0]} at {label(0)} "
                f"by more than {_CLOSE_RTOL:g} relative"
            )
        return a, p, True
    if span > CYCLE_DEG:
        raise ParameterError(
            f"{angle_name} span {first}..{last} deg ({span} deg) exceeds one cycle of "
            f"{CYCLE_DEG} deg; give [a, a+720) or [a, a+720]"
        )
    gap = end - last
    if gap > _MAX_WRAP_GAP_FACTOR * float(steps.max()):
        raise ParameterError(
            f"{angle_name} span {first}..{last} deg ({span} deg) does not cover one cycle: "
            f"must be [a, a+720) with a wrap gap (a+720-last = {gap} deg) of at most "
            f"{_MAX_WRAP_GAP_FACTOR} times the largest spacing ({steps.max()} deg), "
            f"or closed [a, a+720]"
        )
    return a, p, False


def _right_index(x, t: float) -> int:
    """Number of breakpoints <= t (``bisect_right``; numpy's ``searchsorted(x, t,
    "right")`` in the compiled kernels)."""
    return bisect_right(x, t)


def pchip_eval(a, x, period, coef, last, theta, nu):
    """Value (`nu` 0, Pa) or slope (`nu` 1, Pa/rad) of a periodic piecewise cubic at one angle.

    The one evaluation routine of :class:`GasPressureTable` for a single
    angle, in plain Python and compiled (:mod:`crank_slider.force_kernels`).
    It does the same operations, in the same order, as scipy's
    ``spline(wrap(theta), nu)`` for the table's ``CubicHermiteSpline``: the
    wrap ``a + (theta - a) % 4 pi``, the periodic map of ``PPoly.__call__``
    (``x[0] + (t - x[0]) % (x[-1] - x[0])``; Python's float ``%`` is
    ``np.mod``), the interval ``x[i] <= t < x[i + 1]`` (the last one closed)
    and scipy's evaluation of the local polynomial ``c0 s^3 + c1 s^2 + c2 s
    + c3`` as a sum of powers (not Horner), so the result is the same float.

    Parameters
    ----------
    a : float
        Wrap origin, rad.
    x : sequence of float, length n + 1
        Breakpoints, rad, increasing; ``period = x[-1] - x[0]``.
    period : float
        rad.
    coef : sequence of 4-sequences, length >= n
        Power-basis coefficients (c0, c1, c2, c3) of each interval.
    last : int
        Index of the last interval (n - 1).
    theta : float
        Crank angle, rad.
    nu : int
        0 (value) or 1 (first derivative).

    Returns
    -------
    float
        NaN for a non-finite angle.
    """
    x0 = x[0]
    t = a + (theta - a) % CYCLE_RAD
    t = x0 + (t - x0) % period
    if not (x0 <= t <= x[-1]):  # NaN from a non-finite theta
        return math.nan
    i = _right_index(x, t) - 1
    if i > last:  # t == x[-1]: the last interval is closed
        i = last
    c0, c1, c2, c3 = coef[i]
    s = t - x[i]
    z = s * s
    if nu == 0:
        return 0.0 + c3 + c2 * s + c1 * z + c0 * (z * s)
    return 0.0 + c2 + c1 * s * 2.0 + c0 * z * 3.0


@dataclass(frozen=True, eq=False)
class GasPressureTable:
    """Periodic table of absolute cylinder pressure against crank angle.

    Interpolated by a periodic, shape-preserving piecewise cubic (PCHIP:
    Hermite cubics with the Fritsch-Carlson slopes of
    :func:`periodic_pchip_slopes`, as ``scipy.interpolate.CubicHermiteSpline``
    with periodic extrapolation). Value and first derivative are continuous,
    across the wrap of the cycle too; the second derivative jumps at the rows.
    Between two adjacent rows the pressure is monotone and stays within their
    two values: no overshoot at a steep rise, no pressure below the lowest
    row. (This replaces the C2 periodic cubic spline of earlier versions.)

    Parameters
    ----------
    crank_angle_deg : array_like, shape (n,)
        Crank angles in deg, finite, strictly increasing, ``n >= 8``. Either an
        open span ``[a, a+720)`` (the wrap gap ``a + 720 - last`` at most 1.5
        times the largest spacing) or a closed span whose last angle is exactly
        ``a + 720`` (its pressure must then equal the first within 1e-9
        relative).
    pressure_pa : array_like, shape (n,)
        Absolute cylinder pressure in Pa, finite, in :data:`PRESSURE_RANGE_PA`
        (1e3-5e7 Pa, 0.01-500 bar).

    Raises
    ------
    ParameterError
        (a ValueError)
        If any of the above does not hold; the message names the field, the row
        and the problem.
    """

    crank_angle_deg: NDArray[np.float64] = field(repr=False)
    pressure_pa: NDArray[np.float64] = field(repr=False)

    def __post_init__(self) -> None:
        a, p, closed = _check_table(
            self.crank_angle_deg, self.pressure_pa, label=lambda i: f"row {i}"
        )
        a.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "crank_angle_deg", a)
        object.__setattr__(self, "pressure_pa", p)
        object.__setattr__(self, "_closed", closed)
        n = a.size - 1 if closed else a.size
        x0 = math.radians(float(a[0]))
        x = np.empty(n + 1)
        x[:n] = np.deg2rad(a[:n])
        x[n] = x0 + CYCLE_RAD
        y = np.empty(n + 1)
        y[:n] = p[:n]
        y[n] = p[0]
        object.__setattr__(self, "_x0", x0)
        spline = CubicHermiteSpline(x, y, periodic_pchip_slopes(x, y), extrapolate="periodic")
        object.__setattr__(self, "_spline", spline)
        # For the scalar fast path (_scalar_eval), as Python floats: the wrap
        # origin, the spline's breakpoints, its period x[-1] - x[0], the local
        # power-basis coefficients (c0, c1, c2, c3) of each interval and the
        # index of the last interval.
        coef = list(zip(*spline.c.tolist(), strict=True))
        fast = (x0, spline.x.tolist(), float(spline.x[-1] - spline.x[0]), coef, len(coef) - 1)
        object.__setattr__(self, "_fast", fast)

    def __repr__(self) -> str:
        a = self.crank_angle_deg
        kind = "closed" if self._closed else "open"
        return (
            f"GasPressureTable(n={a.size}, crank_angle_deg={a[0]:g}..{a[-1]:g} ({kind}), "
            f"pressure_pa={self.pressure_pa.min():.6g}..{self.pressure_pa.max():.6g})"
        )

    # -- evaluation ---------------------------------------------------------

    def _wrap(self, theta: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(theta, dtype=float)
        return self._x0 + np.mod(t - self._x0, CYCLE_RAD)

    def _array_eval(self, theta: ArrayLike, nu: int) -> float | NDArray[np.float64]:
        """Spline value (`nu` 0) or slope (`nu` 1) through scipy, any shape."""
        return _as_output(theta, self._spline(self._wrap(theta), nu))

    def _scalar_eval(self, theta: float, nu: int) -> float | None:
        """Spline value (`nu` 0) or slope (`nu` 1) at one angle, in plain Python.

        :func:`pchip_eval` on this table's breakpoints and coefficients (the
        same float as scipy's evaluation); None (use scipy) for a non-finite
        angle.
        """
        a, x, period, coef, last = self._fast
        value = pchip_eval(a, x, period, coef, last, theta, nu)
        return None if value != value else value  # NaN: not finite

    def kernel_arrays(self) -> tuple[float, float, NDArray[np.float64]]:
        """The table as the compiled force kernels read it (:mod:`crank_slider.force_kernels`).

        Returns
        -------
        wrap : float
            Wrap origin in rad (the first table angle).
        period : float
            Period of the breakpoints in rad (``4 pi`` up to rounding).
        tab : ndarray, shape (n + 1, 5)
            Column 0 the n + 1 breakpoints in rad, columns 1-4 the power-basis
            coefficients (c0 s^3 + c1 s^2 + c2 s + c3, Pa/rad^k) of each of the
            n intervals (the last row's are zeros): the arguments ``x`` and
            ``coef`` of :func:`pchip_eval`. Read-only, made once per table.
        """
        cached = self.__dict__.get("_kernel_arrays")
        if cached is None:
            # built once per table (from the fast path's Python lists: ~15 ms, a sixth
            # of a 1432 rpm cycle's real-time budget), read-only
            a, x, period, coef, _ = self._fast
            tab = np.zeros((len(x), 5))
            tab[:, 0] = x
            tab[:-1, 1:] = coef
            tab.setflags(write=False)
            cached = (a, period, tab)
            object.__setattr__(self, "_kernel_arrays", cached)
        return cached

    def __call__(self, theta: ArrayLike) -> float | NDArray[np.float64]:
        """Absolute cylinder pressure.

        Parameters
        ----------
        theta : float or array_like, any shape
            Crank angle in rad (cumulative; period ``4*pi``).

        Returns
        -------
        float or ndarray, same shape as `theta`
            Absolute pressure in Pa (a float for scalar input).
        """
        t = theta if type(theta) is float else as_scalar(theta)
        if t is not None:
            value = self._scalar_eval(t, 0)
            if value is not None:
                return value
        return self._array_eval(theta, 0)

    def derivative(self, theta: ArrayLike) -> float | NDArray[np.float64]:
        """Derivative dp/dtheta of the interpolant (continuous, piecewise quadratic).

        Parameters
        ----------
        theta : float or array_like, any shape
            Crank angle in rad (cumulative; period ``4*pi``).

        Returns
        -------
        float or ndarray, same shape as `theta`
            dp/dtheta in Pa/rad (a float for scalar input).
        """
        t = theta if type(theta) is float else as_scalar(theta)
        if t is not None:
            value = self._scalar_eval(t, 1)
            if value is not None:
                return value
        return self._array_eval(theta, 1)

    def peak(self) -> tuple[float, float]:
        """Maximum of the interpolated pressure over one cycle.

        Returns
        -------
        theta_peak : float
            Crank angle of the maximum in rad, in ``[a, a + 4*pi)`` where ``a``
            is the first table angle.
        p_peak : float
            Maximum absolute pressure in Pa.
        """
        x = self._spline.x
        y = self._spline.c[-1]  # values at the knots x[:-1]
        i = int(np.argmax(y))
        n = y.size
        lo = x[i - 1] if i > 0 else x[0] - (x[n] - x[n - 1])
        hi = x[i + 1]
        best_t, best_p = float(x[i]), float(y[i])
        dp = self._spline.derivative()
        for a, b in ((lo, float(x[i])), (float(x[i]), hi)):
            da, db = float(dp(self._wrap(a))), float(dp(self._wrap(b)))
            if da > 0.0 > db:
                t = brentq(lambda s: float(dp(self._wrap(s))), a, b, xtol=1e-14, rtol=1e-15)
                pt = float(self(t))
                if pt > best_p:
                    best_t, best_p = t, pt
        return float(self._wrap(best_t)), best_p

    # -- construction and I/O ---------------------------------------------

    @classmethod
    def from_model(cls, model: GasModel, n: int = 1440) -> GasPressureTable:
        """Tabulate any gas model over one cycle.

        Parameters
        ----------
        model : GasModel
            Callable returning absolute pressure in Pa for crank angles in rad.
        n : int, optional
            Number of equally spaced nodes on ``[0, 720)`` deg, >= 8. Default
            1440 (0.5 deg).

        Returns
        -------
        GasPressureTable
            Open-span table at angles ``720 * k / n`` deg, ``k = 0..n-1``.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < _MIN_ROWS:
            raise ParameterError(f"n must be an integer >= {_MIN_ROWS}, got {n!r}")
        deg = np.arange(int(n)) * (CYCLE_DEG / int(n))
        p = np.broadcast_to(np.asarray(model(np.deg2rad(deg)), dtype=float), deg.shape)
        return cls(deg, p)

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str]) -> GasPressureTable:
        """Read a table from CSV.

        The file has a header row ``crank_angle_deg,pressure_bar`` or
        ``crank_angle_deg,pressure_pa`` (the unit of the pressure column,
        absolute), then at least 8 data rows of two numbers. Blank lines at the
        end are ignored.

        Parameters
        ----------
        path : str or path-like
            CSV file to read.

        Returns
        -------
        GasPressureTable
            Pressures converted to Pa (1 bar = 1e5 Pa).

        Raises
        ------
        ParameterError (a ValueError)
            On a missing column, an unknown header, a blank line inside the
            data, a missing, empty or non-numeric cell, a non-finite value, fewer
            than 8 rows, or any table error of the constructor; the message
            names the file, the line (and column) and the problem. Nothing is
            built from a partial file.
        OSError
            If the file cannot be read.
        """
        name = os.fspath(path)
        try:
            with open(name, encoding="utf-8-sig", newline="") as f:
                rows = list(csv.reader(f))
        except UnicodeDecodeError as exc:
            raise ParameterError(f"{name}: not UTF-8 text (byte {exc.start})") from None
        except csv.Error as exc:
            raise ParameterError(f"{name}: not a readable CSV file: {exc}") from None

        def blank(row: list[str]) -> bool:
            return all(not c.strip() for c in row)

        while rows and blank(rows[-1]):
            rows.pop()
        want = f"'{_ANGLE_HEADER}' and 'pressure_bar' or 'pressure_pa'"
        if not rows:
            raise ParameterError(
                f"{name}: line 1: empty file, expected a header with columns {want}")
        header = [c.strip() for c in rows[0]]
        if len(header) < 2:
            raise ParameterError(
                f"{name}: line 1: missing column: header {header} has {len(header)} column(s), "
                f"expected {want}"
            )
        if len(header) > 2:
            raise ParameterError(
                f"{name}: line 1: unknown header {header[2:]} in column(s) 3.., "
                f"expected exactly the columns {want}"
            )
        if header[0] != _ANGLE_HEADER:
            raise ParameterError(
                f"{name}: line 1 column 1: unknown header {header[0]!r}, expected {_ANGLE_HEADER!r}"
            )
        if header[1] not in _PRESSURE_HEADERS:
            raise ParameterError(
                f"{name}: line 1 column 2: unknown header {header[1]!r}, "
                f"expected 'pressure_bar' or 'pressure_pa'"
            )
        scale = _PRESSURE_HEADERS[header[1]]
        angles: list[float] = []
        pressures: list[float] = []
        lines: list[int] = []
        for lineno, row in enumerate(rows[1:], start=2):
            if blank(row):
                raise ParameterError(f"{name}: line {lineno}: blank line inside the data")
            if len(row) != 2:
                raise ParameterError(
                    f"{name}: line {lineno}: expected 2 cells ({header[0]},{header[1]}), "
                    f"got {len(row)}: {row}"
                )
            values = []
            for col, (cell, colname) in enumerate(zip(row, header, strict=True), start=1):
                text = cell.strip()
                where = f"{name}: line {lineno} column {col} ({colname})"
                if not text:
                    raise ParameterError(f"{where}: empty cell (a hole in the table)")
                try:
                    v = float(text)
                except ValueError:
                    raise ParameterError(f"{where}: {text!r} is not a number") from None
                if not math.isfinite(v):
                    raise ParameterError(f"{where}: {text!r} is not finite")
                values.append(v)
            angles.append(values[0])
            pressures.append(values[1])
            lines.append(lineno)
        if len(angles) < _MIN_ROWS:
            raise ParameterError(
                f"{name}: only {len(angles)} data row(s), need at least {_MIN_ROWS}")
        try:
            a, p, _ = _check_table(
                angles,
                pressures,
                label=lambda i: f"line {lines[i]}",
                angle_name=header[0],
                pressure_name=header[1],
                to_pa=scale,
            )
        except ValueError as exc:
            raise ParameterError(f"{name}: {exc}") from None
        # Checked in the file's unit (so messages quote the file's numbers), then to Pa.
        return cls(a, p * scale)

    def to_csv(self, path: str | os.PathLike[str], unit: Literal["bar", "pa"] = "bar") -> None:
        """Write the table as CSV, in the format :meth:`from_csv` reads.

        Written atomically (:func:`crank_slider._io.atomic_path`): a unique
        temporary file in the same folder, fsync, rename; no half-written file
        is left, not even on SIGINT or SIGTERM.

        Parameters
        ----------
        path : str or path-like
            Target file; replaced if it exists.
        unit : {"bar", "pa"}, optional
            Unit of the pressure column (header ``pressure_bar`` or
            ``pressure_pa``). Default ``"bar"``.
        """
        u = unit.lower() if isinstance(unit, str) else unit
        if u not in ("bar", "pa"):
            raise ParameterError(f"unit must be 'bar' or 'pa', got {unit!r}")
        header = f"pressure_{u}"
        scale = _PRESSURE_HEADERS[header]
        with atomic_open(path, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow([_ANGLE_HEADER, header])
            for a, p in zip(self.crank_angle_deg, self.pressure_pa, strict=True):
                w.writerow([repr(float(a)), repr(float(p) / scale)])


# ---------------------------------------------------------------------------
# Built-in Wiebe diesel model
# ---------------------------------------------------------------------------


def _smootherstep(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """C2 ramp 0 -> 1 on u in [0, 1] (6u^5 - 15u^4 + 10u^3), clipped outside."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


def _crank_slider_volume(
    theta: ArrayLike, area: float, r: float, l: float, v_c: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cylinder volume (m^3) and dV/dtheta (m^3/rad) of a centred crank-slider.

    ``V = v_c + area * (r + l - x)``, ``x = r cos(theta) + sqrt(l^2 - r^2 sin^2(theta))``
    (piston pin distance from the crank axis).
    """
    t = np.asarray(theta, dtype=float)
    s, c = np.sin(t), np.cos(t)
    root = np.sqrt(l * l - (r * s) ** 2)
    x = r * c + root
    dx = -r * s - r * r * s * c / root
    return v_c + area * (r + l - x), -area * dx


@functools.lru_cache(maxsize=16)
def _wiebe_table(model: WiebeDieselPressure) -> GasPressureTable:
    """The closed-cycle integration of a trace, once per set of field values.

    Building a table takes ~80 ms and ``simulate(gas="default")`` and the
    observer's cases build the same one again and again; a frozen
    dataclass's hash and equality are its fields', and the table itself is
    frozen with read-only arrays, so equal models can share it.
    """
    return model._build_table()


@dataclass(frozen=True)
class WiebeDieselPressure:
    """Single-zone diesel cylinder pressure with Wiebe heat release.

    Closed cycle (inlet valve closing to exhaust valve opening), integrated once
    at construction with ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-11)::

        dp/dtheta = (n - 1)/V * dQ/dtheta - n * p/V * dV/dtheta,   p(IVC) = intake_pressure

    with ``n`` the polytropic exponent, ``V = Vc + A_p (r + l - x(theta))``,
    ``x = r cos(theta) + sqrt(l^2 - r^2 sin^2(theta))``, ``Vd = A_p 2 r``,
    ``Vc = Vd/(rc - 1)`` and the Wiebe rate (``y = (theta - theta_soc)/dtheta``)::

        dQ/dtheta = Qn * a (m + 1)/dtheta * y^m * exp(-a y^(m+1)),  y > 0

    normalised (``Qn``) so that the heat released between start of combustion
    and EVO equals `heat_release`. Without heat release ``p V^n`` is constant.

    Gas exchange, all smooth (C2 ramps ``6u^5 - 15u^4 + 10u^3``): blowdown from
    the EVO pressure (continued along its EVO slope) to `exhaust_pressure` over
    `blowdown_deg`; exhaust stroke at `exhaust_pressure`; a ramp of width
    `overlap_deg` centred on gas-exchange TDC (0/720 deg) to `intake_pressure`;
    intake stroke at `intake_pressure`; over the last 20 deg before IVC a blend
    onto the compression slope at IVC (zero when IVC is at BDC). The whole trace
    is tabulated on `n_grid` equal steps and stored as a periodic
    shape-preserving cubic (:class:`GasPressureTable`), so it is periodic with
    continuous value and first derivative, and calls are fast and vectorised.

    Crank angles: 0 at gas-exchange TDC, firing TDC at 360 deg, period 720 deg.

    Parameters
    ----------
    bore : float
        Cylinder bore in m, > 0. Default 0.086.
    crank_radius : float
        Crank radius (half stroke) in m, > 0. Default 0.034.
    rod_length : float
        Connecting-rod length (centre to centre) in m, > `crank_radius`.
        Default 0.034/0.3375 (crank radius / rod length = 0.3375, the paper's).
    compression_ratio : float
        Geometric compression ratio ``(Vd + Vc)/Vc``, > 1. Default 17.5.
    intake_pressure : float
        Absolute intake-stroke pressure in Pa, > 0; also the pressure at IVC.
        Default 1.0e5.
    exhaust_pressure : float
        Absolute exhaust-stroke pressure in Pa, > 0. Default 1.1e5.
    polytropic_exponent : float
        Polytropic exponent of compression and expansion (also the ratio of
        specific heats in the heat-release term), in (1, 2). Default 1.35.
    heat_release : float
        Heat released to the gas per cycle in J, >= 0. Default 495 J: with the
        other defaults the peak is 7.0 MPa at 369 deg and the IMEP 7.3 bar.
        Ignored when `firing` is False.
    start_of_combustion_deg : float
        Start of combustion in deg relative to firing TDC (negative = before
        TDC), after IVC and such that combustion ends by EVO. Default -4.
    combustion_duration_deg : float
        Wiebe combustion duration in deg, in (0, 180). Default 50.
    wiebe_a : float
        Wiebe efficiency parameter, > 0 (5 gives 99.3 % burned at the end of
        the duration). Default 5.
    wiebe_m : float
        Wiebe form factor, >= 0. Default 0.5, a diesel-like fast start: with
        m = 2 (an SI-engine value) and a 50 deg duration the single-zone peak
        comes 25-30 deg after TDC whatever the start, and 7 MPa needs about
        1400 J, far from a measured NA diesel trace. With m < 1 the rate starts
        with an infinite slope (a premixed-like onset): dp/dtheta stays
        continuous (the stored table's interpolant is C1).
    ivc_deg : float
        Inlet valve closing in deg of the cycle, in
        ``[overlap_deg/2 + 20, 360)``. Default 180 (BDC after intake).
    evo_deg : float
        Exhaust valve opening in deg of the cycle, in
        ``(360, 720 - overlap_deg/2 - blowdown_deg]``. Default 540 (BDC after
        expansion).
    blowdown_deg : float
        Width of the blowdown ramp after EVO in deg, in (0, 180). Default 50.
    overlap_deg : float
        Width of the exhaust-to-intake ramp centred on gas-exchange TDC in deg,
        in (0, 180). Default 30.
    firing : bool
        True for a firing trace, False for a motored one (no heat release).
        Default True.
    n_grid : int
        Number of equal steps of the stored trace over 720 deg, >= 720.
        Default 7200 (0.1 deg).

    Raises
    ------
    ParameterError (a ValueError)
        If a field is out of range; the message names the field and the range.
    """

    bore: float = 0.086
    crank_radius: float = 0.034
    rod_length: float = 0.034 / 0.3375
    compression_ratio: float = 17.5
    intake_pressure: float = 1.0e5
    exhaust_pressure: float = 1.1e5
    polytropic_exponent: float = 1.35
    heat_release: float = 495.0
    start_of_combustion_deg: float = -4.0
    combustion_duration_deg: float = 50.0
    wiebe_a: float = 5.0
    wiebe_m: float = 0.5
    ivc_deg: float = 180.0
    evo_deg: float = 540.0
    blowdown_deg: float = 50.0
    overlap_deg: float = 30.0
    firing: bool = True
    n_grid: int = 7200

    # -- validation -----------------------------------------------------

    def _validate(self) -> None:
        for f in (
            "bore",
            "crank_radius",
            "rod_length",
            "compression_ratio",
            "intake_pressure",
            "exhaust_pressure",
            "polytropic_exponent",
            "heat_release",
            "start_of_combustion_deg",
            "combustion_duration_deg",
            "wiebe_a",
            "wiebe_m",
            "ivc_deg",
            "evo_deg",
            "blowdown_deg",
            "overlap_deg",
        ):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ParameterError(f"{f} must be a finite real number, got {v!r}")
            if not math.isfinite(float(v)):
                raise ParameterError(f"{f} must be finite, got {v}")
            object.__setattr__(self, f, float(v))
        if not isinstance(self.firing, (bool, np.bool_)):
            raise ParameterError(f"firing must be a bool, got {self.firing!r}")
        object.__setattr__(self, "firing", bool(self.firing))
        n = self.n_grid
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 720:
            raise ParameterError(f"n_grid must be an integer >= 720, got {n!r}")
        object.__setattr__(self, "n_grid", int(n))

        def need(ok: bool, msg: str) -> None:
            if not ok:
                raise ParameterError(msg)

        need(self.bore > 0, f"bore must be > 0 m, got {self.bore}")
        need(self.crank_radius > 0, f"crank_radius must be > 0 m, got {self.crank_radius}")
        need(
            self.rod_length > self.crank_radius,
            f"rod_length must be > crank_radius = {self.crank_radius} m, got {self.rod_length}",
        )
        need(
            self.compression_ratio > 1,
            f"compression_ratio must be > 1, got {self.compression_ratio}",
        )
        need(
            self.intake_pressure > 0,
            f"intake_pressure must be > 0 Pa (absolute), got {self.intake_pressure}",
        )
        need(
            self.exhaust_pressure > 0,
            f"exhaust_pressure must be > 0 Pa (absolute), got {self.exhaust_pressure}",
        )
        need(
            1 < self.polytropic_exponent < 2,
            f"polytropic_exponent must be in (1, 2), got {self.polytropic_exponent}",
        )
        need(self.heat_release >= 0, f"heat_release must be >= 0 J, got {self.heat_release}")
        need(
            0 < self.combustion_duration_deg < 180,
            f"combustion_duration_deg must be in (0, 180) deg, got {self.combustion_duration_deg}",
        )
        need(self.wiebe_a > 0, f"wiebe_a must be > 0, got {self.wiebe_a}")
        need(self.wiebe_m >= 0, f"wiebe_m must be >= 0, got {self.wiebe_m}")
        need(
            0 < self.blowdown_deg < 180,
            f"blowdown_deg must be in (0, 180) deg, got {self.blowdown_deg}",
        )
        need(
            0 < self.overlap_deg < 180,
            f"overlap_deg must be in (0, 180) deg, got {self.overlap_deg}",
        )
        ivc_lo = self.overlap_deg / 2 + _IVC_BLEND_DEG
        need(
            ivc_lo <= self.ivc_deg < 360,
            f"ivc_deg must be in [overlap_deg/2 + {_IVC_BLEND_DEG:g}, 360) = [{ivc_lo:g}, 360) "
            f"deg, got {self.ivc_deg}",
        )
        evo_hi = CYCLE_DEG - self.overlap_deg / 2 - self.blowdown_deg
        need(
            360 < self.evo_deg <= evo_hi,
            f"evo_deg must be in (360, 720 - overlap_deg/2 - blowdown_deg] = (360, {evo_hi:g}] "
            f"deg, got {self.evo_deg}",
        )
        soc_lo = self.ivc_deg - 360
        soc_hi = self.evo_deg - 360 - self.combustion_duration_deg
        need(
            soc_lo < self.start_of_combustion_deg <= soc_hi,
            f"start_of_combustion_deg must be in (ivc_deg - 360, evo_deg - 360 - "
            f"combustion_duration_deg] = ({soc_lo:g}, {soc_hi:g}] deg, "
            f"got {self.start_of_combustion_deg}",
        )

    def __post_init__(self) -> None:
        self._validate()
        object.__setattr__(self, "_table", _wiebe_table(self))

    @classmethod
    def default(cls) -> WiebeDieselPressure:
        """The default engine's firing trace (all fields at their defaults)."""
        return cls()

    @classmethod
    def for_engine(cls, params, *, firing: bool = True) -> WiebeDieselPressure:
        """The built-in trace for an engine's bore, crank, rod and compression ratio.

        Parameters
        ----------
        params : crank_slider.EngineParameters
        firing : bool
            False gives the motored trace.
        """
        return cls(bore=params.bore, crank_radius=params.crank_radius,
                   rod_length=params.rod_length, compression_ratio=params.compression_ratio,
                   firing=firing)

    # -- geometry -------------------------------------------------------

    @property
    def piston_area(self) -> float:
        """Piston crown area ``pi bore^2 / 4`` in m^2."""
        return math.pi * self.bore**2 / 4.0

    @property
    def displacement_volume(self) -> float:
        """Swept volume ``Vd = A_p * 2 r`` in m^3."""
        return self.piston_area * 2.0 * self.crank_radius

    @property
    def clearance_volume(self) -> float:
        """Clearance volume ``Vc = Vd/(rc - 1)`` in m^3."""
        return self.displacement_volume / (self.compression_ratio - 1.0)

    def volume(self, theta: ArrayLike) -> float | NDArray[np.float64]:
        """Cylinder volume.

        Parameters
        ----------
        theta : float or array_like, any shape
            Crank angle in rad.

        Returns
        -------
        float or ndarray, same shape as `theta`
            Volume in m^3 (``Vc`` at TDC, ``Vc + Vd`` at BDC).
        """
        v, _ = _crank_slider_volume(
            theta, self.piston_area, self.crank_radius, self.rod_length, self.clearance_volume
        )
        return _as_output(theta, v)

    # -- construction of the trace ----------------------------------------

    def _heat_release_rate(self) -> Callable[[float], float]:
        """dQ/dtheta in J/rad as a scalar function of theta in rad."""
        q = self.heat_release if self.firing else 0.0
        a, m = self.wiebe_a, self.wiebe_m
        t0 = math.radians(360.0 + self.start_of_combustion_deg)
        dt = math.radians(self.combustion_duration_deg)
        y_evo = (math.radians(self.evo_deg) - t0) / dt
        qn = q / -math.expm1(-a * y_evo ** (m + 1.0))
        k = qn * a * (m + 1.0) / dt

        def rate(theta: float) -> float:
            y = (theta - t0) / dt
            if y <= 0.0 or k == 0.0:
                return 0.0
            return k * y**m * math.exp(-a * y ** (m + 1.0))

        return rate

    def _build_table(self) -> GasPressureTable:
        n = self.n_grid
        deg = np.arange(n) * (CYCLE_DEG / n)
        p = np.empty(n)
        area, r, l = self.piston_area, self.crank_radius, self.rod_length
        v_c = self.clearance_volume
        g = self.polytropic_exponent
        dq = self._heat_release_rate()

        def rhs(theta: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
            s, c = math.sin(theta), math.cos(theta)
            root = math.sqrt(l * l - (r * s) ** 2)
            v = v_c + area * (r + l - r * c - root)
            dv = area * (r * s + r * r * s * c / root)
            return np.array([((g - 1.0) * dq(theta) - g * y[0] * dv) / v])

        t_ivc, t_evo = math.radians(self.ivc_deg), math.radians(self.evo_deg)
        closed = (deg >= self.ivc_deg) & (deg <= self.evo_deg)
        sol = solve_ivp(
            rhs,
            (t_ivc, t_evo),
            [self.intake_pressure],
            method="DOP853",
            dense_output=True,
            rtol=1e-11,
            atol=1e-9 * self.intake_pressure,
            max_step=math.radians(0.5),
        )
        if not sol.success:  # pragma: no cover - DOP853 on a smooth scalar ODE
            raise RuntimeError(f"closed-cycle integration failed: {sol.message}")
        p[closed] = sol.sol(np.deg2rad(deg[closed]))[0]
        p_evo = float(sol.y[0, -1])
        s_evo = float(rhs(t_evo, np.array([p_evo]))[0])  # Pa/rad
        s_ivc = float(rhs(t_ivc, np.array([self.intake_pressure]))[0])  # Pa/rad

        # Gas exchange on the cumulative angle phi in [evo, ivc + 720) deg.
        phi = np.where(deg < self.ivc_deg, deg + CYCLE_DEG, deg)[~closed]
        p_ex, p_in = self.exhaust_pressure, self.intake_pressure
        po = np.full(phi.shape, p_ex)
        # Blowdown: from the EVO state (value and slope) to the exhaust level.
        b = phi < self.evo_deg + self.blowdown_deg
        u = (phi[b] - self.evo_deg) / self.blowdown_deg
        s = _smootherstep(u)
        po[b] = (1.0 - s) * (p_evo + s_evo * np.deg2rad(phi[b] - self.evo_deg)) + s * p_ex
        # Exhaust -> intake ramp centred on gas-exchange TDC (720 deg).
        half = self.overlap_deg / 2
        o = phi >= CYCLE_DEG - half
        po[o] = p_ex + (p_in - p_ex) * _smootherstep(
            (phi[o] - (CYCLE_DEG - half)) / self.overlap_deg
        )
        # Blend from the flat intake level onto the compression slope at IVC.
        ivc = CYCLE_DEG + self.ivc_deg
        i = phi >= ivc - _IVC_BLEND_DEG
        po[i] = p_in + _smootherstep((phi[i] - (ivc - _IVC_BLEND_DEG)) / _IVC_BLEND_DEG) * (
            s_ivc * np.deg2rad(phi[i] - ivc)
        )
        p[~closed] = po
        bad = np.flatnonzero(~(p > 0.0))
        if bad.size:
            raise ParameterError(
                f"these parameters give a non-positive pressure {p[bad[0]]} Pa at "
                f"{deg[bad[0]]} deg; check intake_pressure, exhaust_pressure, evo_deg "
                f"and blowdown_deg"
            )
        return GasPressureTable(deg, p)

    # -- evaluation -----------------------------------------------------

    @property
    def table(self) -> GasPressureTable:
        """The stored trace as a :class:`GasPressureTable` (``n_grid`` nodes)."""
        return self._table

    def __call__(self, theta: ArrayLike) -> float | NDArray[np.float64]:
        """Absolute cylinder pressure.

        Parameters
        ----------
        theta : float or array_like, any shape
            Crank angle in rad (cumulative; period ``4*pi``).

        Returns
        -------
        float or ndarray, same shape as `theta`
            Absolute pressure in Pa (a float for scalar input).
        """
        return self._table(theta)

    def derivative(self, theta: ArrayLike) -> float | NDArray[np.float64]:
        """Derivative dp/dtheta of the stored table's interpolant.

        Parameters
        ----------
        theta : float or array_like, any shape
            Crank angle in rad (cumulative; period ``4*pi``).

        Returns
        -------
        float or ndarray, same shape as `theta`
            dp/dtheta in Pa/rad (a float for scalar input).
        """
        return self._table.derivative(theta)

    def peak(self) -> tuple[float, float]:
        """Peak cylinder pressure.

        Returns
        -------
        theta_peak : float
            Crank angle of the maximum in rad, in ``[0, 4*pi)``.
        p_peak : float
            Peak absolute pressure in Pa.
        """
        return self._table.peak()
