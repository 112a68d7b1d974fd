"""The compiled update of eskf._kernels.filter against the numpy update it replaces, and its error paths.

``Filter.update`` with the ``"cholesky"`` form runs :func:`eskf._kernels.filter.update_call`; a
propagator with ``backend="reference"`` keeps the numpy path (``eskf.update.innovation``,
``apply_update``, ``exp_times``, ``reset_attitudes``), which is the reference here. Small, seeded.
"""

from __future__ import annotations

import numpy as np
import pytest

from eskf import ClonePose, ImuNoise, LocalFrame, Measurement, NominalState, Propagator
from eskf.errors import CovarianceError, MeasurementError, NonFiniteError
from eskf.filter import Filter

pytest.importorskip("numba")

NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)


def _spd(rng, n, scale=1e-2):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + np.eye(n))


def _pair(rng, K=6, drop=(1, 3)):
    """Two filters on the same window, compiled and numpy update; clones ``drop`` marginalised first
    so that the slot table has gaps (free slots inside, logical rows not physical rows)."""
    state = NominalState(q=rng.normal(size=4), bg=rng.normal(size=3) * 1e-3, v=rng.normal(size=3),
                         ba=rng.normal(size=3) * 1e-2, p=rng.normal(size=3), t=2.0)
    clones = [ClonePose(t=0.5 + 0.1 * k, q=rng.normal(size=4), p=rng.normal(size=3)) for k in range(K)]
    P = _spd(rng, 15 + 6 * K)
    fast = Filter(Propagator(LocalFrame(), NOISE), state, P, clones, max_clones=None)
    ref = Filter(Propagator(LocalFrame(), NOISE, backend="reference"), state, P, clones, max_clones=None)
    assert fast._compiled_update() is not None and ref._compiled_update() is None
    for k in sorted(drop, reverse=True):
        fast.marginalize(k)
        ref.marginalize(k)
    assert not fast._cov.is_compact()
    return fast, ref


def _measurement(rng, filt, m=9, blocks=("theta", "v", "clone0", "clone-1.p", "clone1.theta")):
    H = {}
    for name in blocks:
        size = 6 if name.startswith("clone") and "." not in name else 3
        H[name] = rng.normal(size=(m, size))
    R = _spd(rng, m, 1e-3)  # not diagonal: the kernel's Cholesky check of R
    return Measurement(rng.normal(size=m) * 1e-2, H, R, name="test")


def _assert_same(fast, ref, rf, rr):
    A, B = fast._cov.logical(), ref._cov.logical()
    d = np.sqrt(np.outer(np.diag(B), np.diag(B)))
    assert np.abs((A - B) / d).max() < 1e-12
    np.testing.assert_array_equal(fast._cov.array, fast._cov.array.T)  # exactly symmetric
    N = fast._cov.array.shape[0]
    free = np.setdiff1d(np.arange(N), fast._cov.index())
    assert not fast._cov.array[free].any()  # free slots stay zero
    np.testing.assert_allclose(rf.dx, rr.dx, rtol=1e-12, atol=1e-12 * np.abs(rr.dx).max())
    assert rf.nis == pytest.approx(rr.nis, rel=1e-12)
    if hasattr(rr, "S"):
        np.testing.assert_allclose(rf.S, rr.S, rtol=1e-12, atol=1e-12 * np.abs(rr.S).max())
    np.testing.assert_allclose(fast.state.to_vector(), ref.state.to_vector(), rtol=0, atol=1e-15)
    for a, b in zip(fast.clones, ref.clones, strict=True):
        np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-15)
        np.testing.assert_allclose(a.p, b.p, rtol=0, atol=1e-15)
        assert a.q[3] >= 0.0 and abs(np.linalg.norm(a.q) - 1.0) < 1e-15
    assert fast.state.q[3] >= 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_update_equals_the_numpy_update(seed):
    """Through a slot table with gaps, blocks on the IMU and on clones (overlapping ones added), a
    full-width H and a list of measurements: covariance, correction, NIS, S, state and clones."""
    rng = np.random.default_rng(seed)
    fast, ref = _pair(rng)
    meas = _measurement(rng, fast)
    _assert_same(fast, ref, fast.update(meas), ref.update(meas))
    full = rng.normal(size=(5, fast.dim))
    full[:, 3:9] = 0.0  # untouched columns
    meas = Measurement(rng.normal(size=5) * 1e-2, full, np.eye(5) * 1e-3)
    _assert_same(fast, ref, fast.update(meas), ref.update(meas))
    many = [_measurement(rng, fast, m=4, blocks=(b,)) for b in ("clone0", "clone2", "p")]
    sf, sr = fast.update(many, chi2_probability=0.999), ref.update(many, chi2_probability=0.999)
    assert [x.gated for x in sf.results] == [x.gated for x in sr.results]
    for a, b in zip(sf.results, sr.results, strict=True):
        assert a.nis == pytest.approx(b.nis, rel=1e-12)
        np.testing.assert_allclose(a.S, b.S, rtol=1e-12, atol=1e-12 * np.abs(b.S).max())
    _assert_same(fast, ref, sf, sr)


