"""Execute every notebook in notebooks/ top to bottom (one test per notebook).

The kernel is the interpreter running the tests (a temporary ipykernel kernelspec pointing at
``sys.executable``), with matplotlib's inline backend (figures become PNG outputs, no window) and
the notebook folder as working directory. A notebook fails the test when a cell raises (the
notebooks assert their own claims) or when it takes longer than its time budget. The stored
notebooks must have cleared outputs. Each executed notebook is saved to ``build/notebooks/``
(git-ignored; ``scripts/notebook_copies.py``), where the documentation site takes its pages from.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
BUDGET_S = float(os.environ.get("ESKF_NOTEBOOK_BUDGET_S", "60"))
KERNEL_NAME = "eskf-notebook-test"
# figures as PNG outputs (for the site's pages), never a window; ships with ipykernel
INLINE_BACKEND = "module://matplotlib_inline.backend_inline"


@pytest.fixture(scope="session")
def kernel_name(tmp_path_factory):
    """A kernelspec for the current interpreter, found through JUPYTER_PATH."""
    pytest.importorskip("ipykernel")
    root = tmp_path_factory.mktemp("jupyter")
    spec_dir = root / "kernels" / KERNEL_NAME
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "eskf tests",
        "language": "python",
        "env": {"MPLBACKEND": INLINE_BACKEND},
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec), encoding="utf-8")
    old = os.environ.get("JUPYTER_PATH")
    os.environ["JUPYTER_PATH"] = str(root) + (os.pathsep + old if old else "")
    os.environ["MPLBACKEND"] = "Agg"
    yield KERNEL_NAME
    if old is None:
        os.environ.pop("JUPYTER_PATH", None)
    else:
        os.environ["JUPYTER_PATH"] = old


def test_notebooks_exist():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"


def _execute(path, kernel_name):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    stored = [c for c in nb.cells if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count"))]
    assert not stored, f"{path.name}: store notebooks with cleared outputs ({len(stored)} cells have outputs)"
    client = nbclient.NotebookClient(
        nb,
        timeout=max(BUDGET_S, 120.0),
        kernel_name=kernel_name,
        resources={"metadata": {"path": str(path.parent)}},
    )
    t0 = time.perf_counter()
    client.execute()
    elapsed = time.perf_counter() - t0
    print(f"{path.name}: {elapsed:.1f} s")
    assert elapsed < BUDGET_S, f"{path.name} took {elapsed:.1f} s (budget {BUDGET_S:.0f} s)"
    return nb


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, kernel_name):
    nb = _execute(path, kernel_name)
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import notebook_copies
    finally:
        sys.path.pop(0)
    notebook_copies.save_executed(nb, path)  # the site's page of this notebook


def test_real_data_notebook_without_data(kernel_name, monkeypatch, tmp_path):
    """Without the shared data folder the real-data notebook finishes cleanly and says so."""
    path = NOTEBOOK_DIR / "05_real_data.ipynb"
    if not path.exists():
        pytest.skip("05_real_data.ipynb not present")
    monkeypatch.setenv("ESKF_DATA_DIR", str(tmp_path / "no-such-folder"))
    nb = _execute(path, kernel_name)
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "NOT FOUND" in text and "nothing was computed" in text
