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
from crank_slider.gas import GasPressureTable, WiebeDieselPressure
from crank_slider.load import Dynamometer, LoadStep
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


def _plant_scalars(plant, forcing, state):
    return _python_scalars(plant, forcing, state, entry="_applied_scalars")


def _python_scalars(plant, forcing, state, entry="_applied_scalars_python"):
    """The 14 scalars as the Python path gives them (Forcing's callables and
    friction_components)."""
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
    # friction_components' scalar path, as plant._applied_scalars ran before the kernels
    fric, f_piston, torques = getattr(plant, entry)(kin, vel, p_gas, t_load, forcing.friction)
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


def _user_table():
    """A measured-looking trace on a closed, shifted, uneven span (-100 .. 620 deg)."""
    rng = np.random.default_rng(7)
    deg = np.sort(np.concatenate([[-100.0], rng.uniform(-99.0, 619.0, 300)]))
    deg = np.append(np.unique(np.round(deg, 3)), 620.0)
    p = 1.2e5 + 5e6 * np.exp(-(((deg - 365.0) / 40.0) ** 2)) + 3e3 * rng.standard_normal(deg.size)
    p[-1] = p[0]
    return GasPressureTable(deg, p)


WIEBE = WiebeDieselPressure.for_engine(P0)
PCC = P0.crankcase_pressure
DYNO = Dynamometer.for_engine(0.2565, rpm=1432.0, load=15.0)
FORCINGS = {
    "default": lambda: Forcing(WIEBE, PCC, 12.0, True),
    "motored": lambda: Forcing(WiebeDieselPressure.for_engine(P0, firing=False), PCC, 0.0,
                               True),
    "no gas": lambda: Forcing(None, PCC, -3.5, True),
    "table": lambda: Forcing(_user_table(), 9.0e4, 30.0, True),
    "no friction": lambda: Forcing(WIEBE, PCC, 12.0, False),
    "dynamometer": lambda: Forcing(WIEBE, PCC, DYNO, True),
    "dynamometer started": lambda: Forcing(WIEBE, PCC, DYNO.started(0.02, 1.5), True),
    "step at time": lambda: Forcing(WIEBE, PCC, LoadStep(20.0, 15.0, at_time=0.2,
                                                         rise_time=0.05), True),
    "step at cycle": lambda: Forcing(WIEBE, PCC, LoadStep(20.0, -5.0, at_cycle=1.0), True),
    "steps on dyno": lambda: Forcing(
        WIEBE, PCC, LoadStep(LoadStep(DYNO.started(0.0, 0.3), 8.0, at_time=0.25), -3.0,
                             at_cycle=2.0).started(0.1, 0.0), True),
    "scaled friction": lambda: Forcing(WIEBE, PCC, 0.0, True),
}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", list(FORCINGS))
def test_kernel_matches_python_path(rigid, backend, name):
    forcing = FORCINGS[name]()
    plant = rigid
    if name == "scaled friction":
        plant = CrankSlider(P0.replace(friction=P0.friction.replace(scale=1.7, n_valves=4)),
                            elastic=False)
    cf = fk.compile_forcing(plant, forcing)
    run = _kernel(backend)
    states = _random_states(12)
    got = np.array([run(cf.consts, cf.gas_tab, *map(float, s), np.empty(fk.N_OUT))
                    for s in states])
    ref = np.array([_python_scalars(plant, forcing, s) for s in states])
    _assert_same(got, ref, f"{name} ({backend})")
    if backend == BACKENDS[-1]:
        # the plant's own entry point (the kernel's piston_scalars) agrees too
        plant_path = np.array([_plant_scalars(plant, forcing, s) for s in states])
        _assert_same(plant_path, ref, f"{name} (plant._applied_scalars)")
    # every state of the random set exercises the forcing (no vacuous comparison):
    # some pressure, load and friction are non-zero where they should be
    assert np.any(got[:, fk.OUT_P_GAS] != 0.0) == (forcing.gas is not None)
    assert np.any(got[:, fk.OUT_FRICTION:] != 0.0) == forcing.friction


