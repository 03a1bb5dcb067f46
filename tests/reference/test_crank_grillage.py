"""Checks of the independent crankshaft FE reference itself (not of the package)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from . import drawing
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
    crank_members,
    crank_model,
    crank_modes,
    grillage_element,
    przemieniecki_stiffness,
    rigid_rotation_vector,
    rigid_vectors,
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


def test_closed_forms_of_the_drawing_agree_with_each_other():
    # The strip formula over [0, R] is the half disk, over [-R, R] the full
    # disk (a cylinder); its area over [-R, R] is pi R^2. Rounding: 1e-12.
    R, t, rho = 0.04, 0.02, 7850.0
    m_s, c_s, i_s = drawing.disk_strip(rho, R, t, 0.0, R, 0.0)
    m_h, c_h, i_h = drawing.half_disk(rho, R, t, 0.0, 0.0)
    assert m_s == pytest.approx(m_h, rel=1e-12)
    assert np.allclose(c_s, c_h, rtol=1e-12, atol=1e-15)
    assert np.allclose(i_s, i_h, rtol=1e-12, atol=1e-15)
    m_f, c_f, i_f = drawing.disk_strip(rho, R, t, -R, R, 0.0)
    m_c, c_c, i_c = drawing.cylinder_z(rho, 2 * R, -t / 2, t / 2)
    assert m_f == pytest.approx(m_c, rel=1e-12)
    assert np.allclose(i_f, i_c, rtol=1e-12, atol=1e-15)


def _drawing_moments(model):
    """Mass, static moments and inertias the FE mass matrix gives for rigid motions."""
    v = rigid_vectors(model)
    M = model.mass
    return {
        "mass": v["w"] @ M @ v["w"],
        "m_x": v["w"] @ M @ v["rz"],  # sum m x: velocity x under a rotation about z
        "m_z": -(v["w"] @ M @ v["rx"]),  # sum m z
        "i_zz": v["rz"] @ M @ v["rz"],
        "i_xx": v["rx"] @ M @ v["rx"],
        "i_xz": v["rx"] @ M @ v["rz"],  # the tensor's xz entry, -int x z dm
    }


@pytest.mark.parametrize("junctions,hubs", [("elastic", "elastic"), ("rigid", "rigid")])
def test_fe_mass_matrix_has_the_drawings_mass_and_moments(junctions, hubs):
    # The consistent Timoshenko mass integrates a rigid motion exactly, the
    # rigid bodies are exact, and every point of the drawing is counted once
    # (junction zones massless): mass, static moments and inertias about
    # main bearing 1 must equal the hand closed forms of the drawing
    # (tests/reference/drawing.py: cylinders, boxes, half disks, circular
    # strips). Tolerance 1e-10 relative: the tip pads and necks are
    # integrated by quadrature in the FE (epsrel 1e-13), the rest is rounding.
    g = CrankGeometry()
    m, com, tensor = drawing.drawing_totals(g)
    got = _drawing_moments(crank_model(g, 3, junctions=junctions, hubs=hubs))
    assert got["mass"] == pytest.approx(m, rel=1e-10)
    assert got["m_x"] == pytest.approx(m * com[0], rel=1e-10)
    assert got["m_z"] == pytest.approx(m * com[2], rel=1e-10)
    assert got["i_zz"] == pytest.approx(tensor[2, 2], rel=1e-10)
    assert got["i_xx"] == pytest.approx(tensor[0, 0], rel=1e-10)
    assert got["i_xz"] == pytest.approx(tensor[0, 2], rel=1e-10)
    # and the drawing is not the old double-counting lumping: 27.66 kg had
    # the journal and pin stretches inside the webs and the stubs inside the
    # disks twice, and no tip pads or necks (4 x 0.125 + 0.375 - 2 x 0.395
    # - 2 x 0.068 kg); 27.71 kg from the closed forms, 0.01 kg bound
    assert m == pytest.approx(27.712, abs=0.01)


def test_rigid_junctions_only_raise_frequencies():
    # Making a zone rigid constrains the same masses (the zone carries none):
    # by the min-max principle every frequency can only rise. Tolerance:
    # 1e-9 relative (eigensolver rounding).
    g = CrankGeometry()
    base = crank_modes(g, 4, n_modes=6).frequencies_hz
    for kw in ({"junctions": "rigid"}, {"hubs": "rigid"}, {"junctions": "rigid", "hubs": "rigid"}):
        f = crank_modes(g, 4, n_modes=6, **kw).frequencies_hz
        assert np.all(f >= base * (1 - 1e-9)), (kw, f, base)
        assert f[1] > base[1] * 1.05  # and the torsion mode feels it (measured 12-29 %)
    with pytest.raises(ValueError, match="junctions"):
        crank_modes(g, 4, junctions="stiff")


def test_tip_pad_lowers_the_torsion_mode():
    # The overhang beyond the pin axis (half the web width) adds polar
    # inertia to the throw; removing it (density of the pads -> 0 is not a
    # parameter, so compare with the pads' bodies dropped) must raise the
    # first torsion mode, by roughly its inertia share: the issue quotes
    # 10-15 % for the beam model; measured here 12.3 % (1218 -> 1085 Hz),
    # bound 5-20 %.
    g = CrankGeometry()
    model = crank_model(g, 4)
    members, links = crank_members(g)
    bodies = [b for b in crank_bodies(g) if not b.name.startswith("tip_pad")]
    bare = build_frame(g.node_positions(), members, bodies, g.material, 4, links)
    f_pad = solve_modes(model, bearing_dofs(model))[0]
    f_bare = solve_modes(bare, bearing_dofs(bare))[0]
    k = 2  # index 0 is the rigid rotation; 1 flywheel rocking; 2 torsion
    assert 1.05 < f_bare[k] / f_pad[k] < 1.20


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
