"""First-run compile of the CLI's local-frame propagation on both cores (numba, cold cache only).

On a cold numba cache ``eskf propagate`` spends nearly all of its first run compiling, on one
core: about half in the closed-form kernel :func:`eskf._kernels.propagation._run_local` (with its callees), the
rest in the text reader and writer (:mod:`eskf.io._fastio`), the call's preparation and finish
(:mod:`eskf._kernels.call`, :mod:`eskf._kernels.prep`) and :func:`eskf._kernels.call.propagate_call`, whose
typing needs ``_run_local``'s. :func:`compile_in_parallel` splits that work in two when the cache
holds neither ``propagate_call`` nor ``_run_local`` for the signatures the CLI uses:

* one child process compiles ``_run_local`` into the numba cache (``cache=True``: the cache
  directory of this process, ``NUMBA_CACHE_DIR`` included). On Linux it is a fork of this process
  (numba and the kernels are imported already) when no other thread runs, else a new interpreter;
* meanwhile this process compiles the other group (:data:`PARENT_GROUP`), then waits for the
  child. ``propagate_call``'s typing then finds ``_run_local`` in the cache (a load, not a second
  compile: the signature compiled by the child is the exact argument types ``propagate_call``
  passes, checked by tests/test_first_run.py).

Nothing else changes: when the child fails, is killed or takes longer than :data:`TIMEOUT_S`,
this process compiles ``_run_local`` itself (numba's usual cache miss), so the result is the same
and nothing hangs. The child is killed when this process is interrupted (Ctrl-C, or a signal the
CLI turns into one) and, on Linux, dies with it (``PR_SET_PDEATHSIG``; elsewhere it polls its
parent). It writes nothing but numba's cache files and prints nothing (stdout/stderr to
``/dev/null``). ``ESKF_PARALLEL_COMPILE=0`` turns this off (the single-process compile of before).

The cache check reads one index file per dispatcher (numba's cache internals
``Dispatcher._cache._index_key`` and ``._cache_file._load_index``, numba 0.60-0.68); where they
differ the check says "cached" and numba's own behaviour stays.
"""

from __future__ import annotations

import os
import subprocess
import sys

__all__ = ["compile_in_parallel", "signatures", "PARENT_GROUP", "TIMEOUT_S"]

#: the longest wait for the child [s] (its compile takes ~13 s of CPU; a loaded machine triples it)
TIMEOUT_S = 300.0

#: what this process compiles while the child compiles ``_run_local`` (module, function): the rest
#: of the README command's compile
PARENT_GROUP = (
    ("eskf.io._fastio", "parse_rows"),
    ("eskf.io._fastio", "format_fixed_rows"),
    ("eskf._kernels.call", "_prepare"),
    ("eskf._kernels.call", "finish_call"),
    ("eskf._kernels.call", "_pack"),
    ("eskf._kernels.call", "_unpack"),
)

_CHILD_CODE = "import sys; sys.path.insert(0, sys.argv[1]); from eskf._warmup import _child_main; _child_main()"


def signatures() -> dict:
    """``{(module, function): argument types}`` of the compiled functions the CLI's local-frame
    propagation calls: tuples of numba types, exactly what numba's typing passes (``dispatcher.
    compile(tuple)`` then caches the very specialisation the caller looks up). Imports numba."""
    from numba.core import types as nt

    f8, i8, b1 = nt.float64, nt.int64, nt.boolean
    A1, A2, A3 = (nt.Array(f8, n, "C") for n in (1, 2, 3))
    R1 = nt.Array(f8, 1, "C", readonly=True)  # the state's read-only arrays (NominalState)
    I1 = nt.Array(i8, 1, "C")
    return {
        ("eskf._kernels.propagation", "_run_local"): (A1, A2, A2, A2, A1, A1, A1, A1, A1, A2, A1, A1, A1, A1, i8, b1, i8,
                                       A2, A2, A2, A2, A3),
        ("eskf._kernels.call", "propagate_call"): (A1, A2, A2, R1, R1, R1, R1, R1, A2, A1, I1, f8,
                                                 f8, f8, A1, A2, b1, A1, A2, A2, A2, A2, A3),
        ("eskf._kernels.call", "_prepare"): (A1, A2, A2, f8, f8, f8, i8, f8, b1, A1),
        ("eskf._kernels.call", "finish_call"): (A1, A2, A2, A2, A2, A1, A1, A1, A1, A2, b1),
        ("eskf._kernels.call", "_pack"): (R1, R1, R1, R1, R1, A1),
        ("eskf._kernels.call", "_unpack"): (A1, A1),
        # the text reader (a read-only byte buffer) and the fixed-point writer
        ("eskf.io._fastio", "parse_rows"): (nt.Array(nt.uint8, 1, "C", readonly=True), i8, i8, i8, i8, i8, I1, i8,
                                            I1, A2, I1, i8, i8),
        ("eskf.io._fastio", "format_fixed_rows"): (I1, A2, I1, i8, nt.Array(nt.uint8, 1, "C")),
    }


def _dispatcher(key):
    import importlib

    return getattr(importlib.import_module(key[0]), key[1])


