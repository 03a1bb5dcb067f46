"""Time simulation of a :class:`~crank_slider.plant.CrankSlider`, shaped like ``solve_ivp``.

The state is the joint state (q, v) of the Pinocchio model plus the work done
by each applied force (for energy balances). Accelerations come from
Pinocchio's ``constraintDynamics`` with Baumgarte stabilisation; in addition
the state is projected back onto the closures (positions by Newton,
velocities onto the null space) at the end of every chunk of
``project_every`` crank degrees, and the solver is restarted there. The
largest closure residual seen at the output samples is reported.

Integrator (rigid plant): DOP853, explicit 8th order. The rigid mechanism is
not stiff; measured on these machines it needed fewer right-hand sides at
rtol 1e-10 than Radau or BDF, which also damp oscillations numerically
(CONVENTIONS.md). Full elastic plant: Radau with the modal Jacobian, its step
loop compiled (:class:`~crank_slider.integrators.CompiledRadau`; ``solve_ivp``
options passed to ``simulate`` select scipy's Radau instead; see
:attr:`CrankSlider.default_integrator`). Any ``solve_ivp`` method, or any
object with the :class:`~crank_slider.integrators.Integrator` interface, can
be passed as ``method``: the right-hand side and its Jacobian are
:class:`~crank_slider.dynamics.PlantODE`, not a closure in here.

Runs end as failures, never as "completed", when the crank stalls or
reverses (``min_speed_fraction``) or the right-hand-side / wall-clock budget
(``max_nfev``, ``max_wall_time``) is spent; ``events`` stop them as in
``solve_ivp``.
"""

from __future__ import annotations

import functools
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from threadpoolctl import ThreadpoolController

from .dynamics import (
    STATIC_ABOVE_HZ,
    WORK_NAMES,
    BudgetExceeded,
    Forcing,
    PlantODE,
    initial_deflection,
)
from .integrators import Integrator, as_integrator
from .load import LoadModel, describe_load
from .plant import FRICTION_TERMS

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider

__all__ = ["simulate", "evaluate_signals", "SimulationResult", "SimulationError",
           "signal_unit", "WORK_NAMES", "MIN_SPEED_FRACTION"]

LoadSpec = float | Callable[[float], float] | LoadModel


class SimulationError(ValueError):
    """Bad input to :func:`simulate` (the message names the argument)."""



# SI unit of each signal: by exact name, then by prefix (angles: theta, the
# sensors y1..y3, the throw angle and the modal coordinates q1, q2, ... in rad)
_UNITS = {"piston_position": "m", "piston_velocity": "m/s", "p_gas": "Pa",
          "gas_torque": "N m", "load_torque": "N m", "kinetic_energy": "J",
          "potential_energy": "J", "constraint_residual": "m", "solver_iterations": "",
          "throw_angle": "rad"}
_UNIT_PREFIXES = (("T_", "N m"), ("Q_", "N m"), ("F_", "N"), ("work_", "J"))
_ANGLES = re.compile(r"^(theta|y\d+|q\d+)(_dot|_ddot)?$")


def signal_unit(name: str) -> str:
    """SI unit of a signal of :class:`SimulationResult` ("" if dimensionless).

    Raises KeyError for a name that is not one of its signals' names.
    """
    if name in _UNITS:
        return _UNITS[name]
    for prefix, unit in _UNIT_PREFIXES:
        if name.startswith(prefix):
            return unit
    m = _ANGLES.match(name)
    if m:
        return {None: "rad", "_dot": "rad/s", "_ddot": "rad/s^2"}[m.group(2)]
    raise KeyError(f"no unit known for signal {name!r}")


