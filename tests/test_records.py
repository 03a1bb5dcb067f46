"""Tests of crank_slider.records: the bench CSV layout, its checks and round trips."""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import warnings

import numpy as np
import pytest

from crank_slider import records
from crank_slider._numba_cache import KernelCompileNotice
from crank_slider.records import COLUMNS, BenchRecord, RecordError, TruthRecord, write_bench_pair

DEG = math.pi / 180.0


def synthetic(n: int = 800, seed: int = 1, span_deg: float = 740.0, all_channels=True):
    """A plausible record: 1232 rpm over ``span_deg``, a smooth pressure pulse, noisy."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 0.1, n) + rng.uniform(0, 1e-6, n)  # uneven steps
    y1 = np.linspace(0.0, span_deg * DEG, n)
    p = 1e5 + 60e5 * np.exp(-(((y1 % (4 * math.pi)) - 2 * math.pi) / 0.3) ** 2) \
        + rng.normal(0, 1e3, n) ** 2
    kw = {}
    if all_channels:
        kw = dict(y2=y1 - 1e-4 * rng.standard_normal(n), y3=1e-5 * rng.standard_normal(n),
                  t_load=30.0 + rng.standard_normal(n))
    return BenchRecord(t, y1, p, **kw, source="synthetic")


def lines_of(n: int = 800, header: str = "t [s],y1 [rad],p_cyl [bar],T_load [N m]"):
    """Text lines of a good file (1232 rpm over 740 deg) to spoil one line at a time."""
    t = np.linspace(0.0, 0.1, n)
    y1 = np.linspace(0.0, 740 * DEG, n)
    out = [header]
    for a, b in zip(t, y1, strict=True):
        out.append(f"{float(a)!r},{float(b)!r},1.5,30.0")
    return out


def write(tmp_path, lines, name="bench.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------- round trips
def test_bench_round_trip_exact(tmp_path):
    rec = synthetic()
    path = tmp_path / "b.csv"
    rec.to_csv(path)
    back = BenchRecord.from_csv(path)
    # written in s, rad and N m (the SI units): repr floats round-trip exactly
    for k in ("t", "y1", "y2", "y3", "t_load"):
        assert np.array_equal(getattr(back, k), getattr(rec, k)), k
    # p_cyl is written in bar: the printed decimal is exactly p / 1e5 (repr),
    # and the Pa -> bar -> Pa trip costs at most 1 ulp each way (rel 2.3e-16)
    cells = [ln.split(",")[4] for ln in path.read_text().splitlines()[1:]]
    assert [float(c) for c in cells] == list(rec.p_cyl / 1e5)
    np.testing.assert_allclose(back.p_cyl, rec.p_cyl, rtol=4.5e-16, atol=0)
    assert back.source == str(path)
    assert len(back) == len(rec) == 800


def test_bench_header_first_line_with_units(tmp_path):
    rec = synthetic()
    rec.to_csv(tmp_path / "b.csv")
    text = (tmp_path / "b.csv").read_text(encoding="utf-8").splitlines()
    assert text[0] == "t [s],y1 [rad],y2 [rad],y3 [rad],p_cyl [bar],T_load [N m]"
    assert len(text) == 801  # header + rows, no other metadata lines
    rec2 = synthetic(all_channels=False)
    rec2.to_csv(tmp_path / "c.csv")
    assert (tmp_path / "c.csv").read_text().splitlines()[0] == "t [s],y1 [rad],p_cyl [bar]"
    assert not rec2.has("y2") and not rec2.has("y3") and not rec2.has("t_load")
    assert rec.has("y2") and rec.has("t_load") and rec.has("T_load")
    with pytest.raises(KeyError):
        rec.has("y4")


def test_truth_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    n = 50
    t = np.cumsum(rng.uniform(1e-5, 2e-5, n))
    cols = [rng.standard_normal(n) for _ in range(5)]
    tr = TruthRecord(t, *cols[:4], p_cyl=rng.uniform(1e5, 60e5, n), t_load=cols[4],
                     q=rng.standard_normal((n, 3)) * 1e-4,
                     extra={"T_fa": rng.standard_normal(n), "y1_dot": rng.standard_normal(n)})
    tr.to_csv(tmp_path / "truth.csv")
    head = (tmp_path / "truth.csv").read_text().splitlines()[0]
    assert head == ("t [s],theta [rad],theta_dot [rad/s],theta_ddot [rad/s^2],T_f [N m],"
                    "p_cyl [bar],T_load [N m],q1 [rad],q2 [rad],q3 [rad],T_fa [N m],"
                    "y1_dot [rad/s]")
    back = TruthRecord.from_csv(tmp_path / "truth.csv")
    for k in ("t", "theta", "theta_dot", "theta_ddot", "T_f", "t_load", "q"):
        assert np.array_equal(getattr(back, k), getattr(tr, k)), k
    np.testing.assert_allclose(back.p_cyl, tr.p_cyl, rtol=4.5e-16, atol=0)  # 1 ulp each way
    assert set(back.extra) == {"T_fa", "y1_dot"}
    assert np.array_equal(back.extra["T_fa"], tr.extra["T_fa"])
    assert list(tr.to_pandas().columns)[:3] == ["theta", "theta_dot", "theta_ddot"]
    assert "T_fa" in tr.with_extra(T_fa=np.zeros(n)).extra


def test_units_converted_to_si(tmp_path):
    # 10 ms steps are not plausible for 720 deg ... use 0.1 ms, in ms; y1 in deg, p in kPa
    n = 400
    t_ms = np.arange(n) * 0.25  # ms
    y1_deg = np.arange(n) * 2.0  # deg: 798 deg at 1333 rpm
    lines = ["t [ms],y1 [deg],p_cyl [kPa],y3 [urad]"]
    lines += [f"{float(a)!r},{float(b)!r},150.0,3.0" for a, b in zip(t_ms, y1_deg, strict=True)]
    rec = BenchRecord.from_csv(write(tmp_path, lines))
    # conversions against the closed forms (1 ms = 1e-3 s, 1 deg = pi/180 rad,
    # 1 kPa = 1e3 Pa, 1 urad = 1e-6 rad), to the last bit of one multiplication
    np.testing.assert_allclose(rec.t, t_ms * 1e-3, rtol=2.3e-16, atol=0)
    np.testing.assert_allclose(rec.y1, y1_deg * math.pi / 180, rtol=2.3e-16, atol=0)
    assert np.all(rec.p_cyl == 150e3)
    np.testing.assert_allclose(rec.y3, 3e-6, rtol=2.3e-16)
    assert rec.mean_speed == pytest.approx(798 * DEG / (399 * 0.25e-3), rel=1e-12)


def test_to_pandas_plain_names():
    rec = synthetic()
    df = rec.to_pandas()
    assert df.index.name == "t" and list(df.columns) == ["y1", "y2", "y3", "p_cyl", "T_load"]
    assert np.array_equal(df.index.to_numpy(), rec.t)
    assert np.array_equal(df["p_cyl"].to_numpy(), rec.p_cyl)  # Pa, SI


def test_record_is_frozen_and_read_only():
    rec = synthetic()
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.t = np.zeros(3)
    with pytest.raises(ValueError):
        rec.y1[0] = 1.0


# ------------------------------------------------------------------ bad files
def spoil(line_no: int, new: str | None):
    def f(lines):
        if new is None:
            del lines[line_no - 1]
        else:
            lines[line_no - 1] = new
        return lines
    return f


def setcell(line_no: int, col: int, text: str):
    """Replace cell ``col`` (1-based) of line ``line_no`` of the good file."""
    def f(lines):
        cells = lines[line_no - 1].split(",")
        cells[col - 1] = text
        lines[line_no - 1] = ",".join(cells)
        return lines
    return f


BAD_FILES = {
    # case: (edit of the good lines, substrings the message must contain)
    "missing unit": (spoil(1, "t [s],y1,p_cyl [bar],T_load [N m]"),
                     ["line 1, column 'y1'", "missing unit", "rad, deg"]),
    "unknown unit": (spoil(1, "t [s],y1 [m],p_cyl [bar],T_load [N m]"),
                     ["line 1, column 'y1 [m]'", "unknown unit 'm'", "rad, deg"]),
    "unknown pressure unit": (spoil(1, "t [s],y1 [rad],p_cyl [psi],T_load [N m]"),
                              ["column 'p_cyl [psi]'", "bar, Pa, kPa, MPa"]),
    "misspelt required column": (spoil(1, "t [s],y1 [rad],p [bar],T_load [N m]"),
                                ["line 1, column 'p [bar]'", "unknown column name 'p'"]),
    "duplicate column": (spoil(1, "t [s],y1 [rad],y1 [deg],T_load [N m]"),
                         ["line 1, column 'y1 [deg]'", "duplicate column 'y1'"]),
    "unknown column": (spoil(1, "t [s],y1 [rad],p_cyl [bar],Y2 [rad]"),
                       ["line 1, column 'Y2 [rad]'", "unknown column name 'Y2'",
                        "did you mean 'y2'"]),
    "text cell": (setcell(5, 3, "abc"),
                  ["line 5, column 'p_cyl [bar]'", "not a number: 'abc'"]),
    "empty cell": (setcell(6, 2, ""),
                   ["line 6, column 'y1 [rad]'", "empty cell"]),
    "short row": (lambda ls: spoil(7, ls[6].rsplit(",", 1)[0])(ls),
                  ["line 7, column 'T_load [N m]'", "missing cell"]),
    "long row": (setcell(7, 4, "3,4"), ["line 7, column 5", "extra cell '4'"]),
    "blank line": (spoil(8, ""), ["line 8", "empty line inside the data"]),
    "nan": (setcell(9, 1, "nan"), ["line 9, column 't [s]'", "'nan' is not finite"]),
    "inf": (setcell(9, 3, "inf"),
            ["line 9, column 'p_cyl [bar]'", "'inf' is not finite"]),
    "time goes back": (setcell(11, 1, "1e-9"),
                       ["line 11, column 't [s]'", "time goes back", "increase strictly"]),
    "gauge pressure": (setcell(12, 3, "-0.5"),
                       ["line 12, column 'p_cyl [bar]'", "-0.5 bar", "0 < p_cyl < 500 bar"]),
    "pressure too high": (setcell(12, 3, "612"),
                          ["line 12, column 'p_cyl [bar]'", "612 bar", "< 500 bar"]),
    "load too high": (setcell(12, 4, "-2e4"),
                      ["line 12, column 'T_load [N m]'", "|T_load| < 10000 N m"]),
    "wrapped angle": (setcell(400, 2, "0.0"),
                      ["line 400, column 'y1 [rad]'", "cumulative"]),
    "semicolons": (lambda lines: [ln.replace(",", ";") for ln in lines],
                   ["line 1", "separated by commas"]),
    "header only": (lambda lines: lines[:1], ["line 2", "no data rows"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file(tmp_path, case):
    edit, parts = BAD_FILES[case]
    path = write(tmp_path, edit(lines_of()))
    with pytest.raises(RecordError) as exc:
        BenchRecord.from_csv(path)
    msg = str(exc.value)
    assert "\n" not in msg  # one line
    assert msg.startswith(f"{path}: line "), msg
    for p in parts:
        assert p in msg, (p, msg)


def test_missing_required_column(tmp_path):
    lines = [ln.rsplit(",", 2)[0] + "," + ln.rsplit(",", 1)[1] for ln in lines_of()]
    assert lines[0] == "t [s],y1 [rad],T_load [N m]"
    with pytest.raises(RecordError, match=r"line 1, column 'p_cyl': missing required column "
                       r"'p_cyl \[bar\]' \(a bench file needs t, y1, p_cyl\)"):
        BenchRecord.from_csv(write(tmp_path, lines))


def test_repeated_time(tmp_path):
    lines = lines_of()
    lines[9] = lines[8].split(",")[0] + ",0.2,1.5,30.0"
    with pytest.raises(RecordError, match=r"line 10, column 't \[s\]': repeated time"):
        BenchRecord.from_csv(write(tmp_path, lines))


def test_shorter_than_one_cycle(tmp_path):
    lines = lines_of()[:700]  # rows 0..698 of 799 steps over 740 deg: 646.458 deg
    with pytest.raises(RecordError, match=r"line 700, column 'y1 \[rad\]': the record spans "
                       r"646\.458 deg .*at least 720 deg"):
        BenchRecord.from_csv(write(tmp_path, lines))


def test_speed_out_of_range(tmp_path):
    lines = ["t [s],y1 [deg],p_cyl [bar]"] + [f"{i * 1.0!r},{i * 1.0!r},1.5"
                                              for i in range(800)]  # 0.17 rpm
    with pytest.raises(RecordError, match=r"line 801, column 'y1 \[deg\]': mean speed 0\.166667 "
                       r"rpm outside the plausible 50 \.\. 10000 rpm"):
        BenchRecord.from_csv(write(tmp_path, lines))


def test_empty_file(tmp_path):
    for text in ("", "\n\n  \n"):
        path = tmp_path / "e.csv"
        path.write_text(text)
        with pytest.raises(RecordError, match=r"e\.csv: line 1: empty file"):
            BenchRecord.from_csv(path)


def test_non_utf8_bytes(tmp_path):
    lines = lines_of()
    path = tmp_path / "latin1.csv"
    raw = ("\n".join(lines[:3]) + "\n").encode() + b"0.0003,0.03,1\xe9,30.0\n" + (
        "\n".join(lines[4:]) + "\n").encode()
    path.write_bytes(raw)
    with pytest.raises(RecordError, match=r"line 4, column 'p_cyl \[bar\]': byte 0xe9 is not "
                       r"UTF-8"):
        BenchRecord.from_csv(path)
    path.write_bytes(b"t [s],y1 [\xb0]\n")  # a Latin-1 degree sign in the header
    with pytest.raises(RecordError, match=r"line 1, column 2: byte 0xb0 is not UTF-8"):
        BenchRecord.from_csv(path)


def test_windows_line_endings(tmp_path):
    path = tmp_path / "crlf.csv"
    path.write_bytes(("\r\n".join(lines_of()) + "\r\n").encode())
    rec = BenchRecord.from_csv(path)
    assert len(rec) == 800 and rec.t_load[-1] == 30.0


def test_truth_needs_all_three_modal_coordinates(tmp_path):
    path = tmp_path / "truth.csv"
    path.write_text("t [s],theta [rad],theta_dot [rad/s],theta_ddot [rad/s^2],T_f [N m],"
                    "p_cyl [bar],T_load [N m],q1 [rad],q2 [rad]\n"
                    "0.0,0.0,150.0,0.0,-5.0,1.0,30.0,0.0,0.0\n"
                    "1e-4,0.015,150.0,0.0,-5.0,1.0,30.0,0.0,0.0\n")
    with pytest.raises(RecordError, match=r"line 1, column 'q3': missing \(q1, q2, q3 come "
                       r"together"):
        TruthRecord.from_csv(path)


def test_bom_accepted(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("\n".join(lines_of()) + "\n").encode())
    assert len(BenchRecord.from_csv(path)) == 800


def test_unknown_column_ignored_on_request(tmp_path):
    lines = [ln + (",x" if i else ",p_intake [bar]") for i, ln in enumerate(lines_of())]
    path = write(tmp_path, lines)
    with pytest.raises(RecordError, match="unknown column name 'p_intake'"):
        BenchRecord.from_csv(path)
    with pytest.warns(UserWarning, match=r"column 'p_intake \[bar\]': unknown column ignored"):
        rec = BenchRecord.from_csv(path, ignore_unknown=True)
    assert len(rec) == 800 and rec.has("t_load")


def test_file_not_found(tmp_path):
    with pytest.raises(RecordError, match="cannot read the file"):
        BenchRecord.from_csv(tmp_path / "nope.csv")


def test_checks_in_code_name_row_and_column():
    rec = synthetic()
    with pytest.raises(RecordError, match=r"row 3, column 'p_cyl \[Pa\]': 0 Pa"):
        BenchRecord(rec.t, rec.y1, np.r_[rec.p_cyl[:3], 0.0, rec.p_cyl[4:]])
    with pytest.raises(RecordError, match=r"column 'y2 \[rad\]': 5 values, but t has 800"):
        BenchRecord(rec.t, rec.y1, rec.p_cyl, y2=np.zeros(5))
    with pytest.raises(RecordError, match=r"row 2, column 'y3 \[rad\]'.*not finite"):
        BenchRecord(rec.t, rec.y1, rec.p_cyl, y3=np.r_[0, 0, np.nan, np.zeros(797)])
    with pytest.raises(RecordError, match=r"twist 0\.2 rad outside the plausible \|y3\| < 0\.1"):
        BenchRecord(rec.t, rec.y1, rec.p_cyl, y3=np.full(800, 0.2))


# ------------------------------------------------------------ nothing half-written
def test_to_csv_failure_leaves_old_file(tmp_path, monkeypatch):
    path = tmp_path / "b.csv"
    path.write_text("old content\n")

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(records.os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        synthetic().to_csv(path)
    assert path.read_text() == "old content\n"
    assert sorted(os.listdir(tmp_path)) == ["b.csv"]  # no temporary file left


def _truth_for(rec):
    n = len(rec)
    z = np.zeros(n)
    return TruthRecord(rec.t, rec.y1, z + 150, z, z - 5, rec.p_cyl, z + 30)


def test_write_bench_pair(tmp_path):
    rec = synthetic()
    truth = _truth_for(rec)
    out = write_bench_pair(tmp_path / "run", rec, truth,
                           settings={"rpm": 1432.0, "acquisition": {"clock_hz": None,
                                                                    "lines": 3600},
                                     "seed": np.int64(4)})
    assert [p.name for p in out] == ["bench.csv", "truth.csv", "settings.toml"]
    back = BenchRecord.from_csv(out[0])
    assert np.array_equal(back.t, rec.t)
    assert np.array_equal(TruthRecord.from_csv(out[1]).theta_dot, truth.theta_dot)
    with open(out[2], "rb") as fh:
        st = tomllib.load(fh)
    assert st == {"rpm": 1432.0, "acquisition": {"lines": 3600}, "seed": 4}  # None left out


def test_write_bench_pair_refuses_other_rows(tmp_path):
    rec = synthetic()
    other = synthetic(seed=2)
    with pytest.raises(RecordError, match="not the bench record's"):
        write_bench_pair(tmp_path / "x", rec, _truth_for(other), settings={})
    assert not (tmp_path / "x").exists() or not os.listdir(tmp_path / "x")


def test_write_bench_pair_failure_mid_rename(tmp_path, monkeypatch):
    rec = synthetic()
    real = os.replace
    calls = []

    def flaky(a, b):
        calls.append(b)
        if len(calls) == 2:
            raise OSError("rename failed")
        real(a, b)

    monkeypatch.setattr(records.os, "replace", flaky)
    with pytest.raises(OSError, match="rename failed"):
        write_bench_pair(tmp_path, rec, _truth_for(rec), settings={})
    assert os.listdir(tmp_path) == []  # neither the renamed bench.csv nor temporaries


def test_columns_layout():
    # the layout's contract, as the observer side reads it
    assert [k for k, c in COLUMNS.items() if c.required] == ["t", "y1", "p_cyl"]
    si, units, required = COLUMNS["p_cyl"]
    assert si == "Pa" and units["bar"] == 1e5 and units["kPa"] == 1e3 and required
    assert COLUMNS["y1"].units["deg"] == math.pi / 180
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # numba's one-time word that it compiles (if this is the process's first
        # compilation) is about the machine, not the record
        warnings.simplefilter("ignore", KernelCompileNotice)
        synthetic()  # a good record warns about nothing
