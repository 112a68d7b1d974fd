r"""The propagator: nominal state and (augmented) covariance over a batch of IMU samples.

One call :meth:`Propagator.propagate` takes a filter state (nominal + P) at time ``state.t`` and
IMU samples ``t (N,)``, ``omega_m (N, 3)``, ``accel_m (N, 3)`` and propagates to ``t_end``:

1. time stamps are checked: a sample earlier than its predecessor raises
   :class:`~eskf.errors.TimestampError` naming the sample; a sample with the *same* stamp as its
   predecessor is skipped and counted (``n_duplicates``); intervals longer than ``gap_threshold``
   are logged as warnings (or raise with ``gap_policy="error"``);
2. the IMU is interpolated at ``state.t`` and ``t_end`` (both ends of the interval) with the
   propagator's ``sample_model`` (cubic through the neighbouring samples by default, or linear),
   and the nodes are ``[state.t, samples strictly inside, t_end]``;
3. per interval the nominal state is integrated (:mod:`eskf.integrators`), F and G are averaged over
   the interval ends (second-order Magnus: ``F̄ = (F(x_k, u_k) + F(x_{k+1}, u_{k+1}))/2``) and
   discretised (:func:`eskf.discretize.discretize`), and the IMU block
   ``P_II ← Φ P_II Φᵀ + Qd`` is updated and symmetrised;
4. with K clones in P (dimension 15 + 6K), Φ is accumulated over the whole call and applied once to
   the IMU–clone cross-covariance, ``P_IC ← Φ_acc P_IC``; the clone–clone block is never touched.

``Φ_acc`` and ``Qd_acc = P_II(t_end) − Φ_acc P_II(t0) Φ_accᵀ`` are returned for users who keep their
own covariance bookkeeping.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple

import numpy as np

from ._checks import (
    check_imu_finite,
    check_imu_increasing,
    check_input_covariance,
    finite_time,
    imu_arrays,
)
from ._threads import single_threaded_blas
from .discretize import QD_METHODS, discretize, phi_order
from .errors import ArgumentError, CoverageError
from .health import CovarianceHealth, check_covariance
from .integrators import INTEGRATORS, integrate_step
from .noise import ImuNoise
from .state import IMU_DIM, NominalState, n_clones
from .timestamps import ARRAY_DEFAULTS
from .timestamps import GAP_POLICIES as _TIMESTAMP_GAP_POLICIES

__all__ = [
    "Propagator",
    "PropagationResult",
    "PropagationHistory",
    "PreparedSamples",
    "prepare_samples",
    "interpolate_samples",
    "Stencil",
    "sample_stencil",
]

logger = logging.getLogger("eskf")

_EMPTY1 = np.empty(0)
_HEALTH_PD = CovarianceHealth(True, float("nan"), 0.0, ())
_EMPTY2 = np.empty((0, 0))
_EMPTY3 = np.empty((0, 0, 0))

SAMPLE_MODELS = ("cubic", "linear", "hold")


class Stencil(NamedTuple):
    """The samples a sample model reads around one propagation call (see :func:`sample_stencil`).

    Attributes
    ----------
    before : int
        Samples at or before the call's start time the first interval reads.
    after : int
        Samples at or after the call's end time it needs (one at least: the end must be covered).
    size : int
        Samples the interpolation of one interval reads in all (where the stencil is shifted
        inward, at the start of a stream, a call needs at least this many).
    """

    before: int
    after: int
    size: int


_STENCILS = {
    # the Lagrange cubic of [t_j, t_{j+1}] reads samples j-1 … j+2
    "cubic": Stencil(before=2, after=2, size=4),
    # the line of [t_j, t_{j+1}] reads j and j+1
    "linear": Stencil(before=1, after=1, size=2),
    # the hold of [t_j, t_{j+1}) reads j only; the sample at or after the end is needed for
    # coverage (without it the end is an extrapolation), not by the interpolation
    "hold": Stencil(before=1, after=1, size=1),
}


def sample_stencil(sample_model: str) -> Stencil:
    """The interpolation stencil of ``sample_model``: the one place this rule is written.

    A caller that cuts a stream into calls (:class:`eskf.filter.Filter`,
    :func:`eskf.io.pipeline.propagate_stream`, :mod:`eskf.montecarlo`) passes ``before`` samples at
    or before each call's start and ``after`` samples at or after its end; each call then equals the
    same span of one whole-stream call (to round-off).

    Raises
    ------
    ValueError
        (:class:`~eskf.errors.ArgumentError`) an unknown sample model.
    """
    try:
        return _STENCILS[sample_model]
    except (KeyError, TypeError):
        raise ArgumentError(f"unknown sample_model {sample_model!r}; expected one of {SAMPLE_MODELS}") from None
BACKENDS = ("auto", "numba", "reference")
GAP_POLICIES = _TIMESTAMP_GAP_POLICIES  # the owner: eskf.timestamps


class KernelParams(NamedTuple):
    """A propagator's static arguments of the compiled kernels (:mod:`eskf._kernels.propagation`), by name.

    Resolved once per propagator (:meth:`Propagator._fast_params`); read by the single-run
    dispatcher, the one-call path and :func:`eskf.batch.propagate_batch`.
    """

    module: object  #: the kernel module, :mod:`eskf._kernels.propagation`
    qc: np.ndarray  #: diag(Qc), (12,) [continuous-time noise densities squared]
    omega_G: np.ndarray  #: frame rotation rate (3,) [rad/s] (zero for a non-rotating frame)
    rotating: bool  #: the frame rotates (ECEF)
    gravity_mode: int  #: 0 constant, else the model id of :func:`eskf._kernels.propagation.frame_params`
    gravity_vector: np.ndarray  #: constant gravity (3,) [m/s²]
    gravity_params: np.ndarray  #: gravity model parameters (3,)
    integrator_id: int  #: :data:`eskf._kernels.propagation.INTEGRATOR_IDS` of the nominal integrator
    hold: bool  #: the sample model is the zero-order hold
    phi_order: int  #: 0 for ``phi="expm"``, N for ``"taylorN"``

    @property
    def closed_form_local(self) -> bool:
        """The closed-form local kernel applies: non-rotating, constant gravity, ``expm``, and
        isotropic gyro and accelerometer noise (otherwise the generic series kernel runs)."""
        qc = self.qc
        return bool(not self.rotating and self.gravity_mode == 0 and self.phi_order == 0
                    and qc[0] == qc[1] == qc[2] and qc[3] == qc[4] == qc[5])


@dataclass(frozen=True, slots=True)
class PropagationHistory:
    """Per-node states and covariance of one propagation (nodes include both ends).

    Attributes
    ----------
    t : ndarray (M,)
        Node times [s].
    q : ndarray (M, 4)
        JPL ``q_IG``.
    bg, v, ba, p : ndarray (M, 3)
    P_diag : ndarray (M, 15)
        Diagonal of the IMU covariance block.
    P : ndarray (M, 15, 15) or None
        Full IMU covariance block (only with ``return_history="full"``).
    P_pp : ndarray (M, 3, 3) or None
        Position block ``P[12:15, 12:15]`` [m²] (with ``return_history="full"`` or ``"pp"``: what a
        3σ ellipsoid needs, without the cost of storing 15×15 per node).
    """

    t: np.ndarray
    q: np.ndarray
    bg: np.ndarray
    v: np.ndarray
    ba: np.ndarray
    p: np.ndarray
    P_diag: np.ndarray
    P: np.ndarray | None = None
    P_pp: np.ndarray | None = None

    def state(self, i: int) -> NominalState:
        """The nominal state at node ``i``."""
        return NominalState(q=self.q[i], bg=self.bg[i], v=self.v[i], ba=self.ba[i], p=self.p[i], t=self.t[i])


@dataclass(frozen=True, slots=True)
class PropagationResult:
    """What :meth:`Propagator.propagate` returns.

    Attributes
    ----------
    state : NominalState
        Nominal state at ``t_end``.
    P : ndarray (n, n)
        Covariance at ``t_end`` (same dimension as the input, 15 + 6K).
    Phi : ndarray (15, 15)
        IMU error transition over the whole call, ``Φ(t_end, t0)``.
    Qd : ndarray (15, 15)
        Accumulated discrete noise over the call, ``P_II(t_end) − Φ P_II(t0) Φᵀ`` (symmetrised). A
        property: the compiled path forms it on first access (from copies of the IMU block before
        and after the call taken at call time, so later changes to ``P`` do not affect it).
    n_samples_used : int
        IMU samples strictly inside ``(t0, t_end)`` plus the two interpolated end nodes' sources.
    n_steps : int
        Integration intervals.
    n_duplicates : int
        Samples skipped because their time stamp equals the previous one.
    n_gaps : int
        Intervals longer than ``gap_threshold``.
    max_dt : float
        Longest interval [s].
    health : CovarianceHealth
        Symmetry/PSD check of the final IMU block.
    history : PropagationHistory or None
    """

    state: NominalState
    P: np.ndarray
    Phi: np.ndarray
    n_samples_used: int
    n_steps: int
    n_duplicates: int
    n_gaps: int
    max_dt: float
    health: CovarianceHealth | None
    history: PropagationHistory | None = None
    # Qd (15, 15), or the compiled call's output buffer (1-D, eskf._kernels.call.N_OUT) that holds
    # P_II(t0) and P_II(t_end), to form Qd from on first access (see Qd)
    _qd: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def Qd(self) -> np.ndarray:
        """Accumulated discrete noise ``P_II(t_end) − Φ P_II(t0) Φᵀ`` (15, 15), symmetrised."""
        qd = self._qd
        if qd is not None and qd.ndim == 1:
            from ._kernels.call import O_P0, O_P1

            P0 = qd[O_P0:O_P1].reshape(IMU_DIM, IMU_DIM)
            P1 = qd[O_P1:O_P1 + IMU_DIM * IMU_DIM].reshape(IMU_DIM, IMU_DIM)
            S = P1 - self.Phi @ P0 @ self.Phi.T
            qd = 0.5 * (S + S.T)
            _RESULT_QD(self, qd)  # cached (the value is a pure function of the fields)
        return qd


_RESULT_SET = tuple(PropagationResult.__dict__[f.name].__set__ for f in fields(PropagationResult))
_RESULT_QD = _RESULT_SET[-1]


def _result(state, P, Phi, n_used, n_steps, n_dup, n_gaps, max_dt, health, history, qd) -> PropagationResult:
    """``PropagationResult`` from all its fields, in order, without the frozen dataclass's per-field
    ``object.__setattr__`` (~3 µs of a ~25 µs VIO call). ``qd``: ``Qd`` or the compiled call's output
    buffer (see ``PropagationResult._qd``).
    """
    r = object.__new__(PropagationResult)
    s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10 = _RESULT_SET
    s0(r, state)
    s1(r, P)
    s2(r, Phi)
    s3(r, n_used)
    s4(r, n_steps)
    s5(r, n_dup)
    s6(r, n_gaps)
    s7(r, max_dt)
    s8(r, health)
    s9(r, history)
    s10(r, qd)
    return r


@dataclass(frozen=True, slots=True)
class PreparedSamples:
    """Validated IMU samples: strictly increasing time, duplicates removed."""

    t: np.ndarray
    omega_m: np.ndarray
    accel_m: np.ndarray
    n_duplicates: int
    index: np.ndarray  # index of each kept sample in the caller's arrays


def interpolate_samples(t, u, tq, model: str = "cubic") -> np.ndarray:
    """Interpolate point samples ``u`` (N, m) at times ``t`` (N,) to query times ``tq`` (Q,).

    ``"linear"``: between the two neighbouring samples. ``"cubic"``: the Lagrange cubic through the
    four samples ``j-1 … j+2`` around the query's interval ``[t_j, t_{j+1}]`` (shifted inward at
    the ends of the batch; linear when fewer than four samples exist). Queries outside
    ``[t[0], t[-1]]`` take the end sample (hold).
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    tq = np.asarray(tq, dtype=float)
    n = t.shape[0]
    if n == 1:
        return np.repeat(u, tq.shape[0], axis=0)
    tqc = np.clip(tq, t[0], t[-1])
    if model == "linear" or n < 4:
        j = np.clip(np.searchsorted(t, tqc, side="right") - 1, 0, n - 2)
        w = ((tqc - t[j]) / (t[j + 1] - t[j]))[:, None]
        return (1.0 - w) * u[j] + w * u[j + 1]
    if model != "cubic":
        raise ArgumentError(f"unknown sample model {model!r}")
    j = np.clip(np.searchsorted(t, tqc, side="right") - 1, 0, n - 2)
    s = np.clip(j - 1, 0, n - 4)
    out = np.zeros((tq.shape[0], u.shape[1]))
    nodes = [s + i for i in range(4)]
    for i in range(4):
        num = np.ones_like(tqc)
        den = np.ones_like(tqc)
        for m in range(4):
            if m != i:
                num = num * (tqc - t[nodes[m]])
                den = den * (t[nodes[i]] - t[nodes[m]])
        out += (num / den)[:, None] * u[nodes[i]]
    return out


