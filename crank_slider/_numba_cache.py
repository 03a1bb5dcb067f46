"""numba's disk cache keyed on a whole package's source, not on one file.

numba (0.68) stamps a cached function with the hash of the one file that
defines it. A kernel that calls kernels defined in *other* files (the
compiled DOP853 loop calls the tree kernels, ``full_kernel`` compiles a copy
of ``reduced_kernel.signals_at``, observer's kernels call the plant's gas
interpolation) has their machine code linked into its own cache entry, so
after an edit of a callee's file numba loads the stale entry and runs the
old code. A pip upgrade replaces every file and is safe; a developer editing
a checkout is not.

:func:`import_numba` puts a locator in front of numba's own: for a
function whose file lies under a registered package directory it keeps
numba's choice of cache directory (in-tree ``__pycache__``, user-wide, ...)
but stamps the entry with the hash of every ``.py`` file of the package and
of the packages it depends on (:func:`register_package`; this package
registers itself). Any edit there invalidates every entry of the
package (one recompilation of every kernel after an edit: minutes of CPU for
the full plant's, see README Speed; none otherwise).

That compilation is silent in numba: a first run after an install or an edit
looks hung for minutes. :func:`import_numba` also registers a listener on
numba's ``numba:compile`` event (fired only when a function is compiled, not
when it is loaded from the cache) that warns once per process, with
:class:`KernelCompileNotice`, the first time a function of a registered
package is compiled.
"""

from __future__ import annotations

import hashlib
import os
import sys
import threading
import time
import warnings
from pathlib import Path

__all__ = ["register_package", "import_numba", "package_stamp", "KernelCompileNotice",
           "compile_seconds"]


class KernelCompileNotice(UserWarning):
    """The numba kernels are being compiled (the first run after an install or an
    edit of the package's sources): minutes of CPU once, loaded from the disk cache
    afterwards. Silence it with ``warnings.simplefilter("ignore", KernelCompileNotice)``."""


#: measured on this project's 2-core reference machine (README Speed): the rigid
#: plant's kernels ~1.5 min, the reduced plant's ~0.5 min more, the full lumped
#: plant's ~3 min more, the observer's ~1 min
COMPILE_NOTICE = ("compiling the numba kernels of {pkg} (first run after an install or an "
                  "edit of its sources: 1-6 minutes of CPU, once; later runs load them from "
                  "the disk cache)")

# package directory -> directories whose sources make its stamp
_PACKAGES: dict[str, tuple[str, ...]] = {}


