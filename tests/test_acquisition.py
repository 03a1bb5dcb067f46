"""Tests of crank_slider.acquisition: what a simulated test bench records.

Most tests run on one dense simulation of the RIGID plant (1 engine cycle at
1432 rpm, ~2 s): the acquisition model does not care which plant made the
sensor streams, and its references (the plant's own sensor angles from
interpolated states, the gas model, the clock) are the same. One slow test
runs the elastic plant through ``simulate_bench``.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider.acquisition import (
    AcquisitionError,
    AcquisitionSettings,
    acquire,
    bench_settings,
    edge_spacing_deg,
    graduation_errors,
    simulate_bench,
)
from crank_slider.gas import WiebeDieselPressure
from crank_slider.records import BenchRecord, TruthRecord, write_bench_pair

DEG = math.pi / 180.0
LOAD = 31.0  # N m, case 2's load
TICK = 1 / 80e6  # s, the realistic counter clock


@pytest.fixture(scope="module")
def params():
    return EngineParameters.default()


@pytest.fixture(scope="module")
def rigid(params):
    return CrankSlider(params, elastic=False)


@pytest.fixture(scope="module")
def run(params, rigid):
    """(bench, truth, sim) of one cycle at 1432 rpm on the rigid plant, ideal sensors."""
    return simulate_bench(params, rpm=1432, load=LOAD, cycles=1,
                          settings=AcquisitionSettings.ideal(1.0), plant=rigid)


def get(run, rigid, with_truth=True, **settings):
    return acquire(run[2], AcquisitionSettings(**settings), gas="default", load=LOAD,
                   plant=rigid, with_truth=with_truth)


# ----------------------------------------------------------------------- settings
BAD_SETTINGS = {
    "row_deg": (dict(row_deg=2.0), "row_deg = 2.0 is outside the plausible range (>= 0.05 and "
                "<= 1)"),
    "row_deg small": (dict(row_deg=0.01), "row_deg = 0.01 is outside the plausible range"),
    "lines": (dict(lines=50), "lines = 50 must be an integer from 100 to 100000"),
    "clock": (dict(clock_hz=1e3), "clock_hz = 1000.0 is outside the plausible range (>= 1e+06"),
    "graduation": (dict(graduation_error_rad=-1e-6), "graduation_error_rad = -1e-06 is outside"),
    "noise nan": (dict(angle_noise_rad=float("nan")), "angle_noise_rad = nan is outside"),
    "phase": (dict(pressure_phase_deg=10.0), "pressure_phase_deg = 10.0 is outside the plausible "
              "range (>= -5 and <= 5)"),
    "offset": (dict(pressure_offset_bar=-8.0), "pressure_offset_bar = -8.0 is outside"),
    "order": (dict(load_ripple_order=0.0), "load_ripple_order = 0.0 is outside the plausible "
              "range (> 0"),
    "channels": (dict(channels=("y2", "y4")), "channels = ('y2', 'y4'): each at most once, from "
                 "y2, y3, t_load"),
    "seed": (dict(seed=-1), "seed = -1 must be an integer"),
    "rows": (dict(rows="angle"), "rows must be 'edges' or 'time'"),
    "multiple": (dict(row_deg=0.07), "row_deg = 0.07 is not a multiple of the edge spacing "
                 "0.025 deg (3600 lines, quadrature); allowed: 0.05, 0.075, 0.1, 0.125, ... 1 deg"),
    "no quadrature": (dict(row_deg=0.05, quadrature=False), "row_deg = 0.05 is not a multiple of "
                      "the edge spacing 0.1 deg (3600 lines); allowed: 0.1, 0.2"),
}


@pytest.mark.parametrize("case", sorted(BAD_SETTINGS))
def test_bad_settings(case):
    kw, msg = BAD_SETTINGS[case]
    with pytest.raises(AcquisitionError) as exc:
        AcquisitionSettings(**kw)
    assert msg in str(exc.value) and "\n" not in str(exc.value)


def test_presets_and_dict_round_trip():
    ideal = AcquisitionSettings.ideal(0.5)
    assert ideal.clock_hz is None and ideal.rows == "edges" and ideal.row_deg == 0.5
    assert ideal.graduation_error_rad == ideal.angle_noise_rad == ideal.twist_noise_rad == 0
    real = AcquisitionSettings.realistic(0.25, twist_noise_rad=5e-8)
    assert (real.lines, real.clock_hz, real.quadrature) == (3600, 80e6, True)
    assert real.twist_noise_rad == 5e-8 and real.row_deg == 0.25
    assert AcquisitionSettings.realistic().twist_noise_rad == 1e-7
    assert real.graduation_error_rad == real.pressure_noise_bar == real.load_ripple == 0
    assert edge_spacing_deg(real) == 0.025 and real.edges_per_rev == 14400
    for s in (ideal, real):
        d = {k: v for k, v in s.to_dict().items() if v is not None}  # as TOML keeps it
        assert AcquisitionSettings.from_dict(d) == s
    with pytest.raises(AcquisitionError, match="unknown acquisition setting"):
        AcquisitionSettings.from_dict({"row": 1.0})


# ---------------------------------------------------------------------- edge mode
def test_record_layout_ideal(run):
    bench, truth, sim = run
    assert isinstance(bench, BenchRecord) and isinstance(truth, TruthRecord)
    # rows from the edge at 0 (gas-exchange TDC) to 720 deg plus one row
    assert len(bench) == 722 and bench.y1[0] == 0.0
    np.testing.assert_allclose(bench.y1[-1], 721 * DEG, rtol=1e-15)
    assert bench.has("y2") and bench.has("y3") and bench.has("t_load")
    assert np.array_equal(truth.t, bench.t)
    # the simulation started before TDC (5 deg lead) and ran past the last row
    assert sim.y1[0] < 0 < bench.t[0] and sim.t[-1] > bench.t[-1]


@pytest.mark.parametrize("row_deg", [1.0, 0.25, 0.05])
def test_row_spacing_edges(run, rigid, row_deg):
    bench, _ = get(run, rigid, row_deg=row_deg, clock_hz=None, with_truth=False)
    # y1 is the nominal angle of every (row_deg / 0.025)-th edge: exactly
    # row_deg apart up to the rounding of k * edge at |y1| < 13 rad (ulp
    # 1.8e-15 rad; 1e-14 is a few ulp)
    np.testing.assert_allclose(np.diff(bench.y1), row_deg * DEG, rtol=0, atol=1e-14)
    assert len(bench) == round(720 / row_deg) + 2


def test_exact_times_hit_the_lines(run):
    bench, truth, _ = run
    # The truth's y1 is the plant's own sensor angle (Pinocchio kinematics) at
    # states interpolated to the row time, not the y1 spline the crossings
    # were solved on. With exact times (no clock) the gear end must sit on the
    # row's line: to 1e-9 rad, the interpolation error measured on the elastic
    # plant's 0.1 deg grid (module docstring; the rigid plant's is smaller).
    np.testing.assert_allclose(truth.extra["y1"], truth.extra["y1_line"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(truth.extra["y1_line"], bench.y1, rtol=0, atol=0)  # no errors
    # rigid plant: theta is the gear-end angle, y2 the same, y3 zero
    np.testing.assert_allclose(truth.theta, bench.y1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(bench.y2, bench.y1, rtol=0, atol=1e-9)
    assert np.all(bench.y3 == 0.0)


def test_clock_quantisation(run, rigid):
    bench, truth = get(run, rigid, row_deg=0.25)  # 80 MHz, exact lines
    # every recorded time is a whole number of ticks (to float rounding of n / f)
    n_ticks = bench.t / TICK
    np.testing.assert_allclose(n_ticks, np.round(n_ticks), rtol=0, atol=1e-6)
    # residual: how long before the gear end reached its line the time stamp
    # says, from the plant's own angle at the recorded time (see above) and
    # speed: floor quantisation puts it in [0, 1) tick; 1e-3 tick of slack for
    # the interpolation (1e-9 rad is 5e-4 tick at 150 rad/s)
    r = (truth.extra["y1_line"] - truth.extra["y1"]) / truth.extra["y1_dot"] / TICK
    assert r.min() > -1e-3 and r.max() < 1 + 1e-3
    # uniform-ish over the tick: n = 2882 rows; the mean of U(0,1) has sigma
    # 1/sqrt(12 n) = 0.0054 (4 sigma: 0.022), a quarter's share has sigma
    # sqrt(3/16/n) = 0.008 (4 sigma: 0.032)
    assert abs(r.mean() - 0.5) < 0.022
    share = np.histogram(r, bins=4, range=(0, 1))[0] / r.size
    assert np.all(np.abs(share - 0.25) < 0.032), share
    # the truth is at the recorded time, the edge was earlier by the residual
    np.testing.assert_allclose(truth.extra["t_edge"] - bench.t, r * TICK, rtol=0, atol=1e-12)


def test_graduation_error_repeats_every_revolution(run, rigid):
    s = dict(row_deg=0.25, clock_hz=None, graduation_error_rad=1e-5, seed=11)
    bench, truth = get(run, rigid, **s)
    err = truth.extra["y1_line"] - bench.y1  # actual minus nominal line position
    per_rev = 1440  # rows per revolution at 0.25 deg
    # the same line next revolution carries the same error (repeatable), to the
    # rounding of nominal + error at |y1| < 13 rad (ulp 1.8e-15 rad)
    np.testing.assert_allclose(err[:per_rev + 2], err[per_rev:2 * per_rev + 2], rtol=0,
                               atol=1e-14)
    assert np.std(err[:per_rev] - err[1:per_rev + 1]) > 1e-5  # while lines differ
    # RMS as set: 1440 independent draws, relative sigma 1/sqrt(2 n) = 1.9 %; 10 %
    assert np.sqrt(np.mean(err[:per_rev] ** 2)) == pytest.approx(1e-5, rel=0.10)
    # the gear end really crossed the actual (displaced) line at the row time
    np.testing.assert_allclose(truth.extra["y1"], truth.extra["y1_line"], rtol=0, atol=1e-9)
    # the same draws as graduation_errors() (gear disc, every 10th edge)
    gear, fly = graduation_errors(AcquisitionSettings(**s))
    np.testing.assert_allclose(err[:per_rev], gear[::10], rtol=0, atol=1e-14)  # rounding
    assert gear.shape == fly.shape == (14400,) and not np.array_equal(gear, fly)
    # y2 from the flywheel counter: nominal edge angles between quantised times;
    # off the true angle by the two nearest edges' errors (|e| < 4.5 sigma
    # for 14400 draws) plus the linear interpolation over 0.025 deg
    # (a dt^2/8 with a < 2e4 rad/s^2: 1e-11 rad)
    assert np.max(np.abs(bench.y2 - truth.extra["y2"])) < 4.5e-5


def test_angle_and_twist_noise(run, rigid):
    bench, truth = get(run, rigid, row_deg=0.25, clock_hz=None, angle_noise_rad=1e-4,
                       twist_noise_rad=1e-7, seed=3)
    n = len(bench)
    k = np.arange(n)
    e1 = bench.y1 - k * 0.25 * DEG
    e3 = bench.y3 - truth.extra["y3"]  # rigid plant: the true twist is 0
    for e, sigma in ((e1, 1e-4), (e3, 1e-7)):
        # n = 2882 draws: sample std within 10 % (relative sigma 1.3 %), mean
        # within 4 sigma / sqrt(n)
        assert np.std(e) == pytest.approx(sigma, rel=0.10)
        assert abs(np.mean(e)) < 4 * sigma / math.sqrt(n)
    assert abs(np.corrcoef(e1, bench.y2 - truth.extra["y2"])[0, 1]) < 0.1  # independent


# ---------------------------------------------------------------------- pressure
def _peak_deg(y1, p):
    """Vertex of the parabola through the largest sample and its neighbours, deg."""
    i = int(np.argmax(p))
    a, b, c = p[i - 1], p[i], p[i + 1]
    h = (y1[i + 1] - y1[i - 1]) / 2
    return (y1[i] + h * 0.5 * (a - c) / (a - 2 * b + c)) / DEG


@pytest.fixture(scope="module")
def true_peak_deg(params):
    """Firing peak of the built-in trace, from a 1e-4 deg search of the gas model."""
    gas = WiebeDieselPressure.for_engine(params, firing=True)
    th = np.arange(360.0, 380.0, 1e-4) * DEG
    return th[np.argmax(gas(th))] / DEG


@pytest.mark.parametrize("phase", [0.0, 0.5, -0.3])
def test_phasing_shifts_the_peak(run, rigid, true_peak_deg, phase):
    bench, _ = get(run, rigid, row_deg=0.05, clock_hz=None, pressure_phase_deg=phase,
                   with_truth=False)
    # positive phase = late trace: the recorded peak sits `phase` deg after the
    # true one. The built-in trace is a table interpolated by PCHIP (issue
    # 13), whose peak sits on a table node with unequal slopes on its two
    # sides, so a parabola vertex through 0.05 deg samples is biased by ~0.015
    # deg. The reference is therefore the same vertex estimate of the true
    # trace on the same rows (the rigid plant's throw angle is y1), shifted by
    # whole rows (phase is a multiple of 0.05 deg), so the bias cancels;
    # 0.002 deg covers what is left, and the peak is the model's to 0.02 deg
    gas = WiebeDieselPressure.for_engine(rigid.params, firing=True)
    ref = _peak_deg(bench.y1, gas(bench.y1))
    assert ref == pytest.approx(true_peak_deg, abs=0.02)
    assert _peak_deg(bench.y1, bench.p_cyl) == pytest.approx(ref + phase, abs=0.002)


def test_truth_keeps_the_true_pressure(run, rigid, params):
    bench, truth = get(run, rigid, clock_hz=None, pressure_phase_deg=0.5)
    gas = WiebeDieselPressure.for_engine(params, firing=True)
    # the truth is the plant's pressure at its own throw angle (rigid: theta),
    # unshifted; the record is shifted. 10 Pa: dp/dtheta < 1e9 Pa/rad times
    # the 1e-9 rad interpolation error
    np.testing.assert_allclose(truth.p_cyl, gas(truth.theta), rtol=0, atol=10.0)
    np.testing.assert_allclose(bench.p_cyl, gas(truth.theta - 0.5 * DEG), rtol=0, atol=10.0)


def test_offset_shifts_the_mean(run, rigid):
    bench, truth = get(run, rigid, row_deg=0.25, clock_hz=None, pressure_offset_bar=0.1)
    # noise-free: recorded minus true (the plant's own p_gas + crankcase
    # pressure at the interpolated state) is the offset at every row; 10 Pa
    # covers dp/dtheta (< 1e9 Pa/rad) times the interpolation error (1e-9 rad)
    np.testing.assert_allclose(bench.p_cyl - truth.p_cyl, 0.1e5, rtol=0, atol=10.0)
    bench, truth = get(run, rigid, row_deg=0.25, clock_hz=None, pressure_offset_bar=0.1,
                       pressure_noise_bar=0.05, seed=9)
    d = bench.p_cyl - truth.p_cyl
    # with noise of 0.05 bar over 2882 rows: mean within 4 sigma/sqrt(n) =
    # 372 Pa of the offset, std within 10 %
    assert abs(d.mean() - 0.1e5) < 4 * 0.05e5 / math.sqrt(d.size)
    assert np.std(d) == pytest.approx(0.05e5, rel=0.10)


def test_load_and_ripple(run, rigid):
    bench, truth = get(run, rigid, clock_hz=None, load_ripple=2.0, load_ripple_order=2.0)
    assert np.all(truth.t_load == LOAD)  # the true load, positive resisting
    # recorded = true + 2 sin(2 theta) at the plant's own gear-end angle;
    # 1e-8 N m covers 4 N m/rad times the 1e-9 rad interpolation error
    np.testing.assert_allclose(bench.t_load - LOAD, 2.0 * np.sin(2.0 * truth.extra["y1"]),
                               rtol=0, atol=1e-8)


# ---------------------------------------------------------------------- time mode
def test_time_mode(run, rigid):
    bench, truth = get(run, rigid, rows="time", row_deg=0.5, angle_noise_rad=0.0)
    dt = np.diff(bench.t)
    np.testing.assert_allclose(dt, dt.mean(), rtol=1e-9)  # uniform in time
    n = 1440  # rows in 720 deg at the mean speed
    # row_deg at the mean speed: row n lands on 720 deg (to the crossing solver's
    # 1e-12 rad) and the mean spacing is 0.5 deg
    assert bench.y1[0] == pytest.approx(0.0, abs=1e-12)
    assert bench.y1[n] == pytest.approx(4 * math.pi, abs=1e-9)
    assert len(bench) == n + 2
    # the angle channels are the plant's own angles at the row times
    np.testing.assert_allclose(bench.y1, truth.extra["y1"], rtol=0, atol=1e-9)


# ------------------------------------------------------------------ truth, seeds
def test_truth_against_finite_differences(run, rigid):
    bench, truth = get(run, rigid, row_deg=0.25, clock_hz=None)
    t, w, a = truth.t, truth.theta_dot, truth.theta_ddot
    # central differences over 0.25 deg rows (h = 29 us): error h^2/6 times
    # the next derivative. The firing pulse swings theta_ddot by ~2.5e4 rad/s^2
    # in ~2 ms: d3theta ~ 1e7 rad/s^3 (1.4e-3 rad/s, 1e-5 of the speed: 1e-4
    # allowed) and d4theta ~ 4e9 rad/s^4 (0.6 rad/s^2, 3e-5 of max |a|:
    # 1e-3 allowed)
    fd_w = (truth.theta[2:] - truth.theta[:-2]) / (t[2:] - t[:-2])
    np.testing.assert_allclose(fd_w, w[1:-1], rtol=1e-4)
    fd_a = (w[2:] - w[:-2]) / (t[2:] - t[:-2])
    np.testing.assert_allclose(fd_a, a[1:-1], rtol=0, atol=1e-3 * np.max(np.abs(a)))
    assert truth.T_f.mean() < 0  # friction resists forward rotation (sign of eq. 30)
    assert truth.q is None  # the rigid plant has no modal coordinates


def test_same_seed_same_files(run, rigid, params, tmp_path):
    settings = AcquisitionSettings.realistic(0.5, angle_noise_rad=1e-5, seed=5,
                                             pressure_noise_bar=0.1)
    paths = []
    for name, s in (("a", settings), ("b", settings),
                    ("c", AcquisitionSettings.realistic(0.5, angle_noise_rad=1e-5, seed=6,
                                                        pressure_noise_bar=0.1))):
        bench, truth = acquire(run[2], s, gas="default", load=LOAD, plant=rigid)
        paths.append(write_bench_pair(tmp_path / name, bench, truth,
                                      settings=bench_settings(params, s, rpm=1432, load=LOAD,
                                                              cycles=1)))
    for i in range(3):
        assert paths[0][i].read_bytes() == paths[1][i].read_bytes()
    assert paths[0][0].read_bytes() != paths[2][0].read_bytes()
    with open(paths[0][2], "rb") as fh:
        st = tomllib.load(fh)
    assert AcquisitionSettings.from_dict(st["acquisition"]) == settings
    assert EngineParameters.from_dict(st["engine"]) == params
    assert st["run"] == {"rpm": 1432.0, "load_N_m": LOAD, "cycles": 1, "gas": "default",
                         "seed": 5}
    back = BenchRecord.from_csv(paths[0][0])
    again = acquire(run[2], settings, gas="default", load=LOAD, plant=rigid)[0]
    assert np.array_equal(back.t, again.t)


def test_channels_subset_keeps_noise(run, rigid):
    full, _ = get(run, rigid, clock_hz=None, twist_noise_rad=1e-6, seed=2)
    only, _ = get(run, rigid, clock_hz=None, twist_noise_rad=1e-6, seed=2, channels=("y3",))
    assert only.has("y3") and not only.has("y2") and not only.has("t_load")
    assert np.array_equal(only.y3, full.y3)  # same seed, same draws, whatever is recorded


def test_acquire_refuses_bad_runs(run, rigid, params):
    sim = run[2]
    with pytest.raises(AcquisitionError, match=r"2 cycle\(s\) at 1 deg per row need it past "
                       r"1441\.00 deg"):
        acquire(sim, AcquisitionSettings.ideal(), gas="default", load=LOAD, cycles=2,
                plant=rigid)
    with pytest.raises(AcquisitionError, match="plant is the elastic plant but sim ran the "
                       "rigid one"):
        acquire(sim, AcquisitionSettings.ideal(), gas="default", load=LOAD,
                plant=CrankSlider(params))
    with pytest.raises(AcquisitionError, match="needs the simulated plant"):
        acquire(sim, AcquisitionSettings.ideal(), gas="default", load=LOAD)
    from dataclasses import replace

    coarse = replace(sim, t=sim.t[::8], q=sim.q[::8], v=sim.v[::8],
                     signals={k: v[::8] for k, v in sim.signals.items()})
    with pytest.raises(AcquisitionError, match=r"samples up to 0\.4\d* crank deg apart; at most "
                       r"0\.2 deg"):
        acquire(coarse, AcquisitionSettings.ideal(), gas="default", load=LOAD, plant=rigid)
    late = replace(sim, t=sim.t[200:], q=sim.q[200:], v=sim.v[200:],
                   signals={k: v[200:] for k, v in sim.signals.items()})
    with pytest.raises(AcquisitionError, match="it must start at or before 0"):
        acquire(late, AcquisitionSettings.ideal(), gas="default", load=LOAD, plant=rigid)
    with pytest.raises(AcquisitionError, match=r"rpm = 20 is outside the plausible 50 \.\. "
                       r"10000 rpm"):
        simulate_bench(params, rpm=20, load=LOAD, cycles=1,
                       settings=AcquisitionSettings.ideal(), plant=rigid)
    with pytest.raises(AcquisitionError, match="cycles = 0 must be an integer from 1 to 1000"):
        simulate_bench(params, rpm=1432, load=LOAD, cycles=0,
                       settings=AcquisitionSettings.ideal(), plant=rigid)


def test_simulate_bench_extends_a_slowing_run(params, rigid):
    # 60 N m at 700 rpm halves the speed within the cycle: the first run (5 %
    # more time than at the initial speed) falls short and is continued
    bench, truth, sim = simulate_bench(params, rpm=700, load=60.0, cycles=1,
                                       settings=AcquisitionSettings.ideal(1.0), plant=rigid)
    assert sim.meta["pieces"] >= 2
    dt = np.diff(sim.t)  # one uniform dense grid across the joins (1e-9 relative)
    np.testing.assert_allclose(dt, dt[0], rtol=1e-9)
    assert len(bench) == 722 and truth.theta_dot[-1] < 0.6 * truth.theta_dot[0]
    # the joins restart the integrator from the last state: against one
    # uninterrupted run on the same grid, the crank angle agrees to 1e-7 rad
    # (DOP853 at rtol 1e-10 holds ~1e-10 rad a cycle; a bad join would show
    # at the size of a step's travel, 2e-4 rad)
    from crank_slider import simulate

    one = simulate(rigid, (0.0, float(sim.t[-1])), theta0=-5 * DEG, theta_dot0=700 * math.pi / 30,
                   load=60.0, t_eval=sim.t, outputs="sensors")
    np.testing.assert_allclose(sim.y1, one.y1, rtol=0, atol=1e-7)


def test_simulate_bench_stall(params, rigid):
    # simulate's stall guard (a tenth of the initial speed) or this function's
    # own 50 rpm floor, whichever comes first; either names the cure
    with pytest.raises(AcquisitionError, match=r"(stalled|slowed below 50 rpm).* before 1 "
                       r"cycle\(s\): lower the load \(100\.0 N m\)"):
        simulate_bench(params, rpm=700, load=100.0, cycles=1,
                       settings=AcquisitionSettings.ideal(1.0), plant=rigid)


def test_run_starting_at_tdc(rigid):
    """A paper-style run from theta = 0 exactly: the first row is its first sample."""
    from crank_slider import simulate

    om = 150.0
    t_end = 760 * DEG / om  # the load slows it: 722 deg are reached before the end
    sim = simulate(rigid, (0.0, t_end), theta0=0.0, theta_dot0=om, load=LOAD,
                   t_eval=np.arange(0.0, t_end, 0.05 * DEG / om), outputs="sensors")
    bench, truth = acquire(sim, AcquisitionSettings.realistic(1.0), gas="default", load=LOAD,
                           plant=rigid)
    assert bench.t[0] == 0.0 and bench.y1[0] == 0.0 and len(bench) == 722  # 1 cycle + 1 row
    assert truth.theta[0] == pytest.approx(0.0, abs=1e-12)
    # a disc whose line 0 sits before 0 was crossed before the run began
    seed = next(k for k in range(20) if graduation_errors(
        AcquisitionSettings.realistic(1.0, graduation_error_rad=1e-5, seed=k))[0][0] < 0)
    with pytest.raises(AcquisitionError, match="after the first row's line"):
        acquire(sim, AcquisitionSettings.realistic(1.0, graduation_error_rad=1e-5, seed=seed),
                gas="default", load=LOAD, plant=rigid, with_truth=False)


def test_sensor_streams_from_states(run, rigid):
    """A run without sensor signals (outputs="all" has no throw_angle) gives the
    same record: the streams are recomputed from q (rigid: all equal theta)."""
    from dataclasses import replace

    sim = run[2]
    bare = replace(sim, signals={})
    s = AcquisitionSettings.realistic(0.5)
    a, _ = acquire(sim, s, gas="default", load=LOAD, plant=rigid, with_truth=False)
    b, _ = acquire(bare, s, gas="default", load=LOAD, plant=rigid, with_truth=False)
    for k in ("t", "y1", "y2", "y3", "p_cyl", "t_load"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


def test_acquire_default_cycles(run, rigid):
    bench, _ = acquire(run[2], AcquisitionSettings.ideal(1.0), gas="default", load=LOAD,
                       plant=rigid, with_truth=False)
    assert len(bench) == 722  # all complete cycles of the run: one


# ------------------------------------------------------------------ elastic plant
@pytest.fixture(scope="module")
def elastic_run(params):
    """One cycle of the elastic plant at 1432 rpm through simulate_bench, realistic
    sensors (40-100 s on these machines, hence slow)."""
    return simulate_bench(params, rpm=1432, load=LOAD, cycles=1,
                          settings=AcquisitionSettings.realistic(1.0, graduation_error_rad=2e-6))


@pytest.mark.slow
def test_elastic_bench(elastic_run, params):
    bench, truth, sim = elastic_run
    assert len(bench) == 722 and truth.q.shape == (722, 3)
    assert bench.has("y2") and bench.has("y3") and bench.has("t_load")
    # clock: the gear end is at most one tick short of its (displaced) line at
    # the recorded time (plant's own angle and speed; 1e-3 tick of slack)
    r = (truth.extra["y1_line"] - truth.extra["y1"]) / truth.extra["y1_dot"] / TICK
    assert r.min() > -1e-3 and r.max() < 1 + 1e-3
    # twist transducer: the plant's twist plus 1e-7 rad noise; 722 draws give a
    # relative sigma of 2.6 % on the std (15 % allowed); the twist itself
    # (sampled 0-12.5 ns off the truth's time: a 1e-5 rad, 1 kHz twist moves
    # by < 1e-9 rad meanwhile, 1 % of the noise) is the reference
    e3 = bench.y3 - truth.extra["y3"]
    assert np.std(e3) == pytest.approx(1e-7, rel=0.15)
    assert np.max(np.abs(truth.extra["y3"])) > 10 * 1e-7  # a real twist to measure
    # flywheel counter: two edges' graduation errors (4.5 sigma of 2e-6 rad),
    # plus a tick of travel (omega / 80 MHz = 1.9e-6 rad)
    assert np.max(np.abs(bench.y2 - truth.extra["y2"])) < 2 * 4.5 * 2e-6 + 1.9e-6


@pytest.mark.slow
def test_elastic_interpolation_accuracy(elastic_run, params):
    """The dense grid's accuracy, measured: edge times from every other sample (a
    0.1 deg grid) against the full 0.05 deg grid. The spline error falls as h^4,
    so the full grid's own error is 16 times smaller than this difference."""
    from dataclasses import replace

    _, _, sim = elastic_run
    half = replace(sim, t=sim.t[::2], q=sim.q[::2], v=sim.v[::2],
                   signals={k: v[::2] for k, v in sim.signals.items()})
    plant = CrankSlider(params)
    s = AcquisitionSettings.ideal(0.25)
    full_b, _ = acquire(sim, s, gas="default", load=LOAD, plant=plant, with_truth=False)
    half_b, _ = acquire(half, s, gas="default", load=LOAD, plant=plant, with_truth=False)
    # crossing times agree to 5e-9 rad of travel (3e-11 s, 2.7e-3 of a tick);
    # the start-up ringing right after the run's start is the worst place
    dt = np.abs(full_b.t - half_b.t)
    assert np.max(dt) * 150.0 < 5e-9
    np.testing.assert_allclose(half_b.y3, full_b.y3, rtol=0, atol=3e-7)  # 0.1 deg: 2e-7
    # the truth at exact times sits on the lines (the plant's own sensor angle
    # from Hermite-interpolated states; 1e-9 rad)
    b, tr = acquire(sim, AcquisitionSettings.ideal(1.0), gas="default", load=LOAD,
                    plant=plant)
    np.testing.assert_allclose(tr.extra["y1"], tr.extra["y1_line"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.extra["y3"], b.y3, rtol=0, atol=1e-9)
