"""The rigid plant's compiled right-hand side and DOP853 loop (issue 12).

Checked against independent references: the Python right-hand side
(``PlantODE``: Pinocchio's ``constraintDynamics`` and the plant's Python
forces), scipy's own DOP853 on the same right-hand side (the same accepted
steps, right-hand sides and states), a closed form (free rigid motion: the
energy J(theta) theta_dot^2 / 2 is conserved and t(theta) is a quadrature)
and scipy's event handling.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.dop853_kernel import STATUS_FINISHED, RigidKernel
from crank_slider.dynamics import Forcing, PlantODE
from crank_slider.events import crank_angle_event
from crank_slider.integrators import CompiledDOP853, SolveIvp
from crank_slider.simulate import _resolve_gas
from tests import closed_form as cf

P0 = EngineParameters.default()
NO_GRAVITY = P0.replace(gravity=0.0)
W = 1432 * math.pi / 30


@pytest.fixture(scope="module")
def rigid():
    return CrankSlider(P0, elastic=False)


@pytest.fixture(scope="module")
def free_rigid():
    return CrankSlider(NO_GRAVITY, elastic=False)


def _forcings(plant):
    gas = _resolve_gas(plant, "default")
    pcc = plant.params.crankcase_pressure
    return [Forcing(None, pcc, 0.0, False), Forcing(gas, pcc, 31.0, True)]


def _atol(plant, rtol, w):
    a = np.full(plant.nq + plant.nv + 9, rtol * 1e-3)
    a[plant.nq:plant.nq + plant.nv] *= w
    a[plant.nq + plant.nv:] *= 1e3
    return a


def test_rigid_rhs_matches_the_python_plant_ode(rigid):
    # the compiled right-hand side (export_tree with the identity basis on the
    # rigid plant, reduced_rhs) against PlantODE (Pinocchio's constraintDynamics,
    # the Python force assembly) at seeded random consistent states, forces off
    # and firing with friction and load. Both solve the same KKT system exactly
    # (the proximal solver converges to 1e-12 of its residual), so they differ
    # by rounding: bound 1e-10 of the largest entry (seen: ~1e-15).
    rng = np.random.default_rng(12)
    for forcing in _forcings(rigid):
        ode = PlantODE(rigid, forcing)
        rk = RigidKernel(rigid, forcing)
        for _ in range(6):
            q, v = rigid.assemble(rng.uniform(0, 4 * np.pi), rng.uniform(30.0, 250.0))
            y = np.concatenate([q, v, rng.normal(size=9)])
            t = rng.uniform(0.0, 0.2)
            a, b = ode(t, y), rk.rhs(t, y)
            assert np.max(np.abs(a - b)) <= 1e-10 * np.max(np.abs(a))


def _group_scale(y):
    """Per state entry, the largest |value| of its group (q, v or works: 4, 4, 9 entries)
    over the run (y (n, m)): relative errors of entries that stay ~0 (the rod's
    out-of-plane tilt, 1e-32 rad) are measured against their group."""
    s = np.empty(y.shape[0])
    for lo, hi in ((0, 4), (4, 8), (8, y.shape[0])):
        s[lo:hi] = max(float(np.max(np.abs(y[lo:hi]))), 1.0 if lo == 8 else 0.0)
    return s


@pytest.mark.parametrize("first_step", [None, 2e-5])
def test_compiled_loop_is_scipys_dop853_run(rigid, first_step):
    # scipy's DOP853 (solve_ivp, dense output) on the kernel's own right-hand
    # side against the compiled loop, one revolution with gravity, forces off:
    # the same accepted steps and right-hand-side count. The step sizes agree
    # to ~1e-7 relative, not to rounding: the error estimate K^T E5 cancels
    # ~1e10 to 1 at rtol 1e-10, so the order of its sums (loops here, BLAS in
    # scipy) moves the error norm by ~1e-6 and h by its 1/8 power; bound 1e-7
    # of the span on the step ends (seen 8e-9). The local errors are tiny, so
    # states and dense output agree within 1e-13 of their group's scale (seen
    # 4e-16).
    rk = RigidKernel(rigid, _forcings(rigid)[0])
    q, v = rigid.assemble(0.3, W)
    y0 = np.concatenate([q, v, np.zeros(9)])
    t_b = math.radians(360.0) / W
    rtol = 1e-10
    atol = _atol(rigid, rtol, W)
    ref = solve_ivp(rk.rhs, (0.0, t_b), y0, method="DOP853", rtol=rtol, atol=atol,
                    dense_output=True, first_step=first_step)
    status, ts, yold, fd, y_end, nfev = rk.run(0.0, t_b, y0, rtol, atol, first_step,
                                               max_steps=7)  # several calls resumed
    assert status == STATUS_FINISHED and ref.status == 0
    assert ts.size == ref.t.size > 20
    assert nfev == ref.nfev
    assert np.max(np.abs(ts - ref.t)) <= 1e-7 * t_b
    scale = _group_scale(ref.y)
    assert np.max(np.abs(y_end - ref.y[:, -1]) / scale) <= 1e-13
    tt = np.linspace(0.0, t_b, 97)
    dense = rk.dense(ts, yold, fd)(tt)
    assert np.max(np.abs(dense - ref.sol(tt)) / scale[:, None]) <= 1e-13
    assert rk.dense(ts, yold, fd)(tt[5]) == pytest.approx(dense[:, 5], abs=0.0)


def test_compiled_loop_firing_within_scipys_own_spread(rigid):
    # firing with friction: the friction laws are not smooth where the piston
    # speed changes sign, so the step sequence is chaotic: scipy's own run on
    # the same right-hand side times (1 + 1e-15) takes 93 steps instead of 97.
    # Step for step is then no test; the solutions must agree to the
    # tolerance level: within 1e-7 of their group's scale (seen 3.5e-8 on
    # the works, 1e-9 on q and v), and with 15 right-hand sides a step
    # accepted (+12 a rejected one) in both
    rk = RigidKernel(rigid, _forcings(rigid)[1])
    q, v = rigid.assemble(0.3, W)
    y0 = np.concatenate([q, v, np.zeros(9)])
    t_b = math.radians(360.0) / W
    rtol = 1e-10
    atol = _atol(rigid, rtol, W)
    ref = solve_ivp(rk.rhs, (0.0, t_b), y0, method="DOP853", rtol=rtol, atol=atol,
                    dense_output=True)
    status, ts, yold, fd, y_end, nfev = rk.run(0.0, t_b, y0, rtol, atol, None)
    assert status == STATUS_FINISHED
    scale = _group_scale(ref.y)
    assert np.max(np.abs(y_end - ref.y[:, -1]) / scale) <= 1e-7
    tt = np.linspace(0.0, t_b, 97)
    assert np.max(np.abs(rk.dense(ts, yold, fd)(tt) - ref.sol(tt)) / scale[:, None]) <= 1e-7
    assert (nfev - 2 - 15 * (ts.size - 1)) % 12 == 0


def test_free_motion_conserves_energy_and_follows_the_quadrature(free_rigid):
    # no forces, no gravity: the energy J(theta) theta_dot^2 / 2 is a constant
    # (closed-form J of tests/closed_form) and t(theta) = int sqrt(J / 2E).
    # DOP853 at rtol 1e-10 over one cycle at 1432 rpm: the energy within
    # 1e-9 relative (the integrator's tolerance accumulates over ~60 steps,
    # plus the closures' projection every 30 deg), the crank angle within
    # 1e-8 rad of the quadrature (bench_rigid measures ~1e-11).
    p = free_rigid
    kw = cf.engine_kw(NO_GRAVITY)
    t_end = 4 * math.pi / W
    r = simulate(p, (0.0, t_end), theta_dot0=W, gas=None, friction=False, load=0.0)
    assert r.success and r.stats["compiled"] is True and r.stats["method"] == "DOP853"
    j = cf.effective_inertia(r.theta, **kw)
    e = 0.5 * j * r.theta_dot**2
    e0 = 0.5 * cf.effective_inertia(0.0, **kw) * W**2
    assert np.max(np.abs(e - e0)) <= 1e-9 * e0
    for k in (90, 360, 719):
        th = float(r.theta[k])
        t_th = quad(lambda x: math.sqrt(cf.effective_inertia(x, **kw) / (2 * e0)), 0.0, th,
                    epsabs=1e-14, epsrel=1e-13, limit=200)[0]
        # theta at r.t[k] from t(theta): the time error times the speed
        assert abs(t_th - r.t[k]) * r.theta_dot[k] <= 1e-8


def test_default_is_compiled_and_the_same_run_as_scipy(rigid):
    # the rigid plant's default is CompiledDOP853. One cycle through simulate
    # (30-deg chunks, projections, the step carried across chunks) against
    # SolveIvp("DOP853"), scipy's run and the default before: forces off
    # (gravity on: smooth), the same right-hand sides and chunks, the samples
    # within 1e-10 of their scale (the dense output's own error at rtol 1e-10,
    # on step ends moved by ~1e-7 relative: see above; seen 6e-12); firing with friction and
    # load (not smooth: the step sequence is chaotic, see above), states within
    # 1e-8 of their scale and T_f within 1e-8 of its range (both at rtol 1e-10;
    # seen ~1e-10), right-hand sides within 10 % (scipy's own spread under
    # 1e-15 perturbations: 8 %)
    assert isinstance(rigid.default_integrator[0], CompiledDOP853)
    t_end = 4 * math.pi / W
    for kw, tol in ((dict(gas=None, friction=False, load=0.0), 1e-10), (dict(load=31.0), 1e-8)):
        r = simulate(rigid, (0.0, t_end), theta_dot0=W, **kw)
        ref = simulate(rigid, (0.0, t_end), theta_dot0=W, method="DOP853", **kw)
        assert r.success and ref.success
        assert r.stats["compiled"] is True and r.stats["compiled_chunks"] == r.stats["chunks"]
        assert r.stats["chunks"] == ref.stats["chunks"]
        if tol == 1e-10:
            assert r.stats["nfev"] == ref.stats["nfev"]
        else:
            assert abs(r.stats["nfev"] - ref.stats["nfev"]) <= 0.1 * ref.stats["nfev"]
        assert np.max(np.abs(r.q - ref.q)) <= tol * np.max(np.abs(ref.q))
        assert np.max(np.abs(r.v - ref.v)) <= tol * np.max(np.abs(ref.v))
        span = np.ptp(ref.T_f) if np.ptp(ref.T_f) > 0 else 1.0
        assert np.max(np.abs(r.T_f - ref.T_f)) <= tol * span


def test_uncompilable_forcing_falls_back_to_scipy(rigid):
    # a load given as a Python function cannot compile: every chunk runs on
    # SolveIvp("DOP853"), which says why; the same constant as a number runs
    # compiled; the same run to rounding (1e-9 of the scale, as above)
    t_end = math.radians(60.0) / W
    r_fun = simulate(rigid, (0.0, t_end), theta_dot0=W, load=lambda t: 31.0)
    r_num = simulate(rigid, (0.0, t_end), theta_dot0=W, load=31.0)
    assert r_fun.stats["compiled"] is False and r_fun.stats["compiled_chunks"] == 0
    assert "Python callable" in r_fun.stats["compiled_fallback"]
    assert r_num.stats["compiled"] is True
    assert np.max(np.abs(r_fun.q - r_num.q)) <= 1e-9 * np.max(np.abs(r_num.q))
    # an elastic plant is not for this kernel: its chunks run on scipy's DOP853
    integ = CompiledDOP853()
    ode = PlantODE(CrankSlider(P0), _forcings(rigid)[0])
    assert integ.kernel(ode) is None and integ.fallback_reason == "not the rigid plant"


def test_terminal_event_in_the_compiled_loop_is_scipys(rigid):
    # a terminal crank-angle event at 100 deg (linear: vectorised) and a
    # user's event without ``linear``: the compiled run stops where
    # SolveIvp("DOP853") stops (scipy's own event handling; the firing runs'
    # states differ by ~1e-10 relative, see above, so the times agree within
    # 1e-9 rad / W; seen 1.2e-14 s), theta within 1e-9 rad of the target (the
    # locator's 4 ulp in time plus the dense output's error); the same compiled
    # run with the user's event (the loop in batches of 4 steps, the same
    # steps) to 1e-14 s
    ev = crank_angle_event(rigid, math.radians(100.0))
    t_end = math.radians(200.0) / W
    r = simulate(rigid, (0.0, t_end), theta_dot0=W, load=31.0, events=ev)
    ref = simulate(rigid, (0.0, t_end), theta_dot0=W, load=31.0, events=ev, method="DOP853")
    assert r.status == 1 and ref.status == 1 and r.stats["compiled"] is True
    assert r.theta[-1] == pytest.approx(math.radians(100.0), abs=1e-9)
    assert r.t_events[0][0] == pytest.approx(ref.t_events[0][0], abs=1e-9 / W)
    assert r.t[-1] == r.t_events[0][0]

    def mine(t, y):
        return float(y[rigid.i_crank]) - math.radians(100.0)

    mine.terminal = True
    r2 = simulate(rigid, (0.0, t_end), theta_dot0=W, load=31.0, events=mine)
    assert r2.status == 1 and r2.t_events[0][0] == pytest.approx(r.t_events[0][0], abs=1e-14)
    # and against scipy's run itself (the independent reference; same bound as above)
    assert r2.t_events[0][0] == pytest.approx(ref.t_events[0][0], abs=1e-9 / W)


def test_budget_and_stall_in_the_compiled_loop(rigid):
    # a right-hand-side budget below one chunk's: status -3 with at most the
    # budget spent; a huge load: the stall guard (a linear event) stops it
    r = simulate(rigid, (0.0, 4 * math.pi / W), theta_dot0=W, max_nfev=100)
    assert r.status == -3 and "max_nfev" in r.message and r.stats["nfev"] <= 100
    r = simulate(rigid, (0.0, 4 * math.pi / W), theta_dot0=W, load=1e9)
    assert r.status == -2 and r.theta_dot[-1] == pytest.approx(0.1 * W, rel=1e-6)


def test_integrator_object_and_repr():
    integ = CompiledDOP853()
    assert integ.name == "DOP853" and repr(integ) == "CompiledDOP853()"
    assert isinstance(integ._python, SolveIvp)


def test_compiled_signals_equal_evaluate_signals_on_the_same_states(rigid):
    # the rigid plant's default takes the output signals from the compiled
    # kernels: the same names as the Python path, the same values on the same
    # states (a firing half cycle with load) to 1e-9 of each signal's scale
    # (Pinocchio's path and the kernels differ by round-off; the accelerations
    # by the proximal solver's 1e-12 accuracy), the closure residual (itself
    # round-off, ~1e-17 m) to 1e-14 m; solver_iterations is 0 (a direct solve)
    from crank_slider.simulate import evaluate_signals

    t_end = 2 * math.pi / W
    r = simulate(rigid, (0.0, t_end), theta_dot0=W, load=31.0)
    assert r.stats["compiled"] is True
    ref = evaluate_signals(rigid, r.t, r.q, r.v, load=31.0)
    assert set(ref) | {k for k in r.signals if k.startswith("work_")} == set(r.signals)
    for k, val in ref.items():
        if k == "constraint_residual":
            assert np.max(np.abs(r.signals[k] - val)) < 1e-14
        elif k == "solver_iterations":
            assert np.all(r.signals[k] == 0.0)
        else:
            scale = max(float(np.max(np.abs(val))), 1e-300)
            assert np.max(np.abs(r.signals[k] - val)) <= 1e-9 * scale, k


def test_stop_event_in_the_chunks_last_step(rigid):
    # a terminal crank-angle event crossed in the last step of a chunk (here
    # the only chunk: 1.44 deg asked, the event at 0.72 deg, as the command
    # line's `simulate --cycles 0.001` runs it): the loop ends the chunk there
    # and must still hand the step to the event pass. Stops at the target to
    # 1e-9 rad (the locator's tolerance), as scipy's run does
    w = 700 * math.pi / 30
    target = 0.001 * 4 * math.pi
    ev = crank_angle_event(rigid, target, terminal=True, direction=1)
    for method in (None, "DOP853"):
        r = simulate(rigid, (0.0, 2 * target / w), theta_dot0=w, events=[ev], method=method)
        assert r.status == 1 and r.t_events[0].size == 1, (method, r.message)
        assert r.theta[-1] == pytest.approx(target, abs=1e-9)


def test_empty_span_is_a_one_point_success(rigid):
    # solve_ivp on (t, t) ends at once with success and the initial state; the
    # compiled loop shares CompiledRadau's start (_chunk_start), which returns the
    # one-point success before the loop (its initial-step rule gives h0 = 0):
    # the initial state exactly, nothing integrated
    ode = PlantODE(rigid, _forcings(rigid)[1])
    q, v = rigid.assemble(0.3, W)
    y0 = np.concatenate([q, v, np.zeros(9)])
    atol = _atol(rigid, 1e-8, W)
    ref = solve_ivp(ode, (0.01, 0.01), y0, method="DOP853", rtol=1e-8, atol=atol)
    assert ref.status == 0
    integ = CompiledDOP853()
    seg = integ.integrate(ode, (0.01, 0.01), y0, rtol=1e-8, atol=atol)
    # the compiled chunk start answered it, not the Python fallback (solve_ivp succeeds too)
    info = integ.run_info(ode)
    assert info["compiled"] and info["compiled_chunks"] == 1 and info["python_chunks"] == 0
    assert seg.status == 0 and seg.t_end == 0.01 and np.array_equal(seg.y_end, y0)
    assert np.array_equal(seg.sol(np.array([0.01]))[:, 0], y0)
