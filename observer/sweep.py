"""Sweeps on a distributed engine: many points, one tidy table, resumable.

``crank-slider sweep SPEC.toml --out DIR`` (:mod:`observer.commands.sweep`)
runs here. A sweep generalises :func:`observer.studies.method_table`: one
plant run per operating point, every sensor condition acquired from it,
every method through :func:`observer.pipeline.estimate` on the record
alone, compared with the truth (:func:`observer.metrics.compare`) only
afterwards.

SPEC.toml schema
----------------
Top-level keys (all optional except ``points`` and ``conditions`` or a ``[study]``)::

    engine = "engine.toml"        # engine file (SI units), relative to the spec;
                                  # default: EngineParameters.default()
    methods = ["raw", "kalman"]   # subset of observer.pipeline.METHODS; default: all
    nominal_factors = [0.8]       # nominal / engine parameters, each 0.5 .. 1.5; default [0.8]
    description_errors = [0.0]    # engine-description errors e, each -0.5 .. 0.5; default [0.0]
    seeds = [0]                   # bench-noise seeds, integers 0 .. 2**63-1; default [0]

    [[points]]                    # operating points, at least one
    name = "case 2"               # optional, default "<rpm> rpm, <load> N m"
    rpm = 1432.0                  # initial crank speed, rpm, 50 .. 10000
    load = 31.0                   # load torque, N m (resisting), -1000 .. 1000: the constant
                                  # load, or the dynamometer's feed-forward torque T0
    cycles = 4                    # engine cycles of 720 deg recorded, 1 .. 20 (default 4)
    plant = "elastic"             # "elastic" or "rigid" (default "elastic")
    load_model = "constant"       # "constant" (default) | "dynamometer": a PI speed
                                  # controller holding rpm (crank_slider.load.Dynamometer,
                                  # gains from dyno_bandwidth_hz, critically damped)
    dyno_bandwidth_hz = 2.0       # the dynamometer loop's natural frequency, Hz, 0.1 .. 20
                                  # (default 2.0; dynamometer only)
    step_load = 0.0               # a load step, N m, -1000 .. 1000 (default 0: none), added
    step_cycle = 2                # at the start of this engine cycle of the record, 1 .. cycles
                                  # (required with a step_load; on top of either load model)

    [[conditions]]                # sensor conditions, at least one
    name = "realistic 1 deg"      # optional, default "condition <k>"
    base = "realistic"            # "ideal" | "realistic" | "default" (default "default":
                                  # the AcquisitionSettings defaults)
    row_deg = 1.0                 # ... any field of crank_slider.acquisition.
    clock_hz = 80e6               #     AcquisitionSettings except ``seed`` (from ``seeds``);
                                  #     clock_hz = 0 means exact edge times (TOML has no None)

What each method is given: the engine description and the nominal factor
---------------------------------------------------------------------------
The plant always runs the spec's engine. A description error ``e`` is what a
user's engine file gets wrong, and every method is handed it:
``estimate(record, params.scaled(1 - e), nominal_factor=nf)`` (masses,
inertias, stiffnesses ``1 - e`` times the true ones; e = 0.2 is a description
20 % low). P-omega (every method's last step) then uses ``params.scaled(1 -
e)``, and the observers' nominal model is ``params.scaled(1 - e)`` times
``nf`` again: the two factors multiply. A study of the description error
alone sets ``nominal_factors = [1.0]`` (the nominal model *is* the user's
description); the default ``[0.8]`` is the paper's 20 %-low nominal on top
of an exact description. The score always uses the true engine: T_fa is
P-omega on the plant's exact rigid motion with the true parameters.

A study: one at a time around a base point, and small full factorials
---------------------------------------------------------------------
Instead of ``[[conditions]]`` (and ``description_errors``), a ``[study]``
table describes the cases; :func:`parse_spec` expands it::

    [study]
    point = "1432 rpm"            # the base operating point: a [[points]] name (default:
                                  # the first); every [[points]] entry must be used
    description_error = 0.0       # the base engine-description error, -0.5 .. 0.5
    [study.condition]             # the base sensor condition: a [[conditions]] table
    base = "realistic"            #   (without name)
    row_deg = 1.0
    [study.vary]                  # one at a time: each key's values, all else at the base
    point = ["700 rpm", "3000 rpm"]          # [[points]] names
    description_error = [0.1, 0.2]
    row_deg = [0.1, 0.5]          # ... any AcquisitionSettings field except seed, channels
    pressure_phase_deg = [-0.5, 0.5]
    [[study.factorial]]           # a full factorial of two or more of the same keys,
    name = "noise x interval"     #   all else at the base (name optional)
    angle_noise_rad = [0.0, 1e-5]
    row_deg = [0.1, 1.0]

The cases are the base, each ``vary`` value, and each factorial cell, each
once (a cell equal to a one-at-a-time case or to the base is computed once).
A case is (point, sensor condition, description error); a condition is named
by its settings that differ from the base condition's (``"base"``,
``"row_deg=0.1"``, ``"angle_noise_rad=1e-05, row_deg=0.1"``). One task per
point, as ever: a point's task computes its own cases only.
:func:`observer.study_report.write_report` turns the table of a study into
figures, an error budget and a ranking (``crank-slider sweep`` runs it at the
end of a study).

Unknown keys are errors; every error is one line naming the key and the
allowed values (:class:`SpecError`, a ``ParameterError``: exit status 2 on
the command line).

Tasks and points
----------------
:func:`expand` turns a spec into :class:`SweepTask` s, one per plant run
(one per ``[[points]]`` entry: engine, rpm, load, cycles, plant). A task
holds plain values only (the engine as its parameter dictionary, the
conditions as (key, value) pairs; no Pinocchio objects: the models are built
on the worker) and is computed in one piece by :func:`run_task`: the plant
run, then every condition x description error x seed x nominal factor x
method from it (of a study: its cases x seed x nominal factor x method). Its
rows (:data:`COLUMNS`: one per point and method, with every setting of the
row's sensor condition as a column, ``clock_hz`` 0 for exact times) are the
sweep's table.

Storage and resume
------------------
Each finished task is stored at once as ``DIR/tasks/<key>.json``
(:func:`task_key`: a hash of the task description and the package version;
written atomically), so an interrupted sweep resumes without redoing
finished tasks: :func:`run_sweep` submits only the tasks without a file.
The final table is ``DIR/sweep.parquet`` (pyarrow) and ``DIR/sweep.csv``.

Engine
------
Dask distributed: a ``LocalCluster`` (``n_workers`` processes, one thread
each, no dashboard, bound to 127.0.0.1) by default, or the user's scheduler
(``scheduler="tcp://host:port"``; its workers need this package installed).
Each task runs with one BLAS thread (threadpoolctl). A tqdm bar counts tasks.

Test hook: if the environment variable ``CRANK_SLIDER_SWEEP_LOG`` names a
file, every task computation appends ``<key> <pid>`` to it on the worker as
it starts (the test checks that no stored task is computed again).
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import time
import tomllib
import warnings
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from crank_slider.errors import ParameterError

__all__ = ["SpecError", "SweepSpec", "SweepTask", "PointSpec", "ConditionSpec", "StudyDesign",
           "INERTIA_COLUMNS", "NOT_RECORDED",
           "COLUMNS", "SETTING_COLUMNS", "STUDY_KEYS", "load_spec", "parse_spec", "expand",
           "task_key", "run_task", "noop_task", "run_sweep", "collect", "make_client",
           "condition_name", "TASKS_DIR", "LOG_ENV"]

TASKS_DIR = "tasks"
LOG_ENV = "CRANK_SLIDER_SWEEP_LOG"
PLANTS = ("elastic", "rigid")
LOAD_MODELS = ("constant", "dynamometer")
LOAD_KEYS = ("load_model", "dyno_bandwidth_hz", "step_load", "step_cycle")
BASES = ("default", "ideal", "realistic")

#: The sensor condition's settings in the table (AcquisitionSettings fields, SI units;
#: ``clock_hz`` 0 for exact edge times)
SETTING_COLUMNS = ("rows", "row_deg", "lines", "quadrature", "clock_hz", "graduation_error_rad",
                   "angle_noise_rad", "twist_noise_rad", "pressure_phase_deg",
                   "pressure_offset_bar", "pressure_noise_bar", "load_ripple",
                   "load_ripple_order")
#: The crank inertia an estimate's nominal model used (observer.studies' method table has
#: the same three): ``inertia_source`` "record" (fitted to the record) or "file" (the
#: engine file's; the methods without a nominal model too), ``inertia_kg_m2`` (NaN for
#: those), ``inertia_not_fitted`` the reason a fit was refused ("" otherwise). A row
#: without an estimate (a failed method or plant run) has "" / NaN / ""; a row stored
#: before these columns existed reads as :data:`NOT_RECORDED` / NaN / "".
INERTIA_COLUMNS = ("inertia_source", "inertia_kg_m2", "inertia_not_fitted")
NOT_RECORDED = "not recorded"
#: Columns of the sweep table, in order: the point's fields, the condition's name and
#: settings, seed, nominal factor, description error, method, then the results.
COLUMNS = ("point", "rpm", "load", "cycles", "plant", "condition", *SETTING_COLUMNS, "seed",
           "nominal_factor", "description_error", "method", "eps_fe", "eps_fc", "fmep",
           "fmep_T_fa", "wall_s", "diverged", *INERTIA_COLUMNS, "error", "task")
#: Keys a study may vary: the point, the description error, and sensor settings
STUDY_KEYS = ("point", "description_error", *SETTING_COLUMNS)


class SpecError(ParameterError):
    """A sweep spec is invalid: one line naming the key and the allowed values."""


# ------------------------------------------------------------ the spec
@dataclass(frozen=True)
class PointSpec:
    """An operating point: initial speed (rpm), load (N m), cycles, plant, load model.

    ``load_model`` "constant": ``load`` N m throughout; "dynamometer": a PI
    speed controller holding ``rpm`` with ``load`` as its feed-forward torque
    (:class:`crank_slider.load.Dynamometer`, gains for the engine's rotating
    inertia at ``dyno_bandwidth_hz``, critically damped). ``step_load`` N m
    (0: none) is added from the start of engine cycle ``step_cycle`` of the
    record on (:class:`crank_slider.load.LoadStep`)."""

    name: str
    rpm: float
    load: float
    cycles: int = 4
    plant: str = "elastic"
    load_model: str = "constant"
    dyno_bandwidth_hz: float = 2.0
    step_load: float = 0.0
    step_cycle: int | None = None

    def load_for(self, params):
        """The load to simulate with: a float (constant, no step) or a LoadModel."""
        from crank_slider.load import Dynamometer, LoadStep, rotating_inertia

        load = float(self.load)
        if self.load_model == "dynamometer":
            load = Dynamometer.for_engine(rotating_inertia(params), rpm=self.rpm, load=load,
                                          bandwidth_hz=self.dyno_bandwidth_hz)
        if self.step_load:
            load = LoadStep(load, float(self.step_load), at_cycle=float(self.step_cycle))
        return load


@dataclass(frozen=True)
class ConditionSpec:
    """A sensor condition: a name and AcquisitionSettings fields as sorted (key, value)
    pairs (``clock_hz`` None for exact times; ``channels`` a tuple)."""

    name: str
    settings: tuple[tuple[str, Any], ...]

    def acquisition(self, seed: int):
        """The :class:`~crank_slider.acquisition.AcquisitionSettings` with ``seed``."""
        from crank_slider.acquisition import AcquisitionSettings

        return AcquisitionSettings(**dict(self.settings), seed=seed)


@dataclass(frozen=True)
class StudyDesign:
    """A validated ``[study]`` table: the base and what varies around it.

    Attributes
    ----------
    point : str
        The base operating point (a :class:`PointSpec` name).
    condition : ConditionSpec
        The base sensor condition (named ``"base"``).
    description_error : float
        The base engine-description error (fraction; ``params.scaled(1 - e)``).
    vary : tuple of (key, values)
        One at a time: each key of :data:`STUDY_KEYS` with its values.
    factorials : tuple of (name, ((key, values), ...))
        Full factorials of two or more keys each.
    """

    point: str
    condition: ConditionSpec
    description_error: float
    vary: tuple[tuple[str, tuple[Any, ...]], ...]
    factorials: tuple[tuple[str, tuple[tuple[str, tuple[Any, ...]], ...]], ...]

    def base_value(self, key: str) -> Any:
        """The base's value of a study key (``clock_hz`` 0.0 for exact times)."""
        if key == "point":
            return self.point
        if key == "description_error":
            return self.description_error
        v = dict(self.condition.settings)[key]
        return 0.0 if key == "clock_hz" and v is None else v


