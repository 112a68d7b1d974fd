r"""Consistent linearisation of VIO: first-estimate Jacobians (FEJ) and the observability
constraint (OC-EKF), as pure functions over ``Φ`` and states (local, non-rotating frame).

Why: the linearised VIO system (IMU, clones, landmarks, camera) should have the unobservable
directions of the nonlinear one, global position (3) and yaw about gravity (1). Linearising each
step at the latest estimate breaks this: the filter gains spurious yaw information and becomes
over-confident (issue 16). Both remedies make ``Φ_{k+1,k} N_k = N_{k+1}`` and ``H_k N_k = 0`` hold.

Unobservable directions (:func:`nullspace`), derived in this project's JPL convention: rotating
the world by ``u = ĝ δφ`` about gravity maps ``p → p + ⌊u×⌋p``, ``v → v + ⌊u×⌋v``,
``C(q_IG) → C(q_IG)(I − ⌊u×⌋) = (I − ⌊(C u)×⌋) C(q_IG)``, ``p_f → p_f + ⌊u×⌋p_f``, hence the
error-state direction ``[δθ, b̃_g, ṽ, b̃_a, p̃ | p̃_f] = [Ĉ g, 0, −⌊v̂×⌋g, 0, −⌊p̂×⌋g | −⌊p̂_f×⌋g]``
(clones: ``[Ĉ_c g, −⌊p̂_c×⌋g]``); translation is ``p̃ = p̃_c = p̃_f = I``.

Closed-form transition (:func:`closed_form_transition`): with no bias error the global attitude
error ``Ĉᵀ δθ`` is constant, and ``v̇ = Cᵀâ + g`` gives, from ``k`` to ``k+1``::

    Φ_θθ = Ĉ_{k+1} Ĉ_kᵀ
    Φ_vθ = −⌊(v̂_{k+1} − v̂_k − g Δt)×⌋ Ĉ_kᵀ
    Φ_pθ = −⌊(p̂_{k+1} − p̂_k − v̂_k Δt − ½ g Δt²)×⌋ Ĉ_kᵀ
    Φ_vv = Φ_pp = I, Φ_pv = I Δt

which satisfies ``Φ N(x̂_k) = N(x̂_{k+1})`` exactly for any two states.

FEJ (OpenVINS style, Huang, Mourikis & Roumeliotis 2008/2010; Li & Mourikis 2013):
:func:`fej_transition` evaluates those blocks at the *first estimate* of the start state
(``x̂_{k|k-1}``, the value the state had when it was propagated to ``t_k``, before the update at
``t_k``) and the propagated estimate at the end (``x̂_{k+1|k}``); the bias columns of the given
``Φ`` are kept. A measurement hook must then evaluate *its* Jacobians at the first estimates too:
clone poses at their value when cloned, landmarks at their value when initialised, the IMU state
at ``x̂_{k|k-1}``; the residual itself uses the current estimate.

OC-EKF (msckf_vio, Hesch et al. 2014 "Consistency analysis and improvement of vision-aided
inertial navigation", TRO 30(1)): :func:`oc_transition` keeps ``Φ`` from the current estimates but
projects it minimally so that ``Φ N_k = N_{k+1}``, with ``N_k`` built from the stored "null" state
(``x̂_{k|k-1}``, as msckf_vio's ``orientation_null``/``position_null``/``velocity_null``) and
``N_{k+1}`` from the propagated state. The measurement Jacobian is modified as well
(:func:`oc_measurement_jacobian`): ``H_c ← H_c − H_c u (uᵀu)⁻¹ uᵀ`` with
``u = [Ĉ_null g; ⌊(p̂_f − p̂_null)×⌋ g]`` and ``H_f = −H_c[:, p]``. If the landmark is kept in the
state (SLAM), ``p̂_f`` in ``u`` must be one fixed value (its first estimate), or the landmark part of
``N`` would change between steps.

Only the local (non-rotating, constant-gravity) frame has these 4 directions: with Earth rate
(ECEF) or a position-dependent gravity, yaw and position become weakly observable; the functions
raise for such frames.
"""

