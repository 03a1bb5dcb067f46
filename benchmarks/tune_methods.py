"""Tune every method's knobs with observer.tuning and report the chosen settings.

Records: the elastic plant of the default engine held by the dynamometer
(crank_slider.load.Dynamometer, feed-forward near the load each speed
needs), realistic bench settings (3600 lines, 80 MHz edges, 1 deg rows).
Training: 1000 rpm (seed 1) and 1432 rpm (seeds 1, 2); held out: 1432 rpm
(seed 3: another seed) and 2200 rpm (seed 3: another speed and load). One
plant run per speed; the conditions are acquired from it.

    python benchmarks/tune_methods.py [--cache DIR] [--out benchmarks/tuning.json]

``--cache DIR`` keeps the plant runs (pickles) between invocations. Prints
the markdown table and writes the JSON (settings, per-case eps_fe).
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from crank_slider import CrankSlider, EngineParameters  # noqa: E402
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench  # noqa: E402
from crank_slider.load import Dynamometer  # noqa: E402
from observer.tuning import TuningCase, format_table, tuning_table  # noqa: E402

RPM = math.pi / 30
LEAD = math.radians(5.0)  # simulate_bench's default lead
# (rpm, feed-forward N m, cycles): near what the default engine needs there
RUNS = {1000: (18.0, 3), 1432: (16.5, 4), 2200: (14.0, 3)}
TRAIN = [(1000, 1), (1432, 1), (1432, 2)]
HELD_OUT = [(1432, 3), (2200, 3)]
METHODS = ["raw", "modal", "lowpass", "taraza", "kalman", "smo"]


def _run(params, rpm, cache: Path | None):
    t0_load, cycles = RUNS[rpm]
    dyno = Dynamometer(rpm * RPM, t0_load)
    f = cache / f"el_{rpm}.pkl" if cache else None
    if f is not None and f.is_file():
        sim, started = pickle.loads(f.read_bytes())
        return sim, started, cycles
    _, _, sim = simulate_bench(params, rpm=rpm, load=dyno, cycles=cycles,
                               settings=AcquisitionSettings.ideal(1.0))
    started = dyno.started(0.0, -LEAD)
    if f is not None:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(pickle.dumps((sim, started)))
    return sim, started, cycles


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("tuning.json"))
    ap.add_argument("--methods", nargs="*", default=METHODS)
    args = ap.parse_args(argv)
    params = EngineParameters.default()
    plant = CrankSlider(params)
    sims = {rpm: _run(params, rpm, args.cache) for rpm in RUNS}

    def case(rpm, seed):
        sim, load, cycles = sims[rpm]
        rec, truth = acquire(sim, AcquisitionSettings.realistic(1.0, seed=seed), gas="default",
                             load=load, cycles=cycles, plant=plant)
        return TuningCase(rec, truth, f"{rpm} rpm, seed {seed}")

    train = [case(*c) for c in TRAIN]
    held = [case(*c) for c in HELD_OUT]
    t0 = time.perf_counter()
    rows = tuning_table(args.methods, train, held, params)
    print(format_table(rows))
    out = {"train": [c.label for c in train], "held_out": [c.label for c in held],
           "condition": "realistic 1 deg (3600 lines, 80 MHz), exact engine description",
           "rows": rows, "wall_s": time.perf_counter() - t0}
    args.out.write_text(json.dumps(out, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
