"""Bench records and the one CSV layout they are read from and written to.

A *bench record* is what an indicating system on a test bench records: a time
column, the gear-end encoder angle, the absolute cylinder pressure and,
optionally, the flywheel-end encoder, a twist transducer and the load torque.
A *truth record* is what only a simulation knows, on the same rows: the rigid
crank motion, the plant's friction torque and the true pressure and load.
Both are defined here, on the plant side, so that the acquisition model
(:mod:`crank_slider.acquisition`) and the estimation side (``observer``) share
one definition without breaking the one-way rule.

CSV layout (bench and truth files alike)
----------------------------------------
- UTF-8 text (a byte-order mark is tolerated), comma separated. The header is
  the first line, one ``name [unit]`` cell per column; there are no other
  metadata lines (settings go to a separate ``settings.toml``, see
  :func:`write_bench_pair`).
- One row per sample, in time order; the time step may vary (rows on encoder
  edges). Every cell holds a finite decimal number: no holes, no text, no
  NaN or inf, no blank lines between rows (blank lines at the very end are
  ignored).
- Bench columns (:data:`COLUMNS`; any order):

  ==========  ==========================================  ================  ========
  name        meaning                                     units accepted    required
  ==========  ==========================================  ================  ========
  t           time                                        s, ms             yes
  y1          gear-end encoder, cumulative, 0 at          rad, deg          yes
              gas-exchange TDC
  y2          flywheel-end encoder, cumulative            rad, deg          no
  y3          twist: gear-end angle minus journal-1 angle rad, deg, urad    no
  p_cyl       ABSOLUTE cylinder pressure                  bar, Pa, kPa, MPa yes
  T_load      load torque, positive resisting rotation    N m, Nm, kN m     no
  ==========  ==========================================  ================  ========

  ``[ms]`` is accepted for time because counter-based indicating systems
  often export milliseconds; microseconds are not (a 32-bit export in us
  wraps after 72 minutes and is easily mistaken for ms).
- Column names are case-sensitive (``T_load``, not ``t_load``). A column
  that is not in the layout is refused by default (a misspelt ``y_2``
  would otherwise vanish silently); ``from_csv(..., ignore_unknown=True)``
  drops such columns with a :class:`UserWarning` instead.
- Files are written with the units of the table's first entry (s, rad, bar,
  N m) and ``repr`` floats (17 significant digits at most, exact round trip
  of every printed value).

Checks on a bench record (from a file or built in code), each a
:class:`RecordError` naming the line (or row) and the column:
time strictly increasing (no repeated time); y1 and y2 cumulative (no
drop of more than 180 deg between rows: not wrapped at 360 deg); y1 spanning
at least 720 deg (one engine cycle); mean speed between 50 and 10000 rpm;
0 < p_cyl < 500 bar absolute (a gauge pressure is refused where it is
negative); |T_load| < 1e4 N m; |y3| < 0.1 rad.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import tempfile
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ._io import atomic_write_text
from .errors import ParameterError

__all__ = ["RecordError", "ColumnSpec", "COLUMNS", "TRUTH_COLUMNS", "BenchRecord",
           "TruthRecord", "write_bench_pair", "PLAUSIBLE"]

PA_PER_BAR = 1e5
DEG = math.pi / 180.0
CYCLE_RAD = 4.0 * math.pi
RPM = math.pi / 30.0  # rad/s per rpm


class RecordError(ParameterError):
    """A record or a record file is bad.

    The message is one line: ``"<file>: line N, column 'y1 [rad]': <what>
    (<allowed>)"`` (``row N`` for a record built in code, where N counts
    from 0).
    """


class ColumnSpec(NamedTuple):
    """One column of the layout: ``(si_unit, units, required)``.

    ``units`` maps each accepted unit to its factor to SI (value_SI = value
    * factor); its first entry is the unit files are written in.
    """

    si_unit: str
    units: Mapping[str, float]
    required: bool


_ANGLE_UNITS = {"rad": 1.0, "deg": DEG}
COLUMNS: dict[str, ColumnSpec] = {
    "t": ColumnSpec("s", {"s": 1.0, "ms": 1e-3}, True),
    "y1": ColumnSpec("rad", dict(_ANGLE_UNITS), True),
    "y2": ColumnSpec("rad", dict(_ANGLE_UNITS), False),
    "y3": ColumnSpec("rad", {**_ANGLE_UNITS, "urad": 1e-6}, False),
    "p_cyl": ColumnSpec("Pa", {"bar": PA_PER_BAR, "Pa": 1.0, "kPa": 1e3, "MPa": 1e6}, True),
    "T_load": ColumnSpec("N m", {"N m": 1.0, "Nm": 1.0, "kN m": 1e3}, False),
}
"""The bench CSV layout: column name -> :class:`ColumnSpec` (SI unit, accepted
units with their factors to SI, required?)."""

_RATE = {"rad/s": 1.0, "deg/s": DEG}
_ACC = {"rad/s^2": 1.0, "deg/s^2": DEG}
_TORQUE = {"N m": 1.0, "Nm": 1.0}
TRUTH_COLUMNS: dict[str, ColumnSpec] = {
    "t": COLUMNS["t"],
    "theta": ColumnSpec("rad", dict(_ANGLE_UNITS), True),
    "theta_dot": ColumnSpec("rad/s", _RATE, True),
    "theta_ddot": ColumnSpec("rad/s^2", _ACC, True),
    "T_f": ColumnSpec("N m", _TORQUE, True),
    "p_cyl": COLUMNS["p_cyl"],
    "T_load": COLUMNS["T_load"]._replace(required=True),
    "q1": ColumnSpec("rad", dict(_ANGLE_UNITS), False),
    "q2": ColumnSpec("rad", dict(_ANGLE_UNITS), False),
    "q3": ColumnSpec("rad", dict(_ANGLE_UNITS), False),
}
"""The truth CSV layout (same rules as :data:`COLUMNS`); any further column
``name [unit]`` goes to :attr:`TruthRecord.extra`."""

# units an extra truth column may carry (factor to SI); "1" = dimensionless
_GENERIC_UNITS = {"s": 1.0, "rad": 1.0, "deg": DEG, "rad/s": 1.0, "rad/s^2": 1.0,
                  "N m": 1.0, "N": 1.0, "Pa": 1.0, "bar": PA_PER_BAR, "J": 1.0, "m": 1.0,
                  "m/s": 1.0, "1": 1.0}

PLAUSIBLE = {
    "p_cyl": (0.0, 500.0 * PA_PER_BAR),     # Pa, absolute, exclusive bounds
    "T_load": 1.0e4,                        # N m, |T_load| below this
    "y3": 0.1,                              # rad, |twist| below this
    "speed_rpm": (50.0, 10000.0),           # mean speed over the record
    "span": CYCLE_RAD,                      # rad of y1 at least (one engine cycle)
}
"""Plausible ranges a bench record must lie in (SI units, speed in rpm)."""

# a span this much short of 720 deg still counts as one cycle (float rounding
# of k * row spacing; far below any encoder's resolution)
_SPAN_TOL = 1e-9
_HEADER_CELL = re.compile(r"^(?P<name>[^\[\]]*?)\s*\[(?P<unit>[^\[\]]*)\]$")
_BENCH_ATTRS = {"t": "t", "y1": "y1", "y2": "y2", "y3": "y3", "p_cyl": "p_cyl",
                "T_load": "t_load"}
_OPTIONAL = ("y2", "y3", "t_load")


# --------------------------------------------------------------------------- helpers
def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]"


def _fmt(x: float) -> str:
    return f"{x:.6g}"


class _Where:
    """Builds the "<file>: line N, column 'c [u]'" prefix of messages.

    ``line_of(i)`` maps a row index to its text (``line 7`` in a file, ``row
    5`` for a record built in code); ``labels`` maps a column name to its
    label as the user wrote it and ``factors`` to the factor to SI of the
    user's unit (values in messages are quoted in that unit).
    """

    def __init__(self, source: str, line_of: Callable[[int], str],
                 labels: Mapping[str, str], factors: Mapping[str, float]):
        self.source = source
        self.line_of = line_of
        self.labels = labels
        self.factors = factors

    def __call__(self, i: int | None, name: str | None) -> str:
        s = self.source
        if i is not None:
            s += f": {self.line_of(i)}"
        if name is not None:
            s += (", " if i is not None else ": ") + f"column '{self.labels[name]}'"
        return s

    def value(self, name: str, si: float) -> str:
        """A value quoted in the user's unit of column ``name``."""
        unit = self.labels[name].rsplit("[", 1)[-1].rstrip("]")
        return f"{_fmt(si / self.factors[name])} {unit}"


