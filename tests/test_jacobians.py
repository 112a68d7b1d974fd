r"""Error-state Jacobians F, G of every frame model against an independent numerical twin.

The twin (``oracles.error_derivative``) builds the true state ``x = x̂ ⊞ δx``
(``q = exp_q(δθ) ⊗ q̂`` with the JPL product written in the oracle), evaluates the true and the
nominal continuous dynamics of conventions.md §6 (local, inertial) or §7 (ECEF, ω_G = [0,0,Ω]),
with the noise entering as ``n = [n_g, n_wg, n_a, n_wa]``, and returns ``d/dt (x ⊟ x̂)``; the
attitude rate is obtained from ``δq = q ⊗ q̂⁻¹``. F = ∂/∂δx and G = ∂/∂n at 0 by complex step
(exact to round-off, hence the 1e-12 tolerance relative to the largest input magnitude) and,
once per frame, by central differences (h = 1e-6: truncation and round-off ≈ 1e-9, tolerance
1e-7).

For the WGS-84 gravitation model the twin uses ``g(p̂) + J (p − p̂)`` with J from central
differences (h = 1 m) of the model's own ``gravity_at`` — an independent derivative of the
model — so ``F[ṽ, p̃]`` must contain ``∂g/∂p − ⌊ω_G×⌋²``.
"""

import numpy as np
import oracles as o
import pytest

from eskf.frames import EcefFrame, InertialFrame, LocalFrame
from eskf.state import NominalState

RNG = np.random.default_rng(7)
G_VEC = np.array([0.0, 0.0, -9.81])
LAT, LON = np.deg2rad(48.1), np.deg2rad(11.6)
P_EARTH = o.geodetic_to_ecef(LAT, LON, 520.0)
G_EARTH_VEC = -9.81 * o.enu_axes(LAT, LON)[2]


def _state(q, bg, v, ba, p):
    return NominalState(q=q, bg=bg, v=v, ba=ba, p=p)


def _cases(p_base, accel_up):
    """(name, state-tuple, ω_m, a_m): identity, near-singular and random states."""
    up = accel_up
    ident = (np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3), np.zeros(3), p_base.copy())
    # rotation by π − 2e-9 (q4 ≈ 1e-9), ω tiny and parallel to a
    qpi = o.qexp(np.array([0.0, 1.0, 1.0]) / np.sqrt(2) * (np.pi - 2e-9))
    near = (qpi, np.full(3, 1e-12), np.array([1e-9, 0, 0]), np.zeros(3), p_base + 1e-3)
    out = [
        ("identity", ident, np.zeros(3), up),
        ("near_singular", near, np.full(3, 1e-11), np.full(3, 5.0)),
    ]
    for i in range(3):
        q = o.qnormalize(RNG.normal(size=4))
        x = (q, RNG.normal(size=3) * 0.01, RNG.normal(size=3) * 3, RNG.normal(size=3) * 0.1,
             p_base + RNG.normal(size=3) * 50)
        out.append((f"random{i}", x, RNG.normal(size=3), up + RNG.normal(size=3) * 3))
    return out


FRAMES = {
    "local_enu": (lambda: LocalFrame(), "local", G_VEC, np.zeros(3)),
    "local_ned": (lambda: LocalFrame.ned(), "local", -G_VEC, np.zeros(3)),
    "ecef_const": (lambda: EcefFrame(gravity=G_EARTH_VEC), "ecef", G_EARTH_VEC, P_EARTH),
    "ecef_wgs84": (lambda: EcefFrame(), "ecef", None, P_EARTH),
    "inertial_const": (lambda: InertialFrame(gravity=G_VEC), "inertial", G_VEC, np.zeros(3)),
    "inertial_wgs84": (lambda: InertialFrame(), "inertial", None, P_EARTH),
}


def _spec(frame, kind, gvec, p_hat):
    if gvec is None:
        return o.FrameSpec.linearised(kind, frame.gravity_at, p_hat)
    return o.FrameSpec(kind, gvec)


PARAMS = [
    (fname, case) for fname in FRAMES for case in range(5)
]


@pytest.mark.parametrize("fname,case", PARAMS)
def test_F_G_complex_step(fname, case):
    """F and G equal the complex-step derivatives of the exact error dynamics (all frames)."""
    make, kind, gvec, p_base = FRAMES[fname]
    frame = make()
    up = -np.asarray(frame.gravity_at(p_base if gvec is None else np.zeros(3)), float)
    name, x, wm, am = _cases(p_base, up)[case]
    F, G = frame.error_jacobians(_state(*x), wm, am)
    spec = _spec(frame, kind, gvec, x[4])
    Fo, Go = o.numerical_jacobians(spec, x, wm, am, method="complex")
    scale = max(1.0, np.abs(am).max(), np.abs(wm).max())
    np.testing.assert_allclose(F, Fo, rtol=0, atol=1e-12 * scale, err_msg=f"F {fname} {name}")
    np.testing.assert_allclose(G, Go, rtol=0, atol=1e-12 * scale, err_msg=f"G {fname} {name}")


@pytest.mark.parametrize("fname", list(FRAMES))
def test_F_G_central_differences(fname):
    """Same at a random state with central differences of the twin (tolerance 1e-7)."""
    make, kind, gvec, p_base = FRAMES[fname]
    frame = make()
    up = -np.asarray(frame.gravity_at(p_base if gvec is None else np.zeros(3)), float)
    _, x, wm, am = _cases(p_base, up)[3]
    F, G = frame.error_jacobians(_state(*x), wm, am)
    Fo, Go = o.numerical_jacobians(_spec(frame, kind, gvec, x[4]), x, wm, am, method="central")
    np.testing.assert_allclose(F, Fo, rtol=0, atol=1e-7)
    np.testing.assert_allclose(G, Go, rtol=0, atol=1e-7)


