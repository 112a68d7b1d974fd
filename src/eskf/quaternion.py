r"""JPL quaternion algebra (Trawny & Roumeliotis 2005, MSCKF, OpenVINS).

See :mod:`eskf.conventions` for the convention page. In short:

* storage order ``[x, y, z, w]`` (vector part first, scalar last);
* product with :math:`ij = -k`: :math:`q \otimes p = [q_4 p_v + p_4 q_v - q_v \times p_v;\;
  q_4 p_4 - q_v \cdot p_v]` (conventions.md §1);
* :math:`C(q) = (2q_4^2-1) I - 2 q_4 \lfloor q_v\times\rfloor + 2 q_v q_v^T`; for the state
  quaternion ``q_IG`` it maps G-frame vectors into the IMU frame: ``x_I = C(q_IG) @ x_G``;
* :math:`C(q \otimes p) = C(q) C(p)`; ``exp_q(phi) = [sin(|phi|/2) phi/|phi|; cos(|phi|/2)]``
  and ``C(exp_q(phi)) = expm(-[phi x])``;
* the four numbers of a JPL ``q_IG`` read as a Hamilton ``[x, y, z, w]`` quaternion are the
  body-to-world rotation ``R_GI`` (``scipy.spatial.transform.Rotation.from_quat(q_IG)``).

Functions accept a single quaternion of shape ``(4,)`` or a stack ``(N, 4)`` unless stated; they
never modify their inputs. All of them work with complex arrays (used by complex-step tests)
except those that normalise or take a canonical sign.
"""

from __future__ import annotations

import numpy as np

from .errors import NonFiniteError

__all__ = [
    "skew",
    "quat_identity",
    "quat_multiply",
    "quat_inverse",
    "quat_normalize",
    "quat_canonical",
    "quat_to_rot",
    "rot_to_quat",
    "quat_exp",
    "quat_log",
    "omega_matrix",
    "xi_matrix",
    "quat_left_matrix",
    "quat_right_matrix",
    "quat_from_hamilton",
    "quat_to_hamilton",
    "quat_to_scipy",
    "quat_from_scipy",
    "quat_slerp",
]

_SMALL_ANGLE = 1e-8


def skew(v) -> np.ndarray:
    r"""Cross-product matrix :math:`\lfloor v\times\rfloor` so that ``skew(a) @ b == cross(a, b)``.

    Parameters
    ----------
    v : array_like, shape (3,) or (N, 3)

    Returns
    -------
    ndarray, shape (3, 3) or (N, 3, 3)
    """
    v = np.asarray(v)
    out = np.zeros(v.shape[:-1] + (3, 3), dtype=v.dtype)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1] = -z
    out[..., 0, 2] = y
    out[..., 1, 0] = z
    out[..., 1, 2] = -x
    out[..., 2, 0] = -y
    out[..., 2, 1] = x
    return out


def quat_identity() -> np.ndarray:
    """Identity quaternion ``[0, 0, 0, 1]``."""
    return np.array([0.0, 0.0, 0.0, 1.0])


def quat_multiply(q, p) -> np.ndarray:
    r"""JPL quaternion product :math:`q \otimes p` (conventions.md §1, :math:`ij = -k`).

    Parameters
    ----------
    q, p : array_like, shape (4,) or (N, 4)
        Quaternions ``[x, y, z, w]``; broadcast against each other.

    Returns
    -------
    ndarray, shape (4,) or (N, 4)
        ``[q4 pv + p4 qv - qv x pv, q4 p4 - qv . pv]``. Frames chain as
        ``q_AC = q_AB ⊗ q_BC`` and ``C(q ⊗ p) = C(q) C(p)``.
    """
    q = np.asarray(q)
    p = np.asarray(p)
    qv, q4 = q[..., :3], q[..., 3:4]
    pv, p4 = p[..., :3], p[..., 3:4]
    vec = q4 * pv + p4 * qv - np.cross(qv, pv)
    sca = q4 * p4 - np.sum(qv * pv, axis=-1, keepdims=True)
    return np.concatenate([vec, sca], axis=-1)