def _as_array(name: str, value, source: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise RecordError(f"{source}: {name} must be an array of numbers") from None
    a.setflags(write=False)
    return a


def _check_rows(columns: Mapping[str, np.ndarray], where: _Where) -> None:
    """Shape, finiteness and strictly increasing time (bench and truth alike)."""
    t = columns["t"]
    n = t.size
    for name, a in columns.items():
        if a.ndim != 1:
            raise RecordError(f"{where(None, name)}: must be 1-D, got shape {a.shape} "
                              "(one value per row)")
        if a.size != n:
            raise RecordError(f"{where(None, name)}: {a.size} values, but t has {n} "
                              "(one value per row)")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            i = int(bad[0])
            raise RecordError(f"{where(i, name)}: {a[i]!r} is not finite "
                              "(finite numbers only: no NaN or inf)")
    if n < 2:
        raise RecordError(f"{where(None, 't')}: {n} row(s) (a record needs at least 2 rows "
                          "and one engine cycle)")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "repeated time" if t[i] == t[i - 1] else "time goes back"
        raise RecordError(f"{where(i, 't')}: {what}: {where.value('t', t[i])} after "
                          f"{where.value('t', t[i - 1])} on the previous row (time must "
                          "increase strictly)")


def _check_bench(columns: Mapping[str, np.ndarray], where: _Where) -> None:
    """Every check of a bench record; ``columns`` holds SI arrays by CSV name."""
    _check_rows(columns, where)
    t, y1 = columns["t"], columns["y1"]
    n = t.size
    for name in ("y1", "y2"):
        if name not in columns:
            continue
        d = np.diff(columns[name])
        bad = np.flatnonzero(d < -math.pi)
        if bad.size:
            i = int(bad[0]) + 1
            raise RecordError(
                f"{where(i, name)}: angle drops by {_fmt(-d[i - 1] / DEG)} deg from the "
                "previous row (a cumulative angle is expected, not one wrapped at 360 deg, "
                "and the engine must turn forward)")
    p = columns["p_cyl"]
    lo, hi = PLAUSIBLE["p_cyl"]
    bad = np.flatnonzero(~((p > lo) & (p < hi)))
    if bad.size:
        i = int(bad[0])
        raise RecordError(
            f"{where(i, 'p_cyl')}: {where.value('p_cyl', p[i])} ({_fmt(p[i] / PA_PER_BAR)} bar) "
            f"outside the plausible 0 < p_cyl < {_fmt(hi / PA_PER_BAR)} bar (absolute "
            "pressure: add the ambient pressure to a gauge reading)")
    if "T_load" in columns:
        tl = columns["T_load"]
        bad = np.flatnonzero(~(np.abs(tl) < PLAUSIBLE["T_load"]))
        if bad.size:
            i = int(bad[0])
            raise RecordError(f"{where(i, 'T_load')}: {where.value('T_load', tl[i])} outside "
                              f"the plausible |T_load| < {_fmt(PLAUSIBLE['T_load'])} N m")
    if "y3" in columns:
        y3 = columns["y3"]
        bad = np.flatnonzero(~(np.abs(y3) < PLAUSIBLE["y3"]))
        if bad.size:
            i = int(bad[0])
            raise RecordError(f"{where(i, 'y3')}: twist {where.value('y3', y3[i])} outside the "
                              f"plausible |y3| < {PLAUSIBLE['y3']} rad (5.7 deg)")
    span = float(y1[-1] - y1[0])
    if span < PLAUSIBLE["span"] * (1.0 - _SPAN_TOL):
        raise RecordError(
            f"{where(n - 1, 'y1')}: the record spans {_fmt(span / DEG)} deg of crank angle "
            "(at least 720 deg, one engine cycle, is needed)")
    rpm = span / float(t[-1] - t[0]) / RPM
    lo, hi = PLAUSIBLE["speed_rpm"]
    if not lo <= rpm <= hi:
        raise RecordError(f"{where(n - 1, 'y1')}: mean speed {_fmt(rpm)} rpm outside the "
                          f"plausible {_fmt(lo)} .. {_fmt(hi)} rpm")


def _in_code_where(source: str, columns: Mapping[str, np.ndarray],
                   layout: Mapping[str, ColumnSpec]) -> _Where:
    labels = {}
    for name in columns:
        spec = layout.get(name)
        labels[name] = _label(name, spec.si_unit if spec else _si_unit_of(name))
    return _Where(source, lambda i: f"row {i}", labels, dict.fromkeys(columns, 1.0))


# units of the acquisition model's own truth extras
_EXTRA_UNITS = {"t_edge": "s", "y1_line": "rad"}


def _si_unit_of(name: str) -> str:
    """SI unit of an extra truth column: the simulation's signal unit, else "1"."""
    from .simulate import signal_unit

    if name in _EXTRA_UNITS:
        return _EXTRA_UNITS[name]
    try:
        return signal_unit(name) or "1"
    except KeyError:
        return "1"


# ----------------------------------------------------------------------- CSV reading
def _read_csv(path, layout: Mapping[str, ColumnSpec], *, kind: str,
              ignore_unknown: bool = False, allow_extra: bool = False
              ) -> tuple[dict[str, np.ndarray], _Where]:
    """Parse a record CSV into SI arrays by column name (strict; see the module)."""
    name = os.fspath(path)
    try:
        raw = Path(name).read_bytes()
    except OSError as exc:
        raise RecordError(f"{name}: cannot read the file: {exc.strerror or exc}") from None
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        start = raw.rfind(b"\n", 0, exc.start) + 1
        col = raw.count(b",", start, exc.start) + 1
        label = str(col)
        if line > 1:  # name the column by its header cell when that line is readable
            try:
                cells = raw[:raw.index(b"\n")].decode("utf-8").strip().split(",")
                label = f"'{cells[col - 1].strip()}'"
            except (UnicodeDecodeError, IndexError, ValueError):
                pass
        raise RecordError(f"{name}: line {line}, column {label}: byte 0x{raw[exc.start]:02x} "
                          "is not UTF-8 text (save the file as UTF-8 or plain ASCII)") from None
    rows = list(csv.reader(io.StringIO(text, newline="")))
    # physical line of each row (a reader skips nothing here: no quoted newlines expected)
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
    required = [k for k, s in layout.items() if s.required]
    example = ",".join(_label(k, next(iter(layout[k].units))) for k in required)
    if not rows:
        raise RecordError(f"{name}: line 1: empty file (expected a header line such as "
                          f"'{example}')")
    header = [c.strip() for c in rows[0]]
    if len(header) == 1 and any(s in header[0] for s in (";", "\t")):
        raise RecordError(f"{name}: line 1: one column only; columns must be separated by "
                          f"commas (such as '{example}')")
    names: list[str | None] = []
    labels: dict[str, str] = {}
    factors: dict[str, float] = {}
    seen: dict[str, int] = {}
    for j, cell in enumerate(header, start=1):
        m = _HEADER_CELL.match(cell)
        shown = cell if cell else f"(empty, column {j})"
        if not cell:
            raise RecordError(f"{name}: line 1, column {j}: empty header cell (each column "
                              "needs 'name [unit]')")
        col_name = m.group("name").strip() if m else cell.strip()
        spec = layout.get(col_name)
        if spec is None and not allow_extra:
            near = [k for k in layout if k.lower() == col_name.lower()]
            hint = f"; did you mean '{near[0]}'?" if near else ""
            if ignore_unknown:
                warnings.warn(f"{name}: line 1, column '{shown}': unknown column ignored "
                              f"(known: {', '.join(layout)}){hint}", UserWarning, stacklevel=3)
                names.append(None)
                continue
            raise RecordError(f"{name}: line 1, column '{shown}': unknown column name "
                              f"'{col_name}' (known: {', '.join(layout)}){hint}")
        units = spec.units if spec is not None else _GENERIC_UNITS
        if m is None:
            raise RecordError(f"{name}: line 1, column '{shown}': missing unit (write "
                              f"'{_label(col_name, next(iter(units)))}'; units accepted: "
                              f"{', '.join(units)})")
        unit = m.group("unit").strip()
        if not col_name:
            raise RecordError(f"{name}: line 1, column '{shown}': missing column name before "
                              "the unit")
        if unit not in units:
            raise RecordError(f"{name}: line 1, column '{shown}': unknown unit '{unit}' "
                              f"(units accepted for {col_name}: {', '.join(units)})")
        if col_name in seen:
            raise RecordError(f"{name}: line 1, column '{shown}': duplicate column "
                              f"'{col_name}' (already column {seen[col_name]}, "
                              f"'{labels[col_name]}')")
        seen[col_name] = j
        names.append(col_name)
        labels[col_name] = _label(col_name, unit)
        factors[col_name] = units[unit]
    for k in required:
        if k not in seen:
            raise RecordError(f"{name}: line 1, column '{k}': missing required column "
                              f"'{_label(k, next(iter(layout[k].units)))}' (a {kind} file "
                              f"needs {', '.join(required)})")
    data_rows = rows[1:]
    if not data_rows:
        raise RecordError(f"{name}: line 2: no data rows after the header")
    width = len(header)
    for i, row in enumerate(data_rows):
        lineno = i + 2
        if len(row) == width:
            continue
        if not any(c.strip() for c in row):
            raise RecordError(f"{name}: line {lineno}: empty line inside the data (a hole; "
                              "rows must be contiguous)")
        if len(row) < width:
            k = names[len(row)]
            col = f"'{labels[k]}'" if k else f"{len(row) + 1}"
            raise RecordError(f"{name}: line {lineno}, column {col}: missing cell (the row has "
                              f"{len(row)} cells, the header {width})")
        raise RecordError(f"{name}: line {lineno}, column {width + 1}: extra cell "
                          f"'{row[width].strip()}' (the header has {width} columns)")
    where = _Where(name, lambda i: f"line {i + 2}", labels, factors)
    try:
        table = np.array(data_rows, dtype=float)
    except ValueError:
        table = None
    if table is None or table.shape != (len(data_rows), width):
        for i, row in enumerate(data_rows):
            for j, cell in enumerate(row):
                k = names[j]
                if k is None:
                    continue
                s = cell.strip()
                if not s:
                    raise RecordError(f"{where(i, k)}: empty cell (a hole; every cell needs "
                                      "a number)")
                try:
                    float(s)
                except ValueError:
                    raise RecordError(f"{where(i, k)}: not a number: '{s[:40]}' (a decimal "
                                      "number such as 1.25e-3)") from None
        # only ignored columns held text: parse the kept ones
        keep = [j for j, k in enumerate(names) if k is not None]
        table = np.full((len(data_rows), width), np.nan)
        for i, row in enumerate(data_rows):
            for j in keep:
                table[i, j] = float(row[j])
    columns = {}
    for j, k in enumerate(names):
        if k is None:
            continue
        col = table[:, j]
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            i = int(bad[0])
            raise RecordError(f"{where(i, k)}: '{data_rows[i][j].strip()}' is not finite "
                              "(finite numbers only: no NaN or inf)")
        columns[k] = col * factors[k]
    return columns, where


# ----------------------------------------------------------------------- CSV writing
def _csv_text(columns: Mapping[str, np.ndarray], units: Mapping[str, tuple[str, float]]) -> str:
    """Header ``name [unit]`` and repr-exact rows; ``units``: name -> (unit, factor to SI)."""
    names = list(columns)
    out = [",".join(_label(k, units[k][0]) for k in names)]
    cols = [np.asarray(columns[k], dtype=float) / units[k][1] for k in names]
    for row in zip(*cols, strict=True):
        out.append(",".join(repr(float(x)) for x in row))
    return "\n".join(out) + "\n"


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`crank_slider._io.atomic_write_text`),
    creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)


