"""Atomic output files: write to a temporary file in the same directory, then ``os.replace``.

A failed run leaves no partial output: :class:`AtomicOutputs` commits every registered file at
once on success and deletes every temporary file otherwise. Output paths that name an input
file are refused.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from eskf.errors import InputError

__all__ = ["AtomicOutputs", "check_outputs_distinct"]


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_outputs_distinct(outputs, inputs) -> None:
    """Raise :class:`InputError` if an output path is an input path or two outputs coincide.

    Parameters
    ----------
    outputs : iterable of path-like or None
        Output files (None entries are ignored).
    inputs : iterable of path-like or None
        Input files (None entries are ignored).
    """
    outs = [Path(o) for o in outputs if o is not None]
    ins = [Path(i) for i in inputs if i is not None]
    for o in outs:
        for i in ins:
            if _same(o, i):
                raise InputError(
                    "output path is an input file; refusing to overwrite an input", file=o
                )
        if o.exists() and o.is_dir():
            raise InputError("output path is a directory; expected a file path", file=o)
        if not o.parent.exists():
            raise InputError(f"output directory {o.parent} does not exist", file=o)
    for k, a in enumerate(outs):
        for b in outs[k + 1 :]:
            if _same(a, b):
                raise InputError("the same path is given for two outputs", file=a)


class AtomicOutputs:
    """A group of output files committed together.

    Use as a context manager; :meth:`path` or :meth:`open` registers an output and returns its
    temporary path / file object. On normal exit every temporary file is moved onto its final
    path with :func:`os.replace`; on an exception they are all removed.
    """

    def __init__(self):
        self._items: list[tuple[Path, Path, object]] = []
        self.committed = False

    def path(self, final) -> Path:
        """Register ``final`` and return the temporary path to write instead."""
        final = Path(final)
        d = final.parent if str(final.parent) else Path(".")
        fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=d)
        os.close(fd)
        self._items.append((final, Path(tmp), None))
        return Path(tmp)

    def open(self, final, mode: str = "w", **kw):
        """Register ``final`` and return an open file object on its temporary path."""
        tmp = self.path(final)
        fh = open(tmp, mode, **kw)
        self._items[-1] = (self._items[-1][0], tmp, fh)
        return fh

    def commit(self) -> None:
        """Close open files and move every temporary file onto its final path."""
        for _, _, fh in self._items:
            if fh is not None and not fh.closed:
                fh.close()
        mask = os.umask(0)
        os.umask(mask)
        for final, tmp, _ in self._items:
            try:
                os.chmod(tmp, 0o666 & ~mask)
            except OSError:  # pragma: no cover
                pass
            os.replace(tmp, final)
        self.committed = True

    def abort(self) -> None:
        """Close and delete every temporary file."""
        for _, tmp, fh in self._items:
            try:
                if fh is not None and not fh.closed:
                    fh.close()
            finally:
                try:
                    os.unlink(tmp)
                except FileNotFoundError:
                    pass
        self._items = []

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            self.abort()
        return False
