"""Subcommands of the ``crank-slider`` command line, one module each.

A subcommand module has ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``; it is registered by adding its module name to
``observer.cli.SUBCOMMANDS`` (one line). Shared pieces (option ranges,
the output folder, settings.toml, CSV with units, exit codes) are in
:mod:`observer.commands._common`.
"""
