"""Figures 2-16 of the paper redrawn from the two cases, the accuracy table and an HTML page."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from crank_slider._io import atomic_savefig, atomic_write_text

from .cases import FRICTION_ESTIMATES, CaseResult, accuracy_table

__all__ = ["write_report", "table_markdown", "table_html"]

# (figure number, case, signal stem, label with unit)
_STATE_FIGURES = [
    (3, 1, "q1", "q1 (rad)"), (4, 1, "q2", "q2 (rad)"), (5, 1, "theta_dot", "theta_dot (rad/s)"),
    (6, 1, "q1_dot", "q1_dot (rad/s)"), (7, 1, "q2_dot", "q2_dot (rad/s)"),
    (8, 2, "q1", "q1 (rad)"), (9, 2, "q2", "q2 (rad)"), (10, 2, "theta_dot", "theta_dot (rad/s)"),
    (11, 2, "q1_dot", "q1_dot (rad/s)"), (12, 2, "q2_dot", "q2_dot (rad/s)"),
]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    return atomic_savefig(fig, path, dpi=100)


def _settled(res: CaseResult) -> np.ndarray:
    """Samples after the observer's start-up (the first 0.1 revolution)."""
    th = res.signals["theta"]
    return th >= th[0] + 0.2 * np.pi


def _ylim(ax, arrays, mask) -> None:
    """Y limits from the settled part, so the start-up transient does not flatten the plot."""
    lo = min(float(np.min(a[mask])) for a in arrays)
    hi = max(float(np.max(a[mask])) for a in arrays)
    pad = 0.08 * (hi - lo) or 1e-12
    ax.set_ylim(lo - pad, hi + pad)


def _fig_states(plt, res: CaseResult, n: int, stem: str, label: str, out: Path) -> Path:
    s = res.signals
    deg = np.degrees(s["theta"])
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    m_key, e_key = f"{stem}_m", f"{stem}_e"
    ax[0].plot(deg, s[stem], lw=1, label="exact")
    ax[0].plot(deg, s[m_key], ":", lw=1, label="measured")
    ax[1].plot(deg, s[m_key], lw=1, label="measured")
    ax[1].plot(deg, s[e_key], ":", lw=1, label="estimated")
    _ylim(ax[1], (s[m_key], s[e_key]), _settled(res))
    for a in ax:
        a.set_ylabel(label)
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    ax[0].set_title(f"Fig. {n}: {stem}, case {res.case}: (a) exact and measured, "
                    "(b) measured and estimated", fontsize=9)
    ax[1].set_xlabel("crank angle (deg)")
    fig.tight_layout()
    path = _save(fig, out / f"fig{n:02d}_case{res.case}_{stem}.png")
    plt.close(fig)
    return path


def _fig_friction(plt, res: CaseResult, n: int, names, out: Path) -> Path:
    s = res.signals
    deg = np.degrees(s["theta"])
    fig, ax = plt.subplots(figsize=(7, 3.6))
    styles = {"T_f": "-", "T_fa": "--", "T_fc": ":", "T_fe": ":", "T_fm": "-.",
              "T_fe_twist": "-."}
    for k in names:
        # the plant's T_f drawn on top, so that a wildly swinging T_fc cannot hide it
        top = {"lw": 1.4, "zorder": 3} if k == "T_f" else {"lw": 1}
        ax.plot(deg, s[k], styles.get(k, "-"), label=k, **top)
    _ylim(ax, [s[k] for k in names], _settled(res))
    ax.set_xlabel("crank angle (deg)")
    ax.set_ylabel("friction torque (N m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Fig. {n}: friction torques, case {res.case}", fontsize=9)
    fig.tight_layout()
    path = _save(fig, out / f"fig{n:02d}_case{res.case}_friction.png")
    plt.close(fig)
    return path


def _fig_gas(plt, res: CaseResult, area: float, out: Path) -> Path:
    s = res.signals
    m = res.last_cycle()
    deg = np.degrees(s["theta"][m]) % 720
    order = np.argsort(deg)
    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.plot(deg[order], s["p_gas"][m][order] * area / 1e3, lw=1)
    ax.set_xlabel("crank angle (deg, 0 = gas-exchange TDC)")
    ax.set_ylabel("gas force (kN)")
    ax.grid(True, alpha=0.3)
    ax.set_title("Fig. 2: cylinder gas force (pressure difference x piston area)", fontsize=9)
    fig.tight_layout()
    path = _save(fig, out / "fig02_gas_force.png")
    plt.close(fig)
    return path


