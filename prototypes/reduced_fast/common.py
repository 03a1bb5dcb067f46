"""Shared set-up: the reduced plant, its compiled exact kernel (grabbed from simulate's
CompiledRK4), the floating-frame model of the same plant."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import build  # noqa: E402
import kernel  # noqa: E402

from crank_slider import CrankSlider, EngineParameters, simulate  # noqa: E402
from crank_slider.integrators import CompiledRK4  # noqa: E402
from crank_slider.reduced_kernel import N_WORKS  # noqa: E402


def setup(W=150.0, params=None, sim_kw=None, t_end=None):
    """(plant, exact ReducedKernel, Fast, simulate result of the exact plant's default run)."""
    red = CrankSlider(params or EngineParameters(), elastic=True, reduction="modal")
    holder = {}
    orig = CompiledRK4._make_kernel

    def grab(self, ode):
        holder["k"] = orig(self, ode)
        return holder["k"]

    CompiledRK4._make_kernel = grab
    try:
        r = simulate(red, (0.0, t_end if t_end is not None else 4 * math.pi / W),
                     theta_dot0=W, **(sim_kw or {}))
    finally:
        CompiledRK4._make_kernel = orig
    rk = holder["k"]
    fm, tr = build.build(red)
    fast = kernel.Fast(fm, tr, rk.cf)
    return red, rk, fast, r


def start_state(rk, r, i=0):
    return rk.to_reduced(np.concatenate([r.q[i], r.v[i], np.zeros(N_WORKS)]))
