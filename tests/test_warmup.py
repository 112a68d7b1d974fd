"""The CLI's two-process first-run compile (eskf._warmup): the signatures the child compiles are the
ones the call looks up, the cache check, and the child's end in every case (done, failed, too slow,
interrupted, parent killed). The cold end-to-end run is scripts/bench_cold_start.py's (it checks that
the parent loads the child's kernel from the cache)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("numba")

from eskf import _warmup, cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "sim_figure8"
CONFIG = ROOT / "configs" / "sim_figure8.yaml"


def _prop():
    from eskf.config import load_config

    return load_config(CONFIG).propagator()


def test_child_signature_is_what_propagate_call_passes():
    """numba's typing of propagate_call (the CLI's signature) calls _run_local and the parent group with
    exactly the warmup's argument types: the child's compile is the specialisation the parent loads."""
    from numba.core import compiler, ir, typed_passes
    from numba.core.registry import cpu_target

    from eskf._kernels import call as _fast_call

    sigs = _warmup.signatures()
    interp = compiler.run_frontend(_fast_call.propagate_call.py_func)
    tctx, cctx = cpu_target.typing_context, cpu_target.target_context
    tctx.refresh()
    cctx.refresh()
    res = typed_passes.type_inference_stage(tctx, cctx, interp, sigs[("eskf._kernels.call", "propagate_call")], None)
    called = {}
    for block in interp.blocks.values():
        for inst in block.body:
            if isinstance(inst, ir.Assign) and isinstance(inst.value, ir.Expr) and inst.value.op == "call":
                disp = getattr(res.typemap[inst.value.func.name], "dispatcher", None)
                if disp is not None:
                    called[(disp.py_func.__module__, disp.py_func.__name__)] = tuple(res.calltypes[inst.value].args)
    assert ("eskf._kernels.propagation", "_run_local") in called
    for key, args in called.items():
        assert sigs[key] == args, key
    assert {k for k in _warmup.PARENT_GROUP if k[0] == "eskf._kernels.call"} == set(called) - {("eskf._kernels.propagation", "_run_local")}


def test_signatures_are_the_ones_the_cli_compiles(tmp_path):
    """A CLI run (in this process) uses the call and the text kernels with exactly the warmup's
    signature (no other, e.g. layout-variant, specialisation is added)."""
    from eskf._kernels import call as _fast_call
    from eskf.io import _fastio

    sigs = _warmup.signatures()
    disps = {("eskf._kernels.call", "propagate_call"): _fast_call.propagate_call,
             ("eskf.io._fastio", "parse_rows"): _fastio.parse_rows,
             ("eskf.io._fastio", "format_fixed_rows"): _fastio.format_fixed_rows}
    before = {key: set(d.signatures) for key, d in disps.items()}
    argv = ["propagate", str(SIM / "imu0.csv"), "--config", str(CONFIG), "--init", str(SIM / "groundtruth.csv"),
            "--to", "+2", "--out", str(tmp_path / "x.tum"), "--quiet"]
    assert cli.main(argv) == 0
    for key, disp in disps.items():
        assert sigs[key] in disp.signatures, key
        assert set(disp.signatures) - before[key] <= {sigs[key]}, key
        assert _warmup.is_cached(disp, sigs[key])  # compiled or loaded here: in the cache now


def test_is_cached_false_on_an_empty_cache(tmp_path):
    code = ("from eskf import _warmup; from eskf._kernels import propagation as _fast; k = ('eskf._kernels.propagation', '_run_local'); "
            "print(_warmup.is_cached(_fast._run_local, _warmup.signatures()[k]))")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


@pytest.fixture
def cold(monkeypatch):
    """compile_in_parallel as on a cold cache, with nothing to compile in the parent."""
    monkeypatch.setattr(_warmup, "is_cached", lambda disp, sig: False)
    monkeypatch.setattr(_warmup, "PARENT_GROUP", ())
    monkeypatch.setattr(_warmup, "_usable_cpus", lambda: 2)
    monkeypatch.delenv("ESKF_PARALLEL_COMPILE", raising=False)
    children = []

    def start(code):
        def _start():
            children.append(subprocess.Popen([sys.executable, "-c", code]))
            return children[-1]
        monkeypatch.setattr(_warmup, "_start_child", _start)
        return children

    return start


def test_failed_child_is_waited_for_and_the_parent_goes_on(cold):
    children = cold("import sys; sys.exit(3)")
    _warmup.compile_in_parallel(_prop())
    assert len(children) == 1 and children[0].returncode == 3


def test_slow_child_is_killed_at_the_timeout(cold, monkeypatch):
    monkeypatch.setattr(_warmup, "TIMEOUT_S", 0.3)
    children = cold("import time; time.sleep(60)")
    t0 = time.perf_counter()
    _warmup.compile_in_parallel(_prop())
    assert time.perf_counter() - t0 < 10
    assert children[0].returncode is not None  # killed and reaped


def test_interrupt_kills_the_child(cold, monkeypatch):
    """Ctrl-C (or a signal the CLI turns into KeyboardInterrupt) while the parent compiles."""
    children = cold("import time; time.sleep(60)")

    class Interrupted:
        def compile(self, sig):
            raise KeyboardInterrupt

    monkeypatch.setattr(_warmup, "PARENT_GROUP", (("eskf.io._fastio", "parse_rows"),))
    monkeypatch.setattr(_warmup, "_dispatcher", lambda key: Interrupted())
    with pytest.raises(KeyboardInterrupt):
        _warmup.compile_in_parallel(_prop())
    assert children[0].returncode == -signal.SIGKILL


def test_a_failing_parent_compile_does_not_stop_the_cli(cold, monkeypatch):
    """A signature out of date (numba raises while compiling it): left to numba's compile on first use."""
    children = cold("pass")

    class Stale:
        def compile(self, sig):
            raise TypeError("no such signature")

    monkeypatch.setattr(_warmup, "PARENT_GROUP", (("eskf.io._fastio", "parse_rows"),) * 2)
    monkeypatch.setattr(_warmup, "_dispatcher", lambda key: Stale())
    _warmup.compile_in_parallel(_prop())
    assert children[0].returncode == 0


