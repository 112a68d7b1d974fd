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

#: "00" .. "99" as ASCII bytes (two digits per table entry).
DIG2 = np.frombuffer("".join(f"{k:02d}" for k in range(100)).encode("ascii"), dtype=np.uint8).copy()


@njit(cache=True, nogil=True, inline="always")
def _ndigits(v):
    """Number of decimal digits of v >= 0 (at least 1)."""
    nd = 1
    p = np.int64(10)
    while nd < 19 and v >= p:
        nd += 1
        p *= 10
    return nd


@njit(cache=True, nogil=True, inline="always")
def _put_8(out, o, v, dig2):
    """Write the 8 digits of 0 <= v < 10^8 (zero-padded) at out[o:o+8] (two independent
    4-digit halves in 32-bit arithmetic: short dependency chains)."""
    u = np.uint32(v)
    hi = u // np.uint32(10000)
    lo = u - hi * np.uint32(10000)
    h1 = hi // np.uint32(100)
    h2 = hi - h1 * np.uint32(100)
    l1 = lo // np.uint32(100)
    l2 = lo - l1 * np.uint32(100)
    out[o] = dig2[2 * h1]
    out[o + 1] = dig2[2 * h1 + 1]
    out[o + 2] = dig2[2 * h2]
    out[o + 3] = dig2[2 * h2 + 1]
    out[o + 4] = dig2[2 * l1]
    out[o + 5] = dig2[2 * l1 + 1]
    out[o + 6] = dig2[2 * l2]
    out[o + 7] = dig2[2 * l2 + 1]


@njit(cache=True, nogil=True, inline="always")
def _put_digits(out, o, v, nd, dig2):
    """Write the ``nd`` lowest decimal digits of v >= 0 (zero-padded) at out[o:o+nd]; return end."""
    k = o + nd
    u = np.uint64(v)
    while k - o >= 8:
        q = u // np.uint64(100000000)
        k -= 8
        _put_8(out, k, u - q * np.uint64(100000000), dig2)
        u = q
    w = np.uint32(u)
    while k - o >= 2:
        q2 = w // np.uint32(100)
        r = 2 * (w - q2 * np.uint32(100))
        k -= 2
        out[k] = dig2[r]
        out[k + 1] = dig2[r + 1]
        w = q2
    if k > o:
        out[o] = 48 + w
    return o + nd


@njit(cache=True, nogil=True, inline="always")
def _put_fixed(out, o, x, d, scale, i10, dig2):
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
    # branch-free (the rounding direction and the sign are unpredictable)
    n += np.int64(sgn > 0.0) | (np.int64(sgn == 0.0) & (n & 1))
    out[o] = 45
    o += np.int64(neg)
    # integer part without a division: n // 10^d is floor(ax) or one off it (ax·10^d ~ n)
    pw = i10[d]
    ip = np.int64(np.floor(ax))
    fp = n - ip * pw
    adj = np.int64(fp >= pw) - np.int64(fp < 0)
    ip += adj
    fp -= adj * pw
    o = _put_digits(out, o, ip, _ndigits(ip), dig2)
    if d > 0:
        out[o] = 46
        o = _put_digits(out, o + 1, fp, d, dig2)
    return True, o


@njit(cache=True, nogil=True)
def format_fixed_rows(t_ns, vals, decimals, sep, out):
    """Rows ``t vals...`` (t = exact ns as seconds with 9 decimals) into ``out``.

    Returns ``(n_bytes, bad_row)``; ``bad_row`` is the first row that must be formatted by
    Python (-1 if none), output stops before it. ``out`` must hold the rows (a row takes at most
    ``21 + sum(24 + decimals)`` bytes).
    """
    o = 0
    n, m = vals.shape
    dig2 = DIG2
    for r in range(n):
        start = o
        t = t_ns[r]
        if t < 0:
            if t == -9223372036854775807 - 1:
                return start, r
            out[o] = 45
            o += 1
            t = -t
        s = t // 1000000000
        o = _put_digits(out, o, s, _ndigits(s), dig2)
        out[o] = 46
        o = _put_digits(out, o + 1, t - s * 1000000000, 9, dig2)
        for c in range(m):
            out[o] = sep
            o += 1
            d = decimals[c]
            ok, o = _put_fixed(out, o, vals[r, c], d, P10[d], I10, dig2)
            if not ok:
                return start, r
        out[o] = 10
        o += 1
    return o, -1
