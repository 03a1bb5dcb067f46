"""``crank-slider bench-table``: eps_fe of every method against the row spacing.

The README's bench-data table (:func:`observer.studies.method_table`): one
elastic plant run per operating point (the paper's two cases by default),
every record acquired from it (ideal, realistic, realistic with pressure
phasing and offset, at each row spacing), every method through
``estimate`` on the record alone, the truth read only afterwards. Writes
``method_table.csv`` (one row per point, condition, spacing and method),
``method_table.md`` and ``settings.toml``. About 4 minutes on 2 cores (measured at 323489c).
"""

from __future__ import annotations

from ._common import (
    CliError,
    add_common_options,
    check_interrupted,
    check_option,
    load_params,
    open_output,
    stage,
    write_settings,
)

NAME = "bench-table"
HELP = "the bench-data method table: eps_fe per method, row spacing and bench condition"


def add_arguments(p) -> None:
    from observer.studies import CONDITIONS, ROW_DEGS

    add_common_options(p, rigid=False)
    p.add_argument("--row-deg", default=",".join(f"{r:g}" for r in ROW_DEGS),
                   help="crank degrees per row, comma-separated (%(default)s)")
    p.add_argument("--conditions", default=",".join(CONDITIONS),
                   help="bench conditions, comma-separated (%(default)s)")
    p.add_argument("--methods", default=None, help="methods, comma-separated (all)")
    p.add_argument("--cycles", type=int, default=4,
                   help="engine cycles per plant run, 2-20 (4; eps over the last)")
    p.add_argument("--nominal-factor", type=float, default=0.8,
                   help="nominal model's parameter scale, 0.5-1.5 (0.8: the paper's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bench noise (0)")


def run(args) -> int:
    from dataclasses import replace

    from observer.pipeline import METHODS
    from observer.studies import CONDITIONS, PAPER_POINTS, method_table, table_markdown

    params = load_params(args.params)
    nf = check_option("--nominal-factor", args.nominal_factor)
    try:
        rows = [float(x) for x in args.row_deg.split(",") if x.strip()]
    except ValueError as exc:
        raise CliError(f"--row-deg: not a list of numbers: {args.row_deg!r}") from exc
    if not rows or any(not 0.05 <= r <= 1.0 for r in rows):
        raise CliError(f"--row-deg: each must be in [0.05, 1] deg, got {args.row_deg!r}")
    conds = [c.strip() for c in args.conditions.split(",") if c.strip()]
    bad = [c for c in conds if c not in CONDITIONS]
    if bad or not conds:
        raise CliError(f"--conditions: choose from {', '.join(CONDITIONS)}; got {bad or conds}")
    methods = None
    if args.methods:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        bad = [m for m in methods if m not in METHODS]
        if bad:
            raise CliError(f"--methods: choose from {', '.join(METHODS)}; got {bad}")
    if not 2 <= args.cycles <= 20:
        raise CliError(f"--cycles must be 2-20 engine cycles, got {args.cycles}")
    points = tuple(replace(p, cycles=args.cycles) for p in PAPER_POINTS)
    out = open_output(args)
    with out:
        stage(args, f"{len(points)} plant runs x {len(conds)} conditions x {len(rows)} "
                    "spacings")

        def on_row(r):
            if r["method"] == (methods or list(METHODS))[0]:
                stage(args, f"{r['point']}, {r['condition']}, {r['row_deg']:g} deg")
            check_interrupted()

        df = method_table(params=params, points=points, row_degs=rows, conditions=conds,
                          methods=methods, nominal_factor=nf, seed=args.seed,
                          progress=not args.quiet, on_row=on_row)
        from crank_slider._io import atomic_open, atomic_write_text

        with atomic_open(out.file("method_table.csv"), "w", newline="") as fh:
            df.to_csv(fh, index=False)
        atomic_write_text(out.file("method_table.md"), table_markdown(df))
        write_settings(out.file("settings.toml"), params, NAME,
                       {"row_deg": rows, "conditions": conds,
                        "methods": methods or list(METHODS), "cycles": args.cycles,
                        "nominal_factor": nf, "seed": args.seed,
                        "points": [{"name": p.name, "rpm": p.rpm, "load_N_m": p.load}
                                   for p in points]}, {"success": True, "rows": len(df)})
        folder = out.commit()
    print(f"wrote {folder}/ (method_table.csv, method_table.md, settings.toml)")
    return 0
