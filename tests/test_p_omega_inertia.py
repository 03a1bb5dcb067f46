"""The P-omega step on the record's fitted crank inertia: ``estimate(..., p_omega_inertia=...)``.

"file" (the default) runs P-omega (eq. 30) on the engine file as given,
"record" on the file with its crankshaft inertia replaced by the record's own
fit (observer.pipeline._inertia_from_record), "auto" on the fit only where it
differs from the file's by more than P_OMEGA_AUTO_REL of it plus
P_OMEGA_AUTO_K fit uncertainties. The record comes from the elastic plant of
the default engine (the paper's case 2: 1432 rpm, 31 N m, two cycles; the
realistic bench at 1 deg per row, seed 0); the truth is read only after the
estimate (observer.metrics.compare: eps_fe over the last complete cycle
against T_fa of the true engine). The engine files are handed to estimate at
nominal factor 1 (the file is the user's description of the engine).
"""

from __future__ import annotations

import math
import re
import tomllib
import warnings

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench
from crank_slider.records import BenchRecord
from observer.calibrate import with_crankshaft_inertia
from observer.metrics import compare
from observer.p_omega import TabulatedPOmega
from observer.pipeline import (
    P_OMEGA_AUTO_K,
    P_OMEGA_AUTO_REL,
    EstimationWarning,
    _p_omega_refitted,
    estimate,
)

P0 = EngineParameters.default()
I_TRUE = P0.crankshaft_inertia  # the simulated plant's own (tests/test_mass_model.py)
LOW = with_crankshaft_inertia(P0, 0.8 * I_TRUE)  # the file 20 % low in crank inertia
RPM = math.pi / 30.0


@pytest.fixture(scope="module")
def bench():
    plant = CrankSlider(P0)
    st = AcquisitionSettings.realistic(1.0, seed=0)
    _, _, sim = simulate_bench(P0, rpm=150.0 / RPM, load=31.0, cycles=2, settings=st,
                               plant=plant)
    return acquire(sim, st, gas="default", load=31.0, cycles=2, plant=plant)


def _run(rec, truth, params, method, opt, *, warns: bool = False, **kw):
    """eps_fe and the estimate; ``warns``: the one EstimationWarning expected is the
    "file" option's word that the record's fit disagrees with the file."""
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", EstimationWarning)
        res = estimate(rec, params, method=method, p_omega_inertia=opt, **kw)
    msgs = [str(w.message) for w in seen if issubclass(w.category, EstimationWarning)]
    if warns:
        assert len(msgs) == 1 and "differs from the engine file's" in msgs[0], msgs
        assert "p_omega_inertia='auto' takes the fit" in msgs[0]
    else:
        assert not msgs, msgs  # none expected here
    return compare(res, truth, P0)["eps_fe"], res


