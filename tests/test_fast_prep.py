"""The compiled preparation of a call (validation, nodes, interpolated inputs) equals the numpy
reference to a few ulp (the same formulas; compiled code may round a product-sum differently),
and its failures raise the reference's errors."""

import numpy as np
import pytest

import eskf

pytest.importorskip("numba")

FRAME = eskf.LocalFrame()
NOISE = eskf.ImuNoise(1e-3, 1e-4, 1e-2, 1e-3)


def _pair(**kw):
    return eskf.Propagator(FRAME, NOISE, **kw), eskf.Propagator(FRAME, NOISE, backend="reference", **kw)


@pytest.mark.parametrize("model", ["cubic", "linear", "hold"])
@pytest.mark.parametrize("span", [(0.0123, 0.77), (0.0, 1.0), (0.5, 0.5), (0.2, 0.2025)])
def test_prepare_equals_reference(model, span):
    rec = eskf.simulate_imu(eskf.FigureEightTrajectory(), FRAME, 200.0, 1.0)
    rng = np.random.default_rng(0)
    t = rec.t + rng.uniform(-1e-4, 1e-4, rec.t.shape)  # jittered stamps
    t[0], t[-1] = 0.0, 1.0
    t = np.insert(t, 40, t[40])  # a duplicate stamp
    w = np.insert(rec.omega_m, 40, rec.omega_m[40], axis=0)
    a = np.insert(rec.accel_m, 40, rec.accel_m[40], axis=0)
    fast, ref = _pair(sample_model=model, gap_threshold=0.004, gap_policy="ignore")
    got = fast._prepare(span[0], span[1], t, w, a, None)
    want = ref._prepare(span[0], span[1], t, w, a, None)
    np.testing.assert_array_equal(got[0], want[0])  # the nodes themselves are exact
    for x, y in zip(got[1:4], want[1:4], strict=True):
        np.testing.assert_allclose(x, y, rtol=4e-16 * 8, atol=1e-15)
    assert got[4:] == want[4:]


@pytest.mark.parametrize(
    "mutate, error, match",
    [
        (lambda t, w: t.__setitem__(7, t[5]), eskf.TimestampError, "sample 7"),
        (lambda t, w: w.__setitem__((3, 1), np.nan), eskf.TimestampError, "sample 3"),
        (lambda t, w: None, eskf.CoverageError, "cover"),
    ],
)
def test_prepare_errors_match_reference(mutate, error, match):
    rec = eskf.simulate_imu(eskf.StaticTrajectory(), FRAME, 100.0, 0.2)
    t, w = rec.t.copy(), rec.omega_m.copy()
    mutate(t, w)
    t_end = 0.5 if error is eskf.CoverageError else None
    for prop in _pair():
        with pytest.raises(error, match=match):
            prop.propagate(eskf.NominalState.identity(), np.eye(15), t, w, rec.accel_m, t_end=t_end)
