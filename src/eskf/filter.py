r"""The VIO-facing filter object: a streaming IMU buffer, propagate-and-clone, a sliding window.

:class:`Filter` owns the nominal state, the error covariance ``P`` (15 + V + 6K), named state
variables (:mod:`eskf.variables`: time offset, extrinsics, camera and IMU intrinsics, landmarks;
``V`` their total size, 0 by default) and the K cloned poses, and exposes what a visual-inertial
pipeline calls from its driver callbacks:

* :meth:`Filter.feed_imu` — one sample or a burst, appended to a bounded buffer;
* :meth:`Filter.propagate_to` / :meth:`Filter.propagate_and_clone` — propagation with the
  :class:`~eskf.propagator.Propagator` over the buffered samples, interpolated at both ends, and
  stochastic cloning at camera times (:func:`eskf.clones.augment_clone`);
* :meth:`Filter.update` — one measurement hook (:class:`eskf.update.UpdateHook`) through
  :func:`eskf.update.ekf_update` against the current state and clones;
* :meth:`Filter.marginalize`, a maximum window size (oldest-first by default);
* :meth:`Filter.predict_pose` — a covariance-free, high-rate pose that leaves the filter unchanged;
* state variables: :meth:`Filter.add_variable`, :meth:`Filter.add_variable_from_measurement`,
  :meth:`Filter.marginalize_variable`, :meth:`Filter.variable`, :attr:`Filter.variables`,
  :meth:`Filter.first_estimate` (``docs/vio-state.md``);
* introspection: :attr:`Filter.t`, :attr:`Filter.window`, :attr:`Filter.buffer_span`,
  :attr:`Filter.counters`, :meth:`Filter.cov` of any named block (``"theta"``, ``"p"``,
  ``"clone3.p"``, ``"clone-1"`` …).

Documented policies
-------------------
Time stamps (IMU clock, seconds)
    A sample must be *newer* than the newest sample received so far. Older samples (out of
    order) raise :class:`~eskf.errors.TimestampError` naming the offending sample, and nothing of
    that call is stored (``out_of_order="error"``, the default), or they are dropped and counted
    in ``counters.out_of_order`` (``out_of_order="drop"``). A sample with the *same* stamp and the
    same values as the newest one is an exact duplicate: always dropped and counted
    (``counters.duplicates``). The same stamp with *different* values is a conflict, treated like an
    out-of-order sample (raise, or drop and count in ``counters.conflicts``).

Buffer and its safety margin
    Samples newer than the filter time are kept until they have been propagated over. Behind the
    filter time the buffer keeps exactly ``buffer_margin`` samples (at or before the filter time;
    default 2), everything older is discarded (``counters.trimmed``). Why 2: the default sample
    model ``"cubic"`` interpolates an interval ``[t_j, t_{j+1}]`` with the Lagrange cubic through the
    four samples ``j-1 … j+2``. The first interval of a propagation starts at the filter time
    ``t_f ∈ [t_k, t_{k+1})``, so its stencil needs ``t_{k-1}`` and ``t_k``: the two samples at or
    before ``t_f``. With them, propagating in pieces reproduces one batch propagation over the same
    nodes (to round-off); with one, the stencil shifts forward and the inputs differ at the 1e-6
    level (tested). ``"linear"`` and ``"hold"`` need one sample.

Look-ahead (``lookahead="require"``, the default)
    By the same argument, the last interval of a propagation to ``t`` needs two samples *at or
    after* ``t`` (``"cubic"``; one for ``"linear"``/``"hold"``), and at the very start of a stream,
    where the stencil is shifted forward, four samples in all. Until they have arrived,
    :meth:`propagate_to` raises :class:`~eskf.errors.CoverageError` ("feed more IMU"), and
    :meth:`can_propagate_to` / :meth:`can_clone_at` answer ``False``: a pipeline queues its camera
    frames until then, as OpenVINS does. This makes the result independent of how the IMU stream
    was cut into bursts. ``lookahead="allow"`` propagates with the one-sided stencil the propagator
    uses at the end of a batch and counts it (``counters.short_stencil``).

Coverage and extrapolation
    ``t`` beyond the newest sample (or a filter time before the oldest sample) raises
    :class:`~eskf.errors.CoverageError` stating the span the buffer covers. With
    ``extrapolation_limit > 0`` [s] a missing span up to that length is bridged by holding the end
    sample (zero-order hold), counted in ``counters.extrapolations`` and
    ``counters.extrapolated_time``; a one-sided stencil is then accepted too. Samples that arrive
    later with stamps inside an extrapolated span are accepted (they are newer than the newest).

IMU gaps
    Left to the propagator's ``gap_threshold`` / ``gap_policy`` (warn on the ``"eskf"`` logger,
    raise :class:`~eskf.errors.TimestampError`, or ignore); gaps met are counted in
    ``counters.gaps``. A failed propagation leaves the filter unchanged.

Camera–IMU time offset
    ``t_imu = t_cam + time_offset`` (OpenVINS' sign of ``t_d``): a camera frame stamped ``t_cam``
    on the camera clock was taken at ``t_cam + time_offset`` on the IMU clock. Clones carry the IMU
    time; :attr:`window_camera` gives their camera stamps. Fixed by default; estimated online when
    a :class:`~eskf.variables.TimeOffset` variable is in the state: the clone is then taken at
    ``t_cam + t̂_d`` and correlated with ``t_d`` through its Jacobian ``[ω̂_I; v̂_G]``
    (:func:`eskf.calibration.time_offset_clone_jacobian`).

Linearisation (``linearization``)
    ``"standard"`` (default): every Jacobian at the latest estimate. ``"fej"``: first-estimate
    Jacobians (OpenVINS): the IMU transition of each propagation is
    :func:`eskf.consistency.fej_transition` of the IMU first estimate at its start
    (:attr:`imu_first_estimate`, the propagated value before the updates since) and the propagated
    estimate at its end; first estimates are kept per clone (:attr:`clones_fej`) and per variable
    (:meth:`first_estimate`), and a measurement hook must evaluate its Jacobians there (residuals
    at the current estimate). ``"oc"``: observability-constrained EKF (msckf_vio):
    :func:`eskf.consistency.oc_transition` with the same stored null state; hooks modify their
    Jacobians with :func:`eskf.consistency.oc_measurement_jacobian` at :attr:`clones_fej`. Both
    need a non-rotating frame with constant gravity. Why not on by default: FEJ/OC only restore the
    unobservable directions when the *hooks* cooperate (``H N = 0`` needs their Jacobians at the
    same first estimates), which the filter cannot do for them; a hook written for the standard
    linearisation combined with an FEJ transition is linearised at two different points. The
    default also keeps the 15 + 6K path unchanged (the propagator's in-place compiled call).

Window
    ``max_clones`` (default 10) bounds the window; after a new clone exceeds it, clones are
    marginalised by ``window_policy``: ``"oldest"`` (default), ``"error"`` (raise instead, the
    caller marginalises with :meth:`marginalize`), ``"manual"`` (update first, then marginalise:
    the window may exceed ``max_clones`` after :meth:`propagate_and_clone`, so that an MSCKF can use
    the oldest clone's observations before it goes, as OpenVINS and msckf_vio do; the caller then
    calls :meth:`marginalize` or :meth:`trim_window`), or a callable ``policy(filter) -> index``.

Covariance storage and ``P``
    The covariance lives in a preallocated array with a block table
    (:class:`eskf.clones.CovarianceBuffer`): clones sit in slots that need not be in window order,
    so cloning and marginalising write or zero 6 rows and columns instead of copying the matrix, and
    a propagation updates the IMU rows and columns in place. :attr:`P` is a **read-only view of the
    live covariance in window order** ``[IMU, clone0 … clone{K-1}]``: :meth:`propagate_to` and
    :meth:`update` write into it in place (a view taken before them shows their result);
    :meth:`propagate_and_clone`, :meth:`marginalize` and :meth:`trim_window` change the window, and a
    view taken before them is invalid afterwards (its shape is the old one and its contents are
    unspecified): take ``filt.P`` again, or keep ``filt.P.copy()`` as a snapshot. The logical layout is
    ``[IMU (15), variables in insertion order, clone_0 … clone_{K-1}]``; a variable of size ``d``
    occupies ``⌈d/6⌉`` slots until the next compaction packs it; :meth:`add_variable` and
    :meth:`marginalize_variable` change the layout like a clone does. Reading :attr:`P`
    (and :meth:`propagate_to`'s and :meth:`update`'s results, whose ``P`` is that view) puts the
    slots back in window order first when a marginalisation left them out of order (``O(n²)``, once);
    :meth:`cov` and :meth:`sigma` read through the table without it.
"""

from __future__ import annotations

import logging
import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from ._checks import check_imu_finite, check_input_covariance, finite_time, imu_arrays
from ._threads import single_threaded_blas
from .clones import _POSE_ROWS, CovarianceBuffer
from .consistency import LINEARIZATIONS as _LINEARIZATIONS
from .errors import (
    ArgumentError,
    ArgumentTypeError,
    BlockKeyError,
    CloneIndexError,
    CovarianceError,
    CoverageError,
    MeasurementError,
    NonFiniteError,
    TimestampError,
)
from .propagator import SAMPLE_MODELS, PropagationResult, sample_stencil
from .propagator import _result as _propagation_result
from .state import (
    BA,
    BG,
    CLONE_DIM,
    ERROR_BLOCKS,
    IMU_DIM,
    ClonePose,
    NominalState,
    V,
    n_clones,
    parse_block_name,
)
from .state import P as P_
from .update import (
    COVARIANCE_FORMS,
    Measurement,
    StackedUpdateResult,
    UpdateResult,
    _blas,
    _check_measurement,
    _clone_pose,
    _label,
    _s_not_pd,
    apply_joseph,
    apply_update,
    chi2_threshold,
    exp_times,
    innovation,
    nis_of,
    reset_attitudes,
    touched_columns,
)
from .variables import ImuIntrinsicsVar, TimeOffset, Variable

__all__ = ["Filter", "FilterCounters", "StackedUpdateResult"]

logger = logging.getLogger("eskf.filter")

OUT_OF_ORDER_POLICIES = ("error", "drop")
LOOKAHEAD_POLICIES = ("require", "allow")
_DEFAULT = object()
WINDOW_POLICIES = ("oldest", "error", "manual")
#: ``linearization`` options of :class:`Filter` (see "Linearisation" in the module docstring).
LINEARIZATIONS = _LINEARIZATIONS


class _FilterPropagationResult(PropagationResult):
    """What :meth:`Filter.propagate_to` returns: a :class:`~eskf.propagator.PropagationResult` whose
    ``P`` is the filter's :attr:`Filter.P` when read (re-ordering the slots then, not on every
    propagation: a marginalisation leaves them out of order and ``propagate_to`` runs every frame)."""

    __slots__ = ("_filter",)

    @property
    def P(self) -> np.ndarray:  # noqa: D102 - documented on the class
        return self._filter.P


