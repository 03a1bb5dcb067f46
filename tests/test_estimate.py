"""Friction from bench records (issue 10): the sampled-data estimators and estimate().

The records come from the elastic plant through the acquisition model
(crank_slider.acquisition); estimate() sees the bench record only, and the
truth is read afterwards, by observer.metrics.compare. eps_fe =
RMS(T_fe - T_fa) / RMS(T_fa) over the last complete engine cycle, with the
paper's 20 %-low nominal model (nominal_factor = 0.8).

The bounds are the issue's targets. The plant runs here are two engine
cycles long (the issue's cases run four; the record starts 5 deg before
gas-exchange TDC from zero elastic deflection, so its second cycle is past
the start-up ringing of the stiff modes).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters, FrictionParameters
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench
from crank_slider.records import BenchRecord
from observer import sampled as S
from observer.metrics import compare
from observer.nominal import NominalModel
from observer.pipeline import (
    METHODS,
    EstimationError,
    EstimationWarning,
    cycle_table,
    estimate,
    finite_difference_derivatives,
)

P0 = EngineParameters.default()
RPM = math.pi / 30


class _Run:
    def __init__(self, rpm, load, cycles=2):
        self.plant = CrankSlider(P0)
        self.rpm, self.load, self.cycles = rpm, load, cycles
        _, _, self.sim = simulate_bench(P0, rpm=rpm, load=load, cycles=cycles,
                                        settings=AcquisitionSettings.ideal(1.0),
                                        plant=self.plant)

    def record(self, settings):
        return acquire(self.sim, settings, gas="default", load=self.load, cycles=self.cycles,
                       plant=self.plant)


@pytest.fixture(scope="module")
def run2():
    # case 2's speed and load (1432 rpm, 31 N m)
    return _Run(150.0 / RPM, 31.0)


def _eps(rec, truth, method="kalman", **kw):
    res = estimate(rec, P0, method=method, nominal_factor=0.8, **kw)
    return compare(res, truth, P0)["eps_fe"], res


# ------------------------------------------------------------ pieces
def test_finite_differences_exact_on_a_quadratic():
    # three-point differences on a non-uniform grid are exact for a
    # quadratic (to round-off, 1e-9 of the values)
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(1e-4, 2e-4, 50))
    x = 3.0 + 150.0 * t + 0.5 * 1e3 * t**2
    xd, xdd = finite_difference_derivatives(t, x)
    assert np.allclose(xd, 150.0 + 1e3 * t, rtol=1e-9, atol=1e-9)
    assert np.allclose(xdd, 1e3, rtol=1e-6)


def test_cycle_table_on_a_known_torque():
    # T = -10 + 5 sin(theta) N m over 3.5 cycles at 100 rad/s: 3 complete
    # cycles of mean -10 N m (the sine integrates to 0 over 4 pi; trapezoid
    # on 0.1 deg rows: 1e-9), FMEP = 4 pi 10 / V_d
    th = np.arange(0.5, 3.5 * 4 * np.pi, math.radians(0.1))
    t = th / 100.0
    c = cycle_table(th, t, -10 + 5 * np.sin(th), P0.displacement)
    assert list(c["cycle"]) == [1, 2]  # cycle 0 starts before theta = 0.5: partial
    assert np.allclose(c["T_f_mean"], -10.0, atol=1e-6)
    assert np.allclose(c["fmep"], 4 * np.pi * 10 / P0.displacement / 1e5, rtol=1e-6)
    assert np.allclose(c["t_start"], 4 * np.pi * c["cycle"] / 100.0, rtol=1e-9)


def test_kalman_gain_is_the_riccati_solution():
    # the steady-state gain against an independent fixed-point iteration of
    # the Riccati recursion on the same discretised channel (1e-6 relative)
    nom = NominalModel(P0, factor=0.8)
    dt = 1.2e-4
    g = S.design_kalman(nom, np.array([dt]), accel_noise=1e6, meas_noise=1e-7)
    a, c = S._channel_blocks(nom)[1]
    phi, qd = S._discretise(S._channel_ct(a, c), 1e6, dt)
    h = np.array([[1.0, 0.0, 0.0]])
    p = np.eye(3) * 1e-6
    for _ in range(20000):
        k = p @ h.T / (h @ p @ h.T + 1e-14)
        p = phi @ (np.eye(3) - k @ h) @ p @ phi.T + qd
    k = (p @ h.T / (h @ p @ h.T + 1e-14)).ravel()
    assert np.allclose(g.correction[0, 1], k, rtol=1e-6)
    # the doubling solution satisfies the Riccati equation to round-off
    # (1e-12 of each entry; scipy's solve_discrete_are left up to 8e-4 on
    # these channels) and agrees with scipy's within that solver's own error
    from scipy.linalg import solve_discrete_are

    for (a_, c_), q_, r_ in ((S._channel_blocks(nom)[0], 1e6, 1e-9),
                             (S._channel_blocks(nom)[2], 1e12, 1e-6)):
        phi_, qd_ = S._discretise(S._channel_ct(a_, c_), q_, dt)
        pp = S._filter_dare(phi_, qd_, r_**2)
        res = (phi_ @ pp @ phi_.T - phi_ @ pp @ h.T @ h @ pp @ phi_.T
               / float((h @ pp @ h.T)[0, 0] + r_**2) + qd_ - pp)
        assert np.all(np.abs(res) <= 1e-12 * np.abs(pp) + 1e-300)
        ps = solve_discrete_are(phi_.T, h.T, qd_, np.array([[r_**2]]))
        assert np.allclose(pp[:, 0], ps[:, 0], rtol=1e-3)
    # the Van Loan discretisation against a direct quadrature of
    # int_0^T e^(As) G q G^T e^(A^T s) ds (Simpson, 2001 points)
    from scipy.linalg import expm

    ac = S._channel_ct(a, c)
    ss = np.linspace(0, dt, 2001)
    vals = np.array([expm(ac * s_)[:, 2:3] @ expm(ac * s_)[:, 2:3].T * 1e6 for s_ in ss])
    from scipy.integrate import simpson

    assert np.allclose(qd, simpson(vals, x=ss, axis=0), rtol=1e-8, atol=1e-30)


def test_noise_estimate_recovers_white_noise_on_a_straight_line():
    # a record of pure rotation at 150 rad/s plus white noise on z: the
    # noise estimated from the innovations is the noise put in (20 %: 3000
    # samples and the model's own error is zero here)
    nom = NominalModel(P0, factor=1.0)
    rng = np.random.default_rng(7)
    dt = 1.16e-4
    t = np.arange(3000) * dt
    z = np.column_stack([150.0 * t, np.zeros_like(t), np.zeros_like(t)])
    sigma = np.array([3e-7, 2e-6, 5e-7])
    y = (z + rng.normal(size=z.shape) * sigma) @ nom.cbar.T
    g = S.design_kalman(nom, np.array([dt]), accel_noise=1e6, meas_noise=S.MEAS_NOISE_FLOOR)
    x0 = np.zeros(6)
    x0[3] = 150.0
    r = S.KalmanObserver(nom, g, x0).run(t, y, 0.0, 0.0)
    got = S.noise_from_innovations(nom, g, dt, r.innovation[100:])
    assert np.allclose(got, sigma, rtol=0.2)


# slow set (CI runs it): 30-70 s of the default run's budget on 2 cores
@pytest.mark.slow
def test_step_and_run_agree(run2):
    # the on-line step() and the record-wide run() are the same computation,
    # to the bit
    rec, _ = run2.record(AcquisitionSettings.ideal(1.0))
    nom = NominalModel(P0, factor=0.8)
    t = rec.t[:400]
    y = np.column_stack([rec.y1, rec.y2, rec.y3])[:400]
    pg = rec.p_cyl[:400] - P0.crankcase_pressure
    g = S.design_kalman(nom, S.interval_grid(np.diff(t)), accel_noise=1e6, meas_noise=1e-8)
    x0 = np.zeros(6)
    x0[3] = 150.0
    a = S.KalmanObserver(nom, g, x0)
    ra = a.run(t, y, pg, 31.0)
    b = S.KalmanObserver(nom, g, x0)
    xs = np.array([b.step(t[k], y[k], pg[k], 31.0) for k in range(t.size)])
    assert np.array_equal(xs, ra.x)
    assert np.array_equal(b.acceleration, ra.acceleration[-1])
    # compiled and pure Python: the same operations (1e-12 relative)
    if a.backend == "numba":
        c = S.KalmanObserver(nom, g, x0)
        c.backend = "python"
        rc = c.run(t, y, pg, 31.0)
        assert np.allclose(rc.x, ra.x, rtol=1e-12, atol=0)
        assert np.allclose(rc.acceleration, ra.acceleration, rtol=1e-9, atol=1e-6)


# ------------------------------------------------------------ accuracy
def test_ideal_one_degree_case2(run2):
    # issue 10: ideal sensors, 1 deg per row: eps_fe <= 0.10 (kalman, the
    # default); the sample-aware smo within 1.5 times it
    rec, truth = run2.record(AcquisitionSettings.ideal(1.0))
    e_k, res = _eps(rec, truth)
    assert res.method == "kalman" == estimate.__kwdefaults__["method"]
    assert e_k <= 0.10
    e_s, _ = _eps(rec, truth, "smo")
    assert e_s <= 1.5 * e_k
    # P-omega on the raw encoder is far off (the paper's Fig. 14): > 2
    e_c, _ = _eps(rec, truth, "raw")
    assert e_c > 2.0


def test_realistic_bench_case2(run2):
    # 3600-line encoders, 80 MHz edges, twist noise 1e-7 rad at 1 and 0.5
    # deg: <= 0.45; with 0.1 deg TDC phasing and a 0.1 bar offset: <= 0.55
    for rd in (1.0, 0.5):
        rec, truth = run2.record(AcquisitionSettings.realistic(rd, seed=3))
        e, res = _eps(rec, truth)
        assert e <= 0.45, (rd, e)
        assert not res.diagnostics["diverged"]
    rec, truth = run2.record(AcquisitionSettings.realistic(1.0, pressure_phase_deg=0.1,
                                                           pressure_offset_bar=0.1, seed=4))
    e, _ = _eps(rec, truth)
    assert e <= 0.55


def test_fmep_per_cycle_and_mean(run2):
    # FMEP of the estimate against that of T_fa over the complete cycle(s):
    # within 2 % on ideal data at 1 deg (the cycle mean averages the
    # sample-to-sample error away)
    rec, truth = run2.record(AcquisitionSettings.ideal(1.0))
    res = estimate(rec, P0, nominal_factor=0.8)
    c = compare(res, truth, P0)
    assert res.cycles["cycle"].tolist() == [0, 1]
    assert np.allclose(res.cycles["fmep"], c["fmep_T_fa"], rtol=0.02)
    assert res.fmep_mean > 0 and math.isfinite(res.fmep_stderr)


def test_static_correction_gives_the_plant_modal_states_and_exact_nominal_accuracy(run2):
    # issue 12 item 5 follow-up: x_m = Cbar^-1 y assumes only the two
    # retained modes deflect the shaft; the left-out modes' quasi-static twist
    # (mostly in y3) made the measured q2 -0.07 times the plant's q2 (its own
    # modal projection: an independent reference). Removing it
    # (NominalModel.quasi_static_deflection) must give the plant's q2.
    rec, truth = run2.record(AcquisitionSettings.ideal(1.0))
    nom = NominalModel(P0, factor=1.0)
    t = np.asarray(rec.t)
    y = np.column_stack([rec.y1, rec.y2, rec.y3])
    th = nom.measured_states(y)[:, 0]
    thd, thdd = finite_difference_derivatives(t, th)
    dy = nom.quasi_static_deflection(th, thd, thdd, np.asarray(rec.p_cyl) - P0.crankcase_pressure,
                                     np.asarray(rec.t_load))
    last = t > t[-1] / 2  # past the start-up ringing
    q2 = np.asarray(truth.q)[last, 1]

    def rel_error(yy):
        return np.std(nom.measured_states(yy)[last, 2] - q2) / np.std(q2)

    # measured 1.07 without, 0.089 with (what is left: the left-out modes'
    # dynamic response and the friction torques the correction cannot know);
    # 0.2 and 0.8: far from both
    assert rel_error(y) > 0.8
    assert rel_error(y - dy) < 0.2
    # with the exact engine description it cuts eps_fe (measured 0.0506 ->
    # 0.0195): at most half, and at most 0.03. (inertia="file": the engine
    # file's crank inertia as it is, the estimator this was measured on;
    # the default since fits the inertia to the record and then corrects)
    plain = compare(estimate(rec, P0, method="kalman", nominal_factor=1.0, inertia="file"),
                    truth, P0)["eps_fe"]
    res = estimate(rec, P0, method="kalman", nominal_factor=1.0, inertia="file",
                   static_correction=True)
    fixed = compare(res, truth, P0)["eps_fe"]
    assert fixed <= 0.5 * plain and fixed <= 0.03, (plain, fixed)
    assert res.settings["method_settings"]["static_correction"] is True
    # why it is not applied to a file taken as it is: with the paper's
    # 20 %-low nominal the uncorrected modal states take back part of the
    # nominal's inertia error, and the correction makes eps_fe worse
    # (measured 0.096 -> 0.169)
    assert (_eps(rec, truth, inertia="file", static_correction=True)[0]
            > _eps(rec, truth, inertia="file")[0])
    with pytest.raises(ValueError, match="static_correction"):
        estimate(rec, P0, method="kalman", static_correction="yes")


def test_crank_inertia_fitted_to_the_record_and_then_the_static_correction(run2):
    # issue 12 item 5: the default kalman / smo fit the nominal model's crank
    # inertia to the record (the band-passed regression of observer.calibrate
    # on the nominal's first row, fired record as it is), then correct the
    # measured states statically. The reference is the plant's own crank
    # inertia, EngineParameters.crankshaft_inertia of the engine simulated
    # (checked against closed forms of the drawing in tests/test_mass_model.py),
    # never read by estimate. Measured 0.25933 kg m^2 against 0.25722 (+0.8 %:
    # the friction's ripple in phase with theta_ddot) from the 20 %-low file
    # (0.20577) and from the exact one; 2 %: twice that bias
    rec, truth = run2.record(AcquisitionSettings.ideal(1.0))
    i_true = P0.crankshaft_inertia
    e, res_low = _eps(rec, truth)
    for factor, res in ((0.8, res_low), (1.0, estimate(rec, P0))):
        ms = res.settings["method_settings"]
        fit = res.diagnostics["inertia_fitted_kg_m2"]
        assert abs(fit / i_true - 1.0) <= 0.02, (factor, fit)
        assert res.diagnostics["inertia_file_kg_m2"] == pytest.approx(factor * i_true, rel=1e-12)
        # the nominal model the observer ran carries it (the flywheel's
        # thickness moved: linear in it, so to 1e-9 of it)
        assert ms["inertia"] == "record" and ms["static_correction"] is True
        assert ms["nominal_crankshaft_inertia"] == pytest.approx(fit, rel=1e-9)
    # the 20 %-low nominal's 1-deg ideal eps_fe, measured 0.096 with the
    # file's inertia as it is (inertia="file", the estimator before) and
    # 0.036 fitted: at most half of it, and inside issue 10's bound with room
    e_file = _eps(rec, truth, inertia="file")[0]
    assert e <= 0.5 * e_file and e <= 0.06, (e, e_file)
    assert _eps(rec, truth, method="smo")[0] <= 0.06
    # with inertia="file" nothing is fitted and the static correction stays
    # off unless asked for (the estimator as it was)
    res = estimate(rec, P0, nominal_factor=0.8, inertia="file")
    assert res.settings["method_settings"]["inertia"] == "file"
    assert res.settings["method_settings"]["static_correction"] is False
    assert res.settings["method_settings"]["nominal_crankshaft_inertia"] == pytest.approx(
        0.8 * i_true, rel=1e-12)
    with pytest.raises(ValueError, match="inertia must be one of"):
        estimate(rec, P0, inertia="calibrated")
    with pytest.raises(ValueError, match="static_correction must be True, False or None"):
        estimate(rec, P0, method="smo", static_correction=1)


def test_crank_inertia_fit_on_realistic_tenth_degree_rows(run2, monkeypatch):
    # a bench's 0.1-deg rows with the edges timed by an 80 MHz counter (the realistic
    # sensors). Three-point theta_ddot amplifies the counter's quantization as 1 / dt^2,
    # and at 0.1 deg it reached the fit's band: on this run the fit read +2.1 % at
    # nominal factor 1 (+2.4 % at 0.8, README; the 1-deg rows +0.8 %), on the method
    # study's (dynamometer) run it was uncertain by 7.9 % and refused (measured). The
    # fit now thins rows finer than 0.25 deg (observer.calibrate._fit_decimation):
    # every 5th row here
    from observer import calibrate

    rec, _ = acquire(run2.sim, AcquisitionSettings.realistic(0.1, seed=5), gas="default",
                     load=run2.load, cycles=run2.cycles, plant=run2.plant, with_truth=False)
    rec1, _ = run2.record(AcquisitionSettings.realistic(1.0, seed=5))
    assert rec.t.size > 9 * rec1.t.size  # the fine rows are what is tested
    i_true = P0.crankshaft_inertia
    with warnings.catch_warnings():
        warnings.simplefilter("error", EstimationWarning)  # fitted, not the fallback
        d = estimate(rec, P0, nominal_factor=0.8).diagnostics
        d1 = estimate(rec1, P0, nominal_factor=0.8).diagnostics
    assert (d["inertia_fit_row_step"], d1["inertia_fit_row_step"]) == (5, 1)
    fit, fit1 = d["inertia_fitted_kg_m2"], d1["inertia_fitted_kg_m2"]
    # the plant's inertia (never read by estimate): 2 %, twice the fit's known bias
    # (+0.8-1.4 %); measured +0.7 % on the study's run
    assert abs(fit / i_true - 1.0) <= 0.02, fit
    # the 1-deg rows of the same run: 0.6 %, the 1-deg rows' three-point theta_ddot
    # error at the band's top order (0.57 %; 0.14 % at 0.5 deg)
    assert fit == pytest.approx(fit1, rel=0.006), (fit, fit1)
    # its uncertainty as the 1-deg rows': 1.5 x theirs (measured 0.85 % against 0.83 %;
    # unthinned 1.50 %)
    assert d["inertia_stderr_kg_m2"] <= 1.5 * d1["inertia_stderr_kg_m2"], (d, d1)
    # without the thinning the same rows read the inertia off the 1-deg fit by more than
    # 1.5 x the 0.6 % the thinned rows meet (measured 1.25 %): the thinning is what
    # passes above
    monkeypatch.setattr(calibrate, "FIT_MIN_ROWS_PER_CYCLE", math.inf)
    d0 = estimate(rec, P0, nominal_factor=0.8).diagnostics
    assert d0["inertia_fit_row_step"] == 1
    assert abs(d0["inertia_fitted_kg_m2"] / fit1 - 1.0) > 0.009, d0["inertia_fitted_kg_m2"]


def test_crank_inertia_fit_at_tenth_degree_rows_and_deterministic(run2):
    # bench files come at 0.1-1 deg per row. At 0.1 deg (7200 rows a cycle)
    # the fit's band-pass in (b, a) form was unstable (observer.calibrate.
    # _band_pass) and the fit gave -0.10 kg m^2 at 700 rpm, caught by the
    # plausibility gate, or for a one-ulp change of the record any other
    # number, some of them passed. Case 2 at 0.1 deg, the 20 %-low file:
    rec1, _ = run2.record(AcquisitionSettings.ideal(1.0))
    rec, _ = acquire(run2.sim, AcquisitionSettings.ideal(0.1), gas="default", load=run2.load,
                     cycles=run2.cycles, plant=run2.plant, with_truth=False)
    assert rec.t.size > 9 * rec1.t.size  # the fine rows are what is tested
    i_true = P0.crankshaft_inertia
    with warnings.catch_warnings():
        warnings.simplefilter("error", EstimationWarning)  # fitted, not the fallback
        fit = estimate(rec, P0, nominal_factor=0.8).diagnostics["inertia_fitted_kg_m2"]
        fit1 = estimate(rec1, P0, nominal_factor=0.8).diagnostics["inertia_fitted_kg_m2"]
    # the plant's inertia (never read by estimate): 2 %, twice the fit's
    # known bias (+0.8-1.4 %, the friction ripple in phase with theta_ddot);
    # measured +1.06 %
    assert abs(fit / i_true - 1.0) <= 0.02, fit
    # the 1-deg fit of the same run: 0.6 %, the 1-deg rows' three-point
    # theta_ddot error at the band's top order (k^2 / 12 of a sine of k = 2 pi
    # 30 / 720 rad a row: 0.57 %; 0.11 % at its centre); measured 0.056 %
    assert fit == pytest.approx(fit1, rel=0.006), (fit, fit1)
    # deterministic: the same record fitted again in this process after
    # other estimates (another method, the file's inertia, other rows: the
    # cached nominal models are shared) gives the same inertia and the same
    # T_fe to the bit
    first = estimate(rec, P0, nominal_factor=0.8)
    estimate(rec1, P0, method="smo", nominal_factor=0.8)
    estimate(rec, P0, method="smo", nominal_factor=1.0, inertia="file")
    again = estimate(rec, P0, nominal_factor=0.8)
    assert again.diagnostics["inertia_fitted_kg_m2"] == first.diagnostics[
        "inertia_fitted_kg_m2"] == fit
    assert np.array_equal(again.T_fe, first.T_fe)
    # and well-conditioned: y1, y2, y3 changed by up to 2 ulp (seeded) move
    # the fit by at most 1e-7 of it. A 1e-14 rad change of theta is 4e-14 /
    # h^2 = 3e-4 rad/s^2 in theta_ddot at h = 11.6 us, 3e-7 of its ~1e3
    # before the band-pass averages it; measured 5e-10 (the (b, a) filter:
    # -0.10 -> -1.71 for a 1e-15 relative change at 700 rpm)
    rng = np.random.default_rng(3)
    ulp = np.finfo(float).eps
    ys = {k: getattr(rec, k) * (1.0 + ulp * rng.integers(-2, 3, rec.t.size))
          for k in ("y1", "y2", "y3")}
    nudged = BenchRecord(t=rec.t, p_cyl=rec.p_cyl, t_load=rec.t_load, source="nudged", **ys)
    assert any(not np.array_equal(ys[k], getattr(rec, k)) for k in ys)
    fit_n = estimate(nudged, P0, nominal_factor=0.8).diagnostics["inertia_fitted_kg_m2"]
    assert abs(fit_n / fit - 1.0) <= 1e-7, (fit_n, fit)


def test_rigid_tables_reused_across_the_flywheel():
    # the refitted nominal reuses the file's rigid tables (J_s - I_crank,
    # J_s', lever, gravity): valid because the flywheel sits on the axis, so
    # its inertia is taken out of J_s and it has no gravity torque. Against
    # a fresh evaluation with a 26 % thicker-inertia flywheel: 1e-10 of each
    # table's largest value (measured 2e-13, round-off of the assembly)
    from observer.calibrate import with_crankshaft_inertia

    a = NominalModel(P0, factor=0.8)
    p = with_crankshaft_inertia(P0.scaled(0.8), 0.26)
    b = NominalModel(p, params=p)
    scale = np.max(np.abs(b.rigid_tables), axis=1, keepdims=True)
    assert np.all(np.abs(a.rigid_tables - b.rigid_tables) <= 1e-10 * scale)
    c = NominalModel(p, params=p, tables=a.rigid_tables)
    x = np.array([0.3, 1e-4, -2e-5, 150.0, 0.1, -0.2])
    assert np.allclose(c.rhs(x, 2e6, 30.0), b.rhs(x, 2e6, 30.0), rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="tables must be"):
        NominalModel(p, params=p, tables=np.zeros((3, 10)))


def test_a_record_too_short_for_the_inertia_fit_keeps_the_file_inertia(run2):
    # the fit's band-pass needs two periods of its lowest order (6 a cycle)
    # at each end and a cycle between: 1.67 cycles. 1.5 cycles: the file's
    # inertia, no static correction, the reason in the diagnostics and a
    # warning (the run is then the file-inertia estimator: said, not only recorded)
    rec, _ = run2.record(AcquisitionSettings.ideal(1.0))
    n = int(0.75 * rec.t.size)
    short = BenchRecord(t=rec.t[:n], y1=rec.y1[:n], y2=rec.y2[:n], y3=rec.y3[:n],
                        p_cyl=rec.p_cyl[:n], t_load=rec.t_load[:n], source="short")
    with pytest.warns(EstimationWarning, match="crank inertia not fitted to the record"):
        res = estimate(short, P0, nominal_factor=0.8)
    ms = res.settings["method_settings"]
    assert ms["inertia"] == "file" and ms["static_correction"] is False
    assert "cycles or more" in res.diagnostics["inertia_not_fitted"]
    assert res.cycles["cycle"].size >= 1
    # the method table carries which inertia each estimate used and marks the refused fits
    import pandas as pd

    from observer.studies import FILE_INERTIA_MARK, _inertia_columns, table_markdown

    cols = _inertia_columns(res)
    assert cols["inertia_source"] == "file" and "cycles or more" in cols["inertia_not_fitted"]
    # the nominal's own (20 %-low) inertia, the value the estimate ran on: to round-off
    assert cols["inertia_kg_m2"] == pytest.approx(P0.scaled(0.8).crankshaft_inertia, rel=1e-12)
    base = {"point": "p", "condition": "ideal", "method": "kalman", "eps_fc": 1.0,
            "diverged": False}
    df = pd.DataFrame([{**base, "row_deg": 0.5, "eps_fe": 0.25, **cols},
                       {**base, "row_deg": 1.0, "eps_fe": 0.125, "inertia_source": "record",
                        "inertia_kg_m2": 0.26, "inertia_not_fitted": ""}])
    lines = table_markdown(df).splitlines()
    assert f"| 0.5 | 0.250{FILE_INERTIA_MARK} | 1.000 |" in lines
    assert "| 1 | 0.125 | 1.000 |" in lines


# ------------------------------------------------------------ contract
def test_estimate_reads_only_the_measured_columns(run2, tmp_path):
    # a record loaded from a file that has only the measured columns (no
    # truth anywhere), and the engine file with another friction model:
    # the same T_fe to the bit
    rec, _ = run2.record(AcquisitionSettings.ideal(1.0))
    rec.to_csv(tmp_path / "bench.csv")
    text = (tmp_path / "bench.csv").read_text().splitlines()[0]
    assert text == "t [s],y1 [rad],y2 [rad],y3 [rad],p_cyl [bar],T_load [N m]"
    loaded = BenchRecord.from_csv(tmp_path / "bench.csv")
    a = estimate(loaded, P0, nominal_factor=0.8)
    other = P0.replace(friction=FrictionParameters(scale=3.0))
    b = estimate(loaded, other, nominal_factor=0.8)
    assert np.array_equal(a.T_fe, b.T_fe)
    assert a.settings["record"]["channels"] == ["y1", "y2", "y3"]


def test_methods_say_what_they_need(run2):
    rec, _ = run2.record(AcquisitionSettings.ideal(1.0))
    one = BenchRecord(t=rec.t, y1=rec.y1, p_cyl=rec.p_cyl, source="one encoder")
    with pytest.raises(ValueError, match=r"needs y1, y2, y3.*missing y2, y3.*'raw' needs y1"):
        estimate(one, P0, load=31.0)
    with pytest.raises(ValueError, match="no T_load column"):
        estimate(one, P0, method="raw")
    res = estimate(one, P0, method="raw", load=31.0)
    assert res.settings["load"] == 31.0
    with pytest.raises(ValueError, match="method must be one of"):
        estimate(rec, P0, method="magic")
    with pytest.raises(ValueError, match="nominal_factor must be between 0.5 and 1.5"):
        estimate(rec, P0, nominal_factor=0.1)
    assert set(METHODS) >= {"kalman", "smo", "raw", "modal", "smo-continuous"}


def test_divergence_is_an_error_not_a_number(run2):
    # the gear-end encoder 30 % fast over the second half (a data fault the
    # other channels do not share): the estimate cannot follow the record;
    # estimate() raises (default) or warns and flags it, with no cycle values
    rec, _ = run2.record(AcquisitionSettings.ideal(1.0))
    half = rec.t.size // 2
    y1 = rec.y1.copy()
    y1[half:] += 0.3 * (y1[half:] - y1[half])
    bad = BenchRecord(t=rec.t, y1=y1, y2=rec.y2, y3=rec.y3, p_cyl=rec.p_cyl,
                      t_load=rec.t_load, source="jump")
    # the data health check finds the jump where it begins (observer.health),
    # before any estimation
    with pytest.raises(EstimationError, match=r"health check: error: jump on y1"):
        estimate(bad, P0)
    with pytest.warns(UserWarning, match="diverged"):
        res = estimate(bad, P0, on_divergence="warn")
    assert res.diagnostics["diverged"] and res.cycles["cycle"].size == 0


# ------------------------------------------------------------ slow: the other rows
@pytest.mark.slow
def test_ideal_case1_and_fine_rows():
    # case 1 (700 rpm, 22 N m): 1 deg <= 0.10, 0.1 deg <= 0.04; case 2 at
    # 0.1 deg <= 0.07 (issue 10)
    r1 = _Run(73.3 / RPM, 22.0)
    for rd, bound in ((1.0, 0.10), (0.1, 0.04)):
        rec, truth = r1.record(AcquisitionSettings.ideal(rd))
        e, res = _eps(rec, truth)
        assert e <= bound, rd
        # at both spacings the crank inertia is fitted to the record (at 0.1
        # deg it was not, before the fit's band-pass went to second-order
        # sections), within 2 % of the plant's (its bias +0.8-1.4 %)
        assert res.diagnostics["inertia_source"] == "record", res.diagnostics
        assert abs(res.diagnostics["inertia_fitted_kg_m2"] / P0.crankshaft_inertia - 1) <= 0.02
    for rd in (1.0, 0.5):
        rec, truth = r1.record(AcquisitionSettings.realistic(rd, seed=5))
        assert _eps(rec, truth)[0] <= 0.30, rd
    rec, truth = r1.record(AcquisitionSettings.realistic(1.0, pressure_phase_deg=0.1,
                                                         pressure_offset_bar=0.1, seed=6))
    assert _eps(rec, truth)[0] <= 0.40


@pytest.mark.slow
@pytest.mark.parametrize("rpm, load, bound", [(1000.0, 26.0, 0.45), (1200.0, 15.0, 0.45)])
def test_realistic_between_the_cases(rpm, load, bound):
    # other speeds and loads between the two cases: the case-2 bound (the
    # tighter case-1 bound applies at 700 rpm only)
    r = _Run(rpm, load)
    rec, truth = r.record(AcquisitionSettings.realistic(1.0, seed=8))
    e, res = _eps(rec, truth)
    assert e <= bound
    rec, truth = r.record(AcquisitionSettings.ideal(1.0))
    assert _eps(rec, truth)[0] <= 0.10
