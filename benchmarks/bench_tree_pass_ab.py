"""tree_kernel.tree_pass now against its source at a git revision, A/B in one process.

The revision's ``tree_pass`` (default 8dbb560: before the optional bias acceleration
``qb`` and the stations counted from the frames) is compiled from ``git show`` with the
same numba options beside today's; both run in a compiled loop over states of a firing
cycle (1432 rpm) on the exact reduced plant's tree (52 joints, 13 columns) and the full
plant's (52 x 52): best of ``--rounds`` interleaved rounds of 4000 calls, wall and CPU
(us a call), after checking that both write the same arrays bitwise.

Usage: ``python benchmarks/bench_tree_pass_ab.py [--rev 8dbb560] [--rounds 60]``
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import time
from pathlib import Path

import numpy as np

import crank_slider.tree_kernel as tk
from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider._numba_cache import import_numba
from crank_slider.tree_kernel import export_tree, new_work


def main(rev: str, rounds: int) -> None:
    numba = import_numba()
    root = Path(__file__).resolve().parents[1]
    src = subprocess.check_output(["git", "-C", str(root), "show",
                                   f"{rev}:crank_slider/tree_kernel.py"]).decode()
    i = src.index("def tree_pass(")
    j = src.index("\n\n\n", i)
    ns = dict(tk.__dict__)
    exec(compile(src[i:j].replace("def tree_pass(", "def tree_pass_rev("), "<rev>", "exec"),
         ns)
    opts = {"nogil": True, "fastmath": tk._FASTMATH, "error_model": "numpy"}
    fs = {"rev": numba.njit(**opts)(ns["tree_pass_rev"]), "now": tk.tree_pass}

    def make(f):
        @numba.njit(nogil=True)
        def loop(n, tr, Q, V, w):
            s = 0.0
            for k in range(n):
                i = k % Q.shape[0]
                f(tr, Q[i], V[i], w)
                s += w.A[3, 0]
            return s
        return loop

    loops = {k: make(f) for k, f in fs.items()}
    p0 = EngineParameters.default()
    red, full = CrankSlider(p0, reduction="modal"), CrankSlider(p0)
    r = simulate(red, (0.0, 4 * math.pi / 150.0), theta_dot0=150.0)
    Q, V = np.ascontiguousarray(r.q[::20]), np.ascontiguousarray(r.v[::20])
    for name, pl in (("exact reduced tree (52 joints, 13 columns)", red),
                     ("full plant tree (52 x 52)", full)):
        tr = export_tree(pl)
        ws = {k: new_work(tr) for k in fs}
        for k in range(Q.shape[0]):
            for f, w in ((fs["rev"], ws["rev"]), (fs["now"], ws["now"])):
                f(tr, Q[k], V[k], w)
            assert all(np.array_equal(a, b) for a, b in zip(ws["rev"], ws["now"], strict=True))
        for k in fs:
            loops[k](10, tr, Q, V, ws[k])
        n, keys = 4000, list(fs)
        best = {k: [math.inf, math.inf] for k in fs}
        for rnd in range(rounds):
            for k in keys if rnd % 2 == 0 else keys[::-1]:
                c, t0 = time.process_time(), time.perf_counter()
                loops[k](n, tr, Q, V, ws[k])
                best[k][0] = min(best[k][0], (time.perf_counter() - t0) / n * 1e6)
                best[k][1] = min(best[k][1], (time.process_time() - c) / n * 1e6)
        print(f"{name}: {rev} {best['rev'][0]:.2f} us wall / {best['rev'][1]:.2f} CPU, now "
              f"{best['now'][0]:.2f} / {best['now'][1]:.2f}; now / {rev}: CPU "
              f"{best['now'][1] / best['rev'][1]:.3f}, wall {best['now'][0] / best['rev'][0]:.3f}"
              " (same arrays bitwise)")
    print("load", os.getloadavg())


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--rev", default="8dbb560")
    ap.add_argument("--rounds", type=int, default=60)
    a = ap.parse_args()
    main(a.rev, a.rounds)
