"""Rigid plant with simulate's default projection against MuJoCo at 1e-10 rad (issue 12).

The targeted re-run of ``run_all.py --parts rigid``'s one "done when" cell:
ours with ``simulate``'s default 30-deg projection interval, DOP853, the
cheapest tolerance of a short list whose crank-angle error against the
quadrature reference is at most 1e-10 rad, against MuJoCo at the fastest
setting the last full sweep found for that level (``results.json``, its
error re-checked here on the current mass model). Free motion (gas,
friction, load, gravity off), two engine cycles, wall time per cycle; the
ratio from rounds interleaved in this process (best of ``--repeats`` each).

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
        for rtol in RTOLS:
            res, t = timed(lambda r=rtol: ours.run("DOP853", r), repeats)
            rows.append({"rtol": rtol, "error_rad": ours.error(res),
                         "wall_per_cycle_s": t["best"] / bench_rigid.CYCLES,
                         "nfev_per_cycle": res.stats["nfev"] / bench_rigid.CYCLES})
    ok = [r for r in rows if r["error_rad"] <= LEVEL]
    best = min(ok, key=lambda r: r["wall_per_cycle_s"]) if ok else None
    cfg = _stored_mujoco(label)
    mrow = mj.run(cfg, 1)
    out = {"ours_rows": rows, "ours_best": best, "mujoco_cfg": cfg,
           "mujoco_error_rad": mrow["error_rad"], "mujoco_reached": mrow["error_rad"] <= LEVEL}
    if best is None:
        return out
    w_o, w_m = [], []
    for _ in range(repeats):
        _, to = timed(lambda: ours.run("DOP853", best["rtol"]), 1)
        w_o.append(to["best"] / bench_rigid.CYCLES)
        w_m.append(mj.run(cfg, 1)["wall_per_cycle_s"])
    out.update({"ours_s": w_o, "mujoco_s": w_m, "mujoco_over_ours": min(w_m) / min(w_o)})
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
        print(f"{label}: ours DOP853 rtol {b['rtol'] if b else None} err {err:.2e}, "
              f"MuJoCo err {r['mujoco_error_rad']:.2e}, "
              f"MuJoCo/ours {r.get('mujoco_over_ours', float('nan')):.2f} "
              f"(ours {min(r.get('ours_s', [float('nan')])) * 1e3:.1f} ms/cycle, MuJoCo "
              f"{min(r.get('mujoco_s', [float('nan')])) * 1e3:.1f})", flush=True)
    (HERE / "rigid_default.json").write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
