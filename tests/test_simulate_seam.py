"""simulate's integrator seam, events, failure guards, output samples and progress bar."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.dynamics import Forcing, PlantODE
from crank_slider.events import (
    crank_angle_event,
    crank_angle_of_state,
    crank_speed_event,
    engine_cycles_event,
)
from crank_slider.integrators import Segment, SolveIvp
from crank_slider.simulate import SimulationError, SimulationResult

P0 = EngineParameters.default()
W = 150.0  # rad/s, 1432 rpm


@pytest.fixture(scope="module")
def rigid():
    return CrankSlider(P0, elastic=False)


@pytest.mark.parametrize("w, deg", [(73.3, 90), (73.3, 360), (100.0, 720), (150.0, 360)])
def test_last_output_sample_kept(rigid, w, deg):
    # one sample per degree from 0 to deg inclusive, the last at t_span[1]
    # exactly (these spans lost the last one to rounding in the last chunk)
    t1 = math.radians(deg) / w
    r = simulate(rigid, (0.0, t1), theta_dot0=w, gas=None, friction=False)
    assert r.success and r.status == 0
    assert r.t.size == deg + 1
    assert r.t[-1] == t1


def test_span_shorter_than_one_output_step_ends_at_t1(rigid):
    t1 = math.radians(0.3) / W
    r = simulate(rigid, (0.0, t1), theta_dot0=W)
    assert r.t.tolist() == [0.0, t1]


def test_terminal_event_stops_at_the_event_state(rigid):
    # One engine cycle by event, firing with load: the run stops where the
    # event says, theta = 4 pi. scipy's event locator solves for the time to
    # ~4 ulp, so theta is within 1e-9 rad (theta_dot * a few 1e-16 s, plus
    # the dense output's interpolation error at rtol 1e-10). Before this
    # event handling existed, the run went on past the event with a stale
    # state (a wrong angle, negative speeds) and reported success.
    ev = engine_cycles_event(rigid, 1)
    t_end = 2.5 * 4 * math.pi / W
    r = simulate(rigid, (0.0, t_end), theta_dot0=W, load=31.0, events=[ev])
    assert r.success and r.status == 1, r.message
    assert "termination event" in r.message
    assert r.t_events[0].size == 1 and r.y_events[0].shape == (1, r.q.shape[1] + r.v.shape[1]
                                                                 + 9)
    assert r.t[-1] == r.t_events[0][0] < t_end
    assert r.theta[-1] == pytest.approx(4 * math.pi, abs=1e-9)
    assert ev(r.t[-1], r.y_events[0][0]) == pytest.approx(0.0, abs=1e-9)
    assert np.array_equal(r.q[-1], r.y_events[0][0][:rigid.nq])
    assert np.all(r.theta_dot > 0) and np.all(np.diff(r.t) > 0)
    # the same state as a run without events that ends at the event time:
    # both are DOP853 at rtol 1e-10, so they agree to ~1e-9 rad and 1e-7 rad/s
    ref = simulate(rigid, (0.0, r.t[-1]), theta_dot0=W, load=31.0)
    assert ref.theta[-1] == pytest.approx(r.theta[-1], abs=1e-8)
    assert ref.theta_dot[-1] == pytest.approx(r.theta_dot[-1], abs=1e-6)


def test_nonterminal_and_counted_events(rigid):
    # a non-terminal event at every firing TDC of a 2-cycle run (2 zeros),
    # and a sin(theta) event with terminal=2 falling through zero at pi and
    # 3 pi: the run stops at the second (theta = 3 pi, across chunk bounds)
    angle = crank_angle_of_state(rigid)

    def tdc(t, y):
        return math.sin(0.5 * (angle(y) - 2 * math.pi))

    tdc.direction = 1

    def sin_theta(t, y):
        return math.sin(angle(y))

    sin_theta.terminal = 2
    sin_theta.direction = -1
    t_end = 2 * 4 * math.pi / W
    r = simulate(rigid, (0.0, t_end), theta_dot0=W, gas=None, friction=False,
                 events=[tdc])
    assert r.status == 0 and r.t[-1] == t_end
    # zeros of sin((theta - 2 pi) / 2) rising: theta = 2 pi and 6 pi
    assert r.t_events[0].size == 2
    th = [angle(y) for y in r.y_events[0]]
    assert th == pytest.approx([2 * math.pi, 6 * math.pi], abs=1e-9)
    r2 = simulate(rigid, (0.0, t_end), theta_dot0=W, gas=None, friction=False,
                  events=sin_theta)
    assert r2.status == 1
    assert r2.t_events[0].size == 2
    assert r2.theta[-1] == pytest.approx(3 * math.pi, abs=1e-9)


def test_speed_event_and_angle_event_helpers(rigid):
    # the engine slowing under a large load: stop at 0.8 of the initial speed
    ev = crank_speed_event(rigid, 0.8 * W)
    r = simulate(rigid, (0.0, 0.5), theta_dot0=W, load=400.0, events=[ev])
    assert r.status == 1 and r.theta_dot[-1] == pytest.approx(0.8 * W, abs=1e-7)
    assert np.all(r.theta_dot[:-1] > 0.8 * W - 1e-7)
    ev2 = crank_angle_event(rigid, math.radians(100.0))
    r = simulate(rigid, (0.0, 0.1), theta_dot0=W, events=[ev2])
    assert r.theta[-1] == pytest.approx(math.radians(100.0), abs=1e-9)
    with pytest.raises(ValueError, match="n_cycles"):
        engine_cycles_event(rigid, 0)
    with pytest.raises(SimulationError, match="events"):
        simulate(rigid, (0.0, 0.01), theta_dot0=W, events=[1.0])


@pytest.mark.parametrize("elastic", [False, True])
def test_stall_is_a_failure_at_the_stall_state(rigid, elastic):
    # load = 1e9 N m stops the crank at once: a failure (status -2) at the
    # state where the speed falls to min_speed_fraction (0.1) of the initial
    # one (event tolerance 1e-6 of the speed), never "completed"
    plant = rigid if not elastic else CrankSlider(P0)
    r = simulate(plant, (0.0, 4 * math.pi / W), theta_dot0=W, load=1e9)
    assert not r.success and r.status == -2
    assert "stalled" in r.message and "t = " in r.message and "theta_dot" in r.message
    assert r.theta_dot[-1] == pytest.approx(0.1 * W, rel=1e-6)
    assert np.all(r.theta_dot > 0.1 * W * (1 - 1e-6))
    if elastic:  # no quasi-static deflection under 1e9 N m: the start falls back to zero
        assert "zero deflection" in r.stats["start_fallback"]


def test_reversal_is_a_failure(rigid):
    # min_speed_fraction = 0: the failure is the speed passing through zero
    r = simulate(rigid, (0.0, 1.0), theta_dot0=W, load=3000.0, min_speed_fraction=0.0)
    assert r.status == -2 and "reversed" in r.message
    assert abs(r.theta_dot[-1]) < 1e-6 * W
    # guard off: the run goes on backwards and "completes" (the old behaviour)
    r = simulate(rigid, (0.0, 0.2), theta_dot0=W, load=3000.0, min_speed_fraction=None)
    assert r.status == 0 and r.theta_dot[-1] < 0


def test_budget_guard(rigid):
    # 200 right-hand sides for a cycle that needs ~1,000: a failure naming
    # the budget, with the samples computed before it
    r = simulate(rigid, (0.0, 4 * math.pi / W), theta_dot0=W, max_nfev=200)
    assert r.status == -3 and not r.success and "max_nfev" in r.message
    assert r.stats["nfev"] <= 201
    r = simulate(rigid, (0.0, 4 * math.pi / W), theta_dot0=W, max_nfev=None,
                 max_wall_time=None)
    assert r.status == 0
    with pytest.raises(SimulationError, match="max_wall_time"):
        simulate(rigid, (0.0, 0.01), theta_dot0=W, max_wall_time=-1.0)


def test_progress_bar_counts_crank_degrees_and_stays(rigid, capsys):
    # the bar's unit is the crank degree; at the end it is full at the angle
    # turned (720 deg at the initial speed; the speed varies by a few %)
    import re

    simulate(rigid, (0.0, 4 * math.pi / W), theta_dot0=W, progress=True)
    err = capsys.readouterr().err
    last = re.findall(r"(\d+)/(\d+) crank deg", err)[-1]
    assert last[0] == last[1] and abs(int(last[0]) / 720 - 1) < 0.05, last
    assert not err.endswith("\r")  # left on screen (tqdm leave=True ends the line)


class _RK4:
    """A fixed-step explicit RK4 written against the Integrator interface only."""

    name = "RK4"

    def __init__(self, h: float):
        self.h = h

    def integrate(self, ode, t_span, y0, *, rtol, atol, events=()):
        t_a, t_b = t_span
        n = max(1, math.ceil((t_b - t_a) / self.h))
        h = (t_b - t_a) / n
        ts, ys = [t_a], [y0]
        y, t = y0.copy(), t_a
        for _ in range(n):
            k1 = ode(t, y)
            k2 = ode(t + h / 2, y + h / 2 * k1)
            k3 = ode(t + h / 2, y + h / 2 * k2)
            k4 = ode(t + h, y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
            ts.append(t)
            ys.append(y)
        ts, ys = np.array(ts), np.array(ys)

        def sol(tt):
            return np.array([np.interp(tt, ts, ys[:, j]) for j in range(ys.shape[1])])

        return Segment(t_b, y, sol, 0, "", [np.zeros(0)] * len(events),
                       [np.zeros((0, y0.size))] * len(events))


def test_an_integrator_object_plugs_in(rigid):
    # a scheme that knows only the Integrator interface runs the plant;
    # samples are at its step points (h divides the output step), so the
    # linear dense output is exact there. RK4 at 1/4 deg steps against
    # DOP853 rtol 1e-10: error ~ (h w)^4 ~ 1e-9 rad, bound 1e-7.
    t1 = math.radians(60.0) / W
    h = math.radians(0.25) / W
    r = simulate(rigid, (0.0, t1), theta_dot0=W, load=31.0, method=_RK4(h))
    ref = simulate(rigid, (0.0, t1), theta_dot0=W, load=31.0)
    assert r.success and r.stats["method"] == "RK4"
    assert np.max(np.abs(r.theta - ref.theta)) < 1e-7
    with pytest.raises(SimulationError, match="integrate"):
        simulate(rigid, (0.0, t1), theta_dot0=W, method=object())
    assert repr(SolveIvp("Radau")) == "SolveIvp('Radau', jacobian='modal')"


def test_result_keeps_status_and_events_through_save(rigid, tmp_path):
    ev = crank_angle_event(rigid, math.radians(40.0))
    r = simulate(rigid, (0.0, 0.1), theta_dot0=W, events=[ev])
    r.save(tmp_path / "r.npz")
    back = SimulationResult.load(tmp_path / "r.npz")
    assert back.status == 1
    assert np.array_equal(back.t_events[0], r.t_events[0])
    assert np.array_equal(back.y_events[0], r.y_events[0])


def test_forcing_and_ode_layout(rigid):
    # the right-hand side's layout (q, v, works): dq/dt = v, and the works'
    # rates are the powers of the forces (gas power -p A v_p)
    ode = PlantODE(rigid, Forcing(None, 0.0, 0.0, False))
    q, v = rigid.assemble(0.4, W)
    y = np.concatenate([q, v, np.zeros(ode.nw)])
    f = ode(0.0, y)
    assert np.array_equal(f[:rigid.nq], v)
    assert np.all(f[rigid.nq + rigid.nv:] == 0.0)
    assert ode.crank_angle(y) == pytest.approx(0.4, abs=1e-15)
    assert ode.crank_speed(y) == pytest.approx(W, rel=1e-15)


@pytest.mark.parametrize("elastic", [False, True])
def test_output_signals_one_pass_match_the_public_queries(rigid, elastic):
    # the signals' shared kinematics pass against the plant's public
    # queries, each of which runs its own kinematics: same floats up to
    # round-off (1e-9 relative of each signal's scale)
    from crank_slider.gas import WiebeDieselPressure
    from crank_slider.plant import FRICTION_TERMS
    from crank_slider.simulate import evaluate_signals

    plant = rigid if not elastic else CrankSlider(P0)
    gas = WiebeDieselPressure.for_engine(P0)
    rng = np.random.default_rng(12)
    qs, vs, ts = [], [], []
    for th in (0.3, 2.0, 6.4):
        q, v = plant.assemble(th, W)
        if elastic:  # a deflected state: every elastic joint off zero
            q[plant.elastic_joint_indices] += rng.normal(scale=1e-5,
                                                        size=plant.elastic_joint_indices.size)
            q = plant.project_position(q)
            v[plant.elastic_joint_indices] += rng.normal(scale=1e-2,
                                                        size=plant.elastic_joint_indices.size)
            v = plant.project_velocity(q, v)
        qs.append(q)
        vs.append(v)
        ts.append(0.01 * th)
    sig = evaluate_signals(plant, np.array(ts), np.array(qs), np.array(vs), load=31.0)
    for i, (q, v) in enumerate(zip(qs, vs, strict=True)):
        p_gas = float(gas(plant.throw_angle(q))) - P0.crankcase_pressure
        tau, parts, _ = plant.generalized_forces(q, v, p_gas, 31.0)
        s = plant.rigid_direction(q)
        sol = plant.forward_dynamics(q, v, tau)
        obs = plant.observe(q, v, sol.a)
        want = {"p_gas": p_gas, "gas_torque": parts["gas"] @ s, "load_torque": parts["load"] @ s,
                "T_f": sum(parts[k] @ s for k in FRICTION_TERMS),
                "constraint_residual": np.max(np.abs(plant.closure_residual(q))),
                **{f"T_{k}": parts[k] @ s for k in FRICTION_TERMS}, **obs}
        for k, val in want.items():
            scale = max(np.max(np.abs(sig[k])), 1e-300)
            assert abs(sig[k][i] - val) <= 1e-9 * scale + 1e-15, (k, sig[k][i], val)


@pytest.fixture(scope="module")
def elastic_plant():
    return CrankSlider(P0)


def test_initial_deflection_starts(elastic_plant):
    # The closed-loop plant's modes at the start (coupled_modes, unit modal
    # mass): "static" puts every elastic mode at zero modal acceleration,
    # "stiff-static" only those above 3 kHz while the modes below keep zero
    # deflection; "zero" leaves every compliant joint at zero. Tolerances:
    # the Newton iteration stops at 1e-9 of the deflection; the modal
    # accelerations left are below 1e-6 of omega^2 times the deflection.
    from crank_slider.dynamics import coupled_modes, initial_deflection
    from crank_slider.gas import WiebeDieselPressure

    plant = elastic_plant
    ode = PlantODE(plant, Forcing(WiebeDieselPressure.for_engine(P0), P0.crankcase_pressure,
                                  31.0, True))
    q0, v0 = plant.assemble(math.radians(350.0), W)
    w2, phi = coupled_modes(plant, q0)
    ind = plant.independent
    m_r = np.linalg.inv(plant.constrained_inverse_mass(q0)[np.ix_(ind, ind)])
    elastic = w2 > 1e-8 * w2.max()
    stiff = w2 > (2 * math.pi * 3000.0) ** 2
    assert elastic.sum() == w2.size - 1  # one rigid rotation
    assert 3 <= (elastic & ~stiff).sum() <= 6  # the modes the sensors see
    for start, quasi in (("static", elastic), ("stiff-static", stiff)):
        q, v, info = initial_deflection(ode, 0.0, q0, v0, start=start)
        assert info["modes_static"] == quasi.sum()
        eta = phi.T @ m_r @ (q[ind] - q0[ind])
        a = ode.evaluate(0.0, q, v)[0]
        eta_dd = phi.T @ m_r @ a[ind]
        scale = np.max(np.abs(w2[quasi] * eta[quasi]))
        assert np.max(np.abs(eta_dd[quasi])) < 1e-6 * scale
        if start == "stiff-static":
            low = elastic & ~stiff
            assert np.max(np.abs(eta[low])) < 1e-9 * np.max(np.abs(eta[quasi]))
        assert np.max(np.abs(plant.closure_residual(q))) < 1e-12
        # the rigid rotation (mass-weighted mean angle) stays at theta0
        assert plant.observe(q, v, a)["theta"] == pytest.approx(math.radians(350.0), abs=1e-12)
        assert plant.observe(q, v, a)["theta_dot"] == pytest.approx(W, rel=1e-9)
    q, v, info = initial_deflection(ode, 0.0, q0, v0, start="zero")
    assert np.array_equal(q, q0) and info["modes_static"] == 0
    with pytest.raises(SimulationError, match="start"):
        simulate(plant, (0.0, 1e-4), theta_dot0=W, start="hot")


def test_modal_jacobian_against_finite_differences(elastic_plant):
    # da/dq ~ -A K, da/dv ~ -A C against central differences of the full
    # right-hand side at a deflected firing state (365 deg, all modes
    # quasi-static). Measured: the elastic columns of da/dq agree to 1.9e-4
    # (Frobenius, relative), each column to 4.6e-3; the whole da/d(q, v)
    # block to 1.9e-4. da/dv alone differs by ~6 %: the gyroscopic and
    # friction-rate terms it leaves out are small next to the stiffness
    # terms that make the plant stiff, which is all Radau's Newton needs.
    from crank_slider.dynamics import initial_deflection
    from crank_slider.gas import WiebeDieselPressure

    plant = elastic_plant
    ode = PlantODE(plant, Forcing(WiebeDieselPressure.for_engine(P0), P0.crankcase_pressure,
                                  31.0, True))
    q, v = plant.assemble(math.radians(365.0), W)
    q, v, _ = initial_deflection(ode, 0.0, q, v, start="static")
    y = np.concatenate([q, v, np.zeros(ode.nw)])
    jm = ode.jac(0.0, y)
    jf = ode.finite_difference_jacobian(0.0, y)
    nq, nv = plant.nq, plant.nv
    k = plant.elastic_joint_indices
    dq_m, dq_f = jm[nq:nq + nv][:, k], jf[nq:nq + nv][:, k]
    assert np.linalg.norm(dq_m - dq_f) < 1e-3 * np.linalg.norm(dq_f)
    col = np.abs(dq_m - dq_f).max(axis=0) / np.abs(dq_f).max(axis=0)
    assert col.max() < 2e-2
    a_m, a_f = jm[nq:nq + nv, :nq + nv], jf[nq:nq + nv, :nq + nv]
    assert np.linalg.norm(a_m - a_f) < 1e-3 * np.linalg.norm(a_f)
    dv_m, dv_f = jm[nq:nq + nv, nq:nq + nv], jf[nq:nq + nv, nq:nq + nv]
    assert np.linalg.norm(dv_m - dv_f) < 0.2 * np.linalg.norm(dv_f)
    # dq/dt = v exactly; the works' columns are empty in both
    assert np.array_equal(jm[:nq, nq:nq + nv], np.eye(nq))
    assert np.all(jf[:, nq + nv:] == 0.0) and np.all(jm[:, nq + nv:] == 0.0)


def test_station_kinematics_against_frame_jacobians(elastic_plant):
    # the support-masked joint Jacobian rows and the angles against
    # Pinocchio's own frame Jacobians and the plant's station_angles at a
    # deflected state: the same numbers to round-off (1e-12)
    from crank_slider import _pin as Pn
    from crank_slider.plant import STATIONS

    plant = elastic_plant
    rng = np.random.default_rng(5)
    q, _ = plant.assemble(1.1, W)
    q[plant.elastic_joint_indices] += rng.normal(scale=1e-3,
                                                size=plant.elastic_joint_indices.size)
    q = plant.project_position(q)
    kin = plant.station_kinematics(q)
    ang = plant.station_angles(q)
    for k, name in enumerate(STATIONS):
        fid = plant.station_frames[name]
        ref = Pn.frame_jacobian(plant.model, plant.data, q, fid)[5]
        assert np.max(np.abs(kin.jz[k] - ref)) < 1e-12 * np.max(np.abs(ref))
        assert kin.angles[k] == pytest.approx(ang[name], abs=1e-12)


def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]


def test_one_blas_thread_for_the_whole_call_and_restored_after(rigid, monkeypatch):
    # simulate and evaluate_signals hold one BLAS thread for the whole call: the start
    # (its initial-deflection solve, watched by a spy), the loop and the signals (a user
    # load function is called in both); they give the caller's setting back afterwards.
    # The caller asks for 2 threads here so that a missing limit shows as 2 inside
    import importlib

    from threadpoolctl import threadpool_limits

    from crank_slider.simulate import evaluate_signals

    # the module (the package's own name ``simulate`` is the function)
    sim_mod = importlib.import_module("crank_slider.simulate")

    seen, at_start = [], []
    start = sim_mod.initial_deflection

    def spy(*args, **kwargs):
        at_start.append(max(_blas_threads()))
        return start(*args, **kwargs)

    monkeypatch.setattr(sim_mod, "initial_deflection", spy)

    def load(t):
        seen.append(max(_blas_threads()))
        return 0.0

    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        if max(before) < 2:  # pragma: no cover - a one-thread BLAS build
            pytest.skip("this BLAS runs one thread only: no limit to observe")
        r = simulate(rigid, (0.0, math.radians(60.0) / W), theta_dot0=W, load=load)
        assert r.success
        n_run = len(seen)
        evaluate_signals(rigid, r.t, r.q, r.v, load=load)
        assert _blas_threads() == before
    assert at_start == [1]
    assert n_run > 60 and len(seen) > n_run  # called in the loop and by the signals
    assert set(seen) == {1}
    # keyword defaults stay readable through the decorator
    assert simulate.__kwdefaults__["start"] == "stiff-static"

