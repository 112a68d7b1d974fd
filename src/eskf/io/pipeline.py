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

__all__ = ["OutputBatch", "StreamSummary", "propagate_stream"]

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
        Full IMU covariance (if requested).
    """

    t_ns: np.ndarray
    q_IG: np.ndarray
    p_G: np.ndarray
    v_G: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    P_diag: np.ndarray
    P: np.ndarray | None = None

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


def _rel(t_ns: np.ndarray, epoch: int) -> np.ndarray:
    return (t_ns - epoch).astype(np.float64) * 1e-9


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
    progress: Callable[[float], None] | None = None,
    block: int = 2048,
    path: str = "",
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
    covariance : {"diag", "full"}
        Whether outputs carry the full 15×15 covariance.
    on_output : callable, optional
        Receives each :class:`OutputBatch`.
    progress : callable, optional
        Called after every block with the fraction of ``[t0, t1]`` done (None if ``t1_ns`` is
        not given; the caller may then use the reader's own ``progress``).
    block : int
        Samples per propagator call.
    path : str
        Source file, for messages.

    Returns
    -------
    StreamSummary

    Raises
    ------
    InputError
        If the stream does not cover ``t0`` or ``t1``.
    """
    from eskf.errors import CoverageError, TimestampError

    wall0 = time.perf_counter()
    if every < 1:
        raise ValueError("every must be >= 1")
    epoch = int(t0_ns)
    summ = StreamSummary(t0_ns=epoch)
    state = state0.replace(t=0.0)
    P = np.array(P0, dtype=float)
    hist_mode = "full" if covariance == "full" else "diag"
    if at_ns is not None:
        at_ns = np.asarray(at_ns, dtype=np.int64)
        mask = at_ns >= epoch
        if t1_ns is not None:
            mask &= at_ns <= int(t1_ns)
        at_ns = np.unique(at_ns[mask])
        at_ptr = 0
    node_count = 0
    emitted_start = False
    carry: ImuChunk | None = None
    done = False
    last_sample_ns: int | None = None
    span = None if t1_ns is None else max(1, int(t1_ns) - epoch)

    def emit(t_ns, q, p, v, bg, ba, Pd, Pf):
        summ.n_outputs += len(t_ns)
        if on_output is not None:
            on_output(OutputBatch(t_ns, q, p, v, bg, ba, Pd, Pf))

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
        )

    def run_block(blk: ImuChunk, t_end_ns: int):
        nonlocal state, P, node_count, at_ptr
        t_rel = _rel(blk.t_ns, epoch)
        t_end = (t_end_ns - epoch) * 1e-9
        try:
            if at_ns is None:
                res = propagator.propagate(
                    state, P, t_rel, blk.omega, blk.accel, t_end=t_end, return_history=hist_mode
                )
                h = res.history
                idx = np.arange(1, h.t.shape[0])
                gidx = node_count + idx
                sel = idx[(gidx % every) == 0]
                if done and (h.t.shape[0] - 1) not in sel:
                    sel = np.append(sel, h.t.shape[0] - 1)
                node_count += h.t.shape[0] - 1
                if sel.size:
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
                        lo = max(int(np.searchsorted(t_rel, state.t, side="right")) - 1, 0)
                        hi = min(int(np.searchsorted(t_rel, tg_rel, side="left")) + 1, t_rel.size)
                        res = propagator.propagate(
                            state, P, t_rel[lo:hi], blk.omega[lo:hi], blk.accel[lo:hi], t_end=tg_rel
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
            progress(None if span is None else min(1.0, (t_end_ns - epoch) / span))

    pending: list[ImuChunk] = []
    for ch in chunks:
        if done:
            summ.n_after += len(ch)
            continue
        if not len(ch):
            continue
        last_sample_ns = int(ch.t_ns[-1])
        if carry is None:
            # before the start: keep only the last sample at or before t0
            k = int(np.searchsorted(ch.t_ns, epoch, side="right"))
            if k == 0 and not pending:
                raise InputError(
                    f"start time {ns_to_seconds_str(epoch)} s is before the first IMU sample "
                    f"({ns_to_seconds_str(int(ch.t_ns[0]))} s); expected a start inside the stream",
                    file=path or None,
                    line=int(ch.line[0]),
                )
            if k == len(ch):
                summ.n_before += len(pending) + len(ch) - 1
                pending = [ch.slice(slice(-1, None))]
                continue
            if k > 0:
                summ.n_before += len(pending) + k - 1
                ch = ch.slice(slice(k - 1, None))
            elif pending:
                ch = concat_chunks(pending + [ch])
            pending = []
            carry = ch.slice(slice(0, 1))
            if not emitted_start:
                if at_ns is None or (at_ns.size and at_ns[0] == epoch):
                    if at_ns is not None:
                        at_ptr += 1
                    st0 = state
                    emit_state(st0, P, epoch)
                emitted_start = True
            ch = ch.slice(slice(1, None))
        if t1_ns is not None:
            k = int(np.searchsorted(ch.t_ns, t1_ns, side="left"))
            if k < len(ch):
                summ.n_after += len(ch) - k - 1
                ch = ch.slice(slice(0, k + 1))
                done = True
        # process in blocks, each starting with the carried sample
        start = 0
        n = len(ch)
        while start < n:
            stop = min(n, start + block)
            blk = concat_chunks([carry, ch.slice(slice(start, stop))])
            last_block = done and stop == n
            t_end_ns = int(t1_ns) if last_block else int(blk.t_ns[-1])
            summ.n_used += stop - start
            run_block(blk, t_end_ns)
            carry = blk.slice(slice(-1, None))
            start = stop
        if done:
            break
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
    if t1_ns is None and at_ns is None and carry is not None and node_count % every != 0:
        emit_state(state, P, epoch + int(round(state.t * 1e9)))
    summ.t_end_ns = epoch + int(round(state.t * 1e9))
    summ.final_state = state
    summ.final_P = P
    summ.wall_s = time.perf_counter() - wall0
    return summ
