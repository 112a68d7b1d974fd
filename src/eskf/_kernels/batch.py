"""Compiled kernels of :func:`eskf.batch.propagate_batch`: B propagations in one call (numba).

Imported lazily by :mod:`eskf.batch` on the first batched propagation, so neither ``import eskf``
nor the CLI's first run compiles anything here. Each run is exactly what one
:meth:`eskf.propagator.Propagator.propagate` call computes on the compiled path: the compiled
preparation (:func:`eskf._kernels.prep.prepare_nodes`), then the closed-form local kernel
(:func:`eskf._kernels.propagation._run_local`) or the generic series (:func:`eskf._kernels.propagation._run_generic`), the same
functions with the same argument types, so the results agree with the per-run calls to rounding
(measured: ~1e-16 relative, the same functions compiled in another unit).

Names used from the single-run modules (the only coupling): ``eskf._kernels.propagation._run_local``,
``eskf._kernels.propagation._run_generic``; ``eskf._kernels.prep.prepare_nodes``, ``eskf._kernels.prep.OK``.

Two drivers per kernel:

* ``*_range(lo, hi, ...)``: the runs ``lo … hi-1``, serially, without the GIL (``nogil=True``);
  :mod:`eskf.batch` calls it from a few Python threads over contiguous chunks of B (safe to call
  from several threads at once, e.g. under Dask's threaded workers).
* ``*_prange(...)``: all runs in one call with ``parallel=True`` / ``prange`` over B (numba's
  threading layer; :mod:`eskf.batch` enters it under a process-wide lock, see
  ``eskf.batch.propagate_batch(mode=...)``).

Memory: per run the nodes and inputs of that run (O(N), freed after it) and its 15×15 blocks; the
outputs are ``X (B, 16)`` and ``P (B, 15, 15)``. Nothing of size B × N × 15 × 15.

Packed arguments:

``X (B, 16)``
    Initial states ``[q (JPL xyzw), bg, v, ba, p]``; ``Xo`` the same at ``t_end`` (``q4 >= 0``).
``P (Bp, 15, 15)``
    Initial covariances, ``Bp`` = 1 (shared) or B; ``Po (B, 15, 15)`` the results.
``st (B, 4) int64``
    Per run: ``[status (eskf._kernels.prep codes, 0 = OK), index of the offending sample, number of
    gaps, Cholesky of the final P succeeded (1/0)]``.
``fpar (13,)``
    ``[qc (12), gap threshold]``; ``gvec``, ``wG``, ``gpar`` (3,) as :func:`eskf._kernels.propagation.frame_params`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .call import _cholesky_ok
from .prep import OK, prepare_nodes
from .propagation import _run_generic, _run_local

__all__ = ["local_range", "local_prange", "generic_range", "generic_prange"]


@njit(cache=True, nogil=True)
def _begin(b, t, W, A, X, P, fpar, t0, t_end, lim, model, st):
    """Run ``b``'s nodes and working state: ``(ok, tau, U0, Um, U1, q, bg, v, ba, p, Pw, qc)``."""
    oi = np.zeros(6, dtype=np.int64)
    of = np.zeros(1)
    tau, U0, Um, U1 = prepare_nodes(t, W[b], A[b], t0, t_end, model, lim, fpar[12], oi, of)
    st[b, 0] = oi[0]
    st[b, 1] = oi[1]
    st[b, 2] = oi[4]
    st[b, 3] = 0
    q = np.empty(4)
    bg = np.empty(3)
    v = np.empty(3)
    ba = np.empty(3)
    p = np.empty(3)
    for i in range(4):
        q[i] = X[b, i]
    for i in range(3):
        bg[i] = X[b, 4 + i]
        v[i] = X[b, 7 + i]
        ba[i] = X[b, 10 + i]
        p[i] = X[b, 13 + i]
    Pw = np.empty((15, 15))
    bp = np.int64(0)
    if P.shape[0] > 1:
        bp = b
    for i in range(15):
        for j in range(15):
            Pw[i, j] = P[bp, i, j]
    return oi[0] == OK, tau, U0, Um, U1, q, bg, v, ba, p, Pw, fpar[0:12].copy()


@njit(cache=True, nogil=True)
def _end(b, q, bg, v, ba, p, Pw, Xo, Po, st):
    """Run ``b``'s state (``q4 >= 0``, NominalState's sign) and P into the outputs, and its health."""
    sgn = -1.0 if q[3] < 0.0 else 1.0
    for i in range(4):
        Xo[b, i] = sgn * q[i]
    for i in range(3):
        Xo[b, 4 + i] = bg[i]
        Xo[b, 7 + i] = v[i]
        Xo[b, 10 + i] = ba[i]
        Xo[b, 13 + i] = p[i]
    for i in range(15):
        for j in range(15):
            Po[b, i, j] = Pw[i, j]
    st[b, 3] = 1 if _cholesky_ok(Pw, np.zeros(Pw.shape)) else 0


