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

__all__ = ["validate_chunks", "StreamCounters", "RATE_LIMITS_HZ"]

log = logging.getLogger(__name__)

#: A median sample rate outside this range means the time unit is wrong.
RATE_LIMITS_HZ = (0.5, 100_000.0)


@dataclass
class StreamCounters:
    """What :func:`validate_chunks` saw (filled while iterating)."""

    n_samples: int = 0
    n_duplicates_dropped: int = 0
    n_gaps: int = 0
    gaps: list[tuple[int, float]] = field(default_factory=list)  # (line, dt [s]), first 20
    median_dt_s: float | None = None


def validate_chunks(
    chunks: Iterable[ImuChunk],
    path: str,
    duplicates: str = "error",
    gap_threshold_s: float | None = None,
    gap_policy: str = "error",
    time_unit: str = "ns",
    counters: StreamCounters | None = None,
) -> Iterator[ImuChunk]:
    """Validate a chunk stream and yield the (possibly de-duplicated) chunks.

    Parameters
    ----------
    chunks : iterable of ImuChunk
        The reader's chunks.
    path : str
        Source file, for messages.
    duplicates : {"error", "drop"}
        A repeated time stamp is an error, or the later sample is dropped (and counted).
    gap_threshold_s : float or None
        A time step larger than this [s] is a gap.
    gap_policy : str
        ``"error"`` raises :class:`InputError` at the first gap; any other value only counts
        (the propagator applies its own policy).
    time_unit : str
        The unit the time stamps were read in (named in the time-unit diagnostic).
    counters : StreamCounters, optional
        Filled with counts while iterating.

    Raises
    ------
    InputError
        Decreasing time stamps, duplicates (``duplicates="error"``), a gap with
        ``gap_policy="error"``, or an implausible sample rate (wrong time unit).
    """
    if duplicates not in ("error", "drop"):
        raise ValueError(f"duplicates must be 'error' or 'drop', got {duplicates!r}")
    c = counters if counters is not None else StreamCounters()
    last_t: int | None = None
    last_line: int | None = None
    checked_rate = False
    gap_ns = None if gap_threshold_s is None else int(round(gap_threshold_s * 1e9))
    for ch in chunks:
        if not len(ch):
            continue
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
            if duplicates == "error":
                k = int(np.argmax(dup))
                raise InputError(
                    f"duplicate time stamp (same as line {int(prev_line[k])}); expected increasing "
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
            c.n_duplicates_dropped += int((~keep).sum())
            ch = ch.slice(keep)
            d = d[~dup]
            lines = lines[~dup]
            if not len(ch):
                continue
        if gap_ns is not None:
            gaps = d > gap_ns
            if gaps.any():
                k = int(np.argmax(gaps))
                if gap_policy == "error":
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
        yield ch
