"""The interpolation stencil has one owner (``eskf.propagator.sample_stencil``) and a Filter fed
sample by sample equals Propagator.propagate over the same samples for every sample model,
including propagations that end exactly at a sample (an interval end) and between two samples."""

import numpy as np
import pytest

from eskf import (
    CoverageError,
    FigureEightTrajectory,
    ImuNoise,
    LocalFrame,
    Propagator,
    simulate_imu,
)
from eskf.filter import Filter
from eskf.propagator import SAMPLE_MODELS, sample_stencil

NOISE = ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
FRAME = LocalFrame()
P0 = np.diag(np.array([5e-3] * 3 + [1e-3] * 3 + [5e-2] * 3 + [2e-2] * 3 + [2e-2] * 3) ** 2)


@pytest.fixture(scope="module")
def rec():
    return simulate_imu(FigureEightTrajectory(), FRAME, 200.0, 0.4, noise=NOISE, rng=11)


@pytest.mark.parametrize("model", SAMPLE_MODELS)
def test_filter_fed_sample_by_sample_equals_propagate_over_the_same_samples(rec, model):
    prop = Propagator(FRAME, NOISE, sample_model=model)
    t, w, a = rec.t, rec.omega_m, rec.accel_m
    x0 = rec.truth.state(0)
    # stops exactly at samples (interval ends) and between samples, in time order
    stops = [float(t[3]), float(t[4]), 0.5 * float(t[9] + t[10]), float(t[10]), float(t[30]) + 1e-3,
             float(t[31]), float(t[60])]
    filt = Filter(prop, x0, P0, buffer_margin=sample_stencil(model).before)
    ref_state, ref_P = x0, P0
    done = 0
    for i in range(t.size):
        filt.feed_imu(t[i], w[i], a[i])
        while done < len(stops) and filt.can_propagate_to(stops[done]):
            filt.propagate_to(stops[done])
            # the reference: the same pieces, each over the whole stream
            r = prop.propagate(ref_state, ref_P, t, w, a, t_end=stops[done])
            ref_state, ref_P = r.state, r.P
            scale = np.maximum(np.abs(ref_state.to_vector()), 1.0)
            assert np.max(np.abs(filt.state.to_vector() - ref_state.to_vector()) / scale) <= 1e-12, (model, done)
            assert np.max(np.abs(filt.P - ref_P)) <= 1e-12 * np.max(np.abs(ref_P)), (model, done)
            done += 1
    assert done == len(stops)
    assert filt.counters.short_stencil == 0


@pytest.mark.parametrize("model", SAMPLE_MODELS)
def test_a_call_given_the_stencil_equals_the_whole_stream_call_and_one_sample_fewer_does_not(rec, model):
    """The contract of ``Propagator.stencil``: ``before`` samples at or before the start, ``after``
    at or after the end are enough; with one fewer after, the call differs or cannot be made."""
    prop = Propagator(FRAME, NOISE, sample_model=model)
    assert prop.stencil == sample_stencil(model)[:2]
    st = sample_stencil(model)
    t, w, a = rec.t, rec.omega_m, rec.accel_m
    x0 = rec.truth.state(0).replace(t=float(t[20]))
    for t_end in (float(t[40]), 0.5 * float(t[40] + t[41])):
        whole = prop.propagate(x0, P0, t, w, a, t_end=t_end)
        lo = 20 - (st.before - 1)
        hi = int(np.searchsorted(t, t_end, side="left")) + st.after
        part = prop.propagate(x0, P0, t[lo:hi], w[lo:hi], a[lo:hi], t_end=t_end)
        np.testing.assert_allclose(part.state.to_vector(), whole.state.to_vector(), rtol=0, atol=1e-13)
        np.testing.assert_allclose(part.P, whole.P, rtol=1e-12, atol=1e-20)
        try:
            short = prop.propagate(x0, P0, t[lo:hi - 1], w[lo:hi - 1], a[lo:hi - 1], t_end=t_end)
        except CoverageError:
            continue
        assert np.abs(short.state.to_vector() - whole.state.to_vector()).max() > 1e-12


def test_stencil_values():
    assert sample_stencil("cubic") == (2, 2, 4)
    assert sample_stencil("linear") == (1, 1, 2)
    assert sample_stencil("hold") == (1, 1, 1)
    with pytest.raises(ValueError, match="sample_model"):
        sample_stencil("spline")