def quat_inverse(q) -> np.ndarray:
    """Inverse (conjugate) of a unit quaternion: ``[-qv, q4]``."""
    q = np.asarray(q)
    out = q.copy()
    out[..., :3] = -out[..., :3]
    return out


def quat_canonical(q) -> np.ndarray:
    """Return ``q`` or ``-q`` (the same rotation) with ``q4 >= 0``."""
    q = np.asarray(q, dtype=float)
    sign = np.where(q[..., 3:4] < 0.0, -1.0, 1.0)
    return q * sign


def quat_normalize(q, canonical: bool = True) -> np.ndarray:
    """Unit-normalise a quaternion and, by default, choose the sign with ``q4 >= 0``.

    Raises
    ------
    ValueError
        If the norm is zero or not finite.
    """
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n == 0.0):
        raise NonFiniteError("cannot normalise a quaternion of zero or non-finite norm")
    q = q / n
    return quat_canonical(q) if canonical else q


def quat_to_rot(q) -> np.ndarray:
    r"""Rotation matrix :math:`C(q)` of a JPL quaternion (conventions.md §1).

    For the state quaternion ``q_IG`` the result is ``C_IG``: ``x_I = C_IG @ x_G``.

    Parameters
    ----------
    q : array_like, shape (4,) or (N, 4)
        Unit quaternion ``[x, y, z, w]``.

    Returns
    -------
    ndarray, shape (3, 3) or (N, 3, 3)
        :math:`(2q_4^2 - 1) I - 2 q_4 \lfloor q_v\times\rfloor + 2 q_v q_v^T`.
    """
    q = np.asarray(q)
    qv, q4 = q[..., :3], q[..., 3]
    eye = np.eye(3)
    c = (2.0 * q4**2 - 1.0)[..., None, None] * eye
    c = c - 2.0 * q4[..., None, None] * skew(qv)
    c = c + 2.0 * qv[..., :, None] * qv[..., None, :]
    return c


def rot_to_quat(C) -> np.ndarray:
    """JPL quaternion ``q`` with ``quat_to_rot(q) == C`` (canonical sign ``q4 >= 0``).

    Parameters
    ----------
    C : array_like, shape (3, 3) or (N, 3, 3)
        Rotation matrix (orthonormal, det +1).

    Returns
    -------
    ndarray, shape (4,) or (N, 4)
    """
    from scipy.spatial.transform import Rotation

    C = np.asarray(C, dtype=float)
    # C(q) = R_GI^T where R_GI is the Hamilton matrix of the same four numbers (conventions §4).
    q = Rotation.from_matrix(np.swapaxes(C, -1, -2)).as_quat()
    return quat_canonical(q)


def quat_exp(phi) -> np.ndarray:
    r"""Quaternion exponential ``exp_q(phi) = [sin(|phi|/2) phi/|phi|; cos(|phi|/2)]``.

    ``C(exp_q(phi)) = expm(-[phi x])``; the same numbers as
    ``scipy Rotation.from_rotvec(phi).as_quat()``. Small angles use the Taylor series.

    Parameters
    ----------
    phi : array_like, shape (3,) or (N, 3)
        Rotation vector [rad].
    """
    phi = np.asarray(phi)
    theta2 = np.sum(phi * phi, axis=-1, keepdims=True)
    theta = np.sqrt(theta2)
    small = np.real(theta) < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    # sin(theta/2)/theta and cos(theta/2), with their series where theta is tiny.
    k = np.where(small, 0.5 - theta2 / 48.0, np.sin(safe / 2.0) / safe)
    w = np.where(small, 1.0 - theta2 / 8.0, np.cos(safe / 2.0))
    return np.concatenate([k * phi, w], axis=-1)


