r"""Measurement updates: the hook protocol, a generic EKF update and two concrete hooks.

A VIO pipeline implements :class:`UpdateHook`: given the current nominal state and clones it returns
a :class:`Measurement` — residual ``r = z − h(x̂)``, Jacobian ``H = ∂h/∂δx`` (by named blocks or
full width) and noise ``R`` — or ``None`` to skip. :func:`ekf_update` then

1. assembles ``H`` (m, n) from its blocks (``"theta"``, ``"bg"``, ``"v"``, ``"ba"``, ``"p"``,
   ``"clone{k}"``, ``"clone{k}.theta"``, ``"clone{k}.p"``; a negative ``k`` counts from the newest
   clone, ``"clone-1.p"``, as in :meth:`eskf.filter.Filter.cov`; the filter also accepts its
   variables' names, :mod:`eskf.variables`);
2. computes ``S = H P Hᵀ + R``, the NIS ``rᵀ S⁻¹ r`` and, optionally, rejects the update when the
   NIS exceeds the χ² quantile (``chi2_probability``);
3. ``K = P Hᵀ S⁻¹``, ``δx̂ = K r`` and ``P⁺ = P − W Wᵀ`` with ``W = P Hᵀ L⁻ᵀ``, ``S = L Lᵀ``
   (Cholesky): the same matrix as ``P − K S Kᵀ`` and, in exact arithmetic, as the Joseph form
   ``(I − KH) P (I − KH)ᵀ + K R Kᵀ`` (see *Covariance form* below);
4. injects ``δx̂`` into the nominal state and the clones (``q ← exp_q(δθ̂) ⊗ q``, the rest added);
5. resets the covariance to the new attitude error: ``P ← Γ P Γᵀ`` with
   ``Γ = blockdiag(I − ½⌊δθ̂×⌋, I₁₂, …)`` for the IMU and for every clone attitude
   (conventions.md §5).

A feature-based MSCKF update fits the same protocol: stack the null-space-projected residuals of one
feature track and return ``H`` with ``"clone{k}"`` blocks (6 columns each: attitude then position);
:mod:`eskf.msckf` has the projection, the compression and the per-feature gate.

Sparse ``H``
    Only the columns ``H`` touches are used: ``P Hᵀ = P[:, c] H_cᵀ`` (``c`` the touched columns),
    ``S = H_c (P Hᵀ)[c] + R``. The cost is ``O(n m |c|)`` for the gain and ``O(n² m)`` (one symmetric
    rank-m product, BLAS ``syrk``) for the covariance, instead of the dense ``O(n² m)`` several
    times over plus ``O(n³)`` for a dense Joseph form.

Covariance form (``covariance_form``)
    ``"cholesky"`` (default): ``P − W Wᵀ``, exactly symmetric (one ``syrk``), one ``n² m`` product.
    ``"joseph"``: ``(I − KH) P (I − KH)ᵀ + K R Kᵀ`` from the touched columns (``I − KH`` formed
    there explicitly), ``O(n² (2c + m))``, symmetrised. Measured against an extended-precision
    (``np.longdouble``) Joseph reference (n = 75, 40 rows over 5 blocks, ``P`` eigenvalues over 2
    and 8 decades), the largest error relative to ``√(P⁺ᵢᵢ P⁺ⱼⱼ)``, by the largest variance
    reduction ``min P⁺ᵢᵢ / Pᵢᵢ`` of the update:

    ================  ============  ============  ==================  ================
    min P⁺ᵢᵢ / Pᵢᵢ    ``cholesky``  ``P − KSKᵀ``  ``joseph`` (this)   dense Joseph
    ================  ============  ============  ==================  ================
    1e-2              3–4e-14       2–3e-14       1–6e-15             1–3e-15
    1e-4              1–2e-12       2e-12         7e-16 – 4e-14       1e-15 – 4e-14
    1e-6              1–4e-10       2–3e-10       1e-15 – 7e-14       1e-15 – 4e-14
    1e-8              2–3e-8        2–3e-8        1e-15 – 6e-14       1e-15 – 5e-14
    ================  ============  ============  ==================  ================

    i.e. the subtractive forms lose ``ε · Pᵢᵢ / P⁺ᵢᵢ`` while Joseph stays at round-off. An MSCKF
    update reduces clone variances by 1e-1–1e-3 (errors ≲ 1e-13, far below any model error), so the
    default is the cheaper ``"cholesky"`` (a third of the products); choose ``"joseph"`` for
    measurements that shrink a variance by more than ~1e6 in one update (e.g. a near-perfect fix of
    a loose state). Both stay positive definite in these cases. ``tests/test_clones_update.py``
    compares the forms against the extended-precision reference.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ._threads import single_threaded_blas
from .errors import (
    ArgumentError,
    CloneIndexError,
    CovarianceError,
    MeasurementError,
    NonFiniteError,
)
from .state import (
    CLONE_DIM,
    IMU_DIM,
    ClonePose,
    NominalState,
    block_slice,
    n_clones,
    parse_block_name,
)

__all__ = [
    "Measurement",
    "UpdateHook",
    "UpdateResult",
    "StackedUpdateResult",
    "ekf_update",
    "assemble_jacobian",
    "touched_columns",
    "chi2_threshold",
    "joseph_update",
    "exp_times",
    "ZeroVelocityUpdate",
    "PositionUpdate",
]


@dataclass(frozen=True)
class Measurement:
    """A linearised measurement.

    Parameters
    ----------
    residual : array_like, shape (m,)
        ``z − h(x̂)``.
    H : ndarray (m, n) or mapping of block name to ndarray (m, k)
        Jacobian of ``h`` with respect to the error state (conventions: ``q = exp_q(δθ) ⊗ q̂``).
    R : array_like, shape (m, m)
        Measurement noise covariance.
    name : str
        For messages and logs.
    """

    residual: np.ndarray
    H: np.ndarray | Mapping[str, np.ndarray]
    R: np.ndarray
    name: str = ""

    def __post_init__(self):
        what = _label(self.name)
        try:
            r = np.atleast_1d(np.asarray(self.residual, dtype=float))
            R = np.atleast_2d(np.asarray(self.R, dtype=float))
        except (TypeError, ValueError) as exc:
            raise MeasurementError(f"{what}: residual and R must be numeric arrays ({exc})") from None
        if r.ndim != 1:
            raise MeasurementError(f"{what}: residual must be a vector, got shape {r.shape}")
        if R.shape != (r.size, r.size):
            raise MeasurementError(f"{what}: R must have shape ({r.size}, {r.size}), got {R.shape}")
        object.__setattr__(self, "residual", r)
        object.__setattr__(self, "R", R)


@runtime_checkable
class UpdateHook(Protocol):
    """What a measurement model implements to be used with :func:`ekf_update`."""

    def measurement(self, state: NominalState, clones: Sequence[ClonePose]) -> Measurement | None:
        """Linearise at the current estimate; ``None`` skips the update."""
        ...


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of :func:`ekf_update`.

    Attributes
    ----------
    state, P, clones
        The updated filter (unchanged inputs when gated or skipped).
    accepted : bool
        True when the correction was applied.
    gated : bool
        True when the χ² test rejected the measurement.
    nis : float
        Normalised innovation squared ``rᵀ S⁻¹ r`` (NaN when skipped).
    dof : int
        Measurement dimension.
    dx : ndarray (n,) or None
        Applied correction.
    residual : ndarray (m,) or None
    S : ndarray (m, m) or None
        Innovation covariance.
    """

    state: NominalState
    P: np.ndarray
    clones: tuple[ClonePose, ...]
    accepted: bool
    gated: bool
    nis: float
    dof: int
    dx: np.ndarray | None = None
    residual: np.ndarray | None = None
    S: np.ndarray | None = None
    name: str = field(default="")


