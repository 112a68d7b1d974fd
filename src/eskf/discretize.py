r"""Discretisation of the continuous error dynamics over one interval (conventions.md §8).

With ``F``, ``G`` held constant over ``Δt`` and ``Q = G Qc Gᵀ``:

* ``Φ = expm(F Δt)`` (``phi="expm"``, reference) or its Taylor series to order N (``"taylorN"``);
* ``Qd = ∫₀^Δt e^{Fs} Q e^{Fᵀs} ds``:

  - ``"van_loan"`` (exact): ``M = [[−F, Q], [0, Fᵀ]] Δt``, ``E = expm(M)``, ``Φ = E₂₂ᵀ``,
    ``Qd = Φ E₁₂``, symmetrised;
  - ``"trapezoid"``: ``½ (Φ Q Φᵀ + Q) Δt``;
  - ``"taylor3"``: ``QΔt + (FQ + QFᵀ)Δt²/2 + (F²Q + 2FQFᵀ + QFᵀ²)Δt³/6``;
  - ``"phi_q_phi"``: ``Φ Q Φᵀ Δt`` (msckf_vio);
  - ``"simple"``: ``Q Δt`` (``G Qc Gᵀ Δt``).

Recommendation (conventions.md §8, Monte Carlo): expm + Van Loan, or the trapezoid if cost
matters; avoid Taylor-1 Φ (it drops the p/θ coupling within a step).
"""

from __future__ import annotations

import numpy as np

from .errors import ArgumentError

__all__ = ["discretize", "phi_matrix", "phi_order", "QD_METHODS", "PHI_METHODS"]


def expm(A):
    """``scipy.linalg.expm`` (imported on first use, so ``import eskf`` does not load scipy)."""
    from scipy.linalg import expm as _expm

    return _expm(A)

QD_METHODS = ("van_loan", "trapezoid", "taylor3", "phi_q_phi", "simple")
PHI_METHODS = ("expm", "taylor1", "taylor2", "taylor3", "taylor4", "taylorN")


def phi_order(phi) -> int:
    """The Taylor order of a ``Φ`` method name: 0 for ``"expm"``, N for ``"taylorN"`` (N >= 1).

    The one parser of the ``phi`` option (used by :func:`phi_matrix`, the propagator and the
    config); N is written in ASCII digits.

    Raises
    ------
    ValueError
        (:class:`~eskf.errors.ArgumentError`) any other name, naming it.
    """
    if phi == "expm":
        return 0
    if isinstance(phi, str) and phi.startswith("taylor"):
        digits = phi[6:]
        if digits.isascii() and digits.isdigit() and int(digits) >= 1:
            return int(digits)
    raise ArgumentError(f"unknown phi {phi!r}; expected 'expm' or 'taylorN' with N >= 1")


def phi_matrix(F, dt: float, phi: str = "expm") -> np.ndarray:
    """State-transition matrix ``Φ`` (n, n) of ``F`` (n, n) over ``dt`` [s].

    Parameters
    ----------
    phi : {"expm", "taylorN"}
        ``scipy.linalg.expm`` (reference) or the Taylor series ``Σ_{k≤N} (FΔt)^k / k!``.
    """
    Fdt = np.asarray(F, dtype=float) * dt
    if phi == "expm":
        return expm(Fdt)
    n = phi_order(phi)
    out = np.eye(Fdt.shape[0])
    term = np.eye(Fdt.shape[0])
    for k in range(1, n + 1):
        term = term @ Fdt / k
        out = out + term
    return out


def discretize(F, G, Qc, dt: float, method: str = "van_loan", phi: str = "expm"):
    """Discrete ``(Φ, Qd)`` of ``δẋ = F δx + G n``, ``E[n nᵀ] = Qc δ(t−s)``, over ``dt``.

    Parameters
    ----------
    F : array_like, shape (n, n)
        Continuous error-state matrix [1/s].
    G : array_like, shape (n, m)
        Noise input matrix.
    Qc : array_like, shape (m, m)
        Continuous noise PSD (e.g. :attr:`eskf.ImuNoise.Qc`).
    dt : float
        Interval [s], > 0.
    method : {"van_loan", "trapezoid", "taylor3", "phi_q_phi", "simple"}
        How ``Qd`` is computed (module docstring).
    phi : {"expm", "taylorN"}
        How ``Φ`` is computed. With ``method="van_loan"`` and ``phi="expm"`` Φ comes out of the
        same matrix exponential; another ``phi`` replaces it.

    Returns
    -------
    Phi : ndarray, shape (n, n)
    Qd : ndarray, shape (n, n)
        Symmetric.
    """
    if not dt > 0.0:
        raise ArgumentError(f"dt must be > 0, got {dt}")
    F = np.asarray(F, dtype=float)
    G = np.asarray(G, dtype=float)
    Q = G @ np.asarray(Qc, dtype=float) @ G.T
    n = F.shape[0]
    if method == "van_loan":
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n] = -F
        M[:n, n:] = Q
        M[n:, n:] = F.T
        E = expm(M * dt)
        Phi_vl = E[n:, n:].T
        Qd = Phi_vl @ E[:n, n:]
        Phi = Phi_vl if phi == "expm" else phi_matrix(F, dt, phi)
    else:
        Phi = phi_matrix(F, dt, phi)
        if method == "trapezoid":
            Qd = 0.5 * (Phi @ Q @ Phi.T + Q) * dt
        elif method == "taylor3":
            FQ = F @ Q
            Qd = (
                Q * dt
                + (FQ + FQ.T) * dt**2 / 2.0
                + (F @ FQ + 2.0 * FQ @ F.T + (F @ FQ).T) * dt**3 / 6.0
            )
        elif method == "phi_q_phi":
            Qd = Phi @ Q @ Phi.T * dt
        elif method == "simple":
            Qd = Q * dt
        else:
            raise ArgumentError(f"unknown discretisation {method!r}; expected one of {QD_METHODS}")
    return Phi, 0.5 * (Qd + Qd.T)
