"""``crank-slider simulate``: the plant from a crank speed, written as CSV, figure, npz."""

from __future__ import annotations

import math

from crank_slider._io import atomic_path

from ._common import (
    RunFailed,
    add_common_options,
    atomic_savefig,
    check_interrupted,
    check_option,
    load_params,
    open_output,
    stage,
    state_line,
    write_csv,
    write_settings,
)

NAME = "simulate"
HELP = "simulate the plant from a crank speed"


def add_arguments(p) -> None:
    add_common_options(p, rigid=True)
    p.add_argument("--rpm", type=float, default=700.0,
                   help="initial speed in rpm, 50-10000 (700)")
    p.add_argument("--cycles", type=float, default=2.0,
                   help="engine cycles of 720 deg, (0, 100] (2)")
    p.add_argument("--load", type=float, default=0.0,
                   help="constant load torque in N m, -1000-1000, positive resists (0)")
    p.add_argument("--no-gas", action="store_true", help="no gas force")


def _figure(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
    try:
        res.plot(("theta_dot", "p_gas", "T_f"), ax=ax)
        fig.tight_layout()
        atomic_savefig(fig, path, dpi=110)
    finally:
        plt.close(fig)


def run(args) -> int:
    from crank_slider import CrankSlider
    from crank_slider.events import crank_angle_event
    from crank_slider.simulate import simulate

    params = load_params(args.params)
    rpm = check_option("--rpm", args.rpm)
    cycles = check_option("simulate --cycles", args.cycles)
    load = check_option("--load", args.load)
    out = open_output(args)
    with out:
        gas = None if args.no_gas else "default"
        w0 = rpm * math.pi / 30
        # --cycles is crank angle: the run ends on an angle event at 720 deg x
        # cycles; the time span only bounds it (the engine may slow, to half
        # its initial speed on average; a stall is reported as a failure)
        t_end = 2.0 * cycles * 4 * math.pi / w0
        kind = "elastic" if args.elastic else "rigid"
        stage(args, f"building the {kind} plant")
        plant = CrankSlider(params, elastic=args.elastic)
        stage(args, f"simulating {cycles:g} engine cycle(s) from {rpm:g} rpm, load {load:g} N m")
        end = crank_angle_event(plant, 4 * math.pi * cycles, terminal=True, direction=1)
        res = simulate(plant, (0.0, t_end), theta_dot0=w0, load=load, gas=gas,
                       progress=not args.quiet, events=[end])
        reached = bool(res.success and len(res.t_events[0]))
        if res.success and not reached:
            raise RunFailed(f"the engine covered {math.degrees(res.theta[-1]):.0f} of the "
                            f"{720 * cycles:g} deg asked in {t_end:.3g} s (it slowed below "
                            f"half its initial speed on average); {state_line(res)}")
        check_interrupted()
        stage(args, "writing the results")
        write_csv(out.file("simulation.csv"), res.t, res.signals)
        _figure(res, out.file("simulation.png"))
        with atomic_path(out.file("simulation.npz")) as tmp:
            res.save(tmp)  # its own temp file inside; atomic_path sets the mode (0644)
        settings = {"rpm": rpm, "cycles": cycles, "load_N_m": load, "plant": kind,
                    "gas": gas or "none", "t_limit_s": t_end, "end": "720 deg x cycles"}
        write_settings(out.file("settings.toml"), params, NAME, settings,
                       {"success": bool(res.success), "message": res.message})
        check_interrupted()
        folder = out.commit()
    if not res.success:
        raise RunFailed(f"simulation failed: {res.message} ({state_line(res)}); "
                        f"results up to there in {folder}")
    print(f"{res.message}: {len(res.t)} samples, speed {res.theta_dot[0]:.1f} -> "
          f"{res.theta_dot[-1]:.1f} rad/s; wrote {folder}/ (simulation.csv, .png, .npz, "
          f"settings.toml)")
    return 0
