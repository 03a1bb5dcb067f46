"""scipy's Radau IIA (order 5) step loop compiled (numba), on the full lumped plant's kernel.

:func:`radau_run` is the step loop of :class:`scipy.integrate.Radau` as
``solve_ivp(..., method="Radau", jac=..., dense_output=True)`` runs it - the
tableau and constants imported from ``scipy.integrate._ivp.radau`` (not
retyped), the same initial-step selection (``select_initial_step``, order 3),
simplified Newton iteration (``solve_collocation_system``: at most
``NEWTON_MAXITER`` iterations, its convergence-rate test and tolerance
``max(10 eps / rtol, min(0.03, rtol ** 0.5))``), error estimate (with the
second estimate after a rejection), step-size control (``predict_factor``,
the safety factor from the iteration count, factors in [0.2, 10], the step
kept below a growth of 1.2, the Jacobian recomputed after slow convergence)
and dense output (``RadauDenseOutput``'s cubic, evaluated by
:func:`dense_eval` as ``OdeSolution`` picks its segments) - on
:func:`crank_slider.full_kernel.full_rhs` and its modal Jacobian
:func:`crank_slider.full_kernel.full_jac`.

Newton systems. The modal Jacobian of the state y = (q, v, works) (nj, nj, 9)
is J = [[0, I, 0], [Aq, Av, 0], [0, 0, 0]] (Aq = -A K, Av = -A C), so each of
scipy's n x n systems (c I - J) x = b (c = MU / h, real or complex) is solved
through one nj x nj system (52 x 52 instead of 113 x 113)::

    (c^2 I - c Av - Aq) x_q = b_v + c b_q - Av b_q,   x_v = c x_q - b_q,   x_w = b_w / c,

the same solution to rounding. The LU factorisations are this module's own
(:func:`lu_factor`, partial pivoting as LAPACK's ``getrf``): LAPACK called
from numba (``cython_lapack``) cannot be cached on disk, which cost 56 s of
compilation in every process (``radau-proto``), while these are compiled
once per machine. Only the order of the floating-point sums differs from
scipy's, so the accepted steps agree with scipy's run on the same right-hand
side until the chaotic parts of the run (friction's sign changes) make them
part (``tests/test_compiled_radau.py``).

What ``SolveIvp("Radau", project_tol=...)`` adds to scipy's loop is here too:
after an accepted step whose closure error (the right-hand side's residual at
the step's end, ``TreeWork.res``) exceeds ``proj_tol`` the loop pauses;
:meth:`RadauKernel.run` projects the state onto the closures (its
``projector``: :meth:`~crank_slider.full_kernel.FullKernel.project`, compiled,
a few times a chunk) after ``on_batch`` has seen the steps (events are located
on the steps' own dense output, which ends at the unprojected state), refreshes
``f`` by :func:`rhs_into` (within the right-hand-side budget) and the stop
events' values at the projected state, and resumes. Stop events with a linear
form pause the loop after the step across which they change sign, as in
:mod:`crank_slider.dop853_kernel`.

:class:`RadauKernel` holds a PlantODE's kernel copy, its compiled forcing and
the scratch; :class:`~crank_slider.integrators.CompiledRadau` is the
integrator that ``simulate`` uses. Units: SI (s, and the state's rad, m,
rad/s, m/s, J).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate._ivp import radau as _sr

from . import _jit
from ._compiled_dense import RadauDense
from .full_kernel import _N_TREE, _WORK_LAYOUT, full_jac, full_rhs
from .full_kernel import kernels as _full_kernels

__all__ = ["RadauKernel", "RadauDense", "radau_run", "dense_eval", "lu_factor", "lu_solve",
           "kernels", "STATUS_RUNNING", "STATUS_FINISHED", "STATUS_PAUSED", "STATUS_TOO_SMALL",
           "STATUS_SINGULAR", "STATUS_BUDGET", "NST"]

# scipy's Radau IIA constants (scipy.integrate._ivp.radau), as numba constants
C = np.ascontiguousarray(_sr.C, dtype=float)
E = np.ascontiguousarray(_sr.E, dtype=float)
T = np.ascontiguousarray(_sr.T, dtype=float)
TI = np.ascontiguousarray(_sr.TI, dtype=float)  # TI_REAL = TI[0], TI_COMPLEX = TI[1] + 1j TI[2]
P = np.ascontiguousarray(_sr.P, dtype=float)
MU_REAL = float(_sr.MU_REAL)
MU_COMPLEX = complex(_sr.MU_COMPLEX)
NEWTON_MAXITER = int(_sr.NEWTON_MAXITER)
MIN_FACTOR = float(_sr.MIN_FACTOR)
MAX_FACTOR = float(_sr.MAX_FACTOR)
EPS = float(np.finfo(float).eps)

STATUS_RUNNING = 0     # max_steps accepted steps done, t_bound not reached: call again
STATUS_FINISHED = 1    # reached t_bound
STATUS_PAUSED = 2      # a stop event changed sign (st[S_STOP]) or the closures drifted
                       # (st[S_PROJ]) in the last step: handle it, call again
STATUS_TOO_SMALL = -1  # scipy's "Required step size is less than spacing between numbers."
STATUS_SINGULAR = -2   # a singular mass or closure matrix in a right-hand side or Jacobian
STATUS_BUDGET = -3     # the next right-hand side would pass nfev_cap

# the solver's state between calls, st[...]: time (s), step (s), the previous step and
# error norm (-1: None), start of the last step (s), flags (dense output of a last step,
# LU factors present, Jacobian current), the counters, the pause flags, and the h
# (s) at which the LU factors were made (scipy may reuse them for a clipped last step)
(S_T, S_H, S_HOLD, S_ENOLD, S_TOLD, S_HAVESOL, S_HAVELU, S_CURJAC, S_NFEV, S_NJEV, S_NLU,
 S_NSTEP, S_NREJ, S_STOP, S_PROJ, S_HLU) = range(16)
NST = 16

#: header row of TreeWork.res (the closure residual, m) in full_kernel's packed buffers
RES_ROW = _N_TREE + [name for name, _, _ in _WORK_LAYOUT].index("res")


# ------------------------------------------------------------------ linear algebra
def lu_factor(a, piv):
    """a = P L U in place (partial pivoting, row swaps as LAPACK's getrf: piv[k] the row
    swapped with k); real or complex a (m, m). Returns 0, or k + 1 for a zero pivot."""
    m = a.shape[0]
    for k in range(m):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, m):
            v = abs(a[i, k])
            if v > big:
                big = v
                p = i
        piv[k] = p
        if big == 0.0:
            return k + 1
        if p != k:
            for j in range(m):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        d = 1.0 / a[k, k]
        for i in range(k + 1, m):
            a[i, k] *= d
        # rank-1 update of the trailing block, row by row (contiguous inner loop)
        for i in range(k + 1, m):
            lik = a[i, k]
            if lik != 0.0:
                for j in range(k + 1, m):
                    a[i, j] -= lik * a[k, j]
    return 0


def lu_solve(a, piv, b):
    """b := (P L U)^-1 b in place, with a, piv from :func:`lu_factor`."""
    m = a.shape[0]
    for k in range(m):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(m):
        s = b[i]
        for j in range(i):
            s -= a[i, j] * b[j]
        b[i] = s
    for i in range(m - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, m):
            s -= a[i, j] * b[j]
        b[i] = s / a[i, i]


def _solve_real(nj, c, Av, LU, piv, b, x, r):
    """x = (c I - J)^-1 b (n,) by the second-order structure (module docstring); LU, piv
    the factors of c^2 I - c Av - Aq; r (nj,) scratch."""
    n = b.size
    for i in range(nj):
        s = b[nj + i] + c * b[i]
        row = Av[i]
        for j in range(nj):
            s -= row[j] * b[j]
        r[i] = s
    lu_solve(LU, piv, r)
    for i in range(nj):
        x[i] = r[i]
        x[nj + i] = c * r[i] - b[i]
    for i in range(2 * nj, n):
        x[i] = b[i] / c


def _solve_cplx(nj, c, Av, LU, piv, br, bi, xr, xi, r):
    """xr + i xi = (c I - J)^-1 (br + i bi), c complex; r (nj,) complex scratch."""
    n = br.size
    for i in range(nj):
        sr = 0.0
        si = 0.0
        row = Av[i]
        for j in range(nj):
            sr += row[j] * br[j]
            si += row[j] * bi[j]
        r[i] = complex(br[nj + i], bi[nj + i]) + c * complex(br[i], bi[i]) - complex(sr, si)
    lu_solve(LU, piv, r)
    for i in range(nj):
        z = r[i]
        xr[i] = z.real
        xi[i] = z.imag
        xv = c * z - complex(br[i], bi[i])
        xr[nj + i] = xv.real
        xi[nj + i] = xv.imag
    for i in range(2 * nj, n):
        xw = complex(br[i], bi[i]) / c
        xr[i] = xw.real
        xi[i] = xw.imag


def _factor(nj, h, Aq, Av, LUr, pivr, LUc, pivc, st):
    """The real and complex reduced Newton matrices at step h (s), factorised (two LU,
    as scipy's two ``lu`` calls). Returns 0 or the zero pivot."""
    cr = MU_REAL / h
    cc = MU_COMPLEX / h
    for i in range(nj):
        for j in range(nj):
            LUr[i, j] = -cr * Av[i, j] - Aq[i, j]
            LUc[i, j] = -cc * Av[i, j] - Aq[i, j]
        LUr[i, i] += cr * cr
        LUc[i, i] += cc * cc
    st[S_NLU] += 2
    st[S_HLU] = h
    info = lu_factor(LUr, pivr)
    if info != 0:
        return info
    return lu_factor(LUc, pivc)


# ------------------------------------------------------------------ plant calls
def rhs_into(fb, ib, hdr, consts, gas, t, y, dy, st):
    """dy = f(t, y) (full_rhs), counted in st[S_NFEV]; returns 0 or the singular pivot."""
    st[S_NFEV] += 1
    return full_rhs(fb, ib, hdr, consts, gas, t, y, dy)


def _jac(fb, ib, hdr, nj, y, J, Aq, Av, st):
    """The modal Jacobian at y (full_jac) and its blocks Aq = da/dq, Av = da/dv."""
    st[S_NJEV] += 1
    info = full_jac(fb, ib, hdr, y, J)
    for i in range(nj):
        for j in range(nj):
            Aq[i, j] = J[nj + i, j]
            Av[i, j] = J[nj + i, nj + j]
    return info


def _norm(x, scale):
    """scipy's ``norm(x / scale)``: the rms of x / scale."""
    s = 0.0
    for i in range(x.size):
        u = x[i] / scale[i]
        s += u * u
    return math.sqrt(s) / math.sqrt(x.size)


def _predict_factor(h_abs, h_abs_old, error_norm, error_norm_old):
    """scipy's ``predict_factor`` (h_abs_old, error_norm_old < 0 for None)."""
    if error_norm_old < 0 or h_abs_old < 0 or error_norm == 0:
        multiplier = 1.0
    else:
        multiplier = h_abs / h_abs_old * (error_norm_old / error_norm) ** 0.25
    if error_norm == 0:
        return np.inf
    return min(1.0, multiplier) * error_norm ** -0.25


def _closure_error(fb, hdr, res_row):
    """Largest |closure residual| (m) of the last right-hand side or Jacobian's state."""
    o = hdr[res_row, 0]
    m = 0.0
    for i in range(hdr[res_row, 1]):
        a = abs(fb[o + i])
        if a > m:
            m = a
    return m


# ------------------------------------------------------------------ the loop
def radau_run(fb, ib, hdr, consts, gas, nj, t_bound, rtol, atol, max_steps, first, nfev_cap,
              ev_rows, ev_c, ev_dir, g_prev, proj_tol, res_row, st, y, f, y_old, Qlast, J, Aq,
              Av, LUr, pivr, LUc, pivc, Ts, Yold, Qd):
    """Accepted Radau steps of the plant from (st[S_T], y) towards t_bound (> st[S_T]).

    Parameters
    ----------
    fb, ib, hdr, consts, gas
        :func:`~crank_slider.full_kernel.full_rhs`'s packed model and forcing.
    nj : int
        Joints (the state is (q, v, works), n = 2 nj + 9).
    t_bound : float
        End of the chunk (s).
    rtol : float
    atol : ndarray, shape (n,)
    max_steps : int
        Accepted steps to do at most in this call (the buffers' length).
    first : float
        0: a fresh start as ``solve_ivp`` makes it (f = fun(t, y), the Jacobian,
        scipy's ``select_initial_step``); > 0: the same with that first step
        (s; ``first_step``); < 0: resume from ``st`` and the arrays (after a
        pause; ``f`` may have been refreshed by the caller).
    nfev_cap : float
        Right-hand sides allowed in all (st[S_NFEV] counts them): one that would
        pass it is not evaluated (``STATUS_BUDGET``; the state is the last
        accepted step's).
    ev_rows, ev_c, ev_dir : ndarray, shape (ne, n), (ne,), (ne,)
        Stop events g = ev_rows @ y + ev_c, ``direction`` as in solve_ivp: after
        a step across which one changes sign (``find_active_events``' test) the
        loop pauses (st[S_STOP] = 1).
    g_prev : ndarray, shape (ne,)
        In/out: their values at st[S_T].
    proj_tol : float
        Closure error (m) above which an accepted step pauses the loop for a
        projection (st[S_PROJ] = 1); 0: never.
    res_row : int
        :data:`RES_ROW`.
    st : ndarray, shape (NST,)
        In/out: the solver state (``S_*``).
    y, f : ndarray, shape (n,)
        In/out: the state and its derivative at st[S_T].
    y_old, Qlast : (n,), (n, 3)
        In/out: the last step's start state and dense-output coefficients (the
        Newton iteration's first guess).
    J, Aq, Av, LUr, pivr, LUc, pivc
        In/out: the Jacobian (n, n), its blocks (nj, nj) and the factors of the
        reduced Newton matrices (nj, nj), real and complex, and their pivots.
    Ts, Yold, Qd : (max_steps + 1,), (max_steps, n), (max_steps, n, 3)
        Out: step ends Ts[0..k] (Ts[0] the start), each step's start state and
        its dense-output coefficients (``RadauDenseOutput.Q``).

    Returns
    -------
    (status, k)
        k accepted steps written; status one of ``STATUS_*``.
    """
    n = y.size
    newton_tol = max(10 * EPS / rtol, min(0.03, rtol ** 0.5))
    Z0 = np.empty((3, n))
    Z = np.empty((3, n))
    W = np.empty((3, n))
    F = np.empty((3, n))
    dW = np.empty((3, n))
    yz = np.empty(n)
    scale = np.empty(n)
    fr = np.empty(n)
    fcr = np.empty(n)
    fci = np.empty(n)
    err = np.empty(n)
    ze = np.empty(n)
    tmp = np.empty(n)
    y_new = np.empty(n)
    f_new = np.empty(n)
    rr = np.empty(nj)
    rc = np.empty(nj, dtype=np.complex128)
    t = st[S_T]
    if first >= 0.0:
        # Radau.__init__: f0, J at (t0, y0), the first step; no LU, no dense output
        if st[S_NFEV] + 1 > nfev_cap:
            return STATUS_BUDGET, 0
        if rhs_into(fb, ib, hdr, consts, gas, t, y, f, st) != 0:
            return STATUS_SINGULAR, 0
        if _jac(fb, ib, hdr, nj, y, J, Aq, Av, st) != 0:
            return STATUS_SINGULAR, 0
        st[S_HAVESOL] = 0.0
        st[S_HAVELU] = 0.0
        st[S_CURJAC] = 1.0
        st[S_HOLD] = -1.0
        st[S_ENOLD] = -1.0
        interval = abs(t_bound - t)
        if first > 0.0:
            st[S_H] = first
        else:
            # select_initial_step (common.py), direction +1, error estimator order 3
            for i in range(n):
                scale[i] = atol[i] + abs(y[i]) * rtol
            d0 = _norm(y, scale)
            d1 = _norm(f, scale)
            if d0 < 1e-5 or d1 < 1e-5:
                h0 = 1e-6
            else:
                h0 = 0.01 * d0 / d1
            h0 = min(h0, interval)
            for i in range(n):
                yz[i] = y[i] + h0 * f[i]
            if st[S_NFEV] + 1 > nfev_cap:
                return STATUS_BUDGET, 0
            if rhs_into(fb, ib, hdr, consts, gas, t + h0, yz, f_new, st) != 0:
                return STATUS_SINGULAR, 0
            for i in range(n):
                tmp[i] = f_new[i] - f[i]
            d2 = _norm(tmp, scale) / h0
            if d1 <= 1e-15 and d2 <= 1e-15:
                h1 = max(1e-6, h0 * 1e-3)
            else:
                h1 = (0.01 / max(d1, d2)) ** (1.0 / 4.0)
            st[S_H] = min(100 * h0, h1, interval)
    Ts[0] = t
    st[S_STOP] = 0.0
    st[S_PROJ] = 0.0
    k = 0
    while k < max_steps:
        # ----- Radau._step_impl
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        h_abs = st[S_H]
        h_abs_old = st[S_HOLD]
        error_norm_old = st[S_ENOLD]
        if h_abs < min_step:
            h_abs = min_step
            h_abs_old = -1.0
            error_norm_old = -1.0
        rejected = False
        accepted = False
        n_iter = 0
        rate = -1.0
        error_norm = 0.0
        safety = 0.0
        h = h_abs
        t_new = t
        while not accepted:
            if h_abs < min_step:
                return STATUS_TOO_SMALL, k
            h = h_abs
            t_new = t + h
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            if st[S_HAVESOL] > 0:
                # Z0 = self.sol(t + h C).T - y: the last step's cubic
                told = st[S_TOLD]
                hold = t - told
                for s in range(3):
                    x = (t + h * C[s] - told) / hold
                    x2 = x * x
                    x3 = x2 * x
                    for i in range(n):
                        Z0[s, i] = Qlast[i, 0] * x + Qlast[i, 1] * x2 + Qlast[i, 2] * x3 \
                            + y_old[i] - y[i]
            else:
                for s in range(3):
                    for i in range(n):
                        Z0[s, i] = 0.0
            for i in range(n):
                scale[i] = atol[i] + abs(y[i]) * rtol
            converged = False
            while not converged:
                if st[S_HAVELU] == 0:
                    if _factor(nj, h, Aq, Av, LUr, pivr, LUc, pivc, st) != 0:
                        return STATUS_SINGULAR, k
                    st[S_HAVELU] = 1.0
                hl = st[S_HLU]
                c_r = MU_REAL / hl      # the factors' own shifts
                c_c = MU_COMPLEX / hl
                # ----- solve_collocation_system
                m_r = MU_REAL / h
                m_c = MU_COMPLEX / h
                for s in range(3):
                    for i in range(n):
                        W[s, i] = TI[s, 0] * Z0[0, i] + TI[s, 1] * Z0[1, i] + TI[s, 2] * Z0[2, i]
                        Z[s, i] = Z0[s, i]
                dW_norm_old = -1.0
                rate = -1.0
                converged = False
                it = 0
                for it in range(NEWTON_MAXITER):
                    if st[S_NFEV] + 3 > nfev_cap:
                        return STATUS_BUDGET, k
                    for s in range(3):
                        for i in range(n):
                            yz[i] = y[i] + Z[s, i]
                        if rhs_into(fb, ib, hdr, consts, gas, t + h * C[s], yz, F[s], st) != 0:
                            return STATUS_SINGULAR, k
                    finite = True
                    for s in range(3):
                        for i in range(n):
                            if not np.isfinite(F[s, i]):
                                finite = False
                    if not finite:
                        break
                    for i in range(n):
                        fr[i] = F[0, i] * TI[0, 0] + F[1, i] * TI[0, 1] + F[2, i] * TI[0, 2] \
                            - m_r * W[0, i]
                        re = F[0, i] * TI[1, 0] + F[1, i] * TI[1, 1] + F[2, i] * TI[1, 2]
                        im = F[0, i] * TI[2, 0] + F[1, i] * TI[2, 1] + F[2, i] * TI[2, 2]
                        z = complex(re, im) - m_c * complex(W[1, i], W[2, i])
                        fcr[i] = z.real
                        fci[i] = z.imag
                    _solve_real(nj, c_r, Av, LUr, pivr, fr, dW[0], rr)
                    _solve_cplx(nj, c_c, Av, LUc, pivc, fcr, fci, dW[1], dW[2], rc)
                    ss = 0.0
                    for s in range(3):
                        for i in range(n):
                            u = dW[s, i] / scale[i]
                            ss += u * u
                    dW_norm = math.sqrt(ss) / math.sqrt(3.0 * n)
                    if dW_norm_old >= 0:
                        rate = dW_norm / dW_norm_old
                    if rate >= 0 and (rate >= 1 or rate ** (NEWTON_MAXITER - it) / (1 - rate)
                                      * dW_norm > newton_tol):
                        break
                    for s in range(3):
                        for i in range(n):
                            W[s, i] += dW[s, i]
                    for s in range(3):
                        for i in range(n):
                            Z[s, i] = T[s, 0] * W[0, i] + T[s, 1] * W[1, i] + T[s, 2] * W[2, i]
                    if dW_norm == 0 or (rate >= 0 and rate / (1 - rate) * dW_norm < newton_tol):
                        converged = True
                        break
                    dW_norm_old = dW_norm
                n_iter = it + 1
                # -----
                if not converged:
                    if st[S_CURJAC] > 0:
                        break
                    if _jac(fb, ib, hdr, nj, y, J, Aq, Av, st) != 0:
                        return STATUS_SINGULAR, k
                    st[S_CURJAC] = 1.0
                    st[S_HAVELU] = 0.0
            if not converged:
                h_abs *= 0.5
                st[S_HAVELU] = 0.0
                st[S_NREJ] += 1
                continue
            c_r = MU_REAL / st[S_HLU]
            for i in range(n):
                y_new[i] = y[i] + Z[2, i]
                ze[i] = (Z[0, i] * E[0] + Z[1, i] * E[1] + Z[2, i] * E[2]) / h
                tmp[i] = f[i] + ze[i]
            _solve_real(nj, c_r, Av, LUr, pivr, tmp, err, rr)
            for i in range(n):
                scale[i] = atol[i] + max(abs(y[i]), abs(y_new[i])) * rtol
            error_norm = _norm(err, scale)
            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            if rejected and error_norm > 1:
                if st[S_NFEV] + 1 > nfev_cap:
                    return STATUS_BUDGET, k
                for i in range(n):
                    yz[i] = y[i] + err[i]
                if rhs_into(fb, ib, hdr, consts, gas, t, yz, f_new, st) != 0:
                    return STATUS_SINGULAR, k
                for i in range(n):
                    tmp[i] = f_new[i] + ze[i]
                _solve_real(nj, c_r, Av, LUr, pivr, tmp, err, rr)
                error_norm = _norm(err, scale)
            if error_norm > 1:
                fac = _predict_factor(h_abs, h_abs_old, error_norm, error_norm_old)
                h_abs *= max(MIN_FACTOR, safety * fac)
                st[S_HAVELU] = 0.0
                rejected = True
                st[S_NREJ] += 1
            else:
                accepted = True
        recompute_jac = n_iter > 2 and rate > 1e-3
        fac = _predict_factor(h_abs, h_abs_old, error_norm, error_norm_old)
        fac = min(MAX_FACTOR, safety * fac)
        if not recompute_jac and fac < 1.2:
            fac = 1.0
        else:
            st[S_HAVELU] = 0.0
        if st[S_NFEV] + 1 > nfev_cap:
            return STATUS_BUDGET, k
        if rhs_into(fb, ib, hdr, consts, gas, t_new, y_new, f_new, st) != 0:
            return STATUS_SINGULAR, k
        if recompute_jac:
            if _jac(fb, ib, hdr, nj, y_new, J, Aq, Av, st) != 0:
                return STATUS_SINGULAR, k
            st[S_CURJAC] = 1.0
        else:
            st[S_CURJAC] = 0.0
        st[S_HOLD] = st[S_H]
        st[S_ENOLD] = error_norm
        st[S_H] = h_abs * fac
        st[S_TOLD] = t
        st[S_NSTEP] += 1
        # the step's dense output: Q = Z^T P
        Qk = Qd[k]
        for i in range(n):
            for c in range(3):
                q_ic = Z[0, i] * P[0, c] + Z[1, i] * P[1, c] + Z[2, i] * P[2, c]
                Qk[i, c] = q_ic
                Qlast[i, c] = q_ic
            Yold[k, i] = y[i]
            y_old[i] = y[i]
            y[i] = y_new[i]
            f[i] = f_new[i]
        st[S_HAVESOL] = 1.0
        t = t_new
        st[S_T] = t
        k += 1
        Ts[k] = t
        hit = False
        for e in range(ev_c.size):
            g = ev_c[e]
            for i in range(n):
                g += ev_rows[e, i] * y[i]
            go = g_prev[e]
            g_prev[e] = g
            up = go <= 0 and g >= 0
            down = go >= 0 and g <= 0
            d = ev_dir[e]
            if (up and d > 0) or (down and d < 0) or ((up or down) and d == 0):
                hit = True
        if t - t_bound >= 0:
            if hit:
                st[S_STOP] = 1.0
            return STATUS_FINISHED, k
        if proj_tol > 0 and _closure_error(fb, hdr, res_row) > proj_tol:
            st[S_PROJ] = 1.0
        if hit:
            st[S_STOP] = 1.0
        if hit or st[S_PROJ] > 0:
            return STATUS_PAUSED, k
    return STATUS_RUNNING, k


def dense_eval(ts, Yold, Qd, tt, out):
    """out[:, j] = the Radau dense output at tt[j] (``OdeSolution(ts, interpolants)``:
    segment by searchsorted(ts, t, 'left') - 1, clipped; ``RadauDenseOutput``'s cubic
    y_old + Q (x, x^2, x^3), x = (t - t_old) / h). ts (m + 1,), Yold (m, n), Qd (m, n, 3),
    out (n, len(tt))."""
    m = Yold.shape[0]
    n = Yold.shape[1]
    for j in range(tt.size):
        t = tt[j]
        lo = 0
        hi = m + 1
        while lo < hi:  # searchsorted side="left": the first index with ts[idx] >= t
            mid = (lo + hi) // 2
            if ts[mid] < t:
                lo = mid + 1
            else:
                hi = mid
        seg = lo - 1
        if seg < 0:
            seg = 0
        if seg > m - 1:
            seg = m - 1
        t_old = ts[seg]
        x = (t - t_old) / (ts[seg + 1] - t_old)
        x2 = x * x
        x3 = x2 * x
        Q = Qd[seg]
        for i in range(n):
            out[i, j] = Q[i, 0] * x + Q[i, 1] * x2 + Q[i, 2] * x3 + Yold[seg, i]
    return out


_FUNCTIONS = (lu_factor, lu_solve, _solve_real, _solve_cplx, _factor, rhs_into, _jac, _norm,
              _predict_factor, _closure_error, radau_run, dense_eval)
_COMPILED: dict | None = None


#: fast-math flags of :func:`lu_solve`: without "reassoc", numba vectorises its reductions of
#: varying length (j < i) into code 2.5-3 times slower: 52 x 52 real / complex solve pair
#: 11.8 / 22.8 us with the loop's flags against 4.6 / 7.2 us with these (same process,
#: idle machine); a Newton iteration does one of each
LU_SOLVE_FASTMATH = frozenset({"nsz", "arcp", "contract"})


def kernels() -> dict | None:
    """This module's functions compiled by numba (calling the compiled ``full_rhs`` and
    ``full_jac``; ``cache=True``: compiled once per machine), by name; None when numba
    is missing."""
    global _COMPILED
    if _COMPILED is None:
        fk = _full_kernels()
        if fk is None:
            return None
        # fast-math without the no-NaN / no-Inf assumptions (a non-finite stage stays
        # detectable, as scipy's np.isfinite test needs), full_kernel's options; the
        # triangular solves without "reassoc" (LU_SOLVE_FASTMATH)
        _COMPILED = _jit.compile_functions(
            _FUNCTIONS, overrides={"full_rhs": fk["full_rhs"], "full_jac": fk["full_jac"]},
            options={"fastmath": {"nsz", "arcp", "contract", "reassoc"},
                     "error_model": "numpy"},
            function_options={"lu_solve": {"fastmath": set(LU_SOLVE_FASTMATH),
                                           "error_model": "numpy"}})
    return _COMPILED


class RadauKernel:
    """One PlantODE of the full lumped plant, ready for the compiled Radau loop.

    Parameters
    ----------
    ode : PlantODE
        With :attr:`~crank_slider.dynamics.PlantODE.full_kernel` (its own copy of the
        plant's packed kernel: runs in two threads do not share scratch) and a
        compiled forcing.

    Attributes
    ----------
    n, nj : int
        State size 2 nj + 9 and joints.
    """

    def __init__(self, ode) -> None:
        fkl = ode.full_kernel
        if fkl is None:
            raise ValueError("RadauKernel needs a PlantODE with a full_kernel "
                             f"({ode.full_kernel_reason})")
        k = kernels()
        if k is None:  # pragma: no cover - full_kernel needs numba too
            raise ValueError("numba is not available")
        self._k = k
        self.fkl = fkl
        cf = ode._compiled
        self._args = (fkl.fb, fkl.ib, fkl.hdr, cf.consts, cf.gas_tab)
        self.nj = fkl.nj
        self.n = fkl.ny
        nj, n = self.nj, self.n
        self.st = np.zeros(NST)
        self.f = np.zeros(n)
        self.y_old = np.zeros(n)
        self.Q = np.zeros((n, 3))
        self.J = np.zeros((n, n))
        self.Aq = np.zeros((nj, nj))
        self.Av = np.zeros((nj, nj))
        self.LUr = np.zeros((nj, nj))
        self.pivr = np.zeros(nj, dtype=np.int64)
        self.LUc = np.zeros((nj, nj), dtype=np.complex128)
        self.pivc = np.zeros(nj, dtype=np.int64)
        self.warm()

    def warm(self) -> None:
        """Compile (or load from numba's disk cache) the loop and the dense output with
        the argument types :meth:`run` passes: a call that does no step."""
        n = self.n
        st = np.zeros(NST)
        self._k["radau_run"](*self._args, self.nj, 1.0, 1e-4, np.ones(n), 0, -1.0, 0.0,
                             np.zeros((0, n)), np.zeros(0), np.zeros(0), np.zeros(0), 0.0,
                             RES_ROW, st, np.zeros(n), self.f, self.y_old, self.Q, self.J,
                             self.Aq, self.Av, self.LUr, self.pivr, self.LUc, self.pivc,
                             np.zeros(1), np.zeros((0, n)), np.zeros((0, n, 3)))
        self._k["dense_eval"](np.zeros(2), np.zeros((1, n)), np.zeros((1, n, 3)),
                              np.zeros(1), np.empty((n, 1)))

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt (n,) at (t, y) through the compiled right-hand side (not counted)."""
        dy = np.empty(self.n)
        st = np.zeros(NST)
        info = self._k["rhs_into"](*self._args, float(t), np.ascontiguousarray(y, dtype=float),
                                   dy, st)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular mass or closure matrix (pivot {info})")
        return dy

    def run(self, t_a: float, t_b: float, y0: np.ndarray, rtol: float, atol: np.ndarray,
            first_step: float | None, *, max_nfev: float = math.inf, max_steps: int = 256,
            stop=None, on_batch=None, proj_tol: float = 0.0, projector=None):
        """Radau from (t_a, y0) to t_b, as ``solve_ivp(method="Radau", jac=<modal>,
        dense_output=True, first_step=first_step)`` runs it, plus the step projection.

        Parameters
        ----------
        max_nfev : float
            Right-hand sides allowed in this run (``STATUS_BUDGET`` before passing it).
        max_steps : int
            Steps per kernel call (then ``on_batch`` and the buffers grow, up to 8192).
        stop : (rows (ne, n), consts (ne,), directions (ne,)), optional
            Linear events after whose sign change the loop pauses.
        on_batch : callable, optional
            ``on_batch(ts, yold, y_end, dense, paused)`` after each kernel call with
            its steps (ts from the previous step end), the state at the end, a
            zero-argument function giving their dense output and whether a stop
            event changed sign in the last step; returns True to end the run there.
        proj_tol : float
            Closure error (m) after which the state is projected (0: never).
        projector : callable
            ``projector(y)``: the projected state, or None where it is on the closures
            to ``proj_tol`` (``FullKernel.project``); called after ``on_batch``, the
            refresh of f there counted within ``max_nfev`` (``STATUS_BUDGET`` where
            none is left), the stop events' values then taken at the projected state.

        Returns
        -------
        status, ts (m + 1,), yold (m, n), Q (m, n, 3), y_end (n,), counts
            ``counts``: dict of nfev, njev, nlu, steps, rejected, nproj.
        """
        n = self.n
        st = self.st
        st[:] = 0.0
        st[S_T] = float(t_a)
        y = np.array(y0, dtype=float)
        atol = np.asarray(atol, dtype=float)
        if atol.shape != (n,):
            atol = np.full(n, float(atol))
        atol = np.ascontiguousarray(atol)
        first = 0.0 if first_step is None else float(first_step)
        if stop is None:
            rows, cs, dirs = np.zeros((0, n)), np.zeros(0), np.zeros(0)
        else:
            rows, cs, dirs = (np.ascontiguousarray(a, dtype=float) for a in stop)
        g_prev = rows @ y + cs
        parts_t, parts_y, parts_q = [np.array([float(t_a)])], [], []
        run = self._k["radau_run"]
        nproj = 0
        status = STATUS_RUNNING
        grow = on_batch is None
        while True:
            ts = np.empty(max_steps + 1)
            yold = np.empty((max_steps, n))
            qd = np.empty((max_steps, n, 3))
            status, k = run(*self._args, self.nj, float(t_b), float(rtol), atol, int(max_steps),
                            first, float(max_nfev), rows, cs, dirs, g_prev, float(proj_tol),
                            RES_ROW, st, y, self.f, self.y_old, self.Q, self.J, self.Aq,
                            self.Av, self.LUr, self.pivr, self.LUc, self.pivc, ts, yold, qd)
            first = -1.0
            parts_t.append(ts[1:k + 1])
            parts_y.append(yold[:k])
            parts_q.append(qd[:k])
            if on_batch is not None and k:
                def dense(ts=ts[:k + 1], yold=yold[:k], qd=qd[:k]):
                    return self.dense(ts, yold, qd)

                if on_batch(ts[:k + 1], yold[:k], y, dense, st[S_STOP] != 0.0):
                    status = STATUS_PAUSED
                    break
            if status not in (STATUS_RUNNING, STATUS_PAUSED):
                break
            if st[S_PROJ] != 0.0 and projector is not None:
                if st[S_NFEV] + 1 > max_nfev:  # no right-hand side left for f there
                    status = STATUS_BUDGET
                    break
                out = projector(y)
                if out is not None:
                    y[:] = out
                    if self._k["rhs_into"](*self._args, float(st[S_T]), y, self.f, st) != 0:
                        status = STATUS_SINGULAR
                        break
                    nproj += 1
                    # the stop events' values carried to the next step: the projected
                    # state's (the events located in the last step saw its own end)
                    g_prev[:] = rows @ y + cs
            if grow and status == STATUS_RUNNING:
                max_steps = min(4 * max_steps, 8192)
        ts = np.concatenate(parts_t)
        yold = np.concatenate(parts_y) if parts_y else np.zeros((0, n))
        qd = np.concatenate(parts_q) if parts_q else np.zeros((0, n, 3))
        counts = {"nfev": int(st[S_NFEV]), "njev": int(st[S_NJEV]), "nlu": int(st[S_NLU]),
                  "steps": int(st[S_NSTEP]), "rejected": int(st[S_NREJ]), "nproj": nproj}
        return int(status), ts, yold, qd, y, counts

    def dense(self, ts: np.ndarray, yold: np.ndarray, qd: np.ndarray) -> RadauDense:
        """The dense output of a run's steps (as scipy's ``OdeSolution``)."""
        return RadauDense(ts, yold, qd, self._k["dense_eval"])
