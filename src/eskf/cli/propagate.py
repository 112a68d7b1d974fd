"""``eskf propagate``: a recorded IMU stream to a trajectory, covariances and a rerun recording.

Argument handling and output plumbing only: the stream is read by :mod:`eskf.io`, propagated by
:func:`eskf.io.pipeline.propagate_stream`, the initial state comes from :mod:`eskf.io.initial_state`
and :mod:`eskf.alignment` (static alignment, bias estimates).
"""

from __future__ import annotations

import argparse
import os
import sys

from ._common import (
    ProgressBar,
    _add_input_flags,
    _first_sample_ns,
    _format_seconds,
    _open_stream,
    _parse_time_arg,
    _read_times,
    _UsageError,
    log,
)
from ._startup import _collector_after_startup, _import_numba_without_blas_probe
from ._truth import (
    _END_OF_FILE,
    _final_error_line,
    _LastRowInTruth,
    _truth_for_recording,
    _TruthPoses,
)

__all__ = ["add_parser", "cmd_propagate"]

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
        pose_motion,
        static_segment,
    )
    from eskf.errors import InputError
    from eskf.io.initial_state import first_time_ns, interpolate_state, read_pose_or_state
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
    rot, travel = pose_motion([p.q_IG for p in poses], [p.p_G for p in poses])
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

def cmd_propagate(args) -> int:
    """``eskf propagate``: with a one-line notice when numba compiles a kernel (not with --quiet)."""
    _import_numba_without_blas_probe()  # before the notice imports numba
    if args.quiet:
        return _cmd_propagate(args)
    from eskf._jit_notice import CompileNotice

    with CompileNotice():
        return _cmd_propagate(args)


def _cmd_propagate(args) -> int:
    """``eskf propagate`` step by step; each step is one of the functions below."""
    _import_numba_without_blas_probe()
    rerun_mod = _check_options(args)
    _check_files(args)
    cfg, prop = _load_config(args)
    from eskf._warmup import compile_in_parallel

    compile_in_parallel(prop)  # a cold numba cache: compile on two cores (eskf._warmup)
    stream, fmt, time_unit = _open_stream(args.imu_file, cfg, args, strict=True)
    t0_ns, t1_ns, first_ns = _time_span(args, stream)
    state0, init_src, truth, bias_est = _initial_state(args, cfg, stream, t0_ns, time_unit)
    truth, truth_is_init = _summary_truth(args, truth, rerun_mod is not None, t1_ns)
    P0 = _initial_covariance(cfg, bias_est, args.quiet)
    at_ns = _read_times(args.at) if args.at else None
    run = _propagate_to_outputs(args, cfg, prop, stream, time_unit, state0, P0, (t0_ns, t1_ns, first_ns),
                                at_ns, truth, rerun_mod)  # fmt: skip
    if getattr(args, "summary_sink", None) is not None:  # eskf batch (eskf.cli.batch) collects the summary
        args.summary_sink(run.summary)
    if not args.quiet:
        print("\n".join(_summary_lines(args, fmt, stream, init_src, run, truth, truth_is_init)), file=sys.stderr)
    return 0


def _check_options(args):
    """Combinations argparse cannot express (exit 2); the rerun adapter module if one is asked for."""
    from eskf.errors import InputError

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
        return None
    import importlib

    try:
        return importlib.import_module("eskf.viz.rerun_logger")
    except ImportError as exc:
        raise InputError(f"--rrd/--spawn need eskf.viz.rerun_logger and rerun-sdk ({exc})") from None


def _check_files(args) -> None:
    """Outputs distinct from the inputs (and from each other); every input exists."""
    from eskf.errors import InputError
    from eskf.io._atomic import check_outputs_distinct

    inputs = [args.imu_file, args.config, args.init, args.at, args.truth]
    check_outputs_distinct([args.out, args.covariance, args.rrd], inputs)
    for p in inputs:
        if p is not None and not os.path.exists(p):
            raise InputError("file not found", file=p)


def _load_config(args):
    """The configuration and its propagator (a value the core rejects is a configuration error)."""
    from eskf.config import load_config
    from eskf.errors import ConfigError

    cfg = load_config(args.config)
    try:
        return cfg, cfg.propagator()
    except ValueError as exc:
        raise ConfigError("<config>", str(exc), file=args.config) from None


def _time_span(args, stream) -> tuple[int, int | None, int]:
    """``(t0_ns, t1_ns or None, first sample ns)`` from ``--from``/``--to``, the init file, the stream."""
    from eskf.errors import InputError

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
        raise _UsageError(f"--to {_format_seconds(t1_ns)} s is not after the start {_format_seconds(t0_ns)} s")
    if first_ns is None:
        first_ns = _first_sample_ns(stream)
    if t0_ns < first_ns:
        raise InputError(
            f"start time {_format_seconds(t0_ns)} s is before the first IMU sample "
            f"({_format_seconds(first_ns)} s); expected a start inside the stream",
            file=stream.path,
        )
    return t0_ns, t1_ns, first_ns


def _summary_truth(args, init_window, recording: bool, t1_ns):
    """The truth of the summary and the recording, and whether it is a window of ``--init``.

    ``--truth`` wins; else the ``--init`` file is the truth: the whole file for a recording, for
    the summary only its rows around the end of the run (streamed, bounded memory), read now so
    that the run knows where the truth ends. ``init_window``: the rows around t0 already read.
    """
    from eskf.io.initial_state import read_pose_or_state

    if args.truth:
        return read_pose_or_state(args.truth), False
    if init_window is None:
        return None, False
    if recording:
        return read_pose_or_state(args.init), False
    if not args.quiet:
        return read_pose_or_state(args.init, near_ns=t1_ns if t1_ns is not None else _END_OF_FILE), True
    return init_window, True


