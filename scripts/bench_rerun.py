"""Time :func:`eskf.viz.rerun_logger.log_trajectory` on a synthetic 1-hour 200 Hz run.

Usage: ``python scripts/bench_rerun.py [--samples N] [--full-P] [--truth | --truth-shifted]
[--repeat R]``.
Prints the median wall time of writing the ``.rrd`` file (in a temporary directory) and its size.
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
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    t0 = time.perf_counter()
    import eskf.viz.rerun_logger as rl

    rl._rr()
    t_import = time.perf_counter() - t0
    data = synthetic(args.samples, args.full_P, np.random.default_rng(0))
    truth = None
    if args.truth or args.truth_shifted:
        shift = 2_500_000 if args.truth_shifted else 0
        truth = {"t_ns": data["t_ns"] + shift, "q_IG": data["q_IG"], "p_G": data["p_G"] + 0.01}
    times, size = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            path = os.path.join(tmp, f"bench{r}.rrd")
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
            )
            times.append(time.perf_counter() - t0)
            size = os.path.getsize(path)
    print(
        f"samples={args.samples} P={'(N,15,15)' if args.full_P else '(N,15)'} "
        f"truth={'shifted' if args.truth_shifted else args.truth}: median {statistics.median(times):.3f} s "
        f"(runs {', '.join(f'{x:.3f}' for x in times)}), file {size / 2**20:.1f} MiB, "
        f"rerun import {t_import:.2f} s"
    )


if __name__ == "__main__":
    main()
