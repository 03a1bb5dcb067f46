"""The crank-slider plant: a Pinocchio model of the engine with its loop closures.

``CrankSlider(params, elastic=...)`` loads the URDF written by
:func:`crank_slider.urdf.build_urdf` into Pinocchio, closes the loops with
``RigidConstraintModel`` point closures and answers dynamics queries. The
Pinocchio objects are public (``model``, ``visual_model``,
``constraint_models``): any Pinocchio algorithm runs on them.

Loop closure, and why this cut
------------------------------
The tree is world -> crank (revolute about K) -> rod (revolute about the
pin axis, then a free revolute about the rod's lateral axis) and world ->
piston (prismatic along I); the loop is cut at the gudgeon pin with a 3-D
point closure expressed in the piston's frame (axes I, J, K, which do not
rotate). Each of its three rows has a motion to act on and a well-scaled
column: the I row is moved by the piston joint (coefficient 1), the J row
by the rod's in-plane rotation (coefficient l cos beta, never small since
l > r), the K row by the rod's out-of-plane rotation (coefficient l). A
planar cut with a point closure and no out-of-plane freedom would leave the
K row with nothing to move, which stalls the proximal solver
(CONVENTIONS.md). Cutting at the gudgeon pin rather than the crank pin keeps
the crank (the coordinate the user drives and reads) in the tree, so the
assembled state takes the crank angle as it is.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import _pin as P
from . import force_kernels as FK
from ._kinematics import StationChain, compiled_kernel
from .friction import FrictionComponents, friction_components
from .model import PlantDescription, Workspace, create_workspace
from .urdf import ElasticSpec, build_urdf

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from numpy.typing import ArrayLike

    from .integrators import Integrator
    from .params import EngineParameters

__all__ = ["CrankSlider", "DynamicsSolution", "AssemblyError", "StationKinematics", "STATIONS"]


class AssemblyError(RuntimeError):
    """The loop closures could not be satisfied from the given coordinates."""


@dataclass(frozen=True)
class DynamicsSolution:
    """Constrained forward dynamics at one state.

    Attributes
    ----------
    a : ndarray, shape (nv,)
        Joint accelerations (rad/s^2, m/s^2).
    constraint_forces : ndarray, shape (3 * n_closures,)
        Closure forces in N, each closure's three components in its contact
        frame (for the gudgeon pin: along I, J, K, the force of the rod's
        small end on the piston; positive along I while firing).
    iterations : int
        Proximal iterations used by Pinocchio's solver.
    residual : float
        Pinocchio's ``ProximalSettings.absolute_residual`` after the call. In
        4.1 this is not the closure error (it reads ~1e2 when the closure
        acceleration condition holds to 1e-13); use ``iterations`` below the
        cap as the convergence signal and :meth:`CrankSlider.closure_residual`
        for the closure.
    """

    a: np.ndarray
    constraint_forces: np.ndarray
    iterations: int
    residual: float


STATIONS = FK.STATIONS  # gear, journal1, journal2, flywheel, pin
_GEAR, _J1, _J2, _FLYWHEEL, _PIN = range(len(STATIONS))


@dataclass(frozen=True)
class StationKinematics:
    """The sensor stations at one configuration (:meth:`CrankSlider.station_kinematics`).

    Attributes
    ----------
    jz : ndarray, shape (5, nv)
        Angular velocity about K (rad/s) of each station per unit joint
        velocity, rows in the order of ``STATIONS`` (gear, journal1,
        journal2, flywheel, pin).
    angles : ndarray, shape (5,)
        Absolute rotation about K of each station (rad, cumulative).
    """

    jz: np.ndarray
    angles: np.ndarray

    def angle(self, name: str) -> float:
        """Rotation about K (rad) of station ``name``."""
        return float(self.angles[STATIONS.index(name)])

    def rate(self, name: str, v: np.ndarray) -> float:
        """Angular velocity about K (rad/s) of station ``name`` at joint velocities v."""
        return float(self.jz[STATIONS.index(name)] @ v)


def _over_angles(fn: Callable[[float], float], theta: ArrayLike) -> float | np.ndarray:
    """fn over crank angles (rad): a float for a number, an array of theta's shape otherwise."""
    arr = np.asarray(theta, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"theta must be finite (rad), got {theta!r}")
    if arr.ndim == 0:
        return fn(float(arr))
    out = np.empty(arr.shape)
    for idx, th in np.ndenumerate(arr):
        out[idx] = fn(float(th))
    return out


