"""Generated bad and good input (hypothesis, seeded): engine files, pressure tables, arguments.

Every example runs in-process under a time limit (hypothesis' deadline). For
each one the outcome must be what the documented ranges say, decided here by
an oracle written from the documentation (RANGES tables, the docstrings),
not by calling the code under test: values inside are accepted, values
outside refused with a one-line error (the toolkit's ParameterError; any
other exception, a traceback, fails the test). Every accepted pressure table
is checked densely to stay, between each pair of adjacent rows, within their
values.

The default suite runs a part of each (about 40 s); the ``slow`` ones (CI)
run at least 300 engine files, 300 pressure tables and 100 argument lists.
"""

from __future__ import annotations

import contextlib
import io
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from crank_slider import EngineParameters, ParameterError
from crank_slider.friction import FRICTION_RANGES
from crank_slider.gas import PRESSURE_RANGE_PA, GasPressureTable
from crank_slider.params import RANGES, ROD_RATIO_RANGE

P0 = EngineParameters.default()
SEED = 20261216
COMMON = dict(suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
              derandomize=False, database=None, print_blob=True)


def _limit(n, deadline_ms):
    return settings(max_examples=n, deadline=deadline_ms, **COMMON)


# ------------------------------------------------------------- engine files
def _value_inside(lo, hi, lo_open=False):
    # log-uniform where the range spans decades and is positive, else uniform
    if lo > 0 and hi / lo > 20:
        base = st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0 ** e)
    else:
        base = st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    return base.filter(lambda v: lo <= v <= hi and not (lo_open and v == lo))


def _value_outside(lo, hi):
    span = hi - lo
    return st.one_of(
        st.floats(hi + 1e-6 * span + 1e-12, hi + 1e6 * span + 1),
        st.floats(lo - 1e6 * span - 1, lo - 1e-6 * span - 1e-12),
        st.just(10 ** 400),                       # a 400-digit integer
        st.just([[0.1]]), st.just("2"), st.just(True), st.just({"a": 1}),
        st.just(float("nan")), st.just(float("inf")),
    )


BAD_MARK = object()


@st.composite
def engine_dicts(draw):
    """A dict of some fields, each inside or outside its range; ``bad`` says which."""
    names = draw(st.lists(st.sampled_from(sorted(RANGES)), min_size=1, max_size=6,
                          unique=True))
    data, bad = {}, False
    for name in names:
        lo, hi, _, lo_open = RANGES[name]
        if draw(st.booleans()):
            data[name] = draw(_value_inside(lo, hi, lo_open))
        else:
            data[name] = draw(_value_outside(lo, hi))
            bad = True
    if draw(st.integers(0, 3)) == 0:
        fname = draw(st.sampled_from(sorted(FRICTION_RANGES)))
        lo, hi, _, lo_open, hi_open = FRICTION_RANGES[fname]
        if fname in ("n_compression_rings", "n_valves"):
            ok = draw(st.booleans())
            v = draw(st.integers(int(lo), int(hi))) if ok else draw(
                st.one_of(st.integers(int(hi) + 1, 10 ** 6), st.integers(-10 ** 6, -1),
                          st.just(2.5), st.just("2")))
        else:
            ok = draw(st.booleans())
            v = draw(_value_inside(lo, hi, lo_open).filter(lambda x: not (hi_open and x == hi))
                     ) if ok else draw(_value_outside(lo, hi))
        data["friction"] = {fname: v}
        bad = bad or not ok
    return data, bad


def _oracle_ok(data) -> bool:
    """Accepted iff every field is in its documented range and the documented rules hold."""
    values = {**{k: v for k, v in P0.to_dict().items() if k != "friction"}}
    for k, v in data.items():
        if k == "friction":
            continue
        if isinstance(v, bool) or not isinstance(v, int | float):
            return False
        try:
            v = float(v)
        except OverflowError:
            return False
        lo, hi, _, lo_open = RANGES[k]
        if not (math.isfinite(v) and lo <= v <= hi) or (lo_open and v == lo):
            return False
        values[k] = v
    for k, v in data.get("friction", {}).items():
        lo, hi, _, lo_open, hi_open = FRICTION_RANGES[k]
        if k in ("n_compression_rings", "n_valves"):
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                return False
            continue
        if isinstance(v, bool) or not isinstance(v, int | float):
            return False
        try:
            v = float(v)
        except OverflowError:
            return False
        if not (math.isfinite(v) and lo <= v <= hi) or (lo_open and v == lo) or (
                hi_open and v == hi):
            return False
    r, l = values["crank_radius"], values["rod_length"]
    return (l > r and ROD_RATIO_RANGE[0] <= r / l <= ROD_RATIO_RANGE[1]
            and 0 <= values["rod_cg_from_big_end"] <= l
            and values["web_width"] >= max(values["pin_diameter"], values["journal_diameter"]))


