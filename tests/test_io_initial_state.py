"""Initial states: EuRoC state CSV, TUM pose files, interpolation, static alignment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eskf.errors import InputError
from eskf.io._common import ImuChunk
from eskf.io.initial_state import interpolate_state, read_pose_or_state, static_alignment
from eskf.quaternion import quat_exp, quat_inverse, quat_log, quat_multiply, quat_to_rot

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def need(rel: str) -> Path:
    p = DATA / rel
    if not p.exists():
        pytest.skip(f"shared data {p} not available")
    return p


def test_euroc_state_v1_02():
    p = need("euroc_groundtruth/V1_02_medium_state.csv")
    tr = read_pose_or_state(p)
    assert len(tr) == 16702
    assert tr.t_ns[0] == 1403715524907143168
    # file: q_RS w,x,y,z = 0.161996,0.789985,-0.205376,0.554528 -> JPL x,y,z,w
    q = np.array([0.789985, -0.205376, 0.554528, 0.161996])
    np.testing.assert_allclose(tr.q_IG[0], q / np.linalg.norm(q))
    np.testing.assert_allclose(tr.bg[0], [-0.002153, 0.020744, 0.075806])
    np.testing.assert_allclose(tr.ba[0], [-0.013337, 0.103464, 0.093086])
    ini = interpolate_state(tr, int(tr.t_ns[0]))
    np.testing.assert_allclose(ini.v_G, [-0.002276, -0.009616, -0.005214])


def test_tum_pose_mh01_normalised_and_velocity():
    p = need("euroc_mh01/groundtruth_pose.txt")
    tr = read_pose_or_state(p)
    assert len(tr) == 36382
    assert tr.t_ns[0] == 1403636580838560000
    np.testing.assert_allclose(np.linalg.norm(tr.q_IG, axis=1), 1.0, atol=1e-12)
    assert tr.v_G is None
    k = 5000
    ini = interpolate_state(tr, int(tr.t_ns[k]))
    v_cd = (tr.p_G[k + 1] - tr.p_G[k - 1]) / ((tr.t_ns[k + 1] - tr.t_ns[k - 1]) * 1e-9)
    np.testing.assert_allclose(ini.v_G, v_cd, atol=1e-9)
    assert ini.bg is None and ini.ba is None


def test_interpolation_slerp_midpoint(tmp_path):
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    q1 = quat_exp(np.array([0.0, 0.0, 0.8]))
    p = tmp_path / "poses.txt"
    p.write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        f"1.0 0 0 0 {q0[0]} {q0[1]} {q0[2]} {q0[3]}\n"
        f"2.0 2 4 6 {q1[0]} {q1[1]} {q1[2]} {q1[3]}\n"
    )
    tr = read_pose_or_state(p)
    ini = interpolate_state(tr, 1_250_000_000)
    np.testing.assert_allclose(ini.p_G, [0.5, 1.0, 1.5])
    np.testing.assert_allclose(quat_log(quat_multiply(ini.q_IG, quat_inverse(q0))), [0, 0, 0.2], atol=1e-12)
    np.testing.assert_allclose(ini.v_G, [2, 4, 6])
    with pytest.raises(InputError, match=r"poses.txt: initial time 2.500000000 s is outside the file's span"):
        interpolate_state(tr, 2_500_000_000)


def test_pose_file_errors(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("1.0 0 0 0 0 0 0\n")
    with pytest.raises(InputError, match="bad.txt:1: row has 7 fields"):
        read_pose_or_state(p)
    p.write_text("1.0 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="bad.txt:2: column 1: time stamps not increasing"):
        read_pose_or_state(p)


def _static_chunk(q_IG, n=400, rate=200.0, bg=(0.01, -0.02, 0.03), noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    g = np.array([0.0, 0.0, -9.81])
    f = quat_to_rot(q_IG) @ (-g)
    t = (np.arange(n) * (1e9 / rate)).astype(np.int64)
    w = np.tile(bg, (n, 1)) + noise * rng.standard_normal((n, 3))
    a = np.tile(f, (n, 1)) + noise * rng.standard_normal((n, 3))
    return ImuChunk(t, w, a, np.arange(2, n + 2))


@pytest.mark.parametrize("phi", [[0.3, -0.2, 1.0], [1.5, 0.1, -0.4], [0.0, -1.5707, 0.0]])
def test_static_alignment_recovers_tilt_and_bias(phi):
    q_true = quat_exp(np.array(phi))
    ch = _static_chunk(q_true, noise=1e-3)
    q, bg, stats = static_alignment(ch, (0, 0, -9.81))
    g = np.array([0, 0, -9.81])
    # the gravity direction seen by the IMU matches (yaw is free)
    np.testing.assert_allclose(quat_to_rot(q) @ g, quat_to_rot(q_true) @ g, atol=2e-3)
    np.testing.assert_allclose(bg, [0.01, -0.02, 0.03], atol=5e-4)
    assert stats.n == 400


def test_static_alignment_rejects_motion():
    ch = _static_chunk(np.array([0, 0, 0, 1.0]))
    w = ch.omega.copy()
    w[:, 2] += np.sin(np.arange(len(ch)) * 0.1)  # rotating
    moving = ImuChunk(ch.t_ns, w, ch.accel, ch.line)
    with pytest.raises(InputError, match=r"imu.csv:2: segment is not static: gyroscope std .* axis z"):
        static_alignment(moving, (0, 0, -9.81), path="imu.csv")
