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
    from eskf.errors import CoverageError, NonFiniteError, TimestampError

    wall0 = time.perf_counter()
    if every < 1:
        raise ValueError("every must be >= 1")
    epoch = int(t0_ns)
    summ = StreamSummary(t0_ns=epoch)
    state = state0.replace(t=0.0)
    P = np.array(P0, dtype=float)
    if covariance not in ("diag", "pp", "full"):
        raise ValueError(f"covariance must be 'diag', 'pp' or 'full', got {covariance!r}")
    hist_mode = covariance
    if at_ns is not None:
        at_ns = np.asarray(at_ns, dtype=np.int64)
        mask = at_ns >= epoch
        if t1_ns is not None:
            mask &= at_ns <= int(t1_ns)
        at_ns = np.unique(at_ns[mask])
        at_ptr = 0
    node_count = 0
    emitted_start = False
    carry: ImuChunk | None = None  # set once the start is inside the stream
    done = False
    last_sample_ns: int | None = None
    span = None if t1_ns is None else max(1, int(t1_ns) - epoch)
    stencil = sample_stencil(getattr(propagator, "sample_model", "cubic"))
    # samples of one block call: the block, the stencil's context before its start and after its end
    # (the end is a sample); the next call starts ``block`` samples on
    n_call = block + stencil.before + stencil.after - 1

    def emit(t_ns, q, p, v, bg, ba, Pd, Pf, Ppp):
        summ.n_outputs += len(t_ns)
        if on_output is not None:
            on_output(OutputBatch(t_ns, q, p, v, bg, ba, Pd, Pf, Ppp))

    def emit_state(st, Pm, t_ns):
        emit(
            np.array([t_ns], dtype=np.int64),
            st.q[None].copy(),
            st.p[None].copy(),
            st.v[None].copy(),
            st.bg[None].copy(),
            st.ba[None].copy(),
            np.diag(Pm)[None, :15].copy(),
            Pm[None, :15, :15].copy() if covariance == "full" else None,
            Pm[None, 12:15, 12:15].copy() if covariance != "diag" else None,
        )

    def propagate(blk, t_rel, *args, **kw):
        # non-finite results are detected below; numpy's overflow warnings would only add noise
        try:
            with np.errstate(all="ignore"):
                res = propagator.propagate(*args, **kw)
        except ValueError as exc:  # eskf.errors.NonFiniteError (a ValueError) from the state
            if isinstance(exc, (TimestampError, CoverageError)) or not (
                isinstance(exc, NonFiniteError) or "finite" in str(exc)
            ):
                raise
            res = None  # the state could not even be formed: NaN/Inf inside the block
        _check_finite(res, blk, t_rel, epoch, path)
        return res

    def run_block(blk: ImuChunk, t_end_ns: int, final: bool = False):
        nonlocal state, P, node_count, at_ptr
        t_rel = _rel(blk.t_ns, epoch)
        t_end = (t_end_ns - epoch) * 1e-9
        summ.n_used += int(((t_rel > state.t) & (blk.t_ns <= t_end_ns)).sum())
        try:
            if at_ns is None:
                res = propagate(
                    blk, t_rel, state, P, t_rel, blk.omega, blk.accel, t_end=t_end, return_history=hist_mode
                )
                h = res.history
                nh = h.t.shape[0]
                # nodes 1 .. nh-1 whose global index is a multiple of ``every``: a strided slice
                # (views, no gather copies); the end node is appended on the final block
                first = (-node_count) % every or every
                sel = slice(first, nh, every)
                n_sel = len(range(first, nh, every))
                if final and (n_sel == 0 or (nh - 1 - first) % every != 0):
                    sel = np.append(np.arange(first, nh, every), nh - 1)
                    n_sel += 1
                node_count += nh - 1
                if n_sel:
                    t_out = epoch + np.rint(h.t[sel] * 1e9).astype(np.int64)
                    emit(
                        t_out,
                        h.q[sel],
                        h.p[sel],
                        h.v[sel],
                        h.bg[sel],
                        h.ba[sel],
                        h.P_diag[sel],
                        h.P[sel] if covariance == "full" else None,
                        h.P_pp[sel] if covariance != "diag" else None,
                    )
                summ.n_gaps += res.n_gaps
                state, P = res.state, res.P
            else:
                targets = []
                while at_ptr < at_ns.size and at_ns[at_ptr] <= t_end_ns:
                    targets.append(int(at_ns[at_ptr]))
                    at_ptr += 1
                for tg in targets + [t_end_ns]:
                    tg_rel = (tg - epoch) * 1e-9
                    if tg_rel > state.t:
                        lo = max(int(np.searchsorted(t_rel, state.t, side="right")) - stencil.before, 0)
                        hi = min(int(np.searchsorted(t_rel, tg_rel, side="left")) + stencil.after, t_rel.size)
                        res = propagate(
                            blk, t_rel, state, P, t_rel[lo:hi], blk.omega[lo:hi], blk.accel[lo:hi], t_end=tg_rel
                        )
                        summ.n_gaps += res.n_gaps
                        state, P = res.state, res.P
                    if tg in targets:
                        emit_state(state, P, tg)
        except (TimestampError, CoverageError) as exc:
            raise InputError(
                str(exc), file=path or None, line=int(blk.line[0])
            ) from None
        if progress is not None:
            if span is not None:
                progress(min(1.0, (t_end_ns - epoch) / span))
            else:
                progress(None if fraction_at is None else fraction_at(t_end_ns))

    # Context kept around every propagator call so that the interpolation of the inputs sees the
    # same neighbours as one call over the whole stream: the sample model's stencil
    # (eskf.propagator.sample_stencil; cubic: two samples at/before the state time, two at/after
    # t_end). A block call spans ``block`` samples plus that context.
    pending: list[ImuChunk] = []
    buf: ImuChunk | None = None
    for ch in chunks:
        if done:
            summ.n_after += len(ch)
            continue
        if not len(ch):
            continue
        last_sample_ns = int(ch.t_ns[-1])
        if buf is None:
            k = int(np.searchsorted(ch.t_ns, epoch, side="right"))  # samples <= t0
            if k == 0 and not pending:
                raise InputError(
                    f"start time {ns_to_seconds_str(epoch)} s is before the first IMU sample "
                    f"({ns_to_seconds_str(int(ch.t_ns[0]))} s); expected a start inside the stream",
                    file=path or None,
                    line=int(ch.line[0]),
                )
            pre = concat_chunks(pending + [ch.slice(slice(0, k))])
            if k == len(ch):
                keep_n = min(stencil.before, len(pre))
                summ.n_before += len(pre) - keep_n
                pending = [pre.slice(slice(len(pre) - keep_n, None))]
                continue
            keep_n = min(stencil.before, len(pre))
            summ.n_before += len(pre) - keep_n
            buf = concat_chunks([pre.slice(slice(len(pre) - keep_n, None)), ch.slice(slice(k, None))])
            pending = []
            summ.n_used += 1
            carry = buf
            if not emitted_start:
                if at_ns is None or (at_ns.size and at_ns[0] == epoch):
                    if at_ns is not None:
                        at_ptr += 1
                    emit_state(state, P, epoch)
                emitted_start = True
        else:
            buf = concat_chunks([buf, ch])
        if t1_ns is not None:
            k = int(np.searchsorted(buf.t_ns, t1_ns, side="left"))  # first sample >= t1
            if k + stencil.after <= len(buf):
                summ.n_after += len(buf) - (k + stencil.after)
                buf = buf.slice(slice(0, k + stencil.after))
                done = True
        while len(buf) >= n_call:
            sub = buf.slice(slice(0, n_call))
            t_end_ns = int(sub.t_ns[n_call - stencil.after])
            if t1_ns is not None and t_end_ns >= t1_ns:
                break
            run_block(sub, t_end_ns)
            buf = buf.slice(slice(block, None))
        if done:
            break
    if buf is not None and t1_ns is not None and not done:
        k = int(np.searchsorted(buf.t_ns, t1_ns, side="left"))
        done = k < len(buf)
    if buf is not None and (done or t1_ns is None):
        t_end_ns = int(t1_ns) if t1_ns is not None else int(buf.t_ns[-1])
        if t_end_ns > epoch + int(round(state.t * 1e9)) or (at_ns is None and node_count == 0):
            run_block(buf, t_end_ns, final=True)
    if carry is None:
        last = ns_to_seconds_str(last_sample_ns) if last_sample_ns is not None else "?"
        raise InputError(
            f"start time {ns_to_seconds_str(epoch)} s is after the last IMU sample ({last} s); "
            "expected a start inside the stream",
            file=path or None,
        )
    if t1_ns is not None and not done:
        last = ns_to_seconds_str(last_sample_ns) if last_sample_ns is not None else "?"
        raise InputError(
            f"end time {ns_to_seconds_str(int(t1_ns))} s is after the last IMU sample ({last} s); "
            "expected --to inside the stream",
            file=path or None,
        )
    summ.t_end_ns = epoch + int(round(state.t * 1e9))
    summ.final_state = state
    summ.final_P = P
    summ.wall_s = time.perf_counter() - wall0
    return summ
