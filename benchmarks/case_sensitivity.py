"""The paper cases' sensitivity figures of the README ("What make reproduce gives"), re-measured.

Three measurements on the paper's two cases (observer.cases: the elastic
plant from the paper's zero-deflection start, sensors at 100 kHz,
noise-free, the paper's 20 %-low nominal model, the sliding-mode observer
of observer.smo), each eps over the last 720 deg of the run unless stated
(eps_X = RMS(X - T_fa) / RMS(T_fa), T_fa P-omega on the exact rigid motion):

1. the observer's bandwidth: eps_fe of both cases for Luenberger poles at
   -bandwidth x (1.0 .. 1.5), bandwidth 1e4 / 1.5e4 / 2e4 / 2.5e4 / 3e4
   rad/s (``design_gains(bandwidth=...)``; one plant run per case, reused);
2. the plant's modal damping (``EngineParameters.structural_damping_ratio``
   2 / 1 / 0.5 / 0.25 %): eps_fc (raw encoder y1) and eps_fe of case 1;
3. cycle by cycle, a six-cycle case 1 run: eps_fc and eps_fe of each
   720-deg cycle and its mean crank speed (rad/s), to show the start-up
   ringing dying away.

Usage: ``python benchmarks/case_sensitivity.py [--out FILE]``; writes
``benchmarks/case_sensitivity.json`` (the settings and the machine with the
figures). A few CPU-minutes: seven plant runs at 100 kHz sensor output.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from _bench_common import machine_info
from tqdm.auto import tqdm

from crank_slider import EngineParameters
from observer.cases import run_case, simulate_case_plant

BANDWIDTHS = (1.0e4, 1.5e4, 2.0e4, 2.5e4, 3.0e4)  # rad/s
DAMPINGS = (0.02, 0.01, 0.005, 0.0025)  # modal damping ratio (-)


def _eps(res, name: str) -> float:
    return float(res.table()[name]["vs_T_fa"])


def _per_cycle(res) -> list[dict[str, float]]:
    """eps_fc, eps_fe and the mean crank speed of each whole 720-deg cycle."""
    s = res.signals
    th = s["theta"]
    out = []
    for k in range(int((th[-1] - th[0]) // (4 * math.pi))):
        m = (th >= th[0] + 4 * math.pi * k) & (th < th[0] + 4 * math.pi * (k + 1))
        tfa = s["T_fa"][m]
        rms = float(np.sqrt(np.mean(tfa**2)))
        out.append({"cycle": k + 1,
                    "eps_fc": float(np.sqrt(np.mean((s["T_fc"][m] - tfa) ** 2))) / rms,
                    "eps_fe": float(np.sqrt(np.mean((s["T_fe"][m] - tfa) ** 2))) / rms,
                    "mean_speed_rad_s": float(np.mean(s["theta_dot"][m]))})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).with_name("case_sensitivity.json")))
    args = ap.parse_args()
    wall = time.perf_counter()
    doc: dict = {"machine": machine_info(),
                 "settings": {"cycles": 4, "sample_rate_hz": 1e5, "nominal_factor": 0.8,
                              "start": "zero (the paper's eq. 29)",
                              "bandwidths_rad_s": list(BANDWIDTHS),
                              "damping_ratios": list(DAMPINGS),
                              "per_cycle_run_cycles": 6}}
    bar = tqdm(total=2 * len(BANDWIDTHS) + len(DAMPINGS) + 1, desc="case runs")
    bw: dict = {}
    for case in (1, 2):
        rec = simulate_case_plant(case)
        bw[f"case {case}"] = {}
        for b in BANDWIDTHS:
            bw[f"case {case}"][f"{b:g}"] = _eps(run_case(case, record=rec, bandwidth=b), "T_fe")
            bar.update()
    doc["eps_fe_by_bandwidth"] = bw
    damp: dict = {}
    base = EngineParameters.default()
    for z in DAMPINGS:
        res = run_case(1, params=base.replace(structural_damping_ratio=z))
        damp[f"{z:g}"] = {"eps_fc": _eps(res, "T_fc"), "eps_fe": _eps(res, "T_fe")}
        bar.update()
    doc["case 1 by damping ratio"] = damp
    doc["case 1, six cycles, per cycle"] = _per_cycle(run_case(1, cycles=6.0))
    bar.update()
    bar.close()
    doc["wall_s"] = time.perf_counter() - wall
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(json.dumps({k: v for k, v in doc.items() if k != "machine"}, indent=1))


if __name__ == "__main__":
    main()
