"""PyBullet (``DIRECT``, CPU) implementation of :class:`~resbench.tasks.sim.base.Engine`.

This is the only module, besides ``sapien_engine.py``, that imports an engine. PyBullet
quaternions are xyzw; they are converted to/from wxyz here (``_xyzw``/``_wxyz``) and nowhere else.

Modelling choices (see ``base.py`` for the ones shared by all engines):

- ``numSolverIterations = 50`` (PyBullet's default, written out), ``numSubSteps = 0``, one
  ``stepSimulation`` per ``dt``; deterministic overlapping pairs on.
- URDFs load with ``URDF_USE_INERTIA_FROM_FILE`` (otherwise PyBullet recomputes inertias from
  the collision shapes) and without ``URDF_USE_SELF_COLLISION`` unless ``self_collision=True``
  (then with ``URDF_USE_SELF_COLLISION_EXCLUDE_PARENT``, PhysX's rule).
- Implicit drives (``set_joint_drives``). PyBullet's own position motors are hard velocity
  constraints per joint (``v* = kp_pb e / dt + (1 - kd_pb) v``): mapped from SI gains they ignore
  the coupling between links, and whatever the mapping, against a contact they push with their
  force limit, not with the spring's ``K e``. Stable PD as a joint torque (Tan, Liu & Turk 2011)
  is coupled, but blind to contacts: blocked, it pushes with ``K e · m / (m + dt D)``, a small
  fraction of ``K e`` for a light finger. So the drive here is both: a backward-Euler PD step of
  the whole articulation predicts the next joint velocities, and PyBullet's velocity motors are
  told to reach them, each bounded by the drive force, solved together with the contacts::

      e    = q* - q
      qdd  = (M(q) + dt² K + dt D)^-1 (K (e - dt qd) - D qd - c(q, qd) + tau_other)
      v*   = qd + dt qdd                                   # VELOCITY_CONTROL target
      tau  = K (e - dt qd - dt² qdd) - D (qd + dt qdd)     # the implicit drive force
      bound = min(force_limit, max(1.05 |tau|, |K e - D qd|))

  with ``M`` PyBullet's joint-space mass matrix, ``c`` its bias forces (Coriolis + gravity,
  inverse dynamics at zero acceleration) and ``tau_other`` the explicit torques of the same step.
  In free motion the motors reach ``v*`` (coupled backward Euler, stable for any gains); blocked
  by a contact they saturate at ``|K e|``, the spring's force (tested). Backward Euler damps a
  little more than PhysX's drives, which track the continuous-time response closely: measured on
  a two-link finger-like chain at ``dt = 1/240 s`` the overshoot is 5 % lower at ``ω dt ≈ 0.03``,
  8–10 % lower at ``ω dt ≈ 0.05`` and 16–21 % lower at ``ω dt ≈ 0.1`` (rise times within 2–7 %);
  the hands' drives are overdamped (``τ = D / K`` ≫ dt), where the two agree within 10 %.
  Fixed-base articulations only (the hands' floating wrist is six URDF joints).
- Joint motors are disabled once at load (``VELOCITY_CONTROL`` with force 0); actuation is then
  ``TORQUE_CONTROL``, re-sent before every ``stepSimulation`` (PyBullet clears it after each).
- Link damping 0 (PyBullet's default is 0.04), joint damping 0, restitution 0.
- Friction: PyBullet combines two surfaces' coefficients by **product**, PhysX by **average**.
  Each surface is given ``sqrt(mu)`` so that PyBullet's combined coefficient is the geometric
  mean ``sqrt(mu_a mu_b)``: equal to PhysX's average when both surfaces have the same ``mu``,
  and within a few percent for nearby values.
- PyBullet reports base poses of its *inertial* frame; every pose here is the URDF/body frame
  (converted with the local inertial frame from ``getDynamicsInfo``).
"""

from __future__ import annotations

