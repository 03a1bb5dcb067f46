"""Mass and section model of the crank train, from the engine parameters.

The crankshaft is described as a centreline frame (a "grillage" in the plane
of the throw): members along the shaft axis (front stub, journal halves, crank
pin, rear stub) and along the throw (the two webs), meeting at centreline
intersections, plus lumped rigid bodies (crank gear, flywheel, two
counterweights, the webs' rounded tip pads and the necks between web and
counterweight).

Stiffness and mass follow two different rules at the junctions:

* stiffness: every member is elastic with its own section over its whole
  centreline length, up to the intersections (no rigid zones where a
  journal or the pin runs into a web, or a stub into the gear or flywheel
  hub). The independent beam reference (``tests/reference/crank_grillage.py``)
  computes this "elastic junction" variant and a "rigid junction" one; the
  README states how far apart they are.
* mass: every point of the drawn solid is counted once. The stretch of a
  journal or of the pin inside a web's thickness, and of a stub inside the
  gear or flywheel disk, carries no mass of its own (``Member.mass_start``,
  ``Member.mass_end``): the web plate or the disk already holds it.

The drawing of one web (its mid-plane, crank frame x along the throw, y
out of plane): the plate ``0 <= x <= r``, ``|y| <= web_width / 2``; a tip
pad, the half disk of diameter ``web_width`` beyond the pin axis
(``x > r``); a neck, the strip ``-min(counterweight_offset, d_j / 2) < x <
0`` of the journal-diameter disk on the shaft axis, which joins the plate to
the counterweight box (``-(offset + radial length) < x < -offset``). The
pin's and the journal's sections inside the web thickness lie within this
outline (``web_width >= d_p, d_j``, which the parameters enforce, and
``counterweight_width >= d_j``), so they add nothing. A gear or flywheel
thick enough to reach into its journal (``overhang < (disk thickness +
journal_length) / 2``), or a counterweight narrower than the journal, would
have that overlap counted twice; the default engine is clear of both (by
15 mm at the gear, 5 mm at the flywheel, 45 mm at the counterweight).

Crank frame: z along the shaft axis (K), x along the throw towards the crank
pin, y = z x x. Main bearing 1 is at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .params import EngineParameters

__all__ = [
    "MassProperties",
    "Member",
    "Lump",
    "CrankLayout",
    "crank_layout",
    "crank_mass_properties",
    "rod_mass_properties",
    "piston_mass_properties",
]


@dataclass(frozen=True)
class MassProperties:
    """Mass (kg), centre of mass (m, shape (3,)) and inertia about it (kg m^2, (3, 3))."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @staticmethod
    def combine(parts: list[MassProperties]) -> MassProperties:
        """Mass properties of rigidly joined parts (parallel-axis theorem)."""
        m = sum(p.mass for p in parts)
        if m <= 0.0:
            return MassProperties(0.0, np.zeros(3), np.zeros((3, 3)))
        c = sum(p.mass * p.com for p in parts) / m
        inertia = np.zeros((3, 3))
        for p in parts:
            d = p.com - c
            inertia += p.inertia + p.mass * (d @ d * np.eye(3) - np.outer(d, d))
        return MassProperties(m, c, inertia)

    def about(self, point: np.ndarray) -> np.ndarray:
        """Inertia tensor about ``point`` (kg m^2)."""
        d = self.com - np.asarray(point, dtype=float)
        return self.inertia + self.mass * (d @ d * np.eye(3) - np.outer(d, d))


def _cylinder_inertia(m: float, d: float, length: float) -> np.ndarray:
    """Local (axis, transverse, transverse) principal inertias of a solid cylinder."""
    r2 = (d / 2) ** 2
    return np.array([m * r2 / 2, m * (3 * r2 + length**2) / 12, m * (3 * r2 + length**2) / 12])


def _box_inertia(m: float, a: float, b: float, c: float) -> np.ndarray:
    """Principal inertias of a box with edges a, b, c along its local axes."""
    return np.array([m * (b**2 + c**2) / 12, m * (a**2 + c**2) / 12, m * (a**2 + b**2) / 12])