@dataclass(frozen=True)
class SweepSpec:
    """A validated spec (:func:`parse_spec`); ``engine`` is the parameter dictionary
    (SI units, :meth:`EngineParameters.to_dict`) as canonical JSON text.

    ``cases`` (of a study): (point name, condition name, description error) triples,
    each computed once; None: every point x condition x description error."""

    engine_name: str
    engine: str
    points: tuple[PointSpec, ...]
    conditions: tuple[ConditionSpec, ...]
    methods: tuple[str, ...]
    nominal_factors: tuple[float, ...]
    seeds: tuple[int, ...]
    description_errors: tuple[float, ...] = (0.0,)
    cases: tuple[tuple[str, str, float], ...] | None = None
    study: StudyDesign | None = None


@dataclass(frozen=True)
class SweepTask:
    """One plant run and everything computed from it: plain values only (picklable).

    ``engine`` is canonical JSON of the engine parameters (SI units). ``cases``:
    (condition name, description error) pairs of this point (a study's), or None
    for every condition x description error."""

    engine_name: str
    engine: str
    point: PointSpec
    conditions: tuple[ConditionSpec, ...]
    methods: tuple[str, ...]
    nominal_factors: tuple[float, ...]
    seeds: tuple[int, ...]
    description_errors: tuple[float, ...] = (0.0,)
    cases: tuple[tuple[str, float], ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["engine"] = json.loads(self.engine)
        d["conditions"] = [{"name": c.name, "settings": dict(c.settings)}
                           for c in self.conditions]
        return d

    def case_list(self) -> list[tuple[ConditionSpec, float]]:
        """(condition, description error) of every case, grouped by condition."""
        if self.cases is None:
            return [(c, e) for c in self.conditions for e in self.description_errors]
        by_name = {c.name: c for c in self.conditions}
        return [(by_name[n], e) for n, e in self.cases]

    @property
    def n_points(self) -> int:
        """Rows of the table this task gives (points x methods)."""
        return (len(self.case_list()) * len(self.seeds) * len(self.nominal_factors)
                * len(self.methods))


def _fail(key: str, allowed: str, got: Any) -> SpecError:
    return SpecError(f"{key}: {allowed}; got {got!r}")


def _real(key: str, v: Any, lo: float, hi: float, unit: str = "") -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) \
            or not lo <= v <= hi:
        raise _fail(key, f"a number from {lo:g} to {hi:g}{' ' + unit if unit else ''}", v)
    return float(v)


