"""One firing cycle of the floating-frame model under RK4 at today's step: its steps' cost
A/B against today's compiled RK4 steps (same process, same step count), and its accuracy
against the full plant (simulate defaults), today's exact reduced plant (DOP853 rtol 1e-10,
as tests/test_reduced_plant.py) and its own 4x-shorter-step run.

Usage: python prototypes/reduced_fast/measure.py W [steps_per_default]   (W rad/s)
env REPEATS (default 7).
"""
import math
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from common import setup, start_state

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider import tree_kernel as tk

W = float(sys.argv[1]) if len(sys.argv) > 1 else 150.0
STRETCH = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
T = 4 * math.pi / W
red, rk, fast, r = setup(W)
nr = rk.nr
y0 = start_state(rk, r, 0)
n = int(math.ceil(T / (red.reduced_step * STRETCH)))
print(f"W {W} rad/s, T {T:.5f} s, {n} RK4 steps (h {T / n * 1e6:.1f} us, "
      f"omega_top h {2 * math.pi * 5540 * T / n:.2f}); default run RHS "
      f"{r.stats.get('nfev', r.stats.get('rhs_calls'))}", flush=True)

# --- cost: steps of one cycle, best of REPEATS, CPU and wall, A/B in one process
fast.rk4(0.0, T, n, y0)
rk.steps(0.0, T, n, y0)
fast.exact_rk4(rk, 0.0, T, n, y0)
bf = be = cf = ce = bi = ci = math.inf
for _ in range(int(os.environ.get("REPEATS", "7"))):
    c, t0 = time.process_time(), time.perf_counter()
    Ys, Fs = fast.rk4(0.0, T, n, y0)
    bf, cf = min(bf, time.perf_counter() - t0), min(cf, time.process_time() - c)
    c, t0 = time.process_time(), time.perf_counter()
    st, k, Ye, Fe, _, _ = rk.steps(0.0, T, n, y0)
    be, ce = min(be, time.perf_counter() - t0), min(ce, time.process_time() - c)
    c, t0 = time.process_time(), time.perf_counter()
    Yi, _ = fast.exact_rk4(rk, 0.0, T, n, y0)
    bi, ci = min(bi, time.perf_counter() - t0), min(ci, time.process_time() - c)
nrhs = 4 * n + 1
print(f"steps of one cycle: fast {bf * 1e3:.1f} ms wall / {cf * 1e3:.1f} ms CPU "
      f"({cf / nrhs * 1e6:.2f} us CPU a RHS incl. the RK4 update); today's {be * 1e3:.1f} ms "
      f"wall / {ce * 1e3:.1f} ms CPU ({ce / nrhs * 1e6:.2f} us); ratio CPU {ce / cf:.2f} "
      f"(wall {be / bf:.2f}); steps-only real-time factor fast {T / cf:.2f} CPU "
      f"({T / bf:.2f} wall), today's {T / ce:.2f} CPU", flush=True)
print(f"today's exact reduced_rhs with the kernels inlined, same RK4 loop: {bi * 1e3:.1f} ms "
      f"wall / {ci * 1e3:.1f} ms CPU ({ci / nrhs * 1e6:.2f} us); fast vs it CPU {ci / cf:.2f}; "
      f"its states vs rk.steps' max |dz| {np.max(np.abs(Yi[:, :2 * nr] - Ye[:, :2 * nr])):.1e}",
      flush=True)

# --- accuracy
ts = np.linspace(0.0, T, n + 1)


def at(tq, Y, F):
    """z, zd at times tq by cubic Hermite on the step ends."""
    sp = CubicHermiteSpline(ts, Y[:, :2 * nr], F[:, :2 * nr])
    return sp(tq)


def sig_fast(tq, Y, F):
    Z = at(tq, Y, F)
    fm = fast.fm
    z = Z[:, :nr]
    zc = z[:, fm.CI]
    gear = z[:, fm.ints[1]] + fm.st0[0] + zc @ fm.st1[0] + 0.5 * np.einsum(
        "ia,ab,ib->i", zc, fm.st2[0], zc)
    theta = z @ rk.tr.p_theta
    q = z @ rk.tr.p_modes.T
    return {"twist": gear - theta, **{f"q{i + 1}": q[:, i] for i in range(4)}}, Z


