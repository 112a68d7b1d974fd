#!/usr/bin/env python3
r"""A feature-based MSCKF on simulated data, written on eskf's public API only.

What it simulates (all truth from closed-form motion, never from the filter)
-------------------------------------------------------------------------
* Motion: :class:`eskf.simulate.FigureEightTrajectory` with an 8 s period (``--period``; body rate up
  to 1.15 rad/s, acceleration up to 4.1 m/s², speed up to 3.9 m/s), local frame, gravity (0, 0, −9.81).
* IMU: 200 Hz point samples (:func:`eskf.simulate.simulate_imu`) with white noise and bias random
  walks (EuRoC / ADIS16448 densities), random initial biases.
* World: ``--landmarks`` points (default 3000) in a cylindrical shell (radius 4.5–7 m, ``--world-radius``,
  height −1…3.5 m) around the figure eight, a room-sized scene.
* Camera: pinhole 752 × 480 px, ``f = 460 px``, ``c = (376, 240)``, looking along the IMU's +x with
  non-identity extrinsics ``q_CI`` (JPL, ``x_C = C(q_CI)(x_I − ᴵp_C)``) and a lever arm
  ``ᴵp_C = (0.10, −0.04, 0.03) m``. Frames at ``--cam-rate`` (default 10 Hz) at IMU-clock times
  ``t_imu = k / rate + 2.1 ms``, stamped on the camera clock ``t_cam = t_imu − t_d`` (true
  ``t_d = 3 ms``; ``t_imu = t_cam + t_d``).
* Tracking: up to ``--features`` (default 50) tracks at a time, each on one landmark; a track gets
  a pixel measurement ``uv + n``, ``n ~ N(0, σ² I)``, σ = 1 px, at every frame while the landmark
  is in front of the camera and inside the image, and is lost when it leaves the view or with
  probability 2 % per frame (tracker failure). New tracks fill the free places from the visible
  landmarks.

The MSCKF (one filter per run)
------------------------------
:class:`eskf.filter.Filter` with ``window_policy="manual"`` and ``max_clones`` (default 30):
at every frame ``propagate_and_clone(t_cam)``, then the features to process are (a) the tracks lost
at this frame with at least 3 observations and (b) when the window exceeds ``max_clones``, every
track observed from the oldest clone (with all its observations; it restarts empty). Each is
triangulated from its clone poses (:func:`triangulate`: midpoint initial guess, Gauss–Newton on the
reprojection error), linearised (:func:`observation`), projected onto the left null space of its
landmark Jacobian and gated at χ²₀.₉₅ (:mod:`eskf.msckf`), and the accepted ones are applied in one
:meth:`Filter.update`. Only then is the oldest clone marginalised (:meth:`Filter.trim_window`):
update first, then marginalise, as OpenVINS and msckf_vio do.

``--update list`` (default) hands the list of per-feature measurements to :meth:`Filter.update`,
which gates each and stacks the accepted ones; ``--update compress`` gates each with
:func:`eskf.msckf.chi2_gate`, stacks the accepted ones and compresses the stack with
:func:`eskf.msckf.compress` (QR) before one update (the same update, fewer rows when they exceed
the columns touched).

Options that need the state-variable API (issue 16: ``Filter.add_variable``, ``eskf.variables``,
``Filter(linearization=...)``): ``--calibrate`` (online ``t_d`` and extrinsics), ``--slam N``
(N long-lived features kept as landmark variables) and ``--fej on|oc``. On an eskf without that API
they stop with a clear "not available" message (exit 2) instead of running something else.

What it reports
---------------
Position and attitude RMSE over all frames and runs; pose (δθ, p̃; 6 dof), IMU (15 dof) and yaw
(1 dof, the attitude error about gravity) NEES at every frame after the update, its average per run and over runs (ANEES), with the 99 % band of the
R-run mean, ``[χ²₀.₀₀₅(R d), χ²₀.₉₉₅(R d)] / R`` (scipy), and the fraction of frames whose run-mean
is inside it; with ``--calibrate`` the final ``t_d`` and extrinsic errors with their σ; the per-frame
cost split (µs, medians of wall clock and of process CPU time) into propagation (``feed_imu`` + ``propagate_and_clone``), linearisation
(triangulation, Jacobians, null space, gating or compression), update (:meth:`Filter.update`),
marginalisation (:meth:`Filter.trim_window`) and the rest (simulated tracking and metrics).

Usage::

    python scripts/msckf_sim.py --runs 5 --duration 60 --seed 0 --fej off
    python scripts/msckf_sim.py --runs 3 --duration 30 --seed 0 --fej on --calibrate --json

Measured figures (60 s, several seeds, FEJ/OC, calibration, cost): docs/msckf-example.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from eskf import (
    FigureEightTrajectory,
    ImuNoise,
    LocalFrame,
    NominalState,
    Propagator,
    simulate_imu,
)
from eskf.errors import EskfError, MeasurementError
from eskf.filter import Filter
from eskf.montecarlo import average_nees_band
from eskf.msckf import chi2_gate, compress, feature_measurement
from eskf.quaternion import (
    quat_exp,
    quat_inverse,
    quat_log,
    quat_multiply,
    quat_to_rot,
    rot_to_quat,
    skew,
)
from eskf.update import Measurement

NOISE = ImuNoise(
    gyroscope_noise_density=1.6968e-4,
    gyroscope_random_walk=1.9393e-5,
    accelerometer_noise_density=2.0e-3,
    accelerometer_random_walk=3.0e-3,
)
#: Initial IMU error σ per axis: θ [rad], b_g [rad/s], v [m/s], b_a [m/s²], p [m].
SIGMA0 = np.array([5e-3] * 3 + [1e-3] * 3 + [5e-2] * 3 + [2e-2] * 3 + [2e-2] * 3)
IMU_BLOCKS = ("theta", "bg", "v", "ba", "p")
#: C(q_CI) of a camera looking along the IMU's +x: x_C = −y_I, y_C = −z_I, z_C = +x_I, then tilted
#: by a few degrees so that no axis is aligned.
_C_CI_BASE = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
Q_CI_TRUE = quat_multiply(quat_exp(np.radians([3.0, -2.0, 4.0])), rot_to_quat(_C_CI_BASE))
P_I_C_TRUE = np.array([0.10, -0.04, 0.03])


class NotAvailableError(EskfError, RuntimeError):
    """An option needs an eskf API this installation does not have."""


# ----------------------------------------------------------------------------- camera model
@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics [px] and the image size [px]; no distortion."""

    fx: float = 460.0
    fy: float = 460.0
    cx: float = 376.0
    cy: float = 240.0
    width: int = 752
    height: int = 480

    def project(self, p_C):
        """Pixel ``uv`` (…, 2) of camera-frame points ``p_C`` (…, 3) and ``∂uv/∂p_C`` (…, 2, 3)."""
        p_C = np.asarray(p_C, dtype=float)
        x, y, z = p_C[..., 0], p_C[..., 1], p_C[..., 2]
        iz = 1.0 / z
        uv = np.stack([self.fx * x * iz + self.cx, self.fy * y * iz + self.cy], axis=-1)
        J = np.zeros(p_C.shape[:-1] + (2, 3))
        J[..., 0, 0] = self.fx * iz
        J[..., 0, 2] = -self.fx * x * iz * iz
        J[..., 1, 1] = self.fy * iz
        J[..., 1, 2] = -self.fy * y * iz * iz
        return uv, J

    def normalized(self, uv):
        """Normalised image coordinates ``(u − c_x)/f_x, (v − c_y)/f_y`` of pixels (…, 2)."""
        uv = np.asarray(uv, dtype=float)
        return np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)

    def visible(self, p_C, margin: float = 2.0, min_depth: float = 0.3):
        """Mask of points in front of the camera (depth > ``min_depth`` m) that land inside the image."""
        p_C = np.asarray(p_C, dtype=float)
        z = p_C[..., 2]
        ok = z > min_depth
        zs = np.where(ok, z, 1.0)
        u = self.fx * p_C[..., 0] / zs + self.cx
        v = self.fy * p_C[..., 1] / zs + self.cy
        return ok & (u >= margin) & (u <= self.width - margin) & (v >= margin) & (v <= self.height - margin)


