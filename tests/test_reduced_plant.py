"""The reduced elastic plant (component-mode reduction of the same Pinocchio model).

Checked against independent references: the full plant's own constrained
dynamics (Pinocchio's ``constraintDynamics``) when the basis spans every
joint, the restricted equations of motion assembled from ``crba`` / ``nle``
and the closure Jacobian, energy balances, closure residuals, and the full
lumped plant's coupled frequencies and signals.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import pickle

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters, simulate
from crank_slider.dynamics import coupled_modes
from crank_slider.events import crank_angle_event
from crank_slider.integrators import FixedStepRK4
from crank_slider.plant import FRICTION_TERMS
from crank_slider.reduction import ModalReduction, reduced_dynamics

P0 = EngineParameters.default()


@pytest.fixture(scope="module")
def full():
    return CrankSlider(P0)


@pytest.fixture(scope="module")
def reduced():
    # the exact form (the restricted equations on the lumped tree); the default form
    # is "auto" (floating on this basis): the `floating` fixture below
    return CrankSlider(P0, reduction=ModalReduction(form="exact"))


def _random_state(plant, rng, theta=0.7, speed=150.0, defl=1e-4):
    """A consistent state in the plant's subspace with random deflections and rates."""
    b = plant.basis
    q, _ = plant.assemble(theta, speed)
    z = b.T_pinv @ q
    z[b.independent[1:]] += defl * rng.normal(size=b.independent.size - 1)
    q = plant.project_position(b.T @ z)
    zd = np.zeros(b.nr)
    zd[b.independent] = 50.0 * rng.normal(size=b.independent.size)
    zd[b.independent[0]] = speed
    return q, plant.project_velocity(q, b.T @ zd)


def test_default_is_full_and_bad_reduction_is_refused(full, reduced):
    assert full.reduction is None and full.basis is None
    assert CrankSlider(P0, reduction="modal").reduction == ModalReduction()
    assert ModalReduction().kernel_form == "floating"
    assert np.array_equal(CrankSlider(P0, reduction="modal").basis.T, reduced.basis.T)
    # default: 5 crank modes and the crank-pin static shape, no rod mode (its 4.1 kHz
    # bending mode is above the 3 kHz to resolve); rod_modes=1 adds it before the shape
    assert reduced.basis.names[-2:] == ("crank_mode_5", "static_pin_1")
    assert "rod_mode_1" not in reduced.basis.names
    with_rod = CrankSlider(P0, reduction=ModalReduction(rod_modes=1))
    assert with_rod.basis.names[-3:] == ("crank_mode_5", "rod_mode_1", "static_pin_1")
    with pytest.raises(ValueError, match="reduction must be None, 'modal'"):
        CrankSlider(P0, reduction="guyan")
    with pytest.raises(ValueError, match="elastic plant only"):
        CrankSlider(P0, elastic=False, reduction="modal")
    with pytest.raises(ValueError, match=r"crank_modes must be an integer in \[1, 64\]"):
        ModalReduction(crank_modes=0)
    with pytest.raises(ValueError, match="rod_modes must be at most 3"):
        CrankSlider(P0, reduction=ModalReduction(rod_modes=4))


def test_complete_basis_reproduces_pinocchio_constraint_dynamics(full):
    # every crankshaft and rod mode: T is square and invertible, so the
    # reduced KKT solve must give Pinocchio's constraintDynamics of the full
    # model (independent algorithm) to its accuracy; 1e-7 of the largest
    # acceleration leaves room for the conditioning of the 58 x 58 KKT matrix
    n_crank = full.modes().shapes.shape[0]
    n_rod = full.rod_frequencies_hz.size
    pl = CrankSlider(P0, reduction=ModalReduction(crank_modes=n_crank, rod_modes=n_rod,
                                                  static_correction="none"))
    assert pl.basis.nr == pl.nv
    rng = np.random.default_rng(1)
    q, v = _random_state(pl, rng)
    tau = 10.0 * rng.normal(size=pl.nv)
    a_red, _ = reduced_dynamics(pl, q, v, tau)
    a_full = full.forward_dynamics(q, v, tau).a
    assert np.max(np.abs(a_red - a_full)) < 1e-7 * np.max(np.abs(a_full))