# ------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("backend", BACKENDS)
def test_friction_terms_by_hand(rigid, backend):
    """Table 1 evaluated by hand where the smoothing is exactly inactive.

    At firing TDC (360 deg, the middle of the 270-450 deg ring window: 90 deg
    from each 2-deg step, where tanh is exactly 1 in floats), with |V_p| and
    theta_dot far above their smoothing widths (tanh(v / 0.05) = 1) and
    |cos theta| = 1, every smooth function is its exact counterpart to below
    1e-15, and 1 / sqrt(theta_dot) to 1e-12 (|theta_dot| >= 15 eps).
    """
    p = P0.replace(friction=P0.friction.replace(scale=1.3))
    fp = p.friction
    plant = CrankSlider(p, elastic=False)
    consts = fk.plant_consts(p, friction=True)
    run = _kernel(backend, "piston_scalars")
    th, w, v, pr = 2.0 * math.pi, 150.0, 4.0, 6.0e6
    out = run(consts, pr, 7.0, th, w, v, np.empty(fk.N_OUT))
    d, d1, r, mu = p.bore, p.journal_diameter, p.crank_radius, fp.oil_viscosity
    n, wr, pe = fp.n_compression_rings, fp.ring_width, fp.ring_elastic_pressure
    k = 1.3
    f_rm = -k * 0.252 * math.pi * d * n * wr * (pr + pe) * (1.0 - math.sin(th))
    f_rv = -k * 23.0 * math.sqrt(mu * v * wr * (pr + pe)) * 1.4 * n * d
    f_sk = -k * mu * v * d * fp.skirt_length / fp.skirt_clearance
    t_vt = -k * 0.26 * fp.n_valves * fp.valve_spring_load / math.sqrt(w) * (2.0 / math.pi) * r
    t_a = -k * 9.6 * mu * w
    t_lb = -k * 0.5 * (math.pi / 4.0) * d * d * pr * 1.0 * (0.5 * d1) / math.sqrt(w)
    hand = [f_rm, f_rv, f_sk, t_vt, t_a, t_lb]
    # 1e-12 relative: 1/sqrt(theta_dot) smoothing (< 1e-12) and operation order
    np.testing.assert_allclose(out[fk.OUT_FRICTION:], hand, rtol=1e-12, atol=0.0)
    area = math.pi * d * d / 4.0
    np.testing.assert_allclose(out[fk.OUT_F_PISTON], -pr * area + f_rm + f_rv + f_sk,
                               rtol=1e-12)
    half = 0.5 * (t_a + t_lb)
    np.testing.assert_allclose(out[fk.OUT_TORQUES:fk.OUT_FRICTION],
                               [t_vt, half, half, -7.0, 0.0], rtol=1e-12, atol=0.0)
    # away from the window (gas-exchange TDC, 180 deg from its centre) F_rm is
    # below exp(-4 (2 pi - pi/2) / width) of its size: 0 in floats (< 1e-30 N)
    out0 = run(consts, pr, 7.0, 4.0 * math.pi, w, v, np.empty(fk.N_OUT))
    assert abs(out0[fk.OUT_FRICTION]) < 1e-30
    assert plant.params.friction.scale == 1.3


