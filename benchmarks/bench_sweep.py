"""Throughput of ``observer.sweep`` on a local Dask cluster, and the engine's overhead.

The sweep: ``--tasks`` rigid-plant operating points (700 rpm upward in 100
rpm steps, 20 N m, ``--cycles`` engine cycles), each with two sensor
conditions (ideal and realistic edges at 1 deg per row), one seed, one
nominal factor, the ``raw`` and ``modal`` methods: 4 table rows ("points":
one per point and method) per task. Timed, best of ``--repeat`` runs, each
into a new folder (so nothing is resumed):

- ``serial``: :func:`observer.sweep.run_task` over the tasks in this
  process, no Dask (the baseline);
- ``dask, N workers``: :func:`observer.sweep.run_sweep` on a LocalCluster of
  N = 1 and 2 processes (one thread, one BLAS thread each), already started
  and warmed up (every worker has run one task: imports, engine tables,
  kernels); the cluster's start-up time is reported apart.

Throughput in points (rows) per minute and tasks per minute; the ratio to
the serial baseline of the same process. The per-task overhead of the
engine: the round trip of a no-op task (:func:`observer.sweep.noop_task`)
submitted and awaited one at a time, with a small payload and with a
sweep task description as payload (median of ``--roundtrips``).

Run as ``python benchmarks/bench_sweep.py [--tasks N] [--cycles N] [--repeat N]
[--json FILE]``. On 2 shared cores, the 2-worker ratio is bounded by the
other users' load (``loadavg`` is reported).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from observer import sweep  # noqa: E402


def make_spec(n_tasks: int, cycles: int) -> sweep.SweepSpec:
    points = [{"rpm": 700.0 + 100.0 * k, "load": 20.0, "cycles": cycles, "plant": "rigid"}
              for k in range(n_tasks)]
    return sweep.parse_spec({
        "methods": ["raw", "modal"],
        "points": points,
        "conditions": [{"name": "ideal", "base": "ideal", "row_deg": 1.0},
                       {"name": "realistic", "base": "realistic", "row_deg": 1.0}],
    })


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=6)
    ap.add_argument("--cycles", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--roundtrips", type=int, default=50)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    spec = make_spec(args.tasks, args.cycles)
    tasks = sweep.expand(spec)
    rows = sum(t.n_points for t in tasks)
    out = {"tasks": len(tasks), "rows": rows, "cycles": args.cycles,
           "loadavg_start": list(os.getloadavg())}

    sweep.run_task(tasks[0])  # warm-up: the engine's tables and kernels in this process
    serial = _best(lambda: [sweep.run_task(t) for t in tasks], args.repeat)
    out["serial_s"] = serial

    for n in (1, 2):
        t0 = time.perf_counter()
        client = sweep.make_client(n)
        try:
            client.wait_for_workers(n)
            start = time.perf_counter() - t0
            # warm every worker: one task each (imports, tables, kernels)
            warm = [client.submit(sweep.run_task, tasks[k % len(tasks)], pure=False,
                                  workers=[w]) for k, w in enumerate(client.scheduler_info()
                                                                      ["workers"])]
            client.gather(warm)

            def once(client=client):
                with tempfile.TemporaryDirectory() as d:
                    sweep.run_sweep(spec, d, client=client, progress=False)

            wall = _best(once, args.repeat)
            small = []
            big = []
            for i in range(args.roundtrips):
                t1 = time.perf_counter()
                client.submit(sweep.noop_task, i, pure=False).result()
                small.append(time.perf_counter() - t1)
                t1 = time.perf_counter()
                client.submit(sweep.noop_task, tasks[i % len(tasks)], pure=False).result()
                big.append(time.perf_counter() - t1)
        finally:
            sweep._close(client)
        out[f"dask_{n}"] = {
            "startup_s": start, "wall_s": wall,
            "points_per_min": 60.0 * rows / wall, "tasks_per_min": 60.0 * len(tasks) / wall,
            "ratio_to_serial": serial / wall,
            "noop_roundtrip_ms": 1e3 * statistics.median(small),
            "task_payload_roundtrip_ms": 1e3 * statistics.median(big)}
    out["serial_points_per_min"] = 60.0 * rows / serial
    out["loadavg_end"] = list(os.getloadavg())

    print(f"{len(tasks)} tasks x {rows // len(tasks)} rows (rigid, {args.cycles} cycle(s)); "
          f"best of {args.repeat}")
    print(f"  serial (no Dask)   {serial:7.2f} s  {out['serial_points_per_min']:7.1f} points/min")
    for n in (1, 2):
        r = out[f"dask_{n}"]
        print(f"  dask, {n} worker(s)  {r['wall_s']:7.2f} s  {r['points_per_min']:7.1f} "
              f"points/min  x{r['ratio_to_serial']:.2f} of serial;  start-up "
              f"{r['startup_s']:.1f} s; no-op round trip {r['noop_roundtrip_ms']:.1f} ms "
              f"({r['task_payload_roundtrip_ms']:.1f} ms with a task as payload)")
    print(f"  loadavg {out['loadavg_start']} -> {out['loadavg_end']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
