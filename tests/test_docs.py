"""The promises of the README and of the documentation pages in ``docs/``: their Python examples
run, their commands run or name only flags the command accepts, the README's set-up commands are
the ones CI runs, and the conventions page is the one in ``eskf.conventions``.

What each fenced block may be (one rule for the README and every hand-written page):

* ``python``: executed by :func:`test_python_blocks_run` (identical blocks once);
* ``bash``: one command per line, each ``&&`` part run (``eskf`` on the bundled sample, or on
  ``../shared/data`` when it is there) or checked (the flags of a ``python scripts/...`` run
  against its ``--help``; ``pip install`` extras against ``pyproject.toml``; ...);
* ``text``: an output, or a synopsis whose ``eskf`` lines name only flags of ``--help``;
* ``py``: a sketch whose first line says ``# Sketch, not runnable`` and names the runnable file;
* untagged: only the README's two set-up commands (read by ``.ci/run``).
"""

from __future__ import annotations

import re
import runpy
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
DOCS = ROOT / "docs"
SHARED = ROOT.parent / "shared"
# pages produced by a script (checked against it below), not written by hand
GENERATED_PAGES = {"docs/conventions.md"}


def _pages() -> dict[str, str]:
    pages = {"README.md": README}
    for path in sorted(DOCS.rglob("*.md")):
        name = path.relative_to(ROOT).as_posix()
        if name not in GENERATED_PAGES:
            pages[name] = path.read_text(encoding="utf-8")
    return pages


PAGES = _pages()


