"""The right-hand side of the simulated plant and its Jacobian: the seam for integrators.

:class:`PlantODE` turns a :class:`~crank_slider.plant.CrankSlider` and what
drives it (:class:`Forcing`: gas pressure, load, friction) into a first-order
system ``dy/dt = f(t, y)`` with the state layout

``y = (q, v, w)``: joint positions q (nq,), joint velocities v (nv,) and the
work done since the start by each force of ``WORK_NAMES`` (J).

Any integrator that can call ``f(t, y)`` (and, if it is implicit,
``jac(t, y)``) runs the plant: :mod:`crank_slider.integrators` wraps
``solve_ivp``; an explicit fixed-step scheme or a compiled loop plugs in the
same way, without touching :func:`~crank_slider.simulate.simulate`.

Each state's kinematics is computed once (:meth:`CrankSlider.station_kinematics`)
and shared by the gas pressure's crank angle, the forces and the works;
Pinocchio's ``constraintDynamics`` gives the accelerations. The forces (gas,
load, friction, springs, damping and their powers) are one compiled call of
:func:`crank_slider.force_kernels.plant_forces` when the forcing packs
(:func:`~crank_slider.force_kernels.compile_forcing`), else the forcing's Python
callables and :meth:`CrankSlider.applied_forces`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from ._numba_cache import compile_seconds
from .force_kernels import (
    N_OUT,
    OUT_P_GAS,
    OUT_T_LOAD,
    STATIONS,
    ForcingNotCompilable,
    compile_forcing,
    kernel,
)
from .load import LoadModel, load_torque
from .plant import FRICTION_TERMS, AssemblyError

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider

__all__ = ["Forcing", "PlantODE", "BudgetExceeded", "WORK_NAMES"]

WORK_NAMES = ("gas", "load") + FRICTION_TERMS + ("damping",)


class BudgetExceeded(RuntimeError):
    """The right-hand side was called more often, or for longer, than the run's budget."""


@dataclass(frozen=True)
class Forcing:
    """What drives the plant besides gravity and its own springs and damping.

    Attributes
    ----------
    gas : callable or None
        Absolute cylinder pressure p(theta) in Pa of the crank throw angle
        (rad); None: no gas force.
    crankcase_pressure : float
        Pa; the piston sees ``gas(theta) - crankcase_pressure``.
    load : float, callable or LoadModel
        Load torque at the flywheel in N m, positive resisting rotation: a
        constant, a function of time t (s), or a
        :class:`~crank_slider.load.LoadModel` (a function of time and of the
        rigid crank angle and speed, e.g. a dynamometer).
    friction : bool
        Apply the Table 1 friction model.
    """

    gas: Callable[[float], float] | None
    crankcase_pressure: float
    load: float | Callable[[float], float] | LoadModel = 0.0
    friction: bool = True

    def pressure(self, theta_throw: float) -> float:
        """Pressure difference across the piston in Pa at throw angle ``theta_throw`` (rad)."""
        if self.gas is None:
            return 0.0
        return float(self.gas(theta_throw)) - self.crankcase_pressure

    def load_torque(self, t: float, theta: float = 0.0, theta_dot: float = 0.0) -> float:
        """Load torque in N m at time ``t`` (s), rigid crank angle ``theta`` (rad)
        and speed ``theta_dot`` (rad/s) (only a LoadModel reads the state)."""
        return load_torque(self.load, t, theta, theta_dot)


JacobianKind = Literal["modal", "finite-difference"]


