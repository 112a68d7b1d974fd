"""Old import paths keep working for one release, with a DeprecationWarning naming the new one."""

from __future__ import annotations

import importlib
import sys

import pytest


@pytest.mark.parametrize(("old", "new", "names"), [
    ("eskf.cli_allan", "eskf.cli.allan", ["add_parser", "cmd_allan"]),
    ("eskf.cli_batch", "eskf.cli.batch", ["load_manifest", "run_one", "run_manifest", "cmd_batch", "_KEYS"]),
])  # fmt: skip
def test_old_cli_module_paths_warn_and_work(old, new, names, monkeypatch):
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated: use {new}"):
        mod = importlib.import_module(old)
    target = importlib.import_module(new)
    for name in names:
        assert getattr(mod, name) is getattr(target, name), name
