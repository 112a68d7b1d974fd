"""TUM RGB-D trajectory format: ``timestamp tx ty tz qx qy qz qw`` (seconds, metres).

The quaternion is the Hamilton body-to-world rotation, whose four numbers are those of the JPL
``q_IG`` (conventions.md §4): they are read and written unchanged, no conjugation. Also read:
the OpenVINS ground-truth variant with header ``# timestamp(s) tx ty tz qx qy qz qw`` and
comma-separated files with the same eight fields.
"""

from __future__ import annotations

import os

import numpy as np

from eskf.errors import InputError
from eskf.io._common import collect_rows, iter_numeric_rows, ns_to_seconds_str
from eskf.io.euroc import StateTrajectory

__all__ = ["read_tum", "format_tum_rows", "TUM_HEADER"]

TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"


def read_tum(path) -> StateTrajectory:
    """Read a TUM pose file.

    Parameters
    ----------
    path : str or os.PathLike
        The file; ``#`` starts a comment line; fields separated by spaces or commas.

    Returns
    -------
    StateTrajectory
        ``t_ns`` (exact from the decimal seconds), ``p_G`` (N, 3) [m], ``q_IG`` (N, 4) JPL
        x, y, z, w normalised to unit norm; no velocity or biases.

    Raises
    ------
    InputError
        Missing/empty file, rows without 8 fields, non-numeric or non-finite values, zero
        quaternions, non-increasing time stamps.
    """
    path = os.fspath(path)
    return tum_from_rows(path, *collect_rows(iter_tum_rows(path)))


def iter_tum_rows(path):
    """Yield ``(line, t_ns, 7 floats)`` per pose row, raising :class:`InputError` at the first
    malformed row (the checks of :func:`read_tum` that need one row only)."""
    return iter_numeric_rows(
        path, 8, "s", "timestamp tx ty tz qx qy qz qw", "a TUM pose file",
        split=lambda s: s.replace(",", " ").split(),
    )


def tum_from_rows(path, t_list, v_list, l_list) -> StateTrajectory:
    """The :class:`StateTrajectory` of parsed TUM rows (checks of whole columns)."""
    if not t_list:
        raise InputError("no pose rows; expected 'timestamp tx ty tz qx qy qz qw' rows", file=path)
    a = np.array(v_list)
    line = np.array(l_list, dtype=np.int64)
    t_ns = np.array(t_list, dtype=np.int64)
    if not np.isfinite(a).all():
        r, c = np.argwhere(~np.isfinite(a))[0]
        raise InputError("non-finite value; expected a number", file=path, line=int(line[r]), column=int(c) + 2)
    norm = np.linalg.norm(a[:, 3:7], axis=1)
    if (norm < 0.5).any():
        r = int(np.argmax(norm < 0.5))
        raise InputError(
            f"quaternion norm {norm[r]:.3g}; expected a unit quaternion", file=path, line=int(line[r]), column=5
        )
    d = np.diff(t_ns)
    if (d <= 0).any():
        k = int(np.argmax(d <= 0))
        raise InputError(
            "time stamps not increasing; expected increasing time stamps",
            file=path,
            line=int(line[k + 1]),
            column=1,
        )
    return StateTrajectory(
        t_ns=t_ns, q_IG=a[:, 3:7] / norm[:, None], p_G=a[:, 0:3].copy(), line=line, path=path
    )


_TUM_DECIMALS = np.array([9, 9, 9, 12, 12, 12, 12], dtype=np.int64)


def format_tum_rows(t_ns, p_G, q_IG) -> str:
    """Format rows ``t tx ty tz qx qy qz qw`` (t exact to the ns, q_IG numbers unchanged).

    Positions with 9 decimals, quaternions with 12, exactly as Python's ``f"{x:.9f}"`` /
    ``f"{x:.12f}"`` (the compiled formatter of :mod:`eskf.io._fastio` when numba is available,
    Python for the rows it declines, e.g. non-finite values).

    Parameters
    ----------
    t_ns : array_like, shape (N,), int
        Time stamps [ns].
    p_G : array_like, shape (N, 3)
        Positions [m].
    q_IG : array_like, shape (N, 4)
        JPL quaternions x, y, z, w (= Hamilton body-to-world).
    """
    return b"".join(_tum_row_parts(t_ns, p_G, q_IG)).decode("ascii")


_OUT: list = [np.empty(0, dtype=np.uint8)]  # reused output buffer of the compiled formatter


def _tum_row_parts(t_ns, p_G, q_IG, buffer=False):
    """The rows of :func:`format_tum_rows` as ASCII bytes-like pieces (memoryviews into a reused
    buffer if ``buffer``: valid until the next call)."""
    from eskf.io._text import fast_kernels

    t_ns = np.asarray(t_ns)
    p_G = np.asarray(p_G)
    q_IG = np.asarray(q_IG)
    k = fast_kernels()
    if k is None or t_ns.shape[0] == 0 or p_G.shape != (t_ns.shape[0], 3) or q_IG.shape != (t_ns.shape[0], 4):
        return [_format_tum_rows_py(t_ns, p_G, q_IG).encode("ascii")]
    t = np.ascontiguousarray(t_ns, dtype=np.int64)
    vals = np.empty((t.shape[0], 7), dtype=np.float64)
    vals[:, :3] = p_G
    vals[:, 3:] = q_IG
    need = t.shape[0] * 200
    out = _OUT[0] if buffer else None
    if out is None or out.shape[0] < need:
        out = np.empty(need, dtype=np.uint8)
        if buffer:
            _OUT[0] = out
    mv = memoryview(out)
    parts = []
    r0 = 0
    o = 0
    while r0 < t.shape[0]:
        nb, bad = k[1](t[r0:], vals[r0:], _TUM_DECIMALS, 32, out[o:])
        parts.append(mv[o : o + nb] if buffer else out[o : o + nb].tobytes())
        o += nb
        if bad < 0:
            break
        r = r0 + bad
        parts.append(_format_tum_rows_py(t[r : r + 1], p_G[r : r + 1], q_IG[r : r + 1]).encode("ascii"))
        r0 = r + 1
    return parts


def _format_tum_rows_py(t_ns, p_G, q_IG) -> str:
    """Reference (pure Python) implementation of :func:`format_tum_rows`."""
    out = []
    for t, p, q in zip(np.asarray(t_ns), np.asarray(p_G), np.asarray(q_IG), strict=True):
        out.append(
            f"{ns_to_seconds_str(int(t))} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} "
            f"{q[0]:.12f} {q[1]:.12f} {q[2]:.12f} {q[3]:.12f}\n"
        )
    return "".join(out)
