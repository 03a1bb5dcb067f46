"""Rigid plant: cost per engine cycle against crank-angle accuracy (issue part 1, ours).

Every force and gravity off (``gas=None, friction=False, load=0``, gravity 0):
the crank angle then follows t(theta) = integral sqrt(J / 2E) dtheta, which
:class:`_bench_common.QuadratureReference` evaluates from the closed-form J.
Each setting runs two engine cycles (1440 deg) from theta0 = 0; its error is
the largest |crank-angle error| at the 1-deg output samples, its cost the
wall time of the whole ``simulate`` call per cycle (best of the repeats).

Run alone: ``python benchmarks/bench_rigid.py [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import warnings

import numpy as np
from _bench_common import CYCLE_RAD, SPEEDS, QuadratureReference, timed

from crank_slider import CrankSlider, EngineParameters, simulate

CYCLES = 2


def free_params() -> EngineParameters:
    return EngineParameters.default().replace(gravity=0.0)


def grid(quick: bool) -> list[dict]:
    """The swept settings: method, rtol, projection interval."""
    if quick:
        dop = [10.0**-k for k in range(3, 13)]
        out = [{"method": "DOP853", "rtol": r, "project_every_deg": 30.0} for r in dop]
        out += [{"method": "DOP853", "rtol": r, "project_every_deg": 180.0}
                for r in (1e-4, 1e-6, 1e-8, 1e-10)]
        out += [{"method": "LSODA", "rtol": r, "project_every_deg": 30.0}
                for r in (1e-6, 1e-8, 1e-10, 1e-12)]
        out += [{"method": "Radau", "rtol": r, "project_every_deg": 30.0}
                for r in (1e-6, 1e-8, 1e-10)]
        return out
    dop = [10.0 ** (-k / 2) for k in range(6, 26)]  # 1e-3 .. 3e-13, half decades
    out = [{"method": "DOP853", "rtol": r, "project_every_deg": 30.0} for r in dop]
    out += [{"method": "DOP853", "rtol": 10.0**-k, "project_every_deg": p}
            for p in (90.0, 360.0) for k in range(3, 13)]
    out += [{"method": "LSODA", "rtol": 10.0**-k, "project_every_deg": 30.0}
            for k in range(4, 13)]
    out += [{"method": "Radau", "rtol": 10.0**-k, "project_every_deg": 30.0}
            for k in range(4, 12)]
    return out


class OursRigid:
    """Our rigid plant at one speed, with its reference."""

    def __init__(self, theta_dot0: float) -> None:
        self.params = free_params()
        self.plant = CrankSlider(self.params, elastic=False)
        self.w = float(theta_dot0)
        self.t_end = CYCLES * CYCLE_RAD / self.w
        self.ref = QuadratureReference(self.params, 0.0, self.w,
                                       theta_max=CYCLES * CYCLE_RAD * 1.2 + 0.5)

    def run(self, method, rtol: float, project_every_deg: float = 30.0,
            outputs: str = "sensors"):
        """One run; ``method`` None: the plant's default integrator."""
        return simulate(self.plant, (0.0, self.t_end), theta_dot0=self.w, gas=None,
                        friction=False, load=0.0, method=method, rtol=rtol,
                        project_every_deg=project_every_deg, output_step_deg=1.0,
                        outputs=outputs)

    def error(self, res) -> float:
        p = self.plant
        th, thd = res.q[:, p.i_crank], res.v[:, p.i_crank]
        if not res.success or not np.all(np.isfinite(th)):
            return math.inf
        return float(np.max(np.abs(self.ref.angle_error(res.t - res.t[0], th, thd))))

    def measure(self, setting: dict, repeats: int) -> dict:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res, t = timed(lambda: self.run(**setting), repeats)
        return {**setting, "error_rad": self.error(res), "success": bool(res.success),
                "nfev": int(res.stats["nfev"]), "chunks": int(res.stats["chunks"]),
                "wall_per_cycle_s": t["best"] / CYCLES,
                "wall_per_cycle_median_s": t["median"] / CYCLES,
                "cpu_per_cycle_s": t["cpu_best"] / CYCLES,
                "nfev_per_cycle": res.stats["nfev"] / CYCLES}


def kinetic_energy_check(ours: OursRigid) -> dict:
    """Our initial kinetic energy against the closed form J(0) w^2 / 2."""
    q, v = ours.plant.assemble(0.0, ours.w)
    ke = ours.plant.energy(q, v)[0]
    return {"ours_J": ke, "closed_form_J": ours.ref.energy,
            "rel_diff": abs(ke - ours.ref.energy) / ours.ref.energy}


def sweep(quick: bool, log=print) -> dict:
    repeats = 1 if quick else 3
    out = {"cycles": CYCLES, "repeats": repeats, "speeds": {}}
    for label, w in SPEEDS.items():
        ours = OursRigid(w)
        rows = []
        for s in grid(quick):
            r = ours.measure(s, repeats)
            rows.append(r)
            log(f"  ours {label} {s['method']:6s} rtol {s['rtol']:.1e} proj "
                f"{s['project_every_deg']:5.0f}: err {r['error_rad']:.2e} rad, "
                f"{r['wall_per_cycle_s'] * 1e3:7.1f} ms/cycle, nfev {r['nfev']}")
        out["speeds"][label] = {"theta_dot0": w, "rows": rows,
                                "reference_vs_quad_s": ours.ref.check_against_quad(),
                                "energy": kinetic_energy_check(ours)}
    return out


def cheapest(rows: list[dict], level: float) -> dict | None:
    ok = [r for r in rows if r["error_rad"] <= level]
    return min(ok, key=lambda r: r["wall_per_cycle_s"]) if ok else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    res = sweep(args.quick)
    for label, d in res["speeds"].items():
        for level in (1e-7, 1e-10):
            c = cheapest(d["rows"], level)
            print(label, level, c)


if __name__ == "__main__":
    main()
