"""The ``crank-slider`` command line.

It composes both packages, so it lives on the observer side (``crank_slider``
never imports ``observer``). Options are in engineering units (rpm, degrees,
bar, N m); results go to a folder as CSV data plus figures. Bad input exits
with status 2 and a one-line reason.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

__all__ = ["main"]

class CliError(Exception):
    """Bad input: reported as one line, exit status 2."""


def _params(path):
    from crank_slider import EngineParameters

    if path is None:
        return EngineParameters.default()
    p = Path(path)
    if not p.is_file():
        raise CliError(f"--params: no such file: {p}")
    return EngineParameters.from_toml(p)


def _positive(name, value, unit):
    if not (math.isfinite(value) and value > 0):
        raise CliError(f"{name} must be a finite number > 0 {unit}, got {value}")
    return value


def _run(params, *, rpm, cycles, load, elastic, gas, progress):
    from crank_slider import CrankSlider
    from crank_slider.simulate import simulate

    w0 = rpm * math.pi / 30
    plant = CrankSlider(params, elastic=elastic)
    t_end = cycles * 4 * math.pi / w0
    return simulate(plant, (0.0, t_end), theta_dot0=w0, load=load, gas=gas,
                    progress=progress)


def _write_run(res, out: Path, stem: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    csv = out / f"{stem}.csv"
    tmp = out / f".{stem}.csv.tmp"
    res.to_pandas().to_csv(tmp)
    tmp.replace(csv)
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
    res.plot(("theta_dot", "p_gas", "T_f"), ax=ax)
    ax[0].set_ylabel("crank speed (rad/s)")
    ax[1].set_ylabel("p_gas (Pa)")
    ax[2].set_ylabel("T_f (N m)")
    fig.tight_layout()
    png = out / f"{stem}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return [csv, png]


def cmd_simulate(args) -> int:
    params = _params(args.params)
    _positive("--rpm", args.rpm, "rpm")
    _positive("--cycles", args.cycles, "cycles")
    gas = None if args.no_gas else "default"
    res = _run(params, rpm=args.rpm, cycles=args.cycles, load=args.load,
               elastic=args.elastic, gas=gas, progress=not args.quiet)
    files = _write_run(res, Path(args.out), "simulation")
    res.save(Path(args.out) / "simulation.npz")
    print(f"{res.message}: {len(res.t)} samples, speed {res.theta_dot[0]:.1f} -> "
          f"{res.theta_dot[-1]:.1f} rad/s; wrote {', '.join(str(f) for f in files)}")
    return 0 if res.success else 1


def _case_outputs(res, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".case{res.case}.csv.tmp"
    res.to_pandas().to_csv(tmp)
    tmp.replace(out / f"case{res.case}.csv")


def _animation(params, out: Path, *, magnification: float, revolutions: float, rpm: float,
               elastic: bool, name: str) -> Path:
    from crank_slider import CrankSlider, simulate
    from crank_slider.viewer import EngineViewer

    plant = CrankSlider(params, elastic=elastic)
    w0 = rpm * math.pi / 30
    res = simulate(plant, (0.0, revolutions * 2 * math.pi / w0), theta_dot0=w0,
                   output_step_deg=2.0)
    path = out / name
    with EngineViewer(plant, magnification=magnification) as viewer:
        viewer.play(res, speed=0.1, fps=30)
        viewer.export_html(path)
    return path


def cmd_observe(args) -> int:
    from .cases import run_case
    from .report import table_markdown, write_report

    params = _params(args.params)
    if args.case not in (1, 2):
        raise CliError(f"--case must be 1 or 2, got {args.case}")
    _positive("--cycles", args.cycles, "cycles")
    if args.cycles < 1:
        raise CliError(f"--cycles must be >= 1 engine cycle, got {args.cycles}")
    _positive("--nominal-factor", args.nominal_factor, "")
    gain_options = {}
    if args.bandwidth is not None:
        _positive("--bandwidth", args.bandwidth, "rad/s")
        gain_options["bandwidth"] = args.bandwidth
    res = run_case(args.case, params=params, cycles=args.cycles,
                   nominal_factor=args.nominal_factor, progress=not args.quiet,
                   **gain_options)
    out = Path(args.out)
    _case_outputs(res, out)
    write_report({args.case: res}, out, area=params.piston_area)
    print(table_markdown({args.case: res}))
    print(f"wrote {out}/")
    return 0


def cmd_reproduce(args) -> int:
    from .cases import CASES, run_case, simulate_case_plant
    from .report import table_markdown, write_report

    params = _params(args.params)
    if not (math.isfinite(args.cycles) and args.cycles >= 1):
        raise CliError(f"--cycles must be >= 1 engine cycle, got {args.cycles}")
    out = Path(args.out)
    results, exact, operating = {}, {}, {}
    for case in (1, 2):
        record = simulate_case_plant(case, params=params, cycles=args.cycles,
                                     progress=not args.quiet)
        results[case] = run_case(case, record=record)
        exact[case] = run_case(case, record=record, nominal_factor=1.0)
        # kbar placed on the nominal model linearised at the case's initial
        # speed instead of x_r = 0 (the option; both reported)
        operating[case] = run_case(case, record=record,
                                   linearize_at=CASES[case]["theta_dot0"])
        _case_outputs(results[case], out)
    variants = {"T_fe (kbar linearised at the initial speed)": operating}
    anim = None
    if not args.no_animation:
        anim = _animation(params, out, magnification=200.0, revolutions=1.0, rpm=700.0,
                          elastic=True, name="animation_case1.html").name
    write_report(results, out, area=params.piston_area, exact_nominal=exact, animation=anim,
                 variants=variants)
    print(table_markdown(results, exact, variants))
    print(f"wrote {out}/ (report.html, table.md, figures, case CSV files)")
    return 0


def cmd_view(args) -> int:
    params = _params(args.params)
    _positive("--rpm", args.rpm, "rpm")
    _positive("--revolutions", args.revolutions, "revolutions")
    if not (math.isfinite(args.magnification) and args.magnification >= 1):
        raise CliError(f"--magnification must be >= 1, got {args.magnification}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = _animation(params, out, magnification=args.magnification,
                      revolutions=args.revolutions, rpm=args.rpm, elastic=args.elastic,
                      name="animation.html")
    print(f"wrote {path} (open it in a browser; no server needed)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="crank-slider", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("--params", help="engine parameter file (TOML, SI units)")
        p.add_argument("--out", default="results", help="output folder (default: results)")
        p.add_argument("--rigid", dest="elastic", action="store_false",
                       help="use the rigid plant (default: the elastic one)")
        p.add_argument("--quiet", action="store_true", help="no progress bar")

    s = sub.add_parser("simulate", help="simulate the plant from a crank speed")
    common(s)
    s.add_argument("--rpm", type=float, default=700.0, help="initial speed in rpm (700)")
    s.add_argument("--cycles", type=float, default=2.0, help="engine cycles of 720 deg (2)")
    s.add_argument("--load", type=float, default=0.0, help="constant load torque in N m (0)")
    s.add_argument("--no-gas", action="store_true", help="no gas force")
    s.set_defaults(func=cmd_simulate)

    o = sub.add_parser("observe", help="one of the paper's cases: plant, observer, P-omega")
    common(o)
    o.add_argument("--case", type=int, default=1, help="1 (700 rpm) or 2 (1432 rpm)")
    o.add_argument("--cycles", type=float, default=4.0, help="engine cycles (4)")
    o.add_argument("--nominal-factor", type=float, default=0.8,
                   help="nominal model parameters / engine parameters (0.8: 20 %% low)")
    o.add_argument("--bandwidth", type=float, default=None,
                   help="observer's Luenberger bandwidth in rad/s "
                        "(default: observer.design_gains', 2e4)")
    o.set_defaults(func=cmd_observe)

    r = sub.add_parser("reproduce", help="run the paper's two cases and write the results")
    common(r)
    r.add_argument("--cycles", type=float, default=4.0, help="engine cycles per case (4)")
    r.add_argument("--no-animation", action="store_true", help="skip the 3D animation")
    r.set_defaults(func=cmd_reproduce)

    v = sub.add_parser("view", help="animate the engine in 3D (self-contained HTML)")
    common(v)
    v.add_argument("--rpm", type=float, default=700.0, help="speed in rpm (700)")
    v.add_argument("--revolutions", type=float, default=1.0, help="revolutions (1)")
    v.add_argument("--magnification", type=float, default=1.0,
                   help="magnification of the elastic deflections (>= 1)")
    v.set_defaults(func=cmd_view)
    return ap


def main(argv: list[str] | None = None) -> int:
    from crank_slider import ParameterError
    from crank_slider.simulate import SimulationError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CliError, ParameterError, SimulationError, ValueError) as exc:
        print(f"crank-slider {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
