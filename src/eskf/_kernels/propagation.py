r"""Compiled propagation kernel (numba), used by :class:`eskf.propagator.Propagator` when
``backend`` is ``"auto"`` (numba importable) or ``"numba"``.

This module imports numba at import time; :mod:`eskf.propagator` imports it lazily, the first
time a fast propagation is requested, so ``import eskf`` never loads numba.

What the kernel computes (the same as the reference loop ``Propagator._run``)
-------------------------------------------------------------------------------
Per interval: integrate the nominal state (``euler``, ``midpoint``, ``trapezoid`` or ``rk4``, same
formulas and inputs at start / middle / end as :mod:`eskf.integrators`), form ``F̄ = (F₀ + F₁)/2``,
``Ḡ = (G₀ + G₁)/2``, discretise them *exactly* (Van Loan) without a 30×30 ``expm``, update
``P_II ← Φ P_II Φᵀ + Qd`` and ``Φ_acc ← Φ Φ_acc`` (no BLAS call in the kernel, so no threading
pitfall). :func:`run_kernel` (plain Python, so each compiled path is compiled or loaded only when
first used) dispatches to one of two compiled loops:

**Closed form, ``_run_local``** — non-rotating frame, constant gravity, ``phi="expm"``, isotropic
gyro and gyro-bias densities (the defaults: about 0.4 µs per sample on the development
machine, ~10× the generic loop). With ``A = −⌊w̄×⌋`` and ``J_k`` the k-fold integrals of ``e^{As}``
(each ``c₀I + c₁A + c₂A²``, scalar coefficients from tabulated power series in ``−|w̄|²h²``, exact
to rounding and free of the cancellation of ``h − sin(θ)/|w̄|``-type closed forms):
``Φθθ = J₀, Φθbg = −J₁, Φvθ = B J₁, Φvbg = −B J₂, Φvba = D h, Φpθ = B J₂, Φpbg = −B J₃,
Φpv = h I, Φpba = D h²/2``; ``Qd`` in closed form from ``∫ J_a J_bᵀ ds`` (a few Gram products of
B, B⌊w̄×⌋ and D). Intervals with ``|w̄|Δt > 2`` are split into equal sub-steps of the same F̄.
``P`` is updated by two block-sparse row passes over a flat 16-column padded copy (one
vectorised column loop for the θ rows, one for the v and p rows) and a transpose; ``Φ_acc`` is kept
as its non-trivial blocks (the product keeps Φ's pattern). The per-step functions are inlined into
the step loop (a numba call passing eight or more arrays costs ~15% of a step): most by LLVM
(``forceinline=True``: compiled once, marked ``alwaysinline``), the P update (``_local_update``,
``_phi_rows``, ``_acc_update``) by numba (``inline="always"``), whose vectorised column loops run
~10% slower when LLVM optimises them apart from the step loop. numba's own inlining copies and
re-types the callee at every call site, which made the cold compile of the whole kernel that way
take ~1.6x as long. See the comment block above ``_series_tables`` for the derivation, and
tests/test_fast_path.py for the checks against scipy's Van Loan and against the generic loop.

**Generic series, ``_run_generic``** — every other supported case (ECEF/rotating frames, WGS-84
gravitation, ``phi="taylorN"``, per-axis gyro densities):

* the error state is split into the dynamic part ``x = [δθ, ṽ, p̃]`` (9) and the biases
  ``b = [b̃_g, b̃_a]`` (6, constant); ``F̄ = [[X, Y], [0, 0]]``, so
  ``Φ = [[e^{XΔt}, Ψ Y], [0, I]]`` with ``Ψ = ∫₀^Δt e^{Xs} ds``; both come from one power
  series of ``XΔt`` (9×9, block structure: the θ rows only see θ), truncated adaptively when a
  term falls below 1e-17;
* ``Qd`` by the series ``Σₙ Qₙ Δt^{n+1}/(n+1)!``, ``Q₀ = Ḡ Qc Ḡᵀ``, ``Q_{n+1} = F̄Qₙ + QₙF̄ᵀ``,
  split the same way (the bias rows/columns close in terms of ``Ψ₂ = ∫∫ e^{Xs}``), truncated when
  a term falls below 1e-17 of the sum;
* for large ``‖XΔt‖`` (> 0.5, e.g. dt = 0.1 s with fast rotation) scaling and squaring:
  the step is split into 2^s sub-steps and recombined (``Qd ← Qd + Φ Qd Φᵀ``, ``Φ ← Φ²``);
* ``P_II`` and ``Φ_acc`` with explicit loops over the non-zero columns of Φ.

``phi="taylorN"`` is supported (Φ truncated at order N, Qd still Van Loan, as the reference).
Gravity: constant vectors and :class:`eskf.earth.Wgs84Gravitation` (gradient by complex step,
like the reference). Everything else — the ``quat0``/``quat1`` integrators, the
``trapezoid``/``taylor3``/``phi_q_phi``/``simple`` discretisations, other gravity models or a
non-diagonal ``Qc`` — falls back to the reference loop (see :func:`supported`).

Compilation cache (``cache=True``): with an editable install the compiled code is stored in
``src/eskf/__pycache__`` (``*.nbi``/``*.nbc``); with a wheel in ``site-packages/eskf/__pycache__``
when writable, else numba falls back to a per-user cache directory. ``NUMBA_CACHE_DIR`` overrides
both (checked: a fresh directory is filled on the first run and reused by the next process).
What a cold compile costs (``scripts/bench_cold_start.py``) is numba's typing and lowering more
than LLVM (``NUMBA_OPT=0`` saves ~15%), so the kernels avoid what multiplies it: numba-level
inlining at several call sites, literal arguments (a block index passed as a constant compiles
one specialisation per value: the helpers take views instead), arrays assigned to slices (numba
then compiles its shape-mismatch message formatting, seconds of string code: element loops
instead), and generic-frame code in the local kernel (``_step_local``, ``_jac_rot``). Loading the
cache takes ~0.25–0.35 s.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..earth import ConstantGravity, Wgs84Gravitation

__all__ = ["supported", "frame_params", "run_kernel", "predict_kernel", "INTEGRATOR_IDS"]

INTEGRATOR_IDS = {"euler": 0, "midpoint": 1, "trapezoid": 2, "rk4": 3}

_PHI_TOL = 1e-17
_QD_TOL = 1e-17
_MAX_TERMS = 40
_SCALE_NORM = 0.5
# contraction/reassociation only: no 'nnan'/'ninf' (NaNs must propagate to the health check)
_FM = {"contract", "reassoc", "nsz", "arcp"}


def frame_params(frame):
    """``(omega_G (3,), rotating, gmode, gvec (3,), gpar (3,))`` or ``None`` if unsupported."""
    grav = frame.gravity
    omega_G = np.array(frame.omega_G, dtype=float)
    rotating = bool(np.any(omega_G != 0.0))
    if type(grav) is ConstantGravity:
        return omega_G, rotating, 0, np.array(grav.vector, dtype=float), np.zeros(3)
    if type(grav) is Wgs84Gravitation:
        return omega_G, rotating, 1, np.zeros(3), np.array([grav.gm, grav.a, grav.j2], dtype=float)
    return None


def supported(prop) -> str | None:
    """``None`` if the kernel handles this propagator's options, else the reason it does not."""
    if prop.integrator not in INTEGRATOR_IDS:
        return f"integrator {prop.integrator!r}"
    if prop.discretization != "van_loan":
        return f"discretization {prop.discretization!r}"
    Qc = np.asarray(prop._Qc)
    if np.count_nonzero(Qc - np.diag(np.diag(Qc))):
        return "non-diagonal Qc"
    if frame_params(prop.frame) is None:
        return f"gravity model {type(prop.frame.gravity).__name__}"
    return None


# ----------------------------------------------------------------------------- frame model
@njit(cache=True, fastmath=_FM, forceinline=True)
def _rot(q, C):
    x, y, z, w = q[0], q[1], q[2], q[3]
    d = 2.0 * w * w - 1.0
    C[0, 0] = d + 2.0 * x * x
    C[0, 1] = 2.0 * w * z + 2.0 * x * y
    C[0, 2] = -2.0 * w * y + 2.0 * x * z
    C[1, 0] = -2.0 * w * z + 2.0 * y * x
    C[1, 1] = d + 2.0 * y * y
    C[1, 2] = 2.0 * w * x + 2.0 * y * z
    C[2, 0] = 2.0 * w * y + 2.0 * z * x
    C[2, 1] = -2.0 * w * x + 2.0 * z * y
    C[2, 2] = d + 2.0 * z * z


@njit(cache=True, fastmath=_FM)
def _wgs_at(x, y, z, gm, a, j2):
    r2 = x * x + y * y + z * z
    r = np.sqrt(r2)
    k = -gm / (r2 * r)
    c = 1.5 * j2 * a * a / r2
    zz = z * z / r2
    fxy = k * (1.0 + c * (1.0 - 5.0 * zz))
    fz = k * (1.0 + c * (3.0 - 5.0 * zz))
    return fxy * x, fxy * y, fz * z


@njit(cache=True, fastmath=_FM)
def _gravity(p, gmode, gvec, gpar, g):
    if gmode == 0:
        g[0], g[1], g[2] = gvec[0], gvec[1], gvec[2]
    else:
        g[0], g[1], g[2] = _wgs_at(p[0], p[1], p[2], gpar[0], gpar[1], gpar[2])


@njit(cache=True, fastmath=_FM)
def _gravity_gradient(p, gpar, J):
    """∂g/∂p by complex step (h = 1e-20 |p|), as :meth:`Wgs84Gravitation.gradient`."""
    nrm = np.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
    h = 1e-20 * max(nrm, 1.0)
    for j in range(3):
        x = complex(p[0], 0.0)
        y = complex(p[1], 0.0)
        z = complex(p[2], 0.0)
        if j == 0:
            x = complex(p[0], h)
        elif j == 1:
            y = complex(p[1], h)
        else:
            z = complex(p[2], h)
        gx, gy, gz = _wgs_at(x, y, z, gpar[0], gpar[1], gpar[2])
        J[0, j] = gx.imag / h
        J[1, j] = gy.imag / h
        J[2, j] = gz.imag / h


