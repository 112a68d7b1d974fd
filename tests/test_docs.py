"""The README's promises: its Python example runs, its commands are the ones CI runs, and the
conventions page in docs/ is the one in ``eskf.conventions``."""

from __future__ import annotations

import re
import runpy
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_python_examples_run(tmp_path, monkeypatch):
    """Every ```python block of the README executes without error (their asserts included)."""
    blocks = _python_blocks(README)
    assert blocks, "README has no Python example"
    monkeypatch.chdir(tmp_path)
    for i, code in enumerate(blocks):
        path = tmp_path / f"readme_block_{i}.py"
        path.write_text(code, encoding="utf-8")
        runpy.run_path(str(path), run_name="__main__")


def _marked(name: str) -> str:
    m = re.search(rf"<!-- {name} -->\n```\n(.*?)\n```\n<!-- /{name} -->", README, flags=re.S)
    assert m, f"README lacks the {name} block"
    return m.group(1).strip()


def test_readme_has_exactly_two_setup_commands():
    main, test = _marked("main-command"), _marked("test-command")
    for cmd in (main, test):
        assert "\n" not in cmd, "each set-up command is one line"
        assert cmd.startswith("python3 -m venv .venv && . .venv/bin/activate && pip install")
    assert "eskf propagate" in main
    assert test.endswith("pytest")


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "test-command" in ci and "README.md" in ci


def test_docs_conventions_page_is_generated_from_the_module():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import make_docs
    finally:
        sys.path.pop(0)
    assert (ROOT / "docs" / "conventions.md").read_text(encoding="utf-8") == make_docs.render(), (
        "docs/conventions.md is stale: run python scripts/make_docs.py"
    )


def test_import_is_light():
    """``import eskf`` loads neither rerun, numba, matplotlib, yaml nor the CLI."""
    code = (
        "import sys, eskf; heavy = [m for m in ('rerun', 'numba', 'matplotlib', 'yaml', 'eskf.cli', "
        "'rosbags', 'filterpy') if m in sys.modules]; print(heavy); sys.exit(1 if heavy else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
