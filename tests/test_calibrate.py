"""Tests of ``observer.calibrate`` and ``crank-slider calibrate`` (issue 11, calibration).

References are independent of the code under test: the phasing and offset
the acquisition model applied (or a synthetic trace built from the motored
closed form p V^n = const), the default engine's crankshaft inertia from its
geometry, the flywheel disc's closed-form inertia. Records come from
``simulate_bench``: the rigid plant for the fast tests (15 s), the elastic
plant (one run-down, ~100 s, shared by the slow tests) for the done-when
targets.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench
from crank_slider.gas import WiebeDieselPressure
from crank_slider.records import BenchRecord
from observer.calibrate import (
    CalibrationError,
    PressureCorrection,
    calibrate,
    fit_pressure,
    read_engine_file,
    with_crankshaft_inertia,
    write_calibrated,
)
from observer.cli import main

DEG = math.pi / 180.0
PHASE, OFFSET = 0.5, 0.2  # deg, bar: what the done-when line applies
PARAMS = EngineParameters()
I_TRUE = PARAMS.crankshaft_inertia


def _starts():
    """Engine files whose crank inertia is 20 % low and 20 % high."""
    return {f: with_crankshaft_inertia(PARAMS, f * I_TRUE) for f in (0.8, 1.2)}


def _synthetic(firing=False, rpm=1432.0, cycles=3, phase=PHASE, offset=OFFSET):
    """A record at constant speed, 1 deg rows, with the motored (or fired) model
    trace late by ``phase`` deg and offset by ``offset`` bar."""
    gas = WiebeDieselPressure.for_engine(PARAMS, firing=firing)
    th = np.arange(0, 720 * cycles + 1) * DEG
    t = th / (rpm * math.pi / 30)
    p = gas(th - phase * DEG) + offset * 1e5
    return BenchRecord(t, th, p, t_load=np.zeros(th.size), source="synthetic"), gas


# ------------------------------------------------------------------ pressure
def test_pressure_fit_recovers_phase_and_offset_of_a_model_trace():
    rec, _ = _synthetic()
    fit = fit_pressure(rec, PARAMS)
    # the targets; the trace is the fit's own model, so it should
    # be far inside them (the stored table is a 0.1-deg PCHIP: 1e-3 level)
    assert abs(fit["phase_deg"] - PHASE) < 0.05
    assert abs(fit["offset_bar"] - OFFSET) < 0.02
    # the motored model's exponent is 1.35; 1e-3: the table's interpolation
    assert abs(fit["polytropic_exponent"] - 1.35) < 1e-3
    assert fit["cycles"] == 3  # TDCs at 360, 1080 and 1800 deg have 120 deg both sides
    assert fit["phase_stderr_deg"] > 0 and fit["offset_stderr_bar"] > 0


def test_pressure_fit_sign_follows_the_acquisition_convention():
    # a trace 0.3 deg *early* (negative phase) and a negative offset
    rec, _ = _synthetic(phase=-0.3, offset=-0.1)
    fit = fit_pressure(rec, PARAMS)
    assert abs(fit["phase_deg"] + 0.3) < 0.05  # the target tolerance
    assert abs(fit["offset_bar"] + 0.1) < 0.02


def test_correction_gives_back_the_true_trace():
    rec, gas = _synthetic()
    corrected = PressureCorrection(PHASE, OFFSET).apply(rec)
    true = gas(rec.y1)
    inner = slice(10, -10)  # the last rows' shifted angle leaves the record
    # 1e-3 bar: cubic re-interpolation of a 1-deg trace whose curvature near
    # TDC is ~0.5 bar/deg^2 gives h^4 f''''/384-level errors, far below this
    err = np.max(np.abs(corrected.p_cyl[inner] - true[inner])) / 1e5
    assert err < 1e-3
    # the uncorrected trace is 0.2 bar off at least somewhere (the test can fail)
    assert np.max(np.abs(rec.p_cyl - true)) / 1e5 > 0.19


def test_fired_record_is_refused():
    rec, _ = _synthetic(firing=True)
    with pytest.raises(CalibrationError, match="fired record"):
        calibrate(rec, PARAMS)


def test_short_record_and_bad_options_are_refused():
    rec, gas = _synthetic(cycles=1)
    # 400 .. 1130 deg: one cycle, but neither firing TDC (360, 1080) has 170 deg
    # of record on both sides
    th = (400.0 + np.arange(731)) * DEG
    late = BenchRecord(th / 150.0, th, gas(th), t_load=np.zeros(th.size))
    with pytest.raises(CalibrationError, match="no firing TDC"):
        fit_pressure(late, PARAMS, tdc_window_deg=170.0)
    with pytest.raises(CalibrationError, match="tdc_window_deg"):
        fit_pressure(rec, PARAMS, tdc_window_deg=400.0)
    rec3, _ = _synthetic()
    with pytest.raises(CalibrationError, match="band_orders"):
        calibrate(rec3, PARAMS, band_orders=(30, 6))
    with pytest.raises(CalibrationError, match="kind"):
        calibrate(rec3, PARAMS, kind="fired")
    with pytest.raises(CalibrationError, match="phase_deg = 9"):
        PressureCorrection(9.0, 0.0)
    with pytest.raises(CalibrationError, match="offset_bar"):
        PressureCorrection(0.0, float("nan"))


# ------------------------------------------------------------------ engine files
def test_with_crankshaft_inertia_changes_the_flywheel_by_the_disc_closed_form():
    target = 1.2 * I_TRUE
    new = with_crankshaft_inertia(PARAMS, target)
    # a disc's polar inertia: rho pi d^4 t / 32; the rear stub runs to the
    # flywheel's mid-plane and its stretch inside the disc is the disc's
    # (the drawing counted once, issue 12 item 5), so half of any added
    # thickness covers stub that no longer counts on its own: the thickness
    # change is (target - I) 32 / (rho pi (d_f^4 - d_j^4 / 2)); 1e-9
    # relative: float round-off
    d, d_j = PARAMS.flywheel_diameter, PARAMS.journal_diameter
    dt = (target - I_TRUE) * 32.0 / (PARAMS.density * math.pi * (d**4 - d_j**4 / 2))
    assert new.flywheel_thickness == pytest.approx(PARAMS.flywheel_thickness + dt, rel=1e-9)
    assert new.crankshaft_inertia == pytest.approx(target, rel=1e-9)
    assert new.replace(flywheel_thickness=PARAMS.flywheel_thickness) == PARAMS
    with pytest.raises(CalibrationError, match="flywheel"):
        with_crankshaft_inertia(PARAMS, 5.0)


def test_calibrated_file_round_trip(tmp_path):
    path = tmp_path / "calibrated.toml"
    corr = PressureCorrection(0.41, -0.07)
    write_calibrated(path, PARAMS, corr)
    params, got = read_engine_file(path)
    assert params == PARAMS and got == corr
    # the plain reader takes calibrated.toml too (the correction table set aside)
    assert EngineParameters.from_toml(path) == PARAMS
    # a plain engine file has no correction
    PARAMS.to_toml(tmp_path / "plain.toml")
    assert read_engine_file(tmp_path / "plain.toml")[1] is None
    # an implausible correction in the file is refused, naming the table and field
    text = path.read_text().replace("phase_deg = 0.41", "phase_deg = 41.0")
    path.write_text(text)
    with pytest.raises(CalibrationError, match=r"pressure_correction.*phase_deg = 41"):
        read_engine_file(path)


# ------------------------------------------------------------------ rigid plant
def _rundown_settings(row_deg):
    return AcquisitionSettings(rows="edges", row_deg=row_deg, clock_hz=None,
                               pressure_phase_deg=PHASE, pressure_offset_bar=OFFSET)


@pytest.fixture(scope="module")
def rigid_rundown_run():
    """Run-down of the rigid plant, unfired, 1432 rpm, 3 cycles, noise-free edges with
    the 0.5 deg / 0.2 bar pressure error applied: (bench at 1 deg, truth, the
    simulation, the plant)."""
    plant = CrankSlider(PARAMS, elastic=False)
    bench, truth, sim = simulate_bench(PARAMS, rpm=1432, load=0.0, cycles=3,
                                       settings=_rundown_settings(1.0), gas="motored",
                                       plant=plant)
    return bench, truth, sim, plant


@pytest.fixture(scope="module")
def rigid_rundown(rigid_rundown_run):
    return rigid_rundown_run[:2]


def test_rigid_rundown_recovers_inertia_from_both_starts(rigid_rundown):
    bench, _ = rigid_rundown
    cals = {f: calibrate(bench, start, angle="y1") for f, start in _starts().items()}
    for f, cal in cals.items():
        # 1 %: the noise-free target; on the rigid plant only the
        # friction ripple in phase with theta_dd biases the fit (0.03 % seen)
        assert cal.crankshaft_inertia == pytest.approx(I_TRUE, rel=0.01), f
        assert abs(cal.phase_deg - PHASE) < 0.05
        assert abs(cal.offset_bar - OFFSET) < 0.02
        assert cal.settings["kind"] == "run-down"
        # the stated uncertainty covers the error (one sigma would do; 3 sigma)
        assert abs(cal.crankshaft_inertia - I_TRUE) < 3 * cal.crankshaft_inertia_stderr
    # the start enters only through the rigid rod/piston model, which the
    # flywheel does not change: the same answer to round-off (1e-6 relative)
    assert cals[0.8].crankshaft_inertia == pytest.approx(cals[1.2].crankshaft_inertia,
                                                         rel=1e-6)
    applied = cals[0.8].apply(_starts()[0.8])
    assert applied.crankshaft_inertia == pytest.approx(cals[0.8].crankshaft_inertia, rel=1e-9)


def test_band_pass_is_the_same_filter_at_any_row_spacing():
    # the inertia fit's zero-phase band-pass (orders 6..30 a cycle and its two
    # half-bands) against the closed form of the analog 4th-order Butterworth
    # band-pass it is the bilinear transform of: one pass has |H|^2 =
    # 1 / (1 + ((W^2 - W0^2) / (W B))^8), W = tan(pi order / rows per cycle)
    # (prewarped), W0^2 = W_lo W_hi, B = W_hi - W_lo; forward and backward,
    # the amplitude gain is |H|^2. On sines of orders 3..60 at 1, 0.1 and 0.05
    # deg per row, in the middle of 8 cycles (the ends carry the start-up
    # transient; the gain is the least-squares amplitude of a sine and cosine
    # there): 1e-6 absolute, the transient's remainder and round-off
    # (measured 3e-9). The transfer-function form (b, a) that this replaced
    # is unstable from 0.2 deg per row on (its rounded polynomial's largest
    # pole modulus 1.011 at 0.1 deg): NaN or 1e80 here.
    from scipy.signal import sosfiltfilt

    from observer.calibrate import _band_pass

    for rows in (720, 7200, 14400):
        n = 8 * rows
        x = np.arange(n)
        mid = slice(3 * rows, 5 * rows)
        for lo, hi in ((6.0, 30.0), (6.0, math.sqrt(180.0)), (math.sqrt(180.0), 30.0)):
            sos = _band_pass((lo, hi), rows)
            poles = np.concatenate([np.roots(sec[3:]) for sec in sos])
            assert np.all(np.abs(poles) < 1.0), (rows, lo, hi)
            w_lo, w_hi = (math.tan(math.pi * f / rows) for f in (lo, hi))
            for order in (3.0, 6.0, 9.0, 13.4, 20.0, 30.0, 60.0):
                w = math.tan(math.pi * order / rows)
                h2 = 1.0 / (1.0 + ((w * w - w_lo * w_hi) / (w * (w_hi - w_lo))) ** 8)
                arg = 2 * np.pi * order * x / rows
                out = sosfiltfilt(sos, np.sin(arg))[mid]
                basis = np.column_stack([np.sin(arg[mid]), np.cos(arg[mid])])
                gain = float(np.hypot(*np.linalg.lstsq(basis, out, rcond=None)[0]))
                assert abs(gain - h2) <= 1e-6, (rows, lo, hi, order, gain, h2)


def test_rigid_rundown_at_tenth_degree_rows(rigid_rundown_run):
    # the same run-down recorded at 0.1 deg per row (7200 rows a cycle, what
    # indicating systems give at the fine end; the band-pass in (b, a) form
    # gave a wrong inertia there): the 1-deg test's targets (1 %, 0.05 deg,
    # 0.02 bar), and the inertia within 0.6 % of the 1-deg fit: the 1-deg
    # rows' three-point theta_dd is low by k^2 / 12 of a sine of k rad a row,
    # 0.11 % at the band's centre order 13.4 and 0.57 % at its top, 30
    # (the 0.1-deg rows 1 % of that); measured 0.06 % apart
    bench1, _, sim, plant = rigid_rundown_run
    bench, _ = acquire(sim, _rundown_settings(0.1), gas="motored", load=0.0, cycles=3,
                       plant=plant, with_truth=False)
    assert bench.t.size > 7 * bench1.t.size  # the fine rows are what is tested
    start = _starts()[0.8]
    cal = calibrate(bench, start, angle="y1")
    assert cal.crankshaft_inertia == pytest.approx(I_TRUE, rel=0.01)
    assert abs(cal.phase_deg - PHASE) < 0.05
    assert abs(cal.offset_bar - OFFSET) < 0.02
    # the stated uncertainty covers the error (3 sigma, as at 1 deg)
    assert abs(cal.crankshaft_inertia - I_TRUE) < 3 * cal.crankshaft_inertia_stderr
    cal1 = calibrate(bench1, start, angle="y1")
    assert cal.crankshaft_inertia == pytest.approx(cal1.crankshaft_inertia, rel=0.006)


def test_rigid_driven_motored_record():
    """A dynamometer-driven motored record (load -6 N m holds ~1432 rpm against the
    friction): detected as motored, the same targets as the run-down."""
    s = AcquisitionSettings(rows="edges", row_deg=1.0, clock_hz=None,
                            pressure_phase_deg=PHASE, pressure_offset_bar=OFFSET)
    bench, truth, _ = simulate_bench(PARAMS, rpm=1432, load=-6.0, cycles=3, settings=s,
                                     gas="motored", plant=CrankSlider(PARAMS, elastic=False))
    # the speed holds within 1 % (else this would be a run-down, not the case tested)
    assert abs(truth.theta_dot[-1] / truth.theta_dot[0] - 1) < 0.01
    cal = calibrate(bench, _starts()[0.8], angle="y1")
    assert cal.settings["kind"] == "motored"
    # the noise-free targets: 1 %, 0.05 deg, 0.02 bar
    assert cal.crankshaft_inertia == pytest.approx(I_TRUE, rel=0.01)
    assert abs(cal.phase_deg - PHASE) < 0.05
    assert abs(cal.offset_bar - OFFSET) < 0.02
    # without its T_load column a motored record needs --load
    import dataclasses

    no_load = dataclasses.replace(bench, t_load=None)
    with pytest.raises(CalibrationError, match="motored record needs"):
        calibrate(no_load, PARAMS, kind="motored")


def test_cli_calibrate_then_estimate(rigid_rundown, tmp_path, capsys):
    bench, _ = rigid_rundown
    rec = tmp_path / "bench.csv"
    bench.to_csv(rec)
    start = tmp_path / "low.toml"
    _starts()[0.8].to_toml(start)
    out = tmp_path / "cal"
    assert main(["calibrate", str(rec), "--params", str(start), "--out", str(out),
                 "--quiet"]) == 0
    doc = tomllib.loads((out / "calibration.toml").read_text())
    value = doc["crankshaft_inertia"]["value_kg_m2"]
    # the rigid record's modal angle (auto: y1, y2, y3 recorded) is y1 itself;
    # 1 %: the noise-free target
    assert value == pytest.approx(I_TRUE, rel=0.01)
    assert abs(doc["pressure_phase"]["value_deg"] - PHASE) < 0.05
    assert abs(doc["pressure_offset"]["value_bar"] - OFFSET) < 0.02
    params, corr = read_engine_file(out / "calibrated.toml")
    assert params.crankshaft_inertia == pytest.approx(value, rel=1e-9)
    assert corr.phase_deg == doc["pressure_phase"]["value_deg"]
    # estimate takes calibrated.toml and corrects the record's pressure
    est = tmp_path / "est"
    assert main(["estimate", str(rec), "--params", str(out / "calibrated.toml"),
                 "--method", "raw", "--out", str(est), "--quiet"]) == 0
    s = tomllib.loads((est / "settings.toml").read_text())
    assert s["settings"]["pressure_correction"]["phase_deg"] == corr.phase_deg
    assert "pressure corrected" in s["settings"]["record"]["source"]
    # other commands take calibrated.toml as an engine file
    from observer.commands._common import load_params

    assert load_params(str(out / "calibrated.toml")) == params
    capsys.readouterr()


def test_cli_bad_input_exit_2(rigid_rundown, tmp_path, capsys):
    bench, _ = rigid_rundown
    rec = tmp_path / "bench.csv"
    bench.to_csv(rec)
    PARAMS.to_toml(tmp_path / "e.toml")
    e = str(tmp_path / "e.toml")
    assert main(["calibrate", str(rec), "--params", e, "--tdc-window", "400",
                 "--out", str(tmp_path / "a")]) == 2
    assert "--tdc-window" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path / "none.csv"), "--params", e,
                 "--out", str(tmp_path / "b")]) == 2
    fired, _ = _synthetic(firing=True)
    fired.to_csv(tmp_path / "fired.csv")
    assert main(["calibrate", str(tmp_path / "fired.csv"), "--params", e,
                 "--out", str(tmp_path / "c")]) == 2
    assert "fired record" in capsys.readouterr().err
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())


# ------------------------------------------------------------------ elastic plant
@pytest.fixture(scope="module")
def elastic_rundown():
    """One elastic run-down (unfired, 1432 rpm, load 0, 3 cycles), recorded noise-free
    and with the realistic bench, both with 0.5 deg / 0.2 bar applied."""
    ideal = AcquisitionSettings(rows="edges", row_deg=1.0, clock_hz=None,
                                pressure_phase_deg=PHASE, pressure_offset_bar=OFFSET)
    bench, _, sim = simulate_bench(PARAMS, rpm=1432, load=0.0, cycles=3, settings=ideal,
                                   gas="motored")
    real = AcquisitionSettings.realistic(1.0, pressure_phase_deg=PHASE,
                                         pressure_offset_bar=OFFSET)
    bench_real, _ = acquire(sim, real, gas="motored", load=0.0, cycles=3,
                            plant=CrankSlider(PARAMS))
    return {"noise-free": bench, "realistic": bench_real}


@pytest.mark.slow
@pytest.mark.parametrize("bench_kind, tolerance", [("noise-free", 0.01), ("realistic", 0.03)])
def test_elastic_inertia_targets(elastic_rundown, bench_kind, tolerance):
    bench = elastic_rundown[bench_kind]
    cals = {f: calibrate(bench, start) for f, start in _starts().items()}
    for f, cal in cals.items():
        # the targets: 1 % noise-free, 3 % realistic (measured -0.50 %:
        # the elastic shaft against the rigid model, module docstring)
        assert cal.crankshaft_inertia == pytest.approx(I_TRUE, rel=tolerance), f
        assert cal.settings["angle"] == "modal"
        assert abs(cal.phase_deg - PHASE) < 0.05  # target
        assert abs(cal.offset_bar - OFFSET) < 0.02  # target
    # the same answer from both starts: the nominal model is rebuilt until the
    # inertia moves by < 1e-4, so they agree to a few 1e-4 at worst
    assert cals[0.8].crankshaft_inertia == pytest.approx(cals[1.2].crankshaft_inertia,
                                                         rel=5e-4)


def test_bench_data_motored_record_calibrates(tmp_path, capsys):
    """bench-data --gas motored makes the unfired record calibrate needs (rigid plant)."""
    rec = tmp_path / "rundown"
    assert main(["bench-data", "--rigid", "--gas", "motored", "--load", "0", "--cycles", "3",
                 "--bench", "ideal", "--phase", str(PHASE), "--offset", str(OFFSET),
                 "--out", str(rec), "--quiet"]) == 0
    s = tomllib.loads((rec / "settings.toml").read_text())
    assert s["settings"]["run"]["gas"] == "motored"
    bench = BenchRecord.from_csv(rec / "bench.csv")
    cal = calibrate(bench, _starts()[1.2], angle="y1")
    # the targets (noise-free record): 0.05 deg, 0.02 bar, 1 %
    assert abs(cal.phase_deg - PHASE) < 0.05
    assert abs(cal.offset_bar - OFFSET) < 0.02
    assert cal.crankshaft_inertia == pytest.approx(I_TRUE, rel=0.01)
    capsys.readouterr()
