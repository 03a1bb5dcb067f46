"""``crank-slider estimate FILE.csv --params ENGINE.toml``: friction from a bench record.

Reads the record (the layout of :mod:`crank_slider.records`), runs
:func:`observer.pipeline.estimate` on it and the engine file - never a truth,
never the engine file's friction model - and writes ``friction.csv`` (per
row), ``cycles.csv`` (per complete engine cycle: mean friction torque and
FMEP), ``settings.toml`` (the engine parameters and every setting used,
with the diagnostics), figures and ``report.html``. With ``--truth
truth.csv`` the errors against the truth are computed *after* the estimate
and written to ``comparison.toml`` (and shown in the report).
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from crank_slider._io import atomic_open, atomic_write_text

from ._common import (
    CliError,
    RunFailed,
    atomic_savefig,
    check_interrupted,
    check_option,
    open_output,
    stage,
    write_csv,
    write_settings,
)

NAME = "estimate"
HELP = "estimate the friction torque from a bench record (CSV)"


def add_arguments(p) -> None:
    from observer.pipeline import DEFAULT_METHOD, METHODS, P_OMEGA_INERTIA

    p.add_argument("record", help="bench record, CSV (t [s], y1 [rad], p_cyl [bar], "
                                  "optional y2, y3, T_load)")
    p.add_argument("--params", required=True, help="engine parameter file (TOML, SI units)")
    p.add_argument("--method", choices=sorted(METHODS), default=DEFAULT_METHOD,
                   help=f"estimation method ({DEFAULT_METHOD}): " + "; ".join(
                       f"{k}: {v.summary} (needs {', '.join(v.needs)})"
                       for k, v in METHODS.items()))
    p.add_argument("--nominal-factor", type=float, default=1.0,
                   help="scale of the nominal model's masses, inertias and stiffnesses, "
                        "0.5-1.5 (1.0; the paper's cases use 0.8)")
    p.add_argument("--inertia", choices=("record", "file"), default=None,
                   help="kalman and smo: the nominal model's crank inertia fitted to the "
                        "record (record, their default; then the static correction of the "
                        "measured states) or the engine file's as it is (file)")
    p.add_argument("--p-omega-inertia", choices=P_OMEGA_INERTIA, default="file",
                   help="every method: the crank inertia of the P-omega step, the engine "
                        "file's (file, the default), the file's with the crankshaft inertia "
                        "fitted to the record (record; needs y1, y2, y3), or the fit only "
                        "where it differs from the file's by more than the fit's bias and "
                        "uncertainty allow (auto); settings.toml says which was used")
    p.add_argument("--load", type=float, default=None,
                   help="constant load torque in N m when the record has no T_load column")
    p.add_argument("--truth", default=None,
                   help="truth.csv of a simulated record: compared after the estimate")
    p.add_argument("--warn-only", action="store_true",
                   help="a diverged estimate is written with a warning instead of failing")
    p.add_argument("--out", default="estimate", help="output folder (estimate); new or empty")
    p.add_argument("--force", action="store_true",
                   help="replace an existing output folder of a previous run, whole")
    p.add_argument("--quiet", action="store_true", help="no progress messages")


def _figures(res, out, comparison_truth=None) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    fig, ax = plt.subplots(figsize=(8, 4))
    try:
        deg = np.degrees(res.theta)
        if res.cycles["cycle"].size:
            k = int(res.cycles["cycle"][-1])
            m = res.last_cycle()
            x = deg[m] - 720 * k
            if comparison_truth is not None:
                ax.plot(x, comparison_truth[m], lw=2.0, color="0.2", label="T_fa (truth)")
            ax.plot(x, res.T_fe[m], lw=0.9, label=f"T_fe ({res.method})")
            ax.set_title(f"Friction torque, last complete cycle (cycle {k})")
        else:
            ax.plot(deg, res.T_fe, lw=0.8, label=f"T_fe ({res.method})")
            ax.set_title("Friction torque (no complete cycle)")
        ax.set_xlabel("crank angle in the cycle [deg] (0: gas-exchange TDC)")
        ax.set_ylabel("friction torque [N m]")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        atomic_savefig(fig, out.file("friction.png"), dpi=110)
        names.append("friction.png")
    finally:
        plt.close(fig)
    if res.cycles["cycle"].size:
        fig, ax = plt.subplots(figsize=(6, 3.2))
        try:
            ax.plot(res.cycles["cycle"], res.cycles["fmep"], "o-")
            ax.set_xlabel("engine cycle")
            ax.set_ylabel("FMEP [bar]")
            ax.set_title(f"FMEP per cycle: {res.fmep_mean:.3f} bar mean")
            ax.grid(alpha=0.3)
            fig.tight_layout()
            atomic_savefig(fig, out.file("fmep.png"), dpi=110)
            names.append("fmep.png")
        finally:
            plt.close(fig)
    return names


def _report(res, figures, comparison, path) -> None:
    rows = "".join(
        f"<tr><td>{int(k)}</td><td>{tm:.4g}</td><td>{fm:.4g}</td></tr>"
        for k, tm, fm in zip(res.cycles["cycle"], res.cycles["T_f_mean"], res.cycles["fmep"],
                             strict=True))
    diag = res.diagnostics
    items = "".join(f"<li><b>{html.escape(str(k))}</b>: {html.escape(str(v))}</li>"
                    for k, v in diag.items())
    cmp_html = ""
    if comparison is not None:
        cmp_html = ("<h2>Against the truth (computed after the estimate)</h2><table>"
                    "<tr><th>quantity</th><th>value</th></tr>" + "".join(
                        f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>"
                        for k, v in comparison.items()) + "</table>")
    figs = "".join(f'<figure><img src="{f}" alt="{f}"><figcaption>{f}</figcaption></figure>'
                   for f in figures)
    text = f"""<!DOCTYPE html><html><head><meta charset="utf-8">
