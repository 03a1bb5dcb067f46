"""``crank-slider sweep SPEC.toml --out DIR``: a sweep on a Dask cluster, resumable.

The spec's schema is in :mod:`observer.sweep`. One task per operating point
(one plant run, every sensor condition, seed, nominal factor and method from
it), computed on a local Dask cluster (``--workers`` processes, one thread
and one BLAS thread each, no dashboard, 127.0.0.1) or on the user's
scheduler (``--scheduler ADDRESS``). Each finished task is stored at once in
``DIR/tasks/``; at the end ``DIR/sweep.parquet``, ``DIR/sweep.csv`` and
``DIR/settings.toml``.

The output folder: a new or empty ``--out`` starts a sweep; an existing sweep
folder (one this command wrote) resumes it - the tasks stored there are not
computed again, whatever spec they came from (a task is keyed by its own
description and the package version), and the table holds this spec's tasks
only. ``--force`` discards a previous crank-slider folder whole (stored tasks
too) and starts afresh. A folder that is not a crank-slider output folder is
refused either way. SIGINT/SIGTERM stop the sweep with status 130/143; the
tasks stored so far stay, and the same command resumes.

A study (a spec with a ``[study]`` table) ends with its report in
``DIR/report/`` (:mod:`observer.study_report`: ``summary.md``, figures of
eps_fe against each condition, the error budget and the ranking); the same
command on a finished folder computes nothing and writes the report again.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from ._common import CliError, stage, write_settings

NAME = "sweep"
HELP = "a resumable sweep (points x conditions x methods) on a Dask cluster: one tidy table"


def add_arguments(p) -> None:
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep spec (schema: observer.sweep)")
    p.add_argument("--out", required=True,
                   help="sweep folder: new or empty starts, an existing sweep folder resumes")
    p.add_argument("--force", action="store_true",
                   help="discard an existing crank-slider folder (stored tasks too) first")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a running Dask scheduler (tcp://host:port); default: a local cluster")
    p.add_argument("--workers", type=int, default=2,
                   help="local cluster worker processes, 1-64 (2); not with --scheduler")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")


def _prepare(out: Path, force: bool) -> bool:
    """Check the folder now; True if it resumes a previous sweep."""
    from crank_slider._io import MARKER_FILE

    if out.exists() and not out.is_dir():
        raise CliError(f"--out: {out} exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        return False
    marker = out / MARKER_FILE
    if not marker.is_file():
        raise CliError(f"--out: {out} is not empty and not a crank-slider output folder; "
                       "choose a new folder")
    if force:
        shutil.rmtree(out)
        return False
    import tomllib

    try:
        cmd = tomllib.loads(marker.read_text("utf-8"))["crank_slider"]["command"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError) as exc:
        raise CliError(f"--out: {marker} is unreadable; use --force to replace {out}") from exc
    if cmd != NAME:
        raise CliError(f"--out: {out} holds a '{cmd}' run, not a sweep; use --force to "
                       "replace it or choose a new folder")
    return True


def run(args) -> int:
    import json

    from crank_slider import EngineParameters
    from crank_slider._io import Interrupted
    from observer.sweep import expand, load_spec, run_sweep, stored_keys, task_key

    from ._common import check_interrupted

    spec = load_spec(args.spec)
    if args.scheduler is None and not 1 <= args.workers <= 64:
        raise CliError(f"--workers must be 1-64 worker processes, got {args.workers}")
    out = Path(args.out)
    resumed = _prepare(out, args.force)
    tasks = expand(spec)
    keys = [task_key(t) for t in tasks]
    have = stored_keys(out) & set(keys)
    params = EngineParameters.from_dict(json.loads(spec.engine), source=spec.engine_name)
    settings = {"spec": str(Path(args.spec).resolve()), "engine": spec.engine_name,
                "scheduler": args.scheduler or f"local cluster, {args.workers} workers",
                "tasks": keys}
    out.mkdir(parents=True, exist_ok=True)
    write_settings(out / "settings.toml", params, NAME, settings,
                   {"success": False, "state": "running"})
    stage(args, f"{'resuming' if resumed else 'starting'} a sweep of {len(tasks)} tasks "
                f"({sum(t.n_points for t in tasks)} rows); {len(have)} stored already")

    try:
        df = run_sweep(spec, out, n_workers=args.workers, scheduler=args.scheduler,
                       progress=not args.quiet, on_task=lambda *_: check_interrupted())
    except Interrupted as exc:
        import signal

        n = len(stored_keys(out) & set(keys))
        print(f"crank-slider sweep: interrupted by {signal.Signals(exc.signum).name}; "
              f"{n} of {len(tasks)} tasks stored in {out}/tasks; the same command resumes",
              file=sys.stderr)
        return 128 + exc.signum
    extra = ""
    if spec.study is not None:
        from observer.study_report import write_report

        stage(args, "writing the study's report")
        write_report(df, spec, out / "report")
        extra = ", report/summary.md and figures"
    write_settings(out / "settings.toml", params, NAME, settings,
                   {"success": True, "rows": len(df)})
    print(f"wrote {out}/ (sweep.parquet, sweep.csv, settings.toml{extra}; {len(df)} rows)")
    return 0
