"""eps_fe of the P-omega step on the file's, the record's and the "auto" crank inertia.

``estimate(record, params, p_omega_inertia=...)`` (observer.pipeline): "file" runs
P-omega (eq. 30) on the engine file as given, "record" on the file with its
crankshaft inertia replaced by the record's own fit, "auto" on the fit only where
it differs from the file's by more than the threshold of
``observer.pipeline.P_OMEGA_AUTO_REL`` / ``P_OMEGA_AUTO_K``.

The scenario: the default engine's elastic plant (the truth), the paper's two
cases (observer.studies.PAPER_POINTS: 700 rpm / 22 N m and 1432 rpm / 31 N m,
four cycles), recorded as the bench table records them
(observer.studies.condition_settings: "ideal" and "realistic", 1 deg rows, seeds
0 and 1). One plant run per case, every record acquired from it, every engine
file and option run on the same records. Engine files handed to ``estimate``
(nominal factor 1): exact; the crankshaft inertia 2, 3, 5, 10, 20 % low and 2, 3,
10 % high (observer.calibrate.with_crankshaft_inertia: the flywheel's thickness;
2 and 3 %: the zone where "auto" cannot tell a file error from the fit's bias); and
``EngineParameters.default().scaled(0.8)`` (everything 20 % low). eps_fe =
RMS(T_fe - T_fa) / RMS(T_fa) over the last complete cycle, T_fa from the true
engine (observer.metrics.compare). The ideal record has no noise, so its seeds
give the same record (checked) and it is run once.

Run as ``python benchmarks/p_omega_inertia_table.py [--cache DIR] [--methods kalman
lowpass] [--out benchmarks/p_omega_inertia.json]``; one BLAS thread.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import sys
import time
import warnings
from pathlib import Path

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from crank_slider import CrankSlider, EngineParameters  # noqa: E402
from crank_slider.acquisition import acquire, simulate_bench  # noqa: E402
from observer.calibrate import with_crankshaft_inertia  # noqa: E402
from observer.metrics import compare  # noqa: E402
from observer.pipeline import (  # noqa: E402
    P_OMEGA_AUTO_K,
    P_OMEGA_AUTO_REL,
    P_OMEGA_INERTIA,
    EstimationWarning,
    estimate,
)
from observer.studies import PAPER_POINTS, condition_settings  # noqa: E402

ROW_DEG = 1.0
SEEDS = (0, 1)


def engine_files(true: EngineParameters) -> list[tuple[str, EngineParameters]]:
    i = true.crankshaft_inertia
    return [("exact", true),
            ("I -2 %", with_crankshaft_inertia(true, 0.98 * i)),
            ("I -3 %", with_crankshaft_inertia(true, 0.97 * i)),
            ("I -5 %", with_crankshaft_inertia(true, 0.95 * i)),
            ("I -10 %", with_crankshaft_inertia(true, 0.90 * i)),
            ("I -20 %", with_crankshaft_inertia(true, 0.80 * i)),
            ("I +2 %", with_crankshaft_inertia(true, 1.02 * i)),
            ("I +3 %", with_crankshaft_inertia(true, 1.03 * i)),
            ("I +10 %", with_crankshaft_inertia(true, 1.10 * i)),
            ("scaled(0.8)", true.scaled(0.8))]


def _sim(cache: Path | None, pt, params):
    path = cache / f"{pt.name.replace(' ', '')}_{pt.cycles}.pkl" if cache else None
    if path is not None and path.exists():
        with open(path, "rb") as fh:
            return pickle.load(fh)
    _, _, sim = simulate_bench(params, rpm=pt.rpm, load=pt.load, cycles=pt.cycles,
                               settings=condition_settings("ideal", ROW_DEG, 0))
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            pickle.dump(sim, fh)
    return sim


def _records(sim, pt, plant):
    out = []
    ideal = [acquire(sim, condition_settings("ideal", ROW_DEG, s), gas="default", load=pt.load,
                     cycles=pt.cycles, plant=plant) for s in SEEDS]
    same = all(np.array_equal(getattr(ideal[0][0], c), getattr(r[0], c))
               for r in ideal[1:] for c in ("t", "y1", "y2", "y3", "p_cyl"))
    if not same:
        raise RuntimeError("ideal records differ between seeds: run them all")
    out.append(("ideal", "-", *ideal[0]))
    for s in SEEDS:
        rec, truth = acquire(sim, condition_settings("realistic", ROW_DEG, s), gas="default",
                             load=pt.load, cycles=pt.cycles, plant=plant)
        out.append(("realistic", s, rec, truth))
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--methods", nargs="+", default=["kalman", "lowpass"])
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "p_omega_inertia.json")
    args = ap.parse_args(argv)
    true = EngineParameters.default()
    files = engine_files(true)
    rows = []
    w0, c0 = time.perf_counter(), time.process_time()
    for pt in PAPER_POINTS:
        plant = CrankSlider(true)
        sim = _sim(args.cache, pt, true)
        for cond, seed, rec, truth in _records(sim, pt, plant):
            for fname, params in files:
                for m in args.methods:
                    row = {"point": pt.name, "condition": cond, "seed": seed,
                           "engine_file": fname, "method": m,
                           "file_I": params.crankshaft_inertia}
                    for opt in P_OMEGA_INERTIA:
                        with warnings.catch_warnings():
                            warnings.simplefilter("ignore", EstimationWarning)
                            res = estimate(rec, params, method=m, p_omega_inertia=opt,
                                           on_divergence="warn")
                        d = res.diagnostics
                        row[opt] = (math.nan if d["diverged"]
                                    else compare(res, truth, true)["eps_fe"])
                        row[f"{opt}_source"] = d["p_omega_inertia_source"]
                        row[f"{opt}_I"] = d["p_omega_inertia_kg_m2"]
                        if opt != "file":
                            row["fit"] = d.get("p_omega_inertia_fitted_kg_m2")
                            row["stderr"] = d.get("p_omega_inertia_stderr_kg_m2")
                        if opt == "auto":
                            row["threshold"] = d.get("p_omega_inertia_threshold_kg_m2")
                    rows.append(row)
                    print(f"{pt.name} {cond:9s} {seed} {fname:12s} {m:8s} "
                          + " ".join(f"{o} {row[o]:.3f}" for o in P_OMEGA_INERTIA)
                          + f" auto->{row['auto_source']} fit {row['fit']} +- {row['stderr']}",
                          file=sys.stderr, flush=True)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    scan = threshold_scan(rows)
    md = table_markdown(rows, true) + "\n\n" + summary_markdown(rows) + "\n\n" + scan_markdown(
        scan)
    print(md)
    args.out.write_text(json.dumps({"true_crankshaft_inertia": true.crankshaft_inertia,
                                    "auto_rel": P_OMEGA_AUTO_REL, "auto_k": P_OMEGA_AUTO_K,
                                    "wall_s": wall, "cpu_s": cpu, "rows": rows,
                                    "threshold_scan": scan}, indent=1))
    print(f"{len(rows)} rows in {wall:.0f} s wall, {cpu:.0f} s CPU", file=sys.stderr)
    return {"rows": rows, "markdown": md}


def table_markdown(rows, true) -> str:
    out = ["| case | bench | seed | engine file | method | file | record | auto (used) |"
           " fit - true |", "|---|---|---|---|---|---:|---:|---:|---:|"]
    for r in rows:
        fit = r.get("fit")
        dev = f"{100 * (fit / true.crankshaft_inertia - 1):+.2f} %" if fit else "-"
        out.append(f"| {r['point']} | {r['condition']} | {r['seed']} | {r['engine_file']} | "
                   f"{r['method']} | {r['file']:.3f} | {r['record']:.3f} | {r['auto']:.3f} "
                   f"({r['auto_source']}) | {dev} |")
    return "\n".join(out)


def threshold_scan(rows, rels=(0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04),
                   k=P_OMEGA_AUTO_K) -> list[dict]:
    """What "auto" would give with other thresholds REL * file + k * u, from the
    measured "file" and "record" columns (the choice is all "auto" adds): the
    worst and mean eps_fe, and the exact-file rows it would move off the file."""
    out = []
    for rel in rels:
        eps, moved = [], 0
        for r in rows:
            use = abs(r["fit"] - r["file_I"]) > rel * r["file_I"] + k * r["stderr"]
            eps.append(r["record"] if use else r["file"])
            moved += bool(use and r["engine_file"] == "exact")
        out.append({"rel": rel, "k": k, "max_eps": max(eps), "mean_eps": float(np.mean(eps)),
                    "exact_rows_moved": moved})
    best = [min(r["file"], r["record"]) for r in rows]
    out.append({"rel": "oracle", "k": None, "max_eps": max(best),
                "mean_eps": float(np.mean(best)), "exact_rows_moved": 0})
    return out


def scan_markdown(scan) -> str:
    out = ["| auto threshold | worst eps_fe | mean eps_fe | exact-file rows moved to the fit |",
           "|---|---:|---:|---:|"]
    for s in scan:
        name = ("best of file / record per row" if s["rel"] == "oracle"
                else f"{100 * s['rel']:g} % + {s['k']:g} u")
        out.append(f"| {name} | {s['max_eps']:.3f} | {s['mean_eps']:.3f} | "
                   f"{s['exact_rows_moved']} |")
    return "\n".join(out)


def summary_markdown(rows) -> str:
    """eps_fe file / record / auto per engine file (rows), case and method (columns),
    seed 0 (seed 1's largest difference from it in the caption)."""
    keys = [(p, m) for p in dict.fromkeys(r["point"] for r in rows)
            for m in dict.fromkeys(r["method"] for r in rows)]
    diff = 0.0
    by = {(r["point"], r["condition"], r["seed"], r["engine_file"], r["method"]): r
          for r in rows}
    for (p, c, sd, f, m), r in by.items():
        if sd == 1:
            r0 = by[(p, c, 0, f, m)]
            diff = max(diff, *(abs(r[o] - r0[o]) for o in P_OMEGA_INERTIA))
    out = [f"eps_fe file / record / auto; realistic rows seed 0 (seed 1 within {diff:.3f})",
           "", "| engine file | bench | " + " | ".join(f"{p}, {m}" for p, m in keys) + " |",
           "|---|---|" + "---|" * len(keys)]
    for c in dict.fromkeys(r["condition"] for r in rows):
        for f in dict.fromkeys(r["engine_file"] for r in rows):
            cells = []
            for p, m in keys:
                r = by.get((p, c, "-" if c == "ideal" else 0, f, m))
                cells.append(" / ".join(f"{r[o]:.3f}" for o in P_OMEGA_INERTIA)
                             + ("" if r["auto_source"] == "record" else " (f)"))
            out.append(f"| {f} | {c} | " + " | ".join(cells) + " |")
    return "\n".join(out)


if __name__ == "__main__":
    main()
