"""Rigid closed-loop plant against independent closed-form references."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import quad

from crank_slider import CrankSlider, EngineParameters
from crank_slider.geometry import crank_mass_properties
from crank_slider.plant import FRICTION_TERMS
from crank_slider.simulate import SimulationError, SimulationResult, simulate
from tests import closed_form as cf

P0 = EngineParameters.default()
NO_GRAVITY = P0.replace(gravity=0.0)


@pytest.fixture(scope="module")
def plant():
    return CrankSlider(P0, elastic=False)


@pytest.fixture(scope="module")
def free_plant():
    return CrankSlider(NO_GRAVITY, elastic=False)


def test_piston_position_closed_form(plant):
    # Newton assembly converges to 1e-14 m; the URDF stores lengths to 17
    # digits, so the two agree to round-off of 0.1 m lengths (~1e-15 m).
    r, l = P0.crank_radius, P0.rod_length
    for theta in np.linspace(0, 2 * np.pi, 73):
        x = plant.piston_position(theta)
        assert abs(x - cf.piston_position(theta, r, l)) < 1e-13
    assert abs(plant.piston_position(0.0) - (r + l)) < 1e-13
    # arrays: same shape back, the same values as one angle at a time
    grid = np.linspace(0, 4 * np.pi, 24).reshape(4, 6)
    x = plant.piston_position(grid)
    assert x.shape == (4, 6)
    assert np.max(np.abs(x - cf.piston_position(grid, r, l))) < 1e-13
    assert isinstance(plant.piston_position(np.float64(1.0)), float)
    with pytest.raises(ValueError, match="theta must be finite"):
        plant.piston_position([0.0, np.nan])


def test_effective_inertia_closed_form(plant):
    # J from S^T M S of the Pinocchio model vs. the textbook kinetic energy;
    # both exact, so only round-off remains (1e-12 relative).
    kw = cf.engine_kw(P0)
    for theta in np.linspace(0, 2 * np.pi, 37):
        j = plant.effective_inertia(theta)
        assert j == pytest.approx(cf.effective_inertia(theta, **kw), rel=1e-12)
    grid = np.linspace(0, 2 * np.pi, 13)
    j = plant.effective_inertia(grid)
    assert j.shape == grid.shape
    assert np.allclose(j, cf.effective_inertia(grid, **kw), rtol=1e-12, atol=0)


def test_crankshaft_inertia_equals_model_bodies(plant):
    # The crank body's inertia about the crank joint axis is what
    # crankshaft_inertia claims (same mass model), to round-off.
    jid = plant.model.getJointId("crank")
    inertia = plant.model.inertias[jid]
    i_axis = inertia.inertia + inertia.mass * (
        inertia.lever @ inertia.lever * np.eye(3) - np.outer(inertia.lever, inertia.lever))
    assert i_axis[2, 2] == pytest.approx(P0.crankshaft_inertia, rel=1e-12)
    # a sanity range for a 22 kg, 300 mm flywheel single (kg m^2)
    assert 0.2 < P0.crankshaft_inertia < 0.35


def test_tdc_piston_acceleration(free_plant):
    # At TDC dx/dtheta = 0, so the piston acceleration is x'' theta_dot^2 =
    # -r w^2 (1 + r/l) whatever theta_ddot is; Pinocchio's constrained
    # dynamics must give it to solver accuracy (1e-9 relative).
    r, l = P0.crank_radius, P0.rod_length
    for w in (73.3, 150.0):
        q, v = free_plant.assemble(0.0, w)
        sol = free_plant.forward_dynamics(q, v, np.zeros(free_plant.nv))
        expected = -r * w**2 * (1 + r / l)
        assert sol.a[free_plant.i_piston] == pytest.approx(expected, rel=1e-9)


def test_constraint_dynamics_matches_kkt(plant):
    # Pinocchio's proximal solver vs. a plain KKT solve with the closure
    # Jacobian and a finite-difference drift term (step 1e-7 s: error ~1e-7
    # relative on the drift, which is what the tolerance allows).
    rng = np.random.default_rng(7)
    for _ in range(5):
        theta, w = rng.uniform(0, 4 * np.pi), rng.uniform(50, 200)
        q, v = plant.assemble(theta, w)
        tau = rng.normal(scale=50.0, size=plant.nv)
        sol = plant.forward_dynamics(q, v, tau)
        m = plant.mass_matrix(q)
        h = pin.nonLinearEffects(plant.model, plant.data, q, v)
        jac = plant.closure_jacobian(q)
        eps = 1e-7
        jp = plant.closure_jacobian(pin.integrate(plant.model, q, v * eps))
        jm = plant.closure_jacobian(pin.integrate(plant.model, q, -v * eps))
        gamma = (jp - jm) @ v / (2 * eps)
        k = np.block([[m, jac.T], [jac, np.zeros((3, 3))]])
        a = np.linalg.solve(k, np.concatenate([tau - h, -gamma]))[: plant.nv]
        assert np.allclose(sol.a, a, rtol=1e-6, atol=1e-6 * np.max(np.abs(a)))
        assert sol.iterations < 30  # the proximal solver met its tolerance


def test_closure_jacobian_well_conditioned(plant):
    # every closure row has a motion to act on: no singular value below 1e-2
    # of the largest at TDC and at mid-stroke (the planar-mechanism trap)
    for theta in (0.0, math.pi / 2):
        q, _ = plant.assemble(theta)
        s = np.linalg.svd(plant.closure_jacobian(q), compute_uv=False)
        assert s.min() / s.max() > 1e-2


def _ten_revs(plant, w, **kw):
    return simulate(plant, (0.0, 10 * 2 * np.pi / w), theta_dot0=w, **kw)


@pytest.fixture(scope="module")
def free_run(free_plant):
    return _ten_revs(free_plant, 73.3, gas=None, friction=False, load=0.0)


def test_energy_conserved_forces_off(free_run):
    # DOP853 at rtol 1e-10 with projections every 30 deg: the issue asks for
    # a relative drift below 1e-8 over 10 revolutions.
    e = free_run.energy
    assert free_run.success
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-8


def test_constraint_residual_small(free_run):
    # shipped stabilisation (Baumgarte + projection): below 1e-9 m
    assert free_run.stats["max_constraint_residual"] < 1e-9


def test_crank_angle_against_quadrature(free_run):
    # With every force off, E = J(theta) theta_dot^2 / 2 is constant and
    # t(theta) = integral sqrt(J / 2E) dtheta (closed-form J, scipy quad at
    # 1e-13). Compare t at the simulated angles: an angle error of 1e-8 rad
    # corresponds to a time error of 1e-8 / theta_dot.
    kw = cf.engine_kw(NO_GRAVITY)
    e0 = free_run.energy[0]

    def dt_dtheta(th):
        return math.sqrt(cf.effective_inertia(th, **kw) / (2 * e0))

    th = free_run.theta
    idx = np.linspace(0, th.size - 1, 25).astype(int)
    for i in idx[1:]:
        t_ref, _ = quad(dt_dtheta, th[0], th[i], epsabs=1e-14, epsrel=1e-13, limit=400)
        angle_err = (free_run.t[i] - t_ref) * free_run.theta_dot[i]
        assert abs(angle_err) < 1e-8


@pytest.fixture(scope="module")
def firing_run(plant):
    return _ten_revs(plant, 150.0, load=20.0)


def test_energy_balance_all_forces_on(firing_run):
    # Change of mechanical energy (kinetic + gravity) = work of gas, load and
    # each friction term, each integrated along the run by the solver; the
    # works are of order 1e3 J, the tolerance 1e-7 of that (solver rtol 1e-10
    # plus projections).
    r = firing_run
    assert r.success
    w = sum(r.signals[f"work_{k}"] for k in ("gas", "load", *FRICTION_TERMS))
    de = r.energy - r.energy[0]
    scale = max(np.max(np.abs(r.signals[f"work_{k}"])) for k in ("gas", "load"))
    assert np.max(np.abs(de - w)) < 1e-7 * scale
    for k in FRICTION_TERMS:  # every term dissipates
        assert r.signals[f"work_{k}"][-1] < 0.0


def test_friction_signs_and_total(firing_run):
    r = firing_run
    parts = sum(r.signals[f"T_{k}"] for k in FRICTION_TERMS)
    assert np.allclose(parts, r.T_f, rtol=0, atol=1e-12)
    assert np.all(r.theta_dot > 0)
    assert np.all(r.T_f < 0)  # eq. 30 sign: friction resists forward rotation


def test_friction_generalized_forces_match_p_omega_closed_form(firing_run):
    # T_f on the crank rotation must equal what the closed-form rigid P-omega
    # (eq. 30) recovers from the simulated motion: J theta_dd + J'/2 theta_d^2
    # - gas + load - gravity. Both exact for the rigid plant; the finite
    # Baumgarte terms in the simulated accelerations limit agreement to ~1e-7 N m.
    r = firing_run
    kw = cf.engine_kw(P0)
    crank = crank_mass_properties(P0)  # a mass property, not kinematics under test
    tf = cf.p_omega_torque(r.theta, r.theta_dot, r.theta_ddot, r.p_gas, 20.0,
                           area=P0.piston_area, gravity=P0.gravity,
                           crank_unbalance=crank.mass * crank.com[0], **kw)
    assert np.max(np.abs(tf - r.T_f)) < 1e-5 * np.max(np.abs(r.T_f)) + 1e-6


def test_result_table_save_load(tmp_path, firing_run):
    df = firing_run.to_pandas()
    assert {"theta", "theta_dot", "T_f", "piston_position"} <= set(df.columns)
    path = tmp_path / "run.npz"
    firing_run.save(path)
    back = SimulationResult.load(path)
    assert np.array_equal(back.t, firing_run.t)
    assert np.array_equal(back.T_f, firing_run.T_f)
    assert back.stats["method"] == "DOP853"
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]  # no temp file left


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"theta_dot0": 0.0}, "theta_dot0"),
        ({"theta_dot0": float("nan")}, "theta_dot0"),
        ({"theta_dot0": 73.3, "rtol": -1.0}, "rtol"),
        # below the round-off floor (scipy would floor it at 100 eps and warn) and
        # above any step control: the field and the range are named
        ({"theta_dot0": 73.3, "rtol": 1e-16}, r"rtol must be between 1e-13 and 0\.1"),
        ({"theta_dot0": 73.3, "rtol": 0.5}, r"rtol must be between 1e-13 and 0\.1"),
        ({"theta_dot0": 73.3, "load": "heavy"}, "load"),
        ({"theta_dot0": 73.3, "gas": "petrol"}, "gas"),
    ],
)
def test_simulate_bad_input(plant, kwargs, match):
    with pytest.raises(SimulationError, match=match):
        simulate(plant, (0.0, 0.01), **kwargs)


def test_simulate_bad_span(plant):
    with pytest.raises(SimulationError, match="t_span"):
        simulate(plant, (0.1, 0.0), theta_dot0=73.3)


def test_interrupt_keeps_partial_result(plant):
    # a load function that raises KeyboardInterrupt after a while plays Ctrl-C
    calls = {"n": 0}

    def load(t):
        calls["n"] += 1
        if t > 0.02:
            raise KeyboardInterrupt
        return 0.0

    r = simulate(plant, (0.0, 0.1), theta_dot0=73.3, load=load)
    assert not r.success and "interrupted" in r.message
    assert 0 < r.t[-1] <= 0.021 + 1e-9
    assert r.t.size == r.theta.size


def test_public_names():
    # the contract of issue 2: crank_slider.simulate is the function
    import crank_slider

    assert crank_slider.simulate is simulate
    assert callable(crank_slider.simulate)
    assert crank_slider.EngineParameters is EngineParameters