def _toml_text(data) -> bytes:
    """TOML for the dict; values tomli_w cannot write (nan, huge ints) are spelled by hand."""
    lines = []
    for k, v in data.items():
        if k == "friction":
            continue
        lines.append(f"{k} = {_toml_value(v)}")
    if "friction" in data:
        lines.append("[friction]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in data["friction"].items()]
    return ("\n".join(lines) + "\n").encode()


def _toml_value(v) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    return tomli_w.dumps({"x": v})[4:].strip()


_TMP = Path(tempfile.mkdtemp(prefix="crank-robustness-"))


@pytest.fixture(scope="module", autouse=True)
def _cleanup():
    yield
    shutil.rmtree(_TMP, ignore_errors=True)


def _check_engine_file(data, bad, raw_extra: bytes = b""):
    path = _TMP / "engine.toml"
    path.write_bytes(_toml_text(data) + raw_extra)
    expect = _oracle_ok(data) and not raw_extra
    assert expect == (expect and not bad)  # the generator's own bookkeeping agrees
    try:
        p = EngineParameters.from_toml(path)
    except ParameterError as exc:
        msg = str(exc)
        assert not expect, f"refused a plausible engine {data}: {msg}"
        assert msg.startswith(str(path)) and "\n" not in msg, msg
        return
    assert expect, f"accepted an implausible engine {data}"
    for k, v in data.items():
        if k != "friction":
            assert getattr(p, k) == float(v)


_GARBAGE = st.sampled_from([b"", b"\xff\xfe\x00garbage\n", b"bore = = 1\n",
                            b"x = " + b"[" * 3000 + b"]" * 3000 + b"\n", b"[friction\n",
                            b"bore = 0.086\nbore = 0.09\n"])


@seed(SEED)
@_limit(60, 2000)
@given(engine_dicts(), _GARBAGE)
def test_engine_files_quick(case, garbage):
    data, bad = case
    _check_engine_file(data, bad, garbage)


@pytest.mark.slow
@seed(SEED + 1)
@_limit(320, 2000)
@given(engine_dicts(), _GARBAGE)
def test_engine_files_many(case, garbage):
    data, bad = case
    _check_engine_file(data, bad, garbage)


# ----------------------------------------------------------- pressure tables
@st.composite
def pressure_tables(draw):
    """(angles, pressures in Pa, unit, fault or None) with the fault injected, if any."""
    n = draw(st.integers(8, 90))
    a0 = draw(st.floats(-720, 720))
    step = 720.0 / n
    # +-0.15 of a step keeps the angles increasing and the wrap gap within
    # 1.5 times the largest spacing (the documented rule for an open span)
    jitter = draw(st.lists(st.floats(-0.15, 0.15), min_size=n, max_size=n))
    deg = a0 + step * (np.arange(n) + np.asarray(jitter))
    lo, hi = PRESSURE_RANGE_PA
    shape = draw(st.sampled_from(["random", "step", "smooth"]))
    if shape == "random":
        p = 10 ** np.asarray(draw(st.lists(st.floats(math.log10(lo), math.log10(hi)),
                                           min_size=n, max_size=n)))
    elif shape == "step":
        p = np.where(np.arange(n) % max(2, n // 3) == 0, draw(st.floats(1e6, hi)), 1e5)
    else:
        p = 2e6 + 1.5e6 * np.cos(np.deg2rad(deg) / 2)
    p = np.clip(p, lo, hi)
    fault = draw(st.sampled_from([None, None, None, "low", "high", "nan", "repeat",
                                  "short"]))
    i = draw(st.integers(0, n - 1))
    if fault == "low":
        p[i] = draw(st.sampled_from([0.0, -1e5, lo * 0.5]))
    elif fault == "high":
        p[i] = draw(st.sampled_from([hi * 2, 1e12]))
    elif fault == "nan":
        p[i] = np.nan
    elif fault == "repeat":
        deg[max(i, 1)] = deg[max(i, 1) - 1]
    elif fault == "short":
        deg, p = deg[:7], p[:7]
    unit = draw(st.sampled_from(["bar", "pa"]))
    return deg, p, unit, fault


def _within_rows(table, per_interval=40):
    a = table.crank_angle_deg
    p = table.pressure_pa
    a = np.append(a, a[0] + 720.0)
    p = np.append(p, p[0])
    u = np.linspace(0.0, 1.0, per_interval + 1)
    x = np.deg2rad(a[:-1, None] + u[None, :] * np.diff(a)[:, None])
    v = np.asarray(table(x))
    lo = np.minimum(p[:-1], p[1:])[:, None]
    hi = np.maximum(p[:-1], p[1:])[:, None]
    return float(max(np.max(lo - v), np.max(v - hi)))


def _check_table(deg, p, unit, fault):
    path = _TMP / "p.csv"
    scale = 1e5 if unit == "bar" else 1.0
    rows = [f"crank_angle_deg,pressure_{unit}"] + [f"{float(a)!r},{float(q) / scale!r}"
                                                   for a, q in zip(deg, p, strict=True)]
    path.write_text("\n".join(rows) + "\n")
    try:
        table = GasPressureTable.from_csv(path)
    except ParameterError as exc:
        msg = str(exc)
        assert fault is not None, f"refused a valid table: {msg}"
        assert msg.startswith(str(path)) and "\n" not in msg, msg
        return
    assert fault is None, f"accepted a table with fault {fault}"
    # between each pair of adjacent rows within their values; 1e-9 of the
    # largest row covers rounding (the text round trip is exact: repr)
    assert _within_rows(table) <= 1e-9 * float(np.max(p))


@seed(SEED + 2)
@_limit(80, 2000)
@given(pressure_tables())
def test_pressure_tables_quick(tab):
    _check_table(*tab)


@pytest.mark.slow
@seed(SEED + 3)
@_limit(320, 2000)
@given(pressure_tables())
def test_pressure_tables_many(tab):
    _check_table(*tab)


# ------------------------------------------------------------ argument lists
_OPTION_DOC = {  # (low, high, low excluded), from the --help texts / OPTION_RANGES
    "--rpm": (50.0, 10000.0, False),
    "--load": (-1000.0, 1000.0, False),
    "--cycles": (0.0, 100.0, True),
}


@st.composite
def simulate_args(draw):
    """``simulate --rigid`` argument lists; accepted ones are short (<= 0.02 cycle)."""
    args, ok = ["simulate", "--rigid", "--quiet"], True
    for opt, (lo, hi, lo_open) in _OPTION_DOC.items():
        if not draw(st.booleans()):
            continue
        kind = draw(st.sampled_from(["in", "in", "out", "text"]))
        if kind == "in":
            if opt == "--cycles":
                v = draw(st.floats(1e-3, 0.02))
            else:
                v = draw(st.floats(lo, hi))
            args += [opt, repr(v)]
        elif kind == "out":
            v = draw(st.one_of(st.floats(hi * (1 + 1e-9) + 1e-9, 1e300),
                               st.floats(-1e300, lo - 1e-9 * max(1, abs(lo))),
                               st.just(float("nan")), st.just(float("inf"))))
            if lo_open:
                v = draw(st.sampled_from([v, lo]))
            args += [opt, repr(v)]
            ok = False
        else:
            args += [opt, draw(st.sampled_from(["abc", "", "1,5", "0x10"]))]
            ok = False
    if "--cycles" not in args:
        args += ["--cycles", "0.01"]
    extra = draw(st.sampled_from([None, None, None, "--bogus", "--out-empty", "--no-gas"]))
    if extra == "--bogus":
        args.append("--bogus")
        ok = False
    elif extra == "--out-empty":
        args += ["--out", ""]
        ok = False
    elif extra == "--no-gas":
        args.append("--no-gas")
    return args, ok


@st.composite
def other_args(draw):
    """observe / reproduce / view with a value outside its range: refused before computing."""
    cmd, opt, bad = draw(st.sampled_from([
        ("observe", "--cycles", ["0.5", "21", "nan", "1e9"]),
        ("observe", "--case", ["0", "3", "-1"]),
        ("observe", "--nominal-factor", ["0", "2", "-0.8", "inf"]),
        ("observe", "--bandwidth", ["1", "1e9", "nan"]),
        ("reproduce", "--cycles", ["0", "0.99", "1e9"]),
        ("view", "--rpm", ["0", "1e12", "nan"]),
        ("view", "--revolutions", ["0", "-1", "21", "1e9"]),
        ("view", "--magnification", ["0.5", "1e5", "nan"]),
    ]))
    return [cmd, "--quiet", opt, draw(st.sampled_from(bad))], False


def _run_cli(args, ok):
    from observer import cli

    out = Path(tempfile.mkdtemp(dir=_TMP)) / "out"
    if "--out" not in args:
        args = [*args, "--out", str(out)]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(args)
        except SystemExit as exc:  # argparse
            code = exc.code
    text = err.getvalue().strip()
    if ok:
        # accepted: done (0), or run and failed physically (3: a large load at a low
        # speed can stop or reverse the crank within the run); results written either way
        assert code in (0, 3), (args, text)
        assert (out / "settings.toml").is_file() and (out / "simulation.csv").is_file()
    else:
        assert code == 2, (args, code, text)
        assert len(text.splitlines()) == 1, text  # one line, no traceback
        assert not out.exists()
    # nothing but the results folder: no staging folder, no temp file
    assert [q.name for q in out.parent.iterdir()] == (["out"] if ok else [])


@seed(SEED + 4)
@_limit(25, 20000)
@given(st.one_of(simulate_args(), other_args()))
def test_argument_lists_quick(case):
    _run_cli(*case)


@pytest.mark.slow
@seed(SEED + 5)
@_limit(110, 20000)
@given(st.one_of(simulate_args(), other_args()))
def test_argument_lists_many(case):
    _run_cli(*case)
