"""Readers: EuRoC (real MH_01 and synthetic quirks), generic CSV (x-io), ROS bag, BROAD."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eskf.errors import InputError
from eskf.io import open_imu
from eskf.io._common import ns_to_seconds_str, parse_time_ns
from eskf.io._text import summarize_junk
from eskf.io.euroc import EUROC_IMU_HEADER, EurocImuStream

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def need(rel: str) -> Path:
    p = DATA / rel
    if not p.exists():
        pytest.skip(f"shared data {p} not available")
    return p


def write(tmp_path, name, text, newline="\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


ROWS = [
    "1403636579758555392,-0.099134701513277898,0.14730578886832138,0.02722713633111154,8.1476917083333333,-0.37592158333333331,-2.4026292499999999",
    "1403636579763555584,-0.099134701513277898,0.14032447186034408,0.029321531433504733,8.033280791666666,-0.40861041666666664,-2.4026292499999999",
    "1403636579768555520,-0.098436569812480182,0.12775810124598494,0.037699111843077518,7.8861810416666662,-0.42495483333333334,-2.4353180833333332",
]


# ----------------------------------------------------------------------------- time parsing
def test_parse_time_exact_scientific():
    assert parse_time_ns("1.40363657975856E+018", "ns") == 1403636579758560000
    assert parse_time_ns("1403636579758555392", "ns") == 1403636579758555392
    assert parse_time_ns("0.010078907", "s") == 10078907
    assert parse_time_ns("1403636580.83856", "s") == 1403636580838560000
    assert parse_time_ns("12.5", "ms") == 12_500_000
    with pytest.raises(ValueError, match="integer nanoseconds"):
        parse_time_ns("1403636763.853", "ns")
    with pytest.raises(ValueError):
        parse_time_ns("nan", "s")
    assert ns_to_seconds_str(1403636579758560000) == "1403636579.758560000"
    assert ns_to_seconds_str(-5) == "-0.000000005"


# ----------------------------------------------------------------------------- EuRoC real
def test_euroc_mh01_real():
    p = need("euroc_mh01/imu0.csv")
    s = open_imu(p)
    assert isinstance(s, EurocImuStream)
    chunks = list(s.chunks(5000))
    assert len(chunks) == 8
    n = sum(len(c) for c in chunks)
    assert n == 36820
    t = np.concatenate([c.t_ns for c in chunks])
    assert t[0] == 1403636579758560000
    assert np.all(np.diff(t) == 5_000_000)  # 10 µs quantisation: every dt exactly 5 ms
    assert [j.line for j in s.junk] == list(range(36822, 36829))
    reasons = [j.reason for j in s.junk]
    assert reasons.count("empty") == 2 and reasons.count("missing columns") == 4
    assert reasons[-1] == "non-numeric"  # "Step: 0.005 = 1/200,,,,,,"
    assert "7 junk rows (lines 36822-36828" in summarize_junk(s.junk)
    assert chunks[0].line[0] == 2 and chunks[-1].line[-1] == 36821
    np.testing.assert_allclose(chunks[0].omega[0], [-0.0991347015, 0.1473057889, 0.0272271363])
    np.testing.assert_allclose(chunks[0].t_s[0], 1403636579.75856)


# ----------------------------------------------------------------------------- EuRoC synthetic
@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_euroc_lf_crlf_and_chunks(tmp_path, newline):
    p = write(tmp_path, "imu.csv", EUROC_IMU_HEADER + "\n" + "\n".join(ROWS) + "\n", newline)
    s = EurocImuStream(p)
    c1 = s.read_all()
    assert len(c1) == 3 and not s.junk
    assert c1.t_ns[0] == 1403636579758555392
    c2 = list(s.chunks(1))
    assert [len(c) for c in c2] == [1, 1, 1]
    np.testing.assert_array_equal(np.concatenate([c.t_ns for c in c2]), c1.t_ns)
    np.testing.assert_array_equal(np.vstack([c.accel for c in c2]), c1.accel)


def test_euroc_junk_inside_is_error(tmp_path):
    rows = ROWS[:1] + [",,,,,,"] + ROWS[1:]
    p = write(tmp_path, "imu.csv", EUROC_IMU_HEADER + "\n" + "\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"imu.csv:3: empty row"):
        EurocImuStream(p).read_all()


def test_euroc_wrong_column_count_names_line_and_column(tmp_path):
    bad = ROWS[1].rsplit(",", 1)[0]
    p = write(tmp_path, "imu.csv", EUROC_IMU_HEADER + "\n" + "\n".join([ROWS[0], bad, ROWS[2]]) + "\n")
    with pytest.raises(InputError, match=r"imu.csv:3: column 7: row has 6 fields; expected 7"):
        EurocImuStream(p).read_all()


def test_euroc_non_numeric_inside(tmp_path):
    bad = ROWS[1].replace("0.14032447186034408", "abc")
    p = write(tmp_path, "imu.csv", EUROC_IMU_HEADER + "\n" + "\n".join([ROWS[0], bad, ROWS[2]]) + "\n")
    with pytest.raises(InputError, match=r":3: column 3: expected a number"):
        EurocImuStream(p).read_all()


def test_euroc_nan_is_error_in_strict_mode(tmp_path):
    bad = ROWS[1].replace("8.033280791666666", "NaN")
    p = write(tmp_path, "imu.csv", EUROC_IMU_HEADER + "\n" + "\n".join([ROWS[0], bad, ROWS[2]]) + "\n")
    with pytest.raises(InputError, match=r":3: column 5: non-finite"):
        EurocImuStream(p).read_all()
    s = EurocImuStream(p, strict=False)
    assert np.isnan(s.read_all().accel[1, 0])


def test_euroc_seconds_in_ns_column(tmp_path):
    rows = ["1403636579.758,0,0,0,0,0,9.81", "1403636579.763,0,0,0,0,0,9.81"]
    p = write(tmp_path, "imu.csv", EUROC_IMU_HEADER + "\n" + "\n".join(rows) + "\n")
    # every row is junk, so the file has no data rows; the message names the first
    with pytest.raises(InputError, match=r"imu.csv:2: column 1: time stamp: expected integer nanoseconds"):
        EurocImuStream(p).read_all()


@pytest.mark.parametrize(
    "text, match",
    [("", "file is empty"), (EUROC_IMU_HEADER + "\n", "header only")],
)
def test_euroc_empty_and_header_only(tmp_path, text, match):
    p = write(tmp_path, "imu.csv", text)
    with pytest.raises(InputError, match=match):
        EurocImuStream(p).read_all()


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        open_imu(tmp_path / "nope.csv")


# ----------------------------------------------------------------------------- generic CSV
def test_xio_csv_real_units():
    p = need("xio_fusion/sensor_data.csv")
    from eskf.io.generic_csv import XIO_COLUMNS, CsvImuStream

    s = CsvImuStream(p, XIO_COLUMNS, time_unit="s", gyro_unit="deg/s", accel_unit="g")
    c = s.read_all()
    assert len(c) == 13514
    assert c.t_ns[1] == 10078907  # "0.010078907" exactly
    np.testing.assert_allclose(c.omega[0, 0], np.radians(0.01644619))
    np.testing.assert_allclose(c.accel[0, 2], 0.9970807 * 9.80665)
    assert 9.6 < np.median(np.linalg.norm(c.accel, axis=1)) < 9.9
    # auto-detection of the x-io header gives the same
    c2 = open_imu(p).read_all()
    np.testing.assert_array_equal(c2.omega, c.omega)


def test_generic_tsv_by_index_ms(tmp_path):
    text = "t_ms\tgx\tgy\tgz\tax\tay\taz\n0\t1\t2\t3\t4\t5\t6\n10.5\t1\t2\t3\t4\t5\t6\n"
    p = write(tmp_path, "imu.tsv", text)
    c = open_imu(p, "csv", columns=list(range(7)), time_unit="ms").read_all()
    np.testing.assert_array_equal(c.t_ns, [0, 10_500_000])
    np.testing.assert_array_equal(c.accel[0], [4, 5, 6])


def test_generic_unknown_column_and_unit(tmp_path):
    p = write(tmp_path, "imu.csv", "a,b,c,d,e,f,g\n0,0,0,0,0,0,9.8\n")
    with pytest.raises(InputError, match="not in the header"):
        open_imu(p, "csv", columns=["t", "b", "c", "d", "e", "f", "g"])
    from eskf.io.generic_csv import CsvImuStream

    with pytest.raises(InputError, match="unknown time unit"):
        CsvImuStream(p, list(range(7)), time_unit="min")


# ----------------------------------------------------------------------------- bags, BROAD
def test_ros1_bag_real():
    p = need("ros1_bag/test1.bag")
    s = open_imu(p)
    c = s.read_all()
    assert s.topic == "/imu/data"
    assert len(c) == 11865
    assert c.t_ns[0] == 1432235497 * 1_000_000_000 + 988949113
    assert np.all(np.diff(c.t_ns) > 0)
    assert 9.5 < np.median(np.linalg.norm(c.accel, axis=1)) < 10.1
    with pytest.raises(InputError, match="has no sensor_msgs/Imu"):
        open_imu(p, topic="/fix").read_all()


def test_broad_real():
    p = need("broad/16_undisturbed_fast_translation_B.mat")
    from eskf.io.broad import read_broad_truth

    c = open_imu(p).read_all()
    rate = 285.71428571
    assert c.t_ns[0] == 0 and abs(c.t_ns[1] - 1e9 / rate) < 1
    assert np.isfinite(c.omega).all()
    tr = read_broad_truth(p)
    assert len(tr) == len(c)
    nan_rows = np.isnan(tr.q_IG[:, 0]).sum()
    assert nan_rows == 3268
    ok = ~np.isnan(tr.q_IG[:, 0])
    np.testing.assert_allclose(np.linalg.norm(tr.q_IG[ok], axis=1), 1.0)


def _write_ros2_bag(path, n=50, topics=("/imu",)):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Imu = ts.types["sensor_msgs/msg/Imu"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    V3 = ts.types["geometry_msgs/msg/Vector3"]
    Q = ts.types["geometry_msgs/msg/Quaternion"]
    cov = np.zeros(9)
    with Writer(path, version=8) as w:
        cons = [w.add_connection(t, Imu.__msgtype__, typestore=ts) for t in topics]
        for k in range(n):
            t_ns = 1_700_000_000_000_000_000 + k * 10_000_000 + 7
            msg = Imu(
                header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="imu"),
                orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=cov,
                angular_velocity=V3(x=0.1 * k, y=0.0, z=0.0),
                angular_velocity_covariance=cov,
                linear_acceleration=V3(x=0.0, y=0.0, z=9.81),
                linear_acceleration_covariance=cov,
            )
            for c in cons:
                w.write(c, t_ns + 1000, ts.serialize_cdr(msg, Imu.__msgtype__))


def test_ros2_bag_roundtrip(tmp_path):
    pytest.importorskip("rosbags")
    bag = tmp_path / "bag2"
    _write_ros2_bag(bag)
    s = open_imu(bag)
    c = s.read_all()
    assert len(c) == 50 and s.topic == "/imu"
    assert c.t_ns[0] == 1_700_000_000_000_000_007  # header stamp, exact
    np.testing.assert_allclose(c.omega[:, 0], 0.1 * np.arange(50))
    c_bag = open_imu(bag, stamp="bag").read_all()
    assert c_bag.t_ns[0] == 1_700_000_000_000_001_007
    two = tmp_path / "two"
    _write_ros2_bag(two, n=5, topics=("/a", "/b"))
    with pytest.raises(InputError, match=r"several IMU topics \['/a', '/b'\]; select one"):
        open_imu(two).read_all()
    assert len(open_imu(two, topic="/b").read_all()) == 5
