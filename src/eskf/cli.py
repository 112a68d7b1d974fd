"""Command-line tool ``eskf``: propagate recorded IMU streams, inspect them, simulate, check configs.

The CLI only parses arguments, loads inputs, calls library functions (:mod:`eskf.io`,
:mod:`eskf.config`, :class:`eskf.propagator.Propagator`, :mod:`eskf.simulate`) and writes
outputs. Exit codes: 0 success, 2 input/usage/config errors (one line on stderr naming
file:line or the configuration key), 1 internal errors; no traceback unless ``--debug``.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

__all__ = ["main", "build_parser"]

log = logging.getLogger("eskf.cli")

EPILOG_MAIN = """\
examples:
  eskf info imu0.csv
  eskf propagate imu0.csv --config configs/euroc.yaml --init groundtruth_pose.txt \\
       --from 1403636620.0 --to +10 --out traj.txt --covariance cov.npz
  eskf propagate imu0.csv --config configs/euroc.yaml --init-static 5 --from 1403636601.8 \\
       --to +20 --out traj.txt --rrd run.rrd
  eskf simulate --config configs/sim_figure8.yaml --duration 30 --out sim_figure8
  eskf config check configs/euroc.yaml

exit codes: 0 ok, 2 bad input/usage/configuration, 1 internal error (--debug for a traceback)
"""

EPILOG_PROPAGATE = """\
times: --from/--to are seconds on the recording's own clock (EuRoC nanoseconds become seconds);
  "+S" means S seconds after the start (for --to) or after the first sample (for --from).
start: --from, else the init file's first row, else the stream's first sample.
initial state: --init FILE (EuRoC ground-truth state CSV, or TUM/OpenVINS pose file: velocity by
  central difference, biases from the config), interpolated at the start time (slerp attitude);
  --init-static [S] (roll/pitch from the mean specific force of the first S seconds, gyro bias
  from the mean rate, the segment must be static); otherwise the config's initial_state.
  A BROAD .mat as --init/--truth: its optical reference (opt_quat body-to-ENU, opt_pos [m]).
biases: an init file without biases (TUM, BROAD) takes the config's; --biases-from-static [S]
  estimates both from S seconds (default 2) at rest starting at --static-from T (default: the
  first time the IMU and the init file both cover): bg = mean rate, ba = mean specific force
  minus C(q) (-g) with q the init file's attitude over the segment (at rest an accelerometer
  reads -C(q) g; the attitude separates ba from the tilt). Prints the values and their 1-sigma
  (which replace sigma.bg/ba); exit 2 naming the times if the segment moves. Biases left at the
  MEMS-class defaults (0 +- 0.1 rad/s, 0 +- 0.3 m/s^2) are reported as a warning.
outputs (written atomically: nothing is left behind on failure):
  --format tum    t tx ty tz qx qy qz qw (q = the JPL q_IG numbers = Hamilton body-to-world; evo)
  --format euroc  EuRoC ground-truth state CSV (ns, p, q w-first, v, b_w, b_a)
  --format csv    t, q_IG xyzw, p, v, bg, ba and the 1-sigma of the 15 error-state components
  --covariance    NPZ: t_ns, t, P (N,15,15) or P_diag (N,15), error_state_order theta,bg,v,ba,p

examples:
  eskf propagate MH_01/imu0.csv --config configs/euroc.yaml --init MH_01/groundtruth_pose.txt \\
       --from 1403636620 --to +10 --out traj.txt --covariance cov.npz
  evo_ape tum MH_01/groundtruth_pose.txt traj.txt
  eskf propagate sensor_data.csv --config configs/xio.yaml --init-static 5 --out xio.txt --every 10
  eskf propagate test1.bag --config configs/euroc.yaml --topic /imu/data --init-static 1 \\
       --from +238.6 --to +20 --out bag.txt
"""


class _UsageError(Exception):
    """Bad combination of command-line options (exit code 2)."""


class _Signalled(KeyboardInterrupt):
    """A terminating signal (SIGTERM, SIGHUP, ...) raised like SIGINT's KeyboardInterrupt, so that
    every cleanup (temporary files, hidden output directory, writer threads) runs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _install_signal_handlers() -> dict:
    """Handle every terminating signal like SIGINT; returns the previous handlers.

    The first signal raises :class:`_Signalled` in the main thread; a second one during the
    cleanup is ignored (the cleanup is short), a third ends the process at once (default action).
    """
    import signal

    from eskf.io._atomic import TERMINATING_SIGNALS

    count = [0]

    def handler(signum, frame):
        count[0] += 1
        if count[0] == 1:
            raise _Signalled(signum)
        if count[0] >= 3:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    old = {}
    for sig in TERMINATING_SIGNALS:
        try:
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):  # not the main thread, or not allowed
            pass
    return old


def _restore_signal_handlers(old: dict) -> None:
    import signal

    for sig, h in old.items():
        try:
            signal.signal(sig, h if h is not None else signal.SIG_DFL)
        except (ValueError, OSError):  # pragma: no cover
            pass


def _interrupted_message(exc: KeyboardInterrupt, committed: list) -> tuple[str, int]:
    """The message and exit code (128 + signal) of an interrupted run, saying what is on disk."""
    import signal

    signum = getattr(exc, "signum", signal.SIGINT)
    name = signal.Signals(signum).name
    if committed:
        what = f"the outputs were already complete on disk: {', '.join(committed)}"
    else:
        what = "no output written"
    return f"eskf: interrupted by {name} ({what})", 128 + int(signum)


# ---------------------------------------------------------------------------- progress bar
class ProgressBar:
    """Progress of a propagation on stderr (tqdm), updated as blocks are propagated.

    Disabled when not ``enabled`` (``--quiet``) or when the stream is not a terminal; ``update``
    takes the fraction done (0..1, or None: nothing known), ``close`` removes the bar.

    Parameters
    ----------
    enabled : bool
        False for ``--quiet``.
    label : str
        Text before the bar.
    stream : file-like, optional
        Default ``sys.stderr``.
    min_interval : float
        Least time between two redraws [s] (tqdm's ``mininterval``).
    """

    def __init__(self, enabled: bool, label: str = "propagating", stream=None, min_interval: float = 0.1):
        self.stream = stream or sys.stderr
        self.enabled = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.label = label
        self.min_interval = min_interval
        self._bar = None

    def _open(self):
        from tqdm import tqdm

        self._bar = tqdm(
            total=1000, desc=self.label, file=self.stream, leave=False, mininterval=self.min_interval,
            bar_format="{desc} {percentage:5.1f}%|{bar}| {elapsed}<{remaining}", dynamic_ncols=True,
        )

    def update(self, frac: float | None) -> None:
        if not self.enabled or frac is None:
            return
        if self._bar is None:
            self._open()
        n = int(round(1000 * max(0.0, min(1.0, frac))))
        if n > self._bar.n:
            self._bar.update(n - self._bar.n)  # redraws at most every min_interval (and at the end)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