class CrankSlider:
    """Single-cylinder crank-slider engine on Pinocchio.

    Parameters
    ----------
    params : EngineParameters
        The engine.
    elastic : bool
        True (the default plant): elastic crankshaft and rod as compliant
        joints. False: rigid mechanism (one degree of freedom).
    spec : ElasticSpec, optional
        Lumping of the elastic plant.
    baumgarte : tuple of float
        Baumgarte gains (Kp in 1/s^2, Kd in 1/s) of the closures. The default
        (1e4, 200), a critically damped 100 rad/s correction, is far below
        the mechanism's dynamics and keeps the drift at round-off level
        between the projections the simulator makes.
    solver_accuracy, solver_mu, solver_max_iter : float, float, int
        Pinocchio proximal settings. The closure rows are independent, so a
        tiny regularisation mu converges in a few iterations.
    reduction : None, "modal" or ModalReduction
        None (default): the full lumped elastic plant. "modal": its
        component-mode (Ritz) reduction, :mod:`crank_slider.reduction` (5
        crankshaft modes and a static correction for the crank-pin force, of
        the same Pinocchio model, the closures kept; no rod mode by default
        since issue 12's second round), run in its floating-frame form
        (``ModalReduction.form`` "auto", since issue 12's seventh round); a
        :class:`~crank_slider.reduction.ModalReduction` chooses the modes and
        the form. Elastic plant only.

    Attributes
    ----------
    model, data : pinocchio.Model, pinocchio.Data
    visual_model : pinocchio.GeometryModel
    constraint_models, constraint_datas : StdVec of RigidConstraintModel / Data
    urdf : str
        The URDF text the model was built from.
    description : PlantDescription
        Immutable, picklable: what built this plant (``description.build()``
        rebuilds it, e.g. in another process; the plant pickles as it).
    workspace : Workspace
        Pinocchio Data, constraint datas and solver settings the algorithms
        write into (``data``, ``constraint_datas`` and ``prox`` read it).
    reduction : ModalReduction or None
        The Ritz reduction (None: the full lumped plant).
    basis : ReducedBasis or None
        Its constant basis T (nv, nr); states stay joint vectors q = T z.
    """

    def __init__(self, params: EngineParameters, elastic: bool = True, *,
                 spec: ElasticSpec | None = None,
                 baumgarte: tuple[float, float] = (1.0e4, 200.0),
                 solver_accuracy: float = 1e-12, solver_mu: float = 1e-9,
                 solver_max_iter: int = 30, reduction=None) -> None:
        from .params import EngineParameters
        from .reduction import ModalReduction

        if not isinstance(params, EngineParameters):
            raise TypeError(f"params must be an EngineParameters, got {type(params).__name__}")
        self.reduction = ModalReduction.coerce(reduction)
        if self.reduction is not None and not elastic:
            raise ValueError("reduction applies to the elastic plant only (elastic=True), "
                             f"got elastic={elastic!r} with reduction={reduction!r}")
        self.basis = None
        self._zero_v = None
        self.params = params
        self.elastic = bool(elastic)
        self.spec = spec or ElasticSpec()
        self.urdf = build_urdf(params, elastic=self.elastic, spec=self.spec)
        self.model = P.model_from_urdf_string(self.urdf)
        self.model.gravity.linear = np.array([-params.gravity, 0.0, 0.0])
        self.visual_model = P.geometry_from_urdf_string(self.model, self.urdf)
        m = self.model
        if m.nq != m.nv:  # every joint is revolute or prismatic with wide limits
            raise RuntimeError("unexpected joint types in the URDF")  # pragma: no cover
        self.nq = m.nq
        self.nv = m.nv
        self._stiffness = self._read_stiffness(self.urdf)

        self.i_crank = self._iv("crank")
        self.i_piston = self._iv("piston")
        self.i_rod = self._iv("rod_big_end")
        self.i_tilt = self._iv("rod_tilt")
        dependent = [self.i_rod, self.i_tilt, self.i_piston]
        if self.elastic:
            dependent += [self._iv("bearing1_rock"), self._iv("bearing2_shell_x"),
                          self._iv("bearing2_shell_z")]
        self.dependent = np.array(dependent)
        self.independent = np.array([i for i in range(self.nv) if i not in set(self.dependent)])
        # compliant joints: indices into q/v and their stiffness (N m/rad or N/m)
        names = list(self._stiffness)
        self.elastic_joint_names = tuple(names)
        self.elastic_joint_indices = np.array([self._iv(n) for n in names], dtype=int)
        self.joint_stiffness = np.array([self._stiffness[n] for n in names])

        # frames
        self.f_small_end = P.frame_id(m, "small_end")
        self.f_piston = P.frame_id(m, "piston")
        if self.elastic:
            st = {k: P.frame_id(m, f"station_{k}") for k in
                  ("gear", "journal1", "journal2", "flywheel", "pin")}
        else:
            st = dict.fromkeys(("gear", "journal1", "journal2", "flywheel", "pin"),
                               P.frame_id(m, "crank"))
        self.station_frames = st
        self._station_ids = [st[k] for k in STATIONS]
        # 1 where a joint velocity moves the station's body (its support chain)
        self._station_support = np.zeros((len(STATIONS), self.nv))
        for k, fid in enumerate(self._station_ids):
            for jid in m.supports[m.frames[fid].parentJoint]:
                if jid > 0:
                    jm = m.joints[jid]
                    self._station_support[k, jm.idx_v:jm.idx_v + jm.nv] = 1.0
        self._rigid_jz = np.zeros((len(STATIONS), self.nv))
        self._rigid_jz[:, self.i_crank] = 1.0
        # the stations' chain as flat tables for the compiled kinematics
        # (station_kinematics(q, fill_data=False)); None for the rigid plant
        self._chain = (StationChain(m, self._station_ids, self._station_support, self.i_crank)
                       if self.elastic else None)

        # closure at the gudgeon pin: piston frame (I, J, K) vs the rod's small end
        kp, kd = baumgarte
        j_pis = P.joint_id(m, "piston")
        fr = m.frames[self.f_small_end]
        closures = [P.point_closure(m, "gudgeon_pin", j_pis, P.se3(), fr.parentJoint,
                                    fr.placement, kp, kd)]
        frames = [(self.f_piston, self.f_small_end)]
        if self.elastic:
            # main bearing 2: the floating shell against journal 2's centre
            f_shell = P.frame_id(m, "bearing2_shell")
            f_j2 = self.station_frames["journal2"]
            fr2 = m.frames[f_j2]
            closures.append(P.point_closure(m, "main_bearing2", m.frames[f_shell].parentJoint,
                                            m.frames[f_shell].placement, fr2.parentJoint,
                                            fr2.placement, kp, kd))
            frames.append((f_shell, f_j2))
        self._closures = closures
        self._closure_frames = frames
        self.constraint_models, _ = P.constraint_vectors(self._closures)
        self.description = PlantDescription(params, self.elastic, self.spec,
                                            (float(kp), float(kd)), float(solver_accuracy),
                                            float(solver_mu), int(solver_max_iter),
                                            self.reduction)
        self.workspace = self.create_workspace()
        self._area = params.piston_area
        self._rigid_plant: CrankSlider | None = None if self.elastic else self
        self._modes = None
        self._damping = None
        if self.elastic:
            self._setup_modes()
        if self.reduction is not None:
            from .reduction import build_basis

            self.basis = build_basis(self, self.reduction)
            self._zero_v = np.zeros(self.nv)

    # ------------------------------------------------------ model / workspace
    @classmethod
    def from_description(cls, description: PlantDescription) -> CrankSlider:
        """The plant a :class:`~crank_slider.model.PlantDescription` describes."""
        return description.build()

    def create_workspace(self) -> Workspace:
        """A fresh :class:`~crank_slider.model.Workspace` (Pinocchio Data, constraint
        datas, solver settings) for this model; assign it to ``plant.workspace``
        to use it (e.g. one per thread on a shared model)."""
        d = self.description
        return create_workspace(self.model, self.constraint_models, d.solver_accuracy,
                                d.solver_mu, d.solver_max_iter)

    @property
    def data(self):
        """Pinocchio ``Data`` of the current workspace."""
        return self.workspace.data

    @property
    def constraint_datas(self):
        """Constraint datas (StdVec of RigidConstraintData) of the current workspace."""
        return self.workspace.constraint_datas

    @property
    def prox(self):
        """Proximal solver settings of the current workspace."""
        return self.workspace.prox

    def __reduce__(self):
        # a plant pickles as its description and is rebuilt on loading (the
        # Pinocchio objects themselves are rebuilt, not serialised)
        return (_rebuild, (self.description,))

    # ---------------------------------------------------------------- helpers
    def _iv(self, joint: str) -> int:
        return int(self.model.joints[P.joint_id(self.model, joint)].idx_v)

    @staticmethod
    def _read_stiffness(urdf: str) -> dict[str, float]:
        out = {}
        for j in ET.fromstring(urdf).iter("joint"):
            s = j.find("stiffness")
            if s is not None:
                out[j.get("name")] = float(s.get("value"))
        return out

    @property
    def n_closure_rows(self) -> int:
        return 3 * len(self._closure_frames)

    # ------------------------------------------------------- closure geometry
    def closure_residual(self, q: np.ndarray) -> np.ndarray:
        """Position errors of the closures in m, shape (3 * n_closures,).

        Each closure's error is the position of its second point relative to
        its first, in the first point's frame.
        """
        m, d = self.model, self.data
        P.forward_kinematics(m, d, q)
        P.update_frames(m, d)
        out = []
        for f1, f2 in self._closure_frames:
            o1, o2 = d.oMf[f1], d.oMf[f2]
            out.append(o1.rotation.T @ (o2.translation - o1.translation))
        return np.concatenate(out)

    def closure_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`closure_residual` w.r.t. the joint velocities, (rows, nv).

        Computed from Pinocchio's frame Jacobians (the frame's own rotation
        derivative drops out where the residual is zero).
        """
        m, d = self.model, self.data
        rows = []
        P.forward_kinematics(m, d, q)
        P.update_frames(m, d)
        for f1, f2 in self._closure_frames:
            r1 = d.oMf[f1].rotation
            j1 = P.frame_jacobian(m, d, q, f1)[:3]
            j2 = P.frame_jacobian(m, d, q, f2)[:3]
            rows.append(r1.T @ (j2 - j1))
        return np.vstack(rows)

    def _closure_drift_from_data(self) -> np.ndarray:
        """:meth:`closure_drift` from the velocities and zero-acceleration accelerations
        already in ``data`` (after ``forwardKinematics(q, v, 0)``)."""
        m, d = self.model, self.data
        out = []
        for f1, f2 in self._closure_frames:
            a1 = P.frame_classical_acceleration(m, d, f1)
            a2 = P.frame_classical_acceleration(m, d, f2)
            out.append(d.oMf[f1].rotation.T @ (a2 - a1))
        return np.concatenate(out)

    def closure_drift(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """gamma = d(J)/dt v of the closures at a consistent state, shape (rows,).

        The closures' acceleration condition is J a + gamma = 0; gamma is the
        relative classical acceleration of the closure points at zero joint
        acceleration, in the first point's frame (at a consistent state the
        terms from that frame's rotation vanish).
        """
        m, d = self.model, self.data
        P.forward_kinematics(m, d, q, v, np.zeros(self.nv))
        out = []
        for f1, f2 in self._closure_frames:
            a1 = P.frame_classical_acceleration(m, d, f1)
            a2 = P.frame_classical_acceleration(m, d, f2)
            out.append(d.oMf[f1].rotation.T @ (a2 - a1))
        return np.concatenate(out)

    def acceleration_from_independent(self, q: np.ndarray, v: np.ndarray,
                                      a_independent: np.ndarray) -> np.ndarray:
        """Joint accelerations (nv,) consistent with the closures, given the
        accelerations of the independent joints (for the rigid plant: the
        crank's theta_ddot)."""
        jac = self.closure_jacobian(q)
        gamma = self.closure_drift(q, v)
        a = np.zeros(self.nv)
        a[self.independent] = a_independent
        a[self.dependent] = -np.linalg.solve(jac[:, self.dependent],
                                             jac[:, self.independent] @ a[self.independent]
                                             + gamma)
        return a

    def null_space(self, q: np.ndarray) -> np.ndarray:
        """Velocity basis S (nv, n_independent) with v = S v_independent on the closures."""
        jac = self.closure_jacobian(q)
        jd = jac[:, self.dependent]
        ji = jac[:, self.independent]
        s = np.zeros((self.nv, len(self.independent)))
        s[self.independent, np.arange(len(self.independent))] = 1.0
        s[self.dependent] = -np.linalg.solve(jd, ji)
        return s

    # --------------------------------------------------------------- assembly
    def assemble(self, theta: float, theta_dot: float = 0.0, *, q_guess=None,
                 tol: float = 1e-14, max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Consistent (q, v) from a crank angle (rad) and crank speed (rad/s).

        The dependent joints (rod angles, piston) are found by Newton's method
        on the closure residual computed from the Pinocchio model; elastic
        coordinates are zero. Raises :class:`AssemblyError` if it fails.
        """
        if not (math.isfinite(theta) and math.isfinite(theta_dot)):
            raise ValueError(f"theta and theta_dot must be finite, got {theta!r}, {theta_dot!r}")
        q = np.zeros(self.nq) if q_guess is None else np.array(q_guess, dtype=float)
        q[self.i_crank] = theta
        if q_guess is None:
            # start from the straight mechanism at the piston's nearest dead
            # centre branch: rod along I, piston at r cos(theta) + l
            q[self.i_piston] = self.params.rod_length + self.params.crank_radius * math.cos(theta)
            q[self.i_rod] = -theta
        q = self.project_position(q, tol=tol, max_iter=max_iter)
        v = np.zeros(self.nv)
        v[self.i_crank] = theta_dot
        v = self.project_velocity(q, v)
        return q, v

    def project_position(self, q: np.ndarray, *, tol: float = 1e-14,
                         max_iter: int = 50) -> np.ndarray:
        """Move the dependent joints of ``q`` onto the closures (Newton)."""
        if self.basis is not None:  # the same steps, compiled (crank_slider.tree_kernel)
            from .reduced_kernel import project

            return project(self, q, None, tol=tol, max_iter=max_iter)[0]
        q = np.array(q, dtype=float)
        for _ in range(max_iter):
            res = self.closure_residual(q)
            if np.max(np.abs(res)) < tol:
                return q
            jd = self.closure_jacobian(q)[:, self.dependent]
            q[self.dependent] -= np.linalg.solve(jd, res)
        res = self.closure_residual(q)
        if np.max(np.abs(res)) < 1e3 * tol:
            return q
        raise AssemblyError(f"closure residual {np.max(np.abs(res)):.3g} m after {max_iter} "
                            "Newton steps")

    def project_velocity(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Dependent joint velocities of ``v`` made consistent with the closures."""
        if self.basis is not None:  # v[dep] -= G_dep^-1 G v: the same, compiled
            from .reduced_kernel import project

            return project(self, q, v, tol=np.inf, max_iter=0)[1]
        s = self.null_space(q)
        return s @ np.asarray(v, dtype=float)[self.independent]

    # --------------------------------------------------------------- dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix M(q), (nv, nv), kg m^2 / kg."""
        return P.mass_matrix(self.model, self.data, q)

    def bias_forces(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Coriolis, centrifugal and gravity generalized forces h(q, v), (nv,)."""
        return P.nonlinear_effects(self.model, self.data, q, v)

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray
                         ) -> DynamicsSolution:
        """Constrained forward dynamics with Pinocchio's ``constraintDynamics``.

        Parameters
        ----------
        q, v : ndarray, shape (nq,), (nv,)
        tau : ndarray, shape (nv,)
            Generalized forces (N m, N), gravity excluded (the model has it).
        """
        if self.basis is not None:
            from .reduction import reduced_dynamics

            a, lam = reduced_dynamics(self, q, v, tau)
            return DynamicsSolution(a, -lam, 0, 0.0)
        a = P.constraint_dynamics(self.model, self.data, q, v, tau, self.constraint_models,
                                  self.constraint_datas, self.prox)
        return DynamicsSolution(np.array(a), np.array(self.data.lambda_c),
                                int(self.prox.iter), float(self.prox.absolute_residual))

    def accelerations(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, *,
                      kinematics_ready: bool = False) -> tuple[np.ndarray, int]:
        """Joint accelerations (nv,) under the closures and the solver iterations used.

        The right-hand side's dynamics: Pinocchio's ``constraintDynamics`` for
        the full plant (iterations of its proximal solver), the reduced KKT
        solve of :func:`~crank_slider.reduction.reduced_dynamics` for a
        reduced one (0 iterations: a direct solve). ``kinematics_ready``:
        ``data`` already holds this q's :meth:`station_kinematics`.
        """
        if self.basis is not None:
            from .reduction import reduced_dynamics

            return reduced_dynamics(self, q, v, tau, kinematics_ready=kinematics_ready)[0], 0
        a = P.constraint_dynamics(self.model, self.data, q, v, tau, self.constraint_models,
                                  self.constraint_datas, self.prox)
        return np.array(a), int(self.prox.iter)

    def energy(self, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        """(kinetic, potential) energy in J; potential is gravity plus springs."""
        m, d = self.model, self.data
        kin = P.kinetic_energy(m, d, q, v)
        pot = P.potential_energy(m, d, q)
        return kin, pot + self.spring_energy(q)

    def spring_energy(self, q: np.ndarray) -> float:
        """Elastic energy of the compliant joints in J (0 for the rigid plant)."""
        x = q[self.elastic_joint_indices]
        return float(0.5 * np.sum(self.joint_stiffness * x * x))

    # ----------------------------------------------------- rigid kinematics
    def _rigid(self) -> CrankSlider:
        if self._rigid_plant is None:
            self._rigid_plant = CrankSlider(self.params, elastic=False)
        return self._rigid_plant

    def piston_position(self, theta: ArrayLike) -> float | np.ndarray:
        """Distance from the crank axis to the gudgeon pin along I in m (r + l at TDC).

        A rigid-kinematics query: the assembled rigid mechanism's piston
        frame, from the Pinocchio model. ``theta`` in rad, a number or an
        array (a float or an array of its shape is returned).
        """
        rig = self._rigid()
        m, d = rig.model, rig.data

        def one(th: float) -> float:
            q, _ = rig.assemble(th)
            P.forward_kinematics(m, d, q)
            P.update_frames(m, d)
            return float(d.oMf[rig.f_piston].translation[0])

        return _over_angles(one, theta)

    def effective_inertia(self, theta: ArrayLike) -> float | np.ndarray:
        """J(theta) of eq. 30 in kg m^2: the rigid mass matrix on the closures' null space.

        J = S^T M S with S the velocity basis of the rigid mechanism, so that
        the kinetic energy is J theta_dot^2 / 2. ``theta`` in rad, a number
        or an array (a float or an array of its shape is returned).
        """
        rig = self._rigid()

        def one(th: float) -> float:
            q, _ = rig.assemble(th)
            s = rig.null_space(q)
            return float((s.T @ rig.mass_matrix(q) @ s)[0, 0])

        return _over_angles(one, theta)

    # ------------------------------------------------------------ state, API
    @property
    def kind(self) -> str:
        """``"elastic"`` or ``"rigid"`` (a reduced elastic plant is ``"elastic"``; see
        :attr:`reduction`)."""
        return "elastic" if self.elastic else "rigid"

    def initial_state(self, theta: float, theta_dot: float) -> tuple[np.ndarray, np.ndarray]:
        """Consistent (q, v) at crank angle ``theta`` (rad) and speed ``theta_dot`` (rad/s)."""
        return self.assemble(theta, theta_dot)

    def rigid_direction(self, q: np.ndarray) -> np.ndarray:
        """Joint velocities per unit crank rotation rate (the rigid motion), shape (nv,).

        A generalized force's torque on the crank rotation (its coefficient
        of delta theta) is ``tau @ rigid_direction(q)``.
        """
        s = self.null_space(q)
        return s[:, list(self.independent).index(self.i_crank)]

    def observe(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, *,
                kinematics: StationKinematics | None = None) -> dict[str, float]:
        """Rigid crank motion, modal coordinates, sensors and piston kinematics at one state.

        Keys: ``theta``, ``theta_dot``, ``theta_ddot`` (rad, rad/s, rad/s^2:
        the mass-weighted mean rotation of the crankshaft for the elastic
        plant), ``q1``.. and ``q1_dot``.. (modal coordinates, rad, rad/s),
        ``y1``, ``y2``, ``y3`` and their ``_dot`` (sensors, rad, rad/s),
        ``piston_position`` (m), ``piston_velocity`` (m/s). ``kinematics``:
        the state's :meth:`station_kinematics`, if already computed.
        """
        if not self.elastic:
            rows = self.observe_rows(q[None], v[None], a[None])
        else:
            kin = self.station_kinematics(q) if kinematics is None else kinematics
            acc = self.station_accelerations(q, v, a)
            rows = self.observe_rows(q[None], v[None], a[None], kin.angles[None],
                                     (kin.jz @ v)[None],
                                     np.array([[acc[n] for n in STATIONS]]))
        return {k: float(val[0]) for k, val in rows.items()}

    def observe_rows(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                     angles: np.ndarray | None = None, rates: np.ndarray | None = None,
                     accelerations: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """:meth:`observe` for n states at once (the one definition of its quantities).

        Parameters
        ----------
        q, v, a : ndarray, shape (n, nq), (n, nv), (n, nv)
            Joint positions, velocities, accelerations (rad, m and rates).
        angles, rates, accelerations : ndarray, shape (n, len(STATIONS)), optional
            The stations' rotation (rad), angular velocity (rad/s) and angular
            acceleration (rad/s^2) about K (rows of
            :meth:`station_kinematics`, ``jz @ v`` and
            :meth:`station_accelerations`); needed for the elastic plant.

        Returns
        -------
        dict of str -> ndarray, shape (n,)
            The keys of :meth:`observe`.
        """
        out = {"piston_position": q[:, self.i_piston].astype(float),
               "piston_velocity": v[:, self.i_piston].astype(float)}
        if not self.elastic:
            ic = self.i_crank
            th, thd, thdd = q[:, ic], v[:, ic], a[:, ic]
            out.update(theta=th.astype(float), theta_dot=thd.astype(float),
                       theta_ddot=thdd.astype(float))
            zero = np.zeros(q.shape[0])
            for k, val in zip(("y1", "y2", "y3"), (th, th, zero), strict=True):
                out[k] = val.astype(float)
            for k, val in zip(("y1_dot", "y2_dot", "y3_dot"), (thd, thd, zero), strict=True):
                out[k] = val.astype(float)
            out["y1_ddot"] = thdd.astype(float)
            out["y2_ddot"] = thdd.astype(float)
            out["y3_ddot"] = zero.copy()
            return out
        dofs = self._modes.dofs
        x, xd, xdd = q[:, dofs], v[:, dofs], a[:, dofs]
        out["theta"] = x @ self._p_theta
        out["theta_dot"] = xd @ self._p_theta
        out["theta_ddot"] = xdd @ self._p_theta
        pm = self._p_modes[:self.n_output_modes]
        mq, mqd = x @ pm.T, xd @ pm.T
        for i in range(self.n_output_modes):
            out[f"q{i + 1}"] = mq[:, i].copy()
            out[f"q{i + 1}_dot"] = mqd[:, i].copy()
        ang, rates, acc = angles, rates, accelerations
        out["y1"], out["y2"] = ang[:, _GEAR].copy(), ang[:, _FLYWHEEL].copy()
        out["y3"] = ang[:, _GEAR] - ang[:, _J1]
        out["y1_dot"], out["y2_dot"] = rates[:, _GEAR].copy(), rates[:, _FLYWHEEL].copy()
        out["y3_dot"] = rates[:, _GEAR] - rates[:, _J1]
        out["y1_ddot"], out["y2_ddot"] = acc[:, _GEAR].copy(), acc[:, _FLYWHEEL].copy()
        out["y3_ddot"] = acc[:, _GEAR] - acc[:, _J1]
        return out

    def _closure_from_frames(self, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """(closure residual (rows,) in m, closure Jacobian (rows, nv) or None) from the
        frame placements and joint Jacobians already in ``data`` (after
        :meth:`station_kinematics` for the elastic plant, ``P.joint_jacobians``
        otherwise): the same quantities as :meth:`closure_residual` and
        :meth:`closure_jacobian` without another kinematics pass."""
        m, d = self.model, self.data
        res, rows = [], []
        for f1, f2 in self._closure_frames:
            o1, o2 = d.oMf[f1], d.oMf[f2]
            r1t = o1.rotation.T
            res.append(r1t @ (o2.translation - o1.translation))
            if jacobian:
                rows.append(r1t @ (P.frame_jacobian_cached(m, d, f2)[:3]
                                   - P.frame_jacobian_cached(m, d, f1)[:3]))
        return np.concatenate(res), (np.vstack(rows) if jacobian else None)

    def _rigid_direction_from_jacobian(self, jac: np.ndarray) -> np.ndarray:
        """:meth:`rigid_direction` from the closure Jacobian at the state."""
        jd = jac[:, self.dependent]
        s = np.zeros(self.nv)
        s[self.i_crank] = 1.0
        s[self.dependent] = -np.linalg.solve(jd, jac[:, self.i_crank])
        return s

    def sensors(self, q: np.ndarray) -> tuple[float, float, float]:
        """Sensor angles (eq. 14) in rad: y1 at the gear end, y2 at the flywheel
        (absolute, cumulative), y3 the twist between the gear end and journal 1."""
        if not self.elastic:
            th = float(q[self.i_crank])
            return th, th, 0.0
        ang = self.station_angles(q)
        return ang["gear"], ang["flywheel"], ang["gear"] - ang["journal1"]

    n_output_modes = 4

    @property
    def default_integrator(self) -> tuple[str | Integrator, float]:
        """(method, rtol) that :func:`~crank_slider.simulate.simulate` uses by default: an
        integrator of :mod:`crank_slider.integrators` (``CompiledRadau`` for the full
        elastic plant, ``CompiledDOP853`` for the rigid one, ``CompiledRK4`` for a
        reduced one).

        Rigid plant: DOP853 at rtol 1e-10 (not stiff; explicit high order was
        cheapest in right-hand sides per revolution), since issue 12 as
        :class:`~crank_slider.integrators.CompiledDOP853`: scipy's DOP853 step
        for step (the same accepted steps and right-hand sides, states equal to
        rounding) with the step loop and the right-hand side compiled (numba,
        the plant's own Pinocchio model through
        :func:`~crank_slider.tree_kernel.export_tree`); a forcing that does not
        compile runs on ``SolveIvp("DOP853")``; ``method="DOP853"`` gives the
        Python run. Elastic plant: Radau at
        rtol 1e-4 with the modal Jacobian (``PlantODE.jac``), from
        ``simulate``'s default start (lumped modes above 3 kHz quasi-static).
        The lumped shaft's highest modes reach ~1e5 Hz, so an explicit method
        is held to ~10 us steps by stability (DOP853 at rtol 1e-10: 187 k
        right-hand sides a cycle). The tolerance is the loosest that meets
        the accuracy criterion of issue 12 - modal coordinates q1..q4 within
        1e-3 of their amplitude against DOP853 at rtol 1e-10, one firing
        cycle, load 31 N m (``benchmarks/bench_tolerance.py``,
        ``benchmarks/tolerance_*.json``). Worst of q1..q4 at 1432 rpm:
        4.0e-4 at 2e-4 (5.4 k right-hand sides), 8.6e-4 at 3e-4 (4.8 k),
        1.6e-4 at 1e-4 (6.4 k), 5.5e-3 at 1e-3 (2.9 k), 7e-6 at 1e-5
        (12.9 k); at 700 rpm 6.9e-4 at 2e-4 but 1.6e-3 at 3e-4, so 2e-4 is
        the loosest tried that meets it at both speeds. The closure residual
        (below 1e-9 m in the physics tests) then needs 1e-4: at 2e-4 it reached
        0.8-1.3e-9 m at the samples even with step projection (the dense output
        between projected step ends drifts by that much), 1.6e-9 m at 1.5e-4
        with 15-degree chunks. The full plant's Radau runs through LAPACK
        directly, carries its step across chunks and projects after steps
        that drift (``SolveIvp``, :attr:`default_projection_deg`,
        :attr:`default_step_projection_tol`); where the forcing compiles
        (``force_kernels.compile_forcing``: the built-in gas tables, constant,
        dynamometer and step loads) its right-hand side, modal Jacobian and
        output signals are one compiled call each
        (:mod:`crank_slider.full_kernel`: CRBA, tree-sparse LTL factorisation
        and the closures' 6-row Schur solve; ``PlantODE.full_kernel``), else
        Pinocchio's ``constraintDynamics``. scipy's Radau itself (its Python,
        LU factorisations and solves) was then about half of a run's time
        (``benchmarks/bench_realtime.py --full-only``); since issue 12 the default
        is :class:`~crank_slider.integrators.CompiledRadau`: the same Radau
        (scipy's constants, step control, Newton iteration, error estimate and
        dense output; step carried across chunks, step projection at
        :attr:`default_step_projection_tol`) with its step loop compiled (numba)
        on that kernel and its Newton systems solved as 52 x 52 by the modal
        Jacobian's second-order structure (:mod:`crank_slider.radau_kernel`);
        one firing cycle at 1432 rpm: 5.7 k right-hand sides, q1..q4 within
        3e-5 of their amplitude of scipy's run on the same plant. Where the
        forcing does not compile (``PlantODE.full_kernel`` is None) a chunk
        runs on ``SolveIvp("Radau", project_tol=...)``, as does
        ``method="Radau"``; ``simulate``'s ``stats["compiled"]`` says which. A reduced plant
        (``reduction="modal"``) is not stiff: fixed-step RK4 compiled
        (:class:`~crank_slider.integrators.CompiledRK4`: the steps and the output
        signals in numba where the forcing compiles, else
        :class:`~crank_slider.integrators.FixedStepRK4`, the same scheme) at
        omega_max h <= 2 (:attr:`reduced_step`, 60.7 us for the default
        engine; stability limit 2.83), each chunk's step shortened where that
        puts the step ends on the output samples for at most 1.2 right-hand
        sides per sample (``align_outputs``: the samples' signals then come
        from the loop's own step-end evaluations; 1-degree samples at 1432
        rpm: 58.2 us, two steps a sample), 90-degree chunks
        (:attr:`default_projection_deg`). One firing cycle: 5,768 right-hand
        sides at 1432 rpm, 11,528 at 700 rpm; q1..q4 within 3.2e-4 (1432 rpm)
        and 1.2e-4 (700 rpm) of their amplitude against DOP853 at rtol 1e-10
        of the same plant (``tests/test_reduced_plant.py``, slow); closure
        residual at the samples 1.5e-10 m. ``rtol`` is ignored by that
        scheme; pass ``method=FixedStepRK4(h)`` for another step. One cycle
        at 1432 rpm took 0.25-0.28 s CPU (0.30-0.34 times real time, CPU-based,
        on a machine loaded 3-5 on 2 cores; ``benchmarks/bench_realtime.py
        --reduced-only``): about 36 us CPU per right-hand side make 90 % of
        it. Second round (measured, A/B in one process on a loaded machine, CPU best
        of 100): no rod mode by default (13 columns instead of 14), unit-stride rows
        in ``mass_reduced`` (9.4 -> 7.3 us) and ``reduced_accelerations`` (6.0 -> 5.1
        us) and fast-math for ``reduced_kernel``'s loops: 28.4-29.5 against
        35.4-35.8 us CPU a right-hand side, 1.20-1.26 times (about 0.38 times real
        time scaled from the idle 0.267 s, an estimate; the accuracy figures above
        unchanged to 2 digits). A longer step does not
        meet the criterion: with only the modes below 3 kHz dynamic (4 crank modes,
        no static shape; top 1.6 kHz) 1-degree steps (116 us at 1432 rpm) give
        q1..q4 errors of 2.8e-3 and y1 - theta 16 % RMS off the full plant; with
        the static shape kept (top 3.7 kHz) 1-degree steps diverge and the
        omega_max h = 2 step (85.5 us, off the samples) gives 1.3e-3. Before
        issue 12 the default was rtol 1e-6 from zero deflection
        with finite-difference
        Jacobians: 69 k right-hand sides a cycle. Pass ``rtol`` for tighter
        results.
        """
        if self.basis is not None:
            from .integrators import CompiledRK4

            # the same RK4 with its steps and signals compiled where the forcing
            # compiles (FixedStepRK4 chunk by chunk otherwise; stats["compiled"])
            return CompiledRK4(self.reduced_step), 1e-4
        if not self.elastic:
            from .integrators import CompiledDOP853

            # scipy's DOP853 step for step, its steps and right-hand sides compiled
            # where the forcing compiles (SolveIvp("DOP853") chunk by chunk otherwise)
            return CompiledDOP853(), 1e-10
        from .integrators import CompiledRadau

        # scipy's Radau step for step with its step loop compiled on full_kernel where
        # the forcing compiles (SolveIvp("Radau") chunk by chunk otherwise)
        return CompiledRadau(project_tol=self.default_step_projection_tol), 1e-4

    #: omega_max * step of the reduced plant's default RK4 (stability limit 2.83)
    REDUCED_OMEGA_STEP = 2.0

    @property
    def reduced_step(self) -> float:
        """Default RK4 step (s) of a reduced plant: ``REDUCED_OMEGA_STEP`` over its highest
        coupled angular frequency, the largest over crank angles 0, 15, ..., 345 deg
        (it varies with the rod's angle: 5.2 kHz at TDC, 4.9 kHz at 40 deg for
        the default engine)."""
        if self.basis is None:
            raise ValueError("reduced_step is for a reduced plant (reduction='modal')")
        if getattr(self, "_reduced_step", None) is None:
            from .reduction import reduced_coupled_modes

            w2max = 0.0
            for th in np.radians(np.arange(0.0, 360.0, 15.0)):
                q, _ = self.assemble(float(th))
                w2max = max(w2max, float(reduced_coupled_modes(self, q)[0].max()))
            self._reduced_step = self.REDUCED_OMEGA_STEP / math.sqrt(w2max)
        return self._reduced_step

    @property
    def default_projection_deg(self) -> float:
        """Crank degrees between projections onto the closures (and solver restarts)
        that ``simulate`` uses by default: 30 for the rigid plant, 90 for the
        full lumped elastic plant and for a reduced one.

        The full plant's default integrator also projects after any accepted
        step whose closure error exceeds :attr:`default_step_projection_tol`,
        so the chunks no longer hold the drift down and can be long (each
        restart costs a Jacobian, two LU factorisations and a climb of the
        step size). One firing cycle at 1432 rpm, rtol 1e-4, largest closure
        residual at the samples (the physics tests hold it below 1e-9 m):
        15-degree chunks without step projection 7.1e-10 m with load 31 N m
        but 1.1e-8 m without load (6.4 k / 6.6 k right-hand sides); 90-degree
        chunks with step projection at 3e-10 m: 6.3e-10 and 7.7e-10 m (5.6 k /
        6.0 k); 30-degree chunks without it: 2.5e-9 m (5.9 k).

        A reduced plant's RK4 holds the drift by the Baumgarte terms alone:
        one firing cycle at 1432 rpm, largest closure residual at the samples
        1.77e-10 m with 15-degree chunks, 1.58e-10 (30), 1.72e-10 (90),
        2.2e-10 m with no projection over the cycle; modal coordinates q1..q4
        within 9e-6 of their amplitude of the 15-degree run's at 90 degrees
        (the steps per chunk change). 90 degrees: 8 chunks a cycle instead
        of 48, each costing ~0.6 ms of Python (projection, events, dense
        output) - 10 % of a cycle's time at 15 degrees.
        """
        if not self.elastic:
            return 30.0
        return 90.0

    #: closure error (m) above which the full plant's default integrator projects
    #: the state after an accepted step (:attr:`default_projection_deg`)
    STEP_PROJECTION_TOL = 3e-10

    @property
    def default_step_projection_tol(self) -> float | None:
        """Closure error in m above which ``simulate``'s default integrator projects the
        state onto the closures after an accepted step (``SolveIvp(project_tol=)``):
        :attr:`STEP_PROJECTION_TOL` for the full lumped elastic plant, None (no
        step projection) for the rigid and reduced plants."""
        return self.STEP_PROJECTION_TOL if (self.elastic and self.basis is None) else None

    # ------------------------------------------------------- elastic pieces
    def _setup_modes(self) -> None:
        """Crankshaft-alone modes, the modal projections and the damping matrices."""
        from .modes import ModalResult, constrained_modes

        m = self.model
        q0, _ = self.assemble(0.0, 0.0)
        self._q_ref = q0
        crank_dofs = [self.i_crank, self._iv("bearing1_rock")]
        rod_dofs = [self.i_tilt]
        for name, idx in zip(self.elastic_joint_names, self.elastic_joint_indices, strict=True):
            (rod_dofs if name.startswith("rod_") else crank_dofs).append(int(idx))
        crank_dofs = np.array(crank_dofs)
        rod_dofs = np.array(rod_dofs)
        # crankshaft alone: zero the rod's, piston's and shell's inertias
        alone = m.copy()
        for jname in ("rod_big_end", "rod_tilt", "piston", "bearing2_shell_x", "bearing2_shell_z"):
            alone.inertias[P.joint_id(alone, jname)] = P.pin.Inertia.Zero()
        for jname in m.names:
            if jname.startswith("rod_") and jname.endswith("_bending"):
                alone.inertias[P.joint_id(alone, jname)] = P.pin.Inertia.Zero()
        mm = P.mass_matrix(alone, alone.createData(), q0)
        kfull = np.zeros((self.nv, self.nv))
        kfull[self.elastic_joint_indices, self.elastic_joint_indices] = self.joint_stiffness
        jac = self.closure_jacobian(q0)
        g_row = jac[4:5]  # main bearing 2, out-of-plane (y) row
        mc = mm[np.ix_(crank_dofs, crank_dofs)]
        kc = kfull[np.ix_(crank_dofs, crank_dofs)]
        omega, shapes, rigid = constrained_modes(mc, kc, g_row[:, crank_dofs])
        if rigid.sum() != 1:
            raise RuntimeError(f"expected one rigid crankshaft mode, found {rigid.sum()}")
        omega, shapes = omega[~rigid], shapes[~rigid]
        # scale: largest segment rotation (about x or z) = +1
        seg_frames = [i for i, f in enumerate(m.frames) if f.name.startswith("seg")
                      and f.type == P.pin.FrameType.BODY]
        P.forward_kinematics(m, self.data, q0)
        jr = [P.frame_jacobian(m, self.data, q0, fid)[3:][:, crank_dofs] for fid in seg_frames]
        jr = np.vstack(jr)
        for i in range(shapes.shape[0]):
            rot = jr @ shapes[i]
            k = int(np.argmax(np.abs(rot)))
            shapes[i] /= rot[k]
        rigid_vec = np.zeros(crank_dofs.size)
        rigid_vec[0] = 1.0
        mmod = np.einsum("ij,jk,ik->i", shapes, mc, shapes)
        stations = {}
        for name, fid in self.station_frames.items():
            jz = P.frame_jacobian(m, self.data, q0, fid)[5, crank_dofs]
            stations[name] = shapes @ jz
        # strain-energy share that turns the shaft line about K
        names = [n for n in self.elastic_joint_names if not n.startswith("rod_")]
        twist = np.array([(("web" in n) and n.endswith("_bending"))
                          or ((("web" not in n)) and n.endswith("_torsion")) for n in names])
        el = shapes[:, 2:]
        ke = self.joint_stiffness[[self.elastic_joint_names.index(n) for n in names]]
        energy = el**2 * ke
        frac = (energy[:, twist].sum(axis=1)) / energy.sum(axis=1)
        self._modes = ModalResult(omega / (2 * np.pi), shapes, crank_dofs, rigid_vec, stations,
                                  frac, mmod)
        self._p_theta = (rigid_vec @ mc) / (rigid_vec @ mc @ rigid_vec)
        self._p_modes = (shapes @ mc) / mmod[:, None]
        # modal damping: zeta on every crankshaft mode (no mode over-damped)
        zeta = self.params.structural_damping_ratio
        c_c = mc @ shapes.T @ np.diag(2 * zeta * omega / mmod) @ shapes @ mc
        # rod: its own pinned-pinned modes (small end held along K)
        mr = P.mass_matrix(m, self.data, q0)[np.ix_(rod_dofs, rod_dofs)]
        kr = kfull[np.ix_(rod_dofs, rod_dofs)]
        g_rod = jac[2:3, rod_dofs]
        w_r, s_r, rig_r = constrained_modes(mr, kr, g_rod)
        w_r, s_r = w_r[~rig_r], s_r[~rig_r]  # unit modal mass
        c_r = mr @ s_r.T @ np.diag(2 * zeta * w_r) @ s_r @ mr
        self._rod_shapes, self._rod_dofs = s_r, rod_dofs
        self._crank_alone = (mc, kc, g_row[:, crank_dofs])
        self.rod_frequencies_hz = w_r / (2 * np.pi)
        damp = np.zeros((self.nv, self.nv))
        damp[np.ix_(crank_dofs, crank_dofs)] = c_c
        damp[np.ix_(rod_dofs, rod_dofs)] = c_r
        self._damping = damp
        self._damped_dofs = np.concatenate([crank_dofs, rod_dofs])

    def modes(self):
        """Crankshaft modes on its bearings (:class:`~crank_slider.modes.ModalResult`)."""
        if not self.elastic:
            raise ValueError("the rigid plant has no elastic modes; use elastic=True")
        return self._modes

    def station_angles(self, q: np.ndarray) -> dict[str, float]:
        """Absolute rotation about K (rad, cumulative) at the sensor stations."""
        m, d = self.model, self.data
        P.forward_kinematics(m, d, q)
        P.update_frames(m, d)
        return {name: self._station_angle_cached(q, fid)
                for name, fid in self.station_frames.items()}

    def _station_angle_cached(self, q, fid) -> float:
        """Rotation about K of frame ``fid`` from the current frame placements."""
        root = float(q[self.i_crank])
        c, s = np.cos(root), np.sin(root)
        r = self.data.oMf[fid].rotation
        # (Rz(root)^T R) entries [1, 0] and [0, 0]
        r10 = -s * r[0, 0] + c * r[1, 0]
        r00 = c * r[0, 0] + s * r[1, 0]
        return root + float(np.arctan2(r10, r00))

    def station_rates(self, q: np.ndarray, v: np.ndarray) -> dict[str, float]:
        """Angular velocity about K (rad/s) at the sensor stations."""
        m, d = self.model, self.data
        P.joint_jacobians(m, d, q)
        return {name: float(P.frame_jacobian_cached(m, d, fid)[5] @ v)
                for name, fid in self.station_frames.items()}

    def station_accelerations(self, q: np.ndarray, v: np.ndarray, a: np.ndarray
                              ) -> dict[str, float]:
        """Angular acceleration about K (rad/s^2) at the sensor stations."""
        m, d = self.model, self.data
        P.forward_kinematics(m, d, q, v, a)
        return {name: float(P.frame_acceleration(m, d, fid).angular[2])
                for name, fid in self.station_frames.items()}

    # ------------------------------------------------------------------ forces
    def station_kinematics(self, q: np.ndarray, *, fill_data: bool = True
                           ) -> StationKinematics:
        """One kinematics pass at ``q``: the stations' angles and angular-velocity rows.

        Runs Pinocchio's kinematics and joint Jacobians once; the forces, the
        gas pressure's crank angle and the sensors of the same state read
        from the result (and from ``data``, which holds this pass afterwards:
        frame placements at ``q``).

        Parameters
        ----------
        q : ndarray, shape (nq,)
            Joint positions (rad, m).
        fill_data : bool
            True (default): the Pinocchio pass, ``data`` holds it afterwards.
            False: the same numbers (to round-off) from a compiled pass over
            the crankshaft chain alone (:mod:`crank_slider._kinematics`),
            ``data`` untouched; 6-7 times cheaper (17-40 us against 110-230
            us a call on the project's 2-core machines). Where numba is
            missing, the Pinocchio pass either way.
        """
        if not self.elastic:
            th = float(q[self.i_crank])
            return StationKinematics(self._rigid_jz, np.full(len(STATIONS), th))
        if not fill_data and compiled_kernel() is not None:
            return StationKinematics(*self._chain.evaluate(q))
        m, d = self.model, self.data
        P.joint_jacobians(m, d, q)
        # a station's angular velocity (world axes) is the sum of the world
        # joint-Jacobian columns of the joints supporting it: one read of
        # the joint Jacobians instead of a frame Jacobian per station
        jz = P.joint_jacobians_world(d)[5] * self._station_support
        ang = np.empty(len(STATIONS))
        root = float(q[self.i_crank])
        c, s = math.cos(root), math.sin(root)
        for k, fid in enumerate(self._station_ids):
            r = d.oMf[fid].rotation
            # rotation about K relative to the root: (Rz(root)^T R) [1, 0], [0, 0]
            ang[k] = root + math.atan2(-s * r[0, 0] + c * r[1, 0], c * r[0, 0] + s * r[1, 0])
        return StationKinematics(jz, ang)

    def throw_angle(self, q: np.ndarray) -> float:
        """Angle of the crank throw (where the piston kinematics are), rad, cumulative."""
        if not self.elastic:
            return float(q[self.i_crank])
        P.forward_kinematics(self.model, self.data, q)
        P.update_frames(self.model, self.data)
        return self._station_angle_cached(q, self.station_frames["pin"])

    def _applied_scalars(self, kin: StationKinematics, v: np.ndarray, p_gas: float,
                         t_load: float, friction: bool
                         ) -> tuple[FrictionComponents, float, np.ndarray]:
        """(friction terms, piston force along I in N, torques at the stations in N m).

        The one place where each applied force is put where the paper
        applies it (eq. 6-7): gas and the ring and skirt friction on the
        piston; load at the flywheel; valve train at the crank gear;
        auxiliaries and loaded bearings half at each main journal. Computed
        by :func:`crank_slider.force_kernels.piston_scalars` (compiled when
        numba is there).
        """
        _, s, fric = self._force_scalars(kin, v, p_gas, t_load, friction)
        return fric, float(s[FK.OUT_F_PISTON]), s[FK.OUT_TORQUES:FK.OUT_FRICTION]

    def _force_scalars(self, kin: StationKinematics, v: np.ndarray, p_gas: float,
                       t_load: float, friction: bool
                       ) -> tuple[np.ndarray, np.ndarray, FrictionComponents]:
        """(consts, the kernels' scalars (N_OUT,), friction terms) at one state."""
        consts, compiled = self._kernel_consts(friction)
        if compiled:
            s = FK.kernel("piston_scalars")(consts, float(p_gas), float(t_load),
                                            float(kin.angles[_PIN]), float(kin.jz[_PIN] @ v),
                                            float(v[self.i_piston]), np.empty(FK.N_OUT))
            return consts, s, self._scalars_friction(s, friction)
        fric, f_piston, torques = self._applied_scalars_python(kin, v, p_gas, t_load, friction)
        s = np.empty(FK.N_OUT)
        s[FK.OUT_P_GAS], s[FK.OUT_T_LOAD], s[FK.OUT_F_PISTON] = p_gas, t_load, f_piston
        s[FK.OUT_TORQUES:FK.OUT_FRICTION] = torques
        s[FK.OUT_FRICTION:] = list(fric)
        return consts, s, fric

    @staticmethod
    def _scalars_friction(s: np.ndarray, friction: bool) -> FrictionComponents:
        if not friction:
            return _NO_FRICTION
        return FrictionComponents(*s[FK.OUT_FRICTION:FK.N_OUT].tolist())

    def _applied_scalars_python(self, kin: StationKinematics, v: np.ndarray, p_gas: float,
                                t_load: float, friction: bool
                                ) -> tuple[FrictionComponents, float, np.ndarray]:
        """:meth:`_applied_scalars` through friction_components (friction parameters
        the kernels cannot take: numpy floats other than float64)."""
        p = self.params
        v_p = float(v[self.i_piston])
        if friction:
            fric = friction_components(p.friction, bore=p.bore,
                                       journal_diameter=p.journal_diameter,
                                       crank_radius=p.crank_radius,
                                       theta=float(kin.angles[_PIN]),
                                       theta_dot=float(kin.jz[_PIN] @ v),
                                       piston_velocity=v_p, pressure=p_gas)
        else:
            fric = _NO_FRICTION
        f_piston = -p_gas * self._area + fric.ring_boundary + fric.ring_viscous + fric.skirt
        half = 0.5 * (fric.auxiliaries + fric.loaded_bearings)
        torques = np.array([fric.valve_train, half, half, -t_load, 0.0])
        return fric, f_piston, torques

    def _kernel_consts(self, friction: bool) -> tuple[np.ndarray, bool]:
        """(the force kernels' constant slots of this engine without gas or load, whether
        the friction compiles); cached. Friction parameters the kernels cannot take
        (numpy floats other than float64) leave only the area in the slots."""
        cache = self.__dict__.setdefault("_kernel_consts_cache", {})
        key = bool(friction)
        if key not in cache:
            try:
                c, ok = FK.plant_consts(self.params, friction=key, area=self._area), True
            except FK.ForcingNotCompilable:
                c, ok = np.zeros(FK.N_CONSTS), False
                c[FK.C_AREA] = self._area
            c.setflags(write=False)  # read-only, as CompiledForcing.consts: one signature
            cache[key] = (c, ok)
        return cache[key]

    def force_arrays(self) -> tuple[np.ndarray, ...]:
        """What the force kernels read of the plant besides the state (cached).

        Returns
        -------
        k_idx : ndarray of int64, shape (nk,)
            Compliant joints (``elastic_joint_indices``).
        k : ndarray, shape (nk,)
            Their stiffness, N m/rad or N/m.
        c_mat : ndarray, shape (nv, nv)
            Structural damping matrix, N m s/rad and N s/m (zeros if rigid).
        crank_idx, crank_w : ndarray, shape (nc,)
            :meth:`crank_projection` (int64 indices, float weights).
        """
        arrays = self.__dict__.get("_force_arrays")
        if arrays is None:
            c_idx, c_w = self.crank_projection()
            c_mat = self._damping if self._damping is not None else np.zeros((self.nv, self.nv))
            arrays = tuple(np.ascontiguousarray(a) for a in (
                np.asarray(self.elastic_joint_indices, dtype=np.int64),
                np.asarray(self.joint_stiffness, dtype=float), np.asarray(c_mat, dtype=float),
                np.asarray(c_idx, dtype=np.int64), np.asarray(c_w, dtype=float)))
            self._force_arrays = arrays
        return arrays

    def _elastic_forces(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(spring, damping) generalized forces, shape (nv,) each (zeros if rigid)."""
        springs = np.zeros(self.nv)
        if not self.elastic:
            return springs, springs.copy()
        idx = self.elastic_joint_indices
        springs[idx] = -self.joint_stiffness * q[idx]
        return springs, -(self._damping @ v)

    def applied_forces(self, q: np.ndarray, v: np.ndarray, p_gas: float, t_load: float, *,
                       friction: bool = True, kinematics: StationKinematics | None = None
                       ) -> tuple[np.ndarray, np.ndarray, FrictionComponents]:
        """Generalized forces and the power of each force: the right-hand side's inputs.

        The fast companion of :meth:`generalized_forces` (same forces, no
        per-part vectors), through the force kernels
        (:func:`~crank_slider.force_kernels.piston_scalars` and
        :func:`~crank_slider.force_kernels.assemble_forces`, compiled when
        numba is there).

        Parameters
        ----------
        q, v : ndarray, shape (nq,), (nv,)
            State (rad, m; rad/s, m/s).
        p_gas : float
            Pressure difference across the piston in Pa.
        t_load : float
            Load torque in N m at the flywheel, positive resisting rotation.
        friction : bool
            False sets every friction term to zero.
        kinematics : StationKinematics, optional
            The state's :meth:`station_kinematics`, if already computed.

        Returns
        -------
        tau : ndarray, shape (nv,)
            Generalized forces (N m, N), gravity excluded; springs and
            damping included.
        power : ndarray, shape (len(WORK_NAMES),)
            Power of each force in W, in the order of ``WORK_NAMES`` (gas,
            load, each friction term, damping).
        fric : FrictionComponents
        """
        kin = self.station_kinematics(q) if kinematics is None else kinematics
        consts, s, fric = self._force_scalars(kin, v, p_gas, t_load, friction)
        tau, power = self.assemble_forces(q, v, kin, s, consts)
        return tau, power, fric

    def assemble_forces(self, q: np.ndarray, v: np.ndarray, kin: StationKinematics,
                        scalars: np.ndarray, consts: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """(tau (nv,), power (9,)) from the force kernels' scalars at one state
        (:func:`crank_slider.force_kernels.assemble_forces`; ``consts`` gives the
        piston area)."""
        k_idx, k, c_mat, _, _ = self.force_arrays()
        tau = np.empty(self.nv)
        power = np.empty(9)
        FK.kernel("assemble_forces")(consts, scalars, np.ascontiguousarray(q, dtype=float),
                                     np.ascontiguousarray(v, dtype=float),
                                     np.ascontiguousarray(kin.jz), k_idx, k, c_mat,
                                     self.i_piston, tau, power)
        return tau, power

    def generalized_forces(self, q: np.ndarray, v: np.ndarray, p_gas: float, t_load: float,
                           *, friction: bool = True,
                           kinematics: StationKinematics | None = None
                           ) -> tuple[np.ndarray, dict[str, np.ndarray], FrictionComponents]:
        """Generalized forces (gravity excluded) and their parts.

        Parameters
        ----------
        q, v : ndarray
            State.
        p_gas : float
            Pressure difference across the piston in Pa (positive pushes it
            towards the crank).
        t_load : float
            Load torque in N m at the flywheel, positive resisting rotation.
        friction : bool
            False sets every friction term to zero.
        kinematics : StationKinematics, optional
            The state's :meth:`station_kinematics`, if already computed.

        Returns
        -------
        tau : ndarray, shape (nv,)
        parts : dict of ndarray
            ``gas``, ``load``, ``springs``, ``damping`` and each friction term
            (``ring_boundary``, ``ring_viscous``, ``skirt``, ``valve_train``,
            ``auxiliaries``, ``loaded_bearings``) as generalized forces.
            Torques act where the paper applies them (eq. 6-7): load at the
            flywheel, auxiliaries and loaded bearings half at each main
            journal, the valve train at the crank gear.
        fric : FrictionComponents
            The friction forces (N) and torques (N m) themselves.
        """
        nv = self.nv
        kin = self.station_kinematics(q) if kinematics is None else kinematics
        fric, _, torques = self._applied_scalars(kin, v, p_gas, t_load, friction)
        jz = kin.jz
        parts: dict[str, np.ndarray] = {}
        gas = np.zeros(nv)
        gas[self.i_piston] = -p_gas * self._area
        parts["gas"] = gas
        parts["load"] = torques[_FLYWHEEL] * jz[_FLYWHEEL]
        for name in ("ring_boundary", "ring_viscous", "skirt"):
            f = np.zeros(nv)
            f[self.i_piston] = getattr(fric, name)
            parts[name] = f
        parts["valve_train"] = float(fric.valve_train) * jz[_GEAR]
        half = 0.5 * (jz[_J1] + jz[_J2])
        parts["auxiliaries"] = float(fric.auxiliaries) * half
        parts["loaded_bearings"] = float(fric.loaded_bearings) * half
        if self.elastic:
            parts["springs"], parts["damping"] = self._elastic_forces(q, v)
        tau = sum(parts.values())
        return tau, parts, fric

    # ------------------------------------------------- linearised dynamics
    def stiffness_matrix(self) -> np.ndarray:
        """Joint stiffness matrix K, (nv, nv), N m/rad and N/m (zeros if rigid)."""
        k = np.zeros((self.nv, self.nv))
        k[self.elastic_joint_indices, self.elastic_joint_indices] = self.joint_stiffness
        return k

    def damping_matrix(self) -> np.ndarray:
        """Structural damping matrix C, (nv, nv), N m s/rad and N s/m (zeros if rigid)."""
        return np.zeros((self.nv, self.nv)) if self._damping is None else self._damping.copy()

    def constrained_inverse_mass(self, q: np.ndarray) -> np.ndarray:
        """A = M^-1 - M^-1 G^T (G M^-1 G^T)^-1 G M^-1 at ``q``, shape (nv, nv).

        The map from generalized forces to joint accelerations under the
        closures (G the closure Jacobian): da/dtau of the constrained
        dynamics. Its block on the independent joints is the inverse of the
        reduced mass matrix S^T M S.
        """
        import scipy.linalg as sla

        if self.basis is not None:
            from .reduction import reduced_constrained_inverse_mass

            return reduced_constrained_inverse_mass(self, q)
        m = self.mass_matrix(q)
        g = self.closure_jacobian(q)
        c = sla.cho_factor(m)
        mi_gt = sla.cho_solve(c, g.T)
        schur = g @ mi_gt
        mi = sla.cho_solve(c, np.eye(self.nv))
        return mi - mi_gt @ np.linalg.solve(schur, mi_gt.T)

    def _kkt_inverse_mass(self, q: np.ndarray) -> np.ndarray:
        """:meth:`constrained_inverse_mass` of the full plant from Pinocchio's own
        factorisation of the closures' KKT matrix (one ``constraintDynamics`` at
        q, then the inverse of ``data.constraint_chol``; its constraint block
        comes first), shape (nv, nv).

        Differs from the exact A by the solver's regularisation mu (1e-9):
        2.9e-11 of max |A| at 63 deg; 3.6 times cheaper (0.72 against 2.6 ms
        a call, same process, one BLAS thread). For the modal Jacobian, where
        that difference is far below the Jacobian's own approximation.
        Overwrites ``data`` (the next right-hand side recomputes it).
        """
        if self.basis is not None:
            return self.constrained_inverse_mass(q)
        zero = np.zeros(self.nv)
        P.constraint_dynamics(self.model, self.data, q, zero, zero, self.constraint_models,
                              self.constraint_datas, self.prox)
        kinv = P.constraint_cholesky_inverse(self.data)
        nc = kinv.shape[0] - self.nv
        return kinv[nc:, nc:]

    def crank_projection(self) -> tuple[np.ndarray, np.ndarray]:
        """(indices, weights) with theta = weights @ q[indices] (rad), the rigid crank angle.

        The same weights give theta_dot from v and theta_ddot from a. For
        the elastic plant theta is the mass-weighted mean rotation of the
        crankshaft (as :meth:`observe`); for the rigid plant the crank joint.
        """
        if not self.elastic:
            return np.array([self.i_crank]), np.array([1.0])
        return self._modes.dofs.copy(), self._p_theta.copy()


_NO_FRICTION = FrictionComponents(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _rebuild(description: PlantDescription) -> CrankSlider:
    return description.build()

FRICTION_TERMS = ("ring_boundary", "ring_viscous", "skirt", "valve_train", "auxiliaries",
                  "loaded_bearings")
