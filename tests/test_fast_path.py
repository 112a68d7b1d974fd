"""The compiled propagation kernel (eskf._kernels.propagation) reproduces the reference loop.

Fast path vs ``backend="reference"`` (expm + Van Loan + the same integrators), ≤ 1e-9 relative in
the state and in P (each element scaled by sqrt(P_ii P_jj)), on local and ECEF/WGS-84 runs, the
three sample models, with clones and duplicate stamps; plus ``import eskf`` must not import numba.

The local frame with ``phi="expm"`` runs the closed-form kernel (``_run_local``): its Φ and Qd are
checked against ``discretize`` (scipy Van Loan) directly, including ω = 0, |ω|Δt up to 2 and the
sub-step split beyond; whole propagations with P0 = 0, a large P0, |ω| up to ~6.8 rad/s and
Δt = 0.1 s and 0.5 s against the reference and against the generic kernel (``_run_generic``).
"""

from __future__ import annotations

import logging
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
    NominalState,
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


@pytest.mark.parametrize("integrator", ["euler", "midpoint", "trapezoid"])
def test_local_closed_form_kernel_other_integrators(integrator):
    """phi="expm" in a local frame: the closed-form kernel with its own scalar step (_step_local)."""
    _compare(LocalFrame(), FigureEightTrajectory(), 2.0, integrator=integrator)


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
    from eskf._kernels import propagation as _fast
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
    from eskf._kernels import propagation as _fast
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


@pytest.mark.parametrize("case", ["one_call", "generic", "reference"])
def test_position_block_history(case):
    """``return_history="pp"`` gives the position blocks of the full history (and no full blocks)."""
    frame, traj = LocalFrame(), FigureEightTrajectory()
    rec = simulate_imu(traj, frame, 200.0, 0.5)
    s0 = traj.state_at(0.0)
    phi = "taylor6" if case == "generic" else "expm"  # a truncated Φ: the generic kernel, not the one call
    prop = Propagator(frame, NOISE, phi=phi, backend="reference" if case == "reference" else "numba")
    fast = prop._fast_params()
    assert (fast is False) == (case == "reference") and prop._call == (case == "one_call")
    full, pp = (prop.propagate(s0, _P0(), rec.t, rec.omega_m, rec.accel_m, return_history=m).history
                for m in ("full", "pp"))
    assert pp.P is None and pp.P_pp.shape == (full.t.shape[0], 3, 3)
    assert np.array_equal(pp.P_pp, full.P[:, 12:15, 12:15]) and np.array_equal(full.P_pp, pp.P_pp)
    assert np.array_equal(pp.P_diag, full.P_diag) and np.array_equal(pp.p, full.p)
    assert prop.propagate(s0, _P0(), rec.t, rec.omega_m, rec.accel_m, return_history="diag").history.P_pp is None
    with pytest.raises(ValueError, match="return_history"):
        prop.propagate(s0, _P0(), rec.t, rec.omega_m, rec.accel_m, return_history="position")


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


# ------------------------------------------------------- one compiled call per propagation
def _vio_inputs(K=30, n=12, dup=False):
    frame, traj = LocalFrame(), FigureEightTrajectory()
    rec = simulate_imu(traj, frame, 200.0, 1.0)
    s0 = traj.state_at(0.0).replace(bg=np.array([1e-3, -2e-3, 5e-4]), ba=np.array([0.02, -0.01, 0.03]))
    P = _P0()
    for _ in range(K):
        P, _ = augment_clone(s0, P)
    t, w, a = rec.t[:n], rec.omega_m[:n], rec.accel_m[:n]
    if dup:
        idx = np.sort(np.r_[np.arange(n), [3, 4, 4]])
        t, w, a = t[idx], w[idx], a[idx]
    return frame, s0, P, t, w, a, rec.t[n - 2] + 0.002


def _same_result(r, f):
    d = np.sqrt(np.diag(r.P))
    assert (np.abs(f.P - r.P) / np.outer(d, d)).max() <= TOL
    assert np.array_equal(f.P, f.P.T)
    assert np.abs(f.Phi - r.Phi).max() <= TOL * np.abs(r.Phi).max()
    dq = np.sqrt(np.diag(r.P)[:15])
    assert (np.abs(f.Qd - r.Qd) / np.outer(dq, dq)).max() <= TOL
    for name in ("q", "v", "p", "bg", "ba"):
        want = getattr(r.state, name)
        assert np.abs(getattr(f.state, name) - want).max() <= TOL * max(1.0, np.abs(want).max()), name
    assert f.state.t == r.state.t
    for name in ("n_samples_used", "n_steps", "n_duplicates", "n_gaps", "max_dt"):
        assert getattr(f, name) == getattr(r, name), name
    assert f.health.psd == r.health.psd and f.health.negative_diagonal == r.health.negative_diagonal