def _initial_covariance(cfg, bias_est, quiet: bool):
    """P₀ of the configuration; the σ of biases estimated from a static segment replace its own."""
    import numpy as np

    P0 = cfg.initial_covariance()
    if bias_est is not None:
        P0[3:6, 3:6] = np.diag(bias_est.bg_sigma**2)
        P0[9:12, 9:12] = np.diag(bias_est.ba_sigma**2)
        if not quiet:
            print(f"eskf: biases from static segment: {bias_est.describe()}", file=sys.stderr)
    return P0


class _Run:
    """What the summary needs of a finished run."""

    def __init__(self, summary, n_rows: int, counters, in_truth) -> None:
        self.summary, self.n_rows, self.counters, self.in_truth = summary, n_rows, counters, in_truth


def _open_recording(rerun_mod, args, outs, truth, t0_ns):
    """The rerun logger of ``--rrd``/``--spawn`` (or None), the truth as its dict, its pose feeder.

    The recording is written while propagating, block by block (bounded memory; rerun's writer
    threads run alongside the propagation).
    """
    if rerun_mod is None:
        return None, None, None
    tr = _truth_for_recording(truth)
    rr_log = rerun_mod.RerunLogger(
        path=str(outs.path(args.rrd)) if args.rrd else None,
        spawn=args.spawn,
        blueprint=rerun_mod.make_blueprint(with_truth=tr is not None, with_velocity_error=tr is not None and "v_G" in tr),
        geometry_rate_hz=_RRD_GEOMETRY_HZ,
    )
    truth_poses = _TruthPoses(rr_log, tr, t0_ns) if tr is not None else None  # over the propagated span only
    return rr_log, tr, truth_poses


def _validated_chunks(stream, cfg, time_unit, counters, marks: list):
    """The stream's chunks, checked (eskf.io.validate); ``marks`` collects ``(time of a chunk's
    last sample, reader's fraction of the file after it)``: the progress bar's position without
    ``--to`` (the reader runs ahead of the propagation)."""
    from eskf.io.validate import validate_chunks

    def marked(chunks):
        for ch in chunks:
            if len(ch):
                marks.append((int(ch.t_ns[-1]), float(stream.progress)))
            yield ch

    return validate_chunks(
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


def _propagate_to_outputs(args, cfg, prop, stream, time_unit, state0, P0, span, at_ns, truth, rerun_mod) -> _Run:
    """Propagate the stream and write every output atomically (all or nothing).

    Reading and parsing (ahead) and formatting and writing (behind) run in two worker threads,
    overlapping with the propagation (compiled code on all three releases the GIL); order, errors
    (file and line) and bounded memory are kept (eskf.io._background). BLAS: the propagator
    limits it to one thread around the numpy reference loop; the compiled paths use none.
    """
    from contextlib import closing, suppress

    from eskf.errors import InputError
    from eskf.io._atomic import AtomicOutputs
    from eskf.io._background import BackgroundCalls, prefetch
    from eskf.io.pipeline import fraction_from_marks, propagate_stream
    from eskf.io.validate import StreamCounters
    from eskf.io.writers import CovarianceWriter, TrajectoryWriter

    t0_ns, t1_ns, first_ns = span
    bar = ProgressBar(enabled=not args.quiet)
    counters = StreamCounters()
    # the last output row inside the truth's span: the final error when the run outlasts the truth
    in_truth = _LastRowInTruth(truth) if truth is not None and truth.p_G is not None else None
    with AtomicOutputs(committed=args._committed) as outs:
        fh = outs.open(args.out, "w", encoding="utf-8", newline="\n")
        writer = TrajectoryWriter(fh, args.format, direct=True)  # utf-8, newline="\n"
        cov = CovarianceWriter(outs.path(args.covariance), kind=args.covariance_kind) if args.covariance else None
        rr_log = None
        try:
            rr_log, tr, truth_poses = _open_recording(rerun_mod, args, outs, truth, t0_ns)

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

            marks: list = []
            chunks = _validated_chunks(stream, cfg, time_unit, counters, marks)
            if args.covariance and args.covariance_kind == "full":
                covariance = "full"
            else:  # the position blocks for the recording's rotated 3σ ellipsoids
                covariance = "pp" if rr_log is not None else "diag"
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
                    on_output=writes.submit,  # the batch's arrays are not reused by the pipeline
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
    return _Run(summ, writer.n_rows, counters, in_truth)


def _summary_lines(args, fmt, stream, init_src, run: _Run, truth, truth_is_init) -> list[str]:
    """The summary on stderr: inputs, outputs, samples, span, final σ, error against the truth."""
    import numpy as np

    from eskf.io._text import summarize_junk

    summ, counters = run.summary, run.counters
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
        f"eskf: wrote {run.n_rows} {args.format} rows to {args.out}"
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

        lines.append(_final_error_line(truth, summ, run.in_truth, reread))
    lines.append(f"eskf: wall time {summ.wall_s:.2f} s")
    return lines


_RRD_GEOMETRY_HZ = 5.0  # path points and 3σ ellipsoids of --rrd/--spawn per second of IMU time


def add_parser(sub, common) -> None:
    """Register ``propagate`` on the sub-command parsers ``sub`` of :func:`eskf.cli.build_parser`."""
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
