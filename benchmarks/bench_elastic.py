"""Elastic plant: real-time factor, accuracy of the low modes, cost against lumping.

* Real-time factor at 1432 rpm (150 rad/s), default settings (the plant's
  default integrator and start, default outputs), firing gas, friction, load
  31 N m, one engine cycle from theta0 = 0: simulated time / wall time of the
  ``simulate`` call. (``bench_realtime.py`` measures issue 12's definition:
  no load, best of three, against the configuration before issue 12.)
* Accuracy: from the state of that run at 330 deg, a window of 60 deg around
  firing TDC (360 deg) is simulated twice from the same state, with the
  default integrator and with DOP853 at rtol 1e-10 (the reference); modal
  coordinates q1, q2, q3 and the twist y1 - theta are compared at 0.1-deg
  samples as max |error| / max |reference|.
* Lumping: ElasticSpec(crank_segments 1, 2, 3 x rod_segments 3, 6), each
  simulated like the real-time-factor run: wall time per simulated ms, nv,
  highest lumped frequency.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
from _bench_common import CYCLE_RAD, timed

from crank_slider import CrankSlider, ElasticSpec, EngineParameters, simulate

W = 150.0  # rad/s, 1432 rpm
LOAD = 31.0  # N m
SIGNALS = ("q1", "q2", "q3", "y1-theta")


def _signal(res, name: str) -> np.ndarray:
    if name == "y1-theta":
        return res.y1 - res.theta
    return res.signals[name]


def real_time_factor(plant: CrankSlider, span_deg: float = 720.0, repeats: int = 1):
    t_end = math.radians(span_deg) / W
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, t = timed(lambda: simulate(plant, (0.0, t_end), theta0=0.0, theta_dot0=W,
                                        load=LOAD), repeats)
    st = res.stats
    return res, {"span_deg": span_deg, "simulated_s": t_end, "wall_s": t["best"],
                 "cpu_s": t["cpu_best"], "walls": t["walls"],
                 "real_time_factor": t_end / t["best"], "success": bool(res.success),
                 "nfev": int(st["nfev"]), "njev": int(st["njev"]), "nlu": int(st["nlu"]),
                 "method": st["method"], "rtol": st["rtol"],
                 "max_constraint_residual_m": st.get("max_constraint_residual"),
                 "damping_ratio": plant.params.structural_damping_ratio}


def accuracy_window(plant: CrankSlider, cycle_res, start_deg: float = 330.0,
                    span_deg: float = 60.0, ref_method: str = "DOP853",
                    ref_rtol: float = 1e-10) -> dict:
    """Default integrator against a tight reference over a window, same initial state."""
    if cycle_res is not None and cycle_res.theta[-1] > math.radians(start_deg):
        # the output sample nearest to the start angle (1-deg steps at the initial speed)
        i = int(np.argmin(np.abs(cycle_res.theta - math.radians(start_deg))))
        state0 = (cycle_res.q[i].copy(), cycle_res.v[i].copy())
        theta_dot0 = float(cycle_res.theta_dot[i])
        origin = "state of the one-cycle run"
    else:  # assembled at the window start, elastic coordinates zero
        state0 = plant.assemble(math.radians(start_deg), W)
        theta_dot0 = W
        origin = "assembled, zero elastic deflection"
    t_end = math.radians(span_deg) / theta_dot0
    runs = {}
    for name, method, rtol in (("default", None, None), ("reference", ref_method, ref_rtol)):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = simulate(plant, (0.0, t_end), theta_dot0=theta_dot0, state0=state0,
                           load=LOAD, method=method, rtol=rtol, output_step_deg=0.1)
        runs[name] = (res, time.perf_counter() - t0)
    res, ref = runs["default"][0], runs["reference"][0]
    errs = {}
    for s in SIGNALS:
        a, b = _signal(res, s), _signal(ref, s)
        amp = float(np.max(np.abs(b)))
        errs[s] = {"max_abs_error": float(np.max(np.abs(a - b))), "amplitude": amp,
                   "relative": float(np.max(np.abs(a - b)) / amp)}
    dw = float(np.max(np.abs(res.theta_dot - ref.theta_dot)))
    return {"start_deg": start_deg, "span_deg": span_deg, "initial_state": origin,
            "theta_at_start_deg": math.degrees(float(ref.theta[0])),
            "samples": int(res.t.size),
            "reference": f"{ref_method} rtol {ref_rtol:g}",
            "default": f"{res.stats['method']} rtol {res.stats['rtol']:g}",
            "wall_default_s": runs["default"][1], "wall_reference_s": runs["reference"][1],
            "nfev_default": int(res.stats["nfev"]), "nfev_reference": int(ref.stats["nfev"]),
            "errors": errs, "theta_dot_max_abs_error": dw}


SPECS = [(c, r) for c in (1, 2, 3) for r in (3, 6)]


def lumping(params: EngineParameters, span_deg: float, log=print) -> list[dict]:
    rows = []
    for cs, rs in SPECS:
        t0 = time.perf_counter()
        plant = CrankSlider(params, spec=ElasticSpec(crank_segments=cs, rod_segments=rs,
                                                     shear=True))
        build = time.perf_counter() - t0
        f = plant.modes().frequencies_hz
        _, rtf = real_time_factor(plant, span_deg)
        row = {"crank_segments": cs, "rod_segments": rs, "nv": int(plant.nv),
               "n_compliant_joints": int(plant.elastic_joint_indices.size),
               "build_s": build, "f_max_crank_hz": float(np.max(f)),
               "f_max_rod_hz": float(np.max(plant.rod_frequencies_hz)),
               "f_lowest_hz": [float(x) for x in np.sort(f)[:4]],
               "modes_below_3khz": int(np.sum(f < 3000.0)),
               "wall_per_sim_ms_s": rtf["wall_s"] / (rtf["simulated_s"] * 1e3), **rtf}
        rows.append(row)
        log(f"  lumping crank {cs} rod {rs}: nv {row['nv']}, f_max "
            f"{row['f_max_crank_hz']:.0f} Hz, {row['wall_per_sim_ms_s']:.3f} s per "
            f"simulated ms, nfev {row['nfev']}")
    return rows


def run(quick: bool, log=print) -> dict:
    params = EngineParameters.default()
    plant = CrankSlider(params)
    f = plant.modes().frequencies_hz
    res, rtf = real_time_factor(plant, 720.0, repeats=1 if quick else 2)
    log(f"  one cycle: wall {rtf['wall_s']:.2f} s, real-time factor "
        f"{rtf['real_time_factor']:.4f}, nfev {rtf['nfev']}")
    acc = accuracy_window(plant, res, span_deg=60.0)
    log(f"  accuracy window: {acc['errors']}")
    lump = lumping(params, 180.0 if quick else 720.0, log)
    return {"theta_dot0": W, "load_Nm": LOAD, "nv": int(plant.nv),
            "frequencies_hz": [float(x) for x in f],
            "modes_below_3khz": [float(x) for x in f[f < 3000.0]],
            "real_time": rtf, "accuracy": acc, "lumping": lump,
            "lumping_span_deg": 180.0 if quick else 720.0, "cycle_deg": math.degrees(CYCLE_RAD)}