def _int(key: str, v: Any, lo: int, hi: int, unit: str = "") -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not lo <= v <= hi:
        raise _fail(key, f"an integer from {lo} to {hi}{' ' + unit if unit else ''}", v)
    return int(v)


def _list(key: str, v: Any) -> list:
    if not isinstance(v, list) or not v:
        raise _fail(key, "a non-empty list", v)
    return v


def _unknown(where: str, d: dict, known: Iterable[str]) -> None:
    extra = sorted(set(d) - set(known))
    if extra:
        raise SpecError(f"{where}{extra[0]}: unknown key; allowed: {', '.join(sorted(known))}")


def _condition(k: int | str, d: Any, *, named: bool = True) -> ConditionSpec:
    from crank_slider.acquisition import AcquisitionError, AcquisitionSettings

    where = f"conditions[{k}]" if isinstance(k, int) else k
    if not isinstance(d, dict):
        raise _fail(where, "a table", d)
    names = [f.name for f in fields(AcquisitionSettings) if f.name != "seed"]
    _unknown(where + ".", d, ["name", "base", *names] if named else ["base", *names])
    base = d.get("base", "default")
    if base not in BASES:
        raise _fail(f"{where}.base", f"one of {', '.join(BASES)}", base)
    fields_ = {k_: v for k_, v in d.items() if k_ not in ("name", "base")}
    if fields_.get("clock_hz") == 0:
        fields_["clock_hz"] = None
    if "channels" in fields_:
        if not isinstance(fields_["channels"], list):
            raise _fail(f"{where}.channels", "a list of channel names", fields_["channels"])
        fields_["channels"] = tuple(fields_["channels"])
    try:
        if base == "ideal":
            s = AcquisitionSettings(**{"rows": "edges", "clock_hz": None, **fields_})
        elif base == "realistic":
            s = AcquisitionSettings.realistic(fields_.pop("row_deg", 1.0), **fields_)
        else:
            s = AcquisitionSettings(**fields_)
    except (AcquisitionError, TypeError, ValueError) as exc:
        raise SpecError(f"{where}: {' '.join(str(exc).split())}") from exc
    settings = {k_: v for k_, v in asdict(s).items() if k_ != "seed"}
    settings["channels"] = tuple(settings["channels"])
    name = d.get("name", f"condition {k}")
    if not isinstance(name, str) or not name:
        raise _fail(f"{where}.name", "a non-empty string", name)
    return ConditionSpec(name, tuple(sorted(settings.items())))


