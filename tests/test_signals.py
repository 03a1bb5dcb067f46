"""SIGINT, SIGTERM and SIGKILL at seeded random moments, and two runs into one folder.

Whatever the moment: no file under a final name that does not load; after
SIGINT / SIGTERM no temporary file or staging folder is left and the exit
status is 130 / 143; no meshcat server (and so no listening socket) outlives
``view``, SIGKILL included; two concurrent runs into one folder leave one
run's results, whole, never a mix.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

psutil = pytest.importorskip("psutil")

EXE = shutil.which("crank-slider") or str(Path(sys.executable).parent / "crank-slider")
SEED = 1313


def _start(*args):
    return subprocess.Popen([EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _loads(path: Path) -> None:
    """Load a result file by its kind; raises if it is partial or corrupt."""
    if path.suffix == ".csv":
        import pandas as pd

        df = pd.read_csv(path)
        assert df.shape[0] > 0 and df.columns[0] == "t [s]"
    elif path.suffix == ".npz":
        from crank_slider import SimulationResult

        SimulationResult.load(path)
    elif path.suffix == ".png":
        from PIL import Image

        with Image.open(path) as im:
            im.load()
    elif path.suffix == ".toml":
        tomllib.loads(path.read_text())
    elif path.suffix in (".html", ".md"):
        text = path.read_text()
        assert text.rstrip().endswith("</html>") if path.suffix == ".html" else text
    else:
        raise AssertionError(f"unexpected file {path}")


def _leftovers(parent: Path) -> list[str]:
    """Temporary files and staging folders anywhere under ``parent``."""
    return [str(p) for p in parent.rglob("*") if ".tmp" in p.name or ".staging-" in p.name
            or ".old-" in p.name]


def _check_after(parent: Path, out: Path, *, clean: bool) -> None:
    if out.exists():
        for f in out.iterdir():
            _loads(f)
        # a results folder is always whole: settings.toml is written last before the swap
        assert (out / "settings.toml").is_file()
    if clean:
        assert _leftovers(parent) == []


def _descendants(proc) -> set[int]:
    try:
        return {c.pid for c in psutil.Process(proc.pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()


def _interrupt(tmp_path, args, sig, delay, *, watch_children=False):
    out = tmp_path / "out"
    proc = _start(*args, "--out", str(out))
    kids: set[int] = set()
    t_end = time.monotonic() + delay
    while time.monotonic() < t_end and proc.poll() is None:
        if watch_children:
            kids |= _descendants(proc)
        time.sleep(0.05)
    if proc.poll() is None:
        if watch_children:
            kids |= _descendants(proc)
        proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=300)
    return proc.returncode, stderr, out, kids


def _duration(tmp_path, args) -> float:
    t0 = time.monotonic()
    r = subprocess.run([EXE, *args, "--out", str(tmp_path / "probe")], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    shutil.rmtree(tmp_path / "probe")
    return time.monotonic() - t0


SIM = ("simulate", "--rigid", "--cycles", "0.5", "--quiet")


def _signal_runs(tmp_path, args, sigs, n_moments, *, watch_children=False, total=None):
    rng = np.random.default_rng(SEED)
    total = _duration(tmp_path, args) if total is None else total
    for k in range(n_moments):
        for sig in sigs:
            run_dir = tmp_path / f"{sig.name}-{k}"
            run_dir.mkdir()
            delay = float(rng.uniform(0.0, 1.1 * total))
            code, stderr, out, kids = _interrupt(run_dir, args, sig, delay,
                                                 watch_children=watch_children)
            handled = "interrupted by" in stderr
            if sig in (signal.SIGINT, signal.SIGTERM):
                if handled:
                    assert code == 128 + sig, (code, stderr)
                    assert not out.exists()  # nothing written: the staging folder is gone
                else:  # finished before the signal, or hit before main() set up (import)
                    assert code in (0, 1, 128 + sig, -sig), (code, stderr)
            _check_after(run_dir, out, clean=sig != signal.SIGKILL)
            if watch_children:
                _no_server_left(kids)


def _no_server_left(kids, timeout=10.0):
    deadline = time.monotonic() + timeout
    alive = set(kids)
    while alive and time.monotonic() < deadline:
        alive = {p for p in alive if psutil.pid_exists(p)
                 and psutil.Process(p).status() != psutil.STATUS_ZOMBIE}
        time.sleep(0.1)
    assert not alive, f"processes left behind: {alive}"
    for p in kids:  # gone, or a zombie not yet reaped by init: no socket either way
        try:
            proc = psutil.Process(p)
            if proc.status() == psutil.STATUS_ZOMBIE:
                continue
            assert [c for c in proc.net_connections(kind="inet")
                    if c.status == psutil.CONN_LISTEN] == []
        except psutil.NoSuchProcess:
            pass


def test_simulate_sigterm_and_sigkill(tmp_path):
    _signal_runs(tmp_path, SIM, (signal.SIGTERM, signal.SIGKILL), 1)


@pytest.mark.slow
def test_simulate_signals_many_moments(tmp_path):
    _signal_runs(tmp_path, SIM, (signal.SIGINT, signal.SIGTERM, signal.SIGKILL), 4)


def test_view_sigkill_leaves_no_server(tmp_path):
    # the server starts mid-run: SIGKILL once it exists (the moment an orphan was seen)
    out = tmp_path / "out"
    proc = _start("view", "--rigid", "--revolutions", "0.3", "--quiet", "--out", str(out))
    kids: set[int] = set()
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        kids |= _descendants(proc)
        if kids:
            time.sleep(0.3)
            break
        time.sleep(0.05)
    assert kids, "view finished before its meshcat server was seen"
    proc.kill()
    proc.communicate(timeout=60)
    _no_server_left(kids)
    _check_after(tmp_path, out, clean=False)


@pytest.mark.slow
def test_view_signals_many_moments(tmp_path):
    _signal_runs(tmp_path, ("view", "--rigid", "--revolutions", "0.3", "--quiet"),
                 (signal.SIGINT, signal.SIGTERM, signal.SIGKILL), 3, watch_children=True)


@pytest.mark.slow
def test_reproduce_signals(tmp_path):
    # moments within its first 90 s (a whole run takes minutes: no probe run)
    _signal_runs(tmp_path, ("reproduce", "--cycles", "1", "--quiet", "--no-animation"),
                 (signal.SIGINT, signal.SIGTERM, signal.SIGKILL), 1, total=90 / 1.1)


# slow set (CI runs it): 30-70 s of the default run's budget on 2 cores
@pytest.mark.slow
@pytest.mark.parametrize("force", [False, True])
def test_two_runs_into_one_folder(tmp_path, force):
    out = tmp_path / "out"
    extra = ["--force"] if force else []
    if force:  # a previous run's folder to replace
        r = subprocess.run([EXE, *SIM[:3], "0.02", "--quiet", "--out", str(out)],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
    procs = {rpm: _start(*SIM[:3], "0.1", "--quiet", "--rpm", str(rpm), *extra,
                         "--out", str(out)) for rpm in (700, 1400)}
    codes = {rpm: p.wait(timeout=600) for rpm, p in procs.items()}
    errs = {rpm: p.stderr.read() for rpm, p in procs.items()}
    # each either wrote its results or was refused in one line (never a traceback)
    assert set(codes.values()) <= {0, 2}, (codes, errs)
    assert 0 in codes.values(), errs
    # one run's files, whole: settings.toml, the CSV and the npz agree on the speed
    from crank_slider import SimulationResult

    doc = tomllib.loads((out / "settings.toml").read_text())
    rpm = doc["settings"]["rpm"]
    assert codes[int(rpm)] == 0
    w0 = rpm * np.pi / 30
    res = SimulationResult.load(out / "simulation.npz")
    assert res.meta["theta_dot0"] == pytest.approx(w0, rel=1e-12)
    import pandas as pd

    csv = pd.read_csv(out / "simulation.csv")
    # the CSV's first speed is the initial speed of the same run (to its 1e-12 rel digits)
    assert csv["theta_dot [rad/s]"].iloc[0] == pytest.approx(w0, rel=1e-9)
    assert _leftovers(tmp_path) == []
    _check_after(tmp_path, out, clean=True)
    if os.environ.get("CRANK_SLIDER_DEBUG"):
        print(codes, errs)