def test_compiled_gate_and_an_empty_jacobian():
    """A χ²-gated measurement changes nothing (same NIS as the numpy path); H touching no state:
    S = R, nothing changes but the renormalised quaternions."""
    rng = np.random.default_rng(5)
    fast, ref = _pair(rng)
    before = fast._cov.array.copy()
    wild = Measurement(np.full(3, 5.0), {"clone-1.p": np.eye(3)}, np.eye(3) * 1e-4, name="wild")
    rf, rr = fast.update(wild, chi2_probability=0.99), ref.update(wild, chi2_probability=0.99)
    np.testing.assert_allclose(rf.S, rr.S, rtol=1e-12)
    assert rf.gated and rr.gated and not rf.accepted
    assert rf.nis == pytest.approx(rr.nis, rel=1e-12)
    np.testing.assert_array_equal(fast._cov.array, before)
    assert fast.counters.gated == 1
    r, R = np.array([0.3, -0.2]), np.diag([0.04, 0.09])
    res = fast.update(Measurement(r, {}, R))
    assert res.accepted and res.nis == pytest.approx(0.3**2 / 0.04 + 0.2**2 / 0.09)
    np.testing.assert_array_equal(res.dx, np.zeros(fast.dim))
    np.testing.assert_array_equal(fast._cov.array, before)


@pytest.mark.parametrize("kind", ["residual", "H", "R not PD", "R asymmetric", "S not PD", "P inf"])
def test_compiled_update_errors_leave_the_filter_unchanged(kind):
    """Bad input raises the numpy path's error (class and message); nothing of the filter changes."""
    rng = np.random.default_rng(9)
    fast, ref = _pair(rng)
    meas = _measurement(rng, fast, m=3, blocks=("clone0",))
    r, H, R = meas.residual.copy(), dict(meas.H), meas.R.copy()
    err, words = MeasurementError, None
    if kind == "residual":
        r[1] = np.nan
        words = r"residual\[1\]"
    elif kind == "H":
        H["clone0"] = H["clone0"].copy()
        H["clone0"][2, 4] = np.inf
        err, words = MeasurementError, r"H\[2, "
    elif kind == "R not PD":
        R = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) * 1e-3
        err, words = CovarianceError, "R is not positive definite"
    elif kind == "R asymmetric":
        R[0, 1] += 1e-3
        err, words = CovarianceError, "R is not symmetric"
    elif kind == "S not PD":
        R = np.eye(3) * 1e-9
        H = {"clone0": np.zeros((3, 6))}
        H["clone0"][:, 3:] = np.eye(3)
        s = fast._columns("clone0.p")[0]  # make P indefinite along the clone's position
        for f in (fast, ref):
            f._cov.array[s:s + 3, s:s + 3] = -np.eye(3)
        err, words = CovarianceError, "innovation covariance"
    else:  # a non-finite cross-covariance: the correction is not finite
        i = fast._columns("v")[0]
        j = fast._columns("clone0")[0]
        fast._cov.array[i, j] = fast._cov.array[j, i] = np.inf
        err, words = NonFiniteError, "correction is not finite"
    bad = Measurement(r, H, R, name="bad")
    A, state, clones = fast._cov.array.copy(), fast.state, fast.clones
    with pytest.raises(err, match=words) as got:
        fast.update(bad)
    if kind != "P inf":  # the numpy path words the same error
        with pytest.raises(err) as want:
            ref.update(bad)
        assert str(got.value) == str(want.value)
    np.testing.assert_array_equal(fast._cov.array, A)
    assert fast.state is state and fast.clones == clones


