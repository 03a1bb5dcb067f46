"""The reduced plant's right-hand side in the floating-frame form, compiled.

The same reduced model as :mod:`crank_slider.reduced_kernel` (the same 13
coordinates z of ``plant.basis``, closures, forces and works), with the
kinematics and inertia of the crankshaft in the crank frame
(:mod:`crank_slider.floating_frame`: the crankshaft's 42 compliant joints
replaced by its Taylor coefficients in the small crank coordinates zc, the
rod, shell and piston run as a 15-joint "tail" tree whose virtual joints
follow the crank pin and journal 2 to second order). Selected by
``ModalReduction(form="floating")``, and by the default ``form="auto"`` on the default
basis; :class:`~crank_slider.reduced_kernel.ReducedKernel`
then runs :func:`floating_rhs` in the same compiled RK4 loop
(``reduced_kernel.rk4_steps_signals`` compiled again with this module's
right-hand side, full-state rows and signal row: one definition of the loop
and of a signal row).

Equations (one evaluation of :func:`floating_rhs`):

* tail joint state q_t = T_t z (the virtual joints' rows of T_t are d xi / d z at
  this zc, rewritten here), v_t = T_t z_dot, and the virtual joints' bias
  accelerations xi2(zc_dot, zc_dot) (``tree_kernel.tree_pass``'s ``qb``);
* Mz = T_t^T M_t T_t + Mc(zc) on the crank columns, Mc = Mc0 + sum zc_k Mc1_k +
  1/2 (zc^T H00 zc) e0 e0^T; h = T_t^T nle_t + the Coriolis terms of
  1/2 u^T Mc(zc) u (u = z_dot on the crank columns) + the crankshaft's gravity
  -g . Rz(z0) (s0 + S1 zc) differentiated;
* stations about K: angle z0 + st0 + (st1 + 1/2 st2 zc) zc, rate and
  generalized-force rows its derivative;
* the forces (``force_kernels.applied_scalars_into``), springs, damping, the reduced
  KKT solve and the nine powers exactly as ``reduced_kernel.reduced_rhs``.

Its energy (:func:`floating_energies`) is that model's own: 1/2 z_dot^T Mz z_dot,
the tail's and the crankshaft's gravity potential, 1/2 z^T Kz z.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from . import _jit
from . import force_kernels as fk
from . import reduced_kernel as rkm
from .force_kernels import OUT_F_PISTON, OUT_TORQUES
from .reduced_kernel import _PIN, N_WORKS
from .tree_kernel import (
    TreeArrays,
    TreeWork,
    mass_reduced_into,
    new_work,
    nle_reduced,
    reduced_accelerations_into,
    tree_pass,
)
from .tree_kernel import energies as tree_energies

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider

__all__ = ["FloatingArrays", "FloatingWork", "floating_arrays", "new_floating_work",
           "floating_rhs", "floating_energies", "kernels"]

applied_scalars_into = fk.applied_scalars_into  # the compiled ones replace these
force_powers = fk.force_powers
_full_row = rkm._full_row
joint_state = rkm.joint_state
_copy = _jit.compile_copy
signal_row = rkm.signal_row


class FloatingArrays(NamedTuple):
    """One reduced plant's floating-frame arrays (a namedtuple numba takes as one argument).

    Attributes
    ----------
    fm : floating_frame.FastModel
        The crankshaft's coefficients, the virtual joints' and stations' maps.
    tail : TreeArrays
        The 15-joint tail tree (closure frames only: the stations are written
        by :func:`floating_rhs` from ``fm``).
    full : TreeArrays
        The plant's own exported tree (``reduced_kernel.tree_arrays``): T, the
        output projections, the dependent columns.
    ints, floats, dep, crank_col, p_theta, pth_q, pm_q
        ``full``'s, under the names ``reduced_kernel``'s RK4 loop and
        ``signal_row`` read.
    """

    fm: Any
    tail: TreeArrays
    full: TreeArrays
    ints: np.ndarray
    floats: np.ndarray
    dep: np.ndarray
    crank_col: np.ndarray
    p_theta: np.ndarray
    pth_q: np.ndarray
    pm_q: np.ndarray


class FloatingWork(NamedTuple):
    """Scratch of :func:`floating_rhs` (:func:`new_floating_work`).

    tail : TreeWork of the tail tree; G, jz, res, ang, w_st are its arrays (the
    names ``signal_row`` reads). qt, vt, qb (nt,): tail joint positions,
    velocities, bias accelerations. zc, zcd (nci,): the small crank coordinates
    and rates. hz, hd (nv nci,), hs (nst nci,): the second-order maps times zc /
    zc_dot. mcl (ncu ncu,): Mc(zc) flattened. u, cor (ncu,): crank-part
    velocities and Coriolis terms. Mu (nci ncu,) scratch. y (2 nr,): (z, z_dot)
    of the last evaluation. jb (nr, 6), Y (3 nc + 1, nr): the scratch of
    ``tree_kernel.mass_reduced_into`` and ``reduced_accelerations_into`` (floating_rhs is
    compiled without numba's runtime, so it cannot allocate it).
    """

    tail: TreeWork
    G: np.ndarray
    jz: np.ndarray
    res: np.ndarray
    ang: np.ndarray
    w_st: np.ndarray
    qt: np.ndarray
    vt: np.ndarray
    qb: np.ndarray
    zc: np.ndarray
    zcd: np.ndarray
    hz: np.ndarray
    hd: np.ndarray
    hs: np.ndarray
    mcl: np.ndarray
    u: np.ndarray
    cor: np.ndarray
    Mu: np.ndarray
    y: np.ndarray
    jb: np.ndarray
    Y: np.ndarray


def floating_arrays(plant: CrankSlider) -> FloatingArrays:
    """The plant's :class:`FloatingArrays` (built once per plant, from the
    coefficients :func:`crank_slider.floating_frame.floating_arrays` caches:
    ~0.1 s of finite differences on its Pinocchio model).

    Raises ValueError for a basis the floating-frame coefficients do not cover yet
    (they are built for the default one: crank_modes=5, static_correction="pin",
    rod_modes=0)."""
    fa = plant.__dict__.get("_floating_kernel_arrays")
    if fa is not None:
        return fa
    from . import floating_frame as ff

    spec = plant.reduction
    names = set(plant.basis.names)
    tail_cols = {"crank", "rod_big_end", "rod_tilt", "bearing2_shell_x", "bearing2_shell_z",
                 "piston"}
    if names != set(ff.CRANK_SMALL) | tail_cols:
        raise ValueError("form='floating' is built for the basis crank_modes=5, "
                         "static_correction='pin', rod_modes=0 (floating_frame), got "
                         f"crank_modes={spec.crank_modes}, static_correction="
                         f"{spec.static_correction!r}, rod_modes={spec.rod_modes}")
    fm, tail = ff.floating_arrays(plant)
    nf = 2 * int(tail.ints[2])
    c = np.ascontiguousarray
    # the tail's stations are the maps' (floating_rhs writes them): tree_pass skips them
    tail = tail._replace(fr_joint=c(tail.fr_joint[:nf]), fr_R=c(tail.fr_R[:nf]),
                         fr_p=c(tail.fr_p[:nf]))
    assert int(tail.ints[5]) == nf
    full = rkm.tree_arrays(plant)
    fa = FloatingArrays(fm, tail, full, full.ints, full.floats, full.dep, full.crank_col,
                        full.p_theta, full.pth_q, full.pm_q)
    plant.__dict__["_floating_kernel_arrays"] = fa
    return fa


def new_floating_work(fa: FloatingArrays) -> FloatingWork:
    """Fresh scratch for :class:`FloatingArrays` ``fa``."""
    fm = fa.fm
    tw = new_work(fa.tail)
    nt, nr, nc3 = int(fa.tail.ints[0]), int(fa.tail.ints[1]), 3 * int(fa.tail.ints[2])
    nci, ncu, nv, nst = fm.CI.size, fm.CU.size, fm.vrow.size, fm.st0.size
    z = np.zeros
    return FloatingWork(tw, tw.G, tw.jz, tw.res, tw.ang, tw.w_st, z(nt), z(nt), z(nt),
                        z(nci), z(nci), z(nv * nci), z(nv * nci), z(nst * nci),
                        z(ncu * ncu), z(ncu), z(ncu), z(nci * ncu), z(2 * nr), z((nr, 6)),
                        z((nc3 + 1, nr)))


def floating_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t, y, dy):
    """dy = f(t, y) of the floating-frame reduced model, y = (z (nr), z_dot (nr), works
    (9)): the role and signature of ``reduced_kernel.reduced_rhs`` with tr a
    :class:`FloatingArrays`, w a :class:`FloatingWork`, hj (tail joints,) scratch;
    q, v (the plant's joints,) are not used (``floating_full_row`` writes them).
    Returns 0, or the singular pivot of the KKT matrix (> 0)."""
    fm = tr.fm
    tl = tr.tail
    tw = w.tail
    nj = tl.ints[0]
    nr = tl.ints[1]
    ip = tl.ints[4]
    ic = fm.ints[1]
    CI = fm.CI
    CU = fm.CU
    nci = CI.size
    ncu = CU.size
    nv = fm.vrow.size
    nst = fm.st0.size
    T = tl.T
    qt = w.qt
    vt = w.vt
    qb = w.qb
    zc = w.zc
    zcd = w.zcd
    hz = w.hz
    hd = w.hd
    hs = w.hs
    mcl = w.mcl
    u = w.u
    cor = w.cor
    for k in range(2 * nr):
        w.y[k] = y[k]
    for k in range(nci):
        zc[k] = y[CI[k]]
        zcd[k] = y[nr + CI[k]]
    # the tail's plain joints (unit rows of T); the virtual joints' rows are rewritten
    # below, so their entries here are the last call's, overwritten
    joint_state(tl, y, qt, vt)
    for i in range(nj):
        qb[i] = 0.0
    # the virtual joints: xi(zc) to second order, their rows of T = d xi / d z, bias
    X2 = fm.X2
    for ra in range(nv * nci):
        s = 0.0
        sd = 0.0
        for b in range(nci):
            s += X2[ra, b] * zc[b]
            sd += X2[ra, b] * zcd[b]
        hz[ra] = s
        hd[ra] = sd
    xi1 = fm.xi1
    for r in range(nv):
        j = fm.vrow[r]
        x = fm.xi0[r]
        xd = 0.0
        bb = 0.0
        for a in range(nci):
            h1 = hz[r * nci + a]
            g = xi1[r, a] + h1
            x += (xi1[r, a] + 0.5 * h1) * zc[a]
            T[j, CI[a]] = g
            xd += g * zcd[a]
            bb += hd[r * nci + a] * zcd[a]
        qt[j] = x
        vt[j] = xd
        qb[j] = bb
    tree_pass(tl, qt, vt, tw, qb)
    # stations: angle about K = z0 + st(zc) (second order); rate and rows its derivative
    z0 = y[ic]
    zd0 = y[nr + ic]
    ST2 = fm.ST2
    st1 = fm.st1
    for ra in range(nst * nci):
        s = 0.0
        for b in range(nci):
            s += ST2[ra, b] * zc[b]
        hs[ra] = s
    w_jz = tw.jz
    for k in range(nst):
        ang = z0 + fm.st0[k]
        rate = zd0
        for c in range(nr):
            w_jz[k, c] = 0.0
        w_jz[k, ic] = 1.0
        for a in range(nci):
            h1 = hs[k * nci + a]
            ang += (st1[k, a] + 0.5 * h1) * zc[a]
            g = st1[k, a] + h1
            w_jz[k, CI[a]] = g
            rate += g * zcd[a]
        tw.ang[k] = ang
        tw.w_st[k] = rate
    theta = 0.0
    theta_dot = 0.0
    for c in range(nr):
        theta += tl.p_theta[c] * y[c]
        theta_dot += tl.p_theta[c] * y[nr + c]
    v_p = vt[ip]
    applied_scalars_into(consts, gas_tab, t, tw.ang[_PIN], tw.w_st[_PIN], v_p, theta,
                         theta_dot, fo)
    f_p = fo[OUT_F_PISTON]
    p_damp = 0.0
    for a in range(nr):
        s = 0.0
        cd = 0.0
        for b in range(nr):
            s -= tl.Kz[a, b] * y[b]
            cd -= tl.Cz[a, b] * y[nr + b]
        for k in range(nst):
            s += w_jz[k, a] * fo[OUT_TORQUES + k]
        tau_z[a] = s + cd + T[ip, a] * f_p
        p_damp += y[nr + a] * cd
    nle_reduced(tl, tw, hj)
    mass_reduced_into(tl, tw, w.jb)
    # the crankshaft: Mc(zc) = Mc0 + sum zc_k Mc1_k (+ H00 on [0, 0]), its Coriolis terms
    for i in range(ncu):
        u[i] = y[nr + CU[i]]
        cor[i] = 0.0
    # first-order terms, skipped where Mc1 = 0 (fm.ints[2] = 0: the default basis, whose
    # crank modes are odd under the throw plane's reflection)
    if fm.ints[2] != 0:
        M1a = fm.M1a
        Mu = w.Mu
        for ki in range(nci * ncu):
            s = 0.0
            for j in range(ncu):
                s += M1a[ki, j] * u[j]
            Mu[ki] = s
        for k in range(nci):
            zdk = zcd[k]
            quad = 0.0
            for i in range(ncu):
                m = Mu[k * ncu + i]
                cor[i] += zdk * m
                quad += u[i] * m
            cor[fm.cu_of_ci[k]] -= 0.5 * quad
    # Mc[0, 0] to second order, 1/2 zc H00 zc, and its Coriolis terms (u[0] = z0_dot):
    # d/dt (dT/du0) adds u0 (H00 zc) . zc_dot, dT/dzc adds 1/2 u0^2 H00 zc
    q00 = 0.0
    cor0 = 0.0
    H00 = fm.H00
    for a in range(nci):
        h1 = 0.0
        for b in range(nci):
            h1 += H00[a, b] * zc[b]
        q00 += 0.5 * h1 * zc[a]
        cor0 += h1 * zcd[a]
        cor[fm.cu_of_ci[a]] -= 0.5 * u[0] * u[0] * h1
    cor[0] += u[0] * cor0
    Mc0 = fm.Mc0
    for ij in range(ncu * ncu):
        mcl[ij] = Mc0[ij // ncu, ij % ncu]
    if fm.ints[2] != 0:
        M1b = fm.M1b
        for k in range(nci):
            zk = zc[k]
            for ij in range(ncu * ncu):
                mcl[ij] += zk * M1b[k, ij]
    mcl[0] += q00
    w_Mz = tw.Mz
    w_h = tw.h
    for i in range(ncu):
        ci = CU[i]
        for j in range(ncu):
            w_Mz[ci, CU[j]] += mcl[i * ncu + j]
        w_h[ci] += cor[i]
    # the crankshaft's gravity: V = -g . Rz(z0) (s0 + S1 zc), h += dV/dz; with
    # gl = Rz(z0)^T g, dV/dz0 = -gl . (e_z x s), dV/dzc = -gl . S1
    cz = math.cos(z0)
    sz = math.sin(z0)
    g = tl.gravity
    gl0 = cz * g[0] + sz * g[1]
    gl1 = -sz * g[0] + cz * g[1]
    gl2 = g[2]
    S1 = fm.S1
    s0 = fm.s0[0]
    s1 = fm.s0[1]
    for k in range(nci):
        s0 += S1[0, k] * zc[k]
        s1 += S1[1, k] * zc[k]
    w_h[ic] += -(gl0 * (-s1) + gl1 * s0)
    for k in range(nci):
        w_h[CI[k]] += -(gl0 * S1[0, k] + gl1 * S1[1, k] + gl2 * S1[2, k])
    info = reduced_accelerations_into(tl, tw, tau_z, zdd, lam, w.Y)
    for c in range(nr):
        dy[c] = y[nr + c]
        dy[nr + c] = zdd[c]
    # the nine powers (WORK_NAMES order), as reduced_rhs writes them
    force_powers(consts, fo, v_p, tw.w_st, p_damp, dy[2 * nr:2 * nr + N_WORKS])
    return info


def floating_full_row(tr, q, v, zdd, y, dy, yf, ff):
    """``reduced_kernel._full_row`` for :func:`floating_rhs`: the plant's joint state
    q = T z, v = T z_dot (into q, v) first, then the full state and derivative rows."""
    full = tr.full
    joint_state(full, y, q, v)
    _full_row(full, q, v, zdd, y, dy, yf, ff)


def floating_station_accelerations(tr, w, zdd, out):
    """Angular accelerations about K (rad/s^2) of the stations (out (nst,)) for reduced
    accelerations zdd at the last :func:`floating_rhs`: the derivative of the rate
    z0_dot + (st1 + st2 zc) zc_dot, i.e. jz zdd + zc_dot^T st2 zc_dot."""
    fm = tr.fm
    nr = tr.tail.ints[1]
    nci = fm.CI.size
    ST2 = fm.ST2
    zcd = w.zcd
    for k in range(fm.st0.size):
        s = 0.0
        for c in range(nr):
            s += w.jz[k, c] * zdd[c]
        for a in range(nci):
            ra = k * nci + a
            sa = 0.0
            for b in range(nci):
                sa += ST2[ra, b] * zcd[b]
            s += sa * zcd[a]
        out[k] = s


def floating_energies(tr, w):
    """(kinetic, gravity potential, spring energy) in J of the floating-frame model at
    the last :func:`floating_rhs`: 1/2 z_dot^T Mz z_dot, the tail bodies' potential
    (``tree_kernel.energies``) plus the crankshaft's -g . Rz(z0) (s0 + S1 zc), and
    1/2 z^T Kz z."""
    fm = tr.fm
    tl = tr.tail
    tw = w.tail
    nr = tl.ints[1]
    y = w.y
    ke = 0.0
    se = 0.0
    for a in range(nr):
        sk = 0.0
        ss = 0.0
        for b in range(nr):
            sk += tw.Mz[a, b] * y[nr + b]
            ss += tl.Kz[a, b] * y[b]
        ke += y[nr + a] * sk
        se += y[a] * ss
    _, pe, _ = tree_energies(tl, tw)
    z0 = y[fm.ints[1]]
    g = tl.gravity
    c = math.cos(z0)
    s = math.sin(z0)
    s0 = fm.s0[0]
    s1 = fm.s0[1]
    s2 = fm.s0[2]
    for k in range(fm.CI.size):
        zk = y[fm.CI[k]]
        s0 += fm.S1[0, k] * zk
        s1 += fm.S1[1, k] * zk
        s2 += fm.S1[2, k] * zk
    pe -= g[0] * (c * s0 - s * s1) + g[1] * (s * s0 + c * s1) + g[2] * s2
    return 0.5 * ke, pe, 0.5 * se


def floating_signals_at(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, ts, Q, V, out):
    """``reduced_kernel.signals_at`` for the floating-frame form: the signals of
    SIGNAL_NAMES at joint states (Q[i], V[i]) (in the basis' subspace) and times ts[i]
    into out[i]; returns 0 or the first sample with a singular KKT matrix + 1."""
    full = tr.full
    nj = full.ints[0]
    nr = full.ints[1]
    nc3 = 3 * full.ints[2]
    acc = np.zeros(tr.fm.st0.size)
    s_dep = np.zeros(nc3)
    sys = np.zeros((nc3, nc3 + 1))
    s_st = np.zeros(tr.fm.st0.size)
    yy = np.zeros(2 * nr + N_WORKS)
    dd = np.zeros(2 * nr + N_WORKS)
    for n in range(ts.size):
        q = Q[n]
        v = V[n]
        for c in range(nr):
            s = 0.0
            sd = 0.0
            for i in range(nj):
                s += full.T_pinv[c, i] * q[i]
                sd += full.T_pinv[c, i] * v[i]
            yy[c] = s
            yy[nr + c] = sd
        if floating_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, ts[n], yy,
                        dd) != 0:
            return n + 1
        if signal_row(tr, w, fo, zdd, q, v, acc, sys, s_dep, s_st, out[n]) != 0:
            return n + 1
    return 0


_COMPILED: dict | None = None


def _assemble(numba, rks, fks, options, *, inline_tree: bool = True, suffix: str = "") -> dict:
    """The floating form's kernels by ``ReducedKernel``'s names, compiled (numba given)
    or plain Python: this module's functions, and ``reduced_kernel``'s RK4 loop and
    signal row calling them. ``inline_tree``: floating_rhs calls copies of the tree
    kernels (tree_pass, nle_reduced, mass_reduced_into, reduced_accelerations_into) compiled
    inline (numba IR), not the shared dispatchers. ``suffix`` names a variant's copies
    (numba's disk cache keys on the qualified name)."""
    own = {}
    base = {"applied_scalars_into": fks["applied_scalars_into"],
            "force_powers": fks["force_powers"],
            "_full_row": rks["_full_row"], "joint_state": rks["joint_state"]}
    # the right-hand side, its rows and the tree copies it inlines allocate nothing: they
    # compile without numba's reference counting (_jit.without_refcounts: 1.35x on the
    # RK4 loop); the loops, which allocate their scratch, keep it
    lean = None if numba is None else dict(options or {}, **_jit.without_refcounts())
    if inline_tree and numba is not None:
        from . import tree_kernel as tk

        tree = {}
        for f in (tk.tree_pass, tk.nle_joint, tk.nle_reduced, tk.mass_reduced_into,
                  tk.reduced_accelerations_into):
            tree[f.__name__] = _copy(f.py_func, {}, "_inline" + suffix, numba,
                                     dict(lean, inline="always"))
        for f in tree.values():  # nle_reduced calls nle_joint: its inline copy
            f.py_func.__globals__.update(tree)
        base.update(tree)
    for f in (floating_rhs, floating_full_row, floating_station_accelerations,
              floating_energies):
        own[f.__name__] = _copy(f, base, suffix, numba, lean)
    row = _copy(rkm.signal_row, {"station_accelerations": own["floating_station_accelerations"],
                                 "energies": own["floating_energies"]}, "_floating" + suffix,
                numba, lean)
    loop_names = {"reduced_rhs": own["floating_rhs"], "_full_row": own["floating_full_row"],
                  "signal_row": row, "_stage_failure": rks["_stage_failure"]}
    steps_sig = _copy(rkm.rk4_steps_signals, loop_names, "_floating" + suffix, numba, options)
    steps = _copy(rkm.rk4_steps, dict(loop_names, rk4_steps_signals=steps_sig),
                  "_floating" + suffix, numba, options)
    sig_at = _copy(floating_signals_at, dict(base, floating_rhs=own["floating_rhs"],
                                             signal_row=row), suffix, numba, options)
    return {"reduced_rhs": own["floating_rhs"], "rk4_steps": steps,
            "rk4_steps_signals": steps_sig, "signals_at": sig_at, "signal_row": row,
            "hermite_eval": rks["hermite_eval"], "floating_energies": own["floating_energies"]}


def kernels() -> dict | None:
    """The floating form's kernels compiled by numba, by the names
    :class:`~crank_slider.reduced_kernel.ReducedKernel` calls (``reduced_rhs``,
    ``rk4_steps``, ``rk4_steps_signals``, ``signals_at``, ``hermite_eval``), with
    ``signal_row`` and ``floating_energies``; None when numba is missing."""
    global _COMPILED
    if _COMPILED is None:
        rks = rkm.kernels()
        fks = fk.kernels()
        if rks is None or fks is None:
            return None
        from . import tree_kernel as _tk
        from ._numba_cache import import_numba

        # reduced_kernel's options: the tree kernels' fast-math set, no division checks
        _COMPILED = _assemble(import_numba(), rks, fks,
                              {"fastmath": _tk._FASTMATH, "error_model": "numpy"})
    return _COMPILED


def python_kernels() -> dict:
    """:func:`kernels` as plain Python (numba missing: slow, the same results)."""
    rks = {n: getattr(rkm, n) for n in ("_full_row", "_stage_failure", "hermite_eval",
                                        "joint_state")}
    fks = {"applied_scalars_into": fk.applied_scalars_into, "force_powers": fk.force_powers}
    return _assemble(None, rks, fks, None)