@dataclass(frozen=True)
class Member:
    """A straight elastic member of the crankshaft centreline frame.

    Parameters
    ----------
    name : str
        Member name (``front_stub``, ``journal1``, ``web1``, ``pin``, ...).
    start, end : ndarray, shape (3,)
        End points on the centreline in the crank frame, m.
    section : {"circle", "rect"}
        Circular (``diameter``) or rectangular section (``width`` along the
        crank-frame y, the out-of-plane direction, ``thickness`` along the
        third axis axis x y).
    """

    name: str
    start: np.ndarray
    end: np.ndarray
    section: Literal["circle", "rect"]
    diameter: float = 0.0
    width: float = 0.0
    thickness: float = 0.0
    #: Fractions of the length between which the member's material is its
    #: own (outside the web or disk it runs into); elasticity runs over 0..1.
    mass_start: float = 0.0
    mass_end: float = 1.0

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    @property
    def axis(self) -> np.ndarray:
        """Unit vector from start to end."""
        return (self.end - self.start) / self.length

    @property
    def frame(self) -> np.ndarray:
        """Rotation (3, 3) whose columns are (axis, y, axis x y) in the crank frame."""
        a = self.axis
        y = np.array([0.0, 1.0, 0.0])
        return np.column_stack([a, y, np.cross(a, y)])

    @property
    def area(self) -> float:
        if self.section == "circle":
            return float(np.pi * self.diameter**2 / 4)
        return self.width * self.thickness

    @property
    def bending_inertia(self) -> float:
        """Second moment of area for deflection along the crank-frame y, m^4."""
        if self.section == "circle":
            return float(np.pi * self.diameter**4 / 64)
        return self.thickness * self.width**3 / 12

    @property
    def torsion_constant(self) -> float:
        """Saint-Venant torsion constant, m^4.

        Circle: pi d^4 / 32. Rectangle b x t (b >= t): Roark's
        b t^3 [1/3 - 0.21 (t/b) (1 - (t/b)^4 / 12)].
        """
        if self.section == "circle":
            return float(np.pi * self.diameter**4 / 32)
        b, t = max(self.width, self.thickness), min(self.width, self.thickness)
        s = t / b
        return b * t**3 * (1 / 3 - 0.21 * s * (1 - s**4 / 12))

    def shear_coefficient(self, poisson: float) -> float:
        """Timoshenko shear coefficient (Cowper 1966)."""
        if self.section == "circle":
            return 6 * (1 + poisson) / (7 + 6 * poisson)
        return 10 * (1 + poisson) / (12 + 11 * poisson)

    def point(self, s: float) -> np.ndarray:
        """Point at fraction ``s`` in [0, 1] along the member."""
        return self.start + s * (self.end - self.start)

    def piece(self, s0: float, s1: float, density: float) -> MassProperties:
        """Mass properties of the member's own material between fractions ``s0`` and ``s1``.

        Only the part inside ``[mass_start, mass_end]`` counts (the rest lies
        inside a web or a disk, which carries it); an empty part is a zero
        mass at the piece's midpoint.
        """
        a, b = max(s0, self.mass_start), min(s1, self.mass_end)
        if b <= a:
            return MassProperties(0.0, self.point((s0 + s1) / 2), np.zeros((3, 3)))
        s0, s1 = a, b
        length = (s1 - s0) * self.length
        m = density * self.area * length
        if self.section == "circle":
            local = _cylinder_inertia(m, self.diameter, length)
        else:
            local = _box_inertia(m, length, self.width, self.thickness)
        rot = self.frame
        inertia = rot @ np.diag(local) @ rot.T
        return MassProperties(m, self.point((s0 + s1) / 2), inertia)


@dataclass(frozen=True)
class Lump:
    """A rigid body attached to a node of the frame (gear, flywheel, counterweight)."""

    name: str
    node: str
    props: MassProperties
    shape: Literal["disk", "box", "pad"]
    size: tuple[float, ...]


@dataclass(frozen=True)
class CrankLayout:
    """Nodes (name -> point, m), members and lumps of the crankshaft."""

    nodes: dict[str, np.ndarray]
    members: tuple[Member, ...]
    lumps: tuple[Lump, ...]

    def member(self, name: str) -> Member:
        for m in self.members:
            if m.name == name:
                return m
        raise KeyError(name)