# ---------------------------------------------------------------------------- helpers
def _parse_time_arg(text: str, base_ns: int | None, what: str) -> int:
    """Seconds (absolute, or ``+S`` relative to ``base_ns``) to integer ns, exactly."""
    from eskf.io._common import parse_time_ns

    text = text.strip()
    rel = text.startswith("+")
    try:
        ns = parse_time_ns(text[1:] if rel else text, "s")
    except ValueError:
        raise _UsageError(f"{what} {text!r}: expected seconds, e.g. 1403636600.5 or +10") from None
    if rel:
        if base_ns is None:
            raise _UsageError(f"{what} {text!r}: relative time needs a start time")
        ns += base_ns
    return ns


def _input_kwargs(cfg, args) -> dict:
    """Reader options: the config's ``input`` section overridden by command-line flags."""
    i = cfg.input if cfg is not None else None
    kw = {
        "format": getattr(args, "input_format", None) or (i.format if i else "auto"),
        "columns": i.columns if i else None,
        "time_unit": i.time_unit if i else None,
        "gyro_unit": i.gyro_unit if i else "rad/s",
        "accel_unit": i.accel_unit if i else "m/s^2",
        "delimiter": i.delimiter if i else None,
        "topic": i.topic if i else None,
    }
    if i is not None and i.format in ("auto", "euroc", "rosbag", "broad") and i.columns is None:
        kw["time_unit"] = None
    if getattr(args, "columns", None):
        kw["columns"] = [c.strip() for c in args.columns.split(",")]
        if len(kw["columns"]) != 7:
            raise _UsageError("--columns: expected 7 comma-separated names or indices (t,wx,wy,wz,ax,ay,az)")
    for flag in ("time_unit", "gyro_unit", "accel_unit", "delimiter", "topic"):
        v = getattr(args, flag, None)
        if v is not None:
            kw[flag] = v
    return kw


def _open_stream(path, cfg, args, strict: bool):
    from eskf.io import detect_format, open_imu

    kw = _input_kwargs(cfg, args)
    fmt = kw.pop("format")
    if fmt == "auto":
        fmt = detect_format(path)
    stream = open_imu(path, fmt, strict=strict, **kw)
    return stream, fmt, kw.get("time_unit") or ("ns" if fmt == "euroc" else "s")


def _first_sample_ns(stream) -> int:
    for ch in stream.chunks(16):
        if len(ch):
            return int(ch.t_ns[0])
    from eskf.errors import InputError

    raise InputError("no IMU samples", file=stream.path)


def _read_times(path) -> object:
    """Output times from a file.

    A TUM pose file or EuRoC ground-truth state CSV gives its (exact) time stamps; otherwise the
    first field of every non-comment row is read: nanoseconds if a header line says ``[ns]`` or
    the value is an integer with more than 12 digits, else seconds.
    """
    import numpy as np

    from eskf.errors import InputError
    from eskf.io._common import parse_time_ns
    from eskf.io.initial_state import read_pose_or_state

    try:
        return read_pose_or_state(path).t_ns
    except InputError:
        pass
    out = []
    ns_header = False
    try:
        fh = open(path, encoding="utf-8-sig", errors="replace")
    except FileNotFoundError:
        raise InputError("file not found; expected a file of output time stamps", file=path) from None
    with fh:
        for lineno, text in enumerate(fh, start=1):
            text = text.strip()
            if not text:
                continue
            tok = text.replace(",", " ").split()[0]
            if text.startswith("#") or (not out and not _is_number(tok)):
                ns_header = ns_header or "[ns]" in text
                continue
            try:
                unit = "ns" if ns_header or (tok.isascii() and tok.isdigit() and len(tok) > 12) else "s"
                out.append(parse_time_ns(tok, unit))
            except ValueError as exc:
                raise InputError(str(exc), file=path, line=lineno, column=1) from None
    if not out:
        raise InputError("no time stamps; expected one per row (s, or integer ns)", file=path)
    return np.array(out, dtype=np.int64)


def _is_number(tok: str) -> bool:
    from eskf.io._common import is_number

    return is_number(tok)


def _format_seconds(ns: int) -> str:
    from eskf.io._common import ns_to_seconds_str

    return ns_to_seconds_str(ns, 6)


# ---------------------------------------------------------------------------- commands
def cmd_info(args) -> int:
    from eskf.config import load_config
    from eskf.io.diagnostics import format_info, stream_info

    cfg = load_config(args.config) if args.config else None
    stream, fmt, _ = _open_stream(args.imu_file, cfg, args, strict=False)
    info = stream_info(
        stream, fmt=fmt, max_gyro=cfg.input.max_gyro if cfg else None, max_accel=cfg.input.max_accel if cfg else None
    )
    if info.n_samples == 0:
        from eskf.errors import InputError

        raise InputError("no IMU samples; expected data rows", file=args.imu_file)
    print(format_info(info))
    return 0


def cmd_config_check(args) -> int:
    from eskf.config import config_to_yaml, load_config
    from eskf.errors import ConfigError

    cfg = load_config(args.config)
    try:
        prop = cfg.propagator()
    except ValueError as exc:  # core constructor rejected a value
        raise ConfigError("<config>", str(exc), file=args.config) from None
    print(f"# {args.config}: OK ({prop!r})")
    print(config_to_yaml(cfg), end="")
    return 0


def _static_chunk(stream, cfg, time_unit, start_ns: int, secs: float, flag: str):
    """The IMU samples in ``[start_ns, start_ns + secs]`` (one pass over the stream's beginning)."""
    from eskf.errors import InputError
    from eskf.io._common import concat_chunks
    from eskf.io.validate import validate_chunks

    if not (secs > 0 and secs < 1e7):
        raise _UsageError(f"{flag}: expected a positive number of seconds")
    end = start_ns + int(round(secs * 1e9))
    parts = []
    got_end = False
    chunks = validate_chunks(
        stream.chunks(8192), stream.path, duplicates=cfg.propagation.duplicates, time_unit=time_unit,
        max_gyro=cfg.input.max_gyro, max_accel=cfg.input.max_accel,
    )
    for ch in chunks:
        sel = (ch.t_ns >= start_ns) & (ch.t_ns <= end)
        if sel.any():
            parts.append(ch.slice(sel))
        if ch.t_ns[-1] >= end:
            got_end = True
            break
    if not got_end:
        raise InputError(
            f"{flag} {secs:g}: the stream ends before {_format_seconds(end)} s; "
            "expected a static segment inside the stream",
            file=stream.path,
        )
    return concat_chunks(parts)


