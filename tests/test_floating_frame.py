"""The floating-frame coefficients (crank_slider.floating_frame) against independent references.

The builder takes its coefficients by central finite differences of Pinocchio's forward
kinematics, CRBA and centres of mass. They are checked here against Pinocchio's *analytic*
derivatives (joint / frame Jacobians, classical accelerations at a = 0, RNEA derivatives,
the centre-of-mass Jacobian, the kinetic energy), against forward kinematics at seeded
deflections of realistic size, and the tail tree against the full model's kinetic energy of
the same bodies. No numba kernel runs here (the coefficients are numpy and Pinocchio only).
"""

from __future__ import annotations

import pickle

import numpy as np
import pinocchio as pin
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider import floating_frame as ff
from crank_slider import tree_kernel as tk
from crank_slider.plant import STATIONS
from crank_slider.reduction import ModalReduction

P0 = EngineParameters.default()
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
# a second engine: 80 mm stroke (68) and a 110 mm rod (101), through the public fields
P1 = P0.replace(crank_radius=0.040, rod_length=0.110)

CASES = {
    "default": (P0, ModalReduction()),
    "crank_modes_3": (P0, ModalReduction(crank_modes=3)),
    "crank_modes_8": (P0, ModalReduction(crank_modes=8)),
    "static_none": (P0, ModalReduction(static_correction="none")),
    "engine_2": (P1, ModalReduction()),
}
_PLANTS: dict = {}


def _case(name):
    """(plant, FastModel, tail TreeArrays) of a case, built once per module."""
    if name not in _PLANTS:
        params, red = CASES[name]
        pl = CrankSlider(params, reduction=red)
        fm, tr = ff.floating_arrays(pl)
        _PLANTS[name] = (pl, fm, tr)
    return _PLANTS[name]


def _pin_joint(plant):
    m = plant.model
    return int(m.parents[m.getJointId("rod_big_end")])


def _maps_fk(plant, zc, ci):
    """The maps' truth at zc by forward kinematics: pin position (m, crank frame at
    z0 = 0), pin Euler XYZ relative to zc = 0, journal 2's point (m), station angles."""
    m = plant.model
    d = m.createData()
    T = plant.basis.T
    jp = _pin_joint(plant)
    pin.forwardKinematics(m, d, np.zeros(m.nq))
    R0 = d.oMi[jp].rotation.copy()
    pin.forwardKinematics(m, d, T[:, ci] @ zc)
    pin.updateFramePlacements(m, d)
    M = d.oMi[jp]
    R = R0.T @ M.rotation
    eul = np.array([np.arctan2(-R[1, 2], R[2, 2]), np.arcsin(R[0, 2]),
                    np.arctan2(-R[0, 1], R[0, 0])])
    st = [d.oMf[plant.station_frames[k]].rotation for k in STATIONS]
    return np.concatenate([M.translation, eul,
                           d.oMf[plant.station_frames["journal2"]].translation,
                           [np.arctan2(r[1, 0], r[0, 0]) for r in st]])


def _maps_taylor(fm, zc, order=2):
    """The FastModel's prediction of _maps_fk (first or second order)."""
    x0 = np.concatenate([fm.xi0, fm.st0])
    x1 = np.vstack([fm.xi1, fm.st1])
    x2 = np.concatenate([fm.xi2, fm.st2])
    out = x0 + x1 @ zc
    if order == 2:
        out = out + 0.5 * np.einsum("rab,a,b->r", x2, zc, zc)
    return out


def _jacobian_ref(plant, ci):
    """First-order maps (14, n_small) from Pinocchio's analytic Jacobians at zc = 0."""
    m = plant.model
    d = m.createData()
    TC = plant.basis.T[:, ci]
    jp = _pin_joint(plant)
    pin.computeJointJacobians(m, d, np.zeros(m.nq))
    pin.updateFramePlacements(m, d)
    R0 = d.oMi[jp].rotation
    Jp = pin.getJointJacobian(m, d, jp, LWA)
    Jj = pin.getFrameJacobian(m, d, plant.station_frames["journal2"], LWA)
    # station angle atan2(R10, R00) about K: its rate is the world z angular velocity when
    # the station frame's z axis is K (checked: the frames are Rz rotations at rest)
    Rs = [d.oMf[plant.station_frames[k]].rotation for k in STATIONS]
    assert max(np.max(np.abs(r[2] - [0.0, 0.0, 1.0])) for r in Rs) < 1e-12
    Js = np.array([pin.getFrameJacobian(m, d, plant.station_frames[k], LWA)[5]
                   for k in STATIONS])
    # Euler XYZ rates at the identity relative orientation = angular velocity in the
    # pin frame's own axes
    return np.vstack([Jp[:3] @ TC, R0.T @ Jp[3:] @ TC, Jj[:3] @ TC, Js @ TC])