@dataclass
class SimulationResult:
    """Result of :func:`simulate`.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times in s.
    q, v : ndarray, shape (n, nq), (n, nv)
        Joint positions and velocities of the Pinocchio model (rows are samples).
    signals : dict of str -> ndarray, shape (n,)
        Named signals, also readable as attributes (``res.theta``):
        ``theta`` (rad, cumulative), ``theta_dot`` (rad/s), ``theta_ddot``
        (rad/s^2) of the rigid crank motion; ``piston_position`` (m from the
        crank axis), ``piston_velocity`` (m/s); ``p_gas`` (pressure difference
        across the piston, Pa); ``gas_torque``, ``load_torque`` (N m on the
        crank rotation, load negative when resisting); ``T_f`` (friction torque
        on the crank rotation, N m, negative while friction resists forward
        rotation); ``T_<term>`` for each friction term (its torque on the crank
        rotation) and ``F_<term>`` for the piston forces (N, along I) and
        ``Q_<term>`` for the torques (N m) themselves; ``kinetic_energy``,
        ``potential_energy`` (J); ``work_<force>`` (J, work done since t0);
        ``constraint_residual`` (largest closure position error, m).
    success : bool
        ``status >= 0``.
    message : str
        What ended the run; for a failure, its time and state.
    status : int
        0 completed, 1 stopped by a terminal event, -1 solver failure, -2
        stall or reversal of the crank, -3 budget (right-hand sides or wall
        time) exceeded, -4 interrupted.
    t_events, y_events : list of ndarray
        Per event passed to :func:`simulate`: the times (k,) in s and the
        states (k, nq + nv + len(WORK_NAMES)) of its zeros, as in ``solve_ivp``.
    stats : dict
        ``nfev``, ``njev``, ``nlu``, ``chunks``, ``nproj`` (steps after which
        the integrator projected the state onto the closures), ``max_solver_iterations`` (over
        every right-hand side, including the trial stages of rejected steps,
        where an explicit method's state can be far off the closures),
        ``max_solver_iterations_on_trajectory`` (at the output samples),
        ``max_constraint_residual`` (m), ``wall_time`` (s), ``method``, ``rtol``, ``atol``.
    meta : dict
        Inputs worth keeping (plant kind, initial speed, load description).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    signals: dict[str, np.ndarray]
    success: bool
    message: str
    stats: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    status: int = 0
    t_events: list[np.ndarray] = field(default_factory=list)
    y_events: list[np.ndarray] = field(default_factory=list)

    def __getattr__(self, name: str) -> np.ndarray:
        signals = self.__dict__.get("signals", {})
        if name in signals:
            return signals[name]
        raise AttributeError(f"SimulationResult has no signal {name!r}; "
                             f"signals: {', '.join(sorted(signals))}")

    def __dir__(self):
        return list(super().__dir__()) + list(self.signals)

    @property
    def energy(self) -> np.ndarray:
        """Mechanical energy (kinetic + potential) in J."""
        return self.signals["kinetic_energy"] + self.signals["potential_energy"]

    def to_pandas(self):
        """A DataFrame indexed by time (s) with one column per signal."""
        import pandas as pd

        df = pd.DataFrame(self.signals, index=pd.Index(self.t, name="t"))
        return df

    def save(self, path: str | Path) -> None:
        """Save to a NumPy ``.npz`` file (written atomically)."""
        import json
        import os
        import tempfile

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".npz", dir=path.parent)
        os.close(fd)
        try:
            np.savez_compressed(
                tmp, t=self.t, q=self.q, v=self.v,
                **{f"signal__{k}": val for k, val in self.signals.items()},
                **{f"tevent__{i}": val for i, val in enumerate(self.t_events)},
                **{f"yevent__{i}": val for i, val in enumerate(self.y_events)},
                header=np.array(json.dumps({"success": self.success, "message": self.message,
                                            "stats": self.stats, "meta": self.meta,
                                            "status": self.status}, default=str)))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | Path) -> SimulationResult:
        """Load a result written by :meth:`save`."""
        import json

        with np.load(Path(path), allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            signals = {k[len("signal__"):]: z[k] for k in z.files if k.startswith("signal__")}
            n_ev = sum(1 for k in z.files if k.startswith("tevent__"))
            return cls(z["t"], z["q"], z["v"], signals, bool(header["success"]),
                       header["message"], header["stats"], header["meta"],
                       status=int(header.get("status", 0 if header["success"] else -1)),
                       t_events=[z[f"tevent__{i}"] for i in range(n_ev)],
                       y_events=[z[f"yevent__{i}"] for i in range(n_ev)])

    def plot(self, names=("theta_dot", "T_f"), *, ax=None):
        """Plot some signals against crank angle in degrees, each labelled with
        its unit (:func:`signal_unit`); returns the axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(len(names), 1, sharex=True, squeeze=False,
                                 figsize=(7, 2.2 * len(names)))
            ax = ax[:, 0]
        deg = np.degrees(self.signals["theta"])
        for a, n in zip(ax, names, strict=False):
            a.plot(deg, self.signals[n], lw=1)
            unit = signal_unit(n)
            a.set_ylabel(f"{n} ({unit})" if unit else n)
            a.grid(True, alpha=0.3)
        ax[-1].set_xlabel("crank angle (deg)")
        return ax


RTOL_RANGE = (1e-13, 0.1)  # accepted rtol of simulate: round-off floor .. no step control


