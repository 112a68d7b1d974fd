"""Entity paths, colours and the default layout (blueprint) of eskf's rerun recordings.

Part of :mod:`eskf.viz.rerun_logger` (its public names are re-exported there)."""

from __future__ import annotations

from typing import Any

import numpy as np

#: Fields of a plot component's struct: value, value + 3σ, value − 3σ per axis (σ only: the bounds).
_FIELDS_VALUE = ("x", "y", "z", "x_hi", "y_hi", "z_hi", "x_lo", "y_lo", "z_lo")
_FIELDS_SIGMA = _FIELDS_VALUE[3:]

#: Name of the timeline (a duration timeline with exact nanoseconds).
TIMELINE = "imu_time"

#: Default rate [Hz, IMU time] of the pose transforms beyond the first
#: :data:`DEFAULT_FULL_RATE_POSES` samples of a stream.
DEFAULT_POSE_RATE_HZ = 30.0
#: Default number of samples per stream logged with every pose (one minute at 200 Hz).
DEFAULT_FULL_RATE_POSES = 12_000

WORLD = "world"
EST_POSE = "world/estimate/imu"
EST_PATH = "world/estimate/path"
EST_COV = "world/estimate/position_cov"
TRUTH_POSE = "world/truth/imu"
TRUTH_PATH = "world/truth/path"
#: Entity of the state plots (one row per estimate) and its component archetype.
PLOT_STATE = "plots/state"
STATE_ARCHETYPE = "eskf.State"
#: Entity of the error plots (one row per estimate inside the truth's span).
PLOT_ERROR = "plots/error"
ERROR_ARCHETYPE = "eskf.Error"
#: Components (one float32 struct per row, fields :data:`_FIELDS_VALUE` or
#: :data:`_FIELDS_SIGMA`) of :data:`PLOT_STATE` and :data:`PLOT_ERROR`.
PLOT_VELOCITY = f"{STATE_ARCHETYPE}:velocity"
PLOT_GYRO_BIAS = f"{STATE_ARCHETYPE}:gyro_bias"
PLOT_ACCEL_BIAS = f"{STATE_ARCHETYPE}:accel_bias"
PLOT_ATTITUDE_SIGMA = f"{STATE_ARCHETYPE}:attitude_sigma"
PLOT_ERR_POSITION = f"{ERROR_ARCHETYPE}:position"
PLOT_ERR_ATTITUDE = f"{ERROR_ARCHETYPE}:attitude"
PLOT_ERR_VELOCITY = f"{ERROR_ARCHETYPE}:velocity"

_THETA, _BG, _V, _BA, _P = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
_RAD2DEG = 180.0 / np.pi
_AXES = ("x", "y", "z")
_AXIS_RGB = np.array([[220, 50, 47], [40, 160, 60], [38, 110, 220]], dtype=np.uint8)
_EST_RGB = (255, 140, 0)
_TRUTH_RGB = (60, 200, 90)
_COV_RGB = (255, 140, 0, 160)

#: The plots: (entity, component, view title, series label, has a value). A component with a
#: value has the fields ``value_xyz, (value + 3σ)_xyz, (value - 3σ)_xyz`` (NaN bounds without a
#: covariance), one without (the attitude σ) ``(+3σ)_xyz, (-3σ)_xyz``; one view each.
_STATE_PLOTS = (
    (PLOT_STATE, PLOT_VELOCITY, "velocity v_G [m/s] ±3σ", "v", True),
    (PLOT_STATE, PLOT_ATTITUDE_SIGMA, "attitude ±3σ [deg]", "dtheta", False),
    (PLOT_STATE, PLOT_GYRO_BIAS, "gyro bias b_g [rad/s] ±3σ", "bg", True),
    (PLOT_STATE, PLOT_ACCEL_BIAS, "accel bias b_a [m/s²] ±3σ", "ba", True),
)
_ERROR_PLOTS = (
    (PLOT_ERROR, PLOT_ERR_POSITION, "position error p - p̂ [m] ±3σ", "dp", True),
    (PLOT_ERROR, PLOT_ERR_ATTITUDE, "attitude error δθ [deg] ±3σ", "dtheta", True),
    (PLOT_ERROR, PLOT_ERR_VELOCITY, "velocity error v - v̂ [m/s] ±3σ", "dv", True),
)