def is_cached(dispatcher, sig) -> bool:
    """True when numba's on-disk cache holds ``dispatcher`` for the argument types ``sig`` (or when
    this cannot be told: numba's internals differ, no cache)."""
    try:
        cache = dispatcher._cache
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # numba's internals differ or the index is unreadable: numba decides
        return True


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover  (not Linux)
        return os.cpu_count() or 1


def compile_in_parallel(prop) -> None:
    """Compile the CLI's local-frame propagation on two cores when the numba cache is cold.

    A no-op (one or two index-file reads) when the cache holds the compiled call, when ``prop`` does
    not take the one-call local-frame path (ECEF, per-axis gyro noise, ``taylorN``, reference
    backend: nothing is started), on a single usable core, or with ``ESKF_PARALLEL_COMPILE=0``.
    Otherwise returns once both groups are compiled (see the module docstring).

    Parameters
    ----------
    prop : eskf.propagator.Propagator
        The propagator the command will run.
    """
    if os.environ.get("ESKF_PARALLEL_COMPILE", "1") == "0" or _usable_cpus() < 2:
        return
    try:
        if not prop._fast_params() or not prop._call:  # imports numba and the kernels
            return
    except Exception:  # the propagation reports it
        return
    try:
        sigs = signatures()
        call, run_local = ("eskf._kernels.call", "propagate_call"), ("eskf._kernels.propagation", "_run_local")
        if is_cached(_dispatcher(call), sigs[call]) or is_cached(_dispatcher(run_local), sigs[run_local]):
            return
    except Exception:  # numba's types differ: numba's own compile on first use
        return
    child = _start_child()
    try:
        for key in PARENT_GROUP:
            try:
                _dispatcher(key).compile(sigs[key])
            except Exception:  # e.g. a signature out of date: compiled (or reported) on first use
                pass
        if child is not None:
            try:
                child.wait(timeout=TIMEOUT_S)
            except subprocess.TimeoutExpired:
                pass  # killed below; propagate_call compiles _run_local itself
    finally:
        if child is not None and child.poll() is None:
            child.kill()
            child.wait()


def _start_child():
    """The child compiling ``_run_local`` (None if it cannot be started): a fork of this process on
    Linux when it runs no other thread (numba, numpy and the kernels' modules are already imported:
    ~1 s less on the critical path than a new interpreter), else a new interpreter."""
    import threading

    if sys.platform.startswith("linux") and threading.active_count() == 1:
        try:
            return _fork(_compile_child_group)
        except OSError:
            pass
    pkg_parent = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        return subprocess.Popen(
            [sys.executable, "-c", _CHILD_CODE, pkg_parent, str(os.getpid())],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, close_fds=True,
        )
    except OSError:
        return None


class _Forked:
    """A forked child with the part of :class:`subprocess.Popen`'s interface used here."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode = None

    def poll(self):
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout=None):
        import time

        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if end is not None and time.monotonic() > end:
                raise subprocess.TimeoutExpired("compile child", timeout)
            time.sleep(0.02)
        return self.returncode

    def kill(self):
        if self.returncode is None:
            try:
                os.kill(self.pid, 9)
            except ProcessLookupError:  # pragma: no cover  (already ended)
                pass


def _fork(target) -> _Forked:
    """Run ``target()`` in a forked child (stdio on ``/dev/null``, ends with this process); the child
    exits with 0 when it returns, 1 when it raises, never returning into the caller's code."""
    ppid = os.getpid()
    pid = os.fork()
    if pid:
        return _Forked(pid)
    code = 1
    try:
        null = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):
            os.dup2(null, fd)
        _die_with_parent(ppid)
        target()
        code = 0
    except BaseException:  # noqa: BLE001  (the parent compiles what the child did not)
        pass
    finally:
        os._exit(code)


def _die_with_parent(ppid: int) -> None:
    """End this process when ``ppid`` ends: ``PR_SET_PDEATHSIG`` on Linux, else a polling thread."""
    import signal
    import threading
    import time

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover  (not Linux)
        pass

    def watch():
        while True:
            if os.getppid() != ppid:
                os._exit(1)
            time.sleep(0.5)

    if os.getppid() != ppid:  # the parent ended before the death signal was armed
        os._exit(1)
    threading.Thread(target=watch, daemon=True).start()


def _compile_child_group() -> None:
    """Compile ``_run_local`` for the CLI's signature (into the numba cache)."""
    key = ("eskf._kernels.propagation", "_run_local")
    _dispatcher(key).compile(signatures()[key])


def _child_main() -> None:
    """The child as a new interpreter (no fork): :func:`_compile_child_group`, then exit."""
    _die_with_parent(int(sys.argv[2]))
    # numba's import-time BLAS probe imports scipy.linalg (~0.2 s here, on the critical path);
    # the kernel calls no BLAS (as the CLI's own import of numba, eskf.cli)
    sys.modules["scipy.linalg"] = None  # type: ignore[assignment]
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        if sys.modules.get("scipy.linalg", 0) is None:
            del sys.modules["scipy.linalg"]
    _compile_child_group()
