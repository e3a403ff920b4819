"""The engine boundary: one small interface that every physics engine implements.

Task and controller code talks to an :class:`Engine` only; it never imports an engine package.
Conventions (see ``tasks/geometry.py``):

- SI units: metres, kilograms, seconds, radians, newtons, newton-metres.
- Poses are :class:`~resbench.tasks.geometry.Pose` ``(p (3,), q (4,) wxyz)`` in the **world frame**.
- Names are strings. A *body* is a free or static rigid object (``add_box``, ``add_compound_boxes``,
  ``add_mesh``); an *articulation* is anything loaded with ``load_urdf``. A link is addressed as
  ``(articulation_name, link_name)``; link frames are URDF link origins, never inertial frames.
- Joint arrays have shape ``(n,)`` and follow :meth:`Engine.joint_names` (the movable joints in the
  order they appear in the URDF file), on every engine.

Modelling shared by all engines (so a difference between engines is physics, not set-up):

- gravity on; no self-collision inside an articulation unless ``load_urdf(self_collision=True)``
  (then every pair of links not joined directly collides, on both engines);
- every link/body linear and angular damping is 0 (PyBullet's default is 0.04, PhysX's 0.05);
- no joint friction, joint damping or armature from the engine; engine joint motors/drives off
  until :meth:`Engine.set_joint_drives` turns them on;
- two kinds of joint actuation, which add:
  * explicit (``set_joint_torques``, ``set_joint_pd_targets``): a joint torque
    ``tau = tau_ff + clip(kp (q* - q) - kd qd, ±force_limit)`` computed here in Python from the
    engine's state before every physics step, so torque control and PD targets mean the same thing
    on every engine (the Panda's 1 kHz impedance loop uses it);
  * implicit drives (``set_joint_drives`` + ``set_joint_drive_targets``): a spring-damper
    ``tau = K (q* - q_next) - D qd_next`` integrated implicitly, stable for light links at large
    ``dt`` (the hands use it). SAPIEN: PhysX's own articulation joint drives (force mode, SI gains
    as given). PyBullet: its motors are hard velocity constraints (they push with the force limit
    when blocked, not with ``K e``), so the drive is stable PD (Tan, Liu & Turk 2011) computed from
    PyBullet's mass matrix before every step; see ``pybullet_engine.py``;
- restitution 0; sleeping disabled; solver iterations set explicitly by each engine module.
"""

from __future__ import annotations

import difflib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, ClassVar, Sequence

import numpy as np

from resbench.tasks.geometry import Pose

#: Coulomb friction coefficient used for URDF links and the default of the ``add_*`` methods.
DEFAULT_FRICTION = 0.8
#: RGBA default colour of primitive bodies.
DEFAULT_COLOR = (0.6, 0.6, 0.6, 1.0)


class RenderUnavailable(RuntimeError):
    """Rendering was requested but this engine/machine cannot produce images."""


class UnknownNameError(KeyError):
    """A body, articulation, link or joint name that does not exist in the engine's world."""

    def __str__(self) -> str:  # KeyError quotes its message; print it as written instead
        return str(self.args[0]) if self.args else ""


class DuplicateNameError(ValueError):
    """A body or articulation name that is already used in the engine's world."""


def unknown_name(kind: str, name: str, known: Sequence[str]) -> UnknownNameError:
    """Build an :class:`UnknownNameError` that lists close matches (``difflib``)."""
    close = difflib.get_close_matches(name, list(known), n=3)
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return UnknownNameError(
        f"unknown {kind} {name!r}.{hint} Known {kind}s: {sorted(known) if known else 'none'}."
    )


