"""numba's runtime frees every array it allocates over runs of the kernels compiled
without reference counting (``crank_slider._jit.without_refcounts``).

The floating form's right-hand side and the full plant's are compiled with numba's
``_nrt=False``: no reference counts on the arrays they touch. Across the boundary
with the counted code around them the counts stay balanced only if such a function
returns no array and calls no counted function that returns one (``without_refcounts``'
two rules). Broken, the first rule freed the full kernel's buffer under it (a crash in
malloc, found while landing it), the second leaked one array per kernel (measured: 20
meminfos over 20 floating kernels). The check: numba's own allocation statistics
(``NUMBA_NRT_STATS=1``, read at import, so in a subprocess), allocated against freed,
over repeated runs after a warm-up; any imbalance is a defect (tolerance 0: they are
counts).
"""

import json
import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import gc, json, math, warnings
    import numpy as np
    from numba.core.runtime import rtsys
    from crank_slider import CrankSlider, EngineParameters, simulate
    from crank_slider.reduction import ModalReduction
    from crank_slider.dynamics import Forcing
    from crank_slider.gas import WiebeDieselPressure
    import crank_slider.reduced_kernel as rkm
    warnings.simplefilter("ignore")
    W = 150.0
    P = EngineParameters.default()
    out = {}

    def balance(fn, n):
        fn()  # warm-up: kernels loaded, caches on the plant made
        gc.collect()
        s0 = rtsys.get_allocation_stats()
        for _ in range(n):
            fn()
        gc.collect()
        s1 = rtsys.get_allocation_stats()
        return [s1.mi_alloc - s0.mi_alloc, s1.mi_free - s0.mi_free]

    for form in ("floating", "exact"):
        pl = CrankSlider(P, reduction=ModalReduction(form=form))
        forcing = Forcing(WiebeDieselPressure.for_engine(P), P.crankcase_pressure, 0.0, True)

        def run(pl=pl):
            r = simulate(pl, (0.0, math.radians(40) / W), theta_dot0=W)
            assert r.success and r.stats["form"] == form

        def kernel(pl=pl, forcing=forcing):
            k = rkm.ReducedKernel(pl, forcing)
            q, v = pl.initial_state(0.3, W)
            yz = k.to_reduced(np.concatenate([q, v, np.zeros(9)]))
            k.steps_signals(0.0, 1e-3, 10, yz, np.arange(0, 11, 2))
            k.signal_array(np.zeros(2), np.vstack([q, q]), np.vstack([v, v]))

        out[form + " simulate"] = balance(run, 5)
        out[form + " kernel"] = balance(kernel, 20)
    full = CrankSlider(P)

    def run_full():
        r = simulate(full, (0.0, math.radians(20) / W), theta_dot0=W)
        assert r.success and r.stats["compiled"]

    out["full simulate"] = balance(run_full, 3)
    print(json.dumps(out))
""")


def test_kernels_without_refcounts_free_what_they_allocate():
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    p = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    counts = json.loads(p.stdout.strip().splitlines()[-1])
    for name, (alloc, freed) in counts.items():
        assert alloc > 0, (name, counts)  # the runs allocate: the counts are read
        assert alloc == freed, (name, counts)
