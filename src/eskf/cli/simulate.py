"""``eskf simulate``: a synthetic EuRoC-format recording and its ground truth (:mod:`eskf.simulate`)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ._common import _parse_time_arg, _UsageError
from ._startup import _collector_after_startup

__all__ = ["add_parser", "cmd_simulate", "TRAJECTORY_KINDS"]

TRAJECTORY_KINDS = ("figure8", "circle", "static", "rotation")


_MAX_SIM_SAMPLES = 1e8  # eskf simulate: 5.8 days at 200 Hz


def cmd_simulate(args) -> int:
    """``eskf simulate``: check the options, simulate, write the directory atomically."""
    _check_options(args)
    out, parent = _output_dir(args)
    rec, t_ns, noisy = _simulate(args)
    _write_directory(args, out, parent, rec, t_ns)
    if not args.quiet:
        print(
            f"eskf: wrote {t_ns.size} samples ({args.duration:g} s at {args.rate:g} Hz, {args.trajectory}, "
            f"{'noisy' if noisy else 'noiseless'}, seed {args.seed}) to {out}/imu0.csv and "
            f"{out}/groundtruth.csv",
            file=sys.stderr,
        )
    return 0


def _check_options(args) -> None:
    """Duration, rate, sample count and origin as argparse cannot check them (exit 2)."""
    import math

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


def _output_dir(args) -> tuple[Path, Path]:
    """The output directory (a link's target: the link is kept) and its parent, which must exist."""
    from eskf.errors import InputError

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
    return out, parent


def _simulate(args):
    """The recording (:func:`eskf.simulate.simulate_imu`), its integer-ns stamps, whether noisy."""
    import numpy as np

    from eskf import simulate as sim
    from eskf.config import load_config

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
    return rec, t_ns, noise is not None


def _write_directory(args, out: Path, parent: Path, rec, t_ns) -> None:
    """``OUT/imu0.csv`` and ``OUT/groundtruth.csv`` in a hidden directory beside ``out``, moved
    into place with signals held back (all or nothing; a replaced directory is removed after)."""
    import shutil
    import tempfile

    import numpy as np

    from eskf.errors import OutputError
    from eskf.io._atomic import deferred_signals
    from eskf.io.euroc import EUROC_IMU_HEADER, EUROC_STATE_HEADER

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


def add_parser(sub, common) -> None:
    """Register ``simulate`` on the sub-command parsers ``sub`` of :func:`eskf.cli.build_parser`."""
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
