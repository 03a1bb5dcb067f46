"""Compile plain-Python float functions with numba, keeping one definition of each.

The plant's formulas (friction terms, the gas table's interpolation, the load
laws) are plain Python functions that the numpy/scalar paths call as they
are. :func:`compile_functions` re-creates each from its own code object with
a copy of its module's globals in which the names of the other compiled
functions (and any ``overrides``) stand for their compiled versions, and
hands that to ``numba.njit``: the source is the same, only the names it
calls change. This is the technique of ``observer.kernels.compiled``, kept
on the plant side because ``crank_slider`` never imports ``observer``.
"""

from __future__ import annotations

import types
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["compile_functions", "compile_copy", "without_refcounts"]


def compile_functions(functions: Iterable[Callable], *, overrides: dict[str, Any] | None = None,
                      inline: Iterable[str] = (),
                      options: dict[str, Any] | None = None,
                      function_options: dict[str, dict[str, Any]] | None = None
                      ) -> dict[str, Any] | None:
    """Compile `functions` with numba so that they call each other compiled.

    Parameters
    ----------
    functions : iterable of functions
        Plain Python functions (numba's nopython subset); names must be unique.
    overrides : dict, optional
        Global names to replace in every compiled function's scope (e.g. a
        search routine whose Python version uses ``bisect``), by value:
        numba-callable objects (compiled functions, math functions, modules).
    inline : iterable of str
        Names compiled with ``inline="always"`` (small helpers).
    options : dict, optional
        More ``numba.njit`` options for every function (e.g. ``fastmath``,
        ``error_model``).
    function_options : dict, optional
        Per function name, options that replace those of `options` for that
        function (e.g. ``fastmath`` without ``reassoc`` for a triangular solve,
        whose short reductions of varying length numba vectorises into slower
        code: radau_kernel's ``lu_solve``).

    Returns
    -------
    dict or None
        Compiled dispatchers by name (``cache=True``: compiled once per
        machine and signature, loaded from disk afterwards), or None when numba
        cannot be imported.
    """
    try:
        from ._numba_cache import import_numba

        numba = import_numba()
    except ImportError:
        return None
    functions = list(functions)
    names = [f.__name__ for f in functions]
    if len(set(names)) != len(names):
        raise ValueError(f"function names must be unique, got {names}")
    inline = set(inline)
    function_options = dict(function_options or {})
    unknown = sorted(set(function_options) - set(names))
    if unknown:
        raise ValueError(f"function_options names functions not compiled here: {unknown}")
    compiled: dict[str, Any] = {}
    scopes = []
    for f in functions:
        scope = dict(f.__globals__)
        g = types.FunctionType(f.__code__, scope, f.__name__, f.__defaults__, f.__closure__)
        g.__module__, g.__qualname__, g.__doc__ = f.__module__, f.__qualname__, f.__doc__
        opts = {**(options or {}), **function_options.get(f.__name__, {})}
        if f.__name__ in inline:
            opts["inline"] = "always"
        compiled[f.__name__] = numba.njit(cache=True, nogil=True, **opts)(g)
        scopes.append(scope)
    # numba resolves globals when it first compiles, so filling the scopes now
    # makes every call between these functions a call of the compiled version
    for scope in scopes:
        scope.update(compiled)
        if overrides:
            scope.update(overrides)
    return compiled


def without_refcounts() -> dict[str, Any]:
    """``numba.njit`` options that compile a function without numba's runtime (NRT):
    no reference counting of the arrays it touches, and so no array it could
    allocate (``np.empty`` and the like do not compile there; a slice or a row of an
    argument still does).

    Why: every array inside a tuple argument (``TreeArrays``, ``TreeWork``: 30-40
    arrays each) is reference-counted with an atomic increment and decrement on each
    call and each inlined call. In the floating form's right-hand side those atomics
    took ~29 % of the loop's samples (perf), and compiling it without them made the
    RK4 loop 1.35x faster (in one process, against the same source with them;
    results equal to 3e-12 of the state: fast-math's operation order).

    Two rules keep the counts balanced across the boundary between such a function
    and the counted code around it (numba returns an array as a new reference):

    * it returns no array (its counted caller would release a reference it never
      got: the memory freed under its owner; a full-plant run crashed in malloc
      before ``tree_kernel.nle_joint`` stopped returning ``out``);
    * it calls no counted function that returns an array (it would never release
      that reference: the array leaks; ``force_kernels.applied_scalars_into`` is
      ``applied_scalars`` without the return for that reason).

    Inlined calls (``inline="always"``) have no boundary. ``tests/test_refcounts.py``
    checks that numba's runtime frees as many arrays as it allocates over runs of
    the kernels compiled so.

    ``_nrt`` is numba's own target option (numba.core.options.DefaultOptions; its
    tests and its maintainers' refcount benchmarks use it). Where a numba release
    does not have it, the options are empty and the functions compile with the
    runtime, as before: slower, the same results.
    """
    try:
        from numba.core.options import DefaultOptions
    except ImportError:  # pragma: no cover - numba layout changed
        return {}
    return {"_nrt": False} if hasattr(DefaultOptions, "_nrt") else {}


def compile_copy(f: Callable, overrides: dict[str, Any], suffix: str, numba=None,
                 options: dict[str, Any] | None = None):
    """``f`` in a copy of its globals where ``overrides`` stand for the names it calls,
    under a qualified name of its own (``f``'s + ``suffix``), compiled with numba when
    ``numba`` is given (``cache=True``, ``nogil``, ``options``), else plain Python.

    The name matters: numba's disk cache keys on the qualified name and the code, not
    on the options, so a copy compiled differently (other callees, other options)
    must not share the original's name or it would load the original's machine code.
    Used for one function compiled again against other callees (the floating form's
    copies of the RK4 loop and the tree kernels, the full plant's signal row), where
    :func:`compile_functions` compiles a set of functions under their own names.
    """
    scope = dict(f.__globals__)
    scope.update(overrides)
    g = types.FunctionType(f.__code__, scope, f.__name__ + suffix, f.__defaults__,
                           f.__closure__)
    g.__module__, g.__qualname__, g.__doc__ = f.__module__, f.__qualname__ + suffix, f.__doc__
    if numba is None:
        return g
    return numba.njit(cache=True, nogil=True, **(options or {}))(g)
