"""Rigid plant with simulate's default projection against MuJoCo at 1e-10 rad (issue 12).

The targeted re-run of ``run_all.py --parts rigid``'s one "done when" cell:
ours with ``simulate``'s defaults (the rigid plant's default integrator,
``CompiledDOP853`` since issue 12, and the default 30-deg projection interval),
the cheapest tolerance of a short list whose crank-angle error against the
quadrature reference is at most 1e-10 rad, against MuJoCo at the fastest
setting the last full sweep found for that level (``results.json``, its
error re-checked here on the current mass model). Free motion (gas,
friction, load, gravity off), two engine cycles, wall time per cycle; the
ratio from rounds interleaved in this process (best of ``--repeats`` each),
with the CPU-time ratio beside it (the wall ratio is indicative on a loaded
machine). The same rounds time scipy's own DOP853 (``method="DOP853"``, the
default before issue 12) at the chosen tolerance: ``python_over_ours``; and
ours with every output signal (``outputs="all"``, simulate's default) beside
the sensors-only runs the comparison uses.

Usage: ``python benchmarks/bench_rigid_default.py [--repeats 3]``; writes
``benchmarks/rigid_default.json``.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import bench_mujoco
import bench_rigid
from _bench_common import SPEEDS, machine_info, timed

LEVEL = 1e-10
RTOLS = (1e-9, 3e-10, 1e-10, 3e-11, 1e-11)
HERE = Path(__file__).resolve().parent


def _stored_mujoco(label: str) -> dict:
    comp = json.loads((HERE / "results.json").read_text())["rigid"]["comparison"][label]
    entries = comp if isinstance(comp, list) else list(comp.values())
    e = next(x for x in entries if isinstance(x, dict) and x.get("level") == LEVEL)
    return {k: e["mujoco"][k] for k in ("integrator", "timestep", "timeconst", "dampratio",
                                         "solimp", "solver", "iterations", "tolerance")}


def one_speed(label: str, w: float, repeats: int) -> dict:
    ours = bench_rigid.OursRigid(w)
    mj = bench_mujoco.MujocoRigid(ours.params, ours.plant, w, ours.ref)
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours.run(None, RTOLS[0])  # numba's cache load / compilation outside the timings
        for rtol in RTOLS:
            res, t = timed(lambda r=rtol: ours.run(None, r), repeats)
            rows.append({"rtol": rtol, "error_rad": ours.error(res),
                         "method": repr(ours.plant.default_integrator[0]),
                         "compiled": res.stats.get("compiled"),
                         "wall_per_cycle_s": t["best"] / bench_rigid.CYCLES,
                         "cpu_per_cycle_s": t["cpu_best"] / bench_rigid.CYCLES,
                         "nfev_per_cycle": res.stats["nfev"] / bench_rigid.CYCLES})
    ok = [r for r in rows if r["error_rad"] <= LEVEL]
    best = min(ok, key=lambda r: r["wall_per_cycle_s"]) if ok else None
    cfg = _stored_mujoco(label)
    mrow = mj.run(cfg, 1)
    out = {"ours_rows": rows, "ours_best": best, "mujoco_cfg": cfg,
           "mujoco_error_rad": mrow["error_rad"], "mujoco_reached": mrow["error_rad"] <= LEVEL}
    if best is None:
        return out
    w_o, w_m, w_p, c_o, c_m, c_p = [], [], [], [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(repeats):
            _, to = timed(lambda: ours.run(None, best["rtol"]), 1)
            w_o.append(to["best"] / bench_rigid.CYCLES)
            c_o.append(to["cpu_best"] / bench_rigid.CYCLES)
            m = mj.run(cfg, 1)
            w_m.append(m["wall_per_cycle_s"])
            c_m.append(m["cpu_per_cycle_s"])
            rp, tp = timed(lambda: ours.run("DOP853", best["rtol"]), 1)
            w_p.append(tp["best"] / bench_rigid.CYCLES)
            c_p.append(tp["cpu_best"] / bench_rigid.CYCLES)
        # the same runs with every output signal (simulate's default outputs="all")
        _, ta = timed(lambda: ours.run(None, best["rtol"], outputs="all"), repeats)
    out["ours_all_outputs_s"] = ta["best"] / bench_rigid.CYCLES
    out["ours_all_outputs_cpu_s"] = ta["cpu_best"] / bench_rigid.CYCLES
    out.update({"ours_s": w_o, "mujoco_s": w_m, "python_dop853_s": w_p,
                "ours_cpu_s": c_o, "mujoco_cpu_s": c_m, "python_dop853_cpu_s": c_p,
                "python_dop853_error_rad": ours.error(rp),
                "mujoco_over_ours": min(w_m) / min(w_o),
                "mujoco_over_ours_cpu": min(c_m) / min(c_o),
                "python_over_ours": min(w_p) / min(w_o)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    res = {"machine": machine_info(), "level_rad": LEVEL, "target_mujoco_over_ours": 5.0}
    for label, w in SPEEDS.items():
        r = one_speed(label, w, a.repeats)
        res[label] = r
        b = r["ours_best"]
        err = b["error_rad"] if b else float("nan")
        print(f"{label}: ours {b['method'] if b else None} rtol {b['rtol'] if b else None} "
              f"err {err:.2e}, MuJoCo err {r['mujoco_error_rad']:.2e}, "
              f"MuJoCo/ours {r.get('mujoco_over_ours', float('nan')):.2f} "
              f"(CPU {r.get('mujoco_over_ours_cpu', float('nan')):.2f}), "
              f"scipy DOP853/ours {r.get('python_over_ours', float('nan')):.2f} "
              f"(ours {min(r.get('ours_s', [float('nan')])) * 1e3:.1f} ms/cycle, MuJoCo "
              f"{min(r.get('mujoco_s', [float('nan')])) * 1e3:.1f}; ours with all outputs "
              f"{r.get('ours_all_outputs_s', float('nan')) * 1e3:.1f})", flush=True)
    (HERE / "rigid_default.json").write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