from __future__ import annotations

import numpy as np

from .errors import ArgumentError
from .quaternion import quat_to_rot, skew
from .state import BA, BG, IMU_DIM, THETA, V
from .state import P as P_

__all__ = [
    "nullspace",
    "closed_form_transition",
    "fej_transition",
    "oc_transition",
    "oc_measurement_jacobian",
]


def _g(g_G) -> np.ndarray:
    g = np.asarray(g_G, dtype=float).reshape(-1)
    if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) == 0.0:
        raise ArgumentError(f"g_G must be a finite non-zero 3-vector [m/s²], got {g_G!r}")
    return g


def _gravity_of(frame_or_g) -> np.ndarray:
    """``g_G`` from a 3-vector or a non-rotating, constant-gravity frame model."""
    if hasattr(frame_or_g, "gravity_at"):
        frame = frame_or_g
        if frame.rotating:
            raise ArgumentError("FEJ/OC null space is defined for a non-rotating frame (ECEF has no 4-dim null space)")
        if np.any(frame.gravity_gradient(np.zeros(3)) != 0.0):
            raise ArgumentError("FEJ/OC null space needs constant gravity (a gravity gradient makes position observable)")
        return _g(frame.gravity_at(np.zeros(3)))
    return _g(frame_or_g)


def _phi(Phi) -> np.ndarray:
    Phi = np.array(Phi, dtype=float)
    if Phi.shape != (IMU_DIM, IMU_DIM) or not np.all(np.isfinite(Phi)):
        raise ArgumentError(f"Phi must be a finite (15, 15) matrix, got shape {Phi.shape}")
    return Phi


def nullspace(state, g_G, landmarks=(), clones=()) -> np.ndarray:
    """Unobservable directions ``N`` (n, 4) of the linearised VIO system at ``state``.

    Parameters
    ----------
    state : eskf.state.NominalState
        IMU state (first estimate / null state for FEJ / OC).
    g_G : array_like (3,) or eskf.frames.FrameModel
        Gravity [m/s²] (a non-rotating, constant-gravity frame).
    landmarks : sequence of array_like (3,)
        Global landmark positions [m], each adding 3 rows after the clones.
    clones : sequence of eskf.state.ClonePose
        Clone poses, each adding 6 rows ``[δθ_c, p̃_c]`` after the IMU block.

    Returns
    -------
    N : ndarray, shape (15 + 6 K + 3 L, 4)
        Columns 0–2: global translation; column 3: yaw about ``g_G`` (not normalised, scale |g|).
    """
    g = _gravity_of(g_G)
    rows = IMU_DIM + 6 * len(clones) + 3 * len(landmarks)
    N = np.zeros((rows, 4))
    N[P_, 0:3] = np.eye(3)
    N[THETA, 3] = quat_to_rot(state.q) @ g
    N[V, 3] = -skew(state.v) @ g
    N[P_, 3] = -skew(state.p) @ g
    r = IMU_DIM
    for c in clones:
        N[r : r + 3, 3] = quat_to_rot(c.q) @ g
        N[r + 3 : r + 6, 0:3] = np.eye(3)
        N[r + 3 : r + 6, 3] = -skew(c.p) @ g
        r += 6
    for pf in landmarks:
        pf = np.asarray(pf, dtype=float)
        N[r : r + 3, 0:3] = np.eye(3)
        N[r : r + 3, 3] = -skew(pf) @ g
        r += 3
    return N