@dataclass(frozen=True)
class StackedUpdateResult:
    """Outcome of :meth:`eskf.filter.Filter.update` with a list of measurements.

    Attributes
    ----------
    results : tuple of UpdateResult
        One per entry, in order: its own ``nis``, ``S``, ``residual``, ``accepted`` / ``gated``
        (``dx`` is ``None``: the correction is the stack's); ``state``, ``P``, ``clones`` are the
        filter after the stacked update.
    state, P, clones
        The filter after the update.
    accepted : int
        Entries applied (in one stacked update).
    nis : float
        NIS of the stack of accepted entries (NaN when none).
    dof : int
        Rows of that stack.
    dx : ndarray (n,) or None
        Applied correction (window order).
    """

    results: tuple[UpdateResult, ...]
    state: NominalState
    P: np.ndarray
    clones: tuple[ClonePose, ...]
    accepted: int
    nis: float
    dof: int
    dx: np.ndarray | None = None

    @property
    def gated(self) -> int:
        """Entries rejected by the χ² gate."""
        return sum(r.gated for r in self.results)


def _label(name: str) -> str:
    return f"measurement {name!r}" if name else "measurement (unnamed)"


def assemble_jacobian(H, n: int, m: int, name: str = "") -> np.ndarray:
    """Full-width Jacobian (m, n) from a matrix or a mapping of named blocks.

    Raises
    ------
    MeasurementError
        A block of the wrong shape or naming a part of the error state that does not exist
        (a clone beyond the window), or a full ``H`` of the wrong shape; ``name`` labels the message.
    BlockKeyError
        An unknown block name.
    """
    what = _label(name)
    if isinstance(H, Mapping):
        out = np.zeros((m, n))
        for bname, block in H.items():
            sl = _window_slice(bname, n)
            if sl.stop > n:
                raise MeasurementError(
                    f"{what}: H block {bname!r} needs an error state of dimension {sl.stop}, P has {n} "
                    f"({n_clones(n)} clones)"
                )
            block = np.asarray(block, dtype=float)
            if block.shape != (m, sl.stop - sl.start):
                raise MeasurementError(
                    f"{what}: H block {bname!r} must have shape ({m}, {sl.stop - sl.start}), got {block.shape}"
                )
            out[:, sl] += block
        return out
    H = np.asarray(H, dtype=float)
    if H.shape != (m, n):
        raise MeasurementError(f"{what}: H must have shape ({m}, {n}), got {H.shape}")
    return H


