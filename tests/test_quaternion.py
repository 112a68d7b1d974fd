"""JPL quaternion algebra of :mod:`eskf.quaternion` against conventions.md §1–§4.

Expected values come from the component formulas written out in ``tests/oracles.py``, from
``scipy.linalg.expm`` and from ``scipy.spatial.transform.Rotation`` (Hamilton), never from
the module under test. Tolerances are a few ulps of O(1) numbers (1e-14) unless an
integration is involved.
"""

import numpy as np
import oracles as o
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

import eskf.quaternion as Q

RNG = np.random.default_rng(20240601)
QS = o.qnormalize(RNG.normal(size=(50, 4)))
PS = o.qnormalize(RNG.normal(size=(50, 4)))
RS = o.qnormalize(RNG.normal(size=(50, 4)))
TOL = 1e-14


def test_skew_is_cross_product():
    """⌊a×⌋ b = a × b (numpy's cross as the reference)."""
    a, b = RNG.normal(size=3), RNG.normal(size=3)
    np.testing.assert_allclose(Q.skew(a) @ b, np.cross(a, b), atol=TOL)


def test_product_component_formula():
    """quat_multiply equals the JPL component formula (ij = −k) for 50 random pairs, batched."""
    np.testing.assert_allclose(Q.quat_multiply(QS, PS), o.qmul(QS, PS), atol=TOL)
    for q, p in zip(QS[:5], PS[:5], strict=True):
        np.testing.assert_allclose(Q.quat_multiply(q, p), o.qmul(q, p), atol=TOL)


def test_basis_rule_ij_equals_minus_k():
    """JPL basis rule: i⊗j = −k, j⊗i = +k, i⊗i = −1 (distinguishes JPL from Hamilton)."""
    i, j, k, one = np.eye(4)
    np.testing.assert_allclose(Q.quat_multiply(i, j), -k, atol=TOL)
    np.testing.assert_allclose(Q.quat_multiply(j, i), k, atol=TOL)
    np.testing.assert_allclose(Q.quat_multiply(i, i), -one, atol=TOL)


def test_product_matrix_forms():
    """q ⊗ p = L(q) p = R(p) q with the §1 matrices."""
    for q, p in zip(QS[:10], PS[:10], strict=True):
        np.testing.assert_allclose(Q.quat_left_matrix(q) @ p, o.qmul(q, p), atol=TOL)
        np.testing.assert_allclose(Q.quat_right_matrix(p) @ q, o.qmul(q, p), atol=TOL)


def test_associativity_and_inverse():
    """(q⊗p)⊗r = q⊗(p⊗r); q⊗q⁻¹ = identity."""
    lhs = Q.quat_multiply(Q.quat_multiply(QS, PS), RS)
    rhs = Q.quat_multiply(QS, Q.quat_multiply(PS, RS))
    np.testing.assert_allclose(lhs, rhs, atol=TOL)
    ident = np.tile([0.0, 0, 0, 1], (len(QS), 1))
    np.testing.assert_allclose(Q.quat_multiply(QS, Q.quat_inverse(QS)), ident, atol=TOL)


def test_rotation_matrix_formula_orthonormal_and_composition():
    """C(q) is the §1 formula, orthonormal with det +1, and C(q⊗p) = C(q) C(p)."""
    C = Q.quat_to_rot(QS)
    np.testing.assert_allclose(C, o.rotmat(QS), atol=TOL)
    np.testing.assert_allclose(C @ np.swapaxes(C, 1, 2), np.broadcast_to(np.eye(3), C.shape), atol=TOL)
    np.testing.assert_allclose(np.linalg.det(C), 1.0, atol=TOL)
    np.testing.assert_allclose(
        Q.quat_to_rot(Q.quat_multiply(QS, PS)), C @ Q.quat_to_rot(PS), atol=TOL
    )


