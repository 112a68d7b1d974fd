"""eskf — the IMU propagation core of an MSCKF-style error-state Kalman filter.

JPL quaternions ``q_IG`` (xyzw), error state ``[δθ, b̃_g, ṽ, b̃_a, p̃]``, local / ECEF / inertial
frame models, Van Loan discretisation, stochastic cloning and a pluggable update hook.
See :mod:`eskf.conventions` for every convention and formula.

The package's own names are the types and entry points a filter is built from (``__all__``, by
group below); everything else lives in its module: the quaternion algebra and the Hamilton/scipy
converters in :mod:`eskf.quaternion`, the error-state layout (``THETA``, ``clone_slice``, ...) in
:mod:`eskf.state`, gravity models in :mod:`eskf.earth`, covariance health in :mod:`eskf.health`.
The names that were also at the top level before remain importable from here for one release,
with a ``DeprecationWarning`` naming their module.

Heavy or optional parts load lazily: ``eskf.io`` (readers/writers), ``eskf.cli``, ``eskf.viz``
(rerun), ``eskf.config``.
"""

from __future__ import annotations

from .batch import StateBatch, propagate_batch
from .clones import augment_clone, remove_clone
from .discretize import discretize
from .errors import (
    ArgumentError,
    ArgumentTypeError,
    BlockKeyError,
    CloneIndexError,
    ConfigError,
    CovarianceError,
    CoverageError,
    EskfError,
    InputError,
    MeasurementError,
    NonFiniteError,
    NonFiniteTimeError,
    TimestampError,
)
from .filter import Filter
from .frames import EcefFrame, InertialFrame, LocalFrame
from .hooks import PoseUpdate, RelativePoseUpdate
from .noise import ImuNoise
from .propagator import PropagationResult, Propagator
from .simulate import (
    CircleTrajectory,
    ConstantRotationTrajectory,
    EcefTrajectory,
    FigureEightTrajectory,
    StaticTrajectory,
    simulate_imu,
)
from .state import ClonePose, NominalState
from .update import (
    Measurement,
    PositionUpdate,
    UpdateHook,
    UpdateResult,
    ZeroVelocityUpdate,
    ekf_update,
)

__version__ = "0.1.0"

__all__ = [
    # the state and the sensor
    "NominalState",
    "ClonePose",
    "ImuNoise",
    # frame models
    "LocalFrame",
    "EcefFrame",
    "InertialFrame",
    # propagation
    "Propagator",
    "PropagationResult",
    "discretize",
    "propagate_batch",
    "StateBatch",
    # the streaming filter, clones and updates
    "Filter",
    "augment_clone",
    "remove_clone",
    "Measurement",
    "UpdateHook",
    "UpdateResult",
    "ekf_update",
    "PoseUpdate",
    "RelativePoseUpdate",
    "PositionUpdate",
    "ZeroVelocityUpdate",
    # simulation
    "simulate_imu",
    "StaticTrajectory",
    "ConstantRotationTrajectory",
    "CircleTrajectory",
    "FigureEightTrajectory",
    "EcefTrajectory",
    # errors (each a subclass of the matching built-in)
    "EskfError",
    "InputError",
    "ConfigError",
    "TimestampError",
    "CoverageError",
    "ArgumentError",
    "ArgumentTypeError",
    "CovarianceError",
    "MeasurementError",
    "NonFiniteError",
    "NonFiniteTimeError",
    "CloneIndexError",
    "BlockKeyError",
]

_LAZY = {"io", "cli", "viz", "config"}

#: Names that were at the top level before this release: old name -> (module, name there, the
#: replacement to write). Importable for one release with a DeprecationWarning.
_MOVED = {
    **{n: ("state", n, f"eskf.state.{n}") for n in (
        "BA", "BG", "CLONE_DIM", "ERROR_BLOCKS", "IMU_DIM", "NOISE_DIM", "THETA", "V", "block_slice",
        "clone_slice")},
    "P_BLOCK": ("state", "P", "eskf.state.P"),
    **{n: ("quaternion", n, f"eskf.quaternion.{n}") for n in (
        "skew", "omega_matrix", "xi_matrix", "quat_exp", "quat_log", "quat_inverse", "quat_multiply",
        "quat_normalize", "quat_left_matrix", "quat_right_matrix", "quat_to_rot", "rot_to_quat",
        "quat_to_scipy", "quat_from_scipy")},
    "quat_from_hamilton_xyzw": ("quaternion", "quat_from_hamilton", "eskf.quaternion.quat_from_hamilton(q)"),
    "quat_to_hamilton_xyzw": ("quaternion", "quat_to_hamilton", "eskf.quaternion.quat_to_hamilton(q)"),
    "quat_from_hamilton_wxyz": ("quaternion", "quat_from_hamilton_wxyz",
                                "eskf.quaternion.quat_from_hamilton(q, scalar_first=True)"),
    "quat_to_hamilton_wxyz": ("quaternion", "quat_to_hamilton_wxyz",
                              "eskf.quaternion.quat_to_hamilton(q, scalar_first=True)"),
    "phi_matrix": ("discretize", "phi_matrix", "eskf.discretize.phi_matrix (module eskf.discretize)"),
    "integrate_step": ("integrators", "integrate_step", "eskf.integrators.integrate_step"),
    "INTEGRATORS": ("integrators", "INTEGRATORS", "eskf.integrators.INTEGRATORS"),
    "check_covariance": ("health", "check_covariance", "eskf.health.check_covariance"),
    "symmetrize": ("health", "symmetrize", "eskf.health.symmetrize"),
    "CovarianceHealth": ("health", "CovarianceHealth", "eskf.health.CovarianceHealth"),
    "ConstantGravity": ("earth", "ConstantGravity", "eskf.earth.ConstantGravity"),
    "Wgs84Gravitation": ("earth", "Wgs84Gravitation", "eskf.earth.Wgs84Gravitation"),
    "FrameModel": ("frames", "FrameModel", "eskf.frames.FrameModel"),
    "clone_jacobian": ("clones", "clone_jacobian", "eskf.clones.clone_jacobian"),
    "FilterCounters": ("filter", "FilterCounters", "eskf.filter.FilterCounters"),
    "PropagationHistory": ("propagator", "PropagationHistory", "eskf.propagator.PropagationHistory"),
    "BatchResult": ("batch", "BatchResult", "eskf.batch.BatchResult"),
    "ImuRecording": ("simulate", "ImuRecording", "eskf.simulate.ImuRecording"),
}  # fmt: skip


def __getattr__(name):
    import importlib

    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    if name in _MOVED:
        import warnings

        module, attr, use = _MOVED[name]
        warnings.warn(f"eskf.{name} is deprecated at the top level (removed in the next release): use {use}",
                      DeprecationWarning, stacklevel=2)  # fmt: skip
        return getattr(importlib.import_module(f".{module}", __name__), attr)
    raise AttributeError(f"module 'eskf' has no attribute {name!r}")