def _window_slice(bname: str, n: int) -> slice:
    """:func:`eskf.state.block_slice` in the layout ``[IMU, clone_0 … clone_{K-1}]`` of dimension
    ``n``: a negative clone index counts from the newest clone (``"clone-1.p"``, as in
    :meth:`eskf.filter.Filter.cov`); a positive one beyond the window is left to the caller's
    dimension check (a :class:`MeasurementError` naming the dimension)."""
    kind, k, _ = parse_block_name(bname)
    if kind == "clone" and k < 0:
        K = (n - IMU_DIM) // CLONE_DIM if n >= IMU_DIM and not (n - IMU_DIM) % CLONE_DIM else 0
        return block_slice(bname, K)
    return block_slice(bname)


#: Largest accepted ``max |R − Rᵀ|`` of a measurement noise, relative to its largest entry (as for P).
_R_ASYMMETRY = 1e-8


def _check_measurement(r, Hc, R, name: str, cols) -> None:
    """Finite residual and Jacobian, ``R`` symmetric positive definite (Cholesky); ``Hc`` is the
    Jacobian on its touched columns ``cols`` (messages name the error-state column)."""
    what = _label(name)
    if not np.isfinite(r).all():
        i = int(np.flatnonzero(~np.isfinite(r))[0])
        raise MeasurementError(f"{what}: residual[{i}] = {float(r[i])!r}; the residual must be finite")
    if not np.isfinite(Hc).all():
        i, j = (int(x) for x in np.argwhere(~np.isfinite(Hc))[0])
        raise MeasurementError(f"{what}: H[{i}, {int(cols[j])}] = {float(Hc[i, j])!r}; the Jacobian must be finite")
    if not np.isfinite(R).all():
        raise CovarianceError(f"{what}: R is not finite; expected a symmetric positive definite noise covariance")
    d = R.diagonal()
    if np.count_nonzero(R) == np.count_nonzero(d):  # diagonal R (the common case): no factorisation
        if (d > 0.0).all():
            return
        i = int(np.flatnonzero(d <= 0.0)[0])
        raise CovarianceError(
            f"{what}: R is not positive definite (R[{i}, {i}] = {float(d[i])!r}); expected a noise covariance"
        )
    asym = float(np.abs(R - R.T).max())
    if asym > _R_ASYMMETRY * float(np.abs(R).max()):
        raise CovarianceError(f"{what}: R is not symmetric (max |R - R^T| = {asym:.3g})")
    try:
        np.linalg.cholesky(R)
    except np.linalg.LinAlgError:
        eig = float(np.linalg.eigvalsh(0.5 * (R + R.T))[0])
        raise CovarianceError(
            f"{what}: R is not positive definite (smallest eigenvalue {eig:.3g}); expected a noise covariance"
        ) from None