def _second_order_ref(plant, ci):
    """Second-order maps (9, n, n) of the pin frame and journal 2's point from Pinocchio's
    accelerations at a = 0 (the bias term J_dot v, a quadratic form in v = T_C zc_dot),
    polarised: H(e_i, e_j) = (Q(e_i + e_j) - Q(e_i - e_j)) / 4."""
    m = plant.model
    d = m.createData()
    TC = plant.basis.T[:, ci]
    jp = _pin_joint(plant)
    fj2 = plant.station_frames["journal2"]
    q0, a0 = np.zeros(m.nq), np.zeros(m.nv)
    pin.forwardKinematics(m, d, q0)
    R0 = d.oMi[jp].rotation.copy()

    def quad(u):
        pin.forwardKinematics(m, d, q0, TC @ u, a0)
        pin.updateFramePlacements(m, d)
        vj, aj = d.v[jp], d.a[jp]
        pos = R0 @ (aj.linear + np.cross(vj.angular, vj.linear))  # classical, crank frame
        w = vj.angular
        # Euler XYZ at the identity: w = E(xi) xi_dot, E(0) = I, so
        # xi_ddot = w_dot - (dE/dxi . xi_dot) xi_dot = w_dot - (wy wz, -wx wz, wx wy)
        eul = aj.angular - np.array([w[1] * w[2], -w[0] * w[2], w[0] * w[1]])
        return np.concatenate([pos, eul, pin.getFrameClassicalAcceleration(m, d, fj2,
                                                                           LWA).linear])

    n = len(ci)
    E = np.eye(n)
    H = np.zeros((9, n, n))
    for i in range(n):
        for j in range(i + 1):
            H[:, i, j] = H[:, j, i] = (quad(E[i] + E[j]) - quad(E[i] - E[j])) / 4
    return H


def _crank_only(plant, gravity=True):
    m = pin.Model(plant.model)
    keep = set(int(i) for i in plant.modes().dofs)
    for j in range(1, m.njoints):
        if int(m.joints[j].idx_v) not in keep:
            m.inertias[j] = pin.Inertia.Zero()
    if not gravity:
        m.gravity.linear[:] = 0.0
    return m


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ---------------------------------------------------------------- first-order maps
@pytest.mark.parametrize("case", list(CASES))
def test_first_order_maps_match_pinocchio_jacobians(case):
    pl, fm, _ = _case(case)
    ref = _jacobian_ref(pl, fm.CI)
    x1 = np.vstack([fm.xi1, fm.st1])
    # central differences at H1_MAPS = 1e-7: truncation h^2 |f'''| / 6 and round-off,
    # measured <= 1.4e-14 over the cases; 1e-12 leaves two decades and catches any wrong
    # column, sign or frame (O(1) errors) or a step in the h^2 regime (1e-8 at h = 1e-4)
    for name, rows in (("pin position", slice(0, 3)), ("pin rotation", slice(3, 6)),
                       ("journal-2 point", slice(6, 9)), ("station angles", slice(9, 14))):
        assert _rel(x1[rows], ref[rows]) < 1e-12, (case, name)


# ---------------------------------------------------------------- crank mass matrix
@pytest.mark.parametrize("case", list(CASES))
def test_crank_mass_matrix_at_rest_is_the_kinetic_energy(case):
    pl, fm, _ = _case(case)
    mc = _crank_only(pl)
    d = mc.createData()
    TU = pl.basis.T[:, fm.CU]
    q0 = np.zeros(mc.nq)
    M = pin.crba(mc, d, q0)
    M = np.triu(M) + np.triu(M, 1).T
    # the same CRBA restricted by T: round-off only (1e-12 relative)
    assert _rel(fm.Mc0, TU.T @ M @ TU) < 1e-12
    # an independent algorithm: Pinocchio's kinetic energy (forward velocities) at seeded
    # rates, 1/2 u^T Mc0 u; round-off only
    rng = np.random.default_rng(12)
    for _ in range(3):
        u = rng.normal(size=fm.CU.size) * np.r_[150.0, np.full(fm.CI.size, 2.0)]
        ke = pin.computeKineticEnergy(mc, d, q0, TU @ u)
        assert abs(0.5 * u @ fm.Mc0 @ u - ke) < 1e-12 * ke