def _fmt(v: Any) -> str:
    """A setting's value in a condition name: numbers by repr of float (``1e-05``,
    ``0.1``, ``80000000.0``), integers and strings as they are."""
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, numbers.Integral):
        return str(v)
    if isinstance(v, numbers.Real):
        return repr(float(v))
    return str(v)


def condition_name(settings: tuple[tuple[str, Any], ...],
                   base: tuple[tuple[str, Any], ...]) -> str:
    """A study condition's name: its settings that differ from the base's, as
    ``key=value`` joined by ``", "`` in :data:`SETTING_COLUMNS` order (``clock_hz``
    0.0 for exact times), or ``"base"`` if none differ."""
    a, b = dict(settings), dict(base)
    diff = []
    for k in SETTING_COLUMNS:
        if a.get(k) != b.get(k):
            v = a.get(k)
            diff.append(f"{k}={_fmt(0.0 if k == 'clock_hz' and v is None else v)}")
    for k in sorted(set(a) - set(SETTING_COLUMNS)):  # channels
        if a.get(k) != b.get(k):
            diff.append(f"{k}={_fmt(a.get(k))}")
    return ", ".join(diff) if diff else "base"


def _values(key: str, v: Any) -> tuple[Any, ...]:
    vals = _list(key, v)
    for x in vals:
        if isinstance(x, (list, dict)):
            raise _fail(key, "a list of plain values", v)
    if len({json.dumps(x) for x in vals}) != len(vals):
        raise _fail(key, "no value twice", vals)
    return tuple(vals)


