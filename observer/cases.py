"""The paper's two cases (eq. 29) from end to end, and the friction-accuracy table.

Case 1 starts the detailed (elastic) plant at 73.3 rad/s (700 rpm), case 2 at
150 rad/s (1432 rpm), both under a constant load that slows the engine by
10-15 % over four engine cycles (firing, built-in diesel trace). The sensors
y1, y2, y3 are sampled at 100 kHz (0.044 deg of crank angle at 700 rpm, 0.086
deg at 1432 rpm: 92 samples per period of the nominal model's faster mode at
1.085 kHz, 84 at the 1.19 kHz it had before the mass-model fix; the
observer's fastest pole, 2.25e4 rad/s, is integrated with RK4
sub-steps of at most 22 us, so one per sample), noise-free as in the paper. The observer starts at
theta_dot = 100 and 125 rad/s and q1 = q2 = 5e-5 (the paper's x_r(0)).

All signals of Figs. 3-16 are returned on one time grid (every 0.5 deg of
crank angle at the initial speed), with the friction torques in N m:
T_f (the plant's), T_fa (P-omega on the exact rigid motion), T_fc (on y1
and its exact derivatives), T_fm (on theta_m = Cbar^-1 y with exact
derivatives), T_fe (on the observer's estimates) and T_fe_twist (beyond the
paper: T_fe with the gas torque's lever taken at the estimated twisted throw
theta_e + Phi(pin) q_e instead of at theta_e).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider._io import atomic_path
from crank_slider.events import crank_angle_event
from crank_slider.gas import WiebeDieselPressure
from crank_slider.simulate import evaluate_signals

from .metrics import _rms
from .nominal import NominalModel
from .p_omega import gas_torque, p_omega_friction
from .smo import SlidingModeObserver, design_gains

__all__ = ["CASES", "CaseResult", "PlantRecord", "run_case", "simulate_case_plant",
           "accuracy_table", "FRICTION_ESTIMATES", "PlantRunFailed", "ObserverDiverged"]


class PlantRunFailed(RuntimeError):
    """The detailed plant's run of a case failed (stall, reversal, solver failure)."""


class ObserverDiverged(ValueError):
    """The observer's state left the finite numbers (a ValueError, as before)."""

# Initial crank speed (rad/s), constant load (N m) and the observer's initial
# estimate of theta_dot (rad/s), eq. 29. The loads were found with the rigid
# plant: they give a 10 % (case 1) and 13 % (case 2) lower speed after four
# cycles; the runs report the elastic plant's own fall.
CASES = {
    1: {"theta_dot0": 73.3, "load": 22.0, "observer_theta_dot0": 100.0},
    2: {"theta_dot0": 150.0, "load": 31.0, "observer_theta_dot0": 125.0},
}
FRICTION_ESTIMATES = ("T_fc", "T_fm", "T_fe", "T_fe_twist")


@dataclass
class CaseResult:
    """One case: a time axis and named signals (arrays on that axis, SI units)."""

    case: int
    t: np.ndarray
    signals: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)

    def __getattr__(self, name):
        sig = self.__dict__.get("signals", {})
        if name in sig:
            return sig[name]
        raise AttributeError(f"CaseResult has no signal {name!r}")

    @property
    def theta(self) -> np.ndarray:
        """Exact rigid crank angle, rad, cumulative."""
        return self.signals["theta"]

    def last_cycle(self) -> np.ndarray:
        """Boolean mask of the last 720 deg of crank rotation."""
        th = self.signals["theta"]
        return th >= th[-1] - 4 * math.pi

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(self.signals, index=pd.Index(self.t, name="t"))

    def table(self) -> dict[str, dict[str, float]]:
        return accuracy_table(self)

    def save(self, path) -> None:
        """Save ``t`` and the signals to an ``.npz`` file, atomically (unique temp name)."""
        with atomic_path(Path(path)) as tmp:
            np.savez_compressed(tmp, t=self.t, **self.signals)


def accuracy_table(res: CaseResult) -> dict[str, dict[str, float]]:
    """eps_X = RMS(X - T_fa)/RMS(T_fa) and RMS(X - T_f)/RMS(T_f) over the last 720 deg."""
    m = res.last_cycle()
    s = res.signals
    tfa, tf = s["T_fa"][m], s["T_f"][m]
    out = {}
    for name in FRICTION_ESTIMATES:
        x = s[name][m]
        out[name] = {"vs_T_fa": _rms(x - tfa) / _rms(tfa), "vs_T_f": _rms(x - tf) / _rms(tf)}
    out["T_fa"] = {"vs_T_fa": 0.0, "vs_T_f": _rms(tfa - tf) / _rms(tf)}
    return out


