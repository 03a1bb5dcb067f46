"""What a test bench would record, from a simulation: the acquisition model.

:func:`acquire` turns a dense sensor simulation of the plant into a
:class:`~crank_slider.records.BenchRecord` (what an indicating system
writes) and a :class:`~crank_slider.records.TruthRecord` (the plant's own
motion and friction on the same rows); :func:`simulate_bench` runs the
simulation first. Every effect is set in :class:`AcquisitionSettings` and
everything random comes from ``np.random.default_rng(settings.seed)``.

Edge mode (``rows="edges"``, the default)
    Both shaft ends carry a disc of ``lines`` lines; with ``quadrature`` the
    counter decodes 4 edges per line, so the edges are ``360 / (4 lines)``
    deg apart, otherwise ``360 / lines``. Each edge sits at its nominal angle
    plus a repeatable graduation error (one normal draw of RMS
    ``graduation_error_rad`` per edge of one revolution, independent for the
    two discs; the same edge has the same error every revolution). A row is
    recorded every ``row_deg`` (a multiple of the edge spacing, refused
    otherwise) of the gear-end disc, starting with the edge at 0:

    - ``t``: the time the gear-end angle y1 crosses the edge's *actual*
      position, floored to the counter clock (``floor(t clock_hz) /
      clock_hz``; ``clock_hz=None`` keeps exact times);
    - ``y1``: the edge's nominal angle (what a bench writes), plus white
      noise of RMS ``angle_noise_rad`` if set;
    - ``y2``: the flywheel-end angle at the row's recorded time as the bench
      gets it from its own counter: linear interpolation of the flywheel
      disc's nominal edge angles between its two surrounding (quantised)
      edge times, plus angle noise;
    - ``y3``, ``p_cyl``, ``T_load``: analog channels sampled at the edge
      itself (the true crossing time; the clock only quantises the time
      stamp): the plant's twist plus noise of RMS ``twist_noise_rad``; the
      true absolute pressure at the crank throw angle *minus*
      ``pressure_phase_deg`` (a positive phase means the recorded trace is
      late: its peak appears that many degrees after the true one), plus
      ``pressure_offset_bar`` and noise; the true load plus
      ``load_ripple * sin(load_ripple_order * y1_true)``.

Time mode (``rows="time"``)
    Rows uniform in time, ``row_deg`` of the run's mean speed apart (the mean
    over the record, from y1), starting when y1 crosses 0. The angle channels
    are the plant's angles at those times plus noise (``lines``,
    ``quadrature``, ``clock_hz`` and ``graduation_error_rad`` do not apply);
    the other channels as in edge mode.

Both modes record ``cycles`` complete engine cycles (y1 from 0 to ``cycles``
x 720 deg) plus one row. The truth is evaluated at each row's *recorded*
time from the dense simulation's states: positions by cubic Hermite
interpolation (their derivative is the velocity), velocities by a cubic
spline, then :func:`crank_slider.simulate.evaluate_signals`.

Accuracy of the interpolation (measured on the elastic plant at 1432 rpm
from zero deflection, 200 deg, against the solver's own dense output): with
the default 0.05 deg grid of :func:`simulate_bench`, y1(t) is interpolated to
2e-10 rad (1e-3 ns of crossing time, 1e-4 of an 80 MHz tick) during the
start-up ringing and 1e-11 rad afterwards; y3 to 2.5e-8 rad, the throw angle
to 1.7e-9 rad. On a 0.1 deg grid: 2.8e-9 rad (0.02 ns), y3 2e-7 rad.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from .errors import ParameterError
from .load import LoadModel, describe_load
from .records import PA_PER_BAR, BenchRecord, TruthRecord

if TYPE_CHECKING:  # pragma: no cover
    from .params import EngineParameters
    from .plant import CrankSlider
    from .simulate import SimulationResult

__all__ = ["AcquisitionSettings", "AcquisitionError", "acquire", "simulate_bench",
           "bench_settings", "edge_spacing_deg", "graduation_errors"]

DEG = math.pi / 180.0
CYCLE_RAD = 4.0 * math.pi
RPM = math.pi / 30.0
CHANNELS = ("y2", "y3", "t_load")
# dense grid of simulate_bench (crank deg at the initial speed); accuracy above
DENSE_DEG = 0.05
# acquire refuses a coarser dense grid (interpolation error grows as step^4:
# 4e-8 rad of y1 and 1e-6 rad of y3 were measured at 0.2 deg)
MAX_DENSE_DEG = 0.2


class AcquisitionError(ParameterError):
    """Bad acquisition settings or input (the message names the field and its range)."""


def _number(name: str, value, lo: float, hi: float, *, lo_open=False, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise AcquisitionError(f"{name} must be a number, got {value!r}")
    v = float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        rng = f"{'>' if lo_open else '>='} {lo:g} and <= {hi:g}"
        raise AcquisitionError(f"{name} = {value!r} is outside the plausible range ({rng})")
    return v


@dataclass(frozen=True)
class AcquisitionSettings:
    """Every setting of the acquisition model, validated on construction.

    Attributes (plausible ranges in brackets)
    ----------
    rows : {"edges", "time"}
        Rows on encoder edges or uniform in time (module docstring).
    row_deg : float
        Crank degrees per row [0.05, 1]; in edge mode a multiple of
        :func:`edge_spacing_deg`; in time mode at the run's mean speed.
    lines : int
        Lines per revolution of both discs [100, 100000].
    quadrature : bool
        Count 4 edges per line (edges ``90 / lines`` deg apart).
    clock_hz : float or None
        Counter clock that times the edges, Hz [1e6, 1e10]; None: exact times.
    graduation_error_rad : float
        RMS of the discs' repeatable edge-position errors, rad [0, 1e-3].
    angle_noise_rad : float
        RMS white noise added to y1 and y2, rad [0, 1e-2].
    twist_noise_rad : float
        RMS white noise added to y3, rad [0, 1e-3].
    pressure_phase_deg : float
        TDC phasing error of the pressure trace, crank deg [-5, 5]; positive:
        the recorded trace is late.
    pressure_offset_bar : float
        Offset added to p_cyl, bar [-5, 5].
    pressure_noise_bar : float
        RMS white noise added to p_cyl, bar [0, 5].
    load_ripple : float
        Amplitude of a ripple on the recorded load, N m [0, 1000].
    load_ripple_order : float
        Its frequency in multiples of the crank frequency (0, 50].
    channels : tuple of str
        Optional columns recorded, a subset of ("y2", "y3", "t_load").
    seed : int
        Seed of ``np.random.default_rng`` [0, 2**63).
    """

    rows: Literal["edges", "time"] = "edges"
    row_deg: float = 1.0
    lines: int = 3600
    quadrature: bool = True
    clock_hz: float | None = 80e6
    graduation_error_rad: float = 0.0
    angle_noise_rad: float = 0.0
    twist_noise_rad: float = 0.0
    pressure_phase_deg: float = 0.0
    pressure_offset_bar: float = 0.0
    pressure_noise_bar: float = 0.0
    load_ripple: float = 0.0
    load_ripple_order: float = 1.0
    channels: tuple[str, ...] = CHANNELS
    seed: int = 0

    def __post_init__(self) -> None:
        if self.rows not in ("edges", "time"):
            raise AcquisitionError(f"rows must be 'edges' or 'time', got {self.rows!r}")
        set_ = object.__setattr__
        set_(self, "row_deg", _number("row_deg", self.row_deg, 0.05, 1.0))
        if (isinstance(self.lines, bool) or not isinstance(self.lines, numbers.Integral)
                or not 100 <= self.lines <= 100000):
            raise AcquisitionError(f"lines = {self.lines!r} must be an integer from 100 to "
                                   "100000 (lines per revolution)")
        set_(self, "lines", int(self.lines))
        if not isinstance(self.quadrature, (bool, np.bool_)):
            raise AcquisitionError(f"quadrature must be True or False, got {self.quadrature!r}")
        set_(self, "quadrature", bool(self.quadrature))
        set_(self, "clock_hz", _number("clock_hz", self.clock_hz, 1e6, 1e10, allow_none=True))
        for name, hi in (("graduation_error_rad", 1e-3), ("angle_noise_rad", 1e-2),
                         ("twist_noise_rad", 1e-3), ("pressure_noise_bar", 5.0),
                         ("load_ripple", 1e3)):
            set_(self, name, _number(name, getattr(self, name), 0.0, hi))
        set_(self, "pressure_phase_deg",
             _number("pressure_phase_deg", self.pressure_phase_deg, -5.0, 5.0))
        set_(self, "pressure_offset_bar",
             _number("pressure_offset_bar", self.pressure_offset_bar, -5.0, 5.0))
        set_(self, "load_ripple_order",
             _number("load_ripple_order", self.load_ripple_order, 0.0, 50.0, lo_open=True))
        ch = self.channels
        if isinstance(ch, str):
            ch = (ch,)
        ch = tuple(ch)
        bad = [c for c in ch if c not in CHANNELS]
        if bad or len(set(ch)) != len(ch):
            raise AcquisitionError(f"channels = {self.channels!r}: each at most once, from "
                                   f"{', '.join(CHANNELS)}")
        set_(self, "channels", tuple(c for c in CHANNELS if c in ch))
        if (isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral)
                or not 0 <= self.seed < 2**63):
            raise AcquisitionError(f"seed = {self.seed!r} must be an integer from 0 to 2**63-1")
        set_(self, "seed", int(self.seed))
        if self.rows == "edges":
            edge = edge_spacing_deg(self)
            k = round(self.row_deg / edge)
            if k < 1 or abs(k * edge - self.row_deg) > 1e-9 * edge:
                allowed = [j * edge for j in range(1, int(1.0 / edge + 1e-9) + 1)
                           if j * edge >= 0.05 - 1e-12]
                shown = ", ".join(f"{a:g}" for a in allowed[:4])
                raise AcquisitionError(
                    f"row_deg = {self.row_deg:g} is not a multiple of the edge spacing "
                    f"{edge:g} deg ({self.lines} lines{', quadrature' if self.quadrature else ''}"
                    f"); allowed: {shown}, ... {allowed[-1]:g} deg" if allowed else
                    f"row_deg = {self.row_deg:g}: the edge spacing {edge:g} deg of "
                    f"{self.lines} lines exceeds 1 deg; use more lines or quadrature")

    @classmethod
    def ideal(cls, row_deg: float = 1.0) -> AcquisitionSettings:
        """Exact times, no errors or noise, rows on edges of a 3600-line disc."""
        return cls(rows="edges", row_deg=row_deg, clock_hz=None)

    @classmethod
    def realistic(cls, row_deg: float = 1.0, **changes: Any) -> AcquisitionSettings:
        """The realistic bench of issue 10's accuracy targets: 3600-line discs in
        quadrature at both ends, edges timed by an 80 MHz counter, twist noise 1e-7
        rad; no graduation error, pressure error or load ripple unless ``changes``
        set them (``changes`` override any field, e.g. ``pressure_phase_deg=0.1,
        pressure_offset_bar=0.1`` for the targets' second row)."""
        base = dict(rows="edges", row_deg=row_deg, lines=3600, quadrature=True,
                    clock_hz=80e6, twist_noise_rad=1e-7)
        base.update(changes)
        return cls(**base)

    @property
    def edges_per_rev(self) -> int:
        """Edges per revolution the counter decodes (4 lines with quadrature)."""
        return self.lines * (4 if self.quadrature else 1)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (``clock_hz`` None stays None; channels as a list)."""
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AcquisitionSettings:
        """Inverse of :meth:`to_dict`; unknown keys are errors, a missing
        ``clock_hz`` means None (TOML has no None)."""
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise AcquisitionError(f"unknown acquisition setting(s) {', '.join(sorted(unknown))}"
                                   f"; known: {', '.join(sorted(known))}")
        d = dict(data)
        d.setdefault("clock_hz", None)
        if "channels" in d:
            d["channels"] = tuple(d["channels"])
        return cls(**d)


def edge_spacing_deg(settings: AcquisitionSettings) -> float:
    """Angle between successive counted edges in deg: 360 / lines, or 90 / lines in
    quadrature."""
    return 360.0 / settings.edges_per_rev


def graduation_errors(settings: AcquisitionSettings) -> tuple[np.ndarray, np.ndarray]:
    """The two discs' edge-position errors, rad, shape (edges_per_rev,) each.

    Gear end then flywheel end; edge j of any revolution sits at ``j * 2 pi /
    edges_per_rev + err[j % edges_per_rev]``. These are the first draws of
    ``default_rng(settings.seed)``, so :func:`acquire` uses the same ones.
    """
    rng = np.random.default_rng(settings.seed)
    return _draw_graduation(rng, settings)


def _draw_graduation(rng, s: AcquisitionSettings):
    n = s.edges_per_rev
    return rng.normal(0.0, s.graduation_error_rad, n), rng.normal(0.0, s.graduation_error_rad, n)


def _crossings(spline: CubicSpline, t: np.ndarray, y: np.ndarray, targets: np.ndarray
               ) -> np.ndarray:
    """Times where the increasing interpolant ``spline`` (knots ``t``, values
    ``y``) reaches each of ``targets``: bracketing knots, then Newton steps kept
    inside the bracket (converged to 1e-15 rad)."""
    i = np.searchsorted(y, targets, side="right") - 1
    i = np.clip(i, 0, t.size - 2)
    ta, tb = t[i], t[i + 1]
    ya, yb = y[i], y[i + 1]
    x = ta + (targets - ya) / (yb - ya) * (tb - ta)
    ds = spline.derivative()
    for _ in range(20):
        f = spline(x) - targets
        step = f / ds(x)
        x = np.clip(x - step, ta, tb)
        if np.max(np.abs(f)) < 1e-15 * max(1.0, float(np.max(np.abs(targets)))):
            break
    return x


def _gas_model(plant, gas):
    """The absolute cylinder pressure model p(theta_throw) in Pa that simulate used."""
    from .gas import WiebeDieselPressure

    if gas is None:
        pcc = plant.params.crankcase_pressure
        return lambda th: np.full(np.shape(th), pcc)
    if isinstance(gas, str):
        if gas not in ("default", "motored"):
            raise AcquisitionError(f"gas must be None, 'default', 'motored' or a gas model, "
                                   f"got {gas!r}")
        return WiebeDieselPressure.for_engine(plant.params, firing=gas == "default")
    if not callable(gas):
        raise AcquisitionError(f"gas must be callable (theta in rad -> Pa), got {gas!r}")
    return gas


def _load_at(load, t: np.ndarray, motion=None) -> np.ndarray:
    """The load torque (N m) at times ``t``; a LoadModel also reads the rigid
    crank angle and speed, ``motion(t) -> (theta, theta_dot)``."""
    if isinstance(load, LoadModel):
        theta, theta_dot = motion(t)
        return np.array([load.torque(float(a), float(b), float(c))
                         for a, b, c in zip(t, theta, theta_dot, strict=True)])
    if callable(load):
        return np.array([float(load(float(x))) for x in t])
    return np.full(t.shape, float(load))


def _rigid_motion(plant, sim):
    """(theta(t), theta_dot(t)) of the run's rigid crank motion (rad, rad/s) by
    cubic Hermite interpolation of its dense states (the acquisition's own
    accuracy, see the module docstring)."""
    idx, w = plant.crank_projection()
    t_d = np.asarray(sim.t, dtype=float)
    th = np.asarray(sim.q, dtype=float)[:, idx] @ w
    thd = np.asarray(sim.v, dtype=float)[:, idx] @ w
    pos = CubicHermiteSpline(t_d, th, thd)
    vel = CubicSpline(t_d, thd)

    def motion(t):
        return pos(t), vel(t)

    return motion


def _started(load, plant, sim):
    """A LoadModel as ``simulate`` started it on this run (at its first sample)."""
    if not isinstance(load, LoadModel):
        return load
    idx, w = plant.crank_projection()
    return load.started(float(sim.t[0]), float(np.asarray(sim.q, dtype=float)[0, idx] @ w))


def acquire(sim: SimulationResult, settings: AcquisitionSettings, *, gas,
            load: float | Callable[[float], float], cycles: int | None = None,
            plant: CrankSlider | None = None, friction: bool | None = None,
            source: str = "simulated bench", with_truth: bool = True
            ) -> tuple[BenchRecord, TruthRecord | None]:
    """What a bench records from a dense sensor simulation, and the truth on its rows.

    Parameters
    ----------
    sim : SimulationResult
        A run with the states ``q``, ``v`` and, best, the sensor signals
        ``y1``, ``y2``, ``y3``, ``throw_angle`` (``outputs="sensors"``; what
        is missing is computed from ``q``), on a
        grid at most 0.2 crank deg apart (0.05 deg gives the accuracy in the
        module docstring). It must start at or before y1 = 0 (before the first
        line's actual position if it carries a graduation error) and run past the last
        row (``cycles`` x 720 deg plus one row and the graduation error).
    settings : AcquisitionSettings
    gas, load : as given to ``simulate`` for this run
        Gas model (absolute pressure in Pa of the throw angle in rad, or
        "default", "motored", None) and load (N m, positive resisting; a
        constant, a function of time in s, or a
        :class:`~crank_slider.load.LoadModel`, which reads the run's rigid
        crank motion: the record's ``T_load`` is then the torque the
        dynamometer applies. A LoadModel not yet started is started as
        ``simulate`` starts it, at the run's first sample).
    cycles : int, optional
        Engine cycles to record; default: all complete ones in the run.
    plant : CrankSlider, optional
        The simulated plant (default ``sim.plant``, if set).
    friction : bool, optional
        Whether the run had friction (default ``sim.meta["friction"]``).
    source : str
        Description kept in the records' ``source``.
    with_truth : bool
        Evaluate the truth (the plant's full signals at every row, which
        dominates the cost at fine rows); False returns None in its place.

    Returns
    -------
    BenchRecord, TruthRecord
        The truth's extras: ``t_edge`` (s, the true time of the row's edge or
        sample before clock quantisation), ``y1_line`` (rad, the actual
        angle of the row's edge, with its graduation error; nominal in time
        mode), and the plant's true ``y1``, ``y2``, ``y3``, ``y1_dot`` at the
        recorded times.
    """
    if not isinstance(settings, AcquisitionSettings):
        raise AcquisitionError(f"settings must be an AcquisitionSettings, got "
                               f"{type(settings).__name__}")
    plant = plant if plant is not None else getattr(sim, "plant", None)
    if plant is None:
        raise AcquisitionError("acquire needs the simulated plant: pass plant=...")
    kind = sim.meta.get("plant")
    if kind is not None and kind != plant.kind:
        raise AcquisitionError(f"plant is the {plant.kind} plant but sim ran the {kind} one "
                               "(the truth must come from the simulated plant)")
    if friction is None:
        friction = bool(sim.meta.get("friction", True))
    dense = _sensor_streams(plant, sim)
    load = _started(load, plant, sim)
    motion = _rigid_motion(plant, sim) if isinstance(load, LoadModel) else None
    t_d = np.asarray(sim.t, dtype=float)
    y1_d = dense["y1"]
    if t_d.size < 4:
        raise AcquisitionError(f"sim has {t_d.size} samples; a dense run is needed")
    if np.any(np.diff(y1_d) <= 0):
        raise AcquisitionError("sim: y1 does not increase at every sample (the engine "
                               "stalled or turned back); a forward-turning run is needed")
    step_deg = float(np.max(np.diff(y1_d))) / DEG
    if step_deg > MAX_DENSE_DEG:
        raise AcquisitionError(f"sim: samples up to {step_deg:.3g} crank deg apart; at most "
                               f"{MAX_DENSE_DEG} deg (0.05 recommended) for accurate edge times")
    s = settings
    row_rad = s.row_deg * DEG
    if cycles is None:
        cycles = int((y1_d[-1] - row_rad - 6 * s.graduation_error_rad) // CYCLE_RAD)
    if isinstance(cycles, bool) or not isinstance(cycles, numbers.Integral) or cycles < 1:
        raise AcquisitionError(f"cycles = {cycles!r} must be an integer >= 1 (the run "
                               f"covers {max(y1_d[-1], 0) / DEG:.1f} deg of y1)")
    n_rows = int(round(cycles * 720.0 / s.row_deg)) + 2  # 0 .. cycles*720 deg, plus one
    need = (n_rows - 1) * row_rad + 6 * s.graduation_error_rad
    if y1_d[-1] <= need:
        raise AcquisitionError(f"sim ends at y1 = {y1_d[-1] / DEG:.2f} deg; {cycles} cycle(s) "
                               f"at {s.row_deg:g} deg per row need it past {need / DEG:.2f} deg")

    rng = np.random.default_rng(s.seed)
    grad1, grad2 = _draw_graduation(rng, s)  # always drawn first: same seed, same discs
    first = grad1[0] if s.rows == "edges" else 0.0  # where the first row's line is
    # a run that starts on the first line (a paper case from theta = 0) is fine:
    # 1e-12 rad covers the round-off of an undeflected start
    if y1_d[0] > first + 1e-12:
        raise AcquisitionError(f"sim starts at y1 = {y1_d[0] / DEG:.4g} deg, after the first "
                               f"row's line at {first / DEG:.4g} deg; it must start at or "
                               "before 0 (gas-exchange TDC), where the record starts")
    spl = {k: CubicSpline(t_d, v) for k, v in dense.items()}
    k = np.arange(n_rows)
    if s.rows == "edges":
        e_rad = 2.0 * math.pi / s.edges_per_rev
        m = int(round(s.row_deg / edge_spacing_deg(s)))
        j = k * m
        nominal = j * e_rad
        line = nominal + grad1[j % s.edges_per_rev]
        t_edge = _crossings(spl["y1"], t_d, y1_d, line)
        t_rec = _quantise(t_edge, s.clock_hz)
        y1_nom = nominal
    else:
        t0, t1 = _crossings(spl["y1"], t_d, y1_d, np.array([0.0, cycles * CYCLE_RAD]))
        dt = row_rad * (t1 - t0) / (cycles * CYCLE_RAD)
        t_edge = t0 + k * dt
        if t_edge[-1] > t_d[-1]:
            raise AcquisitionError(f"sim ends at t = {t_d[-1]:.6g} s, before the last row "
                                   f"at {t_edge[-1]:.6g} s; simulate a little longer")
        t_rec = t_edge
        y1_nom = spl["y1"](t_rec)
        line = y1_nom.copy()
    if np.any(np.diff(t_rec) <= 0):
        raise AcquisitionError(f"clock_hz = {s.clock_hz} is too slow for rows "
                               f"{s.row_deg:g} deg apart at this speed (two rows fall on one "
                               "clock tick)")

    # noise: drawn in a fixed order whatever the channels, so that recording one
    # more channel leaves the others' noise unchanged
    n1 = rng.normal(0.0, s.angle_noise_rad, n_rows)
    n2 = rng.normal(0.0, s.angle_noise_rad, n_rows)
    n3 = rng.normal(0.0, s.twist_noise_rad, n_rows)
    npr = rng.normal(0.0, s.pressure_noise_bar, n_rows) * PA_PER_BAR

    y1 = y1_nom + n1
    if s.rows == "edges":
        y2 = _flywheel_counter(spl["y2"], t_d, dense["y2"], grad2, s, t_rec) + n2
    else:
        y2 = spl["y2"](t_rec) + n2
    y3 = spl["y3"](t_edge) + n3
    gas_model = _gas_model(plant, gas)
    throw = spl["throw_angle"](t_edge)
    p_true_sampled = np.asarray(gas_model(throw - s.pressure_phase_deg * DEG), dtype=float)
    p_cyl = p_true_sampled + s.pressure_offset_bar * PA_PER_BAR + npr
    t_load = _load_at(load, t_edge, motion) + s.load_ripple * np.sin(
        s.load_ripple_order * spl["y1"](t_edge))
    opt = {"y2": y2, "y3": y3, "t_load": t_load}
    bench = BenchRecord(t_rec, y1, p_cyl, **{c: opt[c] for c in s.channels}, source=source)

    if not with_truth:
        return bench, None
    truth = _truth(plant, sim, t_d, t_rec, gas, load, friction)
    truth = TruthRecord(
        t_rec, truth["theta"], truth["theta_dot"], truth["theta_ddot"], truth["T_f"],
        truth["p_gas"] + plant.params.crankcase_pressure, _load_at(load, t_rec, motion),
        q=np.column_stack([truth[f"q{i}"] for i in (1, 2, 3)]) if "q3" in truth else None,
        extra={"t_edge": t_edge, "y1_line": line, "y1": truth["y1"], "y2": truth["y2"],
               "y3": truth["y3"], "y1_dot": truth["y1_dot"]},
        source=f"{source} (truth)")
    return bench, truth


def _sensor_streams(plant, sim) -> dict[str, np.ndarray]:
    """y1, y2, y3 and the throw angle at the dense samples (rad): the run's own
    signals, or from its states where it lacks them (``outputs="all"`` has no
    ``throw_angle``)."""
    names = ("y1", "y2", "y3", "throw_angle")
    if sim.q is None or len(sim.t) != len(sim.q):
        raise AcquisitionError("sim must hold its joint states q and v at every sample")
    out = {k: np.asarray(sim.signals[k], dtype=float) for k in names if k in sim.signals}
    if len(out) < len(names):
        q = np.asarray(sim.q, dtype=float)
        ys = np.array([plant.sensors(qi) for qi in q]).reshape(-1, 3)
        for i, k in enumerate(names[:3]):
            out.setdefault(k, ys[:, i])
        out.setdefault("throw_angle", np.array([plant.throw_angle(qi) for qi in q]))
    return {k: out[k] for k in names}


def _quantise(t: np.ndarray, clock_hz: float | None) -> np.ndarray:
    """Edge times floored to the counter clock (the count of whole ticks since t = 0)."""
    if clock_hz is None:
        return t.copy()
    return np.floor(t * clock_hz) / clock_hz


def _flywheel_counter(spline, t_d, y2_d, grad2, s: AcquisitionSettings, t_rec):
    """Flywheel-end angle at ``t_rec`` as its counter gives it: the nominal angles of
    its edges, linearly interpolated between their quantised times."""
    if np.any(np.diff(y2_d) <= 0):
        raise AcquisitionError("sim: y2 does not increase at every sample")
    e_rad = 2.0 * math.pi / s.edges_per_rev
    lo = math.ceil((y2_d[0] + 6 * s.graduation_error_rad) / e_rad)
    hi = math.floor((y2_d[-1] - 6 * s.graduation_error_rad) / e_rad)
    j = np.arange(lo, hi + 1)
    nominal = j * e_rad
    t_edges = _quantise(_crossings(spline, t_d, y2_d, nominal + grad2[j % s.edges_per_rev]),
                        s.clock_hz)
    if t_rec[0] < t_edges[0] or t_rec[-1] > t_edges[-1]:
        raise AcquisitionError("sim: the flywheel encoder has no edge before the first or "
                               "after the last row; simulate a little longer at both ends")
    return np.interp(t_rec, t_edges, nominal)


def _truth(plant, sim, t_d, t_rec, gas, load, friction) -> dict:
    """Plant signals at ``t_rec`` from states interpolated between the dense samples."""
    from .simulate import evaluate_signals

    q_d, v_d = np.asarray(sim.q, dtype=float), np.asarray(sim.v, dtype=float)
    q = CubicHermiteSpline(t_d, q_d, v_d, axis=0)(t_rec)
    v = CubicSpline(t_d, v_d, axis=0)(t_rec)
    return evaluate_signals(plant, t_rec, q, v, gas=gas, load=load, friction=friction)


def _check_speed(rpm) -> float:
    if isinstance(rpm, bool) or not isinstance(rpm, numbers.Real) or not (
            math.isfinite(rpm) and 50.0 <= rpm <= 10000.0):
        raise AcquisitionError(f"rpm = {rpm!r} is outside the plausible 50 .. 10000 rpm")
    return float(rpm)


def simulate_bench(params: EngineParameters, *, rpm: float, load, cycles: int,
                   settings: AcquisitionSettings, progress: bool = False,
                   plant: CrankSlider | None = None, gas="default", lead_deg: float = 5.0,
                   dense_deg: float = DENSE_DEG
                   ) -> tuple[BenchRecord, TruthRecord, SimulationResult]:
    """Simulate the elastic plant and record it as a bench would.

    Parameters
    ----------
    params : EngineParameters
    rpm : float
        Initial crank speed in rpm [50, 10000] (the engine then runs freely
        under the gas and load torques).
    load : float, callable or LoadModel
        Load torque in N m, positive resisting (|load| < 1e4), a function of
        time in s, or a :class:`~crank_slider.load.LoadModel` (e.g.
        ``Dynamometer(omega_set, t0_load)`` to hold the speed; it is started
        at the run's start, ``lead_deg`` before the record, and the
        record's ``T_load`` is the torque it applies).
    cycles : int
        Complete 720-deg engine cycles in the record [1, 1000].
    settings : AcquisitionSettings
    progress : bool
        Show the simulation's progress bar.
    plant : CrankSlider, optional
        The plant to run (default: the elastic ``CrankSlider(params)``).
    gas : "default", "motored", None or callable
        Cylinder pressure, as for ``simulate`` (default: the firing diesel).
    lead_deg : float
        Crank degrees simulated before the record's first row (at y1 = 0,
        gas-exchange TDC) [1, 360]; the run starts there with ``simulate``'s
        default start (stiff lumped modes quasi-static, the modes below 3 kHz
        from zero deflection), so part of their start-up ringing is inside
        the record: score over a later cycle.
    dense_deg : float
        Step of the dense sensor output, crank deg at the initial speed
        (0, 0.2]; the interpolation accuracy of the default is in the module
        docstring.

    Returns
    -------
    BenchRecord, TruthRecord, SimulationResult
        The record, its truth, and the dense run (sensors only).
    """
    from .plant import CrankSlider
    from .simulate import simulate

    rpm = _check_speed(rpm)
    if not callable(load) and not isinstance(load, LoadModel):
        _number("load", load, -1e4, 1e4)
    if isinstance(cycles, bool) or not isinstance(cycles, numbers.Integral) or not (
            1 <= cycles <= 1000):
        raise AcquisitionError(f"cycles = {cycles!r} must be an integer from 1 to 1000")
    lead = _number("lead_deg", lead_deg, 1.0, 360.0) * DEG
    dense = _number("dense_deg", dense_deg, 0.0, MAX_DENSE_DEG, lo_open=True) * DEG
    if not isinstance(settings, AcquisitionSettings):
        raise AcquisitionError("settings must be an AcquisitionSettings")
    plant = plant if plant is not None else CrankSlider(params)
    omega = rpm * RPM
    # one start for the whole run (the pieces below restart simulate)
    load = load.started(0.0, -lead) if isinstance(load, LoadModel) else load
    load_text = _load_text(load)
    # y1 must pass the last row, the flywheel its last edge: 3 deg of margin
    goal = cycles * CYCLE_RAD + settings.row_deg * DEG + 3.0 * DEG
    dt = dense / omega
    pieces: list[SimulationResult] = []
    t_a, state, theta_a = 0.0, None, -lead
    for _ in range(20):
        remaining = goal - theta_a
        # the speed may drift: ask for 5 % more time than at the current speed
        t_b = t_a + 1.05 * remaining / omega
        n = int(math.ceil((t_b - t_a) / dt))
        t_eval = t_a + dt * np.arange(0 if state is None else 1, n + 1)
        t_eval = t_eval[t_eval <= t_b]
        res = simulate(plant, (t_a, float(t_eval[-1])), theta0=-lead, theta_dot0=omega,
                       gas=gas, load=load, t_eval=t_eval, outputs="sensors",
                       progress=progress, state0=state)
        if not res.success:
            hint = (f" before {cycles} cycle(s): lower the load ({load_text}) or raise rpm"
                    if getattr(res, "status", None) == -2 else "")
            raise AcquisitionError(f"simulation failed: {res.message}{hint}")
        pieces.append(res)
        theta_a = float(res.y1[-1])
        t_a = float(res.t[-1])
        omega = float((res.y1[-1] - res.y1[-2]) / (res.t[-1] - res.t[-2]))
        if theta_a >= goal:
            break
        if omega < 50 * RPM:
            raise AcquisitionError(f"the engine slowed below 50 rpm (to {omega / RPM:.0f} rpm) "
                                   f"before {cycles} cycle(s): lower the load ({load_text}) "
                                   "or raise rpm")
        state = (res.q[-1], res.v[-1])
    sim = pieces[0] if len(pieces) == 1 else _concatenate(pieces)
    bench, truth = acquire(sim, settings, gas=gas, load=load, cycles=cycles, plant=plant,
                           source=f"simulated bench, {rpm:g} rpm, load {load_text}")
    return bench, truth, sim


def bench_settings(params: EngineParameters, settings: AcquisitionSettings, *, rpm: float,
                   load, cycles: int, gas="default", **more: Any) -> dict[str, Any]:
    """The ``settings`` table :func:`~crank_slider.records.write_bench_pair` writes to
    ``settings.toml`` for a simulated record.

    Returns ``{"run": {...}, "acquisition": {...}, "engine": {...}}``: the run's
    initial speed (``rpm``), load (``load_N_m``, or "function of time"), cycles,
    gas model name, seed and ``more``; every acquisition setting
    (:meth:`AcquisitionSettings.to_dict`; ``clock_hz`` left out when None);
    the engine parameters (:meth:`EngineParameters.to_dict`, SI units).
    """
    if isinstance(load, LoadModel):
        load_value = describe_load(load)
    else:
        load_value = "function of time" if callable(load) else float(load)
    run = {"rpm": float(rpm), "load_N_m": load_value,
           "cycles": int(cycles), "gas": gas if isinstance(gas, str) or gas is None
           else type(gas).__name__, "seed": settings.seed, **more}
    return {"run": run, "acquisition": settings.to_dict(), "engine": params.to_dict()}


def _load_text(load) -> str:
    if isinstance(load, LoadModel):
        d = load.describe()
        return ", ".join(f"{k} {v}" for k, v in d.items())
    return f"{load!r} N m"


def _concatenate(pieces: list[SimulationResult]) -> SimulationResult:
    """One result from consecutive runs (the later ones continue the earlier)."""
    first = pieces[0]
    signals = {k: np.concatenate([p.signals[k] for p in pieces]) for k in first.signals
               if not k.startswith("work_")}
    stats = dict(first.stats)
    for key in ("nfev", "njev", "nlu", "chunks", "wall_time"):
        if key in stats:
            stats[key] = sum(p.stats.get(key, 0) for p in pieces)
    return replace(first, t=np.concatenate([p.t for p in pieces]),
                   q=np.vstack([p.q for p in pieces]), v=np.vstack([p.v for p in pieces]),
                   signals=signals, stats=stats, meta=dict(first.meta, pieces=len(pieces)))
