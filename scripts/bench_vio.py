"""VIO benchmark: one camera interval and one camera cycle with eskf (0 and 30 clones) against GTSAM.

Usage::

    python scripts/bench_vio.py [--repeat N] [--calls N]

Camera cycle (what a VIO driver does per frame, :class:`eskf.Filter`): 10 single-sample
``feed_imu`` calls (one driver callback per IMU sample) and ``propagate_and_clone`` with a window
of 30 clones, the oldest marginalised (one compiled call; its share of the cycle is timed too);
and the parts on their own (``feed_imu`` per sample, ``propagate_to`` with its result object,
the clone alone at the filter time, ``marginalize(0)`` alone, on a second filter with a window
of 31). GTSAM's bare interval (``10 × integrateMeasurement + predict``, NavState prepared outside the
timing) is the reference: it has no clones at all.

The VIO case of ``scripts/benchmark.py`` on its own (same stream, states, P and GTSAM setup, which
are imported from it): the state at a sample of the simulated 200 Hz figure-eight, the camera 10
samples later + 2.5 ms (between samples, so the end is interpolated), the samples around the
interval passed (the cubic's stencil), P with 30 clones (195×195) or none (15×15), updated in place
(``out=P``, what :class:`eskf.Filter` does) or returned as a new array; GTSAM integrates
the same 10 samples (``PreintegratedCombinedMeasurements.integrateMeasurement``) and predicts —
as ``benchmark.py`` (``gtsam_run``: the NavState built from the eskf state and ``np.diff`` of the
stamps inside the call) and "lean" (NavState and intervals prepared outside the timing: GTSAM's own
cost from Python).
Contenders alternate inside every repeat; medians of the per-call times over the repeats and the
ratios from the same run are printed, plus the cold (first call in the process: numba import and
cache load, or compile) time.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmark import (  # noqa: E402
    NOISE,
    gtsam,
    gtsam_lean_inputs,
    gtsam_lean_run,
    gtsam_params,
    gtsam_run,
    simulated,
)

from eskf import LocalFrame, Propagator  # noqa: E402


def cycle_bench(prop, traj, rec, R, calls, params, lean_in_of):
    """Per-cycle times [µs]: the whole camera cycle, its parts, and GTSAM's bare interval."""
    from eskf import ClonePose, Filter

    K = 30
    s0 = 400
    rng = np.random.default_rng(2)
    n = 15 + 6 * K
    A = rng.standard_normal((n, n)) * 1e-3
    P = A @ A.T + np.eye(n) * 1e-6
    state0 = traj.state_at(rec.t[s0])
    clones = [ClonePose.of(traj.state_at(rec.t[s0] - 0.05 * (K - k))) for k in range(K)]
    t_cams = [float(rec.t[s0 + 10 * (i + 1)] + 0.0025) for i in range(calls)]
    feeds = [[(float(rec.t[j]), rec.omega_m[j].copy(), rec.accel_m[j].copy()) for j in range(s0 + 10 * i + 3, s0 + 10 * i + 13)]
             for i in range(calls)]
    pre = slice(s0 - 2, s0 + 3)

    starts = [s0 + 10 * i for i in range(calls)]
    lean_in = lean_in_of(starts) if params is not None else None
    bias = gtsam.imuBias.ConstantBias() if params is not None else None

    def fresh(max_clones):
        f = Filter(prop, state0, P, clones, max_clones=max_clones)
        f.feed_imu(rec.t[pre], rec.omega_m[pre], rec.accel_m[pre])
        return f

    frames = {"eskf": [], "gtsam": []}  # per camera frame, frame-interleaved with GTSAM's interval

    def run_cycle():
        f = fresh(K)
        pc = time.perf_counter
        t_all = t_pac = 0.0
        for i, (tc, samples) in enumerate(zip(t_cams, feeds, strict=True)):
            t0 = pc()
            for t, w, a in samples:
                f.feed_imu(t, w, a)
            t1 = pc()
            f.propagate_and_clone(tc)
            t2 = pc()
            t_all += t2 - t0
            t_pac += t2 - t1
            frames["eskf"].append((t2 - t0) * 1e6)
            if lean_in is not None:  # the same frame's GTSAM interval right after: a pair per frame
                ns, acc, om, dts = lean_in[starts[i]]
                t3 = pc()
                pim = gtsam.PreintegratedCombinedMeasurements(params, bias)  # as gtsam_lean_run, per interval
                for k in range(10):
                    pim.integrateMeasurement(acc[k], om[k], dts[k])
                pim.predict(ns, bias)
                frames["gtsam"].append((pc() - t3) * 1e6)
        return t_all / calls * 1e6, t_pac / calls * 1e6

    def run_parts():
        f = fresh(K + 1)  # room for the 31st clone before marginalize(0) takes it back to 30
        pc = time.perf_counter
        tf = tp = tcl = tm = 0.0
        for tc, samples in zip(t_cams, feeds, strict=True):
            t0 = pc()
            for t, w, a in samples:
                f.feed_imu(t, w, a)
            t1 = pc()
            f.propagate_to(tc)
            t2 = pc()
            f.propagate_and_clone(tc)
            t3 = pc()
            f.marginalize(0)
            t4 = pc()
            tf += t1 - t0
            tp += t2 - t1
            tcl += t3 - t2
            tm += t4 - t3
        return tf / calls / 10 * 1e6, tp / calls * 1e6, tcl / calls * 1e6, tm / calls * 1e6

    run_cycle()
    frames["eskf"].clear()
    frames["gtsam"].clear()
    T = {"cycle": [], "cycle_pac": [], "feed": [], "propagate_to": [], "clone": [], "marginalize": [], "gtsam_lean": []}
    run_cycle()
    run_parts()
    for _ in range(R):
        c, c_pac = run_cycle()
        T["cycle"].append(c)
        T["cycle_pac"].append(c_pac)
        a, b, c, d = run_parts()
        T["feed"].append(a)
        T["propagate_to"].append(b)
        T["clone"].append(c)
        T["marginalize"].append(d)
        if lean_in is not None:
            t0 = time.perf_counter()
            gtsam_lean_run(params, lean_in, starts)
            T["gtsam_lean"].append((time.perf_counter() - t0) / calls * 1e6)
    med = {k: statistics.median(v) for k, v in T.items() if v}
    g = med.get("gtsam_lean")
    paired = {k: statistics.median([a / b for a, b in zip(v, T["gtsam_lean"], strict=True)])
              for k, v in T.items() if v and T["gtsam_lean"]}
    print(f"camera cycle, 30 clones, medians of {R} repeats x {calls} cycles [µs]; this/GTSAM: ratio of the medians "
          "and, paired, the median of the per-repeat ratios")
    labels = {"cycle": "cycle: 10 x feed_imu(1 sample) + propagate_and_clone (oldest marginalised)",
              "cycle_pac": "  of which propagate_and_clone (one compiled call: propagate, clone, marginalise)",
              "feed": "feed_imu, one sample", "propagate_to": "propagate_to (camera interval)",
              "clone": "clone (propagate_and_clone at the filter time)", "marginalize": "marginalize(0)",
              "gtsam_lean": "GTSAM 10 x integrateMeasurement + predict (bare)"}
    for k, v in med.items():
        ratio = "" if g is None else f"  this/GTSAM bare = {v / g:.2f} (paired {paired[k]:.2f})"
        print(f"  {labels[k]:75s} {v:8.1f} [{min(T[k]):.1f} .. {max(T[k]):.1f}]{ratio}")
    if frames["gtsam"]:  # robust on a loaded machine: a preemption spoils one frame, not a repeat's mean
        fe, fg = frames["eskf"], frames["gtsam"]
        fr = statistics.median([a / b for a, b in zip(fe, fg, strict=True)])
        print(f"  frame-interleaved ({len(fe)} frames, each eskf cycle followed by GTSAM's interval of the same "
              f"frame): medians eskf {statistics.median(fe):.1f} µs, GTSAM bare {statistics.median(fg):.1f} µs, "
              f"ratio {statistics.median(fe) / statistics.median(fg):.2f}, per-frame ratio median {fr:.2f}; "
              f"means {statistics.fmean(fe):.1f} and {statistics.fmean(fg):.1f} µs")
        med["frame_ratio"] = fr
    return med


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15, help="interleaved repeats (>= 5)")
    ap.add_argument("--calls", type=int, default=300, help="camera intervals per repeat")
    args = ap.parse_args(argv)
    R = max(args.repeat, 5)
    K = 30
    P0 = np.diag(np.r_[np.full(3, 1e-6), np.full(3, 1e-8), np.full(3, 1e-4), np.full(3, 1e-6), np.full(3, 1e-6)])
    rng = np.random.default_rng(1)
    A = rng.standard_normal((15 + 6 * K, 15 + 6 * K)) * 1e-3
    Pbig = A @ A.T + np.eye(15 + 6 * K) * 1e-6
    Pbig[:15, :15] += P0
    P15 = Pbig[:15, :15].copy()
    traj, rec = simulated(60.0)
    prop = Propagator(LocalFrame(), NOISE)
    starts = [int(s) for s in 400 + 10 * np.arange(args.calls)]
    states = {s: traj.state_at(rec.t[s]) for s in starts}
    params = gtsam_params() if gtsam is not None else None

    def vio_eskf(Pm, inplace=False):
        out = Pm if inplace else None  # in place: as Filter.propagate_to (Pm is a working copy)
        for s in starts:
            sl = slice(s - 1, s + 13)
            prop.propagate(states[s], Pm, rec.t[sl], rec.omega_m[sl], rec.accel_m[sl], t_end=rec.t[s + 10] + 0.0025,
                           out=out)

    def vio_gtsam():
        for s in starts:
            sl = slice(s, s + 11)
            gtsam_run(params, states[s], rec.t[sl], rec.omega_m[sl], rec.accel_m[sl], n=10)

    if gtsam is not None:  # GTSAM without the per-call setup: NavState and dt prepared outside the timing
        lean_in = gtsam_lean_inputs(states, rec, starts)

    def vio_gtsam_lean():
        gtsam_lean_run(params, lean_in, starts)

    t0 = time.perf_counter()
    s = starts[0]
    prop.propagate(states[s], Pbig, rec.t[s - 1:s + 13], rec.omega_m[s - 1:s + 13], rec.accel_m[s - 1:s + 13],
                   t_end=rec.t[s + 10] + 0.0025)
    t_first = time.perf_counter() - t0
    Pw30, Pw0 = Pbig.copy(), P15.copy()
    contenders = {"eskf30_inplace": lambda: vio_eskf(Pw30, True), "eskf30": lambda: vio_eskf(Pbig),
                  "eskf0_inplace": lambda: vio_eskf(Pw0, True), "eskf0": lambda: vio_eskf(P15)}
    if gtsam is not None:
        contenders["gtsam"] = vio_gtsam
        contenders["gtsam_lean"] = vio_gtsam_lean
    else:
        print("GTSAM not installed (pip install gtsam==4.3.0): GTSAM skipped")
    for f in contenders.values():  # warm-up
        f()
    T = {k: [] for k in contenders}
    for _ in range(R):
        for k, f in contenders.items():
            t0 = time.perf_counter()
            f()
            T[k].append((time.perf_counter() - t0) / len(starts) * 1e6)
    med = {k: statistics.median(v) for k, v in T.items()}
    print(f"first propagation in this process (numba import + cache load or compile): {t_first:.2f} s")
    print(f"medians of {R} interleaved repeats x {len(starts)} camera intervals [µs per interval]")
    g = med.get("gtsam")
    labels = {"eskf30_inplace": "eskf, 30 clones, out=P (in place, as Filter)",
              "eskf30": "eskf, 30 clones, new P (195x195)",
              "eskf0_inplace": "eskf, no clones, out=P (in place)", "eskf0": "eskf, no clones, new P (15x15)",
              "gtsam": "GTSAM 10 x integrateMeasurement + predict",
              "gtsam_lean": "GTSAM, NavState/dt prepared outside"}
    gl = med.get("gtsam_lean")
    for k, v in med.items():
        spread = f"[{min(T[k]):.1f} .. {max(T[k]):.1f}]"
        ratio = "" if g is None else f"  GTSAM/this = {g / v:.2f}, GTSAM lean/this = {gl / v:.2f}"
        print(f"  {labels[k]:45s} {v:7.1f} {spread}{ratio}")
    print(f"  30 clones / no clones: {med['eskf30_inplace'] / med['eskf0_inplace']:.2f} (in place), "
          f"{med['eskf30'] / med['eskf0']:.2f} (new P)")
    print()
    med["cycle"] = cycle_bench(prop, traj, rec, R, min(args.calls, 200), params,
                               lambda st: gtsam_lean_inputs({s: traj.state_at(rec.t[s]) for s in st}, rec, st))
    return med


if __name__ == "__main__":
    main()
