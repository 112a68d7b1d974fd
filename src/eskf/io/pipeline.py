"""Chunked propagation of a recorded IMU stream (bounded memory, exact across chunk borders).

:func:`propagate_stream` feeds :meth:`eskf.propagator.Propagator.propagate` block by block. The
state, the covariance and the last sample of a block are carried into the next one, so the
linear interpolation of the IMU between samples and the propagation are the same as in one
call over the whole stream. Outputs (every N-th sample, or at given time stamps) are handed to a
callback as they are produced, so writers can stream them to disk.

Times: the propagator runs on seconds relative to the start time ``t0_ns`` (exact to the ns
for recordings up to months long); outputs carry integer ns on the recording clock.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from eskf.errors import InputError
from eskf.io._common import ImuChunk, concat_chunks, ns_to_seconds_str
from eskf.propagator import sample_stencil

__all__ = ["OutputBatch", "StreamSummary", "propagate_stream", "fraction_from_marks"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OutputBatch:
    """Propagated states at output times.

    Attributes
    ----------
    t_ns : numpy.ndarray, shape (M,), int64
        Output times [ns] on the recording clock.
    q_IG : numpy.ndarray, shape (M, 4)
        JPL attitude (x, y, z, w).
    p_G, v_G, bg, ba : numpy.ndarray, shape (M, 3)
        Position [m], velocity [m/s], gyroscope bias [rad/s], accelerometer bias [m/s²].
    P_diag : numpy.ndarray, shape (M, 15)
        Error-state variances (order θ, bg, v, ba, p).
    P : numpy.ndarray, shape (M, 15, 15) or None
        Full IMU covariance (``covariance="full"``).
    P_pp : numpy.ndarray, shape (M, 3, 3) or None
        Position block ``P[12:15, 12:15]`` [m²] (``covariance="full"`` or ``"pp"``).
    """

    t_ns: np.ndarray
    q_IG: np.ndarray
    p_G: np.ndarray
    v_G: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    P_diag: np.ndarray
    P: np.ndarray | None = None
    P_pp: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass
class StreamSummary:
    """What :func:`propagate_stream` did."""

    n_used: int = 0
    n_before: int = 0
    n_after: int = 0
    n_outputs: int = 0
    n_gaps: int = 0
    t0_ns: int = 0
    t_end_ns: int = 0
    wall_s: float = 0.0
    final_state: object = None
    final_P: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


def fraction_from_marks(marks: list, t_start_ns: int, t_first_ns: int):
    """A ``fraction_at`` for :func:`propagate_stream` from the reader's position in its source.

    Parameters
    ----------
    marks : list of (int, float)
        ``(last time stamp [ns] of a chunk, reader's fraction of the source consumed after it)``,
        appended in reading order (by the reading thread, while the propagation runs).
    t_start_ns : int
        Start of the propagation [ns].
    t_first_ns : int
        First sample of the stream [ns] (fraction 0).

    Returns
    -------
    callable
        ``t_ns -> fraction`` of ``[t_start, end of stream]`` done, interpolated linearly in the marks
        (rows of a text file take about the same bytes each; a bar only needs an estimate).
    """
    import bisect

    def source_fraction(t_ns: int) -> float:
        n = len(marks)  # a snapshot: the reading thread only appends
        ts = [m[0] for m in marks[:n]]
        k = bisect.bisect_left(ts, t_ns)
        lo_t, lo_p = (t_first_ns, 0.0) if k == 0 else marks[k - 1]
        if k == n:
            return lo_p
        hi_t, hi_p = marks[k]
        return lo_p + (hi_p - lo_p) * (t_ns - lo_t) / max(1, hi_t - lo_t)

    def fraction_at(t_ns: int) -> float | None:
        if not marks:
            return None
        f0 = source_fraction(t_start_ns)
        return max(0.0, min(1.0, (source_fraction(t_ns) - f0) / max(1e-12, 1.0 - f0)))

    return fraction_at


def _rel(t_ns: np.ndarray, epoch: int) -> np.ndarray:
    return (t_ns - epoch).astype(np.float64) * 1e-9


def _check_finite(res, blk: ImuChunk, t_rel: np.ndarray, epoch: int, path: str) -> None:
    """Raise :class:`~eskf.errors.NonFiniteStateError` if the state or covariance of ``res`` (a
    propagation result, None if the propagator could not even form a finite state) is not
    finite, naming the first sample where it happened (time and input line)."""
    from eskf.errors import NonFiniteStateError

    if res is not None:
        st = res.state
        ok = all(np.isfinite(getattr(st, k)).all() for k in ("q", "p", "v", "bg", "ba")) and np.isfinite(res.P).all()
        if ok:
            return
    k = 0
    h = None if res is None else res.history
    if h is not None:
        bad = ~np.isfinite(h.P_diag).all(axis=1)
        for name in ("q", "p", "v", "bg", "ba"):
            bad |= ~np.isfinite(getattr(h, name)).all(axis=1)
        if bad.any():
            t_bad = float(h.t[int(np.argmax(bad))])
            k = min(int(np.searchsorted(t_rel, t_bad, side="left")), len(blk) - 1)
            where = f"at t = {ns_to_seconds_str(int(blk.t_ns[k]))} s"
        else:
            where = f"at the end of the block of lines {int(blk.line[0])}-{int(blk.line[-1])}"
    else:
        where = f"in the block of lines {int(blk.line[0])}-{int(blk.line[-1])}"
    raise NonFiniteStateError(
        f"the propagated state or covariance became non-finite (NaN/Inf) {where}; expected finite "
        "IMU samples and noise values (check this sample and the configuration)",
        file=path or None,
        line=int(blk.line[k]),
    )


def propagate_stream(
    propagator,
    state0,
    P0,
    chunks: Iterable[ImuChunk],
    t0_ns: int,
    t1_ns: int | None = None,
    every: int = 1,
    at_ns: np.ndarray | None = None,
    covariance: str = "diag",
    on_output: Callable[[OutputBatch], None] | None = None,
    progress: Callable[[float | None], None] | None = None,
    block: int = 2048,
    path: str = "",
    fraction_at: Callable[[int], float | None] | None = None,
) -> StreamSummary:
    """Propagate a filter state over a chunked IMU stream.

    Parameters
    ----------
    propagator : eskf.propagator.Propagator
        Configured propagator.
    state0 : eskf.state.NominalState
        Initial nominal state; its ``t`` is ignored (the start time is ``t0_ns``).
    P0 : numpy.ndarray, shape (15, 15)
        Initial error covariance.
    chunks : iterable of ImuChunk
        Validated IMU chunks (increasing time stamps).
    t0_ns : int
        Start time [ns]; a sample at or before it must exist.
    t1_ns : int, optional
        End time [ns]; default the last sample.
    every : int
        Output every ``every``-th sample (counting from the start node), plus the end state.
        Ignored if ``at_ns`` is given.
    at_ns : numpy.ndarray, shape (K,), int64, optional
        Output exactly at these times (those inside ``[t0, t1]``), interpolating the IMU.
    covariance : {"diag", "pp", "full"}
        What outputs carry besides the variances: also the 3×3 position block (``"pp"``, e.g. for
        rotated 3σ ellipsoids) or the full 15×15 covariance (``"full"``, with the position block).
    on_output : callable, optional
        Receives each :class:`OutputBatch`.
    progress : callable, optional
        Called after every block (``block`` samples) with the fraction of ``[t0, t1]`` done, so a
        progress bar moves during a long propagation. Without ``t1_ns``: ``fraction_at(t)`` of the
        time ``t`` propagated to if given, else None.
    block : int
        Samples per propagator call.
    path : str
        Source file, for messages.
    fraction_at : callable, optional
        Maps a time [ns] to the fraction of the stream up to it (0 … 1), e.g. from the reader's
        position in the file (:func:`fraction_from_marks`); used when ``t1_ns`` is None.

    Returns
    -------
    StreamSummary

    Raises
    ------
    InputError
        If the stream does not cover ``t0`` or ``t1``.
    NonFiniteStateError
        If the state or covariance becomes non-finite (names the sample's time and line).
    """
    wall0 = time.perf_counter()
    if every < 1:
        raise ValueError("every must be >= 1")
    if covariance not in ("diag", "pp", "full"):
        raise ValueError(f"covariance must be 'diag', 'pp' or 'full', got {covariance!r}")
    run = _StreamRun(propagator, state0, P0, t0_ns, t1_ns, every, at_ns, covariance, on_output, progress, block,
                     path, fraction_at)
    for ch in chunks:
        if not run.take(ch):
            break
    summ = run.finish()
    summ.wall_s = time.perf_counter() - wall0
    return summ


class _StreamRun:
    """One :func:`propagate_stream` call: what it carries from chunk to chunk, and its steps.

    The steps, in stream order: :meth:`take` each chunk (first :meth:`_start`, which keeps the
    stencil's samples at or before ``t0``; then :meth:`_trim_to_end` at ``t1`` and
    :meth:`_run_full_blocks`), and :meth:`finish` (the last, shorter block and the coverage
    checks). Each block call, :meth:`_run_block`, propagates over ``block`` samples plus the sample
    model's stencil as context (``eskf.propagator.sample_stencil``; cubic: two samples at/before
    the state time, two at/after the block's end), so the interpolation sees the same neighbours as
    one call over the whole stream.
    """

    def __init__(self, propagator, state0, P0, t0_ns, t1_ns, every, at_ns, covariance, on_output, progress,
                 block, path, fraction_at):
        self.propagator = propagator
        self.epoch = int(t0_ns)
        self.summ = StreamSummary(t0_ns=self.epoch)
        self.state = state0.replace(t=0.0)
        self.P = np.array(P0, dtype=float)
        self.t1_ns = t1_ns
        self.every = every
        self.covariance = covariance
        self.on_output = on_output
        self.progress = progress
        self.block = block
        self.path = path
        self.fraction_at = fraction_at
        self.at_ns = None
        self.at_ptr = 0
        if at_ns is not None:
            at_ns = np.asarray(at_ns, dtype=np.int64)
            mask = at_ns >= self.epoch
            if t1_ns is not None:
                mask &= at_ns <= int(t1_ns)
            self.at_ns = np.unique(at_ns[mask])
        self.node_count = 0
        self.emitted_start = False
        self.started = False  # the start is inside the stream
        self.done = False
        self.last_sample_ns: int | None = None
        self.span = None if t1_ns is None else max(1, int(t1_ns) - self.epoch)
        self.stencil = sample_stencil(getattr(propagator, "sample_model", "cubic"))
        # samples of one block call: the block, the stencil's context before its start and after its
        # end (the end is a sample); the next call starts ``block`` samples on
        self.n_call = block + self.stencil.before + self.stencil.after - 1
        self.pending: list[ImuChunk] = []  # samples at or before t0 while no chunk reaches past it
        self.buf: ImuChunk | None = None  # samples not yet propagated over, with the stencil's context

    # ------------------------------------------------------------------ outputs
    def _emit(self, t_ns, q, p, v, bg, ba, Pd, Pf, Ppp):
        self.summ.n_outputs += len(t_ns)
        if self.on_output is not None:
            self.on_output(OutputBatch(t_ns, q, p, v, bg, ba, Pd, Pf, Ppp))

    def _emit_state(self, st, Pm, t_ns):
        cov = self.covariance
        self._emit(
            np.array([t_ns], dtype=np.int64),
            st.q[None].copy(),
            st.p[None].copy(),
            st.v[None].copy(),
            st.bg[None].copy(),
            st.ba[None].copy(),
            np.diag(Pm)[None, :15].copy(),
            Pm[None, :15, :15].copy() if cov == "full" else None,
            Pm[None, 12:15, 12:15].copy() if cov != "diag" else None,
        )

    def _report_progress(self, t_end_ns: int) -> None:
        if self.progress is None:
            return
        if self.span is not None:
            self.progress(min(1.0, (t_end_ns - self.epoch) / self.span))
        else:
            self.progress(None if self.fraction_at is None else self.fraction_at(t_end_ns))

    # ------------------------------------------------------------------ one block
    def _propagate(self, blk, t_rel, *args, **kw):
        """``propagator.propagate(*args, **kw)``, a non-finite result named by its sample."""
        from eskf.errors import CoverageError, NonFiniteError, TimestampError

        # non-finite results are detected below; numpy's overflow warnings would only add noise
        try:
            with np.errstate(all="ignore"):
                res = self.propagator.propagate(*args, **kw)
        except ValueError as exc:  # eskf.errors.NonFiniteError (a ValueError) from the state
            if isinstance(exc, (TimestampError, CoverageError)) or not (
                isinstance(exc, NonFiniteError) or "finite" in str(exc)
            ):
                raise
            res = None  # the state could not even be formed: NaN/Inf inside the block
        _check_finite(res, blk, t_rel, self.epoch, self.path)
        return res

    def _run_block(self, blk: ImuChunk, t_end_ns: int, final: bool = False) -> None:
        """Propagate over ``blk`` up to ``t_end_ns``, emitting the outputs on the way."""
        from eskf.errors import CoverageError, TimestampError

        t_rel = _rel(blk.t_ns, self.epoch)
        self.summ.n_used += int(((t_rel > self.state.t) & (blk.t_ns <= t_end_ns)).sum())
        try:
            if self.at_ns is None:
                self._block_every(blk, t_rel, (t_end_ns - self.epoch) * 1e-9, final)
            else:
                self._block_at(blk, t_rel, t_end_ns)
        except (TimestampError, CoverageError) as exc:
            raise InputError(str(exc), file=self.path or None, line=int(blk.line[0])) from None
        self._report_progress(t_end_ns)

    def _block_every(self, blk, t_rel, t_end: float, final: bool) -> None:
        """One call with the node history; the nodes whose global index is a multiple of ``every``."""
        cov, every = self.covariance, self.every
        res = self._propagate(
            blk, t_rel, self.state, self.P, t_rel, blk.omega, blk.accel, t_end=t_end, return_history=cov
        )
        h = res.history
        nh = h.t.shape[0]
        # nodes 1 .. nh-1 whose global index is a multiple of ``every``: a strided slice
        # (views, no gather copies); the end node is appended on the final block
        first = (-self.node_count) % every or every
        sel = slice(first, nh, every)
        n_sel = len(range(first, nh, every))
        if final and (n_sel == 0 or (nh - 1 - first) % every != 0):
            sel = np.append(np.arange(first, nh, every), nh - 1)
            n_sel += 1
        self.node_count += nh - 1
        if n_sel:
            t_out = self.epoch + np.rint(h.t[sel] * 1e9).astype(np.int64)
            self._emit(
                t_out,
                h.q[sel],
                h.p[sel],
                h.v[sel],
                h.bg[sel],
                h.ba[sel],
                h.P_diag[sel],
                h.P[sel] if cov == "full" else None,
                h.P_pp[sel] if cov != "diag" else None,
            )
        self.summ.n_gaps += res.n_gaps
        self.state, self.P = res.state, res.P

    def _block_at(self, blk, t_rel, t_end_ns: int) -> None:
        """One call per ``--at`` time inside the block (with the stencil's samples), then to its end."""
        at_ns = self.at_ns
        targets = []
        while self.at_ptr < at_ns.size and at_ns[self.at_ptr] <= t_end_ns:
            targets.append(int(at_ns[self.at_ptr]))
            self.at_ptr += 1
        st = self.stencil
        for tg in targets + [t_end_ns]:
            tg_rel = (tg - self.epoch) * 1e-9
            if tg_rel > self.state.t:
                lo = max(int(np.searchsorted(t_rel, self.state.t, side="right")) - st.before, 0)
                hi = min(int(np.searchsorted(t_rel, tg_rel, side="left")) + st.after, t_rel.size)
                res = self._propagate(
                    blk, t_rel, self.state, self.P, t_rel[lo:hi], blk.omega[lo:hi], blk.accel[lo:hi], t_end=tg_rel
                )
                self.summ.n_gaps += res.n_gaps
                self.state, self.P = res.state, res.P
            if tg in targets:
                self._emit_state(self.state, self.P, tg)

    # ------------------------------------------------------------------ the stream
    def take(self, ch: ImuChunk) -> bool:
        """Consume one chunk; ``False`` once the end time is reached (the rest is not needed)."""
        if self.done:
            self.summ.n_after += len(ch)
            return True
        if not len(ch):
            return True
        self.last_sample_ns = int(ch.t_ns[-1])
        if self.buf is None:
            if not self._start(ch):
                return True
        else:
            self.buf = concat_chunks([self.buf, ch])
        if self.t1_ns is not None:
            self._trim_to_end()
        self._run_full_blocks()
        return not self.done

    def _start(self, ch: ImuChunk) -> bool:
        """Look for the start time ``t0`` in ``ch``; ``True`` once the buffer starts there (with
        the stencil's samples at or before it), ``False`` while every sample is at or before it."""
        epoch = self.epoch
        k = int(np.searchsorted(ch.t_ns, epoch, side="right"))  # samples <= t0
        if k == 0 and not self.pending:
            raise InputError(
                f"start time {ns_to_seconds_str(epoch)} s is before the first IMU sample "
                f"({ns_to_seconds_str(int(ch.t_ns[0]))} s); expected a start inside the stream",
                file=self.path or None,
                line=int(ch.line[0]),
            )
        pre = concat_chunks(self.pending + [ch.slice(slice(0, k))])
        keep_n = min(self.stencil.before, len(pre))
        self.summ.n_before += len(pre) - keep_n
        if k == len(ch):
            self.pending = [pre.slice(slice(len(pre) - keep_n, None))]
            return False
        self.buf = concat_chunks([pre.slice(slice(len(pre) - keep_n, None)), ch.slice(slice(k, None))])
        self.pending = []
        self.summ.n_used += 1
        self.started = True
        if not self.emitted_start:
            if self.at_ns is None or (self.at_ns.size and self.at_ns[0] == epoch):
                if self.at_ns is not None:
                    self.at_ptr += 1
                self._emit_state(self.state, self.P, epoch)
            self.emitted_start = True
        return True

    def _trim_to_end(self) -> None:
        """Drop the samples beyond the stencil after ``t1`` (counted), once the buffer reaches it."""
        buf, after = self.buf, self.stencil.after
        k = int(np.searchsorted(buf.t_ns, self.t1_ns, side="left"))  # first sample >= t1
        if k + after <= len(buf):
            self.summ.n_after += len(buf) - (k + after)
            self.buf = buf.slice(slice(0, k + after))
            self.done = True

    def _run_full_blocks(self) -> None:
        """Propagate every whole block call the buffer holds (ending before ``t1``)."""
        n_call = self.n_call
        while len(self.buf) >= n_call:
            sub = self.buf.slice(slice(0, n_call))
            t_end_ns = int(sub.t_ns[n_call - self.stencil.after])
            if self.t1_ns is not None and t_end_ns >= self.t1_ns:
                break
            self._run_block(sub, t_end_ns)
            self.buf = self.buf.slice(slice(self.block, None))

    def finish(self) -> StreamSummary:
        """The last block (to ``t1`` or the last sample), the coverage checks, and the summary."""
        buf, t1_ns, epoch = self.buf, self.t1_ns, self.epoch
        if buf is not None and t1_ns is not None and not self.done:
            k = int(np.searchsorted(buf.t_ns, t1_ns, side="left"))
            self.done = k < len(buf)
        if buf is not None and (self.done or t1_ns is None):
            t_end_ns = int(t1_ns) if t1_ns is not None else int(buf.t_ns[-1])
            if t_end_ns > epoch + int(round(self.state.t * 1e9)) or (self.at_ns is None and self.node_count == 0):
                self._run_block(buf, t_end_ns, final=True)
        last = ns_to_seconds_str(self.last_sample_ns) if self.last_sample_ns is not None else "?"
        if not self.started:
            raise InputError(
                f"start time {ns_to_seconds_str(epoch)} s is after the last IMU sample ({last} s); "
                "expected a start inside the stream",
                file=self.path or None,
            )
        if t1_ns is not None and not self.done:
            raise InputError(
                f"end time {ns_to_seconds_str(int(t1_ns))} s is after the last IMU sample ({last} s); "
                "expected --to inside the stream",
                file=self.path or None,
            )
        summ = self.summ
        summ.t_end_ns = epoch + int(round(self.state.t * 1e9))
        summ.final_state = self.state
        summ.final_P = self.P
        return summ
