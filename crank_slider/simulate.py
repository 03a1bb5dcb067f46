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
(CONVENTIONS.md). Any ``solve_ivp`` method can be passed.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.integrate import solve_ivp

from .plant import FRICTION_TERMS

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider

__all__ = ["simulate", "evaluate_signals", "SimulationResult", "SimulationError",
           "signal_unit"]

LoadSpec = float | Callable[[float], float]


class SimulationError(ValueError):
    """Bad input to :func:`simulate` (the message names the argument)."""


WORK_NAMES = ("gas", "load") + FRICTION_TERMS + ("damping",)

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
    message : str
    stats : dict
        ``nfev``, ``njev``, ``nlu``, ``chunks``, ``max_solver_iterations`` (over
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
                header=np.array(json.dumps({"success": self.success, "message": self.message,
                                            "stats": self.stats, "meta": self.meta},
                                           default=str)))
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
            return cls(z["t"], z["q"], z["v"], signals, bool(header["success"]),
                       header["message"], header["stats"], header["meta"])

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


def _resolve_gas(plant: CrankSlider, gas):
    from .gas import GasModel, WiebeDieselPressure

    if gas is None:
        return None
    if isinstance(gas, str):
        if gas in ("default", "motored"):
            return WiebeDieselPressure.for_engine(plant.params, firing=gas == "default")
        raise SimulationError(f"gas must be None, 'default', 'motored' or a gas model, got {gas!r}")
    if not isinstance(gas, GasModel) and not callable(gas):
        raise SimulationError(f"gas must be callable (theta in rad -> Pa), got {gas!r}")
    return gas


