"""SAPIEN 3 (PhysX 5, CPU) implementation of :class:`~resbench.tasks.sim.base.Engine`.

SAPIEN poses are wxyz like ResBench's, so no quaternion conversion happens here.

Headless by default: with ``render=False`` the scene is ``sapien.Scene([PhysxCpuSystem()])`` with
**no render system**, and URDFs are loaded with a loader that skips visual shapes
(:class:`_URDFLoader`), so physics runs on machines with no Vulkan device. With ``render=True``
a ``sapien.render.RenderSystem`` is created; if that fails (no Vulkan ICD — on a GPU-less
machine SAPIEN needs Mesa's lavapipe, Mesa >= 24.3) the constructor raises
:class:`~resbench.tasks.sim.base.RenderUnavailable`.

Modelling choices (see ``base.py`` for the ones shared by all engines):

- TGS solver (PGS where the task asks for it, ``solver="pgs"``: block insertion, whose joints
  at rest report a false velocity under TGS, ``results/README.md``), PCM on, CCD off, bounce
  threshold 2 m/s (SAPIEN's defaults, written out);
  ``SOLVER_POSITION_ITERATIONS`` / ``SOLVER_VELOCITY_ITERATIONS`` on every body and articulation.
- Link/body linear and angular damping 0 (PhysX's default is 0.05); sleeping disabled
  (sleep threshold 0); joint drives stiffness = damping = 0, joint friction 0, armature 0.
- No self-collision inside an articulation unless ``self_collision=True`` (collision group word
  2 bit 30 + a per-articulation id in word 3, SAPIEN's collision-filter rule; PhysX never collides
  a link with its parent); mimic joints are not built (the controller couples them, as on
  PyBullet, which has none).
- Implicit drives (``set_joint_drives``) are PhysX's articulation joint drives in force mode:
  stiffness, damping and force limit in SI units as given, solved implicitly with the
  articulation. An unlimited force is PhysX's largest float.
- Materials: static = dynamic friction = ``mu``, restitution 0. PhysX averages the two
  surfaces' coefficients (see ``pybullet_engine.py`` for how PyBullet is matched to it).
- PhysX state is float32: joint states read back are float32 values widened to float64.

Fresh PhysX scene at every snapshot/restore. ``PhysxCpuSystem.pack`` holds the bodies' and
articulations' poses, velocities and joint states, not the ``PxScene``'s history, and that
history changes the solver's results: after other episodes, a same-seed replay reached a
physics step whose state and contacts (points, normals, separations) were bit-identical to the
first run's, yet PhysX solved them to different forces (426/275/200/83 N against
275/253/384/123 N on four hand-table points of ``write-on-paper-v1``;
``experiments/sapien_replay_determinism.py --same-physx-scene``). Which of a few outcomes appears
depends on the episodes run before; the likely mechanism is the order in which PhysX's pools
hand out pair, island and constraint slots, and so the order in which its (not fully
converged) solver sweeps the constraints. Hence :meth:`snapshot` and :meth:`restore` move every
entity, in build order, into a new ``PhysxCpuSystem`` (a new ``PxScene``; the render system,
if any, is kept) before unpacking the state: every episode then runs bit for bit as in a newly
built engine (measured on the hand tasks), for ≈ 0.35 ms per reset (a hand task's reset takes
1–3 ms, an episode 0.2–0.3 s). Measured and not enough: ``enable_enhanced_determinism`` (it
makes results independent of unrelated actors and of thread count, not of the scene's history;
the replay differed exactly as before), PCM off, friction every iteration off, pack + unpack,
removing and re-adding the entities in the same scene, and physics steps with the bodies parked
apart (they empty the contact caches, not the slot order).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

with warnings.catch_warnings():
    # SAPIEN warns at import when the system has no libvulkan; physics does not need it.
    warnings.filterwarnings("ignore", message=".*libvulkan.*")
    import sapien
    from sapien.wrapper.urdf_loader import URDFLoader

from resbench.tasks.geometry import Pose, cross3, matrix_to_quat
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

px = sapien.physx

#: TGS position / velocity iterations of every body and articulation (the position count is
#: the default of ``solver_iterations``; a task's config may set it).
SOLVER_POSITION_ITERATIONS = 20
SOLVER_VELOCITY_ITERATIONS = 1
#: Collision-group word-2 bit that, with equal word 3, disables collision between two shapes.
_NO_SELF_COLLISION_BIT = 1 << 30
#: PhysX's "no limit" for drive forces.
_PX_MAX_FORCE = 3.4e38


class _URDFLoader(URDFLoader):
    """SAPIEN's URDF loader, optionally without visual shapes (for scenes with no renderer)."""

    def __init__(self, with_visuals: bool) -> None:
        super().__init__()
        self.with_visuals = with_visuals

    def _build_link(self, link, link_builder):
        if self.with_visuals:
            return super()._build_link(link, link_builder)
        visuals = link.visuals
        link.visuals = []
        try:
            return super()._build_link(link, link_builder)
        finally:
            link.visuals = visuals


