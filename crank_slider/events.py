"""Events on crank angle and crank speed for :func:`~crank_slider.simulate.simulate`.

An event is what ``solve_ivp`` takes: a function ``g(t, y)`` of time (s) and
the simulator's state vector ``y = (q, v, works)`` whose zeros are the
events, with optional attributes ``terminal`` (bool, or an int: stop at that
many zeros) and ``direction`` (+1 only rising zeros, -1 only falling, 0
both). ``simulate(..., events=[...])`` returns their times and states in
``result.t_events`` and ``result.y_events``; after a terminal event the
result's last sample is the event state. The helpers' events also carry
``linear = (indices, weights, const)``, g = weights @ y[indices] + const, so
that a compiled integrator (:class:`~crank_slider.integrators.CompiledRK4`)
evaluates them without calling Python at every step; an event without it
works everywhere, only slower there.

The helpers build such functions for the rigid crank angle theta (the
crankshaft's mass-weighted mean rotation for the elastic plant; the crank
joint for the rigid one, :meth:`CrankSlider.crank_projection`) and its rate.
For example, N engine cycles of 720 degrees from theta0::

    ev = engine_cycles_event(plant, 4, theta0=0.0)
    res = simulate(plant, (0.0, 1.0), theta_dot0=150.0, events=[ev])
    res.theta[-1]  # = 4 * 4 pi, to the event locator's tolerance

A function of your own works the same way, e.g. on the gear-end encoder::

    def gear_at_90_deg(t, y):
        return plant.sensors(y[:plant.nq])[0] - math.pi / 2
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider

__all__ = ["crank_angle_event", "crank_speed_event", "engine_cycles_event",
           "crank_angle_of_state", "crank_speed_of_state", "Event"]

Event = Callable[[float, np.ndarray], float]


def _check(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def crank_angle_of_state(plant: CrankSlider) -> Callable[[np.ndarray], float]:
    """A function y -> theta (rad) reading the rigid crank angle from a state vector."""
    idx, w = plant.crank_projection()
    return lambda y: float(w @ y[idx])


def crank_speed_of_state(plant: CrankSlider) -> Callable[[np.ndarray], float]:
    """A function y -> theta_dot (rad/s) reading the rigid crank speed from a state vector."""
    idx, w = plant.crank_projection()
    idx = idx + plant.nq
    return lambda y: float(w @ y[idx])


def crank_angle_event(plant: CrankSlider, theta: float, *, terminal: bool | int = True,
                      direction: int = 1) -> Event:
    """Event where the rigid crank angle reaches ``theta`` (rad, cumulative).

    Parameters
    ----------
    plant : CrankSlider
    theta : float
        Crank angle in rad (0 = gas-exchange TDC, firing TDC at 2 pi).
    terminal : bool or int
        Stop the run at the event (or at its n-th zero).
    direction : {1, -1, 0}
        1: crossing with the angle rising (forward rotation), -1 falling, 0 both.
    """
    theta = _check("theta", theta)
    if direction not in (-1, 0, 1):
        raise ValueError(f"direction must be -1, 0 or 1, got {direction!r}")
    angle = crank_angle_of_state(plant)

    def event(t: float, y: np.ndarray) -> float:
        return angle(y) - theta

    event.terminal = terminal
    event.direction = direction
    # g = weights @ y[indices] + const: lets a compiled integrator evaluate it vectorised
    idx, w = plant.crank_projection()
    event.linear = (idx, w, -theta)
    event.__name__ = f"crank_angle_{math.degrees(theta):g}deg"
    return event


def engine_cycles_event(plant: CrankSlider, n_cycles: int, *, theta0: float = 0.0,
                        terminal: bool = True) -> Event:
    """Event after ``n_cycles`` engine cycles of 720 deg: theta = theta0 + 4 pi n_cycles.

    ``theta0`` is the run's initial crank angle (rad). The rotation is
    forward (rising angle).
    """
    if isinstance(n_cycles, bool) or not isinstance(n_cycles, (int, np.integer)) \
            or not 1 <= n_cycles <= 100_000:
        raise ValueError(f"n_cycles must be an integer in [1, 100000], got {n_cycles!r}")
    theta0 = _check("theta0", theta0)
    ev = crank_angle_event(plant, theta0 + 4.0 * math.pi * int(n_cycles), terminal=terminal,
                           direction=1)
    ev.__name__ = f"engine_cycles_{int(n_cycles)}"
    return ev


def crank_speed_event(plant: CrankSlider, speed: float, *, terminal: bool | int = True,
                      direction: int = -1) -> Event:
    """Event where the rigid crank speed crosses ``speed`` (rad/s).

    ``direction`` -1 (default): the speed falling through ``speed``
    (e.g. the engine slowing to 500 rpm = 52.4 rad/s); +1 rising; 0 both.
    """
    speed = _check("speed", speed)
    if direction not in (-1, 0, 1):
        raise ValueError(f"direction must be -1, 0 or 1, got {direction!r}")
    rate = crank_speed_of_state(plant)

    def event(t: float, y: np.ndarray) -> float:
        return rate(y) - speed

    event.terminal = terminal
    event.direction = direction
    idx, w = plant.crank_projection()
    event.linear = (idx + plant.nq, w, -speed)
    event.__name__ = f"crank_speed_{speed:g}rad_s"
    return event
