"""Propagation benchmark: eskf side by side with GTSAM 4.3 and a hand-written numpy ESKF.

Usage::

    python scripts/benchmark.py [--quick] [--repeat N] [--out scripts/benchmark_results.md]

One run, one machine, medians of interleaved repeats (contenders alternate inside every repeat),
ratios against GTSAM. Contenders:

* ``eskf``: ``Propagator(LocalFrame(), noise)`` with the defaults (rk4, cubic sample model, Van Loan,
  ``backend="auto"``: the numba kernel), nominal state and full 15×15 covariance through every sample;
* ``eskf (reference)``: the same with ``backend="reference"`` (numpy, expm per interval), on a slice;
* ``GTSAM``: ``PreintegratedCombinedMeasurements.integrateMeasurement`` per sample from Python
  (optional extra ``bench``: ``pip install gtsam==4.3.0``; skipped with a message when missing);
* ``numpy naive``: the loop users write by hand (Φ = ``scipy.linalg.expm(F dt)``, Qd = Φ G Qc Gᵀ Φᵀ dt,
  zeroth-order quaternion), under a single-threaded BLAS limit.

Streams: the simulated 200 Hz figure-eight (60 s; 1 h for eskf and GTSAM only, skipped with
``--quick``) with its analytic truth (accuracy), and the EuRoC MH01 IMU stream
(``/work/shared/data/euroc_mh01/imu0.csv``, skipped when absent). The VIO case: one camera interval
(10 IMU samples, the camera time between samples) with 30 clones (195×195) and with none, against GTSAM
integrating the same 10 samples and predicting (also "lean": the NavState and intervals prepared
outside the timing, GTSAM's own cost without the per-call setup from Python). Also the import time of ``eskf`` vs numpy + scipy.linalg.

The markdown table goes to stdout and to ``--out``. For benchmarks only, unset ``OPENBLAS_CORETYPE``
and ``OPENBLAS_L2_SIZE`` if set (the BLAS kernel in use is printed).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import eskf
from eskf import FigureEightTrajectory, ImuNoise, LocalFrame, Propagator, simulate_imu
from eskf.quaternion import quat_exp as _quat_exp
from eskf.quaternion import quat_inverse, quat_log, quat_multiply, quat_to_rot, skew

# the shared data folder beside the project (../shared/data), as the tests locate it
EUROC = Path(__file__).resolve().parents[2] / "shared" / "data" / "euroc_mh01" / "imu0.csv"
# EuRoC ADIS16448 (imu0_sensor.yaml)
NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
G = 9.81

try:
    import gtsam
except ImportError:  # optional extra "bench"
    gtsam = None


# --------------------------------------------------------------------------- contenders
def eskf_run(prop, s0, P0, t, w, a, t_end=None):
    return prop.propagate(s0, P0, t, w, a, t_end=t_end)


def gtsam_params():
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(G)
    p.setGyroscopeCovariance(np.eye(3) * NOISE.gyroscope_noise_density**2)
    p.setAccelerometerCovariance(np.eye(3) * NOISE.accelerometer_noise_density**2)
    p.setIntegrationCovariance(np.eye(3) * 1e-12)
    p.setBiasOmegaCovariance(np.eye(3) * NOISE.gyroscope_random_walk**2)
    p.setBiasAccCovariance(np.eye(3) * NOISE.accelerometer_random_walk**2)
    return p


def gtsam_run(params, s0, t, w, a, n=None):
    """Per-sample loop (zero-order hold of sample k over [t_k, t_k+1]) and predict."""
    bias = gtsam.imuBias.ConstantBias()
    pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
    dt = np.diff(t)
    integrate = pim.integrateMeasurement
    for k in range(len(dt) if n is None else n):
        integrate(a[k], w[k], dt[k])
    return pim.predict(gtsam_navstate(s0), bias), pim


def gtsam_navstate(state):
    """GTSAM NavState of an eskf state (attitude body-to-world = C(q_IG)ᵀ)."""
    return gtsam.NavState(gtsam.Rot3(quat_to_rot(state.q).T), gtsam.Point3(*state.p), np.asarray(state.v))


def gtsam_lean_inputs(states, rec, starts):
    """Per VIO interval: NavState, 10 accel/rate samples and their Δt, prepared outside any timing."""
    out = {}
    for s in starts:
        s = int(s)
        sl = slice(s, s + 11)
        out[s] = (gtsam_navstate(states[s]), rec.accel_m[sl], rec.omega_m[sl], np.diff(rec.t[sl]))
    return out


def gtsam_lean_run(params, lean_in, starts):
    """GTSAM's own cost of the VIO intervals: 10 × integrateMeasurement + predict each."""
    bias = gtsam.imuBias.ConstantBias()
    for s in starts:
        ns, acc, om, dts = lean_in[int(s)]
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
        for k in range(10):
            pim.integrateMeasurement(acc[k], om[k], dts[k])
        pim.predict(ns, bias)


