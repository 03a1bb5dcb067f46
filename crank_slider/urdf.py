"""URDF generator: the engine description written from the parameters.

A URDF is a tree, so the two loops of the mechanism are cut and closed later
by Pinocchio constraint models (see :mod:`crank_slider.plant`):

* the crank-slider loop is cut at the gudgeon (small-end) pin: the piston
  hangs from the world on a prismatic joint along the cylinder axis I, the
  rod hangs from the crank pin. The rod's big end is a revolute about the pin
  axis (in-plane rotation) followed by a free revolute about the rod's lateral
  axis (the rod's out-of-plane rotation at its big end: a pinned end for the
  rod's out-of-plane bending, so the rod does not stiffen the crank pin's
  tilt). That free rotation is what the closure's out-of-plane row acts on:
  without it the row would have nothing to move (the planar-mechanism trap).
* in the elastic crankshaft, main bearing 2 (see :func:`crank_slider.urdf`'s
  ``bearing2_shell``) is a second closure.

Elastic joints carry their spring stiffness in a ``<stiffness value=".."/>``
child element (N m/rad or N/m), which URDF parsers ignore and the plant reads.
Everything in SI units; visual geometry for the viewer included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

import numpy as np

from .geometry import (
    MassProperties,
    crank_layout,
    crank_mass_properties,
    piston_mass_properties,
    rod_mass_properties,
)

if TYPE_CHECKING:  # pragma: no cover
    from .params import EngineParameters

__all__ = ["build_urdf", "ElasticSpec"]

_WIDE = 1.0e9  # joint limit so wide that a URDF revolute keeps nq = nv = 1


@dataclass(frozen=True)
class ElasticSpec:
    """How the elastic plant is lumped.

    Parameters
    ----------
    crank_segments : int
        Sub-elements per crankshaft member (front stub, journal 1, web 1, pin,
        web 2, journal 2, rear stub). Each sub-element's flexibility is lumped
        at its centre: a torsion joint about the member axis (GJ/l), an
        out-of-plane bending joint (EI/l) and, if ``shear``, a shear slider
        along the out-of-plane direction (kappa G A / l).
    rod_segments : int
        Sub-elements of the rod shank, each with an out-of-plane bending joint.
    shear : bool
        Include the shear sliders (Timoshenko): webs and journals are short and
        thick, and plain EI/l overrates them.
    """

    crank_segments: int = 2
    rod_segments: int = 3
    shear: bool = True

    def __post_init__(self) -> None:
        for name in ("crank_segments", "rod_segments"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 32:
                raise ValueError(f"{name} must be an integer in [1, 32], got {v!r}")


@dataclass
class _Link:
    name: str
    parts: list[MassProperties] = field(default_factory=list)
    visuals: list[str] = field(default_factory=list)
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # in crank frame


def _fmt(v: float) -> str:
    s = f"{v:.17g}"
    return "0" if s in ("-0", "0") else s


def _vec(v) -> str:
    return " ".join(_fmt(float(x)) for x in v)


def _rpy_from_matrix(rot: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (fixed XYZ) of a rotation matrix."""
    sy = -rot[2, 0]
    pitch = math.asin(max(-1.0, min(1.0, sy)))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(rot[2, 1], rot[2, 2])
        yaw = math.atan2(rot[1, 0], rot[0, 0])
    else:  # pragma: no cover - gimbal lock, not met with our axes
        roll = math.atan2(-rot[1, 2], rot[1, 1])
        yaw = 0.0
    return roll, pitch, yaw