def test_rotation_matches_sandwich_product():
    """x_I = C(q) x_G equals the vector part of q ⊗ [x_G; 0] ⊗ q⁻¹."""
    for q in QS[:10]:
        x = RNG.normal(size=3)
        sand = o.qmul(o.qmul(q, np.r_[x, 0.0]), o.qinv(q))
        np.testing.assert_allclose(Q.quat_to_rot(q) @ x, sand[:3], atol=TOL)
        assert abs(sand[3]) < TOL


def test_rot_to_quat_round_trip_canonical():
    """rot_to_quat(C(q)) = ±q, returned with q4 ≥ 0; also for rotations by ~π (q4 ≈ 0)."""
    near_pi = o.qexp(np.array([[np.pi - 1e-9, 0, 0], [0, 0, np.pi], [1.8, 1.8, 1.8]]))
    qs = np.vstack([QS, near_pi])
    for q in qs:
        r = Q.rot_to_quat(o.rotmat(q))
        assert r[3] >= 0.0
        np.testing.assert_allclose(r, o.qnormalize(q), atol=1e-12)


@pytest.mark.parametrize("scale", [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.5, 2.0, np.pi - 1e-6])
def test_exp_matches_formula_and_log_round_trips(scale):
    """exp_q against the §1 formula; log(exp(φ)) = φ for |φ| from 0 to just below π.

    Tolerance: 1e-14 absolute for exp; log near π loses accuracy like 1/sin(|φ|/2)·ulp,
    so 1e-9 relative there (still exact to ~1e-6 of the tiny distance to π).
    """
    axis = np.array([0.36, -0.48, 0.8])
    phi = scale * axis
    q = Q.quat_exp(phi)
    np.testing.assert_allclose(q, o.qexp(phi), atol=TOL)
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=TOL)
    np.testing.assert_allclose(Q.quat_log(q), phi, atol=1e-15 + 1e-9 * scale)


def test_exp_batch_and_log_of_negated_quaternion():
    """Batched exp/log; log(−q) = log(q) (canonical hemisphere, same rotation)."""
    phis = RNG.normal(size=(20, 3))
    phis *= (np.minimum(np.linalg.norm(phis, axis=1), 3.0) / np.linalg.norm(phis, axis=1))[:, None]
    qs = Q.quat_exp(phis)
    np.testing.assert_allclose(qs, o.qexp(phis), atol=TOL)
    np.testing.assert_allclose(Q.quat_log(qs), phis, atol=1e-13)
    np.testing.assert_allclose(Q.quat_log(-qs), phis, atol=1e-13)


def test_exp_rotation_matrix_is_expm_of_minus_skew():
    """C(exp_q(φ)) = expm(−⌊φ×⌋) (left perturbation acts on {I} vectors)."""
    for phi in RNG.normal(size=(10, 3)):
        np.testing.assert_allclose(Q.quat_to_rot(Q.quat_exp(phi)), expm(-o.skew(phi)), atol=1e-13)


def test_omega_matrix_and_square():
    """Ω(ω) equals the §2 layout, Ω(ω) q = [ω;0] ⊗ q, Ω(ω)² = −|ω|² I₄."""
    for w in RNG.normal(size=(5, 3)):
        Om = Q.omega_matrix(w)
        np.testing.assert_allclose(Om, o.omega(w), atol=TOL)
        np.testing.assert_allclose(Om @ Om, -np.dot(w, w) * np.eye(4), atol=1e-13)
        q = QS[0]
        np.testing.assert_allclose(Om @ q, o.qmul(np.r_[w, 0.0], q), atol=TOL)


def test_xi_matrix():
    """½Ξ(q)ω = ½Ω(ω)q (the two §2 forms of q̇)."""
    for q, w in zip(QS[:5], RNG.normal(size=(5, 3)), strict=True):
        np.testing.assert_allclose(Q.xi_matrix(q) @ w, o.omega(w) @ q, atol=TOL)