def camera_pose(q_IG, p_GI, q_CI, p_I_C):
    """The camera's ``C_CG`` (3, 3) and position ``ᴳp_C`` (3,) from an IMU pose and the extrinsics.

    ``C_CG = C(q_CI) C(q_IG)``, ``ᴳp_C = ᴳp_I + C(q_IG)ᵀ ᴵp_C``.
    """
    C_IG = quat_to_rot(q_IG)
    return quat_to_rot(q_CI) @ C_IG, np.asarray(p_GI, dtype=float) + C_IG.T @ np.asarray(p_I_C, dtype=float)


def observation(camera: PinholeCamera, q_IG, p_GI, q_CI, p_I_C, p_f):
    r"""Predicted pixel of landmark ``ᴳp_f`` from an IMU pose, and its Jacobians.

    ``ᴵp = C(q_IG)(ᴳp_f − ᴳp_I)``, ``ᶜp = C(q_CI)(ᴵp − ᴵp_C)``, ``uv = π(ᶜp)``.
    Error conventions (JPL, conventions.md §5): ``q_IG = exp_q(δθ) ⊗ q̂_IG``,
    ``q_CI = exp_q(δθ_C) ⊗ q̂_CI`` (so ``C ≈ (I − ⌊δθ×⌋) Ĉ``), positions additive. Then

    * ``∂ᶜp/∂δθ = Ĉ_CI ⌊ᴵp̂×⌋``, ``∂ᶜp/∂p̃_I = −Ĉ_CI Ĉ_IG``, ``∂ᶜp/∂p̃_f = Ĉ_CI Ĉ_IG``,
    * ``∂ᶜp/∂δθ_C = ⌊ᶜp̂×⌋``, ``∂ᶜp/∂δᴵp_C = −Ĉ_CI``.

    Parameters
    ----------
    camera : PinholeCamera
    q_IG : array_like (4,) or (m, 4)
        IMU attitude(s), JPL xyzw.
    p_GI : array_like (3,) or (m, 3)
        IMU position(s) in {G} [m].
    q_CI : array_like (4,)
        Extrinsic rotation, JPL xyzw.
    p_I_C : array_like (3,)
        Camera position in {I} [m].
    p_f : array_like (3,)
        Landmark in {G} [m].

    Returns
    -------
    uv : ndarray (2,) or (m, 2)
        [px].
    H_pose : ndarray (2, 6) or (m, 2, 6)
        W.r.t. the IMU (clone) pose error ``[δθ, p̃]``.
    H_f : ndarray (2, 3) or (m, 2, 3)
        W.r.t. the landmark error ``p̃_f``.
    H_ext : ndarray (2, 6) or (m, 2, 6)
        W.r.t. the extrinsics error ``[δθ_C, δᴵp_C]``.
    p_C : ndarray (3,) or (m, 3)
        The landmark in the camera frame [m].
    """
    q_IG = np.asarray(q_IG, dtype=float)
    single = q_IG.ndim == 1
    q_IG = np.atleast_2d(q_IG)
    p_GI = np.atleast_2d(np.asarray(p_GI, dtype=float))
    C_IG = quat_to_rot(q_IG)  # (m, 3, 3)
    C_CI = quat_to_rot(np.asarray(q_CI, dtype=float))
    p_I = np.einsum("mij,mj->mi", C_IG, np.asarray(p_f, dtype=float) - p_GI)
    p_C = (p_I - np.asarray(p_I_C, dtype=float)) @ C_CI.T
    uv, J = camera.project(p_C)  # (m, 2), (m, 2, 3)
    JC = J @ C_CI  # (m, 2, 3)
    H_f = np.einsum("mij,mjk->mik", JC, C_IG)
    H_pose = np.concatenate([np.einsum("mij,mjk->mik", JC, skew(p_I)), -H_f], axis=2)
    H_ext = np.concatenate([np.einsum("mij,mjk->mik", J, skew(p_C)), -JC], axis=2)
    if single:
        return uv[0], H_pose[0], H_f[0], H_ext[0], p_C[0]
    return uv, H_pose, H_f, H_ext, p_C


def clone_time_jacobian(omega_I, v_G):
    """``∂[δθ, p̃]/∂t``: the pose error that a later capture time ``t + δt`` makes, ``[ω_I δt, v_G δt]``.

    With ``q̇_IG = ½[ω_I; 0] ⊗ q_IG`` (JPL), ``q(t + δt) ≈ exp_q(ω_I δt) ⊗ q(t)`` and
    ``p(t + δt) ≈ p(t) + v δt``; a measurement's Jacobian with respect to ``t_d`` is
    ``H_pose @ clone_time_jacobian(ω, v)`` (6, 1).
    """
    return np.concatenate([np.asarray(omega_I, dtype=float), np.asarray(v_G, dtype=float)]).reshape(6, 1)


def extrinsic_error(q_CI_true, p_I_C_true, q_CI_est, p_I_C_est):
    """``[δθ, δp]`` (6,) with ``q_true = exp_q(δθ) ⊗ q_est``, ``p_true = p_est + δp`` (truth ⊟ estimate)."""
    dth = quat_log(quat_multiply(np.asarray(q_CI_true, dtype=float), quat_inverse(np.asarray(q_CI_est, dtype=float))))
    return np.concatenate([dth, np.asarray(p_I_C_true, dtype=float) - np.asarray(p_I_C_est, dtype=float)])


