"""The reduced elastic plant's right-hand side, RK4 steps and output signals, compiled.

One definition of the reduced equations of motion (:mod:`crank_slider.reduction`):

    Mz z_ddot - Gz^T lambda = T^T (tau - h),   Gz z_ddot = -gamma - Kd G v - Kp e,

with q = T z, v = T z_dot, Mz = T^T M T, h Pinocchio's nonlinear effects,
tau the applied forces as :meth:`CrankSlider.applied_forces` assembles them
(springs, damping, the station torques ``jz^T torques`` and the piston force
of :func:`crank_slider.force_kernels.applied_scalars`), and the power of each
force in the order of ``WORK_NAMES``. :func:`reduced_rhs` is that right-hand
side on the state ``y_z = (z, z_dot, works)``; :func:`rk4_steps` runs classical
RK4 steps of it (as :class:`~crank_slider.integrators.FixedStepRK4` does on
the full state ``(q, v, works) = (T z, T z_dot, works)``: the scheme is linear,
so both give the same states to rounding); :func:`signals_at` computes the
signals of ``simulate`` at given joint states (as
:func:`~crank_slider.simulate.evaluate_signals` does, through Pinocchio);
:func:`rk4_steps_signals` writes them at chosen step ends from the
right-hand side the loop evaluates there anyway (:func:`signal_row`, the
one definition of a row both use).

The functions are plain Python over arrays that numba compiles
(:func:`kernels`, with the tree kernels of :mod:`crank_slider.tree_kernel` and
the force kernel of :mod:`crank_slider.force_kernels`); :class:`ReducedKernel`
holds one plant's exported arrays, a packed forcing and the scratch space.

With the floating form (``ModalReduction(form="floating")``, and ``form="auto"``,
the default, on the default basis) :class:`ReducedKernel` runs the same
loops (:func:`rk4_steps_signals`, :func:`signal_row`, compiled again by
:func:`crank_slider.floating_kernel.kernels`) on
:func:`crank_slider.floating_kernel.floating_rhs`, the same reduced model with
the crankshaft in the crank frame (a cheaper right-hand side).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from . import _jit
from . import force_kernels as fk
from .force_kernels import OUT_F_PISTON, OUT_FRICTION, OUT_P_GAS, OUT_T_LOAD, OUT_TORQUES
from .tree_kernel import (
    _gauss_solve,
    energies,
    export_tree,
    mass_reduced,
    new_work,
    nle_reduced,
    project_state,
    reduced_accelerations,
    station_accelerations,
    tree_pass,
)

if TYPE_CHECKING:  # pragma: no cover
    from .dynamics import Forcing
    from .plant import CrankSlider

__all__ = ["ReducedKernel", "SIGNAL_NAMES", "reduced_rhs", "rk4_steps", "rk4_steps_signals",
           "signals_at", "signal_row",
           "kernels", "tree_arrays", "N_WORKS", "project"]

N_WORKS = 9  # len(WORK_NAMES): gas, load, six friction terms, damping
_FRICTION = ("ring_boundary", "ring_viscous", "skirt", "valve_train", "auxiliaries",
             "loaded_bearings")
#: the signals :func:`signals_at` writes, in its columns' order (those of
#: ``simulate._signals`` for an elastic plant with 4 output modes)
SIGNAL_NAMES = (("theta", "theta_dot", "theta_ddot", "piston_position", "piston_velocity",
                 "p_gas", "gas_torque", "load_torque", "T_f", "kinetic_energy",
                 "potential_energy", "constraint_residual", "solver_iterations")
                + tuple(f"T_{k}" for k in _FRICTION) + tuple(f"F_{k}" for k in _FRICTION[:3])
                + tuple(f"Q_{k}" for k in _FRICTION[3:])
                + ("q1", "q1_dot", "q2", "q2_dot", "q3", "q3_dot", "q4", "q4_dot",
                   "y1", "y2", "y3", "y1_dot", "y2_dot", "y3_dot", "y1_ddot", "y2_ddot",
                   "y3_ddot"))
_N_SIG = len(SIGNAL_NAMES)
_GEAR, _J1, _J2, _FLY, _PIN = range(5)
applied_scalars = fk.applied_scalars  # the compiled versions replace these two in kernels()
force_powers = fk.force_powers


def joint_state(tr, y, q, v):
    """q = T z, v = T z_dot (tr's nj joints) of y = (z (nr), z_dot (nr), ...), over the
    nonzeros of T (``tr.tnz``); compiled inline into its callers."""
    nj = tr.ints[0]
    nr = tr.ints[1]
    T = tr.T
    for i in range(nj):
        s = 0.0
        sd = 0.0
        for kk in range(tr.tnz_n[i]):
            c = tr.tnz[i, kk]
            s += T[i, c] * y[c]
            sd += T[i, c] * y[nr + c]
        q[i] = s
        v[i] = sd


def reduced_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t, y, dy):
    """dy = f(t, y) of the reduced plant, y = (z (nr), z_dot (nr), works (9)); returns
    0, or the singular pivot of the KKT matrix (> 0). q, v (nj,) scratch."""
    nr = tr.ints[1]
    ip = tr.ints[4]
    T = tr.T
    joint_state(tr, y, q, v)
    tree_pass(tr, q, v, w)
    theta = 0.0
    theta_dot = 0.0
    for c in range(nr):
        theta += tr.p_theta[c] * y[c]
        theta_dot += tr.p_theta[c] * y[nr + c]
    v_p = v[ip]
    applied_scalars(consts, gas_tab, t, w.ang[_PIN], w.w_st[_PIN], v_p, theta, theta_dot, fo)
    f_p = fo[OUT_F_PISTON]
    p_damp = 0.0
    for a in range(nr):
        s = 0.0
        cd = 0.0
        for b in range(nr):
            s -= tr.Kz[a, b] * y[b]
            cd -= tr.Cz[a, b] * y[nr + b]
        for k in range(5):
            s += w.jz[k, a] * fo[OUT_TORQUES + k]
        tau_z[a] = s + cd + T[ip, a] * f_p
        p_damp += y[nr + a] * cd
    nle_reduced(tr, w, hj)
    mass_reduced(tr, w)
    info = reduced_accelerations(tr, w, tau_z, zdd, lam)
    for c in range(nr):
        dy[c] = y[nr + c]
        dy[nr + c] = zdd[c]
    # the nine powers (WORK_NAMES order) as the full plant writes them
    force_powers(consts, fo, v_p, w.w_st, p_damp, dy[2 * nr:2 * nr + N_WORKS])
    return info


def _full_row(tr, q, v, zdd, y, dy, yf, ff):
    """The full state (q, v, works) and its derivative (v, T zdd, powers) of the last
    :func:`reduced_rhs` into yf, ff (nj + nj + 9,)."""
    nj = tr.ints[0]
    nr = tr.ints[1]
    for i in range(nj):
        yf[i] = q[i]
        yf[nj + i] = v[i]
        ff[i] = v[i]
        s = 0.0
        for kk in range(tr.tnz_n[i]):
            c = tr.tnz[i, kk]
            s += tr.T[i, c] * zdd[c]
        ff[nj + i] = s
    for k in range(y.size - 2 * nr):
        yf[2 * nj + k] = y[2 * nr + k]
        ff[2 * nj + k] = dy[2 * nr + k]


def rk4_steps(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, yt, k2, k3, k4,
              t_a, t_b, n, Ys, Fs, Yf, Ff):
    """n classical RK4 steps of :func:`reduced_rhs` from (t_a, Ys[0]) to t_b.

    Writes the step ends' states Ys[1:n+1] and derivatives Fs[0:n+1] (the last
    step ends at t_b exactly, as FixedStepRK4), and the same as full states
    (q, v, works) and their derivatives in Yf, Ff (n+1, 2 nj + 9). Returns
    (status, steps done): status 0, -1 a non-finite state after step k
    (Ys[k+1] not valid), -2 a singular KKT matrix. :func:`rk4_steps_signals`
    with no signal rows.
    """
    return rk4_steps_signals(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, yt, k2,
                             k3, k4, t_a, t_b, n, Ys, Fs, Yf, Ff, np.zeros(0, dtype=np.int64),
                             np.zeros((0, _N_SIG)))


def rk4_steps_signals(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, yt, k2, k3, k4,
                      t_a, t_b, n, Ys, Fs, Yf, Ff, sig_idx, Sig):
    """:func:`rk4_steps`, and the signals of SIGNAL_NAMES at the step ends ``sig_idx``.

    sig_idx (m,) int, ascending step-end indices in 0..n (0 the start); Sig (m,
    len(SIGNAL_NAMES)) gets row r at step end ``sig_idx[r]`` from the
    right-hand side the loop evaluates there anyway (:func:`signal_row`: the
    values :func:`signals_at` gives at that state, to rounding). Rows past the
    steps done are not written. Returns (status, steps done) as rk4_steps.
    """
    ny = Ys.shape[1]
    nc3 = 3 * tr.ints[2]
    acc = np.zeros(5)
    s_dep = np.zeros(nc3)
    sys = np.zeros((nc3, nc3 + 1))
    s_st = np.zeros(5)
    m_sig = sig_idx.size
    r = 0
    h = (t_b - t_a) / n
    if reduced_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t_a, Ys[0],
                   Fs[0]) != 0:
        return -2, 0
    _full_row(tr, q, v, zdd, Ys[0], Fs[0], Yf[0], Ff[0])
    while r < m_sig and sig_idx[r] <= 0:
        if sig_idx[r] == 0 and signal_row(tr, w, fo, zdd, q, v, acc, sys, s_dep, s_st,
                                          Sig[r]) != 0:
            return -2, 0
        r += 1
    for k in range(n):
        t = t_a + k * h
        y = Ys[k]
        k1 = Fs[k]
        for i in range(ny):
            yt[i] = y[i] + 0.5 * h * k1[i]
        if reduced_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t + 0.5 * h,
                       yt, k2) != 0:
            return _stage_failure(yt), k
        for i in range(ny):
            yt[i] = y[i] + 0.5 * h * k2[i]
        if reduced_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t + 0.5 * h,
                       yt, k3) != 0:
            return _stage_failure(yt), k
        for i in range(ny):
            yt[i] = y[i] + h * k3[i]
        if reduced_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t + h, yt,
                       k4) != 0:
            return _stage_failure(yt), k
        yn = Ys[k + 1]
        finite = True
        for i in range(ny):
            yn[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
            if not math.isfinite(yn[i]):
                finite = False
        if not finite:
            return -1, k
        t_new = t_b if k == n - 1 else t_a + (k + 1) * h
        if reduced_rhs(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, q, v, t_new, yn,
                       Fs[k + 1]) != 0:
            return -2, k
        _full_row(tr, q, v, zdd, yn, Fs[k + 1], Yf[k + 1], Ff[k + 1])
        while r < m_sig and sig_idx[r] <= k + 1:
            if sig_idx[r] == k + 1 and signal_row(tr, w, fo, zdd, q, v, acc, sys, s_dep,
                                                  s_st, Sig[r]) != 0:
                return -2, k
            r += 1
    return 0, n


def _stage_failure(yt):
    """-1 if an RK4 stage state is non-finite (an overflowing run: the KKT matrix of
    a non-finite state fails first), else -2 (a singular KKT matrix)."""
    for i in range(yt.size):
        if not math.isfinite(yt[i]):
            return -1
    return -2


def hermite_eval(ts, Y, F, tt, out):
    """out[:, j] = the cubic Hermite interpolant through (ts[k], Y[k], F[k]) at tt[j]
    (the formula of integrators._Hermite): out (n, m)."""
    nk = ts.size
    n = Y.shape[1]
    for j in range(tt.size):
        t = tt[j]
        if nk == 1:
            for i in range(n):
                out[i, j] = Y[0, i]
            continue
        # k: the last knot <= t, within [0, nk - 2] (searchsorted right, clipped)
        lo = 0
        hi = nk
        while lo < hi:
            mid = (lo + hi) // 2
            if ts[mid] <= t:
                lo = mid + 1
            else:
                hi = mid
        k = lo - 1
        if k < 0:
            k = 0
        if k > nk - 2:
            k = nk - 2
        h = ts[k + 1] - ts[k]
        s = (t - ts[k]) / h
        s2 = s * s
        s3 = s2 * s
        h00 = 2 * s3 - 3 * s2 + 1
        h10 = s3 - 2 * s2 + s
        h01 = -2 * s3 + 3 * s2
        h11 = s3 - s2
        for i in range(n):
            out[i, j] = (h00 * Y[k, i] + h10 * h * F[k, i] + h01 * Y[k + 1, i]
                         + h11 * h * F[k + 1, i])
    return out


def signals_at(tr, w, hj, consts, gas_tab, fo, tau_z, zdd, lam, ts, Q, V, out):
    """The signals of SIGNAL_NAMES at joint states (Q[i], V[i]) and times ts[i] into
    out[i] (n, len(SIGNAL_NAMES)); returns 0 or the first sample with a singular KKT
    matrix + 1."""
    nj = tr.ints[0]
    nr = tr.ints[1]
    nc3 = 3 * tr.ints[2]
    ip = tr.ints[4]
    T = tr.T
    acc = np.zeros(5)
    s_dep = np.zeros(nc3)
    sys = np.zeros((nc3, nc3 + 1))
    s_st = np.zeros(5)
    zz = np.zeros(nr)
    zzd = np.zeros(nr)
    for n in range(ts.size):
        q = Q[n]
        v = V[n]
        tree_pass(tr, q, v, w)
        theta = 0.0
        theta_dot = 0.0
        for i in range(nj):
            theta += tr.pth_q[i] * q[i]
            theta_dot += tr.pth_q[i] * v[i]
        applied_scalars(consts, gas_tab, ts[n], w.ang[_PIN], w.w_st[_PIN], v[ip], theta,
                        theta_dot, fo)
        # T^T tau: T^T (-K q - C v) = -Kz z - Cz z_dot (the samples are in the subspace:
        # z = T_pinv q), the station torques jz^T torques, the piston force
        for c in range(nr):
            s = 0.0
            sd = 0.0
            for i in range(nj):
                s += tr.T_pinv[c, i] * q[i]
                sd += tr.T_pinv[c, i] * v[i]
            zz[c] = s
            zzd[c] = sd
        for a in range(nr):
            s = T[ip, a] * fo[OUT_F_PISTON]
            for b in range(nr):
                s -= tr.Kz[a, b] * zz[b] + tr.Cz[a, b] * zzd[b]
            for k in range(5):
                s += w.jz[k, a] * fo[OUT_TORQUES + k]
            tau_z[a] = s
        nle_reduced(tr, w, hj)
        mass_reduced(tr, w)
        if reduced_accelerations(tr, w, tau_z, zdd, lam) != 0:
            return n + 1
        if signal_row(tr, w, fo, zdd, q, v, acc, sys, s_dep, s_st, out[n]) != 0:
            return n + 1
    return 0


def signal_row(tr, w, fo, zdd, q, v, acc, sys, s_dep, s_st, o):
    """One row of SIGNAL_NAMES into o at joint state (q, v), after the tree pass, the
    forces (fo of :func:`~crank_slider.force_kernels.applied_scalars`) and the
    reduced accelerations zdd at that state (as :func:`reduced_rhs` and
    :func:`signals_at` leave them). acc (5,), sys (3 nc, 3 nc + 1), s_dep (3 nc,),
    s_st (5,) scratch. Returns 0, or 1 for a singular dependent block."""
    nj = tr.ints[0]
    nr = tr.ints[1]
    nc3 = 3 * tr.ints[2]
    ip = tr.ints[4]
    ip_dep = tr.ints[6]
    area = tr.floats[2]
    nm = tr.pm_q.shape[0]
    theta = 0.0
    theta_dot = 0.0
    for i in range(nj):
        theta += tr.pth_q[i] * q[i]
        theta_dot += tr.pth_q[i] * v[i]
    station_accelerations(tr, w, zdd, acc)
    # rigid direction: s[crank] = 1, G[:, dep] s[dep] = -G[:, crank]
    cc = tr.crank_col[0]
    for a in range(nc3):
        for b in range(nc3):
            sys[a, b] = w.G[a, tr.dep[b]]
        sys[a, nc3] = -w.G[a, cc]
    if _gauss_solve(sys, nc3) != 0:
        return 1
    for b in range(nc3):
        s_dep[b] = sys[b, nc3]
    for k in range(5):
        s = w.jz[k, cc]
        for b in range(nc3):
            s += w.jz[k, tr.dep[b]] * s_dep[b]
        s_st[k] = s
    s_ip = s_dep[ip_dep]
    half = 0.5 * (s_st[_J1] + s_st[_J2])
    theta_ddot = 0.0
    for c in range(nr):
        theta_ddot += tr.p_theta[c] * zdd[c]
    p_gas = fo[OUT_P_GAS]
    f0 = OUT_FRICTION
    o[0] = theta
    o[1] = theta_dot
    o[2] = theta_ddot
    o[3] = q[ip]
    o[4] = v[ip]
    o[5] = p_gas
    o[6] = -p_gas * area * s_ip
    o[7] = -fo[OUT_T_LOAD] * s_st[_FLY]
    t_terms = (fo[f0] * s_ip, fo[f0 + 1] * s_ip, fo[f0 + 2] * s_ip,
               fo[f0 + 3] * s_st[_GEAR], fo[f0 + 4] * half, fo[f0 + 5] * half)
    o[8] = t_terms[0] + t_terms[1] + t_terms[2] + t_terms[3] + t_terms[4] + t_terms[5]
    ke, pe, se = energies(tr, w)
    o[9] = ke
    o[10] = pe + se
    r = 0.0
    for a in range(nc3):
        if abs(w.res[a]) > r:
            r = abs(w.res[a])
    o[11] = r
    o[12] = 0.0
    for k in range(6):
        o[13 + k] = t_terms[k]
        o[19 + k] = fo[f0 + k]
    b0 = 25
    for m in range(nm):
        x = 0.0
        xd = 0.0
        for i in range(nj):
            x += tr.pm_q[m, i] * q[i]
            xd += tr.pm_q[m, i] * v[i]
        o[b0 + 2 * m] = x
        o[b0 + 2 * m + 1] = xd
    b1 = b0 + 2 * nm
    o[b1] = w.ang[_GEAR]
    o[b1 + 1] = w.ang[_FLY]
    o[b1 + 2] = w.ang[_GEAR] - w.ang[_J1]
    o[b1 + 3] = w.w_st[_GEAR]
    o[b1 + 4] = w.w_st[_FLY]
    o[b1 + 5] = w.w_st[_GEAR] - w.w_st[_J1]
    o[b1 + 6] = acc[_GEAR]
    o[b1 + 7] = acc[_FLY]
    o[b1 + 8] = acc[_GEAR] - acc[_J1]
    return 0


_COMPILED: dict | None = None


def kernels() -> dict | None:
    """:func:`reduced_rhs`, :func:`rk4_steps`, :func:`signals_at` compiled by numba (with
    the compiled force kernel), by name; None when numba is missing."""
    global _COMPILED
    if _COMPILED is None:
        fks = fk.kernels()
        if fks is None:
            return None
        from . import tree_kernel as _tk  # numba is there: its fast-math set is defined

        _COMPILED = _jit.compile_functions(
            [joint_state, reduced_rhs, rk4_steps, rk4_steps_signals, signals_at, signal_row,
             _full_row, hermite_eval, _stage_failure],
            overrides={"applied_scalars": fks["applied_scalars"],
                       "force_powers": fks["force_powers"]},
            inline=("joint_state",),
            # the tree kernels' fast-math set (no no-NaN / no-Inf assumption: a
            # non-finite state stays detectable): 28.4-29.5 against 33.1 us CPU a
            # right-hand side in the RK4 loop (A/B in one process, best of 100)
            options={"fastmath": _tk._FASTMATH, "error_model": "numpy"})
    return _COMPILED


def tree_arrays(plant: CrankSlider):
    """The plant's :func:`~crank_slider.tree_kernel.export_tree` (made once per plant)."""
    tr = plant.__dict__.get("_tree_arrays")
    if tr is None:
        tr = export_tree(plant)
        plant.__dict__["_tree_arrays"] = tr
    return tr


