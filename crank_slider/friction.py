"""Engine friction model of Rezeka and Henein (SAE 840179).

The terms are those of Table 1 of Kfoury, Chalhoub, Henein and Bryzik,
J. Sound Vib. 291 (2006), who use the instantaneous friction model of
Rezeka and Henein (SAE paper 840179) for a single-cylinder engine:

========================  ==================================================
ring boundary-mixed       ``F_rm = 0.252 pi D n_crg w_crg (P + P_e)
                          (1 - sin(theta))``, only for
                          ``270 deg <= theta mod 720 deg <= 450 deg``
ring viscous              ``F_rv = 23.0 [mu V_p w_crg (P + P_e)]^(1/2)
                          (1.4 n_crg) D``
piston skirt              ``F_sk = mu V_p D L_skirt / h``
valve train               ``F_vt = 0.26 n_valve SL / sqrt(theta_dot)``
auxiliaries and unloaded  ``T_a = 9.6 mu theta_dot``
bearings
loaded bearings           ``T_lb = 0.5 (pi/4) D^2 P |cos(theta)| (d1/2)
                          / sqrt(theta_dot)``
========================  ==================================================

``theta`` is the crank angle, zero at the gas-exchange top dead centre
(TDC) and ``4 pi`` periodic; firing TDC is at ``theta = 2 pi`` (360 deg).

Units
-----
The paper does not state the units in which the constants of Table 1 are
to be read. This module reads all of them in plain SI: N, m, Pa, Pa s,
m/s and rad/s, and returns forces in N and torques in N m. A dimensional
check shows what this means:

* ``F_rm``, ``F_rv`` and ``F_sk`` are dimensionally consistent with
  dimensionless constants (``[mu V_p w (P + P_e)]^(1/2)`` is in N/m), so
  reading them in SI changes nothing but the values of the fitted
  constants, which were fitted on a particular engine.
* ``F_vt`` and ``T_lb`` divide by ``sqrt(theta_dot)``, so their constants
  0.26 and 0.5 carry units of s^(-1/2); ``T_a`` is a torque proportional
  to a viscosity times a speed, so 9.6 carries units of m^3. These three
  values depend on the unit system in which they were fitted (rad/s
  versus rev/min, for instance, changes ``1/sqrt(theta_dot)`` by a factor
  ``sqrt(30/pi) = 3.09``), and the paper does not say which one it was.

That is why every term is multiplied by the single dimensionless
calibration factor :attr:`FrictionParameters.scale`, which the user of
the package sets from a measured or published friction mean effective
pressure with :func:`calibrate_scale`.

Sign conventions
----------------
``+I`` is the cylinder axis pointing from the crankshaft towards the
cylinder head; ``x_p`` is the piston position along ``+I`` and
``V_p = dx_p/dt``. ``+K`` is the crankshaft axis, so that ``theta_dot``
is the crank speed about ``+K``. Every piston force is along ``+I`` and
opposes ``V_p``; every torque is about ``+K`` and opposes ``theta_dot``.

Smoothing
---------
To make the model usable inside an ODE integrator, the non-smooth parts
of Table 1 are replaced by smooth functions whose widths are fields of
:class:`FrictionParameters`: the switch-on and switch-off of ``F_rm`` at
270 and 450 deg (:func:`smooth_window`), ``sign(V_p)`` and ``|V_p|``
(:func:`smooth_sign`, :func:`smooth_abs`), ``sign(theta_dot)`` and
``1/sqrt(theta_dot)`` (:func:`smooth_sign`, :func:`inv_sqrt_speed`) and
``|cos(theta)|`` (:func:`smooth_abs`). Away from the switching points the
smooth functions approach the exact ones exponentially fast, so that the
formulas above are reproduced to far better than 1e-9 relative.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import check_in_range, show_value
from ._scalars import as_scalar
from .errors import ParameterError

__all__ = [
    "FrictionComponents",
    "FrictionParameters",
    "calibrate_scale",
    "crank_torques",
    "fmep",
    "friction_components",
    "inv_sqrt_speed",
    "smooth_abs",
    "smooth_sign",
    "smooth_window",
    "total_torque",
]

_FOUR_PI = 4.0 * math.pi
_RING_WINDOW_START = math.radians(270.0)  # rad, start of the F_rm window
_RING_WINDOW_END = math.radians(450.0)  # rad, end of the F_rm window
# Centre and half length of the F_rm window, as smooth_window computes them.
_RING_WINDOW_CENTRE = 0.5 * (_RING_WINDOW_START + _RING_WINDOW_END)
_RING_WINDOW_HALF = 0.5 * (_RING_WINDOW_END - _RING_WINDOW_START)

# The smoothing and friction formulas below are written once, as "kernels"
# that take the namespace `xp` of the elementary functions they use:
# _ARRAY_MATH (numpy) for arrays, or _SCALAR_MATH (the `math` module, and
# builtins that do what np.maximum and np.round do on one finite float) for
# the fast path of friction_components on scalars. The arithmetic is the
# same sequence of IEEE double operations in both cases, so the two paths
# can differ only by the rounding of the elementary functions: sin, cos and
# sqrt agree exactly, but numpy's SIMD tanh and exp may differ from libm's
# by an ulp. That is harmless where they multiply (1e-16 relative), but not
# in the steps of smooth_window, 0.5 (1 + tanh(x)): outside the window
# tanh(x) is near -1, the sum cancels, and a one-ulp difference (1.1e-16)
# would be a large relative difference of F_rm, up to 1e-16 of its scale
# (1e-12 N) absolute. So both paths use numpy's tanh there (``step_tanh``;
# numpy gives the same result for a Python float as for an array element).
_ARRAY_MATH = SimpleNamespace(
    tanh=np.tanh,
    exp=np.exp,
    sqrt=np.sqrt,
    sin=np.sin,
    cos=np.cos,
    maximum=np.maximum,
    round=np.round,
    step_tanh=np.tanh,
)


def _np_tanh_float(x: float) -> float:
    return float(np.tanh(x))


def _float_maximum(a: float, b: float) -> float:
    """np.maximum on two finite floats: np.maximum(-0.0, 0.0) is +0.0 (builtin
    max would keep -0.0). Also the compiled kernels' maximum."""
    return b if a <= b else a