def naive_run(s0, P0, t, w, a, Qc):
    """The ESKF loop users write by hand: expm per sample, zeroth-order quaternion, Euler v/p."""
    from scipy.linalg import expm

    from eskf._threads import single_threaded_blas

    q, v, p = np.array(s0.q), np.array(s0.v), np.array(s0.p)
    P = np.array(P0)
    g = np.array([0.0, 0.0, -G])
    I3 = np.eye(3)
    with single_threaded_blas():
        for k in range(len(t) - 1):
            dt = t[k + 1] - t[k]
            C = quat_to_rot(q)
            F = np.zeros((15, 15))
            Gm = np.zeros((15, 12))
            F[0:3, 0:3] = -skew(w[k])
            F[0:3, 3:6] = -I3
            F[6:9, 0:3] = -C.T @ skew(a[k])
            F[6:9, 9:12] = -C.T
            F[12:15, 6:9] = I3
            Gm[0:3, 0:3] = -I3
            Gm[3:6, 3:6] = I3
            Gm[6:9, 6:9] = -C.T
            Gm[9:12, 9:12] = I3
            Phi = expm(F * dt)
            P = Phi @ P @ Phi.T + Phi @ Gm @ Qc @ Gm.T @ Phi.T * dt
            acc = C.T @ a[k] + g
            p = p + v * dt + 0.5 * acc * dt * dt
            v = v + acc * dt
            q = quat_multiply(_quat_exp(w[k] * dt), q)
            q = q / np.linalg.norm(q)
    return q, v, p, P


# ------------------------------------------------------------------------------ helpers
def med(xs):
    return statistics.median(xs)


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t0, out


def errors(q, p, q_true, p_true):
    """(attitude error [deg], position error [m])."""
    dth = quat_log(quat_multiply(q, quat_inverse(q_true)))
    return float(np.degrees(np.linalg.norm(dth))), float(np.linalg.norm(np.asarray(p) - p_true))


def gtsam_errors(ns, q_true, p_true):
    R = ns.attitude().matrix()  # body-to-world = C(q)ᵀ
    dR = quat_to_rot(q_true) @ R
    ang = np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
    return float(ang), float(np.linalg.norm(np.asarray(ns.position()) - p_true))


def simulated(duration):
    traj = FigureEightTrajectory()
    rec = simulate_imu(traj, LocalFrame(), 200.0, duration)
    return traj, rec


def read_euroc(path):
    """Minimal EuRoC imu0.csv parse: t [s], omega (N,3), accel (N,3).

    Lines that are not seven finite numbers are dropped, and so are samples whose stamp does
    not increase (the recorded file has a few); eskf itself would report them with their line.
    """
    rows = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("#"):
                continue
            try:
                vals = [float(x) for x in line.split(",")]
            except ValueError:
                continue
            if len(vals) == 7 and np.all(np.isfinite(vals)):
                rows.append(vals)
    data = np.array(rows)
    t_ns = data[:, 0].astype(np.int64)
    keep = np.r_[True, np.diff(t_ns) > 0]
    while not keep.all():  # drop until strictly increasing (a backwards stamp may hide more)
        data, t_ns = data[keep], t_ns[keep]
        keep = np.r_[True, np.diff(t_ns) > 0]
    t = (t_ns - t_ns[0]) * 1e-9
    return t, data[:, 1:4], data[:, 4:7]


def import_times(repeat):
    py = sys.executable
    envs = dict(os.environ)
    a, b = [], []
    for _ in range(repeat):
        for cmd, acc in (("import numpy, scipy.linalg", a), ("import eskf", b)):
            t0 = time.perf_counter()
            subprocess.run([py, "-c", cmd], check=True, env=envs)
            acc.append(time.perf_counter() - t0)
    return med(a), med(b)


