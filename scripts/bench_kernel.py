"""Micro-benchmark of the compiled propagation kernel alone (eskf._kernels.propagation), against GTSAM's loop.

Usage::

    python scripts/bench_kernel.py [--seconds 60] [--repeat 15] [--generic]

Nodes and inputs are prepared once (``Propagator.nodes`` on the simulated 200 Hz figure-eight, the
default configuration: local frame, rk4, van_loan, expm, cubic), then ``run_kernel`` is timed on
them: median over ``--repeat`` calls, reported in ns per sample. In the same run, interleaved:
the generic kernel (``_run_generic``, the pre-specialisation path, with ``--generic``) and GTSAM's
``PreintegratedCombinedMeasurements.integrateMeasurement`` per-sample loop (if gtsam is installed),
so the ratios are from one machine state. The machine is shared: read medians and ratios.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmark import NOISE, gtsam, gtsam_params  # noqa: E402  (the same noise and GTSAM setup)

from eskf import FigureEightTrajectory, LocalFrame, Propagator, simulate_imu  # noqa: E402
from eskf.propagator import prepare_samples  # noqa: E402


def gtsam_loop(params, t, w, a):
    bias = gtsam.imuBias.ConstantBias()
    pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
    dt = np.diff(t)
    integrate = pim.integrateMeasurement
    for k in range(len(dt)):
        integrate(a[k], w[k], dt[k])
    return pim


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--generic", action="store_true", help="also time the generic kernel")
    args = ap.parse_args(argv)

    frame = LocalFrame()
    traj = FigureEightTrajectory()
    rec = simulate_imu(traj, frame, args.rate, args.seconds)
    prop = Propagator(frame, NOISE)
    fast = prop._fast_params()
    assert fast is not False, "numba kernel unavailable"
    mod, qc, wG, rot, gmode, gvec, gpar, method, hold, phi_order = fast
    s0 = traj.state_at(0.0)
    samples = prepare_samples(rec.t, rec.omega_m, rec.accel_m)
    tau, U0, Um, U1, _ = prop.nodes(s0.t, None, samples)
    P0 = np.diag(np.r_[np.full(3, 1e-6), np.full(3, 1e-8), np.full(3, 1e-4), np.full(3, 1e-6), np.full(3, 1e-6)])
    n = tau.shape[0] - 1
    E2, E3 = np.empty((0, 0)), np.empty((0, 0, 0))

    def run(fn):
        q, v, p = s0.q.copy(), s0.v.copy(), s0.p.copy()
        P = P0.copy()
        t0 = time.perf_counter()
        fn(tau, U0, Um, U1, q, v, p, s0.bg.copy(), s0.ba.copy(), P, qc, wG, rot, gmode, gvec, gpar,
           method, hold, phi_order, 0, E2, E2, E2, E2, E3)
        return time.perf_counter() - t0

    t_c = time.perf_counter()
    run(mod.run_kernel)  # compile or load the cache
    t_load = time.perf_counter() - t_c
    contenders = {"run_kernel": mod.run_kernel}
    if args.generic and hasattr(mod, "_run_generic"):
        run(mod._run_generic)
        contenders["generic kernel"] = mod._run_generic
    params = gtsam_params() if gtsam is not None else None
    T = {k: [] for k in contenders}
    T["GTSAM"] = []
    for _ in range(args.repeat):
        for k, fn in contenders.items():
            T[k].append(run(fn) / n)
        if gtsam is not None:
            t0 = time.perf_counter()
            gtsam_loop(params, rec.t, rec.omega_m, rec.accel_m)
            T["GTSAM"].append((time.perf_counter() - t0) / (len(rec.t) - 1))
    print(f"{n} intervals, {args.repeat} repeats, first call (compile or cache load) {t_load:.2f} s")
    g = statistics.median(T["GTSAM"]) if T["GTSAM"] else None
    print(f"{'contender':<16} {'median ns/sample':>17} {'min':>8} {'samples/s':>11} {'x GTSAM':>8}")
    for k, xs in T.items():
        if not xs:
            continue
        m = statistics.median(xs)
        ratio = f"{g / m:8.2f}" if g else "       -"
        print(f"{k:<16} {m * 1e9:17.0f} {min(xs) * 1e9:8.0f} {1 / m:11,.0f} {ratio}")


if __name__ == "__main__":
    main()
