"""Run every benchmark of the crank-slider plant and write RESULTS.md and results.json.

Usage (from the repository root, in the project's environment)::

    python benchmarks/run_all.py            # full run, ~15-30 min on 2 cores
    python benchmarks/run_all.py --quick    # coarser sweeps, fewer repeats, < ~5 min
    python benchmarks/run_all.py --render   # rewrite RESULTS.md from results.json

The full run writes ``benchmarks/RESULTS.md`` and ``benchmarks/results.json``
(the checked-in files); ``--quick`` writes them to ``benchmarks/quick/``
unless ``--out`` says otherwise. MuJoCo (``pip install mujoco``, the
``bench`` extra) is optional: without it the peer comparison is skipped.

Parts (``--parts``): ``rigid`` (ours against MuJoCo at equal crank-angle
accuracy), ``elastic`` (real-time factor, accuracy of the low modes, cost
against lumping), ``profile`` (cProfile of a 10-degree elastic run).
Timings are wall times, best of the repeats; ours / MuJoCo ratios come from
runs interleaved in this one process, so machine load affects both alike.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_rigid  # noqa: E402
from _bench_common import SPEEDS, calibration, fmt, machine_info, timed  # noqa: E402

LEVELS = (1e-7, 1e-10)
TARGET_RATIO = 5.0  # the issue: ours at least 5x faster than MuJoCo at 1e-10 rad


def log(msg: str) -> None:
    print(msg, flush=True)


# ------------------------------------------------------------------ part 1
def _pick(rows: list[dict], proxy, k: int = 3) -> list[dict]:
    """The k best rows by a deterministic cost proxy plus the k fastest measured ones."""
    out = []
    for r in sorted(rows, key=proxy)[:k] + sorted(rows, key=lambda r: r["wall_per_cycle_s"])[:k]:
        if not any(r is o for o in out):
            out.append(r)
    return out


def _retime_ours(ours: bench_rigid.OursRigid, rows: list[dict], repeats: int) -> list[dict]:
    out = []
    for r in _pick(rows, lambda r: r["nfev_per_cycle"]):
        s = {k: r[k] for k in ("method", "rtol", "project_every_deg")}
        out.append(ours.measure(s, repeats))
    return out


def _mj_proxy(r: dict) -> float:
    """Steps times force evaluations per step: the cost apart from the machine's noise."""
    return r["nstep"] * (4 if r["integrator"] == "RK4" else 1)


def _mj_candidates(rows: list[dict], level: float) -> list[dict]:
    """Passing rows, one per (integrator, step, solver settings): the cost depends on those."""
    best: dict[tuple, dict] = {}
    for r in rows:
        if r["error_rad"] <= level:
            key = (r["integrator"], r["timestep"], r["solver"], r["iterations"], r["tolerance"])
            if key not in best or r["error_rad"] < best[key]["error_rad"]:
                best[key] = r
    return sorted(best.values(), key=lambda r: (_mj_proxy(r), r["wall_per_cycle_s"]))


def _consolidate(entry: dict) -> dict:
    """Keep the overall winner the cheapest of both in the interleaved rounds.

    The default-projection winner is one of the overall candidates; when the
    side-by-side rounds time it below the overall pick (noise on a loaded
    machine), it is the overall winner. Idempotent.
    """
    il = entry.get("interleaved")
    if il and min(il["ours_default_projection_s"]) < min(il["ours_s"]):
        entry["ours"] = dict(entry["ours_default_projection"])
        il["ours_s"] = list(il["ours_default_projection_s"])
        entry["ratio_ours_over_mujoco"] = entry["ratio_default_projection_over_mujoco"]
    return entry


def _cfg(r: dict) -> dict:
    return {k: r[k] for k in ("integrator", "timestep", "timeconst", "dampratio", "solimp",
                              "solver", "iterations", "tolerance")}