_CLONE_SET = tuple(ClonePose.__dict__[name].__set__ for name in ("t", "q", "p"))


def _clone_pose(t: float, q: np.ndarray, p: np.ndarray) -> ClonePose:
    """A ClonePose from read-only float64 arrays the library produced (unit q): no validation."""
    c = object.__new__(ClonePose)
    st, sq, sp = _CLONE_SET
    st(c, t)
    sq(c, q)
    sp(c, p)
    return c


_CHI2_CACHE: dict[tuple[float, int], float] = {}


def chi2_threshold(probability: float, dof: int) -> float:
    """``chi2.ppf(probability, dof)``, cached (the gate of every update asks for the same few values)."""
    key = (float(probability), int(dof))
    v = _CHI2_CACHE.get(key)
    if v is None:
        from scipy.stats import chi2

        v = _CHI2_CACHE[key] = float(chi2.ppf(probability, dof))
    return v


def touched_columns(H, m: int, n: int, resolve=None, name: str = "") -> tuple[np.ndarray, np.ndarray]:
    """The columns of the error state a Jacobian touches and ``H`` restricted to them.

    Parameters
    ----------
    H : ndarray (m, n) or mapping of block name to ndarray (m, k)
        As :attr:`Measurement.H`.
    m, n : int
        Rows, dimension of the (logical) error state.
    resolve : callable, optional
        ``resolve(name) -> (start, size)``: the columns of block ``name`` (default: the
        window-order layout of :func:`eskf.state.block_slice`; :class:`eskf.filter.Filter` passes
        its block table).
    name : str, optional
        The measurement's name, for the error messages.

    Returns
    -------
    cols : ndarray of int (c,)
        Touched columns (unique, in block order; in the resolver's numbering).
    Hc : ndarray (m, c)
        ``H[:, cols]``; blocks naming the same columns are added.
    """
    what = _label(name)
    if isinstance(H, Mapping):
        starts, blocks = [], []
        for bname, block in H.items():
            if resolve is None:
                sl = _window_slice(bname, n)
                if sl.stop > n:
                    raise MeasurementError(
                        f"{what}: H block {bname!r} needs an error state of dimension {sl.stop}, P has {n} "
                        f"({n_clones(n)} clones)"
                    )
                start, size = sl.start, sl.stop - sl.start
            else:
                start, size = resolve(bname)
            block = np.asarray(block, dtype=float)
            if block.shape != (m, size):
                raise MeasurementError(f"{what}: H block {bname!r} must have shape ({m}, {size}), got {block.shape}")
            starts.append(start)
            blocks.append(block)
        if not blocks:
            return np.zeros(0, dtype=np.intp), np.zeros((m, 0))
        cols = np.concatenate([np.arange(st, st + b.shape[1]) for st, b in zip(starts, blocks, strict=True)])
        Hc = np.concatenate(blocks, axis=1) if len(blocks) > 1 else blocks[0]
        spans = sorted(zip(starts, (b.shape[1] for b in blocks), strict=True))
        if any(a[0] + a[1] > b[0] for a, b in zip(spans, spans[1:], strict=False)):  # blocks overlap: add them
            uc, inv = np.unique(cols, return_inverse=True)
            acc = np.zeros((uc.shape[0], m))
            np.add.at(acc, inv, Hc.T)
            cols, Hc = uc, acc.T
        return cols, Hc
    H = np.asarray(H, dtype=float)
    if H.shape != (m, n):
        raise MeasurementError(f"{what}: H must have shape ({m}, {n}), got {H.shape}")
    cols = np.flatnonzero(np.any(H != 0.0, axis=0))
    return cols, H[:, cols]


