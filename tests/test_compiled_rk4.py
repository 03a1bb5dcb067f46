"""The compiled RK4 loop of the reduced plant against the Python path it replaces.

References: :class:`FixedStepRK4` on :class:`PlantODE` (Pinocchio-free now
only in its accelerations, its forces from ``plant.applied_forces``) for the
states, :func:`evaluate_signals` (Pinocchio kinematics, the Python force
path) for the signals, and the run's own statuses for events and failures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.dynamics import Forcing, PlantODE
from crank_slider.events import crank_angle_event
from crank_slider.integrators import CompiledRK4, FixedStepRK4
from crank_slider.reduced_kernel import SIGNAL_NAMES
from crank_slider.reduction import ModalReduction
from crank_slider.simulate import evaluate_signals

P0 = EngineParameters.default()
W = 150.0


@pytest.fixture(scope="module")
def reduced():
    # the exact form: its compiled loop is checked against the Python scheme it replaces
    # (the floating form, the default since issue 12's seventh round, is a different
    # right-hand side: tests/test_floating_plant.py)
    return CrankSlider(P0, reduction=ModalReduction(form="exact"))


@pytest.fixture(scope="module")
def firing_pair(reduced):
    # 40 deg around firing TDC with a load: the compiled default and the
    # Python FixedStepRK4 at the same steps (both put their step ends on the
    # output samples), same start
    kw = dict(theta0=math.radians(350), theta_dot0=W, load=31.0)
    t_end = math.radians(40) / W
    rc = simulate(reduced, (0.0, t_end), **kw)
    rp = simulate(reduced, (0.0, t_end),
                  method=FixedStepRK4(reduced.reduced_step, align_outputs=True), **kw)
    return rc, rp, kw


def test_default_is_compiled_and_matches_the_python_scheme(reduced, firing_pair):
    rc, rp, _ = firing_pair
    assert isinstance(reduced.default_integrator[0], CompiledRK4)
    assert rc.success and rp.success
    assert rc.stats["compiled"] is True and rc.stats["python_chunks"] == 0
    assert "compiled" not in rp.stats
    assert np.array_equal(rc.t, rp.t)
    assert rc.stats["nfev"] == rp.stats["nfev"]
    # same scheme on (T z, T z_dot) instead of (q, v): rounding only. The
    # joint states to 1e-10 of their scale, the modal coordinates (small
    # differences of joint angles, amplified by ~100 lightly damped steps)
    # to 1e-7 of their amplitude; measured 1e-15 and 1.4e-10
    for a, b in ((rc.q, rp.q), (rc.v, rp.v)):
        assert np.max(np.abs(a - b)) < 1e-10 * np.max(np.abs(b))
    for k in ("q1", "q2", "q3", "q4", "y3"):
        amp = np.max(np.abs(rp.signals[k]))
        assert np.max(np.abs(rc.signals[k] - rp.signals[k])) < 1e-7 * amp, k
    # the works are the same quadratures
    for k in ("work_gas", "work_load", "work_damping", "work_ring_viscous"):
        scale = np.max(np.abs(rp.signals[k]))
        assert np.max(np.abs(rc.signals[k] - rp.signals[k])) < 1e-9 * scale, k


def test_compiled_signals_equal_evaluate_signals_on_the_same_states(reduced, firing_pair):
    # same names; same values to 1e-9 relative (the Pinocchio path and the
    # kernels differ by round-off, ~1e-13 measured), except the closure
    # residual, which is round-off itself (1e-17 m): to 1e-15 m absolute
    rc, _, kw = firing_pair
    ref = evaluate_signals(reduced, rc.t, rc.q, rc.v, load=kw["load"])
    assert set(SIGNAL_NAMES) | {k for k in rc.signals if k.startswith("work_")} \
        == set(rc.signals)
    assert set(ref) == set(SIGNAL_NAMES)
    for k in SIGNAL_NAMES:
        if k == "constraint_residual":
            assert np.max(np.abs(rc.signals[k] - ref[k])) < 1e-15
            continue
        scale = max(np.max(np.abs(ref[k])), 1e-300)
        assert np.max(np.abs(rc.signals[k] - ref[k])) <= 1e-9 * scale, k


def test_uncompilable_forcing_falls_back_to_python_with_the_same_result(reduced):
    # a load given as a Python function of time cannot be compiled: the
    # default integrator runs FixedStepRK4 and says so; the same constant
    # load as a number runs compiled; both the same to rounding (1e-10)
    t_end = math.radians(10) / W
    r_fun = simulate(reduced, (0.0, t_end), theta_dot0=W, load=lambda t: 31.0)
    r_num = simulate(reduced, (0.0, t_end), theta_dot0=W, load=31.0)
    assert r_fun.success and r_num.success
    assert r_fun.stats["compiled"] is False and r_fun.stats["compiled_chunks"] == 0
    assert "Python callable" in r_fun.stats["compiled_fallback"]
    assert r_num.stats["compiled"] is True
    assert np.max(np.abs(r_fun.q - r_num.q)) < 1e-10 * np.max(np.abs(r_num.q))
    assert np.max(np.abs(r_fun.T_f - r_num.T_f)) < 1e-9 * np.max(np.abs(r_num.T_f))


def test_crank_angle_event_in_the_compiled_loop(reduced):
    # a terminal crank-angle event (linear: evaluated vectorised) stops the
    # compiled run at 30 deg to the locator's tolerance (1e-9 rad), last
    # sample the event state; a user's own event without ``linear`` (the
    # same angle read from a state through the plant) gives the same time
    ev = crank_angle_event(reduced, math.radians(30.0))
    assert ev.linear is not None
    t_end = math.radians(60) / W
    r = simulate(reduced, (0.0, t_end), theta_dot0=W, events=ev)
    assert r.status == 1 and r.stats["compiled"] is True
    assert r.theta[-1] == pytest.approx(math.radians(30.0), abs=1e-9)
    assert r.t[-1] == pytest.approx(r.t_events[0][0], abs=1e-15)
    idx, w = reduced.crank_projection()

    def mine(t, y):
        return float(w @ y[idx]) - math.radians(30.0)

    mine.terminal = True
    mine.direction = 1
    r2 = simulate(reduced, (0.0, t_end), theta_dot0=W, events=mine)
    assert r2.status == 1 and r2.stats["compiled"] is True
    assert r2.t_events[0][0] == pytest.approx(r.t_events[0][0], abs=1e-14)


def test_stall_nonfinite_and_budget_are_failures(reduced):
    # a huge load stops the crank: the stall guard (a linear event in the
    # loop) reports status -2; an overflowing state: status -1; a
    # right-hand-side budget below one chunk's: status -3
    t_end = math.radians(90) / W
    r = simulate(reduced, (0.0, t_end), theta_dot0=W, load=3e4, gas=None, start="zero")
    assert r.status == -2 and "below 0.1 of the initial speed" in r.message
    assert r.stats["compiled"] is True
    # the loop itself: a state whose squares overflow (speeds of 1e160
    # rad/s) ends the chunk as a failure with the last finite state
    ode = PlantODE(reduced, Forcing(None, P0.crankcase_pressure, 0.0, False))
    q, v = reduced.assemble(0.3, W)
    y0 = np.concatenate([q, 1e158 * v, np.zeros(ode.nw)])
    seg = CompiledRK4(reduced.reduced_step).integrate(ode, (0.0, 1e-3), y0)
    assert seg.status == -1 and "non-finite" in seg.message
    assert np.all(np.isfinite(seg.y_end))
    r = simulate(reduced, (0.0, t_end), theta_dot0=W, max_nfev=50)
    assert r.status == -3


def test_state_outside_the_basis_runs_on_the_python_scheme(reduced):
    # a state0 with a compliant-joint deflection the basis cannot represent:
    # the compiled loop (which integrates z with q = T z) refuses it and the
    # chunk runs on FixedStepRK4, said in the stats; the state is kept
    q, v = reduced.assemble(0.3, W)
    k = int(reduced.elastic_joint_indices[3])
    q[k] += 1e-5
    r = simulate(reduced, (0.0, math.radians(5) / W), theta_dot0=W, state0=(q, v))
    assert r.success, r.message
    assert r.stats["compiled"] is False and r.stats["compiled_chunks"] == 0
    assert r.stats["compiled_fallback"] == "state outside the basis"
    assert r.q[0, k] == pytest.approx(q[k], abs=1e-12)


def test_aligned_steps_end_on_the_samples_at_bounded_cost():
    # independent check of the step rule on a plain grid: 1-deg samples at
    # 150 rad/s (116.4 us) over a 90-deg chunk, longest step 60.7 us: 173
    # steps unaligned, 180 (two per sample) aligned - within the bound of
    # 1.2 right-hand sides per sample (4 per step: 7 steps <= 27); a sample
    # grid no count within the bound meets keeps the unaligned count
    from crank_slider.integrators import ALIGN_RHS_PER_SAMPLE, _rk4_step_count

    d = math.radians(1.0) / W
    times = np.arange(0.0, 0.01, d)
    t_a, t_b = 15 * d, 105 * d
    step = 6.07e-5
    n0 = _rk4_step_count(step, t_a, t_b)
    n = _rk4_step_count(step, t_a, t_b, times)
    assert n0 == math.ceil(90 * d / step) == 173
    assert n == 180
    assert 4 * (n - n0) <= ALIGN_RHS_PER_SAMPLE * 90
    inside = times[(times > t_a + 1e-12) & (times <= t_b + 1e-12)]
    x = (inside - t_a) / ((t_b - t_a) / n)
    # every sample on a step end to 1e-9 of a step (rounding: ~1e-12 measured)
    assert np.max(np.abs(x - np.rint(x))) < 1e-9
    # samples every 0.7 of the longest step's multiple: 1.43 steps apart needs
    # 10 steps per 7 samples; bounded by 1.2 * 7 / 4 = 2 extra steps: refused
    times2 = np.arange(0.0, 0.01, 1.43 * step)
    assert _rk4_step_count(step, times2[3], times2[10], times2) \
        == math.ceil(7 * 1.43 - 1e-9)
    # a step 1.2 % short of half a sample (the corrected crank's top mode at
    # 1432 rpm: 2.025 steps a degree): 183 steps unaligned, three a sample to
    # align would cost 87 more steps, beyond the bound; the step may instead be
    # up to ALIGN_MAX_STRETCH longer: 180 steps, 1.2 % longer, aligned
    from crank_slider.integrators import ALIGN_MAX_STRETCH

    step3 = d / 2.025
    assert _rk4_step_count(step3, t_a, t_b) == 183
    n3 = _rk4_step_count(step3, t_a, t_b, times)
    assert n3 == 180 and (t_b - t_a) / n3 <= ALIGN_MAX_STRETCH * step3
    # 6 % short: neither a stretch within 5 % nor the cost bound reaches 180
    # or 270 steps, so the unaligned count stays
    step4 = d / 2.12
    assert _rk4_step_count(step4, t_a, t_b, times) == _rk4_step_count(step4, t_a, t_b) == 191
    # a step whose own count already aligns is kept, not stretched (review: the
    # search had started at the stretched end, 176 steps where 184 align)
    step5 = 1.0 / 184
    assert _rk4_step_count(step5, 0.0, 1.0, np.array([0.0, 0.5, 1.0])) == 184
    # 185 steps do not align and the cost bound allows no more (1.2 * 2 / 4 = 0
    # extra steps); of the stretched counts that align (176..184, even) the
    # least stretch, 184
    assert _rk4_step_count(1.0 / 185, 0.0, 1.0, np.array([0.0, 0.5, 1.0])) == 184


def _step_count_by_search(step, t_a, t_b, times):
    # the rule of _rk4_step_count written as the plain search it documents: the
    # unaligned count n0, then n0..n0 + bound, then n0 - 1 down to the stretched
    # count, the first whose step ends meet every sample in (t_a, t_b] to 1e-9 of a
    # step; n0 if none does
    from crank_slider.integrators import ALIGN_MAX_STRETCH, ALIGN_RHS_PER_SAMPLE

    span = t_b - t_a
    n0 = max(1, math.ceil(span / step - 1e-9))
    inside = times[(times > t_a) & (times <= t_b)] - t_a
    if inside.size == 0:
        return n0
    n_max = n0 + int(ALIGN_RHS_PER_SAMPLE * inside.size / 4.0)
    n_min = max(1, math.ceil(span / (step * ALIGN_MAX_STRETCH) - 1e-9))
    for n in (*range(n0, n_max + 1), *range(n0 - 1, n_min - 1, -1)):
        x = inside / span * n
        if np.all(np.abs(x - np.rint(x)) <= 1e-9):
            return n
    return n0


def test_aligned_step_count_is_the_documented_search():
    # _rk4_step_count tests its candidate counts at once (in blocks): the same
    # count as the plain search on seeded random grids - samples on a step
    # multiple, near one, off any, few and dense (a 3,600-sample chunk: 1,080
    # candidates, several blocks) - exact equality: the same products and tests
    from crank_slider.integrators import _rk4_step_count

    rng = np.random.default_rng(12)
    for trial in range(400):
        step = rng.uniform(1e-5, 1e-3)
        t_a = rng.uniform(0.0, 1.0)
        m = int(rng.integers(1, 60)) if trial % 50 else 3600
        d = step * rng.choice([2.0, 1.0, 0.5, 1 / 3, 2.0 * (1 + 1e-7), 1.43])
        span = m * d * rng.choice([1.0, 1.0, 0.999])
        times = t_a + d * np.arange(-3, m + 5)
        if trial % 7 == 0:
            times = np.sort(rng.uniform(t_a - span, t_a + 2 * span, m))
        t_b = t_a + span
        assert _rk4_step_count(step, t_a, t_b, times) == \
            _step_count_by_search(step, t_a, t_b, times), trial


def test_step_end_indices_ascending_unique():
    # the step ends that are output times (ascending, as simulate's): ascending and
    # each once (two times within 1e-9 of a step of one step end), against a
    # direct count
    from crank_slider.integrators import _step_end_indices

    t_a, t_b, n = 0.25, 1.25, 40
    times = t_a + (t_b - t_a) / n * np.array([-1.0, 0.0, 0.0, 3.0, 3.0 + 1e-13, 7.5, 40.0, 41.0])
    want = np.array([0, 3, 40])
    got = _step_end_indices(t_a, t_b, n, times)
    assert got.dtype == np.int64 and np.array_equal(got, want)
    assert _step_end_indices(t_a, t_b, n, None).size == 0
    assert np.array_equal(_step_end_indices(t_a, t_b, n, times[3:4]), [3])


def test_one_call_projection_of_a_reduced_state_is_the_two_calls(reduced):
    # simulate projects a reduced plant's chunk end in one compiled call
    # (simulate._project_state): the Newton steps of project_position, then the
    # velocity step of project_velocity at their last pass - the same arithmetic,
    # so the same numbers to the bit, on a state moved off the closures
    from crank_slider.simulate import _project_state

    q, v = reduced.initial_state(math.radians(40.0), W)
    rng = np.random.default_rng(3)
    q = q + reduced.basis.T @ (1e-6 * rng.standard_normal(reduced.basis.T.shape[1]))
    v = v + reduced.basis.T @ (1e-3 * rng.standard_normal(reduced.basis.T.shape[1]))
    assert np.max(np.abs(reduced.closure_residual(q))) > 1e-9  # off the closures
    qq = reduced.project_position(q)
    vv = reduced.project_velocity(qq, v)
    q1, v1 = _project_state(reduced, q, v)
    assert np.array_equal(q1, qq) and np.array_equal(v1, vv)
    # and onto them: closure residual at the Newton tolerance's level (1e-14 m asked,
    # 1e-12 m allowed for the rounding of the joint angles' sums)
    assert np.max(np.abs(reduced.closure_residual(q1))) < 1e-12


def test_signals_from_the_step_ends_equal_the_signals_at_those_states(reduced):
    # plumbing, not physics: one 1432 rpm cycle's first 90 deg, firing, default
    # (aligned) steps: every sample's signals come from the loop's step-end rows
    # (a spy counts them; stats["aligned_steps"] counts the chunk)
    # and equal the kernel recomputed at the returned states (signals_at, the
    # path of the unaligned scheme) to 1e-9 of each signal's scale: both are
    # the same formulas at the same states, the rows from z and the
    # recomputation from q = T z (round-off ~1e-10 measured on y3, a
    # difference of two ~12 rad station angles); the constraint residual
    # (round-off itself, ~1e-17 m) to 1e-15 m
    import crank_slider.integrators as integ
    from crank_slider.reduced_kernel import ReducedKernel

    seen = {}
    orig = integ.CompiledRK4.signals

    def spy(self, ode, t, q, v):
        out = orig(self, ode, t, q, v)
        seen["from_steps"] = ode.__dict__.get("_rk4_signals_from_steps")
        seen["forcing"] = ode.forcing
        return out

    integ.CompiledRK4.signals = spy
    try:
        r = simulate(reduced, (0.0, math.radians(90) / W), theta_dot0=W, load=31.0)
    finally:
        integ.CompiledRK4.signals = orig
    assert r.success and r.stats["compiled"]
    assert seen["from_steps"] == r.t.size == 91
    # the run's one 90-degree chunk had its step chosen from the samples
    assert r.stats["aligned_steps"] == r.stats["compiled_chunks"] == 1
    # without align_outputs no chunk is (the 60.7 us step does not divide 116 us)
    r2 = simulate(reduced, (0.0, math.radians(90) / W), theta_dot0=W, load=31.0,
                  method=integ.CompiledRK4(reduced.reduced_step, align_outputs=False))
    assert r2.success and r2.stats["aligned_steps"] == 0 and r2.stats["compiled"]
    ref = ReducedKernel(reduced, seen["forcing"]).signals(r.t, r.q, r.v)
    for k in SIGNAL_NAMES:
        if k == "constraint_residual":
            assert np.max(np.abs(r.signals[k] - ref[k])) < 1e-15
            continue
        scale = max(np.max(np.abs(ref[k])), 1e-300)
        assert np.max(np.abs(r.signals[k] - ref[k])) <= 1e-9 * scale, k
