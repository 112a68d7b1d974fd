r"""Independent test oracles for the eskf core, written from conventions.md only.

Nothing here imports :mod:`eskf`: every formula is re-derived so the tests compare the core
against a second, separate implementation.

Conventions (conventions.md §1, §5): JPL quaternion ``q = [qv; q4]`` (xyzw storage),
``q ⊗ p = [q4 pv + p4 qv − qv × pv; q4 p4 − qv·pv]``, ``C(q)`` maps {G} vectors into {I},
error state ``δx = [δθ, b̃g, ṽ, b̃a, p̃]`` with ``q = exp_q(δθ) ⊗ q̂``, noise
``n = [n_g, n_wg, n_a, n_wa]``.

All quaternion helpers broadcast over leading axes (``(..., 4)``) and accept complex input
(no ``abs``, no branch on the value except for tiny-angle series), so that Jacobians can be
taken by the complex step.
"""

from __future__ import annotations

import numpy as np

EARTH_RATE = 7.292115e-5
OMEGA_G_ECEF = np.array([0.0, 0.0, EARTH_RATE])
THETA, BG, V, BA, P = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)

# --------------------------------------------------------------------------------------
# Quaternion algebra (JPL), complex-safe and broadcasting
# --------------------------------------------------------------------------------------


def skew(v):
    """``⌊v×⌋`` (..., 3, 3)."""
    v = np.asarray(v)
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def cross(a, b):
    """``a × b`` written out (complex-safe, broadcasting)."""
    a, b = np.asarray(a), np.asarray(b)
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        -1,
    )


def dot(a, b):
    """Bilinear (not Hermitian) dot product over the last axis."""
    return np.sum(np.asarray(a) * np.asarray(b), axis=-1)


def qmul(q, p):
    """JPL product ``q ⊗ p`` (conventions §1, component form, ij = −k)."""
    q, p = np.asarray(q), np.asarray(p)
    qv, q4 = q[..., :3], q[..., 3:4]
    pv, p4 = p[..., :3], p[..., 3:4]
    vec = q4 * pv + p4 * qv - cross(qv, pv)
    sca = q4 * p4 - dot(qv, pv)[..., None]
    return np.concatenate([vec, sca], -1)


def qinv(q):
    """``q⁻¹ = [−qv; q4]`` (unit quaternions)."""
    q = np.asarray(q)
    return np.concatenate([-q[..., :3], q[..., 3:4]], -1)


def qnormalize(q):
    """Unit norm and canonical sign ``q4 ≥ 0`` (real input)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def rotmat(q):
    """``C(q) = (2q4² − 1) I − 2 q4 ⌊qv×⌋ + 2 qv qvᵀ`` (..., 3, 3); maps {G} into {I}."""
    q = np.asarray(q)
    qv, q4 = q[..., :3], q[..., 3]
    eye = np.eye(3)
    return (
        (2.0 * q4**2 - 1.0)[..., None, None] * eye
        - 2.0 * q4[..., None, None] * skew(qv)
        + 2.0 * qv[..., :, None] * qv[..., None, :]
    )


def _even_sqrt_funcs(t2):
    """``sin(θ/2)/θ`` and ``cos(θ/2)`` as analytic functions of ``θ² = t2``."""
    t2 = np.asarray(t2)
    small = np.abs(t2) < 1e-8
    safe = np.where(small, 1.0, t2)
    th = np.sqrt(safe + 0j) if np.iscomplexobj(t2) else np.sqrt(safe)
    s_big = np.sin(th / 2) / th
    c_big = np.cos(th / 2)
    s_small = 0.5 - t2 / 48.0 + t2**2 / 3840.0
    c_small = 1.0 - t2 / 8.0 + t2**2 / 384.0
    return np.where(small, s_small, s_big), np.where(small, c_small, c_big)


def qexp(phi):
    """``exp_q(φ) = [sin(|φ|/2) φ/|φ|; cos(|φ|/2)]`` (conventions §1)."""
    phi = np.asarray(phi)
    s, c = _even_sqrt_funcs(dot(phi, phi))
    return np.concatenate([s[..., None] * phi, c[..., None]], -1)


def qlog(q):
    """Inverse of :func:`qexp` on the canonical hemisphere (real input), |φ| ≤ π."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    v, w = q[..., :3], q[..., 3]
    s = np.linalg.norm(v, axis=-1)
    small = s < 1e-12
    ang = 2.0 * np.arctan2(s, w)
    k = np.where(small, 2.0 / np.where(w == 0, 1.0, w), ang / np.where(small, 1.0, s))
    return k[..., None] * v


