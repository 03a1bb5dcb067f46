"""The ``crank-slider`` command line.

It composes both packages, so it lives on the observer side (``crank_slider``
never imports ``observer``). Options are in engineering units (rpm, degrees,
bar, N m), each checked against a plausible range before any computation;
results go to a new folder (``--out``; ``--force`` replaces a previous run's
folder whole) as CSV data with units in the headers, figures, and a
``settings.toml`` with the engine parameters and the settings used.

Exit status: 0 done; 1 an unexpected error (with its traceback); 2 bad input
(one line naming the option or field and its range); 3 the run failed
physically (stall, reversal, solver failure, observer divergence or faulty
sensor data: one line with the state); 130 / 143 interrupted by SIGINT /
SIGTERM (nothing is written).

Each subcommand is a module of :mod:`observer.commands` registered in
:data:`SUBCOMMANDS` (one line each).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys

__all__ = ["main", "build_parser", "SUBCOMMANDS"]

#: Subcommand modules, in the order of ``--help``. A module has NAME, HELP,
#: add_arguments(parser) and run(args) -> int.
SUBCOMMANDS = [
    "observer.commands.simulate",
    "observer.commands.observe",
    "observer.commands.reproduce",
    "observer.commands.view",
    "observer.commands.bench_data",
    "observer.commands.estimate",
    "observer.commands.calibrate",
    "observer.commands.bench_table",
    "observer.commands.sweep",
]

_EPILOG = """exit status:
  0        done
  1        an unexpected error, with its traceback (a bug)
  2        bad input: one line naming the option or field and its range
  3        the run failed physically (solver failure, stall, reversal, observer
           divergence, faulty sensor data): one line with the state
  130/143  interrupted by SIGINT/SIGTERM: nothing written"""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2), as every other bad input."""

    def error(self, message):  # noqa: D401 - argparse's API
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    raw = argparse.RawDescriptionHelpFormatter
    ap = _Parser(prog="crank-slider", description=__doc__.splitlines()[0], epilog=_EPILOG,
                 formatter_class=raw)
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMANDS:
        mod = importlib.import_module(name)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP, epilog=_EPILOG,
                           formatter_class=raw)
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return ap


def main(argv: list[str] | None = None) -> int:
    from crank_slider._io import Interrupted, termination_as_interrupt
    from crank_slider.errors import ParameterError
    from crank_slider.simulate import SimulationError
    from observer.commands._common import RunFailed

    parser = build_parser()
    args = parser.parse_args(argv)
    prefix = f"crank-slider {args.command}"
    try:
        with termination_as_interrupt((signal.SIGINT, signal.SIGTERM)):
            return args.func(args)
    except Interrupted as exc:
        print(f"{prefix}: interrupted by {signal.Signals(exc.signum).name}; nothing written "
              f"to {args.out}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print(f"{prefix}: interrupted; nothing written to {args.out}", file=sys.stderr)
        return 128 + signal.SIGINT
    except (ParameterError, SimulationError) as exc:
        # the toolkit's own input errors (CliError and OutputError are ParameterErrors);
        # anything else is a bug and keeps its traceback (exit status 1)
        print(f"{prefix}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except RunFailed as exc:
        print(f"{prefix}: failed: {_one_line(exc)}", file=sys.stderr)
        return 3


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def __getattr__(name: str):
    """Names of the single-module command line, kept for scripts that used them."""
    old = {"CliError": ("observer.commands._common", "CliError"),
           "cmd_simulate": ("observer.commands.simulate", "run"),
           "cmd_observe": ("observer.commands.observe", "run"),
           "cmd_reproduce": ("observer.commands.reproduce", "run"),
           "cmd_view": ("observer.commands.view", "run")}
    if name in old:
        module, attr = old[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
