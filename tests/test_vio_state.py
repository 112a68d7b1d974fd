r"""The VIO state of :class:`eskf.Filter` (issue 16): variables, their layout, online time offset,
propagation with variables, FEJ / OC transitions, initialisation from measurements.

Oracles, none produced by the code under test:

* propagation: ``Φ P Φᵀ + Qd`` on the whole logical matrix, ``Φ``/``Qd`` from a separate
  propagator call on the 15×15 IMU block alone (blocks other than the IMU rows compared exactly);
* marginalisation: the rows and columns deleted from the matrix before;
* time offset: the clone's Jacobian with respect to ``t_d`` by central differences of the
  nominal pose over the capture time (``predict_pose(t̂ ± h)`` through ``ClonePose.boxminus``),
  then the covariance by :func:`eskf.calibration.augment_covariance` of the twin filter's P;
* FEJ/OC: :func:`eskf.consistency.fej_transition` / ``oc_transition`` of the stored first
  estimates and a separate propagator's Φ, and the null-space identity ``Φ N_k = N_{k+1}``;
* IMU intrinsics: ``Φ`` columns by central differences of the nominal propagation with perturbed
  intrinsics / initial state (through ``boxplus``/``boxminus``);
* initialisation: :mod:`eskf.landmarks` on the logical matrix.
"""

import numpy as np
import oracles as o
import pytest

from eskf import calibration as cal
from eskf import consistency as cs
from eskf import landmarks as lm
from eskf.errors import (
    ArgumentError,
    ArgumentTypeError,
    BlockKeyError,
    CloneIndexError,
    CovarianceError,
    NonFiniteError,
)
from eskf.filter import Filter
from eskf.frames import EcefFrame, LocalFrame
from eskf.imu_intrinsics import ImuIntrinsics
from eskf.noise import ImuNoise
from eskf.propagator import Propagator
from eskf.simulate import FigureEightTrajectory, simulate_imu
from eskf.state import ClonePose, NominalState
from eskf.update import Measurement, ekf_update
from eskf.variables import (
    CameraIntrinsics,
    Extrinsics,
    ImuIntrinsicsVar,
    Landmark,
    TimeOffset,
)

NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
FRAME = LocalFrame()
REC = simulate_imu(FigureEightTrajectory(), FRAME, duration=1.5)
P0 = np.diag(np.array([5e-3] * 3 + [1e-3] * 3 + [5e-2] * 3 + [2e-2] * 3 + [2e-2] * 3) ** 2)
G = FRAME.gravity_at(np.zeros(3))
RNG = np.random.default_rng(1616)


@pytest.fixture(scope="module")
def prop():
    return Propagator(FRAME, NOISE, backend="reference")


def _initial(kind: str) -> NominalState:
    """Filter start state: the truth's position/velocity with an identity, near-identity or random
    attitude (the IMU samples stay those of the figure-eight; the filter's nominal is what counts)."""
    s = REC.truth.state(0)
    if kind == "identity":
        q = np.array([0.0, 0.0, 0.0, 1.0])
    elif kind == "near_identity":
        q = o.qexp(np.array([1e-7, -2e-7, 3e-8]))
    else:
        q = o.qnormalize(np.random.default_rng(7).normal(size=4))
    return NominalState(q=q, bg=s.bg, v=s.v, ba=s.ba, p=s.p, t=s.t)


def _filter(prop, kind="random", **kw) -> Filter:
    f = Filter(prop, _initial(kind), P0, max_clones=5, **kw)
    f.feed_imu(REC.t, REC.omega_m, REC.accel_m)
    return f


def _with_variables(prop, **kw) -> Filter:
    f = _filter(prop, **kw)
    f.add_variable("td", TimeOffset(0.004), [[1e-5]])
    f.add_variable("cam0", Extrinsics(o.qexp(np.array([0.1, -0.2, 0.3])), [0.05, -0.02, 0.01]),
                   np.diag([1e-4] * 3 + [4e-4] * 3), cross={"p": np.full((6, 3), 1e-6), "ba": np.eye(6, 3) * 1e-6})
    f.propagate_and_clone(0.05)
    f.add_variable("lm0", Landmark([1.0, 2.0, 3.0]), np.eye(3) * 0.04)
    f.propagate_and_clone(0.1)
    f.propagate_and_clone(0.15)
    return f


def _spd(n, rng=RNG):
    X = rng.normal(size=(n, n))
    return X @ X.T / n + np.eye(n) * 0.1


# ------------------------------------------------------------------ value types
@pytest.mark.parametrize("var, d", [
    (TimeOffset(0.01), 1),
    (Extrinsics(o.qexp(np.array([0.3, -0.1, 0.2])), [0.1, 0.0, -0.05]), 6),
    (CameraIntrinsics(450.0, 452.0, 320.0, 240.0, [0.01, -0.02, 1e-3, -1e-3]), 8),
    (CameraIntrinsics(450.0, 452.0, 320.0, 240.0, [0.01, -0.02, 1e-3, 2e-3], model="equidistant"), 8),
    (ImuIntrinsicsVar(ImuIntrinsics("kalibr", Dw=[1.01, 0.002, -0.001, 0.99, 0.003, 1.0], q_R=[0.01, 0, 0, 1])), 24),
    (Landmark([1.0, -2.0, 3.0]), 3),
])
def test_boxplus_boxminus_and_first_estimate(var, d):
    assert var.size == d
    dx = RNG.normal(size=d) * 1e-2
    y = var.boxplus(dx)
    np.testing.assert_allclose(y.boxminus(var), dx, atol=1e-12)
    assert y.first_estimate is var and y.boxplus(dx).first_estimate is var  # kept through updates
    assert var.first_estimate is var
    assert y.with_first_estimate().first_estimate is not var
    np.testing.assert_allclose(y.with_first_estimate().boxminus(y), 0.0, atol=0.0)
    for sl in var.blocks.values():
        assert 0 <= sl.start < sl.stop <= d
    for r in var.rotation_offsets:
        # JPL left error: a rotation error δθ of the sub-block rotates the estimate by exp_q(δθ) ⊗ q̂
        e = np.zeros(d)
        e[r:r + 3] = [1e-3, 0, 0]
        assert np.linalg.norm(var.boxplus(e).boxminus(var)[r:r + 3] - [1e-3, 0, 0]) < 1e-12