def test_row_products_against_numpy():
    """The register-tiled products (any shape, tails of the 4 × 2 tiles) and the lower-triangular
    P − W Wᵀ through a permuted layout, exactly symmetric."""
    from eskf._kernels.filter import _abt, _subtract_wwt

    rng = np.random.default_rng(1)
    for p, q, k in [(7, 5, 3), (4, 2, 1), (13, 9, 11), (1, 1, 4), (6, 3, 0)]:
        X, Y = rng.normal(size=(p, k)), rng.normal(size=(q, k))
        out = np.full((p, q), np.nan)
        _abt(X, Y, out)
        np.testing.assert_allclose(out, X @ Y.T, rtol=1e-14, atol=1e-14)
    for n in (1, 5, 8, 11):
        W = rng.normal(size=(n, 4))
        N = n + 3
        A = _spd(rng, N)
        rows = rng.permutation(N)[:n].astype(np.int64)
        want = A.copy()
        want[np.ix_(rows, rows)] -= W @ W.T
        _subtract_wwt(A, rows, W)
        np.testing.assert_allclose(A, want, rtol=1e-14, atol=1e-14)
        np.testing.assert_array_equal(A, A.T)


@pytest.fixture(scope="module")
def rec():
    from eskf import FigureEightTrajectory, simulate_imu

    return simulate_imu(FigureEightTrajectory(), LocalFrame(), 200.0, 1.2, noise=NOISE, rng=3)


@pytest.mark.parametrize("policy", ["oldest", "manual", "callable", "unbounded"])
def test_compiled_camera_frame_equals_the_numpy_window_steps(rec, policy):
    """propagate_and_clone in one compiled call (propagation, clone into a free slot, oldest
    marginalised) and marginalize() = the propagator's call + CovarianceBuffer.add_clone / remove
    and the clone-pose shifts: same slots, table, poses and covariance (to round-off), also with
    the window policies that take the Python path, a clone at the filter time and growth."""
    P0 = np.diag(np.r_[np.full(3, 1e-5), np.full(3, 1e-6), np.full(3, 1e-3), np.full(3, 1e-4), np.full(3, 1e-4)])
    kw = {"oldest": {"max_clones": 3}, "manual": {"max_clones": 3, "window_policy": "manual"},
          "callable": {"max_clones": 3, "window_policy": lambda f: 1}, "unbounded": {"max_clones": None}}[policy]
    prop = Propagator(LocalFrame(), NOISE)
    fast = Filter(prop, rec.truth.state(0), P0, **kw)
    ref = Filter(prop, rec.truth.state(0), P0, **kw)
    ref._fast_update = None  # the numpy window steps (the propagation stays the compiled one)
    for f in (fast, ref):
        f.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    n_frames = 12 if policy == "unbounded" else 7  # unbounded: grows past the 8 spare slots
    for k in range(n_frames):
        tc = 0.04 * (k + 1) + 0.0013
        a, b = fast.propagate_and_clone(tc), ref.propagate_and_clone(tc)
        if k == 2:  # a second clone at the filter time is refused; marginalize() by index
            for f in (fast, ref):
                f.marginalize(1)
        if policy == "manual" and k % 2:
            for f in (fast, ref):
                f.trim_window()
        assert a.t == b.t
        np.testing.assert_array_equal(a.q, b.q)
        assert fast._cov.starts == ref._cov.starts and fast._cov.free == ref._cov.free
        assert fast.window == ref.window and fast.window_camera == ref.window_camera
        A, B = fast._cov.array, ref._cov.array
        assert A.shape == B.shape
        np.testing.assert_allclose(A, B, rtol=1e-13, atol=1e-13 * np.abs(B).max())
        np.testing.assert_array_equal(A, A.T)
        for x, y in zip(fast.clones, ref.clones, strict=True):
            np.testing.assert_allclose(x.q, y.q, rtol=0, atol=1e-15)
            np.testing.assert_allclose(x.p, y.p, rtol=0, atol=1e-12)
        assert fast.counters == ref.counters
    free = np.setdiff1d(np.arange(fast._cov.array.shape[0]), fast._cov.index())
    assert not fast._cov.array[free].any()
    for f in (fast, ref):  # a clone at the filter time: no propagation, the window step alone
        f.marginalize(-1)
        f.propagate_and_clone(f.t)
    np.testing.assert_allclose(fast._cov.logical(), ref._cov.logical(), rtol=1e-13, atol=1e-16)