def test_reduced_dynamics_solve_the_restricted_equations(reduced):
    # T^T (M a + h - tau) + (G T)^T lambda = 0 and G a + gamma = 0 with M, h,
    # G, gamma from the plant's own Pinocchio queries (crba, nle, frame
    # Jacobians, classical accelerations), at a random consistent state:
    # round-off of an 18 x 18 solve, 1e-9 of the largest force / acceleration
    rng = np.random.default_rng(2)
    pl = reduced
    q, v = _random_state(pl, rng)
    tau = 10.0 * rng.normal(size=pl.nv)
    sol = pl.forward_dynamics(q, v, tau)
    a = sol.a
    t = pl.basis.T
    assert np.max(np.abs(t @ (pl.basis.T_pinv @ a) - a)) < 1e-12 * np.max(np.abs(a))
    g = pl.closure_jacobian(q)
    eom = t.T @ (pl.mass_matrix(q) @ a + pl.bias_forces(q, v) - tau - g.T @ sol.constraint_forces)
    scale = np.max(np.abs(t.T @ (pl.bias_forces(q, v) - tau)))
    assert np.max(np.abs(eom)) < 1e-9 * scale
    acc = g @ a + pl.closure_drift(q, v)
    assert np.max(np.abs(acc)) < 1e-9 * np.max(np.abs(pl.closure_drift(q, v)))


@pytest.mark.parametrize("rod_modes", [0, 1])
def test_coupled_frequencies_match_the_full_plant(full, reduced, rod_modes):
    # the closed-loop plant linearised at the same state: every reduced mode
    # below 4.2 kHz (5 crank-dominated ones, and the rod's with rod_modes=1)
    # within 0.3 % of the full plant's (the figure; measured 0.09 %
    # worst, the fifth)
    pl = reduced if rod_modes == 0 else CrankSlider(P0, reduction=ModalReduction(rod_modes=1))
    q, _ = full.assemble(0.7, 0.0)
    f_full = np.sqrt(coupled_modes(full, q)[0]) / (2 * np.pi)
    f_red = np.sqrt(coupled_modes(pl, q)[0]) / (2 * np.pi)
    low = f_red[1:][f_red[1:] < 4200.0]
    assert low.size == 5 + rod_modes
    assert np.max(np.abs(low / f_full[1:6 + rod_modes] - 1)) < 3e-3
    # Ritz: a reduced model is stiffer, never softer (Rayleigh quotient)
    assert np.all(low >= f_full[1:6 + rod_modes] * (1 - 1e-9))
    # the highest mode (the static correction's) sets the explicit step
    assert f_red.max() < 5.5e3
    # (the default step is omega_max h = 2 at the highest over the revolution)
    assert pl.reduced_step <= 2.0 / (2 * np.pi * f_red.max())
    assert pl.reduced_step > 0.9 * 2.0 / (2 * np.pi * f_red.max())


def test_crankshaft_modes_are_the_full_plants(full, reduced):
    # the sensors' modal coordinates q1..q4 are defined by the same modes
    a, b = full.modes(), reduced.modes()
    assert np.array_equal(a.frequencies_hz, b.frequencies_hz)
    assert np.array_equal(a.shapes, b.shapes)


def _rebuild_in_child(blob: bytes):
    plant = pickle.loads(blob)
    return plant.basis.T, plant.modes().frequencies_hz, str(plant.reduction)


def test_reduced_plant_pickles_and_rebuilds_in_another_process(reduced):
    # spawn: a fresh interpreter; same description -> same basis and modes to
    # round-off (1e-9 of the largest entry: eigh on the same matrices)
    ctx = mp.get_context("spawn")
    with ctx.Pool(1) as pool:
        t, f, name = pool.apply(_rebuild_in_child, (pickle.dumps(reduced),))
    assert name == str(reduced.reduction)
    assert pickle.loads(pickle.dumps(reduced.description)) == reduced.description
    assert np.max(np.abs(f / reduced.modes().frequencies_hz - 1)) < 1e-12
    assert np.max(np.abs(t - reduced.basis.T)) < 1e-9 * np.max(np.abs(t))


