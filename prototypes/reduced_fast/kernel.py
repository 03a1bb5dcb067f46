"""Compiled right-hand side of the floating-frame reduced model (build.FastModel + the tail
tree), its RK4 steps and energies. Uses the package's compiled kernels (nle_reduced,
mass_reduced, reduced_accelerations, energies, applied_scalars, force_powers) on the tail
tree; tail_pass is tree_kernel.tree_pass copied (stations removed) with a bias acceleration
per joint (the second-order maps' xi2(zd, zd))."""

from __future__ import annotations

import importlib
import math
import os
from pathlib import Path

import numba
import numpy as np

if not (Path(__file__).parent / "_tk_inline.py").exists():
    import gen_inline  # noqa: F401  (writes _tk_inline.py from crank_slider/tree_kernel.py)
import _tk_inline as tki  # noqa: E402  tree_kernel compiled inline="always" (gen_inline.py)

from crank_slider import force_kernels as fk
from crank_slider import tree_kernel as tk
from crank_slider.force_kernels import OUT_F_PISTON, OUT_TORQUES

_fks = fk.kernels()
applied = _fks["applied_scalars"]
powers = _fks["force_powers"]
_OPTS = dict(fastmath=tk._FASTMATH, error_model="numpy", cache=True, nogil=True)
_INL = dict(_OPTS, inline="always")
N_WORKS = 9