def closed_form_transition(state_k, state_k1, g_G, dt: float, Phi=None) -> np.ndarray:
    """``Φ`` (15, 15) whose θ, v, p blocks are the closed form of the module docstring.

    Parameters
    ----------
    state_k, state_k1 : eskf.state.NominalState
        Linearisation points at the start and the end of the interval.
    g_G : array_like (3,) or eskf.frames.FrameModel
        Gravity [m/s²].
    dt : float
        Interval [s] (``state_k1.t − state_k.t``).
    Phi : array_like (15, 15), optional
        Numerical transition (e.g. ``PropagationResult.Phi``) whose bias columns ``[:, b_g]``,
        ``[:, b_a]`` are kept (the bias rows' θ/v/p entries are set to their exact value, 0);
        default: identity there (biases are then ignored).

    Returns
    -------
    Phi : ndarray, shape (15, 15)
    """
    g = _gravity_of(g_G)
    dt = float(dt)
    out = np.eye(IMU_DIM) if Phi is None else _phi(Phi)
    C0, C1 = quat_to_rot(state_k.q), quat_to_rot(state_k1.q)
    v0, v1 = np.asarray(state_k.v), np.asarray(state_k1.v)
    p0, p1 = np.asarray(state_k.p), np.asarray(state_k1.p)
    for rows in (THETA, BG, V, BA, P_):  # biases are constants: their rows have no θ/v/p terms
        for cols in (THETA, V, P_):
            out[rows, cols] = 0.0
    out[THETA, THETA] = C1 @ C0.T
    out[V, THETA] = -skew(v1 - v0 - g * dt) @ C0.T
    out[P_, THETA] = -skew(p1 - p0 - v0 * dt - 0.5 * g * dt * dt) @ C0.T
    out[V, V] = np.eye(3)
    out[P_, P_] = np.eye(3)
    out[P_, V] = dt * np.eye(3)
    return out


def fej_transition(Phi, first_estimate_k, estimate_k1, g_G, dt: float) -> np.ndarray:
    """FEJ ``Φ_{k+1,k}`` (15, 15): the closed form at the first estimate of the start state.

    Parameters
    ----------
    Phi : array_like, shape (15, 15)
        The propagator's ``Φ`` over the interval (its bias columns are kept).
    first_estimate_k : eskf.state.NominalState
        First estimate of the IMU state at ``t_k``: ``x̂_{k|k-1}``, the propagated value before
        the update at ``t_k`` (store it when propagating; the update must not change it).
    estimate_k1 : eskf.state.NominalState
        Propagated estimate at ``t_{k+1}`` (``x̂_{k+1|k}``; it becomes the next first estimate).
    g_G : array_like (3,) or eskf.frames.FrameModel
    dt : float
        Interval [s].

    Notes
    -----
    Measurement hooks must use Jacobians at first estimates too (module docstring); with both,
    ``Φ N_k = N_{k+1}`` and ``H_k N_k = 0`` hold with ``N_k = nullspace(first_estimate_k, …)``.
    """
    return closed_form_transition(first_estimate_k, estimate_k1, g_G, dt, Phi=Phi)


def oc_transition(Phi, null_state_k, state_k1, g_G) -> np.ndarray:
    """OC-EKF ``Φ_{k+1,k}``: ``Phi`` minimally modified so that ``Φ N_k = N_{k+1}``.

    ``Φ_θθ ← Ĉ_{k+1} Ĉ_nullᵀ``; for the v and p rows, ``A = Φ[r, θ]`` becomes
    ``A − (A u − w) uᵀ/(uᵀu)`` with ``u = N_θ,k`` and ``w = N_r,k+1 − Σ_{c≠θ} Φ[r, c] N_c,k`` (the
    smallest change of ``A`` in Frobenius norm, msckf_vio / Hesch et al. 2014). The translation
    directions are preserved by any ``Φ`` of a non-rotating frame with constant gravity.

    Parameters
    ----------
    Phi : array_like, shape (15, 15)
        ``Φ`` from the current estimates (e.g. ``PropagationResult.Phi``).
    null_state_k : eskf.state.NominalState
        Stored null state at ``t_k``: the propagated ``x̂_{k|k-1}`` (not the updated one).
    state_k1 : eskf.state.NominalState
        Propagated state at ``t_{k+1}``; store it as the next null state.
    g_G : array_like (3,) or eskf.frames.FrameModel
    """
    g = _gravity_of(g_G)
    out = _phi(Phi)
    N0 = nullspace(null_state_k, g)[:, 3]
    N1 = nullspace(state_k1, g)[:, 3]
    u = N0[THETA]
    out[THETA, THETA] = quat_to_rot(state_k1.q) @ quat_to_rot(null_state_k.q).T
    uu = float(u @ u)
    for r in (THETA, V, P_):
        if r == THETA:
            continue
        others = np.r_[BG.start : BG.stop, V.start : V.stop, BA.start : BA.stop, P_.start : P_.stop]
        w = N1[r] - out[r][:, others] @ N0[others]
        A = out[r, THETA]
        out[r, THETA] = A - np.outer(A @ u - w, u) / uu
    return out