@dataclass
class PlantRecord:
    """The detailed plant's run of a case: sensor stream and states at the sensor rate."""

    case: int
    params: EngineParameters
    t: np.ndarray
    y: np.ndarray
    p_gas: np.ndarray
    sim: object
    wall_time: float
    # the plant's signals on an output grid, per grid stride: every
    # run_case on this record (20 %-low, exact nominal, other gains)
    # evaluates the same ones
    _signals: dict = field(default_factory=dict, repr=False, compare=False)

    def grid(self, stride: int) -> np.ndarray:
        """Indices of every ``stride``-th sensor sample, the run's last sample included."""
        idx = np.arange(0, self.t.size, stride)
        if idx[-1] != self.t.size - 1:  # the run's end (720 deg x cycles) is always kept
            idx = np.append(idx, self.t.size - 1)
        return idx

    def signals_every(self, stride: int, gas, load: float) -> dict[str, np.ndarray]:
        """The plant's signals (evaluate_signals) on :meth:`grid` (``stride``)."""
        key = (stride, gas, load)
        if key not in self._signals:
            idx = self.grid(stride)
            self._signals[key] = evaluate_signals(self.sim.plant, self.t[idx], self.sim.q[idx],
                                                  self.sim.v[idx], gas=gas, load=load)
        return self._signals[key]


def simulate_case_plant(case: int, *, params: EngineParameters | None = None,
                        cycles: float = 4.0, sample_rate: float = 1.0e5,
                        progress: bool = False, reduction=None) -> PlantRecord:
    """The elastic plant's part of a case (the expensive part; reusable).

    ``reduction``: passed to :class:`~crank_slider.CrankSlider` (None: the
    full lumped plant; "modal": its component-mode reduction).
    """
    if case not in CASES:
        raise ValueError(f"case must be 1 or 2, got {case!r}")
    if not (math.isfinite(cycles) and cycles >= 1):
        raise ValueError(f"cycles must be >= 1, got {cycles!r}")
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate!r}")
    spec = CASES[case]
    params = params or EngineParameters.default()
    wall = time.perf_counter()
    plant = CrankSlider(params, elastic=True, reduction=reduction)
    w0, load = spec["theta_dot0"], spec["load"]
    # ``cycles`` engine cycles of 720 deg of crank angle, ended by an angle
    # event; the time span is only an upper bound (the engine slows 10-20 %
    # over four cycles: half the initial speed is a wide margin, and a stall
    # ends the run as a failure before it)
    t_end = cycles * 4 * math.pi / (0.5 * w0)
    dt = 1.0 / sample_rate
    t_s = np.arange(0.0, t_end + 0.5 * dt, dt)
    end = crank_angle_event(plant, 4 * math.pi * cycles, terminal=True)
    # the paper's eq. 29: the detailed plant starts from zero elastic
    # deflection and rate (simulate's default starts the stiff lumped modes
    # quasi-statically)
    sim = simulate(plant, (0.0, t_s[-1]), theta_dot0=w0, load=load, t_eval=t_s, start="zero",
                   outputs="sensors", progress=progress, events=[end])
    if not sim.success or sim.status != 1:
        raise PlantRunFailed(f"plant simulation failed: {sim.message}")
    t_s = np.asarray(sim.t)  # the sensor grid up to the event, the event state last
    gas = WiebeDieselPressure.for_engine(params)
    p_s = gas(sim.throw_angle) - params.crankcase_pressure
    y_s = np.column_stack([sim.y1, sim.y2, sim.y3])
    sim.plant = plant
    return PlantRecord(case, params, t_s, y_s, p_s, sim, time.perf_counter() - wall)