def _study(doc: Any, points: tuple[PointSpec, ...]
           ) -> tuple[StudyDesign, tuple[ConditionSpec, ...], tuple[tuple[str, str, float], ...]]:
    """Validate ``[study]`` and expand it: the design, its distinct conditions and its
    cases (point name, condition name, description error), each once, in the order
    base, vary (key by key), factorials (cell by cell)."""
    import itertools

    if not isinstance(doc, dict):
        raise _fail("study", "a table", doc)
    _unknown("study.", doc, ["point", "description_error", "condition", "vary", "factorial"])
    names = [p.name for p in points]
    point = doc.get("point", names[0])
    if point not in names:
        raise _fail("study.point", f"a [[points]] name ({', '.join(names)})", point)
    e0 = _real("study.description_error", doc.get("description_error", 0.0), -0.5, 0.5,
               "(fraction the description is low)")
    cdoc = doc.get("condition", {})
    base_cond = _condition("study.condition", cdoc, named=False)
    base_cond = ConditionSpec("base", base_cond.settings)
    if not isinstance(cdoc, dict):  # pragma: no cover - _condition refused it
        cdoc = {}

    def check_key(where: str, key: str) -> None:
        if key not in STUDY_KEYS:
            raise SpecError(f"{where}{key}: unknown key; allowed: {', '.join(STUDY_KEYS)}")

    def check_values(where: str, key: str, vals: tuple[Any, ...]) -> tuple[Any, ...]:
        if key == "point":
            for v in vals:
                if v not in names:
                    raise _fail(where, f"[[points]] names ({', '.join(names)})", v)
        elif key == "description_error":
            vals = tuple(_real(where, v, -0.5, 0.5, "(fraction the description is low)")
                         for v in vals)
        return vals

    vdoc = doc.get("vary", {})
    if not isinstance(vdoc, dict):
        raise _fail("study.vary", "a table of key = [values]", vdoc)
    vary = []
    for key, v in vdoc.items():
        check_key("study.vary.", key)
        vary.append((key, check_values(f"study.vary.{key}", key,
                                       _values(f"study.vary.{key}", v))))
    fdocs = doc.get("factorial", [])
    if not isinstance(fdocs, list):
        raise _fail("study.factorial", "an array of tables ([[study.factorial]])", fdocs)
    factorials = []
    for j, fd in enumerate(fdocs):
        where = f"study.factorial[{j}]"
        if not isinstance(fd, dict):
            raise _fail(where, "a table", fd)
        fname = fd.get("name", f"factorial {j}")
        if not isinstance(fname, str) or not fname:
            raise _fail(f"{where}.name", "a non-empty string", fname)
        axes = []
        for key, v in fd.items():
            if key == "name":
                continue
            check_key(where + ".", key)
            axes.append((key, check_values(f"{where}.{key}", key,
                                           _values(f"{where}.{key}", v))))
        if len(axes) < 2:
            raise _fail(where, "two or more keys, each a list of values",
                        [k for k, _ in axes])
        factorials.append((fname, tuple(axes)))
    fnames = [f for f, _ in factorials]
    if len(set(fnames)) != len(fnames):
        raise _fail("study.factorial.name", "distinct names", fnames)

    # the cases: overrides of the base, each validated as a condition
    overrides: list[tuple[str, dict[str, Any]]] = [("study", {})]
    for key, vals in vary:
        overrides += [(f"study.vary.{key}", {key: v}) for v in vals]
    for j, (_, axes) in enumerate(factorials):
        keys = [k for k, _ in axes]
        for combo in itertools.product(*(vals for _, vals in axes)):
            overrides.append((f"study.factorial[{j}]", dict(zip(keys, combo, strict=True))))
    conds: dict[str, ConditionSpec] = {"base": base_cond}
    cases: dict[tuple[str, str, float], None] = {}
    for where, ov in overrides:
        pt = ov.pop("point", point)
        e = float(ov.pop("description_error", e0))
        if ov:
            c = _condition(where, {**cdoc, **ov}, named=False)
            name = condition_name(c.settings, base_cond.settings)
            c = ConditionSpec(name, c.settings)
        else:
            c = base_cond
        conds.setdefault(c.name, c)
        cases.setdefault((pt, c.name, e), None)
    used = {pt for pt, _, _ in cases}
    for k, p in enumerate(points):
        if p.name not in used:
            raise SpecError(f"points[{k}]: {p.name!r} is not used by [study] (make it "
                            "study.point, or a value of a study point key)")
    design = StudyDesign(point, base_cond, e0, tuple(vary), tuple(factorials))
    return design, tuple(conds.values()), tuple(cases)


def _point(k: int, d: Any) -> PointSpec:
    where = f"points[{k}]"
    if not isinstance(d, dict):
        raise _fail(where, "a table", d)
    _unknown(where + ".", d, ["name", "rpm", "load", "cycles", "plant", *LOAD_KEYS])
    for req in ("rpm", "load"):
        if req not in d:
            raise SpecError(f"{where}.{req}: missing (required: rpm, load)")
    rpm = _real(f"{where}.rpm", d["rpm"], 50.0, 10000.0, "rpm")
    load = _real(f"{where}.load", d["load"], -1000.0, 1000.0, "N m")
    cycles = _int(f"{where}.cycles", d.get("cycles", 4), 1, 20, "engine cycles")
    plant = d.get("plant", "elastic")
    if plant not in PLANTS:
        raise _fail(f"{where}.plant", f"one of {', '.join(PLANTS)}", plant)
    load_model = d.get("load_model", "constant")
    if load_model not in LOAD_MODELS:
        raise _fail(f"{where}.load_model", f"one of {', '.join(LOAD_MODELS)}", load_model)
    bw = _real(f"{where}.dyno_bandwidth_hz", d.get("dyno_bandwidth_hz", 2.0), 0.1, 20.0, "Hz")
    if "dyno_bandwidth_hz" in d and load_model != "dynamometer":
        raise SpecError(f"{where}.dyno_bandwidth_hz: only with load_model = \"dynamometer\"")
    step = _real(f"{where}.step_load", d.get("step_load", 0.0), -1000.0, 1000.0, "N m")
    step_cycle = None
    if step:
        if "step_cycle" not in d:
            raise SpecError(f"{where}.step_cycle: missing (required with a step_load: the "
                            f"engine cycle of the step, 1 .. {cycles})")
        step_cycle = _int(f"{where}.step_cycle", d["step_cycle"], 1, cycles,
                          "(an engine cycle of the record)")
    elif "step_cycle" in d:
        raise SpecError(f"{where}.step_cycle: only with a nonzero step_load")
    name = d.get("name", f"{rpm:g} rpm, {load:g} N m"
                 + (", dynamometer" if load_model == "dynamometer" else "")
                 + (f", step {step:g} N m at cycle {step_cycle}" if step else ""))
    if not isinstance(name, str) or not name:
        raise _fail(f"{where}.name", "a non-empty string", name)
    return PointSpec(name, rpm, load, cycles, plant, load_model, bw, step, step_cycle)