def omega(w):
    """``Ω(ω) = [[−⌊ω×⌋, ω], [−ωᵀ, 0]]`` (..., 4, 4) (conventions §2)."""
    w = np.asarray(w)
    top = np.concatenate([-skew(w), w[..., :, None]], -1)
    bot = np.concatenate([-w[..., None, :], np.zeros_like(w[..., :1])[..., None]], -1)
    return np.concatenate([top, bot], -2)


def jr_inv(phi):
    r"""Inverse right Jacobian of SO(3) for ``R = expm(⌊φ×⌋)`` (= ``C(exp_q(φ))ᵀ``).

    ``J_r⁻¹(φ) = I + ½⌊φ×⌋ + (1/θ² − (1+cos θ)/(2θ sin θ)) ⌊φ×⌋²``; the coefficient is an
    even function of θ, evaluated by its series near 0 so complex steps work.
    """
    phi = np.asarray(phi)
    t2 = dot(phi, phi)
    small = np.abs(t2) < 1e-6
    safe = np.where(small, 1.0, t2)
    th = np.sqrt(safe + 0j) if np.iscomplexobj(t2) else np.sqrt(safe)
    c_big = 1.0 / safe - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th))
    c_small = 1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0
    c = np.where(small, c_small, c_big)
    K = skew(phi)
    return np.eye(3) + 0.5 * K + c[..., None, None] * (K @ K)


# --------------------------------------------------------------------------------------
# Nonlinear error-state dynamics (conventions §6, §7) and their numerical Jacobians
# --------------------------------------------------------------------------------------


class FrameSpec:
    """What the oracle needs of a frame: kind, earth rate and a gravitation function.

    ``kind`` is ``"local"``, ``"ecef"`` or ``"inertial"``. ``gravity(p)`` must accept complex
    ``p``; :meth:`linearised` builds one from any real model by central differences.
    """

    def __init__(self, kind, gravity, omega_G=None):
        self.kind = kind
        self.omega_G = np.zeros(3) if omega_G is None else np.asarray(omega_G, float)
        if kind == "ecef" and omega_G is None:
            self.omega_G = OMEGA_G_ECEF.copy()
        if callable(gravity):
            self.gravity = gravity
        else:
            g = np.asarray(gravity, float)
            self.gravity = lambda p, g=g: g + 0.0 * p

    @staticmethod
    def linearised(kind, real_gravity, p0, h=1.0, omega_G=None):
        """Gravity ``g(p0) + (∂g/∂p)(p − p0)``, gradient by central differences of the real model.

        Exact for first derivatives at ``p0``, which is all F needs.
        """
        p0 = np.asarray(p0, float)
        g0 = np.asarray(real_gravity(p0), float)
        J = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            J[:, j] = (np.asarray(real_gravity(p0 + e)) - np.asarray(real_gravity(p0 - e))) / (2 * h)
        spec = FrameSpec(kind, lambda p: g0 + (np.asarray(p) - p0) @ J.T, omega_G)
        spec.gradient_fd = J
        return spec


def true_derivative(spec, q, bg, v, ba, p, omega_m, accel_m, n):
    """Continuous dynamics of the true state driven by the measurements and noise ``n`` (12).

    Local/inertial (§6): ``q̇ = ½Ω(ω_m − b_g − n_g) q``, ``v̇ = Cᵀ(a_m − b_a − n_a) + g``.
    ECEF (§7): the body rate relative to ECEF is ``ω_m − b_g − n_g − C ω_G`` and
    ``v̇ = Cᵀ(a_m − b_a − n_a) − 2⌊ω_G×⌋v − ⌊ω_G×⌋²p + g(p)``.
    Returns ``(q̇, ḃg, v̇, ḃa, ṗ)``.
    """
    C = rotmat(q)
    w = omega_m - bg - n[0:3]
    if spec.kind == "ecef":
        w = w - C @ spec.omega_G
    qdot = 0.5 * omega(w) @ q
    vdot = C.T @ (accel_m - ba - n[6:9]) + spec.gravity(p)
    if spec.kind == "ecef":
        W = skew(spec.omega_G)
        vdot = vdot - 2.0 * W @ v - W @ (W @ p)
    return qdot, n[3:6] + 0.0 * bg, vdot, n[9:12] + 0.0 * ba, v


