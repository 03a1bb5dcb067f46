"""The method study: ``[study]`` spec expansion (one at a time around a base, full
factorials), its validation, the description error handed to every method, and the
report (observer.study_report) from a synthetic table whose numbers are known."""

from __future__ import annotations

import itertools
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from observer import study_report, sweep

REPO = Path(__file__).resolve().parents[1]
POINTS = [{"name": "1432 rpm", "rpm": 1432.0, "load": 31.0, "cycles": 1, "plant": "rigid"},
          {"name": "700 rpm", "rpm": 700.0, "load": 22.0, "cycles": 1, "plant": "rigid"},
          {"name": "3000 rpm", "rpm": 3000.0, "load": 31.0, "cycles": 1, "plant": "rigid"}]


def _study_doc(**study):
    base = {"point": "1432 rpm", "condition": {"base": "realistic", "row_deg": 1.0},
            "vary": {"point": ["700 rpm", "3000 rpm"], "row_deg": [0.1, 0.5],
                     "description_error": [0.1, 0.2],
                     "pressure_phase_deg": [-0.5, 0.5], "clock_hz": [0, 1e9]},
            "factorial": [{"name": "noise x interval", "angle_noise_rad": [0.0, 1e-5, 1e-4],
                           "row_deg": [0.1, 0.5, 1.0]},
                          {"name": "phasing x speed", "pressure_phase_deg": [0.0, 0.5],
                           "point": ["700 rpm", "1432 rpm", "3000 rpm"]}]}
    base.update(study)
    return {"methods": ["raw", "modal"], "nominal_factors": [1.0], "seeds": [0, 1],
            "points": [dict(p) for p in POINTS], "study": base}


def test_one_at_a_time_and_factorial_counts():
    spec = sweep.parse_spec(_study_doc())
    # counted by hand: base 1; one at a time 2 points + 2 intervals + 2 description
    # errors + 2 phasings + 2 clocks = 10 (none equal to the base); the noise x interval
    # factorial has 9 cells, of which (0, 1.0) is the base and (0, 0.1), (0, 0.5) are the
    # one-at-a-time intervals: 6 new; phasing x speed 6 cells, of which (0, each point)
    # are the base and the two one-at-a-time points and (0.5, 1432) is a one-at-a-time
    # phasing: 2 new. 1 + 10 + 6 + 2 = 19 cases, each once
    assert len(spec.cases) == 19
    assert len(set(spec.cases)) == 19
    tasks = sweep.expand(spec)
    assert [t.point.name for t in tasks] == ["1432 rpm", "700 rpm", "3000 rpm"]
    # per point: 700 and 3000 rpm have the base condition and the 0.5-deg phasing
    assert [len(t.case_list()) for t in tasks] == [15, 2, 2]
    assert sum(t.n_points for t in tasks) == 19 * 2 * 2  # cases x seeds x methods
    # a task computes only the conditions its cases use, each acquired once
    assert [c.name for c in tasks[1].conditions] == ["base", "pressure_phase_deg=0.5"]
    names = [c.name for c in tasks[0].conditions]
    assert len(names) == len(set(names))
    # cases grouped by condition (one acquisition per condition and seed)
    order = [c.name for c, _ in tasks[0].case_list()]
    assert order == sorted(order, key=names.index)
    # the description errors are cases of the base condition only
    assert sorted(e for c, e in tasks[0].case_list() if c.name == "base") == [0.0, 0.1, 0.2]


def test_condition_settings_follow_the_base_and_the_override():
    spec = sweep.parse_spec(_study_doc())
    conds = {c.name: dict(c.settings) for c in spec.conditions}
    base = conds["base"]
    # "realistic" base: 3600 lines in quadrature, 80 MHz, twist noise 1e-7 rad
    assert (base["lines"], base["quadrature"], base["clock_hz"], base["twist_noise_rad"]) \
        == (3600, True, 80e6, 1e-7)
    cell = conds["row_deg=0.1, angle_noise_rad=1e-05"]
    assert cell == {**base, "row_deg": 0.1, "angle_noise_rad": 1e-5}
    assert conds["clock_hz=0.0"] == {**base, "clock_hz": None}  # 0: exact times


