"""Tests of crank_slider.friction (Rezeka-Henein friction, Kfoury et al. Table 1)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad

from crank_slider.friction import (
    FrictionComponents,
    FrictionParameters,
    calibrate_scale,
    crank_torques,
    fmep,
    friction_components,
    inv_sqrt_speed,
    smooth_abs,
    smooth_sign,
    smooth_window,
    total_torque,
)

# Geometry of the package's reference engine (86 mm bore, 68 mm stroke, r/l = 0.3375).
BORE = 0.086
JOURNAL = 0.045
RADIUS = 0.034
ROD = 0.034 / 0.3375
GEOMETRY = {"bore": BORE, "journal_diameter": JOURNAL, "crank_radius": RADIUS}
DEG = math.pi / 180.0


def stand_in_pressure(theta):
    """Stand-in pressure difference [Pa]: 1 bar plus a 60 bar firing peak just after 360 deg."""
    theta = np.asarray(theta, dtype=float)
    return 1e5 + 6e6 * np.exp(-(((theta - 2.0 * np.pi - 0.1) / 0.3) ** 2))


def components(params=None, **state):
    params = FrictionParameters() if params is None else params
    return friction_components(params, **GEOMETRY, **state)


def dx_dtheta(theta, r=RADIUS, rod=ROD):
    """Analytic dx_p/dtheta of x_p = r cos(theta) + sqrt(l^2 - r^2 sin^2(theta)) [m/rad]."""
    s = np.sin(theta)
    return -r * s - r * r * s * np.cos(theta) / np.sqrt(rod * rod - r * r * s * s)


# -------------------------------------------------------------------- Table 1 terms


def test_each_term_against_hand_calculation():
    # State away from every smoothing: theta = 380 deg is 110 deg and 70 deg (35 widths of
    # 2 deg) from the window edges, so the window is 1 - O(exp(-4*70/2)) = 1 - 1.6e-61;
    # tanh(8 / 0.05) = tanh(160) = 1 - 2 exp(-320) = 1 - 1e-139 for sign(V_p) and |V_p|;
    # at theta_dot = 150 rad/s (150 widths of 1 rad/s) tanh(150) = 1 - 1e-130 and
    # inv_sqrt_speed differs from 1/sqrt(150) by exp(-300); |cos 380 deg| = 0.94 is 94
    # widths of 0.01, tanh(94) = 1 - 1e-81. All below 1e-9 relative, so rel 1e-6 is safe.
    p = FrictionParameters()
    theta, w, v, pr = 380.0 * DEG, 150.0, 8.0, 3.0e6
    c = components(p, theta=theta, theta_dot=w, piston_velocity=v, pressure=pr)

    pe = 3.0e6 + 0.2e6  # P + P_e [Pa]
    mu, wr, nr = 0.01, 2.0e-3, 2
    # F_rm = 0.252 pi D n w (P+Pe)(1 - sin theta), sin(380 deg) = sin(20 deg)
    f_rm = 0.252 * math.pi * 0.086 * nr * wr * pe * (1.0 - math.sin(20.0 * DEG))
    # F_rv = 23 [mu V w (P+Pe)]^0.5 (1.4 n) D; mu V w (P+Pe) = 0.01*8*2e-3*3.2e6 = 512
    f_rv = 23.0 * math.sqrt(mu * 8.0 * wr * pe) * (1.4 * nr) * 0.086
    # F_sk = mu V D L / h = 0.01*8*0.086*0.040/20e-6 = 13.76 N
    f_sk = 0.01 * 8.0 * 0.086 * 0.040 / 20e-6
    # F_vt = 0.26 n SL / sqrt(theta_dot), lever (2/pi) r
    t_vt = 0.26 * 2 * 300.0 / math.sqrt(150.0) * (2.0 / math.pi) * 0.034
    # T_a = 9.6 mu theta_dot = 14.4 N m
    t_a = 9.6 * 0.01 * 150.0
    # T_lb = 0.5 (pi/4) D^2 P |cos theta| (d1/2) / sqrt(theta_dot)
    t_lb = 0.5 * (math.pi / 4) * 0.086**2 * 3.0e6 * math.cos(20.0 * DEG) * 0.0225 / math.sqrt(150)

    # Forward motion (V_p > 0, theta_dot > 0): every term is negative (opposes motion).
    expected = (-f_rm, -f_rv, -f_sk, -t_vt, -t_a, -t_lb)
    for name, got, want in zip(FrictionComponents._fields, c, expected, strict=True):
        assert got == pytest.approx(want, rel=1e-6), name  # hand calculation, rel 1e-6
    # Spot values from the arithmetic above (rel 1e-3: printed to 4 digits).
    assert c.skirt == pytest.approx(-13.76, rel=1e-12)  # exact linear formula
    assert c.auxiliaries == pytest.approx(-14.4, rel=1e-12)  # exact linear formula
    assert c.ring_boundary == pytest.approx(-573.4, rel=1e-3)  # 4-digit hand value


def test_scale_multiplies_every_term():
    state = {"theta": 380.0 * DEG, "theta_dot": 150.0, "piston_velocity": 8.0, "pressure": 3e6}
    one = components(FrictionParameters(), **state)
    three = components(FrictionParameters(scale=3.0), **state)
    zero = components(FrictionParameters(scale=0.0), **state)
    for a, b, z in zip(one, three, zero, strict=True):
        assert b == pytest.approx(3.0 * a, rel=1e-14)  # a pure product: rounding only
        assert z == 0.0  # scale 0 switches friction off exactly


# -------------------------------------------------------------------------- signs


@pytest.mark.parametrize("v", [8.0, 0.5, -0.5, -8.0])
@pytest.mark.parametrize("w", [150.0, 5.0, -5.0, -150.0])
def test_signs_oppose_motion(v, w):
    c = components(theta=380.0 * DEG, theta_dot=w, piston_velocity=v, pressure=3e6)
    for force in (c.ring_boundary, c.ring_viscous, c.skirt):
        assert force * v < 0.0  # strict: every piston term opposes V_p
    for torque in (c.valve_train, c.auxiliaries, c.loaded_bearings):
        assert torque * w < 0.0  # strict: every torque opposes theta_dot


def test_signs_random_states_dissipative():
    rng = np.random.default_rng(12345)
    m = 5000
    th = rng.uniform(-20.0, 20.0, m)
    w = rng.uniform(-300.0, 300.0, m)
    v = rng.uniform(-20.0, 20.0, m)
    pr = rng.uniform(-0.5e6, 10e6, m)  # includes sub-crankcase pressure differences
    c = components(theta=th, theta_dot=w, piston_velocity=v, pressure=pr)
    for force in (c.ring_boundary, c.ring_viscous, c.skirt):
        assert np.all(force * v <= 0.0)  # exact sign (tanh is odd): never does positive work
    for torque in (c.valve_train, c.auxiliaries, c.loaded_bearings):
        assert np.all(torque * w <= 0.0)  # exact sign, also for negative pressure differences


# ----------------------------------------------------------------- ring window


def _f0(pressure=3e6, params=None):
    """Ring boundary force scale 0.252 pi D n w (P + P_e) [N] (without 1 - sin theta)."""
    p = FrictionParameters() if params is None else params
    return (
        0.252
        * math.pi
        * BORE
        * p.n_compression_rings
        * p.ring_width
        * (pressure + p.ring_elastic_pressure)
    )


def _ring_boundary(theta_deg, params=None):
    return components(
        params,
        theta=np.asarray(theta_deg) * DEG,
        theta_dot=150.0,
        piston_velocity=8.0,
        pressure=3e6,
    ).ring_boundary


def test_ring_boundary_off_outside_window():
    f0 = _f0()
    for theta_deg in (100.0, 600.0, 0.0, 719.0, 200.0, 520.0):
        # >= 70 deg (35 widths) from an edge: window < exp(-140); 1e-12 f0 is generous.
        assert abs(_ring_boundary(theta_deg)) < 1e-12 * f0, theta_deg


def test_ring_boundary_edges_bounded_by_smoothing():
    f0 = _f0()
    w = FrictionParameters().window_width_deg

    # At the 270 deg edge 1 - sin = 2: the step is 1/2 at the edge, 0.018 / 0.982 at -/+ one
    # width (0.5 (1 -/+ tanh 2)), and < 2.1e-9 at five widths outside. Tolerances: rel 1e-9
    # (the far step is 1 - exp(-360), and 1 - sin(270 +- 2 deg) is taken exactly).
    def full(theta_deg):  # unsmoothed magnitude inside the window
        return f0 * (1.0 - math.sin(theta_deg * DEG))

    assert -_ring_boundary(270.0) == pytest.approx(0.5 * full(270.0), rel=1e-9)
    lo, hi = 0.5 * (1 - math.tanh(2.0)), 0.5 * (1 + math.tanh(2.0))
    assert -_ring_boundary(270.0 - w) == pytest.approx(lo * full(270.0 - w), rel=1e-9)
    assert -_ring_boundary(270.0 + w) == pytest.approx(hi * full(270.0 + w), rel=1e-9)
    assert abs(_ring_boundary(270.0 - 5 * w)) < 2.1e-9 * 2.0 * f0  # step < 2.1e-9, 1-sin <= 2
    # At 450 deg 1 - sin theta -> 0 itself, so the force is tiny on both sides.
    assert abs(_ring_boundary(450.0 - w)) < 1e-3 * f0  # (1 - cos 2 deg) = 6e-4
    assert abs(_ring_boundary(450.0 + w)) < 1e-3 * 0.02 * f0  # and the step is 0.018 outside


def test_ring_boundary_continuous_on_fine_grid():
    f0 = _f0()
    w_rad = FrictionParameters().window_width_deg * DEG
    step_deg = 0.01
    grid = np.arange(200.0, 520.0 + step_deg / 2, step_deg)
    f = _ring_boundary(grid)
    jumps = np.abs(np.diff(f))
    # Lipschitz bound of F0 (1 - sin) W: |d/dtheta| <= F0 (|cos| W + (1 - sin)|W'|)
    # <= F0 (1 + 2 * 2/w) since |W'| <= 2/w and 1 - sin <= 2; the step is 0.01 deg.
    bound = f0 * (1.0 + 4.0 / w_rad) * step_deg * DEG
    assert jumps.max() <= bound
    # Without the smooth window the jump at 270 deg would be 2 F0; it is now < 1 % of that.
    assert jumps.max() < 0.01 * 2.0 * f0


def test_smooth_window_properties():
    width = 2.0 * DEG
    start, end = 270.0 * DEG, 450.0 * DEG
    theta = np.linspace(-4 * np.pi, 8 * np.pi, 20001)
    win = smooth_window(theta, start, end, width)
    assert np.all((win >= 0.0) & (win <= 1.0))  # a product of two steps in [0, 1]
    assert smooth_window(360.0 * DEG, start, end, width) == pytest.approx(1.0, abs=1e-12)
    assert smooth_window(90.0 * DEG, start, end, width) == pytest.approx(0.0, abs=1e-12)
    assert smooth_window(start, start, end, width) == pytest.approx(0.5, abs=1e-12)
    # periodic: rounding of theta only (1e-15 * 8 pi times slope 1/width)
    np.testing.assert_allclose(smooth_window(theta + 4 * np.pi, start, end, width), win, atol=1e-11)


# --------------------------------------------------------------------- smoothness


def test_smooth_helpers():
    x = np.linspace(-3.0, 3.0, 6001)
    eps = 0.05
    assert smooth_abs(0.0, eps) == 0.0  # exactly zero at zero
    np.testing.assert_array_equal(smooth_abs(x, eps), smooth_abs(-x, eps))  # even, exactly
    np.testing.assert_array_equal(smooth_sign(x, eps), -smooth_sign(-x, eps))  # odd, exactly
    assert np.all(smooth_abs(x, eps) <= np.abs(x))  # x tanh(x/eps) <= |x|
    far = np.abs(x) > 20 * eps
    # |x| - x tanh(x/eps) <= 2|x| exp(-2|x|/eps) = 6 exp(-40) = 2.5e-17 here
    np.testing.assert_allclose(smooth_abs(x, eps)[far], np.abs(x)[far], rtol=1e-15)
    np.testing.assert_allclose(smooth_sign(x, eps)[far], np.sign(x)[far], rtol=1e-15)
    with pytest.raises(ValueError, match="eps"):
        smooth_sign(1.0, 0.0)


def test_inv_sqrt_speed_bounded_and_exact_away_from_zero():
    eps = 1.0
    x = np.linspace(-50.0, 50.0, 200001)
    g = inv_sqrt_speed(x, eps)
    assert np.all(np.isfinite(g))
    assert g.max() <= 1.0 / math.sqrt(eps) * (1 + 1e-15)  # maximum 1/sqrt(eps), at 0
    assert inv_sqrt_speed(0.0, eps) == pytest.approx(1.0 / math.sqrt(eps), rel=1e-15)
    far = np.abs(x) >= 15 * eps
    # relative deviation ~ exp(-2 |x|/eps) + exp(-(x/eps)^2)/... <= exp(-30) = 1e-13
    np.testing.assert_allclose(g[far], 1.0 / np.sqrt(np.abs(x[far])), rtol=1e-12)
    assert np.abs(np.diff(g)).max() < 1e-3  # continuous: step 5e-4 rad/s, slope O(1/eps^1.5)


def test_finite_and_zero_at_zero_velocities():
    p = FrictionParameters()
    c = components(p, theta=360.0 * DEG, theta_dot=0.0, piston_velocity=0.0, pressure=6e6)
    for value in c:
        assert math.isfinite(value)
        assert value == 0.0  # odd smoothed signs vanish exactly at zero velocity
    for tiny in (1e-300, 1e-12, -1e-12, 1e-6, -1e-6):
        c = components(p, theta=360.0 * DEG, theta_dot=tiny, piston_velocity=tiny, pressure=6e6)
        for value in c:
            assert math.isfinite(value)
            # |tanh(x/eps)| <= |x|/eps with eps >= 0.05, and every magnitude at this state is
            # below 2e3 (F_rm ~ 1.7e3 N is the largest): continuous, -> 0 linearly in x.
            assert abs(value) <= 2e3 * abs(tiny) / 0.05


def test_piston_terms_continuous_through_reversal():
    p = FrictionParameters()
    eps = p.piston_speed_eps
    v = np.linspace(-0.5, 0.5, 20001)
    dv = v[1] - v[0]
    c = components(p, theta=380.0 * DEG, theta_dot=150.0, piston_velocity=v, pressure=3e6)
    pe = 3e6 + p.ring_elastic_pressure
    # F_rv = -C tanh(u) sqrt(eps u tanh u), u = v/eps: slope <= C/sqrt(eps) * max|d/du(...)|,
    # and max over u of d/du[tanh(u) sqrt(u tanh u)] is 0.914 (checked numerically) < 1.5.
    c_rv = 23.0 * math.sqrt(p.oil_viscosity * p.ring_width * pe) * 1.4 * 2 * BORE
    assert np.abs(np.diff(c.ring_viscous)).max() <= 1.5 * c_rv / math.sqrt(eps) * dv
    # F_rm = -F tanh(v/eps): slope <= F/eps
    f_rm = _f0() * (1 - math.sin(380.0 * DEG))
    assert np.abs(np.diff(c.ring_boundary)).max() <= f_rm / eps * dv * (1 + 1e-9)
    # F_sk is linear in v: slope mu D L / h exactly
    slope = p.oil_viscosity * BORE * p.skirt_length / p.skirt_clearance
    assert np.abs(np.diff(c.skirt)).max() <= slope * dv * (1 + 1e-9)
    for f in c[:3]:
        assert np.all(np.isfinite(f))


def test_torques_bounded_and_continuous_through_zero_speed():
    p = FrictionParameters()
    eps = p.crank_speed_eps
    w = np.linspace(-20.0, 20.0, 40001)
    dw = w[1] - w[0]
    c = components(p, theta=360.0 * DEG, theta_dot=w, piston_velocity=0.0, pressure=6e6)
    # |T_vt|, |T_lb| <= K / sqrt(eps): tanh <= 1 and inv_sqrt_speed <= 1/sqrt(eps)
    k_vt = 0.26 * 2 * 300.0 * (2 / math.pi) * RADIUS
    k_lb = 0.5 * (math.pi / 4) * BORE**2 * 6e6 * 1.0 * (JOURNAL / 2)
    assert np.abs(c.valve_train).max() <= k_vt / math.sqrt(eps)
    assert np.abs(c.loaded_bearings).max() <= k_lb / math.sqrt(eps)
    # tanh(u) / sqrt(s(u)) has slope <= 1.0 in u (at u = 0): jumps <= 1.5 K eps^-1.5 dw
    assert np.abs(np.diff(c.valve_train)).max() <= 1.5 * k_vt * eps**-1.5 * dw
    assert np.abs(np.diff(c.loaded_bearings)).max() <= 1.5 * k_lb * eps**-1.5 * dw
    assert np.all(np.isfinite(c.valve_train)) and np.all(np.isfinite(c.loaded_bearings))


def test_loaded_bearing_smooth_through_cos_zero():
    p = FrictionParameters()
    theta = np.linspace(80.0, 100.0, 20001) * DEG  # through cos(theta) = 0 at 90 deg
    c = components(p, theta=theta, theta_dot=150.0, piston_velocity=8.0, pressure=3e6)
    k = 0.5 * (math.pi / 4) * BORE**2 * 3e6 * (JOURNAL / 2) / math.sqrt(150.0)
    # |d/dtheta (cos tanh(cos/eps))| <= max|d/dx x tanh(x/eps)| = 1.1997: jumps <= 1.21 k dth
    assert np.abs(np.diff(c.loaded_bearings)).max() <= 1.21 * k * (theta[1] - theta[0])
    assert c.loaded_bearings[10000] == pytest.approx(0.0, abs=1e-12)  # cos 90 deg ~ 6e-17


# ------------------------------------------------------------ periodicity, vectors


def test_periodicity():
    rng = np.random.default_rng(7)
    m = 2000
    theta = rng.uniform(0.0, 4 * np.pi, m)
    state = {
        "theta_dot": rng.uniform(-300.0, 300.0, m),
        "piston_velocity": rng.uniform(-20.0, 20.0, m),
        "pressure": rng.uniform(0.0, 8e6, m),
    }
    a = components(theta=theta, **state)
    b = components(theta=theta + 4 * np.pi, **state)
    c = components(theta=theta - 8 * np.pi, **state)
    for x, y, z in zip(a, b, c, strict=True):
        # Only rounding of theta + 4 pi (~2e-15 rad) times slopes <= 1e5 N/rad differs.
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-8)
        np.testing.assert_allclose(z, x, rtol=1e-9, atol=1e-8)


def test_vectorisation_and_scalar_output():
    theta = np.linspace(0.0, 4 * np.pi, 5).reshape(5, 1)
    w = np.array([[50.0, 100.0, 150.0]])
    c = components(theta=theta, theta_dot=w, piston_velocity=3.0, pressure=2e6)
    for value in c:
        assert isinstance(value, np.ndarray) and value.shape == (5, 3)  # broadcast shape
    for i in range(5):
        for j in range(3):
            s = components(
                theta=float(theta[i, 0]),
                theta_dot=float(w[0, j]),
                piston_velocity=3.0,
                pressure=2e6,
            )
            for arr, val in zip(c, s, strict=True):
                assert type(val) is float  # scalar in -> Python float out
                assert arr[i, j] == pytest.approx(val, rel=1e-14, abs=1e-300)  # same formula
    # geometry broadcasts too
    c2 = friction_components(
        FrictionParameters(),
        bore=np.array([0.08, 0.086]),
        journal_diameter=JOURNAL,
        crank_radius=RADIUS,
        theta=0.0,
        theta_dot=100.0,
        piston_velocity=1.0,
        pressure=1e5,
    )
    assert all(np.shape(value) == (2,) for value in c2)


# ----------------------------------------------------- crank torques, total torque


def test_crank_torques_and_total_torque():
    rng = np.random.default_rng(3)
    theta = rng.uniform(0.0, 4 * np.pi, 100)
    w = rng.uniform(20.0, 300.0, 100)
    dxdth = dx_dtheta(theta)
    c = components(
        theta=theta, theta_dot=w, piston_velocity=dxdth * w, pressure=stand_in_pressure(theta)
    )
    t = crank_torques(c, dxdth)
    assert isinstance(t, FrictionComponents)
    np.testing.assert_allclose(t.ring_boundary, c.ring_boundary * dxdth, rtol=1e-15)  # product
    np.testing.assert_allclose(t.ring_viscous, c.ring_viscous * dxdth, rtol=1e-15)
    np.testing.assert_allclose(t.skirt, c.skirt * dxdth, rtol=1e-15)
    for name in ("valve_train", "auxiliaries", "loaded_bearings"):
        np.testing.assert_array_equal(getattr(t, name), getattr(c, name))  # passed through
    direct = (
        (c.ring_boundary + c.ring_viscous + c.skirt) * dxdth
        + c.valve_train
        + c.auxiliaries
        + c.loaded_bearings
    )
    np.testing.assert_allclose(total_torque(c, dxdth), direct, rtol=1e-12)  # sum order only
    # Scalars stay scalars.
    s = components(theta=1.0, theta_dot=100.0, piston_velocity=-2.0, pressure=1e5)
    assert type(total_torque(s, 0.02)) is float
    assert all(type(x) is float for x in crank_torques(s, 0.02))


def test_virtual_work_sign():
    theta = np.linspace(0.0, 4 * np.pi, 4001)
    dxdth = dx_dtheta(theta)
    for w in (5.0, 73.3, 300.0):
        c = components(
            theta=theta, theta_dot=w, piston_velocity=dxdth * w, pressure=stand_in_pressure(theta)
        )
        assert np.all(total_torque(c, dxdth) < 0.0)  # strict: T_a = -9.6 mu w < 0 alone
        c = components(
            theta=theta, theta_dot=-w, piston_velocity=-dxdth * w, pressure=stand_in_pressure(theta)
        )
        assert np.all(total_torque(c, dxdth) > 0.0)  # reverse rotation: friction still opposes


# ------------------------------------------------------------------------- FMEP


FMEP_ARGS = {**GEOMETRY, "rod_length": ROD, "pressure_fn": stand_in_pressure}


def test_fmep_positive_and_converged():
    p = FrictionParameters()
    for w in (73.3, 150.0):
        f = fmep(p, speed=w, **FMEP_ARGS)
        assert f > 0.0  # dissipative model
        fine = fmep(p, speed=w, n=28800, **FMEP_ARGS)
        assert f == pytest.approx(fine, rel=1e-9)  # periodic rectangle rule, spectrally accurate


def test_fmep_linear_in_scale_and_calibration():
    p = FrictionParameters()
    f1 = fmep(p, speed=150.0, **FMEP_ARGS)
    assert fmep(p.replace(scale=2.5), speed=150.0, **FMEP_ARGS) == pytest.approx(
        2.5 * f1, rel=1e-12
    )  # every term is multiplied by scale
    assert fmep(p.replace(scale=0.0), speed=150.0, **FMEP_ARGS) == 0.0
    target = 150e3
    k = calibrate_scale(p.replace(scale=7.0), target, speed=150.0, **FMEP_ARGS)
    assert k == pytest.approx(target / f1, rel=1e-12)  # own scale ignored
    assert fmep(p.replace(scale=k), speed=150.0, **FMEP_ARGS) == pytest.approx(target, rel=1e-9)
    with pytest.raises(ValueError, match="target_fmep"):
        calibrate_scale(p, -1.0, speed=150.0, **FMEP_ARGS)


def test_fmep_against_independent_quadrature():
    # Only the skirt, valve-train and auxiliaries terms (no rings, zero pressure): these have
    # closed forms at constant speed, integrated here with scipy quad (rel 1e-9: quad reaches
    # ~1e-12 on this smooth integrand; the smoothing at w = 73.3 rad/s is exp(-146)).
    p = FrictionParameters(n_compression_rings=0)
    w = 73.3
    vd = math.pi / 4 * BORE**2 * 2 * RADIUS
    args = {**FMEP_ARGS, "pressure_fn": lambda th: np.zeros_like(th)}
    skirt_int, _ = quad(
        lambda th: dx_dtheta(th) ** 2, 0.0, 4 * np.pi, limit=200, epsabs=0.0, epsrel=1e-13
    )
    work = (
        0.01 * BORE * 0.040 / 20e-6 * w * skirt_int  # skirt: mu D L/h w int (dx/dth)^2
        + 0.26 * 2 * 300.0 / math.sqrt(w) * (2 / math.pi) * RADIUS * 4 * math.pi  # valve
        + 9.6 * 0.01 * w * 4 * math.pi
    )  # auxiliaries
    assert fmep(p, speed=w, **args) == pytest.approx(work / vd, rel=1e-9)


def test_valve_lever_equals_mean_piston_speed():
    # The lever (2/pi) r is mean|V_p| / theta_dot exactly (stroke 4 r per revolution).
    mean_abs, _ = quad(
        lambda th: abs(dx_dtheta(th)), 0.0, 2 * np.pi, points=[np.pi], epsabs=0.0, epsrel=1e-12
    )
    assert mean_abs / (2 * np.pi) == pytest.approx(2 / math.pi * RADIUS, rel=1e-10)  # quad


def test_fmep_argument_validation():
    p = FrictionParameters()
    with pytest.raises(ValueError, match="rod_length"):
        fmep(p, speed=100.0, **{**FMEP_ARGS, "rod_length": RADIUS})
    with pytest.raises(ValueError, match="speed"):
        fmep(p, speed=0.0, **FMEP_ARGS)
    with pytest.raises(ValueError, match="bore"):
        friction_components(
            p,
            bore=-0.086,
            journal_diameter=JOURNAL,
            crank_radius=RADIUS,
            theta=0.0,
            theta_dot=1.0,
            piston_velocity=0.0,
            pressure=0.0,
        )


# ------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("ring_width", -1e-3),
        ("ring_width", float("nan")),
        ("ring_width", 0.0),
        ("n_compression_rings", 2.5),
        ("n_compression_rings", -1),
        ("n_compression_rings", True),
        ("n_valves", 1.5),
        ("ring_elastic_pressure", -1.0),
        ("ring_elastic_pressure", float("inf")),
        ("oil_viscosity", 0.0),
        ("skirt_length", -0.04),
        ("skirt_clearance", 0.0),
        ("valve_spring_load", float("nan")),
        ("window_width_deg", 0.0),
        ("window_width_deg", 120.0),
        ("piston_speed_eps", -0.05),
        ("crank_speed_eps", float("inf")),
        ("bearing_cos_eps", 0.0),
        ("scale", -1.0),
        ("scale", "one"),
    ],
)
def test_validation_names_field(field, value):
    # ParameterError, as EngineParameters raises (a ValueError subclass)
    from crank_slider import ParameterError

    with pytest.raises(ParameterError, match=field):
        FrictionParameters(**{field: value})
    with pytest.raises(ParameterError, match=field):
        FrictionParameters().replace(**{field: value})  # replace re-validates


def test_zero_allowed_where_documented_and_frozen():
    p = FrictionParameters(
        n_compression_rings=0,
        n_valves=0,
        ring_elastic_pressure=0.0,
        valve_spring_load=0.0,
        scale=0.0,
    )
    assert p.n_valves == 0
    assert FrictionParameters(n_compression_rings=np.int64(3)).n_compression_rings == 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.scale = 1.0  # frozen


# ------------------------------------------------------- scalar fast path vs numpy


def _random_states(rng, m):
    """Seeded states [theta, theta_dot, V_p, P] with many in the smoothing regions."""
    q = m // 8
    edges = np.array([270.0, 450.0, 270.0 + 720.0, 450.0 - 720.0]) * DEG
    theta = np.concatenate(
        [
            rng.uniform(-6.0 * np.pi, 10.0 * np.pi, 2 * q),  # anywhere, several cycles
            rng.choice(edges, 2 * q) + rng.normal(0.0, 6.0 * DEG, 2 * q),  # window edges
            rng.choice([90.0, 270.0, 450.0, -90.0], q) * DEG + rng.normal(0.0, 0.02, q),  # cos ~ 0
            rng.choice([0.0, 180.0, 360.0, 540.0, 720.0], q) * DEG,  # exact special angles
        ]
    )
    n = theta.size
    theta_dot = rng.uniform(-300.0, 300.0, n)
    slow = rng.random(n) < 0.4
    theta_dot[slow] = rng.normal(0.0, 2.0, slow.sum())  # around the 1 rad/s smoothing
    velocity = rng.uniform(-20.0, 20.0, n)
    slow = rng.random(n) < 0.4
    velocity[slow] = rng.normal(0.0, 0.1, slow.sum())  # around the 0.05 m/s smoothing
    pressure = rng.uniform(-0.5e6, 10e6, n)  # includes P < 0 and P + P_e < 0
    zero = rng.random(n) < 0.02
    theta_dot[zero], velocity[zero], pressure[zero] = 0.0, 0.0, 0.0
    return theta, theta_dot, velocity, pressure


@pytest.mark.parametrize(
    "params",
    [
        FrictionParameters(),
        FrictionParameters(
            n_valves=4, window_width_deg=7.5, piston_speed_eps=0.2, crank_speed_eps=3.0, scale=2.7
        ),
    ],
    ids=["default", "other"],
)
def test_scalar_fast_path_matches_array_path(params):
    # The scalar path (math on Python floats) and the array path (numpy) run the same
    # formula code; they may differ only by the last-bit rounding of tanh and exp
    # (numpy's SIMD versions against libm's), so 1e-13 relative is a wide margin, and
    # 1e-13 absolute for values that are (near) zero.
    rng = np.random.default_rng(20240611)
    theta, theta_dot, velocity, pressure = _random_states(rng, 4000)
    geometry = {"bore": 0.0921, "journal_diameter": 0.052, "crank_radius": 0.0405}
    arrays = friction_components(
        params,
        **geometry,
        theta=theta,
        theta_dot=theta_dot,
        piston_velocity=velocity,
        pressure=pressure,
    )
    for i in range(theta.size):
        scalar = friction_components(
            params,
            **geometry,
            theta=float(theta[i]),
            theta_dot=float(theta_dot[i]),
            piston_velocity=float(velocity[i]),
            pressure=float(pressure[i]),
        )
        for name, got, arr in zip(FrictionComponents._fields, scalar, arrays, strict=True):
            want = float(arr[i])
            assert type(got) is float
            assert abs(got - want) <= max(1e-13 * abs(want), 1e-13), (name, i, got, want)


def test_scalar_fast_path_input_types():
    # Numpy scalars, ints and 0-d arrays are scalars too (Python floats out, same values
    # as 1-element arrays through numpy, 1e-13 as above); the result is the same whatever
    # scalar type carries the value (exact).
    p = FrictionParameters()
    state = {"theta": 265.0 * DEG, "theta_dot": 0.7, "piston_velocity": 0.03, "pressure": 2e6}
    ref = components(p, **{k: np.array([v]) for k, v in state.items()})
    base = components(p, **state)
    for wrap in (np.float64, np.array, np.longdouble):  # np.array(x): a 0-d array
        got = components(p, **{k: wrap(v) for k, v in state.items()})
        assert all(type(x) is float for x in got)
        assert got == base  # the same float64 values, the same path
    for value, arr in zip(base, ref, strict=True):
        assert abs(value - arr[0]) <= max(1e-13 * abs(arr[0]), 1e-13)
    # Integer state and geometry.
    ints = friction_components(
        p,
        bore=1,
        journal_diameter=1,
        crank_radius=1,
        theta=6,
        theta_dot=150,
        piston_velocity=3,
        pressure=2_000_000,
    )
    floats = friction_components(
        p,
        bore=1.0,
        journal_diameter=1.0,
        crank_radius=1.0,
        theta=6.0,
        theta_dot=150.0,
        piston_velocity=3.0,
        pressure=2e6,
    )
    assert ints == floats
    # With a float32 parameter numpy computes -9.6 * mu in float32; such parameters keep
    # the numpy path for scalars too, so scalar and 1-element results stay equal (exact).
    p32 = FrictionParameters(oil_viscosity=np.float32(0.012), ring_width=np.float32(1.5e-3))
    got = components(p32, **state)
    ref = components(p32, **{k: np.array([v]) for k, v in state.items()})
    assert all(type(x) is float for x in got)
    assert got == tuple(float(arr[0]) for arr in ref)
    # float64 and integer numpy fields are the same numbers as Python floats and ints.
    p64 = FrictionParameters(oil_viscosity=np.float64(0.01), n_valves=np.int64(2))
    assert components(p64, **state) == base


@pytest.mark.parametrize("bad", [0.0, -0.086, float("nan"), float("inf"), np.float64(-1.0)])
@pytest.mark.parametrize("name", ["bore", "journal_diameter", "crank_radius"])
def test_scalar_bad_geometry_rejected(name, bad):
    # Scalars take the fast path, but bad geometry still raises the array path's error.
    state = {"theta": 1.0, "theta_dot": 100.0, "piston_velocity": 2.0, "pressure": 1e6}
    with pytest.raises(ValueError, match=f"{name} \\[m\\] must be finite and > 0"):
        friction_components(FrictionParameters(), **{**GEOMETRY, name: bad}, **state)


@pytest.mark.parametrize("field", ["theta", "theta_dot", "piston_velocity", "pressure"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_scalar_non_finite_state_as_array_path(field, bad):
    # Non-finite scalars go through numpy: results as for a 1-element array (NaN == NaN).
    state = {"theta": 1.0, "theta_dot": 100.0, "piston_velocity": 2.0, "pressure": 1e6, field: bad}
    with np.errstate(all="ignore"):
        got = components(**state)
        ref = components(**{k: np.array([v]) for k, v in state.items()})
    for value, arr in zip(got, ref, strict=True):
        assert type(value) is float
        np.testing.assert_array_equal(value, arr[0])
