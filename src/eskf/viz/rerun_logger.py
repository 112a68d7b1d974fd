r"""Rerun adapter: log ESKF estimates (and an optional ground truth) to a rerun recording.

This is the only module of :mod:`eskf` that imports ``rerun`` (with its three private helpers);
it does so lazily, inside the functions that need it, so ``import eskf`` (and
``import eskf.viz.rerun_logger``) never loads it. The adapter is four modules: ``_layout``
(entity paths, colours, the blueprint: :func:`make_blueprint`, :func:`plot_views`),
``_geometry`` (what is shown, in numpy: :func:`covariance_ellipsoids`, decimation, attitude
errors, truth interpolation), ``_arrow`` (arrow memory handed to rerun without copies) and this
one (the logger and :func:`log_trajectory`), which re-exports the names of the other three.

Two entry points share one implementation:

* :class:`RerunLogger` -- the live API a VIO pipeline calls as it runs
  (``log_state`` / ``log_truth`` per sample; rows are buffered and sent in batches with
  ``send_columns``, so per-sample cost stays in the microseconds).
* :func:`log_trajectory` -- a whole trajectory in one call; ``eskf propagate --rrd`` instead
  feeds a :class:`RerunLogger` block by block (``log_states`` with ``geometry_rate_hz``).

What is logged
--------------
All data is on the timeline ``"imu_time"`` (a *duration* timeline) with the exact integer
nanoseconds of the input (``t_ns``), never a float round trip.

====================================  ==========================================================
entity                                content
====================================  ==========================================================
``world``                             static view coordinates (default right-handed, z up)
``world/estimate/imu``                :class:`rerun.Transform3D`: translation ``p_G`` [m],
                                      quaternion = the JPL ``q_IG`` numbers unchanged
                                      (= Hamilton body-to-world, xyzw), static axes; every
                                      sample for the first ``full_rate_poses`` (12 000) of
                                      the stream, then ``pose_rate_hz`` (30 Hz of IMU time,
                                      see below), and always the last sample
``world/estimate/path/NNNN``          the trajectory as a growing line strip, decimated, in
                                      chunks of at most ``chunk_points`` points
``world/estimate/position_cov``       3σ ellipsoid of ``P_pp = P[12:15, 12:15]`` (decimated):
                                      half-sizes ``3 sqrt(eig)``, rotation = right-handed
                                      eigenvector matrix (axis-aligned if only the diagonal
                                      is known)
``world/truth/imu``, ``.../path/NNNN``  the same for the ground truth, if any (own stamps)
``plots/state``                       the state plots, one row per estimate, components
                                      (``eskf.State:``) ``velocity`` ``v_G`` [m/s],
                                      ``gyro_bias`` ``b_g`` [rad/s], ``accel_bias`` ``b_a``
                                      [m/s²], each with ``± 3σ`` around it, and
                                      ``attitude_sigma`` ``± 3σ`` of δθ [deg]
``plots/error``                       with a truth, one row per estimate in its span,
                                      components (``eskf.Error:``) ``position``
                                      (truth ⊖ estimate, ``p - p̂`` [m]), ``attitude`` (δθ
                                      [deg] with ``q = exp_q(δθ) ⊗ q̂``, JPL) and ``velocity``
                                      (``v - v̂`` [m/s], if the truth has ``v_G``), ``± 3σ``
====================================  ==========================================================

A plot component holds one float32 struct per sample with the fields ``x, y, z`` (the value),
``x_hi, y_hi, z_hi`` (value + 3σ) and ``x_lo, y_lo, z_lo`` (value - 3σ); the attitude σ has
only the ``*_hi`` / ``*_lo`` fields (``±3σ`` around 0). Values and bounds are computed in
float64 and rounded once to float32 (relative error ≤ 2⁻²⁴ ≈ 6e-8: a band narrower than
~1e-6 of its value, e.g. σ_v < 3 µm/s at 10 m/s, shows float32 steps when zoomed in; the exact
float64 numbers are in ``eskf propagate``'s TUM and covariance outputs). Without a covariance
the bounds are NaN (no line) and there is no attitude σ; a negative variance gives NaN bounds.
Rerun stores translations, quaternions and ellipsoid parameters as float32 too.

The components are not rerun ``Scalars``: the viewer plots them through the layout
(:func:`make_blueprint`, :func:`plot_views`), where each series is a ``SeriesLines``
visualizer whose ``Scalars:scalars`` input is mapped to one field (rerun's component mappings,
"plot any scalar"; the mapping API is marked experimental in rerun 0.41), with its name
(``v_x``, ``v_x +3σ``, ...), colour and width. A layout of one's own must include those views
(:func:`plot_views`); ``blueprint=False`` gives a recording whose plots the viewer does not
show by itself.

3D geometry is decimated, the time series never are. Pose transforms: after the first
``full_rate_poses`` samples of a stream, a sample gets a pose when it is the first of its
interval ``t_ns // round(1e9 / pose_rate_hz)`` of the time line, so the poses follow the IMU
clock at ``pose_rate_hz`` on average (one every 6 or 7 samples at 200 Hz → 30 Hz), and the
newest sample gets one on ``flush`` / ``close``; batched and live logging select the same
samples. Path and ellipsoids: ``max_geometry_points`` per batched call (evenly spaced, first
and last kept), or with ``geometry_rate_hz`` the first sample of each ``1 / geometry_rate_hz``
interval across calls (a trajectory logged block by block, as ``eskf propagate --rrd`` does at
5 Hz); live a spacing in IMU time that doubles as the stream grows.

Cost
----
Per block of ``_CHUNK_ROWS`` (16 384) rows the plot columns are computed with whole-column
numpy operations (one transposing pass over the covariance diagonals, contiguous float64 rows
per field, one rounding to float32) straight into arrow buffers and sent as one rerun chunk per
entity (all its components in one ``send_columns``); the blocks of one set of stamps share
their time column. Everything handed to rerun lives in arrow memory, not numpy memory
(:func:`_arrow_empty`), so rerun's writer thread never waits for the GIL to free a chunk.

The layout is chosen for rerun's file writer (arrow IPC, LZ4 -- always on in rerun 0.41's
``FileSink`` -- and the write), which is the floor: one entity for the four state plots (one
row per sample instead of four), float32 instead of float64 (half the bytes), and a struct of
contiguous fields instead of interleaved lists (LZ4 is slowest on the short repeats of
interleaved rows, e.g. a constant bias beside its growing bounds; a constant field is one long
match). ``scripts/bench_rerun.py --propagated`` (2-core machine; the hour of a propagated
figure-eight, 720 001 samples, ``P_diag``, no truth): logging ≈ 0.17-0.23 s median against
≈ 0.37-0.43 s for the propagation that produced it (``return_history="diag"``), 0.44-0.54x
(paired 0.45-0.54x), 91 MiB; the float64 ``Scalars`` entities of earlier versions took 0.97x
and 151 MiB. CPU: ≈ 0.11-0.17 s in the calling thread, ≈ 0.14-0.17 s in rerun's writer (LZ4
and the IPC copies of ≈ 125 MB of rows, the floor). A truth adds its poses, the interpolation
(slerp) and the error plots (≈ +0.1 s at the estimate stamps, ≈ +0.3 s half a sample off);
every pose at full rate would add 0.6 M rows.

Error-state order (``conventions.md`` §5): ``[δθ (0:3), b_g (3:6), v (6:9), b_a (9:12),
p (12:15)]``; larger covariances (with clones after the IMU block) are cut to ``P[:15, :15]``.
"""