def prepare_samples(t, omega_m, accel_m) -> PreparedSamples:
    """Validate IMU arrays: shapes, finite values, increasing time; drop and count duplicates.

    Raises
    ------
    TimestampError
        A time stamp earlier than its predecessor (naming the 0-based sample index), or a
        non-finite value.
    ValueError
        Wrong shapes.
    """
    t, w, a = imu_arrays(t, omega_m, accel_m)
    n = t.shape[0]
    if n == 0:
        raise CoverageError("no IMU samples given")
    check_imu_finite(t, w, a)
    dt = np.diff(t)
    check_imu_increasing(t, dt)
    keep = np.ones(n, dtype=bool)
    keep[1:] = dt > 0.0
    n_dup = int(n - keep.sum())
    if n_dup:
        idx = np.flatnonzero(keep)
        return PreparedSamples(t[keep], w[keep], a[keep], n_dup, idx)
    return PreparedSamples(t, w, a, 0, np.arange(n))


_REC_IDS = {"diag": 1, "full": 2, "pp": 3}  # history modes of the compiled kernels


def _record_mode(return_history) -> str | None:
    """``None``, ``"diag"``, ``"pp"`` or ``"full"`` from ``propagate``'s ``return_history``."""
    if not return_history:
        return None
    if isinstance(return_history, (bool, np.bool_)) or return_history == "diag":
        return "diag"
    if return_history in ("full", "pp"):
        return return_history
    raise ArgumentError(f"return_history must be a bool, 'diag', 'pp' or 'full', got {return_history!r}")


