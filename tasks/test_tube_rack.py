"""Test-tube rack: a floating dexterous hand picks a test tube out of a holder on the table,
carries it along a reference trajectory and places it upright into a hole of a rack.

**Task description.** A test tube (a convex cylinder, ``tube_radius`` × ``tube_length``,
``tube_mass``: 18 mm × 12 cm, 20 g, a size the Allegro pinches between its thumb and middle
fingertip) stands upright in a short starting holder on the table (a static sleeve of
``holder_height`` with ``holder_clearance`` around the tube, so it starts upright and cannot
tip over when the fingers reach for it). A static rack stands beside it: a block of height
``rack_height`` with a row of ``n_holes`` square through-holes (pitch ``hole_pitch``,
``hole_clearance`` = 5 mm around the tube: 28 mm holes). One hole is the target. The hand must
grasp the tube, lift it out of the holder, carry it above the target hole and lower it into
the hole along the tube's reference trajectory (below). The hand holds the tube through
contact and friction only: nothing attaches it.

Reference trajectory of the tube (frame origin at the centre of its bottom face, z along its
axis), :func:`reference_position`, with phase times ``phase_times = (t_l, t_c, t_d, t_e)``
and smooth-step ramps ``s = (1 − cos(π u)) / 2`` of each phase's fraction ``u``:

- grasp ``[0, t_l)``: at rest at its start ``p_0`` (bottom on the table);
- lift ``[t_l, t_c)``: straight up by ``lift_height``;
- carry ``[t_c, t_d)``: horizontally to above the target hole's centre ``h`` (table-level);
- lower ``[t_d, t_e)``: straight down to ``h + (0, 0, rack_height − insert_depth)`` (its
  bottom ``insert_depth`` = 5.2 cm below the rack's 5.5 cm top surface: 3 mm above the table,
  deep in the hole);
- hold ``[t_e, T]``: there. Its reference orientation is upright at every time (the yaw
  about its own axis is free: a cylinder).

Frames. The *rack frame* has its origin on the table at the rack's centre, z up, the holes
along its y axis (hole ``k`` at ``y = (k − (n_holes − 1) / 2) hole_pitch``). The hand's mount
frame is the world frame (the fingers stay near-horizontal, away from the mount's x axis in
every planned pose, so the wrist's Euler angles stay far from their singularity).

**Randomizations** (every draw from the env's seeded generator):
- tube (and its holder) on the table: x ∈ ``tube_x``, y ∈ ``tube_y`` (m); the tube's offset
  inside the holder's clearance: each of x, y ∈ ±``holder_clearance`` / 2; its yaw ∈ [0, 2π);
- rack: x ∈ ``rack_x``, y ∈ ``rack_y`` (m), yaw ∈ ``rack_yaw_deg``; target hole uniformly in
  ``0 … n_holes − 1``;
- hand start: the palm at the tube's start + ``(−start_standoff + dx, dy, dz)`` (world axes;
  dx ∈ ``start_dx``, dy ∈ ``start_dy``, dz ∈ ``start_dz``: beside and above the tube), palm
  normal along world +x (towards the tube), fingers along world −y, thumb up, yawed by
  ∈ ``start_yaw_deg``; fingers at rest.

**Observations** (2n + 27,) with n = 22 (Allegro) the hand's movable joints: joint positions
(n; wrist targets' frame = mount frame, rad | m), joint velocities (n), palm pose in the tube's
frame (p 3, q wxyz 4), tube pose in the rack frame (p 3, q wxyz 4), tube linear and angular
velocity (world, 6), target hole centre (at the rack's top surface) minus the tube's bottom
position (world axes, 3), reference position minus tube position at this phase (3), episode
phase t / T (1).

**Actions** (6 + 16,): joint position targets of the wrist (x, y, z in m, roll, pitch, yaw in
rad, mount frame) and of the 16 finger joints (rad), at ``policy_hz`` (20 Hz); the engines'
joint drives track them at ``physics_hz`` (240 Hz: 12 physics steps per action).

**Reward** (ManipTrans-style tracking of the object's reference progression)::

    r = exp(−|p − p_ref| / 0.02)                   # stage 1: tube position on its reference
      + 0.5 exp(−tilt / 0.2)                        # stage 2: tube upright (tilt in rad)
      + 0.5 exp(−|v − v_ref| / 0.2)                 # stage 3: tube velocity on the reference's
      + 0.5 · contact                               # stage 4: hand touching the tube (t ≥ t_l)
      + 1.0 · in_hole · [t ≥ t_e]                   # stage 5: placed (the end condition, below)

**Success conditions** (thresholds in the config). Tracking: at **every** step from the start
of the lift (t ≥ t_l) to the end, ``|p − p_ref| ≤ track_pos_tol`` (3 cm) and the tube's tilt
(angle between its axis and the world z) ≤ ``track_tilt_deg`` (20°). Goal, at the last step:
tilt ≤ ``final_tilt_deg`` (10°), the tube's bottom centre below the rack's top surface and
its xy within the target hole's square footprint (|x|, |y| ≤ hole half side in the rack frame).
Release is **not** required: the tube may still be held at the end (the scripted teacher
holds it; a tube released into a hole leans against its walls, along the hole's diagonal by
up to ≈ 12° in PyBullet, over the final bound). ``fail`` only for a diverged simulation (a
non-finite or far-away tube pose).

**Contact modelling** (the same on both engines): friction ``friction`` (1.0) on the hand,
the tube, the holder, the rack and the table; **no hand self-collision** (its links never
collide with each other: every planned grasp keeps the fingers apart by the tube, the
rest-pose link overlaps would cost ≈ 40 % of SAPIEN's step rate, and PyBullet and PhysX would
resolve those overlaps differently); tube a free rigid body (convex hull of a 24-sided
cylinder, uniform density); holder and rack static. The engines' contacts differ in one way
that matters here: Bullet's point contacts have no torsional friction, PhysX's patch contacts
do, so a two-finger pinch lets the tube swivel more freely in PyBullet. At every reset two
physics steps with everything parked apart empty the contact caches that PyBullet's ``restore``
leaves (see ``_forget_contacts``), so that an episode does not depend on the one before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from resbench.tasks.hand_task import HandTask, HandTaskConfig, check_hand_config
from resbench.tasks.geometry import Pose, quat_rotate, yaw_quat
from resbench.tasks.robots.assets import cached_dir, content_hash
from resbench.tasks.sim.base import Camera, Engine

TUBE = "tube"
HOLDER = "tube_holder"
RACK = "rack"
MOUNT = Pose.identity()
"""World pose of the hand's mount frame (see Frames)."""
TUBE_SECTIONS = 24
"""Sides of the tube's convex prism (its collision hull)."""
PARK_HAND = (np.array([0.0, 0.0, 0.02]), np.array([0.0, 0.0, 0.9]))
"""Palm positions (world, m) of the two steps that reset the contact caches at a reset: on the
table, then high above it."""
PARK_TUBE, PARK_HOLDER, PARK_RACK = (np.array([0.0, 0.0, 3.0]), np.array([-3.0, 0.0, 0.0]),
                                     np.array([-6.0, 0.0, 0.0]))
