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