def test_kinematics_quaternion_and_dcm_agree():
    """Integrating q̇ = ½Ω(ω(t))q and Ċ = −⌊ω(t)×⌋C over 2 s gives the same C (1e-9).

    A time-varying body rate is used so that a sign error in Ω (erratum E9) cannot cancel.
    Tolerance: solve_ivp with rtol 1e-12 on both systems.
    """
    def w_of(t):
        return np.array([0.8 * np.sin(2 * t), 0.5 * np.cos(3 * t), 0.3 + 0.2 * t])

    q0 = QS[3]
    sol_q = solve_ivp(lambda t, q: 0.5 * Q.omega_matrix(w_of(t)) @ q, (0, 2), q0, rtol=1e-12, atol=1e-13)
    sol_c = solve_ivp(
        lambda t, c: (-o.skew(w_of(t)) @ c.reshape(3, 3)).ravel(), (0, 2), o.rotmat(q0).ravel(), rtol=1e-12, atol=1e-13
    )
    qT = sol_q.y[:, -1] / np.linalg.norm(sol_q.y[:, -1])
    np.testing.assert_allclose(o.rotmat(qT), sol_c.y[:, -1].reshape(3, 3), atol=1e-9)


def test_hamilton_and_scipy_conversions():
    """JPL q_IG read as Hamilton xyzw is R_GI: scipy matrix = C(q)ᵀ; wxyz reorders; round trips."""
    for q in QS[:10]:
        np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), o.rotmat(q).T, atol=TOL)
        np.testing.assert_allclose(Q.quat_to_hamilton(q), q, atol=0)
        np.testing.assert_allclose(Q.quat_from_hamilton(q), q, atol=TOL)
        np.testing.assert_allclose(Q.quat_to_hamilton(q, scalar_first=True), np.r_[q[3], q[:3]], atol=0)
        np.testing.assert_allclose(Q.quat_from_hamilton(np.r_[q[3], q[:3]], scalar_first=True), q, atol=TOL)
        R = Q.quat_to_scipy(q)
        np.testing.assert_allclose(R.as_matrix(), o.rotmat(q).T, atol=TOL)
        x_I = RNG.normal(size=3)
        np.testing.assert_allclose(R.apply(x_I), o.rotmat(q).T @ x_I, atol=TOL)
        r = Q.quat_from_scipy(Rotation.from_quat(q))
        np.testing.assert_allclose(o.rotmat(r), o.rotmat(q), atol=TOL)


def test_products_reverse_order_in_scipy():
    """Rotation.from_quat(q ⊗_JPL p) = Rotation(p) * Rotation(q)."""
    for q, p in zip(QS[:10], PS[:10], strict=True):
        lhs = Rotation.from_quat(Q.quat_multiply(q, p)).as_matrix()
        rhs = (Rotation.from_quat(p) * Rotation.from_quat(q)).as_matrix()
        np.testing.assert_allclose(lhs, rhs, atol=TOL)


def test_from_rotvec_numbers_equal_exp():
    """Rotation.from_rotvec(φ).as_quat() has the same four numbers as exp_q(φ) (|φ| < π)."""
    for phi in RNG.normal(size=(10, 3)):
        phi = phi * min(1.0, 3.0 / np.linalg.norm(phi))
        np.testing.assert_allclose(Q.quat_exp(phi), Rotation.from_rotvec(phi).as_quat(), atol=TOL)


def test_normalize_canonical_sign():
    """quat_normalize gives unit norm and q4 ≥ 0; the rotation is unchanged."""
    raw = RNG.normal(size=(30, 4)) * 3.0
    n = Q.quat_normalize(raw)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=TOL)
    assert np.all(n[:, 3] >= 0.0)
    np.testing.assert_allclose(o.rotmat(n), o.rotmat(raw / np.linalg.norm(raw, axis=1, keepdims=True)), atol=TOL)