@pytest.mark.parametrize("method", ["kalman", "lowpass"])
def test_a_20_percent_low_file_is_rescued_by_the_record_fit(bench, method):
    rec, truth = bench
    # "file" keeps the file's inertia; where the method fitted its own nominal model
    # to the record (kalman at nominal factor 1) it warns that the fit disagrees
    e_file, r_file = _run(rec, truth, LOW, method, "file", warns=method == "kalman")
    if method == "kalman":
        d = r_file.diagnostics
        assert d["p_omega_inertia_source"] == "file"
        assert d["p_omega_inertia_kg_m2"] == LOW.crankshaft_inertia
        assert abs(d["p_omega_inertia_fitted_kg_m2"] - LOW.crankshaft_inertia) > d[
            "p_omega_inertia_threshold_kg_m2"]
        # the reason states the difference, fit / file - 1 = +26 % here (0.26 / 0.2058)
        pct = float(re.search(r"by ([+-][0-9.]+) %", d["p_omega_inertia_reason"]).group(1))
        assert 20.0 < pct < 32.0, d["p_omega_inertia_reason"]
    e_rec, r_rec = _run(rec, truth, LOW, method, "record")
    e_auto, r_auto = _run(rec, truth, LOW, method, "auto")
    # measured (kalman / lowpass): file 3.25 / 3.20, record 0.208 / 0.222: the
    # file's 20 % inertia error times theta_ddot swamps the friction. At least
    # 8 times smaller (measured 15.6 / 14.4), and record below 0.35 (the fit is
    # 1.0 % high, which alone costs ~0.2 here: README, p_omega_inertia)
    assert e_file > 2.0, e_file
    assert e_rec <= e_file / 8.0 and e_rec <= 0.35, (e_file, e_rec)
    d = r_rec.diagnostics
    fit = d["p_omega_inertia_fitted_kg_m2"]
    # the fit against the plant's own inertia (never read by estimate): within
    # 2 %, twice its measured bias (+1.0 % on this record)
    assert abs(fit / I_TRUE - 1.0) <= 0.02, fit
    # the diagnostics and settings name the inertia used: the fit, put into the
    # file by the flywheel's thickness (linear in it: 1e-9 of it)
    assert d["p_omega_inertia_source"] == "record"
    assert d["p_omega_inertia_kg_m2"] == pytest.approx(fit, rel=1e-9)
    assert d["p_omega_inertia_file_kg_m2"] == pytest.approx(0.8 * I_TRUE, rel=1e-9)
    assert d["p_omega_inertia_stderr_kg_m2"] > 0
    assert r_rec.settings["p_omega_inertia"] == "record"
    assert r_rec.settings["p_omega_crankshaft_inertia"] == d["p_omega_inertia_kg_m2"]
    assert r_file.settings["p_omega_crankshaft_inertia"] == pytest.approx(0.8 * I_TRUE,
                                                                          rel=1e-9)
    # "auto": the fit is 26 % above the file's, far over the threshold (4.2 %):
    # the record's inertia, so the same friction to the bit
    da = r_auto.diagnostics
    assert da["p_omega_inertia_source"] == "record"
    assert abs(fit - 0.8 * I_TRUE) > da["p_omega_inertia_threshold_kg_m2"]
    assert np.array_equal(r_auto.T_fe, r_rec.T_fe) and e_auto == e_rec
    # eq. 30 is linear in the crank inertia (J = J_s + I_c, the flywheel on the
    # axis has no gravity torque): T_fe(record) - T_fe(file) = (I_fit - I_file)
    # theta_ddot, the same motion. 1e-9 of the largest T_fe term: round-off of
    # the spline tables (a wrong table or a stale flywheel would be off by
    # whole N m)
    assert np.array_equal(r_rec.theta_ddot, r_file.theta_ddot)
    lhs = r_rec.T_fe - r_file.T_fe
    # the inertias P-omega used, as each estimate reports them
    used = d["p_omega_inertia_kg_m2"] - r_file.diagnostics["p_omega_inertia_kg_m2"]
    rhs = used * r_file.theta_ddot
    assert np.max(np.abs(lhs - rhs)) <= 1e-9 * np.max(np.abs(fit * r_file.theta_ddot))


def test_the_exact_file_is_kept_by_auto(bench):
    rec, truth = bench
    for method in ("kalman", "lowpass"):
        e_file, r_file = _run(rec, truth, P0, method, "file")
        e_rec, r_rec = _run(rec, truth, P0, method, "record")
        e_auto, r_auto = _run(rec, truth, P0, method, "auto")
        d = r_auto.diagnostics
        # the fit is 0.8 % high (its bias), inside the threshold of 1.5 % plus two
        # uncertainties (4.2 % here): "auto" keeps the file, so it equals "file"
        # to the bit
        assert d["p_omega_inertia_source"] == "file"
        assert "within the threshold" in d["p_omega_inertia_reason"]
        thr = d["p_omega_inertia_threshold_kg_m2"]
        assert thr == pytest.approx(P_OMEGA_AUTO_REL * I_TRUE + P_OMEGA_AUTO_K
                                    * d["p_omega_inertia_stderr_kg_m2"], rel=1e-12)
        assert abs(d["p_omega_inertia_fitted_kg_m2"] - I_TRUE) <= thr
        assert np.array_equal(r_auto.T_fe, r_file.T_fe) and e_auto == e_file
        assert d["p_omega_inertia_kg_m2"] == I_TRUE
        # while "record" does change it (the option is live), and for the worse
        # with an exact file (measured kalman 0.161 -> 0.187, lowpass 0.102 -> 0.190)
        assert not np.array_equal(r_rec.T_fe, r_file.T_fe)
        assert e_rec > e_file, (method, e_file, e_rec)
    # the default is "file": today's estimate, to the bit
    assert estimate.__kwdefaults__["p_omega_inertia"] == "file"
    assert np.array_equal(estimate(rec, P0, method="lowpass").T_fe, r_file.T_fe)