def test_extrinsics_rotation_is_jpl_left():
    """``q_CI ← exp_q(δθ) ⊗ q̂_CI``: ``C(q) = C(exp_q(δθ)) C(q̂)`` (conventions.md §1, §5)."""
    e = Extrinsics(o.qexp(np.array([0.3, -0.1, 0.2])), [0, 0, 0])
    th = np.array([0.01, -0.02, 0.005])
    np.testing.assert_allclose(e.boxplus(np.r_[th, 0, 0, 0]).C_CI, o.rotmat(o.qexp(th)) @ e.C_CI, atol=1e-14)


def test_value_type_errors():
    with pytest.raises(NonFiniteError):
        TimeOffset(float("nan"))
    with pytest.raises(ArgumentError, match="zero quaternion"):
        Extrinsics([0, 0, 0, 0], [0, 0, 0])
    with pytest.raises(ArgumentError, match="3 elements"):
        Extrinsics([0, 0, 0, 1], [0, 0])
    with pytest.raises(ArgumentError, match="focal lengths"):
        CameraIntrinsics(-1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ArgumentError, match="model"):
        CameraIntrinsics(1.0, 1.0, 0.0, 0.0, model="fisheye")
    with pytest.raises(ArgumentError, match=r"shape \(3,\)"):
        Landmark([0, 0, 0]).boxplus(np.zeros(2))
    with pytest.raises(NonFiniteError):
        Landmark([0, 0, 0]).boxplus([0, np.inf, 0])
    with pytest.raises(ArgumentError):
        ImuIntrinsicsVar("rpng")


# ------------------------------------------------------------------ add / cov / marginalise
def test_layout_cov_and_block_names(prop):
    f = _with_variables(prop)
    assert list(f.variables) == ["td", "cam0", "lm0"]
    assert f.dim == 15 + 1 + 6 + 3 + 6 * 3
    P = f.P
    assert P.shape == (f.dim, f.dim)
    assert f.block("td") == slice(15, 16) and f.block("cam0") == slice(16, 22)
    assert f.block("cam0.p") == slice(19, 22) and f.block("lm0") == slice(22, 25)
    assert f.block("clone0") == slice(25, 31) and f.block("clone-1.p") == slice(40, 43)
    assert f.clone_block(-1) == slice(37, 43)
    for a in ("td", "cam0", "cam0.theta", "lm0", "clone-1", "clone1.p", "p"):
        for b in ("td", "cam0.p", "clone-2", "v"):
            np.testing.assert_array_equal(f.cov(a, b), P[f.block(a), f.block(b)])
    np.testing.assert_allclose(f.sigma("lm0"), 0.2)
    assert f.variable("lm0").p_G.tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(TypeError):
        f.variables["x"] = TimeOffset(0.0)  # read-only mapping


def test_add_variable_writes_cov_and_cross_exactly(prop):
    f = _filter(prop)
    f.propagate_and_clone(0.05)
    before = f.P.copy()
    C = _spd(6)
    X = RNG.normal(size=(6, 3)) * 1e-4
    f.add_variable("cam0", Extrinsics([0, 0, 0, 1], [0.1, 0, 0]), C, cross={"v": X})
    P = f.P
    np.testing.assert_array_equal(P[f.block("cam0"), f.block("cam0")], C)
    np.testing.assert_array_equal(P[f.block("cam0"), f.block("v")], X)
    np.testing.assert_array_equal(P[f.block("cam0"), f.block("clone0")], 0.0)
    keep = np.r_[0:15, 21:27]
    np.testing.assert_array_equal(P[np.ix_(keep, keep)], before)


