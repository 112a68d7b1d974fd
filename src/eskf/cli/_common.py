"""What the subcommands share: usage errors, signals, the progress bar, times and input options.

Argument handling only: each helper turns command-line text into the library's arguments (or a
usage error, exit 2) and calls :mod:`eskf.io` for the rest.
"""

from __future__ import annotations

import logging
import os
import sys

log = logging.getLogger("eskf.cli")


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



def _setup_logging(debug: bool, quiet: bool) -> logging.Handler:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("eskf: %(levelname)s: %(message)s"))
    logger = logging.getLogger("eskf")
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if debug else (logging.ERROR if quiet else logging.WARNING))
    logger.propagate = False
    return handler