def _biases_from_static(args, cfg, stream, time_unit, t0_ns: int):
    """Biases from a static segment, its attitude from the --init file (eskf.alignment)."""
    import numpy as np

    from eskf.alignment import (
        STATIC_MAX_ROTATION,
        STATIC_MAX_TRAVEL,
        estimate_biases,
        static_segment,
    )
    from eskf.errors import InputError
    from eskf.io.initial_state import first_time_ns, interpolate_state, read_pose_or_state
    from eskf.quaternion import quat_inverse, quat_log, quat_multiply

    secs = float(args.biases_from_static)
    first_ns = _first_sample_ns(stream)
    if args.static_from is not None:
        start = _parse_time_arg(args.static_from, first_ns, "--static-from")
    else:  # the first time both the IMU and the pose file cover
        start = max(first_ns, first_time_ns(args.init))
    chunk = _static_chunk(stream, cfg, time_unit, start, secs, "--biases-from-static")
    hint = "pick a static segment with --static-from T (`eskf info` lists them) or a shorter --biases-from-static S"
    ic = cfg.initial_state
    seg = static_segment(
        chunk.t_ns, chunk.omega, chunk.accel, chunk.line, ic.static_max_gyro_std, ic.static_max_accel_std,
        stream.path, hint=hint,
    )
    # the pose file over the segment: it must cover it and stay still
    times = np.linspace(seg.t0_ns, seg.t1_ns, 5).astype(np.int64)
    poses = []
    for t in times:
        traj = read_pose_or_state(args.init, near_ns=int(t))
        if t < traj.t_ns[0] or t > traj.t_ns[-1]:
            raise InputError(
                f"--biases-from-static: the static segment {seg.where} is not covered by this file "
                f"(its attitude separates the accelerometer bias from gravity); {hint}",
                file=args.init,
            )
        poses.append(interpolate_state(traj, int(t)))
    rot = max(float(np.linalg.norm(quat_log(quat_multiply(p.q_IG, quat_inverse(poses[0].q_IG))))) for p in poses)
    travel = max(float(np.linalg.norm(p.p_G - poses[0].p_G)) for p in poses)
    if rot > STATIC_MAX_ROTATION or travel > STATIC_MAX_TRAVEL:
        raise InputError(
            f"--biases-from-static: the segment {seg.where} moves: the poses of {args.init} turn by "
            f"{rot:.3g} rad and travel {travel:.3g} m over it (static: <= {STATIC_MAX_ROTATION:g} rad, "
            f"<= {STATIC_MAX_TRAVEL:g} m); {hint}",
            file=stream.path,
            line=seg.first_line,
        )
    mid = poses[len(poses) // 2]
    return estimate_biases(seg, mid.q_IG, cfg.frame(), mid.p_G, cfg.noise(), ic.sigma["theta"], t_use_ns=t0_ns)


def _assumed_bias_warning(cfg, gyro: bool = True) -> str | None:
    """What the run assumes when its biases are the configuration defaults (zero, MEMS-class σ of
    :class:`eskf.config.InitialStateConfig`), else None; ``gyro=False``: the accelerometer only
    (``--init-static`` estimates the gyroscope bias)."""
    from eskf.config import InitialStateConfig

    ic, d = cfg.initial_state, InitialStateConfig()
    parts = []
    if gyro and not any(ic.gyro_bias) and ic.sigma["bg"] == d.sigma["bg"]:
        parts.append(f"bg = 0 ± {d.sigma['bg']:g} rad/s")
    if not any(ic.accel_bias) and ic.sigma["ba"] == d.sigma["ba"]:
        parts.append(f"ba = 0 ± {d.sigma['ba']:g} m/s^2")
    if not parts:
        return None
    return (
        f"initial biases unknown: assuming {' and '.join(parts)} per axis (MEMS-class defaults: the "
        "covariance is honest but grows fast). Estimate them with --biases-from-static S (with --init) or "
        "--init-static S, or set initial_state.gyro_bias/accel_bias and sigma.bg/ba in the configuration"
    )


def _initial_state(args, cfg, stream, t0_ns, time_unit):
    """Return (NominalState, source description, truth trajectory or None, bias estimate or None)."""
    import numpy as np

    from eskf.io.initial_state import interpolate_state, read_pose_or_state
    from eskf.state import NominalState

    ic = cfg.initial_state
    bg = np.array(ic.gyro_bias, float)
    ba = np.array(ic.accel_bias, float)
    truth = None
    if args.init:
        # only the rows around t0: a long ground truth is streamed, not loaded
        traj = read_pose_or_state(args.init, near_ns=t0_ns)
        truth = traj
        ini = interpolate_state(traj, t0_ns)
        v = ini.v_G if ic.velocity is None else np.array(ic.velocity, float)
        est = None
        if getattr(args, "biases_from_static", None) is not None:
            est = _biases_from_static(args, cfg, stream, time_unit, t0_ns)
            bg_i, ba_i = est.bg, est.ba
        else:
            bg_i = ini.bg if ini.bg is not None else bg
            ba_i = ini.ba if ini.ba is not None else ba
            if ini.bg is None or ini.ba is None:
                msg = _assumed_bias_warning(cfg)
                if msg:
                    log.warning("%s", msg)
        st = NominalState(q=ini.q_IG, bg=bg_i, v=v, ba=ba_i, p=ini.p_G, t=0.0)
        src = ini.source + (f"; biases from the static segment {est.segment.where}" if est else "")
        return st, src, truth, est
    if args.init_static is not None:
        from eskf.alignment import align_static, static_segment

        secs = float(args.init_static)
        seg_chunk = _static_chunk(stream, cfg, time_unit, t0_ns, secs, "--init-static")
        pos = np.array(ic.position, float)
        frame = cfg.frame()
        if cfg.model.frame != "local" and np.linalg.norm(pos) < 1e5:
            from eskf.errors import ConfigError

            raise ConfigError(
                "initial_state.position",
                f"static alignment in the {cfg.model.frame} frame needs the IMU position [m] in that frame "
                "(e.g. eskf.earth.geodetic_to_ecef(lat, lon, h))",
                file=args.config,
            )
        seg = static_segment(
            seg_chunk.t_ns, seg_chunk.omega, seg_chunk.accel, seg_chunk.line,
            ic.static_max_gyro_std, ic.static_max_accel_std, stream.path,
            hint="start at a static segment with --from — `eskf info` lists them —, shorten --init-static, "
            "or use --init FILE",
        )
        q, bg_est = align_static(seg, frame, pos, ba)
        msg = _assumed_bias_warning(cfg, gyro=False)
        if msg:
            log.warning("%s", msg)
        st = NominalState(q=q, bg=bg_est, v=np.zeros(3), ba=ba, p=pos, t=0.0)
        src = (
            f"static alignment over {seg.n} samples ({seg.duration_s:.2f} s; gyro std "
            f"{seg.gyro_std.max():.2g} rad/s, accel std {seg.accel_std.max():.2g} m/s^2)"
        )
        return st, src, None, None
    from eskf.quaternion import quat_normalize

    msg = _assumed_bias_warning(cfg)
    if msg:
        log.warning("%s", msg)
    v = np.zeros(3) if ic.velocity is None else np.array(ic.velocity, float)
    st = NominalState(
        q=quat_normalize(np.array(ic.attitude, float)), bg=bg, v=v, ba=ba, p=np.array(ic.position, float), t=0.0
    )
    return st, "configuration initial_state", None, None


_BLOCK = 8192  # IMU samples per parsed chunk and per propagation call of ``propagate``


def _import_numba_without_blas_probe() -> None:
    """Import numba for this process without its import-time BLAS probe.

    ``numba.np.arraymath`` checks at import whether ``scipy.linalg.cython_blas`` imports, which
    imports ``scipy.linalg`` (~0.15-0.2 s here, about a tenth of an hour-long ``eskf propagate``);
    eskf's compiled code calls no BLAS, and nothing else in this process needs scipy.linalg at that
    point. The probe is made to fail (``scipy.linalg`` maps to None for the duration of the import,
    then is removed again, so later imports of scipy.linalg work normally); numba then compiles
    ``np.correlate``/``np.convolve`` without BLAS, its only use of the probe. Only the CLI does this:
    the library never touches ``sys.modules``. No-op when numba or scipy.linalg is already imported
    or numba is missing.
    """
    if "numba" in sys.modules or "scipy.linalg" in sys.modules:
        return
    sys.modules["scipy.linalg"] = None  # type: ignore[assignment]  (import of it raises ImportError)
    try:
        import numba.np.arraymath  # noqa: F401
    except ImportError:
        pass  # numba missing: the readers and the propagator fall back to numpy
    finally:
        if sys.modules.get("scipy.linalg", 0) is None:
            del sys.modules["scipy.linalg"]


def cmd_propagate(args) -> int:
    """``eskf propagate``: with a one-line notice when numba compiles a kernel (not with --quiet)."""
    _import_numba_without_blas_probe()  # before the notice imports numba
    if args.quiet:
        return _cmd_propagate(args)
    from eskf._jit_notice import CompileNotice

    with CompileNotice():
        return _cmd_propagate(args)


def _cmd_propagate(args) -> int:
    from contextlib import closing, suppress

    import numpy as np

    from eskf._warmup import compile_in_parallel
    from eskf.config import load_config
    from eskf.errors import ConfigError, InputError
    from eskf.io._atomic import AtomicOutputs, check_outputs_distinct
    from eskf.io._background import BackgroundCalls, prefetch
    from eskf.io._text import summarize_junk
    from eskf.io.pipeline import fraction_from_marks, propagate_stream
    from eskf.io.validate import StreamCounters, validate_chunks
    from eskf.io.writers import CovarianceWriter, TrajectoryWriter

    _import_numba_without_blas_probe()
    if args.init and args.init_static is not None:
        raise _UsageError("--init and --init-static are mutually exclusive")
    if args.biases_from_static is not None and not args.init:
        raise _UsageError(
            "--biases-from-static needs --init: the pose file's attitude over the static segment separates "
            "the accelerometer bias from gravity (for a static start without a pose file use --init-static)"
        )
    if args.static_from is not None and args.biases_from_static is None:
        raise _UsageError("--static-from goes with --biases-from-static")
    if args.every < 1:
        raise _UsageError("--every: expected a positive integer")
    if args.spawn is False and args.rrd is None:
        rerun_mod = None
    else:
        import importlib

        try:
            rerun_mod = importlib.import_module("eskf.viz.rerun_logger")
        except ImportError as exc:
            raise InputError(f"--rrd/--spawn need eskf.viz.rerun_logger and rerun-sdk ({exc})") from None

    inputs = [args.imu_file, args.config, args.init, args.at, args.truth]
    check_outputs_distinct([args.out, args.covariance, args.rrd], inputs)
    for p in inputs:
        if p is not None and not os.path.exists(p):
            raise InputError("file not found", file=p)

    cfg = load_config(args.config)
    try:
        prop = cfg.propagator()
    except ValueError as exc:
        raise ConfigError("<config>", str(exc), file=args.config) from None
    compile_in_parallel(prop)  # a cold numba cache: compile on two cores (eskf._warmup)
    stream, fmt, time_unit = _open_stream(args.imu_file, cfg, args, strict=True)

    first_ns = None
    if args.t_from is not None:
        if args.t_from.startswith("+"):
            first_ns = _first_sample_ns(stream)
        t0_ns = _parse_time_arg(args.t_from, first_ns, "--from")
    elif args.init:
        from eskf.io.initial_state import first_time_ns

        t0_ns = first_time_ns(args.init)
    else:
        t0_ns = first_ns = _first_sample_ns(stream)
    t1_ns = _parse_time_arg(args.to, t0_ns, "--to") if args.to is not None else None
    if t1_ns is not None and t1_ns <= t0_ns:
        raise _UsageError(
            f"--to {_format_seconds(t1_ns)} s is not after the start {_format_seconds(t0_ns)} s"
        )
    if first_ns is None:
        first_ns = _first_sample_ns(stream)
    if t0_ns < first_ns:
        raise InputError(
            f"start time {_format_seconds(t0_ns)} s is before the first IMU sample "
            f"({_format_seconds(first_ns)} s); expected a start inside the stream",
            file=stream.path,
        )

    state0, init_src, truth, bias_est = _initial_state(args, cfg, stream, t0_ns, time_unit)
    truth_is_init = truth is not None  # a window of the --init file around t0
    if args.truth:
        from eskf.io.initial_state import read_pose_or_state

        truth = read_pose_or_state(args.truth)
        truth_is_init = False
    elif truth_is_init and rerun_mod is not None:
        from eskf.io.initial_state import read_pose_or_state

        truth = read_pose_or_state(args.init)  # the whole file, for the recording
        truth_is_init = False
    elif truth_is_init and not args.quiet:
        from eskf.io.initial_state import read_pose_or_state

        # the --init file is also the truth of the summary: its rows around the end of the run
        # (streamed, bounded memory), read now so that the run knows where the truth ends
        truth = read_pose_or_state(args.init, near_ns=t1_ns if t1_ns is not None else _END_OF_FILE)
    P0 = cfg.initial_covariance()
    if bias_est is not None:  # the estimates' σ replace the configured bias σ
        P0[3:6, 3:6] = np.diag(bias_est.bg_sigma**2)
        P0[9:12, 9:12] = np.diag(bias_est.ba_sigma**2)
        if not args.quiet:
            print(f"eskf: biases from static segment: {bias_est.describe()}", file=sys.stderr)
    at_ns = _read_times(args.at) if args.at else None

    quiet = args.quiet

    bar = ProgressBar(enabled=not quiet)
    counters = StreamCounters()
    # the last output row inside the truth's span: the final error when the run outlasts the truth
    in_truth = _LastRowInTruth(truth) if truth is not None and truth.p_G is not None else None
    with AtomicOutputs(committed=args._committed) as outs:
        fh = outs.open(args.out, "w", encoding="utf-8", newline="\n")
        writer = TrajectoryWriter(fh, args.format, direct=True)  # utf-8, newline="\n"
        cov = CovarianceWriter(outs.path(args.covariance), kind=args.covariance_kind) if args.covariance else None
        rr_log = None
        try:
            tr = truth_poses = None
            if rerun_mod is not None:
                # the recording is written while propagating, block by block (bounded memory; rerun's
                # writer threads run alongside the propagation)
                tr = _truth_for_recording(truth)
                rr_log = rerun_mod.RerunLogger(
                    path=str(outs.path(args.rrd)) if args.rrd else None,
                    spawn=args.spawn,
                    blueprint=rerun_mod.make_blueprint(
                        with_truth=tr is not None, with_velocity_error=tr is not None and "v_G" in tr
                    ),
                    geometry_rate_hz=_RRD_GEOMETRY_HZ,
                )
                if tr is not None:  # the truth's poses over the propagated span only
                    truth_poses = _TruthPoses(rr_log, tr, t0_ns)

            def write_batch(batch):
                if in_truth is not None:
                    in_truth.see(batch.t_ns, batch.p_G)
                writer.write(batch.t_ns, batch.q_IG, batch.p_G, batch.v_G, batch.bg, batch.ba, batch.P_diag)
                if cov is not None:
                    cov.write(batch.t_ns, batch.P if args.covariance_kind == "full" else batch.P_diag)
                if rr_log is not None:
                    rr_log.log_states(batch.t_ns, batch.q_IG, batch.p_G, batch.v_G, batch.bg, batch.ba,
                                      P_diag=batch.P_diag, P_pp=batch.P_pp)
                    if tr is not None:
                        truth_poses.upto(batch.t_ns[-1])
                        rr_log.log_errors(batch.t_ns, batch.q_IG, batch.p_G, batch.v_G, batch.P_diag, tr)

            def on_output(batch):
                writes.submit(batch)  # the batch's arrays are not reused by the pipeline

            # (time of a chunk's last sample, reader's fraction of the file after it): the bar's
            # position without --to (the reader runs ahead of the propagation)
            marks: list = []

            def marked(chunks):
                for ch in chunks:
                    if len(ch):
                        marks.append((int(ch.t_ns[-1]), float(stream.progress)))
                    yield ch

            chunks = validate_chunks(
                marked(stream.chunks(_BLOCK)),
                stream.path,
                duplicates=cfg.propagation.duplicates,
                gap_threshold_s=cfg.gap_threshold_s(),
                gap_policy=cfg.propagation.gap_policy,
                time_unit=time_unit,
                counters=counters,
                max_gyro=cfg.input.max_gyro,
                max_accel=cfg.input.max_accel,
            )
            if args.covariance and args.covariance_kind == "full":
                covariance = "full"
            else:  # the position blocks for the recording's rotated 3σ ellipsoids
                covariance = "pp" if rr_log is not None else "diag"
            # reading and parsing (ahead) and formatting and writing (behind) run in two worker
            # threads, overlapping with the propagation (compiled code on all three releases the GIL);
            # order, errors (file and line) and bounded memory are kept (eskf.io._background)
            # (BLAS: the propagator limits it to one thread around the numpy reference loop; the
            # compiled paths use none)
            _collector_after_startup()
            with (
                closing(prefetch(chunks, depth=2)) as chunks_ahead,
                BackgroundCalls(write_batch, depth=4) as writes,
            ):
                summ = propagate_stream(
                    prop,
                    state0,
                    P0,
                    chunks_ahead,
                    t0_ns,
                    t1_ns,
                    every=args.every,
                    at_ns=at_ns,
                    covariance=covariance,
                    on_output=on_output,
                    progress=bar.update,
                    fraction_at=fraction_from_marks(marks, t0_ns, first_ns),
                    block=_BLOCK,
                    path=stream.path,
                )
            bar.close()
            if cov is not None:
                cov.close()
            if writer.n_rows == 0:
                raise InputError("no output rows (no --at time inside the propagated span)", file=args.at)
            if rr_log is not None:
                if truth_poses is not None:
                    truth_poses.upto(summ.t_end_ns)  # and the pose at or after the end
                rr_log.close()  # the .rrd is complete (footer written) before AtomicOutputs moves it
        except BaseException:
            bar.close()
            if cov is not None and not cov.closed:
                cov.abort()
            if rr_log is not None:
                with suppress(Exception):  # the original error is the one to report
                    rr_log.close()  # stop rerun's writer; AtomicOutputs removes the partial file
            raise

    if getattr(args, "summary_sink", None) is not None:  # eskf batch (eskf.cli_batch) collects the summary
        args.summary_sink(summ)
    if not quiet:
        P = summ.final_P
        sig_p = np.sqrt(np.maximum(np.diag(P)[12:15], 0))
        sig_th = np.degrees(np.sqrt(np.maximum(np.diag(P)[0:3], 0)))
        skipped = summ.n_before + summ.n_after + counters.n_duplicates_dropped + counters.n_conflicts
        if summ.n_after:
            # reading stops at the end time: what follows in the file is neither counted nor checked
            after = f"after end: reading stopped at the end time, {summ.n_after} read past it"
            junk = "the rest of the file (and any trailing junk) not read"
        else:
            after = "after end 0"
            junk = summarize_junk(stream.junk)
        lines = [
            f"eskf: {fmt} stream {stream.path}; initial state from {init_src}",
            f"eskf: wrote {writer.n_rows} {args.format} rows to {args.out}"
            + (f" and covariances to {args.covariance}" if args.covariance else "")
            + (f" and {args.rrd}" if args.rrd else ""),
            f"eskf: samples used {summ.n_used}, skipped {skipped} (before start {summ.n_before}, "
            f"{after}, duplicates {counters.n_duplicates_dropped}"
            + (
                f", conflicts {counters.n_conflicts} (same stamp, different values; first at line "
                f"{counters.first_conflict_line}, the earlier sample kept)"
                if counters.n_conflicts
                else ""
            )
            + "); "
            f"{junk}; gaps {counters.n_gaps + summ.n_gaps}",
            f"eskf: span {_format_seconds(summ.t0_ns)} .. {_format_seconds(summ.t_end_ns)} s "
            f"({(summ.t_end_ns - summ.t0_ns) * 1e-9:.3f} s)",
            f"eskf: final 1-sigma position [{', '.join(f'{x:.4g}' for x in sig_p)}] m, "
            f"attitude [{', '.join(f'{x:.4g}' for x in sig_th)}] deg",
        ]
        if truth is not None and truth.p_G is not None and args.init_static is not None:
            lines.append(
                "eskf: final position error vs truth not computed: --init-static starts at p = 0 with "
                "yaw 0, not in the truth's frame"
            )
        elif truth is not None and truth.p_G is not None:
            reread = None
            if truth_is_init:  # a window of the --init file: read the rows around another time

                def reread(t_ns):
                    from eskf.io.initial_state import read_pose_or_state

                    return read_pose_or_state(args.init, near_ns=t_ns)

            lines.append(_final_error_line(truth, summ, in_truth, reread))
        lines.append(f"eskf: wall time {summ.wall_s:.2f} s")
        print("\n".join(lines), file=sys.stderr)
    return 0


_RRD_GEOMETRY_HZ = 5.0  # path points and 3σ ellipsoids of --rrd/--spawn per second of IMU time


def _truth_for_recording(truth):
    """The truth as the rerun logger's dict (``t_ns``, ``q_IG``, ``p_G``, ``v_G`` if known), or None."""
    import numpy as np

    if truth is None or truth.p_G is None or truth.q_IG is None:
        return None
    ok = np.isfinite(truth.q_IG).all(axis=1) & np.isfinite(truth.p_G).all(axis=1)
    if truth.v_G is not None:
        ok &= np.isfinite(truth.v_G).all(axis=1)
    if ok.all():
        tr = {"t_ns": truth.t_ns, "q_IG": truth.q_IG, "p_G": truth.p_G}
        if truth.v_G is not None:
            tr["v_G"] = truth.v_G
        return tr
    # NaN rows (a BROAD trial's occluded markers) are left out
    tr = {"t_ns": truth.t_ns[ok], "q_IG": truth.q_IG[ok], "p_G": truth.p_G[ok]}
    if truth.v_G is not None:
        tr["v_G"] = truth.v_G[ok]
    return tr if ok.any() else None


#: ``near_ns`` of :func:`eskf.io.initial_state.read_pose_or_state` for the last rows of a file.
_END_OF_FILE = 2**63 - 1


class _TruthPoses:
    """Hands a truth's poses to a recording over the propagated span only, block by block.

    The truth file usually spans the whole recording while a run may cover a few seconds of
    it: only the poses inside ``[t0, t]`` go to the recording, plus at most one on each side
    (the pose at or before ``t0``, the pose at or after the newest ``t``), so that the true
    path covers the estimate's span and the timeline is the run's.

    Parameters
    ----------
    log : eskf.viz.rerun_logger.RerunLogger
        The recording.
    truth : dict
        ``t_ns`` (M,) increasing, ``q_IG`` (M, 4), ``p_G`` (M, 3) (:func:`_truth_for_recording`).
    t0_ns : int
        Start of the propagation [ns].
    """

    def __init__(self, log, truth: dict, t0_ns: int) -> None:
        import numpy as np

        self.log = log
        self.truth = truth
        self.next = max(int(np.searchsorted(truth["t_ns"], t0_ns, "right")) - 1, 0)

    def upto(self, t_ns: int) -> None:
        """Log the poses not yet logged up to the first one at or after ``t_ns`` [ns]."""
        import numpy as np

        t = self.truth["t_ns"]
        stop = min(int(np.searchsorted(t, t_ns, "left")) + 1, t.shape[0])
        if stop > self.next:
            sl = slice(self.next, stop)
            self.log.log_truth_states(t[sl], self.truth["q_IG"][sl], self.truth["p_G"][sl])
            self.next = stop


class _LastRowInTruth:
    """The newest output row (time [ns], position [m]) inside the truth's time span.

    Fed the output rows in time order (:meth:`see`); ``t_ns`` is None while no row was inside.
    The span is ``[truth.t_ns[0], truth.t_ns[-1]]``: the file's first and last stamps, also
    for a window of the ``--init`` file read around the end of the run.
    """

    def __init__(self, truth) -> None:
        self.t_first = int(truth.t_ns[0])
        self.t_last = int(truth.t_ns[-1])
        self.t_ns: int | None = None
        self.p_G = None

    def see(self, t_ns, p_G) -> None:
        import numpy as np

        k = int(np.searchsorted(t_ns, self.t_last, "right")) - 1
        if k >= 0 and t_ns[k] >= self.t_first:
            self.t_ns, self.p_G = int(t_ns[k]), np.array(p_G[k], dtype=float)


def _final_error(truth, t_ns: int, p_G) -> float:
    """``|p_truth(t_ns) - p_G|`` [m], the truth's position interpolated linearly at ``t_ns``."""
    import numpy as np

    p = np.array([np.interp(t_ns, truth.t_ns, truth.p_G[:, i]) for i in range(3)])
    return float(np.linalg.norm(p - np.asarray(p_G, dtype=float)))


def _final_error_line(truth, summ, in_truth: _LastRowInTruth, reread=None) -> str:
    """The summary line of the final position error against the truth.

    At the end of the run when the truth covers it; when the run ends after the truth, at the
    last output row the truth covers, and the line says so (where the truth ends, how long
    before the end of the run); when no output row is inside the truth, why there is no error.

    Parameters
    ----------
    truth : StateTrajectory
        The truth (positions), the whole file or, with ``reread``, a window of it
        (:func:`~eskf.io.initial_state.read_pose_or_state` with ``near_ns``: the first row,
        the rows around one time, the last rows if that time is past the file).
    summ : StreamSummary
        The run (``t0_ns``, ``t_end_ns``, ``final_state``).
    in_truth : _LastRowInTruth
        The last output row inside the truth's span.
    reread : callable, optional
        ``reread(t_ns) -> StateTrajectory``: the window around ``t_ns``, used when ``truth``
        is a window whose consecutive rows do not bracket the time of the error.
    """
    import numpy as np

    t_end = summ.t_end_ns
    t_first, t_last = int(truth.t_ns[0]), int(truth.t_ns[-1])
    if t_first <= t_end <= t_last:
        t_ref, p_ref, where = t_end, summ.final_state.p, ""
    elif in_truth.t_ns is not None:
        t_ref, p_ref = in_truth.t_ns, in_truth.p_G
        where = (
            f" at {_format_seconds(t_ref)} s, the last output row inside the truth: the truth ends "
            f"at {_format_seconds(t_last)} s, {(t_end - t_last) * 1e-9:.3f} s before the end of the "
            f"run ({_format_seconds(t_end)} s)"
        )
    else:
        return (
            f"eskf: final position error vs truth not computed: the truth ({_format_seconds(t_first)}"
            f" .. {_format_seconds(t_last)} s) covers no output row of the run "
            f"({_format_seconds(summ.t0_ns)} .. {_format_seconds(t_end)} s)"
        )
    # a window: only its rows from the second on are consecutive rows of the file
    if reread is not None and not (truth.t_ns.shape[0] >= 2 and truth.t_ns[1] <= t_ref <= t_last):
        truth = reread(t_ref)
    err = _final_error(truth, t_ref, p_ref)
    if not np.isfinite(err):  # NaN truth rows around t_ref (occluded markers, BROAD)
        return (
            f"eskf: final position error vs truth not computed: the truth has no valid position "
            f"at {_format_seconds(t_ref)} s (missing or occluded rows)"
        )
    return f"eskf: final position error vs truth {err:.4g} m{where}"


TRAJECTORY_KINDS = ("figure8", "circle", "static", "rotation")


_MAX_SIM_SAMPLES = 1e8  # eskf simulate: 5.8 days at 200 Hz


def cmd_simulate(args) -> int:
    import math
    import shutil
    import tempfile

    import numpy as np

    from eskf.config import load_config
    from eskf.errors import InputError
    from eskf.io.euroc import EUROC_IMU_HEADER, EUROC_STATE_HEADER

    if not (args.duration > 0 and math.isfinite(args.duration)):
        raise _UsageError("--duration: expected a positive number of seconds")
    if not (0 < args.rate <= 100_000):
        raise _UsageError("--rate: expected a rate in Hz in (0, 100000]")
    if args.duration * args.rate > _MAX_SIM_SAMPLES:
        raise _UsageError(
            f"--duration x --rate = {args.duration * args.rate:.3g} samples; expected at most "
            f"{_MAX_SIM_SAMPLES:.0e} (files of ~10 GB)"
        )
    for flag in ("lat", "lon", "height"):
        if not math.isfinite(getattr(args, flag)):
            raise _UsageError(f"--{flag}: expected a finite number")
    out = Path(args.out)
    if out.is_symlink():  # an output that is a link: its target is the output (the link is kept)
        out = Path(os.path.realpath(out))
    if out.exists() and not args.force:
        raise InputError("output directory exists; use --force to replace it", file=args.out)
    if out.exists() and not out.is_dir():
        raise InputError("output path exists and is not a directory", file=args.out)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"parent directory {parent} does not exist", file=args.out)

    from eskf import simulate as sim

    cfg = load_config(args.config) if args.config else None
    frame = cfg.frame() if cfg is not None else None
    if frame is None:
        from eskf.frames import LocalFrame

        frame = LocalFrame()
    noise = None if (cfg is None or args.noiseless) else cfg.noise()
    kinds = {
        "figure8": lambda: sim.FigureEightTrajectory(),
        "circle": lambda: sim.CircleTrajectory(),
        "static": lambda: sim.StaticTrajectory(),
        "rotation": lambda: sim.ConstantRotationTrajectory(),
    }
    traj = kinds[args.trajectory]()
    if cfg is not None and cfg.model.frame in ("ecef", "inertial"):
        # the analytic trajectory is local ENU motion placed at a geodetic origin
        traj = sim.EcefTrajectory(traj, lat_deg=args.lat, lon_deg=args.lon, height=args.height)
    ic = cfg.initial_state if cfg is not None else None
    _collector_after_startup()
    rec = sim.simulate_imu(
        traj,
        frame,
        rate_hz=args.rate,
        duration=args.duration,
        noise=noise,
        rng=np.random.default_rng(args.seed),
        bg0=None if ic is None else np.array(ic.gyro_bias),
        ba0=None if ic is None else np.array(ic.accel_bias),
        t0=0.0,
    )
    t0_ns = _parse_time_arg(args.t0, None, "--t0") if args.t0 else 0
    t_ns = t0_ns + np.rint(rec.t * 1e9).astype(np.int64)
    from eskf.errors import OutputError
    from eskf.io._atomic import deferred_signals

    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    except OSError as exc:
        raise OutputError(f"cannot write the output directory: {exc.strerror}", file=args.out) from None
    trash = None
    try:
        with open(tmp / "imu0.csv", "w", encoding="utf-8", newline="\n") as fh:
            fh.write(EUROC_IMU_HEADER + "\n")
            for k in range(t_ns.size):
                w, a = rec.omega_m[k], rec.accel_m[k]
                fh.write(
                    f"{int(t_ns[k])},{w[0]:.12g},{w[1]:.12g},{w[2]:.12g},{a[0]:.12g},{a[1]:.12g},{a[2]:.12g}\n"
                )
        tr = rec.truth
        with open(tmp / "groundtruth.csv", "w", encoding="utf-8", newline="\n") as fh:
            fh.write(EUROC_STATE_HEADER + "\n")
            for k in range(t_ns.size):
                vals = np.concatenate([tr.p[k], tr.q[k, [3, 0, 1, 2]], tr.v[k], tr.bg[k], tr.ba[k]])
                fh.write(f"{int(t_ns[k])}," + ",".join(f"{x:.12g}" for x in vals) + "\n")
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)
        for f in tmp.iterdir():
            os.chmod(f, 0o666 & ~mask)
        with deferred_signals():  # all or nothing: a signal now is handled after the move
            if out.exists():
                trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=parent))
                os.replace(out, trash / out.name)
            os.replace(tmp, out)
            args._committed.append(str(args.out))
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write the output directory: {exc.strerror or exc}; nothing written", file=args.out) from None
        raise
    if trash is not None:
        shutil.rmtree(trash, ignore_errors=True)
    if not args.quiet:
        print(
            f"eskf: wrote {t_ns.size} samples ({args.duration:g} s at {args.rate:g} Hz, {args.trajectory}, "
            f"{'noisy' if noise is not None else 'noiseless'}, seed {args.seed}) to {out}/imu0.csv and "
            f"{out}/groundtruth.csv",
            file=sys.stderr,
        )
    return 0