@njit(cache=True, fastmath=_FM)
def _deriv(q, v, p, bg, ba, w, a, wG, rotating, gmode, gvec, gpar, C, g, dq, dv):
    """q̇ = ½Ω(ω̂)q and v̇ (frames.FrameModel.nominal_derivative)."""
    _rot(q, C)
    w0 = w[0] - bg[0]
    w1 = w[1] - bg[1]
    w2 = w[2] - bg[2]
    a0 = a[0] - ba[0]
    a1 = a[1] - ba[1]
    a2 = a[2] - ba[2]
    _gravity(p, gmode, gvec, gpar, g)
    for i in range(3):
        dv[i] = C[0, i] * a0 + C[1, i] * a1 + C[2, i] * a2 + g[i]
    if rotating:
        w0 -= C[0, 0] * wG[0] + C[0, 1] * wG[1] + C[0, 2] * wG[2]
        w1 -= C[1, 0] * wG[0] + C[1, 1] * wG[1] + C[1, 2] * wG[2]
        w2 -= C[2, 0] * wG[0] + C[2, 1] * wG[1] + C[2, 2] * wG[2]
        # -2 ωG×v - ωG×(ωG×p)
        cx = wG[1] * p[2] - wG[2] * p[1]
        cy = wG[2] * p[0] - wG[0] * p[2]
        cz = wG[0] * p[1] - wG[1] * p[0]
        dv[0] -= 2.0 * (wG[1] * v[2] - wG[2] * v[1]) + (wG[1] * cz - wG[2] * cy)
        dv[1] -= 2.0 * (wG[2] * v[0] - wG[0] * v[2]) + (wG[2] * cx - wG[0] * cz)
        dv[2] -= 2.0 * (wG[0] * v[1] - wG[1] * v[0]) + (wG[0] * cy - wG[1] * cx)
    x, y, z, s = q[0], q[1], q[2], q[3]
    # Ω(w) q = [-w×qv + w q4 ; -w·qv]
    dq[0] = 0.5 * (-(w1 * z - w2 * y) + w0 * s)
    dq[1] = 0.5 * (-(w2 * x - w0 * z) + w1 * s)
    dq[2] = 0.5 * (-(w0 * y - w1 * x) + w2 * s)
    dq[3] = -0.5 * (w0 * x + w1 * y + w2 * z)


@njit(cache=True, fastmath=_FM)
def _step(q, v, p, bg, ba, u0, um, u1, dt, method, wG, rotating, gmode, gvec, gpar, wk):
    """One nominal step in place (integrators.integrate_step); wk: (16, 4) scratch."""
    C = wk[0:3, 0:3]
    g = wk[3, 0:3]
    k1q, k2q, k3q, k4q = wk[4], wk[5], wk[6], wk[7]
    k1v, k2v, k3v, k4v = wk[8, 0:3], wk[9, 0:3], wk[10, 0:3], wk[11, 0:3]
    qs = wk[12]
    vs = wk[13, 0:3]
    ps = wk[14, 0:3]
    w0, a0 = u0[0:3], u0[3:6]
    wm, am = um[0:3], um[3:6]
    w1, a1 = u1[0:3], u1[3:6]
    _deriv(q, v, p, bg, ba, w0, a0, wG, rotating, gmode, gvec, gpar, C, g, k1q, k1v)
    if method == 3:
        h = 0.5 * dt
        for i in range(4):
            qs[i] = q[i] + h * k1q[i]
        for i in range(3):
            vs[i] = v[i] + h * k1v[i]
            ps[i] = p[i] + h * v[i]
        _deriv(qs, vs, ps, bg, ba, wm, am, wG, rotating, gmode, gvec, gpar, C, g, k2q, k2v)
        # k2p = vs (k1 velocity stage)
        k2p0, k2p1, k2p2 = vs[0], vs[1], vs[2]
        for i in range(4):
            qs[i] = q[i] + h * k2q[i]
        for i in range(3):
            ps[i] = p[i] + h * vs[i]
        for i in range(3):
            vs[i] = v[i] + h * k2v[i]
        _deriv(qs, vs, ps, bg, ba, wm, am, wG, rotating, gmode, gvec, gpar, C, g, k3q, k3v)
        k3p0, k3p1, k3p2 = vs[0], vs[1], vs[2]
        for i in range(4):
            qs[i] = q[i] + dt * k3q[i]
        ps[0] = p[0] + dt * k3p0
        ps[1] = p[1] + dt * k3p1
        ps[2] = p[2] + dt * k3p2
        for i in range(3):
            vs[i] = v[i] + dt * k3v[i]
        _deriv(qs, vs, ps, bg, ba, w1, a1, wG, rotating, gmode, gvec, gpar, C, g, k4q, k4v)
        s = dt / 6.0
        k4p = (vs[0], vs[1], vs[2])
        k2p = (k2p0, k2p1, k2p2)
        k3p = (k3p0, k3p1, k3p2)
        for i in range(4):
            q[i] = q[i] + s * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i])
        for i in range(3):
            pi = p[i] + s * (v[i] + 2.0 * k2p[i] + 2.0 * k3p[i] + k4p[i])
            v[i] = v[i] + s * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i])
            p[i] = pi
    elif method == 0:
        for i in range(4):
            q[i] = q[i] + dt * k1q[i]
        for i in range(3):
            p[i] = p[i] + dt * v[i]
            v[i] = v[i] + dt * k1v[i]
    elif method == 1:
        h = 0.5 * dt
        for i in range(4):
            qs[i] = q[i] + h * k1q[i]
        for i in range(3):
            vs[i] = v[i] + h * k1v[i]
            ps[i] = p[i] + h * v[i]
        _deriv(qs, vs, ps, bg, ba, wm, am, wG, rotating, gmode, gvec, gpar, C, g, k2q, k2v)
        for i in range(4):
            q[i] = q[i] + dt * k2q[i]
        for i in range(3):
            p[i] = p[i] + dt * vs[i]
            v[i] = v[i] + dt * k2v[i]
    else:  # trapezoid (Heun)
        for i in range(4):
            qs[i] = q[i] + dt * k1q[i]
        for i in range(3):
            vs[i] = v[i] + dt * k1v[i]
            ps[i] = p[i] + dt * v[i]
        _deriv(qs, vs, ps, bg, ba, w1, a1, wG, rotating, gmode, gvec, gpar, C, g, k2q, k2v)
        h = 0.5 * dt
        for i in range(4):
            q[i] = q[i] + h * (k1q[i] + k2q[i])
        for i in range(3):
            p[i] = p[i] + h * (v[i] + vs[i])
            v[i] = v[i] + h * (k1v[i] + k2v[i])
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] = q[i] / n


@njit(cache=True, fastmath=_FM, forceinline=True)
def _jac(q, p, bg, ba, u, gmode, gpar, C, M, CT, GR):
    """Varying blocks of F, G at one node: M = Cᵀ⌊(a−b_a)×⌋, CT = Cᵀ, GR = ∂g/∂p."""
    _jac_rot(q, ba, u, C, M, CT)
    if gmode == 1:
        _gravity_gradient(p, gpar, GR)


@njit(cache=True, fastmath=_FM, forceinline=True)
def _jac_rot(q, ba, u, C, M, CT):
    """The blocks of F, G that vary in a local frame: M = Cᵀ⌊(a−b_a)×⌋, CT = Cᵀ (C = C(q) on exit).

    Separate from :func:`_jac` so that the local-frame kernel does not compile the gravity gradient.
    """
    _rot(q, C)
    a0 = u[3] - ba[0]
    a1 = u[4] - ba[1]
    a2 = u[5] - ba[2]
    for i in range(3):
        CT[i, 0] = C[0, i]
        CT[i, 1] = C[1, i]
        CT[i, 2] = C[2, i]
    for i in range(3):
        # row i of Cᵀ times skew(a): [c1*a2 - c2*a1, c2*a0 - c0*a2, c0*a1 - c1*a0]
        c0, c1, c2 = CT[i, 0], CT[i, 1], CT[i, 2]
        M[i, 0] = c1 * a2 - c2 * a1
        M[i, 1] = c2 * a0 - c0 * a2
        M[i, 2] = c0 * a1 - c1 * a0


# --------------------------------------------------------------------- discretisation
_XI = (0, 1, 2, 6, 7, 8, 12, 13, 14)


