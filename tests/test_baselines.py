"""The P-omega baselines (issue 11): ``lowpass`` (the paper's ref. 7) and ``taraza``
(ref. 8), through ``estimate`` like every method, and an engine description
error that reaches every method through ``params``.

References: motions with closed-form derivatives (synthetic rows), the mass
model's own inertia for the lumping, and the plant's truth (T_fa, the
P-omega method on the plant's exact rigid motion, observer.metrics) on
records of the rigid plant held at 1432 rpm by the dynamometer
(crank_slider.load); the elastic plant's records are in the slow tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crank_slider import CrankSlider, EngineParameters
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench
from crank_slider.load import Dynamometer
from observer.baselines import (
    lowpass_motion,
    lumped_inertias,
    lumped_weights,
    taraza_motion,
)
from observer.metrics import compare
from observer.pipeline import METHODS, estimate

P0 = EngineParameters.default()
RPM = math.pi / 30
W0 = 150.0  # rad/s
CYCLE = 4 * math.pi
# near the load the default engine needs to hold 1432 rpm (measured: 16.4-16.8
# N m over the cycles of a settled run), so the dynamometer's start transient is small
LOAD_1432 = 16.6


# ------------------------------------------------------------ synthetic motions
RAMP = 2e-4  # relative change of the mean speed per engine cycle


def _omega(th, ramp=RAMP):
    """A cycle-periodic speed (rad/s) with orders 0.5, 1, 3 and 7.5 on a slow ramp."""
    return W0 * (1 + ramp * th / CYCLE) * (1 + 0.03 * np.sin(th) + 0.02 * np.sin(3 * th + 1)
                                           + 0.01 * np.sin(th / 2) + 0.002 * np.cos(7.5 * th))


def _omega_prime(th, ramp=RAMP):
    """d omega / d theta of :func:`_omega`, by hand."""
    per = (1 + 0.03 * np.sin(th) + 0.02 * np.sin(3 * th + 1) + 0.01 * np.sin(th / 2)
           + 0.002 * np.cos(7.5 * th))
    dper = (0.03 * np.cos(th) + 0.06 * np.cos(3 * th + 1) + 0.005 * np.cos(th / 2)
            - 0.015 * np.sin(7.5 * th))
    return W0 * (ramp / CYCLE * per + (1 + ramp * th / CYCLE) * dper)


def _times(th, ramp=RAMP):
    """t(theta) = int dtheta / omega by a tight ODE solve (1e-12), independent of
    the methods' own differentiation."""
    sol = solve_ivp(lambda x, t: [1.0 / _omega(x, ramp)], (th[0], th[-1]), [0.0], t_eval=th,
                    rtol=1e-12, atol=1e-15, method="DOP853")
    return sol.y[0]


@pytest.fixture(scope="module")
def synthetic():
    th = np.arange(0.0, 3 * CYCLE + 1e-9, math.radians(1.0))
    return th, _times(th)


def test_lowpass_passes_a_motion_below_its_cutoff(synthetic):
    # every order of the motion (<= 7.5) is far below a 40-order cutoff: the
    # filter passes it (a 4th-order Butterworth twice: gain 1 - 1e-11 at 0.19
    # of the cutoff) and theta_ddot = omega domega/dtheta matches the closed
    # form to the three-point differences' error (h^2 / 6 omega''' ~ 2e-3 of
    # the RMS at 1 deg) inside; the end rows' differences take their
    # neighbour's stencil (first order in the second derivative: h x order 3
    # ~ 5 % of the local value at worst), spread over a few rows by the
    # filter: 2 % of the RMS there
    th, t = synthetic
    acc = _omega(th) * _omega_prime(th)
    rms = np.sqrt(np.mean(acc**2))
    out_th, w, a, st = lowpass_motion(t, th, cutoff_order=40.0)
    assert np.array_equal(out_th, th) and st["resampled"].startswith("no")
    assert np.max(np.abs(w - _omega(th))) <= 1e-4 * W0
    inner = slice(60, -60)
    assert np.max(np.abs(a - acc)[inner]) <= 3e-3 * rms
    assert np.max(np.abs(a - acc)) <= 2e-2 * rms
    # a 5-order cutoff removes the 7.5-order line (4th order twice: 2 x 24 dB
    # per octave, -36 dB at 1.5 times the cutoff) and keeps order 3 within 1 %
    _, _, a5, _ = lowpass_motion(t, th, cutoff_order=5.0)
    a75 = W0 * W0 * (-0.015) * np.sin(7.5 * th)  # the 7.5-order line's leading term
    resid = (a5 - (acc - a75))[inner]
    assert np.sqrt(np.mean(resid**2)) <= 0.05 * np.sqrt(np.mean(a75**2)) + 1e-2 * rms


