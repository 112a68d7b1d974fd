"""Chunked parser of delimited text IMU files (shared by the EuRoC and generic CSV readers).

Rows are read as bytes so that the fraction of the file consumed is known for progress
reporting, split on the delimiter, and converted: the time field exactly to integer nanoseconds
(:func:`eskf.io._common.parse_time_ns`), the six measurement fields to float64 and then to SI
units with the given scale factors.

Junk policy: a row that is not a data row (empty, non-numeric, missing or extra columns) is held
back. If a data row follows, the first held-back row is an error (it is inside the data); at the
end of the file the held-back rows are *trailing junk*: they are recorded in ``stream.junk``,
logged, and skipped.
"""

from __future__ import annotations

import io
import logging
import os
import warnings
from collections.abc import Iterator

import numpy as np

from eskf.errors import InputError
from eskf.io._common import (
    MAX_LINE_BYTES,
    TIME_UNITS_NS,
    UTF8_BOM,
    ImuChunk,
    ImuStream,
    JunkRow,
    is_number,
    parse_float,
    parse_time_ns,
)

log = logging.getLogger(__name__)

__all__ = ["DelimitedImuStream", "summarize_junk"]


def _is_float(tok: str) -> bool:
    return is_number(tok)


def fast_kernels():
    """The compiled parser and formatter ``(parse_rows, format_fixed_rows)``, or None without
    numba (imported on first use)."""
    global _KERNELS
    if _KERNELS is False:
        try:
            from eskf.io._fastio import kernels
        except ImportError:
            _KERNELS = None
        else:
            _KERNELS = kernels()
    return _KERNELS


_KERNELS: tuple | None | bool = False


def _fast_delim(delim) -> bool:
    """True if the compiled parser can split on ``delim`` (one ASCII byte, not a line break)."""
    return isinstance(delim, str) and len(delim) == 1 and ord(delim) < 128 and delim not in "\r\n"


def summarize_junk(junk: list[JunkRow]) -> str:
    """One-line summary of junk rows, e.g. ``"7 junk rows (lines 36822-36828: 2 empty, ...)"``."""
    if not junk:
        return "no junk rows"
    lines = [j.line for j in junk]
    counts: dict[str, int] = {}
    for j in junk:
        counts[j.reason] = counts.get(j.reason, 0) + 1
    kinds = ", ".join(f"{n} {k}" for k, n in counts.items())
    contiguous = lines == list(range(lines[0], lines[0] + len(lines)))
    if contiguous and len(lines) > 1:
        where = f"lines {lines[0]}-{lines[-1]}"
    elif len(lines) <= 8:
        where = "line" + ("s " if len(lines) > 1 else " ") + ", ".join(map(str, lines))
    else:
        where = "lines " + ", ".join(map(str, lines[:8])) + ", ..."
    return f"{len(junk)} junk row{'s' if len(junk) != 1 else ''} ({where}: {kinds})"