def error_derivative(spec, xhat, dx, n, omega_m, accel_m):
    r"""``d/dt (x ⊟ x̂)`` for ``x = x̂ ⊞ δx`` (15,), the exact nonlinear error dynamics.

    Attitude: ``δq = q ⊗ q̂⁻¹ = exp_q(δθ)``; ``δq̇ = q̇ ⊗ q̂⁻¹ + q ⊗ d(q̂⁻¹)/dt`` with
    ``d(q̂⁻¹)/dt = −q̂⁻¹ ⊗ q̂̇ ⊗ q̂⁻¹``. Writing ``δq̇ = ½[u; 0] ⊗ δq`` (JPL kinematics, so
    ``C(δq)ᵀ = expm(⌊δθ×⌋)`` has body rate ``u``) gives ``δθ̇ = J_r⁻¹(δθ) u``.
    ``xhat = (q̂, b̂g, v̂, b̂a, p̂)``.
    """
    qh, bgh, vh, bah, ph = xhat
    dth = dx[THETA]
    q = qmul(qexp(dth), qh)
    bg, v, ba, p = bgh + dx[BG], vh + dx[V], bah + dx[BA], ph + dx[P]
    qd, bgd, vd, bad, pd = true_derivative(spec, q, bg, v, ba, p, omega_m, accel_m, n)
    qhd, _, vhd, _, phd = true_derivative(spec, qh, bgh, vh, bah, ph, omega_m, accel_m, np.zeros(12))
    qh_inv = qinv(qh)
    dq = qmul(q, qh_inv)
    dqd = qmul(qd, qh_inv) + qmul(q, -qmul(qmul(qh_inv, qhd), qh_inv))
    u = 2.0 * qmul(dqd, qinv(dq))[:3]
    out = np.concatenate([jr_inv(dth) @ u, bgd, vd - vhd, bad, pd - phd])
    return out


def numerical_jacobians(spec, xhat, omega_m, accel_m, method="complex", h=None):
    """F (15, 15) and G (15, 12) of :func:`error_derivative` at δx = 0, n = 0.

    ``method="complex"``: complex step (h = 1e-30, exact to round-off);
    ``"central"``: central differences (h = 1e-6).
    """
    xhat = tuple(np.asarray(a, dtype=float) for a in xhat)
    omega_m, accel_m = np.asarray(omega_m, float), np.asarray(accel_m, float)
    F = np.empty((15, 15))
    G = np.empty((15, 12))

    def f(dx, n):
        return error_derivative(spec, xhat, dx, n, omega_m, accel_m)

    for cols, out in ((15, F), (12, G)):
        for j in range(cols):
            if method == "complex":
                hh = 1e-30 if h is None else h
                e = np.zeros(cols, complex)
                e[j] = 1j * hh
                args = (e, np.zeros(12, complex)) if cols == 15 else (np.zeros(15, complex), e)
                out[:, j] = f(*args).imag / hh
            else:
                hh = 1e-6 if h is None else h
                e = np.zeros(cols)
                e[j] = hh
                if cols == 15:
                    fp, fm = f(e, np.zeros(12)), f(-e, np.zeros(12))
                else:
                    fp, fm = f(np.zeros(15), e), f(np.zeros(15), -e)
                out[:, j] = (fp - fm) / (2 * hh)
    return F, G


def boxminus(x, xhat):
    """``x ⊟ x̂`` (..., 15) for tuples ``(q, bg, v, ba, p)``; δθ = log(q ⊗ q̂⁻¹)."""
    q, bg, v, ba, p = x
    qh, bgh, vh, bah, ph = xhat
    dth = qlog(qmul(q, qinv(qh)))
    return np.concatenate([dth, bg - bgh, v - vh, ba - bah, p - ph], -1)


# --------------------------------------------------------------------------------------
# Discretisation references (conventions §8)
# --------------------------------------------------------------------------------------