def _mc1_reference(mc, T, CU, CI):
    """d Mc / d zc_k from computeRNEADerivatives: at v = 0, a = T e_b and no gravity,
    rnea = M(q) a, so its analytic dtau/dq times T_C gives (dM/dq_C) T e_b."""
    d = mc.createData()
    TU, TC = T[:, CU], T[:, CI]
    q0, v0 = np.zeros(mc.nq), np.zeros(mc.nv)
    ref = np.zeros((len(CI), len(CU), len(CU)))
    for b in range(len(CU)):
        dtau_dq, _, _ = pin.computeRNEADerivatives(mc, d, q0, v0, TU[:, b])
        ref[:, :, b] = (TU.T @ dtau_dq @ TC).T
    return ref


@pytest.mark.parametrize("case", list(CASES))
def test_mass_matrix_first_order_is_zero_by_symmetry(case):
    pl, fm, _ = _case(case)
    mc = _crank_only(pl, gravity=False)
    ref = _mc1_reference(mc, pl.basis.T, fm.CU, fm.CI)
    scale = np.max(np.abs(fm.Mc0))
    # the throw plane's reflection makes Mc even in zc: the analytic derivative is zero
    # to round-off (1e-12 of max |Mc0| per unit zc), and so are the coefficients
    # (entries under their round-off level are zeroed), so the kernel skips them
    assert np.max(np.abs(ref)) < 1e-12 * scale
    assert np.max(np.abs(fm.Mc1)) < 1e-12 * scale
    assert fm.ints[2] == 0


def test_mass_matrix_first_order_of_an_asymmetric_crankshaft():
    # a 50 g mass 30 mm off the throw plane on the first web breaks the symmetry: the
    # finite-difference Mc1 must then be nonzero and match the RNEA derivatives
    pl, fm, _ = _case("default")
    mc = _crank_only(pl, gravity=False)
    web = next(j for j in range(1, mc.njoints)
               if "web" in mc.names[j] and mc.inertias[j].mass > 0.0)
    mc.inertias[web] = mc.inertias[web] + pin.Inertia(0.05, np.array([0.0, 0.03, 0.0]),
                                                      np.eye(3) * 1e-7)
    Mc0, Mc1, _ = ff.crank_mass_taylor(mc, pl.basis.T, fm.CU, fm.CI)
    ref = _mc1_reference(mc, pl.basis.T, fm.CU, fm.CI)
    scale = np.max(np.abs(Mc0))
    # not zero: well above the 1e-12 round-off level of the symmetric case
    assert np.max(np.abs(ref)) > 1e-6 * scale
    # FD at H1_MASS = 1e-4, the bottom of its error curve: 1.1e-8 of max |Mc1| measured
    # (round-off eps |M| / h is 1e-5 at 1e-7): 1e-7
    assert _rel(Mc1, ref) < 1e-7


@pytest.mark.parametrize("case", list(CASES))
def test_centrifugal_stiffness_against_rnea_derivatives(case):
    # reduced Lagrange: T^T rnea(q, v, 0) = Mz_dot z_dot - dKE/dz; at z_dot = e_crank the
    # first term vanishes (nothing depends on the crank angle), so the centrifugal force on
    # zc is -1/2 dMc00/dzc and its analytic derivative gives H00 = -2 T_C^T (drnea/dq) T_C
    pl, fm, _ = _case(case)
    mc = _crank_only(pl, gravity=False)
    d = mc.createData()
    T = pl.basis.T
    TC = T[:, fm.CI]
    dtau_dq, _, _ = pin.computeRNEADerivatives(mc, d, np.zeros(mc.nq), T[:, fm.CU[0]],
                                               np.zeros(mc.nv))
    ref = -2.0 * TC.T @ dtau_dq @ TC
    # second central differences at H2 = 1e-4: truncation h^2 |f''''| / 12 and round-off
    # eps |f| / h^2, measured 4.1e-8 (2.3e-6 at the prototype's 1e-3): 1e-6
    assert _rel(fm.H00, ref) < 1e-6
    assert _rel(fm.H00, fm.H00.T) < 1e-12  # symmetric by construction


