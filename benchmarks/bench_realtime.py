"""Real-time factor of the elastic plant as issue 12 defines it, and what each change bought.

``simulate(plant, (0, T), theta_dot0=w)`` with its defaults (firing gas,
friction, no load, outputs every degree, default start, default integrator),
one engine cycle (720 deg) at 1432 rpm (150 rad/s): real-time factor =
simulated time / wall time, best of three. The same with load 31 N m (the
cases' level), the reduced plant (``reduction="modal"``, its default RK4)
interleaved with the full one (best of three each, and their ratio under
the same load), and, once each in the same process for the ratios, the
configuration before issue 12 (zero start, finite-difference Jacobian, rtol
1e-6) and intermediate ones. CPU times are given too: the machine is shared,
and wall time above CPU time means the run was descheduled.

``anatomy`` says where one default cycle's time goes: right-hand sides
(count and cost of one, timed alone at a mid-cycle state), Jacobians and LU
decompositions (counts), and the output signals (``evaluate_signals`` on
the run's own samples, timed alone).

``reduced_compiled`` (``--reduced-only``) measures the reduced plant's
default, the compiled RK4 loop (:class:`~crank_slider.integrators.CompiledRK4`),
by itself: real-time factor, the split between compiled steps, compiled
signals and Python, and the cost of one compiled right-hand side.

Usage: ``python benchmarks/bench_realtime.py [--repeats 3] [--skip-old]
[--anatomy-only | --reduced-only [--form exact|floating|both]] [--out FILE]``; writes
``benchmarks/realtime.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import time
import warnings
from pathlib import Path

from _bench_common import machine_info

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.integrators import SolveIvp

W = 150.0
T = 4 * math.pi / W


def _run(plant, repeats: int, **kw) -> dict:
    walls, cpus, res = [], [], None
    for _ in range(repeats):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c, w0 = time.process_time(), time.perf_counter()
            res = simulate(plant, (0.0, T), theta_dot0=W, **kw)
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c)
    k = min(range(len(walls)), key=walls.__getitem__)
    st = res.stats
    return {"wall_best_s": walls[k], "cpu_of_best_s": cpus[k], "walls": walls, "cpus": cpus,
            "real_time_factor": T / walls[k], "real_time_factor_cpu": T / min(cpus),
            "nfev": st["nfev"], "njev": st["njev"], "nlu": st["nlu"], "status": res.status,
            "method": st["method"], "rtol": st["rtol"], "start": st.get("start"),
            "max_constraint_residual_m": st.get("max_constraint_residual"),
            "loadavg": list(os.getloadavg())}


def _best_us(fn, number: int, repeat: int = 3) -> tuple[float, float]:
    """(best wall, CPU of that repeat) per call of fn in us."""
    best = (math.inf, math.inf)
    for _ in range(repeat):
        c, w0 = time.process_time(), time.perf_counter()
        for _ in range(number):
            fn()
        w = (time.perf_counter() - w0) / number * 1e6
        if w < best[0]:
            best = (w, (time.process_time() - c) / number * 1e6)
    return best


def anatomy(plant, log=print, **kw) -> dict:
    """Where one default cycle at 1432 rpm goes (one run, then its parts timed alone)."""
    import numpy as np

    from crank_slider.dynamics import Forcing, PlantODE
    from crank_slider.gas import WiebeDieselPressure
    from crank_slider.simulate import evaluate_signals

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c, w0 = time.process_time(), time.perf_counter()
        res = simulate(plant, (0.0, T), theta_dot0=W, **kw)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c
    st = res.stats
    c, w0 = time.process_time(), time.perf_counter()
    evaluate_signals(plant, res.t, res.q, res.v)
    sig_wall, sig_cpu = time.perf_counter() - w0, time.process_time() - c
    ode = PlantODE(plant, Forcing(WiebeDieselPressure.for_engine(plant.params),
                                  plant.params.crankcase_pressure, 0.0, True))
    i = res.t.size // 2
    y = np.concatenate([res.q[i], res.v[i], np.zeros(ode.nw)])
    rhs_us, rhs_cpu_us = _best_us(lambda: ode(0.0, y), 500)
    jac_us = _best_us(lambda: ode.jac(0.0, y), 50)[0] if plant.elastic else 0.0
    out = {"wall_s": wall, "cpu_s": cpu, "real_time_factor": T / wall, "nfev": st["nfev"],
           "njev": st["njev"], "nlu": st["nlu"], "method": st["method"], "rtol": st["rtol"],
           "samples": int(res.t.size), "rhs_us": rhs_us, "rhs_cpu_us": rhs_cpu_us,
           "jac_us": jac_us, "rhs_total_s_est": st["nfev"] * rhs_us * 1e-6,
           "signals_s": sig_wall, "signals_cpu_s": sig_cpu,
           "signals_us_per_sample": sig_wall / res.t.size * 1e6,
           "loadavg": list(os.getloadavg())}
    kind = plant.kind if plant.reduction is None else f"{plant.kind}, {plant.reduction}"
    log(f"anatomy ({kind}): "
        f"wall {wall:.2f} s (cpu {cpu:.2f}), nfev {st['nfev']} x {rhs_us:.0f} us = "
        f"{out['rhs_total_s_est']:.2f} s, njev {st['njev']} x {jac_us:.0f} us, nlu {st['nlu']}, "
        f"signals {sig_wall:.2f} s ({out['signals_us_per_sample']:.0f} us x {res.t.size})")
    return out


def reduced_compiled(repeats: int = 3, log=print,
                     forms: tuple[str, ...] = ("floating",)) -> dict:
    """The reduced plant's default (compiled RK4) at 1432 rpm, one cycle: real-time factor,
    wall and CPU, best of ``repeats`` in this process (numba's compile / cache load
    happens in the warm-up run before), and where its time goes: the compiled steps
    (with the signals of the samples on step ends), the compiled signals of the
    other samples and the Python around them (projections, dense output, events),
    each summed over the run; the cost of one compiled right-hand side
    (timed alone in the compiled loop, best of 5); and, for the ratio, the same run
    on the Python FixedStepRK4 over 1/8 of the cycle.

    ``forms``: the right-hand sides (``ModalReduction(form=...)``, "exact" and/or
    "floating") measured interleaved in this process (round r runs them in turn,
    reversed every other round), each on its own plant; with more than one form the
    result has one entry per form under ``by_form`` and their CPU and wall ratios
    (the first form's figures stay at the top level, as with one form)."""
    import numpy as np

    import crank_slider.reduced_kernel as rkm
    from crank_slider.dynamics import Forcing
    from crank_slider.gas import WiebeDieselPressure
    from crank_slider.integrators import FixedStepRK4
    from crank_slider.reduction import ModalReduction

    forms = tuple(forms)
    plants = {f: CrankSlider(EngineParameters.default(), reduction=ModalReduction(form=f))
              for f in forms}
    for pl in plants.values():
        simulate(pl, (0.0, T / 50), theta_dot0=W)  # warm: numba cache, basis, step
    spent = {"steps": 0.0, "signals": 0.0}
    steps0, signals0 = rkm.ReducedKernel.steps, rkm.ReducedKernel.signal_array
    steps_sig0 = rkm.ReducedKernel.steps_signals

    def timed(fn, key):
        def wrapper(self, *a):
            t0 = time.perf_counter()
            try:
                return fn(self, *a)
            finally:
                spent[key] += time.perf_counter() - t0
        return wrapper

    rows: dict[str, list] = {f: [] for f in forms}
    rkm.ReducedKernel.steps = timed(steps0, "steps")
    rkm.ReducedKernel.steps_signals = timed(steps_sig0, "steps")  # with the step-end signals
    rkm.ReducedKernel.signal_array = timed(signals0, "signals")  # samples not at step ends
    try:
        for rep in range(repeats):
            for f in forms if rep % 2 == 0 else forms[::-1]:
                spent.update(steps=0.0, signals=0.0)
                row = _run(plants[f], 1)
                row.update(steps_s=spent["steps"], signals_s=spent["signals"],
                           python_s=row["wall_best_s"] - spent["steps"] - spent["signals"])
                rows[f].append(row)
    finally:
        rkm.ReducedKernel.steps, rkm.ReducedKernel.signal_array = steps0, signals0
        rkm.ReducedKernel.steps_signals = steps_sig0
    # one right-hand side alone, in the compiled loop: n steps cost 4 n + 1 of them
    # (best of 5 rounds, the forms interleaved)
    n = 200
    kern, yzs, results = {}, {}, {}
    for f, pl in plants.items():
        res = simulate(pl, (0.0, T), theta_dot0=W)
        assert res.stats["compiled"], res.stats
        results[f] = res
        kern[f] = rkm.ReducedKernel(pl, Forcing(WiebeDieselPressure.for_engine(pl.params),
                                                pl.params.crankcase_pressure, 0.0, True))
        assert kern[f].form == f
        i = res.t.size // 2
        yzs[f] = kern[f].to_reduced(np.concatenate([res.q[i], res.v[i], np.zeros(9)]))
    rhs = {f: (math.inf, math.inf) for f in forms}
    for _ in range(5):
        for f in forms:
            def one(k=kern[f], h=plants[f].reduced_step, yz=yzs[f]):
                return k.steps(0.0, n * h, n, yz)
            w_us, c_us = _best_us(one, 1, 1)
            rhs[f] = (min(rhs[f][0], w_us / (4 * n + 1)), min(rhs[f][1], c_us / (4 * n + 1)))
    by_form = {}
    for f in forms:
        best = min(rows[f], key=lambda r: r["wall_best_s"])
        best = dict(best, walls=[r["wall_best_s"] for r in rows[f]],
                    cpus=[r["cpu_of_best_s"] for r in rows[f]],
                    real_time_factor_cpu=T / min(r["cpu_of_best_s"] for r in rows[f]))
        rhs_us, rhs_cpu_us = rhs[f]
        by_form[f] = {"reduced plant, compiled default": best, "form": f, "rhs_us": rhs_us,
                      "rhs_cpu_us": rhs_cpu_us,
                      "rhs_total_s_est": best["nfev"] * rhs_us * 1e-6,
                      "samples": int(results[f].t.size)}
        log(f"reduced plant ({f} form), compiled default: wall {best['wall_best_s']:.3f} s "
            f"(cpu {best['cpu_of_best_s']:.3f} s), real-time factor "
            f"{best['real_time_factor']:.3f} (cpu-based {best['real_time_factor_cpu']:.3f}); "
            f"steps {best['steps_s']:.3f} s ({best['nfev']} rhs, {rhs_us:.1f} us each alone, "
            f"cpu {rhs_cpu_us:.1f}), signals {best['signals_s']:.3f} s "
            f"({results[f].t.size} samples), Python {best['python_s']:.3f} s")
    plant = plants[forms[0]]
    c0, w0 = time.process_time(), time.perf_counter()
    py = simulate(plant, (0.0, T / 8), theta_dot0=W, method=FixedStepRK4(plant.reduced_step))
    py_wall, py_cpu = time.perf_counter() - w0, time.process_time() - c0
    best = by_form[forms[0]]["reduced plant, compiled default"]
    out = dict(by_form[forms[0]],
               python_FixedStepRK4_eighth_cycle={"wall_s": py_wall, "cpu_s": py_cpu,
                                                 "real_time_factor": T / 8 / py_wall,
                                                 "nfev": py.stats["nfev"]},
               loadavg=list(os.getloadavg()))
    out["compiled / python speed (wall)"] = (T / best["wall_best_s"]) / (T / 8 / py_wall)
    log(f"Python FixedStepRK4 ({forms[0]} form's plant; its right-hand side is the exact "
        f"one) real-time factor {T / 8 / py_wall:.4f} "
        f"({out['compiled / python speed (wall)']:.0f} x slower); load {out['loadavg']}")
    if len(forms) > 1:
        out["by_form"] = by_form
        a, b = forms[0], forms[1]
        ra = by_form[a]["reduced plant, compiled default"]
        rb = by_form[b]["reduced plant, compiled default"]
        out[f"{a} / {b}"] = {
            "run_wall": ra["wall_best_s"] / rb["wall_best_s"],
            "run_cpu": min(ra["cpus"]) / min(rb["cpus"]),
            "steps_wall": ra["steps_s"] / rb["steps_s"],
            "rhs_cpu": by_form[a]["rhs_cpu_us"] / by_form[b]["rhs_cpu_us"],
            "rhs_wall": by_form[a]["rhs_us"] / by_form[b]["rhs_us"]}
        log(f"{a} / {b}: " + ", ".join(f"{k} {v:.2f}" for k, v in out[f"{a} / {b}"].items()))
    return out


def main(repeats: int, skip_old: bool, log=print, anatomy_only: bool = False) -> dict:
    plant = CrankSlider(EngineParameters.default())
    reduced = CrankSlider(EngineParameters.default(), reduction="modal")
    simulate(plant, (0.0, 1e-4), theta_dot0=W)  # warm: gas table, caches
    simulate(reduced, (0.0, 1e-4), theta_dot0=W)
    out = {"machine": machine_info(), "T_s": T, "theta_dot0": W}
    out["anatomy_full"] = anatomy(plant, log)
    out["anatomy_reduced"] = anatomy(reduced, log)
    if anatomy_only:
        return out
    # the full and the reduced plant's defaults interleaved, best of ``repeats``
    # each: their ratio is measured under the same load
    rows = {"full": [], "reduced": []}
    for _ in range(repeats):
        for key, pl in (("full", plant), ("reduced", reduced)):
            rows[key].append(_run(pl, 1))
    for key in rows:
        best = min(rows[key], key=lambda r: r["wall_best_s"])
        best = dict(best, walls=[r["wall_best_s"] for r in rows[key]],
                    cpus=[r["cpu_of_best_s"] for r in rows[key]])
        out[f"{key} plant, default (interleaved)"] = best
        log(f"{key} plant, default: wall {best['wall_best_s']:.2f} s (cpu "
            f"{best['cpu_of_best_s']:.2f} s), real-time factor {best['real_time_factor']:.4f} "
            f"(cpu-based {best['real_time_factor_cpu']:.4f}), nfev {best['nfev']}")
    out["reduced / full speed (wall, best of each)"] = (
        out["full plant, default (interleaved)"]["wall_best_s"]
        / out["reduced plant, default (interleaved)"]["wall_best_s"])
    log(f"reduced / full speed: {out['reduced / full speed (wall, best of each)']:.2f} x")
    cfgs = [("default", {}), ("default, load 31 N m", {"load": 31.0}),
            ("default, outputs='sensors'", {"outputs": "sensors"})]
    if not skip_old:
        cfgs += [("zero start (else default)", {"start": "zero"}),
                 ("before issue 12: zero start, FD Jacobian, rtol 1e-6",
                  {"start": "zero", "rtol": 1e-6,
                   "method": SolveIvp("Radau", jacobian="finite-difference"),
                   "max_wall_time": None, "max_nfev": None})]
    for name, kw in cfgs:
        reps = repeats if name.startswith("default") else 1
        row = _run(plant, reps, **kw)
        out[name] = row
        if name.startswith("default"):
            row_r = _run(reduced, reps, **kw)
            out[f"reduced plant, {name}"] = row_r
            log(f"reduced plant, {name}: wall {row_r['wall_best_s']:.2f} s, real-time factor "
                f"{row_r['real_time_factor']:.4f}, nfev {row_r['nfev']}")
        log(f"{name}: wall {row['wall_best_s']:.2f} s (cpu {row['cpu_of_best_s']:.2f} s), "
            f"real-time factor {row['real_time_factor']:.4f} (cpu-based "
            f"{row['real_time_factor_cpu']:.4f}), nfev {row['nfev']}, load {row['loadavg']}")
    return out


# ------------------------------------------------------------- full lumped plant
@contextlib.contextmanager
def _without_full_kernel():
    """PlantODE and the signals on Pinocchio's path (constraintDynamics per right-hand
    side and per sample), as before crank_slider.full_kernel: the baseline, same process."""
    import crank_slider.full_kernel as fkm

    real = fkm.full_kernel

    def unavailable(plant):
        raise fkm.FullKernelUnavailable("disabled for the baseline")

    fkm.full_kernel = unavailable
    try:
        yield
    finally:
        fkm.full_kernel = real


@contextlib.contextmanager
def _previous_signals_and_projection():
    """The full plant's output signals on the previous kernel path (``signals_at`` on the
    dense factor: ``FullKernel.signals(..., dense=True)``) and CompiledRadau's step
    projection through ``PlantODE.project_if_off`` (Python and Pinocchio) instead of
    the compiled ``FullKernel.project``: the code before this round's changes to
    those two, for a ratio in the same process."""
    import crank_slider.full_kernel as fkm
    from crank_slider.integrators import CompiledRadau

    sig0, proj0 = fkm.FullKernel.signals, CompiledRadau.__dict__["_project"]

    def dense_signals(self, cf, t, q, v, *, dense=True):
        return sig0(self, cf, t, q, v, dense=True)

    fkm.FullKernel.signals = dense_signals
    CompiledRadau._project = staticmethod(lambda ode, rk, y, tol: ode.project_if_off(y, tol))
    try:
        yield
    finally:
        fkm.FullKernel.signals = sig0
        CompiledRadau._project = proj0


def _split_run(plant, **kw) -> dict:
    """One run (simulate's defaults, ``kw`` changing them) with the time inside the
    Python-called right-hand sides, the Jacobians, the compiled Radau loop
    (``RadauKernel.run`` without the projections it calls), the step projections
    (``PlantODE.project_if_off``) and the signals summed (perf_counter and
    process_time around each call); the rest is scipy's Radau (its Python, LU and
    solves: the SolveIvp path) and simulate's own Python."""
    import importlib

    from crank_slider.dynamics import PlantODE
    from crank_slider.full_kernel import FullKernel
    from crank_slider.radau_kernel import RadauKernel

    sim_mod = importlib.import_module("crank_slider.simulate")  # the module, not the function

    spent = {"rhs": [0.0, 0.0], "jac": [0.0, 0.0], "signals": [0.0, 0.0],
             "compiled_radau": [0.0, 0.0], "projection": [0.0, 0.0]}
    originals = (PlantODE.__call__, PlantODE.jac, sim_mod._signals, RadauKernel.run,
                 PlantODE.project_if_off, FullKernel.project)

    def timed(fn, key):
        def wrapper(*a, **k):
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **k)
            finally:
                spent[key][0] += time.perf_counter() - w0
                spent[key][1] += time.process_time() - c0
        return wrapper

    PlantODE.__call__ = timed(originals[0], "rhs")
    PlantODE.jac = timed(originals[1], "jac")
    sim_mod._signals = timed(originals[2], "signals")
    RadauKernel.run = timed(originals[3], "compiled_radau")
    PlantODE.project_if_off = timed(originals[4], "projection")  # scipy's path, or before
    FullKernel.project = timed(originals[5], "projection")  # CompiledRadau's, compiled
    try:
        row = _run(plant, 1, **kw)
    finally:
        (PlantODE.__call__, PlantODE.jac, sim_mod._signals, RadauKernel.run,
         PlantODE.project_if_off, FullKernel.project) = originals
    # the projections run inside RadauKernel.run: count them once
    for i in range(2):
        spent["compiled_radau"][i] = max(0.0, spent["compiled_radau"][i]
                                         - spent["projection"][i])
    out = {"wall_s": row["wall_best_s"], "cpu_s": row["cpu_of_best_s"], "nfev": row["nfev"],
           "njev": row["njev"], "nlu": row["nlu"], "method": row["method"]}
    for key, (w, c) in spent.items():
        out[f"{key}_wall_s"], out[f"{key}_cpu_s"] = w, c
    out["radau_and_simulate_python_wall_s"] = row["wall_best_s"] - sum(w for w, _ in
                                                                       spent.values())
    out["radau_and_simulate_python_cpu_s"] = row["cpu_of_best_s"] - sum(c for _, c in
                                                                        spent.values())
    out["radau_share_cpu"] = out["radau_and_simulate_python_cpu_s"] / row["cpu_of_best_s"]
    return out


