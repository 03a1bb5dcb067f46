"""Time the per-call cost of the friction and gas models at one state.

The simulator's right-hand side evaluates, once per call and with scalar
arguments, ``friction_components`` and a gas model's ``__call__``. Scalars
now take a plain-Python fast path; arrays keep the numpy/scipy path. This
script times, in one process and over states spread through a cycle
(inside and outside the ring window, near piston reversal):

* ``numpy 0-d``: the numpy/scipy path called with the same Python floats,
  i.e. exactly what a scalar call ran before the fast path (the private
  ``_array_components`` and ``_array_eval`` are that path);
* ``1-elem array``: the public call with 1-element arrays (numpy path);
* ``scalar``: the public call with Python floats (the fast path);

checks that the fast path gives the numbers of the numpy path and prints a
table, with the ratio ``numpy 0-d / scalar``.

A second table times the force part of the plants' right-hand side
(``PlantODE.evaluate``) per call, for the rigid, full elastic and reduced
("modal") plants under the default forcing (firing Wiebe gas, friction, a
constant load):

* ``python``: the force part as it ran before the compiled kernels (the
  forcing's ``pressure`` and ``load_torque``, ``friction_components``' scalar
  path, the numpy assembly of ``applied_forces``), restated below as the
  baseline and checked to give the kernel's numbers;
* ``kernel``: the compiled ``force_kernels.plant_forces`` as
  ``PlantODE.evaluate`` calls it;

and the whole ``evaluate`` (kinematics, forces, accelerations) with each,
wall and CPU time (best of `repeat`), ratios python / kernel. A third table
runs ``simulate`` with its defaults (1432 rpm, firing, friction, load 12 N m)
with the kernel and with the baseline force part swapped in (best of three,
wall and CPU real-time factors): one cycle for the rigid plant, 90 deg for
the elastic ones (``--simulate`` off with ``--no-simulate``).

Run as ``python benchmarks/bench_forces.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import math
import timeit
from collections.abc import Callable

import numpy as np

from crank_slider import friction
from crank_slider.friction import FrictionParameters, friction_components
from crank_slider.gas import GasPressureTable, WiebeDieselPressure

GEOMETRY = (0.086, 0.045, 0.034)  # bore, journal diameter, crank radius [m]
ROD = 0.034 / 0.3375  # connecting-rod length [m]


def _states(n: int = 64) -> list[tuple[float, float, float, float]]:
    """(theta, theta_dot, piston velocity, pressure difference) over one cycle."""
    rng = np.random.default_rng(0)
    theta = np.linspace(0.0, 4.0 * math.pi, n, endpoint=False)
    r = GEOMETRY[2]
    s = np.sin(theta)
    dx = -r * s - r * r * s * np.cos(theta) / np.sqrt(ROD * ROD - (r * s) ** 2)
    w = 150.0 + rng.normal(0.0, 5.0, n)
    w[::16] = rng.normal(0.0, 1.0, w[::16].size)  # a few near standstill
    pressure = 1e5 + 6e6 * np.exp(-(((theta - 2.0 * np.pi - 0.1) / 0.3) ** 2))
    return [
        (float(a), float(b), float(c), float(d))
        for a, b, c, d in zip(theta, w, dx * w, pressure, strict=True)
    ]


def _per_call_us(run: Callable[[], object], calls: int, repeat: int) -> float:
    """Best of `repeat` timings of `run` (which makes `calls` calls), in us per call."""
    number = max(1, int(0.2 / max(timeit.timeit(run, number=1), 1e-9)))
    best = min(timeit.repeat(run, number=number, repeat=repeat)) / number
    return best / calls * 1e6


def _rel_dev(a: float, b: float) -> float:
    """Relative deviation, or the absolute one for values below 1 (near 0)."""
    return abs(a - b) / max(abs(a), abs(b), 1.0)


def bench_friction(repeat: int) -> tuple[float, float, float, float]:
    params = FrictionParameters()
    d, d1, r = GEOMETRY
    states = _states()
    arrays = [tuple(np.array([x]) for x in st) for st in states]

    def old_path() -> None:
        for th, w, v, p in states:
            friction._array_components(params, d, d1, r, th, w, v, p)

    def public(inputs) -> None:
        for th, w, v, p in inputs:
            friction_components(params, bore=d, journal_diameter=d1, crank_radius=r, theta=th,
                                theta_dot=w, piston_velocity=v, pressure=p)

    def one_element() -> None:
        public(arrays)

    def new() -> None:
        public(states)

    dev = 0.0
    for th, w, v, p in states:
        fast = friction_components(
            params,
            bore=d,
            journal_diameter=d1,
            crank_radius=r,
            theta=th,
            theta_dot=w,
            piston_velocity=v,
            pressure=p,
        )
        ref = friction._array_components(params, d, d1, r, th, w, v, p)
        dev = max(dev, *(_rel_dev(a, b) for a, b in zip(fast, ref, strict=True)))
    n = len(states)
    return (
        _per_call_us(old_path, n, repeat),
        _per_call_us(one_element, n, repeat),
        _per_call_us(new, n, repeat),
        dev,
    )


def bench_gas(
    model: Callable[[object], object], table: GasPressureTable, nu: int, repeat: int
) -> tuple[float, float, float, float]:
    """`model` is the public callable, `table` the table it evaluates (order `nu`)."""
    rng = np.random.default_rng(1)
    angles = [float(t) for t in rng.uniform(-4.0 * math.pi, 12.0 * math.pi, 64)]
    arrays = [np.array([t]) for t in angles]

    def old_path() -> None:
        for t in angles:
            table._array_eval(t, nu)

    def one_element() -> None:
        for t in arrays:
            model(t)

    def new() -> None:
        for t in angles:
            model(t)

    dev = max(_rel_dev(model(t), table._array_eval(t, nu)) for t in angles)
    n = len(angles)
    return (
        _per_call_us(old_path, n, repeat),
        _per_call_us(one_element, n, repeat),
        _per_call_us(new, n, repeat),
        dev,
    )


def _python_force_part(plant, forcing, t, q, v, kin):
    """The force part of PlantODE.evaluate before the compiled kernels (the baseline)."""
    c_idx, c_w = plant.crank_projection()
    p_gas = forcing.pressure(float(kin.angles[-1]))
    t_load = forcing.load_torque(t, float(c_w @ q[c_idx]), float(c_w @ v[c_idx]))
    fric, f_piston, torques = plant._applied_scalars_python(kin, v, p_gas, t_load,
                                                            forcing.friction)
    springs, damping = plant._elastic_forces(q, v)
    tau = springs + damping + kin.jz.T @ torques
    tau[plant.i_piston] += f_piston
    w = kin.jz @ v
    v_p = float(v[plant.i_piston])
    w_half = 0.5 * (w[1] + w[2])
    power = np.array([-p_gas * plant.params.piston_area * v_p, -t_load * w[3],
                      fric.ring_boundary * v_p, fric.ring_viscous * v_p, fric.skirt * v_p,
                      fric.valve_train * w[0], fric.auxiliaries * w_half,
                      fric.loaded_bearings * w_half, float(damping @ v)])
    return tau, power


def _per_call(run: Callable[[], object], calls: int, repeat: int) -> tuple[float, float]:
    """(wall, CPU) us per call, each the best of `repeat`."""
    import time

    number = max(1, int(0.2 / max(timeit.timeit(run, number=1), 1e-9)))
    walls, cpus = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(number):
            run()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return min(walls) / number / calls * 1e6, min(cpus) / number / calls * 1e6


def _bench_plant(plant, repeat: int) -> tuple:
    """(nv, forces py, forces kernel, evaluate py, evaluate kernel, max dev) of one plant."""
    from crank_slider.dynamics import Forcing, PlantODE

    params = plant.params
    forcing = Forcing(WiebeDieselPressure.for_engine(params), params.crankcase_pressure, 12.0,
                      True)
    ode = PlantODE(plant, forcing)
    rng = np.random.default_rng(2)
    states = []
    for th in np.linspace(0.0, 4.0 * math.pi, 8, endpoint=False):
        q, v = plant.initial_state(float(th), float(150.0 + rng.normal(0.0, 5.0)))
        states.append((float(rng.uniform(0.0, 0.1)), q, v, plant.station_kinematics(q)))
    dev = 0.0
    for t, q, v, kin in states:
        tau0, pw0 = _python_force_part(plant, forcing, t, q, v, kin)
        plant.station_kinematics(q)
        _, pw1 = ode.evaluate(t, q, v)[:2]
        tau1 = plant.applied_forces(q, v, forcing.pressure(float(kin.angles[-1])), 12.0,
                                    kinematics=kin)[0]
        dev = max(dev, float(np.max(np.abs(tau1 - tau0)) / np.max(np.abs(tau0))),
                  float(np.max(np.abs(pw1 - pw0)) / np.max(np.abs(pw0))))
    cf = ode._compiled
    k_idx, k, c_mat, c_idx, c_w = plant.force_arrays()
    kern = ode._plant_forces
    s_out, tau_out, p_out = np.empty(14), np.empty(plant.nv), np.empty(9)

    def py_forces() -> None:
        for t, q, v, kin in states:
            _python_force_part(plant, forcing, t, q, v, kin)

    def kernel_forces() -> None:
        for t, q, v, kin in states:
            kern(cf.consts, cf.gas_tab, t, np.ascontiguousarray(q), np.ascontiguousarray(v),
                 np.ascontiguousarray(kin.jz), kin.angles, c_idx, c_w, k_idx, k, c_mat,
                 plant.i_piston, s_out, tau_out, p_out)

    def py_evaluate() -> None:
        for t, q, v, _ in states:
            kin = plant.station_kinematics(q)
            tau, _ = _python_force_part(plant, forcing, t, q, v, kin)
            plant.accelerations(q, v, tau, kinematics_ready=plant.elastic)

    def kernel_evaluate() -> None:
        for t, q, v, _ in states:
            ode.evaluate(t, q, v)

    n = len(states)
    return (plant.nv, _per_call(py_forces, n, repeat), _per_call(kernel_forces, n, repeat),
            _per_call(py_evaluate, n, repeat), _per_call(kernel_evaluate, n, repeat), dev)


def bench_rhs(repeat: int) -> list[tuple]:
    """Per-call force part and whole evaluate, python baseline against the kernel."""
    from crank_slider import CrankSlider, EngineParameters

    params = EngineParameters()
    rows = []
    for label, kw in (("rigid", {"elastic": False}), ("elastic", {}),
                      ("modal", {"reduction": "modal"})):
        rows.append((label, *_bench_plant(CrankSlider(params, **kw), repeat)))
    return rows


def _simulate_rtf(plant, span: float, python_forces: bool, runs: int = 3
                  ) -> tuple[float, float, int]:
    """(wall, CPU real-time factor, right-hand sides) of ``simulate`` with its defaults,
    best of `runs`; ``python_forces``: the baseline force part in place of the kernel."""
    import time
    from unittest import mock

    from crank_slider import dynamics
    from crank_slider import simulate as run
    from crank_slider.force_kernels import ForcingNotCompilable

    def no_kernel(plant, forcing):
        raise ForcingNotCompilable("benchmark baseline")

    def baseline_forces(self, t, q, v, kin):
        f = self.forcing
        c_idx, c_w = self.plant.crank_projection()
        p_gas = f.pressure(float(kin.angles[-1]))
        t_load = f.load_torque(t, float(c_w @ q[c_idx]), float(c_w @ v[c_idx]))
        tau, power = _python_force_part(self.plant, f, t, q, v, kin)
        return tau, power, p_gas, t_load, None

    best = (0.0, 0.0, 0)
    for _ in range(runs):
        with mock.patch.object(dynamics, "compile_forcing",
                               no_kernel if python_forces else dynamics.compile_forcing), \
                mock.patch.object(dynamics.PlantODE, "_python_forces",
                                  baseline_forces if python_forces
                                  else dynamics.PlantODE._python_forces):
            w0, c0 = time.perf_counter(), time.process_time()
            res = run(plant, (0.0, span), theta_dot0=150.0, load=12.0)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        if not res.success:
            raise RuntimeError(res.message)
        rtf = (span / wall, span / cpu, int(res.stats.get("nfev", 0)))
        best = max(best, rtf)
    return best


def bench_simulate() -> list[tuple]:
    from crank_slider import CrankSlider, EngineParameters

    params = EngineParameters()
    cycle = 4.0 * math.pi / 150.0
    rows = []
    for label, kw, span in (("rigid", {"elastic": False}, cycle),
                            ("elastic", {}, cycle / 8), ("modal", {"reduction": "modal"},
                                                         cycle / 8)):
        plant = CrankSlider(params, **kw)
        rows.append((label, span, _simulate_rtf(plant, span, True),
                     _simulate_rtf(plant, span, False)))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timing repeats (best is kept)")
    parser.add_argument("--no-simulate", action="store_true", help="skip the simulate table")
    args = parser.parse_args()
    repeat = args.repeat

    wiebe = WiebeDieselPressure()
    deg = np.arange(0.0, 720.0, 0.5)
    table = GasPressureTable(deg, 2e5 + 1e5 * np.cos(np.deg2rad(deg) / 2.0))
    rows = [
        ("friction_components", *bench_friction(repeat)),
        ("WiebeDieselPressure()", *bench_gas(wiebe, wiebe.table, 0, repeat)),
        ("WiebeDieselPressure.derivative", *bench_gas(wiebe.derivative, wiebe.table, 1, repeat)),
        ("GasPressureTable() (1440 nodes)", *bench_gas(table, table, 0, repeat)),
        ("GasPressureTable.derivative", *bench_gas(table.derivative, table, 1, repeat)),
    ]
    head = f"{'call':32s} {'numpy 0-d us':>13s} {'1-elem us':>10s} {'scalar us':>10s}"
    head += f" {'ratio':>6s} {'max dev':>9s}"
    print(head)
    print("-" * len(head))
    for name, t_old, t_one, t_new, dev in rows:
        print(
            f"{name:32s} {t_old:13.2f} {t_one:10.2f} {t_new:10.2f} {t_old / t_new:6.1f} {dev:9.1e}"
        )
    print(
        "ratio = numpy 0-d / scalar; max dev = largest |fast - numpy| / max(|numpy|, 1)"
        " over the timed states"
    )
    print()
    head = (f"{'plant':8s} {'nv':>3s} {'forces py us':>13s} {'kernel us':>10s} {'ratio':>6s}"
            f" {'evaluate py us':>15s} {'kernel us':>10s} {'ratio':>6s} {'max dev':>8s}")
    print(head + "   (wall; CPU in brackets)")
    print("-" * len(head))
    for label, nv, f_py, f_k, e_py, e_k, dev in bench_rhs(repeat):
        print(f"{label:8s} {nv:3d} {f_py[0]:13.2f} {f_k[0]:10.2f} {f_py[0] / f_k[0]:6.1f}"
              f" {e_py[0]:15.2f} {e_k[0]:10.2f} {e_py[0] / e_k[0]:6.2f} {dev:8.1e}"
              f"   [{f_py[1]:.1f} / {f_k[1]:.1f}; {e_py[1]:.1f} / {e_k[1]:.1f}]")
    print("forces: the force part of PlantODE.evaluate per call; evaluate: the whole call;"
          " max dev = largest |kernel - python| / max |python| of tau and power")
    if args.no_simulate:
        return
    print()
    print(f"{'plant':8s} {'span s':>8s} {'python RTF wall/CPU':>20s} {'kernel RTF wall/CPU':>20s}"
          f" {'ratio wall/CPU':>15s} {'nfev py/kernel':>15s}")
    for label, span, (pw, pc, pn), (kw_, kc, kn) in bench_simulate():
        print(f"{label:8s} {span:8.4f} {pw:9.4f} / {pc:8.4f} {kw_:9.4f} / {kc:8.4f}"
              f" {kw_ / pw:7.2f} / {kc / pc:5.2f} {pn:7d} / {kn:6d}")
    print("simulate(plant, (0, span), theta_dot0=150, load=12) with its defaults, best of 3;"
          " RTF = simulated / wall (CPU) time")


if __name__ == "__main__":
    main()