@pytest.mark.parametrize("case", list(CASES))
def test_gravity_moment_against_centre_of_mass_jacobian(case):
    pl, fm, _ = _case(case)
    mc = _crank_only(pl)
    d = mc.createData()
    q0 = np.zeros(mc.nq)
    com = pin.centerOfMass(mc, d, q0)
    mass = d.mass[0]
    Jc = pin.jacobianCenterOfMass(mc, d, q0)
    # against the analytic centre of mass and its Jacobian: s0 round-off (measured 2e-18),
    # S1 FD at H1_COM = 1e-5 (measured 1.0e-10): 1e-12 and 1e-8
    assert _rel(fm.s0, mass * com) < 1e-12
    assert _rel(fm.S1, mass * Jc @ pl.basis.T[:, fm.CI]) < 1e-8


# ---------------------------------------------------------------- second-order maps
@pytest.mark.parametrize("case", ["default", "crank_modes_8", "engine_2"])
def test_second_order_maps_match_pinocchio_accelerations(case):
    pl, fm, _ = _case(case)
    ref = _second_order_ref(pl, fm.CI)
    # second differences at H2 = 1e-4 against the analytic bias accelerations: measured
    # <= 5.5e-8 over the cases (3e-7..6e-7 at the prototype's 1e-3): 1e-6
    for name, rows in (("pin position", slice(0, 3)), ("pin rotation", slice(3, 6)),
                       ("journal-2 point", slice(6, 9))):
        assert _rel(fm.xi2[rows], ref[rows]) < 1e-6, (case, name)


@pytest.mark.parametrize("case", ["default", "crank_modes_3", "static_none", "engine_2"])
def test_second_order_maps_predict_forward_kinematics(case):
    pl, fm, _ = _case(case)
    rng = np.random.default_rng(7)
    n = fm.CI.size
    for _ in range(3):
        # realistic deflections: 1e-4..1e-3 per coordinate, random signs
        zc = rng.uniform(1e-4, 1e-3, n) * rng.choice([-1.0, 1.0], n)
        truth = _maps_fk(pl, zc, fm.CI)
        zm = np.max(np.abs(zc))
        x1 = np.vstack([fm.xi1, fm.st1])
        x2 = np.concatenate([fm.xi2, fm.st2])
        lin = np.abs(x1) @ np.abs(zc)
        quad = 0.5 * np.einsum("rab,a,b->r", np.abs(x2), np.abs(zc), np.abs(zc))
        e1 = np.abs(_maps_taylor(fm, zc, 1) - truth)
        e2 = np.abs(_maps_taylor(fm, zc, 2) - truth)
        e2h = np.abs(_maps_taylor(fm, zc / 2, 2) - _maps_fk(pl, zc / 2, fm.CI))
        # the residual is the series' next term: ~|zc| times the size of the first two
        # (coefficients per unit rotation are O(1)); measured up to 2.4 times that over
        # these cases, 10 for the margin; it is 1e-9 m / 1e-9 rad at |zc| = 1e-3
        assert np.all(e2 <= 10.0 * zm * (zm * lin + quad) + 1e-15), case
        # and it is third order: halving zc divides the worst residual by 8 (measured 8.00;
        # a wrong xi2, an error that scales like zc^2, would give 4)
        for rows in (slice(0, 9), slice(9, 14)):
            ratio = np.max(e2[rows]) / np.max(e2h[rows])
            assert 7.0 < ratio < 9.0, (case, rows, ratio)
        # the second-order terms matter where they should (pin, journal 2): they take
        # the residual down at least 100x from the first-order map's (measured 1e3..3e3)
        assert np.max(e2[:9]) <= 1e-2 * np.max(e1[:9]), case


# ---------------------------------------------------------------- tail tree
def _tail_pinocchio(tr):
    """A Pinocchio model of the tail TreeArrays (independent of the tree kernels)."""
    mt = pin.Model()
    ids = []
    for i in range(tr.parent.size):
        parent = 0 if tr.parent[i] < 0 else ids[tr.parent[i]]
        ax = tr.axis[i]
        jm = (pin.JointModelRevoluteUnaligned(ax) if tr.kind[i] == tk.KIND_REVOLUTE
              else pin.JointModelPrismaticUnaligned(ax))
        j = mt.addJoint(parent, jm, pin.SE3(tr.pl_R[i], tr.pl_p[i]), f"tail_{i}")
        mt.appendBodyToJoint(j, pin.Inertia(tr.mass[i], tr.com[i], tr.inertia[i]),
                             pin.SE3.Identity())
        ids.append(j)
    return mt


