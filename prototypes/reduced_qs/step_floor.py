"""RK4's error at 1-degree steps on a reduced plant whose top coupled mode is below 3 kHz.

``ModalReduction(crank_modes=4, static_correction="none")`` (top coupled mode 1.6 kHz, the
modes the criterion resolves) run by CompiledRK4 at steps of 1, 0.75 and 0.5 degree against
DOP853 at rtol 1e-10 of the same plant (pure integrator error, no model difference).

Usage: python prototypes/reduced_qs/step_floor.py W"""
import math
import sys

import numpy as np

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.integrators import CompiledRK4
from crank_slider.reduction import ModalReduction, reduced_coupled_modes

W = float(sys.argv[1]) if len(sys.argv) > 1 else 150.0
T = 4 * math.pi / W
p = CrankSlider(EngineParameters(), elastic=True,
                reduction=ModalReduction(crank_modes=4, static_correction="none"))
w2 = max(float(reduced_coupled_modes(p, p.assemble(float(th))[0])[0].max())
         for th in np.radians(np.arange(0, 360, 15)))
print(f"W {W}: top coupled mode {math.sqrt(w2) / 2 / math.pi:.0f} Hz")
ref = simulate(p, (0, T), theta_dot0=W, method="DOP853", rtol=1e-10, max_nfev=None,
               max_wall_time=None, project_every_deg=15.0)
for deg in (1.0, 0.75, 0.5):
    h = math.radians(deg) / W
    r = simulate(p, (0, T), theta_dot0=W, method=CompiledRK4(h))
    errs = [float(np.max(np.abs(r.signals[k] - ref.signals[k])) / np.max(np.abs(ref.signals[k])))
            for k in ("q1", "q2", "q3", "q4")]
    print(f"{deg} deg ({h * 1e6:.1f} us, omega_max h {math.sqrt(w2) * h:.2f}): ok {r.success} "
          f"nfev {r.stats['nfev']} q1..q4 max err / amp "
          + " ".join(f"{e:.2e}" for e in errs)
          + f" | res {r.stats['max_constraint_residual']:.2e}", flush=True)
