"""Component-mode (Ritz) reduction of the elastic plant: the same Pinocchio model, fewer DOF.

``CrankSlider(params, elastic=True, reduction="modal")`` keeps the lumped
Pinocchio model of the full plant and restricts its motion to a constant
subspace of joint space,

    q = T z,   v = T z_dot,   a = T z_ddot,

(every joint of the model is a revolute or prismatic joint with nq = nv, so
q0 = 0 is the undeflected reference and the map is linear). The columns of
T are

* a unit column for each joint that is not compliant: the crank rotation,
  main bearing 1's rocking joint, bearing 2's floating shell, the rod's two
  rigid angles and the piston. Every closure row keeps the joint that moves
  it (``plant.dependent``), so the closure Jacobian restricted to the
  subspace has full row rank and the loop closures stay exact constraints;
* the first ``crank_modes`` modes of the crankshaft alone on its bearings
  (:meth:`CrankSlider.modes`), restricted to the compliant crankshaft
  joints (their crank-rotation and rocking parts are spanned by the unit
  columns);
* the first ``rod_modes`` pinned-pinned modes of the rod, restricted to the
  rod's bending joints;
* static correction shapes (``static_correction="pin"``, the default): the
  crankshaft's quasi-static deflection under a unit in-plane force at the
  crank pin (inertia relief against the rigid rotation), made mass-orthogonal
  to the retained modes: what the truncated modes would add under the rod
  force (a load direction the lumping cannot deflect adds no shape).

The equations of motion are those of the full model restricted by T:
``T^T M(q) T z_ddot + T^T h(q, v) = T^T tau + (G T)^T lambda`` with M from
Pinocchio's CRBA, h from its nonlinear effects, tau the same applied forces,
springs and damping as the full plant, and the closure ``G T z_ddot +
gamma = -Kd G v - Kp e`` (the same Baumgarte gains). Because it is a
Lagrangian model restricted to a subspace, its energy balance and closure
residual are exact in the same sense as the full plant's; states stay
full-size joint vectors, so sensors, signals, the viewer and the observer
read them unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import scipy.linalg as sla

from . import _pin as P

_gesv = sla.lapack.dgesv

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider

__all__ = ["ModalReduction", "ReducedBasis", "build_basis", "reduced_dynamics",
           "reduced_dynamics_reference",
           "reduced_coupled_modes"]

StaticCorrection = Literal["none", "pin"]
Form = Literal["auto", "exact", "floating"]


@dataclass(frozen=True)
class ModalReduction:
    """How the reduced plant is built (immutable, picklable; part of the plant description).

    Parameters
    ----------
    crank_modes : int
        Crankshaft modes retained, 1..64 and at most the lumping's (default 5: up to 3.4 kHz for the
        default engine; the coupled frequencies below 4.1 kHz within 0.3 %,
        issue 12).
    rod_modes : int
        Rod bending modes retained, 0..32 and at most the rod's compliant joints
        (default 0 since issue 12's second round: the rod's first bending mode is at
        4.1 kHz, above the 3 kHz the reduction must resolve, and keeping it moved none
        of the accuracy figures against the full plant or DOP853 (y1 - theta, q1..q4
        at 700 and 1432 rpm equal to 3 digits, measured) while costing a column:
        4 % of a right-hand side). Pass ``rod_modes=1`` for the previous default.
    static_correction : {"pin", "none"}
        "pin" (default): add the crankshaft's static deflection shape under
        an in-plane crank-pin force (the tangential one; the radial one
        deflects nothing in this lumping), mass-orthogonal to the retained
        modes. Measured at 1432 rpm, one firing cycle, against the full
        plant: RMS of y1 - theta off by 0.8 % without it, 0.01 % with it;
        the fifth coupled frequency 1.8 % high without, 0.09 % with; it adds
        one coordinate and a 4.9 kHz mode (the highest, which sets the
        explicit step).
    form : {"auto", "exact", "floating"}
        The compiled right-hand side of the reduced plant's default RK4 loop
        (:class:`~crank_slider.reduced_kernel.ReducedKernel`; :meth:`form_for`
        says which one a reduction runs on a plant). "auto" (default since issue 12's
        seventh round): "floating" for the basis its kernel is built and tested
        for (``rod_modes=0``, ``crank_modes=5``, ``static_correction="pin"``,
        the defaults) on the default lumping (``ElasticSpec()``), "exact" for
        any other. "exact": the restricted equations
        on the 52-joint lumped tree
        (:func:`~crank_slider.reduced_kernel.reduced_rhs`; the default before,
        ``ModalReduction(form="exact")`` gives it back). "floating": the
        same model with the crankshaft in the crank frame, to second order in
        its small coordinates (:mod:`crank_slider.floating_kernel`,
        coefficients by :mod:`crank_slider.floating_frame`): max |Mz - Mz_exact|
        / max |Mz| 1.2e-7 and bias forces 8.8e-4 of their largest, measured at
        a 1432 rpm cycle's states (tests/test_floating_plant.py), and a
        right-hand side 1.5-1.6x cheaper (``benchmarks/bench_realtime.py
        --reduced-only --form both``); results differ from the exact form's at
        the 1e-4 level (README, "Speed", the floating-frame form's entry). "floating"
        asked for explicitly needs
        ``rod_modes=0`` (its tail merges the rod's bending bodies) and, for now,
        the default basis (``crank_modes=5``, ``static_correction="pin"``: the
        only one its kernel is tested on). The Python right-hand side
        (``forward_dynamics``, ``simulate(method="DOP853")``) and a forcing that
        does not compile (``stats["compiled"]`` False) run the exact form.
    """

    crank_modes: int = 5
    rod_modes: int = 0
    static_correction: StaticCorrection = "pin"
    form: Form = "auto"

    def __post_init__(self) -> None:
        for name, lo, hi in (("crank_modes", 1, 64), ("rod_modes", 0, 32)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
                raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
        if self.static_correction not in ("none", "pin"):
            raise ValueError("static_correction must be 'none' or 'pin', got "
                             f"{self.static_correction!r}")
        if self.form not in ("auto", "exact", "floating"):
            raise ValueError(f"form must be 'auto', 'exact' or 'floating', got {self.form!r}")
        if self.form == "floating" and self.rod_modes != 0:
            raise ValueError("form='floating' needs rod_modes=0 (its tail merges the rod's "
                             f"bending bodies), got rod_modes={self.rod_modes}")
        if self.form == "floating" and (self.crank_modes, self.static_correction) != (5, "pin"):
            raise ValueError("form='floating' is built and tested for the default basis only: "
                             "crank_modes=5, static_correction='pin', got crank_modes="
                             f"{self.crank_modes}, static_correction="
                             f"{self.static_correction!r}")

    def form_for(self, spec=None) -> str:
        """"exact" or "floating": the right-hand side the compiled loop runs on a plant
        lumped by ``spec`` (an ``ElasticSpec``; None: the default one), ``form`` with
        "auto" resolved: "floating" for the default basis on the default lumping (the
        only ones its kernel is tested on), else "exact"."""
        if self.form != "auto":
            return self.form
        from .urdf import ElasticSpec

        default = ((self.crank_modes, self.rod_modes, self.static_correction) == (5, 0, "pin")
                   and (spec is None or spec == ElasticSpec()))
        return "floating" if default else "exact"

    @property
    def kernel_form(self) -> str:
        """:meth:`form_for` the default lumping."""
        return self.form_for(None)

    def __str__(self) -> str:
        sc = "" if self.static_correction == "none" else f" + static {self.static_correction}"
        fo = "" if self.kernel_form == "exact" else f", {self.kernel_form} form"
        return f"modal ({self.crank_modes} crank + {self.rod_modes} rod modes{sc}{fo})"

    @classmethod
    def coerce(cls, reduction) -> ModalReduction | None:
        """None, "modal" (the defaults) or a ModalReduction."""
        if reduction is None or isinstance(reduction, cls):
            return reduction
        if isinstance(reduction, str) and reduction == "modal":
            return cls()
        raise ValueError(f"reduction must be None, 'modal' or a ModalReduction, got {reduction!r}")


@dataclass(frozen=True)
class ReducedBasis:
    """The constant Ritz basis of a reduced plant.

    Attributes
    ----------
    T : ndarray, shape (nv, nr)
        Joint coordinates per reduced coordinate (rad or m per unit).
    T_pinv : ndarray, shape (nr, nv)
        A left inverse (T_pinv @ T = I): z = T_pinv @ q for q in the subspace.
    names : tuple of str
        One per column: a joint name, ``crank_mode_<i>``, ``rod_mode_<i>``
        or ``static_pin_<i>``.
    independent, dependent : ndarray of int
        Columns that are independent coordinates (crank, modal amplitudes)
        and those the closures determine (the plant's dependent joints).
    """

    T: np.ndarray
    T_pinv: np.ndarray
    names: tuple[str, ...]
    independent: np.ndarray
    dependent: np.ndarray

    @property
    def nr(self) -> int:
        return int(self.T.shape[1])


def build_basis(plant: CrankSlider, spec: ModalReduction) -> ReducedBasis:
    """The Ritz basis of ``spec`` for the (full, elastic) ``plant``'s model."""
    nv = plant.nv
    compliant = set(int(i) for i in plant.elastic_joint_indices)
    unit = [i for i in range(nv) if i not in compliant]
    md = plant.modes()
    dofs = md.dofs
    crank_el = np.array([k for k, i in enumerate(dofs) if int(i) in compliant])
    if spec.crank_modes > md.shapes.shape[0]:
        raise ValueError(f"crank_modes must be at most {md.shapes.shape[0]} for this lumping, "
                         f"got {spec.crank_modes}")
    cols, names = [], []
    for i in unit:
        c = np.zeros(nv)
        c[i] = 1.0
        cols.append(c)
        names.append(plant.model.names[_joint_of_v(plant, i)])
    for k in range(spec.crank_modes):
        c = np.zeros(nv)
        c[dofs[crank_el]] = md.shapes[k, crank_el]
        cols.append(c)
        names.append(f"crank_mode_{k + 1}")
    rod_shapes = plant._rod_shapes  # (n_rod_modes, rod dofs), rod dofs[0] = tilt
    rod_dofs = plant._rod_dofs
    if spec.rod_modes > rod_shapes.shape[0]:
        raise ValueError(f"rod_modes must be at most {rod_shapes.shape[0]} for this lumping, "
                         f"got {spec.rod_modes}")
    for k in range(spec.rod_modes):
        c = np.zeros(nv)
        s = rod_shapes[k, 1:]
        c[rod_dofs[1:]] = s / s[np.argmax(np.abs(s))]
        cols.append(c)
        names.append(f"rod_mode_{k + 1}")
    if spec.static_correction == "pin":
        for axis, shape in enumerate(_pin_static_shapes(plant, spec.crank_modes)):
            c = np.zeros(nv)
            c[dofs[crank_el]] = shape[crank_el]
            cols.append(c)
            names.append(f"static_pin_{axis + 1}")
    t = np.column_stack(cols)
    t_pinv = np.linalg.pinv(t)
    dep = np.array([unit.index(int(i)) for i in plant.dependent])
    ind = np.array([j for j in range(t.shape[1]) if j not in set(dep)])
    return ReducedBasis(t, t_pinv, tuple(names), ind, dep)


def _joint_of_v(plant: CrankSlider, iv: int) -> int:
    m = plant.model
    for j in range(1, m.njoints):
        if m.joints[j].idx_v == iv:
            return j
    raise KeyError(iv)  # pragma: no cover


def _pin_static_shapes(plant: CrankSlider, n_kept: int) -> list[np.ndarray]:
    """Static deflection of the crankshaft alone (over ``modes().dofs``) under a unit
    in-plane force at the crank pin along world x and y, with inertia relief
    (the rigid rotation's d'Alembert load) and the retained modes removed
    (mass-orthogonal), each scaled to a largest entry of 1."""
    md = plant.modes()
    dofs = md.dofs
    m_c, k_c, g_c = plant._crank_alone
    q0 = plant._q_ref
    m, d = plant.model, plant.data
    P.forward_kinematics(m, d, q0)
    P.update_frames(m, d)
    jpin = P.frame_jacobian(m, d, q0, plant.station_frames["pin"])[:3][:, dofs]
    null = sla.null_space(np.atleast_2d(g_c)) if g_c.size else np.eye(dofs.size)
    rigid = md.rigid
    out = []
    for axis in (0, 1):
        f = jpin[axis].copy()
        # inertia relief: remove the load's component that accelerates the rigid rotation
        f -= m_c @ rigid * (rigid @ f) / (rigid @ m_c @ rigid)
        kr = null.T @ k_c @ null
        # the rigid rotation is in the null space of K: solve in its complement
        x = null @ np.linalg.lstsq(kr, null.T @ f, rcond=None)[0]
        x -= rigid * (rigid @ m_c @ x) / (rigid @ m_c @ rigid)
        for i in range(n_kept):
            phi = md.shapes[i]
            x -= phi * (phi @ m_c @ x) / md.modal_masses[i]
        scale = float(np.max(np.abs(x)))
        # a load the lumping cannot deflect (the radial pin force: no in-plane
        # bending joints) or one the retained modes already span adds nothing
        if scale > 1e-9 * float(np.max(np.abs(f))) / float(np.max(np.diag(k_c))):
            out.append(x / x[np.argmax(np.abs(x))])
    return out


def reduced_dynamics(plant: CrankSlider, q: np.ndarray, v: np.ndarray, tau: np.ndarray, *,
                     kinematics_ready: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Joint accelerations (nv,) and closure forces (rows,) of the reduced plant.

    Solves ``[Mz  Gz^T; Gz 0] [z_ddot; -lambda] = [T^T (tau - h); b]`` with
    Mz = T^T M T, h the nonlinear effects (gravity included), Gz = G T and
    b = -gamma - Kd G v - Kp e the closures' stabilised acceleration
    condition. Computed by the compiled kernels of
    :mod:`crank_slider.tree_kernel` on the plant's own Pinocchio model (the
    same code as the compiled RK4 loop's right-hand side: one definition);
    :func:`reduced_dynamics_reference` is the same through Pinocchio's
    algorithms, the tests' reference.

    Parameters
    ----------
    q, v : ndarray, shape (nv,)
        State in the subspace (rad, m; rad/s, m/s).
    tau : ndarray, shape (nv,)
        Generalized forces, gravity excluded (N m, N).
    kinematics_ready : bool
        Accepted for compatibility (the kernels run their own kinematics pass).
    """
    from .reduced_kernel import tree_arrays
    from .tree_kernel import dynamics_at, new_work

    tr = tree_arrays(plant)
    scratch = plant.__dict__.get("_tree_scratch")
    if scratch is None:
        nr, nc3 = int(tr.ints[1]), 3 * int(tr.ints[2])
        scratch = (new_work(tr), np.zeros(plant.nv), np.zeros(nr), np.zeros(nc3))
        plant.__dict__["_tree_scratch"] = scratch
    w, hj, zdd, lam = scratch
    t = plant.basis.T
    info = dynamics_at(tr, w, hj, np.ascontiguousarray(q, dtype=float),
                       np.ascontiguousarray(v, dtype=float), t.T @ tau, zdd, lam)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular reduced KKT matrix (pivot {info}) at "
                                    f"crank angle {float(q[plant.i_crank]):.6g} rad")
    return t @ zdd, lam.copy()


def reduced_dynamics_reference(plant: CrankSlider, q: np.ndarray, v: np.ndarray, tau: np.ndarray, *,
                     kinematics_ready: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reduced_dynamics` through Pinocchio (CRBA, NLE, frame Jacobians, LAPACK gesv):
    the reference the tests check the compiled kernels against (not used by the plant).

    Solves ``[Mz  Gz^T; Gz 0] [z_ddot; -lambda] = [T^T (tau - h); b]`` with
    Mz = T^T M T (CRBA), h the nonlinear effects, Gz = G T and b = -gamma -
    Kd G v - Kp e the closures' stabilised acceleration condition.

    Parameters
    ----------
    q, v : ndarray, shape (nv,)
        State in the subspace (rad, m; rad/s, m/s).
    tau : ndarray, shape (nv,)
        Generalized forces, gravity excluded (N m, N).
    kinematics_ready : bool
        ``plant.data`` already holds the kinematics and joint Jacobians at q
        (after :meth:`CrankSlider.station_kinematics`).
    """
    basis = plant.basis
    m, d = plant.model, plant.data
    if not kinematics_ready:
        P.joint_jacobians(m, d, q)
    res, g = plant._closure_from_frames(jacobian=True)
    t = basis.T
    mz = t.T @ (P.mass_matrix_fast(m, d, q) @ t)
    h = P.nonlinear_effects(m, d, q, v)
    P.forward_kinematics(m, d, q, v, plant._zero_v)  # velocities, accelerations at a = 0
    gamma = plant._closure_drift_from_data()
    gz = g @ t
    kp, kd = plant.description.baumgarte
    rhs_c = -gamma - kd * (g @ v) - kp * res
    nr, nc = t.shape[1], g.shape[0]
    kkt = np.zeros((nr + nc, nr + nc))
    kkt[:nr, :nr] = mz
    kkt[:nr, nr:] = gz.T
    kkt[nr:, :nr] = gz
    # LAPACK's gesv directly: half the cost of np.linalg.solve's checks at this size
    _, _, sol, info = _gesv(kkt, np.concatenate([t.T @ (tau - h), rhs_c]))
    if info != 0:
        raise np.linalg.LinAlgError(f"singular reduced KKT matrix (gesv info {info}) at "
                                    f"crank angle {float(q[plant.i_crank]):.6g} rad")
    return t @ sol[:nr], sol[nr:]


def reduced_frame(plant: CrankSlider, q: np.ndarray):
    """(E, L, M_ii, K_ii) of the reduced plant at q: independent-coordinate increments
    to joint increments E (nv, ni), joint vectors to independent coordinates L
    (ni, nv), the mass and stiffness matrices on the independent coordinates
    (closures eliminated)."""
    basis = plant.basis
    t = basis.T
    g = plant.closure_jacobian(q) @ t
    ind, dep = basis.independent, basis.dependent
    s = np.zeros((t.shape[1], ind.size))
    s[ind, np.arange(ind.size)] = 1.0
    s[dep] = -np.linalg.solve(g[:, dep], g[:, ind])
    mz = t.T @ plant.mass_matrix(q) @ t
    kz = t.T @ plant.stiffness_matrix() @ t
    m_ii = s.T @ mz @ s
    k_ii = s.T @ kz @ s
    return t @ s, basis.T_pinv[ind], 0.5 * (m_ii + m_ii.T), 0.5 * (k_ii + k_ii.T)


def reduced_coupled_modes(plant: CrankSlider, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(omega^2 ascending (1/s^2), shapes (ni, n) with unit modal mass) of the reduced
    closed-loop plant linearised at q, on its independent coordinates."""
    _, _, m_ii, k_ii = reduced_frame(plant, q)
    w2, phi = sla.eigh(k_ii, m_ii)
    return np.clip(w2, 0.0, None), phi


def reduced_constrained_inverse_mass(plant: CrankSlider, q: np.ndarray) -> np.ndarray:
    """T A_z T^T (nv, nv): generalized forces to joint accelerations under the closures,
    within the subspace (A_z the constrained inverse of T^T M T)."""
    t = plant.basis.T
    mz = t.T @ plant.mass_matrix(q) @ t
    gz = plant.closure_jacobian(q) @ t
    c = sla.cho_factor(mz)
    mi_gt = sla.cho_solve(c, gz.T)
    mi = sla.cho_solve(c, np.eye(t.shape[1]))
    az = mi - mi_gt @ np.linalg.solve(gz @ mi_gt, mi_gt.T)
    return t @ az @ t.T