def _fig_scheme(plt, out: Path) -> Path:
    """Fig. 13: the estimation scheme as a block diagram.

    Each box is the bounding box of its own text (so text never leaves its
    box), and the arrows are anchored on the boxes: sensor signals from the
    engine to the observer, estimates to P-omega, T_fe out; P_gas and T_load
    enter the engine, the observer and P-omega from above.
    """
    fig, ax = plt.subplots(figsize=(9.6, 3.0))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    style = {"boxstyle": "round,pad=0.8", "fc": "#eef3fb", "ec": "#1f3b73", "lw": 1.2}
    texts = [(0.10, "engine\n(detailed elastic\nplant)"),
             (0.45, "sliding-mode\nobserver (nominal\nreduced model)"),
             (0.78, "P-omega\n(rigid model,\neq. 30)")]
    boxes = [ax.text(x, 0.45, t, ha="center", va="center", fontsize=8.5, bbox=style)
             for x, t in texts]
    arrow = {"arrowstyle": "-|>", "lw": 1.2, "color": "#1f3b73", "shrinkA": 0, "shrinkB": 0}
    for a, b, lab in ((boxes[0], boxes[1], "y1, y2, y3"),
                      (boxes[1], boxes[2], "theta_e, theta_dot_e,\ntheta_ddot_e")):
        ann = ax.annotate("", xy=(0.0, 0.5), xycoords=b, xytext=(1.0, 0.5), textcoords=a,
                          arrowprops=arrow)
        ax.annotate(lab, xy=(0.5, 0.0), xycoords=ann.arrow_patch, xytext=(0, -5),
                    textcoords="offset points", ha="center", va="top", fontsize=7.5)
    out_arrow = ax.annotate("", xy=(0.99, 0.45), xytext=(1.0, 0.5), textcoords=boxes[2],
                            arrowprops=arrow)
    ax.annotate("T_fe", xy=(0.5, 0.0), xycoords=out_arrow.arrow_patch, xytext=(0, -5),
                textcoords="offset points", ha="center", va="top", fontsize=9)
    src = ax.text(0.47, 0.95, "P_gas (cylinder pressure), T_load (load torque)", ha="center",
                  va="center", fontsize=8.5)
    for b in boxes:
        ax.annotate("", xy=(0.5, 1.0), xycoords=b, xytext=(0.5, 0.0), textcoords=src,
                    arrowprops={**arrow, "arrowstyle": "-|>", "lw": 0.9, "ls": "--"})
    ax.text(0.5, 0.03, "Fig. 13: the scheme: the observer estimates the rigid motion from the "
            "encoder and twist signals; P-omega turns the estimates into friction torque",
            ha="center", fontsize=7.5)
    path = _save(fig, out / "fig13_scheme.png")
    plt.close(fig)
    return path


EXACT_NOMINAL_LABEL = "T_fe (exact-parameter nominal)"


_TABLE_HEAD = ("case", "X", "eps_X = RMS(X - T_fa)/RMS(T_fa)", "RMS(X - T_f)/RMS(T_f)")


def _table_rows(results, exact_nominal=None, variants=None):
    """The accuracy table's rows ``(case, label, vs_T_fa, vs_T_f)`` and its notes."""
    extra = dict(variants or {})
    if exact_nominal:
        extra = {EXACT_NOMINAL_LABEL: exact_nominal, **extra}
    rows = []
    for c, res in sorted(results.items()):
        tab = accuracy_table(res)
        for k in (*FRICTION_ESTIMATES, "T_fa"):
            rows.append((c, k, tab[k]["vs_T_fa"], tab[k]["vs_T_f"]))
        for label, by_case in extra.items():
            if c in by_case:
                t2 = accuracy_table(by_case[c])["T_fe"]
                rows.append((c, label, t2["vs_T_fa"], t2["vs_T_f"]))
    notes = ["Over the last 720 deg of crank rotation of each run."]
    for c, res in sorted(results.items()):
        i = res.info
        poles = sorted(-np.asarray(i["poles"]))
        notes.append(f"Case {c}: load {i['load']} N m, speed fall {100 * i['speed_fall']:.1f} %, "
                     f"{i['cycles']:.2f} cycles, RMS(theta_m - theta) = "
                     f"{i['rms_theta_m_minus_theta']:.3g} rad, cond(Cbar) = "
                     f"{i['cbar_condition']:.1f}, nominal modes {i['nominal_modes']}; "
                     f"sensors at {i['sample_rate'] / 1e3:g} kHz; observer poles "
                     f"-{poles[0]:.3g} .. -{poles[-1]:.3g} 1/s ({i['placement']} kbar, "
                     f"linearised at {i['linearized_at']}), "
                     f"{i['observer_us_per_sample']:.0f} us/sample.")
    return rows, notes


def table_markdown(results: dict[int, CaseResult], exact_nominal: dict | None = None,
                   variants: dict[str, dict[int, CaseResult]] | None = None) -> str:
    """The accuracy table (Markdown) of both cases.

    ``exact_nominal`` (case -> result) and each of ``variants`` (row label ->
    case -> result: the same plant run observed otherwise) add a T_fe row.
    """
    rows, notes = _table_rows(results, exact_nominal, variants)
    lines = ["| " + " | ".join(_TABLE_HEAD) + " |", "|---|---|---|---|"]
    lines += [f"| {c} | {k} | {a:.4f} | {b:.4f} |" for c, k, a, b in rows]
    return "\n".join([*lines, "", *notes]) + "\n"


