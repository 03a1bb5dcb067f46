"""Which Radau tolerance meets the accuracy criterion of issue 12, and at what cost.

Criterion: the modal coordinates q1..q4 of the elastic plant within 1e-3 of
their amplitude (max |error| / max |reference| over the run) against a tight
reference, for ``simulate``'s defaults otherwise (one firing cycle at 1432
rpm from theta0 = 0, load 31 N m, default start, 1-degree samples). The
reference is DOP853 at rtol 1e-10 from the same initial state (explicit, no
numerical damping). Each candidate's right-hand sides, Jacobians and CPU time
are recorded (CPU time: the machine is shared; wall times are in
bench_elastic's real-time factor).

Usage: ``python benchmarks/bench_tolerance.py [--rtols 1e-6,1e-5,...] [--jacobian modal]``
writes ``benchmarks/tolerance.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.integrators import SolveIvp

W = 150.0
LOAD = 31.0
SIGNALS = ("q1", "q2", "q3", "q4", "y1-theta")


def _sig(r, name):
    return r.y1 - r.theta if name == "y1-theta" else r.signals[name]


def run(rtols, jacobian="modal", span_deg=720.0, start="stiff-static", speed=W,
        log=print) -> dict:
    plant = CrankSlider(EngineParameters.default())
    t_end = math.radians(span_deg) / speed
    kw = dict(theta_dot0=speed, load=LOAD, start=start, max_nfev=None, max_wall_time=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c = time.process_time()
        ref = simulate(plant, (0.0, t_end), method="DOP853", rtol=1e-10, **kw)
        ref_cpu = time.process_time() - c
    log(f"reference DOP853 1e-10: nfev {ref.stats['nfev']}, cpu {ref_cpu:.1f} s")
    rows = []
    for rtol in rtols:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c = time.process_time()
            w0 = time.perf_counter()
            r = simulate(plant, (0.0, t_end), method=SolveIvp("Radau", jacobian=jacobian),
                         rtol=rtol, **kw)
            cpu, wall = time.process_time() - c, time.perf_counter() - w0
        errs = {}
        for s in SIGNALS:
            a, b = _sig(r, s), _sig(ref, s)
            errs[s] = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
        row = {"rtol": rtol, "jacobian": jacobian, "nfev": r.stats["nfev"],
               "njev": r.stats["njev"], "nlu": r.stats["nlu"], "cpu_s": cpu, "wall_s": wall,
               "relative_errors": errs, "worst_q1_q4": max(errs[f"q{i}"] for i in range(1, 5)),
               "theta_dot_max_abs_error": float(np.max(np.abs(r.theta_dot - ref.theta_dot)))}
        rows.append(row)
        log(f"Radau {rtol:g} ({jacobian}): nfev {row['nfev']}, cpu {cpu:.2f} s, "
            f"worst q1..q4 {row['worst_q1_q4']:.2e}, {errs}")
    return {"span_deg": span_deg, "start": start, "theta_dot0": speed,
            "reference": "DOP853 rtol 1e-10",
            "reference_nfev": ref.stats["nfev"], "reference_cpu_s": ref_cpu,
            "amplitudes": {s: float(np.max(np.abs(_sig(ref, s)))) for s in SIGNALS},
            "rows": rows}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--rtols", default="1e-6,1e-5,1e-4,3e-4,1e-3")
    ap.add_argument("--jacobian", default="modal")
    ap.add_argument("--span-deg", type=float, default=720.0)
    ap.add_argument("--start", default="stiff-static")
    ap.add_argument("--speed", type=float, default=W, help="initial speed, rad/s")
    ap.add_argument("--out", default=str(Path(__file__).with_name("tolerance.json")))
    a = ap.parse_args()
    res = run([float(x) for x in a.rtols.split(",")], a.jacobian, a.span_deg, a.start,
              a.speed)
    Path(a.out).write_text(json.dumps(res, indent=1))
