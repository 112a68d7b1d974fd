"""Stochastic cloning of the IMU pose for MSCKF (augment and marginalise the covariance).

A clone is the pose part ``[δθ, p̃]`` of the IMU error at the time it is taken. The augmented error
state is ``[δx_IMU (15), clone_0 (6), …, clone_{K-1} (6)]``; see :func:`eskf.state.clone_slice`.
"""

from __future__ import annotations

import numpy as np

from .errors import CloneIndexError
from .state import CLONE_DIM, IMU_DIM, THETA, n_clones
from .state import P as P_

__all__ = ["clone_jacobian", "augment_clone", "remove_clone", "CovarianceBuffer"]


def clone_jacobian(dim: int) -> np.ndarray:
    """Jacobian ``J`` (6, dim) of a new clone ``[δθ_c, p̃_c]`` with respect to the current error state.

    The clone copies the IMU attitude and position errors: ``J[:, θ] = I``, ``J[:, p] = I``.
    """
    J = np.zeros((CLONE_DIM, dim))
    J[0:3, THETA] = np.eye(3)
    J[3:6, P_] = np.eye(3)
    return J


def augment_clone(state, P):
    """Append a clone of the current IMU pose to the covariance.

    Parameters
    ----------
    state : NominalState
        Current nominal state (its pose becomes the clone's nominal; see
        :meth:`eskf.state.ClonePose.of`). The covariance update does not depend on it.
    P : array_like, shape (n, n), n = 15 + 6K

    Returns
    -------
    P_aug : ndarray, shape (n + 6, n + 6)
        ``[[P, P Jᵀ], [J P, J P Jᵀ]]``.
    J : ndarray, shape (6, n)
        The clone Jacobian.
    """
    P = np.asarray(P, dtype=float)
    n = P.shape[0]
    n_clones(n)  # validates the dimension
    PJt = np.concatenate([P[:, THETA], P[:, P_]], axis=1)  # P Jᵀ without forming J
    JPJt = np.concatenate([PJt[THETA, :], PJt[P_, :]], axis=0)
    P_aug = np.empty((n + CLONE_DIM, n + CLONE_DIM))
    P_aug[:n, :n] = P
    P_aug[:n, n:] = PJt
    P_aug[n:, :n] = PJt.T
    P_aug[n:, n:] = 0.5 * (JPJt + JPJt.T)
    return P_aug, clone_jacobian(n)


def remove_clone(P, k: int) -> np.ndarray:
    """Marginalise clone ``k`` (0-based): delete its 6 rows and columns.

    Parameters
    ----------
    P : array_like, shape (15 + 6K, 15 + 6K)
    k : int
        Index of the clone, ``0 <= k < K``.
    """
    P = np.asarray(P, dtype=float)
    K = n_clones(P.shape[0])
    if not 0 <= k < K:
        raise CloneIndexError(f"clone index {k} out of range for {K} clones")
    start = IMU_DIM + CLONE_DIM * k
    keep = np.r_[0:start, start + CLONE_DIM : P.shape[0]]
    return P[np.ix_(keep, keep)]


_POSE_ROWS = np.r_[THETA.start:THETA.stop, P_.start:P_.stop].astype(np.int64)  # the IMU rows a clone copies: [δθ, p̃]


