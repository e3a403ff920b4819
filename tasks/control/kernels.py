"""Compiled (numba) kernels of the arm's 1 kHz loop: the impedance law and the plant's friction.

The 1 kHz loop runs 100 times per policy step. In numpy every small operation costs about a
microsecond of Python dispatch, and the law plus the friction took ~20 of them (measured
≈ 40 µs per step, as much as PyBullet's physics step of the scene). The formulas here are
exactly those of :mod:`resbench.tasks.control.impedance` and :mod:`resbench.tasks.control.friction`
(their docstrings), written as loops and compiled once per machine (``cache=True``: the
compiled code is cached beside this file). The model's terms (the frame's pose and Jacobian,
g(q)) are pinocchio's: either from pinocchio's calls at every step, or — for a serial chain of
revolute joints such as the Panda — from ``chain_terms``, pinocchio's forward kinematics,
Jacobian and gravity formulas evaluated on the chain read once from pinocchio's model
(``impedance.ChainModel``), so that the whole torque is one compiled call (``arm_torque``).
``tests/tasks/test_kernels.py`` checks the kernels against the numpy form of their formulas,
``chain_terms`` against pinocchio's calls, and ``log3`` against pinocchio's.

Packed set-point ``S`` (refreshed at the policy rate by the controller), n = number of joints::

    S[0:3]            p_des                  S[3:12]        R_des (row-major)
    S[12:48]          D (6×6, row-major)     S[48:48+n]     c₀ = k_n N q_n
    S[48+n:48+n+n²]   N_k = k_n N            then n²        N_d = d_n N

Constants ``C``: ``C[0:6]`` the diagonal of K, ``C[6:6+n]`` the torque limits. Friction ``Fr``
(``impedance_friction_torque``): ``[b, f_c, c₁, c₂]`` (n each), then 1 / v_s.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def set_point_size(n: int) -> int:
    """Length of the packed set-point ``S`` for ``n`` joints."""
    return 48 + n + 2 * n * n


@numba.njit(cache=True)
def log3(R, out):
    """Rotation vector (3,) of a rotation matrix R (3, 3) into ``out``; as pinocchio's log3,
    θ ∈ [0, π]."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    th = math.acos(c)
    vx = R[2, 1] - R[1, 2]
    vy = R[0, 2] - R[2, 0]
    vz = R[1, 0] - R[0, 1]
    if th < 1e-4:
        s = 0.5 * (1.0 + th * th / 6.0)          # θ / (2 sin θ) to O(θ⁴)
        out[0] = s * vx
        out[1] = s * vy
        out[2] = s * vz
    elif th < math.pi - 1e-3:
        s = 0.5 * th / math.sin(th)
        out[0] = s * vx
        out[1] = s * vy
        out[2] = s * vz
    else:
        # Near π the skew part vanishes: the axis from the symmetric part, its sign from v.
        a = 0
        if R[1, 1] > R[a, a]:
            a = 1
        if R[2, 2] > R[a, a]:
            a = 2
        axis = np.empty(3)
        axis[a] = math.sqrt(max(0.0, (R[a, a] - c) / (1.0 - c)))
        for b in range(3):
            if b != a:
                axis[b] = (R[a, b] + R[b, a]) / (2.0 * (1.0 - c) * axis[a])
        nrm = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
        sgn = 1.0 if axis[0] * vx + axis[1] * vy + axis[2] * vz >= 0.0 else -1.0
        for i in range(3):
            out[i] = sgn * th * axis[i] / nrm


@numba.njit(cache=True)
def impedance_torque(J, H, g, q, qd, S, C, tau):
    """τ = clip(Jᵀ(K e − D J q̇) + g + c₀ − N_k q − N_d q̇) into ``tau`` (n,).

    ``J`` (6, n), ``H`` (4, 4): the frame's world-aligned Jacobian and homogeneous world pose
    (position ``H[:3, 3]``, rotation ``H[:3, :3]``); ``g`` (n,) gravity torques; ``S``, ``C``
    packed as in the module docstring.
    """
    n = q.shape[0]
    e = np.empty(6)
    rerr = np.empty((3, 3))
    w = np.empty(3)
    for i in range(3):
        e[i] = S[i] - H[i, 3]
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += S[3 + 3 * i + k] * H[j, k]        # R_des Rᵀ
            rerr[i, j] = acc
    log3(rerr, w)
    e[3] = w[0]
    e[4] = w[1]
    e[5] = w[2]
    xd = np.empty(6)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += J[i, j] * qd[j]
        xd[i] = acc
    F = np.empty(6)
    for i in range(6):
        acc = C[i] * e[i]
        for j in range(6):
            acc -= S[12 + 6 * i + j] * xd[j]
        F[i] = acc
    o_c0 = 48
    o_nk = 48 + n
    o_nd = 48 + n + n * n
    for j in range(n):
        acc = g[j] + S[o_c0 + j]
        for i in range(6):
            acc += J[i, j] * F[i]
        for k in range(n):
            acc -= S[o_nk + n * j + k] * q[k] + S[o_nd + n * j + k] * qd[k]
        lim = C[6 + j]
        tau[j] = min(lim, max(-lim, acc))


