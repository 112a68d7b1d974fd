"""Tests of eskf.filter.Filter (streaming buffer, propagate-and-clone, window, update, policies)
and of the pose hooks of eskf.hooks (Jacobians against central differences through ⊞)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from eskf import (
    ClonePose,
    CoverageError,
    FigureEightTrajectory,
    ImuNoise,
    LocalFrame,
    Measurement,
    NominalState,
    Propagator,
    TimestampError,
    augment_clone,
    simulate_imu,
)
from eskf.filter import Filter
from eskf.hooks import PoseUpdate, RelativePoseUpdate, perturb_pose, relative_pose
from eskf.quaternion import quat_exp, quat_inverse, quat_log, quat_multiply, quat_normalize
from eskf.state import clone_slice
from eskf.update import assemble_jacobian

NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
FRAME = LocalFrame()
SIGMA0 = np.array([5e-3] * 3 + [1e-3] * 3 + [5e-2] * 3 + [2e-2] * 3 + [2e-2] * 3)
P0 = np.diag(SIGMA0**2)
T_D = 3e-3  # camera-IMU offset used below: t_imu = t_cam + T_D


@pytest.fixture(scope="module")
def rec():
    return simulate_imu(FigureEightTrajectory(), FRAME, 200.0, 2.0, noise=NOISE, rng=7)


@pytest.fixture(scope="module")
def prop():
    return Propagator(FRAME, NOISE)


def make_filter(prop, rec, **kw):
    return Filter(prop, rec.truth.state(0), P0, **kw)


def frame_times(rec, rate=20.0, phase=2.1e-3):
    """Camera frames on the IMU clock, well inside the recording."""
    k = np.arange(1, int((rec.t[-1] - 0.05) * rate) + 1)
    return k / rate + phase


def drive(filt, rec, bursts, t_frames, eager=False):
    """A VIO loop: feed the bursts, clone each frame when covered, two updates per frame."""
    truth = FigureEightTrajectory().kinematics(t_frames)
    nxt, i = 0, 0
    R = np.diag([2e-3**2] * 3 + [1e-2**2] * 3)
    rng = np.random.default_rng(3)
    noise = [rng.multivariate_normal(np.zeros(6), R) for _ in t_frames]
    for b in bursts:
        filt.feed_imu(rec.t[i : i + b], rec.omega_m[i : i + b], rec.accel_m[i : i + b])
        i += b
        while nxt < len(t_frames) and filt.can_clone_at(t_frames[nxt] - T_D):
            f = nxt
            nxt += 1
            filt.propagate_and_clone(t_frames[f] - T_D)
            if filt.n_clones >= 2:
                q_rel, p_rel = relative_pose(truth.q_IG[f - 1], truth.p[f - 1], truth.q_IG[f], truth.p[f])
                q_m = quat_multiply(quat_exp(noise[f][:3]), q_rel)
                filt.update(RelativePoseUpdate(q_m, p_rel + noise[f][3:], R=R))
            filt.update(PoseUpdate(p_G=truth.p[f] + noise[f][3:] * 5, sigma_p=0.05))
        if eager:
            t_ready = filt.latest_ready_time
            if t_ready is not None and t_ready > filt.t:
                filt.propagate_to(t_ready)
    assert i == rec.t.shape[0] and nxt == len(t_frames)
    return filt


def random_bursts(n, rng, max_size=9):
    out = []
    while sum(out) < n:
        out.append(int(min(rng.integers(1, max_size + 1), n - sum(out))))
    return out


# ---------------------------------------------------------------- feed patterns


def test_feed_patterns_give_the_same_filter(prop, rec):
    """Sample by sample, random bursts, one batch (and eager propagation): same state and P."""
    n = rec.t.shape[0]
    t_frames = frame_times(rec)
    kw = dict(time_offset=T_D, max_clones=4)
    one = drive(make_filter(prop, rec, **kw), rec, [1] * n, t_frames)
    burst = drive(make_filter(prop, rec, **kw), rec, random_bursts(n, np.random.default_rng(1)), t_frames)
    batch = drive(make_filter(prop, rec, **kw), rec, [n], t_frames)
    eager = drive(make_filter(prop, rec, **kw), rec, random_bursts(n, np.random.default_rng(2)), t_frames, eager=True)
    assert one.counters.clones_added == len(t_frames) and one.n_clones == 4
    for other in (burst, batch):
        # identical propagation slices: bit-for-bit the same
        np.testing.assert_array_equal(other.P, one.P)
        np.testing.assert_array_equal(other.state.to_vector(), one.state.to_vector())
        assert other.window == one.window
    # eager propagation splits intervals at sample times: same nodes, round-off differences only
    assert eager.counters.propagations > 2 * one.counters.propagations
    one.propagate_to(eager.t)  # eager went on to the newest ready sample after the last frame
    np.testing.assert_allclose(eager.P, one.P, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(eager.state.to_vector(), one.state.to_vector(), rtol=0, atol=1e-11)
    for a, b in zip(eager.clones, one.clones, strict=True):
        np.testing.assert_allclose(a.p, b.p, atol=1e-11)


def test_piecewise_propagation_reproduces_batch_and_needs_two_samples_behind(prop, rec):
    """Propagating in pieces at sample times equals one batch only with >= 2 samples kept behind."""
    n = 200
    t, w, a = rec.t[:n], rec.omega_m[:n], rec.accel_m[:n]
    s0 = rec.truth.state(0)
    t_end = t[150]
    ref = prop.propagate(s0, P0, t, w, a, t_end=t_end)
    stops = t[[7, 8, 23, 60, 61, 99, 150]]

    def pieces(margin):
        filt = Filter(prop, s0, P0)
        filt.buffer_margin = margin  # bypass the constructor's check to show why it exists
        filt.feed_imu(t, w, a)
        for ts in stops:
            filt.propagate_to(ts)
            k = int(np.searchsorted(filt.buffer[0], filt.t, side="right"))
            assert k == margin  # exactly `margin` samples at or before the filter time
        return filt

    good = pieces(2)
    np.testing.assert_allclose(good.state.to_vector(), ref.state.to_vector(), rtol=0, atol=1e-13)
    np.testing.assert_allclose(good.P, ref.P, rtol=1e-11, atol=1e-18)
    bad = pieces(1)
    err = np.abs(bad.state.p - ref.state.p).max()
    assert err > 1e-9, "a one-sample margin shifts the cubic stencil; the difference must be visible"
    with pytest.raises(ValueError, match="buffer_margin must be >= 2"):
        Filter(prop, s0, P0, buffer_margin=1)
    # linear interpolation only needs one sample behind
    lin = Propagator(FRAME, NOISE, sample_model="linear")
    Filter(lin, s0, P0, buffer_margin=1)


def test_buffer_is_trimmed_behind_the_filter_time(prop, rec):
    filt = make_filter(prop, rec)
    filt.feed_imu(rec.t[:5], rec.omega_m[:5], rec.accel_m[:5])
    for i in range(5, 300):
        filt.feed_imu(rec.t[i], rec.omega_m[i], rec.accel_m[i])
        if i % 10 == 0:
            filt.propagate_to(rec.t[i - 3])
            span = filt.buffer_span
            assert span[0] == rec.t[i - 4]  # two samples at or before the filter time
            assert span[1] == rec.t[i]
            assert filt.buffer_size == 5
    c = filt.counters
    assert c.received == c.buffered == 300
    assert c.trimmed + filt.buffer_size == 300


# ---------------------------------------------------------------- time-stamp policies


def test_out_of_order_is_rejected_with_a_clear_error(prop, rec):
    filt = make_filter(prop, rec)
    filt.feed_imu(rec.t[:10], rec.omega_m[:10], rec.accel_m[:10])
    with pytest.raises(TimestampError, match=r"older than the newest sample") as ei:
        filt.feed_imu(rec.t[[10, 11, 5, 12]], rec.omega_m[[10, 11, 5, 12]], rec.accel_m[[10, 11, 5, 12]])
    assert ei.value.index == 2
    assert f"time stamp {float(rec.t[5])!r} s" in str(ei.value)  # a number, not numpy's np.float64(...)
    assert filt.buffer_size == 10 and filt.buffer_span[1] == rec.t[9]  # nothing of that call stored
    with pytest.raises(TimestampError, match="older than the newest"):
        filt.feed_imu(rec.t[3], rec.omega_m[3], rec.accel_m[3])


def test_out_of_order_drop_policy_counts(prop, rec):
    filt = make_filter(prop, rec, out_of_order="drop")
    filt.feed_imu(rec.t[:10], rec.omega_m[:10], rec.accel_m[:10])
    idx = [10, 4, 11, 11, 2, 12]  # 4 and 2 are late; the second 11 is an exact duplicate
    n = filt.feed_imu(rec.t[idx], rec.omega_m[idx], rec.accel_m[idx])
    assert n == 3
    c = filt.counters
    assert (c.out_of_order, c.duplicates, c.conflicts) == (2, 1, 0)
    np.testing.assert_array_equal(filt.buffer[0], rec.t[:13])


def test_exact_duplicates_are_dropped_and_conflicts_rejected(prop, rec):
    filt = make_filter(prop, rec)
    filt.feed_imu(rec.t[:10], rec.omega_m[:10], rec.accel_m[:10])
    assert filt.feed_imu(rec.t[9], rec.omega_m[9], rec.accel_m[9]) == 0  # repeated by the driver
    assert filt.counters.duplicates == 1 and filt.buffer_size == 10
    idx = [9, 10, 10, 11]  # a burst starting with the newest sample, with a repeat inside
    assert filt.feed_imu(rec.t[idx], rec.omega_m[idx], rec.accel_m[idx]) == 2
    assert filt.counters.duplicates == 3 and filt.buffer_size == 12
    np.testing.assert_array_equal(filt.buffer[0], rec.t[:12])
    with pytest.raises(TimestampError, match="equals the newest sample's but the values differ"):
        filt.feed_imu(rec.t[11], rec.omega_m[11] + 1e-3, rec.accel_m[11])
    assert filt.buffer_size == 12
    dropper = make_filter(prop, rec, out_of_order="drop")
    dropper.feed_imu(rec.t[:3], rec.omega_m[:3], rec.accel_m[:3])
    dropper.feed_imu(rec.t[2], rec.omega_m[2] + 1e-3, rec.accel_m[2])
    assert dropper.counters.conflicts == 1 and dropper.buffer_size == 3
    np.testing.assert_array_equal(dropper.buffer[1][-1], rec.omega_m[2])  # the first one is kept


def test_overlapping_burst_raises_by_default(prop, rec):
    filt = make_filter(prop, rec)
    filt.feed_imu(rec.t[:10], rec.omega_m[:10], rec.accel_m[:10])
    with pytest.raises(TimestampError, match="sample 0 of this call"):
        filt.feed_imu(rec.t[8:12], rec.omega_m[8:12], rec.accel_m[8:12])


def test_bad_input(prop, rec):
    filt = make_filter(prop, rec)
    with pytest.raises(TimestampError, match="non-finite"):
        filt.feed_imu([0.0, np.nan], np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        filt.feed_imu([0.0, 0.1], np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        filt.feed_imu(0.0, np.zeros(2), np.zeros(3))
    assert filt.feed_imu(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))) == 0


def test_gap_policy_of_the_propagator(rec, caplog):
    t = np.concatenate([rec.t[:40], rec.t[60:100]])  # a 0.1 s dropout
    w = np.concatenate([rec.omega_m[:40], rec.omega_m[60:100]])
    a = np.concatenate([rec.accel_m[:40], rec.accel_m[60:100]])
    strict = Filter(Propagator(FRAME, NOISE, gap_threshold=0.02, gap_policy="error"), rec.truth.state(0), P0)
    strict.feed_imu(t, w, a)
    strict.propagate_to(t[30])
    before = (strict.state, strict.P.copy(), strict.counters)
    with pytest.raises(TimestampError, match="gap"):
        strict.propagate_to(t[70])
    assert strict.state is before[0] and np.array_equal(strict.P, before[1])  # unchanged
    assert strict.counters == before[2]
    warn = Filter(Propagator(FRAME, NOISE, gap_threshold=0.02, gap_policy="warn"), rec.truth.state(0), P0)
    warn.feed_imu(t, w, a)
    with caplog.at_level(logging.WARNING, logger="eskf"):
        warn.propagate_to(t[70])
    assert warn.counters.gaps == 1
    assert any("gap" in r.getMessage() for r in caplog.records)


# ---------------------------------------------------------------- coverage, look-ahead, extrapolation


def test_uncovered_time_raises_and_lookahead(prop, rec):
    filt = make_filter(prop, rec)
    with pytest.raises(CoverageError, match="buffer is empty"):
        filt.propagate_to(0.01)
    filt.feed_imu(rec.t[:20], rec.omega_m[:20], rec.accel_m[:20])
    t_last = rec.t[19]
    with pytest.raises(CoverageError, match=r"beyond the newest sample \(extrapolation limit 0.0 s\)") as ei:
        filt.propagate_to(t_last + 0.001)
    assert f"covers [{float(rec.t[0])!r}, {float(t_last)!r}] s" in str(ei.value)
    # between the last two samples: covered, but the cubic stencil lacks its second sample after t
    t_mid = 0.5 * (rec.t[18] + rec.t[19])
    assert not filt.can_propagate_to(t_mid)
    with pytest.raises(CoverageError, match="needs 2 sample"):
        filt.propagate_to(t_mid)
    assert filt.latest_ready_time == rec.t[18]
    assert filt.can_propagate_to(rec.t[18]) and filt.t == 0.0  # can_* does not propagate
    with pytest.raises(TimestampError, match="backwards"):
        filt.propagate_to(-1.0)
    assert filt.propagate_to(filt.t) is None
    loose = make_filter(prop, rec, lookahead="allow")
    loose.feed_imu(rec.t[:20], rec.omega_m[:20], rec.accel_m[:20])
    loose.propagate_to(t_mid)
    assert loose.counters.short_stencil == 1
    # the short stencil is what one batch ending at the last sample uses
    ref = prop.propagate(rec.truth.state(0), P0, rec.t[:20], rec.omega_m[:20], rec.accel_m[:20], t_end=t_mid)
    np.testing.assert_allclose(loose.state.to_vector(), ref.state.to_vector(), atol=1e-14)


def test_filter_time_before_the_oldest_sample(prop, rec):
    filt = Filter(prop, rec.truth.state(0).replace(t=-0.5), P0)
    filt.feed_imu(rec.t[:20], rec.omega_m[:20], rec.accel_m[:20])
    with pytest.raises(CoverageError, match="oldest sample is 0.5 s after the filter time"):
        filt.propagate_to(0.02)


def test_extrapolation_holds_the_last_sample_up_to_the_limit(rec):
    prop = Propagator(FRAME, NOISE)
    filt = Filter(prop, rec.truth.state(0), P0, extrapolation_limit=0.02)
    filt.feed_imu(rec.t[:20], rec.omega_m[:20], rec.accel_m[:20])
    t_target = rec.t[19] + 0.015
    filt.propagate_to(t_target)
    c = filt.counters
    assert c.extrapolations == 1 and c.extrapolated_time == pytest.approx(0.015)
    assert prop.extrapolation_limit == 0.0  # the user's propagator is not modified
    held = Propagator(FRAME, NOISE, extrapolation_limit=0.02).propagate(
        rec.truth.state(0), P0, rec.t[:20], rec.omega_m[:20], rec.accel_m[:20], t_end=t_target
    )
    np.testing.assert_allclose(filt.state.to_vector(), held.state.to_vector(), atol=1e-14)
    np.testing.assert_allclose(filt.P, held.P, rtol=1e-12, atol=1e-18)
    with pytest.raises(CoverageError, match="extrapolation limit 0.02 s"):
        filt.propagate_to(rec.t[19] + 0.05)
    # later samples inside the held span are still accepted (they are newer than the newest)
    filt.feed_imu(rec.t[20:30], rec.omega_m[20:30], rec.accel_m[20:30])
    filt.propagate_to(rec.t[27])


# ---------------------------------------------------------------- cloning, window, time offset


def test_propagate_and_clone_equals_propagate_then_augment_by_hand(prop, rec):
    filt = make_filter(prop, rec, time_offset=T_D)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    t_cam = [0.1021, 0.2533, 0.4]
    state, P, clones = rec.truth.state(0), P0, []
    for tc in t_cam:
        new = filt.propagate_and_clone(tc)
        res = prop.propagate(state, P, rec.t, rec.omega_m, rec.accel_m, t_end=tc + T_D)
        P, J = augment_clone(res.state, res.P)
        state = res.state
        clones.append(ClonePose.of(state))
        assert J.shape == (6, P.shape[0] - 6)
        assert new.t == tc + T_D  # t_imu = t_cam + t_d
    np.testing.assert_allclose(filt.P, P, rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(filt.state.to_vector(), state.to_vector(), atol=1e-13)
    for a, b in zip(filt.clones, clones, strict=True):
        assert a.t == b.t
        np.testing.assert_allclose(a.q, b.q, atol=1e-14)
        np.testing.assert_allclose(a.p, b.p, atol=1e-13)
    assert filt.window == tuple(tc + T_D for tc in t_cam)
    assert filt.window_camera == tuple(t_cam)
    assert filt.dim == 15 + 18
    # a clone and the IMU pose coincide right after cloning
    np.testing.assert_allclose(filt.cov("clone-1"), filt.P[np.ix_(np.r_[0:3, 12:15], np.r_[0:3, 12:15])])
    with pytest.raises(ValueError, match="already holds a clone"):
        filt.propagate_and_clone(t_cam[-1])


def test_propagate_to_updates_the_covariance_in_place(prop, rec):
    """propagate_to writes into the filter's array (views see it); the clone block is untouched."""
    filt = make_filter(prop, rec)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    filt.propagate_and_clone(0.1)
    filt.propagate_and_clone(0.2)
    view, snap, s_before = filt.P, filt.P.copy(), filt.state
    res = filt.propagate_to(0.3)
    want = prop.propagate(s_before, snap, rec.t, rec.omega_m, rec.accel_m, t_end=0.3)
    assert np.shares_memory(view, filt.P) and np.shares_memory(res.P, filt.P)
    np.testing.assert_array_equal(view, filt.P)
    np.testing.assert_array_equal(filt.P[15:, 15:], snap[15:, 15:])
    assert not np.array_equal(filt.P[:15], snap[:15])
    np.testing.assert_allclose(filt.P, want.P, rtol=1e-9, atol=1e-18)
    assert not view.flags.writeable


