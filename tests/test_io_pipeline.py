"""Chunked propagation equals one propagation over the whole stream; output selection."""

from __future__ import annotations

import numpy as np
import pytest

from eskf.config import config_from_mapping
from eskf.errors import InputError
from eskf.io._common import ImuChunk
from eskf.io.pipeline import propagate_stream
from eskf.io.validate import StreamCounters, validate_chunks

IMU = {
    "gyroscope_noise_density": 1.6968e-4,
    "gyroscope_random_walk": 1.9393e-5,
    "accelerometer_noise_density": 2.0e-3,
    "accelerometer_random_walk": 3.0e-3,
    "update_rate": 200,
}


@pytest.fixture(scope="module")
def rec():
    from eskf import simulate as sim
    from eskf.frames import LocalFrame

    r = sim.simulate_imu(sim.FigureEightTrajectory(), LocalFrame(), rate_hz=200.0, duration=1.5, noise=None)
    t_ns = 10**15 + np.rint(r.t * 1e9).astype(np.int64)
    return r, t_ns


def _chunks(t_ns, w, a, size):
    for s in range(0, t_ns.size, size):
        e = min(t_ns.size, s + size)
        yield ImuChunk(t_ns[s:e], w[s:e], a[s:e], np.arange(s, e) + 2)


def _run(cfg, r, t_ns, size, block, t0_off, t1_off, every=1, at=None, cov="full"):
    out = []
    st = r.truth.state(0).replace(t=0.0)
    t0 = int(t_ns[0]) + t0_off
    # the truth at t0 (t0_off is a multiple of the sample period here)
    k0 = t0_off // 5_000_000
    st = r.truth.state(k0).replace(t=0.0)
    summ = propagate_stream(
        cfg.propagator(), st, cfg.initial_covariance(), _chunks(t_ns, r.omega_m, r.accel_m, size),
        t0, int(t_ns[0]) + t1_off, every=every, at_ns=at, covariance=cov, on_output=out.append, block=block,
    )
    return summ, out


