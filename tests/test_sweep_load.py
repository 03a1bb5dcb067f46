"""The sweep spec's load keys (issue 11): load_model (constant | dynamometer),
dyno_bandwidth_hz, and a load step (step_load at step_cycle); validation and
a point run through the worker's task on the rigid plant."""

from __future__ import annotations

import math

import pytest

from crank_slider import EngineParameters
from crank_slider.load import Dynamometer, LoadStep, rotating_inertia
from observer import sweep

COND = {"name": "ideal 1 deg", "base": "ideal", "row_deg": 1.0}
POINT = {"rpm": 1432.0, "load": 16.6, "cycles": 2, "plant": "rigid"}
P0 = EngineParameters.default()


def _spec(**point):
    return {"methods": ["raw"], "points": [{**POINT, **point}], "conditions": [dict(COND)]}


@pytest.mark.parametrize("point, message", [
    ({"load_model": "brake"}, "points[0].load_model: one of constant, dynamometer"),
    ({"load_model": "dynamometer", "dyno_bandwidth_hz": 50.0},
     "points[0].dyno_bandwidth_hz: a number from 0.1 to 20 Hz"),
    ({"dyno_bandwidth_hz": 2.0}, 'points[0].dyno_bandwidth_hz: only with load_model = '
                                 '"dynamometer"'),
    ({"step_load": 5000.0, "step_cycle": 1}, "points[0].step_load: a number from -1000 to 1000"),
    ({"step_load": 5.0}, "points[0].step_cycle: missing (required with a step_load"),
    ({"step_load": 5.0, "step_cycle": 3}, "points[0].step_cycle: an integer from 1 to 2"),
    ({"step_cycle": 1}, "points[0].step_cycle: only with a nonzero step_load"),
])
def test_bad_load_keys_are_one_line_naming_the_key(point, message, tmp_path):
    with pytest.raises(sweep.SpecError) as exc:
        sweep.parse_spec(_spec(**point), base_dir=tmp_path)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_load_keys_make_the_load_models(tmp_path):
    pt = sweep.parse_spec(_spec(), base_dir=tmp_path).points[0]
    assert pt.load_model == "constant" and pt.load_for(P0) == 16.6
    pt = sweep.parse_spec(_spec(load_model="dynamometer", dyno_bandwidth_hz=3.0),
                          base_dir=tmp_path).points[0]
    d = pt.load_for(P0)
    assert isinstance(d, Dynamometer) and d.omega_set == pytest.approx(1432 * math.pi / 30)
    # the gains place the loop at 3 Hz on the engine's rotating inertia
    w = 2 * math.pi * 3.0
    assert d.ki == pytest.approx(rotating_inertia(P0) * w * w, rel=1e-12)
    assert "dynamometer" in pt.name
    pt = sweep.parse_spec(_spec(load_model="dynamometer", step_load=8.0, step_cycle=1),
                          base_dir=tmp_path).points[0]
    s = pt.load_for(P0)
    assert isinstance(s, LoadStep) and isinstance(s.base, Dynamometer)
    assert s.step == 8.0 and s.at_cycle == 1.0 and "step 8 N m at cycle 1" in pt.name


def test_a_held_point_with_a_step_runs_as_a_task(tmp_path):
    # the worker's task on the rigid plant: a dynamometer at 1432 rpm and a
    # 8 N m step at cycle 1; the rows have numbers and no error
    spec = sweep.parse_spec({**_spec(load_model="dynamometer", step_load=8.0, step_cycle=1),
                             "methods": ["raw", "lowpass"]}, base_dir=tmp_path)
    rows = sweep.run_task(sweep.expand(spec)[0])
    assert [r["method"] for r in rows] == ["raw", "lowpass"]
    for r in rows:
        assert r["error"] == "" and math.isfinite(r["eps_fe"]), r
    # raw on a rigid ideal record: the three-point differences' own error
    # (0.005 measured at 1 deg without a step) - the load step and the
    # dynamometer's torque are in the record's T_load, so P-omega sees them;
    # the step's jump of theta_ddot (8 N m / 0.2565 kg m^2 = 31 rad/s^2) at
    # the scored cycle's first row is smeared over the stencil's rows
    # (measured 0.022 in all): bound 0.05
    assert rows[0]["eps_fe"] <= 0.05
