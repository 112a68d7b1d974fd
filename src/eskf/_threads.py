"""Keep small-matrix BLAS work single-threaded.

With OpenBLAS' default threading a 30×30 ``expm`` costs ~2 ms instead of ~65 µs as soon as the other
core is busy (measured on the 2-core development machine). The propagator and the update run their
loops inside :func:`single_threaded_blas`, which limits every loaded BLAS to one thread for the
duration of the call and restores the previous setting afterwards (~25 µs per call).
Set ``ESKF_BLAS_THREADS=keep`` to leave BLAS threading alone.
"""

from __future__ import annotations

import contextlib
import os

_controller = None


def single_threaded_blas():
    """Context manager limiting BLAS to one thread (no-op if threadpoolctl is unavailable)."""
    global _controller
    if os.environ.get("ESKF_BLAS_THREADS", "") == "keep":
        return contextlib.nullcontext()
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - threadpoolctl is a dependency
            return contextlib.nullcontext()
        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")
