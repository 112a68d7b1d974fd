"""BROAD trials as ground truth / initial state: the optical reference's frame and quaternion
convention checked on the data, a short propagation from it, the CLI's --init/--truth, bad fields.

Real-data tests skip when ``../shared/data/broad`` is absent. Cite Laidig et al., Data 6(7), 2021.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eskf import ImuNoise, InputError, LocalFrame, NominalState, Propagator
from eskf.alignment import estimate_biases, static_segment
from eskf.cli import main
from eskf.quaternion import quat_inverse, quat_log, quat_multiply, quat_to_rot

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
RATE = 285.71428571428572
NOISE = ImuNoise(2.0e-4, 2.0e-5, 2.0e-3, 4.0e-4)  # configs/broad.yaml (assumed densities)


def need(rel: str) -> Path:
    p = DATA / rel
    if not p.exists():
        pytest.skip(f"shared data {p} not available")
    return p


def load(name):
    from eskf.io._common import concat_chunks
    from eskf.io.broad import BroadImuStream, read_broad_truth

    p = need(f"broad/{name}.mat")
    return p, read_broad_truth(p), concat_chunks(list(BroadImuStream(p).chunks()))


TRIALS = ["05_undisturbed_slow_rotation_with_breaks_B", "10_undisturbed_slow_translation_A",
          "16_undisturbed_fast_translation_B", "21_undisturbed_fast_combined"]


@pytest.mark.parametrize("name", TRIALS)
def test_reference_attitude_is_jpl_q_IG_of_an_enu_world(name):
    """At rest (the first 20 s) the accelerometer reads C(q_IG) [0, 0, g]: opt_quat (w, x, y, z)
    reordered to x, y, z, w are the JPL q_IG numbers for {G} = ENU. The conjugate convention
    (world-to-body) predicts the horizontal components with the wrong sign."""
    _, tr, ch = load(name)
    n = int(20 * RATE)
    ok = np.isfinite(tr.q_IG[:n]).all(axis=1)
    f_meas = ch.accel[:n][ok].mean(axis=0)
    up = np.array([0.0, 0.0, 9.81])
    f_jpl = np.mean([quat_to_rot(q) @ up for q in tr.q_IG[:n][ok]], axis=0)
    f_conj = np.mean([quat_to_rot(q).T @ up for q in tr.q_IG[:n][ok]], axis=0)
    assert np.linalg.norm(f_meas - f_jpl) < 0.08  # the accelerometer bias and alignment, ~0.03
    if name.startswith("10_"):  # tilted enough to tell the two apart (0.45 m/s^2 horizontal)
        assert np.linalg.norm(f_meas - f_conj) > 0.5


@pytest.mark.parametrize("name", TRIALS[:2])
def test_short_propagation_from_the_reference_stays_on_it(name):
    """1 s from the reference at t = 40, 60, 80 s (biases from the first 20 s at rest): attitude
    within 0.02 rad while turning up to 2 rad, position within 0.1 m (slow trials; the unknown
    lever arm of opt_pos is part of this)."""
    from eskf.io.initial_state import interpolate_state

    _, tr, ch = load(name)
    n = int(20 * RATE)
    frame = LocalFrame(gravity=[0.0, 0.0, -9.81])
    seg = static_segment(ch.t_ns[:n], ch.omega[:n], ch.accel[:n])
    mid = interpolate_state(tr, int(ch.t_ns[n // 2]))
    est = estimate_biases(seg, mid.q_IG, frame, mid.p_G, NOISE, 0.01)
    prop = Propagator(frame, NOISE, backend="reference")
    turned = []
    for t0 in (40.0, 60.0, 80.0):
        ini = interpolate_state(tr, int(t0 * 1e9))
        s0 = NominalState(q=ini.q_IG, bg=est.bg, v=ini.v_G, ba=est.ba, p=ini.p_G, t=t0)
        m = (ch.t_ns >= int((t0 - 0.02) * 1e9)) & (ch.t_ns <= int((t0 + 1.02) * 1e9))
        r = prop.propagate(s0, np.eye(15) * 1e-4, ch.t_ns[m] * 1e-9, ch.omega[m], ch.accel[m], t_end=t0 + 1.0)
        end = interpolate_state(tr, int((t0 + 1.0) * 1e9))
        assert np.linalg.norm(quat_log(quat_multiply(end.q_IG, quat_inverse(r.state.q)))) < 0.02
        assert np.linalg.norm(end.p_G - r.state.p) < 0.1
        turned.append(np.linalg.norm(quat_log(quat_multiply(end.q_IG, quat_inverse(ini.q_IG)))))
    assert max(turned) > 0.1  # the windows move: a wrong convention would not stay within 0.02 rad


def test_cli_broad_as_init_and_truth(tmp_path, capsys):
    mat = need("broad/10_undisturbed_slow_translation_A.mat")
    out = tmp_path / "b.txt"
    rc = main(["propagate", str(mat), "--config", str(ROOT / "configs" / "broad.yaml"), "--init", str(mat),
               "--truth", str(mat), "--biases-from-static", "20", "--from", "+40", "--to", "+1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "initial state from pose file (velocity by central difference)" in err
    assert "biases from static segment: bg = [" in err
    e = float(err.split("final position error vs truth ")[1].split()[0])
    assert e < 0.1
    rows = np.loadtxt(out)
    assert rows.shape[1] == 8 and abs(rows[0, 0] - 40.0) < 1e-6


def test_cli_broad_init_inside_an_occlusion(tmp_path, capsys):
    mat = need("broad/16_undisturbed_fast_translation_B.mat")
    from eskf.io.broad import read_broad_truth

    tr = read_broad_truth(mat)
    bad = np.flatnonzero(~np.isfinite(tr.q_IG).all(axis=1))
    i = int(bad[len(bad) // 2])
    out = tmp_path / "o" / "x.txt"
    out.parent.mkdir()
    rc = main(["propagate", str(mat), "--config", str(ROOT / "configs" / "broad.yaml"), "--init", str(mat),
               "--from", f"{tr.t_ns[i] * 1e-9:.9f}", "--to", "+1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert f"{mat}:" in err and "no valid attitude at" in err and "Traceback" not in err
    assert list(out.parent.iterdir()) == []


def _fake_trial(path, **fields):
    import scipy.io

    n = 600
    d = {"imu_gyr": np.zeros((n, 3)), "imu_acc": np.tile([0.0, 0.0, 9.81], (n, 1)),
         "opt_quat": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), "opt_pos": np.zeros((n, 3)), "sampling_rate": 200.0}
    d.update(fields)
    scipy.io.savemat(path, d)
    return path


@pytest.mark.parametrize("as_what", ["imu", "init", "truth"])
def test_string_sampling_rate_is_exit_2_naming_file_and_field(tmp_path, capsys, as_what):
    bad = _fake_trial(tmp_path / "bad.mat", sampling_rate="fast")
    good = _fake_trial(tmp_path / "good.mat")
    imu = bad if as_what == "imu" else good
    argv = ["propagate", str(imu), "--config", str(ROOT / "configs" / "broad.yaml")]
    argv += ["--init", str(bad)] if as_what == "init" else ["--init-static", "1"]
    if as_what == "truth":
        argv += ["--truth", str(bad)]
    outdir = tmp_path / "o"
    outdir.mkdir()
    rc = main(argv + ["--to", "+1", "--out", str(outdir / "t.txt")])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"eskf: error: {bad}: field 'sampling_rate' is ['fast']"), err
    assert "expected one positive number [Hz]" in lines[-1] and "Traceback" not in err
    assert list(outdir.iterdir()) == []


def test_bad_fields_name_the_field(tmp_path):
    from eskf.io.broad import BroadImuStream, read_broad_truth

    with pytest.raises(InputError, match=r"bad\.mat: field 'opt_quat' has shape \(600, 3\); expected an N×4 array"):
        read_broad_truth(_fake_trial(tmp_path / "bad.mat", opt_quat=np.zeros((600, 3))))
    with pytest.raises(InputError, match=r"field 'imu_gyr' holds <U\d+ values; expected an N×3 numeric array"):
        list(BroadImuStream(_fake_trial(tmp_path / "bad2.mat", imu_gyr="abc")).chunks())
    with pytest.raises(InputError, match=r"field 'sampling_rate' is -5\.0; expected a positive rate"):
        read_broad_truth(_fake_trial(tmp_path / "bad3.mat", sampling_rate=-5.0))