# ----------------------------------------------------------------------------- triangulation
def triangulate(C_CG, p_GC, xy, iterations: int = 10, max_cond: float = 1e8):
    r"""Landmark ``ᴳp_f`` from its normalised image coordinates in several views (Gauss–Newton).

    Initial guess: the point closest to all viewing rays (``Σ (I − d dᵀ)(p − ᴳp_C) = 0``, ``d`` the
    unit ray in {G}); then Gauss–Newton on ``Σ |xy_j − π_n(C_CjG (p − ᴳp_Cj))|²`` (π_n the normalised
    projection).

    Parameters
    ----------
    C_CG : array_like (m, 3, 3)
        Camera attitudes (``x_C = C_CG (x_G − ᴳp_C)``).
    p_GC : array_like (m, 3)
        Camera positions in {G} [m].
    xy : array_like (m, 2)
        Normalised image coordinates.

    Returns
    -------
    ndarray (3,) or None
        ``None`` when the views do not determine the point (parallel rays, a point behind a
        camera, an ill-conditioned normal matrix, no convergence).
    """
    C_CG = np.asarray(C_CG, dtype=float)
    p_GC = np.asarray(p_GC, dtype=float)
    xy = np.asarray(xy, dtype=float)
    m = xy.shape[0]
    if m < 2:
        return None
    b_C = np.concatenate([xy, np.ones((m, 1))], axis=1)
    d = np.einsum("mji,mj->mi", C_CG, b_C)  # C_CGᵀ b
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    A = proj.sum(axis=0)
    w = np.linalg.eigvalsh(A)
    if w[0] < 1e-9 * w[-1]:
        return None
    p = np.linalg.solve(A, np.einsum("mij,mj->i", proj, p_GC))
    for _ in range(iterations):
        pc = np.einsum("mij,mj->mi", C_CG, p - p_GC)
        z = pc[:, 2]
        if np.any(z <= 1e-3):
            return None
        iz = 1.0 / z
        res = (xy - pc[:, :2] * iz[:, None]).reshape(-1)
        Jp = np.zeros((m, 2, 3))
        Jp[:, 0, 0] = iz
        Jp[:, 0, 2] = -pc[:, 0] * iz * iz
        Jp[:, 1, 1] = iz
        Jp[:, 1, 2] = -pc[:, 1] * iz * iz
        J = np.einsum("mij,mjk->mik", Jp, C_CG).reshape(-1, 3)
        N = J.T @ J
        step = np.linalg.solve(N, J.T @ res)
        p = p + step
        if np.linalg.norm(step) < 1e-10 * (1.0 + np.linalg.norm(p)):
            break
    else:
        if np.linalg.norm(step) > 1e-6 * (1.0 + np.linalg.norm(p)):
            return None
    if np.linalg.cond(N) > max_cond:
        return None
    pc = np.einsum("mij,mj->mi", C_CG, p - p_GC)
    if np.any(pc[:, 2] <= 0.1) or np.any(pc[:, 2] > 100.0):
        return None
    return p


# ----------------------------------------------------------------------------- world and tracks
def make_landmarks(rng, n: int, r_min: float = 7.0, r_max: float = 10.0, z_min: float = -1.0, z_max: float = 3.5):
    """``n`` landmarks (n, 3) uniform in a cylindrical shell around the origin [m]."""
    r = np.sqrt(rng.uniform(r_min**2, r_max**2, n))
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(z_min, z_max, n)], axis=1)


@dataclass
class Track:
    """One feature track: its landmark (index into the world) and its observations so far."""

    id: int
    landmark: int
    t_cam: list = field(default_factory=list)  # camera stamps of the frames that saw it
    uv: list = field(default_factory=list)  # noisy pixels (2,)
    slam: str | None = None  # name of its landmark variable once it is a SLAM landmark


@dataclass
class MsckfConfig:
    """Parameters of one simulated run (units: s, Hz, px, m, rad)."""

    duration: float = 60.0
    imu_rate: float = 200.0
    cam_rate: float = 10.0
    cam_phase: float = 2.1e-3
    time_offset: float = 3e-3  # true t_d [s], t_imu = t_cam + t_d
    n_landmarks: int = 3000
    world_radius: tuple = (4.5, 7.0)  # landmark shell radii [m]
    imu_noise_scale: float = 1.0  # every IMU noise density × this (truth and filter alike)
    period: float = 8.0  # figure-eight period [s] (shorter: faster rotation and acceleration)
    n_features: int = 50
    max_clones: int = 30
    sigma_px: float = 1.0
    p_drop: float = 0.02
    min_track: int = 3
    chi2_probability: float = 0.95
    update: str = "list"  # "list" | "compress"
    fej: str = "off"  # "off" | "on" | "oc"
    calibrate: bool = False
    time_offset_error: float = 10e-3  # initial t̂_d − t_d when calibrating [s]
    extrinsic_error_deg: float = 1.0  # initial attitude error of q̂_CI when calibrating [deg]
    extrinsic_error_m: float = 0.02  # initial error of ᴵp̂_C when calibrating [m]
    slam: int = 0
    burst: int = 4  # IMU samples per feed_imu call
    backend: str = "auto"


@dataclass
class RunResult:
    """Per-frame metrics of one run."""

    seed: int
    t: np.ndarray
    pos_err: np.ndarray  # (F, 3) truth − estimate [m]
    att_err: np.ndarray  # (F, 3) δθ [rad]
    nees_imu: np.ndarray  # (F,) 15 dof
    nees_pose: np.ndarray  # (F,) 6 dof
    nees_yaw: np.ndarray  # (F,) 1 dof: the global yaw error (about gravity)
    yaw: np.ndarray  # (F, 2) that yaw error [rad] and its σ [rad]
    cost_us: dict  # part -> (F,) µs, wall clock
    cost_cpu_us: dict  # part -> (F,) µs, process CPU time
    features: dict  # counters
    calib: dict = field(default_factory=dict)  # name -> (F, k) errors and sigmas
    seconds: float = 0.0

    @property
    def pos_rmse(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.pos_err**2, axis=1))))

    @property
    def att_rmse_deg(self) -> float:
        return float(np.degrees(np.sqrt(np.mean(np.sum(self.att_err**2, axis=1)))))


# ----------------------------------------------------------------------------- the state-variable API
def _variable_api():
    """The state-variable API of issue 16 (``eskf.variables`` and ``Filter.add_variable``), or None."""
    try:
        from eskf import variables
    except ImportError:
        return None
    if not hasattr(Filter, "add_variable"):
        return None
    return variables


def _require(cfg: MsckfConfig):
    """Raise :class:`NotAvailableError` for options this eskf cannot run."""
    need = []
    if cfg.calibrate:
        need.append("--calibrate")
    if cfg.slam:
        need.append("--slam")
    if need and _variable_api() is None:
        raise NotAvailableError(
            f"{' and '.join(need)} need(s) the state-variable API of issue 16 (eskf.variables, "
            "Filter.add_variable), which this eskf does not have"
        )
    if cfg.fej != "off":
        import inspect

        if "linearization" not in inspect.signature(Filter.__init__).parameters:
            raise NotAvailableError(
                f"--fej {cfg.fej} needs Filter(linearization=...) (issue 16: FEJ / OC-EKF), which this eskf does not have"
            )