def test_window_oldest_first_marginalisation(prop, rec):
    filt = make_filter(prop, rec, max_clones=3)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    times = [0.05, 0.1, 0.15, 0.2, 0.25]
    snapshots = []
    for tc in times:
        filt.propagate_and_clone(tc)
        snapshots.append((filt.P.copy(), filt.clones))
    assert filt.window == (0.15, 0.2, 0.25)
    assert filt.P.shape == (15 + 18, 15 + 18)
    assert filt.counters.marginalized == 2
    # marginalising removes exactly the rows/columns of the oldest clone
    P_before, _ = snapshots[2]
    np.testing.assert_array_equal(snapshots[3][0][:15 + 12, :15 + 12][np.ix_(np.r_[0:15, 21:27], np.r_[0:15, 21:27])],
                                  snapshots[3][0][np.ix_(np.r_[0:15, 21:27], np.r_[0:15, 21:27])])
    removed = filt.marginalize(filt.clones[1])
    assert removed.t == 0.2 and filt.window == (0.15, 0.25)
    removed = filt.marginalize(-1)
    assert removed.t == 0.25 and filt.window == (0.15,) and filt.P.shape == (21, 21)
    with pytest.raises(IndexError):
        filt.marginalize(3)
    with pytest.raises(KeyError, match="no clone"):
        filt.marginalize(ClonePose(t=9.0, q=[0, 0, 0, 1], p=[0, 0, 0]))


