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
    from observer.cases import PlantRunFailed, simulate_case_plant

    try:
        return simulate_case_plant(case, params=params, cycles=cycles, progress=progress)
    except PlantRunFailed as exc:
        check_interrupted()  # the simulation stopped because of SIGINT / SIGTERM
        raise RunFailed(f"case {case}: {exc}") from None


def _refuse_or_warn(report, case, quiet, what):
    if not quiet:
        for f in report.warnings:
            print(f"crank-slider: warning: case {case}: {f}", file=sys.stderr)
    if report.errors:
        first = report.errors[0]
        more = len(report.errors) - 1
        raise RunFailed(f"case {case}: {what} health check failed: {first}"
                        + (f" (and {more} more)" if more else ""))
    return report


def check_record(record, *, quiet: bool = False):
    """Check a record's encoders (before the observer sees them); warn, or refuse (exit 3)."""
    from observer.health import HealthReport, check_channels

    report = HealthReport().extend(check_channels(record.t, record.y[:, :2],
                                                  names=("y1", "y2")))
    return _refuse_or_warn(report, record.case, quiet, "sensor data")


def observe_case(case, record, **options):
    """``run_case`` on a record; an observer that diverges is :class:`RunFailed` (exit 3)."""
    from observer.cases import ObserverDiverged, run_case

    try:
        return run_case(case, record=record, **options)
    except ObserverDiverged as exc:
        raise RunFailed(f"case {case}: the observer diverged: {exc}") from None


def check_result(record, result, *, quiet: bool = False):
    """Check the observer's innovations after the start-up; warn, or refuse (exit 3)."""
    from observer.health import HealthReport, check_innovations

    s = result.signals
    report = HealthReport().extend(check_innovations(result.t, s["theta_m"], s["theta_e"]))
    return _refuse_or_warn(report, record.case, quiet, "observer")


def health_check(record, result, *, quiet: bool = False):
    """Both checks (:func:`check_record`, :func:`check_result`); returns the HealthReport."""
    report = check_record(record, quiet=quiet)
    return report.extend(check_result(record, result, quiet=quiet).findings)


def run(args) -> int:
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
        health = check_record(record, quiet=args.quiet)
        stage(args, f"case {args.case}: observer and P-omega")
        res = observe_case(args.case, record, nominal_factor=factor, **gain_options)
        check_interrupted()
        health.extend(check_result(record, res, quiet=args.quiet).findings)
        stage(args, "writing the report")
        write_csv(out.file(f"case{args.case}.csv"), res.t, res.signals)
        write_report({args.case: res}, out.staging, area=params.piston_area)
        write_settings(out.file("settings.toml"), params, NAME,
                       {"case": args.case, "cycles": cycles, "nominal_factor": factor,
                        "bandwidth_rad_s": args.bandwidth, "plant": "elastic"},
                       {"success": True, "message": "completed",
                        "health_warnings": [str(f) for f in health.warnings]})
        check_interrupted()
        folder = out.commit()
    print(table_markdown({args.case: res}))
    print(f"wrote {folder}/")
    return 0
