"""Real-time factor of the elastic plant as issue 12 defines it, and what each change bought.

``simulate(plant, (0, T), theta_dot0=w)`` with its defaults (firing gas,
friction, no load, outputs every degree, default start, default integrator),
one engine cycle (720 deg) at 1432 rpm (150 rad/s): real-time factor =
simulated time / wall time, best of three. The same with load 31 N m (the
cases' level), and, once each in the same process for the ratios, the
configuration before issue 12 (zero start, finite-difference Jacobian, rtol
1e-6) and intermediate ones. CPU times are given too: the machine is shared,
and wall time above CPU time means the run was descheduled.

Usage: ``python benchmarks/bench_realtime.py [--repeats 3] [--skip-old]``;
writes ``benchmarks/realtime.json``.
"""

from __future__ import annotations

import argparse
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


def main(repeats: int, skip_old: bool, log=print) -> dict:
    plant = CrankSlider(EngineParameters.default())
    simulate(plant, (0.0, 1e-4), theta_dot0=W)  # warm: gas table, caches
    out = {"machine": machine_info(), "T_s": T, "theta_dot0": W}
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
        log(f"{name}: wall {row['wall_best_s']:.2f} s (cpu {row['cpu_of_best_s']:.2f} s), "
            f"real-time factor {row['real_time_factor']:.4f} (cpu-based "
            f"{row['real_time_factor_cpu']:.4f}), nfev {row['nfev']}, load {row['loadavg']}")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-old", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).with_name("realtime.json")))
    a = ap.parse_args()
    Path(a.out).write_text(json.dumps(main(a.repeats, a.skip_old), indent=1, default=str))