def test_add_variable_bad_input_leaves_the_filter_unchanged(prop):
    f = _with_variables(prop)
    before = f.P.copy()
    for name in ("p", "clone0", "clone-1", "a.b", "", "td"):
        with pytest.raises(ArgumentError):
            f.add_variable(name, Landmark([0, 0, 0]), np.eye(3))
    with pytest.raises(ArgumentTypeError):
        f.add_variable("x", np.zeros(3), np.eye(3))
    with pytest.raises(ArgumentError, match=r"shape \(3, 3\)"):
        f.add_variable("x", Landmark([0, 0, 0]), np.eye(2))
    with pytest.raises(CovarianceError, match="finite"):
        f.add_variable("x", Landmark([0, 0, 0]), np.diag([1.0, np.nan, 1.0]))
    with pytest.raises(CovarianceError, match="not symmetric"):
        f.add_variable("x", Landmark([0, 0, 0]), [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(CovarianceError, match="positive semi-definite"):
        f.add_variable("x", Landmark([0, 0, 0]), np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(CovarianceError, match="positive semi-definite"):  # joint P indefinite
        f.add_variable("x", Landmark([0, 0, 0]), np.eye(3) * 1e-6, cross={"p": np.eye(3)})
    with pytest.raises(ArgumentError, match=r"shape \(3, 6\)"):
        f.add_variable("x", Landmark([0, 0, 0]), np.eye(3), cross={"clone0": np.eye(3)})
    with pytest.raises(BlockKeyError):
        f.add_variable("x", Landmark([0, 0, 0]), np.eye(3), cross={"nope": np.eye(3)})
    with pytest.raises(ArgumentError, match="already has a time offset"):
        f.add_variable("td2", TimeOffset(0.0), [[1.0]])
    assert list(f.variables) == ["td", "cam0", "lm0"]
    np.testing.assert_array_equal(f.P, before)
    with pytest.raises(BlockKeyError, match="variable"):
        f.cov("cam1")
    with pytest.raises(BlockKeyError, match="expected one of"):
        f.cov("cam0.q")
    with pytest.raises(BlockKeyError):
        f.variable("cam1")
    with pytest.raises(CloneIndexError):
        f.cov("clone-4")


def test_marginalize_variable_deletes_its_rows_and_columns_exactly(prop):
    f = _with_variables(prop)
    before = f.P.copy()
    sl = f.block("cam0")
    var = f.marginalize_variable("cam0")
    assert isinstance(var, Extrinsics) and list(f.variables) == ["td", "lm0"]
    keep = np.r_[0:sl.start, sl.stop:before.shape[0]]
    np.testing.assert_array_equal(f.P, before[np.ix_(keep, keep)])
    # a new variable and a new clone reuse the freed rows; the rest of P is unchanged
    f.add_variable("cam1", CameraIntrinsics(400.0, 400.0, 320.0, 240.0), np.eye(8))
    f.propagate_and_clone(0.2)
    assert f.block("cam1") == slice(19, 27) and f.dim == 15 + 1 + 3 + 8 + 6 * 4
    m = f.marginalize_variable("td")
    assert f.time_offset == m.t_d  # frozen at its last estimate
    f.time_offset = 0.0  # assignable again


@pytest.mark.parametrize("backend", ["reference", "auto"])
def test_propagation_is_phi_p_phit_plus_qd_on_the_full_matrix(backend):
    """Only the IMU rows change; the rest is untouched (exactly)."""
    prop = Propagator(FRAME, NOISE, backend=backend)
    f = _with_variables(prop)
    P_before = f.P.copy()
    s0 = f.state
    t1 = 0.2137
    f.propagate_to(t1)
    ref = Propagator(FRAME, NOISE, backend=backend).propagate(s0, P_before[:15, :15].copy(), REC.t, REC.omega_m,
                                                               REC.accel_m, t_end=t1)
    n = P_before.shape[0]
    Phi = np.eye(n)
    Phi[:15, :15] = ref.Phi
    Qd = np.zeros((n, n))
    Qd[:15, :15] = ref.Qd
    expected = Phi @ P_before @ Phi.T + Qd
    P = f.P
    np.testing.assert_allclose(P, expected, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(P[15:, 15:], P_before[15:, 15:])
    np.testing.assert_allclose(f.state.boxminus(ref.state), 0.0, atol=1e-12)


# ------------------------------------------------------------------ negative clone names in H
def test_negative_clone_names_in_H_work_in_ekf_update_and_filter(prop):
    f = _filter(prop)
    for t in (0.05, 0.1, 0.15):
        f.propagate_and_clone(t)
    state, P, clones = f.state, f.P.copy(), f.clones
    r = np.array([0.01, -0.02, 0.005])
    R = np.eye(3) * 1e-4
    a = ekf_update(state, P, Measurement(r, {"clone-1.p": np.eye(3), "clone-3.theta": np.eye(3)}, R), clones)
    b = ekf_update(state, P, Measurement(r, {"clone2.p": np.eye(3), "clone0.theta": np.eye(3)}, R), clones)
    np.testing.assert_array_equal(a.P, b.P)
    np.testing.assert_array_equal(a.dx, b.dx)
    with pytest.raises(CloneIndexError):
        ekf_update(state, P, Measurement(r, {"clone-4.p": np.eye(3)}, R), clones)
    g = _filter(prop)
    for t in (0.05, 0.1, 0.15):
        g.propagate_and_clone(t)
    ra = f.update(Measurement(r, {"clone-1.p": np.eye(3), "clone-3.theta": np.eye(3)}, R))
    rb = g.update(Measurement(r, {"clone2.p": np.eye(3), "clone0.theta": np.eye(3)}, R))
    np.testing.assert_array_equal(ra.dx, rb.dx)
    np.testing.assert_array_equal(f.P, g.P)
    np.testing.assert_allclose(f.P, b.P, rtol=1e-12, atol=1e-18)


# ------------------------------------------------------------------ update into variables
def test_update_injects_into_variables_like_a_joint_ekf(prop):
    """The filter's update equals ekf-by-hand on the logical matrix, with ⊞ of every variable
    and the Γ reset of the extrinsic rotation (conventions.md §5)."""
    f = _with_variables(prop)
    P = f.P.copy()
    vars0 = dict(f.variables)
    m = 4
    H = {"cam0.theta": RNG.normal(size=(m, 3)), "td": RNG.normal(size=(m, 1)), "lm0": RNG.normal(size=(m, 3)),
         "clone-1.p": RNG.normal(size=(m, 3))}
    r = RNG.normal(size=m) * 0.01
    R = np.eye(m) * 1e-3
    Hf = np.zeros((m, P.shape[0]))
    for k, v in H.items():
        Hf[:, f.block(k)] += v
    S = Hf @ P @ Hf.T + R
    K = P @ Hf.T @ np.linalg.inv(S)
    dx = K @ r
    Pn = P - K @ S @ K.T
    res = f.update(Measurement(r, H, R, "joint"))
    np.testing.assert_allclose(res.dx, dx, rtol=1e-9, atol=1e-15)
    for name, v0 in vars0.items():
        np.testing.assert_allclose(f.variable(name).boxminus(v0), dx[f.block(name)], atol=1e-15)
        assert f.first_estimate(name) is v0.first_estimate
    c = f.block("cam0.theta")
    Gam = np.eye(P.shape[0])
    for s in (0, c.start, *(f.block(f"clone{k}").start for k in range(3))):
        Gam[s:s + 3, s:s + 3] = np.eye(3) - 0.5 * o.skew(dx[s:s + 3])
    np.testing.assert_allclose(f.P, Gam @ Pn @ Gam.T, rtol=1e-8, atol=1e-15)


# ------------------------------------------------------------------ online time offset
@pytest.mark.parametrize("kind", ["identity", "near_identity", "random"])
def test_time_offset_clone_equals_brute_force(prop, kind):
    """Clone at ``t_cam + t̂_d``; its covariance is ``augment_covariance`` of the twin filter's P at
    that time with ``J = [I_θ, I_p | j]`` and ``j`` the central difference of the nominal pose."""
    td = 0.0123
    t_cam = 0.31

    def make():
        f = _filter(prop, kind)
        f.add_variable("td", TimeOffset(td), [[4e-6]], cross={"v": np.array([[1e-5, -2e-5, 3e-6]])})
        f.propagate_and_clone(0.1)
        return f

    a, b = make(), make()
    t_imu = t_cam + td
    h = 1e-4
    j = ClonePose.of(a.predict_pose(t_imu + h)).boxminus(ClonePose.of(a.predict_pose(t_imu - h))) / (2 * h)
    a.propagate_to(t_imu)
    Pa = a.P.copy()
    b.propagate_and_clone(t_cam)
    assert b.window[-1] == t_imu and b.window_camera[-1] == t_cam and b.time_offset == td
    n = Pa.shape[0]
    J = np.zeros((6, 16))
    J[:3, 0:3] = np.eye(3)
    J[3:, 12:15] = np.eye(3)
    J[:, 15] = j
    expected = cal.augment_covariance(Pa, J, list(range(15)) + [15])
    np.testing.assert_allclose(b.P[:n, :n], expected[:n, :n], rtol=0, atol=1e-15)
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))[n:]
    assert np.max(np.abs(b.P[n:] - expected[n:]) / scale) < 1e-6  # central difference, h = 0.1 ms
    # the exact Jacobian column is [ω̂; v̂] at the clone (eskf.calibration)
    w_hat = np.interp(t_imu, REC.t, REC.omega_m[:, 0]) - a.state.bg[0]
    assert abs(j[0] - w_hat) < 1e-5 and np.allclose(j[3:], a.state.v, atol=1e-6)


def test_time_offset_estimate_moves_the_next_clone(prop):
    f = _filter(prop)
    f.add_variable("td", TimeOffset(0.0), [[1e-4]])
    f.propagate_and_clone(0.1)
    f.update(Measurement([0.002], {"td": np.ones((1, 1))}, [[1e-6]]))
    td = f.time_offset
    assert td == f.variable("td").t_d and 0.0015 < td < 0.002 and f.first_estimate("td").t_d == 0.0
    f.propagate_and_clone(0.2)
    assert f.window[-1] == 0.2 + td and f.window_camera == (0.1, 0.2)
    assert f.can_clone_at(0.3) and not f.can_clone_at(0.2)
    with pytest.raises(ArgumentError, match="state variable"):
        f.time_offset = 0.0


# ------------------------------------------------------------------ FEJ / OC
@pytest.mark.parametrize("lin", ["fej", "oc"])
def test_fej_and_oc_transitions_use_the_first_estimates(lin):
    prop = Propagator(FRAME, NOISE, backend="reference")
    f = _filter(prop, linearization=lin)
    f.add_variable("cam0", Extrinsics([0, 0, 0, 1], [0.1, 0, 0]), np.eye(6) * 1e-4)
    f.propagate_and_clone(0.05)
    f.propagate_and_clone(0.1)
    fe = f.imu_first_estimate
    f.update(Measurement([0.05, -0.03, 0.02], {"p": np.eye(3)}, np.eye(3) * 1e-3))  # moves the estimate
    s0 = f.state
    assert np.linalg.norm(s0.p - fe.p) > 1e-3 and f.imu_first_estimate is fe
    cl_fe = f.clones_fej
    assert np.linalg.norm(f.clones[-1].p - cl_fe[-1].p) > 1e-3 and np.array_equal(cl_fe[-1].p, fe.p)
    P_before = f.P.copy()
    t1 = 0.17
    f.propagate_to(t1)
    ref = Propagator(FRAME, NOISE, backend="reference").propagate(s0, P_before[:15, :15].copy(), REC.t, REC.omega_m,
                                                                   REC.accel_m, t_end=t1)
    if lin == "fej":
        Phi = cs.fej_transition(ref.Phi, fe, ref.state, G, t1 - s0.t)
    else:
        Phi = cs.oc_transition(ref.Phi, fe, ref.state, G)
    np.testing.assert_allclose(f.last_transition, Phi, rtol=0, atol=1e-12)
    n = P_before.shape[0]
    Pf = np.eye(n)
    Pf[:15, :15] = Phi
    Q = np.zeros((n, n))
    Q[:15, :15] = ref.Qd
    np.testing.assert_allclose(f.P, Pf @ P_before @ Pf.T + Q, rtol=1e-9, atol=1e-15)
    # the unobservable directions are carried from the first estimate to the new one
    N0 = cs.nullspace(fe, G)
    N1 = cs.nullspace(f.imu_first_estimate, G)
    np.testing.assert_allclose(Phi @ N0, N1, atol=1e-9)
    # the standard Φ does not (it is linearised at the updated state)
    assert np.max(np.abs(ref.Phi @ N0 - N1)) > 1e-4
    assert f.imu_first_estimate.t == t1


def test_linearization_option_errors():
    prop = Propagator(EcefFrame(), NOISE, backend="reference")
    with pytest.raises(ArgumentError, match="non-rotating"):
        Filter(prop, NominalState.identity(), P0, linearization="fej")
    with pytest.raises(ArgumentError, match="linearization"):
        Filter(Propagator(FRAME, NOISE, backend="reference"), NominalState.identity(), P0, linearization="FEJ")


# ------------------------------------------------------------------ IMU intrinsics
INTR = ImuIntrinsics("rpng", Dw=[1.01, 0.002, -0.003, 0.98, 0.001, 1.02], Da=[0.99, -0.002, 0.004, 1.01, 0.003, 1.0],
                     q_R=o.qexp(np.array([0.01, -0.02, 0.015])), Tg=np.arange(9).reshape(3, 3) * 1e-4)


def _nominal(prop, state, intr, t_end):
    from eskf.vio_propagation import propagate_with_intrinsics
    return propagate_with_intrinsics(prop, state, intr, REC.t, REC.omega_m, REC.accel_m, t_end)[0]


@pytest.mark.parametrize("kind, intr", [("identity", ImuIntrinsics("kalibr")), ("random", INTR)],
                         ids=["identity", "random"])
def test_intrinsics_transition_against_central_differences(kind, intr):
    prop = Propagator(FRAME, NOISE, backend="reference", sample_model="linear")
    f = _filter(prop, kind)
    f.add_variable("imu", ImuIntrinsicsVar(intr), np.eye(24) * 1e-6)
    f.add_variable("lm0", Landmark([1, 2, 3]), np.eye(3))
    s0 = f.state
    t1 = 0.06
    P_before = f.P.copy()
    f.propagate_to(t1)
    s1 = f.state
    iv = ImuIntrinsicsVar(intr)
    h = 1e-6
    Phi_x = np.zeros((15, 15))
    for i in range(15):
        e = np.zeros(15)
        e[i] = h
        Phi_x[:, i] = (_nominal(prop, s0.boxplus(e), intr, t1).boxminus(s1)
                       - _nominal(prop, s0.boxplus(-e), intr, t1).boxminus(s1)) / (2 * h)
    Phi_i = np.zeros((15, 24))
    for i in range(24):
        e = np.zeros(24)
        e[i] = h
        Phi_i[:, i] = (_nominal(prop, s0, iv.boxplus(e).intrinsics, t1).boxminus(s1)
                       - _nominal(prop, s0, iv.boxplus(-e).intrinsics, t1).boxminus(s1)) / (2 * h)
    np.testing.assert_allclose(f.last_transition, Phi_x, atol=2e-6)
    P = f.P
    bi, bl = f.block("imu"), f.block("lm0")
    # cross-covariances of the IMU rows: Φ_xx P_x· + Φ_xι P_ι·, within the central-difference error
    expected = Phi_x @ P_before[:15] + Phi_i @ P_before[bi]
    np.testing.assert_allclose(P[:15, bi], expected[:, bi], atol=1e-11)
    np.testing.assert_allclose(P[:15, bl], expected[:, bl], atol=1e-11)
    np.testing.assert_array_equal(P[15:, 15:], P_before[15:, 15:])
    # the nominal uses the corrected samples: without intrinsics it ends elsewhere (identity: the same)
    g = _filter(prop, kind)
    g.propagate_to(t1)
    if kind == "random":
        assert np.linalg.norm(g.state.boxminus(s1)) > 1e-4
    else:
        np.testing.assert_allclose(g.state.boxminus(s1), 0.0, atol=1e-9)
    # marginalised intrinsics still correct the samples (as constants)
    f.marginalize_variable("imu")
    f.propagate_to(t1 + 0.02)
    np.testing.assert_allclose(f.state.boxminus(_nominal(prop, s1, intr, t1 + 0.02)), 0.0, atol=1e-12)


# ------------------------------------------------------------------ initialisation from a measurement
def test_add_landmark_invertible_matches_eskf_landmarks(prop):
    f = _with_variables(prop)
    c = f.clones[-1]
    p_true = np.array([2.0, -1.0, 1.5])
    z = o.rotmat(c.q) @ (p_true - c.p) + np.array([0.01, -0.02, 0.005])
    guess = Landmark(c.p + o.rotmat(c.q).T @ z + np.array([0.1, 0.0, -0.1]))  # a poor guess, corrected
    zhat, H_pose, H_f = lm.point_measurement(c.q, c.p, guess.p_G)
    R = np.eye(3) * 1e-4
    P = f.P.copy()
    sl = f.block("clone-1")
    P_aug, df = lm.initialize_invertible(P, np.arange(sl.start, sl.stop), H_pose, H_f, z - zhat, R)
    g = _with_variables(prop)
    H_full = np.zeros((3, P.shape[0]))
    H_full[:, sl] = H_pose
    assert f.add_variable_from_measurement("lm1", guess, {"clone-1": H_pose}, H_f, z - zhat, R)
    assert g.add_variable_from_measurement("lm1", guess, H_full, H_f, z - zhat, R)  # full-width H_x
    np.testing.assert_array_equal(g.P, f.P)
    np.testing.assert_allclose(f.variable("lm1").p_G, guess.p_G + df, atol=1e-14)
    assert f.first_estimate("lm1") is f.variable("lm1")
    # lm1 is appended after the other variables: move its rows there in the reference
    n = P.shape[0]
    k = f.block("lm1").start
    order = np.r_[0:k, n:n + 3, k:n]
    np.testing.assert_allclose(f.P, P_aug[np.ix_(order, order)], rtol=1e-12, atol=1e-18)


def test_add_variable_delayed_accepts_and_rejects(prop):
    f = _with_variables(prop)
    c0, c1 = f.clones[-2], f.clones[-1]
    p_true = np.array([2.0, -1.0, 1.5])
    H_x, H_f, r = {}, [], []
    for name, c in (("clone-2", c0), ("clone-1", c1)):
        z = o.rotmat(c.q) @ (p_true - c.p)
        zhat, Hp, Hf = lm.point_measurement(c.q, c.p, p_true)
        H_x[name] = np.zeros((6, 6))
        rows = slice(0, 3) if name == "clone-2" else slice(3, 6)
        H_x[name][rows] = Hp
        H_f.append(Hf)
        r.append(z - zhat)
    H_f, r = np.vstack(H_f), np.concatenate(r)
    R = np.eye(6) * 1e-4
    P = f.P.copy()
    cols = np.r_[f.block("clone-2").start:f.block("clone-2").stop, f.block("clone-1").start:f.block("clone-1").stop]
    Hx = np.concatenate([H_x["clone-2"], H_x["clone-1"]], axis=1)
    ref = lm.initialize_delayed(P, cols, Hx, H_f, r + 0.01, R)
    assert ref.accepted
    assert f.add_variable_from_measurement("lm1", Landmark(p_true), H_x, H_f, r + 0.01, R, method="delayed")
    n = P.shape[0]
    k = f.block("lm1").start
    order = np.r_[0:k, n:n + 3, k:n]
    dx = ref.dx[order]
    Gam = np.eye(n + 3)  # the Γ reset of every rotation error after the injection (as an update)
    for s in (0, f.block("cam0.theta").start, *(f.block(f"clone{i}").start for i in range(3))):
        Gam[s:s + 3, s:s + 3] = np.eye(3) - 0.5 * o.skew(dx[s:s + 3])
    np.testing.assert_allclose(f.P, Gam @ ref.P[np.ix_(order, order)] @ Gam.T, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(f.variable("lm1").p_G, p_true + ref.dx[n:], atol=1e-14)
    np.testing.assert_allclose(f.clones[-1].p, c1.p + ref.dx[cols[9:12]], atol=1e-14)
    # inconsistent rows: rejected, nothing changes
    before = f.P.copy()
    bad = r.copy()
    bad[:3] += 1.0
    assert not f.add_variable_from_measurement("lm2", Landmark(p_true), H_x, H_f, bad, R, method="delayed")
    assert "lm2" not in f.variables
    np.testing.assert_array_equal(f.P, before)
    with pytest.raises(ArgumentError, match="invertible case needs"):
        f.add_variable_from_measurement("lm2", Landmark(p_true), H_x, H_f, r, R)


# ------------------------------------------------------------------ observability at Filter level
LMS = np.array([[5.0, 0, 1], [0, 5, 2], [-5, -3, 0], [2, -5, 3]])


@pytest.mark.parametrize("lin, expected", [("standard", 3), ("fej", 4), ("oc", 4)])
def test_filter_observability_nullspace(lin, expected):
    """A SLAM filter run (4 landmarks as :class:`Landmark` variables, a point measurement per
    landmark at 10 Hz, real updates) with the Jacobians a hook is told to use: the
    observability matrix ``[H_0; H_1 Φ_1; …]`` of the filter's own transitions (what
    ``propagate_to`` returns) has the nonlinear system's 4-dimensional null space with FEJ and OC
    and loses yaw (3) with the standard linearisation (tolerances as tests/test_observability.py)."""
    rng = np.random.default_rng(5)
    rec = simulate_imu(FigureEightTrajectory(), FRAME, rate_hz=100.0, duration=3.6)
    prop = Propagator(FRAME, ImuNoise(1e-3, 1e-4, 1e-2, 1e-3), backend="reference")
    s0 = rec.truth.state(40)
    sig = np.r_[np.full(3, 0.02), np.full(3, 1e-3), np.full(3, 0.05), np.full(3, 0.02), np.full(3, 0.05)]
    f = Filter(prop, s0.boxplus(rng.normal(size=15) * sig), np.diag(sig**2), linearization=lin)
    f.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    for i, pf in enumerate(LMS):
        f.add_variable(f"lm{i}", Landmark(pf + rng.normal(size=3) * 0.1), np.eye(3) * 0.01)
    n = f.dim
    sigma_z = 0.01
    rows, Phi_acc = [], np.eye(n)
    for k in range(31):
        t = 0.4 + 0.1 * k
        if k:
            res = f.propagate_to(t)
            A = np.eye(n)
            A[:15, :15] = res.Phi
            Phi_acc = A @ Phi_acc
        truth = rec.truth.state(int(round(t * 100)))
        x, x_fe = f.state, f.imu_first_estimate
        meas = []
        for i, pf in enumerate(LMS):
            name = f"lm{i}"
            pf_hat = f.variable(name).p_G
            z = o.rotmat(truth.q) @ (pf - truth.p) + rng.normal(size=3) * sigma_z
            zhat = o.rotmat(x.q) @ (pf_hat - x.p)
            if lin == "fej":
                q_l, p_l, pf_l = x_fe.q, x_fe.p, f.first_estimate(name).p_G
            else:
                q_l, p_l, pf_l = x.q, x.p, pf_hat
            C = o.rotmat(q_l)
            Hp, Hf = np.c_[o.skew(C @ (pf_l - p_l)), -C], C
            if lin == "oc":
                Hp, Hf = cs.oc_measurement_jacobian(Hp, x_fe.q, x_fe.p, f.first_estimate(name).p_G, G)
            H = {"theta": Hp[:, :3], "p": Hp[:, 3:], name: Hf}
            meas.append(Measurement(z - zhat, H, np.eye(3) * sigma_z**2, name))
            Hfull = np.zeros((3, n))
            for b, blk in H.items():
                Hfull[:, f.block(b)] = blk
            rows.append(Hfull @ Phi_acc)
        f.update(meas)
    O = np.vstack(rows)
    s = np.linalg.svd(O, compute_uv=False)
    rel = s / s[0]
    dim = int(np.sum(rel < 1e-10))
    assert dim == expected, f"{lin}: null space {dim}, expected {expected}; σ/σ_max = {rel[-6:]}"
    assert rel[-expected - 1] > 1e-5


def test_predict_pose_uses_the_imu_intrinsics():
    prop = Propagator(FRAME, NOISE, backend="reference", sample_model="linear")
    f = _filter(prop)
    f.add_variable("imu", ImuIntrinsicsVar(INTR), np.eye(24) * 1e-6)
    pred = f.predict_pose(0.05)
    f.propagate_to(0.05)
    np.testing.assert_allclose(pred.boxminus(f.state), 0.0, atol=1e-12)


# ------------------------------------------------------------------ documentation
def test_vio_state_page_example_runs(tmp_path, monkeypatch):
    """The ```python block of docs/vio-state.md executes (its asserts included)."""
    import re
    import runpy
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "vio-state.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", page, flags=re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)
    for i, code in enumerate(blocks):
        path = tmp_path / f"vio_state_block_{i}.py"
        path.write_text(code, encoding="utf-8")
        runpy.run_path(str(path), run_name="__main__")


def test_online_time_offset_converges_to_the_truth():
    """End to end, the sign included: camera frames stamped ``t_cam`` are taken at
    ``t_cam + t_d`` (t_d = 12 ms); a position fix of each new clone from the truth at that time
    (1 mm) drives ``t̂_d`` from 0 (σ 20 ms) to the truth within its 3σ."""
    td_true = 0.012
    traj = FigureEightTrajectory()
    rec = simulate_imu(traj, FRAME, duration=3.2)
    prop = Propagator(FRAME, NOISE, backend="reference")
    f = Filter(prop, rec.truth.state(0), P0 * 1e-4, max_clones=3)
    f.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    f.add_variable("td", TimeOffset(0.0), [[0.02**2]])
    rng = np.random.default_rng(3)
    for k in range(1, 30):
        t_cam = 0.1 * k
        f.propagate_and_clone(t_cam)
        z = traj.state_at(t_cam + td_true).p + rng.normal(size=3) * 1e-3
        f.update(Measurement(z - f.clones[-1].p, {"clone-1.p": np.eye(3)}, np.eye(3) * 1e-6, "fix"))
    err = f.time_offset - td_true
    sigma = float(f.sigma("td")[0])
    assert abs(err) < 3 * sigma and abs(err) < 1e-3 and sigma < 1e-3, (err, sigma)


def test_clone_with_time_offset_when_the_buffer_compacts(prop):
    """A full slot table with padded variables: the next clone packs the array first (the time
    offset's row moves) and still gets the brute-force covariance."""
    def make():
        f = Filter(prop, _initial("random"), P0, max_clones=None)
        f.feed_imu(REC.t, REC.omega_m, REC.accel_m)
        f.add_variable("lm0", Landmark([1, 2, 3]), np.eye(3))
        f.add_variable("td", TimeOffset(0.003), [[1e-5]])
        f.add_variable("lm1", Landmark([3, 2, 1]), np.eye(3))
        for k in range(5):
            f.propagate_and_clone(0.05 * (k + 1))
        return f

    a, b = make(), make()
    cov = b._cov
    while cov.free:  # fill the remaining slots (as clones would), then free them again
        cov.allocate()
    assert cov._unused() >= 6
    t_imu = 0.3 + 0.003
    h = 1e-4
    j = ClonePose.of(a.predict_pose(t_imu + h)).boxminus(ClonePose.of(a.predict_pose(t_imu - h))) / (2 * h)
    a.propagate_to(t_imu)
    Pa = a.P.copy()
    td_row = cov.vars["td"][0]
    b.propagate_and_clone(0.3)
    assert cov.vars["td"][0] != td_row  # packed: the time offset moved
    J = np.zeros((6, 16))
    J[:3, 0:3] = np.eye(3)
    J[3:, 12:15] = np.eye(3)
    J[:, 15] = j
    expected = cal.augment_covariance(Pa, J, list(range(15)) + [a.block("td").start])
    n = Pa.shape[0]
    np.testing.assert_allclose(b.P[:n, :n], expected[:n, :n], rtol=0, atol=1e-15)
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))[n:]
    assert np.max(np.abs(b.P[n:] - expected[n:]) / scale) < 1e-6


