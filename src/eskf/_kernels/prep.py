"""Compiled preparation of one propagation call: validation, nodes and interpolated inputs.

The same computation as :func:`eskf.propagator.prepare_samples`, :meth:`Propagator.nodes` and
:func:`eskf.propagator.interpolate_samples` (which stay the reference), in one numba function, so
that a VIO call with ~10 samples costs microseconds instead of ~150 µs of numpy overhead.
Imported lazily by :mod:`eskf.propagator` together with the kernel.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["prepare_nodes", "MODEL_IDS"]

MODEL_IDS = {"cubic": 0, "linear": 1, "hold": 2}

# status codes (returned in out_int[0]); the index of the offending sample is in out_int[1]
OK, NOT_FINITE, BACKWARDS, COVERAGE, BEFORE_STATE, EMPTY = 0, 1, 2, 3, 4, 5


@njit(cache=True, forceinline=True)
def _last_at_or_before(tk, n, x):
    """Largest index j with ``tk[j] <= x`` (``-1`` if none), by bisection."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if tk[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


@njit(cache=True, forceinline=True)
def _interp(tk, uk, n, x, model, out):
    """Interpolate the kept samples (tk (n,), uk (n, 6)) at x (clamped), into out (6,)."""
    if n == 1:
        for c in range(6):
            out[c] = uk[0, c]
        return
    if x < tk[0]:
        x = tk[0]
    elif x > tk[n - 1]:
        x = tk[n - 1]
    _interp_in(tk, uk, n, x, _last_at_or_before(tk, n, x), model, out)


@njit(cache=True, forceinline=True)
def _interp_in(tk, uk, n, x, j, model, out):
    """:func:`_interp` for ``tk[0] <= x <= tk[n-1]`` with ``j`` the last index with ``tk[j] <= x``."""
    if j < 0:
        j = 0
    if j > n - 2:
        j = n - 2
    if model == 1 or n < 4:
        w = (x - tk[j]) / (tk[j + 1] - tk[j])
        for c in range(6):
            out[c] = (1.0 - w) * uk[j, c] + w * uk[j + 1, c]
        return
    s = j - 1
    if s < 0:
        s = 0
    if s > n - 4:
        s = n - 4
    for c in range(6):
        out[c] = 0.0
    for i in range(4):
        num = 1.0
        den = 1.0
        for m in range(4):
            if m != i:
                num = num * (x - tk[s + m])
                den = den * (tk[s + i] - tk[s + m])
        li = num / den  # same operation order as eskf.propagator.interpolate_samples
        for c in range(6):
            out[c] += li * uk[s + i, c]


@njit(cache=True)
def _empty_nodes():
    """The four empty arrays returned with a non-OK status."""
    e2 = np.empty((0, 6))
    return np.empty(0), e2, e2, e2