def _write_units(layout: Mapping[str, ColumnSpec], names) -> dict[str, tuple[str, float]]:
    out = {}
    for k in names:
        spec = layout.get(k)
        if spec is not None:
            unit = next(iter(spec.units))
            out[k] = (unit, spec.units[unit])
        else:
            out[k] = (_si_unit_of(k), 1.0)
    return out


# --------------------------------------------------------------------------- records
@dataclass(frozen=True, eq=False)
class BenchRecord:
    """What a test bench records: sampled sensor streams on one time axis.

    Built in code or by :meth:`from_csv`; every check of the layout (see the
    module docstring) runs on construction, so a record that exists is
    usable. Arrays are stored as read-only float copies.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Row times in s, strictly increasing; the step may vary.
    y1 : ndarray, shape (n,)
        Gear-end encoder angle in rad, cumulative, 0 at gas-exchange TDC
        (firing TDC at 2 pi).
    p_cyl : ndarray, shape (n,)
        ABSOLUTE cylinder pressure in Pa.
    y2 : ndarray, shape (n,), optional
        Flywheel-end encoder angle in rad, cumulative.
    y3 : ndarray, shape (n,), optional
        Twist in rad: gear-end angle minus journal-1 angle (the plant's y3).
    t_load : ndarray, shape (n,), optional
        Load torque in N m, positive resisting rotation (as in ``simulate``).
    source : str
        File name or a description, used in messages.
    """

    t: np.ndarray
    y1: np.ndarray
    p_cyl: np.ndarray
    y2: np.ndarray | None = None
    y3: np.ndarray | None = None
    t_load: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        src = self.source or "BenchRecord"
        for attr in ("t", "y1", "p_cyl") + _OPTIONAL:
            val = getattr(self, attr)
            if val is not None:
                object.__setattr__(self, attr, _as_array(attr, val, src))
        cols = self._columns()
        _check_bench(cols, _in_code_where(src, cols, COLUMNS))

    def _columns(self) -> dict[str, np.ndarray]:
        """SI arrays by CSV column name, in the layout's order (present ones only)."""
        return {k: getattr(self, a) for k, a in _BENCH_ATTRS.items()
                if getattr(self, a) is not None}

    def __len__(self) -> int:
        return int(self.t.size)

    def has(self, name: str) -> bool:
        """Whether the optional channel ``name`` ("y2", "y3" or "t_load"; "T_load"
        is accepted too) was recorded."""
        attr = _BENCH_ATTRS.get(name, name)
        if attr not in _OPTIONAL + ("t", "y1", "p_cyl"):
            raise KeyError(f"unknown channel {name!r}; channels: t, y1, p_cyl, y2, y3, t_load")
        return getattr(self, attr) is not None

    @property
    def mean_speed(self) -> float:
        """Mean crank speed over the record in rad/s (from y1)."""
        return float((self.y1[-1] - self.y1[0]) / (self.t[-1] - self.t[0]))

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write the record as CSV (layout in the module docstring), atomically.

        Units written: s, rad, bar, N m; floats as ``repr`` (exact round trip
        of the printed decimal; the Pa -> bar division may cost 1 ulp).
        """
        cols = self._columns()
        _atomic_write(Path(path), _csv_text(cols, _write_units(COLUMNS, cols)))

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str], *, ignore_unknown: bool = False
                 ) -> BenchRecord:
        """Read a bench CSV, strictly (every problem is a one-line :class:`RecordError`
        naming the file, the line and the column).

        Parameters
        ----------
        path : str or path-like
        ignore_unknown : bool
            Drop columns not in :data:`COLUMNS` with a warning instead of refusing
            the file.
        """
        cols, where = _read_csv(path, COLUMNS, kind="bench", ignore_unknown=ignore_unknown)
        _check_bench(cols, where)
        kwargs = {_BENCH_ATTRS[k]: v for k, v in cols.items()}
        return cls(**kwargs, source=os.fspath(path))

    def to_pandas(self):
        """A DataFrame indexed by ``t`` (s) with columns y1, y2, y3, p_cyl, T_load
        (those present; SI units: rad, Pa, N m)."""
        import pandas as pd

        cols = self._columns()
        t = cols.pop("t")
        return pd.DataFrame(cols, index=pd.Index(t, name="t"))


@dataclass(frozen=True, eq=False)
class TruthRecord:
    """What only a simulation knows, on a bench record's rows (at its recorded times).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Row times in s (the bench record's own, strictly increasing).
    theta, theta_dot, theta_ddot : ndarray, shape (n,)
        Rigid crank motion of the plant in rad, rad/s, rad/s^2 (the
        mass-weighted mean rotation of the elastic crankshaft).
    T_f : ndarray, shape (n,)
        The plant's friction torque on the crank rotation in N m, negative
        while friction resists forward rotation.
    p_cyl : ndarray, shape (n,)
        The TRUE absolute cylinder pressure in Pa (what the plant used).
    t_load : ndarray, shape (n,)
        The TRUE load torque in N m, positive resisting rotation.
    q : ndarray, shape (n, 3), optional
        Modal coordinates q1..q3 in rad.
    extra : dict of str -> ndarray, shape (n,)
        More columns by name, SI units (written with the unit
        :func:`crank_slider.simulate.signal_unit` gives, "1" if none).
    source : str
        File name or a description, used in messages.
    """

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    T_f: np.ndarray
    p_cyl: np.ndarray
    t_load: np.ndarray
    q: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    source: str = ""

    _ATTRS = {"t": "t", "theta": "theta", "theta_dot": "theta_dot", "theta_ddot": "theta_ddot",
              "T_f": "T_f", "p_cyl": "p_cyl", "T_load": "t_load"}

    def __post_init__(self) -> None:
        src = self.source or "TruthRecord"
        for attr in self._ATTRS.values():
            object.__setattr__(self, attr, _as_array(attr, getattr(self, attr), src))
        if self.q is not None:
            q = _as_array("q", self.q, src)
            if q.ndim != 2 or q.shape[1] != 3:
                raise RecordError(f"{src}: q must have shape (n, 3) (q1..q3), got {q.shape}")
            object.__setattr__(self, "q", q)
        extra = {}
        for k, v in dict(self.extra).items():
            if k in TRUTH_COLUMNS:
                raise RecordError(f"{src}: extra column {k!r} clashes with a truth field")
            extra[str(k)] = _as_array(k, v, src)
        object.__setattr__(self, "extra", extra)
        cols = self._columns()
        _check_rows(cols, _in_code_where(src, cols, TRUTH_COLUMNS))

    def _columns(self) -> dict[str, np.ndarray]:
        cols = {k: getattr(self, a) for k, a in self._ATTRS.items()}
        if self.q is not None:
            for i in range(3):
                cols[f"q{i + 1}"] = self.q[:, i]
        cols.update(self.extra)
        return cols

    def __len__(self) -> int:
        return int(self.t.size)

    def with_extra(self, **columns: np.ndarray) -> TruthRecord:
        """A copy with more (or replaced) extra columns, e.g. ``T_fa``."""
        import dataclasses

        return dataclasses.replace(self, extra={**self.extra, **columns})

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write as CSV (the layout of :data:`TRUTH_COLUMNS`, then the extras), atomically."""
        cols = self._columns()
        _atomic_write(Path(path), _csv_text(cols, _write_units(TRUTH_COLUMNS, cols)))

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str]) -> TruthRecord:
        """Read a truth CSV, strictly (as :meth:`BenchRecord.from_csv`; columns not in
        :data:`TRUTH_COLUMNS` go to ``extra``)."""
        cols, where = _read_csv(path, TRUTH_COLUMNS, kind="truth", allow_extra=True)
        _check_rows(cols, where)
        qs = [k for k in ("q1", "q2", "q3") if k in cols]
        if qs and len(qs) != 3:
            missing = next(k for k in ("q1", "q2", "q3") if k not in cols)
            raise RecordError(f"{os.fspath(path)}: line 1, column '{missing}': missing "
                              "(q1, q2, q3 come together or not at all)")
        q = np.column_stack([cols.pop(k) for k in qs]) if qs else None
        kwargs = {a: cols.pop(k) for k, a in cls._ATTRS.items()}
        return cls(**kwargs, q=q, extra=cols, source=os.fspath(path))

    def to_pandas(self):
        """A DataFrame indexed by ``t`` (s), one column per field (SI units)."""
        import pandas as pd

        cols = self._columns()
        t = cols.pop("t")
        return pd.DataFrame(cols, index=pd.Index(t, name="t"))


