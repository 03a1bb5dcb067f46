"""Checks of the independent crankshaft FE reference itself (not of the package)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from .crank_grillage import (
    TX,
    TZ,
    CrankGeometry,
    Material,
    Member,
    W,
    bearing_dofs,
    build_frame,
    circular_section,
    crank_bodies,
    crank_model,
    crank_modes,
    grillage_element,
    przemieniecki_stiffness,
    rigid_rotation_vector,
    solve_modes,
    throw_torsional_stiffness_beam_theory,
    throw_torsional_stiffness_fe,
    throw_torsional_stiffness_ker_wilson,
    timoshenko_bending_matrices,
    web_section,
)

STEEL = Material(2.1e11, 0.3, 7850.0)


def straight_shaft(length: float, diameter: float, n_elements: int):
    """A uniform circular shaft along z, built with the generic frame builder."""
    sec = circular_section(diameter, STEEL.poisson_ratio)
    model = build_frame(
        {"A": (0.0, 0.0), "B": (0.0, length)},
        [Member("AB", "A", "B", sec, "journal")],
        [],
        STEEL,
        n_elements,
    )
    return model, sec


def dofs_of(model, component: int) -> list[int]:
    return list(range(component, model.n_dofs, 3))


# ---------------------------------------------------------------- element
def test_element_stiffness_equals_przemieniecki_closed_form():
    # The quadrature of the interdependent shape functions must reproduce the
    # closed-form shear-deformable stiffness; tolerance: rounding (1e-10 rel).
    for sec in (circular_section(0.045, 0.3), web_section(0.08, 0.02, 0.3)):
        for length in (0.004, 0.034, 1.0):
            kb, ks, _ = timoshenko_bending_matrices(length, sec, STEEL)
            ref = przemieniecki_stiffness(length, sec, STEEL)
            assert np.allclose(kb + ks, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


def test_element_mass_equals_timoshenko_consistent_mass_closed_form():
    # Closed-form Timoshenko consistent mass (Przemieniecki 1968, Friedman &
    # Kosmatka 1993): translation part rho A L/(1+P)^2 [...], rotary part
    # rho I/((1+P)^2 L) [...].  Tolerance: rounding (1e-10 rel).
    sec = web_section(0.08, 0.02, 0.3)
    L = 0.01
    E, G, rho = STEEL.young_modulus, STEEL.shear_modulus, STEEL.density
    A, I, kap = sec.area, sec.inertia, sec.shear_coefficient
    P = 12 * E * I / (kap * G * A * L**2)
    t = rho * A * L / (1 + P) ** 2
    m11 = 13 / 35 + 7 * P / 10 + P**2 / 3
    m12 = (11 / 210 + 11 * P / 120 + P**2 / 24) * L
    m13 = 9 / 70 + 3 * P / 10 + P**2 / 6
    m14 = -(13 / 420 + 3 * P / 40 + P**2 / 24) * L
    m22 = (1 / 105 + P / 60 + P**2 / 120) * L**2
    m24 = -(1 / 140 + P / 60 + P**2 / 120) * L**2
    mt = t * np.array(
        [
            [m11, m12, m13, m14],
            [m12, m22, -m14, m24],
            [m13, -m14, m11, -m12],
            [m14, m24, -m12, m22],
        ]
    )
    q = rho * I / ((1 + P) ** 2 * L)
    r12 = (1 / 10 - P / 2) * L
    r22 = (2 / 15 + P / 6 + P**2 / 3) * L**2
    r24 = (-1 / 30 - P / 6 + P**2 / 6) * L**2
    mr = q * np.array(
        [
            [6 / 5, r12, -6 / 5, r12],
            [r12, r22, -r12, r24],
            [-6 / 5, -r12, 6 / 5, -r12],
            [r12, r24, -r12, r22],
        ]
    )
    _, _, m = timoshenko_bending_matrices(L, sec, STEEL)
    assert np.allclose(m, mt + mr, rtol=1e-10, atol=1e-10 * np.abs(m).max())


def test_element_rigid_body_modes_have_no_strain_energy():
    # Translation w, rotation about x and about z of an element along x or z
    # must give zero nodal forces; tolerance: 1e-9 of the stiffness scale.
    sec = circular_section(0.045, 0.3)
    for start, end in (((0.0, 0.0), (0.0, 0.01)), ((0.0, 0.0), (0.01, 0.0))):
        kb, ks, kt, _ = grillage_element(start, end, sec, STEEL)
        k = kb + ks + kt
        for rig in (
            [1, 0, 0, 1, 0, 0],  # w translation
            [-start[1], 1, 0, -end[1], 1, 0],  # rotation about x: w = -z
            [start[0], 0, 1, end[0], 0, 1],  # rotation about z: w = x
        ):
            assert np.abs(k @ np.array(rig, float)).max() < 1e-9 * np.abs(k).max()


# ---------------------------------------------------- straight uniform shaft
def test_free_free_torsion_of_straight_shaft():
    L, d, N = 0.5, 0.04, 20
    model, _ = straight_shaft(L, d, N)
    # torsion is uncoupled from bending on a straight shaft: hold w, theta_x
    freq, _ = solve_modes(model, dofs_of(model, W) + dofs_of(model, TX))
    c = math.sqrt(STEEL.shear_modulus / STEEL.density)
    assert abs(freq[0]) < 1e-3  # rigid rotation
    n = np.arange(1, 4)
    exact = n * math.pi / L * c / (2 * math.pi)
    # (a) The FE is exactly the linear-element dispersion relation
    # omega^2 = 6 (c/h)^2 (1 - cos x)/(2 + cos x), x = n pi/N: tolerance 1e-9
    # (rounding), pins down the torsion stiffness and consistent mass.
    h, x = L / N, n * math.pi / N
    discrete = c / h * np.sqrt(6 * (1 - np.cos(x)) / (2 + np.cos(x))) / (2 * math.pi)
    assert np.allclose(freq[1:4], discrete, rtol=1e-9)
    # (b) Against the continuum n pi/L sqrt(G/rho)/(2 pi).  A linear element
    # with consistent mass over-estimates by (n pi/N)^2/24: 0.103 % for n = 1
    # at N = 20, so the 0.1 % target is met by the fundamental only to
    # 0.11 %; at N = 64 all of the first three are within 0.1 %.
    assert abs(freq[1] / exact[0] - 1) < 1.1e-3
    model64, _ = straight_shaft(L, d, 64)
    f64, _ = solve_modes(model64, dofs_of(model64, W) + dofs_of(model64, TX))
    assert np.all(np.abs(f64[1:4] / exact - 1) < 1e-3)


def _simply_supported_bending(L, d, N):
    model, sec = straight_shaft(L, d, N)
    fixed = [model.dof("A", W), model.dof("B", W)] + dofs_of(model, TZ)
    freq, _ = solve_modes(model, fixed)
    return freq, sec


def test_simply_supported_slender_shaft_vs_euler_bernoulli():
    # L/d = 100: shear and rotary inertia change f1..f3 by < 0.2 %, so the
    # Timoshenko FE must match Euler-Bernoulli within 0.5 % (brief).
    L, d = 1.0, 0.01
    freq, sec = _simply_supported_bending(L, d, 20)
    n = np.arange(1, 4)
    eb = (
        (n * math.pi / L) ** 2
        * math.sqrt(STEEL.young_modulus * sec.inertia / (STEEL.density * sec.area))
        / (2 * math.pi)
    )
    assert np.all(np.abs(freq[:3] / eb - 1) < 5e-3)


def timoshenko_simply_supported(L, sec, n):
    """Lower root of the Timoshenko frequency equation for w ~ sin(n pi x/L)."""
    E, G, rho = STEEL.young_modulus, STEEL.shear_modulus, STEEL.density
    A, I, kap = sec.area, sec.inertia, sec.shear_coefficient
    k = n * math.pi / L
    # (kGA k^2 - rho A W)(E I k^2 + kGA - rho I W) - (kGA k)^2 = 0, W = omega^2
    a = rho * A * rho * I
    b = -(kap * G * A * k**2 * rho * I + rho * A * (E * I * k**2 + kap * G * A))
    c = kap * G * A * k**2 * E * I * k**2
    omega2 = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return math.sqrt(omega2) / (2 * math.pi)


def test_simply_supported_thick_shaft_vs_timoshenko_closed_form():
    # L/d = 5: Euler-Bernoulli is off by several % here; the FE must match the
    # Timoshenko closed form within 0.5 % (brief) for the first three modes.
    L, d = 0.25, 0.05
    freq, sec = _simply_supported_bending(L, d, 20)
    exact = np.array([timoshenko_simply_supported(L, sec, n) for n in (1, 2, 3)])
    assert np.all(np.abs(freq[:3] / exact - 1) < 5e-3)
    eb1 = (
        (math.pi / L) ** 2
        * math.sqrt(STEEL.young_modulus * sec.inertia / (STEEL.density * sec.area))
        / (2 * math.pi)
    )
    # and the case is really thick: shear/rotary inertia matter (> 2 %)
    assert freq[0] / eb1 < 0.98


# --------------------------------------------------------------- crankshaft
def test_crank_convergence_8_to_16_elements():
    # Lowest three frequencies change by < 0.2 % from 8 to 16 elements/member.
    f8 = crank_modes(CrankGeometry(), 8).frequencies_hz[:3]
    f16 = crank_modes(CrankGeometry(), 16).frequencies_hz[:3]
    assert np.all(np.abs(f16 / f8 - 1) < 2e-3)


def test_crank_has_exactly_one_zero_mode_the_rigid_rotation():
    # With w held at B1 and B2, exactly one |f| < 1e-3 Hz before removal,
    # and it is the rigid rotation about z (MAC > 0.9999).  The next mode is
    # far above (> 10 Hz), so the threshold is not borderline.
    res = crank_modes(CrankGeometry(), 8)
    zero = np.abs(res.all_frequencies_hz) < 1e-3
    assert zero.sum() == 1
    assert res.rigid_frequencies_hz.size == 1
    assert res.frequencies_hz[0] > 10.0
    model = res.model
    freq, phi = solve_modes(model, bearing_dofs(model))
    v = phi[:, np.flatnonzero(np.abs(freq) < 1e-3)[0]]
    r = rigid_rotation_vector(model)
    M = model.mass
    mac = (v @ M @ r) ** 2 / ((v @ M @ v) * (r @ M @ r))
    assert mac > 0.9999


def test_crank_without_supports_has_three_zero_modes():
    # Free-free: w translation, rotation about x and about z -> 3 zero modes.
    model = crank_model(CrankGeometry(), 4)
    freq, _ = solve_modes(model, [])
    assert np.sum(np.abs(freq) < 1e-3) == 3
    assert freq[3] > 10.0


def test_rigid_rotation_inertia_equals_polar_inertia_of_the_shaft():
    # The consistent mass integrates a rigid rotation exactly, so r^T M r must
    # equal the polar moment of inertia about z computed by hand (1e-12 rel).
    g = CrankGeometry()
    model = crank_model(g, 3)
    r = rigid_rotation_vector(model)
    rho = g.density
    nodes = g.node_positions()
    j = circular_section(g.journal_diameter, g.poisson_ratio)
    p = circular_section(g.pin_diameter, g.poisson_ratio)
    web = web_section(g.web_width, g.web_thickness, g.poisson_ratio)
    journal_len = nodes["F"][1] - nodes["G"][1] - (nodes["A2"][1] - nodes["A1"][1])
    pin_len = nodes["C2"][1] - nodes["C1"][1]
    expected = rho * j.polar_moment * journal_len
    expected += rho * pin_len * (p.polar_moment + p.area * g.crank_radius**2)
    expected += 2 * rho * (web.area * g.crank_radius**3 / 3 + web.inertia * g.crank_radius)
    for b in crank_bodies(g):
        expected += b.izz + b.mass * b.offset_x**2
    assert r @ model.mass @ r == pytest.approx(expected, rel=1e-12)


def test_energy_fractions_sum_to_one_and_sensors_are_reported():
    res = crank_modes(CrankGeometry(), 8, n_modes=6)
    assert len(res.frequencies_hz) == 6
    assert np.all(np.diff(res.frequencies_hz) > 0)
    for e, s in zip(res.energy, res.shapes, strict=True):
        assert e.total() == pytest.approx(1.0, abs=1e-9)
        assert sum(sum(v) for v in e.by_member.values()) == pytest.approx(1.0, abs=1e-9)
        assert s.w.shape == s.x.shape == s.z.shape == s.theta_x.shape == s.theta_z.shape
        assert s.at("B1")[0] == 0.0 and s.at("B2")[0] == 0.0  # supports
    for name in ("G", "B1", "F"):
        assert res.theta_z_sensors[name].shape == (6,)
    # the first mode dominated by shaft-line twist is a torsion of the
    # journals/pin with gear and flywheel in antiphase
    k = next(i for i, e in enumerate(res.energy) if e.twist_family > 0.8)
    assert res.energy[k].shaft_torsion > 0.8
    assert res.theta_z_sensors["G"][k] * res.theta_z_sensors["F"][k] < 0


# ------------------------------------------------------ throw stiffness
def test_throw_stiffness_fe_equals_beam_theory_and_is_mesh_independent():
    # A pure torque gives pure torsion of journals/pin and pure bending of the
    # webs; the Timoshenko element is exact for nodal loads: 1e-9 rel.
    g = CrankGeometry()
    k1 = throw_torsional_stiffness_fe(g, 1)
    assert k1 == pytest.approx(throw_torsional_stiffness_beam_theory(g), rel=1e-9)
    assert throw_torsional_stiffness_fe(g, 7) == pytest.approx(k1, rel=1e-9)


def test_throw_stiffness_fe_vs_ker_wilson_within_factor_three():
    # Empirical equivalent-length formulas are rough: only a factor 3.
    k_fe = throw_torsional_stiffness_fe(CrankGeometry())
    k_kw = throw_torsional_stiffness_ker_wilson(CrankGeometry())
    assert k_fe > 0 and k_kw > 0
    assert 1 / 3 < k_fe / k_kw < 3
