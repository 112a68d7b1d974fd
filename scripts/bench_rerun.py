"""Time :func:`eskf.viz.rerun_logger.log_trajectory` on a synthetic 1-hour 200 Hz run.

Usage: ``python scripts/bench_rerun.py [--samples N] [--full-P] [--truth | --truth-shifted]
[--all] [--pose-rate-hz HZ|full ...] [--repeat R] [--dir DIR]`` or
``python scripts/bench_rerun.py --propagated [--repeat R] [--dir DIR]``.

``--propagated`` is the comparison the logger is held to: a simulated 1-hour 200 Hz figure-eight
(``simulate_imu``), propagated with ``Propagator.propagate(..., return_history="diag")`` (the
defaults: compiled kernel), then exactly that history logged with ``log_trajectory``; the two
alternate ``--repeat`` times and the line gives both medians, the ratio of the medians and the
paired ratio (median over repeats of log / propagate of the same repeat).

Each configuration writes an ``.rrd`` file (in a temporary directory, removed after each run so
that page-cache growth does not slow later runs) ``--repeat`` times; with several configurations
(``--all``, several ``--pose-rate-hz`` values) the runs are interleaved, so that load changes on
a shared machine hit all of them alike. One line per configuration, for example::

    log_trajectory 720000 samples (1.00 h at 200 Hz) P=(N,15) truth=no poses=30 Hz: median
    0.390 s (min 0.350, max 0.470, 5 runs), .rrd 200.2 MiB; CPU python 0.19 s, rerun threads
    0.35 s

The default configuration (``P=(N,15)``, no truth, default pose rate) is what
``eskf propagate --rrd`` logs; ``--pose-rate-hz full 30`` compares every pose (the logger
before pose decimation) with the default. The median is the figure to quote; the wall time
includes rerun's own encoding of the file (``close`` waits for it). The CPU split (medians):
the calling thread (numpy work and rerun's conversion in ``send_columns``) and all other
threads (rerun's file writer: arrow IPC, LZ4, write); with a free second core the wall time is
about the larger of the two, on a loaded machine about their sum.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np


def synthetic(n: int, full_p: bool, rng: np.random.Generator) -> dict:
    """A circle-like trajectory with a growing covariance; arrays of the log_trajectory API."""
    t_ns = 1_403_636_579_763_555_584 + np.arange(n, dtype=np.int64) * 5_000_000
    s = np.arange(n) * 0.005
    w = 2 * np.pi / 60.0
    p = np.stack([10 * np.cos(w * s), 10 * np.sin(w * s), 0.1 * s / 60.0], axis=1)
    v = np.stack([-10 * w * np.sin(w * s), 10 * w * np.cos(w * s), np.full(n, 0.1 / 60)], axis=1)
    yaw = w * s + np.pi / 2
    q = np.stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    bg = 1e-3 * rng.standard_normal((n, 3))
    ba = 1e-2 * rng.standard_normal((n, 3))
    diag = (1e-4 + 1e-6 * s)[:, None] * np.ones((1, 15))
    out = {"t_ns": t_ns, "q_IG": q, "p_G": p, "v_G": v, "bg": bg, "ba": ba}
    if full_p:
        P = np.zeros((n, 15, 15))
        P[:, np.arange(15), np.arange(15)] = diag
        P[:, 12, 13] = P[:, 13, 12] = 0.5 * diag[:, 12]
        out["P"] = P
    else:
        out["P"] = diag
    return out


def make_truth(data: dict, mode: str) -> dict | None:
    """None, the estimate stamps (``"same"``) or half a sample later (``"shifted"``)."""
    if mode == "no":
        return None
    shift = 2_500_000 if mode == "shifted" else 0
    return {"t_ns": data["t_ns"] + shift, "q_IG": data["q_IG"], "p_G": data["p_G"] + 0.01}


def propagated(repeat: int, tmpdir: str | None) -> None:
    """Propagate a simulated hour, log its history; alternate, print medians and ratios."""
    from eskf import FigureEightTrajectory, ImuNoise, LocalFrame, Propagator, simulate_imu

    t0 = time.perf_counter()
    import eskf.viz.rerun_logger as rl

    rl._rr()
    t_import = time.perf_counter() - t0
    traj = FigureEightTrajectory()
    rec = simulate_imu(traj, LocalFrame(), 200.0, 3600.0)
    prop = Propagator(LocalFrame(), ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3))  # EuRoC
    s0 = traj.state_at(0.0)
    P0 = np.diag(np.r_[np.full(3, 1e-6), np.full(3, 1e-8), np.full(3, 1e-4), np.full(3, 1e-6),
                       np.full(3, 1e-6)])  # fmt: skip
    prop.propagate(s0, P0, rec.t[:20], rec.omega_m[:20], rec.accel_m[:20])  # compile / load
    t_prop, t_log, cpu_py, cpu_rr = [], [], [], []
    with tempfile.TemporaryDirectory(dir=tmpdir) as tmp:
        path = os.path.join(tmp, "bench.rrd")
        for _ in range(repeat):
            t1 = time.perf_counter()
            h = prop.propagate(s0, P0, rec.t, rec.omega_m, rec.accel_m, return_history="diag").history
            t_prop.append(time.perf_counter() - t1)
            t_ns = 1_403_636_579_763_555_584 + np.round(h.t * 1e9).astype(np.int64)
            c_proc, c_thread = time.process_time(), time.thread_time()
            t1 = time.perf_counter()
            rl.log_trajectory(path, t_ns, h.q, h.p, h.v, h.bg, h.ba, P_diag=h.P_diag)
            t_log.append(time.perf_counter() - t1)
            cpu_py.append(time.thread_time() - c_thread)
            cpu_rr.append(time.process_time() - c_proc - cpu_py[-1])
            size = os.path.getsize(path)
            os.remove(path)
            del h
    med = statistics.median
    paired = med([lg / pr for lg, pr in zip(t_log, t_prop, strict=True)])
    print(
        f"1 h at 200 Hz ({len(rec.t)} samples), {repeat} alternating runs: propagate "
        f"(return_history='diag') median {med(t_prop):.3f} s (min {min(t_prop):.3f}); "
        f"log_trajectory of that history median {med(t_log):.3f} s (min {min(t_log):.3f}), "
        f".rrd {size / 2**20:.1f} MiB; log / propagate {med(t_log) / med(t_prop):.2f} "
        f"(paired {paired:.2f}); logging CPU python {med(cpu_py):.2f} s, "
        f"rerun threads {med(cpu_rr):.2f} s"
    )
    print(f"(rerun import {t_import:.2f} s, not included)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=720_000)
    ap.add_argument("--full-P", action="store_true", help="pass (N,15,15) instead of (N,15)")
    ap.add_argument("--truth", action="store_true", help="also log a ground truth and errors")
    ap.add_argument(
        "--truth-shifted",
        action="store_true",
        help="the truth half a sample off the estimate stamps (interpolated: slerp and lerp)",
    )
    ap.add_argument(
        "--all",
        action="store_true",
        help="every configuration: P (N,15) and (N,15,15), each without / with / shifted truth",
    )
    ap.add_argument(
        "--pose-rate-hz",
        nargs="+",
        default=None,
        metavar="HZ",
        help="pose rate(s) of IMU time beyond the first full_rate_poses samples; 'full' = every "
        "pose (default: the logger's default)",
    )
    ap.add_argument(
        "--propagated",
        action="store_true",
        help="propagate a simulated hour and log that history, alternating (log / propagate)",
    )
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dir", default=None, help="directory for the temporary .rrd files")
    args = ap.parse_args()
    if args.propagated:
        propagated(args.repeat, args.dir)
        return

    t0 = time.perf_counter()
    import eskf.viz.rerun_logger as rl

    rl._rr()
    t_import = time.perf_counter() - t0
    rates = [
        None if r == "full" else float(r)
        for r in (args.pose_rate_hz or [str(rl.DEFAULT_POSE_RATE_HZ)])
    ]
    if args.all:
        cases = [(fp, tr) for fp in (False, True) for tr in ("no", "same", "shifted")]
    else:
        mode = "shifted" if args.truth_shifted else "same" if args.truth else "no"
        cases = [(args.full_P, mode)]
    configs = [(fp, tr, rate) for fp, tr in cases for rate in rates]
    datasets = {fp: synthetic(args.samples, fp, np.random.default_rng(0)) for fp, _ in cases}
    times: dict[tuple, list[float]] = {c: [] for c in configs}
    cpu_py: dict[tuple, list[float]] = {c: [] for c in configs}
    cpu_rr: dict[tuple, list[float]] = {c: [] for c in configs}
    sizes: dict[tuple, int] = {}
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        path = os.path.join(tmp, "bench.rrd")
        for _ in range(args.repeat):
            for fp, mode, rate in configs:
                data = datasets[fp]
                truth = make_truth(data, mode)
                c_proc, c_thread = time.process_time(), time.thread_time()
                t0 = time.perf_counter()
                rl.log_trajectory(
                    path,
                    data["t_ns"],
                    data["q_IG"],
                    data["p_G"],
                    data["v_G"],
                    data["bg"],
                    data["ba"],
                    data["P"],
                    truth=truth,
                    pose_rate_hz=rate,
                )
                key = (fp, mode, rate)
                times[key].append(time.perf_counter() - t0)
                py = time.thread_time() - c_thread
                cpu_py[key].append(py)
                cpu_rr[key].append(time.process_time() - c_proc - py)  # rerun's threads
                sizes[key] = os.path.getsize(path)
                os.remove(path)
    hours = args.samples / 200 / 3600
    for key in configs:
        fp, mode, rate = key
        ts = times[key]
        print(
            f"log_trajectory {args.samples} samples ({hours:.2f} h at 200 Hz) "
            f"P={'(N,15,15)' if fp else '(N,15)'} truth={mode} "
            f"poses={'all' if rate is None else f'{rate:g} Hz'}: "
            f"median {statistics.median(ts):.3f} s (min {min(ts):.3f}, max {max(ts):.3f}, "
            f"{len(ts)} runs), .rrd {sizes[key] / 2**20:.1f} MiB; "
            f"CPU python {statistics.median(cpu_py[key]):.2f} s, "
            f"rerun threads {statistics.median(cpu_rr[key]):.2f} s"
        )
    print(f"(rerun import {t_import:.2f} s, not included)")


if __name__ == "__main__":
    main()
