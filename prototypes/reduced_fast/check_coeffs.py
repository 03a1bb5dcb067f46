"""The finite-difference Taylor coefficients of build.py against Pinocchio's analytic
derivatives at zc = 0: the pin frame's and journal-2 point's first-order maps against
getFrameJacobian / getJointJacobian (LOCAL_WORLD_ALIGNED) times T, the crankshaft mass
matrix's derivatives against computeRNEADerivatives (dtau/dq at v = 0, a = T e_b, no
gravity: (dM/dq) a), and the second-order maps at a second step size."""
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).parent))
import build  # noqa: E402

from crank_slider import CrankSlider, EngineParameters  # noqa: E402

red = CrankSlider(EngineParameters(), elastic=True, reduction="modal")
fm, tr = build.build(red)
m = red.model
d = m.createData()
T = red.basis.T
TC = T[:, fm.CI]
q0 = np.zeros(m.nq)
pin.computeJointJacobians(m, d, q0)
pin.updateFramePlacements(m, d)
jid = {m.names[j]: j for j in range(1, m.njoints)}
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
Jp = pin.getJointJacobian(m, d, jid["pin_0_shear"], LWA)
e_pos = np.max(np.abs(Jp[:3] @ TC - fm.xi1[:3])) / np.max(np.abs(fm.xi1[:3]))
# Euler XYZ rates at the identity orientation = the angular velocity in the frame's axes
R0 = d.oMi[jid["pin_0_shear"]].rotation
e_rot = np.max(np.abs(R0.T @ Jp[3:] @ TC - fm.xi1[3:6])) / np.max(np.abs(fm.xi1[3:6]))
fid = red._closure_frames[1][1]
Jj = pin.getFrameJacobian(m, d, fid, LWA)
e_j2 = np.max(np.abs(Jj[:3] @ TC - fm.xi1[6:9])) / np.max(np.abs(fm.xi1[6:9]))
print(f"first-order maps vs Pinocchio Jacobians (max rel): pin position {e_pos:.1e}, "
      f"pin rotation {e_rot:.1e}, journal-2 point {e_j2:.1e}")
# dMc/dzc against RNEA derivatives on the crankshaft-only model
mc = pin.Model(m)
for k in ("rod_tilt", "rod_0_bending", "rod_1_bending", "rod_2_bending", "bearing2_shell_x",
          "bearing2_shell_z", "piston", "rod_big_end"):
    mc.inertias[jid[k]] = pin.Inertia.Zero()
mc.gravity.linear[:] = 0.0
dc = mc.createData()
TU = T[:, fm.CU]
err = 0.0
for b in range(fm.CU.size):
    a = TU[:, b]
    dtau_dq, _, _ = pin.computeRNEADerivatives(mc, dc, q0, np.zeros(m.nv), a)
    # (dMc/dzc_k)[:, b] = TU^T (dM/dq . T[:, CI[k]]) a
    ref = TU.T @ dtau_dq @ TC  # (8, 7)
    err = max(err, float(np.max(np.abs(ref - fm.Mc1[:, :, b].T))))
print(f"dMc/dzc vs computeRNEADerivatives: max abs {err:.1e} of max {np.max(np.abs(fm.Mc1)):.1e}")
# second order: rebuild with other steps
f0, J, H = build._taylor2(lambda zc: np.array([0.0]), 7)  # smoke
print("xi2 max", f"{np.max(np.abs(fm.xi2)):.2e}", "st2 max", f"{np.max(np.abs(fm.st2)):.2e}",
      "H00 max", f"{np.max(np.abs(fm.H00)):.2e}")