@njit(cache=True)
def prepare_nodes(t, w, a, t0, t_end, model, lim, gap_threshold, out_int, out_float):
    """Validate samples and build the nodes of ``[t0, t_end]``.

    Returns ``(tau (M,), U0, Um, U1 (M-1, 6))``; ``out_int = [status, index, n_dup, n_used, n_gaps,
    i_longest_gap]``, ``out_float = [max_dt]``. On a non-OK status the arrays are empty.
    """
    n = t.shape[0]
    if n == 0:
        out_int[0] = EMPTY
        return _empty_nodes()
    for i in range(n):
        ok = np.isfinite(t[i])
        for c in range(3):
            ok = ok and np.isfinite(w[i, c]) and np.isfinite(a[i, c])
        if not ok:
            out_int[0] = NOT_FINITE
            out_int[1] = i
            return _empty_nodes()
    # samples kept: the first, and every one with a later stamp than its predecessor (an int64,
    # not the literal 1: the callees then compile one specialisation, not one per type seen)
    nk = np.int64(1)
    for i in range(1, n):
        d = t[i] - t[i - 1]
        if d < 0.0:
            out_int[0] = BACKWARDS
            out_int[1] = i
            return _empty_nodes()
        if d > 0.0:
            nk += 1
    out_int[2] = n - nk
    # one allocation for tk (nk,), uk (nk, 6) and an interpolation buffer (6,) (a short VIO call
    # pays per allocation)
    kept = np.empty(7 * nk + 6)
    tk = kept[0:nk]
    uk = kept[nk:7 * nk].reshape(nk, 6)
    buf = kept[7 * nk:7 * nk + 6]
    r = 0
    for i in range(n):
        if i == 0 or t[i] > t[i - 1]:
            tk[r] = t[i]
            for c in range(3):
                uk[r, c] = w[i, c]
                uk[r, 3 + c] = a[i, c]
            r += 1
    if t_end < t0:
        out_int[0] = BEFORE_STATE
        return _empty_nodes()
    if t0 < tk[0] - lim or t_end > tk[nk - 1] + lim:
        out_int[0] = COVERAGE
        return _empty_nodes()
    n_in = 0
    for r in range(nk):
        if tk[r] > t0 and tk[r] < t_end:
            n_in += 1
    out_int[3] = n_in
    M = n_in + 2 if t_end > t0 else 1
    tau = np.empty(M)
    tau[0] = t0
    if M > 1:
        m = 1
        for r in range(nk):
            if tk[r] > t0 and tk[r] < t_end:
                tau[m] = tk[r]
                m += 1
        tau[M - 1] = t_end
    # the inputs at the nodes Ue (M, 6) and at the midpoints Um (M-1, 6): views of one array
    UW = np.empty((2 * M - 1, 6))
    Ue = UW[0:M]
    Um = UW[M:2 * M - 1]
    max_dt = 0.0
    n_gaps = 0
    i_gap = -1
    longest = -1.0
    for k in range(M - 1):
        d = tau[k + 1] - tau[k]
        if d > max_dt:
            max_dt = d
        if d > gap_threshold:
            n_gaps += 1
            if d > longest:
                longest = d
                i_gap = k
    out_int[4] = n_gaps
    out_int[5] = i_gap
    out_float[0] = max_dt
    if model == 2:  # hold: the held sample over the whole interval (U1 = U0)
        for k in range(M - 1):
            j = _last_at_or_before(tk, nk, tau[k])  # the held sample (clipped to 0)
            if j < 0:
                j = 0
            for c in range(6):
                Ue[k, c] = uk[j, c]
                Um[k, c] = uk[j, c]
        return tau, Ue[0:M - 1], Um, Ue[0:M - 1]
    # U0 = Ue[:-1] and U1 = Ue[1:] are views (the end of one interval is the start of the next).
    # Interior nodes are the kept samples r0, r0+1, ...: at a sample the interpolant is the sample
    # itself (the Lagrange/linear weights are exactly 1 and 0), and the midpoint of the interval
    # [tk[r], tk[r+1]] lies in it, so no search is needed there
    r0 = 0
    while r0 < nk and tk[r0] <= t0:
        r0 += 1
    _interp(tk, uk, nk, tau[0], model, buf)
    for c in range(6):
        Ue[0, c] = buf[c]
    for k in range(M - 1):
        xm = 0.5 * (tau[k] + tau[k + 1])
        if 0 < k < M - 2 and nk > 1:
            _interp_in(tk, uk, nk, xm, r0 + k - 1, model, buf)
        else:
            _interp(tk, uk, nk, xm, model, buf)
        for c in range(6):
            Um[k, c] = buf[c]
        if k < M - 2:
            for c in range(6):
                Ue[k + 1, c] = uk[r0 + k, c]
        else:
            _interp(tk, uk, nk, tau[k + 1], model, buf)
            for c in range(6):
                Ue[k + 1, c] = buf[c]
    return tau, Ue[0:M - 1], Um, Ue[1:M]
