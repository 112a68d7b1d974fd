r"""Static segments of an IMU recording: motion check, levelling and bias estimates.

At rest the IMU measures (conventions.md §3, JPL ``C = C(q_IG)`` maps {G} vectors into {I})

.. math::

    \bar\omega_m = C\,\omega_G + b_g, \qquad
    \bar a_m = C\,f_G + b_a, \qquad f_G = -g_G(p) + \omega_G \times (\omega_G \times p)

(mean over the segment; ``f_G`` the specific force of a body at rest: gravity reversed, plus the
centrifugal term in an Earth-fixed frame; ``ω_G`` the frame's rotation rate, zero in the local
frame). The accelerometer therefore reads ``-C g_G`` (≈ +9.81 m/s² "up" seen from the IMU), and
``b_a`` and the tilt of ``C`` enter the mean specific force together: from the segment alone only
one of them can be had. Two uses follow:

* :func:`align_static` (``--init-static``): the attitude is unknown, the accelerometer bias is
  taken as given (the configuration's); roll and pitch make ``C f_G`` parallel to ``ā_m - b_a``,
  yaw is 0 (unobservable), ``b_g = ω̄_m - C ω_G``.
* :func:`estimate_biases` (``--biases-from-static`` with ``--init``): the attitude over the
  segment is known from the pose file, so ``b_a = ā_m - C f_G`` and ``b_g = ω̄_m - C ω_G``. An
  attitude error ``δθ`` of that pose (``C_true ≈ (I - ⌊δθ×⌋) Ĉ``) moves the accelerometer bias by
  ``-⌊(Ĉ f_G)×⌋ δθ``: ``|f| σ_θ`` per horizontal axis, which the reported σ includes.

The 1σ of the estimates (per axis) combines, as independent terms, the averaging of the white
noise over the segment of length ``T`` (``σ_n² / T``, or the sample variance over the number of
samples when that is larger: vibration), the random walk of the bias within the segment
(``σ_w² T / 3``) and from the segment's middle to the time the estimate is used
(``σ_w² |Δt|``), and for ``b_a`` the attitude term above. Treating the attitude term as
independent of the initial attitude error is conservative when both come from the same pose file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = [
    "STATIC_MAX_ROTATION",
    "STATIC_MAX_TRAVEL",
    "StaticSegment",
    "BiasEstimate",
    "static_segment",
    "specific_force_at_rest",
    "level_attitude",
    "align_static",
    "estimate_biases",
    "pose_motion",
]


#: Largest rotation [rad] and travel [m] of the reference poses over a segment that is taken as
#: static (``--biases-from-static``): a turn of 0.01 rad over 2 s would put 5e-3 rad/s into the
#: gyroscope bias; EuRoC MH_01's static 8 s (22-30 s) turn by 3e-3 rad and move 0.5 mm in its
#: ground truth, BROAD's rests move ≈ 0.1 mm.
STATIC_MAX_ROTATION = 0.01
STATIC_MAX_TRAVEL = 0.01


def _seconds(ns: int) -> str:
    s, r = divmod(int(ns), 1_000_000_000)
    return f"{s}.{r // 1_000_000:03d}"


@dataclass(frozen=True)
class StaticSegment:
    """Per-axis statistics of the IMU samples of a segment that passed the motion check.

    Attributes
    ----------
    t0_ns, t1_ns : int
        First and last sample time [ns].
    n : int
        Samples.
    gyro_mean, gyro_std : numpy.ndarray, shape (3,)
        Mean and standard deviation of the measured rate [rad/s].
    accel_mean, accel_std : numpy.ndarray, shape (3,)
        Mean and standard deviation of the measured specific force [m/s²].
    first_line, last_line : int or None
        Source lines of the first and last sample.
    path : str
        Source file.
    """

    t0_ns: int
    t1_ns: int
    n: int
    gyro_mean: np.ndarray
    gyro_std: np.ndarray
    accel_mean: np.ndarray
    accel_std: np.ndarray
    first_line: int | None = None
    last_line: int | None = None
    path: str = ""

    @property
    def duration_s(self) -> float:
        return (self.t1_ns - self.t0_ns) * 1e-9

    @property
    def where(self) -> str:
        """``"t0-t1 s (lines a-b)"`` for messages."""
        lines = f" (lines {self.first_line}-{self.last_line})" if self.first_line is not None else ""
        return f"{_seconds(self.t0_ns)}-{_seconds(self.t1_ns)} s{lines}"


def static_segment(
    t_ns,
    omega_m,
    accel_m,
    line=None,
    max_gyro_std: float = 0.05,
    max_accel_std: float = 0.3,
    path: str = "",
    hint: str = "",
) -> StaticSegment:
    """Statistics of a segment, checked to be at rest.

    Parameters
    ----------
    t_ns : array_like, shape (N,), int
        Sample times [ns].
    omega_m, accel_m : array_like, shape (N, 3)
        Measured rate [rad/s] and specific force [m/s²].
    line : array_like, shape (N,), optional
        Source lines (for messages).
    max_gyro_std, max_accel_std : float
        Largest accepted per-axis standard deviation [rad/s], [m/s²].
    path : str
        Source file (for messages).
    hint : str
        Appended to the "not static" message (what the user can do).

    Raises
    ------
    InputError
        Fewer than 2 samples, or a standard deviation above its limit (naming the axis, the
        segment's times and lines).
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    w = np.asarray(omega_m, dtype=float)
    a = np.asarray(accel_m, dtype=float)
    n = t_ns.shape[0]
    if n < 2:
        raise InputError(f"a static segment needs at least 2 samples, got {n}", file=path or None)
    ln = None if line is None else np.asarray(line)
    seg = StaticSegment(
        int(t_ns[0]), int(t_ns[-1]), n, w.mean(axis=0), w.std(axis=0), a.mean(axis=0), a.std(axis=0),
        None if ln is None else int(ln[0]), None if ln is None else int(ln[-1]), path,
    )
    for what, std, lim, unit in (("gyroscope", seg.gyro_std, max_gyro_std, "rad/s"),
                                 ("accelerometer", seg.accel_std, max_accel_std, "m/s^2")):
        if std.max() > lim:
            raise InputError(
                f"segment is not static: {what} std {std.max():.3g} {unit} on axis {'xyz'[int(std.argmax())]} "
                f"over {seg.where}; expected <= {lim:g} {unit}" + (f" ({hint})" if hint else ""),
                file=path or None,
                line=seg.first_line,
            )
    return seg


def specific_force_at_rest(frame, p_G) -> tuple[np.ndarray, np.ndarray]:
    """``(f_G, ω_G)``: specific force [m/s²] of a body at rest at ``p_G`` and the frame's rate [rad/s].

    ``f_G = -g_G(p) + ω_G × (ω_G × p)`` (the frame model's ``gravity_at`` and ``omega_G``).
    """
    p = np.asarray(p_G, dtype=float)
    wG = np.asarray(frame.omega_G, dtype=float)
    f_G = -np.asarray(frame.gravity_at(p), dtype=float) + np.cross(wG, np.cross(wG, p))
    return f_G, wG


def level_attitude(f_I, f_G) -> np.ndarray:
    """JPL ``q_IG`` (4,) with ``C(q_IG) f_G ∥ f_I`` and yaw 0 (roll and pitch from the specific force).

    Parameters
    ----------
    f_I : array_like, shape (3,)
        Specific force seen in {I} (bias removed) [m/s²].
    f_G : array_like, shape (3,)
        Specific force at rest in {G} [m/s²] (``-g_G`` in a local frame).
    """
    from scipy.spatial.transform import Rotation

    from .quaternion import quat_from_scipy, quat_to_rot

    f_I = np.asarray(f_I, dtype=float)
    up_G = np.asarray(f_G, dtype=float) / np.linalg.norm(f_G)
    f_hat = f_I / np.linalg.norm(f_I)
    roll = np.arctan2(f_hat[1], f_hat[2])
    pitch = np.arctan2(-f_hat[0], np.hypot(f_hat[1], f_hat[2]))
    R0 = Rotation.from_euler("ZYX", [0.0, pitch, roll])  # body -> z-up level frame
    ez = np.array([0.0, 0.0, 1.0])
    if np.allclose(up_G, ez):
        R_GI = R0
    else:
        R_align, _ = Rotation.align_vectors(up_G[None], ez[None])
        R_GI = R_align * R0
    q = quat_from_scipy(R_GI)
    err = np.linalg.norm(quat_to_rot(q) @ up_G - f_hat)
    if err > 1e-6:  # pragma: no cover - numerical safeguard
        raise RuntimeError(f"levelling failed (residual {err:.3g})")
    return q


def align_static(segment: StaticSegment, frame, p_G, ba=None) -> tuple[np.ndarray, np.ndarray]:
    """Attitude (roll, pitch; yaw 0) and gyroscope bias from a static segment, ``b_a`` given.

    Returns
    -------
    q_IG : numpy.ndarray, shape (4,)
    bg : numpy.ndarray, shape (3,)
        ``ω̄_m - C(q_IG) ω_G`` [rad/s] (the Earth rate seen with yaw 0 in a rotating frame).
    """
    from .quaternion import quat_to_rot

    f_G, wG = specific_force_at_rest(frame, p_G)
    f_I = segment.accel_mean - (np.zeros(3) if ba is None else np.asarray(ba, dtype=float))
    q = level_attitude(f_I, f_G)
    bg = segment.gyro_mean - quat_to_rot(q) @ wG if np.any(wG) else segment.gyro_mean.copy()
    return q, bg


@dataclass(frozen=True)
class BiasEstimate:
    """Biases from a static segment with a known attitude (see the module docstring).

    Attributes
    ----------
    bg, ba : numpy.ndarray, shape (3,)
        Gyroscope [rad/s] and accelerometer [m/s²] bias.
    bg_sigma, ba_sigma : numpy.ndarray, shape (3,)
        Their 1σ per axis, at the time the estimate is used.
    segment : StaticSegment
    """

    bg: np.ndarray
    ba: np.ndarray
    bg_sigma: np.ndarray
    ba_sigma: np.ndarray
    segment: StaticSegment

    def describe(self) -> str:
        """One line: the estimates and their σ."""
        def v(x, f):
            return "[" + ", ".join(f"{e:{f}}" for e in x) + "]"

        return (
            f"bg = {v(self.bg, '.5f')} ± {v(self.bg_sigma, '.2g')} rad/s, "
            f"ba = {v(self.ba, '.4f')} ± {v(self.ba_sigma, '.2g')} m/s^2 "
            f"(static segment {self.segment.where}, {self.segment.n} samples)"
        )


def estimate_biases(
    segment: StaticSegment,
    q_IG,
    frame,
    p_G,
    noise,
    sigma_theta,
    t_use_ns: int | None = None,
) -> BiasEstimate:
    """Gyroscope and accelerometer bias from a static segment whose attitude is known.

    Parameters
    ----------
    segment : StaticSegment
        The checked segment (:func:`static_segment`).
    q_IG : array_like, shape (4,)
        JPL attitude over the segment (e.g. from the ``--init`` pose file).
    frame : eskf.frames.FrameModel
        Gravity and frame rate.
    p_G : array_like, shape (3,)
        Position over the segment [m] (matters in an Earth-fixed frame only).
    noise : eskf.noise.ImuNoise
        Noise densities (continuous, Kalibr units; its ``sigmas``, inflation included).
    sigma_theta : float or array_like, shape (3,)
        1σ of the attitude ``q_IG`` [rad] (per axis of δθ).
    t_use_ns : int, optional
        When the estimate is used (the filter's start) [ns]; the bias random walk from the
        segment's middle to then is added to the σ.

    Returns
    -------
    BiasEstimate
    """
    from .quaternion import quat_to_rot, skew

    C = quat_to_rot(np.asarray(q_IG, dtype=float))
    f_G, wG = specific_force_at_rest(frame, p_G)
    f_I = C @ f_G
    bg = segment.gyro_mean - C @ wG
    ba = segment.accel_mean - f_I
    T = max(segment.duration_s, 1e-9)
    dt = 0.0 if t_use_ns is None else abs(int(t_use_ns) - (segment.t0_ns + segment.t1_ns) // 2) * 1e-9
    n = segment.n
    sg, swg, sa, swa = noise.sigmas
    var_bg = np.maximum(sg**2 / T, segment.gyro_std**2 / n) + swg**2 * (T / 3.0 + dt)
    M = skew(f_I)  # b̃_a = -⌊(Ĉ f_G)×⌋ δθ
    var_att = (M**2) @ np.broadcast_to(np.asarray(sigma_theta, dtype=float) ** 2, (3,))
    var_ba = np.maximum(sa**2 / T, segment.accel_std**2 / n) + swa**2 * (T / 3.0 + dt) + var_att
    return BiasEstimate(bg, ba, np.sqrt(var_bg), np.sqrt(var_ba), segment)


def pose_motion(q_IG, p_G) -> tuple[float, float]:
    """How far a sequence of reference poses moves: the largest rotation and travel from the first.

    What ``--biases-from-static`` checks of the pose file over a static segment (against
    :data:`STATIC_MAX_ROTATION` and :data:`STATIC_MAX_TRAVEL`): the attitude it takes from those
    poses separates the accelerometer bias from gravity only if they stand still.

    Parameters
    ----------
    q_IG : array_like, shape (M, 4)
        JPL attitudes ``[x, y, z, w]`` (unit).
    p_G : array_like, shape (M, 3)
        Positions [m] in {G}.

    Returns
    -------
    rotation : float
        ``max_k |log(q_k ⊗ q_0⁻¹)|`` [rad].
    travel : float
        ``max_k |p_k − p_0|`` [m].
    """
    from .quaternion import quat_inverse, quat_log, quat_multiply

    q = np.asarray(q_IG, dtype=float).reshape(-1, 4)
    p = np.asarray(p_G, dtype=float).reshape(-1, 3)
    q0_inv = quat_inverse(q[0])
    rotation = max(float(np.linalg.norm(quat_log(quat_multiply(qk, q0_inv)))) for qk in q)
    travel = float(np.linalg.norm(p - p[0], axis=1).max())
    return rotation, travel
