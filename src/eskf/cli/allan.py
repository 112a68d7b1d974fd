"""``eskf allan``: identify the IMU noise densities of a static recording (Allan deviation).

Reads the recording with the readers and input options of ``eskf propagate``, checks that the
chosen span is static (the ``--init-static`` check of :func:`eskf.io.initial_state.static_alignment`,
window by window, so that a motion is reported with its time), identifies every axis
(:mod:`eskf.allan`) and writes a Kalibr ``imu.yaml`` that ``eskf config check`` and
``eskf propagate --config`` read as it is. Exit code 2 (one line on stderr naming the file) for bad
input, a moving span, a record too short, or a random walk that the record cannot identify
(unless ``--allow-unidentified``).
"""

from __future__ import annotations

import argparse
import os
import sys

from ._common import _add_input_flags

__all__ = ["add_parser", "cmd_allan"]

EPILOG = """\
what it does: overlapping Allan deviation per axis (allantools) with 1-sigma confidence intervals;
  a weighted least-squares fit of AVAR = 3Q^2/tau^2 + N^2/tau + (2ln2/pi)B^2 + K^2 tau/3 + R^2 tau^2/2
  (quantisation, white noise, bias instability, random walk, rate ramp) in the variance domain.
  N (noise density) is the -1/2 line at tau = 1 s, K (random walk) the +1/2 line at tau = 3 s;
  the written value is the maximum over the three axes (comments: per-axis values, 95 % intervals).
random walk: identified only if its +1/2 slope dominates at some tau with >= 10 clusters; else exit 2
  naming the record length needed, or, with --allow-unidentified, the upper bound the record allows
  is written, marked NOT IDENTIFIED. A bias random walk typically needs hours of static data.
static check: every 1 s window (half-overlapping), and the whole span, must pass the --init-static limits
  (initial_state.static_max_gyro_std / static_max_accel_std of --config; defaults 0.05 rad/s, 0.3 m/s^2).

examples:
  eskf allan static_3h.csv --out imu.yaml --plot allan.png
  eskf allan MH_01/imu0.csv --from 1403636601.8 --to +8 --out imu.yaml --allow-unidentified
  eskf config check imu.yaml
"""

_STATIC_WINDOW_S = 1.0  # the static check's window [s]


def add_parser(sub, common) -> None:
    """Register ``allan`` on the sub-command parsers ``sub`` of :func:`eskf.cli.build_parser`."""
    p = sub.add_parser(
        "allan",
        parents=[common],
        help="identify noise densities from a static recording (Allan deviation); write a Kalibr imu.yaml",
        description="Allan-deviation noise identification of a static IMU recording; writes a Kalibr "
        "imu.yaml (gyroscope/accelerometer noise density and random walk, update_rate).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("imu_file", metavar="IMU_FILE", help="EuRoC CSV, generic CSV/TSV, ROS1/ROS2 bag or BROAD .mat")
    p.add_argument("--out", "-o", required=True, metavar="IMU.yaml", help="Kalibr imu.yaml to write")
    p.add_argument("--plot", metavar="ALLAN.png", help="also write the Allan-deviation plot (needs matplotlib)")
    p.add_argument("--from", dest="t_from", metavar="T0", help="start time [s] on the recording clock ('+S': after the first sample)")
    p.add_argument("--to", metavar="T1", help="end time [s] on the recording clock ('+S': S seconds after the start)")
    p.add_argument("--config", "-c", metavar="CONFIG", help="configuration whose input section and static limits apply")
    p.add_argument(
        "--allow-unidentified", action="store_true",
        help="write the file although a random walk is not identified (its upper bound, marked NOT IDENTIFIED)",
    )
    _add_input_flags(p)
    p.set_defaults(func=cmd_allan)


def _read_span(stream, t0_ns, t1_ns, duplicates, time_unit):
    from eskf.io._common import concat_chunks
    from eskf.io.validate import validate_chunks

    parts = []
    for ch in validate_chunks(stream.chunks(8192), stream.path, duplicates=duplicates, time_unit=time_unit):
        sel = ch.t_ns >= t0_ns
        if t1_ns is not None:
            sel &= ch.t_ns <= t1_ns
        if sel.any():
            parts.append(ch.slice(sel))
        if t1_ns is not None and ch.t_ns[-1] > t1_ns:
            break
    return concat_chunks(parts)


def _check_uniform(seg, path):
    """Median rate [Hz]; a step over 1.5 sample intervals is an error naming its time and line."""
    import numpy as np

    from eskf.errors import InputError
    from eskf.io._common import ns_to_seconds_str

    dt = np.diff(seg.t_ns)
    med = float(np.median(dt))
    bad = np.flatnonzero(dt > 1.5 * med)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"gap of {dt[k] * 1e-9:.4g} s after {ns_to_seconds_str(int(seg.t_ns[k]), 6)} s "
            f"(median interval {med * 1e-9:.4g} s); the Allan deviation needs equally spaced samples: "
            "choose a span without gaps (--from/--to)",
            file=path,
            line=int(seg.line[k + 1]),
        )
    return 1e9 / med


