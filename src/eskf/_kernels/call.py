"""One compiled call per propagation: preparation, closed-form kernel, clones, health (numba).

:meth:`eskf.propagator.Propagator.propagate` spends most of a short (VIO, ~10 samples) call in
Python and numba argument handling, not in the kernel (~0.4 µs per sample). :func:`propagate_call`
does the whole compiled part of a call in one dispatch (returning one array): validation and nodes
(:func:`eskf._kernels.prep.prepare_nodes`), the closed-form local kernel
(:func:`eskf._kernels.propagation._run_local`), ``Φ_acc``, the IMU block before and after (``Qd_acc`` is formed
from them only when a caller reads it), the IMU–clone cross-covariance written into ``P_out`` and a Cholesky factorisation of the final IMU block (the health check; the numpy
eigenvalue check runs only when it fails). :func:`predict_call` is the same for
:meth:`~eskf.propagator.Propagator.predict_pose` (nominal state only).

The callees are called with exactly the argument types the Python dispatcher
(:func:`eskf._kernels.propagation.run_kernel`) gives them, so each has one compiled specialisation (compiled or
loaded from the cache once, shared by both entry points).

Packed arguments (built by the propagator):

``fpar`` (25,) float64
    ``[unused (3), gap threshold (inf: none), diag(Qc) (12), omega_G (3), gravity vector (3),
    gravity parameters (3)]``: the propagator's, shared by its calls.
``t0, t_end, lim`` float
    The call's start and end times [s] and extrapolation limit [s] (scalars: no per-call copy of
    ``fpar``).
``ipar`` (8,) int64
    ``[sample model id, integrator id, hold, record (0/1/2), gap policy is "error", local,
    rotating, gravity mode]`` (the last three for :func:`predict_call`; ``local``: non-rotating
    frame with constant gravity).
``q, bg, v, ba, p`` (4,), (3,) float64
    The state's arrays as they are (read-only views; copied into the call's working state ``x``,
    so Python never concatenates them).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .prep import OK, prepare_nodes
from .propagation import _FM, _rk4_local, _run_local, _step

__all__ = ["propagate_call", "predict_call", "GAP_ERROR", "N_FPAR", "N_OUT", "O_X", "O_PHI", "O_P0", "O_P1"]

GAP_ERROR = 100  # status: gaps found with gap_policy="error" (the kernel did not run)
N_FPAR = 25
# ``out`` (N_OUT,) float64, filled by the calls:
# [0:8]  status, index, n_dup, n_used, n_gaps, i_longest_gap, cholesky_ok, M (nodes)
# [8:12] max_dt, asymmetry of the final IMU block, start and end time of the longest gap
# [12:28] x at t_end (q with q4 >= 0), [28:253] Φ_acc (15×15, C order), [253:478] P_II at t0, [478:703] P_II at
# t_end (the propagator computes Qd_acc = P_II(t_end) - Φ_acc P_II(t0) Φ_accᵀ from them when asked:
# ~2 µs of a VIO call that most callers never read)
O_X, O_PHI, O_P0, O_P1, N_OUT = 12, 28, 253, 478, 703


@njit(cache=True, fastmath=_FM, forceinline=True)
def _cholesky_ok(A, L):
    """True when the Cholesky factorisation of the symmetric ``A`` (n×n) succeeds (``A`` is PD)."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # also NaN
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True


@njit(cache=True, fastmath=_FM, forceinline=True)
def _write_P(P, Pii, Phi, P_out, same):
    """``P_out`` ← ``P`` with the IMU block replaced by ``Pii`` and the cross blocks by ``Φ P_IC``.

    ``same``: ``P_out`` is ``P`` (in place: the clone block is left as it is). The cross block is
    formed in a buffer first, so the in-place update never reads a row it has overwritten.
    """
    n = P.shape[0]
    m = n - 15
    C = np.empty((15, m))
    # register accumulators over k (see _fast._phi_x_phit), Φ's non-zero columns only: θ rows see
    # θ, b_g (6), v rows θ … b_a (12), p rows all; the bias rows of Φ are unit rows
    for i in range(3):
        for j in range(m):
            s = 0.0
            for k in range(6):
                s += Phi[i, k] * P[k, 15 + j]
            C[i, j] = s
        for j in range(m):
            s = 0.0
            for k in range(12):
                s += Phi[6 + i, k] * P[k, 15 + j]
            C[6 + i, j] = s
        for j in range(m):
            s = 0.0
            for k in range(15):
                s += Phi[12 + i, k] * P[k, 15 + j]
            C[12 + i, j] = s
        for j in range(m):
            C[3 + i, j] = P[3 + i, 15 + j]
            C[9 + i, j] = P[9 + i, 15 + j]
    for i in range(15):
        o = P_out[i]
        for j in range(15):
            o[j] = Pii[i, j]
        if same and (3 <= i < 6 or 9 <= i < 12):
            continue  # in place: the bias rows of the cross block are unchanged (unit rows of Φ)
        c = C[i]
        for j in range(m):
            o[15 + j] = c[j]
    if same:
        for i in range(m):  # the transposed cross block, bias columns unchanged
            o = P_out[15 + i]
            for j in range(3):
                o[j] = C[j, i]
                o[6 + j] = C[6 + j, i]
                o[12 + j] = C[12 + j, i]
        return
    for i in range(m):
        o = P_out[15 + i]
        for j in range(15):
            o[j] = C[j, i]
        r = P[15 + i]
        for j in range(m):
            o[15 + j] = r[15 + j]