def test_window_policy_error_and_callable(prop, rec):
    strict = make_filter(prop, rec, max_clones=2, window_policy="error")
    strict.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    strict.propagate_and_clone(0.05)
    strict.propagate_and_clone(0.1)
    t_before = strict.t
    with pytest.raises(ValueError, match="window is full"):
        strict.propagate_and_clone(0.15)
    assert strict.t == t_before and strict.n_clones == 2  # nothing happened
    strict.marginalize(0)
    strict.propagate_and_clone(0.15)
    assert strict.window == (0.1, 0.15)
    keyframes = make_filter(prop, rec, max_clones=3, window_policy=lambda f: f.n_clones - 2)
    keyframes.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    for tc in (0.05, 0.1, 0.15, 0.2, 0.25):
        keyframes.propagate_and_clone(tc)
    assert keyframes.window == (0.05, 0.1, 0.25)  # the second-newest is dropped each time


def test_cov_blocks_and_introspection(prop, rec):
    filt = make_filter(prop, rec, time_offset=T_D)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    for tc in (0.05, 0.1, 0.15, 0.2):
        filt.propagate_and_clone(tc)
    P = filt.P
    np.testing.assert_array_equal(filt.cov("theta"), P[0:3, 0:3])
    np.testing.assert_array_equal(filt.cov("p"), P[12:15, 12:15])
    np.testing.assert_array_equal(filt.cov("clone3.p"), P[clone_slice(3, "p"), clone_slice(3, "p")])
    np.testing.assert_array_equal(filt.cov("clone-1.p"), filt.cov("clone3.p"))
    np.testing.assert_array_equal(filt.cov("clone-4"), P[15:21, 15:21])
    np.testing.assert_array_equal(filt.cov("p", "clone0.theta"), P[12:15, 15:18])
    np.testing.assert_allclose(filt.sigma("v"), np.sqrt(np.diag(P[6:9, 6:9])))
    with pytest.raises(IndexError):
        filt.cov("clone4")
    with pytest.raises(IndexError):
        filt.cov("clone-5")
    with pytest.raises(KeyError):
        filt.cov("speed")
    with pytest.raises(ValueError):
        filt.P[0, 0] = 1.0  # read-only view
    assert filt.t == pytest.approx(0.2 + T_D)
    assert filt.buffer_span == (rec.t[39], rec.t[-1])  # two samples at or before t = 0.203 s
    assert "clones=4" in repr(filt)


