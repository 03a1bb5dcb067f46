"""The full lumped plant's fast paths (issue 12, speed) against Pinocchio's own algorithms.

Each fast path replaces a Pinocchio pass read through the Python binding by
something cheaper; each is checked here against the slower, independent
computation it replaces, at deflected, off-closure or random states
(seeded), with the tolerance and its reason stated.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider import _pin as P
from crank_slider._kinematics import _stations_kernel, compiled_kernel
from crank_slider.plant import STATIONS

W = 150.0


@pytest.fixture(scope="module")
def plant():
    return CrankSlider(EngineParameters.default())


def _deflected(plant, theta, seed, scale=1e-3, project=True):
    rng = np.random.default_rng(seed)
    q, v = plant.assemble(theta, W)
    q[plant.elastic_joint_indices] += rng.normal(scale=scale,
                                                size=plant.elastic_joint_indices.size)
    if project:
        q = plant.project_position(q)
    v = v + rng.normal(scale=2.0, size=plant.nv)
    a = rng.normal(scale=1e3, size=plant.nv)
    return q, v, a


@pytest.mark.parametrize("kernel", ["compiled", "python"])
def test_chain_kinematics_against_pinocchio(plant, kernel):
    # angles, angular-velocity rows and angular accelerations about K of the
    # five stations from the chain kernel against Pinocchio's frame
    # Jacobians, station_angles and frame accelerations at a deflected state
    # with random rates: the same quantities by another algorithm, so equal
    # to round-off (1e-12 of their size; measured 0 and 1.7e-15 relative)
    if kernel == "compiled" and compiled_kernel() is None:  # pragma: no cover
        pytest.fail("numba is a dependency: the compiled kernel must load")
    fn = None if kernel == "compiled" else _stations_kernel
    for theta, seed in ((1.1, 5), (4.0, 6)):
        q, v, a = _deflected(plant, theta, seed)
        jz, ang, acc = plant._chain.evaluate_motion(q, v, a, kernel=fn)
        ang_ref = plant.station_angles(q)
        acc_ref = plant.station_accelerations(q, v, a)
        for k, name in enumerate(STATIONS):
            ref = P.frame_jacobian(plant.model, plant.data, q, plant.station_frames[name])[5]
            assert np.max(np.abs(jz[k] - ref)) <= 1e-12 * np.max(np.abs(ref))
            assert ang[k] == pytest.approx(ang_ref[name], abs=1e-12)
            assert acc[k] == pytest.approx(acc_ref[name], abs=1e-12 * np.max(np.abs(a)))
        jz2, ang2 = plant._chain.evaluate(q, kernel=fn)
        assert np.array_equal(jz2, jz) and np.array_equal(ang2, ang)


def test_station_kinematics_fill_data_false_leaves_data_and_agrees(plant):
    # the compiled path gives the Pinocchio path's StationKinematics (1e-12)
    # and does not touch data (a frame placement from another q stays put)
    q, _, _ = _deflected(plant, 2.0, 7)
    q_other, _, _ = _deflected(plant, 0.3, 8)
    ref = plant.station_kinematics(q)
    P.forward_kinematics(plant.model, plant.data, q_other)
    P.update_frames(plant.model, plant.data)
    before = np.array(plant.data.oMf[plant.f_piston].translation)
    fast = plant.station_kinematics(q, fill_data=False)
    assert np.max(np.abs(fast.jz - ref.jz)) <= 1e-12
    assert np.max(np.abs(fast.angles - ref.angles)) <= 1e-12
    assert np.array_equal(np.array(plant.data.oMf[plant.f_piston].translation), before)


def test_closure_state_from_constraint_datas(plant):
    # after constraintDynamics at a state off the closures (unprojected
    # deflection), the constraint datas' position errors and Jacobian are
    # the plant's closure_residual and closure_jacobian: same geometry, so
    # to round-off (1e-12 m; 1e-12 of the Jacobian's unit entries)
    q, v, _ = _deflected(plant, 0.7, 9, scale=1e-4, project=False)
    plant.accelerations(q, v, np.zeros(plant.nv))
    res, jac = P.closure_state_from_constraint_datas(
        plant.model, plant.data, plant.constraint_models, plant.constraint_datas)
    res_ref = plant.closure_residual(q)
    assert np.max(np.abs(res_ref)) > 1e-6  # the state is really off the closures
    assert np.max(np.abs(res - res_ref)) < 1e-12
    assert np.max(np.abs(jac - plant.closure_jacobian(q))) < 1e-12


def test_energies_from_the_factorised_data(plant):
    # kinetic energy from the mass matrix constraintDynamics left in data
    # (upper triangle) and gravity potential from its placements against
    # Pinocchio's own energy passes at (q, v): 1e-12 relative (round-off of
    # a 52-term quadratic form)
    q, v, _ = _deflected(plant, 2.5, 10)
    ke_ref, pe_ref = plant.energy(q, v)
    plant.accelerations(q, v, np.zeros(plant.nv))
    ke = P.kinetic_energy_from_factorised(plant.data, v)
    pe = P.potential_energy_from_data(plant.model, plant.data) + plant.spring_energy(q)
    assert ke == pytest.approx(ke_ref, rel=1e-12)
    assert pe == pytest.approx(pe_ref, rel=1e-12, abs=1e-12)


def test_kkt_inverse_mass_against_schur_complement(plant):
    # the modal Jacobian's A from Pinocchio's KKT factorisation against the
    # dense Schur-complement formula: they differ by the solver's
    # regularisation mu = 1e-9 only (measured 2.9e-11 of max |A|); 1e-8
    for theta in (0.0, 1.1, math.pi):
        q, _, _ = _deflected(plant, theta, 11)
        a_ref = plant.constrained_inverse_mass(q)
        a_fast = plant._kkt_inverse_mass(q)
        assert np.max(np.abs(a_fast - a_ref)) < 1e-8 * np.max(np.abs(a_ref))


def test_signals_rows_agree_with_observe(plant):
    # simulate's vectorised signals at each sample equal the single-state
    # observe() (its one definition) and the closure / energy methods at
    # that state: 1e-9 relative (the accelerations come from the same
    # constraintDynamics call; measured ~1e-13)
    from crank_slider.simulate import evaluate_signals

    rng = np.random.default_rng(12)
    qs, vs = [], []
    for theta in (0.2, 2.0, 5.5):
        q, v, _ = _deflected(plant, theta, int(rng.integers(1000)), scale=2e-4)
        qs.append(q)
        vs.append(plant.project_velocity(q, v))
    qs, vs = np.array(qs), np.array(vs)
    t = np.zeros(3)
    sig = evaluate_signals(plant, t, qs, vs, gas=None, load=12.0)
    for i in range(3):
        q, v = qs[i], vs[i]
        tau, _, _ = plant.applied_forces(q, v, 0.0, 12.0)
        a, _ = plant.accelerations(q, v, tau)
        obs = plant.observe(q, v, a)
        for k, val in obs.items():
            assert sig[k][i] == pytest.approx(val, rel=1e-9, abs=1e-12), k
        ke, pe = plant.energy(q, v)
        assert sig["kinetic_energy"][i] == pytest.approx(ke, rel=1e-12)
        assert sig["potential_energy"][i] == pytest.approx(pe, rel=1e-12)
        assert sig["constraint_residual"][i] == pytest.approx(
            np.max(np.abs(plant.closure_residual(q))), rel=1e-9, abs=1e-15)


@pytest.mark.slow
def test_default_cycle_1432_rpm_meets_the_accuracy_criterion(plant):
    # issue 12's target run: simulate's defaults (firing, friction, no load,
    # 1-degree outputs, stiff-static start, the full plant's Radau with step
    # projection and 90-degree chunks), one cycle at 1432 rpm. Criterion:
    # modal coordinates q1..q4 within 1e-3 of their amplitude (max |error| /
    # max |reference|) against DOP853 at rtol 1e-10 from the same start
    # (explicit, no numerical damping; an independent scheme). Measured
    # 1.8e-4 worst (q4). Closure residual at the samples below the physics
    # tests' 1e-9 m (measured 7.7e-10 m).
    from crank_slider.simulate import simulate

    t_end = 4 * math.pi / W
    r = simulate(plant, (0.0, t_end), theta_dot0=W)
    ref = simulate(plant, (0.0, t_end), theta_dot0=W, method="DOP853", rtol=1e-10,
                   max_nfev=None, max_wall_time=None, outputs="sensors")
    assert r.success and ref.success and r.t.size == ref.t.size == 721
    assert r.stats["method"] == "Radau" and r.stats["start"] == "stiff-static"
    dofs = plant.modes().dofs
    proj = plant._p_modes[:4]
    for i in range(4):
        b = ref.q[:, dofs] @ proj[i]
        assert np.max(np.abs(r.signals[f"q{i + 1}"] - b)) < 1e-3 * np.max(np.abs(b)), i
    assert r.stats["max_constraint_residual"] < 1e-9


def test_step_projection_reads_the_last_rhs_closure_errors(plant):
    # project_if_off at the state of the last right-hand side reads the
    # closure errors from the constraint datas; at another state (after a
    # Jacobian, which overwrites them) it recomputes them: both decide as
    # closure_residual does (an off-closure state is projected onto the
    # closures to Newton's 1e-14 m; an assembled one is left alone)
    from crank_slider.dynamics import Forcing, PlantODE

    ode = PlantODE(plant, Forcing(None, 0.0, 0.0, False))
    q_on, v_on = plant.assemble(0.9, W)
    q_off, v_off, _ = _deflected(plant, 0.9, 13, scale=1e-4, project=False)
    works = np.zeros(ode.nw)
    for q, v in ((q_on, v_on), (q_off, v_off)):
        y = np.concatenate([q, v, works])
        ode(0.0, y)
        via_datas = ode.project_if_off(y, 1e-10)
        ode.jac(0.0, y)
        via_kinematics = ode.project_if_off(y, 1e-10)
        if np.max(np.abs(plant.closure_residual(q))) <= 1e-10:
            assert via_datas is None and via_kinematics is None
        else:
            for out in (via_datas, via_kinematics):
                assert np.max(np.abs(plant.closure_residual(out[:plant.nq]))) < 1e-13
            assert np.array_equal(via_datas, via_kinematics)
