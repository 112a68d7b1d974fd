"""Cost of the VIO-state options of :class:`eskf.Filter` (issue 16) per camera cycle.

Usage::

    python scripts/bench_vio_state.py [--repeat N] [--calls N]

One camera cycle = 10 single-sample ``feed_imu`` calls + ``propagate_and_clone`` (window of 10
clones, the oldest marginalised) + one update touching the newest clone's position, on the
simulated 200 Hz figure-eight, for:

* ``default``: 15 + 6K (no variables, ``linearization="standard"``);
* ``variables``: + ``TimeOffset`` (online: correlated clones) + ``Extrinsics`` + 20 ``Landmark`` s;
* ``fej`` / ``oc``: the default state with ``linearization="fej"`` / ``"oc"``;
* ``intrinsics``: + ``ImuIntrinsicsVar`` (numpy per-interval propagation, reported per IMU sample).

Configurations alternate inside every repeat; medians over the repeats and the ratio to
``default`` (per repeat, then the median) are printed.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from eskf import Filter, LocalFrame, Propagator
from eskf.noise import ImuNoise
from eskf.simulate import FigureEightTrajectory, simulate_imu
from eskf.update import Measurement
from eskf.variables import Extrinsics, ImuIntrinsicsVar, Landmark, TimeOffset

NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
P0 = np.diag(np.array([5e-3] * 3 + [1e-3] * 3 + [5e-2] * 3 + [2e-2] * 3 + [2e-2] * 3) ** 2)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--calls", type=int, default=60)
    args = ap.parse_args(argv)
    frame = LocalFrame()
    rec = simulate_imu(FigureEightTrajectory(), frame, duration=2.0 + args.calls * 0.05)
    prop = Propagator(frame, NOISE)
    s0 = 40
    t_cams = [float(rec.t[s0 + 10 * (i + 1)] + 0.0025) for i in range(args.calls)]
    feeds = [[(float(rec.t[j]), rec.omega_m[j].copy(), rec.accel_m[j].copy())
              for j in range(s0 + 10 * i + 3, s0 + 10 * i + 13)] for i in range(args.calls)]
    meas = Measurement(np.array([1e-3, -1e-3, 5e-4]), {"clone-1.p": np.eye(3)}, np.eye(3) * 1e-2)

    def fresh(kind):
        f = Filter(prop, rec.truth.state(s0), P0, max_clones=10,
                   linearization=kind if kind in ("fej", "oc") else "standard")
        pre = slice(0, s0 + 3)
        f.feed_imu(rec.t[pre], rec.omega_m[pre], rec.accel_m[pre])
        if kind == "variables":
            f.add_variable("td", TimeOffset(0.0), [[1e-6]])
            f.add_variable("cam0", Extrinsics([0, 0, 0, 1], [0.05, 0, 0]), np.eye(6) * 1e-4)
            for i in range(20):
                f.add_variable(f"lm{i}", Landmark([i, 1.0, 2.0]), np.eye(3))
        if kind == "intrinsics":
            f.add_variable("imu", ImuIntrinsicsVar(), np.eye(24) * 1e-6)
        return f

    def run(kind):
        f = fresh(kind)
        t0 = time.perf_counter()
        for tc, samples in zip(t_cams, feeds, strict=True):
            for t, w, a in samples:
                f.feed_imu(t, w, a)
            f.propagate_and_clone(tc)
            f.update(meas)
        return (time.perf_counter() - t0) / args.calls * 1e6

    kinds = ["default", "variables", "fej", "oc", "intrinsics"]
    T = {k: [] for k in kinds}
    for k in kinds:
        run(k)  # warm-up (numba cache load, imports)
    for _ in range(args.repeat):
        for k in kinds:
            T[k].append(run(k))
    print(f"camera cycle (10 x feed_imu + propagate_and_clone + update), window 10, medians of {args.repeat} "
          f"repeats x {args.calls} cycles [µs]; ratio to default (paired median)")
    for k in kinds:
        med = statistics.median(T[k])
        ratio = statistics.median([a / b for a, b in zip(T[k], T["default"], strict=True)])
        extra = f"  ({med / 10:.0f} µs per IMU sample)" if k == "intrinsics" else ""
        print(f"  {k:12s} {med:10.1f} [{min(T[k]):.1f} .. {max(T[k]):.1f}]  x{ratio:.2f}{extra}")


if __name__ == "__main__":
    main()
