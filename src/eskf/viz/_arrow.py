"""Arrow memory handed to rerun without copies: line strips, struct columns, time columns, row blocks.

Part of :mod:`eskf.viz.rerun_logger` (its public names are re-exported there)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ArgumentError
from ._layout import (  # noqa: F401
    _FIELDS_SIGMA,
    _FIELDS_VALUE,
    TIMELINE,
    _rr,
)

# --------------------------------------------------------------------------------------------


class _StripBuilder:
    """A polyline that grows with the timeline, logged as chunk entities ``base/NNNN``.

    Each chunk holds at most ``chunk_points`` points and is re-logged (as the prefix up to
    the newest point) at the time of each point it receives, so the viewer's latest-at query
    shows the path up to the time cursor; the cost is ``O(n · chunk_points)``, not ``O(n²)``.
    Consecutive chunks share their end points, so the line is continuous.
    """

    def __init__(self, base: str, rgb: tuple[int, int, int], chunk_points: int) -> None:
        if chunk_points < 2:
            raise ArgumentError(f"chunk_points must be >= 2, got {chunk_points}")
        self.base = base
        self.rgb = rgb
        self.chunk_points = chunk_points
        self.k = 0
        self.cur = np.zeros((0, 3))

    def add(self, rec: Any, t_ns: np.ndarray, pts: np.ndarray, radius: float) -> None:
        rr = _rr()
        i, m = 0, len(t_ns)
        while i < m:
            take = min(self.chunk_points - len(self.cur), m - i)
            base_len = len(self.cur)
            chunk = np.concatenate([self.cur, pts[i : i + take]], axis=0)
            first = max(0, 2 - base_len - 1)  # a strip needs at least 2 points
            if first < take:
                # one row per new point: the prefix chunk[:base_len + j + 1], j = first..take-1
                n = take - first
                lengths = base_len + 1 + np.arange(first, take)
                rec.send_columns(
                    f"{self.base}/{self.k:04d}",
                    indexes=[_time_column(t_ns[i + first : i + take])],
                    columns=[
                        _prefix_strips_column(chunk, lengths),
                        *_owned_columns(
                            rr.LineStrips3D.columns(
                                colors=np.tile(np.array(self.rgb, dtype=np.uint8), (n, 1)),
                                radii=np.full(n, radius, dtype=np.float32),
                            )
                        ),
                    ],
                )
            self.cur = chunk
            if len(chunk) >= self.chunk_points:
                self.k += 1
                self.cur = chunk[-1:].copy()
            i += take


def _prefix_strips_column(points: np.ndarray, lengths: np.ndarray) -> Any:
    """``LineStrips3D:strips`` column, row r = one strip ``points[:lengths[r]]`` (float32).

    Built as arrow arrays in one gather (rerun's converter takes ~25 µs per strip), in arrow
    memory (see :func:`_arrow_empty`).
    """
    rr = _rr()
    import pyarrow as pa

    ends = np.cumsum(lengths)
    starts = ends - lengths
    idx = np.arange(ends[-1]) - np.repeat(starts, lengths)
    flat = _arrow_array(points[idx].reshape(-1), np.float32, pa.float32())
    offsets = np.concatenate([[0], ends])
    strips = pa.ListArray.from_arrays(
        _arrow_array(offsets, np.int32, pa.int32()),
        pa.FixedSizeListArray.from_arrays(flat, type=rr.encodings.Vec3DBatch._ARROW_DATATYPE),
        type=rr.components.LineStrip3DBatch._ARROW_DATATYPE,
    )
    descr = rr.LineStrips3D.descriptor_strips()
    return rr.ComponentColumn(descr, _ArrowBatch(strips, descr))


def _arrow_empty(n: int, dtype: Any) -> tuple[Any, np.ndarray]:
    """An uninitialised buffer of ``n`` items from pyarrow's memory pool and a numpy view of it.

    Arrays handed to rerun live in arrow memory, not numpy memory: rerun's writer thread frees
    each chunk after encoding it, and freeing an arrow array that wraps numpy memory needs the
    GIL, so it waits (up to the 5 ms switch interval per chunk) while this thread computes the
    next blocks; arrow memory is freed without the GIL (and pyarrow's pool reuses it: fewer page
    faults). The numpy view must not outlive the filling.

    Returns
    -------
    buffer : pyarrow.Buffer
        ``n * itemsize`` bytes.
    view : ndarray, shape (n,)
        Writable view of ``buffer`` with ``dtype``.
    """
    import pyarrow as pa

    dt = np.dtype(dtype)
    buf = pa.allocate_buffer(n * dt.itemsize)
    return buf, np.frombuffer(buf, dtype=dt)


def _arrow_array(values: np.ndarray, dtype: Any, arrow_type: Any) -> Any:
    """1-D ``values`` copied (cast to ``dtype``) into a new arrow array of ``arrow_type``."""
    import pyarrow as pa

    n = values.shape[0]
    buf, view = _arrow_empty(n, dtype)
    view[:] = values
    return pa.Array.from_buffers(arrow_type, n, [None, buf])


def _owned_columns(columns: Any) -> list[_ArrowBatch]:
    """rerun component columns (e.g. ``rr.Transform3D.columns(...)``) copied into arrow memory.

    rerun's converters wrap numpy memory (see :func:`_arrow_empty`); ``pa.concat_arrays`` of one
    array is a deep copy into pyarrow's pool, with the same type.
    """
    import pyarrow as pa

    return [
        _ArrowBatch(pa.concat_arrays([c.as_arrow_array()]), c.component_descriptor())
        for c in columns
    ]


class _ArrowBatch:
    """Minimal ``rerun.ComponentBatchLike`` around a ready pyarrow array (no copy)."""

    def __init__(self, array: Any, descriptor: Any) -> None:
        self._array = array
        self._descriptor = descriptor

    def as_arrow_array(self) -> Any:
        return self._array

    def component_descriptor(self) -> Any:
        return self._descriptor


class _TimeColumn:
    """``rerun.TimeColumnLike`` on :data:`TIMELINE`: exact int64 nanoseconds, arrow duration[ns].

    One private copy of the stamps in arrow memory (:func:`_arrow_empty`), wrapped without
    conversion (``rr.TimeColumn`` makes two passes); a column can be shared by all entities
    logged at the same stamps. ``buffer`` (a ``pyarrow.Buffer`` of int64 stamps, e.g. a slice of
    a larger one) is used instead of a copy when given.
    """

    def __init__(self, t_ns: np.ndarray | None, buffer: Any = None) -> None:
        import pyarrow as pa

        if buffer is None:
            t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
            buffer, view = _arrow_empty(t.shape[0], np.int64)
            view[:] = t
        self._array = pa.Array.from_buffers(pa.duration("ns"), buffer.size // 8, [None, buffer])

    def timeline_name(self) -> str:
        return TIMELINE

    def as_arrow_array(self) -> Any:
        return self._array


def _time_column(t_ns: np.ndarray) -> _TimeColumn:
    """Time column of exact nanoseconds on :data:`TIMELINE`."""
    return _TimeColumn(t_ns)


#: Rows per ``send_columns`` call (one rerun chunk) for the full-rate series. rerun 0.41 encodes
#: chunks of 8-16 k rows about 3x faster than one chunk of 720 000 rows (an hour at 200 Hz);
#: 2-4 k rows add per-chunk overhead (~25 % slower), 32-128 k rows ~15-20 % slower.
_CHUNK_ROWS = 16384


def _row_blocks(t_ns: np.ndarray) -> list[tuple[int, int, _TimeColumn]]:
    """``[(start, stop, time column), ...]`` covering the stamps in blocks of :data:`_CHUNK_ROWS`.

    Entities logged at the same stamps share these blocks (and their time columns).
    """
    n = len(t_ns)
    buf, view = _arrow_empty(n, np.int64)  # one private copy for all blocks
    view[:] = np.asarray(t_ns).reshape(-1)
    blocks = []
    for a in range(0, n, _CHUNK_ROWS):
        b = min(a + _CHUNK_ROWS, n)
        blocks.append((a, b, _TimeColumn(None, buffer=buf.slice(8 * a, 8 * (b - a)))))
    return blocks


#: Struct fields of a plot component: the value and its ±3σ bounds (``hi = value + 3σ``,
#: ``lo = value - 3σ``) per axis; a component without a value (the attitude σ) has the bounds
#: around 0 only.


def _band_columns(c: np.ndarray | None, s3: np.ndarray | None, out: np.ndarray) -> np.ndarray:
    """Columns ``[c, c + s3, c - s3]`` (:data:`_FIELDS_VALUE`) into ``out`` (9, m), or
    ``[+s3, -s3]`` (:data:`_FIELDS_SIGMA`) into ``out`` (6, m) without ``c``.

    ``c`` (the scaled value) and ``s3`` (3σ, scaled): C-contiguous float64 (3, m); ``s3`` None
    gives NaN bounds. Computed in float64 and rounded once into ``out``'s dtype (float32 for
    rerun), each row of ``out`` (a field) contiguous. Returns ``out``.
    """
    if c is not None:
        out[0:3] = c
    if s3 is None:
        out[-6:] = np.nan
    elif c is None:
        out[0:3] = s3
        np.negative(s3, out=out[3:6], casting="unsafe")  # float64 -> float32: one rounding
    else:
        np.add(c, s3, out=out[3:6], casting="unsafe")
        np.subtract(c, s3, out=out[6:9], casting="unsafe")
    return out


# --------------------------------------------------------------------------------------------
# the logger
# --------------------------------------------------------------------------------------------


def _fixed_size_rows(x: np.ndarray, k: int) -> Any:
    """(m, k) rows as an arrow ``fixed_size_list<float32 not null>[k]`` array in arrow memory
    (rerun's type of ``Translation3D`` and ``RotationQuat``; one instance per row)."""
    import pyarrow as pa

    m = x.shape[0]
    buf, view = _arrow_empty(m * k, np.float32)
    view.reshape(m, k)[...] = x
    values = pa.Array.from_buffers(pa.float32(), m * k, [None, buf])
    return pa.FixedSizeListArray.from_arrays(
        values, type=pa.list_(pa.field("item", pa.float32(), nullable=False), k)
    )
