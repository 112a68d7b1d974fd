r"""Discretisation ``(Φ, Qd)`` of :func:`eskf.discretize.discretize` (conventions.md §8).

F and G come from the independent numerical twin (``oracles.numerical_jacobians``) at a
handheld-motion state (|ω| ≈ 1.5 rad/s, |a| ≈ 10 m/s²) and at an ECEF state, with the
EuRoC/ADIS16448 densities. References: ``scipy.linalg.expm``, a 20-node Gauss–Legendre quadrature
of ``∫₀^Δt e^{Fs} G Qc Gᵀ e^{Fᵀs} ds``, ``filterpy.common.van_loan_discretization`` (which assumes
unit noise, so it gets ``G sqrtm(Qc)``), and the closed forms of §8 written out here.

Qd entries span 1e-20 … 1e-8, so Qd comparisons are made after the diagonal scaling
``D^-½ (Qd − Qref) D^-½`` (D = diag(Qref)), i.e. relative to the correlation scale.
"""

import numpy as np
import oracles as o
import pytest
from filterpy.common import van_loan_discretization
from scipy.linalg import expm, sqrtm

from eskf.discretize import discretize

SG, SBG, SA, SBA = 1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3
QC = np.diag(np.repeat([SG**2, SBG**2, SA**2, SBA**2], 3))
DT = 0.005


def _moving_local():
    q = o.qexp(np.array([0.3, -0.2, 0.9]))
    x = (q, np.array([1e-3, -2e-3, 5e-4]), np.array([1.0, -0.5, 0.2]), np.array([0.02, 0.01, -0.03]),
         np.array([1.0, 2.0, 0.5]))
    wm, am = np.array([0.9, -0.8, 0.9]), np.array([3.0, -4.0, 8.5])
    return o.numerical_jacobians(o.FrameSpec("local", [0, 0, -9.81]), x, wm, am)


def _moving_ecef():
    p = o.geodetic_to_ecef(0.7, 0.2, 100.0)
    q = o.qexp(np.array([1.0, 0.4, -0.3]))
    x = (q, np.zeros(3), np.array([10.0, -3.0, 1.0]), np.zeros(3), p)
    return o.numerical_jacobians(o.FrameSpec("ecef", -9.8 * o.enu_axes(0.7, 0.2)[2]), x,
                                 np.array([0.1, 0.3, -0.2]), np.array([0.5, 1.0, 9.8]))


CASES = {"local": _moving_local(), "ecef": _moving_ecef()}


def _scaled_err(A, B):
    d = np.sqrt(np.diag(B))
    return np.abs((A - B) / np.outer(d, d)).max()


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("dt", [DT, 0.1])
def test_phi_expm_matches_scipy(case, dt):
    """Φ (default ``phi="expm"``, from the Van Loan exponential) = scipy expm(FΔt) to 1e-13."""
    F, G = CASES[case]
    Phi, _ = discretize(F, G, QC, dt)
    np.testing.assert_allclose(Phi, expm(F * dt), rtol=0, atol=1e-13)
    for method in ("trapezoid", "taylor3", "phi_q_phi", "simple"):
        Phi_m, _ = discretize(F, G, QC, dt, method=method, phi="expm")
        np.testing.assert_allclose(Phi_m, expm(F * dt), rtol=0, atol=1e-13)


