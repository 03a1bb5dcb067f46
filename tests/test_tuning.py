"""The tuning procedure (observer.tuning, issue 11): chosen on training records by
their truth, scored on held-out records whose truth never changes the choice."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider.acquisition import AcquisitionSettings, acquire, simulate_bench
from crank_slider.load import Dynamometer
from observer.pipeline import KALMAN_ACCEL_NOISE
from observer.tuning import GRIDS, Knob, TuningCase, format_table, tune, tuning_table

P0 = EngineParameters.default()
RPM = math.pi / 30


@pytest.fixture(scope="module")
def cases():
    """Two ideal records of the rigid plant held at 1432 rpm (two cycles)."""
    plant = CrankSlider(P0, elastic=False)
    dyno = Dynamometer(1432 * RPM, 16.6)
    _, _, sim = simulate_bench(P0, rpm=1432, load=dyno, cycles=2,
                               settings=AcquisitionSettings.ideal(1.0), plant=plant)
    out = []
    for rd in (1.0, 0.5):
        rec, truth = acquire(sim, AcquisitionSettings.ideal(rd), gas="default",
                             load=dyno.started(0.0, -math.radians(5.0)), cycles=2,
                             plant=plant)
        out.append(TuningCase(rec, truth, f"{rd} deg"))
    return out


GRID = (Knob("cutoff_order", (10.0, 40.0)),)


def test_tune_keeps_the_lowest_mean_training_eps(cases):
    # rigid records: a 40-order cutoff keeps the rigid superharmonics a
    # 10-order one removes (measured 0.023 against 0.50 at 1 deg)
    tr = tune("lowpass", cases, P0, grid=GRID)
    assert len(tr.trials) == 2
    assert tr.train_eps == min(t["mean"] for t in tr.trials)
    assert tr.settings == {"cutoff_order": 40.0}
    for t in tr.trials:
        assert t["mean"] == pytest.approx(np.mean(t["eps"]), rel=1e-12)
    assert tr.options(cases[0].record) == {"cutoff_order": 40.0}


def test_held_out_truth_never_changes_the_choice(cases):
    # the held-out cases' truth only scores: replacing it by a wrong one (the
    # friction and the motion of another record) changes the held-out
    # scores but not the chosen settings
    train, held = cases[:1], cases[1:]
    a = tuning_table(["lowpass"], train, held, P0)
    wrong = dataclasses.replace(held[0], truth=train[0].truth)  # rows differ: unusable
    b = tuning_table(["lowpass"], train, [wrong], P0)
    assert a[0]["settings"] == b[0]["settings"]
    assert math.isfinite(a[0]["held_out_eps"]) and b[0]["held_out_eps"] == math.inf
    assert "| lowpass |" in format_table(a)


def test_kalman_knob_is_relative_to_the_speed_scaled_default(cases):
    # the factor multiplies KALMAN_ACCEL_NOISE (omega / 150)^3, omega from y1
    knob = GRIDS["kalman"][0]
    rec = cases[0].record
    w = (rec.y1[-1] - rec.y1[0]) / (rec.t[-1] - rec.t[0])
    opt = knob.options(3.0, rec)
    assert opt["accel_noise"] == pytest.approx(3.0 * KALMAN_ACCEL_NOISE * (w / 150.0) ** 3,
                                               rel=1e-12)


def test_tune_refuses_bad_input(cases):
    with pytest.raises(ValueError, match="method must be one of"):
        tune("magic", cases, P0)
    with pytest.raises(ValueError, match="at least one training case"):
        tune("lowpass", [], P0)
