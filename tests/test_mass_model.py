"""The crankshaft's mass model against hand closed forms of the drawing (issue 12, item 5)."""

from __future__ import annotations

import numpy as np
import pytest

from crank_slider import CrankSlider, ElasticSpec, EngineParameters
from crank_slider import _pin as P
from crank_slider.geometry import crank_mass_properties, disk_strip
from tests.reference import drawing

P0 = EngineParameters.default()
# the default drawing; a larger one with the counterweight clear of the
# journal's disk (the neck is then the whole half disk); one with a thick
# gear and flywheel hub
DRAWINGS = {
    "default": P0,
    "wide_gap": P0.scaled(1.2, geometry=True).replace(counterweight_offset=0.03),
    "thick_disks": P0.replace(gear_thickness=0.04, flywheel_thickness=0.05),
}


@pytest.mark.parametrize("name", sorted(DRAWINGS))
def test_crank_mass_properties_equal_the_drawings_closed_forms(name):
    # every point of the drawn solid once (journal and pin stretches inside
    # the webs and stubs inside the disks not twice; tip pads and necks
    # included): mass, centre of mass and inertia tensor about main bearing
    # 1 against cylinders, boxes, half disks and circular strips summed by
    # hand; 1e-12 relative (rounding; the same formulas, written twice)
    p = DRAWINGS[name]
    m, com, tensor = drawing.drawing_totals(p)
    mp = crank_mass_properties(p)
    assert mp.mass == pytest.approx(m, rel=1e-12)
    assert np.allclose(mp.com, com, rtol=1e-12, atol=1e-15)
    about = mp.about(np.zeros(3))
    assert np.allclose(about, tensor, rtol=1e-12, atol=1e-12 * np.abs(tensor).max())
    assert p.crankshaft_inertia == pytest.approx(tensor[2, 2], rel=1e-12)


def test_default_crank_weighs_what_the_drawing_does():
    # issue 12 item 5: the old lumping gave 27.66 kg (four 10 mm stretches
    # of the 45 mm journal and pin inside the webs counted twice, 0.50 kg;
    # the stubs inside gear and flywheel too, 0.37 kg; no tip pads, 0.79 kg,
    # nor necks, 0.14 kg): the drawing is 27.71 kg. 5 g bound: the figure
    # quoted in the README to 2 decimals.
    assert crank_mass_properties(P0).mass == pytest.approx(27.712, abs=0.005)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_elastic_plant_bodies_carry_the_drawing(n):
    # the segments of the lumped elastic crankshaft (Pinocchio bodies at zero
    # deflection, theta = 0: crank frame = world) sum to the drawing's mass,
    # first moment and inertia tensor; 1e-10 relative (rounding through the
    # URDF text, 17 significant digits, and Pinocchio's placements)
    plant = CrankSlider(P0, spec=ElasticSpec(crank_segments=n))
    model, data = plant.model, plant.data
    q0, _ = plant.assemble(0.0)
    P.forward_kinematics(model, data, q0)
    m_tot, first, tensor = 0.0, np.zeros(3), np.zeros((3, 3))
    for jid in range(1, model.njoints):
        name = model.names[jid]
        if name.startswith(("rod", "piston", "bearing2_shell")):
            continue
        world = data.oMi[jid].act(model.inertias[jid])
        c = np.asarray(world.lever)
        m_tot += world.mass
        first += world.mass * c
        tensor += np.asarray(world.inertia) + world.mass * (c @ c * np.eye(3) - np.outer(c, c))
    m, com, ref = drawing.drawing_totals(P0)
    assert m_tot == pytest.approx(m, rel=1e-10)
    assert np.allclose(first / m_tot, com, rtol=1e-10, atol=1e-13)
    assert np.allclose(tensor, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


def test_disk_strip_closed_form_against_quadrature():
    # geometry.disk_strip's antiderivatives against a midpoint-rule sum over
    # a 4000 x 4000 grid of the strip (error ~ 1/N^1.5 at the circle's edge:
    # 1e-5 relative bound)
    R, t, rho = 0.03, 0.02, 7850.0
    x0, x1 = -0.012, 0.021
    mp = disk_strip(R, x0, x1, t, rho, np.zeros(3))
    n = 4000
    xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
    ys = -R + (np.arange(n) + 0.5) * 2 * R / n
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    inside = X**2 + Y**2 <= R**2
    da = (x1 - x0) / n * 2 * R / n
    m = rho * t * da * inside.sum()
    xc = (X * inside).sum() / inside.sum()
    jxx = rho * t * da * ((X - xc) ** 2 * inside).sum()
    jyy = rho * t * da * (Y**2 * inside).sum()
    assert mp.mass == pytest.approx(m, rel=1e-5)
    assert mp.com[0] == pytest.approx(xc, rel=1e-5)
    assert mp.inertia[2, 2] == pytest.approx(jxx + jyy, rel=1e-5)
    assert mp.inertia[0, 0] == pytest.approx(jyy + m * t**2 / 12, rel=1e-5)