def disk_strip(radius: float, x0: float, x1: float, thickness: float, density: float,
               centre: np.ndarray) -> MassProperties:
    """The part ``x0 <= x <= x1`` of a disk (axis along z, centre ``centre``).

    Parameters
    ----------
    radius : float
        Disk radius R in m; ``-R <= x0 < x1 <= R`` (x measured from the centre,
        along the crank-frame x).
    thickness : float
        Disk thickness along z in m.
    density : float
        kg/m^3.
    centre : ndarray, shape (3,)
        Disk centre (mid-plane, on its axis) in the crank frame, m.

    Returns
    -------
    MassProperties
        Closed forms of the circular strip (integrals of ``2 sqrt(R^2 - x^2)``
        times 1, x, x^2 and ``(R^2 - x^2)`` over [x0, x1]).
    """
    r2 = radius**2

    def s(x):
        return np.sqrt(max(r2 - x * x, 0.0))

    def asn(x):
        return np.arcsin(np.clip(x / radius, -1.0, 1.0))

    def area(x):  # integral of 2 sqrt(R^2 - x^2)
        return x * s(x) + r2 * asn(x)

    def first(x):  # integral of 2 x sqrt(R^2 - x^2)
        return -2.0 / 3.0 * s(x) ** 3

    def second_x(x):  # integral of 2 x^2 sqrt(R^2 - x^2)
        return 0.25 * (x * (2 * x * x - r2) * s(x) + r2 * r2 * asn(x))

    def second_y(x):  # integral of (2/3) (R^2 - x^2)^(3/2) = int int y^2 dy dx
        return (2.0 / 3.0) * (x * (5 * r2 - 2 * x * x) * s(x) / 8 + 3 * r2 * r2 * asn(x) / 8)

    a = area(x1) - area(x0)
    m = density * thickness * a
    if m <= 0.0:
        return MassProperties(0.0, np.asarray(centre, float).copy(), np.zeros((3, 3)))
    xc = (first(x1) - first(x0)) / a
    ixx_area = second_x(x1) - second_x(x0)  # int x^2 dA about the centre
    iyy_area = second_y(x1) - second_y(x0)  # int y^2 dA
    sxx = density * thickness * ixx_area - m * xc**2  # int (x - xc)^2 dm
    syy = density * thickness * iyy_area  # int y^2 dm
    szz = m * thickness**2 / 12  # int z^2 dm
    inertia = np.diag([syy + szz, sxx + szz, sxx + syy])
    com = np.asarray(centre, float) + np.array([xc, 0.0, 0.0])
    return MassProperties(m, com, inertia)


