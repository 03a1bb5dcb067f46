"""The quasi-static prototype compiled (numba, outside the package): its steps' cost A/B
against today's compiled RK4 steps in one process, and its accuracy.

The right-hand side of qs.QSModel (lagged z_s, one augmented solve of
[Mz[:, d] Kz[:, s] Gz^T; Gz[:, d] 0 0] per evaluation) and an explicit fixed-step
scheme (RK4 or Dormand-Prince 5 with FSAL) whose step ends are projected onto the
closures (tree_kernel.project_state: Newton on the dependent joints, then their
velocities), over one firing cycle as one chunk. No output signals: the step-end
states give q1..q4 and y1 - theta kinematically (pm_q, the stations' angles).

Usage: python prototypes/reduced_qs/qs_compiled.py W deg [scheme]
"""

from __future__ import annotations

import math
import pickle
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import erk  # noqa: E402

from crank_slider import CrankSlider, EngineParameters, simulate  # noqa: E402
from crank_slider import force_kernels as fk  # noqa: E402
from crank_slider import tree_kernel as tk  # noqa: E402
from crank_slider.force_kernels import OUT_F_PISTON, OUT_TORQUES  # noqa: E402
from crank_slider.integrators import CompiledRK4  # noqa: E402
from crank_slider.reduced_kernel import N_WORKS  # noqa: E402

_fks = fk.kernels()
applied = _fks["applied_scalars"]
powers = _fks["force_powers"]
gauss = tk._gauss_solve
_OPTS = dict(fastmath=tk._FASTMATH, error_model="numpy", cache=True)
_PIN = 4


@numba.njit(**_OPTS)
def qs_rhs(tr, w, hj, consts, gas, fo, d, s, zs, z, zd, q, v, tau, A, t, y, dy):
    nj = tr.ints[0]
    nr = tr.ints[1]
    nc3 = 3 * tr.ints[2]
    ip = tr.ints[4]
    kp = tr.floats[0]
    kd = tr.floats[1]
    nd = d.size
    ns = s.size
    T = tr.T
    for k in range(nd):
        z[d[k]] = y[k]
        zd[d[k]] = y[nd + k]
    for k in range(ns):
        z[s[k]] = zs[k]
        zd[s[k]] = 0.0
    for i in range(nj):
        a = 0.0
        b = 0.0
        for kk in range(tr.tnz_n[i]):
            c = tr.tnz[i, kk]
            a += T[i, c] * z[c]
            b += T[i, c] * zd[c]
        q[i] = a
        v[i] = b
    tk.tree_pass(tr, q, v, w)
    theta = 0.0
    theta_dot = 0.0
    for c in range(nr):
        theta += tr.p_theta[c] * z[c]
        theta_dot += tr.p_theta[c] * zd[c]
    applied(consts, gas, t, w.ang[_PIN], w.w_st[_PIN], v[ip], theta, theta_dot, fo)
    f_p = fo[OUT_F_PISTON]
    p_damp = 0.0
    for a in range(nr):
        cd = 0.0
        for b in range(nr):
            cd -= tr.Cz[a, b] * zd[b]
        st = 0.0
        for k in range(5):
            st += w.jz[k, a] * fo[OUT_TORQUES + k]
        tau[a] = cd + st + T[ip, a] * f_p
        p_damp += zd[a] * cd
    tk.nle_reduced(tr, w, hj)
    tk.mass_reduced(tr, w)
    n = nr + nc3
    for a in range(n):
        for b in range(n + 1):
            A[a, b] = 0.0
    for a in range(nr):
        for k in range(nd):
            A[a, k] = w.Mz[a, d[k]]
        for k in range(ns):
            A[a, nd + k] = tr.Kz[a, s[k]]
        for c in range(nc3):
            A[a, nr + c] = w.G[c, a]
        r = tau[a] - w.h[a]
        for k in range(nd):
            r -= tr.Kz[a, d[k]] * z[d[k]]
        A[a, n] = r
    for c in range(nc3):
        for k in range(nd):
            A[nr + c, k] = w.G[c, d[k]]
        A[nr + c, n] = -w.gamma[c] - kd * w.Gv[c] - kp * w.res[c]
    info = gauss(A, n)
    for k in range(ns):
        zs[k] = A[nd + k, n]
    for k in range(nd):
        dy[k] = y[nd + k]
        dy[nd + k] = A[k, n]
    powers(consts, fo, v[ip], w.w_st, p_damp, dy[2 * nd:2 * nd + 9])
    return info