# ------------------------------------------------------------------ extrinsics in a camera hook
def _point_in_camera(q_IG, p_G, ext, p_f):
    """``z = C_CI (C_IG (p_f − p_G) − ᴵp_C)`` and its Jacobians w.r.t. the pose ``[δθ, p̃]``,
    the extrinsics ``[δθ_CI, δp]`` and the landmark (the JPL left errors of conventions.md §5)."""
    C_IG, C_CI = o.rotmat(q_IG), ext.C_CI
    x_I = C_IG @ (p_f - p_G)
    z = C_CI @ (x_I - ext.p_I_C)
    H_pose = C_CI @ np.c_[o.skew(x_I), -C_IG]
    H_ext = np.c_[o.skew(z), -C_CI]
    return z, H_pose, H_ext, C_CI @ C_IG


@pytest.mark.parametrize("kind", ["identity", "near_identity", "random"])
def test_camera_point_jacobians_through_the_error_definition(kind):
    rng = np.random.default_rng({"identity": 0, "near_identity": 1, "random": 2}[kind])
    if kind == "identity":
        x, ext = NominalState.identity(), Extrinsics([0, 0, 0, 1], [0, 0, 0])
    elif kind == "near_identity":
        x = NominalState(q=o.qexp(np.array([1e-7, 2e-7, -1e-7])), p=[1e-6, 0, 0])
        ext = Extrinsics(o.qexp(np.array([-1e-7, 1e-7, 3e-7])), [1e-6, 0, 0])
    else:
        x = NominalState(q=rng.normal(size=4), p=rng.normal(size=3) * 3)
        ext = Extrinsics(rng.normal(size=4), rng.normal(size=3) * 0.1)
    p_f = x.p + rng.normal(size=3) * 4
    z, H_pose, H_ext, H_f = _point_in_camera(x.q, x.p, ext, p_f)
    h = 1e-6
    for i in range(6):
        e = np.zeros(15)
        e[[0, 1, 2, 12, 13, 14][i]] = h
        d = (_point_in_camera(x.boxplus(e).q, x.boxplus(e).p, ext, p_f)[0]
             - _point_in_camera(x.boxplus(-e).q, x.boxplus(-e).p, ext, p_f)[0]) / (2 * h)
        np.testing.assert_allclose(H_pose[:, i], d, atol=1e-7)
        e6 = np.zeros(6)
        e6[i] = h
        d = (_point_in_camera(x.q, x.p, ext.boxplus(e6), p_f)[0] - _point_in_camera(x.q, x.p, ext.boxplus(-e6), p_f)[0]) / (2 * h)
        np.testing.assert_allclose(H_ext[:, i], d, atol=1e-7)


