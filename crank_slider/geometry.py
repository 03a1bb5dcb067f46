"""Mass and section model of the crank train, from the engine parameters.

The crankshaft is described as a centreline frame (a "grillage" in the plane
of the throw): members along the shaft axis (front stub, journal halves, crank
pin, rear stub) and along the throw (the two webs), meeting at centreline
intersections, plus lumped rigid bodies (crank gear, flywheel, two
counterweights). Every member carries its own section's mass and elasticity
over its whole centreline length, up to the intersections (no rigid zones
where a journal or the pin runs into a web); that choice moves the
frequencies by several percent (see CONVENTIONS.md) and the independent beam
reference in the tests makes the same one.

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
        """Mass properties of the part between fractions ``s0`` and ``s1``."""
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
    shape: Literal["disk", "box"]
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
    members = (
        Member("front_stub", n["gear"], n["bearing1"], "circle", diameter=dj),
        Member("journal1", n["bearing1"], n["web1_root"], "circle", diameter=dj),
        Member("web1", n["web1_root"], n["web1_tip"], "rect", width=p.web_width,
               thickness=p.web_thickness),
        Member("pin", n["web1_tip"], n["web2_tip"], "circle", diameter=dp),
        Member("web2", n["web2_tip"], n["web2_root"], "rect", width=p.web_width,
               thickness=p.web_thickness),
        Member("journal2", n["web2_root"], n["bearing2"], "circle", diameter=dj),
        Member("rear_stub", n["bearing2"], n["flywheel"], "circle", diameter=dj),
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