@pytest.mark.parametrize("form", ["exact", "floating"])
def test_energy_conserved_forces_and_damping_off(form):
    # a quarter revolution at 1432 rpm, no gravity, gas, friction, damping:
    # DOP853 at rtol 1e-10 keeps the energy to 1e-6 relative (the full
    # plant's bound) and the closures to 1e-9 m; the default RK4 step keeps
    # it to 1e-5 (4th order at omega_max h = 2: measured 1e-7; the floating
    # form, its own energy: 1.2e-11). DOP853 runs the Python right-hand side,
    # which is the exact form's for both: the floating form runs the RK4 only
    p = P0.replace(gravity=0.0, structural_damping_ratio=0.0)
    pl = CrankSlider(p, reduction=ModalReduction(form=form))
    t_end = 0.25 * 2 * math.pi / 150.0
    runs = (("DOP853", 1e-10, 1e-6), (None, None, 1e-5))
    for method, rtol, tol in runs if form == "exact" else runs[1:]:
        r = simulate(pl, (0.0, t_end), theta_dot0=150.0, gas=None, friction=False,
                     method=method, rtol=rtol, start="zero")
        assert r.success, r.message
        e = r.energy
        assert np.max(np.abs(e - e[0])) / e[0] < tol, method
        assert r.stats["max_constraint_residual"] < 1e-9


@pytest.fixture(scope="module")
def floating():
    return CrankSlider(P0, reduction=ModalReduction(form="floating"))


@pytest.fixture(params=["exact", "floating"])
def any_form(request, reduced, floating):
    """The reduced plant in each form of ModalReduction.form."""
    return reduced if request.param == "exact" else floating


def test_energy_balance_everything_on(any_form):
    # firing, friction, load, gravity, damping, default integrator (RK4):
    # energy changes by the work of every force (both integrated by the same
    # steps) to 1e-5 of the gas work over 40 deg around firing TDC, closures
    # to 1e-9 m (measured 9.82e-6 in both forms: the RK4 step's error, h^4; the
    # floating model alone at a quarter of the step: 1.6e-8)
    w = 150.0
    r = simulate(any_form, (0.0, math.radians(40) / w), theta0=math.radians(350),
                 theta_dot0=w, load=30.0)
    assert r.success and r.stats["method"] == "RK4" and r.stats["compiled"]
    works = sum(r.signals[f"work_{k}"] for k in ("gas", "load", *FRICTION_TERMS, "damping"))
    assert np.max(np.abs(r.energy - r.energy[0] - works)) < 1e-5 * np.max(np.abs(r.work_gas))
    assert r.work_damping[-1] <= 0.0
    assert r.stats["max_constraint_residual"] < 1e-9


def test_rk4_terminal_event_stops_at_the_crank_angle(reduced):
    # a terminal event at 30 deg of crank angle: the run stops there (the
    # event located on the dense output to 1e-9 rad) and the last sample is
    # the event state
    ev = crank_angle_event(reduced, math.radians(30.0))
    r = simulate(reduced, (0.0, math.radians(60) / 150.0), theta_dot0=150.0, events=ev)
    assert r.status == 1
    assert r.theta[-1] == pytest.approx(math.radians(30.0), abs=1e-9)
    assert r.t_events[0].size == 1 and r.t[-1] == pytest.approx(r.t_events[0][0], abs=1e-15)


def test_rk4_dense_output_and_order():
    # the scheme alone on x'' = -w^2 x, w = 1000 rad/s (exact cos w t): 4th
    # order at the step ends (error ratio 2^4 = 16 for half the step, 14-18
    # allowed), the Hermite dense output 3rd order or better in between
    # (ratio >= 7)
    w = 1000.0

    class Osc:
        n = 2

        def __call__(self, t, y):
            return np.array([y[1], -w * w * y[0]])

    errs, dense = [], []
    for h in (1e-4, 5e-5):
        seg = FixedStepRK4(h).integrate(Osc(), (0.0, 2e-3), np.array([1.0, 0.0]))
        errs.append(abs(seg.y_end[0] - math.cos(w * 2e-3)))
        tt = np.linspace(0.0, 2e-3, 37)
        dense.append(np.max(np.abs(seg.sol(tt)[0] - np.cos(w * tt))))
    assert 14 < errs[0] / errs[1] < 18
    assert dense[0] / dense[1] > 7
    with pytest.raises(ValueError, match="step must be a time step in s"):
        FixedStepRK4(0.0)


