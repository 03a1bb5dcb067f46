"""numba's disk cache follows edits of a callee in another file
(crank_slider._numba_cache).

numba 0.68 stamps a cache entry with the hash of the defining file only: a
kernel calling a kernel of another file keeps the callee's old machine code
after the callee's file is edited (checked by hand on this machine: the plain
``import numba`` version of the package below prints 3.0 twice). The
project's kernels do that across files (dop853_run -> tree kernels,
full_kernel's compiled copy of signals_at, observer -> the plant's gas
interpolation).
"""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import crank_slider
import observer.kernels
from crank_slider import _numba_cache, tree_kernel

A = """
from crank_slider._numba_cache import import_numba, register_package
import os
register_package(os.path.dirname(os.path.abspath(__file__)))
numba = import_numba()
from pkgx.b import g

@numba.njit(cache=True)
def f(x):
    return g(x) + 1.0
"""
B = """
import numba

@numba.njit(cache=True)
def g(x):
    return {k} * x
"""


def _run_process(root: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=f"{root}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    env.pop("NUMBA_CACHE_DIR", None)  # the in-tree __pycache__ of the temporary package
    env.pop("PYTHONWARNINGS", None)  # Python's default filters: a warning shows once
    return subprocess.run([sys.executable, "-c", "from pkgx.a import f; print(f(1.0))"],
                          env=env, capture_output=True, text=True, check=True, timeout=300)


def _run(root: Path) -> float:
    return float(_run_process(root).stdout.split()[-1])


def _package(tmp_path: Path, k: str = "2.0") -> Path:
    pkg = tmp_path / "pkgx"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(textwrap.dedent(A))
    (pkg / "b.py").write_text(textwrap.dedent(B).format(k=k))
    return pkg


def test_an_edit_of_a_callee_file_recompiles_its_callers(tmp_path):
    pkg = _package(tmp_path)
    assert _run(tmp_path) == 3.0  # compiled and written to the cache
    assert list((pkg / "__pycache__").glob("a.f-*.nbi"))  # an entry exists to go stale
    (pkg / "b.py").write_text(textwrap.dedent(B).format(k="5.0"))
    # exact: 5 * 1 + 1 in floating point; the stale entry would give 3.0
    assert _run(tmp_path) == 6.0


def test_the_project_kernels_carry_the_package_stamp():
    # the plant's and the observer's compiled functions go through the locator,
    # stamped with their packages' sources (observer's with the plant's too)
    plant_dir = os.path.realpath(os.path.dirname(crank_slider.__file__))
    obs_dir = os.path.realpath(os.path.dirname(observer.kernels.__file__))
    assert _numba_cache._PACKAGES[plant_dir] == (plant_dir,)
    assert _numba_cache._PACKAGES[obs_dir] == (obs_dir, plant_dir)
    disp = tree_kernel.tree_pass
    loc = disp._cache._impl._locator
    assert type(loc).__name__ == "PackageStampLocator"
    assert loc.get_source_stamp() == _numba_cache.package_stamp((plant_dir,))
    kern = next(iter(observer.kernels.compiled().values()))
    assert kern._cache._impl._locator.get_source_stamp() == \
        _numba_cache.package_stamp((obs_dir, plant_dir))


def test_the_stamp_sees_every_source_file(tmp_path):
    (tmp_path / "p" / "sub").mkdir(parents=True)
    (tmp_path / "p" / "x.py").write_text("a = 1\n")
    (tmp_path / "p" / "sub" / "y.py").write_text("b = 1\n")
    (tmp_path / "p" / "notes.txt").write_text("not source\n")
    d = (str(tmp_path / "p"),)
    s0 = _numba_cache.package_stamp(d)
    (tmp_path / "p" / "notes.txt").write_text("changed\n")
    assert _numba_cache.package_stamp(d) == s0
    (tmp_path / "p" / "sub" / "y.py").write_text("b = 2\n")
    s1 = _numba_cache.package_stamp(d)
    assert s1 != s0
    (tmp_path / "p" / "sub" / "y.py").rename(tmp_path / "p" / "z.py")  # same bytes, moved
    assert _numba_cache.package_stamp(d) != s1


def test_a_compilation_says_so_once_and_a_cache_load_does_not(tmp_path):
    # numba compiles silently: the first run after an install or an edit must say why it
    # takes minutes (KernelCompileNotice, once per process); a run that loads every
    # function from the disk cache must not
    _package(tmp_path)
    first = _run_process(tmp_path)
    assert first.stderr.count("KernelCompileNotice") == 1, first.stderr
    assert "compiling the numba kernels of pkgx" in first.stderr
    second = _run_process(tmp_path)
    assert float(second.stdout.split()[-1]) == 3.0
    assert "KernelCompileNotice" not in second.stderr, second.stderr


def test_compile_time_is_counted_once_per_compilation_and_per_thread():
    # compile_seconds: the wall time of numba's compilations in the calling thread
    # (simulate's wall-clock budget leaves it out). A fresh function (no disk cache)
    # compiled here adds between 0 and the call's own wall time; calling it again adds
    # nothing; another thread's compilation adds nothing to this thread's count
    import time

    numba = _numba_cache.import_numba()

    @numba.njit
    def h(x):
        s = 0.0
        for i in range(x.size):
            s += x[i] * i
        return s

    x = np.arange(10.0)
    c0, t0 = _numba_cache.compile_seconds(), time.perf_counter()
    h(x)
    spent, wall = _numba_cache.compile_seconds() - c0, time.perf_counter() - t0
    assert 0.0 < spent <= wall, (spent, wall)
    c1 = _numba_cache.compile_seconds()
    h(x)
    assert _numba_cache.compile_seconds() == c1

    import threading

    @numba.njit
    def h2(x):
        return x.sum() * 2.0

    seen = []
    th = threading.Thread(target=lambda: (h2(x), seen.append(_numba_cache.compile_seconds())))
    th.start()
    th.join()
    assert seen and seen[0] > 0.0  # it compiled there
    assert _numba_cache.compile_seconds() == c1  # and not here


def test_the_wall_budget_leaves_compilations_out():
    # PlantODE.wall_over: past the deadline by wall time, not once the time numba spent
    # compiling since start() is taken off (a first run after an install compiles its
    # kernels inside its first steps: minutes on a loaded machine)
    import time

    from crank_slider import CrankSlider, EngineParameters
    from crank_slider.dynamics import Forcing, PlantODE

    plant = CrankSlider(EngineParameters(), elastic=False)
    ode = PlantODE(plant, Forcing(None, 0.0, 0.0, False), max_wall_time=0.05)
    assert not ode.wall_over()  # not started: no budget yet
    ode.start()
    assert not ode.wall_over()
    time.sleep(0.1)
    assert ode.wall_over()
    _numba_cache._compiling()["seconds"] += 0.2  # as if 0.2 s of it had been compiling
    try:
        assert not ode.wall_over()
    finally:
        _numba_cache._compiling()["seconds"] -= 0.2


@pytest.mark.slow
def test_a_first_run_that_compiles_is_not_cut_by_the_wall_budget(tmp_path):
    # a cold numba cache (a fresh machine, or after an edit): simulate compiles the rigid
    # plant's kernels inside its first steps (~1.5 min CPU measured), far beyond a 10 s
    # wall budget for 30 degrees that the run itself meets by ~100x (its compiled steps
    # take ~3 ms). Before compile_seconds the run stopped with status -3 ("max_wall_time")
    code = ("import math, warnings\n"
            "from crank_slider import CrankSlider, EngineParameters, simulate\n"
            "warnings.simplefilter('ignore')\n"
            "from crank_slider import dynamics\n"
            "from crank_slider._numba_cache import compile_seconds\n"
            "started, start = [], dynamics.PlantODE.start\n"
            "def spy(self):\n"
            "    started.append(compile_seconds())\n"
            "    start(self)\n"
            "dynamics.PlantODE.start = spy\n"
            "p = CrankSlider(EngineParameters(), elastic=False)\n"
            "r = simulate(p, (0.0, math.radians(30.0) / 150.0), theta_dot0=150.0,"
            " max_wall_time=10.0)\n"
            "print(r.status, len(started), compile_seconds() - started[0])\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True, timeout=1800)
    status, starts, compiling = (float(v) for v in out.stdout.split()[-3:])
    # it compiled after the budget's clock started, for longer than the budget
    assert starts == 1 and compiling > 10.0, out.stdout
    assert status == 0, out.stdout


def test_a_compilation_under_warnings_as_errors_says_so_on_stderr(tmp_path):
    # a listener must never raise into numba's compilation: with warnings turned into
    # errors (python -W error) the notice goes to stderr and the call returns its value
    _package(tmp_path)
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-W", "error", "-c",
                          "from pkgx.a import f; print(f(1.0))"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout.split()[-1]) == 3.0
    assert "KernelCompileNotice: compiling the numba kernels of pkgx" in out.stderr
