r"""Pinhole projection with radial-tangential or equidistant distortion, and its Jacobians
(for measurement hooks that calibrate :class:`eskf.variables.CameraIntrinsics` online).

With ``x = X/Z``, ``y = Y/Z`` of a point ``p_C = [X, Y, Z]`` in the camera frame (Z > 0, [m]):

* ``radtan`` (OpenCV / Kalibr ``radtan``), ``d = [k1, k2, p1, p2]``: ``r² = x² + y²``,
  ``x_d = x (1 + k1 r² + k2 r⁴) + 2 p1 x y + p2 (r² + 2x²)``,
  ``y_d = y (1 + k1 r² + k2 r⁴) + p1 (r² + 2y²) + 2 p2 x y``;
* ``equidistant`` (Kannala–Brandt, OpenCV fisheye / Kalibr ``equidistant``), ``d = [k1 … k4]``:
  ``r = √(x² + y²)``, ``θ = atan r``, ``θ_d = θ (1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸)``,
  ``[x_d, y_d] = (θ_d / r) [x, y]`` (``θ_d / r → 1`` as ``r → 0``);

then ``u = f_x x_d + c_x``, ``v = f_y y_d + c_y`` [px]. The intrinsics error is additive
(``[f̃_x, f̃_y, c̃_x, c̃_y, d̃]``, :class:`~eskf.variables.CameraIntrinsics`).
"""

from __future__ import annotations

import numpy as np

from .errors import ArgumentError

__all__ = ["project"]


def _distort(model: str, d, x: float, y: float):
    """``(x_d, y_d)``, ``∂(x_d, y_d)/∂(x, y)`` (2, 2), ``∂(x_d, y_d)/∂d`` (2, 4)."""
    if model == "radtan":
        k1, k2, p1, p2 = d
        r2 = x * x + y * y
        rad = 1.0 + k1 * r2 + k2 * r2 * r2
        drad = k1 + 2.0 * k2 * r2  # ∂rad/∂(r²)
        xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        J = np.array([
            [rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x, 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y],
            [2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y, rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x],
        ])
        Jd = np.array([
            [x * r2, x * r2 * r2, 2.0 * x * y, r2 + 2.0 * x * x],
            [y * r2, y * r2 * r2, r2 + 2.0 * y * y, 2.0 * x * y],
        ])
        return xd, yd, J, Jd
    k1, k2, k3, k4 = d
    r = np.hypot(x, y)
    if r < 1e-10:  # θ_d / r = 1 + O(r²): the pinhole to first order
        return x, y, np.eye(2), np.zeros((2, 4))
    th = np.arctan(r)
    t2 = th * th
    poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
    thd = th * poly
    dthd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))  # ∂θ_d/∂θ
    s = thd / r
    ds_dr = (dthd / (1.0 + r * r) - s) / r  # ∂(θ_d/r)/∂r
    u = np.array([x, y])
    J = s * np.eye(2) + np.outer(u, u) * (ds_dr / r)
    Jd = np.outer(u / r, th * np.array([t2, t2 * t2, t2**3, t2**4]))
    return s * x, s * y, J, Jd


def project(intr, p_C):
    """Pixel coordinates of a camera-frame point and their Jacobians.

    Parameters
    ----------
    intr : eskf.variables.CameraIntrinsics
    p_C : array_like, shape (3,)
        Point in the camera frame [m], ``Z > 0``.

    Returns
    -------
    uv : ndarray (2,)
        ``[u, v]`` [px].
    J_p : ndarray (2, 3)
        ``∂uv/∂p_C`` [px/m].
    J_intr : ndarray (2, 8)
        ``∂uv/∂[f_x, f_y, c_x, c_y, d (4)]``: the ``H`` block of the intrinsics variable.
    """
    p = np.asarray(p_C, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or not p[2] > 0.0:
        raise ArgumentError(f"p_C must be a finite point in front of the camera (Z > 0), got {p_C!r}")
    X, Y, Z = p
    x, y = X / Z, Y / Z
    xd, yd, J, Jd = _distort(intr.model, intr.distortion, x, y)
    F = np.diag([intr.fx, intr.fy])
    J_xy = np.array([[1.0 / Z, 0.0, -x / Z], [0.0, 1.0 / Z, -y / Z]])
    J_intr = np.zeros((2, 8))
    J_intr[0, 0], J_intr[1, 1] = xd, yd
    J_intr[0, 2] = J_intr[1, 3] = 1.0
    J_intr[:, 4:] = F @ Jd
    return np.array([intr.fx * xd + intr.cx, intr.fy * yd + intr.cy]), F @ J @ J_xy, J_intr
