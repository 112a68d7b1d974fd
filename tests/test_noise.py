"""ImuNoise: Qc layout, inflation, discrete sigmas, Kalibr keys, and a PSD Monte Carlo check."""

import numpy as np
import pytest

from eskf.noise import ImuNoise

SIG = (1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)


def test_qc_layout():
    """Qc = diag(σ_g² I3, σ_bg² I3, σ_a² I3, σ_ba² I3) in the order [n_g, n_wg, n_a, n_wa]."""
    Qc = ImuNoise(*SIG).Qc
    assert Qc.shape == (12, 12)
    np.testing.assert_array_equal(Qc, np.diag(np.repeat(np.square(SIG), 3)))


def test_inflation_multiplies_every_sigma():
    """inflation k multiplies every σ, i.e. Qc by k²; from_kalibr and inflated() agree."""
    k = 10.0
    n = ImuNoise(*SIG, inflation=k)
    np.testing.assert_allclose(n.Qc, k**2 * np.diag(np.repeat(np.square(SIG), 3)), rtol=1e-15)
    np.testing.assert_allclose(ImuNoise(*SIG).inflated(k).Qc, n.Qc, rtol=1e-15)
    d = dict(zip(["gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                  "accelerometer_random_walk"], SIG, strict=True))
    np.testing.assert_allclose(ImuNoise.from_kalibr(d, inflation=k).Qc, n.Qc, rtol=1e-15)
    np.testing.assert_allclose(ImuNoise.from_kalibr(d).Qc, ImuNoise(*SIG).Qc, rtol=1e-15)


@pytest.mark.parametrize("dt", [0.005, 0.01, 1 / 400])
def test_discrete_sigmas(dt):
    """(σ_g/√Δt, σ_bg√Δt, σ_a/√Δt, σ_ba√Δt) (conventions §5, errata E18/E19)."""
    sg, sbg, sa, sba = SIG
    np.testing.assert_allclose(ImuNoise(*SIG).discrete_sigmas(dt),
                               (sg / np.sqrt(dt), sbg * np.sqrt(dt), sa / np.sqrt(dt), sba * np.sqrt(dt)), rtol=1e-15)
    with pytest.raises(ValueError):
        ImuNoise(*SIG).discrete_sigmas(0.0)


def test_white_samples_have_the_right_psd():
    """Samples of std σ_g/√Δt integrate to a random walk of variance σ_g² T (PSD σ_g²).

    20000 independent 1 s windows at 200 Hz: the sample variance of the integral has a relative
    standard error of √(2/20000) = 1 %, so a 5 % tolerance is 5 s.e.
    """
    dt, n_win, n = 0.005, 20000, 200
    sg = ImuNoise(*SIG).discrete_sigmas(dt)[0]
    rng = np.random.default_rng(11)
    integral = (rng.standard_normal((n_win, n)) * sg).sum(axis=1) * dt
    assert np.var(integral) / (SIG[0] ** 2 * n * dt) == pytest.approx(1.0, abs=0.05)
