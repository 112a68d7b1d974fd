"""The compiled propagation kernel (eskf._fast) reproduces the reference loop.

Fast path vs ``backend="reference"`` (expm + Van Loan + the same integrators), ≤ 1e-9 relative in
the state and in P (each element scaled by sqrt(P_ii P_jj)), on local and ECEF/WGS-84 runs, the
three sample models, with clones and duplicate stamps; plus ``import eskf`` must not import numba.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from eskf import (  # noqa: E402
    EcefFrame,
    EcefTrajectory,
    FigureEightTrajectory,
    ImuNoise,
    LocalFrame,
    Propagator,
    augment_clone,
    simulate_imu,
)

NOISE = ImuNoise(1.7e-4, 1.9e-5, 2.0e-3, 3.0e-3)
TOL = 1e-9


def _P0():
    d = np.r_[np.full(3, 1e-4), np.full(3, 1e-6), np.full(3, 1e-2), np.full(3, 1e-4), np.full(3, 1e-2)]
    rng = np.random.default_rng(3)
    A = rng.standard_normal((15, 15)) * 1e-3
    return np.diag(d) + A @ A.T


def _compare(frame, traj, duration, rate=200.0, P0=None, dup=False, **kw):
    rec = simulate_imu(traj, frame, rate, duration)
    t, w, a = rec.t, rec.omega_m, rec.accel_m
    if dup:  # repeat a few samples with the same stamp
        idx = np.sort(np.r_[np.arange(len(t)), [5, 50, 51, 200]])
        t, w, a = t[idx], w[idx], a[idx]
    s0 = traj.state_at(0.0).replace(bg=np.array([1e-3, -2e-3, 5e-4]), ba=np.array([0.02, -0.01, 0.03]))
    P0 = _P0() if P0 is None else P0
    t_end = t[-1] - 0.3 / rate  # end between samples (interpolated)
    out = {}
    for backend in ("reference", "numba"):
        prop = Propagator(frame, NOISE, backend=backend, **kw)
        out[backend] = prop.propagate(s0, P0, t, w, a, t_end=t_end, return_history="diag")
    r, f = out["reference"], out["numba"]
    scale = max(1.0, np.abs(r.state.p).max())
    assert np.abs(f.state.p - r.state.p).max() / scale <= TOL
    assert np.abs(f.state.v - r.state.v).max() / max(1.0, np.abs(r.state.v).max()) <= TOL
    assert np.abs(f.state.q - r.state.q).max() <= TOL
    d = np.sqrt(np.diag(r.P))
    assert np.abs(f.P - r.P).max() / np.abs(r.P).max() <= TOL
    assert (np.abs(f.P - r.P) / np.outer(d, d)).max() <= TOL
    assert np.abs(f.Phi - r.Phi).max() / np.abs(r.Phi).max() <= TOL
    assert f.n_duplicates == r.n_duplicates and f.n_steps == r.n_steps
    np.testing.assert_allclose(f.history.P_diag, r.history.P_diag, rtol=TOL, atol=0)
    np.testing.assert_allclose(f.history.p, r.history.p, rtol=0, atol=TOL * scale)
    return r, f


@pytest.mark.parametrize("sample_model", ["cubic", "linear", "hold"])
def test_local_figure_eight(sample_model):
    _compare(LocalFrame(), FigureEightTrajectory(), 3.0, sample_model=sample_model)


def test_ecef_wgs84_gravitation():
    _compare(EcefFrame(), EcefTrajectory(FigureEightTrajectory()), 2.0)


@pytest.mark.parametrize("integrator", ["euler", "midpoint", "trapezoid"])
def test_other_integrators_and_taylor_phi(integrator):
    _compare(LocalFrame(), FigureEightTrajectory(), 2.0, integrator=integrator, phi="taylor3")


def test_aggressive_motion_and_long_steps():
    # |ω| up to ~6 rad/s and dt = 0.1 s: exercises the scaling-and-squaring branch
    traj = FigureEightTrajectory(period=2.0, yaw_amp=1.0, roll_amp=0.6, pitch_amp=0.4)
    rec = simulate_imu(traj, LocalFrame(), 200.0, 1.0)
    assert np.abs(rec.omega_m).max() > 3.0
    _compare(LocalFrame(), traj, 2.0)
    _compare(LocalFrame(), traj, 3.0, rate=10.0)


def test_clones_and_duplicates():
    frame, traj = LocalFrame(), FigureEightTrajectory()
    s0 = traj.state_at(0.0)
    P = _P0()
    for _ in range(3):
        P, _ = augment_clone(s0, P)
    r, f = _compare(frame, traj, 2.0, P0=P, dup=True)
    assert f.P.shape == (33, 33) and f.n_duplicates == 4


def test_predict_pose_matches_reference():
    frame, traj = EcefFrame(), EcefTrajectory(FigureEightTrajectory())
    rec = simulate_imu(traj, frame, 200.0, 1.0)
    s0 = traj.state_at(0.0)
    a = Propagator(frame, NOISE, backend="reference").predict_pose(s0, rec.t, rec.omega_m, rec.accel_m, 0.9012)
    b = Propagator(frame, NOISE, backend="numba").predict_pose(s0, rec.t, rec.omega_m, rec.accel_m, 0.9012)
    assert np.abs(a.p - b.p).max() / np.abs(a.p).max() <= TOL
    assert np.abs(a.q - b.q).max() <= TOL and a.t == b.t


def test_unsupported_options_fall_back_or_raise():
    frame = LocalFrame()
    prop = Propagator(frame, NOISE, integrator="quat1")
    assert prop._fast_params() is False  # auto: reference loop
    with pytest.raises(ValueError, match="does not support"):
        Propagator(frame, NOISE, integrator="quat1", backend="numba")._fast_params()
    with pytest.raises(ValueError, match="unknown backend"):
        Propagator(frame, NOISE, backend="cuda")


def test_import_eskf_does_not_import_numba():
    code = "import sys, eskf; assert 'numba' not in sys.modules, 'numba imported'; print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
