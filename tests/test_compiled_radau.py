"""The full lumped plant's compiled Radau IIA (issue 12): CompiledRadau and radau_kernel.

Checked against independent references: scipy's own Radau on the same
right-hand side and Jacobian (``solve_ivp``: its LU of the full 113 x 113
Newton matrices, not the reduced 52 x 52 ones), numpy's dense solves for the
kernel's LU and the reduced Newton solves, DOP853 at rtol 1e-10 (an explicit
scheme) for the modal coordinates, the energy balance of a free run (no gas,
no friction, no load: kinetic + potential energy changes by the damping's
work only), the closures' residual, and scipy's event handling.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider import radau_kernel as rkm
from crank_slider.dynamics import Forcing, PlantODE
from crank_slider.events import crank_angle_event
from crank_slider.integrators import CompiledRadau, SolveIvp
from crank_slider.simulate import _resolve_gas

W = 1432 * math.pi / 30
T_CYCLE = 4 * math.pi / W


@pytest.fixture(scope="module")
def plant():
    return CrankSlider(EngineParameters.default())


def _atol(plant, rtol, w):
    a = np.full(plant.nq + plant.nv + 9, rtol * 1e-3)
    a[plant.nq:plant.nq + plant.nv] *= w
    a[plant.nq + plant.nv:] *= 1e3
    return a


def _group_scale(y, nj):
    """Per state entry, the largest |value| of its group (q, v, works) over the run
    (y (n, m)); works at least 1 J."""
    s = np.empty(y.shape[0])
    for lo, hi in ((0, nj), (nj, 2 * nj), (2 * nj, y.shape[0])):
        s[lo:hi] = max(float(np.max(np.abs(y[lo:hi]))), 1.0 if lo == 2 * nj else 0.0)
    return s


def test_default_is_compiled_radau(plant):
    integ, rtol = plant.default_integrator
    assert isinstance(integ, CompiledRadau) and rtol == 1e-4
    assert integ.project_tol == plant.default_step_projection_tol == 3e-10
    assert integ.name == "Radau" and repr(integ) == "CompiledRadau(project_tol=3e-10)"
    with pytest.raises(ValueError, match="project_tol"):
        CompiledRadau(project_tol=1.0)


def test_lu_and_reduced_newton_solves_against_numpy(plant):
    # the kernel's own LU (real and complex, partial pivoting) against numpy's
    # solve on seeded random matrices: backward-stable both, so 1e-12 relative
    # for these well-conditioned ones (seen ~1e-15). The reduced solve of
    # (c I - J) x = b by the second-order structure against a dense solve of the
    # full 113 x 113 system with J the plant's modal Jacobian at a mid-cycle
    # state, c = MU / h for h = 2e-5 s: the same solution, 1e-9 of |x| (the
    # condition number of c I - J at the lumped modes' 1e5 Hz, seen 1e-13)
    k = rkm.kernels()
    rng = np.random.default_rng(4)
    for dtype in (float, complex):
        a = rng.normal(size=(52, 52)) + np.eye(52) * 5
        if dtype is complex:
            a = a + 1j * rng.normal(size=(52, 52))
        b = rng.normal(size=52).astype(dtype)
        lu, piv = a.copy(), np.zeros(52, dtype=np.int64)
        assert k["lu_factor"](lu, piv) == 0
        x = b.copy()
        k["lu_solve"](lu, piv, x)
        ref = np.linalg.solve(a, b)
        assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))
    # the triangular solves are compiled with their own fast-math flags (no "reassoc":
    # radau_kernel.LU_SOLVE_FASTMATH), the rest of the loop with the loop's
    assert set(k["lu_solve"].targetoptions["fastmath"]) == set(rkm.LU_SOLVE_FASTMATH)
    assert "reassoc" in set(k["lu_factor"].targetoptions["fastmath"])
    ode = PlantODE(plant, Forcing(None, 0.0, 0.0, False))
    rk = rkm.RadauKernel(ode)
    q, v = plant.assemble(1.3, W)
    y = np.concatenate([q, v, np.zeros(9)])
    jac = ode.jac(0.0, y)
    st = np.zeros(rkm.NST)
    k["_jac"](*rk._args[:3], rk.nj, y, rk.J, rk.Aq, rk.Av, st)
    assert np.array_equal(rk.J, jac)
    h = 2e-5
    assert k["_factor"](rk.nj, h, rk.Aq, rk.Av, rk.LUr, rk.pivr, rk.LUc, rk.pivc, st) == 0
    b = rng.normal(size=rk.n) * _atol(plant, 1.0, W)
    n = rk.n
    x = np.empty(n)
    k["_solve_real"](rk.nj, rkm.MU_REAL / h, rk.Av, rk.LUr, rk.pivr, b, x, np.empty(rk.nj))
    ref = np.linalg.solve(rkm.MU_REAL / h * np.eye(n) - jac, b)
    assert np.max(np.abs(x - ref)) <= 1e-9 * np.max(np.abs(ref))
    bi = rng.normal(size=n) * _atol(plant, 1.0, W)
    xr, xi = np.empty(n), np.empty(n)
    c = rkm.MU_COMPLEX / h
    k["_solve_cplx"](rk.nj, c, rk.Av, rk.LUc, rk.pivc, b, bi, xr, xi,
                     np.empty(rk.nj, dtype=complex))
    ref = np.linalg.solve(c * np.eye(n) - jac, b + 1j * bi)
    assert np.max(np.abs(xr + 1j * xi - ref)) <= 1e-9 * np.max(np.abs(ref))


@pytest.mark.parametrize("first_step", [None, 1e-3])
def test_compiled_loop_follows_scipys_radau(plant, first_step):
    # scipy's Radau (solve_ivp, dense output, the same modal Jacobian, its own
    # LU of the 113 x 113 Newton matrices) on the same compiled right-hand side,
    # 30 crank degrees with forces off (smooth: no friction sign changes), from
    # simulate's stiff-static start, no step projection: the same accepted
    # steps, right-hand sides, Jacobians and LU factorisations. Only the
    # rounding differs (reduced solves, loop sums instead of BLAS), but the
    # error estimate solve(LU, f + Z E / h) cancels ~1e8 to 1 on the stiff
    # entries, so the rounding moves the error norm by ~1e-8 relative and each
    # step by a quarter of that, summed over the steps: bound 1e-7 of the span on
    # the step ends (as the DOP853 test; seen 7.5e-9). States and dense output
    # within 1e-8 of each group's scale (a step taken differently, what the test
    # would catch, moves them by the local error, ~rtol 1e-4). A first step of
    # 1e-3 s (a third of the span, ~100 times the one chosen) is rejected: the
    # rejection, the error re-estimate after it and the Newton failure paths
    # are followed too (review: the smooth run alone took none of them)
    forcing = Forcing(None, 0.0, 0.0, False)
    r0 = simulate(plant, (0.0, 1e-6), theta_dot0=W, gas=None, friction=False)
    y0 = np.concatenate([r0.q[0], r0.v[0], np.zeros(9)])
    ode = PlantODE(plant, forcing)
    rk = rkm.RadauKernel(ode)
    t_b = math.radians(30.0) / W
    rtol = 1e-4
    atol = _atol(plant, rtol, W)
    ref = solve_ivp(ode, (0.0, t_b), y0, method="Radau", jac=ode.jac, rtol=rtol, atol=atol,
                    dense_output=True, first_step=first_step)
    status, ts, yold, qd, y_end, counts = rk.run(0.0, t_b, y0, rtol, atol, first_step,
                                                 max_steps=13)  # several calls resumed
    assert status == rkm.STATUS_FINISHED and ref.status == 0
    if first_step is not None:
        assert counts["rejected"] >= 1
    assert ts.size == ref.t.size > 20
    assert counts["nfev"] == ref.nfev and counts["njev"] == ref.njev
    assert counts["nlu"] == ref.nlu
    assert np.max(np.abs(ts - ref.t)) <= 1e-7 * t_b
    scale = _group_scale(ref.y, rk.nj)
    assert np.max(np.abs(y_end - ref.y[:, -1]) / scale) <= 1e-8
    tt = np.linspace(0.0, t_b, 101)
    dense = rk.dense(ts, yold, qd)(tt)
    assert np.max(np.abs(dense - ref.sol(tt)) / scale[:, None]) <= 1e-8


def test_default_run_against_scipys_radau_run(plant):
    # one firing half cycle with friction and load through simulate: the
    # default (compiled) against SolveIvp("Radau", project_tol=3e-10), scipy's
    # run with the same chunks, carried steps and step projection. Friction's
    # sign changes make the step sequence chaotic (a step decided at a
    # threshold goes another way), so not step for step: the modal coordinates
    # within 1e-4 of their amplitude (each run is within ~2e-4 of DOP853 at
    # 1e-10, issue 12's criterion is 1e-3; seen 2.7e-5), the right-hand sides
    # within 15 % (seen 0.4 %; 3 % over a cycle), and the closure residual at the samples below
    # the physics tests' 1e-9 m
    t_end = T_CYCLE / 2
    r = simulate(plant, (0.0, t_end), theta_dot0=W, load=31.0)
    ref = simulate(plant, (0.0, t_end), theta_dot0=W, load=31.0,
                   method=SolveIvp("Radau", project_tol=3e-10))
    assert r.success and ref.success
    assert r.stats["compiled"] is True and r.stats["compiled_chunks"] == r.stats["chunks"]
    assert r.stats["method"] == "Radau" and "compiled" not in ref.stats
    for key in ("nfev", "njev", "nlu", "nproj", "steps", "rejected"):
        assert r.stats[key] > 0, key
    assert abs(r.stats["nfev"] - ref.stats["nfev"]) <= 0.15 * ref.stats["nfev"]
    for i in range(1, 5):
        a, b = r.signals[f"q{i}"], ref.signals[f"q{i}"]
        assert np.max(np.abs(a - b)) <= 1e-4 * np.max(np.abs(b)), i
    assert r.stats["max_constraint_residual"] < 1e-9


def test_free_run_energy_balance(plant):
    # no gas, no friction, no load: kinetic + potential (gravity and springs)
    # energy changes only by the damping's work (work_damping, integrated as a
    # state; 3e-9 of the kinetic energy here, the stiff-static start leaves the
    # lumped modes almost at rest). Over a quarter cycle at rtol 1e-4 the
    # balance holds to 1e-7 of the largest kinetic energy (seen 4.8e-9; the
    # kinetic energy swings by tens of % with the piston, so an error in the
    # speeds at the tolerance level, 1e-4, breaks it by ~1e-4)
    r = simulate(plant, (0.0, T_CYCLE / 4), theta_dot0=W, gas=None, friction=False,
                 load=0.0)
    assert r.success and r.stats["compiled"] is True
    e = r.energy
    works = sum(r.signals[f"work_{k}"] for k in ("gas", "load", "damping"))
    assert np.all(r.signals["work_gas"] == 0.0) or np.max(np.abs(r.work_gas)) < 1e-12
    assert np.max(np.abs(r.work_damping)) > 0  # the damping does work: a real balance
    bal = e - e[0] - works
    assert np.max(np.abs(bal)) <= 1e-7 * float(np.max(r.kinetic_energy))
    assert r.stats["max_constraint_residual"] < 1e-9


def test_terminal_event_stops_at_the_event_state(plant):
    # a terminal crank-angle event at 40 deg (linear: a stop row of the loop)
    # and the same as a user's function without ``linear`` (batches of 4 steps):
    # both stop at the target angle to 1e-9 rad (scipy's root finder on the
    # dense output, 4 ulp in time) and at the same time to 1e-13 s (the same
    # steps: a pause does not change the stepping); scipy's own run
    # (SolveIvp) stops within 1e-7 rad / W of it (the two runs differ by the
    # local error, ~rtol 1e-4 of a step of ~1e-5 s; seen 5e-16 rad); the last sample is the
    # event state
    target = math.radians(40.0)
    ev = crank_angle_event(plant, target)
    t_end = math.radians(80.0) / W
    r = simulate(plant, (0.0, t_end), theta_dot0=W, load=31.0, events=ev)
    assert r.status == 1 and r.stats["compiled"] is True, r.message
    assert r.theta[-1] == pytest.approx(target, abs=1e-9)
    assert r.t[-1] == r.t_events[0][0]
    c_idx, c_w = plant.crank_projection()

    def mine(t, y):
        return float(c_w @ y[c_idx]) - target

    mine.terminal = True
    r2 = simulate(plant, (0.0, t_end), theta_dot0=W, load=31.0, events=mine)
    assert r2.status == 1 and r2.stats["compiled"] is True
    assert r2.t_events[0][0] == pytest.approx(r.t_events[0][0], abs=1e-13)
    ref = simulate(plant, (0.0, t_end), theta_dot0=W, load=31.0, events=ev,
                   method=SolveIvp("Radau", project_tol=3e-10))
    assert ref.status == 1
    assert r.t_events[0][0] == pytest.approx(ref.t_events[0][0], abs=1e-7 / W)
    # a non-terminal event: found and the run goes on to the end
    ev_nt = crank_angle_event(plant, target, terminal=False)
    r3 = simulate(plant, (0.0, t_end), theta_dot0=W, load=31.0, events=ev_nt)
    assert r3.status == 0 and r3.t_events[0].size == 1
    assert r3.t_events[0][0] == pytest.approx(r.t_events[0][0], abs=1e-13)


def test_budget_and_stall_statuses(plant):
    # a right-hand-side budget below one chunk's: status -3 with at most the
    # budget spent; a wall-clock budget of 1 ms: status -3 (checked after each
    # kernel call); a huge load: the stall guard (a linear stop row) ends the run
    # as a stall (-2) at 0.1 of the initial speed (the locator's tolerance:
    # 1e-6 relative)
    r = simulate(plant, (0.0, T_CYCLE), theta_dot0=W, max_nfev=300)
    assert r.status == -3 and "max_nfev" in r.message and r.stats["nfev"] <= 300
    r = simulate(plant, (0.0, T_CYCLE), theta_dot0=W, max_wall_time=1e-3)
    assert r.status == -3 and "max_wall_time" in r.message
    r = simulate(plant, (0.0, T_CYCLE), theta_dot0=W, load=2e5)
    assert r.status == -2 and r.stats["compiled"] is True, r.message
    assert r.theta_dot[-1] == pytest.approx(0.1 * W, rel=1e-6)


def test_uncompilable_forcing_falls_back_to_scipy(plant):
    # a load given as a Python function cannot compile: every chunk runs on
    # SolveIvp("Radau", project_tol=...), which says why; the same constant as a
    # number runs compiled. Over 60 degrees the two runs agree within 1e-4 of
    # the modal amplitudes (see the half-cycle test: not step for step; seen
    # 1.9e-5)
    t_end = math.radians(60.0) / W
    r_fun = simulate(plant, (0.0, t_end), theta_dot0=W, load=lambda t: 31.0)
    r_num = simulate(plant, (0.0, t_end), theta_dot0=W, load=31.0)
    assert r_fun.success and r_num.success
    assert r_fun.stats["compiled"] is False and r_fun.stats["compiled_chunks"] == 0
    assert "Python callable" in r_fun.stats["compiled_fallback"]
    assert r_num.stats["compiled"] is True
    for i in range(1, 5):
        a, b = r_fun.signals[f"q{i}"], r_num.signals[f"q{i}"]
        assert np.max(np.abs(a - b)) <= 1e-4 * np.max(np.abs(b)), i
    # not the full plant, or no full kernel: no compiled kernel, with the reason
    integ = CompiledRadau()
    rigid = CrankSlider(EngineParameters.default(), elastic=False)
    assert integ.kernel(PlantODE(rigid, Forcing(None, 0.0, 0.0, False))) is None
    assert integ.fallback_reason == "not the full lumped elastic plant"
    ode = PlantODE(plant, Forcing(None, 0.0, 0.0, False), use_full_kernel=False)
    assert integ.kernel(ode) is None and integ.fallback_reason == "use_full_kernel=False"
    # solve_ivp options with the default method: scipy's Radau takes them
    r_opt = simulate(plant, (0.0, math.radians(5.0) / W), theta_dot0=W, max_step=1e-4)
    assert r_opt.success and "compiled" not in r_opt.stats


def test_two_threads_give_the_sequential_results(plant):
    # each PlantODE works on its own copy of the kernel's buffers and each run
    # on its own CompiledRadau: two runs of the same plant in two threads (the
    # kernels release the GIL) give the sequential runs' samples exactly
    t_end = math.radians(20.0) / W
    kws = [dict(load=31.0), dict(load=0.0, friction=False)]
    seq = [simulate(plant, (0.0, t_end), theta_dot0=W, **kw) for kw in kws]
    out = [None, None]

    def work(i):
        out[i] = simulate(plant, (0.0, t_end), theta_dot0=W, **kws[i])

    th = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    for a, b in zip(out, seq, strict=True):
        assert a.stats["compiled"] is True
        assert np.array_equal(a.q, b.q) and np.array_equal(a.v, b.v)


def test_gas_default_compiles(plant):
    # the default forcing (firing gas table, friction) compiles: the kernel is made
    # and reports the PlantODE's full kernel copy, not the plant's template
    from crank_slider.full_kernel import full_kernel

    ode = PlantODE(plant, Forcing(_resolve_gas(plant, "default"),
                                  plant.params.crankcase_pressure, 31.0, True))
    integ = CompiledRadau()
    k = integ.kernel(ode)
    assert k is not None and integ.fallback_reason is None
    assert k.fkl is ode.full_kernel and k.fkl is not full_kernel(plant)


def _free_start(plant):
    """simulate's stiff-static start at 1432 rpm (no gas, no friction) and its PlantODE."""
    r0 = simulate(plant, (0.0, 1e-6), theta_dot0=W, gas=None, friction=False)
    y0 = np.concatenate([r0.q[0], r0.v[0], np.zeros(9)])
    return y0, PlantODE(plant, Forcing(None, 0.0, 0.0, False))


