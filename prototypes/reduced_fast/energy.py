"""The energy tests of tests/test_reduced_plant.py on the floating-frame model (its own
kinetic and potential energy: the approximate model is Lagrangian, so both must hold to
the integrator's error, which falls as h^4):
(a) conservative quarter revolution at 1432 rpm (no gravity, gas, friction, damping, zero
    start): max |E - E0| / E0 (the test's bound: 1e-5 at the default step);
(b) everything on, 40 deg from 350 deg, load 30 N m: max |E - E0 - sum of works| /
    max |gas work| (bound 1e-5)."""
import math

import numpy as np

from common import setup, start_state

from crank_slider import EngineParameters

P0 = EngineParameters()
W = 150.0
for label, params, kw, t_end in (
        ("(a) conservative quarter revolution", P0.replace(gravity=0.0,
                                                         structural_damping_ratio=0.0),
         dict(gas=None, friction=False, start="zero"), 0.25 * 2 * math.pi / W),
        ("(b) everything on, 40 deg from 350 deg, load 30 N m", None,
         dict(theta0=math.radians(350), load=30.0), math.radians(40) / W)):
    red, rk, fast, r = setup(W, params=params, sim_kw=kw, t_end=t_end)
    nr = rk.nr
    y0 = start_state(rk, r, 0)
    n0 = int(math.ceil(t_end / red.reduced_step))
    for mult in (1, 4):
        n = n0 * mult
        Ys, _ = fast.rk4(0.0, t_end, n, y0)
        E = np.array([sum(fast.energy(y)) for y in Ys])
        works = Ys[:, 2 * nr:].sum(axis=1)
        res = []
        for y in Ys:
            fast.rhs(0.0, y)
            res.append(float(np.max(np.abs(fast.w.res))))
        if label.startswith("(a)"):
            err = np.max(np.abs(E - E[0])) / E[0]
            print(f"{label}, {n} steps (h {t_end / n * 1e6:.1f} us): max|E - E0|/E0 "
                  f"{err:.2e} (bound 1e-5); closure residual max {max(res):.1e} m")
        else:
            err = np.max(np.abs(E - E[0] - works)) / np.max(np.abs(Ys[:, 2 * nr]))
            print(f"{label}, {n} steps (h {t_end / n * 1e6:.1f} us): "
                  f"max|E - E0 - W|/max|W_gas| {err:.2e} (bound 1e-5); damping work "
                  f"{Ys[-1, 2 * nr + 8]:.3e} J (<= 0); closure residual max {max(res):.1e} m")