def innovation(P, cols, Hc, R, r=None, name: str = ""):
    """``(P Hᵀ (N, m), S (m, m), L)``: the gain's inputs from the touched columns, ``S = L Lᵀ``.

    The residual ``r`` (when given) and ``Hc`` must be finite and ``R`` symmetric positive definite.

    Raises
    ------
    MeasurementError
        Non-finite ``r`` or ``Hc`` (naming the measurement ``name``).
    CovarianceError
        ``R`` not symmetric positive definite, or ``S`` not positive definite (``P`` is then not a
        covariance along ``H``). Both subclass ``ValueError``, as ``numpy.linalg.LinAlgError`` does.
    """
    _check_measurement(np.zeros(0) if r is None else r, Hc, R, name, cols)
    PHt = P[:, cols] @ Hc.T
    S = Hc @ PHt[cols] + R
    S = 0.5 * (S + S.T)
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        raise _s_not_pd(name, S) from None
    return PHt, S, L


def _s_not_pd(name: str, S) -> CovarianceError:
    """The error of an innovation covariance that is not positive definite (also the compiled update's)."""
    return CovarianceError(
        f"{_label(name)}: the innovation covariance S = H P H^T + R is not positive definite "
        f"(diagonal {np.diag(S)}); P is not a valid covariance along H"
    )


_BLAS = []


def _blas():
    """``scipy.linalg.blas`` (imported on first use). Its OpenBLAS is a library of its own that
    :func:`eskf._threads.single_threaded_blas` must limit too: the controller, which knows only the
    libraries loaded when it was made, is made again after the import."""
    if not _BLAS:
        from scipy.linalg import blas

        from . import _threads

        _threads._controller = None
        _BLAS.append(blas)
    return _BLAS[0]


def nis_of(L, r) -> tuple[float, np.ndarray]:
    """NIS ``rᵀ S⁻¹ r`` and ``z = L⁻¹ r``."""
    z = _blas().dtrsv(L, r, lower=1)
    return float(z @ z), z


def _right_solve(L, B, trans: bool) -> np.ndarray:
    """``B L⁻ᵀ`` (``trans``) or ``B L⁻¹`` with a lower-triangular ``L`` (BLAS ``trsm``: the wrapper
    of ``scipy.linalg.solve_triangular`` costs more than the solve at these sizes)."""
    return _blas().dtrsm(1.0, L, B, side=1, lower=1, trans_a=int(trans))


def apply_update(P, PHt, L, z) -> np.ndarray:
    """``P ← P − W Wᵀ`` in place with ``W = P Hᵀ L⁻ᵀ``; returns ``δx̂ = W z = K r`` (N,)."""
    W = _right_solve(L, PHt, True)  # (N, m)
    P -= W @ W.T  # symmetric rank-m update (numpy calls syrk for W @ W.T): exactly symmetric
    return W @ z