class _Estimator:
    """What the MSCKF reads from the filter: clone poses (current, and where the Jacobians are
    evaluated), the extrinsics (fixed, or the ``"cam0"`` variable), the SLAM landmarks.

    Linearisation points: ``--fej off`` evaluates every Jacobian at the current estimates;
    ``--fej on`` evaluates the clone (and SLAM landmark) Jacobians at their first estimates (the
    value when cloned / initialised, OpenVINS' FEJ), the residual at the current estimates;
    ``--fej oc`` keeps the current estimates and projects each observation's pose Jacobian so that
    the yaw and translation directions of the clone's first ("null") estimate are unobservable
    (:func:`eskf.consistency.oc_measurement_jacobian`, msckf_vio). The extrinsics are always taken
    at their current estimate (rotating world and clones together leaves a pixel unchanged for any
    fixed extrinsics, so ``H N = 0`` holds there too; a first estimate 1° off would only slow their
    convergence).
    """

    def __init__(self, filt: Filter, cfg: MsckfConfig, q_CI, p_I_C, ext_name=None, td_name=None):
        self.filt = filt
        self.cfg = cfg
        self.q_CI = np.asarray(q_CI, dtype=float)  # fixed extrinsics (not calibrating)
        self.p_I_C = np.asarray(p_I_C, dtype=float)
        self.ext_name = ext_name
        self.td_name = td_name
        self.g_G = np.asarray(filt.propagator.frame.gravity_at(np.zeros(3)), dtype=float).reshape(3)

    def extrinsics(self):
        if self.ext_name is None:
            return self.q_CI, self.p_I_C
        v = self.filt.variable(self.ext_name)
        return v.q_CI, v.p_I_C

    def time_offset(self) -> float:
        if self.td_name is None:
            return self.filt.time_offset
        return float(self.filt.variable(self.td_name).t_d)

    def first_clones(self):
        """First estimates of the clones (their value when cloned), window order: ``Filter.clones_fej``."""
        return self.filt.clones_fej

    def jacobian_clones(self):
        """Clone poses at which the pose Jacobians are evaluated."""
        return self.first_clones() if self.cfg.fej == "on" else self.filt.clones

    def null_clones(self):
        """The clones' null estimates for OC (None unless ``--fej oc``)."""
        return self.first_clones() if self.cfg.fej == "oc" else None

    def landmark_lin(self, name: str):
        """Position of a SLAM landmark for its Jacobians (first estimate with FEJ or OC)."""
        v = self.filt.variable(name)
        return v.first_estimate.p_G if self.cfg.fej != "off" else v.p_G

    def ext_blocks(self, H_ext):
        return {} if self.ext_name is None else {self.ext_name: H_ext}

    def oc(self, H_pose, null_clone, p_f):
        """OC-projected ``(H_pose, H_f)`` of one observation (2, 6), (2, 3)."""
        from eskf.consistency import oc_measurement_jacobian

        return oc_measurement_jacobian(H_pose, null_clone.q, null_clone.p, p_f, self.g_G)


def make_filter(cfg: MsckfConfig, prop, x0, P0, seed: int):
    """The filter and the estimator view; with ``--calibrate`` the extrinsics and ``t_d`` start off by
    ``time_offset_error`` and a rotation of ``extrinsic_error_deg`` about a random axis plus a
    translation of ``extrinsic_error_m`` in a random direction (drawn from their own seeded stream,
    so that the rest of a run is the same with and without calibration), with prior σ equal to
    those errors per axis."""
    kw = {}
    if cfg.fej != "off":
        kw["linearization"] = {"on": "fej", "oc": "oc"}[cfg.fej]
    t_d0 = cfg.time_offset + (cfg.time_offset_error if cfg.calibrate else 0.0)
    filt = Filter(
        prop, x0, P0, max_clones=cfg.max_clones, window_policy="manual", time_offset=t_d0,
        chi2_probability=None, **kw,
    )
    if not cfg.calibrate:
        return filt, _Estimator(filt, cfg, Q_CI_TRUE, P_I_C_TRUE)
    from eskf.variables import Extrinsics, TimeOffset

    crng = np.random.default_rng([seed, 1])
    axis = crng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = crng.normal(size=3)
    direction /= np.linalg.norm(direction)
    q0 = quat_multiply(quat_exp(np.radians(cfg.extrinsic_error_deg) * axis), Q_CI_TRUE)
    p0 = P_I_C_TRUE + cfg.extrinsic_error_m * direction
    filt.add_variable("t_d", TimeOffset(t_d0), np.array([[cfg.time_offset_error**2]]))
    s_ext = np.array([np.radians(cfg.extrinsic_error_deg)] * 3 + [cfg.extrinsic_error_m] * 3)
    filt.add_variable("cam0", Extrinsics(q0, p0), np.diag(s_ext**2))
    return filt, _Estimator(filt, cfg, q0, p0, ext_name="cam0", td_name="t_d")


# ----------------------------------------------------------------------------- per-feature linearisation
def feature_jacobians(camera: PinholeCamera, est: _Estimator, ks, clones, clones_lin, null_clones, uv, p_f,
                      p_f_lin=None):
    """Stacked residual (2m,), ``H_x`` by block name and ``H_f`` (2m, 3) of one landmark's observations.

    ``ks`` are the clone indices of the observations ``uv`` (m, 2); the residual uses the current
    clones and ``p_f``, the Jacobians ``clones_lin`` and ``p_f_lin`` (default ``p_f``), projected
    for OC when ``null_clones`` is given.
    """
    q_CI, p_I_C = est.extrinsics()
    m = len(ks)
    q = np.array([clones[k].q for k in ks])
    p = np.array([clones[k].p for k in ks])
    uv_hat, H_pose, H_f, H_ext, _ = observation(camera, q, p, q_CI, p_I_C, p_f)
    p_f_lin = p_f if p_f_lin is None else p_f_lin
    if clones_lin is not clones or p_f_lin is not p_f:  # Jacobians at other linearisation points (FEJ)
        q = np.array([clones_lin[k].q for k in ks])
        p = np.array([clones_lin[k].p for k in ks])
        _, H_pose, H_f, H_ext, _ = observation(camera, q, p, q_CI, p_I_C, p_f_lin)
    if null_clones is not None:
        for j, k in enumerate(ks):
            H_pose[j], H_f[j] = est.oc(H_pose[j], null_clones[k], p_f_lin)
    r = (np.asarray(uv) - uv_hat).reshape(-1)
    H_x: dict[str, np.ndarray] = {}
    for j, k in enumerate(ks):
        blk = H_x.get(f"clone{k}")
        if blk is None:
            blk = H_x[f"clone{k}"] = np.zeros((2 * m, 6))
        blk[2 * j:2 * j + 2] = H_pose[j]
    H_x.update(est.ext_blocks(H_ext.reshape(2 * m, 6)))
    return r, H_x, H_f.reshape(2 * m, 3)


def linearize_feature(camera: PinholeCamera, est: _Estimator, index: dict, clones, clones_lin, track: Track,
                      sigma_px: float, null_clones=None):
    """Triangulate one track and linearise it: ``(p_f, r, H_x, H_f)``, or None when it cannot be
    triangulated.

    ``index`` maps a camera stamp to its clone index; ``clones`` are the current clone poses
    (triangulation, residual), ``clones_lin`` those the Jacobians are evaluated at.
    """
    q_CI, p_I_C = est.extrinsics()
    ks = [index[t] for t in track.t_cam]
    C_IG = quat_to_rot(np.array([clones[k].q for k in ks]))
    C_CG = np.einsum("ij,mjk->mik", quat_to_rot(q_CI), C_IG)
    p_GC = np.array([clones[k].p for k in ks]) + np.einsum("mji,j->mi", C_IG, p_I_C)
    uv = np.asarray(track.uv)
    p_f = triangulate(C_CG, p_GC, camera.normalized(uv))
    if p_f is None:
        return None
    return (p_f, *feature_jacobians(camera, est, ks, clones, clones_lin, null_clones, uv, p_f))


