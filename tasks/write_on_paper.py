"""Write on paper: a floating dexterous hand picks a marker out of a holder and draws a
reference stroke on a sheet of paper with the marker's tip.

**Task description.** A marker (a flat-ended cylinder, ``pen_diameter`` × ``pen_length``,
``pen_mass``) stands upright, tip down, in a short square holder (a static collar
``holder_height`` high with ``holder_clearance`` of play around the marker) on the table. A
sheet of paper (a static box ``paper_size``, ``paper_thickness`` thick) lies on the table next
to it. The hand must take the marker out of the holder, bring its tip onto the paper and draw
the reference stroke: the tip moves on the paper along a straight segment from
``stroke_start`` to ``stroke_end`` (paper frame) with the minimum-jerk progression

    p_ref(t) = a + (b − a) σ(τ),   σ(τ) = 10 τ³ − 15 τ⁴ + 6 τ⁵,   τ = (t − t₀) / (t₁ − t₀)

clipped to [0, 1], ``(t₀, t₁) = stroke_times`` (so p_ref = a before the stroke, b after it), at
the height of the paper's surface. The hand holds the marker through contact and friction
only: nothing attaches it. The marker's *tip* is the centre of its flat bottom face (a
felt marker), so it stands stably on the table inside the holder; the collar only keeps it
from falling over when a finger brushes it.

Why a marker of these dimensions: 18 mm × 14 cm, 20 g (a whiteboard marker) is thick enough
that the Allegro's fingers, curled to their limits around it, are blocked by it 0.1–0.25 rad
short of the limits and so squeeze it against the palm with up to their drives' 0.7 N·m
(with finger targets short of the limits it sat loose in the fist and slid out in SAPIEN),
long enough that its tip reaches ≈ 2 cm below the ring finger when the hand holds it across
the fingers (the hand never touches the paper), and light enough (0.2 N) that the friction of
the wrap holds it against its weight and a few N of writing pressure (the teacher presses
with ≈ 1–3 N: the wrist's 2000 N/m over 0.5–1.5 mm).

Frames. The *paper frame* has its origin at the centre of the paper's top surface, z up. The
*pen frame* has its origin at the tip, z along the marker's axis towards the cap. The hand's
mount frame is the world frame yawed by ``MOUNT_YAW`` (−30°), so that the fingers, horizontal
and pointing between −160° and −75° of world yaw in this task's start poses and grasps, stay
≥ 45° away from the mount's ±x axis (−30° / 150°), where the wrist's Euler angles are singular
(``resbench.tasks.robots.hand_specs``).

**Randomizations** (every draw from the env's seeded generator):
- holder (and the marker standing in it, upright) on the table: x ∈ ``holder_x``,
  y ∈ ``holder_y`` (m); the marker's yaw about its axis ∈ ``pen_yaw_deg``;
- paper centre offset from ``paper_xy``: dx ∈ ``paper_dx``, dy ∈ ``paper_dy`` (m) (the stroke
  moves with it);
- hand start, relative to the marker's tip: palm dx ∈ ``start_dx``, dy ∈ ``start_dy``, height
  z ∈ ``start_z`` (m), open hand with the palm facing +x and the fingers horizontal (thumb up),
  yaw offset ∈ ``start_yaw_deg``.

**Observations** (2n + 18,) with n the hand's movable joints (22 Allegro): joint positions (n;
wrist targets' frame = mount frame, rad | m), joint velocities (n), palm pose in the pen frame
(p 3, q wxyz 4), pen pose in the paper frame (p 3, q wxyz 4), episode phase t / T, and the
reference tip position p_ref(t) in the paper frame (3).

**Actions** (6 + k,): joint position targets of the wrist (x, y, z in m, roll, pitch, yaw in rad,
mount frame) and of the k actuated finger joints (rad), at ``policy_hz`` (20 Hz); the engines'
joint drives track them at ``physics_hz`` (240 Hz: 12 physics steps per action).

**Reward** (ManipTrans-style tracking of the object's reference progression)::

    e = |p_tip − p_ref(t)|
    r = exp(−e / 0.05)                                   # stage 1: tip on its reference
      + 0.5 exp(−|v_tip − v_ref(t)| / 0.1) · [stroke]     # stage 2: tip velocity on the reference's
      + 0.5 · contact(hand, pen)                          # stage 3: holding the marker
      + 0.5 · contact(pen, paper) · [stroke]              # stage 4: drawing (tip on the paper)

where [stroke] is 1 while t₀ ≤ t ≤ t₁ (before the stroke stage 1 pulls the tip towards the
stroke's start, i.e. out of the holder and over the paper).

**Success conditions** (thresholds in the config): at **every** policy step with
t₀ ≤ t ≤ t₁ the tip is within ``track_tol`` (2 cm, 3-D distance) of p_ref(t); and at the last
step the stroke was drawn with the marker touching the paper over at least ``coverage``
(90 %) of its length: with ℓ(t) = |b − a| σ(τ(t)) the reference arc length, the length covered
is Σ ℓ(t_k) − ℓ(t_{k−1}) over the stroke's steps k at whose end the marker touched the paper,
divided by |b − a|. ``fail`` only for a diverged simulation (non-finite marker pose, or the
marker more than 5 m away).

**Contact modelling** (the same on both engines): friction ``friction`` (1.0) on the hand, the
marker and the holder, ``paper_friction`` (0.5) on the paper (the marker–paper pair combines to
0.71 on PyBullet, geometric mean, and 0.75 on PhysX, average: ``tasks/sim``); the marker's
collision shape is the convex hull of a 32-sided cylinder; no hand self-collision (the grasps
flex the index, middle and ring fingers in parallel planes and keep the thumb clear of them, so
no two hand links need to meet, and the marker is held between the palm and the fingers, not
between touching links; SAPIEN also steps this scene ≈ 40 % faster without the hand's
self-collision than with it, as measured when the task was written); holder, paper and
table static. At every reset the marker is lifted far from everything for one physics step
before it is placed in the holder, so that no contact state of the previous episode carries
into this one (without that step, gymnasium's same-seed determinism check failed on
PyBullet, whose persistent contact manifolds outlive a state restore).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from resbench.tasks.hand_task import HandTask, HandTaskConfig, check_hand_config
from resbench.tasks.geometry import Pose, quat_mul, quat_rotate, yaw_quat
from resbench.tasks.robots.assets import cached_dir, content_hash
from resbench.tasks.sim.base import Camera, Engine

PEN = "pen"
PAPER = "paper"
HOLDER = "pen_holder"
MOUNT_YAW = math.radians(-30.0)
MOUNT = Pose(np.zeros(3), yaw_quat(MOUNT_YAW))
"""World pose of the hand's mount frame (see Frames)."""
#: Palm orientation of the start pose (before the yaw offset): palm normal (x) +x, thumb side
#: (y) up, fingers (z) along −y of the world.
START_Q = np.array([math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0])  # Rx(90°): columns x, z, −y
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class WriteOnPaperConfig(HandTaskConfig):
    """Configuration of ``write-on-paper``; the defaults are the benchmark's."""

    hand: Literal["allegro"] = "allegro"
    """Hand model (the marker's dimensions are chosen for the Allegro)."""
    episode_seconds: float = 4.5
    """Duration of an episode (s)."""
    policy_hz: float = 20.0
    """Rate of actions (Hz)."""
    physics_hz: float = 240.0
    """Physics rate (Hz); a multiple of ``policy_hz``."""
    pen_diameter: float = 0.018
    """Marker diameter (m)."""
    pen_length: float = 0.14
    """Marker length, tip to cap (m)."""
    pen_mass: float = 0.02
    """Marker mass (kg)."""
    holder_height: float = 0.012
    """Height of the holder's collar (m)."""
    holder_clearance: float = 0.0015
    """Play between the marker and the collar's inner walls, per side (m)."""
    paper_size: tuple[float, float] = (0.21, 0.148)
    """Paper extent along its x and y (m; A5 landscape)."""
    paper_thickness: float = 0.001
    """Paper thickness (m)."""
    paper_xy: tuple[float, float] = (0.50, 0.09)
    """Nominal world position of the paper's centre (m)."""
    stroke_start: tuple[float, float] = (-0.05, 0.0)
    """Start of the reference stroke in the paper frame (m)."""
    stroke_end: tuple[float, float] = (0.05, 0.0)
    """End of the reference stroke in the paper frame (m)."""
    stroke_times: tuple[float, float] = (2.8, 4.2)
    """Start and end of the stroke (s)."""
    track_tol: float = 0.02
    """Largest tip distance to p_ref(t) allowed at any step of the stroke (m)."""
    coverage: float = 0.9
    """Smallest fraction of the stroke's length drawn with the marker on the paper."""
    friction: float = 1.0
    """Friction coefficient of the hand, the marker and the holder."""
    paper_friction: float = 0.5
    """Friction coefficient of the paper."""
    holder_x: tuple[float, float] = (0.47, 0.53)
    """Range of the holder's (the marker's) world x (m)."""
    holder_y: tuple[float, float] = (-0.11, -0.07)
    """Range of the holder's world y (m)."""
    pen_yaw_deg: tuple[float, float] = (-180.0, 180.0)
    """Range of the marker's yaw about its axis (deg)."""
    paper_dx: tuple[float, float] = (-0.02, 0.02)
    """Range of the paper's x offset from ``paper_xy`` (m)."""
    paper_dy: tuple[float, float] = (-0.015, 0.015)
    """Range of the paper's y offset from ``paper_xy`` (m)."""
    start_dx: tuple[float, float] = (-0.14, -0.10)
    """Range of the palm's start x relative to the marker's tip (m)."""
    start_dy: tuple[float, float] = (-0.03, 0.03)
    """Range of the palm's start y relative to the marker's tip (m)."""
    start_z: tuple[float, float] = (0.14, 0.18)
    """Range of the palm's start height above the table (m)."""
    start_yaw_deg: tuple[float, float] = (-15.0, 15.0)
    """Range of the hand's start yaw offset (deg)."""

    def __post_init__(self):
        super().__post_init__()
        for name in ("episode_seconds", "policy_hz", "physics_hz", "pen_diameter", "pen_length",
                     "pen_mass", "holder_height", "holder_clearance", "paper_thickness",
                     "track_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} must be > 0")
        if not (self.friction >= 0 and self.paper_friction >= 0):
            raise ValueError("friction and paper_friction must be >= 0")
        if not 0 < self.coverage <= 1:
            raise ValueError(f"coverage = {self.coverage} must be in (0, 1]")
        if not self.holder_height < self.pen_length / 2:
            raise ValueError(f"holder_height = {self.holder_height} m must be below half the "
                             f"marker's length ({self.pen_length / 2} m)")
        if not all(s > 0 for s in self.paper_size):
            raise ValueError(f"paper_size = {list(self.paper_size)} must be positive")
        half = np.asarray(self.paper_size) / 2
        for name in ("stroke_start", "stroke_end"):
            if np.any(np.abs(getattr(self, name)) > half):
                raise ValueError(f"{name} = {list(getattr(self, name))} must lie on the paper "
                                 f"(|x| <= {half[0]}, |y| <= {half[1]})")
        if not self.stroke_length > 0:
            raise ValueError("stroke_start and stroke_end must differ")
        t0, t1 = self.stroke_times
        if not 0 <= t0 < t1 <= self.episode_seconds:
            raise ValueError(f"stroke_times = {list(self.stroke_times)} must be increasing within "
                             f"the episode (0 <= start < end <= {self.episode_seconds})")
        check_hand_config(self, ("holder_x", "holder_y", "pen_yaw_deg", "paper_dx", "paper_dy", "start_dx",
                     "start_dy", "start_z", "start_yaw_deg"))

    @property
    def stroke_length(self) -> float:
        """|b − a| (m)."""
        return float(np.hypot(*(np.subtract(self.stroke_end, self.stroke_start))))