@numba.njit(**_INL)
def tail_pass(tr, q, v, qb, w):
    """tree_kernel.tree_pass (copied for the prototype: no stations) with a bias
    acceleration qb[i] per joint. Kinematics, velocities, bias accelerations (a = 0, no gravity), J T, the frames,
    the closures (residual, G T, G v, drift) and the stations, at joint state (q, v).

    q, v : (nj,) joint positions (rad, m) and velocities (rad/s, m/s). Writes ``w``.
    """
    tr_ints = tr.ints
    tr_parent = tr.parent
    tr_pl_p = tr.pl_p
    tr_pl_eye = tr.pl_eye
    tr_pl_R = tr.pl_R
    tr_ax_k = tr.ax_k
    tr_ax_sign = tr.ax_sign
    tr_axis = tr.axis
    tr_kind = tr.kind
    tr_act_n = tr.act_n
    tr_act = tr.act
    tr_act_par = tr.act_par
    tr_tnz_n = tr.tnz_n
    tr_tnz = tr.tnz
    tr_T = tr.T
    tr_massive = tr.massive
    tr_com = tr.com
    tr_inertia = tr.inertia
    tr_fr_joint = tr.fr_joint
    tr_fr_R = tr.fr_R
    tr_fr_p = tr.fr_p
    w_R = w.R
    w_p = w.p
    w_S = w.S
    w_V = w.V
    w_A = w.A
    w_Jr = w.Jr
    w_q = w.q
    w_v = w.v
    w_cw = w.cw
    w_Icw = w.Icw
    w_fp = w.fp
    w_fR = w.fR
    w_res = w.res
    w_Gv = w.Gv
    w_gamma = w.gamma
    w_G = w.G
    nj = tr_ints[0]
    nr = tr_ints[1]
    nc = tr_ints[2]
    i_crank = tr_ints[3]
    f_st = tr_ints[5]
    R, p, S, V, A, Jr = w_R, w_p, w_S, w_V, w_A, w_Jr
    for k in range(nj):
        w_q[k] = q[k]
        w_v[k] = v[k]
    for i in range(nj):
        par = tr_parent[i]
        # the parent's frame, velocity and bias acceleration as scalars (one read each)
        if par < 0:
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, \
                0.0, 1.0
            ox, oy, oz = 0.0, 0.0, 0.0
            vx, vy, vz, wx, wy, wz = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            bx, by, bz, ex, ey, ez = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        else:
            a00, a01, a02 = R[par, 0, 0], R[par, 0, 1], R[par, 0, 2]
            a10, a11, a12 = R[par, 1, 0], R[par, 1, 1], R[par, 1, 2]
            a20, a21, a22 = R[par, 2, 0], R[par, 2, 1], R[par, 2, 2]
            ox, oy, oz = p[par, 0], p[par, 1], p[par, 2]
            vx, vy, vz, wx, wy, wz = V[par, 0], V[par, 1], V[par, 2], V[par, 3], V[par, 4], \
                V[par, 5]
            bx, by, bz, ex, ey, ez = A[par, 0], A[par, 1], A[par, 2], A[par, 3], A[par, 4], \
                A[par, 5]
        # placement: o += R_parent pl_p, R0 = R_parent pl_R
        pp = tr_pl_p[i]
        ox, oy, oz = (ox + a00 * pp[0] + a01 * pp[1] + a02 * pp[2],
                      oy + a10 * pp[0] + a11 * pp[1] + a12 * pp[2],
                      oz + a20 * pp[0] + a21 * pp[1] + a22 * pp[2])
        if not tr_pl_eye[i]:
            pR = tr_pl_R[i]
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = (
                a00 * pR[0, 0] + a01 * pR[1, 0] + a02 * pR[2, 0],
                a00 * pR[0, 1] + a01 * pR[1, 1] + a02 * pR[2, 1],
                a00 * pR[0, 2] + a01 * pR[1, 2] + a02 * pR[2, 2],
                a10 * pR[0, 0] + a11 * pR[1, 0] + a12 * pR[2, 0],
                a10 * pR[0, 1] + a11 * pR[1, 1] + a12 * pR[2, 1],
                a10 * pR[0, 2] + a11 * pR[1, 2] + a12 * pR[2, 2],
                a20 * pR[0, 0] + a21 * pR[1, 0] + a22 * pR[2, 0],
                a20 * pR[0, 1] + a21 * pR[1, 1] + a22 * pR[2, 1],
                a20 * pR[0, 2] + a21 * pR[1, 2] + a22 * pR[2, 2])
        # world axis u = R0 @ axis (a signed column of R0 for an axis +-e_k)
        ka = tr_ax_k[i]
        sg = tr_ax_sign[i]
        if ka == 0:
            u0, u1, u2 = sg * a00, sg * a10, sg * a20
        elif ka == 1:
            u0, u1, u2 = sg * a01, sg * a11, sg * a21
        elif ka == 2:
            u0, u1, u2 = sg * a02, sg * a12, sg * a22
        else:
            ax = tr_axis[i]
            u0 = a00 * ax[0] + a01 * ax[1] + a02 * ax[2]
            u1 = a10 * ax[0] + a11 * ax[1] + a12 * ax[2]
            u2 = a20 * ax[0] + a21 * ax[1] + a22 * ax[2]
        qi = q[i]
        if tr_kind[i] == 0:
            if ka >= 0:
                # axis +-e_k: R0 @ Rot(e_k, +-q) mixes columns k+1 and k+2 (mod 3)
                th = qi * sg
                c = math.cos(th)
                s = math.sin(th)
                if ka == 0:
                    a01, a02 = c * a01 + s * a02, c * a02 - s * a01
                    a11, a12 = c * a11 + s * a12, c * a12 - s * a11
                    a21, a22 = c * a21 + s * a22, c * a22 - s * a21
                elif ka == 1:
                    a02, a00 = c * a02 + s * a00, c * a00 - s * a02
                    a12, a10 = c * a12 + s * a10, c * a10 - s * a12
                    a22, a20 = c * a22 + s * a20, c * a20 - s * a22
                else:
                    a00, a01 = c * a00 + s * a01, c * a01 - s * a00
                    a10, a11 = c * a10 + s * a11, c * a11 - s * a10
                    a20, a21 = c * a20 + s * a21, c * a21 - s * a20
            else:
                # R_i = R0 @ Rot(axis, q) = Rot_world(u, q) @ R0 (Rodrigues in world axes)
                c = math.cos(qi)
                s = math.sin(qi)
                cc = 1.0 - c
                m00 = c + cc * u0 * u0
                m01 = cc * u0 * u1 - s * u2
                m02 = cc * u0 * u2 + s * u1
                m10 = cc * u1 * u0 + s * u2
                m11 = c + cc * u1 * u1
                m12 = cc * u1 * u2 - s * u0
                m20 = cc * u2 * u0 - s * u1
                m21 = cc * u2 * u1 + s * u0
                m22 = c + cc * u2 * u2
                a00, a10, a20 = (m00 * a00 + m01 * a10 + m02 * a20,
                                 m10 * a00 + m11 * a10 + m12 * a20,
                                 m20 * a00 + m21 * a10 + m22 * a20)
                a01, a11, a21 = (m00 * a01 + m01 * a11 + m02 * a21,
                                 m10 * a01 + m11 * a11 + m12 * a21,
                                 m20 * a01 + m21 * a11 + m22 * a21)
                a02, a12, a22 = (m00 * a02 + m01 * a12 + m02 * a22,
                                 m10 * a02 + m11 * a12 + m12 * a22,
                                 m20 * a02 + m21 * a12 + m22 * a22)
            sx = oy * u2 - oz * u1
            sy = oz * u0 - ox * u2
            sz = ox * u1 - oy * u0
            tx, ty, tz = u0, u1, u2
        else:
            ox += u0 * qi
            oy += u1 * qi
            oz += u2 * qi
            sx, sy, sz = u0, u1, u2
            tx, ty, tz = 0.0, 0.0, 0.0
        vi = v[i]
        vx += sx * vi
        vy += sy * vi
        vz += sz * vi
        wx += tx * vi
        wy += ty * vi
        wz += tz * vi
        # bias: (V_i x S_i) v_i, motion cross (v, w) x (sv, sw) = (w x sv + v x sw, w x sw)
        bx += (wy * sz - wz * sy + vy * tz - vz * ty) * vi
        by += (wz * sx - wx * sz + vz * tx - vx * tz) * vi
        bz += (wx * sy - wy * sx + vx * ty - vy * tx) * vi
        ex += (wy * tz - wz * ty) * vi
        ey += (wz * tx - wx * tz) * vi
        ez += (wx * ty - wy * tx) * vi
        # the virtual joints' bias acceleration xi2(zd, zd) (S_i qb_i)
        bi = qb[i]
        bx += sx * bi
        by += sy * bi
        bz += sz * bi
        ex += tx * bi
        ey += ty * bi
        ez += tz * bi
        R[i, 0, 0], R[i, 0, 1], R[i, 0, 2] = a00, a01, a02
        R[i, 1, 0], R[i, 1, 1], R[i, 1, 2] = a10, a11, a12
        R[i, 2, 0], R[i, 2, 1], R[i, 2, 2] = a20, a21, a22
        p[i, 0], p[i, 1], p[i, 2] = ox, oy, oz
        S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5] = sx, sy, sz, tx, ty, tz
        V[i, 0], V[i, 1], V[i, 2], V[i, 3], V[i, 4], V[i, 5] = vx, vy, vz, wx, wy, wz
        A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5] = bx, by, bz, ex, ey, ez
        # J T on the active columns: the parent's, or zero where the column starts here
        for kk in range(tr_act_n[i]):
            c2 = tr_act[i, kk]
            if tr_act_par[i, kk]:
                Jr[i, 0, c2] = Jr[par, 0, c2]
                Jr[i, 1, c2] = Jr[par, 1, c2]
                Jr[i, 2, c2] = Jr[par, 2, c2]
                Jr[i, 3, c2] = Jr[par, 3, c2]
                Jr[i, 4, c2] = Jr[par, 4, c2]
                Jr[i, 5, c2] = Jr[par, 5, c2]
            else:
                Jr[i, 0, c2] = 0.0
                Jr[i, 1, c2] = 0.0
                Jr[i, 2, c2] = 0.0
                Jr[i, 3, c2] = 0.0
                Jr[i, 4, c2] = 0.0
                Jr[i, 5, c2] = 0.0
        for kk in range(tr_tnz_n[i]):
            c2 = tr_tnz[i, kk]
            tv = tr_T[i, c2]
            Jr[i, 0, c2] += sx * tv
            Jr[i, 1, c2] += sy * tv
            Jr[i, 2, c2] += sz * tv
            Jr[i, 3, c2] += tx * tv
            Jr[i, 4, c2] += ty * tv
            Jr[i, 5, c2] += tz * tv
    for i in range(nj):
        if tr_massive[i]:
            tki._world_inertia(R, p, tr_com, tr_inertia, w_cw, w_Icw, i)
    # frames
    nf = tr_fr_joint.size
    for f in range(nf):
        j = tr_fr_joint[f]
        fr = tr_fr_R[f]
        fpp = tr_fr_p[f]
        for a in range(3):
            w_fp[f, a] = p[j, a] + R[j, a, 0] * fpp[0] + R[j, a, 1] * fpp[1] + R[j, a, 2] * fpp[2]
            for b in range(3):
                w_fR[f, a, b] = R[j, a, 0] * fr[0, b] + R[j, a, 1] * fr[1, b] \
                    + R[j, a, 2] * fr[2, b]
    # closures: point velocity Jacobian J_lin + J_ang x p, velocity, classical acceleration
    for k in range(nc):
        f1 = 2 * k
        f2 = 2 * k + 1
        j1 = tr_fr_joint[f1]
        j2 = tr_fr_joint[f2]
        x1 = w_fp[f1]
        x2 = w_fp[f2]
        d0 = x2[0] - x1[0]
        d1 = x2[1] - x1[1]
        d2 = x2[2] - x1[2]
        # velocities and classical accelerations of both points
        pv1 = tki._point_vel(V, j1, x1)
        pv2 = tki._point_vel(V, j2, x2)
        pa1 = tki._point_acc(V, A, j1, x1, pv1)
        pa2 = tki._point_acc(V, A, j2, x2, pv2)
        for a in range(3):
            r0 = w_fR[f1, 0, a]
            r1 = w_fR[f1, 1, a]
            r2 = w_fR[f1, 2, a]
            w_res[3 * k + a] = r0 * d0 + r1 * d1 + r2 * d2
            w_Gv[3 * k + a] = r0 * (pv2[0] - pv1[0]) + r1 * (pv2[1] - pv1[1]) \
                + r2 * (pv2[2] - pv1[2])
            w_gamma[3 * k + a] = r0 * (pa2[0] - pa1[0]) + r1 * (pa2[1] - pa1[1]) \
                + r2 * (pa2[2] - pa1[2])
            for c2 in range(nr):
                w_G[3 * k + a, c2] = 0.0
            for kk in range(tr_act_n[j2]):
                c2 = tr_act[j2, kk]
                g0 = Jr[j2, 0, c2] + Jr[j2, 4, c2] * x2[2] - Jr[j2, 5, c2] * x2[1]
                g1 = Jr[j2, 1, c2] + Jr[j2, 5, c2] * x2[0] - Jr[j2, 3, c2] * x2[2]
                g2 = Jr[j2, 2, c2] + Jr[j2, 3, c2] * x2[1] - Jr[j2, 4, c2] * x2[0]
                w_G[3 * k + a, c2] += r0 * g0 + r1 * g1 + r2 * g2
            for kk in range(tr_act_n[j1]):
                c2 = tr_act[j1, kk]
                g0 = Jr[j1, 0, c2] + Jr[j1, 4, c2] * x1[2] - Jr[j1, 5, c2] * x1[1]
                g1 = Jr[j1, 1, c2] + Jr[j1, 5, c2] * x1[0] - Jr[j1, 3, c2] * x1[2]
                g2 = Jr[j1, 2, c2] + Jr[j1, 3, c2] * x1[1] - Jr[j1, 4, c2] * x1[0]
                w_G[3 * k + a, c2] -= r0 * g0 + r1 * g1 + r2 * g2


