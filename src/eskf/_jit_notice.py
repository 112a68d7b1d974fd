"""A one-line notice when numba compiles one of eskf's kernels (not when it loads it from the cache).

numba compiles eskf's kernels (:mod:`eskf._kernels.call`, :mod:`eskf._kernels.propagation`, :mod:`eskf._kernels.prep`,
:mod:`eskf.io._fastio`) the first time they are used on a machine and caches them on disk; the
first run is silent for that time otherwise. :class:`CompileNotice` listens to numba's
``numba:compile`` event, which numba fires only for a real compile (after a cache miss), and
writes one line at the first compile of an eskf function in the process. The CLI installs it
(not with ``--quiet``).

numba is imported only by :meth:`CompileNotice.install` (``import eskf`` stays numba-free).
"""

from __future__ import annotations

import os
import sys
import threading

__all__ = ["CompileNotice", "describe"]

# what compiles first, in the words of the notice, and roughly how long the first-run compile of
# that path takes on the 2-core development machine (scripts/bench_cold_start.py, quiet machine):
# the CLI compiles the I/O helpers first on a fresh cache, with the local-frame kernel compiled in a
# second process meanwhile (eskf._warmup); a library user's first propagation compiles the kernel
# in one process; the generic kernel is a first ECEF run's
_WHAT = {
    "io": ("the text I/O and propagation kernels", 15),
    "local": ("the propagation kernel", 25),
    "generic": ("the generic propagation kernel (ECEF / WGS-84, taylorN, per-axis noise)", 20),
}


def describe(module: str, name: str) -> str | None:
    """The notice's group (``"io"``, ``"local"``, ``"generic"``) of an eskf function, else None."""
    if module == "eskf.io._fastio":
        return "io"
    if module in ("eskf._kernels.propagation", "eskf._kernels.call", "eskf._kernels.prep"):
        return "generic" if name in ("_run_generic", "predict_kernel") else "local"
    return None


def _cache_dir(dispatcher) -> str:
    """Where numba caches the dispatcher's compiled code (``NUMBA_CACHE_DIR`` when set)."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        return root
    path = getattr(getattr(dispatcher, "_cache", None), "cache_path", None)
    return str(path) if path else "numba's cache directory"


class CompileNotice:
    """Write one line to ``stream`` at the first compile of an eskf kernel in this process.

    Parameters
    ----------
    stream : file-like, optional
        Where the line goes (default ``sys.stderr`` at the time of the compile).
    prefix : str
        Start of the line.
    """

    def __init__(self, stream=None, prefix: str = "eskf: "):
        self.stream = stream
        self.prefix = prefix
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._listener = None

    def message(self, group: str, cache_dir: str) -> str:
        what, seconds = _WHAT[group]
        return (f"{self.prefix}compiling {what} with numba (once: cached in {cache_dir} for later runs; "
                f"~{seconds} s on a 2-core machine)")

    def on_compile_start(self, module: str, name: str, dispatcher=None) -> None:
        """Called at the start of a numba compile; writes the line the first time for eskf code."""
        group = describe(module, name)
        if group is None:
            return
        with self._lock:
            if self.lines:
                return
            line = self.message(group, _cache_dir(dispatcher))
            self.lines.append(line)
        stream = self.stream if self.stream is not None else sys.stderr
        if "tqdm" in sys.modules:  # above a progress bar that may be on the screen
            sys.modules["tqdm"].tqdm.write(line, file=stream)
        else:
            stream.write(line + "\n")
        stream.flush()

    def install(self) -> CompileNotice:
        """Listen to numba's compile events (imports numba); a no-op without numba."""
        try:
            from numba.core import event
        except ImportError:
            return self
        notice = self

        class _Listener(event.Listener):
            def on_start(self, ev):
                disp = ev.data.get("dispatcher")
                fn = getattr(disp, "py_func", None)
                if fn is not None:
                    notice.on_compile_start(getattr(fn, "__module__", ""), fn.__name__, disp)

            def on_end(self, ev):
                pass

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        return self

    def uninstall(self) -> None:
        """Stop listening (the CLI calls it when the command ends)."""
        if self._listener is not None:
            from numba.core import event

            event.unregister("numba:compile", self._listener)
            self._listener = None

    def __enter__(self) -> CompileNotice:
        return self.install()

    def __exit__(self, *exc) -> None:
        self.uninstall()