# ---------------------------------------------------------------- update and prediction


def test_update_accepts_gates_and_skips(prop, rec):
    filt = make_filter(prop, rec, chi2_probability=0.99)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    filt.propagate_and_clone(0.1)
    filt.propagate_and_clone(0.2)
    truth = FigureEightTrajectory().state_at(0.2)
    res = filt.update(PoseUpdate(p_G=truth.p + 0.01, sigma_p=0.05))
    assert res.accepted and not res.gated and res.dof == 3 and np.isfinite(res.nis)
    assert res.residual.shape == (3,) and res.S.shape == (3, 3)
    assert filt.state is res.state and filt.clones == res.clones
    np.testing.assert_array_equal(filt.P, res.P)
    P_before = filt.P.copy()
    wild = filt.update(PoseUpdate(p_G=truth.p + 5.0, sigma_p=0.05))
    assert wild.gated and not wild.accepted and wild.nis > 100
    np.testing.assert_array_equal(filt.P, P_before)
    forced = filt.update(PoseUpdate(p_G=truth.p + 0.5, sigma_p=0.05), chi2_probability=None)
    assert forced.accepted

    class Skip:
        def measurement(self, state, clones):
            return None

    assert not filt.update(Skip()).accepted
    c = filt.counters
    assert (c.updates, c.accepted, c.gated, c.skipped) == (4, 2, 1, 1)


