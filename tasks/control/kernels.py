"""Compiled (numba) kernels of the arm's 1 kHz loop: the impedance law and the plant's friction.

The 1 kHz loop runs 100 times per policy step. In numpy every small operation costs about a
microsecond of Python dispatch, and the law plus the friction took ~20 of them (measured
≈ 40 µs per step, as much as PyBullet's physics step of the scene). The formulas here are
exactly those of :mod:`resbench.tasks.control.impedance` and :mod:`resbench.tasks.control.arm`
(their docstrings), written as loops and compiled once per machine (``cache=True``: the
compiled code is cached beside this file). The model's terms (the frame's pose and Jacobian,
g(q)) still come from pinocchio at every step; only the arithmetic that combines them is here.
``tests/tasks/test_kernels.py`` checks both kernels against the numpy form of their formulas
and ``log3`` against pinocchio's.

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