class DelimitedImuStream(ImuStream):
    """IMU samples from a delimited text file.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    columns : sequence of 7 int
        0-based field indices of ``t, ωx, ωy, ωz, ax, ay, az``.
    n_fields : int or None
        Exact number of fields a data row must have (None: at least ``max(columns) + 1``).
    header_lines : int
        Number of leading lines to skip (header and comments).
    delimiter : str or None
        Field separator; None splits on runs of whitespace.
    time_unit : {"s", "ms", "us", "ns"}
        Unit of the time field.
    gyro_scale, accel_scale : float
        Factors converting the file's rate and acceleration units to rad/s and m/s².
    strict : bool
        If True, non-finite values are errors and junk inside the data raises
        :class:`~eskf.errors.InputError`; if False (diagnostics), every junk row is collected in
        ``junk`` and non-finite values are passed through.
    comment : str or None
        Lines starting with this prefix (after the header) are skipped silently.
    """

    def __init__(
        self,
        path,
        columns,
        n_fields=None,
        header_lines: int = 1,
        delimiter: str | None = ",",
        time_unit: str = "ns",
        gyro_scale: float = 1.0,
        accel_scale: float = 1.0,
        strict: bool = True,
        comment: str | None = "#",
        description: str = "",
    ):
        super().__init__(path=os.fspath(path), description=description)
        self.columns = [int(c) for c in columns]
        if len(self.columns) != 7:
            raise ValueError("columns must hold 7 indices (t, wx, wy, wz, ax, ay, az)")
        self.n_fields = n_fields
        self.header_lines = int(header_lines)
        self.delimiter = delimiter
        self.time_unit = time_unit
        self.gyro_scale = float(gyro_scale)
        self.accel_scale = float(accel_scale)
        self.strict = strict
        self.comment = comment
        self.n_rows = 0

    # ------------------------------------------------------------------
    def _classify(self, text: str, fields: list[str]) -> tuple[str, int | None, str]:
        """Return (reason, 1-based column or None, message) for a row that failed to parse."""
        if not text.strip() or all(not f.strip() for f in fields):
            return "empty", None, "empty row; expected a data row"
        need = self.n_fields if self.n_fields is not None else max(self.columns) + 1
        if len(fields) < need:
            return (
                "missing columns",
                len(fields) + 1,
                f"row has {len(fields)} fields; expected {need}",
            )
        if self.n_fields is not None and len(fields) > self.n_fields:
            return (
                "extra columns",
                self.n_fields + 1,
                f"row has {len(fields)} fields; expected {self.n_fields}",
            )
        tok0 = fields[self.columns[0]].strip()
        if tok0 and not _is_float(tok0):
            return "non-numeric", self.columns[0] + 1, f"time stamp: expected a number, got {tok0[:40]!r}"
        for ci in self.columns:
            if not fields[ci].strip():
                return "missing columns", ci + 1, "empty field; expected a number"
        for k, ci in enumerate(self.columns):
            tok = fields[ci].strip()
            try:
                if k == 0:
                    parse_time_ns(tok, self.time_unit)
                else:
                    parse_float(tok)
            except ValueError as exc:
                if k == 0:
                    if is_number(tok):
                        return "bad time", ci + 1, f"time stamp: {exc}"
                    return "non-numeric", ci + 1, f"time stamp: {exc}"
                return "non-numeric", ci + 1, f"expected a number, got {tok[:40]!r}"
        return "non-numeric", None, "unparseable row"  # pragma: no cover

    def chunks(self, chunk_size: int = 65536) -> Iterator[ImuChunk]:
        """Yield :class:`~eskf.io.ImuChunk` blocks of up to ``chunk_size`` samples.

        The file is read in blocks of bytes. Each block's rows are parsed by the compiled
        strict parser (:mod:`eskf.io._fastio`) where it can take them exactly, else by
        ``numpy.loadtxt`` (exact int64 time, correctly rounded floats) if the whole rest of the
        block parses that way, else row by row in Python, which is the reference behaviour
        (junk rows, error messages); all three give the same values.
        """
        fh, size = _open_text(self.path)
        self.junk = []
        parse = _BlockParser(self, chunk_size)
        n_rows = 0
        with fh:
            parse.skip_header(fh)
            for data in parse.blocks(fh):
                parse.rows(data)
                while parse.n_buffered >= chunk_size:
                    n_rows += chunk_size
                    self.progress = parse.consumed / size if size else 1.0
                    yield self._make_chunk(*parse.take(chunk_size))
        self.junk.extend(jr for jr, _ in parse.pending)
        if parse.n_buffered:
            n_left = parse.n_buffered
            n_rows += n_left
            self.progress = 1.0
            yield self._make_chunk(*parse.take(n_left))
        self.progress = 1.0
        self.n_rows = n_rows
        if n_rows == 0:
            parse.raise_no_rows()
        if self.junk and self.strict:
            log.warning("%s: skipped trailing %s", self.path, summarize_junk(self.junk))

    def _loadtxt_block(self, data: bytes, lineno: int, comment: bytes | None):
        """Rows of ``data`` (whole lines) by ``numpy.loadtxt``, or None if any row needs the
        per-row path (comment or junk row, wrong field count, time not an integer)."""
        nf = self.n_fields
        if nf is None or not data:
            return None
        if comment is not None and (data.startswith(comment) or b"\n" + comment in data):
            return None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            return None
        n_lines = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
        cols = self.columns
        delim = self.delimiter
        if delim is not None:
            if len(delim) != 1 or "\r" in text.replace("\r\n", "\n"):
                return None
            b = np.frombuffer(data if data.endswith(b"\n") else data + b"\n", dtype=np.uint8)
            nl = np.flatnonzero(b == 10)
            cum = np.cumsum(b == ord(delim))[nl]
            per_line = np.diff(cum, prepend=0)
            if (per_line != nf - 1).any():
                return None
            dt = np.dtype([("t", "<i8")] + [(f"v{k}", "<f8") for k in range(6)])
            kw = {"usecols": cols}
        else:
            fields = [(f"f{k}", "<f8") for k in range(nf)]
            fields[cols[0]] = ("t", "<i8")
            for k, ci in enumerate(cols[1:]):
                fields[ci] = (f"v{k}", "<f8")
            dt = np.dtype(fields)
            kw = {}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                a = np.loadtxt(io.StringIO(text), delimiter=delim, dtype=dt, comments=None, ndmin=1, **kw)
        except (ValueError, TypeError, UserWarning, DeprecationWarning):
            return None
        if a.shape[0] != n_lines:
            return None  # empty or blank rows were skipped
        t = a["t"]
        f = TIME_UNITS_NS.get(self.time_unit)
        if f is None:
            return None
        if f != 1:
            lim = np.iinfo(np.int64).max // f
            if (np.abs(t) > lim).any() or (t == np.iinfo(np.int64).min).any():
                return None
            t = t * f
        v = np.empty((a.shape[0], 6), dtype=np.float64)
        for k in range(6):
            v[:, k] = a[f"v{k}"]
        line = np.arange(lineno + 1, lineno + 1 + n_lines, dtype=np.int64)
        return np.ascontiguousarray(t, dtype=np.int64), v, line

    def _make_chunk(self, t_buf, v_buf, l_buf) -> ImuChunk:
        t_ns = np.array(t_buf, dtype=np.int64)
        vals = np.array(v_buf, dtype=np.float64).reshape(-1, 6)
        line = np.array(l_buf, dtype=np.int64)
        if self.strict:
            bad = ~np.isfinite(vals)
            if bad.any():
                r, c = np.argwhere(bad)[0]
                raise InputError(
                    f"non-finite value {float(vals[r, c])!r}; expected a finite number",
                    file=self.path,
                    line=int(line[r]),
                    column=self.columns[1 + c] + 1,
                )
        omega = vals[:, :3] * self.gyro_scale if self.gyro_scale != 1.0 else vals[:, :3].copy()
        accel = vals[:, 3:] * self.accel_scale if self.accel_scale != 1.0 else vals[:, 3:].copy()
        return ImuChunk(t_ns, omega, accel, line)