def test_online_extrinsics_converge_with_known_landmarks():
    """1° / 2 cm initial extrinsic error, 3-D points of known landmarks seen from each clone (5 mm):
    below 0.2° / 3 mm after 3 s, inside 3σ (the hook uses ``"cam0.theta"`` / ``"cam0.p"``)."""
    rng = np.random.default_rng(11)
    traj = FigureEightTrajectory()
    rec = simulate_imu(traj, FRAME, duration=3.2)
    prop = Propagator(FRAME, NOISE, backend="reference")
    true_ext = Extrinsics(o.qexp(np.array([0.5, -1.2, 0.3])), [0.08, -0.03, 0.02])
    ext0 = true_ext.boxplus(np.r_[np.deg2rad(1.0) * np.array([0.6, -0.8, 0.0]), 0.02 * np.array([0.0, 0.6, 0.8])])
    f = Filter(prop, rec.truth.state(0), P0 * 1e-2, max_clones=3)
    f.feed_imu(rec.t, rec.omega_m, rec.accel_m)
    f.add_variable("cam0", ext0, np.diag([np.deg2rad(2.0) ** 2] * 3 + [0.05**2] * 3))
    lms = rng.normal(size=(5, 3)) * 4
    for k in range(1, 31):
        t = 0.1 * k
        f.propagate_and_clone(t)
        truth = traj.state_at(t)
        c, ext = f.clones[-1], f.variable("cam0")
        meas = []
        for pf in lms:
            z = _point_in_camera(truth.q, truth.p, true_ext, pf)[0] + rng.normal(size=3) * 5e-3
            zhat, H_pose, H_ext, _ = _point_in_camera(c.q, c.p, ext, pf)
            H = {"clone-1.theta": H_pose[:, :3], "clone-1.p": H_pose[:, 3:], "cam0": H_ext}
            meas.append(Measurement(z - zhat, H, np.eye(3) * 25e-6, "point"))
        f.update(meas)
    err = f.variable("cam0").boxminus(true_ext)
    sig = f.sigma("cam0")
    assert np.rad2deg(np.linalg.norm(err[:3])) < 0.2 and np.linalg.norm(err[3:]) < 3e-3, err
    assert np.all(np.abs(err) < 3 * sig), (err, sig)