def test_one_fit_per_record_and_file_whatever_the_method(bench):
    # the fit is a property of the record and the engine file: the observer's own
    # fit (kalman, inertia="record", nominal factor 1) is reused as it is, and a
    # baseline (lowpass) that fits it itself gets the same number to the bit
    rec, _ = bench
    k = estimate(rec, LOW, method="kalman", p_omega_inertia="record")
    lp = estimate(rec, LOW, method="lowpass", p_omega_inertia="record")
    assert k.diagnostics["p_omega_inertia_fitted_kg_m2"] == k.diagnostics[
        "inertia_fitted_kg_m2"]
    assert lp.diagnostics["p_omega_inertia_fitted_kg_m2"] == k.diagnostics[
        "p_omega_inertia_fitted_kg_m2"]
    for m in ("smo", "raw", "modal"):  # every method gets it, the same
        r = estimate(rec, LOW, method=m, p_omega_inertia="record")
        assert r.diagnostics["p_omega_inertia_fitted_kg_m2"] == k.diagnostics[
            "p_omega_inertia_fitted_kg_m2"], m
        assert r.diagnostics["p_omega_inertia_source"] == "record", m
    # with the paper's 20 %-low nominal the observer's fit is made against the
    # nominal's lighter rod and piston; P-omega's is against the file's own (those
    # of eq. 30): the factor-1 fit, again the baseline's number
    k8 = estimate(rec, LOW, method="kalman", nominal_factor=0.8, p_omega_inertia="record")
    assert k8.diagnostics["p_omega_inertia_fitted_kg_m2"] == lp.diagnostics[
        "p_omega_inertia_fitted_kg_m2"]


def test_no_fit_keeps_the_file_with_a_reason_and_a_warning(bench):
    rec, _ = bench
    base = estimate(rec, LOW, method="lowpass")
    # a one-encoder record: the fit needs y1, y2, y3 (x_m = Cbar^-1 y)
    one = BenchRecord(t=rec.t, y1=rec.y1, p_cyl=rec.p_cyl, t_load=rec.t_load, source="y1")
    for opt in ("record", "auto"):
        with pytest.warns(EstimationWarning, match="P-omega on the engine file's crank inertia"):
            res = estimate(one, LOW, method="lowpass", encoder="y1", p_omega_inertia=opt)
        d = res.diagnostics
        assert d["p_omega_inertia_source"] == "file"
        assert "needs y1, y2 and y3" in d["p_omega_inertia_reason"] and "y2, y3" in d[
            "p_omega_inertia_reason"]
        assert d["p_omega_inertia_kg_m2"] == LOW.crankshaft_inertia
        assert "p_omega_inertia_fitted_kg_m2" not in d
    # a record shorter than the fit's band-pass allows (1.5 cycles, 1.7 needed):
    # the file's inertia, the same friction as "file" to the bit
    n = int(0.75 * rec.t.size)
    short = BenchRecord(t=rec.t[:n], y1=rec.y1[:n], y2=rec.y2[:n], y3=rec.y3[:n],
                        p_cyl=rec.p_cyl[:n], t_load=rec.t_load[:n], source="short")
    with pytest.warns(EstimationWarning, match="cycles or more"):
        res = estimate(short, LOW, method="lowpass", p_omega_inertia="record")
    assert res.diagnostics["p_omega_inertia_source"] == "file"
    assert np.array_equal(res.T_fe, estimate(short, LOW, method="lowpass").T_fe)
    # kalman refuses the same fit for its nominal model and says so; the P-omega step
    # reuses that refusal without a second warning for the same cause
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", EstimationWarning)
        res = estimate(short, LOW, method="kalman", p_omega_inertia="record")
    msgs = [str(w.message) for w in seen if issubclass(w.category, EstimationWarning)]
    assert len(msgs) == 1 and "crank inertia not fitted" in msgs[0], msgs
    assert "cycles or more" in res.diagnostics["p_omega_inertia_reason"]
    assert base.diagnostics["p_omega_inertia_source"] == "file"


