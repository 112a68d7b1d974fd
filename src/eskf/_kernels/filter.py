r"""Compiled parts of :class:`eskf.filter.Filter`: the whole measurement update in one call (numba).

:func:`update_call` does what :meth:`eskf.filter.Filter.update` did in ~60 numpy calls (gather,
innovation, Cholesky, ``P − W Wᵀ``, injection, attitude reset) in one dispatch, on the filter's
covariance array in place:

1. the inputs are finite and ``R`` is symmetric positive definite (else status ``BAD_INPUT``: the
   caller runs :func:`eskf.update._check_measurement`, which words the error);
2. ``S = (H_c P[c, c]) H_cᵀ + R`` from the touched columns ``c``, symmetrised, ``S = L Lᵀ`` (status
   ``NOT_PD`` when it fails), ``z = L⁻¹ r``, ``NIS = zᵀz``; above ``thresh`` the status is
   ``GATED`` and nothing changes (``thresh = -inf``: the innovation only, for a per-measurement gate);
3. ``W = P Hᵀ L⁻ᵀ = P[:, c] (L⁻¹ H_c)ᵀ`` (forward substitution on ``[H_c | r]``, ``m² c / 2``:
   cheaper than forming ``P Hᵀ`` first), ``δx̂ = W z`` (status ``NONFINITE`` when it is not
   finite: nothing changes);
4. ``P ← P − W Wᵀ`` on the lower triangle only (``n² m / 2``), every entry mirrored: exactly
   symmetric (the ``"cholesky"`` form of :mod:`eskf.update`);
5. injection: every *rotation segment* ``b`` (error columns ``rot[b] … rot[b]+2``, quaternion
   ``qbuf[b]``, JPL ``q ← exp_q(δθ̂) ⊗ q``, unit, ``q4 ≥ 0``: the formulas of
   :func:`eskf.update.exp_times`) and every *additive segment* ``a`` (``add[a] = [first error
   column, length, offset in vbuf]``: ``vbuf[off:off+len] += δx̂[first:first+len]``);
6. the attitude reset ``P ← Γ P Γᵀ``, ``Γ = I − ½⌊δθ̂_b×⌋`` on every rotation segment
   (:func:`eskf.update.reset_attitudes`), exactly symmetric.

The layout is the caller's: ``rows (n,)`` maps every logical error-state row (the order of ``δx̂``,
``rot`` and ``add``) to its row of the physical array ``A``, so the filter's slot table (clones in
any slot order, free slots) needs no gather of ``P``. A later state variable (time offset,
extrinsics, landmarks) is one more additive or rotation segment; nothing here knows the IMU layout.

No BLAS: the products are loops over contiguous rows with a 4 × 2 register tile (:func:`_abt`), as
fast as a single-threaded ``dgemm`` at these sizes (n = 195, m = 60: measured), so the update needs
no BLAS thread limit (:func:`eskf._threads.single_threaded_blas` costs ~20 µs per call, and
~200 µs when it resizes OpenBLAS' pool) and its speed does not depend on BLAS threading.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .call import O_X, _cholesky_ok, _pack, _prepare, _unpack, _write_P, finish_call
from .propagation import _run_local

__all__ = ["update_call", "window_call", "cycle_call", "frame_call", "FRAME_FALLBACK", "OK", "BAD_INPUT", "NOT_PD", "GATED", "NONFINITE", "N_INFO"]

OK, BAD_INPUT, NOT_PD, GATED, NONFINITE = 0, 1, 2, 3, 4
N_INFO = 2  # info = [status, nis]
_R_ASYMMETRY = 1e-8  # as eskf.update._R_ASYMMETRY (relative to max |R|)
_FM = {"contract", "reassoc", "nsz", "arcp"}  # as eskf._kernels.propagation: no nnan/ninf, finiteness tests stay


@njit(cache=True)
def _inputs_ok(Hc, R, r) -> bool:
    """Finite ``r``, ``Hc``, ``R``; ``R`` symmetric (relative 1e-8) positive definite."""
    m = r.shape[0]
    for i in range(m):
        if not np.isfinite(r[i]):
            return False
    for i in range(Hc.shape[0]):
        for j in range(Hc.shape[1]):
            if not np.isfinite(Hc[i, j]):
                return False
    diagonal = True
    big = 0.0
    for i in range(m):
        for j in range(m):
            x = R[i, j]
            if not np.isfinite(x):
                return False
            if i != j and x != 0.0:
                diagonal = False
            if abs(x) > big:
                big = abs(x)
    if diagonal:
        for i in range(m):
            if not R[i, i] > 0.0:
                return False
        return True
    for i in range(m):
        for j in range(i):
            if abs(R[i, j] - R[j, i]) > _R_ASYMMETRY * big:
                return False
    L = np.empty((m, m))
    return _cholesky(R, L)


@njit(cache=True, fastmath=_FM)
def _cholesky(S, L) -> bool:
    """``S = L Lᵀ`` into the lower triangle of ``L`` (upper zeroed); False when ``S`` is not PD."""
    m = S.shape[0]
    for j in range(m):
        for i in range(j):
            L[i, j] = 0.0
        s = S[j, j]
        Lj = L[j]
        for k in range(j):
            s -= Lj[k] * Lj[k]
        if not s > 0.0:  # also NaN
            return False
        d = np.sqrt(s)
        Lj[j] = d
        for i in range(j + 1, m):
            Li = L[i]
            s = S[i, j]
            for k in range(j):
                s -= Li[k] * Lj[k]
            Li[j] = s / d
    return True


@njit(cache=True, fastmath=_FM)
def _quat_boxplus(th0, th1, th2, q):
    """``q ← exp_q(θ) ⊗ q`` in place (JPL, xyzw), unit, ``q4 ≥ 0`` (as :func:`eskf.update.exp_times`)."""
    a2 = th0 * th0 + th1 * th1 + th2 * th2
    a = np.sqrt(a2)
    if a < 1e-8:
        k = 0.5 - a2 / 48.0
        w = 1.0 - a2 / 8.0
    else:
        k = np.sin(0.5 * a) / a
        w = np.cos(0.5 * a)
    e0, e1, e2 = k * th0, k * th1, k * th2
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    o0 = w * q0 + q3 * e0 - (e1 * q2 - e2 * q1)
    o1 = w * q1 + q3 * e1 - (e2 * q0 - e0 * q2)
    o2 = w * q2 + q3 * e2 - (e0 * q1 - e1 * q0)
    o3 = w * q3 - (e0 * q0 + e1 * q1 + e2 * q2)
    nrm = np.sqrt(o0 * o0 + o1 * o1 + o2 * o2 + o3 * o3)
    if o3 < 0.0:
        nrm = -nrm
    q[0] = o0 / nrm
    q[1] = o1 / nrm
    q[2] = o2 / nrm
    q[3] = o3 / nrm


@njit(cache=True, fastmath=_FM)
def _abt(X, Y, out):
    """``out = X Yᵀ`` (``X (p, k)``, ``Y (q, k)``, rows contiguous): dot products of rows, 4 × 2
    outputs per pass over ``k`` (register tile; as fast as a single-threaded ``dgemm`` at these
    sizes, and no BLAS, hence no BLAS threads)."""
    p, K = X.shape
    q = Y.shape[0]
    i = 0
    while i + 3 < p:
        x0, x1, x2, x3 = X[i], X[i + 1], X[i + 2], X[i + 3]
        j = 0
        while j + 1 < q:
            y0, y1 = Y[j], Y[j + 1]
            s00 = s01 = s10 = s11 = s20 = s21 = s30 = s31 = 0.0
            for k in range(K):
                a, b = y0[k], y1[k]
                x = x0[k]
                s00 += x * a
                s01 += x * b
                x = x1[k]
                s10 += x * a
                s11 += x * b
                x = x2[k]
                s20 += x * a
                s21 += x * b
                x = x3[k]
                s30 += x * a
                s31 += x * b
            out[i, j], out[i, j + 1] = s00, s01
            out[i + 1, j], out[i + 1, j + 1] = s10, s11
            out[i + 2, j], out[i + 2, j + 1] = s20, s21
            out[i + 3, j], out[i + 3, j + 1] = s30, s31
            j += 2
        if j < q:
            for t in range(4):
                out[i + t, j] = _dot(X[i + t], Y[j])
        i += 4
    while i < p:
        for j in range(q):
            out[i, j] = _dot(X[i], Y[j])
        i += 1


@njit(cache=True, fastmath=_FM, inline="always")
def _dot(x, y):
    s = 0.0
    for k in range(x.shape[0]):
        s += x[k] * y[k]
    return s


@njit(cache=True, fastmath=_FM, inline="always")
def _sub_sym(A, ri, rj, i, j, s):
    """``A[ri, rj] −= s`` for logical ``j <= i``, mirrored (exactly symmetric)."""
    if j <= i:
        v = A[ri, rj] - s
        A[ri, rj] = v
        A[rj, ri] = v


@njit(cache=True, fastmath=_FM)
def _subtract_wwt(A, rows, W):
    """``A[rows, rows] −= W Wᵀ``: the lower triangle, 4 × 2 tiles as :func:`_abt` (half the work of
    the full product), each entry mirrored."""
    n, K = W.shape
    i = 0
    while i + 3 < n:
        x0, x1, x2, x3 = W[i], W[i + 1], W[i + 2], W[i + 3]
        r0, r1, r2, r3 = rows[i], rows[i + 1], rows[i + 2], rows[i + 3]
        j = 0
        while j + 1 < i + 4:
            y0, y1 = W[j], W[j + 1]
            s00 = s01 = s10 = s11 = s20 = s21 = s30 = s31 = 0.0
            for k in range(K):
                a, b = y0[k], y1[k]
                x = x0[k]
                s00 += x * a
                s01 += x * b
                x = x1[k]
                s10 += x * a
                s11 += x * b
                x = x2[k]
                s20 += x * a
                s21 += x * b
                x = x3[k]
                s30 += x * a
                s31 += x * b
            c0, c1 = rows[j], rows[j + 1]
            _sub_sym(A, r0, c0, i, j, s00)
            _sub_sym(A, r0, c1, i, j + 1, s01)
            _sub_sym(A, r1, c0, i + 1, j, s10)
            _sub_sym(A, r1, c1, i + 1, j + 1, s11)
            _sub_sym(A, r2, c0, i + 2, j, s20)
            _sub_sym(A, r2, c1, i + 2, j + 1, s21)
            _sub_sym(A, r3, c0, i + 3, j, s30)
            _sub_sym(A, r3, c1, i + 3, j + 1, s31)
            j += 2
        i += 4
    while i < n:
        ri = rows[i]
        for j in range(i + 1):
            _sub_sym(A, ri, rows[j], i, j, _dot(W[i], W[j]))
        i += 1


@njit(cache=True, fastmath=_FM)
def _reset(A, rows, rot, dx):
    """``A ← Γ A Γᵀ``, ``Γ = I − ½⌊δθ̂_b×⌋`` on every rotation segment; the other entries of the
    rotation rows are mirrored into the columns, the rotation × rotation block symmetrised (as
    :func:`eskf.update.reset_attitudes`). Rows and columns outside ``rows`` (free slots) are zero
    and stay so: the row passes run over the whole physical width."""
    N = A.shape[0]
    B = rot.shape[0]
    G = np.empty((B, 3, 3))
    pr = np.empty((B, 3), dtype=np.int64)  # physical rows of every rotation segment
    for b in range(B):
        s = rot[b]
        for k in range(3):
            pr[b, k] = rows[s + k]
        h0, h1, h2 = 0.5 * dx[s], 0.5 * dx[s + 1], 0.5 * dx[s + 2]
        G[b, 0, 0] = 1.0
        G[b, 0, 1] = h2
        G[b, 0, 2] = -h1
        G[b, 1, 0] = -h2
        G[b, 1, 1] = 1.0
        G[b, 1, 2] = h0
        G[b, 2, 0] = h1
        G[b, 2, 1] = -h0
        G[b, 2, 2] = 1.0
    # Γ A on the rotation rows (the three rows of a segment mix among themselves)
    for b in range(B):
        r0, r1, r2 = A[pr[b, 0]], A[pr[b, 1]], A[pr[b, 2]]
        g00, g01, g02 = G[b, 0, 0], G[b, 0, 1], G[b, 0, 2]
        g10, g11, g12 = G[b, 1, 0], G[b, 1, 1], G[b, 1, 2]
        g20, g21, g22 = G[b, 2, 0], G[b, 2, 1], G[b, 2, 2]
        for j in range(N):
            v0, v1, v2 = r0[j], r1[j], r2[j]
            r0[j] = g00 * v0 + g01 * v1 + g02 * v2
            r1[j] = g10 * v0 + g11 * v1 + g12 * v2
            r2[j] = g20 * v0 + g21 * v1 + g22 * v2
    # (Γ A Γᵀ) on rotation × rotation: C[3a+k, 3b+l] = Σ_j (ΓA)[a_k, b_j] G_b[l, j]
    C = np.empty((3 * B, 3 * B))
    for a in range(B):
        for k in range(3):
            ra = A[pr[a, k]]
            Ci = C[3 * a + k]
            for b in range(B):
                v0, v1, v2 = ra[pr[b, 0]], ra[pr[b, 1]], ra[pr[b, 2]]
                for l in range(3):
                    Ci[3 * b + l] = G[b, l, 0] * v0 + G[b, l, 1] * v1 + G[b, l, 2] * v2
    # the rotation rows mirrored into the columns, then the symmetrised rotation × rotation block
    for a in range(B):
        p0, p1, p2 = pr[a, 0], pr[a, 1], pr[a, 2]
        r0, r1, r2 = A[p0], A[p1], A[p2]
        for j in range(N):
            Aj = A[j]
            Aj[p0] = r0[j]
            Aj[p1] = r1[j]
            Aj[p2] = r2[j]
    for a in range(B):
        for k in range(3):
            i = 3 * a + k
            Ai = A[pr[a, k]]
            for b in range(B):
                for l in range(3):
                    j = 3 * b + l
                    Ai[pr[b, l]] = 0.5 * (C[i, j] + C[j, i])


@njit(cache=True, fastmath=_FM, nogil=True)
def update_call(A, rows, cols, Hc, R, r, thresh, rot, add, qbuf, vbuf, S, dx, info):
    """One EKF update (``P − W Wᵀ``) of the physical covariance ``A`` in place; see the module doc.

    Parameters
    ----------
    A : (N, N) float64, C-contiguous, symmetric; updated in place (unless the status is not OK)
    rows : (n,) int64 — physical row of every logical error-state row
    cols : (c,) int64 — physical touched columns (each one of ``rows``); ``Hc (m, c)`` on them
    R : (m, m), r : (m,)
    thresh : float — χ² gate on the NIS (``inf``: none; ``-inf``: innovation only, nothing changes)
    rot : (B,) int64 — first logical column of every rotation segment; ``qbuf (B, 4)`` in/out
    add : (A, 3) int64 — ``[first logical column, length, offset]`` per additive segment; ``vbuf`` in/out
    S : (m, m) out — the innovation covariance (also when gated or not PD)
    dx : (n,) out — the correction (logical order)
    info : (N_INFO,) out — ``[status, nis]``
    """
    n = rows.shape[0]
    c = cols.shape[0]
    m = r.shape[0]
    info[0] = OK
    info[1] = np.nan
    if not _inputs_ok(Hc, R, r):
        info[0] = BAD_INPUT
        return
    # P[c, c] (c, c), gathered through the layout
    Pcc = np.empty((c, c))
    for i in range(c):
        Ai = A[cols[i]]
        for j in range(c):
            Pcc[i, j] = Ai[cols[j]]
    # S = (H_c P_cc) H_cᵀ + R, symmetrised (no touched column: S = R)
    HP = np.zeros((m, c))
    _abt(Hc, Pcc, HP)  # P_cc is symmetric: its rows are its columns
    HPH = np.zeros((m, m))
    if c > 0:
        _abt(HP, Hc, HPH)
    for i in range(m):
        for j in range(m):
            S[i, j] = HPH[i, j] + R[i, j]
    for i in range(m):
        for j in range(i):
            s = 0.5 * (S[i, j] + S[j, i])
            S[i, j] = s
            S[j, i] = s
    L = np.empty((m, m))
    if not _cholesky(S, L):
        info[0] = NOT_PD
        return
    # [H_w | z] = L⁻¹ [H_c | r] (forward substitution, row operations)
    Hz = np.empty((m, c + 1))
    for i in range(m):
        Hi = Hz[i]
        for j in range(c):
            Hi[j] = Hc[i, j]
        Hi[c] = r[i]
        Li = L[i]
        for k in range(i):
            lik = Li[k]
            Hk = Hz[k]
            for j in range(c + 1):
                Hi[j] -= lik * Hk[j]
        d = 1.0 / Li[i]
        for j in range(c + 1):
            Hi[j] *= d
    nis = 0.0
    for i in range(m):
        nis += Hz[i, c] * Hz[i, c]
    info[1] = nis
    if nis > thresh or thresh == -np.inf:
        info[0] = GATED
        return
    # W = P Hᵀ L⁻ᵀ = P[:, c] H_wᵀ (n, m), δx̂ = W z
    Hw = np.empty((m, c))
    z = np.empty(m)
    for i in range(m):
        for j in range(c):
            Hw[i, j] = Hz[i, j]
        z[i] = Hz[i, c]
    Pc = np.empty((n, c))  # P[:, c] (n, c)
    for i in range(n):
        Ai = A[rows[i]]
        Pi = Pc[i]
        for j in range(c):
            Pi[j] = Ai[cols[j]]
    W = np.zeros((n, m))
    if c > 0:
        _abt(Pc, Hw, W)
    for i in range(n):
        s = 0.0
        Wi = W[i]
        for k in range(m):
            s += Wi[k] * z[k]
        dx[i] = s
        if not np.isfinite(s):
            info[0] = NONFINITE
            return
    _subtract_wwt(A, rows, W)
    for b in range(rot.shape[0]):
        s = rot[b]
        _quat_boxplus(dx[s], dx[s + 1], dx[s + 2], qbuf[b])
    for a in range(add.shape[0]):
        s, ln, off = add[a, 0], add[a, 1], add[a, 2]
        for k in range(ln):
            vbuf[off + k] += dx[s + k]
    _reset(A, rows, rot, dx)


@njit(cache=True, forceinline=True)
def _window(A, s_new, s_old, pose_rows, cq, cp, k_old, K, q, p):
    """The body of :func:`window_call` (inlined into :func:`cycle_call` too)."""
    if k_old >= 0:
        for k in range(k_old, K - 1):
            for c in range(4):
                cq[k, c] = cq[k + 1, c]
            for c in range(3):
                cp[k, c] = cp[k + 1, c]
        K -= 1
    if s_new >= 0:
        for c in range(4):
            cq[K, c] = q[c]
        for c in range(3):
            cp[K, c] = p[c]
    N = A.shape[0]
    d = pose_rows.shape[0]
    if s_new >= 0:
        for a in range(d):
            src = A[pose_rows[a]]
            dst = A[s_new + a]
            for j in range(N):
                dst[j] = src[j]
        for i in range(N):
            Ai = A[i]
            for a in range(d):
                Ai[s_new + a] = A[s_new + a, i]
        for a in range(d):
            for b in range(d):
                A[s_new + a, s_new + b] = A[pose_rows[a], pose_rows[b]]
    if s_old >= 0:
        for a in range(d):
            A[s_old + a, :] = 0.0
        for i in range(N):
            Ai = A[i]
            for a in range(d):
                Ai[s_old + a] = 0.0


@njit(cache=True, nogil=True)
def window_call(A, s_new, s_old, pose_rows, cq, cp, k_old, K, q, p):
    """Clone and marginalise in one call, in place on the physical covariance ``A (N, N)`` and on
    the clone poses in window order (``cq (≥K+1, 4)``, ``cp (≥K+1, 3)``, ``K`` clones before).

    ``s_new >= 0``: a clone of the IMU pose into the free slot at ``s_new`` (its rows and columns
    zero): rows ``J A``, columns ``A Jᵀ``, block ``J A Jᵀ``, ``J`` the rows ``pose_rows (6,)`` of
    the IMU (``[δθ, p̃]``) — the entries :meth:`eskf.clones.CovarianceBuffer.add_clone` writes.
    Then ``s_old >= 0``: the slot at ``s_old`` marginalised (its rows and columns zeroed, as
    :meth:`~eskf.clones.CovarianceBuffer.remove`). ``O(N)`` each, no copy of ``A``. The poses:
    ``k_old >= 0`` removes row ``k_old`` (the later ones move up), ``s_new >= 0`` appends
    ``(q, p)``. Returns True.
    """
    _window(A, s_new, s_old, pose_rows, cq, cp, k_old, K, q, p)
    return True


@njit(cache=True, fastmath=_FM, nogil=True)
def cycle_call(A, s_new, s_old, pose_rows, cq, cp, k_old, K, t, w, a, q0, bg0, v0, ba0, p0, fpar, ipar, t0,
               t_end, lim, out):
    """A camera frame in one call: :func:`eskf._kernels.call.propagate_call` in place (``P_out = P =
    A``, no history), then, when it succeeded, :func:`window_call` with the propagated pose as the
    new clone. Returns whether the propagation's status is OK (else nothing was written: the caller
    raises the propagator's error from ``out``).

    The propagation is ``propagate_call``'s body with the same callees and argument types, so the
    compiled kernels (``eskf._kernels.propagation._run_local``, ``eskf._kernels.prep.prepare_nodes``) come from their
    own caches: only this function's body compiles here.
    """
    tau, U0, Um, U1, ok = _prepare(t, w, a, t0, t_end, lim, ipar[0], fpar[3], ipar[4] != 0, out)
    if not ok:
        return False
    ws = np.empty(466)
    x = ws[0:16]
    _pack(q0, bg0, v0, ba0, p0, x)
    q, bg, v, ba, p, wG, gvec, gpar = _unpack(x, fpar)
    qc = fpar[4:16]
    P0 = ws[16:241].reshape(15, 15)
    Pii = ws[241:466].reshape(15, 15)
    for i in range(15):
        for j in range(15):
            P0[i, j] = A[i, j]
            Pii[i, j] = A[i, j]
    e2 = np.empty((0, 0))
    e3 = np.empty((0, 0, 0))
    Phi = _run_local(tau, U0, Um, U1, q, v, p, bg, ba, Pii, qc, wG, gvec, gpar, ipar[1], ipar[2] != 0,
                     ipar[3], e2, e2, e2, e2, e3)
    finish_call(x, A, P0, Pii, Phi, q, v, p, out, A, True)
    _window(A, s_new, s_old, pose_rows, cq, cp, k_old, K, out[O_X:O_X + 4], out[O_X + 13:O_X + 16])
    return True


FRAME_FALLBACK = -1  # frame_call's first return value when it hands the frame back (nothing written)


@njit(cache=True, forceinline=True)
def _bisect(bt, b0, b1, x, right):
    """Python's ``bisect_right`` (``right``) or ``bisect_left`` of ``x`` in the sorted ``bt[b0:b1]``."""
    lo, hi = b0, b1
    while lo < hi:
        mid = (lo + hi) // 2
        if bt[mid] < x or (right and bt[mid] == x):
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, fastmath=_FM, nogil=True)
def frame_call(A, bt, bw, ba, x0, fpar, ipar, b0, b1, t0, t_end, lim, s_new, s_old, k_old, K, cq, cp, out, x1):
    """A camera frame in one call, the sample plan included: :func:`cycle_call` on the samples
    the plan picks from the filter's whole IMU buffer (``bt (cap,)``, ``bw``, ``ba (cap, 3)``, rows
    ``[b0, b1)``), the state packed in ``x0 (16,)`` (``[q, bg, v, ba, p]`` at ``t0``), the new
    state into ``x1 (16,)``.

    ``fpar`` the propagator's, ``ipar (17,) int64`` its ``ipar (8,)`` followed by the filter's
    ``[before, after, size]`` (the sample model's stencil) and the six IMU rows a clone copies
    (one array: each array argument costs ~0.1 µs of dispatch).

    The plan is :meth:`eskf.filter.Filter._plan`'s common case (``t0 < t_end``): ``k`` the last
    sample at or before ``t0`` (there is one), the first sample at or after ``t_end`` at ``m``,
    rows ``i0 = max(k − (before − 1), 0)`` to ``i1 = max(m + after, i0 + size)`` within the buffer:
    no short stencil, no
    extrapolation. Anything else — and a propagation whose preparation fails (a gap with
    ``gap_policy="error"``, a bad sample) — returns ``(FRAME_FALLBACK, 0, 0)`` with nothing
    written: the caller runs the general path, which words the error or handles the case. Else
    ``A``, the clone poses, ``x1`` and the header of ``out (N_OUT,)`` (status … gaps, as
    :func:`cycle_call`'s; not the blocks a result object reads) are written and the call returns ``(k_end, n_gaps, cholesky_ok)``: the last sample at or before ``t_end``
    (buffer-relative, ``>= 0``: the trim), the gaps found, whether the new IMU block's Cholesky
    factorisation succeeded (the propagator's health check). A tuple of three integers: less to
    unbox in Python than reading ``out``.
    """
    n = b1 - b0
    if n == 0:
        return FRAME_FALLBACK, 0, 0
    k = _bisect(bt, b0, b1, t0, True) - b0 - 1
    if k < 0:
        return FRAME_FALLBACK, 0, 0
    i0 = max(k - (ipar[8] - 1), 0)
    m = _bisect(bt, b0, b1, t_end, False) - b0
    i1 = max(m + ipar[9], i0 + ipar[10])
    if i1 > n:
        return FRAME_FALLBACK, 0, 0
    t = bt[b0 + i0:b0 + i1]
    w = bw[b0 + i0:b0 + i1]
    a = ba[b0 + i0:b0 + i1]
    tau, U0, Um, U1, ok = _prepare(t, w, a, t0, t_end, lim, ipar[0], fpar[3], ipar[4] != 0, out)
    if not ok:
        return FRAME_FALLBACK, 0, 0
    ws = np.empty(466)
    x = ws[0:16]
    for i in range(16):
        x[i] = x0[i]
    q, bg, v, ba_, p, wG, gvec, gpar = _unpack(x, fpar)
    qc = fpar[4:16]
    P0 = ws[16:241].reshape(15, 15)
    Pii = ws[241:466].reshape(15, 15)
    for i in range(15):
        for j in range(15):
            P0[i, j] = A[i, j]
            Pii[i, j] = A[i, j]
    e2 = np.empty((0, 0))
    e3 = np.empty((0, 0, 0))
    Phi = _run_local(tau, U0, Um, U1, q, v, p, bg, ba_, Pii, qc, wG, gvec, gpar, ipar[1], ipar[2] != 0,
                     ipar[3], e2, e2, e2, e2, e3)
    # finish_call without what only a result object reads (Φ, the IMU blocks, the asymmetry)
    sgn = -1.0 if q[3] < 0.0 else 1.0  # q4 >= 0 (NominalState's sign)
    for i in range(4):
        x1[i] = sgn * q[i]
    for i in range(3):
        x1[4 + i] = x[4 + i]
        x1[7 + i] = v[i]
        x1[10 + i] = x[10 + i]
        x1[13 + i] = p[i]
    _write_P(A, Pii, Phi, A, True)
    chol_ok = _cholesky_ok(Pii, P0)  # (P0: the factor's workspace now)
    _window(A, s_new, s_old, ipar[11:17], cq, cp, k_old, K, x1[0:4], x1[13:16])
    k_end = m if m < n and bt[b0 + m] == t_end else m - 1
    return k_end, int(out[4]), 1 if chol_ok else 0


def _callee_stamp() -> tuple:
    """SHA-256 of the sources whose compiled code :func:`cycle_call` takes in."""
    import hashlib
    from pathlib import Path

    from . import call as _fast_call
    from . import prep as _fast_prep
    from . import propagation as _fast

    return tuple(hashlib.sha256(Path(m.__file__).read_bytes()).digest() for m in (_fast, _fast_prep, _fast_call))


def _cache_follows_callees() -> None:
    """As :func:`eskf._kernels.call._cache_follows_callees`: this module's on-disk cache depends on
    the sources of the kernels it compiles in (``cycle_call`` inlines ``eskf._kernels.call``'s
    helpers and links ``eskf._kernels.propagation``'s kernel), so an edit there recompiles it instead of loading a
    stale kernel. numba cache internals (0.60-0.68); where they differ nothing is changed."""
    stamp = _callee_stamp()
    for obj in list(globals().values()):
        if getattr(getattr(obj, "py_func", None), "__module__", None) != __name__:
            continue
        cache_file = getattr(getattr(obj, "_cache", None), "_cache_file", None)
        if cache_file is not None and hasattr(cache_file, "_source_stamp"):
            cache_file._source_stamp = (cache_file._source_stamp, stamp)


_cache_follows_callees()
