"""Rules with one owner each (issue 20 item 3): every entry point gives the owner's answer and
message for the ``phi`` name, the IMU array check and the timestamp policy."""

import numpy as np
import pytest

import eskf
from eskf.config import ConfigError, config_from_mapping
from eskf.discretize import phi_matrix, phi_order

NOISE = eskf.ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
IMU = {
    "gyroscope_noise_density": 1.6968e-4,
    "gyroscope_random_walk": 1.9393e-5,
    "accelerometer_noise_density": 2.0e-3,
    "accelerometer_random_walk": 3.0e-3,
    "update_rate": 200,
}


@pytest.mark.parametrize(("name", "order"), [("expm", 0), ("taylor1", 1), ("taylor12", 12)])
def test_phi_order_of_the_valid_names(name, order):
    assert phi_order(name) == order
    eskf.Propagator(eskf.LocalFrame(), NOISE, phi=name)  # accepted everywhere
    assert config_from_mapping({"imu": IMU, "propagation": {"phi": name}}).propagation.phi == name


@pytest.mark.parametrize("name", ["taylor", "taylor0", "taylorx", "taylor+3", "taylor\u0663", "Expm", "pade", 3, None])
def test_phi_names_refused_alike_by_every_entry_point(name):
    with pytest.raises(ValueError, match=r"unknown phi .*expected 'expm' or 'taylorN' with N >= 1") as owner:
        phi_order(name)
    if isinstance(name, str):
        with pytest.raises(ValueError) as prop:
            eskf.Propagator(eskf.LocalFrame(), NOISE, phi=name)
        assert str(prop.value) == str(owner.value)
        with pytest.raises(ValueError) as direct:
            phi_matrix(np.zeros((15, 15)), 0.1, name)
        assert str(direct.value) == str(owner.value)
    with pytest.raises(ConfigError, match="propagation.phi"):
        config_from_mapping({"imu": IMU, "propagation": {"phi": name}})


def _imu(n=40):
    rec = eskf.simulate_imu(eskf.FigureEightTrajectory(), eskf.LocalFrame(), 100.0, (n - 1) / 100.0)
    return rec.t.copy(), rec.omega_m.copy(), rec.accel_m.copy(), rec.truth.state(0)


def _messages(t, w, a, x0):
    """The error message of each IMU entry point for the same arrays."""
    from eskf.filter import Filter
    from eskf.propagator import prepare_samples

    P0 = np.eye(15) * 1e-4
    calls = {
        "prepare_samples": lambda: prepare_samples(t, w, a),
        "numba": lambda: eskf.Propagator(eskf.LocalFrame(), NOISE).propagate(x0, P0, t, w, a, t_end=0.3),
        "numba generic": lambda: eskf.Propagator(eskf.LocalFrame(), NOISE, phi="taylor6").propagate(
            x0, P0, t, w, a, t_end=0.3),
        "reference": lambda: eskf.Propagator(eskf.LocalFrame(), NOISE, backend="reference").propagate(
            x0, P0, t, w, a, t_end=0.3),
        "predict_pose": lambda: eskf.Propagator(eskf.LocalFrame(), NOISE).predict_pose(x0, t, w, a, 0.3),
        "Filter.feed_imu": lambda: Filter(eskf.Propagator(eskf.LocalFrame(), NOISE), x0, P0).feed_imu(t, w, a),
    }
    out = {}
    for name, call in calls.items():
        with pytest.raises(ValueError) as exc:
            call()
        out[name] = (type(exc.value), str(exc.value))
    return out


def test_imu_shape_errors_are_one_message_everywhere():
    t, w, a, x0 = _imu()
    msgs = _messages(t, w[:-1], a, x0)
    assert {m for _, m in msgs.values()} == {"omega_m and accel_m must have shape (40, 3) to match t; got (39, 3) and (40, 3)"}


@pytest.mark.parametrize("what", ["time", "rate", "force"])
def test_non_finite_imu_samples_are_one_message_everywhere(what):
    t, w, a, x0 = _imu()
    {"time": t, "rate": w[:, 1], "force": a[:, 2]}[what][7] = np.nan
    msgs = _messages(t, w, a, x0)
    expected = ("IMU sample 7: non-finite time nan" if what == "time"
                else f"IMU sample 7 (t={float(t[7])!r}): non-finite rate or specific force")
    cls = eskf.errors.NonFiniteTimeError if what == "time" else eskf.TimestampError
    for name, (typ, msg) in msgs.items():
        assert issubclass(typ, cls), name
        # the Filter says which call: "IMU sample 7 of this call"
        assert msg == (expected.replace("IMU sample 7", "IMU sample 7 of this call") if name == "Filter.feed_imu"
                       else expected), name