@njit(cache=True, forceinline=True)
def _prepare(t, w, a, t0, t_end, lim, model, gap, gap_is_error, out):
    """:func:`prepare_nodes` (same argument types as from Python); status etc. into ``out``.

    A gap with ``gap_is_error`` turns the status into ``GAP_ERROR``.
    """
    for i in range(O_X):  # the header (``out`` may come uninitialised)
        out[i] = 0.0
    oi = np.zeros(6, dtype=np.int64)
    of = np.zeros(1)
    tau, U0, Um, U1 = prepare_nodes(t, w, a, t0, t_end, model, lim, gap, oi, of)
    for i in range(6):
        out[i] = oi[i]
    out[7] = tau.shape[0]
    out[8] = of[0]
    if oi[4] > 0:
        out[10] = tau[oi[5]]
        out[11] = tau[oi[5] + 1]
    ok = oi[0] == OK
    if ok and oi[4] > 0 and gap_is_error:
        out[0] = GAP_ERROR
        ok = False
    return tau, U0, Um, U1, ok


@njit(cache=True, forceinline=True)
def _pack(q, bg, v, ba, p, x):
    """The working state ``x (16,) = [q, bg, v, ba, p]``."""
    for i in range(4):
        x[i] = q[i]
    for i in range(3):
        x[4 + i] = bg[i]
        x[7 + i] = v[i]
        x[10 + i] = ba[i]
        x[13 + i] = p[i]


@njit(cache=True, forceinline=True)
def _unpack(x, fpar):
    """Views of the state ``x = [q, bg, v, ba, p]`` and of the frame parameters packed in ``fpar``.

    The kernels update q, v and p in place, so ``x`` is the call's working state (the propagator
    builds a new one for every call).
    """
    return x[0:4], x[4:7], x[7:10], x[10:13], x[13:16], fpar[16:19], fpar[19:22], fpar[22:25]


@njit(cache=True, fastmath=_FM, nogil=True)
def propagate_call(t, w, a, q0, bg0, v0, ba0, p0, P, fpar, ipar, t0, t_end, lim, out, P_out, same,
                   htau, hq, hv, hp, hPd, hP):
    """The compiled part of one local-frame propagation, the new covariance into ``P_out`` (n×n).

    ``same``: ``P_out`` is ``P`` (in place). Fills ``out`` (see ``N_OUT``); returns whether the status
    is OK. ``record`` (``ipar[3]``) 1, 2 or 3: the nodes, states, diag(P) and (2) the IMU blocks or
    (3) their position blocks go into the first M rows of ``htau (≥M,)``, ``hq (≥M, 4)``, ``hv``,
    ``hp (≥M, 3)``, ``hPd (≥M, 15)``, ``hP (≥M, 15, 15)`` or ``(≥M, 3, 3)``. On a non-OK status ``P_out`` is untouched.
    """
    model = ipar[0]
    method = ipar[1]
    hold = ipar[2] != 0
    record = ipar[3]
    tau, U0, Um, U1, ok = _prepare(t, w, a, t0, t_end, lim, model, fpar[3], ipar[4] != 0, out)
    if not ok:
        return False
    M = tau.shape[0]
    if record:
        for k in range(M):
            htau[k] = tau[k]
    # the working state x (16,), the IMU block before (P0) and after (Pii): one allocation
    ws = np.empty(466)
    x = ws[0:16]
    _pack(q0, bg0, v0, ba0, p0, x)
    q, bg, v, ba, p, wG, gvec, gpar = _unpack(x, fpar)
    qc = fpar[4:16]
    P0 = ws[16:241].reshape(15, 15)
    Pii = ws[241:466].reshape(15, 15)
    for i in range(15):
        for j in range(15):
            P0[i, j] = P[i, j]
            Pii[i, j] = P[i, j]
    Phi = _run_local(tau, U0, Um, U1, q, v, p, bg, ba, Pii, qc, wG, gvec, gpar, method, hold,
                     record, hq, hv, hp, hPd, hP)
    finish_call(x, P, P0, Pii, Phi, q, v, p, out, P_out, same)
    return True