@pytest.mark.parametrize("fname", ["ecef_wgs84", "inertial_wgs84"])
def test_F_vp_contains_gravity_gradient(fname):
    """F[ṽ, p̃] = ∂g/∂p − ⌊ω_G×⌋² with ∂g/∂p by central differences of the model.

    Also a sanity check of the size: ∂g/∂p ≈ −(GM/r³)(I − 3 r̂r̂ᵀ) (point mass; J2 changes it by
    ~1e-3 relative), ≈ 1.5e-6 s⁻², far above the 5.3e-9 s⁻² of ⌊ω_G×⌋².
    """
    make, kind, _, p = FRAMES[fname]
    frame = make()
    state = _state(np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3), np.zeros(3), p)
    F, _ = frame.error_jacobians(state, np.zeros(3), np.array([0, 0, 9.8]))
    J = o.FrameSpec.linearised(kind, frame.gravity_at, p).gradient_fd
    W = o.skew(o.OMEGA_G_ECEF) if kind == "ecef" else np.zeros((3, 3))
    np.testing.assert_allclose(F[6:9, 12:15], J - W @ W, rtol=0, atol=1e-13)
    r = np.linalg.norm(p)
    point_mass = -(3.986004418e14 / r**3) * (np.eye(3) - 3 * np.outer(p, p) / r**2)
    np.testing.assert_allclose(J, point_mass, rtol=0, atol=1e-2 * np.abs(point_mass).max())


def test_ecef_theta_block_is_exact_not_msckf2007():
    """ECEF F[δθ,δθ] = −⌊(ω_m − b̂_g)×⌋, not −⌊ω̂×⌋ with ω̂ = ω_m − b̂_g − Ĉω_G (conventions §7).

    The two differ by ⌊Ĉω_G×⌋ (≈ 7e-5), 1e7 times the complex-step tolerance.
    """
    frame = EcefFrame(gravity=G_EARTH_VEC)
    q = o.qnormalize(RNG.normal(size=4))
    bg, wm = np.array([1e-3, -2e-3, 5e-4]), np.array([0.2, -0.1, 0.3])
    F, _ = frame.error_jacobians(_state(q, bg, np.zeros(3), np.zeros(3), P_EARTH), wm, np.array([0, 0, 9.8]))
    np.testing.assert_allclose(F[0:3, 0:3], -o.skew(wm - bg), atol=1e-15)
    wrong = -o.skew(wm - bg - o.rotmat(q) @ o.OMEGA_G_ECEF)
    assert np.abs(F[0:3, 0:3] - wrong).max() > 1e-5


@pytest.mark.parametrize("fname", list(FRAMES))
def test_nominal_derivative_matches_model(fname):
    """frame.nominal_derivative returns ω̂ and v̂̇ of the §6/§7 nominal model (twin with n = 0)."""
    make, kind, gvec, p_base = FRAMES[fname]
    frame = make()
    up = -np.asarray(frame.gravity_at(p_base if gvec is None else np.zeros(3)), float)
    _, (q, bg, v, ba, p), wm, am = _cases(p_base, up)[4]
    w_hat, vdot = frame.nominal_derivative(q, v, p, bg, ba, wm, am)
    spec = o.FrameSpec(kind, (lambda pp: frame.gravity_at(pp)) if gvec is None else gvec)
    qd, _, vd, _, _ = o.true_derivative(spec, q, bg, v, ba, p, wm, am, np.zeros(12))
    w_expect = wm - bg - (o.rotmat(q) @ o.OMEGA_G_ECEF if kind == "ecef" else 0.0)
    np.testing.assert_allclose(w_hat, w_expect, atol=1e-15)
    np.testing.assert_allclose(0.5 * o.omega(w_hat) @ q, qd, atol=1e-15)
    np.testing.assert_allclose(vdot, vd, rtol=1e-13, atol=1e-13)


def test_oracle_attitude_rate_against_time_differences():
    """Self-check of the twin: its δθ̇ equals d/dt log(q(t) ⊗ q̂(t)⁻¹) by central differences in t.

    At a large perturbation (|δθ| ≈ 0.5) and nonzero noise in the ECEF model, so the
    J_r⁻¹ factor and the C(q)ω_G term are exercised. Tolerance 1e-6 (time step 1e-5: O(τ²)
    truncation and 1e-16/τ round-off).
    """
    spec = o.FrameSpec("ecef", G_EARTH_VEC)
    q = o.qnormalize(RNG.normal(size=4))
    xh = (q, RNG.normal(size=3) * 0.01, RNG.normal(size=3), RNG.normal(size=3) * 0.1, RNG.normal(size=3) * 100)
    dx, n = RNG.normal(size=15) * 0.3, RNG.normal(size=12) * 0.1
    wm, am = RNG.normal(size=3), RNG.normal(size=3) * 5
    x = (o.qmul(o.qexp(dx[:3]), q), xh[1] + dx[3:6], xh[2] + dx[6:9], xh[3] + dx[9:12], xh[4] + dx[12:15])

    def advance(state, noise, tau):
        rates = o.true_derivative(spec, *state, wm, am, noise)
        out = tuple(a + tau * b for a, b in zip(state, rates, strict=True))
        return (out[0] / np.linalg.norm(out[0]),) + out[1:]

    tau = 1e-5
    fd = (o.boxminus(advance(x, n, tau), advance(xh, 0 * n, tau))
          - o.boxminus(advance(x, n, -tau), advance(xh, 0 * n, -tau))) / (2 * tau)
    np.testing.assert_allclose(o.error_derivative(spec, xh, dx, n, wm, am), fd, atol=1e-6)
