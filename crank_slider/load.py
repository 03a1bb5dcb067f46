"""Load torques that depend on the engine's motion: a dynamometer, a load step.

``simulate(..., load=...)`` and ``simulate_bench(..., load=...)`` take, besides
a constant (N m) or a function of time, a :class:`LoadModel`: an object whose
:meth:`~LoadModel.torque` is a function of time and of the rigid crank angle
and speed (``theta`` the crankshaft's mass-weighted mean rotation for the
elastic plant, the crank joint for the rigid one; :meth:`crank_slider.
CrankSlider.crank_projection`). The load acts at the flywheel, positive
resisting rotation, as every load in this package. What a bench records in
its ``T_load`` column is this torque (the torque the dynamometer applies, as
its load cell measures it).

:class:`Dynamometer`
    A PI speed controller, the way an engine test bed holds a steady
    speed::

        T = T0 + kp (omega - omega_set) + ki (theta - theta0 - omega_set (t - t0))

    The integral of the speed error needs no extra state: it is the angle
    gained on a shaft turning at ``omega_set`` since (t0, theta0), which
    default to the run's start. Linearised about the set speed with a
    constant engine torque T_e and inertia J, the closed loop is
    J e'' + kp e' + ki e = T_e - T0 for e = theta - theta0 - omega_set t: a
    second-order system of natural frequency sqrt(ki / J) and damping ratio
    kp / (2 sqrt(ki J)), whose steady state holds the mean speed at
    omega_set exactly, with e -> (T_e - T0) / ki and the mean load equal to
    the engine's mean torque. :meth:`Dynamometer.for_engine` sets the gains
    from a bandwidth and a damping ratio.
:class:`LoadStep`
    A torque step added to a base load (a constant or another load model)
    at a time (s) or when the crank angle reaches a given engine cycle
    (theta = 720 deg x cycle), optionally ramped over ``rise_time`` s.

Units: s, rad, rad/s, N m; rpm only in :meth:`Dynamometer.for_engine` and
descriptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from .errors import ParameterError

__all__ = ["LoadModel", "Dynamometer", "LoadStep", "DYNO_BANDWIDTH_HZ", "DYNO_DAMPING",
           "load_torque", "describe_load", "reciprocating_inertia", "rotating_inertia"]

RPM = math.pi / 30.0
CYCLE = 4.0 * math.pi

#: default closed-loop natural frequency of :meth:`Dynamometer.for_engine`, Hz:
#: below the engine cycle's fundamental (5.8 Hz at 700 rpm, 11.9 Hz at
#: 1432 rpm) so the controller holds the cycle-mean speed without fighting
#: the speed fluctuation within the cycle, as a test-bed speed loop does
DYNO_BANDWIDTH_HZ = 2.0
#: default closed-loop damping ratio (critical: no overshoot of the mean speed)
DYNO_DAMPING = 1.0


def _num(name: str, value, lo: float, hi: float, unit: str, *, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and lo <= value <= hi):
        raise ParameterError(f"{name} must be a number from {lo:g} to {hi:g} {unit}, "
                             f"got {value!r}")
    return float(value)


def reciprocating_inertia(params) -> float:
    """Mean equivalent inertia of the rod and piston at the crank, kg m^2.

    (m_rot + m_osc / 2) r^2 over a revolution, with m_rot the rod's share at
    the big end (rod mass (1 - cg / L)) and m_osc the piston plus the rod's
    small-end share (the usual two-mass split of the rod).
    """
    share = params.rod_cg_from_big_end / params.rod_length
    m_rot = params.rod_mass * (1.0 - share)
    m_osc = params.piston_mass + params.rod_mass * share
    return (m_rot + 0.5 * m_osc) * params.crank_radius**2


def rotating_inertia(params) -> float:
    """The engine's mean rotating inertia at the crank, kg m^2: the crankshaft's
    own (``params.crankshaft_inertia``) plus :func:`reciprocating_inertia`
    (0.2565 for the default engine)."""
    return float(params.crankshaft_inertia) + reciprocating_inertia(params)


# The torque formulas, written once: the load models below call them, and
# crank_slider.force_kernels compiles the same functions for its kernels.
def dyno_integral(omega_set: float, t0: float, theta0: float, t: float, theta: float) -> float:
    """int (omega - omega_set) dt since (t0, theta0) in rad: ``theta - theta0 -
    omega_set (t - t0)`` (omega_set rad/s, t0 and t s, theta0 and theta rad)."""
    return theta - theta0 - omega_set * (t - t0)


def dyno_torque(omega_set: float, t0_load: float, kp: float, ki: float, t0: float,
                theta0: float, t: float, theta: float, theta_dot: float) -> float:
    """The :class:`Dynamometer` PI law in N m: ``t0_load + kp (theta_dot - omega_set) + ki
    dyno_integral(...)`` (kp N m s/rad, ki N m/rad, theta_dot rad/s)."""
    return t0_load + kp * (theta_dot - omega_set) + ki * dyno_integral(omega_set, t0, theta0,
                                                                        t, theta)


def step_fraction(at_cycle: bool, at: float, rise_time: float, t: float, theta: float
                  ) -> float:
    """How much of a :class:`LoadStep` acts, 0 .. 1.

    ``at_cycle`` true: a jump when theta (rad) reaches ``4 pi at`` (``at`` in
    engine cycles); false: at time ``at`` (s), ramped over ``rise_time`` s
    (0: a jump). t in s.
    """
    if at_cycle:
        return 1.0 if theta >= CYCLE * at else 0.0
    if rise_time > 0:
        return min(1.0, max(0.0, (t - at) / rise_time))
    return 1.0 if t >= at else 0.0


class LoadModel:
    """A load torque that may depend on time and on the crank's rigid motion.

    Subclasses implement :meth:`torque`; :meth:`started` fixes whatever is
    relative to the run's start (the simulator calls it once, with the
    run's initial time and crank angle).
    """

    def torque(self, t: float, theta: float, theta_dot: float) -> float:
        """Load torque in N m (positive resisting) at time t (s), crank angle
        theta (rad) and speed theta_dot (rad/s)."""
        raise NotImplementedError

    def started(self, t0: float, theta0: float) -> LoadModel:
        """This load with its start-relative settings fixed (default: unchanged)."""
        return self

    def describe(self) -> dict[str, Any]:
        """Plain data describing the load (for results and settings files)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Dynamometer(LoadModel):
    """A dynamometer holding the crank speed with a PI controller.

    Parameters
    ----------
    omega_set : float
        Set speed in rad/s, 5 .. 1100 (50 .. 10,000 rpm).
    t0_load : float
        Feed-forward torque T0 in N m, -1e4 .. 1e4 (the load expected at the
        set speed; the integral makes up the difference).
    kp : float
        Proportional gain in N m s/rad, 0 .. 1e4 (default 6.45: 2 Hz,
        critically damped, with the default engine's 0.2565 kg m^2 of crank,
        rod and piston inertia; :meth:`for_engine` for another engine).
    ki : float
        Integral gain in N m/rad, 0 .. 1e6 (default 40.5, likewise).
    theta0 : float, optional
        Crank angle in rad where the integral starts (default: the run's start).
    t0 : float, optional
        Time in s where the integral starts (default: the run's start).
    """

    omega_set: float
    t0_load: float = 0.0
    kp: float = 6.45
    ki: float = 40.5
    theta0: float | None = None
    t0: float | None = None

    def __post_init__(self) -> None:
        _num("omega_set", self.omega_set, 5.0, 1100.0, "rad/s")
        _num("t0_load", self.t0_load, -1e4, 1e4, "N m")
        _num("kp", self.kp, 0.0, 1e4, "N m s/rad")
        _num("ki", self.ki, 0.0, 1e6, "N m/rad")
        _num("theta0", self.theta0, -1e7, 1e7, "rad", allow_none=True)
        _num("t0", self.t0, -1e7, 1e7, "s", allow_none=True)

    @classmethod
    def for_engine(cls, inertia: float, *, rpm: float, load: float = 0.0,
                   bandwidth_hz: float = DYNO_BANDWIDTH_HZ, damping: float = DYNO_DAMPING,
                   **more) -> Dynamometer:
        """Gains placing the linearised loop's poles: ki = J w^2, kp = 2 zeta J w.

        Parameters
        ----------
        inertia : float
            The engine's rotating inertia J at the crank, kg m^2 (1e-6 .. 100),
            e.g. :func:`rotating_inertia` of the engine's parameters.
        rpm : float
            Set speed, rpm, 50 .. 10,000.
        load : float
            Feed-forward torque T0, N m.
        bandwidth_hz : float
            Closed-loop natural frequency w / 2 pi, Hz, 0.01 .. 100.
        damping : float
            Damping ratio zeta, 0.05 .. 5.
        """
        j = _num("inertia", inertia, 1e-6, 100.0, "kg m^2")
        _num("rpm", rpm, 50.0, 10000.0, "rpm")
        w = 2.0 * math.pi * _num("bandwidth_hz", bandwidth_hz, 0.01, 100.0, "Hz")
        z = _num("damping", damping, 0.05, 5.0, "")
        return cls(rpm * RPM, float(load), kp=2.0 * z * j * w, ki=j * w * w, **more)

    def started(self, t0: float, theta0: float) -> Dynamometer:
        return replace(self, t0=float(t0) if self.t0 is None else self.t0,
                       theta0=float(theta0) if self.theta0 is None else self.theta0)

    def integral(self, t: float, theta: float) -> float:
        """int (omega - omega_set) dt since (t0, theta0), rad."""
        t0 = 0.0 if self.t0 is None else self.t0
        th0 = 0.0 if self.theta0 is None else self.theta0
        return dyno_integral(self.omega_set, t0, th0, t, theta)

    def torque(self, t: float, theta: float, theta_dot: float) -> float:
        t0 = 0.0 if self.t0 is None else self.t0
        th0 = 0.0 if self.theta0 is None else self.theta0
        return dyno_torque(self.omega_set, self.t0_load, self.kp, self.ki, t0, th0, t, theta,
                           theta_dot)

    def describe(self) -> dict[str, Any]:
        return {"model": "dynamometer", "rpm": self.omega_set / RPM, "t0_load_N_m": self.t0_load,
                "kp_N_m_s_per_rad": self.kp, "ki_N_m_per_rad": self.ki}


