"""The documentation site builds with warnings as errors and shows what it promises.

``mkdocs build --strict`` (the documented command) into a temporary folder: a broken link or
cross-reference, a docstring mkdocstrings cannot parse or a page missing from the nav fails the
build. Then the generated parts are checked: the API pages hold the rendered docstrings, the CLI
reference the real ``--help``, the performance page the benchmark tables, and every notebook page
the plots of its executed copy (``scripts/notebook_copies.py``; ``tests/test_notebooks.py``, which
runs before this file, leaves the copies in ``build/notebooks/``, and the build executes a notebook
itself only when its copy is missing or stale).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("mkdocs")
pytest.importorskip("mkdocstrings")
pytest.importorskip("mkdocs_jupyter")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-6000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-6000:]
    return out


def _page(site: Path, name: str) -> str:
    return (site / name / "index.html").read_text(encoding="utf-8")


def test_api_pages_hold_the_docstrings(site):
    engine = _page(site, "api/engine")
    assert 'id="eskf.propagator.Propagator"' in engine
    assert "doc-signature" in engine and "Parameters" in engine  # numpy sections rendered
    filt = _page(site, "api/filter")
    assert 'id="eskf.filter.Filter"' in filt and 'id="eskf.msckf"' in filt
    # Sphinx roles became links (scripts/griffe_sphinx_roles.py), none is left as raw text
    assert 'class="autorefs autorefs-internal"' in engine and ":func:`" not in engine + filt


def test_cli_reference_is_the_real_help(site):
    page = _page(site, "cli-reference")
    for sub in ("propagate", "info", "simulate", "allan", "batch", "config check"):
        assert f"usage: eskf {sub}" in page, sub
    for flag in ("--init-static", "--biases-from-static", "--covariance-kind", "--rrd"):
        assert flag in page, flag


def test_performance_page_includes_the_benchmark_results(site):
    page = _page(site, "performance")
    results = (ROOT / "scripts" / "benchmark_results.md").read_text(encoding="utf-8")
    first_row = next(ln for ln in results.splitlines() if ln.startswith("| sim 60 s"))
    assert first_row.split("|")[3].strip() in page  # the first throughput figure
    assert "<table>" in page


def test_notebook_pages_show_their_outputs(site):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import notebook_copies
    finally:
        sys.path.pop(0)
    with_plots = 0
    for nb_path in sorted(notebook_copies.NOTEBOOK_DIR.glob("*.ipynb")):
        copy = notebook_copies.fresh_copy(nb_path)
        assert copy is not None, f"the build left no fresh executed copy of {nb_path.name}"
        nb = json.loads(copy.read_text(encoding="utf-8"))
        images = sum("image/png" in o.get("data", {}) for c in nb["cells"] for o in c.get("outputs", []))
        html = _page(site, f"notebooks/{nb_path.stem}")
        assert html.count("<img") >= images, (nb_path.name, images, html.count("<img"))
        assert "output_area" in html or "jp-OutputArea" in html, nb_path.name  # outputs rendered
        with_plots += images > 0
    assert with_plots >= 5, with_plots
