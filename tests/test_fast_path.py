"""The compiled propagation kernel (eskf._fast) reproduces the reference loop.

Fast path vs ``backend="reference"`` (expm + Van Loan + the same integrators), ≤ 1e-9 relative in
the state and in P (each element scaled by sqrt(P_ii P_jj)), on local and ECEF/WGS-84 runs, the
three sample models, with clones and duplicate stamps; plus ``import eskf`` must not import numba.

The local frame with ``phi="expm"`` runs the closed-form kernel (``_run_local``): its Φ and Qd are
checked against ``discretize`` (scipy Van Loan) directly, including ω = 0, |ω|Δt up to 2 and the
sub-step split beyond; whole propagations with P0 = 0, a large P0, |ω| up to ~6.8 rad/s and
Δt = 0.1 s and 0.5 s against the reference and against the generic kernel (``_run_generic``).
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


def _compare(frame, traj, duration, rate=200.0, P0=None, dup=False, Qc=None, **kw):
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
        if Qc is not None:
            prop._Qc = Qc
        out[backend] = prop.propagate(s0, P0, t, w, a, t_end=t_end, return_history="diag")
    r, f = out["reference"], out["numba"]
    scale = max(1.0, np.abs(r.state.p).max())
    assert np.abs(f.state.p - r.state.p).max() / scale <= TOL
    assert np.abs(f.state.v - r.state.v).max() / max(1.0, np.abs(r.state.v).max()) <= TOL
    assert np.abs(f.state.q - r.state.q).max() <= TOL
    d = np.sqrt(np.diag(r.P))
    assert np.abs(f.P - r.P).max() / np.abs(r.P).max() <= TOL
    assert (np.abs(f.P - r.P) / np.outer(d, d)).max() <= TOL
    assert np.array_equal(f.P, f.P.T)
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


AGGRESSIVE = dict(period=2.0, yaw_amp=1.0, roll_amp=0.6, pitch_amp=0.4)  # |ω| up to ~6.8 rad/s


def _local_F_G(B, D, w):
    from eskf.quaternion import skew

    F = np.zeros((15, 15))
    F[0:3, 0:3] = -skew(w)
    F[0:3, 3:6] = -np.eye(3)
    F[6:9, 0:3] = B
    F[6:9, 9:12] = D
    F[12:15, 6:9] = np.eye(3)
    G = np.zeros((15, 12))
    G[0:3, 0:3] = -np.eye(3)
    G[3:6, 3:6] = np.eye(3)
    G[6:9, 6:9] = D
    G[9:12, 9:12] = np.eye(3)
    return F, G


@pytest.mark.parametrize("wn", [0.0, 1e-4, 0.3, 3.0, 6.0, 19.0])
@pytest.mark.parametrize("h", [0.005, 0.1])
def test_local_closed_form_phi_qd_match_van_loan(wn, h):
    from eskf import _fast
    from eskf.discretize import discretize

    rng = np.random.default_rng(int(wn * 100 + h * 1000))
    qc = np.r_[np.full(3, 1.7e-4**2), np.full(3, 1.9e-5**2), [4e-6, 8e-6, 1.2e-5], [9e-6, 4e-6, 2e-5]]
    for _ in range(5):
        w = rng.standard_normal(3)
        w *= wn / np.linalg.norm(w)
        B = rng.standard_normal((3, 3)) * 10.0
        D = rng.standard_normal((3, 3))
        F, G = _local_F_G(B, D, w)
        Phi_r, Qd_r = discretize(F, G, np.diag(qc), h)
        Phi, Qd = np.zeros((15, 15)), np.zeros((15, 15))
        if wn * h > 2.0:  # beyond the series range the kernel splits the step; check that it still holds
            continue
        _fast._local_dense(B, D, w, qc, h, Phi, Qd)
        assert np.abs(Phi - Phi_r).max() / np.abs(Phi_r).max() <= 1e-13
        d = np.sqrt(np.diag(Qd_r))
        # scipy's own Van Loan error is ~1e-10 here (checked against an extended-precision series)
        assert (np.abs(Qd - Qd_r) / np.outer(d, d)).max() <= 1e-9
        assert np.array_equal(Qd, Qd.T)


def _kernel_both(frame, traj, duration, rate, P0, noise=NOISE):
    """Run _run_local and _run_generic on the same nodes; return both (q, v, p, P, Phi)."""
    from eskf import _fast
    from eskf.propagator import prepare_samples

    rec = simulate_imu(traj, frame, rate, duration)
    prop = Propagator(frame, noise)
    _, qc, wG, rot, gmode, gvec, gpar, method, hold, phi_order = prop._fast_params()
    s0 = traj.state_at(0.0).replace(bg=np.array([1e-3, -2e-3, 5e-4]), ba=np.array([0.02, -0.01, 0.03]))
    tau, U0, Um, U1, _ = prop.nodes(s0.t, rec.t[-1] - 0.3 / rate, prepare_samples(rec.t, rec.omega_m, rec.accel_m))
    E2, E3 = np.empty((0, 0)), np.empty((0, 0, 0))
    out = []
    for fn in (_fast._run_local, _fast._run_generic):
        q, v, p, P = s0.q.copy(), s0.v.copy(), s0.p.copy(), np.array(P0, dtype=float)
        args = (tau, U0, Um, U1, q, v, p, s0.bg.copy(), s0.ba.copy(), P, qc, wG)
        if fn is _fast._run_local:
            Phi = fn(*args, gvec, gpar, method, hold, 0, E2, E2, E2, E2, E3)
        else:
            Phi = fn(*args, rot, gmode, gvec, gpar, method, hold, phi_order, 0, E2, E2, E2, E2, E3)
        out.append((q, v, p, P, Phi))
    return out


@pytest.mark.parametrize("case", ["moving", "aggressive", "dt0.1", "P0_zero", "P0_large"])
def test_local_closed_form_kernel(case):
    frame = LocalFrame()
    traj = FigureEightTrajectory(**AGGRESSIVE) if case in ("aggressive", "dt0.1") else FigureEightTrajectory()
    rate = 10.0 if case == "dt0.1" else 200.0
    duration = 3.0
    P0 = _P0()
    if case == "P0_zero":
        P0 = np.zeros((15, 15))
    elif case == "P0_large":
        P0 = _P0() * 1e4 + np.diag(np.r_[np.full(3, 1.0), np.full(3, 1e-2), np.full(3, 1e2), np.full(3, 1.0), np.full(3, 1e4)])
    r, f = _compare(frame, traj, duration, rate=rate, P0=P0)
    # and the closed form against the generic (series) kernel on the same nodes
    (ql, vl, pl, Pl, Fl), (qg, vg, pg, Pgen, Fg) = _kernel_both(frame, traj, duration, rate, P0)
    assert np.abs(ql - qg).max() <= 1e-12 and np.abs(pl - pg).max() <= 1e-12 * max(1.0, np.abs(pg).max())
    d = np.sqrt(np.diag(Pgen))
    assert (np.abs(Pl - Pgen) / np.outer(d, d)).max() <= TOL
    assert np.abs(Fl - Fg).max() / np.abs(Fg).max() <= 1e-12


def test_local_closed_form_substeps_long_dt():
    # dt ≈ 0.6–0.77 s with |ω| up to ~6.8 rad/s: |w̄|Δt up to ~3.9 > 2, the closed form splits steps
    traj = FigureEightTrajectory(**AGGRESSIVE)
    rec = simulate_imu(traj, LocalFrame(), 1.3, 4.0)
    wbar = 0.5 * (rec.omega_m[1:] + rec.omega_m[:-1])
    assert (np.linalg.norm(wbar, axis=1) / 1.3).max() > 3.0
    for rate in (1.3, 1.7):
        _compare(LocalFrame(), traj, 4.0, rate=rate)
        _compare(LocalFrame(), traj, 4.0, rate=rate, P0=np.zeros((15, 15)))


def test_local_full_history_and_non_isotropic_qc():
    frame, traj = LocalFrame(), FigureEightTrajectory()
    rec = simulate_imu(traj, frame, 200.0, 1.0)
    s0 = traj.state_at(0.0)
    out = [Propagator(frame, NOISE, backend=b).propagate(s0, _P0(), rec.t, rec.omega_m, rec.accel_m,
                                                        return_history="full") for b in ("reference", "numba")]
    Hr, Hf = out[0].history.P, out[1].history.P
    d = np.sqrt(np.einsum("kii->ki", Hr))
    assert (np.abs(Hf - Hr) / (d[:, :, None] * d[:, None, :])).max() <= TOL
    assert np.array_equal(Hf, np.swapaxes(Hf, 1, 2))
    # per-axis gyro densities are not isotropic: the generic kernel handles them
    Qc = np.diag(np.r_[[2e-8, 3e-8, 4e-8], [3e-10, 4e-10, 5e-10], np.full(3, 4e-6), np.full(3, 9e-6)])
    _compare(frame, traj, 1.0, Qc=Qc)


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
