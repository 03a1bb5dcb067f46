"""The Python around the compiled steps of ``simulate``: where it goes, and an A/B check.

Issue 12's reduced-plant line: ``simulate(CrankSlider(EngineParameters(), elastic=True,
reduction="modal"), (0, T), theta_dot0=150)`` with its defaults (outputs every degree,
default start), one firing cycle at 1432 rpm (T = 0.0838 s), in <= 0.084 s of wall time.
This script times, for that run, the same at 700 rpm, the full lumped plant (CompiledRadau)
and the rigid plant (CompiledDOP853) at 1432 rpm:

``whole``
    The whole call (plant built before), best of ``--repeats`` runs: wall and CPU
    (``time.process_time``: the machine is shared; wall above CPU means descheduling).
``phases``
    Each phase's own time (a wrapped function's time less that of the wrapped
    functions it calls, so the phases add up to the call), summed over one call: the
    compiled kernels (the steps, the signals, the dense output), the start
    (``initial_deflection``), the plant's projections, the kernels' construction,
    each integrator's Python around its kernels and ``simulate``'s own lines, split
    at the start of the chunk loop (``PlantODE.start``) and at its end
    (``run_info``). Best run of ``--repeats`` (smallest total), and each phase's
    smallest time over the runs. The wrappers cost ~1 us a call (their count is given).
``blas``
    One ``threadpoolctl`` limit entered and left (what ``simulate``'s decorator costs).
``profile``
    cProfile of one call of ``--profile CASE``: the top functions by own time.

A/B across commits: ``--save-ref FILE`` writes every case's outputs (t, q, v, signals,
events, stats but the wall time) and a few extra runs (events, sensor outputs, a Python
fallback chunk) to an ``.npz``; ``--check-ref FILE`` reruns them and asserts that each
array is identical to the bit (``np.array_equal``, NaN equal to NaN) and the stats equal.

Usage: ``python benchmarks/bench_overhead.py [--repeats 5] [--cases reduced_1432,...]
[--save-ref F | --check-ref F] [--profile reduced_1432] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import pstats
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from crank_slider import CrankSlider, EngineParameters, simulate

RPM = 2 * math.pi / 60
CASES = {  # name: (plant kind, crank speed rad/s); one engine cycle (720 deg) each
    "reduced_1432": ("reduced", 150.0),
    "reduced_700": ("reduced", 700 * RPM),
    "full_1432": ("full", 150.0),
    "rigid_1432": ("rigid", 150.0),
}


def cycle(w: float) -> float:
    """One engine cycle (4 pi rad) at w rad/s, in s."""
    return 4 * math.pi / w


_PLANTS: dict[str, CrankSlider] = {}


def plant_of(kind: str) -> CrankSlider:
    if kind not in _PLANTS:
        p = EngineParameters()
        _PLANTS[kind] = {"reduced": lambda: CrankSlider(p, elastic=True, reduction="modal"),
                         "full": lambda: CrankSlider(p, elastic=True),
                         "rigid": lambda: CrankSlider(p, elastic=False)}[kind]()
    return _PLANTS[kind]


def run_case(name: str, **kw):
    kind, w = CASES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate(plant_of(kind), (0.0, cycle(w)), theta_dot0=w, **kw)


# ----------------------------------------------------------------------------- phases
class PhaseTimer:
    """Own time of wrapped functions (less their wrapped callees), and ``simulate``'s
    own lines split by markers, for the calls made while installed."""

    def __init__(self) -> None:
        self.own = defaultdict(float)
        self.own_cpu = defaultdict(float)
        self.calls = defaultdict(int)
        self._stack: list[float] = []
        self._undo: list = []
        self.segment = "simulate: validation, set-up (before PlantODE)"
        self._mark = None

    # the time no wrapped function holds goes to the current segment of simulate's body
    def _flush(self, now: float, cnow: float) -> None:
        if self._mark is not None and not self._stack:
            self.own[self.segment] += now - self._mark[0]
            self.own_cpu[self.segment] += cnow - self._mark[1]
        self._mark = (now, cnow)

    def begin(self) -> None:
        self._mark = (time.perf_counter(), time.process_time())

    def end(self) -> None:
        self._flush(time.perf_counter(), time.process_time())
        self._mark = None

    def wrap(self, fn, label: str, segment: str | None = None):
        timer = self
        clock, cpu = time.perf_counter, time.process_time

        def wrapper(*a, **k):
            t0, c0 = clock(), cpu()
            if not timer._stack:
                timer._flush(t0, c0)
                if segment is not None:
                    timer.segment = segment
            timer._stack.append([0.0, 0.0])
            try:
                return fn(*a, **k)
            finally:
                t1, c1 = clock(), cpu()
                dt, dc = t1 - t0, c1 - c0
                child = timer._stack.pop()
                timer.own[label] += dt - child[0]
                timer.own_cpu[label] += dc - child[1]
                timer.calls[label] += 1
                if timer._stack:
                    timer._stack[-1][0] += dt
                    timer._stack[-1][1] += dc
                else:
                    timer._mark = (t1, c1)

        wrapper.__wrapped__ = fn
        return wrapper

    def patch(self, owner, attr: str, label: str, segment: str | None = None) -> None:
        if isinstance(owner, dict):
            old = owner[attr]
            owner[attr] = self.wrap(old, label, segment)
            self._undo.append(lambda: owner.__setitem__(attr, old))
            return
        old = owner.__dict__[attr] if isinstance(owner, type) else getattr(owner, attr)
        if isinstance(old, property):
            new = property(self.wrap(old.fget, label, segment))
        elif isinstance(old, staticmethod):
            new = staticmethod(self.wrap(old.__func__, label, segment))
        else:
            new = self.wrap(old, label, segment)
        setattr(owner, attr, new)
        self._undo.append(lambda: setattr(owner, attr, old))

    def restore(self) -> None:
        for undo in reversed(self._undo):
            undo()
        self._undo.clear()


def install(timer: PhaseTimer) -> None:
    import crank_slider._compiled_dense as cd
    import crank_slider.dop853_kernel as dk
    import crank_slider.dynamics as dyn
    import crank_slider.full_kernel as fkm
    import crank_slider.integrators as ig
    import crank_slider.radau_kernel as rdk
    import crank_slider.reduced_kernel as rkm
    from crank_slider.plant import CrankSlider as CS

    sm = sys.modules["crank_slider.simulate"]  # the package's simulate is the function

    loop = "simulate: chunk loop (own lines)"
    after = "simulate: result assembly (own lines)"
    mid = "simulate: set-up after PlantODE (atol, t_eval, bounds, events)"
    timer.patch(sm, "PlantODE", "PlantODE() (forcing, kernels' warm call)", segment=mid)
    timer.patch(sm, "as_integrator", "as_integrator")
    timer.patch(sm, "_resolve_gas", "_resolve_gas")
    timer.patch(sm, "_signals", "_signals (Python signals)")
    timer.patch(sm, "_sensor_signals", "_sensor_signals")
    timer.patch(sm, "SimulationResult", "SimulationResult()")
    timer.patch(sm, "initial_deflection", "start: initial_deflection (own)")
    timer.patch(dyn, "coupled_modes", "start: coupled_modes")
    timer.patch(dyn, "_independent_frame", "start: _independent_frame")
    timer.patch(dyn, "_newton_deflection", "start: _newton_deflection (own)")
    timer.patch(dyn.PlantODE, "evaluate", "PlantODE.evaluate (Python rhs)")
    timer.patch(dyn.PlantODE, "start", "simulate: chunk loop (own lines)", segment=loop)
    timer.patch(dyn.PlantODE, "crank_angle", "PlantODE.crank_angle/speed")
    timer.patch(dyn.PlantODE, "crank_speed", "PlantODE.crank_angle/speed")
    timer.patch(CS, "default_integrator", "plant.default_integrator")
    timer.patch(CS, "initial_state", "plant.initial_state")
    timer.patch(CS, "project_position", "plant.project_position (own)")
    timer.patch(CS, "project_velocity", "plant.project_velocity (own)")
    timer.patch(CS, "crank_projection", "plant.crank_projection")
    timer.patch(rkm, "project", "reduced_kernel.project (compiled projection)")
    for cls in (ig.CompiledRK4, ig.CompiledRadau, ig.CompiledDOP853):
        n = cls.__name__
        timer.patch(cls, "integrate", f"{n}.integrate (own)")
        if "signals" in cls.__dict__:
            timer.patch(cls, "signals", f"{n}.signals (own)")
        if "run_info" in cls.__dict__:
            timer.patch(cls, "run_info", "run_info", segment=after)
    timer.patch(ig._CompiledKernelCache, "run_info", "run_info", segment=after)
    timer.patch(ig._CompiledKernelCache, "kernel", "integrator.kernel (own)")
    timer.patch(ig.CompiledRadau, "kernel", "integrator.kernel (own)")
    timer.patch(ig._StepEvents, "__init__", "events: _StepEvents (own)")
    timer.patch(ig._StepEvents, "on_batch", "events: _StepEvents (own)")
    timer.patch(ig, "_event_values", "events: _event_values")
    timer.patch(ig, "_event_hit", "events: _event_hit (Brent)")
    timer.patch(ig, "_rk4_step_count", "RK4: step count / step-end indices")
    timer.patch(ig, "_step_end_indices", "RK4: step count / step-end indices")
    timer.patch(rkm.ReducedKernel, "__init__", "ReducedKernel() (own)")
    timer.patch(rkm, "tree_arrays", "ReducedKernel: tree_arrays")
    timer.patch(rkm, "_compiled_forcing", "compiled forcing (pack)")
    timer.patch(rkm.ReducedKernel, "to_reduced", "ReducedKernel.to_reduced")
    timer.patch(rkm.ReducedKernel, "steps", "ReducedKernel.steps* (own)")
    timer.patch(rkm.ReducedKernel, "steps_signals", "ReducedKernel.steps* (own)")
    timer.patch(rkm.ReducedKernel, "signal_array", "ReducedKernel.signal_array (own)")
    timer.patch(rkm.ReducedKernel, "dense", "dense output: make")
    timer.patch(rkm.CompiledHermite, "__call__", "dense output: evaluate (own)")
    rk = rkm.kernels()
    timer.patch(rk, "rk4_steps", "COMPILED rk4 steps")
    timer.patch(rk, "rk4_steps_signals", "COMPILED rk4 steps")
    timer.patch(rk, "signals_at", "COMPILED signals")
    timer.patch(rk, "hermite_eval", "COMPILED dense output")
    timer.patch(rdk.RadauKernel, "__init__", "RadauKernel() (own)")
    timer.patch(rdk.RadauKernel, "run", "RadauKernel.run (own)")
    timer.patch(rdk.RadauKernel, "dense", "dense output: make")
    rd = rdk.kernels()
    timer.patch(rd, "radau_run", "COMPILED radau steps")
    timer.patch(rd, "dense_eval", "COMPILED dense output")
    timer.patch(rd, "rhs_into", "COMPILED radau steps")
    timer.patch(fkm.FullKernel, "project", "COMPILED full projection")
    timer.patch(fkm.FullKernel, "signals", "COMPILED signals")
    timer.patch(fkm.FullKernel, "copy", "FullKernel.copy")
    timer.patch(fkm, "full_kernel", "full_kernel(plant)")
    timer.patch(dk.RigidKernel, "__init__", "RigidKernel() (own)")
    timer.patch(dk.RigidKernel, "run", "RigidKernel.run (own)")
    timer.patch(dk.RigidKernel, "signals", "COMPILED signals")
    timer.patch(dk.RigidKernel, "dense", "dense output: make")
    dd = dk.kernels()
    timer.patch(dd, "dop853_run", "COMPILED dop853 steps")
    timer.patch(dd, "dense_eval", "COMPILED dense output")
    timer.patch(cd._CompiledDense, "__call__", "dense output: evaluate (own)")


def phases(name: str, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        timer = PhaseTimer()
        install(timer)
        try:
            c0, w0 = time.process_time(), time.perf_counter()
            timer.begin()
            run_case(name)
            timer.end()
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        finally:
            timer.restore()
        runs.append({"wall_s": wall, "cpu_s": cpu, "own_s": dict(timer.own),
                     "own_cpu_s": dict(timer.own_cpu), "calls": dict(timer.calls)})
    best = min(runs, key=lambda r: r["wall_s"])
    labels = sorted({k for r in runs for k in r["own_s"]})
    mins = {k: min(r["own_s"].get(k, 0.0) for r in runs) for k in labels}
    mins_cpu = {k: min(r["own_cpu_s"].get(k, 0.0) for r in runs) for k in labels}
    return {"best": best, "min_over_runs_s": mins, "min_cpu_over_runs_s": mins_cpu,
            "walls": [r["wall_s"] for r in runs]}


def print_phases(name: str, ph: dict, log=print) -> None:
    b = ph["best"]
    tot = sum(b["own_s"].values())
    tot_cpu = sum(b["own_cpu_s"].values())
    log(f"\n{name}: instrumented call {b['wall_s'] * 1e3:.1f} ms wall, {b['cpu_s'] * 1e3:.1f} "
        f"ms CPU (phases add to {tot * 1e3:.1f} / {tot_cpu * 1e3:.1f} ms)")
    log(f"  {'phase (best run: wall, CPU; min over runs: wall, CPU)':<58} {'ms':>7} {'cpu':>7} "
        f"{'min':>7} {'mincpu':>7} {'%':>5} {'calls':>5}")
    compiled = compiled_cpu = 0.0
    for k, v in sorted(b["own_s"].items(), key=lambda kv: -kv[1]):
        c = b["own_cpu_s"][k]
        if k.startswith("COMPILED"):
            compiled += v
            compiled_cpu += c
        log(f"  {k:<58} {v * 1e3:7.2f} {c * 1e3:7.2f} {ph['min_over_runs_s'][k] * 1e3:7.2f} "
            f"{ph['min_cpu_over_runs_s'][k] * 1e3:7.2f} {100 * v / tot:5.1f} "
            f"{b['calls'].get(k, 0):5d}")
    log(f"  compiled kernels {compiled * 1e3:.1f} ms (CPU {compiled_cpu * 1e3:.1f}), the rest "
        f"(Python) {(tot - compiled) * 1e3:.1f} ms (CPU {(tot_cpu - compiled_cpu) * 1e3:.1f})")


# ----------------------------------------------------------------------------- whole call
def whole(name: str, repeats: int) -> dict:
    walls, cpus = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        res = run_case(name)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    T = cycle(CASES[name][1])
    k = int(np.argmin(walls))
    return {"wall_best_s": walls[k], "cpu_of_best_s": cpus[k], "cpu_best_s": min(cpus),
            "walls": walls, "cpus": cpus, "real_time_factor": T / walls[k],
            "real_time_factor_cpu": T / min(cpus), "status": res.status,
            "nfev": res.stats["nfev"], "samples": int(res.t.size)}


def blas_limit_us(number: int = 200) -> float:
    ctl = sys.modules["crank_slider.simulate"]._blas_controller()
    best = math.inf
    for _ in range(5):
        w0 = time.perf_counter()
        for _ in range(number):
            with ctl.limit(limits=1, user_api="blas"):
                pass
        best = min(best, (time.perf_counter() - w0) / number * 1e6)
    return best


def profile(name: str, top: int = 25, log=print) -> None:
    run_case(name)
    prof = cProfile.Profile()
    prof.enable()
    run_case(name)
    prof.disable()
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(top)
    log(s.getvalue())


# ----------------------------------------------------------------------------- A/B reference
def _ref_runs():
    """(key, thunk) of every run the A/B check compares."""
    from crank_slider.events import crank_angle_event, engine_cycles_event

    def events_run():
        p = plant_of("reduced")
        evs = [crank_angle_event(p, math.radians(100.0), terminal=False),
               engine_cycles_event(p, 1, theta0=0.0)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # past the cycle's end: the cycle event stops it
            return simulate(p, (0.0, 1.2 * cycle(150.0)), theta_dot0=150.0, events=evs)

    def full_events_run():
        p = plant_of("full")
        evs = [crank_angle_event(p, math.radians(100.0), terminal=False),
               crank_angle_event(p, math.radians(200.0), terminal=True)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return simulate(p, (0.0, cycle(150.0) / 2), theta_dot0=150.0, events=evs)

    def fallback_run():
        p = plant_of("reduced")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # a Python load function: the forcing does not compile, FixedStepRK4 runs
            return simulate(p, (0.0, cycle(150.0) / 48), theta_dot0=150.0,
                            load=lambda t: 10.0)

    def teval_run():
        p = plant_of("reduced")
        te = np.linspace(0.0, cycle(150.0) / 4, 37)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return simulate(p, (0.0, cycle(150.0) / 4), theta_dot0=150.0, t_eval=te,
                            load=20.0)

    runs = [(name, (lambda name=name: run_case(name))) for name in CASES]
    runs += [("reduced_1432_sensors", lambda: run_case("reduced_1432", outputs="sensors")),
             ("reduced_1432_events", events_run), ("full_events", full_events_run),
             ("reduced_fallback", fallback_run), ("reduced_teval", teval_run),
             ("rigid_sensors", lambda: run_case("rigid_1432", outputs="sensors"))]
    return runs


def _flatten(key: str, res) -> dict:
    out = {f"{key}|t": res.t, f"{key}|q": res.q, f"{key}|v": res.v}
    out.update({f"{key}|s|{k}": v for k, v in res.signals.items()})
    out.update({f"{key}|te|{i}": v for i, v in enumerate(res.t_events)})
    out.update({f"{key}|ye|{i}": v for i, v in enumerate(res.y_events)})
    stats = {k: v for k, v in res.stats.items() if k != "wall_time"}
    out[f"{key}|stats"] = np.array(json.dumps({"stats": stats, "status": res.status,
                                               "message": res.message, "meta": res.meta},
                                              sort_keys=True, default=str))
    return out


def save_ref(path: str, log=print) -> None:
    arrays = {}
    for key, thunk in _ref_runs():
        arrays.update(_flatten(key, thunk()))
        log(f"ref {key}: done")
    np.savez(path, **arrays)
    log(f"saved {len(arrays)} arrays to {path}")


def check_ref(path: str, log=print) -> bool:
    ref = np.load(path)
    ok = True
    seen = set()
    for key, thunk in _ref_runs():
        new = _flatten(key, thunk())
        ok_before, ok = ok, True
        for k, val in new.items():
            seen.add(k)
            if k not in ref.files:
                log(f"DIFF {k}: not in the reference")
                ok = False
                continue
            old = ref[k]
            if k.endswith("|stats"):
                a, b = json.loads(str(old)), json.loads(str(val))
                if a != b:
                    log(f"DIFF {k}:\n  old {a}\n  new {b}")
                    ok = False
            elif not (old.shape == val.shape and old.dtype == val.dtype
                      and np.array_equal(old, val, equal_nan=True)):
                diff = (np.max(np.abs(old - val)) if old.shape == val.shape else "shape")
                log(f"DIFF {k}: {old.shape} vs {val.shape}, max |diff| {diff}")
                ok = False
        log(f"check {key}: {'identical' if ok else 'DIFFERENT'}")
        ok = ok and ok_before
    missing = [k for k in ref.files if k not in seen]
    if missing:
        log(f"DIFF: reference arrays not produced: {missing}")
        ok = False
    log("A/B: every array identical to the bit, stats equal" if ok else "A/B: DIFFERENCES")
    return ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--save-ref")
    ap.add_argument("--check-ref")
    ap.add_argument("--profile")
    ap.add_argument("--no-phases", action="store_true")
    ap.add_argument("--out")
    a = ap.parse_args()
    if a.save_ref:
        save_ref(a.save_ref)
        return
    if a.check_ref:
        raise SystemExit(0 if check_ref(a.check_ref) else 1)
    if a.profile:
        profile(a.profile)
        return
    out = {"blas_limit_us": blas_limit_us(), "loadavg_start": list(os.getloadavg())}
    print(f"threadpoolctl limit entered and left: {out['blas_limit_us']:.1f} us")
    for name in a.cases.split(","):
        run_case(name)  # warm: numba cache load, plant caches, step
        w = whole(name, a.repeats)
        out[name] = {"whole": w}
        print(f"{name}: whole call best of {a.repeats}: {w['wall_best_s'] * 1e3:.1f} ms wall "
              f"(CPU {w['cpu_of_best_s'] * 1e3:.1f}; best CPU {w['cpu_best_s'] * 1e3:.1f}), "
              f"real-time factor {w['real_time_factor']:.3f} (CPU-based "
              f"{w['real_time_factor_cpu']:.3f}); walls "
              f"{', '.join(f'{x * 1e3:.0f}' for x in w['walls'])} ms")
        if not a.no_phases:
            ph = phases(name, a.repeats)
            out[name]["phases"] = ph
            print_phases(name, ph)
    out["loadavg_end"] = list(os.getloadavg())
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
