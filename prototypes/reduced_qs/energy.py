"""Energy of the quasi-static prototype (RK46-NL, static shape QS, projected step ends), as
tests/test_reduced_plant.py measures it for today's reduced plant.

1. Conservative: a quarter revolution at 1432 rpm, no gravity, gas, friction, damping, zero
   start: max |E - E0| / E0 (today's default RK4: < 1e-5, measured 1e-7).
2. Everything on: 40 deg from 350 deg at 1432 rpm, load 30 N m: max |E - E0 - works| over
   max |work_gas| (today's test: < 1e-5).
Usage: python prototypes/reduced_qs/energy.py [scheme] [deg]"""
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from qs import QSRK4  # noqa: E402

from crank_slider import CrankSlider, EngineParameters, simulate  # noqa: E402
from crank_slider.plant import FRICTION_TERMS  # noqa: E402

scheme = sys.argv[1] if len(sys.argv) > 1 else "RK46"
deg = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
W = 150.0
P0 = EngineParameters()
h = math.radians(deg) / W


def qs():
    return QSRK4(h, qs_names=("static_pin_1",), project=True, scheme=scheme,
                 reevaluate=False)


pl = CrankSlider(P0.replace(gravity=0.0, structural_damping_ratio=0.0), reduction="modal")
for name, method in (("today's default", None), (f"QS {scheme} {deg} deg", qs())):
    r = simulate(pl, (0.0, 0.25 * 2 * math.pi / W), theta_dot0=W, gas=None, friction=False,
                 method=method, start="zero", max_nfev=None, max_wall_time=None)
    e = r.energy
    print(f"conservative, {name}: max |E - E0| / E0 = {np.max(np.abs(e - e[0])) / e[0]:.2e}, "
          f"residual {r.stats['max_constraint_residual']:.2e} m", flush=True)
red = CrankSlider(P0, elastic=True, reduction="modal")
for name, method in (("today's default", None), (f"QS {scheme} {deg} deg", qs())):
    r = simulate(red, (0.0, math.radians(40) / W), theta0=math.radians(350), theta_dot0=W,
                 load=30.0, method=method, max_nfev=None, max_wall_time=None)
    works = sum(r.signals[f"work_{k}"] for k in ("gas", "load", *FRICTION_TERMS, "damping"))
    bal = np.max(np.abs(r.energy - r.energy[0] - works)) / np.max(np.abs(r.work_gas))
    print(f"everything on, {name}: max |E - E0 - works| / max |work_gas| = {bal:.2e}, "
          f"work_damping[-1] {r.work_damping[-1]:.3g} J, residual "
          f"{r.stats['max_constraint_residual']:.2e} m", flush=True)