def _spose(pose: Pose) -> "sapien.Pose":
    return sapien.Pose(np.asarray(pose.p, dtype=np.float32), np.asarray(pose.q, dtype=np.float32))


def _rpose(pose: "sapien.Pose") -> Pose:
    return Pose(np.asarray(pose.p, dtype=float), np.asarray(pose.q, dtype=float))


def _material(mu: float) -> "px.PhysxMaterial":
    if mu < 0:
        raise ValueError(f"friction must be >= 0, got {mu}")
    return px.PhysxMaterial(float(mu), float(mu), 0.0)


@dataclass
class _Body:
    entity: "sapien.Entity"
    component: object
    """PhysxRigidDynamicComponent or PhysxRigidStaticComponent."""
    com_local: np.ndarray | None
    """(3,) centre of mass in the body frame, or None when at the origin."""
    static: bool


@dataclass
class _Articulation:
    handle: "px.PhysxArticulation"
    joint_names: list[str]
    perm: np.ndarray | None
    """q_urdf = q_sapien[perm]; None when SAPIEN's order is already the URDF's."""
    inv_perm: np.ndarray | None
    links: dict[str, "px.PhysxArticulationLinkComponent"]
    act: ArticulationActuation
    qf: np.ndarray
    """float32 (n,) feed-forward in SAPIEN's joint order."""


@dataclass(frozen=True)
class _Snapshot:
    state: bytes
    actuation: dict[str, tuple[np.ndarray, object, object]]


