r"""Propagation of the VIO state beyond the default path (used by :class:`eskf.filter.Filter`).

The default propagation (no IMU intrinsics in the state, ``linearization="standard"``) is the
propagator's in-place call: ``Φ`` accumulated over the call and applied once to the IMU rows of
the whole covariance array, which covers every variable and clone. Two cases need more, and both
end in :func:`apply_imu_transition`:

* **FEJ / OC** (``linearization="fej"|"oc"``): the propagator is called on the 15×15 IMU block only
  (nominal state, ``Φ``, ``Qd``); ``Φ`` is replaced by :func:`eskf.consistency.fej_transition` or
  :func:`~eskf.consistency.oc_transition` of the IMU first estimate at the start of the call, and
  ``P ← Φ' P Φ'ᵀ + Qd`` is applied to the IMU rows. ``Qd`` is the propagator's (accumulated with
  the standard ``Φ`` of each step; the difference is second order in the first-estimate error
  times the noise, and OpenVINS' FEJ likewise changes only the first step of a call);
* **IMU intrinsics** in the state (:class:`eskf.variables.ImuIntrinsicsVar`):
  :func:`propagate_with_intrinsics` integrates the nominal state with the corrected samples
  (``ω_I``, ``â_I`` of :meth:`eskf.imu_intrinsics.ImuIntrinsics.correct``) and accumulates the
  augmented ``Φ`` (39, 39) and ``Qd`` over the call, F averaged over each interval's ends as the
  propagator does: ``Φ_xx`` and ``Qd`` by the propagator's ``discretization`` / ``phi`` of the
  15-state block (the intrinsics are not driven by noise and do not change ``Qd``), ``Φ_xι =
  ∫₀^dt e^{F s} ds F_ι`` by its series. This is a numpy loop per IMU interval (measured with
  ``scripts/bench_vio_state.py``: see the numbers there and in docs/vio-state.md), against ~1 µs
  per sample for the compiled default path.

``apply_imu_transition`` writes only the IMU rows and columns: with ``S = [IMU, ι]`` (ι the
intrinsics rows, whose rows of ``Φ`` are ``[0, I]`` and of ``Qd`` zero)::

    P[I, :] ← Φ_xx P[I, :] + Φ_xι P[ι, :]
    P[I, I] ← (Φ_xx P[I, :] + Φ_xι P[ι, :])[:, S] Φ[I, S]ᵀ + Qd_xx

every other block (variables, clones, their cross-covariances) is untouched.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .imu_intrinsics import INTRINSICS_DIM, intrinsics_jacobians
from .integrators import integrate_step
from .state import IMU_DIM, NominalState

__all__ = ["apply_imu_transition", "propagate_with_intrinsics"]


class _HeldIntrinsics:
    """An :class:`~eskf.imu_intrinsics.ImuIntrinsics` with its rotations and products formed once
    (they are constant over a call; the value type recomputes ``C(q_R)`` on every access)."""

    __slots__ = ("model", "Dw", "Da", "q_R", "Tg", "R_IA", "R_IW", "_Ma", "_Mw")

    def __init__(self, intr):
        self.model, self.Dw, self.Da, self.q_R, self.Tg = intr.model, intr.Dw, intr.Da, intr.q_R, intr.Tg
        self.R_IA, self.R_IW = intr.R_IA, intr.R_IW
        self._Ma = self.R_IA @ self.Da
        self._Mw = self.R_IW @ self.Dw

    def correct(self, omega_m, accel_m, bg, ba):
        a_I = self._Ma @ (accel_m - ba)
        return self._Mw @ (omega_m - self.Tg @ a_I - bg), a_I


def _integral_expm(F: np.ndarray, dt: float, terms: int = 8) -> np.ndarray:
    """``∫₀^dt e^{F s} ds = Σ_{k≥1} F^{k−1} dt^k / k!`` (Horner), for ``‖F dt‖ ≪ 1``."""
    n = F.shape[0]
    S = np.eye(n) * (dt / terms)
    for k in range(terms - 1, 0, -1):
        S = (np.eye(n) + F @ S) * (dt / k)
    return S


def apply_imu_transition(A: np.ndarray, Phi_xx, Qd_xx, Phi_xi=None, iota=None) -> None:
    """Apply an IMU transition to the covariance array ``A`` (N, N) in place (module docstring).

    Parameters
    ----------
    A : ndarray (N, N)
        Symmetric; the IMU block at ``0:15``.
    Phi_xx, Qd_xx : ndarray (15, 15)
    Phi_xi : ndarray (15, d), optional
        IMU rows of ``Φ`` on the intrinsics columns.
    iota : int, optional
        Physical start of the intrinsics block (``d`` rows), with ``Phi_xi``.
    """
    rows = Phi_xx @ A[:IMU_DIM]
    if Phi_xi is not None:
        d = Phi_xi.shape[1]
        rows += Phi_xi @ A[iota:iota + d]
        Pii = rows[:, :IMU_DIM] @ Phi_xx.T + rows[:, iota:iota + d] @ Phi_xi.T + Qd_xx
    else:
        Pii = rows[:, :IMU_DIM] @ Phi_xx.T + Qd_xx
    rows[:, :IMU_DIM] = 0.5 * (Pii + Pii.T)
    A[:IMU_DIM] = rows
    A[:, :IMU_DIM] = rows.T


def propagate_with_intrinsics(propagator, state: NominalState, intr, t, omega_m, accel_m, t_end,
                              extrapolation_limit=None, augmented: bool = True):
    """Nominal state, ``Φ`` and ``Qd`` over one call with IMU intrinsics (numpy, per interval).

    Parameters
    ----------
    propagator : eskf.propagator.Propagator
        Frame, noise, integrator, discretisation and sample model.
    state : NominalState
        At ``state.t``.
    intr : eskf.imu_intrinsics.ImuIntrinsics
        Estimate (held over the call).
    t, omega_m, accel_m : ndarray (N,), (N, 3), (N, 3)
        Raw samples covering ``[state.t, t_end]`` with the stencil.
    t_end : float
    augmented : bool
        ``True``: ``Φ``, ``Qd`` of the augmented error ``[δx (15), δι (24)]`` (39, 39); ``False``:
        the intrinsics are held fixed (not in the state) and only the IMU block is returned.

    Returns
    -------
    state1 : NominalState
    Phi : ndarray (15 + 24, 15 + 24) or (15, 15)
    Qd : ndarray, same shape (ι rows and columns zero)
    info : tuple
        ``(n_used, n_steps, n_dup, n_gaps, max_dt)`` as in :class:`~eskf.propagator.PropagationResult`.
    """
    from .discretize import discretize

    tau, U0, Um, U1, n_used, n_dup, n_gaps, max_dt = propagator._prepare(
        state.t, t_end, t, omega_m, accel_m, extrapolation_limit)
    frame = propagator.frame
    Qc = propagator.noise.Qc
    intr = _HeldIntrinsics(intr)
    n = IMU_DIM + (INTRINSICS_DIM if augmented else 0)
    q = np.array(state.q, dtype=float)
    v = np.array(state.v, dtype=float)
    p = np.array(state.p, dtype=float)
    bg, ba = np.asarray(state.bg), np.asarray(state.ba)
    Phi_acc = np.eye(n)
    Q_x = np.zeros((IMU_DIM, IMU_DIM))

    def corrected(u):  # raw (6,) -> [ω_I + b_g, â_I + b_a]: integrate_step subtracts the biases
        w_I, a_I = intr.correct(u[:3], u[3:], bg, ba)
        return w_I + bg, a_I + ba

    def jac(q, v, p, u):
        return intrinsics_jacobians(frame, SimpleNamespace(q=q, v=v, p=p, bg=bg, ba=ba), u[:3], u[3:], intr)

    F0 = Fi0 = G0 = None
    for k in range(tau.shape[0] - 1):
        dt = tau[k + 1] - tau[k]
        if F0 is None or propagator.sample_model == "hold":
            F0, Fi0, G0 = jac(q, v, p, U0[k])
        w0, a0 = corrected(U0[k])
        wm, am = corrected(Um[k])
        w1, a1 = corrected(U1[k])
        q, v, p = integrate_step(frame, q, v, p, bg, ba, w0, a0, wm, am, w1, a1, dt, propagator.integrator)
        F1, Fi1, G1 = jac(q, v, p, U1[k])
        F = 0.5 * (F0 + F1)
        Phi_x, Qd = discretize(F, 0.5 * (G0 + G1), Qc, dt, propagator.discretization, propagator.phi)
        Phi = np.eye(n)
        Phi[:IMU_DIM, :IMU_DIM] = Phi_x
        if augmented:  # Φ_xι = ∫₀^dt e^{Fs} ds F_ι (series; ‖F dt‖ ≪ 1, 8 terms: round-off)
            Phi[:IMU_DIM, IMU_DIM:] = _integral_expm(F, dt) @ (0.5 * (Fi0 + Fi1))
        Phi_acc = Phi @ Phi_acc
        Q_x = Phi_x @ Q_x @ Phi_x.T + Qd  # Q has zero ι rows: Φ Q Φᵀ only needs Φ_xx
        F0, Fi0, G0 = F1, Fi1, G1
    Q_acc = np.zeros((n, n))
    Q_acc[:IMU_DIM, :IMU_DIM] = 0.5 * (Q_x + Q_x.T)
    state1 = NominalState(q=q, bg=state.bg, v=v, ba=state.ba, p=p, t=float(tau[-1]))
    return state1, Phi_acc, Q_acc, (n_used, tau.shape[0] - 1, n_dup, n_gaps, max_dt)