@njit(cache=True, fastmath=_FM)
def _series(Xd, nz, nnz, Dbar, qc, h, phi_order, Phi, Qd, w9):
    """Φ (15×15) and Qd (15×15) of the interval from Xd = X h (9×9) and D̄ (= F̄[v, b_a])."""
    T = w9[0]
    Tn = w9[1]
    Phx = w9[2]
    Psi = w9[3]
    Psi2 = w9[4]
    S = w9[5]
    Sn = w9[6]
    V = w9[7]
    Vn = w9[8]
    Qx = w9[9]
    # --- Φ and Ψ from the powers T_k = Xd^k / k!
    for i in range(9):
        for j in range(9):
            T[i, j] = 0.0
        T[i, i] = 1.0
    for i in range(9):
        for j in range(9):
            Phx[i, j] = T[i, j]
            Psi[i, j] = T[i, j] * h
            Psi2[i, j] = T[i, j] * (0.5 * h * h)
    exact = phi_order <= 0
    # without Earth rate and gravity gradient, (Xd)^k for k >= 2 only has its θ columns
    local = nnz[3] == 3
    k = 1
    ncol = 9
    while k < _MAX_TERMS:
        amax = 0.0
        inv = 1.0 / k
        if local and k >= 2:
            ncol = 3
        for i in range(9):
            for j in range(ncol):
                Tn[i, j] = 0.0
            for m in range(nnz[i]):
                c = nz[i, m]
                f = Xd[i, c] * inv
                for j in range(ncol):
                    Tn[i, j] += f * T[c, j]
        if ncol == 3:
            for i in range(9):
                for j in range(3, 9):
                    Tn[i, j] = 0.0
        for i in range(9):
            for j in range(9):
                x = Tn[i, j]
                T[i, j] = x
                if abs(x) > amax:
                    amax = abs(x)
        f1 = h / (k + 1)
        f2 = h * h / ((k + 1) * (k + 2))
        use_phi = exact or k <= phi_order
        use_psi = exact or k <= phi_order - 1
        for i in range(9):
            for j in range(9):
                x = T[i, j]
                if use_phi:
                    Phx[i, j] += x
                if use_psi:
                    Psi[i, j] += x * f1
                Psi2[i, j] += x * f2
        if amax < _PHI_TOL and (exact or k >= phi_order):
            break
        k += 1
    # --- assemble Φ
    for i in range(15):
        for j in range(15):
            Phi[i, j] = 0.0
    for i in range(9):
        ii = _XI[i]
        for j in range(9):
            Phi[ii, _XI[j]] = Phx[i, j]
        for j in range(3):
            # Φ[x, b_g] = -Ψ[:, θ];  Φ[x, b_a] = Ψ[:, v] D̄
            Phi[ii, 3 + j] = -Psi[i, j]
            Phi[ii, 9 + j] = Psi[i, 3] * Dbar[0, j] + Psi[i, 4] * Dbar[1, j] + Psi[i, 5] * Dbar[2, j]
    for j in range(3):
        Phi[3 + j, 3 + j] = 1.0
        Phi[9 + j, 9 + j] = 1.0
    # --- Qd_xx by the series: Ŝ_{n+1} = (Xd Ŝ_n + (Xd Ŝ_n)ᵀ)/(n+2) + V̂_n + V̂_nᵀ
    for i in range(9):
        for j in range(9):
            S[i, j] = 0.0
            V[i, j] = 0.0
    for j in range(3):
        S[j, j] = qc[j] * h
    for i in range(3):
        for j in range(3):
            x = 0.0
            for m in range(3):
                x += Dbar[i, m] * qc[6 + m] * Dbar[j, m]
            S[3 + i, 3 + j] = x * h
    # V̂_1 = Q̃ h³/6 with Q̃ = Y Qbb Yᵀ = diag(q_bg, D̄ diag(q_ba) D̄ᵀ, 0) (bias random walks)
    h3 = h * h * h / 6.0
    for i in range(3):
        V[i, i] = qc[3 + i] * h3
        for j in range(3):
            x = 0.0
            for m in range(3):
                x += Dbar[i, m] * qc[9 + m] * Dbar[j, m]
            V[3 + i, 3 + j] = x * h3
    for i in range(9):
        for j in range(9):
            Qx[i, j] = S[i, j]
    qmax = 0.0
    for i in range(9):
        if abs(Qx[i, i]) > qmax:
            qmax = abs(Qx[i, i])
    n = 0
    have_v = True
    while n < _MAX_TERMS:
        inv = 1.0 / (n + 2)
        # Sn = Xd S
        for i in range(9):
            for j in range(9):
                Sn[i, j] = 0.0
            for m in range(nnz[i]):
                c = nz[i, m]
                f = Xd[i, c]
                for j in range(9):
                    Sn[i, j] += f * S[c, j]
        smax = 0.0
        for i in range(9):
            for j in range(i + 1):
                x = (Sn[i, j] + Sn[j, i]) * inv
                if n >= 1 and have_v:
                    x += V[i, j] + V[j, i]
                S[i, j] = x
                S[j, i] = x
                if abs(x) > smax:
                    smax = abs(x)
        for i in range(9):
            for j in range(9):
                Qx[i, j] += S[i, j]
        vmax = 0.0
        if n >= 1 and have_v:
            # V̂_{n+1} = Xd V̂_n / (n+3)
            invv = 1.0 / (n + 3)
            for i in range(9):
                for j in range(9):
                    Vn[i, j] = 0.0
                for m in range(nnz[i]):
                    c = nz[i, m]
                    f = Xd[i, c] * invv
                    for j in range(9):
                        Vn[i, j] += f * V[c, j]
            for i in range(9):
                for j in range(9):
                    x = Vn[i, j]
                    V[i, j] = x
                    if abs(x) > vmax:
                        vmax = abs(x)
            if vmax <= _QD_TOL * qmax:
                have_v = False
        for i in range(9):
            if abs(Qx[i, i]) > qmax:
                qmax = abs(Qx[i, i])
        if n >= 2 and smax <= _QD_TOL * qmax and (not have_v or vmax <= _QD_TOL * qmax):
            break
        n += 1
    # --- assemble Qd
    for i in range(15):
        for j in range(15):
            Qd[i, j] = 0.0
    for i in range(9):
        ii = _XI[i]
        for j in range(9):
            Qd[ii, _XI[j]] = Qx[i, j]
        for j in range(3):
            # Qd[x, b] = Ψ₂ Y Qbb: b_g column -Ψ₂[:, θ] q_bg, b_a column Ψ₂[:, v] D̄ q_ba
            xg = -Psi2[i, j] * qc[3 + j]
            xa = (Psi2[i, 3] * Dbar[0, j] + Psi2[i, 4] * Dbar[1, j] + Psi2[i, 5] * Dbar[2, j]) * qc[9 + j]
            Qd[ii, 3 + j] = xg
            Qd[3 + j, ii] = xg
            Qd[ii, 9 + j] = xa
            Qd[9 + j, ii] = xa
    for j in range(3):
        Qd[3 + j, 3 + j] = qc[3 + j] * h
        Qd[9 + j, 9 + j] = qc[9 + j] * h


@njit(cache=True, fastmath=_FM)
def _phi_x_phit(Phi, X, out):
    """out (15×15) = Φ X Φᵀ for 15×15 ``Phi`` and ``X``.

    Each product as ``Σ_k A[i, k] B[k, j]`` with a register accumulator over the fixed-length k loop,
    on rows padded to 16: the k loop unrolls and the j loop vectorises (row updates in memory,
    ``r[:] += f * s[:]``, ran ~3x slower, held back by aliasing checks).
    """
    wf = np.zeros(768)  # X, Φᵀ, T = Φ X (15×16 each, zero padded)
    A = wf[0:240].reshape(15, 16)
    PhiT = wf[256:496].reshape(15, 16)
    T = wf[512:752].reshape(15, 16)
    for i in range(15):
        for j in range(15):
            A[i, j] = X[i, j]
            PhiT[i, j] = Phi[j, i]
    for i in range(15):
        for j in range(16):
            acc = 0.0
            for k in range(15):
                acc += Phi[i, k] * A[k, j]
            T[i, j] = acc
    for i in range(15):
        for j in range(15):
            acc = 0.0
            for k in range(15):
                acc += T[i, k] * PhiT[k, j]
            out[i, j] = acc


@njit(cache=True, fastmath=_FM)
def _mm15(A, B, out):
    for i in range(15):
        for j in range(15):
            out[i, j] = 0.0
        for m in range(15):
            f = A[i, m]
            if f != 0.0:
                for j in range(15):
                    out[i, j] += f * B[m, j]


@njit(cache=True, fastmath=_FM)
def _discretize(Ab, Bb, Db, Kb, Wb, rotating, grad, qc, dt, phi_order, Phi, Qd, Xd, nz, nnz, w9, w15):
    """Build Xd from the averaged blocks and discretise (scaling and squaring if needed)."""
    # norm of X dt (max abs row sum over the 9 dynamic rows, plus the bias coupling)
    nrm = 0.0
    for i in range(3):
        r0 = 1.0 + abs(Ab[i, 0]) + abs(Ab[i, 1]) + abs(Ab[i, 2])
        r1 = abs(Bb[i, 0]) + abs(Bb[i, 1]) + abs(Bb[i, 2]) + abs(Db[i, 0]) + abs(Db[i, 1]) + abs(Db[i, 2])
        if rotating or grad:
            for j in range(3):
                r1 += abs(Kb[i, j]) + abs(Wb[i, j])
        nrm = max(nrm, r0, r1, 1.0)
    nrm *= dt
    s = 0
    while nrm > _SCALE_NORM and s < 60:
        nrm *= 0.5
        s += 1
    h = dt / (2.0**s)
    for i in range(9):
        for j in range(9):
            Xd[i, j] = 0.0
    for i in range(3):
        for j in range(3):
            Xd[i, j] = Ab[i, j] * h
            Xd[3 + i, j] = Bb[i, j] * h
            if rotating or grad:
                Xd[3 + i, 3 + j] = Wb[i, j] * h
                Xd[3 + i, 6 + j] = Kb[i, j] * h
        Xd[6 + i, 3 + i] = h
    _series(Xd, nz, nnz, Db, qc, h, phi_order if s == 0 else 0, Phi, Qd, w9)
    if s:
        T1 = w15[0]
        T2 = w15[1]
        for _ in range(s):
            # Qd ← Qd + Φ Qd Φᵀ ; Φ ← Φ Φ
            _phi_x_phit(Phi, Qd, T2)
            for i in range(15):
                for j in range(15):
                    Qd[i, j] += 0.5 * (T2[i, j] + T2[j, i])
            _mm15(Phi, Phi, T1)
            for i in range(15):
                for j in range(15):
                    Phi[i, j] = T1[i, j]
        if phi_order > 0:
            # Φ itself must be the order-N Taylor polynomial of F̄ dt: recompute at full dt
            Fd = w15[2]
            for i in range(15):
                for j in range(15):
                    Fd[i, j] = 0.0
            for i in range(9):
                for j in range(9):
                    Fd[_XI[i], _XI[j]] = Xd[i, j] * (2.0**s)
            for i in range(3):
                Fd[i, 3 + i] = -dt
                for j in range(3):
                    Fd[6 + i, 9 + j] = Db[i, j] * dt
            for i in range(15):
                for j in range(15):
                    T1[i, j] = 0.0
                    Phi[i, j] = 0.0
                T1[i, i] = 1.0
                Phi[i, i] = 1.0
            for k in range(1, phi_order + 1):
                _mm15(Fd, T1, T2)
                for i in range(15):
                    for j in range(15):
                        T1[i, j] = T2[i, j] / k
                        Phi[i, j] += T1[i, j]


