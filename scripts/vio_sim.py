#!/usr/bin/env python3
r"""Simulated VIO loop with :class:`eskf.filter.Filter`: consistency and accuracy against the truth.

What it simulates
-----------------
* Motion: :class:`eskf.simulate.FigureEightTrajectory` (defaults), local frame, gravity (0, 0, −9.81).
* IMU: 200 Hz point samples (:func:`eskf.simulate.simulate_imu`) with white noise and bias random
  walks (EuRoC / ADIS16448 densities: σ_g 1.6968e-4 rad/s/√Hz, σ_bg 1.9393e-5 rad/s²/√Hz,
  σ_a 2.0e-3 m/s²/√Hz, σ_ba 3.0e-3 m/s³/√Hz) and random initial biases. The driver hands them to
  :meth:`Filter.feed_imu` in bursts of 1–8 samples.
* Camera: 20 Hz frames taken at IMU-clock times ``t_imu = k/20 + 2.1 ms`` (between IMU samples),
  stamped on the camera clock ``t_cam = t_imu − t_d`` (``t_imu = t_cam + t_d``, ``--time-offset``,
  default 3 ms, known to the filter). A frame is processed as soon as the IMU buffer covers it
  (:meth:`Filter.can_clone_at`): :meth:`Filter.propagate_and_clone`, then two updates:

  1. the relative pose between the previous and the new clone (visual odometry):
     ``z = (exp_q(n_θ) ⊗ q_B ⊗ q_A⁻¹, C_A (p_B − p_A) + n_p)``, σ_θ = 2 mrad, σ_p = 1 cm
     (:class:`eskf.hooks.RelativePoseUpdate`);
  2. a noisy absolute position of the new clone, σ = 5 cm (:class:`eskf.hooks.PoseUpdate`), every
     ``--abs-every`` frames (default every frame).

  All measurement noises are independent draws. The window keeps 10 clones (oldest marginalised).
* Initial estimate: the truth ⊞ (−δx₀), ``δx₀ ~ N(0, P₀)``, σ₀ = [5 mrad, 1 mrad/s, 5 cm/s,
  2e-2 m/s², 2 cm] per axis (θ, b_g, v, b_a, p).

What it reports
---------------
Per run and over all runs, at every frame after its updates: position RMSE [m], attitude RMSE [deg]
(δθ with ``q = exp_q(δθ) ⊗ q̂``), NEES of the 15-dimensional IMU error ``x ⊟ x̂`` and of the pose
(δθ, p̃; 6), the average NIS of each update kind with its χ² band. With R runs, the 99 % band of
the run-averaged NEES of d dimensions is ``[χ²₀.₀₀₅(R d), χ²₀.₉₉₅(R d)] / R``; the average over all
frames is checked against it, and the fraction of frames inside it is reported. The innovations of
a consistent filter are white, so the average NIS over N updates is checked against the tighter
``[χ²₀.₀₀₅(N m), χ²₀.₉₉₅(N m)] / N``.

Usage::

    python scripts/vio_sim.py --duration 60 --runs 10 --seed 0
    python scripts/vio_sim.py --duration 20 --rrd out/vio.rrd     # log run 0 to rerun
    python scripts/vio_sim.py --json                              # machine-readable summary

The reference propagator costs ~0.4 ms per IMU sample, so one 60 s run takes a few seconds.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from eskf import (
    FigureEightTrajectory,
    ImuNoise,
    LocalFrame,
    NominalState,
    Propagator,
    simulate_imu,
)
from eskf.filter import Filter
from eskf.hooks import PoseUpdate, RelativePoseUpdate, perturb_pose, relative_pose

log = logging.getLogger("vio_sim")

NOISE = ImuNoise(
    gyroscope_noise_density=1.6968e-4,
    gyroscope_random_walk=1.9393e-5,
    accelerometer_noise_density=2.0e-3,
    accelerometer_random_walk=3.0e-3,
)
SIGMA0 = np.array([5e-3] * 3 + [1e-3] * 3 + [5e-2] * 3 + [2e-2] * 3 + [2e-2] * 3)


@dataclass
class VioConfig:
    """Parameters of one simulated run (units: s, Hz, rad, m)."""

    duration: float = 60.0
    imu_rate: float = 200.0
    cam_rate: float = 20.0
    cam_phase: float = 2.1e-3
    time_offset: float = 3e-3
    window: int = 10
    sigma_rel_theta: float = 2e-3
    sigma_rel_p: float = 1e-2
    sigma_abs_p: float = 5e-2
    abs_every: int = 1
    burst_max: int = 8
    integrator: str = "rk4"
    discretization: str = "van_loan"
    phi: str = "expm"
    backend: str = "auto"


@dataclass
class RunResult:
    """Metrics of one run (arrays per frame)."""

    seed: int
    t: np.ndarray
    pos_err: np.ndarray  # (F, 3) m, truth − estimate
    att_err: np.ndarray  # (F, 3) rad, δθ
    nees: np.ndarray  # (F,) 15-dof
    nees_pose: np.ndarray  # (F,) 6-dof
    nis: dict = field(default_factory=dict)  # kind -> (N,) values
    dof: dict = field(default_factory=dict)  # kind -> m
    counters: dict = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def pos_rmse(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.pos_err**2, axis=1))))

    @property
    def att_rmse_deg(self) -> float:
        return float(np.degrees(np.sqrt(np.mean(np.sum(self.att_err**2, axis=1)))))


def run_vio(seed: int = 0, config: VioConfig | None = None, rerun_logger=None) -> RunResult:
    """One simulated VIO run; see the module docstring."""
    cfg = config or VioConfig()
    t_wall = time.perf_counter()
    rng = np.random.default_rng(seed)
    frame = LocalFrame()
    traj = FigureEightTrajectory()
    bg0 = rng.normal(0.0, 2e-3, 3)
    ba0 = rng.normal(0.0, 5e-2, 3)
    rec = simulate_imu(traj, frame, cfg.imu_rate, cfg.duration, noise=NOISE, rng=rng, bg0=bg0, ba0=ba0)
    truth0 = rec.truth.state(0)
    x0 = truth0.boxplus(-rng.normal(0.0, SIGMA0))
    prop = Propagator(
        frame, NOISE, integrator=cfg.integrator, discretization=cfg.discretization, phi=cfg.phi, backend=cfg.backend
    )
    filt = Filter(prop, x0, np.diag(SIGMA0**2), max_clones=cfg.window, time_offset=cfg.time_offset)

    # Camera frames on the IMU clock, their camera stamps, and the true poses there.
    t_last = rec.t[-1] - 3.0 / cfg.imu_rate
    k_max = int(np.floor((t_last - cfg.cam_phase) * cfg.cam_rate))
    t_frames = np.arange(1, k_max + 1) / cfg.cam_rate + cfg.cam_phase
    kin = traj.kinematics(t_frames)
    bg_true = np.stack([np.interp(t_frames, rec.t, rec.truth.bg[:, i]) for i in range(3)], axis=1)
    ba_true = np.stack([np.interp(t_frames, rec.t, rec.truth.ba[:, i]) for i in range(3)], axis=1)
    R_rel = np.diag([cfg.sigma_rel_theta**2] * 3 + [cfg.sigma_rel_p**2] * 3)

    n_f = t_frames.shape[0]
    out_t, pos_err, att_err, nees, nees_pose = [], [], [], [], []
    nis: dict[str, list] = {"relative_pose": [], "position": []}
    dof = {"relative_pose": 6, "position": 3}
    next_frame = 0
    i = 0
    n = rec.t.shape[0]
    while i < n and next_frame < n_f:
        burst = int(rng.integers(1, cfg.burst_max + 1))
        filt.feed_imu(rec.t[i : i + burst], rec.omega_m[i : i + burst], rec.accel_m[i : i + burst])
        i += burst
        while next_frame < n_f and filt.can_clone_at(t_frames[next_frame] - cfg.time_offset):
            f = next_frame
            next_frame += 1
            filt.propagate_and_clone(t_frames[f] - cfg.time_offset)
            if f > 0 and filt.n_clones >= 2 and filt.window[-2] == t_frames[f - 1]:
                q_rel, p_rel = relative_pose(kin.q_IG[f - 1], kin.p[f - 1], kin.q_IG[f], kin.p[f])
                q_meas, p_meas = perturb_pose(q_rel, p_rel, R_rel, rng)
                res = filt.update(RelativePoseUpdate(q_meas, p_meas, R=R_rel, a=-2, b=-1))
                nis["relative_pose"].append(res.nis)
            if f % cfg.abs_every == 0:
                p_meas = kin.p[f] + rng.normal(0.0, cfg.sigma_abs_p, 3)
                res = filt.update(PoseUpdate(p_G=p_meas, sigma_p=cfg.sigma_abs_p, clone=-1))
                nis["position"].append(res.nis)
            truth = NominalState(q=kin.q_IG[f], bg=bg_true[f], v=kin.v[f], ba=ba_true[f], p=kin.p[f], t=t_frames[f])
            est = filt.state
            e = truth.boxminus(est)
            P_ii = filt.P[:15, :15]
            out_t.append(est.t)
            pos_err.append(e[12:15])
            att_err.append(e[0:3])
            nees.append(float(e @ np.linalg.solve(P_ii, e)))
            idx = np.r_[0:3, 12:15]
            nees_pose.append(float(e[idx] @ np.linalg.solve(P_ii[np.ix_(idx, idx)], e[idx])))
            if rerun_logger is not None:
                t_ns = int(round(est.t * 1e9))
                rerun_logger.log_state(t_ns, est.q, est.p, est.v, est.bg, est.ba, P=filt.P)
                rerun_logger.log_truth(t_ns, truth.q, truth.p, truth.v)
    return RunResult(
        seed=seed,
        t=np.array(out_t),
        pos_err=np.array(pos_err),
        att_err=np.array(att_err),
        nees=np.array(nees),
        nees_pose=np.array(nees_pose),
        nis={k: np.array(v) for k, v in nis.items()},
        dof=dof,
        counters=asdict(filt.counters),
        seconds=time.perf_counter() - t_wall,
    )


def chi2_band(dof_total: int, n: int, p: float = 0.99) -> tuple[float, float]:
    """Two-sided ``p`` band of the mean of ``n`` χ² variables with ``dof_total`` degrees in total."""
    from scipy.stats import chi2

    a = (1.0 - p) / 2.0
    return float(chi2.ppf(a, dof_total) / n), float(chi2.ppf(1.0 - a, dof_total) / n)


def summarize(runs: list[RunResult]) -> dict:
    """Aggregate metrics over runs (see the module docstring for the bands)."""
    R = len(runs)
    F = min(r.nees.shape[0] for r in runs)
    nees = np.stack([r.nees[:F] for r in runs])
    nees_pose = np.stack([r.nees_pose[:F] for r in runs])
    out: dict = {
        "runs": R,
        "seeds": [r.seed for r in runs],
        "frames_per_run": F,
        "pos_rmse_m": float(np.sqrt(np.mean([np.mean(np.sum(r.pos_err**2, axis=1)) for r in runs]))),
        "att_rmse_deg": float(np.degrees(np.sqrt(np.mean([np.mean(np.sum(r.att_err**2, axis=1)) for r in runs])))),
        "pos_err_max_m": float(max(np.max(np.linalg.norm(r.pos_err, axis=1)) for r in runs)),
        "att_err_max_deg": float(np.degrees(max(np.max(np.linalg.norm(r.att_err, axis=1)) for r in runs))),
        "per_run": [
            {"seed": r.seed, "pos_rmse_m": r.pos_rmse, "att_rmse_deg": r.att_rmse_deg,
             "anees": float(r.nees.mean()), "anees_pose": float(r.nees_pose.mean()), "seconds": r.seconds}
            for r in runs
        ],
    }
    for key, arr, d in (("nees", nees, 15), ("nees_pose", nees_pose, 6)):
        lo, hi = chi2_band(R * d, R)
        per_t = arr.mean(axis=0)
        out[key] = {
            "dof": d,
            "average": float(arr.mean()),
            "band99": [lo, hi],
            "inside": bool(lo <= arr.mean() <= hi),
            "fraction_of_frames_inside": float(np.mean((per_t >= lo) & (per_t <= hi))),
        }
    out["nis"] = {}
    for kind in runs[0].nis:
        vals = np.concatenate([r.nis[kind] for r in runs])
        m = runs[0].dof[kind]
        lo, hi = chi2_band(vals.size * m, vals.size)
        out["nis"][kind] = {"dof": m, "count": int(vals.size), "average": float(vals.mean()),
                            "band99": [lo, hi], "inside": bool(lo <= vals.mean() <= hi)}
    out["seconds"] = float(sum(r.seconds for r in runs))
    return out


def _open_rerun(path):
    try:
        from eskf.viz.rerun_logger import RerunLogger
    except ImportError as exc:  # rerun or the adapter missing: skip cleanly
        log.warning("rerun logging skipped: %s", exc)
        return None
    return RerunLogger(recording_id="vio_sim", path=path, with_truth=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Simulated VIO loop (figure-eight, 200 Hz IMU, 20 Hz relative-pose + position "
        "frames, window of 10 clones) with eskf.filter.Filter; prints RMSE, NEES and NIS.",
    )
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first run; run i uses seed + i (default 0)")
    ap.add_argument("--runs", type=int, default=5, help="Monte-Carlo runs (default 5)")
    ap.add_argument("--rrd", default=None, help="write run 0 to this rerun .rrd file (needs eskf.viz.rerun_logger)")
    ap.add_argument("--time-offset", type=float, default=VioConfig.time_offset, help="t_d [s], t_imu = t_cam + t_d")
    ap.add_argument("--abs-every", type=int, default=VioConfig.abs_every, help="absolute position every N frames")
    ap.add_argument("--backend", default="auto", choices=("auto", "numba", "reference"), help="propagator backend")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    cfg = VioConfig(duration=args.duration, time_offset=args.time_offset, abs_every=args.abs_every, backend=args.backend)
    runs = []
    for r in range(args.runs):
        rl = _open_rerun(args.rrd) if (args.rrd and r == 0) else None
        try:
            runs.append(run_vio(args.seed + r, cfg, rerun_logger=rl))
        finally:
            if rl is not None:
                rl.close()
        if not args.json:
            x = runs[-1]
            print(f"run {r} (seed {x.seed}): pos RMSE {x.pos_rmse:.4f} m, att RMSE {x.att_rmse_deg:.4f} deg, "
                  f"ANEES {x.nees.mean():.2f} (15), {x.nees_pose.mean():.2f} (pose 6), {x.seconds:.1f} s")
    s = summarize(runs)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"\n{s['runs']} runs x {s['frames_per_run']} frames, {args.duration:g} s each, seeds {s['seeds']}")
    print(f"position RMSE {s['pos_rmse_m']:.4f} m (max {s['pos_err_max_m']:.4f} m), "
          f"attitude RMSE {s['att_rmse_deg']:.4f} deg (max {s['att_err_max_deg']:.4f} deg)")
    for key in ("nees", "nees_pose"):
        v = s[key]
        print(f"{key:9s} average {v['average']:.3f} (dof {v['dof']}), 99% band of the {s['runs']}-run mean "
              f"[{v['band99'][0]:.2f}, {v['band99'][1]:.2f}] {'inside' if v['inside'] else 'OUTSIDE'}; "
              f"{100 * v['fraction_of_frames_inside']:.1f}% of frames inside")
    for kind, v in s["nis"].items():
        print(f"NIS {kind:13s} average {v['average']:.3f} (dof {v['dof']}, n={v['count']}), "
              f"99% band [{v['band99'][0]:.3f}, {v['band99'][1]:.3f}] {'inside' if v['inside'] else 'OUTSIDE'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
