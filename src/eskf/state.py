r"""Nominal state, error-state layout and the ⊞ / ⊟ operations (conventions.md §5).

Nominal state (16 numbers): ``[q_IG (4, JPL xyzw), b_g (3), v_G (3), b_a (3), p_G (3)]``.

Error state (15): ``[δθ, b̃_g, ṽ, b̃_a, p̃]`` with ``q = exp_q(δθ) ⊗ q̂`` (δθ expressed in {I},
``C(q) ≈ (I - ⌊δθ×⌋) C(q̂)``) and the other blocks additive. Clones of the IMU pose follow the
IMU block in an augmented covariance, each with the 6-dimensional error ``[δθ_c, p̃_c]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ._checks import finite_time
from .errors import ArgumentError, BlockKeyError, CloneIndexError, NonFiniteError
from .quaternion import quat_exp, quat_inverse, quat_log, quat_multiply, quat_normalize, quat_to_rot

__all__ = [
    "IMU_DIM",
    "CLONE_DIM",
    "NOISE_DIM",
    "THETA",
    "BG",
    "V",
    "BA",
    "P",
    "ERROR_BLOCKS",
    "NOISE_BLOCKS",
    "clone_slice",
    "block_slice",
    "parse_block_name",
    "n_clones",
    "NominalState",
    "ClonePose",
]

IMU_DIM = 15
CLONE_DIM = 6
NOISE_DIM = 12

THETA = slice(0, 3)
BG = slice(3, 6)
V = slice(6, 9)
BA = slice(9, 12)
P = slice(12, 15)

#: Named blocks of the 15-dimensional IMU error state.
ERROR_BLOCKS: dict[str, slice] = {"theta": THETA, "bg": BG, "v": V, "ba": BA, "p": P}
#: Named blocks of the 12-dimensional noise vector ``[n_g, n_wg, n_a, n_wa]``.
NOISE_BLOCKS: dict[str, slice] = {
    "n_g": slice(0, 3),
    "n_wg": slice(3, 6),
    "n_a": slice(6, 9),
    "n_wa": slice(9, 12),
}


def clone_slice(k: int, block: str | None = None) -> slice:
    """Slice of clone ``k`` (0-based) in an augmented error state.

    Parameters
    ----------
    k : int
        Clone index; clone ``k`` occupies ``15 + 6k : 15 + 6k + 6``.
    block : {None, "theta", "p"}
        The whole clone, or its attitude or position part.
    """
    if k < 0:
        raise CloneIndexError(f"clone index must be >= 0, got {k}")
    start = IMU_DIM + CLONE_DIM * k
    if block is None:
        return slice(start, start + CLONE_DIM)
    if block == "theta":
        return slice(start, start + 3)
    if block == "p":
        return slice(start + 3, start + 6)
    raise BlockKeyError(f"unknown clone block {block!r}; expected 'theta' or 'p'")


_BLOCK_NAMES_HINT = f"expected one of {sorted(ERROR_BLOCKS)} or 'clone<k>[.theta|.p]'"


def parse_block_name(name: str) -> tuple[str, int | None, str | None]:
    """Split an error-state block name: the one parser of block names (``Filter.cov``, ``H``).

    Returns
    -------
    (kind, k, sub)
        ``("imu", None, name)`` for ``"theta" | "bg" | "v" | "ba" | "p"``;
        ``("clone", k, sub)`` for ``"clone{k}[.theta|.p]"`` (``k`` may be negative: counted from
        the newest clone; ``sub`` ``None``, ``"theta"`` or ``"p"``);
        ``("other", None, name)`` for anything else (a variable name, resolved by its owner).

    Raises
    ------
    BlockKeyError
        A name starting with ``"clone"`` that is not a clone block.
    """
    if name in ERROR_BLOCKS:
        return "imu", None, name
    if isinstance(name, str) and name.startswith("clone"):
        head, dot, sub = name.partition(".")
        try:
            k = int(head[5:])
        except ValueError:
            raise BlockKeyError(f"unknown error-state block {name!r}; {_BLOCK_NAMES_HINT}") from None
        if dot and sub not in ("theta", "p"):
            raise BlockKeyError(f"unknown clone block {sub!r} in {name!r}; expected 'theta' or 'p'")
        return "clone", k, (sub if dot else None)
    return "other", None, name


def block_slice(name: str, n_clones: int | None = None) -> slice:
    """Slice of a named block: ``"theta" | "bg" | "v" | "ba" | "p"`` or ``"clone{k}[.theta|.p]"``
    in the layout ``[IMU (15), clone_0 … clone_{K-1}]``.

    Parameters
    ----------
    name : str
    n_clones : int, optional
        Number of clones ``K``: with it, a negative ``k`` counts from the newest clone
        (``"clone-1.p"``) and ``k`` is checked against the window (:class:`CloneIndexError`).
    """
    kind, k, sub = parse_block_name(name)
    if kind == "imu":
        return ERROR_BLOCKS[name]
    if kind == "clone":
        if n_clones is not None:
            if not -n_clones <= k < n_clones:
                raise CloneIndexError(f"block {name!r}: clone index {k} out of range for a window of {n_clones} clones")
            k %= n_clones
        return clone_slice(k, sub)
    raise BlockKeyError(f"unknown error-state block {name!r}; {_BLOCK_NAMES_HINT}")


def n_clones(dim: int) -> int:
    """Number of clones in a covariance of dimension ``dim = 15 + 6K``."""
    k, r = divmod(dim - IMU_DIM, CLONE_DIM)
    if dim < IMU_DIM or r:
        raise ArgumentError(f"covariance dimension {dim} is not 15 + 6K (the IMU block and K clones of 6)")
    return k


def _vec(x, n: int, name: str) -> np.ndarray:
    try:
        a = np.array(x, dtype=float, copy=True).reshape(-1)
    except (TypeError, ValueError):
        raise ArgumentError(f"{name} must be {n} numbers, got {x!r}") from None
    if a.shape != (n,):
        raise ArgumentError(f"{name} must have {n} elements, got shape {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name} must be finite, got {a}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, slots=True)
class NominalState:
    """Nominal IMU state at time ``t`` (immutable).

    Parameters
    ----------
    q : array_like, shape (4,)
        JPL unit quaternion ``q_IG`` ``[x, y, z, w]``: maps G-frame vectors into {I}. It is
        normalised (canonical sign ``w >= 0``) on construction.
    bg : array_like, shape (3,)
        Gyroscope bias [rad/s].
    v : array_like, shape (3,)
        Velocity of {I} in {G}, ``v_G`` [m/s].
    ba : array_like, shape (3,)
        Accelerometer bias [m/s²].
    p : array_like, shape (3,)
        Position of {I} in {G}, ``p_G`` [m].
    t : float
        Time [s] on the IMU clock.
    """

    q: np.ndarray
    bg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ba: np.ndarray = field(default_factory=lambda: np.zeros(3))
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: float = 0.0

    def __post_init__(self):
        q = _vec(self.q, 4, "NominalState.q")
        if not np.any(q):
            raise ArgumentError("NominalState.q is the zero quaternion; expected a unit quaternion x, y, z, w")
        q = quat_normalize(q)
        q.setflags(write=False)
        object.__setattr__(self, "q", q)
        for name in ("bg", "v", "ba", "p"):
            object.__setattr__(self, name, _vec(getattr(self, name), 3, f"NominalState.{name}"))
        object.__setattr__(self, "t", finite_time(self.t, "NominalState.t"))

    @classmethod
    def _trusted(cls, q, bg, v, ba, p, t) -> NominalState:
        """Construct from float64 arrays the library produced (unit ``q``): skips validation.

        Internal fast path of the propagator; the arrays are taken over (made read-only).
        """
        self = object.__new__(cls)
        if q[3] < 0.0:
            q = -q
        for setter, arr in zip(_NOMINAL_SET, (q, bg, v, ba, p), strict=False):
            arr.setflags(write=False)
            setter(self, arr)
        _NOMINAL_SET[5](self, float(t))
        return self

    @classmethod
    def _packed(cls, x: np.ndarray, t: float, biases_of: NominalState | None = None) -> NominalState:
        """From a read-only float64 ``x (16,) = [q, bg, v, ba, p]`` the library produced (unit ``q``
        with the canonical sign ``q[3] >= 0``: the compiled calls write it so).

        Internal fast path of the propagator: the fields are views of ``x`` (read-only, as views of
        a read-only array); no validation, no copies. ``biases_of``: take ``bg``, ``ba`` (read-only
        arrays, safe to share) from that state instead (a propagation does not change them).
        """
        self = object.__new__(cls)
        sq, sbg, sv, sba, sp, st = _NOMINAL_SET
        sq(self, x[0:4])
        sv(self, x[7:10])
        sp(self, x[13:16])
        if biases_of is None:
            sbg(self, x[4:7])
            sba(self, x[10:13])
        else:
            sbg(self, biases_of.bg)
            sba(self, biases_of.ba)
        st(self, float(t))
        return self

    @classmethod
    def identity(cls, t: float = 0.0) -> NominalState:
        """State at rest at the origin with identity attitude and zero biases."""
        return cls(q=np.array([0.0, 0.0, 0.0, 1.0]), t=t)

    @property
    def C_IG(self) -> np.ndarray:
        """``C(q_IG)`` (3, 3): maps G-frame vectors into {I}."""
        return quat_to_rot(self.q)

    @property
    def R_GI(self) -> np.ndarray:
        """Body-to-world rotation ``C(q_IG)^T`` (3, 3)."""
        return quat_to_rot(self.q).T

    def replace(self, **changes) -> NominalState:
        """A copy with some fields replaced (``dataclasses.replace``)."""
        return replace(self, **changes)

    def to_vector(self) -> np.ndarray:
        """The 16 numbers ``[q (4), bg, v, ba, p]``."""
        return np.concatenate([self.q, self.bg, self.v, self.ba, self.p])

    @classmethod
    def from_vector(cls, x, t: float = 0.0) -> NominalState:
        """Inverse of :meth:`to_vector`."""
        x = np.asarray(x, dtype=float)
        if x.shape != (16,):
            raise ArgumentError(f"state vector must have shape (16,), got {x.shape}")
        return cls(q=x[0:4], bg=x[4:7], v=x[7:10], ba=x[10:13], p=x[13:16], t=t)

    def boxplus(self, dx) -> NominalState:
        """Inject an error: ``q = exp_q(δθ) ⊗ q̂``, the other blocks added (conventions.md §5).

        Parameters
        ----------
        dx : array_like, shape (15,)
            ``[δθ, b̃_g, ṽ, b̃_a, p̃]``.
        """
        dx = np.asarray(dx, dtype=float)
        if dx.shape != (IMU_DIM,):
            raise ArgumentError(f"error state must have shape (15,), got {dx.shape}")
        return NominalState(
            q=quat_multiply(quat_exp(dx[THETA]), self.q),
            bg=self.bg + dx[BG],
            v=self.v + dx[V],
            ba=self.ba + dx[BA],
            p=self.p + dx[P],
            t=self.t,
        )

    def boxminus(self, other: NominalState) -> np.ndarray:
        """Error ``self ⊟ other`` (15,): ``δθ = log(q_self ⊗ q_other^-1)``, the rest subtracted.

        ``other.boxplus(self.boxminus(other)) == self``.
        """
        dtheta = quat_log(quat_multiply(self.q, quat_inverse(other.q)))
        return np.concatenate(
            [dtheta, self.bg - other.bg, self.v - other.v, self.ba - other.ba, self.p - other.p]
        )


# slot setters of NominalState (bypass the frozen __setattr__ in _trusted and _packed)
_NOMINAL_SET = tuple(NominalState.__dict__[name].__set__ for name in ("q", "bg", "v", "ba", "p", "t"))


@dataclass(frozen=True, slots=True)
class ClonePose:
    """A cloned IMU pose (MSCKF stochastic cloning), immutable.

    Parameters
    ----------
    t : float
        Time of the clone [s] (IMU clock).
    q : array_like, shape (4,)
        JPL ``q_IG`` at ``t``.
    p : array_like, shape (3,)
        ``p_G`` at ``t`` [m].
    """

    t: float
    q: np.ndarray
    p: np.ndarray

    def __post_init__(self):
        q = _vec(self.q, 4, "ClonePose.q")
        if not np.any(q):
            raise ArgumentError("ClonePose.q is the zero quaternion; expected a unit quaternion x, y, z, w")
        q = quat_normalize(q)
        q.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "p", _vec(self.p, 3, "ClonePose.p"))
        object.__setattr__(self, "t", finite_time(self.t, "ClonePose.t"))

    @classmethod
    def of(cls, state: NominalState) -> ClonePose:
        """The pose part of a nominal state."""
        return cls(t=state.t, q=state.q, p=state.p)

    def boxminus(self, other: ClonePose) -> np.ndarray:
        """Error ``self ⊟ other`` (6,): ``[log(q_self ⊗ q_other^-1), p_self − p_other]``."""
        return np.concatenate([quat_log(quat_multiply(self.q, quat_inverse(other.q))), self.p - other.p])

    def boxplus(self, dx) -> ClonePose:
        """Inject a 6-dimensional clone error ``[δθ_c, p̃_c]``."""
        dx = np.asarray(dx, dtype=float)
        return ClonePose(t=self.t, q=quat_multiply(quat_exp(dx[:3]), self.q), p=self.p + dx[3:6])
