"""One right-hand side's cost, CPU us, best of 7 x 20000 calls inside compiled loops: the
floating-frame fast_rhs and its kernels, against today's reduced_rhs (same process)."""
import math
import time

import numba
import numpy as np

import kernel as K
from common import setup, start_state

from crank_slider import tree_kernel as tk

red, rk, fast, r = setup(150.0, t_end=0.02)
nr = rk.nr
y = start_state(rk, r, len(r.t) - 1)
rrhs = rk._k["reduced_rhs"]
applied = K.applied


@numba.njit
def loop(which, n, a, t_args, e_args, y, dy, q, v, qb, q_e, v_e):
    fm, tr, w, hj, consts, gas, fo, tau, zdd, lam = a[:10]
    s = 0.0
    for _ in range(n):
        if which == 0:
            K.fast_rhs(*a, 1e-3, y, dy)
        elif which == 1:
            rrhs(*e_args, 1e-3, y, dy)
        elif which == 2:
            K.tail_pass(tr, q, v, qb, w)
        elif which == 3:
            tk.nle_reduced(tr, w, hj)
        elif which == 4:
            tk.mass_reduced(tr, w)
        elif which == 5:
            tk.reduced_accelerations(tr, w, tau, zdd, lam)
        elif which == 6:
            applied(consts, gas, 1e-3, 0.3, 150.0, 1.0, 0.3, 150.0, fo)
        elif which == 7:
            tk.tree_pass(e_args[0], q_e, v_e, e_args[1])
        elif which == 8:
            tk.nle_reduced(e_args[0], e_args[1], e_args[2])
        elif which == 9:
            tk.mass_reduced(e_args[0], e_args[1])
        s += dy[15] + w.h[0]
    return s


dy = np.zeros(rk.ny)
fast.rhs(0.0, y)
a = fast.args
q, v, qb = a[10].copy(), a[11].copy(), a[12].copy()
e_args = rk._common() + (rk._q, rk._v)
rk.rhs(0.0, y)
q_e, v_e = rk.tr.T @ y[:nr], rk.tr.T @ y[nr:2 * nr]
names = ["fast_rhs (all)", "today's reduced_rhs (all)", "tail_pass (15 joints)",
         "nle_reduced (tail)", "mass_reduced (tail)", "reduced_accelerations",
         "applied_scalars", "today's tree_pass (52 joints)", "today's nle_reduced",
         "today's mass_reduced"]
best = {i: math.inf for i in range(len(names))}
for i in range(len(names)):
    loop(i, 1, a, None, e_args, y, dy, q, v, qb, q_e, v_e)
for _ in range(int(__import__("os").environ.get("ROUNDS", "15"))):
    for i in range(len(names)):  # interleaved rounds: the machine's load hits all alike
        c = time.process_time()
        loop(i, 5000, a, None, e_args, y, dy, q, v, qb, q_e, v_e)
        best[i] = min(best[i], (time.process_time() - c) / 5000 * 1e6)
for i, nm in enumerate(names):
    print(f"{nm:28s} {best[i]:6.2f} us CPU")
