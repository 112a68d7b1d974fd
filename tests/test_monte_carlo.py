r"""Monte Carlo consistency of the propagated covariance (1000 runs per scenario, vectorised).

Method (first-order consistency check, no per-run Python propagation):

* Fixed measurements: the noiseless IMU samples of a nominal trajectory (stationary local, moving
  local figure-eight, moving ECEF figure-eight). The filter propagates them ONCE with the core
  (nominal x̂(T) and covariance P(T) from P0); P does not depend on the noise realisation.
* Truth per run: ``x(0) = x̂(0) ⊞ δx0`` with ``δx0 ~ N(0, P0)`` (θ σ = 0.01 rad), then the
  continuous SDE of conventions §6/§7 driven by the *same* measurements through the measurement
  model, ``ω = ω_m − b_g − n_g``, ``f = a_m − b_a − n_a``, with continuous white ``n_g, n_a`` and
  random-walk biases, integrated on a grid 5× finer than the IMU (``oracles.simulate_truth``: RK4
  for the mean part plus the exact noise integrals of each sub-step). Drawing the truth given the
  measurements is the same error model as drawing measurements given the truth: in both the
  error ``x ⊟ x̂`` obeys ``δẋ = F δx + G n`` to first order.
* The inputs between samples are read linearly in both (``sample_model="linear"``), so the truth
  and the filter share one input model.
* Per-run error ``e = x(T) ⊟ x̂(T)``; NEES ``eᵀ P⁻¹ e``. The mean over N = 1000 runs times N is
  χ²(15 N) if P is right; it must lie in the two-sided 99 % band ``chi2.ppf([.005, .995], 15N)/N``
  (≈ 15 ± 0.45).

The core's nominal is also compared with the vectorised RK4 nominal of ``oracles`` (1e-9): the
truth's mean part and the filter's mean integrator agree, so the NEES measures the covariance only.
As a check of the test's power, the moving-local scenario also evaluates a P propagated with all
densities inflated by 1.3, which must fall outside the band.
"""

import numpy as np
import oracles as o
import pytest
from scipy.stats import chi2

from eskf.frames import EcefFrame, LocalFrame
from eskf.noise import ImuNoise
from eskf.propagator import Propagator
from eskf.simulate import EcefTrajectory, FigureEightTrajectory, simulate_imu
from eskf.state import NominalState

N_RUNS, RATE, T = 1000, 200.0, 2.0
SIGMAS = (2e-3, 2e-4, 2e-2, 3e-2)  # σ_g, σ_bg, σ_a, σ_ba: process noise comparable to P0
P0_SIG = np.repeat([0.01, 2e-3, 0.05, 0.05, 0.02], 3)
P0 = np.diag(P0_SIG**2)


def _scenario(name):
    if name == "stationary_local":
        frame = LocalFrame()
        n = int(T * RATE) + 1
        t = np.arange(n) / RATE
        wm, am = np.zeros((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1))
        x0 = NominalState.identity()
        spec = o.FrameSpec("local", [0, 0, -9.81])
    elif name == "moving_local":
        frame = LocalFrame()
        traj = FigureEightTrajectory()
        rec = simulate_imu(traj, frame, RATE, T)
        t, wm, am, x0 = rec.t, rec.omega_m, rec.accel_m, traj.state_at(0.0)
        spec = o.FrameSpec("local", [0, 0, -9.81])
    else:
        frame = EcefFrame()  # WGS-84 gravitation; the truth uses the same model
        traj = EcefTrajectory(FigureEightTrajectory(), lat_deg=47.0, lon_deg=8.0, height=400.0)
        rec = simulate_imu(traj, frame, RATE, T)
        t, wm, am, x0 = rec.t, rec.omega_m, rec.accel_m, traj.state_at(0.0)
        spec = o.FrameSpec("ecef", frame.gravity_at)
    return frame, spec, t, wm, am, x0


@pytest.mark.parametrize("name", ["stationary_local", "moving_local", "moving_ecef"])
def test_average_nees_in_chi2_band(name):
    """Average NEES over 1000 runs inside the 99 % χ² band for 15·1000 dof."""
    frame, spec, t, wm, am, x0 = _scenario(name)
    x0 = x0.replace(bg=np.array([1e-3, -2e-3, 5e-4]), ba=np.array([0.02, -0.01, 0.03]))
    res = Propagator(frame, ImuNoise(*SIGMAS), sample_model="linear").propagate(x0, P0, t, wm, am)
    est = res.state
    # the core's mean vs the independent vectorised RK4 nominal
    q, v, p = o.integrate_nominal(spec, t, wm, am, x0.q[None], x0.v[None], x0.p[None],
                                  bg=x0.bg[None], ba=x0.ba[None])
    np.testing.assert_allclose(o.rotmat(q[0]), o.rotmat(est.q), atol=1e-9)
    np.testing.assert_allclose(v[0], est.v, atol=1e-8)
    np.testing.assert_allclose(p[0] - x0.p, est.p - x0.p, atol=1e-8)

    rng = np.random.default_rng({"stationary_local": 1, "moving_local": 2, "moving_ecef": 3}[name])
    xhat0 = (x0.q, x0.bg, x0.v, x0.ba, x0.p)
    truth0, _ = o.sample_initial(xhat0, P0, N_RUNS, rng)
    truth = o.simulate_truth(spec, t, wm, am, truth0, SIGMAS, rng, substeps=5)
    e = o.boxminus(truth, (est.q, est.bg, est.v, est.ba, est.p))
    P = res.P
    nees = np.einsum("ri,ri->r", e, np.linalg.solve(P, e.T).T)
    lo, hi = chi2.ppf([0.005, 0.995], 15 * N_RUNS) / N_RUNS
    blocks = {}
    for b, s in {"theta": o.THETA, "bg": o.BG, "v": o.V, "ba": o.BA, "p": o.P}.items():
        eb = e[:, s]
        blocks[b] = float(np.mean(np.einsum("ri,ri->r", eb, np.linalg.solve(P[s, s], eb.T).T)))
    msg = f"{name}: mean NEES {nees.mean():.3f}, 99 % band [{lo:.3f}, {hi:.3f}]; 3-dof blocks {blocks}"
    print(msg)
    assert lo < nees.mean() < hi, msg
    if name == "moving_local":
        # power of the test: a covariance from densities inflated by 1.3 must be rejected
        P_bad = Propagator(frame, ImuNoise(*SIGMAS, inflation=1.3), sample_model="linear").propagate(
            x0, P0, t, wm, am).P
        nees_bad = np.einsum("ri,ri->r", e, np.linalg.solve(P_bad, e.T).T).mean()
        assert not lo < nees_bad < hi, f"inflated-noise P not rejected: NEES {nees_bad:.3f}"
