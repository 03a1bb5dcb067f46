"""The bench-data method table: eps_fe of every method against the row spacing.

One elastic plant run per operating point (speed, load), recorded by the
acquisition model (:mod:`crank_slider.acquisition`) at each row spacing,
ideal and realistic; every method of :data:`observer.pipeline.METHODS` runs
through :func:`observer.pipeline.estimate` on the record alone, and only
then is compared with the truth (:func:`observer.metrics.compare`).
``crank-slider bench-table`` writes the table (CSV, Markdown) from here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from crank_slider import CrankSlider, EngineParameters
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench

from .metrics import compare
from .pipeline import METHODS, EstimationError, estimate

__all__ = ["OperatingPoint", "PAPER_POINTS", "ROW_DEGS", "CONDITIONS", "method_table",
           "table_markdown", "condition_settings"]

RPM = math.pi / 30.0


@dataclass(frozen=True)
class OperatingPoint:
    """An engine run: initial speed (rpm), constant load (N m), cycles recorded."""

    name: str
    rpm: float
    load: float
    cycles: int = 4


# the paper's two cases (eq. 29): 73.3 and 150 rad/s, the loads of observer.cases
PAPER_POINTS = (OperatingPoint("case 1", 73.3 / RPM, 22.0),
                OperatingPoint("case 2", 150.0 / RPM, 31.0))
ROW_DEGS = (0.05, 0.1, 0.25, 0.5, 1.0)
CONDITIONS = ("ideal", "realistic", "realistic + phase/offset")


def condition_settings(condition: str, row_deg: float, seed: int = 0) -> AcquisitionSettings:
    """The acquisition of a named condition: ``ideal`` (exact edge times, no
    noise), ``realistic`` (3600-line discs in quadrature, edges timed at 80
    MHz, twist noise 1e-7 rad), ``realistic + phase/offset`` (and the
    pressure trace 0.1 deg late with a 0.1 bar offset)."""
    if condition == "ideal":
        return AcquisitionSettings(rows="edges", row_deg=row_deg, clock_hz=None, seed=seed)
    if condition == "realistic":
        return AcquisitionSettings.realistic(row_deg, seed=seed)
    if condition == "realistic + phase/offset":
        return AcquisitionSettings.realistic(row_deg, pressure_phase_deg=0.1,
                                             pressure_offset_bar=0.1, seed=seed)
    raise ValueError(f"condition must be one of {CONDITIONS}, got {condition!r}")


def method_table(*, params: EngineParameters | None = None, points=PAPER_POINTS,
                 row_degs=ROW_DEGS, conditions=CONDITIONS, methods=None,
                 nominal_factor: float = 0.8, seed: int = 0, progress: bool = False,
                 on_row=None):
    """eps_fe of each method, row spacing and condition, as a pandas DataFrame.

    One row per (point, condition, row_deg, method): ``eps_fe`` (RMS(T_fe -
    T_fa) / RMS(T_fa), last complete cycle), ``eps_fc`` (the same for the
    ``raw`` method on that record: P-omega on y1), ``fmep`` and
    ``fmep_T_fa`` (bar, mean over the complete cycles), ``us_per_row``
    (the estimate's wall time), ``diverged``, and the crank inertia the
    estimate used (:func:`_inertia_columns`: ``inertia_source`` "record" or
    "file", ``inertia_kg_m2``, ``inertia_not_fitted`` the reason when a fit
    to the record was tried and refused). ``on_row(dict)`` is called as each
    row is ready (for progress output).
    """
    import pandas as pd

    params = params or EngineParameters.default()
    methods = list(METHODS) if methods is None else list(methods)
    rows = []
    bar = None
    total = len(points) * len(conditions) * len(row_degs)
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, desc="records", unit="record")
    for pt in points:
        # one dense plant run per point; every record is acquired from it
        first = condition_settings("ideal", row_degs[0], seed)
        plant = CrankSlider(params)
        _, _, sim = simulate_bench(params, rpm=pt.rpm, load=pt.load, cycles=pt.cycles,
                                   settings=first, progress=progress, plant=plant)
        for cond in conditions:
            for rd in row_degs:
                st = condition_settings(cond, rd, seed)
                rec, truth = acquire(sim, st, gas="default", load=pt.load, cycles=pt.cycles,
                                     plant=plant, source=f"{pt.name}, {cond}, {rd:g} deg")
                eps_fc = None
                results = {}
                for m in ["raw"] + [x for x in methods if x != "raw"]:
                    t0 = time.perf_counter()
                    try:
                        res = estimate(rec, params, method=m, nominal_factor=nominal_factor,
                                       on_divergence="warn")
                    except (EstimationError, ValueError) as exc:  # a failed method is a row
                        results[m] = {"error": str(exc)}
                        continue
                    wall = time.perf_counter() - t0
                    c = compare(res, truth, params)
                    results[m] = {"eps_fe": c["eps_fe"], "fmep": res.fmep_mean,
                                  "fmep_T_fa": float(np.mean(c["fmep_T_fa"])),
                                  "us_per_row": 1e6 * wall / len(rec),
                                  "diverged": res.diagnostics["diverged"],
                                  **_inertia_columns(res)}
                    if m == "raw":
                        eps_fc = c["eps_fe"]
                for m in methods:
                    row = {"point": pt.name, "rpm": pt.rpm, "load": pt.load,
                           "condition": cond, "row_deg": rd, "method": m, "eps_fc": eps_fc,
                           **results[m]}
                    rows.append(row)
                    if on_row is not None:
                        on_row(row)
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    return pd.DataFrame(rows)


def _inertia_columns(res) -> dict:
    """Which crank inertia an estimate's nominal model used: fitted to the
    record (``inertia_source = "record"``) or the engine file's (times the
    nominal factor), its value in kg m^2, and why a fit that was tried was
    refused (``inertia_not_fitted``, "" otherwise). The methods without a
    nominal model (raw, modal, lowpass, taraza) report "file" and None: they
    run P-omega on the engine file as given, as every method's P-omega step
    does."""
    d, st = res.diagnostics, res.settings.get("method_settings", {})
    return {"inertia_source": d.get("inertia_source", "file"),
            "inertia_kg_m2": st.get("nominal_crankshaft_inertia"),
            "inertia_not_fitted": str(d.get("inertia_not_fitted", ""))}


#: mark in :func:`table_markdown` of an estimate whose fit of the crank inertia to the
#: record was refused (the engine file's inertia was used instead)
FILE_INERTIA_MARK = " (file I)"


def table_markdown(df) -> str:
    """The table as Markdown: per point and condition, eps_fe of each method
    (columns) at each row spacing (rows), eps_fc of the raw encoder beside.
    A cell marked :data:`FILE_INERTIA_MARK` is an estimate whose crank-inertia
    fit to the record was refused (``inertia_not_fitted``), so it ran on the
    engine file's inertia."""
    out = []
    methods = [m for m in METHODS if m in set(df["method"])]
    for (pt, cond), g in df.groupby(["point", "condition"], sort=False):
        out.append(f"**{pt}, {cond}** (eps_fe; eps_fc = P-omega on the raw encoder y1)\n")
        out.append("| deg/row | " + " | ".join(methods) + " | eps_fc |")
        out.append("|---" * (len(methods) + 2) + "|")
        for rd, h in g.groupby("row_deg", sort=True):
            cells = []
            for m in methods:
                r = h[h["method"] == m]
                v = r["eps_fe"].iloc[0] if len(r) and "eps_fe" in r and not np.isnan(
                    r["eps_fe"].iloc[0]) else float("nan")
                flag = " (div.)" if len(r) and bool(r.get("diverged", [False]).iloc[0]) else ""
                if len(r) and "inertia_not_fitted" in r and isinstance(
                        r["inertia_not_fitted"].iloc[0], str) and r["inertia_not_fitted"].iloc[0]:
                    flag += FILE_INERTIA_MARK
                cells.append("failed" if math.isnan(v) else f"{v:.3f}{flag}")
            fc = h["eps_fc"].iloc[0]
            out.append(f"| {rd:g} | " + " | ".join(cells) + f" | {fc:.3f} |")
        out.append("")
    return "\n".join(out)