def test_a_plain_spec_crosses_description_errors_with_conditions():
    doc = {"methods": ["raw"], "description_errors": [0.0, 0.2], "seeds": [0],
           "points": [POINTS[0]], "conditions": [{"name": "a", "row_deg": 1.0},
                                                 {"name": "b", "row_deg": 0.5}]}
    (task,) = sweep.expand(sweep.parse_spec(doc))
    assert [(c.name, e) for c, e in task.case_list()] == [("a", 0.0), ("a", 0.2),
                                                          ("b", 0.0), ("b", 0.2)]
    assert task.n_points == 4


def _vary(**vary):
    return _study_doc(vary=vary, factorial=[])


BAD = [
    (_study_doc(point="900 rpm"), "study.point: a [[points]] name"),
    (_study_doc(colour=1), "study.colour: unknown key"),
    (_vary(row_deg=[0.1, 0.1]), "study.vary.row_deg: no value twice"),
    (_vary(row_deg=[]), "study.vary.row_deg: a non-empty list"),
    (_vary(row_deg=[2.0]), "study.vary.row_deg: row_deg = 2.0 is outside the plausible"),
    (_vary(seed=[1, 2]), "study.vary.seed: unknown key"),
    (_vary(point=["900 rpm"]), "study.vary.point: [[points]] names"),
    (_vary(description_error=[0.7]), "study.vary.description_error: a number from -0.5 to 0.5"),
    (_study_doc(description_error=True), "study.description_error: a number from -0.5"),
    (_study_doc(condition={"base": "realistic", "row_deg": 0.31}),
     "study.condition: row_deg = 0.31 is not a multiple of the edge spacing"),
    (_study_doc(condition={"name": "x"}), "study.condition.name: unknown key"),
    (_study_doc(factorial=[{"row_deg": [0.1, 1.0]}]),
     "study.factorial[0]: two or more keys"),
    (_study_doc(factorial=[{"name": "f", "row_deg": [0.1], "clock_hz": [5.0]}]),
     "study.factorial[0]: clock_hz = 5.0 is outside the plausible range"),
    (_study_doc(factorial=[{"name": "f", "row_deg": [0.1], "clock_hz": [0]},
                           {"name": "f", "row_deg": [0.5], "clock_hz": [0]}]),
     "study.factorial.name: distinct names"),
    (_study_doc(vary={}, factorial=[]), "points[1]: '700 rpm' is not used by [study]"),
    ({**_study_doc(), "conditions": [{"row_deg": 1.0}]}, "conditions: not with [study]"),
    ({**_study_doc(), "description_errors": [0.1]}, "description_errors: not with [study]"),
    ({"points": [POINTS[0]], "conditions": [{"row_deg": 1.0}], "description_errors": [0.6]},
     "description_errors: a number from -0.5 to 0.5"),
    ({"points": [POINTS[0]], "conditions": [{"row_deg": 1.0}], "description_errors": [0, 0]},
     "description_errors: no value twice"),
]


@pytest.mark.parametrize("doc, message", BAD, ids=[m.split(":")[0] + str(i)
                                                     for i, (_, m) in enumerate(BAD)])
def test_bad_study_is_one_line_naming_the_key(doc, message):
    with pytest.raises(sweep.SpecError) as err:
        sweep.parse_spec(doc)
    text = str(err.value)
    assert message in text, text
    assert "\n" not in text


def test_the_documented_study_spec_parses():
    path = REPO / "docs" / "study" / "method_study.toml"
    spec = sweep.load_spec(path)
    assert spec.study is not None and spec.nominal_factors == (1.0,)
    doc = tomllib.loads(path.read_text())
    # every condition the issue names is a one-at-a-time key of the documented study
    for key in ("point", "row_deg", "clock_hz", "angle_noise_rad", "graduation_error_rad",
                "pressure_phase_deg", "pressure_offset_bar", "description_error"):
        assert key in doc["study"]["vary"], key
    assert {tuple(sorted(k for k in f if k != "name")) for f in doc["study"]["factorial"]} \
        == {("angle_noise_rad", "row_deg"), ("point", "pressure_phase_deg")}


