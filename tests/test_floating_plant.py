"""The reduced plant's floating-frame right-hand side (``ModalReduction(form="floating")``).

Checked against independent references: the exact reduced right-hand side
(the restricted equations on the 52-joint lumped tree) at seeded states of a
firing cycle, a plain Python RK4 over the same right-hand side, finite
differences of the station rates, and the plant's own Pinocchio closures.
The energy balances and the accuracy against the full plant are in
tests/test_reduced_plant.py (parametrised over the form).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.dynamics import Forcing
from crank_slider.gas import WiebeDieselPressure
from crank_slider.reduced_kernel import SIGNAL_NAMES, ReducedKernel
from crank_slider.reduction import ModalReduction

P0 = EngineParameters.default()
W = 150.0  # rad/s (1432 rpm)


@pytest.fixture(scope="module")
def exact():
    return CrankSlider(P0, reduction=ModalReduction(form="exact"))


@pytest.fixture(scope="module")
def floating():
    return CrankSlider(P0, reduction=ModalReduction(form="floating"))


@pytest.fixture(scope="module")
def kernels(exact, floating):
    forcing = Forcing(WiebeDieselPressure.for_engine(P0), P0.crankcase_pressure, 0.0, True)
    return ReducedKernel(exact, forcing), ReducedKernel(floating, forcing)


@pytest.fixture(scope="module")
def cycle(exact):
    """One firing cycle of the exact reduced plant (simulate defaults) from TDC."""
    r = simulate(exact, (0.0, 4 * math.pi / W), theta_dot0=W)
    assert r.success
    return r


def _states(rk, r, n, seed):
    """n reduced states (z, z_dot, works = 0) at seeded random samples of run r."""
    idx = np.sort(np.random.default_rng(seed).choice(r.t.size, n, replace=False))
    ys = [rk.to_reduced(np.concatenate([r.q[i], r.v[i], np.zeros(9)])) for i in idx]
    assert all(y is not None for y in ys)
    return r.t[idx], np.array(ys)


def test_form_field_is_validated():
    # "auto" (the default since issue 12's seventh round) runs the floating form on the
    # basis its kernel is built and tested for, the exact form on any other
    assert ModalReduction().form == "auto" and ModalReduction().kernel_form == "floating"
    for kw in (dict(crank_modes=4), dict(rod_modes=1), dict(static_correction="none")):
        assert ModalReduction(**kw).kernel_form == "exact", kw
        assert "form" not in str(ModalReduction(**kw))
    assert ModalReduction(form="exact").kernel_form == "exact"
    # on another lumping "auto" is exact; a form asked for by name is that form
    from crank_slider.urdf import ElasticSpec

    assert ModalReduction().form_for(ElasticSpec(crank_segments=3)) == "exact"
    assert ModalReduction().form_for(ElasticSpec()) == "floating"
    assert ModalReduction(form="floating").form_for(ElasticSpec(crank_segments=3)) == \
        "floating"
    assert "floating form" in str(ModalReduction(form="floating"))
    assert "floating form" in str(ModalReduction())
    with pytest.raises(ValueError,
                       match="form must be 'auto', 'exact' or 'floating', got 'fast'"):
        ModalReduction(form="fast")
    with pytest.raises(ValueError, match=r"form='floating' needs rod_modes=0.*rod_modes=1"):
        ModalReduction(form="floating", rod_modes=1)
    # a basis the floating-frame kernel is not built and tested for: refused by name when
    # the reduction is made (before, only when the first compiled chunk ran: a forcing
    # that does not compile or method="DOP853" silently ran the exact form)
    for kw, name in ((dict(crank_modes=4), "crank_modes=4"),
                     (dict(static_correction="none"), "static_correction='none'")):
        with pytest.raises(ValueError, match=f"form='floating' is built and tested for the "
                                             f"default basis only.*{name}"):
            ModalReduction(form="floating", **kw)


def test_the_coefficients_and_the_kernel_arrays_are_cached_apart():
    # floating_frame.floating_arrays (the coefficients) and floating_kernel.floating_arrays
    # (the kernel's arrays, built from them) on one plant, in both orders: each returns
    # its own kind, once per plant, and the kernel's reuses the cached coefficients
    from crank_slider import floating_frame as ff
    from crank_slider import floating_kernel as flk

    for first in ("coefficients", "kernel"):
        pl = CrankSlider(P0, reduction=ModalReduction(form="floating"))
        if first == "kernel":
            fa = flk.floating_arrays(pl)
        fm, tail = ff.floating_arrays(pl)
        fa = flk.floating_arrays(pl)
        assert isinstance(fa, flk.FloatingArrays) and fa.fm is fm
        assert flk.floating_arrays(pl) is fa and ff.floating_arrays(pl)[0] is fm


def test_floating_rhs_matches_the_exact_one_along_a_firing_cycle(kernels, cycle):
    # the same model to second order in the small crank coordinates (|zc| <= 9e-4
    # here): at 24 seeded states of a firing cycle (1432 rpm), the reduced mass matrix
    # within 1e-6 of its largest entry (prototype 5.4e-7 over 73 states, here 1.2e-7:
    # the neglected second-order terms of the crank block's elastic entries), the bias
    # forces h (Coriolis, centrifugal, gravity) within 1e-3 of their largest
    # (prototype 5.6e-4, here 8.8e-4: gravity and second-order terms of the crank-mode
    # couplings), the closure Jacobian and drift to 1e-6 of their largest (the tail's
    # maps are exact to second order: measured 6e-9, 1.6e-9), the station angles to
    # 1e-9 rad and rates to 1e-9 of their largest (the maps' third-order remainder,
    # O(|zc|^3) ~ 1e-9 at most: measured 1.8e-11 rad, 8e-11)
    rk_e, rk_f = kernels
    assert rk_e.form == "exact" and rk_f.form == "floating" and rk_f.compiled
    # floating_rhs rewrites the tail's virtual rows of T: each kernel has its own copy
    assert rk_f.tr.tail.T is not ReducedKernel(rk_f.plant, rk_f.forcing).tr.tail.T
    assert np.array_equal(rk_e.T, rk_f.T)
    ts, ys = _states(rk_e, cycle, 24, seed=7)
    nr = rk_e.nr
    for t, y in zip(ts, ys, strict=True):
        de = rk_e.rhs(t, y)
        we = rk_e.work
        mz_e, h_e = we.Mz.copy(), we.h.copy()
        g_e, gam_e, ang_e, wst_e = we.G.copy(), we.gamma.copy(), we.ang.copy(), we.w_st.copy()
        df = rk_f.rhs(t, y)
        wf = rk_f.work.tail
        assert np.max(np.abs(wf.Mz - mz_e)) < 1e-6 * np.max(np.abs(mz_e))
        assert np.max(np.abs(wf.h - h_e)) < 1e-3 * np.max(np.abs(h_e))
        assert np.max(np.abs(wf.G - g_e)) < 1e-6 * np.max(np.abs(g_e))
        assert np.max(np.abs(wf.gamma - gam_e)) < 1e-6 * np.max(np.abs(gam_e))
        assert np.max(np.abs(wf.ang - ang_e)) < 1e-9
        assert np.max(np.abs(wf.w_st - wst_e)) < 1e-9 * np.max(np.abs(wst_e))
        # the state derivative's position half is z_dot itself in both
        assert np.array_equal(df[:nr], de[:nr])


def test_compiled_steps_are_rk4_of_the_floating_rhs(kernels, cycle):
    # the compiled loop runs the floating right-hand side: 8 steps from a firing-cycle
    # state equal a plain Python RK4 over ReducedKernel.rhs (the floating form) to
    # rounding, 1e-10 of each state entry's scale (the exact form's right-hand side
    # differs by ~1e-4 of the accelerations, so the wrong kernel cannot pass)
    _, rk_f = kernels
    ts, ys = _states(rk_f, cycle, 1, seed=3)
    t0, y = float(ts[0]), ys[0].copy()
    n, h = 8, 5e-5
    status, k, ys_c, _, yf, _ = rk_f.steps(t0, t0 + n * h, n, y)
    assert status == 0 and k == n
    for i in range(n):
        t = t0 + i * h
        k1 = rk_f.rhs(t, y)
        k2 = rk_f.rhs(t + h / 2, y + h / 2 * k1)
        k3 = rk_f.rhs(t + h / 2, y + h / 2 * k2)
        k4 = rk_f.rhs(t + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * (k2 + k3) + k4)
        scale = np.maximum(1.0, np.abs(y))
        assert np.max(np.abs(ys_c[i + 1] - y) / scale) < 1e-10, i
    # the full states are T z, T z_dot and the works
    nq = rk_f.T.shape[0]
    assert np.max(np.abs(yf[-1, :nq] - rk_f.T @ ys_c[-1, :rk_f.nr])) < 1e-12
    assert np.max(np.abs(yf[-1, nq:2 * nq] - rk_f.T @ ys_c[-1, rk_f.nr:2 * rk_f.nr])) \
        < 1e-12 * np.max(np.abs(yf[-1, nq:2 * nq]))


def test_signals_from_steps_and_from_states_agree_and_station_accelerations(kernels, cycle):
    # (a) the rows the loop writes at step ends equal signal_array at the same full
    # states (two code paths through the floating right-hand side), to 1e-9 of each
    # signal's scale over the rows (rounding of z = T_pinv q); (b) the stations'
    # angular accelerations (y1_ddot .. y3_ddot) equal the central difference of the
    # station rates along the state derivative, to 1e-6 of their largest (difference
    # step 1e-7 s: truncation ~1e-9, rounding ~1e-7 rad/s^2 of ~1e4 rad/s^2)
    _, rk_f = kernels
    ts, ys = _states(rk_f, cycle, 1, seed=11)
    t0 = float(ts[0])
    n, h = 6, 5e-5
    status, k, ys_c, _, yf, _, sig = rk_f.steps_signals(t0, t0 + n * h, n, ys[0],
                                                        np.arange(n + 1))
    assert status == 0 and k == n
    nq = rk_f.T.shape[0]
    tt = t0 + h * np.arange(n + 1)
    again = rk_f.signal_array(tt, yf[:, :nq], yf[:, nq:2 * nq])
    scale = np.maximum(np.max(np.abs(sig), axis=0), 1e-30)
    err = np.max(np.abs(again - sig), axis=0) / scale
    assert np.all(err < 1e-9), dict(zip(SIGNAL_NAMES, err, strict=True))
    col = {nm: j for j, nm in enumerate(SIGNAL_NAMES)}
    eps = 1e-7
    for y, t in zip(ys_c, tt, strict=True):
        dy = rk_f.rhs(t, y)
        acc = rk_f.signal_array(np.array([t]), (rk_f.T @ y[:rk_f.nr])[None],
                                (rk_f.T @ y[rk_f.nr:2 * rk_f.nr])[None])[0]
        rates = []
        for s in (1.0, -1.0):
            yp = y + s * eps * dy
            r = rk_f.signal_array(np.array([t + s * eps]), (rk_f.T @ yp[:rk_f.nr])[None],
                                  (rk_f.T @ yp[rk_f.nr:2 * rk_f.nr])[None])[0]
            rates.append(np.array([r[col["y1_dot"]], r[col["y2_dot"]], r[col["y3_dot"]]]))
        fd = (rates[0] - rates[1]) / (2 * eps)
        a = np.array([acc[col["y1_ddot"]], acc[col["y2_ddot"]], acc[col["y3_ddot"]]])
        assert np.max(np.abs(a - fd)) < 1e-6 * max(np.max(np.abs(a)), 1.0), (a, fd)


def test_floating_run_stays_on_the_plants_own_closures(floating, monkeypatch):
    # 90 deg of a firing run from 300 deg on the floating form's default (compiled
    # RK4, which must have built the floating kernel): the joint states T z close the
    # plant's own Pinocchio loop closures (the exact geometry, not the tail's
    # second-order maps) to 1e-9 m (the physics tests' bound; measured 1.6e-10 m over
    # a cycle)
    import crank_slider.floating_kernel as flk

    built = []
    orig = flk.floating_arrays
    monkeypatch.setattr(flk, "floating_arrays", lambda pl: built.append(pl) or orig(pl))
    r = simulate(floating, (0.0, math.radians(90) / W), theta0=math.radians(300),
                 theta_dot0=W)
    assert r.success and r.stats["compiled"] and r.stats["method"] == "RK4"
    assert built and all(pl is floating for pl in built)
    res = max(float(np.max(np.abs(floating.closure_residual(q)))) for q in r.q)
    assert res < 1e-9
    assert r.stats["max_constraint_residual"] < 1e-9


def test_plain_python_kernels_give_the_compiled_results(kernels, cycle):
    # without numba ReducedKernel runs the same functions as plain Python
    # (floating_kernel.python_kernels): one right-hand side and two RK4 steps equal the
    # compiled ones to 1e-9 of each entry's scale (the compiled fast-math sums are
    # reassociated; measured differences are rounding-level)
    from crank_slider.floating_kernel import python_kernels

    _, rk_f = kernels
    ts, ys = _states(rk_f, cycle, 1, seed=5)
    t, y = float(ts[0]), ys[0]
    d_c = rk_f.rhs(t, y)
    st_c = rk_f.steps(t, t + 1e-4, 2, y)
    compiled = rk_f._k
    try:
        rk_f._k = python_kernels()
        d_p = rk_f.rhs(t, y)
        st_p = rk_f.steps(t, t + 1e-4, 2, y)
    finally:
        rk_f._k = compiled
    assert np.max(np.abs(d_p - d_c) / np.maximum(1.0, np.abs(d_c))) < 1e-9
    assert st_p[:2] == st_c[:2] == (0, 2)
    assert np.max(np.abs(st_p[2] - st_c[2]) / np.maximum(1.0, np.abs(st_c[2]))) < 1e-9


def test_default_reduction_runs_the_floating_form_and_says_so():
    # reduction="modal" (ModalReduction(), form "auto") runs the floating kernel on the
    # default basis, and another basis the exact one; the run's stats say which
    # (stats["form"] is the kernel's own: ReducedKernel.form), and a run whose forcing
    # does not compile (a load function) runs the Python right-hand side: exact
    from crank_slider.urdf import ElasticSpec

    t_end = math.radians(20) / W
    default = CrankSlider(P0, reduction="modal")
    forcing = Forcing(WiebeDieselPressure.for_engine(P0), P0.crankcase_pressure, 0.0, True)
    assert ReducedKernel(default, forcing).form == "floating"
    r = simulate(default, (0.0, t_end), theta_dot0=W)
    assert r.success and r.stats["compiled"] and r.stats["form"] == "floating"
    r = simulate(default, (0.0, t_end), theta_dot0=W, load=lambda t: 20.0)
    assert r.success and not r.stats["compiled"] and r.stats["form"] == "exact"
    r = simulate(CrankSlider(P0, reduction=ModalReduction(crank_modes=4)), (0.0, t_end),
                 theta_dot0=W)
    assert r.success and r.stats["compiled"] and r.stats["form"] == "exact"
    # another lumping: "auto" runs the exact form there (the floating kernel is tested on
    # the default one only)
    spec = ElasticSpec(crank_segments=3)
    assert ReducedKernel(CrankSlider(P0, spec=spec, reduction="modal"), forcing).form == "exact"


# a second engine (80 mm stroke, 110 mm rod: tests/test_floating_frame.py's engine_2)
P1 = P0.replace(crank_radius=0.040, rod_length=0.110)


@pytest.mark.parametrize("params", [P0, P1], ids=["default", "engine_2"])
def test_floating_form_follows_the_exact_form_over_a_firing_cycle(params):
    # form "auto" runs the floating form on every engine with the default basis, so its
    # approximation (second order in the small crank coordinates) must hold on engines
    # other than the one it was developed on. One firing cycle at 1432 rpm, default
    # start and step, both forms: modal coordinates q1..q4 within 1e-3 of their
    # amplitude of each other (max |difference| / max |exact|: issue 12's accuracy
    # criterion, which the approximation must not use up), y1 - theta within 1e-3 RMS
    # (the 2 % line against the full plant, with room for the step's own error); closure
    # residual 1e-9 m. Measured (2026-12-17): q1..q4 1.0e-4 / 6.3e-5 / 3.3e-5 / 1.9e-5,
    # y1 - theta 5.2e-5 on the default engine; 1.2e-4 / 7.5e-5 / 2.7e-5 / 2.5e-5, 6.7e-5
    # on engine_2; residual 1.3e-10 / 1.2e-10 m.
    t_end = 4 * math.pi / W
    rs = {f: simulate(CrankSlider(params, reduction=ModalReduction(form=f)), (0.0, t_end),
                      theta_dot0=W) for f in ("exact", "floating")}
    re_, rf = rs["exact"], rs["floating"]
    assert re_.success and rf.success
    assert rf.stats["form"] == "floating" and re_.stats["form"] == "exact"
    assert np.array_equal(re_.t, rf.t)
    errs = {k: float(np.max(np.abs(rf.signals[k] - re_.signals[k]))
                     / np.max(np.abs(re_.signals[k]))) for k in ("q1", "q2", "q3", "q4")}
    tw_e, tw_f = re_.y1 - re_.theta, rf.y1 - rf.theta
    errs["twist_rms"] = float(np.sqrt(np.mean((tw_f - tw_e) ** 2) / np.mean(tw_e**2)))
    assert max(errs.values()) < 1e-3, errs
    # and they are two models (a run of one kernel twice would give zeros): the smallest
    # measured difference is 1.9e-5
    assert min(errs.values()) > 1e-7, errs
    assert rf.stats["max_constraint_residual"] < 1e-9
