"""``crank-slider bench-data``: what a test bench would record, from the elastic plant.

Writes ``bench.csv`` (the measured columns only: the layout of
:mod:`crank_slider.records`), ``truth.csv`` (the plant's rigid motion, its
friction torque and the true pressure and load on the same rows) and
``settings.toml`` (every acquisition setting, the run, the engine).
"""

from __future__ import annotations

import math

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

NAME = "bench-data"
HELP = "record a simulated engine as a test bench would (bench.csv, truth.csv)"


def add_arguments(p) -> None:
    add_common_options(p, rigid=True)
    p.add_argument("--rpm", type=float, default=1432.4,
                   help="initial speed in rpm, 50-10000 (1432.4: the paper's case 2)")
    p.add_argument("--load", type=float, default=31.0,
                   help="constant load torque in N m, -1000-1000, positive resists (31)")
    p.add_argument("--cycles", type=int, default=4,
                   help="complete engine cycles of 720 deg recorded, 1-100 (4)")
    p.add_argument("--bench", choices=("realistic", "ideal"), default="realistic",
                   help="preset: realistic (3600-line discs in quadrature at both ends, "
                        "80 MHz edge clock, twist noise 1e-7 rad) or ideal (exact edge "
                        "times, no noise); the options below override it")
    p.add_argument("--rows", choices=("edges", "time"), default=None,
                   help="rows on encoder edges (default) or uniform in time")
    p.add_argument("--row-deg", type=float, default=1.0,
                   help="crank degrees per row, 0.05-1 (1); on edges a multiple of the "
                        "edge spacing")
    p.add_argument("--lines", type=int, default=None, help="lines per revolution (3600)")
    p.add_argument("--no-quadrature", action="store_true",
                   help="one edge per line instead of four")
    p.add_argument("--clock", type=float, default=None,
                   help="edge counter clock in MHz (80; 0: exact edge times)")
    p.add_argument("--angle-noise", type=float, default=None,
                   help="white noise on the encoder angles, rad RMS (0)")
    p.add_argument("--twist-noise", type=float, default=None,
                   help="white noise on the twist y3, rad RMS (1e-7 realistic, 0 ideal)")
    p.add_argument("--graduation-error", type=float, default=None,
                   help="repeatable line-position error of the discs, rad RMS (0)")
    p.add_argument("--phase", type=float, default=None,
                   help="TDC phasing error of the pressure trace, crank deg; positive: "
                        "the recorded trace is late (0)")
    p.add_argument("--offset", type=float, default=None,
                   help="offset added to the recorded pressure, bar (0)")
    p.add_argument("--pressure-noise", type=float, default=None,
                   help="white noise on the pressure, bar RMS (0)")
    p.add_argument("--load-ripple", type=float, default=None,
                   help="load ripple amplitude in N m at once per crank revolution (0)")
    p.add_argument("--channels", default="y2,y3,T_load",
                   help="optional columns recorded, comma-separated from y2, y3, T_load "
                        "(all; '' for y1 and p_cyl only)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random effect (0)")
    p.add_argument("--gas", choices=("default", "motored"), default="default",
                   help="cylinder pressure: the firing diesel (default) or motored (unfired: "
                        "a record for crank-slider calibrate, with --load 0 a run-down)")


def _settings(args):
    from crank_slider.acquisition import AcquisitionSettings

    base = (AcquisitionSettings.realistic(args.row_deg) if args.bench == "realistic"
            else AcquisitionSettings.ideal(args.row_deg))
    changes = {}
    names = {"rows": "rows", "lines": "lines", "angle_noise": "angle_noise_rad",
             "twist_noise": "twist_noise_rad", "graduation_error": "graduation_error_rad",
             "phase": "pressure_phase_deg", "offset": "pressure_offset_bar",
             "pressure_noise": "pressure_noise_bar", "load_ripple": "load_ripple"}
    for opt, field in names.items():
        v = getattr(args, opt)
        if v is not None:
            changes[field] = v
    if args.clock is not None:
        if args.clock < 0:
            raise CliError(f"--clock must be >= 0 MHz (0: exact edge times), got {args.clock}")
        changes["clock_hz"] = None if args.clock == 0 else args.clock * 1e6
    if args.no_quadrature:
        changes["quadrature"] = False
    known = {"y2": "y2", "y3": "y3", "T_load": "t_load", "t_load": "t_load"}
    chans = [c.strip() for c in args.channels.split(",") if c.strip()]
    bad = [c for c in chans if c not in known]
    if bad:
        raise CliError(f"--channels: unknown {', '.join(bad)}; choose from y2, y3, T_load")
    changes["channels"] = tuple(dict.fromkeys(known[c] for c in chans))
    changes["seed"] = args.seed
    from dataclasses import replace

    try:
        return replace(base, **changes)
    except (TypeError, ValueError) as exc:
        raise CliError(str(exc)) from exc


def run(args) -> int:
    from crank_slider import CrankSlider
    from crank_slider.acquisition import bench_settings, simulate_bench

    params = load_params(args.params)
    rpm = check_option("--rpm", args.rpm)
    load = check_option("--load", args.load)
    if not 1 <= args.cycles <= 100:
        raise CliError(f"--cycles must be 1-100 engine cycles of 720 deg, got {args.cycles}")
    settings = _settings(args)
    out = open_output(args)
    with out:
        kind = "elastic" if args.elastic else "rigid"
        stage(args, f"simulating the {kind} plant: {args.cycles} engine cycle(s) from "
                    f"{rpm:g} rpm, load {load:g} N m")
        plant = CrankSlider(params, elastic=args.elastic)
        rec, truth, sim = simulate_bench(params, rpm=rpm, load=load, cycles=args.cycles,
                                         settings=settings, plant=plant, gas=args.gas,
                                         progress=not args.quiet)
        check_interrupted()
        stage(args, f"writing {len(rec)} rows")
        rec.to_csv(out.file("bench.csv"))
        truth.to_csv(out.file("truth.csv"))
        st = bench_settings(params, settings, rpm=rpm, load=load, cycles=args.cycles,
                            gas=args.gas, plant=kind)
        write_settings(out.file("settings.toml"), params, NAME,
                       {"run": st["run"], "acquisition": st["acquisition"]},
                       {"success": True, "rows": len(rec)})
        check_interrupted()
        folder = out.commit()
    rpm_mean = rec.mean_speed * 30 / math.pi
    print(f"wrote {folder}/ (bench.csv: {len(rec)} rows, {rpm_mean:.0f} rpm mean; truth.csv; "
          "settings.toml)")
    return 0
