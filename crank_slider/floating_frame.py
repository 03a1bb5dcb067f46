"""The floating-frame (crank-frame Taylor) form of the reduced plant, built from the plant's
own Pinocchio model: the constant and first/second-order coefficients and a small "tail"
tree for the bodies that move far from the crank frame.

The reduced coordinates z (13, ``plant.basis``) split into
* z0: the crank rotation (root joint, RZ through the world origin). The crankshaft's
  kinetic energy does not depend on it (rotation about the root axis);
* zc = z[CI], CI = (bearing1_rock, crank modes 1..5, static pin shape): the crankshaft's
  small coordinates (all deflect 1e-5..1e-3 rad). Everything of the crankshaft in the
  crank frame (which turns with z0) is a function of zc only;
* the tail's own coordinates: rod_big_end (z2, a full turn a revolution), rod_tilt (z3),
  bearing 2's shell (z4, z5), the piston (z6).

Crankshaft part (42 compliant joints, 15 massive bodies): its kinetic energy
1/2 u^T Mc(zc) u over u = z_dot[CU], CU = (crank, CI), with Mc(zc) ~ Mc0 + sum_k zc_k Mc_k
(first order; the crank-crank entry Mc[0, 0] to second order: it multiplies
z0_dot^2, so its curvature is the centrifugal stiffness on the modes, ~1 % of their
stiffness at 1432 rpm; the Coriolis terms of that same kinetic energy in the kernel: the approximate
model stays Lagrangian), gravity potential -g . Rz(z0) (s0 + S1 zc) (s = sum m c in the
crank frame, first order).

Tail (a 15-joint tree run by a copy of tree_kernel.tree_pass with a bias acceleration per
joint): the crank joint; six virtual joints (Px, Py, Pz, then the rigid pin orientation,
then Rx, Ry, Rz) whose coordinates xi(zc) = xi0 + xi1 zc + 1/2 xi2(zc, zc) reproduce the
pin frame (joint pin_0_shear: the rod's parent) to second order; the rod (big end, tilt,
the three rod bending bodies merged into one: their coordinates are not in the basis);
three virtual prismatic joints for bearing 2's closure point on journal 2 (second order);
the shell (2 joints); the piston. Virtual joint rows of T are d xi/d z (the tail's T is
rewritten every evaluation), and xi2(zd, zd) is their bias acceleration: the tail's pose is
an exact function of z, so its kinetic energy, closure and their derivatives are consistent.

Station angles about K (gear, journal1, journal2, flywheel, pin): z0 + a_k zc +
1/2 zc A_k zc; their rates and generalized-force rows are that map's derivative.

All coefficients come from Pinocchio (frames, CRBA, centres of mass) by central finite
differences; :func:`check` compares the first-order ones with Pinocchio's frame
Jacobians and CRBA derivatives at a second step size.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from crank_slider import tree_kernel as tk
from crank_slider.plant import STATIONS

CRANK_SMALL = ("bearing1_rock", "crank_mode_1", "crank_mode_2", "crank_mode_3",
               "crank_mode_4", "crank_mode_5", "static_pin_1")


class FastModel(NamedTuple):
    """Arrays of the floating-frame model (numba takes the namedtuple as one argument)."""

    CI: np.ndarray          # (7,) int   small crank coordinates in z
    CU: np.ndarray          # (8,) int   crank-part velocity columns (crank first)
    cu_of_ci: np.ndarray    # (7,) int   position of CI[k] in CU
    Mc0: np.ndarray         # (8, 8)     crankshaft mass matrix on CU at zc = 0
    Mc1: np.ndarray         # (7, 8, 8)  d Mc / d zc_k
    s0: np.ndarray          # (3,)       sum m c of the crankshaft, crank frame (kg m)
    S1: np.ndarray          # (3, 7)     d s / d zc
    vrow: np.ndarray        # (9,) int   tail joints with a nonlinear map (pin 6, journal2 3)
    xi0: np.ndarray         # (9,)
    xi1: np.ndarray         # (9, 7)
    xi2: np.ndarray         # (9, 7, 7)
    st0: np.ndarray         # (5,)       station angles relative to z0 at zc = 0 (rad)
    st1: np.ndarray         # (5, 7)
    st2: np.ndarray         # (5, 7, 7)
    ints: np.ndarray        # (4,) int: tail piston joint, crank column, Mc1 != 0, 0
    H00: np.ndarray         # (7, 7)     d2 Mc[0, 0] / d zc2: the crank inertia to second
    #                         order (its centrifugal stiffness on the modes; the other
    #                         entries multiply elastic rates and stay first order)
    X2: np.ndarray          # (63, 7)    xi2 as rows (r, a): unit-stride loops
    ST2: np.ndarray         # (35, 7)    st2 likewise
    M1a: np.ndarray         # (56, 8)    Mc1 as rows (k, i)
    M1b: np.ndarray         # (7, 64)    Mc1 as rows k of the flattened (i, j)


def _taylor2(f, n, h1=1e-4, h2=1e-3):
    """f(x) ~ f0 + J x + 1/2 H(x, x) at x = 0 by central differences (f returns an array)."""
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


def _euler_xyz(R):
    """(a, b, c) with R = Rx(a) Ry(b) Rz(c) (no gimbal lock near the identity)."""
    b = np.arcsin(np.clip(R[0, 2], -1.0, 1.0))
    a = np.arctan2(-R[1, 2], R[2, 2])
    c = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([a, b, c])


def build(plant):
    """(FastModel, tail TreeArrays) of a reduced plant (``reduction="modal"``)."""
    m = plant.model
    d = m.createData()
    basis = plant.basis
    T = basis.T
    names = basis.names
    CI = np.array([names.index(k) for k in CRANK_SMALL], dtype=np.int64)
    CU = np.concatenate([[names.index("crank")], CI]).astype(np.int64)
    nr = T.shape[1]
    jid = {m.names[j]: j for j in range(1, m.njoints)}
    j_pin = jid["pin_0_shear"]
    fid_j2 = plant._closure_frames[1][1]      # station_journal2 (second frame of closure 2)
    assert m.frames[fid_j2].name == "station_journal2"
    st_fids = [plant.station_frames[k] for k in STATIONS]

    def q_of(zc):
        z = np.zeros(nr)
        z[CI] = zc
        return T @ z

    R_pin0 = None

    def pin_xi(zc):
        pin.forwardKinematics(m, d, q_of(zc))
        M = d.oMi[j_pin]
        return np.concatenate([M.translation, _euler_xyz(R_pin0.T @ M.rotation)])

    pin.forwardKinematics(m, d, q_of(np.zeros(7)))
    R_pin0 = d.oMi[j_pin].rotation.copy()

    def j2_xi(zc):
        pin.forwardKinematics(m, d, q_of(zc))
        pin.updateFramePlacements(m, d)
        return d.oMf[fid_j2].translation.copy()

    def st_ang(zc):
        pin.forwardKinematics(m, d, q_of(zc))
        pin.updateFramePlacements(m, d)
        return np.array([np.arctan2(d.oMf[f].rotation[1, 0], d.oMf[f].rotation[0, 0])
                         for f in st_fids])

    px0, px1, px2 = _taylor2(pin_xi, 7)
    jx0, jx1, jx2 = _taylor2(j2_xi, 7)
    sa0, sa1, sa2 = _taylor2(st_ang, 7)

    # the crankshaft alone: every body outside the tail (rod, shell, piston) massless
    tail_bodies = [jid[k] for k in ("rod_tilt", "rod_0_bending", "rod_1_bending",
                                    "rod_2_bending", "bearing2_shell_x", "bearing2_shell_z",
                                    "piston", "rod_big_end")]
    mc = pin.Model(m)
    for j in tail_bodies:
        mc.inertias[j] = pin.Inertia.Zero()
    dc = mc.createData()
    TU = T[:, CU]

    def mcz(zc):
        M = pin.crba(mc, dc, q_of(zc))
        M = np.triu(M) + np.triu(M, 1).T
        return TU.T @ M @ TU

    def s_of(zc):
        pin.centerOfMass(mc, dc, q_of(zc))
        return dc.mass[0] * dc.com[0]

    Mc0 = mcz(np.zeros(7))
    h = 1e-4
    Mc1 = np.array([(mcz(h * e) - mcz(-h * e)) / (2 * h) for e in np.eye(7)])
    _, m001, H00 = _taylor2(lambda zc: np.array([mcz(zc)[0, 0]]), 7)
    assert np.allclose(m001[0], Mc1[:, 0, 0], rtol=1e-6, atol=1e-12 * abs(Mc0[0, 0]))
    s0 = s_of(np.zeros(7))
    S1 = np.column_stack([(s_of(h * e) - s_of(-h * e)) / (2 * h) for e in np.eye(7)])

    z_ = np.zeros((1, 1))
    fm = FastModel(CI, CU, np.arange(1, 8, dtype=np.int64), Mc0, Mc1, s0, S1,
                   np.array([1, 2, 3, 4, 5, 6, 9, 10, 11], dtype=np.int64),
                   np.concatenate([px0, jx0]), np.concatenate([px1, jx1]),
                   np.concatenate([px2, jx2]), sa0, sa1, sa2,
                   np.array([14, int(CU[0]), int(np.any(Mc1 != 0.0)), 0], dtype=np.int64),
                   H00[0], z_, z_, z_, z_)
    c = np.ascontiguousarray
    fm = fm._replace(X2=c(fm.xi2.reshape(-1, 7)), ST2=c(fm.st2.reshape(-1, 7)),
                     M1a=c(Mc1.reshape(-1, 8)), M1b=c(Mc1.reshape(7, -1)))
    tr = _tail_tree(plant, CI, CU, R_pin0, jid)
    return fm, tr


def _tail_tree(plant, CI, CU, R_pin0, jid):
    """TreeArrays of the tail (15 joints, the same 13 reduced columns)."""
    m = plant.model
    basis = plant.basis
    names = basis.names
    nr = basis.nr
    col = {k: names.index(k) for k in ("crank", "rod_big_end", "rod_tilt", "bearing2_shell_x",
                                       "bearing2_shell_z", "piston")}
    I3 = np.eye(3)
    # (parent, kind, axis, placement R, placement p, inertia (m, com, I) or None, T row cols)
    RZ, RY, RX = (0, np.array([0., 0, 1])), (0, np.array([0., 1, 0])), (0, np.array([1., 0, 0]))
    PX, PY, PZ = (1, np.array([1., 0, 0])), (1, np.array([0., 1, 0])), (1, np.array([0., 0, 1]))
    pl = m.jointPlacements
    # the rod: rod_tilt's body and the three bending bodies at zero bending, in rod_tilt's frame
    jt = jid["rod_tilt"]
    rod = m.inertias[jt].copy()
    Mrel = pin.SE3.Identity()
    for k in ("rod_0_bending", "rod_1_bending", "rod_2_bending"):
        j = jid[k]
        Mrel = Mrel * pl[j]
        rod = rod + Mrel.act(m.inertias[j])
    fr_small = m.frames[plant._closure_frames[0][1]]
    assert fr_small.name == "small_end" and fr_small.parentJoint == jid["rod_2_bending"]
    small_pl = Mrel * fr_small.placement
    shell = m.inertias[jid["bearing2_shell_z"]]
    pis = m.inertias[jid["piston"]]
    for k in ("bearing2_shell_x", "crank", "rod_big_end"):
        assert m.inertias[jid[k]].mass == 0.0, k
    assert np.allclose(pl[jid["crank"]].homogeneous, np.eye(4))
    assert np.allclose(pl[jid["pin_0_shear"]].rotation, I3)
    small = set(range(nr)) - set(col.values()) - set(CU)
    assert not small, small
    J = [
        (-1, RZ, pl[jid["crank"]], None, [col["crank"]]),            # 0 crank
        (0, PX, pin.SE3.Identity(), None, list(CI)),                  # 1..3 pin position
        (1, PY, pin.SE3.Identity(), None, list(CI)),
        (2, PZ, pin.SE3.Identity(), None, list(CI)),
        (3, RX, pin.SE3(R_pin0, np.zeros(3)), None, list(CI)),        # 4..6 pin orientation
        (4, RY, pin.SE3.Identity(), None, list(CI)),
        (5, RZ, pin.SE3.Identity(), None, list(CI)),
        (6, RZ, pl[jid["rod_big_end"]], None, [col["rod_big_end"]]),  # 7 rod big end
        (7, RY, pl[jid["rod_tilt"]], rod, [col["rod_tilt"]]),         # 8 rod tilt + the rod
        (0, PX, pin.SE3.Identity(), None, list(CI)),                  # 9..11 journal2 point
        (9, PY, pin.SE3.Identity(), None, list(CI)),
        (10, PZ, pin.SE3.Identity(), None, list(CI)),
        (0, PX, pl[jid["bearing2_shell_x"]], None, [col["bearing2_shell_x"]]),  # 12, 13 shell
        (12, PZ, pl[jid["bearing2_shell_z"]], shell, [col["bearing2_shell_z"]]),
        (-1, PX, pl[jid["piston"]], pis, [col["piston"]]),            # 14 piston
    ]
    # the basis' own axes for the copied joints
    for k, ti in (("rod_big_end", 7), ("rod_tilt", 8), ("bearing2_shell_x", 12),
                  ("bearing2_shell_z", 13), ("piston", 14), ("crank", 0)):
        kind, ax = tk._joint_kind_axis(m.joints[jid[k]])
        assert kind == J[ti][1][0] and np.allclose(ax, J[ti][1][1]), k
    nj = len(J)
    parent = np.array([j[0] for j in J], dtype=np.int64)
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
    tnz = np.zeros((nj, nr), dtype=np.int64)
    tnz_n = np.zeros(nj, dtype=np.int64)
    act = np.zeros((nj, nr), dtype=np.int64)
    act_n = np.zeros(nj, dtype=np.int64)
    act_par = np.zeros((nj, nr), dtype=np.int64)
    active = np.zeros((nj, nr), dtype=bool)
    for i in range(nj):
        nz = np.flatnonzero(Tt[i])
        tnz_n[i] = nz.size
        tnz[i, :nz.size] = nz
        active[i] = Tt[i] != 0
        if parent[i] >= 0:
            active[i] |= active[parent[i]]
        a = np.flatnonzero(active[i])
        act_n[i] = a.size
        act[i, :a.size] = a
        if parent[i] >= 0:
            act_par[i, :a.size] = active[parent[i]][a]
    fr_pis = m.frames[plant._closure_frames[0][0]]
    fr_sh = m.frames[plant._closure_frames[1][0]]
    assert fr_pis.parentJoint == jid["piston"] and fr_sh.parentJoint == jid["bearing2_shell_z"]
    frames = [(14, fr_pis.placement), (8, small_pl), (13, fr_sh.placement),
              (11, pin.SE3.Identity())] + [(0, pin.SE3.Identity())] * 5
    fr_joint = np.array([f[0] for f in frames], dtype=np.int64)
    fr_R = np.array([f[1].rotation for f in frames])
    fr_p = np.array([f[1].translation for f in frames])
    kp, kd = plant.description.baumgarte
    full = tk.export_tree(plant)
    ints = np.array([nj, nr, 2, 0, 14, 4, 0, 0], dtype=np.int64)
    floats = np.array([float(kp), float(kd), float(plant.params.piston_area), 0.0])
    massive = ((mass != 0) | np.any(inertia != 0, axis=(1, 2))).astype(np.int64)
    pl_eye = np.array([np.array_equal(r, I3) for r in pl_R], dtype=np.int64)
    ax_k = np.array([int(np.argmax(np.abs(a))) for a in axis], dtype=np.int64)
    ax_sign = np.array([a[k] for a, k in zip(axis, ax_k, strict=True)])
    c = np.ascontiguousarray
    return tk.TreeArrays(parent, kind, c(axis), c(pl_R), c(pl_p), pl_eye, ax_k, ax_sign, mass,
                         c(com), c(inertia), massive, c(Tt), tnz, tnz_n, act, act_n, act_par,
                         fr_joint, c(fr_R), c(fr_p), full.gravity.copy(),
                         np.zeros(0, dtype=np.int64), np.zeros(0), full.Kz, full.Cz, ints,
                         floats, full.dep, full.dep_q, full.crank_col, full.p_theta,
                         full.p_modes, full.pth_q, full.pm_q, full.T_pinv)