def test_lowpass_resamples_rows_uniform_in_time(synthetic):
    # rows uniform in time (not in angle) are resampled to a uniform angle:
    # the same motion to the cubic spline's interpolation error (1e-3 of RMS)
    th, t = synthetic
    tu = np.linspace(t[0], t[-1], th.size)
    thu = solve_ivp(lambda _, x: _omega(x), (tu[0], tu[-1]), [th[0]], t_eval=tu,
                    rtol=1e-12, atol=1e-12, method="DOP853").y[0]
    acc = _omega(thu) * _omega_prime(thu)
    _, w, a, st = lowpass_motion(tu, thu, cutoff_order=40.0)
    assert st["resampled"].startswith("uniform crank angle")
    inner = slice(60, -60)
    assert np.max(np.abs(w - _omega(thu))[inner]) <= 2e-4 * W0
    assert np.max(np.abs(a - acc)[inner]) <= 5e-3 * np.sqrt(np.mean(acc**2))


def test_taraza_fit_is_exact_for_a_periodic_motion(synthetic):
    # a steady motion (no ramp): omega has orders up to 7.5, so 1 / omega and
    # t(theta) have the powers of its 6 % fluctuation at multiples of them
    # (0.06^n at order 7.5 n); harmonics to order 60 leave ~0.06^8 = 2e-10.
    # theta_dot matches the closed form to 1e-8 of W0 and theta_ddot to 1e-6
    # of its RMS (the ODE's 1e-12 in t, differentiated twice through
    # harmonics up to order 60: k^2 = 3600 times)
    th, _ = synthetic
    t = _times(th, ramp=0.0)
    y1 = th + 1e-3 * np.sin(5 * th)  # elastic motion at the gear end ...
    y2 = th - 1e-3 * np.sin(5 * th) * (0.25 / 0.75)  # ... against the flywheel
    acc = _omega(th, 0.0) * _omega_prime(th, 0.0)
    out, w, a, st, diag = taraza_motion(t, y1, y2, (0.25, 0.75), max_order=60.0)
    # the weighted mean cancels the two-inertia mode exactly
    assert np.max(np.abs(out - th)) <= 1e-12
    assert np.max(np.abs(w - _omega(th, 0.0))) <= 1e-8 * W0
    assert np.max(np.abs(a - acc)) <= 1e-6 * np.sqrt(np.mean(acc**2))
    assert st["harmonics"] == 120 and diag["speed_drift"] < 1e-9
    assert "steady state (the method's assumption holds)" in diag["steady_state"]
    # a mean speed drifting by 1.5 % a cycle is flagged (not refused): the
    # cycle-mean speeds from the rows, first to last complete cycle (3 %)
    t_d = _times(th, ramp=0.015)
    *_, diag = taraza_motion(t_d, th, th, (0.5, 0.5))
    assert diag["speed_drift"] == pytest.approx(0.03, rel=0.05)
    assert "NOT steady state" in diag["steady_state"]
    with pytest.raises(ValueError, match="max_order must be between 0.5 and"):
        taraza_motion(t, y1, y2, (0.25, 0.75), max_order=500.0)
    with pytest.raises(ValueError, match="trend_cycles must be between 0.5 and 1000"):
        taraza_motion(t, y1, y2, (0.25, 0.75), trend_cycles=0.1)
    with pytest.raises(ValueError, match="at least one complete 720-deg cycle"):
        taraza_motion(t[:300], y1[:300], y2[:300], (0.25, 0.75))


def test_lowpass_settings_are_checked(synthetic):
    th, t = synthetic
    with pytest.raises(ValueError, match="cutoff_order must be between 0.5 and"):
        lowpass_motion(t, th, cutoff_order=0.1)
    with pytest.raises(ValueError, match="not both"):
        lowpass_motion(t, th, cutoff_order=5.0, cutoff_hz=100.0)
    with pytest.raises(ValueError, match="filter_order must be an integer from 1 to 10"):
        lowpass_motion(t, th, filter_order=0)
    # cutoff_hz is turned into orders at the record's mean speed
    _, _, _, st = lowpass_motion(t, th, cutoff_hz=240.0)
    rev_hz = (th[-1] - th[0]) / (t[-1] - t[0]) / (2 * math.pi)
    assert st["cutoff_order"] == pytest.approx(240.0 / rev_hz, rel=1e-12)