def _compiled_forcing(plant: CrankSlider, forcing: Forcing):
    """compile_forcing, remembered per plant for the last few forcings with the same gas
    table object, crankcase pressure, friction flag and constant load (packing the
    1441-row gas table costs ~20 ms, a quarter of a cycle's budget at real time)."""
    table = fk._table_of(forcing.gas) if forcing.gas is not None else None
    load = forcing.load
    if (forcing.gas is not None and table is None) or isinstance(load, bool) \
            or not isinstance(load, (int, float)):
        return fk.compile_forcing(plant, forcing)  # raises for the uncompilable; no cache
    key = (id(table), float(forcing.crankcase_pressure), bool(forcing.friction), float(load))
    cache = plant.__dict__.setdefault("_forcing_cache", {})
    hit = cache.get(key)
    if hit is not None and hit[0] is table:  # the table held: its id cannot be reused
        return hit[1]
    cf = fk.compile_forcing(plant, forcing)
    if len(cache) >= 8:
        cache.pop(next(iter(cache)))
    cache[key] = (table, cf)
    return cf


def _scratch(plant: CrankSlider):
    """(TreeArrays, TreeWork) of the plant for the Python-called kernels (made once)."""
    s = plant.__dict__.get("_tree_work")
    if s is None:
        tr = tree_arrays(plant)
        s = (tr, new_work(tr))
        plant.__dict__["_tree_work"] = s
    return s