def test_custom_hook_with_clone_blocks_reduces_clone_covariance(prop, rec):
    """The protocol a feature-based MSCKF update uses: H by "clone{k}" blocks."""
    filt = make_filter(prop, rec)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    for tc in (0.1, 0.2, 0.3):
        filt.propagate_and_clone(tc)

    class TwoClonePosition:
        def measurement(self, state, clones):
            K = len(clones)
            r = np.zeros(3)
            return Measurement(r, {f"clone{K - 1}.p": np.eye(3), "clone0.p": -np.eye(3)}, 1e-4 * np.eye(3))

    s_before = filt.sigma("clone-1.p")
    res = filt.update(TwoClonePosition())
    assert res.accepted and np.all(filt.sigma("clone-1.p") < s_before)


def test_predict_pose_does_not_change_the_filter(prop, rec):
    filt = make_filter(prop, rec)
    filt.feed_imu(rec.t[:100], rec.omega_m[:100], rec.accel_m[:100])
    filt.propagate_and_clone(0.1)
    snapshot = (filt.state, filt.P.copy(), filt.clones, filt.counters, filt.buffer)
    t_pred = rec.t[99]  # the newest sample: a one-sided stencil is fine for prediction
    pose = filt.predict_pose(t_pred)
    assert pose.t == t_pred
    assert filt.state is snapshot[0] and np.array_equal(filt.P, snapshot[1])
    assert filt.clones == snapshot[2] and filt.counters == snapshot[3]
    for x, y in zip(filt.buffer, snapshot[4], strict=True):
        np.testing.assert_array_equal(x, y)
    truth = FigureEightTrajectory().state_at(t_pred)
    assert np.linalg.norm(pose.p - truth.p) < 0.01
    # the same nominal as propagating
    t_mid = 0.5 * (rec.t[60] + rec.t[61])
    pred = filt.predict_pose(t_mid)
    filt.propagate_to(t_mid)
    np.testing.assert_allclose(pred.to_vector(), filt.state.to_vector(), atol=1e-13)
    assert filt.predict_pose(filt.t) is filt.state
    with pytest.raises(CoverageError, match="at or after the filter time"):
        filt.predict_pose(0.0)
    with pytest.raises(CoverageError, match="beyond the newest sample"):
        filt.predict_pose(rec.t[99] + 0.01)


