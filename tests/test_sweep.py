"""The sweep (observer.sweep, ``crank-slider sweep``): spec validation, the
task descriptions, and an interrupted sweep on a real two-worker LocalCluster
that resumes without computing any stored task again and with none missing."""

from __future__ import annotations

import collections
import os
import pickle
import signal
import subprocess
import sys
import time

import psutil
import pytest

from observer import sweep
from observer.cli import main

COND = {"name": "ideal 1 deg", "base": "ideal", "row_deg": 1.0}
POINT = {"rpm": 1432.0, "load": 31.0, "cycles": 1, "plant": "rigid"}


def _spec(**changes):
    doc = {"methods": ["raw"], "points": [dict(POINT)], "conditions": [dict(COND)]}
    doc.update(changes)
    return doc


# each bad spec, and what its one-line message must name: the key and the allowed values
BAD = [
    (_spec(pionts=[]), "pionts: unknown key"),
    (_spec(points=[]), "points: a non-empty list"),
    (_spec(points=[{**POINT, "rpm": 20.0}]), "points[0].rpm: a number from 50 to 10000 rpm"),
    (_spec(points=[{**POINT, "load": 5000.0}]), "points[0].load: a number from -1000 to 1000"),
    (_spec(points=[{**POINT, "cycles": 0}]), "points[0].cycles: an integer from 1 to 20"),
    (_spec(points=[{**POINT, "cycles": 2.5}]), "points[0].cycles: an integer from 1 to 20"),
    (_spec(points=[{**POINT, "plant": "stiff"}]), "points[0].plant: one of elastic, rigid"),
    (_spec(points=[{"rpm": 1000.0}]), "points[0].load: missing"),
    (_spec(points=[{**POINT, "speed": 3.0}]), "points[0].speed: unknown key"),
    (_spec(points=[POINT, POINT]), "points.name: distinct names"),
    (_spec(methods=["magic"]), "methods: each one of kalman"),
    (_spec(methods=["raw", "raw"]), "methods: no method twice"),
    (_spec(nominal_factors=[2.0]), "nominal_factors: a number from 0.5 to 1.5"),
    (_spec(seeds=[-1]), "seeds: an integer from 0"),
    (_spec(seeds=[True]), "seeds: an integer from 0"),
    (_spec(conditions=[{**COND, "seed": 3}]), "conditions[0].seed: unknown key"),
    (_spec(conditions=[{**COND, "base": "perfect"}]),
     "conditions[0].base: one of default, ideal, realistic"),
    (_spec(conditions=[{**COND, "row_deg": 2.0}]), "conditions[0]: row_deg"),
    (_spec(conditions=[{**COND, "clock_hz": 10.0}]), "conditions[0]: clock_hz"),
    (_spec(engine="no-such-engine.toml"), "engine: no such file"),
]


@pytest.mark.parametrize("doc, message", BAD, ids=[m.split(":")[0] + str(i)
                                                     for i, (_, m) in enumerate(BAD)])
def test_bad_spec_is_one_line_naming_the_key(doc, message, tmp_path):
    with pytest.raises(sweep.SpecError) as err:
        sweep.parse_spec(doc, base_dir=tmp_path)
    text = str(err.value)
    assert message in text
    assert "\n" not in text