def _check_float(name: str, value, *, positive=False, nonzero=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise SimulationError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise SimulationError(f"{name} must be finite, got {value!r}")
    if positive and value <= 0:
        raise SimulationError(f"{name} must be > 0, got {value!r}")
    if nonzero and value == 0:
        raise SimulationError(f"{name} must be nonzero (rad/s), got 0")
    return value


_BLAS = None


def _blas_controller() -> ThreadpoolController:
    """One ThreadpoolController for the process, made at the first run: finding the
    loaded BLAS libraries took 6-13 ms a call (threadpool_limits does it every time),
    a tenth of a reduced-plant cycle's real-time budget; BLAS is loaded with numpy
    and scipy, before any run."""
    global _BLAS
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    return _BLAS


def _one_blas_thread(fn):
    """``fn`` (a public entry: :func:`simulate`, :func:`evaluate_signals`) run under one
    BLAS thread, held for the whole call. The plant's dense algebra is small (52 x 52 at
    most): the start's, the integration loop's, the output signals' (the force kernel's
    small dot products). A second OpenBLAS thread doubled the signals' cost on 2 loaded
    cores and, taken by the start's algebra, spun ~60 ms into the loop (a second core's
    CPU, 0.13 s of a 0.72 s cycle); one limit for the call replaces the three the
    phases took each. The limit is process-wide (threadpoolctl) and, with the OpenBLAS
    that numpy and scipy ship here, does not show in a call made from another thread
    than the main one (measured: 2 threads reported inside it): threaded callers should
    pin BLAS themselves (``threadpoolctl.threadpool_limits(1)``)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _blas_controller().limit(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    # functools.wraps leaves the keyword-only defaults behind: callers read them
    wrapper.__kwdefaults__ = fn.__kwdefaults__
    return wrapper


def _resolve_gas(plant: CrankSlider, gas):
    from .gas import GasModel, WiebeDieselPressure

    if gas is None:
        return None
    if isinstance(gas, str):
        if gas in ("default", "motored"):
            # built once per plant (its closed-cycle integration took 89 ms,
            # 16 % of a 1432 rpm cycle's budget at 0.15 x real time); the
            # trace is a function of the plant's parameters only
            cache = plant.__dict__.setdefault("_gas_cache", {})
            if gas not in cache:
                cache[gas] = WiebeDieselPressure.for_engine(plant.params,
                                                            firing=gas == "default")
            return cache[gas]
        raise SimulationError(f"gas must be None, 'default', 'motored' or a gas model, got {gas!r}")
    if not isinstance(gas, GasModel) and not callable(gas):
        raise SimulationError(f"gas must be callable (theta in rad -> Pa), got {gas!r}")
    return gas


STATUS_COMPLETED = 0
STATUS_EVENT = 1
STATUS_SOLVER_FAILED = -1
STATUS_STALLED = -2
STATUS_BUDGET = -3
STATUS_INTERRUPTED = -4

#: default of ``min_speed_fraction``: a run whose crank speed falls below this
#: share of the initial speed has stalled (an engine does not slow to a tenth
#: of its speed within a simulated run without something being wrong)
MIN_SPEED_FRACTION = 0.1


def _auto_budget(span_deg: float) -> tuple[int, float]:
    """(max_nfev, max_wall_time in s) for a run of ``span_deg`` crank degrees at the
    initial speed: 20,000 right-hand sides + 2,000 per degree and 60 s + 0.25 s
    per degree (about 20 times what the elastic plant needs from a zero start)."""
    return int(20_000 + 2_000 * span_deg), 60.0 + 0.25 * span_deg


@_one_blas_thread
def simulate(plant: CrankSlider, t_span: tuple[float, float], *, theta0: float = 0.0,
             theta_dot0: float, gas="default", load: LoadSpec = 0.0, friction: bool = True,
             t_eval: np.ndarray | None = None, output_step_deg: float = 1.0,
             method: str | Integrator | None = None, rtol: float | None = None,
             atol: float | None = None,
             project_every_deg: float | None = None, progress: bool | None = None,
             state0: tuple[np.ndarray, np.ndarray] | None = None,
             outputs: str = "all", events=None,
             min_speed_fraction: float | None = MIN_SPEED_FRACTION,
             max_nfev: int | str | None = "auto", max_wall_time: float | str | None = "auto",
             start: str = "stiff-static", static_above_hz: float = STATIC_ABOVE_HZ,
             **options) -> SimulationResult:
    """Simulate the plant over ``t_span``.

    Parameters
    ----------
    plant : CrankSlider
        Rigid or elastic plant.
    t_span : (float, float)
        Start and end time in s.
    theta0 : float
        Initial crank angle in rad (0 = gas-exchange TDC, firing TDC at 2 pi).
    theta_dot0 : float
        Initial crank speed in rad/s (73.3 rad/s = 700 rpm). Nonzero.
    gas : None, "default", "motored" or callable
        Cylinder absolute pressure model p(theta) in Pa (theta the crank
        throw angle in rad); the piston sees its difference from the
        crankcase pressure. "default": the built-in firing diesel
        (:class:`~crank_slider.gas.WiebeDieselPressure` for this engine);
        "motored": the same without combustion; None: no gas force.
    load : float, callable or LoadModel
        Load torque in N m at the flywheel, positive resisting rotation;
        a constant, a function of time t (s), or a
        :class:`~crank_slider.load.LoadModel` of time and the rigid crank
        angle and speed (:class:`~crank_slider.load.Dynamometer`,
        :class:`~crank_slider.load.LoadStep`), started (``LoadModel.started``)
        at ``t_span[0]`` and the initial crank angle unless already started.
    friction : bool
        Apply the Table 1 friction model (switch off for energy checks).
    t_eval : ndarray, optional
        Output times in s; default every ``output_step_deg`` degrees of crank
        angle at the initial speed, and t_span[1]. The reduced plant's default
        RK4 picks each chunk's step from these times (``align_outputs``,
        ``stats["aligned_steps"]``), so its trajectory depends on the output
        grid, by ~2.5e-4 of the modal amplitudes at 1432 rpm.
    method : str or Integrator, optional
        A :func:`scipy.integrate.solve_ivp` method name, or any object with
        the :class:`~crank_slider.integrators.Integrator` interface (e.g.
        ``SolveIvp("Radau", jacobian="finite-difference")``). Default: the
        plant's :attr:`~crank_slider.plant.CrankSlider.default_integrator`
        (rigid: DOP853 at rtol 1e-10; elastic: Radau at rtol 1e-4; reduced elastic,
        ``reduction="modal"``: fixed-step RK4, see there).
    rtol, atol, **options
        Tolerances and options of the integrator (``**options`` go to
        ``solve_ivp`` when ``method`` is a name). ``rtol`` between 1e-13 and
        0.1 (``RTOL_RANGE``). ``atol`` defaults to ``rtol`` times the state's
        scale, 1e-3 rad or m.
    project_every_deg : float, optional
        Crank angle between projections onto the closures (and solver
        restarts), degrees at the initial speed. Default: the plant's
        :attr:`~crank_slider.plant.CrankSlider.default_projection_deg` (30
        for the rigid plant, 90 for the elastic ones).
    progress : bool, optional
        Show a progress bar in crank degrees (default: when the run is
        longer than 20 crank revolutions); it stays on screen at the end.
    state0 : (q, v), optional
        Initial joint state instead of (theta0, theta_dot0) and ``start``;
        it is projected onto the closures.
    start : {"stiff-static", "static", "zero"}
        Initial elastic deflection of the elastic plant
        (:func:`~crank_slider.dynamics.initial_deflection`). "stiff-static"
        (default): the lumped modes above ``static_above_hz`` (3 kHz) start
        at their quasi-static deflection under the initial forces, the modes
        below from zero deflection (the paper's eq. 29 for the modes it
        models); the stiff modes then do not ring, which cut the cost of the
        first 60 degrees by 3.7 x (issue 12). "static": every elastic mode
        quasi-static. "zero": no deflection at all (the behaviour before
        issue 12: every lumped mode rings from the first instant).
    static_above_hz : float
        The split frequency of "stiff-static", Hz.
    outputs : {"all", "sensors"}
        "all": every signal at every output time. "sensors": only the
        sensor angles ``y1``, ``y2``, ``y3``, the ``throw_angle`` (rad, where
        the gas pressure is indexed) and the works, for
        dense sensor streams; :func:`evaluate_signals` computes the rest at
        any subset of the samples afterwards.
    events : callable or list of callables, optional
        As in ``solve_ivp``: functions ``g(t, y)`` of the state vector
        ``y = (q, v, works)`` with optional ``terminal`` and ``direction``
        attributes; :mod:`crank_slider.events` builds them on crank angle
        and speed (e.g. "N engine cycles"). Their zeros are returned in
        ``t_events`` and ``y_events``; after a terminal event the last
        output sample is the event state and ``status`` is 1.
    min_speed_fraction : float or None
        Stall guard: the run ends as a failure (``success`` False,
        ``status`` -2) when the crank speed falls below this fraction of
        ``|theta_dot0|`` (0: when it passes through zero, a reversal).
        Default 0.1. None switches the guard off.
    max_nfev, max_wall_time : int / float, "auto" or None
        Budget guard: right-hand sides and wall-clock seconds allowed; past
        either the run ends as a failure (``status`` -3) with what was
        computed so far. "auto": in proportion to the span in crank degrees
        at the initial speed, 20,000 + 2,000 per degree and 60 s + 0.25 s
        per degree. None switches that guard off.

    Returns
    -------
    SimulationResult
        ``status``: 0 completed, 1 a terminal event, -1 the solver failed,
        -2 stall or reversal of the crank, -3 the budget was exceeded, -4
        interrupted (Ctrl-C; the result holds what was computed so far).
        ``success`` is ``status >= 0``; ``message`` names the time and
        state of a failure.
    """
    t0 = _check_float("t_span[0]", t_span[0])
    t1 = _check_float("t_span[1]", t_span[1])
    if not t1 > t0:
        raise SimulationError(f"t_span must be increasing (t_end > t_start), got {t_span!r}")
    theta0 = _check_float("theta0", theta0)
    theta_dot0 = _check_float("theta_dot0", theta_dot0, nonzero=True)
    default_method, default_rtol = plant.default_integrator
    if method is None and options and getattr(default_method, "name", None) == "Radau":
        # solve_ivp options (first_step, max_step, ...) are for scipy's Radau: the full
        # plant's default then runs as before CompiledRadau, with its step projection
        default_method = "Radau"
    if method is None and isinstance(default_method, str):
        step_tol = getattr(plant, "default_step_projection_tol", None)
        if step_tol is not None and default_method == "Radau":
            options = {"project_tol": step_tol, **options}
    method = default_method if method is None else method
    rtol = _check_float("rtol", default_rtol if rtol is None else rtol, positive=True)
    if not RTOL_RANGE[0] <= rtol <= RTOL_RANGE[1]:
        # below ~100 eps the error estimates are round-off (scipy floors rtol there with a
        # warning; the compiled loops would run on at the precision limit); above 0.1 no
        # step control is left
        raise SimulationError(f"rtol must be between {RTOL_RANGE[0]:g} and {RTOL_RANGE[1]:g} "
                              f"(relative tolerance of the integrator), got {rtol!r}")
    output_step_deg = _check_float("output_step_deg", output_step_deg, positive=True)
    if project_every_deg is None:
        project_every_deg = plant.default_projection_deg
    project_every_deg = _check_float("project_every_deg", project_every_deg, positive=True)
    if outputs not in ("all", "sensors"):
        raise SimulationError(f"outputs must be 'all' or 'sensors', got {outputs!r}")
    if start not in ("stiff-static", "static", "zero"):
        raise SimulationError("start must be 'stiff-static', 'static' or 'zero', "
                              f"got {start!r}")
    static_above_hz = _check_float("static_above_hz", static_above_hz, positive=True)
    if min_speed_fraction is not None:
        min_speed_fraction = _check_float("min_speed_fraction", min_speed_fraction)
        if not 0.0 <= min_speed_fraction < 1.0:
            raise SimulationError("min_speed_fraction must be in [0, 1) (a fraction of the "
                                  f"initial speed) or None, got {min_speed_fraction!r}")
    try:
        integrator = as_integrator(method, options)
    except (TypeError, ValueError) as exc:
        raise SimulationError(str(exc)) from None
    if isinstance(load, LoadModel):
        if state0 is None:
            theta_start = theta0
        else:
            idx, w = plant.crank_projection()
            q_start = plant.project_position(np.asarray(state0[0], dtype=float))
            theta_start = float(w @ q_start[idx])
        load_fn = load.started(t0, theta_start)
        load_desc = describe_load(load_fn)
    elif callable(load):
        load_fn = load
        load_desc = getattr(load, "__name__", "function of time")
    else:
        c = _check_float("load", load)
        load_fn = None
        load_desc = c
    gas_model = _resolve_gas(plant, gas)
    pcc = plant.params.crankcase_pressure
    user_events = _check_events(events)

    omega = abs(theta_dot0)
    span_deg = math.degrees((t1 - t0) * omega)
    auto_nfev, auto_wall = _auto_budget(span_deg)
    max_nfev = _budget("max_nfev", max_nfev, auto_nfev, integer=True)
    max_wall_time = _budget("max_wall_time", max_wall_time, auto_wall, integer=False)

    nq, nv = plant.nq, plant.nv
    nw = len(WORK_NAMES)
    forcing = Forcing(gas_model, pcc, load_fn if load_fn is not None else load_desc, friction)
    ode = PlantODE(plant, forcing, max_nfev=max_nfev, max_wall_time=max_wall_time)
    start_info = None
    if state0 is None:
        q, v = plant.initial_state(theta0, theta_dot0)
        q, v, start_info = initial_deflection(ode, t0, q, v, start=start,
                                              static_above_hz=static_above_hz)
    else:
        q = plant.project_position(np.asarray(state0[0], dtype=float))
        v = plant.project_velocity(q, np.asarray(state0[1], dtype=float))
    y0 = np.concatenate([q, v, np.zeros(nw)])
    if atol is None:
        atol = rtol * 1e-3
    atol_vec = np.full(y0.size, float(atol))
    atol_vec[nq:nq + nv] = float(atol) * max(1.0, abs(theta_dot0))
    atol_vec[nq + nv:] = float(atol) * 1e3  # works in J

    if t_eval is None:
        dt_out = math.radians(output_step_deg) / omega
        t_eval = np.arange(t0, t1 + 0.5 * dt_out, dt_out)
        t_eval = t_eval[t_eval <= t1 + 1e-12 * max(1.0, abs(t1))]
        t_eval[-1] = min(t_eval[-1], t1)
        if t_eval[-1] < t1 - 1e-9 * dt_out:  # the span is not a whole number of steps
            t_eval = np.append(t_eval, t1)
    else:
        t_eval = np.asarray(t_eval, dtype=float)
        if t_eval.ndim != 1 or t_eval.size == 0 or not np.all(np.isfinite(t_eval)):
            raise SimulationError("t_eval must be a non-empty 1-D array of finite times")
        if np.any(np.diff(t_eval) <= 0) or t_eval[0] < t0 or t_eval[-1] > t1:
            raise SimulationError("t_eval must be increasing and inside t_span")
    bounds = _chunk_bounds(t0, t1, math.radians(project_every_deg) / omega)
    # the samples, for an integrator that puts its step ends on them and computes their
    # signals in its loop (CompiledRK4; its signals() below)
    ode.output_times = t_eval
    ode.output_signals = outputs == "all"

    sign = 1.0 if theta_dot0 > 0 else -1.0
    guard_events = []
    if min_speed_fraction is not None:
        floor = min_speed_fraction * omega

        def stall(t, y):
            return sign * ode.crank_speed(y) - floor

        stall.terminal = True
        stall.direction = -1
        c_idx, c_w = plant.crank_projection()
        stall.linear = (c_idx + nq, sign * c_w, -floor)  # the same g, for compiled loops
        guard_events.append(stall)
    remaining = [_terminal_count(ev) for ev in user_events]
    t_events: list[list[float]] = [[] for _ in user_events]
    y_events: list[list[np.ndarray]] = [[] for _ in user_events]

    if progress is None:
        progress = span_deg / 360.0 > 20
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=round(span_deg, 1), unit="deg", desc=f"simulate {plant.kind}",
                   leave=True, bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} crank deg "
                   "[{elapsed}<{remaining}]")

    ts, ys = [], []
    stats = {"nfev": 0, "njev": 0, "nlu": 0, "chunks": 0, "nproj": 0}
    status, message = STATUS_COMPLETED, "completed"
    wall = time.perf_counter()
    ode.start()
    y = y0
    theta_start = ode.crank_angle(y0)
    taken = 0  # the samples served so far: t_eval[:taken] (t_eval ascends)
    try:
        for k, (t_a, t_b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
            last = k == len(bounds) - 2
            chunk_events = [_with_terminal(ev, remaining[i])
                            for i, ev in enumerate(user_events)] + guard_events
            try:
                seg = integrator.integrate(ode, (t_a, t_b), y, rtol=rtol, atol=atol_vec,
                                           events=chunk_events)
            except BudgetExceeded as exc:
                status = STATUS_BUDGET
                th = math.degrees(ode.crank_angle(y))
                message = (f"stopped: {exc}; the last chunk started at t = {t_a:.6g} s, "
                           f"theta = {th:.2f} deg, theta_dot = {ode.crank_speed(y):.6g} "
                           "rad/s (pass max_nfev / max_wall_time to change the budget)")
                break
            stats["njev"] += seg.njev
            stats["nlu"] += seg.nlu
            stats["nproj"] += getattr(seg, "nproj", 0)
            stats["chunks"] += 1
            if not seg.success:
                status = STATUS_SOLVER_FAILED
                message = f"solver failed at t = {t_a:.6g} s: {seg.message}"
                break
            for i in range(len(user_events)):
                for te, ye in zip(seg.t_events[i], seg.y_events[i], strict=True):
                    if t_events[i] and te <= t_events[i][-1]:
                        continue  # a zero on a chunk boundary, seen twice
                    t_events[i].append(float(te))
                    y_events[i].append(np.array(ye))
                    if remaining[i] > 0:
                        remaining[i] -= 1
            t_stop = seg.t_end
            stopped = seg.status == 1
            # the samples this chunk serves: (t_a, t_stop], the first chunk
            # from t_a itself, the last one everything left (a stopped one up to
            # t_stop excluded): t_eval ascends, so a range past those taken
            if stopped:
                end = int(np.searchsorted(t_eval, t_stop, side="left"))
            elif not last:
                end = int(np.searchsorted(t_eval, t_stop, side="right"))
            else:
                end = t_eval.size
            end = max(end, taken)
            t_out_chunk = t_eval[taken:end]
            taken = end
            if t_out_chunk.size:
                ts.append(t_out_chunk)
                ys.append(seg.sol(np.clip(t_out_chunk, t_a, t_stop)).T)
            if stopped:
                ts.append(np.array([t_stop]))
                ys.append(seg.y_end[None, :])
                speed = ode.crank_speed(seg.y_end)
                state = (f"t = {t_stop:.6g} s, theta = "
                         f"{math.degrees(ode.crank_angle(seg.y_end)):.2f} deg, theta_dot = "
                         f"{speed:.6g} rad/s")
                if guard_events and seg.t_events[-1].size:
                    status = STATUS_STALLED
                    # the guard's event sits on the threshold to the event
                    # locator's tolerance: with a threshold of 0 (the speed
                    # through zero) it is a reversal even where the located
                    # speed is +1e-15 rad/s
                    what = ("reversed" if sign * speed <= 0 or min_speed_fraction == 0
                            else "stalled")
                    message = (f"crank {what} at {state}: below {min_speed_fraction:g} of "
                               f"the initial speed {theta_dot0:g} rad/s "
                               "(min_speed_fraction)")
                else:
                    status = STATUS_EVENT
                    message = f"a termination event occurred at {state}"
                if bar is not None:
                    bar.update(_deg_advance(ode, theta_start, seg.y_end, bar))
                break
            y = seg.y_end.copy()
            y[:nq], y[nq:nq + nv] = _project_state(plant, y[:nq], y[nq:nq + nv])
            if bar is not None:
                bar.update(_deg_advance(ode, theta_start, y, bar))
    except KeyboardInterrupt:
        status = STATUS_INTERRUPTED
        message = "interrupted (results up to there kept)"
        if ts:
            message = f"interrupted at t = {ts[-1][-1]:.6g} s (results up to there kept)"
    finally:
        if bar is not None:
            if status >= 0:  # the run is over: the bar ends full at the angle turned
                bar.total = round(bar.n)
                bar.n = bar.total
            bar.refresh()
            bar.close()
    success = status >= 0
    stats["nfev"] = ode.nfev
    stats["njev"] = max(stats["njev"], ode.njev)
    stats["max_solver_iterations"] = ode.max_solver_iterations
    stats["method"] = integrator.name
    if hasattr(integrator, "run_info"):
        stats.update(integrator.run_info(ode))
    stats["rtol"], stats["atol"] = rtol, float(atol)
    stats["max_nfev"], stats["max_wall_time"] = max_nfev, max_wall_time
    if start_info is not None:
        stats["start"] = start if plant.elastic else "zero"
        stats["start_modes_static"] = start_info["modes_static"]
        if "fallback" in start_info:
            stats["start_fallback"] = start_info["fallback"]
    if ts:
        t_out = np.concatenate(ts)
        y_out = np.vstack(ys)
    else:
        t_out = np.zeros(0)
        y_out = np.zeros((0, y0.size))
    q_out, v_out = y_out[:, :nq], y_out[:, nq:nq + nv]
    works = {f"work_{k}": y_out[:, nq + nv + j].copy() for j, k in enumerate(WORK_NAMES)}
    # an integrator may compute the signals itself (CompiledRK4: compiled, same values)
    fast = getattr(integrator, "signals", None) if outputs == "all" else None
    signals = fast(ode, t_out, q_out, v_out) if fast is not None else None
    if signals is None and outputs == "all":
        signals = _signals(plant, t_out, q_out, v_out, gas_model, pcc, load_fn, load_desc,
                           friction, compiled=ode._compiled, full_kernel=ode.full_kernel)
    elif signals is None:
        signals = _sensor_signals(plant, q_out)
    signals.update(works)
    stats["wall_time"] = time.perf_counter() - wall
    if "constraint_residual" in signals and t_out.size:
        stats["max_constraint_residual"] = float(np.max(signals["constraint_residual"]))
        stats["max_solver_iterations_on_trajectory"] = int(np.max(
            signals["solver_iterations"]))
    meta = {"plant": plant.kind, "theta0": theta0, "theta_dot0": theta_dot0,
            "load": "callable" if callable(load) and not isinstance(load, LoadModel)
            else load_desc,
            "gas": type(gas_model).__name__ if gas_model is not None else None,
            "friction": friction}
    return SimulationResult(t_out, y_out[:, :nq], y_out[:, nq:nq + nv], signals, success,
                            message, stats, meta, status=status,
                            t_events=[np.asarray(te, dtype=float) for te in t_events],
                            y_events=[np.asarray(ye, dtype=float).reshape(-1, y0.size)
                                      for ye in y_events])


def _chunk_bounds(t0: float, t1: float, chunk: float) -> np.ndarray:
    """Chunk boundaries t0 < ... < t1 (s), every ``chunk`` s; the last is t1 exactly.

    A remainder shorter than 1e-9 of a chunk (rounding) joins the previous chunk.
    """
    n = max(1, math.ceil((t1 - t0) / chunk - 1e-9))
    b = t0 + chunk * np.arange(n + 1, dtype=float)
    b[-1] = t1
    return b


def _project_state(plant, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) moved onto the closures: :meth:`CrankSlider.project_position`, then
    ``project_velocity`` at the projected q. A reduced plant's in one compiled call
    (:func:`crank_slider.reduced_kernel.project`, which both of those run: the same
    Newton steps, then the velocity step at their last closure pass, one pass and call
    fewer than the two)."""
    if plant.basis is not None:
        from .reduced_kernel import project

        qq, vv = project(plant, q, v)
        return qq, vv
    qq = plant.project_position(q)
    return qq, plant.project_velocity(qq, v)