def _check_static(seg, path, max_gyro_std, max_accel_std, rate_hz):
    """The --init-static check of every (half-overlapping) window and of the whole span.

    Raises the check's :class:`~eskf.errors.InputError` (:func:`eskf.io.initial_state.static_alignment`),
    which names the window's times and lines. The windows' standard deviations are screened in one
    vectorised pass (two half-windows combine exactly); the check itself runs on every window the
    screen flags, on the tail, and on the whole span — so an hour costs milliseconds, not seconds.
    """
    import numpy as np

    from eskf.io.initial_state import static_alignment

    g = (0.0, 0.0, -9.81)  # only roll/pitch depend on it; the check does not

    def check(win):
        if len(win) >= 2:
            static_alignment(win, g, max_gyro_std=max_gyro_std, max_accel_std=max_accel_std, path=path)

    # half-overlapping windows of w = 2h samples: a window straddles every start or stop of a
    # motion, whose step in the mean shows in that window's standard deviation
    h = max(int(round(_STATIC_WINDOW_S * rate_hz / 2)), 1)
    n = len(seg)
    nb = n // h
    if nb >= 2:
        x = np.concatenate([seg.omega[: nb * h], seg.accel[: nb * h]], axis=1).reshape(nb, h, 6)
        m, v = x.mean(axis=1), x.var(axis=1)
        var_w = 0.5 * (v[:-1] + v[1:]) + (0.5 * (m[:-1] - m[1:])) ** 2  # exact, population variance
        limit = np.array([max_gyro_std] * 3 + [max_accel_std] * 3)
        for k in np.flatnonzero((np.sqrt(var_w) > limit * (1 - 1e-9)).any(axis=1)):
            check(seg.slice(slice(k * h, (k + 2) * h)))
    check(seg.slice(slice(max(nb - 1, 0) * h, n)))  # the tail (and a span shorter than a window)
    check(seg)


