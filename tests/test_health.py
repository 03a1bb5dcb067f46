"""observer.health: data faults and divergence are flagged where they begin; healthy runs are not.

The default-suite tests use the rigid plant's encoder stream (cheap); the
slow ones use the paper's cases on the elastic plant (its start-up ringing
and torsional vibration included) and feed the faults to the observer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters, simulate
from observer.health import THRESHOLDS, check_channels, check_innovations

P0 = EngineParameters.default()


@pytest.fixture(scope="module")
def stream():
    """Rigid plant, 700 rpm, firing, 22 N m: 0.6 revolution sampled at 100 kHz."""
    plant = CrankSlider(P0, elastic=False)
    w0 = 73.3
    t = np.arange(0.0, 0.6 * 2 * math.pi / w0, 1e-5)
    res = simulate(plant, (0.0, t[-1]), theta_dot0=w0, load=22.0, t_eval=t, outputs="sensors")
    assert res.success
    return t, np.column_stack([res.y1, res.y2])


def frozen(t, y, k):
    """The reproducer: encoder y1 stops updating at sample k."""
    y = y.copy()
    y[k:, 0] = y[k, 0]
    return y


def sign_flip(t, y, k):
    """The reproducer: y1's sign flips at sample k (a wiring or decoding fault)."""
    y = y.copy()
    y[k:, 0] = -y[k:, 0]
    return y


def speed_jump(t, y, k, factor=1.10):
    """The reproducer: from sample k the encoders report a 10 % higher speed."""
    y = y.copy()
    y[k:] = y[k] + factor * (y[k:] - y[k])
    return y


def test_healthy_stream_no_findings(stream):
    t, y = stream
    assert check_channels(t, y) == []


@pytest.mark.parametrize("fault, check", [(frozen, "frozen"), (sign_flip, "reversed"),
                                          (speed_jump, "jump")])
def test_faults_flagged_where_they_begin(stream, fault, check):
    t, y = stream
    k = 2000  # 0.02 s, 84 deg into the run
    found = check_channels(t, fault(t, y, k))
    errors = [f for f in found if f.severity == "error" and f.check == check]
    assert errors, found
    f = errors[0]
    assert f.channel == "y1"
    # where it began: within one sample of k (a flip or stop shows in the step k -> k+1;
    # the jump's sample is located from the per-sample steps)
    assert abs(f.index - k) <= 1, f
    assert f.time == pytest.approx(t[f.index], abs=0)


def test_nan_flagged(stream):
    t, y = stream
    y = y.copy()
    y[1234, 1] = np.nan
    found = check_channels(t, y)
    assert [(f.check, f.channel, f.index) for f in found] == [("nan", "y2", 1234)]


def test_whole_channel_reversed(stream):
    t, y = stream
    found = check_channels(t, -y)
    assert {(f.check, f.index) for f in found} == {("reversed", 0)}


def test_small_jump_is_a_warning_only(stream):
    t, y = stream
    # a 6.5 % speed step: above the 5 % warning level, below the 8 % refusal level
    found = [f for f in check_channels(t, speed_jump(t, y, 3000, 1.065))
             if f.check == "jump" and f.channel == "y1"]
    assert [f.severity for f in found] == ["warning"], found


def test_jump_levels_scale_below_600_rpm(stream):
    t, y = stream
    # the same stream read as if the engine turned 2.5 times slower (350 rpm < 600):
    # the levels rise by (600 * 2.5 / 733)^2 = 4.2, so a 10 % step is not refused
    slow = speed_jump(t, y / 2.5, 3000)
    assert [f for f in check_channels(t, slow) if f.severity == "error"] == []
    # at 700 rpm it is
    assert [f.check for f in check_channels(t, speed_jump(t, y, 3000))
            if f.severity == "error"] == ["jump", "jump"]


def test_divergence_flagged_after_startup_only(stream):
    t, y = stream
    th = y[:, 0]
    est = th.copy()
    # a start-up error (first 0.05 revolution) is allowed ...
    n0 = int(0.05 * 2 * math.pi / 73.3 / 1e-5)
    est[:n0] += 0.5
    assert check_innovations(t, th, est) == []
    # ... an error growing later is not: flagged where it crosses 0.05 rad
    k = 3000
    est[k:] += np.linspace(0, 1.0, t.size - k)
    found = check_innovations(t, th, est)
    assert [f.severity for f in found] == ["error"]
    limit = THRESHOLDS["divergence_rad"][1]
    assert abs(est[found[0].index] - th[found[0].index]) > limit
    assert abs(est[found[0].index - 1] - th[found[0].index - 1]) <= limit
    # a non-finite estimate is a divergence
    est[5000] = np.inf
    assert check_innovations(t, th, est)[0].check == "divergence"


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_paper_cases_healthy_and_faults_refused(case):
    from observer.cases import PlantRecord, simulate_case_plant
    from observer.commands._common import RunFailed
    from observer.commands.observe import check_record, health_check, observe_case

    record = simulate_case_plant(case, cycles=1)
    res = observe_case(case, record)
    # the start-up transient and the elastic vibration of a healthy run trip nothing
    assert health_check(record, res, quiet=True).findings == []
    k = record.t.size // 3
    for fault in (frozen, sign_flip, speed_jump):
        rec = PlantRecord(record.case, record.params, record.t, fault(record.t, record.y, k),
                          record.p_gas, record.sim, 0.0)
        # refused before the observer runs, naming the sample where the fault began
        with pytest.raises(RunFailed, match=rf"sensor data health check failed: error: "
                                            rf"\w+ on y1 from sample ({k - 1}|{k}|{k + 1}) "):
            check_record(rec, quiet=True)