def test_no_child_for_a_warm_cache_ecef_or_opt_out(monkeypatch, tmp_path):
    started = []
    monkeypatch.setattr(_warmup, "_start_child", lambda: started.append(1))
    monkeypatch.setattr(_warmup, "_usable_cpus", lambda: 2)
    cached = []
    monkeypatch.setattr(_warmup, "is_cached", lambda disp, sig: cached.append(disp.py_func.__name__) or True)
    _warmup.compile_in_parallel(_prop())
    assert cached == ["propagate_call"]  # one index read when the call is in the cache
    monkeypatch.setattr(_warmup, "is_cached", lambda disp, sig: False)
    monkeypatch.setenv("ESKF_PARALLEL_COMPILE", "0")
    _warmup.compile_in_parallel(_prop())
    monkeypatch.delenv("ESKF_PARALLEL_COMPILE")
    from eskf.config import load_config

    text = CONFIG.read_text().replace("frame: local", "frame: ecef").replace("gravity: [0.0, 0.0, -9.81]",
                                                                          "gravity: wgs84")
    assert "ecef" in text
    ecef = tmp_path / "ecef.yaml"
    ecef.write_text(text)
    _warmup.compile_in_parallel(load_config(ecef).propagator())  # the generic kernel: not this path
    assert started == []


def test_forked_child_exit_codes():
    assert _warmup._fork(lambda: None).wait(timeout=30) == 0

    def fails():
        raise RuntimeError("compile failed")

    assert _warmup._fork(fails).wait(timeout=30) == 1
    slow = _warmup._fork(lambda: time.sleep(60))
    with pytest.raises(subprocess.TimeoutExpired):
        slow.wait(timeout=0.2)
    slow.kill()
    assert slow.wait(timeout=30) == -signal.SIGKILL


# a parent that starts a child (forked or a new interpreter) that would sleep for a minute
_ORPHAN = """
import sys, time
from eskf import _warmup
if sys.argv[1] == "fork":
    child = _warmup._fork(lambda: time.sleep(60))
else:
    _warmup._CHILD_CODE = ("import sys, time; sys.path.insert(0, sys.argv[1]); from eskf._warmup import _die_with_parent; "
                           "_die_with_parent(int(sys.argv[2])); time.sleep(60)")
    import threading
    threading.Thread(target=time.sleep, args=(60,), daemon=True).start()  # a thread: no fork
    child = _warmup._start_child()
print(child.pid, flush=True)
time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return "\nState:\tZ" not in f.read()
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", ["fork", "interpreter"])
def test_child_dies_with_a_killed_parent(how):
    parent = subprocess.Popen([sys.executable, "-c", _ORPHAN, how], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(parent.stdout.readline())
        time.sleep(1.0)  # the child armed its death signal
        assert _alive(pid)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 5
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(pid)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