<title>Friction estimate ({html.escape(res.method)})</title>
<style>body{{font-family:sans-serif;max-width:900px;margin:2em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #999;padding:2px 8px}}
img{{max-width:100%}}</style></head><body>
<h1>Friction estimate: method {html.escape(res.method)}</h1>
<p>Record {html.escape(str(res.settings['record']['source']))},
{res.settings['record']['rows']} rows; nominal factor {res.settings['nominal_factor']}.
Mean FMEP over {res.cycles['cycle'].size} complete cycle(s): {res.fmep_mean:.4g} bar
(standard error {res.fmep_stderr:.2g} bar); mean friction torque {res.T_f_mean:.4g} N m.</p>
{figs}
<h2>Per cycle</h2><table><tr><th>cycle</th><th>T_f_mean [N m]</th><th>FMEP [bar]</th></tr>
{rows}</table>
{cmp_html}
<h2>Diagnostics</h2><ul>{items}</ul>
</body></html>"""
    atomic_write_text(path, text)


def run(args) -> int:
    from crank_slider.records import BenchRecord, TruthRecord
    from observer.calibrate import read_engine_file
    from observer.metrics import compare
    from observer.pipeline import EstimationError, estimate

    if not Path(args.params).is_file():
        raise CliError(f"--params: no such file: {args.params}")
    # a calibrated.toml (crank-slider calibrate) brings the bench's pressure correction
    params, correction = read_engine_file(args.params)
    nominal_factor = check_option("--nominal-factor", args.nominal_factor)
    load = None if args.load is None else check_option("--load", args.load)
    src = Path(args.record)
    if not src.is_file():
        raise CliError(f"record: no such file: {src}")
    if args.truth is not None and not Path(args.truth).is_file():
        raise CliError(f"--truth: no such file: {args.truth}")
    extra = {}
    if args.inertia is not None:
        if args.method not in ("kalman", "smo"):
            raise CliError(f"--inertia: only for the methods kalman and smo, not "
                           f"{args.method}")
        extra["inertia"] = args.inertia
    out = open_output(args)
    with out:
        stage(args, f"reading {src}")
        rec = BenchRecord.from_csv(src)
        if correction is not None:
            stage(args, f"correcting the pressure ({args.params}: phase "
                        f"{correction.phase_deg:+.4g} deg, offset "
                        f"{correction.offset_bar:+.4g} bar)")
            rec = correction.apply(rec)
        stage(args, f"estimating ({args.method}) over {len(rec)} rows; the first call "
                    "builds the engine's models (~10-30 s)")
        try:
            res = estimate(rec, params, method=args.method, nominal_factor=nominal_factor,
                           load=load, on_divergence="warn" if args.warn_only else "raise",
                           p_omega_inertia=args.p_omega_inertia, **extra)
        except EstimationError as exc:
            raise RunFailed(str(exc)) from exc
        except ValueError as exc:  # the method and the record do not fit together
            raise CliError(str(exc)) from exc
        check_interrupted()
        comparison, t_fa = None, None
        if args.truth is not None:
            stage(args, f"comparing with {args.truth} (after the estimate)")
            truth = TruthRecord.from_csv(args.truth)
            try:
                comparison = compare(res, truth, params)
            except ValueError as exc:
                raise CliError(f"--truth: {exc}") from exc
            t_fa = truth.extra.get("T_fa")
        stage(args, "writing the results")
        write_csv(out.file("friction.csv"), res.t, {"theta": res.theta,
                                                    "theta_dot": res.theta_dot,
                                                    "T_fe": res.T_fe})
        with atomic_open(out.file("cycles.csv"), "w", newline="") as fh:
            fh.write("cycle,T_f_mean [N m],fmep [bar]\n")
            for k, tm, fm in zip(res.cycles["cycle"], res.cycles["T_f_mean"],
                                 res.cycles["fmep"], strict=True):
                fh.write(f"{int(k)},{float(tm)!r},{float(fm)!r}\n")
        figures = _figures(res, out, t_fa)
        if comparison is not None:
            import tomli_w

            atomic_write_text(out.file("comparison.toml"),
                              "# Errors of the estimate against the truth (computed after "
                              "the estimate; eps over the last complete cycle)\n"
                              + tomli_w.dumps({k: v for k, v in comparison.items()
                                               if v is not None}))
        _report(res, figures, comparison, out.file("report.html"))
        settings = {"record": str(src), **{k: v for k, v in res.settings.items()
                                           if k != "engine"}}
        if correction is not None:
            settings["pressure_correction"] = correction.to_dict()
        status = {"success": not res.diagnostics["diverged"],
                  "diagnostics": {k: v for k, v in res.diagnostics.items() if v is not None},
                  "fmep_mean_bar": res.fmep_mean, "cycles": int(res.cycles["cycle"].size)}
        write_settings(out.file("settings.toml"), params, NAME, settings, status)
        check_interrupted()
        folder = out.commit()
    line = (f"{res.method}: {res.cycles['cycle'].size} complete cycle(s), FMEP "
            f"{res.fmep_mean:.4g} bar (+- {res.fmep_stderr:.2g}), mean friction torque "
            f"{res.T_f_mean:.4g} N m")
    if comparison is not None:
        line += f"; eps_fe {comparison['eps_fe']:.4f} against the truth"
    if res.diagnostics["diverged"]:
        line += "; WARNING: diverged: " + "; ".join(res.diagnostics["warnings"])
    print(line + f"; wrote {folder}/")
    if not math.isfinite(res.fmep_mean) and not res.diagnostics["diverged"]:
        print("note: the record holds no complete engine cycle (720 deg from a multiple of "
              "720 deg)")
    return 0