@pytest.mark.parametrize("case", list(CASES))
def test_taylor_phi_converges(case):
    """Taylor-N Φ equals the partial sum Σ_{k≤N}(FΔt)^k/k! and its error vs expm falls with N.

    At Δt = 0.1 s (‖FΔt‖ ≈ 1) the error must drop by more than 3× per order until round-off.
    """
    F, G = CASES[case]
    dt = 0.1
    ref = expm(F * dt)
    errs = []
    term, partial = np.eye(15), np.eye(15)
    for n in range(1, 7):
        term = term @ (F * dt) / n
        partial = partial + term
        Phi, _ = discretize(F, G, QC, dt, method="simple", phi=f"taylor{n}")
        np.testing.assert_allclose(Phi, partial, rtol=0, atol=1e-14)
        errs.append(np.abs(Phi - ref).max())
    assert all(b < a / 3 for a, b in zip(errs, errs[1:], strict=False) if a > 1e-13), errs


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("dt", [DT, 0.1])
def test_van_loan_qd_matches_quadrature_and_filterpy(case, dt):
    """Van Loan Qd = Gauss–Legendre quadrature (scaled 1e-10) = filterpy (scaled 1e-10).

    filterpy's ``van_loan_discretization(F, G, dt)`` assumes unit white noise, hence G sqrtm(Qc).
    Qd must be symmetric and PSD.
    """
    F, G = CASES[case]
    Phi, Qd = discretize(F, G, QC, dt, method="van_loan")
    Qref = o.gauss_legendre_qd(F, G @ QC @ G.T, dt)
    assert _scaled_err(Qd, Qref) < 1e-10
    phi_fp, q_fp = van_loan_discretization(F, G @ np.real(sqrtm(QC)), dt)
    assert _scaled_err(Qd, q_fp) < 1e-10
    np.testing.assert_allclose(Phi, phi_fp, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(Qd, Qd.T)
    assert np.linalg.eigvalsh(Qd).min() > -1e-12 * np.abs(Qd).max()


@pytest.mark.parametrize("case", list(CASES))
def test_approximate_qd_closed_forms(case):
    """simple = QΔt, phi_q_phi = ΦQΦᵀΔt, trapezoid = ½(ΦQΦᵀ+Q)Δt, taylor3 = §8 series (Q = GQcGᵀ).

    These are the formulas of §8 written out here; tolerance 1e-12 of max|Qd|.
    """
    F, G = CASES[case]
    Q = G @ QC @ G.T
    Phi = expm(F * DT)
    expected = {
        "simple": Q * DT,
        "phi_q_phi": Phi @ Q @ Phi.T * DT,
        "trapezoid": 0.5 * (Phi @ Q @ Phi.T + Q) * DT,
        "taylor3": Q * DT + (F @ Q + Q @ F.T) * DT**2 / 2
        + (F @ F @ Q + 2 * F @ Q @ F.T + Q @ F.T @ F.T) * DT**3 / 6,
    }
    for method, ref in expected.items():
        _, Qd = discretize(F, G, QC, DT, method=method)
        np.testing.assert_allclose(Qd, ref, rtol=0, atol=1e-12 * np.abs(ref).max(), err_msg=method)


def test_textbook_position_velocity_entries():
    """With only accelerometer white noise and F[p,v] = I (ω̂ = â = 0): Van Loan gives the exact
    vv = σ_a²Δt, pv = σ_a²Δt²/2, pp = σ_a²Δt³/3; QΔt drops pv, pp; ΦQΦᵀΔt doubles pv and
    triples pp; the trapezoid gets pv exactly and pp × 1.5; Taylor-3 is exact here.
    """
    F, G = o.numerical_jacobians(o.FrameSpec("local", [0, 0, 0]),
                                 (np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)),
                                 np.zeros(3), np.zeros(3))
    Qc = np.diag(np.repeat([0.0, 0.0, SA**2, 0.0], 3))
    s2 = SA**2
    I3 = np.eye(3)
    factors = {  # (pv factor, pp factor) relative to the textbook values
        "van_loan": (1.0, 1.0), "taylor3": (1.0, 1.0), "trapezoid": (1.0, 1.5),
        "phi_q_phi": (2.0, 3.0), "simple": (0.0, 0.0),
    }
    for method, (fpv, fpp) in factors.items():
        _, Qd = discretize(F, G, Qc, DT, method=method)
        tol = 1e-9 * s2 * DT**3
        np.testing.assert_allclose(Qd[6:9, 6:9], s2 * DT * I3, rtol=1e-12, atol=tol, err_msg=method)
        np.testing.assert_allclose(Qd[12:15, 6:9], fpv * s2 * DT**2 / 2 * I3, rtol=0, atol=tol, err_msg=method)
        np.testing.assert_allclose(Qd[12:15, 12:15], fpp * s2 * DT**3 / 3 * I3, rtol=0, atol=tol, err_msg=method)


def test_invalid_arguments_raise():
    """dt ≤ 0, an unknown method or an unknown Φ option are errors (ValueError subclasses)."""
    F, G = CASES["local"]
    for kwargs in ({"dt": 0.0}, {"dt": -1e-3}, {"dt": DT, "method": "bogus"}, {"dt": DT, "phi": "taylor0"},
                   {"dt": DT, "phi": "pade"}):
        with pytest.raises(ValueError):
            discretize(F, G, QC, **kwargs)
