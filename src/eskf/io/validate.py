"""Checks applied to an IMU stream before propagation (time order, duplicates, gaps, time unit).

:func:`validate_chunks` wraps the chunk iterator of a reader; it carries the last time stamp
across chunks, so the checks are exact at chunk boundaries, and reports the source line of the
offending sample.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from eskf.errors import InputError
from eskf.io._common import ImuChunk
from eskf.timestamps import FILE_DEFAULTS, TimestampPolicy

__all__ = ["validate_chunks", "StreamCounters", "RATE_LIMITS_HZ", "MAX_GYRO", "MAX_ACCEL"]

log = logging.getLogger(__name__)

#: A median sample rate outside this range means the time unit is wrong.
RATE_LIMITS_HZ = (0.5, 100_000.0)

#: Default plausibility limits per axis (config ``input.max_gyro`` [rad/s], ``input.max_accel``
#: [m/s²]): 14× the ±4000 °/s of the fastest MEMS gyros and 5× the ±200 g of high-g IMUs, so only
#: corrupt samples (``1e300``) are caught; such a sample would turn the state and covariance into
#: NaN a few steps later.
MAX_GYRO = 1.0e3
MAX_ACCEL = 1.0e4


@dataclass
class StreamCounters:
    """What :func:`validate_chunks` saw (filled while iterating)."""

    n_samples: int = 0
    n_duplicates_dropped: int = 0
    n_conflicts: int = 0  # same time stamp, different values (dropped with duplicates="drop")
    first_conflict_line: int | None = None
    n_gaps: int = 0
    gaps: list[tuple[int, float]] = field(default_factory=list)  # (line, dt [s]), first 20
    median_dt_s: float | None = None


def validate_chunks(
    chunks: Iterable[ImuChunk],
    path: str,
    duplicates: str = FILE_DEFAULTS.duplicates,
    gap_threshold_s: float | None = None,
    gap_policy: str = FILE_DEFAULTS.gap_policy,
    time_unit: str = "ns",
    counters: StreamCounters | None = None,
    max_gyro: float = MAX_GYRO,
    max_accel: float = MAX_ACCEL,
) -> Iterator[ImuChunk]:
    """Validate a chunk stream and yield the (possibly de-duplicated) chunks.

    Parameters
    ----------
    chunks : iterable of ImuChunk
        The reader's chunks.
    path : str
        Source file, for messages.
    duplicates : {"error", "drop"}, default "error"
        A repeated time stamp is an error, or the later sample is dropped and counted: as a
        duplicate if its values equal those of the kept sample, else as a *conflict*
        (``counters.n_conflicts``, logged with the first line; the first sample is kept).
    gap_threshold_s : float or None
        A time step larger than this [s] is a gap.
    gap_policy : {"error", "warn", "ignore"}, default "error"
        ``"error"`` raises :class:`InputError` at the first gap; the others only count here (the
        propagator applies its own policy). The defaults are the file defaults of
        :data:`eskf.timestamps.FILE_DEFAULTS` (the config's), which also validates the choices.
    time_unit : str
        The unit the time stamps were read in (named in the time-unit diagnostic).
    counters : StreamCounters, optional
        Filled with counts while iterating.
    max_gyro, max_accel : float
        Plausibility limits per axis [rad/s], [m/s²]: a sample beyond (or non-finite) is an
        error naming its line.

    Raises
    ------
    InputError
        Decreasing time stamps, duplicates (``duplicates="error"``), a gap with
        ``gap_policy="error"``, an implausible sample rate (wrong time unit), or a non-finite
        or physically implausible sample (beyond ``max_gyro``/``max_accel``).
    """
    policy = TimestampPolicy(duplicates=duplicates, gap_threshold=gap_threshold_s, gap_policy=gap_policy)  # validates
    c = counters if counters is not None else StreamCounters()
    last_t: int | None = None
    last_line: int | None = None
    last_vals: np.ndarray | None = None  # omega, accel of the last kept sample
    checked_rate = False
    gap_ns = None if gap_threshold_s is None else int(round(gap_threshold_s * 1e9))
    for ch in chunks:
        if not len(ch):
            continue
        _check_plausible(ch, path, max_gyro, max_accel)
        t = ch.t_ns
        if last_t is None:
            d = np.diff(t)
            prev_line = ch.line[:-1]
            lines = ch.line[1:]
        else:
            d = np.diff(t, prepend=last_t)
            prev_line = np.concatenate([[last_line], ch.line[:-1]])
            lines = ch.line
        if not checked_rate and d.size >= 2:
            pos = d[d > 0]
            if pos.size:
                med = float(np.median(pos)) * 1e-9
                c.median_dt_s = med
                rate = 1.0 / med
                if not (RATE_LIMITS_HZ[0] <= rate <= RATE_LIMITS_HZ[1]):
                    raise InputError(
                        f"median sample rate {rate:.6g} Hz from time stamps read as {time_unit}; "
                        f"expected {RATE_LIMITS_HZ[0]:g}-{RATE_LIMITS_HZ[1]:g} Hz "
                        "(wrong time unit? set input.time_unit or --time-unit)",
                        file=path,
                        line=int(ch.line[0]),
                        column=1,
                    )
                checked_rate = True
        if (d < 0).any():
            k = int(np.argmax(d < 0))
            raise InputError(
                f"time stamp goes backwards by {-d[k] * 1e-9:.9f} s (after line {int(prev_line[k])}); "
                "expected increasing time stamps",
                file=path,
                line=int(lines[k]),
                column=1,
            )
        dup = d == 0
        if dup.any():
            if policy.duplicates == "error":
                k = int(np.argmax(dup))
                prev_vals = last_vals if (last_t is not None and k == 0) else None
                j = k if last_t is not None else k + 1  # index of the offending sample in ch
                if prev_vals is None:
                    prev_vals = np.concatenate([ch.omega[j - 1], ch.accel[j - 1]])
                same = np.array_equal(prev_vals, np.concatenate([ch.omega[j], ch.accel[j]]))
                what = "duplicate time stamp" if same else "conflicting sample: same time stamp but different values"
                raise InputError(
                    f"{what} (same as line {int(prev_line[k])}); expected increasing "
                    "time stamps (set propagation.duplicates: drop to skip them)",
                    file=path,
                    line=int(lines[k]),
                    column=1,
                )
            keep = np.ones(len(ch), dtype=bool)
            if last_t is None:
                keep[1:] = ~dup
            else:
                keep = ~dup
            # each dropped sample against the kept one of its run of equal stamps
            vals = np.concatenate([ch.omega, ch.accel], axis=1)
            if last_vals is not None:
                vals = np.concatenate([last_vals[None], vals])
                kept = np.concatenate([[True], keep])
            else:
                kept = keep
            idx = np.maximum.accumulate(np.where(kept, np.arange(kept.size), 0))
            differs = (vals != vals[idx]).any(axis=1) & ~kept
            if last_vals is not None:
                differs = differs[1:]
            n_conf = int(differs.sum())
            if n_conf:
                if c.first_conflict_line is None:
                    c.first_conflict_line = int(ch.line[int(np.argmax(differs))])
                    log.warning(
                        "%s:%d: same time stamp as the previous sample but different values "
                        "(a conflict, not a duplicate); the first sample is kept",
                        path,
                        c.first_conflict_line,
                    )
                c.n_conflicts += n_conf
            c.n_duplicates_dropped += int((~keep).sum()) - n_conf
            ch = ch.slice(keep)
            d = d[~dup]
            lines = lines[~dup]
            if not len(ch):
                continue
        if gap_ns is not None:
            gaps = d > gap_ns
            if gaps.any():
                k = int(np.argmax(gaps))
                if policy.gap_policy == "error":
                    raise InputError(
                        f"gap of {d[k] * 1e-9:.6f} s before this sample; expected steps <= "
                        f"{gap_threshold_s:g} s (propagation.gap_threshold / gap_policy)",
                        file=path,
                        line=int(lines[k]),
                        column=1,
                    )
                idx = np.nonzero(gaps)[0]
                c.n_gaps += idx.size
                for i in idx[: max(0, 20 - len(c.gaps))]:
                    c.gaps.append((int(lines[i]), float(d[i]) * 1e-9))
        c.n_samples += len(ch)
        last_t = int(ch.t_ns[-1])
        last_line = int(ch.line[-1])
        last_vals = np.concatenate([ch.omega[-1], ch.accel[-1]])
        yield ch


def _check_plausible(ch: ImuChunk, path: str, max_gyro: float, max_accel: float) -> None:
    """Raise :class:`InputError` at the first non-finite or implausibly large sample."""
    bad_w = ~(np.abs(ch.omega) <= max_gyro)  # NaN is bad too
    bad_a = ~(np.abs(ch.accel) <= max_accel)
    if not (bad_w.any() or bad_a.any()):
        return
    rw = int(np.argmax(bad_w.any(axis=1))) if bad_w.any() else len(ch)
    ra = int(np.argmax(bad_a.any(axis=1))) if bad_a.any() else len(ch)
    if rw <= ra:
        r, axis, val, what, lim, unit, key = rw, int(np.argmax(bad_w[rw])), ch.omega, "angular rate", max_gyro, "rad/s", "max_gyro"
    else:
        r, axis, val, what, lim, unit, key = ra, int(np.argmax(bad_a[ra])), ch.accel, "specific force", max_accel, "m/s²", "max_accel"
    x = float(val[r, axis])
    if not np.isfinite(x):
        msg = f"non-finite {what} {x!r} ({'xyz'[axis]} axis); expected a finite number"
    else:
        msg = (
            f"{what} {x:.6g} {unit} ({'xyz'[axis]} axis) is physically implausible: beyond the limit "
            f"{lim:g} {unit} (config input.{key}); expected a valid IMU sample"
        )
    raise InputError(msg, file=path, line=int(ch.line[r]))