@numba.njit(**_OPTS)
def qs_steps(tr, w, hj, consts, gas, fo, d, s, zs, z, zd, q, v, tau, A, ta, tb_, cc, fsal,
             t_a, t_b, n, Y, K, yt, fnew, pinfo, Zs, do_proj, stats, depk, zlag, KK):
    """n steps of the tableau (ta (st, st), tb_ (st,), cc (st,)); step ends projected.
    Y (n + 1, ny) states (Y[0] given), zs the algebraic coordinates (solved at the
    start). Returns 0, or -2 for a singular system, -3 for a failed projection."""
    ny = Y.shape[1]
    nd = d.size
    nr = tr.ints[1]
    st = tb_.size
    m_st = st - 1 if fsal else st
    h = (t_b - t_a) / n
    for _ in range(3):
        if qs_rhs(tr, w, hj, consts, gas, fo, d, s, zs, z, zd, q, v, tau, A, t_a, Y[0],
                  K[0]) != 0:
            return -2
    for kk in range(s.size):
        Zs[0, kk] = zs[kk]
    for k in range(n):
        t = t_a + k * h
        y = Y[k]
        for i in range(1, m_st):
            for j in range(ny):
                acc = 0.0
                for l in range(i):
                    acc += ta[i, l] * K[l, j]
                yt[j] = y[j] + h * acc
            if qs_rhs(tr, w, hj, consts, gas, fo, d, s, zs, z, zd, q, v, tau, A,
                      t + cc[i] * h, yt, K[i]) != 0:
                return -2
        yn = Y[k + 1]
        for j in range(ny):
            acc = 0.0
            for l in range(m_st):
                acc += tb_[l] * K[l, j]
            yn[j] = y[j] + h * acc
        tn = t_b if k == n - 1 else t_a + (k + 1) * h
        for kk in range(s.size):
            zlag[kk] = zs[kk]
        if qs_rhs(tr, w, hj, consts, gas, fo, d, s, zs, z, zd, q, v, tau, A, tn, yn,
                  fnew) != 0:
            return -2
        # the step end onto the closures at its z_s (z_dot_s = 0)
        for kk in range(d.size):
            z[d[kk]] = yn[kk]
            zd[d[kk]] = yn[nd + kk]
        for kk in range(s.size):
            z[s[kk]] = zs[kk]
            zd[s[kk]] = 0.0
        for i in range(tr.ints[0]):
            a = 0.0
            b = 0.0
            for kk in range(tr.tnz_n[i]):
                c = tr.tnz[i, kk]
                a += tr.T[i, c] * z[c]
                b += tr.T[i, c] * zd[c]
            q[i] = a
            v[i] = b
        for kk in range(s.size):
            Zs[k + 1, kk] = zs[kk]
        if do_proj == 0:
            for j in range(ny):
                K[0, j] = fnew[j]
            continue
        if do_proj == 2:
            # one Newton step from the step-end evaluation's own pass (its closure
            # residual and Jacobian at the lagged z_s, moved linearly to the new z_s),
            # then the dependent velocities, with that Jacobian: no extra tree pass
            nc3 = 3 * tr.ints[2]
            for a in range(nc3):
                r = w.res[a]
                for kk in range(s.size):
                    r += w.G[a, s[kk]] * (zs[kk] - zlag[kk])
                for b in range(nc3):
                    KK[a, b] = w.G[a, tr.dep[b]]
                KK[a, nc3] = r
            if gauss(KK, nc3) != 0:
                return -3
            dq0 = KK[:, nc3].copy()
            for a in range(nc3):
                for b in range(nc3):
                    KK[a, b] = w.G[a, tr.dep[b]]
                KK[a, nc3] = w.Gv[a]
            if gauss(KK, nc3) != 0:
                return -3
            for b in range(nc3):
                yn[depk[b]] -= dq0[b]
                yn[nd + depk[b]] -= KK[b, nc3]
            for j in range(ny):
                K[0, j] = fnew[j]
            continue
        if tk.project_state(tr, w, q, v, 1e-13, 10, pinfo) != 0:
            return -3
        stats[0] += pinfo[0]
        for kk in range(nd):
            c = d[kk]
            a = 0.0
            b = 0.0
            for i in range(tr.ints[0]):
                a += tr.T_pinv[c, i] * q[i]
                b += tr.T_pinv[c, i] * v[i]
            yn[kk] = a
            yn[nd + kk] = b
        for j in range(ny):
            K[0, j] = fnew[j]  # the step end's right-hand side before the projection
    _ = nr
    return 0