# ---------------------------------------------------------------------------- parser
def _add_input_flags(p) -> None:
    g = p.add_argument_group("input format (override the config's input section)")
    g.add_argument("--input-format", choices=("auto", "euroc", "csv", "rosbag", "broad"), help="file format (default: auto)")
    g.add_argument("--columns", help="generic CSV: 7 names or 0-based indices t,wx,wy,wz,ax,ay,az")
    g.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="generic CSV time unit")
    g.add_argument("--gyro-unit", choices=("rad/s", "deg/s"), help="generic CSV rate unit")
    g.add_argument("--accel-unit", choices=("m/s^2", "g"), help="generic CSV acceleration unit")
    g.add_argument("--delimiter", help="generic CSV separator: ',', '\\t', ';' or whitespace")
    g.add_argument("--topic", help="ROS bag: sensor_msgs/Imu topic (default: the only one)")


def build_parser() -> argparse.ArgumentParser:
    """The ``eskf`` argument parser."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks and debug logs")
    common.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS, help="no progress bar or summary")

    parser = argparse.ArgumentParser(
        prog="eskf",
        description="IMU propagation core of an MSCKF-style error-state Kalman filter: propagate "
        "recorded IMU streams with covariance, inspect recordings, simulate, check configs.",
        epilog=EPILOG_MAIN,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        parents=[common],
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "propagate",
        parents=[common],
        help="propagate a recorded IMU stream; write trajectory and covariance",
        description="Propagate nominal state and error covariance over a recorded IMU stream.",
        epilog=EPILOG_PROPAGATE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("imu_file", metavar="IMU_FILE", help="EuRoC CSV, generic CSV/TSV, ROS1/ROS2 bag or BROAD .mat")
    p.add_argument("--config", "-c", required=True, metavar="CONFIG", help="YAML configuration (or a Kalibr imu.yaml)")
    ini = p.add_mutually_exclusive_group()
    ini.add_argument("--init", metavar="INIT_FILE", help="EuRoC ground-truth state CSV, TUM pose file or BROAD .mat (optical reference)")
    ini.add_argument(
        "--init-static", nargs="?", const=2.0, type=float, metavar="SECONDS",
        help="static alignment over the first SECONDS (default 2) from the start",
    )
    ini2 = p.add_argument_group("biases with --init (a pose file has none)")
    ini2.add_argument(
        "--biases-from-static", nargs="?", const=2.0, type=float, metavar="SECONDS",
        help="estimate both biases from SECONDS (default 2) of static IMU samples, their attitude from the "
        "--init file; reports the values and their 1-sigma, fails if the segment moves",
    )
    ini2.add_argument(
        "--static-from", metavar="T", help="start of that segment [s] ('+S': after the first sample; "
        "default: the first time both the IMU and the --init file cover)",
    )
    p.add_argument("--from", dest="t_from", metavar="T0", help="start time [s] on the recording clock ('+S': after the first sample)")
    p.add_argument("--to", metavar="T1", help="end time [s] on the recording clock ('+S': S seconds after the start)")
    p.add_argument("--out", "-o", required=True, metavar="TRAJ", help="trajectory output file")
    p.add_argument("--format", "-f", choices=("tum", "euroc", "csv"), default="tum", help="trajectory format (default tum)")
    p.add_argument("--covariance", metavar="COV.npz", help="also write time stamps and covariances (NPZ)")
    p.add_argument("--covariance-kind", choices=("full", "diag"), default="full", help="NPZ content: full 15x15 (default) or diagonal")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--every", type=int, default=1, metavar="N", help="output every N-th sample (default 1)")
    out.add_argument("--at", metavar="FILE", help="output at the time stamps of FILE (first column; s, or integer ns)")
    p.add_argument("--rrd", metavar="OUT.rrd",
                   help="write a rerun recording while propagating (needs rerun-sdk): complete time series, "
                        "poses at 30 Hz after the first 12,000 samples, path and 3σ ellipsoids at 5 Hz")
    p.add_argument("--spawn", action="store_true", help="open a rerun viewer")
    p.add_argument("--truth", metavar="FILE", help="ground truth (TUM, EuRoC state CSV or BROAD .mat) for the summary and rerun")
    _add_input_flags(p)
    p.set_defaults(func=cmd_propagate)

    p = sub.add_parser(
        "info",
        parents=[common],
        help="diagnostics of an IMU recording",
        description="Sample count, duration, rate, gaps, duplicates, non-monotonic stamps, NaN/Inf, "
        "junk rows, saturation, static segments and a units guess.",
        epilog="examples:\n  eskf info MH_01/imu0.csv\n  eskf info sensor_data.csv --config configs/xio.yaml\n  eskf info test1.bag --topic /imu/data",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("imu_file", metavar="IMU_FILE")
    p.add_argument("--config", "-c", metavar="CONFIG", help="configuration whose input section describes the file")
    _add_input_flags(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser(
        "simulate",
        parents=[common],
        help="write a synthetic EuRoC-format recording and its ground truth",
        description="Simulate an IMU on an analytic trajectory (eskf.simulate) and write OUT/imu0.csv "
        "(EuRoC IMU CSV, integer ns) and OUT/groundtruth.csv (EuRoC ground-truth state CSV). "
        "Noise and frame come from --config (noiseless without one). The directory is written "
        "atomically.",
        epilog="examples:\n  eskf simulate --config configs/sim_figure8.yaml --duration 60 --out sim_figure8\n"
        "  eskf propagate sim_figure8/imu0.csv --config configs/sim_figure8.yaml "
        "--init sim_figure8/groundtruth.csv --out est.txt",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--trajectory", "-t", choices=TRAJECTORY_KINDS, default="figure8", help="trajectory kind (default figure8)")
    p.add_argument("--duration", type=float, default=30.0, help="seconds (default 30)")
    p.add_argument("--rate", type=float, default=200.0, help="sample rate [Hz] (default 200)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--config", "-c", metavar="CONFIG", help="noise densities, frame, initial biases")
    p.add_argument("--noiseless", action="store_true", help="ignore the config's noise")
    p.add_argument("--t0", metavar="SECONDS", help="time of the first sample [s] (default 0)")
    p.add_argument("--lat", type=float, default=47.0, help="ecef/inertial configs: origin latitude [deg] (default 47)")
    p.add_argument("--lon", type=float, default=8.0, help="ecef/inertial configs: origin longitude [deg] (default 8)")
    p.add_argument("--height", type=float, default=400.0, help="ecef/inertial configs: origin height [m] (default 400)")
    p.add_argument("--out", "-o", required=True, metavar="DIR", help="output directory")
    p.add_argument("--force", action="store_true", help="replace an existing output directory")
    p.set_defaults(func=cmd_simulate)

    from eskf import cli_batch  # light: dask is imported by the command only

    cli_batch.add_parser(sub, common)

    p = sub.add_parser("config", parents=[common], help="configuration tools")
    csub = p.add_subparsers(dest="config_command", metavar="SUBCOMMAND")
    c = csub.add_parser(
        "check",
        parents=[common],
        help="validate a configuration and print it resolved",
        epilog="example:\n  eskf config check configs/euroc.yaml",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("config", metavar="CONFIG")
    c.set_defaults(func=cmd_config_check)
    p.set_defaults(func=None, _parser=p)

    from eskf.cli_allan import add_parser as add_allan_parser

    add_allan_parser(sub, common, _add_input_flags)
    return parser


def _setup_logging(debug: bool, quiet: bool) -> logging.Handler:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("eskf: %(levelname)s: %(message)s"))
    logger = logging.getLogger("eskf")
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if debug else (logging.ERROR if quiet else logging.WARNING))
    logger.propagate = False
    return handler


def console_main() -> int:
    """Entry point of the ``eskf`` command: :func:`main` with the cyclic garbage collector off.

    Start-up (numpy, numba and its registries) allocates about a million long-lived objects; the
    collections they trigger and the interpreter's full collection at exit cost ~0.2-0.35 s of CPU,
    a sixth of an hour-long ``eskf propagate`` (~1.6 s). So the collector is off during start-up;
    :func:`_collector_after_startup` then freezes the start-up objects (``gc.freeze``: later
    collections skip them) and turns it back on for the run, and everything is frozen again before
    the process exits. In-process callers of :func:`main` (tests, notebooks) keep their collector.
    """
    import gc

    gc.disable()
    try:
        return main()
    finally:
        gc.freeze()


def _collector_after_startup() -> None:
    """Under :func:`console_main` (collector off): freeze the start-up objects, collector back on.

    Called once a command has loaded what it needs, before its main loop: a long run must not
    depend on creating no reference cycles (an hour measured the same peak RSS either way), and
    with the start-up objects frozen its collections cost next to nothing.
    """
    import gc

    if not gc.isenabled():
        gc.freeze()
        gc.enable()


def main(argv=None) -> int:
    """Run the CLI; returns the exit code (0 ok, 2 input/usage error, 1 internal error)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or usage error (2)
        return int(exc.code) if isinstance(exc.code, int) else 2
    debug = getattr(args, "debug", False)
    quiet = getattr(args, "quiet", False)
    args.debug, args.quiet = debug, quiet
    if getattr(args, "func", None) is None:
        (getattr(args, "_parser", None) or parser).print_help(sys.stderr)
        return 2
    handler = _setup_logging(debug, quiet)
    args._committed = []  # outputs moved into place (for the message of an interrupted run)
    old_handlers = _install_signal_handlers()
    try:
        from eskf.errors import EskfError

        try:
            return int(args.func(args) or 0)
        except _UsageError as exc:
            print(f"eskf: error: {exc}", file=sys.stderr)
            return 2
        except EskfError as exc:
            if debug:
                import traceback

                traceback.print_exc()
            from eskf.errors import ConfigErrors

            if isinstance(exc, ConfigErrors):  # one line per error of the file
                lines = str(exc).splitlines()
            else:  # one line (a library's multi-line message joined)
                lines = [" ".join(part.strip() for part in str(exc).splitlines() if part.strip())]
            for line in lines:
                print(f"eskf: error: {line}", file=sys.stderr)
            if args._committed:  # e.g. the summary's truth read failed after the commit
                print(f"eskf: note: the outputs were complete on disk before this error: {', '.join(args._committed)}",
                      file=sys.stderr)
            return 2
        except KeyboardInterrupt as exc:
            msg, code = _interrupted_message(exc, args._committed)
            try:
                print(msg, file=sys.stderr)
            except OSError:  # SIGHUP: the terminal may be gone
                pass
            return code
        except BrokenPipeError:
            return 1
        except OSError as exc:
            # what AtomicOutputs did not map (e.g. a read error of an input): a clear line, exit 2
            if debug:
                import traceback

                traceback.print_exc()
            import re

            name = re.sub(r"(^|/)\.([^/]+)\.[^./]+\.tmp$", r"\1\2", str(exc.filename)) if exc.filename else ""
            where = f"{name}: " if name else ""  # the output's name, never its hidden temporary
            print(f"eskf: error: {where}{exc.strerror or exc}", file=sys.stderr)
            return 2
        except Exception as exc:
            if debug:
                import traceback

                traceback.print_exc()
            msg = str(exc).splitlines()[0] if str(exc) else ""
            print(f"eskf: internal error: {type(exc).__name__}: {msg} (use --debug for a traceback)", file=sys.stderr)
            return 1
    finally:
        _restore_signal_handlers(old_handlers)
        logging.getLogger("eskf").removeHandler(handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