def parse_spec(doc: dict[str, Any], *, base_dir: str | os.PathLike[str] = ".") -> SweepSpec:
    """Validate a spec (the parsed TOML) into a :class:`SweepSpec`; :class:`SpecError`
    (one line naming the key and the allowed values) on the first problem."""
    from crank_slider import EngineParameters
    from observer.pipeline import METHODS

    _unknown("", doc, ["engine", "methods", "nominal_factors", "description_errors", "seeds",
                       "points", "conditions", "study"])
    engine = doc.get("engine")
    if engine is None:
        params, engine_name = EngineParameters.default(), "default"
    else:
        if not isinstance(engine, str):
            raise _fail("engine", "a path to an engine file (TOML)", engine)
        path = Path(base_dir) / engine
        if not path.is_file():
            raise SpecError(f"engine: no such file: {path}")
        params, engine_name = EngineParameters.from_toml(path), engine
    methods = _list("methods", doc.get("methods", list(METHODS)))
    for m in methods:
        if m not in METHODS:
            raise _fail("methods", f"each one of {', '.join(METHODS)}", m)
    if len(set(methods)) != len(methods):
        raise _fail("methods", "no method twice", methods)
    nfs = tuple(_real("nominal_factors", v, 0.5, 1.5, "(nominal / engine)")
                for v in _list("nominal_factors", doc.get("nominal_factors", [0.8])))
    seeds = tuple(_int("seeds", v, 0, 2**63 - 1)
                  for v in _list("seeds", doc.get("seeds", [0])))
    for key, vals in (("nominal_factors", nfs), ("seeds", seeds)):
        if len(set(vals)) != len(vals):
            raise _fail(key, "no value twice", list(vals))
    points = tuple(_point(k, d) for k, d in enumerate(_list("points", doc.get("points"))))
    names = [x.name for x in points]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise _fail("points.name", "distinct names", sorted(dup)[0])
    engine_json = json.dumps(params.to_dict(), sort_keys=True)
    if "study" in doc:
        for key in ("conditions", "description_errors"):
            if key in doc:
                raise SpecError(f"{key}: not with [study] (its cases come from study.condition,"
                                " study.vary and study.factorial)")
        design, conds, cases = _study(doc["study"], points)
        return SweepSpec(engine_name, engine_json, points, conds, tuple(methods), nfs, seeds,
                         (design.description_error,), cases, design)
    des = tuple(_real("description_errors", v, -0.5, 0.5, "(fraction the description is low)")
                for v in _list("description_errors", doc.get("description_errors", [0.0])))
    if len(set(des)) != len(des):
        raise _fail("description_errors", "no value twice", list(des))
    conds = tuple(_condition(k, d)
                  for k, d in enumerate(_list("conditions", doc.get("conditions"))))
    names = [x.name for x in conds]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise _fail("conditions.name", "distinct names", sorted(dup)[0])
    return SweepSpec(engine_name, engine_json, points, conds, tuple(methods), nfs, seeds, des)


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate SPEC.toml (:func:`parse_spec`)."""
    p = Path(path)
    if not p.is_file():
        raise SpecError(f"SPEC: no such file: {p}")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"SPEC: {p} is not valid TOML: {exc}") from exc
    return parse_spec(doc, base_dir=p.parent)


def expand(spec: SweepSpec) -> list[SweepTask]:
    """One :class:`SweepTask` per operating point (one plant run each); a study's
    point gets its own cases and the conditions they use."""
    if spec.cases is None:
        return [SweepTask(spec.engine_name, spec.engine, pt, spec.conditions, spec.methods,
                          spec.nominal_factors, spec.seeds, spec.description_errors)
                for pt in spec.points]
    tasks = []
    for pt in spec.points:
        mine = [(c, e) for p, c, e in spec.cases if p == pt.name]
        # grouped by condition: one acquisition per condition and seed
        order = list(dict.fromkeys(c for c, _ in mine))
        mine.sort(key=lambda ce: order.index(ce[0]))
        conds = tuple(c for c in spec.conditions if c.name in order)
        tasks.append(SweepTask(spec.engine_name, spec.engine, pt, conds, spec.methods,
                               spec.nominal_factors, spec.seeds,
                               tuple(dict.fromkeys(e for _, e in mine)), tuple(mine)))
    return tasks


def task_key(task: SweepTask) -> str:
    """20 hex digits of SHA-256 over the task's description and the package version."""
    import crank_slider

    text = json.dumps({"version": crank_slider.__version__, "task": task.to_dict()},
                      sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


# ------------------------------------------------------------ worker side
def run_task(task: SweepTask) -> list[dict[str, Any]]:
    """Compute a task on this process (the worker): the plant run, then every
    condition, seed, nominal factor and method. Returns the table rows
    (:data:`COLUMNS`); a method that fails is a row with ``error`` set."""
    from threadpoolctl import threadpool_limits

    key = task_key(task)
    log = os.environ.get(LOG_ENV)
    if log:
        with open(log, "a", encoding="utf-8") as fh:
            fh.write(f"{key} {os.getpid()}\n")
    with threadpool_limits(limits=1):
        return _compute(task, key)


def _compute(task: SweepTask, key: str) -> list[dict[str, Any]]:
    import numpy as np

    from crank_slider import CrankSlider, EngineParameters
    from crank_slider.acquisition import AcquisitionError, acquire, simulate_bench
    from crank_slider.simulate import SimulationError

    from .metrics import compare
    from .pipeline import EstimationError, estimate

    params = EngineParameters.from_dict(json.loads(task.engine), source=task.engine_name)
    # what every method is given: the description 1 - e times the true engine (module
    # docstring); the score uses the true engine
    described = {e: params if e == 0.0 else params.scaled(1.0 - e)
                 for e in dict.fromkeys(e for _, e in task.case_list())}
    pt = task.point
    plant = CrankSlider(params, elastic=(pt.plant == "elastic"))
    # the dense run must reach past the coarsest condition's last row
    widest = max(task.conditions, key=lambda c: dict(c.settings)["row_deg"])
    base = {"point": pt.name, "rpm": pt.rpm, "load": pt.load, "cycles": pt.cycles,
            "plant": pt.plant, "task": key}
    # a load model is started at the run's start by simulate_bench, and the same
    # way by acquire (at the dense run's first sample)
    load = pt.load_for(params)
    try:
        _, _, sim = simulate_bench(params, rpm=pt.rpm, load=load, cycles=pt.cycles,
                                   settings=widest.acquisition(task.seeds[0]), plant=plant)
    except (AcquisitionError, SimulationError) as exc:
        # the plant run failed (stall, solver failure): every row of the task says so, and
        # the task is stored like any other (a resume does not retry it)
        err = "plant run failed: " + " ".join(str(exc).split())
        return [{k: r[k] for k in COLUMNS} for r in (
                {**base, **_setting_values(c), "condition": c.name, "seed": seed,
                 "nominal_factor": nf, "description_error": e, "method": m,
                 "eps_fe": math.nan, "eps_fc": math.nan, "fmep": math.nan,
                 "fmep_T_fa": math.nan, "wall_s": math.nan, "diverged": False, "error": err,
                 **_NO_ESTIMATE}
                for c, e in task.case_list() for seed in task.seeds
                for nf in task.nominal_factors for m in task.methods)]
    rows = []
    cases = task.case_list()
    # the truth depends on the rows' recorded times only (noise, pressure phasing and
    # offset change the bench's values, not its times; compare reads no extras): it is
    # evaluated once per distinct time grid - it costs 40 times the record itself
    # (4.3 s against 0.1 s of CPU at 1 deg per row, 32 s at 0.1 deg, elastic plant)
    truths: dict[bytes, Any] = {}
    for cond in dict.fromkeys(c for c, _ in cases):
        settings = _setting_values(cond)
        for seed in task.seeds:
            kw = dict(gas="default", load=load, cycles=pt.cycles, plant=plant,
                      source=f"{pt.name}, {cond.name}, seed {seed}")
            rec, _ = acquire(sim, cond.acquisition(seed), with_truth=False, **kw)
            grid = hashlib.sha256(np.ascontiguousarray(rec.t).tobytes()).digest()
            truth = truths.get(grid)
            if truth is None or not np.array_equal(truth.t, rec.t):
                rec, truth = acquire(sim, cond.acquisition(seed), **kw)
                truths[grid] = truth
            for e in (e for c, e in cases if c == cond):
                for nf in task.nominal_factors:
                    results: dict[str, dict[str, Any]] = {}
                    for m in ["raw"] + [x for x in task.methods if x != "raw"]:
                        t0 = time.perf_counter()
                        try:
                            res = estimate(rec, described[e], method=m, nominal_factor=nf,
                                           on_divergence="warn")
                            c = compare(res, truth, params)
                        except (EstimationError, ValueError) as exc:  # a failed method: a row
                            results[m] = {"error": " ".join(str(exc).split()),
                                          "wall_s": time.perf_counter() - t0}
                            continue
                        results[m] = {"eps_fe": float(c["eps_fe"]),
                                      "fmep": float(res.fmep_mean),
                                      "fmep_T_fa": float(np.mean(c["fmep_T_fa"])),
                                      "wall_s": time.perf_counter() - t0,
                                      "diverged": bool(res.diagnostics["diverged"]),
                                      **_inertia_of(res)}
                    eps_fc = results["raw"].get("eps_fe", math.nan)
                    for m in task.methods:
                        r = {"eps_fe": math.nan, "fmep": math.nan, "fmep_T_fa": math.nan,
                             "diverged": False, "error": "", **_NO_ESTIMATE, **results[m]}
                        rows.append({**base, **settings, "condition": cond.name, "seed": seed,
                                     "nominal_factor": nf, "description_error": e, "method": m,
                                     "eps_fc": eps_fc, **r})
    return [{c: row[c] for c in COLUMNS} for row in rows]


_NO_ESTIMATE = dict(zip(INERTIA_COLUMNS, ("", math.nan, ""), strict=True))


def _inertia_of(res) -> dict[str, Any]:
    """:data:`INERTIA_COLUMNS` of an estimate (the method table's definition)."""
    from .studies import _inertia_columns

    out = _inertia_columns(res)
    if out["inertia_kg_m2"] is None:
        out["inertia_kg_m2"] = math.nan
    return out


def _setting_values(cond: ConditionSpec) -> dict[str, Any]:
    """The condition's settings as table columns (``clock_hz`` 0.0 for exact times)."""
    d = dict(cond.settings)
    out = {k: d[k] for k in SETTING_COLUMNS}
    if out["clock_hz"] is None:
        out["clock_hz"] = 0.0
    return out


def noop_task(x: Any) -> Any:
    """A task that does nothing (the engine's round trip, for the benchmark)."""
    return x


# ------------------------------------------------------------ client side
def make_client(n_workers: int = 2, scheduler: str | None = None):
    """A dask ``Client``: on the user's ``scheduler`` address, or on a new
    ``LocalCluster`` (``n_workers`` processes, one thread each, one BLAS thread,
    no dashboard, bound to 127.0.0.1). Close it (it is a context manager)."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        return Client(scheduler)
    blas1 = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": blas1}), \
            warnings.catch_warnings():
        # the scheduler's HTTP server (metrics only; no dashboard) takes a free port if
        # 8787 is in use, and says so: not the user's concern
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1")
    client = Client(cluster)
    client._sweep_cluster = cluster  # closed with the client (see _close)
    return client


def _close(client) -> None:
    cluster = getattr(client, "_sweep_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def _store(folder: Path, key: str, task: SweepTask, rows: list[dict[str, Any]]) -> Path:
    from crank_slider._io import atomic_write_text

    doc = {"key": key, "task": task.to_dict(), "rows": rows}
    return atomic_write_text(folder / f"{key}.json",
                             json.dumps(doc, default=list, allow_nan=True))


def stored_keys(out: str | os.PathLike[str]) -> set[str]:
    """Keys of the tasks stored in a sweep folder (``DIR/tasks/<key>.json``)."""
    d = Path(out) / TASKS_DIR
    return {p.stem for p in d.glob("*.json") if not p.name.startswith(".")} if d.is_dir() \
        else set()


def collect(out: str | os.PathLike[str], tasks: list[SweepTask]):
    """The table (pandas DataFrame, :data:`COLUMNS`) of ``tasks`` from their stored files."""
    import pandas as pd

    rows = []
    old = dict(zip(INERTIA_COLUMNS, (NOT_RECORDED, math.nan, ""), strict=True))
    for t in tasks:
        doc = json.loads((Path(out) / TASKS_DIR / f"{task_key(t)}.json").read_text("utf-8"))
        # rows stored before the inertia columns existed (same package version, so the
        # same key): read with the columns marked as not recorded
        rows.extend({**old, **r} for r in doc["rows"])
    return pd.DataFrame(rows, columns=list(COLUMNS))


def run_sweep(spec: SweepSpec, out: str | os.PathLike[str], *, n_workers: int = 2,
              scheduler: str | None = None, client=None, progress: bool = True,
              on_task: Callable[[str, int, int], None] | None = None):
    """Compute the tasks of ``spec`` not yet stored in ``out``, store each as it
    finishes, then write ``sweep.parquet`` and ``sweep.csv``; returns the table.

    ``client`` (a dask Client) is used if given, else :func:`make_client` with
    ``n_workers`` / ``scheduler``. ``on_task(key, done, total)`` is called after
    each task is stored (the command line checks for SIGINT/SIGTERM there).
    """
    from crank_slider._io import atomic_path

    out = Path(out)
    folder = out / TASKS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    tasks = expand(spec)
    keys = [task_key(t) for t in tasks]
    have = stored_keys(out)
    todo = [(k, t) for k, t in zip(keys, tasks, strict=True) if k not in have]
    done = len(tasks) - len(todo)
    if todo:
        from dask.distributed import as_completed

        own = client is None
        client = make_client(n_workers, scheduler) if own else client
        bar = None
        try:
            if progress:
                from tqdm.auto import tqdm

                bar = tqdm(total=len(tasks), initial=done, desc="sweep", unit="task")
            futures = {client.submit(run_task, t, key=f"sweep-{k}", pure=False): (k, t)
                       for k, t in todo}
            for fut in as_completed(futures):
                k, t = futures[fut]
                _store(folder, k, t, fut.result())
                done += 1
                if bar is not None:
                    bar.update(1)
                if on_task is not None:
                    on_task(k, done, len(tasks))
        finally:
            if bar is not None:
                bar.close()
            if own:
                _close(client)
    df = collect(out, tasks)
    with atomic_path(out / "sweep.parquet") as tmp:
        df.to_parquet(tmp, engine="pyarrow", index=False)
    with atomic_path(out / "sweep.csv") as tmp:
        df.to_csv(tmp, index=False)
    return df
