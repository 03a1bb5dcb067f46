"""Tests of crank_slider.gas: periodic pressure tables and the Wiebe diesel model."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest

from crank_slider import gas
from crank_slider.gas import (
    CYCLE_RAD,
    GasModel,
    GasPressureTable,
    WiebeDieselPressure,
    pressure_difference,
)

DEG = math.pi / 180.0


# ---------------------------------------------------------------------------
# fixtures and helpers
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def firing() -> WiebeDieselPressure:
    return WiebeDieselPressure.default()


@pytest.fixture(scope="module")
def motored() -> WiebeDieselPressure:
    return WiebeDieselPressure(firing=False)


def smooth_p(theta):
    """A smooth 4*pi-periodic test pressure in Pa (theta in rad)."""
    return 2e5 + 1e5 * np.cos(theta / 2.0)


def smooth_table(step_deg: float = 1.0, start_deg: float = 0.0) -> GasPressureTable:
    deg = start_deg + np.arange(int(round(720 / step_deg))) * step_deg
    return GasPressureTable(deg, smooth_p(deg * DEG))


def own_volume(theta, m: WiebeDieselPressure):
    """Cylinder volume in m^3 written out here, independently of gas.py."""
    r, l = m.crank_radius, m.rod_length
    area = math.pi * m.bore**2 / 4
    vd = area * 2 * r
    vc = vd / (m.compression_ratio - 1)
    x = r * np.cos(theta) + np.sqrt(l**2 - (r * np.sin(theta)) ** 2)
    return vc + area * (r + l - x)


def write(path, text: str):
    path.write_text(text, encoding="utf-8")
    return path


def good_csv_lines(n: int = 12, unit: str = "bar") -> list[str]:
    deg = np.arange(n) * (720.0 / n)
    p = smooth_p(deg * DEG) / (1e5 if unit == "bar" else 1.0)
    return [f"crank_angle_deg,pressure_{unit}"] + [
        f"{float(a)!r},{float(b)!r}" for a, b in zip(deg, p, strict=True)
    ]


# ---------------------------------------------------------------------------
# Wiebe model: shape of the default trace
# ---------------------------------------------------------------------------


def test_default_peak_like_na_di_diesel(firing):
    theta_pk, p_pk = firing.peak()
    # Kfoury et al. 2006 trace: peak 6-8 MPa a few degrees after firing TDC.
    assert 6e6 <= p_pk <= 8e6
    # Window 362-372 deg: just after firing TDC (360 deg).
    assert 362.0 <= theta_pk / DEG <= 372.0
    # peak() must be the true maximum: a dense 0.01 deg sweep may not exceed it (1e-9 rel).
    th = np.arange(0.0, 720.0, 0.01) * DEG
    assert np.max(firing(th)) <= p_pk * (1 + 1e-9)


def test_default_trace_levels(firing):
    # Gas-exchange strokes sit on the set pressures (exactly, away from the ramps): 1e-9 rel.
    assert firing(100 * DEG) == pytest.approx(firing.intake_pressure, rel=1e-9)
    assert firing(650 * DEG) == pytest.approx(firing.exhaust_pressure, rel=1e-9)
    # Compression to about 4-5 MPa at firing TDC even when firing (SOC only 4 deg before).
    assert 4e6 <= firing(2 * math.pi) <= 6e6
    # Positive everywhere (absolute pressure).
    assert np.all(firing(np.linspace(0, CYCLE_RAD, 7201)) > 0)


def test_periodic(firing):
    th = np.linspace(-3 * CYCLE_RAD, 3 * CYCLE_RAD, 4001)
    p = firing(th)
    # Period 4*pi: shifted angles differ only by rounding of theta (~1e-15 rad), 1e-9 rel.
    np.testing.assert_allclose(firing(th + CYCLE_RAD), p, rtol=1e-9)
    np.testing.assert_allclose(firing(th - CYCLE_RAD), p, rtol=1e-9)
    # Also across many cycles (cumulative crank angle of a long run): 1e-9 rel.
    np.testing.assert_allclose(firing(th + 50 * CYCLE_RAD), p, rtol=1e-9)


def _check_continuous(model, theta0: float) -> None:
    eps = 1e-6
    th = np.linspace(0, CYCLE_RAD, 7201)
    dscale = np.max(np.abs(model.derivative(th)))
    left, right = model(theta0 - eps), model(theta0 + eps)
    # Value: over 2e-6 rad the pressure moves at most 2e-6*max|p'|; a step would be far larger.
    assert abs(right - left) <= 2 * eps * dscale * 1.01
    dl, dr = model.derivative(theta0 - eps), model.derivative(theta0 + eps)
    # Slope: a kink would change it by a fraction of max|p'|; 1e-4*max|p'| is 0.01 %.
    assert abs(dr - dl) <= 1e-4 * dscale


@pytest.mark.parametrize("where_deg", [0.0, 720.0, 180.0, 540.0, 590.0, 15.0, 705.0])
@pytest.mark.parametrize("kind", ["firing", "motored"])
def test_continuous_at_wrap_and_valve_events(kind, where_deg, request):
    model = request.getfixturevalue(kind)
    _check_continuous(model, where_deg * DEG)


def _node_slope_changes(model: WiebeDieselPressure) -> tuple[np.ndarray, np.ndarray]:
    """Change of the chord slope (Pa/rad) at each stored node, and the node angles in deg."""
    p = model.table.pressure_pa
    h = CYCLE_RAD / p.size
    chord = np.diff(np.concatenate([p, p[:1]])) / h  # slope from node k to node k+1
    change = np.abs(chord - np.roll(chord, 1))
    return change, model.table.crank_angle_deg


@pytest.mark.parametrize(
    "kw",
    [{}, {"firing": False}, {"ivc_deg": 210.0, "evo_deg": 500.0}],
    ids=["default", "motored", "ivc210-evo500"],
)
def test_raw_trace_has_no_kink_at_joins(kw):
    # The spline hides kinks, so check the tabulated trace itself: at every join the chord
    # slope may change only smoothly. A kink of the compression slope at IVC = 210 deg would
    # be ~2e4 Pa/rad, the tolerance 1e-4 * max|p'| is ~1.5e3 Pa/rad or less.
    m = WiebeDieselPressure(**kw)
    change, deg = _node_slope_changes(m)
    scale = np.max(np.abs(m.derivative(np.linspace(0, CYCLE_RAD, 7201))))
    joins = [
        0.0,
        m.ivc_deg - 20.0,
        m.ivc_deg,
        m.evo_deg,
        m.evo_deg + m.blowdown_deg,
        720.0 - m.overlap_deg / 2,
        m.overlap_deg / 2,
    ]
    for d in joins:
        k = int(round((d % 720.0) / (720.0 / deg.size)))
        near = change[np.arange(k - 2, k + 3) % deg.size]
        assert np.all(near <= 1e-4 * scale), (d, near, scale)


def test_motored_peak_and_symmetry(motored):
    theta_pk, _ = motored.peak()
    # No heat release: the maximum is at minimum volume, firing TDC, within 1 deg.
    assert theta_pk / DEG == pytest.approx(360.0, abs=1.0)
    d = np.linspace(0.0, 180.0, 721) * DEG
    # Same polytrope up and down and a volume symmetric about TDC: mirror image about 360 deg
    # over the closed part (IVC 180 .. EVO 540); ODE at rtol 1e-11, so 1e-6 rel is generous.
    np.testing.assert_allclose(motored(2 * math.pi + d), motored(2 * math.pi - d), rtol=1e-6)


def test_motored_polytrope(motored):
    n = motored.polytropic_exponent
    rc = motored.compression_ratio
    # Closed form: IVC at BDC, so p(TDC) = p_ivc * rc^n; 2 % asked, the ODE gives ~1e-9.
    assert motored(2 * math.pi) == pytest.approx(motored.intake_pressure * rc**n, rel=2e-2)
    assert motored(2 * math.pi) == pytest.approx(motored.intake_pressure * rc**n, rel=1e-6)
    # p V^n constant over the closed part (180..540 deg), V from this file's own formula:
    # 1e-6 rel covers ODE error (rtol 1e-11) and spline interpolation on the 0.1 deg grid.
    th = np.linspace(180.0, 540.0, 3607) * DEG
    inv = motored(th) * own_volume(th, motored) ** n
    np.testing.assert_allclose(inv, inv[0], rtol=1e-6)
    # The model's own volume() agrees with the independent formula (1e-12 rel, same algebra).
    np.testing.assert_allclose(motored.volume(th), own_volume(th, motored), rtol=1e-12)


def test_zero_heat_release_equals_motored(motored):
    zero = WiebeDieselPressure(heat_release=0.0, firing=True)
    th = np.linspace(0, CYCLE_RAD, 2881)
    # Same ODE with dQ = 0: identical computation, so equal to 1e-12 rel.
    np.testing.assert_allclose(zero(th), motored(th), rtol=1e-12)


def test_firing_above_motored_after_soc(firing, motored):
    th = np.linspace(360.0, 540.0, 181) * DEG
    # Heat release only adds pressure in the closed part after SOC (>= within 1e-9 rel).
    assert np.all(firing(th) >= motored(th) * (1 - 1e-9))


# ---------------------------------------------------------------------------
# derivative against finite differences
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["firing", "motored", "table"])
def test_derivative_matches_central_difference(which, request):
    model = smooth_table(1.0) if which == "table" else request.getfixturevalue(which)
    rng = np.random.default_rng(20240611)
    th = rng.uniform(-CYCLE_RAD, 2 * CYCLE_RAD, 500)
    h = 1e-5
    fd = (model(th + h) - model(th - h)) / (2 * h)
    scale = np.max(np.abs(model.derivative(np.linspace(0, CYCLE_RAD, 7201))))
    # Central difference on a cubic: error h^2/6 p''' plus rounding eps*p/h, both far below
    # 1e-4 relative; atol 1e-4*max|p'| covers points where p' ~ 0 (the flat strokes).
    np.testing.assert_allclose(model.derivative(th), fd, rtol=1e-4, atol=1e-4 * scale)


# ---------------------------------------------------------------------------
# Table
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("unit", ["bar", "pa"])
def test_csv_round_trip(tmp_path, unit):
    table = smooth_table(1.0)
    path = tmp_path / f"trace_{unit}.csv"
    table.to_csv(path, unit=unit)
    assert path.read_text().splitlines()[0] == f"crank_angle_deg,pressure_{unit}"
    # Nothing but the target is left in the folder (temp file moved into place).
    assert sorted(os.listdir(tmp_path)) == [path.name]
    back = GasPressureTable.from_csv(path)
    # repr() of a float round-trips exactly; bar adds one divide/multiply by 1e5: 1e-12 rel.
    np.testing.assert_array_equal(back.crank_angle_deg, table.crank_angle_deg)
    np.testing.assert_allclose(back.pressure_pa, table.pressure_pa, rtol=1e-12)
    nodes = table.crank_angle_deg * DEG
    # A spline passes through its nodes: 1e-12 rel.
    np.testing.assert_allclose(back(nodes), table.pressure_pa, rtol=1e-12)


def test_to_csv_overwrites_and_rejects_bad_unit(tmp_path):
    table = smooth_table(10.0)
    path = tmp_path / "t.csv"
    table.to_csv(path)
    table.to_csv(path, unit="pa")
    # Replaced, not appended: header plus 72 rows.
    assert len(path.read_text().splitlines()) == 73
    with pytest.raises(ValueError, match="unit must be 'bar' or 'pa'"):
        table.to_csv(tmp_path / "u.csv", unit="psi")
    assert sorted(os.listdir(tmp_path)) == ["t.csv"]


def test_to_csv_failure_leaves_nothing_half_written(tmp_path, monkeypatch):
    table = smooth_table(10.0)
    path = tmp_path / "t.csv"
    table.to_csv(path, unit="pa")
    before = path.read_bytes()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(gas.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        table.to_csv(path, unit="bar")
    monkeypatch.undo()
    # Old file intact, temp file removed.
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["t.csv"]


def test_interpolation_accuracy_at_mid_nodes():
    table = smooth_table(1.0)
    mid_deg = np.arange(720) + 0.5
    mid = mid_deg * DEG
    # The shape-preserving cubic (PCHIP) is third order where the trace is
    # monotone: error ~ h^3 |f'''| / 24 ~ 1e-2 Pa here, so 1e-6 rel (0.1-0.3
    # Pa) has a wide margin more than 3 rows from an extremum.
    far = (np.abs(mid_deg - 360) > 3) & (mid_deg > 3) & (mid_deg < 717)
    np.testing.assert_allclose(table(mid[far]), smooth_p(mid[far]), rtol=1e-6)
    # Next to an extremum (0 and 360 deg) it flattens its slopes, as it must
    # to stay within the rows, and drops to second order: bounded there by
    # the linear interpolant's error h^2 |f''| / 8 = 0.95 Pa (f'' = 2.5e4
    # Pa/rad^2, h = 1 deg).
    bound = (1 * DEG) ** 2 * 1e5 / 4 / 8
    np.testing.assert_allclose(table(mid[~far]), smooth_p(mid[~far]), rtol=0, atol=bound)
    # Across the wrap (719.5 deg and -0.5 deg): the same values, 1e-12 rel.
    np.testing.assert_allclose(table(-0.5 * DEG), table(719.5 * DEG), rtol=1e-12)


def test_closed_and_shifted_spans_agree():
    open_t = smooth_table(1.0)
    deg = np.arange(721.0)
    closed_t = GasPressureTable(deg, smooth_p(deg * DEG))
    shifted = smooth_table(1.0, start_deg=-360.0)
    th = np.linspace(-CYCLE_RAD, 2 * CYCLE_RAD, 1001)
    # The closing row adds no information: same spline, 1e-12 rel.
    np.testing.assert_allclose(closed_t(th), open_t(th), rtol=1e-12)
    # A table starting at -360 deg describes the same periodic function: both reproduce
    # smooth_p to 1e-6 rel (interpolation error), hence agree to 2e-6.
    np.testing.assert_allclose(shifted(th), open_t(th), rtol=2e-6)


def test_vectorised_shapes(firing):
    table = smooth_table(5.0)
    for model in (table, firing):
        # Scalar in, Python float out.
        assert isinstance(model(1.0), float)
        assert isinstance(model.derivative(1.0), float)
        assert isinstance(model(np.float64(1.0)), float)
        th = np.linspace(0, 5, 12).reshape(3, 4)
        # Array in, same shape out.
        assert model(th).shape == (3, 4)
        assert model.derivative(th).shape == (3, 4)
        # Element-wise equal to the scalar call (1e-15 rel: same arithmetic).
        assert model(th)[1, 2] == pytest.approx(model(float(th[1, 2])), rel=1e-15)
        # Lists are accepted like arrays.
        assert model([0.0, 1.0]).shape == (2,)
        assert isinstance(model, GasModel)


def test_from_model_tabulates_cycle(firing):
    t = GasPressureTable.from_model(smooth_p, n=720)
    assert t.crank_angle_deg.size == 720
    # Nodes are the model's values exactly (1e-15 rel).
    np.testing.assert_allclose(t.pressure_pa, smooth_p(t.crank_angle_deg * DEG), rtol=1e-15)
    tf = GasPressureTable.from_model(firing)
    # Re-tabulating the 0.1 deg Wiebe trace on 0.5 deg keeps the peak within 1 % (shape kept).
    assert tf.peak()[1] == pytest.approx(firing.peak()[1], rel=1e-2)
    with pytest.raises(ValueError, match="n must be an integer >= 8"):
        GasPressureTable.from_model(smooth_p, n=4)


def test_table_is_read_only():
    t = smooth_table(10.0)
    # Frozen: neither the fields nor the arrays can be changed behind the spline's back.
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.pressure_pa = np.ones(72)
    with pytest.raises(ValueError):
        t.pressure_pa[0] = 1.0


def test_pressure_difference(firing):
    th = np.linspace(0, CYCLE_RAD, 13).reshape(13, 1)
    # p_cyl - p_crankcase, element-wise, exact to 1e-12 rel of p_cyl.
    np.testing.assert_allclose(
        pressure_difference(firing, th), firing(th) - 101325.0, rtol=0, atol=1e-12 * 1e7
    )
    assert pressure_difference(firing, th).shape == (13, 1)
    assert isinstance(pressure_difference(firing, 0.3, crankcase_pressure=0.0), float)
    # On the intake stroke p_cyl = intake_pressure = 1e5 Pa, so the difference is 0 (1e-6 Pa).
    assert pressure_difference(firing, 100 * DEG, 1.0e5) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="crankcase_pressure must be finite and >= 0"):
        pressure_difference(firing, 0.0, crankcase_pressure=-1.0)


# ---------------------------------------------------------------------------
# Errors: tables
# ---------------------------------------------------------------------------


def test_span_short_of_cycle_rejected():
    deg = np.arange(0.0, 601.0)
    with pytest.raises(ValueError, match=r"span 0\.0\.\.600\.0 deg .* does not cover one cycle"):
        GasPressureTable(deg, smooth_p(deg * DEG))


def test_span_longer_than_cycle_rejected():
    deg = np.arange(0.0, 801.0)
    with pytest.raises(ValueError, match=r"span 0\.0\.\.800\.0 deg .* exceeds one cycle"):
        GasPressureTable(deg, smooth_p(deg * DEG))


def test_closed_span_end_mismatch_rejected():
    deg = np.arange(721.0)
    p = smooth_p(deg * DEG)
    p[-1] *= 1 + 1e-6
    with pytest.raises(ValueError, match="not periodic"):
        GasPressureTable(deg, p)
    # Within 1e-9 relative it is accepted (rounding of a measured closing row).
    p[-1] = p[0] * (1 + 1e-10)
    GasPressureTable(deg, p)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (
            lambda a, p: a.__setitem__(5, a[4]),
            r"crank_angle_deg must be strictly increasing.*row 5",
        ),
        (
            lambda a, p: a.__setitem__(5, a[3]),
            r"crank_angle_deg must be strictly increasing.*row 5",
        ),
        (lambda a, p: p.__setitem__(3, np.nan), r"pressure_pa must be finite.*row 3"),
        (lambda a, p: a.__setitem__(7, np.inf), r"crank_angle_deg must be finite.*row 7"),
        (lambda a, p: p.__setitem__(2, 0.0), r"pressure_pa must be an absolute pressure in "
         r"\[1000, 5e\+07\] \(0.01-500 bar\).*row 2"),
        (lambda a, p: p.__setitem__(2, -5.0), r"pressure_pa must be an absolute.*row 2"),
        # physically impossible: 5000 bar
        (lambda a, p: p.__setitem__(2, 5e8), r"pressure_pa must be an absolute.*row 2"),
    ],
    ids=["repeated", "decreasing", "nan-p", "inf-angle", "zero-p", "negative-p", "5000-bar"],
)
def test_bad_arrays_rejected(mutate, match):
    a = np.arange(72) * 10.0
    p = smooth_p(a * DEG)
    mutate(a, p)
    with pytest.raises(ValueError, match=match):
        GasPressureTable(a, p)


def test_bad_array_shapes_rejected():
    a = np.arange(72) * 10.0
    with pytest.raises(ValueError, match="same length"):
        GasPressureTable(a, smooth_p(a * DEG)[:-1])
    with pytest.raises(ValueError, match="crank_angle_deg must be 1-D"):
        GasPressureTable(a.reshape(8, 9), smooth_p(a * DEG))
    with pytest.raises(ValueError, match="at least 8 rows, got 5"):
        GasPressureTable(np.arange(5) * 144.0, np.ones(5) * 1e5)
    with pytest.raises(ValueError, match="pressure_pa must be an array of real numbers"):
        GasPressureTable(a, ["x"] * 72)


# ---------------------------------------------------------------------------
# Errors: CSV
# ---------------------------------------------------------------------------


def _bad_csv_cases() -> list[tuple[str, list[str], str]]:
    good = good_csv_lines(12)
    text_cell = list(good)
    text_cell[4] = "120.0,abc"
    empty_cell = list(good)
    empty_cell[6] = "300.0,"
    missing_cell = list(good)
    missing_cell[3] = "60.0"
    blank_inside = list(good)
    blank_inside[5] = ""
    nan_cell = list(good)
    nan_cell[2] = "30.0,nan"
    decreasing = list(good)
    decreasing[8] = "100.0,1.5"
    negative = list(good)
    negative[3] = "60.0,-1.5"
    closed_bad = good + ["720.0,9.0"]
    return [
        (
            "missing-column",
            ["crank_angle_deg"] + [r.split(",")[0] for r in good[1:]],
            r"line 1: missing column",
        ),
        (
            "unknown-pressure-header",
            ["crank_angle_deg,pressure_psi"] + good[1:],
            r"line 1 column 2: unknown header 'pressure_psi'",
        ),
        (
            "unknown-angle-header",
            ["angle,pressure_bar"] + good[1:],
            r"line 1 column 1: unknown header 'angle'",
        ),
        (
            "extra-column",
            ["crank_angle_deg,pressure_bar,temp_k"] + good[1:],
            r"line 1: unknown header \['temp_k'\]",
        ),
        ("text-cell", text_cell, r"line 5 column 2 \(pressure_bar\): 'abc' is not a number"),
        ("empty-cell", empty_cell, r"line 7 column 2 \(pressure_bar\): empty cell"),
        ("missing-cell", missing_cell, r"line 4: expected 2 cells"),
        ("blank-inside", blank_inside, r"line 6: blank line inside the data"),
        ("nan-cell", nan_cell, r"line 3 column 2 \(pressure_bar\): 'nan' is not finite"),
        ("too-few-rows", good[:6], r"only 5 data row\(s\), need at least 8"),
        ("decreasing", decreasing, r"strictly increasing, got 100\.0 at line 9"),
        (
            "negative-pressure",
            negative,
            r"pressure_bar must be an absolute pressure in \[0.01, 500\] .*got -1\.5 at line 4",
        ),
        ("closed-not-periodic", closed_bad, r"not periodic: closed span 0\.0\.\.720\.0 deg"),
        ("short-span", good_csv_lines(12)[:10] + [], r"does not cover one cycle"),
        ("empty-file", [], r"line 1: empty file"),
    ]


@pytest.mark.parametrize(
    ("lines", "match"),
    [c[1:] for c in _bad_csv_cases()],
    ids=[c[0] for c in _bad_csv_cases()],
)
def test_bad_csv_rejected_with_file_line_and_problem(tmp_path, lines, match):
    path = write(tmp_path / "bad.csv", "\n".join(lines) + ("\n" if lines else ""))
    before = sorted(os.listdir(tmp_path))
    table = None
    with pytest.raises(ValueError, match=match) as info:
        table = GasPressureTable.from_csv(path)
    # The message names the file.
    assert str(path) in str(info.value)
    # No object was built and no file was created.
    assert table is None
    assert sorted(os.listdir(tmp_path)) == before


def test_csv_trailing_blank_lines_and_spaces_ignored(tmp_path):
    lines = good_csv_lines(12, unit="pa")
    text = "\n".join(" " + r.replace(",", " , ") for r in lines) + "\n\n\n  \n"
    path = write(tmp_path / "ok.csv", text)
    t = GasPressureTable.from_csv(path)
    # Spaces around cells and blank lines at the end change nothing: 12 rows, values exact.
    assert t.crank_angle_deg.size == 12
    np.testing.assert_allclose(t.pressure_pa, smooth_p(t.crank_angle_deg * DEG), rtol=1e-15)


def test_csv_bar_is_converted_to_pa(tmp_path):
    path = write(tmp_path / "b.csv", "\n".join(good_csv_lines(12, unit="bar")) + "\n")
    t = GasPressureTable.from_csv(path)
    # 1 bar = 1e5 Pa: values back in Pa to 1e-12 rel.
    np.testing.assert_allclose(t.pressure_pa, smooth_p(t.crank_angle_deg * DEG), rtol=1e-12)


# ---------------------------------------------------------------------------
# Errors: Wiebe fields
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rod_length": 0.034}, r"rod_length must be > crank_radius = 0\.034 m, got 0\.034"),
        ({"rod_length": 0.02}, r"rod_length must be > crank_radius"),
        ({"compression_ratio": 1.0}, r"compression_ratio must be > 1, got 1\.0"),
        ({"compression_ratio": 0.5}, r"compression_ratio must be > 1, got 0\.5"),
        ({"heat_release": -1.0}, r"heat_release must be >= 0 J, got -1\.0"),
        ({"bore": 0.0}, r"bore must be > 0 m"),
        ({"bore": float("nan")}, r"bore must be finite"),
        ({"bore": "wide"}, r"bore must be a finite real number"),
        ({"crank_radius": -0.01}, r"crank_radius must be > 0 m"),
        ({"intake_pressure": 0.0}, r"intake_pressure must be > 0 Pa"),
        ({"exhaust_pressure": -1e5}, r"exhaust_pressure must be > 0 Pa"),
        ({"polytropic_exponent": 1.0}, r"polytropic_exponent must be in \(1, 2\)"),
        ({"combustion_duration_deg": 0.0}, r"combustion_duration_deg must be in \(0, 180\)"),
        ({"combustion_duration_deg": 180.0}, r"combustion_duration_deg must be in \(0, 180\)"),
        ({"wiebe_a": 0.0}, r"wiebe_a must be > 0"),
        ({"wiebe_m": -0.1}, r"wiebe_m must be >= 0"),
        ({"ivc_deg": 360.0}, r"ivc_deg must be in .* = \[35, 360\) deg, got 360\.0"),
        ({"evo_deg": 700.0}, r"evo_deg must be in .* = \(360, 655\] deg, got 700\.0"),
        (
            {"start_of_combustion_deg": 150.0},
            r"start_of_combustion_deg must be in .* = \(-180, 130\] deg",
        ),
        ({"firing": "yes"}, r"firing must be a bool"),
        ({"n_grid": 100}, r"n_grid must be an integer >= 720"),
    ],
)
def test_bad_wiebe_fields_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        WiebeDieselPressure(**kw)


def test_wiebe_is_frozen_and_replaceable(firing):
    with pytest.raises(dataclasses.FrozenInstanceError):
        firing.heat_release = 0.0
    # dataclasses.replace re-validates and rebuilds the trace.
    with pytest.raises(ValueError, match="heat_release must be >= 0"):
        dataclasses.replace(firing, heat_release=-5.0)
    lower = dataclasses.replace(firing, heat_release=300.0)
    # Less heat, lower peak (strictly, by more than 1 %).
    assert lower.peak()[1] < 0.99 * firing.peak()[1]
    # Equal parameters, equal models (fields compared, not the cached trace).
    assert WiebeDieselPressure() == firing


# ---------------------------------------------------------------------------
# scalar fast path against scipy
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["firing", "motored", "table", "closed", "shifted", "uneven"])
def test_scalar_path_matches_array_path(which, request):
    # A scalar is evaluated in plain Python from the spline's own breakpoints and
    # coefficients (same wrap, interval and sum of powers as scipy), an array by scipy:
    # they agree to 1e-13 relative (in fact exactly), also at nodes, negative angles,
    # far cycles and 1 ulp either side of a node (a different interval).
    if which in ("firing", "motored"):
        model = request.getfixturevalue(which)
        table = model.table
    else:
        if which == "table":
            deg = np.arange(720.0)
        elif which == "closed":
            deg = np.arange(721.0)
        elif which == "shifted":
            deg = np.arange(-360.0, 360.0, 2.0)
        else:
            rng0 = np.random.default_rng(5)
            deg = 13.3 + np.sort(rng0.uniform(0.0, 719.0, 300))
            deg[0] = 13.3
        model = table = GasPressureTable(deg, smooth_p(deg * DEG))
    rng = np.random.default_rng(20240612)
    nodes = table.crank_angle_deg * DEG
    th = np.concatenate(
        [
            rng.uniform(-3 * CYCLE_RAD, 5 * CYCLE_RAD, 3000),
            rng.uniform(-1e4, 1e4, 300),
            rng.choice(nodes, 300) + CYCLE_RAD * rng.integers(-3, 4, 300),
            nodes,
            np.nextafter(nodes, np.inf),
            np.nextafter(nodes, -np.inf),
            [0.0, -0.0, CYCLE_RAD, -CYCLE_RAD, 2 * math.pi, 1e-300, -1e-300, 1e6, -1e6],
        ]
    )
    for f in (model, model.derivative):
        arr = f(th)
        scalar = np.array([f(float(t)) for t in th])
        # Slopes are ~0 on the flat strokes: 1e-13 of the largest slope there.
        atol = 0.0 if f is model else 1e-13 * np.max(np.abs(arr))
        np.testing.assert_allclose(scalar, arr, rtol=1e-13, atol=atol)


def test_scalar_path_input_types(firing):
    table = smooth_table(2.0)
    for model in (table, firing):
        for f in (model, model.derivative):
            want = f(np.array([2.5]))[0]
            for theta in (2.5, np.float64(2.5), np.array(2.5), np.longdouble(2.5)):
                got = f(theta)
                assert type(got) is float
                assert got == want  # the same float64 angle: the same number
            assert f(3) == f(3.0) and f(np.int64(-7)) == f(-7.0) and type(f(3)) is float
            # Non-finite angles go through scipy and give NaN as before.
            with np.errstate(invalid="ignore"):
                for bad in (math.nan, math.inf, -math.inf):
                    assert math.isnan(f(bad))


def test_equal_wiebe_models_share_one_table_built_like_a_fresh_one():
    # the closed-cycle integration is cached per set of field values: equal
    # models share the (frozen, read-only) table, a changed field builds
    # its own, and the shared table is bit-identical to a fresh build
    a = WiebeDieselPressure(heat_release=480.0)
    b = WiebeDieselPressure(heat_release=480.0)
    c = WiebeDieselPressure(heat_release=481.0)
    assert a.table is b.table and a.table is not c.table
    fresh = a._build_table()
    assert np.array_equal(a.table.pressure_pa, fresh.pressure_pa)
    assert np.array_equal(a.table.crank_angle_deg, fresh.crank_angle_deg)
    assert not a.table.pressure_pa.flags.writeable


# --- shape preservation (issue 13) ------------------------------------------


def _within_adjacent_rows(table: GasPressureTable, per_interval: int = 50) -> float:
    """Largest excursion (Pa) of the interpolant outside its two end rows, dense check."""
    a = np.append(table.crank_angle_deg, table.crank_angle_deg[0] + 720.0)
    p = np.append(table.pressure_pa, table.pressure_pa[0])
    if table._closed:
        a, p = a[:-1], p[:-1]
    u = np.linspace(0.0, 1.0, per_interval + 1)
    worst = 0.0
    for i in range(a.size - 1):
        x = np.deg2rad(a[i] + u * (a[i + 1] - a[i]))
        v = np.asarray(table(x))
        lo, hi = min(p[i], p[i + 1]), max(p[i], p[i + 1])
        worst = max(worst, float(np.max(lo - v)), float(np.max(v - hi)))
    return worst


def test_step_table_no_overshoot():
    # The reproducer: a 1 -> 150 bar step, valid at every row, that
    # the C2 periodic spline took to -14 bar between rows.
    deg = np.arange(0.0, 720.0, 10.0)
    p = np.where((deg >= 350) & (deg < 400), 150e5, 1e5)
    table = GasPressureTable(deg, p)
    # Within the rows' values up to rounding: 1e-9 of the 150 bar scale.
    assert _within_adjacent_rows(table) <= 1e-9 * 150e5
    dense = np.asarray(table(np.linspace(0, 4 * np.pi, 20001)))
    assert dense.min() >= 1e5 * (1 - 1e-12) and dense.max() <= 150e5 * (1 + 1e-12)


def test_random_tables_stay_within_adjacent_rows():
    rng = np.random.default_rng(13)
    for _ in range(20):
        n = int(rng.integers(8, 80))
        deg = np.sort(rng.uniform(0, 720, n))
        deg = np.unique(np.round(deg, 6))
        if deg.size < 8 or 720 - deg[-1] + deg[0] > 1.5 * np.diff(deg).max():
            continue
        p = 10 ** rng.uniform(4, 7, deg.size)  # 0.1-100 bar, jumping
        table = GasPressureTable(deg, p)
        # rounding only: 1e-9 of the largest row
        assert _within_adjacent_rows(table) <= 1e-9 * p.max()


def test_derivative_matches_finite_differences():
    table = WiebeDieselPressure().table
    theta = np.linspace(0.01, 4 * np.pi - 0.01, 997)
    h = 1e-6  # rad; central difference error ~ h^2 p''' / 6, rounding ~ eps p / h
    fd = (np.asarray(table(theta + h)) - np.asarray(table(theta - h))) / (2 * h)
    scale = float(np.max(np.abs(table.derivative(theta))))
    # 1e-6 of the largest slope covers both errors (p ~ 7e6 Pa: rounding ~ 1e-3 Pa/rad)
    np.testing.assert_allclose(table.derivative(theta), fd, rtol=0, atol=1e-6 * scale)
    # the derivative is continuous at the rows (C1): left and right limits at
    # every 37th row agree to 1e-7 of the largest slope
    rows = np.deg2rad(table.crank_angle_deg[1::37])
    e = 1e-10
    np.testing.assert_allclose(table.derivative(rows - e), table.derivative(rows + e),
                               rtol=0, atol=1e-7 * scale)