# one call per run (not inlined into the drivers: numba's parfor lowering mis-hoisted the inlined
# allocations); one function per kernel, so a first local call never compiles the generic series
@njit(cache=True, nogil=True)
def _one_local(b, t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold, Xo, Po, st):
    """Run ``b`` with the closed-form local kernel."""
    ok, tau, U0, Um, U1, q, bg, v, ba, p, Pw, qc = _begin(b, t, W, A, X, P, fpar, t0, t_end, lim, model, st)
    if not ok:
        return
    e2 = np.empty((0, 3))
    _run_local(tau, U0, Um, U1, q, v, p, bg, ba, Pw, qc, wG, gvec, gpar, method, hold, 0,
               np.empty((0, 4)), e2, e2, np.empty((0, 15)), np.empty((0, 15, 15)))
    _end(b, q, bg, v, ba, p, Pw, Xo, Po, st)


@njit(cache=True, nogil=True)
def _one_generic(b, t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold, rotating,
                 gmode, phi_order, Xo, Po, st):
    """Run ``b`` with the generic series kernel (inputs C-contiguous, as the single-run path passes them)."""
    ok, tau, U0, Um, U1, q, bg, v, ba, p, Pw, qc = _begin(b, t, W, A, X, P, fpar, t0, t_end, lim, model, st)
    if not ok:
        return
    e2 = np.empty((0, 3))
    _run_generic(tau.copy(), U0.copy(), Um.copy(), U1.copy(), q, v, p, bg, ba, Pw, qc, wG, rotating, gmode,
                 gvec, gpar, method, hold, phi_order, 0, np.empty((0, 4)), e2, e2, np.empty((0, 15)),
                 np.empty((0, 15, 15)))
    _end(b, q, bg, v, ba, p, Pw, Xo, Po, st)


@njit(cache=True, nogil=True)
def local_range(lo, hi, t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold,
                Xo, Po, st):
    """Runs ``lo … hi-1`` with the closed-form local kernel (serial, GIL released)."""
    for b in range(lo, hi):
        _one_local(b, t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold, Xo, Po, st)


@njit(cache=True, nogil=True, parallel=True)
def local_prange(t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold, Xo, Po, st):
    """All runs with the closed-form local kernel, ``prange`` over B."""
    for b in prange(X.shape[0]):
        _one_local(np.int64(b), t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold, Xo, Po,
                   st)


@njit(cache=True, nogil=True)
def generic_range(lo, hi, t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold,
                  rotating, gmode, phi_order, Xo, Po, st):
    """Runs ``lo … hi-1`` with the generic series kernel (any supported frame; GIL released)."""
    for b in range(lo, hi):
        _one_generic(b, t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold, rotating,
                     gmode, phi_order, Xo, Po, st)


@njit(cache=True, nogil=True, parallel=True)
def generic_prange(t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold,
                   rotating, gmode, phi_order, Xo, Po, st):
    """All runs with the generic series kernel, ``prange`` over B."""
    for b in prange(X.shape[0]):
        _one_generic(np.int64(b), t, W, A, X, P, fpar, wG, gvec, gpar, t0, t_end, lim, model, method, hold,
                     rotating, gmode, phi_order, Xo, Po, st)


def _cache_follows_callees() -> None:
    """Make the on-disk cache of this module's kernels depend on ``eskf._kernels.propagation``, ``_fast_prep`` and
    ``_fast_call`` (its Cholesky check).

    numba keys a cached function by its own source file only, and these kernels compile the
    single-run kernels into theirs: after an edit there numba would silently load the old code.
    The SHA-256 of those sources is joined to each dispatcher's cache stamp (numba's cache
    internals ``_cache._cache_file._source_stamp``; where they differ nothing changes).
    """
    import hashlib
    from pathlib import Path

    from . import call as _fast_call
    from . import prep as _fast_prep
    from . import propagation as _fast

    stamp = tuple(hashlib.sha256(Path(m.__file__).read_bytes()).digest() for m in (_fast, _fast_prep, _fast_call))
    for obj in (local_range, local_prange, generic_range, generic_prange):
        cache_file = getattr(getattr(obj, "_cache", None), "_cache_file", None)
        if cache_file is not None and hasattr(cache_file, "_source_stamp"):
            cache_file._source_stamp = (cache_file._source_stamp, stamp)


_cache_follows_callees()