@njit(cache=True, fastmath=_FM, forceinline=True)
def _record_state(hq, hv, hp, k, q, v, p):
    """Row k of the state history (element loops: an array assigned to a slice would compile
    numba's shape-mismatch error formatting, seconds of a cold compile)."""
    for i in range(4):
        hq[k, i] = q[i]
    for i in range(3):
        hv[k, i] = v[i]
        hp[k, i] = p[i]


# ---------------------------------------------------------------------- the batch loop
@njit(cache=True, fastmath=_FM)
def _rows_mul(Phi, rows_nz, rows_n, A, init, out):
    """out ← init + Φ A (init may be ``None``: zero), looping over the non-zero columns of Φ's rows."""
    for i in range(15):
        for j in range(15):
            out[i, j] = 0.0 if init is None else init[i, j]
        for m in range(rows_n[i]):
            c = rows_nz[i, m]
            f = Phi[i, c]
            for j in range(15):
                out[i, j] += f * A[c, j]


@njit(cache=True, fastmath=_FM)
def _sandwich(Phi, rows_nz, rows_n, P, Qd, T1, T2):
    """P ← sym(Φ P Φᵀ + Qd) with loops over the non-zero columns of each row of Φ."""
    _rows_mul(Phi, rows_nz, rows_n, P, None, T1)  # T1 = Φ P
    # T2 = T1ᵀ
    for i in range(15):
        for j in range(15):
            T2[i, j] = T1[j, i]
    _rows_mul(Phi, rows_nz, rows_n, T2, Qd, T1)  # T1 = Qd + Φ T2 (= Φ P Φᵀ + Qd)
    for i in range(15):
        for j in range(i + 1):
            x = 0.5 * (T1[i, j] + T1[j, i])
            P[i, j] = x
            P[j, i] = x


@njit(cache=True, fastmath=_FM)
def _acc(Phi, rows_nz, rows_n, A, T1):
    """A ← Φ A."""
    _rows_mul(Phi, rows_nz, rows_n, A, None, T1)
    for i in range(15):
        for j in range(15):
            A[i, j] = T1[i, j]


@njit(cache=True, fastmath=_FM)
def _run_generic(
    tau, U0, Um, U1, q, v, p, bg, ba, P, qc, wG, rotating, gmode, gvec, gpar,
    method, hold, phi_order, record, hq, hv, hp, hPd, hP,
):
    """The generic batch loop (any frame, gravity model, Φ order): arguments as :func:`run_kernel`."""
    grad = gmode == 1
    M = tau.shape[0]
    # non-zero pattern of the rows of Xd (9x9): θ rows see θ; v rows θ (+v, p if rotating/grad);
    # p rows see v
    nz = np.zeros((9, 9), dtype=np.int64)
    nnz = np.zeros(9, dtype=np.int64)
    for i in range(3):
        nnz[i] = 3
        for j in range(3):
            nz[i, j] = j
        if rotating or grad:
            nnz[3 + i] = 9
            for j in range(9):
                nz[3 + i, j] = j
        else:
            nnz[3 + i] = 3
            for j in range(3):
                nz[3 + i, j] = j
        nnz[6 + i] = 1
        nz[6 + i, 0] = 3 + i
    # non-zero columns of the rows of Φ (15x15)
    rows_nz = np.zeros((15, 15), dtype=np.int64)
    rows_n = np.zeros(15, dtype=np.int64)
    for i in range(15):
        if i < 3:
            for j in range(6):
                rows_nz[i, j] = j
            rows_n[i] = 6
        elif (3 <= i < 6) or (9 <= i < 12):
            rows_nz[i, 0] = i
            rows_n[i] = 1
        elif 6 <= i < 9 and not (rotating or grad):
            for j in range(12):
                rows_nz[i, j] = j
            rows_n[i] = 12
        else:
            for j in range(15):
                rows_nz[i, j] = j
            rows_n[i] = 15
    wk = np.zeros((16, 4))
    w9 = np.zeros((10, 9, 9))
    w15 = np.zeros((3, 15, 15))
    Xd = np.zeros((9, 9))
    Phi = np.zeros((15, 15))
    Qd = np.zeros((15, 15))
    T1 = np.zeros((15, 15))
    T2 = np.zeros((15, 15))
    Phi_acc = np.eye(15)
    C = np.zeros((3, 3))
    M0 = np.zeros((3, 3))
    CT0 = np.zeros((3, 3))
    GR0 = np.zeros((3, 3))
    M1 = np.zeros((3, 3))
    CT1 = np.zeros((3, 3))
    GR1 = np.zeros((3, 3))
    Ab = np.zeros((3, 3))
    Bb = np.zeros((3, 3))
    Db = np.zeros((3, 3))
    Kb = np.zeros((3, 3))
    Wb = np.zeros((3, 3))
    # constant blocks: W = -2⌊ωG×⌋, -⌊ωG×⌋²
    Wb[0, 1] = 2.0 * wG[2]
    Wb[0, 2] = -2.0 * wG[1]
    Wb[1, 0] = -2.0 * wG[2]
    Wb[1, 2] = 2.0 * wG[0]
    Wb[2, 0] = 2.0 * wG[1]
    Wb[2, 1] = -2.0 * wG[0]
    S2 = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            S2[i, j] = wG[i] * wG[j]
        S2[i, i] -= wG[0] * wG[0] + wG[1] * wG[1] + wG[2] * wG[2]
    if record:
        for i in range(4):
            hq[0, i] = q[i]
        for i in range(3):
            hv[0, i] = v[i]
            hp[0, i] = p[i]
        for i in range(15):
            hPd[0, i] = P[i, i]
        if record == 2:
            for i in range(15):
                for j in range(15):
                    hP[0, i, j] = P[i, j]
    have_f1 = False
    for k in range(M - 1):
        dt = tau[k + 1] - tau[k]
        u0 = U0[k]
        u1 = U1[k]
        if hold or not have_f1:
            _jac(q, p, bg, ba, u0, gmode, gpar, C, M0, CT0, GR0)
        else:
            for i in range(3):
                for j in range(3):
                    M0[i, j] = M1[i, j]
                    CT0[i, j] = CT1[i, j]
                    GR0[i, j] = GR1[i, j]
        _step(q, v, p, bg, ba, u0, Um[k], u1, dt, method, wG, rotating, gmode, gvec, gpar, wk)
        _jac(q, p, bg, ba, u1, gmode, gpar, C, M1, CT1, GR1)
        have_f1 = True
        # averaged blocks of F̄
        w0 = 0.5 * ((u0[0] - bg[0]) + (u1[0] - bg[0]))
        w1 = 0.5 * ((u0[1] - bg[1]) + (u1[1] - bg[1]))
        w2 = 0.5 * ((u0[2] - bg[2]) + (u1[2] - bg[2]))
        Ab[0, 1] = w2
        Ab[0, 2] = -w1
        Ab[1, 0] = -w2
        Ab[1, 2] = w0
        Ab[2, 0] = w1
        Ab[2, 1] = -w0
        for i in range(3):
            for j in range(3):
                Bb[i, j] = -0.5 * (M0[i, j] + M1[i, j])
                Db[i, j] = -0.5 * (CT0[i, j] + CT1[i, j])
                Kb[i, j] = -S2[i, j]
                if grad:
                    Kb[i, j] += 0.5 * (GR0[i, j] + GR1[i, j])
        _discretize(Ab, Bb, Db, Kb, Wb, rotating, grad, qc, dt, phi_order, Phi, Qd, Xd, nz, nnz, w9, w15)
        _sandwich(Phi, rows_nz, rows_n, P, Qd, T1, T2)
        _acc(Phi, rows_nz, rows_n, Phi_acc, T1)
        if record:
            _record_state(hq, hv, hp, k + 1, q, v, p)
            for i in range(15):
                hPd[k + 1, i] = P[i, i]
            if record == 2:
                for i in range(15):
                    for j in range(15):
                        hP[k + 1, i, j] = P[i, j]
    return Phi_acc


# ------------------------------------------------------------ local frame: closed-form Φ, Qd
# Without Earth rate and with constant gravity, F̄ = [[A, -I, 0, 0, 0], 0, [B, 0, 0, D, 0], 0,
# [0, 0, I, 0, 0]] (block rows θ, b_g, v, b_a, p) with A = -W, W = ⌊w̄×⌋. With the k-fold
# integrals J_k(s) = Σ_m A^m s^{m+k}/(m+k)! of e^{As} (J_0 = e^{As}), exactly:
#   Φθθ = J0, Φθbg = -J1, Φvθ = B J1, Φvbg = -B J2, Φvba = D h, Φpθ = B J2, Φpbg = -B J3,
#   Φpv = h I, Φpba = D h²/2, identity on the b_g, v, b_a, p diagonal blocks,
# and Qd = ∫₀^h Φ(s) Ḡ Qc Ḡᵀ Φ(s)ᵀ ds in closed form from M_ab = ∫₀^h J_a J_bᵀ ds (isotropic
# gyro and gyro-bias densities; the accelerometer terms are polynomials in s). Every J_k and
# M_ab is c0 I + c1 A + c2 A² (A³ = -|w̄|² A) with scalar power series in x = -|w̄|²h², whose
# rational coefficients are tabulated below (no cancellation for small |w̄|h, unlike the
# closed forms h - sin(θ)/|w̄| ...). Steps with |w̄|h > 2 are split into equal sub-steps of the
# same F̄ (Φ(h) = Φ(h/n)^n, Qd composes exactly).
_NMAX = 16
_XMAX = 4.0  # |w̄|²h² per (sub-)step: at most 12 terms, terms never exceed 2x the sum's scale
_PAIRS = ((0, 1), (0, 2), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3))
_NSER = 10 + 2 * len(_PAIRS)


