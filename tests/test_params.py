"""Engine parameters: validation, TOML, scaling, checked-in engine files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from crank_slider import EngineParameters, ParameterError
from crank_slider.friction import calibrate_scale, fmep
from crank_slider.gas import WiebeDieselPressure, pressure_difference
from crank_slider.params import (
    FRICTION_CALIBRATION_FMEP,
    FRICTION_CALIBRATION_SPEED,
    FRICTION_SCALE,
)
from crank_slider.urdf import PARAMETER_FILE, URDF_FILES, build_urdf

ROOT = Path(__file__).resolve().parents[1]
P0 = EngineParameters.default()


def test_default_engine_documented_values():
    assert P0.bore == 0.086 and P0.crank_radius == 0.034 and P0.stroke == pytest.approx(0.068)
    assert P0.crank_radius / P0.rod_length == pytest.approx(0.3375, rel=1e-12)
    assert P0.gravity == 9.81 and isinstance(P0.gravity, float)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("rod_length", 0.030, "rod_length must be > crank_radius"),
        ("piston_mass", -1.0, r"piston_mass must be in \[0.05, 50\] kg"),
        ("rod_mass", 0.0, r"rod_mass must be in \[0.05, 50\] kg"),
        ("rod_inertia_cg", -1e-3, r"rod_inertia_cg must be in \[1e-05, 5\] kg m\^2"),
        ("bore", 0.0, r"bore must be in \[0.03, 0.3\] m"),
        ("bore", float("nan"), "bore must be finite"),
        ("crank_radius", float("inf"), "crank_radius must be finite"),
        ("rod_cg_from_big_end", 0.2, r"rod_cg_from_big_end must be in \[0, rod_length"),
        ("compression_ratio", 1.0, r"compression_ratio must be in \[4, 30\]"),
        ("poisson_ratio", 0.6, "poisson_ratio"),
        ("structural_damping_ratio", 1.5, "structural_damping_ratio"),
        ("bore", "86 mm", "bore must be a number"),
        # the reproducers: valid numbers, implausible engines
        ("bore", 1.0, r"bore must be in \[0.03, 0.3\] m"),
        ("bore", 10.0, r"bore must be in \[0.03, 0.3\] m"),
        ("gravity", 1e9, r"gravity must be in \[-20, 20\] m/s\^2"),
        ("piston_mass", 1e-9, r"piston_mass must be in \[0.05, 50\] kg"),
        ("bore", 10**400, "bore must be a number in .* got an integer of about 401 digits"),
        ("bore", [[0.086]], "bore must be a number in .* got an array"),
    ],
)
def test_validation_names_field(field, value, match):
    with pytest.raises(ParameterError, match=match):
        EngineParameters(**{field: value})


def test_plausible_values_accepted():
    # what users and the other issues use: no gravity, the paper's 20 %-low
    # nominal model, 20 % high, with and without geometry
    assert EngineParameters(gravity=0.0).gravity == 0.0
    for f in (0.8, 1.2):
        assert P0.scaled(f).rod_mass == pytest.approx(f * P0.rod_mass, rel=1e-15)
        assert P0.scaled(f, geometry=True).bore == pytest.approx(f * P0.bore, rel=1e-15)
    # a 100 times stiffer shaft (a numerical comparison in test_elastic_plant)
    assert P0.replace(young_modulus=100 * P0.young_modulus).young_modulus == 2.1e13


def test_rod_ratio_range():
    with pytest.raises(ParameterError, match=r"crank_radius / rod_length must be in \[0.15"):
        P0.replace(rod_length=0.5)


@pytest.mark.parametrize("text, match", [
    (b"bore = " + b"9" * 400 + b"\n", "bore must be a number .*integer of about 400 digits"),
    (b"bore = [[0.086]]\n", "bore must be a number .*an array"),
    (b"bore = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deep|bore must be a number"),
    (b"bore = 0.086\n# \xff\xfe caf\xe9\n", "not UTF-8 text"),
    (b"[friction]\nscale = \"2\"\n", r"friction: scale \[-\] must be a number .*the text '2'"),
    (b"friction = 3\n", "friction must be a table"),
    (b"bore = {a = 1}\n", "bore must be a number .*a table"),
])
def test_toml_garbage_one_line_error_with_file_name(tmp_path, text, match):
    bad = tmp_path / "garbage.toml"
    bad.write_bytes(text)
    with pytest.raises(ParameterError, match=match) as info:
        EngineParameters.from_toml(bad)
    msg = str(info.value)
    assert msg.startswith(str(bad)) and "\n" not in msg and len(msg) < 400


def test_toml_unreadable(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        EngineParameters.from_toml(tmp_path / "missing.toml")
    with pytest.raises(ParameterError, match="cannot read"):
        EngineParameters.from_toml(tmp_path)


def test_toml_round_trip(tmp_path):
    p = P0.replace(bore=0.09, gravity=0.0)
    path = tmp_path / "e.toml"
    p.to_toml(path)
    assert EngineParameters.from_toml(path) == p
    assert [f.name for f in tmp_path.iterdir()] == ["e.toml"]  # atomic: no temp left


def test_toml_unknown_key_and_bad_value(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("bore = 0.086\nstroke_length = 0.07\n")
    with pytest.raises(ParameterError, match="unknown parameter.*stroke_length"):
        EngineParameters.from_toml(bad)
    bad.write_text("rod_length = 0.01\n")
    with pytest.raises(ParameterError, match=r"bad.toml.*rod_length"):
        EngineParameters.from_toml(bad)
    bad.write_text("[friction]\nring_widht = 1e-3\n")
    with pytest.raises(ParameterError, match="ring_widht"):
        EngineParameters.from_toml(bad)
    bad.write_text("bore = = 3\n")
    with pytest.raises(ParameterError, match="not valid TOML"):
        EngineParameters.from_toml(bad)


def test_scaled_masses_inertias_stiffness_not_geometry():
    s = P0.scaled(0.8)
    assert s.piston_mass == pytest.approx(0.8 * P0.piston_mass)
    assert s.rod_mass == pytest.approx(0.8 * P0.rod_mass)
    assert s.rod_inertia_cg == pytest.approx(0.8 * P0.rod_inertia_cg)
    assert s.young_modulus == pytest.approx(0.8 * P0.young_modulus)
    # crank inertia follows the density: exactly 0.8 of it (same geometry)
    assert s.crankshaft_inertia == pytest.approx(0.8 * P0.crankshaft_inertia, rel=1e-12)
    assert s.bore == P0.bore and s.rod_length == P0.rod_length
    assert s.friction.n_compression_rings == P0.friction.n_compression_rings
    g = P0.scaled(0.8, geometry=True)
    assert g.bore == pytest.approx(0.8 * P0.bore) and g.rod_length == pytest.approx(
        0.8 * P0.rod_length)
    assert g.friction.n_valves == P0.friction.n_valves  # counts never scaled
    with pytest.raises(ParameterError, match="factor"):
        P0.scaled(0.0)


def _pressure_fn(p):
    g = WiebeDieselPressure(bore=p.bore, crank_radius=p.crank_radius, rod_length=p.rod_length,
                            compression_ratio=p.compression_ratio)
    return lambda th: pressure_difference(g, th, p.crankcase_pressure)


def test_friction_calibration_reproduced_and_realistic():
    # the default scale is what calibrate_scale gives for the stated target
    # (10 significant digits stored), and the resulting FMEP is in the range
    # of real small diesels, 1-2.5 bar, from 700 to 1500 rpm
    kw = dict(bore=P0.bore, journal_diameter=P0.journal_diameter,
              crank_radius=P0.crank_radius, rod_length=P0.rod_length,
              pressure_fn=_pressure_fn(P0))
    s = calibrate_scale(P0.friction, FRICTION_CALIBRATION_FMEP,
                        speed=FRICTION_CALIBRATION_SPEED, **kw)
    assert s == pytest.approx(FRICTION_SCALE, rel=1e-9)
    assert P0.friction.scale == FRICTION_SCALE
    for rpm in (700, 1000, 1432, 1500):
        f = fmep(P0.friction, speed=rpm * math.pi / 30, **kw)
        assert 1.0e5 <= f <= 2.5e5


def test_checked_in_engine_files_match_generator():
    folder = ROOT / "urdf"
    assert EngineParameters.from_toml(folder / PARAMETER_FILE) == P0
    for kind, name in URDF_FILES.items():
        path = folder / name
        if kind == "elastic" and not path.exists():
            continue
        assert path.read_text() == build_urdf(P0, elastic=(kind == "elastic")), (
            f"{path} is stale: run `python -m crank_slider.urdf urdf`")


def test_gravity_sign_pulls_piston_towards_crank():
    # potential energy rises with the piston position (gravity along -I)
    from crank_slider import CrankSlider

    plant = CrankSlider(P0, elastic=False)
    q0, _ = plant.assemble(math.pi / 2)
    q1 = q0.copy()
    q1[plant.i_piston] += 1e-3
    _, e0 = plant.energy(q0, np.zeros(plant.nv))
    _, e1 = plant.energy(q1, np.zeros(plant.nv))
    assert e1 - e0 == pytest.approx(P0.piston_mass * P0.gravity * 1e-3, rel=1e-9)
