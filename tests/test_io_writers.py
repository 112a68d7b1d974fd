"""Writers (TUM, EuRoC state, CSV, NPZ) and atomic outputs."""

from __future__ import annotations

import numpy as np
import pytest

from eskf.errors import InputError
from eskf.io._atomic import AtomicOutputs, check_outputs_distinct
from eskf.io.initial_state import read_pose_or_state
from eskf.io.writers import CSV_HEADER, CovarianceWriter, TrajectoryWriter


def _rows(n=5, seed=1):
    rng = np.random.default_rng(seed)
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    t = 1403636579758560000 + np.arange(n, dtype=np.int64) * 5_000_001
    return t, q, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), rng.standard_normal((n, 3))


def test_tum_roundtrip_q_unchanged(tmp_path):
    t, q, p, v, bg, ba = _rows()
    path = tmp_path / "traj.txt"
    with open(path, "w") as fh:
        w = TrajectoryWriter(fh, "tum")
        w.write(t[:2], q[:2], p[:2])
        w.write(t[2:], q[2:], p[2:])
    lines = path.read_text().splitlines()
    assert lines[0] == "# timestamp tx ty tz qx qy qz qw"
    assert lines[1].split()[0] == "1403636579.758560000"
    back = read_pose_or_state(path)
    np.testing.assert_array_equal(back.t_ns, t)
    np.testing.assert_allclose(back.q_IG, q, atol=1e-11)  # the JPL numbers, not conjugated
    np.testing.assert_allclose(back.p_G, p, atol=1e-9)
    arr = np.loadtxt(path)  # what evo's TUM reader does
    assert arr.shape == (5, 8)


def test_euroc_state_roundtrip(tmp_path):
    t, q, p, v, bg, ba = _rows()
    path = tmp_path / "state.csv"
    with open(path, "w") as fh:
        TrajectoryWriter(fh, "euroc").write(t, q, p, v, bg, ba)
    back = read_pose_or_state(path)
    np.testing.assert_array_equal(back.t_ns, t)
    np.testing.assert_allclose(back.q_IG, q, atol=1e-8)
    np.testing.assert_allclose(back.v_G, v, atol=1e-8)
    np.testing.assert_allclose(back.ba, ba, atol=1e-8)


def test_csv_sigma_columns(tmp_path):
    t, q, p, v, bg, ba = _rows(2)
    Pd = np.tile(np.arange(1, 16, dtype=float) ** 2, (2, 1))
    path = tmp_path / "out.csv"
    with open(path, "w") as fh:
        TrajectoryWriter(fh, "csv").write(t, q, p, v, bg, ba, Pd)
    head, first = path.read_text().splitlines()[:2]
    assert head == CSV_HEADER and len(head.split(",")) == 32
    vals = [float(x) for x in first.split(",")[17:]]
    np.testing.assert_allclose(vals, np.arange(1, 16))


@pytest.mark.parametrize("kind", ["full", "diag"])
def test_covariance_npz_streamed(tmp_path, kind):
    rng = np.random.default_rng(0)
    P = rng.standard_normal((7, 15, 15))
    t = np.arange(7, dtype=np.int64) * 1000 + 10**18
    w = CovarianceWriter(tmp_path / "c.npz", kind=kind)
    w.write(t[:3], P[:3])
    w.write(t[3:], P[3:])
    w.close()
    d = np.load(tmp_path / "c.npz")
    np.testing.assert_array_equal(d["t_ns"], t)
    np.testing.assert_allclose(d["t"], t * 1e-9)
    assert str(d["error_state_order"]) == "theta,bg,v,ba,p" and str(d["kind"]) == kind
    if kind == "full":
        np.testing.assert_array_equal(d["P"], P)
    else:
        np.testing.assert_array_equal(d["P_diag"], np.diagonal(P, axis1=1, axis2=2))


def test_atomic_outputs_commit_and_abort(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    with AtomicOutputs() as outs:
        outs.open(a).write("A")
        outs.open(b).write("B")
        assert not a.exists()
    assert a.read_text() == "A" and b.read_text() == "B"
    c = tmp_path / "c.txt"
    with pytest.raises(RuntimeError):
        with AtomicOutputs() as outs:
            outs.open(c).write("partial")
            raise RuntimeError("boom")
    assert not c.exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt", "b.txt"]  # no temporaries left


def test_refuse_output_equal_to_input(tmp_path):
    inp = tmp_path / "imu.csv"
    inp.write_text("x")
    with pytest.raises(InputError, match="output path is an input file"):
        check_outputs_distinct([tmp_path / "." / "imu.csv"], [inp])
    with pytest.raises(InputError, match="same path is given for two outputs"):
        check_outputs_distinct([tmp_path / "o.txt", tmp_path / "o.txt"], [inp])
    with pytest.raises(InputError, match="does not exist"):
        check_outputs_distinct([tmp_path / "nodir" / "o.txt"], [inp])