class PlantODE:
    """``dy/dt = f(t, y)`` of a plant under a forcing, with its Jacobian and counters.

    Parameters
    ----------
    plant : CrankSlider
    forcing : Forcing
    max_nfev : int, optional
        Right-hand sides allowed; one more raises :class:`BudgetExceeded`.
    max_wall_time : float, optional
        Wall-clock seconds allowed from the first call of :meth:`start`.
    use_full_kernel : bool
        For the full lumped elastic plant under a compiled forcing: run the
        compiled right-hand side and Jacobian (:attr:`full_kernel`; default
        True). False: Pinocchio's ``constraintDynamics`` path (for checks).

    Attributes
    ----------
    nq, nv, nw : int
        Sizes of the three parts of the state.
    nfev, njev : int
        Right-hand sides and Jacobians evaluated.
    max_solver_iterations : int
        Largest iteration count of Pinocchio's proximal solver seen.
    compiled_reason : str or None
        None when the forces run through the compiled kernel
        (:func:`crank_slider.force_kernels.compile_forcing`), else why not (a
        Python gas model or load function): they then run through the
        forcing's callables and :meth:`CrankSlider.applied_forces`.
    full_kernel : FullKernel or None
        For the full lumped elastic plant under a compiled forcing: the
        compiled right-hand side, modal Jacobian and signals
        (:mod:`crank_slider.full_kernel`) that :meth:`__call__` and
        :meth:`jac` then run (one compiled call each); None otherwise, with
        :attr:`full_kernel_reason` saying why (today's path: Pinocchio's
        ``constraintDynamics`` and the KKT factorisation).
    """

    def __init__(self, plant: CrankSlider, forcing: Forcing, *, max_nfev: int | None = None,
                 max_wall_time: float | None = None, use_full_kernel: bool = True) -> None:
        self.plant = plant
        self.forcing = forcing
        self.nq, self.nv, self.nw = plant.nq, plant.nv, len(WORK_NAMES)
        self.n = self.nq + self.nv + self.nw
        self.nfev = 0
        self.njev = 0
        self.max_solver_iterations = 0
        self.max_nfev = max_nfev
        self.max_wall_time = max_wall_time
        self._deadline = None
        self._compiled0 = 0.0
        self._k_idx = plant.elastic_joint_indices
        self._k = plant.joint_stiffness
        self._c = plant.damping_matrix() if plant.elastic else None
        self._crank_idx, self._crank_w = plant.crank_projection()
        # the forces through one compiled kernel when the forcing packs
        # (force_kernels.compile_forcing); else the forcing's Python callables
        try:
            self._compiled = compile_forcing(plant, forcing)
        except ForcingNotCompilable as exc:
            self._compiled = None
            self.compiled_reason = exc.reason
        else:
            self.compiled_reason = None
            self._force_arrays = plant.force_arrays()
            self._plant_forces = kernel("plant_forces")
            # compile now (or load numba's cache), not inside a run's wall-time budget:
            # one call with the argument types evaluate() passes
            k_idx, k, c_mat, c_idx, c_w = self._force_arrays
            self._plant_forces(self._compiled.consts, self._compiled.gas_tab, 0.0,
                               np.zeros(self.nq), np.zeros(self.nv),
                               np.zeros((len(STATIONS), self.nv)), np.zeros(len(STATIONS)),
                               c_idx, c_w, k_idx, k, c_mat, plant.i_piston, np.empty(N_OUT),
                               np.empty(self.nv), np.empty(self.nw))
        # the full lumped plant reads its stations from the compiled chain
        # (data untouched: constraintDynamics runs its own kinematics); a
        # reduced plant's KKT solve reads the Pinocchio pass from data
        self._fill_data = plant.basis is not None
        # the full lumped plant's compiled right-hand side (full_kernel) when the forcing packs
        self.full_kernel = None
        self.full_kernel_reason = "not the full lumped elastic plant" \
            if (not plant.elastic or plant.basis is not None) else self.compiled_reason
        if not use_full_kernel:
            self.full_kernel_reason = "use_full_kernel=False"
        elif self._compiled is not None and plant.elastic and plant.basis is None:
            from .full_kernel import FullKernelUnavailable, full_kernel

            try:
                # scratch of its own: the kernels release the GIL, and two PlantODEs of one
                # plant may run in two threads
                self.full_kernel = full_kernel(plant).copy()
            except FullKernelUnavailable as exc:
                self.full_kernel_reason = exc.reason
            else:
                self.full_kernel_reason = None
                fkl = self.full_kernel
                self._fk_args = (fkl.fb, fkl.ib, fkl.hdr, self._compiled.consts,
                                 self._compiled.gas_tab)
                self._fk_rhs = fkl._rhs
        # only a LoadModel reads the crank state: skip the projections otherwise
        self._load_reads_state = isinstance(forcing.load, LoadModel)
        # q of the last constrained-dynamics call of the full plant: its
        # constraint datas then hold that q's closure errors
        self._last_q = None

    # ------------------------------------------------------------ bookkeeping
    def start(self) -> None:
        """Start the wall-clock budget (called by the simulator before integrating)."""
        if self.max_wall_time is not None:
            self._deadline = time.perf_counter() + self.max_wall_time
            self._compiled0 = compile_seconds()

    def wall_over(self) -> bool:
        """Whether the wall-clock budget ``max_wall_time`` is spent. numba's
        compilations since :meth:`start` do not count (:func:`crank_slider.
        _numba_cache.compile_seconds`): a first run after an install or an edit
        compiles its kernels inside its first steps, for minutes on a loaded
        machine, and that is not the run's time."""
        if self._deadline is None:
            return False
        return time.perf_counter() - (compile_seconds() - self._compiled0) > self._deadline

    def _check_budget(self, t: float) -> None:
        if self.max_nfev is not None and self.nfev > self.max_nfev:
            raise BudgetExceeded(f"{self.nfev - 1} right-hand sides (budget max_nfev = "
                                 f"{self.max_nfev}) at t = {t:.6g} s")
        if self._deadline is not None and (self.nfev & 63) == 0 and self.wall_over():
            raise BudgetExceeded(f"wall time above the budget max_wall_time = "
                                 f"{self.max_wall_time:.3g} s at t = {t:.6g} s")

    # ------------------------------------------------------------- the system
    def crank_angle(self, y: np.ndarray) -> float:
        """Rigid crank angle theta (rad) of a state vector (mean rotation if elastic)."""
        return float(self._crank_w @ y[self._crank_idx])

    def crank_speed(self, y: np.ndarray) -> float:
        """Rigid crank speed theta_dot (rad/s) of a state vector."""
        return float(self._crank_w @ y[self.nq + self._crank_idx])

    def evaluate(self, t: float, q: np.ndarray, v: np.ndarray):
        """(a, power, p_gas, t_load, fric, kinematics) at one state: one kinematics pass.

        ``a`` (nv,) joint accelerations, ``power`` (nw,) the power of each
        force in W (order of ``WORK_NAMES``), ``p_gas`` Pa, ``t_load`` N m.
        """
        plant = self.plant
        kin = plant.station_kinematics(q, fill_data=self._fill_data)
        if self._compiled is not None:
            cf = self._compiled
            k_idx, k, c_mat, c_idx, c_w = self._force_arrays
            s = np.empty(N_OUT)
            tau = np.empty(self.nv)
            power = np.empty(self.nw)
            self._plant_forces(cf.consts, cf.gas_tab, float(t), np.ascontiguousarray(q),
                               np.ascontiguousarray(v), np.ascontiguousarray(kin.jz),
                               kin.angles, c_idx, c_w, k_idx, k, c_mat, plant.i_piston, s, tau,
                               power)
            p_gas, t_load = float(s[OUT_P_GAS]), float(s[OUT_T_LOAD])
            fric = plant._scalars_friction(s, self.forcing.friction)
        else:
            tau, power, p_gas, t_load, fric = self._python_forces(t, q, v, kin)
        a, it = plant.accelerations(q, v, tau, kinematics_ready=self._fill_data)
        if plant.basis is None:
            self._last_q = q.copy()
        if it > self.max_solver_iterations:
            self.max_solver_iterations = it
        return a, power, p_gas, t_load, fric, kin

    def _python_forces(self, t, q, v, kin):
        """(tau, power, p_gas, t_load, fric) through the forcing's Python callables."""
        plant = self.plant
        f = self.forcing
        p_gas = f.pressure(float(kin.angles[-1])) if f.gas is not None else 0.0
        if self._load_reads_state:
            t_load = f.load_torque(t, float(self._crank_w @ q[self._crank_idx]),
                                   float(self._crank_w @ v[self._crank_idx]))
        else:
            t_load = f.load_torque(t)
        tau, power, fric = plant.applied_forces(q, v, p_gas, t_load, friction=f.friction,
                                                kinematics=kin)
        return tau, power, p_gas, t_load, fric

    def project_if_off(self, y: np.ndarray, tol: float) -> np.ndarray | None:
        """The state ``y`` moved onto the closures (positions by Newton, velocities onto
        the null space; works unchanged) if its largest closure error exceeds
        ``tol`` (m), else None."""
        plant = self.plant
        nq, nv = self.nq, self.nv
        q = y[:nq]
        fkl = self.full_kernel
        if fkl is not None and np.array_equal(fkl.work.q, q):
            # the compiled kernel's last pass (a right-hand side or Jacobian) was at q
            res = fkl.work.res
        elif fkl is None and self._last_q is not None and np.array_equal(self._last_q, q):
            # the right-hand side at this state (Radau's last call of a step)
            # left its closure errors in the constraint datas
            from . import _pin as P

            res = P.closure_residual_from_constraint_datas(plant.constraint_datas)
        else:
            res = plant.closure_residual(q)
        if float(np.max(np.abs(res))) <= tol:
            return None
        out = np.array(y, dtype=float)
        qq = plant.project_position(q)
        out[:nq] = qq
        out[nq:nq + nv] = plant.project_velocity(qq, y[nq:nq + nv])
        return out

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt at (t, y), shape (n,)."""
        self.nfev += 1
        self._check_budget(t)
        if self.full_kernel is not None:
            if y.dtype != np.float64 or not y.flags.c_contiguous:
                y = np.ascontiguousarray(y, dtype=float)
            dy = np.empty(self.n)
            info = self._fk_rhs(*self._fk_args, float(t), y, dy)
            if info != 0:
                raise np.linalg.LinAlgError(f"singular mass or closure matrix (pivot {info}) "
                                            f"at t = {t:.6g} s")
            return dy
        nq, nv = self.nq, self.nv
        q, v = y[:nq], y[nq:nq + nv]
        a, power = self.evaluate(t, q, v)[:2]
        out = np.empty(self.n)
        out[:nq] = v
        out[nq:nq + nv] = a
        out[nq + nv:] = power
        return out

    def jac(self, t: float, y: np.ndarray) -> np.ndarray:
        """The modal Jacobian of :meth:`__call__`, shape (n, n).

        da/dq ~ -A K and da/dv ~ -A C with A the constrained inverse mass
        matrix (:meth:`CrankSlider.constrained_inverse_mass`), K and C the
        joint stiffness and damping: the terms that make the lumped plant
        stiff. Gyroscopic, gas, friction and closure-stabilisation terms are
        left out (they are slow next to the lumped modes: the implicit
        solver's Newton iteration absorbs them). The works' rows are zero
        (no derivative depends on the works, which are quadratures).
        With :attr:`full_kernel` the same matrix from the compiled CRBA and LTL
        factorisation (A exact; Pinocchio's KKT inverse differs from it by its
        regularisation, ~3e-11 of max |A|).
        """
        self.njev += 1
        if self.full_kernel is not None:
            return self.full_kernel.jac(y)
        self._last_q = None  # the Jacobian's constraintDynamics overwrites the datas
        nq, nv = self.nq, self.nv
        q = y[:nq]
        j = np.zeros((self.n, self.n))
        j[np.arange(nq), nq + np.arange(nv)] = 1.0
        if self._c is not None:
            a_inv = self.plant._kkt_inverse_mass(q)
            j[nq:nq + nv, self._k_idx] = -a_inv[:, self._k_idx] * self._k
            j[nq:nq + nv, nq:nq + nv] = -a_inv @ self._c
        return j

    def finite_difference_jacobian(self, t: float, y: np.ndarray, *, eps: float = 1e-7
                                   ) -> np.ndarray:
        """Central-difference Jacobian of :meth:`__call__` (for checks), shape (n, n).

        Steps of ``eps`` times max(1, |y_j|); the right-hand sides it costs
        are not counted in :attr:`nfev`.
        """
        n0 = self.nfev
        j = np.zeros((self.n, self.n))
        for k in range(self.nq + self.nv):
            h = eps * max(1.0, abs(float(y[k])))
            yp, ym = y.copy(), y.copy()
            yp[k] += h
            ym[k] -= h
            j[:, k] = (self(t, yp) - self(t, ym)) / (2 * h)
        self.nfev = n0
        return j


StartKind = Literal["stiff-static", "static", "zero"]

#: default split of :func:`initial_deflection`: lumped modes above it start
#: quasi-static, the modes the observer and the sensors see (below) from zero
STATIC_ABOVE_HZ = 3000.0


def coupled_modes(plant: CrankSlider, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Modes of the whole closed-loop lumped plant linearised at ``q``.

    K_r phi = omega^2 M_r phi on the independent joints, with M_r = (A_ii)^-1
    the reduced mass matrix (A the constrained inverse mass matrix) and K_r
    the joint stiffness. Returns (omega^2 in 1/s^2 ascending, shape (n,);
    shapes (n_independent, n) with unit modal mass); the first is the
    rigid rotation (omega^2 ~ 0). For a reduced plant
    (:mod:`crank_slider.reduction`) the same on its independent reduced
    coordinates (crank rotation and modal amplitudes).
    """
    import scipy.linalg as sla

    if plant.basis is not None:
        from .reduction import reduced_coupled_modes

        return reduced_coupled_modes(plant, q)
    ind = plant.independent
    a_inv = plant.constrained_inverse_mass(q)
    m_r = np.linalg.inv(a_inv[np.ix_(ind, ind)])
    m_r = 0.5 * (m_r + m_r.T)
    k_r = plant.stiffness_matrix()[np.ix_(ind, ind)]
    w2, phi = sla.eigh(k_r, m_r)
    return np.clip(w2, 0.0, None), phi


def initial_deflection(ode: PlantODE, t: float, q: np.ndarray, v: np.ndarray, *,
                       start: StartKind = "stiff-static",
                       static_above_hz: float = STATIC_ABOVE_HZ, max_iter: int = 10,
                       tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, dict]:
    """Elastic deflection to start a run from, at the rigid state (q, v).

    Parameters
    ----------
    ode : PlantODE
        The plant and its forcing (the deflection answers the forces at t).
    t : float
        Start time in s.
    q, v : ndarray, shape (nq,), (nv,)
        Consistent state with zero elastic deflection (``plant.assemble``).
    start : {"stiff-static", "static", "zero"}
        "zero": no deflection (every mode starts from rest at zero: it rings
        at its own frequency from the first instant). "static": every
        elastic mode of the closed-loop plant (:func:`coupled_modes`) at its
        quasi-static deflection, the modal accelerations zero. "stiff-static"
        (the default): only the modes above ``static_above_hz`` quasi-static;
        those below start from zero deflection, as the paper's eq. 29 starts
        the elastic coordinates it models, and the stiff ones, which no
        sensor resolves, do not ring.
    static_above_hz : float
        Split frequency in Hz (default 3 kHz).
    max_iter, tol : int, float
        Newton iterations on the modal accelerations (each step
        d eta = eta_ddot / omega^2) and the tolerance on the step, relative to
        the deflection's size.

    Returns
    -------
    q, v : ndarray
        The deflected consistent state (independent velocities as given,
        the rigid crank angle :meth:`CrankSlider.crank_projection` unchanged).
    info : dict
        ``modes_static`` (how many), ``iterations``, ``residual`` (largest
        remaining |eta_ddot| / omega^2 of those modes, in modal units) and,
        if the quasi-static deflection was not usable (a compliant joint
        beyond ``MAX_STATIC_DEFLECTION``, or no assembly), ``fallback``: why
        the state returned has zero deflection.
    """
    plant = ode.plant
    q = np.array(q, dtype=float)
    v = np.array(v, dtype=float)
    info = {"modes_static": 0, "iterations": 0, "residual": 0.0}
    if start == "zero" or not plant.elastic:
        return q, v, info
    if start not in ("stiff-static", "static"):
        raise ValueError(f"start must be 'stiff-static', 'static' or 'zero', got {start!r}")
    w2, phi = coupled_modes(plant, q)
    rigid = w2 < 1e-8 * w2.max()
    sel = ~rigid
    if start == "stiff-static":
        sel &= w2 > (2 * np.pi * static_above_hz) ** 2
    info["modes_static"] = int(sel.sum())
    if not sel.any():
        return q, v, info
    e, lsel, m_ii = _independent_frame(plant, q)
    phi_s = phi[:, sel]
    proj = phi_s.T @ m_ii
    w2_s = w2[sel]
    eta = np.zeros(w2_s.size)
    c_idx, c_w = plant.crank_projection()
    theta0 = float(c_w @ q[c_idx])
    q_rigid, v_rigid = q.copy(), v.copy()
    try:
        q, v = _newton_deflection(ode, t, q, v, e, lsel, proj, phi_s, w2_s, eta, c_idx, c_w,
                                  theta0, max_iter, tol, info)
    except AssemblyError as exc:
        info["fallback"] = f"zero deflection: {exc}"
        return q_rigid, v_rigid, info
    worst = float(np.max(np.abs(q[plant.elastic_joint_indices])))
    if not np.isfinite(worst) or worst > MAX_STATIC_DEFLECTION:
        info["fallback"] = (f"zero deflection: the quasi-static one reached {worst:.3g} "
                            f"(rad or m) at a joint, above {MAX_STATIC_DEFLECTION:g}")
        return q_rigid, v_rigid, info
    return q, v, info


#: largest compliant-joint deflection (rad or m) a quasi-static start accepts;
#: beyond it the forces are outside the linear elastic range (e.g. a load of
#: 1e9 N m) and the run starts from zero deflection instead
MAX_STATIC_DEFLECTION = 0.05


def _independent_frame(plant, q):
    """(E (nv, ni), L (ni, nv), M_ii (ni, ni)): joint increments per independent-coordinate
    increment, independent coordinates of a joint vector, and the mass matrix on
    the independent coordinates (closures eliminated) of the coordinates that
    :func:`coupled_modes` uses."""
    if plant.basis is not None:
        from .reduction import reduced_frame

        e, lsel, m_ii, _ = reduced_frame(plant, q)
        return e, lsel, m_ii
    ind = plant.independent
    e = np.zeros((plant.nv, ind.size))
    e[ind, np.arange(ind.size)] = 1.0
    return e, e.T, np.linalg.inv(plant.constrained_inverse_mass(q)[np.ix_(ind, ind)])


def _newton_deflection(ode, t, q, v, e, lsel, proj, phi_s, w2_s, eta, c_idx, c_w, theta0,
                       max_iter, tol, info):
    plant = ode.plant
    for k in range(max_iter):
        a = ode.evaluate(t, q, v)[0]
        d_eta = (proj @ (lsel @ a)) / w2_s
        eta += d_eta
        q += e @ (phi_s @ d_eta)
        # keep the rigid crank angle (the plant's mean rotation) where it was:
        # a rigid turn of the crank joint moves it one for one
        q[plant.i_crank] += theta0 - float(c_w @ q[c_idx])
        q = plant.project_position(q)
        v = plant.project_velocity(q, v)
        info["iterations"] = k + 1
        info["residual"] = float(np.max(np.abs(d_eta)))
        if info["residual"] <= tol * max(float(np.max(np.abs(eta))), 1e-300):
            break
    return q, v