def reference_tip(cfg: WriteOnPaperConfig, t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """``(p_ref (3,), v_ref (3,), ℓ)`` at time ``t`` (s), in the paper frame: the minimum-jerk
    progression of the task description, ``σ(τ) = 10 τ³ − 15 τ⁴ + 6 τ⁵``,
    ``σ'(τ) = 30 τ² − 60 τ³ + 30 τ⁴``, and ℓ = |b − a| σ the arc length drawn by then (m)."""
    a = np.array([*cfg.stroke_start, 0.0])
    b = np.array([*cfg.stroke_end, 0.0])
    t0, t1 = cfg.stroke_times
    tau = min(1.0, max(0.0, (t - t0) / (t1 - t0)))
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / (t1 - t0)
    return a + (b - a) * s, (b - a) * ds, cfg.stroke_length * s


def pen_mesh(cfg: WriteOnPaperConfig) -> str:
    """A cached .obj of the marker: a 32-sided cylinder, its bottom face's centre (the tip) at
    the origin, its axis along +z."""
    import trimesh

    r, h = cfg.pen_diameter / 2, cfg.pen_length
    key = "pen-" + content_hash(f"cylinder r={r!r} h={h!r} sections=32")

    def build(tmp):
        mesh = trimesh.creation.cylinder(radius=r, height=h, sections=32)
        mesh.apply_translation([0.0, 0.0, h / 2])
        mesh.export(tmp / "pen.obj")

    return str(cached_dir(key, build) / "pen.obj")


class WriteOnPaperTask(HandTask):
    __doc__ = __doc__
    config_class = WriteOnPaperConfig
    mount = MOUNT
    obs_extra = 18

    def __init__(self, config: WriteOnPaperConfig):
        super().__init__(config)
        self.T_world_paper = Pose.identity()
        self.T_world_holder = Pose.identity()
        self._reset_metrics()

    def _reset_metrics(self) -> None:
        self._ok, self._max_err, self._covered, self._ell_prev = True, 0.0, 0.0, 0.0

    # -- description ---------------------------------------------------------------------------
    def cameras(self):
        return {"side": Camera("side", eye=(0.80, -0.30, 0.22), target=(0.5, 0.03, 0.04),
                               width=640, height=480, fov_deg=50.0)}

    def object_points(self, engine: Engine) -> list[np.ndarray]:
        """The marker and the paper's centre."""
        return [engine.get_body_pose(PEN).p, engine.get_body_pose(PAPER).p]

    # -- hooks -----------------------------------------------------------------------------------
    def build(self, engine: Engine) -> None:
        c = self.config
        engine.add_ground(friction=c.friction)
        sx, sy = c.paper_size
        engine.add_box(PAPER, [sx / 2, sy / 2, c.paper_thickness / 2],
                       Pose(np.array([*c.paper_xy, c.paper_thickness / 2]), IDENTITY),
                       mass=0.0, friction=c.paper_friction, color=(0.95, 0.95, 0.95, 1.0))
        # holder: four walls of a square collar around the marker (static)
        inner = c.pen_diameter / 2 + c.holder_clearance
        wall, h = 0.004, c.holder_height
        boxes = []
        for sgn in (1.0, -1.0):
            boxes.append(([wall / 2, inner + wall, h / 2],
                          Pose(np.array([sgn * (inner + wall / 2), 0.0, h / 2]), IDENTITY)))
            boxes.append(([inner, wall / 2, h / 2],
                          Pose(np.array([0.0, sgn * (inner + wall / 2), h / 2]), IDENTITY)))
        start = Pose(np.array([0.5, -0.09, 0.0]), IDENTITY)   # moved by initialize_episode
        engine.add_compound_boxes(HOLDER, boxes, start, mass=0.0, friction=c.friction,
                                  color=(0.3, 0.3, 0.35, 1.0))
        engine.add_mesh(PEN, pen_mesh(c), start, mass=c.pen_mass, friction=c.friction,
                        color=(0.1, 0.2, 0.8, 1.0))
        self.robot.build(engine, self_collision=False)
        engine.set_friction(self.robot.name, c.friction)

    def initialize_episode(self, engine: Engine, rng: np.random.Generator) -> None:
        c = self.config
        u = rng.uniform
        holder = Pose(np.array([u(*c.holder_x), u(*c.holder_y), 0.0]), IDENTITY)
        engine.set_body_pose(HOLDER, holder)
        pen = Pose(holder.p.copy(), yaw_quat(np.deg2rad(u(*c.pen_yaw_deg))))
        paper = Pose(np.array([c.paper_xy[0] + u(*c.paper_dx), c.paper_xy[1] + u(*c.paper_dy),
                               c.paper_thickness]), IDENTITY)
        engine.set_body_pose(PAPER, Pose(paper.p - [0, 0, c.paper_thickness / 2], paper.q))
        self.T_world_paper, self.T_world_holder = paper, holder
        palm = Pose(holder.p + [u(*c.start_dx), u(*c.start_dy), 0.0], START_Q)
        palm = Pose(np.array([palm.p[0], palm.p[1], u(*c.start_z)]),
                    quat_mul(yaw_quat(np.deg2rad(u(*c.start_yaw_deg))), START_Q))
        q_wrist = self.robot.wrist_q(palm)
        # One physics step with the marker far from everything (the hand at rest at its start)
        # before placing it, so that it does not start from contact state of the previous
        # episode: without it, a same-seed replay differed on PyBullet (Contact modelling).
        self.robot.reset(engine, q_wrist)
        engine.set_body_pose(PEN, Pose(np.array([0.0, 0.0, 10.0]), pen.q))
        engine.step(1)
        engine.set_body_pose(PEN, pen)
        self.robot.reset(engine, q_wrist)
        self._reset_metrics()
        self.position_noise.start(rng)   # spawned: the draws above are the noise-free ones

    def pen_pose(self, engine: Engine) -> Pose:
        """World pose of the pen frame (origin at the tip)."""
        return engine.get_body_pose(PEN)

    def observe(self, engine: Engine, step: int) -> np.ndarray:
        q, qd = engine.get_joint_state(self.robot.name)
        pen = self.pen_pose(engine)
        pen = Pose(self.position_noise.apply(pen.p), pen.q)     # as observed
        palm = pen.inv() * self.robot.wrist_pose(engine)
        pen_paper = self.T_world_paper.inv() * pen
        ref, _, _ = reference_tip(self.config, step / self.config.policy_hz)
        obs = np.concatenate([q, qd, palm.p, palm.q, pen_paper.p, pen_paper.q,
                              [step / self._n_steps], ref])
        return obs.astype(np.float32)

    def evaluate(self, engine: Engine, step: int) -> dict:
        c = self.config
        if step == 0:
            self._reset_metrics()
        t = step / c.policy_hz
        pen = self.pen_pose(engine)
        v, _ = engine.get_body_velocity(PEN)
        paper_world = self.T_world_paper.inv()
        tip = paper_world.transform_point(pen.p)       # the pen frame's origin, paper frame
        v_tip = quat_rotate(paper_world.q, v)
        ref, v_ref, ell = reference_tip(c, t)
        err = float(np.linalg.norm(tip - ref))
        finite = bool(np.all(np.isfinite(pen.p)) and np.all(np.isfinite(pen.q))
                      and np.linalg.norm(pen.p) < 5.0)
        t0, t1 = c.stroke_times
        stroke = t0 - 1e-9 <= t <= t1 + 1e-9
        on_paper = engine.in_contact(PEN, PAPER)
        if stroke:
            self._max_err = max(self._max_err, err)
            self._ok = self._ok and err <= c.track_tol
            if on_paper:
                self._covered += ell - self._ell_prev
        self._ell_prev = ell
        grasp = engine.in_contact(self.robot.name, PEN)
        coverage = self._covered / c.stroke_length
        last = step >= self._n_steps
        success = last and self._ok and coverage >= c.coverage
        # the stroke still ahead can add at most |b − a| − ℓ(t) to the covered length
        possible = self._ok and self._covered + c.stroke_length - ell >= \
            c.coverage * c.stroke_length - 1e-12
        return {"success": bool(success and finite), "fail": not finite,
                "success_possible": bool(possible and finite),
                "tip_error": err, "max_tip_error": self._max_err, "coverage": coverage,
                "on_paper": float(on_paper), "grasp_contact": float(grasp),
                "tip_height": float(tip[2]),
                "_stroke": float(stroke), "_v_err": float(np.linalg.norm(v_tip - v_ref))}

    def reward(self, engine: Engine, info: dict) -> float:
        stroke = info["_stroke"]
        r = math.exp(-info["tip_error"] / 0.05)                     # stage 1
        r += 0.5 * stroke * math.exp(-info["_v_err"] / 0.1)         # stage 2
        r += 0.5 * info["grasp_contact"]                            # stage 3
        r += 0.5 * stroke * info["on_paper"]                        # stage 4
        return float(r)
