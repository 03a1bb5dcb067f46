"""Where one reduced right-hand side's time goes: each compiled kernel timed alone (best of 5
x 20000 calls from Python; a dispatcher call costs ~0.2 us, included)."""
import math
import time

import numpy as np

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider import tree_kernel as tk
from crank_slider.integrators import CompiledRK4
from crank_slider.reduced_kernel import ReducedKernel

W = 150.0
red = CrankSlider(EngineParameters(), elastic=True, reduction="modal")
r = simulate(red, (0, 0.5 * math.pi / W), theta_dot0=W)
from crank_slider.dynamics import PlantODE  # noqa: E402,F401

m = CompiledRK4(red.reduced_step)
ode_holder = {}
orig = CompiledRK4._make_kernel


def grab(self, ode):
    k = orig(self, ode)
    ode_holder["k"] = k
    return k


CompiledRK4._make_kernel = grab
simulate(red, (0, 0.2 * math.pi / W), theta_dot0=W, method=m)
rk: ReducedKernel = ode_holder["k"]
tr, w = rk.tr, rk.work
yz = rk.to_reduced(np.concatenate([r.q[-1], r.v[-1], np.zeros(9)]))
q, v = r.q[-1].copy(), r.v[-1].copy()


def best(fn, n=20000):
    b = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        b = min(b, (time.perf_counter() - t0) / n * 1e6)
    return b


k = rk._k
dy = np.zeros(rk.ny)
com = rk._common()
out = {}
out["noop dispatcher"] = best(lambda: tk.numba_available())
out["reduced_rhs (all)"] = best(lambda: k["reduced_rhs"](*com, rk._q, rk._v, 0.001, yz, dy))
out["tree_pass"] = best(lambda: tk.tree_pass(tr, q, v, w))
out["nle_reduced"] = best(lambda: tk.nle_reduced(tr, w, rk._hj))
out["mass_reduced"] = best(lambda: tk.mass_reduced(tr, w))
out["reduced_accelerations"] = best(lambda: tk.reduced_accelerations(tr, w, rk._tau, rk._zdd,
                                                                     rk._lam))
for kk, vv in out.items():
    print(f"{kk:24s} {vv:6.2f} us")
print("nj", tr.ints[0], "nr", tr.ints[1], "nc3", 3 * tr.ints[2], "massive", int(tr.massive.sum()))

# the same kernels timed inside one compiled loop (no argument unboxing per call)
import numba  # noqa: E402

from crank_slider import force_kernels as fk  # noqa: E402

applied = fk.kernels()["applied_scalars"]
rrhs = k["reduced_rhs"]


@numba.njit
def loop(which, n, tr, w, hj, consts, gas, fo, tau, zdd, lam, qq, vv, q, v, yz, dy):
    s = 0.0
    for _ in range(n):
        if which == 0:
            rrhs(tr, w, hj, consts, gas, fo, tau, zdd, lam, qq, vv, 0.001, yz, dy)
        elif which == 1:
            tk.tree_pass(tr, q, v, w)
        elif which == 2:
            tk.nle_reduced(tr, w, hj)
        elif which == 3:
            tk.mass_reduced(tr, w)
        elif which == 4:
            tk.reduced_accelerations(tr, w, tau, zdd, lam)
        elif which == 5:
            applied(consts, gas, 0.001, 0.3, 150.0, 1.0, 0.3, 150.0, fo)
        elif which == 6:
            tk.tree_pass(tr, q, v, w)
            applied(consts, gas, 0.001, 0.3, 150.0, 1.0, 0.3, 150.0, fo)
            tk.nle_reduced(tr, w, hj)
            tk.mass_reduced(tr, w)
            tk.reduced_accelerations(tr, w, tau, zdd, lam)
        s += w.h[0]
    return s


args = (rk.work, rk._hj, rk.cf.consts, rk.cf.gas_tab, rk._fo, rk._tau, rk._zdd, rk._lam, rk._q,
        rk._v, q, v, yz, dy)
names = ["reduced_rhs", "tree_pass", "nle_reduced", "mass_reduced",
         "reduced_accelerations", "applied_scalars", "the five in sequence"]
for i, name in [*enumerate(names), (0, names[0]), (6, names[6])]:
    loop(i, 1, tr, *args)
    b = math.inf
    for _ in range(5):
        c = time.process_time()
        loop(i, 20000, tr, *args)
        b = min(b, (time.process_time() - c) / 20000 * 1e6)
    print(f"compiled loop: {name:24s} {b:6.2f} us CPU")
