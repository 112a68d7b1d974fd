"""Fast reader/writer paths give exactly what the per-row reference paths give."""

from __future__ import annotations

import numpy as np
import pytest

import eskf.io._text as text_mod
from eskf.errors import InputError
from eskf.io.euroc import EUROC_IMU_HEADER, EUROC_STATE_HEADER, EurocImuStream
from eskf.io.generic_csv import CsvImuStream
from eskf.io.initial_state import first_time_ns, interpolate_state, read_pose_or_state
from eskf.io.tum import _format_tum_rows_py, format_tum_rows


def _reference(monkeypatch, make, chunk=7):
    """Read with only the per-row Python path."""
    with monkeypatch.context() as m:
        m.setattr(text_mod, "fast_kernels", lambda: None)
        m.setattr(text_mod.DelimitedImuStream, "_loadtxt_block", lambda *a: None)
        return _read(make, chunk)


def _read(make, chunk=7):
    s = make()
    try:
        chs = list(s.chunks(chunk))
    except InputError as exc:
        return ("error", str(exc))
    return [(c.t_ns.tolist(), c.omega.tobytes(), c.accel.tobytes(), c.line.tolist()) for c in chs], s.junk


def _loadtxt_only(monkeypatch, make, chunk=7):
    with monkeypatch.context() as m:
        m.setattr(text_mod, "fast_kernels", lambda: None)
        return _read(make, chunk)


ROWS = [
    "1403636579758555648,0.1,-0.2,0.3,1e-3,-9.81,+4.5",
    "1.40363657975856E+018,0.1,0.2,0.3,1,2,3",  # scientific ns: exact decimal path
    "1403636579768555648,-0.0,0.12345678901234567,1E5,.5,5.,-7e-300",
    "1403636579773555648,0.30000000000000004,123456789012345678901,1e22,1e23,4.9e-324,2",
    "1403636579778555648, 0.1 ,0.2,0.3,1,2,3\r",
    "# a comment row",
    "1403636579783555648,1_0,0.2,0.3,1,2,3",
    "1403636579788555648,nan,inf,0.3,1,2,3",
    "1403636579793555648,0.9999999999999999,2.5e-16,0.3,1,2,3",
]


@pytest.mark.parametrize("case", ["clean", "trailing_junk", "junk_inside", "sci_only", "crlf", "nonfinite"])
def test_euroc_fast_equals_reference(tmp_path, monkeypatch, case):
    rows = [r for r in ROWS if "nan" not in r]
    if case == "trailing_junk":
        rows = rows + [",,,,,,", "", "end of log", "1,2,3"]
    elif case == "junk_inside":
        rows = rows[:3] + ["garbage,1,2"] + rows[3:]
    elif case == "sci_only":
        rows = [f"{1.4036365797e18 + 5e6 * k:.14E},{k}.5,0,0,0,0,9.81" for k in range(50)]
    elif case == "nonfinite":
        rows = ROWS
    rng = np.random.default_rng(3)
    rows = rows + [
        f"{1403636579900000000 + 5_000_000 * k},{rng.standard_normal():.12g},{rng.standard_normal():.17g},"
        f"{rng.standard_normal() * 1e-7:.9e},{rng.standard_normal():.6f},{rng.standard_normal():.15g},9.8"
        for k in range(300)
    ]
    nl = "\r\n" if case == "crlf" else "\n"
    p = tmp_path / "imu.csv"
    p.write_bytes((EUROC_IMU_HEADER + nl + nl.join(rows) + (nl if case != "clean" else "")).encode())
    for strict in (True, False):
        def make(strict=strict):
            return EurocImuStream(p, strict=strict)

        ref = _reference(monkeypatch, make)
        for chunk in (1, 7, 65536):
            assert _read(make, chunk) == _reference(monkeypatch, make, chunk), (strict, chunk)
            assert _loadtxt_only(monkeypatch, make, chunk) == _reference(monkeypatch, make, chunk)
        assert ref == _read(make)


@pytest.mark.parametrize("unit", ["s", "ms", "us", "ns"])
def test_csv_time_units_fast_equals_reference(tmp_path, monkeypatch, unit):
    toks = ["0", "0.0000000005", "0.0000000015", "0.0000000025000001", "1.5", "-2.25", "+3", "1e-3",
            "1234567890.123456789", "7.00000000049999", "9.9999999995", "123"]
    lines = ["time;gx;gy;gz;ax;ay;az;temp"]
    for k, t in enumerate(toks):
        lines.append(f"{t};{k}.25;-0.5;0;1;2;3;warm")
    p = tmp_path / "imu.txt"
    p.write_text("\n".join(lines) + "\n")

    def make():
        return CsvImuStream(p, ["time", "gx", "gy", "gz", "ax", "ay", "az"], time_unit=unit,
                            gyro_unit="deg/s", accel_unit="g", strict=False)

    assert _read(make) == _reference(monkeypatch, make)
    assert _loadtxt_only(monkeypatch, make) == _reference(monkeypatch, make)


