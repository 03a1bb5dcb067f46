"""Speed of ``observer.estimate`` on bench records: the real-time factor per method.

Issue 10's target: ``observer.estimate`` at 1 degree per row, P-omega
included, at least 20 times faster than real time at 1432 rpm.

The record: the *rigid* plant from 1432 rpm (150 rad/s) under 12 N m, firing,
``--cycles`` engine cycles, recorded on the edges of 3600-line discs in
quadrature at 1 deg per row with 80 MHz edge timing (the realistic bench).
The estimate's cost does not depend on how the record was made (rows, not
plant fidelity, set it), and the rigid plant keeps the benchmark quick.

Timed per method, best of ``--repeat`` runs after one warm-up run (which
builds and caches the engine's nominal model and P-omega tables and compiles
the kernels; that one-time cost per engine is reported separately):
the whole ``estimate`` call (both passes of ``kalman``: the noise estimate
and the final run; gain design; P-omega; cycles; health checks).
real-time factor = the record's duration / wall time; the ratio to the
continuous observer (``smo-continuous``, the baseline in the same process)
is printed too.

Run as ``python benchmarks/bench_estimate.py [--cycles N] [--repeat N] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from crank_slider import CrankSlider, EngineParameters  # noqa: E402
from crank_slider.acquisition import AcquisitionSettings, simulate_bench  # noqa: E402
from observer.pipeline import estimate  # noqa: E402

METHODS = ("kalman", "smo", "smo-continuous", "raw", "modal")
# N m: about what holds 1432 rpm over the record (31 N m, case 2's, stalls
# the engine within 20 cycles)
LOAD = 12.0


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    params = EngineParameters.default()
    plant = CrankSlider(params, elastic=False)
    rec, _, _ = simulate_bench(params, rpm=150.0 * 30 / math.pi, load=LOAD,
                               cycles=args.cycles, settings=AcquisitionSettings.realistic(1.0),
                               plant=plant)
    duration = float(rec.t[-1] - rec.t[0])
    t0 = time.perf_counter()
    estimate(rec, params, method="kalman", nominal_factor=0.8)
    first = time.perf_counter() - t0
    out = {"rows": len(rec), "record_s": duration, "cycles": args.cycles,
           "first_call_s": first, "methods": {}}
    print(f"record: {len(rec)} rows over {duration:.3f} s ({args.cycles} cycles, 1 deg/row, "
          f"1432 rpm); first call (models, compilation) {first:.1f} s")
    for m in METHODS:
        estimate(rec, params, method=m, nominal_factor=0.8)  # warm-up
        best = math.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            estimate(rec, params, method=m, nominal_factor=0.8)
            best = min(best, time.perf_counter() - t0)
        out["methods"][m] = {"wall_s": best, "us_per_row": 1e6 * best / len(rec),
                             "real_time_factor": duration / best}
    base = out["methods"]["smo-continuous"]["wall_s"]
    print(f"{'method':16s} {'us/row':>8s} {'x real time':>12s} {'vs smo-continuous':>18s}")
    for m, r in out["methods"].items():
        print(f"{m:16s} {r['us_per_row']:8.2f} {r['real_time_factor']:12.1f} "
              f"{base / r['wall_s']:17.2f}x")
    target = out["methods"]["kalman"]["real_time_factor"]
    print(f"target: kalman >= 20 x real time at 1 deg/row, 1432 rpm: "
          f"{'met' if target >= 20 else 'MISSED'} ({target:.1f} x)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
