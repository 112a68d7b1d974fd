"""eskf.montecarlo: the library's stochastic truth agrees with the propagated covariance, and the
tools (⊞ sampling, ⊟ errors, NEES, χ² band) are right. The independent Monte Carlo of the core
lives in test_monte_carlo.py with its own oracle; this file checks the library tool itself."""

import numpy as np
import pytest
from scipy.stats import chi2

import eskf
from eskf.montecarlo import (
    StateBatch,
    average_nees_band,
    error_states,
    nees,
    sample_initial_states,
    simulate_truth_sde,
)

NOISE = eskf.ImuNoise(2e-3, 2e-4, 2e-2, 3e-2)
P0 = np.diag(np.repeat([0.01, 2e-3, 0.05, 0.05, 0.02], 3) ** 2)


def test_sampling_and_errors_round_trip():
    x0 = eskf.FigureEightTrajectory().state_at(1.0)
    batch = sample_initial_states(x0, P0, 4000, rng=0)
    e = error_states(batch, x0)
    # ⊟ undoes ⊞ and the sample covariance is P0 (4000 samples: ±2.2 % per variance at 1σ)
    np.testing.assert_allclose(np.cov(e.T).diagonal() / P0.diagonal(), 1.0, atol=0.1)
    one = batch.state(7)
    np.testing.assert_allclose(one.boxminus(x0), e[7], atol=1e-12)
    assert StateBatch.repeat(x0, 3).q.shape == (3, 4)


def test_nees_and_band():
    rng = np.random.default_rng(3)
    P = np.diag([1.0, 4.0, 9.0])
    e = rng.multivariate_normal(np.zeros(3), P, size=20000)
    assert abs(nees(e, P).mean() - 3.0) < 0.05
    lo, hi = average_nees_band(15, 1000, 0.99)
    assert lo == pytest.approx(chi2.ppf(0.005, 15000) / 1000)
    assert lo < 15 < hi


@pytest.mark.parametrize("frame_name", ["local", "ecef"])
def test_truth_consistent_with_propagated_covariance(frame_name):
    """500 runs, 1 s, moving: ANEES inside the 99 % band; a P with noise inflated 1.3× is not."""
    if frame_name == "local":
        frame, traj = eskf.LocalFrame(), eskf.FigureEightTrajectory()
    else:
        frame, traj = eskf.EcefFrame(), eskf.EcefTrajectory(eskf.FigureEightTrajectory())
    rec = eskf.simulate_imu(traj, frame, 200.0, 1.0)
    x0 = traj.state_at(0.0)
    res = eskf.Propagator(frame, NOISE).propagate(x0, P0, rec.t, rec.omega_m, rec.accel_m)
    batch = sample_initial_states(x0, P0, 500, rng=11)
    truth = simulate_truth_sde(frame, rec.t, rec.omega_m, rec.accel_m, batch, NOISE, rng=12, h_max=1e-3)
    e = error_states(truth, res.state)
    lo, hi = average_nees_band(15, 500)
    anees = nees(e, res.P).mean()
    assert lo < anees < hi, (anees, lo, hi)
    bad = eskf.Propagator(frame, NOISE.inflated(1.3)).propagate(x0, P0 * 1.69, rec.t, rec.omega_m, rec.accel_m)
    assert not lo < nees(e, bad.P).mean() < hi


def test_record_at_returns_intermediate_batches():
    frame = eskf.LocalFrame()
    rec = eskf.simulate_imu(eskf.StaticTrajectory(), frame, 100.0, 0.1)
    batch = StateBatch.repeat(eskf.NominalState.identity(), 5)
    quiet = eskf.ImuNoise(0.0, 0.0, 0.0, 0.0)
    out = simulate_truth_sde(frame, rec.t, rec.omega_m, rec.accel_m, batch, quiet, record_at=[0, 5, 10])
    assert len(out) == 3
    for b in out:  # noiseless and at rest: stays at the origin
        np.testing.assert_allclose(b.p, 0.0, atol=1e-12)
        np.testing.assert_allclose(b.v, 0.0, atol=1e-12)