def test_bad_values_are_refused(bench):
    rec, _ = bench
    for bad in ("Record", "fit", "", None, 1, True, 0.26):
        with pytest.raises(ValueError, match="p_omega_inertia must be one of 'file', "
                                             "'record', 'auto'"):
            estimate(rec, P0, method="raw", p_omega_inertia=bad)
    with pytest.raises(ValueError, match=r"tables must be \(4, n >= 16\)"):
        TabulatedPOmega(CrankSlider(P0, elastic=False), tables=np.zeros((3, 100)))


def test_refitted_tables_equal_a_fresh_evaluation():
    # the P-omega of the fitted engine reuses the file's rigid tables (J - I_crank,
    # J', lever, gravity): valid because only the flywheel on the axis changes.
    # Against a fresh evaluation with a 30 % heavier flywheel: 1e-10 of each
    # table's largest value (round-off of the assembly, as NominalModel's), and
    # the friction of a state to 1e-12 relative
    p = with_crankshaft_inertia(P0, 1.3 * I_TRUE)
    fresh = TabulatedPOmega(CrankSlider(p, elastic=False))
    reused = _p_omega_refitted(P0, p)
    scale = np.max(np.abs(fresh.rigid_tables), axis=1, keepdims=True)
    assert np.all(np.abs(reused.rigid_tables - fresh.rigid_tables) <= 1e-10 * scale)
    assert reused.params.crankshaft_inertia == pytest.approx(1.3 * I_TRUE, rel=1e-9)
    args = (1.0, 150.0, -800.0, 3e6, 31.0)
    # eq. 30 at one state from the four tables (J theta_dd, J' theta_d^2 / 2, the gas
    # force through the lever, gravity), each within 1e-10 of its largest value: the
    # friction within 1e-10 of the sum of those terms' sizes (the flywheel's part of J
    # is the same in both)
    th, thd, thdd, pg, tl = args
    terms = (scale[0, 0] * abs(thdd) + scale[1, 0] * thd**2 / 2
             + scale[2, 0] * pg * p.piston_area + scale[3, 0])
    assert abs(reused(*args) - fresh(*args)) <= 1e-10 * terms


def test_command_line_flag(bench, tmp_path):
    from tests.test_cli_bench import in_process

    rec, _ = bench
    rec.to_csv(tmp_path / "bench.csv")
    LOW.to_toml(tmp_path / "low.toml")

    def run(*args):
        code, _, err = in_process(*args)
        return code, err

    common = (str(tmp_path / "bench.csv"), "--params", str(tmp_path / "low.toml"),
              "--method", "lowpass", "--quiet")
    code, err = run("estimate", *common, "--p-omega-inertia", "record", "--out",
                    str(tmp_path / "o1"))
    assert code == 0, err
    s = tomllib.loads((tmp_path / "o1" / "settings.toml").read_text())
    assert s["settings"]["p_omega_inertia"] == "record"
    assert s["status"]["diagnostics"]["p_omega_inertia_source"] == "record"
    assert abs(s["settings"]["p_omega_crankshaft_inertia"] / I_TRUE - 1.0) <= 0.02
    code, err = run("estimate", *common, "--out", str(tmp_path / "o2"))
    assert code == 0, err
    s = tomllib.loads((tmp_path / "o2" / "settings.toml").read_text())
    assert s["settings"]["p_omega_inertia"] == "file"  # the default
    code, err = run("estimate", *common, "--p-omega-inertia", "fitted", "--out",
                    str(tmp_path / "o3"))
    assert code == 2 and "--p-omega-inertia" in err and not (tmp_path / "o3").exists()