import math
import time
import weakref
from itertools import chain
from operator import itemgetter
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import pybullet as p

from resbench.tasks.geometry import Pose, cross3
from resbench.tasks.sim.base import (
    DEFAULT_COLOR,
    DEFAULT_FRICTION,
    ArticulationActuation,
    Camera,
    Contact,
    Engine,
    EngineCommon,
    RenderUnavailable,
    box_inertia,
    compound_box_inertia,
    principal_axes,
    check_drive_targets,
    make_drive_command,
    split_link_address,
    unknown_name,
    urdf_movable_joints,
)

_FIRST, _SECOND = itemgetter(0), itemgetter(1)

#: Constraint-solver iterations per step (PyBullet's default, set explicitly).
SOLVER_ITERATIONS = 50


def _xyzw(q_wxyz) -> list[float]:
    return [float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]), float(q_wxyz[0])]


def _wxyz(q_xyzw) -> np.ndarray:
    return np.array([q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2]])


def _surface_friction(mu: float) -> float:
    if mu < 0:
        raise ValueError(f"friction must be >= 0, got {mu}")
    return math.sqrt(mu)


@dataclass
class _Body:
    uid: int
    inertial: Pose | None
    """Local inertial frame in the body frame, or None when it is the identity."""
    static: bool


@dataclass
class _Articulation:
    uid: int
    joint_names: list[str]
    joint_indices: list[int]
    link_index: dict[str, int]
    base_inertial: Pose
    act: ArticulationActuation
    fixed_base: bool
    dof_order: np.ndarray
    """URDF-order joint arrays to PyBullet's dof order (increasing joint index):
    ``q_pybullet = q[dof_order]``."""
    dof_inverse: np.ndarray
    """The inverse permutation: ``q = q_pybullet[dof_inverse]``."""
    tau_list: list[float] = field(default_factory=list)
    drive_terms: tuple | None = None
    """``_drive_motors``' per-drive constants, with the drive they were computed for."""


@dataclass(frozen=True)
class _Snapshot:
    state_id: int
    actuation: dict[str, tuple[np.ndarray, object, object]]