def msckf_measurement(lin, sigma_px: float, name: str):
    """The null-space-projected measurement of a linearised track (None if ``H_f`` is rank deficient)."""
    _, r, H_x, H_f = lin
    try:
        return feature_measurement(r, H_x, H_f, sigma_px, name=name)
    except MeasurementError:
        return None


def _init_slam(filt: Filter, camera, est: _Estimator, index, track: Track, cfg: MsckfConfig, name: str) -> bool:
    """Try to add ``track``'s landmark as a state variable from all its observations (OpenVINS'
    delayed initialisation: the rows orthogonal to ``H_f`` update the state after a χ² check)."""
    from eskf.variables import Landmark

    clones = filt.clones
    lin = linearize_feature(camera, est, index, clones, est.jacobian_clones(), track, cfg.sigma_px, est.null_clones())
    if lin is None:
        return False
    p_f, r, H_x, H_f = lin
    R = np.eye(r.shape[0]) * cfg.sigma_px**2
    ok = filt.add_variable_from_measurement(name, Landmark(p_f), H_x, H_f, r, R, method="delayed",
                                            chi2_probability=cfg.chi2_probability)
    if ok:
        track.slam = name
        track.t_cam, track.uv = [], []
    return bool(ok)


def _slam_measurement(camera, est: _Estimator, index, clones, clones_lin, null_clones, track: Track,
                      cfg: MsckfConfig) -> Measurement:
    """The 2-row measurement of a SLAM landmark seen in the newest frame (``H`` on the clone, the
    landmark variable and, when calibrating, the extrinsics)."""
    name = track.slam
    ks = [index[track.t_cam[-1]]]
    p_f = est.filt.variable(name).p_G
    r, H_x, H_f = feature_jacobians(camera, est, ks, clones, clones_lin, null_clones, track.uv[-1:], p_f,
                                    est.landmark_lin(name))
    H_x[name] = H_f
    return Measurement(r, H_x, np.eye(2) * cfg.sigma_px**2, name=name)


def stack_measurements(measurements) -> Measurement:
    """One measurement from several (rows concatenated, ``R`` block diagonal, ``H`` blocks by name)."""
    names: dict[str, int] = {}
    for meas in measurements:
        for k, b in meas.H.items():
            names.setdefault(k, b.shape[1])
    rows = [meas.residual.shape[0] for meas in measurements]
    M = sum(rows)
    H = {k: np.zeros((M, c)) for k, c in names.items()}
    R = np.zeros((M, M))
    r0 = 0
    for meas, m in zip(measurements, rows, strict=True):
        for k, b in meas.H.items():
            H[k][r0:r0 + m] = b
        R[r0:r0 + m, r0:r0 + m] = meas.R
        r0 += m
    return Measurement(np.concatenate([meas.residual for meas in measurements]), H, R, name="features")


# ----------------------------------------------------------------------------- one run
def _imu_cov(filt: Filter) -> np.ndarray:
    return np.block([[filt.cov(a, b) for b in IMU_BLOCKS] for a in IMU_BLOCKS])


def run_msckf(seed: int = 0, config: MsckfConfig | None = None) -> RunResult:
    """One simulated MSCKF run; see the module docstring.

    Small-matrix BLAS work is limited to one thread for the run (with OpenBLAS' threads a 60×3 QR
    cost ~8 ms instead of ~30 µs on the loaded 2-core machine).
    """
    from threadpoolctl import threadpool_limits

    cfg = config or MsckfConfig()
    _require(cfg)
    with threadpool_limits(1, user_api="blas"):
        return _run(seed, cfg)


