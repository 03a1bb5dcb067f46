"""``crank-slider calibrate RECORD.csv --params ENGINE.toml --out DIR``: calibrate an engine file.

Reads an unfired bench record (motored or run-down; the layout of
:mod:`crank_slider.records`), runs :func:`observer.calibrate.calibrate` on
it and the engine file, and writes into ``--out``:

- ``calibration.toml``: the crankshaft inertia (kg m^2), the pressure
  trace's TDC phasing (deg, positive late) and offset (bar), each with its
  standard deviation, the settings that made them and the fit diagnostics;
- ``calibrated.toml``: the engine file with the inertia applied (through the
  flywheel's thickness) and a ``[pressure_correction]`` table, which
  ``crank-slider estimate --params calibrated.toml`` takes: it corrects the
  pressure of the record it estimates from;
- ``settings.toml``: the command's settings and the input engine.
"""

from __future__ import annotations

import math
from pathlib import Path

from ._common import CliError, RunFailed, check_interrupted, open_output, stage, write_settings

NAME = "calibrate"
HELP = ("identify the crank inertia and the pressure phasing / offset from a motored or "
        "run-down record (CSV)")


def add_arguments(p) -> None:
    p.add_argument("record", help="unfired bench record, CSV (t [s], y1 [rad], p_cyl [bar], "
                                  "optional y2, y3, T_load)")
    p.add_argument("--params", required=True, help="engine parameter file to calibrate "
                                                   "(TOML, SI units)")
    p.add_argument("--kind", choices=["auto", "motored", "run-down"], default="auto",
                   help="motored (driven, needs T_load or --load) or run-down (coasting, "
                        "load 0 unless given); auto: run-down if the speed falls > 2 %%")
    p.add_argument("--load", type=float, default=None,
                   help="constant load torque in N m when the record has no T_load column")
    p.add_argument("--tdc-window", type=float, default=120.0,
                   help="half-width of the polytropic fit around firing TDC, 10-170 deg (120)")
    p.add_argument("--band", type=float, nargs=2, default=(6.0, 30.0), metavar=("LO", "HI"),
                   help="pass band of the inertia fit, orders per 720-deg cycle (6 30)")
    p.add_argument("--out", default="calibration", help="output folder (calibration); new "
                                                        "or empty")
    p.add_argument("--force", action="store_true",
                   help="replace an existing output folder of a previous run, whole")
    p.add_argument("--quiet", action="store_true", help="no progress messages")


def run(args) -> int:
    import tomli_w

    from crank_slider._io import atomic_write_text
    from crank_slider.records import BenchRecord
    from observer.calibrate import (
        CalibrationError,
        calibrate,
        read_engine_file,
        write_calibrated,
    )

    pfile = Path(args.params)
    if not pfile.is_file():
        raise CliError(f"--params: no such file: {pfile}")
    params, _ = read_engine_file(pfile)
    load = None
    if args.load is not None:
        from ._common import check_option

        load = check_option("--load", args.load)
    if not (math.isfinite(args.tdc_window) and 10.0 <= args.tdc_window <= 170.0):
        raise CliError(f"--tdc-window = {args.tdc_window:g} is outside the plausible "
                       "10 .. 170 deg")
    src = Path(args.record)
    if not src.is_file():
        raise CliError(f"record: no such file: {src}")
    out = open_output(args)
    with out:
        stage(args, f"reading {src}")
        rec = BenchRecord.from_csv(src)
        stage(args, f"calibrating on {len(rec)} rows (pressure fit, then the inertia; each "
                    "nominal-model build takes ~10 s)")
        try:
            cal = calibrate(rec, params, load=load, kind=args.kind,
                            tdc_window_deg=args.tdc_window, band_orders=tuple(args.band))
        except CalibrationError as exc:
            raise CliError(str(exc)) from exc
        except (ValueError, ArithmeticError) as exc:
            raise RunFailed(f"the calibration failed: {exc}") from exc
        check_interrupted()
        stage(args, "writing the results")
        calibrated = cal.apply(params)
        doc = cal.to_dict()
        doc["engine_file"] = {"input": str(pfile), "output": "calibrated.toml",
                              "flywheel_thickness_m": [params.flywheel_thickness,
                                                       calibrated.flywheel_thickness]}
        atomic_write_text(out.file("calibration.toml"),
                          "# Calibration of an engine file from an unfired record "
                          "(crank-slider calibrate); one standard deviation in stderr_*.\n"
                          "# Units in the key names; uncertainties as in "
                          "observer.calibrate's docstring.\n" + tomli_w.dumps(doc))
        write_calibrated(out.file("calibrated.toml"), calibrated, cal.pressure_correction,
                         header=f"# Calibrated from {src} by crank-slider calibrate.\n")
        write_settings(out.file("settings.toml"), params, NAME,
                       {"record": str(src), "params": str(pfile), **cal.settings},
                       {"success": True})
        folder = out.commit()
    print(f"crank inertia {cal.crankshaft_inertia:.6g} +- {cal.crankshaft_inertia_stderr:.2g} "
          f"kg m^2 ({100 * (cal.crankshaft_inertia / cal.start_inertia - 1):+.2f} % on the "
          f"engine file); pressure phasing {cal.phase_deg:+.4f} +- {cal.phase_stderr_deg:.2g} "
          f"deg, offset {cal.offset_bar:+.4f} +- {cal.offset_stderr_bar:.2g} bar; wrote "
          f"{folder}/")
    return 0