@pytest.mark.parametrize("K", [0, 3, 30])
@pytest.mark.parametrize("history", [False, "diag", "full"])
def test_single_call_matches_reference(K, history):
    frame, s0, P, t, w, a, t_end = _vio_inputs(K)
    fast = Propagator(frame, NOISE)
    ref = Propagator(frame, NOISE, backend="reference")
    f = fast.propagate(s0, P, t, w, a, t_end=t_end, return_history=history)
    assert fast._call is True  # the one-call path ran
    r = ref.propagate(s0, P, t, w, a, t_end=t_end, return_history=history)
    _same_result(r, f)
    assert f.P.shape == P.shape and f.Phi.shape == (15, 15) and f.Qd.shape == (15, 15)
    if not history:
        assert f.history is None
        return
    hr, hf = r.history, f.history
    assert np.array_equal(hf.t, hr.t)
    for name in ("q", "v", "p", "bg", "ba"):
        assert np.abs(getattr(hf, name) - getattr(hr, name)).max() <= 1e-9 * max(1.0, np.abs(getattr(hr, name)).max())
    d = np.sqrt(hr.P_diag)
    assert (np.abs(hf.P_diag - hr.P_diag) / (d * d)).max() <= TOL
    if history == "full":
        dd = d[:, :, None] * d[:, None, :]
        assert (np.abs(hf.P - hr.P) / dd).max() <= TOL
    else:
        assert hf.P is None


def test_single_call_inputs_not_modified_and_noncontiguous():
    frame, s0, P, t, w, a, t_end = _vio_inputs(3)
    P_in, t_in = P.copy(), t.copy()
    prop = Propagator(frame, NOISE)
    f = prop.propagate(s0, P, t, w, a, t_end=t_end)
    assert np.array_equal(P, P_in) and np.array_equal(t, t_in)
    # a non-contiguous view of P and Fortran-ordered samples give the same numbers
    big = np.zeros((2 * P.shape[0], 2 * P.shape[0]))
    big[::2, ::2] = P
    g = prop.propagate(s0, big[::2, ::2], t, np.asfortranarray(w), np.asfortranarray(a), t_end=t_end)
    assert np.array_equal(f.P, g.P) and np.array_equal(f.state.q, g.state.q)
    # t_end defaults to the last sample
    r = Propagator(frame, NOISE, backend="reference").propagate(s0, P, t, w, a)
    _same_result(r, prop.propagate(s0, P, t, w, a))


def test_single_call_duplicates_and_errors():
    from eskf.errors import CoverageError, TimestampError

    frame, s0, P, t, w, a, t_end = _vio_inputs(3, dup=True)
    fast, ref = Propagator(frame, NOISE), Propagator(frame, NOISE, backend="reference")
    f = fast.propagate(s0, P, t, w, a, t_end=t_end)
    assert f.n_duplicates == 3
    _same_result(ref.propagate(s0, P, t, w, a, t_end=t_end), f)
    # errors: same type and message as the reference
    tb = t.copy()
    tb[6] = tb[5] - 1e-3
    wn = w.copy()
    wn[4, 1] = np.nan
    cases = [
        ((s0, P, tb, w, a), {"t_end": t_end}, TimestampError),
        ((s0, P, t, wn, a), {"t_end": t_end}, TimestampError),
        ((s0, P, t, w, a), {"t_end": t[-1] + 1.0}, CoverageError),
        ((s0, P, t, w, a), {"t_end": s0.t - 1.0}, CoverageError),
        ((s0, P, t[:0], w[:0], a[:0]), {}, CoverageError),
        ((s0, P, t, w[:-1], a), {}, ValueError),
    ]
    for args, kw, exc in cases:
        msgs = []
        for prop in (ref, fast):
            with pytest.raises(exc) as info:
                prop.propagate(*args, **kw)
            msgs.append(str(info.value))
        assert msgs[0] == msgs[1], msgs
        assert "np.float64" not in msgs[0], msgs  # stamps printed as numbers (numpy >= 2 reprs)
    for prop in (ref, fast):  # predict_pose raises the same
        with pytest.raises(TimestampError, match="earlier than sample 5"):
            prop.predict_pose(s0, tb, w, a, t_end)


