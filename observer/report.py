"""Figures 2-16 of the paper redrawn from the two cases, the accuracy table and an HTML page."""

from __future__ import annotations

import html
import os
from pathlib import Path

import numpy as np

from .cases import FRICTION_ESTIMATES, CaseResult, accuracy_table

__all__ = ["write_report", "table_markdown"]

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
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, path)
    return path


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
    fig, ax = plt.subplots(figsize=(7, 2.6))
    ax.axis("off")
    boxes = [(0.02, "engine\n(detailed elastic plant)"), (0.36, "sliding-mode observer\n"
             "(nominal reduced model)"), (0.70, "P-omega\n(rigid model, eq. 30)")]
    for x, text in boxes:
        ax.add_patch(plt.Rectangle((x, 0.35), 0.26, 0.4, fill=False, lw=1.2))
        ax.text(x + 0.13, 0.55, text, ha="center", va="center", fontsize=8)
    for x0, x1, lab in ((0.28, 0.36, "y1, y2, y3"), (0.62, 0.70, "theta_e, theta_dot_e,\n"
                                                                  "theta_ddot_e")):
        ax.annotate("", (x1, 0.55), (x0, 0.55), arrowprops={"arrowstyle": "->"})
        ax.text((x0 + x1) / 2, 0.8, lab, ha="center", fontsize=7)
    ax.annotate("", (0.98, 0.55), (0.96, 0.55), arrowprops={"arrowstyle": "->"})
    ax.text(0.83, 0.15, "T_fe", ha="center", fontsize=9)
    ax.text(0.5, 0.05, "P_gas, T_load to both blocks", ha="center", fontsize=7)
    ax.set_title("Fig. 13: the scheme", fontsize=9)
    path = _save(fig, out / "fig13_scheme.png")
    plt.close(fig)
    return path


EXACT_NOMINAL_LABEL = "T_fe (exact-parameter nominal)"


def table_markdown(results: dict[int, CaseResult], exact_nominal: dict | None = None,
                   variants: dict[str, dict[int, CaseResult]] | None = None) -> str:
    """The accuracy table (Markdown) of both cases.

    ``exact_nominal`` (case -> result) and each of ``variants`` (row label ->
    case -> result: the same plant run observed otherwise) add a T_fe row.
    """
    extra = dict(variants or {})
    if exact_nominal:
        extra = {EXACT_NOMINAL_LABEL: exact_nominal, **extra}
    lines = ["| case | X | eps_X = RMS(X - T_fa)/RMS(T_fa) | RMS(X - T_f)/RMS(T_f) |",
             "|---|---|---|---|"]
    for c, res in sorted(results.items()):
        tab = accuracy_table(res)
        for k in (*FRICTION_ESTIMATES, "T_fa"):
            lines.append(f"| {c} | {k} | {tab[k]['vs_T_fa']:.4f} | {tab[k]['vs_T_f']:.4f} |")
        for label, by_case in extra.items():
            if c in by_case:
                t2 = accuracy_table(by_case[c])["T_fe"]
                lines.append(f"| {c} | {label} | {t2['vs_T_fa']:.4f} | {t2['vs_T_f']:.4f} |")
    lines.append("")
    lines.append("Over the last 720 deg of crank rotation of each run.")
    for c, res in sorted(results.items()):
        i = res.info
        poles = sorted(-np.asarray(i["poles"]))
        lines.append(f"Case {c}: load {i['load']} N m, speed fall {100 * i['speed_fall']:.1f} %, "
                     f"{i['cycles']:.2f} cycles, RMS(theta_m - theta) = "
                     f"{i['rms_theta_m_minus_theta']:.3g} rad, cond(Cbar) = "
                     f"{i['cbar_condition']:.1f}, nominal modes {i['nominal_modes']}; "
                     f"sensors at {i['sample_rate'] / 1e3:g} kHz; observer poles "
                     f"-{poles[0]:.3g} .. -{poles[-1]:.3g} 1/s ({i['placement']} kbar, "
                     f"linearised at {i['linearized_at']}), "
                     f"{i['observer_us_per_sample']:.0f} us/sample.")
    return "\n".join(lines) + "\n"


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
    (out / "table.md").write_text(table)
    rows = "".join(f'<figure><img src="{html.escape(f.name)}" width="640"></figure>\n'
                   for f in figs)
    anim = (f'<p><a href="{html.escape(animation)}">3D animation of case 1 (meshcat, opens '
            f'without a server)</a></p>' if animation else "")
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>P-omega with a sliding-mode "
        "observer: the paper's two cases</title></head><body>\n"
        "<h1>P-omega with a sliding-mode observer</h1>\n"
        "<p>Kfoury, Chalhoub, Henein, Bryzik, J. Sound Vib. 291 (2006) 1080-1103, reproduced "
        "with the crank-slider toolkit.</p>\n"
        f"<h2>Friction-torque accuracy</h2><pre>{html.escape(table)}</pre>\n{anim}\n"
        f"<h2>Figures</h2>\n{rows}</body></html>\n")
    path = out / "report.html"
    tmp = out / ".report.html.tmp"
    tmp.write_text(page)
    os.replace(tmp, path)
    return path