def _run(seed: int, cfg: MsckfConfig) -> RunResult:
    t_wall = time.perf_counter()
    rng = np.random.default_rng(seed)
    frame = LocalFrame()
    traj = FigureEightTrajectory(period=cfg.period)
    camera = PinholeCamera()
    world = make_landmarks(rng, cfg.n_landmarks, *cfg.world_radius)
    bg0 = rng.normal(0.0, 2e-3, 3)
    ba0 = rng.normal(0.0, 5e-2, 3)
    noise = NOISE if cfg.imu_noise_scale == 1.0 else replace(NOISE, inflation=cfg.imu_noise_scale)
    rec = simulate_imu(traj, frame, cfg.imu_rate, cfg.duration, noise=noise, rng=rng, bg0=bg0, ba0=ba0)
    truth0 = rec.truth.state(0)
    x0 = truth0.boxplus(-rng.normal(0.0, SIGMA0))
    prop = Propagator(frame, noise, integrator="rk4", discretization="van_loan", phi="expm", backend=cfg.backend)
    filt, est = make_filter(cfg, prop, x0, np.diag(SIGMA0**2), seed)

    # Frames: true capture times on the IMU clock, their camera stamps, the true camera poses.
    t_last = rec.t[-1] - 4.0 / cfg.imu_rate - 0.05
    k_max = int(np.floor((t_last - cfg.cam_phase) * cfg.cam_rate))
    t_frames = np.arange(1, k_max + 1) / cfg.cam_rate + cfg.cam_phase
    t_cams = t_frames - cfg.time_offset
    kin = traj.kinematics(t_frames)
    C_CG_true = np.einsum("ij,njk->nik", quat_to_rot(Q_CI_TRUE), quat_to_rot(kin.q_IG))
    p_GC_true = kin.p + np.einsum("nji,j->ni", quat_to_rot(kin.q_IG), P_I_C_TRUE)

    parts = ("propagation", "linearization", "update", "marginalization", "rest")
    cost = {k: [] for k in parts}  # wall clock
    cost_cpu = {k: [] for k in parts}  # process CPU time (less sensitive to a loaded machine)
    feats = {"observations": 0, "tracks": 0, "processed": 0, "triangulation_failed": 0, "gated": 0, "accepted": 0,
             "nis": 0.0, "dof": 0, "slam_initialized": 0, "slam_updates": 0}
    out_t, pos_err, att_err, nees_imu, nees_pose, nees_yaw, yaw = [], [], [], [], [], [], []
    calib: dict[str, list] = {}
    tracks: list[Track] = []
    next_id = 0
    n_slam = 0
    i, n = 0, rec.t.shape[0]
    for f in range(t_frames.shape[0]):
        t_cam = float(t_cams[f])
        c0 = time.perf_counter()
        u0 = time.process_time()
        while not filt.can_clone_at(t_cam):
            filt.feed_imu(rec.t[i:i + cfg.burst], rec.omega_m[i:i + cfg.burst], rec.accel_m[i:i + cfg.burst])
            i += cfg.burst
            if i >= n + cfg.burst:
                raise RuntimeError("ran out of IMU samples")
        filt.propagate_and_clone(t_cam)
        c1 = time.perf_counter()
        u1 = time.process_time()

        # Simulated tracker: observe the tracked landmarks from the true camera pose, then top up.
        pc_all = (world - p_GC_true[f]) @ C_CG_true[f].T
        vis = camera.visible(pc_all)
        uv_all = camera.project(np.where(vis[:, None], pc_all, 1.0))[0]
        finished: list[Track] = []
        alive: list[Track] = []
        for tr in tracks:
            if vis[tr.landmark] and rng.random() >= cfg.p_drop:
                z = uv_all[tr.landmark] + rng.normal(0.0, cfg.sigma_px, 2)
                if tr.slam is not None:  # a SLAM landmark needs only the newest observation
                    tr.t_cam, tr.uv = [t_cam], [z]
                else:
                    tr.t_cam.append(t_cam)
                    tr.uv.append(z)
                alive.append(tr)
            else:
                finished.append(tr)
        taken = {tr.landmark for tr in alive}
        free = [j for j in np.flatnonzero(vis) if j not in taken]
        need = cfg.n_features - len(alive)
        if need > 0 and free:
            for j in rng.choice(free, size=min(need, len(free)), replace=False):
                alive.append(Track(next_id, int(j), [t_cam], [uv_all[j] + rng.normal(0.0, cfg.sigma_px, 2)]))
                next_id += 1
        tracks = alive
        feats["observations"] += len(alive)
        c2 = time.perf_counter()
        u2 = time.process_time()

        # SLAM landmarks whose track ended leave the state.
        for tr in finished:
            if tr.slam is not None:
                filt.marginalize_variable(tr.slam)
                n_slam -= 1
        # Features to process: lost tracks, and (window full) every track seen from the oldest clone
        # (with all its observations; the track then ends). With --slam, a track that spans the
        # whole window becomes a landmark variable instead (delayed initialisation, χ²-checked).
        index = {t: k for k, t in enumerate(filt.window_camera)}
        use = [tr for tr in finished if tr.slam is None and len(tr.t_cam) >= cfg.min_track]
        if filt.n_clones > cfg.max_clones:
            t_old = filt.window_camera[0]
            for tr in tracks:
                if tr.slam is None and tr.t_cam and tr.t_cam[0] == t_old:
                    if n_slam < cfg.slam and len(tr.t_cam) > cfg.max_clones and _init_slam(
                            filt, camera, est, index, tr, cfg, f"lm{tr.id}"):
                        n_slam += 1
                        feats["slam_initialized"] += 1
                        continue
                    if len(tr.t_cam) >= cfg.min_track:
                        use.append(Track(tr.id, tr.landmark, tr.t_cam, tr.uv))
                    tr.t_cam, tr.uv = [], []
        tracks = [tr for tr in tracks if tr.t_cam or tr.slam is not None]
        feats["tracks"] += len(use)
        clones = filt.clones
        clones_lin = est.jacobian_clones()
        null_clones = est.null_clones()
        meas = []
        for tr in tracks:  # SLAM landmarks seen in this frame: 2 rows each, no null space
            if tr.slam is not None and tr.t_cam and tr.t_cam[-1] == t_cam:
                meas.append(_slam_measurement(camera, est, index, clones, clones_lin, null_clones, tr, cfg))
                feats["slam_updates"] += 1
        for tr in use:
            lin = linearize_feature(camera, est, index, clones, clones_lin, tr, cfg.sigma_px, null_clones)
            mz = None if lin is None else msckf_measurement(lin, cfg.sigma_px, f"feature{tr.id}")
            if mz is None:
                feats["triangulation_failed"] += 1
            else:
                meas.append(mz)
        feats["processed"] += len(meas) - sum(1 for mz in meas if mz.name.startswith("lm"))
        stacked = None
        if meas and cfg.update == "compress":
            ok = []
            for mz in meas:
                passed, nis, _ = chi2_gate(filt, mz, cfg.chi2_probability)
                feats["nis"] += nis
                feats["dof"] += mz.residual.shape[0]
                if passed:
                    ok.append(mz)
            feats["gated"] += len(meas) - len(ok)
            feats["accepted"] += len(ok)
            if ok:
                stacked = compress(stack_measurements(ok))
        c3 = time.perf_counter()
        u3 = time.process_time()
        if meas:
            if cfg.update == "compress":
                if stacked is not None:
                    filt.update(stacked, chi2_probability=None)
            else:
                res = filt.update(meas, chi2_probability=cfg.chi2_probability)
                feats["gated"] += res.gated
                feats["accepted"] += res.accepted
                for x in res.results:
                    feats["nis"] += x.nis
                    feats["dof"] += x.dof
        c4 = time.perf_counter()
        u4 = time.process_time()
        filt.trim_window()
        c5 = time.perf_counter()
        u5 = time.process_time()

        # Metrics against the closed-form truth at the filter time.
        t_f = filt.t
        k1 = traj.kinematics(np.array([t_f]))
        truth = NominalState(
            q=k1.q_IG[0], v=k1.v[0], p=k1.p[0], t=t_f,
            bg=[np.interp(t_f, rec.t, rec.truth.bg[:, a]) for a in range(3)],
            ba=[np.interp(t_f, rec.t, rec.truth.ba[:, a]) for a in range(3)],
        )
        e = truth.boxminus(filt.state)
        P_imu = _imu_cov(filt)
        out_t.append(t_f)
        pos_err.append(e[12:15])
        att_err.append(e[0:3])
        nees_imu.append(float(e @ np.linalg.solve(P_imu, e)))
        idx = np.r_[0:3, 12:15]
        nees_pose.append(float(e[idx] @ np.linalg.solve(P_imu[np.ix_(idx, idx)], e[idx])))
        # yaw about gravity, the unobservable rotation: δθ_G = Ĉᵀ δθ, its z component, σ² = uᵀ P_θθ u
        u = filt.state.C_IG[:, 2]  # Ĉ ẑ
        yaw.append((float(u @ e[0:3]), float(np.sqrt(u @ P_imu[0:3, 0:3] @ u))))
        nees_yaw.append((yaw[-1][0] / yaw[-1][1]) ** 2)
        if cfg.calibrate:  # estimate − truth for t_d; truth ⊟ estimate for the extrinsics; σ beside
            calib.setdefault("t_d", []).append([est.time_offset() - cfg.time_offset, float(filt.sigma("t_d")[0])])
            q_e, p_e = est.extrinsics()
            calib.setdefault("extrinsics", []).append(
                np.concatenate([extrinsic_error(Q_CI_TRUE, P_I_C_TRUE, q_e, p_e), filt.sigma("cam0")]))
        c6 = time.perf_counter()
        u6 = time.process_time()
        for k, dt in zip(parts, (c1 - c0, c3 - c2, c4 - c3, c5 - c4, (c2 - c1) + (c6 - c5)), strict=True):
            cost[k].append(1e6 * dt)
        for k, dt in zip(parts, (u1 - u0, u3 - u2, u4 - u3, u5 - u4, (u2 - u1) + (u6 - u5)), strict=True):
            cost_cpu[k].append(1e6 * dt)
    return RunResult(
        seed=seed,
        t=np.array(out_t),
        pos_err=np.array(pos_err),
        att_err=np.array(att_err),
        nees_imu=np.array(nees_imu),
        nees_pose=np.array(nees_pose),
        nees_yaw=np.array(nees_yaw),
        yaw=np.array(yaw),
        cost_us={k: np.array(v) for k, v in cost.items()},
        cost_cpu_us={k: np.array(v) for k, v in cost_cpu.items()},
        features=feats | {"filter": asdict(filt.counters)},
        calib={k: np.array(v) for k, v in calib.items()},
        seconds=time.perf_counter() - t_wall,
    )