def simulate(plant: CrankSlider, t_span: tuple[float, float], *, theta0: float = 0.0,
             theta_dot0: float, gas="default", load: LoadSpec = 0.0, friction: bool = True,
             t_eval: np.ndarray | None = None, output_step_deg: float = 1.0,
             method: str | None = None, rtol: float | None = None,
             atol: float | None = None,
             project_every_deg: float = 30.0, progress: bool | None = None,
             state0: tuple[np.ndarray, np.ndarray] | None = None,
             outputs: str = "all", **options) -> SimulationResult:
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
    load : float or callable
        Load torque in N m at the flywheel, positive resisting rotation;
        a constant or a function of time t (s).
    friction : bool
        Apply the Table 1 friction model (switch off for energy checks).
    t_eval : ndarray, optional
        Output times in s; default every ``output_step_deg`` degrees of crank
        angle at the initial speed.
    method, rtol, atol, **options
        Passed to :func:`scipy.integrate.solve_ivp`. Defaults: the plant's
        :attr:`~crank_slider.plant.CrankSlider.default_integrator` (rigid:
        DOP853 at rtol 1e-10; elastic: Radau at rtol 1e-6, see there why).
        ``atol`` defaults to ``rtol`` times the state's scale, 1e-3 rad or m.
    project_every_deg : float
        Crank angle between projections onto the closures (and solver
        restarts), degrees at the initial speed.
    progress : bool, optional
        Show a progress bar (default: when the run is longer than 20 crank
        revolutions).
    state0 : (q, v), optional
        Initial joint state instead of (theta0, theta_dot0) with zero elastic
        deflection; it is projected onto the closures.
    outputs : {"all", "sensors"}
        "all": every signal at every output time. "sensors": only the
        sensor angles ``y1``, ``y2``, ``y3``, the ``throw_angle`` (rad, where
        the gas pressure is indexed) and the works, for
        dense sensor streams; :func:`evaluate_signals` computes the rest at
        any subset of the samples afterwards.

    Returns
    -------
    SimulationResult
        On Ctrl-C the result holds what was computed so far, ``success`` is
        False and ``message`` says so.
    """
    t0 = _check_float("t_span[0]", t_span[0])
    t1 = _check_float("t_span[1]", t_span[1])
    if not t1 > t0:
        raise SimulationError(f"t_span must be increasing (t_end > t_start), got {t_span!r}")
    theta0 = _check_float("theta0", theta0)
    theta_dot0 = _check_float("theta_dot0", theta_dot0, nonzero=True)
    default_method, default_rtol = plant.default_integrator
    method = default_method if method is None else method
    rtol = _check_float("rtol", default_rtol if rtol is None else rtol, positive=True)
    output_step_deg = _check_float("output_step_deg", output_step_deg, positive=True)
    project_every_deg = _check_float("project_every_deg", project_every_deg, positive=True)
    if outputs not in ("all", "sensors"):
        raise SimulationError(f"outputs must be 'all' or 'sensors', got {outputs!r}")
    if callable(load):
        load_fn = load
        load_desc = getattr(load, "__name__", "function of time")
    else:
        c = _check_float("load", load)
        load_fn = None
        load_desc = c
    gas_model = _resolve_gas(plant, gas)
    pcc = plant.params.crankcase_pressure

    nq, nv = plant.nq, plant.nv
    nw = len(WORK_NAMES)
    if state0 is None:
        q, v = plant.initial_state(theta0, theta_dot0)
    else:
        q = plant.project_position(np.asarray(state0[0], dtype=float))
        v = plant.project_velocity(q, np.asarray(state0[1], dtype=float))
    y0 = np.concatenate([q, v, np.zeros(nw)])
    if atol is None:
        atol = rtol * 1e-3
    atol_vec = np.full(y0.size, float(atol))
    atol_vec[nq:nq + nv] = float(atol) * max(1.0, abs(theta_dot0))
    atol_vec[nq + nv:] = float(atol) * 1e3  # works in J

    omega = abs(theta_dot0)
    if t_eval is None:
        dt_out = math.radians(output_step_deg) / omega
        t_eval = np.arange(t0, t1 + 0.5 * dt_out, dt_out)
        t_eval = t_eval[t_eval <= t1 + 1e-12 * max(1.0, abs(t1))]
        t_eval[-1] = min(t_eval[-1], t1)
    else:
        t_eval = np.asarray(t_eval, dtype=float)
        if t_eval.ndim != 1 or t_eval.size == 0 or not np.all(np.isfinite(t_eval)):
            raise SimulationError("t_eval must be a non-empty 1-D array of finite times")
        if np.any(np.diff(t_eval) <= 0) or t_eval[0] < t0 or t_eval[-1] > t1:
            raise SimulationError("t_eval must be increasing and inside t_span")
    chunk = math.radians(project_every_deg) / omega
    if method in ("Radau", "BDF") and "jac" not in options and "jac_sparsity" not in options:
        # no derivative depends on the work accumulators: their columns are
        # empty, which also spares the finite-difference Jacobian 9 columns
        sparsity = np.ones((y0.size, y0.size), dtype=bool)
        sparsity[:, nq + nv:] = False
        options["jac_sparsity"] = sparsity
    counters = {"nfev": 0, "max_iter": 0}

    def rhs(t, y):
        counters["nfev"] += 1
        qq, vv = y[:nq], y[nq:nq + nv]
        _, _, tau, parts, _ = _forces(plant, t, qq, vv, gas_model, pcc, load_fn, load_desc,
                                      friction)
        sol = plant.forward_dynamics(qq, vv, tau)
        if sol.iterations > counters["max_iter"]:
            counters["max_iter"] = sol.iterations
        dw = [float(parts[n] @ vv) if n in parts else 0.0 for n in WORK_NAMES]
        return np.concatenate([vv, sol.a, dw])

    if progress is None:
        progress = (t1 - t0) * omega / (2 * math.pi) > 20
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=t1 - t0, unit="s", desc=f"simulate {plant.kind}", leave=False,
                   bar_format="{l_bar}{bar}| {n:.4f}/{total:.4f} s [{elapsed}<{remaining}]")

    ts, ys = [], []
    stats = {"nfev": 0, "njev": 0, "nlu": 0, "chunks": 0}
    success, message = True, "completed"
    wall = time.perf_counter()
    t_a, y = t0, y0
    try:
        while t_a < t1 - 1e-15 * max(1.0, abs(t1)):
            t_b = min(t_a + chunk, t1)
            mask = (t_eval >= t_a) & (t_eval <= t_b) if not ts else (t_eval > t_a) & (
                t_eval <= t_b)
            # dense output serves the samples inside the chunk and the
            # solver's last step ends exactly at t_b: one integration a chunk
            sol = solve_ivp(rhs, (t_a, t_b), y, method=method, rtol=rtol, atol=atol_vec,
                            dense_output=True, **options)
            stats["njev"] += int(sol.njev)
            stats["nlu"] += int(sol.nlu)
            stats["chunks"] += 1
            if not sol.success:
                success, message = False, f"solver failed at t = {t_a:.6g} s: {sol.message}"
                break
            t_out_chunk = t_eval[mask]
            if t_out_chunk.size:
                ts.append(t_out_chunk)
                ys.append(sol.sol(t_out_chunk).T)
            y = sol.y[:, -1].copy()
            qq = plant.project_position(y[:nq])
            y[:nq] = qq
            y[nq:nq + nv] = plant.project_velocity(qq, y[nq:nq + nv])
            if bar is not None:
                bar.update(t_b - t_a)
            t_a = t_b
    except KeyboardInterrupt:
        success, message = False, f"interrupted at t = {t_a:.6g} s (results up to there kept)"
    finally:
        if bar is not None:
            bar.close()
    stats["nfev"] = counters["nfev"]
    stats["max_solver_iterations"] = counters["max_iter"]
    stats["method"], stats["rtol"], stats["atol"] = method, rtol, float(atol)
    if ts:
        t_out = np.concatenate(ts)
        y_out = np.vstack(ys)
    else:
        t_out = np.zeros(0)
        y_out = np.zeros((0, y0.size))
    q_out, v_out = y_out[:, :nq], y_out[:, nq:nq + nv]
    works = {f"work_{k}": y_out[:, nq + nv + j].copy() for j, k in enumerate(WORK_NAMES)}
    if outputs == "all":
        signals = _signals(plant, t_out, q_out, v_out, gas_model, pcc, load_fn, load_desc,
                           friction)
    else:
        signals = _sensor_signals(plant, q_out)
    signals.update(works)
    stats["wall_time"] = time.perf_counter() - wall
    if "constraint_residual" in signals and t_out.size:
        stats["max_constraint_residual"] = float(np.max(signals["constraint_residual"]))
        stats["max_solver_iterations_on_trajectory"] = int(np.max(
            signals["solver_iterations"]))
    meta = {"plant": plant.kind, "theta0": theta0, "theta_dot0": theta_dot0,
            "load": load_desc if not callable(load) else "callable",
            "gas": type(gas_model).__name__ if gas_model is not None else None,
            "friction": friction}
    return SimulationResult(t_out, y_out[:, :nq], y_out[:, nq:nq + nv], signals, success,
                            message, stats, meta)


def _forces(plant, t, q, v, gas_model, pcc, load_fn, load_const, friction):
    """(p_gas, t_load, tau, parts, fric) at one state: the right-hand side's inputs."""
    p_gas = 0.0
    if gas_model is not None:
        p_gas = float(gas_model(plant.throw_angle(q))) - pcc
    t_load = float(load_fn(t)) if load_fn is not None else float(load_const)
    tau, parts, fric = plant.generalized_forces(q, v, p_gas, t_load, friction=friction)
    return p_gas, t_load, tau, parts, fric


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
        As for :func:`simulate` (they must be the run's own).
    """
    gas_model = _resolve_gas(plant, gas)
    load_fn = load if callable(load) else None
    load_const = 0.0 if callable(load) else _check_float("load", load)
    return _signals(plant, np.asarray(t, dtype=float), np.atleast_2d(q), np.atleast_2d(v),
                    gas_model, plant.params.crankcase_pressure, load_fn, load_const, friction)


def _sensor_signals(plant, q: np.ndarray) -> dict:
    n = q.shape[0]
    out = {k: np.zeros(n) for k in ("y1", "y2", "y3", "throw_angle")}
    for i in range(n):
        y = plant.sensors(q[i])
        out["y1"][i], out["y2"][i], out["y3"][i] = y
        out["throw_angle"][i] = plant.throw_angle(q[i])
    return out


def _signals(plant, t, qs, vs, gas_model, pcc, load_fn, load_const, friction) -> dict:
    n = t.size
    names = ["theta", "theta_dot", "theta_ddot", "piston_position", "piston_velocity", "p_gas",
             "gas_torque", "load_torque", "T_f", "kinetic_energy", "potential_energy",
             "constraint_residual", "solver_iterations"]
    names += [f"T_{k}" for k in FRICTION_TERMS]
    names += [f"F_{k}" for k in FRICTION_TERMS[:3]] + [f"Q_{k}" for k in FRICTION_TERMS[3:]]
    out = {k: np.zeros(n) for k in names}
    extra: dict[str, list] = {}
    for i in range(n):
        q, v = qs[i], vs[i]
        p_gas, _, tau, parts, fric = _forces(plant, t[i], q, v, gas_model, pcc, load_fn,
                                             load_const, friction)
        sol = plant.forward_dynamics(q, v, tau)
        out["solver_iterations"][i] = sol.iterations
        obs = plant.observe(q, v, sol.a)
        for k, val in obs.items():
            if k in out:
                out[k][i] = val
            else:
                extra.setdefault(k, []).append(val)
        s = plant.rigid_direction(q)
        out["p_gas"][i] = p_gas
        out["gas_torque"][i] = parts["gas"] @ s
        out["load_torque"][i] = parts["load"] @ s
        tf = 0.0
        for k in FRICTION_TERMS:
            val = parts[k] @ s
            out[f"T_{k}"][i] = val
            tf += val
        out["T_f"][i] = tf
        for k in FRICTION_TERMS[:3]:
            out[f"F_{k}"][i] = getattr(fric, k)
        for k in FRICTION_TERMS[3:]:
            out[f"Q_{k}"][i] = getattr(fric, k)
        ke, pe = plant.energy(q, v)
        out["kinetic_energy"][i] = ke
        out["potential_energy"][i] = pe
        out["constraint_residual"][i] = float(np.max(np.abs(plant.closure_residual(q))))
    for k, vals in extra.items():
        out[k] = np.asarray(vals)
    return out