def _open_text(path: str):
    """``(binary file handle, size in bytes)``; an :class:`InputError` saying why it cannot be opened."""
    try:
        size = os.path.getsize(path)
        fh = open(path, "rb")
    except FileNotFoundError:
        raise InputError("file not found; expected an IMU recording", file=path) from None
    except IsADirectoryError:
        raise InputError("is a directory; expected an IMU file", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot open: {exc.strerror}", file=path) from None
    return fh, size


class _BlockParser:
    """The rows of one :meth:`DelimitedImuStream.chunks` pass, block by block of bytes.

    Three parse tiers per block (:meth:`rows`): the compiled strict parser
    (:meth:`_rows_compiled`), then ``numpy.loadtxt`` for the whole rest of the block, else the
    reference per-row path (:meth:`_row`, junk rows and messages). Parsed rows collect in
    segments (:meth:`_append`) until :meth:`take` hands out a chunk; non-data rows are held back
    in :attr:`pending` (strict: an error if a data row follows) or recorded as junk.
    """

    def __init__(self, stream: DelimitedImuStream, chunk_size: int):
        self.stream = stream
        self.path = stream.path
        self.delim = stream.delimiter
        cols = stream.columns
        self.ti = cols[0]
        self.vi = cols[1:]
        nf = stream.n_fields
        self.nf = nf
        self.need = nf if nf is not None else max(cols) + 1
        self.unit = stream.time_unit
        self.fast_int = self.unit == "ns"
        comment = stream.comment.encode() if stream.comment else None
        self.comment = comment
        self.pending: list[tuple[JunkRow, InputError]] = []
        self.first_junk: list[InputError] = []  # non-strict: why the first junk row is junk
        self.t_buf: list[int] = []
        self.v_buf: list[list[float]] = []
        self.l_buf: list[int] = []
        self.segs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.n_segs = 0
        self.consumed = 0
        self.lineno = 0
        kern = None
        if nf is not None and _fast_delim(self.delim) and (comment is None or len(comment) == 1):
            k = fast_kernels()
            kern = k[0] if k is not None else None
        self.udig = {"ns": 0, "us": 3, "µs": 3, "ms": 6, "s": 9}.get(self.unit, -1)
        if self.udig < 0:
            kern = None
        self.kern = kern
        if kern is not None:
            self.roles = np.full(nf, -1, dtype=np.int64)
            for slot, ci in enumerate(cols):
                self.roles[ci] = slot
            self.d_byte = ord(self.delim)
            self.c_byte = comment[0] if comment is not None else -1
        self.block = int(min(1 << 19, max(1 << 16, chunk_size * 128)))  # bytes per read: bounds the working set

    @property
    def n_buffered(self) -> int:
        """Rows parsed and not yet handed out."""
        return self.n_segs + len(self.t_buf)

    # ------------------------------------------------------------------ bytes
    def _line_too_long(self, line: int) -> InputError:
        return InputError(f"line longer than {MAX_LINE_BYTES} bytes; expected a text IMU file", file=self.path, line=line)

    def skip_header(self, fh) -> None:
        """Skip a UTF-8 byte-order mark (spreadsheet exports) and the header lines."""
        if fh.read(3) == UTF8_BOM:
            self.consumed += 3
        else:
            fh.seek(0)
        while self.lineno < self.stream.header_lines:
            raw = fh.readline(MAX_LINE_BYTES + 1)
            if not raw:
                break
            if len(raw) > MAX_LINE_BYTES:
                raise self._line_too_long(self.lineno + 1)
            self.lineno += 1
            self.consumed += len(raw)

    def blocks(self, fh) -> Iterator[bytes]:
        """Blocks of whole lines (the last one may lack its newline), counted in :attr:`consumed`."""
        leftover = b""
        while True:
            blk = fh.read(self.block)
            if blk:
                data = leftover + blk
                cut = data.rfind(b"\n") + 1
                if cut == 0:
                    if len(data) > MAX_LINE_BYTES:
                        raise self._line_too_long(self.lineno + 1)
                    leftover = data
                    continue
                data, leftover = data[:cut], data[cut:]
            else:
                data = leftover
                if not data:
                    return
                self.consumed += len(data)
                yield data
                return
            self.consumed += len(data)
            yield data

    # ------------------------------------------------------------------ rows
    def rows(self, data: bytes) -> None:
        """Parse the lines of one block: compiled where it can, then loadtxt or row by row."""
        pos = self._rows_compiled(data) if self.kern is not None else 0
        if pos < len(data):
            self._rows_rest(data[pos:] if pos else data)

    def _rows_compiled(self, data: bytes) -> int:
        """The compiled strict parser over ``data`` from its start, stepping over the rows it
        cannot take (at most 32: then the rest goes to the other tiers); the position reached."""
        n_lines = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
        comment = self.comment
        buf = np.frombuffer(data, dtype=np.uint8)
        t_out = np.empty(n_lines, np.int64)
        v_out = np.empty((n_lines, 6), np.float64)
        l_out = np.empty(n_lines, np.int64)
        n_out = 0
        misses = 0
        pos = 0
        end = len(data)
        while pos < end:
            got, pos, used = self.kern(
                buf, pos, end, self.nf, self.d_byte, self.c_byte, self.roles, self.udig, t_out, v_out, l_out, n_out,
                self.lineno,
            )
            self.lineno += used
            if got:
                self._append(t_out[n_out : n_out + got], v_out[n_out : n_out + got], l_out[n_out : n_out + got])
                n_out += got
            if pos >= end:
                break
            misses += 1
            if misses > 32:
                break
            nl = data.find(b"\n", pos)
            nxt = end if nl < 0 else nl + 1
            self.lineno += 1
            if comment is None or not data.startswith(comment, pos):
                self._row(data[pos:nxt], self.lineno)
            pos = nxt
        return pos

    def _rows_rest(self, rest: bytes) -> None:
        """``numpy.loadtxt`` over all of ``rest`` if it takes every row, else the per-row path."""
        got = self.stream._loadtxt_block(rest, self.lineno, self.comment)
        if got is not None:
            if len(got[0]):
                self._append(*got)
            else:
                self._flush_lists()
            self.lineno += rest.count(b"\n") + (0 if rest.endswith(b"\n") else 1)
            return
        pieces = rest.split(b"\n")
        if rest.endswith(b"\n"):
            pieces.pop()
        comment = self.comment
        for raw in pieces:
            self.lineno += 1
            if comment is not None and raw.startswith(comment):
                continue
            self._row(raw, self.lineno)

    def _row(self, raw: bytes, lineno: int) -> None:
        """The reference per-row path: one data row, or a junk row held back / recorded."""
        stream, delim, unit = self.stream, self.delim, self.unit
        text = raw.decode("utf-8", errors="replace").rstrip("\r\n")
        fields = text.split(delim)
        try:
            if len(fields) < self.need or (self.nf is not None and len(fields) != self.nf):
                raise ValueError
            tok = fields[self.ti]
            t = int(tok) if (self.fast_int and tok.isascii() and tok.isdigit() and len(tok) < 19) else parse_time_ns(tok, unit)
            vals = [parse_float(fields[i]) for i in self.vi]
        except (ValueError, IndexError):
            reason, col, msg = stream._classify(text, fields)
            jr = JunkRow(lineno, reason, text[:80])
            if stream.strict and reason == "bad time":
                # a complete numeric row whose time does not parse in the unit: not junk
                raise InputError(msg, file=self.path, line=lineno, column=col) from None
            if stream.strict:
                self.pending.append((jr, InputError(msg, file=self.path, line=lineno, column=col)))
            else:
                if not stream.junk:
                    self.first_junk[:] = [InputError(msg, file=self.path, line=lineno, column=col)]
                stream.junk.append(jr)
            return
        if self.pending:
            raise self.pending[0][1]
        self.t_buf.append(t)
        self.v_buf.append(vals)
        self.l_buf.append(lineno)

    # ------------------------------------------------------------------ collected rows
    def _append(self, t: np.ndarray, v: np.ndarray, ln: np.ndarray) -> None:
        """A segment of parsed rows (a held-back junk row before it is an error)."""
        if self.pending:
            raise self.pending[0][1]
        self._flush_lists()
        self.segs.append((t, v, ln))
        self.n_segs += len(t)

    def _flush_lists(self) -> None:
        if self.t_buf:
            self.segs.append(
                (
                    np.array(self.t_buf, dtype=np.int64),
                    np.array(self.v_buf, dtype=np.float64).reshape(-1, 6),
                    np.array(self.l_buf, dtype=np.int64),
                )
            )
            self.n_segs += len(self.t_buf)
            self.t_buf, self.v_buf, self.l_buf = [], [], []

    def take(self, n: int):
        """The first ``n`` buffered rows ``(t_ns, values (n, 6), lines)``."""
        self._flush_lists()
        segs = self.segs
        if len(segs) == 1:
            t, v, ln = segs[0]
        else:
            t = np.concatenate([s[0] for s in segs])
            v = np.concatenate([s[1] for s in segs])
            ln = np.concatenate([s[2] for s in segs])
        self.segs = [(t[n:], v[n:], ln[n:])] if n < len(t) else []
        self.n_segs = len(t) - n
        return t[:n], v[:n], ln[:n]

    def raise_no_rows(self) -> None:
        """The error for a file without a single data row (empty, header only, or all junk)."""
        stream, path = self.stream, self.path
        if self.lineno == 0:
            raise InputError("file is empty; expected a header and data rows", file=path)
        if self.lineno <= stream.header_lines or not stream.junk:
            raise InputError("no data rows (header only); expected IMU samples", file=path)
        why = self.pending[0][1] if self.pending else (self.first_junk[0] if self.first_junk else None)
        first = f"; first: {why.message}" if why is not None else ""
        raise InputError(
            f"no valid data rows ({summarize_junk(stream.junk)}){first}",
            file=path,
            line=stream.junk[0].line,
            column=why.column if why is not None else None,
        )


def make_unit_scales(gyro_unit: str, accel_unit: str, file=None, g: float | None = None):
    """Return (gyro_scale, accel_scale) converting ``gyro_unit``/``accel_unit`` to rad/s, m/s²."""
    from eskf.io._common import STANDARD_GRAVITY

    gyro = {"rad/s": 1.0, "deg/s": np.pi / 180.0}
    accel = {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "g": STANDARD_GRAVITY if g is None else g}
    if gyro_unit not in gyro:
        raise InputError(
            f"unknown gyroscope unit {gyro_unit!r}; expected one of rad/s, deg/s", file=file
        )
    if accel_unit not in accel:
        raise InputError(
            f"unknown accelerometer unit {accel_unit!r}; expected one of m/s^2, g", file=file
        )
    return gyro[gyro_unit], accel[accel_unit]

