"""Why a 1-worker Dask sweep is slower than serial: the task's own time on the worker.

``bench_sweep.py`` measured 1 and 2 local workers at 0.6-0.7 of the serial
throughput. This splits the difference: the same rigid-plant tasks (as
``bench_sweep.make_spec``) are timed

- ``serial``: :func:`observer.sweep.run_task` in this process;
- ``worker``: on a warmed 1-worker LocalCluster, *inside* the worker (wall and
  CPU time of the call itself, :func:`timed_task`) and at the client (submit to
  result), with Dask's statistical profiler on (its default: a stack sample of
  the worker thread every 10 ms) and off (``distributed.worker.profile.enabled``).

If the in-worker time matches serial, the loss is the engine's round trip; if
it is larger, the task itself runs slower on the worker (the profiler's
samples, the event loop's thread taking the GIL, another process on the
core). Best of ``--repeat`` per task, summed over the tasks; the load average
is reported (2 shared cores).

Run as ``python benchmarks/bench_sweep_worker.py [--tasks N] [--repeat N] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
for _p in (str(HERE.parent), str(HERE)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from bench_sweep import make_spec  # noqa: E402

from observer import sweep  # noqa: E402


def timed_task(task):
    """Run one sweep task; return (wall s, CPU s of this process) of the call."""
    t0, c0 = time.perf_counter(), time.process_time()
    sweep.run_task(task)
    return time.perf_counter() - t0, time.process_time() - c0


def _best_sum(fn, tasks, repeat):
    """Sum over tasks of the best of ``repeat`` of ``fn(task) -> (wall, cpu, client)``."""
    tot = [0.0, 0.0, 0.0]
    for t in tasks:
        runs = [fn(t) for _ in range(repeat)]
        best = min(runs, key=lambda r: r[0])
        tot = [a + b for a, b in zip(tot, best, strict=True)]
    return tot


def main(argv=None) -> dict:
    import dask
    import distributed  # noqa: F401 - loads its config defaults before config.set

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    tasks = sweep.expand(make_spec(args.tasks, 1))
    out = {"tasks": len(tasks), "loadavg_start": list(os.getloadavg())}

    timed_task(tasks[0])  # warm-up: tables and kernels in this process

    def serial(t):
        t0 = time.perf_counter()
        w, c = timed_task(t)
        return w, c, time.perf_counter() - t0

    out["serial"] = dict(zip(("wall_s", "cpu_s", "client_s"),
                             _best_sum(serial, tasks, args.repeat), strict=True))
    for profile in (True, False):
        with dask.config.set({"distributed.worker.profile.enabled": profile}):
            client = sweep.make_client(1)
            try:
                client.wait_for_workers(1)
                client.submit(timed_task, tasks[0], pure=False).result()  # warm

                def on_worker(t, client=client):
                    t0 = time.perf_counter()
                    w, c = client.submit(timed_task, t, pure=False).result()
                    return w, c, time.perf_counter() - t0

                r = _best_sum(on_worker, tasks, args.repeat)
            finally:
                sweep._close(client)
        out[f"worker_profile_{'on' if profile else 'off'}"] = dict(
            zip(("wall_s", "cpu_s", "client_s"), r, strict=True))
    out["loadavg_end"] = list(os.getloadavg())
    s = out["serial"]
    print(f"{len(tasks)} rigid 1-cycle tasks, best of {args.repeat} each, summed")
    print(f"  {'':22s} {'in-task wall':>12s} {'in-task CPU':>12s} {'at client':>10s}")
    for k in ("serial", "worker_profile_on", "worker_profile_off"):
        r = out[k]
        print(f"  {k:22s} {r['wall_s']:10.2f} s {r['cpu_s']:10.2f} s {r['client_s']:8.2f} s"
              f"   x{s['client_s'] / r['client_s']:.2f} of serial")
    print(f"  loadavg {out['loadavg_start']} -> {out['loadavg_end']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