def test_lumped_inertias_add_up_to_the_mass_model():
    # the lever rule only splits the inertia: gear + flywheel = the
    # crankshaft's own polar inertia (EngineParameters.crankshaft_inertia,
    # the combined mass model) + the rod and piston's (m_rot + m_osc/2) r^2
    j = lumped_inertias(P0)
    share = P0.rod_cg_from_big_end / P0.rod_length
    j_rs = (P0.rod_mass * (1 - share)
            + 0.5 * (P0.piston_mass + P0.rod_mass * share)) * P0.crank_radius**2
    assert j["total"] == pytest.approx(P0.crankshaft_inertia + j_rs, rel=1e-12)
    assert j["gear"] + j["flywheel"] == pytest.approx(j["total"], rel=1e-15)
    # the default engine's flywheel (0.25 kg m^2 of 0.257) sits at the rear
    w1, w2 = lumped_weights(P0)
    assert 0.0 < w1 < 0.05 and w1 + w2 == pytest.approx(1.0, abs=1e-15)
    # a uniformly scaled mass model has the same weights (a 20 % error in
    # the engine file changes P-omega's inertia, not the lumping)
    assert lumped_weights(P0.scaled(0.8)) == pytest.approx((w1, w2), rel=1e-12)


# ------------------------------------------------------------ records
@pytest.fixture(scope="module")
def rigid_run():
    """Two cycles of the rigid plant held at 1432 rpm by the dynamometer."""
    plant = CrankSlider(P0, elastic=False)
    dyno = Dynamometer(1432 * RPM, LOAD_1432)
    _, _, sim = simulate_bench(P0, rpm=1432, load=dyno, cycles=2,
                               settings=AcquisitionSettings.ideal(1.0), plant=plant)
    rec, truth = acquire(sim, AcquisitionSettings.ideal(1.0), gas="default",
                         load=dyno.started(0.0, -math.radians(5.0)), cycles=2, plant=plant)
    return rec, truth


def test_baselines_on_an_ideal_rigid_record(rigid_run):
    # the rigid plant has no elastic motion: what is left is each method's
    # own error. raw: three-point differences at 1 deg (measured 0.005);
    # lowpass at 40 orders on y1: the rigid superharmonics above the cutoff
    # (0.023); taraza at 20 orders, a trend knot a cycle: the truncation and
    # the run's 0.16 % drift of the mean speed over these two cycles (the
    # fluctuation's amplitude changes with it; measured 0.10). Bounds about
    # 1.5-2 x the measurement. (taraza's tuned defaults, 25 orders and a knot
    # every half cycle, chosen on 3-4-cycle elastic records, give 0.27 on
    # this 2-cycle record: the half-cycle trend takes part of the periodic
    # motion when there are only two cycles to average.)
    rec, truth = rigid_run
    e = {}
    for method, kw in (("raw", {}), ("lowpass", {"cutoff_order": 40.0, "encoder": "y1"}),
                       ("taraza", {"max_order": 20.0, "trend_cycles": 1.0})):
        res = estimate(rec, P0, method=method, **kw)
        e[method] = compare(res, truth, P0)["eps_fe"]
        assert res.settings["method"] == method
    assert e["raw"] <= 0.01, e
    assert e["lowpass"] <= 0.04, e
    assert e["taraza"] <= 0.2, e
    # the default cutoff keeps fewer superharmonics: worse on rigid data
    e_def = compare(estimate(rec, P0, method="lowpass"), truth, P0)["eps_fe"]
    assert e_def > e["lowpass"]


def test_methods_registered_with_their_channels():
    assert METHODS["lowpass"].needs == ("y1",)
    assert METHODS["taraza"].needs == ("y1", "y2")
    for name in ("lowpass", "taraza"):
        assert METHODS[name].function.__doc__ and METHODS[name].summary