def main():
    W = float(sys.argv[1]) if len(sys.argv) > 1 else 150.0
    deg = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    scheme = sys.argv[3] if len(sys.argv) > 3 else "DP5"
    qs_names = tuple(__import__("os").environ.get("QS", "static_pin_1,crank_mode_5").split(","))
    T = 4 * math.pi / W
    red = CrankSlider(EngineParameters(), elastic=True, reduction="modal")
    # today's default once (kernels loaded, the kernel object kept for the A/B)
    holder = {}
    orig = CompiledRK4._make_kernel

    def grab(self, ode):
        holder["k"] = orig(self, ode)
        return holder["k"]

    CompiledRK4._make_kernel = grab
    r0 = simulate(red, (0, T), theta_dot0=W)
    rk = holder["k"]
    tr = rk.tr
    names = red.basis.names
    s = np.array([names.index(k) for k in qs_names], dtype=np.int64)
    d = np.array([c for c in range(rk.nr) if c not in set(s)], dtype=np.int64)
    nd, ns, nr = d.size, s.size, rk.nr
    nc3 = 3 * int(tr.ints[2])
    nj = int(tr.ints[0])
    yz0 = rk.to_reduced(np.concatenate([r0.q[0], r0.v[0], np.zeros(N_WORKS)]))
    yd0 = np.concatenate([yz0[:nr][d], yz0[nr:2 * nr][d], np.zeros(N_WORKS)])
    (ta, tb_, cc), _ = erk.SCHEMES[scheme]
    fsal = bool(tb_[-1] == 0.0 and scheme == "DP5")
    n = int(round(720.0 / deg))
    ny = yd0.size
    w = tk.new_work(tr)
    arrs = dict(hj=np.zeros(nj), fo=np.zeros(fk.N_OUT), zs=np.zeros(ns), z=np.zeros(nr),
                zd=np.zeros(nr), q=np.zeros(nj), v=np.zeros(nj), tau=np.zeros(nr),
                A=np.zeros((nr + nc3, nr + nc3 + 1)))

    mode = sys.argv[4] if len(sys.argv) > 4 else "proj"
    do_proj = {"noproj": 0, "proj": 1, "cheap": 2}[mode]
    depk = np.array([int(np.flatnonzero(d == c)[0]) for c in tr.dep], dtype=np.int64)
    KK = np.zeros((nc3, nc3 + 1))
    stats = np.zeros(1)

    def run_qs():
        stats[0] = 0.0
        Zs = np.zeros((n + 1, ns))
        Y = np.zeros((n + 1, ny))
        Y[0] = yd0
        K = np.zeros((tb_.size, ny))
        st = qs_steps(tr, w, arrs["hj"], rk.cf.consts, rk.cf.gas_tab, arrs["fo"], d, s,
                      arrs["zs"], arrs["z"], arrs["zd"], arrs["q"], arrs["v"], arrs["tau"],
                      arrs["A"], np.ascontiguousarray(ta, dtype=float),
                      np.ascontiguousarray(tb_, dtype=float),
                      np.ascontiguousarray(cc, dtype=float), fsal, 0.0, T, n, Y, K,
                      np.zeros(ny), np.zeros(ny), np.zeros(2), Zs, do_proj, stats,
                      depk, np.zeros(ns), KK)
        return st, Y, Zs

    n_rk4 = int(round(720 * 2.0))  # today's default: 2 steps a degree (aligned) at 1432 rpm
    t0 = time.perf_counter()
    st, Y, Zs = run_qs()  # compiles
    print(f"compile + first run {time.perf_counter() - t0:.1f} s, status {st}", flush=True)
    best_qs, best_rk = math.inf, math.inf
    cpu_qs, cpu_rk = math.inf, math.inf
    for _ in range(int(__import__("os").environ.get("REPEATS", "5"))):
        c, t0 = time.process_time(), time.perf_counter()
        st, Y, Zs = run_qs()
        best_qs = min(best_qs, time.perf_counter() - t0)
        cpu_qs = min(cpu_qs, time.process_time() - c)
        c, t0 = time.process_time(), time.perf_counter()
        rk.steps(0.0, T, n_rk4 if W > 100 else int(round(720 * 4.0)), yz0)
        best_rk = min(best_rk, time.perf_counter() - t0)
        cpu_rk = min(cpu_rk, time.process_time() - c)
    per_stage = (erk.SCHEMES[scheme][1])
    print(f"W {W} {scheme} {deg} deg QS{qs_names}: steps of one cycle best {best_qs * 1e3:.1f} ms "
          f"wall ({cpu_qs * 1e3:.1f} ms CPU), {n} steps x {per_stage} RHS + projection; "
          f"today's RK4 steps of the same cycle {best_rk * 1e3:.1f} ms wall "
          f"({cpu_rk * 1e3:.1f} ms CPU): ratio {best_rk / best_qs:.2f} "
          f"(CPU {cpu_rk / cpu_qs:.2f}); "
          f"real-time factor of the steps alone {T / best_qs:.2f} (CPU {T / cpu_qs:.2f})")
    # accuracy at the 1-degree samples from the step ends
    refs = pickle.loads(Path(f"/tmp/qs_refs_{W:.1f}.pkl").read_bytes())
    every = int(round(1.0 / deg))
    Ys = Y[::every]
    zz = np.zeros((Ys.shape[0], nr))
    zz[:, d] = Ys[:, :nd]
    zz[:, s] = Zs[::every]
    print(f"  projection: {do_proj}, Newton steps {stats[0]:.0f} in {n} projections")
    qj = zz @ tr.T.T
    res = np.zeros(qj.shape[0])
    for i in range(qj.shape[0]):
        tk.tree_pass(tr, np.ascontiguousarray(qj[i]), np.zeros(nj), w)
        res[i] = float(np.max(np.abs(w.res)))
    print(f"  closure residual at the 1-degree step ends: {res.max():.2e} m (the start, "
          f"simulate's dynamic start with the QS z_s, not projected: {res[0]:.2e} m; "
          f"after it: {res[1:].max():.2e} m)")
    qm = qj @ tr.pm_q.T
    f, rt = refs["full"], refs["red_tight"]
    m = min(len(f["t"]), qm.shape[0])
    for i, kname in enumerate(("q1", "q2", "q3", "q4")):
        a, fb, rb = qm[:m, i], f[kname][:m], rt[kname][:m]
        rms = np.sqrt(np.mean((a - fb) ** 2)) / np.sqrt(np.mean(fb ** 2))
        mx = np.max(np.abs(a - rb)) / np.max(np.abs(rb))
        print(f"  {kname}: vs full RMS {rms:.2e}, vs dynamic reduced DOP853 max/amp {mx:.2e}")


if __name__ == "__main__":
    main()
