"""Prototype: the reduced plant with quasi-static (algebraic) coordinates, run by RK4.

Partition of the reduced coordinates z = (z_d, z_s): z_s (the static pin shape and, by
choice, crank modes above a frequency) loses its inertia and velocity; its equation
is solved with the constrained dynamics of z_d at every right-hand side:

    [Mz[:, d]  Kz[:, s]  Gz^T] [z_ddot_d]   [tau_z - h - Kz[:, d] z_d]
    [Gz[:, d]  0         0   ] [z_s     ] = [b                       ]
                               [mu      ]

(rows: all nr reduced equations, then the 3 nc closure rows; tau_z without the
springs). Mz[s, d] z_ddot_d is the inertia loading of z_s by the dynamic
accelerations (kept); Mz[d, s] z_ddot_s, Mz[s, s] z_ddot_s and the velocity terms
of z_s are dropped. M, h, G and the forces are evaluated at the previous
right-hand side's z_s (lag; ``iterations`` > 1 re-solves at the new one).

Not package code: it calls the package's compiled kernels (tree_kernel, the
compiled force kernel) from Python, and runs as an ``Integrator`` passed to
``simulate(method=...)`` so that the start, chunks, projections and signals are
simulate's own.
"""

from __future__ import annotations

import math

import numpy as np

from crank_slider import force_kernels as fk
from crank_slider import tree_kernel as tk
from crank_slider.force_kernels import OUT_F_PISTON, OUT_TORQUES
from crank_slider.integrators import Segment, _Hermite
from crank_slider.reduced_kernel import N_WORKS, ReducedKernel

_PIN = 4


