"""``eskf info``: diagnostics of an IMU recording (:func:`eskf.io.diagnostics.stream_info`)."""

from __future__ import annotations

import argparse

from ._common import _add_input_flags, _open_stream

__all__ = ["add_parser", "cmd_info"]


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


def add_parser(sub, common) -> None:
    """Register ``info`` on the sub-command parsers ``sub`` of :func:`eskf.cli.build_parser`."""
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
