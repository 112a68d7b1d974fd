r"""Variables of the VIO error state beside the IMU block and its clones (immutable value types).

Each variable is a named block of :class:`eskf.filter.Filter`'s error state (``filt.add_variable``)
with

* ``size`` — its error dimension ``d``;
* ``blocks`` — named sub-blocks (``"cam0.theta"`` addresses ``Extrinsics.blocks["theta"]``);
* ``rotation_offsets`` — offsets of its 3-wide JPL rotation errors (the filter resets their
  covariance after an update, as for the IMU attitude: conventions.md §5);
* its estimate (the fields) and its **first estimate** :attr:`Variable.first_estimate` (for FEJ:
  the value when it was added or initialised; :meth:`Variable.boxplus` keeps it);
* ``boxplus(dx)`` — the corrected value, in this project's conventions: rotations
  ``q = exp_q(δθ) ⊗ q̂`` (JPL, δθ in the rotated-to frame, ``C(q) ≈ (I − ⌊δθ×⌋) C(q̂)``), everything
  else additive; and ``boxminus(other)``, its inverse (``other.boxplus(self.boxminus(other)) ==
  self``), which defines the error for numerical Jacobians.

============================  ====  ==================================================
variable                       d    error (in this order)
============================  ====  ==================================================
:class:`TimeOffset`            1    ``t̃_d`` [s] (``t_imu = t_cam + t_d``)
:class:`Extrinsics`            6    ``[δθ_CI (rad), δᴵp_C (m)]``; sub-blocks ``theta``, ``p``
:class:`CameraIntrinsics`      8    ``[f̃_x, f̃_y, c̃_x, c̃_y (px), d̃ (4)]``; ``proj``, ``dist``
:class:`ImuIntrinsicsVar`     24    :mod:`eskf.imu_intrinsics`; ``dw``, ``da``, ``theta_R``, ``tg``
:class:`Landmark`              3    ``ᴳp̃_f`` [m] (global XYZ)
============================  ====  ==================================================
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from .errors import ArgumentError, NonFiniteError
from .imu_intrinsics import INTRINSICS_BLOCKS, INTRINSICS_DIM, ImuIntrinsics
from .quaternion import quat_exp, quat_inverse, quat_log, quat_multiply, quat_normalize, quat_to_rot
from .state import _vec as _vector  # the one checked-vector constructor of the value types

__all__ = [
    "Variable",
    "TimeOffset",
    "Extrinsics",
    "CameraIntrinsics",
    "ImuIntrinsicsVar",
    "Landmark",
    "CAMERA_MODELS",
]

CAMERA_MODELS = ("radtan", "equidistant")
_NO_BLOCKS: Mapping[str, slice] = MappingProxyType({})


def _unit_quat(q, name: str) -> np.ndarray:
    q = _vector(q, 4, name)
    if not np.any(q):
        raise ArgumentError(f"{name} is the zero quaternion; expected a unit JPL quaternion x, y, z, w")
    q = quat_normalize(q)
    q.setflags(write=False)
    return q


def _error(dx, n: int, name: str) -> np.ndarray:
    d = np.asarray(dx, dtype=float).reshape(-1)
    if d.shape != (n,):
        raise ArgumentError(f"{name}: error must have shape ({n},), got {np.shape(dx)}")
    if not np.all(np.isfinite(d)):
        raise NonFiniteError(f"{name}: error must be finite, got {d}")
    return d


class Variable:
    """Protocol and shared behaviour of the state variables (subclasses are frozen dataclasses).

    Attributes
    ----------
    size : int
        Error dimension.
    blocks : Mapping[str, slice]
        Named sub-blocks of the error (offsets within the variable).
    rotation_offsets : tuple of int
        First index of every JPL rotation error ``δθ`` (3 wide) inside the variable.
    """

    size: ClassVar[int] = 0
    blocks: ClassVar[Mapping[str, slice]] = _NO_BLOCKS
    rotation_offsets: ClassVar[tuple[int, ...]] = ()

    @property
    def first_estimate(self):
        """The value this variable had when it was added or initialised (FEJ linearisation point),
        a value of the same type whose own first estimate is itself."""
        fe = self._fej
        return self if fe is None else fe

    def with_first_estimate(self, first=None):
        """A copy whose first estimate is ``first`` (default: the current value)."""
        fe = None if first is None or first is self else first.first_estimate
        return replace(self, _fej=fe)

    def _keep_fej(self, new):
        object.__setattr__(new, "_fej", self.first_estimate)
        return new

    def boxplus(self, dx):  # pragma: no cover - every subclass implements it
        raise NotImplementedError

    def boxminus(self, other):  # pragma: no cover - every subclass implements it
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class TimeOffset(Variable):
    """Camera–IMU time offset ``t_d`` [s]: a frame stamped ``t_cam`` was taken at ``t_cam + t_d``
    on the IMU clock (OpenVINS' sign). Error (1): ``t_d = t̂_d + t̃_d``."""

    t_d: float
    _fej: TimeOffset | None = field(default=None, repr=False, compare=False)

    size: ClassVar[int] = 1

    def __post_init__(self):
        try:
            t = float(self.t_d)
        except (TypeError, ValueError):
            raise ArgumentError(f"TimeOffset.t_d must be a number [s], got {self.t_d!r}") from None
        if not math.isfinite(t):
            raise NonFiniteError(f"TimeOffset.t_d must be finite, got {t!r}")
        object.__setattr__(self, "t_d", t)

    def boxplus(self, dx) -> TimeOffset:
        """``t_d + t̃_d``; ``dx`` shape (1,)."""
        d = _error(dx, 1, "TimeOffset")
        return self._keep_fej(TimeOffset(self.t_d + float(d[0])))

    def boxminus(self, other: TimeOffset) -> np.ndarray:
        return np.array([self.t_d - other.t_d])


@dataclass(frozen=True, eq=False)
class Extrinsics(Variable):
    """Camera–IMU extrinsics: rotation ``q_CI`` and the camera position ``ᴵp_C``.

    Parameters
    ----------
    q_CI : array_like, shape (4,)
        JPL quaternion mapping {I} vectors into the camera frame {C}: ``x_C = C(q_CI) x_I``
        (normalised, canonical sign ``q4 >= 0``).
    p_I_C : array_like, shape (3,)
        Position of the camera origin in {I} [m] (the lever arm): ``x_C = C(q_CI)(x_I − ᴵp_C)``.

    Notes
    -----
    Error (6) ``[δθ, δp]``: ``q_CI = exp_q(δθ) ⊗ q̂_CI`` (δθ in {C}), ``ᴵp_C = ᴵp̂_C + δp``;
    sub-blocks ``"theta"`` (0:3) and ``"p"`` (3:6).
    """

    q_CI: np.ndarray
    p_I_C: np.ndarray
    _fej: Extrinsics | None = field(default=None, repr=False, compare=False)

    size: ClassVar[int] = 6
    blocks: ClassVar[Mapping[str, slice]] = MappingProxyType({"theta": slice(0, 3), "p": slice(3, 6)})
    rotation_offsets: ClassVar[tuple[int, ...]] = (0,)

    def __post_init__(self):
        object.__setattr__(self, "q_CI", _unit_quat(self.q_CI, "Extrinsics.q_CI"))
        object.__setattr__(self, "p_I_C", _vector(self.p_I_C, 3, "Extrinsics.p_I_C"))

    @property
    def C_CI(self) -> np.ndarray:
        """``C(q_CI)`` (3, 3): maps {I} vectors into {C}."""
        return quat_to_rot(self.q_CI)

    def boxplus(self, dx) -> Extrinsics:
        """``[exp_q(δθ) ⊗ q̂_CI, ᴵp̂_C + δp]``; ``dx`` shape (6,)."""
        d = _error(dx, 6, "Extrinsics")
        return self._keep_fej(Extrinsics(quat_multiply(quat_exp(d[:3]), self.q_CI), self.p_I_C + d[3:]))

    def boxminus(self, other: Extrinsics) -> np.ndarray:
        return np.concatenate([quat_log(quat_multiply(self.q_CI, quat_inverse(other.q_CI))), self.p_I_C - other.p_I_C])


@dataclass(frozen=True, eq=False)
class CameraIntrinsics(Variable):
    """Pinhole intrinsics with radial-tangential or equidistant distortion.

    Parameters
    ----------
    fx, fy : float
        Focal lengths [px], > 0.
    cx, cy : float
        Principal point [px].
    distortion : array_like, shape (4,)
        ``radtan``: ``[k1, k2, p1, p2]``; ``equidistant`` (Kannala–Brandt / OpenCV fisheye):
        ``[k1, k2, k3, k4]``.
    model : {"radtan", "equidistant"}

    Notes
    -----
    Error (8, additive) ``[f̃_x, f̃_y, c̃_x, c̃_y, d̃ (4)]``; sub-blocks ``"proj"`` (0:4) and
    ``"dist"`` (4:8).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(4))
    model: str = "radtan"
    _fej: CameraIntrinsics | None = field(default=None, repr=False, compare=False)

    size: ClassVar[int] = 8
    blocks: ClassVar[Mapping[str, slice]] = MappingProxyType({"proj": slice(0, 4), "dist": slice(4, 8)})

    def __post_init__(self):
        if self.model not in CAMERA_MODELS:
            raise ArgumentError(f"CameraIntrinsics.model must be one of {CAMERA_MODELS}, got {self.model!r}")
        k = _vector([self.fx, self.fy, self.cx, self.cy], 4, "CameraIntrinsics (fx, fy, cx, cy)")
        if not (k[0] > 0.0 and k[1] > 0.0):
            raise ArgumentError(f"CameraIntrinsics focal lengths must be > 0 px, got fx={k[0]!r}, fy={k[1]!r}")
        for name, x in zip(("fx", "fy", "cx", "cy"), k, strict=True):
            object.__setattr__(self, name, float(x))
        object.__setattr__(self, "distortion", _vector(self.distortion, 4, "CameraIntrinsics.distortion"))

    @property
    def vector(self) -> np.ndarray:
        """``[fx, fy, cx, cy, d (4)]`` (8,)."""
        return np.concatenate([[self.fx, self.fy, self.cx, self.cy], self.distortion])

    @property
    def K(self) -> np.ndarray:
        """Camera matrix (3, 3) [px]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def boxplus(self, dx) -> CameraIntrinsics:
        """Additive; ``dx`` shape (8,)."""
        x = self.vector + _error(dx, 8, "CameraIntrinsics")
        return self._keep_fej(CameraIntrinsics(x[0], x[1], x[2], x[3], x[4:], self.model))

    def boxminus(self, other: CameraIntrinsics) -> np.ndarray:
        return self.vector - other.vector


@dataclass(frozen=True, eq=False)
class ImuIntrinsicsVar(Variable):
    """IMU intrinsics (:class:`eskf.imu_intrinsics.ImuIntrinsics`, model ``"rpng"`` or
    ``"kalibr"``) as a state variable: error (24) ``[d̃_w (6), d̃_a (6), δθ_R (3), t̃_g (9)]``,
    sub-blocks ``"dw"``, ``"da"``, ``"theta_R"``, ``"tg"``. With one in the state,
    :class:`~eskf.filter.Filter` corrects the IMU samples with it and propagates its
    cross-covariance with ``Φ`` / ``Qd`` of :func:`eskf.imu_intrinsics.intrinsics_transition`."""

    intrinsics: ImuIntrinsics = field(default_factory=ImuIntrinsics)
    _fej: ImuIntrinsicsVar | None = field(default=None, repr=False, compare=False)

    size: ClassVar[int] = INTRINSICS_DIM
    blocks: ClassVar[Mapping[str, slice]] = MappingProxyType(dict(INTRINSICS_BLOCKS))
    rotation_offsets: ClassVar[tuple[int, ...]] = (INTRINSICS_BLOCKS["theta_R"].start,)

    def __post_init__(self):
        if not isinstance(self.intrinsics, ImuIntrinsics):
            raise ArgumentError(f"ImuIntrinsicsVar needs an ImuIntrinsics, got {type(self.intrinsics).__name__}")

    def boxplus(self, dx) -> ImuIntrinsicsVar:
        return self._keep_fej(ImuIntrinsicsVar(self.intrinsics.boxplus(_error(dx, INTRINSICS_DIM, "ImuIntrinsicsVar"))))

    def boxminus(self, other: ImuIntrinsicsVar) -> np.ndarray:
        a, b = self.intrinsics, other.intrinsics
        from .imu_intrinsics import TRI_INDEX

        idx = TRI_INDEX[a.model]
        dw = [a.Dw[i, j] - b.Dw[i, j] for i, j in idx]
        da = [a.Da[i, j] - b.Da[i, j] for i, j in idx]
        th = quat_log(quat_multiply(a.q_R, quat_inverse(b.q_R)))
        return np.concatenate([dw, da, th, (a.Tg - b.Tg).reshape(-1)])


@dataclass(frozen=True, eq=False)
class Landmark(Variable):
    """A SLAM landmark: position ``ᴳp_f`` [m] in the global frame. Error (3, additive)."""

    p_G: np.ndarray
    _fej: Landmark | None = field(default=None, repr=False, compare=False)

    size: ClassVar[int] = 3

    def __post_init__(self):
        object.__setattr__(self, "p_G", _vector(self.p_G, 3, "Landmark.p_G"))

    def boxplus(self, dx) -> Landmark:
        return self._keep_fej(Landmark(self.p_G + _error(dx, 3, "Landmark")))

    def boxminus(self, other: Landmark) -> np.ndarray:
        return self.p_G - other.p_G
