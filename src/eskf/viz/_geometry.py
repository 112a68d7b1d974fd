"""What a recording shows, computed in numpy: 3σ ellipsoids, decimation, attitude errors, truth interpolation.

Part of :mod:`eskf.viz.rerun_logger` (its public names are re-exported there)."""

from __future__ import annotations

import numpy as np

from ..errors import ArgumentError, ArgumentTypeError
from ._arrow import (  # noqa: F401
    _CHUNK_ROWS,
)
from ._layout import (  # noqa: F401
    _P,
)

# --------------------------------------------------------------------------------------------


def covariance_ellipsoids(P_pp, n_sigma: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    r"""n-σ ellipsoids of 3×3 position covariances.

    With the eigen-decomposition :math:`P = V \operatorname{diag}(\lambda) V^\top` (``V`` made
    right-handed, ``det V = +1``, by flipping its last column if needed), the ellipsoid has
    half-sizes :math:`h = n_\sigma \sqrt{\lambda}` along its local axes and orientation ``V``,
    so that :math:`P = R \operatorname{diag}((h / n_\sigma)^2) R^\top` with ``R`` the
    rotation of the returned quaternion. Slightly negative eigenvalues (round-off) are clipped
    to 0; covariances with non-finite entries give NaN half-sizes and the identity rotation.

    Parameters
    ----------
    P_pp : array_like, shape (3, 3) or (M, 3, 3)
        Position covariances [m²]; symmetrised before the decomposition.
    n_sigma : float, optional
        Scale of the ellipsoid in standard deviations (default 3).

    Returns
    -------
    half_sizes : ndarray, shape (3,) or (M, 3)
        Semi-axes [m], in ascending eigenvalue order.
    quat_xyzw : ndarray, shape (4,) or (M, 4)
        Hamilton quaternion (x, y, z, w) of ``V``: rotates the ellipsoid's local (axis-aligned)
        frame into the world frame, as :class:`rerun.Ellipsoids3D` expects.
    """
    P = np.asarray(P_pp, dtype=float)
    single = P.ndim == 2
    if P.shape[-2:] != (3, 3) or P.ndim not in (2, 3):
        raise ArgumentError(f"P_pp must have shape (3, 3) or (M, 3, 3), got {P.shape}")
    P = P.reshape(-1, 3, 3)
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    m = P.shape[0]
    finite = np.isfinite(P).all(axis=(1, 2))
    w = np.full((m, 3), np.nan)
    V = np.tile(np.eye(3), (m, 1, 1))
    if finite.any():
        w[finite], V[finite] = np.linalg.eigh(P[finite])
    flip = np.linalg.det(V) < 0.0
    V[flip, :, 2] *= -1.0
    half = n_sigma * np.sqrt(np.clip(w, 0.0, None))
    quat = _matrix_to_quat_xyzw(V)
    if single:
        return half[0], quat[0]
    return half, quat


def _matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Hamilton quaternions (x, y, z, w), ``w >= 0``, of rotation matrices ``R`` (M, 3, 3).

    Shepperd's method: each quaternion from the largest of ``w², x², y², z²`` (via the trace
    and the diagonal), so no division by a small number. The same rotation as scipy's
    ``Rotation.from_matrix(R).as_quat()`` (the tests compare them); written here so that the
    recording path does not import ``scipy.spatial`` and with it ``scipy.linalg`` and its BLAS
    (~0.17 s and a second OpenBLAS thread pool in ``eskf propagate --rrd``).
    """
    R = np.asarray(R, dtype=float)
    r00, r11, r22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    # 4·(w², x², y², z²) - 1 ... as the four candidates; the largest picks the branch
    cand = np.stack([r00 + r11 + r22, r00 - r11 - r22, -r00 + r11 - r22, -r00 - r11 + r22], 1)
    k = np.argmax(cand, axis=1)
    s = 2.0 * np.sqrt(np.maximum(1.0 + np.take_along_axis(cand, k[:, None], 1)[:, 0], 0.0))
    d21, d02, d10 = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    a01, a02, a12 = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    q = np.empty((R.shape[0], 4))
    with np.errstate(divide="ignore", invalid="ignore"):  # s > 0 in the branch that is taken
        branches = (
            np.stack([d21 / s, d02 / s, d10 / s, 0.25 * s], 1),  # w largest
            np.stack([0.25 * s, a01 / s, a02 / s, d21 / s], 1),  # x largest
            np.stack([a01 / s, 0.25 * s, a12 / s, d02 / s], 1),  # y largest
            np.stack([a02 / s, a12 / s, 0.25 * s, d10 / s], 1),  # z largest
        )
    for i, b in enumerate(branches):
        q[k == i] = b[k == i]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q


def _sigma(var: np.ndarray) -> np.ndarray:
    """Standard deviations of variances; a negative variance (a broken filter) gives NaN."""
    var = np.asarray(var, dtype=float)
    return np.sqrt(np.where(var >= 0.0, var, np.nan))


def _as_t_ns(t_ns, n: int | None = None) -> np.ndarray:
    """Integer nanoseconds as an int64 array (floats are rejected: they would lose digits)."""
    t = np.asarray(t_ns)
    if t.dtype.kind not in "iu":
        raise ArgumentTypeError(f"t_ns must be integer nanoseconds, got dtype {t.dtype}")
    t = t.astype(np.int64, copy=False).reshape(-1)
    if n is not None and t.shape[0] != n:
        raise ArgumentError(f"t_ns has {t.shape[0]} samples, expected {n}")
    return t


def _as_rows(x, n: int, k: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (n, k):
        raise ArgumentError(f"{name} must have shape ({n}, {k}), got {a.shape}")
    return a


def _split_covariance(P, P_diag, P_pp, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Return ``(diag (n, 15) or None, P_pp (n, 3, 3) or None)`` from the accepted inputs."""
    diag = None
    pp = None
    for arg in (P, P_diag):
        if arg is None:
            continue
        a = np.asarray(arg, dtype=float)
        if a.ndim == 3 and a.shape[0] == n and a.shape[1] == a.shape[2] and a.shape[1] >= 15:
            diag = np.ascontiguousarray(np.einsum("nii->ni", a[:, :15, :15]))  # one gather
            pp = a[:, _P, _P]
        elif a.ndim == 2 and a.shape[0] == n and a.shape[1] >= 15:
            diag = a[:, :15]
        else:
            raise ArgumentError(
                f"covariance must have shape ({n}, 15, 15) (or larger, square) or ({n}, 15); "
                f"got {a.shape}"
            )
    if P_pp is not None:
        pp = np.asarray(P_pp, dtype=float)
        if pp.shape != (n, 3, 3):
            raise ArgumentError(f"P_pp must have shape ({n}, 3, 3), got {pp.shape}")
    return diag, pp