def test_whitespace_delimited_fast_equals_reference(tmp_path, monkeypatch):
    p = tmp_path / "imu.txt"
    p.write_text("".join(f"  {k}  {k}.5 0 0\t0 0 9.81  \n" for k in range(40)) + "\n\n")

    def make():
        return CsvImuStream(p, [0, 1, 2, 3, 4, 5, 6], time_unit="s", delimiter="whitespace", strict=True)

    assert _read(make) == _reference(monkeypatch, make)


def _awkward(n, rng):
    x = rng.standard_normal((n, 7)) * 10.0 ** rng.integers(-15, 7, (n, 7))
    q = n // 5
    k = rng.integers(-10**6, 10**6, (q, 7))
    ties = np.empty((q, 7))
    ties[:, :3] = (k[:, :3] + 0.5) / 1e9  # x.xxxxxxxxx5 (as close as a double gets)
    ties[:, 3:] = (k[:, 3:] + 0.5) / 1e12
    x[q : 2 * q] = ties
    x[2 * q : 3 * q] = np.nextafter(ties, np.inf)
    x[3 * q : 4 * q] = np.nextafter(ties, -np.inf)
    dy = rng.integers(0, 2**52, (200, 7)).astype(float) / 2.0 ** rng.integers(0, 60, (200, 7))
    x[4 * q : 4 * q + 200] = dy * rng.choice([-1, 1], (200, 7))  # exact binary ties
    x[0] = -0.0
    x[1] = [0.0, 1e-300, -1e-300, 2.0**-10, -(2.0**-13), 0.5e-12, -0.5e-9]
    x[2] = [np.nan, np.inf, -np.inf, 1e20, -9.0071992547e6, 9007199.254740991, 1.0]
    x[3] = [6378137.123456789, -6.4e6, 1e7, 0.9999999999995, -0.9999999999995, 1 - 2**-53, 5e-13]
    return x


def test_tum_formatter_byte_identical():
    rng = np.random.default_rng(11)
    n = 5000
    t = rng.integers(-(2**62), 2**62, n)
    t[:8] = [0, -1, 1, 999_999_999, -999_999_999, 10**9, 2**63 - 1, -(2**63) + 1]
    x = _awkward(n, rng)
    fast = format_tum_rows(t, x[:, :3], x[:, 3:])
    ref = _format_tum_rows_py(t, x[:, :3], x[:, 3:])
    assert fast.encode() == ref.encode()
    assert format_tum_rows(t[:0], x[:0, :3], x[:0, 3:]) == ""


def _gt_file(tmp_path, n=400):
    from eskf.io.writers import TrajectoryWriter

    rng = np.random.default_rng(5)
    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    paths = {}
    for fmt in ("euroc", "tum"):
        p = tmp_path / f"gt.{fmt}"
        with open(p, "w") as fh:
            w = TrajectoryWriter(fh, fmt)
            w.write(t, q, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)),
                    rng.standard_normal((n, 3)), rng.standard_normal((n, 3)))
        paths[fmt] = p
    return t, paths


@pytest.mark.parametrize("fmt", ["euroc", "tum"])
def test_init_window_same_state_as_full_read(tmp_path, fmt):
    t, paths = _gt_file(tmp_path)
    p = paths[fmt]
    full = read_pose_or_state(p)
    assert first_time_ns(p) == int(t[0])
    for at in (int(t[0]), int(t[0]) + 3, int(t[1]), int(t[57]) + 4_999_999, int(t[-2]) + 1, int(t[-1])):
        w = read_pose_or_state(p, near_ns=at)
        assert len(w) <= 5
        a, b = interpolate_state(full, at), interpolate_state(w, at)
        for f in ("q_IG", "p_G", "v_G"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    for at in (int(t[0]) - 1, int(t[-1]) + 1):
        with pytest.raises(InputError) as e_full:
            interpolate_state(full, at)
        with pytest.raises(InputError) as e_win:
            interpolate_state(read_pose_or_state(p, near_ns=at), at)
        assert str(e_full.value) == str(e_win.value)


def test_init_window_errors_like_full_read(tmp_path):
    p = tmp_path / "gt.csv"
    rows = [f"{1000 + 10 * k}," + ",".join(["0"] * 3 + ["1", "0", "0", "0"] + ["0"] * 9) for k in range(20)]
    bad = rows[:5] + [rows[5].replace(",1,", ",nan,", 1)] + rows[6:8] + [rows[3]] + rows[8:]
    p.write_text(EUROC_STATE_HEADER + "\n" + "\n".join(bad) + "\n")
    with pytest.raises(InputError) as e1:
        read_pose_or_state(p)
    with pytest.raises(InputError) as e2:
        read_pose_or_state(p, near_ns=1150)
    assert str(e1.value) == str(e2.value)
    dec = rows[:7] + [rows[3]] + rows[7:]
    p.write_text(EUROC_STATE_HEADER + "\n" + "\n".join(dec) + "\n")
    with pytest.raises(InputError) as e1:
        read_pose_or_state(p)
    with pytest.raises(InputError) as e2:
        read_pose_or_state(p, near_ns=1100)
    assert str(e1.value) == str(e2.value)
