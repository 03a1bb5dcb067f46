"""Observer package: nominal model, sliding-mode observer, the paper's two cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider.simulate import evaluate_signals
from observer.cases import CASES, accuracy_table, run_case, simulate_case_plant
from observer.nominal import NominalModel
from observer.smo import SlidingModeObserver, design_gains
from tests import closed_form as cf

P0 = EngineParameters.default()


@pytest.fixture(scope="module")
def records():
    # the two cases' plant runs (four cycles each, ~1 min together)
    return {c: simulate_case_plant(c) for c in (1, 2)}


@pytest.fixture(scope="module")
def results(records):
    return {c: run_case(c, record=records[c]) for c in (1, 2)}


@pytest.fixture(scope="module")
def exact_nominal(records):
    return {c: run_case(c, record=records[c], nominal_factor=1.0) for c in (1, 2)}


def test_nominal_tables_against_pinocchio_and_closed_form():
    # the crank-angle tables of the rigid terms reproduce the closed-form
    # inertia and its derivative (exact nominal) to 1e-9 relative
    nm = NominalModel(P0, factor=1.0)
    phi = np.linspace(0.0, 2 * np.pi, 97)
    kw = cf.engine_kw(P0)
    tab = nm.tables_at(phi)
    j = cf.effective_inertia(phi, **kw) - P0.crankshaft_inertia
    dj = cf.effective_inertia_derivative(phi, **kw)
    assert np.max(np.abs(tab["J_s"] - j)) < 1e-9 * np.max(j)
    assert np.max(np.abs(tab["dJ_s"] - dj)) < 1e-9 * np.max(np.abs(dj))
    # scalar path equals the array path
    for p in phi[:10]:
        assert nm._js(p) == pytest.approx(nm._js.array(np.array([p]))[0], rel=1e-13)


def test_nominal_is_20_percent_low_with_exact_geometry():
    nm = NominalModel(P0)
    assert nm.params.rod_mass == pytest.approx(0.8 * P0.rod_mass)
    assert nm.params.young_modulus == pytest.approx(0.8 * P0.young_modulus)
    assert nm.params.bore == P0.bore and nm.params.rod_length == P0.rod_length
    assert nm.cbar_condition < 1e3
    g = NominalModel(P0, scale_geometry=True)
    assert g.params.rod_length == pytest.approx(0.8 * P0.rod_length)


def test_nominal_rigid_limit_matches_rigid_plant():
    # at q = q_dot = 0 the nominal's generalized force is b (J theta_dd +
    # T_load) - f T_load, with J theta_dd from the rigid Pinocchio plant
    # (same rigid reduction; the load acts at the flywheel station f): its
    # accelerations must solve M x_dd = that force, M = D + J_s b b^T
    # (tables at 1e-9, Sherman-Morrison vs a direct solve: rtol 1e-7)
    nm = NominalModel(P0, factor=1.0)
    rigid = CrankSlider(P0, elastic=False)
    b = np.array([1.0, *nm.modal.pin])
    f = np.array([1.0, *nm.modal.flywheel])
    d = np.diag([nm.i_crank, *nm.modal.mass])
    t_load = 10.0
    for th, w, p in ((0.3, 100.0, 2e6), (2.0, 150.0, 0.0), (6.5, 80.0, 5e6)):
        q, v = rigid.assemble(th, w)
        tau, _, _ = rigid.generalized_forces(q, v, p, t_load, friction=False)
        a = rigid.forward_dynamics(q, v, tau).a[rigid.i_crank]
        j = rigid.effective_inertia(th)
        m = d + (j - nm.i_crank) * np.outer(b, b)
        expected = np.linalg.solve(m, b * (j * a + t_load) - f * t_load)
        xd = nm.rhs([th, 0.0, 0.0, w, 0.0, 0.0], p, t_load)
        assert np.allclose(xd[3:], expected, rtol=1e-7, atol=1e-9 * np.max(np.abs(expected)))


def test_estimator_step_validation():
    nm = NominalModel(P0)
    obs = SlidingModeObserver(nm, design_gains(nm), (0, 0, 0, 100, 0, 0))
    obs.step(0.0, np.zeros(3), 0.0, 0.0)
    with pytest.raises(ValueError, match="increasing time"):
        obs.step(0.0, np.zeros(3), 0.0, 0.0)
    with pytest.raises(ValueError, match="y must be"):
        obs.step(1e-5, np.array([np.nan, 0, 0]), 0.0, 0.0)
    with pytest.raises(ValueError, match="x0"):
        SlidingModeObserver(nm, design_gains(nm), (0, 0, 100))
    with pytest.raises(ValueError, match="bandwidth"):
        design_gains(nm, bandwidth=-1.0)


def test_gains_placed_poles_and_operating_point():
    nm = NominalModel(P0)
    g0 = design_gains(nm)
    g1 = design_gains(nm, linearize_at=150.0)
    g2 = design_gains(nm, placement="robust")
    for g in (g0, g1, g2):
        assert np.allclose(g.poles, -2e4 * np.array([1.5, 1.4, 1.3, 1.2, 1.1, 1.0]), rtol=1e-6)
        assert g.kbar.shape == (6, 3)
    assert g0.linearized_at == "x_r = 0" and "150" in g1.linearized_at
    assert (g0.placement, g2.placement) == ("decoupled", "robust")
    with pytest.raises(ValueError, match="placement"):
        design_gains(nm, placement="YT")


@pytest.mark.parametrize("linearize_at", [None, 150.0])
def test_decoupled_gains_decouple_the_error_channels(linearize_at):
    # The linearised error e = (e_p, e_v) of positions and rates obeys
    # e' = (A - kbar C) e. Started in one channel (theta, q1 or q2) with
    # e_p = 1 and d(e_p)/dt = 0 there, zero elsewhere, it stays in that
    # channel: the other channels' position errors and their derivatives
    # (e_v - K1 e_p, K1 = kbar's upper block) stay at round-off, below 1e-9
    # (~1e7 eps: the matrix's entries span 1 .. 1e9), while the started
    # channel decays with its own two poles,
    # e(t) = (p2 e^(p1 t) - p1 e^(p2 t)) / (p2 - p1), to 1e-7 relative.
    from scipy.linalg import expm

    nm = NominalModel(P0)
    x0 = np.zeros(6)
    if linearize_at is not None:
        x0[3] = linearize_at
    g = design_gains(nm, linearize_at=linearize_at)
    k1 = g.kbar[:3]
    m = nm.linearize(x0) - g.kbar @ np.hstack([np.eye(3), np.zeros((3, 3))])
    pairs = -2e4 * np.array([[1.0, 1.1], [1.2, 1.3], [1.4, 1.5]])
    for ch in range(3):
        ep0 = np.zeros(3)
        ep0[ch] = 1.0
        p1, p2 = pairs[ch]
        others = [k for k in range(3) if k != ch]
        for t in (2e-5, 1e-4, 3e-4):
            e = expm(m * t) @ np.concatenate([ep0, k1 @ ep0])
            ep, ep_dot = e[:3], e[3:] - k1 @ e[:3]
            own = (p2 * math.exp(p1 * t) - p1 * math.exp(p2 * t)) / (p2 - p1)
            assert ep[ch] == pytest.approx(own, rel=1e-7, abs=1e-12)
            assert np.all(np.abs(ep[others]) < 1e-9)
            assert np.all(np.abs(ep_dot[others]) / abs(p1) < 1e-9)  # over its time constant


@pytest.mark.parametrize("case", [1, 2])
def test_theta_dot_converges(results, case):
    # issue 4: within 1 % of the measured rate after 0.1 revolution, within
    # 0.1 % over the whole last cycle
    r = results[case]
    rev = (r.theta - r.theta[0]) / (2 * np.pi)
    err = np.abs(r.theta_dot_e / r.theta_dot_m - 1)
    assert np.max(err[rev >= 0.1]) < 0.01
    assert np.max(err[r.last_cycle()]) < 1e-3


@pytest.mark.parametrize("case, bound", [(1, 0.10), (2, 0.15)])
def test_friction_accuracy_table(results, case, bound):
    tab = accuracy_table(results[case])
    eps_fc, eps_fe = tab["T_fc"]["vs_T_fa"], tab["T_fe"]["vs_T_fa"]
    assert eps_fe <= bound
    assert eps_fc / eps_fe >= 5.0


@pytest.mark.parametrize("case", [1, 2])
def test_comparison_not_degenerate(results, exact_nominal, case):
    r = results[case]
    # T_fc swings positive where the plant's friction never does (Fig. 14)
    assert np.all(r.T_f < 0)
    assert np.any(r.T_fc > 0)
    # the plant keeps modes the nominal lacks: theta_m differs from theta
    assert r.info["rms_theta_m_minus_theta"] > 1e-7
    # eps_fc "at least about 1" at 700 rpm (the issue); measured 1.03 at
    # 700 and 4.7 at 1432 rpm with the default 0.5 % structural damping
    # (0.58 and 3.6 at 2 %: see EngineParameters.structural_damping_ratio)
    assert accuracy_table(r)["T_fc"]["vs_T_fa"] >= (0.95 if case == 1 else 1.0)
    # four engine cycles of 720 deg exactly: the run ends on the angle event
    # (located to ~1e-13 s by solve_ivp's root finder, i.e. ~1e-11 rad; 1e-9
    # of a cycle leaves room for the output grid's rounding), speed falling 10-20 %
    assert abs(r.info["cycles"] - 4.0) < 1e-9
    assert 0.08 <= r.info["speed_fall"] <= 0.20
    # the exact-parameter nominal is reported too and is as good
    assert accuracy_table(exact_nominal[case])["T_fe"]["vs_T_fa"] <= 0.15


def _random_nominal(rng, level):
    """Per-parameter errors up to +-level (not one common factor)."""
    names = ("piston_mass", "rod_mass", "rod_inertia_cg", "density", "young_modulus")
    f = {n: 1.0 + rng.uniform(-level, level) for n in names}
    return P0.replace(**{n: getattr(P0, n) * f[n] for n in names})


def _first_revolution_error(record, nominal, y_transform=None, revs=1.0):
    case = record.case
    w0 = CASES[case]["theta_dot0"]
    n = int(revs * 2 * np.pi / w0 * 1e5)
    t, y = record.t[:n], record.y[:n]
    if y_transform is not None:
        y = y_transform(t, y)
    obs = SlidingModeObserver(nominal, design_gains(nominal),
                              (0, 5e-5, 5e-5, CASES[case]["observer_theta_dot0"], 0, 0))
    xe, _ = obs.run(t, y, record.p_gas[:n], CASES[case]["load"])
    idx = np.arange(n // 2, n, max(1, n // 200))  # second half of the revolution
    sig = evaluate_signals(record.sim.plant, t[idx], record.sim.q[idx], record.sim.v[idx],
                           load=CASES[case]["load"])
    yd = np.column_stack([sig["y1_dot"], sig["y2_dot"], sig["y3_dot"]])
    theta_dot_m = (yd @ np.linalg.inv(nominal.cbar).T)[:, 0]
    return np.max(np.abs(xe[idx, 3] / theta_dot_m - 1))


@pytest.mark.parametrize("level", [0.1, 0.2, 0.3])
def test_robust_to_per_parameter_errors(records, level):
    rng = np.random.default_rng(2006 + int(100 * level))
    nominal = NominalModel(P0, params=_random_nominal(rng, level))
    for case in (1, 2):
        assert _first_revolution_error(records[case], nominal) < 0.01


def test_robust_to_quantisation_and_noise(records):
    # encoders of 2^20 counts per revolution (interpolated sin/cos encoders),
    # white noise of 1e-6 rad on each encoder and 1e-7 rad on the twist
    # transducer, seeded
    rng = np.random.default_rng(14)
    step = 2 * math.pi / 2**20

    def transform(t, y):
        out = y.copy()
        out[:, :2] = np.round(out[:, :2] / step) * step
        out[:, :2] += rng.normal(scale=1e-6, size=out[:, :2].shape)
        out[:, 2] += rng.normal(scale=1e-7, size=out.shape[0])
        return out

    nominal = NominalModel(P0)
    for case in (1, 2):
        assert _first_revolution_error(records[case], nominal, transform) < 0.01


def test_accuracy_table_and_report_rows_on_known_signals():
    # synthetic signals with known errors (no plant): over two cycles,
    # T_fa = -5 + sin(theta) and X = T_fa + a_X sin(3 theta) in the last
    # cycle (a different error before it, which the table must ignore), so
    # RMS(X - T_fa) / RMS(T_fa) = (a_X / sqrt 2) / sqrt(25 + 1/2) exactly
    # over whole periods; the grid has 7200 points a cycle, offset by half a
    # step so that the last 720 deg hold exactly 7200 of them: the sampled
    # RMS of whole periods is then exact to round-off (1e-12)
    from observer.cases import CaseResult
    from observer.report import EXACT_NOMINAL_LABEL, table_markdown

    theta = (np.arange(14400) + 0.5) * (8 * np.pi / 14400)
    last = theta >= theta[-1] - 4 * np.pi
    tfa = -5.0 + np.sin(theta)
    amp = {"T_fc": 1.0, "T_fm": 0.01, "T_fe": 0.1, "T_fe_twist": 0.05}

    def result(scale):
        s = {"theta": theta, "T_fa": tfa, "T_f": tfa.copy()}
        for k, a in amp.items():
            s[k] = tfa + np.where(last, scale * a * np.sin(3 * theta), 7.0)
        info = {"load": 22.0, "speed_fall": 0.1, "cycles": 2.0, "rms_theta_m_minus_theta": 1e-6,
                "cbar_condition": 90.0, "nominal_modes": (0, 1), "sample_rate": 1e5,
                "poles": [-2e4, -2.2e4], "placement": "decoupled",
                "linearized_at": "x_r = 0", "observer_us_per_sample": 3.0}
        return CaseResult(1, theta, s, info)

    rms_fa = math.sqrt(25.0 + 0.5)
    tab = accuracy_table(result(1.0))
    for k, a in amp.items():
        assert tab[k]["vs_T_fa"] == pytest.approx(a / math.sqrt(2) / rms_fa, rel=1e-12)
    text = table_markdown({1: result(1.0)}, {1: result(2.0)}, {"T_fe (other)": {1: result(3.0)}})
    want = {EXACT_NOMINAL_LABEL: 2.0, "T_fe (other)": 3.0}
    for label, scale in want.items():
        row = next(line for line in text.splitlines() if f"| {label} |" in line)
        assert f"{scale * 0.1 / math.sqrt(2) / rms_fa:.4f}" in row
    assert "decoupled kbar" in text and "100 kHz" in text


def test_runs_on_one_record_share_its_plant_signals(records, results, exact_nominal):
    # run_case evaluates the plant's signals on the output grid once per
    # record: the 20 %-low and exact-nominal runs hold the same arrays, and
    # they are the plant's own at those samples (evaluated here afresh at
    # three of them; the same per-sample computation, so to round-off, 1e-12)
    from crank_slider.gas import WiebeDieselPressure

    for c in (1, 2):
        r, rec = results[c], records[c]
        assert r.signals["T_f"] is exact_nominal[c].signals["T_f"]
        pick = np.array([0, r.t.size // 2, r.t.size - 1])
        i = np.searchsorted(rec.t, r.t[pick])
        assert np.array_equal(rec.t[i], r.t[pick])
        sig = evaluate_signals(rec.sim.plant, rec.t[i], rec.sim.q[i], rec.sim.v[i],
                               gas=WiebeDieselPressure.for_engine(rec.params),
                               load=CASES[c]["load"])
        for k in ("T_f", "theta_dot", "y1_ddot"):
            assert np.allclose(sig[k], r.signals[k][pick], rtol=1e-12, atol=0), k
