r"""Properties of the core math a careful engineer would state (issue 21's survivors).

Quaternions: the identity, ``quat_log`` by complex step against central differences (the branch
its docstring promises) and at an exact half-turn, slerp endpoints / midpoint / constant rate, the
copy semantics of the Hamilton conversion. State: ⊞/⊟ round trips on every block with the sign of
each. Updates: a full-width ``H`` and its shape check. Noise: zero densities. Frames: the ENU/NED
gravity vectors and a read-only ``ω_G``. Expected values come from ``tests/oracles.py``, from
geometry or are written by hand, never from the module under test.
"""

import numpy as np
import oracles as o
import pytest

import eskf.quaternion as Q
from eskf.clones import augment_clone, clone_jacobian, remove_clone
from eskf.earth import ConstantGravity, Wgs84Gravitation
from eskf.frames import EcefFrame, FrameModel, InertialFrame, LocalFrame, make_gravity
from eskf.noise import ImuNoise
from eskf.state import (
    ClonePose,
    NominalState,
    block_slice,
    clone_slice,
    n_clones,
)
from eskf.update import Measurement, assemble_jacobian, ekf_update

RNG = np.random.default_rng(2121)
BLOCKS = {"theta": slice(0, 3), "bg": slice(3, 6), "v": slice(6, 9), "ba": slice(9, 12), "p": slice(12, 15)}


def _angle(q1, q2):
    return np.linalg.norm(o.qlog(o.qmul(q1, o.qinv(q2))))


# ------------------------------------------------------------------------------ quaternions


