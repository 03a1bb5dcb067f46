"""Compiled tree dynamics of the plant's own Pinocchio model (numba), for the reduced plant.

The kernels here run the algorithms that the reduced plant's right-hand side
needs - forward kinematics with velocities and zero-acceleration bias
accelerations, the recursive Newton-Euler nonlinear effects (gravity as
Pinocchio's ``nonLinearEffects`` includes it), the reduced mass matrix
``Mz = T^T M T``, the closure residual, Jacobian and drift, the stations'
angles and angular-velocity rows, the energies - on float and int arrays
exported once per plant from its Pinocchio ``Model`` (:func:`export_tree`):
the same URDF, the same joints, placements and inertias, so no second model
description exists. Every quantity is checked against Pinocchio at seeded
random states (``tests/test_tree_kernel.py``).

Every joint of the model is a one-degree-of-freedom revolute or prismatic
joint (nq = nv, joint ``j`` of Pinocchio is velocity index ``j - 1``), which
:func:`export_tree` checks. All quantities are in world axes and spatial
vectors are taken at the world origin, (linear, angular) ordered as in
Pinocchio: a joint's motion subspace is ``S = (p x u, u)`` for a revolute
joint of world axis u through the point p, ``(u, 0)`` for a prismatic one;
body velocities add along the chain (``V_i = V_parent + S_i v_i``), bias
accelerations ``A_i = A_parent + (V_i x S_i) v_i``; a body's momentum is
``(m (v + w x c), I_c w + c x m (v + w x c))`` with c its world centre of
mass and I_c its world rotational inertia about c.

Compiled with numba (``cache=True``); where numba is missing the same
functions run as plain Python (slowly, but with the same results).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider

__all__ = ["TreeArrays", "TreeWork", "export_tree", "new_work", "tree_pass", "nle_reduced",
           "dynamics_at", "project_state",
           "mass_reduced", "mass_reduced_into", "reduced_accelerations",
           "reduced_accelerations_into", "energies", "station_accelerations",
           "numba_available", "KIND_REVOLUTE", "KIND_PRISMATIC"]

KIND_REVOLUTE = 0
KIND_PRISMATIC = 1

try:  # numba is a dependency; the plain-Python fallback keeps the module importable
    from ._numba_cache import import_numba

    _numba = import_numba()

    # fast-math without the no-NaN / no-Inf assumptions: a non-finite state must stay
    # detectable; error_model "numpy" spares the division-by-zero checks
    _FASTMATH = {"nsz", "arcp", "contract", "reassoc"}

    def _njit(f):
        return _numba.njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")(f)

    def _njit_inline(f):
        # small helpers inlined into their callers in numba's IR (tree_pass 8-15 % faster,
        # measured on a loaded machine; bitwise the same results)
        return _numba.njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy",
                           inline="always")(f)

    _NUMBA = True
except ImportError:  # pragma: no cover
    def _njit(f):
        return f

    _njit_inline = _njit

    _NUMBA = False


def numba_available() -> bool:
    """Whether the kernels are compiled (numba importable)."""
    return _NUMBA


class TreeArrays(NamedTuple):
    """The exported model (float64 / int64 arrays; a namedtuple numba takes as one argument).

    ``nj`` joints (= nv), ``nr`` reduced coordinates, ``nc`` closures, 5 stations.

    Attributes
    ----------
    parent : (nj,) int
        Parent joint index (-1: the world).
    kind : (nj,) int
        KIND_REVOLUTE or KIND_PRISMATIC.
    axis : (nj, 3)
        Joint axis in the joint frame (unit).
    pl_R, pl_p : (nj, 3, 3), (nj, 3)
        Joint placement in its parent joint's frame (rotation, translation in m).
    pl_eye : (nj,) int
        1 where the placement's rotation is the identity (its product is skipped).
    ax_k, ax_sign : (nj,) int, (nj,)
        k where the axis is +-e_k (and the sign), -1 for another axis.
    mass, com, inertia : (nj,), (nj, 3), (nj, 3, 3)
        Body inertia on each joint: kg, centre of mass in the joint frame (m),
        rotational inertia about the centre of mass in joint axes (kg m^2).
    massive : (nj,) int
        1 where the body has mass or rotational inertia.
    T : (nj, nr)
        The Ritz basis (identity for the full model): q = T z.
    tnz, tnz_n : (nj, nr) int, (nj,) int
        Per joint, the columns c with T[j, c] != 0 (first ``tnz_n[j]`` entries).
    act, act_n : (nj, nr) int, (nj,) int
        Per joint, the columns its body's velocity depends on (T nonzero on
        its support chain); ``w.Jr[j, :, c]`` is only written and read there.
    act_par : (nj, nr) int
        1 where column ``act[j, k]`` is active for the parent joint too.
    fr_joint, fr_R, fr_p : (nf,) int, (nf, 3, 3), (nf, 3)
        Frames the plant reads: closure pairs first (2 nc frames: first
        point, second point of each), then the 5 stations in the order of
        ``plant.STATIONS``.
    gravity : (3,)
        Gravity (m/s^2), Pinocchio's ``model.gravity.linear``.
    k_idx, k_val : (nk,) int, (nk,)
        Compliant joints and their stiffness (N m/rad or N/m).
    Kz, Cz : (nr, nr)
        T^T K T and T^T C T: stiffness and damping on the reduced coordinates.
    ints : (8,) int
        nj, nr, nc, i_crank, i_piston, 2 nc (first station frame), the piston's
        index in ``dep``, 0.
    floats : (4,)
        Baumgarte Kp (1/s^2), Kd (1/s), piston area (m^2), 0.
    dep, crank_col : (nc3,) int, (1,) int
        Reduced columns of the dependent joints and of the crank joint
        (unit columns of T).
    dep_q : (nc3,) int
        The dependent joints themselves (``plant.dependent``).
    p_theta : (nr,)
        theta = p_theta @ z (the plant's mass-weighted mean crank rotation).
    p_modes : (n_modes, nr)
        Modal coordinates q_i = p_modes[i] @ z.
    pth_q, pm_q : (nj,), (n_modes, nj)
        The same on joint vectors (theta = pth_q @ q).
    T_pinv : (nr, nj)
        A left inverse of T (z = T_pinv q in the subspace).
    """

    parent: np.ndarray
    kind: np.ndarray
    axis: np.ndarray
    pl_R: np.ndarray
    pl_p: np.ndarray
    pl_eye: np.ndarray
    ax_k: np.ndarray
    ax_sign: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    massive: np.ndarray
    T: np.ndarray
    tnz: np.ndarray
    tnz_n: np.ndarray
    act: np.ndarray
    act_n: np.ndarray
    act_par: np.ndarray
    fr_joint: np.ndarray
    fr_R: np.ndarray
    fr_p: np.ndarray
    gravity: np.ndarray
    k_idx: np.ndarray
    k_val: np.ndarray
    Kz: np.ndarray
    Cz: np.ndarray
    ints: np.ndarray
    floats: np.ndarray
    dep: np.ndarray
    dep_q: np.ndarray
    crank_col: np.ndarray
    p_theta: np.ndarray
    p_modes: np.ndarray
    pth_q: np.ndarray
    pm_q: np.ndarray
    T_pinv: np.ndarray


class TreeWork(NamedTuple):
    """Scratch arrays one evaluation writes (:func:`new_work`); after :func:`tree_pass`:

    R, p : (nj, 3, 3), (nj, 3) joint frames in the world.
    S, V, A : (nj, 6) motion subspaces, velocities, bias accelerations (a = 0,
        gravity excluded), spatial at the world origin, (linear, angular).
    Jr : (nj, 6, nr) body velocity per reduced coordinate (J T).
    F : (nj, 6) spatial forces of the Newton-Euler pass.
    fR, fp : (nf, 3, 3), (nf, 3) frame placements.
    res, G, Gv, gamma : (3 nc,), (3 nc, nr), (3 nc,), (3 nc,) closure residual (m),
        Jacobian (G T), velocity G v (m/s) and drift (m/s^2), in each closure's
        first frame.
    ang, w_st, jz : (5,), (5,), (5, nr) station angles (rad), rates (rad/s) and
        angular-velocity rows about K per reduced coordinate.
    h : (nr,) T^T nle (after :func:`nle_reduced`).
    Mz : (nr, nr) T^T M T (after :func:`mass_reduced`).
    kkt : (nr + 3 nc, nr + 3 nc + 1) scratch of the KKT solve.
    mom : (nr, 6) scratch.
    q, v : (nj,) the joint state of the last pass.
    cw, Icw : (nj, 3), (nj, 3, 3) world centres of mass (m) and rotational inertias
        about them (kg m^2) of the massive bodies.
    """

    R: np.ndarray
    p: np.ndarray
    S: np.ndarray
    V: np.ndarray
    A: np.ndarray
    Jr: np.ndarray
    F: np.ndarray
    fR: np.ndarray
    fp: np.ndarray
    res: np.ndarray
    G: np.ndarray
    Gv: np.ndarray
    gamma: np.ndarray
    ang: np.ndarray
    w_st: np.ndarray
    jz: np.ndarray
    h: np.ndarray
    Mz: np.ndarray
    kkt: np.ndarray
    mom: np.ndarray
    q: np.ndarray
    v: np.ndarray
    cw: np.ndarray
    Icw: np.ndarray


_AXES = {"RX": (0, 0), "RY": (0, 1), "RZ": (0, 2), "PX": (1, 0), "PY": (1, 1), "PZ": (1, 2)}


def _joint_kind_axis(jm) -> tuple[int, np.ndarray]:
    name = jm.shortname()
    short = name.replace("JointModel", "")
    if short in _AXES:
        k, i = _AXES[short]
        ax = np.zeros(3)
        ax[i] = 1.0
        return k, ax
    if short in ("RevoluteUnaligned", "PrismaticUnaligned"):
        ax = np.array(jm.extract().axis, dtype=float)
        return (KIND_REVOLUTE if short.startswith("Revolute") else KIND_PRISMATIC,
                ax / np.linalg.norm(ax))
    raise ValueError(f"tree_kernel handles revolute and prismatic joints only, got {name}")


def column_pattern(T: np.ndarray, parent: np.ndarray):
    """The sparsity a tree pass reads of a joint-by-column map T (nj, nr) on a tree
    (``parent[i] < i``, -1 at a root): per joint i, its nonzero columns
    (``tnz[i, :tnz_n[i]]``), the columns active at i - its own and its ancestors'
    (``act[i, :act_n[i]]``) - and, for each of those, whether it is active at the
    parent (``act_par``, 0/1). All int64 arrays, shapes (nj, nr) and (nj,)."""
    nj, nr = T.shape
    tnz = np.zeros((nj, nr), dtype=np.int64)
    tnz_n = np.zeros(nj, dtype=np.int64)
    act = np.zeros((nj, nr), dtype=np.int64)
    act_n = np.zeros(nj, dtype=np.int64)
    act_par = np.zeros((nj, nr), dtype=np.int64)
    active = np.zeros((nj, nr), dtype=bool)
    for i in range(nj):
        nzc = np.flatnonzero(T[i] != 0.0)
        tnz_n[i] = nzc.size
        tnz[i, :nzc.size] = nzc
        active[i] = T[i] != 0.0
        if parent[i] >= 0:
            active[i] |= active[parent[i]]
        a = np.flatnonzero(active[i])
        act_n[i] = a.size
        act[i, :a.size] = a
        if parent[i] >= 0:
            act_par[i, :a.size] = active[parent[i]][a]
    return tnz, tnz_n, act, act_n, act_par


def export_tree(plant: CrankSlider, T: np.ndarray | None = None) -> TreeArrays:
    """The plant's Pinocchio model as :class:`TreeArrays` (built once per plant).

    Parameters
    ----------
    plant : CrankSlider
        An elastic plant (full or reduced), or the rigid plant (``elastic=False``:
        4 joints, one closure, no compliant joints, so zero stiffness and
        damping, and no modes: ``p_modes`` and ``pm_q`` have 0 rows; its five
        stations are all the crank frame).
    T : ndarray, shape (nv, nr), optional
        Basis; default the plant's reduced basis, or the identity for a full
        or rigid plant.
    """
    from .plant import STATIONS

    m = plant.model
    nj = m.njoints - 1
    if T is None:
        T = plant.basis.T if plant.basis is not None else np.eye(plant.nv)
    T = np.ascontiguousarray(T, dtype=float)
    nr = T.shape[1]
    parent = np.empty(nj, dtype=np.int64)
    kind = np.empty(nj, dtype=np.int64)
    axis = np.zeros((nj, 3))
    pl_R = np.zeros((nj, 3, 3))
    pl_p = np.zeros((nj, 3))
    mass = np.zeros(nj)
    com = np.zeros((nj, 3))
    inertia = np.zeros((nj, 3, 3))
    for j in range(1, m.njoints):
        jm = m.joints[j]
        if jm.nv != 1 or jm.nq != 1 or jm.idx_v != j - 1 or jm.idx_q != j - 1:
            raise ValueError(f"joint {m.names[j]!r}: tree_kernel needs one-DOF joints in "
                             "velocity order")
        i = j - 1
        parent[i] = m.parents[j] - 1
        kind[i], axis[i] = _joint_kind_axis(jm)
        pl_R[i] = m.jointPlacements[j].rotation
        pl_p[i] = m.jointPlacements[j].translation
        ine = m.inertias[j]
        mass[i] = ine.mass
        com[i] = ine.lever
        inertia[i] = ine.inertia
    # supports and active columns
    tnz, tnz_n, act, act_n, act_par = column_pattern(T, parent)
    frames = [f for pair in plant._closure_frames for f in pair] + \
        [plant.station_frames[k] for k in STATIONS]
    nf = len(frames)
    fr_joint = np.empty(nf, dtype=np.int64)
    fr_R = np.zeros((nf, 3, 3))
    fr_p = np.zeros((nf, 3))
    for k, fid in enumerate(frames):
        fr = m.frames[fid]
        fr_joint[k] = fr.parentJoint - 1
        fr_R[k] = fr.placement.rotation
        fr_p[k] = fr.placement.translation
    nc = len(plant._closure_frames)
    k_idx = np.asarray(plant.elastic_joint_indices, dtype=np.int64)
    k_val = np.asarray(plant.joint_stiffness, dtype=float)
    kz = T.T @ plant.stiffness_matrix() @ T
    cz = T.T @ plant.damping_matrix() @ T
    kp, kd = plant.description.baumgarte
    # unit columns of the crank and dependent joints (the reduced closure solve reads them)
    def unit_col(iv: int) -> int:
        cols = np.flatnonzero(T[iv] != 0.0)
        if cols.size != 1 or T[iv, cols[0]] != 1.0 or np.count_nonzero(T[:, cols[0]]) != 1:
            raise ValueError(f"joint {iv} is not a unit column of the basis")
        return int(cols[0])
    dep = np.array([unit_col(int(i)) for i in plant.dependent], dtype=np.int64)
    crank_col = np.array([unit_col(plant.i_crank)], dtype=np.int64)
    idx, w = plant.crank_projection()
    pth = np.zeros(nj)
    pth[idx] = w
    if plant.elastic:
        md = plant.modes()
        pm = np.zeros((plant.n_output_modes, nj))
        pm[:, md.dofs] = plant._p_modes[:plant.n_output_modes]
    else:  # the rigid plant: no compliant joints (K = C = 0), no modes
        pm = np.zeros((0, nj))
    ip_dep = list(int(i) for i in plant.dependent).index(plant.i_piston)
    ints = np.array([nj, nr, nc, plant.i_crank, plant.i_piston, 2 * nc, ip_dep, 0],
                    dtype=np.int64)
    floats = np.array([float(kp), float(kd), float(plant.params.piston_area), 0.0])
    c = np.ascontiguousarray
    massive = ((mass != 0.0) | np.any(inertia != 0.0, axis=(1, 2))).astype(np.int64)
    pl_eye = np.array([np.array_equal(r, np.eye(3)) for r in pl_R], dtype=np.int64)
    ax_k = np.full(nj, -1, dtype=np.int64)
    ax_sign = np.ones(nj)
    for i in range(nj):
        k = int(np.argmax(np.abs(axis[i])))
        if abs(axis[i, k]) == 1.0 and np.count_nonzero(axis[i]) == 1:
            ax_k[i], ax_sign[i] = k, axis[i, k]
    return TreeArrays(parent, kind, c(axis), c(pl_R), c(pl_p), pl_eye, ax_k, ax_sign, mass,
                      c(com), c(inertia),
                      massive, T,
                      tnz, tnz_n, act, act_n, act_par, fr_joint, c(fr_R), c(fr_p),
                      np.array(m.gravity.linear, dtype=float), k_idx, k_val, c(kz), c(cz),
                      ints, floats, dep, np.asarray(plant.dependent, dtype=np.int64),
                      crank_col, c(pth @ T), c(pm @ T), pth, c(pm),
                      c(np.linalg.pinv(T)))


def new_work(tr: TreeArrays) -> TreeWork:
    """Fresh scratch arrays for :class:`TreeArrays` ``tr``."""
    nj, nr, nc = int(tr.ints[0]), int(tr.ints[1]), int(tr.ints[2])
    nf = tr.fr_joint.size
    nk = nr + 3 * nc
    # stations: the frames after the closures' (tree_pass), at least the plant's five
    # (the floating-frame tail has none of its own: its maps write them)
    ns = max(5, nf - int(tr.ints[5]))
    return TreeWork(np.zeros((nj, 3, 3)), np.zeros((nj, 3)), np.zeros((nj, 6)),
                    np.zeros((nj, 6)), np.zeros((nj, 6)), np.zeros((nj, 6, nr)),
                    np.zeros((nj, 6)), np.zeros((nf, 3, 3)), np.zeros((nf, 3)),
                    np.zeros(3 * nc), np.zeros((3 * nc, nr)), np.zeros(3 * nc),
                    np.zeros(3 * nc), np.zeros(ns), np.zeros(ns), np.zeros((ns, nr)),
                    np.zeros(nr), np.zeros((nr, nr)), np.zeros((nk, nk + 1)),
                    np.zeros((nr, 6)), np.zeros(nj), np.zeros(nj), np.zeros((nj, 3)),
                    np.zeros((nj, 3, 3)))


# ------------------------------------------------------------------ kernels
@_njit
def tree_pass(tr, q, v, w, qb=None):
    """Kinematics, velocities, bias accelerations (a = 0, no gravity), J T, the frames,
    the closures (residual, G T, G v, drift) and the stations, at joint state (q, v).

    q, v : (nj,) joint positions (rad, m) and velocities (rad/s, m/s). Writes ``w``.
    qb : (nj,), optional
        A bias acceleration per joint (rad/s^2, m/s^2) added as ``S_i qb_i`` to the
        body's bias acceleration: the second-order term ``xi2(z_dot, z_dot)`` of a
        joint whose coordinate is a nonlinear function of z (the floating-frame form's
        virtual joints, :mod:`crank_slider.floating_kernel`). Omitted (None): numba
        compiles the pass without it (the branch is pruned at compile time).
    Stations: the frames after the ``2 nc`` closure frames (5 for an exported plant;
    none for a tree that writes its stations itself).
    """
    nj = tr.ints[0]
    nr = tr.ints[1]
    nc = tr.ints[2]
    i_crank = tr.ints[3]
    f_st = tr.ints[5]
    R, p, S, V, A, Jr = w.R, w.p, w.S, w.V, w.A, w.Jr
    for k in range(nj):
        w.q[k] = q[k]
        w.v[k] = v[k]
    for i in range(nj):
        par = tr.parent[i]
        # the parent's frame, velocity and bias acceleration as scalars (one read each)
        if par < 0:
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, \
                0.0, 1.0
            ox, oy, oz = 0.0, 0.0, 0.0
            vx, vy, vz, wx, wy, wz = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            bx, by, bz, ex, ey, ez = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        else:
            a00, a01, a02 = R[par, 0, 0], R[par, 0, 1], R[par, 0, 2]
            a10, a11, a12 = R[par, 1, 0], R[par, 1, 1], R[par, 1, 2]
            a20, a21, a22 = R[par, 2, 0], R[par, 2, 1], R[par, 2, 2]
            ox, oy, oz = p[par, 0], p[par, 1], p[par, 2]
            vx, vy, vz, wx, wy, wz = V[par, 0], V[par, 1], V[par, 2], V[par, 3], V[par, 4], \
                V[par, 5]
            bx, by, bz, ex, ey, ez = A[par, 0], A[par, 1], A[par, 2], A[par, 3], A[par, 4], \
                A[par, 5]
        # placement: o += R_parent pl_p, R0 = R_parent pl_R
        pp = tr.pl_p[i]
        ox, oy, oz = (ox + a00 * pp[0] + a01 * pp[1] + a02 * pp[2],
                      oy + a10 * pp[0] + a11 * pp[1] + a12 * pp[2],
                      oz + a20 * pp[0] + a21 * pp[1] + a22 * pp[2])
        if not tr.pl_eye[i]:
            pR = tr.pl_R[i]
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = (
                a00 * pR[0, 0] + a01 * pR[1, 0] + a02 * pR[2, 0],
                a00 * pR[0, 1] + a01 * pR[1, 1] + a02 * pR[2, 1],
                a00 * pR[0, 2] + a01 * pR[1, 2] + a02 * pR[2, 2],
                a10 * pR[0, 0] + a11 * pR[1, 0] + a12 * pR[2, 0],
                a10 * pR[0, 1] + a11 * pR[1, 1] + a12 * pR[2, 1],
                a10 * pR[0, 2] + a11 * pR[1, 2] + a12 * pR[2, 2],
                a20 * pR[0, 0] + a21 * pR[1, 0] + a22 * pR[2, 0],
                a20 * pR[0, 1] + a21 * pR[1, 1] + a22 * pR[2, 1],
                a20 * pR[0, 2] + a21 * pR[1, 2] + a22 * pR[2, 2])
        # world axis u = R0 @ axis (a signed column of R0 for an axis +-e_k)
        ka = tr.ax_k[i]
        sg = tr.ax_sign[i]
        if ka == 0:
            u0, u1, u2 = sg * a00, sg * a10, sg * a20
        elif ka == 1:
            u0, u1, u2 = sg * a01, sg * a11, sg * a21
        elif ka == 2:
            u0, u1, u2 = sg * a02, sg * a12, sg * a22
        else:
            ax = tr.axis[i]
            u0 = a00 * ax[0] + a01 * ax[1] + a02 * ax[2]
            u1 = a10 * ax[0] + a11 * ax[1] + a12 * ax[2]
            u2 = a20 * ax[0] + a21 * ax[1] + a22 * ax[2]
        qi = q[i]
        if tr.kind[i] == 0:
            if ka >= 0:
                # axis +-e_k: R0 @ Rot(e_k, +-q) mixes columns k+1 and k+2 (mod 3)
                th = qi * sg
                c = math.cos(th)
                s = math.sin(th)
                if ka == 0:
                    a01, a02 = c * a01 + s * a02, c * a02 - s * a01
                    a11, a12 = c * a11 + s * a12, c * a12 - s * a11
                    a21, a22 = c * a21 + s * a22, c * a22 - s * a21
                elif ka == 1:
                    a02, a00 = c * a02 + s * a00, c * a00 - s * a02
                    a12, a10 = c * a12 + s * a10, c * a10 - s * a12
                    a22, a20 = c * a22 + s * a20, c * a20 - s * a22
                else:
                    a00, a01 = c * a00 + s * a01, c * a01 - s * a00
                    a10, a11 = c * a10 + s * a11, c * a11 - s * a10
                    a20, a21 = c * a20 + s * a21, c * a21 - s * a20
            else:
                # R_i = R0 @ Rot(axis, q) = Rot_world(u, q) @ R0 (Rodrigues in world axes)
                c = math.cos(qi)
                s = math.sin(qi)
                cc = 1.0 - c
                m00 = c + cc * u0 * u0
                m01 = cc * u0 * u1 - s * u2
                m02 = cc * u0 * u2 + s * u1
                m10 = cc * u1 * u0 + s * u2
                m11 = c + cc * u1 * u1
                m12 = cc * u1 * u2 - s * u0
                m20 = cc * u2 * u0 - s * u1
                m21 = cc * u2 * u1 + s * u0
                m22 = c + cc * u2 * u2
                a00, a10, a20 = (m00 * a00 + m01 * a10 + m02 * a20,
                                 m10 * a00 + m11 * a10 + m12 * a20,
                                 m20 * a00 + m21 * a10 + m22 * a20)
                a01, a11, a21 = (m00 * a01 + m01 * a11 + m02 * a21,
                                 m10 * a01 + m11 * a11 + m12 * a21,
                                 m20 * a01 + m21 * a11 + m22 * a21)
                a02, a12, a22 = (m00 * a02 + m01 * a12 + m02 * a22,
                                 m10 * a02 + m11 * a12 + m12 * a22,
                                 m20 * a02 + m21 * a12 + m22 * a22)
            sx = oy * u2 - oz * u1
            sy = oz * u0 - ox * u2
            sz = ox * u1 - oy * u0
            tx, ty, tz = u0, u1, u2
        else:
            ox += u0 * qi
            oy += u1 * qi
            oz += u2 * qi
            sx, sy, sz = u0, u1, u2
            tx, ty, tz = 0.0, 0.0, 0.0
        vi = v[i]
        vx += sx * vi
        vy += sy * vi
        vz += sz * vi
        wx += tx * vi
        wy += ty * vi
        wz += tz * vi
        # bias: (V_i x S_i) v_i, motion cross (v, w) x (sv, sw) = (w x sv + v x sw, w x sw)
        bx += (wy * sz - wz * sy + vy * tz - vz * ty) * vi
        by += (wz * sx - wx * sz + vz * tx - vx * tz) * vi
        bz += (wx * sy - wy * sx + vx * ty - vy * tx) * vi
        ex += (wy * tz - wz * ty) * vi
        ey += (wz * tx - wx * tz) * vi
        ez += (wx * ty - wy * tx) * vi
        if qb is not None:
            bi = qb[i]
            bx += sx * bi
            by += sy * bi
            bz += sz * bi
            ex += tx * bi
            ey += ty * bi
            ez += tz * bi
        R[i, 0, 0], R[i, 0, 1], R[i, 0, 2] = a00, a01, a02
        R[i, 1, 0], R[i, 1, 1], R[i, 1, 2] = a10, a11, a12
        R[i, 2, 0], R[i, 2, 1], R[i, 2, 2] = a20, a21, a22
        p[i, 0], p[i, 1], p[i, 2] = ox, oy, oz
        S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5] = sx, sy, sz, tx, ty, tz
        V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5] = vx, vy, vz, wx, wy, wz
        A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5] = bx, by, bz, ex, ey, ez
        # J T on the active columns: the parent's, or zero where the column starts here
        for kk in range(tr.act_n[i]):
            c2 = tr.act[i, kk]
            if tr.act_par[i, kk]:
                Jr[i, 0, c2] = Jr[par, 0, c2]
                Jr[i, 1, c2] = Jr[par, 1, c2]
                Jr[i, 2, c2] = Jr[par, 2, c2]
                Jr[i, 3, c2] = Jr[par, 3, c2]
                Jr[i, 4, c2] = Jr[par, 4, c2]
                Jr[i, 5, c2] = Jr[par, 5, c2]
            else:
                Jr[i, 0, c2] = 0.0
                Jr[i, 1, c2] = 0.0
                Jr[i, 2, c2] = 0.0
                Jr[i, 3, c2] = 0.0
                Jr[i, 4, c2] = 0.0
                Jr[i, 5, c2] = 0.0
        for kk in range(tr.tnz_n[i]):
            c2 = tr.tnz[i, kk]
            tv = tr.T[i, c2]
            Jr[i, 0, c2] += sx * tv
            Jr[i, 1, c2] += sy * tv
            Jr[i, 2, c2] += sz * tv
            Jr[i, 3, c2] += tx * tv
            Jr[i, 4, c2] += ty * tv
            Jr[i, 5, c2] += tz * tv
    for i in range(nj):
        if tr.massive[i]:
            _world_inertia(R, p, tr.com, tr.inertia, w.cw, w.Icw, i)
    # frames
    nf = tr.fr_joint.size
    for f in range(nf):
        j = tr.fr_joint[f]
        fr = tr.fr_R[f]
        fpp = tr.fr_p[f]
        for a in range(3):
            w.fp[f, a] = p[j, a] + R[j, a, 0] * fpp[0] + R[j, a, 1] * fpp[1] + R[j, a, 2] * fpp[2]
            for b in range(3):
                w.fR[f, a, b] = R[j, a, 0] * fr[0, b] + R[j, a, 1] * fr[1, b] \
                    + R[j, a, 2] * fr[2, b]
    # closures: point velocity Jacobian J_lin + J_ang x p, velocity, classical acceleration
    for k in range(nc):
        f1 = 2 * k
        f2 = 2 * k + 1
        j1 = tr.fr_joint[f1]
        j2 = tr.fr_joint[f2]
        x1 = w.fp[f1]
        x2 = w.fp[f2]
        d0 = x2[0] - x1[0]
        d1 = x2[1] - x1[1]
        d2 = x2[2] - x1[2]
        # velocities and classical accelerations of both points
        pv1 = _point_vel(V, j1, x1)
        pv2 = _point_vel(V, j2, x2)
        pa1 = _point_acc(V, A, j1, x1, pv1)
        pa2 = _point_acc(V, A, j2, x2, pv2)
        for a in range(3):
            r0 = w.fR[f1, 0, a]
            r1 = w.fR[f1, 1, a]
            r2 = w.fR[f1, 2, a]
            w.res[3 * k + a] = r0 * d0 + r1 * d1 + r2 * d2
            w.Gv[3 * k + a] = r0 * (pv2[0] - pv1[0]) + r1 * (pv2[1] - pv1[1]) \
                + r2 * (pv2[2] - pv1[2])
            w.gamma[3 * k + a] = r0 * (pa2[0] - pa1[0]) + r1 * (pa2[1] - pa1[1]) \
                + r2 * (pa2[2] - pa1[2])
            for c2 in range(nr):
                w.G[3 * k + a, c2] = 0.0
            for kk in range(tr.act_n[j2]):
                c2 = tr.act[j2, kk]
                g0 = Jr[j2, 0, c2] + Jr[j2, 4, c2] * x2[2] - Jr[j2, 5, c2] * x2[1]
                g1 = Jr[j2, 1, c2] + Jr[j2, 5, c2] * x2[0] - Jr[j2, 3, c2] * x2[2]
                g2 = Jr[j2, 2, c2] + Jr[j2, 3, c2] * x2[1] - Jr[j2, 4, c2] * x2[0]
                w.G[3 * k + a, c2] += r0 * g0 + r1 * g1 + r2 * g2
            for kk in range(tr.act_n[j1]):
                c2 = tr.act[j1, kk]
                g0 = Jr[j1, 0, c2] + Jr[j1, 4, c2] * x1[2] - Jr[j1, 5, c2] * x1[1]
                g1 = Jr[j1, 1, c2] + Jr[j1, 5, c2] * x1[0] - Jr[j1, 3, c2] * x1[2]
                g2 = Jr[j1, 2, c2] + Jr[j1, 3, c2] * x1[1] - Jr[j1, 4, c2] * x1[0]
                w.G[3 * k + a, c2] -= r0 * g0 + r1 * g1 + r2 * g2
    # stations: rotation about K relative to the root crank joint, rates, rows
    root = q[i_crank]
    cr = math.cos(root)
    sr = math.sin(root)
    for k in range(nf - f_st):
        f = f_st + k
        j = tr.fr_joint[f]
        r00 = w.fR[f, 0, 0]
        r10 = w.fR[f, 1, 0]
        w.ang[k] = root + math.atan2(-sr * r00 + cr * r10, cr * r00 + sr * r10)
        w.w_st[k] = V[j, 5]
        for c2 in range(nr):
            w.jz[k, c2] = 0.0
        for kk in range(tr.act_n[j]):
            c2 = tr.act[j, kk]
            w.jz[k, c2] = Jr[j, 5, c2]


@_njit_inline
def _point_vel(V, j, x):
    return (V[j, 0] + V[j, 4] * x[2] - V[j, 5] * x[1],
            V[j, 1] + V[j, 5] * x[0] - V[j, 3] * x[2],
            V[j, 2] + V[j, 3] * x[1] - V[j, 4] * x[0])


@_njit_inline
def _point_acc(V, A, j, x, pv):
    # classical acceleration of a body point: a_O + alpha x p + w x v_p
    wx, wy, wz = V[j, 3], V[j, 4], V[j, 5]
    return (A[j, 0] + A[j, 4] * x[2] - A[j, 5] * x[1] + wy * pv[2] - wz * pv[1],
            A[j, 1] + A[j, 5] * x[0] - A[j, 3] * x[2] + wz * pv[0] - wx * pv[2],
            A[j, 2] + A[j, 3] * x[1] - A[j, 4] * x[0] + wx * pv[1] - wy * pv[0])


@_njit_inline
def _world_inertia(R, p, com, inertia, cw, Icw, i):
    """cw[i], Icw[i]: body i's world centre of mass and R I_c R^T (arrays, not the
    tuples: numba passes those by value)."""
    lc = com[i]
    for a in range(3):
        cw[i, a] = p[i, a] + R[i, a, 0] * lc[0] + R[i, a, 1] * lc[1] + R[i, a, 2] * lc[2]
    J = inertia[i]
    for a in range(3):
        t0 = R[i, a, 0] * J[0, 0] + R[i, a, 1] * J[1, 0] + R[i, a, 2] * J[2, 0]
        t1 = R[i, a, 0] * J[0, 1] + R[i, a, 1] * J[1, 1] + R[i, a, 2] * J[2, 1]
        t2 = R[i, a, 0] * J[0, 2] + R[i, a, 1] * J[1, 2] + R[i, a, 2] * J[2, 2]
        for b in range(3):
            Icw[i, a, b] = t0 * R[i, b, 0] + t1 * R[i, b, 1] + t2 * R[i, b, 2]


@_njit_inline
def _momentum(m, cx, cy, cz, Ic, v0, v1, v2, w0, w1, w2):
    """Spatial momentum at the origin of a body (m, c, I_c) moving with (v, w)."""
    # linear: m (v + w x c)
    l0 = m * (v0 + w1 * cz - w2 * cy)
    l1 = m * (v1 + w2 * cx - w0 * cz)
    l2 = m * (v2 + w0 * cy - w1 * cx)
    # angular: I_c w + c x l
    n0 = Ic[0, 0] * w0 + Ic[0, 1] * w1 + Ic[0, 2] * w2 + cy * l2 - cz * l1
    n1 = Ic[1, 0] * w0 + Ic[1, 1] * w1 + Ic[1, 2] * w2 + cz * l0 - cx * l2
    n2 = Ic[2, 0] * w0 + Ic[2, 1] * w1 + Ic[2, 2] * w2 + cx * l1 - cy * l0
    return l0, l1, l2, n0, n1, n2


@_njit
def nle_joint(tr, w, out):
    """Pinocchio's nonlinear effects (Coriolis, centrifugal, gravity) per joint into out
    (nj,), N m / N, at the state of the last :func:`tree_pass`. Writes w.F. Returns
    nothing: the full plant runs a copy compiled without numba's reference counting,
    and a returned array would carry a reference its callers never take
    (``_jit.without_refcounts``)."""
    nj = tr.ints[0]
    g = tr.gravity
    V, A, F = w.V, w.A, w.F
    for i in range(nj):
        if not tr.massive[i]:
            for a in range(6):
                F[i, a] = 0.0
            continue
        m = tr.mass[i]
        cx, cy, cz = w.cw[i, 0], w.cw[i, 1], w.cw[i, 2]
        Ic = w.Icw[i]
        v0, v1, v2, w0, w1, w2 = V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5]
        h = _momentum(m, cx, cy, cz, Ic, v0, v1, v2, w0, w1, w2)
        # I (A - gravity): the base accelerates at -g (as Pinocchio's RNEA)
        ia = _momentum(m, cx, cy, cz, Ic, A[i, 0] - g[0], A[i, 1] - g[1], A[i, 2] - g[2],
                       A[i, 3], A[i, 4], A[i, 5])
        # + V x* h: (w x l, w x n + v x l)
        F[i, 0] = ia[0] + w1 * h[2] - w2 * h[1]
        F[i, 1] = ia[1] + w2 * h[0] - w0 * h[2]
        F[i, 2] = ia[2] + w0 * h[1] - w1 * h[0]
        F[i, 3] = ia[3] + w1 * h[5] - w2 * h[4] + v1 * h[2] - v2 * h[1]
        F[i, 4] = ia[4] + w2 * h[3] - w0 * h[5] + v2 * h[0] - v0 * h[2]
        F[i, 5] = ia[5] + w0 * h[4] - w1 * h[3] + v0 * h[1] - v1 * h[0]
    for i in range(nj - 1, -1, -1):
        out[i] = 0.0
        for a in range(6):
            out[i] += w.S[i, a] * F[i, a]
        par = tr.parent[i]
        if par >= 0:
            for a in range(6):
                F[par, a] += F[i, a]


@_njit
def nle_reduced(tr, w, hj):
    """w.h = T^T nle (nr,) at the last :func:`tree_pass`; ``hj`` (nj,) scratch gets nle.
    Returns nothing (the rules of ``_jit.without_refcounts``: lean callers run it)."""
    nle_joint(tr, w, hj)
    nj = tr.ints[0]
    nr = tr.ints[1]
    for c in range(nr):
        w.h[c] = 0.0
    for i in range(nj):
        hi = hj[i]
        for kk in range(tr.tnz_n[i]):
            c = tr.tnz[i, kk]
            w.h[c] += tr.T[i, c] * hi


@_njit
def mass_reduced(tr, w):
    """w.Mz = T^T M T (nr, nr) at the last :func:`tree_pass`: the sum over bodies of
    (J_b T)^T I_b (J_b T), on each body's active columns (kg m^2, kg):
    :func:`mass_reduced_into` with scratch of its own."""
    mass_reduced_into(tr, w, np.empty((tr.ints[1], 6)))
    return w.Mz


@_njit_inline
def mass_reduced_into(tr, w, jb):
    """:func:`mass_reduced` with its scratch ``jb`` (nr, 6) given: for a caller
    compiled without numba's reference counting, which cannot allocate
    (:mod:`crank_slider.floating_kernel`). Writes w.Mz and returns nothing (the
    rules of ``_jit.without_refcounts``).

    Each body's active columns of J_b T and their momenta are gathered into
    contiguous (columns, 6) rows first (in ``jb``, ``w.mom``), so the pair products
    read unit-stride rows (22 % faster than reading ``w.Jr`` across its column
    stride, measured in one process, bitwise-close results)."""
    nj = tr.ints[0]
    nr = tr.ints[1]
    Mz = w.Mz
    Jr = w.Jr
    mom = w.mom
    for a in range(nr):
        for b in range(nr):
            Mz[a, b] = 0.0
    for i in range(nj):
        if not tr.massive[i]:
            continue
        m = tr.mass[i]
        cx, cy, cz = w.cw[i, 0], w.cw[i, 1], w.cw[i, 2]
        Ic = w.Icw[i]
        na = tr.act_n[i]
        for kk in range(na):
            c = tr.act[i, kk]
            j0, j1, j2 = Jr[i, 0, c], Jr[i, 1, c], Jr[i, 2, c]
            j3, j4, j5 = Jr[i, 3, c], Jr[i, 4, c], Jr[i, 5, c]
            jb[kk, 0] = j0
            jb[kk, 1] = j1
            jb[kk, 2] = j2
            jb[kk, 3] = j3
            jb[kk, 4] = j4
            jb[kk, 5] = j5
            h = _momentum(m, cx, cy, cz, Ic, j0, j1, j2, j3, j4, j5)
            for a in range(6):
                mom[kk, a] = h[a]
        for kb in range(na):
            cb = tr.act[i, kb]
            m0, m1, m2 = mom[kb, 0], mom[kb, 1], mom[kb, 2]
            m3, m4, m5 = mom[kb, 3], mom[kb, 4], mom[kb, 5]
            for ka in range(kb + 1):
                Mz[tr.act[i, ka], cb] += (jb[ka, 0] * m0 + jb[ka, 1] * m1 + jb[ka, 2] * m2
                                          + jb[ka, 3] * m3 + jb[ka, 4] * m4 + jb[ka, 5] * m5)
    for b in range(nr):
        for a in range(b):
            # act is ascending, so only Mz[a, b] with a <= b was filled
            Mz[b, a] = Mz[a, b]


@_njit
def reduced_accelerations(tr, w, tau_z, zdd, lam):
    """The reduced KKT solve at the last :func:`tree_pass`, :func:`nle_reduced` and
    :func:`mass_reduced` (:func:`reduced_accelerations_into`, with scratch of its own):
    writes zdd (nr,) and lam (3 nc,); returns 0, or k > 0 if Mz (k <= nr) or the Schur
    matrix is singular."""
    return reduced_accelerations_into(tr, w, tau_z, zdd, lam,
                                      np.empty((3 * tr.ints[2] + 1, tr.ints[1])))


@_njit_inline
def reduced_accelerations_into(tr, w, tau_z, zdd, lam, Y):
    """The reduced KKT solve at the last :func:`tree_pass`, :func:`nle_reduced` and
    :func:`mass_reduced`:

        [Mz  Gz^T; Gz 0] [z_ddot; -lambda] = [tau_z - h; b],  b = -gamma - Kd G v - Kp e,

    by the Schur complement of the closure rows (Mz is symmetric positive
    definite): Mz = L L^T, (Gz Mz^-1 Gz^T) lambda = b - Gz Mz^-1 f, z_ddot =
    Mz^-1 (f + Gz^T lambda) (27 % cheaper than elimination on the whole
    matrix, measured; the same solution to round-off). tau_z (nr,)
    generalized forces on the reduced coordinates, gravity excluded. Writes
    zdd (nr,) and lam (3 nc,) (the KKT solution's last block, as
    :func:`~crank_slider.reduction.reduced_dynamics_reference` returns it);
    returns 0, or k > 0 if Mz (k <= nr) or the Schur matrix is singular.
    L^-1 [Gz^T | f] is kept as rows (one per closure row and f), so every
    inner product runs over unit-stride memory: ``Y`` (3 nc + 1, nr), given (as
    :func:`mass_reduced_into`'s scratch).
    """
    nr = tr.ints[1]
    nc3 = 3 * tr.ints[2]
    kp = tr.floats[0]
    kd = tr.floats[1]
    L = w.kkt  # L in [:nr, :nr], the Schur system in [nr:, :nc3 + 1]
    Mz = w.Mz
    # Cholesky of Mz (lower)
    for j in range(nr):
        d = Mz[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return j + 1
        d = math.sqrt(d)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, nr):
            s = Mz[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
    # Y[c] = L^-1 (row c of Gz, c < nc3; f = tau_z - h, c = nc3), as rows
    m = nc3 + 1
    for c in range(m):
        yc = Y[c]
        for i in range(nr):
            s = w.G[c, i] if c < nc3 else tau_z[i] - w.h[i]
            Li = L[i]
            for k in range(i):
                s -= Li[k] * yc[k]
            yc[i] = s / Li[i]
    # Schur system S lam = b - Y_G^T y_f, S = Y_G^T Y_G (in rows nr.. of the scratch)
    yf = Y[nc3]
    for a in range(nc3):
        ya = Y[a]
        for b in range(nc3):
            yb = Y[b]
            s = 0.0
            for i in range(nr):
                s += ya[i] * yb[i]
            L[nr + a, b] = s
        s = -w.gamma[a] - kd * w.Gv[a] - kp * w.res[a]
        for i in range(nr):
            s -= ya[i] * yf[i]
        L[nr + a, nc3] = s
    # small dense solve in place (rows nr.., columns 0..nc3)
    S = L[nr:, :nc3 + 1]
    if _gauss_solve(S, nc3) != 0:
        return nr + 1
    # z_ddot = L^-T (y_f + Y_G lambda); the KKT unknown is -lambda
    for i in range(nr):
        zdd[i] = yf[i]
    for a in range(nc3):
        la = S[a, nc3]
        ya = Y[a]
        for i in range(nr):
            zdd[i] += ya[i] * la
        lam[a] = -la
    for i in range(nr - 1, -1, -1):
        s = zdd[i]
        for k in range(i + 1, nr):
            s -= L[k, i] * zdd[k]
        zdd[i] = s / L[i, i]
    return 0


@_njit
def _gauss_solve(K, n):
    """Solve in place the augmented system K[:n, :n] x = K[:n, n] (partial pivoting);
    the solution is left in K[:, n]. Returns 0 or the 1-based singular pivot."""
    for col in range(n):
        piv = col
        big = abs(K[col, col])
        for r in range(col + 1, n):
            if abs(K[r, col]) > big:
                big = abs(K[r, col])
                piv = r
        if big == 0.0:
            return col + 1
        if piv != col:
            for b in range(col, n + 1):
                t = K[col, b]
                K[col, b] = K[piv, b]
                K[piv, b] = t
        inv = 1.0 / K[col, col]
        for r in range(col + 1, n):
            f = K[r, col] * inv
            if f != 0.0:
                for b in range(col + 1, n + 1):
                    K[r, b] -= f * K[col, b]
    for r in range(n - 1, -1, -1):
        s = K[r, n]
        for b in range(r + 1, n):
            s -= K[r, b] * K[b, n]
        K[r, n] = s / K[r, r]
    return 0


@_njit
def energies(tr, w):
    """(kinetic, gravity potential, spring energy) in J at the last :func:`tree_pass`:
    1/2 sum_b V_b . (I_b V_b) (Pinocchio's computeKineticEnergy), Pinocchio's
    -sum m g . c (computePotentialEnergy), 1/2 sum k q^2."""
    g = tr.gravity
    V = w.V
    ke = 0.0
    pe = 0.0
    nj = tr.ints[0]
    for i in range(nj):
        if tr.massive[i]:
            m = tr.mass[i]
            cx, cy, cz = w.cw[i, 0], w.cw[i, 1], w.cw[i, 2]
            h = _momentum(m, cx, cy, cz, w.Icw[i], V[i, 0], V[i, 1], V[i, 2], V[i, 3],
                          V[i, 4], V[i, 5])
            for a in range(6):
                ke += V[i, a] * h[a]
            pe -= m * (g[0] * cx + g[1] * cy + g[2] * cz)
    se = 0.0
    for k in range(tr.k_idx.size):
        x = w.q[tr.k_idx[k]]
        se += tr.k_val[k] * x * x
    return 0.5 * ke, pe, 0.5 * se


@_njit
def station_accelerations(tr, w, zdd, out):
    """Angular accelerations about K (rad/s^2) of the 5 stations (out (5,)) for reduced
    accelerations zdd, at the last :func:`tree_pass`: bias plus J T zdd."""
    f_st = tr.ints[5]
    for k in range(5):
        j = tr.fr_joint[f_st + k]
        s = w.A[j, 5]
        for kk in range(tr.act_n[j]):
            c = tr.act[j, kk]
            s += w.Jr[j, 5, c] * zdd[c]
        out[k] = s
    return out


@_njit
def dynamics_at(tr, w, hj, q, v, tau_z, zdd, lam):
    """The reduced dynamics at joint state (q, v) (in the basis' subspace) under reduced
    generalized forces tau_z (nr,) (T^T tau, gravity excluded): :func:`tree_pass`,
    :func:`nle_reduced`, :func:`mass_reduced` and :func:`reduced_accelerations` in one
    call. Writes zdd (nr,) and lam (3 nc,); returns 0 or the singular pivot."""
    tree_pass(tr, q, v, w)
    nle_reduced(tr, w, hj)
    mass_reduced(tr, w)
    return reduced_accelerations(tr, w, tau_z, zdd, lam)


@_njit
def _dependent_step(tr, w, K, rhs, x):
    """x[dependent joints] -= G_dep^-1 rhs (G the last pass's closure Jacobian, rhs the
    closure residual for a Newton step on positions or G v for velocities), in place;
    K (nc3, nc3 + 1) scratch. Returns 0, or 1 for a singular dependent block."""
    nc3 = 3 * tr.ints[2]
    for a in range(nc3):
        for b in range(nc3):
            K[a, b] = w.G[a, tr.dep[b]]
        K[a, nc3] = rhs[a]
    if _gauss_solve(K, nc3) != 0:
        return 1
    for b in range(nc3):
        x[tr.dep_q[b]] -= K[b, nc3]
    return 0


@_njit
def project_state(tr, w, q, v, tol, max_iter, info):
    """Move (q, v) onto the closures in place, as ``CrankSlider.project_position`` and
    ``project_velocity`` do: Newton steps on the dependent joints until the largest
    closure residual is below ``tol`` (m), then the dependent velocities that
    make G v = 0. info[0] = Newton steps, info[1] = the residual (m) before the
    velocity step; returns 0, or 1 for a singular dependent block."""
    nc3 = 3 * tr.ints[2]
    K = np.empty((nc3, nc3 + 1))
    r = 0.0
    it = 0
    for it in range(max_iter + 1):
        tree_pass(tr, q, v, w)
        r = 0.0
        for a in range(nc3):
            if abs(w.res[a]) > r:
                r = abs(w.res[a])
        if r < tol or it == max_iter:
            break
        if _dependent_step(tr, w, K, w.res, q) != 0:
            return 1
    info[0] = it
    info[1] = r
    # velocities: G v = 0 by the dependent joints (the last pass is at this q)
    return _dependent_step(tr, w, K, w.Gv, v)
