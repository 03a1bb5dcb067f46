"""Elastic plant: modes against an independent beam model, closures, energy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crank_slider import CrankSlider, ElasticSpec, EngineParameters
from crank_slider import _pin as P
from crank_slider.plant import FRICTION_TERMS
from crank_slider.simulate import simulate
from tests.reference import crank_grillage as fe

P0 = EngineParameters.default()


def _geometry(p):
    """The same shaft for the independent FE (field by field, no package code)."""
    names = {f.name for f in dataclasses.fields(fe.CrankGeometry)}
    return fe.CrankGeometry(**{n: getattr(p, n) for n in names})


@pytest.fixture(scope="module")
def plant():
    return CrankSlider(P0)  # elastic is the default plant


@pytest.fixture(scope="module")
def fe_modes():
    return fe.crank_modes(_geometry(P0), elements_per_member=8)


def test_default_is_elastic(plant):
    assert plant.elastic and plant.kind == "elastic"
    assert len(plant.elastic_joint_indices) > 10


def test_lowest_three_frequencies_match_beam_fe(plant, fe_modes):
    # issue 3: within 3 % of a Timoshenko grillage FE of the same drawing
    # (tests/reference: its own reading of the drawing, elastic junction
    # zones, the variant the lumping approximates). 3 %: the lumping's
    # discretisation with 2 sub-elements per member (rotary inertia and
    # shear lumped per segment), measured +0.1, 0.0, +1.7 % on modes 1-3
    # after issue 12 item 5; mode 3 (flywheel-stub bending) is the worst.
    f = plant.modes().frequencies_hz[:3]
    ref = fe_modes.frequencies_hz[:3]
    assert np.all(np.abs(f / ref - 1) < 0.03), (f, ref)
    assert np.all(np.diff(plant.modes().frequencies_hz) >= 0)


def test_modes_4_5_match_beam_fe_and_the_lumping_is_the_elastic_junction_variant(
        plant, fe_modes):
    # modes 4 (gear rocking) and 5 (gear against throw, torsion) within 3 %
    # too (measured +0.8, +0.1 %); and the lumping approximates the FE's
    # elastic-junction variant, not the rigid one: the rigid journal/pin
    # stretches inside the webs put the torsion modes 12 % (mode 2) and
    # 10 % (mode 5) higher, far outside the lumping's 3 %.
    f = plant.modes().frequencies_hz[:5]
    ref = fe_modes.frequencies_hz[:5]
    assert np.all(np.abs(f / ref - 1) < 0.03), (f, ref)
    rigid = fe.crank_modes(_geometry(P0), elements_per_member=8,
                           junctions="rigid").frequencies_hz[:5]
    for k in (1, 4):
        assert abs(f[k] / ref[k] - 1) < 0.03 < abs(f[k] / rigid[k] - 1)


def test_frequencies_converge_with_refinement(plant):
    # one more sub-element per member moves the lowest three by < 2 %
    n = plant.spec.crank_segments
    finer = CrankSlider(P0, spec=ElasticSpec(crank_segments=n + 1))
    f0, f1 = plant.modes().frequencies_hz[:3], finer.modes().frequencies_hz[:3]
    assert np.all(np.abs(f1 / f0 - 1) < 0.02)


def test_mode_character_matches_fe(plant, fe_modes):
    # the FE labels mode 2 the first torsion mode and modes 1, 3 bending
    md = plant.modes()
    assert md.torsion_fraction[1] > 0.8
    assert md.torsion_fraction[0] < 0.2 and md.torsion_fraction[2] < 0.2
    assert fe_modes.energy[1].twist_family > 0.8


def test_mode_scaling_and_decomposition(plant):
    # each shape's largest segment rotation is +1; a state built from
    # theta r + sum q_i phi_i decomposes back exactly (M-orthogonality)
    md = plant.modes()
    q0, _ = plant.assemble(0.0)
    rng = np.random.default_rng(3)
    amp = rng.normal(scale=1e-4, size=3)
    q = q0.copy()
    q[md.dofs] += 0.7 * md.rigid + amp @ md.shapes[:3]
    obs = plant.observe(q, np.zeros(plant.nv), np.zeros(plant.nv))
    assert obs["theta"] == pytest.approx(0.7, abs=1e-12)
    for i in range(3):
        # eigh's M-orthogonality with joint stiffnesses spread over 1e3..1e10
        # holds to ~1e-9 relative; 1e-7 leaves room for other BLAS builds
        assert obs[f"q{i + 1}"] == pytest.approx(amp[i], rel=1e-7, abs=1e-15)
    m = plant.model
    P.forward_kinematics(m, plant.data, q0)
    for i in range(3):
        rots = [P.frame_jacobian(m, plant.data, q0, fid)[3:][:, md.dofs] @ md.shapes[i]
                for fid, f in enumerate(m.frames) if f.name.startswith("seg")
                and f.type == P.pin.FrameType.BODY]
        rots = np.concatenate(rots)
        assert np.max(np.abs(rots)) == pytest.approx(1.0, rel=1e-12)
        assert rots[np.argmax(np.abs(rots))] == pytest.approx(1.0, rel=1e-12)


def test_rod_first_bending_pinned_pinned():
    # Euler-Bernoulli pinned-pinned: f1 = (pi / 2) / l^2 sqrt(E I / (rho A)).
    # The lumped shank also has the section's rotary inertia (a Rayleigh
    # beam), which lowers f1 by about 1.3 % here; 3 % is the bound.
    p = P0
    i_sec = p.rod_shank_depth * p.rod_shank_width**3 / 12
    area = p.rod_shank_depth * p.rod_shank_width
    f_ref = math.pi / 2 / p.rod_length**2 * math.sqrt(p.young_modulus * i_sec
                                                      / (p.density * area))
    f = [CrankSlider(p, spec=ElasticSpec(rod_segments=n)).rod_frequencies_hz[0]
         for n in (3, 6)]
    assert abs(f[1] / f_ref - 1) < 0.03
    assert abs(f[1] / f[0] - 1) < 0.01  # converged by refinement


def test_closure_jacobian_singular_values(plant):
    # every closure row acts on a motion: smallest singular value above
    # 1e-6 of the largest (measured ~0.05 at TDC and ~0.08 at mid-stroke)
    for theta in (0.0, math.pi / 2):
        q, _ = plant.assemble(theta)
        s = np.linalg.svd(plant.closure_jacobian(q), compute_uv=False)
        assert s.min() / s.max() > 1e-3


def test_throw_torsional_stiffness_vs_ker_wilson(plant):
    # static torque about K at journal 2 with journal 1's rotation held,
    # bearing 2 holding the shaft laterally; ratio to the empirical formula
    # reported and bounded loosely (empirical formulas are rough: factor 1.5)
    md = plant.modes()
    dofs = md.dofs
    q0, _ = plant.assemble(0.0)
    kfull = np.zeros((plant.nv, plant.nv))
    idx = plant.elastic_joint_indices
    kfull[idx, idx] = plant.joint_stiffness
    k = kfull[np.ix_(dofs, dofs)]
    m = plant.model
    P.forward_kinematics(m, plant.data, q0)
    jz2 = P.frame_jacobian(m, plant.data, q0, plant.station_frames["journal2"])[5, dofs]
    g = plant.closure_jacobian(q0)[4, dofs]
    free = np.arange(1, dofs.size)  # root rotation held
    kk = k[np.ix_(free, free)]
    a = np.block([[kk, g[free][:, None]], [g[free][None, :], np.zeros((1, 1))]])
    x = np.linalg.solve(a, np.concatenate([jz2[free], [0.0]]))[:-1]
    k_throw = 1.0 / (jz2[free] @ x)
    k_kw = fe.throw_torsional_stiffness_ker_wilson(_geometry(P0))
    assert 1 / 1.5 < k_throw / k_kw < 1.5


def _short(plant, w, revs, **kw):
    return simulate(plant, (0.0, revs * 2 * math.pi / w), theta_dot0=w, **kw)


def test_energy_conserved_forces_and_damping_off():
    # a quarter revolution at 1432 rpm, DOP853 rtol 1e-10: relative drift
    # below 1e-6 (the bound over 10 revolutions; see the slow test)
    p = P0.replace(gravity=0.0, structural_damping_ratio=0.0)
    pl = CrankSlider(p)
    r = _short(pl, 150.0, 0.25, gas=None, friction=False, load=0.0, method="DOP853",
               rtol=1e-10)
    e = r.energy
    assert r.success
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-6
    assert r.stats["max_constraint_residual"] < 1e-9
    # the proximal solver met its tolerance (30 = its cap) on the whole
    # trajectory; capped calls happen only in trial stages of rejected
    # explicit steps whose state is far off the closures (residual > 1e30 m)
    assert r.stats["max_solver_iterations_on_trajectory"] < 30


@pytest.mark.slow
def test_energy_conserved_ten_revolutions():
    p = P0.replace(gravity=0.0, structural_damping_ratio=0.0)
    pl = CrankSlider(p)
    r = _short(pl, 150.0, 10, gas=None, friction=False, load=0.0, method="DOP853",
               rtol=1e-10)
    e = r.energy
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-6
    assert r.stats["max_constraint_residual"] < 1e-9


def test_energy_balance_everything_on(plant):
    # firing, friction, load, gravity, damping: mechanical energy (kinetic +
    # gravity + springs) changes by the work of every force, to 1e-6 of the
    # gas work over 40 crank degrees around firing TDC
    w = 150.0
    t_end = math.radians(40) / w
    r = simulate(plant, (0.0, t_end), theta0=math.radians(350), theta_dot0=w, load=30.0,
                 method="DOP853", rtol=1e-9)
    assert r.success
    works = sum(r.signals[f"work_{k}"] for k in ("gas", "load", *FRICTION_TERMS, "damping"))
    de = r.energy - r.energy[0]
    assert np.max(np.abs(de - works)) < 1e-6 * np.max(np.abs(r.work_gas))
    assert r.work_damping[-1] <= 0.0
    assert r.stats["max_constraint_residual"] < 1e-9


def test_sensors_at_rest(plant):
    q, v = plant.assemble(0.4, 100.0)
    obs = plant.observe(q, v, np.zeros(plant.nv))
    assert obs["y1"] == pytest.approx(0.4, abs=1e-12)
    assert obs["y2"] == pytest.approx(0.4, abs=1e-12)
    assert obs["y3"] == pytest.approx(0.0, abs=1e-12)
    assert obs["y1_dot"] == pytest.approx(100.0, rel=1e-12)


@pytest.mark.slow
def test_stiffened_joints_recover_rigid_motion():
    # every compliant joint 100 x stiffer (E, and G through nu): the crank
    # speed follows the rigid plant's to 1e-4 relative over a whole cycle
    # at 700 rpm with the motored trace, friction and load (measured 5.5e-6
    # over half a revolution; the default elastic plant differs by about as
    # much, so the elastic effect on the mean rotation is small at 700 rpm).
    # Motored: a firing spike excites the stiffened shaft's MHz modes, which
    # the finite-difference Jacobian of Radau then needs tens of minutes for.
    w, t_end = 73.3, 4 * math.pi / 73.3
    rig = simulate(CrankSlider(P0, elastic=False), (0.0, t_end), theta_dot0=w, load=5.0,
                   gas="motored")
    stiff = CrankSlider(P0.replace(young_modulus=100 * P0.young_modulus))
    r = simulate(stiff, (0.0, t_end), theta_dot0=w, load=5.0, gas="motored", t_eval=rig.t)
    assert r.success
    assert np.max(np.abs(r.theta_dot / rig.theta_dot - 1)) < 1e-4


@pytest.mark.slow
def test_firing_1432_rpm_elastic_signals():
    # one firing cycle at 1432 rpm: the elastic part of y1 and of its
    # acceleration (Fig. 14's cause); measured at 0.5 % modal damping
    # (after issue 12 item 5, default start): |y1 - theta| up to 1.34 mrad,
    # elastic acceleration amplitude 1060 rad/s^2 against 1290 rad/s^2 of
    # theta_ddot (ratio 0.82), q1 1.11, q2 1.34, q3 0.12 mrad
    plant = CrankSlider(P0)
    r = simulate(plant, (0.0, 4 * math.pi / 150.0), theta_dot0=150.0, load=31.0,
                 output_step_deg=0.25)
    assert r.success and r.stats["max_solver_iterations_on_trajectory"] < 30
    amp = lambda x: np.ptp(x) / 2  # noqa: E731
    el_acc = amp(r.y1_ddot - r.theta_ddot)
    assert el_acc > 0.3 * amp(r.theta_ddot)  # "at least comparable"
    assert amp(r.y1 - r.theta) > 1e-4
    assert amp(r.q1) > amp(r.q3) and amp(r.q2) > amp(r.q3)
    assert r.stats["max_constraint_residual"] < 1e-9


def test_every_signal_has_a_unit_and_plots_label_it(plant):
    # every signal an elastic run returns (all outputs, then sensors only)
    # has an SI unit; spot checks against the documented units; plot()'s
    # axis labels carry them
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crank_slider.simulate import signal_unit

    span = (0.0, math.radians(2.0) / 150.0)
    full = simulate(plant, span, theta_dot0=150.0, load=31.0)
    sensors = simulate(plant, span, theta_dot0=150.0, load=31.0, outputs="sensors")
    units = {n: signal_unit(n) for n in (*full.signals, *sensors.signals)}
    assert {n for n, u in units.items() if not u} == {"solver_iterations"}
    want = {"theta": "rad", "theta_ddot": "rad/s^2", "q2_dot": "rad/s", "y3_ddot": "rad/s^2",
            "T_f": "N m", "T_skirt": "N m", "F_skirt": "N", "Q_valve_train": "N m",
            "work_gas": "J", "p_gas": "Pa", "piston_velocity": "m/s",
            "constraint_residual": "m", "throw_angle": "rad"}
    assert {n: units[n] for n in want} == want
    with pytest.raises(KeyError, match="no unit"):
        signal_unit("theta_dddot")
    ax = full.plot(("theta_dot", "T_f", "y1_ddot"))
    assert [a.get_ylabel() for a in ax] == ["theta_dot (rad/s)", "T_f (N m)",
                                            "y1_ddot (rad/s^2)"]
    plt.close("all")


@pytest.mark.slow
def test_default_integrator_meets_the_modal_accuracy_criterion(plant):
    # issue 12's criterion for simulate's defaults: modal coordinates q1..q4
    # within 1e-3 of their amplitude (max |error| / max |reference|) against
    # a tight reference (DOP853 rtol 1e-10, explicit: no numerical damping)
    # from the same default start. Window: 300 -> 420 deg at 1432 rpm,
    # through firing TDC, where the modes are excited hardest (over a whole
    # cycle benchmarks/bench_tolerance.py measured 8.6e-4 worst).
    w = 150.0
    kw = dict(theta0=math.radians(300.0), theta_dot0=w, load=31.0)
    t_end = math.radians(120.0) / w
    r = simulate(plant, (0.0, t_end), **kw)
    ref = simulate(plant, (0.0, t_end), method="DOP853", rtol=1e-10, **kw)
    assert r.success and ref.success
    assert r.stats["method"] == "Radau" and r.stats["start"] == "stiff-static"
    for name in ("q1", "q2", "q3", "q4"):
        a, b = r.signals[name], ref.signals[name]
        assert np.max(np.abs(a - b)) < 1e-3 * np.max(np.abs(b)), name