class SapienEngine(EngineCommon, Engine):
    """SAPIEN 3 with the PhysX CPU system; see the module docstring for the modelling."""

    name: ClassVar[str] = "sapien"

    def __init__(self, dt: float = 1e-3, gravity=(0.0, 0.0, -9.81), render: bool = False,
                 solver: str | None = None, solver_iterations: int | None = None) -> None:
        self._init_common(dt, render, solver, solver_iterations=solver_iterations,
                          default_iterations=SOLVER_POSITION_ITERATIONS)
        self._tgs = solver != "pgs"
        self._gravity = np.asarray(gravity, dtype=np.float32)
        self._system = self._new_physx_system()
        self._render_system = None
        if self._render:
            try:
                self._render_system = sapien.render.RenderSystem()
            except RuntimeError as e:
                raise RenderUnavailable(
                    f"SAPIEN cannot render on this machine ({e}). It needs a Vulkan device; on a "
                    "machine without a GPU install Mesa's lavapipe software Vulkan driver (Mesa >= "
                    "24.3, e.g. apt-get install mesa-vulkan-drivers) or create the engine with "
                    "render=False (physics needs no Vulkan)") from e
        self._scene = self._new_scene()
        if self._render:
            self._scene.set_ambient_light([0.4, 0.4, 0.4])
            self._scene.add_directional_light([0.3, 0.5, -1.0], [0.8, 0.8, 0.8])
        self._cameras: dict[str, object] = {}
        self._next_group = 1

    def _new_physx_system(self) -> "px.PhysxCpuSystem":
        """A new PhysX CPU system (a new ``PxScene``) with this engine's scene settings.

        SAPIEN's scene config is process-global and read when a system is created, so it is
        written again here: another engine may have changed it since."""
        px.set_scene_config(gravity=self._gravity, bounce_threshold=2.0,
                            enable_pcm=True, enable_tgs=self._tgs, enable_ccd=False,
                            enable_enhanced_determinism=False, enable_friction_every_iteration=True,
                            cpu_workers=0)
        return px.PhysxCpuSystem()

    def _new_scene(self) -> "sapien.Scene":
        systems = [self._system] if self._render_system is None else [self._system,
                                                                      self._render_system]
        scene = sapien.Scene(systems)
        scene.set_timestep(self.dt)
        return scene

    def _fresh_physx_scene(self) -> None:
        """Move every entity, in its build order, into a new PhysX system (module docstring,
        "Fresh PhysX scene"). Bodies, links, shapes, joints and their settings are the same
        objects afterwards; only their poses and velocities need writing again."""
        entities = self._scene.get_entities()
        for entity in entities:
            entity.remove_from_scene()
        self._system = self._new_physx_system()
        self._scene = self._new_scene()
        for entity in entities:
            self._scene.add_entity(entity)

    def _link(self, name: str, link: str):
        art = self._art(name)
        try:
            return art.links[link]
        except KeyError:
            raise unknown_name(f"link of {name!r}", link, list(art.links)) from None

    # ---------------------------------------------------------------------------------- build
    def add_ground(self, height: float = 0.0, friction: float = DEFAULT_FRICTION) -> None:
        self._check_new("ground")
        entity = self._scene.add_ground(float(height), render=self._render, material=_material(friction))
        comp = entity.find_component_by_type(px.PhysxRigidStaticComponent)
        self._bodies["ground"] = _Body(entity, comp, None, True)

    def _build_rigid(self, name: str, builder, pose: Pose, mass: float, com: np.ndarray,
                     inertia: np.ndarray) -> None:
        if mass < 0:
            raise ValueError(f"body {name!r}: mass must be >= 0 kg (0 = static), got {mass}")
        static = mass == 0
        com_local = None
        if not static:
            diag, q_axes = principal_axes(inertia)
            builder.set_mass_and_inertia(float(mass), sapien.Pose(com, q_axes), diag)
            if not np.allclose(com, 0):
                com_local = np.asarray(com, dtype=float)
        builder.set_initial_pose(_spose(pose))
        if static:
            entity = builder.build_static(name)
            comp = entity.find_component_by_type(px.PhysxRigidStaticComponent)
        else:
            entity = builder.build(name)
            comp = entity.find_component_by_type(px.PhysxRigidDynamicComponent)
            comp.set_linear_damping(0.0)
            comp.set_angular_damping(0.0)
            comp.set_sleep_threshold(0.0)
            comp.set_solver_position_iterations(self.solver_iterations)
            comp.set_solver_velocity_iterations(SOLVER_VELOCITY_ITERATIONS)
        self._bodies[name] = _Body(entity, comp, com_local, static)

    def _render_material(self, color):
        return sapien.render.RenderMaterial(base_color=[float(c) for c in color])

    def add_box(self, name: str, half_size, pose: Pose, mass: float,
                friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        self._check_new(name)
        h = np.asarray(half_size, dtype=float)
        b = self._scene.create_actor_builder()
        b.add_box_collision(half_size=h.tolist(), material=_material(friction))
        if self._render:
            b.add_box_visual(half_size=h.tolist(), material=self._render_material(color))
        self._build_rigid(name, b, pose, mass, np.zeros(3), np.diag(box_inertia(mass, h)))

    def add_compound_boxes(self, name: str, boxes, pose: Pose, mass: float,
                           friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        self._check_new(name)
        if not boxes:
            raise ValueError(f"body {name!r}: add_compound_boxes needs at least one box")
        b = self._scene.create_actor_builder()
        mat = _material(friction)
        for h, local in boxes:
            h = [float(x) for x in h]
            b.add_box_collision(_spose(local), half_size=h, material=mat)
            if self._render:
                b.add_box_visual(_spose(local), half_size=h, material=self._render_material(color))
        com, inertia = compound_box_inertia(mass, boxes) if mass > 0 else (np.zeros(3), np.zeros((3, 3)))
        self._build_rigid(name, b, pose, mass, com, inertia)

    def add_mesh(self, name: str, path, pose: Pose, mass: float, scale: float = 1.0,
                 friction: float = DEFAULT_FRICTION, color=DEFAULT_COLOR) -> None:
        import trimesh

        self._check_new(name)
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"mesh file not found: {path}")
        s = [float(scale)] * 3
        b = self._scene.create_actor_builder()
        b.add_convex_collision_from_file(str(path), scale=s, material=_material(friction))
        if self._render:
            b.add_visual_from_file(str(path), scale=s, material=self._render_material(color))
        com, inertia = np.zeros(3), np.zeros((3, 3))
        if mass > 0:
            hull = trimesh.load(str(path), force="mesh").convex_hull
            hull.apply_scale(scale)
            hull.density = mass / hull.volume
            com, inertia = hull.center_mass, hull.moment_inertia
        self._build_rigid(name, b, pose, mass, com, inertia)

    def load_urdf(self, name: str, path, base_pose: Pose, fixed_base: bool = True,
                  self_collision: bool = False) -> None:
        self._check_new(name)
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"URDF not found: {path}")
        loader = _URDFLoader(with_visuals=self._render)
        loader.set_scene(self._scene)
        loader.fix_root_link = bool(fixed_base)
        loader.set_material(DEFAULT_FRICTION, DEFAULT_FRICTION, 0.0)
        builder = loader.load_file_as_articulation_builder(str(path))
        builder.set_initial_pose(_spose(base_pose))
        art = builder.build(fix_root_link=bool(fixed_base), build_mimic_joints=False)
        art.set_name(name)
        art.set_sleep_threshold(0.0)
        art.set_solver_position_iterations(self.solver_iterations)
        art.set_solver_velocity_iterations(SOLVER_VELOCITY_ITERATIONS)

        group = self._next_group
        self._next_group += 1
        links = {}
        for link in art.get_links():
            links[link.name] = link
            link.set_linear_damping(0.0)
            link.set_angular_damping(0.0)
            if self_collision:
                continue
            for shape in link.get_collision_shapes():
                g = list(shape.get_collision_groups())
                g[2] |= _NO_SELF_COLLISION_BIT
                g[3] = group
                shape.set_collision_groups(g)
        active = art.get_active_joints()
        for joint in active:
            joint.set_drive_properties(0.0, 0.0, mode="force")
            joint.set_friction(0.0)
            joint.set_armature([0.0] * joint.dof)
        sapien_names = [j.name for j in active]
        names = urdf_movable_joints(path)
        if sorted(names) != sorted(sapien_names):
            raise RuntimeError(f"{path}: SAPIEN's movable joints {sorted(sapien_names)} differ from "
                               f"the URDF's {sorted(names)}")
        perm = np.array([sapien_names.index(n) for n in names], dtype=np.intp)
        inv_perm = np.argsort(perm)
        identity = bool(np.all(perm == np.arange(len(perm))))
        n = len(names)
        self._arts[name] = _Articulation(art, names, None if identity else perm,
                                         None if identity else inv_perm, links,
                                         ArticulationActuation(n), np.zeros(n, dtype=np.float32))

    def set_friction(self, address: str, friction: float) -> None:
        material = _material(friction)
        for comp in self._components(address):
            for shape in comp.get_collision_shapes():
                shape.set_physical_material(material)

    def set_joint_drives(self, name: str, kp, kd, force_limit=None) -> None:
        art = self._art(name)
        drive = make_drive_command(art.act.n, kp, kd, force_limit)
        drive.q_target = self._joint_state(art)[0]
        art.act.drive = drive
        self._apply_drive(art)

    def set_joint_drive_targets(self, name: str, q_target) -> None:
        art = self._arts.get(name) or self._art(name)
        targets = check_drive_targets(name, art.act.drive, art.act.n, q_target)
        art.act.drive.q_target = targets
        if art.inv_perm is not None:
            targets = targets[art.inv_perm]
        for joint, t in zip(art.handle.get_active_joints(), targets.tolist()):
            joint.set_drive_target(t)

    def _apply_drive(self, art: _Articulation) -> None:
        """Write ``art.act.drive`` (gains and targets, URDF order) into the PhysX joints."""
        d = art.act.drive
        order = np.arange(art.act.n) if art.perm is None else art.perm
        joints = art.handle.get_active_joints()
        for i_urdf, i_sapien in enumerate(order.tolist()):
            joint = joints[i_sapien]
            if d is None:
                joint.set_drive_properties(0.0, 0.0, mode="force")
                continue
            limit = float(min(d.force_limit[i_urdf], _PX_MAX_FORCE))
            joint.set_drive_properties(float(d.kp[i_urdf]), float(d.kd[i_urdf]), limit, mode="force")
            joint.set_drive_target(float(d.q_target[i_urdf]))

    # ------------------------------------------------------------------------------ queries
    def joint_names(self, name: str) -> list[str]:
        return list(self._art(name).joint_names)

    def link_names(self, name: str) -> list[str]:
        return list(self._art(name).links)

    def get_joint_state(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return self._joint_state(self._arts.get(name) or self._art(name))

    def set_joint_state(self, name: str, q, qd=None) -> None:
        art = self._art(name)
        n = art.act.n
        q = np.asarray(q, dtype=np.float32).reshape(-1)
        qd = np.zeros(n, dtype=np.float32) if qd is None else np.asarray(qd, dtype=np.float32).reshape(-1)
        if q.shape != (n,) or qd.shape != (n,):
            raise ValueError(f"{name!r}: q and qd must have shape ({n},), got {q.shape}, {qd.shape}")
        if art.inv_perm is not None:
            q, qd = q[art.inv_perm], qd[art.inv_perm]
        art.handle.set_qpos(q)
        art.handle.set_qvel(qd)

    def set_joint_torques(self, name: str, tau) -> None:
        art = self._arts.get(name) or self._art(name)
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (art.act.n,):
            raise ValueError(f"{name!r}: tau must have shape ({art.act.n},), got {tau.shape}")
        art.act.tau_ff = tau
        art.qf = (tau if art.inv_perm is None else tau[art.inv_perm]).astype(np.float32)
        if art not in self._actuated:
            self._actuated.append(art)

    def get_link_pose(self, name: str, link: str) -> Pose:
        return _rpose(self._link(name, link).get_entity_pose())

    def get_link_velocity(self, name: str, link: str) -> tuple[np.ndarray, np.ndarray]:
        comp = self._link(name, link)
        return self._origin_velocity(comp, comp.get_cmass_local_pose().p)

    @staticmethod
    def _origin_velocity(comp, com_local) -> tuple[np.ndarray, np.ndarray]:
        # PhysX reports the COM velocity; move it to the frame origin: v_o = v_c + w x (o - c)
        v = np.asarray(comp.get_linear_velocity(), dtype=float)
        w = np.asarray(comp.get_angular_velocity(), dtype=float)
        if com_local is None:
            return v, w
        pose = _rpose(comp.get_entity_pose())
        c = pose.transform_point(np.asarray(com_local, dtype=float))
        return v + cross3(w, pose.p - c), w

    def get_body_pose(self, name: str) -> Pose:
        body = self._bodies.get(name) or self._body(name)
        return _rpose(body.entity.get_pose())

    def set_body_pose(self, name: str, pose: Pose) -> None:
        body = self._body(name)
        body.entity.set_pose(_spose(pose))
        if not body.static:
            body.component.set_linear_velocity([0.0, 0.0, 0.0])
            body.component.set_angular_velocity([0.0, 0.0, 0.0])

    def get_body_velocity(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        body = self._body(name)
        if body.static:
            return np.zeros(3), np.zeros(3)
        return self._origin_velocity(body.component, body.com_local)

    def set_root_pose(self, name: str, pose: Pose) -> None:
        self._art(name).handle.set_root_pose(_spose(pose))

    # ------------------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        system = self._system
        actuated = self._actuated
        for _ in range(n):
            for art in actuated:
                pd = art.act.pd
                if pd is None:
                    art.handle.set_qf(art.qf)
                else:
                    q, qd = self._joint_state(art)
                    tau = art.act.tau_ff + pd.torque(q, qd)
                    if art.inv_perm is not None:
                        tau = tau[art.inv_perm]
                    art.handle.set_qf(tau.astype(np.float32))
            system.step()

    def torque_loop(self, name: str, torque, n: int) -> None:
        """``Engine.torque_loop`` with the loop inlined while ``name`` is the only actuated
        articulation, has no PD targets and its joints are in PhysX's order: ``get_qpos`` /
        ``get_qvel`` (as float64), ``set_qf`` and the PhysX step directly (what ``step(1)``
        does for it); the last torque is held as ``set_joint_torques`` holds it. A ``torque``
        with a ``float32_out`` array (n,) (``CartesianImpedanceController.torque_fn``) takes
        SAPIEN's float32 state as it is and fills that array with its result as float32, so
        the loop sends it without converting. Otherwise
        (and for a first step that registers the torques) it takes the base loop."""
        art = self._arts.get(name) or self._art(name)
        done = 0
        while done < n and not (len(self._actuated) == 1 and self._actuated[0] is art
                                and art.act.pd is None and art.perm is None):
            Engine.torque_loop(self, name, torque, 1)
            done += 1
        if done == n:
            return
        shape, f32, f64 = (art.act.n,), np.float32, np.float64
        h, step = art.handle, self._system.step
        get_q, get_qd, set_qf = h.get_qpos, h.get_qvel, h.set_qf
        out = getattr(torque, "float32_out", None)
        if out is not None and out.shape == shape and out.dtype == f32:
            # The torque widens SAPIEN's float32 state itself and writes its float32 copy into
            # ``out``: the same bits as the general loop below without three conversions a step.
            for _ in range(n - done):
                tau = torque(get_q(), get_qd())
                set_qf(out)
                step()
            art.act.tau_ff, art.qf = tau, out.copy()
            return
        for _ in range(n - done):
            tau = torque(get_q().astype(f64), get_qd().astype(f64))
            if tau.shape != shape:
                raise ValueError(f"{name!r}: the torque must have shape {shape}, got {tau.shape}")
            qf = tau.astype(f32)
            set_qf(qf)
            step()
        art.act.tau_ff, art.qf = tau, qf

    @staticmethod
    def _joint_state(art: _Articulation) -> tuple[np.ndarray, np.ndarray]:
        q = art.handle.get_qpos().astype(np.float64)
        qd = art.handle.get_qvel().astype(np.float64)
        if art.perm is not None:
            return q[art.perm], qd[art.perm]
        return q, qd

    def _components(self, address: str) -> set:
        if address in self._bodies:
            return {self._bodies[address].component}
        art_name, link = split_link_address(address)
        if art_name in self._arts:
            if link is None:
                return set(self._arts[art_name].links.values())
            return {self._link(art_name, link)}
        raise unknown_name("body or articulation", address, [*self._bodies, *self._arts])

    def _pairs(self, a: str, b: str):
        """PhysX's contact pairs of the last step between ``a`` and ``b``, each with the sign
        that turns its normals into b → a (PhysX's point from the second body to the first)."""
        comps_a, comps_b = self._components(a), self._components(b)
        for c in self._system.get_contacts():
            b0, b1 = c.bodies
            if b0 in comps_a and b1 in comps_b:
                yield c, 1.0
            elif b1 in comps_a and b0 in comps_b:
                yield c, -1.0

    def in_contact(self, a: str, b: str) -> bool:
        """``bool(contacts(a, b))``: the first contact pair between the two with a point ends
        the search, and no point is converted (the hand tasks ask at every policy step)."""
        return any(len(c.points) > 0 for c, _ in self._pairs(a, b))

    def contacts(self, a: str, b: str) -> list[Contact]:
        out: list[Contact] = []
        inv_dt = 1.0 / self.dt
        for c, sign in self._pairs(a, b):
            for pt in c.points:
                normal = sign * np.asarray(pt.normal, dtype=float)
                force = abs(float(np.dot(pt.impulse, pt.normal))) * inv_dt
                out.append(Contact(np.asarray(pt.position, dtype=float), normal, force,
                                   float(pt.separation)))
        return out

    def snapshot(self) -> object:
        """Pack the PhysX state, move the bodies into a fresh PhysX scene and unpack it there.

        The continuing trajectory then starts from exactly what :meth:`restore` starts from (a
        fresh scene holding the packed state), so it and every trajectory after ``restore``
        are identical, bit for bit, whatever ran in between (module docstring).
        """
        actuation = {n: (a.act.tau_ff.copy(), a.act.pd, (a.act.drive and a.act.drive.copy()))
                     for n, a in self._arts.items()}
        state = self._system.pack()
        self._fresh_physx_scene()
        self._system.unpack(state)
        return _Snapshot(state, actuation)

    def restore(self, snap: object) -> None:
        if not isinstance(snap, _Snapshot):
            raise TypeError(f"restore() needs a snapshot from SapienEngine.snapshot(), got {type(snap)}")
        self._fresh_physx_scene()
        self._system.unpack(snap.state)
        self._actuated = []
        for name, (tau, pd, drive) in snap.actuation.items():
            art = self._arts[name]
            art.act.pd = pd
            art.act.tau_ff = tau.copy()
            art.qf = (tau if art.inv_perm is None else tau[art.inv_perm]).astype(np.float32)
            if drive is not None or art.act.drive is not None:
                art.act.drive = (drive and drive.copy())
                self._apply_drive(art)
            if np.any(tau != 0) or pd is not None:
                self._actuated.append(art)

    def render(self, camera: Camera) -> np.ndarray:
        if not self._render:
            raise RenderUnavailable("this SapienEngine was created with render=False; create it with "
                                    "render=True (needs a Vulkan device or Mesa lavapipe >= 24.3)")
        cam = self._cameras.get(camera.name)
        if cam is None or (cam.width, cam.height) != (camera.width, camera.height):
            cam = self._scene.add_camera(camera.name, camera.width, camera.height,
                                         np.deg2rad(camera.fov_deg), camera.near, camera.far)
            self._cameras[camera.name] = cam
        # SAPIEN cameras look along +x with +z up (y left)
        eye, target = np.asarray(camera.eye, float), np.asarray(camera.target, float)
        forward = target - eye
        forward /= np.linalg.norm(forward)
        left = np.cross(np.asarray(camera.up, float), forward)
        if np.linalg.norm(left) < 1e-9:
            raise ValueError(f"camera {camera.name!r}: up {camera.up} is parallel to the view direction")
        left /= np.linalg.norm(left)
        up = np.cross(forward, left)
        cam.entity.set_pose(sapien.Pose(eye, matrix_to_quat(np.stack([forward, left, up], axis=1))))
        cam.set_fovy(np.deg2rad(camera.fov_deg))
        self._scene.update_render()
        cam.take_picture()
        rgba = cam.get_picture("Color")
        return np.ascontiguousarray((np.clip(rgba[..., :3], 0, 1) * 255).astype(np.uint8))

    def raw_torque_replay(self, name: str, torques, read: bool = False):
        h = self._art(name).handle
        set_qf, get_q, get_qd = h.set_qf, h.get_qpos, h.get_qvel

        def replay():
            step = self._system.step     # a reset may move the scene into a new PhysX system
            for tau in torques:
                set_qf(tau)
                step()

        def replay_read():
            step = self._system.step
            for tau in torques:
                get_q(), get_qd()
                set_qf(tau)
                step()
        return replay_read if read else replay

    def time_torque_loop(self, name: str, torque, steps: int) -> dict[str, float]:
        """``Engine.time_torque_loop``; a ``torque`` with a ``float32_out`` array sends it, as
        ``torque_loop`` does."""
        h, clock = self._art(name).handle, time.perf_counter
        get_q, get_qd, set_qf, step = h.get_qpos, h.get_qvel, h.set_qf, self._system.step
        out = getattr(torque, "float32_out", None)
        t = np.zeros(4)
        for _ in range(steps):
            t0 = clock()
            q, qd = get_q(), get_qd()
            t1 = clock()
            tau = torque(q, qd)
            t2 = clock()
            set_qf(tau if out is None else out)
            t3 = clock()
            step()
            t[:] += (t1 - t0, t2 - t1, t3 - t2, clock() - t3)
        return dict(zip(("state", "law", "send", "step"), 1e6 * t / steps))

    def close(self) -> None:
        self._bodies.clear()
        self._arts.clear()
        self._actuated = []
        self._cameras.clear()
        self._scene = None
        self._system = None
        self._render_system = None