def test_lowpass_on_the_flywheel_encoder_needs_it(rigid_run):
    from crank_slider.records import BenchRecord

    rec, _ = rigid_run
    one = BenchRecord(t=rec.t, y1=rec.y1, p_cyl=rec.p_cyl, t_load=rec.t_load)
    # y1 is enough; "auto" (the default) takes the flywheel encoder when recorded
    assert estimate(one, P0, method="lowpass").settings["method_settings"]["encoder"] == "y1"
    assert estimate(rec, P0, method="lowpass").settings["method_settings"]["encoder"] == "y2"
    with pytest.raises(ValueError, match="encoder='y2' needs a y2 column"):
        estimate(one, P0, method="lowpass", encoder="y2")
    with pytest.raises(ValueError, match="encoder must be 'y1' .* or 'auto'"):
        estimate(rec, P0, method="lowpass", encoder="y9")
    with pytest.raises(ValueError, match=r"needs y1, y2.*missing y2"):
        estimate(one, P0, method="taraza")


# slow set (CI runs it): 30-70 s of the default run's budget on 2 cores
@pytest.mark.slow
def test_a_wrong_engine_description_reaches_every_method(rigid_run):
    # A study hands every method a wrong engine by passing params.scaled(f).
    # P-omega's equation is affine in the mass scale at a fixed motion
    # (J, J' and gravity scale with f; the gas lever and the load do not),
    # so for the methods whose motion does not depend on the engine (raw,
    # lowpass, taraza: its lumping weights are scale-free)
    # T(0.8) + T(1.2) - 2 T(1) = 0 to round-off (1e-9 of the inertia torque),
    # while T(0.8) - T(1) is 20 % of the inertia torque (not zero).
    rec, _ = rigid_run
    for method in ("raw", "lowpass", "taraza"):
        t = {f: estimate(rec, P0.scaled(f) if f != 1.0 else P0, method=method).T_fe
             for f in (0.8, 1.0, 1.2)}
        inertial = (t[1.2] - t[0.8]) / 0.4  # the part that scales, N m
        assert np.sqrt(np.mean(inertial**2)) > 10.0, method  # ~100 N m of inertia torque
        assert np.max(np.abs(t[0.8] + t[1.2] - 2 * t[1.0])) <= 1e-9 * np.max(np.abs(inertial))
    # the observers (and modal) build their nominal model from params too:
    # params.scaled(0.8) with nominal_factor 1.0 is the same nominal model as
    # params with nominal_factor 0.8 (the same motion to round-off), and
    # P-omega then runs on the scaled engine (a different T_fe)
    for method in ("modal", "kalman", "smo"):
        a = estimate(rec, P0.scaled(0.8), method=method, nominal_factor=1.0)
        b = estimate(rec, P0, method=method, nominal_factor=0.8)
        assert np.allclose(a.theta_ddot, b.theta_ddot, rtol=1e-9, atol=1e-9), method
        assert np.sqrt(np.mean((a.T_fe - b.T_fe) ** 2)) > 1.0, method


# ------------------------------------------------------------ slow: the elastic plant
@pytest.fixture(scope="module")
def elastic_run():
    plant = CrankSlider(P0)
    dyno = Dynamometer(1432 * RPM, LOAD_1432)
    _, _, sim = simulate_bench(P0, rpm=1432, load=dyno, cycles=3,
                               settings=AcquisitionSettings.ideal(1.0), plant=plant)
    return plant, sim, dyno.started(0.0, -math.radians(5.0))


@pytest.mark.slow
def test_baselines_on_elastic_records(elastic_run):
    # the elastic plant at a held 1432 rpm, case 2's engine. Measured on a
    # 4-cycle run: ideal 1 deg: lowpass on the flywheel encoder at 20 orders
    # 0.11, taraza 0.12; lowpass on the gear-end encoder 5.8 (the paper's
    # point: its elastic motion passes any cutoff that keeps the rigid
    # superharmonics); realistic bench (3600 lines, 80 MHz): the same
    # (the cycle harmonics average the edge-timing noise). Bounds 2 x.
    plant, sim, dyno = elastic_run
    for st in (AcquisitionSettings.ideal(1.0), AcquisitionSettings.realistic(1.0, seed=3)):
        rec, truth = acquire(sim, st, gas="default", load=dyno, cycles=3, plant=plant)
        e_t = compare(estimate(rec, P0, method="taraza"), truth, P0)["eps_fe"]
        e_l = compare(estimate(rec, P0, method="lowpass", encoder="y2", cutoff_order=20.0),
                      truth, P0)["eps_fe"]
        e_g = compare(estimate(rec, P0, method="lowpass", encoder="y1"), truth, P0)["eps_fe"]
        assert e_t <= 0.25 and e_l <= 0.25, (e_t, e_l)
        assert e_g > 1.0, e_g