def part_rigid(quick: bool) -> dict:
    import bench_mujoco

    t0 = time.perf_counter()
    log("part 1: rigid plant, ours")
    ours_sweep = bench_rigid.sweep(quick, log)
    out = {"ours": ours_sweep, "levels": list(LEVELS), "comparison": {}}
    have_mj = bench_mujoco.mujoco is not None
    refs = {}
    runners = {}
    for label, w in SPEEDS.items():
        o = bench_rigid.OursRigid(w)
        runners[label] = o
        refs[label] = (o.params, o.plant, o.ref)
    if have_mj:
        log("part 1: rigid plant, MuJoCo")
        mj_sweep = bench_mujoco.sweep(quick, refs, LEVELS, log)
        out["mujoco"] = mj_sweep
    else:
        out["mujoco"] = None
        log("MuJoCo not installed: peer comparison skipped")
    repeats = 3 if quick else 5
    for label in SPEEDS:
        ours = runners[label]
        rows = ours_sweep["speeds"][label]["rows"]
        comp = {}
        mj = mj_rows = None
        if have_mj:
            mj = out["mujoco"]["speeds"][label]["_runner"]
            mj_rows = out["mujoco"]["speeds"][label]["rows"]
        for level in LEVELS:
            entry: dict = {"level": level}
            # overall, and restricted to simulate's default projection interval (30 deg)
            for name, pool in (("ours", rows),
                               ("ours_default_projection",
                                [r for r in rows if r["project_every_deg"] == 30.0])):
                ok = [r for r in pool if r["error_rad"] <= level]
                if ok:
                    best_o = min(_retime_ours(ours, ok, repeats),
                                 key=lambda r: r["wall_per_cycle_s"])
                    entry[name] = {**best_o, "reached": True}
                else:
                    b = min(pool, key=lambda r: r["error_rad"])
                    entry[name] = {**_retime_ours(ours, [b], repeats)[0], "reached": False}
            if have_mj:
                cands = _mj_candidates(mj_rows, level)
                reached = bool(cands)
                if not reached:  # best accuracy MuJoCo reaches, and what it costs
                    cands = [min(mj_rows, key=lambda r: r["error_rad"])]
                # solver / iterations / tolerance at the cheapest passing setting
                tuned = bench_mujoco.tune_solver(mj, cands[0], level, 1 if quick else 3)
                mj_rows.extend(tuned)
                if reached:
                    cands = _pick(_mj_candidates(mj_rows, level), _mj_proxy)
                else:
                    cands = [min([cands[0]] + tuned, key=lambda r: (r["error_rad"],
                                                                    r["wall_per_cycle_s"]))]
                timed_c = [mj.run(_cfg(c), repeats) for c in cands]
                mj_best = min(timed_c, key=lambda r: r["wall_per_cycle_s"])
                entry["mujoco"] = {**mj_best, "reached": reached}
                # interleaved rounds: the ratio from runs side by side
                keys = ("method", "rtol", "project_every_deg")
                s_ours = {k: entry["ours"][k] for k in keys}
                s_def = {k: entry["ours_default_projection"][k] for k in keys}
                w_o, w_d, w_m = [], [], []
                for _ in range(repeats):
                    _, to = timed(lambda s=s_ours, o=ours: o.run(**s), 1)
                    w_o.append(to["best"] / bench_rigid.CYCLES)
                    rm = mj.run(_cfg(mj_best), 1)
                    w_m.append(rm["wall_per_cycle_s"])
                    _, td = timed(lambda s=s_def, o=ours: o.run(**s), 1)
                    w_d.append(td["best"] / bench_rigid.CYCLES)
                entry["interleaved"] = {"ours_s": w_o, "ours_default_projection_s": w_d,
                                        "mujoco_s": w_m}
                entry["ratio_ours_over_mujoco"] = min(w_o) / min(w_m)
                entry["ratio_default_projection_over_mujoco"] = min(w_d) / min(w_m)
                _consolidate(entry)
                entry["mujoco_python_loop"] = mj.python_loop(_cfg(mj_best), 1 if quick else 2)
                log(f"  {label} level {level:.0e}: ours {min(w_o) * 1e3:.1f} ms/cycle "
                    f"({entry['ours']['method']} rtol {entry['ours']['rtol']:.1e}), MuJoCo "
                    f"{min(w_m) * 1e3:.1f} ms/cycle ({mj_best['integrator']} h "
                    f"{mj_best['timestep']:.0e}, err {mj_best['error_rad']:.1e}, "
                    f"reached={reached}); ours/MuJoCo {entry['ratio_ours_over_mujoco']:.2f}")
            comp[f"{level:.0e}"] = entry
        out["comparison"][label] = comp
    if have_mj:
        for d in out["mujoco"]["speeds"].values():
            d.pop("_runner", None)
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------ parts 2, 3
def part_elastic(quick: bool) -> dict:
    import bench_elastic

    t0 = time.perf_counter()
    log("part 2: elastic plant")
    out = bench_elastic.run(quick, log)
    out["wall_s"] = time.perf_counter() - t0
    return out


