"""The notebooks: committed without outputs, and they run top to bottom.

Each notebook is executed in memory with nbclient (nothing is written back)
in a kernel running this interpreter, with the notebooks directory as the
working directory. The kernel is the ``python3`` kernelspec that ipykernel
installs into the environment (``<prefix>/share/jupyter/kernels/python3``,
argv ``python -m ipykernel_launcher``, which jupyter_client runs with
``sys.executable``), or the native kernel jupyter_client falls back to when
that directory is missing. If some other ``python3`` kernelspec shadows it
(a user-level one pointing at another interpreter, say), the test writes a
private kernelspec for this interpreter into a temporary directory and uses
that instead.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS_DIR = ROOT / "notebooks"
EXPECTED = ("01_paper_walkthrough.ipynb", "02_dynamics_api.ipynb", "03_bench_data.ipynb")
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("[0-9][0-9]_*.ipynb"))
CELL_TIMEOUT = 300  # s, per cell
KERNEL_NAME = "python3"  # what the notebooks declare
PRIVATE_KERNEL = "crank-slider-test-python3"


def _ids(path: Path) -> str:
    return path.stem


def _runs_this_interpreter(argv: list[str]) -> bool:
    """True if a kernelspec's command would start a kernel on sys.executable."""
    if not argv:
        return False
    # jupyter_client replaces these bare names by sys.executable when it launches
    bare = {"python", f"python{sys.version_info[0]}", "python{}.{}".format(*sys.version_info[:2])}
    if argv[0] in bare:
        return True
    # compare without resolving symlinks: a venv's python links to the base interpreter
    return Path(argv[0]).absolute() == Path(sys.executable).absolute()


@pytest.fixture(scope="session")
def kernel_name(tmp_path_factory):
    """Name of a kernelspec that runs ipykernel on this interpreter."""
    assert importlib.util.find_spec("ipykernel") is not None, (
        "the notebooks need ipykernel: pip install -e '.[test]'")
    try:
        spec = KernelSpecManager().get_kernel_spec(KERNEL_NAME)
        usable = _runs_this_interpreter(list(spec.argv))
    except NoSuchKernel:
        usable = False
    if usable:
        yield KERNEL_NAME
        return
    base = tmp_path_factory.mktemp("jupyter")
    spec_dir = base / "kernels" / PRIVATE_KERNEL
    spec_dir.mkdir(parents=True)
    (spec_dir / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": f"Python {sys.version_info[0]} (crank-slider tests)",
        "language": "python",
    }))
    with pytest.MonkeyPatch.context() as mp:
        # JUPYTER_PATH comes first in the kernelspec search path
        mp.setenv("JUPYTER_PATH", str(base))
        yield PRIVATE_KERNEL


def test_notebooks_present():
    assert set(EXPECTED) <= {p.name for p in NOTEBOOKS}, (
        f"expected {EXPECTED} in {NOTEBOOKS_DIR}, found {[p.name for p in NOTEBOOKS]}")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_notebook_is_stripped(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.metadata.get("kernelspec", {}).get("name") == KERNEL_NAME
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [], f"{path.name}: cell {i} has outputs (strip them)"
        assert cell.execution_count is None, f"{path.name}: cell {i} has an execution count"


# 80 s for the three on a quiet 2-core machine: in CI (-m "slow or not slow"),
# out of the default run, which must stay well under 15 minutes
@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_notebook_runs(path, kernel_name):
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name=kernel_name,
                            allow_errors=False,
                            resources={"metadata": {"path": str(NOTEBOOKS_DIR)}})
    client.execute()  # raises CellExecutionError, with the cell's traceback, on any error
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    ran = [c for c in nb.cells if c.cell_type == "code"]
    assert ran and all(c.execution_count is not None for c in ran)
