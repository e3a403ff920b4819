"""Object-centric Probabilistic Movement Primitives over pose trajectories (pure numpy/scipy).

References
----------
- [P13] A. Paraschos, C. Daniel, J. Peters, G. Neumann, "Probabilistic Movement Primitives",
  NeurIPS 2013.
- [C22] J. Carvalho, D. Koert, M. Daniv, J. Peters, "Residual Robot Learning for Object-Centric
  Probabilistic Movement Primitives", arXiv:2203.03918, 2022.
- [M07] F. L. Markley, Y. Cheng, J. L. Crassidis, Y. Oshman, "Averaging Quaternions", Journal of
  Guidance, Control, and Dynamics 30(4), 2007.

Representation
--------------
A demonstration is a pose trajectory ``(T_k, 7) = [x, y, z, qw, qx, qy, qz]`` (quaternions
**wxyz**, see ``resbench.tasks.geometry``) expressed in the target object's frame, as in [C22].
Time is normalised per demonstration to the phase ``z = linspace(0, 1, T_k)``, so demonstrations of
different lengths share one phase axis.

Orientations are not averaged or regressed as quaternions: a quaternion lives on S³ and a Gaussian
over its four components is neither normalised nor double-cover invariant. Instead every sample is
mapped to a rotation vector about one reference orientation ``q_ref``::

    r = log(q_ref⁻¹ ∘ q)        (tangent space of SO(3) at q_ref, radians)
    q = q_ref ∘ exp(r)          (inverse map)

``q_ref`` is the quaternion mean of **all** demonstration samples by Markley's eigenvector method
[M07]: the unit eigenvector of the largest eigenvalue of ``M = Σ_k q_k q_kᵀ`` (4×4), which is
invariant to the sign of each ``q_k``. Each sample is then the 6-D vector ``y = [p, r]`` on which
an ordinary (Euclidean) ProMP is fitted. The chart is faithful for rotations less than π away from
``q_ref`` (``quat_log`` returns angles in [0, π]; at π the rotation vector jumps), which covers
object-centric manipulation demonstrations comfortably; rotations within ±90° of ``q_ref`` are the
intended regime.

Model [P13, Sec. 2.1]
---------------------
Per output dimension d ∈ {0..5}: ``y_d(z) = φ(z)ᵀ w_d + ε``, with ``φ(z) ∈ R^n`` normalised
Gaussian radial basis functions. The stacked weight vector is ``w = [w_0; …; w_5] ∈ R^{6n}``
(dimension-major), so the observation matrix at one phase is block-diagonal::

    Ψ(z) = blockdiag(φ(z), …, φ(z)) ∈ R^{6n × 6},    y(z) = Ψ(z)ᵀ w.

Over demonstrations ``w ~ N(μ_w, Σ_w)``, hence ``y(z) ~ N(Ψᵀ μ_w, Ψᵀ Σ_w Ψ)`` [P13, Sec. 2.1].
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Sequence

import numpy as np
import scipy.linalg
from resbench.core.atomic import atomic_write
from resbench.tasks.geometry import (
    quat_conj,
    quat_exp,
    quat_log,
    quat_mul,
    quat_normalize,
)

#: Number of output dimensions per sample: position (3, metres) + rotation vector (3, radians).
N_DIMS = 6
#: Number of position dimensions (the first ``N_POS`` of ``y``).
N_POS = 3
#: Version of the ``.npz`` layout written by ``ProMP.save``.
_FORMAT_VERSION = 1


@dataclass(frozen=True)
class ProMPConfig:
    """Hyper-parameters of the ProMP fit and of conditioning. Unknown keys are an error
    (``from_dict``)."""

    n_basis: int = 20
    """Number of Gaussian radial basis functions per output dimension (``n``); ``w ∈ R^{6n}``."""

    width_scale: float = 1.0
    """Standard deviation of each basis function in units of ``1 / n_basis`` (see ``width``);
    1.0 gives neighbouring functions that overlap by about one standard deviation."""

    ridge: float = 1e-6
    """Ridge coefficient λ of the per-demonstration weight regression
    ``w = (ΦᵀΦ + λI)⁻¹ Φᵀ y``; keeps the fit well posed for short demonstrations."""

    cov_reg: float = 1e-8
    """Added to the diagonal of the weight covariance: ``Σ_w = cov(w) + cov_reg · I``. Keeps
    ``Σ_w`` positive definite when there are fewer demonstrations than weights (``N ≤ 6n``)."""

    obs_noise: float = 1e-4
    """Default observation-noise standard deviation σ_y used by ``ProMP.condition`` when no
    ``obs_cov`` is given: ``Σ_y = obs_noise² · I₆`` (metres for position, radians for rotation)."""

    def __post_init__(self) -> None:
        if isinstance(self.n_basis, bool) or not isinstance(self.n_basis, (int, np.integer)):
            raise ValueError(f"ProMPConfig.n_basis must be an int, got {self.n_basis!r}")
        if self.n_basis < 2:
            raise ValueError(f"ProMPConfig.n_basis must be >= 2, got {self.n_basis}")
        for name in ("width_scale", "ridge", "cov_reg", "obs_noise"):
            value = getattr(self, name)
            is_number = isinstance(value, (int, float, np.floating, np.integer))
            if not is_number or not np.isfinite(value):
                raise ValueError(f"ProMPConfig.{name} must be a finite number, got {value!r}")
        if self.width_scale <= 0:
            raise ValueError(f"ProMPConfig.width_scale must be > 0, got {self.width_scale}")
        for name in ("ridge", "cov_reg", "obs_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"ProMPConfig.{name} must be >= 0, got {getattr(self, name)}")

    @property
    def width(self) -> float:
        """Basis standard deviation ``h = width_scale / n_basis`` in phase units."""
        return float(self.width_scale) / int(self.n_basis)

    @property
    def centres(self) -> np.ndarray:
        """Basis centres ``c_j``, uniform on ``[-2h, 1 + 2h]`` (n,), so the functions at both ends
        of the phase interval are as well supported as those inside it."""
        h = self.width
        return np.linspace(-2.0 * h, 1.0 + 2.0 * h, int(self.n_basis))

    def to_dict(self) -> dict:
        """JSON-serialisable dict of the fields."""
        return {k: (int(v) if k == "n_basis" else float(v)) for k, v in asdict(self).items()}

    @staticmethod
    def from_dict(d: dict) -> "ProMPConfig":
        """Inverse of ``to_dict``; an unknown key raises ``ValueError`` (never silently ignored)."""
        known = {f.name for f in fields(ProMPConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown ProMPConfig keys {unknown}; valid keys are {sorted(known)}")
        return ProMPConfig(**d)


def basis(phases: np.ndarray, config: ProMPConfig) -> np.ndarray:
    """Normalised Gaussian RBF features Φ (len(phases), n) [P13, Sec. 2.1]::

        b_j(z) = exp(-(z - c_j)² / (2 h²)),     φ_j(z) = b_j(z) / Σ_i b_i(z).

    Rows sum to one. ``phases`` must be finite (values outside [0, 1] are allowed and simply
    extrapolate the basis)."""
    z = np.atleast_1d(np.asarray(phases, dtype=float))
    if z.ndim != 1:
        raise ValueError(f"phases must be a scalar or a 1-D array, got shape {z.shape}")
    if not np.all(np.isfinite(z)):
        raise ValueError("phases contain NaN or inf; pass finite phases, normally in [0, 1]")
    h = config.width
    # Log-sum-exp normalisation: stable even far from every centre.
    logb = -0.5 * ((z[:, None] - config.centres[None, :]) / h) ** 2
    logb -= logb.max(axis=1, keepdims=True)
    b = np.exp(logb)
    return b / b.sum(axis=1, keepdims=True)


def quaternion_mean(quats: np.ndarray) -> np.ndarray:
    """Markley's average of unit quaternions (N, 4) wxyz [M07]: the eigenvector of the
    largest eigenvalue of ``M = Σ_k q_k q_kᵀ``; sign-invariant in each ``q_k``. Returned with a
    non-negative scalar part."""
    q = np.asarray(quats, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4 or len(q) == 0:
        raise ValueError(f"quaternions must have shape (N>=1, 4) wxyz, got {q.shape}")
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    m = q.T @ q
    _, vecs = np.linalg.eigh(m)  # ascending eigenvalues
    return quat_normalize(vecs[:, -1])


def poses_to_vectors(poses: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """(T, 7) poses ``[p, q]`` → (T, 6) vectors ``[p, r]`` with ``r = log(q_ref⁻¹ ∘ q)``."""
    poses = np.asarray(poses, dtype=float)
    qi = quat_conj(quat_normalize(q_ref))
    r = np.array([quat_log(quat_mul(qi, quat_normalize(q))) for q in poses[:, 3:7]])
    return np.concatenate([poses[:, :3], r.reshape(len(poses), 3)], axis=1)


def vectors_to_poses(ys: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """(T, 6) vectors ``[p, r]`` → (T, 7) poses ``[p, q]`` with ``q = q_ref ∘ exp(r)``."""
    ys = np.asarray(ys, dtype=float)
    q_ref = quat_normalize(q_ref)
    q = np.array([quat_normalize(quat_mul(q_ref, quat_exp(r))) for r in ys[:, 3:6]])
    return np.concatenate([ys[:, :3], q.reshape(len(ys), 4)], axis=1)


def _check_demos(demos: Sequence[np.ndarray], width: int, what: str) -> list[np.ndarray]:
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        raise ValueError(
            f"{what}: got a single 2-D array {demos.shape}; pass a list of demonstrations, "
            f"each of shape (T_k, {width})")
    out = []
    for k, d in enumerate(demos):
        a = np.asarray(d, dtype=float)
        if a.ndim != 2 or a.shape[1] != width:
            raise ValueError(f"{what}: demonstration {k} has shape {a.shape}, expected "
                             f"(T_k, {width})"
                             + (" = [x, y, z, qw, qx, qy, qz]" if width == 7 else " = [p, r]"))
        if a.shape[0] < 2:
            raise ValueError(f"{what}: demonstration {k} has {a.shape[0]} sample(s); each needs "
                             "at least 2 to define a phase axis")
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"{what}: demonstration {k} contains NaN/inf (first at row {bad[0]}, "
                             f"column {bad[1]}); clean or drop it before fitting")
        out.append(a)
    if len(out) < 2:
        raise ValueError(f"{what}: need at least 2 demonstrations to estimate a covariance, got "
                         f"{len(out)}")
    return out


@dataclass(frozen=True, eq=False)
class ProMP:
    """A fitted (or conditioned) object-centric ProMP: ``w ~ N(mean_w, cov_w)`` over the
    weights of ``y = [p, r]`` (see the module docstring). Build it with ``ProMP.fit`` or
    ``ProMP.load``; the arrays are read-only."""

    config: ProMPConfig
    """Basis and regularisation hyper-parameters it was fitted with."""

    q_ref: np.ndarray
    """(4,) wxyz reference orientation of the rotation-vector chart, ``r = log(q_ref⁻¹ ∘ q)``."""

    mean_w: np.ndarray
    """(6n,) weight mean μ_w, dimension-major (``mean_w.reshape(6, n)[d]`` are dimension d's)."""

    cov_w: np.ndarray
    """(6n, 6n) weight covariance Σ_w (symmetric positive semi-definite)."""

    def __post_init__(self) -> None:
        if not isinstance(self.config, ProMPConfig):
            raise ValueError(f"config must be a ProMPConfig, got {type(self.config).__name__}")
        nw = N_DIMS * self.config.n_basis
        q_ref = quat_normalize(np.asarray(self.q_ref, dtype=float).reshape(-1))
        mean_w = np.array(self.mean_w, dtype=float)
        cov_w = np.array(self.cov_w, dtype=float)
        if q_ref.shape != (4,):
            raise ValueError(f"q_ref must have shape (4,) wxyz, got {q_ref.shape}")
        if mean_w.shape != (nw,) or cov_w.shape != (nw, nw):
            raise ValueError(f"with n_basis={self.config.n_basis} expected mean_w ({nw},) and "
                             f"cov_w ({nw}, {nw}), got {mean_w.shape} and {cov_w.shape}")
        if not (np.all(np.isfinite(mean_w)) and np.all(np.isfinite(cov_w))):
            raise ValueError("mean_w / cov_w contain NaN or inf")
        cov_w = 0.5 * (cov_w + cov_w.T)
        for a in (q_ref, mean_w, cov_w):
            a.setflags(write=False)
        object.__setattr__(self, "q_ref", q_ref)
        object.__setattr__(self, "mean_w", mean_w)
        object.__setattr__(self, "cov_w", cov_w)

    # ------------------------------------------------------------------ fitting
    @staticmethod
    def fit(demos: Sequence[np.ndarray], config: ProMPConfig = ProMPConfig()) -> "ProMP":
        """Fit to pose demonstrations, each (T_k, 7) ``[x, y, z, qw, qx, qy, qz]`` in the target
        object's frame (lengths may differ). Requires ≥ 2 finite demonstrations."""
        demos = _check_demos(demos, 7, "ProMP.fit")
        for k, d in enumerate(demos):
            n = np.linalg.norm(d[:, 3:7], axis=1)
            if np.any(n < 1e-6):
                raise ValueError(f"ProMP.fit: demonstration {k} has a zero quaternion at row "
                                 f"{int(np.argmax(n < 1e-6))}; columns 3:7 must be wxyz "
                                 "quaternions")
        # Reference orientation: Markley mean of every sample of every demonstration [M07].
        q_ref = quaternion_mean(np.concatenate([d[:, 3:7] for d in demos]))
        ys = [poses_to_vectors(d, q_ref) for d in demos]
        return ProMP.fit_vectors(ys, q_ref, config)

    @staticmethod
    def fit_vectors(ys: Sequence[np.ndarray], q_ref: np.ndarray,
                    config: ProMPConfig = ProMPConfig()) -> "ProMP":
        """Fit to demonstrations already in the chart, each (T_k, 6) ``[p, r]`` about ``q_ref``.

        Per demonstration k, with ``Φ_k = basis(linspace(0, 1, T_k))`` (T_k, n), ridge regression
        per output dimension [P13, Sec. 2.1; C22]::

            W_k = (Φ_kᵀ Φ_k + λ I)⁻¹ Φ_kᵀ Y_k        (n, 6),   w_k = vec(W_kᵀ) ∈ R^{6n}

        then the maximum-likelihood Gaussian over demonstrations, with the unbiased (N-1)
        covariance and a diagonal regulariser::

            μ_w = (1/N) Σ_k w_k,    Σ_w = 1/(N-1) Σ_k (w_k - μ_w)(w_k - μ_w)ᵀ + cov_reg · I.
        """
        ys = _check_demos(ys, N_DIMS, "ProMP.fit_vectors")
        n = config.n_basis
        ws = np.empty((len(ys), N_DIMS * n))
        for k, y in enumerate(ys):
            phi = basis(np.linspace(0.0, 1.0, len(y)), config)
            a = phi.T @ phi + config.ridge * np.eye(n)
            w = scipy.linalg.solve(a, phi.T @ y, assume_a="pos")  # (n, 6)
            ws[k] = w.T.reshape(-1)  # dimension-major
        mean_w = ws.mean(axis=0)
        cov_w = np.cov(ws, rowvar=False, ddof=1) + config.cov_reg * np.eye(N_DIMS * n)
        return ProMP(config=config, q_ref=q_ref, mean_w=mean_w, cov_w=cov_w)

    # --------------------------------------------------------------- evaluation
    @property
    def n_weights(self) -> int:
        """Length of the weight vector, ``6 · n_basis``."""
        return N_DIMS * self.config.n_basis

    def psi(self, phase: float) -> np.ndarray:
        """Block-diagonal observation matrix Ψ(z) ∈ R^{6n × 6} at one phase [P13, Sec. 2.1]."""
        phi = basis(np.array([float(phase)]), self.config)[0]
        return np.kron(np.eye(N_DIMS), phi[:, None])

    def mean(self, phases: np.ndarray) -> np.ndarray:
        """Mean trajectory ``E[y(z)] = Ψ(z)ᵀ μ_w`` (len, 6) = [p (m), r (rad)] [P13, Sec. 2.1]."""
        phi = basis(phases, self.config)
        return phi @ self.mean_w.reshape(N_DIMS, -1).T

    def std(self, phases: np.ndarray) -> np.ndarray:
        """Demonstration standard deviation (len, 6) [P13, Sec. 2.1]:
        ``σ_d(z) = sqrt([Ψ(z)ᵀ Σ_w Ψ(z)]_dd) = sqrt(φ(z)ᵀ Σ_w^{(dd)} φ(z))`` with ``Σ_w^{(dd)}``
        the n×n diagonal block of dimension d. Includes ``cov_reg`` (≈ sqrt(cov_reg) floor) but
        no observation noise. After ``condition`` it is the conditioned std."""
        phi = basis(phases, self.config)
        n = self.config.n_basis
        out = np.empty((len(phi), N_DIMS))
        for d in range(N_DIMS):
            block = self.cov_w[d * n:(d + 1) * n, d * n:(d + 1) * n]
            out[:, d] = np.einsum("tn,nm,tm->t", phi, block, phi)
        return np.sqrt(np.clip(out, 0.0, None))

    def mean_poses(self, phases: np.ndarray) -> np.ndarray:
        """Mean trajectory as poses (len, 7) ``[p, q]`` wxyz, ``q = q_ref ∘ exp(r)``."""
        return vectors_to_poses(self.mean(phases), self.q_ref)

    def sample(self, rng: np.random.Generator, phases: np.ndarray) -> np.ndarray:
        """One trajectory (len, 6) ``[p, r]``: ``w ~ N(μ_w, Σ_w)``, ``y(z) = Ψ(z)ᵀ w``.
        Uses an eigen-decomposition so a (nearly) singular conditioned Σ_w still samples.
        Convert with ``vectors_to_poses(y, promp.q_ref)`` for poses."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), "
                             f"got {type(rng).__name__}")
        vals, vecs = np.linalg.eigh(self.cov_w)
        noise = rng.standard_normal(len(vals))
        w = self.mean_w + vecs @ (np.sqrt(np.clip(vals, 0.0, None)) * noise)
        return basis(phases, self.config) @ w.reshape(N_DIMS, -1).T

    # -------------------------------------------------------------- conditioning
    def condition(self, phase: float, y_obs: np.ndarray,
                  obs_cov: np.ndarray | None = None) -> "ProMP":
        """Condition on a via-point: ``y(phase) = y_obs`` observed with noise ``N(0, Σ_y)``.

        ``y_obs`` is either a (6,) chart vector ``[p, r]`` or a (7,) pose ``[p, q]`` (wxyz; mapped
        with ``r = log(q_ref⁻¹ ∘ q)``). ``obs_cov`` is Σ_y (6, 6); ``None`` uses
        ``config.obs_noise² · I``. Gaussian conditioning of the weights
        [P13, Sec. 2.2, "Modulation of via-points"]::

            S  = Σ_y + Ψᵀ Σ_w Ψ                    (6×6 innovation covariance)
            K  = Σ_w Ψ S⁻¹                          (computed as Kᵀ = solve(S, Ψᵀ Σ_w))
            μ' = μ_w + K (y* − Ψᵀ μ_w)
            Σ' = Σ_w − K Ψᵀ Σ_w

        Returns a new ``ProMP`` with the same chart and config (its ``std`` is the conditioned
        std). The reference chart is kept, so poses far (≥ π) from ``q_ref`` cannot be reached.
        """
        z = float(phase)
        if not np.isfinite(z):
            raise ValueError(f"condition: phase must be finite, got {phase!r}")
        y = np.asarray(y_obs, dtype=float).reshape(-1)
        if y.shape == (7,):
            y = poses_to_vectors(y[None, :], self.q_ref)[0]
        elif y.shape != (N_DIMS,):
            raise ValueError(f"condition: y_obs must be a (6,) [p, r] vector or a (7,) "
                             f"[x, y, z, qw, qx, qy, qz] pose, got shape {np.shape(y_obs)}")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"condition: y_obs contains NaN/inf: {y}")
        if obs_cov is None:
            sigma_y = self.config.obs_noise ** 2 * np.eye(N_DIMS)
        else:
            sigma_y = np.asarray(obs_cov, dtype=float)
            if sigma_y.shape != (N_DIMS, N_DIMS) or not np.all(np.isfinite(sigma_y)):
                raise ValueError(f"condition: obs_cov must be a finite (6, 6) covariance, got "
                                 f"shape {sigma_y.shape}")
            if not np.allclose(sigma_y, sigma_y.T):
                raise ValueError("condition: obs_cov must be symmetric")
        psi = self.psi(z)                                    # (6n, 6)
        psi_t_cov = psi.T @ self.cov_w                       # Ψᵀ Σ_w  (6, 6n)
        s = sigma_y + psi_t_cov @ psi                        # S
        try:
            k_t = scipy.linalg.solve(s, psi_t_cov, assume_a="pos")   # Kᵀ = S⁻¹ Ψᵀ Σ_w
        except np.linalg.LinAlgError as e:
            raise ValueError(
                "condition: the innovation covariance Σ_y + Ψᵀ Σ_w Ψ is singular; use a positive "
                "obs_noise / obs_cov or fit with cov_reg > 0") from e
        mean_w = self.mean_w + k_t.T @ (y - psi.T @ self.mean_w)
        cov_w = self.cov_w - k_t.T @ psi_t_cov
        return ProMP(config=self.config, q_ref=self.q_ref, mean_w=mean_w, cov_w=cov_w)

    # ------------------------------------------------------------------- I/O
    def save(self, path: str | os.PathLike) -> Path:
        """Write an ``.npz`` of numeric arrays (``q_ref``, ``mean_w``, ``cov_w``,
        ``format_version``) plus ``config_json``, the config as a JSON unicode-string array, so
        ``load`` never unpickles. Written atomically (temp file + fsync + rename) to exactly
        ``path``; returns it."""
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"ProMP.save: path must end in .npz, got {str(path)!r}")
        with atomic_write(path, "wb") as f:
            np.savez(f, format_version=np.array(_FORMAT_VERSION), q_ref=self.q_ref,
                     mean_w=self.mean_w, cov_w=self.cov_w,
                     config_json=np.array(json.dumps(self.config.to_dict(), sort_keys=True)))
        return path

    @staticmethod
    def load(path: str | os.PathLike) -> "ProMP":
        """Read a file written by ``save`` (``allow_pickle=False``)."""
        with np.load(Path(path), allow_pickle=False) as data:
            keys = {"format_version", "q_ref", "mean_w", "cov_w", "config_json"}
            missing = keys - set(data.files)
            if missing:
                raise ValueError(f"ProMP.load: {path} is not a ProMP file (missing "
                                 f"{sorted(missing)}); write it with ProMP.save")
            version = int(data["format_version"])
            if version != _FORMAT_VERSION:
                raise ValueError(f"ProMP.load: {path} has format version {version}; this code "
                                 f"reads version {_FORMAT_VERSION}")
            config = ProMPConfig.from_dict(json.loads(str(data["config_json"])))
            return ProMP(config=config, q_ref=data["q_ref"], mean_w=data["mean_w"],
                         cov_w=data["cov_w"])
