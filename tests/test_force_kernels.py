"""The compiled force kernels (crank_slider.force_kernels) against the Python paths.

The kernels compile the same source as the Python paths (friction._friction_terms,
gas.pchip_eval, load.dyno_torque / step_fraction), so at the same state they
give the same floats up to the rounding of libm's tanh against numpy's in the
friction window's steps (at most an ulp: see crank_slider.friction). Closed
forms check the formulas themselves: the friction terms by hand at chosen
states, the gas table at its nodes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider import force_kernels as fk
from crank_slider.dynamics import Forcing
from crank_slider.gas import WiebeDieselPressure
from crank_slider.plant import STATIONS, StationKinematics

P0 = EngineParameters.default()
BACKENDS = ["python"] + (["numba"] if fk.numba_available() else [])


@pytest.fixture(scope="module")
def rigid():
    return CrankSlider(P0, elastic=False)


def _kernel(backend, name="applied_scalars"):
    return getattr(fk, name) if backend == "python" else fk.kernels()[name]


def _random_states(seed, n=300):
    """(t, ang_pin, w_pin, v_piston, theta, theta_dot) spread over two cycles, with some
    states near standstill and near piston reversal."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-4.0 * math.pi, 8.0 * math.pi, n)
    w = rng.uniform(40.0, 220.0, n)
    w[::17] = rng.normal(0.0, 1.0, w[::17].size)
    v = rng.uniform(-15.0, 15.0, n)
    v[::13] = rng.normal(0.0, 0.03, v[::13].size)
    t = rng.uniform(0.0, 0.5, n)
    theta = ang + rng.normal(0.0, 1e-3, n)
    theta_dot = w + rng.normal(0.0, 0.5, n)
    return np.column_stack([t, ang, w, v, theta, theta_dot])


def _python_scalars(plant, forcing, state):
    """The 14 scalars as the Python path gives them (Forcing, plant._applied_scalars)."""
    t, ang, w, v_p, theta, theta_dot = (float(x) for x in state)
    p_gas = forcing.pressure(ang)
    t_load = forcing.load_torque(t, theta, theta_dot)
    # the plant reads the pin's angle from kin.angles and its rate as jz[pin] @ v:
    # one joint velocity = w on the pin row, v_p on the piston joint
    nv = plant.nv
    jz = np.zeros((len(STATIONS), nv))
    vel = np.zeros(nv)
    spare = [i for i in range(nv) if i != plant.i_piston][0]
    jz[STATIONS.index("pin"), spare] = 1.0
    vel[spare] = w
    vel[plant.i_piston] = v_p
    kin = StationKinematics(jz, np.full(len(STATIONS), ang))
    fric, f_piston, torques = plant._applied_scalars(kin, vel, p_gas, t_load, forcing.friction)
    return np.concatenate([[p_gas, t_load, f_piston], torques, list(fric)])


def _assert_same(got, ref, what):
    # Same formulas on the same floats: equal to 1e-12 relative. The floor
    # (1e-12 of each column's largest magnitude) covers terms that cancel to
    # near zero, where libm's and numpy's tanh (one ulp apart) in the ring
    # window's steps leave ~1e-16 of the term's scale.
    scale = np.max(np.abs(ref), axis=0)
    err = np.abs(got - ref)
    tol = 1e-12 * np.maximum(np.abs(ref), scale)
    bad = np.argwhere(err > tol)
    assert bad.size == 0, (f"{what}: {bad.shape[0]} mismatches, first at state "
                           f"{bad[0][0]} slot {bad[0][1]}: {got[tuple(bad[0])]!r} against "
                           f"{ref[tuple(bad[0])]!r}")


FORCINGS = {
    "default": lambda: Forcing(WiebeDieselPressure.for_engine(P0), P0.crankcase_pressure, 12.0,
                               True),
}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(FORCINGS))
def test_kernel_matches_python_path(rigid, backend, name):
    forcing = FORCINGS[name]()
    cf = fk.compile_forcing(rigid, forcing)
    run = _kernel(backend)
    states = _random_states(12)
    got = np.array([run(cf.consts, cf.gas_tab, *map(float, s), np.empty(fk.N_OUT))
                    for s in states])
    ref = np.array([_python_scalars(rigid, forcing, s) for s in states])
    _assert_same(got, ref, f"{name} ({backend})")