class QSModel:
    """The quasi-static right-hand side on y_d = (z_d, z_dot_d, works)."""

    def __init__(self, plant, forcing, qs_cols, iterations=1, kinematics=False):
        self.rk = ReducedKernel(plant, forcing)
        self.tr = self.rk.tr
        self.w = tk.new_work(self.tr)
        nr = self.rk.nr
        self.nr = nr
        self.s = np.array(sorted(qs_cols), dtype=int)
        self.d = np.array([c for c in range(nr) if c not in set(self.s)], dtype=int)
        self.nd, self.ns = self.d.size, self.s.size
        self.nc3 = 3 * int(self.tr.ints[2])
        self.ny = 2 * self.nd + N_WORKS
        self.zs = np.zeros(self.ns)
        self.iterations = iterations
        # kinematics: z_dot_s and z_ddot_s from a quadratic through the last two step
        # ends' z_s and this evaluation's own (lagged) z_s, used in the velocities and
        # the closures' acceleration rows (the inertia of z_s stays dropped)
        self.kinematics = kinematics
        self.hist = []
        self.zs_dot = np.zeros(len(qs_cols))
        self.zs_ddot = np.zeros(len(qs_cols))
        fks = fk.kernels()
        self._applied = fks["applied_scalars"]
        self._powers = fks["force_powers"]
        self.fo = np.zeros(fk.N_OUT)
        self.hj = np.zeros(int(self.tr.ints[0]))
        self.nfev = 0

    def full(self, yd, zs=None):
        """(z, z_dot) of y_d with z_s (default: the last solved) and z_dot_s = 0."""
        z = np.zeros(self.nr)
        zd = np.zeros(self.nr)
        z[self.d] = yd[:self.nd]
        zd[self.d] = yd[self.nd:2 * self.nd]
        z[self.s] = self.zs if zs is None else zs
        if self.kinematics:
            zd[self.s] = self.zs_dot
        return z, zd

    def commit(self, t):
        """A step end at t with the last solved z_s (history of the kinematic estimate)."""
        self.hist = (self.hist + [(float(t), self.zs.copy())])[-2:]

    def _estimate(self, t):
        if not self.kinematics:
            return
        pts = [p for p in self.hist if abs(p[0] - t) > 1e-12] + [(float(t), self.zs)]
        if len(pts) == 1:
            self.zs_dot[:] = 0.0
            self.zs_ddot[:] = 0.0
        elif len(pts) == 2:
            (t0, z0), (t1, z1) = pts
            self.zs_dot[:] = (z1 - z0) / (t1 - t0)
            self.zs_ddot[:] = 0.0
        else:
            (t0, z0), (t1, z1), (t2, z2) = pts[-3:]
            d01 = (z1 - z0) / (t1 - t0)
            d12 = (z2 - z1) / (t2 - t1)
            d012 = (d12 - d01) / (t2 - t0)
            # p(x) = z2 + d12 (x - t2) + d012 (x - t2)(x - t1): derivatives at x = t2
            self.zs_dot[:] = d12 + d012 * (t2 - t1)
            self.zs_ddot[:] = 2.0 * d012

    def rhs(self, t, yd):
        self.nfev += 1
        for _ in range(self.iterations):
            self._estimate(t)
            dy = self._rhs_once(t, yd)
        return dy

    def _rhs_once(self, t, yd):
        tr, w = self.tr, self.w
        nd, ns, nc3, nr = self.nd, self.ns, self.nc3, self.nr
        d, s = self.d, self.s
        z, zd = self.full(yd)
        q = tr.T @ z
        v = tr.T @ zd
        tk.tree_pass(tr, q, v, w)
        theta = float(tr.p_theta @ z)
        theta_dot = float(tr.p_theta @ zd)
        ip = int(tr.ints[4])
        cf = self.rk.cf
        fo = self.fo
        self._applied(cf.consts, cf.gas_tab, float(t), w.ang[_PIN], w.w_st[_PIN], v[ip],
                      theta, theta_dot, fo)
        cd = -(tr.Cz @ zd)
        tau = cd + w.jz.T @ fo[OUT_TORQUES:OUT_TORQUES + 5] + tr.T[ip] * fo[OUT_F_PISTON]
        tk.nle_reduced(tr, w, self.hj)
        tk.mass_reduced(tr, w)
        kp, kd = tr.floats[0], tr.floats[1]
        n = nr + nc3
        a = np.zeros((n, n))
        a[:nr, :nd] = w.Mz[:, d]
        a[:nr, nd:nd + ns] = tr.Kz[:, s]
        a[:nr, nr:] = w.G.T
        a[nr:, :nd] = w.G[:, d]
        rhs = np.empty(n)
        rhs[:nr] = tau - w.h - tr.Kz[:, d] @ z[d]
        rhs[nr:] = -w.gamma - kd * w.Gv - kp * w.res
        if self.kinematics:
            rhs[nr:] -= w.G[:, s] @ self.zs_ddot
        x = np.linalg.solve(a, rhs)
        self.zs = x[nd:nd + ns].copy()
        dy = np.empty(self.ny)
        dy[:nd] = yd[nd:2 * nd]
        dy[nd:2 * nd] = x[:nd]
        p_damp = float(zd @ cd)
        pw = np.zeros(N_WORKS)
        self._powers(cf.consts, fo, v[ip], w.w_st, p_damp, pw)
        dy[2 * nd:] = pw
        return dy

    def to_full_state(self, yd, zs=None):
        z, zd = self.full(yd, zs)
        t = self.tr.T
        return np.concatenate([t @ z, t @ zd, yd[2 * self.nd:]])