def _pp_of(P_hist):
    """The position blocks ``(M, 3, 3)`` of an ``(M, 15, 15)`` history (a copy), or None."""
    return None if P_hist is None else np.ascontiguousarray(P_hist[:, 12:15, 12:15])


def _check_out(out, shape) -> None:
    """``out`` of :meth:`Propagator.propagate`: a writable C-contiguous float64 array of ``shape``."""
    if not isinstance(out, np.ndarray) or out.dtype != np.float64 or out.shape != shape:
        got = f"{type(out).__name__} {getattr(out, 'dtype', '')} {getattr(out, 'shape', '')}"
        raise ArgumentError(f"out must be a float64 array of shape {shape}, got {got}")
    if not out.flags.carray:  # C-contiguous, aligned and writable
        raise ArgumentError("out must be C-contiguous and writable")


def _c(x: np.ndarray) -> np.ndarray:
    """``x`` when C-contiguous, aligned and writable, else a C-contiguous copy (one compiled signature)."""
    return x if x.flags.carray else np.array(x, order="C")


class Propagator:
    """IMU propagation of the nominal state and error covariance.

    Parameters
    ----------
    frame : eskf.frames.FrameModel
        :class:`~eskf.frames.LocalFrame`, :class:`~eskf.frames.EcefFrame` or
        :class:`~eskf.frames.InertialFrame`.
    noise : ImuNoise
        Continuous noise densities (Kalibr units).
    integrator : str, default "rk4"
        Nominal integrator, one of :data:`eskf.integrators.INTEGRATORS`.
    discretization : str, default "van_loan"
        ``Qd`` method, one of :data:`eskf.discretize.QD_METHODS`.
    phi : str, default "expm"
        ``Φ`` method: ``"expm"`` or ``"taylorN"``.
    sample_model : {"cubic", "linear", "hold"}, default "cubic"
        Inputs between samples (see :mod:`eskf.integrators`): a cubic through the four
        neighbouring point samples (linear when a call has fewer than four samples), linear
        between two samples, or a zero-order hold. See :attr:`stencil` for streaming callers.
    gap_threshold : float or None, default None
        Intervals longer than this [s] are gaps (``None``: never).
    gap_policy : {"warn", "error", "ignore"}, default "warn"
        ``"warn"`` logs a warning on the ``"eskf"`` logger, ``"error"`` raises
        :class:`~eskf.errors.TimestampError`, ``"ignore"`` only counts. Samples with a repeated
        stamp are dropped and counted (``PropagationResult.n_duplicates``). These are the library's
        array defaults, :data:`eskf.timestamps.ARRAY_DEFAULTS`; a configuration file defaults to
        ``"error"`` (:data:`eskf.timestamps.FILE_DEFAULTS`, and why the two differ). The policy is
        kept as :attr:`timestamps`.
    extrapolation_limit : float, default 0.0
        How far [s] ``state.t`` may lie before the first sample or ``t_end`` after the last; the
        end sample is held over that span. Beyond it :class:`~eskf.errors.CoverageError` is raised.
    psd_tolerance : float, default 1e-9
        Relative tolerance of the final PSD check.
    backend : {"auto", "numba", "reference"}, default "auto"
        ``"reference"``: the pure-numpy loop (``expm`` + Van Loan per interval). ``"numba"``: the
        compiled kernel of :mod:`eskf._kernels.propagation` (same results to ~1e-12 relative; raises if numba is
        missing or the options are not supported by the kernel). ``"auto"``: the kernel when numba
        is importable and the options are supported (integrators euler/midpoint/trapezoid/rk4,
        ``discretization="van_loan"`` with any ``phi``, constant or WGS-84 gravity, diagonal
        ``Qc``), else the reference. With the closed-form kernel's options (non-rotating frame,
        constant gravity, ``phi="expm"``, isotropic gyro densities: the defaults) a whole call —
        validation, nodes, kernel, clone cross-covariances, ``Φ``/``Qd`` and a Cholesky health
        check — is one compiled call (:mod:`eskf._kernels.call`); the eigenvalues are computed (numpy)
        only when the Cholesky factorisation fails. numba is imported on the first propagation, not by
        ``import eskf``; its compiled code is cached on disk (``NUMBA_CACHE_DIR``).
    """

    def __init__(
        self,
        frame,
        noise: ImuNoise,
        integrator: str = "rk4",
        discretization: str = "van_loan",
        phi: str = "expm",
        sample_model: str = "cubic",
        gap_threshold: float | None = None,
        gap_policy: str = "warn",
        extrapolation_limit: float = 0.0,
        psd_tolerance: float = 1e-9,
        backend: str = "auto",
    ):
        if backend not in BACKENDS:
            raise ArgumentError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
        if integrator not in INTEGRATORS:
            raise ArgumentError(f"unknown integrator {integrator!r}; expected one of {INTEGRATORS}")
        if discretization not in QD_METHODS:
            raise ArgumentError(f"unknown discretization {discretization!r}; expected one of {QD_METHODS}")
        phi_order(phi)  # raises for an unknown name
        if sample_model not in SAMPLE_MODELS:
            raise ArgumentError(f"unknown sample_model {sample_model!r}; expected one of {SAMPLE_MODELS}")
        timestamps = ARRAY_DEFAULTS.replace(gap_threshold=gap_threshold, gap_policy=gap_policy)  # validates
        if not extrapolation_limit >= 0:
            raise ArgumentError(f"extrapolation_limit must be >= 0 s, got {extrapolation_limit!r}")
        self.frame = frame
        self.noise = noise
        self.integrator = integrator
        self.discretization = discretization
        self.phi = phi
        self.sample_model = sample_model
        #: The timestamp policy (:class:`eskf.timestamps.TimestampPolicy`): duplicates dropped and
        #: counted, gaps as ``gap_threshold`` / ``gap_policy`` (the library's array defaults).
        self.timestamps = timestamps
        self.gap_threshold = gap_threshold
        self.gap_policy = gap_policy
        self.extrapolation_limit = float(extrapolation_limit)
        self.psd_tolerance = float(psd_tolerance)
        self._Qc = noise.Qc
        self.backend = backend
        self._fast = None  # resolved lazily (numba is imported on first use only)
        self._prep = None
        self._model_id = None
        self._call = False  # True: propagate runs as one compiled call (eskf._kernels.call)
        self._call_mod = None

    @property
    def stencil(self) -> tuple[int, int]:
        """Neighbouring samples a call needs: ``(n_before, n_after)`` of :func:`sample_stencil`.

        A streaming caller that cuts a stream into calls must pass at least ``n_before`` samples at
        or before the state time and ``n_after`` samples at or after ``t_end`` for a call to equal
        one whole-stream call: ``cubic`` (2, 2) (the cubic of an interval reads samples
        ``j-1 … j+2``), ``linear`` (1, 1), ``hold`` (1, 1) (the held sample, and one at or after
        ``t_end`` to cover it; this read (1, 0) before, which made a call ending at a sample fail
        with a coverage error).
        """
        st = sample_stencil(self.sample_model)
        return (st.before, st.after)

    def __repr__(self) -> str:
        return (
            f"Propagator(frame={self.frame!r}, integrator={self.integrator!r}, "
            f"discretization={self.discretization!r}, phi={self.phi!r}, sample_model={self.sample_model!r})"
        )

    # ------------------------------------------------------------------ nodes
    def nodes(self, t0: float, t_end: float | None, samples: PreparedSamples, extrapolation_limit=None):
        """Integration nodes and inputs for ``[t0, t_end]`` (reference implementation).

        ``extrapolation_limit`` overrides the propagator's limit [s] for this call.

        Returns
        -------
        tau : ndarray (M,)
            Node times, ``tau[0] = t0``, ``tau[-1] = t_end``.
        U0, Um, U1 : ndarray (M-1, 6)
            Inputs ``[omega_m, accel_m]`` at the start, middle and end of each interval.
        n_used : int
            Samples strictly inside the interval.
        """
        t = samples.t
        t_end = float(t[-1]) if t_end is None else float(t_end)
        t0 = float(t0)
        if t_end < t0:
            raise CoverageError(f"t_end = {t_end!r} s is before the state time {t0!r} s")
        lim = self.extrapolation_limit if extrapolation_limit is None else float(extrapolation_limit)
        if t0 < t[0] - lim or t_end > t[-1] + lim:
            raise CoverageError(
                f"IMU samples cover [{float(t[0])!r}, {float(t[-1])!r}] s but propagation needs [{t0!r}, {t_end!r}] s"
                + (f" (extrapolation limit {lim} s)" if lim else "")
            )
        inside = (t > t0) & (t < t_end)
        tau = np.concatenate([[t0], t[inside], [t_end]]) if t_end > t0 else np.array([t0])
        u = np.concatenate([samples.omega_m, samples.accel_m], axis=1)
        if self.sample_model == "hold":
            idx = np.clip(np.searchsorted(t, tau[:-1], side="right") - 1, 0, t.shape[0] - 1)
            return tau, u[idx], u[idx], u[idx], int(inside.sum())
        tq = np.concatenate([tau, 0.5 * (tau[:-1] + tau[1:])])
        uq = interpolate_samples(t, u, tq, self.sample_model)
        m = tau.shape[0]
        return tau, uq[: m - 1], uq[m:], uq[1:m], int(inside.sum())

    def _check_gaps(self, tau):
        dt = np.diff(tau)
        max_dt = float(dt.max()) if dt.size else 0.0
        if self.gap_threshold is None or not dt.size:
            return 0, max_dt
        gaps = np.flatnonzero(dt > self.gap_threshold)
        if gaps.size:
            self._report_gaps(tau, int(gaps.size), int(gaps[np.argmax(dt[gaps])]))
        return int(gaps.size), max_dt

    def _report_gaps(self, tau, n_gaps: int, i: int):
        if self.gap_policy == "ignore":
            return
        self.timestamps.report_gaps(
            f"{n_gaps} IMU gap(s) longer than {self.gap_threshold} s; the longest is "
            f"{tau[i + 1] - tau[i]:.6g} s from t={float(tau[i])!r} to t={float(tau[i + 1])!r} s",
            index=None,
        )

    def _prepare(self, state_t, t_end, t, omega_m, accel_m, extrapolation_limit):
        """Validated nodes and inputs: ``(tau, U0, Um, U1, n_used, n_dup, n_gaps, max_dt)``.

        The compiled preparation when the fast path is active, else the reference functions
        (:func:`prepare_samples`, :meth:`nodes`); both give the same nodes and inputs.
        """
        fast = self._fast_params()
        if fast is False:
            samples = prepare_samples(t, omega_m, accel_m)
            tau, U0, Um, U1, n_used = self.nodes(state_t, t_end, samples, extrapolation_limit)
            n_gaps, max_dt = self._check_gaps(tau)
            return tau, U0, Um, U1, n_used, samples.n_duplicates, n_gaps, max_dt
        prep = self._prep
        t, w, a = imu_arrays(t, omega_m, accel_m)
        t0 = float(state_t)
        if t_end is None:
            te = float(t[-1]) if t.shape[0] else t0
        else:
            te = float(t_end)
        lim = self.extrapolation_limit if extrapolation_limit is None else float(extrapolation_limit)
        gap = np.inf if self.gap_threshold is None else float(self.gap_threshold)
        out_int = np.zeros(6, dtype=np.int64)
        out_float = np.zeros(1)
        tau, U0, Um, U1 = prep.prepare_nodes(
            t, np.ascontiguousarray(w), np.ascontiguousarray(a), t0, te, self._model_id, lim, gap, out_int, out_float
        )
        status = int(out_int[0])
        if status != prep.OK:
            # the reference functions raise the same errors, with their messages
            samples = prepare_samples(t, w, a)
            self.nodes(t0, t_end, samples, extrapolation_limit)
            raise AssertionError(f"compiled preparation disagrees with the reference (status {status})")
        n_gaps = int(out_int[4])
        if n_gaps:
            self._report_gaps(tau, n_gaps, int(out_int[5]))
        return tau, U0, Um, U1, int(out_int[3]), int(out_int[2]), n_gaps, float(out_float[0])

    # ------------------------------------------------------------- propagation
    def propagate(
        self, state: NominalState, P, t, omega_m, accel_m, t_end=None, return_history=False, extrapolation_limit=None,
        out=None, check_P: bool = True, linearization: str = "standard", first_estimate=None,
    ):
        """Propagate nominal state and covariance from ``state.t`` to ``t_end``.

        Parameters
        ----------
        state : NominalState
            Filter state at ``state.t`` [s].
        P : array_like, shape (15 + 6K, 15 + 6K)
            Error covariance, IMU block first, then K clones ``[δθ_c, p̃_c]``.
        t : array_like, shape (N,)
            Sample time stamps [s], non-decreasing (duplicates are skipped and counted).
        omega_m : array_like, shape (N, 3)
            Measured angular rate [rad/s].
        accel_m : array_like, shape (N, 3)
            Measured specific force [m/s²].
        t_end : float, optional
            Target time [s]; default the last sample's stamp.
        return_history : bool or {"diag", "pp", "full"}
            Also return per-node states and the IMU covariance diagonal (``True``/``"diag"``), and
            its position block (``"pp"``) or the full block (``"full"``, with the position block).
        extrapolation_limit : float, optional
            Overrides the propagator's ``extrapolation_limit`` [s] for this call.
        check_P : bool, default True
            Check ``P`` first (finite, symmetric within
            :data:`eskf._checks.ASYMMETRY_TOLERANCE` of its largest entry, positive semi-definite
            within ``psd_tolerance``); its asymmetry is reported as ``health.input_asymmetry`` and a
            slightly asymmetric ``P`` is symmetrised. ``False`` skips this (an owner that keeps its
            covariance symmetric PSD, like :class:`~eskf.filter.Filter`, calling per camera frame).
        out : numpy.ndarray, optional
            Where to write the propagated covariance (float64, C-contiguous, writable, P's shape);
            it may be ``P`` itself: the update is then in place and touches only the IMU rows and
            columns (the clone block stays as it is: no copy of the whole matrix, which is most of
            the cost of a short call with many clones). Default: a new array. ``result.P`` is
            ``out``. On an error nothing is written.
        linearization : {"standard", "fej", "oc"}, default "standard"
            Linearisation point of the covariance transition (:mod:`eskf.consistency`):
            ``"standard"``, the current estimates; ``"fej"`` (OpenVINS), ``Φ`` in closed form
            between ``first_estimate`` at the start and the propagated estimate at the end
            (:func:`~eskf.consistency.fej_transition`); ``"oc"`` (msckf_vio),
            :func:`~eskf.consistency.oc_transition` with ``first_estimate`` as the null state.
            Only for a non-rotating frame with constant gravity (:class:`~eskf.frames.LocalFrame`);
            ``Qd`` is the call's own; not with ``return_history``. :class:`~eskf.filter.Filter`
            keeps the first estimates itself (``Filter(linearization=...)``); a user of the bare
            propagator passes the previous call's propagated state (before its updates).
        first_estimate : NominalState, optional
            First estimate of the IMU state at ``state.t``, required unless ``"standard"``.

        Returns
        -------
        PropagationResult

        Raises
        ------
        NonFiniteTimeError
            ``t_end`` not finite.
        CovarianceError
            ``P`` not finite, grossly asymmetric or not positive semi-definite (``check_P``).
        """
        if not isinstance(state, NominalState):
            raise ArgumentError(f"state must be a NominalState, got {type(state).__name__}")
        if linearization != "standard":
            return self._propagate_linearized(state, P, t, omega_m, accel_m, t_end, return_history,
                                              extrapolation_limit, out, check_P, linearization, first_estimate)
        if t_end is not None:
            t_end = finite_time(t_end, "t_end")
        P = np.asarray(P, dtype=float)
        shape = P.shape
        if len(shape) != 2 or shape[0] != shape[1]:
            raise ArgumentError(f"P must be square, got shape {shape}")
        if out is not None:
            _check_out(out, shape)
        K = n_clones(shape[0])
        in_asym = 0.0
        if check_P:
            in_asym = check_input_covariance(P, "P", self.psd_tolerance)
            if in_asym:
                P = 0.5 * (P + P.T)
        if self._fast is None:
            self._fast_params()
        if self._call:
            res = self._propagate_call(state, P, t, omega_m, accel_m, t_end, return_history, extrapolation_limit, out)
            if in_asym:
                object.__setattr__(res, "health", replace(res.health, input_asymmetry=in_asym))
            return res
        tau, U0, Um, U1, n_used, n_dup, n_gaps, max_dt = self._prepare(
            state.t, t_end, t, omega_m, accel_m, extrapolation_limit
        )
        record = _record_mode(return_history)

        P_ii0 = P[:IMU_DIM, :IMU_DIM]
        q, v, p, P_ii, Phi_acc, hist = self._run(state, P_ii0, tau, U0, Um, U1, record)
        cross = Phi_acc @ P[:IMU_DIM, IMU_DIM:] if K else None
        Qd_acc = P_ii - Phi_acc @ P_ii0 @ Phi_acc.T

        new_state = NominalState._trusted(q, np.array(state.bg), v, np.array(state.ba), p, tau[-1])
        if out is None:
            P_out = P.copy()
        else:
            P_out = out
            if out is not P:
                P_out[IMU_DIM:, IMU_DIM:] = P[IMU_DIM:, IMU_DIM:]
        P_out[:IMU_DIM, :IMU_DIM] = P_ii
        if K:
            P_out[:IMU_DIM, IMU_DIM:] = cross
            P_out[IMU_DIM:, :IMU_DIM] = cross.T
        Qd_acc = 0.5 * (Qd_acc + Qd_acc.T)
        health = check_covariance(
            P_ii, tol=self.psd_tolerance, where=f"after propagation to t={float(tau[-1])!r} s", exact=False
        )
        if in_asym:
            health = replace(health, input_asymmetry=in_asym)
        history = None
        if hist is not None:
            history = PropagationHistory(
                t=tau,
                q=hist["q"],
                bg=np.broadcast_to(state.bg, (tau.shape[0], 3)).copy(),
                v=hist["v"],
                ba=np.broadcast_to(state.ba, (tau.shape[0], 3)).copy(),
                p=hist["p"],
                P_diag=hist["P_diag"],
                P=hist["P"] if record == "full" else None,
                P_pp=_pp_of(hist.get("P")),
            )
        return _result(new_state, P_out, Phi_acc, n_used, tau.shape[0] - 1, n_dup, n_gaps, max_dt, health, history,
                       Qd_acc)

    def _call_inputs(self, state, t, omega_m, accel_m, t_end, extrapolation_limit):
        """Inputs of :mod:`eskf._kernels.call`: ``(t, w, a, t0, t_end, lim)`` (arrays C-contiguous, writable)."""
        t, w, a = imu_arrays(t, omega_m, accel_m)
        t, w, a = _c(t), _c(w), _c(a)
        n = t.shape[0]
        t0 = float(state.t)
        te = (float(t[-1]) if n else t0) if t_end is None else float(t_end)
        lim = self.extrapolation_limit if extrapolation_limit is None else float(extrapolation_limit)
        return t, w, a, t0, te, lim

    def _call_failed(self, out, t, w, a, t0, t_end, extrapolation_limit):
        """Raise the error of a failed compiled call (the reference functions word it)."""
        status = int(out[0])
        if status == self._call_mod.GAP_ERROR:
            self._report_gaps(out[10:12], int(out[4]), 0)
        else:
            samples = prepare_samples(t, w, a)
            self.nodes(t0, t_end, samples, extrapolation_limit)
        raise AssertionError(f"compiled preparation disagrees with the reference (status {status})")

    def _propagate_call(self, state, P, t, omega_m, accel_m, t_end, return_history, extrapolation_limit, P_out):
        """:meth:`propagate` in one compiled call (:func:`eskf._kernels.call.propagate_call`)."""
        t, w, a, t0, te, lim = self._call_inputs(state, t, omega_m, accel_m, t_end, extrapolation_limit)
        mod = self._call_mod
        out = np.empty(mod.N_OUT)  # the call fills it (header zeroed first)
        if return_history:
            rec = _REC_IDS[_record_mode(return_history)]
            ipar = self._ipar.copy()
            ipar[3] = rec
            m = t.shape[0] + 2
            hist = (np.empty(m), np.empty((m, 4)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, IMU_DIM)),
                    np.empty((m, IMU_DIM, IMU_DIM)) if rec == 2 else np.empty((m, 3, 3)) if rec == 3 else _EMPTY3)
        else:
            ipar = self._ipar
            hist = (_EMPTY1, _EMPTY2, _EMPTY2, _EMPTY2, _EMPTY2, _EMPTY3)
        same = P_out is P
        P = _c(P)
        if P_out is None:
            P_out = np.empty_like(P)
        # the state's arrays are read-only float64 vectors (NominalState): one compiled signature
        mod.propagate_call(t, w, a, state.q, state.bg, state.v, state.ba, state.p, P, self._fpar, ipar, t0, te, lim,
                           out, P_out, same, *hist)
        status, _, n_dup, n_used, n_gaps, _, chol_ok, M, max_dt, asym = out[:10].tolist()
        if status:
            self._call_failed(out, t, w, a, t0, t_end, extrapolation_limit)
        if n_gaps:
            self._report_gaps(out[10:12], int(n_gaps), 0)
        t_end = te
        if chol_ok:  # positive definite (CovarianceHealth is immutable: one instance for the usual case)
            health = _HEALTH_PD if asym == 0.0 else CovarianceHealth(True, float("nan"), asym, ())
        else:
            health = check_covariance(
                P_out[:IMU_DIM, :IMU_DIM], tol=self.psd_tolerance,
                where=f"after propagation to t={t_end!r} s", exact=True,
            )
        xs = out[mod.O_X:mod.O_X + 16]
        xs.setflags(write=False)
        new_state = NominalState._packed(xs, t_end, biases_of=state)
        history = None
        if return_history:
            M = int(M)
            htau, hq, hv, hp, hPd, hP = (h[:M] for h in hist)
            history = PropagationHistory(
                t=htau, q=hq, bg=np.broadcast_to(state.bg, (M, 3)).copy(), v=hv,
                ba=np.broadcast_to(state.ba, (M, 3)).copy(), p=hp, P_diag=hPd,
                P=hP if rec == 2 else None, P_pp=hP if rec == 3 else _pp_of(hP) if rec == 2 else None,
            )
        # Φ_acc; the result's Qd is formed from P_II(t0) and P_II(t_end) in ``out`` when first read
        return _result(
            new_state, P_out, out[mod.O_PHI:mod.O_P0].reshape(IMU_DIM, IMU_DIM), int(n_used), int(M) - 1,
            int(n_dup), int(n_gaps), max_dt, health, history, out,
        )

    def _propagate_inplace(self, state, P, t, w, a, t_end: float, extrapolation_limit=None, cycle=None,
                           result=False):
        """:meth:`propagate` ``(state, P, t, w, a, t_end, out=P, check_P=False)`` for an owner of ``P``
        (:class:`~eskf.filter.Filter`, per camera frame) that needs the new state only: one compiled
        call, no result object. ``t, w, a`` C-contiguous float64 (rows of the owner's buffer),
        ``P`` C-contiguous. ``cycle = (call, args)``: that compiled call instead,
        ``call(P, *args, t, w, a, q, bg, v, ba, p, fpar, ipar, t0, t_end, lim, out)``
        (:func:`eskf._kernels.filter.cycle_call`: the propagation and the owner's window step).
        Returns ``(new_state, n_gaps)`` (``result``: the :class:`PropagationResult` :meth:`propagate`
        returns), or ``None`` when the one-call path is not active (then nothing happened: call
        :meth:`propagate`). Errors, gap reports and the health check of the IMU block as
        :meth:`propagate`.
        """
        if self._fast is None:
            self._fast_params()
        if not self._call:
            return None
        mod = self._call_mod
        out = np.empty(mod.N_OUT)
        t0 = state.t
        lim = self.extrapolation_limit if extrapolation_limit is None else float(extrapolation_limit)
        if cycle is None:
            mod.propagate_call(t, w, a, state.q, state.bg, state.v, state.ba, state.p, P, self._fpar, self._ipar,
                               t0, t_end, lim, out, P, True, _EMPTY1, _EMPTY2, _EMPTY2, _EMPTY2, _EMPTY2, _EMPTY3)
        else:
            cycle[0](P, *cycle[1], t, w, a, state.q, state.bg, state.v, state.ba, state.p, self._fpar, self._ipar,
                     t0, t_end, lim, out)
        status, _, n_dup, n_used, n_gaps, _, chol_ok, M, max_dt, asym = out[:10].tolist()
        if status:
            self._call_failed(out, t, w, a, t0, t_end, extrapolation_limit)
        n_gaps = int(n_gaps)
        if n_gaps:
            self._report_gaps(out[10:12], n_gaps, 0)
        health = None
        if not chol_ok:  # the IMU block's Cholesky failed: the eigenvalue check logs it
            health = check_covariance(P[:IMU_DIM, :IMU_DIM], tol=self.psd_tolerance,
                                      where=f"after propagation to t={t_end!r} s", exact=True)
        xs = out[mod.O_X:mod.O_X + 16]
        xs.setflags(write=False)
        new_state = NominalState._packed(xs, t_end, biases_of=state)
        if not result:
            return new_state, n_gaps
        if health is None:  # as _propagate_call
            health = _HEALTH_PD if asym == 0.0 else CovarianceHealth(True, float("nan"), asym, ())
        return _result(new_state, P, out[mod.O_PHI:mod.O_P0].reshape(IMU_DIM, IMU_DIM), int(n_used), int(M) - 1,
                       int(n_dup), n_gaps, max_dt, health, None, out)

    def _propagate_linearized(self, state, P, t, omega_m, accel_m, t_end, return_history, extrapolation_limit,
                              out, check_P, linearization, first_estimate):
        """:meth:`propagate` with ``linearization="fej"|"oc"``: the IMU block is propagated as
        usual for ``Φ``, ``Qd`` and the new state, ``Φ`` is replaced by the transition at the first
        estimates, and ``P ← Φ' P Φ'ᵀ + Qd`` on the IMU rows and columns (clones untouched)."""
        from .consistency import LINEARIZATIONS, _gravity_of, linearized_transition
        from .vio_propagation import apply_imu_transition

        if linearization not in LINEARIZATIONS:
            raise ArgumentError(f"linearization must be one of {LINEARIZATIONS}, got {linearization!r}")
        if not isinstance(first_estimate, NominalState):
            raise ArgumentError(f"linearization={linearization!r} needs first_estimate, the NominalState at "
                                f"state.t the previous propagation ended with; got {type(first_estimate).__name__}")
        if first_estimate.t != state.t:
            raise ArgumentError(f"first_estimate is at t={first_estimate.t!r} s, state at t={state.t!r} s")
        if return_history:
            raise ArgumentError(f"return_history is not available with linearization={linearization!r}")
        g_G = _gravity_of(self.frame)  # non-rotating, constant gravity (else ArgumentError)
        P = np.asarray(P, dtype=float)
        shape = P.shape
        if len(shape) != 2 or shape[0] != shape[1] or shape[0] < IMU_DIM:
            raise ArgumentError(f"P must be square, at least 15 x 15, got shape {shape}")
        if out is not None:
            _check_out(out, shape)
        in_asym = 0.0
        if check_P:
            in_asym = check_input_covariance(P, "P", self.psd_tolerance)
            if in_asym:
                P = 0.5 * (P + P.T)
        res = self.propagate(state, np.ascontiguousarray(P[:IMU_DIM, :IMU_DIM]), t, omega_m, accel_m, t_end=t_end,
                             extrapolation_limit=extrapolation_limit, check_P=False)
        Phi = linearized_transition(linearization, res.Phi, first_estimate, res.state, g_G, res.state.t - state.t)
        Qd = np.array(res.Qd)
        A = P.copy() if out is None else out
        if A is not P:
            A[...] = P
        with single_threaded_blas():
            apply_imu_transition(A, Phi, Qd)
        health = check_covariance(A[:IMU_DIM, :IMU_DIM], tol=self.psd_tolerance,
                                  where=f"after propagation to t={res.state.t!r} s", exact=False)
        if in_asym:
            health = replace(health, input_asymmetry=in_asym)
        return _result(res.state, A, Phi, res.n_samples_used, res.n_steps, res.n_duplicates, res.n_gaps,
                       res.max_dt, health, None, Qd)

    def _fast_params(self) -> KernelParams | bool:
        """The kernel's static arguments (:class:`KernelParams`), or ``False`` when the reference
        loop must run."""
        if self._fast is None:
            self._fast = False
            if self.backend != "reference":
                try:
                    from ._kernels import prep as _fast_prep
                    from ._kernels import propagation as _fast
                except ImportError as exc:  # numba missing or broken
                    if self.backend == "numba":
                        raise RuntimeError(f"backend='numba' needs numba: {exc}") from exc
                    return False
                why = _fast.supported(self)
                if why is not None:
                    if self.backend == "numba":
                        raise ArgumentError(f"backend='numba' does not support {why}; use backend='auto'")
                    logger.debug("eskf: reference propagation (fast kernel does not support %s)", why)
                    return False
                wG, rot, gmode, gvec, gpar = _fast.frame_params(self.frame)
                order = phi_order(self.phi)
                self._prep = _fast_prep
                self._model_id = _fast_prep.MODEL_IDS[self.sample_model]
                qc = np.ascontiguousarray(np.diag(self._Qc), dtype=float)
                method = _fast.INTEGRATOR_IDS[self.integrator]
                self._fast = KernelParams(
                    module=_fast, qc=qc, omega_G=wG, rotating=rot, gravity_mode=gmode, gravity_vector=gvec,
                    gravity_params=gpar, integrator_id=method, hold=self.sample_model == "hold", phi_order=order,
                )
                self._setup_call(self._fast)
        return self._fast

    def _setup_call(self, kp: KernelParams):
        """Packed parameters of :mod:`eskf._kernels.call` (one compiled call per propagation)."""
        from ._kernels import call as _fast_call

        local = not kp.rotating and kp.gravity_mode == 0
        fpar = np.zeros(_fast_call.N_FPAR)
        fpar[3] = np.inf if self.gap_threshold is None else float(self.gap_threshold)
        fpar[4:16] = kp.qc
        fpar[16:19] = kp.omega_G
        fpar[19:22] = kp.gravity_vector
        fpar[22:25] = kp.gravity_params
        self._fpar = fpar
        self._ipar = np.array(
            [self._model_id, kp.integrator_id, kp.hold, 0, self.gap_policy == "error", local, kp.rotating,
             kp.gravity_mode],
            dtype=np.int64,
        )
        self._call_mod = _fast_call  # predict_pose: any supported frame
        # propagate as one call: the closed-form kernel's cases (see _fast.run_kernel)
        self._call = kp.closed_form_local

    def _run(self, state, P_ii, tau, U0, Um, U1, record):
        """One batch: the compiled kernel when available (see ``backend``), else :meth:`_run_reference`."""
        fast = self._fast_params()
        if fast is False:
            with single_threaded_blas():
                return self._run_reference(state, P_ii, tau, U0, Um, U1, record)
        q = np.array(state.q, dtype=float)
        v = np.array(state.v, dtype=float)
        p = np.array(state.p, dtype=float)
        bg = np.array(state.bg, dtype=float)
        ba = np.array(state.ba, dtype=float)
        P = np.array(P_ii, dtype=float)
        M = tau.shape[0]
        if record is None:
            rec = 0
            hq = hv = hp = hPd = _EMPTY2
            hP = _EMPTY3
        else:
            rec = 1 if record == "diag" else 2  # "pp": the full block, cut by the caller
            hq, hv, hp, hPd = np.empty((M, 4)), np.empty((M, 3)), np.empty((M, 3)), np.empty((M, IMU_DIM))
            hP = np.empty((M, IMU_DIM, IMU_DIM)) if rec == 2 else _EMPTY3
        Phi_acc = fast.module.run_kernel(
            np.ascontiguousarray(tau, dtype=float), np.ascontiguousarray(U0), np.ascontiguousarray(Um),
            np.ascontiguousarray(U1), q, v, p, bg, ba, P, fast.qc, fast.omega_G, fast.rotating, fast.gravity_mode,
            fast.gravity_vector, fast.gravity_params, fast.integrator_id, fast.hold, fast.phi_order,
            rec, hq, hv, hp, hPd, hP,
        )
        hist = None
        if rec:
            hist = {"q": hq, "v": hv, "p": hp, "P_diag": hPd}
            if rec == 2:
                hist["P"] = hP
        return q, v, p, P, Phi_acc, hist

    def _run_reference(self, state, P_ii, tau, U0, Um, U1, record):
        """Reference loop (pure numpy): nominal integration, F/G, discretisation, P_II update."""
        frame, method, Qc = self.frame, self.integrator, self._Qc
        q = np.array(state.q, dtype=float)
        v = np.array(state.v, dtype=float)
        p = np.array(state.p, dtype=float)
        bg, ba = state.bg, state.ba
        P_ii = np.array(P_ii, dtype=float)
        Phi_acc = np.eye(IMU_DIM)
        M = tau.shape[0]
        hist = None
        if record is not None:
            hist = {"q": np.empty((M, 4)), "v": np.empty((M, 3)), "p": np.empty((M, 3)), "P_diag": np.empty((M, IMU_DIM))}
            if record != "diag":  # "full" or "pp" (cut by the caller)
                hist["P"] = np.empty((M, IMU_DIM, IMU_DIM))
            self._record(hist, 0, q, v, p, P_ii)
        hold = self.sample_model == "hold"
        F1 = G1 = None
        for k in range(M - 1):
            dt = tau[k + 1] - tau[k]
            u0, um, u1 = U0[k], Um[k], U1[k]
            w0, a0, w1, a1 = u0[:3], u0[3:], u1[:3], u1[3:]
            if F1 is None or hold:
                F0, G0 = frame.jacobians_at(q, p, bg, ba, w0, a0)
            else:
                F0, G0 = F1, G1
            q, v, p = integrate_step(frame, q, v, p, bg, ba, w0, a0, um[:3], um[3:], w1, a1, dt, method)
            F1, G1 = frame.jacobians_at(q, p, bg, ba, w1, a1)
            Phi, Qd = discretize(0.5 * (F0 + F1), 0.5 * (G0 + G1), Qc, dt, self.discretization, self.phi)
            P_ii = Phi @ P_ii @ Phi.T + Qd
            P_ii = 0.5 * (P_ii + P_ii.T)
            Phi_acc = Phi @ Phi_acc
            if hist is not None:
                self._record(hist, k + 1, q, v, p, P_ii)
        return q, v, p, P_ii, Phi_acc, hist

    @staticmethod
    def _record(hist, i, q, v, p, P_ii):
        hist["q"][i] = q
        hist["v"][i] = v
        hist["p"][i] = p
        hist["P_diag"][i] = np.diag(P_ii)
        if "P" in hist:
            hist["P"][i] = P_ii

    # ---------------------------------------------------------- pose prediction
    def predict_pose(
        self, state: NominalState, t, omega_m, accel_m, t_target: float, extrapolation_limit=None
    ) -> NominalState:
        """Covariance-free prediction of the nominal state at ``t_target`` (for high-rate output).

        Same integrator and interpolation as :meth:`propagate`; the inputs are not modified and
        nothing is stored, so a filter's state is unchanged. ``extrapolation_limit`` overrides the
        propagator's limit [s] for this call.

        Raises
        ------
        NonFiniteTimeError
            ``t_target`` not finite.
        """
        if not isinstance(state, NominalState):
            raise ArgumentError(f"state must be a NominalState, got {type(state).__name__}")
        t_target = finite_time(t_target, "t_target")
        if self._fast is None:
            self._fast_params()
        if self._call_mod is not None:
            t, w, a, t0, te, lim = self._call_inputs(state, t, omega_m, accel_m, t_target, extrapolation_limit)
            out = np.empty(self._call_mod.N_OUT)  # the call fills it (header zeroed first)
            self._call_mod.predict_call(t, w, a, state.q, state.bg, state.v, state.ba, state.p, self._fpar,
                                        self._ipar, t0, te, lim, out)
            if out[0]:
                self._call_failed(out, t, w, a, t0, t_target, extrapolation_limit)
            if out[4]:
                self._report_gaps(out[10:12], int(out[4]), 0)
            xs = out[self._call_mod.O_X:self._call_mod.O_X + 16]
            xs.setflags(write=False)
            return NominalState._packed(xs, te)
        tau, U0, Um, U1, *_ = self._prepare(state.t, t_target, t, omega_m, accel_m, extrapolation_limit)
        q = np.array(state.q, dtype=float)
        v = np.array(state.v, dtype=float)
        p = np.array(state.p, dtype=float)
        for k in range(tau.shape[0] - 1):  # reference (the compiled path returned above)
            u0, um, u1 = U0[k], Um[k], U1[k]
            q, v, p = integrate_step(
                self.frame, q, v, p, state.bg, state.ba, u0[:3], u0[3:], um[:3], um[3:], u1[:3], u1[3:],
                tau[k + 1] - tau[k], self.integrator,
            )
        return NominalState(q=q, bg=state.bg, v=v, ba=state.ba, p=p, t=tau[-1])