@dataclass(frozen=True)
class Contact:
    """One contact point between two named things ``a`` and ``b`` (see :meth:`Engine.contacts`)."""

    point: np.ndarray
    """(3,) world position of the contact point, metres (on the surface of ``b``)."""
    normal: np.ndarray
    """(3,) unit world normal pointing **from b to a**."""
    normal_force: float
    """Normal contact force magnitude over the last step, N (>= 0)."""
    separation: float
    """Signed distance between the surfaces, m (negative = penetration)."""


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking from ``eye`` at ``target``."""

    name: str
    """Name of the camera (used in logs and video file names)."""
    eye: tuple[float, float, float]
    """World position of the optical centre, m."""
    target: tuple[float, float, float]
    """World point the camera looks at, m."""
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """World up direction (need not be orthogonal to the viewing direction)."""
    width: int = 320
    """Image width, pixels."""
    height: int = 240
    """Image height, pixels."""
    fov_deg: float = 60.0
    """Vertical field of view, degrees."""
    near: float = 0.01
    """Near clipping distance, m."""
    far: float = 10.0
    """Far clipping distance, m."""

    def framing(self, points, margin: float = 0.10) -> "Camera":
        """This camera moved to keep ``points`` (world, m) in view: it looks at their centre
        from the same direction (``eye − target``), at the distance where a sphere around them
        of their largest distance from the centre plus ``margin`` fills the narrower field of
        view — never closer than ``2 margin`` nor farther than it stands now."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        centre = pts.mean(axis=0)
        radius = float(np.max(np.linalg.norm(pts - centre, axis=1))) + margin
        view = np.asarray(self.eye, float) - np.asarray(self.target, float)
        far = float(np.linalg.norm(view))
        half_v = np.radians(self.fov_deg) / 2
        half = min(half_v, np.arctan(np.tan(half_v) * self.width / self.height))
        dist = min(max(radius / np.sin(half), 2 * margin), far)
        eye = centre + view / far * dist
        return replace(self, eye=tuple(eye), target=tuple(centre))

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera {self.name!r}: width/height must be positive, got "
                             f"{self.width}x{self.height}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ValueError(f"camera {self.name!r}: fov_deg must be in (0, 180), got {self.fov_deg}")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"camera {self.name!r}: need 0 < near < far, got {self.near}, {self.far}")