@numba.njit(**_INL)
def fast_rhs(fm, tr, w, hj, consts, gas, fo, tau, zdd, lam, q, v, qb, zc, u, Mu, cor, t, y,
             dy):
    """dy = f(t, y), y = (z (nr), z_dot (nr), works (9)), of the floating-frame model;
    returns 0 or the singular pivot of the KKT solve. zc (7 + 7 + 63 + 63 + 35 + 64,) and
    Mu (56,) scratch; u, cor (8,)."""
    tr_ints = tr.ints
    tr_T = tr.T
    tr_tnz_n = tr.tnz_n
    tr_tnz = tr.tnz
    tr_p_theta = tr.p_theta
    tr_Kz = tr.Kz
    tr_Cz = tr.Cz
    tr_gravity = tr.gravity
    w_jz = w.jz
    w_ang = w.ang
    w_w_st = w.w_st
    w_Mz = w.Mz
    w_h = w.h
    fm_ints = fm.ints
    fm_CI = fm.CI
    fm_CU = fm.CU
    fm_vrow = fm.vrow
    fm_X2 = fm.X2
    fm_xi0 = fm.xi0
    fm_xi1 = fm.xi1
    fm_ST2 = fm.ST2
    fm_st0 = fm.st0
    fm_st1 = fm.st1
    fm_M1a = fm.M1a
    fm_cu_of_ci = fm.cu_of_ci
    fm_H00 = fm.H00
    fm_M1b = fm.M1b
    fm_Mc0 = fm.Mc0
    fm_s0 = fm.s0
    fm_S1 = fm.S1
    nj = tr_ints[0]
    nr = tr_ints[1]
    ip = tr_ints[4]
    ic = fm_ints[1]
    CI = fm_CI
    CU = fm_CU
    nci = CI.size
    ncu = CU.size
    nv = fm_vrow.size
    T = tr_T
    # scratch views: zc, zc_dot, the virtual maps' H zc and H zc_dot, the stations' H zc
    zcd = zc[nci:2 * nci]
    hz = zc[2 * nci:2 * nci + nv * nci]
    hd = zc[2 * nci + nv * nci:2 * nci + 2 * nv * nci]
    hs = zc[2 * nci + 2 * nv * nci:2 * nci + 2 * nv * nci + 5 * nci]
    mcl = zc[2 * nci + 2 * nv * nci + 5 * nci:2 * nci + 2 * nv * nci + 5 * nci + ncu * ncu]
    for k in range(nci):
        zc[k] = y[CI[k]]
        zcd[k] = y[nr + CI[k]]
    # the tail's plain joints (unit rows of T)
    for i in range(nj):
        s = 0.0
        sd = 0.0
        for kk in range(tr_tnz_n[i]):
            c = tr_tnz[i, kk]
            s += T[i, c] * y[c]
            sd += T[i, c] * y[nr + c]
        q[i] = s
        v[i] = sd
        qb[i] = 0.0
    # the virtual joints: xi(zc) to second order, their rows of T = d xi / d z, bias
    X2 = fm_X2
    for ra in range(nv * nci):
        s = 0.0
        sd = 0.0
        for b in range(nci):
            s += X2[ra, b] * zc[b]
            sd += X2[ra, b] * zcd[b]
        hz[ra] = s
        hd[ra] = sd
    for r in range(nv):
        j = fm_vrow[r]
        x = fm_xi0[r]
        xd = 0.0
        bb = 0.0
        for a in range(nci):
            h1 = hz[r * nci + a]
            g = fm_xi1[r, a] + h1
            x += (fm_xi1[r, a] + 0.5 * h1) * zc[a]
            T[j, CI[a]] = g
            xd += g * zcd[a]
            bb += hd[r * nci + a] * zcd[a]
        q[j] = x
        v[j] = xd
        qb[j] = bb
    tail_pass(tr, q, v, qb, w)
    # stations: angle about K = z0 + st(zc) (second order); rate and rows its derivative
    z0 = y[ic]
    zd0 = y[nr + ic]
    ST2 = fm_ST2
    for ra in range(5 * nci):
        s = 0.0
        for b in range(nci):
            s += ST2[ra, b] * zc[b]
        hs[ra] = s
    for k in range(5):
        ang = z0 + fm_st0[k]
        rate = zd0
        for c in range(nr):
            w_jz[k, c] = 0.0
        w_jz[k, ic] = 1.0
        for a in range(nci):
            h1 = hs[k * nci + a]
            ang += (fm_st1[k, a] + 0.5 * h1) * zc[a]
            g = fm_st1[k, a] + h1
            w_jz[k, CI[a]] = g
            rate += g * zcd[a]
        w_ang[k] = ang
        w_w_st[k] = rate
    theta = 0.0
    theta_dot = 0.0
    for c in range(nr):
        theta += tr_p_theta[c] * y[c]
        theta_dot += tr_p_theta[c] * y[nr + c]
    v_p = v[ip]
    applied(consts, gas, t, w_ang[4], w_w_st[4], v_p, theta, theta_dot, fo)
    f_p = fo[OUT_F_PISTON]
    p_damp = 0.0
    for a in range(nr):
        s = 0.0
        cd = 0.0
        for b in range(nr):
            s -= tr_Kz[a, b] * y[b]
            cd -= tr_Cz[a, b] * y[nr + b]
        for k in range(5):
            s += w_jz[k, a] * fo[OUT_TORQUES + k]
        tau[a] = s + cd + T[ip, a] * f_p
        p_damp += y[nr + a] * cd
    tki.nle_reduced(tr, w, hj)
    tki.mass_reduced(tr, w)
    # the crankshaft: Mc(zc) = Mc0 + sum zc_k Mc1_k, its Coriolis terms, gravity
    for i in range(ncu):
        u[i] = y[nr + CU[i]]
        cor[i] = 0.0
    # (measured: Mc1 = 0 for this basis, the modes are odd under the throw plane's
    # reflection; the general first-order terms are skipped then)
    if fm_ints[2] != 0:
        M1a = fm_M1a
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
            cor[fm_cu_of_ci[k]] -= 0.5 * quad
    # Mc[0, 0] second order: 1/2 zc H00 zc; its Coriolis terms with u[0] = z0_dot
    q00 = 0.0
    cor0 = 0.0
    for a in range(nci):
        h1 = 0.0
        for b in range(nci):
            h1 += fm_H00[a, b] * zc[b]
        q00 += 0.5 * h1 * zc[a]
        cor0 += h1 * zcd[a]
        cor[fm_cu_of_ci[a]] -= 0.5 * u[0] * u[0] * h1
    cor[0] += u[0] * cor0
    M1b = fm_M1b
    Mc0 = fm_Mc0
    for ij in range(ncu * ncu):
        mcl[ij] = Mc0[ij // ncu, ij % ncu]
    if fm_ints[2] != 0:
        for k in range(nci):
            zk = zc[k]
            for ij in range(ncu * ncu):
                mcl[ij] += zk * M1b[k, ij]
    mcl[0] += q00
    for i in range(ncu):
        ci = CU[i]
        for j in range(ncu):
            w_Mz[ci, CU[j]] += mcl[i * ncu + j]
        w_h[ci] += cor[i]
    # gravity in the crank frame gl = Rz(z0)^T g; V = -gl . (s0 + S1 zc)
    cz = math.cos(z0)
    sz = math.sin(z0)
    g = tr_gravity
    gl0 = cz * g[0] + sz * g[1]
    gl1 = -sz * g[0] + cz * g[1]
    gl2 = g[2]
    s0 = fm_s0[0]
    s1 = fm_s0[1]
    for k in range(nci):
        s0 += fm_S1[0, k] * zc[k]
        s1 += fm_S1[1, k] * zc[k]
    w_h[ic] += -(gl0 * (-s1) + gl1 * s0)
    for k in range(nci):
        w_h[CI[k]] += -(gl0 * fm_S1[0, k] + gl1 * fm_S1[1, k] + gl2 * fm_S1[2, k])
    info = tki.reduced_accelerations(tr, w, tau, zdd, lam)
    for c in range(nr):
        dy[c] = y[nr + c]
        dy[nr + c] = zdd[c]
    powers(consts, fo, v_p, w_w_st, p_damp, dy[2 * nr:2 * nr + N_WORKS])
    return info


@numba.njit(**_OPTS)
def fast_energy(fm, tr, w, y):
    """(kinetic, potential) in J at the state of the last fast_rhs (w.Mz the total)."""
    tr_ints = tr.ints
    tr_gravity = tr.gravity
    tr_Kz = tr.Kz
    w_Mz = w.Mz
    fm_ints = fm.ints
    fm_s0 = fm.s0
    fm_CI = fm.CI
    fm_S1 = fm.S1
    nr = tr_ints[1]
    ke = 0.0
    for a in range(nr):
        for b in range(nr):
            ke += y[nr + a] * w_Mz[a, b] * y[nr + b]
    _, pe, _ = tki.energies(tr, w)
    z0 = y[fm_ints[1]]
    g = tr_gravity
    c = math.cos(z0)
    s = math.sin(z0)
    sv = fm_s0.copy()
    for k in range(fm_CI.size):
        for a in range(3):
            sv[a] += fm_S1[a, k] * y[fm_CI[k]]
    # -g . Rz(z0) s
    pe -= g[0] * (c * sv[0] - s * sv[1]) + g[1] * (s * sv[0] + c * sv[1]) + g[2] * sv[2]
    se = 0.0
    for a in range(nr):
        for b in range(nr):
            se += y[a] * tr_Kz[a, b] * y[b]
    return 0.5 * ke, pe + 0.5 * se


_RK4_SRC = """
def {name}({args}, t_a, t_b, n, Ys, Fs, yt, K):
    ny = Ys.shape[1]
    h = (t_b - t_a) / n
    if {rhs}({args}, t_a, Ys[0], Fs[0]) != 0:
        return -2
    for k in range(n):
        t = t_a + k * h
        y = Ys[k]
        k1 = Fs[k]
        for s in range(4):
            if s == 0:
                for i in range(ny):
                    yt[i] = y[i] + 0.5 * h * k1[i]
                tt = t + 0.5 * h
            elif s == 1:
                for i in range(ny):
                    yt[i] = y[i] + 0.5 * h * K[0, i]
                tt = t + 0.5 * h
            elif s == 2:
                for i in range(ny):
                    yt[i] = y[i] + h * K[1, i]
                tt = t + h
            else:
                for i in range(ny):
                    yt[i] = y[i] + (h / 6.0) * (k1[i] + 2.0 * (K[0, i] + K[1, i]) + K[2, i])
                    Ys[k + 1, i] = yt[i]
                tt = t_b if k == n - 1 else t_a + (k + 1) * h
            if {rhs}({args}, tt, yt, K[s]) != 0:
                return -2
        for i in range(ny):
            Fs[k + 1, i] = K[3, i]
    return 0
"""


def make_rk4(name, rhs_name, args):
    """n classical RK4 steps of rhs(args..., t, y, dy) from (t_a, Ys[0]) to t_b (step-end
    states Ys, derivatives Fs) with one call site for the stages (the inline rhs is
    compiled into the loop once); returns 0 or -2 (singular). Written from a template (numba
    cannot inline a closure called with *args)."""
    src = _RK4_SRC.format(name=name, rhs=rhs_name, args=", ".join(args))
    path = Path(__file__).with_name(f"_gen_{name}.py")
    if not path.exists() or path.read_text() != _GEN_HEAD + src:
        path.write_text(_GEN_HEAD + src)
    mod = importlib.import_module(f"_gen_{name}")
    opts = dict(_OPTS, _nrt=False) if os.environ.get("NONRT") == "1" else _OPTS
    return numba.njit(**opts)(getattr(mod, name))


_GEN_HEAD = "# GENERATED by kernel.make_rk4: do not edit\nfrom kernel import fast_rhs  # noqa: F401\nfrom _tk_inline import exact_rhs  # noqa: F401\n"
_FAST_ARGS = ["fm", "tr", "w", "hj", "consts", "gas", "fo", "tau", "zdd", "lam", "q", "v",
              "qb", "zc", "u", "Mu", "cor"]
_EXACT_ARGS = ["tr", "w", "hj", "consts", "gas", "fo", "tau", "zdd", "lam", "q", "v"]




@numba.njit(**_OPTS)
def loop_fast(n, fm, tr, w, hj, consts, gas, fo, tau, zdd, lam, q, v, qb, zc, u, Mu, cor, y,
              dy):
    s = 0.0
    for i in range(n):
        fast_rhs(fm, tr, w, hj, consts, gas, fo, tau, zdd, lam, q, v, qb, zc, u, Mu, cor,
                 1e-3, y, dy)
        s += dy[20]
    return s


_RK4S = []


def _rk4s():
    if not _RK4S:
        _RK4S.extend([make_rk4("fast_rk4", "fast_rhs", _FAST_ARGS),
                      make_rk4("exact_rk4", "exact_rhs", _EXACT_ARGS)])
    return _RK4S


class Fast:
    """Scratch and calls of the floating-frame model for one (FastModel, tail tree, forcing)."""

    def __init__(self, fm, tr, cf):
        self.fm, self.tr, self.cf = fm, tr, cf
        nj, nr = int(tr.ints[0]), int(tr.ints[1])
        self.nr = nr
        self.ny = 2 * nr + N_WORKS
        self.w = tk.new_work(tr)
        nci, ncu = fm.CI.size, fm.CU.size
        self.args = (fm, tr, self.w, np.zeros(nj), cf.consts, cf.gas_tab, np.zeros(fk.N_OUT),
                     np.zeros(nr), np.zeros(nr), np.zeros(6), np.zeros(nj), np.zeros(nj),
                     np.zeros(nj), np.zeros(2 * nci + 2 * nci * fm.vrow.size + 5 * nci + ncu * ncu),
                     np.zeros(ncu), np.zeros(nci * ncu), np.zeros(ncu))

    def rhs(self, t, y):
        dy = np.zeros(self.ny)
        info = fast_rhs(*self.args, float(t), np.ascontiguousarray(y, dtype=float), dy)
        if info != 0:
            raise np.linalg.LinAlgError(info)
        return dy

    def energy(self, y):
        self.rhs(0.0, y)
        return fast_energy(self.fm, self.tr, self.w, np.ascontiguousarray(y, dtype=float))

    def rk4(self, t_a, t_b, n, y0):
        Ys = np.zeros((n + 1, self.ny))
        Fs = np.zeros((n + 1, self.ny))
        Ys[0] = y0
        st = _rk4s()[0](*self.args, float(t_a), float(t_b), int(n), Ys, Fs, np.zeros(self.ny),
                      np.zeros((4, self.ny)))
        if st != 0:
            raise RuntimeError(f"fast_rk4 status {st}")
        return Ys, Fs

    def exact_rk4(self, rk, t_a, t_b, n, y0):
        """Today's exact reduced_rhs (inline kernels) under the same RK4 loop."""
        Ys = np.zeros((n + 1, self.ny))
        Fs = np.zeros((n + 1, self.ny))
        Ys[0] = y0
        args = rk._common() + (rk._q, rk._v)
        st = _rk4s()[1](*args, float(t_a), float(t_b), int(n), Ys, Fs, np.zeros(self.ny),
                       np.zeros((4, self.ny)))
        if st != 0:
            raise RuntimeError(f"exact_rk4 status {st}")
        return Ys, Fs

    def loop(self, n, y):
        return loop_fast(n, *self.args, np.ascontiguousarray(y, dtype=float), np.zeros(self.ny))
