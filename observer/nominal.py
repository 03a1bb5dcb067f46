"""Nominal reduced model of the crank-slider (eq. 13) and the measured states (eq. 15-16).

State x_r = (theta, q1, q2, theta_dot, q1_dot, q2_dot): theta the crankshaft's
mass-weighted mean rotation, q1, q2 two elastic modes of the crankshaft on
its bearings (from :meth:`crank_slider.CrankSlider.modes` of the nominal
elastic plant), rigid connecting rod, and the superfluous rigid coordinates
(rod angle, piston position) and the closure's Lagrange multipliers
eliminated through the rigid constraint relations: the rod and piston enter
as the rigid crank-slider's inertia J_s(phi) carried by the crank throw, whose
angle is phi = theta + Phi_1(pin) q1 + Phi_2(pin) q2. With b = (1, Phi_1(pin),
Phi_2(pin)) and f = (1, Phi_1(flywheel), Phi_2(flywheel)), Lagrange's
equations give

    (D + J_s(phi) b b^T) x_dd + b J_s'(phi) phi_d^2 / 2
        = b G(phi, P_gas) - f T_load - (0, k_i q_i + c_i q_i_dot),

D = diag(I_crank, mu_1, mu_2), G the gas and gravity torque on the throw. No
friction: friction is what the method estimates. By default the parameters
are the engine's scaled by 0.8 (masses, inertias, stiffnesses, damping; the
paper's 20 %-low nominal model), geometry exact.

J_s, J_s', the gas lever dx/dphi and the gravity torque are tabulated over
one revolution from the nominal *rigid* Pinocchio plant and interpolated by
periodic cubic splines (0.125 deg grid); a test checks the tables against the
Pinocchio evaluation.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from crank_slider import CrankSlider, EngineParameters

from .kernels import as_float_array, nominal_rhs, throw_force

__all__ = ["NominalModel", "PeriodicTable"]

TWO_PI = 2.0 * math.pi


class PeriodicTable:
    """Periodic cubic spline over [0, 2 pi) with a fast scalar evaluation."""

    def __init__(self, values: np.ndarray):
        n = values.size
        x = np.linspace(0.0, TWO_PI, n + 1)
        spline = CubicSpline(x, np.append(values, values[0]), bc_type="periodic")
        self._spline = spline
        self._h = TWO_PI / n
        self._n = n
        self._c = [list(map(float, spline.c[k])) for k in range(4)]

    def __call__(self, phi: float) -> float:
        u = (phi % TWO_PI) / self._h
        i = int(u)
        if i >= self._n:  # phi % 2pi rounding to 2 pi
            i = self._n - 1
        s = (u - i) * self._h
        c = self._c
        return ((c[0][i] * s + c[1][i]) * s + c[2][i]) * s + c[3][i]

    def array(self, phi: np.ndarray) -> np.ndarray:
        return self._spline(np.mod(phi, TWO_PI))

    @property
    def size(self) -> int:
        """Intervals over the revolution."""
        return self._n

    @property
    def coefficients(self) -> np.ndarray:
        """(n, 4) cubic coefficients per interval, highest power first: on
        interval i, value = ((c[i,0] s + c[i,1]) s + c[i,2]) s + c[i,3] with
        s = phi - i h, exactly as :meth:`__call__` evaluates them."""
        return np.array(self._c).T.copy()


def _stacked_coefficients(tables) -> np.ndarray:
    """(n, 4 * len(tables)) coefficients of tables on one grid, table after table."""
    sizes = {t.size for t in tables}
    if len(sizes) != 1:
        raise ValueError(f"tables on different grids: {sorted(sizes)} intervals")
    return np.ascontiguousarray(np.hstack([t.coefficients for t in tables]))


def _given_rigid_tables(tables, min_n: int) -> np.ndarray:
    """A copy of given :func:`_rigid_tables` (J_s = J - I_crank, J_s', lever,
    gravity; shape (4, n)), checked: n >= ``min_n`` angles over a revolution."""
    tab = np.array(tables, dtype=float, copy=True)
    if tab.ndim != 2 or tab.shape[0] != 4 or tab.shape[1] < min_n:
        raise ValueError(f"tables must be (4, n >= {min_n}) (J_s = J - I_crank, J_s', lever, "
                         f"gravity), got shape {tab.shape}")
    return tab


def _rigid_tables(rigid: CrankSlider, n: int):
    """J_s, J_s', gas lever dx/dphi, gravity torque at n angles over a revolution."""
    col = list(rigid.independent).index(rigid.i_crank)
    i_c = rigid.params.crankshaft_inertia
    out = np.zeros((4, n))
    q = None
    for k, phi in enumerate(np.linspace(0.0, TWO_PI, n, endpoint=False)):
        q, v = rigid.assemble(phi, 1.0, q_guess=q)
        s = rigid.null_space(q)[:, col]
        m = rigid.mass_matrix(q)
        a0 = rigid.acceleration_from_independent(q, v, np.zeros(1))
        grav = rigid.bias_forces(q, np.zeros(rigid.nv))
        dj_half = s @ (m @ a0 + rigid.bias_forces(q, v) - grav)
        out[:, k] = (s @ m @ s - i_c, 2.0 * dj_half, s[rigid.i_piston], -(s @ grav))
    return out


