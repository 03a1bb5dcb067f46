"""``crank-slider view``: the engine in 3D, a self-contained looping HTML animation."""

from __future__ import annotations

import math

from ._common import (
    RunFailed,
    add_common_options,
    check_interrupted,
    check_option,
    load_params,
    open_output,
    stage,
    state_line,
    write_settings,
)

NAME = "view"
HELP = "animate the engine in 3D (self-contained HTML)"

#: Seconds of playback per crank revolution of the animation.
PLAYBACK_S_PER_REV = 4.0


def add_arguments(p) -> None:
    add_common_options(p, rigid=True)
    p.add_argument("--rpm", type=float, default=700.0, help="speed in rpm, 50-10000 (700)")
    p.add_argument("--revolutions", type=float, default=1.0, help="revolutions, (0, 20] (1)")
    p.add_argument("--magnification", type=float, default=1.0,
                   help="magnification of the elastic deflections, 1-1e4 (1)")


def animation(params, path, *, magnification: float, revolutions: float, rpm: float,
              elastic: bool, args=None):
    """Simulate ``revolutions`` from ``rpm`` and write a looping animation to ``path``.

    Playback is :data:`PLAYBACK_S_PER_REV` seconds per revolution, looping
    for as long as the page is open.
    """
    from crank_slider import CrankSlider, simulate
    from crank_slider.viewer import EngineViewer

    plant = CrankSlider(params, elastic=elastic)
    w0 = rpm * math.pi / 30
    if args is not None:
        stage(args, f"simulating {revolutions:g} revolution(s) of the "
                    f"{'elastic' if elastic else 'rigid'} plant")
    res = simulate(plant, (0.0, revolutions * 2 * math.pi / w0), theta_dot0=w0,
                   output_step_deg=2.0)
    check_interrupted()
    if not res.success:
        raise RunFailed(f"simulation failed: {res.message} ({state_line(res)})")
    if args is not None:
        stage(args, "starting the meshcat server (localhost) and recording the animation")
    speed = (2 * math.pi / w0) / PLAYBACK_S_PER_REV
    with EngineViewer(plant, magnification=magnification) as viewer:
        viewer.play(res, speed=speed, fps=30, repetitions=math.inf)
        viewer.export_html(path)
    return path


def run(args) -> int:
    params = load_params(args.params)
    rpm = check_option("--rpm", args.rpm)
    revolutions = check_option("--revolutions", args.revolutions)
    magnification = check_option("--magnification", args.magnification)
    out = open_output(args)
    with out:
        animation(params, out.file("animation.html"), magnification=magnification,
                  revolutions=revolutions, rpm=rpm, elastic=args.elastic, args=args)
        write_settings(out.file("settings.toml"), params, NAME,
                       {"rpm": rpm, "revolutions": revolutions,
                        "magnification": magnification,
                        "plant": "elastic" if args.elastic else "rigid"},
                       {"success": True, "message": "completed"})
        check_interrupted()
        folder = out.commit()
    print(f"wrote {folder}/animation.html (open it in a browser; no server needed)")
    return 0