def quat_log(q) -> np.ndarray:
    """Inverse of :func:`quat_exp`: the rotation vector [rad] of a unit quaternion, |phi| <= pi.

    The sign of ``q`` is irrelevant (``q`` and ``-q`` give the same rotation vector). Complex
    input (complex-step differentiation) is supported for rotations below pi.
    """
    q = np.asarray(q)
    sign = np.where(np.real(q[..., 3:4]) < 0.0, -1.0, 1.0)
    q = q * sign
    qv, q4 = q[..., :3], q[..., 3:4]
    s2 = np.sum(qv * qv, axis=-1, keepdims=True)
    s = np.sqrt(s2)
    small = np.abs(s) < _SMALL_ANGLE
    s_safe = np.where(small, 1.0, s)
    if np.iscomplexobj(q):
        q4_safe = np.where(np.abs(q4) == 0.0, 1.0, q4)
        big = 2.0 * np.arctan(s_safe / q4_safe) / s_safe
    else:
        big = 2.0 * np.arctan2(s_safe, q4) / s_safe
    q4_nz = np.where(np.abs(q4) == 0.0, 1.0, q4)
    series = 2.0 / q4_nz * (1.0 - s2 / (3.0 * q4_nz**2))
    return np.where(small, series, big) * qv


def omega_matrix(w) -> np.ndarray:
    r"""The 4×4 matrix :math:`\Omega(\omega) = [[-\lfloor\omega\times\rfloor, \omega], [-\omega^T, 0]]`.

    JPL kinematics: ``q_dot = 0.5 * omega_matrix(w) @ q = 0.5 * [w; 0] ⊗ q`` with ``w`` the body
    rate in {I} (conventions.md §2). ``omega_matrix(w) @ omega_matrix(w) = -|w|^2 I4``.
    """
    w = np.asarray(w)
    out = np.zeros(w.shape[:-1] + (4, 4), dtype=w.dtype)
    out[..., :3, :3] = -skew(w)
    out[..., :3, 3] = w
    out[..., 3, :3] = -w
    return out


def xi_matrix(q) -> np.ndarray:
    r""":math:`\Xi(q) = [q_4 I + \lfloor q_v\times\rfloor; -q_v^T]` (4×3): ``q_dot = 0.5 Xi(q) w``."""
    q = np.asarray(q)
    out = np.zeros(q.shape[:-1] + (4, 3), dtype=q.dtype)
    out[..., :3, :] = q[..., 3, None, None] * np.eye(3) + skew(q[..., :3])
    out[..., 3, :] = -q[..., :3]
    return out


def quat_left_matrix(q) -> np.ndarray:
    r"""``L(q)`` with ``q ⊗ p = L(q) @ p``: :math:`[[q_4 I - \lfloor q_v\times\rfloor, q_v], [-q_v^T, q_4]]`."""
    q = np.asarray(q)
    out = np.zeros(q.shape[:-1] + (4, 4), dtype=q.dtype)
    out[..., :3, :3] = q[..., 3, None, None] * np.eye(3) - skew(q[..., :3])
    out[..., :3, 3] = q[..., :3]
    out[..., 3, :3] = -q[..., :3]
    out[..., 3, 3] = q[..., 3]
    return out


def quat_right_matrix(p) -> np.ndarray:
    r"""``R(p)`` with ``q ⊗ p = R(p) @ q``: :math:`[[p_4 I + \lfloor p_v\times\rfloor, p_v], [-p_v^T, p_4]]`."""
    p = np.asarray(p)
    out = np.zeros(p.shape[:-1] + (4, 4), dtype=p.dtype)
    out[..., :3, :3] = p[..., 3, None, None] * np.eye(3) + skew(p[..., :3])
    out[..., :3, 3] = p[..., :3]
    out[..., 3, :3] = -p[..., :3]
    out[..., 3, 3] = p[..., 3]
    return out


def quat_from_hamilton(q_GI, *, scalar_first: bool = False) -> np.ndarray:
    """JPL ``q_IG`` from a Hamilton body-to-world quaternion ``q_GI``.

    The four numbers are the same rotation (conventions.md §4), so only the storage order changes
    and the sign is made canonical. As ``scipy.spatial.transform.Rotation.from_quat`` does, the
    order is ``[x, y, z, w]`` unless ``scalar_first`` (``[w, x, y, z]``: EuRoC, Eigen's
    constructor).

    Parameters
    ----------
    q_GI : array_like, shape (..., 4)
        Hamilton body-to-world quaternion(s).
    scalar_first : bool
        Whether the input is stored ``[w, x, y, z]``.

    Returns
    -------
    ndarray, shape (..., 4)
        JPL ``q_IG`` ``[x, y, z, w]``, unit, ``w >= 0``.
    """
    q = np.asarray(q_GI, dtype=float)
    if scalar_first:
        q = np.concatenate([q[..., 1:4], q[..., :1]], axis=-1)
    return quat_normalize(q)


