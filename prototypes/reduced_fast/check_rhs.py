"""The floating-frame right-hand side against today's exact reduced_rhs at states of a
firing cycle (1432 rpm): accelerations, mass matrix, bias; and the first-order terms'
neglect, max |Mz(z) - Mz_lin(z)| / max |Mz|."""

import numpy as np

from common import setup, start_state

red, rk, fast, r = setup(150.0)
nr = rk.nr
idx = np.linspace(0, len(r.t) - 1, 73).astype(int)
em, eh, ea, ezc = [], [], [], []
for i in idx:
    y = start_state(rk, r, i)
    y[2 * nr:] = 0.0
    de = rk.rhs(r.t[i], y)
    mz_e, h_e = rk.work.Mz.copy(), rk.work.h.copy()
    df = fast.rhs(r.t[i], y)
    mz_f, h_f = fast.w.Mz.copy(), fast.w.h.copy()
    em.append(np.max(np.abs(mz_f - mz_e)) / np.max(np.abs(mz_e)))
    eh.append(np.max(np.abs(h_f - h_e)) / np.max(np.abs(h_e)))
    a_e, a_f = de[nr:2 * nr], df[nr:2 * nr]
    # per coordinate, relative to the coordinate's acceleration scale over the cycle
    ea.append(np.abs(a_f - a_e))
    ezc.append(np.abs(y[:nr]))
ea = np.array(ea)
scale = np.max(np.abs(np.array([rk.rhs(r.t[i], start_state(rk, r, i))[nr:2 * nr]
                                for i in idx])), axis=0)
print("max |Mz_fast - Mz| / max|Mz| over the cycle:", f"{max(em):.2e}")
print("max |h_fast - h| / max|h|:", f"{max(eh):.2e}")
print("max |zdd_fast - zdd| / max_cycle |zdd| per coordinate:")
for k, nm in enumerate(red.basis.names):
    print(f"   {nm:18s} {ea[:, k].max() / scale[k]:.2e}   (max |z| {np.array(ezc)[:, k].max():.2e})")
print("powers:", np.max(np.abs(df[2 * nr:] - de[2 * nr:])), np.max(np.abs(de[2 * nr:])))
