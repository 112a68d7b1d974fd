"""Validation of library arguments at the API entry points (times, input covariances).

Kept apart from the hot loops: each check is a few vector operations on the caller's arrays, done
once per public call; the compiled kernels assume validated inputs.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ArgumentError, CovarianceError, NonFiniteTimeError, TimestampError

__all__ = ["finite_time", "check_input_covariance", "ASYMMETRY_TOLERANCE", "imu_arrays", "check_imu_finite",
           "check_imu_increasing"]

#: Largest accepted ``max |P − Pᵀ|`` of an input covariance, relative to its largest ``|P_ij|``.
#: Round-off of products like ``Φ P Φᵀ`` leaves ~1e-16 relative; a hand-assembled or transposed-
#: block error is ≥ 1e-3. 1e-8 accepts anything floating point arithmetic produces from a symmetric
#: matrix and rejects a matrix that is not meant to be one.
ASYMMETRY_TOLERANCE = 1e-8


def finite_time(t, name: str) -> float:
    """``float(t)``, raising :class:`~eskf.errors.NonFiniteTimeError` naming ``name`` if not finite."""
    try:
        x = float(t)
    except (TypeError, ValueError):
        raise NonFiniteTimeError(f"{name} must be a finite time [s], got {t!r}") from None
    if not math.isfinite(x):
        raise NonFiniteTimeError(f"{name} must be a finite time [s], got {x!r}")
    return x


def check_input_covariance(P: np.ndarray, name: str = "P", psd_tolerance: float = 1e-9) -> float:
    """Check a square covariance given to the library; return its asymmetry ``max |P − Pᵀ|``.

    Accepted: finite, ``max |P − Pᵀ| <= ASYMMETRY_TOLERANCE · max |P_ij|`` and positive
    semi-definite: the smallest eigenvalue of ``(P + Pᵀ)/2`` is ``>= −psd_tolerance · max(1,
    largest |eigenvalue|)`` (the propagator's ``psd_tolerance``; zero-variance blocks are accepted).
    A Cholesky factorisation decides the usual positive-definite case cheaply.

    Raises
    ------
    CovarianceError
        Naming ``name``, the first non-finite entry, the asymmetry and where it is largest, or the
        smallest eigenvalue.
    """
    if P.size == 0:
        return 0.0
    if not np.isfinite(P).all():
        i, j = (int(x) for x in np.argwhere(~np.isfinite(P))[0])
        raise CovarianceError(f"{name}[{i}, {j}] = {float(P[i, j])!r}; a covariance must be finite")
    D = np.abs(P - P.T)
    asym = float(D.max())
    scale = float(np.abs(P).max())
    if asym > ASYMMETRY_TOLERANCE * scale:
        i, j = (int(x) for x in np.unravel_index(int(D.argmax()), D.shape))
        raise CovarianceError(
            f"{name} is not symmetric: |{name}[{i}, {j}] - {name}[{j}, {i}]| = {asym:.3g} "
            f"({asym / scale:.3g} of its largest entry; accepted <= {ASYMMETRY_TOLERANCE:g})"
        )
    S = 0.5 * (P + P.T) if asym else P
    try:
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(S)
        tol = psd_tolerance * max(1.0, float(np.abs(eig).max()))
        if eig[0] < -tol:
            raise CovarianceError(
                f"{name} is not positive semi-definite: smallest eigenvalue {eig[0]:.3g} "
                f"(accepted >= {-tol:.3g})"
            ) from None
    return asym


# ----------------------------------------------------------------------------- IMU arrays
# The one owner of the IMU array rules of the library API (Propagator.propagate / predict_pose,
# prepare_samples, Filter.feed_imu, and through them propagate_batch): shapes, finite values,
# increasing time. The compiled preparation (eskf._kernels.prep) repeats the finite/increasing tests
# inside the kernel for speed and, when they fail, lets these functions word the error.


def imu_arrays(t, omega_m, accel_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t (N,), omega_m (N, 3), accel_m (N, 3))`` as float arrays (``t`` flattened; no copies).

    Raises
    ------
    ValueError
        (:class:`~eskf.errors.ArgumentError`) ``omega_m`` or ``accel_m`` not of shape ``(N, 3)``.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        t = t.reshape(-1)
    w = np.asarray(omega_m, dtype=float)
    a = np.asarray(accel_m, dtype=float)
    n = t.shape[0]
    if w.shape != (n, 3) or a.shape != (n, 3):
        raise ArgumentError(f"omega_m and accel_m must have shape ({n}, 3) to match t; got {w.shape} and {a.shape}")
    return t, w, a


def check_imu_finite(t: np.ndarray, omega_m: np.ndarray, accel_m: np.ndarray, of: str = "") -> None:
    """Raise for the first IMU sample with a non-finite value (``of``: appended to "IMU sample i").

    Raises
    ------
    NonFiniteTimeError
        Its time stamp is NaN or infinite (also a :class:`~eskf.errors.TimestampError`).
    TimestampError
        Its rate or specific force is.
    """
    bad = ~(np.isfinite(t) & np.all(np.isfinite(omega_m), axis=1) & np.all(np.isfinite(accel_m), axis=1))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        if not math.isfinite(t[i]):
            raise NonFiniteTimeError(f"IMU sample {i}{of}: non-finite time {float(t[i])!r}", index=i)
        raise TimestampError(f"IMU sample {i}{of} (t={float(t[i])!r}): non-finite rate or specific force", index=i)


def check_imu_increasing(t: np.ndarray, dt: np.ndarray | None = None) -> None:
    """Raise :class:`~eskf.errors.TimestampError` for the first time stamp earlier than its
    predecessor (equal stamps are duplicates: see the timestamp policy); ``dt``: ``np.diff(t)``."""
    dt = np.diff(t) if dt is None else dt
    back = np.flatnonzero(dt < 0.0)
    if back.size:
        i = int(back[0]) + 1
        raise TimestampError(
            f"sample {i}: time stamp {float(t[i])!r} s is earlier than sample {i - 1} at {float(t[i - 1])!r} s "
            f"(dt = {dt[i - 1]:.6g} s); IMU time stamps must increase",
            index=i,
        )