def package_stamp(dirs: tuple[str, ...]) -> str:
    """SHA-256 over the relative paths and bytes of every ``.py`` file under `dirs`.

    Files are re-read on every call (a few milliseconds for this project);
    the locator computes it once per process and package.
    """
    h = hashlib.sha256()
    for d in dirs:
        root = Path(d)
        for path in sorted(root.rglob("*.py")):
            h.update(str(path.relative_to(root.parent)).encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def _owner(py_file: str) -> str | None:
    path = os.path.realpath(py_file)
    for pkg in _PACKAGES:
        if path.startswith(pkg + os.sep):
            return pkg
    return None


def _locator_class():
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    if impl is None or not isinstance(getattr(impl, "_locator_classes", None), list):
        raise AttributeError("numba.core.caching has no CacheImpl._locator_classes")

    class PackageStampLocator(caching._CacheLocator):
        """numba's own locator for the file, with the package's stamp."""

        def __init__(self, inner, stamp):
            self._inner = inner
            self._stamp = stamp

        def ensure_cache_path(self):
            return self._inner.ensure_cache_path()

        def get_cache_path(self):
            return self._inner.get_cache_path()

        def get_source_stamp(self):
            return self._stamp

        def get_disambiguator(self):
            return self._inner.get_disambiguator()

        @classmethod
        def from_function(cls, py_func, py_file):
            pkg = _owner(py_file)
            if pkg is None:
                return None
            for other in impl._locator_classes:
                if other is cls:
                    continue
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    dirs = _PACKAGES[pkg]
                    if dirs not in _STAMPS:  # once per process: numba cannot reload a module anyway
                        _STAMPS[dirs] = package_stamp(dirs)
                    return cls(inner, _STAMPS[dirs])
            return None

    return impl, PackageStampLocator


_INSTALLED: list = []
_STAMPS: dict[tuple[str, ...], str] = {}
_NOTIFIED: set[str] = set()
# wall time of numba's compilations per thread (outermost ones: a callee compiled inside
# its caller's compilation is not counted twice): thread ident -> depth, since, seconds
_COMPILING: dict[int, dict[str, float]] = {}


def _compiling() -> dict[str, float]:
    return _COMPILING.setdefault(threading.get_ident(), {"depth": 0, "since": 0.0,
                                                         "seconds": 0.0})


def compile_seconds() -> float:
    """Wall seconds the calling thread has spent so far in numba compilations (of
    any function, cache misses only), 0 before the first or without numba's event
    API.

    ``simulate``'s wall-clock budget (``max_wall_time``) leaves them out: a first
    run after an install or an edit compiles for minutes, which is not the run's
    time (:meth:`crank_slider.dynamics.PlantODE.wall_over`). Per thread, so that a
    run is not given the time another thread's compilation took.
    """
    c = _compiling()
    if c["depth"] > 0:
        return c["seconds"] + (time.perf_counter() - c["since"])
    return c["seconds"]


def _compile_listener():
    """A numba event listener that times every compilation (:func:`compile_seconds`)
    and warns (KernelCompileNotice) the first time in this process that a function
    under a registered package is compiled."""
    from numba.core import event

    class CompileNotice(event.Listener):
        def on_start(self, ev):
            c = _compiling()
            c["depth"] += 1
            if c["depth"] == 1:
                c["since"] = time.perf_counter()
            func = getattr(ev.data.get("dispatcher"), "py_func", None) if ev.data else None
            code = getattr(func, "__code__", None)
            pkg = _owner(code.co_filename) if code is not None else None
            if pkg is None or _NOTIFIED:
                return
            _NOTIFIED.add(pkg)
            # attributed to the package, not to the line of numba that fires the event;
            # a listener must not raise into numba's compilation (warnings turned into
            # errors, e.g. python -W error): then one line on stderr instead
            msg = COMPILE_NOTICE.format(pkg=os.path.basename(pkg))
            try:
                warnings.warn_explicit(msg, KernelCompileNotice, pkg, 0,
                                       module=os.path.basename(pkg))
            except Warning:
                sys.stderr.write(f"{KernelCompileNotice.__name__}: {msg}\n")

        def on_end(self, ev):
            c = _compiling()
            c["depth"] = max(0, c["depth"] - 1)
            if c["depth"] == 0:
                c["seconds"] += time.perf_counter() - c["since"]

    return event, CompileNotice()


def register_package(package_dir: str | os.PathLike, *depends_on: str | os.PathLike) -> None:
    """Stamp numba cache entries of functions defined under `package_dir` with
    the sources of `package_dir` and of `depends_on` (directories).

    Only records the directories (numba is not imported): the locator is put
    in numba's list by :func:`import_numba`, which every compiling module of
    this project calls instead of ``import numba``.
    """
    pkg = os.path.realpath(package_dir)
    _PACKAGES[pkg] = (pkg, *(os.path.realpath(d) for d in depends_on))


def import_numba():
    """``import numba`` with the package-stamp locator in front of numba's own.

    Raises ImportError when numba is not importable. When numba's caching
    internals are not the ones this was written for (0.5x-0.68:
    ``CacheImpl._locator_classes`` or ``_CacheImpl._locator_classes``), the
    module is returned unchanged and numba's per-file stamp applies, as before.
    """
    import numba

    if not _INSTALLED:
        # the compile listener (notice, compile_seconds) does not depend on the locator
        try:
            ev, listener = _compile_listener()
            ev.register("numba:compile", listener)
        except (ImportError, AttributeError):  # numba without its event API: no notice
            pass
        try:
            impl, cls = _locator_class()
        except (ImportError, AttributeError):
            _INSTALLED.append(None)
            return numba
        _INSTALLED.append((impl, cls))
        impl._locator_classes.insert(0, cls)
    return numba


# this package's own functions: its kernels call each other across files
register_package(Path(__file__).resolve().parent)