def _deg_advance(ode, theta_start: float, y: np.ndarray, bar) -> float:
    """Crank degrees to add to the progress bar so that it shows the angle turned
    (its total, the span at the initial speed, grows if the engine ran faster)."""
    turned = abs(math.degrees(ode.crank_angle(y) - theta_start))
    if turned > bar.total:
        bar.total = math.ceil(turned)
    return turned - bar.n


def _check_events(events) -> list:
    if events is None:
        return []
    evs = [events] if callable(events) else list(events)
    for ev in evs:
        if not callable(ev):
            raise SimulationError(f"events must be callables g(t, y), got {ev!r}")
        t = getattr(ev, "terminal", False)
        if isinstance(t, (bool, np.bool_)):
            continue
        if not isinstance(t, (int, np.integer)) or t < 1:
            raise SimulationError(f"an event's terminal must be a bool or an int >= 1, "
                                  f"got {t!r}")
        if getattr(ev, "direction", 0) not in (-1, 0, 1):
            raise SimulationError("an event's direction must be -1, 0 or 1")
    return evs


def _terminal_count(ev) -> int:
    """Zeros after which the event stops the run (0: never)."""
    t = getattr(ev, "terminal", False)
    if isinstance(t, (bool, np.bool_)):
        return 1 if t else 0
    return int(t)


