"""The floating-frame (crank-frame Taylor) form of the reduced plant, built from the plant's
own Pinocchio model: the constant and first/second-order coefficients and a small "tail"
tree for the bodies that move far from the crank frame.

The reduced coordinates z (nr, ``plant.basis``) split into

* z0: the crank rotation (root joint, RZ through the world origin). The crankshaft's
  kinetic energy does not depend on it (rotation about the root axis);
* zc = z[CI] (n_small = len(CI)): every column of the basis acting on the crankshaft's
  joints except "crank", in basis order: bearing1_rock, crank modes 1..crank_modes, the
  static pin shape(s) (:func:`crank_small_names`). All deflect 1e-5..1e-3 rad; everything
  of the crankshaft in the crank frame (which turns with z0) is a function of zc only;
* the tail's own unit columns: rod_big_end (a full turn a revolution), rod_tilt, bearing 2's
  shell (x, z) and the piston.

Crankshaft part (the compliant crankshaft joints and their massive bodies): its kinetic
energy 1/2 u^T Mc(zc) u over u = z_dot[CU], CU = (crank, CI), with
Mc(zc) ~ Mc0 + sum_k zc_k Mc1_k (first order; the crank-crank entry Mc[0, 0] to second
order, + 1/2 zc^T H00 zc: it multiplies z0_dot^2, so its curvature is the centrifugal
stiffness on the modes; the Coriolis terms of that same kinetic energy in the kernel: the
approximate model stays Lagrangian), gravity potential -g . Rz(z0) (s0 + S1 zc)
(s = sum m c in the crank frame, first order).

Tail (a 15-joint tree run by the tree kernels with a bias acceleration per joint): the crank
joint; six virtual joints (Px, Py, Pz, then the rigid pin orientation, then Rx, Ry, Rz)
whose coordinates xi(zc) = xi0 + xi1 zc + 1/2 xi2(zc, zc) reproduce the pin frame (the
parent joint of rod_big_end) to second order; the rod (big end, tilt, its bending bodies
merged into one: their coordinates are not in the basis); three virtual prismatic joints
for bearing 2's closure point on journal 2 (second order); the shell (2 joints); the piston.
Virtual joint rows of T are d xi/d z (the kernel rewrites them every evaluation), and
xi2(zd, zd) is their bias acceleration: the tail's pose is an exact function of z, so its
kinetic energy, closure and their derivatives are consistent.

Station angles about K (gear, journal1, journal2, flywheel, pin, ``plant.STATIONS``):
z0 + st0 + st1 zc + 1/2 st2(zc, zc); their rates and generalized-force rows are that map's
derivative.

What the form neglects (measured on the default engine and basis, prototypes/reduced_fast/
README.md, one firing cycle at 1432 / 700 rpm against the exact reduced plant):

* Mc to first order except Mc[0, 0]: max |Mz_fast - Mz| / max |Mz| 5.4e-7 / 3.9e-7;
* the bias forces' second-order terms of the other Mc entries and gravity to first order:
  max |h_fast - h| / max |h| 5.6e-4 / 3.6e-4 (without H00 it was 0.20);
* the virtual maps' O(zc^3) terms: closure residual at the step ends 1.6e-10 m, the exact
  plant's; station angles 1e-14 rad;
* the model's own error (at h/4 against DOP853 of the exact model): <= 1.0e-4 of q1
  (1432 rpm), 4.4e-5 (700 rpm); energy balance 9.5e-6 (exact plant: 9.8e-6).

The same right-hand side (the prototype's kernel) on this module's coefficients for other
bases, at 73 states of the exact plant's 1432 rpm cycle (max |diff| over the cycle / max
over the cycle): Mz 2.4e-7..5.1e-7 and h 4.3e-4 (static_correction "none"), 5.7e-4
(crank_modes 3), 5.5e-4 (default), 6.0e-4 (80 mm stroke, 110 mm rod), 8.7e-4 (crank_modes 8).

Mc1 is zero for every basis this module builds (the modes are odd or even under the throw
plane's reflection and Mc is even in zc; ``ints[2]`` flags the rare case it is not).

All coefficients come from Pinocchio (frames, CRBA, centres of mass) by central finite
differences (:func:`_taylor2`, steps justified there). :func:`floating_arrays` builds them
once per plant; tests/test_floating_frame.py checks them against Pinocchio's analytic
Jacobians, RNEA derivatives and forward kinematics.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from crank_slider import _pin as P
from crank_slider import tree_kernel as tk
from crank_slider.plant import STATIONS

__all__ = ["CRANK_SMALL", "FastModel", "build", "crank_mass_taylor", "crank_small_names",
           "floating_arrays", "TAIL_OWN", "TAIL_JOINTS", "VIRTUAL_JOINTS"]

#: the default basis' small crank coordinates (``crank_small_names`` of the default plant);
#: kept for scripts, :func:`build` derives them from the plant's basis
CRANK_SMALL = ("bearing1_rock", "crank_mode_1", "crank_mode_2", "crank_mode_3",
               "crank_mode_4", "crank_mode_5", "static_pin_1")

#: the tail's own joints, copied from the plant's model (unit columns of the basis)
TAIL_OWN = ("rod_big_end", "rod_tilt", "bearing2_shell_x", "bearing2_shell_z", "piston")

#: the tail tree's joints in order (``TreeArrays`` rows of :func:`build`'s tail): the crank,
#: the pin frame's six virtual joints, the rod, journal 2's three virtual joints, the shell,
#: the piston
TAIL_JOINTS = ("crank", "pin_px", "pin_py", "pin_pz", "pin_rx", "pin_ry", "pin_rz",
               "rod_big_end", "rod_tilt", "journal2_px", "journal2_py", "journal2_pz",
               "bearing2_shell_x", "bearing2_shell_z", "piston")

#: tail joints with a nonlinear map xi(zc), in the order of FastModel.vrow / xi0
VIRTUAL_JOINTS = ("pin_px", "pin_py", "pin_pz", "pin_rx", "pin_ry", "pin_rz",
                  "journal2_px", "journal2_py", "journal2_pz")


class FastModel(NamedTuple):
    """Arrays of the floating-frame model (numba takes the namedtuple as one argument).

    n_small = len(CI) (the basis' small crank coordinates), n_cu = n_small + 1,
    n_virt = len(VIRTUAL_JOINTS) = 9, n_st = len(STATIONS) = 5. Angles in rad, lengths
    in m, masses in kg; the units of a coefficient are those of the map's output per unit
    of zc (rad or m per unit of the reduced coordinate).

    Attributes
    ----------
    CI : ndarray of int, shape (n_small,)
        Columns of z that are the small crank coordinates zc, in basis order.
    CU : ndarray of int, shape (n_cu,)
        The crank part's velocity columns: the crank column first, then CI.
    cu_of_ci : ndarray of int, shape (n_small,)
        Position of CI[k] in CU (1..n_small).
    Mc0 : ndarray, shape (n_cu, n_cu)
        Crankshaft mass matrix on CU at zc = 0 (kg m^2 and mixed units per unit z).
    Mc1 : ndarray, shape (n_small, n_cu, n_cu)
        d Mc / d zc_k at zc = 0 (zero by the throw plane's symmetry, see ``ints[2]``).
    s0 : ndarray, shape (3,)
        sum m c of the crankshaft in the crank frame at zc = 0 (kg m).
    S1 : ndarray, shape (3, n_small)
        d s / d zc (kg m per unit zc).
    vrow : ndarray of int, shape (n_virt,)
        Tail joints (rows of the tail TreeArrays) with a nonlinear map, in the order of
        VIRTUAL_JOINTS: the pin frame's 6, journal 2's point's 3.
    xi0 : ndarray, shape (n_virt,)
        Virtual joint coordinates at zc = 0: pin position in the crank frame (m), pin
        orientation (Euler XYZ angles relative to its zc = 0 orientation: 0), journal 2's
        point in the crank frame (m).
    xi1 : ndarray, shape (n_virt, n_small)
        d xi / d zc at zc = 0.
    xi2 : ndarray, shape (n_virt, n_small, n_small)
        d2 xi / d zc2 at zc = 0 (symmetric in its last two axes).
    st0 : ndarray, shape (n_st,)
        Station angles about K relative to z0 at zc = 0 (rad), order ``plant.STATIONS``.
    st1 : ndarray, shape (n_st, n_small)
        Their first derivatives in zc.
    st2 : ndarray, shape (n_st, n_small, n_small)
        Their second derivatives in zc.
    ints : ndarray of int, shape (4,)
        The tail's piston joint (row of the tail TreeArrays), the crank column of z,
        1 when any Mc1 entry is nonzero (0: the kernel skips the first-order terms), 0.
    H00 : ndarray, shape (n_small, n_small)
        d2 Mc[0, 0] / d zc2: the crank inertia to second order (its centrifugal stiffness
        on the modes; the other entries multiply elastic rates and stay first order).
    X2 : ndarray, shape (n_virt * n_small, n_small)
        xi2 as rows (r, a): unit-stride loops.
    ST2 : ndarray, shape (n_st * n_small, n_small)
        st2 likewise.
    M1a : ndarray, shape (n_small * n_cu, n_cu)
        Mc1 as rows (k, i).
    M1b : ndarray, shape (n_small, n_cu * n_cu)
        Mc1 as rows k of the flattened (i, j).
    """

    CI: np.ndarray
    CU: np.ndarray
    cu_of_ci: np.ndarray
    Mc0: np.ndarray
    Mc1: np.ndarray
    s0: np.ndarray
    S1: np.ndarray
    vrow: np.ndarray
    xi0: np.ndarray
    xi1: np.ndarray
    xi2: np.ndarray
    st0: np.ndarray
    st1: np.ndarray
    st2: np.ndarray
    ints: np.ndarray
    H00: np.ndarray
    X2: np.ndarray
    ST2: np.ndarray
    M1a: np.ndarray
    M1b: np.ndarray


# Finite-difference steps (zc in its own units: rad of bearing1_rock; mode and static-shape
# amplitudes normalised to a largest segment rotation of 1 rad). Chosen from an error-vs-step
# study on the default plant against Pinocchio's analytic derivatives (max relative error
# of the block; the pin frame's and journal 2's bias accelerations at a = 0, RNEA
# derivatives, the centre-of-mass Jacobian):
#   first differences of the kinematic maps (pin position / rotation, journal-2 point,
#   station angles): pure truncation h^2 down to h = 1e-7 (1.2e-15 / 2.1e-15 / 1.4e-14 /
#   8.0e-15; 1.3e-9 / 2.1e-9 / 1.4e-8 / 8.1e-9 at 1e-4), round-off floor ~2e-16 from
#   1e-8 to 1e-10: H1_MAPS = 1e-7, the end of the h^2 line (a decade above the floor);
#   first differences of the CRBA mass matrix (Mc1 of a deliberately asymmetric crankshaft,
#   relative to max |Mc1|): 1.2e-5 at 1e-7, 1.0e-6 at 1e-6, 1.3e-7 at 1e-5, 1.1e-8 at 1e-4,
#   4.2e-7 at 1e-3 (round-off eps |M| / h below 1e-4): H1_MASS = 1e-4, the minimum;
#   first differences of sum m c (S1): 5.0e-10 at 1e-7, 5.7e-11 at 1e-6, 1.0e-10 at 1e-5,
#   1.0e-8 at 1e-4: H1_COM = 1e-5 (flat between 1e-6 and 1e-5);
#   second differences (xi2 pin position / rotation / journal 2, H00): 1.5e-7 / 2.4e-10 /
#   8.7e-8 / 2.9e-7 at 3e-5, 1.3e-8 / 2.7e-9 / 1.7e-8 / 4.1e-8 at 1e-4, 1.1e-8 / 1.1e-8 /
#   2.6e-8 / 9.2e-8 at 2e-4, 3.0e-7 / 2.7e-7 / 6.3e-7 / 2.3e-6 at 1e-3 (the prototype's
#   step), round-off eps |f| / h^2 below 1e-4: H2 = 1e-4, the bottom of the V.
H1_MAPS = 1e-7
H1_MASS = 1e-4
H1_COM = 1e-5
H2 = 1e-4


def _taylor2(f, n, h1=H1_MASS, h2=H2):
    """f(x) ~ f0 + J x + 1/2 H(x, x) at x = 0 by central differences.

    Parameters
    ----------
    f : callable
        x (n,) -> ndarray of any shape S.
    n : int
        Number of variables.
    h1, h2 : float
        Steps of the first and second differences (units of x).

    Returns
    -------
    f0, J, H : ndarray, shapes S, S + (n,), S + (n, n)
    """
    f0 = np.asarray(f(np.zeros(n)), dtype=float)
    J = np.zeros(f0.shape + (n,))
    H = np.zeros(f0.shape + (n, n))
    e = np.eye(n)
    for i in range(n):
        J[..., i] = (f(h1 * e[i]) - f(-h1 * e[i])) / (2 * h1)
        H[..., i, i] = (f(h2 * e[i]) - 2 * f0 + f(-h2 * e[i])) / h2 ** 2
        for j in range(i):
            d = (f(h2 * (e[i] + e[j])) - f(h2 * (e[i] - e[j])) - f(h2 * (e[j] - e[i]))
                 + f(-h2 * (e[i] + e[j]))) / (4 * h2 ** 2)
            H[..., i, j] = d
            H[..., j, i] = d
    return f0, J, H


def _taylor1(f, n, h):
    """(f(0), J) by central differences at step h (f: x (n,) -> array of shape S)."""
    e = np.eye(n)
    f0 = np.asarray(f(np.zeros(n)), dtype=float)
    return f0, np.stack([(f(h * e[i]) - f(-h * e[i])) / (2 * h) for i in range(n)], axis=-1)


def _euler_xyz(R):
    """(a, b, c) in rad with R = Rx(a) Ry(b) Rz(c) (no gimbal lock near the identity)."""
    b = np.arcsin(np.clip(R[0, 2], -1.0, 1.0))
    a = np.arctan2(-R[1, 2], R[2, 2])
    c = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([a, b, c])


def _jid(m, name: str) -> int:
    j = P.joint_id(m, name)
    if j <= 0 or j >= m.njoints:
        raise RuntimeError(f"the plant's model has no joint {name!r}")  # pragma: no cover
    return j


def _check_plant(plant) -> None:
    """ValueError for a plant the floating-frame form cannot represent."""
    if not getattr(plant, "elastic", False):
        raise ValueError("the floating-frame form needs the elastic reduced plant "
                         "(elastic=True, reduction='modal'), got elastic=False")
    if plant.basis is None or plant.reduction is None:
        raise ValueError("the floating-frame form needs a reduced plant: reduction must be "
                         "'modal' or a ModalReduction, got reduction=None")
    if plant.reduction.rod_modes != 0:
        raise ValueError("the floating-frame form needs reduction.rod_modes = 0 (its merged "
                         "rod body assumes no rod coordinate in the basis), got rod_modes="
                         f"{plant.reduction.rod_modes}")


def _partition(plant):
    """(crank column, CI, tail columns {joint: column}, crankshaft dofs, rod bending dofs)."""
    m = plant.model
    basis = plant.basis
    T = basis.T
    names = basis.names
    crank_dofs = np.asarray(plant.modes().dofs, dtype=np.int64)
    tail_j = {k: _jid(m, k) for k in TAIL_OWN}
    tail_v = {k: int(m.joints[j].idx_v) for k, j in tail_j.items()}
    # the rod's bending joints: on the chain from rod_tilt to the small end's joint
    j_small = m.frames[plant.f_small_end].parentJoint
    chain = [int(j) for j in m.supports[j_small]]
    bend_j = chain[chain.index(tail_j["rod_tilt"]) + 1:]
    bend_v = [int(m.joints[j].idx_v) for j in bend_j]
    others = set(range(plant.nv)) - set(int(i) for i in crank_dofs) - set(tail_v.values()) \
        - set(bend_v)
    if others:  # pragma: no cover - the URDF's topology
        raise RuntimeError(f"joints neither crankshaft nor tail: {sorted(others)}")
    on_crank = np.any(T[crank_dofs] != 0.0, axis=0)
    on_bend = np.any(T[bend_v] != 0.0, axis=0) if bend_v else np.zeros(T.shape[1], bool)
    tail_cols = {}
    for k, iv in tail_v.items():
        cols = np.flatnonzero(T[iv] != 0.0)
        if cols.size != 1 or np.count_nonzero(T[:, cols[0]]) != 1:
            raise ValueError(f"the floating-frame form needs joint {k} as a unit column of "
                             "the basis")  # pragma: no cover - build_basis makes them so
        tail_cols[k] = int(cols[0])
    if np.any(on_bend):
        raise ValueError("the floating-frame form needs reduction.rod_modes = 0: basis "
                         f"column(s) {[names[c] for c in np.flatnonzero(on_bend)]} move the "
                         "rod's bending joints")
    i_crank = int(plant.i_crank)
    crank_col = np.flatnonzero(T[i_crank] != 0.0)
    if names.count("crank") != 1 or crank_col.size != 1 or names[crank_col[0]] != "crank":
        raise ValueError("the floating-frame form needs the crank rotation as the basis' "
                         "'crank' unit column")  # pragma: no cover - build_basis makes it so
    crank_col = int(crank_col[0])
    CI = np.array([c for c in range(T.shape[1]) if on_crank[c] and c != crank_col],
                  dtype=np.int64)
    off = np.setdiff1d(np.arange(plant.nv), crank_dofs)
    mixed = [names[c] for c in CI if np.any(T[off, c] != 0.0)]
    if mixed:  # pragma: no cover - build_basis restricts the shapes to the crankshaft
        raise ValueError(f"basis columns {mixed} move both crankshaft and tail joints: the "
                         "floating-frame form needs crankshaft shapes restricted to the "
                         "crankshaft")
    bad = set(range(T.shape[1])) - set(CI) - {crank_col} - set(tail_cols.values())
    if bad:  # pragma: no cover - every column acts on some joint
        raise ValueError(f"basis columns the floating-frame form cannot place: "
                         f"{[names[c] for c in sorted(bad)]}")
    return crank_col, CI, tail_cols, crank_dofs, bend_j


def crank_small_names(plant) -> tuple[str, ...]:
    """Names of the small crank coordinates zc of a reduced plant, in basis order.

    Every column of ``plant.basis`` acting on crankshaft joints except "crank":
    bearing1_rock, crank_mode_1..n, static_pin_<i>.

    Parameters
    ----------
    plant : CrankSlider
        Elastic, ``reduction="modal"`` (or a ModalReduction) with ``rod_modes=0``.

    Raises
    ------
    ValueError
        For a rigid or non-reduced plant, or ``rod_modes`` > 0.
    """
    _check_plant(plant)
    _, CI, _, _, _ = _partition(plant)
    return tuple(plant.basis.names[c] for c in CI)


def floating_arrays(plant):
    """:func:`build` of the plant, made once per plant and kept on the plant object.

    A build takes 0.12 s wall (0.06 s CPU, best of 5, default plant, shared machine); a
    hit 5 us.

    The arrays live in the plant's ``__dict__`` beside the exact reduced plant's
    :func:`~crank_slider.reduced_kernel.tree_arrays`: the workspace side, never the
    picklable description (a plant pickles as its description and rebuilds them).

    Parameters
    ----------
    plant : CrankSlider
        As for :func:`build`.

    Returns
    -------
    (FastModel, TreeArrays)
    """
    hit = plant.__dict__.get("_floating_arrays")
    if hit is None:
        hit = build(plant)
        plant.__dict__["_floating_arrays"] = hit
    return hit


def _crank_model(plant, crank_dofs):
    """A copy of the plant's model with every body off the crankshaft massless."""
    m = plant.model
    keep = set(int(i) for i in crank_dofs)
    mc = pin.Model(m)
    for j in range(1, m.njoints):
        if int(m.joints[j].idx_v) not in keep:
            mc.inertias[j] = pin.Inertia.Zero()
    return mc


def crank_mass_taylor(model, T, CU, CI):
    """Mc0, Mc1, H00 of the crankshaft mass matrix on columns CU of T at zc = 0.

    Mc(zc) = TU^T M(T z) TU with TU = T[:, CU], z zero but z[CI] = zc; Mc1 = d Mc / d zc_k,
    H00 = d2 Mc[0, 0] / d zc2 (both by :func:`_taylor2`). Entries of Mc1 below its
    round-off level (10 eps max|Mc0| / H1_MASS, 2e-11 relative) are set to zero: they are the
    symmetry's zeros seen through rounding.

    Parameters
    ----------
    model : pinocchio.Model
        The crankshaft's model (every other body massless), nq = nv.
    T : ndarray, shape (nv, nr)
        The basis.
    CU, CI : ndarray of int, shapes (n_cu,), (n_small,)
        Velocity columns (crank first) and the small coordinates.

    Returns
    -------
    Mc0 : ndarray, shape (n_cu, n_cu)
    Mc1 : ndarray, shape (n_small, n_cu, n_cu)
    H00 : ndarray, shape (n_small, n_small)
    """
    d = model.createData()
    TU = T[:, CU]
    nci = len(CI)

    def mcz(zc):
        q = T[:, CI] @ zc
        return (TU.T @ P.mass_matrix(model, d, q) @ TU).ravel()

    f0, J, H = _taylor2(mcz, nci, h1=H1_MASS, h2=H2)
    ncu = len(CU)
    Mc0 = f0.reshape(ncu, ncu)
    Mc1 = np.ascontiguousarray(np.moveaxis(J.reshape(ncu, ncu, nci), 2, 0))
    Mc1[np.abs(Mc1) < 10 * np.finfo(float).eps * np.max(np.abs(Mc0)) / H1_MASS] = 0.0
    return Mc0, Mc1, H[0]


def build(plant):
    """(FastModel, tail TreeArrays) of a reduced plant.

    Parameters
    ----------
    plant : CrankSlider
        Elastic, ``reduction="modal"`` or a ModalReduction with ``rod_modes=0`` (any
        crank_modes and static_correction), any engine.

    Returns
    -------
    fm : FastModel
        The crank part's and the virtual maps' coefficients (sizes from the basis).
    tail : TreeArrays
        The tail tree: nj = len(TAIL_JOINTS) = 15 joints (rows in TAIL_JOINTS' order) over
        the same nr reduced columns. Fields as :class:`~crank_slider.tree_kernel.TreeArrays`,
        with these meanings specific to the tail:

        * ``T`` (15, nr): unit rows of the copied joints; the virtual rows (``fm.vrow``) hold
          1 on the CI columns, a pattern only (the kernel writes d xi / d z there);
        * frames: the piston's and the small end's closure points (closure 1), the shell's
          and journal 2's point (closure 2: the journal-2 virtual joints' origin), then
          len(STATIONS) frames on the crank joint (the stations come from fm.st*);
        * ``ints``: nj, nr, nc, the crank's tail row, the piston's tail row, 2 nc (first
          station frame), the piston's index in ``dep``, 0;
        * ``k_idx`` / ``k_val`` empty (the springs act through ``Kz``); ``gravity``, ``Kz``,
          ``Cz``, ``floats``, ``dep``, ``crank_col``, ``p_theta``, ``p_modes`` (reduced
          columns) are the exact reduced plant's; ``dep_q``, ``pth_q``, ``pm_q`` and ``T_pinv``
          refer to the full plant's joint vector (nv), not to tail rows.

    Raises
    ------
    ValueError
        For a rigid or non-reduced plant, or ``rod_modes`` > 0.
    """
    _check_plant(plant)
    m = plant.model
    d = m.createData()
    T = plant.basis.T
    crank_col, CI, tail_cols, crank_dofs, bend_j = _partition(plant)
    nci = CI.size
    CU = np.concatenate([[crank_col], CI]).astype(np.int64)
    TC = T[:, CI]
    j_pin = int(m.parents[_jid(m, "rod_big_end")])   # the pin frame: the rod's parent joint
    fid_j2 = plant.station_frames["journal2"]
    if plant._closure_frames[1][1] != fid_j2:  # pragma: no cover - plant.py's closures
        raise RuntimeError("bearing 2's closure is not on station_journal2")
    st_fids = [plant.station_frames[k] for k in STATIONS]

    P.forward_kinematics(m, d, np.zeros(m.nq))
    R_pin0 = d.oMi[j_pin].rotation.copy()

    def maps(zc):
        # pin frame (position in the crank frame, Euler XYZ of its rotation relative to
        # zc = 0), journal 2's point, station angles about K: one kinematics pass
        P.forward_kinematics(m, d, TC @ zc)
        P.update_frames(m, d)
        M = d.oMi[j_pin]
        R = [d.oMf[f].rotation for f in st_fids]
        return np.concatenate([M.translation, _euler_xyz(R_pin0.T @ M.rotation),
                               d.oMf[fid_j2].translation,
                               [np.arctan2(r[1, 0], r[0, 0]) for r in R]])

    x0, x1, x2 = _taylor2(maps, nci, h1=H1_MAPS, h2=H2)
    nv_ = len(VIRTUAL_JOINTS)

    mc = _crank_model(plant, crank_dofs)
    Mc0, Mc1, H00 = crank_mass_taylor(mc, T, CU, CI)
    dc = mc.createData()
    bodies = [j for j in range(1, mc.njoints) if mc.inertias[j].mass != 0.0]

    def s_of(zc):  # sum m c of the crankshaft (kg m), world = crank frame at z0 = 0
        P.forward_kinematics(mc, dc, TC @ zc)
        return sum(mc.inertias[j].mass * dc.oMi[j].act(mc.inertias[j].lever) for j in bodies)

    s0, S1 = _taylor1(s_of, nci, H1_COM)

    tail = _tail_tree(plant, CI, crank_col, tail_cols, R_pin0, j_pin, bend_j)
    row = {k: i for i, k in enumerate(TAIL_JOINTS)}
    c = np.ascontiguousarray
    fm = FastModel(
        CI=CI, CU=CU, cu_of_ci=np.arange(1, nci + 1, dtype=np.int64), Mc0=c(Mc0), Mc1=Mc1,
        s0=c(s0), S1=c(S1),
        vrow=np.array([row[k] for k in VIRTUAL_JOINTS], dtype=np.int64),
        xi0=c(x0[:nv_]), xi1=c(x1[:nv_]), xi2=c(x2[:nv_]),
        st0=c(x0[nv_:]), st1=c(x1[nv_:]), st2=c(x2[nv_:]),
        ints=np.array([row["piston"], crank_col, int(np.any(Mc1 != 0.0)), 0], dtype=np.int64),
        H00=c(H00), X2=c(x2[:nv_].reshape(-1, nci)), ST2=c(x2[nv_:].reshape(-1, nci)),
        M1a=c(Mc1.reshape(-1, CU.size)), M1b=c(Mc1.reshape(nci, -1)))
    return fm, tail


def _tail_tree(plant, CI, crank_col, tail_cols, R_pin0, j_pin, bend_j):
    """TreeArrays of the tail (TAIL_JOINTS over the plant's nr reduced columns; the
    fields' tail-specific meanings are listed in :func:`build`)."""
    m = plant.model
    nr = plant.basis.nr
    jid = {k: _jid(m, k) for k in ("crank",) + TAIL_OWN}
    I3 = np.eye(3)
    RZ, RY, RX = (0, np.array([0., 0, 1])), (0, np.array([0., 1, 0])), (0, np.array([1., 0, 0]))
    PX, PY, PZ = (1, np.array([1., 0, 0])), (1, np.array([0., 1, 0])), (1, np.array([0., 0, 1]))
    pl = m.jointPlacements
    # the rod: rod_tilt's body and its bending bodies at zero bending, in rod_tilt's frame
    rod = m.inertias[jid["rod_tilt"]].copy()
    Mrel = pin.SE3.Identity()
    for j in bend_j:
        Mrel = Mrel * pl[j]
        rod = rod + Mrel.act(m.inertias[j])
    fr_small = m.frames[plant._closure_frames[0][1]]
    j_small = bend_j[-1] if bend_j else jid["rod_tilt"]
    if fr_small.name != "small_end" or fr_small.parentJoint != j_small:  # pragma: no cover
        raise RuntimeError("closure 1's second frame is not the rod's small end")
    small_pl = Mrel * fr_small.placement
    for k in ("crank", "rod_big_end", "bearing2_shell_x"):
        if m.inertias[jid[k]].mass != 0.0:  # pragma: no cover - urdf.py's links
            raise RuntimeError(f"joint {k} carries mass: the tail would drop it")
    if not np.allclose(pl[jid["crank"]].homogeneous, np.eye(4)):  # pragma: no cover
        raise RuntimeError("the crank joint is not at the world origin")
    ci = list(int(c) for c in CI)
    # name: (parent name or None, (kind, axis), placement, inertia or None, T row columns)
    spec = {
        "crank": (None, RZ, pl[jid["crank"]], None, [crank_col]),
        "pin_px": ("crank", PX, pin.SE3.Identity(), None, ci),
        "pin_py": ("pin_px", PY, pin.SE3.Identity(), None, ci),
        "pin_pz": ("pin_py", PZ, pin.SE3.Identity(), None, ci),
        "pin_rx": ("pin_pz", RX, pin.SE3(R_pin0, np.zeros(3)), None, ci),
        "pin_ry": ("pin_rx", RY, pin.SE3.Identity(), None, ci),
        "pin_rz": ("pin_ry", RZ, pin.SE3.Identity(), None, ci),
        "rod_big_end": ("pin_rz", None, pl[jid["rod_big_end"]], None,
                        [tail_cols["rod_big_end"]]),
        "rod_tilt": ("rod_big_end", None, pl[jid["rod_tilt"]], rod, [tail_cols["rod_tilt"]]),
        "journal2_px": ("crank", PX, pin.SE3.Identity(), None, ci),
        "journal2_py": ("journal2_px", PY, pin.SE3.Identity(), None, ci),
        "journal2_pz": ("journal2_py", PZ, pin.SE3.Identity(), None, ci),
        "bearing2_shell_x": ("crank", None, pl[jid["bearing2_shell_x"]], None,
                             [tail_cols["bearing2_shell_x"]]),
        "bearing2_shell_z": ("bearing2_shell_x", None, pl[jid["bearing2_shell_z"]],
                             m.inertias[jid["bearing2_shell_z"]],
                             [tail_cols["bearing2_shell_z"]]),
        "piston": (None, None, pl[jid["piston"]], m.inertias[jid["piston"]],
                   [tail_cols["piston"]]),
    }
    assert tuple(spec) == TAIL_JOINTS
    # the copied joints: their own kind and axis, and the parent the full model gives them
    # (the pin joint for the rod, the crank or the world otherwise)
    tail_of = {0: None, jid["crank"]: "crank", j_pin: "pin_rz"}
    tail_of.update({jid[k]: k for k in TAIL_OWN})
    for k in ("crank",) + TAIL_OWN:
        want = tail_of.get(int(m.parents[jid[k]]), "?")
        if spec[k][0] != want:  # pragma: no cover - urdf.py's topology
            raise RuntimeError(f"tail joint {k}: parent {spec[k][0]}, the model's {want}")
        kind, ax = tk._joint_kind_axis(m.joints[jid[k]])
        if spec[k][1] is None:
            spec[k] = (spec[k][0], (kind, np.asarray(ax, dtype=float))) + spec[k][2:]
        elif kind != spec[k][1][0] or not np.allclose(ax, spec[k][1][1]):  # pragma: no cover
            raise RuntimeError(f"joint {k} is not of the expected kind / axis")
    row = {k: i for i, k in enumerate(TAIL_JOINTS)}
    J = list(spec.values())
    nj = len(J)
    parent = np.array([-1 if j[0] is None else row[j[0]] for j in J], dtype=np.int64)
    kind = np.array([j[1][0] for j in J], dtype=np.int64)
    axis = np.array([j[1][1] for j in J])
    pl_R = np.array([j[2].rotation for j in J])
    pl_p = np.array([j[2].translation for j in J])
    mass = np.array([0.0 if j[3] is None else j[3].mass for j in J])
    com = np.array([np.zeros(3) if j[3] is None else j[3].lever for j in J])
    inertia = np.array([np.zeros((3, 3)) if j[3] is None else j[3].inertia for j in J])
    Tt = np.zeros((nj, nr))
    for i, j in enumerate(J):
        for c in j[4]:
            Tt[i, c] = 1.0  # virtual rows rewritten every evaluation (pattern only)
    tnz, tnz_n, act, act_n, act_par = tk.column_pattern(Tt, parent)
    fr_pis = m.frames[plant._closure_frames[0][0]]
    fr_sh = m.frames[plant._closure_frames[1][0]]
    if fr_pis.parentJoint != jid["piston"] or fr_sh.parentJoint != jid["bearing2_shell_z"]:
        raise RuntimeError("closure frames off the piston / shell")  # pragma: no cover
    nc = len(plant._closure_frames)
    frames = [(row["piston"], fr_pis.placement), (row["rod_tilt"], small_pl),
              (row["bearing2_shell_z"], fr_sh.placement),
              (row["journal2_pz"], pin.SE3.Identity())] \
        + [(row["crank"], pin.SE3.Identity())] * len(STATIONS)
    fr_joint = np.array([f[0] for f in frames], dtype=np.int64)
    fr_R = np.array([f[1].rotation for f in frames])
    fr_p = np.array([f[1].translation for f in frames])
    full = tk.export_tree(plant)
    ints = np.array([nj, nr, nc, row["crank"], row["piston"], 2 * nc, int(full.ints[6]), 0],
                    dtype=np.int64)
    massive = ((mass != 0) | np.any(inertia != 0, axis=(1, 2))).astype(np.int64)
    pl_eye = np.array([np.array_equal(r, I3) for r in pl_R], dtype=np.int64)
    ax_k = np.full(nj, -1, dtype=np.int64)
    ax_sign = np.ones(nj)
    for i in range(nj):
        k = int(np.argmax(np.abs(axis[i])))
        if abs(axis[i, k]) == 1.0 and np.count_nonzero(axis[i]) == 1:
            ax_k[i], ax_sign[i] = k, axis[i, k]
    c = np.ascontiguousarray
    return tk.TreeArrays(parent, kind, c(axis), c(pl_R), c(pl_p), pl_eye, ax_k, ax_sign, mass,
                         c(com), c(inertia), massive, c(Tt), tnz, tnz_n, act, act_n, act_par,
                         fr_joint, c(fr_R), c(fr_p), full.gravity.copy(),
                         np.zeros(0, dtype=np.int64), np.zeros(0), full.Kz, full.Cz, ints,
                         full.floats.copy(), full.dep, full.dep_q, full.crank_col,
                         full.p_theta, full.p_modes, full.pth_q, full.pm_q, full.T_pinv)
