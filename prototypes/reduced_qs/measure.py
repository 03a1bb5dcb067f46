"""Accuracy of the quasi-static prototype against the full plant and the dynamic reduced plant.

Usage: python prototypes/reduced_qs/measure.py W [step_deg ...]  (W in rad/s)."""
import math
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from qs import QSRK4  # noqa: E402

from crank_slider import CrankSlider, EngineParameters, simulate  # noqa: E402

W = float(sys.argv[1]) if len(sys.argv) > 1 else 150.0
STEPS = [float(x) for x in sys.argv[2:]] or [1.0]
QS = tuple((sys.argv and __import__("os").environ.get("QS", "static_pin_1")).split(","))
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


def report(name, s):
    f, rt = refs["full"], refs["red_tight"]
    assert np.allclose(s["t"], f["t"])
    print(f"{name:28s} vs full RMS: twist {rms_rel(s['twist'], f['twist']):.2e} "
          + " ".join(f"{k} {rms_rel(s[k], f[k]):.2e}" for k in ("q1", "q2", "q3"))
          + " | vs red tight max/amp: "
          + " ".join(f"{k} {maxrel(s[k], rt[k]):.2e}" for k in ("q1", "q2", "q3", "q4"))
          + f" | res {s['res']:.2e}", flush=True)
    return s


report("reduced default", refs["red"])
report("reduced DOP853 1e-10", refs["red_tight"])
out = {}
for st in STEPS:
    h = math.radians(st) / W
    import os
    m = QSRK4(h, qs_names=QS, iterations=int(os.environ.get("ITER", "1")),
              kinematics=bool(int(os.environ.get("KIN", "0"))),
              project=bool(int(os.environ.get("PROJ", "0"))),
              scheme=os.environ.get("SCHEME", "RK4"),
              reevaluate=bool(int(os.environ.get("REEVAL", "1"))))
    t0 = time.perf_counter()
    r = simulate(red, (0, T), theta_dot0=W, method=m, max_nfev=None, max_wall_time=None)
    wall = time.perf_counter() - t0
    print(r.success, r.message, r.stats["nfev"], f"{wall:.2f}s")
    label = (f"QS {QS} kin {m.kinematics} it {m.iterations} proj {m.project} {m.scheme} "
             f"reeval {m.reevaluate} {st} deg")
    out[st] = report(label, sig(r))
if len(STEPS) > 1:
    tight = out[min(STEPS)]
    for st in STEPS:
        print(f"QS {st} deg vs QS {min(STEPS)} deg max/amp: " + " ".join(
            f"{k} {maxrel(out[st][k], tight[k]):.2e}" for k in ("q1", "q2", "q3", "q4")))