def apply_joseph(P, PHt, L, z, cols, Hc, R) -> np.ndarray:
    """``P ← G P Gᵀ + K R Kᵀ``, ``G = I − KH``, in place from the touched columns; returns ``δx̂ = K r``.

    ``G`` differs from ``I`` only in the touched columns; that part, ``G[:, c] = E_c − K H_c``, is
    formed explicitly (``1 − (K H)ᵢᵢ`` is exact when it is small, Sterbenz), so that no product
    of the size of ``P`` is subtracted from ``P``: the form keeps round-off accuracy when the update
    removes most of a variance (see *Covariance form*). Cost ``O(n² (2c + m))``.
    """
    N = P.shape[0]
    Kg = _right_solve(L, _right_solve(L, PHt, True), False)  # (N, m) = P Hᵀ L⁻ᵀ L⁻¹ = P Hᵀ S⁻¹
    Gc = -(Kg @ Hc)  # G[:, c]
    Gc[cols, np.arange(cols.shape[0])] += 1.0
    other = np.ones(N, dtype=bool)
    other[cols] = False
    B = Gc @ P[cols, :]  # G P
    B[other] += P[other]
    C = B[:, cols] @ Gc.T  # G P Gᵀ
    C[:, other] += B[:, other]
    C += (Kg @ R) @ Kg.T
    P[...] = C
    P += C.T
    P *= 0.5
    return Kg @ (L @ z)


COVARIANCE_FORMS = ("cholesky", "joseph")


def reset_attitudes(P, dx, att_starts) -> None:
    """``P ← Γ P Γᵀ`` in place, ``Γ = I`` but ``I − ½⌊δθ̂_b×⌋`` on every attitude block ``b``.

    Parameters
    ----------
    P : ndarray (N, N)
        Symmetric; stays exactly symmetric.
    dx : ndarray (N,)
        The applied correction.
    att_starts : ndarray of int (B,)
        First column of every attitude block (the IMU's and each clone's).
    """
    B = att_starts.shape[0]
    rows = (att_starts[:, None] + np.arange(3)).reshape(-1)
    h = 0.5 * dx[rows].reshape(B, 3)
    G = np.empty((B, 3, 3))  # I − ½⌊δθ×⌋ per block
    G[:, 0, 0] = G[:, 1, 1] = G[:, 2, 2] = 1.0
    G[:, 0, 1], G[:, 0, 2], G[:, 1, 2] = h[:, 2], -h[:, 1], h[:, 0]
    G[:, 1, 0], G[:, 2, 0], G[:, 2, 1] = -h[:, 2], h[:, 1], -h[:, 0]
    N = P.shape[0]
    Bm = (G @ P[rows].reshape(B, 3, N)).reshape(3 * B, N)  # Γ P on the attitude rows (batched 3×3 products)
    C = Bm[:, rows].reshape(3 * B, B, 3).transpose(1, 0, 2) @ G.transpose(0, 2, 1)  # (Γ P Γᵀ) on att × att
    C = C.transpose(1, 0, 2).reshape(3 * B, 3 * B)
    Bm[:, rows] = 0.5 * (C + C.T)
    P[rows, :] = Bm
    P[:, rows] = Bm.T


