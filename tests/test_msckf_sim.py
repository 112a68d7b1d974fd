"""The feature-based MSCKF of scripts/msckf_sim.py: its camera model, triangulation, CLI and consistency.

The Jacobians are checked against central differences through the error definitions
(``q = exp_q(δθ) ⊗ q̂`` for the IMU attitude and for ``q_CI``, positions additive); the truth of the
runs comes from the closed-form trajectory (:mod:`eskf.simulate`), never from the filter.
The 60 s figures (several seeds, ``--fej off|on|oc``, calibration) are script runs reported in
docs/msckf-example.md; the suite runs shorter, seeded versions.
"""

from __future__ import annotations

import importlib.util
import json
import pathlib
import sys

import numpy as np
import pytest

from eskf import FigureEightTrajectory
from eskf.quaternion import quat_exp, quat_multiply

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "msckf_sim.py"


@pytest.fixture(scope="module")
def ms():
    spec = importlib.util.spec_from_file_location("msckf_sim", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["msckf_sim"] = mod  # dataclasses resolve annotations through sys.modules
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop("msckf_sim", None)


def _central(fun, n, eps=1e-6):
    cols = []
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        cols.append((fun(d) - fun(-d)) / (2.0 * eps))
    return np.stack(cols, axis=-1)


def _poses():
    """IMU attitudes at identity, near identity and random, with positions."""
    rng = np.random.default_rng(7)
    return [
        (np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3)),
        (quat_exp(np.full(3, 1e-8)), np.array([1e-8, 0.0, 0.0])),
        (quat_exp(rng.normal(0.0, 1.0, 3)), rng.normal(0.0, 2.0, 3)),
        (quat_exp(rng.normal(0.0, 1.0, 3)), rng.normal(0.0, 2.0, 3)),
    ]


def _landmark_in_view(ms, q_IG, p_GI, q_CI, p_I_C, p_C=(0.4, -0.3, 4.0)):
    C_CG, p_GC = ms.camera_pose(q_IG, p_GI, q_CI, p_I_C)
    return p_GC + C_CG.T @ np.asarray(p_C)


@pytest.mark.parametrize("k", range(4))
def test_observation_jacobians_match_central_differences(ms, k):
    cam = ms.PinholeCamera()
    q, p = _poses()[k]
    q_CI, p_I_C = ms.Q_CI_TRUE, ms.P_I_C_TRUE
    p_f = _landmark_in_view(ms, q, p, q_CI, p_I_C)
    uv, H_pose, H_f, H_ext, p_C = ms.observation(cam, q, p, q_CI, p_I_C, p_f)
    assert p_C[2] > 0 and np.all(np.abs(uv - [cam.cx, cam.cy]) < [cam.cx, cam.cy])

    def uv_of(q_, p_, qc_, pc_, f_):
        return ms.observation(cam, q_, p_, qc_, pc_, f_)[0]

    J_pose = _central(lambda d: uv_of(quat_multiply(quat_exp(d[:3]), q), p + d[3:], q_CI, p_I_C, p_f), 6)
    J_f = _central(lambda d: uv_of(q, p, q_CI, p_I_C, p_f + d), 3)
    J_ext = _central(lambda d: uv_of(q, p, quat_multiply(quat_exp(d[:3]), q_CI), p_I_C + d[3:], p_f), 6)
    scale = np.abs(H_pose).max()
    for H, J in ((H_pose, J_pose), (H_f, J_f), (H_ext, J_ext)):
        assert np.abs(H - J).max() < 1e-6 * scale
    # batched form = one at a time
    uvb, Hpb, Hfb, Heb, _ = ms.observation(cam, np.stack([q, q]), np.stack([p, p]), q_CI, p_I_C, p_f)
    assert np.allclose(uvb[1], uv) and np.allclose(Hpb[1], H_pose) and np.allclose(Heb[0], H_ext)


def test_projection_jacobian(ms):
    cam = ms.PinholeCamera()
    p_C = np.array([0.7, -0.2, 3.0])
    _, J = cam.project(p_C)
    assert np.abs(J - _central(lambda d: cam.project(p_C + d)[0], 3)).max() < 1e-7