def test_cli_bad_spec_exits_2_and_writes_nothing(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('methods = ["raw"]\n[[points]]\nrpm = 20.0\nload = 0.0\n'
                    '[[conditions]]\nrow_deg = 1.0\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "points[0].rpm" in err
    assert not out.exists()


def test_cli_refuses_a_foreign_folder(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('methods = ["raw"]\n[[points]]\nrpm = 1432.0\nload = 31.0\n'
                    '[[conditions]]\nrow_deg = 1.0\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("a user's file")
    for extra in ([], ["--force"]):
        assert main(["sweep", str(spec), "--out", str(out), *extra]) == 2
        assert "not a crank-slider output folder" in capsys.readouterr().err
    assert (out / "mine.txt").read_text() == "a user's file"


def test_tasks_are_plain_picklable_and_keyed(monkeypatch, tmp_path):
    spec = sweep.parse_spec(_spec(points=[POINT, {**POINT, "rpm": 2200.0}],
                                  conditions=[COND, {**COND, "name": "b", "row_deg": 0.5}],
                                  seeds=[0, 1], nominal_factors=[0.8, 1.0],
                                  methods=["raw", "modal"]), base_dir=tmp_path)
    tasks = sweep.expand(spec)
    assert len(tasks) == 2  # one per plant run
    # 2 conditions x 2 seeds x 2 nominal factors x 2 methods rows per task
    assert [t.n_points for t in tasks] == [16, 16]
    for t in tasks:
        assert pickle.loads(pickle.dumps(t)) == t
        assert sweep.task_key(pickle.loads(pickle.dumps(t))) == sweep.task_key(t)
    keys = {sweep.task_key(t) for t in tasks}
    assert len(keys) == 2
    import crank_slider

    monkeypatch.setattr(crank_slider, "__version__", "99.0")
    assert keys.isdisjoint(sweep.task_key(t) for t in tasks)  # a new version recomputes


def _wait_for(pred, timeout):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.1)
    return False


# slow set (CI runs it): 30-70 s of the default run's budget on 2 cores
@pytest.mark.slow
def test_interrupted_sweep_resumes_without_recomputing(tmp_path):
    """Three rigid-plant tasks on two workers; SIGINT after the first is stored; resume.

    Each worker pays ~10-20 s once (start, imports, the engine's P-omega tables) and a
    task ~3 s, so when the first task is stored the third has not finished."""
    rpms = [700.0, 900.0, 1100.0]
    points = "".join(f'[[points]]\nrpm = {r}\nload = 20.0\ncycles = 1\nplant = "rigid"\n'
                     for r in rpms)
    spec = tmp_path / "spec.toml"
    spec.write_text('methods = ["raw", "modal"]\nseeds = [3]\n' + points
                    + '[[conditions]]\nname = "ideal"\nbase = "ideal"\nrow_deg = 1.0\n'
                    '[[conditions]]\nname = "realistic"\nbase = "realistic"\nrow_deg = 1.0\n')
    out = tmp_path / "sweep"
    log = tmp_path / "computed.log"
    env = {**os.environ, sweep.LOG_ENV: str(log)}
    cmd = [sys.executable, "-m", "observer.cli", "sweep", str(spec), "--workers", "2",
           "--out", str(out)]
    first = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        assert _wait_for(lambda: len(sweep.stored_keys(out)) >= 1, 80), "no task stored"
        workers = psutil.Process(first.pid).children(recursive=True)
        first.send_signal(signal.SIGINT)
        _, err1 = first.communicate(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
    # the local cluster went down with the interrupted client (no orphaned workers)
    _, alive = psutil.wait_procs(workers, timeout=15)
    assert not alive, alive
    assert first.returncode == 130, err1
    assert "the same command resumes" in err1
    stored_first = sweep.stored_keys(out)
    keys = [sweep.task_key(t) for t in sweep.expand(sweep.load_spec(spec))]
    # the interruption came part-way: something stored, something left
    assert 1 <= len(stored_first) < len(keys), (len(stored_first), err1)
    assert not (out / "sweep.parquet").exists()
    computed_first = log.read_text().split("\n")

    second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=90)
    assert second.returncode == 0, second.stderr
    lines = log.read_text().splitlines()
    resumed = collections.Counter(ln.split()[0] for ln in lines[len(computed_first) - 1:])
    everything = collections.Counter(ln.split()[0] for ln in lines)
    # the resume computed exactly the tasks not stored, each once ...
    assert set(resumed) == set(keys) - stored_first and max(resumed.values()) == 1
    # ... so every stored task was computed once in all, and none is missing
    assert all(everything[k] == 1 for k in stored_first)
    assert sweep.stored_keys(out) == set(keys)

    import pandas as pd

    df = pd.read_parquet(out / "sweep.parquet")
    csv = pd.read_csv(out / "sweep.csv")
    # 3 points x 2 conditions x 1 seed x 1 nominal factor x 2 methods, each once
    assert len(df) == 12 and len(csv) == 12
    assert not df.duplicated(["point", "condition", "seed", "nominal_factor", "method"]).any()
    assert list(df.columns) == list(sweep.COLUMNS)
    assert set(df["task"]) == set(keys)
    assert (df["error"].fillna("") == "").all(), df["error"].unique()
    # exact edges of the rigid plant at 1 deg per row: raw P-omega (three-point differences
    # of a smooth motion) is within 5 % RMS of the plant's own friction T_fa (0.7 % seen at
    # 700 rpm; 5 % leaves room for the faster points), and its cycle-mean FMEP within 1 %
    ideal = df[df["condition"] == "ideal"]
    assert (ideal["eps_fe"] < 0.05).all(), ideal["eps_fe"].tolist()
    rel = (ideal["fmep"] - ideal["fmep_T_fa"]).abs() / ideal["fmep_T_fa"].abs()
    assert (rel < 0.01).all(), rel.tolist()


def test_a_failed_plant_run_is_rows_with_the_error(monkeypatch):
    # the plant run's own failure (a stall) stands in by its exception: a real stall takes
    # minutes of integration as the engine reverses
    import crank_slider.acquisition as acq

    def stall(*args, **kwargs):
        raise acq.AcquisitionError("the engine slowed below 50 rpm (to 12 rpm)")

    monkeypatch.setattr(acq, "simulate_bench", stall)
    spec = sweep.parse_spec(_spec(methods=["raw", "modal"], seeds=[0, 1]))
    rows = sweep.run_task(sweep.expand(spec)[0])
    assert [(r["seed"], r["method"]) for r in rows] == [(0, "raw"), (0, "modal"),
                                                        (1, "raw"), (1, "modal")]
    assert all(r["error"] == "plant run failed: the engine slowed below 50 rpm (to 12 rpm)"
               for r in rows), rows
    assert all(r["eps_fe"] != r["eps_fe"] for r in rows)  # NaN, not a number
    assert list(rows[0]) == list(sweep.COLUMNS)


def test_cli_refuses_another_commands_folder(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text('methods = ["raw"]\n[[points]]\nrpm = 1432.0\nload = 31.0\n'
                    '[[conditions]]\nrow_deg = 1.0\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / "settings.toml").write_text('[crank_slider]\ncommand = "simulate"\n')
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds a 'simulate' run, not a sweep; use --force" in err
    assert sorted(p.name for p in out.iterdir()) == ["settings.toml"]


def test_rows_say_which_crank_inertia_the_estimate_used(tmp_path):
    # two rigid cycles, exact edges: kalman fits its nominal crank inertia to the record
    # (>= 1.7 cycles), raw has no nominal model; the fit of an exact record lands within
    # 3 % of the engine file's inertia (the fired-record fit runs 1-2 % high, README)
    from crank_slider import EngineParameters

    spec = sweep.parse_spec(_spec(points=[{**POINT, "cycles": 2}], methods=["raw", "kalman"]))
    (task,) = sweep.expand(spec)
    rows = {r["method"]: r for r in sweep.run_task(task)}
    assert all(list(r) == list(sweep.COLUMNS) for r in rows.values())
    assert rows["kalman"]["error"] == "" and rows["raw"]["error"] == ""
    i_file = EngineParameters.default().crankshaft_inertia
    k = rows["kalman"]
    assert k["inertia_source"] == "record" and k["inertia_not_fitted"] == ""
    assert k["inertia_kg_m2"] == pytest.approx(i_file, rel=0.03)
    r = rows["raw"]
    assert r["inertia_source"] == "file" and r["inertia_kg_m2"] != r["inertia_kg_m2"]  # NaN
    # a task stored before the columns existed (its rows without them) reads back with
    # them marked as not recorded, not as a KeyError or a silent "file"
    key = sweep.task_key(task)
    old_rows = [{c: v for c, v in row.items() if c not in sweep.INERTIA_COLUMNS}
                for row in rows.values()]
    (tmp_path / sweep.TASKS_DIR).mkdir()
    sweep._store(tmp_path / sweep.TASKS_DIR, key, task, old_rows)
    df = sweep.collect(tmp_path, [task])
    assert list(df.columns) == list(sweep.COLUMNS)
    assert (df["inertia_source"] == sweep.NOT_RECORDED).all()
    assert df["inertia_kg_m2"].isna().all() and (df["inertia_not_fitted"] == "").all()
