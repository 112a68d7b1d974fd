"""The public names of the top level of ``eskf`` that users rely on (docs/getting-started.md
documents them; all are in ``eskf.__all__``), and the names that moved to their modules."""

import importlib

import pytest

import eskf

PUBLIC_NAMES = [
    # state, noise, frames
    "NominalState", "ClonePose", "ImuNoise", "LocalFrame", "EcefFrame", "InertialFrame",
    # discretize, propagator, batch, clones, update, hooks, filter
    "discretize", "Propagator", "PropagationResult", "propagate_batch", "StateBatch", "augment_clone",
    "remove_clone", "Measurement", "UpdateHook", "UpdateResult", "ekf_update", "ZeroVelocityUpdate",
    "PositionUpdate", "PoseUpdate", "RelativePoseUpdate", "Filter",
    # simulate, errors
    "StaticTrajectory", "ConstantRotationTrajectory", "CircleTrajectory", "FigureEightTrajectory",
    "EcefTrajectory", "simulate_imu", "EskfError", "InputError", "ConfigError", "TimestampError",
    "CoverageError",
]


@pytest.mark.parametrize("name", PUBLIC_NAMES)
def test_reexported(name):
    """Every promised public name is importable from ``eskf`` and listed in ``eskf.__all__``."""
    assert hasattr(eskf, name), f"eskf.{name} missing"
    assert name in eskf.__all__, f"eskf.{name} not in eskf.__all__"


@pytest.mark.parametrize("module", ["quaternion", "state", "noise", "gravity", "frames", "integrators",
                                    "discretize", "propagator", "clones", "update", "health", "simulate",
                                    "errors"])
def test_public_modules_exist(module):
    """The modules named by the README exist (``eskf.gravity`` holds the gravity models)."""
    importlib.import_module(f"eskf.{module}")


def test_gravity_module_models():
    """eskf.gravity.ConstantGravity(vector) and Wgs84Gravitation() as the README names them."""
    gravity = importlib.import_module("eskf.gravity")
    assert hasattr(gravity, "ConstantGravity") and hasattr(gravity, "Wgs84Gravitation")


def test_state_slices():
    """Error-state layout [δθ, b̃g, ṽ, b̃a, p̃] and clone layout [δθ_c, p̃_c] after the IMU block."""
    from eskf import state

    assert (state.THETA, state.BG, state.V, state.BA, state.P) == (
        slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))
    assert state.clone_slice(0) == slice(15, 21)
    assert state.clone_slice(2, "theta") == slice(27, 30)
    assert state.clone_slice(2, "p") == slice(30, 33)


def test_state_boxplus_boxminus_match_oracle():
    """NominalState ⊞/⊟ follow q = exp_q(δθ) ⊗ q̂ (oracle) and round-trip; to_vector is [q,bg,v,ba,p]."""
    import numpy as np
    import oracles as o

    rng = np.random.default_rng(5)
    x = eskf.NominalState(q=o.qnormalize(rng.normal(size=4)), bg=rng.normal(size=3), v=rng.normal(size=3),
                          ba=rng.normal(size=3), p=rng.normal(size=3))
    dx = rng.normal(size=15) * 0.3
    y = x.boxplus(dx)
    np.testing.assert_allclose(o.rotmat(y.q), o.rotmat(o.qmul(o.qexp(dx[:3]), x.q)), atol=1e-14)
    np.testing.assert_allclose(y.boxminus(x), dx, atol=1e-13)
    np.testing.assert_allclose(x.to_vector(), np.r_[x.q, x.bg, x.v, x.ba, x.p], atol=0)


def test_all_is_small_and_resolves():
    """Issue 20: the top level is the types and entry points (was 84 names); every one resolves."""
    assert len(eskf.__all__) == len(set(eskf.__all__)) <= 45
    for name in eskf.__all__:
        assert getattr(eskf, name) is not None, name
    assert set(PUBLIC_NAMES) <= set(eskf.__all__)


@pytest.mark.parametrize("name", sorted(eskf._MOVED))
def test_moved_top_level_names_warn_and_resolve(name):
    """A name that left the top level still resolves, to the object of its module, with a
    DeprecationWarning that names the replacement; it is not in ``__all__`` any more."""
    module, attr, use = eskf._MOVED[name]
    with pytest.warns(DeprecationWarning, match=rf"eskf\.{name} is deprecated at the top level.*use {use.split('(')[0]}"):
        obj = getattr(eskf, name)
    assert obj is getattr(importlib.import_module(f"eskf.{module}"), attr)
    assert name not in eskf.__all__


def test_from_import_of_a_moved_name_warns():
    with pytest.warns(DeprecationWarning, match="use eskf.state.P"):
        from eskf import P_BLOCK
    assert P_BLOCK == slice(12, 15)


def test_old_hamilton_converters_warn_and_agree_with_the_keyword():
    """quat_{from,to}_hamilton_{xyzw,wxyz} -> quat_{from,to}_hamilton(q, scalar_first=...)."""
    import numpy as np

    from eskf import quaternion as Q

    q = Q.quat_normalize(np.array([0.3, -0.2, 0.5, 0.8]))
    wxyz = np.r_[q[3], q[:3]]
    cases = [
        ("quat_to_hamilton_xyzw", q, q),
        ("quat_from_hamilton_xyzw", q, q),
        ("quat_to_hamilton_wxyz", q, wxyz),
        ("quat_from_hamilton_wxyz", wxyz, q),
    ]
    for old, arg, expected in cases:
        with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated.*quat_(from|to)_hamilton\(q"):
            np.testing.assert_allclose(getattr(Q, old)(arg), expected, atol=1e-15)