def _series_tables():
    """co (_NMAX, 26): Taylor coefficients in x of the scalar series; xlim (_NMAX,): n terms suffice
    (first omitted term < 1e-17 of the leading one) when |x| < xlim[n]."""
    from fractions import Fraction
    from math import comb, factorial

    cols = []
    for a in range(5):  # J_a = h^a/a! I + h^{a+1} S1(x) A + h^{a+2} S2(x) A²
        cols.append([Fraction(1, factorial(2 * m + 1 + a)) for m in range(_NMAX)])
        cols.append([Fraction(1, factorial(2 * m + 2 + a)) for m in range(_NMAX)])

    def c(n, a, b):  # coefficient of A^n s^{n+a+b} in J_a(s) J_b(s)ᵀ
        # Σ_k (-1)^(n-k) / ((k+a)! (n-k+b)!) = Σ_k (-1)^(n-k) C(n+a+b, k+a) / (n+a+b)!  (one Fraction)
        s = sum((-1) ** (n - k) * comb(n + a + b, k + a) for k in range(n + 1))
        return Fraction(s, factorial(n + a + b))

    for a, b in _PAIRS:  # M_ab = h^{a+b+1}/((a+b+1)a!b!) I + h^{a+b+2} S1 A + h^{a+b+3} S2 A²
        cols.append([c(2 * m + 1, a, b) / (2 * m + a + b + 2) for m in range(_NMAX)])
        cols.append([c(2 * m + 2, a, b) / (2 * m + a + b + 3) for m in range(_NMAX)])
    co = np.array([[float(x) for x in col] for col in cols]).T.copy()
    xlim = np.zeros(_NMAX)
    for n in range(1, _NMAX):
        r = max(abs(col[n] / col[0]) for col in cols if col[0] != 0)
        xlim[n] = (1e-17 / float(r)) ** (1.0 / n)
    return co, xlim


_CO, _XLIM = _series_tables()

# 3×3 blocks of the workspace wsp (K, 3, 3)
# (Φθθ = R, Φvθ = B J1 (_PVT), Φpθ = B J2 (_PPT); the other Φ blocks are scaled copies, formed
# where they are used: see _phi_rows)
_B, _D, _U, _V, _R, _J1, _J2, _PVT, _PPT, _BJ3, _BJ4, _TMP = range(12)
_NWSP = 12


@njit(cache=True, fastmath=_FM, forceinline=True)
def _polyw(out, c0, c1, c2, w0, w1, w2):
    """out (3×3) = c0 I + c1 A + c2 A² with A = -⌊w×⌋ (A² = w wᵀ - |w|² I).

    ``out`` is a block of the workspace (``wsp[k]``: a view, so that the block index is not a
    compile-time constant of a separate specialisation per block).
    """
    d = c0 - c2 * (w0 * w0 + w1 * w1 + w2 * w2)
    out[0, 0] = d + c2 * w0 * w0
    out[1, 1] = d + c2 * w1 * w1
    out[2, 2] = d + c2 * w2 * w2
    x01 = c2 * w0 * w1
    x02 = c2 * w0 * w2
    x12 = c2 * w1 * w2
    out[0, 1] = x01 + c1 * w2
    out[1, 0] = x01 - c1 * w2
    out[0, 2] = x02 - c1 * w1
    out[2, 0] = x02 + c1 * w1
    out[1, 2] = x12 + c1 * w0
    out[2, 1] = x12 - c1 * w0


