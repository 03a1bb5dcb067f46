"""What every subcommand of the command line shares.

- :class:`CliError` (bad input, exit 2) and :class:`RunFailed` (the run
  failed physically, exit 3); exit codes in :data:`EXIT_CODES`.
- :data:`OPTION_RANGES` and :func:`check_option`: the plausible range of
  every numeric option, checked before any computation.
- :func:`load_params`: the engine file, or the default engine.
- :func:`open_output`: the ``--out`` folder (:class:`crank_slider._io.OutputFolder`),
  checked before the computation, replaced whole with ``--force``.
- :func:`write_settings` (``settings.toml``: engine parameters and the
  settings used) and :func:`write_csv` (units in the column headers).
- :func:`stage`: one progress line on stderr per stage of a run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from crank_slider._checks import check_in_range
from crank_slider._io import (
    Interrupted,
    OutputFolder,
    atomic_open,
    atomic_savefig,
    atomic_write_text,
)
from crank_slider.errors import ParameterError

__all__ = ["CliError", "RunFailed", "EXIT_CODES", "OPTION_RANGES", "check_option",
           "load_params", "open_output", "write_settings", "write_csv", "csv_header",
           "stage", "add_common_options", "check_interrupted", "atomic_savefig"]

#: Exit status of the command line, by outcome.
EXIT_CODES = {
    "done": 0,
    "unexpected error (with its traceback)": 1,
    "bad input (one line naming the option or field and its range)": 2,
    "the run failed physically (stall, reversal, solver failure, observer divergence, "
    "faulty sensor data; one line with the state)": 3,
    "interrupted by SIGINT (Ctrl-C); nothing written": 130,
    "interrupted by SIGTERM; nothing written": 143,
}


class CliError(ParameterError):
    """Bad input on the command line: one line, exit status 2."""


class RunFailed(Exception):
    """The run failed physically (stall, reversal, divergence): one line, exit status 3."""


#: Plausible range of each numeric option: (low, high, unit, low excluded).
#: Speeds up to 10000 rpm, loads up to 1000 N m either way (a few hundred is
#: what a single cylinder of this size gives or takes), short to long runs.
OPTION_RANGES: dict[str, tuple[float, float, str, bool]] = {
    "--rpm": (50.0, 10000.0, "rpm", False),
    "--load": (-1000.0, 1000.0, "N m", False),
    "simulate --cycles": (0.0, 100.0, "engine cycles of 720 deg", True),
    "observe --cycles": (1.0, 20.0, "engine cycles of 720 deg", False),
    "reproduce --cycles": (1.0, 20.0, "engine cycles of 720 deg", False),
    "--nominal-factor": (0.5, 1.5, "(nominal / engine parameters)", False),
    "--bandwidth": (1.0e3, 1.0e6, "rad/s", False),
    "--revolutions": (0.0, 20.0, "revolutions", True),
    "--magnification": (1.0, 1.0e4, "", False),
}


def check_option(key: str, value: Any) -> float:
    """``value`` if it is inside ``OPTION_RANGES[key]``, else :class:`CliError`."""
    lo, hi, unit, lo_open = OPTION_RANGES[key]
    name = key.split()[-1]
    return check_in_range(name, value, lo, hi, unit, lo_open=lo_open, error=CliError)


def load_params(path: str | None):
    """The engine of ``--params`` (TOML, SI units), or the default engine.

    A ``calibrated.toml`` of ``crank-slider calibrate`` is taken too: its
    ``[pressure_correction]`` table concerns a bench's records, not the
    engine, and is left out here (``estimate`` applies it).
    """
    from crank_slider import EngineParameters
    from observer.calibrate import read_engine_file

    if path is None:
        return EngineParameters.default()
    p = Path(path)
    if not p.is_file():
        raise CliError(f"--params: no such file: {p}")
    return read_engine_file(p)[0]


def add_common_options(p: argparse.ArgumentParser, *, rigid: bool) -> None:
    """--params, --out, --force, --quiet (and --rigid where it applies)."""
    p.add_argument("--params", help="engine parameter file (TOML, SI units)")
    p.add_argument("--out", default="results",
                   help="output folder (default: results); must be new or empty")
    p.add_argument("--force", action="store_true",
                   help="replace an existing output folder of a previous run, whole")
    if rigid:
        p.add_argument("--rigid", dest="elastic", action="store_false",
                       help="use the rigid plant (default: the elastic one)")
    p.add_argument("--quiet", action="store_true", help="no progress messages")


def open_output(args) -> OutputFolder:
    """The ``--out`` folder, checked now (before any computation)."""
    return OutputFolder(args.out, force=args.force, option="--out")


_T0 = [time.monotonic()]


def stage(args, text: str) -> None:
    """One progress line on stderr (``[  12.3 s] text``) unless ``--quiet``."""
    if not getattr(args, "quiet", False):
        print(f"[{time.monotonic() - _T0[0]:7.1f} s] {text}", file=sys.stderr, flush=True)


def check_interrupted() -> None:
    """Raise :class:`Interrupted` if SIGINT or SIGTERM arrived (and was swallowed)."""
    from crank_slider._io import pending_signal

    signum = pending_signal()
    if signum is not None:
        raise Interrupted(signum)


def write_settings(path: Path, params, command: str, settings: dict[str, Any],
                   status: dict[str, Any] | None = None) -> Path:
    """``settings.toml``: the command, its settings, the outcome and the engine parameters.

    Its presence also marks the folder as a crank-slider output folder
    (``--force`` replaces only those).
    """
    import tomli_w

    import crank_slider

    def clean(d):
        return {k: (clean(v) if isinstance(v, dict) else v) for k, v in d.items()
                if v is not None}

    doc = {
        "crank_slider": {"version": crank_slider.__version__, "command": command,
                         "argv": sys.argv[1:] if sys.argv else []},
        "settings": clean(settings),
        "status": clean(status or {}),
        "engine": params.to_dict(),
    }
    text = ("# Written by crank-slider: the settings and engine parameters of this run "
            "(SI units in [engine]).\n# EngineParameters.from_dict(tomllib.load(f)['engine']) "
            "rebuilds the engine.\n" + tomli_w.dumps(doc))
    return atomic_write_text(path, text)


_SUFFIX_UNITS = (("_ddot", "rad/s^2"), ("_dot", "rad/s"))


def csv_header(name: str) -> str:
    """``name [unit]`` for a signal (``theta [rad]``, ``T_f [N m]``, ``solver_iterations [-]``)."""
    from crank_slider.simulate import signal_unit

    base = name
    for suffix in ("_m", "_e", "_twist"):  # measured, estimated, twisted-throw variants
        if base.endswith(suffix) and base != suffix:
            base = base[: -len(suffix)]
    try:
        unit = signal_unit(base)
    except KeyError:
        unit = signal_unit(name) if name != base else ""
    return f"{name} [{unit or '-'}]"


def write_csv(path: Path, t, signals: dict[str, Any]) -> Path:
    """A CSV of the signals, time first, every header with its unit in brackets."""
    import pandas as pd

    df = pd.DataFrame({csv_header(k): v for k, v in signals.items()},
                      index=pd.Index(t, name="t [s]"))
    with atomic_open(path, "w", newline="") as fh:
        df.to_csv(fh)
    return path


def state_line(res) -> str:
    """The last state of a simulation result, for a one-line failure message."""
    s = res.signals
    if len(res.t) == 0:
        return "no samples"
    parts = [f"t = {res.t[-1]:.6g} s"]
    if "theta" in s:
        parts.append(f"theta = {math.degrees(s['theta'][-1]):.1f} deg")
    if "theta_dot" in s:
        parts.append(f"theta_dot = {s['theta_dot'][-1]:.4g} rad/s")
    return ", ".join(parts)