def _with_terminal(ev, remaining: int):
    """The event with ``terminal`` set to the zeros still to come before the stop."""
    def g(t, y):
        return ev(t, y)

    g.terminal = remaining if remaining > 0 else False
    g.direction = getattr(ev, "direction", 0)
    if getattr(ev, "linear", None) is not None:
        g.linear = ev.linear
    return g


def _budget(name: str, value, auto, *, integer: bool):
    if value is None:
        return None
    if isinstance(value, str):
        if value != "auto":
            raise SimulationError(f"{name} must be 'auto', None or a positive number, "
                                  f"got {value!r}")
        return auto
    v = _check_float(name, value, positive=True)
    return int(v) if integer else v


def _forces(plant, t, q, v, gas_model, pcc, load_fn, load_const, friction):
    """(p_gas, t_load, tau, parts, fric) at one state (one kinematics pass)."""
    forcing = Forcing(gas_model, pcc, load_fn if load_fn is not None else load_const, friction)
    kin = plant.station_kinematics(q)
    p_gas = forcing.pressure(float(kin.angles[-1]))
    idx, w = plant.crank_projection()
    t_load = forcing.load_torque(t, float(w @ q[idx]), float(w @ v[idx]))
    tau, parts, fric = plant.generalized_forces(q, v, p_gas, t_load, friction=friction,
                                                kinematics=kin)
    return p_gas, t_load, tau, parts, fric


