"""``crank-slider reproduce``: both of the paper's cases, figures, table, report."""

from __future__ import annotations

from ._common import (
    add_common_options,
    check_interrupted,
    check_option,
    load_params,
    open_output,
    stage,
    write_csv,
    write_settings,
)
from .observe import check_record, check_result, observe_case, simulate_record
from .view import animation

NAME = "reproduce"
HELP = "run the paper's two cases and write the results"


def add_arguments(p) -> None:
    add_common_options(p, rigid=False)  # the paper's cases run the elastic plant
    p.add_argument("--cycles", type=float, default=4.0, help="engine cycles per case, 1-20 (4)")
    p.add_argument("--no-animation", action="store_true", help="skip the 3D animation")


def run(args) -> int:
    from observer.cases import CASES
    from observer.report import table_markdown, write_report

    params = load_params(args.params)
    cycles = check_option("reproduce --cycles", args.cycles)
    out = open_output(args)
    with out:
        results, exact, operating = {}, {}, {}
        for case in (1, 2):
            stage(args, f"case {case}: simulating the elastic plant, {cycles:g} cycle(s)")
            record = simulate_record(case, params=params, cycles=cycles,
                                     progress=not args.quiet)
            check_interrupted()
            stage(args, f"case {case}: observers and P-omega (20 %-low, exact, "
                        "linearised at the initial speed)")
            check_record(record, quiet=args.quiet)
            results[case] = observe_case(case, record)
            check_result(record, results[case], quiet=args.quiet)
            exact[case] = observe_case(case, record, nominal_factor=1.0)
            # kbar placed on the nominal model linearised at the case's initial
            # speed instead of x_r = 0 (the option; both reported)
            operating[case] = observe_case(case, record,
                                           linearize_at=CASES[case]["theta_dot0"])
            check_interrupted()
            write_csv(out.file(f"case{case}.csv"), results[case].t, results[case].signals)
        variants = {"T_fe (kbar linearised at the initial speed)": operating}
        anim = None
        if not args.no_animation:
            stage(args, "3D animation of case 1 (elastic deflection x200)")
            anim = animation(params, out.file("animation_case1.html"), magnification=200.0,
                             revolutions=1.0, rpm=700.0, elastic=True).name
            check_interrupted()
        stage(args, "writing the report")
        write_report(results, out.staging, area=params.piston_area, exact_nominal=exact,
                     animation=anim, variants=variants)
        write_settings(out.file("settings.toml"), params, NAME,
                       {"cycles": cycles, "animation": not args.no_animation,
                        "plant": "elastic"}, {"success": True, "message": "completed"})
        check_interrupted()
        folder = out.commit()
    print(table_markdown(results, exact, variants))
    print(f"wrote {folder}/ (report.html, table.md, figures, case CSV files, settings.toml)")
    return 0
