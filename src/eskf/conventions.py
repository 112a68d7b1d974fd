r"""The conventions page of :mod:`eskf` (mirrored in ``docs/conventions.md``).

Every Jacobian docstring in this package points here. The derivations and the seed document's
errata are in the design reference (``conventions.md`` of the project's design notes); this page
states what the code does.

Quaternions (JPL; Trawny & Roumeliotis 2005, MSCKF, OpenVINS)
--------------------------------------------------------------
* Storage ``q = [x, y, z, w]`` (vector part first, scalar last); unit norm; canonical sign
  ``w >= 0`` after normalisation.
* Product with ``ij = -k``: ``q ⊗ p = [q4 pv + p4 qv − qv × pv; q4 p4 − qv·pv]``
  (:func:`eskf.quaternion.quat_multiply`).
* ``C(q) = (2q4² − 1) I − 2 q4 ⌊qv×⌋ + 2 qv qvᵀ``; the state quaternion ``q_IG`` maps G-frame
  vectors into the IMU frame: ``x_I = C(q_IG) x_G``. ``C(q ⊗ p) = C(q) C(p)``;
  frames chain as ``q_AC = q_AB ⊗ q_BC``.
* ``exp_q(φ) = [sin(|φ|/2) φ/|φ|; cos(|φ|/2)]``, ``C(exp_q(φ)) = expm(−⌊φ×⌋)``.
* Kinematics ``q̇ = ½ Ω(ω) q`` with ``Ω(ω) = [[−⌊ω×⌋, ω], [−ωᵀ, 0]]``, ω the body rate in {I}
  (equivalently ``Ċ = −⌊ω×⌋ C``).
* Hamilton / scipy / TUM / rerun: the four numbers of ``q_IG`` read as a Hamilton ``[x, y, z, w]``
  quaternion are the body-to-world rotation ``R_GI``:
  ``scipy.spatial.transform.Rotation.from_quat(q_IG).as_matrix() == C(q_IG).T``. TUM files and
  rerun take them unchanged; EuRoC's ``q_RS_w, q_RS_x, …`` are the same rotation, w first.

State, error state, noise
-------------------------
* Nominal state (16): ``[q_IG (4), b_g (3) rad/s, v_G (3) m/s, b_a (3) m/s², p_G (3) m]``.
* Error state (15): ``[δθ, b̃_g, ṽ, b̃_a, p̃]`` at indices ``0:3, 3:6, 6:9, 9:12, 12:15``, with
  ``q = exp_q(δθ) ⊗ q̂`` (δθ in {I}; ``C(q) ≈ (I − ⌊δθ×⌋) C(q̂)``), the rest additive.
* Clones (MSCKF): each adds ``[δθ_c, p̃_c]`` (6) after the IMU block: ``15 + 6k : 21 + 6k``.
* Noise (12): ``n = [n_g, n_wg, n_a, n_wa]``, ``Qc = diag(σ_g² I, σ_bg² I, σ_a² I, σ_ba² I)``
  from Kalibr densities (rad/s/√Hz, rad/s²/√Hz, m/s²/√Hz, m/s³/√Hz).
* Injection after an update: ``q̂ ← exp_q(δθ̂) ⊗ q̂``; covariance reset
  ``P ← Γ P Γᵀ``, ``Γ = blockdiag(I − ½⌊δθ̂×⌋, I₁₂)``.

Frames and gravity
------------------
* ``g_G`` is the gravitational acceleration vector: ``(0, 0, −9.81)`` in a z-up local frame (a
  resting IMU reads +9.81 m/s² on its up axis); in ECEF it is *gravitation* (mass attraction),
  not normal gravity, because the centripetal term is modelled separately.
* Local frame: ``ω_m = ω + b_g + n_g``, ``a_m = C(a_G − g_G) + b_a + n_a``.
* ECEF: ``ω_G = [0, 0, 7.292115e-5]`` rad/s, ``ω_m = ω + C ω_G + b_g + n_g``,
  ``a_m = C(a_G − g_G + 2⌊ω_G×⌋ v_G + ⌊ω_G×⌋² p_G) + b_a + n_a``.
* ECI: ``ω_m = ω + b_g + n_g`` (the seed's (2.4) has a spurious Earth-rate term).

Continuous error dynamics (conventions.md §6–§7)
------------------------------------------------
``δẋ = F δx + G n`` with ``ω̂ = ω_m − b̂_g − Ĉ ω_G`` and ``â = a_m − b̂_a``::

    F[θ,θ] = −⌊(ω_m − b̂_g)×⌋   F[θ,b_g] = −I
    F[v,θ] = −Ĉᵀ⌊â×⌋           F[v,v] = −2⌊ω_G×⌋    F[v,b_a] = −Ĉᵀ
    F[v,p] = −⌊ω_G×⌋² + ∂g/∂p   F[p,v] = I
    G[θ,n_g] = −I   G[b_g,n_wg] = I   G[v,n_a] = −Ĉᵀ   G[b_a,n_wa] = I

Time
----
Seconds on the IMU clock (float64). Readers convert nanosecond stamps exactly and keep the
integer nanoseconds for output. Camera–IMU offset: ``t_imu = t_cam + t_d``.
"""