@numba.njit(cache=True)
def add_friction(tau, qd, b, fc, inv_vs, c1, c2):
    """``tau += τ_f``, the plant's linearly implicit joint friction (``arm`` module docstring):
    τ_f = −(b q̇ + f_c tanh(u)) / (c₁ − c₂ tanh²(u)), u = q̇ / v_s."""
    for j in range(qd.shape[0]):
        th = math.tanh(qd[j] * inv_vs)
        tau[j] -= (b[j] * qd[j] + fc[j] * th) / (c1[j] - c2[j] * th * th)


def friction_size(n: int) -> int:
    """Length of the packed friction ``Fr`` for ``n`` joints: b, f_c, c₁, c₂ (n each), 1 / v_s."""
    return 4 * n + 1


@numba.njit(cache=True)
def impedance_friction_torque(J, H, g, q, qd, S, C, Fr, tau):
    """``impedance_torque`` then ``add_friction`` in one call (the same operations in the same
    order, so the same bits), with the friction packed in ``Fr`` = [b, f_c, c₁, c₂, 1 / v_s]:
    the arm's whole 1 kHz torque for one kernel dispatch instead of two."""
    n = q.shape[0]
    impedance_torque(J, H, g, q, qd, S, C, tau)
    add_friction(tau, qd, Fr[0:n], Fr[n:2 * n], Fr[4 * n], Fr[2 * n:3 * n], Fr[3 * n:4 * n])


def warm_up(n: int = 7) -> None:
    """Compile (or load from the cache) every kernel for the argument types the controller
    passes (C-contiguous float64 arrays, as pinocchio and the engines return them), e.g. while
    an image is built (``docker/warm_caches.py``) rather than in the first episode."""
    z = np.zeros
    impedance_torque(z((6, n)), np.eye(4), z(n), z(n), z(n), z(set_point_size(n)),
                     np.ones(6 + n), z(n))
    add_friction(z(n), z(n), z(n), z(n), 1.0, np.ones(n), z(n))
    fr = np.ones(friction_size(n))
    impedance_friction_torque(z((6, n)), np.eye(4), z(n), z(n), z(n), z(set_point_size(n)),
                              np.ones(6 + n), fr, z(n))
    log3(np.eye(3), z(3))
    chain = np.zeros(chain_size(n))
    for dtype in (np.float64, np.float32):        # PyBullet's state, SAPIEN's
        arm_torque(z(n, dtype=dtype), z(n, dtype=dtype), chain, z(set_point_size(n)),
                   np.ones(6 + n), fr, z(n), z(n, dtype=np.float32))