def test_chunking_is_exact(rec):
    r, t_ns = rec
    cfg = config_from_mapping({"imu": IMU})
    t0_off, t1_off = 50_000_000, 1_212_345_678
    ref, out_ref = _run(cfg, r, t_ns, 10_000, 10_000, t0_off, t1_off)
    # one propagator call over the whole stream
    t_rel = (t_ns - (t_ns[0] + t0_off)) * 1e-9
    one = cfg.propagator().propagate(
        r.truth.state(10).replace(t=0.0), cfg.initial_covariance(), t_rel, r.omega_m, r.accel_m,
        t_end=(t1_off - t0_off) * 1e-9,
    )
    for summ in [ref] + [_run(cfg, r, t_ns, size, block, t0_off, t1_off)[0] for size, block in [(7, 5), (64, 1000), (300, 3)]]:
        np.testing.assert_allclose(summ.final_state.p, one.state.p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(summ.final_state.q, one.state.q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(summ.final_P, one.P, rtol=1e-10, atol=1e-18)
    _, out = _run(cfg, r, t_ns, 7, 5, t0_off, t1_off)
    np.testing.assert_array_equal(np.concatenate([o.t_ns for o in out]), np.concatenate([o.t_ns for o in out_ref]))
    # outputs: the start, every sample inside, and the end (not a sample)
    t_all = np.concatenate([o.t_ns for o in out_ref])
    assert t_all[0] == t_ns[10] and t_all[-1] == t_ns[0] + 1_212_345_678
    assert np.all(np.diff(t_all) > 0)
    # noiseless data + exact start: the propagated pose follows the truth
    k = int(np.searchsorted(t_ns, t_all[-2]))
    p_last = np.concatenate([o.p_G for o in out_ref])[-2]
    np.testing.assert_allclose(p_last, r.truth.p[k], atol=2e-3)


def test_every_and_at(rec):
    r, t_ns = rec
    cfg = config_from_mapping({"imu": IMU})
    summ, out = _run(cfg, r, t_ns, 50, 40, 0, 1_000_000_000, every=20, cov="diag")
    t = np.concatenate([o.t_ns for o in out])
    np.testing.assert_array_equal(t, t_ns[0] + np.arange(0, 201, 20) * 5_000_000)
    assert out[0].P is None and out[0].P_diag.shape[1] == 15
    at = t_ns[0] + np.array([-5, 0, 123_456_789, 400_000_000, 2_000_000_000])
    summ2, out2 = _run(cfg, r, t_ns, 50, 40, 0, 1_000_000_000, at=at)
    t2 = np.concatenate([o.t_ns for o in out2])
    np.testing.assert_array_equal(t2, at[1:4])
    # the state at an --at time equals the one from the every-N run at the same sample time
    p_every = np.concatenate([o.p_G for o in out])[np.searchsorted(t, at[3])]
    np.testing.assert_allclose(np.concatenate([o.p_G for o in out2])[2], p_every, atol=1e-12)


def test_start_outside_stream(rec):
    r, t_ns = rec
    cfg = config_from_mapping({"imu": IMU})
    with pytest.raises(InputError, match="before the first IMU sample"):
        _run(cfg, r, t_ns, 50, 40, -10, 100_000_000)
    with pytest.raises(InputError, match="after the last IMU sample"):
        _run(cfg, r, t_ns, 50, 40, 0, 9_000_000_000)


def _chunk(t):
    t = np.asarray(t, dtype=np.int64)
    n = t.size
    return ImuChunk(t, np.zeros((n, 3)), np.zeros((n, 3)), np.arange(n) + 2)


def test_validate_across_chunk_borders():
    chunks = [_chunk([0, 5_000_000, 10_000_000]), _chunk([10_000_000, 15_000_000])]
    with pytest.raises(InputError, match=r"imu:2: column 1: duplicate time stamp \(same as line 4\)"):
        list(validate_chunks(chunks, "imu", time_unit="ns"))
    c = StreamCounters()
    out = list(validate_chunks([_chunk([0, 5_000_000, 10_000_000]), _chunk([10_000_000, 15_000_000])], "imu", duplicates="drop", counters=c))
    assert sum(len(o) for o in out) == 4 and c.n_duplicates_dropped == 1
    with pytest.raises(InputError, match="goes backwards"):
        list(validate_chunks([_chunk([0, 5_000_000]), _chunk([4_000_000])], "imu"))
    with pytest.raises(InputError, match=r"imu:4: column 1: gap of 0.100000 s"):
        list(validate_chunks([_chunk([0, 5_000_000, 105_000_000])], "imu", gap_threshold_s=0.05))
    with pytest.raises(InputError, match="median sample rate .*wrong time unit"):
        list(validate_chunks([_chunk([0, 5, 10, 15])], "imu", time_unit="ns"))


@pytest.mark.parametrize("model", ["cubic", "linear", "hold"])
def test_chunking_is_exact_for_every_sample_model(rec, model):
    """The blocks carry the sample model's stencil (eskf.propagator.sample_stencil) as context:
    any chunking, and output times at samples (--at), equal one call over the whole stream."""
    r, t_ns = rec
    cfg = config_from_mapping({"imu": IMU})
    base = cfg.propagator()
    prop = type(base)(base.frame, base.noise, sample_model=model)
    t0_off, t1_off = 50_000_000, 1_212_345_678
    st = r.truth.state(10).replace(t=0.0)
    t_rel = (t_ns - (t_ns[0] + t0_off)) * 1e-9
    one = prop.propagate(st, cfg.initial_covariance(), t_rel, r.omega_m, r.accel_m, t_end=(t1_off - t0_off) * 1e-9)
    at = np.array([t_ns[60], t_ns[123], t_ns[0] + t1_off])
    for size, block, at_ns in [(7, 5, None), (300, 3, None), (64, 1000, None), (9, 4, at)]:
        summ = propagate_stream(prop, st, cfg.initial_covariance(), _chunks(t_ns, r.omega_m, r.accel_m, size),
                                int(t_ns[0]) + t0_off, int(t_ns[0]) + t1_off, at_ns=at_ns, block=block)
        np.testing.assert_allclose(summ.final_state.p, one.state.p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(summ.final_state.q, one.state.q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(summ.final_P, one.P, rtol=1e-10, atol=1e-18)