def cmd_allan(args) -> int:
    import numpy as np

    from eskf.config import InitialStateConfig, load_config
    from eskf.errors import InputError
    from eskf.io._atomic import AtomicOutputs, check_outputs_distinct

    from ._common import (
        _first_sample_ns,
        _format_seconds,
        _open_stream,
        _parse_time_arg,
        _UsageError,
    )

    inputs = [args.imu_file, args.config]
    check_outputs_distinct([args.out, args.plot], inputs)

    for p in inputs:
        if p is not None and not os.path.exists(p):
            raise InputError("file not found", file=p)
    try:
        from eskf import allan
        from eskf.allan import identify_imu, kalibr_yaml, plot_allan

        allan._allantools()
    except ImportError as exc:
        raise InputError(str(exc)) from None
    plot_format = None
    if args.plot:
        try:
            from matplotlib.figure import Figure
        except ImportError:
            raise InputError("--plot needs matplotlib (pip install matplotlib; it comes with eskf[allan])") from None
        plot_format = os.path.splitext(str(args.plot))[1][1:].lower() or "png"
        supported = Figure().canvas.get_supported_filetypes()
        if plot_format not in supported:
            raise InputError(
                f"unknown plot format {plot_format!r}; expected one of {', '.join(sorted(supported))}",
                file=args.plot,
            )

    cfg = load_config(args.config) if args.config else None
    ic = cfg.initial_state if cfg is not None else InitialStateConfig()
    duplicates = cfg.propagation.duplicates if cfg is not None else "error"
    stream, fmt, time_unit = _open_stream(args.imu_file, cfg, args, strict=True)
    first_ns = _first_sample_ns(stream)
    t0_ns = _parse_time_arg(args.t_from, first_ns, "--from") if args.t_from is not None else first_ns
    t1_ns = _parse_time_arg(args.to, t0_ns, "--to") if args.to is not None else None
    if t1_ns is not None and t1_ns <= t0_ns:
        raise _UsageError(f"--to {_format_seconds(t1_ns)} s is not after the start {_format_seconds(t0_ns)} s")
    seg = _read_span(stream, t0_ns, t1_ns, duplicates, time_unit)
    if len(seg) < 64:
        raise InputError(
            f"{len(seg)} samples in the span {_format_seconds(t0_ns)} .. "
            f"{_format_seconds(t1_ns) if t1_ns is not None else 'end'} s; expected a static record of at "
            "least 64 samples (hours for the random walk)",
            file=stream.path,
        )
    rate_hz = _check_uniform(seg, stream.path)
    _check_static(seg, stream.path, ic.static_max_gyro_std, ic.static_max_accel_std, rate_hz)
    if not (np.isfinite(seg.omega).all() and np.isfinite(seg.accel).all()):
        raise InputError("non-finite samples in the span", file=stream.path)

    res = identify_imu(seg.omega, seg.accel, rate_hz, t0_s=int(seg.t_ns[0]) * 1e-9)
    for a in res.axes:
        if not a.fit.identified["white"]:
            why = (f"no start tau gives a consistent fit (reduced chi2 {a.fit.chi2_red:.3g}: vibration or "
                   "filtering no noise term describes)" if a.fit.chi2_red > allan.MAX_CHI2_RED
                   else "the white term is not significant or never dominates")
            raise InputError(
                f"{a.name}: no white-noise (-1/2 slope) region in the Allan deviation ({why}); "
                "the record cannot give a noise density: choose a quieter span (--from/--to) or a longer record",
                file=stream.path,
            )
    dur = res.n_samples / rate_hz
    if not res.random_walk_identified and not args.allow_unidentified:
        axes = ", ".join(a.name for a in res.axes if a.random_walk is None)
        raise InputError(
            f"random walk not identified on {axes}: the {dur:.0f} s record does not show the +1/2 slope; "
            f"a record of at least {res.min_duration_s():.0f} s is needed (longer if the random walk "
            "is smaller); --allow-unidentified writes the noise densities with the random walk's upper "
            "bound, marked NOT IDENTIFIED",
            file=stream.path,
        )
    text = kalibr_yaml(res, source=str(args.imu_file), allow_unidentified=True)
    with AtomicOutputs() as outs:
        with outs.open(args.out, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        if args.plot:
            title = (f"Allan deviation of {os.path.basename(str(args.imu_file))}, "
                     f"{res.t0_s:.3f}..{res.t1_s:.3f} s ({dur:.0f} s at {rate_hz:.4g} Hz)")
            fig = plot_allan(res, None, title=title)
            fig.savefig(outs.path(args.plot), format=plot_format, dpi=110)
    if not args.quiet:
        ch = res.chosen()
        unk = "" if res.random_walk_identified else " (random walk NOT IDENTIFIED: upper bound written)"
        print(
            f"eskf: {fmt} stream {stream.path}: {res.n_samples} static samples, {dur:.1f} s at {rate_hz:.6g} Hz\n"
            f"eskf: wrote {args.out}{' and ' + args.plot if args.plot else ''}: "
            + ", ".join(f"{k} {v:.4g}" for k, v in ch.items())
            + unk,
            file=sys.stderr,
        )
    return 0
