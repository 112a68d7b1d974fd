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
from eskf.io._common import ns_to_seconds_str, parse_time_ns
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
    t_list, v_list, l_list = [], [], []
    try:
        fh = open(path, encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise InputError("file not found; expected a TUM pose file", file=path) from None
    with fh:
        for lineno, text in enumerate(fh, start=1):
            text = text.strip()
            if not text or text.startswith("#"):
                continue
            fields = text.replace(",", " ").split()
            if len(fields) != 8:
                raise InputError(
                    f"row has {len(fields)} fields; expected 8 (timestamp tx ty tz qx qy qz qw)",
                    file=path,
                    line=lineno,
                )
            try:
                t = parse_time_ns(fields[0], "s")
            except ValueError as exc:
                raise InputError(str(exc), file=path, line=lineno, column=1) from None
            row = []
            for c in range(1, 8):
                try:
                    row.append(float(fields[c]))
                except ValueError:
                    raise InputError(
                        f"expected a number, got {fields[c][:40]!r}", file=path, line=lineno, column=c + 1
                    ) from None
            t_list.append(t)
            v_list.append(row)
            l_list.append(lineno)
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


def format_tum_rows(t_ns, p_G, q_IG) -> str:
    """Format rows ``t tx ty tz qx qy qz qw`` (t exact to the ns, q_IG numbers unchanged).

    Parameters
    ----------
    t_ns : array_like, shape (N,), int
        Time stamps [ns].
    p_G : array_like, shape (N, 3)
        Positions [m].
    q_IG : array_like, shape (N, 4)
        JPL quaternions x, y, z, w (= Hamilton body-to-world).
    """
    out = []
    for t, p, q in zip(np.asarray(t_ns), np.asarray(p_G), np.asarray(q_IG), strict=True):
        out.append(
            f"{ns_to_seconds_str(int(t))} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} "
            f"{q[0]:.12f} {q[1]:.12f} {q[2]:.12f} {q[3]:.12f}\n"
        )
    return "".join(out)