def _compiled_loop_parts(plant, split: dict, log=print) -> dict:
    """What the compiled Radau loop of one default run (``split``, from _split_run) spends
    on right-hand sides and LU pairs: each timed alone (best of 5, one BLAS thread) at a
    mid-cycle state, times the run's counts; CPU seconds and shares of the loop."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from crank_slider import radau_kernel as rkm
    from crank_slider.dynamics import Forcing, PlantODE
    from crank_slider.gas import WiebeDieselPressure

    ode = PlantODE(plant, Forcing(WiebeDieselPressure.for_engine(plant.params),
                                  plant.params.crankcase_pressure, 0.0, True))
    rk = rkm.RadauKernel(ode)
    k = rkm.kernels()
    q, v = plant.assemble(1.0, W)
    y = np.concatenate([q, v, np.zeros(9)])
    dy, st = np.empty(rk.n), np.zeros(rkm.NST)
    k["_jac"](*rk._args[:3], rk.nj, y, rk.J, rk.Aq, rk.Av, st)
    with threadpool_limits(limits=1, user_api="blas"):
        rhs = _best_us(lambda: k["rhs_into"](*rk._args, 0.0, y, dy, st), 1000, 5)
        lu = _best_us(lambda: k["_factor"](rk.nj, 2e-5, rk.Aq, rk.Av, rk.LUr, rk.pivr, rk.LUc,
                                           rk.pivc, st), 100, 5)
    loop = split["compiled_radau_cpu_s"]
    rhs_s = split["nfev"] * rhs[1] * 1e-6
    lu_s = split["nlu"] / 2 * lu[1] * 1e-6
    out = {"rhs_us": rhs, "lu_pair_us": lu, "rhs_cpu_s_est": rhs_s, "lu_cpu_s_est": lu_s,
           "loop_cpu_s": loop, "rhs_share_of_loop": rhs_s / loop, "lu_share_of_loop": lu_s / loop,
           "lu_share_of_run": lu_s / split["cpu_s"]}
    log(f"compiled loop (cpu): rhs {rhs[1]:.1f} us x {split['nfev']} = {rhs_s:.3f} s "
        f"({100 * rhs_s / loop:.0f} % of the loop's {loop:.3f} s), LU pair {lu[1]:.0f} us x "
        f"{split['nlu'] // 2} = {lu_s:.3f} s ({100 * lu_s / split['cpu_s']:.1f} % of the run)")
    return out


def full_plant(repeats: int = 3, log=print) -> dict:
    """The full lumped plant's default at 1432 rpm (issue 12's target case) and what
    each of its speed-ups buys, as ratios measured in this process.

    - ``default``: ``simulate(plant, (0, T), theta_dot0=150)``, best of
      ``repeats`` (wall and CPU real-time factors, counts): the compiled Radau
      loop (:class:`~crank_slider.integrators.CompiledRadau`) on the compiled
      right-hand side, Jacobian and signals of :mod:`crank_slider.full_kernel`.
    - ``previous signals and projection``: the default with the output signals on
      the previous kernel path (``FullKernel.signals(..., dense=True)``) and the
      step projection through ``PlantODE.project_if_off`` (Python, Pinocchio)
      instead of the compiled ``FullKernel.project``: what those two bought.
    - ``scipy Radau``: the same with ``SolveIvp("Radau", project_tol=3e-10)``,
      the default before CompiledRadau (scipy's Radau through LAPACK calling the
      compiled right-hand side from Python).
    - ``pinocchio path``: the same run with the kernel disabled (Pinocchio's
      ``constraintDynamics`` per right-hand side and per sample, the KKT
      inverse for the Jacobian; CompiledRadau falls back to scipy's Radau): the
      code before full_kernel.
    - ``integrator before``: the default with scipy's Radau as it ships
      (``lapack=False``), no step carried across chunks, 15-degree chunks.
    - ``split``: one default run with the time inside the compiled Radau loop,
      the step projections and the signals summed; the rest is simulate's
      Python; ``split scipy Radau`` the same for the scipy path (right-hand sides
      and Jacobians called from Python, the rest Radau's and simulate's Python).
    - ``compiled loop``: the right-hand sides of one default run timed alone in a
      bare loop (its nfev calls at a mid-cycle state) and its LU pairs (nlu / 2
      calls of the kernel's factorisation, timed alone), as shares of the run.
    - ``rhs``, ``jacobian``, ``signals``: one call at a mid-cycle state (per
      sample for the signals), kernel against Pinocchio's path (wall, CPU us).
    - ``default, consecutive``: the default alone, ``repeats`` runs one after
      another after one warm-up run, best of them: issue 12's measurement as a
      study repeats it. The interleaved ``default`` row above runs after the other
      configurations have evicted its data from the caches and is slower by the
      refill (0.578 against 0.533 s seen, idle machine).
    """
    import numpy as np
    from threadpoolctl import threadpool_limits

    from crank_slider.dynamics import Forcing, PlantODE
    from crank_slider.gas import WiebeDieselPressure
    from crank_slider.simulate import _resolve_gas, _signals

    plant = CrankSlider(EngineParameters(), elastic=True)
    simulate(plant, (0.0, 1e-4), theta_dot0=W)  # warm: gas trace, numba kernels
    with _without_full_kernel():
        simulate(plant, (0.0, 1e-4), theta_dot0=W)
    out = {"machine": machine_info(), "T_s": T, "theta_dot0": W}
    before = SolveIvp("Radau", carry_step=False, lapack=False)
    scipy_radau = SolveIvp("Radau", project_tol=plant.default_step_projection_tol)
    simulate(plant, (0.0, 1e-4), theta_dot0=W, method=scipy_radau)
    rows = {"default": [], "previous signals and projection": [], "scipy Radau": [],
            "pinocchio path": [], "integrator before": []}
    for _ in range(repeats):  # interleaved: all see the same machine load
        rows["default"].append(_run(plant, 1))
        with _previous_signals_and_projection():
            rows["previous signals and projection"].append(_run(plant, 1))
        rows["scipy Radau"].append(_run(plant, 1, method=scipy_radau))
        with _without_full_kernel():
            rows["pinocchio path"].append(_run(plant, 1))
        rows["integrator before"].append(_run(plant, 1, method=before, project_every_deg=15.0))
    for key, rs in rows.items():
        best = min(rs, key=lambda r: r["wall_best_s"])
        best = dict(best, walls=[r["wall_best_s"] for r in rs],
                    cpus=[r["cpu_of_best_s"] for r in rs],
                    real_time_factor_cpu=T / min(r["cpu_of_best_s"] for r in rs))
        out[key] = best
        log(f"full plant, {key}: wall {best['wall_best_s']:.3f} s (cpu "
            f"{best['cpu_of_best_s']:.3f} s), real-time factor {best['real_time_factor']:.4f} "
            f"(cpu-based {best['real_time_factor_cpu']:.4f}), nfev {best['nfev']}, njev "
            f"{best['njev']}, nlu {best['nlu']}, residual "
            f"{best['max_constraint_residual_m']:.2e} m, load {best['loadavg']}")
    _run(plant, 1)  # warm-up after the other configurations
    rs = [_run(plant, 1) for _ in range(repeats)]
    best = min(rs, key=lambda r: r["wall_best_s"])
    out["default, consecutive"] = best = dict(
        best, walls=[r["wall_best_s"] for r in rs], cpus=[r["cpu_of_best_s"] for r in rs],
        real_time_factor_cpu=T / min(r["cpu_of_best_s"] for r in rs))
    log(f"full plant, default, consecutive runs: walls "
        f"{', '.join(f'{w:.3f}' for w in best['walls'])} s, best {best['wall_best_s']:.3f} s "
        f"(cpu {best['cpu_of_best_s']:.3f} s), real-time factor "
        f"{best['real_time_factor']:.4f} (cpu-based {best['real_time_factor_cpu']:.4f})")
    out["speed-up of the compact signals and compiled projection (wall, cpu)"] = (
        out["previous signals and projection"]["wall_best_s"] / out["default"]["wall_best_s"],
        min(out["previous signals and projection"]["cpus"]) / min(out["default"]["cpus"]))
    out["speed-up of full_kernel (cpu)"] = (min(out["pinocchio path"]["cpus"])
                                            / min(out["scipy Radau"]["cpus"]))
    out["speed-up of CompiledRadau over scipy's Radau (cpu)"] = (
        min(out["scipy Radau"]["cpus"]) / min(out["default"]["cpus"]))
    log("CompiledRadau / scipy Radau speed (cpu): "
        f"{min(out['scipy Radau']['cpus']) / min(out['default']['cpus']):.2f} x")
    out["speed-up of the integrator settings (cpu)"] = (
        min(out["integrator before"]["cpus"]) / min(out["default"]["cpus"]))
    out["split"] = sp = _split_run(plant)
    with _previous_signals_and_projection():
        out["split previous signals and projection"] = sp0 = _split_run(plant)
    log(f"split of one run with the previous signals and projection (cpu s): total "
        f"{sp0['cpu_s']:.3f}, compiled Radau loop {sp0['compiled_radau_cpu_s']:.3f}, step "
        f"projections {sp0['projection_cpu_s']:.3f}, signals {sp0['signals_cpu_s']:.3f}")
    log(f"split of one default run (cpu s): total {sp['cpu_s']:.3f}, compiled Radau loop "
        f"{sp['compiled_radau_cpu_s']:.3f} ({sp['nfev']} rhs, {sp['njev']} jac, {sp['nlu']} "
        f"LU), step projections {sp['projection_cpu_s']:.3f}, signals "
        f"{sp['signals_cpu_s']:.3f}, simulate Python "
        f"{sp['radau_and_simulate_python_cpu_s']:.3f}")
    out["split scipy Radau"] = sp2 = _split_run(plant, method=scipy_radau)
    log(f"split of one scipy-Radau run (cpu s): total {sp2['cpu_s']:.3f}, rhs "
        f"{sp2['rhs_cpu_s']:.3f} ({sp2['nfev']}), jac {sp2['jac_cpu_s']:.3f} ({sp2['njev']}), "
        f"signals {sp2['signals_cpu_s']:.3f}, Radau + simulate Python "
        f"{sp2['radau_and_simulate_python_cpu_s']:.3f} ({100 * sp2['radau_share_cpu']:.0f} %)")
    out["compiled loop"] = _compiled_loop_parts(plant, sp, log)
    res = simulate(plant, (0.0, T), theta_dot0=W)
    forcing = Forcing(WiebeDieselPressure.for_engine(plant.params),
                      plant.params.crankcase_pressure, 0.0, True)
    ode = PlantODE(plant, forcing)
    ode_pin = PlantODE(plant, forcing, use_full_kernel=False)
    i = res.t.size // 2
    y = np.concatenate([res.q[i], res.v[i], np.zeros(ode.nw)])
    gas = _resolve_gas(plant, "default")
    sig_args = (plant, res.t, res.q, res.v, gas, plant.params.crankcase_pressure, None, 0.0,
                True)
    with threadpool_limits(limits=1, user_api="blas"):
        rhs_now = _best_us(lambda: ode(0.0, y), 1000, 5)
        rhs_pin = _best_us(lambda: ode_pin(0.0, y), 300)
        jac_now = _best_us(lambda: ode.jac(0.0, y), 30)
        jac_pin = _best_us(lambda: ode_pin.jac(0.0, y), 30)
        n = res.t.size
        sig_now = _best_us(lambda: _signals(*sig_args), 1, repeats)
        with _previous_signals_and_projection():
            sig_dense = _best_us(lambda: _signals(*sig_args), 1, repeats)
        sig_pin = _best_us(lambda: _signals(*sig_args, kernel=False), 1, repeats)
    out["rhs_us"] = {"full_kernel": rhs_now, "pinocchio path": rhs_pin,
                     "ratio (cpu)": rhs_pin[1] / rhs_now[1]}
    out["jacobian_us"] = {"full_kernel": jac_now, "pinocchio kkt inverse": jac_pin,
                          "ratio (cpu)": jac_pin[1] / jac_now[1]}
    out["signals_us_per_sample"] = {"full_kernel": [x / n for x in sig_now],
                                    "previous kernel path (dense)": [x / n for x in sig_dense],
                                    "pinocchio path": [x / n for x in sig_pin],
                                    "ratio (cpu)": sig_pin[1] / sig_now[1]}
    out["signals_samples"] = int(n)
    log(f"one call (wall, cpu us): rhs {rhs_now[0]:.1f}, {rhs_now[1]:.1f} against "
        f"{rhs_pin[0]:.1f}, {rhs_pin[1]:.1f} (cpu ratio {out['rhs_us']['ratio (cpu)']:.2f}); "
        f"jac {jac_now[0]:.0f}, {jac_now[1]:.0f} against {jac_pin[0]:.0f}, {jac_pin[1]:.0f}; "
        f"signals per sample {sig_now[0] / n:.1f}, {sig_now[1] / n:.1f} against the previous "
        f"kernel path's {sig_dense[0] / n:.1f}, {sig_dense[1] / n:.1f} and "
        f"{sig_pin[0] / n:.1f}, {sig_pin[1] / n:.1f} ({n} samples)")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-old", action="store_true")
    ap.add_argument("--anatomy-only", action="store_true")
    ap.add_argument("--full-only", action="store_true",
                    help="only the full lumped plant (full_plant); writes realtime_full.json")
    ap.add_argument("--reduced-only", action="store_true",
                    help="only the reduced plant's compiled default (reduced_compiled); "
                         "writes realtime_reduced.json")
    ap.add_argument("--form", choices=("exact", "floating", "both"), default="floating",
                    help="--reduced-only: the reduced plant's right-hand side "
                         "(ModalReduction.form; 'floating' is what the default "
                         "reduction='modal' runs since issue 12's seventh round); 'both' "
                         "measures exact and floating interleaved in one process")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    if a.full_only:
        res = full_plant(a.repeats)
        out = a.out or str(Path(__file__).with_name("realtime_full.json"))
    elif a.reduced_only:
        res = {"machine": machine_info(), "T_s": T, "theta_dot0": W,
               **reduced_compiled(a.repeats, forms=("exact", "floating") if a.form == "both"
                                  else (a.form,))}
        out = a.out or str(Path(__file__).with_name("realtime_reduced.json"))
    else:
        res = main(a.repeats, a.skip_old, anatomy_only=a.anatomy_only)
        out = a.out or str(Path(__file__).with_name("realtime.json"))
    Path(out).write_text(json.dumps(res, indent=1, default=str))
