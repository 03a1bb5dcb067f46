"""Today's dynamic reduced plant under CompiledRK4 at longer steps: accuracy and time.

Usage: python prototypes/reduced_qs/sweep.py W omega_h [omega_h ...]  (W in rad/s; omega_h
the top coupled mode's omega * step, today's default 2.0, RK4's limit 2.83)."""
import math
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.integrators import CompiledRK4

W = float(sys.argv[1])
OH = [float(x) for x in sys.argv[2:]]
T = 4 * math.pi / W
cache = Path(f"/tmp/qs_refs_{W:.1f}.pkl")
red = CrankSlider(EngineParameters(), elastic=True, reduction="modal")


def sig(r):
    return {k: np.asarray(r.signals[k]) for k in ("q1", "q2", "q3", "q4")} | {
        "twist": np.asarray(r.y1 - r.theta), "t": np.asarray(r.t),
        "res": r.stats.get("max_constraint_residual")}


if cache.exists():
    refs = pickle.loads(cache.read_bytes())
else:
    full = CrankSlider(EngineParameters(), elastic=True)
    refs = {"full": sig(simulate(full, (0, T), theta_dot0=W)),
            "red": sig(simulate(red, (0, T), theta_dot0=W)),
            "red_tight": sig(simulate(red, (0, T), theta_dot0=W, method="DOP853", rtol=1e-10,
                                      max_nfev=None, max_wall_time=None,
                                      project_every_deg=15.0))}
    cache.write_bytes(pickle.dumps(refs))


def rms_rel(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def maxrel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


h0 = red.reduced_step
print(f"W {W}: default step {h0 * 1e6:.1f} us = {math.degrees(h0 * W):.3f} deg (omega h 2.0)")
for oh in OH:
    h = h0 * oh / 2.0
    walls, cpus = [], []
    for _ in range(3):
        c, t0 = time.process_time(), time.perf_counter()
        r = simulate(red, (0, T), theta_dot0=W, method=CompiledRK4(h))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c)
    s = sig(r)
    f, rt = refs["full"], refs["red_tight"]
    print(f"omega h {oh:.2f} ({math.degrees(h * W):.3f} deg, {h * 1e6:.1f} us): ok {r.success} "
          f"nfev {r.stats['nfev']} aligned {r.stats.get('aligned_steps')} "
          f"wall best {min(walls):.3f} s cpu best {min(cpus):.3f} s | vs full RMS twist "
          f"{rms_rel(s['twist'], f['twist']):.2e} "
          + " ".join(f"{k} {rms_rel(s[k], f[k]):.2e}" for k in ("q1", "q2", "q3"))
          + " | vs DOP853 max/amp " + " ".join(f"{k} {maxrel(s[k], rt[k]):.2e}"
                                            for k in ("q1", "q2", "q3", "q4"))
          + f" | res {s['res']:.2e}", flush=True)