def _tail_state(fm, tr, z, zd):
    """Tail joint coordinates and rates at reduced state (z, zd): unit rows of T, and the
    virtual rows from the second-order maps (as the kernel fills them)."""
    q, v = tr.T @ z, tr.T @ zd
    zc, zcd = z[fm.CI], zd[fm.CI]
    q[fm.vrow] = fm.xi0 + fm.xi1 @ zc + 0.5 * np.einsum("rab,a,b->r", fm.xi2, zc, zc)
    v[fm.vrow] = (fm.xi1 + np.einsum("rab,b->ra", fm.xi2, zc)) @ zcd
    return q, v


@pytest.mark.parametrize("case", ["default", "crank_modes_8", "engine_2"])
def test_tail_tree_kinetic_energy_and_closure_points(case):
    pl, fm, tr = _case(case)
    m = pl.model
    names = pl.basis.names
    # the full model with the crankshaft's bodies massless: the tail's kinetic energy
    mt_full = pin.Model(m)
    crank = set(int(i) for i in pl.modes().dofs)
    for j in range(1, m.njoints):
        if int(m.joints[j].idx_v) in crank:
            mt_full.inertias[j] = pin.Inertia.Zero()
    df = mt_full.createData()
    mt = _tail_pinocchio(tr)
    dt = mt.createData()
    rng = np.random.default_rng(3)
    n = fm.CI.size
    for _ in range(3):
        z = np.zeros(pl.basis.nr)
        zd = np.zeros(pl.basis.nr)
        z[fm.CI] = rng.uniform(1e-4, 1e-3, n) * rng.choice([-1.0, 1.0], n)
        zd[fm.CI] = rng.normal(size=n) * 2.0  # rad/s: a 3 kHz mode at 1e-4
        for k, (q_, v_) in {"crank": (0.7, 150.0), "rod_big_end": (-0.5, -160.0),
                            "rod_tilt": (0.2, 40.0), "bearing2_shell_x": (1e-5, 1e-2),
                            "bearing2_shell_z": (-1e-5, 2e-2), "piston": (0.05, 6.0)}.items():
            z[names.index(k)] = q_ + 0.1 * rng.normal() * abs(q_)
            zd[names.index(k)] = v_
        qf, vf = pl.basis.T @ z, pl.basis.T @ zd
        ke_full = pin.computeKineticEnergy(mt_full, df, qf, vf)
        qt, vt = _tail_state(fm, tr, z, zd)
        ke_tail = pin.computeKineticEnergy(mt, dt, qt, vt)
        # the tail's rates are the maps' to second order: the velocity error is the rate of
        # the O(zc^3) term, ~3 |zc|^2 |zc_dot| per unit lever, against the crank's
        # |z0_dot| per unit lever; squared in the energy (x 2): 6 |zc|^2 |zc_dot| / |z0_dot|
        # (2e-7 here); bound 10 times that ratio (measured up to 6.1 times it)
        zm, zdm = np.max(np.abs(z[fm.CI])), np.max(np.abs(zd[fm.CI]))
        ratio = zm ** 2 * zdm / abs(zd[names.index("crank")])
        err = ke_tail / ke_full - 1.0
        assert abs(err) < 10.0 * ratio, (case, err / ratio)
        # and it is that term: halving zc (rates kept) divides it by 4 (measured 3.99-4.00)
        zh = z.copy()
        zh[fm.CI] /= 2
        qh, vh = _tail_state(fm, tr, zh, zd)
        ke_h = pin.computeKineticEnergy(mt_full, df, pl.basis.T @ zh, vf)
        err_h = pin.computeKineticEnergy(mt, dt, qh, vh) / ke_h - 1.0
        assert 3.5 < err / err_h < 4.5, (case, err / err_h)
        # the closure points (tail frames 0..3 = the plant's closure frames) in the world:
        # the maps' O(zc^3) residual (measured 2.3e-10 m at |zc| <= 1e-3) must stay below
        # the 1e-9 m closure residual the plant's tests accept
        pin.forwardKinematics(mt, dt, qt)
        pin.forwardKinematics(m, df, qf)
        pin.updateFramePlacements(m, df)
        for k, fid in enumerate(f for pair in pl._closure_frames for f in pair):
            Mt = dt.oMi[int(tr.fr_joint[k]) + 1] * pin.SE3(tr.fr_R[k], tr.fr_p[k])
            assert np.max(np.abs(Mt.translation - df.oMf[fid].translation)) < 1e-9, (case, k)