@_one_blas_thread
def evaluate_signals(plant: CrankSlider, t: np.ndarray, q: np.ndarray, v: np.ndarray, *,
                     gas="default", load: LoadSpec = 0.0, friction: bool = True) -> dict:
    """Every named signal of :class:`SimulationResult` at given states.

    Parameters
    ----------
    plant : CrankSlider
    t : ndarray, shape (n,)
        Times in s (the load may depend on them).
    q, v : ndarray, shape (n, nq), (n, nv)
        Joint states, e.g. rows of a result's ``q`` and ``v``.
    gas, load, friction
        As for :func:`simulate` (they must be the run's own; a LoadModel as
        the run started it, :meth:`~crank_slider.load.LoadModel.started`).
    """
    gas_model = _resolve_gas(plant, gas)
    load_fn = load if callable(load) or isinstance(load, LoadModel) else None
    load_const = 0.0 if load_fn is not None else _check_float("load", load)
    return _signals(plant, np.asarray(t, dtype=float), np.atleast_2d(q), np.atleast_2d(v),
                    gas_model, plant.params.crankcase_pressure, load_fn, load_const, friction)


def _sensor_signals(plant, q: np.ndarray) -> dict:
    n = q.shape[0]
    if not plant.elastic:
        # the rigid plant's stations are all the crank frame: every angle is the
        # crank joint's (station_kinematics), here over all samples at once
        th = np.array(q[:, plant.i_crank], dtype=float)
        return {"y1": th, "y2": th.copy(), "y3": np.zeros(n), "throw_angle": th.copy()}
    out = {k: np.zeros(n) for k in ("y1", "y2", "y3", "throw_angle")}
    for i in range(n):
        # gear, journal1, journal2, flywheel, pin
        ang = plant.station_kinematics(q[i], fill_data=False).angles
        out["y1"][i], out["y2"][i], out["y3"][i] = ang[0], ang[3], ang[0] - ang[1]
        out["throw_angle"][i] = ang[4]
    return out