@njit(cache=True, fastmath=_FM, forceinline=True)
def _bcomb(out, wsp, c0, c1, c2):
    """out (3×3, a block of wsp) = B (c0 I + c1 A + c2 A²) = c0 B - c1 U + c2 V (U = B W, V = B W²)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = c0 * wsp[_B, i, j] - c1 * wsp[_U, i, j] + c2 * wsp[_V, i, j]


@njit(cache=True, fastmath=_FM, forceinline=True)
def _local_discretize(w0, w1, w2, h, qc, wsp, ser, Qw):
    """Φ blocks into wsp and the upper triangle of Qd into Qw (16×16) for one (sub-)step h.

    wsp[_B], wsp[_D] hold F̄[v, θ] and F̄[v, b_a] (= Ḡ[v, n_a]) on entry; qc[0:3], qc[3:6] isotropic.
    """
    co = _CO
    xl = _XLIM
    w2s = w0 * w0 + w1 * w1 + w2 * w2
    x = -w2s * h * h
    ax = -x
    n = 1
    while n < _NMAX - 1 and ax > xl[n]:
        n += 1
    for s in range(_NSER):
        ser[s] = co[n - 1, s]
    for m in range(n - 2, -1, -1):
        for s in range(_NSER):
            ser[s] = ser[s] * x + co[m, s]
    h2 = h * h
    h3 = h2 * h
    h4 = h3 * h
    h5 = h4 * h
    h6 = h5 * h
    h7 = h6 * h
    h8 = h7 * h
    # U = B W, V = U W  (W = ⌊w×⌋: row r of X W = [x1 w2 - x2 w1, x2 w0 - x0 w2, x0 w1 - x1 w0])
    for i in range(3):
        b0, b1, b2 = wsp[_B, i, 0], wsp[_B, i, 1], wsp[_B, i, 2]
        u0 = b1 * w2 - b2 * w1
        u1 = b2 * w0 - b0 * w2
        u2 = b0 * w1 - b1 * w0
        wsp[_U, i, 0] = u0
        wsp[_U, i, 1] = u1
        wsp[_U, i, 2] = u2
        wsp[_V, i, 0] = u1 * w2 - u2 * w1
        wsp[_V, i, 1] = u2 * w0 - u0 * w2
        wsp[_V, i, 2] = u0 * w1 - u1 * w0
    # J_a(h) coefficients
    _polyw(wsp[_R], 1.0, h * ser[0], h2 * ser[1], w0, w1, w2)
    _polyw(wsp[_J1], h, h2 * ser[2], h3 * ser[3], w0, w1, w2)
    _polyw(wsp[_J2], 0.5 * h2, h3 * ser[4], h4 * ser[5], w0, w1, w2)
    _bcomb(wsp[_PVT], wsp, h, h2 * ser[2], h3 * ser[3])  # B J1
    _bcomb(wsp[_PPT], wsp, 0.5 * h2, h3 * ser[4], h4 * ser[5])  # B J2
    _bcomb(wsp[_BJ3], wsp, h3 / 6.0, h4 * ser[6], h5 * ser[7])  # B J3
    _bcomb(wsp[_BJ4], wsp, h4 / 24.0, h5 * ser[8], h6 * ser[9])  # B J4
    # the blocks Φθbg = -J1, Φvbg = -B J2, Φpbg = -B J3, Φvba = D h, Φpba = D h²/2 are not
    # stored: their users (_phi_rows, _acc_update) scale J1, B J2 (_PPT), B J3 and D when loading
    hh = 0.5 * h2
    qa0, qa1, qa2 = qc[6], qc[7], qc[8]
    qr0, qr1, qr2 = qc[9], qc[10], qc[11]
    qg = qc[0]
    qb = qc[3]
    # μ_k(a, b) for the pairs: index p -> (μ0, μ1, μ2)
    # pairs: 0 (0,1) 1 (0,2) 2 (1,1) 3 (1,2) 4 (1,3) 5 (2,2) 6 (2,3) 7 (3,3)
    m01 = (0.5 * h2, h3 * ser[10], h4 * ser[11])
    m02 = (h3 / 6.0, h4 * ser[12], h5 * ser[13])
    m11 = (h3 / 3.0, h4 * ser[14], h5 * ser[15])
    m12 = (h4 / 8.0, h5 * ser[16], h6 * ser[17])
    m13 = (h5 / 30.0, h6 * ser[18], h7 * ser[19])
    m22 = (h5 / 20.0, h6 * ser[20], h7 * ser[21])
    m23 = (h6 / 72.0, h7 * ser[22], h8 * ser[23])
    m33 = (h7 / 252.0, h8 * ser[24], h8 * h * ser[25])
    # Qw = Qx: the diagonal of Qd, twice its strict upper triangle, zero below (see _local_update);
    # the blocks θb_a, b_gb_g (off the diagonal), b_gb_a, b_ab_a (off the diagonal) stay zero.
    # θθ = qg h I + qb M11
    _polyw(wsp[_TMP], qg * h + qb * m11[0], qb * m11[1], qb * m11[2], w0, w1, w2)
    qb2 = -2.0 * qb
    hh2 = 2.0 * hh
    h36 = h3 / 3.0
    for i in range(3):
        for j in range(3):
            Qw[i, 3 + j] = qb2 * wsp[_J2, i, j]  # θ b_g
            Qw[3 + i, 6 + j] = qb2 * wsp[_BJ3, j, i]  # b_g v
            Qw[3 + i, 12 + j] = qb2 * wsp[_BJ4, j, i]  # b_g p
            Qw[6 + i, 9 + j] = wsp[_D, i, j] * qc[9 + j] * hh2  # v b_a
            Qw[9 + i, 12 + j] = qc[9 + i] * wsp[_D, j, i] * h36  # b_a p
        Qw[i, i] = wsp[_TMP, i, i]
        Qw[3 + i, 3 + i] = qb * h
        Qw[9 + i, 9 + i] = qc[9 + i] * h
    Qw[0, 1] = 2.0 * wsp[_TMP, 0, 1]
    Qw[0, 2] = 2.0 * wsp[_TMP, 0, 2]
    Qw[1, 2] = 2.0 * wsp[_TMP, 1, 2]
    # θv = (qg M01 + qb M12) Bᵀ, θp = (qg M02 + qb M13) Bᵀ;  M Bᵀ = μ0 Bᵀ + μ1 Uᵀ + μ2 Vᵀ
    a0 = 2.0 * (qg * m01[0] + qb * m12[0])
    a1 = 2.0 * (qg * m01[1] + qb * m12[1])
    a2 = 2.0 * (qg * m01[2] + qb * m12[2])
    c0 = 2.0 * (qg * m02[0] + qb * m13[0])
    c1 = 2.0 * (qg * m02[1] + qb * m13[1])
    c2 = 2.0 * (qg * m02[2] + qb * m13[2])
    for i in range(3):
        for j in range(3):
            b = wsp[_B, j, i]
            u = wsp[_U, j, i]
            vv = wsp[_V, j, i]
            Qw[i, 6 + j] = a0 * b + a1 * u + a2 * vv
            Qw[i, 12 + j] = c0 * b + c1 * u + c2 * vv
    # B M Bᵀ = μ0 G0 - μ1 G1 - μ2 G2
    e0 = qg * m11[0] + qb * m22[0]
    e2 = qg * m11[2] + qb * m22[2]
    f0 = qg * m12[0] + qb * m23[0]
    f1 = qg * m12[1] + qb * m23[1]
    f2 = qg * m12[2] + qb * m23[2]
    g0 = qg * m22[0] + qb * m33[0]
    g2 = qg * m22[2] + qb * m33[2]
    sv1, sv3 = h, h3 / 3.0
    sp1, sp3 = 0.5 * h2, h4 / 8.0
    sq1, sq3 = h3 / 3.0, h5 / 20.0
    # Gram blocks, entry by entry: G0 = B Bᵀ, G1 = U Bᵀ (= B W Bᵀ), G2 = U Uᵀ (= -B W² Bᵀ);
    # S_a, S_r = D diag(q) Dᵀ
    for i in range(3):
        bi0, bi1, bi2 = wsp[_B, i, 0], wsp[_B, i, 1], wsp[_B, i, 2]
        ui0, ui1, ui2 = wsp[_U, i, 0], wsp[_U, i, 1], wsp[_U, i, 2]
        di0, di1, di2 = wsp[_D, i, 0], wsp[_D, i, 1], wsp[_D, i, 2]
        for j in range(3):
            bj0, bj1, bj2 = wsp[_B, j, 0], wsp[_B, j, 1], wsp[_B, j, 2]
            uj0, uj1, uj2 = wsp[_U, j, 0], wsp[_U, j, 1], wsp[_U, j, 2]
            dj0, dj1, dj2 = wsp[_D, j, 0], wsp[_D, j, 1], wsp[_D, j, 2]
            G0 = bi0 * bj0 + bi1 * bj1 + bi2 * bj2
            G1 = ui0 * bj0 + ui1 * bj1 + ui2 * bj2
            G2 = ui0 * uj0 + ui1 * uj1 + ui2 * uj2
            sa = di0 * qa0 * dj0 + di1 * qa1 * dj1 + di2 * qa2 * dj2
            sr = di0 * qr0 * dj0 + di1 * qr1 * dj1 + di2 * qr2 * dj2
            Qw[6 + i, 12 + j] = 2.0 * (f0 * G0 - f1 * G1 - f2 * G2 + sa * sp1 + sr * sp3)
            if j >= i:
                f = 1.0 if j == i else 2.0
                Qw[6 + i, 6 + j] = f * (e0 * G0 - e2 * G2 + sa * sv1 + sr * sv3)
                Qw[12 + i, 12 + j] = f * (g0 * G0 - g2 * G2 + sa * sq1 + sr * sq3)


@njit(cache=True, fastmath=_FM, inline="always")
def _phi_rows(S, Dst, wsp, h, Q, addq):
    """Dst = Φ S (+ Q if addq) over 16 columns, Φ's blocks in wsp; S, Dst, Q flat (256,) row-major 16×16.

    Flat arrays with constant offsets and one column loop per group of rows (rows that share their
    loads of S) let LLVM vectorise each loop over the 16 columns with one alias check. Φ's θ, b_g and
    b_a column blocks are [R, -J1, 0] (θ rows), [B J1, -B J2, D h] (v rows), [B J2, -B J3, D h²/2]
    (p rows); the v and p rows are one loop, so that D S_ba is formed once for both.
    """
    r00, r01, r02 = wsp[_R, 0, 0], wsp[_R, 0, 1], wsp[_R, 0, 2]
    r10, r11, r12 = wsp[_R, 1, 0], wsp[_R, 1, 1], wsp[_R, 1, 2]
    r20, r21, r22 = wsp[_R, 2, 0], wsp[_R, 2, 1], wsp[_R, 2, 2]
    j00, j01, j02 = wsp[_J1, 0, 0], wsp[_J1, 0, 1], wsp[_J1, 0, 2]
    j10, j11, j12 = wsp[_J1, 1, 0], wsp[_J1, 1, 1], wsp[_J1, 1, 2]
    j20, j21, j22 = wsp[_J1, 2, 0], wsp[_J1, 2, 1], wsp[_J1, 2, 2]
    for j in range(16):  # θ rows: R S_θ - J1 S_bg
        s0, s1, s2 = S[j], S[16 + j], S[32 + j]
        s3, s4, s5 = S[48 + j], S[64 + j], S[80 + j]
        x0 = r00 * s0 + r01 * s1 + r02 * s2 - (j00 * s3 + j01 * s4 + j02 * s5)
        x1 = r10 * s0 + r11 * s1 + r12 * s2 - (j10 * s3 + j11 * s4 + j12 * s5)
        x2 = r20 * s0 + r21 * s1 + r22 * s2 - (j20 * s3 + j21 * s4 + j22 * s5)
        if addq:
            x0 += Q[j]
            x1 += Q[16 + j]
            x2 += Q[32 + j]
        Dst[j] = x0
        Dst[16 + j] = x1
        Dst[32 + j] = x2
    a00, a01, a02 = wsp[_PVT, 0, 0], wsp[_PVT, 0, 1], wsp[_PVT, 0, 2]  # B J1
    a10, a11, a12 = wsp[_PVT, 1, 0], wsp[_PVT, 1, 1], wsp[_PVT, 1, 2]
    a20, a21, a22 = wsp[_PVT, 2, 0], wsp[_PVT, 2, 1], wsp[_PVT, 2, 2]
    b00, b01, b02 = wsp[_PPT, 0, 0], wsp[_PPT, 0, 1], wsp[_PPT, 0, 2]  # B J2
    b10, b11, b12 = wsp[_PPT, 1, 0], wsp[_PPT, 1, 1], wsp[_PPT, 1, 2]
    b20, b21, b22 = wsp[_PPT, 2, 0], wsp[_PPT, 2, 1], wsp[_PPT, 2, 2]
    c00, c01, c02 = wsp[_BJ3, 0, 0], wsp[_BJ3, 0, 1], wsp[_BJ3, 0, 2]  # B J3
    c10, c11, c12 = wsp[_BJ3, 1, 0], wsp[_BJ3, 1, 1], wsp[_BJ3, 1, 2]
    c20, c21, c22 = wsp[_BJ3, 2, 0], wsp[_BJ3, 2, 1], wsp[_BJ3, 2, 2]
    d00, d01, d02 = wsp[_D, 0, 0], wsp[_D, 0, 1], wsp[_D, 0, 2]
    d10, d11, d12 = wsp[_D, 1, 0], wsp[_D, 1, 1], wsp[_D, 1, 2]
    d20, d21, d22 = wsp[_D, 2, 0], wsp[_D, 2, 1], wsp[_D, 2, 2]
    hh = 0.5 * (h * h)
    # v rows: S_v + B J1 S_θ - B J2 S_bg + h D S_ba; p rows: S_p + h S_v + B J2 S_θ - B J3 S_bg + h²/2 D S_ba
    for j in range(16):
        s0, s1, s2 = S[j], S[16 + j], S[32 + j]
        s3, s4, s5 = S[48 + j], S[64 + j], S[80 + j]
        v0, v1, v2 = S[96 + j], S[112 + j], S[128 + j]
        s9, s10, s11 = S[144 + j], S[160 + j], S[176 + j]
        y0 = d00 * s9 + d01 * s10 + d02 * s11
        y1 = d10 * s9 + d11 * s10 + d12 * s11
        y2 = d20 * s9 + d21 * s10 + d22 * s11
        e0 = b00 * s0 + b01 * s1 + b02 * s2  # B J2 S_θ (p rows) ...
        e1 = b10 * s0 + b11 * s1 + b12 * s2
        e2 = b20 * s0 + b21 * s1 + b22 * s2
        f0 = b00 * s3 + b01 * s4 + b02 * s5  # ... and B J2 S_bg (v rows)
        f1 = b10 * s3 + b11 * s4 + b12 * s5
        f2 = b20 * s3 + b21 * s4 + b22 * s5
        x0 = v0 + a00 * s0 + a01 * s1 + a02 * s2 - f0 + h * y0
        x1 = v1 + a10 * s0 + a11 * s1 + a12 * s2 - f1 + h * y1
        x2 = v2 + a20 * s0 + a21 * s1 + a22 * s2 - f2 + h * y2
        z0 = S[192 + j] + h * v0 + e0 - (c00 * s3 + c01 * s4 + c02 * s5) + hh * y0
        z1 = S[208 + j] + h * v1 + e1 - (c10 * s3 + c11 * s4 + c12 * s5) + hh * y1
        z2 = S[224 + j] + h * v2 + e2 - (c20 * s3 + c21 * s4 + c22 * s5) + hh * y2
        if addq:
            x0 += Q[96 + j]
            x1 += Q[112 + j]
            x2 += Q[128 + j]
            z0 += Q[192 + j]
            z1 += Q[208 + j]
            z2 += Q[224 + j]
        Dst[96 + j] = x0
        Dst[112 + j] = x1
        Dst[128 + j] = x2
        Dst[192 + j] = z0
        Dst[208 + j] = z1
        Dst[224 + j] = z2
    for j in range(48):  # bias rows: identity
        x = S[48 + j]
        y = S[144 + j]
        if addq:
            x += Q[48 + j]
            y += Q[144 + j]
        Dst[48 + j] = x
        Dst[144 + j] = y


@njit(cache=True, fastmath=_FM, inline="always")
def _local_update(Pw, T, Tt, Qw, wsp, acc, h):
    """Pw ← Φ Pwᵀ Φᵀ + Qx and the Φ_acc blocks ← Φ Φ_acc (Pw, T, Tt, Qw flat (256,), 16×16).

    Pw is not symmetrised here: Qw holds Qx = diag(Qd) + 2 × strict upper triangle of Qd (its lower
    triangle is zero), so sym(Qx) = Qd, and X ↦ Φ Xᵀ Φᵀ commutes with sym(X) = (X + Xᵀ)/2: the
    symmetric part of Pw is exactly the symmetrised recursion P ← Φ P Φᵀ + Qd (the diagonal at
    every step), and the caller symmetrises whenever P is read.
    """
    _phi_rows(Pw, T, wsp, h, Qw, False)
    for i in range(15):
        for j in range(15):
            Tt[16 * i + j] = T[16 * j + i]
    _phi_rows(Tt, Pw, wsp, h, Qw, True)
    _acc_update(acc, wsp, h)


@njit(cache=True, fastmath=_FM, inline="always")
def _acc_update(acc, wsp, h):
    """Φ_acc ← Φ Φ_acc on its non-trivial blocks (the product keeps Φ's pattern; pv is t I, kept by the
    caller). ``acc`` (96,): rows θ0..2, v0..2, p0..2 of the θ and b_g columns, 8 apart (two unused),
    then the v-b_a and p-b_a blocks (3×3 each, at 72 and 81). One loop over the eight columns
    updates all nine rows from the old θ and v rows of that column (vectorised: each iteration reads
    and writes only its own column); the constant blocks of Φ are added after.
    """
    r00, r01, r02 = wsp[_R, 0, 0], wsp[_R, 0, 1], wsp[_R, 0, 2]
    r10, r11, r12 = wsp[_R, 1, 0], wsp[_R, 1, 1], wsp[_R, 1, 2]
    r20, r21, r22 = wsp[_R, 2, 0], wsp[_R, 2, 1], wsp[_R, 2, 2]
    s00, s01, s02 = wsp[_PVT, 0, 0], wsp[_PVT, 0, 1], wsp[_PVT, 0, 2]
    s10, s11, s12 = wsp[_PVT, 1, 0], wsp[_PVT, 1, 1], wsp[_PVT, 1, 2]
    s20, s21, s22 = wsp[_PVT, 2, 0], wsp[_PVT, 2, 1], wsp[_PVT, 2, 2]
    t00, t01, t02 = wsp[_PPT, 0, 0], wsp[_PPT, 0, 1], wsp[_PPT, 0, 2]
    t10, t11, t12 = wsp[_PPT, 1, 0], wsp[_PPT, 1, 1], wsp[_PPT, 1, 2]
    t20, t21, t22 = wsp[_PPT, 2, 0], wsp[_PPT, 2, 1], wsp[_PPT, 2, 2]
    for j in range(8):
        a0, a1, a2 = acc[j], acc[8 + j], acc[16 + j]
        v0, v1, v2 = acc[24 + j], acc[32 + j], acc[40 + j]
        acc[48 + j] += h * v0 + t00 * a0 + t01 * a1 + t02 * a2
        acc[56 + j] += h * v1 + t10 * a0 + t11 * a1 + t12 * a2
        acc[64 + j] += h * v2 + t20 * a0 + t21 * a1 + t22 * a2
        acc[24 + j] = v0 + s00 * a0 + s01 * a1 + s02 * a2
        acc[32 + j] = v1 + s10 * a0 + s11 * a1 + s12 * a2
        acc[40 + j] = v2 + s20 * a0 + s21 * a1 + s22 * a2
        acc[j] = r00 * a0 + r01 * a1 + r02 * a2
        acc[8 + j] = r10 * a0 + r11 * a1 + r12 * a2
        acc[16 + j] = r20 * a0 + r21 * a1 + r22 * a2
    hh = 0.5 * (h * h)
    for i in range(3):
        for j in range(3):
            acc[8 * i + 3 + j] -= wsp[_J1, i, j]  # Φθbg = -J1
            acc[24 + 8 * i + 3 + j] -= wsp[_PPT, i, j]  # Φvbg = -B J2
            acc[48 + 8 * i + 3 + j] -= wsp[_BJ3, i, j]  # Φpbg = -B J3
            d = wsp[_D, i, j]
            acc[81 + 3 * i + j] += h * acc[72 + 3 * i + j] + d * hh  # the old v-b_a block; Φpba = D h²/2
            acc[72 + 3 * i + j] += d * h  # Φvba = D h


@njit(cache=True, fastmath=_FM, forceinline=True)
def _acc_identity(acc):
    """acc (96,) ← Φ_acc = I in the layout of :func:`_acc_update`."""
    for i in range(96):
        acc[i] = 0.0
    for i in range(3):
        acc[9 * i] = 1.0


@njit(cache=True, fastmath=_FM)
def _acc_dense(acc, t, out):
    """The 15×15 Φ_acc from its blocks (layout of :func:`_acc_update`)."""
    for i in range(15):
        for j in range(15):
            out[i, j] = 0.0
        out[i, i] = 1.0
    for i in range(3):
        for j in range(6):
            out[i, j] = acc[8 * i + j]
            out[6 + i, j] = acc[24 + 8 * i + j]
            out[12 + i, j] = acc[48 + 8 * i + j]
        for j in range(3):
            out[6 + i, 9 + j] = acc[72 + 3 * i + j]
            out[12 + i, 9 + j] = acc[81 + 3 * i + j]
        out[12 + i, 6 + i] = t


@njit(cache=True, fastmath=_FM, forceinline=True)
def _f_local(x, y, z, s, v0, v1, v2, w0, w1, w2, a0, a1, a2, g0, g1, g2):
    """(q̇, v̇) of the local frame from scalars: q̇ = ½Ω(ω̂)q, v̇ = C(q)ᵀ â + g (as :func:`_deriv`)."""
    # C(q)ᵀ a = (2s² - 1) a + 2s (q_v × a) + 2 (q_v · a) q_v  (C(q) = (2s² - 1) I - 2s⌊q_v×⌋ + 2 q_v q_vᵀ)
    d = 2.0 * s * s - 1.0
    s2 = 2.0 * s
    e = 2.0 * (x * a0 + y * a1 + z * a2)
    dv0 = d * a0 + s2 * (y * a2 - z * a1) + e * x + g0
    dv1 = d * a1 + s2 * (z * a0 - x * a2) + e * y + g1
    dv2 = d * a2 + s2 * (x * a1 - y * a0) + e * z + g2
    dq0 = 0.5 * (-(w1 * z - w2 * y) + w0 * s)
    dq1 = 0.5 * (-(w2 * x - w0 * z) + w1 * s)
    dq2 = 0.5 * (-(w0 * y - w1 * x) + w2 * s)
    dq3 = -0.5 * (w0 * x + w1 * y + w2 * z)
    return dq0, dq1, dq2, dq3, dv0, dv1, dv2


@njit(cache=True, fastmath=_FM, forceinline=True)
def _rk4_local(q, v, p, bg, ba, u0, um, u1, dt, gvec):
    """One rk4 step of the local frame in place (same stages and arithmetic as :func:`_step`)."""
    g0, g1, g2 = gvec[0], gvec[1], gvec[2]
    x, y, z, s = q[0], q[1], q[2], q[3]
    v0, v1, v2 = v[0], v[1], v[2]
    bg0, bg1, bg2 = bg[0], bg[1], bg[2]
    ba0, ba1, ba2 = ba[0], ba[1], ba[2]
    wa0, wa1, wa2 = u0[0] - bg0, u0[1] - bg1, u0[2] - bg2
    aa0, aa1, aa2 = u0[3] - ba0, u0[4] - ba1, u0[5] - ba2
    wm0, wm1, wm2 = um[0] - bg0, um[1] - bg1, um[2] - bg2
    am0, am1, am2 = um[3] - ba0, um[4] - ba1, um[5] - ba2
    wb0, wb1, wb2 = u1[0] - bg0, u1[1] - bg1, u1[2] - bg2
    ab0, ab1, ab2 = u1[3] - ba0, u1[4] - ba1, u1[5] - ba2
    h = 0.5 * dt
    k1 = _f_local(x, y, z, s, v0, v1, v2, wa0, wa1, wa2, aa0, aa1, aa2, g0, g1, g2)
    # stage 2 (k2p = v + h k1v)
    s20, s21, s22 = v0 + h * k1[4], v1 + h * k1[5], v2 + h * k1[6]
    k2 = _f_local(x + h * k1[0], y + h * k1[1], z + h * k1[2], s + h * k1[3], s20, s21, s22,
                  wm0, wm1, wm2, am0, am1, am2, g0, g1, g2)
    s30, s31, s32 = v0 + h * k2[4], v1 + h * k2[5], v2 + h * k2[6]
    k3 = _f_local(x + h * k2[0], y + h * k2[1], z + h * k2[2], s + h * k2[3], s30, s31, s32,
                  wm0, wm1, wm2, am0, am1, am2, g0, g1, g2)
    s40, s41, s42 = v0 + dt * k3[4], v1 + dt * k3[5], v2 + dt * k3[6]
    k4 = _f_local(x + dt * k3[0], y + dt * k3[1], z + dt * k3[2], s + dt * k3[3], s40, s41, s42,
                  wb0, wb1, wb2, ab0, ab1, ab2, g0, g1, g2)
    c = dt / 6.0
    x = x + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    y = y + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    z = z + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    s = s + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    p[0] = p[0] + c * (v0 + 2.0 * s20 + 2.0 * s30 + s40)
    p[1] = p[1] + c * (v1 + 2.0 * s21 + 2.0 * s31 + s41)
    p[2] = p[2] + c * (v2 + 2.0 * s22 + 2.0 * s32 + s42)
    v[0] = v0 + c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
    v[1] = v1 + c * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
    v[2] = v2 + c * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
    n = np.sqrt(x * x + y * y + z * z + s * s)
    q[0] = x / n
    q[1] = y / n
    q[2] = z / n
    q[3] = s / n


@njit(cache=True, fastmath=_FM, forceinline=True)
def _step_local(q, v, p, bg, ba, u0, um, u1, dt, method, gvec):
    """One euler (0), midpoint (1) or trapezoid (2) step of the local frame in place (the stages of
    :func:`_step` from scalars, as :func:`_rk4_local`; the local kernel then compiles no ``_step``)."""
    g0, g1, g2 = gvec[0], gvec[1], gvec[2]
    x, y, z, s = q[0], q[1], q[2], q[3]
    v0, v1, v2 = v[0], v[1], v[2]
    bg0, bg1, bg2 = bg[0], bg[1], bg[2]
    ba0, ba1, ba2 = ba[0], ba[1], ba[2]
    k1 = _f_local(x, y, z, s, v0, v1, v2, u0[0] - bg0, u0[1] - bg1, u0[2] - bg2,
                  u0[3] - ba0, u0[4] - ba1, u0[5] - ba2, g0, g1, g2)
    if method == 0:
        x, y, z, s = x + dt * k1[0], y + dt * k1[1], z + dt * k1[2], s + dt * k1[3]
        p[0], p[1], p[2] = p[0] + dt * v0, p[1] + dt * v1, p[2] + dt * v2
        v[0], v[1], v[2] = v0 + dt * k1[4], v1 + dt * k1[5], v2 + dt * k1[6]
    else:
        c = 0.5 * dt if method == 1 else dt  # the second stage at the midpoint or at the end
        u = um if method == 1 else u1
        s0, s1, s2 = v0 + c * k1[4], v1 + c * k1[5], v2 + c * k1[6]
        k2 = _f_local(x + c * k1[0], y + c * k1[1], z + c * k1[2], s + c * k1[3], s0, s1, s2,
                      u[0] - bg0, u[1] - bg1, u[2] - bg2, u[3] - ba0, u[4] - ba1, u[5] - ba2, g0, g1, g2)
        if method == 1:
            x, y, z, s = x + dt * k2[0], y + dt * k2[1], z + dt * k2[2], s + dt * k2[3]
            p[0], p[1], p[2] = p[0] + dt * s0, p[1] + dt * s1, p[2] + dt * s2
            v[0], v[1], v[2] = v0 + dt * k2[4], v1 + dt * k2[5], v2 + dt * k2[6]
        else:
            h = 0.5 * dt
            x = x + h * (k1[0] + k2[0])
            y = y + h * (k1[1] + k2[1])
            z = z + h * (k1[2] + k2[2])
            s = s + h * (k1[3] + k2[3])
            p[0], p[1], p[2] = p[0] + h * (v0 + s0), p[1] + h * (v1 + s1), p[2] + h * (v2 + s2)
            v[0], v[1], v[2] = v0 + h * (k1[4] + k2[4]), v1 + h * (k1[5] + k2[5]), v2 + h * (k1[6] + k2[6])
    n = np.sqrt(x * x + y * y + z * z + s * s)
    q[0] = x / n
    q[1] = y / n
    q[2] = z / n
    q[3] = s / n


# workspace layout of _run_local (offsets in float64)
_W_WSP = 1024
_W_ACC = -(-(_W_WSP + 9 * _NWSP) // 8) * 8  # rounded up to 8
_W_SER = _W_ACC + 96
_W_WK = _W_SER + 32  # _NSER <= 32
_W_33 = _W_WK + 64
_W_SIZE = _W_33 + 54


@njit(cache=True, fastmath=_FM)
def _run_local(
    tau, U0, Um, U1, q, v, p, bg, ba, P, qc, wG, gvec, gpar, method, hold, record, hq, hv, hp, hPd, hP,
):
    """run_kernel for a non-rotating frame with constant gravity, Φ = expm, isotropic gyro noise."""
    M = tau.shape[0]
    # one zeroed workspace, cut into views (one allocation per call: short VIO calls pay ~1 µs less);
    # the four flat 16×16 arrays first (64-byte offsets, see _phi_rows)
    work = np.zeros(_W_SIZE)
    Pf = work[0:256]  # Pw, Qw: 2-d views of the same memory
    Pw = Pf.reshape(16, 16)
    T = work[256:512]
    Tt = work[512:768]
    Qf = work[768:1024]
    Qw = Qf.reshape(16, 16)
    wsp = work[_W_WSP:_W_WSP + 9 * _NWSP].reshape(_NWSP, 3, 3)
    acc = work[_W_ACC:_W_ACC + 96]
    _acc_identity(acc)
    ser = work[_W_SER:_W_SER + _NSER]
    C = work[_W_33:_W_33 + 9].reshape(3, 3)
    M0 = work[_W_33 + 9:_W_33 + 18].reshape(3, 3)
    CT0 = work[_W_33 + 18:_W_33 + 27].reshape(3, 3)
    M1 = work[_W_33 + 36:_W_33 + 45].reshape(3, 3)
    CT1 = work[_W_33 + 45:_W_33 + 54].reshape(3, 3)
    for i in range(15):
        for j in range(15):
            Pw[i, j] = P[i, j]
    if record:
        for i in range(4):
            hq[0, i] = q[i]
        for i in range(3):
            hv[0, i] = v[i]
            hp[0, i] = p[i]
        for i in range(15):
            hPd[0, i] = P[i, i]
        if record == 2:
            for i in range(15):
                for j in range(15):
                    hP[0, i, j] = P[i, j]
        elif record == 3:  # the position block only (hP (M, 3, 3))
            for i in range(3):
                for j in range(3):
                    hP[0, i, j] = P[12 + i, 12 + j]
    t_acc = 0.0
    have_f1 = False
    for k in range(M - 1):
        dt = tau[k + 1] - tau[k]
        u0 = U0[k]
        u1 = U1[k]
        if hold or not have_f1:
            _jac_rot(q, ba, u0, C, M0, CT0)
        else:
            for i in range(3):
                for j in range(3):
                    M0[i, j] = M1[i, j]
                    CT0[i, j] = CT1[i, j]
        if method == 3:
            _rk4_local(q, v, p, bg, ba, u0, Um[k], u1, dt, gvec)
        else:
            _step_local(q, v, p, bg, ba, u0, Um[k], u1, dt, method, gvec)
        _jac_rot(q, ba, u1, C, M1, CT1)
        have_f1 = True
        w0 = 0.5 * ((u0[0] - bg[0]) + (u1[0] - bg[0]))
        w1 = 0.5 * ((u0[1] - bg[1]) + (u1[1] - bg[1]))
        w2 = 0.5 * ((u0[2] - bg[2]) + (u1[2] - bg[2]))
        for i in range(3):
            for j in range(3):
                wsp[_B, i, j] = -0.5 * (M0[i, j] + M1[i, j])
                wsp[_D, i, j] = -0.5 * (CT0[i, j] + CT1[i, j])
        nsub = 1
        th2 = (w0 * w0 + w1 * w1 + w2 * w2) * dt * dt
        if th2 > _XMAX:
            nsub = int(np.ceil(np.sqrt(th2 / _XMAX)))
        h = dt / nsub
        _local_discretize(w0, w1, w2, h, qc, wsp, ser, Qw)
        for _ in range(nsub):
            _local_update(Pf, T, Tt, Qf, wsp, acc, h)
            t_acc += h
        if record:
            _record_state(hq, hv, hp, k + 1, q, v, p)
            for i in range(15):
                hPd[k + 1, i] = Pw[i, i]
            if record == 2:
                for i in range(15):
                    for j in range(15):
                        hP[k + 1, i, j] = 0.5 * (Pw[i, j] + Pw[j, i])
            elif record == 3:
                for i in range(3):
                    for j in range(3):
                        hP[k + 1, i, j] = 0.5 * (Pw[12 + i, 12 + j] + Pw[12 + j, 12 + i])
    for i in range(15):
        for j in range(15):
            P[i, j] = 0.5 * (Pw[i, j] + Pw[j, i])
    Phi_acc = np.empty((15, 15))
    _acc_dense(acc, t_acc, Phi_acc)
    return Phi_acc


@njit(cache=True, fastmath=_FM)
def _local_dense(Bb, Db, w, qc, h, Phi, Qd):
    """Test helper: the closed-form Φ and Qd (15×15) of the local-frame F̄ over one step h."""
    wsp = np.zeros((_NWSP, 3, 3))
    ser = np.zeros(_NSER)
    Qw = np.zeros((16, 16))
    acc = np.empty(96)
    _acc_identity(acc)
    for i in range(3):
        for j in range(3):
            wsp[_B, i, j] = Bb[i, j]
            wsp[_D, i, j] = Db[i, j]
    _local_discretize(w[0], w[1], w[2], h, qc, wsp, ser, Qw)
    Pf = np.zeros(256)
    Pw = Pf.reshape(16, 16)
    _local_update(Pf, np.zeros(256), np.zeros(256), Qw.reshape(256), wsp, acc, h)
    _acc_dense(acc, h, Phi)
    for i in range(15):
        for j in range(15):
            Qd[i, j] = 0.5 * (Pw[i, j] + Pw[j, i])


def run_kernel(
    tau, U0, Um, U1, q, v, p, bg, ba, P, qc, wG, rotating, gmode, gvec, gpar,
    method, hold, phi_order, record, hq, hv, hp, hPd, hP,
):
    """Propagate q, v, p (in place) and P (15×15, in place); return Φ_acc (15×15).

    record: 0 nothing, 1 states + diag(P), 2 also full P, into hq (M,4), hv, hp (M,3),
    hPd (M,15), hP (M,15,15). Non-rotating frames with constant gravity, ``phi="expm"`` and
    isotropic gyro / gyro-bias densities take the closed-form path (:func:`_run_local`), the rest
    the generic series (:func:`_run_generic`). This dispatcher is plain Python (~1 µs per call) so
    that each compiled path is compiled (or loaded from the cache) only when first used.
    """
    if (
        not rotating and gmode == 0 and phi_order == 0
        and qc[0] == qc[1] == qc[2] and qc[3] == qc[4] == qc[5]
    ):
        return _run_local(tau, U0, Um, U1, q, v, p, bg, ba, P, qc, wG, gvec, gpar, method, hold,
                          record, hq, hv, hp, hPd, hP)
    return _run_generic(tau, U0, Um, U1, q, v, p, bg, ba, P, qc, wG, rotating, gmode, gvec, gpar,
                        method, hold, phi_order, record, hq, hv, hp, hPd, hP)


@njit(cache=True, fastmath=_FM)
def predict_kernel(tau, U0, Um, U1, q, v, p, bg, ba, wG, rotating, gmode, gvec, gpar, method):
    """Covariance-free nominal integration over the nodes (q, v, p in place)."""
    wk = np.zeros((16, 4))
    for k in range(tau.shape[0] - 1):
        _step(q, v, p, bg, ba, U0[k], Um[k], U1[k], tau[k + 1] - tau[k], method, wG, rotating,
              gmode, gvec, gpar, wk)