def project(plant: CrankSlider, q: np.ndarray, v: np.ndarray | None, *, tol: float = 1e-14,
            max_iter: int = 50) -> tuple[np.ndarray, np.ndarray | None]:
    """A reduced plant's (q, v) moved onto the closures (compiled
    :func:`~crank_slider.tree_kernel.project_state`): the Newton steps of
    ``CrankSlider.project_position`` on the dependent joints (the basis' unit
    columns) to ``tol`` (m) in at most ``max_iter`` steps, then, if v is given,
    the dependent velocities of ``project_velocity``. Raises AssemblyError as
    project_position does (residual above 1e3 tol after max_iter steps)."""
    from .plant import AssemblyError

    tr, w = _scratch(plant)
    q = np.array(q, dtype=float)
    vv = np.zeros_like(q) if v is None else np.array(v, dtype=float)
    info = np.zeros(2)
    if project_state(tr, w, q, vv, float(tol), int(max_iter), info) != 0:
        raise np.linalg.LinAlgError("singular closure Jacobian on the dependent joints")
    if not info[1] < 1e3 * tol:
        raise AssemblyError(f"closure residual {info[1]:.3g} m after {max_iter} Newton steps")
    return q, (None if v is None else vv)


class ReducedKernel:
    """A reduced plant and a forcing, ready for the compiled kernels.

    Parameters
    ----------
    plant : CrankSlider
        A reduced elastic plant (``reduction="modal"``).
    forcing : Forcing
        Must be compilable (:func:`crank_slider.force_kernels.compile_forcing`
        raises :class:`~crank_slider.force_kernels.ForcingNotCompilable`
        otherwise).

    Attributes
    ----------
    nr, ny : int
        Reduced coordinates and the size of the state ``(z, z_dot, works)``.
    form : {"exact", "floating"}
        The right-hand side the kernels run: :func:`reduced_rhs` on the plant's
        tree, or :func:`crank_slider.floating_kernel.floating_rhs` (the plant's
        ``ModalReduction(form=...).form_for(plant.spec)``).
    compiled : bool
        Whether numba compiled the kernels (else the same functions run in Python).
    """

    def __init__(self, plant: CrankSlider, forcing: Forcing) -> None:
        if plant.basis is None:
            raise ValueError("ReducedKernel needs a reduced plant (reduction='modal')")
        self.plant = plant
        self.forcing = forcing
        self.cf = _compiled_forcing(plant, forcing)
        #: "exact" or "floating": the right-hand side the loops run
        #: (ModalReduction.form_for this plant's lumping: "auto" resolved)
        self.form = plant.reduction.form_for(plant.spec)
        if self.form == "floating":
            from . import floating_kernel as flk

            # the floating-frame form: the same loops and signal row, its own arrays;
            # floating_rhs rewrites the tail's virtual rows of T: a copy per kernel
            fa = flk.floating_arrays(plant)
            self.tr = fa._replace(tail=fa.tail._replace(T=fa.tail.T.copy()))
            k = flk.kernels()
            self.compiled = k is not None
            self._k = k if k is not None else flk.python_kernels()
            self.work = flk.new_floating_work(self.tr)
            n_hj = int(self.tr.tail.ints[0])
        else:
            self.tr = tree_arrays(plant)
            k = kernels()
            self.compiled = k is not None
            g = globals()
            self._k = k if k is not None else {n: g[n] for n in (
                "reduced_rhs", "rk4_steps", "rk4_steps_signals", "signals_at", "hermite_eval")}
            self.work = new_work(self.tr)
            n_hj = int(self.tr.ints[0])
        tr = self.tr
        self.nr = int(tr.ints[1])
        nj, nc3 = int(tr.ints[0]), 3 * int(tr.ints[2])
        self.ny = 2 * self.nr + N_WORKS
        self._hj = np.zeros(n_hj)
        self._fo = np.zeros(fk.N_OUT)
        self._tau = np.zeros(self.nr)
        self._zdd = np.zeros(self.nr)
        self._lam = np.zeros(nc3)
        self._q = np.zeros(nj)
        self._v = np.zeros(nj)
        self._yt = np.zeros(self.ny)
        self._k2, self._k3, self._k4 = (np.zeros(self.ny) for _ in range(3))
        t = plant.basis.T
        self.T, self.T_pinv = t, plant.basis.T_pinv

    def _common(self):
        return (self.tr, self.work, self._hj, self.cf.consts, self.cf.gas_tab, self._fo,
                self._tau, self._zdd, self._lam)

    # ------------------------------------------------------------ state maps
    def to_reduced(self, y: np.ndarray) -> np.ndarray | None:
        """(z, z_dot, works) of a full state (q, v, works), or None if (q, v) is not in
        the basis' subspace (to 1e-12 of its size)."""
        nq = self.T.shape[0]
        q, v, wk = y[:nq], y[nq:2 * nq], y[2 * nq:]
        z, zd = self.T_pinv @ q, self.T_pinv @ v
        scale_q = max(1.0, float(np.max(np.abs(q))))
        scale_v = max(1.0, float(np.max(np.abs(v))))
        if (np.max(np.abs(self.T @ z - q)) > 1e-12 * scale_q
                or np.max(np.abs(self.T @ zd - v)) > 1e-12 * scale_v):
            return None
        return np.concatenate([z, zd, wk])

    def to_full(self, yz: np.ndarray) -> np.ndarray:
        """Full states (..., nq + nv + 9) of reduced ones (..., ny)."""
        nr = self.nr
        yz = np.asarray(yz)
        return np.concatenate([yz[..., :nr] @ self.T.T, yz[..., nr:2 * nr] @ self.T.T,
                               yz[..., 2 * nr:]], axis=-1)

    # -------------------------------------------------------------- kernels
    def rhs(self, t: float, yz: np.ndarray) -> np.ndarray:
        """dy_z/dt at (t, y_z), shape (ny,)."""
        dy = np.zeros(self.ny)
        info = self._k["reduced_rhs"](*self._common(), self._q, self._v, float(t),
                                      np.ascontiguousarray(yz, dtype=float), dy)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular reduced KKT matrix (pivot {info})")
        return dy

    def steps(self, t_a: float, t_b: float, n: int, yz0: np.ndarray
              ) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """n RK4 steps from (t_a, yz0) to t_b: (status, steps done, states (n+1, ny),
        derivatives (n+1, ny), and both as full states (n+1, nq + nv + 9)); status as
        :func:`rk4_steps`."""
        ys = np.empty((n + 1, self.ny))
        fs = np.empty((n + 1, self.ny))
        nf = 2 * self.T.shape[0] + N_WORKS
        yf = np.empty((n + 1, nf))
        ff = np.empty((n + 1, nf))
        ys[0] = yz0
        status, k = self._k["rk4_steps"](*self._common(), self._q, self._v, self._yt,
                                         self._k2, self._k3, self._k4, float(t_a), float(t_b),
                                         int(n), ys, fs, yf, ff)
        return int(status), int(k), ys, fs, yf, ff

    def steps_signals(self, t_a: float, t_b: float, n: int, yz0: np.ndarray,
                      sig_idx: np.ndarray
                      ) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                 np.ndarray]:
        """:meth:`steps`, and the signals (m, len(SIGNAL_NAMES)) at the step ends
        ``sig_idx`` (m,) (ascending indices in 0..n, 0 the start): the 7th item, rows
        past the steps done not written (:func:`rk4_steps_signals`)."""
        ys = np.empty((n + 1, self.ny))
        fs = np.empty((n + 1, self.ny))
        nf = 2 * self.T.shape[0] + N_WORKS
        yf = np.empty((n + 1, nf))
        ff = np.empty((n + 1, nf))
        sig_idx = np.ascontiguousarray(sig_idx, dtype=np.int64)
        sig = np.zeros((sig_idx.size, _N_SIG))
        ys[0] = yz0
        status, k = self._k["rk4_steps_signals"](
            *self._common(), self._q, self._v, self._yt, self._k2, self._k3, self._k4,
            float(t_a), float(t_b), int(n), ys, fs, yf, ff, sig_idx, sig)
        return int(status), int(k), ys, fs, yf, ff, sig

    def dense(self, ts: np.ndarray, ys: np.ndarray, fs: np.ndarray) -> CompiledHermite:
        """The dense output through full step-end states and derivatives."""
        return CompiledHermite(ts, ys, fs, self._k["hermite_eval"])

    def signals(self, t: np.ndarray, q: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
        """Every signal of SIGNAL_NAMES at the states (q[i], v[i]) and times t[i]."""
        out = self.signal_array(t, q, v)
        return {k: out[:, j].copy() for j, k in enumerate(SIGNAL_NAMES)}

    def signal_array(self, t: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """:meth:`signals` as one array (n, len(SIGNAL_NAMES)), columns in SIGNAL_NAMES
        order."""
        t = np.ascontiguousarray(t, dtype=float)
        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        v = np.ascontiguousarray(np.atleast_2d(v), dtype=float)
        out = np.zeros((t.size, _N_SIG))
        if t.size == 0:
            return out
        bad = self._k["signals_at"](*self._common(), t, q, v, out)
        if bad != 0:
            raise np.linalg.LinAlgError(f"singular reduced KKT matrix at sample {bad - 1}")
        return out


class CompiledHermite:
    """integrators._Hermite evaluated by the compiled :func:`hermite_eval`: call with
    times (m,) or a scalar to get states (n, m)."""

    def __init__(self, ts, ys, fs, kernel) -> None:
        self.t = np.ascontiguousarray(ts, dtype=float)
        self.y = np.ascontiguousarray(ys, dtype=float)
        self.f = np.ascontiguousarray(fs, dtype=float)
        self._kernel = kernel

    def __call__(self, t) -> np.ndarray:
        tt = np.ascontiguousarray(np.atleast_1d(np.asarray(t, dtype=float)))
        return self._kernel(self.t, self.y, self.f, tt, np.empty((self.y.shape[1], tt.size)))
