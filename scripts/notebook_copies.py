"""Executed copies of the notebooks, for the documentation site.

The notebooks are stored without outputs (``tests/test_notebooks.py`` checks it). The site shows
them with their outputs (plots), taken from executed copies in ``build/notebooks/`` (git-ignored):
``tests/test_notebooks.py`` writes one each time it has run a notebook, and the site build
(``scripts/mkdocs_hooks.py``) executes a notebook itself only when its copy is missing or was made
from another version of the notebook (the copy records the SHA-256 of the stored notebook). So CI
runs every notebook once, in the tests, and the site build reuses the results.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
COPY_DIR = ROOT / "build" / "notebooks"
KERNEL_NAME = "eskf-notebook"


def source_digest(path: Path) -> str:
    """SHA-256 of the stored notebook file (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def copy_path(path: Path) -> Path:
    """Where the executed copy of the notebook ``path`` lives."""
    return COPY_DIR / Path(path).name


def fresh_copy(path: Path) -> Path | None:
    """The executed copy of ``path`` if it was made from the notebook as stored now, else None."""
    copy = copy_path(path)
    if not copy.is_file():
        return None
    try:
        meta = json.loads(copy.read_text(encoding="utf-8")).get("metadata", {})
    except (OSError, ValueError):
        return None
    return copy if meta.get("eskf", {}).get("source_sha256") == source_digest(path) else None


def save_executed(nb, path: Path) -> Path:
    """Write the executed notebook ``nb`` (an ``nbformat`` node) as the copy of ``path``.

    Written to a temporary file and renamed, so a reader never sees half a notebook.
    """
    import nbformat

    nb.metadata["eskf"] = {"source_sha256": source_digest(path)}
    COPY_DIR.mkdir(parents=True, exist_ok=True)
    out = copy_path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=COPY_DIR)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            nbformat.write(nb, fh)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


def kernelspec_dir() -> Path:
    """A temporary Jupyter data folder with a kernelspec for this interpreter (inline figures)."""
    root = Path(tempfile.mkdtemp(prefix="eskf-jupyter-"))
    spec_dir = root / "kernels" / KERNEL_NAME
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "eskf",
        "language": "python",
        "env": {"MPLBACKEND": "module://matplotlib_inline.backend_inline"},
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec), encoding="utf-8")
    return root


def execute(path: Path, kernel_name: str, timeout_s: float = 600.0):
    """Run the notebook ``path`` top to bottom from its folder; returns the executed node."""
    import nbclient
    import nbformat

    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=timeout_s, kernel_name=kernel_name,
        resources={"metadata": {"path": str(Path(path).parent)}},
    )  # fmt: skip
    client.execute()
    return nb


def ensure_copies(paths) -> list[Path]:
    """The executed copy of every notebook of ``paths``, executing those without a fresh copy."""
    out, missing = [], [p for p in paths if fresh_copy(p) is None]
    if missing:
        root = kernelspec_dir()
        old = os.environ.get("JUPYTER_PATH")
        os.environ["JUPYTER_PATH"] = str(root) + (os.pathsep + old if old else "")
        try:
            for p in missing:
                print(f"executing {p.name} for the site (no fresh copy in {COPY_DIR})", file=sys.stderr)
                save_executed(execute(p, KERNEL_NAME), p)
        finally:
            if old is None:
                os.environ.pop("JUPYTER_PATH", None)
            else:
                os.environ["JUPYTER_PATH"] = old
    for p in paths:
        copy = fresh_copy(p)
        assert copy is not None, p
        out.append(copy)
    return out