def quat_to_hamilton(q_IG, *, scalar_first: bool = False) -> np.ndarray:
    """Hamilton body-to-world quaternion (TUM, rerun, scipy; EuRoC with ``scalar_first``) of ``q_IG``.

    The same four numbers (conventions.md §4) in a new array, ``[x, y, z, w]`` unless
    ``scalar_first`` (``[w, x, y, z]``), as ``scipy.spatial.transform.Rotation.as_quat`` orders.

    Parameters
    ----------
    q_IG : array_like, shape (..., 4)
        JPL quaternion(s) ``[x, y, z, w]``.
    scalar_first : bool
        Whether to return ``[w, x, y, z]``.

    Returns
    -------
    ndarray, shape (..., 4)
        float64, writable, never a view of the input.
    """
    q = np.asarray(q_IG, dtype=float)
    if scalar_first:
        return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)
    return np.array(q, dtype=float, copy=True)


def _deprecated(old: str, new: str):
    import warnings

    warnings.warn(f"eskf.quaternion.{old} is deprecated (removed in the next release): use {new}",
                  DeprecationWarning, stacklevel=3)  # fmt: skip


def quat_from_hamilton_xyzw(q_GI_xyzw) -> np.ndarray:
    """Deprecated: :func:`quat_from_hamilton` (``scalar_first=False``)."""
    _deprecated("quat_from_hamilton_xyzw", "quat_from_hamilton(q)")
    return quat_from_hamilton(q_GI_xyzw)


def quat_to_hamilton_xyzw(q_IG) -> np.ndarray:
    """Deprecated: :func:`quat_to_hamilton` (``scalar_first=False``)."""
    _deprecated("quat_to_hamilton_xyzw", "quat_to_hamilton(q)")
    return quat_to_hamilton(q_IG)


def quat_from_hamilton_wxyz(q_GI_wxyz) -> np.ndarray:
    """Deprecated: :func:`quat_from_hamilton` with ``scalar_first=True``."""
    _deprecated("quat_from_hamilton_wxyz", "quat_from_hamilton(q, scalar_first=True)")
    return quat_from_hamilton(q_GI_wxyz, scalar_first=True)


def quat_to_hamilton_wxyz(q_IG) -> np.ndarray:
    """Deprecated: :func:`quat_to_hamilton` with ``scalar_first=True``."""
    _deprecated("quat_to_hamilton_wxyz", "quat_to_hamilton(q, scalar_first=True)")
    return quat_to_hamilton(q_IG, scalar_first=True)


def quat_to_scipy(q_IG):
    """``scipy.spatial.transform.Rotation`` of the body-to-world rotation ``R_GI`` of ``q_IG``.

    ``quat_to_scipy(q).as_matrix() == quat_to_rot(q).T`` and ``.apply(x_I) == x_G``.
    """
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q_IG, dtype=float))


def quat_from_scipy(R_GI) -> np.ndarray:
    """JPL ``q_IG`` from a scipy ``Rotation`` holding the body-to-world rotation ``R_GI``."""
    return quat_canonical(R_GI.as_quat())


def quat_slerp(q0, q1, alpha) -> np.ndarray:
    """Spherical interpolation between JPL quaternions: ``exp_q(alpha * log(q1 ⊗ q0^-1)) ⊗ q0``.

    Parameters
    ----------
    q0, q1 : array_like, shape (4,) or (N, 4)
    alpha : float or array_like, shape () or (N,)
        Interpolation fraction in [0, 1].
    """
    q0 = np.asarray(q0, dtype=float)
    d = quat_log(quat_multiply(q1, quat_inverse(q0)))
    a = np.asarray(alpha, dtype=float)[..., None]
    return quat_normalize(quat_multiply(quat_exp(a * d), q0))