class CovarianceBuffer:
    r"""The error covariance of a sliding window in a preallocated array, addressed by a block table.

    Physical layout: one C-contiguous ``(N, N)`` array, ``N = 15 + 6C`` (``C`` slots of 6), the IMU
    block at ``0:15`` and every clone in a *slot* (``15 + 6s : 21 + 6s``) that the block table
    :attr:`starts` maps it to, window order (oldest first) independent of the slot order. Rows and
    columns of free slots are zero, so a propagation over the whole array (``Φ`` applied to the IMU
    rows and columns, :meth:`eskf.propagator.Propagator.propagate` with ``out=``) keeps them zero and
    needs no gather. Cloning writes 6 rows and columns into a free slot, marginalising zeroes 6 rows
    and columns: ``O(N)`` each, no copy of the matrix. The logical matrix ``[IMU, clone_0 … clone_{K-1}]``
    is :meth:`logical` (a copy) or, after :meth:`compact` (slots put in window order in place,
    ``O(N²)``, only when they are not in order already), the view ``array[:n, :n]``.

    Named variables (time offset, extrinsics, intrinsics, landmarks: :mod:`eskf.variables`) of any
    size ``d`` live in ``⌈d/6⌉`` consecutive free slots (:meth:`add_variable`; the padding rows stay
    zero, as free slots do) or, after :meth:`compact`, packed without padding; :attr:`vars` maps
    their names, in insertion order, to ``[start, size, slots]``. The logical order is
    ``[IMU (15), variables in insertion order, clone_0 … clone_{K-1}]``. The physical dimension
    stays ``15 + 6C`` (what :meth:`eskf.propagator.Propagator.propagate` with ``out=`` accepts),
    rows not in any block are zero.

    Parameters
    ----------
    P : array_like, shape (15 + 6K, 15 + 6K)
        Initial covariance in window order.
    slots : int
        Initial capacity in clone slots (at least K); the array grows (doubling) when a clone needs
        more.
    """

    __slots__ = ("array", "starts", "free", "n_slots", "version", "vars", "var_dim")

    def __init__(self, P, slots: int):
        P = np.asarray(P, dtype=float)
        K = n_clones(P.shape[0])
        C = max(int(slots), K, 1)
        N = IMU_DIM + CLONE_DIM * C
        self.array = np.zeros((N, N))
        n = P.shape[0]
        self.array[:n, :n] = P
        self.n_slots = C
        self.version = 0  # changes whenever a block moves, appears or goes (caches of the layout key on it)
        self.starts: list[int] = [IMU_DIM + CLONE_DIM * k for k in range(K)]
        self.free: list[int] = [IMU_DIM + CLONE_DIM * k for k in range(C - 1, K - 1, -1)]  # pop() gives the lowest
        self.vars: dict[str, list] = {}  # name -> [physical start, size, slot starts held (empty once packed)]
        self.var_dim = 0

    @property
    def dim(self) -> int:
        """Logical dimension ``15 + V + 6K`` (``V``: the sizes of the variables)."""
        return IMU_DIM + self.var_dim + CLONE_DIM * len(self.starts)

    def is_compact(self) -> bool:
        """Whether the blocks are in logical order from row 15 on (``array[:n, :n]`` is the logical P)."""
        pos = IMU_DIM
        if self.vars:
            for s, d, _ in self.vars.values():
                if s != pos:
                    return False
                pos += d
        return all(s == pos + CLONE_DIM * k for k, s in enumerate(self.starts))

    def index(self) -> np.ndarray:
        """Physical row of every logical row (n,)."""
        if not self.vars:
            if not self.starts:
                return np.arange(IMU_DIM)
            st = np.asarray(self.starts)
            return np.concatenate([np.arange(IMU_DIM), (st[:, None] + np.arange(CLONE_DIM)).reshape(-1)])
        parts = [np.arange(IMU_DIM)] + [np.arange(s, s + d) for s, d, _ in self.vars.values()]
        if self.starts:
            parts.append((np.asarray(self.starts)[:, None] + np.arange(CLONE_DIM)).reshape(-1))
        return np.concatenate(parts)

    def logical(self) -> np.ndarray:
        """A copy of the covariance in window order ``(15 + 6K, 15 + 6K)``."""
        if self.is_compact():
            n = self.dim
            return self.array[:n, :n].copy()
        idx = self.index()
        return self.array[np.ix_(idx, idx)]

    def compact(self) -> None:
        """Move the blocks in place so that slot ``k`` holds clone ``k`` (no-op when already so)."""
        if self.is_compact():
            return
        idx = self.index()
        n = idx.shape[0]
        Pl = self.array[np.ix_(idx, idx)]
        self.array[:, IMU_DIM:] = 0.0
        self.array[IMU_DIM:, :IMU_DIM] = 0.0
        self.array[:n, :n] = Pl
        K = len(self.starts)
        pos = IMU_DIM
        for entry in self.vars.values():
            entry[0], entry[2] = pos, []
            pos += entry[1]
        self.starts = [pos + CLONE_DIM * k for k in range(K)]
        N = self.array.shape[0]
        self.free = [n + CLONE_DIM * j for j in range((N - n) // CLONE_DIM - 1, -1, -1)]
        self.version += 1

    def _unused(self) -> int:
        """Rows in no block and no free slot (padding of variables, or rows a packed variable
        left): :meth:`compact` reclaims them."""
        return self.array.shape[0] - self.dim - CLONE_DIM * len(self.free)

    def allocate(self) -> int:
        """A free slot's physical start (growing the array when none is left); its rows are zero."""
        if not self.free:
            if self.vars and self._unused() >= CLONE_DIM:
                self.compact()
            if not self.free:
                self._grow(2 * self.n_slots)
        return self.free.pop()

    def _run(self, r: int) -> list[int] | None:
        """``r`` free slots that are physically consecutive (their starts), or ``None``."""
        f = sorted(self.free)
        for i in range(len(f) - r + 1):
            if f[i + r - 1] - f[i] == CLONE_DIM * (r - 1):
                return f[i:i + r]
        return None

    def add_variable(self, name: str, size: int) -> int:
        """Reserve ``size`` zero rows and columns for variable ``name`` (appended to the logical
        order after the other variables); returns its physical start."""
        r = -(-int(size) // CLONE_DIM)
        run = self._run(r)
        if run is None and self._unused() >= CLONE_DIM:
            self.compact()
            run = self._run(r)
        if run is None:
            self._grow(max(2 * self.n_slots, self.n_slots + r))
            run = self._run(r)
        for s in run:
            self.free.remove(s)
        self.vars[name] = [run[0], int(size), run]
        self.var_dim += int(size)
        self.version += 1
        return run[0]

    def remove_variable(self, name: str) -> None:
        """Marginalise variable ``name``: zero its rows and columns, free the slots it held."""
        s, d, run = self.vars.pop(name)
        self.var_dim -= d
        A = self.array
        A[s:s + d] = 0.0
        A[:, s:s + d] = 0.0
        self.free.extend(run)
        self.version += 1

    def _grow(self, slots: int) -> None:
        N_old = self.array.shape[0]
        N = IMU_DIM + CLONE_DIM * slots
        new = np.zeros((N, N))
        new[:N_old, :N_old] = self.array
        self.array = new
        self.free = [IMU_DIM + CLONE_DIM * k for k in range(slots - 1, self.n_slots - 1, -1)] + self.free
        self.n_slots = slots

    def add_clone(self) -> int:
        """Append a clone of the IMU pose ``[δθ, p̃]`` (``P_cc = J P Jᵀ``, ``P_c· = J P``); returns its start."""
        s = self.allocate()
        A = self.array
        rows = A.take(_POSE_ROWS, axis=0)  # J P (6, N); its slot columns are zero (a free slot)
        A[s:s + CLONE_DIM] = rows
        A[:, s:s + CLONE_DIM] = rows.T  # P Jᵀ, and J P Jᵀ on the diagonal block (P symmetric)
        A[s:s + CLONE_DIM, s:s + CLONE_DIM] = rows[:, _POSE_ROWS]
        self.starts.append(s)
        self.version += 1
        return s

    def add_clone_correlated(self, var: str, j) -> int:
        """Append a clone ``[δθ_c, p̃_c] = [δθ, p̃] + j x_var`` that also depends on the scalar
        variable ``var`` (the time offset: ``j = [ω̂; v̂]``, :mod:`eskf.calibration`).

        ``J P`` = ``P[pose] + j P[row]``, ``J P Jᵀ = (J P)[:, pose] + (J P)[:, row] jᵀ``; returns
        the clone's start.
        """
        s = self.allocate()  # may compact: the variable's row is looked up afterwards
        row = self.vars[var][0]
        A = self.array
        j = np.asarray(j, dtype=float).reshape(CLONE_DIM)
        rows = A.take(_POSE_ROWS, axis=0) + np.outer(j, A[row])  # J P (6, N); slot columns zero
        Pcc = rows[:, _POSE_ROWS] + np.outer(rows[:, row], j)
        A[s:s + CLONE_DIM] = rows
        A[:, s:s + CLONE_DIM] = rows.T
        A[s:s + CLONE_DIM, s:s + CLONE_DIM] = 0.5 * (Pcc + Pcc.T)
        self.starts.append(s)
        self.version += 1
        return s

    def window_slots(self, clone: bool, k: int | None) -> tuple[int, int]:
        """``(start of the new clone, start of the clone k to remove)`` that :meth:`add_clone` and
        :meth:`remove` would use (-1: none); grows the array when no slot is free, nothing else
        changes. A compiled call writes the entries, then :meth:`commit_window` records them."""
        if clone and not self.free:  # as allocate(): pack the variables' padding first, else grow
            if self.vars and self._unused() >= CLONE_DIM:
                self.compact()
            if not self.free:
                self._grow(2 * self.n_slots)
        return (self.free[-1] if clone else -1), (-1 if k is None else self.starts[k])

    def commit_window(self, clone: bool, k: int | None) -> None:
        """The table after the entries :meth:`window_slots` planned were written."""
        if clone:
            self.starts.append(self.free.pop())
        if k is not None:
            self.free.append(self.starts.pop(k))
        self.version += 1

    def window_step(self, clone: bool, k: int | None, window_call, *extra) -> int:
        """:meth:`add_clone` (``clone``), then :meth:`remove` ``(k)`` (``k`` not ``None``, a logical
        index ``>= 0``): the same entries, slots and table as those two, written by one compiled call
        ``window_call(array, new start, removed start, pose rows, *extra)``
        (:func:`eskf._kernels.filter.window_call`; ``extra``: what the caller moves in the same call).
        Returns the new clone's start (-1: none).
        """
        s, s_old = self.window_slots(clone, k)
        window_call(self.array, s, s_old, _POSE_ROWS, *extra)
        self.commit_window(clone, k)
        return s

    def remove(self, k: int) -> None:
        """Marginalise logical clone ``k``: zero its rows and columns, free its slot."""
        s = self.starts.pop(k)
        self.version += 1
        A = self.array
        A[s:s + CLONE_DIM] = 0.0
        A[:, s:s + CLONE_DIM] = 0.0
        self.free.append(s)
