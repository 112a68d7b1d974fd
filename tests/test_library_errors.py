"""Bad arguments to the library API raise eskf's own exception classes (subclassing the built-in an
existing ``except`` names) with messages that say what was wrong (issue 15 items 13-16).

Reference backend only: these are checks at the entry points, before any compiled code runs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eskf import (
    ArgumentError,
    BlockKeyError,
    CloneIndexError,
    ClonePose,
    CovarianceError,
    EskfError,
    ImuNoise,
    LocalFrame,
    Measurement,
    MeasurementError,
    NominalState,
    NonFiniteError,
    NonFiniteTimeError,
    PositionUpdate,
    Propagator,
    TimestampError,
    ZeroVelocityUpdate,
    ekf_update,
)
from eskf.filter import Filter
from eskf.state import block_slice

NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
P0 = np.diag(np.array([5e-3] * 3 + [1e-3] * 3 + [5e-2] * 3 + [2e-2] * 3 + [2e-2] * 3) ** 2)
T = np.arange(0.0, 0.105, 0.005)
W = np.tile([0.01, -0.02, 0.03], (T.size, 1))
A = np.tile([0.0, 0.0, 9.81], (T.size, 1))


@pytest.fixture(scope="module")
def prop():
    return Propagator(LocalFrame(), NOISE, backend="reference")


def state0(t=0.0):
    return NominalState(q=[0, 0, 0, 1], t=t)


def fed_filter(prop, **kw):
    f = Filter(prop, state0(), P0, **kw)
    f.feed_imu(T, W, A)
    return f


# ------------------------------------------------------------------ 15.13 non-finite times
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nominal_state_rejects_non_finite_time(bad):
    with pytest.raises(NonFiniteTimeError, match=r"NominalState\.t must be a finite time") as ei:
        NominalState(q=[0, 0, 0, 1], t=bad)
    assert isinstance(ei.value, TimestampError) and isinstance(ei.value, ValueError)
    with pytest.raises(NonFiniteTimeError, match=r"ClonePose\.t"):
        ClonePose(t=bad, q=[0, 0, 0, 1], p=[0, 0, 0])


def test_nominal_state_field_errors_name_the_field():
    with pytest.raises(NonFiniteError, match=r"NominalState\.v must be finite"):
        NominalState(q=[0, 0, 0, 1], v=[0, np.nan, 0])
    with pytest.raises(ArgumentError, match=r"NominalState\.p must have 3 elements"):
        NominalState(q=[0, 0, 0, 1], p=[0, 0])
    with pytest.raises(ArgumentError, match="zero quaternion"):
        NominalState(q=[0, 0, 0, 0])


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_propagate_rejects_non_finite_t_end(prop, bad):
    with pytest.raises(NonFiniteTimeError, match="t_end must be a finite time"):
        prop.propagate(state0(), P0, T, W, A, t_end=bad)
    with pytest.raises(NonFiniteTimeError, match="t_target must be a finite time"):
        prop.predict_pose(state0(), T, W, A, bad)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_filter_time_entry_points_reject_non_finite_times(prop, bad):
    f = fed_filter(prop)
    with pytest.raises(NonFiniteTimeError, match="propagation target t must be a finite time"):
        f.propagate_to(bad)
    with pytest.raises(NonFiniteTimeError, match="predict_pose t"):
        f.predict_pose(bad)
    with pytest.raises(NonFiniteTimeError, match="propagate_and_clone t_cam"):
        f.propagate_and_clone(bad)
    with pytest.raises(NonFiniteTimeError, match=r"IMU sample 1 of this call: non-finite time nan|IMU sample 1 of this call: non-finite time inf"):
        f.feed_imu([0.2, bad], np.zeros((2, 3)), A[:2])
    assert f.t == 0.0 and f.n_clones == 0 and f.buffer_size == T.size  # nothing changed


# ------------------------------------------------------------------ 15.14 R and S
def _meas(R, name="fix"):
    return Measurement(residual=np.zeros(3), H={"p": np.eye(3)}, R=R, name=name)


@pytest.mark.parametrize(
    "R, what",
    [(-np.eye(3), "not positive definite"), (np.diag([1.0, 0.0, 1.0]), "not positive definite"),
     (np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "not symmetric"),
     (np.diag([1.0, np.nan, 1.0]), "R is not finite")],
)
def test_ekf_update_rejects_R_that_is_not_spd(R, what):
    with pytest.raises(CovarianceError, match=f"measurement 'fix': .*{what}"):
        ekf_update(state0(), P0, _meas(R))


def test_ekf_update_rejects_S_that_is_not_pd():
    P = P0.copy()
    P[12, 12] = -1.0  # a broken P: the position variance negative
    with pytest.raises(CovarianceError, match=r"measurement 'fix': the innovation covariance S .* not positive definite"):
        ekf_update(state0(), P, _meas(1e-4 * np.eye(3)))


# ------------------------------------------------------------------ 15.15 messages and classes
def test_nan_residual_or_H_names_the_measurement():
    m = Measurement(residual=[0.0, np.nan, 0.0], H={"p": np.eye(3)}, R=np.eye(3), name="gps")
    with pytest.raises(MeasurementError, match=r"measurement 'gps': residual\[1\] = nan"):
        ekf_update(state0(), P0, m)
    H = np.eye(3)
    H[2, 0] = np.inf
    m = Measurement(residual=np.zeros(3), H={"p": H}, R=np.eye(3))
    with pytest.raises(MeasurementError, match=r"measurement \(unnamed\): H\[2, 12\] = inf"):
        ekf_update(state0(), P0, m)


def test_position_update_of_a_missing_clone():
    with pytest.raises(CloneIndexError, match=r"PositionUpdate\(clone=0\).* window of 0 clones .*propagate_and_clone") as ei:
        ekf_update(state0(), P0, PositionUpdate(p_G=np.zeros(3), clone=0))
    assert isinstance(ei.value, IndexError) and isinstance(ei.value, EskfError)


def test_h_block_beyond_the_window():
    m = Measurement(residual=np.zeros(3), H={"clone1.p": np.eye(3)}, R=np.eye(3), name="vo")
    with pytest.raises(MeasurementError, match=r"measurement 'vo': H block 'clone1.p' needs an error state of dimension 27, P has 15 \(0 clones\)"):
        ekf_update(state0(), P0, m)


def test_unknown_block_key_error_reads_plainly():
    with pytest.raises(BlockKeyError) as ei:
        block_slice("velocity")
    assert isinstance(ei.value, KeyError)
    assert str(ei.value).startswith("unknown error-state block 'velocity'; expected one of")


def test_filter_marginalize_and_blocks_out_of_range(prop):
    f = fed_filter(prop)
    with pytest.raises(CloneIndexError, match="clone index 0 out of range for a window of 0 clones"):
        f.marginalize(0)
    with pytest.raises(BlockKeyError, match="no clone at t = 0.5 s"):
        f.marginalize(ClonePose(t=0.5, q=[0, 0, 0, 1], p=[0, 0, 0]))
    with pytest.raises(CloneIndexError):
        f.block("clone-1")
    with pytest.raises(CloneIndexError):
        f.clone_block(3)
    f.propagate_and_clone(0.05)
    with pytest.raises(CloneIndexError, match="clone index 2 out of range for a window of 1 clones"):
        f.marginalize(2)
    res = f.update(PositionUpdate(p_G=np.zeros(3), clone=-1, sigma=0.1))
    assert res.accepted and res.name == "position(clone0)"


def test_hook_returning_the_wrong_type():
    class Bad:
        def measurement(self, state, clones):
            return (np.zeros(3), np.eye(3))

    with pytest.raises(ArgumentError, match=r"Bad.measurement\(\) returned tuple; expected a Measurement or None"):
        ekf_update(state0(), P0, Bad())


def test_zero_velocity_update_still_accepted():
    res = ekf_update(state0(), P0, ZeroVelocityUpdate(0.01))
    assert res.accepted and res.nis == 0.0


# ------------------------------------------------------------------ 15.16 input covariance
@pytest.mark.parametrize("backend", ["reference", "auto"])
def test_propagate_reports_the_input_asymmetry(backend):
    prop = Propagator(LocalFrame(), NOISE, backend=backend)
    P = P0.copy()
    P[12, 13] += 1e-13  # round-off size: accepted, symmetrised, reported
    res = prop.propagate(state0(), P, T, W, A)
    assert res.health.input_asymmetry == pytest.approx(1e-13, rel=1e-6)
    assert res.health.asymmetry == 0.0
    assert prop.propagate(state0(), P0, T, W, A).health.input_asymmetry == 0.0


@pytest.mark.parametrize(
    "edit, what",
    [(lambda P: P.__setitem__((0, 5), 1e-6), r"P is not symmetric: \|P\[0, 5\] - P\[5, 0\]\| = 1e-06"),
     (lambda P: P.__setitem__((3, 3), -1e-4), "P is not positive semi-definite: smallest eigenvalue -0.0001"),
     (lambda P: P.__setitem__((7, 7), np.nan), r"P\[7, 7\] = nan; a covariance must be finite")],
)
def test_bad_input_covariance_is_rejected(prop, edit, what):
    P = P0.copy()
    edit(P)
    with pytest.raises(CovarianceError, match=what):
        prop.propagate(state0(), P, T, W, A)
    with pytest.raises(CovarianceError, match=what):
        Filter(prop, state0(), P)


def test_filter_symmetrises_and_keeps_the_input_asymmetry(prop):
    P = P0.copy()
    P[1, 0] += 2e-14
    f = Filter(prop, state0(), P)
    assert f.input_asymmetry == pytest.approx(2e-14, rel=1e-6)
    assert np.array_equal(f.P, f.P.T)
    assert Filter(prop, state0(), P0).input_asymmetry == 0.0


def test_zero_variance_blocks_are_accepted(prop):
    P = P0.copy()
    P[3:6, 3:6] = 0.0  # biases known exactly: PSD, not PD
    res = prop.propagate(state0(), P, T, W, A)
    assert res.health.psd


def test_non_finite_P_in_an_update_is_named():
    P = P0.copy()
    P[0, 0] = np.nan
    with pytest.raises(NonFiniteError, match=r"measurement 'fix': P\[0, 0\] = nan; the covariance must be finite"):
        ekf_update(state0(), P, _meas(1e-4 * np.eye(3)))