class _FilterUpdateResult(UpdateResult):
    """What :meth:`Filter.update` returns: an :class:`~eskf.update.UpdateResult` whose ``P`` is the
    filter's :attr:`Filter.P` when read (no re-ordering of the slots on every update)."""

    @property
    def P(self) -> np.ndarray:  # noqa: D102 - documented on the class
        return self.__dict__["_filter"].P

    @P.setter
    def P(self, value) -> None:  # the dataclass __init__ sets it; the filter is the source
        pass


class _FilterStackedResult(StackedUpdateResult):
    """:class:`~eskf.update.StackedUpdateResult` with ``P`` read through the filter (see above)."""

    @property
    def P(self) -> np.ndarray:  # noqa: D102 - documented on the class
        return self.__dict__["_filter"].P

    @P.setter
    def P(self, value) -> None:
        pass


def _work(a: np.ndarray, dtype=np.float64) -> np.ndarray:
    """``a`` as a C-contiguous writable array of ``dtype`` (a copy only when it is not): one compiled
    signature for the compiled update whatever the caller's arrays are."""
    if a.dtype != dtype or not a.flags.c_contiguous or not a.flags.writeable:
        return np.array(a, dtype=dtype, order="C")
    return a


_NO_POSE = (np.zeros(4), np.zeros(3))  # window_call's (q, p) when no clone is added
for _a in _NO_POSE:
    _a.setflags(write=False)  # read-only, as a state's arrays (one compiled signature)

_RESULT_SLOTS = tuple(PropagationResult.__dict__[f.name] for f in fields(PropagationResult))
_FILTER_OF = _FilterPropagationResult.__dict__["_filter"]
_NUMBER = (float, int, np.floating, np.integer)




@dataclass(slots=True)
class FilterCounters:
    """What the filter has counted since construction (a snapshot; see :attr:`Filter.counters`).

    Attributes
    ----------
    received : int
        IMU samples handed to :meth:`Filter.feed_imu`.
    buffered : int
        Samples accepted into the buffer.
    duplicates : int
        Exact duplicates dropped (same stamp and values as the newest sample).
    out_of_order : int
        Samples older than the newest, dropped (``out_of_order="drop"``).
    conflicts : int
        Samples with the newest stamp but different values, dropped (``out_of_order="drop"``).
    trimmed : int
        Samples discarded behind the filter time.
    propagations : int
        Successful propagations that advanced the filter time.
    short_stencil : int
        Propagations whose end used a one-sided interpolation stencil.
    extrapolations : int
        Propagations that held an end sample over a span not covered by the buffer.
    extrapolated_time : float
        Total held span [s].
    gaps : int
        IMU gaps reported by the propagator.
    clones_added, marginalized : int
        Window bookkeeping.
    updates, accepted, gated, skipped : int
        :meth:`Filter.update` calls and their outcomes (``skipped``: the hook returned ``None``).
    """

    received: int = 0
    buffered: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    conflicts: int = 0
    trimmed: int = 0
    propagations: int = 0
    short_stencil: int = 0
    extrapolations: int = 0
    extrapolated_time: float = 0.0
    gaps: int = 0
    clones_added: int = 0
    marginalized: int = 0
    updates: int = 0
    accepted: int = 0
    gated: int = 0
    skipped: int = 0


class _Plan(NamedTuple):
    """The samples ``[i0, i1)`` (buffer-relative) a propagation to ``t_target`` uses (a tuple: built
    on every camera interval)."""

    i0: int
    i1: int
    short: bool
    extrapolated: float
    k_end: int  # last buffered sample at or before t_target (-1: none): the trim after propagating


