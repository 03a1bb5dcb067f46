"""The P-omega method (eq. 30): friction torque from the rigid crank-slider model.

J(theta) theta_dd + F(theta, theta_d) = G(P_gas, T_load) + T_f is used as an
algebraic equation for T_f. It is evaluated on the rigid plant's Pinocchio
model through :mod:`crank_slider`'s public API: the state assembled from
(theta, theta_dot), the joint accelerations consistent with the closure for
the given theta_ddot, and the equation of motion projected on the closure's
null space (the coefficient of delta theta of the virtual work):

    T_f = S^T (M a + h(q, v) - tau_gas - tau_load),

with h the Coriolis, centrifugal and gravity terms. Whatever motion it is
given (exact, measured, estimated), the engine's own parameters are used.

For on-line use, :class:`TabulatedPOmega` evaluates the same equation from
periodic cubic-spline tables over the crank angle (J, J', the gas lever
dx/dtheta and the gravity torque, built from the same Pinocchio plant),

    T_f = J(theta) theta_dd + J'(theta) theta_d^2 / 2 - G_gas - G_gravity + T_load,

G_gas = -p_gas A dx/dtheta: about 1 us per sample instead of ~300 us.
"""

from __future__ import annotations

import math

import numpy as np

from .nominal import (
    TWO_PI,
    PeriodicTable,
    _given_rigid_tables,
    _rigid_tables,
    _stacked_coefficients,
)

__all__ = ["p_omega_friction", "gas_torque", "TabulatedPOmega"]

#: angles of the rigid tables over a revolution when none are given (0.125 deg)
DEFAULT_TABLE_N = 2880

_NAMES = ("theta", "theta_dot", "theta_ddot", "p_gas", "t_load")
_SCALARS = (float, int)  # np.float64 is a float


def _check_rigid(rigid_plant, who: str) -> None:
    if getattr(rigid_plant, "elastic", True):
        raise ValueError(f"{who} needs the rigid plant: CrankSlider(params, elastic=False)")


def p_omega_friction(rigid_plant, theta, theta_dot, theta_ddot, p_gas, t_load):
    """Instantaneous friction torque by the P-omega method, N m.

    Parameters
    ----------
    rigid_plant : crank_slider.CrankSlider
        The rigid plant of the engine (``elastic=False``) with the engine's
        own parameters.
    theta, theta_dot, theta_ddot : float or array_like
        Crank angle (rad, 0 at gas-exchange TDC), speed (rad/s) and
        acceleration (rad/s^2).
    p_gas : float or array_like
        Pressure difference across the piston in Pa.
    t_load : float or array_like
        Load torque in N m, positive resisting rotation.

    Returns
    -------
    float or ndarray
        T_f in N m, negative while friction resists forward rotation; the
        inputs broadcast together (a float when all are scalars).
    """
    _check_rigid(rigid_plant, "p_omega_friction")
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                   (theta, theta_dot, theta_ddot, p_gas, t_load)))
    for name, arr in zip(_NAMES, arrays, strict=True):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite (no NaN or inf)")
    th, thd, thdd, pg, tl = (a.ravel() for a in arrays)
    out = np.empty(th.size)
    plant = rigid_plant
    col = list(plant.independent).index(plant.i_crank)
    q_prev = None
    for i in range(th.size):
        q_guess = None
        if q_prev is not None and abs(th[i] - q_prev[plant.i_crank]) < 0.5:
            q_guess = q_prev  # Newton from the neighbouring sample: 1-2 steps
        q, v = plant.assemble(float(th[i]), float(thd[i]), q_guess=q_guess)
        q_prev = q
        s = plant.null_space(q)[:, col]
        a = plant.acceleration_from_independent(q, v, np.array([thdd[i]]))
        m = plant.mass_matrix(q)
        h = plant.bias_forces(q, v)
        tau, _, _ = plant.generalized_forces(q, v, float(pg[i]), float(tl[i]), friction=False)
        out[i] = s @ (m @ a + h - tau)
    result = out.reshape(arrays[0].shape)
    return float(result) if result.ndim == 0 else result


def gas_torque(rigid_plant, theta, p_gas):
    """Gas torque on the crank rotation of the rigid mechanism, -p A dx/dtheta, N m.

    theta in rad and p_gas in Pa (difference across the piston) broadcast.
    """
    th, pg = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(p_gas, dtype=float))
    out = np.empty(th.size)
    plant = rigid_plant
    col = list(plant.independent).index(plant.i_crank)
    area = plant.params.piston_area
    q = None
    for i, (a, p) in enumerate(zip(th.ravel(), pg.ravel(), strict=True)):
        guess = q if q is not None and abs(a - q[plant.i_crank]) < 0.5 else None
        q, _ = plant.assemble(float(a), q_guess=guess)
        out[i] = -p * area * plant.null_space(q)[plant.i_piston, col]
    out = out.reshape(th.shape)
    return float(out) if out.ndim == 0 else out


