"""Compiled (numba) helpers of the text readers and writers: a strict row parser and a
fixed-point formatter. Both are exact or refuse.

Parser (:func:`parse_rows`)
    Parses delimited rows from a byte buffer until the first row it cannot take *exactly*; the
    caller hands that row to the reference per-row parser (which reports or skips it) and
    resumes. Accepted: the time field as ``[+-]digits[.digits]`` (a fraction only when the unit
    is coarser than ns; rounded half-even to the ns, like :func:`eskf.io._common.parse_time_ns`),
    value fields as ``[+-]digits[.digits][(e|E)[+-]digits]`` with at most 19 significant digits
    whose value ``m·10^e`` has ``m <= 2^53`` and ``|e| <= 22`` — then one IEEE multiplication or
    division of two exact doubles gives the correctly rounded result (Clinger's fast path), the
    same double as ``float(token)``. Anything else (spaces, nan/inf, longer mantissas, wrong
    field count, empty rows, junk) stops the parser at that row.

Formatter (:func:`format_fixed_rows`)
    Writes ``f"{x:.{d}f}"`` for every value of a row exactly as Python does (correctly rounded,
    ties to even on the exact binary value, ``-`` kept for negative values and ``-0.0``): the
    product ``|x|·10^d`` is split into ``p + err`` exactly (Dekker's two-product) and the
    rounding decided on that exact sum. Rows with non-finite values or ``|x|·10^d >= 2^53`` are
    flagged and formatted by Python.

This module imports numba at import time; the readers and writers import it through
:func:`kernels`, which returns None when numba is not installed (they then use numpy and Python).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["parse_rows", "format_fixed_rows", "kernels"]

P10 = np.array([10.0**k for k in range(23)], dtype=np.float64)
I10 = np.array([10**k for k in range(19)], dtype=np.int64)


def kernels():
    """Return ``(parse_rows, format_fixed_rows)``."""
    return parse_rows, format_fixed_rows


@njit(cache=True, nogil=True)
def _parse_float(buf, s, e, p10):
    """(ok, value) for buf[s:e] — see the module docstring."""
    i = s
    neg = False
    if i < e and (buf[i] == 43 or buf[i] == 45):  # + -
        neg = buf[i] == 45
        i += 1
    m = np.int64(0)
    nd = 0
    dexp = 0
    anyd = False
    while i < e and 48 <= buf[i] <= 57:
        anyd = True
        d = buf[i] - 48
        if m != 0 or d != 0:
            if nd >= 19:
                return False, 0.0
            m = m * 10 + d
            nd += 1
        i += 1
    if i < e and buf[i] == 46:  # .
        i += 1
        while i < e and 48 <= buf[i] <= 57:
            anyd = True
            d = buf[i] - 48
            if m != 0 or d != 0:
                if nd >= 19:
                    return False, 0.0
                m = m * 10 + d
                nd += 1
            dexp -= 1
            i += 1
    if not anyd:
        return False, 0.0
    if i < e and (buf[i] == 101 or buf[i] == 69):  # e E
        i += 1
        eneg = False
        if i < e and (buf[i] == 43 or buf[i] == 45):
            eneg = buf[i] == 45
            i += 1
        ev = 0
        anye = False
        while i < e and 48 <= buf[i] <= 57:
            anye = True
            if ev < 100000:
                ev = ev * 10 + (buf[i] - 48)
            i += 1
        if not anye:
            return False, 0.0
        dexp += -ev if eneg else ev
    if i != e:
        return False, 0.0
    if m == 0:
        v = 0.0
    elif m <= 9007199254740992 and -22 <= dexp <= 22:
        fm = float(m)
        v = fm * p10[dexp] if dexp >= 0 else fm / p10[-dexp]
    else:
        return False, 0.0
    return True, (-v if neg else v)

@njit(cache=True, nogil=True)
def _parse_time(buf, s, e, udig):
    """(ok, ns) for buf[s:e] in a unit of 10^udig ns; half-even rounding below the ns."""
    i = s
    neg = False
    if i < e and (buf[i] == 43 or buf[i] == 45):
        neg = buf[i] == 45
        i += 1
    val = np.uint64(0)
    nd = 0
    anyd = False
    while i < e and 48 <= buf[i] <= 57:
        anyd = True
        d = buf[i] - 48
        if val != 0 or d != 0:
            nd += 1
            if nd > 19:
                return False, 0
            val = val * np.uint64(10) + np.uint64(d)
        i += 1
    nf = 0
    rd = -1
    sticky = False
    if i < e and buf[i] == 46:
        if udig == 0:
            return False, 0
        i += 1
        while i < e and 48 <= buf[i] <= 57:
            anyd = True
            d = buf[i] - 48
            if nf < udig:
                if val != 0 or d != 0:
                    nd += 1
                    if nd > 19:
                        return False, 0
                val = val * np.uint64(10) + np.uint64(d)
                nf += 1
            elif rd < 0:
                rd = d
            elif d != 0:
                sticky = True
            i += 1
    if i != e or not anyd:
        return False, 0
    while nf < udig:
        if val != 0:
            nd += 1
            if nd > 19:
                return False, 0
        val = val * np.uint64(10)
        nf += 1
    if rd > 5 or (rd == 5 and (sticky or (val & np.uint64(1)) == np.uint64(1))):
        val += np.uint64(1)
    if val > np.uint64(9223372036854775807):
        return False, 0
    r = np.int64(val)
    return True, (-r if neg else r)

@njit(cache=True, nogil=True)
def parse_rows(buf, pos, end, nf, delim, comment, roles, udig, t_out, v_out, l_out, n0, line0):
    """Parse rows of ``buf[pos:end]`` into ``t_out/v_out/l_out[n0:]``.

    Returns ``(n_rows, stop_pos, n_lines)``: rows written, the offset of the first row not
    taken (``end`` if all were) and the lines consumed (data rows and comment lines).
    ``roles[f]`` is -1 (field ignored), 0 (time) or 1..6 (value slot). Lines end in LF.
    """
    n = n0
    lines = 0
    cap = t_out.shape[0]
    while pos < end:
        # end of this line
        q = pos
        while q < end and buf[q] != 10:
            q += 1
        nxt = q + 1 if q < end else end
        if comment >= 0 and buf[pos] == comment:
            pos = nxt
            lines += 1
            line0 += 1
            continue
        if n >= cap:
            break
        le = q
        while le > pos and (buf[le - 1] == 13 or buf[le - 1] == 10):
            le -= 1
        f = 0
        s = pos
        ok = True
        while True:
            e = s
            while e < le and buf[e] != delim:
                e += 1
            if f >= nf:
                ok = False
                break
            r = roles[f]
            if r == 0:
                good, tv = _parse_time(buf, s, e, udig)
                if not good:
                    ok = False
                    break
                t_out[n] = tv
            elif r > 0:
                good, fv = _parse_float(buf, s, e, P10)
                if not good:
                    ok = False
                    break
                v_out[n, r - 1] = fv
            f += 1
            if e >= le:
                break
            s = e + 1
        if not ok or f != nf:
            break
        line0 += 1
        l_out[n] = line0
        n += 1
        lines += 1
        pos = nxt
    return n - n0, pos, lines

@njit(cache=True, nogil=True, inline="always")
def _two_prod(a, b):
    c = 134217729.0 * a
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    p = a * b
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, err

@njit(cache=True, nogil=True)
def _put_uint(out, o, v, width):
    """Write v (>= 0) with at least ``width`` digits (zero-padded) at out[o:]; return end."""
    nd = 1
    t = v
    while t >= 10:
        t //= 10
        nd += 1
    if nd < width:
        nd = width
    k = o + nd - 1
    while k >= o:
        out[k] = 48 + v % 10
        v //= 10
        k -= 1
    return o + nd

@njit(cache=True, nogil=True)
def _put_fixed(out, o, x, d, scale, i10):
    """Write f"{x:.{d}f}" at out[o:]; return (ok, end)."""
    if not np.isfinite(x):
        return False, o
    neg = x < 0.0 or (x == 0.0 and np.signbit(x))
    ax = -x if neg else x
    p, err = _two_prod(ax, scale)
    if not p < 9007199254740992.0:
        return False, o
    fl = np.floor(p)
    t = (p - fl) - 0.5
    sgn = t + err
    n = np.int64(fl)
    if sgn > 0.0 or (sgn == 0.0 and (n & 1) == 1):
        n += 1
    if neg:
        out[o] = 45
        o += 1
    ip = n // i10[d]
    fp = n - ip * i10[d]
    o = _put_uint(out, o, ip, 1)
    if d > 0:
        out[o] = 46
        o = _put_uint(out, o + 1, fp, d)
    return True, o

@njit(cache=True, nogil=True)
def format_fixed_rows(t_ns, vals, decimals, sep, out):
    """Rows ``t vals...`` (t = exact ns as seconds with 9 decimals) into ``out``.

    Returns ``(n_bytes, bad_row)``; ``bad_row`` is the first row that must be formatted by
    Python (-1 if none), output stops before it.
    """
    o = 0
    n, m = vals.shape
    for r in range(n):
        start = o
        t = t_ns[r]
        if t < 0:
            if t == -9223372036854775807 - 1:
                return start, r
            out[o] = 45
            o += 1
            t = -t
        o = _put_uint(out, o, t // 1000000000, 1)
        out[o] = 46
        o = _put_uint(out, o + 1, t % 1000000000, 9)
        for c in range(m):
            out[o] = sep
            o += 1
            d = decimals[c]
            ok, o = _put_fixed(out, o, vals[r, c], d, P10[d], I10)
            if not ok:
                return start, r
        out[o] = 10
        o += 1
    return o, -1

