"""Hand closed forms of the crankshaft drawing: mass, centre of mass, inertia.

The drawing as the beam reference (:mod:`tests.reference.crank_grillage`)
reads it, every point of the solid counted once (crank frame: z along the
shaft from main bearing 1, x along the throw, y = z x x):

* gear disk and flywheel disk (diameter, thickness, mid-plane at the
  overhang in front of main bearing 1 / behind main bearing 2);
* the shaft line, diameter d_j, from the gear's rear face to web 1 and from
  web 2 to the flywheel's front face (stub and journal one cylinder);
* the crank pin, d_p, between the webs (length ``pin_length``, at x = r);
* per web, thickness t: the plate 0 <= x <= r, |y| <= b/2 (a box); the tip
  pad, a half disk of diameter b beyond the pin axis; the neck, the strip
  -min(c_off, d_j/2) <= x <= 0 of the journal-diameter disk on the axis;
* per web a counterweight box, -(c_off + c_len) <= x <= -c_off, width c_w.

Only textbook formulas (solid cylinder, box, half disk, circular strip) and
the parallel-axis theorem; no import of the package under test. ``geom`` is
anything with the drawing's fields (``EngineParameters``, or
``crank_grillage.CrankGeometry``).
"""

from __future__ import annotations

import math

import numpy as np


def _solid(m: float, com, inertia_c) -> tuple[float, np.ndarray, np.ndarray]:
    return m, np.asarray(com, float), np.asarray(inertia_c, float)


def cylinder_z(rho, d, z0, z1, x=0.0):
    """Solid cylinder along z: I about its centre diag(m (3R^2 + L^2)/12 (x2), m R^2/2)."""
    length = z1 - z0
    m = rho * math.pi * d**2 / 4 * length
    r2 = (d / 2) ** 2
    tr = m * (3 * r2 + length**2) / 12
    return _solid(m, (x, 0.0, (z0 + z1) / 2), np.diag([tr, tr, m * r2 / 2]))


def box(rho, x0, x1, width_y, z_mid, thickness_z):
    """Box x0..x1 by width_y (centred on y = 0) by thickness_z about z_mid."""
    a, b, c = x1 - x0, width_y, thickness_z
    m = rho * a * b * c
    return _solid(m, ((x0 + x1) / 2, 0.0, z_mid),
                  np.diag([m * (b**2 + c**2) / 12, m * (a**2 + c**2) / 12,
                           m * (a**2 + b**2) / 12]))


def half_disk(rho, radius, thickness, x_flat, z_mid):
    """Half disk x >= x_flat of radius R, thickness t along z.

    Centroid 4R/(3 pi) from the flat side; about the flat side's centre
    int x^2 dA = int y^2 dA = pi R^4 / 8.
    """
    m = rho * thickness * math.pi * radius**2 / 2
    xb = 4 * radius / (3 * math.pi)
    jxx = m * radius**2 / 4 - m * xb**2  # int (x - xc)^2 dm
    jyy = m * radius**2 / 4  # int y^2 dm
    jzz = m * thickness**2 / 12  # int z^2 dm
    return _solid(m, (x_flat + xb, 0.0, z_mid), np.diag([jyy + jzz, jxx + jzz, jxx + jyy]))


def disk_strip(rho, radius, thickness, x0, x1, z_mid):
    """Strip x0 <= x <= x1 of a disk of radius R centred on the axis (x, y = 0).

    Antiderivatives of the chord 2 sqrt(R^2 - x^2) times 1, x, x^2 and of
    int y^2 dy = (2/3) (R^2 - x^2)^(3/2) (Gradshteyn and Ryzhik 2.271).
    """
    R2 = radius**2

    def s(x):
        return math.sqrt(max(R2 - x * x, 0.0))

    def a(x):
        return math.asin(max(-1.0, min(1.0, x / radius)))

    def f0(x):
        return x * s(x) + R2 * a(x)

    def f1(x):
        return -2.0 / 3.0 * s(x) ** 3

    def f2(x):
        return x * (2 * x * x - R2) * s(x) / 4 + R2**2 * a(x) / 4

    def fy(x):
        return 2.0 / 3.0 * (x * (5 * R2 - 2 * x * x) * s(x) / 8 + 3 * R2**2 * a(x) / 8)

    area = f0(x1) - f0(x0)
    m = rho * thickness * area
    xc = (f1(x1) - f1(x0)) / area
    jxx = rho * thickness * (f2(x1) - f2(x0)) - m * xc**2
    jyy = rho * thickness * (fy(x1) - fy(x0))
    jzz = m * thickness**2 / 12
    return _solid(m, (xc, 0.0, z_mid), np.diag([jyy + jzz, jxx + jzz, jxx + jyy]))


def disk_z(rho, d, thickness, z_mid):
    """Solid disk on the axis (a short cylinder)."""
    return cylinder_z(rho, d, z_mid - thickness / 2, z_mid + thickness / 2)


def drawing_solids(geom) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """name -> (mass kg, centre of mass m (3,), inertia about it kg m^2 (3, 3))."""
    g, rho = geom, geom.density
    r, t = g.crank_radius, g.web_thickness
    z_j1 = g.journal_length / 2
    z_w1 = z_j1 + t / 2  # web 1 mid-plane
    z_w2 = z_w1 + t + g.pin_length
    z_j2 = z_w2 + t / 2
    z_b2 = z_j2 + g.journal_length / 2
    z_g, z_f = -g.gear_overhang, z_b2 + g.flywheel_overhang
    out = {
        "gear": disk_z(rho, g.gear_diameter, g.gear_thickness, z_g),
        "flywheel": disk_z(rho, g.flywheel_diameter, g.flywheel_thickness, z_f),
        "front_shaft": cylinder_z(rho, g.journal_diameter, z_g + g.gear_thickness / 2, z_j1),
        "rear_shaft": cylinder_z(rho, g.journal_diameter, z_j2, z_f - g.flywheel_thickness / 2),
        "pin": cylinder_z(rho, g.pin_diameter, z_w1 + t / 2, z_w2 - t / 2, x=r),
    }
    neck = min(g.counterweight_offset, g.journal_diameter / 2)
    for i, z in ((1, z_w1), (2, z_w2)):
        out[f"plate{i}"] = box(rho, 0.0, r, g.web_width, z, t)
        out[f"tip_pad{i}"] = half_disk(rho, g.web_width / 2, t, r, z)
        out[f"neck{i}"] = disk_strip(rho, g.journal_diameter / 2, t, -neck, 0.0, z)
        c0 = -(g.counterweight_offset + g.counterweight_radial_length)
        out[f"counterweight{i}"] = box(rho, c0, -g.counterweight_offset,
                                       g.counterweight_width, z, t)
    return out


def drawing_totals(geom) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, centre of mass m (3,), inertia tensor about main bearing 1 kg m^2 (3, 3))."""
    m_tot, first, tensor = 0.0, np.zeros(3), np.zeros((3, 3))
    for m, c, ic in drawing_solids(geom).values():
        m_tot += m
        first += m * c
        tensor += ic + m * (c @ c * np.eye(3) - np.outer(c, c))
    return m_tot, first / m_tot, tensor