@dataclass(frozen=True)
class LoadStep(LoadModel):
    """A torque step on top of a base load.

    Parameters
    ----------
    base : float or LoadModel
        The load before the step: a constant in N m or a load model (e.g. a
        :class:`Dynamometer`, which then reacts to the step).
    step : float
        Torque added by the step, N m, -1e4 .. 1e4 (positive: more load).
    at_time : float, optional
        Time of the step, s.
    at_cycle : float, optional
        Engine cycle at whose start the step comes: when theta reaches
        720 deg x at_cycle (theta 0 at gas-exchange TDC), 0 .. 1e4. Give
        exactly one of ``at_time`` and ``at_cycle``.
    rise_time : float
        The step ramps linearly over this time, s, 0 .. 1 (0: a jump).
    """

    base: float | LoadModel
    step: float
    at_time: float | None = None
    at_cycle: float | None = None
    rise_time: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.base, LoadModel):
            _num("base", self.base, -1e4, 1e4, "N m")
        _num("step", self.step, -1e4, 1e4, "N m")
        if (self.at_time is None) == (self.at_cycle is None):
            raise ParameterError("LoadStep needs exactly one of at_time (s) and at_cycle "
                                 "(engine cycles)")
        _num("at_time", self.at_time, -1e7, 1e7, "s", allow_none=True)
        _num("at_cycle", self.at_cycle, 0.0, 1e4, "engine cycles", allow_none=True)
        _num("rise_time", self.rise_time, 0.0, 1.0, "s")
        if self.at_cycle is not None and self.rise_time > 0:
            raise ParameterError("rise_time applies to a step at_time only (a step at_cycle "
                                 "is a jump)")

    def started(self, t0: float, theta0: float) -> LoadStep:
        if isinstance(self.base, LoadModel):
            return replace(self, base=self.base.started(t0, theta0))
        return self

    def fraction(self, t: float, theta: float) -> float:
        """How much of the step acts, 0 .. 1."""
        if self.at_cycle is not None:
            return step_fraction(True, self.at_cycle, 0.0, t, theta)
        return step_fraction(False, self.at_time, self.rise_time, t, theta)

    def torque(self, t: float, theta: float, theta_dot: float) -> float:
        base = (self.base.torque(t, theta, theta_dot) if isinstance(self.base, LoadModel)
                else float(self.base))
        return base + self.step * self.fraction(t, theta)

    def describe(self) -> dict[str, Any]:
        base = self.base.describe() if isinstance(self.base, LoadModel) else float(self.base)
        out = {"model": "step", "base": base, "step_N_m": self.step}
        if self.at_time is not None:
            out["at_time_s"], out["rise_time_s"] = self.at_time, self.rise_time
        else:
            out["at_cycle"] = self.at_cycle
        return out


def load_torque(load, t: float, theta: float = 0.0, theta_dot: float = 0.0) -> float:
    """The torque of any load this package takes (constant, function of time,
    :class:`LoadModel`), N m."""
    if isinstance(load, LoadModel):
        return float(load.torque(t, theta, theta_dot))
    if callable(load):
        return float(load(t))
    return float(load)


def describe_load(load) -> Any:
    """A load as plain data: the constant (N m), "callable", or the model's description."""
    if isinstance(load, LoadModel):
        return load.describe()
    if callable(load):
        return "callable"
    return float(load)