class TabulatedPOmega:
    """The P-omega method (eq. 30) from crank-angle tables, for on-line use.

    Parameters
    ----------
    rigid_plant : crank_slider.CrankSlider
        The rigid plant of the engine (``elastic=False``), as for
        :func:`p_omega_friction`.
    n : int, optional
        Table points over a revolution (default :data:`DEFAULT_TABLE_N`, 2880:
        0.125 deg); not with ``tables``. The tables are
        periodic cubic splines of J (the crank's own inertia included), J',
        the gas lever dx/dtheta and the gravity torque, from the Pinocchio
        plant at the grid points (``observer.nominal._rigid_tables``).
    tables : ndarray, shape (4, n), optional
        The rigid tables (J less the crank inertia, J', the gas lever, the
        gravity torque; :attr:`rigid_tables` of another instance) to reuse
        instead of evaluating them (~3 s): valid only for the same rod,
        piston and geometry, e.g. an engine that differs by the flywheel
        alone (the flywheel's inertia is not in them and it has no gravity
        torque; as :class:`observer.nominal.NominalModel`'s ``tables``).
        ``n`` is then the tables' own (giving both is an error).

    Attributes
    ----------
    params : EngineParameters
        The engine's parameters (those of ``rigid_plant``).
    rigid_tables : ndarray, shape (4, n)
        J - I_crank (kg m^2), J' (kg m^2/rad), dx/dtheta (m/rad), gravity
        torque (N m) at n angles over a revolution.

    Calling it with (theta, theta_dot, theta_ddot, p_gas, t_load) gives T_f
    in N m like :func:`p_omega_friction`: Python scalars in, a float out by
    a fast scalar path; arrays broadcast together, vectorised.
    """

    def __init__(self, rigid_plant, n: int | None = None, *,
                 tables: np.ndarray | None = None) -> None:
        _check_rigid(rigid_plant, "TabulatedPOmega")
        if tables is not None and n is not None:
            raise ValueError("give n or tables, not both (the tables' columns are the angles)")
        if tables is None:
            n = DEFAULT_TABLE_N if n is None else n
            if int(n) != n or n < 16:
                raise ValueError(f"n must be an integer >= 16, got {n!r}")
            n = int(n)
            tab = _rigid_tables(rigid_plant, n)
        else:
            tab = _given_rigid_tables(tables, 16)
            n = tab.shape[1]
        self.rigid_tables = tab
        j = tab[0] + rigid_plant.params.crankshaft_inertia
        self.n = n
        self.params = rigid_plant.params
        self._tables = tuple(PeriodicTable(v) for v in (j, tab[1], tab[2], tab[3]))
        self._coef = _stacked_coefficients(self._tables)  # (n, 16)
        self._rows = [tuple(r) for r in self._coef.tolist()]
        self._h = self._tables[0]._h
        self._area = float(rigid_plant.params.piston_area)

    def __call__(self, theta, theta_dot, theta_ddot, p_gas, t_load):
        """T_f in N m; a float for scalar inputs, else an array of the broadcast shape."""
        sc = _SCALARS
        if (isinstance(theta, sc) and isinstance(theta_dot, sc) and isinstance(theta_ddot, sc)
                and isinstance(p_gas, sc) and isinstance(t_load, sc)):
            # scalar path: the spline evaluation of PeriodicTable, four tables at once,
            # over Python floats (numpy scalars are several times slower to compute with)
            theta, theta_dot, theta_ddot = float(theta), float(theta_dot), float(theta_ddot)
            p_gas, t_load = float(p_gas), float(t_load)
            h = self._h
            u = (theta % TWO_PI) / h
            if not u >= 0.0:
                raise ValueError("theta must be finite (no NaN or inf)")
            i = int(u)
            if i >= self.n:  # theta % 2pi rounding to 2 pi
                i = self.n - 1
            s = (u - i) * h
            a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13, a14, a15 = self._rows[i]
            out = ((((a0 * s + a1) * s + a2) * s + a3) * theta_ddot
                   + 0.5 * (((a4 * s + a5) * s + a6) * s + a7) * theta_dot * theta_dot
                   + p_gas * self._area * (((a8 * s + a9) * s + a10) * s + a11)
                   - (((a12 * s + a13) * s + a14) * s + a15) + t_load)
            if not math.isfinite(out):
                for name, v in zip(_NAMES, (theta, theta_dot, theta_ddot, p_gas, t_load),
                                   strict=True):
                    if not math.isfinite(v):
                        raise ValueError(f"{name} must be finite (no NaN or inf)")
            return float(out)
        arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in
                                       (theta, theta_dot, theta_ddot, p_gas, t_load)))
        for name, arr in zip(_NAMES, arrays, strict=True):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite (no NaN or inf)")
        th, thd, thdd, pg, tl = arrays
        j, dj, lever, grav = self._at(th)
        out = j * thdd + 0.5 * dj * thd * thd + pg * self._area * lever - grav + tl
        return float(out) if out.ndim == 0 else out

    def _at(self, theta: np.ndarray):
        u = np.mod(theta, TWO_PI) / self._h
        i = np.minimum(u.astype(np.intp), self.n - 1)
        s = (u - i) * self._h
        c = self._coef[i]
        return tuple(((c[..., 4 * k] * s + c[..., 4 * k + 1]) * s + c[..., 4 * k + 2]) * s
                     + c[..., 4 * k + 3] for k in range(4))

    def tables_at(self, theta) -> dict[str, np.ndarray]:
        """J (kg m^2), J' (kg m^2/rad), gas lever dx/dtheta (m/rad) and gravity
        torque (N m) at crank angles theta (rad), from the tables."""
        j, dj, lever, grav = self._at(np.asarray(theta, dtype=float))
        return {"J": j, "dJ": dj, "lever": lever, "gravity": grav}
