"""Float kernels of the estimation side, each equation written once.

The nominal reduced model (eq. 13) is :func:`nominal_rhs`; everything that
integrates it - :meth:`observer.nominal.NominalModel.rhs`, the continuous
sliding-mode observer (``observer.smo``) and the sampled-data estimators
(``observer.sampled``) - calls this one function. The kernels are plain
Python over arrays and floats, generic in the number of modes m (state
(theta, q_1..q_m, theta_dot, q_1_dot..q_m_dot), n = m + 1 positions), so
that numba compiles them as they are (:func:`compiled`) and CPython runs them
unchanged where numba is missing.

Constant layout ``P`` (float64, from
:meth:`observer.nominal.NominalModel.kernel_constants`):

    P[0] m, P[1] table step h (rad), P[2] table intervals, P[3] piston area (m^2),
    then b (n: 1, Phi_j(pin)), f (n: 1, Phi_j(flywheel)), D^-1 (n:
    1/I_crank, 1/mu_j), k (m: modal stiffness, N m/rad), c (m: modal
    damping, N m s/rad).

``C`` (n_tab, 16): per table interval the cubic coefficients (highest power
first) of J_s (kg m^2), J_s' (kg m^2/rad), the gas lever dx/dphi (m/rad) and
the gravity torque (N m) on the crank throw.
"""

from __future__ import annotations

import math
import os
import types

import numpy as np

from crank_slider import _numba_cache

# observer's kernels call each other across files and call the plant's
# formulas: their disk-cache entries are stamped with both packages' sources
_numba_cache.register_package(os.path.dirname(os.path.abspath(__file__)),
                              os.path.dirname(os.path.abspath(_numba_cache.__file__)))
_import_numba = _numba_cache.import_numba

__all__ = ["nominal_rhs", "throw_force", "compiled", "numba_available", "P_HEADER"]

TWO_PI = 2.0 * math.pi
P_HEADER = 4  # m, h, n_tab, area


def throw_force(p_gas, area, lever, grav, djs, phid):
    """The generalized force on the throw angle phi of eq. 13 but for its inertia
    term -J_s(phi) phi_ddot (N m): the gas force through the lever (p_gas Pa across
    the piston, area m^2, lever dx/dphi m/rad), gravity (N m) and the rod and
    piston's velocity term -J_s'(phi) phi_dot^2 / 2 (djs kg m^2/rad, phid rad/s).
    Floats in the kernels (:func:`nominal_rhs`); numpy arrays broadcast
    (:meth:`observer.nominal.NominalModel.quasi_static_deflection`)."""
    return -p_gas * area * lever + grav - 0.5 * djs * phid * phid


def nominal_rhs(x, p_gas, t_load, P, C, out):
    """out[:] = f(x, p_gas, t_load), the nominal model (eq. 13); returns out.

    x : (2n,) state in rad and rad/s; p_gas : Pa across the piston; t_load :
    N m at the flywheel, positive resisting. ``out`` must not alias ``x``.
    """
    m = int(P[0])
    n = m + 1
    h = P[1]
    n_tab = int(P[2])
    area = P[3]
    ob = P_HEADER
    of = ob + n
    od = of + n
    ok = od + n
    oc = ok + m
    phi = 0.0
    phid = 0.0
    for j in range(n):
        phi += P[ob + j] * x[j]
        phid += P[ob + j] * x[n + j]
    u = (phi % TWO_PI) / h
    if not u >= 0.0:
        raise ValueError("the nominal model's state is not finite (diverged?)")
    i = int(u)
    if i >= n_tab:  # phi % 2pi rounding to 2 pi
        i = n_tab - 1
    s = (u - i) * h
    js = ((C[i, 0] * s + C[i, 1]) * s + C[i, 2]) * s + C[i, 3]
    djs = ((C[i, 4] * s + C[i, 5]) * s + C[i, 6]) * s + C[i, 7]
    lever = ((C[i, 8] * s + C[i, 9]) * s + C[i, 10]) * s + C[i, 11]
    grav = ((C[i, 12] * s + C[i, 13]) * s + C[i, 14]) * s + C[i, 15]
    g = throw_force(p_gas, area, lever, grav, djs, phid)
    bu = 0.0
    bdb = 0.0
    for j in range(n):
        b = P[ob + j]
        q = b * g - P[of + j] * t_load
        if j > 0:
            q -= P[ok + j - 1] * x[j] + P[oc + j - 1] * x[n + j]
        uj = P[od + j] * q
        out[n + j] = uj
        bu += b * uj
        bdb += b * b * P[od + j]
    coef = js * bu / (1.0 + js * bdb)
    for j in range(n):
        out[j] = x[n + j]
        out[n + j] = out[n + j] - coef * P[od + j] * P[ob + j]
    return out


# ----------------------------------------------------------- compilation
_REGISTRY: dict[str, tuple] = {}  # name -> (function, inline?)
_COMPILED: dict | None = None
_ERROR: str | None = None


def kernel(inline: bool = False):
    """Register a kernel function for :func:`compiled` (decorator)."""
    def deco(f):
        _REGISTRY[f.__name__] = (f, inline)
        return f
    return deco


kernel(inline=True)(throw_force)
kernel(inline=True)(nominal_rhs)


def compiled() -> dict | None:
    """All registered kernels compiled by numba (lazily, cached on disk), by
    name, or None when numba is not importable. Compiled kernels call each
    other compiled: they share one scope in which each name is the compiled
    version. Modules register their kernels at import with :func:`kernel`."""
    global _COMPILED, _ERROR
    if _COMPILED is not None and set(_COMPILED) != set(_REGISTRY):
        _COMPILED = None  # a module registered more kernels since: compile them too
    if _COMPILED is None and _ERROR is None:
        try:
            numba = _import_numba()
        except ImportError as exc:  # pragma: no cover - numba is a dependency
            _ERROR = str(exc)
            return None
        scope: dict = {}
        for f, _ in _REGISTRY.values():
            scope.update(f.__globals__)
        out = {}
        for name, (f, inline) in _REGISTRY.items():
            g = types.FunctionType(f.__code__, scope, name, f.__defaults__)
            g.__module__, g.__qualname__, g.__doc__ = f.__module__, f.__qualname__, f.__doc__
            opts = {"inline": "always"} if inline else {}
            out[name] = scope[name] = numba.njit(cache=True, nogil=True, **opts)(g)
        _COMPILED = out
    return _COMPILED


def numba_available() -> bool:
    """Whether the compiled kernels can be used (numba importable)."""
    return compiled() is not None


def numba_error() -> str | None:
    return _ERROR


def as_float_array(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(values, dtype=float))