"""Tube, holder and rack positions (world, m) during those steps: apart from everything."""
DIVERGED = 10.0
"""A tube farther than this from the world origin (m) is a diverged simulation."""


@dataclass(frozen=True)
class TestTubeRackConfig(HandTaskConfig):
    """Configuration of ``test-tube-rack``; the defaults are the benchmark's."""

    __test__ = False  # not a pytest test class

    hand: Literal["allegro"] = "allegro"
    """Hand model (the teacher's grasp geometry is the Allegro's)."""
    episode_seconds: float = 4.0
    """Duration of an episode (s)."""
    policy_hz: float = 20.0
    """Rate of actions (Hz)."""
    physics_hz: float = 240.0
    """Physics rate (Hz); a multiple of ``policy_hz``."""
    tube_radius: float = 0.009
    """Outer radius of the tube (m): 18 mm diameter."""
    tube_length: float = 0.12
    """Length of the tube (m)."""
    tube_mass: float = 0.02
    """Mass of the tube (kg)."""
    holder_height: float = 0.025
    """Height of the starting holder's walls (m)."""
    holder_clearance: float = 0.004
    """Gap between the tube and the holder's walls on each side (m)."""
    rack_height: float = 0.055
    """Height of the rack's top surface above the table (m)."""
    n_holes: int = 4
    """Holes in the rack's row."""
    hole_pitch: float = 0.04
    """Distance between neighbouring hole centres (m)."""
    hole_clearance: float = 0.005
    """Gap between the tube and a hole's walls on each side (m)."""
    insert_depth: float = 0.052
    """Depth of the tube's bottom below the rack's top surface at the end of the reference (m)."""
    lift_height: float = 0.085
    """Height of the lift above the table (m): the tube's bottom must clear the rack's top."""
    phase_times: tuple[float, float, float, float] = (1.2, 1.8, 2.7, 3.4)
    """Start of the lift, of the carry, of the lowering; end of the lowering (s)."""
    track_pos_tol: float = 0.03
    """Largest |p − p_ref| from the lift on (m)."""
    track_tilt_deg: float = 20.0
    """Largest tilt of the tube from the lift on (deg)."""
    final_tilt_deg: float = 10.0
    """Largest tilt of the tube at the last step (deg)."""
    friction: float = 1.0
    """Friction coefficient of the hand, the tube, the holder, the rack and the table."""
    tube_x: tuple[float, float] = (0.40, 0.46)
    """Range of the tube's (holder's) x on the table (m)."""
    tube_y: tuple[float, float] = (-0.14, -0.10)
    """Range of the tube's (holder's) y (m)."""
    rack_x: tuple[float, float] = (0.42, 0.48)
    """Range of the rack's x (m)."""
    rack_y: tuple[float, float] = (0.04, 0.08)
    """Range of the rack's y (m)."""
    rack_yaw_deg: tuple[float, float] = (-10.0, 10.0)
    """Range of the rack's yaw (deg)."""
    start_standoff: float = 0.17
    """Nominal start distance of the palm from the tube's axis, along world x (m)."""
    start_dx: tuple[float, float] = (-0.03, 0.0)
    """Range of the palm's start offset along world x (m)."""
    start_dy: tuple[float, float] = (0.03, 0.07)
    """Range of the palm's start offset along world y (m)."""
    start_dz: tuple[float, float] = (0.10, 0.14)
    """Range of the palm's start height above the table (m)."""
    start_yaw_deg: tuple[float, float] = (-10.0, 10.0)
    """Range of the hand's start yaw offset (deg)."""

    def __post_init__(self):
        super().__post_init__()
        for name in ("episode_seconds", "policy_hz", "physics_hz", "tube_radius", "tube_length",
                     "tube_mass", "holder_height", "holder_clearance", "rack_height",
                     "hole_pitch", "hole_clearance", "insert_depth", "lift_height",
                     "track_pos_tol", "track_tilt_deg", "final_tilt_deg", "start_standoff"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be > 0")
        if not self.friction >= 0:
            raise ValueError(f"friction = {self.friction!r} must be >= 0")
        if not (isinstance(self.n_holes, int) and self.n_holes >= 1):
            raise ValueError(f"n_holes = {self.n_holes!r} must be an integer >= 1")
        if not self.hole_pitch > 2 * (self.tube_radius + self.hole_clearance):
            raise ValueError(f"hole_pitch = {self.hole_pitch} m must exceed a hole's width "
                             f"2 (tube_radius + hole_clearance) = "
                             f"{2 * (self.tube_radius + self.hole_clearance):.4f} m "
                             "(walls between the holes)")
        if not self.insert_depth < min(self.rack_height, self.tube_length):
            raise ValueError(f"insert_depth = {self.insert_depth} m must be < rack_height "
                             f"({self.rack_height}) and < tube_length ({self.tube_length})")
        if not self.lift_height > self.rack_height:
            raise ValueError(f"lift_height = {self.lift_height} m must be > rack_height = "
                             f"{self.rack_height} m (the tube's bottom must clear the rack)")
        if not self.holder_height < self.tube_length:
            raise ValueError(f"holder_height = {self.holder_height} m must be < tube_length")
        if not self.final_tilt_deg <= self.track_tilt_deg < 90:
            raise ValueError(f"need final_tilt_deg ({self.final_tilt_deg}) <= track_tilt_deg "
                             f"({self.track_tilt_deg}) < 90")
        t = self.phase_times
        if not 0 <= t[0] < t[1] < t[2] < t[3] <= self.episode_seconds:
            raise ValueError(f"phase_times = {list(t)} must be increasing within the episode "
                             f"(0 <= lift < carry < lower < end <= {self.episode_seconds})")
        check_hand_config(self, ("tube_x", "tube_y", "rack_x", "rack_y", "rack_yaw_deg", "start_dx",
                     "start_dy", "start_dz", "start_yaw_deg"))

    @property
    def hole_half_side(self) -> float:
        """Half side of a square hole (m)."""
        return self.tube_radius + self.hole_clearance

    @property
    def holder_half_side(self) -> float:
        """Half side of the holder's square opening (m)."""
        return self.tube_radius + self.holder_clearance


def _ramp(u: float) -> tuple[float, float]:
    """Smooth step ``s = (1 − cos(π u)) / 2`` and its slope ``ds/du = π sin(π u) / 2``."""
    return (1 - math.cos(math.pi * u)) / 2, math.pi * math.sin(math.pi * u) / 2


def reference_position(cfg: TestTubeRackConfig, start, hole, t: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """``(p_ref (3,), v_ref (3,))`` of the tube's bottom centre at time ``t`` (s), world frame.

    ``start``: the tube's start position (3,) (bottom on the table); ``hole``: the target hole's
    centre on the table (3,). Phases and ramps as in the task description: lift to
    ``z_0 + lift_height``, carry to ``(h_x, h_y)``, lower to ``h_z + rack_height − insert_depth``.
    """
    t_l, t_c, t_d, t_e = cfg.phase_times
    p0 = np.asarray(start, dtype=float)
    h = np.asarray(hole, dtype=float)
    up = p0 + np.array([0.0, 0.0, cfg.lift_height])
    above = np.array([h[0], h[1], up[2]])
    end = np.array([h[0], h[1], h[2] + cfg.rack_height - cfg.insert_depth])
    for t_a, t_b, a, b in ((t_l, t_c, p0, up), (t_c, t_d, up, above), (t_d, t_e, above, end)):
        if t < t_a:
            return a.copy(), np.zeros(3)
        if t < t_b:
            s, ds = _ramp((t - t_a) / (t_b - t_a))
            return a + s * (b - a), ds / (t_b - t_a) * (b - a)
    return end, np.zeros(3)


def tilt(q) -> float:
    """Angle between a body's z axis (orientation ``q`` wxyz) and the world's z axis (rad)."""
    z = quat_rotate(np.asarray(q, dtype=float), np.array([0.0, 0.0, 1.0]))
    return float(math.acos(float(np.clip(z[2], -1.0, 1.0))))


def tube_mesh_dir(cfg: TestTubeRackConfig):
    """Cached folder holding ``tube.obj``: the tube as a 24-sided prism, bottom centre at the
    origin, axis along z."""
    import trimesh

    key = f"{cfg.tube_radius:.6f}-{cfg.tube_length:.6f}-{TUBE_SECTIONS}"

    def build(tmp):
        mesh = trimesh.creation.cylinder(radius=cfg.tube_radius, height=cfg.tube_length,
                                         sections=TUBE_SECTIONS)
        mesh.apply_translation([0.0, 0.0, cfg.tube_length / 2])
        mesh.export(str(tmp / "tube.obj"))

    return cached_dir("test-tube-" + content_hash(key), build)


def sleeve_boxes(half_side: float, wall: float, height: float, centres_y) -> list:
    """Static boxes around a row of square holes along y (hole centres ``centres_y``), from the
    table (z = 0) to ``height``: two long side walls, and cross walls between and beyond the
    holes. Local frame: origin on the table at the row's centre."""
    I = np.array([1.0, 0, 0, 0])
    ys = sorted(float(y) for y in centres_y)
    y_lo, y_hi = ys[0] - half_side - wall, ys[-1] + half_side + wall
    zc, hz = height / 2, height / 2
    boxes = [((wall / 2, (y_hi - y_lo) / 2, hz), Pose(np.array([s * (half_side + wall / 2),
                                                                (y_hi + y_lo) / 2, zc]), I))
             for s in (1.0, -1.0)]
    edges = [y_lo] + [y for c in ys for y in (c - half_side, c + half_side)] + [y_hi]
    for a, b in zip(edges[0::2], edges[1::2]):   # the solid spans between holes
        boxes.append(((half_side, (b - a) / 2, hz), Pose(np.array([0.0, (a + b) / 2, zc]), I)))
    return boxes


class TestTubeRackTask(HandTask):
    __doc__ = __doc__
    __test__ = False  # not a pytest test class
    config_class = TestTubeRackConfig
    mount = MOUNT
    obs_extra = 27

    def __init__(self, config: TestTubeRackConfig):
        super().__init__(config)
        c = config
        self.hole_y = [(k - (c.n_holes - 1) / 2) * c.hole_pitch for k in range(c.n_holes)]
        self.T_world_rack = Pose.identity()
        self.tube_start = np.zeros(3)
        self.target_hole = 0
        self.hole_world = np.zeros(3)
        self._ok = True
        self._max_pos_err = 0.0
        self._max_tilt = 0.0

    # -- description ---------------------------------------------------------------------------
    def cameras(self):
        return {"side": Camera("side", eye=(0.15, -0.45, 0.35), target=(0.44, 0.0, 0.06),
                               width=640, height=480, fov_deg=50.0)}

    def object_points(self, engine: Engine) -> list[np.ndarray]:
        """The tube and the rack's target hole."""
        return [self.tube_pose(engine).p, np.asarray(self.hole_world, float)]

    # -- hooks -----------------------------------------------------------------------------------
    def build(self, engine: Engine) -> None:
        c = self.config
        engine.add_ground(friction=c.friction)
        engine.add_mesh(TUBE, tube_mesh_dir(c) / "tube.obj", Pose(np.array([0.4, -0.1, 0.0]),
                        np.array([1.0, 0, 0, 0])), mass=c.tube_mass, friction=c.friction,
                        color=(0.85, 0.9, 0.95, 1.0))
        engine.add_compound_boxes(HOLDER, sleeve_boxes(c.holder_half_side, 0.008,
                                                       c.holder_height, [0.0]),
                                  Pose(np.array([0.4, -0.1, 0.0]), np.array([1.0, 0, 0, 0])),
                                  mass=0.0, friction=c.friction, color=(0.4, 0.4, 0.4, 1.0))
        engine.add_compound_boxes(RACK, sleeve_boxes(c.hole_half_side, 0.010, c.rack_height,
                                                     self.hole_y),
                                  Pose(np.array([0.45, 0.06, 0.0]), np.array([1.0, 0, 0, 0])),
                                  mass=0.0, friction=c.friction, color=(0.2, 0.45, 0.8, 1.0))
        self.robot.build(engine, self_collision=False)
        engine.set_friction(self.robot.name, c.friction)

    def initialize_episode(self, engine: Engine, rng: np.random.Generator) -> None:
        c = self.config
        u = rng.uniform
        self._forget_contacts(engine)
        holder = np.array([u(*c.tube_x), u(*c.tube_y), 0.0])
        engine.set_body_pose(HOLDER, Pose(holder, np.array([1.0, 0, 0, 0])))
        off = u(-0.5, 0.5, size=2) * c.holder_clearance
        self.tube_start = holder + np.array([off[0], off[1], 0.0])
        engine.set_body_pose(TUBE, Pose(self.tube_start.copy(), yaw_quat(u(0.0, 2 * math.pi))))
        rack = Pose(np.array([u(*c.rack_x), u(*c.rack_y), 0.0]),
                    yaw_quat(np.deg2rad(u(*c.rack_yaw_deg))))
        engine.set_body_pose(RACK, rack)
        self.T_world_rack = rack
        self.target_hole = int(rng.integers(c.n_holes))
        self.hole_world = rack.transform_point(np.array([0.0, self.hole_y[self.target_hole], 0.0]))
        palm = Pose(self.tube_start + np.array([-c.start_standoff + u(*c.start_dx), u(*c.start_dy),
                                                u(*c.start_dz)]),
                    side_grasp_quat(np.deg2rad(u(*c.start_yaw_deg))))
        self.robot.reset(engine, self.robot.wrist_q(palm))
        self._ok, self._max_pos_err, self._max_tilt = True, 0.0, 0.0
        self.position_noise.start(rng)   # spawned: the draws above are the noise-free ones

    def _forget_contacts(self, engine: Engine) -> None:
        """Two physics steps with the tube, the holder and the rack parked far apart, the hand
        first resting on the table in a fixed pose, then high above it.

        PyBullet keeps per-pair contact data (persistent manifolds with their warm-start
        impulses) that ``Engine.restore`` does not reset, so an episode that starts with the
        tube resting on the table (or with the hand reaching the table) would depend on how the
        previous episode ended. These steps overwrite that data with the same contents at every
        reset; the episode's state is set in full afterwards, so they leave no other trace.
        Measured: teacher episodes are then bit-identical whatever ran before. (SAPIEN's
        ``restore`` starts a fresh PhysX scene, which also clears the solver's dependence on
        the scene's history that these steps do not reach, ``tasks/sim/sapien_engine.py``; the
        steps run there too, so that the episode is set up the same way on both engines.)
        """
        for name, p in ((TUBE, PARK_TUBE), (HOLDER, PARK_HOLDER), (RACK, PARK_RACK)):
            engine.set_body_pose(name, Pose(p, np.array([1.0, 0, 0, 0])))
        for palm in PARK_HAND:
            self.robot.reset(engine, self.robot.wrist_q(Pose(palm, side_grasp_quat(0.0))))
            engine.step(1)

    def tube_pose(self, engine: Engine) -> Pose:
        """World pose of the tube's frame (bottom centre, z along the axis)."""
        return engine.get_body_pose(TUBE)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The tube's reference ``(p_ref, v_ref)`` of this episode at time ``t`` (s)."""
        return reference_position(self.config, self.tube_start, self.hole_world, t)

    def observe(self, engine: Engine, step: int) -> np.ndarray:
        c = self.config
        q, qd = engine.get_joint_state(self.robot.name)
        tube = self.tube_pose(engine)
        tube = Pose(self.position_noise.apply(tube.p), tube.q)  # as observed
        v, w = engine.get_body_velocity(TUBE)
        palm = tube.inv() * self.robot.wrist_pose(engine)
        in_rack = self.T_world_rack.inv() * tube
        top = self.hole_world + np.array([0.0, 0.0, c.rack_height])
        ref, _ = self.reference(step / c.policy_hz)
        obs = np.concatenate([q, qd, palm.p, palm.q, in_rack.p, in_rack.q, v, w,
                              top - tube.p, ref - tube.p, [step / self._n_steps]])
        return obs.astype(np.float32)

    def in_hole(self, tube: Pose) -> bool:
        """The tube's bottom centre below the rack's top surface and inside the target hole's
        square footprint (rack frame), and its tilt ≤ ``final_tilt_deg``."""
        c = self.config
        local = self.T_world_rack.inv().transform_point(tube.p)
        dx, dy = local[0], local[1] - self.hole_y[self.target_hole]
        return bool(local[2] < c.rack_height and abs(dx) <= c.hole_half_side
                    and abs(dy) <= c.hole_half_side
                    and tilt(tube.q) <= math.radians(c.final_tilt_deg))

    def evaluate(self, engine: Engine, step: int) -> dict:
        c = self.config
        t = step / c.policy_hz
        tube = self.tube_pose(engine)
        v, _ = engine.get_body_velocity(TUBE)
        finite = bool(np.all(np.isfinite(tube.p)) and np.all(np.isfinite(tube.q))
                      and np.all(np.isfinite(v)) and np.linalg.norm(tube.p) < DIVERGED)
        ref, ref_v = self.reference(t)
        err = float(np.linalg.norm(tube.p - ref)) if finite else math.inf
        ang = tilt(tube.q) if finite else math.inf
        if step == 0:
            self._ok, self._max_pos_err, self._max_tilt = True, 0.0, 0.0
        if t >= c.phase_times[0]:                      # tracked from the start of the lift
            self._max_pos_err = max(self._max_pos_err, err)
            self._max_tilt = max(self._max_tilt, ang)
            self._ok = (self._ok and err <= c.track_pos_tol
                        and ang <= math.radians(c.track_tilt_deg))
        placed = finite and self.in_hole(tube)
        contact = engine.in_contact(self.robot.name, TUBE) if finite else False
        last = step >= self._n_steps
        success = last and self._ok and placed
        return {"success": bool(success and finite), "fail": not finite,
                "success_possible": bool(self._ok and finite),
                "position_error": err, "max_position_error": self._max_pos_err,
                "tilt_deg": math.degrees(ang), "max_tilt_deg": math.degrees(self._max_tilt),
                "in_hole": float(placed), "contact": float(contact),
                "lift": float(tube.p[2] - self.tube_start[2]) if finite else 0.0,
                "_speed_error": float(np.linalg.norm(v - ref_v)) if finite else math.inf,
                "_tilt": ang, "_t": t}

    def reward(self, engine: Engine, info: dict) -> float:
        c = self.config
        if info["fail"]:
            return 0.0
        r = math.exp(-info["position_error"] / 0.02)                            # stage 1
        r += 0.5 * math.exp(-info["_tilt"] / 0.2)                               # stage 2
        r += 0.5 * math.exp(-info["_speed_error"] / 0.2)                        # stage 3
        r += 0.5 * info["contact"] * float(info["_t"] >= c.phase_times[0])      # stage 4
        r += 1.0 * info["in_hole"] * float(info["_t"] >= c.phase_times[3])      # stage 5
        return float(r)


def side_grasp_quat(yaw: float) -> np.ndarray:
    """Palm orientation of the side grasp, yawed by ``yaw`` (rad) about world z: palm normal
    (x) along world (cos yaw, sin yaw, 0), thumb side (y) up, fingers (z = x × y) horizontal."""
    from resbench.tasks.geometry import matrix_to_quat

    x = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y = np.array([0.0, 0.0, 1.0])
    return matrix_to_quat(np.column_stack([x, y, np.cross(x, y)]))