def test_tail_contract_fields():
    pl, fm, tr = _case("default")
    row = {k: i for i, k in enumerate(ff.TAIL_JOINTS)}
    assert [ff.TAIL_JOINTS[i] for i in fm.vrow] == list(ff.VIRTUAL_JOINTS)
    assert fm.ints[0] == tr.ints[4] == row["piston"]
    assert tr.ints[3] == row["crank"] and fm.ints[1] == pl.basis.names.index("crank")
    assert tr.ints[0] == len(ff.TAIL_JOINTS) and tr.ints[1] == pl.basis.nr
    assert tr.ints[2] == len(pl._closure_frames) and tr.ints[5] == 2 * tr.ints[2]
    assert tr.dep[tr.ints[6]] == pl.basis.names.index("piston")
    for k in ff.TAIL_OWN + ("crank",):
        assert tr.T[row[k], pl.basis.names.index(k)] == 1.0 and tr.T[row[k]].sum() == 1.0


# ---------------------------------------------------------------- generalisation, errors
@pytest.mark.parametrize("case, expected", [
    ("default", ["bearing1_rock"] + [f"crank_mode_{i}" for i in range(1, 6)]
     + ["static_pin_1"]),
    ("crank_modes_3", ["bearing1_rock"] + [f"crank_mode_{i}" for i in range(1, 4)]
     + ["static_pin_1"]),
    ("crank_modes_8", ["bearing1_rock"] + [f"crank_mode_{i}" for i in range(1, 9)]
     + ["static_pin_1"]),
    ("static_none", ["bearing1_rock"] + [f"crank_mode_{i}" for i in range(1, 6)]),
    ("engine_2", list(ff.CRANK_SMALL)),
])
def test_small_coordinates_follow_the_basis(case, expected):
    pl, fm, tr = _case(case)
    n = len(expected)
    assert list(ff.crank_small_names(pl)) == expected
    assert [pl.basis.names[c] for c in fm.CI] == expected
    shapes = {"CU": (n + 1,), "cu_of_ci": (n,), "Mc0": (n + 1, n + 1), "Mc1": (n, n + 1, n + 1),
              "S1": (3, n), "xi1": (9, n), "xi2": (9, n, n), "st1": (5, n), "st2": (5, n, n),
              "H00": (n, n), "X2": (9 * n, n), "ST2": (5 * n, n), "M1a": (n * (n + 1), n + 1),
              "M1b": (n, (n + 1) ** 2)}
    for k, s in shapes.items():
        assert getattr(fm, k).shape == s, k
    assert tr.T.shape == (len(ff.TAIL_JOINTS), pl.basis.nr)


def test_unrepresentable_plants_raise():
    with pytest.raises(ValueError, match="rod_modes = 0"):
        ff.build(CrankSlider(P0, reduction=ModalReduction(rod_modes=1)))
    with pytest.raises(ValueError, match="reduction must be 'modal'"):
        ff.build(CrankSlider(P0))
    with pytest.raises(ValueError, match="elastic=True"):
        ff.build(CrankSlider(P0, elastic=False))


def test_arrays_built_once_and_not_pickled():
    pl, fm, tr = _case("default")
    assert ff.floating_arrays(pl)[0] is fm and ff.floating_arrays(pl)[1] is tr
    # the plant pickles as its description: the arrays are rebuilt, never serialised
    assert b"_floating_arrays" not in pickle.dumps(pl)
    back = pickle.loads(pickle.dumps(pl))
    assert "_floating_arrays" not in back.__dict__
    # and rebuilt on the unpickled plant: the same model gives the same coefficients
    # (bit for bit: the same arithmetic on the same model)
    fm2, _ = ff.floating_arrays(back)
    for k in fm._fields:
        assert np.array_equal(getattr(fm2, k), getattr(fm, k)), k