@pytest.mark.parametrize("backend", BACKENDS)
def test_gas_table_at_its_nodes(rigid, backend):
    """At a table row the interpolant is the row's pressure (the cubic's constant
    term, s = 0): equal to 1e-12 relative (wrap arithmetic of the angle, one
    cycle away, rounds the node by ~1e-15 rad at most against a 0.5 deg cell)."""
    table = _user_table()
    cf = fk.compile_forcing(rigid, Forcing(table, 0.0, 0.0, False))
    gas = _kernel(backend, "gas_scalar")
    deg = table.crank_angle_deg[:-1]  # the closing row repeats the first
    for cycle in (0, 1, -2):
        got = np.array([gas(cf.consts, cf.gas_tab, math.radians(a) + 4.0 * math.pi * cycle)
                        for a in deg])
        np.testing.assert_allclose(got, table.pressure_pa[:-1], rtol=1e-12, atol=0.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_load_laws_by_hand(rigid, backend):
    load = _kernel(backend, "load_scalar")
    dyno = Dynamometer(150.0, t0_load=10.0, kp=6.0, ki=40.0, theta0=0.5, t0=0.01)
    c = fk.compile_forcing(rigid, Forcing(None, 0.0, dyno, False)).consts
    t, th, w = 0.21, 31.0, 148.0
    # the PI law written out: T0 + kp (w - w_set) + ki (theta - theta0 - w_set (t - t0))
    np.testing.assert_allclose(load(c, t, th, w), 10.0 + 6.0 * (w - 150.0)
                               + 40.0 * (th - 0.5 - 150.0 * (t - 0.01)), rtol=1e-13)
    ramp = LoadStep(20.0, 10.0, at_time=0.1, rise_time=0.04)
    c = fk.compile_forcing(rigid, Forcing(None, 0.0, ramp, False)).consts
    # before, half-way up and after the ramp: 20, 25 and 30 N m (1e-13: one division)
    for t, want in ((0.09, 20.0), (0.12, 25.0), (0.5, 30.0)):
        np.testing.assert_allclose(load(c, t, 0.0, 0.0), want, rtol=1e-13)
    at_cycle = LoadStep(20.0, -5.0, at_cycle=2.0)
    c = fk.compile_forcing(rigid, Forcing(None, 0.0, at_cycle, False)).consts
    assert load(c, 0.0, 8.0 * math.pi - 1e-9, 0.0) == 20.0  # exact: no arithmetic
    assert load(c, 0.0, 8.0 * math.pi, 0.0) == 15.0


# ------------------------------------------------- what does not compile, fallback
def _dyno_subclass():
    class Mine(Dynamometer):
        def torque(self, t, theta, theta_dot):
            return 2.0 * super().torque(t, theta, theta_dot)

    return Mine(150.0)


@pytest.mark.parametrize("what, forcing", [
    ("gas", lambda: Forcing(lambda th: 1e5 + 0.0 * th, PCC, 0.0, True)),
    ("load", lambda: Forcing(WIEBE, PCC, lambda t: 3.0 * t, True)),
    ("load model", lambda: Forcing(WIEBE, PCC, _dyno_subclass(), True)),
    ("step over a function", lambda: Forcing(WIEBE, PCC, LoadStep(_dyno_subclass(), 1.0,
                                                                   at_time=0.0), True)),
])
def test_uncompilable_forcing_raises_and_plant_ode_falls_back(rigid, what, forcing):
    from crank_slider.dynamics import PlantODE

    f = forcing()
    with pytest.raises(fk.ForcingNotCompilable) as err:
        fk.compile_forcing(rigid, f)
    assert isinstance(err.value, TypeError) and err.value.reason
    ode = PlantODE(rigid, f)
    assert ode.compiled_reason == err.value.reason
    q, v = rigid.initial_state(1.0, 150.0)
    a, power, p_gas, t_load = ode.evaluate(0.3, q, v)[:4]
    # the Python path ran: pressure and load from the forcing's own callables
    assert p_gas == f.pressure(float(q[rigid.i_crank]))
    assert t_load == f.load_torque(0.3, float(q[rigid.i_crank]), float(v[rigid.i_crank]))
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(power))


def test_float32_friction_parameters_do_not_compile(rigid):
    params = P0.replace(friction=P0.friction.replace(oil_viscosity=np.float32(0.01)))
    plant = CrankSlider(params, elastic=False)
    with pytest.raises(fk.ForcingNotCompilable, match="float64"):
        fk.compile_forcing(plant, Forcing(WIEBE, PCC, 0.0, True))
    # without friction nothing of the parameters is read: it compiles
    fk.compile_forcing(plant, Forcing(WIEBE, PCC, 0.0, False))
    # the plant's own forces take friction_components then (its numpy path for
    # such fields): the friction returned is friction_components' at that state
    from crank_slider.friction import friction_components

    q, v = plant.initial_state(2.0 * math.pi + 0.2, 150.0)
    kin = plant.station_kinematics(q)
    fric = plant.applied_forces(q, v, 3e6, 0.0, kinematics=kin)[2]
    ref = friction_components(params.friction, bore=params.bore,
                              journal_diameter=params.journal_diameter,
                              crank_radius=params.crank_radius, theta=float(kin.angles[-1]),
                              theta_dot=float(kin.jz[-1] @ v),
                              piston_velocity=float(v[plant.i_piston]), pressure=3e6)
    assert tuple(fric) == tuple(ref)  # the same call: identical floats


@pytest.fixture(scope="module")
def elastic():
    return CrankSlider(P0)


def _plant_states(plant, seed, n=12):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q, v = plant.initial_state(float(rng.uniform(0.0, 4.0 * math.pi)),
                                   float(rng.uniform(60.0, 200.0)))
        idx = plant.elastic_joint_indices
        if idx.size:  # small elastic deflections and rates, consistent with the closures
            q = q.copy()
            v = v.copy()
            q[idx] += rng.normal(0.0, 1e-5, idx.size)
            v[idx] += rng.normal(0.0, 1e-2, idx.size)
            q = plant.project_position(q)
            v = plant.project_velocity(q, v)
        out.append((float(rng.uniform(0.0, 0.3)), q, v))
    return out


