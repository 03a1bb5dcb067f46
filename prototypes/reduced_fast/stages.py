"""Where fast_rhs's time goes: fast_rhs's source with an early return after each section,
inlined into a compiled loop (explicit arguments, no call boundary), CPU us a call, best of
interleaved rounds. Increments between consecutive stops are the sections' costs."""
import inspect
import math
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import kernel as K  # noqa: E402
from common import setup, start_state  # noqa: E402

src = inspect.getsource(K.fast_rhs.py_func).splitlines()
src = [ln for ln in src if not ln.startswith("@")]
src[0] = src[0].replace("def fast_rhs(", "def staged(stop, ")
marks = ["    for k in range(nci):\n", "    # the tail's plain", "    # the virtual joints",
         "    tail_pass(tr, q, v, qb, w)", "    # stations:", "    theta = 0.0",
         "    tki.nle_reduced(tr, w, hj)", "    tki.mass_reduced(tr, w)",
         "    # the crankshaft:", "    # gravity in the crank frame",
         "    info = tki.reduced_accelerations"]
names = ["entry (field reads)", "zc gather", "plain joints", "virtual maps", "tail_pass",
         "stations", "applied + tau", "nle_reduced", "mass_reduced", "crank part", "gravity",
         "KKT + powers (all)"]
out = []
seen = set()
for ln in src:
    for k, m in enumerate(marks):
        if (ln + "\n").startswith(m) and k not in seen:
            seen.add(k)
            out.append(f"    if stop == {k}:\n        return 0")
    out.append(ln)
g = dict(K.__dict__)
exec("\n".join(out), g)
staged = numba.njit(fastmath=K.tk._FASTMATH, error_model="numpy", inline="always")(g["staged"])
ARGS = ", ".join(K._FAST_ARGS)
g2 = {"staged": staged}
exec(f"def loop(stop, nn, {ARGS}, y, dy):\n    for _ in range(nn):\n"
     f"        staged(stop, {ARGS}, 1e-3, y, dy)\n", g2)
loop = numba.njit(fastmath=K.tk._FASTMATH, error_model="numpy")(g2["loop"])
red, rk, fast, r = setup(150.0, t_end=0.02)
y = start_state(rk, r, len(r.t) - 1)
dy = np.zeros(rk.ny)
a = fast.args
ns = len(marks) + 1
best = [math.inf] * ns
for st in range(ns):
    loop(st, 1, *a, y, dy)
for _ in range(10):
    for st in range(ns):
        c = time.process_time()
        loop(st, 5000, *a, y, dy)
        best[st] = min(best[st], (time.process_time() - c) / 5000 * 1e6)
prev = 0.0
for st in range(ns):
    print(f"{names[st]:22s} cumulative {best[st]:6.2f} us  (+{best[st] - prev:5.2f})")
    prev = best[st]
