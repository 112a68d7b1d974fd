r"""Monte Carlo tools for covariance studies: sampled initial errors, the stochastic truth, NEES.

The truth of the nonlinear stochastic system (conventions.md §6–§7 with continuous white noise)

``q̇ = ½Ω(ω_m − b_g − n_g − C ω_G) q``, ``ḃ_g = n_wg``,
``v̇ = Cᵀ(a_m − b_a − n_a) + g(p) − 2⌊ω_G×⌋v − ⌊ω_G×⌋²p``, ``ḃ_a = n_wa``, ``ṗ = v``

is integrated for many runs at once, given the IMU measurements, on a grid finer than the IMU
(``h ≤ h_max``): per sub-step the attitude takes the exact exponential step with the integrated gyro
noise, v and p use the mid-step attitude and the exact joint integrals ``(∫n_a, ∫(h−s) n_a)`` of
the accelerometer noise, and the biases take Euler–Maruyama random-walk steps. Drawing the truth
given the measurements is the same error model as drawing measurements given the truth: to first
order the error ``x ⊟ x̂`` obeys ``δẋ = F δx + G n`` in both.

Between IMU samples the inputs follow the same ``sample_model`` as the propagator (evaluated at each
sub-step's midpoint), so a consistency check measures the covariance, not the input model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .propagator import interpolate_samples, prepare_samples
from .quaternion import quat_exp, quat_inverse, quat_log, quat_multiply, quat_normalize, quat_to_rot
from .state import BA, BG, IMU_DIM, THETA, NominalState, P, V

__all__ = [
    "StateBatch",
    "sample_initial_states",
    "error_states",
    "nees",
    "average_nees_band",
    "simulate_truth_sde",
]


@dataclass(frozen=True)
class StateBatch:
    """N states at one time: ``q`` (N, 4) JPL ``q_IG``; ``bg``, ``v``, ``ba``, ``p`` (N, 3)."""

    q: np.ndarray
    bg: np.ndarray
    v: np.ndarray
    ba: np.ndarray
    p: np.ndarray

    @property
    def n(self) -> int:
        return self.q.shape[0]

    @classmethod
    def repeat(cls, state: NominalState, n: int) -> StateBatch:
        """``n`` copies of one state."""
        return cls(*(np.tile(getattr(state, k), (n, 1)) for k in ("q", "bg", "v", "ba", "p")))

    def state(self, i: int, t: float = 0.0) -> NominalState:
        """Run ``i`` as a :class:`~eskf.state.NominalState`."""
        return NominalState(q=self.q[i], bg=self.bg[i], v=self.v[i], ba=self.ba[i], p=self.p[i], t=t)


def sample_initial_states(x_hat: NominalState, P0, n: int, rng=None) -> StateBatch:
    """``x = x̂ ⊞ δx`` with ``δx ~ N(0, P0)`` for ``n`` runs (``q = exp_q(δθ) ⊗ q̂``).

    Parameters
    ----------
    x_hat : NominalState
    P0 : array_like, shape (15, 15)
    n : int
    rng : numpy.random.Generator or int, optional
    """
    rng = np.random.default_rng(rng)
    dx = rng.multivariate_normal(np.zeros(IMU_DIM), np.asarray(P0, dtype=float), size=n, method="cholesky")
    return StateBatch(
        q=quat_multiply(quat_exp(dx[:, THETA]), x_hat.q),
        bg=x_hat.bg + dx[:, BG],
        v=x_hat.v + dx[:, V],
        ba=x_hat.ba + dx[:, BA],
        p=x_hat.p + dx[:, P],
    )


def error_states(batch: StateBatch, x_hat) -> np.ndarray:
    """``x ⊟ x̂`` (N, 15) for a batch of truths against one estimate (or a batch of estimates)."""
    dtheta = quat_log(quat_multiply(batch.q, quat_inverse(np.asarray(x_hat.q))))
    return np.concatenate(
        [dtheta, batch.bg - x_hat.bg, batch.v - x_hat.v, batch.ba - x_hat.ba, batch.p - x_hat.p], axis=1
    )


def nees(errors, P) -> np.ndarray:
    """Normalised estimation error squared ``eᵀ P⁻¹ e`` per run: errors (N, n), P (n, n) -> (N,)."""
    errors = np.atleast_2d(np.asarray(errors, dtype=float))
    sol = np.linalg.solve(np.asarray(P, dtype=float), errors.T)
    return np.einsum("ij,ji->i", errors, sol)


def average_nees_band(dof: int, n_runs: int, probability: float = 0.99) -> tuple[float, float]:
    """Two-sided ``probability`` band of the average NEES over ``n_runs`` runs of ``dof`` each.

    ``n_runs · ANEES ~ χ²(dof · n_runs)`` when the covariance is right.
    """
    from scipy.stats import chi2

    a = 0.5 * (1.0 - probability)
    lo, hi = chi2.ppf([a, 1.0 - a], dof * n_runs)
    return float(lo / n_runs), float(hi / n_runs)


def simulate_truth_sde(
    frame,
    t,
    omega_m,
    accel_m,
    x0: StateBatch,
    noise,
    *,
    h_max: float = 5e-4,
    sample_model: str = "cubic",
    rng=None,
    record_at=None,
):
    """Integrate the stochastic truth for ``x0.n`` runs over the IMU measurements.

    Parameters
    ----------
    frame : eskf.frames.FrameModel
    t : array_like (M,)
        IMU time stamps [s] (increasing); the runs start at ``t[0]``.
    omega_m, accel_m : array_like (M, 3)
        Measurements [rad/s], [m/s²] — the same for every run.
    x0 : StateBatch
        Initial truths (e.g. :func:`sample_initial_states`).
    noise : ImuNoise
        Continuous densities of the noises that drive the truth.
    h_max : float
        Largest sub-step [s].
    sample_model : {"cubic", "linear", "hold"}
        Inputs between samples, as in :class:`~eskf.propagator.Propagator`.
    rng : numpy.random.Generator or int, optional
    record_at : array_like of int, optional
        Sample indices at which to record the batch (default: only the last).

    Returns
    -------
    StateBatch or list of StateBatch
        At ``t[-1]``, or one per index of ``record_at``.
    """
    rng = np.random.default_rng(rng)
    s = prepare_samples(t, omega_m, accel_m)
    tt = s.t
    u = np.concatenate([s.omega_m, s.accel_m], axis=1)
    sg, sbg, sa, sba = noise.sigmas
    wG = np.asarray(frame.omega_G, dtype=float)
    rotating = bool(np.any(wG != 0.0))
    q, bg, v, ba, p = (np.array(getattr(x0, k), dtype=float) for k in ("q", "bg", "v", "ba", "p"))
    n = q.shape[0]
    record = None if record_at is None else {int(i) for i in np.atleast_1d(record_at)}
    out = []
    if record is not None and 0 in record:
        out.append(StateBatch(q.copy(), bg.copy(), v.copy(), ba.copy(), p.copy()))
    for k in range(tt.shape[0] - 1):
        dt = tt[k + 1] - tt[k]
        m = max(1, int(np.ceil(dt / h_max - 1e-9)))
        h = dt / m
        if sample_model == "hold":
            um = np.tile(u[k], (m, 1))
        else:
            um = interpolate_samples(tt, u, tt[k] + (np.arange(m) + 0.5) * h, sample_model)
        for j in range(m):
            w_in, a_in = um[j, :3], um[j, 3:]
            # integrated noises over the sub-step
            z = rng.standard_normal((n, 12))
            ig = sg * np.sqrt(h) * z[:, 0:3]
            i1 = sa * np.sqrt(h) * z[:, 3:6]
            i2 = sa * h**1.5 * (0.5 * z[:, 3:6] + z[:, 6:9] / (2.0 * np.sqrt(3.0)))
            C = quat_to_rot(q)
            rate = w_in - bg
            if rotating:
                rate = rate - C @ wG
            phi = rate * h - ig
            q_mid = quat_multiply(quat_exp(0.5 * phi), q)
            q = quat_multiply(quat_exp(phi), q)
            Cm_T = np.swapaxes(quat_to_rot(q_mid), 1, 2)
            acc = np.einsum("nij,nj->ni", Cm_T, a_in - ba) + frame.gravity_at(p + 0.5 * h * v)
            if rotating:
                acc = acc - 2.0 * np.cross(wG, v) - np.cross(wG, np.cross(wG, p))
            dv_noise = np.einsum("nij,nj->ni", Cm_T, i1)
            dp_noise = np.einsum("nij,nj->ni", Cm_T, i2)
            p = p + v * h + 0.5 * acc * h * h - dp_noise
            v = v + acc * h - dv_noise
            bg = bg + sbg * np.sqrt(h) * rng.standard_normal((n, 3))
            ba = ba + sba * np.sqrt(h) * rng.standard_normal((n, 3))
            del z
        q = quat_normalize(q)
        if record is not None and (k + 1) in record:
            out.append(StateBatch(q.copy(), bg.copy(), v.copy(), ba.copy(), p.copy()))
    if record is None:
        return StateBatch(q, bg, v, ba, p)
    return out
