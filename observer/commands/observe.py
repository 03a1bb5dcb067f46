"""``crank-slider observe``: one of the paper's cases - plant, observer, P-omega, report."""

from __future__ import annotations

import sys

from ._common import (
    CliError,
    RunFailed,
    add_common_options,
    check_interrupted,
    check_option,
    load_params,
    open_output,
    stage,
    write_csv,
    write_settings,
)

NAME = "observe"
HELP = "one of the paper's cases: plant, observer, P-omega"


def add_arguments(p) -> None:
    add_common_options(p, rigid=False)  # the paper's cases run the elastic plant
    p.add_argument("--case", type=int, default=1, help="1 (700 rpm) or 2 (1432 rpm)")
    p.add_argument("--cycles", type=float, default=4.0, help="engine cycles, 1-20 (4)")
    p.add_argument("--nominal-factor", type=float, default=0.8,
                   help="nominal model parameters / engine parameters, 0.5-1.5 "
                        "(0.8: 20 %% low)")
    p.add_argument("--bandwidth", type=float, default=None,
                   help="observer's Luenberger bandwidth in rad/s, 1e3-1e6 "
                        "(default: observer.design_gains', 2e4)")


def simulate_record(case, *, params, cycles, progress):
    """The plant's run of a case; a failed simulation is :class:`RunFailed` (exit 3)."""
    from observer.cases import simulate_case_plant

    try:
        return simulate_case_plant(case, params=params, cycles=cycles, progress=progress)
    except RuntimeError as exc:  # simulate_case_plant's report of sim.success False
        check_interrupted()  # the simulation stopped because of SIGINT / SIGTERM
        if str(exc).startswith("plant simulation failed"):
            raise RunFailed(f"case {case}: {exc}") from None
        raise


def health_check(record, result, *, quiet: bool = False):
    """Check the record's encoders and the observer's innovations; warn, or refuse (exit 3).

    Returns the :class:`observer.health.HealthReport`.
    """
    from observer.health import HealthReport, check_channels, check_innovations

    s = result.signals
    report = HealthReport()
    report.extend(check_channels(record.t, record.y[:, :2], names=("y1", "y2")))
    report.extend(check_innovations(result.t, s["theta_m"], s["theta_e"]))
    if not quiet:
        for f in report.warnings:
            print(f"crank-slider: warning: case {record.case}: {f}", file=sys.stderr)
    if report.errors:
        first = report.errors[0]
        raise RunFailed(f"case {record.case}: observer health check failed: {first}"
                        + (f" (and {len(report.errors) - 1} more)"
                           if len(report.errors) > 1 else ""))
    return report


def run(args) -> int:
    from observer.cases import run_case
    from observer.report import table_markdown, write_report

    params = load_params(args.params)
    if args.case not in (1, 2):
        raise CliError(f"--case must be 1 or 2, got {args.case}")
    cycles = check_option("observe --cycles", args.cycles)
    factor = check_option("--nominal-factor", args.nominal_factor)
    gain_options = {}
    if args.bandwidth is not None:
        gain_options["bandwidth"] = check_option("--bandwidth", args.bandwidth)
    out = open_output(args)
    with out:
        stage(args, f"case {args.case}: simulating the elastic plant, {cycles:g} cycle(s)")
        record = simulate_record(args.case, params=params, cycles=cycles,
                                 progress=not args.quiet)
        check_interrupted()
        stage(args, f"case {args.case}: observer and P-omega")
        res = run_case(args.case, record=record, nominal_factor=factor, **gain_options)
        check_interrupted()
        health_check(record, res, quiet=args.quiet)
        stage(args, "writing the report")
        write_csv(out.file(f"case{args.case}.csv"), res.t, res.signals)
        write_report({args.case: res}, out.staging, area=params.piston_area)
        write_settings(out.file("settings.toml"), params, NAME,
                       {"case": args.case, "cycles": cycles, "nominal_factor": factor,
                        "bandwidth_rad_s": args.bandwidth, "plant": "elastic"},
                       {"success": True, "message": "completed"})
        check_interrupted()
        folder = out.commit()
    print(table_markdown({args.case: res}))
    print(f"wrote {folder}/")
    return 0