def _toml_ready(value):
    """Settings for TOML: None dropped (absent = None), tuples as lists, numpy as Python."""
    if isinstance(value, Mapping):
        return {str(k): _toml_ready(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_toml_ready(v) for v in value if v is not None]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def write_bench_pair(out_dir: str | os.PathLike[str], record: BenchRecord,
                     truth: TruthRecord, *, settings: dict) -> list[Path]:
    """Write ``bench.csv``, ``truth.csv`` and ``settings.toml`` into ``out_dir``.

    The CSVs stay plain (header line + rows); everything else that describes
    the run (acquisition settings, engine parameters, speed, load, seed) goes
    to ``settings.toml``. Values of None are left out of the TOML (absent
    means None). Each file is written to a temporary name first; the three
    are renamed into place only after all three were written, so an error
    leaves no new file behind (should the last renames fail, the files
    already renamed are removed again: never a bench file beside another
    run's truth).

    Parameters
    ----------
    out_dir : str or path-like
        Folder (created if needed).
    record : BenchRecord
    truth : TruthRecord
        On the record's rows (same times, exactly).
    settings : dict
        Nested plain values (str, int, float, bool, lists, dicts).

    Returns
    -------
    list of Path
        The three files written.
    """
    import tomli_w

    if not isinstance(record, BenchRecord) or not isinstance(truth, TruthRecord):
        raise TypeError("write_bench_pair needs a BenchRecord and a TruthRecord")
    if len(truth) != len(record) or not np.array_equal(truth.t, record.t):
        raise RecordError(f"{truth.source or 'truth'}: its times are not the bench record's "
                          f"({len(truth)} rows against {len(record)}; the truth must be on "
                          "the record's rows)")
    try:
        toml_text = ("# Settings of the bench record in bench.csv (truth in truth.csv); SI "
                     "units unless a key says otherwise.\n"
                     + tomli_w.dumps(_toml_ready(settings)))
    except (TypeError, ValueError) as exc:
        raise RecordError(f"settings: cannot be written as TOML: {exc}") from exc
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    texts = {
        out / "bench.csv": _csv_text(record._columns(),
                                     _write_units(COLUMNS, record._columns())),
        out / "truth.csv": _csv_text(truth._columns(),
                                     _write_units(TRUTH_COLUMNS, truth._columns())),
        out / "settings.toml": toml_text,
    }
    tmps: dict[Path, str] = {}
    renamed: list[Path] = []
    try:
        for path, text in texts.items():
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=out)
            tmps[path] = tmp
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
        for path, tmp in tmps.items():
            os.replace(tmp, path)
            renamed.append(path)
    except BaseException:
        for tmp in tmps.values():
            Path(tmp).unlink(missing_ok=True)
        # a failure between the renames: remove the new files already in place
        # rather than leave a bench file beside another run's truth
        for path in renamed:
            path.unlink(missing_ok=True)
        raise
    return list(texts)