def oc_measurement_jacobian(H_pose, q_null, p_null, p_f, g_G):
    """OC-EKF measurement Jacobian of one landmark observation (msckf_vio style).

    Parameters
    ----------
    H_pose : array_like, shape (m, 6)
        Jacobian w.r.t. the observing pose error ``[δθ, p̃]`` (a clone or the IMU's θ, p).
    q_null, p_null : array_like (4,), (3,)
        Null (first) estimate of that pose: JPL ``q_IG`` and ``p_G`` [m].
    p_f : array_like, shape (3,)
        Landmark position [m] (current estimate for MSCKF features; for SLAM landmarks kept in
        the state, its first estimate).
    g_G : array_like (3,) or eskf.frames.FrameModel

    Returns
    -------
    H_pose_oc : ndarray, shape (m, 6)
        ``H − H u (uᵀu)⁻¹ uᵀ``, ``u = [C(q_null) g; ⌊(p_f − p_null)×⌋ g]``.
    H_f : ndarray, shape (m, 3)
        ``−H_pose_oc[:, 3:6]`` (so that a global translation is unobservable).
    """
    g = _gravity_of(g_G)
    H = np.asarray(H_pose, dtype=float)
    if H.ndim != 2 or H.shape[1] != 6:
        raise ArgumentError(f"H_pose must have shape (m, 6), got {H.shape}")
    u = np.concatenate([quat_to_rot(np.asarray(q_null, float)) @ g,
                        skew(np.asarray(p_f, float) - np.asarray(p_null, float)) @ g])
    H_oc = H - np.outer(H @ u, u) / float(u @ u)
    return H_oc, -H_oc[:, 3:6].copy()


#: Linearisation points of a propagation (:class:`eskf.filter.Filter` and
#: :meth:`eskf.propagator.Propagator.propagate` take them as ``linearization=``).
LINEARIZATIONS = ("standard", "fej", "oc")


def linearized_transition(linearization: str, Phi, first_estimate_k, estimate_k1, g_G, dt: float) -> np.ndarray:
    """The IMU transition over one propagation at the chosen linearisation point.

    Parameters
    ----------
    linearization : {"standard", "fej", "oc"}
        ``"standard"``: ``Phi`` as it is; ``"fej"``: :func:`fej_transition`; ``"oc"``:
        :func:`oc_transition` (null state ``first_estimate_k``).
    Phi : array_like (15, 15)
        Transition of the call at the current estimates.
    first_estimate_k : NominalState
        First estimate of the state at the start of the call (the propagated value before any update).
    estimate_k1 : NominalState
        Propagated estimate at the end of the call.
    g_G : array_like (3,) or frame model
        Gravity [m/s²] (a non-rotating, constant-gravity frame).
    dt : float
        Span of the call [s].

    Returns
    -------
    ndarray (15, 15)
    """
    if linearization == "standard":
        return _phi(Phi)
    if linearization == "fej":
        return fej_transition(Phi, first_estimate_k, estimate_k1, g_G, dt)
    if linearization == "oc":
        return oc_transition(Phi, first_estimate_k, estimate_k1, g_G)
    raise ArgumentError(f"linearization must be one of {LINEARIZATIONS}, got {linearization!r}")
