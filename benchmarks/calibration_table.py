"""eps_fe with a calibrated engine file beside the uncalibrated one: ``docs/calibration_table.md``.

The scenario of issue 11 (calibration): the default engine, elastic plant;
the paper's case 2 (firing, 1432 rpm, 31 N m) recorded on the realistic bench
(1 deg rows on 3600-line quadrature discs, 80 MHz edge timing) with a 0.5 deg
late pressure trace and a 0.1 bar offset; the user's engine file is the
20 %-low description (``EngineParameters().scaled(0.8)``: masses, inertias,
stiffnesses 20 % low) handed to ``estimate`` as ``params`` (nominal factor 1).
The calibration runs on an unfired run-down of the same engine on the same
bench (1432 rpm, no load, 3 cycles, same 0.5 deg / 0.1 bar), starting from
that description. Rows of the table:

- uncalibrated: the 20 %-low file, the recorded pressure;
- pressure corrected only; inertia calibrated only; both (``calibrated.toml``);
- the exact engine with the recorded pressure, and with the calibrated
  pressure correction: what the rest of the description still costs.

eps_fe = RMS(T_fe - T_fa) / RMS(T_fa) over the last complete cycle
(:func:`observer.metrics.compare`; T_fa from the true engine).

Run as ``python benchmarks/calibration_table.py [--cycles 3] [--methods kalman smo]
[--cache DIR] [--out docs/calibration_table.md]``. ``--cache`` keeps the two
plant runs (pickles, ~2 min each to make) for reruns.
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from crank_slider import CrankSlider, EngineParameters  # noqa: E402
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench  # noqa: E402
from observer.calibrate import calibrate  # noqa: E402
from observer.metrics import compare  # noqa: E402
from observer.pipeline import estimate  # noqa: E402

PHASE_DEG, OFFSET_BAR = 0.5, 0.1
RPM, CASE2_LOAD = 1432.0, 31.0


def _sim(cache: Path | None, name: str, params, **kw):
    path = cache / f"{name}.pkl" if cache else None
    if path is not None and path.exists():
        with open(path, "rb") as fh:
            return pickle.load(fh)
    ideal = AcquisitionSettings(rows="edges", row_deg=1.0, clock_hz=None)
    _, _, sim = simulate_bench(params, settings=ideal, **kw)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            pickle.dump(sim, fh)
    return sim


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--methods", nargs="+", default=["kalman", "smo"])
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "calibration_table.md")
    args = ap.parse_args(argv)

    true = EngineParameters()
    described = true.scaled(0.8)
    plant = CrankSlider(true)
    bench = AcquisitionSettings.realistic(1.0, pressure_phase_deg=PHASE_DEG,
                                          pressure_offset_bar=OFFSET_BAR)
    t0 = time.perf_counter()
    fired_sim = _sim(args.cache, f"fired_{args.cycles}", true, rpm=RPM, load=CASE2_LOAD,
                     cycles=args.cycles)
    fired, truth = acquire(fired_sim, bench, gas="default", load=CASE2_LOAD, cycles=args.cycles,
                           plant=plant)
    motored_sim = _sim(args.cache, f"rundown_{args.cycles}", true, rpm=RPM, load=0.0,
                       cycles=args.cycles, gas="motored")
    motored, _ = acquire(motored_sim, bench, gas="motored", load=0.0, cycles=args.cycles,
                         plant=plant)
    print(f"records ready in {time.perf_counter() - t0:.0f} s", file=sys.stderr)

    cal = calibrate(motored, described)
    corr = cal.pressure_correction
    calibrated = cal.apply(described)
    corrected = corr.apply(fired)
    rows = [
        ("uncalibrated (20 %-low file, recorded pressure)", described, fired),
        ("pressure corrected only", described, corrected),
        ("inertia calibrated only", calibrated, fired),
        ("calibrated (calibrated.toml: inertia and pressure)", calibrated, corrected),
        ("exact engine file, recorded pressure", true, fired),
        ("exact engine file, pressure corrected", true, corrected),
    ]
    results = []
    for label, params, rec in rows:
        line = {"case": label}
        for m in args.methods:
            res = estimate(rec, params, method=m, on_divergence="warn")
            line[m] = (compare(res, truth, true)["eps_fe"]
                       if not res.diagnostics["diverged"] else math.nan)
            print(f"{label}: {m} eps_fe {line[m]:.4f}", file=sys.stderr)
        results.append(line)

    i_true, i_start = true.crankshaft_inertia, described.crankshaft_inertia
    md = [
        "# eps_fe with a calibrated engine file (issue 11, calibration)",
        "",
        "Written by `benchmarks/calibration_table.py` (do not edit by hand). Case 2: firing, "
        f"{RPM:g} rpm, {CASE2_LOAD:g} N m, elastic plant of the default engine, {args.cycles} "
        "cycles; realistic bench (1 deg rows, 3600-line quadrature discs, 80 MHz edge "
        f"timing) with the pressure trace {PHASE_DEG} deg late and {OFFSET_BAR} bar "
        "offset. Engine file handed to `estimate`: the 20 %-low description "
        "(`EngineParameters().scaled(0.8)`), nominal factor 1. eps_fe over the last "
        "complete cycle against T_fa of the true engine.",
        "",
        f"Calibration on an unfired run-down ({RPM:g} rpm, no load, {args.cycles} cycles, "
        "same bench) from that file: crank inertia "
        f"{cal.crankshaft_inertia:.5f} +- {cal.crankshaft_inertia_stderr:.5f} kg m^2 "
        f"(true {i_true:.5f}, file {i_start:.5f}: error "
        f"{100 * (cal.crankshaft_inertia / i_true - 1):+.2f} %, file "
        f"{100 * (i_start / i_true - 1):+.1f} %); phasing {cal.phase_deg:+.4f} +- "
        f"{cal.phase_stderr_deg:.2g} deg (applied {PHASE_DEG}); offset "
        f"{cal.offset_bar:+.4f} +- {cal.offset_stderr_bar:.2g} bar (applied {OFFSET_BAR}). "
        "The file's rod and piston are 20 % light too, which the inertia fit takes as "
        "right: part of the inertia error comes from them.",
        "",
        "| engine file and pressure | " + " | ".join(f"eps_fe {m}" for m in args.methods)
        + " |",
        "|---|" + "---:|" * len(args.methods),
    ]
    for line in results:
        md.append(f"| {line['case']} | "
                  + " | ".join(f"{line[m]:.3f}" for m in args.methods) + " |")
    md.append("")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(md))
    print("\n".join(md))
    return {"calibration": cal.to_dict(), "rows": results}


if __name__ == "__main__":
    main()