def test_compiled_camera_frame_errors_leave_the_filter_unchanged(rec):
    """A frame the buffer does not cover raises before anything is written (table, slots, poses)."""
    from eskf import CoverageError

    prop = Propagator(LocalFrame(), NOISE)
    filt = Filter(prop, rec.truth.state(0), np.eye(15) * 1e-4, max_clones=2)
    filt.feed_imu(rec.t[:60], rec.omega_m[:60], rec.accel_m[:60])
    for k in range(3):
        filt.propagate_and_clone(0.05 * (k + 1))
    A, starts, free, clones = filt._cov.array.copy(), list(filt._cov.starts), list(filt._cov.free), filt.clones
    with pytest.raises(CoverageError):
        filt.propagate_and_clone(float(rec.t[59]) + 0.01)
    np.testing.assert_array_equal(filt._cov.array, A)
    assert filt._cov.starts == starts and filt._cov.free == free and filt.clones == clones


def test_single_sample_feeding_through_buffer_compaction_equals_bursts():
    """Hundreds of single-sample calls with camera frames in between wrap the buffer arrays (rows
    moved to the front in place): same buffer, counters and covariance as bursts."""
    from eskf import FigureEightTrajectory, simulate_imu

    rec = simulate_imu(FigureEightTrajectory(), LocalFrame(), 200.0, 3.0, noise=NOISE, rng=4)
    prop = Propagator(LocalFrame(), NOISE)
    single = Filter(prop, rec.truth.state(0), np.eye(15) * 1e-4, max_clones=4)
    burst = Filter(prop, rec.truth.state(0), np.eye(15) * 1e-4, max_clones=4)
    n = rec.t.shape[0] - 3
    step = 10
    for i in range(0, n - step, step):
        for j in range(i, i + step):
            single.feed_imu(float(rec.t[j]), rec.omega_m[j], rec.accel_m[j])
        burst.feed_imu(rec.t[i:i + step], rec.omega_m[i:i + step], rec.accel_m[i:i + step])
        tc = float(rec.t[i + step - 3]) + 1e-3
        if i > 20:
            single.propagate_and_clone(tc)
            burst.propagate_and_clone(tc)
    assert single.counters.buffered > 2 * 256  # the arrays wrapped at least twice
    assert single._bt.shape == burst._bt.shape == (256,)  # compacted in place, never grown
    for a, b in zip(single.buffer, burst.buffer, strict=True):
        np.testing.assert_array_equal(a, b)
    assert single.counters == burst.counters
    np.testing.assert_array_equal(single.P, burst.P)


