"""The fast observer paths against the reference implementation and Pinocchio.

* TabulatedPOmega (crank-angle tables) against p_omega_friction (Pinocchio);
* the observer's float kernels (compiled by numba when installed, else pure
  Python) against NominalModel.rhs and a direct Pinocchio evaluation of the
  nominal model, and the observer's outputs against the original numpy
  formulation (backend "reference") on a real plant record.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import observer.smo as smo
from crank_slider import CrankSlider, EngineParameters
from observer.cases import CASES, simulate_case_plant
from observer.nominal import NominalModel
from observer.p_omega import TabulatedPOmega, p_omega_friction
from observer.smo import SlidingModeObserver, design_gains

P0 = EngineParameters.default()
X0 = (0.0, 5e-5, 5e-5, CASES[2]["observer_theta_dot0"], 0.0, 0.0)
LOAD = CASES[2]["load"]
BACKENDS = ["python"] + (["numba"] if smo.numba_available() else [])


@pytest.fixture(scope="module")
def rigid():
    return CrankSlider(P0, elastic=False)


@pytest.fixture(scope="module")
def tab(rigid):
    return TabulatedPOmega(rigid)


@pytest.fixture(scope="module")
def nominal():
    return NominalModel(P0)


@pytest.fixture(scope="module")
def gains(nominal):
    return design_gains(nominal)


@pytest.fixture(scope="module")
def record():
    # case 2 (1432 rpm), one engine cycle of the elastic plant, 100 kHz sensors
    return simulate_case_plant(2, cycles=1)


def _random_states(rng, m):
    return (rng.uniform(-3.0, 30.0, m), rng.uniform(40.0, 220.0, m),
            rng.uniform(-5e3, 5e3, m), rng.uniform(-1e5, 1.2e7, m), rng.uniform(0.0, 60.0, m))


# ------------------------------------------------------------ P-omega tables
def test_tabulated_p_omega_matches_pinocchio(rigid, tab):
    # 300 seeded random states (any angle, speed, acceleration, cylinder
    # pressure up to 120 bar, load): 1e-8 of the largest |T_f| (measured
    # 1.3e-13 of 3.6e3 N m), array path and scalar path bit for bit alike
    rng = np.random.default_rng(30)
    th, thd, thdd, pg, tl = _random_states(rng, 300)
    ref = p_omega_friction(rigid, th, thd, thdd, pg, tl)
    got = tab(th, thd, thdd, pg, tl)
    assert got.shape == ref.shape
    assert np.max(np.abs(got - ref)) < 1e-8 * np.max(np.abs(ref))
    for k in range(0, 300, 7):
        s = tab(float(th[k]), float(thd[k]), float(thdd[k]), float(pg[k]), float(tl[k]))
        assert isinstance(s, float)
        assert s == got[k]
    # np.float64 and int scalars take the scalar path as well
    assert tab(np.float64(th[0]), thd[0], thdd[0], pg[0], 10) == pytest.approx(
        p_omega_friction(rigid, th[0], thd[0], thdd[0], pg[0], 10), rel=1e-9, abs=1e-9)
    # the light-load part alone (no combustion, small accelerations) too
    th, thd = th[:50], thd[:50]
    ref = p_omega_friction(rigid, th, thd, 100.0, 1e5, 31.0)
    assert np.max(np.abs(tab(th, thd, 100.0, 1e5, 31.0) - ref)) < 1e-8 * np.max(np.abs(ref))


def test_tabulated_p_omega_tables_and_broadcasting(rigid, tab):
    # J includes the crank's own inertia: J = S^T M S from Pinocchio
    th = np.array([0.1, 1.3, 2.9, 4.4, 6.0])
    j = rigid.effective_inertia(th)
    assert np.allclose(tab.tables_at(th)["J"], j, rtol=1e-10, atol=0)
    out = tab(th[:, None], np.array([100.0, 150.0]), 0.0, 2e5, 10.0)
    assert out.shape == (5, 2)
    assert isinstance(tab(np.array(0.3), 100.0, 0.0, 0.0, 0.0), float)
    # periodic in theta (cumulative angles, negative angles)
    assert tab(0.3 + 8 * math.pi, 120.0, 5.0, 1e6, 3.0) == pytest.approx(
        tab(0.3, 120.0, 5.0, 1e6, 3.0), rel=1e-12)
    assert tab(-0.3, 120.0, 5.0, 1e6, 3.0) == pytest.approx(
        tab(2 * math.pi - 0.3, 120.0, 5.0, 1e6, 3.0), rel=1e-12)


def test_tabulated_p_omega_bad_input(rigid, tab):
    for k, name in enumerate(("theta", "theta_dot", "theta_ddot", "p_gas", "t_load")):
        args = [0.3, 100.0, 0.0, 1e5, 10.0]
        args[k] = float("nan")
        with pytest.raises(ValueError, match=name):
            tab(*args)
        with pytest.raises(ValueError, match=name):
            tab(*[np.array([a, a]) for a in args])
    with pytest.raises(ValueError, match="theta"):
        tab(float("inf"), 100.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="rigid plant"):
        TabulatedPOmega(CrankSlider(P0))


# -------------------------------------------------- the observer's kernels
def _nominal_from_pinocchio(nm, x, p_gas, t_load):
    """x_r_dot of eq. 13 with the rigid terms straight from the Pinocchio plant."""
    rig = nm.rigid
    b = np.array([1.0, *nm.modal.pin])
    f = np.array([1.0, *nm.modal.flywheel])
    phi = float(b @ x[:3])
    phid = float(b @ x[3:])
    q, v = rig.assemble(phi, 1.0)
    col = list(rig.independent).index(rig.i_crank)
    s = rig.null_space(q)[:, col]
    mm = rig.mass_matrix(q)
    grav = rig.bias_forces(q, np.zeros(rig.nv))
    a0 = rig.acceleration_from_independent(q, v, np.zeros(1))
    js = s @ mm @ s - nm.i_crank
    dj_half = s @ (mm @ a0 + rig.bias_forces(q, v) - grav)
    g = -p_gas * nm.params.piston_area * s[rig.i_piston] - s @ grav - dj_half * phid**2
    d = np.diag([nm.i_crank, *nm.modal.mass])
    mu, w = nm.modal.mass, nm.modal.omega
    zeta = nm.params.structural_damping_ratio
    force = b * g - f * t_load
    force[1:] -= mu * w**2 * x[1:3] + 2 * zeta * mu * w * x[4:]
    return np.concatenate([x[3:], np.linalg.solve(d + js * np.outer(b, b), force)])


@pytest.mark.parametrize("backend", BACKENDS)
def test_kernel_rhs_matches_nominal_model_and_pinocchio(nominal, gains, backend):
    # the kernel's model part f = x_dot + injection: NominalModel.rhs to
    # 1e-13 (the same operations), the Pinocchio evaluation to 1e-8
    obs = SlidingModeObserver(nominal, gains, X0)
    obs.backend = backend
    rng = np.random.default_rng(31)
    for _ in range(12):
        x = np.array([rng.uniform(-1, 20), *rng.normal(scale=3e-5, size=2),
                      rng.uniform(50, 200), *rng.normal(scale=0.5, size=2)])
        y = nominal.cbar @ (x[:3] + rng.normal(scale=1e-6, size=3))
        pg, tl = float(rng.uniform(0, 1e7)), float(rng.uniform(0, 50))
        xd = obs._derivative(x, y, pg, tl)
        f = xd + obs.injection
        ref = np.array(nominal.rhs(x, pg, tl))
        bound = 1e-13 * np.abs(ref) + 4 * np.finfo(float).eps * np.abs(obs.injection)
        assert np.all(np.abs(f - ref) <= bound)
        pin = _nominal_from_pinocchio(nominal, x, pg, tl)
        assert np.max(np.abs(f - pin)) <= 1e-8 * np.max(np.abs(pin[3:]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_kernel_injection_matches_reference(nominal, gains, backend):
    # y = 0, so that x_m = 0 exactly on both sides (away from it the two
    # differ by the round-off of Cbar^-1 y times gains of up to ~1e9), errors
    # inside and outside the boundary layers: the same to 1e-14
    obs = SlidingModeObserver(nominal, gains, X0)
    obs.backend = backend
    rng = np.random.default_rng(32)
    for _ in range(20):
        x = np.array([*(rng.normal(size=3) * gains.boundary_layer * 2), rng.uniform(50, 200),
                      *rng.normal(scale=0.5, size=2)])
        pg, tl = float(rng.uniform(0, 1e7)), float(rng.uniform(0, 50))
        xd = obs._derivative(x, np.zeros(3), pg, tl)
        inj = obs.injection.copy()
        xd_ref = obs._derivative_reference(x, np.zeros(3), pg, tl)
        assert np.allclose(xd, xd_ref, rtol=1e-14, atol=0)
        assert np.allclose(inj, obs.injection, rtol=1e-14, atol=0)


def _run_steps(obs, t, y, pg, tl):
    xs = np.zeros((t.size, 6))
    xd = np.zeros((t.size, 6))
    for k in range(t.size):
        xs[k] = obs.step(t[k], y[k], float(pg[k]), tl)
        xd[k] = obs.xdot
    return xs, xd


def _rel(a, ref):
    """Largest deviation per component over the run / largest |component|."""
    return np.max(np.max(np.abs(a - ref), axis=0) / np.max(np.abs(ref), axis=0))


@pytest.mark.parametrize("stride, tol", [(1, 1e-10), (12, 5e-10)])
def test_fast_observer_matches_reference_on_record(nominal, gains, record, stride, tol):
    # 3000 samples of the real 1432-rpm record at the sensor rate (0.086 deg
    # per sample, 1 RK4 sub-step) and every 12th (1.03 deg, 6 sub-steps).
    # The kernels sum x_m = Cbar^-1 y left to right, numpy's 3 x 3 product
    # goes through BLAS: round-off apart, both are the same computation.
    # Measured, largest over the 12 components of x_hat and x_hat_dot, each
    # relative to its largest value: 1.2e-11 at 100 kHz, 1.1e-10 at 1 deg
    # (x_hat_dot of q1; the reference itself moves by 2.5e-10 there when y
    # is changed by 1 ulp), hence 1e-10 and 5e-10.
    idx = np.arange(0, record.t.size, stride)[:3000]
    t, y, pg = record.t[idx], record.y[idx], record.p_gas[idx]
    ref_obs = SlidingModeObserver(nominal, gains, X0)
    ref_obs.backend = "reference"
    xs_ref, xd_ref = _run_steps(ref_obs, t, y, pg, LOAD)
    results = {}
    for backend in BACKENDS:
        obs = SlidingModeObserver(nominal, gains, X0)
        obs.backend = backend
        xs, xd = _run_steps(obs, t, y, pg, LOAD)
        assert _rel(xs, xs_ref) < tol
        assert _rel(xd, xd_ref) < tol
        # the injection is a term of x_hat_dot: the same bound on the same
        # scale, per component (an absolute 1e-9 of the largest injection
        # component failed for q1's rate once the gains were decoupled: its
        # 6e8 1/s^2 diagonal gain times the ~2e-14 rad round-off of q1_m =
        # 5.9 (y1 - y2) - 54 y3 is 1.4e-5 rad/s^2, 7e-11 of q1_ddot's scale)
        assert np.all(np.abs(obs.injection - ref_obs.injection)
                      < tol * np.max(np.abs(xd_ref), axis=0))
        results[backend] = (xs, xd)
        # run() over the record gives the same as stepping, and the same state
        obs2 = SlidingModeObserver(nominal, gains, X0)
        obs2.backend = backend
        xs2, xd2 = obs2.run(t, y, pg, LOAD)
        assert np.array_equal(xs2, xs) and np.array_equal(xd2, xd)
        assert np.array_equal(obs2.x, obs.x) and np.array_equal(obs2.xdot, obs.xdot)
        assert np.array_equal(obs2.injection, obs.injection) and obs2.t == obs.t
    if "numba" in results:
        # compiled and pure Python: the same floating-point operations
        for a, b in zip(results["numba"], results["python"], strict=True):
            assert np.allclose(a, b, rtol=1e-14, atol=0)
    # the reference still converges (the record is a real one)
    assert abs(xs_ref[-1, 3] / (y[-1, 0] - y[-2, 0]) * (t[-1] - t[-2]) - 1) < 0.01


@pytest.mark.skipif("numba" not in BACKENDS, reason="numba not installed")
def test_compiled_run_in_chunks_and_continuing(nominal, gains, record):
    # run() in chunks (progress bar), and a run continuing a stepped observer
    idx = np.arange(0, 4000, 3)
    t, y, pg = record.t[idx], record.y[idx], record.p_gas[idx]
    a = SlidingModeObserver(nominal, gains, X0)
    xs, xd = a.run(t, y, pg, LOAD, progress=True)
    b = SlidingModeObserver(nominal, gains, X0)
    b.backend = "python"
    for k in range(10):
        b.step(t[k], y[k], float(pg[k]), LOAD)
    xs_b, xd_b = b.run(t[10:], y[10:], pg[10:], LOAD)
    assert np.allclose(xs_b, xs[10:], rtol=1e-14, atol=0)
    assert np.allclose(xd_b, xd[10:], rtol=1e-14, atol=0)
    c = SlidingModeObserver(nominal, gains, X0)
    c.run(t[:10], y[:10], pg[:10], LOAD)
    xs_c, _ = c.run(t[10:], y[10:], pg[10:], LOAD)
    assert np.array_equal(xs_c, xs[10:])


@pytest.mark.parametrize("backend", BACKENDS)
def test_fast_step_checks_like_the_reference(nominal, gains, backend):
    obs = SlidingModeObserver(nominal, gains, X0)
    obs.backend = backend
    y = nominal.cbar @ np.array([0.0, 1e-5, 1e-5])
    x = obs.step(0.0, y, 0.0, 0.0)
    x[0] = 99.0  # a copy
    assert obs.x[0] == 0.0
    with pytest.raises(ValueError, match="increasing time"):
        obs.step(0.0, y, 0.0, 0.0)
    with pytest.raises(ValueError, match="y must be"):
        obs.step(1e-5, np.array([np.nan, 0, 0]), 0.0, 0.0)
    with pytest.raises(ValueError, match="y must be"):
        obs.step(1e-5, np.zeros(2), 0.0, 0.0)
    with pytest.raises(ValueError, match="p_gas"):
        obs.step(1e-5, y, float("inf"), 0.0)
    # a bad sample inside a record: run() stops there like the reference
    t = np.array([1e-5, 2e-5, 2e-5])
    with pytest.raises(ValueError, match="increasing time"):
        obs.run(t, np.tile(y, (3, 1)), 0.0, 0.0)
    assert obs.t == 2e-5
    with pytest.raises(ValueError, match="backend"):
        obs.backend = "fortran"


def test_without_numba_falls_back_to_python(nominal, gains, monkeypatch):
    import observer.kernels as kernels

    monkeypatch.setattr(kernels, "_COMPILED", None)
    monkeypatch.setattr(kernels, "_ERROR", "No module named 'numba'")
    assert not smo.numba_available()
    obs = SlidingModeObserver(nominal, gains, X0)
    assert obs.backend == "python"
    with pytest.raises(RuntimeError, match="numba"):
        obs.backend = "numba"


def test_subclass_with_own_derivative_keeps_generic_integration(nominal, gains):
    calls = []

    class Counting(SlidingModeObserver):
        def _derivative(self, x, y, p_gas, t_load):
            calls.append(1)
            return self._derivative_reference(x, y, p_gas, t_load)

    obs = Counting(nominal, gains, X0)
    y = nominal.cbar @ np.array([0.0, 1e-5, 1e-5])
    obs.run(np.array([0.0, 1e-5]), np.tile(y, (2, 1)), 0.0, 0.0)
    assert len(calls) == 1 + 5  # first sample, then 4 RK4 stages and the end
