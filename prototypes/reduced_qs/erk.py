"""Fixed-step explicit Runge-Kutta schemes of higher order on the reduced plant (prototype).

An ``Integrator`` for ``simulate(method=...)``: classical RK4, Dormand-Prince's 5th-order
solution (6 new right-hand sides a step with FSAL) and Butcher's 7-stage 6th-order
scheme, on the compiled reduced right-hand side (``ReducedKernel.rhs``, called from
Python). Prints each scheme's imaginary-axis stability limit.

Usage: python prototypes/reduced_qs/erk.py W [deg]"""
import math
import sys

import numpy as np

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.integrators import Segment, _Hermite
from crank_slider.reduced_kernel import ReducedKernel
from crank_slider.reduction import ModalReduction

RK4 = (np.array([[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]]),
       np.array([1, 2, 2, 1]) / 6, np.array([0, 0.5, 0.5, 1]))
DP5 = (np.array([[0, 0, 0, 0, 0, 0, 0],
                 [1 / 5, 0, 0, 0, 0, 0, 0],
                 [3 / 40, 9 / 40, 0, 0, 0, 0, 0],
                 [44 / 45, -56 / 15, 32 / 9, 0, 0, 0, 0],
                 [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0, 0, 0],
                 [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0, 0],
                 [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0]]),
       np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0]),
       np.array([0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1, 1]))
# Butcher (1964) 7-stage order 6
BU6 = (np.array([[0, 0, 0, 0, 0, 0, 0],
                 [1 / 3, 0, 0, 0, 0, 0, 0],
                 [0, 2 / 3, 0, 0, 0, 0, 0],
                 [1 / 12, 1 / 3, -1 / 12, 0, 0, 0, 0],
                 [-1 / 16, 9 / 8, -3 / 16, -3 / 8, 0, 0, 0],
                 [0, 9 / 8, -3 / 8, -3 / 4, 1 / 2, 0, 0],
                 [9 / 44, -9 / 11, 63 / 44, 18 / 11, 0, -16 / 11, 0]]),
       np.array([11 / 120, 0, 27 / 40, 27 / 40, -4 / 15, -4 / 15, 11 / 120]),
       np.array([0, 1 / 3, 2 / 3, 1 / 3, 1 / 2, 1 / 2, 1]))


def _from_2n(a2, b2):
    """Butcher tableau of a Williamson 2N-storage scheme (dw = A_i dw + h f; y += B_i dw)."""
    s = len(a2)
    a = np.zeros((s, s))
    y = np.zeros(s)
    dw = np.zeros(s)
    for i in range(s):
        a[i] = y
        e = np.zeros(s)
        e[i] = 1.0
        dw = a2[i] * dw + e
        y = y + b2[i] * dw
    return a, y, a.sum(axis=1)


# Berland, Bogey & Bailly (2006) RK46-NL: 6 stages, order 4, low dissipation and
# dispersion, imaginary-axis stability to ~3.85 (checked: order conditions to 4 hold)
RK46 = _from_2n([0.0, -0.737101392796, -1.634740794341, -0.744739003780, -1.469897351522,
                 -2.813971388035],
                [0.032918605146, 0.823256998200, 0.381530948900, 0.200092213184,
                 1.718581042715, 0.27])
SCHEMES = {"RK4": (RK4, 4), "DP5": (DP5, 6), "BU6": (BU6, 7), "RK46": (RK46, 6)}


def imag_limit(tab):
    a, b, _ = tab
    s = b.size
    for x in np.arange(0.01, 8, 0.001):
        z = 1j * x
        # R(z) = 1 + z b^T (I - z A)^-1 1
        r = 1 + z * b @ np.linalg.solve(np.eye(s) - z * a, np.ones(s))
        if abs(r) > 1 + 1e-9:
            return x - 0.001
    return 8.0


class ERK:
    name = "ERK"

    def __init__(self, step, scheme):
        self.step, self.scheme = step, scheme
        self.tab, self.cost = SCHEMES[scheme]
        self.kern = {}

    def integrate(self, ode, t_span, y0, *, rtol=None, atol=None, events=()):
        rk = self.kern.get(id(ode))
        if rk is None:
            rk = self.kern[id(ode)] = ReducedKernel(ode.plant, ode.forcing)
        a, b, c = self.tab
        y = rk.to_reduced(np.asarray(y0, dtype=float))
        t_a, t_b = map(float, t_span)
        n = max(1, int(math.ceil((t_b - t_a) / self.step - 1e-9)))
        h = (t_b - t_a) / n
        ts, ys, fs = [t_a], [y], [rk.rhs(t_a, y)]
        for k in range(n):
            t = t_a + k * h
            kk = [fs[-1]]
            for i in range(1, b.size):
                if self.scheme == "DP5" and i == 6:
                    break
                kk.append(rk.rhs(t + c[i] * h, y + h * sum(a[i, j] * kk[j] for j in range(i))))
            y = y + h * sum(b[j] * kk[j] for j in range(len(kk)))
            tn = t_b if k == n - 1 else t_a + (k + 1) * h
            ts.append(tn)
            ys.append(y)
            fs.append(rk.rhs(tn, y))
        ode.nfev += self.cost * n
        ts = np.array(ts)
        yf, ff = rk.to_full(np.array(ys)), rk.to_full(np.array(fs))
        ff[:, :rk.T.shape[0]] = yf[:, rk.T.shape[0]:2 * rk.T.shape[0]]
        return Segment(t_b, yf[-1].copy(), _Hermite(ts, yf, ff), 0, "ok",
                       [np.zeros(0) for _ in events], [np.zeros((0, yf.shape[1])) for _ in events])


if __name__ == "__main__":
    W = float(sys.argv[1]) if len(sys.argv) > 1 else 150.0
    deg = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    T = 4 * math.pi / W
    for name, (tab, cost) in SCHEMES.items():
        print(f"{name}: {cost} right-hand sides a step, imaginary-axis stability limit "
              f"{imag_limit(tab):.3f}")
    p = CrankSlider(EngineParameters(), elastic=True,
                    reduction=ModalReduction(crank_modes=4, static_correction="none"))
    ref = simulate(p, (0, T), theta_dot0=W, method="DOP853", rtol=1e-10, max_nfev=None,
                   max_wall_time=None, project_every_deg=15.0)
    h = math.radians(deg) / W
    for name in SCHEMES:
        r = simulate(p, (0, T), theta_dot0=W, method=ERK(h, name), max_nfev=None,
                     max_wall_time=None)
        errs = [float(np.max(np.abs(r.signals[k] - ref.signals[k]))
                      / np.max(np.abs(ref.signals[k]))) for k in ("q1", "q2", "q3", "q4")]
        print(f"4 crank modes, no static shape, {name} at {deg} deg: {SCHEMES[name][1]} RHS a "
              f"step, q1..q4 max err / amp " + " ".join(f"{e:.2e}" for e in errs)
              + f" | res {r.stats['max_constraint_residual']:.2e}", flush=True)
