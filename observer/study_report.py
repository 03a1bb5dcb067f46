"""The report of a method study: error against each condition, the error budget, the ranking.

A study is a sweep whose spec has a ``[study]`` table (:mod:`observer.sweep`:
a base point, one condition varied at a time around it, and small full
factorials). From its table (``DIR/sweep.parquet``, one row per case, seed
and method) :func:`write_report` writes, into a folder:

- ``summary.md``: the ranking, the error budget, the one-at-a-time and
  factorial tables (each eps_fe the mean over seeds, +- their standard
  deviation), the figures;
- ``figures/oat_<key>.png``: eps_fe against each varied key, one line per
  method, error bars one standard deviation over the seeds (none with one
  seed); ``figures/factorial_<k>.png``: each factorial as small heat maps, one
  per method (log10 eps_fe in colour, the value written in each cell);
- ``cases.csv`` (eps_fe per case and method: mean, std, seeds, failed),
  ``budget.csv``, ``ranking.csv``.

``crank-slider sweep`` runs it at the end of a study (into ``DIR/report``);
running the same command again on a finished folder computes nothing and
writes the report afresh.

Definitions (every number is a plain statistic of the table):

- eps_fe of a case and method: the mean over the seeds of the rows' eps_fe
  (RMS(T_fe - T_fa) / RMS(T_fa) over the last complete cycle); a row with an
  error or a NaN is a failure, left out of the mean and counted.
- Error budget: for each one-at-a-time case (``key=value``) and method,
  eps_fe(case) - eps_fe(base): what that imperfection adds to the base's
  error (negative: the change helps). The base row gives eps_fe(base).
- Ranking: at every case of the study (base, one-at-a-time, factorial
  cells), the methods ranked by eps_fe (1 = lowest; a method that failed on
  every seed ranks last); per method the number of cases won, the median
  rank, the median and the worst eps_fe over the cases. Methods are listed
  by median rank, then by median eps_fe.

All eps values are dimensionless; the keys carry their units in their names
(``row_deg`` crank degrees, ``clock_hz`` Hz, 0 for exact times, ``*_rad``
rad, ``pressure_phase_deg`` crank degrees, ``pressure_offset_bar`` bar,
``description_error`` a fraction: the engine file ``1 - e`` times the truth).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .report import _plt
from .sweep import SETTING_COLUMNS, StudyDesign, SweepSpec

__all__ = ["case_table", "one_at_a_time", "factorial_table", "error_budget", "ranking",
           "write_report", "KEY_LABELS"]

#: Axis labels of the study keys (with units)
KEY_LABELS = {
    "point": "operating point",
    "description_error": "engine-description error e (description = (1 - e) x true)",
    "row_deg": "sample interval (crank deg per row)",
    "clock_hz": "edge-timing counter clock (Hz; 0 = exact times)",
    "angle_noise_rad": "white angle noise on y1, y2 (rad RMS)",
    "graduation_error_rad": "disc graduation error (rad RMS)",
    "twist_noise_rad": "twist-transducer noise (rad RMS)",
    "pressure_phase_deg": "TDC phasing of the pressure trace (crank deg; + late)",
    "pressure_offset_bar": "pressure offset (bar)",
    "pressure_noise_bar": "pressure noise (bar RMS)",
    "lines": "disc lines per revolution",
}
GROUP = ["point", "description_error", *SETTING_COLUMNS]


def _failed(df) -> np.ndarray:
    err = df["error"].fillna("").astype(str) != ""
    return (err | ~np.isfinite(df["eps_fe"].astype(float))).to_numpy()


def _for_nominal_factor(df, spec: SweepSpec):
    nf = spec.nominal_factors[0]
    return df[np.isclose(df["nominal_factor"].astype(float), nf)]


def case_table(df, spec: SweepSpec):
    """eps_fe per case and method over the seeds (pandas DataFrame).

    Columns: the case (``point``, ``condition``, ``description_error`` and the
    sensor settings), ``method``, ``eps_mean``, ``eps_std`` (standard deviation
    over the seeds, ddof 1; 0 with one seed), ``seeds`` (successful rows),
    ``failed`` (rows with an error or a NaN). Only the spec's first nominal
    factor (a study has one).
    """
    import pandas as pd

    d = _for_nominal_factor(df, spec).copy()
    d["_failed"] = _failed(d)
    d["_eps"] = d["eps_fe"].astype(float).where(~d["_failed"])
    keys = ["point", "condition", "description_error", *SETTING_COLUMNS, "method"]
    rows = []
    for k, g in d.groupby(keys, sort=False, dropna=False):
        e = g["_eps"].dropna().to_numpy()
        rows.append({**dict(zip(keys, k, strict=True)),
                     "eps_mean": float(np.mean(e)) if e.size else math.nan,
                     "eps_std": float(np.std(e, ddof=1)) if e.size > 1 else 0.0,
                     "seeds": int(e.size), "failed": int(g["_failed"].sum())})
    return pd.DataFrame(rows)


def _case_mask(cases, design: StudyDesign, overrides: dict[str, Any]) -> np.ndarray:
    """Rows of ``cases`` at the base with ``overrides`` (study key -> value)."""
    mask = np.ones(len(cases), dtype=bool)
    for key in GROUP:
        v = overrides.get(key, design.base_value(key))
        col = cases[key]
        if key == "clock_hz" and v is None:
            v = 0.0
        if isinstance(v, (bool, str)) or v is None:
            mask &= (col == v).to_numpy()
        else:
            mask &= np.isclose(col.astype(float).to_numpy(), float(v), rtol=1e-12, atol=0.0)
    return mask


def _methods(spec: SweepSpec, cases) -> list[str]:
    have = set(cases["method"])
    return [m for m in spec.methods if m in have]


def _values_with_base(design: StudyDesign, key: str, values) -> list[Any]:
    """The key's values, the base's inserted, in increasing order (points: the base
    first, then as listed)."""
    base = design.base_value(key)
    vals = list(dict.fromkeys(values))
    if key == "point":
        return [base] + [v for v in vals if v != base]
    if base not in vals:
        vals.append(base)
    try:
        return sorted(vals)
    except TypeError:
        return vals


def one_at_a_time(cases, spec: SweepSpec) -> dict[str, Any]:
    """For each varied key, a DataFrame: ``value``, ``method``, ``eps_mean``,
    ``eps_std``, ``seeds``, ``failed`` at the base with only that key changed (the
    base's value included)."""
    import pandas as pd

    design = spec.study
    out = {}
    for key, values in design.vary:
        rows = []
        for v in _values_with_base(design, key, values):
            sel = cases[_case_mask(cases, design, {key: v})]
            for m in _methods(spec, cases):
                r = sel[sel["method"] == m]
                if len(r):
                    rows.append({"value": v, "method": m,
                                 **r.iloc[0][["eps_mean", "eps_std", "seeds",
                                              "failed"]].to_dict()})
        out[key] = pd.DataFrame(rows)
    return out


def factorial_table(cases, spec: SweepSpec, index: int):
    """The ``index``-th factorial: a DataFrame with one column per factorial key, then
    ``method``, ``eps_mean``, ``eps_std``, ``seeds``, ``failed`` (every cell)."""
    import itertools

    import pandas as pd

    design = spec.study
    _, axes = design.factorials[index]
    keys = [k for k, _ in axes]
    rows = []
    for combo in itertools.product(*(vals for _, vals in axes)):
        ov = dict(zip(keys, combo, strict=True))
        sel = cases[_case_mask(cases, design, ov)]
        for m in _methods(spec, cases):
            r = sel[sel["method"] == m]
            if len(r):
                rows.append({**ov, "method": m,
                             **r.iloc[0][["eps_mean", "eps_std", "seeds", "failed"]].to_dict()})
    return pd.DataFrame(rows)


def _label(key: str, v: Any) -> str:
    if key == "point":
        return str(v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def error_budget(cases, spec: SweepSpec):
    """What each one-at-a-time change adds to the base's eps_fe, per method.

    Returns a DataFrame indexed by ``case`` (``"base"``, then ``key=value`` of
    every varied value other than the base's) with one column per method:
    eps_fe(base) on the base row, eps_fe(case) - eps_fe(base) on the others
    (NaN where either failed on every seed).
    """
    import pandas as pd

    design = spec.study
    methods = _methods(spec, cases)
    base = cases[_case_mask(cases, design, {})]
    b = {m: float(base[base["method"] == m]["eps_mean"].iloc[0])
         if (base["method"] == m).any() else math.nan for m in methods}
    rows = [{"case": "base", **b}]
    for key, values in design.vary:
        for v in values:
            if v == design.base_value(key):
                continue
            sel = cases[_case_mask(cases, design, {key: v})]
            r = {"case": f"{key}={_label(key, v)}"}
            for m in methods:
                x = sel[sel["method"] == m]["eps_mean"]
                r[m] = float(x.iloc[0]) - b[m] if len(x) else math.nan
            rows.append(r)
    return pd.DataFrame(rows).set_index("case")


def _study_masks(cases, spec: SweepSpec) -> list[tuple[str, np.ndarray]]:
    """(name, mask) of every case of the study: base, one-at-a-time, factorial cells."""
    import itertools

    design = spec.study
    out = [("base", _case_mask(cases, design, {}))]
    for key, values in design.vary:
        out += [(f"{key}={_label(key, v)}", _case_mask(cases, design, {key: v}))
                for v in values if v != design.base_value(key)]
    for _, axes in design.factorials:
        keys = [k for k, _ in axes]
        for combo in itertools.product(*(vals for _, vals in axes)):
            ov = dict(zip(keys, combo, strict=True))
            name = ", ".join(f"{k}={_label(k, v)}" for k, v in ov.items()
                             if v != design.base_value(k)) or "base"
            out.append((name, _case_mask(cases, design, ov)))
    seen, uniq = set(), []
    for name, mask in out:
        sig = tuple(np.flatnonzero(mask))
        if sig and sig not in seen:
            seen.add(sig)
            uniq.append((name, mask))
    return uniq


def ranking(cases, spec: SweepSpec):
    """Methods ranked over every case of the study (module docstring): a DataFrame
    indexed by method with ``cases``, ``wins``, ``median_rank``, ``median_eps``,
    ``worst_eps``, ``failed_cases`` (cases failed on every seed), best first."""
    import pandas as pd

    methods = _methods(spec, cases)
    ranks = {m: [] for m in methods}
    eps = {m: [] for m in methods}
    wins = dict.fromkeys(methods, 0)
    failed = dict.fromkeys(methods, 0)
    for _, mask in _study_masks(cases, spec):
        sel = cases[mask]
        vals = {}
        for m in methods:
            x = sel[sel["method"] == m]["eps_mean"]
            vals[m] = float(x.iloc[0]) if len(x) and np.isfinite(x.iloc[0]) else math.inf
        order = pd.Series(vals).rank(method="average")
        best = min(vals.values())
        for m in methods:
            ranks[m].append(float(order[m]))
            eps[m].append(vals[m])
            if vals[m] == math.inf:
                failed[m] += 1
            elif vals[m] == best:
                wins[m] += 1
    rows = [{"method": m, "cases": len(ranks[m]), "wins": wins[m],
             "median_rank": float(np.median(ranks[m])),
             "median_eps": float(np.median(eps[m])),
             "worst_eps": float(np.max(eps[m])), "failed_cases": failed[m]} for m in methods]
    df = pd.DataFrame(rows).set_index("method")
    return df.sort_values(["median_rank", "median_eps"])


# ------------------------------------------------------------ figures
def _oat_figure(key: str, table, design: StudyDesign, methods: list[str], path: Path) -> Path:
    from crank_slider._io import atomic_savefig

    plt = _plt()
    values = list(dict.fromkeys(table["value"]))
    x = np.arange(len(values))
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for m in methods:
        t = table[table["method"] == m].set_index("value")
        y = np.array([t["eps_mean"].get(v, math.nan) for v in values], dtype=float)
        s = np.array([t["eps_std"].get(v, 0.0) for v in values], dtype=float)
        ax.errorbar(x, y, yerr=s, marker="o", ms=4, capsize=3, label=m)
    base = design.base_value(key)
    ax.set_xticks(x, [_label(key, v) + (" (base)" if v == base else "") for v in values],
                  rotation=20 if key == "point" or len(values) > 4 else 0, fontsize=8)
    ax.set_yscale("log")
    ax.set_xlabel(KEY_LABELS.get(key, key))
    ax.set_ylabel("eps_fe = RMS(T_fe - T_fa) / RMS(T_fa)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    out = atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return out


def _factorial_figure(name: str, table, axes, methods: list[str], path: Path) -> Path:
    from crank_slider._io import atomic_savefig

    plt = _plt()
    k1 = axes[0][0]
    rows = list(axes[0][1])
    rest = [k for k, _ in axes[1:]]
    cols = list(dict.fromkeys(tuple(r[k] for k in rest) for _, r in table.iterrows()))
    n = len(methods)
    ncol = min(n, 4)
    nrow = math.ceil(n / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(2.9 * ncol + 1.0, 2.5 * nrow + 0.9),
                            squeeze=False, layout="constrained")
    grids = []
    for m in methods:
        g = np.full((len(rows), len(cols)), math.nan)
        t = table[table["method"] == m]
        for _, r in t.iterrows():
            g[rows.index(r[k1]), cols.index(tuple(r[k] for k in rest))] = r["eps_mean"]
        grids.append(g)
    finite = np.concatenate([g[np.isfinite(g) & (g > 0)] for g in grids] + [np.ones(1)])
    lo, hi = np.log10(finite.min()), np.log10(finite.max())
    for k, (ax, m, g) in enumerate(zip(axs.flat, methods, grids, strict=False)):
        im = ax.imshow(np.log10(np.where(g > 0, g, math.nan)), vmin=lo, vmax=hi,
                       cmap="viridis", aspect="auto")
        for i in range(len(rows)):
            for j in range(len(cols)):
                txt = "failed" if not np.isfinite(g[i, j]) else f"{g[i, j]:.3g}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="w")
        ax.set_title(m, fontsize=9)
        ax.set_yticks(range(len(rows)),
                      [_label(k1, v) for v in rows] if k % ncol == 0 else [], fontsize=7)
        ax.set_xticks(range(len(cols)),
                      [", ".join(_label(x, v) for x, v in zip(rest, c, strict=True))
                       for c in cols], fontsize=7, rotation=30)
        if k % ncol == 0:
            ax.set_ylabel(k1, fontsize=7)
        ax.set_xlabel(", ".join(rest), fontsize=7)
    for ax in list(axs.flat)[n:]:
        ax.axis("off")
    fig.suptitle(f"{name}: eps_fe (colour: log10)", fontsize=10)
    fig.colorbar(im, ax=axs.ravel().tolist(), shrink=0.8, label="log10 eps_fe")
    out = atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return out


# ------------------------------------------------------------ Markdown
def _num(v: float) -> str:
    if not np.isfinite(v):
        return "failed" if v != -math.inf else "-inf"
    a = abs(v)
    if a != 0 and (a >= 1e3 or a < 1e-3):
        return f"{v:.2e}"
    return f"{v:.3f}" if a < 10 else f"{v:.1f}"


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def write_report(df, spec: SweepSpec, out: str | os.PathLike[str], *,
                 title: str = "Method study") -> list[Path]:
    """Write the study's report (module docstring) into ``out``; returns the files.

    Parameters
    ----------
    df : pandas.DataFrame
        The sweep table (:data:`observer.sweep.COLUMNS`) of ``spec``.
    spec : SweepSpec
        The study's spec (``spec.study`` set).
    out : path
        Folder (created); ``summary.md``, ``cases.csv``, ``budget.csv``,
        ``ranking.csv`` and ``figures/`` go there.
    """
    from crank_slider._io import atomic_path, atomic_write_text

    if spec.study is None:
        raise ValueError("write_report needs a study spec (a [study] table)")
    design = spec.study
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    cases = case_table(df, spec)
    methods = _methods(spec, cases)
    written: list[Path] = []

    def csv(frame, name, index):
        with atomic_path(out / name) as tmp:
            frame.to_csv(tmp, index=index)
        written.append(out / name)

    csv(cases, "cases.csv", False)
    budget = error_budget(cases, spec)
    csv(budget, "budget.csv", True)
    rank = ranking(cases, spec)
    csv(rank, "ranking.csv", True)
    oat = one_at_a_time(cases, spec)

    seeds = ", ".join(str(s) for s in spec.seeds)
    base_pt = next(p for p in spec.points if p.name == design.point)
    base_settings = ", ".join(f"{k} = {_label(k, design.base_value(k))}" for k in
                              ("row_deg", "lines", "quadrature", "clock_hz",
                               "angle_noise_rad", "graduation_error_rad", "twist_noise_rad",
                               "pressure_phase_deg", "pressure_offset_bar"))
    md = [f"# {title}", "",
          f"Engine `{spec.engine_name}`; methods {', '.join(methods)}; seeds {seeds} "
          f"(every eps_fe below is the mean over them); nominal factor "
          f"{spec.nominal_factors[0]:g} (the observers' nominal model = the description "
          f"times it); {len(cases) // max(len(methods), 1)} cases.", "",
          f"**Base**: point `{base_pt.name}` ({base_pt.rpm:g} rpm, load {base_pt.load:g} N m,"
          f" {base_pt.cycles} cycles, {base_pt.plant} plant), description error "
          f"{design.description_error:g}, sensors: {base_settings}.", "",
          "eps_fe = RMS(T_fe - T_fa) / RMS(T_fa) over the last complete cycle; T_fa is "
          "P-omega on the plant's exact rigid motion with the true engine.", ""]
    nf = len(df) - len(_for_nominal_factor(df, spec))
    if nf:
        md += [f"({nf} rows at other nominal factors are not in this report.)", ""]

    md += ["## Ranking (every case of the study)", ""]
    md += _md_table(["method", "cases", "wins", "median rank", "median eps_fe", "worst eps_fe",
                     "failed cases"],
                    [[m, str(int(r.cases)), str(int(r.wins)), f"{r.median_rank:.1f}",
                      _num(r.median_eps), _num(r.worst_eps), str(int(r.failed_cases))]
                     for m, r in rank.iterrows()])
    md += ["", "## Error budget: what each change adds to the base's eps_fe", "",
           "First row: eps_fe at the base. Other rows: eps_fe(case) - eps_fe(base), "
           "one change at a time (negative: the change helps).", ""]
    md += _md_table(["case", *methods],
                    [[c, *[_num(float(r[m])) for m in methods]] for c, r in budget.iterrows()])
    md += ["", "## One condition at a time", ""]
    for key, t in oat.items():
        fig = _oat_figure(key, t, design, methods, out / "figures" / f"oat_{key}.png")
        written.append(fig)
        md += [f"### {KEY_LABELS.get(key, key)}", "",
               f"![eps_fe against {key}](figures/{fig.name})", ""]
        vals = list(dict.fromkeys(t["value"]))
        rows = []
        for v in vals:
            cells = []
            for m in methods:
                r = t[(t["value"] == v) & (t["method"] == m)]
                if not len(r):
                    cells.append("")
                    continue
                r = r.iloc[0]
                s = _num(r.eps_mean)
                if r.seeds > 1 and np.isfinite(r.eps_mean):
                    # a spread below 1e-9 of the mean is round-off (seed-free records)
                    sd = r.eps_std if r.eps_std > 1e-9 * abs(r.eps_mean) else 0.0
                    s += f" +- {_num(sd)}"
                if r.failed:
                    s += f" ({int(r.failed)} failed)"
                cells.append(s)
            rows.append([_label(key, v) + (" (base)" if v == design.base_value(key) else ""),
                         *cells])
        md += _md_table([key, *methods], rows) + [""]
    if design.factorials:
        md += ["## Factorials", ""]
    for j, (name, axes) in enumerate(design.factorials):
        t = factorial_table(cases, spec, j)
        fig = _factorial_figure(name, t, axes, methods,
                                out / "figures" / f"factorial_{_slug(name)}.png")
        written.append(fig)
        keys = [k for k, _ in axes]
        md += [f"### {name} ({' x '.join(keys)})", "", f"![{name}](figures/{fig.name})", ""]
        rows = []
        for _, g in t.groupby(keys, sort=False):
            first = g.iloc[0]
            rows.append([*[_label(k, first[k]) for k in keys],
                         *[_num(float(g[g["method"] == m]["eps_mean"].iloc[0]))
                           if (g["method"] == m).any() else "" for m in methods]])
        md += _md_table([*keys, *methods], rows) + [""]
    fails = cases.groupby("method")["failed"].sum()
    if fails.sum():
        md += ["## Failures", "",
               "Rows with an error or no number (left out of the means): "
               + ", ".join(f"{m} {int(fails[m])}" for m in methods if fails.get(m, 0)), ""]
    written.append(atomic_write_text(out / "summary.md", "\n".join(md)))
    return written