def sig_pkg(res):
    return {"twist": res.y1 - res.theta, **{f"q{i}": res.signals[f"q{i}"] for i in range(1, 5)}}


cache = Path(f"/tmp/rf_refs_{W:.1f}.pkl")
if cache.exists():
    refs = pickle.loads(cache.read_bytes())
else:
    t0 = time.perf_counter()
    full = simulate(CrankSlider(EngineParameters(), elastic=True), (0.0, T), theta_dot0=W)
    tight = simulate(red, (0.0, T), theta_dot0=W, method="DOP853", rtol=1e-10, max_nfev=None,
                     max_wall_time=None, project_every_deg=15.0)
    refs = {"t_full": full.t, "full": sig_pkg(full), "t_tight": tight.t,
            "tight": sig_pkg(tight)}
    cache.write_bytes(pickle.dumps(refs))
    print(f"references computed in {time.perf_counter() - t0:.0f} s", flush=True)
Yt, Ft = fast.rk4(0.0, T, 4 * n, y0)
ts4 = np.linspace(0.0, T, 4 * n + 1)
sp4 = CubicHermiteSpline(ts4, Yt[:, :2 * nr], Ft[:, :2 * nr])


def rms(a, b):
    return np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2))


def mx(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


assert np.allclose(refs["t_full"], r.t) and np.allclose(refs["t_tight"], r.t)
sf, Z = sig_fast(r.t, Ys, Fs)
ts_save = ts
ts = ts4
sf4, _ = sig_fast(r.t, Yt, Ft)
ts = ts_save
today = sig_pkg(r)
print("signal  | fast vs full RMS | today vs full RMS | fast vs exact DOP853 max/amp | "
      "today vs DOP853 | fast vs its own h/4 max/amp | fast(h/4) vs DOP853")
for k in ("twist", "q1", "q2", "q3", "q4"):
    print(f"{k:6s} | {rms(sf[k], refs['full'][k]):.2e} | {rms(today[k], refs['full'][k]):.2e} | "
          f"{mx(sf[k], refs['tight'][k]):.2e} | {mx(today[k], refs['tight'][k]):.2e} | "
          f"{mx(sf[k], sf4[k]):.2e} | {mx(sf4[k], refs['tight'][k]):.2e}")

# --- closure residual: the fast model's own, and its states in the exact plant's geometry
tr_e = rk.tr
we = tk.new_work(tr_e)
res_own, res_exact = 0.0, 0.0
for i in range(0, n + 1, 2):
    fast.rhs(ts[i], Ys[i])
    res_own = max(res_own, float(np.max(np.abs(fast.w.res))))
    q = tr_e.T @ Ys[i, :nr]
    tk.tree_pass(tr_e, q, tr_e.T @ Ys[i, nr:2 * nr], we)
    res_exact = max(res_exact, float(np.max(np.abs(we.res))))
print(f"closure residual at the step ends: own geometry {res_own:.2e} m, the same z in the "
      f"exact plant's geometry {res_exact:.2e} m")

# --- what the approximation neglects along this cycle's states
em = eh = 0.0
mzs = hs = 0.0
for i in range(0, n + 1, 4):
    y = Ys[i].copy()
    rk.rhs(ts[i], y)
    fast.rhs(ts[i], y)
    em = max(em, float(np.max(np.abs(fast.w.Mz - rk.work.Mz))))
    mzs = max(mzs, float(np.max(np.abs(rk.work.Mz))))
    eh = max(eh, float(np.max(np.abs(fast.w.h - rk.work.h))))
    hs = max(hs, float(np.max(np.abs(rk.work.h))))
print(f"neglected over the cycle: max |Mz_fast - Mz| / max |Mz| {em / mzs:.2e}; "
      f"max |h_fast - h| / max |h| {eh / hs:.2e}")