class PyBulletEngine(EngineCommon, Engine):
    """PyBullet in ``DIRECT`` mode; see the module docstring for the modelling."""

    name: ClassVar[str] = "pybullet"

    def __init__(self, dt: float = 1e-3, gravity=(0.0, 0.0, -9.81), render: bool = False,
                 solver: str | None = None, solver_iterations: int | None = None) -> None:
        # PyBullet's constraint solver is sequential impulse, a projected Gauss-Seidel.
        self._init_common(dt, render, solver, supported=("pgs",),
                          solver_iterations=solver_iterations,
                          default_iterations=SOLVER_ITERATIONS)
        self._cid = p.connect(p.DIRECT)
        if self._cid < 0:
            raise RuntimeError("pybullet.connect(DIRECT) failed")
        cid = self._cid
        p.setGravity(*[float(g) for g in gravity], physicsClientId=cid)
        p.setTimeStep(self.dt, physicsClientId=cid)
        p.setPhysicsEngineParameter(numSolverIterations=self.solver_iterations, numSubSteps=0,
                                    deterministicOverlappingPairs=1, physicsClientId=cid)
        self._snapshot_finalizers: list[weakref.finalize] = []

    def _link(self, art: _Articulation, name: str, link: str) -> int:
        try:
            return art.link_index[link]
        except KeyError:
            raise unknown_name(f"link of {name!r}", link, list(art.link_index)) from None

    # ---------------------------------------------------------------------------------- build
    def add_ground(self, height: float = 0.0, friction: float = DEFAULT_FRICTION) -> None:
        self._check_new("ground")
        cid = self._cid
        col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        vis = (p.createVisualShape(p.GEOM_PLANE, rgbaColor=[0.9, 0.9, 0.9, 1], physicsClientId=cid)
               if self._render else -1)
        uid = p.createMultiBody(0.0, col, vis, basePosition=[0, 0, float(height)], physicsClientId=cid)
        p.changeDynamics(uid, -1, lateralFriction=_surface_friction(friction), restitution=0.0,
                         physicsClientId=cid)
        self._bodies["ground"] = _Body(uid, None, True)

    def _create_rigid(self, name: str, col: int, vis: int, pose: Pose, mass: float,
                      com: np.ndarray, inertia: np.ndarray, friction: float) -> None:
        """Create a multibody with an explicit inertial frame (COM + principal axes)."""
        if mass < 0:
            raise ValueError(f"body {name!r}: mass must be >= 0 kg (0 = static), got {mass}")
        static = mass == 0
        if static:
            inertial = Pose(np.zeros(3), np.array([1.0, 0, 0, 0]))
            diag = np.zeros(3)
        else:
            diag, q_axes = principal_axes(inertia)
            inertial = Pose(np.asarray(com, dtype=float), q_axes)
        cid = self._cid
        uid = p.createMultiBody(
            float(mass), col, vis, basePosition=[float(x) for x in pose.p],
            baseOrientation=_xyzw(pose.q),
            baseInertialFramePosition=[float(x) for x in inertial.p],
            baseInertialFrameOrientation=_xyzw(inertial.q), physicsClientId=cid)
        kw = dict(lateralFriction=_surface_friction(friction), restitution=0.0, linearDamping=0.0,
                  angularDamping=0.0, physicsClientId=cid)
        if not static:
            kw["localInertiaDiagonal"] = [float(x) for x in diag]
        p.changeDynamics(uid, -1, **kw)
        identity = np.allclose(inertial.p, 0) and np.allclose(inertial.q, [1, 0, 0, 0])
        self._bodies[name] = _Body(uid, None if identity else inertial, static)

    def add_box(self, name: str, half_size, pose: Pose, mass: float,
                friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        self._check_new(name)
        h = [float(x) for x in half_size]
        cid = self._cid
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=h, physicsClientId=cid)
        vis = (p.createVisualShape(p.GEOM_BOX, halfExtents=h, rgbaColor=list(color), physicsClientId=cid)
               if self._render else -1)
        self._create_rigid(name, col, vis, pose, mass, np.zeros(3), np.diag(box_inertia(mass, h)), friction)

    def add_compound_boxes(self, name: str, boxes, pose: Pose, mass: float,
                           friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        self._check_new(name)
        if not boxes:
            raise ValueError(f"body {name!r}: add_compound_boxes needs at least one box")
        cid = self._cid
        halfs = [[float(x) for x in h] for h, _ in boxes]
        pos = [[float(x) for x in lp.p] for _, lp in boxes]
        orn = [_xyzw(lp.q) for _, lp in boxes]
        col = p.createCollisionShapeArray([p.GEOM_BOX] * len(boxes), halfExtents=halfs,
                                          collisionFramePositions=pos,
                                          collisionFrameOrientations=orn, physicsClientId=cid)
        vis = -1
        if self._render:
            vis = p.createVisualShapeArray([p.GEOM_BOX] * len(boxes), halfExtents=halfs,
                                           visualFramePositions=pos, visualFrameOrientations=orn,
                                           rgbaColors=[list(color)] * len(boxes), physicsClientId=cid)
        com, inertia = compound_box_inertia(mass, boxes) if mass > 0 else (np.zeros(3), np.zeros((3, 3)))
        self._create_rigid(name, col, vis, pose, mass, com, inertia, friction)

    def add_mesh(self, name: str, path, pose: Pose, mass: float, scale: float = 1.0,
                 friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        import trimesh

        from resbench.tasks.robots.assets import pybullet_readable_mesh

        self._check_new(name)
        obj = pybullet_readable_mesh(path)
        cid = self._cid
        s = [float(scale)] * 3
        col = p.createCollisionShape(p.GEOM_MESH, fileName=str(obj), meshScale=s, physicsClientId=cid)
        vis = (p.createVisualShape(p.GEOM_MESH, fileName=str(obj), meshScale=s, rgbaColor=list(color),
                                   physicsClientId=cid) if self._render else -1)
        com, inertia = np.zeros(3), np.zeros((3, 3))
        if mass > 0:
            hull = trimesh.load(str(obj), force="mesh").convex_hull
            hull.apply_scale(scale)
            hull.density = mass / hull.volume
            com, inertia = hull.center_mass, hull.moment_inertia
        self._create_rigid(name, col, vis, pose, mass, com, inertia, friction)

    def load_urdf(self, name: str, path, base_pose: Pose, fixed_base: bool = True,
                  self_collision: bool = False) -> None:
        self._check_new(name)
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"URDF not found: {path}")
        cid = self._cid
        flags = p.URDF_USE_INERTIA_FROM_FILE
        if self_collision:
            flags |= p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        uid = p.loadURDF(str(path), [float(x) for x in base_pose.p], _xyzw(base_pose.q),
                         useFixedBase=bool(fixed_base), flags=flags, physicsClientId=cid)
        by_name: dict[str, int] = {}
        link_index: dict[str, int] = {p.getBodyInfo(uid, physicsClientId=cid)[0].decode(): -1}
        for j in range(p.getNumJoints(uid, physicsClientId=cid)):
            info = p.getJointInfo(uid, j, physicsClientId=cid)
            link_index[info[12].decode()] = j
            if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                by_name[info[1].decode()] = j
        names = [n for n in urdf_movable_joints(path) if n in by_name]
        if sorted(names) != sorted(by_name):
            raise RuntimeError(f"{path}: PyBullet's movable joints {sorted(by_name)} differ from the "
                               f"URDF's {sorted(names)}")
        indices = [by_name[n] for n in names]
        mu = _surface_friction(DEFAULT_FRICTION)
        for link in link_index.values():
            p.changeDynamics(uid, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             lateralFriction=mu, restitution=0.0, physicsClientId=cid)
        # disable the default velocity motors once, so TORQUE_CONTROL acts alone
        p.setJointMotorControlArray(uid, indices, p.VELOCITY_CONTROL, forces=[0.0] * len(indices),
                                    physicsClientId=cid)
        info = p.getDynamicsInfo(uid, -1, physicsClientId=cid)
        base_inertial = Pose(np.array(info[3]), _wxyz(info[4]))
        self._arts[name] = _Articulation(uid, names, indices, link_index, base_inertial,
                                         ArticulationActuation(len(indices)), bool(fixed_base),
                                         np.argsort(indices), np.argsort(np.argsort(indices)))

    def set_friction(self, address: str, friction: float) -> None:
        uid, link = self._resolve_contact(address)
        links = [link] if link is not None else (
            list(self._arts[address].link_index.values()) if address in self._arts else [-1])
        mu = _surface_friction(friction)
        for index in links:
            p.changeDynamics(uid, index, lateralFriction=mu, physicsClientId=self._cid)

    def set_joint_drives(self, name: str, kp, kd, force_limit=None) -> None:
        art = self._art(name)
        if not art.fixed_base:
            raise ValueError(f"{name!r}: joint drives need a fixed-base articulation on PyBullet "
                             "(give a floating robot URDF root joints instead)")
        drive = make_drive_command(art.act.n, kp, kd, force_limit)
        drive.q_target = self._joint_state(art)[0]
        art.act.drive = drive
        if art not in self._actuated:
            self._actuated.append(art)

    def set_joint_drive_targets(self, name: str, q_target) -> None:
        art = self._arts.get(name) or self._art(name)
        targets = check_drive_targets(name, art.act.drive, art.act.n, q_target)
        art.act.drive.q_target = targets

    def _drive_motors(self, art: _Articulation, q: np.ndarray, qd: np.ndarray,
                      tau_other: np.ndarray) -> None:
        """Command the velocity motors that realise the implicit drive (module docstring)."""
        d, dt, cid = art.act.drive, self.dt, self._cid
        terms = art.drive_terms
        if terms is None or terms[0] is not d:  # per drive: what does not change step to step
            n = art.act.n
            inv = art.dof_inverse
            terms = art.drive_terms = (
                d, np.diag(dt * dt * d.kp + dt * d.kd), (d.kp == 0) & (d.kd == 0),
                (inv[:, None] * n + inv[None, :]).ravel(), (n, n), [0.0] * n)
        _, damping, unactuated, mass_order, shape, zeros = terms
        order = art.dof_order
        qp, qdp = q[order].tolist(), qd[order].tolist()
        # PyBullet's dof order back to the URDF's (the same values as mass[ix_(inv, inv)])
        mass = np.fromiter(chain.from_iterable(p.calculateMassMatrix(
            art.uid, qp, physicsClientId=cid)), float, len(mass_order))[mass_order].reshape(shape)
        bias = np.array(p.calculateInverseDynamics(art.uid, qp, qdp, zeros,
                                                   physicsClientId=cid))[art.dof_inverse]
        K, D = d.kp, d.kd
        e = d.q_target - q
        e_next = e - dt * qd
        d_qd = D * qd
        qdd = np.linalg.solve(mass + damping, K * e_next - d_qd - bias + tau_other)
        v_next = qd + dt * qdd
        tau = K * (e_next - dt * dt * qdd) - D * v_next
        bound = np.minimum(d.force_limit, np.maximum(1.05 * np.abs(tau), np.abs(K * e - d_qd)))
        bound[unactuated] = 0.0
        p.setJointMotorControlArray(art.uid, art.joint_indices, p.VELOCITY_CONTROL,
                                    targetVelocities=v_next.tolist(), forces=bound.tolist(),
                                    physicsClientId=cid)

    def _motors_off(self, art: _Articulation) -> None:
        p.setJointMotorControlArray(art.uid, art.joint_indices, p.VELOCITY_CONTROL,
                                    forces=[0.0] * len(art.joint_indices), physicsClientId=self._cid)

    # ------------------------------------------------------------------------------ queries
    def joint_names(self, name: str) -> list[str]:
        return list(self._art(name).joint_names)

    def link_names(self, name: str) -> list[str]:
        return list(self._art(name).link_index)

    def get_joint_state(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return self._joint_state(self._arts.get(name) or self._art(name))

    def set_joint_state(self, name: str, q, qd=None) -> None:
        art = self._art(name)
        n = len(art.joint_indices)
        q = np.asarray(q, dtype=float).reshape(-1)
        qd = np.zeros(n) if qd is None else np.asarray(qd, dtype=float).reshape(-1)
        if q.shape != (n,) or qd.shape != (n,):
            raise ValueError(f"{name!r}: q and qd must have shape ({n},), got {q.shape}, {qd.shape}")
        cid = self._cid
        for j, qi, qdi in zip(art.joint_indices, q.tolist(), qd.tolist()):
            p.resetJointState(art.uid, j, qi, qdi, physicsClientId=cid)

    def set_joint_torques(self, name: str, tau) -> None:
        art = self._arts.get(name) or self._art(name)
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (art.act.n,):
            raise ValueError(f"{name!r}: tau must have shape ({art.act.n},), got {tau.shape}")
        art.act.tau_ff = tau
        art.tau_list = tau.tolist()
        if art not in self._actuated:
            self._actuated.append(art)

    def _link_frame(self, art: _Articulation, index: int) -> tuple[Pose, tuple, tuple]:
        """(link-frame pose, COM linear velocity, angular velocity) of link ``index``."""
        cid = self._cid
        if index == -1:
            pos, orn = p.getBasePositionAndOrientation(art.uid, physicsClientId=cid)
            v, w = p.getBaseVelocity(art.uid, physicsClientId=cid)
            com = Pose(np.array(pos), _wxyz(orn))
            return com * art.base_inertial.inv(), v, w
        s = p.getLinkState(art.uid, index, computeLinkVelocity=1, computeForwardKinematics=1,
                           physicsClientId=cid)
        return Pose(np.array(s[4]), _wxyz(s[5])), s[6], s[7]

    def get_link_pose(self, name: str, link: str) -> Pose:
        art = self._art(name)
        index = self._link(art, name, link)
        if index == -1:
            return self._link_frame(art, -1)[0]
        s = p.getLinkState(art.uid, index, computeForwardKinematics=1, physicsClientId=self._cid)
        return Pose(np.array(s[4]), _wxyz(s[5]))

    def get_link_velocity(self, name: str, link: str) -> tuple[np.ndarray, np.ndarray]:
        art = self._art(name)
        index = self._link(art, name, link)
        cid = self._cid
        if index == -1:
            pose, v, w = self._link_frame(art, -1)
            com = p.getBasePositionAndOrientation(art.uid, physicsClientId=cid)[0]
        else:
            s = p.getLinkState(art.uid, index, computeLinkVelocity=1, computeForwardKinematics=1,
                               physicsClientId=cid)
            pose, v, w, com = Pose(np.array(s[4]), _wxyz(s[5])), s[6], s[7], s[0]
        # PyBullet reports the COM velocity; move it to the link origin: v_o = v_c + w x (o - c)
        w = np.array(w)
        return np.array(v) + cross3(w, pose.p - np.array(com)), w

    def get_body_pose(self, name: str) -> Pose:
        body = self._bodies.get(name) or self._body(name)
        pos, orn = p.getBasePositionAndOrientation(body.uid, physicsClientId=self._cid)
        pose = Pose(np.array(pos), _wxyz(orn))
        return pose if body.inertial is None else pose * body.inertial.inv()

    def set_body_pose(self, name: str, pose: Pose) -> None:
        body = self._body(name)
        com = pose if body.inertial is None else pose * body.inertial
        cid = self._cid
        p.resetBasePositionAndOrientation(body.uid, [float(x) for x in com.p], _xyzw(com.q),
                                          physicsClientId=cid)
        if not body.static:
            p.resetBaseVelocity(body.uid, [0, 0, 0], [0, 0, 0], physicsClientId=cid)

    def get_body_velocity(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        body = self._body(name)
        v, w = p.getBaseVelocity(body.uid, physicsClientId=self._cid)
        v, w = np.array(v), np.array(w)
        if body.inertial is not None:
            pose = self.get_body_pose(name)
            com = pose.transform_point(body.inertial.p)
            v = v + cross3(w, pose.p - com)
        return v, w

    def set_root_pose(self, name: str, pose: Pose) -> None:
        art = self._art(name)
        com = pose * art.base_inertial
        p.resetBasePositionAndOrientation(art.uid, [float(x) for x in com.p], _xyzw(com.q),
                                          physicsClientId=self._cid)

    # ------------------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        cid = self._cid
        actuated = self._actuated
        for _ in range(n):
            for art in actuated:
                pd, drive = art.act.pd, art.act.drive
                if pd is None and drive is None:
                    tau = art.tau_list
                else:
                    q, qd = self._joint_state(art)
                    tau = art.act.tau_ff if pd is None else art.act.tau_ff + pd.torque(q, qd)
                    if drive is not None:
                        self._drive_motors(art, q, qd, tau)
                    tau = tau.tolist()
                p.setJointMotorControlArray(art.uid, art.joint_indices, p.TORQUE_CONTROL,
                                            forces=tau, physicsClientId=cid)
            p.stepSimulation(physicsClientId=cid)

    def torque_loop(self, name: str, torque, n: int) -> None:
        """``Engine.torque_loop`` with the loop inlined while ``name`` is the only actuated
        articulation and has no PD targets or drives: ``getJointStates``, then
        ``setJointMotorControlArray`` and ``stepSimulation`` directly (what ``step(1)`` does for
        it); the last torque is held as ``set_joint_torques`` holds it. Otherwise (and for a
        first step that registers the torques) it takes the base loop."""
        art = self._arts.get(name) or self._art(name)
        done = 0
        while done < n and not (len(self._actuated) == 1 and self._actuated[0] is art
                                and art.act.pd is None and art.act.drive is None):
            Engine.torque_loop(self, name, torque, 1)
            done += 1
        if done == n:
            return
        uid, idx, cid, shape = art.uid, art.joint_indices, self._cid, (art.act.n,)
        get, send, advance = p.getJointStates, p.setJointMotorControlArray, p.stepSimulation
        mode, first, second, array = p.TORQUE_CONTROL, _FIRST, _SECOND, np.array
        for _ in range(n - done):
            states = get(uid, idx, physicsClientId=cid)
            tau = torque(array(list(map(first, states))), array(list(map(second, states))))
            if tau.shape != shape:
                raise ValueError(f"{name!r}: the torque must have shape {shape}, got {tau.shape}")
            forces = tau.tolist()
            send(uid, idx, mode, forces=forces, physicsClientId=cid)
            advance(physicsClientId=cid)
        art.act.tau_ff, art.tau_list = tau, forces

    def _joint_state(self, art: _Articulation) -> tuple[np.ndarray, np.ndarray]:
        states = p.getJointStates(art.uid, art.joint_indices, physicsClientId=self._cid)
        return np.array(list(map(_FIRST, states))), np.array(list(map(_SECOND, states)))

    def _resolve_contact(self, address: str) -> tuple[int, int | None]:
        if address in self._bodies:
            return self._bodies[address].uid, None
        art_name, link = split_link_address(address)
        if art_name in self._arts:
            art = self._arts[art_name]
            return art.uid, (None if link is None else self._link(art, art_name, link))
        raise unknown_name("body or articulation", address, [*self._bodies, *self._arts])

    def contacts(self, a: str, b: str) -> list[Contact]:
        ua, la = self._resolve_contact(a)
        ub, lb = self._resolve_contact(b)
        kw = {}
        if la is not None:
            kw["linkIndexA"] = la
        if lb is not None:
            kw["linkIndexB"] = lb
        points = p.getContactPoints(ua, ub, physicsClientId=self._cid, **kw)
        # (flag, A, B, linkA, linkB, posOnA, posOnB, normalOnB (B -> A), distance, normalForce, ...)
        out = [Contact(np.array(c[6]), np.array(c[7]), float(c[9]), float(c[8])) for c in points]
        if ua == ub and la != lb:
            # two links of one articulation (self-collision): PyBullet reports each pair once,
            # in its own link order, so look for the swapped pair too and turn it around
            swapped = p.getContactPoints(ua, ua, linkIndexA=-2 if lb is None else lb,
                                         linkIndexB=-2 if la is None else la,
                                         physicsClientId=self._cid)
            out += [Contact(np.array(c[5]), -np.array(c[7]), float(c[9]), float(c[8]))
                    for c in swapped if (c[3], c[4]) != (c[4], c[3])]
        return out

    def snapshot(self) -> object:
        state_id = p.saveState(physicsClientId=self._cid)
        actuation = {n: (a.act.tau_ff.copy(), a.act.pd, (a.act.drive and a.act.drive.copy()))
                     for n, a in self._arts.items()}
        snap = _Snapshot(state_id, actuation)
        cid = self._cid
        # free the in-memory state when the snapshot is garbage-collected
        self._snapshot_finalizers = [f for f in self._snapshot_finalizers if f.alive]
        self._snapshot_finalizers.append(
            weakref.finalize(snap, _remove_state, cid, state_id))
        return snap

    def restore(self, snap: object) -> None:
        if not isinstance(snap, _Snapshot):
            raise TypeError(f"restore() needs a snapshot from PyBulletEngine.snapshot(), got {type(snap)}")
        p.restoreState(stateId=snap.state_id, physicsClientId=self._cid)
        self._actuated = []
        for name, (tau, pd, drive) in snap.actuation.items():
            art = self._arts[name]
            if drive is None and art.act.drive is not None:
                self._motors_off(art)
            art.act.tau_ff, art.act.pd, art.act.drive = tau.copy(), pd, (drive and drive.copy())
            art.tau_list = tau.tolist()
            if np.any(tau != 0) or pd is not None or drive is not None:
                self._actuated.append(art)

    def render(self, camera: Camera) -> np.ndarray:
        if not self._render:
            raise RenderUnavailable("this PyBulletEngine was created with render=False; create it "
                                    "with render=True to get images (TinyRenderer, CPU)")
        cid = self._cid
        view = p.computeViewMatrix(list(camera.eye), list(camera.target), list(camera.up),
                                   physicsClientId=cid)
        proj = p.computeProjectionMatrixFOV(camera.fov_deg, camera.width / camera.height,
                                            camera.near, camera.far, physicsClientId=cid)
        _, _, rgba, _, _ = p.getCameraImage(camera.width, camera.height, view, proj,
                                            renderer=p.ER_TINY_RENDERER, physicsClientId=cid)
        img = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)
        return np.ascontiguousarray(img[..., :3])

    def raw_torque_replay(self, name: str, torques, read: bool = False):
        art, cid = self._art(name), self._cid
        uid, idx, mode = art.uid, art.joint_indices, p.TORQUE_CONTROL
        send, advance, get = p.setJointMotorControlArray, p.stepSimulation, p.getJointStates
        forces = [np.asarray(tau, dtype=np.float64).tolist() for tau in torques]

        def replay():
            for f in forces:
                send(uid, idx, mode, forces=f, physicsClientId=cid)
                advance(physicsClientId=cid)

        def replay_read():
            for f in forces:
                get(uid, idx, physicsClientId=cid)
                send(uid, idx, mode, forces=f, physicsClientId=cid)
                advance(physicsClientId=cid)
        return replay_read if read else replay

    def time_torque_loop(self, name: str, torque, steps: int) -> dict[str, float]:
        """``Engine.time_torque_loop``, with ``to_arrays`` (the joint states' tuples to arrays,
        by this module's item getters as ``torque_loop`` does) apart from ``state``."""
        art, cid, clock = self._art(name), self._cid, time.perf_counter
        uid, idx, mode = art.uid, art.joint_indices, p.TORQUE_CONTROL
        t = np.zeros(5)
        for _ in range(steps):
            t0 = clock()
            states = p.getJointStates(uid, idx, physicsClientId=cid)
            t1 = clock()
            q, qd = np.array(list(map(_FIRST, states))), np.array(list(map(_SECOND, states)))
            t2 = clock()
            tau = torque(q, qd)
            t3 = clock()
            p.setJointMotorControlArray(uid, idx, mode, forces=tau.tolist(), physicsClientId=cid)
            t4 = clock()
            p.stepSimulation(physicsClientId=cid)
            t[:] += (t1 - t0, t2 - t1, t3 - t2, t4 - t3, clock() - t4)
        return dict(zip(("state", "to_arrays", "law", "send", "step"), 1e6 * t / steps))

    def close(self) -> None:
        if self._cid is not None and self._cid >= 0:
            for f in self._snapshot_finalizers:
                f.detach()
            self._snapshot_finalizers.clear()
            p.disconnect(physicsClientId=self._cid)
            self._cid = -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass



def _remove_state(cid: int, state_id: int) -> None:
    try:
        if p.isConnected(physicsClientId=cid):
            p.removeState(state_id, physicsClientId=cid)
    except Exception:
        pass