class QSRK4:
    """Integrator (simulate's protocol) running QSModel with classical RK4 at a fixed step
    (aligned to the chunk: ceil(span / step) steps)."""

    name = "QSRK4"

    def __init__(self, step, qs_names=("static_pin_1",), iterations=1, kinematics=False,
                 project=False, scheme="RK4", reevaluate=True):
        import erk  # the tableaus

        self.step = step
        self.scheme = scheme
        self.tableau = erk.SCHEMES[scheme][0]
        # reevaluate: the right-hand side at the projected step end (else the one before
        # the projection is kept as the next step's first stage)
        self.reevaluate = reevaluate
        # project: after every step, the dependent joints moved onto the closures at the
        # step end's z_s (positions, and velocities with z_dot_s = 0), then the step end's
        # right-hand side evaluated again (five a step)
        self.project = project
        self.kinematics = kinematics
        self.qs_names = tuple(qs_names)
        self.iterations = iterations
        self.models = {}

    def model(self, ode):
        m = self.models.get(id(ode))
        if m is None:
            names = ode.plant.basis.names
            m = QSModel(ode.plant, ode.forcing, [names.index(k) for k in self.qs_names],
                        self.iterations, self.kinematics)
            self.models[id(ode)] = m
        return m

    def integrate(self, ode, t_span, y0, *, rtol=None, atol=None, events=()):
        m = self.model(ode)
        rk = m.rk
        yz = rk.to_reduced(np.asarray(y0, dtype=float))
        if yz is None:  # not in the subspace: least squares
            nq = rk.T.shape[0]
            yz = np.concatenate([rk.T_pinv @ y0[:nq], rk.T_pinv @ y0[nq:2 * nq], y0[2 * nq:]])
        nr = m.nr
        yd = np.concatenate([yz[:nr][m.d], yz[nr:2 * nr][m.d], yz[2 * nr:]])
        t_a, t_b = map(float, t_span)
        n = max(1, int(math.ceil((t_b - t_a) / self.step - 1e-9)))
        h = (t_b - t_a) / n
        # the algebraic coordinates at the start: a few fixed-point passes
        m.hist = []
        for _ in range(3):
            f = m.rhs(t_a, yd)
        if self.project:  # the start onto the closures at its QS z_s too
            yd = self._project(m, ode.plant, yd)
            f = m.rhs(t_a, yd)
        m.commit(t_a)
        ts = [t_a]
        ys = [m.to_full_state(yd)]
        fs = [self._full_deriv(m, yd, f)]
        for k in range(n):
            t = t_a + k * h
            a, b, c = self.tableau
            kk = [f]
            for i in range(1, len(b)):
                if b[i] == 0.0 and i == len(b) - 1:  # FSAL stage: the step end's own
                    break
                kk.append(m.rhs(t + c[i] * h, yd + h * sum(a[i][j] * kk[j]
                                                           for j in range(i))))
            yd = yd + h * sum(b[j] * kk[j] for j in range(len(kk)))
            tn = t_b if k == n - 1 else t_a + (k + 1) * h
            f = m.rhs(tn, yd)
            if self.project:
                yd = self._project(m, ode.plant, yd)
                if self.reevaluate:
                    f = m.rhs(tn, yd)
            m.commit(tn)
            if not np.all(np.isfinite(yd)):
                return Segment(tn, ys[-1], _Hermite(np.array(ts), np.array(ys), np.array(fs)),
                               -1, "non-finite")
            ts.append(tn)
            ys.append(m.to_full_state(yd))
            fs.append(self._full_deriv(m, yd, f))
        ode.nfev += 4 * n + 1
        ts, ys, fs = np.array(ts), np.array(ys), np.array(fs)
        return Segment(t_b, ys[-1].copy(), _Hermite(ts, ys, fs), 0, "ok",
                       [np.zeros(0) for _ in events], [np.zeros((0, ys.shape[1])) for _ in events])

    @staticmethod
    def _project(m, plant, yd):
        from crank_slider.reduced_kernel import project

        z, zd = m.full(yd)
        t = m.tr.T
        q, v = project(plant, t @ z, t @ zd)
        tp = m.tr.T_pinv
        z2, zd2 = tp @ q, tp @ v
        out = yd.copy()
        out[:m.nd] = z2[m.d]
        out[m.nd:2 * m.nd] = zd2[m.d]
        return out

    @staticmethod
    def _full_deriv(m, yd, f):
        nd = m.nd
        t = m.tr.T
        zd = np.zeros(m.nr)
        zd[m.d] = yd[nd:2 * nd]
        zdd = np.zeros(m.nr)
        zdd[m.d] = f[nd:2 * nd]
        return np.concatenate([t @ zd, t @ zdd, f[2 * nd:]])
