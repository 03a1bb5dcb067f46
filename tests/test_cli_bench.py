"""``crank-slider bench-data`` and ``crank-slider estimate`` (issue 10), end to end.

The quick runs use the rigid plant (its records have the same layout; the
estimate's accuracy on the elastic plant is tested in test_estimate.py and,
through the command line, by the slow test at the end).
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

EXE = shutil.which("crank-slider") or str(Path(sys.executable).parent / "crank-slider")
ENGINE = str(Path(__file__).resolve().parent.parent / "urdf" / "engine.toml")


def run(*args, cwd=None, timeout=900):
    return subprocess.run([EXE, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def in_process(*args):
    from observer import cli

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = cli.main(list(args))
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def rigid_bench(tmp_path_factory):
    # two cycles of the rigid plant at 1432 rpm, realistic bench, 1 deg rows
    folder = tmp_path_factory.mktemp("bench") / "bd"
    r = run("bench-data", "--rigid", "--cycles", "2", "--quiet", "--out", str(folder))
    assert r.returncode == 0, r.stderr
    return folder


def test_help_lists_the_new_subcommands():
    r = run("--help")
    assert "bench-data" in r.stdout and "estimate" in r.stdout and "bench-table" in r.stdout
    for sub in ("bench-data", "estimate", "bench-table"):
        r = run(sub, "--help")
        assert r.returncode == 0 and "usage" in r.stdout


def test_bench_data_files(rigid_bench):
    bench = (rigid_bench / "bench.csv").read_text().splitlines()
    assert bench[0] == "t [s],y1 [rad],y2 [rad],y3 [rad],p_cyl [bar],T_load [N m]"
    truth = (rigid_bench / "truth.csv").read_text().splitlines()[0]
    for col in ("theta [rad]", "theta_dot [rad/s]", "theta_ddot [rad/s^2]", "T_f [N m]",
                "p_cyl [bar]", "T_load [N m]", "t_edge [s]"):
        assert col in truth
    st = tomllib.loads((rigid_bench / "settings.toml").read_text())
    assert st["settings"]["acquisition"]["clock_hz"] == 80e6
    assert st["settings"]["run"]["cycles"] == 2 and "engine" in st
    # 1 deg rows from gas-exchange TDC over 2 cycles, both ends, plus one
    # row past the last cycle's end (acquisition's documented layout)
    assert len(bench) - 1 == 2 * 720 + 2


def test_estimate_end_to_end_rigid(rigid_bench, tmp_path):
    out = tmp_path / "est"
    r = run("estimate", str(rigid_bench / "bench.csv"), "--params", ENGINE, "--truth",
            str(rigid_bench / "truth.csv"), "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert {p.name for p in out.iterdir()} >= {"friction.csv", "cycles.csv", "settings.toml",
                                               "report.html", "friction.png",
                                               "comparison.toml"}
    head = (out / "friction.csv").read_text().splitlines()[0]
    assert head == "t [s],theta [rad],theta_dot [rad/s],T_fe [N m]"
    cyc = (out / "cycles.csv").read_text().splitlines()
    assert cyc[0] == "cycle,T_f_mean [N m],fmep [bar]" and len(cyc) == 3
    fmep = [float(line.split(",")[2]) for line in cyc[1:]]
    cmp_ = tomllib.loads((out / "comparison.toml").read_text())
    # FMEP of each cycle within 5 % of the truth's (T_fa over the same cycle)
    assert np.allclose(fmep, cmp_["fmep_T_fa"], rtol=0.05)
    # the rigid plant has no elastic motion: the realistic bench's noise is
    # what is left (measured 0.30 at 1375 rpm mean); the 0.45 bound
    assert cmp_["eps_fe"] <= 0.45
    st = tomllib.loads((out / "settings.toml").read_text())
    assert st["settings"]["method"] == "kalman"
    assert "meas_noise_estimated" in st["status"]["diagnostics"]
    assert "<table>" in (out / "report.html").read_text()


def test_estimate_ignores_the_engine_files_friction(rigid_bench, tmp_path):
    # the same record with the engine file's [friction] changed: the same T_fe
    text = Path(ENGINE).read_text()
    other = tmp_path / "engine_other_friction.toml"
    assert "[friction]" in text
    other.write_text(text.replace("[friction]", "[friction]\nscale = 2.5", 1)
                     if "scale" not in text.split("[friction]", 1)[1]
                     else re.sub(r"(?m)^scale\s*=.*$", "scale = 2.5", text))
    outs = []
    for i, eng in enumerate((ENGINE, str(other))):
        o = tmp_path / f"e{i}"
        code, _, err = in_process("estimate", str(rigid_bench / "bench.csv"), "--params", eng,
                                  "--quiet", "--out", str(o))
        assert code == 0, err
        outs.append((o / "friction.csv").read_text())
    assert outs[0] == outs[1]


def _bad_files(src: Path, folder: Path) -> dict[str, tuple[Path, str]]:
    lines = src.read_text().splitlines()
    head, rows = lines[0], lines[1:]
    cases = {
        "missing unit": (head.replace("y1 [rad]", "y1"), rows, r"line 1.*y1"),
        "unknown unit": (head.replace("y1 [rad]", "y1 [furlong]"), rows, r"line 1.*furlong"),
        "missing column": (",".join(c for c in head.split(",") if not c.startswith("p_cyl")),
                           [",".join(r.split(",")[:4] + r.split(",")[5:]) for r in rows],
                           r"p_cyl"),
        "text": (head, rows[:10] + [rows[10].replace(rows[10].split(",")[1], "abc", 1)]
                 + rows[11:], r"line 12.*y1"),
        "hole": (head, rows[:20] + [",".join(rows[20].split(",")[:2] + [""]
                                             + rows[20].split(",")[3:])] + rows[21:],
                 r"line 22.*y2"),
        "time not increasing": (head, rows[:30] + [rows[28]] + rows[31:], r"line 32.*t \[s\]"),
        "shorter than a cycle": (head, rows[:300], r"720 deg|one engine cycle"),
    }
    out = {}
    for name, (h, r, needle) in cases.items():
        p = folder / (name.replace(" ", "_") + ".csv")
        p.write_text("\n".join([h, *r]) + "\n")
        out[name] = (p, needle)
    return out


def test_bad_record_files_one_line_exit_2_no_output(rigid_bench, tmp_path):
    for name, (path, needle) in _bad_files(rigid_bench / "bench.csv", tmp_path).items():
        o = tmp_path / f"out_{path.stem}"
        code, _, err = in_process("estimate", str(path), "--params", ENGINE, "--quiet",
                                  "--out", str(o))
        assert code == 2, (name, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1, (name, err)
        assert re.search(needle, lines[0]), (name, lines[0])
        assert not o.exists(), name
        assert not any(p.name.startswith(".") for p in tmp_path.iterdir()
                       if p.name.startswith(f".out_{path.stem}")), name


def test_method_needs_and_bad_options(rigid_bench, tmp_path):
    # a one-encoder record: kalman refuses (exit 2, names the columns); raw runs
    lines = (rigid_bench / "bench.csv").read_text().splitlines()
    cols = lines[0].split(",")
    keep = [i for i, c in enumerate(cols) if c.split()[0] in ("t", "y1", "p_cyl")]
    one = tmp_path / "one.csv"
    one.write_text("\n".join(",".join(r.split(",")[i] for i in keep) for r in lines) + "\n")
    code, _, err = in_process("estimate", str(one), "--params", ENGINE, "--out",
                              str(tmp_path / "o1"))
    assert code == 2 and "needs y1, y2, y3" in err and not (tmp_path / "o1").exists()
    code, _, err = in_process("estimate", str(one), "--params", ENGINE, "--method", "raw",
                              "--out", str(tmp_path / "o2"))
    assert code == 2 and "no T_load column" in err
    code, out, err = in_process("estimate", str(one), "--params", ENGINE, "--method", "raw",
                                "--load", "31", "--quiet", "--out", str(tmp_path / "o3"))
    assert code == 0, err
    code, _, err = in_process("estimate", str(one), "--params", ENGINE, "--nominal-factor",
                              "5", "--out", str(tmp_path / "o4"))
    assert code == 2 and "--nominal-factor must be in [0.5, 1.5]" in err
    code, _, err = in_process("bench-data", "--row-deg", "0.33", "--out", str(tmp_path / "o5"))
    assert code == 2 and "row_deg" in err and not (tmp_path / "o5").exists()
    code, _, err = in_process("bench-data", "--channels", "y9", "--out", str(tmp_path / "o6"))
    assert code == 2 and "--channels" in err
    code, _, err = in_process("bench-table", "--row-deg", "2", "--out", str(tmp_path / "o7"))
    assert code == 2 and "--row-deg" in err and not (tmp_path / "o7").exists()


@pytest.mark.slow
def test_end_to_end_elastic_through_the_installed_command(tmp_path):
    # issue 10: bench-data (elastic plant, case 2's speed and load, realistic
    # bench at 1 deg), estimate with the paper's 20 %-low nominal, then the
    # error against truth.csv: eps_fe <= 0.45
    bd = tmp_path / "bd"
    r = run("bench-data", "--cycles", "2", "--quiet", "--out", str(bd), timeout=3000)
    assert r.returncode == 0, r.stderr
    est = tmp_path / "est"
    r = run("estimate", str(bd / "bench.csv"), "--params", ENGINE, "--nominal-factor", "0.8",
            "--truth", str(bd / "truth.csv"), "--quiet", "--out", str(est))
    assert r.returncode == 0, r.stderr
    cmp_ = tomllib.loads((est / "comparison.toml").read_text())
    assert cmp_["eps_fe"] <= 0.45


def test_estimate_inertia_option(rigid_bench, tmp_path):
    # --inertia file: kalman with the engine file's crank inertia as it is
    # (the method setting says so); only kalman and smo take it (exit 2,
    # the option named, nothing written)
    code, _, err = in_process("estimate", str(rigid_bench / "bench.csv"), "--params", ENGINE,
                              "--inertia", "file", "--quiet", "--out", str(tmp_path / "f"))
    assert code == 0, err
    st = tomllib.loads((tmp_path / "f" / "settings.toml").read_text())
    ms = st["settings"]["method_settings"]
    assert ms["inertia"] == "file" and ms["static_correction"] is False
    code, _, err = in_process("estimate", str(rigid_bench / "bench.csv"), "--params", ENGINE,
                              "--method", "raw", "--inertia", "file", "--out",
                              str(tmp_path / "r"))
    assert code == 2 and "--inertia" in err and not (tmp_path / "r").exists()