@pytest.mark.parametrize("t", [0.3, 4.7, 11.2])
def test_time_offset_jacobian_through_the_trajectory(ms, t):
    """A later capture time ``t + δt`` moves the pixel by ``H_pose [ω_I; v] δt`` (the chain the
    filter's t_d clone Jacobian relies on), checked on the closed-form trajectory."""
    cam = ms.PinholeCamera()
    traj = FigureEightTrajectory()
    k = traj.kinematics(np.array([t]))
    q_CI, p_I_C = ms.Q_CI_TRUE, ms.P_I_C_TRUE
    p_f = _landmark_in_view(ms, k.q_IG[0], k.p[0], q_CI, p_I_C)
    _, H_pose, _, _, _ = ms.observation(cam, k.q_IG[0], k.p[0], q_CI, p_I_C, p_f)
    H_td = H_pose @ ms.clone_time_jacobian(k.omega_I[0], k.v[0])

    def uv_at(d):
        kk = traj.kinematics(np.array([t + d[0]]))
        return ms.observation(cam, kk.q_IG[0], kk.p[0], q_CI, p_I_C, p_f)[0]

    J = _central(uv_at, 1, eps=1e-5)
    assert np.abs(H_td - J).max() < 1e-5 * max(1.0, np.abs(J).max())
    assert np.abs(J).max() > 1.0  # the motion really moves the pixel


def _views(ms, n=5):
    traj = FigureEightTrajectory()
    t = np.linspace(2.0, 2.0 + 0.1 * (n - 1), n)
    k = traj.kinematics(t)
    C_CG, p_GC = zip(*(ms.camera_pose(k.q_IG[j], k.p[j], ms.Q_CI_TRUE, ms.P_I_C_TRUE) for j in range(n)),
                     strict=True)
    return np.array(C_CG), np.array(p_GC)


def test_triangulation_recovers_a_landmark_from_noiseless_tracks(ms):
    cam = ms.PinholeCamera()
    C_CG, p_GC = _views(ms)
    p_f = p_GC[0] + C_CG[0].T @ np.array([0.5, 0.2, 6.0])
    uv = cam.project(np.einsum("mij,mj->mi", C_CG, p_f - p_GC))[0]
    est = ms.triangulate(C_CG, p_GC, cam.normalized(uv))
    assert est is not None and np.linalg.norm(est - p_f) < 1e-8
    # with 1 px noise, Gauss-Newton reaches the least-squares point: its reprojection error is
    # below that of the true landmark, and the estimate stays within the depth uncertainty
    rng = np.random.default_rng(3)
    noisy = uv + rng.normal(0.0, 1.0, uv.shape)
    est = ms.triangulate(C_CG, p_GC, cam.normalized(noisy))

    def sse(x):
        return float(np.sum((cam.project(np.einsum("mij,mj->mi", C_CG, x - p_GC))[0] - noisy) ** 2))

    assert est is not None and sse(est) < sse(p_f)
    assert np.linalg.norm(est - p_f) < 0.25 * 6.0


def test_triangulation_refuses_degenerate_views(ms):
    cam = ms.PinholeCamera()
    C_CG, p_GC = _views(ms, 3)
    p_GC[:] = p_GC[0]  # pure rotation: no baseline
    p_f = p_GC[0] + C_CG[0].T @ np.array([0.1, 0.1, 5.0])
    uv = cam.project(np.einsum("mij,mj->mi", C_CG, p_f - p_GC))[0]
    assert ms.triangulate(C_CG, p_GC, cam.normalized(uv)) is None
    assert ms.triangulate(C_CG[:1], p_GC[:1], cam.normalized(uv[:1])) is None


def test_compressed_update_equals_the_list_update(ms):
    """chi2_gate + stack + QR compression gives the same estimates as Filter.update(list)."""
    a = ms.run_msckf(5, ms.MsckfConfig(duration=4.0, n_features=30, max_clones=10, update="list"))
    b = ms.run_msckf(5, ms.MsckfConfig(duration=4.0, n_features=30, max_clones=10, update="compress"))
    assert a.features["accepted"] == b.features["accepted"] > 20
    assert np.abs(a.pos_err - b.pos_err).max() < 1e-8
    assert np.abs(a.att_err - b.att_err).max() < 1e-9
    assert np.allclose(a.nees_pose, b.nees_pose, rtol=1e-6)