@dataclass(frozen=True)
class _Modal:
    index: tuple[int, int]
    mass: np.ndarray
    omega: np.ndarray
    pin: np.ndarray
    flywheel: np.ndarray
    gear: np.ndarray
    journal1: np.ndarray


class NominalModel:
    """The observer's reduced model (eq. 13).

    Parameters
    ----------
    engine : EngineParameters
        The engine's own parameters.
    factor : float
        Parameter error of the nominal model: masses, inertias, stiffnesses
        and damping times ``factor`` (0.8: the paper's 20 % low; 1.0: exact).
    scale_geometry : bool
        Also scale the geometry (the paper's literal "all its parameters").
    params : EngineParameters, optional
        Use these nominal parameters as they are instead of scaling
        ``engine`` (for per-parameter errors).
    modes : (int, int), optional
        Indices (0-based, ascending frequency) of the two crankshaft modes.
        Default: the lowest pair whose Cbar has a condition number below 1e3.
    n_table : int
        Points of the crank-angle tables over a revolution (2880: 0.125 deg).
    tables : ndarray, shape (4, n), optional
        The rigid tables (J_s less the crank inertia, J_s', the gas lever,
        the gravity torque; :attr:`rigid_tables` of another model) to reuse
        instead of evaluating them (3-4 s): valid only for the same rod,
        piston and geometry, e.g. a model that differs by the flywheel alone
        (the flywheel's inertia is not in J_s and it has no gravity torque).

    Attributes
    ----------
    params : EngineParameters
        The nominal parameters.
    cbar : ndarray, shape (3, 3)
        y = Cbar (theta, q1, q2) from the nominal mode shapes at the stations.
    cbar_condition : float
    frequencies_hz : ndarray, shape (2,)
    rigid_tables : ndarray, shape (4, n_table)
        J_s - I_crank (kg m^2), J_s' (kg m^2/rad), dx/dphi (m/rad), gravity
        torque (N m) at n_table angles over a revolution.
    residual_flexibility : ndarray, shape (3, 2)
        rad/(N m): the left-out modes' quasi-static deflection of y1, y2, y3
        per unit torque on the throw and at the flywheel
        (:meth:`quasi_static_deflection`).
    """

    def __init__(self, engine: EngineParameters, *, factor: float = 0.8,
                 scale_geometry: bool = False, params: EngineParameters | None = None,
                 modes: tuple[int, int] | None = None, n_table: int = 2880,
                 spec=None, tables: np.ndarray | None = None) -> None:
        if params is None:
            params = engine.scaled(factor, geometry=scale_geometry) if factor != 1.0 else engine
        self.params = params
        elastic = CrankSlider(params, elastic=True, spec=spec)
        md = elastic.modes()
        st = md.stations
        if modes is None:
            modes = self._choose_modes(st)
        i, j = modes
        idx = [i, j]
        self.modal = _Modal((i, j), md.modal_masses[idx], 2 * math.pi * md.frequencies_hz[idx],
                            st["pin"][idx], st["flywheel"][idx], st["gear"][idx],
                            st["journal1"][idx])
        self.frequencies_hz = md.frequencies_hz[idx]
        self.cbar = self._cbar(st, i, j)
        self.cbar_condition = float(np.linalg.cond(self.cbar))
        self._cbar_inv = np.linalg.inv(self.cbar)
        self.all_frequencies_hz = md.frequencies_hz
        self.residual_flexibility = self._residual_flexibility(md, idx)
        rigid = CrankSlider(params, elastic=False)
        self.rigid = rigid
        if tables is None:
            tab = _rigid_tables(rigid, n_table)
        else:
            tab = _given_rigid_tables(tables, 8)
        self.rigid_tables = tab
        self._js, self._djs, self._lever, self._grav = (PeriodicTable(t) for t in tab)
        self.i_crank = params.crankshaft_inertia
        zeta = params.structural_damping_ratio
        mu, w = self.modal.mass, self.modal.omega
        self._k = mu * w**2
        self._c = 2 * zeta * mu * w
        self._area = params.piston_area
        self._b = (1.0, float(self.modal.pin[0]), float(self.modal.pin[1]))
        self._f = (1.0, float(self.modal.flywheel[0]), float(self.modal.flywheel[1]))
        self._dinv = (1.0 / self.i_crank, 1.0 / mu[0], 1.0 / mu[1])
        self.n_modes = len(self._b) - 1
        self.n_states = 2 * (self.n_modes + 1)
        consts = [float(self.n_modes), float(self._js._h), float(self._js.size),
                  float(self._area), *self._b, *self._f, *map(float, self._dinv),
                  *map(float, self._k), *map(float, self._c)]
        self._kp = as_float_array(consts)
        self._kc = _stacked_coefficients((self._js, self._djs, self._lever, self._grav))

    # ------------------------------------------------------------ structure
    @staticmethod
    def _cbar(st, i, j) -> np.ndarray:
        g, f, j1 = st["gear"], st["flywheel"], st["journal1"]
        return np.array([[1.0, g[i], g[j]], [1.0, f[i], f[j]],
                         [0.0, g[i] - j1[i], g[j] - j1[j]]])

    @staticmethod
    def _residual_flexibility(md, keep) -> np.ndarray:
        """(3, 2) rad/(N m): sensors y1, y2, y3 per unit torque on the throw
        (column 0) and at the flywheel (column 1) from the quasi-static
        deflection of every crankshaft mode the model leaves out,
        sum_k Phi_k(sensor) Phi_k(input) / (mu_k omega_k^2)."""
        st, mu = md.stations, md.modal_masses
        w2 = (2 * math.pi * md.frequencies_hz) ** 2
        rest = np.array([k for k in range(w2.size) if k not in keep], dtype=int)

        def flex(station, inp):
            return float(np.sum(st[station][rest] * st[inp][rest] / (mu[rest] * w2[rest])))

        return np.array([[flex(s, i) for i in ("pin", "flywheel")] for s in ("gear", "flywheel")]
                        + [[flex("gear", i) - flex("journal1", i) for i in ("pin", "flywheel")]])

    def quasi_static_deflection(self, theta, theta_dot, theta_ddot, p_gas, t_load
                                ) -> np.ndarray:
        """What the left-out modes add to the sensors, quasi-statically (static correction).

        The measured states x_m = Cbar^-1 y (eq. 15) assume that only the two
        retained modes deflect the shaft. The others respond to the throw's
        torque and the load quasi-statically (they lie far above the forcing):
        y_left_out = R (Q_throw, -T_load), R = :attr:`residual_flexibility`,
        Q_throw = -p_gas A dx/dphi + gravity - J_s theta_ddot - J_s' theta_dot^2 / 2
        (the rod and piston on the throw, the throw angle taken as theta; friction,
        unknown, left out). On the default engine at 1000 rpm this twist is
        larger than the retained torsion mode's in y3: without it the measured
        q2 came out at -0.07 times the plant's (tests/test_estimate.py).

        Parameters
        ----------
        theta, theta_dot, theta_ddot : ndarray, shape (N,)
            Crank rotation (rad), rate (rad/s), acceleration (rad/s^2).
        p_gas : ndarray, shape (N,)
            Pressure across the piston, Pa.
        t_load : ndarray, shape (N,)
            Load torque at the flywheel, N m, positive resisting.

        Returns
        -------
        ndarray, shape (N, 3)
            Offsets of y1, y2, y3 in rad, to subtract from the measurements.
        """
        th = np.asarray(theta, dtype=float)
        thd, thdd = np.asarray(theta_dot, dtype=float), np.asarray(theta_ddot, dtype=float)
        tab = self.tables_at(th)
        # eq. 13's throw force (its one definition, the kernels'), with the inertia term
        q_throw = (throw_force(np.asarray(p_gas, dtype=float), self._area, tab["lever"],
                               tab["gravity"], tab["dJ_s"], thd) - tab["J_s"] * thdd)
        forces = np.column_stack([q_throw, -np.broadcast_to(np.asarray(t_load, float), th.shape)])
        return forces @ self.residual_flexibility.T

    @classmethod
    def _choose_modes(cls, st, limit: float = 1e3, search: int = 6) -> tuple[int, int]:
        n = min(search, st["gear"].size)
        pairs = sorted(itertools.combinations(range(n), 2), key=lambda p: (p[1], p[0]))
        for i, j in pairs:
            if np.linalg.cond(cls._cbar(st, i, j)) < limit:
                return i, j
        raise ValueError(f"no pair of the lowest {n} crankshaft modes gives cond(Cbar) < "
                         f"{limit:g}: the sensors cannot separate them")

    def measured_states(self, y: np.ndarray) -> np.ndarray:
        """x_m = Cbar^-1 y (eq. 15); y of shape (3,) or (n, 3) -> same shape."""
        y = np.asarray(y, dtype=float)
        return y @ self._cbar_inv.T

    # -------------------------------------------------------------- dynamics
    def throw_angle(self, x) -> float:
        b = self._b
        return x[0] + b[1] * x[1] + b[2] * x[2]

    def rhs(self, x, p_gas: float, t_load: float) -> list[float]:
        """x_r_dot = f(x_r, P_gas, T_load) for one state (2n floats; SI units).

        Evaluated by :func:`observer.kernels.nominal_rhs`, the one definition
        of eq. 13 that every estimator integrates.
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_states,):
            raise ValueError(f"x must have {self.n_states} entries (theta, q and rates), "
                             f"got shape {x.shape}")
        out = np.empty(self.n_states)
        nominal_rhs(x, float(p_gas), float(t_load), self._kp, self._kc, out)
        return out.tolist()

    def linearize(self, x0=None, p_gas: float = 0.0, t_load: float = 0.0,
                  eps: float = 1e-7) -> np.ndarray:
        """A = d f / d x at x0 (default x_r = 0, the paper's choice), central differences."""
        x0 = np.zeros(6) if x0 is None else np.asarray(x0, dtype=float)
        a = np.zeros((6, 6))
        for k in range(6):
            h = eps * max(1.0, abs(x0[k]))
            xp, xm = x0.copy(), x0.copy()
            xp[k] += h
            xm[k] -= h
            a[:, k] = (np.array(self.rhs(xp, p_gas, t_load))
                       - np.array(self.rhs(xm, p_gas, t_load))) / (2 * h)
        return a

    def kernel_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """(P, C): the constants and tables of eq. 13 in the layout of
        :mod:`observer.kernels` (P: m, table step, table size, piston area,
        b, f, D^-1, k, c; C: (n_tab, 16) cubic coefficients of J_s, J_s',
        lever and gravity torque per interval)."""
        return self._kp, self._kc

    def tables_at(self, phi: np.ndarray) -> dict[str, np.ndarray]:
        """The tabulated rigid terms at angles phi (for checks)."""
        return {"J_s": self._js.array(phi), "dJ_s": self._djs.array(phi),
                "lever": self._lever.array(phi), "gravity": self._grav.array(phi)}