def run_case(case: int, *, params: EngineParameters | None = None, cycles: float = 4.0,
             sample_rate: float = 1.0e5, output_step_deg: float = 0.5,
             nominal_factor: float = 0.8, nominal: NominalModel | None = None,
             gains=None, observer_x0=None, progress: bool = False,
             record: PlantRecord | None = None, y_transform=None, reduction=None,
             **gain_options) -> CaseResult:
    """Run case 1 (700 rpm) or 2 (1432 rpm) end to end.

    Parameters
    ----------
    case : {1, 2}
    params : EngineParameters, optional
        The engine (default engine if omitted).
    cycles : float
        Engine cycles (720 deg) to simulate, at least 1.
    sample_rate : float
        Sensor sampling rate in Hz.
    output_step_deg : float
        Output grid in crank degrees at the initial speed.
    nominal_factor : float
        Parameter error of the nominal model (0.8: 20 % low; 1.0 exact).
    nominal, gains : optional
        A ready nominal model / observer gains (default: built here).
    observer_x0 : array_like, optional
        Initial estimate; default the paper's (0, 5e-5, 5e-5, w_obs, 0, 0).
    record : PlantRecord, optional
        A plant run of this case from :func:`simulate_case_plant` to reuse.
    reduction : None or "modal", optional
        The elastic plant to run when ``record`` is not given (None: the full
        lumped plant; "modal": its reduction, :mod:`crank_slider.reduction`).
    y_transform : callable, optional
        ``y_transform(t, y) -> y_meas`` applied to the sensor stream before
        the observer sees it (noise, encoder quantisation).
    **gain_options
        Passed to :func:`observer.smo.design_gains`.
    """
    if record is None:
        record = simulate_case_plant(case, params=params, cycles=cycles,
                                     sample_rate=sample_rate, progress=progress,
                                     reduction=reduction)
    elif record.case != case:
        raise ValueError(f"record is of case {record.case}, not {case}")
    spec = CASES[case]
    params = record.params
    sim, t_s, p_s = record.sim, record.t, record.p_gas
    y_s = record.y if y_transform is None else np.asarray(y_transform(t_s, record.y))
    rigid = CrankSlider(params, elastic=False)
    w0, load = spec["theta_dot0"], spec["load"]
    gas = WiebeDieselPressure.for_engine(params)
    wall_plant = record.wall_time
    sample_rate = round(1.0 / (t_s[1] - t_s[0]), 6)

    # observer, one sample at a time
    nominal = nominal or NominalModel(params, factor=nominal_factor)
    gains = gains or design_gains(nominal, **gain_options)
    x0 = observer_x0 if observer_x0 is not None else (0.0, 5e-5, 5e-5,
                                                        spec["observer_theta_dot0"], 0.0, 0.0)
    smo = SlidingModeObserver(nominal, gains, x0, t0=0.0)
    t_obs = time.perf_counter()
    xe, xed = smo.run(t_s, y_s, p_s, load, progress=progress)
    wall_obs = time.perf_counter() - t_obs
    bad = ~(np.all(np.isfinite(xe), axis=1) & np.all(np.isfinite(xed), axis=1))
    if bad.any():
        k = int(np.argmax(bad))
        raise ObserverDiverged(f"the observer's state is not finite from t = {t_s[k]:.6g} s "
                               f"(sample {k} of {t_s.size})")

    # output grid
    stride = max(1, round(math.radians(output_step_deg) / w0 * sample_rate))
    idx = record.grid(stride)
    t = t_s[idx]
    full = record.signals_every(stride, gas, load)
    s = {k: full[k] for k in ("theta", "theta_dot", "theta_ddot", "q1", "q2", "q3",
                              "q1_dot", "q2_dot", "q3_dot", "y1", "y2", "y3", "y1_dot",
                              "y2_dot", "y3_dot", "y1_ddot", "y2_ddot", "y3_ddot", "p_gas",
                              "T_f", "gas_torque")}
    cinv = np.linalg.inv(nominal.cbar)
    xm = np.column_stack([s["y1"], s["y2"], s["y3"]]) @ cinv.T
    xm_d = np.column_stack([s["y1_dot"], s["y2_dot"], s["y3_dot"]]) @ cinv.T
    xm_dd = np.column_stack([s["y1_ddot"], s["y2_ddot"], s["y3_ddot"]]) @ cinv.T
    for k, name in enumerate(("theta", "q1", "q2")):
        s[f"{name}_m"] = xm[:, k]
        s[f"{name}_dot_m"] = xm_d[:, k]
        s[f"{name}_e"] = xe[idx, k]
        s[f"{name}_dot_e"] = xe[idx, k + 3]
    s["theta_ddot_m"] = xm_dd[:, 0]
    s["theta_ddot_e"] = xed[idx, 3]
    pg = s["p_gas"]
    s["T_fa"] = p_omega_friction(rigid, s["theta"], s["theta_dot"], s["theta_ddot"], pg, load)
    s["T_fc"] = p_omega_friction(rigid, s["y1"], s["y1_dot"], s["y1_ddot"], pg, load)
    s["T_fm"] = p_omega_friction(rigid, s["theta_m"], s["theta_dot_m"], s["theta_ddot_m"], pg,
                                 load)
    s["T_fe"] = p_omega_friction(rigid, s["theta_e"], s["theta_dot_e"], s["theta_ddot_e"], pg,
                                 load)
    b1, b2 = nominal.modal.pin
    throw_e = s["theta_e"] + b1 * s["q1_e"] + b2 * s["q2_e"]
    s["T_fe_twist"] = (s["T_fe"] + gas_torque(rigid, s["theta_e"], pg)
                       - gas_torque(rigid, throw_e, pg))
    info = {
        "load": load, "theta_dot0": w0, "sample_rate": sample_rate,
        "speed_fall": float(1 - s["theta_dot"][-1] / w0),
        "cycles": float((s["theta"][-1] - s["theta"][0]) / (4 * math.pi)),
        "nominal_factor": nominal.params.rod_mass / params.rod_mass,
        "nominal_modes": nominal.modal.index, "cbar_condition": nominal.cbar_condition,
        "poles": gains.poles.tolist(), "linearized_at": gains.linearized_at,
        "placement": gains.placement,
        "rms_theta_m_minus_theta": _rms(s["theta_m"] - s["theta"]),
        "wall_time_plant": wall_plant, "wall_time_observer": wall_obs,
        "observer_us_per_sample": 1e6 * wall_obs / t_s.size,
        "plant_stats": sim.stats,
    }
    return CaseResult(case, t, s, info)