def test_empty_span_is_a_one_point_success(plant):
    # solve_ivp on (t, t) ends at once with success and the initial state; the
    # compiled loop's initial-step rule gives h0 = 0 there, which ended
    # STATUS_TOO_SMALL (a failed chunk) before: now a one-point success whose
    # dense output is the initial state (exactly: nothing is integrated)
    y0, ode = _free_start(plant)
    atol = _atol(plant, 1e-4, W)
    ref = solve_ivp(ode, (0.01, 0.01), y0, method="Radau", rtol=1e-4, atol=atol)
    assert ref.status == 0
    integ = CompiledRadau(project_tol=3e-10)
    seg = integ.integrate(ode, (0.01, 0.01), y0, rtol=1e-4, atol=atol)
    # the compiled chunk start answered it, not the Python fallback (solve_ivp succeeds too)
    info = integ.run_info(ode)
    assert info["compiled"] and info["compiled_chunks"] == 1 and info["python_chunks"] == 0
    assert seg.status == 0 and seg.success and seg.t_end == 0.01
    assert np.array_equal(seg.y_end, y0)
    assert np.array_equal(seg.sol(np.array([0.01]))[:, 0], y0)


def test_dense_output_is_one_class_for_both_loops():
    # RadauDense and Dop853Dense are the one _CompiledDense evaluation under the
    # constructors callers used before it (coefficients as qd= / fd=), and their
    # coefficients stay readable and settable under both old names
    from crank_slider import dop853_kernel as dkm
    from crank_slider._compiled_dense import _CompiledDense

    assert issubclass(rkm.RadauDense, _CompiledDense)
    assert issubclass(dkm.Dop853Dense, _CompiledDense)
    k = rkm.kernels()
    # one Radau step of y' = 1 from y = 0 over [0, 2]: Q = (h, 0, 0) per entry (the
    # cubic y_old + Q (x, x^2, x^3), x = t / h) gives y(t) = t exactly
    q = np.array([[[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])
    d = _CompiledDense(np.array([0.0, 2.0]), np.zeros((1, 2)), q, k["dense_eval"])
    assert d.qd is d.fd is d.coef
    assert np.array_equal(d(np.array([0.5, 1.5])), np.array([[0.5, 1.5], [0.5, 1.5]]))
    assert d(1.0).shape == (2,) and d.step(0).t_max == 2.0
    # the old keyword constructor and attribute assignment: the same values
    r = rkm.RadauDense(ts=np.array([0.0, 2.0]), yold=np.zeros((1, 2)), qd=q,
                       kernel=k["dense_eval"])
    assert np.array_equal(r(np.array([0.5, 1.5])), d(np.array([0.5, 1.5])))
    assert type(r.step(0)) is rkm.RadauDense
    r.qd = 2.0 * q  # doubled slope: y(t) = 2 t
    assert np.array_equal(r(np.array([0.5])), np.array([[1.0], [1.0]]))
    kd = dkm.kernels()
    # one DOP853 step's interpolant with only its first coefficient set (F[0] =
    # y_new - y_old = 2 over [0, 2]): y_old + F[0] x, x = t / h, gives y(t) = t exactly
    f = np.zeros((1, 7, 2))
    f[0, 0] = 2.0
    g = dkm.Dop853Dense(ts=np.array([0.0, 2.0]), yold=np.zeros((1, 2)), fd=f,
                        kernel=kd["dense_eval"])
    assert np.allclose(g(np.array([0.3, 1.7])), np.array([[0.3, 1.7], [0.3, 1.7]]),
                       rtol=0, atol=1e-15)
    g.fd = np.zeros_like(f)
    assert np.array_equal(g(np.array([0.3])), np.zeros((2, 1)))


def test_projection_refreshes_the_event_values(plant):
    # after a step projection the event values carried to the next step are the
    # projected state's (as scipy's loop sees them: SolveIvp projects inside the
    # step), not the unprojected end's. A projector that moves a work entry
    # (no feedback on the motion) by +1000 J across an event's zero at its
    # first call: the projection is not a step, so no step may report a sign
    # change of that event afterwards. Before the fix the stop row saw one in the
    # next step (a pause with st[S_STOP]) and the _StepEvents handler a zero it
    # could not bracket (brentq: no sign change on the step's dense output)
    y0, ode = _free_start(plant)
    rk = rkm.RadauKernel(ode)
    iw = 2 * rk.nj  # the first work entry
    c = -(y0[iw] + 500.0)  # g = y[iw] + c: -500 J at the start, +500 after the shift
    calls = []

    def shift_once(y):
        calls.append(1)
        if len(calls) > 1:
            return None
        out = y.copy()
        out[iw] += 1000.0
        return out

    rows = np.zeros((1, rk.n))
    rows[0, iw] = 1.0
    paused = []
    t_b = math.radians(10.0) / W
    atol = _atol(plant, 1e-4, W)
    status, ts, *_, y_end, counts = rk.run(
        0.0, t_b, y0, 1e-4, atol, None, stop=(rows, np.array([c]), np.zeros(1)),
        on_batch=lambda ts_b, yo, y, dense, p: paused.append(p) or False,
        proj_tol=1e-300, projector=shift_once)
    assert status == rkm.STATUS_FINISHED and counts["nproj"] == 1 and len(calls) > 1
    assert y_end[iw] + c > 0  # the shift is in the state
    assert not any(paused), paused

    class Shifted(CompiledRadau):
        @staticmethod
        def _project(ode, rk, y, tol):
            return shift_once(y)

    def g(t, y):
        return float(y[iw]) + c

    calls.clear()
    seg = Shifted(project_tol=1e-300).integrate(PlantODE(plant, Forcing(None, 0.0, 0.0, False)),
                                               (0.0, t_b), y0, rtol=1e-4, atol=atol,
                                               events=[g])
    assert seg.success and seg.nproj == 1, seg.message
    assert seg.t_events[0].size == 0


def test_max_nfev_counts_the_refresh_after_a_projection(plant):
    # the f refresh after a projection is a right-hand side like the loop's own:
    # within max_nfev. A projector that always returns a copy (a projection at
    # every pause) and every step pausing for it (proj_tol 1e-300 m); each cap
    # from 5 to 60 right-hand sides: the run never spends more than its cap
    # (before the fix a cap reached at a pause was passed by one), and stops
    # with STATUS_BUDGET where the cap is short of the span
    y0, ode = _free_start(plant)
    rk = rkm.RadauKernel(ode)
    atol = _atol(plant, 1e-4, W)
    t_b = math.radians(10.0) / W
    seen_proj = 0
    for cap in range(5, 61):
        status, *_, counts = rk.run(0.0, t_b, y0, 1e-4, atol, None, max_nfev=cap,
                                    proj_tol=1e-300, projector=lambda y: y.copy())
        assert counts["nfev"] <= cap, (cap, counts)
        assert status == rkm.STATUS_BUDGET, (cap, status)
        seen_proj = max(seen_proj, counts["nproj"])
    assert seen_proj >= 3  # the caps fall at and around refreshes


def test_function_options_name_compiled_functions_only():
    # a per-function option for a name that is not compiled is a typo: one line naming it
    from crank_slider import _jit

    def one(x):
        return x + 1.0

    msg = r"function_options names functions not compiled here: \['lu_solv'\]"
    with pytest.raises(ValueError, match=msg):
        _jit.compile_functions([one], function_options={"lu_solv": {"fastmath": True}})
    k = _jit.compile_functions([one], options={"fastmath": True},
                               function_options={"one": {"fastmath": {"contract"}}})
    assert k["one"](1.0) == 2.0 and k["one"].targetoptions["fastmath"] == {"contract"}