def test_constructor_validation(prop, rec):
    s0 = rec.truth.state(0)
    with pytest.raises(ValueError, match="clones"):
        Filter(prop, s0, np.eye(21))
    with pytest.raises(ValueError, match="out_of_order"):
        Filter(prop, s0, P0, out_of_order="ignore")
    with pytest.raises(ValueError, match="lookahead"):
        Filter(prop, s0, P0, lookahead="maybe")
    with pytest.raises(ValueError, match="window_policy"):
        Filter(prop, s0, P0, window_policy="newest")
    with pytest.raises(ValueError, match="extrapolation_limit"):
        Filter(prop, s0, P0, extrapolation_limit=-1.0)
    c = ClonePose.of(s0)
    P_aug, _ = augment_clone(s0, P0)
    f = Filter(prop, s0, P_aug, clones=[c], time_offset=0.01)
    assert f.window == (0.0,) and f.window_camera == (-0.01,)


# ---------------------------------------------------------------- hook Jacobians


def _random_quat(rng, scale=None):
    if scale is None:
        return quat_normalize(rng.normal(size=4))
    return quat_exp(rng.normal(size=3) * scale)


def _poses(rng, scale):
    state = NominalState(q=_random_quat(rng, scale), bg=rng.normal(size=3) * 1e-3, v=rng.normal(size=3),
                         ba=rng.normal(size=3) * 1e-2, p=rng.normal(size=3) * (1.0 if scale is None else scale))
    clones = [ClonePose(t=float(k), q=_random_quat(rng, scale), p=rng.normal(size=3) * (1.0 if scale is None else scale))
              for k in range(4)]
    return state, clones


def _numerical_jacobian(hook, state, clones, rows_q, rows_p, eps=1e-6):
    """Central differences of h(x̂ ⊞ δx) ⊟ h(x̂) with respect to δx (IMU then clones)."""
    n = 15 + 6 * len(clones)
    q0, p0 = hook.predict(state, clones)
    H = np.zeros((3 * (rows_q + rows_p), n))
    for i in range(n):
        cols = []
        for sgn in (1.0, -1.0):
            dx = np.zeros(n)
            dx[i] = sgn * eps
            s = state.boxplus(dx[:15])
            cs = [c.boxplus(dx[clone_slice(k)]) for k, c in enumerate(clones)]
            q, p = hook.predict(s, cs)
            parts = []
            if rows_q:
                parts.append(quat_log(quat_multiply(q, quat_inverse(q0))))
            if rows_p:
                parts.append(p - p0)
            cols.append(np.concatenate(parts))
        H[:, i] = (cols[0] - cols[1]) / (2 * eps)
    return H


@pytest.mark.parametrize("scale", [None, 1e-8, 0.3], ids=["random", "near-identity", "moderate"])
@pytest.mark.parametrize("a,b", [(-2, -1), (0, 3), (3, 1), (None, 2), (1, None)])
def test_relative_pose_jacobian_central_differences(scale, a, b):
    rng = np.random.default_rng(11)
    state, clones = _poses(rng, scale)
    hook = RelativePoseUpdate(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), a=a, b=b)
    m = hook.measurement(state, clones)
    H = assemble_jacobian(m.H, 15 + 24, 6)
    H_fd = _numerical_jacobian(hook, state, clones, 1, 1)
    np.testing.assert_allclose(H, H_fd, atol=1e-8)


@pytest.mark.parametrize("clone", [-1, 0, 2, None])
@pytest.mark.parametrize("parts", ["pose", "position", "attitude"])
def test_pose_update_jacobian_central_differences(clone, parts):
    rng = np.random.default_rng(5)
    state, clones = _poses(rng, None)
    q = _random_quat(rng) if parts in ("pose", "attitude") else None
    p = rng.normal(size=3) if parts in ("pose", "position") else None
    hook = PoseUpdate(q_IG=q, p_G=p, clone=clone)
    m = hook.measurement(state, clones)
    H = assemble_jacobian(m.H, 15 + 24, m.residual.size)
    H_fd = _numerical_jacobian(hook, state, clones, q is not None, p is not None)
    np.testing.assert_allclose(H, H_fd, atol=1e-8)


def test_hook_residuals_vanish_at_the_truth_and_follow_the_noise_model():
    rng = np.random.default_rng(2)
    state, clones = _poses(rng, None)
    q_rel, p_rel = relative_pose(clones[1].q, clones[1].p, clones[3].q, clones[3].p)
    m = RelativePoseUpdate(q_rel, p_rel, a=1, b=3).measurement(state, clones)
    np.testing.assert_allclose(m.residual, 0.0, atol=1e-12)
    # noise enters as z = exp_q(n) ⊗ q: the residual returns n exactly
    R = np.diag([1e-4] * 3 + [4e-4] * 3)
    qn, pn = perturb_pose(q_rel, p_rel, R, np.random.default_rng(0))
    n = np.random.default_rng(0).multivariate_normal(np.zeros(6), R)
    m = RelativePoseUpdate(qn, pn, R=R, a=1, b=3).measurement(state, clones)
    np.testing.assert_allclose(m.residual, n, atol=1e-12)
    np.testing.assert_array_equal(m.R, R)
    with pytest.raises(ValueError, match="two different poses"):
        RelativePoseUpdate(q_rel, p_rel, a=1, b=1).measurement(state, clones)
    with pytest.raises(IndexError):
        RelativePoseUpdate(q_rel, p_rel, a=0, b=4).measurement(state, clones)
    with pytest.raises(ValueError, match="needs q_IG, p_G"):
        PoseUpdate()
    with pytest.raises(ValueError, match="R must have shape"):
        PoseUpdate(p_G=np.zeros(3), R=np.eye(6)).measurement(state, clones)