def test_compiled_bisection_is_pythons():
    """frame_call's sample plan bisects as bisect_right / bisect_left (ties, ends, sub-ranges)."""
    from bisect import bisect_left, bisect_right

    from eskf._kernels.filter import _bisect

    bt = np.array([0.0, 0.1, 0.1, 0.2, 0.3, 0.3, 0.3, 0.5])
    for b0, b1 in ((0, 8), (2, 6), (3, 3), (7, 8)):
        for x in (-1.0, 0.0, 0.1, 0.15, 0.3, 0.5, 0.6):
            assert _bisect.py_func(bt, b0, b1, x, True) == bisect_right(bt.tolist(), x, b0, b1)
            assert _bisect.py_func(bt, b0, b1, x, False) == bisect_left(bt.tolist(), x, b0, b1)


def _two(rec, n=None, **kw):
    """A filter whose camera frames take frame_call (the plan compiled) and its twin on the
    general path (Filter._plan + cycle_call), fed the same samples."""
    P0 = np.diag(np.r_[np.full(3, 1e-5), np.full(3, 1e-6), np.full(3, 1e-3), np.full(3, 1e-4), np.full(3, 1e-4)])
    prop = Propagator(LocalFrame(), NOISE, **kw.pop("prop", {}))
    fast = Filter(prop, rec.truth.state(0), P0, **kw)
    ref = Filter(prop, rec.truth.state(0), P0, **kw)
    ref._frame_compiled = lambda *a: False
    sl = slice(0, n)
    for f in (fast, ref):
        f.feed_imu(rec.t[sl], rec.omega_m[sl], rec.accel_m[sl])
    return fast, ref


