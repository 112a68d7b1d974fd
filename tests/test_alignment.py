"""eskf.alignment: motion check, levelling and biases from a static segment with a known attitude.

Synthetic static segments (exact ``ω_m = C ω_G + b_g + n``, ``a_m = C f_G + b_a + n``) built here
from the measurement model, not from the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from eskf import ImuNoise, InputError, LocalFrame
from eskf.alignment import (
    align_static,
    estimate_biases,
    level_attitude,
    specific_force_at_rest,
    static_segment,
)
from eskf.earth import geodetic_to_ecef
from eskf.frames import EcefFrame
from eskf.quaternion import quat_exp, quat_multiply, quat_to_rot

NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
RATE = 200.0
BG = np.array([-0.0032, 0.0208, 0.0798])
BA = np.array([-0.02, 0.11, 0.09])


def segment(q_IG, frame, p_G, seconds=4.0, rng=0, noise=NOISE):
    """Samples of an IMU at rest with attitude q_IG (white noise at the densities of ``noise``)."""
    rng = np.random.default_rng(rng)
    n = int(seconds * RATE) + 1
    t_ns = (np.arange(n) * (1e9 / RATE)).astype(np.int64)
    C = quat_to_rot(q_IG)
    g = np.asarray(frame.gravity_at(p_G), float)
    wG = np.asarray(frame.omega_G, float)
    f_G = -g + np.cross(wG, np.cross(wG, p_G))
    sg, _, sa, _ = noise.sigmas
    w = C @ wG + BG + sg * np.sqrt(RATE) * rng.standard_normal((n, 3))
    a = C @ f_G + BA + sa * np.sqrt(RATE) * rng.standard_normal((n, 3))
    return t_ns, w, a


Q = quat_exp(np.array([1.2, -0.3, 0.7]))  # a sideways-mounted, tilted IMU


def test_biases_recovered_with_the_known_attitude():
    frame = LocalFrame()
    t, w, a = segment(Q, frame, np.zeros(3))
    seg = static_segment(t, w, a)
    est = estimate_biases(seg, Q, frame, np.zeros(3), NOISE, sigma_theta=0.0)
    # white-noise averaging only: σ = σ_n / sqrt(T) (+ the small random walk inside the segment)
    assert np.all(np.abs(est.bg - BG) < 4 * est.bg_sigma)
    assert np.all(np.abs(est.ba - BA) < 4 * est.ba_sigma)
    np.testing.assert_allclose(est.bg_sigma, np.sqrt(NOISE.sigmas[0] ** 2 / 4.0 + NOISE.sigmas[1] ** 2 * 4.0 / 3.0),
                               rtol=0.15)
    assert "bg = [" in est.describe() and "static segment 0.000-4.000 s" in est.describe()


def test_bias_sigma_is_consistent_over_seeds():
    """Normalised squared errors of 200 seeded segments average ≈ 1 per axis (χ² bounds); white
    noise only (the samples have no bias random walk, so neither has the σ)."""
    frame = LocalFrame()
    white = ImuNoise(NOISE.sigmas[0], 0.0, NOISE.sigmas[2], 0.0)
    z = []
    for seed in range(200):
        t, w, a = segment(Q, frame, np.zeros(3), seconds=1.0, rng=seed, noise=white)
        est = estimate_biases(static_segment(t, w, a), Q, frame, np.zeros(3), white, sigma_theta=0.0)
        z.append(np.concatenate([(est.bg - BG) / est.bg_sigma, (est.ba - BA) / est.ba_sigma]))
    m = np.mean(np.square(z), axis=0)  # each ~ χ²(200)/200: 99.9 % band ≈ [0.71, 1.34]
    assert np.all(m > 0.6) and np.all(m < 1.4), m


def test_attitude_error_moves_ba_as_documented_and_sigma_covers_it():
    """An attitude error δθ of the reference moves b_a by -⌊(C f_G)×⌋ δθ; σ_θ enters the σ."""
    frame = LocalFrame()
    t, w, a = segment(Q, frame, np.zeros(3), rng=3, noise=ImuNoise(0, 0, 0, 0))
    dtheta = np.array([0.004, -0.006, 0.002])
    q_wrong = quat_multiply(quat_exp(dtheta), Q)  # the reference's attitude: q̂ = exp(δθ) ⊗ q
    est = estimate_biases(static_segment(t, w, a), q_wrong, frame, np.zeros(3), NOISE, sigma_theta=0.01)
    f_I = quat_to_rot(q_wrong) @ np.array([0, 0, 9.81])
    # q_true = exp(-δθ) ⊗ q̂: b̃_a = b_a - b̂_a = -⌊f_I×⌋(-δθ) = f_I × δθ to first order
    np.testing.assert_allclose(BA - est.ba, np.cross(f_I, dtheta), atol=2e-4)
    assert np.all(np.abs(BA - est.ba) < 3 * est.ba_sigma)
    assert np.all(est.ba_sigma > 0.009 * np.linalg.norm(np.cross(f_I, np.eye(3)), axis=1))


def test_random_walk_to_the_time_of_use_widens_sigma():
    frame = LocalFrame()
    t, w, a = segment(Q, frame, np.zeros(3))
    seg = static_segment(t, w, a)
    near = estimate_biases(seg, Q, frame, np.zeros(3), NOISE, 0.0, t_use_ns=int(2e9))
    far = estimate_biases(seg, Q, frame, np.zeros(3), NOISE, 0.0, t_use_ns=int(102e9))
    np.testing.assert_allclose(far.bg_sigma**2 - near.bg_sigma**2, NOISE.sigmas[1] ** 2 * 100.0, rtol=1e-9)
    np.testing.assert_allclose(far.ba_sigma**2 - near.ba_sigma**2, NOISE.sigmas[3] ** 2 * 100.0, rtol=1e-9)


def test_motion_is_rejected_naming_time_and_lines():
    t, w, a = segment(Q, LocalFrame(), np.zeros(3))
    w = w.copy()
    w[:, 1] += 0.2 * np.sin(np.arange(t.size) * 0.05)
    with pytest.raises(InputError, match=r"imu\.csv:11: segment is not static: gyroscope std 0\.1\d* rad/s on axis y "
                                         r"over 0\.000-4\.000 s \(lines 11-811\); expected <= 0\.05 rad/s \(pick"):
        static_segment(t, w, a, line=np.arange(11, 11 + t.size), path="imu.csv", hint="pick another")
    with pytest.raises(InputError, match="at least 2 samples"):
        static_segment(t[:1], w[:1], a[:1])


def test_level_attitude_and_align_static_in_ecef():
    """Roll/pitch from gravity, yaw 0; the gyroscope bias has the Earth rate seen with yaw 0 removed."""
    frame = EcefFrame()
    p = geodetic_to_ecef(np.radians(47.0), np.radians(8.0), 400.0)
    f_G, wG = specific_force_at_rest(frame, p)
    q_level = level_attitude(quat_to_rot(Q) @ f_G, f_G)
    np.testing.assert_allclose(quat_to_rot(q_level) @ f_G, quat_to_rot(Q) @ f_G, atol=1e-9)
    t, w, a = segment(q_level, frame, p, noise=ImuNoise(0, 0, 0, 0))
    q, bg = align_static(static_segment(t, w, a), frame, p, ba=BA)
    np.testing.assert_allclose(quat_to_rot(q) @ f_G, quat_to_rot(q_level) @ f_G, atol=1e-6)
    np.testing.assert_allclose(bg, BG, atol=1e-9)


def test_pose_motion_is_the_largest_turn_and_travel_from_the_first_pose():
    """eskf.alignment.pose_motion (the --biases-from-static check of the pose file): a turn of
    0.02 rad about z and a travel of 3 cm, read back from poses built independently."""
    import numpy as np

    from eskf.alignment import pose_motion

    angles = np.array([0.0, 0.005, 0.02, 0.01])
    q = np.stack([[0.0, 0.0, np.sin(a / 2), np.cos(a / 2)] for a in angles])
    p = np.array([[1.0, 2.0, 3.0], [1.0, 2.01, 3.0], [1.0, 2.0, 3.03], [1.0, 2.0, 3.0]])
    rot, travel = pose_motion(q, p)
    assert abs(rot - 0.02) < 1e-12 and abs(travel - 0.03) < 1e-12
    assert pose_motion(q[:1], p[:1]) == (0.0, 0.0)
