"""BROAD trials (Berlin Robust Orientation Estimation Assessment Dataset, MATLAB v5 ``.mat``).

Fields: ``imu_gyr`` (N×3, rad/s), ``imu_acc`` (N×3, m/s²), ``opt_quat`` (N×4, **w, x, y, z**,
sensor orientation relative to an ENU reference, i.e. Hamilton body-to-world; NaN rows where the
markers were occluded), ``opt_pos`` (N×3, m), ``sampling_rate`` (Hz), ``movement``.
There are no time stamps: ``t_i = i / sampling_rate`` (rounded to the ns). Read with
``scipy.io.loadmat`` (imported lazily). Cite Laidig et al., *Data* 6(7), 2021 (CC BY 4.0).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np

from eskf.errors import InputError
from eskf.io._common import ImuChunk, ImuStream
from eskf.io.euroc import StateTrajectory

__all__ = ["BroadImuStream", "read_broad_truth"]


def _load(path) -> dict:
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError("file not found; expected a BROAD .mat trial", file=path)
    import scipy.io

    try:
        d = scipy.io.loadmat(path)
    except Exception as exc:
        raise InputError(f"cannot read as a MATLAB .mat file: {exc}", file=path) from None
    for key in ("imu_gyr", "imu_acc", "sampling_rate"):
        if key not in d:
            raise InputError(f"field {key!r} missing; expected a BROAD trial", file=path)
    return d


def _times_ns(n: int, rate: float) -> np.ndarray:
    return np.rint(np.arange(n, dtype=np.float64) * (1e9 / rate)).astype(np.int64)


class BroadImuStream(ImuStream):
    """IMU samples of a BROAD trial (the whole file is loaded; trials are a few MB).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mat`` file.
    strict : bool
        If True, a non-finite IMU value is an error.
    """

    def __init__(self, path, strict: bool = True):
        super().__init__(path=os.fspath(path), description="BROAD .mat trial")
        self.strict = strict
        if not os.path.exists(self.path):
            raise InputError("file not found; expected a BROAD .mat trial", file=self.path)

    def chunks(self, chunk_size: int = 65536) -> Iterator[ImuChunk]:
        d = _load(self.path)
        gyr = np.asarray(d["imu_gyr"], dtype=np.float64)
        acc = np.asarray(d["imu_acc"], dtype=np.float64)
        rate = float(np.asarray(d["sampling_rate"]).ravel()[0])
        if gyr.ndim != 2 or gyr.shape[1] != 3 or acc.shape != gyr.shape:
            raise InputError(
                f"imu_gyr {gyr.shape} / imu_acc {acc.shape}; expected two N×3 arrays", file=self.path
            )
        if not (rate > 0 and np.isfinite(rate)):
            raise InputError(f"sampling_rate {rate}; expected a positive rate", file=self.path)
        if self.strict:
            for name, arr in (("imu_gyr", gyr), ("imu_acc", acc)):
                if not np.isfinite(arr).all():
                    r, c = np.argwhere(~np.isfinite(arr))[0]
                    raise InputError(
                        f"non-finite value in {name}; expected finite IMU data",
                        file=self.path,
                        line=int(r) + 1,
                        column=int(c) + 1,
                    )
        n = gyr.shape[0]
        t_ns = _times_ns(n, rate)
        line = np.arange(1, n + 1, dtype=np.int64)
        for s in range(0, n, chunk_size):
            e = min(n, s + chunk_size)
            self.progress = e / n
            yield ImuChunk(t_ns[s:e], gyr[s:e].copy(), acc[s:e].copy(), line[s:e])


def read_broad_truth(path) -> StateTrajectory:
    """Optical reference of a BROAD trial.

    Returns
    -------
    StateTrajectory
        ``q_IG`` (N, 4): the opt_quat (w, x, y, z, body-to-ENU Hamilton) reordered to x, y, z, w,
        which are the JPL ``q_IG`` numbers for the ENU world; NaN rows kept. ``p_G`` (N, 3) [m].
    """
    d = _load(path)
    rate = float(np.asarray(d["sampling_rate"]).ravel()[0])
    q = np.asarray(d["opt_quat"], dtype=np.float64)[:, [1, 2, 3, 0]]
    with np.errstate(invalid="ignore"):
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
    p = np.asarray(d["opt_pos"], dtype=np.float64) if "opt_pos" in d else None
    n = q.shape[0]
    return StateTrajectory(
        t_ns=_times_ns(n, rate),
        q_IG=q,
        p_G=p,
        line=np.arange(1, n + 1, dtype=np.int64),
        path=os.fspath(path),
    )
