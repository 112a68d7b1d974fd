r"""Simulator: analytic trajectories and the exact IMU samples they produce, for every frame model.

Trajectories are defined in a navigation frame N by closed-form position, velocity, acceleration,
attitude and body rate. For :class:`~eskf.frames.LocalFrame` and
:class:`~eskf.frames.InertialFrame`, N is the frame {G} itself; :class:`EcefTrajectory` places a
trajectory given in a local East-North-Up frame at a WGS-84 latitude, longitude and height in ECEF.

:func:`simulate_imu` evaluates the measurement model of :mod:`eskf.frames` at the sample times
(point samples, as a real IMU gives them):

``ω_m = ω + C(q) ω_G + b_g (+ n_g)``,
``a_m = C(q)(a_G − g(p_G) + 2⌊ω_G×⌋ v_G + ⌊ω_G×⌋² p_G) + b_a (+ n_a)``,

with optional white noise of standard deviation σ/√Δt and bias random walks of step σ_b·√Δt from
an :class:`~eskf.noise.ImuNoise` (conventions.md §5). It is the oracle of the tests, of the bundled
sample recording and of the notebooks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .earth import R_ecef_enu, geodetic_to_ecef
from .quaternion import quat_canonical, quat_exp, quat_multiply, quat_to_rot, rot_to_quat
from .state import NominalState

__all__ = [
    "Kinematics",
    "Trajectory",
    "StaticTrajectory",
    "ConstantRotationTrajectory",
    "SinusoidalTrajectory",
    "CircleTrajectory",
    "FigureEightTrajectory",
    "EcefTrajectory",
    "TruthTrajectory",
    "ImuRecording",
    "simulate_imu",
]


@dataclass(frozen=True, slots=True)
class Kinematics:
    """Exact motion at times ``t`` (N,): attitude ``q_IG`` (N, 4), ``p``, ``v``, ``a`` (N, 3) in the
    navigation frame [m, m/s, m/s²], and the body rate ``omega_I`` (N, 3) of {I} relative to it,
    expressed in {I} [rad/s]."""

    t: np.ndarray
    q_IG: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    omega_I: np.ndarray


class Trajectory:
    """Base class: subclasses implement :meth:`kinematics`."""

    def kinematics(self, t) -> Kinematics:  # pragma: no cover - interface
        raise NotImplementedError

    def state_at(self, t: float, bg=(0.0, 0.0, 0.0), ba=(0.0, 0.0, 0.0)) -> NominalState:
        """The true nominal state at time ``t`` [s] (biases as given)."""
        k = self.kinematics(np.array([float(t)]))
        return NominalState(q=k.q_IG[0], bg=bg, v=k.v[0], ba=ba, p=k.p[0], t=float(t))


class StaticTrajectory(Trajectory):
    """A body at rest: constant attitude ``q_IG`` and position ``p`` [m]."""

    def __init__(self, q_IG=(0.0, 0.0, 0.0, 1.0), p=(0.0, 0.0, 0.0)):
        self.q_IG = quat_canonical(np.asarray(q_IG, dtype=float) / np.linalg.norm(q_IG))
        self.p = np.asarray(p, dtype=float).reshape(3)

    def kinematics(self, t) -> Kinematics:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = t.shape[0]
        z = np.zeros((n, 3))
        return Kinematics(t, np.tile(self.q_IG, (n, 1)), np.tile(self.p, (n, 1)), z, z.copy(), z.copy())


class ConstantRotationTrajectory(Trajectory):
    """Rotation at a constant body rate ``omega_I`` [rad/s] about a fixed point ``p``.

    JPL kinematics with constant ω: ``q(t) = exp_q(ω t) ⊗ q0`` (conventions.md §3).
    """

    def __init__(self, omega_I=(0.1, -0.2, 0.3), q0=(0.0, 0.0, 0.0, 1.0), p=(0.0, 0.0, 0.0)):
        self.omega_I = np.asarray(omega_I, dtype=float).reshape(3)
        self.q0 = np.asarray(q0, dtype=float) / np.linalg.norm(q0)
        self.p = np.asarray(p, dtype=float).reshape(3)

    def kinematics(self, t) -> Kinematics:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = t.shape[0]
        q = quat_canonical(quat_multiply(quat_exp(t[:, None] * self.omega_I), self.q0))
        z = np.zeros((n, 3))
        return Kinematics(t, q, np.tile(self.p, (n, 1)), z, z.copy(), np.tile(self.omega_I, (n, 1)))


def _channel(spec, t):
    """Value, first and second derivative of ``c + r t + Σ A sin(f t + φ)``."""
    c, r, terms = spec
    x = c + r * t
    dx = np.full_like(t, r)
    ddx = np.zeros_like(t)
    for amp, freq, phase in terms:
        arg = freq * t + phase
        x = x + amp * np.sin(arg)
        dx = dx + amp * freq * np.cos(arg)
        ddx = ddx - amp * freq * freq * np.sin(arg)
    return x, dx, ddx


class SinusoidalTrajectory(Trajectory):
    """Position and ZYX Euler angles, each ``c + r t + Σ A sin(f t + φ)``, with exact derivatives.

    Attitude: body-to-navigation rotation ``R_NI = Rz(yaw) Ry(pitch) Rx(roll)``; the body rate is
    ``ω_I = [roll' − yaw' sin(pitch), pitch' cos(roll) + yaw' cos(pitch) sin(roll),
    −pitch' sin(roll) + yaw' cos(pitch) cos(roll)]``.

    Parameters
    ----------
    x, y, z, yaw, pitch, roll : tuple
        ``(offset, rate, ((amplitude, angular_frequency, phase), ...))`` in m or rad, per second.
    """

    def __init__(self, x, y, z, yaw, pitch, roll):
        self.channels = (x, y, z, yaw, pitch, roll)

    def kinematics(self, t) -> Kinematics:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        vals = [_channel(spec, t) for spec in self.channels]
        p = np.stack([vals[i][0] for i in range(3)], axis=-1)
        v = np.stack([vals[i][1] for i in range(3)], axis=-1)
        a = np.stack([vals[i][2] for i in range(3)], axis=-1)
        (yaw, dyaw, _), (pitch, dpitch, _), (roll, droll, _) = vals[3], vals[4], vals[5]
        cy, sy = np.cos(yaw), np.sin(yaw)
        cp, sp = np.cos(pitch), np.sin(pitch)
        cr, sr = np.cos(roll), np.sin(roll)
        R = np.empty((t.shape[0], 3, 3))
        R[:, 0, 0] = cy * cp
        R[:, 0, 1] = cy * sp * sr - sy * cr
        R[:, 0, 2] = cy * sp * cr + sy * sr
        R[:, 1, 0] = sy * cp
        R[:, 1, 1] = sy * sp * sr + cy * cr
        R[:, 1, 2] = sy * sp * cr - cy * sr
        R[:, 2, 0] = -sp
        R[:, 2, 1] = cp * sr
        R[:, 2, 2] = cp * cr
        omega = np.stack(
            [droll - dyaw * sp, dpitch * cr + dyaw * cp * sr, -dpitch * sr + dyaw * cp * cr], axis=-1
        )
        q = rot_to_quat(np.swapaxes(R, 1, 2))  # C(q_IG) = R_NIᵀ
        return Kinematics(t, q, p, v, a, omega)


class CircleTrajectory(SinusoidalTrajectory):
    """Horizontal circle of ``radius`` [m] in ``period`` [s] at ``height`` [m], heading along the path."""

    def __init__(self, radius: float = 5.0, period: float = 10.0, height: float = 0.0):
        w = 2.0 * np.pi / period
        super().__init__(
            x=(0.0, 0.0, ((radius, w, np.pi / 2),)),
            y=(0.0, 0.0, ((radius, w, 0.0),)),
            z=(height, 0.0, ()),
            yaw=(np.pi, w, ()),
            pitch=(0.0, 0.0, ()),
            roll=(0.0, 0.0, ()),
        )
        self.radius, self.period, self.height = radius, period, height


class FigureEightTrajectory(SinusoidalTrajectory):
    """A 3D figure-eight (lemniscate of Gerono) with varying yaw, pitch and roll.

    ``x = A sin(wt)``, ``y = (B/2) sin(2wt)``, ``z = h + C sin(wt)``; yaw oscillates by
    ``yaw_amp`` about a slow linear turn, roll and pitch by ``roll_amp``/``pitch_amp`` at other
    frequencies (all in rad), so every body-rate axis is excited.
    """

    def __init__(
        self,
        size_x: float = 4.0,
        size_y: float = 3.0,
        size_z: float = 0.5,
        period: float = 15.0,
        height: float = 1.0,
        yaw_amp: float = 0.8,
        pitch_amp: float = 0.25,
        roll_amp: float = 0.35,
    ):
        w = 2.0 * np.pi / period
        super().__init__(
            x=(0.0, 0.0, ((size_x, w, 0.0),)),
            y=(0.0, 0.0, ((size_y / 2.0, 2.0 * w, 0.0),)),
            z=(height, 0.0, ((size_z, w, 0.3),)),
            yaw=(0.2, 0.05, ((yaw_amp, w, 0.0),)),
            pitch=(0.0, 0.0, ((pitch_amp, 3.0 * w, 0.5),)),
            roll=(0.0, 0.0, ((roll_amp, 2.0 * w, 1.0), (0.1, 5.0 * w, 0.0))),
        )
        self.period = period


class EcefTrajectory(Trajectory):
    """A trajectory given in a local East-North-Up frame, placed in ECEF at a geodetic origin.

    ``p_E = p0 + R_EN p_N``, ``v_E = R_EN v_N``, ``a_E = R_EN a_N``, ``C_IE = C_IN R_ENᵀ``; the body
    rate relative to ECEF is that of the local trajectory (R_EN is constant).

    Parameters
    ----------
    local : Trajectory
        Motion in ENU [m] relative to the origin.
    lat_deg, lon_deg : float
        Origin latitude and longitude [deg].
    height : float
        Origin ellipsoidal height [m].
    """

    def __init__(self, local: Trajectory, lat_deg: float = 47.0, lon_deg: float = 8.0, height: float = 400.0):
        self.local = local
        self.lat_rad = np.deg2rad(lat_deg)
        self.lon_rad = np.deg2rad(lon_deg)
        self.origin = geodetic_to_ecef(self.lat_rad, self.lon_rad, height)
        self.R_EN = R_ecef_enu(self.lat_rad, self.lon_rad)
        self.q_NE = rot_to_quat(self.R_EN.T)  # JPL q mapping E vectors into N: C = R_ENᵀ

    def kinematics(self, t) -> Kinematics:
        k = self.local.kinematics(t)
        q = quat_canonical(quat_multiply(k.q_IG, self.q_NE))  # q_IE = q_IN ⊗ q_NE
        R = self.R_EN
        return Kinematics(k.t, q, self.origin + k.p @ R.T, k.v @ R.T, k.a @ R.T, k.omega_I)


@dataclass(frozen=True)
class TruthTrajectory:
    """True states at the sample times: ``q`` (N, 4) JPL ``q_IG``; ``p``, ``v``, ``bg``, ``ba`` (N, 3)."""

    t: np.ndarray
    q: np.ndarray
    p: np.ndarray
    v: np.ndarray
    bg: np.ndarray
    ba: np.ndarray

    def state(self, i: int) -> NominalState:
        """True state at sample ``i``."""
        return NominalState(q=self.q[i], bg=self.bg[i], v=self.v[i], ba=self.ba[i], p=self.p[i], t=self.t[i])


@dataclass(frozen=True)
class ImuRecording:
    """Simulated IMU samples and the truth they come from.

    Attributes
    ----------
    t : ndarray (N,)
        Sample times [s].
    omega_m : ndarray (N, 3)
        Measured rate [rad/s].
    accel_m : ndarray (N, 3)
        Measured specific force [m/s²].
    truth : TruthTrajectory
    """

    t: np.ndarray
    omega_m: np.ndarray
    accel_m: np.ndarray
    truth: TruthTrajectory

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))


def simulate_imu(
    trajectory: Trajectory,
    frame,
    rate_hz: float = 200.0,
    duration: float = 10.0,
    noise=None,
    rng=None,
    bg0=None,
    ba0=None,
    t0: float = 0.0,
) -> ImuRecording:
    """Exact (optionally noisy) IMU point samples of ``trajectory`` under ``frame``'s model.

    Parameters
    ----------
    trajectory : Trajectory
        Motion in the frame {G} of ``frame`` (use :class:`EcefTrajectory` for ECEF).
    frame : eskf.frames.FrameModel
        Provides ``omega_G`` and ``gravity_at``.
    rate_hz : float
        Sample rate [Hz].
    duration : float
        Span [s]; ``round(duration * rate_hz) + 1`` samples from ``t0``.
    noise : ImuNoise, optional
        Adds white noise ``σ/√Δt`` and bias random walks ``σ_b √Δt`` per sample.
    rng : numpy.random.Generator or int, optional
        Random source (seeded for reproducibility).
    bg0, ba0 : array_like (3,), optional
        Initial biases [rad/s], [m/s²] (default zero).
    t0 : float
        First sample time [s].
    """
    n = int(round(duration * rate_hz)) + 1
    dt = 1.0 / rate_hz
    t = t0 + np.arange(n) * dt
    k = trajectory.kinematics(t)
    C = quat_to_rot(k.q_IG)
    wG = np.asarray(frame.omega_G, dtype=float)
    g = frame.gravity_at(k.p)
    f_G = k.a - g
    if np.any(wG != 0.0):
        f_G = f_G + 2.0 * np.cross(wG, k.v) + np.cross(wG, np.cross(wG, k.p))
    omega = k.omega_I + C @ wG
    accel = np.einsum("nij,nj->ni", C, f_G)
    bg = np.zeros((n, 3)) + (0.0 if bg0 is None else np.asarray(bg0, dtype=float))
    ba = np.zeros((n, 3)) + (0.0 if ba0 is None else np.asarray(ba0, dtype=float))
    if noise is not None:
        rng = np.random.default_rng(rng)
        sg, sbg, sa, sba = noise.discrete_sigmas(dt)
        steps_g = rng.standard_normal((n, 3)) * sbg
        steps_a = rng.standard_normal((n, 3)) * sba
        steps_g[0] = 0.0
        steps_a[0] = 0.0
        bg = bg + np.cumsum(steps_g, axis=0)
        ba = ba + np.cumsum(steps_a, axis=0)
        omega = omega + rng.standard_normal((n, 3)) * sg
        accel = accel + rng.standard_normal((n, 3)) * sa
    truth = TruthTrajectory(t=t, q=k.q_IG, p=k.p, v=k.v, bg=bg, ba=ba)
    return ImuRecording(t=t, omega_m=omega + bg, accel_m=accel + ba, truth=truth)
