"""MkDocs hooks of the documentation site (``mkdocs.yml``: ``hooks:``): the generated pages.

* ``cli-reference.md``: the ``--help`` of ``eskf`` and of every subcommand, from
  :func:`eskf.cli.build_parser` at build time (never a hand copy).
* ``performance.md``: the marker ``<!-- benchmark-results -->`` is replaced by
  ``scripts/benchmark_results.md`` (the benchmarks' output), its headings one level down.
* ``notebooks/*.ipynb``: the executed copies of ``notebooks/`` (``scripts/notebook_copies.py``),
  rendered with their outputs by mkdocs-jupyter.
* Pages other helpers add (``docs/batch.md``, ``docs/vio-state.md``, ...) get their nav entry when
  the file exists.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import notebook_copies  # noqa: E402

BENCHMARK_MARKER = "<!-- benchmark-results -->"

# (section title in the nav, page title, file): added when docs/<file> exists at build time
OPTIONAL_PAGES = [
    ("VIO guide", "State variables", "vio-state.md"),
    ("VIO guide", "A feature-based MSCKF example", "msckf-example.md"),
    ("Performance", "VIO performance", "performance-vio.md"),
    (None, "Batch and scale-out", "batch.md"),
]


def _nav_section(nav: list, title: str) -> list | None:
    for i, entry in enumerate(nav):
        if isinstance(entry, dict) and title in entry:
            value = entry[title]
            if isinstance(value, str):  # a page: turn it into a section holding it
                value = [{title: value}]
                nav[i] = {title: value}
            return value
    return None


def on_config(config):
    docs = Path(config["docs_dir"])
    nav = config["nav"]
    for section, title, name in OPTIONAL_PAGES:
        if not (docs / name).is_file():
            continue
        target = _nav_section(nav, section) if section else None
        if target is None:  # top level, before the Architecture page
            at = next((i for i, e in enumerate(nav) if isinstance(e, dict) and "Architecture" in e), len(nav))
            nav.insert(at, {title: name})
        else:
            target.append({title: name})
    return config


def cli_reference() -> str:
    """The CLI reference page: ``--help`` of the parser and of every (sub)subcommand."""
    import argparse

    from eskf.cli import build_parser

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal width: fix it for the page
    try:
        parser = build_parser()
        parts = [
            "<!-- generated at build time by scripts/mkdocs_hooks.py from eskf.cli.build_parser() -->\n",
            "# CLI reference\n",
            "The `--help` of every command, as the installed `eskf` prints it. The "
            "[command-line guide](cli.md) explains the options with examples.\n",
        ]

        def walk(p: argparse.ArgumentParser):
            anchor = "cli-" + p.prog.replace(" ", "-")  # not "eskf": that id is the package's API entry
            parts.append(f"## `{p.prog}` {{ #{anchor} }}\n\n```text\n{p.format_help().rstrip()}\n```\n")
            for action in p._actions:
                if isinstance(action, argparse._SubParsersAction):
                    for sub in dict.fromkeys(action.choices.values()):  # aliases once
                        walk(sub)

        walk(parser)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    return "\n".join(parts)


@event_priority(50)  # before mkdocs-jupyter wraps the .ipynb files
def on_files(files, config):
    files.append(File.generated(config, "cli-reference.md", content=cli_reference()))
    notebooks = sorted(notebook_copies.NOTEBOOK_DIR.glob("*.ipynb"))
    for copy in notebook_copies.ensure_copies(notebooks):
        # a plain File rooted at build/ (not File.generated): mkdocs-jupyter's wrapper recomputes
        # abs_src_path from src_dir, which a generated file does not have
        assert copy.parent == notebook_copies.COPY_DIR and copy.parent.name == "notebooks"
        files.append(File(f"notebooks/{copy.name}", src_dir=str(copy.parent.parent),
                          dest_dir=config["site_dir"], use_directory_urls=config["use_directory_urls"]))
    return files


def _demoted(markdown: str) -> str:
    return re.sub(r"^(#{1,5}) ", r"#\1 ", markdown, flags=re.M)


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == "performance.md":
        if BENCHMARK_MARKER not in markdown:
            raise ValueError(f"docs/performance.md lacks the marker {BENCHMARK_MARKER}")
        results = (ROOT / "scripts" / "benchmark_results.md").read_text(encoding="utf-8")
        markdown = markdown.replace(BENCHMARK_MARKER, _demoted(results))
    return markdown