def table_html(results: dict[int, CaseResult], exact_nominal: dict | None = None,
               variants: dict[str, dict[int, CaseResult]] | None = None) -> str:
    """The accuracy table as an HTML ``<table>`` with a caption, and its notes."""
    rows, notes = _table_rows(results, exact_nominal, variants)
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in _TABLE_HEAD)
    body = "".join(f"<tr><td>{c}</td><td>{e(k)}</td><td>{a:.4f}</td><td>{b:.4f}</td></tr>\n"
                   for c, k, a, b in rows)
    return ("<table>\n<caption>Friction-torque accuracy: eps_X against P-omega on the exact "
            "rigid motion (T_fa) and against the plant's friction (T_f)</caption>\n"
            f"<thead><tr>{head}</tr></thead>\n<tbody>\n{body}</tbody>\n</table>\n"
            + "".join(f"<p class='note'>{e(n)}</p>\n" for n in notes))


_CAPTIONS = {
    "fig02": "Fig. 2: cylinder gas force (pressure difference across the piston times its "
             "area) over the last engine cycle, against crank angle.",
    "fig13": "Fig. 13: the estimation scheme: plant, sliding-mode observer, P-omega.",
    "fig14": "Fig. 14: case 1, the plant's friction torque T_f and P-omega on the raw "
             "encoder y1 (T_fc): the elastic motion spoils it.",
    "fig15": "Fig. 15: case 1, T_f, P-omega on the exact rigid motion (T_fa) and on the "
             "observer's estimates (T_fe).",
    "fig16": "Fig. 16: case 2, T_f, T_fa and T_fe.",
}


def _caption(path: Path) -> str:
    key = path.name[:5]
    if key in _CAPTIONS:
        return _CAPTIONS[key]
    for n, c, _stem, label in _STATE_FIGURES:
        if path.name.startswith(f"fig{n:02d}_"):
            return (f"Fig. {n}: case {c}, {label}: (a) exact and measured (Cbar^-1 y), "
                    f"(b) measured and estimated by the observer, against crank angle.")
    return path.stem


_CSS = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;"
        "line-height:1.4}table{border-collapse:collapse;margin:1em 0}"
        "th,td{border:1px solid #999;padding:.25em .6em;text-align:right}"
        "td:nth-child(2),th{text-align:left}caption{font-weight:bold;text-align:left;"
        "margin-bottom:.4em}figure{margin:1.5em 0}img{max-width:100%;height:auto}"
        "figcaption{font-size:.9em;color:#333}.note{font-size:.9em;color:#333}")


def write_report(results: dict[int, CaseResult], out, *, area: float,
                 exact_nominal: dict | None = None, animation: str | None = None,
                 variants: dict[str, dict[int, CaseResult]] | None = None) -> Path:
    """Write figures (PNG), ``table.md`` and ``report.html`` into ``out``.

    ``exact_nominal`` and ``variants``: extra T_fe rows, see :func:`table_markdown`.
    """
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = [_fig_gas(plt, results[min(results)], area, out)]
    for n, c, stem, label in _STATE_FIGURES:
        if c in results:
            figs.append(_fig_states(plt, results[c], n, stem, label, out))
    figs.append(_fig_scheme(plt, out))
    if 1 in results:
        figs.append(_fig_friction(plt, results[1], 14, ("T_f", "T_fc"), out))
        figs.append(_fig_friction(plt, results[1], 15, ("T_f", "T_fa", "T_fe"), out))
    if 2 in results:
        figs.append(_fig_friction(plt, results[2], 16, ("T_f", "T_fa", "T_fe"), out))
    table = table_markdown(results, exact_nominal, variants)
    atomic_write_text(out / "table.md", table)
    rows = "".join(
        f'<figure><img src="{html.escape(f.name)}" width="700" '
        f'alt="{html.escape(_caption(f))}"><figcaption>{html.escape(_caption(f))}'
        f'</figcaption></figure>\n' for f in figs)
    anim = (f'<p><a href="{html.escape(animation)}">3D animation of case 1</a> (meshcat, '
            f'elastic deflection magnified; a self-contained page that loops, no server '
            f'needed).</p>' if animation else "")
    page = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        "<title>P-omega with a sliding-mode observer: the paper's two cases</title>"
        f"<style>{_CSS}</style></head><body>\n"
        "<h1>P-omega with a sliding-mode observer</h1>\n"
        "<p>Kfoury, Chalhoub, Henein, Bryzik, J. Sound Vib. 291 (2006) 1080-1103, reproduced "
        "with the crank-slider toolkit.</p>\n"
        f"<h2>Friction-torque accuracy</h2>\n{table_html(results, exact_nominal, variants)}"
        f"{anim}\n<h2>Figures</h2>\n{rows}</body></html>\n")
    return atomic_write_text(out / "report.html", page)