def _decimation_indices(n: int, max_points: int) -> np.ndarray:
    """At most ``max_points`` evenly spaced indices into ``range(n)``, first and last kept."""
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if max_points < 2:
        raise ArgumentError(f"max_geometry_points must be >= 2, got {max_points}")
    if n <= max_points:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(np.int64))


class _PoseDecimator:
    """Which samples of one stream (estimate or truth) get a pose transform.

    Every sample while the stream has had at most ``full_rate`` samples; after that the first
    sample of each interval ``t_ns // period_ns`` of the time line (a change of interval from
    the previous sample). Batched (:meth:`indices`) and per-sample (:meth:`take`) calls follow
    the same rule and share the state, so they select the same samples. ``pending`` holds
    ``(t_ns (1,), p (1, 3), q (1, 4))`` of the newest sample when it got no pose (the logger
    sends it on flush / close, so that the last pose is always shown).
    """

    def __init__(self, period_ns: int | None, full_rate: int) -> None:
        self.period = period_ns
        self.full_rate = full_rate
        self.count = 0
        self.last_bucket: int | None = None
        self.pending: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def indices(self, t_ns: np.ndarray) -> np.ndarray:
        """Indices into ``t_ns`` (int64, shape (N,), N >= 1) that get a pose, ascending."""
        n = t_ns.shape[0]
        start, self.count = self.count, self.count + n
        if self.period is None:
            return np.arange(n)
        bucket = t_ns // self.period
        first = self.last_bucket
        self.last_bucket = int(bucket[-1])
        if self.count <= self.full_rate:
            return np.arange(n)
        keep = np.empty(n, dtype=bool)
        keep[0] = first is None or bucket[0] != first
        np.not_equal(bucket[1:], bucket[:-1], out=keep[1:])
        keep[: max(0, self.full_rate - start)] = True
        return np.flatnonzero(keep)

    def take(self, t_ns: int) -> bool:
        """Whether the next sample, at ``t_ns``, gets a pose (the rule of :meth:`indices`)."""
        self.count += 1
        if self.period is None:
            return True
        bucket = t_ns // self.period
        keep = self.count <= self.full_rate or bucket != self.last_bucket
        self.last_bucket = bucket
        return keep


