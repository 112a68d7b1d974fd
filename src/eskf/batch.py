"""Many filters at once: :class:`StateBatch` and :func:`propagate_batch`.

:func:`propagate_batch` propagates B filters that share one time grid (Monte Carlo runs,
sensitivity studies, a fleet of equally sampled logs) in compiled calls that release the GIL:
the runs are spread over the cores (by default one ``prange`` call when it is safe, else Python
threads over chunks of B; see ``mode``), and each run is exactly one
:meth:`eskf.propagator.Propagator.propagate` call's computation. The
compiled batch kernels (:mod:`eskf._kernels.batch`) load on the first call only; ``import eskf``
never imports numba.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ArgumentError
from .state import IMU_DIM, NominalState

__all__ = ["StateBatch", "BatchResult", "propagate_batch"]

logger = logging.getLogger("eskf")

_FIELDS = ("q", "bg", "v", "ba", "p")


def _ro(x, width: int, name: str) -> np.ndarray:
    a = np.array(x, dtype=float, copy=True)
    if a.ndim != 2 or a.shape[1] != width:
        raise ArgumentError(f"StateBatch.{name} must have shape (B, {width}), got {np.shape(x)}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class StateBatch:
    """B nominal states at one time ``t`` (immutable; the arrays are read-only copies).

    Parameters
    ----------
    q : array_like, shape (B, 4)
        JPL quaternions ``q_IG`` ``[x, y, z, w]`` (taken as given: the library's batches are unit).
    bg, v, ba, p : array_like, shape (B, 3)
        Gyro bias [rad/s], velocity ``v_G`` [m/s], accelerometer bias [m/s²], position ``p_G`` [m].
    t : float, default 0.0
        Time [s] of every state.
    """

    q: np.ndarray
    bg: np.ndarray
    v: np.ndarray
    ba: np.ndarray
    p: np.ndarray
    t: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "q", _ro(self.q, 4, "q"))
        n = self.q.shape[0]
        for name in _FIELDS[1:]:
            a = _ro(getattr(self, name), 3, name)
            if a.shape[0] != n:
                raise ArgumentError(f"StateBatch.{name} has {a.shape[0]} rows, q has {n}")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "t", float(self.t))

    @property
    def n(self) -> int:
        """Number of states B."""
        return self.q.shape[0]

    def __len__(self) -> int:
        return self.q.shape[0]

    @classmethod
    def repeat(cls, state: NominalState, n: int) -> StateBatch:
        """``n`` copies of one state (at its time)."""
        return cls(*(np.tile(getattr(state, k), (n, 1)) for k in _FIELDS), t=state.t)

    @classmethod
    def from_states(cls, states: Sequence[NominalState]) -> StateBatch:
        """Stack B states; they must share one time."""
        states = list(states)
        if not states:
            raise ArgumentError("from_states needs at least one state")
        t = states[0].t
        if any(s.t != t for s in states):
            raise ArgumentError("the states of a StateBatch must share one time t")
        return cls(*(np.stack([getattr(s, k) for s in states]) for k in _FIELDS), t=t)

    def state(self, i: int, t: float | None = None) -> NominalState:
        """Run ``i`` as a :class:`~eskf.state.NominalState` (at ``t``, default the batch's time)."""
        return NominalState(q=self.q[i], bg=self.bg[i], v=self.v[i], ba=self.ba[i], p=self.p[i],
                            t=self.t if t is None else t)

    def packed(self) -> np.ndarray:
        """``(B, 16)`` rows ``[q, bg, v, ba, p]`` (a new C-contiguous array)."""
        return np.ascontiguousarray(np.concatenate([getattr(self, k) for k in _FIELDS], axis=1))

    @classmethod
    def from_packed(cls, x: np.ndarray, t: float) -> StateBatch:
        """Inverse of :meth:`packed`."""
        return cls(x[:, 0:4], x[:, 4:7], x[:, 7:10], x[:, 10:13], x[:, 13:16], t=t)

    def take(self, idx) -> StateBatch:
        """The runs ``idx`` (slice or index array) as a new batch."""
        return StateBatch(*(getattr(self, k)[idx] for k in _FIELDS), t=self.t)


@dataclass(frozen=True)
class BatchResult:
    """Result of :func:`propagate_batch`; unpacks as ``state, P = result``.

    Attributes
    ----------
    state : StateBatch
        The B states at ``t_end``.
    P : ndarray, shape (B, 15, 15)
        The propagated covariances.
    healthy : ndarray, shape (B,), bool
        The final covariance passed the PSD check (as ``PropagationResult.health.ok``).
    compiled : bool
        The compiled batch kernel ran (``False``: the Python loop fallback).
    """

    state: StateBatch
    P: np.ndarray
    healthy: np.ndarray
    compiled: bool

    def __iter__(self):
        return iter((self.state, self.P))


def _loop(propagator, states: StateBatch, P, t, W, A, t_end) -> BatchResult:
    """The reference: one :meth:`Propagator.propagate` per run."""
    B = states.n
    X = np.empty((B, 16))
    Po = None
    healthy = np.empty(B, dtype=bool)
    for b in range(B):
        r = propagator.propagate(states.state(b), P[b if P.shape[0] > 1 else 0], t, W[b], A[b], t_end=t_end)
        if Po is None:
            Po = np.empty((B,) + r.P.shape)
        X[b] = r.state.to_vector()
        Po[b] = r.P
        healthy[b] = r.health.ok
    return BatchResult(StateBatch.from_packed(X, r.state.t), Po, healthy, False)


def _threads(workers: int | None, B: int) -> int:
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(int(workers), B))


_MODES = ("auto", "threads", "prange")
# ``mode="auto"`` runs the prange kernel only while it holds this lock, so at most one parallel
# region of this module runs at a time in the process (numba's workqueue layer aborts the process
# when two threads enter one at once), and never in a fork child of a process whose OpenMP layer
# has started (GNU OpenMP aborts there). Otherwise it runs the thread chunks, safe everywhere.
_PRANGE_LOCK = threading.Lock()
_PRANGE_MIN_RUNS_PER_THREAD = 4  # below this the region's start-up outweighs the work it spreads
_prange_forbidden = False


def _after_fork_in_child() -> None:
    global _prange_forbidden, _PRANGE_LOCK
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    if parallel is not None and getattr(parallel, "_is_initialized", False) \
            and getattr(parallel, "_threading_layer", None) not in ("workqueue", "tbb"):
        _prange_forbidden = True
    _PRANGE_LOCK = threading.Lock()  # a thread of the parent may have held it at the fork


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def _run_prange(kernel, n_thr: int, args) -> None:
    """One ``parallel=True`` call on ``n_thr`` of numba's threads (the caller's setting restored)."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(n_thr, numba.config.NUMBA_NUM_THREADS)))
    try:
        kernel(*args)
    finally:
        numba.set_num_threads(before)


def _run_thread_chunks(kernel, n_thr: int, B: int, args) -> None:
    """``kernel(lo, hi, *args)`` over contiguous chunks of B on ``n_thr`` Python threads."""
    if n_thr == 1:
        kernel(0, B, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    # contiguous chunks, a few per thread (balance when a core is busy with other work)
    edges = np.linspace(0, B, min(B, 4 * n_thr) + 1).astype(int)
    with ThreadPoolExecutor(n_thr) as ex:
        futs = [ex.submit(kernel, int(lo), int(hi), *args)
                for lo, hi in zip(edges[:-1], edges[1:], strict=True) if hi > lo]
        for f in futs:
            f.result()


def _dispatch(mode: str, local: bool, n_thr: int, B: int, args) -> str:
    """Run the batch kernels as ``mode`` asks; returns the mode that ran (``"threads"``/``"prange"``)."""
    from ._kernels import batch as kb

    prange_kernel = kb.local_prange if local else kb.generic_prange
    range_kernel = kb.local_range if local else kb.generic_range
    if mode == "prange":  # as asked, but one region at a time (waits for another thread's)
        with _PRANGE_LOCK:
            _run_prange(prange_kernel, n_thr, args)
        return "prange"
    if mode == "auto" and n_thr > 1 and B >= _PRANGE_MIN_RUNS_PER_THREAD * n_thr and not _prange_forbidden \
            and _PRANGE_LOCK.acquire(blocking=False):
        try:
            _run_prange(prange_kernel, n_thr, args)
        finally:
            _PRANGE_LOCK.release()
        return "prange"
    _run_thread_chunks(range_kernel, n_thr, B, args)
    return "threads"


def propagate_batch(propagator, states, P, t, omega_m, accel_m, t_end=None, *, workers=None,
                    mode: str = "auto") -> BatchResult:
    """Propagate B filters over one shared time grid, spread over the cores.

    Equal (≤ 1e-12 relative; measured ~2e-16 local, 0 ECEF) to B separate
    :meth:`~eskf.propagator.Propagator.propagate` calls ``propagator.propagate(states[b], P[b], t,
    omega_m[b], accel_m[b], t_end)``.

    Parameters
    ----------
    propagator : eskf.propagator.Propagator
        Frame, noise and options shared by every run.
    states : StateBatch or sequence of NominalState
        The B initial states, all at one time ``t0`` (inside the samples' span).
    P : array_like, shape (B, 15, 15) or (15, 15)
        Initial covariances, one per run or one for all (clones: see Notes).
    t : array_like, shape (N,)
        Sample time stamps [s], shared by the runs (non-decreasing).
    omega_m, accel_m : array_like, shape (B, N, 3)
        Measured angular rate [rad/s] and specific force [m/s²] per run.
    t_end : float, optional
        Target time [s] (default ``t[-1]``).
    workers : int, optional
        Threads (default: the CPUs this process may use).
    mode : {"auto", "threads", "prange"}
        How the runs are spread over ``workers`` threads; the results are the same in every mode.

        ``"auto"`` (default): ``"prange"`` when it is safe and worth it, else ``"threads"``. It
        takes ``"prange"`` when at least 4 runs per thread and more than one thread are asked for,
        no other thread of the process is inside this function's ``"prange"`` call (a process-wide
        lock, tried without waiting: a second caller, e.g. another Dask threaded worker, runs its
        thread chunks instead of queueing behind the first, so it never blocks and cannot abort
        numba's workqueue layer), and the process is not a fork child of one whose OpenMP layer
        has started. Measured faster than ``"threads"`` at large B (see ``docs/batch.md``).
        ``"threads"``: Python threads over contiguous chunks of B, each one compiled call without
        the GIL (safe under any caller).
        ``"prange"``: one ``parallel=True`` compiled call on numba's threading layer, always
        (waits for another thread's ``"prange"`` call to end; numba parallel code of your own,
        run at the same time from another thread, is not covered by that lock).

    Returns
    -------
    BatchResult
        ``state`` (:class:`StateBatch` at ``t_end``), ``P (B, 15, 15)``, ``healthy (B,)``;
        ``state, P = result`` unpacks.

    Raises
    ------
    eskf.errors.InputError, CoverageError, TimestampError
        As :meth:`Propagator.propagate` for the first run that fails (e.g. a non-finite sample);
        with ``gap_policy="warn"`` the gap warning is logged once (the grid is shared).

    Notes
    -----
    The compiled batch runs whenever the propagator's own compiled path would (integrators
    euler/midpoint/trapezoid/rk4, ``discretization="van_loan"``, constant or WGS-84 gravity,
    diagonal ``Qc``; local, ECEF and inertial frames) and ``P`` is 15×15. Otherwise — the reference
    backend, other discretisations, numba missing, clones in ``P`` — it falls back to a Python
    loop over :meth:`Propagator.propagate` (same results, no speed-up; ``result.compiled`` is
    ``False``). Memory: O(B·15²) plus the inputs and, per thread, one run's nodes.
    """
    if mode not in _MODES:
        raise ArgumentError(f"mode must be 'auto', 'threads' or 'prange', got {mode!r}")
    if not isinstance(states, StateBatch):
        states = StateBatch.from_states(states)
    B = states.n
    if B == 0:
        raise ArgumentError("propagate_batch needs at least one state")
    t = np.ascontiguousarray(np.asarray(t, dtype=float).reshape(-1))
    N = t.shape[0]
    W = np.ascontiguousarray(np.asarray(omega_m, dtype=float))
    A = np.ascontiguousarray(np.asarray(accel_m, dtype=float))
    if W.shape != (B, N, 3) or A.shape != (B, N, 3):
        raise ArgumentError(f"omega_m and accel_m must have shape (B, N, 3) = ({B}, {N}, 3); got {W.shape} and {A.shape}")
    P = np.asarray(P, dtype=float)
    if P.ndim == 2:
        P = P[None]
    if P.ndim != 3 or P.shape[1] != P.shape[2] or P.shape[0] not in (1, B):
        raise ArgumentError(f"P must have shape (B, n, n) or (n, n) with B = {B}; got {np.shape(P)}")
    te = (float(t[-1]) if N else states.t) if t_end is None else float(t_end)
    fast = propagator._fast_params()
    if fast is False or P.shape[1] != IMU_DIM:
        return _loop(propagator, states, P, t, W, A, t_end)
    fpar = np.empty(13)
    fpar[0:12] = fast.qc
    fpar[12] = np.inf if propagator.gap_threshold is None else float(propagator.gap_threshold)
    P = np.ascontiguousarray(P)
    X = states.packed()
    Xo = np.empty((B, 16))
    Po = np.empty((B, IMU_DIM, IMU_DIM))
    st = np.zeros((B, 4), dtype=np.int64)
    t0 = states.t
    lim = propagator.extrapolation_limit
    model = propagator._model_id
    local = fast.closed_form_local
    common = (t, W, A, X, P, fpar, np.ascontiguousarray(fast.omega_G, dtype=float),
              np.ascontiguousarray(fast.gravity_vector, dtype=float), np.ascontiguousarray(fast.gravity_params, dtype=float),
              t0, te, lim, model, fast.integrator_id, bool(fast.hold))
    extra = () if local else (bool(fast.rotating), int(fast.gravity_mode), int(fast.phi_order))
    outs = (Xo, Po, st)
    ran = _dispatch(mode, local, _threads(workers, B), B, common + extra + outs)
    logger.debug("propagate_batch: %d runs, %s kernel, mode %s", B, "local" if local else "generic", ran)
    failed = np.flatnonzero(st[:, 0] != 0)
    gaps = np.flatnonzero(st[:, 2] > 0)
    if failed.size or (gaps.size and propagator.gap_policy != "ignore"):
        # the single-run call raises (or, for gaps with policy "warn", logs once) with its own message
        b = int(failed[0] if failed.size else gaps[0])
        propagator.propagate(states.state(b), P[b if P.shape[0] > 1 else 0], t, W[b], A[b], t_end=t_end)
        if st[b, 0] != 0:  # pragma: no cover - the single-run call raised above
            raise AssertionError(f"batch run {b}: compiled preparation status {int(st[b, 0])}")
    healthy = st[:, 3] == 1
    if not healthy.all():
        from .health import check_covariance

        for b in np.flatnonzero(~healthy):
            healthy[b] = check_covariance(
                Po[b], tol=propagator.psd_tolerance, where=f"of batch run {int(b)} after propagation to t={te!r} s",
                exact=True,
            ).ok
    Xo.setflags(write=False)
    return BatchResult(StateBatch.from_packed(Xo, te), Po, healthy, True)