def blas_info():
    try:
        from threadpoolctl import threadpool_info

        return "; ".join(
            f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')} threads={i.get('num_threads')}"
            for i in threadpool_info()
            if i.get("user_api") == "blas"
        )
    except Exception as exc:  # pragma: no cover
        return f"unknown ({exc})"


# --------------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 1 h stream; fewer VIO calls")
    ap.add_argument("--repeat", type=int, default=7, help="interleaved repeats per measurement (>= 5)")
    ap.add_argument("--out", default=str(Path(__file__).with_name("benchmark_results.md")))
    args = ap.parse_args(argv)
    R = max(args.repeat, 5)
    rows = []  # (section, contender, value, unit, ratio vs gtsam, notes)
    lines = []

    def log(msg):
        print(msg, flush=True)

    if gtsam is None:
        log("GTSAM not installed (pip install 'eskf[bench]' or gtsam==4.3.0): GTSAM columns skipped")
    Qc = NOISE.Qc
    P0 = np.diag(np.r_[np.full(3, 1e-6), np.full(3, 1e-8), np.full(3, 1e-4), np.full(3, 1e-6), np.full(3, 1e-6)])
    prop = Propagator(LocalFrame(), NOISE)
    ref = Propagator(LocalFrame(), NOISE, backend="reference")
    params = gtsam_params() if gtsam is not None else None

    # first use: numba load (cache) or compilation
    traj, rec60 = simulated(60.0)
    s0 = traj.state_at(0.0)
    t_first, _ = timed(lambda: eskf_run(prop, s0, P0, rec60.t[:20], rec60.omega_m[:20], rec60.accel_m[:20]))
    log(f"first fast propagation (numba import + cache load or compile): {t_first:.2f} s")

    # ---------------------------------------------------------------- throughput streams
    streams = [("sim 60 s", rec60.t, rec60.omega_m, rec60.accel_m, traj, rec60)]
    if not args.quick:
        traj_h, rec_h = simulated(3600.0)
        streams.append(("sim 1 h", rec_h.t, rec_h.omega_m, rec_h.accel_m, traj_h, rec_h))
    if EUROC.exists():
        te, we, ae = read_euroc(EUROC)
        streams.append(("EuRoC MH01", te, we, ae, None, None))
    else:
        log(f"{EUROC} not found: EuRoC stream skipped")

    accuracy = []
    for name, t, w, a, tr, rec in streams:
        n = len(t)
        big = n > 100_000
        st = tr.state_at(0.0) if tr is not None else eskf.NominalState.identity(t=float(t[0]))
        naive_n = min(n, 2001)  # the naive loop and the reference run on a slice (they are slow)
        ref_n = min(n, 401)
        T = {"eskf": [], "gtsam": [], "naive": [], "ref": []}
        out = {}
        for _ in range(R):
            dt_, out["eskf"] = timed(eskf_run, prop, st, P0, t, w, a)
            T["eskf"].append(n / dt_)
            if gtsam is not None:
                dt_, out["gtsam"] = timed(gtsam_run, params, st, t, w, a)
                T["gtsam"].append((n - 1) / dt_)
            if not big:
                dt_, _ = timed(naive_run, st, P0, t[:naive_n], w[:naive_n], a[:naive_n], Qc)
                T["naive"].append((naive_n - 1) / dt_)
                dt_, _ = timed(eskf_run, ref, st, P0, t[:ref_n], w[:ref_n], a[:ref_n])
                T["ref"].append(ref_n / dt_)
        g = med(T["gtsam"]) if T["gtsam"] else None
        for key, label in (("eskf", "eskf (numba, defaults)"), ("gtsam", "GTSAM CombinedIMU per sample"),
                           ("naive", "numpy naive (expm per sample)"), ("ref", "eskf backend='reference'")):
            if T[key]:
                val = med(T[key])
                note = "" if key in ("eskf", "gtsam") else f"first {naive_n if key == 'naive' else ref_n} samples"
                # paired: the median over the repeats of the ratio of the runs of the same repeat
                paired = med([x / y for x, y in zip(T[key], T["gtsam"], strict=True)]) if g else None
                rows.append((name, label, val, g and val / g, paired, note))
        # accuracy against the analytic truth (simulated streams)
        if rec is not None:
            tq, tp = rec.truth.q[-1], rec.truth.p[-1]
            r = out["eskf"]
            accuracy.append((name, "eskf (numba, defaults)", *errors(r.state.q, r.state.p, tq, tp)))
            if name == "sim 60 s":
                rr = ref.propagate(st, P0, t, w, a)
                accuracy.append((name, "eskf backend='reference'", *errors(rr.state.q, rr.state.p, tq, tp)))
                dP = np.abs(rr.P - r.P).max() / np.abs(rr.P).max()
                dx = max(np.abs(rr.state.p - r.state.p).max() / max(1.0, np.abs(rr.state.p).max()),
                         np.abs(rr.state.q - r.state.q).max())
                log(f"fast vs reference over the 60 s stream: state {dx:.2e}, P {dP:.2e} (relative)")
                qn, vn, pn, _ = naive_run(st, P0, t, w, a, Qc)
                accuracy.append((name, "numpy naive (expm per sample)", *errors(qn, pn, tq, tp)))
            if gtsam is not None:
                accuracy.append((name, "GTSAM CombinedIMU (sample k held)", *gtsam_errors(out["gtsam"][0], tq, tp)))
                # the fairer reading of point samples for a per-interval API: the interval mean
                ns_avg, _ = gtsam_run(params, st, t, 0.5 * (w[:-1] + w[1:]), 0.5 * (a[:-1] + a[1:]))
                accuracy.append((name, "GTSAM CombinedIMU (interval mean)", *gtsam_errors(ns_avg, tq, tp)))

    # ------------------------------------------------------------------------ VIO case
    rec_v = rec60
    K = 30
    rng = np.random.default_rng(1)
    A = rng.standard_normal((15 + 6 * K, 15 + 6 * K)) * 1e-3
    Pbig = A @ A.T + np.eye(15 + 6 * K) * 1e-6
    Pbig[:15, :15] += P0
    calls = 100 if args.quick else 300
    starts = 400 + 10 * np.arange(calls)
    # one camera interval: state at a sample, camera 10 samples later + 2.5 ms (between samples)
    VT = {"filter30": [], "eskf30_inplace": [], "eskf30": [], "eskf0_inplace": [], "eskf0": [], "gtsam": [],
          "gtsam_lean": []}

    vstates = {int(s): traj.state_at(rec_v.t[int(s)]) for s in starts}

    def vio_eskf(Pm, inplace=False):
        out = Pm if inplace else None  # in place (out=P): what eskf.Filter does; Pm is a working copy
        for s in starts:
            s = int(s)
            stv = vstates[s]
            sl = slice(s - 1, s + 13)
            prop.propagate(stv, Pm, rec_v.t[sl], rec_v.omega_m[sl], rec_v.accel_m[sl], t_end=rec_v.t[s + 10] + 0.0025,
                           out=out)

    def vio_gtsam():
        for s in starts:
            s = int(s)
            stv = vstates[s]
            sl = slice(s, s + 11)
            gtsam_run(params, stv, rec_v.t[sl], rec_v.omega_m[sl], rec_v.accel_m[sl], n=10)

    if gtsam is not None:  # GTSAM's own cost: NavState and intervals prepared outside the timing
        lean_in = gtsam_lean_inputs(vstates, rec_v, starts)

    def vio_gtsam_lean():
        gtsam_lean_run(params, lean_in, starts)

    P15 = Pbig[:15, :15].copy()
    Pw30, Pw0 = Pbig.copy(), P15.copy()
    s_first = int(starts[0])
    clones30 = [eskf.ClonePose.of(vstates[s_first])] * K
    t_cams = [rec_v.t[int(s) + 10] + 0.0025 for s in starts]  # consecutive camera intervals of 10 samples

    def vio_filter():  # the streaming API: samples fed once (outside the timing), propagate_to per frame
        filt = eskf.Filter(prop, vstates[s_first], Pbig, clones=clones30, max_clones=None)
        sl = slice(s_first - 2, int(starts[-1]) + 14)
        filt.feed_imu(rec_v.t[sl], rec_v.omega_m[sl], rec_v.accel_m[sl])
        t0 = time.perf_counter()
        for tc in t_cams:
            filt.propagate_to(tc)
        return time.perf_counter() - t0

    vio_eskf(Pbig)
    vio_eskf(Pw30, True)
    vio_filter()
    for _ in range(R):
        VT["filter30"].append(vio_filter() / calls)
        dt_, _ = timed(lambda: vio_eskf(Pw30, True))
        VT["eskf30_inplace"].append(dt_ / calls)
        dt_, _ = timed(lambda: vio_eskf(Pbig))
        VT["eskf30"].append(dt_ / calls)
        dt_, _ = timed(lambda: vio_eskf(Pw0, True))
        VT["eskf0_inplace"].append(dt_ / calls)
        dt_, _ = timed(lambda: vio_eskf(P15))
        VT["eskf0"].append(dt_ / calls)
        if gtsam is not None:
            dt_, _ = timed(vio_gtsam)
            VT["gtsam"].append(dt_ / calls)
            dt_, _ = timed(vio_gtsam_lean)
            VT["gtsam_lean"].append(dt_ / calls)
    vio = {k: med(v) * 1e6 for k, v in VT.items() if v}

    # ----------------------------------------------------------------------- import time
    t_np, t_eskf = import_times(R)

    # -------------------------------------------------------------------------- report
    lines.append("# Propagation benchmark")
    lines.append("")
    lines.append(f"`python scripts/benchmark.py{' --quick' if args.quick else ''}` — {platform.processor() or platform.machine()}, "
                 f"{os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}, "
                 f"BLAS: {blas_info()}. Medians of {R} interleaved repeats; ratios against GTSAM from the same run.")
    lines.append("")
    lines.append("## Throughput (nominal state + 15×15 covariance through every sample)")
    lines.append("")
    lines.append("| stream | contender | samples/s | × GTSAM | × GTSAM, paired | notes |")
    lines.append("|---|---|---:|---:|---:|---|")
    for name, label, val, ratio, paired, note in rows:
        r1 = "" if ratio is None else f"{ratio:.2f}"
        r2 = "" if paired is None else f"{paired:.2f}"
        lines.append(f"| {name} | {label} | {val:,.0f} | {r1} | {r2} | {note} |")
    lines.append("")
    lines.append("(× GTSAM: ratio of the medians; paired: median over the repeats of the ratio of the runs of")
    lines.append("the same repeat, made back to back: less sensitive to the machine's speed drifting between repeats.)")
    lines.append("")
    lines.append("## VIO case: one camera interval (10 IMU samples, interpolated to the camera time)")
    lines.append("")
    lines.append("| contender | µs per interval | × GTSAM (speed-up) | paired |")
    lines.append("|---|---:|---:|---:|")
    g = vio.get("gtsam")
    for key, label in (("filter30", "eskf `Filter.propagate_to`, 30 clones (samples fed beforehand)"),
                       ("eskf30_inplace", "eskf, 30 clones (P 195×195), in place (`out=P`, as `Filter`)"),
                       ("eskf30", "eskf, 30 clones, new P returned"),
                       ("eskf0_inplace", "eskf, no clones (P 15×15), in place"),
                       ("eskf0", "eskf, no clones, new P returned"),
                       ("gtsam", "GTSAM 10 × integrateMeasurement + predict"),
                       ("gtsam_lean", "GTSAM, NavState and Δt prepared outside the timing")):
        if key in vio:
            pr = med([y / x for x, y in zip(VT[key], VT["gtsam"], strict=True)]) if g else None
            lines.append(f"| {label} | {vio[key]:.1f} | {'' if g is None else f'{g / vio[key]:.2f}'} | "
                         f"{'' if pr is None else f'{pr:.2f}'} |")
    lines.append("")
    lines.append(f"30 clones / no clones: {vio['eskf30_inplace'] / vio['eskf0_inplace']:.2f}× in place, "
                 f"{vio['eskf30'] / vio['eskf0']:.2f}× with a new P")
    lines.append("")
    lines.append("## Accuracy against the analytic truth (noise-free simulated figure-eight)")
    lines.append("")
    lines.append("| stream | contender | attitude error [deg] | position error [m] |")
    lines.append("|---|---|---:|---:|")
    for name, label, ang, pos in accuracy:
        lines.append(f"| {name} | {label} | {ang:.2e} | {pos:.2e} |")
    lines.append("")
    lines.append("## Import time (fresh interpreter, median)")
    lines.append("")
    lines.append("| import | s |")
    lines.append("|---|---:|")
    lines.append(f"| numpy, scipy.linalg | {t_np:.3f} |")
    lines.append(f"| eskf | {t_eskf:.3f} ({t_eskf / t_np:.2f}×) |")
    lines.append("")
    lines.append(f"First fast propagation in this process (numba import + cached-code load or compile): {t_first:.2f} s.")
    text = "\n".join(lines) + "\n"
    print()
    print(text)
    Path(args.out).write_text(text, encoding="utf-8")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