def _rot_z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation taking local z to ``axis`` (for URDF cylinders)."""
    a = axis / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, a)
    c = float(z @ a)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1 / (1 + c))


def _visual(name: str, xyz, rot: np.ndarray, geom: str, rgba: str) -> str:
    rpy = _rpy_from_matrix(rot)
    return (
        f'    <visual name="{name}">\n'
        f'      <origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>\n'
        f"      <geometry>{geom}</geometry>\n"
        f'      <material name="{name}_mat"><color rgba="{rgba}"/></material>\n'
        f"    </visual>\n"
    )


_STEEL = "0.62 0.64 0.68 1"
_DARK = "0.35 0.37 0.40 1"
_ROD = "0.80 0.55 0.25 1"
_PISTON = "0.75 0.78 0.82 1"
_LINER = "0.40 0.60 0.85 0.25"


def _inertial(props: MassProperties, origin: np.ndarray) -> str:
    if props.mass <= 0.0:
        return ""
    i = props.inertia
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_vec(props.com - origin)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_fmt(props.mass)}"/>\n'
        f'      <inertia ixx="{_fmt(i[0, 0])}" ixy="{_fmt(i[0, 1])}" ixz="{_fmt(i[0, 2])}" '
        f'iyy="{_fmt(i[1, 1])}" iyz="{_fmt(i[1, 2])}" izz="{_fmt(i[2, 2])}"/>\n'
        "    </inertial>\n"
    )


def _link_xml(link: _Link) -> str:
    props = MassProperties.combine(link.parts) if link.parts else MassProperties(
        0.0, np.zeros(3), np.zeros((3, 3)))
    body = _inertial(props, link.origin) + "".join(link.visuals)
    return f'  <link name="{link.name}">\n{body}  </link>\n'


def _joint_xml(name: str, kind: str, parent: str, child: str, xyz, axis=None,
               stiffness: float | None = None, rpy=(0.0, 0.0, 0.0)) -> str:
    s = (f'  <joint name="{name}" type="{kind}">\n'
         f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
         f'    <origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>\n')
    if axis is not None:
        s += f'    <axis xyz="{_vec(axis)}"/>\n'
    if kind in ("revolute", "prismatic"):
        s += (f'    <limit lower="{-_WIDE:g}" upper="{_WIDE:g}" effort="{_WIDE:g}" '
              f'velocity="{_WIDE:g}"/>\n')
    if stiffness is not None:
        s += f'    <stiffness value="{_fmt(stiffness)}"/>\n'
    return s + "  </joint>\n"


def _member_visual(name, member, s0, s1, origin) -> str:
    p0, p1 = member.point(s0), member.point(s1)
    mid = (p0 + p1) / 2 - origin
    length = float(np.linalg.norm(p1 - p0))
    if member.section == "circle":
        rot = _rot_z_to(member.axis)
        geom = f'<cylinder radius="{_fmt(member.diameter / 2)}" length="{_fmt(length)}"/>'
        return _visual(name, mid, rot, geom, _STEEL)
    rot = member.frame  # columns (axis, y, axis x y): box sized along them
    geom = f'<box size="{_fmt(length)} {_fmt(member.width)} {_fmt(member.thickness)}"/>'
    return _visual(name, mid, rot, geom, _STEEL)


def _lump_visual(lump, origin) -> str:
    if lump.shape == "pad":  # drawn with the web (see _web_extension_visuals)
        return ""
    if lump.shape == "disk":
        d, t = lump.size
        geom = f'<cylinder radius="{_fmt(d / 2)}" length="{_fmt(t)}"/>'
        return _visual(lump.name, lump.props.com - origin, np.eye(3), geom, _DARK)
    a, b, t = lump.size
    geom = f'<box size="{_fmt(a)} {_fmt(b)} {_fmt(t)}"/>'
    return _visual(lump.name, lump.props.com - origin, np.eye(3), geom, _DARK)


def _web_extension_visuals(p) -> list[tuple[str, str, str]]:
    """Drawing-only pads that round the webs off: (visual name, node name, geometry)."""
    out = []
    for i in (1, 2):
        for tag, d in (("root", p.journal_diameter), ("tip", p.web_width)):
            geom = f'<cylinder radius="{_fmt(d / 2)}" length="{_fmt(p.web_thickness)}"/>'
            out.append((f"web{i}_{tag}", f"web{i}_{tag}", geom))
    return out


def build_urdf(p: EngineParameters, *, elastic: bool = False,
               spec: ElasticSpec | None = None) -> str:
    """URDF text of the engine.

    Parameters
    ----------
    p : EngineParameters
        The engine.
    elastic : bool
        False: rigid crankshaft (one body) and rigid rod. True: the crankshaft
        lumped into rigid segments joined by compliant joints, the rod shank
        with out-of-plane bending joints, and the second main bearing's shell.
    spec : ElasticSpec, optional
        Lumping of the elastic plant (default ``ElasticSpec()``).
    """
    spec = spec or ElasticSpec()
    lay = crank_layout(p)
    z_pin = float(lay.member("pin").point(0.5)[2])
    links: list[_Link] = []
    joints: list[str] = []

    # ----------------------------------------------------------- crankshaft
    if not elastic:
        crank = _Link("crank")
        crank.parts.append(crank_mass_properties(p))
        for m in lay.members:
            crank.visuals.append(_member_visual(m.name, m, 0.0, 1.0, crank.origin))
        for lump in lay.lumps:
            crank.visuals.append(_lump_visual(lump, crank.origin))
        links.append(crank)
        joints.append(_joint_xml("crank", "revolute", "world", "crank", (0, 0, 0), (0, 0, 1)))
        owners = dict.fromkeys(lay.nodes, crank) | {"pin_mid": crank}
    else:
        owners = _elastic_crank(p, lay, spec, links, joints)
    pin_link, pin_origin = owners["pin_mid"].name, owners["pin_mid"].origin

    for name, node, geom in _web_extension_visuals(p):
        owner = owners[node]
        owner.visuals.append(_visual(name, lay.nodes[node] - owner.origin, np.eye(3), geom,
                                     _STEEL))

    # ------------------------------------------------------------------ rod
    l = p.rod_length
    pin_point = lay.member("pin").point(0.5)
    rod_base = _Link("rod_big_end")  # massless: between the two big-end revolutes
    links.append(rod_base)
    joints.append(_joint_xml("rod_big_end", "revolute", pin_link, "rod_big_end",
                             pin_point - pin_origin, (0, 0, 1)))
    shank_rot = np.column_stack([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])  # z -> x
    if not elastic:
        rod = _Link("rod")
        rod.parts.append(rod_mass_properties(p))
        rod.visuals += _rod_visuals(p, 0.0, l, np.zeros(3), shank_rot, ends=(True, True))
        links.append(rod)
        joints.append(_joint_xml("rod_tilt", "revolute", "rod_big_end", "rod", (0, 0, 0),
                                 (0, 1, 0)))
        small_end_link, small_end_xyz = "rod", np.array([l, 0.0, 0.0])
    else:
        small_end_link, small_end_xyz = _elastic_rod(p, spec, links, joints, shank_rot)

    # --------------------------------------------------------------- piston
    piston = _Link("piston")
    piston.parts.append(piston_mass_properties(p))
    h = p.piston_length
    x_rot = _rot_z_to(np.array([1.0, 0.0, 0.0]))
    piston.visuals.append(_visual(
        "piston", (h * 0.25, 0, 0), x_rot,
        f'<cylinder radius="{_fmt(p.bore / 2 * 0.99)}" length="{_fmt(h)}"/>', _PISTON))
    piston.visuals.append(_visual(
        "gudgeon_pin", (0, 0, 0), np.eye(3),
        f'<cylinder radius="{_fmt(0.012)}" length="{_fmt(p.bore * 0.8)}"/>', _DARK))
    links.append(piston)
    joints.append(_joint_xml("piston", "prismatic", "world", "piston", (0, 0, z_pin), (1, 0, 0)))

    # ---------------------------------------------------------------- liner
    liner = _Link("liner")
    r = p.crank_radius
    x_bdc, x_tdc = l - r, l + r
    liner_len = (x_tdc - x_bdc) + h
    liner.visuals.append(_visual(
        "liner", ((x_bdc + x_tdc) / 2 + h * 0.25, 0, z_pin), x_rot,
        f'<cylinder radius="{_fmt(p.bore / 2 * 1.08)}" length="{_fmt(liner_len)}"/>', _LINER))
    links.append(liner)
    joints.append(_joint_xml("liner_fix", "fixed", "world", "liner", (0, 0, 0)))

    # frames used by the plant and sensors (fixed, massless)
    links.append(_Link("small_end"))
    joints.append(_joint_xml("small_end_fix", "fixed", small_end_link, "small_end", small_end_xyz))

    kind = "elastic" if elastic else "rigid"
    head = (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by crank_slider.urdf.build_urdf from the engine parameters; "
        "do not edit by hand. -->\n"
        f'<robot name={quoteattr("crank_slider_" + kind)}>\n  <link name="world"/>\n'
    )
    return head + "".join(_link_xml(k) for k in links) + "".join(joints) + "</robot>\n"


def _rod_visuals(p, x0, x1, origin, shank_rot, ends=(False, False)) -> list[str]:
    out = []
    length = x1 - x0
    if length > 0:
        geom = (f'<box size="{_fmt(p.rod_shank_depth * 0.8)} {_fmt(p.rod_shank_depth)} '
                f'{_fmt(length)}"/>')
        out.append(_visual(f"rod_shank_{x0:.4f}", np.array([(x0 + x1) / 2, 0, 0]) - origin,
                           shank_rot, geom, _ROD))
    if ends[0]:
        out.append(_visual("rod_big_end_eye", -origin, np.eye(3),
                           f'<cylinder radius="{_fmt(p.pin_diameter * 0.75)}" '
                           f'length="{_fmt(p.rod_shank_width * 1.2)}"/>', _ROD))
    if ends[1]:
        out.append(_visual("rod_small_end_eye", np.array([p.rod_length, 0, 0]) - origin,
                           np.eye(3), f'<cylinder radius="{_fmt(0.02)}" '
                           f'length="{_fmt(p.rod_shank_width * 1.2)}"/>', _ROD))
    return out


BEARING_SHELL_MASS = 0.05  # kg, the floating shell of main bearing 2 (see _elastic_crank)


def _joint_cuts(member, n: int) -> list[tuple[float, int]]:
    """Where a member's compliant joints sit: (fraction along it, sub-elements lumped).

    One joint at the centre of each of the ``n`` equal sub-elements, except
    that consecutive joints with only mass-free material between them (the
    stretch of a journal or the pin inside a web, of a stub inside a disk:
    ``Member.mass_start`` / ``mass_end``) are merged into one at their mean
    position carrying their sub-elements in series: a segment without mass
    between two joints about the same axes would make the mass matrix
    singular. With the default drawing this happens from 3 sub-elements
    per member on (the rear stub inside the flywheel hub).
    """
    cuts = [(k + 0.5) / n for k in range(n)]

    def massless(a: float, b: float) -> bool:
        return b <= member.mass_start + 1e-12 or a >= member.mass_end - 1e-12

    groups: list[list[float]] = []
    for u in cuts:
        if groups and massless(groups[-1][-1], u):
            groups[-1].append(u)
        else:
            groups.append([u])
    return [(sum(g) / len(g), len(g)) for g in groups]


def _elastic_crank(p, lay, spec: ElasticSpec, links, joints):
    """Crankshaft as rigid segments and compliant joints.

    Returns the segment that holds each node of the layout (by node name),
    and the one holding the crank pin's mid-point (``"pin_mid"``).

    Tree: world -> ``crank`` (revolute about K at main bearing 1) ->
    ``bearing1_rock`` (free revolute about the crank-frame x: the shaft is
    pinned, not clamped, at bearing 1) -> segments. From the bearing-1 segment
    two branches run along the members (front: stub and gear; rear: journal
    1, web 1, pin, web 2, journal 2, stub, flywheel). Each member of length L
    is cut into ``spec.crank_segments`` sub-elements of length h; at the
    centre of each sits a torsion joint about the member axis (G J / h), an
    out-of-plane bending joint about axis x y (E I / h) and, with
    ``spec.shear``, a shear slider along y (kappa G A / h). Every joint's
    axis lies in the throw plane or along y, so journal torsion is web
    bending and web torsion is journal bending: the coupling comes from the
    geometry.

    Main bearing 2 holds journal 2 on the axis in the out-of-plane direction
    y only: nothing in the model moves journal 2 in the throw plane (the
    shaft is rigid there) or axially (to first order), so those closure rows
    would have nothing to act on. The closure is made against a light shell
    (``bearing2_shell``, 50 g) carried by the crank's rotation and free to
    slide along the throw direction and axially: the shell takes those two
    rows (an axially floating bearing, as real engines have one thrust
    bearing) and transmits no load in them, the y row holds the shaft.
    """
    g_mod, e_mod, nu = p.shear_modulus, p.young_modulus, p.poisson_ratio
    root = _Link("crank_root")
    links.append(root)
    joints.append(_joint_xml("crank", "revolute", "world", "crank_root", (0, 0, 0), (0, 0, 1)))
    seg_count = [0]

    def new_link(origin, parent_link, joint_specs):
        """Chain of joints at ``origin``; returns the final (massive) link."""
        parent, parent_origin = parent_link.name, parent_link.origin
        for i, (jname, kind, axis, stiff) in enumerate(joint_specs):
            last = i == len(joint_specs) - 1
            if last:
                seg_count[0] += 1
                cname = f"seg{seg_count[0]:02d}"
            else:
                cname = f"{jname}_link"
            links.append(_Link(cname, origin=np.array(origin, dtype=float)))
            xyz = np.asarray(origin) - parent_origin
            joints.append(_joint_xml(jname, kind, parent, cname, xyz, axis, stiffness=stiff))
            parent, parent_origin = cname, np.asarray(origin, dtype=float)
        return links[-1]

    first = new_link(lay.nodes["bearing1"], root,
                     [("bearing1_rock", "revolute", (1, 0, 0), None)])
    n = spec.crank_segments
    y = np.array([0.0, 1.0, 0.0])
    front = [("front_stub", True)]
    rear = [("journal1", False), ("web1", False), ("pin", False), ("web2", False),
            ("journal2", False), ("rear_stub", False)]
    owners: dict[str, _Link] = {"bearing1": first}
    for branch in (front, rear):
        cur = first
        for name, reverse in branch:
            m = lay.member(name)
            d = -m.axis if reverse else m.axis
            h = m.length / n
            cuts = _joint_cuts(m, n)  # in the member's own fractions
            if reverse:  # walked from its end: fractions from that end
                cuts = [(1.0 - u, c) for u, c in reversed(cuts)]
            u_prev = 0.0
            for k, (u, count) in enumerate(cuts + [(1.0, 0)]):
                # a joint standing for ``count`` sub-elements in series
                k_t = g_mod * m.torsion_constant / (h * max(count, 1))
                k_b = e_mod * m.bending_inertia / (h * max(count, 1))
                k_s = m.shear_coefficient(nu) * g_mod * m.area / (h * max(count, 1))
                s0, s1 = (1 - u, 1 - u_prev) if reverse else (u_prev, u)
                if name == "pin" and u_prev <= 0.5 < u:
                    owners["pin_mid"] = cur
                cur.parts.append(m.piece(s0, s1, p.density))
                cur.visuals.append(_member_visual(f"{name}_{k}", m, s0, s1, cur.origin))
                if u < 1.0:
                    where = m.point(1 - u if reverse else u)
                    specs = [(f"{name}_{k}_torsion", "revolute", d, k_t),
                             (f"{name}_{k}_bending", "revolute", np.cross(d, y), k_b)]
                    if spec.shear:
                        specs.append((f"{name}_{k}_shear", "prismatic", y, k_s))
                    cur = new_link(where, cur, specs)
                u_prev = u
            end_node = m.start if reverse else m.end
            for node_name, pt in lay.nodes.items():
                if np.allclose(pt, end_node):
                    owners[node_name] = cur
    for lump in lay.lumps:
        owner = owners[lump.node]
        owner.parts.append(lump.props)
        owner.visuals.append(_lump_visual(lump, owner.origin))

    # bearing 2 shell: slides along x and z in the crank's rotating frame
    zb2 = lay.nodes["bearing2"]
    sx = _Link("bearing2_shell_x", origin=zb2.copy())
    links.append(sx)
    joints.append(_joint_xml("bearing2_shell_x", "prismatic", "crank_root", sx.name, zb2,
                             (1, 0, 0)))
    sz = _Link("bearing2_shell", origin=zb2.copy())
    ms = BEARING_SHELL_MASS
    sz.parts.append(MassProperties(ms, zb2.copy(), np.eye(3) * ms * 1e-4))
    links.append(sz)
    joints.append(_joint_xml("bearing2_shell_z", "prismatic", sx.name, sz.name, (0, 0, 0),
                             (0, 0, 1)))
    # frames for the plant: sensor stations and torque application points
    for frame, node in (("station_gear", "gear"), ("station_journal1", "bearing1"),
                        ("station_journal2", "bearing2"), ("station_flywheel", "flywheel"),
                        ("station_pin", None)):
        owner = owners[node] if node else owners["pin_mid"]
        pt = lay.nodes[node] if node else lay.member("pin").point(0.5)
        links.append(_Link(frame))
        joints.append(_joint_xml(f"{frame}_fix", "fixed", owner.name, frame, pt - owner.origin))
    return owners


def rod_lumps(p):
    """Big-end and small-end lumps of the elastic rod: (m_be, m_se, izz_be) in kg, kg m^2.

    The shank is uniform (density x shank section over the whole length l);
    two point masses at the pin centres make up the rod's mass and centre of
    mass; the in-plane inertia left over to reach ``rod_inertia_cg`` is given
    to the big-end eye about the pin axis (it does not enter the rod's
    out-of-plane bending, whose pinned-pinned ends do not translate).
    """
    l, a, m = p.rod_length, p.rod_cg_from_big_end, p.rod_mass
    m_s = p.density * p.rod_shank_width * p.rod_shank_depth * l
    m_se = (m * a - m_s * l / 2) / l
    m_be = m - m_s - m_se
    if m_se < 0 or m_be < 0:
        raise ValueError("rod_shank_width/rod_shank_depth give a shank heavier than the rod "
                         "allows with this rod_cg_from_big_end: make the shank smaller")
    izz = m_be * a**2 + m_se * (l - a) ** 2 + m_s * (l**2 / 12 + (l / 2 - a) ** 2)
    extra = p.rod_inertia_cg - izz
    if extra < 0:
        raise ValueError(f"rod_inertia_cg must be >= {izz:.4g} kg m^2 for this rod's mass "
                         "distribution in the elastic plant")
    return m_be, m_se, extra


def _elastic_rod(p, spec, links, joints, shank_rot):
    """Rod shank with out-of-plane bending joints (E I / h) at sub-element centres."""
    l, n = p.rod_length, spec.rod_segments
    w, d = p.rod_shank_width, p.rod_shank_depth
    k_b = p.young_modulus * (d * w**3 / 12) / (l / n)
    m_be, m_se, izz_be = rod_lumps(p)
    rho_a = p.density * w * d
    cuts = [(k + 0.5) * l / n for k in range(n)] + [l]
    x_prev = 0.0
    link = _Link("rod_0")
    links.append(link)
    joints.append(_joint_xml("rod_tilt", "revolute", "rod_big_end", "rod_0", (0, 0, 0), (0, 1, 0)))
    link.parts.append(MassProperties(m_be, np.zeros(3), np.diag([0.0, 0.0, izz_be])))
    link.visuals += _rod_visuals(p, 0.0, 0.0, np.zeros(3), shank_rot, ends=(True, False))
    origin = 0.0
    for k, x in enumerate(cuts):
        seg = x - x_prev
        com = np.array([(x + x_prev) / 2, 0.0, 0.0])
        ms = rho_a * seg
        inertia = np.diag([ms * (w**2 + d**2) / 12, ms * (seg**2 + w**2) / 12,
                           ms * (seg**2 + d**2) / 12])
        link.parts.append(MassProperties(ms, com, inertia))
        link.visuals += _rod_visuals(p, x_prev, x, np.array([origin, 0, 0]), shank_rot)
        if x < l:
            new = _Link(f"rod_{k + 1}", origin=np.array([x, 0.0, 0.0]))
            links.append(new)
            joints.append(_joint_xml(f"rod_{k}_bending", "revolute", link.name, new.name,
                                     (x - origin, 0, 0), (0, 1, 0), stiffness=k_b))
            link, origin = new, x
        x_prev = x
    link.parts.append(MassProperties(m_se, np.array([l, 0.0, 0.0]), np.zeros((3, 3))))
    link.visuals += _rod_visuals(p, l, l, np.array([origin, 0, 0]), shank_rot, ends=(False, True))
    return link.name, np.array([l - origin, 0.0, 0.0])


URDF_FILES = {"rigid": "crank_slider_rigid.urdf", "elastic": "crank_slider_elastic.urdf"}
PARAMETER_FILE = "engine.toml"


def write_engine_files(folder, p: EngineParameters | None = None) -> list:
    """Write the parameter file and the URDF(s) of the engine into ``folder``.

    This is how the checked-in files under ``urdf/`` are made
    (``python -m crank_slider.urdf``); a test checks they match.
    """
    import os
    import tempfile
    from pathlib import Path

    from .params import EngineParameters

    p = p or EngineParameters.default()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    p.to_toml(folder / PARAMETER_FILE)
    written.append(folder / PARAMETER_FILE)
    for kind, name in URDF_FILES.items():
        try:
            text = build_urdf(p, elastic=(kind == "elastic"))
        except NotImplementedError:
            continue
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", dir=folder)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, folder / name)
        written.append(folder / name)
    return written


if __name__ == "__main__":  # pragma: no cover
    import sys

    for path in write_engine_files(sys.argv[1] if len(sys.argv) > 1 else "urdf"):
        print(path)
