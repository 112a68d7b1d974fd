"""The ground truth of ``eskf propagate``: its poses in the recording, the summary's final error."""

from __future__ import annotations

from ._common import _format_seconds


def _truth_for_recording(truth):
    """The truth as the rerun logger's dict (``t_ns``, ``q_IG``, ``p_G``, ``v_G`` if known), or None."""
    import numpy as np

    if truth is None or truth.p_G is None or truth.q_IG is None:
        return None
    ok = np.isfinite(truth.q_IG).all(axis=1) & np.isfinite(truth.p_G).all(axis=1)
    if truth.v_G is not None:
        ok &= np.isfinite(truth.v_G).all(axis=1)
    if ok.all():
        tr = {"t_ns": truth.t_ns, "q_IG": truth.q_IG, "p_G": truth.p_G}
        if truth.v_G is not None:
            tr["v_G"] = truth.v_G
        return tr
    # NaN rows (a BROAD trial's occluded markers) are left out
    tr = {"t_ns": truth.t_ns[ok], "q_IG": truth.q_IG[ok], "p_G": truth.p_G[ok]}
    if truth.v_G is not None:
        tr["v_G"] = truth.v_G[ok]
    return tr if ok.any() else None


#: ``near_ns`` of :func:`eskf.io.initial_state.read_pose_or_state` for the last rows of a file.
_END_OF_FILE = 2**63 - 1


class _TruthPoses:
    """Hands a truth's poses to a recording over the propagated span only, block by block.

    The truth file usually spans the whole recording while a run may cover a few seconds of
    it: only the poses inside ``[t0, t]`` go to the recording, plus at most one on each side
    (the pose at or before ``t0``, the pose at or after the newest ``t``), so that the true
    path covers the estimate's span and the timeline is the run's.

    Parameters
    ----------
    log : eskf.viz.rerun_logger.RerunLogger
        The recording.
    truth : dict
        ``t_ns`` (M,) increasing, ``q_IG`` (M, 4), ``p_G`` (M, 3) (:func:`_truth_for_recording`).
    t0_ns : int
        Start of the propagation [ns].
    """

    def __init__(self, log, truth: dict, t0_ns: int) -> None:
        import numpy as np

        self.log = log
        self.truth = truth
        self.next = max(int(np.searchsorted(truth["t_ns"], t0_ns, "right")) - 1, 0)

    def upto(self, t_ns: int) -> None:
        """Log the poses not yet logged up to the first one at or after ``t_ns`` [ns]."""
        import numpy as np

        t = self.truth["t_ns"]
        stop = min(int(np.searchsorted(t, t_ns, "left")) + 1, t.shape[0])
        if stop > self.next:
            sl = slice(self.next, stop)
            self.log.log_truth_states(t[sl], self.truth["q_IG"][sl], self.truth["p_G"][sl])
            self.next = stop


class _LastRowInTruth:
    """The newest output row (time [ns], position [m]) inside the truth's time span.

    Fed the output rows in time order (:meth:`see`); ``t_ns`` is None while no row was inside.
    The span is ``[truth.t_ns[0], truth.t_ns[-1]]``: the file's first and last stamps, also
    for a window of the ``--init`` file read around the end of the run.
    """

    def __init__(self, truth) -> None:
        self.t_first = int(truth.t_ns[0])
        self.t_last = int(truth.t_ns[-1])
        self.t_ns: int | None = None
        self.p_G = None

    def see(self, t_ns, p_G) -> None:
        import numpy as np

        k = int(np.searchsorted(t_ns, self.t_last, "right")) - 1
        if k >= 0 and t_ns[k] >= self.t_first:
            self.t_ns, self.p_G = int(t_ns[k]), np.array(p_G[k], dtype=float)


def _final_error(truth, t_ns: int, p_G) -> float:
    """``|p_truth(t_ns) - p_G|`` [m], the truth's position interpolated linearly at ``t_ns``."""
    import numpy as np

    p = np.array([np.interp(t_ns, truth.t_ns, truth.p_G[:, i]) for i in range(3)])
    return float(np.linalg.norm(p - np.asarray(p_G, dtype=float)))


def _final_error_line(truth, summ, in_truth: _LastRowInTruth, reread=None) -> str:
    """The summary line of the final position error against the truth.

    At the end of the run when the truth covers it; when the run ends after the truth, at the
    last output row the truth covers, and the line says so (where the truth ends, how long
    before the end of the run); when no output row is inside the truth, why there is no error.

    Parameters
    ----------
    truth : StateTrajectory
        The truth (positions), the whole file or, with ``reread``, a window of it
        (:func:`~eskf.io.initial_state.read_pose_or_state` with ``near_ns``: the first row,
        the rows around one time, the last rows if that time is past the file).
    summ : StreamSummary
        The run (``t0_ns``, ``t_end_ns``, ``final_state``).
    in_truth : _LastRowInTruth
        The last output row inside the truth's span.
    reread : callable, optional
        ``reread(t_ns) -> StateTrajectory``: the window around ``t_ns``, used when ``truth``
        is a window whose consecutive rows do not bracket the time of the error.
    """
    import numpy as np

    t_end = summ.t_end_ns
    t_first, t_last = int(truth.t_ns[0]), int(truth.t_ns[-1])
    if t_first <= t_end <= t_last:
        t_ref, p_ref, where = t_end, summ.final_state.p, ""
    elif in_truth.t_ns is not None:
        t_ref, p_ref = in_truth.t_ns, in_truth.p_G
        where = (
            f" at {_format_seconds(t_ref)} s, the last output row inside the truth: the truth ends "
            f"at {_format_seconds(t_last)} s, {(t_end - t_last) * 1e-9:.3f} s before the end of the "
            f"run ({_format_seconds(t_end)} s)"
        )
    else:
        return (
            f"eskf: final position error vs truth not computed: the truth ({_format_seconds(t_first)}"
            f" .. {_format_seconds(t_last)} s) covers no output row of the run "
            f"({_format_seconds(summ.t0_ns)} .. {_format_seconds(t_end)} s)"
        )
    # a window: only its rows from the second on are consecutive rows of the file
    if reread is not None and not (truth.t_ns.shape[0] >= 2 and truth.t_ns[1] <= t_ref <= t_last):
        truth = reread(t_ref)
    err = _final_error(truth, t_ref, p_ref)
    if not np.isfinite(err):  # NaN truth rows around t_ref (occluded markers, BROAD)
        return (
            f"eskf: final position error vs truth not computed: the truth has no valid position "
            f"at {_format_seconds(t_ref)} s (missing or occluded rows)"
        )
    return f"eskf: final position error vs truth {err:.4g} m{where}"
