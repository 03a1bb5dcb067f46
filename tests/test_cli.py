"""The crank-slider command line, through its installed entry point."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

EXE = shutil.which("crank-slider") or str(Path(sys.executable).parent / "crank-slider")


def run(*args, cwd=None, timeout=600):
    return subprocess.run([EXE, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def test_entry_point_installed():
    assert Path(EXE).exists(), "pip install -e . should install the crank-slider script"


@pytest.mark.parametrize("sub", [None, "simulate", "observe", "reproduce", "view"])
def test_help(sub):
    r = run(*([sub] if sub else []), "--help")
    assert r.returncode == 0 and "usage" in r.stdout


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--rpm", "-5"], r"--rpm must be in \[50, 10000\] rpm"),
        (["simulate", "--rpm", "1e12"], r"--rpm must be in \[50, 10000\] rpm"),
        (["simulate", "--rpm", "1e-6"], r"--rpm must be in \[50, 10000\] rpm"),
        (["simulate", "--load", "1e9"], r"--load must be in \[-1000, 1000\] N m"),
        (["simulate", "--cycles", "1e9"], r"--cycles must be in \(0, 100\]"),
        (["simulate", "--cycles", "abc"], "invalid float value"),
        (["simulate", "--params", "no/such.toml"], "no such file"),
        (["observe", "--case", "3"], "--case must be 1 or 2"),
        (["observe", "--cycles", "0.5"], r"--cycles must be in \[1, 20\]"),
        (["observe", "--rigid"], "unrecognized arguments: --rigid"),
        (["reproduce", "--rigid"], "unrecognized arguments: --rigid"),
        (["reproduce", "--cycles", "0"], "--cycles"),
        (["view", "--magnification", "0.5"], r"--magnification must be in \[1, 10000\]"),
        (["view", "--rpm", "nan"], "--rpm must be finite"),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, args, needle):
    # in-process (the entry point itself is tested by the runs below): seconds, not minutes
    import contextlib
    import io
    import re

    from observer import cli

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main([*args, "--out", str(tmp_path / "out")])
        except SystemExit as exc:  # argparse's own errors
            code = exc.code
    stderr = err.getvalue()
    assert code == 2, stderr
    assert re.search(needle, stderr), stderr
    assert len(stderr.strip().splitlines()) == 1  # one line, no traceback
    assert not (tmp_path / "out").exists()  # refused before anything was written
    assert list(tmp_path.iterdir()) == []  # no staging folder left either


@pytest.mark.parametrize("kind", ["empty", "file", "unwritable"])
def test_bad_out_refused_before_computing(tmp_path, kind):
    if kind == "empty":
        out = ""
    elif kind == "file":
        out = tmp_path / "a_file"
        out.write_text("x")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        out = ro / "out"
        if os.access(ro, os.W_OK):  # root ignores permissions: use a path under a file
            (tmp_path / "f").write_text("x")
            out = tmp_path / "f" / "out"
    r = run("simulate", "--rigid", "--cycles", "50", "--quiet", "--out", str(out), timeout=120)
    # refused in seconds, not after the 50-cycle computation: one line, status 2
    assert r.returncode == 2, r.stderr
    assert "--out" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_bad_params_file(tmp_path):
    bad = tmp_path / "e.toml"
    bad.write_text("rod_length = 0.01\n")
    r = run("simulate", "--rigid", "--params", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "rod_length" in r.stderr


def test_simulate_writes_data_and_figure(tmp_path):
    import tomllib

    from crank_slider import EngineParameters, SimulationResult

    out = tmp_path / "sim"
    r = run("simulate", "--rigid", "--rpm", "700", "--cycles", "0.1", "--load", "5",
            "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    for name in ("simulation.csv", "simulation.png", "simulation.npz", "settings.toml"):
        assert (out / name).stat().st_size > 0
    header = (out / "simulation.csv").read_text().splitlines()[0].split(",")
    # units in the headers
    assert header[:3] == ["t [s]", "theta [rad]", "theta_dot [rad/s]"]
    assert "T_f [N m]" in header and "p_gas [Pa]" in header
    # settings.toml rebuilds the engine and says what was run
    doc = tomllib.loads((out / "settings.toml").read_text())
    assert EngineParameters.from_dict(doc["engine"]) == EngineParameters.default()
    assert doc["settings"]["rpm"] == 700 and doc["settings"]["load_N_m"] == 5
    assert doc["settings"]["plant"] == "rigid" and doc["status"]["success"] is True
    # the npz loads, and to_pandas keeps the plain names
    res = SimulationResult.load(out / "simulation.npz")
    assert "theta" in res.to_pandas().columns
    # a second run into the same folder is refused; --force replaces it whole
    r2 = run("simulate", "--rigid", "--cycles", "0.05", "--quiet", "--out", str(out))
    assert r2.returncode == 2 and "--force" in r2.stderr
    r3 = run("simulate", "--rigid", "--cycles", "0.05", "--rpm", "800", "--quiet", "--force",
             "--out", str(out))
    assert r3.returncode == 0, r3.stderr
    doc = tomllib.loads((out / "settings.toml").read_text())
    assert doc["settings"]["rpm"] == 800
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]  # no staging left


def test_force_never_replaces_a_foreign_folder(tmp_path):
    (tmp_path / "mine.txt").write_text("precious")
    r = run("simulate", "--rigid", "--cycles", "0.05", "--quiet", "--force",
            "--out", str(tmp_path))
    assert r.returncode == 2 and "not a crank-slider output folder" in r.stderr
    assert (tmp_path / "mine.txt").read_text() == "precious"


def test_help_documents_exit_codes():
    for sub in ("simulate", "observe", "reproduce", "view"):
        text = " ".join(run(sub, "--help").stdout.split())
        assert "exit status: 0 done" in text and "3 the run failed physically" in text
        assert "2 bad input" in text and "130/143 interrupted" in text


def test_view_writes_static_page(tmp_path):
    out = tmp_path / "view"
    r = run("view", "--rigid", "--revolutions", "0.05", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    page = (out / "animation.html").read_text()
    assert "<html" in page.lower() and len(page) > 10_000
    assert (out / "settings.toml").is_file()


# slow set (CI runs it): 30-70 s of the default run's budget on 2 cores
@pytest.mark.slow
def test_observe_one_cycle(tmp_path):
    out = tmp_path / "obs"
    r = run("observe", "--case", "2", "--cycles", "1", "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "T_fe" in r.stdout
    assert (out / "case2.csv").stat().st_size > 0
    assert (out / "report.html").exists() and (out / "fig16_case2_friction.png").exists()
    page = (out / "report.html").read_text()
    # a real table and captions, not Markdown in a <pre>
    assert "<table>" in page and "<pre>" not in page and page.count("<figcaption>") >= 6
    assert "T_fe [N m]" in (out / "case2.csv").read_text().splitlines()[0]


@pytest.mark.slow
def test_reproduce(tmp_path):
    out = tmp_path / "rep"
    r = run("reproduce", "--cycles", "1", "--quiet", "--out", str(out), timeout=1800)
    assert r.returncode == 0, r.stderr
    for name in ("report.html", "table.md", "case1.csv", "case2.csv", "animation_case1.html",
                 "fig14_case1_friction.png", "fig02_gas_force.png"):
        assert (out / name).exists(), name
    assert "T_fe" in (out / "table.md").read_text()


def test_reversal_is_a_failed_run_and_cycles_are_crank_angle(tmp_path):
    # issue 13's reproducer: --load 500 used to "complete" with the crank at
    # -250 rad/s; now the stall/reversal guard of simulate ends it, exit 3,
    # one line with the state. And --cycles 1 covers 720 deg of crank angle
    # (an angle event), not 703 deg of a slowing engine.
    import contextlib
    import io

    from observer import cli

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["simulate", "--rigid", "--load", "500", "--cycles", "1", "--quiet",
                         "--out", str(tmp_path / "stall")])
    assert code == 3
    assert len(err.getvalue().strip().splitlines()) == 1
    assert "stalled" in err.getvalue() or "revers" in err.getvalue()
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["simulate", "--rigid", "--rpm", "1432", "--load", "31", "--cycles",
                         "1", "--quiet", "--out", str(tmp_path / "one")])
    assert code == 0
    import pandas as pd

    theta = pd.read_csv(tmp_path / "one" / "simulation.csv")["theta [rad]"].to_numpy()
    # the event locator's tolerance: 1e-6 rad
    assert abs(theta[-1] - 4 * math.pi) < 1e-6