def test_identity_quaternion():
    """quat_identity() = [0, 0, 0, 1]: C = I, q ⊗ 1 = 1 ⊗ q = q, log = 0; a fresh array each call."""
    e = Q.quat_identity()
    np.testing.assert_array_equal(e, [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(Q.quat_to_rot(e), np.eye(3))
    q = o.qnormalize(RNG.normal(size=4))
    np.testing.assert_allclose(Q.quat_multiply(q, e), q, atol=1e-16)
    np.testing.assert_allclose(Q.quat_multiply(e, q), q, atol=1e-16)
    e[3] = 5.0
    np.testing.assert_array_equal(Q.quat_identity(), [0.0, 0.0, 0.0, 1.0])


def _log_jacobians(q, h_cs=1e-30, h_fd=1e-7):
    """∂ log(q)/∂q (3, 4) by complex step and by central differences (q need not be unit:
    log is invariant to a positive scale, and both schemes differentiate the same function)."""
    J_cs, J_fd = np.empty((3, 4)), np.empty((3, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1.0
        J_cs[:, j] = Q.quat_log(q + 1j * h_cs * e).imag / h_cs
        J_fd[:, j] = (Q.quat_log(q + h_fd * e) - Q.quat_log(q - h_fd * e)) / (2 * h_fd)
    return J_cs, J_fd


@pytest.mark.parametrize("angle", [0.3, 1.7, 3.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_quat_log_complex_step_matches_central_differences(angle, sign):
    """The complex-step derivative of quat_log (its complex branch) equals central differences
    (1e-7 relative) for rotations below π, on both hemispheres (q and −q); its real part is the
    real log."""
    axis = np.array([0.48, -0.6, 0.64])
    q = sign * o.qexp(angle * axis)
    J_cs, J_fd = _log_jacobians(q)
    assert np.abs(J_cs - J_fd).max() < 1e-7 * np.abs(J_fd).max()
    np.testing.assert_allclose(Q.quat_log(q.astype(complex)).real, angle * axis, atol=1e-14)
    # φ = 2 atan2(|qv|, q4) qv/|qv| gives ∂φ/∂q4 = −2 qv / |q|² (hand-derived): −2 sign sin(θ/2) u
    np.testing.assert_allclose(J_cs[:, 3], -2.0 * sign * np.sin(angle / 2.0) * axis, rtol=0, atol=1e-14)


def test_quat_log_complex_step_small_angle_series():
    """Below the small-angle threshold the series branch runs: ∂log/∂qv = 2/q4 I and
    ∂log/∂q4 = −2 qv / q4² (derivative of 2 qv / q4), by complex step."""
    qv = 1e-10 * np.array([0.36, -0.48, 0.8])
    q = np.r_[qv, np.sqrt(1.0 - qv @ qv)]
    J_cs, _ = _log_jacobians(q)
    np.testing.assert_allclose(J_cs[:, :3], 2.0 / q[3] * np.eye(3), rtol=0, atol=1e-12)
    np.testing.assert_allclose(J_cs[:, 3], -2.0 * qv / q[3] ** 2, rtol=0, atol=1e-18)
    np.testing.assert_allclose(Q.quat_log(q), 2.0 * qv, rtol=1e-12, atol=0)


@pytest.mark.parametrize("axis", [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.6, 0.0, -0.8], [0.48, -0.6, 0.64]])
def test_quat_log_exact_half_turn(axis):
    """q = [u, 0] is a rotation by exactly π about u: log = π u (either sign of q gives ±π u, the
    same rotation), with no floating-point warning; exp(log(q)) is the same rotation."""
    u = np.asarray(axis)
    q = np.r_[u, 0.0]
    with np.errstate(all="raise"):
        phi = Q.quat_log(q)
        phi_neg = Q.quat_log(-q)
        batch = Q.quat_log(np.stack([q, o.qexp(0.2 * u)]))
    np.testing.assert_allclose(phi, np.pi * u, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.abs(phi_neg), np.pi * np.abs(u), rtol=0, atol=1e-15)
    np.testing.assert_allclose(batch, [np.pi * u, 0.2 * u], rtol=0, atol=1e-15)
    np.testing.assert_allclose(o.rotmat(Q.quat_exp(phi)), o.rotmat(q), atol=1e-15)


def test_quat_log_of_identity_is_zero_without_warning():
    """log([0, 0, 0, ±1]) = 0 exactly, no division warning from the unused branch."""
    with np.errstate(all="raise"):
        np.testing.assert_array_equal(Q.quat_log(np.array([0.0, 0.0, 0.0, 1.0])), np.zeros(3))
        np.testing.assert_array_equal(Q.quat_log(np.array([0.0, 0.0, 0.0, -1.0])), np.zeros(3))


def test_slerp_endpoints_midpoint_and_constant_rate():
    """quat_slerp: α = 0 → q0, α = 1 → q1 (as rotations); the angle from q0 grows linearly in α
    about a fixed axis (constant angular rate); the midpoint is equidistant; the shorter arc is
    taken whatever the sign of q1; the result is unit with q4 ≥ 0."""
    q0 = o.qnormalize(np.array([0.1, -0.4, 0.3, 0.8]))
    d = np.array([0.9, 0.5, -1.1])  # rotation vector from q0 to q1 (|d| ≈ 1.5 rad), in {I} of q0
    q1 = o.qmul(o.qexp(d), q0)
    for q1_signed in (q1, -q1):
        np.testing.assert_allclose(Q.quat_slerp(q0, q1_signed, 0.0), q0, atol=1e-15)
        assert _angle(Q.quat_slerp(q0, q1_signed, 1.0), q1) < 1e-14
        alphas = np.linspace(0.0, 1.0, 9)
        qs = Q.quat_slerp(np.tile(q0, (9, 1)), np.tile(q1_signed, (9, 1)), alphas)
        for a, qa in zip(alphas, qs, strict=True):
            np.testing.assert_allclose(o.qlog(o.qmul(qa, o.qinv(q0))), a * d, atol=1e-14)
            assert qa[3] >= 0.0 and np.linalg.norm(qa) == pytest.approx(1.0, abs=1e-15)
        mid = Q.quat_slerp(q0, q1_signed, 0.5)
        assert _angle(mid, q0) == pytest.approx(_angle(q1, mid), abs=1e-14)
        assert _angle(mid, q0) == pytest.approx(0.5 * np.linalg.norm(d), abs=1e-14)


def test_hamilton_xyzw_is_a_copy_with_the_same_numbers():
    """quat_to_hamilton returns the same four numbers (conventions §4) as a new, writable
    float array: writing to it leaves the state's read-only quaternion untouched."""
    x = NominalState(q=o.qnormalize(RNG.normal(size=4)))
    h = Q.quat_to_hamilton(x.q)
    np.testing.assert_array_equal(h, x.q)
    assert h.dtype == np.float64 and h.flags.writeable and not np.shares_memory(h, x.q)
    before = x.q.copy()
    h[:] = 0.0
    np.testing.assert_array_equal(x.q, before)
    src = np.array([0.0, 0.0, 0.6, 0.8])
    out = Q.quat_to_hamilton(src)
    src[0] = 1.0
    np.testing.assert_array_equal(out, [0.0, 0.0, 0.6, 0.8])
    np.testing.assert_array_equal(Q.quat_to_hamilton([0, 0, 0, 1]), [0.0, 0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------ state ⊞ / ⊟


def _random_state():
    return NominalState(q=o.qnormalize(RNG.normal(size=4)), bg=RNG.normal(size=3) * 1e-2, v=RNG.normal(size=3),
                        ba=RNG.normal(size=3) * 1e-1, p=RNG.normal(size=3) * 100.0, t=12.5)


@pytest.mark.parametrize("block", list(BLOCKS))
def test_nominal_boxplus_boxminus_each_block(block):
    """For an error in one block only: (x ⊞ δ) ⊟ x = δ, x ⊟ (x ⊞ δ) = −δ (to first order for θ),
    the other fields unchanged, and the sign of each block: additive blocks move by +δ,
    the attitude as q = exp_q(δθ) ⊗ q̂ (oracle)."""
    x = _random_state()
    sl = BLOCKS[block]
    dx = np.zeros(15)
    dx[sl] = np.array([0.03, -0.02, 0.05])
    y = x.boxplus(dx)
    np.testing.assert_allclose(y.boxminus(x), dx, rtol=0, atol=1e-13)
    back = x.boxminus(y)
    np.testing.assert_allclose(back, -dx, rtol=0, atol=1e-13)
    assert y.t == x.t
    for name, s in BLOCKS.items():
        if name == "theta":
            expected_q = o.qnormalize(o.qmul(o.qexp(dx[s]), x.q))
            np.testing.assert_allclose(y.q, expected_q, atol=1e-15)
        else:
            np.testing.assert_allclose(getattr(y, name) - getattr(x, name), dx[s], rtol=0, atol=1e-13)
    np.testing.assert_allclose(x.boxplus(y.boxminus(x)).to_vector(), y.to_vector(), atol=1e-15)


def test_nominal_boxplus_rejects_a_wrong_shape_and_to_vector_round_trips():
    """boxplus needs a (15,) error; from_vector(to_vector(x)) = x; identity() is at rest."""
    x = _random_state()
    with pytest.raises(ValueError, match="15"):
        x.boxplus(np.zeros(14))
    y = NominalState.from_vector(x.to_vector(), t=x.t)
    np.testing.assert_array_equal(y.to_vector(), x.to_vector())
    with pytest.raises(ValueError, match="16"):
        NominalState.from_vector(np.zeros(15))
    e = NominalState.identity(t=3.0)
    np.testing.assert_array_equal(e.to_vector(), np.r_[0, 0, 0, 1.0, np.zeros(12)])
    assert e.t == 3.0
    np.testing.assert_allclose(x.R_GI, o.rotmat(x.q).T, atol=1e-15)
    np.testing.assert_allclose(x.C_IG, o.rotmat(x.q), atol=1e-15)


def test_nominal_state_validates_and_freezes_its_fields():
    """q is normalised to the canonical sign; every field is a read-only copy; bad shapes and
    non-finite values are rejected with the field's name."""
    src = np.array([0.0, 0.0, -0.6, -0.8]) * 2.0
    bg = np.array([1.0, 2.0, 3.0])
    x = NominalState(q=src, bg=bg, t=1)
    np.testing.assert_allclose(x.q, [0.0, 0.0, 0.6, 0.8], atol=1e-16)
    bg[0] = 9.0
    assert x.bg[0] == 1.0 and isinstance(x.t, float)
    for name in ("q", "bg", "v", "ba", "p"):
        with pytest.raises(ValueError):
            getattr(x, name)[0] = 1.0
    with pytest.raises(ValueError, match="bg"):
        NominalState(q=[0, 0, 0, 1], bg=[1.0, 2.0])
    with pytest.raises(ValueError, match="p"):
        NominalState(q=[0, 0, 0, 1], p=[1.0, np.nan, 0.0])
    np.testing.assert_array_equal(NominalState(q=[0, 0, 0, 1]).p, np.zeros(3))


@pytest.mark.parametrize("block", ["theta", "p"])
def test_clone_pose_boxplus_boxminus_each_block(block):
    """ClonePose ⊞/⊟ on [δθ_c, p̃_c]: round trips, sign (+δ on p; exp_q(δθ) ⊗ q on the attitude),
    and ClonePose.of copies the pose and time of a state."""
    x = _random_state()
    c = ClonePose.of(x)
    np.testing.assert_array_equal(c.q, x.q)
    np.testing.assert_array_equal(c.p, x.p)
    assert c.t == x.t
    dx = np.zeros(6)
    sl = slice(0, 3) if block == "theta" else slice(3, 6)
    dx[sl] = [0.02, 0.04, -0.03]
    d = c.boxplus(dx)
    np.testing.assert_allclose(d.boxminus(c), dx, rtol=0, atol=1e-13)
    np.testing.assert_allclose(c.boxminus(d), -dx, rtol=0, atol=1e-13)
    np.testing.assert_allclose(d.p - c.p, dx[3:6], rtol=0, atol=1e-13)
    np.testing.assert_allclose(d.q, o.qnormalize(o.qmul(o.qexp(dx[:3]), c.q)), atol=1e-15)
    assert d.t == c.t


def test_state_layout_helpers():
    """clone_slice / block_slice / n_clones: layout 15 + 6K, validation of bad names and sizes."""
    assert clone_slice(1) == slice(21, 27)
    assert clone_slice(0, "theta") == slice(15, 18) and clone_slice(0, "p") == slice(18, 21)
    assert block_slice("clone3") == slice(33, 39)
    assert block_slice("clone1.theta") == slice(21, 24) and block_slice("clone1.p") == slice(24, 27)
    for name, sl in BLOCKS.items():
        assert block_slice(name) == sl
    for bad in ("clonex", "vel", "clone1.v"):
        with pytest.raises(KeyError):
            block_slice(bad)
    with pytest.raises(IndexError):
        clone_slice(-1)
    assert [n_clones(15 + 6 * k) for k in range(4)] == [0, 1, 2, 3]
    for bad in (14, 16, 20, 9):
        with pytest.raises(ValueError):
            n_clones(bad)


def test_clone_augment_and_remove_validate():
    """augment_clone appends exactly [δθ, p̃] (J selects them), remove_clone inverts it; wrong
    dimensions and clone indices are rejected."""
    P = RNG.normal(size=(21, 21))
    P = P @ P.T
    P_aug, J = augment_clone(None, P)
    np.testing.assert_array_equal(J, clone_jacobian(21))
    assert J.shape == (6, 21) and J[:3, :3].tolist() == np.eye(3).tolist() and J[3:, 12:15].tolist() == np.eye(3).tolist()
    assert np.count_nonzero(J) == 6
    np.testing.assert_allclose(P_aug[21:, 21:], J @ P @ J.T, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(P_aug[21:, :21], P_aug[:21, 21:].T)
    np.testing.assert_array_equal(remove_clone(P_aug, 1), P)
    np.testing.assert_array_equal(remove_clone(P_aug, 0), P_aug[np.ix_(np.r_[0:15, 21:27], np.r_[0:15, 21:27])])
    with pytest.raises(ValueError):
        augment_clone(None, np.eye(16))
    with pytest.raises(IndexError):
        remove_clone(P_aug, 2)
    with pytest.raises(IndexError):
        remove_clone(P_aug, -1)


# ------------------------------------------------------------------------------ update


def _spd(n):
    A = RNG.normal(size=(n, n))
    return 1e-2 * (A @ A.T / n + 0.1 * np.eye(n))


def test_assemble_jacobian_full_width_and_shape_checks():
    """A full-width H (m, n) is used as given; any other width or height is rejected naming the
    expected shape; named blocks land in their columns and overlapping blocks add up."""
    m, n = 2, 21
    H = RNG.normal(size=(m, n))
    np.testing.assert_array_equal(assemble_jacobian(H, n, m), H)
    for bad in ((m, n - 1), (m, n + 6), (m + 1, n), (n, m)):
        with pytest.raises(ValueError, match=rf"\({m}, {n}\)"):
            assemble_jacobian(np.zeros(bad), n, m)
    A, B = RNG.normal(size=(m, 6)), RNG.normal(size=(m, 3))
    out = assemble_jacobian({"clone0": A, "clone0.p": B, "bg": B}, n, m)
    expected = np.zeros((m, n))
    expected[:, 15:21] = A
    expected[:, 18:21] += B
    expected[:, 3:6] = B
    np.testing.assert_array_equal(out, expected)
    with pytest.raises(ValueError, match="clone1"):
        assemble_jacobian({"clone1": A}, n, m)
    with pytest.raises(ValueError, match="v"):
        assemble_jacobian({"v": np.zeros((m, 2))}, n, m)
    with pytest.raises(ValueError):
        assemble_jacobian({"v": np.zeros((m + 1, 3))}, n, m)


def test_update_with_full_width_H_equals_named_blocks():
    """ekf_update with a full-width H gives the same result as the same H by named blocks, and
    is the textbook Kalman gain K = P Hᵀ (H P Hᵀ + R)⁻¹ applied to the residual."""
    x = _random_state()
    clones = (ClonePose.of(x.boxplus(RNG.normal(size=15) * 0.01)),)
    P = _spd(21)
    r = np.array([0.2, -0.1])
    Hv, Hc = RNG.normal(size=(2, 3)), RNG.normal(size=(2, 6))
    H = np.zeros((2, 21))
    H[:, 6:9] = Hv
    H[:, 15:21] = Hc
    R = np.diag([0.01, 0.02])
    full = ekf_update(x, P, Measurement(r, H, R), clones=clones)
    named = ekf_update(x, P, Measurement(r, {"v": Hv, "clone0": Hc}, R), clones=clones)
    np.testing.assert_allclose(full.dx, named.dx, atol=1e-15)
    np.testing.assert_allclose(full.P, named.P, atol=1e-15)
    S = H @ P @ H.T + R
    np.testing.assert_allclose(full.dx, P @ H.T @ np.linalg.solve(S, r), rtol=1e-12, atol=1e-15)
    assert full.accepted and full.dof == 2
    with pytest.raises(ValueError):
        ekf_update(x, P, Measurement(r, H[:, :15], R), clones=clones)
    with pytest.raises(ValueError, match="clone"):
        ekf_update(x, P, Measurement(r, H, R), clones=())


def test_update_hook_returning_none_skips():
    """A hook that returns None leaves state and covariance as they are, NIS NaN, dof 0."""

    class Skip:
        def measurement(self, state, clones):
            return None

    x = _random_state()
    P = _spd(15)
    res = ekf_update(x, P, Skip())
    assert not res.accepted and not res.gated and res.dof == 0 and np.isnan(res.nis)
    assert res.state is x
    np.testing.assert_array_equal(res.P, P)


def test_measurement_validates_shapes():
    """R must be (m, m) for a residual of m; a scalar residual is a 1-vector."""
    m = Measurement(0.5, {"p": np.ones((1, 3))}, 0.01)
    assert m.residual.shape == (1,) and m.R.shape == (1, 1)
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        Measurement(np.zeros(2), np.zeros((2, 15)), np.eye(3))
    with pytest.raises(ValueError, match="vector"):
        Measurement(np.zeros((2, 2)), np.zeros((4, 15)), np.eye(4))


# ------------------------------------------------------------------------------ noise


def test_zero_density_is_allowed_and_gives_exact_zeros():
    """A sensor without bias walk (σ = 0) is valid: its Qc blocks and per-sample sigmas are 0
    exactly, the others are untouched; negative, NaN, inf or non-numeric densities are rejected
    naming the key, and so is a zero or negative inflation."""
    n = ImuNoise(2e-4, 0.0, 3e-3, 0)
    np.testing.assert_array_equal(np.diag(n.Qc), np.repeat([4e-8, 0.0, 9e-6, 0.0], 3))
    assert n.Qc.shape == (12, 12) and np.count_nonzero(n.Qc - np.diag(np.diag(n.Qc))) == 0
    sg, sbg, sa, sba = n.discrete_sigmas(0.01)
    assert (sbg, sba) == (0.0, 0.0)
    assert sg == pytest.approx(2e-4 / 0.1, rel=1e-15) and sa == pytest.approx(3e-3 / 0.1, rel=1e-15)
    assert isinstance(n.accelerometer_random_walk, float)
    zero = ImuNoise(0.0, 0.0, 0.0, 0.0)
    np.testing.assert_array_equal(zero.Qc, np.zeros((12, 12)))
    for i, key in enumerate(("gyroscope_noise_density", "gyroscope_random_walk",
                             "accelerometer_noise_density", "accelerometer_random_walk")):
        for bad in (-1e-9, np.nan, np.inf, "abc", None):
            args = [1e-3] * 4
            args[i] = bad
            with pytest.raises(ValueError, match=key):
                ImuNoise(*args)
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="inflation"):
            ImuNoise(1e-3, 1e-3, 1e-3, 1e-3, inflation=bad)
    with pytest.raises(ValueError, match="dt"):
        n.discrete_sigmas(0.0)


def test_from_kalibr_file_and_missing_keys(tmp_path):
    """from_kalibr reads a Kalibr imu.yaml path (other keys ignored) and names missing keys."""
    f = tmp_path / "imu.yaml"
    f.write_text("rostopic: /imu0\nupdate_rate: 200.0\ngyroscope_noise_density: 1.0e-4\n"
                 "gyroscope_random_walk: 2.0e-6\naccelerometer_noise_density: 3.0e-3\n"
                 "accelerometer_random_walk: 4.0e-5\n", encoding="utf-8")
    n = ImuNoise.from_kalibr(f, inflation=2.0)
    assert n.sigmas == pytest.approx((2e-4, 4e-6, 6e-3, 8e-5), rel=1e-15)
    assert ImuNoise.from_kalibr(str(f)).inflation == 1.0
    with pytest.raises(ValueError, match="accelerometer_random_walk"):
        ImuNoise.from_kalibr({"gyroscope_noise_density": 1, "gyroscope_random_walk": 1,
                              "accelerometer_noise_density": 1})
    assert ImuNoise(1, 1, 1, 1).inflated(3.0).inflated(2.0).inflation == 6.0


# ------------------------------------------------------------------------------ frames


def test_local_frame_gravity_vectors():
    """LocalFrame.enu() has g_G = (0, 0, −g) (down in a z-up frame), .ned() (0, 0, +g); the sign
    of the argument does not matter; the default is ENU with 9.81; a local frame does not rotate."""
    np.testing.assert_array_equal(LocalFrame.enu().gravity_at(np.zeros(3)), [0.0, 0.0, -9.81])
    np.testing.assert_array_equal(LocalFrame.enu(9.80665).gravity_at(np.zeros(3)), [0.0, 0.0, -9.80665])
    np.testing.assert_array_equal(LocalFrame.enu(-9.8).gravity_at(np.zeros(3)), [0.0, 0.0, -9.8])
    np.testing.assert_array_equal(LocalFrame.ned().gravity_at(np.zeros(3)), [0.0, 0.0, 9.81])
    np.testing.assert_array_equal(LocalFrame.ned(-9.7).gravity_at(np.zeros(3)), [0.0, 0.0, 9.7])
    np.testing.assert_array_equal(LocalFrame().gravity_at(np.zeros(3)), [0.0, 0.0, -9.81])
    f = LocalFrame.enu()
    assert isinstance(f, LocalFrame) and f.name == "local" and not f.rotating
    np.testing.assert_array_equal(f.omega_G, np.zeros(3))
    np.testing.assert_array_equal(f.gravity_gradient(np.ones(3)), np.zeros((3, 3)))
    g = f.gravity_at(np.zeros((4, 3)))
    assert g.shape == (4, 3) and g.flags.writeable
    np.testing.assert_array_equal(g, np.tile([0.0, 0.0, -9.81], (4, 1)))


def test_omega_G_is_read_only_and_not_aliased():
    """ω_G of a frame cannot be changed in place (a silent change would desynchronise the cached
    ⌊ω_G×⌋), and the caller's array is copied."""
    f = EcefFrame()
    np.testing.assert_array_equal(f.omega_G, [0.0, 0.0, 7.292115e-5])
    with pytest.raises(ValueError):
        f.omega_G[2] = 0.0
    w = np.array([1e-4, 0.0, 2e-4])
    g = FrameModel((0.0, 0.0, -9.81), w)
    w[0] = 1.0
    np.testing.assert_array_equal(g.omega_G, [1e-4, 0.0, 2e-4])
    assert g.rotating and f.rotating and f.name == "ecef"
    assert EcefFrame(earth_rate=1e-3).omega_G.tolist() == [0.0, 0.0, 1e-3]
    assert not EcefFrame(earth_rate=0.0).rotating
    inertial = InertialFrame()
    assert not inertial.rotating and inertial.name == "inertial"
    assert isinstance(inertial.gravity, Wgs84Gravitation)


def test_make_gravity_accepts_names_vectors_and_models():
    """'wgs84' / 'WGS-84' give the WGS-84 gravitation; a model passes through; a constant vector
    becomes ConstantGravity; anything else is rejected."""
    assert isinstance(make_gravity("wgs84"), Wgs84Gravitation)
    assert isinstance(make_gravity("WGS-84"), Wgs84Gravitation)
    model = Wgs84Gravitation()
    assert make_gravity(model) is model
    c = make_gravity([0, 0, -9.8])
    assert isinstance(c, ConstantGravity) and c.vector == (0.0, 0.0, -9.8)
    for bad in ("egm96", [0.0, -9.8], [0.0, 0.0, np.nan], [[0.0, 0.0, 1.0]]):
        with pytest.raises(ValueError):
            make_gravity(bad)
    assert isinstance(EcefFrame().gravity, Wgs84Gravitation)
    assert isinstance(EcefFrame(gravity=[0.0, 0.0, -9.8]).gravity, ConstantGravity)


def test_constant_gravity_model():
    """ConstantGravity: the vector everywhere (batched, float), zero gradient, hashable value."""
    c = ConstantGravity(np.array([1, 2, 3]))
    assert c.vector == (1.0, 2.0, 3.0) and all(isinstance(v, float) for v in c.vector)
    assert not c.position_dependent and Wgs84Gravitation().position_dependent
    np.testing.assert_array_equal(c.at(np.zeros((2, 3))), [[1.0, 2.0, 3.0]] * 2)
    np.testing.assert_array_equal(c.gradient(np.zeros(3)), np.zeros((3, 3)))
    assert hash(c) == hash(ConstantGravity((1.0, 2.0, 3.0)))
    assert ConstantGravity().vector == (0.0, 0.0, -9.81)


# ------------------------------------------------------------------------------ dtypes, batches, messages


def test_linear_matrix_forms_keep_complex_parts_and_batch():
    """skew, Ω, Ξ, L and R are linear in their argument, so M(x + iy) = M(x) + i M(y) (what the
    complex-step tests rely on); a stack (N, ·) gives the stack of the single results."""
    x, y = RNG.normal(size=4), RNG.normal(size=4)
    for fn, k in ((Q.skew, 3), (Q.omega_matrix, 3), (Q.xi_matrix, 4), (Q.quat_left_matrix, 4),
                  (Q.quat_right_matrix, 4)):
        Mz = fn(x[:k] + 1j * y[:k])
        np.testing.assert_allclose(Mz.real, fn(x[:k]), atol=1e-15)
        np.testing.assert_allclose(Mz.imag, fn(y[:k]), atol=1e-15)
        stack = RNG.normal(size=(5, k))
        np.testing.assert_array_equal(fn(stack), np.array([fn(s) for s in stack]))


def test_exp_at_tiny_angles_is_the_closed_form_to_the_last_bit_and_warning_free():
    """Below the series threshold exp_q equals [sin(θ/2)/θ φ, cos(θ/2)] to 2 ulp, and the
    identity (φ = 0) is computed without a floating-point warning."""
    axis = np.array([0.36, -0.48, 0.8])
    for theta in (1e-9, 5e-9, 9.9e-9):
        q = Q.quat_exp(theta * axis)
        np.testing.assert_allclose(q[:3], np.sin(theta / 2) / theta * theta * axis, rtol=5e-16, atol=0)
        assert q[3] == np.cos(theta / 2)
    with np.errstate(all="raise"):
        np.testing.assert_array_equal(Q.quat_exp(np.zeros(3)), [0.0, 0.0, 0.0, 1.0])
        np.testing.assert_array_equal(Q.quat_exp(np.zeros((2, 3))), [[0.0, 0.0, 0.0, 1.0]] * 2)


def test_conversions_return_float_arrays_and_batch():
    """Integer input comes back as float64; wxyz ↔ xyzw conversions work on stacks (N, 4)."""
    assert Q.quat_to_hamilton([0, 0, 0, 1]).dtype == np.float64
    assert Q.quat_to_hamilton([0, 0, 0, 1], scalar_first=True).dtype == np.float64
    np.testing.assert_array_equal(Q.quat_to_hamilton([0, 0, 0, 1], scalar_first=True), [1.0, 0.0, 0.0, 0.0])
    qs = o.qnormalize(RNG.normal(size=(4, 4)))
    wxyz = Q.quat_to_hamilton(qs, scalar_first=True)
    np.testing.assert_array_equal(wxyz, qs[:, [3, 0, 1, 2]])
    np.testing.assert_allclose(Q.quat_from_hamilton(wxyz, scalar_first=True), qs, atol=1e-15)


def test_covariance_and_measurement_inputs_are_float64():
    """Integer matrices are accepted and taken as float64: a measurement's residual and R, a
    full-width H, an unchanged (skipped) covariance, a clone's marginalised covariance, a position
    fix given as a column; measurement names tell what was applied."""
    m = Measurement([1, 2], np.eye(2, 15, dtype=int), [[1, 0], [0, 1]])
    assert m.residual.dtype == np.float64 and m.R.dtype == np.float64
    assert assemble_jacobian(np.eye(2, 15, dtype=int), 15, 2).dtype == np.float64
    assert remove_clone(np.eye(21, dtype=int), 0).dtype == np.float64

    class Skip:
        def measurement(self, state, clones):
            return None

    assert ekf_update(NominalState.identity(), np.eye(15, dtype=int), Skip()).P.dtype == np.float64
    from eskf.update import PositionUpdate, ZeroVelocityUpdate

    x = _random_state()
    pu = PositionUpdate(p_G=[[1], [2], [3]], R=np.eye(3, dtype=int)).measurement(x)
    np.testing.assert_allclose(pu.residual, np.array([1.0, 2.0, 3.0]) - x.p, atol=1e-13)
    assert pu.name == "position" and pu.R.dtype == np.float64
    c = (ClonePose.of(x),)
    assert PositionUpdate(p_G=[1, 2, 3], clone=0).measurement(x, c).name == "position(clone0)"
    assert ZeroVelocityUpdate().measurement(x).name == "zero_velocity"


def test_update_result_fields_when_applied_skipped_or_gated():
    """Every field of UpdateResult: the clones pass through, the flags are real booleans, the
    residual, S, dof and the measurement's name are reported."""
    x = _random_state()
    clones = (ClonePose.of(x),)
    P = _spd(21)
    r = np.array([0.05, -0.02, 0.01])
    ok = ekf_update(x, P, Measurement(r, {"clone0.p": np.eye(3)}, 0.01 * np.eye(3), "fix"), clones=clones,
                    chi2_probability=0.99)
    assert ok.accepted is True and ok.gated is False and ok.dof == 3 and ok.name == "fix"
    np.testing.assert_array_equal(ok.residual, r)
    np.testing.assert_allclose(ok.S, P[18:21, 18:21] + 0.01 * np.eye(3), rtol=1e-15)
    assert len(ok.clones) == 1
    big = ekf_update(x, P, Measurement(100 * r, {"clone0.p": np.eye(3)}, 1e-6 * np.eye(3), "outlier"),
                     clones=clones, chi2_probability=0.99)
    assert big.accepted is False and big.gated is True and big.dof == 3 and big.name == "outlier"
    assert big.clones == clones and big.state is x and big.dx is None
    np.testing.assert_array_equal(big.residual, 100 * r)
    np.testing.assert_allclose(big.S, P[18:21, 18:21] + 1e-6 * np.eye(3), rtol=1e-15)

    class Skip:
        def measurement(self, state, clones):
            return None

    skip = ekf_update(x, P, Skip(), clones=clones)
    assert skip.accepted is False and skip.gated is False and skip.clones == clones


def test_error_messages_name_the_problem():
    """Errors say what is wrong: the bad Φ/Qd option, dt, the clone index, the block name."""
    from eskf.discretize import discretize, phi_matrix

    F, G = np.zeros((15, 15)), np.zeros((15, 12))
    for phi in ("taylorx", "taylor", "taylor0", "pade"):
        with pytest.raises(ValueError, match=phi):
            phi_matrix(F, 0.1, phi)
    with pytest.raises(ValueError, match="dt must be > 0"):
        discretize(F, G, np.eye(12), 0.0)
    with pytest.raises(ValueError, match="bogus"):
        discretize(F, G, np.eye(12), 0.1, method="bogus")
    with pytest.raises(IndexError, match="out of range"):
        remove_clone(np.eye(21), 1)
    with pytest.raises(IndexError, match="-1"):
        clone_slice(-1)
    with pytest.raises(KeyError, match="'v'"):
        clone_slice(0, "v")
    with pytest.raises(KeyError, match="clonex"):
        block_slice("clonex")
    with pytest.raises(KeyError, match="vel"):
        block_slice("vel")
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        assemble_jacobian({"v": np.zeros((2, 2))}, 15, 2)


def test_van_loan_qd_with_a_taylor_phi():
    """discretize(method="van_loan", phi="taylorN"): Qd still from Van Loan, Φ the Taylor series."""
    from eskf.discretize import discretize

    F = RNG.normal(size=(15, 15)) * 0.3
    G = RNG.normal(size=(15, 12))
    Qc = np.diag(RNG.uniform(0.5, 1.5, 12))
    dt = 0.05
    Phi_t, Qd_t = discretize(F, G, Qc, dt, "van_loan", "taylor2")
    _, Qd_e = discretize(F, G, Qc, dt)
    Fdt = F * dt
    np.testing.assert_allclose(Phi_t, np.eye(15) + Fdt + Fdt @ Fdt / 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(Qd_t, Qd_e, rtol=0, atol=1e-15)


def test_constant_gravity_keeps_complex_and_promotes_to_float64():
    """ConstantGravity.at returns float64 for float32 positions and complex for complex ones
    (complex-step callers), the same values."""
    c = ConstantGravity((0.0, 0.0, -9.8))
    assert c.at(np.zeros(3, np.float32)).dtype == np.float64
    gz = c.at(np.zeros(3, complex))
    assert gz.dtype == np.complex128
    np.testing.assert_array_equal(gz, [0.0, 0.0, -9.8])


def test_vectors_are_flattened_to_float64_copies():
    """State fields and ω_G accept any array with the right number of elements (a column, a row
    of a 2-D array) and store float64; integer input is converted."""
    x = NominalState(q=[[0, 0, 0, 1]], bg=[1, 2, 3], p=[[1], [2], [3]])
    assert x.q.shape == (4,) and x.p.shape == (3,) and x.bg.dtype == np.float64 and x.q.dtype == np.float64
    np.testing.assert_array_equal(x.p, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"q must have 4 elements, got shape \(3,\)"):
        NominalState(q=[0.0, 0.0, 1.0])
    f = FrameModel((0.0, 0.0, -9.81), [[0], [0], [1]])
    assert f.omega_G.shape == (3,) and f.omega_G.dtype == np.float64
    c = ConstantGravity([[0.0], [0.0], [-9.8]])
    assert c.vector == (0.0, 0.0, -9.8)
    np.testing.assert_allclose(Wgs84Gravitation().gradient([[6378137.0], [0.0], [0.0]]),
                               Wgs84Gravitation().gradient(np.array([6378137.0, 0.0, 0.0])), rtol=0, atol=0)
    with pytest.raises(ValueError, match="15 \\+ 6K"):
        n_clones(16)


def test_make_gravity_rejects_half_models_and_text():
    """An object with ``at`` but no ``gradient`` is not a gravity model; text other than the
    WGS-84 names is rejected with a message naming it."""

    class OnlyAt:
        def at(self, p):
            return np.zeros(3)

    with pytest.raises((ValueError, TypeError)):
        make_gravity(OnlyAt())
    with pytest.raises(ValueError, match="egm2008"):
        make_gravity("egm2008")
    with pytest.raises(ValueError, match="finite 3-vector"):
        make_gravity([0.0, np.inf, 0.0])
    with pytest.raises(ValueError):
        make_gravity(["a", "b", "c"])


def test_normalize_and_canonical():
    """quat_normalize: unit norm, canonical sign unless canonical=False, zero / non-finite norms
    rejected; quat_canonical flips exactly the rows with q4 < 0 and returns float64."""
    q = np.array([0.0, 0.0, 0.6, -0.8]) * 3.0
    np.testing.assert_allclose(Q.quat_normalize(q), [0.0, 0.0, -0.6, 0.8], atol=1e-16)
    np.testing.assert_allclose(Q.quat_normalize(q, canonical=False), [0.0, 0.0, 0.6, -0.8], atol=1e-16)
    for bad in (np.zeros(4), np.array([np.nan, 0, 0, 1.0]), np.array([np.inf, 0, 0, 1.0])):
        with pytest.raises(ValueError, match="zero or non-finite"):
            Q.quat_normalize(bad)
    with pytest.raises(ValueError):
        Q.quat_normalize(np.stack([np.array([0, 0, 0, 1.0]), np.zeros(4)]))
    stack = np.array([[0.6, 0, 0, -0.8], [0.6, 0, 0, 0.8], [0, 0, 1, 0.0]])
    np.testing.assert_array_equal(Q.quat_canonical(stack), [[-0.6, 0, 0, 0.8], [0.6, 0, 0, 0.8], [0, 0, 1, 0.0]])
    assert Q.quat_canonical([0, 0, 0, -1]).dtype == np.float64
    np.testing.assert_array_equal(Q.quat_canonical([0, 0, 0, -1]), [0.0, 0.0, 0.0, 1.0])


def test_state_replace_and_frame_repr():
    """NominalState.replace changes only the named fields (validated like the constructor); a
    frame's repr names its gravity model and ω_G."""
    x = _random_state()
    y = x.replace(p=[1, 2, 3], t=2)
    np.testing.assert_array_equal(y.p, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(y.q, x.q)
    np.testing.assert_array_equal(y.v, x.v)
    assert y.t == 2.0 and x.t == 12.5
    r = repr(EcefFrame())
    assert r.startswith("EcefFrame(") and "Wgs84Gravitation" in r and "7.292115e-05" in r
