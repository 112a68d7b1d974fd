"""Start-up of the ``eskf`` process: numba without its BLAS probe, the garbage collector.

Both are confined to the command line (the library never touches ``sys.modules`` or the
collector) and tested (``tests/test_cli.py``).
"""

from __future__ import annotations

import sys


def _import_numba_without_blas_probe() -> None:
    """Import numba for this process without its import-time BLAS probe.

    ``numba.np.arraymath`` checks at import whether ``scipy.linalg.cython_blas`` imports, which
    imports ``scipy.linalg`` (~0.15-0.2 s here, about a tenth of an hour-long ``eskf propagate``);
    eskf's compiled code calls no BLAS, and nothing else in this process needs scipy.linalg at that
    point. The probe is made to fail (``scipy.linalg`` maps to None for the duration of the import,
    then is removed again, so later imports of scipy.linalg work normally); numba then compiles
    ``np.correlate``/``np.convolve`` without BLAS, its only use of the probe. Only the CLI does this:
    the library never touches ``sys.modules``. No-op when numba or scipy.linalg is already imported
    or numba is missing.
    """
    if "numba" in sys.modules or "scipy.linalg" in sys.modules:
        return
    sys.modules["scipy.linalg"] = None  # type: ignore[assignment]  (import of it raises ImportError)
    try:
        import numba.np.arraymath  # noqa: F401
    except ImportError:
        pass  # numba missing: the readers and the propagator fall back to numpy
    finally:
        if sys.modules.get("scipy.linalg", 0) is None:
            del sys.modules["scipy.linalg"]


def _collector_after_startup() -> None:
    """Under :func:`console_main` (collector off): freeze the start-up objects, collector back on.

    Called once a command has loaded what it needs, before its main loop: a long run must not
    depend on creating no reference cycles (an hour measured the same peak RSS either way), and
    with the start-up objects frozen its collections cost next to nothing.
    """
    import gc

    if not gc.isenabled():
        gc.freeze()
        gc.enable()