def _signals(plant, t, qs, vs, gas_model, pcc, load_fn, load_const, friction, *,
             compiled=None, kernel: bool = True, full_kernel=None) -> dict:
    """Every signal at the samples.

    The full lumped elastic plant under a forcing that compiles
    (``compiled``: its :class:`~crank_slider.force_kernels.CompiledForcing`, else
    packed here): one compiled call for all samples
    (:meth:`crank_slider.full_kernel.FullKernel.signals`; ``solver_iterations``
    0, a direct solve), on ``full_kernel`` (a run's own
    :attr:`PlantODE.full_kernel <crank_slider.dynamics.PlantODE.full_kernel>`, done with)
    or else a copy of the plant's. ``kernel=False`` or anything else: the path below.

    Per sample: the stations' kinematics (the compiled chain for the full
    lumped plant), the forces, one constrained-dynamics call, whose
    factorisation and constraint datas then give the closure residual, the
    closure Jacobian (hence the rigid direction) and the energies without
    another kinematics pass, and the stations' angular accelerations (the
    compiled chain again). The algebra that follows (modal coordinates,
    sensors, torques on the crank rotation) runs over all samples at once
    (:meth:`CrankSlider.observe_rows`). A reduced plant takes the Pinocchio
    pass (its KKT solve reads it from ``data``).
    """
    from . import _pin as P
    from .plant import STATIONS

    n = t.size
    nv, ns = plant.nv, len(STATIONS)
    forcing = Forcing(gas_model, pcc, load_fn if load_fn is not None else load_const, friction)
    if kernel and n and plant.elastic and plant.basis is None:
        fast = _full_kernel_signals(plant, forcing, compiled, t, qs, vs, full_kernel)
        if fast is not None:
            return fast
    m, d = plant.model, plant.data
    area = plant.params.piston_area
    ip = plant.i_piston
    c_idx, c_w = plant.crank_projection()
    full = plant.basis is None  # accelerations by constraintDynamics
    chain = plant._chain if (full and plant.elastic) else None
    acc_all = np.zeros((n, nv))
    ang_all = np.zeros((n, ns))
    rate_all = np.zeros((n, ns))
    sacc_all = np.zeros((n, ns))
    lever = np.zeros((n, ns))   # crank-rotation lever of each station
    s_piston = np.zeros(n)      # piston's share of the rigid direction
    fric_all = np.zeros((n, len(FRICTION_TERMS)))
    p_all, tl_all = np.zeros(n), np.zeros(n)
    ke, pe, resid, iters = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    reads_state = isinstance(forcing.load, LoadModel)
    for i in range(n):
        q, v = qs[i], vs[i]
        kin = plant.station_kinematics(q, fill_data=not full)
        p_gas = forcing.pressure(float(kin.angles[-1]))
        if reads_state or not full:
            t_load = forcing.load_torque(t[i], float(c_w @ q[c_idx]), float(c_w @ v[c_idx]))
        else:
            t_load = forcing.load_torque(t[i])
        if not full:
            res, jac = plant._closure_from_frames(jacobian=True)
        tau, _, fric = plant.applied_forces(q, v, p_gas, t_load, friction=friction,
                                            kinematics=kin)
        a, iters[i] = plant.accelerations(q, v, tau, kinematics_ready=not full)
        if full:
            # constraintDynamics left the closures' datas at q: their Jacobian
            # (the negative of closure_jacobian's rows) and position errors
            res, jac = P.closure_state_from_constraint_datas(
                m, d, plant.constraint_models, plant.constraint_datas)
            ke[i] = P.kinetic_energy_from_factorised(d, v)
            pe[i] = P.potential_energy_from_data(m, d) + plant.spring_energy(q)
        else:
            ke[i], pe[i] = plant.energy(q, v)
        s = plant._rigid_direction_from_jacobian(jac)
        acc_all[i] = a
        if chain is not None:
            jz, ang, sacc = chain.evaluate_motion(q, v, a)
        elif plant.elastic:
            jz, ang = kin.jz, kin.angles
            st = plant.station_accelerations(q, v, a)
            sacc = np.array([st[k] for k in STATIONS])
        else:
            jz, ang, sacc = kin.jz, kin.angles, np.full(ns, a[plant.i_crank])
        ang_all[i] = ang
        rate_all[i] = jz @ v
        sacc_all[i] = sacc
        lever[i] = jz @ s
        s_piston[i] = s[ip]
        fric_all[i] = fric
        p_all[i], tl_all[i] = p_gas, t_load
        resid[i] = float(np.max(np.abs(res)))
    out = plant.observe_rows(qs, vs, acc_all, ang_all, rate_all, sacc_all)
    order = ["theta", "theta_dot", "theta_ddot", "piston_position", "piston_velocity"]
    signals = {k: out[k] for k in order}
    signals["p_gas"] = p_all
    signals["gas_torque"] = -p_all * area * s_piston
    signals["load_torque"] = -tl_all * lever[:, 3]
    half = 0.5 * (lever[:, 1] + lever[:, 2])
    # each friction term's torque on the crank rotation: the piston forces
    # through the piston's lever, the valve train at the gear, auxiliaries
    # and loaded bearings half at each main journal
    levers = (s_piston, s_piston, s_piston, lever[:, 0], half, half)
    torques = {f"T_{k}": fric_all[:, j] * levers[j] for j, k in enumerate(FRICTION_TERMS)}
    signals["T_f"] = sum(torques.values())
    signals["kinetic_energy"] = ke
    signals["potential_energy"] = pe
    signals["constraint_residual"] = resid
    signals["solver_iterations"] = iters
    signals.update(torques)
    for j, k in enumerate(FRICTION_TERMS):
        signals[f"F_{k}" if j < 3 else f"Q_{k}"] = fric_all[:, j].copy()
    for k, val in out.items():
        signals.setdefault(k, val)
    return signals


def _full_kernel_signals(plant, forcing, compiled, t, qs, vs, kern=None) -> dict | None:
    """The full lumped plant's signals in one compiled call, or None where the forcing or
    the kernel does not compile (the caller takes the Pinocchio path). ``kern``: a
    FullKernel whose scratch is the caller's alone (a finished run's own copy: the
    copy made here otherwise cost 2-4 ms of a full-plant cycle's Python)."""
    from . import force_kernels as fk
    from .full_kernel import FullKernelUnavailable, full_kernel
    from .reduced_kernel import _compiled_forcing

    try:
        if kern is None:
            kern = full_kernel(plant).copy()  # scratch of its own (threads)
        cf = compiled if compiled is not None else _compiled_forcing(plant, forcing)
    except (FullKernelUnavailable, fk.ForcingNotCompilable):
        return None
    return kern.signals(cf, t, qs, vs)