def _rr() -> Any:
    """Import ``rerun`` on first use (kept out of ``import eskf``)."""
    import rerun

    return rerun


# --------------------------------------------------------------------------------------------
# pure numpy helpers (no rerun)
def _series_style(label: str, with_value: bool) -> list[tuple[str, str, list[int], float]]:
    """``(field, name, RGBA, width)`` of each series of one plot component, in field order."""
    fields = _FIELDS_VALUE if with_value else _FIELDS_SIGMA
    tags = ([("", 255, 2.0)] if with_value else []) + [(" +3σ", 110, 1.0), (" -3σ", 110, 1.0)]
    out = []
    for i, (tag, alpha, width) in enumerate(tags):
        for j, (ax, rgb) in enumerate(zip(_AXES, _AXIS_RGB, strict=True)):
            out.append((fields[3 * i + j], f"{label}_{ax}{tag}", [*rgb.tolist(), alpha], width))
    return out


def plot_views(with_truth: bool = False, with_velocity_error: bool = False) -> list[Any]:
    """The time-series views of the plots, for a layout of one's own (see :func:`make_blueprint`).

    The plots are float32 struct components of :data:`PLOT_STATE` / :data:`PLOT_ERROR`, not
    rerun ``Scalars``: each series is a ``SeriesLines`` visualizer whose ``Scalars:scalars``
    input is mapped to one field of a component (rerun's component mappings, "plot any
    scalar"), with its name, colour and width. A layout without these views shows no plots.

    Parameters
    ----------
    with_truth : bool, optional
        Also the position and attitude error views.
    with_velocity_error : bool, optional
        Also the velocity error view (the truth carries ``v_G``).

    Returns
    -------
    list of rerun.blueprint.TimeSeriesView
        State views (velocity, attitude σ, gyro bias, accel bias), then the error views.
    """
    import rerun.blueprint as rrb
    from rerun.blueprint.encodings import ComponentSourceKind, VisualizerComponentMapping

    rr = _rr()
    plots = list(_STATE_PLOTS)
    if with_truth:
        plots += [pl for pl in _ERROR_PLOTS if pl[1] != PLOT_ERR_VELOCITY or with_velocity_error]
    views = []
    for entity, component, title, label, with_value in plots:
        series = []
        for field, name, rgba, width in _series_style(label, with_value):
            mapping = VisualizerComponentMapping(
                target="Scalars:scalars",
                source_kind=ComponentSourceKind.SourceComponent,
                source_component=component,
                selector=f".{field}",
            )
            lines = rr.SeriesLines(names=name, colors=[rgba], widths=width)
            series.append(lines.visualizer(mappings=[mapping]))
        views.append(rrb.TimeSeriesView(origin=entity, name=title, overrides={entity: series}))
    return views


def make_blueprint(with_truth: bool = False, with_velocity_error: bool = False) -> Any:
    """Default viewer layout: the 3D view on the left, time-series plots on the right.

    Parameters
    ----------
    with_truth : bool, optional
        Add a tab with the errors against the ground truth (position, attitude).
    with_velocity_error : bool, optional
        Also show the velocity error (the truth carries ``v_G``).

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    import rerun.blueprint as rrb

    views = plot_views(with_truth, with_velocity_error)
    n_state = len(_STATE_PLOTS)
    state_plots = rrb.Vertical(*views[:n_state], name="state")
    if with_truth:
        errors = rrb.Vertical(*views[n_state:], name="errors vs truth")
        right: Any = rrb.Tabs(errors, state_plots)
    else:
        right = state_plots
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=WORLD, name="trajectory (world)"),
            right,
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


# --------------------------------------------------------------------------------------------
# line strips that grow with time, in chunks
