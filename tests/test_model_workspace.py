"""The model description / workspace split: pickling, rebuilding in another process."""

from __future__ import annotations

import multiprocessing as mp
import pickle

import numpy as np
import pytest

from crank_slider import CrankSlider, ElasticSpec, EngineParameters
from crank_slider.model import PlantDescription, Workspace

P0 = EngineParameters.default()


def _modes_in_child(blob: bytes) -> tuple[np.ndarray, np.ndarray, str]:
    desc = pickle.loads(blob)
    plant = desc.build()
    md = plant.modes()
    return md.frequencies_hz, md.shapes, plant.urdf


@pytest.fixture(scope="module")
def plant():
    return CrankSlider(P0)


def test_description_is_immutable_and_equal_after_pickling(plant):
    desc = plant.description
    assert isinstance(desc, PlantDescription)
    back = pickle.loads(pickle.dumps(desc))
    assert back == desc
    with pytest.raises(AttributeError):
        desc.elastic = False  # frozen dataclass
    assert desc.spec == ElasticSpec() and desc.elastic


def test_description_rebuilds_the_same_modes_in_another_process(plant):
    # spawn: a fresh interpreter with no state shared with this one. The
    # same description gives the same URDF text and, through the same
    # deterministic LAPACK calls, modes equal to round-off: frequencies to
    # 1e-12 relative, shapes to 1e-9 of their largest entry (eigh on the
    # same matrices; 1e-9 leaves room for a different BLAS thread count)
    ctx = mp.get_context("spawn")
    with ctx.Pool(1) as pool:
        f, shapes, urdf = pool.apply(_modes_in_child, (pickle.dumps(plant.description),))
    md = plant.modes()
    assert urdf == plant.urdf
    assert np.max(np.abs(f / md.frequencies_hz - 1)) < 1e-12
    assert np.max(np.abs(shapes - md.shapes)) < 1e-9 * np.max(np.abs(md.shapes))


def test_plant_pickles_as_its_description(plant):
    back = pickle.loads(pickle.dumps(plant))
    assert back.description == plant.description
    assert back is not plant and back.model is not plant.model
    assert np.array_equal(back.modes().frequencies_hz, plant.modes().frequencies_hz)


def test_workspaces_are_independent(plant):
    # two workspaces on one model: a call on one leaves the other's Data alone
    q, v = plant.assemble(0.5, 100.0)
    tau = np.zeros(plant.nv)
    a_ref = plant.forward_dynamics(q, v, tau).a
    ws = plant.create_workspace()
    assert isinstance(ws, Workspace) and ws.data is not plant.data
    old = plant.workspace
    q2, v2 = plant.assemble(2.0, 50.0)
    plant.workspace = ws
    try:
        plant.forward_dynamics(q2, v2, tau)
    finally:
        plant.workspace = old
    # the first workspace still gives the same answer at the first state
    assert np.array_equal(plant.forward_dynamics(q, v, tau).a, a_ref)
    assert plant.data is old.data