class _Records(logging.Handler):
    """Collects the "eskf" logger's records (independent of caplog and of the logger's propagation)."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.records = []

    def emit(self, record):
        self.records.append(record)

    def clear(self):
        self.records = []


@pytest.fixture
def eskf_log():
    h = _Records()
    log = logging.getLogger("eskf")
    log.addHandler(h)
    level = log.level
    log.setLevel(logging.DEBUG)
    yield h
    log.removeHandler(h)
    log.setLevel(level)


@pytest.mark.parametrize("policy", ["warn", "error", "ignore"])
def test_single_call_gaps(policy, eskf_log):
    from eskf.errors import TimestampError

    caplog = eskf_log

    frame, s0, P, t, w, a, t_end = _vio_inputs(3, n=20)
    keep = np.r_[0:6, 9:12, 15:20]  # two gaps, the second the longest
    t, w, a = t[keep], w[keep], a[keep]
    out = {}
    for backend in ("reference", "numba"):
        prop = Propagator(frame, NOISE, gap_threshold=0.012, gap_policy=policy, backend=backend)
        caplog.clear()
        if policy == "error":
            with pytest.raises(TimestampError) as info:
                prop.propagate(s0, P, t, w, a, t_end=t[-3])
            out[backend] = str(info.value)
            with pytest.raises(TimestampError):
                prop.predict_pose(s0, t, w, a, t[-3])
        else:
            res = prop.propagate(s0, P, t, w, a, t_end=t[-3])
            out[backend] = (res.n_gaps, res.max_dt, [r.getMessage() for r in caplog.records])
    assert out["reference"] == out["numba"]
    if policy == "warn":
        assert out["numba"][0] == 2 and len(out["numba"][2]) == 1 and "2 IMU gap(s)" in out["numba"][2][0]


def test_single_call_non_psd_health(eskf_log):
    caplog = eskf_log
    frame, s0, P, t, w, a, t_end = _vio_inputs(3)
    P = P.copy()
    P[12, 12] = -1e-2  # a negative variance: not PSD
    res = {}
    for backend in ("reference", "numba"):
        caplog.clear()
        # the input check rejects such a P (tests/test_library_errors.py); without it (check_P=False,
        # an owner's own covariance) the health report is what both backends must agree on
        r = Propagator(frame, NOISE, backend=backend).propagate(s0, P, t, w, a, t_end=t_end, check_P=False)
        res[backend] = (r.health, [x.getMessage() for x in caplog.records])
    (hr, mr), (hf, mf) = res["reference"], res["numba"]
    assert not hf.psd and not hf.ok and hf.negative_diagonal == hr.negative_diagonal == (12,)
    assert abs(hf.min_eigenvalue - hr.min_eigenvalue) <= 1e-9 * abs(hr.min_eigenvalue)
    assert len(mf) == len(mr) == 1 and mf[0].split(":")[0] == mr[0].split(":")[0]
    # NaN in P: reported as before
    P[0, 0] = np.nan
    hs = [Propagator(frame, NOISE, backend=b).propagate(s0, P, t, w, a, t_end=t_end, check_P=False).health
          for b in ("reference", "numba")]
    assert not hs[1].psd and hs[0].negative_diagonal == hs[1].negative_diagonal


def test_single_call_predict_pose_local():
    frame, s0, P, t, w, a, t_end = _vio_inputs(0, n=40)
    r = Propagator(frame, NOISE, backend="reference").predict_pose(s0, t, w, a, t_end)
    prop = Propagator(frame, NOISE)
    f = prop.predict_pose(s0, t, w, a, t_end)
    assert np.abs(f.p - r.p).max() <= TOL * max(1.0, np.abs(r.p).max())
    assert np.abs(f.q - r.q).max() <= TOL and np.abs(f.v - r.v).max() <= TOL * max(1.0, np.abs(r.v).max())
    assert f.t == r.t and np.array_equal(f.bg, s0.bg)
    # and equal to the propagated state (same compiled rk4 step)
    g = prop.propagate(s0, P[:15, :15], t, w, a, t_end=t_end).state
    assert np.abs(f.p - g.p).max() <= 1e-12 * max(1.0, np.abs(g.p).max())


@pytest.mark.parametrize(
    "kw",
    [{"sample_model": "linear"}, {"sample_model": "hold"}, {"integrator": "euler"}, {"integrator": "midpoint"},
     {"integrator": "trapezoid"}, {"extrapolation_limit": 0.02}],
)
def test_single_call_options(kw):
    frame, s0, P, t, w, a, t_end = _vio_inputs(2, n=15)
    if "extrapolation_limit" in kw:
        t_end = t[-1] + 0.01
    fast = Propagator(frame, NOISE, **kw)
    f = fast.propagate(s0, P, t, w, a, t_end=t_end, return_history="diag")
    assert fast._call is True
    _same_result(Propagator(frame, NOISE, backend="reference", **kw).propagate(s0, P, t, w, a, t_end=t_end), f)


def test_single_call_short_calls_and_one_signature():
    from eskf._kernels import call as _fast_call

    frame, s0, P, t, w, a, _ = _vio_inputs(2, n=15)
    s0 = s0.replace(t=float(t[3]))
    fast, ref = Propagator(frame, NOISE), Propagator(frame, NOISE, backend="reference")
    cases = [
        ((s0, P, t, w, a), {"t_end": s0.t}),  # no interval: Φ = I, Qd = 0
        ((s0, P, t[2:5], w[2:5], a[2:5]), {"t_end": t[4]}),  # three samples: linear
        ((s0, P, t[3:4], w[3:4], a[3:4]), {"t_end": t[3] + 0.005, "extrapolation_limit": 0.01}),  # one sample
    ]
    for args, kw in cases:
        f, r = fast.propagate(*args, **kw), ref.propagate(*args, **kw)
        _same_result(r, f)
    assert np.array_equal(fast.propagate(*cases[0][0], **cases[0][1]).Phi, np.eye(15))
    # read-only and non-contiguous inputs are copied: one compiled signature
    Pr, tr = P.copy(), t.copy()
    Pr.setflags(write=False)
    tr.setflags(write=False)
    fast.propagate(s0, Pr, tr, w, a)
    fast.propagate(s0, P[:15, :15], t, w[:, :], a, return_history="full")
    fast.predict_pose(s0, tr, w, a, t[-1])
    assert len(_fast_call.propagate_call.signatures) == 1
    assert len(_fast_call.predict_call.signatures) == 1


@pytest.mark.parametrize("backend", ["auto", "reference"])
@pytest.mark.parametrize("n", [12, 60])
@pytest.mark.parametrize("K", [0, 5])
def test_out_in_place_and_into_buffer(backend, n, K):
    """``out=P`` updates in place (clone block untouched), ``out=buf`` fills buf: both equal the default."""
    frame, s0, P, t, w, a, t_end = _vio_inputs(K, n=n)
    prop = Propagator(frame, NOISE, backend=backend)
    want = prop.propagate(s0, P, t, w, a, t_end=t_end)
    buf = np.full_like(P, np.nan)
    r_buf = prop.propagate(s0, P, t, w, a, t_end=t_end, out=buf)
    assert r_buf.P is buf
    assert np.array_equal(buf, want.P)
    Pi = P.copy()
    r_in = prop.propagate(s0, Pi, t, w, a, t_end=t_end, out=Pi)
    assert r_in.P is Pi
    assert np.array_equal(Pi, want.P)
    assert np.array_equal(Pi[15:, 15:], P[15:, 15:])
    assert np.array_equal(r_in.Phi, want.Phi) and np.array_equal(r_in.Qd, want.Qd)


@pytest.mark.parametrize("backend", ["auto", "reference"])
def test_qd_is_the_accumulated_noise_and_independent_of_later_changes_to_P(backend):
    """``Qd`` (formed on first access on the compiled path) is ``P_II(t_end) − Φ P_II(t0) Φᵀ`` of the
    call, symmetric, cached, and not affected by a later in-place change of ``P`` (a Filter update)."""
    frame, s0, P, t, w, a, t_end = _vio_inputs(3, n=30)
    prop = Propagator(frame, NOISE, backend=backend)
    Pi = P.copy()
    r = prop.propagate(s0, Pi, t, w, a, t_end=t_end, out=Pi)
    want = Pi[:15, :15] - r.Phi @ P[:15, :15] @ r.Phi.T
    want = 0.5 * (want + want.T)
    Pi[:] = np.eye(Pi.shape[0])  # e.g. an update written in place afterwards
    Qd = r.Qd
    assert Qd is r.Qd
    assert np.array_equal(Qd, Qd.T)
    assert np.abs(Qd - want).max() <= 1e-12 * np.abs(want).max()
    assert np.linalg.eigvalsh(Qd).min() > -1e-12 * np.abs(Qd).max()
    # one step from the same state: Qd equals the single-interval discretisation's noise
    one = prop.propagate(s0, P[:15, :15], t[:2], w[:2], a[:2], t_end=t[1])
    ref = Propagator(frame, NOISE, backend="reference").propagate(s0, P[:15, :15], t[:2], w[:2], a[:2], t_end=t[1])
    assert np.abs(one.Qd - ref.Qd).max() <= 1e-9 * np.abs(ref.Qd).max()


def test_out_rejected_and_untouched_on_error():
    frame, s0, P, t, w, a, t_end = _vio_inputs(2)
    prop = Propagator(frame, NOISE)
    for bad, msg in [
        (np.zeros((P.shape[0], P.shape[0] + 1)), "shape"),
        (np.zeros(P.shape, dtype=np.float32), "float64"),
        (np.asfortranarray(np.zeros(P.shape)), "C-contiguous"),
        (np.zeros(P.shape).T.copy()[:, :].T, "C-contiguous"),
    ]:
        with pytest.raises(ValueError, match=msg):
            prop.propagate(s0, P, t, w, a, t_end=t_end, out=bad)
    ro = P.copy()
    ro.setflags(write=False)
    with pytest.raises(ValueError, match="writable"):
        prop.propagate(s0, ro, t, w, a, t_end=t_end, out=ro)
    Pi = P.copy()
    with pytest.raises(Exception, match="before"):  # target before the state: nothing written
        prop.propagate(s0, Pi, t, w, a, t_end=s0.t - 1.0, out=Pi)
    assert np.array_equal(Pi, P)


@pytest.mark.parametrize("backend", ["numba", "reference"])
def test_output_quaternion_has_the_canonical_sign(backend):
    """A spin past 2π flips q4 negative mid-way: the propagated (and predicted) q has q4 >= 0 and is
    the analytic rotation; the compiled call writes the sign itself (NominalState._packed trusts it)."""
    rate, wz = 200.0, 2.0
    t = np.arange(0.0, 2.5 + 1e-9, 1.0 / rate)  # 5 rad about z: q4 = cos(2.5) < 0 before the flip
    w = np.tile([0.0, 0.0, wz], (t.size, 1))
    a = np.tile([0.0, 0.0, 9.81], (t.size, 1))  # at rest against gravity, spinning
    prop = Propagator(LocalFrame(), NOISE, backend=backend)
    s0 = NominalState.identity()
    for te in (2.5, 1.2):
        r = prop.propagate(s0, np.eye(15) * 1e-6, t, w, a, t_end=te)
        q_pred = prop.predict_pose(s0, t, w, a, te).q
        ang = wz * te  # body rotated by +ang about z: C(q_IG) = Rz(ang)ᵀ, JPL q_IG = [sin(ang/2) z, cos(ang/2)]
        q_true = np.array([0.0, 0.0, np.sin(ang / 2), np.cos(ang / 2)])
        q_true = q_true if q_true[3] >= 0 else -q_true
        for q in (r.state.q, q_pred):
            assert q[3] >= 0.0
            np.testing.assert_allclose(q, q_true, atol=1e-9)


def test_call_cache_is_keyed_on_the_kernel_modules_too():
    """numba keys a cache by its function's own file; eskf._kernels.call compiles in the kernels of
    eskf._kernels.propagation and eskf._kernels.prep, so its cache index must carry their stamps as well (an edit of
    the kernel alone would otherwise reload the old kernel from the cache)."""
    import pickle

    from eskf._kernels import call as _fast_call

    cache_file = getattr(getattr(_fast_call.propagate_call, "_cache", None), "_cache_file", None)
    if cache_file is None or not hasattr(cache_file, "_source_stamp"):
        pytest.skip("this numba's cache internals differ (the module leaves numba's behaviour as it is)")
    own, callees = cache_file._source_stamp
    assert callees == _fast_call._callee_stamp() and len(callees) == 2
    frame, s0, P, t, w, a, t_end = _vio_inputs(0)
    Propagator(frame, NOISE).propagate(s0, P, t, w, a, t_end=t_end)  # compiled or loaded: index on disk
    with open(cache_file._index_path, "rb") as fh:
        pickle.load(fh)  # numba's version
        stamp, overloads = pickle.loads(fh.read())
    assert stamp == (own, callees) and overloads