@njit(cache=True, fastmath=_FM, forceinline=True)
def finish_call(x, P, P0, Pii, Phi, q, v, p, out, P_out, same):
    """The end of :func:`propagate_call` after the kernel: state, ``Φ_acc``, the IMU block before
    (``P0``) and after (``Pii``) and the health into ``out``, the new covariance into ``P_out``.
    """
    sgn = -1.0 if q[3] < 0.0 else 1.0  # the output quaternion has q4 >= 0 (NominalState's sign)
    for i in range(4):
        out[O_X + i] = sgn * q[i]
    for i in range(3):
        out[O_X + 4 + i] = x[4 + i]
        out[O_X + 7 + i] = v[i]
        out[O_X + 10 + i] = x[10 + i]
        out[O_X + 13 + i] = p[i]
    for i in range(15):
        for j in range(15):
            out[O_PHI + 15 * i + j] = Phi[i, j]
            out[O_P0 + 15 * i + j] = P0[i, j]
            out[O_P1 + 15 * i + j] = Pii[i, j]
    _write_P(P, Pii, Phi, P_out, same)
    # health: asymmetry and a Cholesky factorisation of the IMU block
    asym = 0.0
    for i in range(15):
        for j in range(15):
            d = abs(Pii[i, j] - Pii[j, i])
            if d > asym:
                asym = d
    out[9] = asym
    out[6] = 1.0 if _cholesky_ok(Pii, P0) else 0.0  # P0 (copied into out above) holds the factor


@njit(cache=True, fastmath=_FM, nogil=True)
def predict_call(t, w, a, q0, bg0, v0, ba0, p0, fpar, ipar, t0, t_end, lim, out):
    """Nominal state only, into ``out[O_X:O_X + 16]`` (status etc. as :func:`propagate_call`)."""
    tau, U0, Um, U1, ok = _prepare(t, w, a, t0, t_end, lim, ipar[0], fpar[3], ipar[4] != 0, out)
    if not ok:
        return
    x = np.empty(16)
    _pack(q0, bg0, v0, ba0, p0, x)
    q, bg, v, ba, p, wG, gvec, gpar = _unpack(x, fpar)
    method = ipar[1]
    local = ipar[5] != 0
    rotating = ipar[6] != 0
    gmode = ipar[7]
    wk = np.zeros((16, 4))
    for k in range(tau.shape[0] - 1):
        if local and method == 3:
            _rk4_local(q, v, p, bg, ba, U0[k], Um[k], U1[k], tau[k + 1] - tau[k], gvec)
        else:
            _step(q, v, p, bg, ba, U0[k], Um[k], U1[k], tau[k + 1] - tau[k], method, wG, rotating,
                  gmode, gvec, gpar, wk)
    for i in range(16):
        out[O_X + i] = x[i]
    sgn = -1.0 if q[3] < 0.0 else 1.0  # q4 >= 0, as finish_call
    for i in range(4):
        out[O_X + i] = sgn * q[i]
    for i in range(3):
        out[O_X + 7 + i] = v[i]
        out[O_X + 13 + i] = p[i]


def _callee_stamp() -> tuple:
    """SHA-256 of the sources of the modules whose compiled code this module's functions take in
    (a content hash, as numba's own stamp of this file: a touch alone does not recompile)."""
    import hashlib
    from pathlib import Path

    from . import prep as _fast_prep
    from . import propagation as _fast

    return tuple(hashlib.sha256(Path(m.__file__).read_bytes()).digest() for m in (_fast, _fast_prep))


def _cache_follows_callees() -> None:
    """Make the on-disk cache of this module's functions depend on eskf._kernels.propagation and eskf._kernels.prep.

    numba keys a cached function by the stamp of its own source file only, and these functions
    compile the kernels of those two modules into theirs: after an edit there (a ``git pull`` in
    an editable install, a development change) numba would load the old kernel from the cache,
    silently. Their stamps are joined to this file's in each dispatcher's cache index. This uses
    numba's cache internals (``Dispatcher._cache._cache_file._source_stamp``, numba 0.60-0.68);
    where they differ nothing is changed and numba's own behaviour stays.
    """
    stamp = _callee_stamp()
    for obj in list(globals().values()):  # every compiled function of this module
        if getattr(getattr(obj, "py_func", None), "__module__", None) != __name__:
            continue
        cache_file = getattr(getattr(obj, "_cache", None), "_cache_file", None)
        if cache_file is not None and hasattr(cache_file, "_source_stamp"):
            cache_file._source_stamp = (cache_file._source_stamp, stamp)


_cache_follows_callees()