_SCALAR_MATH = SimpleNamespace(
    tanh=math.tanh,
    exp=math.exp,
    sqrt=math.sqrt,
    sin=math.sin,
    cos=math.cos,
    maximum=_float_maximum,
    # Half to even, as np.round; an int, exact in the product with 4 pi.
    round=round,
    step_tanh=_np_tanh_float,
)

FloatOrArray = float | NDArray[np.float64]


def _as_output(value: NDArray[np.float64]) -> FloatOrArray:
    """Return a Python float for a 0-d array, otherwise the array itself."""
    if np.ndim(value) == 0:
        return float(value)
    return value


def _require_positive_eps(eps: float, name: str) -> float:
    eps = float(eps)
    if not (math.isfinite(eps) and eps > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {eps!r}")
    return eps


# --------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------


# Plausible range of each constant: (low, high, unit, low excluded, high
# excluded). Physical ones span small to large engines and cold to hot oil;
# the numerical smoothing widths must stay small against what they smooth.
FRICTION_RANGES: dict[str, tuple[float, float, str, bool, bool]] = {
    "n_compression_rings": (0, 6, "-", False, False),
    "ring_width": (0.3e-3, 6e-3, "m", False, False),
    "ring_elastic_pressure": (0.0, 2e6, "Pa", False, False),
    "oil_viscosity": (5e-4, 2.0, "Pa s", False, False),
    "skirt_length": (5e-3, 0.3, "m", False, False),
    "skirt_clearance": (2e-6, 5e-4, "m", False, False),
    "n_valves": (0, 8, "-", False, False),
    "valve_spring_load": (0.0, 5000.0, "N", False, False),
    "window_width_deg": (0.0, 90.0, "deg", True, True),
    "piston_speed_eps": (1e-5, 5.0, "m/s", False, False),
    "crank_speed_eps": (1e-4, 50.0, "rad/s", False, False),
    "bearing_cos_eps": (1e-5, 0.5, "-", False, False),
    "scale": (0.0, 20.0, "-", False, False),
}
_COUNTS = ("n_compression_rings", "n_valves")


@dataclass(frozen=True)
class FrictionParameters:
    """Friction-specific constants of the Rezeka-Henein model.

    Engine geometry (bore, journal diameter, crank radius, rod length) is
    not part of this class: it is passed to the functions as arguments.
    All values are in SI units; the defaults are typical literature values
    for a small (about 86 mm bore) automotive engine, not measured values
    of a particular engine. See the module docstring for why the constants
    of Table 1 are read in SI and why :attr:`scale` exists.

    Parameters
    ----------
    n_compression_rings : int
        Number of compression rings ``n_crg`` [-], >= 0.
    ring_width : float
        Axial width of one compression ring ``w_crg`` [m], > 0.
    ring_elastic_pressure : float
        Elastic (installed tension) pressure of the ring on the liner
        ``P_e`` [Pa], >= 0.
    oil_viscosity : float
        Dynamic viscosity of the lubricating oil ``mu`` [Pa s], > 0.
    skirt_length : float
        Piston skirt length ``L_skirt`` [m], > 0.
    skirt_clearance : float
        Oil-film clearance between skirt and liner ``h`` [m], > 0.
    n_valves : int
        Number of valves ``n_valve`` [-], >= 0.
    valve_spring_load : float
        Valve spring load ``SL`` [N], >= 0.
    window_width_deg : float
        Width [deg of crank angle], > 0, of each smooth step used at the
        270 and 450 deg edges of the ring boundary-friction window; see
        :func:`smooth_window` for the definition of the width.
    piston_speed_eps : float
        Smoothing width [m/s], > 0, of ``sign(V_p)`` and ``|V_p|`` near
        piston reversal.
    crank_speed_eps : float
        Smoothing width [rad/s], > 0, of ``sign(theta_dot)`` and
        ``1/sqrt(|theta_dot|)`` near zero crank speed.
    bearing_cos_eps : float
        Smoothing width [-], > 0, of ``|cos(theta)|`` in the loaded-bearing
        torque (in units of ``cos``, i.e. about radians of crank angle
        near ``cos(theta) = 0``).
    scale : float
        Dimensionless calibration factor [-], >= 0, multiplying every term.

    Notes
    -----
    Plausible ranges (:data:`FRICTION_RANGES`), refused outside with a
    one-line :class:`ParameterError` naming the field and the range:
    n_compression_rings 0-6, ring_width 0.3-6 mm, ring_elastic_pressure
    0-2 MPa, oil_viscosity 0.5 mPa s - 2 Pa s, skirt_length 5-300 mm,
    skirt_clearance 2-500 um, n_valves 0-8, valve_spring_load 0-5000 N,
    window_width_deg (0, 90) deg, piston_speed_eps 1e-5 - 5 m/s,
    crank_speed_eps 1e-4 - 50 rad/s, bearing_cos_eps 1e-5 - 0.5, scale 0-20.
    Text where a number is due (``scale = "2"``) is refused, not converted.

    Raises
    ------
    ParameterError
        (a ValueError, as for :class:`~crank_slider.EngineParameters`) if a
        field is not finite, a count is not an integer >= 0, or a value is
        outside its allowed range; the message names the field, its unit and
        the allowed range.
    """

    # [-] two compression rings (plus an oil-control ring, which Table 1
    # does not model separately) is the usual automotive piston pack.
    n_compression_rings: int = 2
    # [m] typical value: automotive compression rings are 1.0-2.0 mm wide,
    # older and diesel designs up to 2.5 mm.
    ring_width: float = 2.0e-3
    # [Pa] typical value: compression-ring elastic (tangential-tension)
    # pressure on the liner is 0.1-0.3 MPa.
    ring_elastic_pressure: float = 0.2e6
    # [Pa s] typical value for SAE 10W-30 near 100 C: SAE J300 grade 30 is
    # 9.3-12.5 mm^2/s at 100 C, times ~840 kg/m^3 gives 8-10 mPa s.
    oil_viscosity: float = 0.01
    # [m] typical value: skirt length about 0.45-0.5 D for an 86 mm bore.
    skirt_length: float = 0.040
    # [m] typical value: skirt oil-film clearance is 10-30 micrometres.
    skirt_clearance: float = 20.0e-6
    # [-] two valves (one intake, one exhaust) per cylinder.
    n_valves: int = 2
    # [N] typical value: automotive valve-spring loads are 200-400 N
    # between seated and full lift.
    valve_spring_load: float = 300.0
    # [deg] numerical choice of this module (not from the paper): narrow
    # against the 180 deg window, wide against a 0.1 deg integration step.
    window_width_deg: float = 2.0
    # [m/s] numerical choice: at 150 rad/s with r = 34 mm, r/l = 0.3375,
    # |V_p| exceeds 0.05 m/s beyond 0.4 deg (TDC) to 0.9 deg (BDC) of a
    # reversal.
    piston_speed_eps: float = 0.05
    # [rad/s] numerical choice: far below any running speed (idle is about
    # 70 rad/s), matters only at start-up and stop.
    crank_speed_eps: float = 1.0
    # [-] numerical choice: rounds |cos(theta)| over about 0.6 deg of crank
    # angle around 90 and 270 deg.
    bearing_cos_eps: float = 1.0e-2
    # [-] calibration factor, 1.0 = Table 1 read in SI (see module docs).
    scale: float = 1.0

    def __post_init__(self) -> None:
        for name, (lo, hi, unit, lo_open, hi_open) in FRICTION_RANGES.items():
            value = getattr(self, name)
            if name in _COUNTS:
                if isinstance(value, bool) or not isinstance(value, int | np.integer) or not (
                        lo <= value <= hi):
                    raise ParameterError(f"{name} [{unit}] must be an integer in [{lo}, {hi}], "
                                         f"got {show_value(value)}")
                object.__setattr__(self, name, int(value))
                continue
            check_in_range(f"{name} [{unit}]", value, lo, hi, lo_open=lo_open,
                           hi_open=hi_open)
            if isinstance(value, np.floating):
                continue  # kept as given (the fast path reads them as floats)
            object.__setattr__(self, name, float(value))
        # The validated fields as Python floats (or None), for the scalar fast
        # path of friction_components (not a field: not compared, not in repr).
        object.__setattr__(self, "_scalar", _float_fields(self))

    def replace(self, **changes: object) -> FrictionParameters:
        """Return a copy with the given fields changed (and re-validated).

        Parameters
        ----------
        **changes
            Field names and their new values, as for
            :func:`dataclasses.replace`.

        Returns
        -------
        FrictionParameters
            The new, validated parameter set.
        """
        return dataclasses.replace(self, **changes)


def _float_fields(params: FrictionParameters) -> SimpleNamespace | None:
    """The fields of `params` as Python floats, under their names, for the scalar path.

    None (the scalar path is then not used) if a field is a numpy float other
    than float64: numpy's promotion rules make the array path compute some
    products of such a field in its own precision (``-9.6 * mu`` is a
    float32 for a float32 ``mu``), which the scalar path would not reproduce.
    Python and numpy ints and float64 values are the same numbers as floats.
    """
    values = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    if any(isinstance(v, np.floating) and type(v) is not np.float64 for v in values.values()):
        return None
    return SimpleNamespace(**{name: float(v) for name, v in values.items()})


# --------------------------------------------------------------------------
# Smooth helpers
# --------------------------------------------------------------------------


def smooth_sign(x: ArrayLike, eps: float) -> FloatOrArray:
    """Smooth sign function ``tanh(x / eps)``.

    Parameters
    ----------
    x : float or array_like
        Argument, any shape, any unit.
    eps : float
        Smoothing width, same unit as `x`, > 0.

    Returns
    -------
    float or ndarray
        ``tanh(x / eps)``, same shape as `x`: odd, in (-1, 1), 0 at 0, and
        within ``2 exp(-2 |x| / eps)`` of ``sign(x)``.
    """
    eps = _require_positive_eps(eps, "eps")
    return _as_output(np.tanh(np.asarray(x, dtype=float) / eps))


def smooth_abs(x: ArrayLike, eps: float) -> FloatOrArray:
    """Smooth absolute value ``x tanh(x / eps)``.

    This form (rather than ``sqrt(x^2 + eps^2) - eps``) is chosen because it
    is exactly 0 at 0, even, never larger than ``|x|``, and converges to
    ``|x|`` exponentially (``|x| - x tanh(x/eps) <= 2 |x| exp(-2|x|/eps)``)
    instead of leaving a constant offset of order `eps`.

    Parameters
    ----------
    x : float or array_like
        Argument, any shape, any unit.
    eps : float
        Smoothing width, same unit as `x`, > 0.

    Returns
    -------
    float or ndarray
        ``x tanh(x / eps)``, same shape and unit as `x`; behaves as
        ``x^2 / eps`` near 0.
    """
    eps = _require_positive_eps(eps, "eps")
    x = np.asarray(x, dtype=float)
    return _as_output(x * np.tanh(x / eps))


def _step(z: Any, width: float, xp: Any = _ARRAY_MATH) -> Any:
    """Logistic step ``1 / (1 + exp(-4 z / width))`` written with tanh."""
    return 0.5 * (1.0 + xp.step_tanh(2.0 * z / width))


def _window(theta: Any, centre: float, half: float, width: float, xp: Any = _ARRAY_MATH) -> Any:
    """Kernel of :func:`smooth_window` (no checks, no output conversion)."""
    u = theta - centre
    u = u - _FOUR_PI * xp.round(u / _FOUR_PI)
    return _step(u + half, width, xp) * _step(half - u, width, xp)


def _inv_sqrt_speed(x: Any, eps: float, xp: Any = _ARRAY_MATH) -> Any:
    """Kernel of :func:`inv_sqrt_speed` (no checks, no output conversion)."""
    u = x / eps
    s = x * xp.tanh(u) + eps * xp.exp(-(u * u))
    return 1.0 / xp.sqrt(s)


def smooth_window(theta: ArrayLike, start: float, end: float, width: float) -> FloatOrArray:
    """Smooth, ``4 pi`` periodic indicator of ``start <= theta mod 4 pi <= end``.

    The window is the product of a rising logistic step at `start` and a
    falling one at `end`. Each step ``1 / (1 + exp(-4 z / width))`` has its
    largest slope, ``1 / width``, at the edge, so `width` is the length of
    a linear ramp with the same largest slope (the 10 % - 90 % rise takes
    ``1.1 width``); at ``width`` from an edge the step is 0.018 or 0.982 and
    at ``5 width`` it is within ``2.1e-9`` of 0 or 1. The angle is reduced
    to ``(-2 pi, 2 pi]`` about the window centre before the steps are
    applied, which makes the result periodic; the reduction jumps half a
    cycle away from the centre, where the window is below
    ``exp(-4 (2 pi - (end - start)/2) / width)``.

    Parameters
    ----------
    theta : float or array_like
        Crank angle [rad], any shape.
    start, end : float
        Window edges [rad], ``start < end < start + 4 pi``.
    width : float
        Width of each step [rad], > 0.

    Returns
    -------
    float or ndarray
        Window value in [0, 1], same shape as `theta`: about 1 inside the
        window, 0.5 at its edges and about 0 outside.
    """
    width = _require_positive_eps(width, "width")
    start = float(start)
    end = float(end)
    if not (math.isfinite(start) and math.isfinite(end)):
        raise ValueError(f"start and end must be finite, got {start}, {end}")
    if not (start < end < start + _FOUR_PI):
        raise ValueError(f"need start < end < start + 4 pi, got start={start}, end={end}")
    centre = 0.5 * (start + end)
    half = 0.5 * (end - start)
    return _as_output(_window(np.asarray(theta, dtype=float), centre, half, width))


def inv_sqrt_speed(theta_dot: ArrayLike, eps: float) -> FloatOrArray:
    """Smooth, bounded version of ``1 / sqrt(|theta_dot|)``.

    Computed as ``1 / sqrt(s(theta_dot))`` with
    ``s(x) = x tanh(x/eps) + eps exp(-(x/eps)^2)``: ``s`` is smooth, even
    and ``>= eps`` (its minimum, at ``x = 0``), so the result is at most
    ``1 / sqrt(eps)``, attained at ``theta_dot = 0``. For
    ``|theta_dot| >= 15 eps`` it equals ``1/sqrt(|theta_dot|)`` to better
    than 1e-12 relative.

    Parameters
    ----------
    theta_dot : float or array_like
        Crank speed [rad/s], any shape.
    eps : float
        Smoothing width [rad/s], > 0.

    Returns
    -------
    float or ndarray
        Value in (0, 1/sqrt(eps)] [(rad/s)^(-1/2)], same shape as
        `theta_dot`.
    """
    eps = _require_positive_eps(eps, "eps")
    return _as_output(_inv_sqrt_speed(np.asarray(theta_dot, dtype=float), eps))


# --------------------------------------------------------------------------
# Friction terms
# --------------------------------------------------------------------------


class FrictionComponents(NamedTuple):
    """The six terms of Table 1, each with its sign.

    Fields returned by :func:`friction_components`:

    Attributes
    ----------
    ring_boundary : float or ndarray
        Ring boundary-mixed friction force ``F_rm`` on the piston [N]
        along ``+I``.
    ring_viscous : float or ndarray
        Ring viscous friction force ``F_rv`` on the piston [N] along ``+I``.
    skirt : float or ndarray
        Skirt viscous friction force ``F_sk`` on the piston [N] along
        ``+I``.
    valve_train : float or ndarray
        Valve-train friction torque on the crankshaft [N m] about ``+K``.
    auxiliaries : float or ndarray
        Auxiliaries and unloaded-bearings torque ``T_a`` [N m] about ``+K``.
    loaded_bearings : float or ndarray
        Loaded-bearings torque ``T_lb`` [N m] about ``+K``.

    Notes
    -----
    The three forces oppose the piston velocity (negative when
    ``V_p > 0``); the three torques oppose the crank speed (negative when
    ``theta_dot > 0``).

    Table 1 gives the valve-train friction as a force ``F_vt``. Here it
    is applied as a torque at the crank gear, where the valve train takes
    its drive, with the lever ``(2/pi) r`` (``r`` the crank radius):
    ``T_vt = -(2/pi) r F_vt sign(theta_dot)``. The lever is exactly the
    ratio of mean piston speed to crank speed: for a rigid in-line crank
    slider with rod length ``l > r``, ``x_p`` falls monotonically from
    ``l + r`` to ``l - r`` and back in each revolution, so the piston
    travels exactly ``4 r`` per revolution and, at constant crank speed,
    ``mean |V_p| = 4 r / (2 pi / theta_dot) = (2/pi) r theta_dot`` for any
    ``l / r`` (not only to first order). Hence, at constant speed,
    ``T_vt`` dissipates the same power ``F_vt mean|V_p|`` as the force
    ``F_vt`` acting against the piston at the mean piston speed, and gives
    the same friction mean effective pressure, without the spurious
    cyclic variation that a force tied to the piston motion would add.

    :func:`crank_torques` returns the same tuple type with all six fields
    converted to torques on the crank rotation [N m].
    """

    ring_boundary: FloatOrArray
    ring_viscous: FloatOrArray
    skirt: FloatOrArray
    valve_train: FloatOrArray
    auxiliaries: FloatOrArray
    loaded_bearings: FloatOrArray


def _positive_geometry(value: ArrayLike, name: str) -> NDArray[np.float64]:
    array = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(array) & (array > 0.0)):
        raise ValueError(f"{name} [m] must be finite and > 0, got {value!r}")
    return array