def test_cli_json_contract(ms, capsys):
    from scipy.stats import chi2

    assert ms.main(["--runs", "2", "--duration", "4", "--seed", "3", "--features", "30", "--clones", "10",
                    "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("pos_rmse", "att_rmse_deg", "pose_anees", "imu_anees"):
        assert isinstance(out[key], float) and np.isfinite(out[key]) and out[key] > 0, key
    assert out["runs"] == 2 and out["seeds"] == [3, 4] and out["fej"] == "off"
    for key, dof in (("pose_anees_band", 6), ("imu_anees_band", 15)):
        lo, hi = out[key]
        assert lo == pytest.approx(chi2.ppf(0.005, 2 * dof) / 2, rel=1e-12)
        assert hi == pytest.approx(chi2.ppf(0.995, 2 * dof) / 2, rel=1e-12)
    assert set(out["cost_us"]) == {"propagation", "linearization", "update", "marginalization", "rest", "total"}
    assert all(v >= 0 for v in out["cost_us"].values())
    assert out["pos_rmse"] < 0.2 and out["att_rmse_deg"] < 2.0
    assert len(out["per_run"]) == 2


def test_cli_text_and_bad_arguments(ms, capsys):
    assert ms.main(["--runs", "1", "--duration", "3", "--features", "20", "--clones", "8"]) == 0
    text = capsys.readouterr().out
    assert "position RMSE" in text and "pose ANEES" in text and "per-frame cost" in text
    with pytest.raises(SystemExit) as exc:
        ms.main(["--runs", "0"])
    assert exc.value.code == 2
    assert "--runs must be >= 1" in capsys.readouterr().err


def test_short_run_is_consistent_without_fej(ms):
    """10 s, 3 seeded runs: the standard linearisation is still consistent at this horizon (the
    inconsistency of issue 16 builds up over ~60 s, see docs/msckf-example.md)."""
    runs = [ms.run_msckf(s, ms.MsckfConfig(duration=10.0, n_features=30, max_clones=12)) for s in (0, 1, 2)]
    s = ms.summarize(runs, ms.MsckfConfig(duration=10.0))
    lo, hi = s["pose_anees_band"]
    assert lo <= s["pose_anees"] <= hi
    lo, hi = s["imu_anees_band"]
    assert lo <= s["imu_anees"] <= hi
    # the feature innovations are white with the modelled pixel noise (NIS per row near 1)
    c = s["feature_counts"]
    assert 0.85 < c["nis"] / c["dof"] < 1.15
    assert c["accepted"] > 0.9 * c["processed"]
    assert s["pos_rmse"] < 0.15


def test_options_without_the_variable_api_stop_with_a_clear_error(ms, capsys, monkeypatch):
    monkeypatch.setattr(ms, "_variable_api", lambda: None)
    assert ms.main(["--calibrate", "--duration", "3"]) == 2
    err = capsys.readouterr().err
    assert "--calibrate" in err and "not have" in err and "Traceback" not in err


@pytest.mark.parametrize("fej", ["on", "oc"])
def test_short_run_is_consistent_with_fej_and_oc(ms, fej):
    cfg = ms.MsckfConfig(duration=10.0, n_features=30, max_clones=12, fej=fej)
    runs = [ms.run_msckf(s, cfg) for s in (0, 1, 2)]
    s = ms.summarize(runs, cfg)
    assert s["fej"] == fej
    lo, hi = s["pose_anees_band"]
    assert lo <= s["pose_anees"] <= hi
    lo, hi = s["imu_anees_band"]
    assert lo <= s["imu_anees"] <= hi
    assert s["pos_rmse"] < 0.15


def test_cli_json_calibration_keys(ms, capsys):
    assert ms.main(["--runs", "1", "--duration", "4", "--features", "30", "--clones", "10", "--calibrate",
                    "--fej", "on", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("time_offset_error", "time_offset_sigma", "extrinsic_error_deg", "extrinsic_sigma_deg",
                "extrinsic_error_m", "extrinsic_sigma_m"):
        assert isinstance(out[key], float) and np.isfinite(out[key]) and out[key] >= 0, key
    assert isinstance(out["time_offset_within_3sigma"], bool)
    # 4 s of data already shrink the 10 ms / 1 deg / 2 cm priors
    assert out["time_offset_sigma"] < 5e-3 and out["extrinsic_sigma_deg"] < np.sqrt(3.0)


def test_slam_landmarks_are_initialised_updated_and_marginalised(ms):
    cfg = ms.MsckfConfig(duration=8.0, n_features=40, max_clones=10, slam=4)
    r = ms.run_msckf(2, cfg)
    f = r.features
    assert f["slam_initialized"] >= 4 and f["slam_updates"] > 10 * f["slam_initialized"] / 4
    assert f["filter"]["gated"] < 0.1 * f["filter"]["updates"]
    s = ms.summarize([r], cfg)
    lo, hi = s["pose_anees_band"]
    assert lo <= s["pose_anees"] <= hi and s["pos_rmse"] < 0.15


def test_online_calibration_converges_inside_3_sigma(ms):
    """Smaller version of the issue-16 claim (the full one, 5 runs x 30 s, is a script run reported
    in docs/msckf-example.md): from 10 ms / 1 deg / 2 cm off, one 15 s run brings t_d below 0.5 ms
    and the rotation below 0.2 deg, the lever arm below 6 mm, each component inside its 3 sigma."""
    cfg = ms.MsckfConfig(duration=15.0, fej="on", calibrate=True)
    r = ms.run_msckf(0, cfg)
    s = ms.summarize([r], cfg)
    assert r.calib["t_d"][0, 0] == pytest.approx(10e-3, abs=1e-9)  # started 10 ms off
    assert s["time_offset_error"] < 0.5e-3 and s["time_offset_within_3sigma"]
    assert s["time_offset_converged_s"] < 15.0
    assert s["extrinsic_error_deg"] < 0.2 and s["extrinsic_error_m"] < 6e-3
    assert s["extrinsic_within_3sigma"]
    assert s["extrinsic_sigma_deg"] < 0.1 and s["extrinsic_sigma_m"] < 1e-2
    lo, hi = s["pose_anees_band"]
    assert lo <= s["pose_anees"] <= hi


@pytest.mark.parametrize("k", range(4))
def test_observation_jacobians_are_blind_to_a_global_rotation_and_translation(ms, k):
    """``H_pose N_clone + H_f N_f = 0`` for a global translation and a global rotation about any
    axis (gravity's included: the unobservable yaw; eskf.consistency's JPL forms), at any
    extrinsics: why the example may linearise the extrinsics at their current estimate under FEJ."""
    from eskf.quaternion import quat_to_rot, skew

    cam = ms.PinholeCamera()
    rng = np.random.default_rng(40 + k)
    q, p = _poses()[k]
    q_CI = quat_multiply(quat_exp(rng.normal(0.0, 0.2, 3)), ms.Q_CI_TRUE)
    p_I_C = ms.P_I_C_TRUE + rng.normal(0.0, 0.05, 3)
    p_f = _landmark_in_view(ms, q, p, q_CI, p_I_C)
    _, H_pose, H_f, _, _ = ms.observation(cam, q, p, q_CI, p_I_C, p_f)
    for axis in (np.array([0.0, 0.0, -9.81]), *np.eye(3)):
        N_clone = np.zeros((6, 4))
        N_clone[3:6, 0:3] = np.eye(3)
        N_clone[0:3, 3] = quat_to_rot(q) @ axis
        N_clone[3:6, 3] = -skew(p) @ axis
        N_f = np.concatenate([np.eye(3), (-skew(p_f) @ axis)[:, None]], axis=1)
        assert np.abs(H_pose @ N_clone + H_f @ N_f).max() < 1e-9 * np.abs(H_pose).max()
    # a sign slip in the attitude block is seen
    H_bad = H_pose.copy()
    H_bad[:, 0:3] *= -1.0
    assert np.abs(H_bad @ N_clone + H_f @ N_f).max() > 1e-3 * np.abs(H_pose).max()


def test_pinhole_agrees_with_eskf_camera_without_distortion(ms):
    """The example's own pinhole model and eskf.camera.project (helper-independent implementations)
    give the same pixels and point Jacobians when the distortion is zero."""
    camera = pytest.importorskip("eskf.camera")
    from eskf.variables import CameraIntrinsics

    cam = ms.PinholeCamera()
    intr = CameraIntrinsics(cam.fx, cam.fy, cam.cx, cam.cy, np.zeros(4), "radtan")
    for p_C in ([0.3, -0.2, 2.0], [-1.1, 0.7, 5.5], [0.0, 0.0, 1.0]):
        uv, J = cam.project(np.array(p_C))
        uv2, J2, _ = camera.project(intr, p_C)
        assert np.allclose(uv, uv2, atol=1e-9) and np.allclose(J, J2, atol=1e-9)