# ----------------------------------------------------------------------------- summary and CLI
def _nees_summary(arr: np.ndarray, dof: int, t: np.ndarray) -> dict:
    R = arr.shape[0]
    lo, hi = average_nees_band(dof, R, 0.99)
    per_t = arr.mean(axis=0)
    late = t >= t[-1] - 10.0
    bins = np.minimum((t // 10.0).astype(int), max(int(t[-1] // 10.0) - 1, 0))  # last bin takes the tail
    return {
        "average": float(arr.mean()),
        "band": [lo, hi],
        "by_10s": [float(arr[:, bins == b].mean()) for b in np.unique(bins)],
        "fraction_inside": float(np.mean((per_t >= lo) & (per_t <= hi))),
        "last_10s": float(arr[:, late].mean()),
    }


def summarize(runs: list[RunResult], cfg: MsckfConfig) -> dict:
    """The JSON object of the CLI (see the module docstring)."""
    R = len(runs)
    F = min(r.nees_pose.shape[0] for r in runs)
    t = runs[0].t[:F]
    pose = _nees_summary(np.stack([r.nees_pose[:F] for r in runs]), 6, t)
    imu = _nees_summary(np.stack([r.nees_imu[:F] for r in runs]), 15, t)
    yaw = _nees_summary(np.stack([r.nees_yaw[:F] for r in runs]), 1, t)
    out: dict = {
        "runs": R,
        "seeds": [r.seed for r in runs],
        "duration": cfg.duration,
        "fej": cfg.fej,
        "calibrate": cfg.calibrate,
        "slam": cfg.slam,
        "update": cfg.update,
        "features": cfg.n_features,
        "max_clones": cfg.max_clones,
        "cam_rate": cfg.cam_rate,
        "landmarks": cfg.n_landmarks,
        "world_radius": list(cfg.world_radius),
        "period": cfg.period,
        "imu_noise_scale": cfg.imu_noise_scale,
        "pixel_noise": cfg.sigma_px,
        "frames_per_run": F,
        "pos_rmse": float(np.sqrt(np.mean([np.mean(np.sum(r.pos_err**2, axis=1)) for r in runs]))),
        "att_rmse_deg": float(np.degrees(np.sqrt(np.mean([np.mean(np.sum(r.att_err**2, axis=1)) for r in runs])))),
        "pos_err_final": float(np.sqrt(np.mean([np.sum(r.pos_err[-1] ** 2) for r in runs]))),
        "pose_anees": pose["average"],
        "pose_anees_band": pose["band"],
        "pose_anees_fraction_inside": pose["fraction_inside"],
        "pose_anees_last_10s": pose["last_10s"],
        "pose_anees_by_10s": pose["by_10s"],
        "imu_anees": imu["average"],
        "imu_anees_band": imu["band"],
        "imu_anees_fraction_inside": imu["fraction_inside"],
        "imu_anees_last_10s": imu["last_10s"],
        "imu_anees_by_10s": imu["by_10s"],
        "yaw_anees": yaw["average"],
        "yaw_anees_band": yaw["band"],
        "yaw_anees_fraction_inside": yaw["fraction_inside"],
        "yaw_anees_last_10s": yaw["last_10s"],
        "yaw_anees_by_10s": yaw["by_10s"],
    }
    fsum: dict = {}
    for r in runs:
        for k, v in r.features.items():
            if k != "filter":
                fsum[k] = fsum.get(k, 0) + v
    out["feature_counts"] = fsum
    out["cost_us"] = {
        k: float(np.median(np.concatenate([r.cost_us[k] for r in runs]))) for k in runs[0].cost_us
    }
    out["cost_us"]["total"] = float(np.median(np.concatenate([sum(r.cost_us.values()) for r in runs])))
    out["cost_us_mean"] = {k: float(np.mean(np.concatenate([r.cost_us[k] for r in runs]))) for k in runs[0].cost_us}
    out["cost_cpu_us"] = {
        k: float(np.median(np.concatenate([r.cost_cpu_us[k] for r in runs]))) for k in runs[0].cost_cpu_us
    }
    out["cost_cpu_us"]["total"] = float(np.median(np.concatenate([sum(r.cost_cpu_us.values()) for r in runs])))
    if cfg.calibrate:
        out.update(_calib_summary(runs))
    out["per_run"] = [
        {"seed": r.seed, "pos_rmse": r.pos_rmse, "att_rmse_deg": r.att_rmse_deg,
         "pose_anees": float(r.nees_pose.mean()), "imu_anees": float(r.nees_imu.mean()),
         "yaw_anees": float(r.nees_yaw.mean()), "seconds": r.seconds}
        | {k: v[-1].tolist() for k, v in r.calib.items()}
        for r in runs
    ]
    out["seconds"] = float(sum(r.seconds for r in runs))
    return out


def _converged_at(t, err, tol) -> float:
    """First time after which ``|err| < tol`` for the rest of the run (inf if never)."""
    bad = np.flatnonzero(np.abs(err) >= tol)
    if bad.size == 0:
        return float(t[0])
    return float(t[bad[-1] + 1]) if bad[-1] + 1 < t.shape[0] else math.inf


def _calib_summary(runs: list[RunResult]) -> dict:
    """Final calibration errors (RMS over runs) with their σ, the 3σ check and convergence times."""
    td = np.stack([r.calib["t_d"][-1] for r in runs])  # (R, 2): error, σ
    ex = np.stack([r.calib["extrinsics"][-1] for r in runs])  # (R, 12): δθ, δp, σθ, σp
    rot_deg = np.degrees(np.linalg.norm(ex[:, 0:3], axis=1))
    rot_sig_deg = np.degrees(np.sqrt(np.sum(ex[:, 6:9] ** 2, axis=1)))  # σ of the norm (RMS sense)
    tr_m = np.linalg.norm(ex[:, 3:6], axis=1)
    tr_sig_m = np.sqrt(np.sum(ex[:, 9:12] ** 2, axis=1))
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731
    return {
        "time_offset_error": rms(td[:, 0]),
        "time_offset_sigma": rms(td[:, 1]),
        "time_offset_error_max": float(np.max(np.abs(td[:, 0]))),
        "time_offset_within_3sigma": bool(np.all(np.abs(td[:, 0]) <= 3.0 * td[:, 1])),
        "time_offset_converged_s": max(_converged_at(r.t, r.calib["t_d"][:, 0], 0.5e-3) for r in runs),
        "extrinsic_error_deg": rms(rot_deg),
        "extrinsic_sigma_deg": rms(rot_sig_deg),
        "extrinsic_error_deg_max": float(rot_deg.max()),
        "extrinsic_error_m": rms(tr_m),
        "extrinsic_sigma_m": rms(tr_sig_m),
        "extrinsic_error_m_max": float(tr_m.max()),
        "extrinsic_within_3sigma": bool(np.all(np.abs(ex[:, 0:6]) <= 3.0 * ex[:, 6:12])),
        "extrinsic_rotation_converged_s": max(
            _converged_at(r.t, np.degrees(np.linalg.norm(r.calib["extrinsics"][:, 0:3], axis=1)), 0.2) for r in runs),
        "extrinsic_translation_converged_s": max(
            _converged_at(r.t, np.linalg.norm(r.calib["extrinsics"][:, 3:6], axis=1), 3e-3) for r in runs),
    }


def _format(s: dict) -> str:
    lines = [
        f"{s['runs']} runs x {s['frames_per_run']} frames ({s['duration']:g} s, {s['cam_rate']:g} Hz), "
        f"seeds {s['seeds']}, fej {s['fej']}, calibrate {s['calibrate']}, slam {s['slam']}, "
        f"{s['features']} features, {s['max_clones']} clones",
        f"position RMSE {s['pos_rmse']:.4f} m (final {s['pos_err_final']:.4f} m), attitude RMSE {s['att_rmse_deg']:.4f} deg",
    ]
    for key, dof in (("pose", 6), ("imu", 15), ("yaw", 1)):
        lo, hi = s[f"{key}_anees_band"]
        a = s[f"{key}_anees"]
        lines.append(
            f"{key:4s} ANEES {a:7.3f} (dof {dof}), 99% band of the {s['runs']}-run mean [{lo:.2f}, {hi:.2f}] "
            f"{'inside' if lo <= a <= hi else 'OUTSIDE'}; {100 * s[f'{key}_anees_fraction_inside']:.1f}% of frames "
            f"inside; last 10 s {s[f'{key}_anees_last_10s']:.3f}"
        )
    c = s["feature_counts"]
    lines.append(f"features: {c['processed']} processed, {c['accepted']} accepted, {c['gated']} gated, "
                 f"{c['triangulation_failed']} not triangulated")
    for k in ("time_offset_error", "extrinsic_error_deg", "extrinsic_error_m"):
        if k in s:
            lines.append(f"{k} {s[k]:.4g} (sigma {s[k.replace('error', 'sigma')]:.4g})")
    lines.append("per-frame cost [us, median, wall]: " + ", ".join(f"{k} {v:.0f}" for k, v in s["cost_us"].items()))
    lines.append("per-frame cost [us, median, CPU]:  " + ", ".join(f"{k} {v:.0f}" for k, v in s["cost_cpu_us"].items()))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Feature-based MSCKF on simulated data (figure-eight, 200 Hz IMU, pinhole camera, "
        "landmark field) with eskf.filter.Filter; prints RMSE, pose/IMU ANEES with 99% bands, cost split.",
    )
    ap.add_argument("--runs", type=int, default=3, help="Monte-Carlo runs (default 3)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first run; run i uses seed + i (default 0)")
    ap.add_argument("--fej", choices=("on", "off", "oc"), default="off",
                    help="linearisation: first estimates (on), observability-constrained (oc), or standard (off)")
    ap.add_argument("--calibrate", action="store_true", help="estimate t_d and the extrinsics online")
    ap.add_argument("--slam", type=int, default=0, metavar="N", help="keep up to N landmarks in the state")
    ap.add_argument("--features", type=int, default=MsckfConfig.n_features, help="tracks at a time (default 50)")
    ap.add_argument("--clones", type=int, default=MsckfConfig.max_clones, help="window size (default 30)")
    ap.add_argument("--cam-rate", type=float, default=MsckfConfig.cam_rate, help="camera rate [Hz] (default 10)")
    ap.add_argument("--landmarks", type=int, default=MsckfConfig.n_landmarks, help="landmarks in the world (default 3000)")
    ap.add_argument("--period", type=float, default=MsckfConfig.period,
                    help="figure-eight period [s] (default 8)")
    ap.add_argument("--world-radius", type=float, nargs=2, default=MsckfConfig.world_radius, metavar=("MIN", "MAX"),
                    help="radii of the landmark shell around the figure eight [m] (default 4.5 7)")
    ap.add_argument("--imu-noise-scale", type=float, default=1.0,
                    help="multiply every IMU noise density (simulation and filter) by this (default 1: ADIS16448)")
    ap.add_argument("--pixel-noise", type=float, default=MsckfConfig.sigma_px, help="pixel noise sigma [px] (default 1)")
    ap.add_argument("--update", choices=("list", "compress"), default="list",
                    help="list: Filter.update gates and stacks; compress: chi2_gate + QR compression")
    ap.add_argument("--backend", default="auto", choices=("auto", "numba", "reference"), help="propagator backend")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    for name, v, lo in (("--runs", args.runs, 1), ("--features", args.features, 1), ("--clones", args.clones, 3),
                        ("--slam", args.slam, 0), ("--landmarks", args.landmarks, 10)):
        if v < lo:
            ap.error(f"{name} must be >= {lo}, got {v}")
    if not (math.isfinite(args.duration) and args.duration >= 2.0):
        ap.error(f"--duration must be a finite number >= 2 s, got {args.duration}")
    r0, r1 = args.world_radius
    if not (math.isfinite(r0) and math.isfinite(r1) and 4.5 <= r0 < r1):
        ap.error(f"--world-radius needs 4.5 <= MIN < MAX (the figure eight spans 4 m from the centre), got {r0} {r1}")
    if not (math.isfinite(args.period) and 4.0 <= args.period <= 120.0):
        ap.error(f"--period must be in [4, 120] s, got {args.period}")
    if not (math.isfinite(args.imu_noise_scale) and 0.0 < args.imu_noise_scale <= 1000.0):
        ap.error(f"--imu-noise-scale must be in (0, 1000], got {args.imu_noise_scale}")
    if not (math.isfinite(args.pixel_noise) and args.pixel_noise > 0.0):
        ap.error(f"--pixel-noise must be a positive number of pixels, got {args.pixel_noise}")
    if not (math.isfinite(args.cam_rate) and 1.0 <= args.cam_rate <= 50.0):
        ap.error(f"--cam-rate must be in [1, 50] Hz, got {args.cam_rate}")
    cfg = MsckfConfig(duration=args.duration, fej=args.fej, calibrate=args.calibrate, slam=args.slam,
                      n_features=args.features, max_clones=args.clones, cam_rate=args.cam_rate,
                      update=args.update, backend=args.backend, n_landmarks=args.landmarks,
                      sigma_px=args.pixel_noise, world_radius=(r0, r1), period=args.period,
                      imu_noise_scale=args.imu_noise_scale)
    try:
        _require(cfg)
    except NotAvailableError as exc:
        print(f"msckf_sim.py: error: {exc}", file=sys.stderr)
        return 2
    runs = []
    for r in range(args.runs):
        runs.append(run_msckf(args.seed + r, cfg))
        if not args.json:
            x = runs[-1]
            print(f"run {r} (seed {x.seed}): pos RMSE {x.pos_rmse:.4f} m, att RMSE {x.att_rmse_deg:.4f} deg, "
                  f"pose ANEES {x.nees_pose.mean():.2f}, IMU ANEES {x.nees_imu.mean():.2f}, {x.seconds:.1f} s")
    s = summarize(runs, cfg)
    if args.json:
        print(json.dumps(s))
    else:
        print()
        print(_format(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