# ------------------------------------------------------------ the report
def _synthetic_table(spec, rng):
    """A sweep table for every case, seed and method of ``spec``, eps_fe drawn at
    random (seeded) with one failed row, in the table's own layout."""
    rows = []
    conds = {c.name: c for c in spec.conditions}
    pts = {p.name: p for p in spec.points}
    for (pt, cname, e), seed, m in itertools.product(spec.cases, spec.seeds, spec.methods):
        p = pts[pt]
        st = sweep._setting_values(conds[cname])
        rows.append({"point": pt, "rpm": p.rpm, "load": p.load, "cycles": p.cycles,
                     "plant": p.plant, "condition": cname, **st, "seed": seed,
                     "nominal_factor": 1.0, "description_error": e, "method": m,
                     "eps_fe": float(rng.uniform(0.01, 2.0)), "eps_fc": math.nan,
                     "fmep": 1.0, "fmep_T_fa": 1.0, "wall_s": 0.1, "diverged": False,
                     "error": "", "task": "x"})
    df = pd.DataFrame(rows, columns=list(sweep.COLUMNS))
    return df


def _mean_eps(df, **where):
    """Mean eps_fe of the table's successful rows matching ``where`` (plain pandas)."""
    m = np.ones(len(df), dtype=bool)
    for k, v in where.items():
        m &= (df[k] == v).to_numpy()
    sel = df[m & (df["error"] == "").to_numpy()]
    return float(sel["eps_fe"].mean())