def _fenced_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, body)`` of every fenced block."""
    return re.findall(r"^```(\w*)\n(.*?)^```$", text, flags=re.S | re.M)


def _unique_python_blocks() -> list[tuple[str, str]]:
    seen, out = set(), []
    for page, text in PAGES.items():
        for i, (lang, body) in enumerate(_fenced_blocks(text)):
            if lang == "python" and body not in seen:
                seen.add(body)
                out.append((f"{page}#{i}", body))
    return out


PYTHON_BLOCKS = _unique_python_blocks()


def test_readme_has_a_python_example():
    assert any(lang == "python" for lang, _ in _fenced_blocks(README)), "README has no Python example"


@pytest.mark.parametrize("code", [b for _, b in PYTHON_BLOCKS], ids=[i for i, _ in PYTHON_BLOCKS])
def test_python_blocks_run(code, tmp_path, monkeypatch):
    """Every ```python block of the README and the docs pages executes (their asserts included)."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "doc_block.py"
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


def test_readme_is_short():
    """Issue 20: the README is an entry point (≤ ~12 KB); the rest lives in docs/."""
    assert len(README.encode("utf-8")) <= 12_500, len(README.encode("utf-8"))


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "test-command" in ci and "README.md" in ci


def test_test_extra_builds_the_docs():
    """The README's test command installs ``.[test]``, which must bring the site's tools (the
    suite builds the site: tests/test_site.py)."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]
    assert set(extras["docs"]) <= set(extras["test"]), set(extras["docs"]) - set(extras["test"])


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


@pytest.mark.parametrize("page", list(PAGES))
def test_every_code_block_says_what_it_is(page):
    """A block runs as written (``python``, ``bash``), or it is a ``text`` synopsis / output, or a
    ``py`` sketch whose first line says so and names the runnable code; untagged blocks are only
    the README's two set-up commands (read by .ci/run)."""
    blocks = _fenced_blocks(PAGES[page])
    langs = [lang for lang, _ in blocks]
    assert set(langs) <= {"python", "py", "bash", "text", ""}, set(langs)
    untagged = sorted(body.strip() for lang, body in blocks if lang == "")
    expected = sorted([_marked("main-command"), _marked("test-command")]) if page == "README.md" else []
    assert untagged == expected
    for lang, body in blocks:
        if lang == "py":
            first = body.splitlines()[0]
            assert first.startswith("# Sketch, not runnable"), first
            named = re.findall(r"(?:src|scripts|tests)/[\w/]+\.py", body.split("\nclass")[0])
            assert named and all((ROOT / f).exists() for f in named), named


def _flags(text: str) -> set[str]:
    return set(re.findall(r"(?<![\w-])--[a-z][\w-]*", text))


def _help(argv: list[str], capsys) -> str:
    """The ``--help`` text of ``eskf ARGV``."""
    from eskf.cli import build_parser

    try:
        build_parser().parse_args([*argv, "--help"])
    except SystemExit:
        pass
    return capsys.readouterr().out


def _eskf_subcommand(words: list[str]) -> list[str]:
    return words[1:3] if words[1:2] == ["config"] else words[1:2]


def _bash_commands() -> list[tuple[str, str]]:
    """``(page, line)`` of every line of every ``bash`` block, and the README's set-up commands."""
    cmds = [("README.md", _marked("main-command")), ("README.md", _marked("test-command"))]
    seen = {c for _, c in cmds}
    for page, text in PAGES.items():
        for lang, body in _fenced_blocks(text):
            if lang == "bash":
                for line in (ln.strip() for ln in body.splitlines()):
                    if line and line not in seen:  # a command on two pages runs once
                        seen.add(line)
                        cmds.append((page, line))
    return cmds


def _check_pip_install(part: str) -> None:
    words = shlex.split(part)
    assert words[:2] == ["pip", "install"], part
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]
    for target in words[2:]:
        if target == "-e":
            continue
        if target.startswith("gtsam=="):  # the benchmark peer: the pin of the bench extra
            assert target in extras["bench"], target
            continue
        m = re.fullmatch(r"\.(?:\[([\w,]+)\])?", target)
        assert m, f"unknown pip target in the docs: {part}"
        assert all(e in extras for e in (m.group(1) or "").split(",") if e), part


def test_bash_blocks_run_or_have_their_flags(tmp_path, monkeypatch, capsys):
    """The ``eskf`` commands on the bundled sample run as written, from a copy of the project's
    layout (and those on ``../shared/data`` when the folder is there; without it their flags are
    checked); the long scripts (benchmarks, the 10 × 60 s VIO runs), the notebook runs, the
    set-up commands and the site build are checked without running them: every flag, also those
    named in a trailing comment, is one of the command's ``--help``."""
    from eskf.cli import main

    work = tmp_path / "project"
    work.mkdir()
    for name in ("data", "configs"):
        (work / name).symlink_to(ROOT / name)
    have_shared = (SHARED / "data").is_dir()
    if have_shared:
        (tmp_path / "shared").symlink_to(SHARED)
    monkeypatch.chdir(work)
    ran = 0
    for page, cmd in _bash_commands():
        code, _, comment = cmd.partition("#")
        for part in [p.strip() for p in code.split("&&") if p.strip()]:
            words = shlex.split(part)
            if words[0] == "eskf":
                if "../shared/data" in part and not have_shared:
                    helps = _help(_eskf_subcommand(words), capsys)
                    assert _flags(part) <= _flags(helps), (page, cmd, _flags(part) - _flags(helps))
                    continue
                assert main(words[1:]) == 0, (page, cmd)
                capsys.readouterr()
                for flag in ("--out", "--rrd", "--covariance"):
                    if flag in words:
                        out = work / words[words.index(flag) + 1]
                        assert out.exists() and (out.is_dir() or out.stat().st_size > 0), (page, cmd, out)
                ran += 1
            elif words[0] == "python" and words[1].startswith("scripts/"):
                out = subprocess.run([sys.executable, str(ROOT / words[1]), "--help"], capture_output=True,
                                     text=True, timeout=120)  # fmt: skip
                assert out.returncode == 0, out.stderr
                assert _flags(cmd) <= _flags(out.stdout), (page, cmd, _flags(cmd) - _flags(out.stdout))
                if "pip install" in comment:
                    pip = comment[comment.index("pip install"):].split()  # "pip install X for ..."
                    _check_pip_install(" ".join(pip[:3]))
            elif "pytest tests/test_notebooks.py" in part:
                env = [w.split("=")[0] for w in words if "=" in w]
                text = (ROOT / "tests" / "test_notebooks.py").read_text(encoding="utf-8")
                assert all(v in text or v == "MPLBACKEND" for v in env), (page, env)
            elif words == ["python3", "-m", "venv", ".venv"] or words == [".", ".venv/bin/activate"]:
                pass  # the README's set-up commands (.ci/run runs the test command)
            elif words[0] == "pytest":
                assert words == ["pytest"], (page, cmd)  # the whole suite: this is it
            elif words[:2] == ["pip", "install"]:
                _check_pip_install(part)
            elif words[:2] == ["mkdocs", "build"]:  # built by tests/test_site.py
                out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--help"], capture_output=True,
                                     text=True, timeout=120)  # fmt: skip
                assert out.returncode == 0 and _flags(part) <= _flags(out.stdout), (page, cmd, out.stderr)
            else:
                raise AssertionError(f"{page}: command of unknown kind: {cmd}")
    assert ran >= 3


def test_text_synopsis_flags_exist(capsys):
    """Every flag of an ``eskf`` line of a ``text`` block (a synopsis) is accepted by the CLI."""
    helps = "".join(_help(sub, capsys) for sub in (["info"], ["propagate"], ["simulate"], ["allan"],
                                                    ["batch"], ["config", "check"]))  # fmt: skip
    checked = 0
    for page, text in PAGES.items():
        for lang, body in _fenced_blocks(text):
            if lang != "text":
                continue
            lines = [ln for ln in body.splitlines() if ln.lstrip().startswith("eskf ")]
            if not lines:
                continue
            # continuation lines of a synopsis (indented "[--flag ...]") belong to it
            synopsis = body if body.lstrip().startswith("eskf ") else "\n".join(lines)
            synopsis = "\n".join(ln.split("#")[0] for ln in synopsis.splitlines())
            assert _flags(synopsis) <= _flags(helps), (page, _flags(synopsis) - _flags(helps))
            checked += 1
    assert checked >= 2
