"""The compiled tree kernels against Pinocchio on the same model, at seeded random states.

Independent reference: Pinocchio's own algorithms (crba, nonLinearEffects,
forwardKinematics with frame placements, frame Jacobians and classical
accelerations, computeKineticEnergy / computePotentialEnergy) on the model
the kernels were exported from. Tolerance 1e-10 relative to the largest
entry of each quantity: both sides do the same floating-point algebra in a
different order over chains of up to 44 joints (round-off ~1e-15 per
operation, measured 1e-15 .. 6e-14), so 1e-10 fails on any wrong term
(a missing Coriolis part is ~1e-2 of the forces at these speeds) and never
on round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider import _pin as P
from crank_slider import tree_kernel as tk
from crank_slider.plant import STATIONS
from crank_slider.reduction import ModalReduction, reduced_dynamics, reduced_dynamics_reference

RTOL = 1e-10


@pytest.fixture(scope="module")
def plant():
    return CrankSlider(EngineParameters.default(), reduction=ModalReduction(form="exact"))


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _random_joint_state(plant, rng):
    """Arbitrary joint positions and velocities (not on the closures): every joint,
    compliant or not, moved, so that every term of the algorithms is exercised."""
    q = 0.05 * rng.normal(size=plant.nv)
    q[plant.i_crank] = rng.uniform(0.0, 4 * np.pi)
    q[plant.i_piston] = 0.2 + 0.01 * rng.normal()
    v = 5.0 * rng.normal(size=plant.nv)
    v[plant.i_crank] = 150.0
    return q, v


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_full_model_kernels_match_pinocchio(plant, seed):
    # T = identity: the kernels' mass matrix is the joint-space M, their
    # nonlinear effects Pinocchio's nle, with every joint free
    rng = np.random.default_rng(seed)
    m, d = plant.model, plant.data
    tr = tk.export_tree(plant, np.eye(plant.nv))
    w = tk.new_work(tr)
    q, v = _random_joint_state(plant, rng)
    tk.tree_pass(tr, q, v, w)
    hj = np.zeros(plant.nv)
    tk.nle_reduced(tr, w, hj)
    assert _rel(hj, P.nonlinear_effects(m, d, q, v)) < RTOL
    assert _rel(w.h, hj) == 0.0  # T = I
    tk.mass_reduced(tr, w)
    assert _rel(w.Mz, P.mass_matrix(m, d, q)) < RTOL
    # frames the plant reads: closure points and stations
    P.forward_kinematics(m, d, q, v, np.zeros(plant.nv))
    P.update_frames(m, d)
    fids = [f for pair in plant._closure_frames for f in pair] + \
        [plant.station_frames[k] for k in STATIONS]
    for k, fid in enumerate(fids):
        assert _rel(w.fp[k], d.oMf[fid].translation) < RTOL
        assert np.max(np.abs(w.fR[k] - d.oMf[fid].rotation)) < RTOL
    # closures exactly as plant.closure_residual / closure_jacobian / closure_drift
    assert _rel(w.res, plant.closure_residual(q)) < RTOL
    g = plant.closure_jacobian(q)
    assert _rel(w.G, g) < RTOL
    assert _rel(w.Gv, g @ v) < RTOL
    assert _rel(w.gamma, plant.closure_drift(q, v)) < RTOL
    # stations as plant.station_kinematics (angles, rows) and their rates
    kin = plant.station_kinematics(q)
    assert _rel(w.ang, kin.angles) < RTOL
    assert _rel(w.jz, kin.jz) < RTOL
    assert _rel(w.w_st, kin.jz @ v) < RTOL
    # angular accelerations about K at a given joint acceleration
    a = 100.0 * rng.normal(size=plant.nv)
    acc = tk.station_accelerations(tr, w, a, np.zeros(5))
    ref = plant.station_accelerations(q, v, a)
    assert _rel(acc, [ref[k] for k in STATIONS]) < RTOL
    # energies: Pinocchio's kinetic and gravity potential, the springs' 1/2 k q^2
    ke, pe, se = tk.energies(tr, w)
    ke_ref, pot_ref = plant.energy(q, v)
    assert abs(ke - ke_ref) < RTOL * ke_ref
    assert abs(pe + se - pot_ref) < RTOL * abs(pot_ref)
    assert abs(se - plant.spring_energy(q)) < RTOL * plant.spring_energy(q)


@pytest.mark.parametrize("seed", [3, 4])
def test_reduced_kernels_match_pinocchio_projected(plant, seed):
    # on the basis: T^T M T, T^T nle and G T from Pinocchio's full queries
    rng = np.random.default_rng(seed)
    b = plant.basis
    m, d = plant.model, plant.data
    tr = tk.export_tree(plant)
    w = tk.new_work(tr)
    q0, v0 = _random_joint_state(plant, rng)
    q, v = b.T @ (b.T_pinv @ q0), b.T @ (b.T_pinv @ v0)
    tk.tree_pass(tr, q, v, w)
    tk.nle_reduced(tr, w, np.zeros(plant.nv))
    tk.mass_reduced(tr, w)
    assert _rel(w.Mz, b.T.T @ P.mass_matrix(m, d, q) @ b.T) < RTOL
    assert _rel(w.h, b.T.T @ P.nonlinear_effects(m, d, q, v)) < RTOL
    assert _rel(w.G, plant.closure_jacobian(q) @ b.T) < RTOL
    assert _rel(w.jz, plant.station_kinematics(q).jz @ b.T) < RTOL
    # kinetic energy 1/2 zd^T Mz zd is the bodies' sum
    zd = b.T_pinv @ v
    assert abs(0.5 * zd @ w.Mz @ zd - tk.energies(tr, w)[0]) < RTOL * tk.energies(tr, w)[0]


def test_reduced_dynamics_kernel_matches_the_pinocchio_reference(plant):
    # the production reduced_dynamics (kernels) against the Pinocchio
    # implementation (crba, nle, frame Jacobians, gesv) at a consistent
    # random state: the KKT solve's round-off (condition ~1e6) on top of
    # 1e-15 inputs stays below 1e-10 of the largest acceleration / force
    rng = np.random.default_rng(5)
    b = plant.basis
    q, _ = plant.assemble(0.7, 150.0)
    z = b.T_pinv @ q
    z[b.independent[1:]] += 1e-4 * rng.normal(size=b.independent.size - 1)
    q = plant.project_position(b.T @ z)
    zd = 50.0 * rng.normal(size=b.nr)
    zd[b.independent[0]] = 150.0
    v = plant.project_velocity(q, b.T @ zd)
    tau = 10.0 * rng.normal(size=plant.nv)
    a, lam = reduced_dynamics(plant, q, v, tau)
    a_ref, lam_ref = reduced_dynamics_reference(plant, q, v, tau)
    assert _rel(a, a_ref) < RTOL
    assert _rel(lam, lam_ref) < RTOL


def test_export_refuses_a_basis_without_unit_columns(plant):
    # the rigid-direction and closure solves read the dependent joints' unit
    # columns; a basis that mixes them is refused with the joint named
    t = plant.basis.T.copy()
    t[plant.i_piston, 0] = 0.5
    with pytest.raises(ValueError, match="is not a unit column"):
        tk.export_tree(plant, t)


def test_python_fallback_gives_the_compiled_results(plant, monkeypatch):
    # without numba the same functions run as Python: every kernel of the
    # module replaced by its ``py_func`` (as the fallback decorator leaves
    # them). Same floats in the same order, so equal to 1e-13 (fast-math
    # contraction in the compiled code moves the last bits)
    if not tk.numba_available():  # pragma: no cover - numba is a dependency
        pytest.skip("numba not installed: the kernels are the Python functions already")
    rng = np.random.default_rng(6)
    tr = tk.export_tree(plant)
    b = plant.basis
    q0, v0 = _random_joint_state(plant, rng)
    q, v = b.T @ (b.T_pinv @ q0), b.T @ (b.T_pinv @ v0)
    tau = rng.normal(size=b.nr)
    out = []
    for compiled in (True, False):
        w = tk.new_work(tr)
        zdd, lam = np.zeros(b.nr), np.zeros(6)
        if not compiled:
            for name in dir(tk):
                obj = getattr(tk, name)
                if hasattr(obj, "py_func"):
                    monkeypatch.setattr(tk, name, obj.py_func)
        assert tk.dynamics_at(tr, w, np.zeros(plant.nv), q, v, tau, zdd, lam) == 0
        out.append((zdd, lam, w.Mz.copy(), w.G.copy(), w.ang.copy()))
    for a, c in zip(*out, strict=True):
        assert _rel(a, c) < 1e-13