# ---------------------------------------------------------------- VIO layer: storage, stacked updates, window policy


def assert_cov_close(a, b, tol=1e-12):
    """Covariances equal to ``tol`` of ``√(bᵢᵢ bⱼⱼ)`` (entry-wise rtol is too strict for near-zero cross terms)."""
    assert a.shape == b.shape
    d = np.sqrt(np.outer(np.diag(b), np.diag(b)))
    err = float(np.abs((a - b) / d).max())
    assert err < tol, err


def _rotated_filter(prop, rec, max_clones=3, n_frames=6, **kw):
    """A filter whose clone slots are out of window order (oldest-first marginalisation reuses slots)."""
    filt = make_filter(prop, rec, max_clones=max_clones, **kw)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    for k in range(n_frames):
        filt.propagate_and_clone(0.05 * (k + 1) + 0.0021)
    assert not filt._cov.is_compact()
    return filt


def _clone_measurement(rng, K, blocks=(0, 2), m=8):
    H = {f"clone{k}": rng.normal(size=(m, 6)) for k in blocks}
    H["v"] = rng.normal(size=(m, 3))
    return Measurement(rng.normal(size=m) * 1e-3, H, np.eye(m) * 1e-4, name="clones")


def test_single_sample_feeding_equals_a_burst(prop, rec):
    """The driver-callback call form (float t, (3,) arrays) stores exactly what a burst stores, and
    validates: non-finite values or an old stamp raise and store nothing; other forms still work."""
    single = make_filter(prop, rec)
    for k in range(40):
        assert single.feed_imu(float(rec.t[k]), rec.omega_m[k], rec.accel_m[k]) == 1
    burst = make_filter(prop, rec)
    burst.feed_imu(rec.t[:40], rec.omega_m[:40], rec.accel_m[:40])
    for a, b in zip(single.buffer, burst.buffer, strict=True):
        np.testing.assert_array_equal(a, b)
    assert single.counters == burst.counters
    bad = rec.omega_m[40].copy()
    bad[1] = np.inf
    with pytest.raises(TimestampError, match="non-finite"):
        single.feed_imu(float(rec.t[40]), bad, rec.accel_m[40])
    with pytest.raises(TimestampError, match="non-finite"):
        single.feed_imu(float("nan"), rec.omega_m[40], rec.accel_m[40])
    with pytest.raises(TimestampError, match="older than the newest"):
        single.feed_imu(float(rec.t[5]), rec.omega_m[5], rec.accel_m[5])
    with pytest.raises(ValueError, match="shape"):
        single.feed_imu(float(rec.t[40]), rec.omega_m[40][:2], rec.accel_m[40])
    assert single.buffer_size == 40 and single.counters.buffered == 40
    assert single.feed_imu(np.float64(rec.t[40]), list(rec.omega_m[40]), tuple(rec.accel_m[40])) == 1
    assert single.feed_imu(float(rec.t[40]), rec.omega_m[40], rec.accel_m[40]) == 0  # exact duplicate
    single.propagate_and_clone(0.15)
    burst.feed_imu(rec.t[40:41], rec.omega_m[40:41], rec.accel_m[40:41])
    burst.propagate_and_clone(0.15)
    np.testing.assert_array_equal(single.P, burst.P)


def test_in_place_window_equals_brute_force_augment_and_remove(prop, rec):
    """propagate_and_clone / marginalize on the slot table = propagate, augment_clone, delete rows."""
    filt = make_filter(prop, rec, max_clones=3)
    filt.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    state, P, times = rec.truth.state(0), P0, []
    for k in range(6):
        tc = 0.05 * (k + 1) + 0.0021
        filt.propagate_and_clone(tc)
        res = prop.propagate(state, P, rec.t, rec.omega_m, rec.accel_m, t_end=tc)
        state = res.state
        P, _ = augment_clone(state, res.P)
        times.append(tc)
        if len(times) > 3:
            keep = np.r_[0:15, 21:P.shape[0]]
            P = P[np.ix_(keep, keep)]
            times.pop(0)
        assert_cov_close(filt._cov.logical(), P)
        assert filt.window == tuple(times)
    assert not filt._cov.is_compact()  # the comparison above went through a rotated slot table
    assert_cov_close(filt.P, P)
    assert_cov_close(filt.cov("clone-1"), P[-6:, -6:])