def gauss_legendre_qd(F, Q, dt, nodes=20):
    """``∫₀^Δt e^{Fs} Q e^{Fᵀs} ds`` by Gauss–Legendre quadrature (e^{Fs} by scipy expm)."""
    from scipy.linalg import expm

    x, w = np.polynomial.legendre.leggauss(nodes)
    s = 0.5 * dt * (x + 1.0)
    out = np.zeros_like(Q)
    for si, wi in zip(s, w, strict=True):
        E = expm(F * si)
        out += 0.5 * dt * wi * (E @ Q @ E.T)
    return out


# --------------------------------------------------------------------------------------
# Vectorised integrators (over runs) for the mean and for the stochastic truth
# --------------------------------------------------------------------------------------


def _interp(t_samples, y_samples, t):
    """Linear interpolation of samples (N, 3) or (R, N, 3) at scalar time ``t``."""
    k = int(np.clip(np.searchsorted(t_samples, t, side="right") - 1, 0, len(t_samples) - 2))
    a = (t - t_samples[k]) / (t_samples[k + 1] - t_samples[k])
    return (1.0 - a) * y_samples[..., k, :] + a * y_samples[..., k + 1, :]


def _rates(spec, q, v, p, w_in, f_in):
    """Nominal rates for batched states: ``q̇`` (R,4), ``v̇`` (R,3). ``w_in`` = ω_m − b_g."""
    C = rotmat(q)
    w = w_in
    if spec.kind == "ecef":
        w = w - np.einsum("rij,j->ri", C, spec.omega_G)
    qdot = 0.5 * qmul(np.concatenate([w, np.zeros_like(w[..., :1])], -1), q)
    vdot = np.einsum("rji,rj->ri", C, f_in) + spec.gravity(p)
    if spec.kind == "ecef":
        W = skew(spec.omega_G)
        vdot = vdot - 2.0 * v @ W.T - p @ (W @ W).T
    return qdot, vdot


def rk4_step(spec, q, v, p, t, h, w_of_t, f_of_t):
    """One classical RK4 step of (q, v, p) over [t, t+h]; inputs are callables of time."""
    def deriv(qq, vv, pp, tt):
        qd, vd = _rates(spec, qq, vv, pp, w_of_t(tt), f_of_t(tt))
        return qd, vd, vv

    k1 = deriv(q, v, p, t)
    k2 = deriv(q + 0.5 * h * k1[0], v + 0.5 * h * k1[1], p + 0.5 * h * k1[2], t + 0.5 * h)
    k3 = deriv(q + 0.5 * h * k2[0], v + 0.5 * h * k2[1], p + 0.5 * h * k2[2], t + 0.5 * h)
    k4 = deriv(q + h * k3[0], v + h * k3[1], p + h * k3[2], t + h)
    q = q + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    v = v + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    p = p + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return q / np.linalg.norm(q, axis=-1, keepdims=True), v, p


def integrate_nominal(spec, t, omega_m, accel_m, q0, v0, p0, bg=None, ba=None, substeps=1):
    """Vectorised RK4 mean propagation with linearly interpolated samples.

    ``omega_m, accel_m``: (N, 3) shared or (R, N, 3) per run; ``q0`` (R, 4) etc.
    Biases (R, 3) are held constant. Returns the final ``(q, v, p)``.
    """
    q, v, p = (np.array(a, dtype=float) for a in (q0, v0, p0))
    bg = np.zeros_like(v) if bg is None else np.asarray(bg, float)
    ba = np.zeros_like(v) if ba is None else np.asarray(ba, float)
    for k in range(len(t) - 1):
        h = (t[k + 1] - t[k]) / substeps
        for m in range(substeps):
            tt = t[k] + m * h
            q, v, p = rk4_step(
                spec, q, v, p, tt, h,
                lambda s: _interp(t, omega_m, s) - bg,
                lambda s: _interp(t, accel_m, s) - ba,
            )
    return q, v, p


def integrate_signals(spec, t_end, w_fn, a_fn, q0, v0, p0, steps):
    """Vectorised RK4 of the nominal ODE driven by exact continuous input functions of time."""
    q, v, p = (np.array(a, dtype=float) for a in (q0, v0, p0))
    h = t_end / steps
    for k in range(steps):
        q, v, p = rk4_step(spec, q, v, p, k * h, h, w_fn, a_fn)
    return q, v, p