@pytest.mark.parametrize("which", ["rigid", "elastic"])
@pytest.mark.parametrize("name", ["default", "steps on dyno", "no friction", "table"])
def test_plant_ode_kernel_matches_python_forces(request, which, name):
    """PlantODE.evaluate through the compiled kernel against its Python path (the
    forcing's callables, plant.applied_forces) and against generalized_forces'
    per-part vectors (an independent assembly: each power is part @ v)."""
    from crank_slider.dynamics import WORK_NAMES, PlantODE

    plant = request.getfixturevalue(which)
    forcing = FORCINGS[name]()
    ode = PlantODE(plant, forcing)
    assert ode.compiled_reason is None
    for t, q, v in _plant_states(plant, 3):
        kin = plant.station_kinematics(q)
        a, power, p_gas, t_load, fric = ode.evaluate(t, q, v)[:5]
        tau_py, power_py, p_py, l_py, fric_py = ode._python_forces(t, q, v, kin)
        # same formulas, same floats (sums in another order): 1e-12 of the largest term
        assert p_gas == pytest.approx(p_py, rel=1e-12, abs=1e-6)
        assert t_load == pytest.approx(l_py, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(fric, fric_py, rtol=1e-12, atol=1e-12 * max(map(abs, fric)))
        np.testing.assert_allclose(power, power_py, rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(power_py)))
        tau_ref, parts, _ = plant.generalized_forces(q, v, p_gas, t_load,
                                                     friction=forcing.friction, kinematics=kin)
        np.testing.assert_allclose(tau_py, tau_ref, rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(tau_ref)))
        plant.station_kinematics(q)
        a_ref = plant.accelerations(q, v, tau_ref, kinematics_ready=plant.elastic)[0]
        # the accelerations of the kernel's tau: as close as the forces (1e-12 of the
        # largest), the constrained solve being well conditioned
        np.testing.assert_allclose(a, a_ref, rtol=1e-10, atol=1e-10 * np.max(np.abs(a_ref)))
        parts_power = {"gas": parts["gas"] @ v, "load": parts["load"] @ v,
                       "damping": parts["damping"] @ v if "damping" in parts else 0.0}
        for k in WORK_NAMES[2:-1]:
            parts_power[k] = parts[k] @ v
        want = np.array([parts_power[k] for k in WORK_NAMES])
        np.testing.assert_allclose(power, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_without_numba_the_python_kernels_run(rigid, monkeypatch):
    """With numba missing, kernels() is None and kernel(name) is the Python function:
    PlantODE gives the compiled path's numbers (to 1e-12 relative)."""
    from crank_slider.dynamics import PlantODE

    forcing = FORCINGS["steps on dyno"]()
    states = _plant_states(rigid, 5)
    with_numba = [PlantODE(rigid, forcing).evaluate(t, q, v)[:2] for t, q, v in states]
    tau_numba = [rigid.applied_forces(q, v, 2e6, 5.0)[0] for _, q, v in states]
    monkeypatch.setattr(fk, "_COMPILED", None)
    monkeypatch.setattr(fk, "_NUMBA_ERROR", "No module named 'numba'")
    assert fk.kernels() is None and not fk.numba_available()
    assert fk.kernel("applied_scalars") is fk.applied_scalars
    ode = PlantODE(rigid, forcing)
    assert ode._plant_forces is fk.plant_forces
    for (t, q, v), (a_ref, p_ref) in zip(states, with_numba, strict=True):
        a, power = ode.evaluate(t, q, v)[:2]
        np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(a_ref)))
        np.testing.assert_allclose(power, p_ref, rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(p_ref)))
    for (_, q, v), tau_ref in zip(states, tau_numba, strict=True):
        tau = rigid.applied_forces(q, v, 2e6, 5.0)[0]
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(tau_ref)))


def test_layout_constants():
    assert fk.STATIONS == STATIONS
    assert fk.N_OUT == 14 and fk.OUT_TORQUES == 3 and fk.OUT_FRICTION == 8
    from crank_slider.plant import FRICTION_TERMS

    assert fk.FRICTION_TERMS == FRICTION_TERMS
    # the packed friction slots read back as the parameters' own floats
    c = fk.plant_consts(P0)
    back = fk._friction_params(c)
    assert back == tuple(getattr(P0.friction, f) for f in fk.FRICTION_FIELDS)