def test_decreasing_time_is_one_message_for_every_propagation_backend():
    t, w, a, x0 = _imu()
    t[12] = t[10]
    msgs = _messages(t, w, a, x0)
    msgs.pop("Filter.feed_imu")  # a stream: an older sample is its out_of_order policy (tested in test_filter)
    assert {m for _, m in msgs.values()} == {
        f"sample 12: time stamp {float(t[12])!r} s is earlier than sample 11 at {float(t[11])!r} s (dt = {t[12] - t[11]:.6g} s); "
        "IMU time stamps must increase"}


# ------------------------------------------------------------------ the timestamp policy
def test_timestamp_policy_defaults_per_entry_point():
    from eskf.io.validate import validate_chunks
    from eskf.timestamps import ARRAY_DEFAULTS, FILE_DEFAULTS

    prop = eskf.Propagator(eskf.LocalFrame(), NOISE)
    assert prop.timestamps == ARRAY_DEFAULTS == eskf.timestamps.TimestampPolicy()
    assert (ARRAY_DEFAULTS.duplicates, ARRAY_DEFAULTS.gap_policy) == ("drop", "warn")
    cfg = config_from_mapping({"imu": IMU})
    assert cfg.propagation.timestamp_policy(cfg.gap_threshold_s()) == FILE_DEFAULTS.replace(gap_threshold=0.05)
    assert (FILE_DEFAULTS.duplicates, FILE_DEFAULTS.gap_policy) == ("error", "error")
    import inspect

    sig = inspect.signature(validate_chunks).parameters
    assert (sig["duplicates"].default, sig["gap_policy"].default) == ("error", "error")


def test_the_library_drops_repeated_stamps_and_a_file_refuses_them():
    from eskf.errors import InputError
    from eskf.io._common import ImuChunk
    from eskf.io.validate import validate_chunks

    t, w, a, x0 = _imu()
    t[9] = t[8]
    w[9], a[9] = w[8], a[8]
    r = eskf.Propagator(eskf.LocalFrame(), NOISE).propagate(x0, np.eye(15) * 1e-4, t, w, a)
    assert r.n_duplicates == 1
    ch = ImuChunk(np.rint(t * 1e9).astype(np.int64), w, a, np.arange(t.size) + 1)
    with pytest.raises(InputError, match="duplicate time stamp .*propagation.duplicates: drop"):
        list(validate_chunks([ch], "imu.csv"))
    assert len(list(validate_chunks([ch], "imu.csv", duplicates="drop"))[0]) == t.size - 1


@pytest.mark.parametrize(("kw", "match"), [
    (dict(gap_policy="raise"), r"unknown gap_policy 'raise'; expected one of \('warn', 'error', 'ignore'\)"),
    (dict(duplicates="keep"), r"unknown duplicates 'keep'; expected one of \('drop', 'error'\)"),
    (dict(gap_threshold=0.0), r"gap_threshold must be > 0 s or None, got 0.0"),
    (dict(gap_threshold=float("nan")), r"gap_threshold must be > 0 s or None"),
])
def test_bad_timestamp_policies_are_one_message_everywhere(kw, match):
    from eskf.io.validate import validate_chunks
    from eskf.timestamps import TimestampPolicy

    with pytest.raises(ValueError, match=match):
        TimestampPolicy(**kw)
    if "duplicates" not in kw:
        with pytest.raises(ValueError, match=match):
            eskf.Propagator(eskf.LocalFrame(), NOISE, **kw)
    vkw = {("gap_threshold_s" if k == "gap_threshold" else k): v for k, v in kw.items()}
    with pytest.raises(ValueError, match=match):
        list(validate_chunks([], "imu.csv", **vkw))


def test_gap_policy_actions(caplog):
    import logging

    from eskf.timestamps import TimestampPolicy

    with pytest.raises(eskf.TimestampError, match="a gap"):
        TimestampPolicy(gap_policy="error").report_gaps("a gap", index=None)
    with caplog.at_level(logging.WARNING, logger="eskf"):
        TimestampPolicy(gap_policy="warn").report_gaps("a gap")
        TimestampPolicy(gap_policy="ignore").report_gaps("another gap")
    assert [r.getMessage() for r in caplog.records] == ["a gap"]
    pol = TimestampPolicy(gap_threshold=1)
    assert pol.gap_threshold == 1.0 and isinstance(pol.gap_threshold, float)
    with pytest.raises(AttributeError):
        pol.gap_policy = "error"