@dataclass
class PdCommand:
    """Engine-side joint PD targets of one articulation (all arrays (n,) in joint order)."""

    q_target: np.ndarray
    """Joint position targets, rad or m."""
    kp: np.ndarray
    """Stiffness, N·m/rad (revolute) or N/m (prismatic)."""
    kd: np.ndarray
    """Damping, N·m·s/rad or N·s/m."""
    force_limit: np.ndarray
    """Absolute limit of the PD torque/force (``inf`` = unlimited)."""

    def torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``clip(kp (q* - q) - kd qd, -force_limit, force_limit)``, shape (n,)."""
        tau = self.kp * (self.q_target - q) - self.kd * qd
        return np.clip(tau, -self.force_limit, self.force_limit)


def make_pd_command(n: int, q_target, kp, kd, force_limit) -> PdCommand:
    """Validate and broadcast the arguments of :meth:`Engine.set_joint_pd_targets`."""
    q_target = np.asarray(q_target, dtype=float).reshape(-1)
    if q_target.shape != (n,):
        raise ValueError(f"q_target must have shape ({n},), got {q_target.shape}")

    def vec(x, what: str) -> np.ndarray:
        a = np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy()
        if np.any(a < 0) or np.any(np.isnan(a)):
            raise ValueError(f"{what} must be >= 0, got {x}")
        return a

    limit = np.inf if force_limit is None else force_limit
    return PdCommand(q_target, vec(kp, "kp"), vec(kd, "kd"), vec(limit, "force_limit"))


@dataclass
class DriveCommand:
    """Implicit joint drives of one articulation (all arrays (n,) in joint order)."""

    kp: np.ndarray
    """Stiffness, N·m/rad or N/m."""
    kd: np.ndarray
    """Damping, N·m·s/rad or N·s/m."""
    force_limit: np.ndarray
    """Absolute limit of the drive torque/force (``inf`` = unlimited)."""
    q_target: np.ndarray | None = None
    """Position targets, rad | m (the joint positions when the drives were turned on, until the
    first ``set_joint_drive_targets``)."""

    def copy(self) -> "DriveCommand":
        """A copy whose target array is not shared (for snapshots)."""
        return DriveCommand(self.kp, self.kd, self.force_limit,
                            None if self.q_target is None else self.q_target.copy())


def make_drive_command(n: int, kp, kd, force_limit) -> DriveCommand:
    """Validate and broadcast the arguments of :meth:`Engine.set_joint_drives`."""
    pd = make_pd_command(n, np.zeros(n), kp, kd, force_limit)
    return DriveCommand(pd.kp, pd.kd, pd.force_limit)


def check_drive_targets(name: str, drive: "DriveCommand | None", n: int, q_target) -> np.ndarray:
    """``q_target`` as a finite (n,) array, or a ValueError saying what is wrong."""
    if drive is None:
        raise ValueError(f"articulation {name!r} has no joint drives; call set_joint_drives first")
    q = np.asarray(q_target, dtype=float).reshape(-1)
    if q.shape != (n,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name!r}: drive targets must be {n} finite numbers, got shape {q.shape}")
    return q


@dataclass
class ArticulationActuation:
    """The actuation state of one articulation, shared by the engine modules."""

    n: int
    """Number of movable joints."""
    tau_ff: np.ndarray = field(default=None)  # type: ignore[assignment]
    """(n,) feed-forward joint torque held until replaced, N·m (or N)."""
    pd: PdCommand | None = None
    """Active PD targets, or None."""
    drive: DriveCommand | None = None
    """Implicit joint drives, or None."""

    def __post_init__(self) -> None:
        if self.tau_ff is None:
            self.tau_ff = np.zeros(self.n)


SOLVERS = ("pgs", "tgs")
"""Constraint solvers an engine may offer (``Engine.__init__``'s ``solver``)."""


class Engine(ABC):
    """A physics world behind one fixed interface (cf. rsl_rl's ``VecEnv``).

    Every method addresses objects by the names given when they were added. Actuation:
    :meth:`set_joint_torques` and :meth:`set_joint_pd_targets` store commands that the engine
    applies before **every** physics sub-step of the following :meth:`step` calls (a zero-order
    hold until the command is replaced; ``set_joint_torques(name, zeros)`` clears the
    feed-forward). If both are set on one articulation, the torques add.
    """

    name: ClassVar[str]
    """Engine id used by :func:`resbench.tasks.sim.make_engine` (``"pybullet"`` | ``"sapien"``)."""
    dt: float
    """Physics step, seconds."""

    @abstractmethod
    def __init__(self, dt: float = 1e-3, gravity=(0.0, 0.0, -9.81), render: bool = False,
                 solver: str | None = None, solver_iterations: int | None = None) -> None:
        """Create an empty world.

        Args:
            dt: physics time step, s (> 0).
            gravity: (3,) world gravity, m/s².
            render: create a renderer and visual shapes. With ``False`` nothing visual is built
                (SAPIEN then needs no Vulkan device) and :meth:`render` raises
                :class:`RenderUnavailable`.
            solver: the constraint solver, one of :data:`SOLVERS`: ``"pgs"`` (projected
                Gauss-Seidel: PhysX's PGS; PyBullet's sequential-impulse solver is one) or
                ``"tgs"`` (PhysX's temporal Gauss-Seidel; PyBullet has none: an error there);
                ``None`` = the engine's default (SAPIEN TGS, PyBullet PGS). A task picks it
                (``Task.physics_solver``).
            solver_iterations: the constraint solver's (position) iterations per step, ≥ 1;
                ``None`` = the engine module's default (SAPIEN 20 position and 1 velocity
                iteration on every body and articulation, PyBullet's ``numSolverIterations``
                50). A task's config picks it per engine
                (``RatedConfig.solver_iterations_for``).
        """

    # ----------------------------------------------------------------------------------- info
    @property
    @abstractmethod
    def version(self) -> str:
        """Version of the engine package, e.g. ``"3.2.7"``."""

    @property
    @abstractmethod
    def can_render(self) -> bool:
        """Whether :meth:`render` returns images."""

    # ---------------------------------------------------------------------------------- build
    @abstractmethod
    def add_ground(self, height: float = 0.0, friction: float = DEFAULT_FRICTION) -> None:
        """Add a static infinite plane ``z = height`` (m), normal +z."""

    @abstractmethod
    def add_box(self, name: str, half_size, pose: Pose, mass: float,
                friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        """Add a solid box.

        Args:
            name: unique body name.
            half_size: (3,) half extents along the body axes, m.
            pose: world pose of the box centre.
            mass: kg; ``0`` makes the box static. Inertia is the solid box's.
            friction: Coulomb coefficient.
            color: RGBA in [0, 1] (used only when rendering).
        """

    @abstractmethod
    def add_compound_boxes(self, name: str, boxes: Sequence[tuple[Sequence[float], Pose]],
                           pose: Pose, mass: float, friction: float = DEFAULT_FRICTION,
                           color=DEFAULT_COLOR) -> None:
        """Add one rigid body made of several boxes (e.g. a block with a square hole).

        Args:
            boxes: ``[(half_size (3,), local_pose), ...]``; local poses in the body frame.
            pose: world pose of the body frame.
            mass: kg, spread with uniform density over the boxes' volume; ``0`` = static.
                (Overlapping boxes count twice; keep them disjoint.)
        """

    @abstractmethod
    def add_mesh(self, name: str, path: str | Path, pose: Pose, mass: float, scale: float = 1.0,
                 friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        """Add a rigid body whose collision shape is the convex hull of a mesh file.

        Args:
            path: mesh file (any format trimesh reads).
            pose: world pose of the mesh frame.
            mass: kg (uniform density over the hull); ``0`` = static.
            scale: uniform scale applied to the mesh vertices.
        """

    @abstractmethod
    def load_urdf(self, name: str, path: str | Path, base_pose: Pose, fixed_base: bool = True,
                  self_collision: bool = False) -> None:
        """Load an articulation from a URDF file (inertias from the file).

        Floating hands use dummy root joints in the URDF; ``fixed_base=False`` gives a free root.
        ``self_collision=True`` makes every pair of links that are not parent and child collide
        (PyBullet ``URDF_USE_SELF_COLLISION_EXCLUDE_PARENT``; PhysX's articulation rule); by
        default links of one articulation never collide with each other.
        """

    @abstractmethod
    def set_friction(self, address: str, friction: float) -> None:
        """Set the Coulomb friction coefficient of a body, of every link of an articulation, or
        of one link (``"articulation/link"``). Two surfaces combine as described by the engine
        module (equal coefficients give that coefficient on both engines)."""

    # ------------------------------------------------------------------------------ queries
    @abstractmethod
    def joint_names(self, name: str) -> list[str]:
        """Movable joints of articulation ``name`` in URDF order; every joint array uses it."""

    @abstractmethod
    def link_names(self, name: str) -> list[str]:
        """All links of articulation ``name`` (root first)."""

    @abstractmethod
    def get_joint_state(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(q (n,), qd (n,))``: joint positions (rad | m) and velocities (rad/s | m/s)."""

    @abstractmethod
    def set_joint_state(self, name: str, q, qd=None) -> None:
        """Teleport the joints to ``q`` (n,) with velocity ``qd`` (n,) (default 0). For resets."""

    @abstractmethod
    def set_joint_torques(self, name: str, tau) -> None:
        """Command joint torques ``tau`` (n,), N·m (N for prismatic); held until replaced."""

    @abstractmethod
    def set_joint_pd_targets(self, name: str, q_target, kp, kd, force_limit=None) -> None:
        """Command joint PD targets: ``tau = clip(kp (q_target - q) - kd qd, ±force_limit)``.

        Args:
            q_target: (n,) targets, rad | m.
            kp, kd: scalars or (n,) gains (N·m/rad, N·m·s/rad).
            force_limit: scalar or (n,) absolute torque limit, or None for unlimited.

        The law is evaluated explicitly from the state at the start of each physics step (on
        every engine alike), so it is stable only while ``dt kd / m < 2`` and
        ``dt sqrt(kp / m) < 2`` for the joint's effective inertia ``m`` (kg·m² or kg).
        """

    @abstractmethod
    def clear_joint_pd_targets(self, name: str) -> None:
        """Remove the PD targets of articulation ``name`` (feed-forward torques stay)."""

    @abstractmethod
    def set_joint_drives(self, name: str, kp, kd, force_limit=None) -> None:
        """Turn on implicit joint drives on every movable joint of articulation ``name``.

        Args:
            kp: scalar or (n,) stiffness, N·m/rad (revolute) or N/m (prismatic); 0 = undriven.
            kd: scalar or (n,) damping, N·m·s/rad or N·s/m.
            force_limit: scalar or (n,) absolute limit of the drive torque/force, or None.

        The drive pulls the joint to the target of :meth:`set_joint_drive_targets` (the current
        position when none was set yet) as ``tau = K (q* - q) - D qd`` evaluated implicitly (at
        the end of the step), so it stays stable for any ``dt`` and link inertia. Explicit
        torques and PD targets still add to it.
        """

    @abstractmethod
    def set_joint_drive_targets(self, name: str, q_target) -> None:
        """Set the drives' position targets ``q_target`` (n,), rad | m, held until replaced
        (target velocity 0). Needs :meth:`set_joint_drives` first."""

    @abstractmethod
    def get_link_pose(self, name: str, link: str) -> Pose:
        """World pose of the URDF link frame (not the inertial frame)."""

    @abstractmethod
    def get_link_velocity(self, name: str, link: str) -> tuple[np.ndarray, np.ndarray]:
        """``(v (3,), w (3,))``: world linear velocity of the link origin (m/s), angular (rad/s)."""

    @abstractmethod
    def get_body_pose(self, name: str) -> Pose:
        """World pose of a body's frame (the frame given at creation)."""

    @abstractmethod
    def set_body_pose(self, name: str, pose: Pose) -> None:
        """Teleport a body; its velocity is set to zero."""

    @abstractmethod
    def get_body_velocity(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(v (3,), w (3,))``: world linear velocity of the body-frame origin, angular velocity."""

    @abstractmethod
    def set_root_pose(self, name: str, pose: Pose) -> None:
        """Teleport the root (base link frame) of an articulation."""

    # ------------------------------------------------------------------------------ stepping
    @abstractmethod
    def step(self, n: int = 1) -> None:
        """Advance the world by ``n`` physics steps of ``dt`` seconds, applying the actuation."""

    def torque_loop(self, name: str, torque: Callable[[np.ndarray, np.ndarray], np.ndarray],
                    n: int) -> None:
        """``n`` physics steps of a joint-torque controller on articulation ``name`` (a 1 kHz
        law): each step is ``q, qd = get_joint_state(name)``, ``set_joint_torques(name,
        torque(q, qd))``, ``step(1)``, with exactly their effect (the last torque stays held
        for later steps). ``torque`` must return a new float64 array of shape (n,) and must not
        use the engine. Engines override it with the loop inlined (every lookup bound once)
        where the articulation is the only one actuated; this default composes the public
        methods. A ``torque`` may also carry ``float32_out``, a float32 (n,) array that each
        call fills with its result as float32 and that accepts float32 ``q``, ``qd`` (widened
        exactly): an engine whose state and torques are float32 (SAPIEN) then skips its three
        conversions a step."""
        for _ in range(n):
            q, qd = self.get_joint_state(name)
            self.set_joint_torques(name, torque(q, qd))
            self.step(1)

    def in_contact(self, a: str, b: str) -> bool:
        """Whether ``contacts(a, b)`` is non-empty (the tasks' touch tests), without building
        the contact points where an engine can tell sooner."""
        return bool(self.contacts(a, b))

    @abstractmethod
    def contacts(self, a: str, b: str) -> list[Contact]:
        """Contact points of the last step between ``a`` and ``b``.

        ``a``/``b``: a body name, an articulation name (any of its links) or
        ``"articulation/link"``. Normals point from ``b`` to ``a``.
        """

    def net_contact_force(self, a: str, b: str) -> np.ndarray:
        """(3,) sum of the **normal** contact forces on ``a`` from ``b`` over the last step,
        world frame, N (zero when they do not touch). Friction forces are left out on every
        engine alike: PhysX's CPU contact reports carry normal impulses only."""
        total = np.zeros(3)
        for c in self.contacts(a, b):
            total += c.normal_force * c.normal
        return total

    @abstractmethod
    def snapshot(self) -> object:
        """Opaque in-memory state of every body and joint, and of the actuation commands."""

    @abstractmethod
    def restore(self, snap: object) -> None:
        """Return to a state taken with :meth:`snapshot` on this engine instance."""

    @abstractmethod
    def render(self, camera: Camera) -> np.ndarray:
        """RGB image ``(camera.height, camera.width, 3)`` uint8, or raise :class:`RenderUnavailable`."""

    @abstractmethod
    def close(self) -> None:
        """Release the engine's resources; the instance is unusable afterwards."""

    # ------------------------------------------------------------------- speed measurement
    def raw_torque_replay(self, name: str, torques, read: bool = False) -> Callable[[], None]:
        """A function that sends ``torques`` (one (n,) array per physics step) to articulation
        ``name`` and steps, by the engine's own calls only; with ``read`` each step also reads
        the joint state with the call ``torque_loop`` uses, its result unused: the least engine
        I/O a feedback torque loop through the engine's Python API makes. The reference of
        ``benchmark bench env-speed``."""
        raise NotImplementedError(f"{type(self).__name__} has no raw torque replay")

    def time_torque_loop(self, name: str, torque: Callable, steps: int) -> dict[str, float]:
        """µs per call of each part of a 1 kHz torque loop on ``name`` (``state``: the joint
        read, ``law``: ``torque(q, qd)``, ``send``, ``step``; the engine's own calls, each
        timed by ``perf_counter``), over ``steps`` physics steps."""
        raise NotImplementedError(f"{type(self).__name__} has no timed torque loop")

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ------------------------------------------------------------------------------------ helpers
def box_inertia(mass: float, half_size) -> np.ndarray:
    """Principal inertia (3,) of a solid box, kg·m²: ``I_x = m/12 (l_y² + l_z²)``, ``l = 2 h``."""
    lx, ly, lz = 2.0 * np.asarray(half_size, dtype=float)
    return mass / 12.0 * np.array([ly**2 + lz**2, lx**2 + lz**2, lx**2 + ly**2])


def compound_box_inertia(mass: float, boxes) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (3,) and inertia tensor (3, 3) about it, in the body frame, of several
    solid boxes of uniform density and total ``mass`` (parallel-axis theorem:
    ``I = Σ R_i I_i R_iᵀ + m_i (|c_i|² 1 - c_i c_iᵀ)`` with ``c_i`` relative to the COM)."""
    from resbench.tasks.geometry import quat_to_matrix

    vols = np.array([np.prod(2.0 * np.asarray(h, dtype=float)) for h, _ in boxes])
    if np.any(vols <= 0):
        raise ValueError(f"every box needs positive half sizes, got {[h for h, _ in boxes]}")
    masses = mass * vols / vols.sum()
    centres = np.array([np.asarray(p.p, dtype=float) for _, p in boxes])
    com = masses @ centres / mass
    inertia = np.zeros((3, 3))
    for (h, p), m_i, c in zip(boxes, masses, centres):
        r = quat_to_matrix(np.asarray(p.q, dtype=float))
        d = c - com
        inertia += r @ np.diag(box_inertia(m_i, h)) @ r.T + m_i * (d @ d * np.eye(3) - np.outer(d, d))
    return com, inertia


def principal_axes(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of a symmetric inertia tensor: ``(diag (3,), quat wxyz (4,))`` with
    ``I = R diag Rᵀ`` and ``R`` a proper rotation."""
    from resbench.tasks.geometry import matrix_to_quat

    eig, vecs = np.linalg.eigh(inertia)
    if np.linalg.det(vecs) < 0:
        vecs[:, 2] = -vecs[:, 2]
    return eig, matrix_to_quat(vecs)


def urdf_movable_joints(path: str | Path) -> list[str]:
    """Names of the non-fixed joints of a URDF, in file order (the engines' joint order).

    Also rejects links that have collision shapes and an explicit zero mass: PyBullet and SAPIEN
    would each invent a different mass for them (a zero-mass ``HeldBlock`` URDF is meant for
    controller models such as pinocchio's, not for an engine).
    """
    import xml.etree.ElementTree as ET

    root = ET.parse(str(path)).getroot()
    for link in root.findall("link"):
        mass = link.find("inertial/mass")
        if mass is not None and float(mass.get("value", "0")) == 0 and link.find("collision") is not None:
            raise ValueError(f"{path}: link {link.get('name')!r} has collision shapes and zero mass; "
                             "engines need a positive mass (zero-mass URDFs are for controller models)")
    return [j.get("name") for j in root.findall("joint") if j.get("type") not in ("fixed", "floating")]


def split_link_address(address: str) -> tuple[str, str | None]:
    """``"art/link"`` -> ``("art", "link")``; ``"name"`` -> ``("name", None)``."""
    if "/" in address:
        art, link = address.split("/", 1)
        return art, link
    return address, None


class EngineCommon:
    """Bookkeeping shared by the engine implementations: the name → object tables and the info
    properties. An engine sets ``_bodies``, ``_arts`` (dicts) and ``_render`` in ``__init__``."""

    _bodies: dict
    _arts: dict
    _actuated: list
    _render: bool

    def _init_common(self, dt: float, render: bool, solver: str | None = None,
                     supported: tuple[str, ...] = SOLVERS,
                     solver_iterations: int | None = None, default_iterations: int = 1) -> None:
        """Validate ``dt``, ``solver`` and ``solver_iterations`` and set up the shared tables
        (``self.solver_iterations``: the count this engine steps with, ``default_iterations``
        when None); the first thing an engine's __init__ does."""
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        if solver_iterations is not None and (
                isinstance(solver_iterations, bool) or not isinstance(solver_iterations, int)
                or not 1 <= solver_iterations <= 255):
            raise ValueError(f"solver_iterations must be an integer in [1, 255] (None = the "
                             f"engine's default), got {solver_iterations!r}")
        self.solver_iterations = int(solver_iterations or default_iterations)
        if solver is not None and solver not in supported:
            raise ValueError(f"{type(self).__name__} has no solver {solver!r}; it has "
                             f"{', '.join(supported)} (None = its default)")
        self.dt = float(dt)
        self._render = bool(render)
        self._bodies = {}
        self._arts = {}
        self._actuated = []

    @property
    def version(self) -> str:
        import importlib.metadata

        return importlib.metadata.version(self.name)

    @property
    def can_render(self) -> bool:
        return self._render

    def _check_new(self, name: str) -> None:
        if name in self._bodies or name in self._arts:
            raise DuplicateNameError(f"name {name!r} is already used by a body or articulation")

    def _body(self, name: str):
        try:
            return self._bodies[name]
        except KeyError:
            raise unknown_name("body", name, list(self._bodies)) from None

    def _art(self, name: str):
        try:
            return self._arts[name]
        except KeyError:
            raise unknown_name("articulation", name, list(self._arts)) from None

    # The PD command is engine-independent (computed in Python, applied in ``step``); an
    # engine's articulation record carries it as ``art.act.pd``.
    def set_joint_pd_targets(self, name: str, q_target, kp, kd, force_limit=None) -> None:
        art = self._art(name)
        art.act.pd = make_pd_command(art.act.n, q_target, kp, kd, force_limit)
        if art not in self._actuated:
            self._actuated.append(art)

    def clear_joint_pd_targets(self, name: str) -> None:
        self._art(name).act.pd = None