def _friction_terms(
    p: Any, d: Any, d1: Any, r: Any, th: Any, w: Any, v: Any, pr: Any, xp: Any
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """The six terms before ``scale``: the formulas of :func:`friction_components`.

    Written once for both paths: `xp` is ``_ARRAY_MATH`` (float64 arrays,
    `p` the parameters) or ``_SCALAR_MATH`` (Python floats, `p` the
    parameters' float fields).
    """
    s_v = xp.tanh(v / p.piston_speed_eps)
    a_v = v * s_v  # smooth_abs(v, piston_speed_eps)
    s_w = xp.tanh(w / p.crank_speed_eps)
    g = _inv_sqrt_speed(w, float(p.crank_speed_eps), xp)  # inv_sqrt_speed(w, crank_speed_eps)
    ring_pressure = xp.maximum(pr + p.ring_elastic_pressure, 0.0)
    window = _window(  # smooth_window(th, 270 deg, 450 deg, window width)
        th, _RING_WINDOW_CENTRE, _RING_WINDOW_HALF, math.radians(p.window_width_deg), xp
    )
    n_r = float(p.n_compression_rings)
    w_r = p.ring_width
    mu = p.oil_viscosity

    f_rm = -s_v * 0.252 * math.pi * d * n_r * w_r * ring_pressure * (1.0 - xp.sin(th)) * window
    f_rv = -s_v * 23.0 * xp.sqrt(mu * a_v * w_r * ring_pressure) * (1.4 * n_r) * d
    f_sk = -mu * v * d * p.skirt_length / p.skirt_clearance
    t_vt = -s_w * 0.26 * float(p.n_valves) * p.valve_spring_load * g * (2.0 / math.pi) * r
    t_a = -9.6 * mu * w
    cos_th = xp.cos(th)
    cos_abs = cos_th * xp.tanh(cos_th / p.bearing_cos_eps)  # smooth_abs(cos, bearing_cos_eps)
    t_lb = -s_w * 0.5 * (math.pi / 4.0) * d * d * xp.maximum(pr, 0.0) * cos_abs * (0.5 * d1) * g
    return f_rm, f_rv, f_sk, t_vt, t_a, t_lb


def friction_components(
    params: FrictionParameters,
    *,
    bore: ArrayLike,
    journal_diameter: ArrayLike,
    crank_radius: ArrayLike,
    theta: ArrayLike,
    theta_dot: ArrayLike,
    piston_velocity: ArrayLike,
    pressure: ArrayLike,
) -> FrictionComponents:
    """Evaluate every friction term of Table 1 with its sign.

    Parameters
    ----------
    params : FrictionParameters
        Friction constants, smoothing widths and calibration scale.
    bore : float or array_like
        Cylinder bore ``D`` [m], > 0.
    journal_diameter : float or array_like
        Loaded journal-bearing diameter ``d1`` [m], > 0.
    crank_radius : float or array_like
        Crank radius ``r`` [m], > 0 (lever of the valve-train torque).
    theta : float or array_like
        Crank angle [rad], 0 at gas-exchange TDC, firing TDC at ``2 pi``;
        any real value (the model is ``4 pi`` periodic).
    theta_dot : float or array_like
        Crank speed about ``+K`` [rad/s].
    piston_velocity : float or array_like
        Piston velocity ``V_p = dx_p/dt`` along ``+I`` [m/s].
    pressure : float or array_like
        Gas pressure ``P`` of Table 1 [Pa]; the caller passes the pressure
        difference across the piston (cylinder minus crankcase).

    Returns
    -------
    FrictionComponents
        Forces [N] and torques [N m], each of the broadcast shape of all
        the arguments; Python floats if all arguments are scalars.

    Notes
    -----
    All arguments broadcast together. The implementation, before the
    common factor ``params.scale``, is (``s_v = smooth_sign(V_p)``,
    ``a_v = smooth_abs(V_p)`` with width ``piston_speed_eps``;
    ``s_w = smooth_sign(theta_dot)`` and ``g = inv_sqrt_speed(theta_dot)``
    with width ``crank_speed_eps``; ``W`` the :func:`smooth_window` over
    [270, 450] deg; ``Pp = max(P + P_e, 0)``):

    * ``F_rm = -s_v 0.252 pi D n_crg w_crg Pp (1 - sin theta) W``
    * ``F_rv = -s_v 23.0 sqrt(mu a_v w_crg Pp) 1.4 n_crg D``
    * ``F_sk = -mu V_p D L_skirt / h`` (already smooth and odd in ``V_p``,
      so no smoothing is applied)
    * ``T_vt = -s_w 0.26 n_valve SL g (2/pi) r`` (see
      :class:`FrictionComponents` for the lever)
    * ``T_a = -9.6 mu theta_dot`` (already smooth and odd)
    * ``T_lb = -s_w 0.5 (pi/4) D^2 max(P, 0) |cos theta|_s (d1/2) g``
      with ``|cos theta|_s = smooth_abs(cos theta, bearing_cos_eps)``.
      ``P`` is clipped at 0 because Table 1 is written for the absolute
      cylinder pressure, which is never negative, and the clip keeps the
      term dissipative for sub-crankcase pressure differences.

    Clipping ``P + P_e`` at zero only acts for pressure differences below
    ``-P_e``, which a running engine does not reach.

    If every argument is a real scalar (Python or numpy number, or 0-d
    array) and all are finite, the terms are evaluated with the `math`
    module on Python floats, more than 10 times faster than with numpy;
    the formulas are the same code (the results can differ from those for
    1-element arrays by the rounding of numpy's tanh and exp, about
    1e-16 relative). Other inputs (arrays, or a non-finite value or bad
    geometry, whose error is raised as for arrays) take the numpy path.
    """
    p = params
    if (
        type(theta) is float
        and type(theta_dot) is float
        and type(piston_velocity) is float
        and type(pressure) is float
        and type(bore) is float
        and type(journal_diameter) is float
        and type(crank_radius) is float
    ):
        fast = _scalar_components(
            p, bore, journal_diameter, crank_radius, theta, theta_dot, piston_velocity, pressure
        )
    else:
        args = [
            as_scalar(a)
            for a in (
                bore,
                journal_diameter,
                crank_radius,
                theta,
                theta_dot,
                piston_velocity,
                pressure,
            )
        ]
        fast = None if None in args else _scalar_components(p, *args)  # type: ignore[arg-type]
    if fast is not None:
        return fast
    return _array_components(
        p, bore, journal_diameter, crank_radius, theta, theta_dot, piston_velocity, pressure
    )


def _array_components(
    p: FrictionParameters,
    bore: ArrayLike,
    journal_diameter: ArrayLike,
    crank_radius: ArrayLike,
    theta: ArrayLike,
    theta_dot: ArrayLike,
    piston_velocity: ArrayLike,
    pressure: ArrayLike,
) -> FrictionComponents:
    """The numpy path of :func:`friction_components` (any shapes, all checks)."""
    d = _positive_geometry(bore, "bore")
    d1 = _positive_geometry(journal_diameter, "journal_diameter")
    r = _positive_geometry(crank_radius, "crank_radius")
    th = np.asarray(theta, dtype=float)
    w = np.asarray(theta_dot, dtype=float)
    v = np.asarray(piston_velocity, dtype=float)
    pr = np.asarray(pressure, dtype=float)
    shape = np.broadcast_shapes(d.shape, d1.shape, r.shape, th.shape, w.shape, v.shape, pr.shape)

    f_rm, f_rv, f_sk, t_vt, t_a, t_lb = _friction_terms(p, d, d1, r, th, w, v, pr, _ARRAY_MATH)

    def finish(term: NDArray[np.float64]) -> FloatOrArray:
        out = np.broadcast_to(p.scale * term, shape)
        return float(out) if out.ndim == 0 else np.array(out)

    return FrictionComponents(
        ring_boundary=finish(f_rm),
        ring_viscous=finish(f_rv),
        skirt=finish(f_sk),
        valve_train=finish(t_vt),
        auxiliaries=finish(t_a),
        loaded_bearings=finish(t_lb),
    )


def _scalar_components(
    params: FrictionParameters,
    d: float,
    d1: float,
    r: float,
    th: float,
    w: float,
    v: float,
    pr: float,
) -> FrictionComponents | None:
    """Fast path of :func:`friction_components` for Python floats.

    Returns None (the caller then takes the numpy path, which raises the
    geometry errors and handles non-finite values) unless the geometry is
    finite and > 0 and the state is finite.
    """
    # A sum of finite floats is finite unless it overflows, and then the
    # numpy path just does the same computation more slowly.
    if not (d > 0.0 and d1 > 0.0 and r > 0.0 and math.isfinite(d + d1 + r + th + w + v + pr)):
        return None
    c = getattr(params, "_scalar", None)  # set by FrictionParameters.__post_init__
    if c is None:
        return None
    f_rm, f_rv, f_sk, t_vt, t_a, t_lb = _friction_terms(c, d, d1, r, th, w, v, pr, _SCALAR_MATH)
    k = c.scale
    return FrictionComponents(k * f_rm, k * f_rv, k * f_sk, k * t_vt, k * t_a, k * t_lb)


def crank_torques(components: FrictionComponents, dxp_dtheta: ArrayLike) -> FrictionComponents:
    """Map the piston forces to torques on the crank rotation.

    Parameters
    ----------
    components : FrictionComponents
        Output of :func:`friction_components` (forces [N], torques [N m]).
    dxp_dtheta : float or array_like
        Derivative of the piston position along ``+I`` with respect to the
        crank angle [m/rad], broadcastable with the components.

    Returns
    -------
    FrictionComponents
        All six terms as torques about ``+K`` [N m]: each force multiplied
        by `dxp_dtheta` (its virtual work is ``F dx_p = F (dx_p/dtheta)
        dtheta``), the three torques unchanged. Floats for scalar inputs.
    """
    lever = np.asarray(dxp_dtheta, dtype=float)
    fields = [np.asarray(value, dtype=float) for value in components]
    shape = np.broadcast_shapes(lever.shape, *(f.shape for f in fields))
    converted = [f * lever for f in fields[:3]] + fields[3:]

    def finish(term: NDArray[np.float64]) -> FloatOrArray:
        out = np.broadcast_to(term, shape)
        return float(out) if out.ndim == 0 else np.array(out)

    return FrictionComponents(*(finish(term) for term in converted))


def total_torque(components: FrictionComponents, dxp_dtheta: ArrayLike) -> FloatOrArray:
    """Total friction torque ``T_f`` on the crank rotation.

    Parameters
    ----------
    components : FrictionComponents
        Output of :func:`friction_components` (forces [N], torques [N m]).
    dxp_dtheta : float or array_like
        Derivative of the piston position along ``+I`` with respect to the
        crank angle [m/rad].

    Returns
    -------
    float or ndarray
        ``T_f`` [N m], the coefficient of ``delta theta`` in the virtual work
        of all friction terms, i.e. the sum of :func:`crank_torques`;
        negative while the engine turns forward (``theta_dot > 0``).
    """
    torques = crank_torques(components, dxp_dtheta)
    total = np.sum(np.stack([np.asarray(t, dtype=float) for t in torques]), axis=0)
    return _as_output(total)


# --------------------------------------------------------------------------
# Friction mean effective pressure
# --------------------------------------------------------------------------


def _check_fmep_geometry(
    bore: float,
    journal_diameter: float,
    crank_radius: float,
    rod_length: float,
    speed: float,
    n: int,
) -> None:
    for name, value in (
        ("bore", bore),
        ("journal_diameter", journal_diameter),
        ("crank_radius", crank_radius),
        ("rod_length", rod_length),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} [m] must be finite and > 0, got {value!r}")
    if not rod_length > crank_radius:
        raise ValueError(
            f"rod_length [m] must be > crank_radius, got {rod_length!r} <= {crank_radius!r}"
        )
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed [rad/s] must be finite and > 0, got {speed!r}")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 16:
        raise ValueError(f"n must be an integer >= 16, got {n!r}")


def fmep(
    params: FrictionParameters,
    *,
    bore: float,
    journal_diameter: float,
    crank_radius: float,
    rod_length: float,
    speed: float,
    pressure_fn: Callable[[NDArray[np.float64]], ArrayLike],
    n: int = 7200,
) -> float:
    """Friction mean effective pressure at constant crank speed.

    The crank turns at the constant `speed` through one 720 deg cycle with
    the rigid crank-slider kinematics ``x_p = r cos theta + sqrt(l^2 - r^2
    sin^2 theta)`` (``x_p`` along ``+I`` from the crank axis), so that
    ``V_p = (dx_p/dtheta) speed`` with the analytic derivative, and

    ``FMEP = -(1 / V_d) integral_0^{4 pi} T_f dtheta``,
    ``V_d = (pi/4) D^2 2 r``,

    where ``T_f`` is :func:`total_torque`. The integral is the rectangle
    (periodic trapezoidal) rule on `n` equally spaced angles, which is
    spectrally accurate for the smooth periodic integrand.

    Parameters
    ----------
    params : FrictionParameters
        Friction constants (``params.scale`` included).
    bore : float
        Cylinder bore ``D`` [m], > 0.
    journal_diameter : float
        Loaded journal-bearing diameter ``d1`` [m], > 0.
    crank_radius : float
        Crank radius ``r`` [m], > 0.
    rod_length : float
        Connecting-rod length ``l`` [m], > `crank_radius`.
    speed : float
        Constant crank speed [rad/s], > 0.
    pressure_fn : callable
        ``pressure_fn(theta) -> pressure``: takes an array of crank angles
        [rad] in [0, 4 pi), shape (n,), and returns the pressure difference
        across the piston [Pa], shape (n,) or broadcastable to it.
    n : int, optional
        Number of integration points over the cycle, >= 16.

    Returns
    -------
    float
        FMEP [Pa]; positive for a dissipative model (proportional to
        ``params.scale``).
    """
    bore = float(bore)
    journal_diameter = float(journal_diameter)
    crank_radius = float(crank_radius)
    rod_length = float(rod_length)
    speed = float(speed)
    _check_fmep_geometry(bore, journal_diameter, crank_radius, rod_length, speed, n)
    r = crank_radius
    theta = np.arange(int(n), dtype=float) * (_FOUR_PI / int(n))
    sin_t = np.sin(theta)
    root = np.sqrt(rod_length**2 - (r * sin_t) ** 2)
    dx_dtheta = -r * sin_t * (1.0 + r * np.cos(theta) / root)
    pressure = np.asarray(pressure_fn(theta), dtype=float)
    try:
        pressure = np.broadcast_to(pressure, theta.shape)
    except ValueError as exc:
        raise ValueError(
            f"pressure_fn must return shape {theta.shape} or a broadcastable "
            f"shape, got {pressure.shape}"
        ) from exc
    components = friction_components(
        params,
        bore=bore,
        journal_diameter=journal_diameter,
        crank_radius=r,
        theta=theta,
        theta_dot=speed,
        piston_velocity=dx_dtheta * speed,
        pressure=pressure,
    )
    torque = np.asarray(total_torque(components, dx_dtheta))
    displacement = 0.25 * math.pi * bore**2 * 2.0 * r
    return float(-torque.sum() * (_FOUR_PI / int(n)) / displacement)


def calibrate_scale(
    params: FrictionParameters,
    target_fmep: float,
    *,
    bore: float,
    journal_diameter: float,
    crank_radius: float,
    rod_length: float,
    speed: float,
    pressure_fn: Callable[[NDArray[np.float64]], ArrayLike],
    n: int = 7200,
) -> float:
    """Calibration factor that makes :func:`fmep` equal a target.

    FMEP is linear in ``params.scale`` (every term is multiplied by it),
    so the factor is ``target_fmep / fmep(params with scale=1)``. Use it
    as ``params.replace(scale=calibrate_scale(...))``.

    Parameters
    ----------
    params : FrictionParameters
        Friction constants; its own ``scale`` is ignored.
    target_fmep : float
        Target friction mean effective pressure [Pa], finite and >= 0.
    bore, journal_diameter, crank_radius, rod_length, speed, pressure_fn, n
        As for :func:`fmep`.

    Returns
    -------
    float
        The scale [-], >= 0.

    Raises
    ------
    ValueError
        If `target_fmep` is negative or not finite, or if the unscaled
        FMEP is not positive.
    """
    target = float(target_fmep)
    if not (math.isfinite(target) and target >= 0.0):
        raise ValueError(f"target_fmep [Pa] must be finite and >= 0, got {target_fmep!r}")
    unit = fmep(
        params.replace(scale=1.0),
        bore=bore,
        journal_diameter=journal_diameter,
        crank_radius=crank_radius,
        rod_length=rod_length,
        speed=speed,
        pressure_fn=pressure_fn,
        n=n,
    )
    if not unit > 0.0:
        raise ValueError(f"unscaled FMEP must be > 0 to calibrate, got {unit!r}")
    return target / unit