def test_filter_update_in_place_equals_ekf_update(prop, rec):
    """Filter.update on rotated slots (in place, injection into all clones at once) = ekf_update
    on the window-order copy, to round-off."""
    from eskf.update import ekf_update

    rng = np.random.default_rng(4)
    for form in ("cholesky", "joseph"):
        filt = _rotated_filter(prop, rec, covariance_form=form)
        meas = _clone_measurement(rng, filt.n_clones)
        want = ekf_update(filt.state, filt._cov.logical(), meas, filt.clones, covariance_form=form)
        res = filt.update(meas)
        assert res.accepted
        assert_cov_close(filt._cov.logical(), want.P)
        np.testing.assert_allclose(res.dx, want.dx, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(filt.state.to_vector(), want.state.to_vector(), atol=1e-14)
        for a, b in zip(filt.clones, want.clones, strict=True):
            np.testing.assert_allclose(a.q, b.q, atol=1e-15)
            np.testing.assert_allclose(a.p, b.p, atol=1e-15)
            assert a.t == b.t and not a.q.flags.writeable
        full = Measurement(meas.residual, assemble_jacobian(meas.H, filt.dim, meas.residual.size), meas.R)
        S, nis = filt.innovation(full)  # a full-width H through the slot table
        np.testing.assert_allclose(S, ekf_update(filt.state, filt.P.copy(), full, filt.clones).S, rtol=1e-12)


def test_list_update_gates_each_entry_and_applies_the_rest_stacked(prop, rec):
    """update([...]): each entry gated on its own against χ²; the accepted ones = one stacked update."""
    from eskf.msckf import chi2_gate
    from eskf.update import ekf_update

    rng = np.random.default_rng(8)
    filt = _rotated_filter(prop, rec)
    a = _clone_measurement(rng, 3, blocks=(0,))
    b = _clone_measurement(rng, 3, blocks=(1, 2))
    wild = Measurement(np.full(3, 5.0), {"clone-1.p": np.eye(3)}, np.eye(3) * 1e-4, name="wild")
    assert not chi2_gate(filt, wild, 0.99)[0] and chi2_gate(filt, a, 0.99)[0]
    m_a, m_b = a.residual.size, b.residual.size
    H = {}
    for k in range(3):
        blk = np.zeros((m_a + m_b, 6))
        if f"clone{k}" in a.H:
            blk[:m_a] = a.H[f"clone{k}"]
        if f"clone{k}" in b.H:
            blk[m_a:] = b.H[f"clone{k}"]
        H[f"clone{k}"] = blk
    H["v"] = np.vstack([a.H["v"], b.H["v"]])
    R = np.zeros((m_a + m_b, m_a + m_b))
    R[:m_a, :m_a], R[m_a:, m_a:] = a.R, b.R
    stacked = Measurement(np.r_[a.residual, b.residual], H, R)
    want = ekf_update(filt.state, filt.P.copy(), stacked, filt.clones)
    nis_a = filt.innovation(a)[1]
    before = filt.counters
    res = filt.update([a, wild, b], chi2_probability=0.99)
    assert [r.accepted for r in res.results] == [True, False, True]
    assert [r.gated for r in res.results] == [False, True, False] and res.gated == 1
    assert res.accepted == 2 and res.dof == m_a + m_b
    np.testing.assert_allclose(res.results[0].nis, nis_a, rtol=1e-12)
    np.testing.assert_allclose(res.nis, want.nis, rtol=1e-10)
    assert_cov_close(filt.P, want.P, 1e-11)
    np.testing.assert_allclose(res.dx, want.dx, rtol=1e-10, atol=1e-18)
    assert np.shares_memory(res.P, res.results[0].P) and res.state is filt.state
    c = filt.counters
    assert (c.updates - before.updates, c.accepted - before.accepted, c.gated - before.gated) == (3, 2, 1)


def test_manual_window_policy_updates_before_marginalising(prop, rec):
    """window_policy="manual": the window holds max_clones + 1 after cloning (the oldest clone's
    observations can still be used), trim_window() then drops the oldest: the same window times as
    "oldest"."""
    manual = make_filter(prop, rec, max_clones=3, window_policy="manual")
    oldest = make_filter(prop, rec, max_clones=3)
    for f in (manual, oldest):
        f.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    for k in range(5):
        tc = 0.05 * (k + 1)
        manual.propagate_and_clone(tc)
        oldest.propagate_and_clone(tc)
        if k >= 3:
            assert manual.n_clones == 4 and manual.window[1:] == oldest.window
            manual.update(PoseUpdate(p_G=manual.clones[0].p, sigma_p=0.1, clone=0))  # uses the oldest clone
        removed = manual.trim_window()
        assert len(removed) == (1 if k >= 3 else 0) and manual.n_clones == min(k + 1, 3)
    assert manual.window == oldest.window
    assert manual.counters.marginalized == oldest.counters.marginalized == 2


def test_P_is_a_live_read_only_view_until_the_window_changes(prop, rec):
    """filt.P: one semantics — a read-only view in window order, live across propagate_to and update
    (in place), re-taken after the window changes; res.P of both is that view."""
    filt = _rotated_filter(prop, rec)
    view = filt.P  # puts the slots in window order
    assert filt._cov.is_compact() and not view.flags.writeable
    snap = view.copy()
    res = filt.propagate_to(filt.t + 0.02)
    assert np.shares_memory(res.P, view) and not np.array_equal(view, snap)
    np.testing.assert_array_equal(view, filt.P)
    u = filt.update(PoseUpdate(p_G=filt.state.p + 0.01, sigma_p=0.05, clone=None))
    assert u.accepted and np.shares_memory(u.P, view)
    np.testing.assert_array_equal(view, filt.P)  # the update happened in place
    n = filt.dim
    filt.propagate_and_clone(filt.t - T_D + 0.03)
    assert filt.P.shape == (n, n)  # max_clones=3: one in, one out
    want = filt._cov.logical()
    np.testing.assert_array_equal(filt.P, want)
    with pytest.raises(ValueError):
        filt.P[0, 0] = 1.0