# ------------------------------------------------------------------------- the arm's chain terms
@numba.njit(cache=True)
def chain_terms(q, P, F, mass, lever, gvec, J, H, g):
    """The frame's world pose ``H`` (4, 4), its world-aligned Jacobian ``J`` (6, n) and the
    gravity torques ``g`` (n,) of a serial chain of n revolute joints about their local z axis,
    each written into its array.

    The chain is pinocchio's model, read once (``ChainModel.from_pinocchio``): ``P`` (n, 4, 4)
    each joint's placement in its parent joint's frame (pinocchio's ``jointPlacements``), ``F``
    (4, 4) the frame's placement in the last joint's frame, ``mass`` (n,) and ``lever`` (n, 3)
    each joint's body inertia (mass and centre of mass in the joint's frame: pinocchio's
    ``inertias``, fixed links merged), ``gvec`` (3,) gravity. The formulas are pinocchio's:
    ⁰Mᵢ = ⁰Mᵢ₋₁ Pᵢ Rz(qᵢ); column j of J is [zⱼ × (p_f − pⱼ); zⱼ]; g = −Σᵢ mᵢ J_cᵢᵀ g⃗, i.e.
    gⱼ = −Σ_{i ≥ j} mᵢ (zⱼ × (cᵢ − pⱼ)) · g⃗ with cᵢ the world centre of mass of body i.
    ``tests/tasks/test_kernels.py`` compares all three with pinocchio's on random ``q``."""
    n = q.shape[0]
    R = np.eye(3)                     # ⁰R of the current joint
    p = np.zeros(3)
    z = np.empty((n, 3))
    o = np.empty((n, 3))
    c = np.empty((n, 3))
    T = np.empty((3, 3))
    for i in range(n):
        # ⁰Mᵢ = ⁰Mᵢ₋₁ Pᵢ, then the joint's rotation about its z axis
        for r in range(3):
            pr = p[r]
            for k in range(3):
                pr += R[r, k] * P[i, k, 3]
            for col in range(3):
                acc = 0.0
                for k in range(3):
                    acc += R[r, k] * P[i, k, col]
                T[r, col] = acc
            o[i, r] = pr
        p[0], p[1], p[2] = o[i, 0], o[i, 1], o[i, 2]
        cq, sq = math.cos(q[i]), math.sin(q[i])
        for r in range(3):
            a, b = T[r, 0], T[r, 1]
            R[r, 0] = cq * a + sq * b
            R[r, 1] = -sq * a + cq * b
            R[r, 2] = T[r, 2]
            z[i, r] = T[r, 2]
        for r in range(3):
            c[i, r] = p[r] + R[r, 0] * lever[i, 0] + R[r, 1] * lever[i, 1] + R[r, 2] * lever[i, 2]
    for r in range(3):
        pr = p[r]
        for k in range(3):
            pr += R[r, k] * F[k, 3]
        H[r, 3] = pr
        for col in range(3):
            acc = 0.0
            for k in range(3):
                acc += R[r, k] * F[k, col]
            H[r, col] = acc
    H[3, 0] = 0.0
    H[3, 1] = 0.0
    H[3, 2] = 0.0
    H[3, 3] = 1.0
    for j in range(n):
        dx = H[0, 3] - o[j, 0]
        dy = H[1, 3] - o[j, 1]
        dz = H[2, 3] - o[j, 2]
        zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
        J[0, j] = zy * dz - zz * dy
        J[1, j] = zz * dx - zx * dz
        J[2, j] = zx * dy - zy * dx
        J[3, j] = zx
        J[4, j] = zy
        J[5, j] = zz
    # Gravity: the moment about joint j's axis of the weight of every body at or after j.
    mx = 0.0
    my = 0.0
    mz = 0.0                          # Σ_{i ≥ j} mᵢ cᵢ, accumulated from the tip
    m_tot = 0.0
    for j in range(n - 1, -1, -1):
        mx += mass[j] * c[j, 0]
        my += mass[j] * c[j, 1]
        mz += mass[j] * c[j, 2]
        m_tot += mass[j]
        # Σ mᵢ (cᵢ − pⱼ) = (Σ mᵢ cᵢ) − m_tot pⱼ
        dx = mx - m_tot * o[j, 0]
        dy = my - m_tot * o[j, 1]
        dz = mz - m_tot * o[j, 2]
        zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
        g[j] = -((zy * dz - zz * dy) * gvec[0] + (zz * dx - zx * dz) * gvec[1]
                 + (zx * dy - zy * dx) * gvec[2])


def chain_size(n: int) -> int:
    """Length of the packed chain (``arm_torque``) for ``n`` joints: P (16 n), F (16), mass (n),
    lever (3 n), gravity (3)."""
    return 20 * n + 19


def pack_chain(P, F, mass, lever, gvec) -> np.ndarray:
    """The chain's arrays (``chain_terms``) packed into one float64 array for ``arm_torque``."""
    return np.concatenate([np.ravel(P), np.ravel(F), np.ravel(mass), np.ravel(lever),
                           np.ravel(gvec)]).astype(np.float64)


@numba.njit(cache=True)
def arm_torque(q_in, qd_in, chain, S, C, Fr, tau, qf):
    """The arm's whole 1 kHz torque in one dispatch: ``chain_terms`` at ``q`` on the packed
    ``chain`` (``pack_chain``) and then ``impedance_friction_torque``, into ``tau`` (float64, n)
    and its float32 copy ``qf`` (what a float32 engine is sent). ``q_in``, ``qd_in`` may be
    float32 (SAPIEN's joint state): they are widened to float64 first, exactly as ``astype``
    does."""
    n = q_in.shape[0]
    q = np.empty(n)
    qd = np.empty(n)
    for i in range(n):
        q[i] = q_in[i]
        qd[i] = qd_in[i]
    o = 16 * n
    P = chain[0:o].reshape((n, 4, 4))
    F = chain[o:o + 16].reshape((4, 4))
    mass = chain[o + 16:o + 16 + n]
    lever = chain[o + 16 + n:o + 16 + 4 * n].reshape((n, 3))
    gvec = chain[o + 16 + 4 * n:o + 19 + 4 * n]
    J = np.empty((6, n))
    H = np.empty((4, 4))
    g = np.empty(n)
    chain_terms(q, P, F, mass, lever, gvec, J, H, g)
    impedance_friction_torque(J, H, g, q, qd, S, C, Fr, tau)
    for i in range(n):
        qf[i] = tau[i]
