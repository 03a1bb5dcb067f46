"""Micro-benchmark of the full lumped plant's compiled right-hand side (issue 12, line 1a).

:func:`crank_slider.full_kernel.full_rhs` (light tree pass, compact CRBA / LTL /
Schur solve) against :func:`~crank_slider.full_kernel.full_rhs_dense` (the kernel
before, kept for this baseline) in the same process, on the same buffers, at
mid-cycle states of a 1432 rpm run's start (deflected, off-closure, seeded):

- ``in numba``: N calls in a compiled loop (no Python call overhead), best of
  ``repeats`` interleaved rounds, us per call (wall, and CPU of that round);
- ``from python``: the call as ``PlantODE.__call__`` makes it (packed buffers),
  best of ``repeats``;
- ``ratio``: new / old, from the CPU times (the machine is shared: wall time
  above CPU time means the process was descheduled);
- ``stages``: the new kernel's parts in numba (tree_pass_full, plant_forces,
  nle_joint, crba_compact, + ltl_compact, full_accelerations_compact).

Usage: ``python benchmarks/bench_full_rhs.py [--repeats 7] [--number 2000] [--out FILE]``;
writes ``benchmarks/full_rhs.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numba
import numpy as np
from _bench_common import machine_info

from crank_slider import CrankSlider, EngineParameters
from crank_slider import force_kernels as fk
from crank_slider import full_kernel as fkm
from crank_slider.dynamics import Forcing, PlantODE
from crank_slider.gas import WiebeDieselPressure
from crank_slider.tree_kernel import nle_joint

W = 150.0  # rad/s (1432 rpm)
STAGES = ("full_rhs", "full_rhs_dense", "tree_pass_full", "plant_forces", "nle_joint",
          "crba_compact", "crba_compact + ltl_compact", "full_accelerations_compact")


def _looper():
    k = fkm.kernels()
    pf = fk.kernels()["plant_forces"]
    new, old = k["full_rhs"], k["full_rhs_dense"]
    tl, ex, tpf = k["_trees_light"], k["_extras"], k["tree_pass_full"]
    crc, ltc, fac = k["crba_compact"], k["ltl_compact"], k["full_accelerations_compact"]

    @numba.njit(nogil=True)
    def loop(fb, ib, hdr, consts, gas_tab, t, y, dy, which, n):
        tr, w = tl(fb, ib, hdr)
        (k_idx, kv, c_mat, c_idx, c_w, fo, tau, acc, lam, _, _, anc, depth, usup, ld, lc,
         yb, sm, cm, ch, ci) = ex(fb, ib, hdr)
        nj = tr.ints[0]
        q = y[:nj]
        v = y[nj:2 * nj]
        new(fb, ib, hdr, consts, gas_tab, t, y, dy)  # every stage's inputs in place
        s = 0.0
        for _ in range(n):
            if which == 0:
                new(fb, ib, hdr, consts, gas_tab, t, y, dy)
            elif which == 1:
                old(fb, ib, hdr, consts, gas_tab, t, y, dy)
            elif which == 2:
                tpf(tr, q, v, w, anc, depth)
            elif which == 3:
                pf(consts, gas_tab, t, q, v, w.jz, w.ang, c_idx, c_w, k_idx, kv, c_mat,
                   tr.ints[4], fo, tau, dy[2 * nj:])
            elif which == 4:
                nle_joint(tr, w, w.h)
            elif which == 5:
                crc(tr, w, anc, depth, cm, ch, ci, ld, lc)
            elif which == 6:
                crc(tr, w, anc, depth, cm, ch, ci, ld, lc)
                ltc(tr, anc, depth, ld, lc)
            else:
                fac(tr, w, anc, depth, usup, ld, lc, yb, sm, cm, ch, ci, tau, acc, lam)
            s += dy[nj]
        return s

    return loop


def main(repeats: int = 7, number: int = 2000, log=print) -> dict:
    plant = CrankSlider(EngineParameters.default())
    forcing = Forcing(WiebeDieselPressure.for_engine(plant.params),
                      plant.params.crankcase_pressure, 20.0, True)
    ode = PlantODE(plant, forcing)
    kern = ode.full_kernel
    fb, ib, hdr, consts, gas_tab = ode._fk_args
    rng = np.random.default_rng(12)
    states = []
    for th in (0.3, 2.0, 4.0):
        q, v = plant.assemble(th, W)
        q[plant.elastic_joint_indices] += rng.normal(scale=2e-4,
                                                     size=plant.elastic_joint_indices.size)
        states.append(np.concatenate([q, v + rng.normal(size=plant.nv), np.zeros(9)]))
    loop = _looper()
    dy = np.zeros(kern.ny)
    # same results (the benchmark times the same computation): accelerations to round-off
    nj = kern.nj
    d_old = np.zeros(kern.ny)
    agree = 0.0
    for y in states:
        kern._k["full_rhs"](fb, ib, hdr, consts, gas_tab, 0.01, y, dy)
        kern._k["full_rhs_dense"](fb, ib, hdr, consts, gas_tab, 0.01, y, d_old)
        agree = max(agree, float(np.max(np.abs(dy[nj:2 * nj] - d_old[nj:2 * nj]))
                                 / np.max(np.abs(d_old[nj:2 * nj]))))
    y = states[1]
    for i in range(len(STAGES)):
        loop(fb, ib, hdr, consts, gas_tab, 0.01, y, dy, i, 5)
    best = {s: (math.inf, math.inf) for s in STAGES}
    for _ in range(repeats):  # interleaved: every stage sees the same load
        for i, s in enumerate(STAGES):
            c0, w0 = time.process_time(), time.perf_counter()
            loop(fb, ib, hdr, consts, gas_tab, 0.01, y, dy, i, number)
            wall = (time.perf_counter() - w0) / number * 1e6
            cpu = (time.process_time() - c0) / number * 1e6
            if wall < best[s][0]:
                best[s] = (wall, best[s][1])
            best[s] = (best[s][0], min(best[s][1], cpu))
    py = {}
    for name in ("full_rhs", "full_rhs_dense"):
        f = kern._k[name]
        b = (math.inf, math.inf)
        for _ in range(repeats):
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(number):
                f(fb, ib, hdr, consts, gas_tab, 0.01, y, dy)
            b = (min(b[0], (time.perf_counter() - w0) / number * 1e6),
                 min(b[1], (time.process_time() - c0) / number * 1e6))
        py[name] = b
    out = {"machine": machine_info(), "nj": nj, "number": number, "repeats": repeats,
           "max_rel_difference_of_accelerations": agree,
           "in_numba_us": {s: {"wall": w, "cpu": c} for s, (w, c) in best.items()},
           "from_python_us": {s: {"wall": w, "cpu": c} for s, (w, c) in py.items()},
           "ratio_new_over_old_in_numba_cpu": best["full_rhs"][1] / best["full_rhs_dense"][1],
           "ratio_new_over_old_in_numba_wall": best["full_rhs"][0] / best["full_rhs_dense"][0],
           "ratio_new_over_old_from_python_cpu": py["full_rhs"][1] / py["full_rhs_dense"][1]}
    for s, (w, c) in best.items():
        log(f"in numba  {s:28s} wall {w:7.2f} us, cpu {c:7.2f} us")
    for s, (w, c) in py.items():
        log(f"from python {s:26s} wall {w:7.2f} us, cpu {c:7.2f} us")
    log(f"new / old: in numba {out['ratio_new_over_old_in_numba_cpu']:.3f} (cpu), "
        f"{out['ratio_new_over_old_in_numba_wall']:.3f} (wall); from python "
        f"{out['ratio_new_over_old_from_python_cpu']:.3f} (cpu); accelerations agree to "
        f"{agree:.1e} relative; load {out['machine'].get('loadavg')}")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--number", type=int, default=2000)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    res = main(a.repeats, a.number)
    out = a.out or str(Path(__file__).with_name("full_rhs.json"))
    Path(out).write_text(json.dumps(res, indent=1, default=str))