from __future__ import annotations

from collections import OrderedDict
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ArgumentError
from ._arrow import (  # noqa: F401  (names of the single-module logger)
    _CHUNK_ROWS,
    _arrow_array,
    _arrow_empty,
    _ArrowBatch,
    _band_columns,
    _fixed_size_rows,
    _owned_columns,
    _prefix_strips_column,
    _row_blocks,
    _StripBuilder,
    _time_column,
    _TimeColumn,
)
from ._geometry import (  # noqa: F401  (names of the single-module logger)
    _as_rows,
    _as_t_ns,
    _attitude_error,
    _decimation_indices,
    _error_rows,
    _interpolate_truth,
    _matrix_to_quat_xyzw,
    _normalize,
    _PoseDecimator,
    _sigma,
    _slerp,
    _split_covariance,
    covariance_ellipsoids,
)
from ._layout import (  # noqa: F401  (names of the single-module logger)
    _AXES,
    _AXIS_RGB,
    _BA,
    _BG,
    _COV_RGB,
    _ERROR_PLOTS,
    _EST_RGB,
    _FIELDS_SIGMA,
    _FIELDS_VALUE,
    _P,
    _RAD2DEG,
    _STATE_PLOTS,
    _THETA,
    _TRUTH_RGB,
    _V,
    DEFAULT_FULL_RATE_POSES,
    DEFAULT_POSE_RATE_HZ,
    ERROR_ARCHETYPE,
    EST_COV,
    EST_PATH,
    EST_POSE,
    PLOT_ACCEL_BIAS,
    PLOT_ATTITUDE_SIGMA,
    PLOT_ERR_ATTITUDE,
    PLOT_ERR_POSITION,
    PLOT_ERR_VELOCITY,
    PLOT_ERROR,
    PLOT_GYRO_BIAS,
    PLOT_STATE,
    PLOT_VELOCITY,
    STATE_ARCHETYPE,
    TIMELINE,
    TRUTH_PATH,
    TRUTH_POSE,
    WORLD,
    _rr,
    _series_style,
    make_blueprint,
    plot_views,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    import rerun as rr_types

__all__ = [
    "TIMELINE",
    "RerunLogger",
    "log_trajectory",
    "make_blueprint",
    "plot_views",
    "covariance_ellipsoids",
]


class RerunLogger:
    """Log ESKF estimates and ground truth to rerun, live or in batches.

    Per-sample calls (:meth:`log_state`, :meth:`log_truth`) are buffered and sent with
    ``send_columns`` every ``flush_every`` samples or ``flush_period_s`` of IMU time, and on
    :meth:`flush` / :meth:`close`. Whole trajectories go through :meth:`log_states` /
    :meth:`log_truth_states` directly.

    Parameters
    ----------
    recording_id : str, optional
        Rerun recording id (also the default application id), default ``"eskf"``.
    path : str or path-like, optional
        Write an ``.rrd`` file there (the footer is written by :meth:`close`).
    spawn : bool, optional
        Start a rerun viewer and stream to it (with ``path`` too: both).
    recording : rerun.RecordingStream, optional
        Log into an existing stream instead (then ``path`` / ``spawn`` must be unset, and
        :meth:`close` flushes it but does not disconnect it).
    application_id : str, optional
        Rerun application id (default: ``recording_id``).
    blueprint : bool or rerun.blueprint.Blueprint, optional
        Send the default layout of :func:`make_blueprint` with the recording (True, the
        default), no layout (False), or the given one.
    with_truth : bool, optional
        Include the error plots in the layout (for live use; :func:`log_trajectory` decides
        from its ``truth`` argument).
    max_geometry_points : int, optional
        Budget of decimated 3D samples (line-strip points, ellipsoids): in batches, at most
        this many per call; live, the spacing ``geometry_period_s`` doubles every
        ``max_geometry_points // 2`` samples, so an hour at the defaults gives ≈ 5–6 k.
    geometry_period_s : float, optional
        Initial IMU-time spacing of live 3D samples [s] (default 0.1).
    geometry_rate_hz : float, optional
        For a trajectory logged block by block (:meth:`log_states` / :meth:`log_truth_states`
        called for consecutive pieces, as ``eskf propagate --rrd`` does): the 3D samples (path
        points, ellipsoids) are the first sample of each ``1 / geometry_rate_hz`` interval of the
        time line, the same across calls, instead of ``max_geometry_points`` per call. Default
        None (per-call budget).
    pose_rate_hz : float or None, optional
        Rate [Hz] of IMU time at which the pose transforms (estimate and truth) are logged
        once a stream has more than ``full_rate_poses`` samples (default 30): the first sample
        of each ``1 / pose_rate_hz`` interval of the time line (``t_ns // period``), and the
        newest sample on :meth:`flush` / :meth:`close`. None logs every pose.
    full_rate_poses : int, optional
        The first this many samples of each stream get a pose each (default 12 000, one minute
        at 200 Hz), so short recordings hold every pose.
    chunk_points : int, optional
        Points per line-strip chunk entity (default 256).
    flush_every : int, optional
        Flush the live buffers after this many samples (default 200).
    flush_period_s : float, optional
        ... or after this span of IMU time [s] (default 1.0).
    axis_length : float, optional
        Length of the pose axes [m] (default 0.3).
    view_coordinates : str, optional
        Name of a :class:`rerun.ViewCoordinates` constant for ``world`` (default
        ``"RIGHT_HAND_Z_UP"``; ``"RIGHT_HAND_Z_DOWN"`` for NED).

    Examples
    --------
    >>> with RerunLogger(path="run.rrd") as log:          # doctest: +SKIP
    ...     for state, P in filter_outputs:
    ...         log.log_state(state, P=P)                 # NominalState, t in seconds
    """

    def __init__(
        self,
        recording_id: str = "eskf",
        path=None,
        spawn: bool = False,
        *,
        recording: rr_types.RecordingStream | None = None,
        application_id: str | None = None,
        blueprint: Any = True,
        with_truth: bool = False,
        max_geometry_points: int = 2000,
        geometry_period_s: float = 0.1,
        geometry_rate_hz: float | None = None,
        pose_rate_hz: float | None = DEFAULT_POSE_RATE_HZ,
        full_rate_poses: int = DEFAULT_FULL_RATE_POSES,
        chunk_points: int = 256,
        flush_every: int = 200,
        flush_period_s: float = 1.0,
        axis_length: float = 0.3,
        view_coordinates: str = "RIGHT_HAND_Z_UP",
    ) -> None:
        if max_geometry_points < 2:
            raise ArgumentError(f"max_geometry_points must be >= 2, got {max_geometry_points}")
        if pose_rate_hz is not None and not pose_rate_hz > 0:
            raise ArgumentError(f"pose_rate_hz must be > 0 or None, got {pose_rate_hz}")
        if geometry_rate_hz is not None and not geometry_rate_hz > 0:
            raise ArgumentError(f"geometry_rate_hz must be > 0 or None, got {geometry_rate_hz}")
        if full_rate_poses < 0:
            raise ArgumentError(f"full_rate_poses must be >= 0, got {full_rate_poses}")
        rr = _rr()
        self.max_geometry_points = int(max_geometry_points)
        self.pose_rate_hz = None if pose_rate_hz is None else float(pose_rate_hz)
        self.full_rate_poses = int(full_rate_poses)
        self.chunk_points = int(chunk_points)
        self.flush_every = int(flush_every)
        self._flush_period_ns = int(round(flush_period_s * 1e9))
        self._geom_period0_ns = int(round(geometry_period_s * 1e9))
        self._closed = False
        self._owns = recording is None
        if blueprint is True:
            bp = make_blueprint(with_truth=with_truth, with_velocity_error=with_truth)
        elif blueprint is False or blueprint is None:
            bp = None
        else:
            bp = blueprint
        if recording is not None:
            if path is not None or spawn:
                raise ArgumentError("pass either `recording` or `path`/`spawn`, not both")
            self.rec = recording
            if bp is not None:
                self.rec.send_blueprint(bp)
        else:
            if path is None and not spawn:
                raise ArgumentError("nowhere to log: give `path`, `spawn=True` or `recording`")
            self.rec = rr.RecordingStream(application_id or recording_id, recording_id=recording_id)
            if path is not None and spawn:
                self.rec.spawn(connect=False)
                self.rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink(), default_blueprint=bp)
            elif path is not None:
                self.rec.save(str(path), default_blueprint=bp)
            else:
                self.rec.spawn(default_blueprint=bp)
        self.rec.log(WORLD, getattr(rr.ViewCoordinates, view_coordinates), static=True)
        self._axis_length = float(axis_length)
        self.rec.log(EST_POSE, rr.TransformAxes3D(self._axis_length), static=True)
        self._truth_axes_logged = False
        self.rec.log(
            EST_COV,
            rr.Ellipsoids3D.from_fields(
                colors=[_COV_RGB], fill_mode=rr.components.FillMode.MajorWireframe
            ),
            static=True,
        )
        self._strips = {
            "est": _StripBuilder(EST_PATH, _EST_RGB, self.chunk_points),
            "truth": _StripBuilder(TRUTH_PATH, _TRUTH_RGB, self.chunk_points),
        }
        # live state
        self._buf: dict[str, list] = {"est": [], "truth": [], "err": []}
        self._buf_t0: int | None = None
        self._geom = {
            "est": {"last": None, "count": 0, "period": self._geom_period0_ns},
            "truth": {"last": None, "count": 0, "period": self._geom_period0_ns},
        }
        # pose decimation per stream: samples seen, time bucket of the previous sample, and the
        # newest sample if it got no pose (sent on flush / close)
        period = None if self.pose_rate_hz is None else max(1, round(1e9 / self.pose_rate_hz))
        self._poses = {
            kind: _PoseDecimator(period, self.full_rate_poses) for kind in ("est", "truth")
        }
        # block-by-block geometry: the same time-bucket rule as the poses (no full-rate start)
        self._geom_blocks = None
        if geometry_rate_hz is not None:
            gperiod = max(1, round(1e9 / float(geometry_rate_hz)))
            self._geom_blocks = {kind: _PoseDecimator(gperiod, 0) for kind in ("est", "truth")}
        self._recent_est: OrderedDict[int, tuple] = OrderedDict()
        self._recent_truth: OrderedDict[int, tuple] = OrderedDict()

    # ---------------------------------------------------------------- context manager
    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- live API
    def log_state(
        self,
        t_ns,
        q_IG=None,
        p_G=None,
        v_G=None,
        bg=None,
        ba=None,
        P=None,
    ) -> None:
        """Log one filter estimate (buffered).

        Either ``log_state(t_ns, q_IG, p_G, v_G, bg, ba, P=None)`` or ``log_state(state, P)``
        / ``log_state(state, P=P)`` with a :class:`eskf.NominalState`-like object (attributes
        ``q, bg, v, ba, p`` and ``t`` [s]). A state's time becomes ``round(t · 1e9)`` ns, so
        float seconds limit its precision (≈ 0.2 µs for Unix-epoch stamps); for exact stamps
        use the array form, ``log_state(t_ns, state.q, state.p, state.v, state.bg, state.ba, P)``.

        Parameters
        ----------
        t_ns : int or NominalState-like
            Sample time [ns] on the ``imu_time`` timeline, or a state object.
        q_IG : array_like, shape (4,)
            JPL quaternion (x, y, z, w) of the rotation G→I (= Hamilton body-to-world).
        p_G, v_G : array_like, shape (3,)
            Position [m] and velocity [m/s] of the IMU in {G}.
        bg, ba : array_like, shape (3,)
            Gyroscope [rad/s] and accelerometer [m/s²] biases.
        P : array_like, shape (n, n) with n >= 15, or (15,), optional
            Error-state covariance (order ``[δθ, b_g, v, b_a, p]``, clones may follow) or its
            diagonal. Without it, no σ bounds and no ellipsoid are logged for this sample.
        """
        if hasattr(t_ns, "q") and hasattr(t_ns, "p"):
            state = t_ns
            if q_IG is not None and P is None:
                P = q_IG
            t_ns, q_IG, p_G, v_G, bg, ba = (
                int(round(float(state.t) * 1e9)),
                state.q,
                state.p,
                state.v,
                state.bg,
                state.ba,
            )
        self._check_open()
        t = int(t_ns)
        q = np.asarray(q_IG, dtype=float).reshape(4)
        p = np.asarray(p_G, dtype=float).reshape(3)
        v = np.asarray(v_G, dtype=float).reshape(3)
        g = np.asarray(bg, dtype=float).reshape(3)
        a = np.asarray(ba, dtype=float).reshape(3)
        diag = np.full(15, np.nan)
        pp = None
        if P is not None:
            Pa = np.asarray(P, dtype=float)
            if Pa.ndim == 2 and Pa.shape[0] == Pa.shape[1] and Pa.shape[0] >= 15:
                diag = np.diag(Pa)[:15].copy()
                pp = Pa[_P, _P].copy()
            elif Pa.shape == (15,):
                diag = Pa.copy()
            else:
                raise ArgumentError(f"P must be (n, n) with n >= 15 or (15,), got {Pa.shape}")
        geom = self._is_geometry_sample("est", t)
        self._buf["est"].append((t, q, p, v, g, a, diag, pp, geom, self._poses["est"].take(t)))
        truth = self._recent_truth.get(t)
        if truth is not None:
            self._buf["err"].append((t, q, p, v, diag, *truth))
        self._remember(self._recent_est, t, (q, p, v, diag))
        self._maybe_flush(t)

    def log_truth(self, t_ns, q_IG=None, p_G=None, v_G=None) -> None:
        """Log one ground-truth pose (buffered).

        ``log_truth(t_ns, q_IG, p_G, v_G=None)`` or ``log_truth(state)`` (attributes ``q, p``,
        optionally ``v``, and ``t`` [s]). When an estimate with exactly the same ``t_ns`` was
        (or is next) logged, their error ``truth ⊖ estimate`` is logged too (the 64 most recent
        samples of each are kept for this pairing).

        Parameters
        ----------
        t_ns : int or state-like
            Time [ns].
        q_IG : array_like, shape (4,)
            True JPL quaternion (x, y, z, w).
        p_G : array_like, shape (3,)
            True position [m].
        v_G : array_like, shape (3,), optional
            True velocity [m/s] (enables the velocity error).
        """
        if hasattr(t_ns, "q") and hasattr(t_ns, "p"):
            state = t_ns
            t_ns, q_IG, p_G = int(round(float(state.t) * 1e9)), state.q, state.p
            v_G = getattr(state, "v", None)
        self._check_open()
        t = int(t_ns)
        q = np.asarray(q_IG, dtype=float).reshape(4)
        p = np.asarray(p_G, dtype=float).reshape(3)
        v = None if v_G is None else np.asarray(v_G, dtype=float).reshape(3)
        geom = self._is_geometry_sample("truth", t)
        self._buf["truth"].append((t, q, p, geom, self._poses["truth"].take(t)))
        est = self._recent_est.get(t)
        if est is not None:
            self._buf["err"].append((t, *est, q, p, v))
        self._remember(self._recent_truth, t, (q, p, v))
        self._maybe_flush(t)

    def flush(self) -> None:
        """Send the buffered live samples and the newest pose now (and flush the rerun stream)."""
        self._flush_buffers()
        self._send_pending_poses()
        self.rec.flush()

    def close(self) -> None:
        """Flush everything and, if this logger created the stream, disconnect it.

        Disconnecting writes the ``.rrd`` footer; arrow memory freed by rerun is returned to the
        OS. Calling ``close`` twice is harmless.
        """
        if self._closed:
            return
        self._flush_buffers()
        self._send_pending_poses()
        self.rec.flush()
        if self._owns:
            self.rec.disconnect()
        self._closed = True
        # the chunks are written and freed: give the arrow memory (_arrow_empty) back to the
        # OS now (pyarrow's pool keeps freed pages; ~1 ms)
        import pyarrow as pa

        pa.default_memory_pool().release_unused()

    # ---------------------------------------------------------------- batched API
    def log_states(
        self,
        t_ns,
        q_IG,
        p_G,
        v_G,
        bg,
        ba,
        P=None,
        *,
        P_diag=None,
        P_pp=None,
    ) -> None:
        """Log a block of N estimates with ``send_columns`` (time series complete, 3D decimated).

        Parameters
        ----------
        t_ns : array_like of int, shape (N,)
            Times [ns] (int64; exact).
        q_IG : array_like, shape (N, 4)
            JPL quaternions (x, y, z, w) G→I (= Hamilton body-to-world), logged unchanged.
        p_G, v_G : array_like, shape (N, 3)
            Position [m] and velocity [m/s] in {G}.
        bg, ba : array_like, shape (N, 3)
            Gyroscope [rad/s] and accelerometer [m/s²] biases.
        P : array_like, shape (N, n, n) with n >= 15, or (N, 15), optional
            Covariances (order ``[δθ, b_g, v, b_a, p]``) or their diagonals.
        P_diag : array_like, shape (N, 15), optional
            Diagonals, as an alternative to ``P``.
        P_pp : array_like, shape (N, 3, 3), optional
            Full position blocks for rotated ellipsoids when only the diagonal is given.

        Notes
        -----
        At most ``max_geometry_points`` evenly spaced samples (first and last included) feed
        the line strip and the covariance ellipsoids (or one per ``1 / geometry_rate_hz`` of
        IMU time, if set); the poses follow ``pose_rate_hz`` /
        ``full_rate_poses`` (the newest sample's pose is sent on :meth:`flush` / :meth:`close`
        if the rule skipped it).
        """
        self._check_open()
        t = _as_t_ns(t_ns)
        n = t.shape[0]
        q = _as_rows(q_IG, n, 4, "q_IG")
        p = _as_rows(p_G, n, 3, "p_G")
        v = _as_rows(v_G, n, 3, "v_G")
        g = _as_rows(bg, n, 3, "bg")
        a = _as_rows(ba, n, 3, "ba")
        diag, pp = _split_covariance(P, P_diag, P_pp, n)
        if n == 0:
            return
        self._emit_estimates(t, q, p, v, g, a, diag, pp, self._geometry_indices("est", t), self._poses["est"].indices(t))

    def log_truth_states(self, t_ns, q_IG, p_G) -> None:
        """Log a block of N ground-truth poses (poses as ``pose_rate_hz``, path decimated).

        Parameters
        ----------
        t_ns : array_like of int, shape (N,)
            Times [ns].
        q_IG : array_like, shape (N, 4)
            True JPL quaternions (x, y, z, w).
        p_G : array_like, shape (N, 3)
            True positions [m].
        """
        self._check_open()
        t = _as_t_ns(t_ns)
        n = t.shape[0]
        q = _as_rows(q_IG, n, 4, "q_IG")
        p = _as_rows(p_G, n, 3, "p_G")
        if n == 0:
            return
        self._emit_truth(
            t,
            q,
            p,
            self._geometry_indices("truth", t),
            self._poses["truth"].indices(t),
        )

    def log_errors(self, t_ns, q_IG, p_G, v_G, P_diag, truth: dict) -> None:
        """Log the errors ``truth ⊖ estimate`` with ±3σ bounds (truth interpolated in time).

        Parameters
        ----------
        t_ns : array_like of int, shape (N,)
            Estimate times [ns].
        q_IG, p_G, v_G : array_like, shapes (N, 4), (N, 3), (N, 3)
            Estimates.
        P_diag : array_like, shape (N, 15) or None
            Covariance diagonals (for the bounds).
        truth : dict
            ``{"t_ns": (M,) int, "q_IG": (M, 4), "p_G": (M, 3)}`` and optionally
            ``"v_G": (M, 3)``. Positions (and velocities) are interpolated linearly, attitudes
            by slerp; estimates outside the truth's time span get no error.
        """
        self._check_open()
        t = _as_t_ns(t_ns)
        n = t.shape[0]
        q = _as_rows(q_IG, n, 4, "q_IG")
        p = _as_rows(p_G, n, 3, "p_G")
        v = _as_rows(v_G, n, 3, "v_G")
        tt, tq, tp, tv = _check_truth(truth)
        if n == 0 or tt.shape[0] == 0:
            return
        mask, q_t, p_t, v_t = _interpolate_truth(t, tt, tq, tp, tv)
        diag = None if P_diag is None else np.asarray(P_diag, dtype=float)
        if not mask.all():  # estimates outside the truth's span
            inside = np.flatnonzero(mask)
            sel: Any = mask
            if inside.size and inside[-1] - inside[0] + 1 == inside.size:
                sel = slice(inside[0], inside[-1] + 1)  # one run (sorted stamps): views, no copies
            t, q, p, v = t[sel], q[sel], p[sel], v[sel]
            diag = None if diag is None else diag[sel]
        self._emit_errors(_error_rows(t, q, p, v, q_t, p_t, v_t), diag)

    # ---------------------------------------------------------------- internals
    def _geometry_indices(self, kind: str, t: np.ndarray) -> np.ndarray:
        """The 3D samples of a batched call (``kind``: "est" or "truth"; ``t`` (N,), N >= 1)."""
        if self._geom_blocks is None:
            return _decimation_indices(t.shape[0], self.max_geometry_points)
        return self._geom_blocks[kind].indices(t)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("RerunLogger is closed")

    @staticmethod
    def _remember(store: OrderedDict, t: int, value: tuple) -> None:
        store[t] = value
        store.move_to_end(t)
        while len(store) > 64:
            store.popitem(last=False)

    def _is_geometry_sample(self, kind: str, t: int) -> bool:
        g = self._geom[kind]
        if g["last"] is not None and abs(t - g["last"]) < g["period"]:
            return False
        g["last"] = t
        g["count"] += 1
        if g["count"] % max(1, self.max_geometry_points // 2) == 0:
            g["period"] *= 2
        return True

    def _maybe_flush(self, t: int) -> None:
        if self._buf_t0 is None:
            self._buf_t0 = t
        n = max(len(self._buf["est"]), len(self._buf["truth"]))
        if n >= self.flush_every or abs(t - self._buf_t0) >= self._flush_period_ns:
            self._flush_buffers()

    def _flush_buffers(self) -> None:
        est, truth, err = self._buf["est"], self._buf["truth"], self._buf["err"]
        self._buf = {"est": [], "truth": [], "err": []}
        self._buf_t0 = None
        if est:
            t = np.array([r[0] for r in est], dtype=np.int64)
            q, p, v, g, a, diag = (np.array([r[i] for r in est]) for i in range(1, 7))
            gidx = np.flatnonzero(np.array([r[8] for r in est], dtype=bool))
            pidx = np.flatnonzero(np.array([r[9] for r in est], dtype=bool))
            # full P_pp where given, else the diagonal (axis-aligned ellipsoid), else NaN
            pp = np.zeros((len(est), 3, 3))
            pp[:, [0, 1, 2], [0, 1, 2]] = diag[:, _P]
            for i, r in enumerate(est):
                if r[7] is not None:
                    pp[i] = r[7]
            if np.isnan(diag).all():
                diag = None
            self._emit_estimates(t, q, p, v, g, a, diag, pp, gidx, pidx)
        if truth:
            t = np.array([r[0] for r in truth], dtype=np.int64)
            q = np.array([r[1] for r in truth])
            p = np.array([r[2] for r in truth])
            gidx = np.flatnonzero(np.array([r[3] for r in truth], dtype=bool))
            pidx = np.flatnonzero(np.array([r[4] for r in truth], dtype=bool))
            self._emit_truth(t, q, p, gidx, pidx)
        if err:
            t = np.array([r[0] for r in err], dtype=np.int64)
            q_e, p_e, v_e, diag = (np.array([r[i] for r in err]) for i in range(1, 5))
            q_t, p_t = np.array([r[5] for r in err]), np.array([r[6] for r in err])
            has_v = [r[7] is not None for r in err]
            rows = _error_rows(t, q_e, p_e, v_e, q_t, p_t, None)
            if all(has_v):
                rows["v"] = np.array([r[7] for r in err]) - v_e
            self._emit_errors(rows, None if np.isnan(diag).all() else diag)

    def _series(
        self,
        entity: str,
        blocks: list[tuple[int, int, _TimeColumn]],
        diag: np.ndarray | None,
        parts: list[tuple[str, np.ndarray | None, slice, float]],
    ) -> None:
        """Log plot components of one entity: one float32 struct per sample and component.

        ``diag`` (N, 15) covariance diagonals or None; ``parts``: ``(component, value, sl,
        scale)`` with ``value`` (N, 3) or None and ``sl`` the slice of ``diag`` with its
        variances. A component with a value holds the fields :data:`_FIELDS_VALUE` (``x, y,
        z`` = value, ``*_hi`` / ``*_lo`` = value ± 3σ, NaN without ``diag``); one without a
        value the bounds around 0 (:data:`_FIELDS_SIGMA`; nothing without ``diag``).
        Everything is multiplied by ``scale`` (e.g. rad → deg): ``c = scale · value``,
        ``3σ = sqrt(var) · 3 scale``, in float64, rounded once to float32
        (:func:`_band_columns`). A negative variance gives NaN bounds. All components of a
        block of :func:`_row_blocks` go out in one ``send_columns`` (one chunk, one row per
        sample); each field is a contiguous float32 column.
        """
        import pyarrow as pa

        rr = _rr()
        n = blocks[-1][1]
        m_max = max(b - a for a, b, _ in blocks)
        todo = []
        for component, value, sl, scale in parts:
            if value is None and diag is None:
                continue
            fields = _FIELDS_VALUE if value is not None else _FIELDS_SIGMA
            # one arrow buffer per component, field-major (field j at [j n, (j + 1) n)), in
            # arrow memory (see _arrow_empty), filled block by block, sent as zero-copy slices
            buf, cols = _arrow_empty(len(fields) * n, np.float32)
            archetype = component.split(":", 1)[0]
            descr = rr.ComponentDescriptor(component, archetype=archetype)
            todo.append((descr, fields, value, sl, scale, buf, cols.reshape(len(fields), n)))
        if not todo:
            return
        # scratch, C-contiguous by field: σ of all 15 variances, one scaled value
        sig = None if diag is None else np.empty((15, m_max))
        val = np.empty((3, m_max))
        f32 = pa.float32()
        for a, b, tcol in blocks:
            m = b - a
            if sig is not None:
                with np.errstate(invalid="ignore"):  # negative variance: NaN
                    np.sqrt(diag[a:b].T, out=sig[:, :m])  # one transposing pass over diag
            columns = []
            for descr, fields, value, sl, scale, buf, cols in todo:
                c = None
                if value is not None:
                    c = np.multiply(value[a:b].T, scale, out=val[:, :m])
                s3 = None
                if sig is not None:
                    s3 = sig[sl, :m]
                    s3 *= 3.0 * scale  # each slice of sig belongs to one component
                _band_columns(c, s3, out=cols[:, a:b])
                arrays = [
                    pa.Array.from_buffers(f32, m, [None, buf.slice(4 * (j * n + a), 4 * m)])
                    for j in range(len(fields))
                ]
                struct = pa.StructArray.from_arrays(arrays, names=fields)
                columns.append(_ArrowBatch(struct, descr))  # rerun: one struct per row
            self.rec.send_columns(entity, indexes=[tcol], columns=columns)
        del todo  # the numpy views; the buffers live on in the sent chunks

    def _emit_estimates(
        self,
        t: np.ndarray,
        q: np.ndarray,
        p: np.ndarray,
        v: np.ndarray,
        g: np.ndarray,
        a: np.ndarray,
        diag: np.ndarray | None,
        pp: np.ndarray | None,
        gidx: np.ndarray,
        pidx: np.ndarray,
    ) -> None:
        rr = _rr()
        rec = self.rec
        blocks = _row_blocks(t)
        self._emit_poses("est", EST_POSE, t, p, q, pidx, blocks)
        self._series(
            PLOT_STATE,
            blocks,
            diag,
            [
                (PLOT_VELOCITY, v, _V, 1.0),
                (PLOT_GYRO_BIAS, g, _BG, 1.0),
                (PLOT_ACCEL_BIAS, a, _BA, 1.0),
                (PLOT_ATTITUDE_SIGMA, None, _THETA, _RAD2DEG),
            ],
        )
        if gidx.size == 0:
            return
        tg = t[gidx]
        self._strips["est"].add(rec, tg, p[gidx], rr.components.Radius.ui_points(1.5))
        if pp is not None:
            half, quat = covariance_ellipsoids(pp[gidx], 3.0)
        elif diag is not None:
            half = 3.0 * _sigma(diag[gidx][:, _P])
            quat = np.tile([0.0, 0.0, 0.0, 1.0], (gidx.size, 1))
        else:
            return
        ok = np.isfinite(half).all(axis=1)
        if not ok.any():
            return
        rec.send_columns(
            EST_COV,
            indexes=[_time_column(tg[ok])],
            columns=_owned_columns(
                rr.Ellipsoids3D.columns(
                    centers=p[gidx][ok], half_sizes=half[ok], quaternions=quat[ok]
                )
            ),
        )

    def _emit_truth(
        self, t: np.ndarray, q: np.ndarray, p: np.ndarray, gidx: np.ndarray, pidx: np.ndarray
    ) -> None:
        rr = _rr()
        if not self._truth_axes_logged:
            self.rec.log(TRUTH_POSE, rr.TransformAxes3D(0.8 * self._axis_length), static=True)
            self._truth_axes_logged = True
        self._emit_poses("truth", TRUTH_POSE, t, p, q, pidx)
        if gidx.size:
            self._strips["truth"].add(
                self.rec, t[gidx], p[gidx], rr.components.Radius.ui_points(1.0)
            )

    def _emit_poses(
        self,
        kind: str,
        entity: str,
        t: np.ndarray,
        p: np.ndarray,
        q: np.ndarray,
        pidx: np.ndarray,
        blocks: list[tuple[int, int, _TimeColumn]] | None = None,
    ) -> None:
        """Send the poses ``pidx`` of a block of samples; remember the newest if not among them.

        ``blocks`` (the row blocks of ``t``) are reused when every sample gets a pose.
        """
        n = t.shape[0]
        if pidx.size == n:
            _send_poses(self.rec, entity, blocks or _row_blocks(t), p, q)
        elif pidx.size:
            _send_poses(self.rec, entity, _row_blocks(t[pidx]), p[pidx], q[pidx])
        last = pidx.size and pidx[-1] == n - 1
        # copies: the caller may change its arrays before the pose is sent
        self._poses[kind].pending = None if last else (t[-1:].copy(), p[-1:].copy(), q[-1:].copy())

    def _send_pending_poses(self) -> None:
        """Send the newest sample's pose of each stream if it has not been logged yet."""
        for kind, entity in (("est", EST_POSE), ("truth", TRUTH_POSE)):
            dec = self._poses[kind]
            if dec.pending is not None:
                t, p, q = dec.pending
                _send_poses(self.rec, entity, _row_blocks(t), p, q)
                dec.pending = None

    def _emit_errors(self, err: dict[str, np.ndarray], diag: np.ndarray | None) -> None:
        if len(err["t_ns"]) == 0:
            return
        blocks = _row_blocks(err["t_ns"])
        parts = [
            (PLOT_ERR_POSITION, err["p"], _P, 1.0),
            (PLOT_ERR_ATTITUDE, err["theta"], _THETA, _RAD2DEG),
        ]
        if "v" in err:
            parts.append((PLOT_ERR_VELOCITY, err["v"], _V, 1.0))
        self._series(PLOT_ERROR, blocks, diag, parts)


def _send_poses(
    rec: Any, entity: str, blocks: list[tuple[int, int, _TimeColumn]], p: np.ndarray, q: np.ndarray
) -> None:
    """``Transform3D`` (translation, quaternion xyzw as float32), one chunk per row block.

    The columns are built directly in arrow memory (the types of rerun's own converters, see
    the tests), without rerun's per-call conversion and a copy out of numpy memory.
    """
    rr = _rr()
    d_t, d_q = rr.Transform3D.descriptor_translation(), rr.Transform3D.descriptor_quaternion()
    for a, b, tcol in blocks:
        columns = [
            _ArrowBatch(_fixed_size_rows(p[a:b], 3), d_t),
            _ArrowBatch(_fixed_size_rows(q[a:b], 4), d_q),
        ]
        rec.send_columns(entity, indexes=[tcol], columns=columns)


def _check_truth(truth: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    try:
        tt = _as_t_ns(truth["t_ns"])
        m = tt.shape[0]
        tq = _as_rows(truth["q_IG"], m, 4, "truth['q_IG']")
        tp = _as_rows(truth["p_G"], m, 3, "truth['p_G']")
    except KeyError as exc:
        raise ArgumentError(
            f"truth must be a dict with keys 't_ns', 'q_IG', 'p_G'; missing {exc}"
        ) from None
    tv = truth.get("v_G")
    if tv is not None:
        tv = _as_rows(tv, m, 3, "truth['v_G']")
    return tt, tq, tp, tv


def log_trajectory(
    path,
    t_ns,
    q_IG,
    p_G,
    v_G,
    bg,
    ba,
    P=None,
    truth: dict | None = None,
    spawn: bool = False,
    max_geometry_points: int = 2000,
    recording_id: str = "eskf",
    *,
    P_diag=None,
    P_pp=None,
    recording: rr_types.RecordingStream | None = None,
    chunk_points: int = 256,
    view_coordinates: str = "RIGHT_HAND_Z_UP",
    pose_rate_hz: float | None = DEFAULT_POSE_RATE_HZ,
    full_rate_poses: int = DEFAULT_FULL_RATE_POSES,
) -> None:
    """Log a whole estimated trajectory (and optionally its ground truth) in batches.

    Every series uses ``send_columns`` (in blocks of rows, see the module notes), so an hour at
    200 Hz (720 000 samples) takes about 0.2 s, half the time of propagating it. Time
    series are complete; the 3D path and the covariance ellipsoids are decimated to
    ``max_geometry_points`` evenly spaced samples; the pose transform is logged at every sample
    for the first ``full_rate_poses`` samples, then at ``pose_rate_hz`` of IMU time, and at the
    last sample. A layout (:func:`make_blueprint`) is sent with the recording.

    Parameters
    ----------
    path : str or path-like or None
        ``.rrd`` file to write (complete when this function returns), or None.
    t_ns : array_like of int, shape (N,)
        Sample times [ns] on the ``imu_time`` timeline (exact int64).
    q_IG : array_like, shape (N, 4)
        JPL quaternions (x, y, z, w), G→I; logged unchanged as Hamilton body-to-world.
    p_G, v_G : array_like, shape (N, 3)
        Position [m] and velocity [m/s] of the IMU in {G}.
    bg, ba : array_like, shape (N, 3)
        Gyroscope [rad/s] and accelerometer [m/s²] biases.
    P : array_like, shape (N, n, n) with n >= 15, or (N, 15), optional
        Error-state covariances (order ``[δθ, b_g, v, b_a, p]``) or their diagonals. With only
        the diagonal, ellipsoids are axis-aligned (unless ``P_pp`` is given).
    truth : dict, optional
        ``{"t_ns": (M,) int, "q_IG": (M, 4), "p_G": (M, 3)}`` (optionally ``"v_G": (M, 3)``):
        logged as a trajectory, and interpolated to ``t_ns`` for the errors with ±3σ bounds.
    spawn : bool, optional
        Also open a viewer (default False).
    max_geometry_points : int, optional
        Maximum number of decimated 3D samples (path points, ellipsoids), default 2000.
    recording_id : str, optional
        Rerun recording id (default ``"eskf"``).
    P_diag : array_like, shape (N, 15), optional
        Covariance diagonals, alternative to ``P``.
    P_pp : array_like, shape (N, 3, 3), optional
        Position covariance blocks (rotated ellipsoids together with ``P_diag``).
    recording : rerun.RecordingStream, optional
        Log into this existing stream instead of creating one (``path`` must be None and
        ``spawn`` False).
    chunk_points : int, optional
        Points per line-strip chunk entity (default 256).
    view_coordinates : str, optional
        :class:`rerun.ViewCoordinates` constant for ``world`` (default ``"RIGHT_HAND_Z_UP"``).
    pose_rate_hz : float or None, optional
        Rate [Hz of IMU time] of the pose transforms (estimate and truth) beyond the first
        ``full_rate_poses`` samples (default 30; None: every sample); the last sample always
        has its pose. See :class:`RerunLogger`.
    full_rate_poses : int, optional
        Samples of each stream logged with every pose before ``pose_rate_hz`` applies
        (default 12 000, one minute at 200 Hz).

    Raises
    ------
    ValueError
        On inconsistent shapes, or when there is nowhere to log.
    TypeError
        If ``t_ns`` is not an integer array.
    """
    t = _as_t_ns(t_ns)
    n = t.shape[0]
    q = _as_rows(q_IG, n, 4, "q_IG")
    p = _as_rows(p_G, n, 3, "p_G")
    v = _as_rows(v_G, n, 3, "v_G")
    diag, pp = _split_covariance(P, P_diag, P_pp, n)
    checked = _check_truth(truth) if truth is not None else None
    logger = RerunLogger(
        recording_id,
        path,
        spawn,
        recording=recording,
        blueprint=make_blueprint(
            with_truth=checked is not None,
            with_velocity_error=checked is not None and checked[3] is not None,
        ),
        max_geometry_points=max_geometry_points,
        chunk_points=chunk_points,
        view_coordinates=view_coordinates,
        pose_rate_hz=pose_rate_hz,
        full_rate_poses=full_rate_poses,
    )
    try:
        logger.log_states(t, q, p, v, bg, ba, P_diag=diag, P_pp=pp)
        if checked is not None:
            tt, tq, tp, tv = checked
            logger.log_truth_states(tt, tq, tp)
            truth_d = {"t_ns": tt, "q_IG": tq, "p_G": tp, "v_G": tv}
            logger.log_errors(t, q, p, v, diag, truth_d)
    finally:
        logger.close()