# ------------------------------------------------------------------ camera projection (intrinsics)
@pytest.mark.parametrize("model", ["radtan", "equidistant"])
@pytest.mark.parametrize("where", ["centre", "near_centre", "off_axis"])
def test_projection_jacobians_central_differences(model, where):
    from eskf.camera import project

    d = [-0.28, 0.07, 2e-4, -1e-4] if model == "radtan" else [-0.01, 0.02, -0.005, 0.001]
    intr = CameraIntrinsics(458.6, 457.3, 367.2, 248.4, d, model=model)
    p = {"centre": [0.0, 0.0, 2.0], "near_centre": [1e-9, -2e-9, 1.5], "off_axis": [0.8, -0.5, 1.7]}[where]
    uv, J_p, J_i = project(intr, p)
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        np.testing.assert_allclose(J_p[:, i], (project(intr, p + e)[0] - project(intr, p - e)[0]) / (2 * h),
                                   rtol=1e-6, atol=1e-4)
    for i in range(8):
        e = np.zeros(8)
        e[i] = h
        np.testing.assert_allclose(J_i[:, i], (project(intr.boxplus(e), p)[0] - project(intr.boxplus(-e), p)[0]) / (2 * h),
                                   rtol=1e-6, atol=1e-5)
    if where == "centre":
        np.testing.assert_allclose(uv, [367.2, 248.4], atol=1e-12)
    # zero coefficients: the pinhole (radtan) or θ = atan(r) along the ray (equidistant)
    plain = CameraIntrinsics(458.6, 457.3, 367.2, 248.4, model=model)
    x, y = p[0] / p[2], p[1] / p[2]
    r = np.hypot(x, y)
    s = 1.0 if model == "radtan" or r == 0.0 else np.arctan(r) / r
    np.testing.assert_allclose(project(plain, p)[0], [458.6 * s * x + 367.2, 457.3 * s * y + 248.4], rtol=1e-12)
    with pytest.raises(ArgumentError, match="Z > 0"):
        project(intr, [0.0, 0.0, -1.0])


