"""The first run: a one-line notice when numba compiles (not on a cache load, not with --quiet) and a
progress bar that follows the propagation (tqdm, on a terminal only)."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eskf import cli
from eskf._jit_notice import CompileNotice, describe

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "sim_figure8"
CONFIG = ROOT / "configs" / "sim_figure8.yaml"


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_notice_once_for_eskf_kernels_only():
    out = io.StringIO()
    n = CompileNotice(stream=out)
    n.on_compile_start("numba.np.arrayobj", "impl")  # numba's own helpers: nothing
    n.on_compile_start("mypackage.kernels", "f")
    assert out.getvalue() == ""
    n.on_compile_start("eskf._kernels.call", "propagate_call")
    n.on_compile_start("eskf._kernels.propagation", "_run_local")  # its callees: no second line
    n.on_compile_start("eskf._kernels.propagation", "_run_generic")
    lines = out.getvalue().splitlines()
    assert len(lines) == 1
    assert re.match(r"eskf: compiling the propagation kernel with numba \(once: cached in .+; ~\d+ s", lines[0])
    assert describe("eskf._kernels.propagation", "_run_generic") == "generic"
    assert describe("eskf.io._fastio", "parse_rows") == "io"
    assert describe("eskf.propagator", "Propagator") is None


_PROBE = """
import sys
import numpy as np
from eskf._jit_notice import CompileNotice
from eskf._kernels import propagation as _fast
with CompileNotice(stream=sys.stdout):
    acc = np.ones(96)
    _fast._acc_identity(acc)
print("sum", acc.sum())
"""


def test_notice_on_a_real_compile_and_not_on_a_cache_load(tmp_path):
    """A fresh cache: the first process compiles (one line, naming the cache), the second loads."""
    pytest.importorskip("numba")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    outs = [subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True).stdout
            for _ in range(2)]
    first = [ln for ln in outs[0].splitlines() if ln.startswith("eskf:")]
    assert len(first) == 1 and "compiling the propagation kernel" in first[0] and str(tmp_path / "cache") in first[0]
    assert "eskf:" not in outs[1]
    assert all("sum 3.0" in o for o in outs)


def test_cli_installs_the_notice_unless_quiet(tmp_path, monkeypatch, capsys):
    installed = []
    monkeypatch.setattr(CompileNotice, "install", lambda self: installed.append(self) or self)
    argv = ["propagate", str(SIM / "imu0.csv"), "--config", str(CONFIG), "--init", str(SIM / "groundtruth.csv"),
            "--to", "+2", "--out", str(tmp_path / "x.tum")]
    assert cli.main(argv + ["--quiet"]) == 0
    assert installed == []
    assert cli.main(argv) == 0
    assert len(installed) == 1
    capsys.readouterr()


def _percentages(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"propagating\s+([\d.]+)%", text)]


def test_progress_bar_redraws_and_stays_off_without_a_terminal():
    tty = _Tty()
    bar = cli.ProgressBar(enabled=True, stream=tty, min_interval=0.0)
    for f in (None, 0.1, 0.3, 0.3, 0.6, 1.0):
        bar.update(f)
    bar.close()
    shown = _percentages(tty.getvalue())
    assert shown[-1] == 100.0 and {10.0, 30.0, 60.0} <= set(shown)
    assert shown == sorted(shown)
    for stream, enabled in ((io.StringIO(), True), (_Tty(), False)):  # not a terminal; --quiet
        bar = cli.ProgressBar(enabled=enabled, stream=stream, min_interval=0.0)
        bar.update(0.5)
        bar.close()
        assert stream.getvalue() == ""


def test_cli_progress_moves_during_a_long_propagation(tmp_path, monkeypatch):
    """Several blocks and no --to: the bar follows the propagated time, not the reader, which runs
    ahead (it sat at 100 % from the first blocks)."""
    monkeypatch.setattr(cli.propagate, "_BLOCK", 500)  # 6001 samples: 12 blocks
    fracs = []
    orig = cli.ProgressBar.update
    monkeypatch.setattr(cli.ProgressBar, "update", lambda self, f: (fracs.append(f), orig(self, f))[1])
    monkeypatch.setattr(cli.ProgressBar, "__init__", lambda self, enabled, label="propagating", stream=None,
                        min_interval=0.1, _i=cli.ProgressBar.__init__: _i(self, enabled, label, tty, 0.0))
    tty = _Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    code = cli.main(["propagate", str(SIM / "imu0.csv"), "--config", str(CONFIG), "--init", str(SIM / "groundtruth.csv"),
                     "--out", str(tmp_path / "x.tum")])
    monkeypatch.setattr(sys, "stderr", sys.__stderr__)
    assert code == 0
    assert len(fracs) >= 10 and None not in fracs
    assert fracs == sorted(fracs) and fracs[-1] == pytest.approx(1.0)
    inner = [f for f in fracs if 0.0 < f < 1.0]
    assert len(inner) >= 8 and max(np.diff([0.0] + fracs)) < 0.2  # even steps, no jump to the end
    assert len(set(_percentages(tty.getvalue()))) > 3  # the bar was redrawn as it moved
