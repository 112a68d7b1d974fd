"""Time :func:`eskf.viz.rerun_logger.log_trajectory` on a synthetic 1-hour 200 Hz run.

Usage: ``python scripts/bench_rerun.py [--samples N] [--full-P] [--truth | --truth-shifted]
[--all] [--repeat R] [--dir DIR]``.

Each configuration writes an ``.rrd`` file (in a temporary directory, removed after each run so
that page-cache growth does not slow later runs) ``--repeat`` times; with several configurations
(``--all``) the runs are interleaved, so that load changes on a shared machine hit all of them
alike. One line per configuration, for example::

    log_trajectory 720000 samples (1.00 h at 200 Hz) P=(N,15) truth=no: median 0.412 s
    (min 0.380, max 0.470, 5 runs), .rrd 223.2 MiB

The default configuration (``P=(N,15)``, no truth) is what ``eskf propagate --rrd`` logs.
The median is the figure to quote; the wall time includes rerun's own encoding of the file
(``close`` waits for it).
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
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dir", default=None, help="directory for the temporary .rrd files")
    args = ap.parse_args()

    t0 = time.perf_counter()
    import eskf.viz.rerun_logger as rl

    rl._rr()
    t_import = time.perf_counter() - t0
    if args.all:
        configs = [(fp, tr) for fp in (False, True) for tr in ("no", "same", "shifted")]
    else:
        mode = "shifted" if args.truth_shifted else "same" if args.truth else "no"
        configs = [(args.full_P, mode)]
    datasets = {fp: synthetic(args.samples, fp, np.random.default_rng(0)) for fp, _ in configs}
    times: dict[tuple, list[float]] = {c: [] for c in configs}
    sizes: dict[tuple, int] = {}
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        path = os.path.join(tmp, "bench.rrd")
        for _ in range(args.repeat):
            for fp, mode in configs:
                data = datasets[fp]
                truth = make_truth(data, mode)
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
                times[(fp, mode)].append(time.perf_counter() - t0)
                sizes[(fp, mode)] = os.path.getsize(path)
                os.remove(path)
    hours = args.samples / 200 / 3600
    for fp, mode in configs:
        ts = times[(fp, mode)]
        print(
            f"log_trajectory {args.samples} samples ({hours:.2f} h at 200 Hz) "
            f"P={'(N,15,15)' if fp else '(N,15)'} truth={mode}: "
            f"median {statistics.median(ts):.3f} s (min {min(ts):.3f}, max {max(ts):.3f}, "
            f"{len(ts)} runs), .rrd {sizes[(fp, mode)] / 2**20:.1f} MiB"
        )
    print(f"(rerun import {t_import:.2f} s, not included)")


if __name__ == "__main__":
    main()
