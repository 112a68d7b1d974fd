"""The IMU timestamp policy: repeated stamps and gaps (one owner for every entry point).

A :class:`TimestampPolicy` says what happens when two IMU samples carry the same time stamp
(``duplicates``) and when consecutive stamps are further apart than ``gap_threshold`` seconds
(``gap_policy``). Decreasing stamps are always an error (:func:`eskf._checks.check_imu_increasing`
for arrays, :func:`eskf.io.validate.validate_chunks` for files), and so is a non-finite one.

Two defaults, one per kind of entry point, on purpose:

:data:`ARRAY_DEFAULTS` — the library on arrays (:class:`~eskf.propagator.Propagator`,
:func:`~eskf.batch.propagate_batch`, :class:`~eskf.filter.Filter`)
    ``duplicates="drop"`` (counted in ``PropagationResult.n_duplicates``), no gap threshold, and
    ``gap_policy="warn"`` once a threshold is set. The caller is a program (a live driver, a
    simulation, a resampler): a repeated packet or a dropped one must not stop a running filter,
    and the counts are in the result for the caller to act on.
:data:`FILE_DEFAULTS` — recordings read from files (the YAML config's ``propagation`` section, and
so ``eskf propagate``, ``eskf batch``, ``eskf allan``)
    ``duplicates="error"``, ``gap_policy="error"`` with the config's threshold (10 nominal sample
    periods by default). A file is a record of the logger: a repeated stamp or a gap is a fault of
    the recording, reported once with the file and line before anything is propagated, and the
    message names the setting that accepts it (``propagation.duplicates: drop``, ``gap_policy``).

The :class:`~eskf.filter.Filter` also decides about samples *older* than the newest one it
received (``out_of_order``): that is a property of how a stream arrives, not of the time stamps,
and stays a Filter option. Exact repeats of the newest sample are dropped there as here.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

from .errors import ArgumentError, TimestampError

__all__ = ["TimestampPolicy", "DUPLICATE_POLICIES", "GAP_POLICIES", "ARRAY_DEFAULTS", "FILE_DEFAULTS"]

logger = logging.getLogger("eskf")

#: ``duplicates``: ``"drop"`` keeps the first sample of a run of equal stamps (and counts the
#: others); ``"error"`` refuses the input.
DUPLICATE_POLICIES = ("drop", "error")
#: ``gap_policy``: ``"warn"`` logs one warning per call on the ``"eskf"`` logger and goes on;
#: ``"error"`` raises :class:`~eskf.errors.TimestampError`; ``"ignore"`` only counts.
GAP_POLICIES = ("warn", "error", "ignore")


@dataclass(frozen=True, slots=True)
class TimestampPolicy:
    """What to do with repeated IMU time stamps and with gaps (immutable).

    Parameters
    ----------
    duplicates : {"drop", "error"}, default "drop"
        Samples whose stamp equals the previous one.
    gap_threshold : float or None, default None
        Longest accepted step between consecutive samples [s]; ``None``: no gap check.
    gap_policy : {"warn", "error", "ignore"}, default "warn"
        What a step longer than ``gap_threshold`` does.

    Raises
    ------
    ValueError
        (:class:`~eskf.errors.ArgumentError`) an unknown policy or a threshold that is not a
        positive number of seconds.
    """

    duplicates: str = "drop"
    gap_threshold: float | None = None
    gap_policy: str = "warn"

    def __post_init__(self):
        if self.duplicates not in DUPLICATE_POLICIES:
            raise ArgumentError(f"unknown duplicates {self.duplicates!r}; expected one of {DUPLICATE_POLICIES}")
        if self.gap_policy not in GAP_POLICIES:
            raise ArgumentError(f"unknown gap_policy {self.gap_policy!r}; expected one of {GAP_POLICIES}")
        if self.gap_threshold is not None:
            try:
                g = float(self.gap_threshold)
            except (TypeError, ValueError):
                g = math.nan
            if not g > 0.0:  # also NaN; inf: no step is a gap
                raise ArgumentError(f"gap_threshold must be > 0 s or None, got {self.gap_threshold!r}")
            object.__setattr__(self, "gap_threshold", g)

    def replace(self, **changes) -> TimestampPolicy:
        """A copy with ``changes`` (validated again)."""
        return replace(self, **changes)

    def report_gaps(self, message: str, exc_type: type[Exception] = TimestampError, **exc_kw) -> None:
        """Act on gaps found (``message`` describes them): raise ``exc_type(message, **exc_kw)``
        for ``"error"``, log a warning for ``"warn"``, nothing for ``"ignore"``."""
        if self.gap_policy == "error":
            raise exc_type(message, **exc_kw)
        if self.gap_policy == "warn":
            logger.warning(message)


#: The library on arrays: Propagator, propagate_batch, Filter (see the module docstring).
ARRAY_DEFAULTS = TimestampPolicy(duplicates="drop", gap_threshold=None, gap_policy="warn")
#: Recordings read from files: the config's ``propagation`` section (see the module docstring).
FILE_DEFAULTS = TimestampPolicy(duplicates="error", gap_threshold=None, gap_policy="error")
