"""Independent finite-element reference model of the single-throw crankshaft.

This module is a *reference* for the test suite: it models the same shaft as the
package under test, but with classical beam finite elements instead of rigid
segments and compliant joints.  It deliberately imports nothing from the
package (``crank_slider``): only numpy and scipy.

Model
-----
Crank frame: ``z`` along the shaft axis, ``x`` along the throw (from the axis
towards the crank pin), ``y = z x x``.  Only the motion *out of the plane of the
throw* (the x-z plane) is modelled, i.e. the shaft is a grillage (a planar frame
loaded normal to its plane).  Each node carries three degrees of freedom, in
this order:

* ``w``       translation along ``y`` (m),
* ``theta_x`` rotation about ``x`` (rad),
* ``theta_z`` rotation about ``z`` (rad).

Every member has one bending (deflection ``w`` along ``y``) and one torsion
about its own axis.  For a member along ``z`` (journals, pin, stubs) the bending
slope is ``theta_x`` (``dw/dz = -theta_x``) and the torsion is ``theta_z``; for a
member along ``x`` (webs) the bending slope is ``theta_z`` (``dw/dx = theta_z``)
and the torsion is ``theta_x``.

Element: two-node Timoshenko beam restricted to (v, theta_x', theta_z') in the
member's local frame (x' along the member, y' = y, z' = x' x y).  The bending
part uses the interdependent interpolation of Friedman & Kosmatka (1993), which
is exact for a Timoshenko beam loaded at its nodes; its stiffness equals
Przemieniecki's shear-deformable beam stiffness with
``Phi = 12 E I / (kappa G A L^2)`` and its consistent mass (translation and
rotary inertia) is the classical Timoshenko consistent mass.  Both are obtained
here by Gauss quadrature of the shape functions (exact for these polynomials),
which also gives the bending and shear parts of the stiffness separately for
the strain-energy bookkeeping.  Torsion: linear interpolation, stiffness
``G J / L`` and consistent mass ``rho Ip L / 6 [[2, 1], [1, 2]]``.

Sections:

* circle (diameter d): ``A = pi d^2/4``, ``I = pi d^4/64``,
  ``J = pi d^4/32``, Cowper ``kappa = 6 (1 + nu) / (7 + 6 nu)``, polar mass
  moment per length ``rho pi d^4/32``;
* web rectangle, long side ``b = b_w`` along ``y``, short side ``t = t_w``
  along ``z``: ``A = b t``, bending (deflection along ``y``, strong axis)
  ``I = t b^3/12``, Cowper ``kappa = 10 (1 + nu) / (12 + 11 nu)``, torsion
  constant (Roark, Formulas for Stress and Strain, Table 10.7 case 4, written
  with full side lengths ``b >= t``)
  ``J = b t^3 [1/3 - 0.21 (t/b) (1 - (t/b)^4 / 12)]``, polar mass moment per
  length ``rho b t (b^2 + t^2) / 12``.

Rotary inertia per length: ``rho I`` for the bending-slope rotation, the polar
mass moment for the torsion rotation.

Rigid bodies (gear disk, flywheel disk, two counterweight boxes, the webs'
tip pads and necks: circular strips integrated by quadrature) are attached
rigidly to a node with an offset ``c = (cx, 0, 0)``.  Their centre moves
``w_c = w + cx theta_z`` and, with the inertia tensor about their own centre
``diag(Ixx, Iyy, Izz)`` and angular velocity ``(theta_x', 0, theta_z')``,
``T = 1/2 m (w' + cx theta_z')^2 + 1/2 (Ixx theta_x'^2 + Izz theta_z'^2)``,
hence the nodal mass matrix in (w, theta_x, theta_z)::

    [[m,    0,   m cx          ],
     [0,    Ixx, 0             ],
     [m cx, 0,   Izz + m cx^2  ]]

Disk (diameter D, thickness h, axis z): ``m = rho pi D^2 h / 4``,
``Izz = m D^2 / 8``, ``Ixx = Iyy = m (3 (D/2)^2 + h^2) / 12``.
Box (extents a along x, b along y, c along z): ``m = rho a b c``,
``Ixx = m (b^2 + c^2)/12``, ``Iyy = m (a^2 + c^2)/12``, ``Izz = m (a^2 + b^2)/12``.

Supports: ``w = 0`` at the main bearings B1 and B2, rotations free.  The shaft
is then free to turn about ``z`` (``theta_z`` uniform, ``w = x theta_z``): one
zero-frequency mode, which :func:`crank_modes` removes.  Numerically it
comes out at ~1e-4 Hz with 8 elements per member (growing roughly in
proportion to the number of elements, from round-off in the stiffness); the
first elastic mode is above 200 Hz.

The drawing is read on its own terms (see the comment above
:data:`JOURNAL_MEMBERS`): every point of the drawn solid counted once, the
webs with their rounded tip pads beyond the pin axis and the necks to the
counterweights, and the junction zones (shaft line and pin inside the webs,
shaft inside the disks) in two variants, elastic with their own section or
rigid, computed side by side to bracket how much that modelling choice
moves the modes.  Nothing here is taken from the package under test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.integrate
import scipy.linalg

DOFS_PER_NODE = 3
W, TX, TZ = 0, 1, 2

# 5-point Gauss-Legendre on [0, 1]: exact up to degree 9 (products of the
# cubic shape functions are of degree 6).
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_GAUSS_XI = 0.5 * (_GAUSS_X + 1.0)
_GAUSS_WT = 0.5 * _GAUSS_W


# --------------------------------------------------------------------------
# Material, sections, geometry
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Material:
    """Isotropic linear elastic material."""

    young_modulus: float = 2.1e11
    poisson_ratio: float = 0.3
    density: float = 7850.0

    @property
    def shear_modulus(self) -> float:
        return self.young_modulus / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class Section:
    """Cross-section properties for the grillage beam.

    ``inertia`` is the second moment for deflection along y (bending about the
    local z' axis), ``torsion_constant`` is J (St Venant), ``polar_moment`` is
    the polar second moment of area used for the torsional rotary inertia
    (mass per length = density * polar_moment).
    """

    area: float
    inertia: float
    torsion_constant: float
    shear_coefficient: float
    polar_moment: float


def circular_section(diameter: float, poisson_ratio: float) -> Section:
    d = diameter
    nu = poisson_ratio
    return Section(
        area=math.pi * d**2 / 4.0,
        inertia=math.pi * d**4 / 64.0,
        torsion_constant=math.pi * d**4 / 32.0,
        shear_coefficient=6.0 * (1.0 + nu) / (7.0 + 6.0 * nu),
        polar_moment=math.pi * d**4 / 32.0,
    )


def rectangular_torsion_constant(b: float, t: float) -> float:
    """Roark's St Venant torsion constant of a solid b x t rectangle (b >= t)."""
    if t > b:
        b, t = t, b
    q = t / b
    return b * t**3 * (1.0 / 3.0 - 0.21 * q * (1.0 - q**4 / 12.0))


def web_section(width_y: float, thickness_z: float, poisson_ratio: float) -> Section:
    """Web rectangle: ``width_y`` along y, ``thickness_z`` along z, axis along x."""
    b, t, nu = width_y, thickness_z, poisson_ratio
    return Section(
        area=b * t,
        inertia=t * b**3 / 12.0,
        torsion_constant=rectangular_torsion_constant(b, t),
        shear_coefficient=10.0 * (1.0 + nu) / (12.0 + 11.0 * nu),
        polar_moment=b * t * (b**2 + t**2) / 12.0,
    )


@dataclass(frozen=True)
class CrankGeometry:
    """Single-throw crankshaft geometry (m, kg/m^3, Pa)."""

    crank_radius: float = 0.034
    journal_diameter: float = 0.045
    journal_length: float = 0.030
    pin_diameter: float = 0.045
    pin_length: float = 0.030
    web_width: float = 0.080
    web_thickness: float = 0.020
    gear_overhang: float = 0.040
    gear_diameter: float = 0.100
    gear_thickness: float = 0.020
    flywheel_overhang: float = 0.040
    flywheel_diameter: float = 0.300
    flywheel_thickness: float = 0.040
    counterweight_radial_length: float = 0.040
    counterweight_width: float = 0.090
    counterweight_offset: float = 0.010
    density: float = 7850.0
    young_modulus: float = 2.1e11
    poisson_ratio: float = 0.3

    @property
    def material(self) -> Material:
        return Material(self.young_modulus, self.poisson_ratio, self.density)

    @property
    def shear_modulus(self) -> float:
        return self.material.shear_modulus

    def node_positions(self) -> dict[str, tuple[float, float]]:
        """Named nodes as ``name -> (x, z)``.

        The drawing, read along the shaft axis z from main bearing 1 (z = 0,
        the middle of journal 1): the gear disk, its mid-plane ``G`` at
        ``-gear_overhang``, its rear face ``Gf``; journal 1 up to the front
        face of web 1 (``J1``, z = journal_length / 2); web 1, mid-plane
        ``A1`` on the axis, ``C1`` on the pin axis (x = r); the crank pin
        between the webs' inner faces ``P1`` and ``P2``; web 2 (``C2``,
        ``A2``); journal 2 from the web's rear face ``J2``, its middle ``B2``
        (main bearing 2); the flywheel's front face ``Ff`` and mid-plane
        ``F`` at ``flywheel_overhang`` behind ``B2``.
        """
        r, t = self.crank_radius, self.web_thickness
        z_j1 = self.journal_length / 2.0
        z_a1 = z_j1 + t / 2.0
        z_a2 = z_a1 + t + self.pin_length
        z_b2 = z_a2 + t / 2.0 + self.journal_length / 2.0
        z_g, z_f = -self.gear_overhang, z_b2 + self.flywheel_overhang
        return {
            "G": (0.0, z_g),
            "Gf": (0.0, z_g + self.gear_thickness / 2.0),
            "B1": (0.0, 0.0),
            "J1": (0.0, z_j1),
            "A1": (0.0, z_a1),
            "C1": (r, z_a1),
            "P1": (r, z_a1 + t / 2.0),
            "P2": (r, z_a2 - t / 2.0),
            "C2": (r, z_a2),
            "A2": (0.0, z_a2),
            "J2": (0.0, z_a2 + t / 2.0),
            "B2": (0.0, z_b2),
            "Ff": (0.0, z_f - self.flywheel_thickness / 2.0),
            "F": (0.0, z_f),
        }

    def check_drawing(self) -> None:
        """Refuse a drawing whose parts overlap in ways this model does not cover."""
        if self.gear_overhang - self.gear_thickness / 2 < self.journal_length / 2:
            raise ValueError("the gear disk reaches into journal 1")
        if self.flywheel_overhang - self.flywheel_thickness / 2 < self.journal_length / 2:
            raise ValueError("the flywheel disk reaches into journal 2")
        if self.web_width < max(self.journal_diameter, self.pin_diameter):
            raise ValueError("the web is narrower than the journal or the pin")
        if self.counterweight_width < self.journal_diameter:
            raise ValueError("the counterweight is narrower than the journal")


# --------------------------------------------------------------------------
# Generic grillage description
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Member:
    """Straight elastic member between two named nodes.

    ``massive=False``: the member's material belongs to another part (a
    journal's stretch inside a web, a stub's inside a disk): stiffness only.
    A massless member is one element whatever the mesh (a massless
    Timoshenko element is exact for the nodal loads it then carries, and an
    interior node without mass would make the mass matrix singular).
    """

    name: str
    start: str
    end: str
    section: Section
    group: str  # e.g. "journal", "pin", "web"
    massive: bool = True


@dataclass(frozen=True)
class RigidBody:
    """Rigid body attached at ``node``; centre at node + (offset_x, 0, 0)."""

    name: str
    node: str
    mass: float
    ixx: float
    izz: float
    offset_x: float = 0.0
    iyy: float = 0.0  # not used by the out-of-plane model, kept for reference


def disk_body(name: str, node: str, diameter: float, thickness: float, density: float) -> RigidBody:
    m = density * math.pi * diameter**2 / 4.0 * thickness
    radial = m * (3.0 * (diameter / 2.0) ** 2 + thickness**2) / 12.0
    return RigidBody(name, node, m, ixx=radial, izz=m * diameter**2 / 8.0, iyy=radial)


def box_body(
    name: str, node: str, ax: float, by: float, cz: float, offset_x: float, density: float
) -> RigidBody:
    m = density * ax * by * cz
    return RigidBody(
        name,
        node,
        m,
        ixx=m * (by**2 + cz**2) / 12.0,
        izz=m * (ax**2 + by**2) / 12.0,
        offset_x=offset_x,
        iyy=m * (ax**2 + cz**2) / 12.0,
    )


@dataclass
class ElementRecord:
    member: str
    group: str
    dofs: np.ndarray  # 6 global dof indices
    k_bending: np.ndarray  # 6x6 global
    k_shear: np.ndarray
    k_torsion: np.ndarray


@dataclass
class FrameModel:
    """Assembled grillage: stiffness, mass and bookkeeping."""

    node_xz: np.ndarray  # (n_nodes, 2) x and z of every node
    node_index: dict[str, int]  # named nodes
    stiffness: np.ndarray
    mass: np.ndarray
    elements: list[ElementRecord]
    members: list[Member]
    #: (slave node index, master node index): the slave moves rigidly with
    #: the master (a rigid junction zone); see :func:`rigid_link_transform`.
    rigid_links: list[tuple[int, int]] = field(default_factory=list)

    @property
    def n_dofs(self) -> int:
        return self.stiffness.shape[0]

    def dof(self, node: str, component: int) -> int:
        return DOFS_PER_NODE * self.node_index[node] + component


# --------------------------------------------------------------------------
# Timoshenko grillage element
# --------------------------------------------------------------------------
def _timoshenko_shape(xi: float, length: float, phi: float) -> tuple[np.ndarray, ...]:
    """Interdependent interpolation (Friedman & Kosmatka 1993) at xi in [0, 1].

    Bending DOF order (v1, theta1, v2, theta2), theta = cross-section rotation
    (= dv/dx when Phi = 0).  Returns (N_v, dN_v/dx, N_theta, dN_theta/dx).
    """
    L = length
    c = 1.0 / (1.0 + phi)
    n_v = c * np.array(
        [
            2 * xi**3 - 3 * xi**2 - phi * xi + 1 + phi,
            L * (xi**3 - (2 + phi / 2) * xi**2 + (1 + phi / 2) * xi),
            -2 * xi**3 + 3 * xi**2 + phi * xi,
            L * (xi**3 - (1 - phi / 2) * xi**2 - (phi / 2) * xi),
        ]
    )
    dn_v = (c / L) * np.array(
        [
            6 * xi**2 - 6 * xi - phi,
            L * (3 * xi**2 - (4 + phi) * xi + (1 + phi / 2)),
            -6 * xi**2 + 6 * xi + phi,
            L * (3 * xi**2 - (2 - phi) * xi - phi / 2),
        ]
    )
    n_t = c * np.array(
        [
            6 / L * (xi**2 - xi),
            3 * xi**2 - (4 + phi) * xi + 1 + phi,
            -6 / L * (xi**2 - xi),
            3 * xi**2 - (2 - phi) * xi,
        ]
    )
    dn_t = (c / L) * np.array(
        [
            6 / L * (2 * xi - 1),
            6 * xi - (4 + phi),
            -6 / L * (2 * xi - 1),
            6 * xi - (2 - phi),
        ]
    )
    return n_v, dn_v, n_t, dn_t


def timoshenko_bending_matrices(
    length: float, section: Section, material: Material
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bending stiffness (bending part, shear part) and consistent mass, 4x4.

    DOF order (v1, theta1, v2, theta2) with theta the section rotation in the
    x'-y' plane (positive from x' towards y').
    """
    E = material.young_modulus
    G = material.shear_modulus
    rho = material.density
    A, I, kappa = section.area, section.inertia, section.shear_coefficient
    L = length
    phi = 12.0 * E * I / (kappa * G * A * L**2)
    kb = np.zeros((4, 4))
    ks = np.zeros((4, 4))
    m = np.zeros((4, 4))
    for xi, wt in zip(_GAUSS_XI, _GAUSS_WT, strict=True):
        n_v, dn_v, n_t, dn_t = _timoshenko_shape(xi, L, phi)
        gamma = dn_v - n_t
        kb += wt * L * E * I * np.outer(dn_t, dn_t)
        ks += wt * L * kappa * G * A * np.outer(gamma, gamma)
        m += wt * L * rho * (A * np.outer(n_v, n_v) + I * np.outer(n_t, n_t))
    return kb, ks, m


def przemieniecki_stiffness(length: float, section: Section, material: Material) -> np.ndarray:
    """Closed-form shear-deformable beam stiffness (Przemieniecki), for checks."""
    E = material.young_modulus
    G = material.shear_modulus
    A, I, kappa = section.area, section.inertia, section.shear_coefficient
    L = length
    phi = 12.0 * E * I / (kappa * G * A * L**2)
    c = E * I / ((1.0 + phi) * L**3)
    return c * np.array(
        [
            [12, 6 * L, -12, 6 * L],
            [6 * L, (4 + phi) * L**2, -6 * L, (2 - phi) * L**2],
            [-12, -6 * L, 12, -6 * L],
            [6 * L, (2 - phi) * L**2, -6 * L, (4 + phi) * L**2],
        ]
    )


def grillage_element(
    xz_start: tuple[float, float],
    xz_end: tuple[float, float],
    section: Section,
    material: Material,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Global 6x6 matrices (k_bending, k_shear, k_torsion, mass) of one element.

    Global DOF order per node: (w, theta_x, theta_z).  The member lies in the
    x-z plane with unit direction e = (ex, 0, ez); local x' = e, y' = y,
    z' = e x y = (-ez, 0, ex).  Local DOFs (v, theta_x', theta_z') relate to the
    global ones by v = w, theta_x' = ex theta_x + ez theta_z,
    theta_z' = -ez theta_x + ex theta_z.
    """
    dx = xz_end[0] - xz_start[0]
    dz = xz_end[1] - xz_start[1]
    L = math.hypot(dx, dz)
    ex, ez = dx / L, dz / L
    kb4, ks4, m4 = timoshenko_bending_matrices(L, section, material)
    G = material.shear_modulus
    rho = material.density
    # local 6-dof order (v1, tx1, tz1, v2, tx2, tz2)
    bend = [0, 2, 3, 5]
    tors = [1, 4]
    kb = np.zeros((6, 6))
    ks = np.zeros((6, 6))
    kt = np.zeros((6, 6))
    m = np.zeros((6, 6))
    kb[np.ix_(bend, bend)] = kb4
    ks[np.ix_(bend, bend)] = ks4
    m[np.ix_(bend, bend)] = m4
    kt[np.ix_(tors, tors)] = G * section.torsion_constant / L * np.array([[1, -1], [-1, 1]])
    m[np.ix_(tors, tors)] += rho * section.polar_moment * L / 6.0 * np.array([[2, 1], [1, 2]])
    r = np.array([[1.0, 0.0, 0.0], [0.0, ex, ez], [0.0, -ez, ex]])
    t = scipy.linalg.block_diag(r, r)
    return t.T @ kb @ t, t.T @ ks @ t, t.T @ kt @ t, t.T @ m @ t


def rigid_body_mass(body: RigidBody) -> np.ndarray:
    """3x3 nodal mass matrix in (w, theta_x, theta_z) of an attached rigid body."""
    m, cx = body.mass, body.offset_x
    return np.array(
        [
            [m, 0.0, m * cx],
            [0.0, body.ixx, 0.0],
            [m * cx, 0.0, body.izz + m * cx**2],
        ]
    )


def build_frame(
    nodes: dict[str, tuple[float, float]],
    members: list[Member],
    bodies: list[RigidBody],
    material: Material,
    elements_per_member: int | dict[str, int] = 8,
    rigid_links: list[tuple[str, str]] | tuple = (),
) -> FrameModel:
    """Assemble a grillage from named nodes, members and rigid bodies.

    Every massive member is split into ``elements_per_member`` equal elements
    (an int for all members, or a dict member name -> count); a massless one
    is one element. ``rigid_links``: (slave, master) node names, the slave
    carried rigidly by the master (no element between them).
    """
    names = list(nodes)
    node_index = {n: i for i, n in enumerate(names)}
    coords = [nodes[n] for n in names]
    # interior nodes of each member
    element_nodes: list[tuple[Member, list[int]]] = []
    for mem in members:
        n_el = (
            elements_per_member[mem.name]
            if isinstance(elements_per_member, dict)
            else elements_per_member
        )
        if n_el < 1:
            raise ValueError("elements_per_member must be >= 1")
        if not mem.massive:
            n_el = 1
        p0 = np.array(nodes[mem.start])
        p1 = np.array(nodes[mem.end])
        chain = [node_index[mem.start]]
        for k in range(1, n_el):
            coords.append(tuple(p0 + (p1 - p0) * k / n_el))
            chain.append(len(coords) - 1)
        chain.append(node_index[mem.end])
        element_nodes.append((mem, chain))
    node_xz = np.array(coords, dtype=float)
    n_dofs = DOFS_PER_NODE * len(node_xz)
    K = np.zeros((n_dofs, n_dofs))
    M = np.zeros((n_dofs, n_dofs))
    records: list[ElementRecord] = []
    for mem, chain in element_nodes:
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            kb, ks, kt, me = grillage_element(
                tuple(node_xz[a]), tuple(node_xz[b]), mem.section, material
            )
            if not mem.massive:
                me = np.zeros_like(me)
            dofs = np.r_[DOFS_PER_NODE * a + np.arange(3), DOFS_PER_NODE * b + np.arange(3)]
            ix = np.ix_(dofs, dofs)
            K[ix] += kb + ks + kt
            M[ix] += me
            records.append(ElementRecord(mem.name, mem.group, dofs, kb, ks, kt))
    for body in bodies:
        i = node_index[body.node]
        d = DOFS_PER_NODE * i + np.arange(3)
        M[np.ix_(d, d)] += rigid_body_mass(body)
    links = [(node_index[s], node_index[m]) for s, m in rigid_links]
    slaves = [s for s, _ in links]
    if len(set(slaves)) != len(slaves) or set(slaves) & {m for _, m in links}:
        raise ValueError("a node is slaved twice, or a slave is also a master")
    return FrameModel(node_xz, node_index, K, M, records, list(members), links)


def rigid_link_transform(model: FrameModel) -> tuple[np.ndarray, np.ndarray]:
    """(T, independent DOFs): u_full = T u_independent for the rigid links.

    A slave node s carried by master m: theta_x, theta_z equal, and
    ``w_s = w_m + theta_z,m (x_s - x_m) - theta_x,m (z_s - z_m)`` (the y
    component of theta x r, theta = (theta_x, 0, theta_z)).
    """
    n = model.n_dofs
    t = np.eye(n)
    slave_dofs = []
    for s, m in model.rigid_links:
        dx, dz = model.node_xz[s] - model.node_xz[m]
        rows = DOFS_PER_NODE * s + np.arange(3)
        t[rows, :] = 0.0
        t[DOFS_PER_NODE * s + W, DOFS_PER_NODE * m + W] = 1.0
        t[DOFS_PER_NODE * s + W, DOFS_PER_NODE * m + TZ] = dx
        t[DOFS_PER_NODE * s + W, DOFS_PER_NODE * m + TX] = -dz
        t[DOFS_PER_NODE * s + TX, DOFS_PER_NODE * m + TX] = 1.0
        t[DOFS_PER_NODE * s + TZ, DOFS_PER_NODE * m + TZ] = 1.0
        slave_dofs.extend(rows)
    keep = np.setdiff1d(np.arange(n), slave_dofs)
    return t[:, keep], keep


def solve_modes(
    model: FrameModel,
    fixed_dofs: list[int] | np.ndarray,
    shift: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised eigenproblem K phi = omega^2 M phi with some DOFs held at 0.

    Returns (frequencies in Hz, ascending and signed: negative for a
    numerically negative eigenvalue; full mode vectors as columns,
    mass-normalised, zeros at the fixed DOFs).

    Numerics: the problem is solved in the inverted, shifted form
    ``M phi = mu (K + s M) phi`` with ``omega^2 = 1/mu - s``.  Solving
    ``K phi = lambda M phi`` directly makes the error of the eigenvalues of the
    order of machine precision times the *largest* eigenvalue (~1e15 rad^2/s^2
    for short elements), i.e. a "zero" mode at a few 1e-3 Hz; in the inverted
    form the error of the low eigenvalues is of the order of machine precision
    times the shift.  ``shift`` defaults to 1e-8 tr(K)/tr(M) of the (scaled)
    problem.  Rotations are also scaled by a model length; neither step
    changes the exact solution.
    """
    tr, indep = rigid_link_transform(model)
    fixed = np.zeros(model.n_dofs, dtype=bool)
    fixed[np.asarray(fixed_dofs, dtype=int)] = True
    if np.any(fixed & ~np.isin(np.arange(model.n_dofs), indep)):
        raise ValueError("a fixed DOF belongs to a slave node: hold its master instead")
    cols = np.flatnonzero(~fixed[indep])
    tf = tr[:, cols]
    extent = np.ptp(model.node_xz, axis=0).max()
    scale = np.ones(model.n_dofs)
    scale[np.arange(model.n_dofs) % DOFS_PER_NODE != W] = 1.0 / max(extent, 1e-12)
    s = scale[indep][cols]
    Kf = (tf.T @ model.stiffness @ tf) * np.outer(s, s)
    Mf = (tf.T @ model.mass @ tf) * np.outer(s, s)
    if shift is None:
        shift = 1e-8 * np.trace(Kf) / np.trace(Mf)
    mu, vec = scipy.linalg.eigh(Mf, Kf + shift * Mf)
    mu, vec = mu[::-1], vec[:, ::-1]
    lam = 1.0 / mu - shift
    vec = vec / np.sqrt(np.einsum("ij,ik,kj->j", vec, Mf, vec))
    phi = tf @ (vec * s[:, None])
    freq = np.sign(lam) * np.sqrt(np.abs(lam)) / (2.0 * math.pi)
    return freq, phi


# --------------------------------------------------------------------------
# The crankshaft
# --------------------------------------------------------------------------
# The drawn solid, every point counted once:
#
# * gear and flywheel: solid disks (mid-planes G, F);
# * shaft line (diameter d_j): from the gear's rear face Gf to web 1's front
#   face J1, and from web 2's rear face J2 to the flywheel's front face Ff
#   (stub and journal are one cylinder);
# * crank pin (d_p) between the webs' inner faces P1, P2;
# * each web, thickness t about its mid-plane, outline in (x, y): the plate
#   0 <= x <= r, |y| <= b/2; the tip pad, the half disk of diameter b beyond
#   the pin axis (x > r); the neck, the strip -min(c_off, d_j/2) < x < 0 of
#   the journal-diameter disk on the axis, joining the plate to the
#   counterweight box -(c_off + c_len) < x < -c_off, |y| <= c_w/2.
#   The journal's and the pin's sections over the web thickness lie inside
#   this outline (b >= d_j, d_p; c_w >= d_j), so they add nothing.
#
# Beam model of it: the shaft line and the pin are beams of their section up
# to the webs' (and disks') mid-planes, the webs beams of the plate section
# from the axis to the pin axis, the rest rigid bodies: disks at G and F,
# counterweights and necks at A1/A2, tip pads at C1/C2. The stretches of the
# shaft line and the pin inside a web (J1-A1, C1-P1, P2-C2, A2-J2: the
# "junctions") and of the shaft inside a disk (Gf-G, Ff-F: the "hubs") carry
# no mass (the web or disk holds it) and are either elastic with the
# journal's or pin's section ("elastic") or rigid ("rigid"): the two ends of
# the bracket of how the junction zone is modelled.
JunctionModel = str  # "elastic" or "rigid"
JOURNAL_MEMBERS = ("G-Gf", "Gf-B1", "B1-J1", "J1-A1", "A2-J2", "J2-B2", "B2-Ff", "Ff-F")
PIN_MEMBERS = ("C1-P1", "P1-P2", "P2-C2")
WEB_MEMBERS = ("A1-C1", "A2-C2")
JUNCTION_MEMBERS = ("J1-A1", "C1-P1", "P2-C2", "A2-J2")
HUB_MEMBERS = ("G-Gf", "Ff-F")
SENSOR_NODES = ("G", "B1", "F")
# zone member -> (slave, master) node when the zone is rigid
_RIGID_ZONE = {"G-Gf": ("Gf", "G"), "J1-A1": ("J1", "A1"), "C1-P1": ("P1", "C1"),
               "P2-C2": ("P2", "C2"), "A2-J2": ("J2", "A2"), "Ff-F": ("Ff", "F")}


def _check_variant(name: str, value: str) -> None:
    if value not in ("elastic", "rigid"):
        raise ValueError(f"{name} must be 'elastic' or 'rigid', got {value!r}")


def crank_members(
    geom: CrankGeometry, junctions: JunctionModel = "elastic", hubs: JunctionModel = "elastic"
) -> tuple[list[Member], list[tuple[str, str]]]:
    """Members and rigid links (slave, master) of the beam model of the drawing."""
    _check_variant("junctions", junctions)
    _check_variant("hubs", hubs)
    nu = geom.poisson_ratio
    journal = circular_section(geom.journal_diameter, nu)
    pin = circular_section(geom.pin_diameter, nu)
    web = web_section(geom.web_width, geom.web_thickness, nu)
    members = [
        Member("G-Gf", "G", "Gf", journal, "journal", massive=False),
        Member("Gf-B1", "Gf", "B1", journal, "journal"),
        Member("B1-J1", "B1", "J1", journal, "journal"),
        Member("J1-A1", "J1", "A1", journal, "journal", massive=False),
        Member("A1-C1", "A1", "C1", web, "web"),
        Member("C1-P1", "C1", "P1", pin, "pin", massive=False),
        Member("P1-P2", "P1", "P2", pin, "pin"),
        Member("P2-C2", "P2", "C2", pin, "pin", massive=False),
        # web 2 runs C2 -> A2 physically; orientation does not matter, A2 -> C2
        # keeps both webs along +x.
        Member("A2-C2", "A2", "C2", web, "web"),
        Member("A2-J2", "A2", "J2", journal, "journal", massive=False),
        Member("J2-B2", "J2", "B2", journal, "journal"),
        Member("B2-Ff", "B2", "Ff", journal, "journal"),
        Member("Ff-F", "Ff", "F", journal, "journal", massive=False),
    ]
    rigid = {m for m, v in ((JUNCTION_MEMBERS, junctions), (HUB_MEMBERS, hubs)) if v == "rigid"}
    rigid_names = {n for group in rigid for n in group}
    links = [_RIGID_ZONE[n] for n in rigid_names]
    return [m for m in members if m.name not in rigid_names], sorted(links)


def _strip_integrals(radius: float, x0: float, x1: float) -> tuple[float, float, float, float]:
    """Area, int x dA, int x^2 dA, int y^2 dA of the part x0 <= x <= x1 of a disk.

    By quadrature (scipy.integrate.quad) of the chord 2 sqrt(R^2 - x^2), x
    measured from the disk centre; the tests compare with closed forms.
    """
    def chord(x):
        return 2.0 * math.sqrt(max(radius**2 - x * x, 0.0))

    def quad(f):
        return scipy.integrate.quad(f, x0, x1, epsabs=0.0, epsrel=1e-13, limit=200)[0]

    area = quad(chord)
    sx = quad(lambda x: x * chord(x))
    sxx = quad(lambda x: x * x * chord(x))
    syy = quad(lambda x: chord(x) ** 3 / 12.0)  # int_{-c/2}^{c/2} y^2 dy = c^3 / 12
    return area, sx, sxx, syy


def strip_body(
    name: str, node: str, radius: float, x0: float, x1: float, thickness: float,
    density: float, centre_x: float = 0.0,
) -> RigidBody:
    """Rigid body: the strip x0 <= x <= x1 of a disk (radius, thickness along z).

    ``centre_x``: x of the disk centre relative to ``node``.
    """
    area, sx, sxx, syy = _strip_integrals(radius, x0, x1)
    m = density * thickness * area
    xc = sx / area
    i_xx_local = density * thickness * (sxx - area * xc**2)  # int (x - xc)^2 dm
    i_yy_local = density * thickness * syy  # int y^2 dm
    i_zz_local = m * thickness**2 / 12.0  # int z^2 dm
    return RigidBody(
        name,
        node,
        m,
        ixx=i_yy_local + i_zz_local,
        izz=i_xx_local + i_yy_local,
        offset_x=centre_x + xc,
        iyy=i_xx_local + i_zz_local,
    )


def crank_bodies(geom: CrankGeometry) -> list[RigidBody]:
    """Gear, flywheel, counterweights, the webs' tip pads and necks."""
    rho, t = geom.density, geom.web_thickness
    cw_offset = -(geom.counterweight_offset + geom.counterweight_radial_length / 2.0)
    cw = dict(
        ax=geom.counterweight_radial_length,
        by=geom.counterweight_width,
        cz=t,
        offset_x=cw_offset,
        density=rho,
    )
    r_pad, r_neck = geom.web_width / 2.0, geom.journal_diameter / 2.0
    neck = min(geom.counterweight_offset, r_neck)
    bodies = [
        disk_body("gear", "G", geom.gear_diameter, geom.gear_thickness, rho),
        disk_body("flywheel", "F", geom.flywheel_diameter, geom.flywheel_thickness, rho),
        box_body("counterweight1", "A1", **cw),
        box_body("counterweight2", "A2", **cw),
    ]
    for i in (1, 2):
        bodies.append(strip_body(f"tip_pad{i}", f"C{i}", r_pad, 0.0, r_pad, t, rho))
        bodies.append(strip_body(f"neck{i}", f"A{i}", r_neck, -neck, 0.0, t, rho))
    return bodies


def crank_model(
    geom: CrankGeometry,
    elements_per_member: int = 8,
    junctions: JunctionModel = "elastic",
    hubs: JunctionModel = "elastic",
) -> FrameModel:
    """The assembled beam model of the drawing (see the comment above)."""
    geom.check_drawing()
    members, links = crank_members(geom, junctions, hubs)
    nodes = geom.node_positions()
    return build_frame(nodes, members, crank_bodies(geom), geom.material,
                       elements_per_member, links)


def bearing_dofs(model: FrameModel) -> list[int]:
    """w at the main bearings B1 and B2."""
    return [model.dof("B1", W), model.dof("B2", W)]


def rigid_rotation_vector(model: FrameModel) -> np.ndarray:
    """Rigid rotation of the whole shaft about z: theta_z = 1, w = x."""
    v = np.zeros(model.n_dofs)
    v[TZ::DOFS_PER_NODE] = 1.0
    v[W::DOFS_PER_NODE] = model.node_xz[:, 0]
    return v


def rigid_vectors(model: FrameModel) -> dict[str, np.ndarray]:
    """Rigid motions: ``w`` (unit translation along y), ``rx``, ``rz`` (unit
    rotations about the x and z axes through main bearing 1)."""
    n = model.n_dofs
    z = model.node_xz[:, 1]
    w = np.zeros(n)
    w[W::DOFS_PER_NODE] = 1.0
    rx = np.zeros(n)
    rx[TX::DOFS_PER_NODE] = 1.0
    rx[W::DOFS_PER_NODE] = -z
    rz = rigid_rotation_vector(model)
    return {"w": w, "rx": rx, "rz": rz}


# --------------------------------------------------------------------------
# Modal results
# --------------------------------------------------------------------------
@dataclass
class ModeShape:
    """One mode at the FE nodes (mass-normalised; sign: theta_z(G) >= 0)."""

    x: np.ndarray
    z: np.ndarray
    w: np.ndarray
    theta_x: np.ndarray
    theta_z: np.ndarray
    node_index: dict[str, int]

    def at(self, node: str) -> tuple[float, float, float]:
        i = self.node_index[node]
        return float(self.w[i]), float(self.theta_x[i]), float(self.theta_z[i])


@dataclass
class EnergySplit:
    """Fractions of a mode's strain energy (all nine fields sum to 1).

    ``journal_*`` covers the circular members on the shaft line (the journals
    and the gear/flywheel stubs), ``pin_*`` the crank pin, ``web_*`` the two
    webs; ``*_bending`` is the flexural (EI) part, ``*_shear`` the shear
    (kappa G A) part, ``*_torsion`` the St Venant (G J) part.
    ``by_member`` gives (torsion, bending, shear) fractions per member.

    In the grillage the torsion of a journal is the bending slope of a web and
    vice versa, so two families are also reported:

    * ``twist_family``: deformation driven by the shaft-line twist theta_z,
      i.e. torsion of journals and pin plus flexure (bending + shear) of the
      webs;
    * ``bend_family``: deformation driven by the shaft-line bending
      (w, theta_x), i.e. flexure of journals and pin plus torsion of the webs.

    (Web shear is counted with the twist family; in bending modes the webs can
    also carry shear, so the split is a label, not a decomposition.)
    """

    journal_torsion: float
    journal_bending: float
    journal_shear: float
    pin_torsion: float
    pin_bending: float
    pin_shear: float
    web_torsion: float
    web_bending: float
    web_shear: float
    by_member: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def shaft_torsion(self) -> float:
        """Torsion of journals, stubs and pin (the members along z)."""
        return self.journal_torsion + self.pin_torsion

    @property
    def shaft_flexure(self) -> float:
        """Bending plus shear of journals, stubs and pin (the members along z)."""
        return self.journal_bending + self.journal_shear + self.pin_bending + self.pin_shear

    @property
    def web_flexure(self) -> float:
        """Bending plus shear of the webs."""
        return self.web_bending + self.web_shear

    @property
    def twist_family(self) -> float:
        return self.shaft_torsion + self.web_flexure

    @property
    def bend_family(self) -> float:
        return self.shaft_flexure + self.web_torsion

    def total(self) -> float:
        return self.twist_family + self.bend_family

    def label(self) -> str:
        """E.g. 'mostly journal torsion (55%), then pin torsion (30%); shaft-line twist 92%'."""
        parts = {
            "journal torsion": self.journal_torsion,
            "journal bending": self.journal_bending + self.journal_shear,
            "pin torsion": self.pin_torsion,
            "pin bending": self.pin_bending + self.pin_shear,
            "web torsion": self.web_torsion,
            "web bending": self.web_bending + self.web_shear,
        }
        ranked = sorted(parts.items(), key=lambda kv: -kv[1])
        (n1, f1), (n2, f2) = ranked[0], ranked[1]
        head = f"mostly {n1} ({f1:.0%})" if f1 >= 0.5 else f"mixed: {n1} ({f1:.0%})"
        family = (
            f"shaft-line twist {self.twist_family:.0%}"
            if self.twist_family >= 0.5
            else f"shaft-line bending {self.bend_family:.0%}"
        )
        return f"{head}, then {n2} ({f2:.0%}); {family}"


@dataclass
class ModalResult:
    """Modes of the crankshaft with w held at B1 and B2.

    ``frequencies_hz`` ascending, rigid rotation removed; ``shapes[k]``,
    ``energy[k]`` and ``theta_z_sensors[name][k]`` belong to
    ``frequencies_hz[k]``.  Shapes and sensor values are mass-normalised
    (phi^T M phi = 1, kg m^2 units for rotations), so only ratios within a
    mode are meaningful.  ``labels[k]`` summarises ``energy[k]`` ("bending" in
    a label includes the shear part).  Non-rotating shaft: no gyroscopic or
    centrifugal terms.
    """

    frequencies_hz: np.ndarray  # ascending, rigid rotation removed
    shapes: list[ModeShape]
    energy: list[EnergySplit]
    theta_z_sensors: dict[str, np.ndarray]  # "G", "B1", "F" -> theta_z per mode
    rigid_frequencies_hz: np.ndarray  # the removed zero-frequency mode(s)
    all_frequencies_hz: np.ndarray  # before removal
    model: FrameModel

    @property
    def labels(self) -> list[str]:
        return [e.label() for e in self.energy]


def strain_energy_split(model: FrameModel, phi: np.ndarray) -> EnergySplit:
    acc: dict[str, np.ndarray] = {}
    for el in model.elements:
        p = phi[el.dofs]
        e = np.array([p @ el.k_torsion @ p, p @ el.k_bending @ p, p @ el.k_shear @ p]) * 0.5
        acc[el.member] = acc.get(el.member, np.zeros(3)) + e
    total = sum(v.sum() for v in acc.values())
    if total <= 0.0:
        total = 1.0
    groups = {m.name: m.group for m in model.members}
    by_group = {g: np.zeros(3) for g in ("journal", "pin", "web")}
    for name, e in acc.items():
        by_group.setdefault(groups[name], np.zeros(3))
        by_group[groups[name]] += e / total
    j, p, w = by_group["journal"], by_group["pin"], by_group["web"]
    return EnergySplit(
        journal_torsion=float(j[0]),
        journal_bending=float(j[1]),
        journal_shear=float(j[2]),
        pin_torsion=float(p[0]),
        pin_bending=float(p[1]),
        pin_shear=float(p[2]),
        web_torsion=float(w[0]),
        web_bending=float(w[1]),
        web_shear=float(w[2]),
        by_member={k: tuple(float(x) for x in v / total) for k, v in acc.items()},
    )


def _mode_shape(model: FrameModel, phi: np.ndarray) -> ModeShape:
    return ModeShape(
        x=model.node_xz[:, 0].copy(),
        z=model.node_xz[:, 1].copy(),
        w=phi[W::DOFS_PER_NODE].copy(),
        theta_x=phi[TX::DOFS_PER_NODE].copy(),
        theta_z=phi[TZ::DOFS_PER_NODE].copy(),
        node_index=dict(model.node_index),
    )


def crank_modes(
    geom: CrankGeometry | None = None,
    elements_per_member: int = 8,
    n_modes: int | None = None,
    zero_tol_hz: float = 1e-3,
    junctions: JunctionModel = "elastic",
    hubs: JunctionModel = "elastic",
) -> ModalResult:
    """Natural frequencies and modes of the crankshaft (w held at B1 and B2).

    ``junctions`` / ``hubs``: the stretches of shaft line and pin inside the
    webs / of the shaft inside the gear and flywheel, elastic with their own
    section or rigid (see the comment above :data:`JOURNAL_MEMBERS`).

    The rigid rotation about z (the modes below ``zero_tol_hz`` in absolute
    value) is removed; ``n_modes`` limits the number of modes returned (all by
    default).  Mode vectors are mass-normalised, signed so that theta_z at G is
    >= 0 (or, if it vanishes, the largest |w| is positive).
    """
    geom = CrankGeometry() if geom is None else geom
    model = crank_model(geom, elements_per_member, junctions, hubs)
    freq, phi = solve_modes(model, bearing_dofs(model))
    rigid = np.abs(freq) < zero_tol_hz
    keep = np.flatnonzero(~rigid)
    if n_modes is not None:
        keep = keep[:n_modes]
    shapes, energy = [], []
    g = model.dof("G", TZ)
    for k in keep:
        v = phi[:, k]
        w_all = v[W::DOFS_PER_NODE]
        if abs(v[g]) > 1e-9 * np.abs(v[TZ::DOFS_PER_NODE]).max():
            ref = v[g]
        else:
            ref = w_all[np.argmax(np.abs(w_all))]
        if ref < 0:
            v = -v
            phi[:, k] = v
        shapes.append(_mode_shape(model, v))
        energy.append(strain_energy_split(model, v))
    sensors = {n: phi[model.dof(n, TZ), keep].copy() for n in SENSOR_NODES}
    return ModalResult(
        frequencies_hz=freq[keep],
        shapes=shapes,
        energy=energy,
        theta_z_sensors=sensors,
        rigid_frequencies_hz=freq[rigid],
        all_frequencies_hz=freq,
        model=model,
    )


# --------------------------------------------------------------------------
# Torsional stiffness of one crank throw
# --------------------------------------------------------------------------
THROW_MEMBERS = ("B1-J1", "J1-A1", "A1-C1", "C1-P1", "P1-P2", "P2-C2", "A2-C2", "A2-J2",
                 "J2-B2")


def throw_model(geom: CrankGeometry, elements_per_member: int = 1) -> FrameModel:
    """The throw between the main-bearing nodes B1 and B2, without rigid bodies."""
    nodes = {k: v for k, v in geom.node_positions().items() if k not in ("G", "Gf", "Ff", "F")}
    members = [m for m in crank_members(geom)[0] if m.name in THROW_MEMBERS]
    return build_frame(nodes, members, [], geom.material, elements_per_member)


def throw_torsional_stiffness_fe(
    geom: CrankGeometry | None = None, elements_per_member: int = 1
) -> float:
    """Torsional stiffness (N m/rad) of one throw from this FE model.

    The shaft between B1 and B2 (two journal halves including half a web
    thickness each, both webs, the pin); w held at B1 and B2, theta_z held at
    B1, unit torque about z applied at B2; stiffness = torque / theta_z(B2).
    The Timoshenko element is exact for nodal loads, so one element per member
    already gives the exact answer of this beam model.
    """
    geom = CrankGeometry() if geom is None else geom
    model = throw_model(geom, elements_per_member)
    fixed = [model.dof("B1", W), model.dof("B2", W), model.dof("B1", TZ)]
    free = np.setdiff1d(np.arange(model.n_dofs), fixed)
    load = np.zeros(model.n_dofs)
    load[model.dof("B2", TZ)] = 1.0
    u = np.zeros(model.n_dofs)
    u[free] = scipy.linalg.solve(model.stiffness[np.ix_(free, free)], load[free], assume_a="sym")
    return 1.0 / u[model.dof("B2", TZ)]


def throw_torsional_stiffness_beam_theory(geom: CrankGeometry | None = None) -> float:
    """Hand calculation of the same beam model, for checking the FE.

    A pure torque T about z, reacted at B1, gives no bearing forces, so the
    journals and the pin carry pure torsion T and each web (along x) a constant
    bending moment T about z (no shear force):
    ``1/k = 2 l_jh/(G J_j) + l_p'/(G J_p) + 2 r/(E I_web)`` with l_jh = zA1
    (journal half plus half a web) and l_p' = zA2 - zA1 (pin plus one web).
    """
    geom = CrankGeometry() if geom is None else geom
    nodes = geom.node_positions()
    E, G = geom.young_modulus, geom.shear_modulus
    nu = geom.poisson_ratio
    j = circular_section(geom.journal_diameter, nu)
    p = circular_section(geom.pin_diameter, nu)
    web = web_section(geom.web_width, geom.web_thickness, nu)
    l_j = (nodes["A1"][1] - nodes["B1"][1]) + (nodes["B2"][1] - nodes["A2"][1])
    l_p = nodes["C2"][1] - nodes["C1"][1]
    flex = l_j / (G * j.torsion_constant) + l_p / (G * p.torsion_constant)
    flex += 2.0 * geom.crank_radius / (E * web.inertia)
    return 1.0 / flex


def throw_torsional_stiffness_ker_wilson(geom: CrankGeometry | None = None) -> float:
    """Empirical crank-throw stiffness, Ker Wilson's equivalent-length formula.

    Equivalent length of one throw (journal centre to journal centre), referred
    to the journal section::

        L_e = (l_j + 0.4 D_j) + (l_c + 0.4 D_c) (D_j^4 - d_j^4)/(D_c^4 - d_c^4)
              + R (D_j^4 - d_j^4) / (l_w W^3)

    and ``k = G J_j / L_e`` with ``J_j = pi (D_j^4 - d_j^4)/32``.

    Symbols: l_j journal length (one full journal, i.e. the two half journals
    of the throw), D_j / d_j journal outer / bore diameter, l_c crank-pin
    length, D_c / d_c pin outer / bore diameter, R crank radius, l_w web
    thickness (along the shaft axis), W web width.  Here the journals and pin
    are solid (d_j = d_c = 0).

    Source: W. Ker Wilson, *Practical Solution of Torsional Vibration
    Problems*, 3rd ed., vol. 1, Chapman & Hall, 1956 (chapter on crankshaft
    stiffness).  CAVEAT: the book could not be consulted while writing this;
    the formula is the form usually reproduced from it in the secondary
    literature, written down from memory, and has NOT been checked against the
    original.  Treat the value as a rough empirical cross-check only (the tests
    only require agreement with the FE within a factor 3).  A different,
    widely quoted empirical formula (Carter 1928, with coefficients 0.8 l_w,
    0.75 l_c and 1.5 R) is sometimes attributed to Ker Wilson because his book
    reproduces it; it is not implemented here.

    The BICERA formula (Nestorides, *A Handbook on Torsional Vibration*, 1958)
    is not implemented: its web and overlap correction factors could not be
    established reliably.
    """
    geom = CrankGeometry() if geom is None else geom
    dj, dc = geom.journal_diameter, geom.pin_diameter
    lj, lc = geom.journal_length, geom.pin_length
    lw, wd, r = geom.web_thickness, geom.web_width, geom.crank_radius
    le = (lj + 0.4 * dj) + (lc + 0.4 * dc) * dj**4 / dc**4 + r * dj**4 / (lw * wd**3)
    jj = math.pi * dj**4 / 32.0
    return geom.shear_modulus * jj / le