def simulate_truth(spec, t, omega_m, accel_m, x0, sigmas, rng, substeps=5):
    r"""Monte Carlo truth of the continuous SDE given the (noisy) measurements.

    The measurements ``ω_m(t), a_m(t)`` (linear interpolation of the samples, the filter's
    input model) are fixed; the truth solves ``ω = ω_m − b_g − n_g``, ``f = a_m − b_a − n_a``
    with continuous white ``n_g, n_a`` (PSD σ_g², σ_a²) and random-walk biases
    (``ḃ = n_w``, PSD σ_bg², σ_ba²), on a grid ``substeps`` times finer than the IMU:
    a deterministic RK4 step, then the exact noise integrals of the sub-step
    (attitude ``exp_q(−∫n_g)``, velocity ``−Cᵀ∫n_a``, position ``−Cᵀ∫∫n_a`` jointly
    Gaussian with the velocity increment), then the bias steps.

    ``x0 = (q, bg, v, ba, p)`` each (R, ·); ``sigmas = (σ_g, σ_bg, σ_a, σ_ba)``.
    Returns the final ``(q, bg, v, ba, p)``.
    """
    q, bg, v, ba, p = (np.array(a, dtype=float) for a in x0)
    sg, sbg, sa, sba = sigmas
    R = q.shape[0]
    for k in range(len(t) - 1):
        h = (t[k + 1] - t[k]) / substeps
        for m in range(substeps):
            tt = t[k] + m * h
            bgc, bac = bg, ba
            q, v, p = rk4_step(
                spec, q, v, p, tt, h,
                lambda s, bgc=bgc: _interp(t, omega_m, s) - bgc,
                lambda s, bac=bac: _interp(t, accel_m, s) - bac,
            )
            xi = rng.standard_normal((R, 4, 3))
            dth_n = sg * np.sqrt(h) * xi[:, 0]
            q = qmul(qexp(-dth_n), q)
            w1 = sa * np.sqrt(h) * xi[:, 1]
            w2 = sa * h**1.5 * (0.5 * xi[:, 1] + xi[:, 2] / (2.0 * np.sqrt(3.0)))
            CT = np.swapaxes(rotmat(q), -1, -2)
            v = v - np.einsum("rij,rj->ri", CT, w1)
            p = p - np.einsum("rij,rj->ri", CT, w2)
            xb = rng.standard_normal((R, 2, 3))
            bg = bg + sbg * np.sqrt(h) * xb[:, 0]
            ba = ba + sba * np.sqrt(h) * xb[:, 1]
    return q, bg, v, ba, p


def sample_initial(xhat0, P0, R, rng):
    """``x0 = x̂0 ⊞ δx0`` with ``δx0 ~ N(0, P0)`` (R runs); returns (states, δx0)."""
    L = np.linalg.cholesky(P0)
    dx = rng.standard_normal((R, 15)) @ L.T
    qh, bgh, vh, bah, ph = (np.asarray(a, float) for a in xhat0)
    q = qmul(qexp(dx[:, THETA]), qh)
    return (q, bgh + dx[:, BG], vh + dx[:, V], bah + dx[:, BA], ph + dx[:, P]), dx


# --------------------------------------------------------------------------------------
# Earth geometry (independent of eskf.earth)
# --------------------------------------------------------------------------------------

A_WGS84 = 6378137.0
F_WGS84 = 1.0 / 298.257223563
E2_WGS84 = F_WGS84 * (2.0 - F_WGS84)


def geodetic_to_ecef(lat, lon, h=0.0):
    """WGS-84 geodetic → ECEF [m]."""
    N = A_WGS84 / np.sqrt(1.0 - E2_WGS84 * np.sin(lat) ** 2)
    return np.array(
        [
            (N + h) * np.cos(lat) * np.cos(lon),
            (N + h) * np.cos(lat) * np.sin(lon),
            (N * (1.0 - E2_WGS84) + h) * np.sin(lat),
        ]
    )


def enu_axes(lat, lon):
    """ECEF unit vectors (east, north, up) at (lat, lon) (geodetic up = ellipsoid normal)."""
    e = np.array([-np.sin(lon), np.cos(lon), 0.0])
    n = np.array([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)])
    u = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    return e, n, u


def somigliana(lat):
    """WGS-84 normal gravity magnitude on the ellipsoid [m/s²] (Somigliana's formula)."""
    ge, k = 9.7803253359, 0.00193185265241
    s2 = np.sin(lat) ** 2
    return ge * (1.0 + k * s2) / np.sqrt(1.0 - E2_WGS84 * s2)