def _normalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _attitude_error(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    r"""JPL left error δθ with ``q_true = exp_q(δθ) ⊗ q_est`` [rad], shape (M, 3).

    In Hamilton terms (the JPL numbers read as body-to-world ``R``), this is the body-frame
    perturbation ``R_true = R_est · exp(⌊δθ×⌋)`` (``conventions.md`` §4), so
    ``δθ = Log(R_estᵀ R_true)``, computed from the Hamilton product ``d = q_est* ⊗ q_true``
    (on xyzw rows made contiguous per component; the product is normalised once, which is
    the same as normalising both factors). Long inputs are processed in blocks of
    :data:`_CHUNK_ROWS` rows: the temporaries stay in the cache and are not fresh memory
    (page faults) while rerun's writer runs.
    """
    q_est = np.asarray(q_est, dtype=float)
    q_true = np.asarray(q_true, dtype=float)
    m = q_est.shape[0]
    if m > _CHUNK_ROWS:
        out = np.empty((m, 3))
        for a in range(0, m, _CHUNK_ROWS):
            out[a : a + _CHUNK_ROWS] = _attitude_error(
                q_est[a : a + _CHUNK_ROWS], q_true[a : a + _CHUNK_ROWS]
            )
        return out
    ax, ay, az, aw = np.ascontiguousarray(q_est.T)
    bx, by, bz, bw = np.ascontiguousarray(q_true.T)
    x = aw * bx - ax * bw - ay * bz + az * by
    y = aw * by + ax * bz - ay * bw - az * bx
    z = aw * bz - ax * by + ay * bx - az * bw
    w = aw * bw + ax * bx + ay * by + az * bz
    vn = np.sqrt(x * x + y * y + z * z)
    norm = np.sqrt(vn * vn + w * w)
    angle = 2.0 * np.arctan2(vn, np.abs(w))  # d and -d are the same rotation: take w >= 0
    small = vn < 1e-12 * norm
    k = np.where(small, 2.0 / norm, angle / np.where(small, 1.0, vn))
    k = np.where(w < 0.0, -k, k)
    out = np.empty((k.shape[0], 3))
    np.multiply(x, k, out=out[:, 0])
    np.multiply(y, k, out=out[:, 1])
    np.multiply(z, k, out=out[:, 2])
    return out


def _slerp(xp: np.ndarray, qp: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions ``qp`` (K, 4) given at sorted ``xp``.

    The keys are normalised once; long ``x`` is processed in blocks of :data:`_CHUNK_ROWS`
    (see :func:`_attitude_error`). Between nearly equal keys (angle < 1e-9) the interpolation
    is linear (then normalised).
    """
    qn = _normalize(np.asarray(qp, dtype=float))
    out = np.empty((x.shape[0], 4))
    for a in range(0, x.shape[0], _CHUNK_ROWS):
        xb = x[a : a + _CHUNK_ROWS]
        i = np.clip(np.searchsorted(xp, xb, side="right") - 1, 0, len(xp) - 2)
        x0 = xp[i]
        u = (xb - x0) / (xp[i + 1] - x0)
        q0, q1 = qn[i], qn[i + 1]
        dot = np.einsum("ij,ij->i", q0, q1)
        q1[dot < 0] *= -1.0  # the shorter arc (q1 is a gathered copy)
        theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
        sin_t = np.sin(theta)
        lin = sin_t < 1e-9
        inv = 1.0 / np.where(lin, 1.0, sin_t)
        w0 = np.where(lin, 1.0 - u, np.sin((1.0 - u) * theta) * inv)
        w1 = np.where(lin, u, np.sin(u * theta) * inv)
        blk = out[a : a + _CHUNK_ROWS]
        np.multiply(q0, w0[:, None], out=blk)
        blk += q1 * w1[:, None]
    return _normalize(out)


def _interpolate_truth(
    t_ns: np.ndarray, truth_t: np.ndarray, truth_q: np.ndarray, truth_p: np.ndarray, truth_v
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Truth at the estimate times (slerp / linear), for estimates inside the truth's span.

    Duplicate truth stamps keep their first sample. Returns ``(mask (N,), q (M, 4), p (M, 3),
    v (M, 3) or None)`` with ``M = mask.sum()``.
    """
    if np.all(np.diff(truth_t) > 0):
        idx = slice(None)
    else:
        order = np.argsort(truth_t, kind="stable")
        idx = order[np.concatenate([[True], np.diff(truth_t[order]) > 0])]
    tt = truth_t[idx]
    if tt.shape == t_ns.shape and np.array_equal(tt, t_ns):  # same stamps: no interpolation
        v = None if truth_v is None else truth_v[idx]
        return np.ones(t_ns.shape, bool), truth_q[idx], truth_p[idx], v
    # only the truth samples around [t_ns[0], t_ns[-1]] take part (one either side): a block of a
    # long run logged piece by piece costs its own length, not the truth's
    lo = max(int(np.searchsorted(tt, t_ns.min(), side="right")) - 1, 0)
    hi = min(int(np.searchsorted(tt, t_ns.max(), side="left")) + 1, tt.shape[0])
    if lo > 0 or hi < tt.shape[0]:
        idx = slice(lo, hi) if isinstance(idx, slice) else idx[lo:hi]
        tt = tt[lo:hi]
    mask = (t_ns >= tt[0]) & (t_ns <= tt[-1])
    # float seconds relative to the first truth stamp keep ns resolution over hours
    x = (t_ns[mask] - tt[0]).astype(np.float64)
    xp = (tt - tt[0]).astype(np.float64)
    p = np.stack([np.interp(x, xp, truth_p[idx, i]) for i in range(3)], axis=1)
    v = None
    if truth_v is not None:
        v = np.stack([np.interp(x, xp, truth_v[idx, i]) for i in range(3)], axis=1)
    if len(tt) == 1:
        q = np.repeat(truth_q[idx], x.shape[0], axis=0)
    else:
        q = _slerp(xp, truth_q[idx], x)
    return mask, q, p, v


def _error_rows(
    t_ns: np.ndarray,
    q_est: np.ndarray,
    p_est: np.ndarray,
    v_est: np.ndarray,
    q_true: np.ndarray,
    p_true: np.ndarray,
    v_true: np.ndarray | None,
) -> dict[str, np.ndarray]:
    out = {
        "t_ns": t_ns,
        "p": p_true - p_est,
        "theta": _attitude_error(q_est, q_true),
    }
    if v_true is not None:
        out["v"] = v_true - v_est
    return out


# --------------------------------------------------------------------------------------------
# blueprint
# --------------------------------------------------------------------------------------------