def _same_filters(fast, ref):
    assert fast.t == ref.t and fast.window == ref.window and fast.counters == ref.counters
    for name in ("q", "bg", "v", "ba", "p"):
        np.testing.assert_allclose(getattr(fast.state, name), getattr(ref.state, name), rtol=1e-12, atol=1e-15)
    A, B = fast._cov.logical(), ref._cov.logical()
    d = np.sqrt(np.outer(np.diag(B), np.diag(B)))
    assert np.abs((A - B) / d).max() <= 1e-12
    for x, y in zip(fast.clones, ref.clones, strict=True):
        np.testing.assert_allclose(x.q, y.q, rtol=0, atol=1e-15)
        np.testing.assert_allclose(x.p, y.p, rtol=1e-12, atol=1e-15)
    for a, b in zip(fast.buffer, ref.buffer, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("case", ["common", "lookahead", "extrapolate", "gaps"])
def test_compiled_frame_plan_equals_the_general_path(rec, case):
    """propagate_and_clone with the sample plan inside the compiled call (frame_call) = the
    general path (Filter._plan in Python, then cycle_call): state, covariance (≤ 1e-12 relative),
    clones, buffer trim and counters, frame by frame — also where frame_call hands over to the
    general path (a short stencil at the buffer's end, extrapolation) and with gaps reported."""
    t, w, a = rec.t, rec.omega_m, rec.accel_m
    kw = {"common": {}, "lookahead": {"lookahead": "allow"}, "extrapolate": {"extrapolation_limit": 0.02},
          "gaps": {"prop": {"gap_threshold": 0.007, "gap_policy": "warn"}}}[case]
    if case == "gaps":  # every 7th sample missing: each interval has a gap (> 1.4 × 5 ms)
        keep = np.ones(t.shape[0], dtype=bool)
        keep[3::7] = False
        rec = type("R", (), {"t": t[keep], "omega_m": w[keep], "accel_m": a[keep], "truth": rec.truth})
    fast, ref = _two(rec, n=12, max_clones=3, **kw)
    ran = []
    for k in range(12):
        end = 12 + 4 * k
        for f in (fast, ref):
            f.feed_imu(rec.t[end:end + 4], rec.omega_m[end:end + 4], rec.accel_m[end:end + 4])
        newest = float(rec.t[end + 3])
        tc = float(rec.t[end]) + 0.0013  # the full stencil is buffered: frame_call's own plan
        if case in ("lookahead", "extrapolate") and k % 3 == 2:  # a short stencil, or beyond the buffer
            tc = newest - 0.001 if case == "lookahead" else newest + 0.004
        if not tc > fast.t:
            continue
        fast.propagate_and_clone(tc)
        ref.propagate_and_clone(tc)
        _same_filters(fast, ref)
        ran.append(fast._xs[0] is fast.state)  # frame_call made the state (else: handed over)
    assert sum(ran) >= 6 and ref._xs[0] is None
    c = fast.counters
    assert {"common": True, "lookahead": c.short_stencil > 0, "extrapolate": c.extrapolations > 0,
            "gaps": c.gaps > 0}[case]


def test_compiled_frame_errors_are_the_general_paths(rec):
    """A gap with gap_policy="error", a frame beyond the buffer, and one before the filter time
    raise at propagate_and_clone the general path's error, and leave the filter unchanged."""
    from eskf import CoverageError, TimestampError

    keep = np.ones(rec.t.shape[0], dtype=bool)
    keep[30:33] = False  # a 20 ms hole
    fast, ref = _two(rec, n=60, max_clones=3, prop={"gap_threshold": 0.012, "gap_policy": "error"})
    for f in (fast, ref):
        f.propagate_and_clone(0.05)
    assert fast._frame is not False
    hole = type("R", (), {"t": rec.t[keep], "omega_m": rec.omega_m[keep], "accel_m": rec.accel_m[keep],
                          "truth": rec.truth})
    gap, _ = _two(hole, n=60, max_clones=3, prop={"gap_threshold": 0.012, "gap_policy": "error"})
    for filt, tc, err in ((gap, 0.2, TimestampError), (fast, float(rec.t[59]) + 0.01, CoverageError),
                          (fast, 0.03, TimestampError)):
        A, starts, clones, state, span = (filt._cov.array.copy(), list(filt._cov.starts), filt.clones,
                                          filt.state, filt.buffer_span)
        with pytest.raises(err) as got:
            filt.propagate_and_clone(tc)
        twin = ref if filt is fast else _two(hole, n=60, max_clones=3,
                                             prop={"gap_threshold": 0.012, "gap_policy": "error"})[1]
        with pytest.raises(err) as want:
            twin.propagate_and_clone(tc)
        assert str(got.value) == str(want.value)
        np.testing.assert_array_equal(filt._cov.array, A)
        assert filt._cov.starts == starts and filt.clones == clones and filt.state == state
        assert filt.buffer_span == span


def test_compiled_frames_after_updates_take_the_updated_state(rec):
    """The compiled update leaves the state packed for the next frame_call: frames with an update
    in between = the general path (state, covariance, clones ≤ 1e-12 relative)."""
    fast, ref = _two(rec, n=12, max_clones=3)
    rng = np.random.default_rng(5)
    for k in range(8):
        end = 12 + 4 * k
        for f in (fast, ref):
            f.feed_imu(rec.t[end:end + 4], rec.omega_m[end:end + 4], rec.accel_m[end:end + 4])
        tc = float(rec.t[end]) + 0.0013
        ran = fast._xs[0] is fast.state  # the state the frame starts from is the packed one
        fast.propagate_and_clone(tc)
        ref.propagate_and_clone(tc)
        H = {"p": rng.normal(size=(3, 3)), "theta": rng.normal(size=(3, 3)) * 0.1}
        meas = Measurement(rng.normal(size=3) * 1e-2, H, np.eye(3) * 1e-3, name="pos")
        fast.update(meas)
        ref.update(meas)
        _same_filters(fast, ref)
        assert ran or k == 0