def test_report_budget_is_the_difference_of_the_table_means(tmp_path):
    spec = sweep.parse_spec(_study_doc())
    df = _synthetic_table(spec, np.random.default_rng(11))
    # one failed row: left out of its case's mean, and counted
    k = df.index[(df["condition"] == "row_deg=0.1") & (df["method"] == "modal")
                 & (df["seed"] == 1)][0]
    df.loc[k, ["eps_fe", "error"]] = [math.nan, "estimate diverged"]
    files = study_report.write_report(df, spec, tmp_path / "rep")
    names = {p.name for p in files}
    assert {"summary.md", "cases.csv", "budget.csv", "ranking.csv"} <= names
    # one figure per varied key and per factorial, each a real PNG
    figs = sorted(p.name for p in (tmp_path / "rep" / "figures").iterdir())
    assert figs == sorted([f"oat_{k}.png" for k, _ in spec.study.vary]
                          + ["factorial_noise_x_interval.png", "factorial_phasing_x_speed.png"])
    for f in figs:
        assert (tmp_path / "rep" / "figures" / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    budget = pd.read_csv(tmp_path / "rep" / "budget.csv", index_col="case")
    base = {"point": "1432 rpm", "condition": "base", "description_error": 0.0}
    for m in spec.methods:
        b = _mean_eps(df, method=m, **base)
        # the base row is the base's eps; each other row its difference (to 1e-12:
        # a mean of two numbers and a difference, in double precision)
        assert budget.loc["base", m] == pytest.approx(b, abs=1e-12)
        checks = {"row_deg=0.1": dict(base, condition="row_deg=0.1"),
                  "point=700 rpm": dict(base, point="700 rpm"),
                  "description_error=0.2": dict(base, description_error=0.2),
                  "clock_hz=0": dict(base, condition="clock_hz=0.0"),
                  "pressure_phase_deg=-0.5": dict(base, condition="pressure_phase_deg=-0.5")}
        for case, where in checks.items():
            assert budget.loc[case, m] == pytest.approx(_mean_eps(df, method=m, **where) - b,
                                                        abs=1e-12), (case, m)
    # the failed row: modal's 0.1-deg mean is its one remaining seed
    one = df[(df["condition"] == "row_deg=0.1") & (df["method"] == "modal")
             & (df["seed"] == 0)]["eps_fe"].iloc[0]
    assert budget.loc["row_deg=0.1", "modal"] == pytest.approx(
        one - _mean_eps(df, method="modal", **base), abs=1e-12)
    cases = pd.read_csv(tmp_path / "rep" / "cases.csv")
    r = cases[(cases["condition"] == "row_deg=0.1") & (cases["method"] == "modal")].iloc[0]
    assert (r["seeds"], r["failed"]) == (1, 1)
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert "## Error budget" in text and "## Ranking" in text and "modal 1" in text


def test_report_ranking_counts_wins_over_every_case(tmp_path):
    spec = sweep.parse_spec(_study_doc())
    df = _synthetic_table(spec, np.random.default_rng(5))
    # modal better than raw everywhere but at the base
    df.loc[df["method"] == "modal", "eps_fe"] = 0.5
    df.loc[df["method"] == "raw", "eps_fe"] = 1.0
    at_base = (df["condition"] == "base") & (df["point"] == "1432 rpm") \
        & (df["description_error"] == 0.0)
    df.loc[at_base & (df["method"] == "raw"), "eps_fe"] = 0.1
    rank = study_report.ranking(study_report.case_table(df, spec), spec)
    assert list(rank.index) == ["modal", "raw"]
    assert rank.loc["modal", "cases"] == len(spec.cases) == 19
    assert (rank.loc["modal", "wins"], rank.loc["raw", "wins"]) == (18, 1)
    assert rank.loc["raw", "worst_eps"] == 1.0 and rank.loc["modal", "median_rank"] == 1.0


def test_description_error_reaches_every_method(monkeypatch):
    """A task hands ``estimate`` the engine ``scaled(1 - e)`` and scores against the truth
    with the true engine (the estimate and compare stand in by recorders)."""
    import crank_slider.acquisition as acq
    import observer.metrics as metrics
    import observer.pipeline as pipeline
    from crank_slider import EngineParameters

    seen = []

    class Res:  # the EstimateResult attributes a sweep row reads
        fmep_mean = 1.0
        diagnostics = {"diverged": False}
        settings = {"method_settings": {}}

    monkeypatch.setattr(acq, "simulate_bench", lambda *a, **k: (None, None, "sim"))
    from types import SimpleNamespace

    grid = SimpleNamespace(t=np.arange(3.0))
    monkeypatch.setattr(acq, "acquire", lambda *a, **k: (grid, grid))
    monkeypatch.setattr(pipeline, "estimate",
                        lambda rec, params, **k: seen.append(("est", k["method"], params))
                        or Res())
    monkeypatch.setattr(metrics, "compare",
                        lambda res, truth, params: seen.append(("cmp", params))
                        or {"eps_fe": 0.1, "fmep_T_fa": [1.0]})
    doc = {"methods": ["raw", "kalman"], "description_errors": [0.0, 0.2], "seeds": [0],
           "nominal_factors": [1.0], "points": [POINTS[0]],
           "conditions": [{"name": "a", "row_deg": 1.0}]}
    rows = sweep.run_task(sweep.expand(sweep.parse_spec(doc))[0])
    true = EngineParameters.default()
    est = [(s[1], s[2]) for s in seen if s[0] == "est"]
    assert [m for m, _ in est] == ["raw", "kalman", "raw", "kalman"]
    assert all(p == true for _, p in est[:2])
    # e = 0.2: the description 20 % low (masses, inertias, stiffnesses), for every method
    assert all(p == true.scaled(0.8) for _, p in est[2:])
    assert est[2][1].piston_mass == pytest.approx(0.8 * true.piston_mass, rel=1e-15)
    assert all(s[1] == true for s in seen if s[0] == "cmp")
    assert [r["description_error"] for r in rows] == [0.0, 0.0, 0.2, 0.2]


@pytest.mark.slow  # a Dask worker's start and the engine's tables: 40 s idle, 4 min loaded
def test_cli_study_sweep_writes_the_report_from_the_real_table(tmp_path, monkeypatch):
    """A tiny rigid study through ``crank-slider sweep`` (one worker): the report's budget
    is the difference of the real table's eps_fe, and a second run computes nothing."""
    from observer.cli import main

    spec = tmp_path / "study.toml"
    spec.write_text('methods = ["raw", "modal"]\nnominal_factors = [1.0]\nseeds = [0]\n'
                    '[[points]]\nname = "a"\nrpm = 1432.0\nload = 31.0\ncycles = 1\n'
                    'plant = "rigid"\n[study]\n[study.condition]\nbase = "ideal"\n'
                    'row_deg = 1.0\n[study.vary]\npressure_offset_bar = [0.1]\n'
                    'pressure_phase_deg = [0.5]\n')
    out = tmp_path / "out"
    log = tmp_path / "computed.log"
    monkeypatch.setenv(sweep.LOG_ENV, str(log))
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert len(log.read_text().splitlines()) == 1  # one point: one task
    df = pd.read_parquet(out / "sweep.parquet")
    assert len(df) == 3 * 2 and (df["error"] == "").all(), df["error"].tolist()
    assert set(df["condition"]) == {"base", "pressure_offset_bar=0.1",
                                    "pressure_phase_deg=0.5"}
    assert set(df["pressure_offset_bar"]) == {0.0, 0.1} and (df["clock_hz"] == 0.0).all()
    budget = pd.read_csv(out / "report" / "budget.csv", index_col="case")
    for m in ("raw", "modal"):
        e = df[df["method"] == m].set_index("condition")["eps_fe"]
        assert budget.loc["base", m] == pytest.approx(e["base"], abs=1e-12)
        assert budget.loc["pressure_offset_bar=0.1", m] == pytest.approx(
            e["pressure_offset_bar=0.1"] - e["base"], abs=1e-12)
        # a 0.1 bar offset on the pressure (0.2 % of the cycle's ~60 bar peak) adds a
        # P-omega torque error: the budget entry must be positive, and it is not noise
        # (noise-free exact edges: the base and the offset case share every sample time)
        assert budget.loc["pressure_offset_bar=0.1", m] > 0
    assert (out / "report" / "figures" / "oat_pressure_offset_bar.png").is_file()
    (out / "report" / "summary.md").unlink()
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert len(log.read_text().splitlines()) == 1  # the resume computed nothing ...
    assert (out / "report" / "summary.md").is_file()  # ... and wrote the report again


def test_a_shared_time_grid_reuses_the_truth_and_gives_the_same_eps():
    """Conditions on the same row times share one truth evaluation (observer.sweep);
    the eps_fe of each row equals a fresh acquire -> estimate -> compare of its own."""
    from crank_slider import CrankSlider, EngineParameters
    from crank_slider.acquisition import acquire, simulate_bench
    from observer.metrics import compare
    from observer.pipeline import estimate

    doc = {"methods": ["raw"], "seeds": [4], "nominal_factors": [1.0],
           "points": [POINTS[0]],
           "conditions": [{"name": "a", "base": "realistic", "row_deg": 1.0},
                          # the same times: noise and pressure errors change values only
                          {"name": "b", "base": "realistic", "row_deg": 1.0,
                           "angle_noise_rad": 1e-5, "pressure_offset_bar": 0.1},
                          # other times: graduation errors move the edges
                          {"name": "c", "base": "realistic", "row_deg": 1.0,
                           "graduation_error_rad": 2e-5}]}
    spec = sweep.parse_spec(doc)
    (task,) = sweep.expand(spec)
    rows = {r["condition"]: r for r in sweep.run_task(task)}
    params = EngineParameters.default()
    plant = CrankSlider(params, elastic=False)
    _, _, sim = simulate_bench(params, rpm=1432.0, load=31.0, cycles=1,
                               settings=spec.conditions[0].acquisition(4), plant=plant)
    for c in spec.conditions:
        rec, truth = acquire(sim, c.acquisition(4), gas="default", load=31.0, cycles=1,
                             plant=plant)
        e = compare(estimate(rec, params, method="raw", nominal_factor=1.0), truth,
                    params)["eps_fe"]
        # the same plant run, record and arithmetic: equal to round-off (1e-12 relative)
        assert rows[c.name]["eps_fe"] == pytest.approx(e, rel=1e-12), c.name
    assert rows["b"]["eps_fe"] != rows["a"]["eps_fe"]  # b's errors did reach its record
