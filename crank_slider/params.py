"""Engine parameters: one frozen dataclass in SI units, validated on construction.

The default engine is a single-cylinder, four-stroke, naturally aspirated
direct-injection diesel of 86 mm bore and 68 mm stroke, the size of the
research engines the P-omega method was developed on (Kfoury et al. 2006 give
no dimensions; the crank radius / rod length ratio 0.3375 is deduced from the
initial rates of their eq. 29: beta_dot / theta_dot = 24.74 / 73.3 =
50.63 / 150 = 0.3375 at top dead centre).

Every field is in SI units (m, kg, kg m^2, Pa, N/m^2 ...). Degrees, rpm and
bar appear only at the edges (files, plots, command line).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ._checks import check_in_range, show_value
from ._io import atomic_write_text
from .errors import ParameterError
from .friction import FrictionParameters

__all__ = ["EngineParameters", "ParameterError", "RANGES", "ROD_RATIO_RANGE"]


# Calibration of Table 1 for the default engine. Read in plain SI the Table 1
# constants give 3.6-5.8 bar FMEP here (the auxiliaries term dominates), several
# times a real engine's. One factor on every term is chosen so that the cycle
# FMEP at a constant 1000 rpm with the default firing trace
# (WiebeDieselPressure for this engine) is 1.6 bar, a typical value for a
# small single-cylinder diesel; it then gives 1.35 bar at 700 rpm and 2.0 bar at
# 1432 rpm. Obtained with friction.calibrate_scale; tests/test_params.py
# recomputes it.
FRICTION_SCALE = 0.3145843428
FRICTION_CALIBRATION_FMEP = 1.6e5  # Pa
FRICTION_CALIBRATION_SPEED = 1000 * math.pi / 30  # rad/s


# Fields that are lengths (scaled by ``scaled(..., geometry=True)`` only).
_LENGTHS = (
    "bore",
    "crank_radius",
    "rod_length",
    "rod_cg_from_big_end",
    "rod_shank_width",
    "rod_shank_depth",
    "piston_length",
    "journal_diameter",
    "journal_length",
    "pin_diameter",
    "pin_length",
    "web_width",
    "web_thickness",
    "counterweight_radial_length",
    "counterweight_width",
    "counterweight_offset",
    "gear_overhang",
    "gear_diameter",
    "gear_thickness",
    "flywheel_overhang",
    "flywheel_diameter",
    "flywheel_thickness",
)
# Mass-like and stiffness-like fields, scaled by ``scaled(factor)``.
_MASSES = ("piston_mass", "rod_mass", "density")
_INERTIAS = ("rod_inertia_cg",)
_STIFFNESSES = ("young_modulus",)

# Plausible range of every field: (low, high, unit, low end excluded). Wide
# enough for any single-cylinder engine this model suits (40-250 mm bore) and
# for every parameter scaled by 0.8 or 1.2 (EngineParameters.scaled, with or
# without geometry); narrow enough that a unit slip (a bore of 86 instead of
# 0.086, gravity in mm/s^2, a mass in g) is refused. The table is repeated in
# the class docstring and the README; tests/test_robustness.py draws values
# on both sides of every limit.
RANGES: dict[str, tuple[float, float, str, bool]] = {
    "bore": (0.03, 0.3, "m", False),
    "crank_radius": (0.01, 0.2, "m", False),
    "rod_length": (0.03, 0.8, "m", False),
    "piston_mass": (0.05, 50.0, "kg", False),
    "rod_mass": (0.05, 50.0, "kg", False),
    "rod_cg_from_big_end": (0.0, 0.8, "m", False),
    "rod_inertia_cg": (1e-5, 5.0, "kg m^2", False),
    "rod_shank_width": (0.003, 0.15, "m", False),
    "rod_shank_depth": (0.003, 0.15, "m", False),
    "piston_length": (0.02, 0.5, "m", False),
    "compression_ratio": (4.0, 30.0, "", False),
    "journal_diameter": (0.01, 0.3, "m", False),
    "journal_length": (0.005, 0.3, "m", False),
    "pin_diameter": (0.01, 0.3, "m", False),
    "pin_length": (0.005, 0.3, "m", False),
    "web_width": (0.02, 0.6, "m", False),
    "web_thickness": (0.005, 0.2, "m", False),
    "counterweight_radial_length": (0.005, 0.4, "m", False),
    "counterweight_width": (0.01, 0.6, "m", False),
    "counterweight_offset": (0.001, 0.2, "m", False),
    "gear_overhang": (0.005, 0.4, "m", False),
    "gear_diameter": (0.02, 0.6, "m", False),
    "gear_thickness": (0.003, 0.2, "m", False),
    "flywheel_overhang": (0.005, 0.5, "m", False),
    "flywheel_diameter": (0.05, 1.5, "m", False),
    "flywheel_thickness": (0.005, 0.3, "m", False),
    "density": (1000.0, 20000.0, "kg/m^3", False),
    # steel is 2.1e11; up to 100 times that is accepted for numerical
    # "stiff shaft" comparisons (tests/test_elastic_plant.py)
    "young_modulus": (1e10, 5e13, "Pa", False),
    "poisson_ratio": (0.0, 0.49, "", False),
    "structural_damping_ratio": (0.0, 0.2, "", False),
    # both signs: a vertical engine (+), an inverted one (-), horizontal (0)
    "gravity": (-20.0, 20.0, "m/s^2", False),
    "crankcase_pressure": (0.0, 5e5, "Pa", False),
}
#: Plausible crank radius / rod length (lambda): 0.15-0.5 (real engines 0.25-0.35).
ROD_RATIO_RANGE = (0.15, 0.5)


#: The table of ``calibrated.toml`` that belongs to the bench's pressure
#: trace (phasing, offset), not to the engine: EngineParameters ignores it.
PRESSURE_CORRECTION_TABLE = "pressure_correction"
_MAX_TOML_BYTES = 1_000_000  # an engine file is a few hundred bytes


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The table of a TOML file (at most 1 MB, UTF-8); every failure is one
    :class:`ParameterError` line naming the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > _MAX_TOML_BYTES:
            raise ParameterError(f"{path}: {size} bytes; an engine file is at most "
                                 f"{_MAX_TOML_BYTES} bytes")
        raw = path.read_bytes()
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ParameterError(f"{path}: not valid TOML: arrays or tables nested too "
                             "deep") from None


@dataclass(frozen=True)
class EngineParameters:
    """Parameters of a single-cylinder crank-slider engine, SI units.

    Frames (the paper's): K along the crankshaft axis, I along the cylinder
    axis pointing from the crank towards the cylinder head, J = K x I.
    In the crank's own frame, x points along the throw (axis to crank pin).

    Parameters
    ----------
    bore : float
        Cylinder bore D in m (86 mm).
    crank_radius : float
        Crank radius r in m (34 mm: 68 mm stroke).
    rod_length : float
        Connecting-rod length l between pin centres in m; default r / 0.3375
        (the paper's ratio, eq. 29).
    piston_mass : float
        Piston with rings and gudgeon pin in kg (0.75 kg: typical of an 86 mm
        aluminium diesel piston, about 0.6 kg, plus a 0.15 kg pin).
    rod_mass : float
        Connecting rod in kg (0.85 kg: typical forged steel rod of this size).
    rod_cg_from_big_end : float
        Distance of the rod's centre of mass from the big-end centre in m
        (0.030 m, 30 % of l: typical; big ends carry most of the mass).
    rod_inertia_cg : float
        Rod moment of inertia about the axis parallel to the crankshaft through
        its centre of mass in kg m^2. Default 1.5e-3: 0.85 of m a b (a, b the
        distances of the centre of mass to the two pins), the usual ratio for
        real rods (m a b is the two-point-mass equivalent).
    rod_shank_width, rod_shank_depth : float
        Rod shank section in m: width along K (out-of-plane bending, the
        paper's W_cr) 18 mm and depth in the plane of motion 26 mm. Used only
        by the elastic rod.
    piston_length : float
        Piston height in m, for drawing only (75 mm).
    compression_ratio : float
        Geometric compression ratio (17.5, typical DI diesel).
    journal_diameter, journal_length : float
        Main journals in m (45 mm, 30 mm).
    pin_diameter, pin_length : float
        Crank pin in m (45 mm, 30 mm).
    web_width, web_thickness : float
        Crank webs in m: width along J-in-the-crank-frame (out-of-plane
        direction) 80 mm, thickness along K 20 mm; each web runs radially from
        the shaft axis to the pin axis.
    counterweight_radial_length, counterweight_width, counterweight_offset : float
        Each counterweight is a box on its web, opposite the pin, spanning
        radially from ``counterweight_offset`` to ``counterweight_offset +
        counterweight_radial_length`` from the axis, ``counterweight_width``
        wide and one web thick, in m (40, 90, 10 mm: about 60 % balance of the
        rotating masses, typical for a single).
    gear_overhang, gear_diameter, gear_thickness : float
        Crank gear, overhung in front of main bearing 1 on a journal-size stub,
        in m (40, 100, 20 mm).
    flywheel_overhang, flywheel_diameter, flywheel_thickness : float
        Flywheel disk behind main bearing 2, in m (40, 300, 40 mm: 22 kg and
        0.25 kg m^2, a single-cylinder flywheel).
    density, young_modulus, poisson_ratio : float
        Crankshaft steel: 7850 kg/m^3, 210 GPa, 0.3. The rod uses the same steel.
    structural_damping_ratio : float
        Damping ratio of every elastic mode (dimensionless; used by the
        elastic plant). Default 0.005: a lightly damped steel crankshaft
        without a torsional damper. The paper's detailed model has no
        structural damping at all (its eq. 5-7), but an undamped plant keeps
        the lumping's artefact modes (up to 1e5 Hz) ringing: a four-cycle
        700 rpm run at 0 had not finished after 14 min of CPU, against 65 s
        at 0.005. The
        elastic part of the encoder signal, and with it the error of P-omega
        on the raw encoder, depends on this choice: at 700 rpm eps_fc was
        0.58 / 0.74 / 1.03 / 1.48 at 0.02 / 0.01 / 0.005 / 0.0025 (last of
        four cycles of the paper's case 1, which starts from zero elastic
        deflection, so part of it is start-up ringing still dying away).
    gravity : float
        Gravitational acceleration in m/s^2 along the cylinder axis, positive
        when it pulls the piston from the cylinder head towards the crank
        (a vertical engine); 0 switches gravity off.
    crankcase_pressure : float
        Pressure under the piston in Pa (1 atm).
    friction : FrictionParameters
        Constants of the Table 1 friction model.

    Notes
    -----
    Plausible ranges (:data:`RANGES`; anything outside is refused with a
    one-line :class:`ParameterError` naming the field and the range):

    ===========================================  ================  ========
    field                                        range             unit
    ===========================================  ================  ========
    bore                                         0.03 - 0.3        m
    crank_radius                                 0.01 - 0.2        m
    rod_length                                   0.03 - 0.8        m
    crank_radius / rod_length                    0.15 - 0.5        -
    piston_mass, rod_mass                        0.05 - 50         kg
    rod_cg_from_big_end                          0 - rod_length    m
    rod_inertia_cg                               1e-5 - 5          kg m^2
    rod_shank_width, rod_shank_depth             0.003 - 0.15      m
    piston_length                                0.02 - 0.5        m
    compression_ratio                            4 - 30            -
    journal_diameter, pin_diameter               0.01 - 0.3        m
    journal_length, pin_length                   0.005 - 0.3       m
    web_width (>= pin, journal diameters)        0.02 - 0.6        m
    web_thickness                                0.005 - 0.2       m
    counterweight_radial_length                  0.005 - 0.4       m
    counterweight_width                          0.01 - 0.6        m
    counterweight_offset                         0.001 - 0.2       m
    gear_overhang                                0.005 - 0.4       m
    gear_diameter                                0.02 - 0.6        m
    gear_thickness                               0.003 - 0.2       m
    flywheel_overhang                            0.005 - 0.5       m
    flywheel_diameter                            0.05 - 1.5        m
    flywheel_thickness                           0.005 - 0.3       m
    density                                      1000 - 20000      kg/m^3
    young_modulus                                1e10 - 5e13       Pa
    poisson_ratio                                0 - 0.49          -
    structural_damping_ratio                     0 - 0.2           -
    gravity                                      -20 - 20          m/s^2
    crankcase_pressure                           0 - 5e5           Pa
    ===========================================  ================  ========

    The friction constants have their own table
    (:class:`~crank_slider.friction.FrictionParameters`).
    """

    bore: float = 0.086
    crank_radius: float = 0.034
    rod_length: float = 0.034 / 0.3375
    piston_mass: float = 0.75
    rod_mass: float = 0.85
    rod_cg_from_big_end: float = 0.030
    rod_inertia_cg: float = 1.5e-3
    rod_shank_width: float = 0.018
    rod_shank_depth: float = 0.026
    piston_length: float = 0.075
    compression_ratio: float = 17.5
    journal_diameter: float = 0.045
    journal_length: float = 0.030
    pin_diameter: float = 0.045
    pin_length: float = 0.030
    web_width: float = 0.080
    web_thickness: float = 0.020
    counterweight_radial_length: float = 0.040
    counterweight_width: float = 0.090
    counterweight_offset: float = 0.010
    gear_overhang: float = 0.040
    gear_diameter: float = 0.100
    gear_thickness: float = 0.020
    flywheel_overhang: float = 0.040
    flywheel_diameter: float = 0.300
    flywheel_thickness: float = 0.040
    density: float = 7850.0
    young_modulus: float = 2.1e11
    poisson_ratio: float = 0.3
    structural_damping_ratio: float = 0.005
    gravity: float = 9.81
    crankcase_pressure: float = 101325.0
    friction: FrictionParameters = field(
        default_factory=lambda: FrictionParameters(scale=FRICTION_SCALE))

    # ------------------------------------------------------------------ checks
    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "friction":
                if not isinstance(self.friction, FrictionParameters):
                    raise ParameterError(
                        f"friction must be a FrictionParameters, got {show_value(self.friction)}"
                    )
                continue
            lo, hi, unit, lo_open = RANGES[f.name]
            value = check_in_range(f.name, getattr(self, f.name), lo, hi, unit, lo_open=lo_open,
                                   what="plausible for a single-cylinder engine")
            object.__setattr__(self, f.name, value)
        r, l = self.crank_radius, self.rod_length
        if not l > r:
            raise ParameterError(
                f"rod_length must be > crank_radius = {r!r} m (else the crank cannot turn), "
                f"got {l!r}"
            )
        lam_lo, lam_hi = ROD_RATIO_RANGE
        if not lam_lo <= r / l <= lam_hi:
            raise ParameterError(
                f"crank_radius / rod_length must be in [{lam_lo:g}, {lam_hi:g}] (plausible "
                f"crank-rod ratio), got {r / l:.4g} (crank_radius {r!r} m, rod_length {l!r} m)"
            )
        if not 0.0 <= self.rod_cg_from_big_end <= l:
            raise ParameterError(
                f"rod_cg_from_big_end must be in [0, rod_length = {l!r}] m, "
                f"got {self.rod_cg_from_big_end!r}"
            )
        if self.web_width < max(self.pin_diameter, self.journal_diameter):
            raise ParameterError(
                f"web_width must be >= the pin and journal diameters "
                f"({max(self.pin_diameter, self.journal_diameter)!r} m), got {self.web_width!r}"
            )

    # ------------------------------------------------------------- properties
    @property
    def stroke(self) -> float:
        """Stroke 2 r in m."""
        return 2.0 * self.crank_radius

    @property
    def piston_area(self) -> float:
        """Piston crown area pi D^2 / 4 in m^2."""
        return math.pi * self.bore**2 / 4.0

    @property
    def displacement(self) -> float:
        """Swept volume in m^3."""
        return self.piston_area * self.stroke

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) in Pa."""
        return self.young_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def crankshaft_inertia(self) -> float:
        """Moment of inertia of the crankshaft about its axis K in kg m^2.

        The crankshaft alone, with flywheel, gear and counterweights and no
        share of the rod, computed from the geometry (the same mass model the
        Pinocchio bodies carry; the tests check both agree).
        """
        from .geometry import crank_mass_properties

        return float(crank_mass_properties(self).about(np.zeros(3))[2, 2])

    # ------------------------------------------------------------ derivations
    def scaled(self, factor: float, *, geometry: bool = False) -> EngineParameters:
        """A copy with masses, inertias, stiffnesses (and damping) times ``factor``.

        Damping follows because it is a ratio of critical damping, and the
        critical damping of every mode scales with sqrt(k m). Geometry (every
        length) is scaled only when ``geometry=True``; counts (rings, valves)
        never. The friction model is left as it is (the nominal model of the
        observer has no friction).

        Parameters
        ----------
        factor : float
            Positive scale factor (0.8 for the paper's 20 %-low nominal model).
        geometry : bool
            Also multiply every length by ``factor``.
        """
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not (
            math.isfinite(factor) and factor > 0
        ):
            raise ParameterError(f"factor must be a finite number > 0, got {factor!r}")
        changes: dict[str, float] = {}
        for name in _MASSES + _INERTIAS + _STIFFNESSES:
            changes[name] = getattr(self, name) * factor
        if geometry:
            for name in _LENGTHS:
                changes[name] = getattr(self, name) * factor
        return dataclasses.replace(self, **changes)

    def replace(self, **changes: Any) -> EngineParameters:
        """A validated copy with some fields changed."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def default(cls) -> EngineParameters:
        """The documented default engine (86 x 68 mm single-cylinder diesel)."""
        return cls()

    # ------------------------------------------------------------------- TOML
    def to_dict(self) -> dict[str, Any]:
        """Plain dict (floats, and a ``friction`` sub-table)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            if f.name == "friction":
                out["friction"] = {
                    g.name: getattr(self.friction, g.name) for g in fields(self.friction)
                }
            else:
                out[f.name] = getattr(self, f.name)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "parameters") -> EngineParameters:
        """Build from a dict; unknown keys are errors (no silent defaults)."""
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ParameterError(
                f"{source}: unknown parameter(s) {', '.join(sorted(unknown))}; "
                f"known: {', '.join(sorted(known))}"
            )
        kwargs = dict(data)
        if "friction" in kwargs:
            fr = kwargs["friction"]
            if not isinstance(fr, dict):
                raise ParameterError(f"{source}: friction must be a table ([friction]), "
                                     f"got {show_value(fr)}")
            fknown = {g.name for g in fields(FrictionParameters)}
            funknown = set(fr) - fknown
            if funknown:
                raise ParameterError(
                    f"{source}: unknown friction parameter(s) {', '.join(sorted(funknown))}; "
                    f"known: {', '.join(sorted(fknown))}"
                )
            try:
                kwargs["friction"] = FrictionParameters(**fr)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"{source}: friction: {exc}") from None
        try:
            return cls(**kwargs)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> EngineParameters:
        """Load from a TOML file (SI units, keys as the field names).

        Keys left out take the default engine's value; unknown keys are errors.
        A ``[pressure_correction]`` table (what ``crank-slider calibrate``
        adds to ``calibrated.toml``: the bench's pressure phasing and offset,
        not the engine's) is accepted and not used here;
        ``observer.calibrate.read_engine_file`` reads it.
        """
        data = read_toml(path)
        data.pop(PRESSURE_CORRECTION_TABLE, None)
        return cls.from_dict(data, source=str(path))

    def to_toml(self, path: str | os.PathLike[str]) -> None:
        """Write to a TOML file atomically (a temporary file, then a rename)."""
        path = Path(path)
        text = (
            "# Engine parameters for crank_slider, SI units (m, kg, kg m^2, Pa, m/s^2).\n"
            "# See crank_slider.EngineParameters for the meaning and source of each value.\n"
            + tomli_w.dumps(self.to_dict())
        )
        _atomic_write_text(path, text)




def _atomic_write_text(path: Path, text: str) -> None:
    """Kept for code that imported it: :func:`crank_slider._io.atomic_write_text`."""
    atomic_write_text(path, text)
