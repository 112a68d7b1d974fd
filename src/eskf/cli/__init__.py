"""Command-line tool ``eskf``: propagate recorded IMU streams, inspect them, simulate, check configs.

A package with one module per subcommand (:mod:`eskf.cli.propagate`, :mod:`eskf.cli.info`,
:mod:`eskf.cli.simulate`, :mod:`eskf.cli.config`, :mod:`eskf.cli.allan`, :mod:`eskf.cli.batch`),
each holding its parser and its command; shared option handling is in ``eskf.cli._common`` and the
process start-up in ``eskf.cli._startup``. The CLI only parses arguments, loads inputs, calls
library functions (:mod:`eskf.io`, :mod:`eskf.config`, :class:`eskf.propagator.Propagator`,
:mod:`eskf.alignment`, :mod:`eskf.simulate`) and writes outputs. Exit codes: 0 success, 2
input/usage/config errors (one line on stderr naming file:line or the configuration key), 1
internal errors; no traceback unless ``--debug``.
"""

from __future__ import annotations

import argparse
import logging
import sys

from . import allan, batch, config, info, propagate, simulate
from ._common import (  # noqa: F401  (the names of the single-module cli, kept importable)
    ProgressBar,
    _format_seconds,
    _install_signal_handlers,
    _interrupted_message,
    _read_times,
    _restore_signal_handlers,
    _setup_logging,
    _UsageError,
)
from ._startup import _collector_after_startup, _import_numba_without_blas_probe  # noqa: F401
from .config import cmd_config_check  # noqa: F401
from .info import cmd_info  # noqa: F401
from .propagate import _BLOCK, cmd_propagate  # noqa: F401
from .simulate import TRAJECTORY_KINDS, cmd_simulate  # noqa: F401

__all__ = ["main", "build_parser", "console_main"]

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

    # the order of `eskf --help`
    propagate.add_parser(sub, common)
    info.add_parser(sub, common)
    simulate.add_parser(sub, common)
    batch.add_parser(sub, common)  # light: dask is imported by the command only
    config.add_parser(sub, common)
    allan.add_parser(sub, common)
    return parser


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