def crank_layout(p: EngineParameters) -> CrankLayout:
    """The crankshaft's centreline frame and lumped bodies for parameters ``p``.

    Nodes: ``gear`` (gear mid-plane), ``bearing1`` (main bearing 1, origin),
    ``web1_root`` and ``web1_tip`` (web 1 mid-plane on the axis and on the pin
    axis), ``web2_tip``, ``web2_root``, ``bearing2``, ``flywheel``.
    """
    r = p.crank_radius
    z_w1 = p.journal_length / 2 + p.web_thickness / 2
    z_w2 = z_w1 + p.web_thickness + p.pin_length
    z_b2 = z_w2 + p.web_thickness / 2 + p.journal_length / 2
    nodes = {
        "gear": np.array([0.0, 0.0, -p.gear_overhang]),
        "bearing1": np.zeros(3),
        "web1_root": np.array([0.0, 0.0, z_w1]),
        "web1_tip": np.array([r, 0.0, z_w1]),
        "web2_tip": np.array([r, 0.0, z_w2]),
        "web2_root": np.array([0.0, 0.0, z_w2]),
        "bearing2": np.array([0.0, 0.0, z_b2]),
        "flywheel": np.array([0.0, 0.0, z_b2 + p.flywheel_overhang]),
    }
    dj, dp = p.journal_diameter, p.pin_diameter
    n = nodes
    # the stretch of a journal or the pin inside a web (half its thickness at
    # each junction) and of a stub inside the gear or flywheel disk (half the
    # disk thickness) belongs to the web or the disk: mass fractions below
    half_t = p.web_thickness / 2
    l_j1 = float(z_w1)
    l_p = float(z_w2 - z_w1)
    l_j2 = float(z_b2 - z_w2)
    l_fs, l_rs = p.gear_overhang, p.flywheel_overhang

    def frac(x, length):
        return min(max(x / length, 0.0), 1.0)

    members = (
        Member("front_stub", n["gear"], n["bearing1"], "circle", diameter=dj,
               mass_start=frac(p.gear_thickness / 2, l_fs)),
        Member("journal1", n["bearing1"], n["web1_root"], "circle", diameter=dj,
               mass_end=1.0 - frac(half_t, l_j1)),
        Member("web1", n["web1_root"], n["web1_tip"], "rect", width=p.web_width,
               thickness=p.web_thickness),
        Member("pin", n["web1_tip"], n["web2_tip"], "circle", diameter=dp,
               mass_start=frac(half_t, l_p), mass_end=1.0 - frac(half_t, l_p)),
        Member("web2", n["web2_tip"], n["web2_root"], "rect", width=p.web_width,
               thickness=p.web_thickness),
        Member("journal2", n["web2_root"], n["bearing2"], "circle", diameter=dj,
               mass_start=frac(half_t, l_j2)),
        Member("rear_stub", n["bearing2"], n["flywheel"], "circle", diameter=dj,
               mass_end=1.0 - frac(p.flywheel_thickness / 2, l_rs)),
    )
    rho = p.density
    lumps = []
    for name, node, d, t in (
        ("gear", "gear", p.gear_diameter, p.gear_thickness),
        ("flywheel", "flywheel", p.flywheel_diameter, p.flywheel_thickness),
    ):
        m = rho * np.pi * d**2 / 4 * t
        local = _cylinder_inertia(m, d, t)  # axis along z
        inertia = np.diag([local[1], local[2], local[0]])
        lumps.append(Lump(name, node, MassProperties(m, n[node].copy(), inertia), "disk", (d, t)))
    a, b, t = p.counterweight_radial_length, p.counterweight_width, p.web_thickness
    for i in (1, 2):
        node = f"web{i}_root"
        m = rho * a * b * t
        com = n[node] + np.array([-(p.counterweight_offset + a / 2), 0.0, 0.0])
        inertia = np.diag(_box_inertia(m, a, b, t))
        lumps.append(Lump(f"counterweight{i}", node, MassProperties(m, com, inertia), "box",
                          (a, b, t)))
    # the webs' rounded ends (see the module docstring): the tip pad beyond
    # the pin axis, carried by the web tip, and the neck to the counterweight
    w_half, r_j = p.web_width / 2, dj / 2
    neck = min(p.counterweight_offset, r_j)
    for i in (1, 2):
        tip, root = f"web{i}_tip", f"web{i}_root"
        pad = disk_strip(w_half, 0.0, w_half, t, rho, n[tip])
        lumps.append(Lump(f"web{i}_tip_pad", tip, pad, "pad", (p.web_width, t)))
        neck_props = disk_strip(r_j, -neck, 0.0, t, rho, n[root])
        lumps.append(Lump(f"web{i}_neck", root, neck_props, "pad", (dj, t)))
    return CrankLayout(nodes, members, tuple(lumps))


def crank_mass_properties(p: EngineParameters) -> MassProperties:
    """Mass properties of the whole (rigid) crankshaft in the crank frame."""
    lay = crank_layout(p)
    parts = [m.piece(0.0, 1.0, p.density) for m in lay.members]
    parts += [lump.props for lump in lay.lumps]
    return MassProperties.combine(parts)


def rod_mass_properties(p: EngineParameters) -> MassProperties:
    """Rigid connecting rod in its own frame (x from big end to small end, z along K).

    The in-plane inertia about z through the centre of mass is
    ``rod_inertia_cg``; the out-of-plane one (about y) is taken equal to it
    (the rod is long and thin in both planes), and the one about the rod axis
    is that of its shank section, a small term that only the out-of-plane
    constraint reacts to.
    """
    w, d = p.rod_shank_width, p.rod_shank_depth
    ixx = p.rod_mass * (w**2 + d**2) / 12
    inertia = np.diag([ixx, p.rod_inertia_cg, p.rod_inertia_cg])
    return MassProperties(p.rod_mass, np.array([p.rod_cg_from_big_end, 0.0, 0.0]), inertia)


def piston_mass_properties(p: EngineParameters) -> MassProperties:
    """Piston assembly in its own frame (origin at the gudgeon pin, x along I).

    Its centre of mass is taken at the pin; its inertia is that of a solid
    cylinder of bore diameter and piston height, which only the constraint
    reactions see (the piston does not rotate).
    """
    m = p.piston_mass
    local = _cylinder_inertia(m, p.bore, p.piston_length)
    return MassProperties(m, np.zeros(3), np.diag(local))