def exp_times(th: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``exp_q(θ_b) ⊗ q_b`` for every row (B, 3), (B, 4), unit and canonical (``q4 >= 0``): what
    :meth:`ClonePose.boxplus` does one at a time, written out column-wise (few numpy calls).
    Same formulas as :func:`eskf.quaternion.quat_exp` / :func:`~eskf.quaternion.quat_multiply`."""
    t0, t1, t2 = th[:, 0], th[:, 1], th[:, 2]
    a2 = t0 * t0 + t1 * t1 + t2 * t2
    a = np.sqrt(a2)
    small = a < 1e-8  # as quat_exp
    safe = np.where(small, 1.0, a)
    k = np.where(small, 0.5 - a2 / 48.0, np.sin(0.5 * safe) / safe)
    w = np.where(small, 1.0 - a2 / 8.0, np.cos(0.5 * safe))
    e0, e1, e2 = k * t0, k * t1, k * t2
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.empty_like(q)
    # JPL: [e4 qv + q4 ev − ev × qv; e4 q4 − ev·qv]
    out[:, 0] = w * q0 + q3 * e0 - (e1 * q2 - e2 * q1)
    out[:, 1] = w * q1 + q3 * e1 - (e2 * q0 - e0 * q2)
    out[:, 2] = w * q2 + q3 * e2 - (e0 * q1 - e1 * q0)
    out[:, 3] = w * q3 - (e0 * q0 + e1 * q1 + e2 * q2)
    n = np.sqrt(np.einsum("ij,ij->i", out, out))
    out /= np.where(out[:, 3] < 0.0, -n, n)[:, None]
    return out


def ekf_update(
    state: NominalState, P, measurement, clones: Sequence[ClonePose] = (), chi2_probability=None,
    covariance_form: str = "cholesky",
) -> UpdateResult:
    """Generic error-state EKF update (``P − W Wᵀ``, optional χ² gating, injection, Γ reset).

    Parameters
    ----------
    state : NominalState
    P : array_like, shape (15 + 6K, 15 + 6K)
    measurement : Measurement or UpdateHook
        A hook is called as ``hook.measurement(state, clones)``.
    clones : sequence of ClonePose, length K
    chi2_probability : float, optional
        Reject when the NIS exceeds ``chi2.ppf(chi2_probability, m)`` (e.g. 0.99).
    covariance_form : {"cholesky", "joseph"}
        See *Covariance form* in the module docstring.

    Returns
    -------
    UpdateResult

    Raises
    ------
    MeasurementError
        Non-finite residual or Jacobian, wrong shapes (naming the measurement).
    CovarianceError
        ``R`` not symmetric positive definite, or ``S = H P Hᵀ + R`` not positive definite (then
        ``P`` is not positive semi-definite along ``H``), or a non-finite correction.

    Notes
    -----
    ``P`` of the result is a new array (the input is not modified).
    """
    if covariance_form not in COVARIANCE_FORMS:
        raise ArgumentError(f"covariance_form must be one of {COVARIANCE_FORMS}, got {covariance_form!r}")
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise ArgumentError(f"P must be square, got shape {P.shape}")
    n = P.shape[0]
    K_clones = n_clones(n)
    clones = tuple(clones)
    if len(clones) != K_clones:
        raise ArgumentError(f"P holds {K_clones} clones but {len(clones)} clone poses were given")
    meas = measurement if isinstance(measurement, Measurement) else measurement.measurement(state, clones)
    if meas is None:
        return UpdateResult(state, P, clones, False, False, float("nan"), 0)
    if not isinstance(meas, Measurement):
        raise ArgumentError(
            f"{type(measurement).__name__}.measurement() returned {type(meas).__name__}; expected a Measurement or None"
        )
    if not np.isfinite(P).all():
        i, j = (int(x) for x in np.argwhere(~np.isfinite(P))[0])
        raise NonFiniteError(
            f"{_label(meas.name)}: P[{i}, {j}] = {float(P[i, j])!r}; the covariance must be finite "
            "(the correction and the updated P would not be)"
        )
    _blas()  # loaded before the BLAS limit is taken (see _blas)
    with single_threaded_blas():
        return _ekf_update(state, P, meas, clones, chi2_probability, covariance_form)


def _ekf_update(state, P, meas, clones, chi2_probability, covariance_form) -> UpdateResult:
    n = P.shape[0]
    K_clones = len(clones)
    r, R = meas.residual, meas.R
    m = r.size
    cols, Hc = touched_columns(meas.H, m, n, name=meas.name)
    PHt, S, L = innovation(P, cols, Hc, R, r, meas.name)
    nis, z = nis_of(L, r)
    if chi2_probability is not None and nis > chi2_threshold(chi2_probability, m):
        return UpdateResult(state, P, clones, False, True, nis, m, None, r, S, meas.name)
    P_new = P.copy()
    if covariance_form == "joseph":
        dx = apply_joseph(P_new, PHt, L, z, cols, Hc, R)
    else:
        dx = apply_update(P_new, PHt, L, z)
    if not np.isfinite(dx).all():
        raise NonFiniteError(f"{_label(meas.name)}: the correction is not finite (P or R holds inf/NaN)")

    new_state = state.boxplus(dx[:IMU_DIM])
    new_clones = ()
    if K_clones:  # all clones at once (ClonePose.boxplus one at a time costs ~20 µs each)
        d = dx[IMU_DIM:].reshape(K_clones, CLONE_DIM)
        q = exp_times(d[:, :3], np.array([c.q for c in clones]))
        p = np.array([c.p for c in clones]) + d[:, 3:]
        q.setflags(write=False)
        p.setflags(write=False)
        new_clones = tuple(_clone_pose(c.t, q[k], p[k]) for k, c in enumerate(clones))
    # Covariance reset to the attitude error about the corrected estimate (conventions.md §5).
    reset_attitudes(P_new, dx, np.r_[0, IMU_DIM + CLONE_DIM * np.arange(K_clones)])
    return UpdateResult(new_state, P_new, new_clones, True, False, nis, m, dx, r, S, meas.name)


def joseph_update(P, H, R, K) -> np.ndarray:
    """Reference: the dense Joseph form ``(I − KH) P (I − KH)ᵀ + K R Kᵀ`` (for tests and comparisons)."""
    IKH = np.eye(P.shape[0]) - K @ H
    return IKH @ P @ IKH.T + K @ R @ K.T


@dataclass(frozen=True)
class ZeroVelocityUpdate:
    """Zero-velocity pseudo-measurement (ZUPT): ``z = 0 = v_G``.

    Parameters
    ----------
    sigma_v : float
        Standard deviation [m/s] per axis.
    """

    sigma_v: float = 0.01

    def measurement(self, state: NominalState, clones=()) -> Measurement:
        return Measurement(
            residual=-np.asarray(state.v),
            H={"v": np.eye(3)},
            R=np.eye(3) * self.sigma_v**2,
            name="zero_velocity",
        )


@dataclass(frozen=True)
class PositionUpdate:
    """Direct position fix ``z = p_G + n`` of the current IMU position or of a clone.

    Parameters
    ----------
    p_G : array_like, shape (3,)
        Measured position [m].
    sigma : float, optional
        Isotropic standard deviation [m] (ignored if ``R`` is given).
    R : array_like (3, 3), optional
        Noise covariance [m²].
    clone : int, optional
        Index of the clone whose position is measured (default: the current IMU pose).
    """

    p_G: np.ndarray
    sigma: float = 0.1
    R: np.ndarray | None = None
    clone: int | None = None

    def measurement(self, state: NominalState, clones=()) -> Measurement:
        z = np.asarray(self.p_G, dtype=float).reshape(3)
        R = np.eye(3) * self.sigma**2 if self.R is None else np.asarray(self.R, dtype=float)
        if self.clone is None:
            return Measurement(z - state.p, {"p": np.eye(3)}, R, "position")
        K = len(clones)
        if not -K <= int(self.clone) < K:
            raise CloneIndexError(
                f"PositionUpdate(clone={self.clone}): clone index out of range for a window of {K} clones"
                + ("" if K else " (no clones: propagate_and_clone first, or clone=None for the current pose)")
            )
        k = int(self.clone) % K
        pose = clones[k]
        return Measurement(z - pose.p, {f"clone{k}.p": np.eye(3)}, R, f"position(clone{k})")

