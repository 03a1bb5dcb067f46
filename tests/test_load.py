"""Load models (issue 11): the dynamometer (a PI speed controller) and the load step.

References: the PI loop's closed-form steady state (the integral action
holds the mean speed exactly; the integral settles where the mean load
balances the engine), the energy balance, and the load torques recomputed
from the truth's own motion. The rigid plant runs here (the load acts on
the rigid rotation; the elastic plant adds nothing to the controller).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider.acquisition import AcquisitionSettings, simulate_bench
from crank_slider.errors import ParameterError
from crank_slider.load import Dynamometer, LoadStep, describe_load, load_torque
from crank_slider.simulate import simulate

P0 = EngineParameters.default()
RPM = math.pi / 30
J_DEFAULT = 0.2565  # kg m^2: crank + rod and piston equivalent (observer.baselines)


# ------------------------------------------------------------ the models alone
def test_dynamometer_torque_and_gains():
    # T = T0 + kp (omega - omega_set) + ki (theta - theta0 - omega_set (t - t0))
    d = Dynamometer(150.0, 20.0, kp=3.0, ki=40.0).started(0.5, 1.0)
    assert d.t0 == 0.5 and d.theta0 == 1.0
    assert d.started(9.0, 9.0) == d  # started once: a restart keeps the start
    assert d.torque(0.5, 1.0, 150.0) == pytest.approx(20.0, abs=1e-12)
    assert d.torque(0.6, 1.0 + 15.0 + 0.01, 151.0) == pytest.approx(
        20.0 + 3.0 * 1.0 + 40.0 * 0.01, rel=1e-12)
    # for_engine places the linearised loop's poles: ki = J w^2, kp = 2 zeta J w
    g = Dynamometer.for_engine(J_DEFAULT, rpm=1432, load=31.0)
    w = 2 * math.pi * 2.0
    assert g.ki == pytest.approx(J_DEFAULT * w * w, rel=1e-12)
    assert g.kp == pytest.approx(2 * J_DEFAULT * w, rel=1e-12)
    # the class defaults are those gains for the default engine (3 digits)
    assert Dynamometer(150.0).kp == pytest.approx(g.kp, rel=1e-3)
    assert Dynamometer(150.0).ki == pytest.approx(g.ki, rel=1e-3)
    assert describe_load(d)["model"] == "dynamometer"


def test_load_step_torque():
    s = LoadStep(10.0, 5.0, at_time=1.0, rise_time=0.2)
    assert s.torque(0.99, 0.0, 100.0) == 10.0
    assert s.torque(1.1, 0.0, 100.0) == pytest.approx(12.5, rel=1e-12)  # half-way up
    assert s.torque(1.3, 0.0, 100.0) == 15.0
    c = LoadStep(Dynamometer(150.0, 10.0, kp=1.0, ki=0.0), 5.0, at_cycle=2).started(0.0, 0.0)
    assert c.torque(0.1, 4 * math.pi * 2 - 1e-9, 150.0) == pytest.approx(10.0)
    assert c.torque(0.1, 4 * math.pi * 2, 151.0) == pytest.approx(16.0)
    assert load_torque(7.0, 1.0) == 7.0 and load_torque(lambda t: 2 * t, 3.0) == 6.0
    assert describe_load(c)["base"]["model"] == "dynamometer"


@pytest.mark.parametrize("make, match", [
    (lambda: Dynamometer(0.0), r"omega_set must be a number from 5 to 1100 rad/s"),
    (lambda: Dynamometer(150.0, kp=-1.0), r"kp must be a number from 0 to 10000 N m s/rad"),
    (lambda: Dynamometer(150.0, ki=float("nan")), r"ki must be a number"),
    (lambda: Dynamometer(150.0, t0_load=1e5), r"t0_load must be a number from -10000"),
    (lambda: Dynamometer.for_engine(0.25, rpm=20), r"rpm must be a number from 50 to 10000"),
    (lambda: Dynamometer.for_engine(0.25, rpm=1432, bandwidth_hz=0.0), r"bandwidth_hz"),
    (lambda: LoadStep(10.0, 5.0), r"exactly one of at_time \(s\) and at_cycle"),
    (lambda: LoadStep(10.0, 5.0, at_time=1.0, at_cycle=2), r"exactly one of"),
    (lambda: LoadStep(10.0, 5.0, at_cycle=2, rise_time=0.1), r"rise_time applies to"),
    (lambda: LoadStep(10.0, 5.0, at_cycle=-1), r"at_cycle must be a number from 0"),
    (lambda: LoadStep("x", 5.0, at_time=1.0), r"base must be a number"),
])
def test_load_models_refuse_bad_input(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


# ------------------------------------------------------------ in the plant
def test_pi_loop_steady_state_closed_form():
    # rigid plant, no gas, no friction: nothing but the dynamometer does work,
    # so in the periodic steady state (a) the integral action holds the mean
    # speed at omega_set exactly (any difference would make the integral
    # grow), checked to 1e-6 over the last two revolutions (the transient
    # e^-(zeta w t) with w = 2 pi 10 Hz is 1e-8 by then), and (b) the mean
    # load is ~0, so the integral settles at e = theta - theta0 - omega_set t
    # = -T0 / ki, within 1 % (the speed's 0.25 % ripple from the rod's
    # varying inertia correlates with the load: kp mean(dw^2) / omega_set ~
    # 0.6 % of T0)
    plant = CrankSlider(P0, elastic=False)
    w_set = 150.0
    dyno = Dynamometer.for_engine(J_DEFAULT, rpm=w_set / RPM, load=5.0, bandwidth_hz=10.0)
    t_end = 0.45  # 10.7 revolutions
    res = simulate(plant, (0.0, t_end), theta0=0.0, theta_dot0=w_set, gas=None, load=dyno,
                   friction=False, output_step_deg=2.0)
    assert res.success
    t, th, thd = res.t, res.signals["theta"], res.signals["theta_dot"]
    # two whole revolutions, their ends at the same crank angle (t(theta) by
    # linear interpolation on 2-deg rows: 3e-8 of the window)
    thb = th[-1]
    ta, tb = np.interp([thb - 4 * math.pi, thb], th, t)
    last = t >= ta
    mean_speed = 4 * math.pi / (tb - ta)
    assert mean_speed == pytest.approx(w_set, rel=1e-6)
    e = th - w_set * t
    e_mean = np.trapezoid(e[last], t[last]) / (tb - ta)
    assert e_mean == pytest.approx(-5.0 / dyno.ki, rel=0.01)
    # the load signal is the dynamometer's torque at the plant's own motion
    # (generalized force on the crank rotation: minus the load, rigid lever 1)
    d0 = dyno.started(0.0, 0.0)
    expect = np.array([d0.torque(a, b, c) for a, b, c in zip(t, th, thd, strict=True)])
    assert np.allclose(-res.signals["load_torque"], expect, rtol=1e-9, atol=1e-9)
    assert res.meta["load"]["model"] == "dynamometer"


@pytest.fixture(scope="module")
def case2_held():
    # case 2's speed and load (1432 rpm, 31 N m) with the default dynamometer
    plant = CrankSlider(P0, elastic=False)
    dyno = Dynamometer(1432 * RPM, 31.0)
    rec, truth, _ = simulate_bench(P0, rpm=1432, load=dyno, cycles=3,
                                   settings=AcquisitionSettings.ideal(1.0), plant=plant)
    return dyno.started(0.0, -math.radians(5.0)), rec, truth


def test_default_dynamometer_holds_case_2(case2_held):
    # the engine needs ~16.6 N m at 1432 rpm; 31 N m of feed-forward is 14 N m
    # too much: the loop (2 Hz, critically damped) makes it up, and every
    # cycle-mean speed stays within 1 % of the set speed (measured: -0.88 %
    # in the first cycle, -0.05 % by the sixth)
    dyno, rec, truth = case2_held
    th, t = truth.theta, truth.t
    for k in range(3):
        a, b = np.interp([4 * math.pi * k, 4 * math.pi * (k + 1)], th, t)
        mean = 4 * math.pi / (b - a)
        assert abs(mean / dyno.omega_set - 1) <= 0.01, (k, mean)
    # the record's T_load is what the dynamometer applies: its torque at the
    # truth's motion on the same rows (ideal rows: exact edge times), to the
    # interpolation of the dense states (1e-9 rad, 1e-6 rad/s: 1e-5 N m)
    expect = np.array([dyno.torque(a, b, c) for a, b, c in
                       zip(truth.t, truth.theta, truth.theta_dot, strict=True)])
    assert np.allclose(rec.t_load, expect, atol=1e-4)
    assert np.allclose(truth.t_load, expect, atol=1e-4)
    # and it has come down from 31 N m towards what the engine needs
    assert np.mean(rec.t_load[-720:]) < 25.0


def test_load_step_on_a_held_engine():
    # a 10 N m step at the start of cycle 1 on top of the dynamometer: the
    # speed dips (a 10 N m excess on 0.2565 kg m^2 for a fraction of the
    # 2 Hz loop's time constant: a few 0.1 %) and the loop holds the
    # cycle-mean speed within 1 %; nothing of the step acts before cycle 1
    plant = CrankSlider(P0, elastic=False)
    base = Dynamometer(1432 * RPM, 16.6)
    step = LoadStep(base, 10.0, at_cycle=1)
    w = base.omega_set
    res = simulate(plant, (0.0, 3 * 4 * math.pi / w), theta0=0.0, theta_dot0=w, load=step,
                   output_step_deg=2.0)
    assert res.success
    t, th = res.t, res.signals["theta"]
    means = []
    for k in range(3):
        a, b = np.interp([4 * math.pi * k, 4 * math.pi * (k + 1)], th, t)
        means.append(4 * math.pi / (b - a) / w - 1)
    assert means[1] < means[0] - 1e-3  # the step slows the engine
    assert all(abs(m) <= 0.01 for m in means), means
    # the applied load minus the dynamometer's own torque at the plant's
    # motion is the step: 0 before cycle 1, 10 N m from its first row on
    applied = -res.signals["load_torque"]
    b0 = base.started(0.0, 0.0)
    dyn = np.array([b0.torque(a, b, c) for a, b, c in
                    zip(t, th, res.signals["theta_dot"], strict=True)])
    after = th >= 4 * math.pi
    assert np.allclose((applied - dyn)[~after], 0.0, atol=1e-9)
    assert np.allclose((applied - dyn)[after], 10.0, atol=1e-9)
    assert res.meta["load"]["model"] == "step"