# ------------------------------------------------------------------ FEJ / OC on the bare propagator
@pytest.mark.parametrize("backend", ["reference", "auto"])
@pytest.mark.parametrize("lin", ["fej", "oc"])
def test_propagator_linearization_option_matches_brute_force_and_the_filter(lin, backend):
    """``Propagator.propagate(..., linearization=, first_estimate=)``: Φ' from the independently
    tested transition of :mod:`eskf.consistency`, applied to the IMU rows of the full matrix (clones
    untouched but through the cross-covariance), the same as a Filter's FEJ/OC propagation."""
    prop = Propagator(FRAME, NOISE, backend=backend)
    s0 = _initial("random")
    # a first estimate that differs from the estimate (as after an update)
    fe = NominalState(q=o.qmul(o.qexp(np.array([2e-3, -1e-3, 3e-3])), s0.q), bg=s0.bg, v=s0.v + 0.03,
                      ba=s0.ba, p=s0.p - 0.05, t=s0.t)
    n = 15 + 12
    P = _spd(n, np.random.default_rng(5)) * 1e-3
    t1 = 0.23
    ref = Propagator(FRAME, NOISE, backend="reference").propagate(s0, P[:15, :15].copy(), REC.t, REC.omega_m,
                                                                   REC.accel_m, t_end=t1)
    Phi = (cs.fej_transition(ref.Phi, fe, ref.state, G, t1 - s0.t) if lin == "fej"
           else cs.oc_transition(ref.Phi, fe, ref.state, G))
    F = np.eye(n)
    F[:15, :15] = Phi
    Q = np.zeros((n, n))
    Q[:15, :15] = ref.Qd
    brute = F @ P @ F.T + Q
    res = prop.propagate(s0, P, REC.t, REC.omega_m, REC.accel_m, t_end=t1, linearization=lin, first_estimate=fe)
    np.testing.assert_allclose(res.P, brute, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(res.Phi, Phi, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(res.P[15:, 15:], P[15:, 15:])
    np.testing.assert_allclose(res.state.p, ref.state.p, rtol=0, atol=1e-9)
    # in place, and the Filter's FEJ/OC propagation from the same first estimate agrees
    A = P.copy()
    res2 = prop.propagate(s0, A, REC.t, REC.omega_m, REC.accel_m, t_end=t1, linearization=lin, first_estimate=fe,
                          out=A)
    assert res2.P is A
    np.testing.assert_allclose(A, res.P, rtol=0, atol=0)
    f = Filter(Propagator(FRAME, NOISE, backend="reference"), fe, P[:15, :15], linearization=lin)
    f.feed_imu(REC.t, REC.omega_m, REC.accel_m)
    f.propagate_to(t1)
    g = prop.propagate(fe, P[:15, :15], REC.t, REC.omega_m, REC.accel_m, t_end=t1, linearization=lin,
                       first_estimate=fe)
    np.testing.assert_allclose(f.P, g.P, rtol=1e-9, atol=1e-15)


def test_propagator_linearization_option_errors():
    prop = Propagator(FRAME, NOISE, backend="reference")
    s0 = REC.truth.state(0)
    with pytest.raises(ArgumentError, match="first_estimate"):
        prop.propagate(s0, P0, REC.t, REC.omega_m, REC.accel_m, t_end=0.1, linearization="fej")
    with pytest.raises(ArgumentError, match="linearization"):
        prop.propagate(s0, P0, REC.t, REC.omega_m, REC.accel_m, t_end=0.1, linearization="FEJ", first_estimate=s0)
    with pytest.raises(ArgumentError, match="return_history"):
        prop.propagate(s0, P0, REC.t, REC.omega_m, REC.accel_m, t_end=0.1, linearization="oc", first_estimate=s0,
                       return_history=True)
    later = NominalState(q=s0.q, bg=s0.bg, v=s0.v, ba=s0.ba, p=s0.p, t=s0.t + 0.01)
    with pytest.raises(ArgumentError, match="first_estimate is at"):
        prop.propagate(s0, P0, REC.t, REC.omega_m, REC.accel_m, t_end=0.1, linearization="oc", first_estimate=later)
    with pytest.raises(ArgumentError, match="non-rotating"):
        Propagator(EcefFrame(), NOISE, backend="reference").propagate(
            NominalState.identity(), P0, REC.t, REC.omega_m, REC.accel_m, t_end=0.1, linearization="fej",
            first_estimate=NominalState.identity())