def part_profile(quick: bool) -> dict:
    import bench_profile

    t0 = time.perf_counter()
    log("part 3: profile")
    out = bench_profile.profile(10.0, 20)
    out["rhs_breakdown"] = bench_profile.rhs_breakdown(3 if quick else 5)
    out["wall_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------ render
def _x(speedup: float) -> str:
    """'3.2x faster' / '2.5x slower' from ours-over-MuJoCo speed-up."""
    if speedup >= 1:
        return f"{speedup:.2f}x faster"
    return f"{1 / speedup:.2f}x slower"


def _ours_setting(r: dict) -> str:
    s = f"{r['method']} rtol {r['rtol']:.0e}"
    if r["project_every_deg"] != 30.0:
        s += f", project every {r['project_every_deg']:.0f} deg"
    return s


def _mj_setting(r: dict) -> str:
    return (f"{r['integrator']} h {r['timestep']:.2g} s, solref {r['timeconst']:.2g} "
            f"{r['dampratio']:g}, "
            f"solimp {r['solimp'].split()[0]}, {r['solver']} it {r['iterations']} "
            f"tol {r['tolerance']:.0e}")


def render(res: dict) -> str:
    m = res["machine"]
    L = []
    add = L.append
    add("# Benchmarks: crank_slider plant\n")
    add(f"Generated by `python benchmarks/run_all.py{' --quick' if res['quick'] else ''}` "
        f"on **{m['date']}**; raw numbers in `results.json`. Re-render this file from it with "
        "`python benchmarks/run_all.py --render`.\n")
    add("| machine | value |\n|---|---|")
    for k, v in (("date", m["date"]), ("machine (`uname -m`)", m["machine"]),
                 ("cores (`nproc`)", m["nproc"]), ("CPU", m["cpu_model"]),
                 ("Python", m["python"]), ("Pinocchio (pin)", m["pinocchio"]),
                 ("NumPy / SciPy", f"{m['numpy']} / {m['scipy']}"),
                 ("MuJoCo", m["mujoco"] or "not installed"),
                 ("mode", "quick" if res["quick"] else "full"),
                 ("total wall time", f"{res['wall_s'] / 60:.1f} min")):
        add(f"| {k} | {v} |")
    c0, c1 = res["calibration"]["start"], res["calibration"]["end"]
    add("")
    add(f"Load: the machine is shared (other work runs alongside), load average "
        f"{m['loadavg'][0]:.2f} at the start and {res['loadavg_end'][0]:.2f} at the end on "
        f"{m['nproc']} cores. A fixed single-threaded calibration workload took "
        f"{c0['best_s'] * 1e3:.1f} ms (median/best - 1 = {c0['spread'] * 100:.0f} %) at the "
        f"start and {c1['best_s'] * 1e3:.1f} ms ({c1['spread'] * 100:.0f} %) at the end. "
        "Every time below is the best of its repeats; expect roughly +-20 % between runs, "
        "less on the ratios, which come from interleaved runs in one process.\n")

    if "rigid" in res:
        _render_rigid(res["rigid"], add)
    if "elastic" in res:
        _render_elastic(res["elastic"], add)
    if "profile" in res:
        _render_profile(res["profile"], add, res.get("elastic"))
    return "\n".join(L) + "\n"


def _render_rigid(r: dict, add) -> None:
    add("## 1. Rigid plant against MuJoCo at equal crank-angle accuracy\n")
    add("Free motion (gas, friction, load and gravity off) from TDC for two engine cycles "
        "(1440 deg). Error: the largest crank-angle deviation from the quadrature reference "
        "t(theta) = integral sqrt(J / 2E) dtheta (closed-form J of `tests/closed_form.py`, "
        "E from J(0) and the initial speed), at every 1-deg sample (ours) or ~0.5-deg "
        "sample (MuJoCo). Cost: wall time per engine cycle (720 deg) of the whole "
        "`simulate` call (ours) or of `mujoco.rollout` (the stepping loop in C++, MuJoCo's "
        "fastest path); the plain Python `mj_step` loop is given too. \"Cheapest reaching "
        "the level\": the lowest cost among all swept settings whose error is at most the "
        "level.\n")
    add("| speed | level (rad) | ours: cheapest setting | error | ms/cycle | MuJoCo: fastest "
        "setting | error | ms/cycle (rollout) | ms/cycle (Python loop) | ours / MuJoCo |")
    add("|---|---|---|---|---|---|---|---|---|---|")
    verdicts = []
    for label, comp in r["comparison"].items():
        for key, e in comp.items():
            o = e["ours"]
            mj = e.get("mujoco")
            ours_ms = (min(e["interleaved"]["ours_s"]) if "interleaved" in e
                       else o["wall_per_cycle_s"]) * 1e3
            ocell = _ours_setting(o) + ("" if o["reached"] else " (best reached)")
            if mj:
                mj_ms = min(e["interleaved"]["mujoco_s"]) * 1e3
                mcell = _mj_setting(mj) + ("" if mj["reached"] else
                                           " (**does not reach the level**: best reached)")
                ratio = e["ratio_ours_over_mujoco"]
                add(f"| {label} | {key} | {ocell} | {o['error_rad']:.1e} | {ours_ms:.1f} | "
                    f"{mcell} | {mj['error_rad']:.1e} | {mj_ms:.1f} | "
                    f"{e['mujoco_python_loop']['wall_per_cycle_s'] * 1e3:.1f} | "
                    f"**{ratio:.2f}** |")
                verdicts.append((label, key, ratio, mj["reached"], o["reached"]))
            else:
                add(f"| {label} | {key} | {ocell} | {o['error_rad']:.1e} | {ours_ms:.1f} | "
                    "- | - | - | - | - |")
    add("")
    has_def = any("ours_default_projection" in e for c in r["comparison"].values()
                  for e in c.values())
    if has_def and verdicts:
        add("The same, our settings restricted to `simulate`'s default projection interval "
            "(`project_every_deg=30`), timed in the same interleaved rounds:\n")
        add("| speed | level (rad) | ours (30-deg projection): cheapest setting | error | "
            "ms/cycle | ours / MuJoCo |")
        add("|---|---|---|---|---|---|")
        for label, comp in r["comparison"].items():
            for key, e in comp.items():
                o = e["ours_default_projection"]
                add(f"| {label} | {key} | {_ours_setting(o)}"
                    f"{'' if o['reached'] else ' (best reached)'} | {o['error_rad']:.1e} | "
                    f"{min(e['interleaved']['ours_default_projection_s']) * 1e3:.1f} | "
                    f"**{e['ratio_default_projection_over_mujoco']:.2f}** |")
        add("")
    if verdicts:
        add(f"Target (issue): ours at least {TARGET_RATIO:g}x faster than MuJoCo at 1e-10 rad, "
            f"i.e. ours / MuJoCo <= {1 / TARGET_RATIO:g}.\n")
        for label, key, ratio, mj_ok, o_ok in verdicts:
            e = r["comparison"][label][key]
            speed = 1 / ratio
            sp_def = 1 / e["ratio_default_projection_over_mujoco"]
            if key == "1e-10":
                met = "**met**" if (speed >= TARGET_RATIO and o_ok) else "**not met**"
                met_d = "met" if (sp_def >= TARGET_RATIO
                                  and e["ours_default_projection"]["reached"]) else "not met"
                tail = (f"target {met} (with the default 30-deg projection: {sp_def:.2f}x, "
                        f"{met_d})")
            else:
                tail = (f"no target at this level (default 30-deg projection: "
                        f"{_x(sp_def)})")
            note = "" if mj_ok else " (MuJoCo does not reach the level; compared at its best)"
            add(f"- {label}, {key} rad: ours is {_x(speed)} than MuJoCo{note}; {tail}.")
        add("")
    if verdicts:
        add("Cost anatomy of the winners: ours = right-hand sides per cycle x cost of one; "
            "MuJoCo = steps per cycle x cost of one (RK4: four force evaluations a step).\n")
        add("| speed | level | ours RHS/cycle | ours us/RHS | MuJoCo steps/cycle | "
            "MuJoCo us/step |")
        add("|---|---|---|---|---|---|")
        for label, comp in r["comparison"].items():
            for key, e in comp.items():
                o, mj = e["ours"], e["mujoco"]
                o_ms = min(e["interleaved"]["ours_s"])
                m_ms = min(e["interleaved"]["mujoco_s"])
                steps = mj["nstep"] / bench_rigid.CYCLES
                add(f"| {label} | {key} | {o['nfev_per_cycle']:.0f} | "
                    f"{o_ms / o['nfev_per_cycle'] * 1e6:.1f} | {steps:.0f} | "
                    f"{m_ms / steps * 1e6:.2f} |")
        add("")
    # energy / reference checks
    add("Same mechanism, same reference: initial kinetic energy at TDC and the reference's "
        "own error.\n")
    add("| speed | ours (J) | MuJoCo (J) | rel. diff ours/MuJoCo | rel. diff ours/closed form "
        "| Gauss-Legendre vs quad (s) |")
    add("|---|---|---|---|---|---|")
    for label, d in r["ours"]["speeds"].items():
        mj = r["mujoco"]["speeds"][label]["energy"] if r.get("mujoco") else None
        mj_j = f"{mj['mujoco_J']:.12g}" if mj else "-"
        mj_d = f"{mj['rel_diff']:.1e}" if mj else "-"
        add(f"| {label} | {d['energy']['ours_J']:.12g} | {mj_j} | {mj_d} | "
            f"{d['energy']['rel_diff']:.1e} | {d['reference_vs_quad_s']:.1e} |")
    add("")
    # ours sweep table
    add("### Our plant: the sweep\n")
    add("Error (rad) and ms per cycle for every swept setting (projection every 30 deg "
        "unless said).\n")
    labels = list(r["ours"]["speeds"])
    add("| setting | " + " | ".join(f"{lb} error | {lb} ms/cycle | {lb} RHS/cycle"
                                     for lb in labels) + " |")
    add("|---|" + "---|---|---|" * len(labels))
    rows0 = r["ours"]["speeds"][labels[0]]["rows"]
    for i, row in enumerate(rows0):
        cells = []
        for lb in labels:
            x = r["ours"]["speeds"][lb]["rows"][i]
            cells.append(f"{fmt(x['error_rad'], '.1e')} | {x['wall_per_cycle_s'] * 1e3:.1f} | "
                         f"{x['nfev_per_cycle']:.0f}")
        add(f"| {_ours_setting(row)} | " + " | ".join(cells) + " |")
    add("")
    if r.get("mujoco"):
        _render_mj_map(r, add)


def _render_mj_map(r: dict, add) -> None:
    mjr = r["mujoco"]
    add("### MuJoCo: the sweep\n")
    add(f"MuJoCo {mjr['version']}. For each integrator and time step: the smallest error over "
        "the swept closure stiffness (solref timeconst 1e-5 .. 0.02 s with `refsafe` off, "
        "solimp d = 0.9999, the most MuJoCo allows; other impedances were tried at the best "
        "timeconst and were never better), with the timeconst that gave it, and the cost per "
        "cycle (single run; Newton, 10 iterations, tolerance 1e-10). `inf`: diverged at every "
        "stiffness tried.\n")
    labels = list(mjr["speeds"])
    add("| integrator | h (s) | " + " | ".join(f"{lb} best error | {lb} at timeconst | "
                                              f"{lb} ms/cycle" for lb in labels) + " |")
    add("|---|---|" + "---|---|---|" * len(labels))
    keys = []
    for row in mjr["speeds"][labels[0]]["rows"]:
        k = (row["integrator"], row["timestep"])
        if row["stage"] == "integrator/step/stiffness" and k not in keys:
            keys.append(k)
    for k in keys:
        cells = []
        for lb in labels:
            same = [x for x in mjr["speeds"][lb]["rows"]
                    if (x["integrator"], x["timestep"]) == k
                    and x["stage"] == "integrator/step/stiffness"]
            b = min(same, key=lambda x: x["error_rad"])
            cells.append(f"{fmt(b['error_rad'], '.1e')} | {b['timeconst']:.2g} | "
                         f"{b['wall_per_cycle_s'] * 1e3:.1f}")
        add(f"| {k[0]} | {k[1]:.2g} | " + " | ".join(cells) + " |")
    add("")
    add("Impedance at the best timeconst (RK4), error in rad:\n")
    add("| speed | h (s) | timeconst | d = 0.9999 | 0.999 | 0.99 | default (0.9 0.95) |")
    add("|---|---|---|---|---|---|---|")
    for lb in labels:
        rows = mjr["speeds"][lb]["rows"]
        for h in sorted({x["timestep"] for x in rows if x["integrator"] == "RK4"},
                        reverse=True):
            imp = [x for x in rows if x["stage"] == "impedance" and x["timestep"] == h]
            if not imp:
                continue
            tc = imp[0]["timeconst"]
            base = [x for x in rows if x["stage"] == "integrator/step/stiffness"
                    and x["integrator"] == "RK4" and x["timestep"] == h
                    and x["timeconst"] == tc]
            by = {x["solimp"].split()[0]: x["error_rad"] for x in imp}
            add(f"| {lb} | {h:.2g} | {tc:.2g} | {fmt(base[0]['error_rad'], '.1e')} | "
                f"{fmt(by.get('0.999'), '.1e')} | {fmt(by.get('0.99'), '.1e')} | "
                f"{fmt(by.get('0.9'), '.1e')} |")
    add("")
    add("Damping ratio (solref's second number) at the three best timeconsts of each RK4 step "
        "whose error is within 10x of a level: best error with damping ratio 1 against the "
        "best over 0.3 .. 2.\n")
    add("| speed | h (s) | best, ratio 1 | best over ratios | at timeconst, ratio |")
    add("|---|---|---|---|---|")
    for lb in labels:
        rows = mjr["speeds"][lb]["rows"]
        for h in sorted({x["timestep"] for x in rows if x["stage"] == "damping ratio"},
                        reverse=True):
            one = [x for x in rows if x["timestep"] == h and x["integrator"] == "RK4"
                   and x["stage"] == "integrator/step/stiffness"]
            allr = one + [x for x in rows if x["timestep"] == h
                          and x["stage"] == "damping ratio"]
            b1 = min(one, key=lambda x: x["error_rad"])
            ba = min(allr, key=lambda x: x["error_rad"])
            add(f"| {lb} | {h:.2g} | {fmt(b1['error_rad'], '.1e')} | "
                f"{fmt(ba['error_rad'], '.1e')} | {ba['timeconst']:.2g}, {ba['dampratio']:g} |")
    add("")
    add("Solver settings at the winning setting of each level (error rad, ms/cycle):\n")
    add("| speed | setting | solver | iterations | tolerance | error | ms/cycle |")
    add("|---|---|---|---|---|---|---|")
    for lb in labels:
        rows = [x for x in mjr["speeds"][lb]["rows"] if x["stage"] == "solver"]
        for x in rows:
            add(f"| {lb} | {x['integrator']} h {x['timestep']:.2g} tc {x['timeconst']:.2g} "
                f"ratio {x['dampratio']:g} | "
                f"{x['solver']} | {x['iterations']} | {x['tolerance']:.0e} | "
                f"{fmt(x['error_rad'], '.1e')} | {x['wall_per_cycle_s'] * 1e3:.1f} |")
    add("")


def _render_elastic(e: dict, add) -> None:
    add("## 2. Elastic plant\n")
    rt = e["real_time"]
    add(f"Default plant (nv = {e['nv']}), default settings ({rt['method']}, rtol "
        f"{rt['rtol']:g}, default outputs every 1 deg), firing gas, friction, load "
        f"{e['load_Nm']:g} N m, {e['theta_dot0']:g} rad/s (1432 rpm), one engine cycle "
        "from theta0 = 0.\n")
    add("| simulated | wall | real-time factor | RHS evaluations | Jacobians | LU | "
        "max closure residual |")
    add("|---|---|---|---|---|---|---|")
    add(f"| {rt['simulated_s'] * 1e3:.1f} ms ({rt['span_deg']:.0f} deg) | {rt['wall_s']:.2f} s "
        f"| **{rt['real_time_factor']:.4f}** (1/{1 / rt['real_time_factor']:.0f}) | "
        f"{rt['nfev']} | {rt['njev']} | {rt['nlu']} | "
        f"{fmt(rt['max_constraint_residual_m'], '.1e')} m |")
    fd = rt["njev"] * 2 * e["nv"]
    add(f"\nOf the {rt['nfev']} right-hand sides, about {fd} ({fd / rt['nfev'] * 100:.0f} %) "
        f"are the finite-difference Jacobians (njev x (nq + nv) = {rt['njev']} x "
        f"{2 * e['nv']}); wall times of the repeats: "
        + ", ".join(f"{x:.2f} s" for x in rt["walls"]) + ".\n")
    a = e["accuracy"]
    f3 = ", ".join(f"{x:.0f}" for x in e["modes_below_3khz"])
    add(f"Accuracy: {a['span_deg']:.0f} deg from {a['start_deg']:.0f} deg (firing TDC at 360 "
        f"deg; initial state: {a['initial_state']}, crank at "
        f"{a['theta_at_start_deg']:.1f} deg), {a['default']} against {a['reference']}, "
        f"{a['samples']} samples (0.1 deg). Crankshaft modes below 3 kHz: {f3} Hz; q1..q3 "
        "are the three lowest, y1 - theta (gear-end angle minus the mean rotation) sees all "
        "modes.\n")
    add("| signal | max abs error | amplitude (max abs, reference) | error / amplitude |")
    add("|---|---|---|---|")
    for k, v in a["errors"].items():
        add(f"| {k} | {v['max_abs_error']:.2e} rad | {v['amplitude']:.2e} rad | "
            f"**{v['relative']:.1e}** |")
    add(f"| crank speed | {a['theta_dot_max_abs_error']:.1e} rad/s | | |")
    add("")
    add(f"Window cost: default {a['wall_default_s']:.2f} s ({a['nfev_default']} RHS), reference "
        f"{a['wall_reference_s']:.2f} s ({a['nfev_reference']} RHS).\n")
    add(f"Cost against lumping (ElasticSpec crank_segments x rod_segments, shear on), each "
        f"simulated like the run above over {e['lumping_span_deg']:.0f} deg from theta0 = 0.\n")
    add("| crank seg. | rod seg. | nv | compliant joints | highest crank mode (Hz) | highest rod "
        "mode (Hz) | lowest modes (Hz) | wall per simulated ms | vs default | RHS | Jacobians |")
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    base = [x for x in e["lumping"] if x["crank_segments"] == 2 and x["rod_segments"] == 3]
    b = base[0]["wall_per_sim_ms_s"] if base else None
    for x in e["lumping"]:
        low = ", ".join(f"{f:.0f}" for f in x["f_lowest_hz"][:3])
        rel = f"{x['wall_per_sim_ms_s'] / b:.2f}" if b else "-"
        add(f"| {x['crank_segments']} | {x['rod_segments']} | {x['nv']} | "
            f"{x['n_compliant_joints']} | {x['f_max_crank_hz']:.0f} | {x['f_max_rod_hz']:.0f} | "
            f"{low} | {x['wall_per_sim_ms_s']:.3f} s | {rel} | {x['nfev']} | {x['njev']} |")
    add("")


def _render_profile(p: dict, add, elastic: dict | None = None) -> None:
    add("## 3. Where the time goes (cProfile, default elastic plant, 10 deg from TDC)\n")
    add(f"{p['deg']:.0f} crank degrees at 150 rad/s with gas, friction and load 31 N m: "
        f"{p['wall_s_unprofiled']:.2f} s without the profiler, {p['total_s']:.2f} s under "
        f"it; {p['solver_steps']} {p['method']} steps, {p['nfev']} right-hand sides, "
        f"{p['njev']} Jacobians, {p['nlu']} LU factorisations "
        f"({p['us_per_rhs_profiled']:.0f} us per right-hand side under the profiler). "
        f"Pinocchio's C++ (the self time of the `_pin.py` wrappers, which cProfile cannot "
        f"see into): {p['pinocchio_frac'] * 100:.0f} %.\n")
    if elastic:
        rt = elastic["real_time"]
        zeta = rt.get("damping_ratio")  # absent in results written before it was recorded
        damping = "" if zeta is None else f"{zeta * 100:g} % damping, "
        add(f"Start-up: these first {p['deg']:.0f} deg ({p['deg'] / rt['span_deg'] * 100:.1f} % "
            f"of the cycle) take {p['nfev'] / rt['nfev'] * 100:.0f} % of the one-cycle run's "
            f"right-hand sides ({p['nfev']} of {rt['nfev']}) and "
            f"{p['wall_s_unprofiled'] / rt['wall_s'] * 100:.0f} % of its wall time: the run "
            "starts with zero elastic deflection, and Radau follows the ringing of the lightly "
            f"damped high lumped modes ({damping}up to 1e5 Hz) until it has decayed below the "
            "tolerance.\n")
    add("| group (cumulative) | share | calls |")
    add("|---|---|---|")
    for k, v in p["groups"].items():
        add(f"| {k} | {v['frac'] * 100:.1f} % | {v['calls']} |")
    add("")
    rb = p.get("rhs_breakdown")
    if rb:
        add("Cost of the pieces of one right-hand side at one state (us per call, best of "
            "repeats, no profiler):\n")
        add("| piece | rigid (nv 4) | elastic (nv " + str(rb["elastic"]["nv"]) + ") |")
        add("|---|---|---|")
        for k, lab in (("pinocchio_constraintDynamics_us", "Pinocchio `constraintDynamics` alone"),
                       ("plant.forward_dynamics_us", "`CrankSlider.forward_dynamics` (wraps it)"),
                       ("forces_off_us", "`simulate._forces`, every force off"),
                       ("forces_gas_friction_load_us", "`simulate._forces`, gas + friction + "
                                                       "load"),
                       ("throw_angle_us", "`CrankSlider.throw_angle` (inside `_forces` with gas)")):
            add(f"| {lab} | {rb['rigid'][k]:.1f} | {rb['elastic'][k]:.1f} |")
        add(f"\nSetting up the default gas model (`gas=\"default\"`, done by every `simulate` "
            f"call): {rb['gas_default_setup_s'] * 1e3:.0f} ms.\n")
    for key, title in (("top_cumulative", "Top by cumulative time"),
                       ("top_self", "Top by self time")):
        add(f"{title}:\n")
        add("| function | calls | self (s) | cumulative (s) | cumulative share |")
        add("|---|---|---|---|---|")
        for r in p[key][:15]:
            add(f"| `{r['function']}` | {r['calls']} | {r['self_s']:.3f} | {r['cum_s']:.3f} | "
                f"{r['cum_frac'] * 100:.1f} % |")
        add("")


# ------------------------------------------------------------------ main
def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return x


def _revive(x):
    if isinstance(x, dict):
        return {k: _revive(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_revive(v) for v in x]
    if x in ("inf", "nan", "-inf"):
        return float(x)
    return x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Run the crank_slider benchmarks.")
    ap.add_argument("--quick", action="store_true", help="coarser sweeps, fewer repeats")
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default: benchmarks/, or benchmarks/quick/ with "
                         "--quick)")
    ap.add_argument("--parts", default="rigid,elastic,profile",
                    help="comma-separated subset of rigid,elastic,profile")
    ap.add_argument("--render", action="store_true",
                    help="only rewrite RESULTS.md from results.json in --out")
    args = ap.parse_args(argv)
    out_dir = args.out or (HERE / "quick" if args.quick else HERE)
    out_dir.mkdir(parents=True, exist_ok=True)
    jpath, mpath = out_dir / "results.json", out_dir / "RESULTS.md"
    if args.render:
        res = _revive(json.loads(jpath.read_text()))
        for comp in res.get("rigid", {}).get("comparison", {}).values():
            for entry in comp.values():
                _consolidate(entry)
        mpath.write_text(render(res))
        log(f"wrote {mpath}")
        return 0
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    t0 = time.perf_counter()
    res: dict = {"quick": args.quick, "machine": machine_info(), "parts": parts,
                 "calibration": {"start": calibration()}}
    log(f"machine: {res['machine']}")
    if "rigid" in parts:
        res["rigid"] = part_rigid(args.quick)
    if "elastic" in parts:
        res["elastic"] = part_elastic(args.quick)
    if "profile" in parts:
        res["profile"] = part_profile(args.quick)
    res["calibration"]["end"] = calibration()
    res["loadavg_end"] = list(os.getloadavg())
    res["wall_s"] = time.perf_counter() - t0
    res = _clean(res)
    jpath.write_text(json.dumps(res, indent=1) + "\n")
    mpath.write_text(render(_revive(res)))
    log(f"wrote {jpath} and {mpath} in {res['wall_s'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