def _rms_rel(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


@pytest.mark.slow
@pytest.mark.parametrize("w", [73.3, 150.0])
def test_reduced_signals_within_2_percent_of_the_full_plant(full, any_form, w):
    # one firing cycle from TDC, each plant with its defaults: y1 - theta
    # (the twist at the gear end) and q1..q3 within 2 % RMS of the full
    # plant's (issue 12). Measured: 8e-6 .. 4.4e-4 (1432 rpm), 1e-5 .. 2.9e-4 (700);
    # the floating form (prototype): 2.2e-4 .. 4.4e-4 (1432), 3.3e-5 .. 2.9e-4 (700)
    t_end = 4 * math.pi / w
    rf = simulate(full, (0.0, t_end), theta_dot0=w)
    rr = simulate(any_form, (0.0, t_end), theta_dot0=w)
    assert rf.success and rr.success
    assert np.array_equal(rf.t, rr.t)
    assert _rms_rel(rr.y1 - rr.theta, rf.y1 - rf.theta) < 0.02
    for k in ("q1", "q2", "q3"):
        assert _rms_rel(rr.signals[k], rf.signals[k]) < 0.02, k
    assert rr.stats["max_constraint_residual"] < 1e-9


@pytest.mark.slow
def test_observer_eps_fe_on_the_reduced_plant_within_0_01_of_the_full():
    # the paper's two cases end to end (four cycles, 100 kHz sensors, the
    # sliding-mode observer on the 20 %-low nominal model): eps_fe (RMS of
    # T_fe - T_fa over RMS of T_fa, last cycle) when the observer reads the
    # reduced plant's sensors within 0.01 of its value on the full plant's
    # (issue 12), in both forms of the reduced plant (measured by a script:
    # 0.08233 / 0.12226 floating, 0.08233 / 0.12227 exact, 0.08265 / 0.12269 full)
    from observer.cases import accuracy_table, run_case

    forms = {"exact": ModalReduction(form="exact"), "floating": "modal"}
    for case in (1, 2):
        eps = {}
        for name, red in (("full", None), *forms.items()):
            res = run_case(case, reduction=red)
            eps[name] = accuracy_table(res)["T_fe"]["vs_T_fa"]
        for name in forms:
            assert abs(eps[name] - eps["full"]) < 0.01, (case, name, eps)


@pytest.mark.slow
@pytest.mark.parametrize("w", [73.3, 150.0])
def test_reduced_default_cycle_meets_the_accuracy_criterion(any_form, w):
    # issue 12's criterion on the reduced plant's own default run (the
    # compiled RK4, steps put on the 1-degree samples, 90-degree chunks),
    # one firing cycle: modal coordinates q1..q4 within 1e-3 of their
    # amplitude (max |error| / max |reference|) against DOP853 at rtol 1e-10
    # on the same plant from the same start (an independent adaptive scheme
    # through the Python right-hand side). Measured: see
    # CrankSlider.default_integrator. Closure residual below the physics
    # tests' 1e-9 m. The floating form against the same reference (DOP853 runs the
    # Python right-hand side, the exact form's): its model error included (prototype:
    # 3.7e-4 worst, q4 at 1432 rpm).
    t_end = 4 * math.pi / w
    r = simulate(any_form, (0.0, t_end), theta_dot0=w)
    ref = simulate(any_form, (0.0, t_end), theta_dot0=w, method="DOP853", rtol=1e-10,
                   max_nfev=None, max_wall_time=None, project_every_deg=15.0)
    assert r.success and ref.success and np.array_equal(r.t, ref.t)
    assert r.stats["method"] == "RK4" and r.stats["compiled"]
    errs = []
    for k in ("q1", "q2", "q3", "q4"):
        b = ref.signals[k]
        errs.append(np.max(np.abs(r.signals[k] - b)) / np.max(np.abs(b)))
    print(f"\n{w} rad/s: q1..q4 error / amplitude {[f'{e:.2g}' for e in errs]}")
    assert max(errs) < 1e-3, errs
    assert r.stats["max_constraint_residual"] < 1e-9