class Filter:
    """A mutable MSCKF-style filter: nominal state, covariance, clones and an IMU buffer.

    Parameters
    ----------
    propagator : eskf.propagator.Propagator
        Propagation model (frame, noise, integrator, discretisation, sample model, gap policy).
    state : NominalState
        Initial nominal state; ``state.t`` [s, IMU clock] is the filter time.
    P : array_like, shape (15 + 6K, 15 + 6K)
        Initial error covariance (``[δθ, b̃_g, ṽ, b̃_a, p̃]``, then K clones ``[δθ_c, p̃_c]``):
        finite, symmetric to ``eskf._checks.ASYMMETRY_TOLERANCE`` (1e-8) of its largest entry and
        positive semi-definite, else :class:`~eskf.errors.CovarianceError`. It is symmetrised;
        its asymmetry ``max |P − Pᵀ|`` is kept as :attr:`input_asymmetry`.
    clones : sequence of ClonePose, length K, optional
        Initial clones matching ``P``.
    time_offset : float, default 0.0
        ``t_d`` [s] with ``t_imu = t_cam + t_d``.
    max_clones : int or None, default 10
        Maximum window size (``None``: unbounded).
    window_policy : {"oldest", "error", "manual"} or callable, default "oldest"
        What happens when a new clone exceeds ``max_clones`` (see the module docstring).
    buffer_margin : int, default 2
        Samples kept at or before the filter time; at least what the sample model's stencil needs
        (2 for ``"cubic"``, 1 otherwise).
    out_of_order : {"error", "drop"}, default "error"
        Policy for samples older than the newest.
    lookahead : {"require", "allow"}, default "require"
        Whether a propagation end needs its full interpolation stencil.
    extrapolation_limit : float, default 0.0
        Longest span [s] bridged by holding an end sample; 0 disables extrapolation.
    chi2_probability : float or None, default None
        Default χ² gate of :meth:`update` (e.g. 0.99); ``None``: no gating.
    covariance_form : {"cholesky", "joseph"}, default "cholesky"
        Covariance update of :meth:`update` (accuracy and cost in :mod:`eskf.update`).
    linearization : {"standard", "fej", "oc"}, default "standard"
        Linearisation of the IMU transition (module docstring, "Linearisation"): latest estimate,
        first-estimate Jacobians, or observability-constrained. ``"fej"``/``"oc"`` raise
        :class:`~eskf.errors.ArgumentError` for a rotating frame or a gravity gradient.

    Examples
    --------
    >>> filt = Filter(prop, state0, P0)                      # doctest: +SKIP
    >>> filt.feed_imu(t, omega_m, accel_m)                   # driver callback, any burst size
    >>> if filt.can_clone_at(t_cam):                         # camera frame (queued until covered)
    ...     filt.propagate_and_clone(t_cam)
    ...     res = filt.update(RelativePoseUpdate(q_ba, p_a_b, sigma_theta=3e-3, sigma_p=0.01))
    """

    def __init__(
        self,
        propagator,
        state: NominalState,
        P,
        clones: Sequence[ClonePose] = (),
        *,
        time_offset: float = 0.0,
        max_clones: int | None = 10,
        window_policy: str | Callable[[Filter], int] = "oldest",
        buffer_margin: int = 2,
        out_of_order: str = "error",
        lookahead: str = "require",
        extrapolation_limit: float = 0.0,
        chi2_probability: float | None = None,
        covariance_form: str = "cholesky",
        linearization: str = "standard",
    ):
        model = getattr(propagator, "sample_model", "cubic")
        if model not in SAMPLE_MODELS:
            raise ArgumentError(f"unsupported sample_model {model!r} of the propagator")
        P = np.array(P, dtype=float, copy=True)
        if P.ndim != 2 or P.shape[0] != P.shape[1]:
            raise ArgumentError(f"P must be square, got shape {P.shape}")
        # finite, symmetric within eskf._checks.ASYMMETRY_TOLERANCE, PSD; kept symmetric from here on
        self.input_asymmetry = check_input_covariance(
            P, "P", float(getattr(propagator, "psd_tolerance", 1e-9))
        )
        if self.input_asymmetry:
            P = 0.5 * (P + P.T)
        K = n_clones(P.shape[0])
        clones = tuple(clones)
        if len(clones) != K:
            raise ArgumentError(f"P holds {K} clones but {len(clones)} clone poses were given")
        if not isinstance(state, NominalState):
            raise ArgumentTypeError(f"state must be a NominalState, got {type(state).__name__}")
        if max_clones is not None and max_clones < 1:
            raise ArgumentError(f"max_clones must be >= 1 or None, got {max_clones!r}")
        if not (callable(window_policy) or window_policy in WINDOW_POLICIES):
            raise ArgumentError(f"window_policy must be 'oldest', 'error', 'manual' or a callable, got {window_policy!r}")
        stencil = sample_stencil(model)
        need = stencil.before
        if int(buffer_margin) < need:
            raise ArgumentError(
                f"buffer_margin must be >= {need} for sample_model {model!r} (the interpolation stencil "
                f"needs {need} sample(s) at or before the filter time), got {buffer_margin!r}"
            )
        if out_of_order not in OUT_OF_ORDER_POLICIES:
            raise ArgumentError(f"out_of_order must be one of {OUT_OF_ORDER_POLICIES}, got {out_of_order!r}")
        if lookahead not in LOOKAHEAD_POLICIES:
            raise ArgumentError(f"lookahead must be one of {LOOKAHEAD_POLICIES}, got {lookahead!r}")
        if not (math.isfinite(extrapolation_limit) and extrapolation_limit >= 0.0):
            raise ArgumentError(f"extrapolation_limit must be finite and >= 0 s, got {extrapolation_limit!r}")
        if not math.isfinite(time_offset):
            raise ArgumentError(f"time_offset must be finite, got {time_offset!r}")
        if chi2_probability is not None and not 0.0 < chi2_probability < 1.0:
            raise ArgumentError(f"chi2_probability must be in (0, 1) or None, got {chi2_probability!r}")

        if linearization not in LINEARIZATIONS:
            raise ArgumentError(f"linearization must be one of {LINEARIZATIONS}, got {linearization!r}")
        self._g_lin = None
        if linearization != "standard":
            from .consistency import _gravity_of

            self._g_lin = _gravity_of(propagator.frame)  # non-rotating, constant gravity (else ArgumentError)

        self.propagator = propagator
        self.linearization = linearization
        self._fej_on = linearization != "standard"
        self._vars: dict[str, Variable] = {}
        self._td_name: str | None = None  # the TimeOffset variable, if any
        self._intr_name: str | None = None  # the ImuIntrinsicsVar, if any
        self._intr_fixed = None  # intrinsics kept as constants after marginalising their variable
        self._imu_fej = state  # IMU first estimate at the filter time (x̂_{k|k-1}; FEJ/OC only)
        self._last_phi = None  # Φ of the last propagation (FEJ/OC/intrinsics paths)
        self.time_offset = float(time_offset)
        self.max_clones = None if max_clones is None else int(max_clones)
        self.window_policy = window_policy
        self.buffer_margin = int(buffer_margin)
        self.out_of_order = out_of_order
        self.lookahead = lookahead
        self.extrapolation_limit = float(extrapolation_limit)
        self.chi2_probability = chi2_probability
        if covariance_form not in COVARIANCE_FORMS:
            raise ArgumentError(f"covariance_form must be one of {COVARIANCE_FORMS}, got {covariance_form!r}")
        self.covariance_form = covariance_form
        self._need_after, self._need_before, self._stencil_size = stencil.after, stencil.before, stencil.size

        self._state = state
        # slots: the window plus the clone taken before the oldest goes; unbounded: room to grow by 8
        slots = K + 8 if self.max_clones is None else max(K, self.max_clones + 1)
        self._cov = CovarianceBuffer(P, slots)
        self._col_cache: tuple[int, dict] = (-1, {})
        self._layout_cache: tuple | None = None  # (version, rows, rot, add) of the compiled update
        self._fast_update = _DEFAULT  # eskf._kernels.filter once looked up (None: the numpy update)
        self._frame = None  # frame_call's packed arguments for the propagator (False: not available)
        self._xs = (None, None)  # (state, its packed read-only (16,) array) when frame_call made the state
        # clones in window order: times (lists) and poses (rows of arrays; grown on demand)
        self._clone_t: list[float] = [c.t for c in clones]
        self._clone_cam_t: list[float] = [c.t - self.time_offset for c in clones]
        self._cq = np.zeros((slots, 4))
        self._cp = np.zeros((slots, 3))
        for k, c in enumerate(clones):
            self._cq[k] = c.q
            self._cp[k] = c.p
        if self._fej_on:  # first estimates of the clones (their value when cloned)
            self._cq_fej = self._cq.copy()
            self._cp_fej = self._cp.copy()
        self._clones_cache: tuple[ClonePose, ...] | None = tuple(clones)
        self._counters = FilterCounters()
        self._fed = 0  # samples of the single-sample feed (received and buffered; see counters)
        # IMU buffer: rows [b0, b1) of _bt (time), _bgyro (omega_m) and _bacc (accel_m); separate arrays so
        # that a window of rows is C-contiguous and goes to the compiled propagation without a copy.
        self._bt = np.empty(256)
        self._bgyro = np.empty((256, 3))
        self._bacc = np.empty((256, 3))
        self._b0 = 0
        self._b1 = 0
        self._t_newest = -math.inf  # newest buffered stamp, a float (the single-sample feed compares it)
        self._buffer_views()
        self._warned_drop = False

    def __getstate__(self):
        # the buffer's memoryviews and the compiled module do not pickle: rebuilt on load
        d = self.__dict__.copy()
        for k in ("_mt", "_mgyro", "_macc", "_fast_update", "_frame"):
            d.pop(k, None)
        return d

    def __setstate__(self, d) -> None:
        for old, new in (("_bw", "_bgyro"), ("_ba", "_bacc")):  # pickled before the buffer's rename
            if old in d:
                d[new] = d.pop(old)
        self.__dict__.update(d)
        self.__dict__.setdefault("_fed", 0)  # (pickled before the single-sample counter existed)
        self._fast_update = _DEFAULT
        self._frame = None
        self._buffer_views()

    def __repr__(self) -> str:
        span = self.buffer_span
        return (
            f"Filter(t={self.t!r}, clones={len(self._clone_t)}, buffer={self.buffer_size} samples"
            + (f" [{float(span[0])!r}, {float(span[1])!r}] s" if span else "")
            + f", time_offset={self.time_offset!r}"
            + (f", variables={list(self._vars)}" if self._vars else "")
            + (f", linearization={self.linearization!r}" if self._fej_on else "")
            + ")"
        )

    # ------------------------------------------------------------------ introspection
    @property
    def t(self) -> float:
        """Filter time [s, IMU clock]."""
        return self._state.t

    @property
    def state(self) -> NominalState:
        """Current nominal IMU state (immutable)."""
        return self._state

    @property
    def P(self) -> np.ndarray:
        """Error covariance (15 + V + 6K, same) ``[IMU (15), variables in insertion order (V),
        clone_0 … clone_{K-1}]``: a read-only view of the live array.

        Valid until the window changes (:meth:`propagate_and_clone`, :meth:`marginalize`,
        :meth:`trim_window`); :meth:`propagate_to` and :meth:`update` change it in place. Keep
        ``filt.P.copy()`` for a snapshot (see "Covariance storage" in the module docstring).
        """
        cov = self._cov
        cov.compact()
        n = cov.dim
        v = cov.array[:n, :n]
        v.setflags(write=False)
        return v

    @property
    def clones(self) -> tuple[ClonePose, ...]:
        """The window, oldest first; clone ``k`` is block ``"clone{k}"`` of :attr:`P`."""
        c = self._clones_cache
        if c is None:
            K = len(self._clone_t)
            q = self._cq[:K].copy()
            p = self._cp[:K].copy()
            q.setflags(write=False)
            p.setflags(write=False)
            c = self._clones_cache = tuple(_clone_pose(t, q[k], p[k]) for k, t in enumerate(self._clone_t))
        return c

    @property
    def n_clones(self) -> int:
        return len(self._clone_t)

    @property
    def window(self) -> tuple[float, ...]:
        """Clone times [s, IMU clock], oldest first."""
        return tuple(self._clone_t)

    @property
    def window_camera(self) -> tuple[float, ...]:
        """Clone times on the camera clock [s] (the ``t_cam`` passed to :meth:`propagate_and_clone`)."""
        return tuple(self._clone_cam_t)

    @property
    def buffer_size(self) -> int:
        """Number of buffered IMU samples."""
        return self._b1 - self._b0

    @property
    def buffer_span(self) -> tuple[float, float] | None:
        """``(oldest, newest)`` buffered sample time [s], or ``None`` when empty."""
        if self._b1 == self._b0:
            return None
        return float(self._bt[self._b0]), float(self._bt[self._b1 - 1])

    @property
    def buffer(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the buffered samples ``(t (N,), omega_m (N, 3), accel_m (N, 3))``."""
        t, w, a = self._view()
        return t.copy(), w.copy(), a.copy()

    @property
    def counters(self) -> FilterCounters:
        """A snapshot of the counters (see :class:`FilterCounters`)."""
        c = replace(self._counters)
        c.received += self._fed
        c.buffered += self._fed
        return c

    def _resolve(self, name: str) -> tuple[str, object, int, int]:
        """The one resolver of block names (``cov``, ``sigma``, ``block``, ``Measurement.H``):
        ``(kind, ident, offset, size)`` with ``kind`` ``"imu"`` (ident ``None``, offset = start),
        ``"clone"`` (ident = the clone's index ``0 <= k < K``) or ``"var"`` (ident = the variable's
        name), ``offset`` within that block."""
        if not isinstance(name, str):
            raise BlockKeyError(f"block names are strings, got {name!r}")
        kind, k, sub = parse_block_name(name)
        if kind == "imu":
            sl = ERROR_BLOCKS[name]
            return "imu", None, sl.start, sl.stop - sl.start
        if kind == "clone":
            K = len(self._clone_t)
            if not -K <= k < K:
                raise CloneIndexError(f"block {name!r}: clone index {k} out of range for a window of {K} clones")
            if sub is None:
                return "clone", k % K, 0, CLONE_DIM
            return "clone", k % K, (0 if sub == "theta" else 3), 3
        head, dot, sub = name.partition(".")
        var = self._vars.get(head)
        if var is None:
            raise BlockKeyError(
                f"unknown error-state block {name!r}; expected one of {sorted(ERROR_BLOCKS)}, "
                f"'clone<k>[.theta|.p]' or a variable {list(self._vars)}"
            )
        if not dot:
            return "var", head, 0, var.size
        sl = var.blocks.get(sub)
        if sl is None:
            raise BlockKeyError(
                f"unknown block {sub!r} of variable {head!r} ({type(var).__name__}); expected one of {list(var.blocks)}"
            )
        return "var", head, sl.start, sl.stop - sl.start

    def block(self, name: str) -> slice:
        """Slice of a named error-state block in :attr:`P` (logical layout ``[IMU, variables,
        clones]``); clone indices may be negative (``"clone-1.p"``), variables are addressed by
        name and sub-block (``"cam0"``, ``"cam0.theta"``)."""
        kind, ident, off, size = self._resolve(name)
        if kind == "imu":
            return slice(off, off + size)
        V = self._cov.var_dim
        if kind == "clone":
            start = IMU_DIM + V + CLONE_DIM * ident + off
            return slice(start, start + size)
        start = IMU_DIM
        for vname, entry in self._cov.vars.items():
            if vname == ident:
                break
            start += entry[1]
        return slice(start + off, start + off + size)

    def _columns(self, name: str) -> tuple[int, int]:
        """``(start, size)`` of a named block in the covariance array (the block table; cached per layout)."""
        cache = self._col_cache
        if cache[0] != self._cov.version:
            cache = self._col_cache = (self._cov.version, {})
        hit = cache[1].get(name)
        if hit is not None:
            return hit
        sl = ERROR_BLOCKS.get(name)
        if sl is not None:
            hit = sl.start, sl.stop - sl.start
        else:
            kind, ident, off, size = self._resolve(name)
            if kind == "clone":
                hit = self._cov.starts[ident] + off, size
            else:
                hit = self._cov.vars[ident][0] + off, size
        cache[1][name] = hit
        return hit

    def cov(self, name: str, other: str | None = None) -> np.ndarray:
        """Covariance of a named block, or the cross-covariance of two blocks (a copy).

        Parameters
        ----------
        name, other : str
            ``"theta"`` [rad²], ``"bg"``, ``"v"``, ``"ba"``, ``"p"`` [m²], ``"clone{k}"`` (6×6),
            ``"clone{k}.theta"``, ``"clone{k}.p"``; negative ``k`` counts from the newest clone;
            a variable's name (``"td"``, ``"cam0"``) or sub-block (``"cam0.theta"``,
            :attr:`eskf.variables.Variable.blocks`).

        Returns
        -------
        ndarray (a, b)
        """
        a0, na = self._columns(name)
        b0, nb = (a0, na) if other is None else self._columns(other)
        return self._cov.array[a0:a0 + na, b0:b0 + nb].copy()

    def sigma(self, name: str) -> np.ndarray:
        """Standard deviations of a named block (square root of the diagonal of :meth:`cov`)."""
        return np.sqrt(np.diag(self.cov(name)))

    # ------------------------------------------------------------------ variables (issue 16)
    @property
    def time_offset(self) -> float:
        """Camera–IMU time offset ``t_d`` [s] (``t_imu = t_cam + t_d``): the estimate of the
        :class:`~eskf.variables.TimeOffset` variable when one is in the state, else the fixed
        value given at construction (assignable then)."""
        name = self._td_name
        return self._time_offset if name is None else self._vars[name].t_d

    @time_offset.setter
    def time_offset(self, value: float) -> None:
        if self._td_name is not None:
            raise ArgumentError(
                f"the time offset is the state variable {self._td_name!r}: it changes through updates, "
                "not by assignment (marginalize_variable() it first to fix it)"
            )
        value = float(value)
        if not math.isfinite(value):
            raise ArgumentError(f"time_offset must be finite, got {value!r}")
        self._time_offset = value

    @property
    def variables(self) -> Mapping[str, Variable]:
        """Read-only live mapping of variable name → current value, in insertion order (the order
        of their blocks in :attr:`P`)."""
        return MappingProxyType(self._vars)

    def variable(self, name: str) -> Variable:
        """Current value of variable ``name`` (immutable; :mod:`eskf.variables`)."""
        try:
            return self._vars[name]
        except (KeyError, TypeError):
            raise BlockKeyError(f"no variable {name!r} in the state; variables: {list(self._vars)}") from None

    def first_estimate(self, name: str) -> Variable:
        """First estimate of variable ``name`` (its value when added, or after its initialisation
        from a measurement): where an FEJ measurement hook linearises its Jacobians."""
        return self.variable(name).first_estimate

    @property
    def imu_first_estimate(self) -> NominalState:
        """IMU state at the filter time as propagated, before any update since (``x̂_{k|k-1}``):
        the FEJ linearisation point of the IMU and OC's null state. With
        ``linearization="standard"`` first estimates are not tracked: the current state."""
        return self._imu_fej if self._fej_on else self._state

    @property
    def clones_fej(self) -> tuple[ClonePose, ...]:
        """The window at the clones' first estimates (their value when cloned), oldest first:
        what an FEJ (or OC) hook evaluates its clone Jacobians at (the residual uses
        :attr:`clones`). With ``linearization="standard"``: :attr:`clones`."""
        if not self._fej_on:
            return self.clones
        K = len(self._clone_t)
        q, p = self._cq_fej[:K].copy(), self._cp_fej[:K].copy()
        q.setflags(write=False)
        p.setflags(write=False)
        return tuple(_clone_pose(t, q[k], p[k]) for k, t in enumerate(self._clone_t))

    @property
    def last_transition(self) -> np.ndarray | None:
        """``Φ`` (15, 15) the last propagation applied to the IMU rows when it was not the
        propagator's own (FEJ, OC, IMU intrinsics), else ``None`` (then it is the propagator's,
        :attr:`eskf.propagator.PropagationResult.Phi`)."""
        return None if self._last_phi is None else self._last_phi.copy()

    def _check_new_name(self, name) -> None:
        if not isinstance(name, str) or not name:
            raise ArgumentError(f"a variable name must be a non-empty string, got {name!r}")
        if name in ERROR_BLOCKS or name.startswith("clone") or "." in name:
            raise ArgumentError(
                f"variable name {name!r} collides with the IMU/clone block names ({sorted(ERROR_BLOCKS)}, "
                "'clone<k>') or contains '.' (the sub-block separator)"
            )
        if name in self._vars:
            raise ArgumentError(f"the state already has a variable {name!r}")

    def _check_new_variable(self, name, var) -> None:
        self._check_new_name(name)
        if not isinstance(var, Variable):
            raise ArgumentTypeError(f"variable {name!r} must be an eskf.variables.Variable, got {type(var).__name__}")
        if isinstance(var, TimeOffset) and self._td_name is not None:
            raise ArgumentError(f"the state already has a time offset ({self._td_name!r})")
        if isinstance(var, ImuIntrinsicsVar) and self._intr_name is not None:
            raise ArgumentError(f"the state already has IMU intrinsics ({self._intr_name!r})")

    def _register(self, name, var) -> None:
        self._vars[name] = var
        if isinstance(var, TimeOffset):
            self._td_name = name
        elif isinstance(var, ImuIntrinsicsVar):
            self._intr_name = name
            self._intr_fixed = None

    def add_variable(self, name: str, var: Variable, cov, cross: Mapping[str, np.ndarray] | None = None) -> None:
        """Add a variable to the state with a prior.

        Parameters
        ----------
        name : str
            New block name (not an IMU block, not ``"clone…"``, no ``"."``).
        var : eskf.variables.Variable
            Its value (estimate; its first estimate is kept for FEJ). At most one
            :class:`~eskf.variables.TimeOffset` and one :class:`~eskf.variables.ImuIntrinsicsVar`.
        cov : array_like, shape (d, d)
            Prior covariance (finite, symmetric, PSD) in the variable's error units.
        cross : mapping of block name → array_like (d, k), optional
            Cross-covariance with existing blocks (``"p"``, ``"clone-1"``, another variable…);
            default zero. The joint covariance must stay PSD.

        Raises
        ------
        ArgumentError
            A bad or taken name, wrong shapes (:class:`~eskf.errors.ArgumentTypeError` for a value
            that is not a Variable).
        CovarianceError
            ``cov`` (or the joint covariance with ``cross``) not finite, symmetric or PSD; the
            filter is then unchanged.
        """
        self._check_new_variable(name, var)
        d = var.size
        C = np.array(cov, dtype=float)
        if C.shape != (d, d):
            raise ArgumentError(f"cov of variable {name!r} ({type(var).__name__}) must have shape ({d}, {d}), got {C.shape}")
        if check_input_covariance(C, f"cov of {name!r}", float(getattr(self.propagator, "psd_tolerance", 1e-9))):
            C = 0.5 * (C + C.T)
        blocks = []
        for bname, X in (cross or {}).items():
            if bname == name:
                raise ArgumentError(f"cross of {name!r} names the variable itself; put its covariance in cov")
            _, size = self._columns(bname)  # validates the name
            X = np.array(X, dtype=float)
            if X.shape != (d, size):
                raise ArgumentError(f"cross[{bname!r}] of variable {name!r} must have shape ({d}, {size}), got {X.shape}")
            if not np.isfinite(X).all():
                raise CovarianceError(f"cross[{bname!r}] of variable {name!r} is not finite")
            blocks.append((bname, X))
        s = self._cov.add_variable(name, d)
        A = self._cov.array
        A[s:s + d, s:s + d] = C
        for bname, X in blocks:
            c0, size = self._columns(bname)
            A[s:s + d, c0:c0 + size] = X
            A[c0:c0 + size, s:s + d] = X.T
        if blocks:
            try:
                check_input_covariance(self._cov.logical(), "the covariance with the new variable",
                                       float(getattr(self.propagator, "psd_tolerance", 1e-9)))
            except CovarianceError as exc:
                self._cov.remove_variable(name)
                raise CovarianceError(f"add_variable({name!r}): cov and cross make {exc}") from None
        self._register(name, var)

    def add_variable_from_measurement(
        self, name: str, var: Variable, H_x, H_f, r, R, method: str = "invertible", chi2_probability: float = 0.95,
    ) -> bool:
        """Add a variable initialised from a measurement ``r = H_x δx + H_f δf + n`` (OpenVINS'
        ``StateHelper::initialize`` / ``initialize_invertible``; :mod:`eskf.landmarks`).

        Parameters
        ----------
        name, var
            As :meth:`add_variable`; ``var`` is the initial guess the residual was formed at.
        H_x : mapping of block name → ndarray (m, k), or ndarray (m, n)
            Jacobian with respect to the existing error state (as :attr:`Measurement.H`).
        H_f : array_like, shape (m, d)
            Jacobian with respect to the new variable's error.
        r : array_like, shape (m,)
            Residual ``z − h(x̂, f̂)``.
        R : array_like, shape (m, m)
            Measurement noise (symmetric positive definite).
        method : {"invertible", "delayed"}
            ``"invertible"``: ``m = d``, ``H_f`` invertible; nothing else changes. ``"delayed"``:
            ``m > d``; the ``m − d`` rows independent of ``f`` update the existing state after a χ²
            test.
        chi2_probability : float, default 0.95
            Confidence of the delayed case's χ² test (OpenVINS' 0.95, multiplier 1).

        Returns
        -------
        bool
            ``False`` when the delayed χ² test rejected the measurement (nothing changed).
            Otherwise the variable is in the state at ``var ⊞ δf̂`` (that value is also its first
            estimate), and (delayed) the other blocks are corrected.
        """
        from .landmarks import initialize_delayed, initialize_invertible

        self._check_new_variable(name, var)
        if method not in ("invertible", "delayed"):
            raise ArgumentError(f"method must be 'invertible' or 'delayed', got {method!r}")
        if not 0.0 < chi2_probability < 1.0:
            raise ArgumentError(f"chi2_probability must be in (0, 1), got {chi2_probability!r}")
        meas = Measurement(r, H_x, R, f"initialisation of {name!r}")  # shapes of r and R
        r, R = meas.residual, meas.R
        m, d = r.size, var.size
        H_f = np.atleast_2d(np.asarray(H_f, dtype=float))
        if H_f.shape != (m, d):
            raise ArgumentError(f"H_f must have shape ({m}, {d}), got {H_f.shape}")
        if method == "invertible" and m != d:
            raise ArgumentError(f"the invertible case needs m = d = {d} rows, got {m}; use method='delayed'")
        if not (np.isfinite(r).all() and np.isfinite(H_f).all()):
            raise MeasurementError(f"initialisation of {name!r}: r and H_f must be finite")
        check_input_covariance(R, "R", 0.0)
        _blas()
        with single_threaded_blas():
            s = self._cov.add_variable(name, d)  # zero rows: the functions below see an f-free P
            try:
                if isinstance(meas.H, Mapping):
                    cols, Hc = self._touched(meas.H, m, meas.name)
                else:  # full width over the state without the new variable (its rows are zero)
                    idx = self._cov.index()
                    idx = idx[(idx < s) | (idx >= s + d)]
                    cols, Hc = touched_columns(meas.H, m, idx.shape[0], name=meas.name)
                    cols = idx[cols]
                A = self._cov.array
                N = A.shape[0]
                if method == "invertible":
                    P_aug, df = initialize_invertible(A, cols, Hc, H_f, r, R)
                    dx = np.zeros(N)
                    accepted = True
                else:
                    res = initialize_delayed(A, cols, Hc, H_f, r, R, confidence=chi2_probability)
                    accepted = res.accepted
                    if accepted:
                        P_aug, dx, df = res.P, res.dx[:N].copy(), res.dx[N:]
            except BaseException:
                self._cov.remove_variable(name)
                raise
            if not accepted:
                self._cov.remove_variable(name)
                return False
            A[:N, :N] = P_aug[:N, :N]
            A[s:s + d, :N] = P_aug[N:, :N]
            A[:N, s:s + d] = P_aug[:N, N:]
            A[s:s + d, s:s + d] = P_aug[N:, N:]
            dx[s:s + d] = df
            self._register(name, var)
            self._inject(dx)
            self._vars[name] = self._vars[name].with_first_estimate()
        return True

    def marginalize_variable(self, name: str) -> Variable:
        """Remove variable ``name`` and its rows/columns from ``P`` (other blocks unchanged).

        A marginalised :class:`~eskf.variables.TimeOffset` becomes the fixed :attr:`time_offset`
        (its last estimate); marginalised IMU intrinsics keep correcting the samples as constants.

        Returns
        -------
        Variable
            Its last value.
        """
        var = self.variable(name)
        self._cov.remove_variable(name)
        del self._vars[name]
        if name == self._td_name:
            self._td_name = None
            self._time_offset = var.t_d
        elif name == self._intr_name:
            self._intr_name = None
            self._intr_fixed = var.intrinsics
        return var

    # ------------------------------------------------------------------ IMU buffer
    def _view(self):
        b0, b1 = self._b0, self._b1
        return self._bt[b0:b1], self._bgyro[b0:b1], self._bacc[b0:b1]

    def _times(self):
        return self._bt[self._b0 : self._b1]

    def _buffer_views(self) -> None:
        """Flat float memoryviews of the buffer arrays: the single-sample feed writes its 7 values
        through them (~0.6 µs less per sample than three numpy row assignments)."""
        self._mt = memoryview(self._bt)
        self._mgyro = memoryview(self._bgyro).cast("B").cast("d")
        self._macc = memoryview(self._bacc).cast("B").cast("d")
        self._cap = self._bt.shape[0]

    def _compact_buffer(self) -> int:
        """Move the buffered rows to the front of the arrays in place (what :meth:`_append` does when
        the rows fill less than half of them, without new arrays); returns the new end row."""
        b0, b1 = self._b0, self._b1
        n = b1 - b0
        self._bt[:n] = self._bt[b0:b1]  # (numpy copies overlapping ranges correctly)
        self._bgyro[:n] = self._bgyro[b0:b1]
        self._bacc[:n] = self._bacc[b0:b1]
        self._b0, self._b1 = 0, n
        return n

    def _append(self, t: np.ndarray, u: np.ndarray) -> None:
        k = t.shape[0]
        n = self._b1 - self._b0
        cap = self._bt.shape[0]
        if self._b1 + k > cap:
            new_cap = cap if n + k <= cap // 2 else max(2 * cap, 2 * (n + k))
            bt, bgyro, bacc = np.empty(new_cap), np.empty((new_cap, 3)), np.empty((new_cap, 3))
            bt[:n], bgyro[:n], bacc[:n] = self._view()
            self._mt.release()
            self._mgyro.release()
            self._macc.release()
            self._bt, self._bgyro, self._bacc, self._b0, self._b1 = bt, bgyro, bacc, 0, n
            self._buffer_views()
        b1 = self._b1
        self._bt[b1 : b1 + k] = t
        self._bgyro[b1 : b1 + k] = u[:, :3]
        self._bacc[b1 : b1 + k] = u[:, 3:]
        self._b1 += k
        self._t_newest = float(self._bt[self._b1 - 1])

    def _trim(self, k: int | None = None) -> None:
        """Drop the samples the stencil at the filter time no longer needs; ``k``: the last sample at
        or before the filter time, when the caller knows it."""
        if k is None:
            t = self._times()
            k = int(t.searchsorted(self._state.t, side="right")) - 1  # (the method: ~1 µs less than np.searchsorted)
        drop = k - (self.buffer_margin - 1)
        if drop > 0:
            self._b0 += drop
            self._counters.trimmed += drop

    def feed_imu(self, t, omega_m, accel_m) -> int:
        """Append one IMU sample or a burst to the buffer.

        Parameters
        ----------
        t : float or array_like, shape (N,)
            Sample time(s) [s, IMU clock].
        omega_m : array_like, shape (3,) or (N, 3)
            Measured angular rate [rad/s].
        accel_m : array_like, shape (3,) or (N, 3)
            Measured specific force [m/s²].

        Returns
        -------
        int
            Samples accepted into the buffer.

        Raises
        ------
        TimestampError
            Non-finite values, or (``out_of_order="error"``) a sample older than the newest one or
            with its stamp but different values; nothing of this call is stored then.
        ValueError
            Wrong shapes.
        """
        tf = t if type(t) is float else float(t) if isinstance(t, _NUMBER) else None
        if tf is not None:  # one sample: written straight into the buffer (the common driver call)
            b1 = self._b1
            if b1 == self._cap and 2 * (b1 - self._b0) <= b1:  # at the end of the arrays: move the rows to the front
                b1 = self._compact_buffer()
            if b1 < self._cap and tf > self._t_newest:  # newer than the newest (any, when empty)
                try:  # two (3,) numeric arrays (anything else raises here and goes the general way)
                    g0, g1, g2 = omega_m.tolist()
                    f0, f1, f2 = accel_m.tolist()
                    # finite (a NaN or ±inf makes the sum non-finite; a finite sum that overflows goes
                    # the general way, which checks element by element)
                    ok = math.isfinite(tf + g0 + g1 + g2 + f0 + f1 + f2)
                except (AttributeError, TypeError, ValueError):
                    ok = False
                if ok:  # (one store per statement: no tuple built and unpacked)
                    j = 3 * b1
                    m = self._mgyro
                    m[j] = g0
                    m[j + 1] = g1
                    m[j + 2] = g2
                    m = self._macc
                    m[j] = f0
                    m[j + 1] = f1
                    m[j + 2] = f2
                    self._mt[b1] = tf
                    self._t_newest = tf
                    self._b1 = b1 + 1
                    self._fed += 1  # received and buffered: added to the counters when read
                    if tf <= self._state.t:
                        self._trim()
                    return 1
        t = np.asarray(t, dtype=float)
        w = np.asarray(omega_m, dtype=float)
        a = np.asarray(accel_m, dtype=float)
        if t.ndim == 0:
            if w.shape != (3,) or a.shape != (3,):
                raise ArgumentError(f"one sample needs omega_m and accel_m of shape (3,), got {w.shape} and {a.shape}")
            t, w, a = t.reshape(1), w.reshape(1, 3), a.reshape(1, 3)
        else:
            t, w, a = imu_arrays(t, w, a)
        n = t.shape[0]
        if n == 0:
            return 0
        check_imu_finite(t, w, a, of=" of this call")
        u = np.concatenate([w, a], axis=1)
        self._counters.received += n

        has_prev = self._b1 > self._b0
        newest = self._bt[self._b1 - 1] if has_prev else -np.inf
        # The newest stamp before each sample, over everything received (dropped samples never raise it).
        ref = np.maximum.accumulate(np.concatenate([[newest], t]))[:-1]
        newer = t > ref
        same = t == ref
        older = t < ref
        dup = np.zeros(n, dtype=bool)
        conflict = np.zeros(n, dtype=bool)
        if same.any():
            # Values of the sample that set ``ref``: the last newer sample before i, else the buffer's newest.
            last = np.maximum.accumulate(np.where(newer, np.arange(n), -1))
            src = np.concatenate([[-1], last[:-1]])
            for i in np.flatnonzero(same):
                if src[i] < 0:
                    prev = np.concatenate([self._bgyro[self._b1 - 1], self._bacc[self._b1 - 1]])
                else:
                    prev = u[src[i]]
                if np.array_equal(prev, u[i]):
                    dup[i] = True
                else:
                    conflict[i] = True
        if self.out_of_order == "error" and (older.any() or conflict.any()):
            i = int(np.flatnonzero(older | conflict)[0])
            if older[i]:
                msg = (
                    f"IMU sample {i} of this call: time stamp {float(t[i])!r} s is older than the newest sample "
                    f"at {float(ref[i])!r} s (dt = {t[i] - ref[i]:.6g} s); samples must arrive in time order "
                    "(or construct the Filter with out_of_order='drop')"
                )
            else:
                msg = (
                    f"IMU sample {i} of this call: time stamp {float(t[i])!r} s equals the newest sample's but "
                    "the values differ; nothing of this call was stored"
                )
            raise TimestampError(msg, index=i)
        n_old, n_conf = int(older.sum()), int(conflict.sum())
        if n_old or n_conf:
            self._counters.out_of_order += n_old
            self._counters.conflicts += n_conf
            log = logger.debug if self._warned_drop else logger.warning
            self._warned_drop = True
            log("dropped %d out-of-order and %d conflicting IMU sample(s) (newest t=%r s)", n_old, n_conf, float(ref.max()))
        self._counters.duplicates += int(dup.sum())
        if newer.any():
            self._append(t[newer], u[newer])
            self._counters.buffered += int(newer.sum())
            self._trim()
        return int(newer.sum())

    # ------------------------------------------------------------------ coverage
    def _plan(self, t_target: float, strict: bool) -> _Plan:
        """Which buffered samples a propagation from the filter time to ``t_target`` uses.

        Bisection over the buffer's memoryview (Python floats: ~2 µs less per camera frame than two
        ``searchsorted`` calls and numpy scalars)."""
        mt, b0, b1 = self._mt, self._b0, self._b1
        n = b1 - b0
        t_f = self._state.t
        lim = self.extrapolation_limit
        if n == 0:
            raise CoverageError(f"the IMU buffer is empty; cannot propagate from {t_f!r} s to {t_target!r} s")
        t_first, t_last = mt[b0], mt[b1 - 1]
        extrapolated = 0.0
        k = bisect_right(mt, t_f, b0, b1) - b0 - 1  # last sample at or before the filter time
        if k < 0:
            before = t_first - t_f
            if before > lim:
                raise CoverageError(
                    f"IMU buffer covers [{t_first!r}, {t_last!r}] s; its oldest sample is {before:.6g} s after "
                    f"the filter time {t_f!r} s (extrapolation limit {lim} s)"
                )
            extrapolated += before
            i0 = 0
        else:
            i0 = max(k - (self._need_before - 1), 0)
        m = bisect_left(mt, t_target, b0, b1) - b0  # first sample >= t_target
        after = n - m
        short = False
        # Full stencil at the end, and (at the start of a stream, where the stencil is shifted
        # forward) at least as many samples as the interpolation uses.
        i1 = max(m + self._need_after, i0 + self._stencil_size)
        if i1 <= n:
            pass
        elif after >= 1:
            if strict and self.lookahead == "require" and lim == 0.0:
                raise CoverageError(
                    f"IMU buffer covers [{t_first!r}, {t_last!r}] s; propagating to {t_target!r} s needs "
                    f"{i1 - m} sample(s) at or after it for the {self.propagator.sample_model} "
                    f"interpolation stencil, {after} buffered: feed more IMU first (can_propagate_to() "
                    "tells when), or construct the Filter with lookahead='allow'"
                )
            short, i1 = True, n
        else:
            beyond = t_target - t_last
            if beyond > lim:
                raise CoverageError(
                    f"IMU buffer covers [{t_first!r}, {t_last!r}] s; cannot propagate to {t_target!r} s, "
                    f"{beyond:.6g} s beyond the newest sample (extrapolation limit {lim} s)"
                )
            short, i1 = True, n
            extrapolated += beyond
        k_end = m if m < n and mt[b0 + m] == t_target else m - 1
        return _Plan(i0, i1, short, extrapolated, k_end)

    def can_propagate_to(self, t: float) -> bool:
        """Whether :meth:`propagate_to` ``(t)`` [s, IMU clock] would succeed with the current buffer."""
        if not t >= self._state.t:
            return False
        if t == self._state.t:
            return True
        try:
            self._plan(float(t), strict=True)
        except CoverageError:
            return False
        return True

    def can_clone_at(self, t_cam: float) -> bool:
        """Whether :meth:`propagate_and_clone` ``(t_cam)`` [s, camera clock] would succeed now."""
        t_imu = float(t_cam) + self.time_offset
        return self.can_propagate_to(t_imu) and t_imu not in self.window

    @property
    def latest_ready_time(self) -> float | None:
        """Newest time [s, IMU clock] :meth:`propagate_to` accepts without extrapolation (``None``:
        nothing beyond the filter time)."""
        t = self._times()
        need = 1 if (self.lookahead == "allow" or self.extrapolation_limit > 0.0) else self._need_after
        if t.shape[0] < need:
            return None
        t_ready = float(t[t.shape[0] - need])
        return t_ready if t_ready >= self._state.t and self.can_propagate_to(t_ready) else None

    def _extrapolation_limit(self, plan: _Plan):
        """Per-call extrapolation limit for the propagator (``None``: its own)."""
        if plan.extrapolated == 0.0:
            return None
        return max(self.propagator.extrapolation_limit, self.extrapolation_limit * (1 + 1e-12))

    # ------------------------------------------------------------------ propagation
    def propagate_to(self, t: float):
        """Propagate the state and covariance to ``t`` [s, IMU clock] over the buffered samples.

        The IMU is interpolated at both ends with the propagator's sample model; the IMU block and
        its cross-covariance with the clones are propagated (the clone block is unchanged) in place:
        the filter's covariance array is updated, not replaced (no copy of the (15 + 6K)² matrix per
        camera interval), so a view :attr:`P` taken before shows the result; the result's ``P`` is
        :attr:`P` read when accessed (a view of the live covariance) — copy it to keep a snapshot.

        Returns
        -------
        PropagationResult or None
            The propagator's result (``None`` when ``t`` equals the filter time).

        Raises
        ------
        TimestampError
            ``t`` before the filter time, or a gap with the propagator's ``gap_policy="error"``.
        CoverageError
            The buffer does not cover ``[filter time, t]`` (see the module docstring).
        """
        res = self._propagate(finite_time(t, "propagation target t"))
        if res is None:
            return None
        live = object.__new__(_FilterPropagationResult)  # P read through the filter (no re-ordering here)
        for d in _RESULT_SLOTS:
            d.__set__(live, d.__get__(res))
        _FILTER_OF.__set__(live, self)
        return live

    def _propagate(self, t: float, lean: bool = False, cycle=None):
        """:meth:`propagate_to` on the covariance array as it is (slots in any order).

        ``lean``: the caller needs no result (:meth:`propagate_and_clone`): the propagator's
        one-call path without a result object when it is active, with the compiled window step
        ``cycle = (call, args)`` in the same call (see ``Propagator._propagate_inplace``). Returns
        ``True`` when that path ran, else ``None``."""
        t_f = self._state.t
        if t < t_f:
            raise TimestampError(f"cannot propagate backwards: target {t!r} s is before the filter time {t_f!r} s")
        if t == t_f:
            return None
        plan = self._plan(t, strict=True)
        i0, i1 = self._b0 + plan.i0, self._b0 + plan.i1
        A = self._cov.array
        lim = self._extrapolation_limit(plan)
        done = res = None
        bt, bgyro, bacc = self._bt[i0:i1], self._bgyro[i0:i1], self._bacc[i0:i1]
        # the one compiled call, no checks; not with FEJ/OC or IMU intrinsics (their own Φ)
        inplace = getattr(self.propagator, "_propagate_inplace", None)
        if self._fej_on or self._intr_name is not None or self._intr_fixed is not None:
            inplace = None
            res = self._propagate_vio(t, i0, i1, lim)
        if inplace is not None:
            if lean:
                done = inplace(self._state, A, bt, bgyro, bacc, t, lim, cycle)
            else:
                res = inplace(self._state, A, bt, bgyro, bacc, t, lim, result=True)
        if done is not None:
            res = True
            self._state, n_gaps = done
        else:
            if res is None:
                res = self.propagator.propagate(self._state, A, bt, bgyro, bacc, t_end=t, extrapolation_limit=lim, out=A,
                                                check_P=False)
            self._state, n_gaps = res.state, res.n_gaps
        c = self._counters
        c.propagations += 1
        c.gaps += n_gaps
        if plan.short:
            c.short_stencil += 1
        if plan.extrapolated > 0.0:
            c.extrapolations += 1
            c.extrapolated_time += plan.extrapolated
            logger.debug("held the IMU over %.6g s to reach t=%r s", plan.extrapolated, t)
        self._trim(plan.k_end)
        return res

    def _intrinsics(self):
        """The IMU intrinsics that correct the samples (the variable's estimate, or the constants
        left by its marginalisation), or ``None``."""
        if self._intr_name is not None:
            return self._vars[self._intr_name].intrinsics
        return self._intr_fixed

    def _propagate_vio(self, t: float, i0: int, i1: int, lim):
        """Propagation with a modified ``Φ`` (FEJ/OC) or IMU intrinsics (:mod:`eskf.vio_propagation`):
        ``Φ`` and ``Qd`` over the call, then only the IMU rows and columns of the array change."""
        from .vio_propagation import apply_imu_transition, propagate_with_intrinsics

        state0 = self._state
        A = self._cov.array
        bt, bgyro, bacc = self._bt[i0:i1], self._bgyro[i0:i1], self._bacc[i0:i1]
        Phi_xi = iota = None
        intr = self._intrinsics()
        if intr is None:
            res = self.propagator.propagate(state0, A[:IMU_DIM, :IMU_DIM].copy(), bt, bgyro, bacc, t_end=t,
                                            extrapolation_limit=lim, check_P=False)
            state1, Phi, Qd = res.state, np.array(res.Phi), res.Qd
            info = (res.n_samples_used, res.n_steps, res.n_duplicates, res.n_gaps, res.max_dt)
        else:
            augmented = self._intr_name is not None
            with single_threaded_blas():
                state1, Phi_a, Q_a, info = propagate_with_intrinsics(
                    self.propagator, state0, intr, bt, bgyro, bacc, t, lim, augmented=augmented)
            Phi, Qd = Phi_a[:IMU_DIM, :IMU_DIM].copy(), Q_a[:IMU_DIM, :IMU_DIM]
            if augmented:
                Phi_xi = Phi_a[:IMU_DIM, IMU_DIM:]
                iota = self._cov.vars[self._intr_name][0]
        if self._fej_on:
            from .consistency import linearized_transition

            Phi = linearized_transition(self.linearization, Phi, self._imu_fej, state1, self._g_lin, t - state0.t)
        with single_threaded_blas():
            apply_imu_transition(A, Phi, Qd, Phi_xi, iota)
        self._imu_fej = state1
        self._last_phi = Phi
        from .health import check_covariance

        health = check_covariance(A[:IMU_DIM, :IMU_DIM], tol=self.propagator.psd_tolerance,
                                  where=f"after propagation to t={t!r} s", exact=False)
        n_used, n_steps, n_dup, n_gaps, max_dt = info
        return _propagation_result(state1, A, Phi, n_used, n_steps, n_dup, n_gaps, max_dt, health, None, Qd)

    def predict_pose(self, t: float) -> NominalState:
        """Covariance-free prediction of the nominal state at ``t`` [s, IMU clock] (high-rate output).

        Uses the buffered samples from the filter time on (a one-sided stencil at ``t`` is
        accepted; extrapolation as configured); nothing of the filter changes, counters included.

        Returns
        -------
        NominalState
            Pose, velocity and (unchanged) biases at ``t``.
        """
        t = finite_time(t, "predict_pose t")
        if t < self._state.t:
            raise CoverageError(
                f"predict_pose covers times at or after the filter time {self._state.t!r} s, got {t!r} s"
            )
        if t == self._state.t:
            return self._state
        plan = self._plan(t, strict=False)
        i0, i1 = self._b0 + plan.i0, self._b0 + plan.i1
        intr = self._intrinsics()
        if intr is not None:  # samples corrected by the IMU intrinsics (numpy loop)
            from .vio_propagation import propagate_with_intrinsics

            return propagate_with_intrinsics(
                self.propagator, self._state, intr, self._bt[i0:i1], self._bgyro[i0:i1], self._bacc[i0:i1], t,
                self._extrapolation_limit(plan), augmented=False)[0]
        return self.propagator.predict_pose(
            self._state, self._bt[i0:i1], self._bgyro[i0:i1], self._bacc[i0:i1], t,
            extrapolation_limit=self._extrapolation_limit(plan),
        )

    # ------------------------------------------------------------------ cloning and window
    def propagate_and_clone(self, t_cam: float) -> ClonePose:
        """Propagate to the camera time and append a clone of the IMU pose.

        Parameters
        ----------
        t_cam : float
            Frame time [s, camera clock]; the clone is taken at ``t_imu = t_cam + time_offset``.

        Returns
        -------
        ClonePose
            The new clone (now ``clones[-1]``, block ``"clone-1"``). When the window exceeds
            ``max_clones``, clones are marginalised by ``window_policy`` afterwards.
        """
        t_cam = finite_time(t_cam, "propagate_and_clone t_cam")
        t_imu = t_cam + self.time_offset
        times = self._clone_t
        if t_imu in times:
            raise ArgumentError(f"the window already holds a clone at t_imu = {t_imu!r} s")
        policy = self.window_policy
        full = self.max_clones is not None and len(times) >= self.max_clones
        if full and policy == "error":
            raise ArgumentError(
                f"the window is full ({self.max_clones} clones): marginalize() one before cloning "
                "(window_policy='error')"
            )
        K = len(times)
        if K == self._cq.shape[0]:
            self._cq = np.concatenate([self._cq, np.zeros_like(self._cq)])
            self._cp = np.concatenate([self._cp, np.zeros_like(self._cp)])
            if self._fej_on:
                self._cq_fej = np.concatenate([self._cq_fej, np.zeros_like(self._cq_fej)])
                self._cp_fej = np.concatenate([self._cp_fej, np.zeros_like(self._cp_fej)])
        ff = self._compiled()
        over = policy != "manual" and self.max_clones is not None and K + 1 > self.max_clones
        drop = over and policy == "oldest" and K == self.max_clones
        if ff is not None and (drop or not over):
            # the camera frame in one compiled call: propagation, the clone and (a full window) the
            # oldest marginalised, the same entries, slots and table as propagate, add_clone and
            # marginalize(0)
            cov = self._cov
            k_old = 0 if drop else None
            s_new, s_old = cov.window_slots(True, k_old)
            kd = 0 if drop else -1
            if not (t_imu > self._state.t and self._frame_compiled(ff, t_imu, s_new, s_old, kd, K)):
                wargs = (s_new, s_old, _POSE_ROWS, self._cq, self._cp, kd, K)
                if self._propagate(t_imu, lean=True, cycle=(ff.cycle_call, wargs)) is not True:
                    ff.window_call(cov.array, *wargs, self._state.q, self._state.p)  # no compiled propagation ran
            cov.commit_window(True, k_old)
            state = self._state
            if drop:
                times.pop(0)
                self._clone_cam_t.pop(0)
                self._counters.marginalized += 1
            times.append(t_imu)
            self._clone_cam_t.append(t_cam)
            self._clones_cache = None
            self._counters.clones_added += 1
            return _clone_pose(t_imu, state.q, state.p)
        self._propagate(t_imu)
        state = self._state
        if self._td_name is None:
            self._cov.add_clone()
        else:
            self._cov.add_clone_correlated(self._td_name, self._time_offset_jacobian(state))
        self._cq[K] = state.q
        self._cp[K] = state.p
        if self._fej_on:
            self._cq_fej[K] = state.q
            self._cp_fej[K] = state.p
        times.append(t_imu)
        self._clone_cam_t.append(t_cam)
        self._clones_cache = None
        self._counters.clones_added += 1
        clone = _clone_pose(t_imu, state.q, state.p)  # the state's arrays are read-only
        if policy != "manual":
            while self.max_clones is not None and len(times) > self.max_clones:
                self.marginalize(0 if policy == "oldest" else int(policy(self)))
        return clone

    def _frame_compiled(self, ff, t_imu: float, s_new: int, s_old: int, k_old: int, K: int) -> bool:
        """The camera frame of :meth:`propagate_and_clone` as one compiled call with the sample plan
        inside (:func:`eskf._kernels.filter.frame_call`): the same entries, state, trim and counters as
        :meth:`_propagate` with the ``cycle`` step. ``False`` when it did not run (a propagator
        without the one-call path, a plan or preparation beyond its common case): nothing changed,
        the caller takes the general path (which handles the case or raises its error)."""
        fr = self._frame
        prop = self.propagator
        if fr is None or fr[0] is not prop:
            fr = self._frame = self._frame_setup(ff, prop)
        if fr is False:
            return False
        state = self._state
        xs = self._xs
        if xs[0] is not state:  # the state came from elsewhere (update, construction): pack it once
            x0 = np.concatenate((state.q, state.bg, state.v, state.ba, state.p))
            x0.setflags(write=False)
        else:
            x0 = xs[1]
        x1 = np.empty(16)
        k_end, n_gaps, chol_ok = ff.frame_call(
            self._cov.array, self._bt, self._bgyro, self._bacc, x0, fr[1], fr[2], self._b0, self._b1, state.t, t_imu,
            prop.extrapolation_limit, s_new, s_old, k_old, K, self._cq, self._cp, fr[3], x1)
        if k_end < 0:  # FRAME_FALLBACK: nothing written
            return False
        if n_gaps:
            prop._report_gaps(fr[3][10:12], n_gaps, 0)
        if not chol_ok:  # the IMU block's Cholesky failed: the eigenvalue check logs it (as the propagator)
            from .health import check_covariance

            check_covariance(self._cov.array[:IMU_DIM, :IMU_DIM], tol=prop.psd_tolerance,
                             where=f"after propagation to t={t_imu!r} s", exact=True)
        x1.setflags(write=False)
        self._state = new = NominalState._packed(x1, t_imu)
        self._xs = (new, x1)
        c = self._counters
        c.propagations += 1
        c.gaps += n_gaps
        drop = k_end - (self.buffer_margin - 1)  # as _trim(plan.k_end)
        if drop > 0:
            self._b0 += drop
            c.trimmed += drop
        return True

    def _frame_setup(self, ff, prop):
        """``(propagator, fpar, ipar, out)`` of :func:`eskf._kernels.filter.frame_call` (``ipar``: the
        propagator's, the stencil and the clone's IMU rows), or ``False`` (the propagator has no
        one-call path: :meth:`_propagate` decides)."""
        if getattr(prop, "_propagate_inplace", None) is None or prop._fast_params() is False or not prop._call:
            return False
        ipar = np.concatenate((prop._ipar, [self._need_before, self._need_after, self._stencil_size], _POSE_ROWS))
        return (prop, prop._fpar, ipar.astype(np.int64), np.empty(prop._call_mod.N_OUT))

    def _time_offset_jacobian(self, state: NominalState) -> np.ndarray:
        """``[ω̂_I; v̂_G]`` (6,): the new clone's Jacobian with respect to ``t̃_d``
        (:func:`eskf.calibration.time_offset_clone_jacobian`), at the propagated state at the clone
        time — the clone's first estimate, so the same under FEJ. ``ω̂`` from the buffered samples
        interpolated at that time with the propagator's sample model (corrected by the IMU
        intrinsics when they are in the state)."""
        from .calibration import clone_rates
        from .propagator import interpolate_samples

        t, w, a = self._view()
        u = np.concatenate([w, a], axis=1)
        model = self.propagator.sample_model
        if model == "hold":
            k = max(int(t.searchsorted(state.t, side="right")) - 1, 0)
            u_t = u[k]
        else:
            u_t = interpolate_samples(t, u, np.array([state.t]), model)[0]
        w_I, v_G = clone_rates(self.propagator.frame, state, u_t[:3], u_t[3:], self._intrinsics())
        return np.concatenate([w_I, v_G])

    def trim_window(self) -> tuple[ClonePose, ...]:
        """Marginalise the oldest clones until the window holds at most ``max_clones`` (what
        ``window_policy="manual"`` leaves to the caller, after the update that used them).

        Returns
        -------
        tuple of ClonePose
            The removed clones, oldest first.
        """
        removed = []
        while self.max_clones is not None and len(self._clone_t) > self.max_clones:
            removed.append(self.marginalize(0))
        return tuple(removed)

    def clone_index(self, t: float) -> int:
        """Index of the clone taken at ``t`` [s, IMU clock] (exact match)."""
        for k, tk in enumerate(self._clone_t):
            if tk == t:
                return k
        raise BlockKeyError(f"no clone at t = {t!r} s; window: {self.window}")

    def marginalize(self, clone: int | ClonePose = 0) -> ClonePose:
        """Remove one clone from the window and its rows/columns from ``P``.

        Parameters
        ----------
        clone : int or ClonePose
            Index (negative counts from the newest) or the clone itself (matched by time).

        Returns
        -------
        ClonePose
            The removed clone.
        """
        K = len(self._clone_t)
        if isinstance(clone, ClonePose):
            k = self.clone_index(clone.t)
        else:
            k = int(clone)
            if not -K <= k < K:
                raise CloneIndexError(f"clone index {k} out of range for a window of {K} clones")
            k %= K
        removed = self.clones[k] if self._clones_cache is not None else _clone_pose(
            self._clone_t[k], self._cq[k].copy(), self._cp[k].copy())
        if removed.q.flags.writeable:
            removed.q.setflags(write=False)
            removed.p.setflags(write=False)
        ff = self._compiled()
        if ff is not None:
            self._cov.window_step(False, k, ff.window_call, self._cq, self._cp, k, K, _NO_POSE[0], _NO_POSE[1])
        else:
            self._cov.remove(k)
            self._cq[k:K - 1] = self._cq[k + 1:K]
            self._cp[k:K - 1] = self._cp[k + 1:K]
            if self._fej_on:
                self._cq_fej[k:K - 1] = self._cq_fej[k + 1:K]
                self._cp_fej[k:K - 1] = self._cp_fej[k + 1:K]
        self._clone_t.pop(k)
        self._clone_cam_t.pop(k)
        self._clones_cache = None
        self._counters.marginalized += 1
        return removed

    # ------------------------------------------------------------------ update
    def update(self, hook, chi2_probability=_DEFAULT):
        """Run measurement hooks against the current state and clones, in place.

        Parameters
        ----------
        hook : UpdateHook or Measurement, or a list/tuple of them
            ``hook.measurement(state, clones)`` returns a :class:`~eskf.update.Measurement` whose
            ``H`` blocks name IMU blocks, ``"clone{k}"`` with ``k`` the index in :attr:`clones`
            (negative from the newest), or variables and their sub-blocks (``"td"``,
            ``"cam0.theta"``; a hook reads their values with :meth:`variable`), or ``None``. The
            correction is injected into the IMU state, every clone and every variable. A list (e.g. one entry per feature track): every entry is
            linearised at the current estimate and gated on its own against χ²; the accepted ones
            are applied in one stacked update.
        chi2_probability : float or None, optional
            χ² gate for this call (default: the filter's).

        Returns
        -------
        UpdateResult, or StackedUpdateResult for a list
            ``residual`` (innovation), ``S``, ``nis``, ``dof``, ``accepted`` / ``gated``; its
            ``state`` and ``clones`` are now the filter's, its ``P`` is :attr:`P` read when
            accessed (the live view).

        Notes
        -----
        ``P⁺ = P − W Wᵀ`` from the columns ``H`` touches, injection into the IMU state and all
        clones at once, Γ reset (:mod:`eskf.update`); with ``covariance_form="cholesky"`` all of
        it in one compiled call (:func:`eskf._kernels.filter.update_call`, no BLAS), the numpy path
        for ``"joseph"`` or a propagator with ``backend="reference"``. A non-finite residual or
        ``H`` raises :class:`~eskf.errors.MeasurementError`, an ``R`` or ``S`` that is not
        symmetric positive definite :class:`~eskf.errors.CovarianceError`, a non-finite
        correction :class:`~eskf.errors.NonFiniteError` (all ``ValueError``); the filter is then
        unchanged.
        """
        p = self.chi2_probability if chi2_probability is _DEFAULT else chi2_probability
        many = isinstance(hook, (list, tuple))
        if self._compiled_update() is not None:  # no BLAS in it: no thread limit to take (~20-200 µs)
            return self._update_many(hook, p) if many else self._update_one(hook, p)
        _blas()  # scipy's BLAS loaded before the limit is taken
        with single_threaded_blas():  # small products: threads cost far more than they bring (eskf._threads)
            return self._update_many(hook, p) if many else self._update_one(hook, p)

    def _update_one(self, hook, p) -> UpdateResult:
        c = self._counters
        c.updates += 1
        meas = hook if isinstance(hook, Measurement) else hook.measurement(self._state, self.clones)
        if meas is None:
            c.skipped += 1
            return self._result(self._state, self.clones, False, False, float("nan"), 0)
        r, R = meas.residual, meas.R
        m = r.size
        cols, Hc = self._touched(meas.H, m, meas.name)
        ff = self._compiled_update()
        if ff is not None:
            thresh = math.inf if p is None else chi2_threshold(p, m)
            status, nis, S, dx = self._update_compiled(ff, cols, Hc, R, r, thresh, meas.name)
            if status == ff.GATED:
                c.gated += 1
                return self._result(self._state, self.clones, False, True, nis, m, None, r, S, meas.name)
            c.accepted += 1
            return self._result(self._state, self.clones, True, False, nis, m, dx, r, S, meas.name)
        A = self._cov.array
        PHt, S, L = innovation(A, cols, Hc, R, r, meas.name)
        nis, z = nis_of(L, r)
        if p is not None and nis > chi2_threshold(p, m):
            c.gated += 1
            return self._result(self._state, self.clones, False, True, nis, m, None, r, S, meas.name)
        dx = self._apply(A, PHt, L, z, cols, Hc, R)
        self._inject(dx)
        c.accepted += 1
        dx = dx[self._cov.index()]  # window order
        return self._result(self._state, self.clones, True, False, nis, m, dx, r, S, meas.name)

    def _result(self, state, clones, *rest) -> UpdateResult:
        res = _FilterUpdateResult(state, None, clones, *rest)
        object.__setattr__(res, "_filter", self)
        return res

    def _touched(self, H, m: int, name: str = ""):
        """Touched columns of the covariance array and ``H`` on them (block names through the table)."""
        if isinstance(H, Mapping):
            return touched_columns(H, m, self._cov.dim, self._columns, name)
        cols, Hc = touched_columns(H, m, self._cov.dim, name=name)
        return self._cov.index()[cols], Hc

    def innovation(self, measurement) -> tuple[np.ndarray, float]:
        """``(S, nis)`` of a measurement against the current covariance (nothing changes): what a
        per-feature Mahalanobis gate needs (``nis > eskf.update.chi2_threshold(0.99, m)``)."""
        r = measurement.residual
        cols, Hc = self._touched(measurement.H, r.size, measurement.name)
        _, S, L = innovation(self._cov.array, cols, Hc, measurement.R, r, measurement.name)
        return S, nis_of(L, r)[0]

    def _update_many(self, hooks, p) -> StackedUpdateResult:
        c = self._counters
        state, clones = self._state, self.clones
        A = self._cov.array
        ff = self._compiled_update()
        items, keep = [], []
        for hook in hooks:
            c.updates += 1
            meas = hook if isinstance(hook, Measurement) else hook.measurement(state, clones)
            if meas is None:
                c.skipped += 1
                items.append(None)
                continue
            m = meas.residual.size
            cols, Hc = self._touched(meas.H, m, meas.name)
            if ff is not None:  # S and the NIS only (nothing changes)
                PHt = None
                _, nis, S, _ = self._update_compiled(ff, cols, Hc, meas.R, meas.residual, -math.inf, meas.name)
            else:
                PHt, S, L = innovation(A, cols, Hc, meas.R, meas.residual, meas.name)
                nis = nis_of(L, meas.residual)[0]
            gated = p is not None and nis > chi2_threshold(p, m)
            items.append((meas, nis, S, gated))
            if gated:
                c.gated += 1
            else:
                c.accepted += 1
                keep.append((meas, cols, Hc, PHt))
        dx_l, nis_all, dof = None, float("nan"), 0
        if keep:
            ucols = np.unique(np.concatenate([k[1] for k in keep]))
            dof = sum(k[0].residual.size for k in keep)
            Hs = np.zeros((dof, ucols.shape[0]))
            Rs = np.zeros((dof, dof))
            row = 0
            for meas, cols, Hc, _ in keep:
                m = meas.residual.size
                Hs[row:row + m, ucols.searchsorted(cols)] = Hc
                Rs[row:row + m, row:row + m] = meas.R
                row += m
            r = np.concatenate([k[0].residual for k in keep])
            not_pd = f"the stack of {len(keep)} accepted measurements: S = H P H^T + R is not positive definite"
            if ff is not None:
                try:
                    _, nis_all, _, dx_l = self._update_compiled(ff, ucols, Hs, Rs, r, math.inf, "stack")
                except CovarianceError:
                    raise CovarianceError(not_pd) from None
            else:
                PHt = np.concatenate([k[3] for k in keep], axis=1) if len(keep) > 1 else keep[0][3]
                S = Hs @ PHt[ucols] + Rs
                try:
                    L = np.linalg.cholesky(0.5 * (S + S.T))
                except np.linalg.LinAlgError:
                    raise CovarianceError(not_pd) from None
                nis_all, z = nis_of(L, r)
                dx = self._apply(A, PHt, L, z, ucols, Hs, Rs)
                self._inject(dx)
                dx_l = dx[self._cov.index()]
        state, clones = self._state, self.clones
        results = tuple(
            self._result(state, clones, False, False, float("nan"), 0) if it is None
            else self._result(state, clones, not it[3], it[3], it[1], it[0].residual.size, None, it[0].residual,
                              it[2], it[0].name)
            for it in items
        )
        res = _FilterStackedResult(results, state, None, clones, len(keep), nis_all, dof, dx_l)
        object.__setattr__(res, "_filter", self)
        return res

    def _compiled(self):
        """:mod:`eskf._kernels.filter`, or ``None`` (the propagator's ``backend="reference"``, numba
        missing, or a VIO state beyond IMU + clones: variables, FEJ/OC, IMU intrinsics kept as
        constants): then the numpy code runs."""
        if self._vars or self._fej_on or self._intr_fixed is not None:
            return None
        ff = self._fast_update
        if ff is _DEFAULT:
            ff = None
            if getattr(self.propagator, "backend", "auto") != "reference":
                try:
                    from ._kernels import filter as ff
                except ImportError:  # numba missing or broken: the numpy update
                    ff = None
            self._fast_update = ff
        return ff

    def _compiled_update(self):
        """:mod:`eskf._kernels.filter` for the ``"cholesky"`` form, or ``None``: the numpy update
        (``covariance_form="joseph"``, see also :meth:`_compiled`)."""
        return self._compiled() if self.covariance_form == "cholesky" else None

    def _layout(self):
        """``(rows, rot, add)`` of the compiled update for the current block table (cached per layout):
        the physical row of every logical row, the rotation segments (the IMU's and every clone's
        attitude, in the order of the quaternion buffer) and the additive segments ``[first column,
        length, offset in the value buffer]`` (IMU ``bg, v, ba, p``; every clone's position)."""
        cache = self._layout_cache
        cov = self._cov
        if cache is None or cache[0] != cov.version:
            K = len(cov.starts)
            first = IMU_DIM + CLONE_DIM * np.arange(K, dtype=np.int64)
            rot = np.concatenate([np.zeros(1, dtype=np.int64), first])
            add = np.empty((K + 1, 3), dtype=np.int64)
            add[0] = (3, IMU_DIM - 3, 0)  # bg, v, ba, p: error columns 3..15 = value offsets 0..12
            add[1:, 0] = first + 3
            add[1:, 1] = 3
            add[1:, 2] = IMU_DIM - 3 + 3 * np.arange(K)
            cache = self._layout_cache = (cov.version, cov.index().astype(np.int64), rot, add)
        return cache[1], cache[2], cache[3]

    def _update_compiled(self, ff, cols, Hc, R, r, thresh, name):
        """One update by :func:`eskf._kernels.filter.update_call` (in place); ``(status, nis, S, dx)``
        with ``dx`` in window order. Errors as the numpy path (the filter is then unchanged)."""
        rows, rot, add = self._layout()
        K = len(self._clone_t)
        s = self._state
        if thresh == -math.inf:  # the innovation only: nothing to inject into
            qbuf, vbuf = np.empty((0, 4)), np.empty(0)
        else:
            qbuf = np.empty((K + 1, 4))
            qbuf[0] = s.q
            qbuf[1:] = self._cq[:K]
            vbuf = np.concatenate((s.bg, s.v, s.ba, s.p, self._cp[:K].reshape(-1)))
        m = r.shape[0]
        S = np.empty((m, m))
        dx = np.empty(rows.shape[0])
        info = np.empty(ff.N_INFO)
        ff.update_call(self._cov.array, rows, _work(cols, np.int64), _work(Hc), _work(R), _work(r), thresh,
                       rot, add, qbuf, vbuf, S, dx, info)
        status = int(info[0])
        if status == ff.BAD_INPUT:
            _check_measurement(r, Hc, R, name, cols)  # raises with the message
            raise AssertionError("the compiled update's input check disagrees with eskf.update")
        if status == ff.NOT_PD:
            raise _s_not_pd(name, S)
        if status == ff.NONFINITE:
            raise NonFiniteError(f"{_label(name)}: the correction is not finite (P or R holds inf/NaN)")
        if status == ff.OK:
            v = vbuf
            x = np.empty(16)  # the new state packed: the next camera frame's frame_call takes it as it is
            x[0:4] = qbuf[0]  # (unit, q4 >= 0: the kernel's boxplus)
            x[4:16] = v[0:12]
            x.setflags(write=False)
            self._state = NominalState._packed(x, s.t)
            self._xs = (self._state, x)
            if K:
                self._cq[:K] = qbuf[1:]
                self._cp[:K] = v[12:].reshape(K, 3)
                self._clones_cache = None
        return status, float(info[1]), S, dx

    def _apply(self, A, PHt, L, z, cols, Hc, R) -> np.ndarray:
        if self.covariance_form == "joseph":
            return apply_joseph(A, PHt, L, z, cols, Hc, R)
        return apply_update(A, PHt, L, z)

    def _inject(self, dx: np.ndarray) -> None:
        """Apply a correction (physical layout) to the IMU state and every clone, then reset ``P``."""
        st = self._cov.starts
        K = len(st)
        s = self._state
        att = np.array([0, *st], dtype=np.intp)
        # IMU and clone attitudes in one batch: q ← exp_q(δθ) ⊗ q̂, unit, canonical sign (as boxplus)
        q_all = np.empty((K + 1, 4))
        q_all[0] = s.q
        q_all[1:] = self._cq[:K]
        q_all = exp_times(dx[att[:, None] + np.arange(3)], q_all)
        e = dx[:IMU_DIM]
        self._state = NominalState._trusted(q_all[0], s.bg + e[BG], s.v + e[V], s.ba + e[BA], s.p + e[P_],
                                            s.t)
        if K:
            self._cq[:K] = q_all[1:]
            self._cp[:K] += dx[att[1:, None] + np.arange(3, 6)]
            self._clones_cache = None
        if self._vars:
            att = np.concatenate([att, self._inject_variables(dx)])
        reset_attitudes(self._cov.array, dx, att)

    def _inject_variables(self, dx: np.ndarray) -> np.ndarray:
        """``var ⊞ dx[block]`` for every variable (first estimates kept); returns the physical
        starts of their rotation errors (for the Γ reset)."""
        rot = []
        new = {}
        for name, (s, d, _) in self._cov.vars.items():
            var = self._vars[name]
            new[name] = var.boxplus(dx[s:s + d])
            rot.extend(s + o for o in var.rotation_offsets)
        self._vars.update(new)
        return np.array(rot, dtype=np.intp)

    # ------------------------------------------------------------------ misc
    @property
    def dim(self) -> int:
        """Dimension of the error state, ``15 + V + 6K`` (``V``: the variables' sizes)."""
        return self._cov.dim

    def clone_block(self, k: int) -> slice:
        """Slice of clone ``k`` (negative counts from the newest) in :attr:`P`."""
        K = len(self._clone_t)
        if not -K <= k < K:
            raise CloneIndexError(f"clone index {k} out of range for a window of {K} clones")
        start = IMU_DIM + self._cov.var_dim + CLONE_DIM * (k % K)
        return slice(start, start + CLONE_DIM)
